"""Every kind of board keeps the one contract the controller node relies on
(``kw_controller_node.boards.interface.BoardAdapter``), tested the same way for each: serial on a
real pty pair and CAN on a real python-can ``virtual`` bus, each against the emulated board, and
the board ``sim`` on ROS topics, against a switch publisher and a clutch-state subscriber in this
process, over DDS on loopback.

The contract, as ``docs/board-protocol.md`` states it: opened, the link comes up and the board
is sent the safe state at once, with nothing written by the caller; a switch event is believed,
and the command it causes is written, acknowledged with its clutches, applied by the board, and
its latency recorded; everything is counted; a board that falls silent is a lost link, counted
and said in words, and when it is back it is sent the safe state again, never the older command.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterator, Optional

import pytest

from harness import wait_until
from kw_controller_node.boards.can_board import CanBoard
from kw_controller_node.boards.events import AckReceived, BoardEvent, LinkChanged, SwitchReceived
from kw_controller_node.boards.interface import BoardAdapter
from kw_controller_node.boards.serial_board import SerialBoard
from kw_controller_node.emulator import BoardEmulator, CanLink, FaultInjection, SerialPtyLink
from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch

TIMEOUT = 20.0  # generous: the machine stalls at times
SLACK = 1.0  # s: both ends' link timeouts, so that a stalled test process loses no link by chance
WALKING = ClutchCommand(inner=False, outer=True)  # the outer foot landed: the inner pair swings


class BoardEnd:
    """The board's end of one kind of board, as the test drives it; ``board`` is the host's end."""

    board: BoardAdapter

    def __init__(self) -> None:
        self.events: list[BoardEvent] = []  # what the board told its listener, in order

    def until(self, condition: Callable[[], bool], what: str) -> None:
        """Wait until ``condition`` holds (failing with ``what``), letting the board work."""
        wait_until(condition, TIMEOUT, what, poll=0.005)

    def event(self, kind: type, what: str, cond: Callable[[BoardEvent], bool] = lambda e: True) -> BoardEvent:
        """The first event of type ``kind`` told to the listener for which ``cond`` holds (waited for)."""
        def first() -> Optional[BoardEvent]:
            return next((e for e in self.events if isinstance(e, kind) and cond(e)), None)

        self.until(lambda: first() is not None, what)
        return first()

    def switch(self, switch: Switch, closed: bool) -> None:
        """The board reports a switch transition."""
        raise NotImplementedError

    def clutches(self) -> Optional[ClutchCommand]:
        """The clutches as the board applies them (None: not known yet)."""
        raise NotImplementedError

    def fall_silent(self, silent: bool) -> None:
        """The board stops (``True``) or resumes (``False``) being heard by the host."""
        raise NotImplementedError

    def close(self) -> None:
        """Release both ends."""
        self.board.close()


class WireEnd(BoardEnd):
    """The emulated board on a real wire; the silence is every board frame lost (the host still heard)."""

    def __init__(self, kind: str, tmp_path: Path) -> None:
        super().__init__()
        if kind == "serial":
            link = SerialPtyLink(str(tmp_path / "ttyKW0"))
            self.board = SerialBoard(link.port, self.events.append, heartbeat_timeout=SLACK, reconnect_interval=0.05)
        else:
            channel = f"kw-contract-{os.getpid()}-{tmp_path.name}"
            link = CanLink("virtual", channel)
            self.board = CanBoard("virtual", channel, self.events.append, heartbeat_timeout=SLACK,
                                  reconnect_interval=0.05)
        # The release interlock is not under test here (test_interlock.py): a release is applied
        # however late a stalled test process writes it.
        self.emulator = BoardEmulator(link, host_timeout=SLACK, release_max_age=TIMEOUT)
        self.emulator.start()

    def switch(self, switch: Switch, closed: bool) -> None:
        self.emulator.switch(switch, closed)

    def clutches(self) -> Optional[ClutchCommand]:
        return self.emulator.clutches

    def fall_silent(self, silent: bool) -> None:
        self.emulator.set_faults(FaultInjection(loss=1.0 if silent else 0.0))

    def close(self) -> None:
        super().close()
        self.emulator.stop()


class SimEnd(BoardEnd):
    """The board ``sim`` on a node of its own, and the simulator's side of its topics on the test's
    client node; the silence is the switch publisher gone (the simulator stopped)."""

    def __init__(self, client) -> None:
        import rclpy
        from kw_msgs.msg import ClutchState, SwitchEvent
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from kw_controller_node.boards.sim_board import SimBoard

        super().__init__()
        self.client = client
        self.host = rclpy.create_node("board_contract_host", context=client.context)
        client.executor.add_node(self.host)
        self.board = SimBoard(self.host, self.events.append, watch_period=0.05)
        self._msg = SwitchEvent
        self._states: list = []
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        client.node.create_subscription(ClutchState, "/board/clutch_state", self._states.append, latched)
        self._pub = None
        self._seq = 0
        self.fall_silent(False)

    def until(self, condition: Callable[[], bool], what: str) -> None:
        self.client.spin_until(condition, TIMEOUT, what)

    def switch(self, switch: Switch, closed: bool) -> None:
        self._seq += 1
        self._pub.publish(self._msg(switch_id=int(switch), closed=closed, sequence=self._seq,
                                    board_time_us=1_000_000 + self._seq * 250_000))

    def clutches(self) -> Optional[ClutchCommand]:
        return ClutchCommand(*(bool(x) for x in self._states[-1].engaged)) if self._states else None

    def fall_silent(self, silent: bool) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        if silent:
            self.client.node.destroy_publisher(self._pub)
            self._pub = None
        else:
            self._pub = self.client.node.create_publisher(
                self._msg, "/board/switches", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def close(self) -> None:
        super().close()
        self.client.executor.remove_node(self.host)
        self.host.destroy_node()


@pytest.fixture(params=["serial", "can", pytest.param("sim", marks=pytest.mark.ros)])
def end(request, tmp_path) -> Iterator[BoardEnd]:
    """Both ends of one kind of board, the board's started, the host's not opened yet."""
    e = SimEnd(request.getfixturevalue("ros_client")) if request.param == "sim" else WireEnd(request.param, tmp_path)
    yield e
    e.close()


def test_every_board_keeps_the_contract(end: BoardEnd) -> None:
    board = end.board
    links = lambda: [e.up for e in end.events if isinstance(e, LinkChanged)]  # noqa: E731

    # Opened, the link comes up, and the board is sent the safe state at once: nothing older.
    board.open()
    assert board.wait_opened(TIMEOUT), board.stats.last_error
    end.until(lambda: links() == [True], "the link up")
    assert board.link_up and board.problem() is None
    first = end.event(AckReceived, "the safe state acknowledged")
    assert first.ack.clutches == SAFE_CLUTCHES and first.rtt_s is not None
    end.until(lambda: end.clutches() == SAFE_CLUTCHES, "the safe state applied by the board")
    assert board.stats.commands_sent == 1

    # A switch event believed; the command it causes written, acknowledged, applied, its latency recorded.
    end.switch(Switch.OUTER_FOOT, True)
    landing = end.event(SwitchReceived, "the landing believed")
    assert (landing.event.switch, landing.event.closed) == (Switch.OUTER_FOOT, True)
    seq = board.send_clutch_command(WALKING, cause=landing)
    assert seq is not None and seq != first.ack.acked_seq
    ack = end.event(AckReceived, f"the ack of command {seq}", lambda e: e.ack.acked_seq == seq)
    assert ack.ack.clutches == WALKING and 0 <= ack.rtt_s < TIMEOUT
    end.until(lambda: end.clutches() == WALKING, "the command applied by the board")
    assert len(board.stats.latencies_s) == 1 and 0 <= board.stats.latencies_s[-1] < TIMEOUT

    # Counted.
    s, sync = board.stats, board.sync_counters
    assert (s.commands_sent, s.switch_events, s.link_losses, s.faults, s.bad_frames) == (2, 1, 0, 0, 0), s
    assert s.acks >= 2 and s.connects == 1 and sync.accepted >= 1
    assert sync.events_lost == 0 and sync.rejected_total == 0

    # Silent, the link is lost, counted and said; back, the board is sent the safe state, not the older command.
    end.fall_silent(True)
    end.until(lambda: links() == [True, False], "the link lost")
    assert not board.link_up and board.stats.link_losses == 1
    assert board.problem() is not None and board.problem().startswith("open, but no ")
    assert end.clutches() == WALKING  # the board itself still holds the last command
    end.fall_silent(False)
    end.until(lambda: links() == [True, False, True] and end.clutches() == SAFE_CLUTCHES,
              "the link back and the safe state applied")
    assert board.link_up and board.stats.commands_sent == 3

    # The run-time parameters it takes, and no other.
    for name in board.RUNTIME_PARAMETERS:
        board.set_parameter(name, 2.5)
        assert getattr(board, name) == 2.5
        with pytest.raises(ValueError, match=name):
            board.set_parameter(name, 0.0)
    with pytest.raises(KeyError, match="baud_rate"):
        board.set_parameter("baud_rate", 1.0)
