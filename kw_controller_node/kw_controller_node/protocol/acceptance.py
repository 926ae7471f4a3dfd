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
  and the numbering start again from it. A boot seen before on this connection goes on where it
  was left (its heartbeats may not be older than the last believed one), so no number is ever
  opened again; but ``restale_count`` heartbeats in a row that contradict the host's record of
  their boot (each stale or too far ahead, below) are the board's own word against that record (a
  restart without a new boot id, or a record from a forged frame): a restart from them. An event or ack with another boot id is ``WRONG_BOOT``: only a heartbeat states
  a restart.
* Heartbeats move the timeline forward only: an uptime not newer than the last (a copy included:
  it keeps no link alive) is ``STALE_HEARTBEAT``; one ahead by more than ``future_tolerance_us``
  both of the host's own clock since the last believed heartbeat and of the board's present (the
  mapping below) is ``FUTURE_HEARTBEAT`` (either measure alone is fooled: the first by a late
  heartbeat before it, the second by a late first heartbeat of the boot).
* Switch events are numbered modulo 2^16 (serial-number arithmetic, RFC 1982). With ``expected``
  the next number: an event numbered before ``expected``
  is a ``DUPLICATE`` if that number was believed, else it is ``OUT_OF_ORDER`` (it comes after a
  number beyond it was taken: reordered, late past a loss, or a forged number before it) and the
  numbering cannot be trusted (fault ``SEQUENCE_MISMATCH``); one more than ``window`` ahead is
  ``OUT_OF_WINDOW`` and changes nothing; one up to ``window`` ahead is believed, and the numbers
  skipped are lost events (fault ``EVENTS_LOST``).
* A heartbeat whose ``next_seq`` is ahead of ``expected`` reports lost events (``EVENTS_LOST``)
  and the numbering follows it. One behind by up to ``reorder_slack`` over numbers all believed
  was overtaken by those events (CAN arbitration) and is no fault; any other heartbeat behind
  contradicts what was believed (``SEQUENCE_MISMATCH``) and the numbering follows the board's, but
  a number once believed stays a duplicate in that boot (the last 256), so no event is believed
  twice, and no event older than the last believed one is believed at all.
* An event's ``t_us`` (32 bits) is placed on the timeline next to the board's present time as the
  heartbeats tell it; older than the last believed event is ``STALE_TIME``, more than
  ``future_tolerance_us`` ahead of the board's present is ``FUTURE_TIME``. A rejected event keeps
  its number unused, so the next heartbeat reports it lost.
* ``storm_count`` duplicates within ``storm_window_us`` of host time raise ``DUPLICATE_STORM``.

