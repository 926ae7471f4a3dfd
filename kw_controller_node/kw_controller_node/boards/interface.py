"""The one interface of every board, whatever carries it: a serial port, a CAN bus or ROS topics.

In the spirit of ros2_control's ``SystemInterface``: the controller node makes one board (by its
``board`` parameter), opens it, writes clutch commands to it, reads its state (the link, its
counters, what keeps it from being heard), hands it the run-time parameters it takes, and closes
it; it never asks which kind of board it has. A board tells its *listener* (a callable given to
the constructor) what happens, as the events of :mod:`.events`: believed switch events,
acknowledgements, doubts (:class:`~.events.BoardFault`) and link changes.

What every board does alike is here, once (``docs/board-protocol.md``, "Adapters and link
supervision"):

* link changes: a loss is counted; each change is a :class:`~.events.LinkChanged`; when the link
  comes up the board is sent the safe state (both clutches engaged) at once, never an older
  command: what the board did meanwhile is not known, and the walker may have landed. The
  controller then writes what its state machine holds (after a loss: both engaged, syncing);
* commands: numbered on 16 bits (as the board's acknowledgements name them), counted, and their
  latency recorded, from the switch event that caused one (its board time, mapped onto the host
  clock) to the command written;
* doubts the board raises itself: counted, then given to the listener.

Implementations: :class:`.wire.WireAdapter`, the link supervision the two wires share (a worker
thread, heartbeats both ways, ``HOST_STALL``, ``BOARD_SAFE_STATE``, ``CLUTCH_MISMATCH``), with
:class:`.serial_board.SerialBoard` and :class:`.can_board.CanBoard`; and
:class:`.sim_board.SimBoard`, the board ``sim`` (the simulator's topics, no wire).
"""
from __future__ import annotations

import collections
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Callable, ClassVar, Deque, Optional

from kw_controller_node.boards.events import BoardFault, LinkChanged, Listener, SwitchReceived
from kw_controller_node.fsm import FaultKind
from kw_controller_node.protocol.acceptance import SyncCounters
from kw_controller_node.protocol.messages import U16
from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand


@dataclass
class AdapterStats:
    """Counters and figures of one board (cumulative since construction); the acceptance
    counters (events lost, rejections by reason, restarts) are in ``BoardAdapter.sync_counters``.
    A board counts what its kind has: the board ``sim`` has no heartbeats, for one."""

    connects: int = 0
    connect_failures: int = 0
    link_losses: int = 0
    frames_rx: int = 0
    frames_tx: int = 0
    switch_events: int = 0  # believed
    acks: int = 0
    heartbeats_rx: int = 0
    heartbeats_tx: int = 0
    commands_sent: int = 0
    write_errors: int = 0
    unexpected_messages: int = 0  # host-side messages arriving at the host
    bad_frames: int = 0  # as counted by the decoder
    faults: int = 0  # BoardFault events raised
    host_stalls: int = 0
    board_safe_state: bool = False  # the last believed board heartbeat said it holds the safe state
    board_clutches: Optional[ClutchCommand] = None  # as the last believed board heartbeat reported them
    last_error: str = ""
    last_rejection: str = ""
    latencies_s: Deque[float] = field(default_factory=lambda: collections.deque(maxlen=1000), repr=False)
    """Switch event (board time) to clutch command written, for commands sent with a cause."""


def positive_seconds(name: str, value: float) -> float:
    """``value`` if it is a duration > 0 s; ValueError naming ``name`` otherwise."""
    if not value > 0:
        raise ValueError(f"{name} must be > 0 s, got {value!r}")
    return value


