"""From Vicon markers or segments to the walker's link angles in its walking (sagittal) plane.

A skeleton map (YAML) says where each link of the walker is in the export::

    vertical: Z                 # the global axis that points up (X, Y, Z, -X, -Y, -Z)
    plane:
      method: hip_axis          # hip_axis (default), travel, or fixed
      left: [Walker:HipOL]      # points at the left end of the hip bar   (hip_axis)
      right: [Walker:HipOR]     # points at the right end of the hip bar  (hip_axis)
      hip: [Walker:HipOL, Walker:HipOR]   # points that travel with the hip (travel; the forward check)
      angle: 0.0                # rad, for method: fixed
    gaps: {policy: fill, max_frames: 5}   # or {policy: leave}
    links:
      outer_thigh:              # a list: the two outer legs, averaged
        - {upper: Walker:HipOL, lower: Walker:KneeOL}
        - {upper: Walker:HipOR, lower: Walker:KneeOR}
      outer_shank: ...
      inner_thigh: {upper: [Walker:HipIL, Walker:HipIR], lower: [Walker:KneeIL, Walker:KneeIR]}
      inner_shank: ...
      hip_bar: {segment: Walker:Hip, axis: [0, 0, -1]}

A point is a marker name of the ``Trajectories`` section, ``{segment: NAME}`` for the origin of a
segment (``Segments``, else Tracker ``Objects``), or a list of points (their mean). A link is
``{upper: point, lower: point}`` or ``{segment: NAME, axis: [x, y, z]}`` (the unit vector, in
the segment's own frame, from the link's upper to its lower end), or a list of such (their
directions are averaged).

The walking plane is vertical; it is found as one rotation about the vertical for the whole
trial (the thesis rotated its data once, by 0.2822 rad): with ``hip_axis``, the rotation that
turns the median hip-bar direction (right to left) onto +y; with ``travel``, the one that turns
the hip's horizontal travel onto +x; or a fixed angle. After it, x points forward (the walking
direction), y left, z up; if the hip travels towards -x (left and right swapped in the map) the
rotation is turned by pi and :attr:`PlanarData.flipped` says so.

Link angles follow the model's convention (``kw_contract.joints``): from the true vertical,
positive when the link's lower end is ahead of (at larger x than) its upper end.

Gap policy: ``leave`` keeps NaN wherever an input is missing; ``fill`` interpolates each input
point linearly over gaps of at most ``max_frames`` frames that have data on both sides (longer
gaps, and gaps at the start or end, stay NaN).
"""
from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from kw_mocap_node.vicon.reader import Section, ViconFile

LINKS: tuple[str, ...] = ("outer_thigh", "outer_shank", "inner_thigh", "inner_shank", "hip_bar")
"""Link names, in the order of the kw_msgs PlanarKinematics LINK_* constants (0..4)."""

LINK_INDEX: dict[str, int] = {name: i for i, name in enumerate(LINKS)}

_REQUIRED_LINKS = LINKS[:4]
_PLANE_METHODS = ("hip_axis", "travel", "fixed")
_GAP_POLICIES = ("leave", "fill")


class SkeletonMapError(ValueError):
    """A skeleton map is invalid or does not fit the export; the message names the field."""


@dataclass(frozen=True)
class GapPolicy:
    """``leave`` (NaN stays) or ``fill`` (linear, gaps of at most ``max_frames`` frames)."""

    policy: str = "leave"
    max_frames: int = 0


@dataclass
class SkeletonMap:
    """A parsed skeleton map; see the module docstring for the YAML layout."""

    links: dict[str, list[dict[str, Any]]]
    vertical: str = "Z"
    plane_method: str = "hip_axis"
    left: Any = None
    right: Any = None
    hip: Any = None
    plane_angle: float = 0.0
    gaps: GapPolicy = field(default_factory=GapPolicy)
    source: str = "skeleton map"


