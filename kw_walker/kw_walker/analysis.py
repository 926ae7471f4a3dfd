"""Step-to-step analysis: fixed point of the reduced return map, its eigenvalues, the thesis's
least-squares estimate, and the energy balance of a step.

The Poincare section is "just after heel strike, knee straight": x = (interleg angle q1 - q2,
dq1, dq2) with q1 + q2 = -2 slope, q3 = q2, dq3 = dq2 (thesis Sec. 3.3.1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from . import _layout as L
from .model import SimConfig, StepMapper, Terrain, Walker, WalkerState, points, reduced_from_state, state_from_reduced
from .pairs import LegPair
from .params import PRESETS, ParameterError, WalkerParams, validate

__all__ = ["PRINTED_FIXED_POINT", "FixedPoint", "GaitNotFound", "fixed_point", "find_fixed_point", "search_gaits",
           "newton", "gait_at", "reduced_step", "dimensionless", "return_map_jacobian", "lsq_eigenvalues",
           "default_state", "walker_at_fixed_point", "step_energy_balance", "LsqResult"]

PRINTED_FIXED_POINT: tuple[float, float, float, float] = (0.1877, -0.2884, -1.1014, -0.0399)
"""Thesis Sec. 3.3: (q1, q2 = q3, dq1, dq2 = dq3) just after heel strike."""


def printed_reduced(slope: float) -> np.ndarray:
    """The printed fixed point as x = (interleg angle, dq1, dq2)."""
    q1, q2, d1, d2 = PRINTED_FIXED_POINT
    return np.array([q1 - q2, d1, d2])


class StepFailed(RuntimeError):
    """The walker fell during a step of the return map."""


def reduced_step(mapper: StepMapper, x: np.ndarray) -> np.ndarray:
    """One walking step of the reduced map from the section state x; StepFailed if the walker falls."""
    res = mapper.step(state_from_reduced(x, mapper.params.slope))
    if not res.ok:
        raise StepFailed(f"the walker fell ({res.fall_reason.value}) in a step from x = {list(map(float, x))}")
    return reduced_from_state(res.y)


def _orbit_map(mapper: StepMapper, x: np.ndarray, steps: int) -> np.ndarray:
    """F^steps(x): ``steps`` walking steps from the section state x."""
    for _ in range(steps):
        x = reduced_step(mapper, x)
    return x


def return_map_jacobian(mapper: StepMapper, x: np.ndarray, eps: float = 1e-6, steps: int = 1) -> np.ndarray:
    """Central-difference Jacobian of the reduced map over ``steps`` steps at x."""
    J = np.empty((3, 3))
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = eps
        J[:, j] = (_orbit_map(mapper, x + dx, steps) - _orbit_map(mapper, x - dx, steps)) / (2 * eps)
    return J


class GaitNotFound(ValueError):
    """No gait was found for the parameters given; the message names each method tried and how it
    ended (a ValueError: what a user gave has no gait that could be found)."""


def newton(mapper: StepMapper, guess: np.ndarray, steps: int = 1, tol: float = 1e-12, max_iter: int = 30,
           deflate: Sequence[np.ndarray] = (), eps: float = 1e-6) -> tuple[np.ndarray, float, int]:
    """Newton's method on F^steps(x) - x = 0 (central-difference Jacobian) from ``guess``:
    (x, residual, iterations). With ``deflate``, the residual is multiplied by
    (1 + 1 / |x - k|^2) for each known solution k, which repels Newton from them (deflation,
    Farrell et al. 2015) so that it finds another one. GaitNotFound if it does not converge, the
    walker falls on the way or the Jacobian is singular."""
    def residuals(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F^steps(x) - x, and the same deflated."""
        r = _orbit_map(mapper, x, steps) - x
        scale = 1.0
        for k in deflate:
            scale *= 1.0 + 1.0 / float(np.sum((x - k) ** 2))
        return r, scale * r

    x = np.asarray(guess, dtype=np.float64).copy()
    res = math.inf
    try:
        for it in range(1, max_iter + 1):
            plain, r = residuals(x)
            res = float(np.max(np.abs(plain)))
            if res < tol:
                return x, res, it
            J = np.empty((3, 3))
            for j in range(3):
                dx = np.zeros(3)
                dx[j] = eps
                J[:, j] = (residuals(x + dx)[1] - residuals(x - dx)[1]) / (2 * eps)
            step = np.linalg.solve(J, -r)
            # Damp large steps so Newton stays inside the basin.
            x = x + min(1.0, 0.05 / max(np.max(np.abs(step)), 1e-300)) * step
    except StepFailed as exc:
        raise GaitNotFound(f"Newton: {exc}") from None
    except np.linalg.LinAlgError:
        raise GaitNotFound(f"Newton: singular Jacobian at x = {list(map(float, x))}") from None
    raise GaitNotFound(f"Newton did not converge in {max_iter} iterations (residual {res:.3g})")


