"""Motion-capture throughput (parse + projection + derivatives, frames per second) and the
estimation error table (error against marker noise and rate).

    python benchmarks/bench_mocap.py            # throughput
    python benchmarks/bench_mocap.py --table    # also the error table of docs/mocap.md
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from kw_mocap_node.estimation import estimate, relative_error, swing_samples
from kw_mocap_node.kinematics import differentiate, planar_kinematics
from kw_mocap_node.planar import default_skeleton_map, project
from kw_mocap_node.synthetic import corrupt, simulate_walk, walk_markers, write_markers, write_synthetic_csv
from kw_mocap_node.trial import load_trial
from kw_mocap_node.vicon import read_vicon_csv
from kw_walker import WalkerParams, base_parameters


def throughput(folder: Path, frames: int, extra_markers: int) -> None:
    """Parse, project and differentiate a walk of ``frames`` frames with 24 + extra markers."""
    rate = 100.0
    walk = simulate_walk(duration=(frames - 1) / rate, rate=rate)
    markers = walk_markers(walk)
    rng = np.random.default_rng(0)
    for k in range(extra_markers):  # unused markers, as a real skeleton has
        markers[f"Walker:Extra{k}"] = rng.normal(0, 1, (walk.time.size, 3))
    markers = corrupt(markers, noise=1e-4, seed=1)
    path = folder / "bench.csv"
    write_markers(path, rate, markers, decimals=3)
    n = walk.time.size
    size = path.stat().st_size / 1e6
    t0 = time.perf_counter()
    vf = read_vicon_csv(path)
    t1 = time.perf_counter()
    planar = project(vf, default_skeleton_map())
    t2 = time.perf_counter()
    kin = planar_kinematics(planar, cutoff=10.0)
    t3 = time.perf_counter()
    # Baseline in the same process: a plain numpy.loadtxt of the same data block.
    t4 = time.perf_counter()
    np.loadtxt(path, delimiter=",", skiprows=5)
    t5 = time.perf_counter()
    print(f"{n} frames x {len(markers)} markers ({size:.1f} MB):")
    print(f"  parse      {t1 - t0:7.3f} s  {n / (t1 - t0):12.0f} frames/s  (numpy.loadtxt alone: {t5 - t4:.3f} s, ratio {(t1 - t0) / (t5 - t4):.2f})")
    print(f"  projection {t2 - t1:7.3f} s  {n / (t2 - t1):12.0f} frames/s")
    print(f"  segments + derivatives{t3 - t2:7.3f} s  {n / (t3 - t2):12.0f} frames/s  ({len(kin.events)} events)")
    print(f"  total      {t3 - t0:7.3f} s  {n / (t3 - t0):12.0f} frames/s")
    t6 = time.perf_counter()
    differentiate(planar.q, rate, 10.0)
    print(f"  derivatives of 5 links alone: {n / (time.perf_counter() - t6):.0f} frames/s")


def table(folder: Path, seeds: int = 3) -> None:
    """Relative error of the parameter vector a1..a9 through the whole pipeline, per method.

    llse and bounded use the filtered derivatives (cutoff per row; trim max(20 ms, 0.5 / cutoff));
    weak needs only the angles (no filter; 20 ms trimmed), so its rows have no cutoff.
    """
    p = WalkerParams()
    a = base_parameters(p)
    noises = (0.0, 1e-5, 1e-4, 5e-4, 1e-3)
    settings = (("llse", 100.0, None), ("llse", 100.0, 10.0), ("llse", 100.0, 20.0), ("llse", 200.0, None),
                ("llse", 200.0, 20.0), ("llse", 500.0, None), ("llse", 500.0, 40.0),
                ("bounded", 100.0, None), ("bounded", 100.0, 20.0), ("bounded", 200.0, 20.0), ("bounded", 500.0, 40.0),
                ("weak", 100.0, None), ("weak", 200.0, None), ("weak", 500.0, None))
    print("| method | rate (Hz) | cutoff (Hz) | " + " | ".join(f"noise {n * 1e3:g} mm" for n in noises) + " |")
    print("|---|---|---|" + "---|" * len(noises))
    for method, rate, cutoff in settings:
        row = []
        for noise in noises:
            errs = []
            for seed in range(seeds if noise else 1):
                path = folder / "t.csv"
                write_synthetic_csv(path, rate=rate, duration=3.0, noise=noise, seed=seed)
                kin = load_trial(str(path), cutoff=cutoff).kin
                s = swing_samples(kin, margin=0.02 if cutoff is None else max(0.02, 0.5 / cutoff))
                est = estimate(method, s, kin.rate, ms=p.ms, b1=p.b1, g=p.g)
                errs.append(relative_error(est.a, a))
            row.append(f"{np.mean(errs) * 100:.3g} %")
        print(f"| {method} | {rate:g} | {'none' if cutoff is None else f'{cutoff:g}'} | " + " | ".join(row) + " |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--extra-markers", type=int, default=38, help="markers beyond the 12 of the layout (50 in all)")
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--table-only", action="store_true", help="the error table without the throughput run")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        if not args.table_only:
            throughput(Path(d), args.frames, args.extra_markers)
        if args.table or args.table_only:
            table(Path(d))


if __name__ == "__main__":
    main()
