"""Synthetic motion capture: a walk and a marker layout -> a Vicon-format CSV.

The marker layout (:class:`MarkerLayout`) puts markers at the hip, knee and foot of each of
the four legs (outer left/right, inner left/right) at their lateral offsets, named
``Subject:{Hip,Knee,Foot}{O,I}{L,R}``; :func:`kw_mocap_node.planar.default_skeleton_map`
reads this layout. The walk is drawn in its own plane (x forward, z up), then turned about the
vertical by ``plane_rotation`` and moved to ``origin``, as a trial in a lab would be.
Noise (Gaussian, per coordinate) and gaps (runs of empty cells) are optional and seeded.
The walk itself is the model library's: :func:`simulate_walk` samples a
:class:`kw_walker.Walker` and takes the accelerations from its equations of motion.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from kw_mocap_node.planar import rotation_about_vertical
from kw_mocap_node.vicon.writer import write_vicon_csv

if TYPE_CHECKING:
    from kw_walker import WalkerParams

PAIR_LEGS: dict[str, tuple[str, str]] = {"inner": ("IL", "IR"), "outer": ("OL", "OR")}
"""The legs of each pair, as marker-name suffixes."""


@dataclass(frozen=True)
class MarkerLayout:
    """Where the synthetic markers sit: lateral half-widths (m) of the outer and inner legs."""

    subject: str = "Walker"
    outer_half_width: float = 0.12
    inner_half_width: float = 0.04


def pair_points(
    hip: np.ndarray, thigh: np.ndarray, shank: np.ndarray, thigh_length: float, shank_length: float
) -> dict[str, np.ndarray]:
    """Hip, knee and foot (n, 2) positions (x forward, z up) of a leg from its link angles."""
    knee = hip + thigh_length * np.column_stack([np.sin(thigh), -np.cos(thigh)])
    foot = knee + shank_length * np.column_stack([np.sin(shank), -np.cos(shank)])
    return {"Hip": hip, "Knee": knee, "Foot": foot}


def markers_from_angles(
    hip: np.ndarray,
    inner: np.ndarray,
    outer: np.ndarray,
    thigh_length: float,
    shank_length: float,
    layout: MarkerLayout = MarkerLayout(),
    plane_rotation: float = 0.0,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> dict[str, np.ndarray]:
    """Marker positions (name -> (n, 3), m, Vicon axes with Z up) of the whole walker.

    ``hip``: (n, 2) hip position in the walking plane; ``inner``/``outer``: (n, 2) thigh and
    shank angles of each pair (model convention). The data are turned by ``-plane_rotation``
    about the vertical, so that :func:`kw_mocap_node.planar.project` finds ``plane_rotation``.
    """
    out: dict[str, np.ndarray] = {}
    widths = {"inner": layout.inner_half_width, "outer": layout.outer_half_width}
    for pair, angles in (("inner", inner), ("outer", outer)):
        pts = pair_points(hip, angles[:, 0], angles[:, 1], thigh_length, shank_length)
        for side, sign in zip(PAIR_LEGS[pair], (1.0, -1.0)):
            for part, p in pts.items():
                xyz = np.column_stack([p[:, 0], np.full(len(p), sign * widths[pair]), p[:, 1]])
                out[f"{layout.subject}:{part}{side}"] = rotation_about_vertical(xyz, -plane_rotation) + np.asarray(origin)
    return out


def corrupt(
    markers: Mapping[str, np.ndarray],
    noise: float = 0.0,
    gap_rate: float = 0.0,
    gap_length: int = 3,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Add Gaussian noise (std ``noise`` m per coordinate) and gaps to marker trajectories.

    Gaps: each marker, at each frame, starts a gap of ``gap_length`` frames with probability
    ``gap_rate``. Returns new arrays; the inputs are not changed.
    """
    if noise < 0 or not 0 <= gap_rate <= 1 or gap_length < 1:
        raise ValueError(f"corrupt: need noise >= 0, 0 <= gap_rate <= 1, gap_length >= 1; got {noise}, {gap_rate}, {gap_length}")
    rng = np.random.default_rng(seed)
    out = {}
    for name, p in markers.items():
        q = np.array(p, dtype=float, copy=True)
        if noise:
            q += rng.normal(0.0, noise, q.shape)
        if gap_rate:
            starts = np.flatnonzero(rng.random(len(q)) < gap_rate)
            for s in starts:
                q[s: s + gap_length] = np.nan
        out[name] = q
    return out


def write_markers(
    path: str | os.PathLike[str], rate: float, markers: Mapping[str, np.ndarray], decimals: int = 6
) -> None:
    """Write marker trajectories as a Nexus-style Trajectories CSV (mm)."""
    write_vicon_csv(path, rate, markers=markers, decimals=decimals)


