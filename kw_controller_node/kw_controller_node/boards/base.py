"""The one interface of every board adapter, and the link supervision they share.

An adapter owns one worker thread. The thread connects (opens the port or builds the bus),
reads frames, hands each switch event and acknowledgement to the *listener* (a callable given
to the constructor, called on the worker thread: keep it short, or put the event on a queue),
sends the host heartbeat, and watches the board's heartbeat. When the transport fails it
closes it, reports the link down and tries again every ``reconnect_interval`` seconds.

Link states and the safe state (``docs/board-protocol.md``):

* the link is *up* from the first good frame after connecting until the transport fails or no
  good frame has arrived for ``heartbeat_timeout`` seconds (the board heartbeats every 20 ms);
* each change is reported as :class:`LinkChanged`; the controller's answer to a lost link is
  :meth:`kw_controller_node.fsm.ClutchFsm.link_lost` (both clutches engaged, latched);
* when the link comes up again the adapter re-sends the last clutch command it was given, so
  the board ends up in whatever the controller holds (after a loss: both engaged);
* the board on its side engages both clutches when the host's heartbeat stops
  (``BoardStatus.SAFE_STATE`` in its heartbeat), so a dead host or cable is safe as well.

A simulated board (ROS topics instead of a wire) implements the same three hooks
(``_connect``, ``_disconnect``, ``_read``/``_write``) or the public methods directly.
"""
from __future__ import annotations

import collections
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Callable, Deque, Optional, Union

from kw_controller_node.protocol.messages import (
    U16, ClutchAck, ClutchCommandMsg, Heartbeat, Message, Sender, SwitchEvent)
from kw_controller_node.signals import ClutchCommand


@dataclass(frozen=True)
class SwitchReceived:
    """A switch event from the board.

    ``host_ns``: time.monotonic_ns() when the frame was decoded. ``board_us``: the board's clock,
    unwrapped to 64 bits. ``board_host_ns``: the board time mapped onto the host clock
    (:class:`BoardClock`; the earliest the event could have reached the host).
    """

    event: SwitchEvent
    host_ns: int
    board_us: int
    board_host_ns: int


@dataclass(frozen=True)
class AckReceived:
    """The board applied a clutch command; ``rtt_s`` is write-to-ack time, or None if the command is unknown."""

    ack: ClutchAck
    host_ns: int
    rtt_s: Optional[float]


@dataclass(frozen=True)
class LinkChanged:
    """The link went up or down; ``reason`` says why (for logs and diagnostics)."""

    up: bool
    reason: str
    host_ns: int


BoardEvent = Union[SwitchReceived, AckReceived, LinkChanged]
Listener = Callable[[BoardEvent], None]


class BoardClock:
    """Unwraps the board's 32-bit microsecond clock and maps it onto the host's monotonic clock.

    The offset is the minimum of ``host_rx - board_time`` over the last ``window`` samples: the
    transport only ever delays, so the lower envelope is the offset plus the smallest delay.
    A backwards step (not a wrap) means the board restarted: the history is cleared.
    """

    def __init__(self, window: int = 64) -> None:
        self._last32: Optional[int] = None
        self._high = 0
        self._offsets: Deque[int] = collections.deque(maxlen=window)
        self.restarts = 0

    def update(self, t_us32: int, host_ns: int) -> int:
        """Take one board stamp received at ``host_ns``; return it unwrapped (64-bit microseconds)."""
        if self._last32 is not None:
            forward = (t_us32 - self._last32) & 0xFFFFFFFF
            if forward >= 0x80000000:  # backwards: the board restarted
                self.restarts += 1
                self._high = 0
                self._offsets.clear()
            elif t_us32 < self._last32:  # wrapped
                self._high += 1 << 32
        self._last32 = t_us32
        board_us = self._high + t_us32
        self._offsets.append(host_ns - board_us * 1000)
        return board_us

    def to_host_ns(self, board_us: int) -> int:
        """The host time of a board time (needs at least one :meth:`update`)."""
        return board_us * 1000 + min(self._offsets)


