"""Test helpers: a real emulated board and a real adapter, over a pty pair or a python-can bus."""
from __future__ import annotations

import itertools
import os
import queue
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

from kw_controller_node.boards.can_board import CanBoard
from kw_controller_node.boards.events import AckReceived, BoardEvent, LinkChanged, SwitchReceived
from kw_controller_node.boards.serial_board import SerialBoard
from kw_controller_node.boards.wire import WireAdapter
from kw_controller_node.emulator import BoardEmulator, CanLink, FaultInjection, SerialPtyLink
from kw_controller_node.signals import ClutchCommand, LegPair, Switch

_channels = itertools.count()
TIMEOUT = 5.0  # generous: the machine stalls at times


@dataclass
class Rig:
    """An emulator and an adapter talking to each other; events from the adapter land in ``events``."""

    emulator: BoardEmulator
    adapter: WireAdapter
    events: "queue.Queue[BoardEvent]"
    clutches: list = field(default_factory=list)

    def next_event(self, kind: type, timeout: float = TIMEOUT) -> BoardEvent:
        """The next adapter event of type ``kind`` (others are skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            ev = self.events.get(timeout=max(0.0, deadline - time.monotonic()))
            if isinstance(ev, kind):
                return ev

    def next_ack(self, seq: int, timeout: float = TIMEOUT) -> AckReceived:
        """The acknowledgement of command ``seq`` (others, such as the safe state sent at link up, skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            ev = self.next_event(AckReceived, max(0.0, deadline - time.monotonic()))
            if ev.ack.acked_seq == seq:
                return ev

    def next_link(self, up: bool, timeout: float = TIMEOUT) -> LinkChanged:
        """The next link change to ``up`` (earlier changes are skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            ev = self.next_event(LinkChanged, max(0.0, deadline - time.monotonic()))
            if ev.up == up:
                return ev

    def landing(self, pair: LegPair) -> SwitchReceived:
        """The foot of ``pair`` lands: the board reports it; the host's event of it."""
        sent = self.emulator.switch(Switch.foot(pair), True)
        while True:
            ev = self.next_event(SwitchReceived)
            if ev.event == sent:
                return ev

    def command_after_landing(self, command: ClutchCommand) -> Optional[int]:
        """Send ``command`` as the controller does: a release right after the landing of the other
        pair, which the board reports first and the command names as its cause (the board's
        interlock refuses any other release)."""
        released = [pair for pair in LegPair if not command.engaged(pair)]
        if not released:
            return self.adapter.send_clutch_command(command)
        (pair,) = released
        return self.adapter.send_clutch_command(command, cause=self.landing(pair.other()))

    def wait(self, cond: Callable[[], bool], timeout: float = TIMEOUT) -> bool:
        """Poll ``cond`` until true or timeout."""
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)
        return True


def make_rig(kind: str, tmp_path, faults: FaultInjection = FaultInjection(), **adapter_kw) -> Rig:
    """Build (not start) a rig of ``kind`` 'serial' or 'can'."""
    events: "queue.Queue[BoardEvent]" = queue.Queue()
    clutches: list = []
    if kind == "serial":
        link = SerialPtyLink(os.path.join(str(tmp_path), "ttyKW0"))
        adapter: WireAdapter = SerialBoard(link.port, events.put, baudrate=1_000_000, **adapter_kw)
    else:
        channel = f"kw-test-{os.getpid()}-{next(_channels)}"
        link = CanLink("virtual", channel)
        adapter = CanBoard("virtual", channel, events.put, **adapter_kw)
    # The interlock's age limit as generous as the tests' timeout: these tests are about the wire;
    # test_interlock.py holds the limit to its default.
    emulator = BoardEmulator(link, faults=faults, on_clutch=lambda c, t: clutches.append(c), release_max_age=TIMEOUT)
    return Rig(emulator, adapter, events, clutches)
