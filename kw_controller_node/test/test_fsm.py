"""Unit tests of the four-state clutch machine against the thesis's cycle (section 4.1.3)."""
from __future__ import annotations

import pytest

from kw_contract.joints import LegPair
from kw_controller_node.fsm import DOUBTS, ClutchFsm, FaultKind, FsmError, FsmState, Outcome
from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch

IK, IF, OK, OF = Switch.INNER_KNEE, Switch.INNER_FOOT, Switch.OUTER_KNEE, Switch.OUTER_FOOT
BOTH = ClutchCommand(True, True)


def test_switch_values_are_stable() -> None:
    assert [int(s) for s in (IK, IF, OK, OF)] == [0, 1, 2, 3]
    assert IK.pair is LegPair.INNER and OF.pair is LegPair.OUTER
    assert IK.is_knee and not IF.is_knee


def walking(state: FsmState, debounce_us: int = 5000) -> ClutchFsm:
    """A machine armed and synchronised by the heel strike that leads to ``state``, then walked into it."""
    fsm = ClutchFsm(debounce_us=debounce_us)
    fsm.arm()
    swing = state.swing_pair
    r = fsm.on_switch(Switch.foot(swing.other()), True, 1)  # the other pair landed: it stands, ``swing`` swings
    assert r.outcome is Outcome.SYNCED and r.state is FsmState.swing_start(swing)
    if not state.value % 2 == 0:
        fsm.on_switch(Switch.knee(swing), True, 2)
    assert fsm.state is state
    return fsm


def test_one_stride_follows_the_thesis_cycle() -> None:
    fsm = walking(FsmState.WAIT_INNER_KNEE)
    # Inner swings with its clutch released, outer stands locked.
    assert fsm.command == ClutchCommand(inner=False, outer=True)
    # Written out by hand from the thesis: lock the pair that knee-struck, unlock the other pair at
    # heelstrike.
    expected = [
        (IK, FsmState.WAIT_INNER_HEEL, ClutchCommand(True, True)),
        (IF, FsmState.WAIT_OUTER_KNEE, ClutchCommand(True, False)),
        (OK, FsmState.WAIT_OUTER_HEEL, ClutchCommand(True, True)),
        (OF, FsmState.WAIT_INNER_KNEE, ClutchCommand(False, True)),
    ]
    t = 0
    for stride in range(3):
        for switch, state, command in expected:
            t += 200_000
            r = fsm.on_switch(switch, True, t)
            assert r.outcome is Outcome.ACCEPTED
            assert r.state is state and r.command == command
            r = fsm.on_switch(switch, False, t + 50_000)  # the contact opens later: no effect
            assert r.outcome is Outcome.OPENED and r.command is None
    assert fsm.counters.accepted == 12 and fsm.counters.heelstrikes == 6
    assert fsm.counters.faults == 0 and fsm.counters.events == 25  # and the syncing heel strike


def test_arming_waits_for_a_heel_strike() -> None:
    fsm = ClutchFsm()
    assert fsm.state is FsmState.DISARMED and fsm.command == SAFE_CLUTCHES and not fsm.armed
    r = fsm.arm()
    assert r.state is FsmState.SYNCING and fsm.armed and fsm.command == SAFE_CLUTCHES
    # Knees, openings: nothing says which pair stands; both stay engaged.
    for i, (switch, closed) in enumerate([(IK, True), (OK, True), (IF, False), (IK, False)]):
        r = fsm.on_switch(switch, closed, 10_000 * (i + 1))
        assert r.state is FsmState.SYNCING and r.command is None
    # The inner foot lands: inner stands, outer is released and swings.
    r = fsm.on_switch(IF, True, 100_000)
    assert r.outcome is Outcome.SYNCED and r.state is FsmState.WAIT_OUTER_KNEE
    assert r.command == ClutchCommand(inner=True, outer=False)
    assert fsm.counters.syncs == 1 and fsm.counters.heelstrikes == 0 and fsm.counters.faults == 0
    with pytest.raises(FsmError, match="WAIT_OUTER_KNEE"):
        fsm.arm()


@pytest.mark.parametrize("state", [FsmState.WAIT_INNER_KNEE, FsmState.WAIT_INNER_HEEL,
                                   FsmState.WAIT_OUTER_KNEE, FsmState.WAIT_OUTER_HEEL])
