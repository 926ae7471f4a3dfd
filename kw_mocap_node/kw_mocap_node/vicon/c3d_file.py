"""C3D files in the structures of the Vicon CSV reader (:mod:`kw_mocap_node.vicon.reader`).

A C3D file holds 3D points and analog channels frame by frame; the ``c3d`` library (PyPI)
decodes the header, the parameter groups and the data blocks (Intel, DEC and MIPS, integer or
float storage). :func:`read_c3d` turns them into a :class:`~kw_mocap_node.vicon.reader.ViconFile`
whose sections are those of a Nexus CSV export of the same trial:

- ``Trajectories``: the points of ``POINT:LABELS`` (``Subject:Marker`` as Nexus writes them),
  components X, Y, Z, converted to m from ``POINT:UNITS``; a point whose residual is negative
  (how C3D marks a missing point) is a gap (NaN).
- ``Model Outputs``: the points that ``POINT:ANGLES``, ``FORCES``, ``MOMENTS``, ``POWERS`` or
  ``SCALARS`` list (Nexus puts its model outputs there), in the units of ``POINT:ANGLE_UNITS``,
  ``FORCE_UNITS``, ... .
- ``Devices``: the analog channels of ``ANALOG:LABELS``, one channel each (its one component
  named by the label), ``(raw - OFFSET) * SCALE * GEN_SCALE`` as the C3D specification says,
  converted to SI from ``ANALOG:UNITS``, with ``ANALOG:RATE / POINT:RATE`` sub frames per frame.

Frame numbers start at ``TRIAL:ACTUAL_START_FIELD`` (or the header's first frame), so that
``Section.time`` is that of the CSV export (0 at Vicon frame 1). Units go through the CSV
reader's unit table. Anything that cannot be read is a :class:`ViconFormatError` naming the
file and the problem. :func:`write_c3d` writes markers and analog channels with the library's
``Writer``.
"""
from __future__ import annotations

import contextlib
import io
import itertools
import os
import struct
import warnings
from typing import Callable, Iterator

import c3d
import numpy as np

from kw_mocap_node.vicon.reader import _UNITS, Channel, Section, ViconFile, ViconFormatError

XYZ: tuple[str, ...] = ("X", "Y", "Z")

# The POINT parameters that list Nexus's model outputs, and the parameter with their unit.
_MODEL_OUTPUT_TYPES: tuple[tuple[str, str], ...] = (
    ("ANGLES", "ANGLE_UNITS"),
    ("FORCES", "FORCE_UNITS"),
    ("MOMENTS", "MOMENT_UNITS"),
    ("POWERS", "POWER_UNITS"),
    ("SCALARS", "SCALAR_UNITS"),
)

# The C3D type list of a model output written in this SI unit (others: SCALARS).
_TYPE_OF_UNIT: dict[str, str] = {"rad": "ANGLES", "N": "FORCES", "N.m": "MOMENTS", "W": "POWERS"}

_HEADER_BYTES = 512
_MAGIC = 0x50
_PROCESSORS = {84: "Intel", 85: "DEC", 86: "MIPS"}

# Library warnings that say nothing the sections do not show (no analogs, no descriptions).
_COVERED_WARNINGS: tuple[str, ...] = (
    "No analog data found in file",
    "No point data found in file",
    "missing parameter POINT:DESCRIPTIONS",
    "missing parameter ANALOG:DESCRIPTIONS",
)

# What the library raises on a file it cannot parse (asserts on the magic and the counts,
# struct errors on short reads, numpy errors on odd parameter sizes).
_LIBRARY_ERRORS = (AssertionError, struct.error, ValueError, KeyError, IndexError, TypeError, NameError,
                   ZeroDivisionError, OverflowError)


def _error(path: str, message: str) -> ViconFormatError:
    return ViconFormatError(path, None, None, message)


