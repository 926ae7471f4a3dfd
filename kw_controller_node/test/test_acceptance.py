"""The acceptance rules of protocol version 2 (BoardSync): every rule, and the issue's cases of
stale, replayed, reordered, far-future, lost and restarted frames."""
from __future__ import annotations

import pytest

from kw_controller_node.fsm import FaultKind
from kw_controller_node.protocol.acceptance import BoardSync, Rejection, serial_delta
from kw_controller_node.protocol.messages import U32, BoardHeartbeat, ClutchAck, SwitchEvent
from kw_controller_node.signals import SAFE_CLUTCHES, Switch

MS = 1_000_000  # ns


class Board:
    """A board-side model that numbers its events and heartbeats the way the protocol says."""

    def __init__(self, boot: int = 7, t0_us: int = 0) -> None:
        self.boot, self.t_us, self.next_seq = boot, t0_us, 0

    def heartbeat(self) -> BoardHeartbeat:
        return BoardHeartbeat(self.boot, (self.t_us // 1000) & U32, self.next_seq, SAFE_CLUTCHES)

    def event(self, switch: Switch = Switch.INNER_KNEE) -> SwitchEvent:
        ev = SwitchEvent(switch, True, self.t_us & U32, self.next_seq, self.boot)
        self.next_seq = (self.next_seq + 1) & 0xFFFF
        return ev


def synced(board: Board, host_ns: int = 0) -> BoardSync:
    sync = BoardSync()
    assert sync.heartbeat(board.heartbeat(), host_ns).accepted and sync.synced
    return sync


def test_serial_delta_wraps() -> None:
    assert serial_delta(2, 0xFFFE, 16) == 4 and serial_delta(0xFFFE, 2, 16) == -4
    assert serial_delta(5, 5, 16) == 0 and serial_delta(0x8000, 0, 16) == -0x8000


def test_nothing_is_believed_before_a_heartbeat() -> None:
    board, sync = Board(), BoardSync()
    v = sync.switch(board.event(), 0)
    assert not v.accepted and v.rejected is Rejection.NOT_SYNCED and v.fault is None
    assert sync.ack(ClutchAck(0, SAFE_CLUTCHES, 0, board.boot), 0).rejected is Rejection.NOT_SYNCED


def test_events_in_order_are_accepted_on_one_timeline() -> None:
    board = Board(t0_us=5_000_000)
    sync = synced(board, 0)
    got = []
    for i in range(5):
        board.t_us += 10_000
        v = sync.switch(board.event(), (i + 1) * 10 * MS)
        assert v.accepted and v.fault is None
        got.append(v.board_us)
    assert got == [5_010_000 + 10_000 * i for i in range(5)]
    assert sync.counters.rejected_total == 0 and sync.counters.events_lost == 0


def test_timestamps_place_across_the_32_bit_wrap() -> None:
    board = Board(t0_us=U32 - 5_000)  # 71.6 min of uptime: no restart is inferred
    sync = synced(board, 0)
    board.t_us += 10_000
    v = sync.switch(board.event(), 10 * MS)
    assert v.accepted and v.board_us == U32 + 5_000 and sync.counters.restarts == 0


def test_a_replayed_heel_strike_is_a_duplicate_and_changes_nothing() -> None:
    board = Board(t0_us=1_000_000)
    sync = synced(board)
    old = board.event(Switch.OUTER_FOOT)
    assert sync.switch(old, 1 * MS).accepted
    for i in range(3):
        board.t_us += 100_000
        assert sync.switch(board.event(), (2 + i) * 100 * MS).accepted
    v = sync.switch(old, 600 * MS)
    assert not v.accepted and v.rejected is Rejection.DUPLICATE and v.fault is None
    assert sync.expected == board.next_seq


def test_a_duplicate_storm_is_a_fault() -> None:
    board = Board()
    sync = synced(board)
    ev = board.event()
    assert sync.switch(ev, 0).accepted
    faults = [sync.switch(ev, i * MS).fault for i in range(sync.storm_count)]
    assert faults[:-1] == [None] * (sync.storm_count - 1) and faults[-1] is FaultKind.DUPLICATE_STORM
    assert sync.counters.rejected[Rejection.DUPLICATE] == sync.storm_count


def test_a_far_future_sequence_number_changes_nothing() -> None:
    board = Board()
    sync = synced(board)
    forged = SwitchEvent(Switch.OUTER_FOOT, True, 0, 20_000, board.boot)
    v = sync.switch(forged, 0)
    assert v.rejected is Rejection.OUT_OF_WINDOW and v.fault is None
    for i in range(20):  # the next 20 real events are all believed
        board.t_us += 1000
        assert sync.switch(board.event(), (i + 1) * MS).accepted


def test_a_gap_is_lost_events_and_the_event_after_it_is_believed() -> None:
    board = Board()
    sync = synced(board)
    board.event()
    board.event()  # two events that never arrive
    board.t_us += 1000
    v = sync.switch(board.event(Switch.INNER_FOOT), MS)
    assert v.accepted and v.fault is FaultKind.EVENTS_LOST and "2 event" in v.detail
    assert sync.counters.events_lost == 2


def test_the_heartbeat_reports_a_lost_event_within_one_period() -> None:
    board = Board()
    sync = synced(board)
    board.event()  # lost
    board.t_us += 10_000
    v = sync.heartbeat(board.heartbeat(), 10 * MS)
    assert v.accepted and v.fault is FaultKind.EVENTS_LOST and sync.expected == board.next_seq


def test_a_heartbeat_overtaken_by_an_event_is_no_fault() -> None:
    # CAN: the heartbeat was queued (next_seq n), then event n won arbitration.
    board = Board()
    sync = synced(board)
    board.t_us += 10_000
    hb = board.heartbeat()
    assert sync.switch(board.event(), 10 * MS).accepted
    v = sync.heartbeat(hb, 11 * MS)
    assert v.accepted and v.fault is None and sync.expected == board.next_seq


def test_a_heartbeat_far_behind_the_events_is_a_mismatch() -> None:
    board = Board()
    sync = synced(board)
    for i in range(sync.reorder_slack + 1):
        assert sync.switch(board.event(), i * MS).accepted
    board.t_us += 10_000
    hb = BoardHeartbeat(board.boot, board.t_us // 1000, 0, SAFE_CLUTCHES)
    assert sync.heartbeat(hb, 10 * MS).fault is FaultKind.SEQUENCE_MISMATCH


def test_a_restart_is_stated_by_the_boot_id_whatever_the_clock_does() -> None:
    for t_after in (0, 3_000_000_000):  # the clock restarts, or it jumps forwards
        board = Board(boot=7, t0_us=2_000_000_000)
        sync = synced(board)
        assert sync.switch(board.event(), 0).accepted
        board = Board(boot=8, t0_us=t_after)
        v = sync.heartbeat(board.heartbeat(), 10 * MS)
        assert v.accepted and v.fault is FaultKind.BOARD_RESTART and "7 -> 8" in v.detail
        board.t_us += 1000
        ev = sync.switch(board.event(), 11 * MS)
        assert ev.accepted and ev.board_us == t_after + 1000 and sync.counters.restarts == 1


def test_an_event_of_another_boot_is_refused_until_its_heartbeat() -> None:
    board = Board(boot=7)
    sync = synced(board)
    new = Board(boot=8)
    v = sync.switch(new.event(), MS)
    assert v.rejected is Rejection.WRONG_BOOT and v.fault is None
    assert sync.ack(ClutchAck(0, SAFE_CLUTCHES, 0, 8), MS).rejected is Rejection.WRONG_BOOT


def test_stale_and_future_heartbeats_do_not_move_the_timeline() -> None:
    board = Board(t0_us=1_000_000)
    sync = synced(board)
    old = board.heartbeat()
    board.t_us += 10_000
    assert sync.heartbeat(board.heartbeat(), 10 * MS).accepted
    assert sync.heartbeat(old, 20 * MS).rejected is Rejection.STALE_HEARTBEAT
    future = BoardHeartbeat(board.boot, board.t_us // 1000 + 3_600_000, board.next_seq, SAFE_CLUTCHES)
    assert sync.heartbeat(future, 30 * MS).rejected is Rejection.FUTURE_HEARTBEAT
    assert sync.board_now_us(30 * MS) == 1_010_000 + 20_000


def test_event_times_older_than_the_last_or_ahead_of_the_board_are_refused() -> None:
    board = Board(t0_us=10_000_000)
    sync = synced(board)
    board.t_us += 5000
    assert sync.switch(board.event(), 5 * MS).accepted
    stale = SwitchEvent(Switch.INNER_FOOT, True, 10_000_000, sync.expected, board.boot)
    v = sync.switch(stale, 6 * MS)
    assert v.rejected is Rejection.STALE_TIME and v.fault is None
    ahead = SwitchEvent(Switch.INNER_FOOT, True, 10_000_000 + 60_000_000, sync.expected, board.boot)
    assert sync.switch(ahead, 7 * MS).rejected is Rejection.FUTURE_TIME
    # Both left their number unused: the next heartbeat reports it lost.
    board.t_us += 10_000
    board.next_seq = sync.expected + 1
    assert sync.heartbeat(board.heartbeat(), 15 * MS).fault is FaultKind.EVENTS_LOST


def test_another_protocol_version_is_refused() -> None:
    hb = BoardHeartbeat(1, 0, 0, SAFE_CLUTCHES, version=1)
    v = BoardSync().heartbeat(hb, 0)
    assert v.rejected is Rejection.VERSION and "protocol 1" in v.detail


@pytest.mark.parametrize("delays_ms", [[0, 5, 1, 4, 2, 3], [5, 0, 5, 0, 5, 0]])
def test_jitter_in_arrival_raises_nothing(delays_ms: list[int]) -> None:
    # Frames leave in order every 2 ms and arrive late by up to 5 ms, still in order (a FIFO wire).
    board = Board(t0_us=1_000_000)
    sync = synced(board, 0)
    arrival = 0
    for i, d in enumerate(delays_ms * 10):
        board.t_us += 2000
        frame = board.heartbeat() if i % 5 == 0 else board.event()
        arrival = max(arrival, (i + 1) * 2 * MS + d * MS)
        v = sync.heartbeat(frame, arrival) if isinstance(frame, BoardHeartbeat) else sync.switch(frame, arrival)
        assert v.accepted and v.fault is None, v


def test_an_event_behind_the_numbering_never_believed_is_a_mismatch() -> None:
    # A swap of neighbours: event n+1 first (n lost: a doubt), then n, whose number was passed.
    board = Board()
    sync = synced(board)
    first, second = board.event(), board.event(Switch.INNER_FOOT)
    assert sync.switch(second, MS).fault is FaultKind.EVENTS_LOST
    v = sync.switch(first, 2 * MS)
    assert v.rejected is Rejection.OUT_OF_ORDER and v.fault is FaultKind.SEQUENCE_MISMATCH


def test_a_forged_number_ahead_is_followed_by_the_board_count_and_never_believed_twice() -> None:
    board = Board(t0_us=1_000_000)
    sync = synced(board)
    board.t_us += 1000
    real = board.event(Switch.INNER_FOOT)
    forged = SwitchEvent(real.switch, True, real.t_us, real.seq + 4, real.boot)  # a valid CRC, a believable lie
    assert sync.switch(forged, MS).fault is FaultKind.EVENTS_LOST
    board.t_us += 10_000
    # The board says its next event is 1: behind, over numbers never believed: the board's count rules.
    v = sync.heartbeat(board.heartbeat(), 11 * MS)
    assert v.fault is FaultKind.SEQUENCE_MISMATCH and sync.expected == 1
    for i in range(3):
        board.t_us += 1000
        assert sync.switch(board.event(), (12 + i) * MS).accepted  # seq 1..3
    board.t_us += 1000
    assert sync.switch(board.event(), 16 * MS).rejected is Rejection.DUPLICATE  # seq 4: the lie's number
    assert sync.switch(forged, 17 * MS).rejected is Rejection.DUPLICATE


def test_a_boot_flip_back_goes_on_where_that_boot_was_left() -> None:
    # A forged heartbeat of another boot, then the real board again: its old, delayed frames stay old.
    board = Board(boot=7, t0_us=1_000_000)
    sync = synced(board, 0)
    stale_hb = board.heartbeat()
    old = board.event(Switch.OUTER_FOOT)
    assert sync.switch(old, MS).accepted
    board.t_us += 100_000
    assert sync.heartbeat(board.heartbeat(), 100 * MS).accepted
    assert sync.switch(board.event(Switch.INNER_FOOT), 100 * MS).accepted
    forged = BoardHeartbeat(99, 5, 0, SAFE_CLUTCHES)
    assert sync.heartbeat(forged, 101 * MS).fault is FaultKind.BOARD_RESTART
    # A delayed heartbeat of boot 7, older than its last believed one: no restart back to it.
    assert sync.heartbeat(stale_hb, 102 * MS).rejected is Rejection.STALE_HEARTBEAT and sync.boot == 99
    board.t_us += 10_000
    v = sync.heartbeat(board.heartbeat(), 110 * MS)  # the real board: boot 7 goes on where it was left
    assert v.accepted and v.fault is FaultKind.BOARD_RESTART and sync.boot == 7
    assert sync.switch(old, 111 * MS).rejected is Rejection.DUPLICATE
    assert sync.expected == board.next_seq


def test_board_times_map_onto_the_host_clock_through_a_stall() -> None:
    # The wire stalls 2 s; 200 heartbeats then arrive in a burst. Host time = board time - 1 s + delay.
    board = Board(t0_us=1_000_000)
    sync = synced(board, 0)
    for i in range(1, 20):
        board.t_us += 10_000
        assert sync.heartbeat(board.heartbeat(), i * 10 * MS).accepted
    burst_ns = 2200 * MS
    for i in range(200):
        board.t_us += 10_000
        assert sync.heartbeat(board.heartbeat(), burst_ns + i * 1000).accepted
    # The first frames of the burst keep their true age (about 2 s), so an old landing cannot pass
    # for fresh; a frame sent at the burst's end is fresh.
    now = burst_ns + 200_000
    assert abs((now - sync.to_host_ns(1_200_000)) / MS - 2000.2) < 1.0
    assert abs(sync.board_now_us(now) - 3_200_200) <= 1000
    fresh = SwitchEvent(Switch.OUTER_FOOT, True, 3_200_000, board.next_seq, board.boot)
    v = sync.switch(fresh, now)
    assert v.accepted and (now - sync.to_host_ns(v.board_us)) / MS < 1.0


def test_a_copy_of_the_last_heartbeat_is_no_news() -> None:
    # A bridge or replay repeating the board's last heartbeat must not keep the link alive.
    board = Board(t0_us=1_000_000)
    sync = synced(board, 0)
    hb = board.heartbeat()
    for i in range(10):
        assert sync.heartbeat(hb, (10 + i) * 10 * MS).rejected is Rejection.STALE_HEARTBEAT
    assert sync.counters.restarts == 0
    board.t_us += 110_000
    assert sync.heartbeat(board.heartbeat(), 110 * MS).accepted
