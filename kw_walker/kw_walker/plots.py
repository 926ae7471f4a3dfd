"""Figures of the walking gait: the limit cycle of one thigh (thesis Fig. 3-3) and the energies
over a run (Fig. 3-4), as PNG files (matplotlib, Agg backend). Each function also returns the
plotted data and a JSON-friendly summary, so the numbers behind a figure can be checked.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .analysis import default_state
from .figures import pyplot, save_figure
from .model import EventType, SimConfig, Walker, WalkerState, energies
from .pairs import LegPair
from .params import WalkerParams

__all__ = ["LimitCycle", "limit_cycle", "plot_limit_cycle", "EnergyTrace", "energy_trace", "plot_energy"]


@dataclass
class LimitCycle:
    """Angle and rate of one leg's thigh over whole strides, with the collision jumps.

    ``t``, ``angle``, ``rate`` run in time order; at each collision two consecutive entries share
    the time and the angle (the pre- and post-collision rate): the vertical jumps of Fig. 3-3.
    ``jumps`` lists (event type, time, angle, rate before, rate after).
    """

    pair: LegPair
    t: np.ndarray
    angle: np.ndarray
    rate: np.ndarray
    jumps: list[tuple[str, float, float, float, float]]

    def as_dict(self) -> dict:
        """JSON-friendly summary."""
        return {"pair": self.pair.name.lower(), "duration": float(self.t[-1] - self.t[0]), "samples": int(self.t.size),
                "angle_range": [float(self.angle.min()), float(self.angle.max())],
                "rate_range": [float(self.rate.min()), float(self.rate.max())],
                "jumps": [{"type": k, "time": t, "angle": a, "rate_minus": r0, "rate_plus": r1}
                          for k, t, a, r0, r1 in self.jumps]}


def _leg(q: np.ndarray, dq: np.ndarray, standing: bool) -> tuple[float, float]:
    # The stance leg is one straight link (q1); the swing thigh is q2.
    return (float(q[0]), float(dq[0])) if standing else (float(q[1]), float(dq[1]))


def limit_cycle(params: WalkerParams, config: SimConfig, state: WalkerState | None = None, strides: int = 1,
                pair: LegPair = LegPair.OUTER, rate_hz: float = 2000.0) -> LimitCycle:
    """The thigh of ``pair`` (which swings first: the walker starts standing on the other pair)
    over ``strides`` strides (two steps each) from ``state`` (default: the fixed point).

    ValueError if the walker falls before the strides are done.
    """
    stance = pair.other()
    w = Walker(params, config, default_state(params, config) if state is None else state, stance=stance)
    events = w.run_steps(2 * strides, t_max=1e3)
    if w.fallen:
        raise ValueError(f"limit cycle: the walker fell at t = {w.time:.4f} s before {strides} stride(s)")
    ev_t = np.array([e.time for e in events])
    times = np.arange(0.0, w.time, 1.0 / rate_hz)
    times = times[np.min(np.abs(times[:, None] - ev_t[None, :]), axis=1) > 1e-9] if ev_t.size else times
    s = w.sample(times)  # the end point is the last heel strike's post-collision state, added below
    rows = [(t, 1, *_leg(s.q[i], s.dq[i], s.stance[i] is pair)) for i, t in enumerate(s.t)]
    jumps = []
    for e in events:
        if e.type not in (EventType.KNEE_STRIKE, EventType.HEEL_STRIKE):
            continue
        a0, r0 = _leg(np.array(e.q_minus), np.array(e.dq_minus), e.pair is pair)
        after = e.pair.other() if e.type is EventType.HEEL_STRIKE else e.pair
        a1, r1 = _leg(np.array(e.q_plus), np.array(e.dq_plus), after is pair)
        rows.append((e.time, 0, a0, r0))
        rows.append((e.time, 2, a1, r1))
        jumps.append((e.type.value, e.time, a0, r0, r1))
    rows.sort(key=lambda r: (r[0], r[1]))
    arr = np.array([(r[0], r[2], r[3]) for r in rows])
    return LimitCycle(pair=pair, t=arr[:, 0], angle=arr[:, 1], rate=arr[:, 2], jumps=jumps)


def plot_limit_cycle(cycle: LimitCycle, path: str | Path, title: str | None = None) -> Path:
    """Fig. 3-3: rate against angle of the thigh; the collisions are the vertical jumps."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.8), dpi=120)
    ax.plot(cycle.angle, cycle.rate, color="#08519c", linewidth=1.3)
    for kind, marker, label in (("knee_strike", "o", "knee strike"), ("heel_strike", "s", "heel strike")):
        pts = [(a, r0, r1) for k, _t, a, r0, r1 in cycle.jumps if k == kind]
        if pts:
            a, r0, r1 = map(np.array, zip(*pts))
            ax.plot(a, r0, marker, color="#e6550d", markersize=4, label=f"{label} (before)")
            ax.plot(a, r1, marker, mfc="none", color="#e6550d", markersize=5, label=f"{label} (after)")
    ax.set_xlabel(r"thigh angle $q$ (rad)")
    ax.set_ylabel(r"thigh rate $\dot q$ (rad/s)")
    ax.set_title(title or f"Limit cycle of the {cycle.pair.name.lower()} pair's thigh", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


@dataclass
class EnergyTrace:
    """Kinetic, potential and total energy (J) at times t over a run, and the collisions' losses.

    ``datum`` "initial": potential energy relative to the initial stance foot (the total is
    constant between collisions and drops at each); "stance": relative to the current stance
    foot, as in the thesis (the potential energy steps up at each foot transfer).
    """

    t: np.ndarray
    kinetic: np.ndarray
    potential: np.ndarray
    datum: str
    collisions: list[tuple[str, float, float]]
    """(type, time, energy lost J)."""

    @property
    def total(self) -> np.ndarray:
        """Kinetic plus potential (J)."""
        return self.kinetic + self.potential

    def as_dict(self) -> dict:
        """JSON-friendly summary."""
        tot = self.total
        return {"datum": self.datum, "duration": float(self.t[-1]), "samples": int(self.t.size),
                "total_start": float(tot[0]), "total_end": float(tot[-1]),
                "collision_losses": float(sum(c[2] for c in self.collisions)),
                "collisions": [{"type": k, "time": t, "energy_lost": l} for k, t, l in self.collisions]}


def energy_trace(params: WalkerParams, config: SimConfig, state: WalkerState | None = None, duration: float = 5.0,
                 rate_hz: float = 1000.0, datum: str = "initial") -> EnergyTrace:
    """Energies over ``duration`` s from ``state`` (default: the fixed point), sampled at ``rate_hz``."""
    if datum not in ("initial", "stance"):
        raise ValueError(f"datum: expected 'initial' or 'stance', got {datum!r}")
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    w = Walker(params, config, default_state(params, config) if state is None else state)
    events = w.advance(duration)
    s = w.sample(np.linspace(0.0, w.time, int(round(w.time * rate_hz)) + 1))
    pe = s.potential if datum == "initial" else energies(s.q, s.dq, params)[1]
    col = [(e.type.value, e.time, e.energy_lost) for e in events
           if e.type in (EventType.KNEE_STRIKE, EventType.HEEL_STRIKE, EventType.KNEE_CAP)]
    return EnergyTrace(t=s.t, kinetic=s.kinetic, potential=pe, datum=datum, collisions=col)


def plot_energy(trace: EnergyTrace, path: str | Path, title: str | None = None) -> Path:
    """Fig. 3-4: kinetic, potential and total mechanical energy against time."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 4.4), dpi=120)
    ax.plot(trace.t, trace.kinetic, label="kinetic", color="#31a354")
    ax.plot(trace.t, trace.potential, label="potential", color="#3182bd")
    ax.plot(trace.t, trace.total, label="total", color="k")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("energy (J)")
    where = "initial stance foot" if trace.datum == "initial" else "current stance foot"
    ax.set_title(title or f"Mechanical energy (potential relative to the {where})", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)