@dataclass
class PlanarData:
    """Link angles in the walking plane, one row per frame.

    ``q`` has shape (n, 5), columns in :data:`LINKS` order, rad, NaN where the data have a gap.
    ``plane_rotation`` (rad) is the rotation about the vertical applied to the data.
    """

    time: np.ndarray
    frame: np.ndarray
    q: np.ndarray
    plane_rotation: float
    flipped: bool
    rate: float
    source: str
    hip_position: np.ndarray | None = None

    def link(self, name: str) -> np.ndarray:
        """The angle of one link over time (rad)."""
        return self.q[:, LINK_INDEX[name]]


def _axis_matrix(vertical: str, source: str) -> np.ndarray:
    """A right-handed rotation taking the export's axes to ones with the given axis as +z."""
    v = vertical.strip().upper()
    sign = -1.0 if v.startswith("-") else 1.0
    axis = v.lstrip("+-")
    if axis not in ("X", "Y", "Z"):
        raise SkeletonMapError(f"{source}: field 'vertical' must be X, Y, Z, -X, -Y or -Z, got {vertical!r}")
    k = "XYZ".index(axis)
    # Cyclic permutation keeps the frame right-handed; a negative axis turns it by pi about x'.
    perm = np.zeros((3, 3))
    for row, col in enumerate(((k + 1) % 3, (k + 2) % 3, k)):
        perm[row, col] = 1.0
    if sign < 0:
        perm = np.diag([1.0, -1.0, -1.0]) @ perm
    return perm


def _check_point(p: Any, where: str) -> None:
    if isinstance(p, str) and p:
        return
    if isinstance(p, Mapping) and set(p) == {"segment"} and isinstance(p["segment"], str):
        return
    if isinstance(p, list) and p:
        for k, q in enumerate(p):
            _check_point(q, f"{where}[{k}]")
        return
    raise SkeletonMapError(f"{where}: expected a marker name, {{segment: NAME}} or a list of them, got {p!r}")


def _check_link(d: Any, where: str) -> dict[str, Any]:
    if not isinstance(d, Mapping):
        raise SkeletonMapError(f"{where}: expected {{upper:, lower:}} or {{segment:, axis:}}, got {d!r}")
    keys = set(d)
    if keys == {"upper", "lower"}:
        _check_point(d["upper"], f"{where}.upper")
        _check_point(d["lower"], f"{where}.lower")
    elif keys == {"segment", "axis"}:
        if not isinstance(d["segment"], str):
            raise SkeletonMapError(f"{where}.segment: expected a segment name, got {d['segment']!r}")
        ax = d["axis"]
        if not (isinstance(ax, list) and len(ax) == 3 and all(isinstance(a, (int, float)) for a in ax)):
            raise SkeletonMapError(f"{where}.axis: expected three numbers, got {ax!r}")
        if math.hypot(*ax) == 0.0:
            raise SkeletonMapError(f"{where}.axis: must not be the zero vector")
    else:
        raise SkeletonMapError(f"{where}: expected keys (upper, lower) or (segment, axis), got {sorted(keys)}")
    return dict(d)


