"""Which board frames the host believes: the acceptance rules of protocol version 2, as a pure core.

:class:`BoardSync` judges every decoded board message against what the board itself stated
(its boot id, its heartbeats' uptime and next sequence number). It answers each with a
:class:`Verdict`: accepted (with the board time on one 64-bit timeline), rejected with a
:class:`Rejection` (counted, never given to the state machine), and possibly a fault the state
machine must answer by engaging both clutches (:class:`kw_controller_node.fsm.FaultKind`).

Rules (``docs/board-protocol.md``, "Acceptance"):

* Nothing is believed before the first board heartbeat of a connection: it states the boot id,
  the uptime and the next switch-event number (``NOT_SYNCED``).
* A heartbeat with another boot id is a board restart (fault ``BOARD_RESTART``): the timeline
  and the numbering start again from it. An event or ack with another boot id is ``WRONG_BOOT``:
  only a heartbeat can state a restart.
* Heartbeats move the timeline forward only: an older uptime is ``STALE_HEARTBEAT``, one further
  ahead than the host's own clock allows (plus ``future_tolerance_us``) is ``FUTURE_HEARTBEAT``.
* Switch events are numbered modulo 2^16 (serial-number arithmetic, RFC 1982). With ``expected``
  the next number: a number before it is a ``DUPLICATE`` (repeated, replayed or reordered); one
  more than ``window`` ahead is ``OUT_OF_WINDOW`` and changes nothing; one up to ``window`` ahead
  is accepted, and the numbers skipped are lost events (fault ``EVENTS_LOST``). A heartbeat whose
  next number is ahead of ``expected`` reports lost events too (``EVENTS_LOST``); one behind by up
  to ``reorder_slack`` was overtaken by later events (CAN arbitration), one further behind
  contradicts what was accepted (fault ``SEQUENCE_MISMATCH``); either way the numbering follows
  the board's.
* An event's ``t_us`` (32 bits) is placed on the timeline next to the board's present time as the
  heartbeats tell it; older than the last accepted event is ``STALE_TIME``, more than
  ``future_tolerance_us`` ahead of the board's present is ``FUTURE_TIME``. A rejected event keeps
  its number unused, so the next heartbeat reports it lost.
* ``storm_count`` duplicates within ``storm_window_us`` of host time raise ``DUPLICATE_STORM``.
"""
from __future__ import annotations

import collections
from dataclasses import dataclass, field
from enum import Enum
from typing import Deque, Optional

from kw_controller_node.fsm import FaultKind
from kw_controller_node.protocol.messages import (
    PROTOCOL_VERSION, U16, U32, BoardHeartbeat, ClutchAck, SwitchEvent)


class Rejection(Enum):
    """Why a board frame was not believed (counted per reason; never given to the state machine)."""

    NOT_SYNCED = "no board heartbeat yet on this connection"
    VERSION = "another protocol version"
    WRONG_BOOT = "boot id differs from the board's heartbeat"
    STALE_HEARTBEAT = "heartbeat older than the last one"
    FUTURE_HEARTBEAT = "heartbeat further ahead than time allows"
    DUPLICATE = "sequence number already seen (repeated, replayed or reordered)"
    OUT_OF_WINDOW = "sequence number too far ahead"
    STALE_TIME = "timestamp older than the last accepted event"
    FUTURE_TIME = "timestamp ahead of the board's present"


@dataclass(frozen=True)
class Verdict:
    """The judgement of one frame: ``accepted`` with ``board_us`` on the timeline, or ``rejected``;
    ``fault`` (with ``detail``) is raised either way when set."""

    accepted: bool
    board_us: Optional[int] = None
    rejected: Optional[Rejection] = None
    fault: Optional[FaultKind] = None
    detail: str = ""


def serial_delta(a: int, b: int, bits: int) -> int:
    """``a - b`` in serial-number arithmetic modulo 2**bits, in [-2**(bits-1), 2**(bits-1))."""
    half = 1 << (bits - 1)
    return ((a - b + half) & ((1 << bits) - 1)) - half


@dataclass
class SyncCounters:
    """What :class:`BoardSync` saw."""

    accepted: int = 0
    events_lost: int = 0  # switch events numbered but never received
    restarts: int = 0
    rejected: dict[Rejection, int] = field(default_factory=lambda: {r: 0 for r in Rejection})

    @property
    def rejected_total(self) -> int:
        """All frames not believed."""
        return sum(self.rejected.values())


