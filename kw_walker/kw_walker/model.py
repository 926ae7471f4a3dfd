"""The hybrid walker as Python objects: configuration, the live :class:`Walker`, the step map.

The compiled core (:mod:`.core`, through :mod:`.kernels`) does the work; this module holds the state between calls,
turns the core's buffers into :class:`Event` objects and dense-output samples, validates
states, and supplies the terrain heights.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from .pairs import LegPair
from . import _layout as L
from . import kernels as K
from .params import MODELS, WalkerParams, validate

K.load()  # the kernels chosen, and compiled if the JIT runs them, while the process imports

__all__ = [
    "SimConfig", "Phase", "EventType", "FallReason", "Event", "Samples", "WalkerState", "Walker",
    "Terrain", "FlatTerrain", "RandomTerrain", "ProfileTerrain", "state_from_reduced", "reduced_from_state",
    "energies", "POINT_NAMES", "points", "down_slope", "accelerations", "StepMapper", "StepResult", "INTEGRATORS",
    "SCUFF_POLICIES", "KNEE_MODES",
]

INTEGRATORS = ("accurate", "thesis")
SCUFF_POLICIES = ("ignore", "fall")
KNEE_MODES = ("passive", "clutch")


@dataclass(frozen=True)
class SimConfig:
    """How to simulate: model, integrator and their settings (shared by every entry point)."""

    model: str = "kneed"
    integrator: str = "accurate"
    scuff: str = "ignore"
    knee_mode: str = "passive"
    rtol: float = 1e-11
    atol: float = 1e-12
    thesis_dt: float = 1e-3
    thesis_dt_min: float = 1e-20
    phase_time_limit: float = 5.0

    def __post_init__(self) -> None:
        for name, value, allowed in (("model", self.model, MODELS), ("integrator", self.integrator, INTEGRATORS),
                                     ("scuff", self.scuff, SCUFF_POLICIES), ("knee_mode", self.knee_mode, KNEE_MODES)):
            if value not in allowed:
                raise ValueError(f"SimConfig.{name}: {value!r} is not one of {allowed}")
        for name in ("rtol", "atol", "thesis_dt", "thesis_dt_min", "phase_time_limit"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"SimConfig.{name}: must be a positive number, got {v!r}")

    def int_array(self, clutch: Sequence[bool] = (True, True), record: bool = False) -> np.ndarray:
        """The core's integer configuration vector."""
        c = np.zeros(L.N_CFGI, dtype=np.int64)
        c[L.C_METHOD] = INTEGRATORS.index(self.integrator)
        c[L.C_MODEL] = MODELS.index(self.model)
        c[L.C_SCUFF] = SCUFF_POLICIES.index(self.scuff)
        c[L.C_KNEE] = KNEE_MODES.index(self.knee_mode)
        c[L.C_RECORD] = int(record)
        c[L.C_CLUTCH0] = int(bool(clutch[0]))
        c[L.C_CLUTCH1] = int(bool(clutch[1]))
        return c

    def float_array(self) -> np.ndarray:
        """The core's float configuration vector."""
        f = np.empty(L.N_CFGF)
        f[L.F_RTOL], f[L.F_ATOL] = self.rtol, self.atol
        f[L.F_DT], f[L.F_DTMIN] = self.thesis_dt, self.thesis_dt_min
        f[L.F_TMAX] = self.phase_time_limit
        return f


class Phase(str, Enum):
    """Phase of the hybrid model."""

    UNLOCKED = "unlocked"
    LOCKED = "locked"
    FALLEN = "fallen"
    CAPPED = "capped"


_PHASES = {L.UNLOCKED: Phase.UNLOCKED, L.LOCKED: Phase.LOCKED, L.FALLEN: Phase.FALLEN, L.CAPPED: Phase.CAPPED}
_PHASE_CODE = {v: k for k, v in _PHASES.items()}


class EventType(str, Enum):
    """Kinds of event reported by :meth:`Walker.advance`."""

    KNEE_STRIKE = "knee_strike"
    KNEE_CAP = "knee_cap"
    HEEL_STRIKE = "heel_strike"
    FALL = "fall"
    SCUFF = "scuff"


_EVENT_TYPES = {L.EV_KNEE_STRIKE: EventType.KNEE_STRIKE, L.EV_KNEE_CAP: EventType.KNEE_CAP,
                L.EV_HEEL_STRIKE: EventType.HEEL_STRIKE, L.EV_FALL: EventType.FALL, L.EV_SCUFF: EventType.SCUFF}