@dataclass
class AdapterStats:
    """Counters and figures of one adapter (cumulative since construction)."""

    connects: int = 0
    connect_failures: int = 0
    link_losses: int = 0
    frames_rx: int = 0
    frames_tx: int = 0
    switch_events: int = 0
    switch_events_lost: int = 0  # gaps in the board's switch-event sequence numbers
    switch_duplicates: int = 0  # repeated or older sequence numbers, dropped
    acks: int = 0
    heartbeats_rx: int = 0
    heartbeats_tx: int = 0
    commands_sent: int = 0
    write_errors: int = 0
    unexpected_messages: int = 0  # host-side messages arriving at the host
    bad_frames: int = 0  # as counted by the decoder
    board_restarts: int = 0
    board_safe_state: bool = False  # the last board heartbeat said it holds the safe state
    last_error: str = ""
    latencies_s: Deque[float] = field(default_factory=lambda: collections.deque(maxlen=1000), repr=False)
    """Switch event (board time) to clutch command written, for commands sent with a cause."""


class SwitchSequence:
    """The board's switch-event sequence numbers (``mask`` wide, wrapping): a gap counts lost
    events, a repeated or older number is a duplicate to drop. :meth:`reset` forgets the last
    number, for a board (or simulator) that starts counting again."""

    def __init__(self, mask: int, stats: AdapterStats) -> None:
        """Numbers modulo ``mask + 1``; counts go to ``stats``."""
        self.mask = mask
        self.stats = stats
        self.last: Optional[int] = None

    def reset(self) -> None:
        """Accept the next number, whatever it is."""
        self.last = None

    def accept(self, seq: int) -> bool:
        """Whether the event numbered ``seq`` is new (counted) or a duplicate (counted, to drop)."""
        if self.last is not None:
            step = (seq - self.last) & self.mask
            if step == 0 or step > self.mask >> 1:
                self.stats.switch_duplicates += 1
                return False
            self.stats.switch_events_lost += step - 1
        self.last = seq
        self.stats.switch_events += 1
        return True


class LinkDown(OSError):
    """The transport failed; the worker reconnects."""


