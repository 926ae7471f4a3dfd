"""Two processes over python-can ``udp_multicast``: run as ``host`` (starts ``board`` as a child).

Printed on stdout, one JSON line per process: what each side saw. Used by test_can_udp.py
inside a private network namespace.
"""
from __future__ import annotations

import json
import queue
import subprocess
import sys
import time

from kw_controller_node.boards.events import SwitchReceived
from kw_controller_node.boards.can_board import CanBoard
from kw_controller_node.emulator import BoardEmulator, CanLink
from kw_controller_node.fsm import ClutchFsm
from kw_controller_node.signals import Switch

GROUP, PORT = "239.74.163.2", 43113
# The outer foot lands (the armed host learns who stands), then two strides.
CYCLE = [Switch.OUTER_FOOT] + [Switch.INNER_KNEE, Switch.INNER_FOOT, Switch.OUTER_KNEE, Switch.OUTER_FOOT] * 2


def board() -> None:
    """The emulated board: once the host is heard, a landing and two strides, each edge after the last clutch change."""
    clutches: list = []
    emu = BoardEmulator(CanLink("udp_multicast", GROUP, bus_kwargs={"port": PORT}),
                        on_clutch=lambda c, t: clutches.append([c.inner, c.outer]))
    emu.start()
    deadline = time.monotonic() + 20
    while emu.safe_state and time.monotonic() < deadline:
        time.sleep(0.01)
    for sw in CYCLE:
        n = len(clutches)
        emu.switch(sw, True)
        while len(clutches) == n and time.monotonic() < deadline:
            time.sleep(0.001)
    emu.stop()
    print(json.dumps({"side": "board", "clutches": clutches}), flush=True)


def host() -> None:
    """The adapter and the state machine in this process; the board in a child process."""
    child = subprocess.Popen([sys.executable, __file__, "board"], stdout=subprocess.PIPE, text=True)
    events: "queue.Queue" = queue.Queue()
    fsm = ClutchFsm(debounce_us=0)
    fsm.arm()
    adapter = CanBoard("udp_multicast", GROUP, events.put, bus_kwargs={"port": PORT})
    adapter.open()
    up = adapter.wait_link(20)
    adapter.send_clutch_command(fsm.command)
    got = []
    deadline = time.monotonic() + 20
    while len(got) < len(CYCLE) and time.monotonic() < deadline:
        try:
            ev = events.get(timeout=0.5)
        except queue.Empty:
            continue
        if isinstance(ev, SwitchReceived):
            got.append(int(ev.event.switch))
            fsm.on_switch(ev.event.switch, ev.event.closed, ev.board_us)
            adapter.send_clutch_command(fsm.command, cause=ev)
    out, _ = child.communicate(timeout=30)
    adapter.close()
    print(json.dumps({"side": "host", "link_up": up, "switches": got, "faults": fsm.counters.faults,
                      "own_frames_skipped": adapter.stats.unexpected_messages}), flush=True)
    print(out.strip(), flush=True)


if __name__ == "__main__":
    board() if sys.argv[1:] == ["board"] else host()