class FallReason(str, Enum):
    """Why the walker fell."""

    NONE = "none"
    BENT_KNEE_HEEL_STRIKE = "bent_knee_heel_strike"
    SCUFF = "scuff"
    FELL_FORWARD = "fell_forward"
    FELL_BACKWARD = "fell_backward"
    TIMEOUT = "phase_time_limit"
    KNEE_BUCKLED = "knee_buckled"


_REASONS = {L.R_NONE: FallReason.NONE, L.R_BENT_KNEE: FallReason.BENT_KNEE_HEEL_STRIKE, L.R_SCUFF: FallReason.SCUFF,
            L.R_FORWARD: FallReason.FELL_FORWARD, L.R_BACKWARD: FallReason.FELL_BACKWARD,
            L.R_TIMEOUT: FallReason.TIMEOUT, L.R_BUCKLE: FallReason.KNEE_BUCKLED}


@dataclass(frozen=True)
class Event:
    """One discrete event, at its exact time.

    ``pair`` is the stance pair before the event; ``q_minus``/``dq_minus`` and
    ``q_plus``/``dq_plus`` are the model angles and rates just before and after it (after a heel
    strike already swapped: the new stance leg is q1). ``energy_lost`` is the kinetic energy the
    collision dissipates (J, 0 for non-collisions). ``stance_foot`` is the world (x, y) of the
    stance foot of ``pair`` at the event, m (:func:`down_slope` gives its place on the slope).
    """

    type: EventType
    time: float
    pair: LegPair
    step: int
    q_minus: tuple[float, float, float]
    dq_minus: tuple[float, float, float]
    q_plus: tuple[float, float, float]
    dq_plus: tuple[float, float, float]
    energy_lost: float
    reason: FallReason = FallReason.NONE
    stance_foot: tuple[float, float] = (0.0, 0.0)

    def as_dict(self) -> dict:
        """JSON-friendly form (states as {"q1".."dq3"})."""
        return {
            "type": self.type.value, "time": self.time, "pair": self.pair.name.lower(), "step": self.step,
            "minus": state_dict(self.q_minus, self.dq_minus), "plus": state_dict(self.q_plus, self.dq_plus),
            "energy_lost": self.energy_lost, "reason": self.reason.value,
        }


def state_dict(q: Sequence[float], dq: Sequence[float]) -> dict[str, float]:
    """{"q1","q2","q3","dq1","dq2","dq3"} of a state."""
    return {"q1": float(q[0]), "q2": float(q[1]), "q3": float(q[2]),
            "dq1": float(dq[0]), "dq2": float(dq[1]), "dq3": float(dq[2])}


@dataclass(frozen=True)
class WalkerState:
    """A continuous state (model angles, rad; rates, rad/s) and its phase."""

    q: tuple[float, float, float]
    dq: tuple[float, float, float]
    phase: Phase = Phase.UNLOCKED

    @classmethod
    def from_mapping(cls, data: Mapping[str, float], phase: Phase | str = Phase.UNLOCKED) -> "WalkerState":
        """From {"q1","q2","q3","dq1","dq2","dq3"}; ValueError naming a missing or bad key."""
        keys = ("q1", "q2", "q3", "dq1", "dq2", "dq3")
        missing = [k for k in keys if k not in data]
        if missing:
            raise ValueError(f"state: missing key(s) {missing}")
        extra = sorted(set(data) - set(keys) - {"phase"})
        if extra:
            raise ValueError(f"state: unknown key(s) {extra}; expected {list(keys)}")
        vals = []
        for k in keys:
            v = data[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"state: key {k!r} must be a number, got {v!r}")
            vals.append(float(v))
        return cls(tuple(vals[:3]), tuple(vals[3:]), Phase(data.get("phase", phase)))

    def as_dict(self) -> dict[str, float]:
        """{"q1".."dq3"} (the phase is not part of the JSON state)."""
        return state_dict(self.q, self.dq)


