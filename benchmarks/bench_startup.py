"""Start-up of ``kw_walker simulate --steps 10``: the kernels compiled ahead of time against
numba's JIT, and where the time goes.

Prints, each figure the best of ``--repeat`` runs in fresh processes, wall and CPU time (the
machine is shared: CPU time does not count the time others hold the cores):

- the baseline of the same run, ``python -c pass`` (the interpreter alone) and ``python -c
  "import numpy"``;
- ``kw_walker simulate --steps 10`` with the compiled kernels and with the JIT
  (``KW_WALKER_KERNELS=jit``, numba's cache warm), their ratio, and each against the interpreter;
- ``--steps --long`` (default 1000) with the compiled kernels: the cost per step as the slope
  between the two, and the start-up as what is left of the 10-step run;
- the phases of one 10-step run inside its process (``time.perf_counter``): numpy, the compiled
  module, the model's modules and the command's, the fixed point (Newton from the printed gait),
  the ten steps and their printing.

Run: python benchmarks/bench_startup.py [--repeat 7] [--long 1000]
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

from bench_drake import command_seconds

PHASES = """
import time; t0 = time.perf_counter()
import numpy
t1 = time.perf_counter()
from kw_walker import kernels; kernels.run
t2 = time.perf_counter()
from kw_walker import cli, analysis, model
t3 = time.perf_counter()
params, config = cli.model_from_args(cli.build_parser(only="simulate").parse_args(["simulate"]))
state = analysis.default_state(params, config)
t4 = time.perf_counter()
import contextlib, io
with contextlib.redirect_stdout(io.StringIO()):
    cli.main(["simulate", "--steps", "10"])  # the fixed point is cached: the walk and its printing
t5 = time.perf_counter()
print(kernels.KIND, t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
"""


def python_seconds(code: str, repeat: int, env: dict[str, str] | None = None) -> tuple[float, float]:
    """(wall, CPU) time, s, each the best of ``repeat`` runs of ``python -c code``."""
    def run() -> tuple[float, float]:
        use0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=env, capture_output=True)
        use1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        return time.perf_counter() - t0, use1.ru_utime + use1.ru_stime - use0.ru_utime - use0.ru_stime

    times = [run() for _ in range(repeat)]
    return min(w for w, _c in times), min(c for _w, c in times)


def main() -> int:
    """Run the benchmark and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="runs per figure (the best is kept)")
    ap.add_argument("--long", type=int, default=1000, help="steps of the long run (the slope against 10)")
    args = ap.parse_args()
    jit_env = {**os.environ, "KW_WALKER_KERNELS": "jit"}
    aot_env = {k: v for k, v in os.environ.items() if k != "KW_WALKER_KERNELS"}

    bare = python_seconds("pass", args.repeat)
    np_only = python_seconds("import numpy", args.repeat)
    short = ["simulate", "--steps", "10"]
    aot = command_seconds(short, args.repeat, 10, aot_env)
    jit = command_seconds(short, args.repeat, 10, jit_env)
    long = command_seconds(["simulate", "--steps", str(args.long)], args.repeat, args.long, aot_env)
    per_step = (long[1] - aot[1]) / (args.long - 10)

    print(f"python -c pass:                         {bare[0]:.3f} s wall, {bare[1]:.3f} s CPU")
    print(f"python -c 'import numpy':               {np_only[0]:.3f} s wall, {np_only[1]:.3f} s CPU")
    print(f"kw_walker simulate --steps 10, compiled: {aot[0]:.3f} s wall, {aot[1]:.3f} s CPU "
          f"({aot[0] / bare[0]:.1f}x the interpreter's wall time)")
    print(f"kw_walker simulate --steps 10, JIT:      {jit[0]:.3f} s wall, {jit[1]:.3f} s CPU "
          f"({jit[0] / bare[0]:.1f}x the interpreter's)")
    print(f"compiled against JIT: {jit[0] / aot[0]:.2f}x faster (wall), {jit[1] / aot[1]:.2f}x (CPU)")
    print(f"--steps {args.long}, compiled: {long[0]:.3f} s wall, {long[1]:.3f} s CPU: "
          f"{per_step * 1e3:.3f} ms of CPU per step, start-up {aot[1] - 10 * per_step:.3f} s of CPU")

    for kind, env in (("compiled", aot_env), ("JIT", jit_env)):
        rows = [subprocess.run([sys.executable, "-c", PHASES], env=env, check=True, capture_output=True,
                               text=True).stdout.split() for _ in range(args.repeat)]
        best = [min(float(r[i]) for r in rows) for i in range(1, 6)]
        assert all(r[0] == ("aot" if kind == "compiled" else "jit") for r in rows), rows
        print(f"phases ({kind}, best of {args.repeat}, s): numpy {best[0]:.3f}, kernels {best[1]:.3f}, "
              f"model and command modules {best[2]:.3f}, fixed point {best[3]:.3f}, ten steps printed {best[4]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
