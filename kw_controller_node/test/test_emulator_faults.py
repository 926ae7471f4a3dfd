"""The emulated board's fault injection, against the host's real adapters and acceptance rules
(over a pty pair and a python-can ``virtual`` bus), and its CAN link coming back after its bus
went away.

Each fault is checked by what the host counts for it (``BoardSync`` rejections by reason, lost
events, faults raised), not by the emulator's own counters alone.
"""
from __future__ import annotations

import os
import random
import time

import pytest

from board_rig import TIMEOUT, Rig, make_rig
from kw_controller_node.boards.events import BoardFault, SwitchReceived
from kw_controller_node.emulator import BoardEmulator, FaultInjection, SerialPtyLink, forge
from kw_controller_node.fsm import FaultKind
from kw_controller_node.protocol import serial_frames
from kw_controller_node.protocol.acceptance import Rejection
from kw_controller_node.protocol.messages import BoardHeartbeat, ClutchAck, SwitchEvent
from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch


def started(kind: str, tmp_path, **adapter_kw) -> Rig:
    """A started rig with the link up."""
    r = make_rig(kind, tmp_path, reconnect_interval=0.05, **adapter_kw)
    r.emulator.start()
    r.adapter.open()
    assert r.adapter.wait_link(TIMEOUT), f"{kind}: link did not come up: {r.adapter.stats.last_error}"
    return r


@pytest.fixture(params=["serial", "can"])
def wire(request) -> str:
    """Each wire in turn."""
    return request.param


def faults_of(rig: Rig, kind: FaultKind) -> list[BoardFault]:
    """The BoardFaults of ``kind`` the adapter has raised so far (drains the queue)."""
    out = []
    while not rig.events.empty():
        ev = rig.events.get_nowait()
        if isinstance(ev, BoardFault) and ev.kind is kind:
            out.append(ev)
    return out


def play(rig: Rig, n: int, period: float = 0.003) -> int:
    """``n`` switch closings, cycling through the four switches; the board's next sequence number."""
    for k in range(n):
        last = rig.emulator.switch(Switch(k % 4), True)
        time.sleep(period)
    return (last.seq + 1) & 0xFFFF


def settle(rig: Rig, next_seq: int) -> None:
    """Wait until the host has caught up with the board's numbering (a heartbeat after the last event)."""
    assert rig.wait(lambda: rig.adapter.sync.expected == next_seq and rig.adapter.link_up), (
        rig.adapter.sync.expected, next_seq)


@pytest.mark.parametrize("fault, reasons", [
    ("duplicate", {Rejection.DUPLICATE}),
    ("replay", {Rejection.DUPLICATE}),
])
def test_repeated_events_are_rejected(wire, tmp_path, fault, reasons) -> None:
    """Duplicated and replayed switch events (CRC-valid, old numbers) are rejected as duplicates; the
    events the host believes are exactly the board's, once each and in order."""
    rig = started(wire, tmp_path)
    try:
        got: list[int] = []
        rig.adapter.listener = lambda ev: got.append(ev.event.seq) if isinstance(ev, SwitchReceived) else None
        rig.emulator.set_faults(FaultInjection(**{fault: 0.5}, seed=3))
        settle(rig, play(rig, 40))
        rejected = rig.adapter.sync_counters.rejected
        stats = rig.emulator.stats
        made = stats.frames_duplicated if fault == "duplicate" else stats.frames_replayed
        assert made > 0
        assert rejected[Rejection.DUPLICATE] > 0
        assert got == sorted(set(got)) and len(got) == 40, got
        assert rig.adapter.sync_counters.events_lost == 0
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def test_reordered_events_are_doubted(wire, tmp_path) -> None:
    """A switch event swapped with the next frame: the host reports it lost (EVENTS_LOST, a doubt)
    when the later frame shows its number was used, and rejects it when it arrives late."""
    rig = started(wire, tmp_path)
    try:
        rig.emulator.set_faults(FaultInjection(reorder=0.3, seed=5))
        next_seq = play(rig, 40)
        rig.emulator.set_faults(FaultInjection())
        settle(rig, next_seq)
        assert rig.emulator.stats.frames_reordered > 0
        assert rig.adapter.sync_counters.events_lost > 0
        assert faults_of(rig, FaultKind.EVENTS_LOST)
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def test_truncated_frames_are_bad(wire, tmp_path) -> None:
    """A frame short of its last bytes (serial: cut; CAN: a smaller DLC) is a bad frame, never a
    message; the event it carried is reported lost by the next heartbeat."""
    rig = started(wire, tmp_path)
    try:
        bad = rig.adapter.stats.bad_frames
        rig.emulator.set_faults(FaultInjection(truncate=0.3, truncate_bytes=2, seed=7))
        next_seq = play(rig, 40)
        rig.emulator.set_faults(FaultInjection())
        settle(rig, next_seq)
        assert rig.emulator.stats.frames_truncated > 0
        assert rig.adapter.stats.bad_frames > bad
        assert rig.adapter.sync_counters.events_lost > 0
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def test_forged_fields_are_caught(wire, tmp_path) -> None:
    """Frames with a forged seq, boot or time (valid CRC) are rejected or raise a doubt; no forged
    event reaches the listener with a boot the board never had."""
    rig = started(wire, tmp_path)
    try:
        boot = rig.emulator.boot
        got: list = []
        rig.adapter.listener = lambda ev: got.append(ev)
        rig.emulator.set_faults(FaultInjection(forge=0.2, seed=11))
        next_seq = play(rig, 60)
        rig.emulator.set_faults(FaultInjection())
        settle(rig, next_seq)
        assert rig.emulator.stats.frames_forged > 0
        counters = rig.adapter.sync_counters
        doubts = {ev.kind for ev in got if isinstance(ev, BoardFault)}
        assert counters.rejected_total > 0 and doubts, (counters, doubts)
        assert all(ev.event.boot == boot for ev in got if isinstance(ev, SwitchReceived))
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def test_forge_never_touches_the_switch() -> None:
    """forge changes exactly one of seq, boot, time, and never the switch or its state."""
    rng = random.Random(1)
    ev = SwitchEvent(Switch.OUTER_FOOT, True, 123_456, 77, 9)
    seen = set()
    for _ in range(200):
        f = forge(ev, rng)
        changed = {k for k in ("seq", "boot", "t_us") if getattr(f, k) != getattr(ev, k)}
        assert len(changed) == 1 and (f.switch, f.closed) == (ev.switch, ev.closed)
        seen |= changed
    assert seen == {"seq", "boot", "t_us"}
    hb = BoardHeartbeat(3, 5000, 12, SAFE_CLUTCHES)
    ack = ClutchAck(4, SAFE_CLUTCHES, 99, 3)
    for msg in (hb, ack):
        assert all(forge(msg, rng) != msg for _ in range(50))