Board times map onto the host clock by the lower envelope of ``host_rx - board_t`` (the wire only
delays), which may rise by ``drift`` (s per s: the two clocks' rates differ) so that it follows a
slowly drifting board clock, and which a burst of late frames (a stalled wire) cannot raise.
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
    STALE_HEARTBEAT = "heartbeat older than the last one of its boot"
    FUTURE_HEARTBEAT = "heartbeat further ahead than time allows"
    DUPLICATE = "sequence number already believed (repeated or replayed)"
    OUT_OF_ORDER = "sequence number passed without it (reordered, late or forged)"
    OUT_OF_WINDOW = "sequence number too far ahead"
    STALE_TIME = "timestamp older than the last believed event"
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


@dataclass
class _Boot:
    """What the host knows of one boot of the board."""

    boot: int
    expected: int  # the next switch-event number
    uptime_ms: int  # 64-bit uptime of the last believed heartbeat
    hb_host_ns: int  # when that heartbeat arrived
    last_event_us: Optional[int] = None
    believed: Deque[int] = field(default_factory=lambda: collections.deque(maxlen=256))
    offset_ns: Optional[int] = None  # host_rx - board_t, lower envelope
    offset_at_ns: int = 0


class BoardSync:
    """The host's view of one board (see the module docstring); times are host ``monotonic_ns``.

    Args:
        window: how far ahead (in event numbers) an event may be and still be believed.
        reorder_slack: how far behind the last believed event a heartbeat's next number may be.
        future_tolerance_us: how far beyond the board's present (per its heartbeats) a time may be.
        storm_count, storm_window_us: duplicates within that host time that are a storm.
        drift: how fast (s per s) the board-to-host offset may rise.
        restale_count: heartbeats of one boot in a row, each stale or too far ahead, that make its
            timeline start again.
    """

    def __init__(self, *, window: int = 64, reorder_slack: int = 8, future_tolerance_us: int = 20_000,
                 storm_count: int = 8, storm_window_us: int = 1_000_000, drift: float = 1e-4,
                 restale_count: int = 3) -> None:
        self.window = window
        self.reorder_slack = reorder_slack
        self.future_tolerance_us = future_tolerance_us
        self.storm_count = storm_count
        self.storm_window_us = storm_window_us
        self.drift = drift
        self.restale_count = restale_count
        self.counters = SyncCounters()
        self._now: Optional[_Boot] = None
        self._left: "collections.OrderedDict[int, _Boot]" = collections.OrderedDict()  # boots left, by id
        self._duplicates: Deque[int] = collections.deque()
        self._contradicted: dict[int, int] = {}  # boot id -> heartbeats in a row contradicting its record

    # -- state -------------------------------------------------------------------------------
    @property
    def synced(self) -> bool:
        """True once a heartbeat of this connection has been believed."""
        return self._now is not None

    @property
    def boot(self) -> Optional[int]:
        """The board's boot id, as its last believed heartbeat stated it."""
        return None if self._now is None else self._now.boot

    @property
    def expected(self) -> Optional[int]:
        """The number the next switch event should have."""
        return None if self._now is None else self._now.expected

    def reset(self) -> None:
        """Forget the board (a new connection): the next heartbeat synchronises again."""
        self._now = None
        self._left.clear()
        self._duplicates.clear()
        self._contradicted.clear()

    def board_now_us(self, host_ns: int) -> int:
        """The board's present time at ``host_ns`` (by the host clock mapping: late frames do not slow it)."""
        return self._present(self._require(), host_ns)

    @staticmethod
    def _present(boot: _Boot, host_ns: int) -> int:
        assert boot.offset_ns is not None
        return (host_ns - boot.offset_ns) // 1000

    def to_host_ns(self, board_us: int) -> int:
        """The host time of a board time (the earliest a frame stamped then could have arrived)."""
        now = self._require()
        assert now.offset_ns is not None
        return board_us * 1000 + now.offset_ns

    def _require(self) -> _Boot:
        if self._now is None:
            raise RuntimeError("BoardSync: no board heartbeat believed yet")
        return self._now

    # -- judgements ----------------------------------------------------------------------------
    def heartbeat(self, hb: BoardHeartbeat, host_ns: int) -> Verdict:
        """Judge a board heartbeat."""
        if hb.version != PROTOCOL_VERSION:
            return self._reject(Rejection.VERSION, f"board speaks protocol {hb.version}, host {PROTOCOL_VERSION}")
        same = self._now is not None and self._now.boot == hb.boot
        known = self._now if same else self._left.get(hb.boot)
        if known is not None:  # the boot's timeline goes on: the heartbeat may not run back or leap ahead
            step_ms = serial_delta(hb.uptime_ms, known.uptime_ms & U32, 32)
            if step_ms == 0:  # a copy of the last one (a replay, or a bridge repeating it): no news of the board
                return self._reject(Rejection.STALE_HEARTBEAT, f"boot {hb.boot} uptime {hb.uptime_ms} ms again")
            stale = step_ms < 0
            ahead_us = min(step_ms * 1000 - (host_ns - known.hb_host_ns) // 1000,
                           (known.uptime_ms + step_ms) * 1000 - self._present(known, host_ns))
            if stale or ahead_us > self.future_tolerance_us:
                self._contradicted[hb.boot] = self._contradicted.get(hb.boot, 0) + 1
                off = f"{-step_ms} ms old" if stale else f"{ahead_us / 1000:.1f} ms ahead of time"
                if self._contradicted[hb.boot] < self.restale_count:
                    return self._reject(Rejection.STALE_HEARTBEAT if stale else Rejection.FUTURE_HEARTBEAT,
                                        f"boot {hb.boot} uptime {hb.uptime_ms} ms is {off}")
                # The board keeps contradicting the host's record of this boot: it restarted without a
                # new boot id, or the record came from a forged or corrupted frame. Its own word wins.
                return self._restart_from(hb, host_ns, f"{self.restale_count} heartbeats of boot {hb.boot} in a "
                                                       f"row contradict the host's record of it (the last {off})")
        self._contradicted.pop(hb.boot, None)
        fault, detail = None, ""
        if not same:
            if known is None:  # a boot not seen on this connection: its timeline starts here
                return self._restart_from(hb, host_ns, f"board restarted: boot id {self._now.boot} -> {hb.boot}"
                                          if self._now is not None else "")
            fault, detail = FaultKind.BOARD_RESTART, f"board restarted: boot id {self._now.boot} -> {hb.boot}"
            self._leave()
            self._now = self._left.pop(hb.boot)
        now = self._now
        assert now is not None and known is not None
        now.uptime_ms += step_ms
        now.hb_host_ns = host_ns
        ahead = serial_delta(hb.next_seq, now.expected, 16)
        if ahead > 0:
            self.counters.events_lost += ahead
            fault, detail = fault or FaultKind.EVENTS_LOST, "; ".join(filter(None, (detail, (
                f"the board's heartbeat says {ahead} switch event(s) were sent that never arrived "
                f"(seq {now.expected}..{(hb.next_seq - 1) & U16})"))))
            now.expected = hb.next_seq
        elif ahead < 0 and (-ahead > self.reorder_slack
                            or any((hb.next_seq + i) & U16 not in now.believed for i in range(-ahead))):
            fault, detail = fault or FaultKind.SEQUENCE_MISMATCH, "; ".join(filter(None, (detail, (
                f"the board's heartbeat says its next event is seq {hb.next_seq}, {-ahead} behind the "
                f"events believed (next {now.expected}), over numbers not all believed"))))
            now.expected = hb.next_seq  # the board's count; numbers believed stay duplicates
        return self._accept(now.uptime_ms * 1000, host_ns, fault, detail)

    def _leave(self) -> None:
        """Keep the present boot's record (the board may come back to it) and count a restart."""
        if self._now is not None:
            self.counters.restarts += 1
            self._left[self._now.boot] = self._now
            while len(self._left) > 8:
                self._left.popitem(last=False)

    def _restart_from(self, hb: BoardHeartbeat, host_ns: int, why: str) -> Verdict:
        """Start ``hb``'s boot afresh from ``hb``: a restart (``why``), or the connection's first sync."""
        first = self._now is None
        self._leave()
        self._left.pop(hb.boot, None)
        self._contradicted.pop(hb.boot, None)
        self._now = _Boot(hb.boot, hb.next_seq, hb.uptime_ms, host_ns)
        if first:
            return self._accept(hb.uptime_ms * 1000, host_ns, None, f"synchronised on boot {hb.boot}")
        return self._accept(hb.uptime_ms * 1000, host_ns, FaultKind.BOARD_RESTART, why)

    def switch(self, ev: SwitchEvent, host_ns: int) -> Verdict:
        """Judge a switch event; believed ones carry their board time on the timeline."""
        now = self._now
        if now is None:
            return self._reject(Rejection.NOT_SYNCED, f"seq {ev.seq} before any board heartbeat")
        if ev.boot != now.boot:
            return self._reject(Rejection.WRONG_BOOT, f"seq {ev.seq} of boot {ev.boot}, board is in boot {now.boot}")
        if ev.seq in now.believed:
            return self._duplicate(ev.seq, host_ns)
        ahead = serial_delta(ev.seq, now.expected, 16)
        if ahead < 0:
            return self._reject(Rejection.OUT_OF_ORDER, f"seq {ev.seq} arrived after seq {(now.expected - 1) & U16}",
                                FaultKind.SEQUENCE_MISMATCH)
        if ahead > self.window:
            return self._reject(Rejection.OUT_OF_WINDOW,
                                f"seq {ev.seq} is {ahead} ahead of {now.expected} (window {self.window})")
        board_us, rejection, why = self._place(ev.t_us, host_ns)
        if rejection is not None:
            return self._reject(rejection, f"seq {ev.seq}: {why}")
        fault, detail = None, ""
        if ahead:
            self.counters.events_lost += ahead
            fault, detail = FaultKind.EVENTS_LOST, (
                f"switch event seq {ev.seq} arrived, {ahead} event(s) before it never did "
                f"(seq {now.expected}..{(ev.seq - 1) & U16})")
        now.expected = (ev.seq + 1) & U16
        now.last_event_us = board_us
        now.believed.append(ev.seq)
        return self._accept(board_us, host_ns, fault, detail)

    def ack(self, ack: ClutchAck, host_ns: int) -> Verdict:
        """Judge a clutch acknowledgement (boot and time only: it numbers the host's commands)."""
        if self._now is None:
            return self._reject(Rejection.NOT_SYNCED, f"ack of command {ack.acked_seq} before any board heartbeat")
        if ack.boot != self._now.boot:
            return self._reject(Rejection.WRONG_BOOT, f"ack of command {ack.acked_seq} from boot {ack.boot}, "
                                                      f"board is in boot {self._now.boot}")
        board_us, rejection, why = self._place(ack.t_us, host_ns, monotonic=False)
        if rejection is not None:
            return self._reject(rejection, f"ack of command {ack.acked_seq}: {why}")
        return self._accept(board_us, host_ns)

    # -- internals -----------------------------------------------------------------------------
    def _place(self, t_us: int, host_ns: int, monotonic: bool = True) -> tuple[int, Optional[Rejection], str]:
        """``t_us`` on the timeline (the value with these low 32 bits nearest the board's present)."""
        now = self._require()
        present = self.board_now_us(host_ns)
        board_us = present + serial_delta(t_us, present & U32, 32)
        if monotonic and now.last_event_us is not None and board_us < now.last_event_us:
            return board_us, Rejection.STALE_TIME, (
                f"t {t_us} us is {now.last_event_us - board_us} us before the last believed event")
        if board_us > present + self.future_tolerance_us:
            return board_us, Rejection.FUTURE_TIME, (
                f"t {t_us} us is {board_us - present} us ahead of the board's present")
        return board_us, None, ""

    def _accept(self, board_us: int, host_ns: int, fault: Optional[FaultKind] = None, detail: str = "") -> Verdict:
        self.counters.accepted += 1
        now = self._require()
        sample = host_ns - board_us * 1000
        if now.offset_ns is None:
            now.offset_ns = sample
        else:  # the envelope may rise slowly (clock drift), and falls to any earlier arrival at once
            now.offset_ns = min(now.offset_ns + int(self.drift * (host_ns - now.offset_at_ns)), sample)
        now.offset_at_ns = host_ns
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
        storm = f"; {self.storm_count} duplicates within {self.storm_window_us / 1e6:g} s" if fault else ""
        return self._reject(Rejection.DUPLICATE, f"seq {seq} already believed (next expected {self.expected}){storm}",
                            fault)