@contextlib.contextmanager
def _library_warnings(path: str) -> Iterator[None]:
    """Run c3d library calls: its warnings come out with the path, but for the covered ones."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        text = " ".join(str(w.message).split())
        if not text.startswith(_COVERED_WARNINGS):
            warnings.warn(f"{path}: {text}", stacklevel=3)


@contextlib.contextmanager
def _library_errors(path: str, doing: str) -> Iterator[None]:
    """Run c3d library calls on a file being read: its exceptions become errors naming the file."""
    try:
        yield
    except ViconFormatError:
        raise
    except _LIBRARY_ERRORS as exc:
        raise _error(path, f"malformed C3D file, the c3d library failed {doing}: {type(exc).__name__}: {exc}") from exc


def _check_header(raw: bytes, path: str) -> None:
    """The checks the library would only make with an assert or a struct error."""
    if len(raw) < _HEADER_BYTES:
        raise _error(path, f"not a C3D file (or truncated): {len(raw)} bytes, shorter than the {_HEADER_BYTES}-byte C3D header")
    if raw[1] != _MAGIC:
        raise _error(path, f"not a C3D file: header byte 2 is 0x{raw[1]:02x}, a C3D file has 0x{_MAGIC:02x} there")
    block = raw[0]
    blocks = len(raw) // _HEADER_BYTES
    if block < 2 or block > blocks:
        raise _error(path, f"truncated or not a C3D file: the header puts the parameters in block {block}, the file has {blocks} blocks of 512 bytes")
    processor = raw[(block - 1) * _HEADER_BYTES + 3]
    if processor not in _PROCESSORS:
        known = ", ".join(f"{k} ({v})" for k, v in _PROCESSORS.items())
        raise _error(path, f"not a C3D file: processor type {processor} in the parameter section, expected {known}")


def _strings(reader: c3d.Reader, key: str, count: int | None, what: str, path: str) -> list[str] | None:
    """The strings of parameter ``key`` (GROUP:NAME), stripped, continued in NAME2, NAME3, ...
    as Nexus does past 255 entries; exactly ``count`` of them (any number if None), or None if
    the parameter is absent."""
    param = reader.get(key)
    if param is None:
        return None
    out: list[str] = []
    k = 2
    while param is not None:
        out.extend(str(s).strip() for s in np.ravel(param.string_array))
        if count is None or len(out) >= count:
            break
        param = reader.get(f"{key}{k}")
        k += 1
    if count is not None and len(out) != count:
        raise _error(path, f"{key} has {len(out)} entries for {count} {what}")
    return out


def _unit(unit: str, key: str, path: str) -> tuple[float, str]:
    """Scale to SI and SI unit name, from the CSV reader's table."""
    if unit not in _UNITS:
        raise _error(path, f"{key}: unknown unit {unit!r}; known: {', '.join(k for k in _UNITS if k)}")
    return _UNITS[unit]


def _rate(value: float, key: str, path: str) -> float:
    """A rate stored as float32, as the shortest decimal that gives the same float32 (100, 119.88)."""
    if not (np.isfinite(value) and value > 0):
        raise _error(path, f"{key} is {value}; expected a positive rate in Hz")
    return float(str(np.float32(value)))


def _first_frame(reader: c3d.Reader) -> int:
    """TRIAL:ACTUAL_START_FIELD (two 16-bit words, low first), else the header's first frame."""
    param = reader.get("TRIAL:ACTUAL_START_FIELD")
    if param is not None and param.num_elements >= 2:
        words = param.uint16_array.ravel()
        return int(words[0]) + int(words[1]) * 65536
    return int(reader.header.first_frame)


def _channel(name: str, index: int, unit: str, si: str, first_column: int, components: tuple[str, ...] | None) -> Channel:
    """A channel named as the CSV reader names it (``Subject:Label`` or a bare label); an
    analog channel (``components`` None) has one component, named by its label."""
    subject, _, label = name.partition(":")
    if not label:
        subject, label = None, name
    components = components or (label,)
    k = len(components)
    return Channel(name, subject, label, components, (si,) * k, (unit,) * k,
                   tuple(range(first_column, first_column + k)), index)


