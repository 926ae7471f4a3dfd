"""The board messages as CAN frames, protocol version 2 (29-bit ids; table in ``docs/board-protocol.md``).

A frame is an extended (29-bit) id and the message's payload from
:func:`~kw_controller_node.protocol.messages.pack` (the bytes a serial frame wraps). The id's top
11 bits are a base (default 0x100, configurable so two robots can share a bus) plus the message's
:class:`~kw_controller_node.protocol.messages.Kind`, so lower kinds win arbitration (switch events
and clutch commands first); its low 18 bits are an end-to-end check, the low 18 bits of the CRC-32
of those 11 bits (2 bytes, little-endian) and the payload. The CAN controller's own CRC guards the
bus, but not a serial-to-CAN bridge (slcan, python-can's ``serial``), a transceiver or a driver:
the check does. The protocol version travels in the board heartbeat's status byte.
"""
from __future__ import annotations

import binascii
from dataclasses import dataclass

from kw_controller_node.protocol.messages import PAYLOAD_LEN, FrameError, Message, pack, unpack

DEFAULT_BASE_ID = 0x100
CHECK_BITS = 18
CHECK_MASK = (1 << CHECK_BITS) - 1
_LENGTHS = {int(k): n for k, n in PAYLOAD_LEN.items()}


def check(standard_id: int, data: bytes) -> int:
    """The 18-bit end-to-end check of a frame: low bits of CRC-32 over the 11-bit id (LE) and the data."""
    return binascii.crc32(standard_id.to_bytes(2, "little") + bytes(data)) & CHECK_MASK


def check_base_id(base_id: int) -> int:
    """A base id leaves room for offsets 0..0xF inside the 11-bit id space."""
    if not 0 <= base_id <= 0x7F0 or base_id & 0xF:
        raise FrameError(f"can base_id: expected a multiple of 0x10 in 0x000..0x7F0, got 0x{base_id:x}")
    return base_id


def encode(msg: Message, base_id: int = DEFAULT_BASE_ID) -> tuple[int, bytes]:
    """One message as ``(extended arbitration id, data)``."""
    kind, payload = pack(msg)
    standard = base_id + kind
    return standard << CHECK_BITS | check(standard, payload), payload


def decode(arbitration_id: int, data: bytes, base_id: int = DEFAULT_BASE_ID) -> Message:
    """Decode one (extended) frame of ours; raises FrameError naming the id and field otherwise."""
    standard = arbitration_id >> CHECK_BITS
    kind = standard - base_id
    if kind not in _LENGTHS:
        raise FrameError(f"can id 0x{arbitration_id:x}: not a board message id (base 0x{base_id:x})")
    if arbitration_id & CHECK_MASK != check(standard, data):
        raise FrameError(f"can id 0x{arbitration_id:x}: check 0x{arbitration_id & CHECK_MASK:05x} != "
                         f"0x{check(standard, data):05x}")
    try:
        return unpack(kind, bytes(data))
    except FrameError as exc:
        raise FrameError(f"can id 0x{arbitration_id:x}: {exc}") from None


@dataclass
class CanDecoderStats:
    """What the CAN decoder saw."""

    frames_in: int = 0
    frames: int = 0  # good board messages
    error_frames: int = 0
    remote_frames: int = 0
    foreign: int = 0  # other ids, or standard (11-bit) ids: someone else's traffic, skipped
    bad_length: int = 0
    bad_check: int = 0  # the id's end-to-end check does not match the frame
    bad_payload: int = 0

    @property
    def bad_frames(self) -> int:
        """Frames with our id that could not be decoded."""
        return self.bad_length + self.bad_check + self.bad_payload


class CanDecoder:
    """Decodes received CAN frames into messages; never raises; counts what it skips."""

    def __init__(self, base_id: int = DEFAULT_BASE_ID) -> None:
        self.base_id = check_base_id(base_id)
        self.stats = CanDecoderStats()
        self.last_error = ""

    def decode(self, arbitration_id: int, data: bytes, *, is_extended_id: bool = True,
               is_error_frame: bool = False, is_remote_frame: bool = False) -> Message | None:
        """The message in one received frame, or None (error, remote, foreign or bad frame)."""
        self.stats.frames_in += 1
        if is_error_frame:
            self.stats.error_frames += 1
            return None
        if is_remote_frame:
            self.stats.remote_frames += 1
            return None
        kind = (arbitration_id >> CHECK_BITS) - self.base_id
        if not is_extended_id or kind not in _LENGTHS:
            self.stats.foreign += 1
            return None
        if len(data) != _LENGTHS[kind]:
            self.stats.bad_length += 1
            self.last_error = f"can id 0x{arbitration_id:x}: expected {_LENGTHS[kind]} data bytes, got {len(data)}"
            return None
        if arbitration_id & CHECK_MASK != check(arbitration_id >> CHECK_BITS, data):
            self.stats.bad_check += 1
            self.last_error = f"can id 0x{arbitration_id:x}: the end-to-end check does not match the data"
            return None
        try:
            msg = decode(arbitration_id, bytes(data), self.base_id)
        except FrameError as exc:
            self.stats.bad_payload += 1
            self.last_error = str(exc)
            return None
        self.stats.frames += 1
        return msg