def test_stall_loses_the_link_and_commands_still_apply(wire, tmp_path) -> None:
    """A stalled board: the host loses the link after heartbeat_timeout; a command sent meanwhile is
    applied at once (reception goes on); the frames made meanwhile arrive late and in order, and
    the link comes back."""
    rig = started(wire, tmp_path, heartbeat_timeout=0.05)
    try:
        rig.command_after_landing(ClutchCommand(inner=False, outer=True))
        assert rig.wait(lambda: rig.emulator.clutches == ClutchCommand(False, True))
        rig.events.queue.clear()
        t0 = time.monotonic()
        rig.emulator.stall(0.4)
        down = rig.next_link(False)
        assert 0.04 < (down.host_ns * 1e-9 - t0) < 0.4 + TIMEOUT
        n = len(rig.clutches)
        rig.adapter.send_clutch_command(SAFE_CLUTCHES)
        assert rig.wait(lambda: len(rig.clutches) > n, 0.3), "the command was not applied during the stall"
        assert rig.clutches[-1] == SAFE_CLUTCHES and time.monotonic() - t0 < 0.4
        rig.next_link(True)
        assert rig.adapter.sync_counters.rejected[Rejection.STALE_HEARTBEAT] == 0  # late, but in order
        assert rig.emulator.stats.stalls == 1
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def test_frames_leave_in_the_order_they_were_made_through_stalls_and_resets() -> None:
    """A wire is FIFO: through stalls (a heartbeat made as one ends must not overtake those it held,
    which the host would take for stale heartbeats, three of them for a restart) and resets (what
    was made before one never leaves after the new boot's frames), read back from the pty."""
    link = SerialPtyLink()
    reader = os.open(link.port, os.O_RDONLY | os.O_NONBLOCK)
    decoder = serial_frames.SerialDecoder()
    frames = []

    def read_all() -> None:
        while True:
            try:
                chunk = os.read(reader, 65536)
            except (BlockingIOError, OSError):  # nothing more now, or the board's end closed (EIO)
                return
            if not chunk:
                return
            frames.extend(decoder.feed(chunk))

    emulator = BoardEmulator(link, boot=10)
    emulator.start()
    try:
        for k in range(60):
            emulator.stall(0.02 + 0.0037 * (k % 7))
            emulator.switch(Switch(k % 4), True)
            time.sleep(0.01 + 0.0041 * (k % 5))  # the stall ends at varied points of the heartbeat period
            if k % 8 == 7:
                emulator.reset(clock_jump=k % 16 == 7)
            time.sleep(0.03)
            read_all()
    finally:
        read_all()
        emulator.stop()
        os.close(reader)
    assert decoder.stats.bad_frames == 0 and emulator.stats.stalls == 60
    boots = [f.boot for f in frames]
    runs = [b for i, b in enumerate(boots) if i == 0 or b != boots[i - 1]]
    assert runs == list(range(10, 10 + emulator.stats.resets + 1)), runs  # each boot's frames in one run
    for boot in runs:
        uptimes = [f.uptime_ms for f in frames if isinstance(f, BoardHeartbeat) and f.boot == boot]
        seqs = [f.seq for f in frames if isinstance(f, SwitchEvent) and f.boot == boot]
        assert uptimes == sorted(uptimes) and len(set(uptimes)) == len(uptimes), (boot, uptimes)
        assert seqs == list(range(len(seqs))), (boot, seqs)


