"""Serial and CAN codecs: CRC against its published check value, byte layouts, round trips, garbage."""
from __future__ import annotations

import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kw_controller_node.protocol import can_frames, serial_frames
from kw_controller_node.protocol.messages import (
    ClutchAck, ClutchCommandMsg, FrameError, Heartbeat, Sender, SwitchEvent)
from kw_controller_node.signals import ClutchCommand, Switch


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, bit by bit, as the standard defines it (independent of binascii)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
clutches = st.builds(ClutchCommand, st.booleans(), st.booleans())
messages = st.one_of(
    st.builds(SwitchEvent, st.sampled_from(list(Switch)), st.booleans(), u32, u16),
    st.builds(ClutchCommandMsg, clutches, u16, st.one_of(st.none(), u16)),
    st.builds(ClutchAck, u16, clutches, u32),
    st.builds(Heartbeat, st.sampled_from(list(Sender)), u32, u16, st.integers(0, 255)),
)


def test_crc_check_value() -> None:
    assert serial_frames.crc16(b"123456789") == 0x29B1 == crc16_bitwise(b"123456789")


def test_switch_frame_byte_layout() -> None:
    frame = serial_frames.encode(SwitchEvent(Switch.OUTER_KNEE, True, 0x01020304, 0x0A0B))
    body = bytes([0x01, 6, 0x0B, 0x0A, 2, 1, 0x04, 0x03, 0x02, 0x01])
    assert frame == bytes([0xA5]) + body + struct.pack("<H", crc16_bitwise(body))


def test_command_frame_byte_layout() -> None:
    frame = serial_frames.encode(ClutchCommandMsg(ClutchCommand(inner=False, outer=True), 7, 0x1234))
    body = bytes([0x02, 3, 7, 0, 0x82, 0x34, 0x12])
    assert frame == bytes([0xA5]) + body + struct.pack("<H", crc16_bitwise(body))


def test_can_layout() -> None:
    assert can_frames.encode(SwitchEvent(Switch.INNER_FOOT, False, 0x11223344, 0x0102)) == (
        0x100, bytes([1, 0, 0x02, 0x01, 0x44, 0x33, 0x22, 0x11]))
    assert can_frames.encode(ClutchCommandMsg(ClutchCommand(True, False), 5), 0x200) == (
        0x201, bytes([0x01, 5, 0, 0, 0]))


@settings(max_examples=300, deadline=None)
@given(msgs=st.lists(messages, max_size=20), chunk=st.integers(1, 20))
def test_serial_round_trip_in_any_chunks(msgs: list, chunk: int) -> None:
    stream = b"".join(serial_frames.encode(m) for m in msgs)
    dec = serial_frames.SerialDecoder()
    out = []
    for i in range(0, len(stream), chunk):
        out += dec.feed(stream[i:i + chunk])
    assert out == msgs
    assert dec.stats.bad_frames == 0 and dec.stats.skipped_bytes == 0


@settings(max_examples=300, deadline=None)
@given(msg=messages, base=st.integers(0, 0x7F).map(lambda b: b << 4))
def test_can_round_trip(msg, base: int) -> None:
    arb, data = can_frames.encode(msg, base)
    assert arb < 0x800 and len(data) <= 8
    dec = can_frames.CanDecoder(base)
    assert dec.decode(arb, data) == msg and dec.stats.frames == 1


@settings(max_examples=300, deadline=None)
@given(garbage=st.binary(max_size=400))
def test_random_bytes_never_raise(garbage: bytes) -> None:
    dec = serial_frames.SerialDecoder()
    dec.feed(garbage)
    dec.feed(garbage[::-1])
    assert dec.stats.bytes_in == 2 * len(garbage)


@settings(max_examples=300, deadline=None)
@given(arb=st.integers(0, 0x1FFFFFFF), data=st.binary(max_size=8), ext=st.booleans(),
       err=st.booleans(), rtr=st.booleans())
def test_random_can_frames_never_raise(arb: int, data: bytes, ext: bool, err: bool, rtr: bool) -> None:
    dec = can_frames.CanDecoder()
    dec.decode(arb, data, is_extended_id=ext, is_error_frame=err, is_remote_frame=rtr)
    s = dec.stats
    assert s.frames_in == 1 == s.frames + s.error_frames + s.remote_frames + s.foreign + s.bad_frames


@settings(max_examples=300, deadline=None)
@given(msgs=st.lists(messages, min_size=1, max_size=12), garbage=st.lists(st.binary(max_size=30), min_size=13, max_size=13))
def test_resync_after_garbage(msgs: list, garbage: list) -> None:
    # Garbage without the start byte, so no forged frame can appear: every message comes through.
    parts = [g.replace(b"\xa5", b"") for g in garbage]
    stream = parts[0] + b"".join(serial_frames.encode(m) + parts[i + 1] for i, m in enumerate(msgs))
    dec = serial_frames.SerialDecoder()
    assert dec.feed(stream) == msgs


@settings(max_examples=300, deadline=None)
@given(msgs=st.lists(messages, min_size=2, max_size=10), which=st.integers(0, 10_000), bit=st.integers(0, 7),
       junk=st.binary(min_size=1, max_size=30))
def test_corruption_loses_only_the_hit_frame(msgs: list, which: int, bit: int, junk: bytes) -> None:
    frames = [serial_frames.encode(m) for m in msgs]
    hit = which % len(frames)
    pos = (which // len(frames)) % len(frames[hit])
    bad = bytearray(frames[hit])
    bad[pos] ^= 1 << bit
    frames[hit] = bytes(bad)
    # Bytes with start bytes in them, then a truncated frame, before the good ones.
    stream = junk + frames[0][:7] + b"".join(frames)
    dec = serial_frames.SerialDecoder()
    out = dec.feed(stream)
    assert out == msgs[:hit] + msgs[hit + 1:]
    if pos > 0:  # a flipped start byte just makes the frame garbage; anything else is a rejected frame
        assert dec.stats.bad_frames >= 1


def test_out_of_range_fields_are_refused_with_the_field_name() -> None:
    with pytest.raises(FrameError, match="field seq"):
        SwitchEvent(Switch.INNER_KNEE, True, 0, 70000)
    with pytest.raises(FrameError, match="field t_us"):
        ClutchAck(1, ClutchCommand(True, True), -1)
    body = bytes([0x01, 6, 0, 0, 9, 1, 0, 0, 0, 0])  # switch 9 does not exist
    dec = serial_frames.SerialDecoder()
    assert dec.feed(bytes([0xA5]) + body + struct.pack("<H", crc16_bitwise(body))) == []
    assert dec.stats.bad_payload == 1 and "switch" in dec.last_error
    cdec = can_frames.CanDecoder()
    assert cdec.decode(0x100, bytes(7)) is None and cdec.stats.bad_length == 1
    assert cdec.decode(0x100, bytes([0, 3, 0, 0, 0, 0, 0, 0])) is None and "state" in cdec.last_error
    with pytest.raises(FrameError, match="base_id"):
        can_frames.CanDecoder(0x105)


def test_random_byte_soup_decodes_mostly_nothing() -> None:
    rng = random.Random(1)
    dec = serial_frames.SerialDecoder()
    out = dec.feed(bytes(rng.getrandbits(8) for _ in range(200_000)))
    # A forged frame needs A5, a matching type/length pair and a 16-bit CRC match: about
    # 200000 * (1/256) * (5/65536) * 2**-16 ~ 1e-6 expected.
    assert out == [] and dec.stats.bad_header > 0
