"""The board ``sim``: kw_sim_node's switch and clutch topics instead of a wire.

This is the one board whose wire is ROS itself, so unlike the serial and CAN boards it lives on a
node: it subscribes ``board/switches`` (kw_msgs/SwitchEvent, from the simulator) and publishes
``board/clutch_state`` (kw_msgs/ClutchState, transient local) itself, playing the board that
applies each command at once. Its callbacks run on the node's executor thread, so the listener is
called there too.

It implements :class:`kw_controller_node.boards.interface.BoardAdapter`, as the wire boards do:

* The link is up while ``board/switches`` has a publisher (the simulator runs), checked every
  ``watch_period`` seconds and on every event; it goes down when the last publisher leaves. At
  link up the safe state is published at once, as on a wire.
* A command is applied at once: published as the clutch state, then acknowledged to the
  listener (an :class:`~.events.AckReceived` with the clutches published).
* Switch events carry the simulator's board time. It is not mapped onto the host clock (the
  simulation may run slower or faster than real time), so the latency recorded is from the
  event's arrival to the clutch state published.
* Sequence numbers (32 bits) are judged as on a wire: a gap is lost events (a ``BoardFault``
  ``EVENTS_LOST``), a repeated or older number is a duplicate, dropped; a switch id out of range
  is a bad frame (counted, logged, dropped). The simulator states no boot: a new simulator is a
  new publisher, and the numbering restarts when the link was down.
* It takes no run-time parameter: ``heartbeat_timeout`` and ``clutch_timeout`` are the wires'.
"""
from __future__ import annotations

import time
from typing import Optional

from rclpy.node import Node

from kw_contract import topics
from kw_contract.qos import qos
from kw_msgs.msg import ClutchState as ClutchStateMsg
from kw_msgs.msg import SwitchEvent as SwitchEventMsg

from kw_controller_node.board_msgs import clutch_state_msg, switch_of
from kw_controller_node.boards.events import AckReceived, Listener, SwitchReceived
from kw_controller_node.boards.interface import BoardAdapter
from kw_controller_node.fsm import FaultKind
from kw_controller_node.protocol.acceptance import Rejection, SyncCounters, serial_delta
from kw_controller_node.protocol.messages import U16, U32, ClutchAck, SwitchEvent
from kw_controller_node.signals import ClutchCommand

U32_SEQ = 0xFFFFFFFF


class SimBoard(BoardAdapter):
    """The board ``sim`` on ``node`` (see the module docstring).

    Args:
        node: the node whose subscription, publisher and timer it makes on :meth:`open`.
        listener: called on the executor thread with each :data:`~.events.BoardEvent`.
        watch_period: seconds between checks of the switch topic's publishers.
    """

    def __init__(self, node: Node, listener: Listener, *, switch_topic: str = topics.BOARD_SWITCHES.name,
                 clutch_topic: str = topics.BOARD_CLUTCH_STATE.name, watch_period: float = 0.1) -> None:
        if not watch_period > 0:
            raise ValueError(f"watch_period must be > 0 s, got {watch_period!r}")
        super().__init__(listener)
        self.node = node
        self.switch_topic = switch_topic
        self.clutch_topic = clutch_topic
        self.watch_period = watch_period
        self._sync_counters = SyncCounters()
        self._expected: Optional[int] = None  # the next switch-event number
        self._last_board: Optional[tuple[int, int]] = None  # (board us, host ns) of the last event
        self._pub = self._sub = self._timer = None

    @property
    def sync_counters(self) -> SyncCounters:
        """What the sequence checks saw: events believed, lost, and duplicates dropped."""
        return self._sync_counters

    def open(self) -> None:
        """Make the subscription, the publisher and the watch timer."""
        if self._sub is not None:
            raise RuntimeError("SimBoard is already open")
        self._pub = self.node.create_publisher(ClutchStateMsg, self.clutch_topic, qos(topics.BOARD_CLUTCH_STATE))
        self._sub = self.node.create_subscription(SwitchEventMsg, self.switch_topic, self._on_switch,
                                                  qos(topics.BOARD_SWITCHES))
        self._timer = self.node.create_timer(self.watch_period, self._watch)
        self.stats.connects += 1

    def close(self) -> None:
        """Destroy what :meth:`open` made."""
        for entity, destroy in ((self._timer, self.node.destroy_timer), (self._sub, self.node.destroy_subscription),
                                (self._pub, self.node.destroy_publisher)):
            if entity is not None:
                destroy(entity)
        self._pub = self._sub = self._timer = None

    def _silence(self) -> str:
        return f"no publisher on {self.switch_topic}"

    def _watch(self) -> None:
        if self.node.count_publishers(self.switch_topic) > 0:
            self._set_link(True, f"{self.switch_topic} has a publisher")
        else:
            self._expected = None  # a new simulator counts from scratch
            self._set_link(False, f"{self.switch_topic} has no publisher any more")

    def _on_switch(self, msg: SwitchEventMsg) -> None:
        host_ns = time.monotonic_ns()
        self.stats.frames_rx += 1
        self._set_link(True, "switch event received")
        try:
            switch = switch_of(msg)
        except ValueError as exc:
            self.stats.bad_frames += 1
            self.stats.last_error = f"{self.switch_topic}: {exc}"
            self.node.get_logger().warning(f"dropped a switch event: {self.stats.last_error}")
            return
        if not self._in_sequence(msg.sequence):
            return
        self.stats.switch_events += 1
        self._last_board = (msg.board_time_us, host_ns)
        event = SwitchEvent(switch, bool(msg.closed), msg.board_time_us & U32, msg.sequence & U16)
        self.listener(SwitchReceived(event, host_ns, msg.board_time_us, host_ns))

    def _in_sequence(self, seq: int) -> bool:
        """Judge a switch-event number: False for a duplicate; a gap raises EVENTS_LOST."""
        ahead = 0 if self._expected is None else serial_delta(seq, self._expected, 32)
        if ahead < 0:
            self._sync_counters.rejected[Rejection.DUPLICATE] += 1
            self.stats.last_rejection = f"DUPLICATE: seq {seq} already seen (next expected {self._expected})"
            return False
        self._sync_counters.accepted += 1
        if ahead:
            self._sync_counters.events_lost += ahead
            self._fault(FaultKind.EVENTS_LOST, f"{self.switch_topic}: {ahead} switch event(s) before "
                                               f"seq {seq} never arrived")
        self._expected = (seq + 1) & U32_SEQ
        return True

    def send_clutch_command(self, command: ClutchCommand, cause: Optional[SwitchReceived] = None) -> Optional[int]:
        """Apply ``command`` by publishing it as the clutch state, and acknowledge it; return its sequence number.

        The state is published even while no simulator is there (it is transient local, a
        simulator that starts later gets it); None before :meth:`open`. ``cause``: see
        :meth:`BoardAdapter.send_clutch_command`.
        """
        if self._pub is None:
            return None
        sent_ns = time.monotonic_ns()
        seq = self._next_command_seq()
        board_us = 0 if self._last_board is None else self._last_board[0] + (sent_ns - self._last_board[1]) // 1000
        self._pub.publish(clutch_state_msg(command, seq, board_us, self.node.get_clock().now().to_msg()))
        applied_ns = time.monotonic_ns()
        self._count_command(cause, applied_ns)
        self.stats.acks += 1  # the board sim applied it: published
        self.listener(AckReceived(ClutchAck(seq, command, board_us & U32), applied_ns, (applied_ns - sent_ns) * 1e-9))
        return seq
