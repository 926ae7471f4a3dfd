"""Serial adapter over a real pty pair and CAN adapter over a real python-can bus, against the emulator."""
from __future__ import annotations

import os
import random
import time

import can
import pytest

from kw_controller_node.boards.events import BoardFault, SwitchReceived
from kw_controller_node.emulator import FaultInjection, SerialPtyLink
from kw_controller_node.fsm import ClutchFsm, FaultKind, FsmState
from kw_controller_node.protocol import can_frames, serial_frames
from kw_controller_node.protocol.messages import SwitchEvent
from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch

from board_rig import TIMEOUT, Rig, make_rig


def test_switch_events_and_commands_round_trip(rig: Rig) -> None:
    sent = [rig.emulator.switch(s, closed) for s in Switch for closed in (True, False)]
    got = [rig.next_event(SwitchReceived) for _ in sent]
    assert [g.event for g in got] == sent
    # The board clock mapped onto the host clock is no later than the reception.
    assert all(g.board_host_ns <= g.host_ns for g in got)
    seq = rig.adapter.send_clutch_command(ClutchCommand(False, True), cause=got[6])  # the outer foot landed
    ack = rig.next_ack(seq)
    assert ack.ack.clutches == ClutchCommand(False, True)
    assert ack.rtt_s is not None and 0 < ack.rtt_s < TIMEOUT
    assert rig.emulator.clutches == ClutchCommand(False, True)
    assert rig.clutches[-1] == ClutchCommand(False, True)
    assert 0 < rig.adapter.stats.latencies_s[-1] < TIMEOUT
    assert rig.adapter.sync_counters.events_lost == 0 and rig.adapter.stats.bad_frames == 0
    assert rig.adapter.sync_counters.rejected_total == 0 and rig.adapter.stats.faults == 0


def test_fsm_drives_the_board_through_two_strides(rig: Rig) -> None:
    # No debounce: the test strides far faster than a walker (a stride takes about a second).
    fsm = ClutchFsm(debounce_us=0)
    fsm.arm()
    rig.emulator.switch(Switch.OUTER_FOOT, True)  # the outer foot lands: the machine knows who stands
    ev = rig.next_event(SwitchReceived)
    rig.adapter.send_clutch_command(fsm.on_switch(ev.event.switch, ev.event.closed, ev.board_us).command, cause=ev)
    assert rig.wait(lambda: rig.emulator.clutches == ClutchCommand(False, True))
    # The thesis's cycle, written out: (switch, clutches after it).
    cycle = [(Switch.INNER_KNEE, ClutchCommand(True, True)), (Switch.INNER_FOOT, ClutchCommand(True, False)),
             (Switch.OUTER_KNEE, ClutchCommand(True, True)), (Switch.OUTER_FOOT, ClutchCommand(False, True))]
    for switch, expected in cycle * 2:
        rig.emulator.switch(switch, True)
        ev = rig.next_event(SwitchReceived)
        r = fsm.on_switch(ev.event.switch, ev.event.closed, ev.board_us)
        assert r.command == expected
        rig.adapter.send_clutch_command(r.command, cause=ev)
        assert rig.wait(lambda: rig.emulator.clutches == expected), (switch, rig.emulator.clutches)
    assert fsm.counters.heelstrikes == 4 and fsm.counters.faults == 0


def test_lost_and_corrupted_frames_are_counted_and_never_crash(tmp_path) -> None:
    for kind in ("serial", "can"):
        r = make_rig(kind, tmp_path, heartbeat_timeout=2.0)
        r.emulator.start()
        r.adapter.open()
        try:
            assert r.adapter.wait_link(TIMEOUT)
            r.emulator.switch(Switch.INNER_KNEE, True)  # a clean first event: the adapter's baseline seq
            r.next_event(SwitchReceived)
            r.emulator.faults = FaultInjection(loss=0.15, corruption=0.25, seed=7)
            n = 300
            for i in range(n):
                r.emulator.switch(Switch(i % 4), i % 2 == 0)
                time.sleep(0.0005)
            r.emulator.faults = FaultInjection()
            last = r.emulator.switch(Switch.INNER_KNEE, True)
            assert r.wait(lambda: r.adapter.sync.expected == (last.seq + 1) & 0xFFFF)
            st, es, sync = r.adapter.stats, r.emulator.stats, r.adapter.sync_counters
            # Every event either arrived or is counted as lost (corrupted ones fail the CRC / are error frames).
            assert st.switch_events + sync.events_lost == n + 2, (kind, st, es)
            assert es.frames_dropped > 0 and es.frames_corrupted > 0
            assert sync.events_lost > 0 and sync.rejected_total == 0
            if kind == "serial":
                assert st.bad_frames > 0
            else:
                assert r.adapter.decoder.stats.error_frames == es.frames_corrupted
            assert r.adapter.link_up
        finally:
            r.adapter.close()
            r.emulator.stop()


