"""Unit tests of the four-state clutch machine against the thesis's cycle (section 4.1.3)."""
from __future__ import annotations

import pytest

from kw_sim_node.joints import LegPair
from kw_controller_node.fsm import ClutchFsm, FaultKind, FsmError, FsmState, Outcome
from kw_controller_node.signals import SAFE_CLUTCHES, ClutchCommand, Switch

IK, IF, OK, OF = Switch.INNER_KNEE, Switch.INNER_FOOT, Switch.OUTER_KNEE, Switch.OUTER_FOOT
BOTH = ClutchCommand(True, True)


def test_switch_values_are_stable() -> None:
    assert [int(s) for s in (IK, IF, OK, OF)] == [0, 1, 2, 3]
    assert IK.pair is LegPair.INNER and OF.pair is LegPair.OUTER
    assert IK.is_knee and not IF.is_knee


def test_one_stride_follows_the_thesis_cycle() -> None:
    fsm = ClutchFsm(FsmState.WAIT_INNER_KNEE, debounce_us=5000, armed=True)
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
    assert fsm.counters.faults == 0 and fsm.counters.events == 24


@pytest.mark.parametrize("start", [FsmState.WAIT_INNER_KNEE, FsmState.WAIT_INNER_HEEL,
                                   FsmState.WAIT_OUTER_KNEE, FsmState.WAIT_OUTER_HEEL])
def test_start_state_is_a_parameter(start: FsmState) -> None:
    fsm = ClutchFsm(start, armed=True)
    assert fsm.state is start
    r = fsm.on_switch(start.awaited_switch, True, 1000)
    assert r.outcome is Outcome.ACCEPTED and r.state is FsmState((start.value + 1) % 4)


def test_bounce_is_filtered_by_board_time() -> None:
    fsm = ClutchFsm(FsmState.WAIT_INNER_KNEE, debounce_us=5000, armed=True)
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
    fsm = ClutchFsm(FsmState.WAIT_OUTER_KNEE, armed=True)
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
    assert fsm.arm(FsmState.WAIT_INNER_KNEE).command == ClutchCommand(False, True)


def test_other_faults_keep_the_state() -> None:
    fsm = ClutchFsm(FsmState.WAIT_INNER_HEEL, armed=True)
    for i, (switch, kind) in enumerate([(OK, FaultKind.UNEXPECTED_KNEE), (IK, FaultKind.UNEXPECTED_KNEE),
                                        (OF, FaultKind.UNEXPECTED_FOOT)]):
        r = fsm.on_switch(switch, True, 1_000_000 * (i + 1))
        assert r.fault is kind and r.state is FsmState.WAIT_INNER_HEEL and r.command is None
    assert fsm.counters.faults_by_kind[FaultKind.UNEXPECTED_KNEE] == 2
    assert fsm.counters.faults_by_kind[FaultKind.UNEXPECTED_FOOT] == 1


def test_clock_going_backwards_is_counted_and_the_event_kept() -> None:
    fsm = ClutchFsm(FsmState.WAIT_INNER_KNEE, debounce_us=5000, armed=True)
    fsm.on_switch(IK, True, 50_000)
    fsm.on_switch(IK, False, 60_000)
    # The board restarted: its clock begins again near 0. The debounce memory is cleared, so the
    # inner heel strike at t = 1000 us counts.
    r = fsm.on_switch(IF, True, 1_000)
    assert r.outcome is Outcome.ACCEPTED and fsm.state is FsmState.WAIT_OUTER_KNEE
    assert fsm.counters.faults_by_kind[FaultKind.CLOCK_BACKWARDS] == 1


def test_free_foot_landing_is_never_debounced() -> None:
    fsm = ClutchFsm(FsmState.WAIT_INNER_HEEL, debounce_us=5000, armed=True)
    assert fsm.on_switch(IF, True, 100_000).outcome is Outcome.ACCEPTED
    assert fsm.on_switch(OK, True, 101_000).outcome is Outcome.ACCEPTED
    assert fsm.on_switch(OF, True, 102_000).outcome is Outcome.ACCEPTED
    assert fsm.command == ClutchCommand(False, True)  # inner swings free
    # Inner foot again 3 ms after its last accepted closing: inside the window, but the inner knee
    # is free, so this is a bent-knee landing, not a bounce.
    r = fsm.on_switch(IF, True, 103_000)
    assert r.fault is FaultKind.BENT_KNEE_LANDING and r.command == SAFE_CLUTCHES


def test_disarmed_ignores_and_holds_safe_state() -> None:
    fsm = ClutchFsm(FsmState.WAIT_INNER_KNEE)
    assert fsm.state is FsmState.DISARMED and fsm.command == SAFE_CLUTCHES
    assert fsm.on_switch(IK, True, 0).outcome is Outcome.IGNORED
    r = fsm.arm()
    assert r.command == ClutchCommand(False, True)
    r = fsm.disarm()
    assert r.state is FsmState.DISARMED and r.command == SAFE_CLUTCHES


def test_link_lost_latches_safe_state() -> None:
    fsm = ClutchFsm(FsmState.WAIT_OUTER_KNEE, armed=True)
    r = fsm.link_lost()
    assert r.state is FsmState.LINK_LOST and r.command == SAFE_CLUTCHES
    assert r.fault is FaultKind.LINK_LOST and fsm.counters.faults == 1


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(FsmError, match="start_state"):
        ClutchFsm(FsmState.FALLEN)
    with pytest.raises(FsmError, match="debounce_us"):
        ClutchFsm(debounce_us=-1)
