"""Step-to-step analysis: fixed point of the reduced return map, its eigenvalues, the thesis's
least-squares estimate, and the energy balance of a step.

The Poincare section is "just after heel strike, knee straight": x = (interleg angle q1 - q2,
dq1, dq2) with q1 + q2 = -2 slope, q3 = q2, dq3 = dq2 (thesis Sec. 3.3.1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import core as C
from .model import SimConfig, StepMapper, Terrain, Walker, WalkerState, points, reduced_from_state, state_from_reduced
from .pairs import LegPair
from .params import PRESETS, WalkerParams

__all__ = ["PRINTED_FIXED_POINT", "FixedPoint", "fixed_point", "return_map_jacobian", "lsq_eigenvalues",
           "default_state", "walker_at_fixed_point", "step_energy_balance", "LsqResult"]

PRINTED_FIXED_POINT: tuple[float, float, float, float] = (0.1877, -0.2884, -1.1014, -0.0399)
"""Thesis Sec. 3.3: (q1, q2 = q3, dq1, dq2 = dq3) just after heel strike."""


def printed_reduced(slope: float) -> np.ndarray:
    """The printed fixed point as x = (interleg angle, dq1, dq2)."""
    q1, q2, d1, d2 = PRINTED_FIXED_POINT
    return np.array([q1 - q2, d1, d2])


class StepFailed(RuntimeError):
    """The walker fell during a step of the return map."""


def _map(mapper: StepMapper, x: np.ndarray, slope: float) -> np.ndarray:
    res = mapper.step(state_from_reduced(x, slope))
    if not res.ok:
        raise StepFailed(f"the walker fell ({res.fall_reason.value}) in a step from x = {list(map(float, x))}")
    return reduced_from_state(res.y)


def return_map_jacobian(mapper: StepMapper, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of the reduced step map at x."""
    slope = mapper.params.slope
    J = np.empty((3, 3))
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = eps
        J[:, j] = (_map(mapper, x + dx, slope) - _map(mapper, x - dx, slope)) / (2 * eps)
    return J


@dataclass(frozen=True)
class FixedPoint:
    """A fixed point of the step map and its local stability."""

    x: np.ndarray
    """(interleg angle, dq1, dq2)."""
    state: WalkerState
    jacobian: np.ndarray
    eig_step: np.ndarray
    """Eigenvalues of the one-step map (same leg pair -> other pair)."""
    eig_stride: np.ndarray
    """Eigenvalues of the two-step (stride) map = eig_step**2; the thesis's printed pair is per stride."""
    residual: float
    iterations: int
    step_length: float
    """Distance between the feet at heel strike, m."""
    period: float
    """Time of one step, s."""
    knee_time: float
    """Time from heel strike to knee strike, s."""

    def as_dict(self) -> dict:
        """JSON-friendly form."""
        def cplx(v: np.ndarray) -> list:
            return [{"re": float(z.real), "im": float(z.imag), "abs": float(abs(z))} for z in v]

        return {
            "state": self.state.as_dict(), "interleg_angle": float(self.x[0]), "step_length": self.step_length,
            "period": self.period, "knee_strike_time": self.knee_time, "residual": self.residual,
            "iterations": self.iterations, "eigenvalues_per_step": cplx(self.eig_step),
            "eigenvalues_per_stride": cplx(self.eig_stride),
        }


def _sorted_eig(v: np.ndarray) -> np.ndarray:
    return np.array(sorted(v, key=lambda z: (-abs(z), z.imag)))


def fixed_point(params: WalkerParams, config: SimConfig, guess: np.ndarray | None = None, tol: float = 1e-12,
                max_iter: int = 30) -> FixedPoint:
    """Newton's method on F(x) - x = 0 (finite-difference Jacobian), from ``guess`` or the printed point.

    RuntimeError if it does not converge within max_iter iterations.
    """
    mapper = StepMapper(params, config)
    slope = params.slope
    x = printed_reduced(slope) if guess is None else np.asarray(guess, dtype=np.float64).copy()
    res = math.inf
    for it in range(1, max_iter + 1):
        fx = _map(mapper, x, slope)
        r = fx - x
        res = float(np.max(np.abs(r)))
        if res < tol:
            break
        J = return_map_jacobian(mapper, x)
        dx = np.linalg.solve(J - np.eye(3), -r)
        # Damp large steps so Newton stays inside the basin.
        scale = min(1.0, 0.05 / max(np.max(np.abs(dx)), 1e-300))
        x = x + scale * dx
    else:
        raise RuntimeError(f"fixed_point: Newton did not converge in {max_iter} iterations (residual {res:.3g})")
    J = return_map_jacobian(mapper, x)
    eig = _sorted_eig(np.linalg.eigvals(J))
    step = mapper.step(state_from_reduced(x, slope))
    ev = step.events
    knee = [r[C.E_T] for r in ev if int(r[C.E_TYPE]) == C.EV_KNEE_STRIKE]
    heel = [r[C.E_T] for r in ev if int(r[C.E_TYPE]) == C.EV_HEEL_STRIKE]
    y = state_from_reduced(x, slope)
    return FixedPoint(
        x=x, state=WalkerState(tuple(y[:3]), tuple(y[3:])), jacobian=J, eig_step=eig,
        eig_stride=_sorted_eig(np.linalg.eigvals(J @ J)), residual=res, iterations=it,
        step_length=2.0 * params.L * math.sin(0.5 * x[0]), period=float(heel[0]) if heel else math.nan,
        knee_time=float(knee[0]) if knee else math.nan,
    )