def skeleton_map_from_mapping(data: Mapping[str, Any], source: str = "skeleton map") -> SkeletonMap:
    """Validate a skeleton map given as a mapping (the parsed YAML)."""
    if not isinstance(data, Mapping):
        raise SkeletonMapError(f"{source}: expected a mapping with 'links', got {type(data).__name__}")
    unknown = sorted(set(data) - {"vertical", "plane", "gaps", "links"})
    if unknown:
        raise SkeletonMapError(f"{source}: unknown field(s) {unknown}; expected vertical, plane, gaps, links")
    links_in = data.get("links")
    if not isinstance(links_in, Mapping):
        raise SkeletonMapError(f"{source}: field 'links' must map link names {list(LINKS)} to definitions")
    bad = sorted(set(links_in) - set(LINKS))
    if bad:
        raise SkeletonMapError(f"{source}: links: unknown link(s) {bad}; expected {list(LINKS)}")
    missing = [k for k in _REQUIRED_LINKS if k not in links_in]
    if missing:
        raise SkeletonMapError(f"{source}: links: missing {missing} (only hip_bar is optional)")
    links: dict[str, list[dict[str, Any]]] = {}
    for name, d in links_in.items():
        defs = d if isinstance(d, list) else [d]
        if not defs:
            raise SkeletonMapError(f"{source}: links.{name}: an empty list")
        links[name] = [_check_link(x, f"{source}: links.{name}[{k}]") for k, x in enumerate(defs)]
    vertical = data.get("vertical", "Z")
    if not isinstance(vertical, str):
        raise SkeletonMapError(f"{source}: field 'vertical' must be a string such as 'Z', got {vertical!r}")
    _axis_matrix(vertical, source)
    plane = data.get("plane", {}) or {}
    if not isinstance(plane, Mapping):
        raise SkeletonMapError(f"{source}: field 'plane' must be a mapping")
    unknown = sorted(set(plane) - {"method", "left", "right", "hip", "angle"})
    if unknown:
        raise SkeletonMapError(f"{source}: plane: unknown field(s) {unknown}")
    method = plane.get("method", "hip_axis")
    if method not in _PLANE_METHODS:
        raise SkeletonMapError(f"{source}: plane.method must be one of {list(_PLANE_METHODS)}, got {method!r}")
    for key in ("left", "right", "hip"):
        if key in plane:
            _check_point(plane[key], f"{source}: plane.{key}")
    if method == "hip_axis" and ("left" not in plane or "right" not in plane):
        raise SkeletonMapError(f"{source}: plane.method hip_axis needs plane.left and plane.right")
    if method == "travel" and "hip" not in plane:
        raise SkeletonMapError(f"{source}: plane.method travel needs plane.hip")
    angle = plane.get("angle", 0.0)
    if method == "fixed" and not isinstance(angle, (int, float)):
        raise SkeletonMapError(f"{source}: plane.angle must be a number (rad), got {angle!r}")
    gaps_in = data.get("gaps", {"policy": "leave"}) or {"policy": "leave"}
    if not isinstance(gaps_in, Mapping) or gaps_in.get("policy") not in _GAP_POLICIES:
        raise SkeletonMapError(f"{source}: gaps.policy must be one of {list(_GAP_POLICIES)}, got {gaps_in!r}")
    max_frames = gaps_in.get("max_frames", 0)
    if gaps_in["policy"] == "fill" and (not isinstance(max_frames, int) or isinstance(max_frames, bool) or max_frames < 1):
        raise SkeletonMapError(f"{source}: gaps.max_frames must be a whole number >= 1 with policy fill, got {max_frames!r}")
    hip = plane.get("hip")
    if hip is None and "left" in plane and "right" in plane:
        hip = [plane["left"], plane["right"]]
    return SkeletonMap(
        links=links,
        vertical=vertical,
        plane_method=method,
        left=plane.get("left"),
        right=plane.get("right"),
        hip=hip,
        plane_angle=float(angle),
        gaps=GapPolicy(gaps_in["policy"], int(max_frames) if gaps_in["policy"] == "fill" else 0),
        source=source,
    )


