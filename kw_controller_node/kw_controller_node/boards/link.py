"""The host's side of one board link as a pure core: what a decoded board message raises.

This is what :meth:`kw_controller_node.boards.wire.WireAdapter._dispatch` does with a decoded
message, without threads, clocks or a transport (the caller gives the host time), so that a test
can drive the real acceptance rules and the real state machine wired as the adapter and the
controller node wire them:

* a board heartbeat is judged by :meth:`BoardSync.heartbeat`; its fault (a board restart, lost
  events, ...) becomes a :class:`BoardFault`; a believed one that says the board holds its safe
  state, after one that did not, is a ``BOARD_SAFE_STATE`` fault; a believed one is a
  :class:`HeartbeatBelieved` (for the adapter's link supervision: stats, link up);
* a switch event is judged by :meth:`BoardSync.switch`; its fault comes first (so the machine
  doubts before it sees the event), then, if believed, a :class:`SwitchReceived`;
* an acknowledgement is judged by :meth:`BoardSync.ack`; if believed, an :class:`AckReceived`
  without ``rtt_s`` (the adapter, which knows what it sent, fills it in and checks the clutches).

:func:`react` is what the controller node does with each event on its state machine.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

from kw_controller_node.boards.events import AckReceived, BoardEvent, BoardFault, LinkChanged, SwitchReceived
from kw_controller_node.fsm import ClutchFsm, FaultKind, Reaction
from kw_controller_node.protocol.acceptance import BoardSync, Verdict
from kw_controller_node.protocol.messages import BoardHeartbeat, ClutchAck, Message, SwitchEvent


@dataclass(frozen=True)
class HeartbeatBelieved:
    """A board heartbeat the acceptance rules believed (for the adapter's supervision, not the listener)."""

    heartbeat: BoardHeartbeat
    host_ns: int


LinkEvent = Union[BoardEvent, HeartbeatBelieved]


class BoardLink:
    """The acceptance rules and the safe-state edge of one board, fed decoded messages with host times."""

    def __init__(self, sync: Optional[BoardSync] = None) -> None:
        self.sync = BoardSync() if sync is None else sync
        self.board_safe = True  # as the board's heartbeats say; a board not heard yet is safe
        self.last_rejection = ""

    def connected(self) -> None:
        """A new connection: forget the board (the next heartbeat synchronises again)."""
        self.sync.reset()
        self.board_safe = True

    def receive(self, msg: Message, host_ns: int) -> list[LinkEvent]:
        """The events one decoded message raises, in the order the listener must see them.

        Messages the board does not send (the host's own kinds) raise nothing: the adapter counts them.
        """
        if isinstance(msg, BoardHeartbeat):
            verdict = self.sync.heartbeat(msg, host_ns)
            events = self._faults(verdict, host_ns)
            if verdict.accepted:
                if msg.safe_state and not self.board_safe:
                    events.append(BoardFault(FaultKind.BOARD_SAFE_STATE, "the board's heartbeat says it holds "
                                             "its safe state (it stopped hearing the host)", host_ns))
                self.board_safe = msg.safe_state
                events.append(HeartbeatBelieved(msg, host_ns))
            return events
        if isinstance(msg, SwitchEvent):
            verdict = self.sync.switch(msg, host_ns)
            events = self._faults(verdict, host_ns)
            if verdict.accepted:
                assert verdict.board_us is not None
                events.append(SwitchReceived(msg, host_ns, verdict.board_us, self.sync.to_host_ns(verdict.board_us)))
            return events
        if isinstance(msg, ClutchAck):
            verdict = self.sync.ack(msg, host_ns)
            events = self._faults(verdict, host_ns)
            if verdict.accepted:
                events.append(AckReceived(msg, host_ns, None))
            return events
        return []

    def _faults(self, verdict: Verdict, host_ns: int) -> list[LinkEvent]:
        """The verdict's fault as an event (none if it raised none); note its rejection."""
        if verdict.rejected is not None:
            self.last_rejection = verdict.detail
        return [] if verdict.fault is None else [BoardFault(verdict.fault, verdict.detail, host_ns)]


def react(fsm: ClutchFsm, event: LinkEvent, host_ns: int) -> Optional[Reaction]:
    """What the controller node does with ``event`` on its state machine at host time ``host_ns``
    (None: nothing). A switch event's age is from its board time, mapped onto the host clock, to now."""
    if isinstance(event, SwitchReceived):
        age_us = max(0, host_ns - event.board_host_ns) // 1000
        return fsm.on_switch(event.event.switch, event.event.closed, event.board_us, age_us)
    if isinstance(event, BoardFault):
        return fsm.doubt(event.kind)
    if isinstance(event, LinkChanged):
        return fsm.link_up() if event.up else fsm.link_lost()
    return None
