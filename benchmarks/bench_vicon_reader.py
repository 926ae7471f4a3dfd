"""Vicon CSV reader: frames per second, MB/s and peak memory on a realistic Nexus export,
against pyarrow.csv.read_csv of the same data block (a baseline that checks nothing).

    python benchmarks/bench_vicon_reader.py                  # 150,000 frames at 1000 Hz
    python benchmarks/bench_vicon_reader.py --frames 200000

The file: 50 markers of two subjects (Walker, 24; Rig, 26), X/Y/Z in mm with 4 to 6
significant digits as Nexus writes them, occlusion gaps as runs of empty cells. It is written
in a temporary folder and deleted at the end. Times are the best of ``--repeat`` reads in this
process; the peak memory of each reader is measured in a fresh subprocess (peak RSS, and the
peak minus the RSS before the read, each as a multiple of the file size).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kw_mocap_node.vicon import read_vicon_csv
from kw_mocap_node.vicon.writer import write_vicon_csv

HEADER_ROWS = 5
"""Title, rate, names, components, units: the rows before the data block of a one-section file."""


def realistic_markers(frames: int, rate: float, seed: int = 0) -> dict[str, np.ndarray]:
    """50 marker trajectories (m): a walk along x with a gait-like swing, 1 to 4 gaps each."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / rate
    markers: dict[str, np.ndarray] = {}
    names = [f"Walker:M{k:02d}" for k in range(24)] + [f"Rig:R{k:02d}" for k in range(26)]
    for name in names:
        base = rng.uniform([-2.0, -0.3, 0.02], [2.0, 0.3, 1.2])
        amp = rng.uniform(0.005, 0.15, 3)
        f = rng.uniform(0.5, 1.5)
        xyz = base + amp * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 2 * np.pi, 3))
        xyz += rng.normal(0.0, 5e-5, xyz.shape)
        for _ in range(rng.integers(1, 5)):  # occlusions
            s = int(rng.integers(0, frames))
            xyz[s:s + int(rng.integers(5, 500))] = np.nan
        markers[name] = xyz
    return markers


def write_file(folder: Path, frames: int, rate: float) -> Path:
    """The benchmark file; 2 decimals in mm give 4 to 6 significant digits for 10 mm to 2 m."""
    path = folder / "trial.csv"
    write_vicon_csv(path, rate, markers=realistic_markers(frames, rate), decimals=2)
    return path


def read_project(path: Path) -> int:
    """Rows read by the project's reader (every rule checked, values in SI units)."""
    return read_vicon_csv(path).trajectories.n_rows


def read_baseline(path: Path) -> int:
    """Rows read by pyarrow.csv.read_csv of the data block alone: float64 columns, empty cells null."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    with open(path, "rb") as fh:
        ncols = [fh.readline() for _ in range(HEADER_ROWS)][3].count(b",") + 1
    names = [str(k) for k in range(ncols)]
    table = pa_csv.read_csv(
        path,
        read_options=pa_csv.ReadOptions(skip_rows=HEADER_ROWS, column_names=names),
        convert_options=pa_csv.ConvertOptions(column_types=dict.fromkeys(names, pa.float64())),
    )
    return table.num_rows


READERS = {"reader": read_project, "pyarrow": read_baseline}


def _status_bytes(field: str) -> int:
    """A memory figure of this process from /proc/self/status, in bytes."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def measure_memory(path: Path) -> None:
    """In this (fresh) process: read once, print RSS before and peak RSS in bytes as JSON."""
    which = sys.argv[2]
    # A child starts with its parent's high-water mark; "5" resets it to the current RSS.
    Path("/proc/self/clear_refs").write_text("5")
    before = _status_bytes("VmRSS")
    rows = READERS[which](path)
    print(json.dumps({"rows": rows, "before": before, "peak": _status_bytes("VmHWM")}))


def memory_in_subprocess(which: str, path: Path) -> dict[str, int]:
    """Peak RSS of one read in a fresh interpreter (the imports done before the read)."""
    out = subprocess.run([sys.executable, __file__, "--memory", which, str(path)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


def best_time(fn, path: Path, repeat: int) -> tuple[float, float]:
    """Best wall and CPU time (s) of ``repeat`` reads."""
    walls, cpus = [], []
    for _ in range(repeat):
        c, w = time.process_time(), time.perf_counter()
        fn(path)
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return min(walls), min(cpus)


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--memory":
        measure_memory(Path(sys.argv[3]))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150_000)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = write_file(Path(d), args.frames, args.rate)
        size = path.stat().st_size
        mb = size / 1e6
        print(f"{args.frames} frames x 50 markers at {args.rate:g} Hz, {mb:.1f} MB "
              f"({size / args.frames:.0f} bytes per row), {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
        times = {}
        for which, fn in READERS.items():
            wall, cpu = best_time(fn, path, args.repeat)
            mem = memory_in_subprocess(which, path)
            assert mem["rows"] == args.frames, mem
            times[which] = (wall, cpu)
            print(f"  {which:8s} {wall:6.3f} s ({cpu:6.3f} s CPU, {args.frames / cpu:7.0f} frames per CPU s)  "
                  f"{args.frames / wall:7.0f} frames/s  {mb / wall:6.1f} MB/s  "
                  f"peak RSS {mem['peak'] / size:.2f} x file ({(mem['peak'] - mem['before']) / size:.2f} x for the read, "
                  f"{mem['before'] / 1e6:.0f} MB before)")
        print(f"  reader / pyarrow: time {times['reader'][0] / times['pyarrow'][0]:.2f}, "
              f"CPU time {times['reader'][1] / times['pyarrow'][1]:.2f}")


if __name__ == "__main__":
    main()
