"""The four board messages, independent of the wire (serial or CAN).

Field widths follow the wire: sequence numbers are 16-bit and wrap, board timestamps are the
board's microsecond clock in 32 bits (wraps after 71.6 minutes; :class:`kw_controller_node.boards.base.BoardClock`
unwraps it). Constructors check ranges and raise :class:`FrameError` naming the field.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Optional, Union

from kw_controller_node.signals import ClutchCommand, Switch

U16 = 0xFFFF
U32 = 0xFFFFFFFF


class FrameError(ValueError):
    """A frame or field that cannot be decoded or encoded; the message names the field."""


def _check(name: str, value: int, top: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= top:
        raise FrameError(f"field {name}: expected an integer in 0..{top}, got {value!r}")
    return value


class Sender(IntEnum):
    """Who sent a heartbeat."""

    BOARD = 0
    HOST = 1


class BoardStatus(IntEnum):
    """Bits of the board heartbeat's status byte."""

    SAFE_STATE = 1  # the board holds both clutches engaged because the host's heartbeat stopped


@dataclass(frozen=True)
class SwitchEvent:
    """Board -> host: ``switch`` became ``closed`` (or open) at board time ``t_us``; ``seq`` counts switch events."""

    switch: Switch
    closed: bool
    t_us: int
    seq: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "switch", Switch(_check("switch", int(self.switch), 3)))
        _check("t_us", self.t_us, U32)
        _check("seq", self.seq, U16)


@dataclass(frozen=True)
class ClutchCommandMsg:
    """Host -> board: set the clutches; ``seq`` counts commands; ``cause_seq`` is the switch event that caused it."""

    command: ClutchCommand
    seq: int
    cause_seq: Optional[int] = None

    def __post_init__(self) -> None:
        _check("seq", self.seq, U16)
        if self.cause_seq is not None:
            _check("cause_seq", self.cause_seq, U16)


@dataclass(frozen=True)
class ClutchAck:
    """Board -> host: command ``acked_seq`` was applied; ``clutches`` is the state now, at board time ``t_us``."""

    acked_seq: int
    clutches: ClutchCommand
    t_us: int

    def __post_init__(self) -> None:
        _check("acked_seq", self.acked_seq, U16)
        _check("t_us", self.t_us, U32)


@dataclass(frozen=True)
class Heartbeat:
    """Either way: the sender is alive; ``t_us`` its clock, ``seq`` counts its heartbeats, ``status`` bits."""

    sender: Sender
    t_us: int
    seq: int
    status: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "sender", Sender(self.sender))
        _check("t_us", self.t_us, U32)
        _check("seq", self.seq, U16)
        _check("status", self.status, 0xFF)


Message = Union[SwitchEvent, ClutchCommandMsg, ClutchAck, Heartbeat]

HAS_CAUSE = 0x80
"""Bit of the command's clutch byte: the cause_seq field is meaningful."""


def command_bits(msg: ClutchCommandMsg) -> int:
    """The command's clutch byte: bit 0 inner, bit 1 outer, bit 7 = has a cause."""
    return msg.command.to_bits() | (HAS_CAUSE if msg.cause_seq is not None else 0)


def command_from_fields(bits: int, seq: int, cause: int) -> ClutchCommandMsg:
    """Build a command from its wire fields; bits other than 0, 1 and 7 must be zero."""
    if bits & ~(HAS_CAUSE | 3):
        raise FrameError(f"field clutch bits: reserved bits set in 0x{bits:02x}")
    return ClutchCommandMsg(ClutchCommand.from_bits(bits), seq, cause if bits & HAS_CAUSE else None)


def clutch_from_bits(bits: int) -> ClutchCommand:
    """A clutch state byte (bits 0 and 1 only)."""
    if bits & ~3:
        raise FrameError(f"field clutch bits: reserved bits set in 0x{bits:02x}")
    return ClutchCommand.from_bits(bits)


def switch_from_fields(switch: int, state: int, t_us: int, seq: int) -> SwitchEvent:
    """Build a switch event from its wire fields; state must be 0 (open) or 1 (closed)."""
    if state not in (0, 1):
        raise FrameError(f"field state: expected 0 (open) or 1 (closed), got {state}")
    if switch > 3:
        raise FrameError(f"field switch: expected 0..3, got {switch}")
    return SwitchEvent(Switch(switch), bool(state), t_us, seq)
