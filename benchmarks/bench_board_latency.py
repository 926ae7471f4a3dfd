"""Switch-event-to-clutch-command round trip through each board adapter and the emulated board, no ROS.

For each wire (serial over a pty pair, CAN over python-can ``virtual``; ``--udp`` adds CAN over
``udp_multicast``, on whatever network this runs) the emulated board closes a switch; the
adapter decodes it, the clutch state machine reacts, the adapter writes the command, and the
board applies it. Printed per wire, in milliseconds, median and p99 of:

* round trip: the board's switch edge to the board applying the clutch command (same clock);
* adapter: the switch event's board time, mapped onto the host clock, to the command written
  (what the controller node publishes as its latency);

and, as the baseline measured in the same process, the state machine's own reaction time.

Usage: python benchmarks/bench_board_latency.py [--n 2000] [--udp]
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time

from kw_controller_node.boards.events import SwitchReceived
from kw_controller_node.boards.can_board import CanBoard
from kw_controller_node.boards.serial_board import SerialBoard
from kw_controller_node.emulator import BoardEmulator, CanLink, SerialPtyLink
from kw_controller_node.fsm import ClutchFsm
from kw_controller_node.signals import Switch

CYCLE = [Switch.INNER_KNEE, Switch.INNER_FOOT, Switch.OUTER_KNEE, Switch.OUTER_FOOT]


def pct(xs: list[float], p: float) -> float:
    """The p-th percentile (nearest rank) of ``xs``."""
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(p / 100 * (len(s) - 1))))]


def run_wire(kind: str, n: int) -> tuple[list[float], list[float]]:
    """Round-trip and adapter latencies (s) for ``n`` switch events over ``kind``."""
    tmp = tempfile.mkdtemp()
    applied = threading.Event()
    fsm = ClutchFsm(debounce_us=0)
    fsm.arm()

    if kind == "serial":
        link = SerialPtyLink(os.path.join(tmp, "ttyKW0"))
    elif kind == "can-virtual":
        link = CanLink("virtual", f"bench-{os.getpid()}")
    else:
        link = CanLink("udp_multicast", "239.74.163.3", bus_kwargs={"port": 43114})
    emu = BoardEmulator(link, on_clutch=lambda c, t: applied.set())

    def on_event(ev: object) -> None:
        # The controller's reaction on the adapter's thread, as the node will do it.
        if isinstance(ev, SwitchReceived):
            fsm.on_switch(ev.event.switch, ev.event.closed, ev.board_us)
            adapter.send_clutch_command(fsm.command, cause=ev)

    if kind == "serial":
        adapter = SerialBoard(link.port, on_event, baudrate=1_000_000)
    elif kind == "can-virtual":
        adapter = CanBoard("virtual", f"bench-{os.getpid()}", on_event)
    else:
        adapter = CanBoard("udp_multicast", "239.74.163.3", on_event, bus_kwargs={"port": 43114})
    emu.start()
    adapter.open()
    if not adapter.wait_link(10):
        raise SystemExit(f"{kind}: the link did not come up: {adapter.stats.last_error}")
    applied.clear()
    emu.switch(Switch.OUTER_FOOT, True)  # a landing: the armed machine knows who stands
    if not applied.wait(5):
        raise SystemExit(f"{kind}: no clutch change after the synchronising landing")
    time.sleep(0.1)
    rtt = []
    for i in range(n):
        applied.clear()
        t0 = time.perf_counter()
        emu.switch(CYCLE[i % 4], True)  # every edge changes the clutches, so each one is applied
        if not applied.wait(5):
            raise SystemExit(f"{kind}: no clutch change after switch {i}")
        rtt.append(time.perf_counter() - t0)
        time.sleep(0.001)
    adapter.close()
    emu.stop()
    return rtt, list(adapter.stats.latencies_s)[-n:]


def fsm_baseline(n: int) -> list[float]:
    """Seconds per state-machine reaction, in this process."""
    fsm = ClutchFsm(debounce_us=0)
    fsm.arm()
    fsm.on_switch(Switch.OUTER_FOOT, True, 0)
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        fsm.on_switch(CYCLE[i % 4], True, i + 1)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    """Run the benchmark and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="switch events per wire")
    ap.add_argument("--udp", action="store_true", help="also CAN over udp_multicast (needs multicast on the host)")
    args = ap.parse_args()
    base = fsm_baseline(args.n)
    print(f"state machine alone: median {statistics.median(base) * 1e6:.2f} us, p99 {pct(base, 99) * 1e6:.2f} us")
    print(f"{'wire':14s} {'round trip ms (median / p99)':>30s} {'adapter ms (median / p99)':>28s} {'x machine':>10s}")
    wires = ["serial", "can-virtual"] + (["can-udp"] if args.udp else [])
    for kind in wires:
        rtt, lat = run_wire(kind, args.n)
        ratio = statistics.median(rtt) / statistics.median(base)
        print(f"{kind:14s} {statistics.median(rtt) * 1e3:14.3f} / {pct(rtt, 99) * 1e3:7.3f}"
              f" {statistics.median(lat) * 1e3:17.3f} / {pct(lat, 99) * 1e3:7.3f} {ratio:10.0f}")


if __name__ == "__main__":
    main()