class BoardSync:
    """The host's view of one board (see the module docstring); times are host ``monotonic_ns``.

    Args:
        window: how far ahead (in event numbers) an event may be and still be accepted.
        reorder_slack: how far behind the last accepted event a heartbeat's next number may be.
        future_tolerance_us: how far beyond the board's present (per its heartbeats) a time may be.
        storm_count, storm_window_us: duplicates within that host time that are a storm.
    """

    def __init__(self, *, window: int = 64, reorder_slack: int = 8, future_tolerance_us: int = 500_000,
                 storm_count: int = 8, storm_window_us: int = 1_000_000) -> None:
        self.window = window
        self.reorder_slack = reorder_slack
        self.future_tolerance_us = future_tolerance_us
        self.storm_count = storm_count
        self.storm_window_us = storm_window_us
        self.counters = SyncCounters()
        self.boot: Optional[int] = None
        self.expected: Optional[int] = None  # the next switch-event number
        self._uptime_ms = 0  # 64-bit board uptime of the last heartbeat
        self._hb_host_ns = 0
        self._last_event_us: Optional[int] = None
        self._offsets: Deque[int] = collections.deque(maxlen=64)
        self._duplicates: Deque[int] = collections.deque()

    # -- state -------------------------------------------------------------------------------
    @property
    def synced(self) -> bool:
        """True once a heartbeat of this connection has been believed."""
        return self.boot is not None

    def reset(self) -> None:
        """Forget the board (a new connection): the next heartbeat synchronises again."""
        self.boot = self.expected = self._last_event_us = None
        self._offsets.clear()
        self._duplicates.clear()

    def board_now_us(self, host_ns: int) -> int:
        """The board's present time at ``host_ns``, as its last heartbeat tells it."""
        return self._uptime_ms * 1000 + max(0, host_ns - self._hb_host_ns) // 1000

    def to_host_ns(self, board_us: int) -> int:
        """The host time of a board time: the lower envelope of ``host_rx - board_t`` (the transport only delays)."""
        return board_us * 1000 + min(self._offsets)

    # -- judgements ----------------------------------------------------------------------------
    def heartbeat(self, hb: BoardHeartbeat, host_ns: int) -> Verdict:
        """Judge a board heartbeat."""
        if hb.version != PROTOCOL_VERSION:
            return self._reject(Rejection.VERSION, f"board speaks protocol {hb.version}, host {PROTOCOL_VERSION}")
        if self.boot != hb.boot:
            fault, detail = None, f"synchronised on boot {hb.boot}"
            if self.boot is not None:
                self.counters.restarts += 1
                fault, detail = FaultKind.BOARD_RESTART, f"board restarted: boot id {self.boot} -> {hb.boot}"
            self.reset()
            self.boot, self.expected = hb.boot, hb.next_seq
            self._uptime_ms, self._hb_host_ns = hb.uptime_ms, host_ns
            return self._accept(hb.uptime_ms * 1000, host_ns, fault, detail)
        step_ms = serial_delta(hb.uptime_ms, self._uptime_ms & U32, 32)
        if step_ms < 0:
            return self._reject(Rejection.STALE_HEARTBEAT, f"uptime {hb.uptime_ms} ms is {-step_ms} ms old")
        if step_ms * 1000 > (host_ns - self._hb_host_ns) // 1000 + self.future_tolerance_us:
            return self._reject(Rejection.FUTURE_HEARTBEAT, f"uptime {hb.uptime_ms} ms jumps {step_ms} ms ahead")
        self._uptime_ms += step_ms
        self._hb_host_ns = host_ns
        fault, detail = None, ""
        ahead = serial_delta(hb.next_seq, self.expected, 16)
        if ahead > 0:
            self.counters.events_lost += ahead
            fault, detail = FaultKind.EVENTS_LOST, (
                f"the board's heartbeat says {ahead} switch event(s) were sent that never arrived "
                f"(seq {self.expected}..{(hb.next_seq - 1) & U16})")
            self.expected = hb.next_seq
        elif ahead < -self.reorder_slack:
            fault, detail = FaultKind.SEQUENCE_MISMATCH, (
                f"the board's heartbeat says its next event is seq {hb.next_seq}, "
                f"{-ahead} behind the events accepted (next {self.expected})")
            self.expected = hb.next_seq
        return self._accept(self._uptime_ms * 1000, host_ns, fault, detail)

    def switch(self, ev: SwitchEvent, host_ns: int) -> Verdict:
        """Judge a switch event; accepted ones carry their board time on the timeline."""
        if self.boot is None or self.expected is None:
            return self._reject(Rejection.NOT_SYNCED, f"seq {ev.seq} before any board heartbeat")
        if ev.boot != self.boot:
            return self._reject(Rejection.WRONG_BOOT, f"seq {ev.seq} of boot {ev.boot}, board is in boot {self.boot}")
        ahead = serial_delta(ev.seq, self.expected, 16)
        if ahead < 0:
            return self._duplicate(ev.seq, host_ns)
        if ahead > self.window:
            return self._reject(Rejection.OUT_OF_WINDOW,
                                f"seq {ev.seq} is {ahead} ahead of {self.expected} (window {self.window})")
        board_us, rejection, why = self._place(ev.t_us, host_ns)
        if rejection is not None:
            return self._reject(rejection, f"seq {ev.seq}: {why}")
        fault, detail = None, ""
        if ahead:
            self.counters.events_lost += ahead
            fault, detail = FaultKind.EVENTS_LOST, (
                f"switch event seq {ev.seq} arrived, {ahead} event(s) before it never did "
                f"(seq {self.expected}..{(ev.seq - 1) & U16})")
        self.expected = (ev.seq + 1) & U16
        self._last_event_us = board_us
        return self._accept(board_us, host_ns, fault, detail)

    def ack(self, ack: ClutchAck, host_ns: int) -> Verdict:
        """Judge a clutch acknowledgement (boot and time only: it numbers the host's commands)."""
        if self.boot is None:
            return self._reject(Rejection.NOT_SYNCED, f"ack of command {ack.acked_seq} before any board heartbeat")
        if ack.boot != self.boot:
            return self._reject(Rejection.WRONG_BOOT,
                                f"ack of command {ack.acked_seq} from boot {ack.boot}, board is in boot {self.boot}")
        board_us, rejection, why = self._place(ack.t_us, host_ns, monotonic=False)
        if rejection is not None:
            return self._reject(rejection, f"ack of command {ack.acked_seq}: {why}")
        return self._accept(board_us, host_ns)

    # -- internals -----------------------------------------------------------------------------
    def _place(self, t_us: int, host_ns: int, monotonic: bool = True) -> tuple[int, Optional[Rejection], str]:
        """``t_us`` on the timeline (the value with these low 32 bits nearest the board's present)."""
        now = self.board_now_us(host_ns)
        board_us = now + serial_delta(t_us, now & U32, 32)
        if monotonic and self._last_event_us is not None and board_us < self._last_event_us:
            return board_us, Rejection.STALE_TIME, (
                f"t {t_us} us is {self._last_event_us - board_us} us before the last accepted event")
        if board_us > now + self.future_tolerance_us:
            return board_us, Rejection.FUTURE_TIME, f"t {t_us} us is {board_us - now} us ahead of the board's present"
        return board_us, None, ""

    def _accept(self, board_us: int, host_ns: int, fault: Optional[FaultKind] = None, detail: str = "") -> Verdict:
        self.counters.accepted += 1
        self._offsets.append(host_ns - board_us * 1000)
        return Verdict(True, board_us, fault=fault, detail=detail)

    def _reject(self, why: Rejection, detail: str, fault: Optional[FaultKind] = None) -> Verdict:
        self.counters.rejected[why] += 1
        return Verdict(False, rejected=why, fault=fault, detail=f"{why.name}: {detail}")

    def _duplicate(self, seq: int, host_ns: int) -> Verdict:
        recent = self._duplicates
        recent.append(host_ns)
        while recent and host_ns - recent[0] > self.storm_window_us * 1000:
            recent.popleft()
        fault = None
        if len(recent) >= self.storm_count:
            recent.clear()
            fault = FaultKind.DUPLICATE_STORM
        return self._reject(Rejection.DUPLICATE, f"seq {seq} already seen (next expected {self.expected})"
                            + (f"; {self.storm_count} duplicates within {self.storm_window_us / 1e6:g} s" if fault
                               else ""), fault)