def _point_sections(
    reader: c3d.Reader, xyz: np.ndarray, frame: np.ndarray, rate: float, path: str
) -> list[Section]:
    """Trajectories and Model Outputs from the (n, points, 3) coordinates."""
    used = xyz.shape[1]
    labels = _strings(reader, "POINT:LABELS", used, "points (POINT:USED)", path)
    if labels is None:
        raise _error(path, f"no POINT:LABELS for the {used} points (POINT:USED)")
    where: dict[str, int] = {}
    for i, name in enumerate(labels):
        if not name:
            raise _error(path, f"POINT:LABELS: point {i + 1} has an empty label")
        if name in where:
            raise _error(path, f"POINT:LABELS: label {name!r} appears twice (points {where[name] + 1} and {i + 1})")
        where[name] = i
    kind: dict[str, tuple[str, str]] = {}  # label -> (unit, unit parameter) of a model output
    for group, unit_name in _MODEL_OUTPUT_TYPES:
        for name in _strings(reader, f"POINT:{group}", None, "labels", path) or ():
            if name not in where:
                continue  # a type list may name outputs that were not exported
            if name in kind:
                raise _error(path, f"POINT:{group}: {name!r} is also listed as a model output of another type ({kind[name][1]})")
            units = _strings(reader, f"POINT:{unit_name}", 1, "unit", path)
            if units is None:
                raise _error(path, f"POINT:{group} lists {name!r} but there is no POINT:{unit_name}")
            kind[name] = (units[0], f"POINT:{unit_name}")
    markers = [i for i, name in enumerate(labels) if name not in kind]
    outputs = [i for i, name in enumerate(labels) if name in kind]
    sections = []
    if markers:
        units = _strings(reader, "POINT:UNITS", 1, "unit", path)
        if units is None:
            raise _error(path, "no POINT:UNITS; the unit of the marker coordinates is not assumed")
        scale, si = _unit(units[0], "POINT:UNITS", path)
        if si != "m":
            raise _error(path, f"POINT:UNITS {units[0]!r} is not a length unit (mm, cm, m)")
        sections.append(_section("Trajectories", markers, labels, lambda _: (units[0], scale, si), xyz, frame, rate, path))
    if outputs:
        def output_unit(name: str) -> tuple[str, float, str]:
            unit, key = kind[name]
            return (unit, *_unit(unit, key, path))
        sections.append(_section("Model Outputs", outputs, labels, output_unit, xyz, frame, rate, path))
    return sections


def _section(
    title: str,
    indices: list[int],
    labels: list[str],
    unit_of: Callable[[str], tuple[str, float, str]],
    xyz: np.ndarray,
    frame: np.ndarray,
    rate: float,
    path: str,
) -> Section:
    """One section of the points ``indices``, each converted by ``unit_of(label)`` = (unit, scale, SI unit)."""
    channels: dict[str, Channel] = {}
    values = np.empty((xyz.shape[0], 3 * len(indices)))
    for k, i in enumerate(indices):
        unit, scale, si = unit_of(labels[i])
        channels[labels[i]] = _channel(labels[i], i + 1, unit, si, 3 * k, XYZ)
        values[:, 3 * k: 3 * k + 3] = xyz[:, i] * scale
    return Section(title, rate, frame.copy(), np.zeros_like(frame), values, channels, 0, path)


def _devices(reader: c3d.Reader, analog: np.ndarray, frame: np.ndarray, rate: float, path: str) -> Section:
    """The Devices section from the (n, channels, sub frames) analog samples, already scaled."""
    n, used, sub = analog.shape
    labels = _strings(reader, "ANALOG:LABELS", used, "analog channels (ANALOG:USED)", path)
    if labels is None:
        raise _error(path, f"no ANALOG:LABELS for the {used} analog channels (ANALOG:USED)")
    units = _strings(reader, "ANALOG:UNITS", used, "analog channels (ANALOG:USED)", path) or [""] * used
    values = analog.transpose(0, 2, 1).reshape(n * sub, used).copy()
    channels: dict[str, Channel] = {}
    for i, (name, unit) in enumerate(zip(labels, units)):
        if not name:
            raise _error(path, f"ANALOG:LABELS: channel {i + 1} has an empty label")
        if name in channels:
            raise _error(path, f"ANALOG:LABELS: label {name!r} appears twice (channels {channels[name].file_column} and {i + 1})")
        scale, si = _unit(unit, f"ANALOG:UNITS of {name!r}", path)
        values[:, i] *= scale
        channels[name] = _channel(name, i + 1, unit, si, i, None)
    return Section("Devices", rate, np.repeat(frame, sub), np.tile(np.arange(sub), n), values, channels, 0, path)