@pytest.mark.parametrize("kind", sorted(DOUBTS))
def test_a_doubt_engages_both_until_a_heel_strike(state: FsmState, kind: FaultKind) -> None:
    fsm = walking(state)
    r = fsm.doubt(kind)
    assert r.outcome is Outcome.FAULT and r.fault is kind and r.state is FsmState.SYNCING
    assert fsm.command == SAFE_CLUTCHES and fsm.counters.faults_by_kind[kind] == 1
    assert fsm.doubt(kind).state is FsmState.SYNCING  # counted again, still syncing
    assert fsm.on_switch(OF, True, 1_000_000).state is FsmState.WAIT_INNER_KNEE


def test_only_doubts_are_doubts() -> None:
    assert {k for k in FaultKind if k.doubt} == DOUBTS
    with pytest.raises(FsmError, match="BENT_KNEE_LANDING"):
        ClutchFsm().doubt(FaultKind.BENT_KNEE_LANDING)
    fsm = ClutchFsm()
    assert fsm.doubt(FaultKind.EVENTS_LOST).state is FsmState.DISARMED  # counted, nothing to do


def test_bounce_is_filtered_by_board_time() -> None:
    fsm = walking(FsmState.WAIT_INNER_KNEE)
    assert fsm.on_switch(IK, True, 1_000_000).outcome is Outcome.ACCEPTED
    assert fsm.on_switch(IK, False, 1_000_300).outcome is Outcome.OPENED
    assert fsm.on_switch(IK, True, 1_000_600).outcome is Outcome.BOUNCE
    assert fsm.on_switch(IK, True, 1_004_999).outcome is Outcome.BOUNCE  # 4999 us after the accepted edge
    r = fsm.on_switch(IK, True, 1_005_000)  # window over: a real second closing, not awaited
    assert r.outcome is Outcome.FAULT and r.fault is FaultKind.UNEXPECTED_KNEE and r.command is None
    assert fsm.counters.bounces == 2
    # A different switch inside the window is not a bounce.
    assert fsm.on_switch(IF, True, 1_005_100).outcome is Outcome.ACCEPTED


def test_bent_knee_landing_is_a_fall_with_both_clutches_engaged() -> None:
    fsm = walking(FsmState.WAIT_OUTER_KNEE)
    assert fsm.command == ClutchCommand(True, False)
    r = fsm.on_switch(OF, True, 10)
    assert r.outcome is Outcome.FAULT and r.fault is FaultKind.BENT_KNEE_LANDING and r.fell
    assert r.state is FsmState.FALLEN and r.command == SAFE_CLUTCHES
    # Latched: walking events are ignored until reset.
    assert fsm.on_switch(OK, True, 100_000).outcome is Outcome.IGNORED
    assert fsm.command == SAFE_CLUTCHES
    with pytest.raises(FsmError, match="FALLEN"):
        fsm.arm()
    assert fsm.disarm().state is FsmState.FALLEN
    fsm.reset()
    assert fsm.state is FsmState.DISARMED and fsm.counters.faults == 0
    assert fsm.arm().state is FsmState.SYNCING


def test_other_faults_keep_the_state() -> None:
    fsm = walking(FsmState.WAIT_INNER_HEEL)
    for i, (switch, kind) in enumerate([(OK, FaultKind.UNEXPECTED_KNEE), (IK, FaultKind.UNEXPECTED_KNEE),
                                        (OF, FaultKind.UNEXPECTED_FOOT)]):
        r = fsm.on_switch(switch, True, 1_000_000 * (i + 1))
        assert r.fault is kind and r.state is FsmState.WAIT_INNER_HEEL and r.command is None
    assert fsm.counters.faults_by_kind[FaultKind.UNEXPECTED_KNEE] == 2
    assert fsm.counters.faults_by_kind[FaultKind.UNEXPECTED_FOOT] == 1


def test_clock_going_backwards_is_a_doubt() -> None:
    fsm = walking(FsmState.WAIT_INNER_KNEE)
    fsm.on_switch(IK, True, 50_000)
    fsm.on_switch(IK, False, 60_000)
    # An event older than the last one: the adapters never let one through, so it is a doubt;
    # the event itself is not acted on, and the timing memory is forgotten.
    r = fsm.on_switch(IF, True, 1_000)
    assert r.fault is FaultKind.CLOCK_BACKWARDS and r.state is FsmState.SYNCING and fsm.command == SAFE_CLUTCHES
    assert fsm.on_switch(IF, True, 2_000).outcome is Outcome.SYNCED  # no debounce memory left


