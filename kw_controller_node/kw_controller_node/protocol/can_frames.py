"""The board messages as CAN frames (11-bit ids; table in ``docs/board-protocol.md``).

The CAN controller does framing and CRC, so a frame is just an id and a payload. Ids are a base
(default 0x100, configurable so two robots can share a bus) plus an offset; lower ids win
arbitration, so switch events and clutch commands come first. All fields little-endian.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from kw_controller_node.protocol.messages import (
    ClutchAck, ClutchCommandMsg, FrameError, Heartbeat, Message, Sender, SwitchEvent,
    clutch_from_bits, command_bits, command_from_fields, switch_from_fields)

DEFAULT_BASE_ID = 0x100
OFF_SWITCH, OFF_COMMAND, OFF_ACK, OFF_BOARD_HEARTBEAT, OFF_HOST_HEARTBEAT = 0x0, 0x1, 0x2, 0x8, 0x9
DLC = {OFF_SWITCH: 8, OFF_COMMAND: 5, OFF_ACK: 7, OFF_BOARD_HEARTBEAT: 7, OFF_HOST_HEARTBEAT: 7}


def check_base_id(base_id: int) -> int:
    """A base id leaves room for offsets 0..0xF inside the 11-bit id space."""
    if not 0 <= base_id <= 0x7F0 or base_id & 0xF:
        raise FrameError(f"can base_id: expected a multiple of 0x10 in 0x000..0x7F0, got 0x{base_id:x}")
    return base_id


def encode(msg: Message, base_id: int = DEFAULT_BASE_ID) -> tuple[int, bytes]:
    """One message as ``(arbitration id, payload)``."""
    if isinstance(msg, SwitchEvent):
        return base_id + OFF_SWITCH, struct.pack("<BBHI", msg.switch, int(msg.closed), msg.seq, msg.t_us)
    if isinstance(msg, ClutchCommandMsg):
        cause = 0 if msg.cause_seq is None else msg.cause_seq
        return base_id + OFF_COMMAND, struct.pack("<BHH", command_bits(msg), msg.seq, cause)
    if isinstance(msg, ClutchAck):
        return base_id + OFF_ACK, struct.pack("<HBI", msg.acked_seq, msg.clutches.to_bits(), msg.t_us)
    if isinstance(msg, Heartbeat):
        off = OFF_BOARD_HEARTBEAT if msg.sender is Sender.BOARD else OFF_HOST_HEARTBEAT
        return base_id + off, struct.pack("<HIB", msg.seq, msg.t_us, msg.status)
    raise FrameError(f"encode: not a board message: {type(msg).__name__}")


def decode(arbitration_id: int, data: bytes, base_id: int = DEFAULT_BASE_ID) -> Message:
    """Decode one frame of ours; raises FrameError naming the id and field otherwise."""
    off = arbitration_id - base_id
    if off not in DLC:
        raise FrameError(f"can id 0x{arbitration_id:x}: not a board message id (base 0x{base_id:x})")
    if len(data) != DLC[off]:
        raise FrameError(f"can id 0x{arbitration_id:x}: expected {DLC[off]} data bytes, got {len(data)}")
    if off == OFF_SWITCH:
        switch, state, seq, t_us = struct.unpack("<BBHI", data)
        return switch_from_fields(switch, state, t_us, seq)
    if off == OFF_COMMAND:
        bits, seq, cause = struct.unpack("<BHH", data)
        return command_from_fields(bits, seq, cause)
    if off == OFF_ACK:
        acked, bits, t_us = struct.unpack("<HBI", data)
        return ClutchAck(acked, clutch_from_bits(bits), t_us)
    seq, t_us, status = struct.unpack("<HIB", data)
    return Heartbeat(Sender.BOARD if off == OFF_BOARD_HEARTBEAT else Sender.HOST, t_us, seq, status)


@dataclass
class CanDecoderStats:
    """What the CAN decoder saw."""

    frames_in: int = 0
    frames: int = 0  # good board messages
    error_frames: int = 0
    remote_frames: int = 0
    foreign: int = 0  # other ids, or extended ids: someone else's traffic, skipped
    bad_length: int = 0
    bad_payload: int = 0

    @property
    def bad_frames(self) -> int:
        """Frames with our id that could not be decoded."""
        return self.bad_length + self.bad_payload


class CanDecoder:
    """Decodes received CAN frames into messages; never raises; counts what it skips."""

    def __init__(self, base_id: int = DEFAULT_BASE_ID) -> None:
        self.base_id = check_base_id(base_id)
        self.stats = CanDecoderStats()
        self.last_error = ""

    def decode(self, arbitration_id: int, data: bytes, *, is_extended_id: bool = False,
               is_error_frame: bool = False, is_remote_frame: bool = False) -> Message | None:
        """The message in one received frame, or None (error, remote, foreign or bad frame)."""
        self.stats.frames_in += 1
        if is_error_frame:
            self.stats.error_frames += 1
            return None
        if is_remote_frame:
            self.stats.remote_frames += 1
            return None
        off = arbitration_id - self.base_id
        if is_extended_id or off not in DLC:
            self.stats.foreign += 1
            return None
        if len(data) != DLC[off]:
            self.stats.bad_length += 1
            self.last_error = f"can id 0x{arbitration_id:x}: expected {DLC[off]} data bytes, got {len(data)}"
            return None
        try:
            msg = decode(arbitration_id, bytes(data), self.base_id)
        except FrameError as exc:
            self.stats.bad_payload += 1
            self.last_error = str(exc)
            return None
        self.stats.frames += 1
        return msg