@dataclass
class SimulatedWalk:
    """A simulated walk sampled at a fixed rate.

    ``q``, ``dq``: (n, 3) model angles and rates per sample (the library's dense output);
    ``ddq``: (n, 3) their exact accelerations (the library's equations of motion at each sampled
    state, in its phase); ``unlocked``: (n,) True in the three-link phase; ``stance``: (n,)
    LegPair value; ``foot``: (n, 2) stance-foot position (x forward, z up); ``events``:
    (time, kind) with kind "knee_strike" or "heel_strike"; ``fell``: the walk ended in a fall.
    """

    time: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    unlocked: np.ndarray
    stance: np.ndarray
    foot: np.ndarray
    events: list[tuple[float, str]]
    params: "WalkerParams"
    fell: bool = False

    def hip(self) -> np.ndarray:
        """(n, 2) hip position: the stance foot plus the library's hip point relative to it."""
        from kw_walker import points

        return self.foot + points(self.q, self.params)["hip"]

    def pair_angles(self) -> tuple[np.ndarray, np.ndarray]:
        """(inner, outer): (n, 2) thigh and shank angles of each pair."""
        from kw_contract.joints import LegPair, inner_outer

        st = np.column_stack([self.q[:, 0], self.q[:, 0]])
        sw = self.q[:, 1:3]
        inner, outer = np.empty_like(sw), np.empty_like(sw)
        for pair in LegPair:
            rows = self.stance == int(pair)
            inner[rows], outer[rows] = inner_outer(st[rows], sw[rows], pair)
        return inner, outer


def thesis_fixed_point() -> np.ndarray:
    """The thesis's printed fixed point (q1, q2, q3, dq1, dq2, dq3) right after a heel strike (knee straight)."""
    from kw_walker import PRINTED_FIXED_POINT

    q1, q2, d1, d2 = PRINTED_FIXED_POINT
    return np.array([q1, q2, q2, d1, d2, d2])