@dataclass(frozen=True)
class FixedPoint:
    """A gait: a fixed point of the step map (period one) or of the two-step map (period two),
    its local stability, and how it was found."""

    x: np.ndarray
    """(interleg angle, dq1, dq2) just after a heel strike (the orbit's first)."""
    state: WalkerState
    jacobian: np.ndarray
    """Jacobian of the map over the gait's period (``steps`` steps)."""
    eig_step: np.ndarray
    """Eigenvalues of the map over one period of the gait: per step for a period-one gait (same
    leg pair -> other pair), per two steps for a period-two gait."""
    eig_stride: np.ndarray
    """Eigenvalues of the two-step (stride) map; the thesis's printed pair is per stride."""
    residual: float
    iterations: int
    step_length: float
    """Distance between the feet at the first heel strike, m."""
    period: float
    """Time of the gait's period (one step, or two for a period-two gait), s."""
    knee_time: float
    """Time from heel strike to knee strike in the first step, s (nan in the compass model)."""
    steps: int = 1
    """Steps in the gait's period: 1 or 2."""
    orbit: tuple[np.ndarray, ...] = ()
    """The section states of each step of the period (x first)."""
    step_times: tuple[float, ...] = ()
    found_by: str = ""
    """How the gait was found (the method and the path it took)."""

    @property
    def stable(self) -> bool:
        """Every eigenvalue inside the unit circle."""
        return bool(np.max(np.abs(self.eig_step)) < 1.0)

    def as_dict(self) -> dict:
        """JSON-friendly form."""
        def cplx(v: np.ndarray) -> list:
            return [{"re": float(z.real), "im": float(z.imag), "abs": float(abs(z))} for z in v]

        return {
            "state": self.state.as_dict(), "interleg_angle": float(self.x[0]), "step_length": self.step_length,
            "period": self.period, "knee_strike_time": self.knee_time, "residual": self.residual,
            "iterations": self.iterations, "period_steps": self.steps, "stable": self.stable,
            "orbit": [{"interleg_angle": float(x[0]), "dq1": float(x[1]), "dq2": float(x[2]), "step_time": t}
                      for x, t in zip(self.orbit, self.step_times)],
            "eigenvalues_per_step" if self.steps == 1 else "eigenvalues_per_period": cplx(self.eig_step),
            "eigenvalues_per_stride": cplx(self.eig_stride), "found_by": self.found_by,
        }


def _sorted_eig(v: np.ndarray) -> np.ndarray:
    return np.array(sorted(v, key=lambda z: (-abs(z), z.imag)))


def gait_at(mapper: StepMapper, x: np.ndarray, residual: float, iterations: int, steps: int, found_by: str
            ) -> FixedPoint:
    """The FixedPoint of a converged x: Jacobian, eigenvalues and the figures of each step."""
    params, slope = mapper.params, mapper.params.slope
    J = return_map_jacobian(mapper, x, steps=steps)
    orbit, times, knee = [x], [], math.nan
    for k in range(steps):
        res = mapper.step(state_from_reduced(orbit[-1], slope))
        times.append(float(max(r[L.E_T] for r in res.events if int(r[L.E_TYPE]) == L.EV_HEEL_STRIKE)))
        if k == 0:
            knee = next((float(r[L.E_T]) for r in res.events if int(r[L.E_TYPE]) == L.EV_KNEE_STRIKE), math.nan)
        if k < steps - 1:
            orbit.append(reduced_from_state(res.y))
    y = state_from_reduced(x, slope)
    stride = J @ J if steps == 1 else J
    return FixedPoint(
        x=x, state=WalkerState(tuple(y[:3]), tuple(y[3:])), jacobian=J, eig_step=_sorted_eig(np.linalg.eigvals(J)),
        eig_stride=_sorted_eig(np.linalg.eigvals(stride)), residual=residual, iterations=iterations,
        step_length=2.0 * params.L * math.sin(0.5 * x[0]), period=float(sum(times)), knee_time=knee,
        steps=steps, orbit=tuple(orbit), step_times=tuple(times), found_by=found_by)


