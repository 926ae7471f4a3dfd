"""Switch-to-clutch latency through real processes, per board adapter, and the clutch delay the
walker survives.

1. Latency. For each board (``sim``: the controller plays the board on ROS; ``serial``: the
   emulated board on a pty pair; ``can``: python-can ``udp_multicast``) this process publishes
   switch events on ``/board/switches`` as the simulator does, one stride after another, each
   after the previous clutch state came back, and prints in milliseconds the median and p99 of

   * round trip: the event published to ``/board/clutch_state`` received (this process's clock):
     DDS to the emulator, the wire, the controller, the wire back, DDS back;
   * controller: the switch event's board time to the command written (the node's own figure,
     read from ``/diagnostics``);

   and the ratio of each round trip to that of board ``sim`` (the baseline in the same run: the
   same two DDS hops without a wire and an emulator).
2. Sweep. Simulator (clutch knees, ``scuff:=fall``, real time) + emulator (serial) + controller;
   the emulator delays every clutch command by ``clutch_delay``; for each delay the walk runs
   until a fall or ``--steps`` heel strikes. It prints steps-before-fall per delay and the largest
   delay that still walked ``--steps`` steps, and plots steps-before-fall against delay (PNG).

Not in a private network namespace already, it re-runs itself in one (``unshare -n``, loopback
only, multicast on), so that nothing leaves the host and ``udp_multicast`` works.

Usage: python benchmarks/bench_clutch_latency.py [--n 400] [--steps 50] [--delays 0,0.05,...]
       [--refine 3] [--plot clutch_delay_sweep.png] [--no-sweep] [--no-latency]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from conftest import RosClient  # noqa: E402
from harness import ProcessGroup, next_domain_id, ros_environment  # noqa: E402
from test_controller_node import (  # noqa: E402
    STRIDE, Watch, enable_loopback_multicast, private_netns_reason, start_controller,
    start_emulator, status_values)
from test_hil_walk import Gait  # noqa: E402

NETNS_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"


class Rig:
    """The processes of one run in a fresh ROS domain, and a client node in this process."""

    def __init__(self, tmp: Path) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        self.env = ros_environment(next_domain_id())
        os.environ.update({k: self.env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                                      "RMW_IMPLEMENTATION")})
        self.group = ProcessGroup(self.env, tmp / "logs")
        self.client = RosClient()
        self.watch = Watch(self.client)

    def close(self) -> None:
        """Stop every process (SIGINT) and the client."""
        self.group.stop_all()
        self.client.close()


def start_board(rig: Rig, board: str, tmp: Path, *emulator_params: str) -> list[str]:
    """Start the emulator for ``board`` (none for sim); return the controller's parameters."""
    if board == "sim":
        return ["-p", "board:=sim"]
    _, reach = start_emulator(rig.group, "emulator", board, tmp, *emulator_params)
    return reach


def latency_run(board: str, n: int, tmp: Path) -> tuple[np.ndarray, dict[str, str]]:
    """Round trips (s) of ``n`` switch events through ``board``, and the controller's latency figures."""
    rig = Rig(tmp)
    try:
        reach = start_board(rig, board, tmp)
        start_controller(rig.group, *reach, "-p", "debounce:=0.0")
        w = rig.watch
        w.until(lambda: w.state is not None and w.state.link_up, f"{board}: the controller's link up", timeout=30)
        w.arm_and_sync()
        rtts = []
        for i in range(n):
            k = len(w.clutch_states)
            t0 = time.monotonic()
            w.switch(STRIDE[i % 4])
            w.until(lambda: len(w.clutch_states) > k, f"{board}: clutch state {i}")
            rtts.append(time.monotonic() - t0)
        count = str(min(n + 1, 1000))  # and the synchronising landing
        w.until(lambda: w.status("latency") is not None and status_values(w.status("latency"))["count"] == count,
                "the controller's latency figures", timeout=10)
        return np.array(rtts), status_values(w.status("latency"))
    finally:
        rig.close()


def walk_trial(delay: float, steps: int, tmp: Path) -> int:
    """Heel strikes before a fall (``steps`` if none) with the board's clutch delayed by ``delay`` s."""
    rig = Rig(tmp)
    try:
        gait = Gait(rig.client)
        reach = start_board(rig, "serial", tmp, "-p", f"clutch_delay:={delay!r}")
        # The walker's own tolerance is measured: the controller must not call the delay a mismatch.
        start_controller(rig.group, *reach, "-p", "clutch_timeout:=5.0")
        w = rig.watch
        w.until(lambda: w.state is not None and w.state.link_up, "the controller's link up", timeout=30)
        assert w.call("arm").success  # before the simulator: its set-down landing syncs the controller
        rig.group.start("sim", "kw_sim_node", "--ros-args", "-p", "knee_mode:=clutch", "-p", "scuff:=fall",
                        "-p", "initial_stance:=outer", "-p", "publish_rate:=50.0", "-p", "publish_clock:=false", "-p", "real_time_factor:=1.0")
        rig.client.spin_until(lambda: gait.heel_strikes >= steps or bool(gait.falls), 2 * steps + 30,
                              f"{steps} heel strikes or a fall")
        return min(gait.heel_strikes, steps)
    finally:
        rig.close()