def _check_analog_transform(reader: c3d.Reader, path: str) -> None:
    """SCALE and OFFSET need one entry per channel (the library would fail on a broadcast)."""
    used = reader.analog_used
    for name in ("SCALE", "OFFSET"):
        param = reader.get(f"ANALOG:{name}")
        if param is not None and 0 < param.num_elements < used:
            raise _error(path, f"ANALOG:{name} has {param.num_elements} entries for {used} analog channels (ANALOG:USED)")


def read_c3d(path: str | os.PathLike[str]) -> ViconFile:
    """Read a C3D file into the sections a Nexus CSV export of the same trial has.

    Trajectories (markers, m), Model Outputs (points listed in POINT:ANGLES, FORCES, ...), and
    Devices (analog channels, SI, sub frames); see the module docstring. Raises
    :class:`ViconFormatError` naming the file for a file that is not C3D, truncated, or
    inconsistent (label counts, unknown units), ``OSError`` if it cannot be read.
    """
    p = os.fspath(path)
    with open(p, "rb") as fh:
        raw = fh.read()
    _check_header(raw, p)
    with _library_warnings(p), _library_errors(p, "on the header or parameters"):
        reader = c3d.Reader(io.BytesIO(raw))
        point_rate = _rate(reader.point_rate, "POINT:RATE", p)
        first, last = _first_frame(reader), int(reader.last_frame)
        n = last - first + 1
        if n < 0:
            raise _error(p, f"the last frame {last} comes before the first frame {first}")
        # Python ints: the library's counts are numpy uint16, which would wrap in the products below.
        used = int(reader.point_used)
        analogs = int(reader.analog_used)
        sub = int(reader.analog_per_frame) if analogs else 0
        _check_analog_transform(reader, p)
        # Checked before reading (and allocating): a word is 4 bytes in float storage, else 2.
        frame_bytes = (4 if reader.point_scale < 0 else 2) * (4 * used + analogs * sub)
        start = (int(reader.header.data_block) - 1) * _HEADER_BYTES
        if n * frame_bytes > len(raw) - start:
            raise _error(p, f"truncated: the {n} frames {first}..{last} its header declares need {n * frame_bytes} bytes of data from byte {start}, the file has {max(0, len(raw) - start)}")
    xyz = np.full((n, used, 3), np.nan)
    analog = np.full((n, analogs, sub), np.nan)
    with _library_warnings(p), _library_errors(p, "on the data"):
        # islice: the library counts the frames from its own first frame, which differs
        # from the specification's (low word + 65536 * high word) above frame 65535.
        for k, (_, points, samples) in enumerate(itertools.islice(reader.read_frames(copy=False), n)):
            ok = points[:, 3] >= 0  # residual -1: no point in this frame
            xyz[k, ok] = points[ok, :3]
            if analogs:
                analog[k] = samples
    frame = np.arange(first, first + n, dtype=np.int64)
    with _library_warnings(p), _library_errors(p, "on the labels or units"):
        sections = _point_sections(reader, xyz, frame, point_rate, p) if used else []
        if analogs:
            sections.append(_devices(reader, analog, frame, _rate(reader.analog_rate, "ANALOG:RATE", p), p))
    if not sections:
        raise _error(p, "the file holds no 3D points (POINT:USED 0) and no analog channels (ANALOG:USED 0)")
    return ViconFile(path=p, separator="", sections={s.title: s for s in sections})


def _pack(strings: list[str]) -> tuple[str, int]:
    """Strings padded to one width (at least 1), as a C3D string array stores them."""
    width = max(1, max(len(s) for s in strings))
    return "".join(s.ljust(width) for s in strings), width


