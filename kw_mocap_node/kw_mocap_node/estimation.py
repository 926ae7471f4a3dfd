"""Parameter estimation from swing phases (thesis section 4.3.1, Eqs. 4.1-4.6).

The unlocked (three-link) dynamics are linear in the nine-parameter vector ``a`` of the model
library's regressor: ``W(q, dq, ddq) a = 0`` (unactuated). The scale is not observable, so a
pair (ms, b1) is fixed (thesis: 0.1 kg, 0.25 m): then ``a8 = ms b1^2`` and ``a9 = ms b1 g`` are
known, they move to the right-hand side, and the remaining seven follow by linear least
squares (Eq. 4.4): ``W7 a7 = y`` with ``y = -(W8 a8 + W9 a9)``.

That estimate may come out with impossible signs (the thesis's did on real data), so
:func:`estimate_bounded` fits the physical parameters themselves (a1, a2, b2, mH, mt, with ms
and b1 fixed and g known), with bounds that keep masses and lengths positive, by nonlinear
least squares on the same residual.

Under marker noise the linear estimate collapses (already at 0.01 mm): rows 1-2 of W a = 0 are
homogeneous and the scale enters only through row 3, whose terms are about 100 times smaller
than row 1's; noise in the twice-differentiated angles (errors in the regressor itself) then
makes least squares shrink the seven unknowns towards zero, and the two directions of a1..a7
that no physical parameter set can produce are barely determined by the data.
:func:`estimate_weak` avoids all three causes: the equations are integrated against smooth test
functions over windows of each swing phase, so that the accelerations are removed by
integration by parts and only the angles and their first differences enter (the *weak form*,
:func:`weak_form_rows`); each of the three equations is normalised by the size of its terms;
and the fit is on the five physical parameters within bounds.

W and a(params) are the model library's (:mod:`kw_walker.regressor`, checked there
against the symbolic derivation); the entries of ``a`` carry the library's names
(:data:`~kw_walker.PARAMETER_NAMES`: H11, H12, H13, G1, H22, H23, G2, H33, G3,
the thesis's a1..a9). The weak form needs W split as d/dt P + R, which is derived symbolically
from the library's derivation (:func:`kw_walker.derive`), the single source of the
equations; the tests check that split against the library's W.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from kw_walker import PARAMETER_NAMES, WalkerParams, base_parameters, reduced_regressor, regressor_matrix

if TYPE_CHECKING:
    from kw_mocap_node.kinematics import PlanarKinematics

ESTIMATED_NAMES: tuple[str, ...] = PARAMETER_NAMES[:7]
"""The seven entries of the library's parameter vector estimated with (ms, b1) fixed (Eq. 4.4)."""

PHYSICAL_NAMES: tuple[str, ...] = ("a1", "a2", "b2", "mH", "mt")
"""Physical parameters fitted by :func:`estimate_bounded` (lengths m, masses kg)."""

THESIS_FIXED_MS = 0.1
"""kg, the thesis's fixed shank mass."""
THESIS_FIXED_B1 = 0.25
"""m, the thesis's fixed b1."""

METHODS: tuple[str, ...] = ("llse", "bounded", "weak")
"""The estimators of :func:`estimate`: :func:`estimate_llse`, :func:`estimate_bounded`, :func:`estimate_weak`."""


