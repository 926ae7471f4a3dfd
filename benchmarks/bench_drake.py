"""Speed of the compass gait against Drake's CompassGait (pydrake): same parameters, accuracy and steps.

Prints, all measured in one run on this machine, each figure the best of ``--repeat`` and in CPU
time of the process (the machine is shared: CPU time does not count the time others hold the
cores; on an idle machine it is the wall time), the command's wall time beside it:

- Drake's ``CompassGait`` (its C++ system in a ``Simulator``, timed in a process of its own:
  the Python of a venv holding pydrake) over ``--steps`` walking steps from the limit cycle, with
  no Python in the loop, ms per walking step; with its default integrator (error-controlled
  runge_kutta3) and with runge_kutta5, each held to the accuracy 1e-10, and, for reference, the
  default integrator with only the context's accuracy set, as in Drake's examples (the
  Simulator's integrator then keeps its own target accuracy, 1e-4, and says so);
- this library's compass mode (``SimConfig(model="compass", rtol=1e-10)``) on the same
  parameters from the same state: ms per step of ``Walker.run_steps`` (events, no dense output)
  and of ``StepMapper.step``, and the ratios to the faster Drake integrator held to 1e-10;
- the command, ``kw_walker simulate --model compass --steps N`` in fresh processes for N = 10
  and ``--command-steps`` (10000: its start-up varies more from run to run than 1000 steps
  cost): ms per step as the slope between the two, the start-up as what is left of the 10-step
  run, the ratio; and ``kw_walker simulate --steps 10`` (the kneed walker, default preset, from
  its fixed point);
- the limit cycles: each Drake run's state just before a collision (after ``--converge``
  steps) against the library's fixed point (Newton), their largest difference and the periods;
  the library's state just after a collision against Drake's as quoted to five digits (the start).

Parameters: Drake's ``CompassGaitParams`` defaults (mass_hip 10, mass_leg 5, length_leg 1,
center_of_mass_leg 0.5, gravity 9.81, slope 0.0525), mapped by :func:`compass_params`. Drake
measures angles the other way round (its stance and swing angles are minus the library's q1,
q2); the states printed are the library's.

Drake is used here only, never by the project: install it in a venv of its own and pass that
venv's Python, e.g.

    python3 -m venv drake-venv && drake-venv/bin/pip install drake
    python benchmarks/bench_drake.py --drake-python drake-venv/bin/python

Run: python benchmarks/bench_drake.py --drake-python PYTHON [--steps 1000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ACCURACY = 1e-10
DRAKE_DEFAULTS = dict(mass_hip=10.0, mass_leg=5.0, length_leg=1.0, center_of_mass_leg=0.5, gravity=9.81,
                      slope=0.0525)
# Drake's limit cycle just after a collision as quoted to five digits, in the library's angles (q1, q2, dq1,
# dq2): the runs' start.
DRAKE_LIMIT_CYCLE = (0.21877, -0.32377, -1.09287, -0.37613)
# Drake's integrators timed: (scheme, whether the integrator itself is held to ACCURACY). The
# Simulator's default integrator keeps its own target accuracy (1e-4) when only the context's
# accuracy is set, as in Drake's examples; that setting is timed too, labelled as such.
DRAKE_RUNS = (("runge_kutta3", True), ("runge_kutta5", True), ("runge_kutta3", False))


def drake_worker(steps: int, repeat: int, state: list[float], converge: int) -> dict:
    """Drake's part, run by the pydrake venv's Python (only pydrake is imported).

    For each of :data:`DRAKE_RUNS`: ``converge`` steps from ``state`` (Drake's stance, swing,
    stancedot, swingdot) watched by a monitor, for the collision times, the period and the
    state just before the last collision; then the best time of ``repeat`` unwatched runs (no
    Python in the loop) over ``steps`` periods, to half a period past the steps-th collision,
    whose collisions are counted from the stance toe's position.
    """
    t0 = time.perf_counter()
    from pydrake.examples import CompassGait
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import EventStatus
    t_import = time.perf_counter() - t0

    def simulator(scheme: str, held: bool):
        plant = CompassGait()
        sim = Simulator(plant)
        if scheme != "runge_kutta3":  # the Simulator's default
            ResetIntegratorFromFlags(sim, scheme, 0.1)
        ctx = sim.get_mutable_context()
        ctx.SetAccuracy(ACCURACY)
        if held:
            sim.get_mutable_integrator().set_target_accuracy(ACCURACY)
        ctx.get_mutable_continuous_state_vector().SetFromVector(state)
        sim.Initialize()
        return plant, sim, ctx

    def toe(ctx) -> float:
        return float(ctx.get_discrete_state(0).GetAtIndex(0))

    results = []
    for scheme, held in DRAKE_RUNS:
        # A step ends at the witness's zero and the reset is applied at the start of the next
        # one (the toe moves then): the state the monitor saw before is the pre-collision one.
        plant, sim, ctx = simulator(scheme, held)
        times, toes, last = [], [toe(ctx)], [0.0, []]

        def monitor(c):
            if toe(c) != toes[-1]:
                toes.append(toe(c))
                times.append(last[0])
                if len(times) >= converge:
                    return EventStatus.ReachedTermination(plant, "steps done")
            last[0], last[1] = c.get_time(), list(c.get_continuous_state_vector().CopyToVector())
            return EventStatus.DidNothing()

        sim.set_monitor(monitor)
        sim.AdvanceTo(10.0 * converge)
        pre_collision = last[1]
        period = times[-1] - times[-2]
        step_length = toes[-1] - toes[-2]
        t_end = times[0] + (steps - 0.5) * period
        best = float("inf")
        for _ in range(repeat):
            _p, sim, ctx = simulator(scheme, held)
            t0 = time.process_time()
            sim.AdvanceTo(t_end)
            best = min(best, time.process_time() - t0)
        taken = round(toe(ctx) / step_length)
        if taken != steps:
            raise RuntimeError(f"Drake ({scheme}): {taken} collisions in {t_end} s, not {steps}")
        integ = sim.get_integrator()
        results.append({"scheme": scheme, "held": held, "target_accuracy": integ.get_target_accuracy(),
                        "seconds_per_step": best * period / t_end, "period": period,
                        "pre_collision": pre_collision, "integrator": type(integ).__name__,
                        "integrator_steps_per_step": integ.get_num_steps_taken() * period / t_end,
                        "derivatives_per_step": integ.get_num_derivative_evaluations() * period / t_end})
    return {"import_seconds": t_import, "runs": results}


def compass_params(mass_hip: float, mass_leg: float, length_leg: float, center_of_mass_leg: float,
                   gravity: float, slope: float):
    """Drake's compass gait as the library's parameters for ``model="compass"``.

    With the knee locked the dynamics see only the leg length L = ls + lt, and the leg's point
    mass by its distance from the hip (b2, the thigh mass's, with the shank massless, ms = 0)
    and from the foot (ls + a2): here b2 = center_of_mass_leg and ls + a2 = length_leg -
    center_of_mass_leg, split evenly (the knee is where the split puts it, unused).
    """
    from kw_walker.params import WalkerParams

    below = length_leg - center_of_mass_leg  # the mass's distance from the foot
    ls = 0.5 * below
    return WalkerParams(a1=0.5 * ls, b1=0.5 * ls, a2=below - ls, b2=center_of_mass_leg, mH=mass_hip, mt=mass_leg,
                        ms=0.0, g=gravity, slope=slope).validated(model="compass")


def best_of(fn, repeat: int) -> float:
    """Best CPU time of this process over ``repeat`` calls, s."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def command_seconds(args: list[str], repeat: int, steps: int, env: dict[str, str] | None = None
                    ) -> tuple[float, float]:
    """(wall, CPU) time, s, each the best of ``repeat`` runs of ``kw_walker <args>`` in fresh
    processes (the output is checked for the steps), in ``env`` if given."""
    cmd = [sys.executable, "-m", "kw_walker.cli", *args]

    def children_cpu() -> float:
        use = resource.getrusage(resource.RUSAGE_CHILDREN)
        return use.ru_utime + use.ru_stime

    def run() -> tuple[float, float]:
        t0, c0 = time.perf_counter(), children_cpu()
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env).stdout
        wall, cpu = time.perf_counter() - t0, children_cpu() - c0
        if not out.startswith(f"{steps} steps"):
            raise RuntimeError(f"{' '.join(cmd)}: unexpected output {out[:80]!r}")
        return wall, cpu

    run()  # numba's cache filled, if it was not
    times = [run() for _ in range(repeat)]
    return min(w for w, _c in times), min(c for _w, c in times)


