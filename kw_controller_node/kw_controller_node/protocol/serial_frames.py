"""The serial framing of the board messages (byte by byte in ``docs/board-protocol.md``).

Frame: ``A5 | type | len | seq (u16 LE) | payload (len bytes) | crc (u16 LE)``. The CRC is
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, no final xor; check value of
"123456789" = 0x29B1) over type, len, seq and payload. No byte stuffing: the decoder resyncs
by length: it hunts for ``A5``, checks that type and length agree, waits for the whole frame,
checks the CRC, and on any failure drops only that ``A5`` byte and hunts again, so a good frame
right after garbage (or inside a bad frame's bytes) is still found.
"""
from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

from kw_controller_node.protocol.messages import (
    ClutchAck, ClutchCommandMsg, FrameError, Heartbeat, Message, Sender, SwitchEvent,
    clutch_from_bits, command_bits, command_from_fields, switch_from_fields)

SOF = 0xA5
HEADER = 5  # SOF, type, len, seq
CRC_LEN = 2

T_SWITCH, T_COMMAND, T_ACK, T_BOARD_HEARTBEAT, T_HOST_HEARTBEAT = 0x01, 0x02, 0x03, 0x04, 0x05
PAYLOAD_LEN = {T_SWITCH: 6, T_COMMAND: 3, T_ACK: 5, T_BOARD_HEARTBEAT: 5, T_HOST_HEARTBEAT: 5}
MAX_FRAME = HEADER + max(PAYLOAD_LEN.values()) + CRC_LEN


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (binascii.crc_hqx with init 0xFFFF)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode(msg: Message) -> bytes:
    """One message as one serial frame."""
    if isinstance(msg, SwitchEvent):
        ftype, seq, payload = T_SWITCH, msg.seq, struct.pack("<BBI", msg.switch, int(msg.closed), msg.t_us)
    elif isinstance(msg, ClutchCommandMsg):
        cause = 0 if msg.cause_seq is None else msg.cause_seq
        ftype, seq, payload = T_COMMAND, msg.seq, struct.pack("<BH", command_bits(msg), cause)
    elif isinstance(msg, ClutchAck):
        ftype, seq, payload = T_ACK, msg.acked_seq, struct.pack("<BI", msg.clutches.to_bits(), msg.t_us)
    elif isinstance(msg, Heartbeat):
        ftype = T_BOARD_HEARTBEAT if msg.sender is Sender.BOARD else T_HOST_HEARTBEAT
        seq, payload = msg.seq, struct.pack("<IB", msg.t_us, msg.status)
    else:
        raise FrameError(f"encode: not a board message: {type(msg).__name__}")
    body = struct.pack("<BBH", ftype, len(payload), seq) + payload
    return bytes([SOF]) + body + struct.pack("<H", crc16(body))


def _decode_payload(ftype: int, seq: int, payload: bytes) -> Message:
    if ftype == T_SWITCH:
        switch, state, t_us = struct.unpack("<BBI", payload)
        return switch_from_fields(switch, state, t_us, seq)
    if ftype == T_COMMAND:
        bits, cause = struct.unpack("<BH", payload)
        return command_from_fields(bits, seq, cause)
    if ftype == T_ACK:
        bits, t_us = struct.unpack("<BI", payload)
        return ClutchAck(seq, clutch_from_bits(bits), t_us)
    t_us, status = struct.unpack("<IB", payload)
    return Heartbeat(Sender.BOARD if ftype == T_BOARD_HEARTBEAT else Sender.HOST, t_us, seq, status)


@dataclass
class DecoderStats:
    """What the streaming decoder saw."""

    bytes_in: int = 0
    frames: int = 0  # good frames decoded
    skipped_bytes: int = 0  # bytes dropped while hunting for a frame
    bad_header: int = 0  # A5 followed by an unknown type or a length that does not fit the type
    bad_crc: int = 0
    bad_payload: int = 0  # CRC good, but a field out of range

    @property
    def bad_frames(self) -> int:
        """All frames rejected (header, CRC or payload)."""
        return self.bad_header + self.bad_crc + self.bad_payload


class SerialDecoder:
    """A streaming decoder: feed it any bytes, get whole messages; it never raises on input."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = DecoderStats()
        self.last_error = ""

    def feed(self, data: bytes) -> list[Message]:
        """Append ``data`` and return every complete message found, in order."""
        self.stats.bytes_in += len(data)
        self._buf += data
        out: list[Message] = []
        buf = self._buf
        while True:
            start = buf.find(SOF)
            if start < 0:
                self.stats.skipped_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.stats.skipped_bytes += start
                del buf[:start]
            if len(buf) < 3:
                break
            ftype, length = buf[1], buf[2]
            if PAYLOAD_LEN.get(ftype) != length:
                self._reject("bad_header", f"type 0x{ftype:02x} with length {length}")
                continue
            total = HEADER + length + CRC_LEN
            if len(buf) < total:
                break
            body = bytes(buf[1:HEADER + length])
            (crc,) = struct.unpack_from("<H", buf, HEADER + length)
            if crc != crc16(body):
                self._reject("bad_crc", f"type 0x{ftype:02x}: crc 0x{crc:04x} != 0x{crc16(body):04x}")
                continue
            (seq,) = struct.unpack_from("<H", body, 2)
            try:
                msg = _decode_payload(ftype, seq, body[4:])
            except FrameError as exc:
                self.stats.bad_payload += 1
                self.last_error = f"type 0x{ftype:02x}: {exc}"
                del buf[:total]  # the CRC vouches for the frame's bounds: drop all of it
                continue
            del buf[:total]
            self.stats.frames += 1
            out.append(msg)
        return out

    def clear(self) -> None:
        """Drop a partial frame (after a reconnect); the dropped bytes count as skipped."""
        self.stats.skipped_bytes += len(self._buf)
        self._buf.clear()

    def _reject(self, counter: str, why: str) -> None:
        setattr(self.stats, counter, getattr(self.stats, counter) + 1)
        self.last_error = why
        del self._buf[:1]  # drop the A5 only and hunt again from the next byte
        self.stats.skipped_bytes += 1
