"""Speed of the basin sweep: a 50 x 50 slice of up to 50 steps per point, on every engine.

Prints, all measured in this process on this machine:

- the slice (scuffing ignored, the thesis's larger basin; and both policies as in Fig. 3-6) on
  the local pool with every core, in this process (1 worker), and on a local Dask cluster with 1 and 2 workers (first run with cold workers, then
  warm), with the speed-up over 1 worker;
- a straightforward scipy solve_ivp implementation of the same criterion (DOP853 with terminal
  events, one walking step per solve, ``bench_walker.scipy_step``) timed on a seeded random
  subset of the grid points and extrapolated to the whole slice (said so in the output), its
  agreement with the library on that subset, and the ratio;
- the linearity: time per step when every point walks a fixed number of steps (10 .. 80,
  no early exit), and time per point of 25 x 25 against 50 x 50 slices.

Run: python benchmarks/bench_basin.py [--subset 60] [--no-dask]
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from bench_walker import PARAMS, ScipyFall, scipy_step
from kw_walker.analysis import fixed_point
from kw_walker.basin import CONVERGED, FELL, WALKED, compute_basin, walk_outcome
from kw_walker.model import SimConfig, StepMapper, reduced_from_state, state_from_reduced
from kw_walker.sweep import default_workers

CFG = SimConfig()
GRID = dict(n=(50, 50), max_steps=50)


def scipy_outcome(x: np.ndarray, max_steps: int, tol: float = 1e-3) -> tuple[int, int]:
    """The thesis's criterion with the scipy reference step (scuffing ignored)."""
    for n in range(max_steps):
        try:
            y = scipy_step(state_from_reduced(x, PARAMS.slope), 1e-11)
        except ScipyFall:
            return FELL, n
        xn = reduced_from_state(y)
        if np.linalg.norm(xn - x) < tol:
            return CONVERGED, n + 1
        x = xn
    return WALKED, max_steps


def timed(fn, *args, **kw) -> tuple[float, object]:
    """(seconds, result) of one call."""
    t0 = time.perf_counter()
    r = fn(*args, **kw)
    return time.perf_counter() - t0, r