def _to_write(data: ViconFile | Section, analogs: Section | None) -> tuple[Section, Section | None, Section | None]:
    """The marker, model-output and analog sections to write; refuses sections C3D would lose."""
    if isinstance(data, Section):
        return data, None, analogs
    if analogs is not None:
        raise ValueError(f"write_c3d: {data.path}: give analogs with a marker Section, not with a ViconFile (its Devices are written)")
    other = [t for t in data.sections if t not in ("Trajectories", "Model Outputs", "Devices")]
    if other:
        raise ValueError(f"write_c3d: {data.path}: sections {other} have no place in a C3D file (Trajectories, Model Outputs, Devices)")
    if "Trajectories" not in data.sections:
        raise ValueError(f"write_c3d: {data.path} has no Trajectories section; a C3D file needs its points' frames")
    return data.sections["Trajectories"], data.sections.get("Model Outputs"), data.sections.get("Devices")


def _output_types(outputs: Section) -> tuple[dict[str, list[str]], dict[str, str]]:
    """Model-output labels per C3D type list (ANGLES, ...) by their SI unit, and each type's unit.

    Units without a type of their own go to SCALARS; a type holds one unit (its *_UNITS)."""
    types: dict[str, list[str]] = {}
    units: dict[str, str] = {}
    for name, ch in outputs.channels.items():
        unit = ch.units[0]
        group = _TYPE_OF_UNIT.get(unit, "SCALARS")
        if units.setdefault(group, unit) != unit:
            raise ValueError(f"write_c3d: {outputs.path}: {outputs.title}: {name!r} in {unit!r} and another in {units[group]!r} would share POINT:{group}, which has one unit")
        types.setdefault(group, []).append(name)
    return types, units


def _point_frames(markers: Section, outputs: Section | None) -> np.ndarray:
    """The (n, points, 3) values in SI of the markers, then the model outputs; refuses what C3D
    cannot hold (missing frames, other components, outputs on other frames)."""
    for sec in (markers, outputs) if outputs is not None else (markers,):
        for name, ch in sec.channels.items():
            if ch.components != XYZ or len(set(ch.units)) != 1 or (sec is markers and ch.units[0] != "m"):
                raise ValueError(f"write_c3d: {sec.path}: {sec.title}: {name!r} has components {ch.components} in {ch.units}; a C3D point is X, Y, Z in one unit, m for a marker")
    if not markers.channels:
        raise ValueError(f"write_c3d: {markers.path}: {markers.title} has no channel")
    frame = markers.frame
    if markers.n_rows == 0 or (markers.sub_frame != 0).any() or (np.diff(frame) != 1).any():
        raise ValueError(f"write_c3d: {markers.path}: {markers.title}: a C3D file holds consecutive frames, one row each; these rows are not")
    if not 1 <= frame[0] <= 65534:
        # The library (0.6.0) reads TRIAL:ACTUAL_START_FIELD back wrong from frame 65535 on.
        raise ValueError(f"write_c3d: {markers.path}: first frame {frame[0]} outside 1..65534, which the c3d library writes right")
    columns = [markers.get(name) for name in markers.channels]
    if outputs is not None:
        if not (np.array_equal(outputs.frame, frame) and np.array_equal(outputs.sub_frame, markers.sub_frame) and outputs.rate == markers.rate):
            raise ValueError(f"write_c3d: {outputs.path}: {outputs.title}: not on the frames and rate of {markers.title}, as C3D points must be")
        columns += [outputs.get(name) for name in outputs.channels]
    return np.stack(columns, axis=1)


def _analog_frames(devices: Section, markers: Section) -> tuple[np.ndarray, list[str], list[str]]:
    """The (n, columns, sub frames) samples, their labels and SI units."""
    n, sub = markers.n_rows, devices.sub_frames
    aligned = (
        devices.n_rows == n * sub
        and np.array_equal(devices.frame, np.repeat(markers.frame, sub))
        and np.array_equal(devices.sub_frame, np.tile(np.arange(sub), n))
    )
    if not aligned:
        raise ValueError(f"write_c3d: {devices.path}: {devices.title}: need {sub} sub frames for each of the frames {markers.frame[0]}..{markers.frame[-1]} of the markers")
    if not np.isclose(devices.rate, sub * markers.rate, rtol=1e-9, atol=0):
        raise ValueError(f"write_c3d: {devices.path}: {devices.title}: rate {devices.rate} Hz is not {sub} sub frames x {markers.rate} Hz")
    labels, units, cols = [], [], []
    for name, ch in devices.channels.items():
        for comp, unit, col in zip(ch.components, ch.units, ch.columns):
            labels.append(name if len(ch.components) == 1 else f"{name}.{comp}")
            units.append(unit)
            cols.append(col)
    samples = devices.values[:, cols].reshape(n, sub, len(cols)).transpose(0, 2, 1)
    return samples, labels, units