@dataclass
class Samples:
    """Dense-output samples: t (N,), q (N, 3), dq (N, 3), energies (N,) in J, stance pair and phase per sample."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    kinetic: np.ndarray
    potential: np.ndarray
    stance: list[LegPair]
    phase: list[Phase]

    @property
    def total(self) -> np.ndarray:
        """Kinetic plus potential energy (J)."""
        return self.kinetic + self.potential


# ----------------------------------------------------------------------------- terrain

class Terrain:
    """Vertical offsets (m) of successive footsteps from the nominal slope line (positive = up)."""

    def heights(self, first: int, n: int) -> np.ndarray:
        """Heights of footsteps first .. first+n-1 (footstep 0 is the initial stance foot)."""
        raise NotImplementedError


@dataclass(frozen=True)
class FlatTerrain(Terrain):
    """The plain slope."""

    def heights(self, first: int, n: int) -> np.ndarray:
        """All zeros."""
        return np.zeros(n)


@dataclass(frozen=True)
class RandomTerrain(Terrain):
    """Independent normal footstep heights with standard deviation ``sigma`` (m), seeded; footstep 0 is 0."""

    sigma: float
    seed: int = 0

    def heights(self, first: int, n: int) -> np.ndarray:
        """Heights from a counter-based stream, so any window is reproducible on its own."""
        out = np.empty(n)
        for i in range(n):
            idx = first + i
            out[i] = 0.0 if idx == 0 else np.random.default_rng([self.seed, idx]).normal(0.0, self.sigma)
        return out


@dataclass(frozen=True)
class ProfileTerrain(Terrain):
    """Heights read from a file: one number per line (footstep 1, 2, ...; '#' comments); flat after the end."""

    values: tuple[float, ...]

    @classmethod
    def load(cls, path: str | Path) -> "ProfileTerrain":
        """Read a profile; ValueError names the file and line of a bad entry."""
        vals: list[float] = []
        for lineno, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            try:
                v = float(text)
            except ValueError:
                raise ValueError(f"{path}:{lineno}: expected a footstep height in m, got {text!r}") from None
            if not math.isfinite(v):
                raise ValueError(f"{path}:{lineno}: footstep height must be finite, got {text!r}")
            vals.append(v)
        return cls(tuple(vals))

    def heights(self, first: int, n: int) -> np.ndarray:
        """Profile values (0 for footstep 0 and past the end)."""
        out = np.zeros(n)
        for i in range(n):
            idx = first + i
            if 1 <= idx <= len(self.values):
                out[i] = self.values[idx - 1]
        return out


# ----------------------------------------------------------------------------- reduced coordinates

def state_from_reduced(x: Sequence[float], slope: float) -> np.ndarray:
    """Full state y just after heel strike from x = (interleg angle, dq1, dq2), both feet on the slope."""
    a, d1, d2 = x
    return np.array([0.5 * a - slope, -0.5 * a - slope, -0.5 * a - slope, d1, d2, d2], dtype=np.float64)


def reduced_from_state(y: Sequence[float]) -> np.ndarray:
    """x = (q1 - q2, dq1, dq2) of a state."""
    return np.array([y[0] - y[1], y[3], y[4]], dtype=np.float64)


def energies(q: np.ndarray, dq: np.ndarray, params: WalkerParams, foot_y: np.ndarray | float = 0.0
             ) -> tuple[np.ndarray, np.ndarray]:
    """Kinetic and potential energy (J) of states q, dq (N, 3); potential relative to the datum y = 0
    with the stance foot at height foot_y."""
    p = params.as_array()
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    dq = np.atleast_2d(np.asarray(dq, dtype=np.float64))
    fy = np.broadcast_to(np.asarray(foot_y, dtype=np.float64), (q.shape[0],))
    ke = np.array([K.kinetic_energy(np.ascontiguousarray(q[i]), np.ascontiguousarray(dq[i]), p) for i in range(q.shape[0])])
    pe = np.array([K.potential_energy(np.ascontiguousarray(q[i]), p, float(fy[i])) for i in range(q.shape[0])])
    return ke, pe


POINT_NAMES: tuple[str, ...] = ("stance_shank_mass", "stance_thigh_mass", "hip", "swing_thigh_mass",
                                 "swing_shank_mass", "swing_knee", "swing_foot")
"""The walker's named points (thesis Fig. 3-1), in the order of the rows of ``dynamics.point_kinematics``."""


def points(q: np.ndarray, params: WalkerParams) -> dict[str, np.ndarray]:
    """Positions (N, 2) of the named points (:data:`POINT_NAMES`) for angles q (N, 3), m, relative
    to the stance foot, x forward and y up (the true vertical)."""
    p = params.as_array()
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    r = np.array([K.point_kinematics(np.ascontiguousarray(qi), p)[0] for qi in q]).reshape(-1, len(POINT_NAMES), 2)
    return {name: r[:, i] for i, name in enumerate(POINT_NAMES)}