def fixed_point(params: WalkerParams, config: SimConfig, guess: np.ndarray | None = None, tol: float = 1e-12,
                max_iter: int = 30) -> FixedPoint:
    """The period-one gait: Newton from ``guess``, or without one the search of
    :func:`find_fixed_point` (the printed point, continuation from the preset, simulation).

    GaitNotFound, naming what was tried, if there is none to be found that way.
    """
    if guess is None:
        return find_fixed_point(params, config, tol=tol)
    mapper = StepMapper(params, config)
    try:
        x, res, it = newton(mapper, guess, tol=tol, max_iter=max_iter)
    except GaitNotFound as exc:
        raise GaitNotFound(f"from the guess {list(map(float, guess))}: {exc}") from None
    return gait_at(mapper, x, res, it, 1, "Newton from the given guess")


# -- finding gaits without a guess ----------------------------------------------------------------
# The dynamics scale: with lengths over L, masses over the total and g = 1, time runs in units of
# sqrt(L / g), so a gait of the dimensionless walker is the walker's gait with its rates times
# sqrt(g / L). Continuation runs on dimensionless walkers (a straight path between two of them
# keeps L = 1 and the total mass 1).

def dimensionless(params: WalkerParams) -> WalkerParams:
    """The walker scaled to L = 1, total mass 1, g = 1 (same slope): the same gaits, rates in units of sqrt(g / L)."""
    L, M = params.L, params.total_mass
    return WalkerParams(a1=params.a1 / L, b1=params.b1 / L, a2=params.a2 / L, b2=params.b2 / L, mH=params.mH / M,
                        mt=params.mt / M, ms=params.ms / M, g=1.0, slope=params.slope)


def _rates_scaled(x: np.ndarray, factor: float) -> np.ndarray:
    return np.array([x[0], x[1] * factor, x[2] * factor])


def _blend(a: WalkerParams, b: WalkerParams, s: float) -> WalkerParams:
    return WalkerParams(*((1.0 - s) * a.as_array() + s * b.as_array()))


def _continue_params(start: WalkerParams, x_start: np.ndarray, target: WalkerParams, config: SimConfig,
                     tol: float = 1e-10, min_step: float = 1e-3) -> tuple[np.ndarray, int]:
    """Follow the gait of ``start`` (at x_start) along the straight path to ``target``:
    (x at the target, points taken). GaitNotFound naming where the path broke (a fold, a fall or
    a parameter set without dynamics on the way)."""
    s, ds, path = 0.0, 0.25, [(0.0, x_start)]
    while s < 1.0:
        s_try = min(1.0, s + ds)
        if len(path) > 1:  # secant predictor
            (s0, x0), (s1, x1) = path[-2], path[-1]
            guess = x1 + (x1 - x0) * (s_try - s1) / (s1 - s0)
        else:
            guess = path[-1][1]
        try:
            mapper = StepMapper(validate(_blend(start, target, s_try), model=config.model), config)
            x, _, _ = newton(mapper, guess, tol=tol, max_iter=12)
        except (GaitNotFound, ParameterError) as exc:
            ds *= 0.5
            if ds < min_step:
                raise GaitNotFound(f"the gait was lost at {100 * s:.1f} % of the way ({exc})") from None
            continue
        s = s_try
        path.append((s, x))
        ds = min(2.0 * ds, 0.5)
    return path[-1][1], len(path) - 1