def write_c3d(
    path: str | os.PathLike[str],
    data: ViconFile | Section,
    analogs: Section | None = None,
    point_units: str = "mm",
) -> None:
    """Write markers, model outputs and analog channels to a C3D file with the c3d library's ``Writer``.

    ``data``: a ViconFile (its Trajectories, optional Model Outputs and Devices; other sections
    are refused) or a Section of markers (X, Y, Z in m per channel, consecutive frames), with
    ``analogs`` a Devices-like Section (``sub_frames`` rows per marker frame, at ``sub_frames``
    times the marker rate). Points are stored as float32, markers in ``point_units`` (a length
    of the reader's unit table), model outputs in their SI unit, listed in POINT:ANGLES (rad),
    FORCES (N), MOMENTS (N.m), POWERS (W) or SCALARS (any other unit, one for all); a gap (any
    NaN) is a missing point (residual -1). Analog values are float32 in their SI units (scale 1,
    offset 0), labelled by channel name (``name.component`` for a channel of several
    components). Frame numbers are kept (TRIAL:ACTUAL_START_FIELD).
    :func:`read_c3d` reads the file back. Raises ``ValueError`` for what C3D cannot hold.
    """
    p = os.fspath(path)
    markers, outputs, devices = _to_write(data, analogs)
    scale, si = _UNITS.get(point_units, (0.0, ""))
    if si != "m":
        raise ValueError(f"write_c3d: point_units {point_units!r} is not a length unit of the table ({', '.join(k for k, v in _UNITS.items() if v[1] == 'm')})")
    xyz = _point_frames(markers, outputs)
    n, used = xyz.shape[:2]
    m = len(markers.channels)
    labels = list(markers.channels) + (list(outputs.channels) if outputs is not None else [])
    types, type_units = _output_types(outputs) if outputs is not None else ({}, {})
    if devices is not None:
        samples, alabels, aunits = _analog_frames(devices, markers)
    else:
        samples, alabels, aunits = np.empty((n, 0, 0)), [], []
    sub = samples.shape[2]
    with _library_warnings(p):
        writer = c3d.Writer(point_rate=markers.rate, analog_rate=sub * float(np.float32(markers.rate)),
                            point_scale=-1.0, point_units=point_units)
        writer.set_point_labels(labels)
        for group, unit_name in _MODEL_OUTPUT_TYPES:
            if group in types:
                writer.point_group.add_str(group, f"{group.lower()} among the points", *_pack(types[group]), len(types[group]))
                writer.point_group.add_str(unit_name, f"unit of the {group.lower()}", *_pack([type_units[group]]))
        writer.set_start_frame(int(markers.frame[0]))
        if alabels:
            writer.set_analog_labels(alabels)
            text, width = _pack(aunits)
            writer.analog_group.add_str("UNITS", "Analog units", text, width, len(aunits))
        frames = np.empty((n, 2), dtype=object)  # filled one by one: numpy would merge equal shapes
        missing = np.isnan(xyz).any(axis=2)
        stored = np.where(missing[:, :, None], 0.0, xyz)
        stored[:, :m] /= scale  # markers in point_units, model outputs in SI (their *_UNITS)
        for k in range(n):
            points = np.zeros((used, 5), dtype=np.float32)
            points[:, :3] = stored[k]
            points[missing[k], 3] = -1.0
            frames[k, 0], frames[k, 1] = points, samples[k]
        writer.add_frames(frames)
        buf = io.BytesIO()
        writer.write(buf)
    with open(p, "wb") as fh:
        fh.write(buf.getvalue())