def down_slope(point: Sequence[float], slope: float) -> float:
    """Distance down the slope (m) of a point at world (x, y) (x forward, y up, the true vertical),
    measured from the origin along the nominal slope line: e.g. a foot from :attr:`Event.stance_foot`."""
    return float(point[0] * math.cos(slope) - point[1] * math.sin(slope))


def slope_point(position: float, height: float, slope: float) -> tuple[float, float]:
    """The world (x, y) of the point ``position`` m along the slope (as :func:`down_slope`
    measures it) and ``height`` m above the nominal slope line (vertical, as terrain heights)."""
    along = position + height * math.sin(slope)
    return along * math.cos(slope), height - along * math.sin(slope)


def accelerations(q: np.ndarray, dq: np.ndarray, unlocked: np.ndarray, params: WalkerParams) -> np.ndarray:
    """Accelerations ddq (N, 3) of states q, dq (N, 3) from the equations of motion of each state's
    phase: three links (knee free) where ``unlocked`` (N,) is true, else two (knee locked)."""
    k = K.constants(params.as_array())
    y = np.ascontiguousarray(np.hstack([np.atleast_2d(q), np.atleast_2d(dq)]), dtype=np.float64)
    out = np.empty((y.shape[0], 3))
    for i, (yi, free) in enumerate(zip(y, np.broadcast_to(unlocked, (y.shape[0],)))):
        (K.accel_unlocked if free else K.accel_locked)(yi, k, out[i])
    return out


# ----------------------------------------------------------------------------- the live walker

_SEG_CAP = 2048
_EV_CAP = 64
_TERRAIN_CHUNK = 32