def test_free_foot_landing_is_never_debounced() -> None:
    fsm = walking(FsmState.WAIT_INNER_HEEL)
    assert fsm.on_switch(IF, True, 100_000).outcome is Outcome.ACCEPTED
    assert fsm.on_switch(OK, True, 101_000).outcome is Outcome.ACCEPTED
    assert fsm.on_switch(OF, True, 102_000).outcome is Outcome.ACCEPTED
    assert fsm.command == ClutchCommand(False, True)  # inner swings free
    # Inner foot again 3 ms after its last accepted closing: inside the window, but the inner knee
    # is free, so this is a bent-knee landing, not a bounce.
    r = fsm.on_switch(IF, True, 103_000)
    assert r.fault is FaultKind.BENT_KNEE_LANDING and r.command == SAFE_CLUTCHES


def test_disarmed_ignores_and_holds_safe_state() -> None:
    fsm = ClutchFsm()
    assert fsm.on_switch(IF, True, 0).outcome is Outcome.IGNORED and fsm.command == SAFE_CLUTCHES
    fsm = walking(FsmState.WAIT_OUTER_KNEE)
    r = fsm.disarm()
    assert r.state is FsmState.DISARMED and r.command == SAFE_CLUTCHES and not fsm.armed


def test_link_lost_holds_safe_state_until_the_link_and_a_heel_strike() -> None:
    fsm = walking(FsmState.WAIT_OUTER_KNEE)
    r = fsm.link_lost()
    assert r.state is FsmState.LINK_LOST and r.command == SAFE_CLUTCHES and fsm.armed
    assert r.fault is FaultKind.LINK_LOST and fsm.counters.faults == 1
    assert fsm.on_switch(OF, True, 10_000_000).outcome is Outcome.IGNORED  # no link: nothing is believed
    assert fsm.link_up().state is FsmState.SYNCING
    assert fsm.on_switch(IF, True, 20_000_000).state is FsmState.WAIT_OUTER_KNEE
    # Disarmed, a lost link is counted and nothing else.
    fsm = ClutchFsm()
    assert fsm.link_lost().state is FsmState.DISARMED and fsm.link_up().state is FsmState.DISARMED


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(FsmError, match="debounce_us"):
        ClutchFsm(debounce_us=-1)


def test_only_a_fresh_landing_ends_syncing() -> None:
    fsm = ClutchFsm(sync_max_age_us=100_000)
    fsm.arm()
    # An old landing (a stalled wire's burst): the other pair may have landed since; nothing released.
    r = fsm.on_switch(IF, True, 1_000_000, age_us=400_000)
    assert r.outcome is Outcome.IGNORED and fsm.state is FsmState.SYNCING and fsm.counters.stale_landings == 1
    r = fsm.on_switch(OF, True, 1_400_000, age_us=2_000)
    assert r.outcome is Outcome.SYNCED and r.command == ClutchCommand(inner=False, outer=True)
    with pytest.raises(FsmError, match="sync_max_age_us"):
        ClutchFsm(sync_max_age_us=0)


@pytest.mark.parametrize("state", [FsmState.WAIT_INNER_KNEE, FsmState.WAIT_INNER_HEEL,
                                   FsmState.WAIT_OUTER_KNEE, FsmState.WAIT_OUTER_HEEL])
def test_a_late_closing_while_walking_releases_nothing(state) -> None:
    """A host that stalled delivers its backlog late: the awaited closing, 2 s old, would release
    the pair that has stood since (a compass step under the board's safe state). It is a doubt."""
    fsm = walking(state)
    fsm.sync_max_age_us = 100_000
    r = fsm.on_switch(state.awaited_switch, True, 3_000_000, age_us=2_000_000)
    assert r.fault is FaultKind.LATE_EVENT and r.state is FsmState.SYNCING and fsm.command == BOTH
    # The rest of the backlog is old too: ignored; a fresh landing walks again.
    assert fsm.on_switch(Switch.foot(state.swing_pair), True, 3_500_000, age_us=1_500_000).outcome is Outcome.IGNORED
    r = fsm.on_switch(Switch.foot(state.swing_pair.other()), True, 5_000_000, age_us=1_000)
    assert r.outcome is Outcome.SYNCED and fsm.state is FsmState.swing_start(state.swing_pair)
    # Just inside the bound, a closing is acted on as ever.
    fresh = walking(state)
    fresh.sync_max_age_us = 100_000
    assert fresh.on_switch(state.awaited_switch, True, 3_000_000, age_us=100_000).outcome is Outcome.ACCEPTED