def test_serial_garbage_on_the_wire(tmp_path) -> None:
    r = make_rig("serial", tmp_path)
    link = r.emulator.link
    assert isinstance(link, SerialPtyLink)
    r.emulator.start()
    r.adapter.open()
    try:
        assert r.adapter.wait_link(TIMEOUT)
        rng = random.Random(3)
        for _ in range(50):
            os.write(link._master, bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 60))))
        os.write(link._master, serial_frames.encode(SwitchEvent(Switch.OUTER_FOOT, True, 1, 1))[:9])  # truncated
        good = r.emulator.switch(Switch.OUTER_FOOT, True)
        ev = r.next_event(SwitchReceived)
        assert ev.event == good
        assert r.adapter.decoder.stats.skipped_bytes > 0 and r.adapter.link_up
    finally:
        r.adapter.close()
        r.emulator.stop()


def test_can_foreign_malformed_and_error_frames_are_skipped(tmp_path) -> None:
    r = make_rig("can", tmp_path)
    r.emulator.start()
    r.adapter.open()
    try:
        assert r.adapter.wait_link(TIMEOUT)
        link = r.emulator.link
        def ours(data: bytes) -> can.Message:  # a frame with our id and a good check, and ``data``
            return can.Message(arbitration_id=0x100 << 18 | can_frames.check(0x100, data), data=data)

        link.send_raw(can.Message(arbitration_id=0x7FF, data=b"\x00" * 8, is_extended_id=False))  # foreign
        link.send_raw(ours(b"\x00" * 3))  # short
        link.send_raw(ours(b"\x10\x00" + b"\x00" * 6))  # reserved bits set
        link.send_raw(can.Message(arbitration_id=0x100 << 18, data=b"\x00" * 8))  # the check does not match
        link.send_raw(can.Message(arbitration_id=0x100, is_error_frame=True, is_extended_id=False))
        link.send_raw(can.Message(arbitration_id=0x12345, data=b"", is_extended_id=True))
        ev = r.emulator.switch(Switch.INNER_FOOT, True)
        assert r.next_event(SwitchReceived).event == ev
        d = r.adapter.decoder.stats
        assert (d.foreign, d.bad_length, d.bad_payload, d.bad_check, d.error_frames) == (2, 1, 1, 1, 1)
    finally:
        r.adapter.close()
        r.emulator.stop()


def test_serial_port_removed_and_restored(tmp_path) -> None:
    r = make_rig("serial", tmp_path, heartbeat_timeout=1.0, reconnect_interval=0.05)
    link = r.emulator.link
    r.emulator.start()
    r.adapter.open()
    try:
        assert r.adapter.wait_link(TIMEOUT)
        r.command_after_landing(ClutchCommand(False, True))
        assert r.wait(lambda: r.emulator.clutches == ClutchCommand(False, True))
        link.unplug()
        assert not os.path.exists(link.port)
        r.next_link(False)
        time.sleep(0.3)  # a few failed reopen attempts
        assert r.adapter.stats.connect_failures >= 1
        # Meanwhile the controller reacted to the loss with the safe state.
        r.adapter.send_clutch_command(SAFE_CLUTCHES)
        r.emulator.clutches = ClutchCommand(False, False)  # a fresh board after power-up knows nothing
        link.replug()
        r.next_link(True)
        assert r.adapter.stats.connects == 2
        # At link up the adapter sends the safe state (never an older command).
        assert r.wait(lambda: r.emulator.clutches == SAFE_CLUTCHES)
        ev = r.emulator.switch(Switch.OUTER_KNEE, True)
        assert r.next_event(SwitchReceived).event == ev
    finally:
        r.adapter.close()
        r.emulator.stop()


