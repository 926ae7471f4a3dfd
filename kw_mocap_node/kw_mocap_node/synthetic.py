"""Synthetic motion capture: a walk and a marker layout -> a Vicon-format CSV.

The marker layout (:class:`MarkerLayout`) puts markers at the hip, knee and foot of each of
the four legs (outer left/right, inner left/right) at their lateral offsets, named
``Subject:{Hip,Knee,Foot}{O,I}{L,R}``; :func:`kw_mocap_node.planar.default_skeleton_map`
reads this layout. The walk is drawn in its own plane (x forward, z up), then turned about the
vertical by ``plane_rotation`` and moved to ``origin``, as a trial in a lab would be.
Noise (Gaussian, per coordinate) and gaps (runs of empty cells) are optional and seeded.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np

from kw_mocap_node.planar import rotation_about_vertical
from kw_mocap_node.vicon.writer import write_vicon_csv

if TYPE_CHECKING:
    from kw_sim_node.walker.params import WalkerParams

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


THESIS_FIXED_POINT: tuple[float, ...] = (0.1877, -0.2884, -0.2884, -1.1014, -0.0399, -0.0399)
"""The thesis's printed fixed point (q1, q2, q3, dq1, dq2, dq3) right after a heel strike."""


@dataclass
class SimulatedWalk:
    """A simulated walk sampled at a fixed rate.

    ``q``, ``dq``, ``ddq``: (n, 3) model angles and their exact derivatives per sample;
    ``unlocked``: (n,) True in the three-link phase; ``stance``: (n,) LegPair value;
    ``foot``: (n, 2) stance-foot position (x forward, z up); ``events``: (time, kind) with
    kind "knee_strike" or "heel_strike"; ``fell``: the walk ended in a fall.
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
        """(n, 2) hip position."""
        L = self.params.L
        return self.foot + L * np.column_stack([-np.sin(self.q[:, 0]), np.cos(self.q[:, 0])])

    def pair_angles(self) -> tuple[np.ndarray, np.ndarray]:
        """(inner, outer): (n, 2) thigh and shank angles of each pair."""
        from kw_sim_node.joints import LegPair

        st = np.column_stack([self.q[:, 0], self.q[:, 0]])
        sw = self.q[:, 1:3]
        inner_stands = (self.stance == int(LegPair.INNER))[:, None]
        return np.where(inner_stands, st, sw), np.where(inner_stands, sw, st)


def simulate_walk(
    params: "WalkerParams | None" = None,
    y0: Sequence[float] = THESIS_FIXED_POINT,
    duration: float = 2.0,
    rate: float = 1000.0,
    unlocked: bool = True,
    stance: int = 0,
    stop_at_knee_strike: bool = False,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> SimulatedWalk:
    """Simulate the kneed walker from ``y0`` with the model library's equations and collision maps.

    Accurate integration (DOP853, events located to solver precision) of the unlocked and
    locked phases; the knee strike when q3 - q2 crosses zero upwards, the heel strike when the
    swing foot reaches the slope ahead of the stance foot in the locked phase. A bent-knee
    landing or the hip below the feet ends the walk (``fell``). Samples at ``k / rate``.
    """
    from scipy.integrate import solve_ivp

    from kw_sim_node.walker import dynamics as D
    from kw_sim_node.walker.params import WalkerParams

    p = params or WalkerParams()
    pa = p.as_array()
    k = D.constants(pa)
    t_samples = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    n = t_samples.size
    Q = np.full((n, 3), np.nan)
    DQ = np.full((n, 3), np.nan)
    DDQ = np.full((n, 3), np.nan)
    UNL = np.zeros(n, dtype=bool)
    ST = np.zeros(n, dtype=np.int8)
    FOOT = np.full((n, 2), np.nan)
    events: list[tuple[float, str]] = []
    y = np.array(y0, dtype=float)
    phase = D.UNLOCKED if unlocked else D.LOCKED
    foot = np.zeros(2)
    t = 0.0
    fell = False

    def f(_t: float, yy: np.ndarray, ph: int) -> np.ndarray:
        dy = np.empty(6)
        D.rhs(ph, yy, k, dy)
        return dy

    def knee(_t: float, yy: np.ndarray, ph: int) -> float:
        return yy[2] - yy[1]

    knee.terminal, knee.direction = True, 1.0

    def heel(_t: float, yy: np.ndarray, ph: int) -> float:
        return D.foot_height(yy[:3], k)[0]

    heel.terminal, heel.direction = True, -1.0

    while t < duration - 1e-12:
        evs = [knee] if phase == D.UNLOCKED else [heel]
        sol = solve_ivp(f, (t, duration), y, method="DOP853", args=(phase,), events=evs,
                        dense_output=True, rtol=rtol, atol=atol)
        t_end = sol.t[-1]
        mask = (t_samples >= t - 1e-12) & (t_samples <= t_end + 1e-12)
        idx = np.flatnonzero(mask & np.isnan(Q[:, 0]))
        for i in idx:
            yi = sol.sol(t_samples[i])
            if phase == D.LOCKED:
                yi[2], yi[5] = yi[1], yi[4]
            acc = np.empty(3)
            (D.accel_unlocked if phase == D.UNLOCKED else D.accel_locked)(yi, k, acc)
            Q[i], DQ[i], DDQ[i] = yi[:3], yi[3:], acc
            UNL[i] = phase == D.UNLOCKED
            ST[i] = stance
            FOOT[i] = foot
        if sol.status != 1:
            break
        t = float(sol.t_events[0][0])
        y = np.array(sol.y_events[0][0])
        if phase == D.UNLOCKED:
            y = D.knee_strike(y, pa)
            phase = D.LOCKED
            events.append((t, "knee_strike"))
            if stop_at_knee_strike:
                break
        else:
            if D.foot_height(y[:3], k)[1] <= 0.0:
                fell = True
                break
            # The swing foot lands: it becomes the stance foot.
            hip = foot + p.L * np.array([-np.sin(y[0]), np.cos(y[0])])
            foot = hip + p.lt * np.array([np.sin(y[1]), -np.cos(y[1])]) + p.ls * np.array([np.sin(y[2]), -np.cos(y[2])])
            y = D.heel_strike(y, pa)
            phase = D.UNLOCKED
            stance = 1 - stance
            events.append((t, "heel_strike"))
        if np.cos(y[0]) <= 0:
            fell = True
            break
    keep = np.isfinite(Q[:, 0])
    return SimulatedWalk(t_samples[keep], Q[keep], DQ[keep], DDQ[keep], UNL[keep], ST[keep], FOOT[keep], events, p, fell)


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