@lru_cache(maxsize=16)
def _default_x(params: WalkerParams, config: SimConfig) -> tuple[float, float, float]:
    return tuple(fixed_point(params, config).x)


def default_state(params: WalkerParams, config: SimConfig) -> WalkerState:
    """The fixed point of this configuration (cached), or the printed point if none is found."""
    try:
        x = np.array(_default_x(params, config))
    except (RuntimeError, StepFailed, np.linalg.LinAlgError):
        x = printed_reduced(params.slope)
    y = state_from_reduced(x, params.slope)
    return WalkerState(tuple(y[:3]), tuple(y[3:]))


def walker_at_fixed_point(params: WalkerParams, config: SimConfig, *, stance: LegPair = LegPair.INNER,
                          terrain: Terrain | None = None) -> Walker:
    """A :class:`Walker` put at :func:`default_state` of its configuration (solved once, then cached)."""
    return Walker(params, config, default_state(params, config), stance=stance, terrain=terrain)


def compile_kernels() -> None:
    """Compile every kernel a walk uses, or load it from numba's cache, which this fills.

    numba keeps a kernel's cache in the ``__pycache__`` folder beside its module, valid while the
    module's file keeps its modification time and size; a copy of the modules elsewhere (an install
    space) starts with an empty cache. The setup and kw_walker's install step call this once, so
    that no node pays the compilation (about 10 s) when it starts.
    """
    walker_at_fixed_point(PRESETS["default"], SimConfig()).advance(0.7)


@dataclass(frozen=True)
class LsqResult:
    """The thesis's least-squares estimate of the return map."""

    A_step: np.ndarray
    A_stride: np.ndarray
    eig_step: np.ndarray
    eig_stride: np.ndarray
    runs: int
    converged: int
    samples: int


def lsq_eigenvalues(params: WalkerParams, config: SimConfig, fp: FixedPoint | None = None, runs: int = 25,
                    duration: float = 10.0, perturbation: float = 0.005, seed: int = 0) -> LsqResult:
    """Thesis Sec. 3.3.1: ``runs`` runs of ``duration`` s from uniform perturbations below
    ``perturbation`` of x*, least-squares fits of x_{i+1} - x* = A (x_i - x*) (per step) and of
    the two-step map (per stride); only runs whose last two post-heel-strike states are within
    1e-3 of each other (they converged) are used."""
    fp = fp or fixed_point(params, config)
    mapper = StepMapper(params, config)
    rng = np.random.default_rng(seed)
    X1, Y1, X2, Y2 = [], [], [], []
    converged = 0
    for _ in range(runs):
        x = fp.x + rng.uniform(-perturbation, perturbation, 3)
        xs = [x]
        t = 0.0
        ok = True
        while t < duration:
            res = mapper.step(state_from_reduced(xs[-1], params.slope))
            if not res.ok:
                ok = False
                break
            t += float(max(r[C.E_T] for r in res.events))
            xs.append(reduced_from_state(res.y))
        if not ok or len(xs) < 3 or np.linalg.norm(xs[-1] - xs[-2]) >= 1e-3:
            continue
        converged += 1
        d = np.array(xs) - fp.x
        X1.append(d[:-1]); Y1.append(d[1:])
        X2.append(d[:-2]); Y2.append(d[2:])
    if not converged:
        raise RuntimeError("lsq_eigenvalues: no run converged")
    X1, Y1, X2, Y2 = (np.concatenate(a) for a in (X1, Y1, X2, Y2))
    A1 = np.linalg.lstsq(X1, Y1, rcond=None)[0].T
    A2 = np.linalg.lstsq(X2, Y2, rcond=None)[0].T
    return LsqResult(A_step=A1, A_stride=A2, eig_step=_sorted_eig(np.linalg.eigvals(A1)),
                     eig_stride=_sorted_eig(np.linalg.eigvals(A2)), runs=runs, converged=converged,
                     samples=int(X1.shape[0]))


def step_energy_balance(params: WalkerParams, config: SimConfig, x: np.ndarray) -> dict[str, float]:
    """Energy bookkeeping of one step from x: collision losses and the potential energy gained.

    ``potential_gain`` is M g times the vertical drop of the stance foot (the potential energy
    released by moving down the slope); at a fixed point it equals ``collision_loss``.
    """
    mapper = StepMapper(params, config)
    res = mapper.step(state_from_reduced(x, params.slope))
    if not res.ok:
        raise StepFailed(f"step_energy_balance: the walker fell ({res.fall_reason.value})")
    losses = {int(r[C.E_TYPE]): float(r[C.E_LOSS]) for r in res.events}
    heel = [r for r in res.events if int(r[C.E_TYPE]) == C.EV_HEEL_STRIKE][0]
    drop = -float(points(heel[C.E_YM:C.E_YM + 3], params)["swing_foot"][0, 1])
    gain = params.total_mass * params.g * drop
    total = losses.get(C.EV_KNEE_STRIKE, 0.0) + losses.get(C.EV_HEEL_STRIKE, 0.0)
    return {"knee_strike_loss": losses.get(C.EV_KNEE_STRIKE, 0.0), "heel_strike_loss": losses.get(C.EV_HEEL_STRIKE, 0.0),
            "collision_loss": total, "potential_gain": gain, "imbalance": total - gain}