SEARCH_BOX: tuple[tuple[float, float], ...] = ((0.1, 1.2), (-1.2, -0.05), (-1.0, 0.6))
"""Where the search by simulation starts from: (interleg angle, dq1, dq2), rates in units of
sqrt(g / L); it holds the gaits of the thesis's walker, Drake's compass gait and the simplest
walking model."""


NEWTON_STARTS = 24
"""How many of the search's starts, those closest to being fixed, Newton starts from."""
DEFLATED_STARTS = 8
"""How many of them deflated Newton starts from again (away from the gaits found)."""


def _distinct(gaits: list[FixedPoint], x: np.ndarray, steps: int) -> bool:
    for g in gaits:
        if g.steps == steps and min(float(np.max(np.abs(o - x))) for o in g.orbit) < 1e-6:
            return False
    return True


def search_gaits(params: WalkerParams, config: SimConfig, starts: int = 64, walk: int = 60, seed: int = 0,
                 tol: float = 1e-12) -> list[FixedPoint]:
    """Gaits found by simulation from a spread of ``starts`` states over :data:`SEARCH_BOX` (a
    scrambled Sobol sequence): each start walks up to ``walk`` steps; where it settles on a
    period-one or period-two orbit, Newton refines it; Newton (period one) also starts from the
    :data:`NEWTON_STARTS` states closest to being fixed, which finds unstable gaits, and deflated
    Newton from :data:`DEFLATED_STARTS` of them. Distinct gaits, period-one first, stable first."""
    from scipy.stats import qmc  # here: only the search needs it

    mapper = StepMapper(params, config)
    rate = math.sqrt(params.g / params.L)
    lo, hi = np.array(SEARCH_BOX).T
    xs0 = [_rates_scaled(lo + u * (hi - lo), rate) for u in qmc.Sobol(3, seed=seed).random(starts)]
    candidates: list[tuple[np.ndarray, int, str]] = []
    closeness: list[tuple[float, int]] = []
    for i, x in enumerate(xs0):
        walked = [x]
        try:
            for _ in range(walk):
                walked.append(reduced_step(mapper, walked[-1]))
                if len(walked) == 2:
                    closeness.append((float(np.max(np.abs(walked[1] - walked[0]))), i))
                if len(walked) >= 3 and np.max(np.abs(walked[-1] - walked[-3])) < 1e-5:
                    break
        except StepFailed:
            continue
        steps = 1 if np.max(np.abs(walked[-1] - walked[-2])) < 1e-4 else 2
        candidates.append((walked[-1], steps, f"simulation from start {i} of {starts} ({len(walked) - 1} steps), "
                                              f"then Newton"))
    for _, i in sorted(closeness)[:NEWTON_STARTS]:
        candidates.append((xs0[i], 1, f"Newton from start {i} of {starts} of the search"))
    gaits: list[FixedPoint] = []
    for x0, steps, how in candidates:
        if not _distinct(gaits, x0, steps):
            continue
        try:
            x, res, it = newton(mapper, x0, steps=steps, tol=tol)
        except GaitNotFound:
            continue
        if steps == 2 and np.max(np.abs(reduced_step(mapper, x) - x)) < 1e-6:
            steps = 1  # a period-two orbit that collapsed onto a period-one gait
        if _distinct(gaits, x, steps):
            gaits.append(gait_at(mapper, x, res, it, steps, how))
    # Deflation: from the starts closest to being fixed again, Newton kept away from the gaits found.
    for _, i in sorted(closeness)[:DEFLATED_STARTS]:
        known = [g.x for g in gaits if g.steps == 1]
        if not known:
            break
        try:
            x, res, it = newton(mapper, xs0[i], tol=tol, deflate=known)
        except GaitNotFound:
            continue
        if _distinct(gaits, x, 1):
            gaits.append(gait_at(mapper, x, res, it, 1, f"deflated Newton from start {i} of {starts} of the search"))
    return sorted(gaits, key=lambda g: (g.steps, not g.stable, -g.x[0]))