def poll(condition: Callable[[], object], timeout: float) -> bool:
    """Wait until ``condition()`` is true or ``timeout`` s have passed; return whether it is."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.005)
    return bool(condition())


class BoardAdapter(ABC):
    """The interface the controller uses, whatever the board (see the module docstring).

    Args:
        listener: called with each :data:`~.events.BoardEvent`, on the board's own thread (a wire
            board's worker, the sim board's executor): keep it short, or put the event on a queue.
    """

    RUNTIME_PARAMETERS: ClassVar[tuple[str, ...]] = ()
    """The parameters (durations in s) the board takes while running, by :meth:`set_parameter`."""

    def __init__(self, listener: Listener) -> None:
        self.listener = listener
        self.stats = AdapterStats()
        self._link_up = False
        self._cmd_seq = 0

    # -- what each kind of board implements ------------------------------------------------------
    @abstractmethod
    def open(self) -> None:
        """Start talking to the board; it keeps trying (and reconnecting) until :meth:`close`."""

    @abstractmethod
    def close(self) -> None:
        """Stop talking to the board and release what :meth:`open` took."""

    @abstractmethod
    def send_clutch_command(self, command: ClutchCommand, cause: Optional[SwitchReceived] = None) -> Optional[int]:
        """Write a clutch command now (on the caller's thread); return its sequence number.

        ``cause`` is the switch event that led to it: its seq goes with the command and the latency
        from the event's board time to this write is recorded in ``stats.latencies_s``. Returns None
        when nothing could be written (nothing is kept: at link up the board is sent the safe state).
        """

    @property
    @abstractmethod
    def sync_counters(self) -> SyncCounters:
        """What the acceptance rules saw: believed frames, events lost, restarts, rejections by reason."""

    @abstractmethod
    def _silence(self) -> str:
        """What is missing while the board is open but not heard, in words (for :meth:`problem`)."""

    # -- the same for every board ------------------------------------------------------------------
    @property
    def link_up(self) -> bool:
        """True while the board is heard."""
        return self._link_up

    def set_parameter(self, name: str, value: float) -> None:
        """Apply run-time parameter ``name`` (one of :attr:`RUNTIME_PARAMETERS`) from now on.

        Raises KeyError for a parameter this board does not take, ValueError for a value <= 0.
        """
        if name not in self.RUNTIME_PARAMETERS:
            raise KeyError(f"{type(self).__name__} takes no run-time parameter {name!r}")
        setattr(self, name, positive_seconds(name, value))

    def wait_opened(self, timeout: float) -> bool:
        """Wait until the first attempt to open the board has ended (at most ``timeout`` s); True if it opened."""
        poll(lambda: self.stats.connects or self.stats.connect_failures, timeout)
        return self.stats.connects > 0

    def problem(self) -> Optional[str]:
        """What keeps the board from being heard now, in words; None while the link is up."""
        if self._link_up:
            return None
        stats = self.stats
        if stats.connects == 0 or stats.last_error.startswith("connect:"):
            return f"cannot be opened ({stats.last_error or 'not tried yet'}); retrying"
        return (f"open, but {self._silence()}"
                + (f" ({stats.last_error})" if stats.last_error else "")
                + (f"; last frame not believed: {stats.last_rejection}" if stats.last_rejection else ""))

    def __enter__(self) -> "BoardAdapter":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- for the implementations -------------------------------------------------------------------
    def _next_command_seq(self) -> int:
        """The sequence number of the next command (16 bits, wrapping)."""
        seq = self._cmd_seq
        self._cmd_seq = (seq + 1) & U16
        return seq

    def _count_command(self, cause: Optional[SwitchReceived], written_ns: int) -> None:
        """A command written at ``written_ns`` (time.monotonic_ns()): counted, with its latency if it has a cause."""
        self.stats.frames_tx += 1
        self.stats.commands_sent += 1
        if cause is not None:
            self.stats.latencies_s.append((written_ns - cause.board_host_ns) * 1e-9)

    def _set_link(self, up: bool, reason: str) -> None:
        """Report a change of the link; at link up, send the safe state at once."""
        if up == self._link_up:
            return
        self._link_up = up
        if not up:
            self.stats.link_losses += 1
        self.listener(LinkChanged(up, reason, time.monotonic_ns()))
        if up:  # never an older command: the walker may have landed meanwhile
            self.send_clutch_command(SAFE_CLUTCHES)

    def _fault(self, kind: FaultKind, detail: str) -> None:
        """Raise a doubt the board saw itself."""
        self._raise(BoardFault(kind, detail, time.monotonic_ns()))

    def _raise(self, fault: BoardFault) -> None:
        """Count ``fault`` and hand it to the listener."""
        self.stats.faults += 1
        self.listener(fault)
