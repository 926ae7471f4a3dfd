"""Derivatives, resampling, and the walker's segments (the frames between two collisions) and
events found in motion-capture data.

Derivatives follow the thesis (section 4.3): differences of the positions over the frame time,
low-pass filtered without phase lag (Butterworth, ``scipy.signal.sosfiltfilt``, default cutoff
10 Hz), then differences of those again, filtered again. The first differences sit half-way
between frames; averaging neighbours puts them back on the frames ("resampling so that all
three vectors correspond to the same time instants"), so q, dq and ddq are all given at the
frame times. With the filter off this is the central difference, exact to O(dt^2).

Velocities jump at the collisions (knee strike, heel strike), so a filter run across one would
smear the jump into both phases; :func:`differentiate` therefore works on each continuous
stretch between ``breaks`` separately, and :func:`planar_kinematics` breaks at the events that
:func:`detect_segments` finds, and at every hole in the frame numbers (frames missing from the
export altogether, :attr:`PlanarKinematics.holes`): a difference taken across a hole with the
frame time would be wrong by the hole's length.

Segments and events are found from the angles only: the swing pair's knee flexion (thigh minus shank angle)
rises above ``bend_tol`` and falls back below ``lock_tol`` (the knee strike); in the locked phase
the heel strike is where ``q_stance + q_swing + 2 slope`` crosses zero going down (the condition
of the model), after which the pairs swap.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np
from scipy.signal import butter, sosfiltfilt

from kw_contract.frames import Geometry, step_along_slope
from kw_contract.joints import LegPair, joint_positions, stance_swing
from kw_walker import PRESETS
from kw_mocap_node.planar import LINK_INDEX, PlanarData

DEFAULT_CUTOFF_HZ = 10.0
"""The thesis's low-pass cutoff (section 4.3)."""

DEFAULT_SLOPE: float = PRESETS["default"].slope
"""The ramp angle (rad) the heel-strike detection assumes unless told: the model's default preset's."""

KNEE_STRIKE = "knee_strike"
HEEL_STRIKE = "heel_strike"
UNLOCKED = "unlocked"
LOCKED = "locked"


@lru_cache(maxsize=32)
def _butter(order: int, wn: float) -> np.ndarray:
    return butter(order, wn, output="sos")