def simulate_walk(
    params: "WalkerParams | None" = None,
    y0: Sequence[float] | None = None,
    duration: float = 2.0,
    rate: float = 1000.0,
    unlocked: bool = True,
    stance: int = 0,
    stop_at_knee_strike: bool = False,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> SimulatedWalk:
    """Simulate the kneed walker from ``y0`` (default :func:`thesis_fixed_point`) with the model library.

    The library's :class:`~kw_walker.Walker` (accurate integrator with
    tolerances ``rtol``/``atol``, events located to machine precision) is run one walking step
    at a time, and its dense output sampled at ``k / rate`` (k = 0, 1, ...) up to ``duration``;
    the pair ``stance`` (a LegPair value) stands first, with the knee free if ``unlocked``.
    The walk ends at ``duration``, at a fall (``fell``; no samples after it) or, with
    ``stop_at_knee_strike``, at the first knee strike. A state the library refuses (a
    hyperextended knee, the hip at the ground, ...) raises its ValueError.
    """
    from kw_walker import (EventType, LegPair, Phase, SimConfig, Walker, WalkerParams, WalkerState, accelerations,
                           points)

    if not (duration >= 0 and rate > 0):
        raise ValueError(f"simulate_walk: need duration >= 0 s and rate > 0 Hz, got {duration}, {rate}")
    y = thesis_fixed_point() if y0 is None else np.asarray(y0, dtype=float)
    if y.shape != (6,):
        raise ValueError(f"simulate_walk: y0 must be (q1, q2, q3, dq1, dq2, dq3), got shape {y.shape}")
    walker = Walker(params or WalkerParams(), SimConfig(rtol=rtol, atol=atol),
                    WalkerState(tuple(y[:3]), tuple(y[3:]), Phase.UNLOCKED if unlocked else Phase.LOCKED),
                    stance=LegPair(stance))
    grid = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    grid = grid[grid <= duration + 1e-12]
    chunks: list[tuple[np.ndarray, ...]] = []
    events: list[tuple[float, str]] = []
    foot = np.zeros(2)
    done, fell = False, False
    first = 0
    while not done:
        # One step per call keeps the dense output held by the walker short on long walks.
        step_events = walker.run_steps(1, t_max=duration)
        t_end = walker.time
        for e in step_events:
            if e.type is EventType.FALL:
                fell, done, t_end = True, True, e.time
            elif e.type in (EventType.KNEE_STRIKE, EventType.HEEL_STRIKE):
                events.append((e.time, e.type.value))
                if e.type is EventType.KNEE_STRIKE and stop_at_knee_strike:
                    done, t_end = True, e.time
                    break
        stop = first + int(np.searchsorted(grid[first:], t_end + 1e-12, side="right"))
        if stop > first:
            s = walker.sample(grid[first:stop])
            keep = np.array([ph in (Phase.UNLOCKED, Phase.LOCKED) for ph in s.phase])
            chunks.append((s.t[keep], s.q[keep], s.dq[keep],
                           np.array([ph is Phase.UNLOCKED for ph in s.phase])[keep],
                           np.array([int(pair) for pair in s.stance], dtype=np.int8)[keep],
                           np.tile(foot, (int(keep.sum()), 1))))
            first = stop
        heels = [e for e in step_events if e.type is EventType.HEEL_STRIKE]
        if done or not heels or t_end >= duration - 1e-12:
            break
        # The swing foot lands and becomes the stance foot (the core moves its foot the same way).
        h = heels[-1]
        foot = np.array(h.stance_foot) + points(np.array(h.q_minus), walker.params)["swing_foot"][0]
    if chunks:
        t, q, dq, unl, st, ft = (np.concatenate(c) for c in zip(*chunks))
    else:
        t, q, dq, unl, st, ft = (np.empty((0,) + shape) for shape in ((), (3,), (3,), (), (), (2,)))
        unl, st = unl.astype(bool), st.astype(np.int8)
    # The dense output carries q3 and dq3 on their own: make the locked knee exactly straight.
    q[~unl, 2], dq[~unl, 2] = q[~unl, 1], dq[~unl, 1]
    ddq = accelerations(q, dq, unl, walker.params)
    return SimulatedWalk(t, q, dq, ddq, unl, st, ft, events, walker.params, fell)


def walk_markers(
    walk: SimulatedWalk, layout: MarkerLayout = MarkerLayout(), plane_rotation: float = 0.2822,
    origin: tuple[float, float, float] = (0.5, -1.0, 0.0),
) -> dict[str, np.ndarray]:
    """Marker trajectories (Vicon axes, m) of a simulated walk."""
    inner, outer = walk.pair_angles()
    return markers_from_angles(walk.hip(), inner, outer, walk.params.lt, walk.params.ls, layout, plane_rotation, origin)


def write_synthetic_csv(
    path: str | os.PathLike[str],
    rate: float = 100.0,
    duration: float = 2.0,
    noise: float = 0.0,
    gap_rate: float = 0.0,
    gap_length: int = 3,
    seed: int = 0,
    params: "WalkerParams | None" = None,
    plane_rotation: float = 0.2822,
    decimals: int = 6,
) -> SimulatedWalk:
    """Simulate a walk, sample it at ``rate``, add noise and gaps, write a Vicon CSV; return the walk."""
    walk = simulate_walk(params, duration=duration, rate=rate)
    markers = corrupt(walk_markers(walk, plane_rotation=plane_rotation), noise, gap_rate, gap_length, seed)
    write_markers(path, rate, markers, decimals=decimals)
    return walk


LAB_SUBJECT = "KW2"
"""Subject name of :func:`write_lab_export` (a lab's own, not the default layout's)."""
LAB_PARTS = {"Hip": "HIP", "Knee": "KNEE", "Foot": "TOE"}
LAB_LEGS = {"OL": "L_OUT", "OR": "R_OUT", "IL": "L_IN", "IR": "R_IN"}


def lab_marker_name(default_name: str) -> str:
    """The lab export's name of a default-layout marker, e.g. ``Walker:KneeOL`` -> ``KW2:KNEE_L_OUT``."""
    label = default_name.split(":", 1)[-1]
    part, leg = label[:-2], label[-2:]
    return f"{LAB_SUBJECT}:{LAB_PARTS[part]}_{LAB_LEGS[leg]}"


def write_lab_export(
    path: str | os.PathLike[str], rate: float = 100.0, duration: float = 2.0, gap_rate: float = 0.01, seed: int = 0,
) -> SimulatedWalk:
    """A Nexus export as a lab writes one: the walker's markers under the lab's own names
    (:func:`lab_marker_name`), a second subject (a static calibration wand of five markers, listed
    first), and gaps; the default skeleton map does not fit it. Returns the walk."""
    walk = simulate_walk(duration=duration, rate=rate)
    walker = {lab_marker_name(k): v for k, v in walk_markers(walk).items()}
    n = walk.time.size
    wand = {f"Wand:W{i}": np.tile([0.1 * i, 2.0, 0.0], (n, 1)) for i in range(1, 6)}
    write_markers(path, rate, corrupt({**wand, **walker}, gap_rate=gap_rate, seed=seed))
    return walk
