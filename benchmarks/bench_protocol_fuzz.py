"""Fuzzing the board protocol: the decoders and acceptance rules against random and mutated input,
and the link property test's machinery for many walks.

Per wire (serial, CAN):

* ``--random`` random inputs (serial: byte strings of 1..40 bytes, half of them behind a valid
  header so that each is a CRC trial; CAN: ids near the base id or anywhere, 0..8 data bytes, any
  flags) and ``--mutated`` valid board frames mutated (bit flips, byte insertions and deletions,
  truncations, splices of two frames), each into a fresh decoder followed by a good frame;
* counted: exceptions (decoder and :class:`BoardSync`: must be 0), corrupted frames accepted by
  the decoder (a message other than the one sent) and by the acceptance rules (synchronised on the
  board's heartbeat first), and good frames lost behind a rejected one (must be 0);
* the serial rate of corrupted frames accepted per CRC trial against CRC-32's 2^-32 and the 2^-16
  of version 1's CRC-16 (about 1.5e-5 per trial).

Then ``--walks`` random walks of ``test_link_property`` (no shrinking), with sequence numbers
changed outside the acceptance window (the property: 0 violations) and, for the record, with
believable ones (the known weakness ``test_a_believable_sequence_lie_swallows_a_landing``).

Baseline in the same process: decoding the same number of good frames.

Usage: python benchmarks/bench_protocol_fuzz.py [--random 100000] [--mutated 100000] [--walks 10000] [--seed 1]
"""
from __future__ import annotations

import argparse
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from kw_controller_node.protocol import can_frames, serial_frames
from kw_controller_node.protocol.acceptance import BoardSync
from kw_controller_node.protocol.messages import (
    PAYLOAD_LEN, PROTOCOL_VERSION, U16, U32, BoardHeartbeat, ClutchAck, Kind, Message, SwitchEvent)
from kw_controller_node.signals import ClutchCommand, Switch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "kw_controller_node" / "test"))
from test_link_property import check_walks  # noqa: E402

BOOT = 7


def random_message(rng: random.Random) -> Message:
    """A random board message of boot ``BOOT``."""
    clutches = ClutchCommand(rng.random() < 0.5, rng.random() < 0.5)
    kind = rng.randrange(3)
    if kind == 0:
        return SwitchEvent(Switch(rng.randrange(4)), rng.random() < 0.5, rng.randrange(U32 + 1),
                           rng.randrange(U16 + 1), BOOT)
    if kind == 1:
        return ClutchAck(rng.randrange(U16 + 1), clutches, rng.randrange(U32 + 1), BOOT)
    return BoardHeartbeat(BOOT, rng.randrange(U32 + 1), rng.randrange(U16 + 1), clutches, rng.random() < 0.1)


def synced_board() -> BoardSync:
    """Acceptance rules synchronised on a heartbeat of boot ``BOOT`` (so frames of that boot can be believed)."""
    sync = BoardSync()
    sync.heartbeat(BoardHeartbeat(BOOT, 1000, 0, ClutchCommand(True, True)), 10**12)
    return sync


def judge(sync: BoardSync, msg: Message) -> bool:
    """Whether the acceptance rules believe ``msg`` (host time 1 s after the heartbeat)."""
    host_ns = 10**12 + 10**9
    if isinstance(msg, BoardHeartbeat):
        return sync.heartbeat(msg, host_ns).accepted
    if isinstance(msg, SwitchEvent):
        return sync.switch(msg, host_ns).accepted
    if isinstance(msg, ClutchAck):
        return sync.ack(msg, host_ns).accepted
    return False