def lowpass(x: np.ndarray, rate: float, cutoff: float | None, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0; ``cutoff`` None or 0 returns ``x`` unchanged.

    The filter runs forwards and backwards (``sosfiltfilt``), so its effective order is
    ``2 * order`` and it adds no delay. Raises ValueError if the cutoff is not below the
    Nyquist frequency.
    """
    if not cutoff:
        return np.asarray(x, dtype=float)
    nyq = 0.5 * rate
    if not 0 < cutoff < nyq:
        raise ValueError(f"lowpass: cutoff {cutoff} Hz must lie in (0, {nyq}) Hz (half the rate {rate} Hz)")
    sos = _butter(order, cutoff / nyq)
    n = x.shape[0]
    padlen = min(3 * (2 * len(sos) + 1), n - 1)
    if n < 2:
        return np.asarray(x, dtype=float)
    return sosfiltfilt(sos, x, axis=0, padlen=padlen)


def finite_runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True in the boolean array ``ok``."""
    m = np.concatenate(([False], ok, [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def differentiate(
    q: np.ndarray,
    rate: float,
    cutoff: float | None = DEFAULT_CUTOFF_HZ,
    breaks: Sequence[int] = (),
    order: int = 2,
    min_frames: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives of ``q`` (frames along axis 0) at the frame times.

    Each column is split at ``breaks`` (frame indices where a new continuous stretch starts)
    and at NaN; each stretch of at least ``min_frames`` frames is differentiated on its own
    (shorter ones give NaN). At a stretch's first and last frame the derivatives are
    extrapolated linearly from the inside (second-order one-sided differences when unfiltered).
    """
    q = np.asarray(q, dtype=float)
    flat = q.reshape(q.shape[0], -1)
    dq = np.full_like(flat, np.nan)
    ddq = np.full_like(flat, np.nan)
    dt = 1.0 / rate
    cuts = sorted({0, flat.shape[0], *[int(b) for b in breaks if 0 < b < flat.shape[0]]})
    for c in range(flat.shape[1]):
        for a, b in zip(cuts[:-1], cuts[1:]):
            seg = flat[a:b, c]
            for s, e in finite_runs(np.isfinite(seg)):
                if e - s < max(min_frames, 3):
                    continue
                x = seg[s:e]
                v_mid = lowpass(np.diff(x) / dt, rate, cutoff, order)
                acc = lowpass(np.diff(v_mid) / dt, rate, cutoff, order)
                v = np.empty(e - s)
                v[1:-1] = 0.5 * (v_mid[:-1] + v_mid[1:])
                # Ends: linear extrapolation of the half-step velocities and of the
                # accelerations (second-order one-sided differences without the filter).
                v[0] = 1.5 * v_mid[0] - 0.5 * v_mid[1]
                v[-1] = 1.5 * v_mid[-1] - 0.5 * v_mid[-2]
                w = np.empty(e - s)
                w[1:-1] = acc
                w[0] = 2.0 * acc[0] - acc[1] if acc.size > 1 else acc[0]
                w[-1] = 2.0 * acc[-1] - acc[-2] if acc.size > 1 else acc[-1]
                dq[a + s:a + e, c] = v
                ddq[a + s:a + e, c] = w
    return dq.reshape(q.shape), ddq.reshape(q.shape)


def resample(time: np.ndarray, values: np.ndarray, new_time: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` (rows at ``time``) onto ``new_time``.

    NaN outside the data's time span and next to gaps (an interval with a NaN end is NaN).
    """
    time = np.asarray(time, dtype=float)
    new_time = np.asarray(new_time, dtype=float)
    v = np.asarray(values, dtype=float)
    flat = v.reshape(v.shape[0], -1)
    out = np.full((new_time.size, flat.shape[1]), np.nan)
    if time.size < 2:
        return out.reshape((new_time.size,) + v.shape[1:])
    if np.any(np.diff(time) <= 0):
        raise ValueError("resample: time must be strictly increasing")
    idx = np.clip(np.searchsorted(time, new_time, side="right") - 1, 0, time.size - 2)
    frac = (new_time - time[idx]) / (time[idx + 1] - time[idx])
    inside = (new_time >= time[0]) & (new_time <= time[-1])
    res = flat[idx] * (1 - frac)[:, None] + flat[idx + 1] * frac[:, None]
    exact = np.isclose(frac, 0.0)
    res[exact] = flat[idx[exact]]
    out[inside] = res[inside]
    return out.reshape((new_time.size,) + v.shape[1:])


@dataclass(frozen=True)
class GaitEvent:
    """A knee strike or heel strike found in the data.

    ``index`` is the first frame (row) after the event; ``time`` the crossing time interpolated
    between frames; ``leg_pair`` the pair that struck (swing pair at a knee strike, landing pair
    at a heel strike).
    """

    kind: str
    index: int
    time: float
    leg_pair: LegPair


@dataclass(frozen=True)
class Segment:
    """The frames ``[start, stop)`` between two collisions: one stance pair, and one phase of the
    model (``kind``: :data:`UNLOCKED`, the knee free, or :data:`LOCKED`)."""

    kind: str
    stance: LegPair
    start: int
    stop: int
    t_start: float
    t_stop: float

    @property
    def frames(self) -> int:
        """Number of frames in the segment."""
        return self.stop - self.start


def _pair(q: np.ndarray, pair: LegPair) -> tuple[np.ndarray, np.ndarray]:
    if pair is LegPair.INNER:
        return q[:, LINK_INDEX["inner_thigh"]], q[:, LINK_INDEX["inner_shank"]]
    return q[:, LINK_INDEX["outer_thigh"]], q[:, LINK_INDEX["outer_shank"]]


def _crossing_time(t: np.ndarray, y: np.ndarray, k: int, level: float) -> float:
    """Time where y crosses ``level`` between rows k-1 and k (linear)."""
    if k == 0 or not math.isfinite(y[k - 1]) or y[k - 1] == y[k]:
        return float(t[k])
    f = (level - y[k - 1]) / (y[k] - y[k - 1])
    return float(t[k - 1] + min(max(f, 0.0), 1.0) * (t[k] - t[k - 1]))


def detect_segments(
    planar: PlanarData,
    slope: float = DEFAULT_SLOPE,
    lock_tol: float = 0.01,
    bend_tol: float = 0.05,
    initial_stance: LegPair | None = None,
) -> tuple[list[Segment], list[GaitEvent]]:
    """The segments, swing (knee unlocked) and locked, and the knee-strike and heel-strike events.

    ``lock_tol`` (rad): a knee with flexion at or below it is straight; ``bend_tol`` (rad): a
    swing knee must first bend beyond it before a knee strike counts. ``initial_stance``: the pair
    standing at the first frame; by default the pair whose knee stays straighter over the
    first step. Frames with NaN angles are skipped over (no event is found inside a gap).
    """
    q, t = planar.q, planar.time
    n = q.shape[0]
    if n == 0:
        return [], []
    flex = {p: _pair(q, p)[0] - _pair(q, p)[1] for p in LegPair}
    if initial_stance is None:
        # The swing pair is the one whose knee bends first.
        first = {}
        for p in LegPair:
            hit = np.flatnonzero(flex[p] > bend_tol)
            first[p] = int(hit[0]) if hit.size else n
        initial_stance = LegPair.INNER if first[LegPair.OUTER] <= first[LegPair.INNER] else LegPair.OUTER
    stance = initial_stance

    # q_stance + q_swing is the same sum for either stance pair.
    hs = _pair(q, LegPair.INNER)[0] + _pair(q, LegPair.OUTER)[0] + 2.0 * slope
    thigh = {p: _pair(q, p)[0] for p in LegPair}

    # Start locked if the heel strike signal crosses before the swing knee bends.
    sw_flex = flex[stance.other()]
    s = hs
    bend_at = np.flatnonzero(sw_flex > bend_tol)
    ahead = _pair(q, stance.other())[0] > _pair(q, stance)[0]
    cross_at = np.flatnonzero((s[1:] <= 0) & (s[:-1] > 0) & ahead[1:]) + 1
    phase = LOCKED if (cross_at.size and (not bend_at.size or cross_at[0] < bend_at[0])) else UNLOCKED
    armed = phase == UNLOCKED and bool(sw_flex[0] > bend_tol)
    segments: list[Segment] = []
    events: list[GaitEvent] = []
    start = 0
    for k in range(1, n):
        sw = stance.other()
        if phase == UNLOCKED:
            f = flex[sw][k]
            if not math.isfinite(f):
                continue
            if f > bend_tol:
                armed = True
            elif armed and f <= lock_tol:
                tk = _crossing_time(t, flex[sw], k, lock_tol)
                events.append(GaitEvent(KNEE_STRIKE, k, tk, sw))
                segments.append(Segment(UNLOCKED, stance, start, k, float(t[start]), tk))
                phase, start, armed = LOCKED, k, False
        else:
            sig = hs
            a, b = sig[k - 1], sig[k]
            ahead = thigh[sw][k] > thigh[stance][k]
            if math.isfinite(a) and math.isfinite(b) and a > 0 >= b and ahead:
                tk = _crossing_time(t, sig, k, 0.0)
                events.append(GaitEvent(HEEL_STRIKE, k, tk, sw))
                segments.append(Segment(LOCKED, stance, start, k, float(t[start]), tk))
                stance, phase, start, armed = sw, UNLOCKED, k, False
    segments.append(Segment(phase, stance, start, n, float(t[start]), float(t[-1])))
    return segments, events


def model_angles(planar: PlanarData, segments: Sequence[Segment], values: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The model's (q1, q2, q3) per frame and the stance pair per frame.

    q1 is the stance pair's leg (the mean of its thigh and shank angles, equal when straight),
    q2 and q3 the swing pair's thigh and shank. ``values``: (n, 5) link values to map instead
    of the angles (e.g. their derivatives; the map is linear).
    """
    v = planar.q if values is None else values
    out = np.full((v.shape[0], 3), np.nan)
    stance = np.zeros(v.shape[0], dtype=np.int8)
    for seg in segments:
        sl = slice(seg.start, seg.stop)
        (st_t, st_s), (sw_t, sw_s) = stance_swing(_pair(v[sl], LegPair.INNER), _pair(v[sl], LegPair.OUTER), seg.stance)
        out[sl, 0] = 0.5 * (st_t + st_s)
        out[sl, 1] = sw_t
        out[sl, 2] = sw_s
        stance[sl] = int(seg.stance)
    return out, stance


@dataclass
class PlanarKinematics:
    """Per-frame planar kinematics of a trial: what the replay node publishes.

    ``q``, ``dq``, ``ddq``: (n, 5) link angles and derivatives (rad, rad/s, rad/s^2) in
    :data:`kw_mocap_node.planar.LINKS` order; ``model_q`` etc.: (n, 3) the model's angles of
    each frame's segment; ``stance``: (n,) LegPair value per frame.
    """

    time: np.ndarray
    frame: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    model_q: np.ndarray
    model_dq: np.ndarray
    model_ddq: np.ndarray
    stance: np.ndarray
    segments: list[Segment]
    events: list[GaitEvent]
    plane_rotation: float
    rate: float
    source: str
    cutoff: float | None
    holes: list[tuple[int, int]]
    """Inclusive ranges of frame numbers missing from the export (each one splits the derivatives)."""
    slope: float
    """The ramp angle (rad) the heel strikes were found with."""

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def swing_segments(self, min_frames: int = 5) -> list[Segment]:
        """The knee-unlocked segments (swing phases) of at least ``min_frames`` frames."""
        return [p for p in self.segments if p.kind == UNLOCKED and p.frames >= min_frames]


def planar_kinematics(
    planar: PlanarData,
    cutoff: float | None = DEFAULT_CUTOFF_HZ,
    slope: float = DEFAULT_SLOPE,
    lock_tol: float = 0.01,
    bend_tol: float = 0.05,
    initial_stance: LegPair | None = None,
) -> PlanarKinematics:
    """Segments, events and filtered derivatives of projected data (see the module docstring)."""
    segments, events = detect_segments(planar, slope, lock_tol, bend_tol, initial_stance)
    after_hole = np.flatnonzero(np.diff(planar.frame) > 1) + 1
    holes = [(int(planar.frame[i - 1]) + 1, int(planar.frame[i]) - 1) for i in after_hole]
    breaks = [e.index for e in events] + after_hole.tolist()
    dq, ddq = differentiate(planar.q, planar.rate, cutoff, breaks)
    mq, stance = model_angles(planar, segments)
    mdq, _ = model_angles(planar, segments, dq)
    mddq, _ = model_angles(planar, segments, ddq)
    return PlanarKinematics(
        time=planar.time, frame=planar.frame, q=planar.q, dq=dq, ddq=ddq,
        model_q=mq, model_dq=mdq, model_ddq=mddq, stance=stance, segments=segments, events=events,
        plane_rotation=planar.plane_rotation, rate=planar.rate, source=planar.source, cutoff=cutoff,
        holes=holes, slope=slope,
    )


def joint_angles(kin: PlanarKinematics) -> np.ndarray:
    """(n, 4) joint positions per frame in ``kw_contract.joints.JOINT_NAMES`` order (rad): what
    ``mocap/joint_states`` carries (NaN where a link is missing)."""
    return np.array([joint_positions(q, LegPair(int(s))) for q, s in zip(kin.model_q, kin.stance)]).reshape(-1, 4)


def stance_foot_places(kin: PlanarKinematics, geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """(n,) the step of each frame (the heel strikes before it) and (n,) the stance foot's distance
    down the slope (m, from the first stance foot).

    The capture measures angles, not where the feet are, so the feet are put where the walker's
    geometry and the angles say: at each heel strike the stance foot moves by the landing foot's
    distance from the standing one along the slope, extrapolated to the strike's time from the two
    frames before it (the collision changes the feet's velocities: a line across it would not
    hold). A step with a link missing before it moves no foot.
    """
    positions = joint_angles(kin)
    steps = np.zeros(len(kin), dtype=np.int64)
    places = np.zeros(len(kin))
    for event in kin.events:
        k = event.index
        if event.kind != HEEL_STRIKE or not 0 < k < len(kin):
            continue
        stance = int(kin.stance[k - 1])
        step = step_along_slope(geometry, positions[k - 1], stance)
        if k >= 2 and kin.stance[k - 2] == stance:
            earlier = step_along_slope(geometry, positions[k - 2], stance)
            step += (step - earlier) * (event.time - kin.time[k - 1]) / (kin.time[k - 1] - kin.time[k - 2])
        steps[k:] += 1
        if math.isfinite(step):
            places[k:] += step
    return steps, places