def ms(x: float) -> str:
    """Seconds as milliseconds, 3 decimals."""
    return f"{x * 1e3:8.3f}"


def latency_table(n: int, tmp: Path) -> None:
    """Print the latency table (see the module docstring)."""
    boards = ["sim", "serial"] + ([] if private_netns_reason() else ["can"])
    results = {b: latency_run(b, n, tmp / b) for b in boards}
    base = float(np.median(results["sim"][0]))
    print(f"switch to clutch, {n} events per board (ms)")
    print(f"{'board':8s} {'rtt median':>10s} {'rtt p99':>10s} {'ctl median':>10s} {'ctl p99':>10s}  rtt / sim")
    for b, (rtt, lat) in results.items():
        print(f"{b:8s} {ms(np.median(rtt)):>10s} {ms(np.percentile(rtt, 99)):>10s} "
              f"{ms(float(lat['median_s'])):>10s} {ms(float(lat['p99_s'])):>10s}  {np.median(rtt) / base:6.2f}")
    if "can" not in results:
        print(f"can: not measured ({private_netns_reason()})")


def sweep(delays: list[float], steps: int, refine: int, tmp: Path, plot: Path) -> None:
    """Run the delay sweep (the grid, then ``refine`` bisections between the largest delay that
    walked and the smallest that fell), print it, and plot it to ``plot``."""
    results: dict[float, int] = {}
    print(f"clutch delay sweep (serial board, real time, up to {steps} steps)")

    def trial(d: float) -> bool:
        results[d] = walk_trial(d, steps, tmp / f"delay{len(results)}")
        print(f"  clutch_delay {d * 1e3:7.1f} ms: {results[d]:3d} steps" + ("" if results[d] >= steps else " (fell)"),
              flush=True)
        return results[d] >= steps

    for d in delays:
        trial(d)
    first_fail = next((d for d in sorted(results) if results[d] < steps), None)
    below = [d for d in sorted(results) if results[d] >= steps and (first_fail is None or d < first_fail)]
    if below and first_fail is not None:
        lo, hi = max(below), first_fail
        for _ in range(refine):
            mid = 0.5 * (lo + hi)
            if trial(mid):
                lo = mid
            else:
                hi = mid
        below.append(lo)
        first_fail = hi
    print(f"largest delay walking {steps} steps: {max(below) * 1e3:.1f} ms" if below else
          f"no delay walked {steps} steps")
    if first_fail is not None:
        print(f"smallest delay that fell: {first_fail * 1e3:.1f} ms")
    delays = sorted(results)
    walked = [results[d] for d in delays]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(np.array(delays) * 1e3, walked, "o-")
    ax.axhline(steps, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("added clutch delay (ms)")
    ax.set_ylabel(f"steps before the fall (max {steps})")
    ax.set_title("kneed walker, clutch knees: controller over serial")
    fig.tight_layout()
    fig.savefig(plot, dpi=120)
    print(f"plot: {plot}")


def main() -> None:
    """Parse the arguments, enter a private network namespace if needed, run the parts asked for."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=400, help="switch events per board")
    ap.add_argument("--steps", type=int, default=50, help="steps a walk must reach")
    ap.add_argument("--delays", default="0,0.025,0.05,0.075,0.1,0.125,0.15,0.175,0.2,0.25",
                    help="clutch delays to try, s, comma separated")
    ap.add_argument("--refine", type=int, default=3, help="bisections after the grid")
    ap.add_argument("--plot", type=Path, default=Path("clutch_delay_sweep.png"))
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--no-latency", action="store_true")
    args = ap.parse_args()
    if private_netns_reason() and shutil.which("unshare") and not os.environ.get("KW_BENCH_NETNS"):
        cmd = f"{NETNS_SETUP} && exec {sys.executable} {' '.join(map(str, [Path(__file__).resolve(), *sys.argv[1:]]))}"
        env = dict(os.environ, KW_BENCH_NETNS="1")
        raise SystemExit(subprocess.run(["unshare", "-n", "sh", "-c", cmd], env=env).returncode)
    if not private_netns_reason():
        enable_loopback_multicast()
    with tempfile.TemporaryDirectory() as tmp:
        if not args.no_latency:
            latency_table(args.n, Path(tmp))
        if not args.no_sweep:
            sweep([float(x) for x in args.delays.split(",")], args.steps, args.refine, Path(tmp), args.plot.resolve())


if __name__ == "__main__":
    main()