def find_fixed_point(params: WalkerParams, config: SimConfig, tol: float = 1e-12) -> FixedPoint:
    """The walker's period-one gait without a guess. Tried in turn: Newton from the thesis's
    printed point (rates scaled to the walker's size); continuation in the dimensionless
    parameters from the gait of the preset ``default`` in the same model (the preset's own gait
    from the printed point); the search by simulation (:func:`search_gaits`), whose stable gait is
    taken if it finds one. ``found_by`` tells which and the path taken; GaitNotFound lists each
    method tried and how it ended."""
    mapper = StepMapper(params, config)
    rate = math.sqrt(params.g / params.L)
    base = PRESETS["default"]
    printed = printed_reduced(params.slope)
    tried = []
    try:
        x, res, it = newton(mapper, _rates_scaled(printed, rate / math.sqrt(base.g / base.L)), tol=tol)
        return gait_at(mapper, x, res, it, 1, "Newton from the thesis's printed fixed point")
    except GaitNotFound as exc:
        tried.append(f"Newton from the thesis's printed fixed point: {exc}")
    try:
        base_unit, target_unit = dimensionless(base), dimensionless(params)
        unit_mapper = StepMapper(base_unit, config)
        x_base, _, _ = newton(unit_mapper, _rates_scaled(printed, 1.0 / math.sqrt(base.g / base.L)), tol=1e-10)
        x_unit, points = _continue_params(base_unit, x_base, target_unit, config)
        x, res, it = newton(mapper, _rates_scaled(x_unit, rate), tol=tol)
        return gait_at(mapper, x, res, it, 1, f"continuation from the 'default' preset's gait in {points} steps "
                                            f"of the dimensionless parameters, then Newton")
    except GaitNotFound as exc:
        tried.append(f"continuation from the 'default' preset's gait: {exc}")
    found = [g for g in search_gaits(params, config, tol=tol) if g.steps == 1]
    if found:
        return found[0]
    tried.append("the search by simulation: no period-one gait")
    raise GaitNotFound("no period-one gait found; tried " + "; ".join(tried))


@lru_cache(maxsize=16)
def _default_x(params: WalkerParams, config: SimConfig) -> tuple[float, float, float]:
    return tuple(fixed_point(params, config).x)


def default_state(params: WalkerParams, config: SimConfig) -> WalkerState:
    """The period-one gait of this configuration (found once, then cached); GaitNotFound if none is found."""
    y = state_from_reduced(np.array(_default_x(params, config)), params.slope)
    return WalkerState(tuple(y[:3]), tuple(y[3:]))


def walker_at_fixed_point(params: WalkerParams, config: SimConfig, *, stance: LegPair = LegPair.INNER,
                          terrain: Terrain | None = None) -> Walker:
    """A :class:`Walker` put at :func:`default_state` of its configuration (solved once, then cached)."""
    return Walker(params, config, default_state(params, config), stance=stance, terrain=terrain)


def compile_kernels() -> None:
    """Compile every kernel a walk uses as numba's JIT runs them, or load it from numba's cache,
    which this fills.

    The library runs the kernels compiled ahead of time when they are built (:mod:`.aot`, ``python
    -m kw_walker.aot``); the JIT is what runs when they are not, and what the kernels' tests call.
    numba keeps a kernel's cache in the ``__pycache__`` folder beside its module, valid while the
    module's file keeps its modification time and size; a copy of the modules elsewhere (an install
    space) starts with an empty cache. The setup and kw_walker's install step call this once, so
    that no process pays the compilation (about 10 s) when it starts.
    """
    from . import kernels

    with kernels.using_jit():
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
            t += float(max(r[L.E_T] for r in res.events))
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
    losses = {int(r[L.E_TYPE]): float(r[L.E_LOSS]) for r in res.events}
    heel = [r for r in res.events if int(r[L.E_TYPE]) == L.EV_HEEL_STRIKE][0]
    drop = -float(points(heel[L.E_YM:L.E_YM + 3], params)["swing_foot"][0, 1])
    gain = params.total_mass * params.g * drop
    total = losses.get(L.EV_KNEE_STRIKE, 0.0) + losses.get(L.EV_HEEL_STRIKE, 0.0)
    return {"knee_strike_loss": losses.get(L.EV_KNEE_STRIKE, 0.0), "heel_strike_loss": losses.get(L.EV_HEEL_STRIKE, 0.0),
            "collision_loss": total, "potential_gain": gain, "imbalance": total - gain}