def mutate(rng: random.Random, data: bytes, other: bytes) -> bytes:
    """``data`` changed by one of: 1-3 bit flips, a byte inserted, a byte deleted, a truncation, a splice
    with ``other`` (the head of one, the tail of the other, never ``other`` whole)."""
    b = bytearray(data)
    while True:
        how = rng.randrange(5)
        if how == 0:
            for _ in range(rng.randint(1, 3)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        elif how == 1:
            b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
        elif how == 2 and len(b) > 1:
            del b[rng.randrange(len(b))]
        elif how == 3 and len(b) > 1:
            del b[rng.randrange(1, len(b)):]
        elif how == 4:
            b = b[:rng.randrange(len(b))] + bytearray(other[rng.randrange(1, len(other)):])
        if bytes(b) != data:
            return bytes(b)
        b = bytearray(data)


@dataclass
class Tally:
    """What one fuzzing set did."""

    inputs: int = 0
    exceptions: int = 0
    trials: int = 0  # serial: candidates with a valid header (each a CRC trial)
    forged: int = 0  # decoded messages that are not what was sent
    believed: int = 0  # of those, believed by the acceptance rules
    lost_good: int = 0  # good frames not decoded behind the fuzzed input
    seconds: float = 0.0
    first_error: str = ""


def run_set(n: int, make: Callable[[random.Random], tuple[object, list[Message]]],
            feed: Callable[[object, Message], tuple[list[Message], int]], rng: random.Random) -> Tally:
    """``n`` inputs from ``make`` (input, the messages it may honestly decode to), each through ``feed``
    (a fresh decoder: the input, then a good frame; returns the messages and the CRC trials)."""
    tally = Tally(inputs=n)
    t0 = time.perf_counter()
    for _ in range(n):
        fuzz, honest = make(rng)
        good = random_message(rng)
        try:
            out, trials = feed(fuzz, good)
            tally.trials += trials
            if not out or out[-1] != good:
                tally.lost_good += 1
            sync = synced_board()
            for msg in out[:-1] if out and out[-1] == good else out:
                if msg not in honest:
                    tally.forged += 1
                    tally.believed += judge(sync, msg)
        except Exception as exc:  # the point of the benchmark: count them, go on
            tally.exceptions += 1
            tally.first_error = tally.first_error or f"{type(exc).__name__}: {exc}"
    tally.seconds = time.perf_counter() - t0
    return tally


def serial_feed(fuzz: object, good: Message) -> tuple[list[Message], int]:
    """A fresh serial decoder fed ``fuzz`` then a good frame."""
    dec = serial_frames.SerialDecoder()
    out = dec.feed(fuzz) + dec.feed(serial_frames.encode(good))  # type: ignore[arg-type]
    return out, dec.stats.bad_crc + dec.stats.bad_payload + dec.stats.frames - 1


def serial_random(rng: random.Random) -> tuple[object, list[Message]]:
    """Random bytes; half of them behind a valid header (a CRC trial each)."""
    if rng.random() < 0.5:
        return rng.randbytes(rng.randint(1, 40)), []
    kind = rng.choice([Kind.SWITCH, Kind.ACK, Kind.BOARD_HEARTBEAT])
    n = PAYLOAD_LEN[kind]
    return bytes([serial_frames.SOF, PROTOCOL_VERSION, kind, n]) + rng.randbytes(n + serial_frames.CRC_LEN), []


def serial_mutated(rng: random.Random) -> tuple[object, list[Message]]:
    """A valid frame mutated (a truncated frame may still decode to itself: that is honest)."""
    msg, other = random_message(rng), random_message(rng)
    return mutate(rng, serial_frames.encode(msg), serial_frames.encode(other)), [msg, other]


def can_feed(fuzz: object, good: Message) -> tuple[list[Message], int]:
    """A fresh CAN decoder given the fuzzed frame, then a good one."""
    dec = can_frames.CanDecoder()
    arb, data, ext, err, rtr = fuzz  # type: ignore[misc]
    out = [dec.decode(arb, data, is_extended_id=ext, is_error_frame=err, is_remote_frame=rtr),
           dec.decode(*can_frames.encode(good))]
    # Check trials: frames of ours with the right length, whose id's 18-bit check was tried.
    return [m for m in out if m is not None], dec.stats.bad_check + dec.stats.bad_payload + dec.stats.frames - 1


def can_random(rng: random.Random) -> tuple[object, list[Message]]:
    """A random frame: an id of one of our kinds (any check bits) or anywhere, 0..8 bytes, extended
    (mostly) or standard, error and remote flags now and then."""
    if rng.random() < 0.5:
        arb = (can_frames.DEFAULT_BASE_ID + rng.randrange(16)) << can_frames.CHECK_BITS | rng.randrange(
            1 << can_frames.CHECK_BITS)
    else:
        arb = rng.randrange(1 << 29)
    ext, err, rtr = rng.random() < 0.95, rng.random() < 0.05, rng.random() < 0.05
    return (arb, rng.randbytes(rng.randint(0, 8)), ext, err, rtr), []


def can_mutated(rng: random.Random) -> tuple[object, list[Message]]:
    """A valid frame with its id and data mutated as bytes: what the bus's CRC stops, but not a
    serial-to-CAN bridge, a transceiver or a driver (the id's end-to-end check must)."""
    msg, other = random_message(rng), random_message(rng)
    arb, data = can_frames.encode(msg)
    raw = mutate(rng, arb.to_bytes(4, "little") + data, can_frames.encode(other)[1])
    arb = int.from_bytes(raw[:4].ljust(4, b"\0"), "little") & 0x1FFFFFFF
    return (arb, raw[4:12], True, False, False), [msg, other]


def baseline(n: int, rng: random.Random) -> tuple[float, float]:
    """Seconds to decode ``n`` good frames: serial (one stream), CAN."""
    msgs = [random_message(rng) for _ in range(n)]
    stream = b"".join(serial_frames.encode(m) for m in msgs)
    frames = [can_frames.encode(m) for m in msgs]
    t0 = time.perf_counter()
    assert serial_frames.SerialDecoder().feed(stream) == msgs
    t1 = time.perf_counter()
    dec = can_frames.CanDecoder()
    assert [dec.decode(a, d) for a, d in frames] == msgs
    return t1 - t0, time.perf_counter() - t1


def main() -> None:
    """Run the fuzzing sets and the walks; print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=100_000, help="random inputs per wire")
    ap.add_argument("--mutated", type=int, default=100_000, help="mutated valid frames per wire")
    ap.add_argument("--walks", type=int, default=10_000, help="random walks of the link property (0: none)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)
    base_serial, base_can = baseline(max(args.random, args.mutated), rng)
    n_base = max(args.random, args.mutated)
    print(f"baseline: {n_base} good frames decoded, serial {base_serial / n_base * 1e6:.2f} us/frame, "
          f"CAN {base_can / n_base * 1e6:.2f} us/frame")
    print(f"{'set':16s} {'inputs':>8s} {'exceptions':>10s} {'CRC trials':>10s} {'forged':>7s} {'believed':>8s} "
          f"{'good lost':>9s} {'s':>7s} {'us/input':>8s} {'x base':>7s}")
    sets = [("serial random", args.random, serial_random, serial_feed, base_serial),
            ("serial mutated", args.mutated, serial_mutated, serial_feed, base_serial),
            ("CAN random", args.random, can_random, can_feed, base_can),
            ("CAN mutated", args.mutated, can_mutated, can_feed, base_can)]
    trials = forged = can_trials = can_forged = 0
    for name, n, make, feed, base in sets:
        t = run_set(n, make, feed, rng)
        per = t.seconds / max(1, n)
        print(f"{name:16s} {n:8d} {t.exceptions:10d} {t.trials:>10} {t.forged:7d} "
              f"{t.believed:8d} {t.lost_good:9d} {t.seconds:7.2f} {per * 1e6:8.2f} {per / (base / n_base):7.1f}")
        if t.first_error:
            print(f"  first exception: {t.first_error}")
        if "serial" in name:
            trials, forged = trials + t.trials, forged + t.forged
        else:
            can_trials, can_forged = can_trials + t.trials, can_forged + t.forged
    print(f"serial: {forged} corrupted frames accepted in {trials} CRC trials = {forged / max(1, trials):.2e} per "
          f"trial; CRC-32 expects {trials * 2.0 ** -32:.2e} ({2.0 ** -32:.1e} per trial), "
          f"CRC-16 would have let ~{trials * 2.0 ** -16:.1f} through ({2.0 ** -16:.1e} per trial)")
    print(f"CAN: {can_forged} corrupted frames accepted in {can_trials} check trials = "
          f"{can_forged / max(1, can_trials):.2e} per trial; the 18-bit check expects {can_trials * 2.0 ** -18:.2e} "
          f"({2.0 ** -18:.1e} per trial), on top of the bus's CRC-15 (a serial-to-CAN bridge has none)")
    if args.walks:
        for believable, label in ((False, "seq changes outside the window (the property)"),
                                  (True, "believable seq changes (a lie the rules see through only later)")):
            t0 = time.perf_counter()
            found = check_walks(args.walks, believable_seq=believable, stop_at_first=False)
            dt = time.perf_counter() - t0
            # Checked along each walk: the stance clutch, and no event believed twice (safety); at its
            # end: every frame decoded, every damage and every missing event counted (accounting).
            safety = [p for p in found if " stands (board frame " in p or " was believed again " in p]
            accounting = [p for p in found if p not in safety]
            print(f"link walks, {label}: {args.walks} walks, {len(safety)} safety violations, "
                  f"{len(accounting)} accounting mismatches, {dt:.1f} s ({dt / args.walks * 1e3:.2f} ms/walk)")
            for problem in (safety + accounting)[:2]:
                print(f"  e.g. {problem[:300]}")


if __name__ == "__main__":
    main()