class BoardAdapter(ABC):
    """The interface the controller uses, whatever the wire.

    Args:
        listener: called on the worker thread with each :data:`BoardEvent`.
        heartbeat_period: seconds between host heartbeats.
        heartbeat_timeout: seconds without a good frame from the board before the link is lost.
        reconnect_interval: seconds between attempts to reconnect.
    """

    read_timeout = 0.01

    def __init__(self, listener: Listener, *, heartbeat_period: float = 0.05,
                 heartbeat_timeout: float = 0.5, reconnect_interval: float = 0.2) -> None:
        for name, value in (("heartbeat_period", heartbeat_period), ("heartbeat_timeout", heartbeat_timeout),
                            ("reconnect_interval", reconnect_interval)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0 s, got {value!r}")
        self.listener = listener
        self.heartbeat_period = heartbeat_period
        self.heartbeat_timeout = heartbeat_timeout
        self.reconnect_interval = reconnect_interval
        self.stats = AdapterStats()
        self.clock = BoardClock()
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._connected = False
        self._link_up = False
        self._last_rx = 0.0
        self._cmd_seq = 0
        self._hb_seq = 0
        self._last_command: Optional[ClutchCommand] = None
        self._sent_ns: "collections.OrderedDict[int, int]" = collections.OrderedDict()
        self.switch_sequence = SwitchSequence(U16, self.stats)

    # -- transport hooks -------------------------------------------------------------------
    @abstractmethod
    def _connect(self) -> None:
        """Open the transport; raise OSError (or LinkDown) if it cannot be opened now."""

    @abstractmethod
    def _disconnect(self) -> None:
        """Close the transport; never raises."""

    @abstractmethod
    def _read(self, timeout: float) -> list[Message]:
        """Messages received within ``timeout`` s (may be none); raise OSError if the transport failed."""

    @abstractmethod
    def _write(self, msg: Message) -> None:
        """Send one message; raise OSError if the transport failed."""

    # -- public interface ------------------------------------------------------------------
    @property
    def link_up(self) -> bool:
        """True while the board is heard (see the module docstring)."""
        return self._link_up

    @property
    def last_command(self) -> Optional[ClutchCommand]:
        """The last clutch command given to :meth:`send_clutch_command` (re-sent on reconnect)."""
        return self._last_command

    def open(self) -> None:
        """Start the worker thread (it connects, and keeps reconnecting until :meth:`close`)."""
        if self._thread is not None:
            raise RuntimeError(f"{type(self).__name__} is already open")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the worker thread and close the transport."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def __enter__(self) -> "BoardAdapter":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_link(self, timeout: float) -> bool:
        """Block until the link is up or ``timeout`` s have passed; return :attr:`link_up`."""
        deadline = time.monotonic() + timeout
        while not self._link_up and time.monotonic() < deadline:
            time.sleep(0.005)
        return self._link_up

    def send_clutch_command(self, command: ClutchCommand, cause: Optional[SwitchReceived] = None) -> Optional[int]:
        """Write a clutch command now (on the caller's thread); return its sequence number.

        ``cause`` is the switch event that led to it: its seq goes into the frame and the latency
        from the event's board time to this write is recorded in ``stats.latencies_s``. Returns
        None when the link is down (the command is kept and sent when it comes back).
        """
        self._last_command = command
        if not self._connected:
            return None
        with self._write_lock:
            seq = self._cmd_seq
            self._cmd_seq = (seq + 1) & U16
            msg = ClutchCommandMsg(command, seq, None if cause is None else cause.event.seq)
            self._sent_ns[seq] = time.monotonic_ns()  # before writing: the ack may beat us back
            while len(self._sent_ns) > 256:
                self._sent_ns.popitem(last=False)
            try:
                self._write(msg)
            except OSError as exc:
                self.stats.write_errors += 1
                self.stats.last_error = f"write: {exc}"
                return None
            now = time.monotonic_ns()
            self.stats.frames_tx += 1
            self.stats.commands_sent += 1
        if cause is not None:
            self.stats.latencies_s.append((now - cause.board_host_ns) * 1e-9)
        return seq

    # -- the worker --------------------------------------------------------------------------
    def _set_link(self, up: bool, reason: str) -> None:
        if up == self._link_up:
            return
        self._link_up = up
        if not up:
            self.stats.link_losses += 1
        self.listener(LinkChanged(up, reason, time.monotonic_ns()))
        if up and self._last_command is not None:
            self.send_clutch_command(self._last_command)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._connect()
            except OSError as exc:
                self.stats.connect_failures += 1
                self.stats.last_error = f"connect: {exc}"
                self._stop.wait(self.reconnect_interval)
                continue
            self.stats.connects += 1
            self._connected = True
            self.switch_sequence.reset()
            self._last_rx = time.monotonic()
            reason = "closed"
            try:
                self._serve()
            except OSError as exc:
                reason = f"transport failed: {exc}"
                self.stats.last_error = reason
            finally:
                self._connected = False
                with self._write_lock:
                    self._disconnect()
                self._set_link(False, reason)
            if not self._stop.is_set():
                self._stop.wait(self.reconnect_interval)

    def _serve(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self._send_heartbeat()
                next_hb = now + self.heartbeat_period
            for msg in self._read(min(self.read_timeout, self.heartbeat_period)):
                self._dispatch(msg)
            if self._link_up and time.monotonic() - self._last_rx > self.heartbeat_timeout:
                self._set_link(False, f"no frame from the board for more than {self.heartbeat_timeout} s")

    def _send_heartbeat(self) -> None:
        with self._write_lock:
            msg = Heartbeat(Sender.HOST, (time.monotonic_ns() // 1000) & 0xFFFFFFFF, self._hb_seq)
            self._hb_seq = (self._hb_seq + 1) & U16
            self._write(msg)
        self.stats.heartbeats_tx += 1
        self.stats.frames_tx += 1

    def _dispatch(self, msg: Message) -> None:
        host_ns = time.monotonic_ns()
        self.stats.frames_rx += 1
        if isinstance(msg, (ClutchCommandMsg,)) or (isinstance(msg, Heartbeat) and msg.sender is Sender.HOST):
            self.stats.unexpected_messages += 1  # our own kind of frame echoed back: not the board
            return
        self._last_rx = time.monotonic()
        self._set_link(True, "board heard")
        if isinstance(msg, Heartbeat):
            self.stats.heartbeats_rx += 1
            self.stats.board_safe_state = bool(msg.status & 1)
            self._clock_update(msg.t_us, host_ns)
        elif isinstance(msg, SwitchEvent):
            board_us = self._clock_update(msg.t_us, host_ns)
            if not self.switch_sequence.accept(msg.seq):
                return
            self.listener(SwitchReceived(msg, host_ns, board_us, self.clock.to_host_ns(board_us)))
        elif isinstance(msg, ClutchAck):
            self.stats.acks += 1
            sent = self._sent_ns.get(msg.acked_seq)
            self.listener(AckReceived(msg, host_ns, None if sent is None else (host_ns - sent) * 1e-9))

    def _clock_update(self, t_us: int, host_ns: int) -> int:
        restarts = self.clock.restarts
        board_us = self.clock.update(t_us, host_ns)
        if self.clock.restarts != restarts:
            self.stats.board_restarts += 1
            self.switch_sequence.reset()  # a restarted board counts from scratch
        return board_us