class Walker:
    """A walker that is advanced in time, for live simulation and for scripts.

    State: ``q``, ``dq`` (model angles of the current stance leg, swing thigh, swing shank),
    ``phase``, ``stance`` (the LegPair standing), ``step`` (heel strikes so far), ``time``,
    ``stance_foot`` (the stance foot's distance down the slope, m). ``advance(t_end)`` integrates
    to ``t_end`` and returns the events in between; ``sample(times)`` evaluates the dense output
    of the span just advanced. In ``clutch`` knee mode, :meth:`set_clutch` sets each pair's clutch.
    """

    def __init__(self, params: WalkerParams, config: SimConfig, state: WalkerState | Mapping[str, float], *,
                 stance: LegPair = LegPair.INNER, terrain: Terrain | None = None) -> None:
        """A walker of ``params`` simulated as ``config`` says, put in ``state`` with ``stance`` standing.

        The state is always given: :func:`kw_walker.analysis.walker_at_fixed_point` builds a
        walker at the fixed point of its configuration (a Newton solve, so never implicit).
        """
        self.config = config
        self.params = validate(params, model=self.config.model)
        self.terrain = terrain or FlatTerrain()
        self._p = self.params.as_array()
        self._k = K.constants(self._p)
        self._cfgf = self.config.float_array()
        self._clutch = [True, True]
        self._segs_buf = np.empty((_SEG_CAP, L.N_SEG))
        self._evs_buf = np.empty((_EV_CAP, L.N_EV))
        self._span: np.ndarray = np.empty((0, L.N_SEG))
        self._first_pair = LegPair(stance)
        self.reset(state, stance=stance)

    # -- state -----------------------------------------------------------------------------
    def reset(self, state: WalkerState | Mapping[str, float], *, stance: LegPair | None = None, time: float = 0.0) -> None:
        """Put the walker in ``state`` (stance foot at the origin, footstep 0) after validating it.

        ValueError with the reason for a state that is not physically valid: non-finite values,
        the hip at or below the ground or the stance leg past horizontal, a hyperextended knee,
        a locked phase with a bent knee, the swing foot below the ground under the ``fall``
        scuffing policy, or a phase that is not a starting phase.
        """
        if isinstance(state, Mapping):
            state = WalkerState.from_mapping(state)
        y = np.array([*state.q, *state.dq], dtype=np.float64)
        self._validate(y, state.phase)
        phase = state.phase
        if self.config.model == "compass":
            phase = Phase.LOCKED
        self._st = np.zeros(L.N_STATE)
        self._st[L.S_Y:L.S_Y + 6] = y
        self._st[L.S_T] = float(time)
        self._st[L.S_TPH] = float(time)
        self._st[L.S_PHASE] = _PHASE_CODE[phase]
        stance = self._first_pair if stance is None else LegPair(stance)
        self._pair0 = stance  # core stance id 0 is this pair
        self._st[L.S_H] = 1e-3
        self._terrain_next = 1
        self._terrain_window = self.terrain.heights(1, _TERRAIN_CHUNK)
        self._st[L.S_ZCUR] = 0.0
        self._st[L.S_ZPREV] = 0.0
        self._span = np.empty((0, L.N_SEG))

    def validate_state(self, state: WalkerState | Mapping[str, float]) -> None:
        """Raise ValueError with the reason if ``state`` could not be passed to :meth:`reset`."""
        if isinstance(state, Mapping):
            state = WalkerState.from_mapping(state)
        self._validate(np.array([*state.q, *state.dq], dtype=np.float64), state.phase)

    def _validate(self, y: np.ndarray, phase: Phase) -> None:
        if not np.all(np.isfinite(y)):
            raise ValueError("state: every angle and rate must be finite")
        if phase not in (Phase.UNLOCKED, Phase.LOCKED):
            raise ValueError(f"state: phase must be 'unlocked' or 'locked', got {phase.value!r}")
        q1, q2, q3 = y[:3]
        s = self.params.slope
        if abs(q1) >= 0.5 * math.pi or math.cos(q1 + s) <= 0.0:
            raise ValueError(f"state: q1 = {q1:.6g} rad puts the hip at or below the ground (need |q1| < pi/2 and |q1 + slope| < pi/2)")
        if q2 - q3 < -1e-12:
            raise ValueError(f"state: knee hyperextended (q2 - q3 = {q2 - q3:.3g} rad < 0; the knee cap forbids it)")
        if (phase is Phase.LOCKED or self.config.model == "compass") and (abs(q2 - q3) > 1e-12 or abs(y[4] - y[5]) > 1e-12):
            raise ValueError("state: a locked knee needs q3 = q2 and dq3 = dq2")
        d, _ahead = K.foot_height(y[:3], self._k)
        if self.config.scuff == "fall" and d < -1e-9:
            raise ValueError(f"state: the swing foot is {-d:.3g} m below the ground (scuff policy 'fall')")

    @property
    def q(self) -> np.ndarray:
        """Model angles (q1, q2, q3), rad."""
        return self._st[0:3].copy()

    @property
    def dq(self) -> np.ndarray:
        """Model rates, rad/s."""
        return self._st[3:6].copy()

    @property
    def phase(self) -> Phase:
        """Current phase."""
        return _PHASES[int(self._st[L.S_PHASE])]

    @property
    def fallen(self) -> bool:
        """True once the walker fell (the state is then frozen)."""
        return self.phase is Phase.FALLEN

    @property
    def stance(self) -> LegPair:
        """The pair in stance."""
        return self._pair(int(self._st[L.S_STANCE]))

    @property
    def step(self) -> int:
        """Heel strikes since the last reset."""
        return int(self._st[L.S_STEP])

    @property
    def time(self) -> float:
        """Simulation time, s."""
        return float(self._st[L.S_T])

    @property
    def stance_foot(self) -> float:
        """The stance foot's distance down the slope from the start, m."""
        return down_slope(self.stance_foot_xy, self.params.slope)

    @property
    def stance_foot_xy(self) -> tuple[float, float]:
        """The stance foot's world (x, y), m: x horizontal forward, y up, from the first stance foot."""
        return float(self._st[L.S_FX]), float(self._st[L.S_FY])

    def energy(self) -> tuple[float, float]:
        """(kinetic, potential) energy now, J; potential relative to the initial stance foot's height."""
        ke, pe = energies(self.q, self.dq, self.params, self._st[L.S_FY])
        return float(ke[0]), float(pe[0])

    def _pair(self, core_id: int) -> LegPair:
        return self._pair0 if core_id == 0 else self._pair0.other()

    # -- clutch (knee_mode 'clutch') -------------------------------------------------------------
    def set_clutch(self, pair: LegPair, engaged: bool) -> None:
        """Engage or release a pair's knee clutch (clutch mode); effective from the current time.

        Releasing the stance pair's clutch makes the stance knee buckle (a fall at the next
        advance); releasing the swing pair's clutch while its knee is locked frees the knee at the cap.
        """
        core_id = 0 if LegPair(pair) is self._pair0 else 1
        self._clutch[core_id] = bool(engaged)
        if self.config.knee_mode != "clutch" or self.fallen:
            return
        stance_id = int(self._st[L.S_STANCE])
        ph = int(self._st[L.S_PHASE])
        if core_id == 1 - stance_id:
            y = self._st[0:6].copy()
            if not engaged and ph == L.LOCKED:
                self._st[L.S_PHASE] = L.CAPPED if K.flex_acceleration(y, self._k) < 0.0 else L.UNLOCKED
                self._st[L.S_TPH] = self._st[L.S_T]
            elif engaged and ph == L.CAPPED:
                self._st[L.S_PHASE] = L.LOCKED

    # -- integration ------------------------------------------------------------------------------
    def advance(self, t_end: float, *, dense: bool = True) -> list[Event]:
        """Integrate to ``t_end`` (s); return the events in (time, t_end].

        With the accurate integrator the walker ends exactly at t_end; with the thesis integrator
        at the first Euler grid point at or after it. After a fall, time moves on, the state stays.
        ``dense=False`` keeps no dense output (:meth:`sample` then refuses): the integration skips
        the interpolation coefficients of every step it does not need for an event.
        """
        return self._run(float(t_end), -1, dense)

    def run_steps(self, n: int, t_max: float = math.inf, *, dense: bool = True) -> list[Event]:
        """Integrate until n more heel strikes (or a fall, or t_max); return the events.

        ``dense`` as for :meth:`advance`.
        """
        return self._run(t_max, int(n), dense)

    def _run(self, t_end: float, heels: int, dense: bool) -> list[Event]:
        if not math.isfinite(t_end) and heels < 0:
            raise ValueError("advance: t_end must be finite")
        events: list[Event] = []
        spans: list[np.ndarray] = []
        # Read the configuration at every call: a caller may swap ``config`` (same model) between calls.
        cfgi = self.config.int_array(self._clutch, record=dense)
        self._cfgf = self.config.float_array()
        if self.config.knee_mode == "clutch" and not self.fallen and not self._clutch[int(self._st[L.S_STANCE])]:
            evs = self._evs_buf
            n = K._fall(self._st, evs, 0, L.R_BUCKLE, float(self._st[L.S_T]), self._st[0:6].copy())
            events.extend(self._events(evs[:n]))
        remaining = heels
        while True:
            status, n_seg, n_ev, used = K.run(self._st, cfgi, self._cfgf, self._p, self._k, self._terrain_window,
                                              t_end, remaining, self._segs_buf, self._evs_buf)
            if n_seg:
                spans.append(self._segs_buf[:n_seg].copy())
            new = self._events(self._evs_buf[:n_ev])
            events.extend(new)
            if remaining >= 0:
                remaining -= sum(1 for e in new if e.type is EventType.HEEL_STRIKE)
            if used:
                self._terrain_window = np.concatenate([self._terrain_window[used:],
                                                       self.terrain.heights(self._terrain_next + len(self._terrain_window), used)])
                self._terrain_next += used
            if status in (L.ST_SEGFULL, L.ST_EVFULL, L.ST_TERRAIN):
                continue
            break
        if self.fallen and math.isfinite(t_end) and self._st[L.S_T] < t_end:
            # Time moves on with the state frozen: a constant segment keeps sample() defined.
            if dense:
                row = np.zeros(L.N_SEG)
                row[L.G_T0], row[L.G_H], row[L.G_TEND] = self._st[L.S_T], t_end - self._st[L.S_T], t_end
                row[L.G_FX], row[L.G_FY] = self._st[L.S_FX], self._st[L.S_FY]
                row[L.G_STANCE], row[L.G_PHASE] = self._st[L.S_STANCE], L.FALLEN
                row[L.G_Y0:L.G_Y0 + 6] = self._st[0:6]
                spans.append(row[None, :])
            self._st[L.S_T] = t_end
        self._span = np.concatenate(spans) if spans else np.empty((0, L.N_SEG))
        return events

    def _events(self, rows: np.ndarray) -> list[Event]:
        out = []
        for r in rows.tolist():  # Python floats at once: one conversion per buffer, not per field
            out.append(Event(
                type=_EVENT_TYPES[int(r[L.E_TYPE])], time=r[L.E_T], pair=self._pair(int(r[L.E_STANCE])),
                step=int(r[L.E_STEP]), q_minus=tuple(r[L.E_YM:L.E_YM + 3]), dq_minus=tuple(r[L.E_YM + 3:L.E_YM + 6]),
                q_plus=tuple(r[L.E_YP:L.E_YP + 3]), dq_plus=tuple(r[L.E_YP + 3:L.E_YP + 6]), energy_lost=r[L.E_LOSS],
                reason=_REASONS[int(r[L.E_REASON])], stance_foot=(r[L.E_FX], r[L.E_FY]),
            ))
        return out

    def sample(self, times: Iterable[float] | np.ndarray) -> Samples:
        """States and energies at ``times`` inside the span of the last advance, from its dense output.

        At an event time the post-event state is returned. ValueError for a time outside the span.
        """
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        span = self._span
        if span.shape[0] == 0:
            raise ValueError("sample: the last advance integrated nothing or kept no dense output (dense=False)")
        t0, t1 = span[0, L.G_T0], span[-1, L.G_TEND]
        bad = (t < t0 - 1e-12) | (t > t1 + 1e-12)
        if np.any(bad):
            raise ValueError(f"sample: time {t[bad][0]!r} outside the span just advanced [{t0!r}, {t1!r}]")
        idx = np.clip(np.searchsorted(span[:, L.G_T0], t, side="right") - 1, 0, span.shape[0] - 1)
        y = np.empty((t.size, 6))
        tmp = np.empty(6)
        for n, (i, ti) in enumerate(zip(idx, t)):
            row = span[i]
            h = row[L.G_H]
            x = 0.0 if h == 0.0 else min(max((ti - row[L.G_T0]) / h, 0.0), (row[L.G_TEND] - row[L.G_T0]) / h)
            K.dense_eval(np.ascontiguousarray(row[L.G_Y0:L.G_Y0 + 6]),
                         np.ascontiguousarray(row[L.G_F:].reshape(L.N_POW, 6)), x, tmp)
            y[n] = tmp
        ke, pe = energies(y[:, :3], y[:, 3:], self.params, span[idx, L.G_FY])
        return Samples(t=t, q=y[:, :3], dq=y[:, 3:], kinetic=ke, potential=pe,
                       stance=[self._pair(int(s)) for s in span[idx, L.G_STANCE]],
                       phase=[_PHASES[int(ph)] for ph in span[idx, L.G_PHASE]])