def main() -> int:
    """Run the benchmark and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", type=int, default=60, help="grid points timed with scipy (extrapolated)")
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask local cluster")
    args = ap.parse_args()

    cores = default_workers()
    fp = fixed_point(PARAMS, CFG)
    print(f"basin slice 50 x 50, up to 50 steps per point, interleg angle {fp.x[0]:.6f} rad, "
          f"Table 3.1, g = {PARAMS.g}, slope = {PARAMS.slope}; {cores} cores")
    ign = dict(GRID, policies=("ignore",))
    t_one, ref = timed(compute_basin, PARAMS, CFG, workers=1, **ign)
    steps = int(ref.steps.sum())
    print(f"  steps taken in the slice (scuff ignore): {steps} ({steps / ref.done.size:.1f} per point, "
          f"{100 * ref.walks('ignore').mean():.1f} % of the points walk)")
    rows = [("in this process (1 worker)", t_one, t_one)]
    for w in sorted({2, cores}):
        cold, r = timed(compute_basin, PARAMS, CFG, workers=w, **ign)  # includes starting the pool
        assert np.array_equal(r.outcome, ref.outcome) and np.array_equal(r.steps, ref.steps)
        warm, r = timed(compute_basin, PARAMS, CFG, workers=w, **ign)
        rows.append((f"local pool, {w} workers", cold, warm))
    dask_rows = []
    if not args.no_dask:
        from distributed import LocalCluster

        for w in (1, 2):
            with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address=None, silence_logs=40) as cluster:
                cold, r = timed(compute_basin, PARAMS, CFG, scheduler=cluster.scheduler_address, **ign)
                assert np.array_equal(r.outcome, ref.outcome) and np.array_equal(r.steps, ref.steps)
                warm, r = timed(compute_basin, PARAMS, CFG, scheduler=cluster.scheduler_address, **ign)
                dask_rows.append((f"Dask local cluster, {w} worker(s)", cold, warm))
    print(f"\n  {'engine (scuff ignore)':<34} {'first run s':>11} {'warm s':>8} {'vs 1 worker':>12}")
    for name, cold, warm in rows + dask_rows:
        print(f"  {name:<34} {cold:11.3f} {warm:8.3f} {t_one / warm:11.2f}x")
    t_both_pool, both = timed(compute_basin, PARAMS, CFG, workers=cores, **GRID)
    t_both_one, _ = timed(compute_basin, PARAMS, CFG, workers=1, **GRID)
    print(f"  both policies (Fig. 3-6): {t_both_pool:.3f} s on {cores} workers, {t_both_one:.3f} s in this process")
    best = min(w for _n, _c, w in rows)
    print(f"  target <= 5 s for the slice on this machine: {'met' if best <= 5 else 'MISSED'} "
          f"(best warm {best:.3f} s)")

    # scipy reference on a subset, extrapolated.
    rng = np.random.default_rng(0)
    pick = rng.choice(ref.done.size, size=min(args.subset, ref.done.size), replace=False)
    ii, jj = np.unravel_index(pick, ref.done.shape)
    t0 = time.perf_counter()
    sc = [scipy_outcome(np.array([ref.angle, ref.dq1[i], ref.dq2[j]]), 50) for i, j in zip(ii, jj)]
    t_sc = time.perf_counter() - t0
    mapper = StepMapper(PARAMS, CFG)
    t0 = time.perf_counter()
    own = [walk_outcome(mapper, np.array([ref.angle, ref.dq1[i], ref.dq2[j]]), 50) for i, j in zip(ii, jj)]
    t_own = time.perf_counter() - t0
    same_class = sum((a[0] == FELL) == (b[0] == FELL) for a, b in zip(sc, own))
    same_steps = sum(a == b for a, b in zip(sc, own))
    sc_steps = sum(s for _o, s in sc)
    per_point = t_sc / len(pick)
    print(f"\n  scipy solve_ivp reference (rtol 1e-11), {len(pick)} random grid points ({sc_steps} steps): "
          f"{t_sc:.2f} s = {1e3 * per_point:.1f} ms per point")
    print(f"  EXTRAPOLATED to the 2500 points: {per_point * ref.done.size:.1f} s on one core "
          f"(this library on the same subset: {t_own:.3f} s, {t_sc / t_own:.0f}x faster per point)")
    print(f"  ratio scipy (extrapolated, 1 core) / this library (1 worker): {per_point * ref.done.size / t_one:.0f}x; "
          f"/ best engine: {per_point * ref.done.size / best:.0f}x")
    print(f"  agreement on the subset: walks-or-falls {same_class}/{len(pick)}, "
          f"outcome and step count {same_steps}/{len(pick)}")

    # Linearity.
    print("\n  linearity in steps (points near the fixed point, no early exit):")
    xs = [fp.x + d for d in np.random.default_rng(1).uniform(-0.01, 0.01, (20, 3))]
    for n in (10, 20, 40, 80):
        t, _ = timed(lambda: [walk_outcome(mapper, x, n, tol=1e-300) for x in xs])
        print(f"    {n:3d} steps per point: {1e3 * t / (n * len(xs)):.4f} ms per step")
    t25, r25 = timed(compute_basin, PARAMS, CFG, workers=1, n=(25, 25), max_steps=50, policies=("ignore",))
    print(f"  linearity in grid points (1 worker): 25 x 25 {t25:.3f} s = {1e3 * t25 / 625:.3f} ms per point "
          f"({1e3 * t25 / r25.steps.sum():.4f} ms per step); 50 x 50 {t_one:.3f} s = {1e3 * t_one / 2500:.3f} ms "
          f"per point ({1e3 * t_one / steps:.4f} ms per step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