@dataclass(frozen=True)
class PhysicalBounds:
    """Bounds of the physical fits: every length in [lower, upper_length] m, every mass in [lower, upper_mass] kg."""

    lower: float = 1e-6
    upper_length: float = 5.0
    upper_mass: float = 100.0

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) for theta = (a1, a2, b2, mH, mt); ValueError unless 0 < lower < both uppers."""
        if not 0 < self.lower < min(self.upper_length, self.upper_mass):
            raise ValueError(f"PhysicalBounds: need 0 < lower < upper_length, upper_mass; got {self}")
        return np.full(5, self.lower), np.array([self.upper_length] * 3 + [self.upper_mass] * 2)


@cache
def _weak_functions() -> tuple[Callable, Callable]:
    """Numeric P(q, dq) and R(q, dq) (3x9 each) with W(q, dq, ddq) = d/dt P + R.

    W is linear in the accelerations, W = A(q) ddq + B(q, dq); P = A(q) dq is the momentum
    part and R = W - dP/dt = B - (dA/dt) dq holds no acceleration (checked symbolically).
    """
    import sympy as sp

    from kw_walker import derive

    d = derive()
    s = d.sym
    P = sp.zeros(3, 9)
    R = sp.zeros(3, 9)
    for i in range(3):
        for j in range(9):
            w = d.regressor[i, j]
            p = sum(sp.diff(w, s.ddq[k]) * s.dq[k] for k in range(3))
            dp = sum(sp.diff(p, s.q[k]) * s.dq[k] + sp.diff(p, s.dq[k]) * s.ddq[k] for k in range(3))
            r = sp.expand(w - dp)
            if any(r.has(x) for x in s.ddq):
                raise AssertionError(f"weak form: R[{i},{j}] still holds an acceleration: {r}")
            P[i, j], R[i, j] = p, sp.simplify(r)
    fp = [sp.lambdify((s.q, s.dq), P[k // 9, k % 9], modules="numpy") for k in range(27)]
    fr = [sp.lambdify((s.q, s.dq), R[k // 9, k % 9], modules="numpy") for k in range(27)]

    def build(fs: list[Callable]) -> Callable:
        def f(q: np.ndarray, dq: np.ndarray) -> np.ndarray:
            n = q.shape[0]
            qt, dqt = tuple(q.T), tuple(dq.T)
            out = np.empty((n, 3, 9))
            for k, fk in enumerate(fs):
                out[:, k // 9, k % 9] = np.broadcast_to(fk(qt, dqt), (n,))
            return out
        return f

    return build(fp), build(fr)


def weak_form_rows(q: np.ndarray, rate: float, width: float = 0.2, stride: float | None = None,
                   power: int = 4) -> np.ndarray:
    """The regressor integrated against test functions over windows of one continuous phase.

    For each window [t0, t0 + width] and test function phi(s) = sin(pi s)^power (s from 0 to
    1 over the window; phi and its first power-1 derivatives vanish at both ends), the row
    block is the integral of phi W dt = integral of (phi R - phi' P) dt (by parts), which needs
    only q and dq: dq is taken by fourth-order central differences of ``q`` (n, 3) at ``rate``
    (Hz) (second-order one-sided at the two frames of each end); the windows smooth the noise.
    Windows start every ``stride`` seconds (default width/4). Returns (windows, 3, 9); zero
    windows if the phase is shorter than ``width``. With power 4 the trapezoidal integration
    error is O(h^4), like the differences'.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = q.shape[0]
    m = int(round(width * rate)) + 1
    if n < max(m, 3) or m < 5:
        return np.empty((0, 3, 9))
    dt = 1.0 / rate
    dq = np.gradient(q, dt, axis=0, edge_order=2)
    # Fourth-order central differences inside, so that the rows are O(h^4) like the quadrature.
    dq[2:-2] = (q[:-4] - 8.0 * q[1:-3] + 8.0 * q[3:-1] - q[4:]) / (12.0 * dt)
    fP, fR = _weak_functions()
    P, R = fP(q, dq), fR(q, dq)
    s = np.linspace(0.0, 1.0, m)
    T = (m - 1) * dt
    phi = np.sin(np.pi * s) ** power
    dphi = power * np.sin(np.pi * s) ** (power - 1) * np.cos(np.pi * s) * np.pi / T
    step = max(1, int(round((stride if stride else width / 4) * rate)))
    starts = range(0, n - m + 1, step)
    return np.array([dt * (np.tensordot(phi, R[a:a + m], 1) - np.tensordot(dphi, P[a:a + m], 1)) for a in starts])


def equation_weights(rows: np.ndarray, a: np.ndarray) -> np.ndarray:
    """One weight per equation (q1, q2, q3 rows): the inverse RMS size of its terms W_rj a_j.

    ``rows``: (n, 3, 9). Normalising each equation by its own torque scale keeps the two
    homogeneous equations (which carry no scale) from drowning the third, whose terms are
    about 100 times smaller and alone hold the fixed pair.
    """
    size = np.sqrt(np.mean(np.sum((rows * np.asarray(a)) ** 2, axis=2), axis=0))
    if not np.all(size > 0):
        raise ValueError(f"equation_weights: an equation has no terms in these data (sizes {size})")
    return 1.0 / size


@dataclass
class Estimate:
    """Result of an estimation.

    ``parameters``: the estimate, named by ``names``; ``a``: the full nine-vector (fixed
    entries included); ``residual``: the squared error E = |W a - y|^2 (Eq. 4.6);
    ``condition_number`` and ``singular_values`` (largest first) of the regressor that was
    solved (W7, or the Jacobian for the bounded fit); ``unidentified``: names of the
    parameters that load on singular directions whose singular value is below
    ``rcond * largest``.
    """

    method: str
    names: tuple[str, ...]
    parameters: np.ndarray
    a: np.ndarray
    residual: float
    condition_number: float
    singular_values: np.ndarray
    samples: int
    unidentified: tuple[str, ...] = ()
    physical: dict[str, float] = field(default_factory=dict)
    message: str = ""

    def summary(self) -> str:
        """A few lines for people: the parameters, residual and conditioning."""
        lines = [f"method {self.method}, {self.samples} samples, residual {self.residual:.6g}, condition number {self.condition_number:.4g}"]
        lines += [f"  {n:>3} = {v: .6g}" for n, v in zip(self.names, self.parameters)]
        lines.append("  singular values: " + " ".join(f"{s:.4g}" for s in self.singular_values))
        if self.unidentified:
            lines.append("  not identified by these data: " + ", ".join(self.unidentified))
        if self.message:
            lines.append("  " + self.message)
        return "\n".join(lines)


def _identifiability(A: np.ndarray, names: Sequence[str], rcond: float) -> tuple[np.ndarray, float, tuple[str, ...]]:
    """Singular values, condition number and the names that load on tiny singular directions."""
    _, sv, vt = np.linalg.svd(A, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    weak = sv < rcond * sv[0]
    bad: list[str] = []
    if weak.any():
        load = np.abs(vt[weak]).max(axis=0)
        bad = [n for n, l in zip(names, load) if l > 0.3]
    return sv, cond, tuple(bad)


def _stack(samples: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples with finite q, dq and ddq of all phases, stacked: (q, dq, ddq), (n, 3) each."""
    kept: list[tuple[np.ndarray, ...]] = []
    for q, dq, ddq in samples:
        q, dq, ddq = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, dq, ddq))
        ok = np.isfinite(q).all(axis=1) & np.isfinite(dq).all(axis=1) & np.isfinite(ddq).all(axis=1)
        if ok.any():
            kept.append((q[ok], dq[ok], ddq[ok]))
    if not kept:
        raise ValueError("estimation: no sample with finite q, dq and ddq")
    q, dq, ddq = (np.concatenate(x) for x in zip(*kept))
    return q, dq, ddq


def estimate_llse(
    samples: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    ms: float = THESIS_FIXED_MS,
    b1: float = THESIS_FIXED_B1,
    g: float = 9.81,
    rcond: float = 1e-8,
) -> Estimate:
    """The thesis's linear least squares (Eq. 4.4) over the given swing phases.

    ``samples``: one (q, dq, ddq) triple of (n, 3) arrays (model angles) per swing phase;
    samples with NaN are left out. (ms, b1) set the scale: a8 = ms b1^2, a9 = ms b1 g.
    """
    if ms <= 0 or b1 <= 0:
        raise ValueError(f"estimate_llse: fixed ms and b1 must be > 0, got ms={ms}, b1={b1}")
    q, dq, ddq = _stack(samples)
    n = q.shape[0]
    W7, y = reduced_regressor(q, dq, ddq, ms, b1, g)
    A, y = W7.reshape(-1, 7), y.ravel()
    # Column scaling makes lstsq's rank decision independent of the units of the columns.
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    sol, *_ = np.linalg.lstsq(A / scale, y, rcond=None)
    a7 = sol / scale
    r = A @ a7 - y
    sv, cond, bad = _identifiability(A, ESTIMATED_NAMES, rcond)
    a = np.concatenate([a7, [ms * b1 * b1, ms * b1 * g]])  # the known H33, G3 of reduced_regressor
    return Estimate("llse", ESTIMATED_NAMES, a7, a, float(r @ r), cond, sv, n, bad)


def _a_of_physical(theta: np.ndarray, ms: float, b1: float, g: float) -> np.ndarray:
    """The library's parameter vector of theta = (a1, a2, b2, mH, mt) with ms, b1, g given."""
    a1, a2, b2, mH, mt = (float(x) for x in theta)
    return base_parameters(WalkerParams(a1=a1, b1=b1, a2=a2, b2=b2, mH=mH, mt=mt, ms=ms, g=g))


def _fit_physical(rows: np.ndarray, n: int, method: str, ms: float, b1: float, g: float,
                  initial: WalkerParams | None, bounds: PhysicalBounds, rcond: float, weighted: bool) -> Estimate:
    """Bounded nonlinear least squares of ``rows`` (k, 3, 9) a(theta) = 0 over theta = (a1, a2, b2, mH, mt).

    ``weighted``: each equation normalised by :func:`equation_weights`, first at the start
    point, then once more at the first fit.
    """
    if ms <= 0 or b1 <= 0:
        raise ValueError(f"{method}: fixed ms and b1 must be > 0, got ms={ms}, b1={b1}")
    base = initial or WalkerParams()
    lo, hi = bounds.arrays()
    starts = [np.clip(np.array([base.a1, base.a2, base.b2, base.mH, base.mt]), lo * 2, hi / 2)]
    # A second start scaled like the fixed pair: lengths by b1/b1_0, masses by ms/ms_0.
    ls_, ms_ = b1 / base.b1, ms / base.ms
    starts.append(np.clip(np.array([base.a1 * ls_, base.a2 * ls_, base.b2 * ls_, base.mH * ms_, base.mt * ms_]), lo * 2, hi / 2))

    def solve(w: np.ndarray) -> object:
        def resid(theta: np.ndarray) -> np.ndarray:
            return (rows @ _a_of_physical(theta, ms, b1, g) * w).ravel()

        best = None
        for x0 in starts:
            res = least_squares(resid, x0, bounds=(lo, hi), method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15,
                                gtol=1e-15, max_nfev=2000)
            if best is None or res.cost < best.cost:
                best = res
        return best

    w = np.ones(3)
    if weighted:
        w = equation_weights(rows, _a_of_physical(starts[1], ms, b1, g))
    best = solve(w)
    if weighted:
        w = equation_weights(rows, _a_of_physical(best.x, ms, b1, g))
        starts.append(best.x)
        best = solve(w)
    a = _a_of_physical(best.x, ms, b1, g)
    r = (rows @ a * w).ravel()
    sv, cond, bad = _identifiability(best.jac, PHYSICAL_NAMES, rcond)
    at_bound = [nm for nm, v, l, h in zip(PHYSICAL_NAMES, best.x, lo, hi) if np.isclose(v, l) or np.isclose(v, h)]
    msg = ("at a bound: " + ", ".join(at_bound)) if at_bound else ""
    physical = dict(zip(PHYSICAL_NAMES, map(float, best.x)))
    physical.update(ms=ms, b1=b1, g=g)
    return Estimate(method, PHYSICAL_NAMES, best.x.copy(), a, float(r @ r), cond, sv, n, bad, physical, msg)


def estimate_bounded(
    samples: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    ms: float = THESIS_FIXED_MS,
    b1: float = THESIS_FIXED_B1,
    g: float = 9.81,
    initial: WalkerParams | None = None,
    bounds: PhysicalBounds = PhysicalBounds(),
    rcond: float = 1e-8,
) -> Estimate:
    """Physically consistent estimate: a1, a2, b2 (m) and mH, mt (kg) within positive ``bounds``.

    Minimises the same squared residual |W a(theta) - 0|^2 with ms and b1 fixed, by bounded
    nonlinear least squares (trust region reflective), from ``initial`` (default: the
    library's default parameters) and from those scaled to the fixed ms, b1.
    """
    q, dq, ddq = _stack(samples)
    return _fit_physical(regressor_matrix(q, dq, ddq), q.shape[0], "bounded", ms, b1, g, initial, bounds, rcond,
                         weighted=False)


DEFAULT_WEAK_WIDTH = 0.2
"""s, the test-function window of :func:`estimate_weak` (a swing phase lasts about 0.35 s)."""


def estimate_weak(
    samples: Sequence[tuple[np.ndarray, ...]],
    rate: float,
    ms: float = THESIS_FIXED_MS,
    b1: float = THESIS_FIXED_B1,
    g: float = 9.81,
    width: float = DEFAULT_WEAK_WIDTH,
    initial: WalkerParams | None = None,
    bounds: PhysicalBounds = PhysicalBounds(),
    rcond: float = 1e-8,
) -> Estimate:
    """The noise-robust estimate: weak form, equations normalised, physical parameters bounded.

    ``samples``: per swing phase a tuple whose first entry is the (n, 3) model angles at
    ``rate`` Hz, consecutive frames (the (q, dq, ddq) triples of :func:`swing_samples` do; dq
    and ddq are not used, the weak form needs no filtered derivatives). Each phase gives the
    rows of :func:`weak_form_rows` over windows of ``width`` s; a phase with a gap is split at
    it. Then a1, a2, b2, mH, mt are fitted as in :func:`estimate_bounded`, with each equation
    normalised by :func:`equation_weights`. ``samples`` of the estimate counts the windows.
    """
    if not rate > 0:
        raise ValueError(f"estimate_weak: rate must be > 0 Hz, got {rate}")
    if not 0 < width:
        raise ValueError(f"estimate_weak: width must be > 0 s, got {width}")
    from kw_mocap_node.kinematics import finite_runs

    blocks = []
    for sample in samples:
        q = np.atleast_2d(np.asarray(sample[0], dtype=float))
        for a, b in finite_runs(np.isfinite(q).all(axis=1)):
            rows = weak_form_rows(q[a:b], rate, width)
            if rows.size:
                blocks.append(rows)
    if not blocks:
        raise ValueError(f"estimate_weak: no stretch of a swing phase without gaps lasts the window of {width:g} s")
    rows = np.concatenate(blocks)
    return _fit_physical(rows, rows.shape[0], "weak", ms, b1, g, initial, bounds, rcond, weighted=True)


def estimate(method: str, samples: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], rate: float,
             ms: float = THESIS_FIXED_MS, b1: float = THESIS_FIXED_B1, g: float = 9.81) -> Estimate:
    """The estimate of ``method`` (one of :data:`METHODS`) over ``samples`` (:func:`swing_samples`) at ``rate`` Hz.

    ``llse`` and ``bounded`` use the samples' filtered derivatives, ``weak`` only their angles
    (see :func:`estimate_weak`). ValueError for an unknown method, naming the choices.
    """
    if method == "llse":
        return estimate_llse(samples, ms=ms, b1=b1, g=g)
    if method == "bounded":
        return estimate_bounded(samples, ms=ms, b1=b1, g=g)
    if method == "weak":
        return estimate_weak(samples, rate, ms=ms, b1=b1, g=g)
    raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")


def relative_error(estimate: np.ndarray, truth: np.ndarray) -> float:
    """|estimate - truth| / |truth| (Euclidean)."""
    return float(np.linalg.norm(np.asarray(estimate) - np.asarray(truth)) / np.linalg.norm(truth))


def swing_samples(kin: "PlanarKinematics", margin: float = 0.02, phases: Sequence[int] | None = None,
                  min_frames: int = 5, interval: tuple[float, float] | None = None,
                  ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(q, dq, ddq) of the chosen swing phases of a trial, ``margin`` seconds trimmed at both ends.

    The trim keeps out the frames next to the collisions, where the finite differences and the
    filter mix the two sides of a velocity jump. ``phases``: indices into
    ``kin.swing_segments(min_frames)``; default all. ``interval``: (t0, t1) in the trial's time
    (``kin.time``); only the frames inside it are kept.
    """
    swings = kin.swing_segments(min_frames)
    chosen = swings if phases is None else [swings[i] for i in phases]
    m = int(round(margin * kin.rate))
    out = []
    for seg in chosen:
        a, b = seg.start + m, seg.stop - m
        if interval is not None:
            inside = np.flatnonzero((kin.time[a:b] >= interval[0]) & (kin.time[a:b] <= interval[1]))
            if inside.size == 0:
                continue
            a, b = a + int(inside[0]), a + int(inside[-1]) + 1
        if b - a >= 1:
            out.append((kin.model_q[a:b], kin.model_dq[a:b], kin.model_ddq[a:b]))
    return out


@dataclass
class SwingComparison:
    """A recorded swing phase against a simulation started from its first frame (Fig. 4-12).

    ``time`` from the phase start; ``measured`` and ``simulated``: (n, 3) model angles (NaN
    where the simulation had already reached its knee strike); ``rms``: per link (q1, q2, q3),
    rad, over the frames both have; ``simulated_duration``: time to the simulated knee strike.
    """

    time: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray
    rms: np.ndarray
    measured_duration: float
    simulated_duration: float

    def plot(self, path: str) -> None:
        """Write a PNG: measured (solid) and simulated (dashed) q1, q2, q3 over the phase."""
        from kw_walker import pyplot, save_figure

        fig, ax = pyplot().subplots(figsize=(7, 4))
        for k, (name, color) in enumerate(zip(("q1 stance", "q2 swing thigh", "q3 swing shank"), ("tab:blue", "tab:green", "tab:red"))):
            ax.plot(self.time, self.measured[:, k], color=color, label=f"{name} (data)")
            ax.plot(self.time, self.simulated[:, k], color=color, ls="--", label=f"{name} (model), RMS {self.rms[k]:.3g} rad")
        ax.set_xlabel("time from swing start (s)")
        ax.set_ylabel("angle from vertical (rad)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        save_figure(fig, path, dpi=120)


def compare_swing(kin: "PlanarKinematics", phase_index: int = 0, params: WalkerParams | None = None,
                  min_frames: int = 5) -> SwingComparison:
    """Simulate a swing phase from its first frame's (q, dq) with the model library and compare it with the data.

    IndexError for a phase that does not exist; ValueError if the first frame has a gap or is a
    state the model refuses (see :func:`kw_mocap_node.synthetic.simulate_walk`).
    """
    from kw_mocap_node.synthetic import simulate_walk

    swings = kin.swing_segments(min_frames)
    if not 0 <= phase_index < len(swings):
        raise IndexError(f"compare_swing: phase {phase_index} asked for, the data have {len(swings)} swing phases")
    seg = swings[phase_index]
    q0, dq0 = kin.model_q[seg.start], kin.model_dq[seg.start]
    if not (np.isfinite(q0).all() and np.isfinite(dq0).all()):
        raise ValueError(f"compare_swing: the first frame of swing phase {phase_index} has a gap")
    # Right after a heel strike the knee is straight; marker noise can make it look slightly
    # hyperextended (q3 > q2), a state the model refuses: start it straight instead.
    q0 = np.array([q0[0], q0[1], min(q0[1], q0[2])])
    t = kin.time[seg.start:seg.stop] - kin.time[seg.start]
    duration = float(t[-1])
    sim = simulate_walk(params, y0=np.concatenate([q0, dq0]), duration=1.5 * duration + 2.0 / kin.rate,
                        rate=kin.rate, stop_at_knee_strike=True)
    simulated = np.full((t.size, 3), np.nan)
    m = min(t.size, sim.q.shape[0])
    simulated[:m] = sim.q[:m]
    if sim.events and sim.events[0][1] == "knee_strike":
        sim_dur = sim.events[0][0]
        simulated[t > sim_dur + 1e-12] = np.nan
    else:
        sim_dur = float("nan")
    measured = kin.model_q[seg.start:seg.stop]
    both = np.isfinite(simulated).all(axis=1) & np.isfinite(measured).all(axis=1)
    rms = np.sqrt(np.mean((simulated[both] - measured[both]) ** 2, axis=0)) if both.any() else np.full(3, np.nan)
    return SwingComparison(t, measured, simulated, rms, seg.t_stop - seg.t_start, sim_dur)
