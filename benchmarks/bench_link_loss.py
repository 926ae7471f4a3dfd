"""Link loss detection: from the board stalling to the board applying the safe state, no ROS.

The real adapters (serial, CAN), the real state machine and the emulated board, in one process,
over each wire: a pty pair (serial); python-can's ``serial`` interface on a socat pty pair (CAN,
as ``kw_bringup hil-can``; skipped without socat); python-can ``virtual`` (CAN, in process). The
state machine walks (one clutch released); the board stalls its transmissions (``BoardEmulator.stall``,
as ``/kw_board_emulator/stall``): the host hears no heartbeat, loses the link after its
``heartbeat_timeout`` (50 ms), answers with both clutches engaged, and the board, which still
receives, applies them. Measured on one clock: the stall's start to the board applying both
clutches engaged. Then the stall ends, the link comes back, a heel strike ends SYNCING, and again.

Printed per wire, in ms: median, p99 and max, against the walker's tolerance: the walker falls
0.21-0.30 s after its board stalls with no safe state applied (the issue), and walks on with up to
about 50 ms of clutch delay (``benchmarks/bench_clutch_latency.py``).

Usage: python benchmarks/bench_link_loss.py [--n 50] [--stall 0.2]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Optional

import numpy as np

from kw_controller_node.boards.interface import BoardAdapter
from kw_controller_node.boards.events import BoardEvent, BoardFault, LinkChanged, SwitchReceived
from kw_controller_node.boards.can_board import CanBoard
from kw_controller_node.boards.serial_board import SerialBoard
from kw_controller_node.emulator import BoardEmulator, CanLink, EmulatorLink, SerialPtyLink
from kw_controller_node.fsm import ClutchFsm
from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch

FALL_AFTER_STALL_S = (0.21, 0.30)  # the walker falls this long after its board stalls (the issue)
CLUTCH_DELAY_TOLERATED_S = 0.05  # the walk survives this much clutch delay (bench_clutch_latency.py)
TIMEOUT = 5.0


class Controller:
    """What the controller node does with the adapter's events, on the adapter's thread."""

    def __init__(self) -> None:
        self.fsm = ClutchFsm()
        self.adapter: Optional[BoardAdapter] = None

    def __call__(self, ev: BoardEvent) -> None:
        fsm, adapter = self.fsm, self.adapter
        if isinstance(ev, SwitchReceived):
            reaction = fsm.on_switch(ev.event.switch, ev.event.closed, ev.board_us)
        elif isinstance(ev, BoardFault):
            reaction = fsm.doubt(ev.kind)
        elif isinstance(ev, LinkChanged):
            reaction = fsm.link_up() if ev.up else fsm.link_lost()
        else:
            return
        if reaction.command is not None and adapter is not None:
            adapter.send_clutch_command(reaction.command, ev if isinstance(ev, SwitchReceived) else None)


def wait(cond, what: str, timeout: float = TIMEOUT) -> None:
    """Poll ``cond``; raise naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.001)


def run_wire(link: EmulatorLink, make_adapter, n: int, stall_s: float) -> list[float]:
    """``n`` stalls over one wire: seconds from each stall's start to the safe state applied."""
    applied: list[tuple[float, ClutchCommand]] = []
    lock = threading.Lock()

    def on_clutch(clutches: ClutchCommand, _t_us: int) -> None:
        with lock:
            applied.append((time.monotonic(), clutches))

    controller = Controller()
    emulator = BoardEmulator(link, on_clutch=on_clutch)
    adapter = make_adapter(controller)
    controller.adapter = adapter
    out = []
    with emulator:
        adapter.open()
        try:
            wait(lambda: adapter.wait_link(0.01), "the link")
            controller.fsm.arm()
            for _ in range(n):
                # Walking: a heel strike of the outer pair ends SYNCING, the inner pair is released.
                wait(lambda: adapter.link_up and controller.fsm.state.armed, "the link back")
                emulator.switch(Switch.OUTER_FOOT, True)
                wait(lambda: emulator.clutches == ClutchCommand(inner=False, outer=True), "walking")
                t0 = time.monotonic()
                emulator.stall(stall_s)
                wait(lambda: emulator.clutches == SAFE_CLUTCHES, "the safe state applied")
                with lock:
                    out.append(next(t for t, c in reversed(applied) if c == SAFE_CLUTCHES) - t0)
                time.sleep(max(0.0, t0 + stall_s - time.monotonic()))
        finally:
            adapter.close()
    return out


def socat_pair(directory: Path) -> tuple[subprocess.Popen, Path, Path]:
    """A socat pty pair (as kw_bringup hil-can), its two ends."""
    ends = directory / "can_board.pty", directory / "can_host.pty"
    proc = subprocess.Popen([shutil.which("socat"), *(f"pty,raw,echo=0,link={e}" for e in ends)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait(lambda: all(e.exists() for e in ends), "socat's pty pair")
    return proc, *ends


def main() -> None:
    """Measure each wire and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50, help="stalls per wire")
    parser.add_argument("--stall", type=float, default=0.2, help="s each stall lasts (more than heartbeat_timeout)")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp())
    results: dict[str, list[float]] = {}

    serial_link = SerialPtyLink(str(tmp / "ttyKW0"))
    results["serial, pty pair"] = run_wire(
        serial_link, lambda listener: SerialBoard(serial_link.port, listener, baudrate=1_000_000), args.n, args.stall)
    if shutil.which("socat"):
        socat, board_end, host_end = socat_pair(tmp)
        try:
            results["CAN, python-can serial on a socat pty pair"] = run_wire(
                CanLink("serial", str(board_end)), lambda listener: CanBoard("serial", str(host_end), listener),
                args.n, args.stall)
        finally:
            socat.terminate()
            socat.wait()
    else:
        print("CAN over python-can serial: skipped, socat is not installed")
    channel = f"bench-link-loss-{os.getpid()}"
    results["CAN, python-can virtual"] = run_wire(
        CanLink("virtual", channel), lambda listener: CanBoard("virtual", channel, listener), args.n, args.stall)

    lo, hi = FALL_AFTER_STALL_S
    print(f"stall start -> both clutches engaged at the board, {args.n} stalls of {args.stall:g} s per wire "
          f"(host heartbeat_timeout 50 ms)")
    print(f"{'wire':<45} {'median ms':>10} {'p99 ms':>8} {'max ms':>8}  margin to the fall ({lo * 1e3:.0f} ms)")
    for wire, xs in results.items():
        a = np.array(xs) * 1e3
        p99 = float(np.percentile(a, 99))
        print(f"{wire:<45} {np.median(a):10.1f} {p99:8.1f} {a.max():8.1f}  {lo * 1e3 / p99:.1f}x at p99")
    print(f"walker's tolerance: falls {lo * 1e3:.0f}-{hi * 1e3:.0f} ms after its board stalls; walks on with up to "
          f"~{CLUTCH_DELAY_TOLERATED_S * 1e3:.0f} ms of clutch delay")


if __name__ == "__main__":
    main()