def load_skeleton_map(path: str | os.PathLike[str]) -> SkeletonMap:
    """Load and validate a skeleton map YAML file."""
    import yaml

    p = os.fspath(path)
    try:
        with open(p, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except OSError as exc:
        raise SkeletonMapError(f"{p}: cannot read the skeleton map: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}:" if mark is not None else ""
        raise SkeletonMapError(f"{p}:{where} not valid YAML: {getattr(exc, 'problem', exc)}") from exc
    return skeleton_map_from_mapping(data, source=p)


def fill_gaps(values: np.ndarray, max_frames: int) -> np.ndarray:
    """Fill NaN runs of at most ``max_frames`` rows linearly between the rows around them.

    ``values`` has frames along axis 0; each column is filled on its own. Runs at the start
    or end, and longer runs, stay NaN. Returns a new array.
    """
    out = np.array(values, dtype=float, copy=True)
    flat = out.reshape(out.shape[0], -1)
    idx = np.arange(flat.shape[0])
    for c in range(flat.shape[1]):
        col = flat[:, c]
        bad = np.isnan(col)
        if not bad.any() or bad.all():
            continue
        m = np.concatenate(([False], bad, [False])).astype(np.int8)
        d = np.diff(m)
        for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            if s == 0 or e == len(col) or e - s > max_frames:
                continue
            col[s:e] = np.interp(idx[s:e], [s - 1, e], [col[s - 1], col[e]])
    return out


class _Source:
    """Looks points and segment orientations up in an export, in the working axes (z up)."""

    def __init__(self, vf: ViconFile, smap: SkeletonMap) -> None:
        self.vf = vf
        self.smap = smap
        self.axes = _axis_matrix(smap.vertical, smap.source)
        self.base = self._base_section()

    def _base_section(self) -> Section:
        for title in ("Trajectories", "Segments", "Objects"):
            if title in self.vf.sections:
                return self.vf.sections[title]
        raise SkeletonMapError(f"{self.vf.path}: no Trajectories, Segments or Objects section to project")

    def _segment_section(self, name: str, where: str) -> Section:
        for title in ("Segments", "Objects", "Joints"):
            sec = self.vf.sections.get(title)
            if sec is not None:
                try:
                    sec.channel(name)
                    return sec
                except KeyError:
                    continue
        raise SkeletonMapError(f"{self.smap.source}: {where}: no segment {name!r} in {self.vf.path} (sections {list(self.vf.sections)})")

    def _aligned(self, sec: Section, arr: np.ndarray, where: str) -> np.ndarray:
        if sec is self.base:
            return arr
        if sec.n_rows != self.base.n_rows or not np.array_equal(sec.frame, self.base.frame):
            raise SkeletonMapError(
                f"{self.smap.source}: {where}: section {sec.title} has other frames than {self.base.title}; resample first"
            )
        return arr

    def _fill(self, arr: np.ndarray) -> np.ndarray:
        if self.smap.gaps.policy == "fill":
            return fill_gaps(arr, self.smap.gaps.max_frames)
        return arr

    def point(self, p: Any, where: str) -> np.ndarray:
        """(n, 3) positions in m, working axes."""
        if isinstance(p, list):
            return np.mean([self.point(q, f"{where}[{k}]") for k, q in enumerate(p)], axis=0)
        if isinstance(p, Mapping):
            sec = self._segment_section(p["segment"], where)
            arr = sec.position(p["segment"])
        else:
            sec = self.vf.sections.get("Trajectories")
            if sec is None:
                raise SkeletonMapError(f"{self.smap.source}: {where}: marker {p!r} but {self.vf.path} has no Trajectories section")
            try:
                arr = sec.position(p)
            except KeyError as exc:
                raise SkeletonMapError(f"{self.smap.source}: {where}: {exc.args[0]}") from None
        return self._fill(self._aligned(sec, arr, where)) @ self.axes.T

    def direction(self, d: Mapping[str, Any], where: str) -> np.ndarray:
        """(n, 3) direction from the link's upper to its lower end, working axes (not normalised)."""
        if "upper" in d:
            return self.point(d["lower"], f"{where}.lower") - self.point(d["upper"], f"{where}.upper")
        sec = self._segment_section(d["segment"], where)
        rv = self._fill(self._aligned(sec, sec.rotation(d["segment"]), where))
        axis = np.asarray(d["axis"], dtype=float)
        axis = axis / np.linalg.norm(axis)
        out = np.full((rv.shape[0], 3), np.nan)
        ok = np.isfinite(rv).all(axis=1)
        if ok.any():
            out[ok] = Rotation.from_rotvec(rv[ok]).apply(axis)
        return out @ self.axes.T


def _marker_names(p: Any) -> list[str]:
    """The marker names in a point definition (segment origins are not markers)."""
    if isinstance(p, list):
        return [name for q in p for name in _marker_names(q)]
    return [p] if isinstance(p, str) else []


def map_references(smap: SkeletonMap) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """The markers and the segments a map uses, each with the fields that use it."""
    markers: dict[str, list[str]] = {}
    segments: dict[str, list[str]] = {}
    points = [(f"plane.{key}", getattr(smap, key)) for key in ("left", "right", "hip") if getattr(smap, key) is not None]
    for name, defs in smap.links.items():
        for k, d in enumerate(defs):
            where = f"links.{name}[{k}]"
            if "segment" in d:
                segments.setdefault(d["segment"], []).append(where)
            else:
                points += [(f"{where}.upper", d["upper"]), (f"{where}.lower", d["lower"])]
    for where, p in points:
        for q in p if isinstance(p, list) else [p]:
            if isinstance(q, Mapping):
                segments.setdefault(q["segment"], []).append(where)
        for marker in _marker_names(p):
            markers.setdefault(marker, []).append(where)
    return markers, segments


def _has_channel(sec: Section | None, name: str) -> bool:
    if sec is None:
        return False
    try:
        sec.channel(name)
    except KeyError:
        return False
    return True


TEMPLATE_PLACEHOLDER = "FILL_IN"
"""What :func:`skeleton_map_template` writes where it cannot tell the marker."""


def closest_names(name: str, present: Sequence[str], n: int = 4) -> list[str]:
    """The names of ``present`` most like ``name``, compared without subject and case
    (``Walker:HipOL`` finds ``KW2:HIP_L_OUT``)."""
    def label(x: str) -> str:
        return x.rsplit(":", 1)[-1].lower().replace("_", "")

    by_label: dict[str, list[str]] = {}
    for p in present:
        by_label.setdefault(label(p), []).append(p)
    close = difflib.get_close_matches(label(name), list(by_label), n=n, cutoff=0.5)
    return [p for c in close for p in by_label[c]][:n]


def check_map_fits(vf: ViconFile, smap: SkeletonMap) -> None:
    """SkeletonMapError naming every marker and segment of the map that the export lacks,
    with the fields that use it and the closest names the export has."""
    markers, segments = map_references(smap)
    trajectories = vf.sections.get("Trajectories")
    segment_sections = [vf.sections[t] for t in ("Segments", "Objects", "Joints") if t in vf.sections]
    present = sorted(trajectories.channels) if trajectories is not None else []
    present_segments = sorted({n for sec in segment_sections for n in sec.channels})
    problems = []
    for kind, refs, found, names in (
        ("marker", markers, lambda m: _has_channel(trajectories, m), present),
        ("segment", segments, lambda m: any(_has_channel(sec, m) for sec in segment_sections), present_segments),
    ):
        for name, used_by in refs.items():
            if found(name):
                continue
            fields = ", ".join(dict.fromkeys(used_by))
            if name == TEMPLATE_PLACEHOLDER:
                problems.append(f"{fields}: still {TEMPLATE_PLACEHOLDER}; write the {kind} name there")
                continue
            close = closest_names(name, names)
            hint = f"closest present: {', '.join(close)}" if close else f"no similar {kind} in the file"
            problems.append(f"{kind} {name!r} (used by {fields}): {hint}")
    if problems:
        listing = "".join(f"\n  - {p}" for p in problems)
        subjects = sorted({ch.subject for ch in trajectories.channels.values() if ch.subject}) if trajectories else []
        raise SkeletonMapError(
            f"{smap.source} does not fit {vf.path}: {len(problems)} of {len(markers) + len(segments)} names missing"
            f"{listing}\n  the file's subjects: {', '.join(subjects) or 'none'}; list its markers and write a map "
            f"for it with: kw_mocap_info {vf.path} --map-template MAP.yaml")


def skeleton_map_template(vf: ViconFile) -> str:
    """A commented skeleton-map YAML for an export: its markers by subject with their gaps, and
    every field of the map, filled where the file uses the default layout's names, else
    :data:`TEMPLATE_PLACEHOLDER` (which :func:`check_map_fits` then names)."""
    import yaml

    trajectories = vf.sections.get("Trajectories")
    lines = [f"# Skeleton map for {vf.path}", "# (kw_mocap_info --map-template; see the kw_mocap_node.planar docstring for the layout)",
             "#", "# Markers in the file (Trajectories), with the frames each one misses:"]
    by_subject: dict[str, list[str]] = {}
    if trajectories is not None:
        gaps = trajectories.gaps()
        for name, ch in trajectories.channels.items():
            g = gaps[name]
            by_subject.setdefault(ch.subject or "(no subject)", []).append(
                f"#     {name}: {g.missing} of {g.total} frames missing" if g.missing else f"#     {name}")
    if not by_subject:
        lines.append("#   none: this export has no Trajectories section; use {segment: NAME} links")
    for subject, entries in by_subject.items():
        lines.append(f"#   subject {subject}: {len(entries)} markers")
        lines += entries
    for title in ("Segments", "Objects"):
        if title in vf.sections:
            lines.append(f"# {title}: {', '.join(vf.sections[title].channels)}")
    subjects = [s for s in by_subject if s != "(no subject)"]
    guess = default_skeleton_map(subjects[0]) if subjects else None
    names = set(trajectories.channels) if trajectories is not None else set()

    def fill(p: Any) -> Any:
        if isinstance(p, list):
            return [fill(q) for q in p]
        return p if isinstance(p, str) and p in names else TEMPLATE_PLACEHOLDER

    template = {
        "vertical": "Z",
        "plane": {"method": "hip_axis", "left": fill(guess.left) if guess else TEMPLATE_PLACEHOLDER,
                  "right": fill(guess.right) if guess else TEMPLATE_PLACEHOLDER},
        "gaps": {"policy": "fill", "max_frames": 5},
        "links": {name: [{"upper": fill(d["upper"]), "lower": fill(d["lower"])} for d in guess.links[name]] if guess
                  else [{"upper": TEMPLATE_PLACEHOLDER, "lower": TEMPLATE_PLACEHOLDER}] for name in _REQUIRED_LINKS},
    }
    lines += ["#", "# vertical: the global axis pointing up. plane: hip_axis turns the left-minus-right hip direction onto +y.",
              "# Each link: upper and lower end (a marker, a list of markers averaged, or {segment: NAME});",
              "# a list of links is averaged (the two outer legs). gaps: leave (NaN) or fill up to max_frames.",
              yaml.safe_dump(template, sort_keys=False, default_flow_style=None).rstrip()]
    return "\n".join(lines) + "\n"


def _rotz(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _plane_rotation(src: _Source, smap: SkeletonMap) -> float:
    """The rotation about the vertical (rad) that takes the data into the walking plane."""
    if smap.plane_method == "fixed":
        return smap.plane_angle
    if smap.plane_method == "hip_axis":
        lat = src.point(smap.left, "plane.left") - src.point(smap.right, "plane.right")
        ok = np.isfinite(lat[:, :2]).all(axis=1) & (np.hypot(lat[:, 0], lat[:, 1]) > 0)
        if not ok.any():
            raise SkeletonMapError(f"{smap.source}: plane: the hip-bar points are never both present")
        alpha = np.arctan2(lat[ok, 1], lat[ok, 0])
        # Median of the wrapped deviations from a circular mean: robust to a few bad frames.
        mean = math.atan2(np.sin(alpha).sum(), np.cos(alpha).sum())
        dev = np.angle(np.exp(1j * (alpha - mean)))
        return _wrap(math.pi / 2 - (mean + float(np.median(dev))))
    hip = src.point(smap.hip, "plane.hip")
    ok = np.flatnonzero(np.isfinite(hip).all(axis=1))
    if ok.size < 2:
        raise SkeletonMapError(f"{smap.source}: plane.hip: fewer than two frames with the hip present")
    d = hip[ok[-1]] - hip[ok[0]]
    if math.hypot(d[0], d[1]) == 0.0:
        raise SkeletonMapError(f"{smap.source}: plane.method travel: the hip does not move horizontally")
    return _wrap(-math.atan2(d[1], d[0]))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def link_angle(direction: np.ndarray) -> np.ndarray:
    """Angle from the vertical of upper-to-lower directions (n, 3) in the plane frame (x fwd, z up).

    Positive when the lower end is ahead (+x); the lateral component is dropped (projection).
    """
    return np.arctan2(direction[..., 0], -direction[..., 2])


def project(vf: ViconFile, smap: SkeletonMap) -> PlanarData:
    """Project an export onto the walking plane and return the link angles per frame.

    SkeletonMapError first if the export lacks any name of the map (:func:`check_map_fits`)."""
    check_map_fits(vf, smap)
    src = _Source(vf, smap)
    phi = _plane_rotation(src, smap)
    flipped = False
    hip = src.point(smap.hip, "plane.hip") if smap.hip is not None else None
    if hip is not None and smap.plane_method != "fixed":
        ok = np.flatnonzero(np.isfinite(hip).all(axis=1))
        if ok.size >= 2:
            travel = (_rotz(phi) @ (hip[ok[-1]] - hip[ok[0]]))[0]
            if travel < 0:
                phi, flipped = _wrap(phi + math.pi), True
    rot = _rotz(phi)
    n = src.base.n_rows
    q = np.full((n, len(LINKS)), np.nan)
    for name, defs in smap.links.items():
        dirs = []
        for k, d in enumerate(defs):
            v = src.direction(d, f"links.{name}[{k}]") @ rot.T
            norm = np.linalg.norm(v[:, [0, 2]], axis=1, keepdims=True)
            with np.errstate(invalid="ignore", divide="ignore"):
                dirs.append(v / norm)
        # Averaging unit directions: a circular mean of the legs of one link (outer pair).
        q[:, LINK_INDEX[name]] = link_angle(np.mean(dirs, axis=0))
    return PlanarData(
        time=src.base.time,
        frame=src.base.frame,
        q=q,
        plane_rotation=phi,
        flipped=flipped,
        rate=src.base.rate,
        source=vf.path,
        hip_position=None if hip is None else hip @ rot.T,
    )


def default_skeleton_map(subject: str = "Walker") -> SkeletonMap:
    """The marker layout written by :mod:`kw_mocap_node.synthetic` (two markers per link end)."""
    s = subject

    def both(a: str) -> list[str]:
        return [f"{s}:{a}L", f"{s}:{a}R"]

    return skeleton_map_from_mapping(
        {
            "vertical": "Z",
            "plane": {"method": "hip_axis", "left": f"{s}:HipOL", "right": f"{s}:HipOR"},
            "gaps": {"policy": "leave"},
            "links": {
                "outer_thigh": [
                    {"upper": f"{s}:HipOL", "lower": f"{s}:KneeOL"},
                    {"upper": f"{s}:HipOR", "lower": f"{s}:KneeOR"},
                ],
                "outer_shank": [
                    {"upper": f"{s}:KneeOL", "lower": f"{s}:FootOL"},
                    {"upper": f"{s}:KneeOR", "lower": f"{s}:FootOR"},
                ],
                "inner_thigh": {"upper": both("HipI"), "lower": both("KneeI")},
                "inner_shank": {"upper": both("KneeI"), "lower": both("FootI")},
            },
        },
        source="default skeleton map",
    )


def rotation_about_vertical(points: np.ndarray, phi: float) -> np.ndarray:
    """Rotate (..., 3) points (z up) about the vertical by ``phi`` rad."""
    return np.asarray(points) @ _rotz(phi).T


__all__: Sequence[str] = (
    "LINKS",
    "LINK_INDEX",
    "GapPolicy",
    "PlanarData",
    "SkeletonMap",
    "SkeletonMapError",
    "TEMPLATE_PLACEHOLDER",
    "check_map_fits",
    "closest_names",
    "default_skeleton_map",
    "fill_gaps",
    "link_angle",
    "load_skeleton_map",
    "map_references",
    "project",
    "rotation_about_vertical",
    "skeleton_map_from_mapping",
    "skeleton_map_template",
)