def test_missing_board_heartbeat_is_a_lost_link_and_fsm_goes_safe(rig: Rig) -> None:
    fsm = ClutchFsm()
    fsm.arm()
    rig.emulator.faults = FaultInjection(loss=1.0)  # the board goes silent; the wire stays
    down = rig.next_link(False)
    assert "no board heartbeat" in down.reason
    r = fsm.link_lost()
    assert fsm.command == SAFE_CLUTCHES and fsm.state is FsmState.LINK_LOST and r.fault is FaultKind.LINK_LOST


def test_board_goes_safe_when_the_host_stops(tmp_path) -> None:
    r = make_rig("can", tmp_path)
    r.emulator.host_timeout = 0.3
    r.emulator.start()
    r.adapter.open()
    try:
        assert r.adapter.wait_link(TIMEOUT)
        r.command_after_landing(ClutchCommand(True, False))
        assert r.wait(lambda: r.emulator.clutches == ClutchCommand(True, False))
        r.adapter.close()
        assert r.wait(lambda: r.emulator.safe_state and r.emulator.clutches == SAFE_CLUTCHES)
        assert r.emulator.stats.host_losses == 1
    finally:
        r.emulator.stop()


@pytest.mark.parametrize("kind", ["serial", "can"])
def test_a_stalled_host_sees_the_board_safe_state_and_the_clutch_mismatch(kind: str, tmp_path) -> None:
    # The host's loop stops for 0.3 s (a VM or process stall): its heartbeat stops, the board takes
    # its safe state; when the loop runs again it reports its own stall, reads the board's safe
    # state, and, since the board holds both clutches engaged, not the command, a mismatch.
    # Default timing: 50 ms on both sides.
    rig = make_rig(kind, tmp_path)
    rig.emulator.start()
    rig.adapter.open()
    try:
        _stall_and_collect_faults(rig)
    finally:
        rig.adapter.close()
        rig.emulator.stop()


def _stall_and_collect_faults(rig: Rig) -> None:
    assert rig.adapter.wait_link(TIMEOUT)
    rig.command_after_landing(ClutchCommand(False, True))
    assert rig.wait(lambda: rig.emulator.clutches == ClutchCommand(False, True))
    read = rig.adapter._read
    stalled = []

    def stall_once(timeout: float):
        if not stalled:
            stalled.append(True)
            time.sleep(0.3)
        return read(timeout)

    rig.adapter._read = stall_once
    kinds = set()
    deadline = time.monotonic() + TIMEOUT
    while not {FaultKind.HOST_STALL, FaultKind.BOARD_SAFE_STATE, FaultKind.CLUTCH_MISMATCH} <= kinds:
        kinds.add(rig.next_event(BoardFault, max(0.01, deadline - time.monotonic())).kind)
    assert rig.emulator.stats.host_losses == 1 and rig.adapter.stats.host_stalls == 1


def test_can_failed_bus_and_dead_notifier_are_rebuilt(tmp_path) -> None:
    r = make_rig("can", tmp_path, heartbeat_timeout=1.0, reconnect_interval=0.05)
    r.emulator.start()
    r.adapter.open()
    try:
        assert r.adapter.wait_link(TIMEOUT)
        r.adapter.bus.shutdown()  # the bus fails under the adapter
        assert "closed" in r.next_link(False).reason
        r.next_link(True)
        r.adapter.notifier.stop()  # the notifier dies
        assert "notifier" in r.next_link(False).reason
        r.next_link(True)
        assert r.adapter.rebuilds == 2
        ev = r.emulator.switch(Switch.INNER_KNEE, True)
        assert r.next_event(SwitchReceived).event == ev
    finally:
        r.adapter.close()
        r.emulator.stop()


def test_bad_adapter_arguments_are_refused() -> None:
    from kw_controller_node.boards.can_board import CanBoard
    from kw_controller_node.boards.serial_board import SerialBoard
    with pytest.raises(ValueError, match="port"):
        SerialBoard("", print)
    with pytest.raises(ValueError, match="heartbeat_timeout"):
        SerialBoard("/dev/null", print, heartbeat_timeout=0)
    with pytest.raises(ValueError, match="interface"):
        CanBoard("", "x", print)
    with pytest.raises(ValueError, match="loss"):
        FaultInjection(loss=1.5)