def main() -> int:
    """Run the benchmark and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drake-python", default=os.environ.get("DRAKE_PYTHON"),
                    help="a Python with pydrake (pip install drake in a venv of its own; default: $DRAKE_PYTHON)")
    ap.add_argument("--steps", type=int, default=1000, help="walking steps of each run")
    ap.add_argument("--repeat", type=int, default=5, help="runs of each measurement, the best taken")
    ap.add_argument("--converge", type=int, default=30, help="steps Drake walks before its limit cycle is read")
    ap.add_argument("--command-steps", type=int, default=10000,
                    help="steps of the command's long run (its slope against 10 steps; the start-up varies by "
                         "some 0.1 s from run to run on a shared machine, so the long run must be longer than that)")
    ap.add_argument("--drake-worker", metavar="JSON", help=argparse.SUPPRESS)  # this script's Drake part
    args = ap.parse_args()
    if args.drake_worker is not None:
        job = json.loads(args.drake_worker)
        print(json.dumps(drake_worker(job["steps"], job["repeat"], job["state"], job["converge"])))
        return 0
    if not args.drake_python:
        ap.error("give --drake-python: the Python of a venv with pydrake "
                 "(python3 -m venv drake-venv && drake-venv/bin/pip install drake)")

    import numpy as np

    from kw_walker.analysis import fixed_point
    from kw_walker.model import EventType, Phase, SimConfig, StepMapper, Walker, WalkerState

    q1, q2, d1, d2 = DRAKE_LIMIT_CYCLE
    job = {"steps": args.steps, "repeat": args.repeat, "state": [-q1, -q2, -d1, -d2], "converge": args.converge}
    out = subprocess.run([args.drake_python, __file__, "--drake-worker", json.dumps(job)], capture_output=True,
                         text=True, check=True).stdout
    drake = json.loads(out)

    params = compass_params(**DRAKE_DEFAULTS)
    config = SimConfig(model="compass", rtol=ACCURACY)
    state = WalkerState((q1, q2, q2), (d1, d2, d2), Phase.LOCKED)
    walker = Walker(params, config, state)
    walker.run_steps(10, dense=False)  # kernels loaded

    def walk() -> None:
        walker.reset(state)
        walker.run_steps(args.steps, dense=False)

    lib_ms = best_of(walk, args.repeat) / args.steps * 1e3
    if walker.step != args.steps or walker.fallen:
        raise RuntimeError(f"the library walked {walker.step} steps (fallen: {walker.fallen})")
    mapper = StepMapper(params, config)
    y0 = np.array([q1, q2, q2, d1, d2, d2])

    def step_map() -> None:
        y = y0
        for _ in range(args.steps):
            y = mapper.step(y).y

    map_ms = best_of(step_map, args.repeat) / args.steps * 1e3

    with tempfile.TemporaryDirectory() as tmp:
        yaml_file = Path(tmp) / "compass.yaml"
        yaml_file.write_text("".join(f"{k}: {v!r}\n" for k, v in params.as_dict().items()))
        common = ["simulate", "--model", "compass", "--params", str(yaml_file), "--rtol", repr(ACCURACY),
                  "--state", ",".join(map(repr, (q1, q2, q2, d1, d2, d2)))]
        short, n_long = 10, args.command_steps
        wall_short, t_short = command_seconds([*common, "--steps", str(short)], args.repeat, short)
        wall_long, t_long = command_seconds([*common, "--steps", str(n_long)], args.repeat, n_long)
    cmd_ms = (t_long - t_short) / (n_long - short) * 1e3
    startup = t_short - short * cmd_ms * 1e-3
    wall_kneed, t_kneed = command_seconds(["simulate", "--steps", "10"], args.repeat, 10)

    held = [r for r in drake["runs"] if r["held"]]
    best_drake = min(held, key=lambda r: r["seconds_per_step"])
    ref_ms = best_drake["seconds_per_step"] * 1e3
    print(f"compass gait, Drake's default parameters {DRAKE_DEFAULTS}, accuracy {ACCURACY:g}, "
          f"{args.steps} steps from Drake's limit cycle; CPU time, best of {args.repeat}")
    print(f"{'':<72} {'ms/step':>9} {'vs Drake ' + best_drake['scheme']:>22}")
    for r in drake["runs"]:
        label = (f"Drake CompassGait, {r['scheme']}, target accuracy {r['target_accuracy']:g}"
                 + ("" if r["held"] else " (context only)"))
        ms = r["seconds_per_step"] * 1e3
        print(f"{label:<72} {ms:9.4f} {ref_ms / ms:21.2f}x")
    rows = (("this library, Walker.run_steps (events, no dense output)", lib_ms),
            ("this library, StepMapper.step", map_ms),
            (f"the command, kw_walker simulate (slope 10 .. {n_long} steps)", cmd_ms))
    for label, ms in rows:
        print(f"{label:<72} {ms:9.4f} {ref_ms / ms:21.1f}x")
    for r in drake["runs"]:
        print(f"Drake {r['scheme']} at {r['target_accuracy']:g}: {r['integrator_steps_per_step']:.0f} integrator "
              f"steps and {r['derivatives_per_step']:.0f} derivative evaluations per walking step")
    print(f"import pydrake: {drake['import_seconds']:.2f} s")
    print(f"the command: {t_short:.3f} s of CPU for 10 steps ({wall_short:.3f} s wall), {t_long:.3f} s for {n_long} "
          f"({wall_long:.3f} s wall); start-up {startup:.3f} s of CPU")
    print(f"kw_walker simulate --steps 10 (kneed walker, default preset, from its fixed point): {t_kneed:.3f} s "
          f"of CPU, {wall_kneed:.3f} s wall")

    fp = fixed_point(params, config, guess=np.array([q1 - q2, d1, d2]))
    heel = [e for e in Walker(params, config, fp.state).run_steps(1, dense=False) if e.type is EventType.HEEL_STRIKE][0]
    lib_pre = np.array([heel.q_minus[0], heel.q_minus[1], heel.dq_minus[0], heel.dq_minus[1]])
    lib_post = np.array([fp.state.q[0], fp.state.q[1], fp.state.dq[0], fp.state.dq[1]])
    walked = np.array([walker.q[0], walker.q[1], walker.dq[0], walker.dq[1]])
    fmt = dict(precision=6, floatmode="fixed", sign=" ")
    print("limit cycle (q1, q2, dq1, dq2; Drake's angles are minus the library's):")
    print(f"  {'just before a collision, this library (fixed point, Newton)':<62} {np.array2string(lib_pre, **fmt)}, "
          f"period {fp.period:.6f} s")
    for r in drake["runs"]:
        drake_pre = -np.array(r["pre_collision"])
        print(f"  {'just before a collision, Drake ' + r['scheme'] + ' at ' + format(r['target_accuracy'], 'g'):<62} "
              f"{np.array2string(drake_pre, **fmt)}, period {r['period']:.6f} s; largest difference "
              f"{np.max(np.abs(drake_pre - lib_pre)):.1e}, period {abs(r['period'] - fp.period):.1e} s")
    quoted = np.array(DRAKE_LIMIT_CYCLE)
    print(f"  {'just after a collision, Drake (as quoted, the start)':<62} {np.array2string(quoted, **fmt)}")
    print(f"  {'just after a collision, this library (fixed point)':<62} {np.array2string(lib_post, **fmt)}")
    print(f"  {'just after a collision, this library after its last step':<62} {np.array2string(walked, **fmt)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