@pytest.mark.parametrize("clock_jump", [True, False])
def test_reset_is_a_board_restart(wire, tmp_path, clock_jump) -> None:
    """A reset: the host sees BOARD_RESTART with the new boot id (old + 1), events numbered from 0,
    the board in its safe state; its clock restarts from 0 or goes on."""
    rig = started(wire, tmp_path)
    try:
        settle(rig, play(rig, 5))
        old, before_us = rig.emulator.boot, rig.emulator.uptime_us()
        rig.command_after_landing(ClutchCommand(inner=False, outer=True))
        assert rig.wait(lambda: rig.emulator.clutches == ClutchCommand(False, True))
        assert rig.emulator.reset(clock_jump=clock_jump) == (old + 1) & 0xFF
        assert rig.emulator.clutches == SAFE_CLUTCHES and rig.clutches[-1] == SAFE_CLUTCHES
        assert rig.wait(lambda: rig.adapter.sync.boot == (old + 1) & 0xFF)
        assert rig.adapter.sync_counters.restarts == 1
        ev = rig.next_event(BoardFault)
        while ev.kind is not FaultKind.BOARD_RESTART:
            ev = rig.next_event(BoardFault)
        assert f"{old} -> {(old + 1) & 0xFF}" in ev.detail
        first = rig.emulator.switch(Switch.INNER_FOOT, True)
        assert first.seq == 0
        got = rig.next_event(SwitchReceived)
        assert got.event.seq == 0 and got.event.boot == (old + 1) & 0xFF
        if clock_jump:
            assert got.event.t_us < before_us
        else:
            assert got.event.t_us >= before_us
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def test_same_seed_same_frames(tmp_path) -> None:
    """The injected faults are repeatable: the same seed and the same frames give the same bytes on
    the wire, another seed other bytes."""
    def wire_bytes(seed: int) -> bytes:
        link = SerialPtyLink()
        reader = os.open(link.port, os.O_RDONLY | os.O_NONBLOCK)
        emulator = BoardEmulator(link, boot=1, faults=FaultInjection(
            loss=0.1, corruption=0.1, forge=0.1, truncate=0.1, duplicate=0.1, replay=0.1, reorder=0.1, seed=seed))
        for k in range(200):  # not started: no heartbeats, only these frames, at fixed times
            emulator.switch(Switch(k % 4), k % 3 == 0, t_us=1000 * k)
        time.sleep(0.05)
        data = b""
        while True:
            try:
                chunk = os.read(reader, 65536)
            except BlockingIOError:
                break
            if not chunk:
                break
            data += chunk
        os.close(reader)
        link.close()
        return data

    first, again, other = wire_bytes(42), wire_bytes(42), wire_bytes(43)
    assert first == again and first != other
    assert serial_frames.SerialDecoder().feed(first)  # still mostly frames


def test_can_link_reopens_its_bus(tmp_path) -> None:
    """The bus under the emulator's CAN link is shut down: the link makes a new one, the host's
    adapter hears the board again, and switch events flow."""
    rig = started("can", tmp_path, heartbeat_timeout=0.1)
    try:
        link = rig.emulator.link
        broken = link.bus
        broken.shutdown()  # the bus goes away under the emulator
        rig.next_link(False)
        rig.next_link(True)
        assert link.bus is not None and link.bus is not broken and link.reopens >= 1
        assert "closed bus" in link.last_error, link.last_error
        rig.emulator.switch(Switch.OUTER_KNEE, True)
        got = rig.next_event(SwitchReceived)
        assert got.event.switch is Switch.OUTER_KNEE
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def test_bad_fault_values_are_refused() -> None:
    """FaultInjection names the field and the expected range."""
    for kwargs, field in (({"duplicate": 1.5}, "duplicate"), ({"replay_depth": 0}, "replay_depth"),
                          ({"truncate_bytes": 0}, "truncate_bytes"), ({"forge": -0.1}, "forge")):
        with pytest.raises(ValueError, match=field):
            FaultInjection(**kwargs)
    link = SerialPtyLink()
    try:
        with pytest.raises(ValueError, match="stall"):
            BoardEmulator(link).stall(-1.0)
    finally:
        link.close()