# ----------------------------------------------------------------------------- the step map

@dataclass
class StepResult:
    """Outcome of one walking step from a post-heel-strike state."""

    ok: bool
    y: np.ndarray
    """State just after the next heel strike (swapped), or the state at the fall."""
    events: np.ndarray = field(repr=False)
    """Raw core event rows."""

    @property
    def fall_reason(self) -> FallReason:
        """Why it fell (NONE if it walked)."""
        falls = [r for r in self.events if int(r[L.E_TYPE]) == L.EV_FALL]
        return _REASONS[int(falls[0][L.E_REASON])] if falls else FallReason.NONE


class StepMapper:
    """Fast repeated steps for analyses (no dense output); reuses its buffers."""

    def __init__(self, params: WalkerParams, config: SimConfig) -> None:
        self.params = validate(params, model=config.model)
        self.config = config
        self._p = params.as_array()
        self._k = K.constants(self._p)
        self._cfgi = config.int_array(record=False)
        self._cfgf = config.float_array()
        self._segs = np.empty((1, L.N_SEG))
        self._evs = np.empty((_EV_CAP, L.N_EV))
        self._terrain = np.zeros(2)
        self._st = np.zeros(L.N_STATE)

    def step(self, y0: np.ndarray, dz_next: float = 0.0, dz_prev: float = 0.0) -> StepResult:
        """One walking step from y0 (just after heel strike, knee free) to just after the next heel strike."""
        st = self._st
        st[:] = 0.0
        st[0:6] = y0
        st[L.S_PHASE] = L.LOCKED if self.config.model == "compass" else L.UNLOCKED
        st[L.S_H] = 1e-3
        st[L.S_ZPREV] = dz_prev
        self._terrain[0] = dz_next
        status, _ns, n_ev, _u = K.run(st, self._cfgi, self._cfgf, self._p, self._k, self._terrain, math.inf, 1,
                                      self._segs, self._evs)
        ok = status == L.ST_HEELS and int(st[L.S_PHASE]) != L.FALLEN
        return StepResult(ok=ok, y=st[0:6].copy(), events=self._evs[:n_ev].copy())
