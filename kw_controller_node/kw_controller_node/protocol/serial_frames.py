"""The serial framing of the board messages, protocol version 2 (byte by byte in ``docs/board-protocol.md``).

Frame: ``A5 | version (02) | kind | len | payload (len bytes) | crc (u32 LE)``; the payload is the
message's payload of :func:`kw_controller_node.protocol.messages.pack`, the same bytes a CAN frame
carries. The CRC is CRC-32 (IEEE 802.3, as ``binascii.crc32``: reflected polynomial 0xEDB88320,
init and final xor 0xFFFFFFFF; check value of "123456789" = 0xCBF43926) over version, kind, len
and payload. Version 1 used CRC-16, which accepted one random 16-byte string in about 1e5.

No byte stuffing: the decoder resyncs by length. It hunts for ``A5``, checks version, kind and
length, waits for the whole frame and checks the CRC. A candidate that fails drops only its
``A5``; after a frame is accepted the hunt goes on from the byte after its ``A5``, and a candidate
that starts inside that frame but ends after it is tried too, so no frame is ever hidden: not
behind a rejected candidate, and not behind a truncated frame whose missing last byte happened
to equal the next frame's ``A5`` (the truncated frame is then whole and right, and the next
frame, which shares that byte, is found as well).
"""
from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

from kw_controller_node.protocol.messages import (
    PAYLOAD_LEN, PROTOCOL_VERSION, FrameError, Message, pack, unpack)

SOF = 0xA5
HEADER = 4  # SOF, version, kind, len
CRC_LEN = 4
MAX_FRAME = HEADER + max(PAYLOAD_LEN.values()) + CRC_LEN
_LENGTHS = {int(k): n for k, n in PAYLOAD_LEN.items()}


def crc32(data: bytes) -> int:
    """CRC-32 (IEEE 802.3) of ``data``."""
    return binascii.crc32(data) & 0xFFFFFFFF


def encode(msg: Message) -> bytes:
    """One message as one serial frame."""
    kind, payload = pack(msg)
    body = bytes([PROTOCOL_VERSION, kind, len(payload)]) + payload
    return bytes([SOF]) + body + struct.pack("<I", crc32(body))


@dataclass
class DecoderStats:
    """What the streaming decoder saw."""

    bytes_in: int = 0
    frames: int = 0  # good frames decoded
    skipped_bytes: int = 0  # bytes outside every good frame
    bad_header: int = 0  # A5 followed by another version, an unknown kind or a length that does not fit it
    bad_crc: int = 0
    bad_payload: int = 0  # CRC good, but a field out of range

    @property
    def bad_frames(self) -> int:
        """All frames rejected (header, CRC or payload)."""
        return self.bad_header + self.bad_crc + self.bad_payload


class SerialDecoder:
    """A streaming decoder: feed it any bytes, get whole messages in order; it never raises on input."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._floor = 0  # bytes of _buf before this index belong to a frame already decoded
        self.stats = DecoderStats()
        self.last_error = ""

    def feed(self, data: bytes) -> list[Message]:
        """Append ``data`` and return every complete message found, in order."""
        self.stats.bytes_in += len(data)
        self._buf += data
        buf, out = self._buf, []
        pos = 0  # where the hunt goes on
        keep = len(buf)  # the first byte to keep for the next feed (an unfinished candidate)
        while True:
            start = buf.find(SOF, pos)
            if start < 0:
                self._skip(pos, len(buf))
                break
            self._skip(pos, start)
            pos = start + 1
            inside = start < self._floor  # a candidate inside a decoded frame: not garbage if it fails
            if len(buf) - start < HEADER:
                keep = start
                break
            version, kind, length = buf[start + 1], buf[start + 2], buf[start + 3]
            if version != PROTOCOL_VERSION or _LENGTHS.get(kind) != length:
                if not inside:
                    self._reject("bad_header", f"version {version}, kind 0x{kind:02x}, length {length}")
                continue
            end = start + HEADER + length + CRC_LEN
            if end <= self._floor:
                continue  # wholly inside a decoded frame: a payload byte that looks like a start
            if len(buf) < end:
                keep = start
                break
            body = bytes(buf[start + 1:start + HEADER + length])
            (crc,) = struct.unpack_from("<I", buf, end - CRC_LEN)
            if crc != crc32(body):
                if not inside:
                    self._reject("bad_crc", f"kind 0x{kind:02x}: crc 0x{crc:08x} != 0x{crc32(body):08x}")
                continue
            try:
                msg = unpack(kind, body[3:])
            except FrameError as exc:
                self.stats.bad_payload += 1
                self.last_error = str(exc)
                self._floor = end  # the CRC vouches for the frame's bounds: none of it is a start
                pos = end
                continue
            self.stats.frames += 1
            out.append(msg)
            self._floor = end
        del buf[:keep]
        self._floor = max(0, self._floor - keep)
        return out

    def clear(self) -> None:
        """Drop a partial frame (after a reconnect); the dropped bytes count as skipped."""
        self._skip(0, len(self._buf))
        self._buf.clear()
        self._floor = 0

    def _skip(self, lo: int, hi: int) -> None:
        """Count the bytes of [lo, hi) that no decoded frame covers as skipped."""
        self.stats.skipped_bytes += max(0, hi - max(lo, self._floor))

    def _reject(self, counter: str, why: str) -> None:
        setattr(self.stats, counter, getattr(self.stats, counter) + 1)
        self.stats.skipped_bytes += 1  # its A5
        self.last_error = why
