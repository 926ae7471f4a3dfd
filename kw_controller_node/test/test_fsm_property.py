"""Property tests: the stance pair's clutch is never released while it carries the robot.

The reference is an independent model of the walker's contacts, not the machine's own logic: the
pair that carries the robot is the pair whose foot landed last (a physical foot closing; bounces
and replayed frames are not landings). Hypothesis drives random mixes of the normal gait,
out-of-order closings, openings, bounce bursts, board clock restarts, the link faults (doubts, a
lost link and its return) and operator requests, with any timing (several switches at the same
microsecond included).
"""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from kw_contract.joints import LegPair
from kw_controller_node.fsm import DOUBTS, ClutchFsm, FsmState, Outcome
from kw_controller_node.signals import Switch

DEBOUNCE_US = 5000

step_kind = st.sampled_from(["gait", "gait", "gait", "gait", "close", "open", "arm", "disarm", "reset", "restart",
                             "doubt", "link_lost", "link_up"])
steps = st.lists(
    st.tuples(step_kind, st.sampled_from(list(Switch)), st.integers(0, 400_000),
              st.lists(st.integers(0, DEBOUNCE_US - 1), max_size=4), st.sampled_from(sorted(DOUBTS))),
    max_size=80)


@settings(max_examples=300, deadline=None)
@given(steps=steps, carrier0=st.sampled_from(list(LegPair)), knee_straight0=st.booleans(), armed=st.booleans())
def test_carrier_clutch_is_never_released(steps: list, carrier0: LegPair, knee_straight0: bool,
                                          armed: bool) -> None:
    carrier = carrier0
    swing = carrier.other()
    fsm = ClutchFsm(debounce_us=DEBOUNCE_US)
    if armed:
        fsm.arm()  # arming blind, whatever the walker does: nothing may be released before a landing
    # Gait model in the test: the swing pair's knee straightens, then its foot lands.
    knee_straight = knee_straight0
    t = 1_000_000

    def check() -> None:
        assert fsm.command.engaged(carrier), (fsm.state, carrier)

    check()
    for kind, switch, gap, bounce_offsets, doubt in steps:
        t += gap
        if kind == "arm":
            if fsm.state is FsmState.DISARMED:
                fsm.arm()
        elif kind == "doubt":
            fsm.doubt(doubt)
        elif kind == "link_lost":
            fsm.link_lost()
        elif kind == "link_up":
            fsm.link_up()
        elif kind == "disarm":
            fsm.disarm()
        elif kind == "reset":
            fsm.reset()
        elif kind == "restart":
            t = gap  # the board's clock restarts; the next closing is real
            continue
        elif kind == "open":
            fsm.on_switch(switch, False, t)
        else:
            if kind == "gait":
                switch = Switch.foot(swing) if knee_straight else Switch.knee(swing)
            fsm.on_switch(switch, True, t)
            if not switch.is_knee:  # a physical landing: this pair carries the robot now
                carrier = switch.pair
                swing, knee_straight = carrier.other(), False
            elif switch.pair is swing:
                knee_straight = True
            check()
            for offset in sorted(bounce_offsets):  # contact bounce after the edge, inside the window
                fsm.on_switch(switch, False, t + offset)
                check()
                fsm.on_switch(switch, True, t + offset)
            if bounce_offsets:
                t += max(bounce_offsets)
        check()


@settings(max_examples=200, deadline=None)
@given(n_events=st.integers(1, 40), gaps=st.lists(st.integers(DEBOUNCE_US, 300_000), min_size=40, max_size=40),
       bounces=st.lists(st.lists(st.integers(1, DEBOUNCE_US - 1), max_size=3), min_size=40, max_size=40))
def test_bounces_change_nothing_in_a_clean_gait(n_events: int, gaps: list, bounces: list) -> None:
    """The clean gait with bounce bursts gives the same commands as without, and no fault."""
    clean, bouncy = ClutchFsm(debounce_us=DEBOUNCE_US), ClutchFsm(debounce_us=DEBOUNCE_US)
    for fsm in (clean, bouncy):  # armed, and synchronised by an outer landing: the inner pair swings
        fsm.arm()
        assert fsm.on_switch(Switch.OUTER_FOOT, True, 0).state is FsmState.WAIT_INNER_KNEE
    cycle = [Switch.INNER_KNEE, Switch.INNER_FOOT, Switch.OUTER_KNEE, Switch.OUTER_FOOT]
    t = DEBOUNCE_US
    for i in range(n_events):
        t += gaps[i] + DEBOUNCE_US
        sw = cycle[i % 4]
        a = clean.on_switch(sw, True, t)
        b = bouncy.on_switch(sw, True, t)
        for off in sorted(bounces[i]):
            assert bouncy.on_switch(sw, False, t + off).command is None
            assert bouncy.on_switch(sw, True, t + off).outcome is Outcome.BOUNCE
        assert a == b and a.outcome is Outcome.ACCEPTED
        assert clean.command == bouncy.command
    assert bouncy.counters.faults == 0 and bouncy.counters.accepted == n_events
    assert bouncy.counters.bounces == sum(len(b) for b in bounces[:n_events])
