"""The sim node's messages built from the model's own samples and events, without a ROS context."""
from __future__ import annotations

import pytest
from builtin_interfaces.msg import Time
from kw_msgs.msg import GaitEvent, SwitchEvent, WalkerState as WalkerStateMsg

from kw_sim_node import messages
from kw_sim_node.pacing import PublishGrid, SamplePoint, timeline
from kw_walker import Event, EventType, LegPair, Phase, SimConfig, energies, preset, walker_at_fixed_point


@pytest.fixture(scope="module")
def walk() -> tuple:
    """Two steps from the fixed point (outer pair standing first, as the node starts): walker, events, samples."""
    walker = walker_at_fixed_point(preset("default"), SimConfig(), stance=LegPair.OUTER)
    events = walker.advance(1.3)
    samples = [i for i in timeline(walker, PublishGrid(200.0, 0.0).take(0.0, walker.time), events)
               if isinstance(i, SamplePoint)]
    return walker, events, samples


def test_stamps_are_the_simulation_time_to_the_nanosecond_and_the_board_clock_in_microseconds() -> None:
    assert messages.stamp(12.3456789015) == Time(sec=12, nanosec=345678902)
    assert messages.stamp(0.999999999999) == Time(sec=1, nanosec=0)
    assert messages.board_time_us(1.2345675) == 1234568
    assert messages.board_time_us(0.0) == 0


def test_joint_states_follow_the_robot_conventions(walk) -> None:
    _walker, _events, samples = walk
    for s in (samples[0], samples[-1]):
        msg = messages.joint_state(s)
        q1, q2, q3 = s.q
        dq1, dq2, dq3 = s.dq
        # The stance leg is straight (hip q1, knee 0); the swing hip is its thigh, its knee thigh - shank.
        stance, swing = ((q1, 0.0), (q2, q2 - q3)), ((dq1, 0.0), (dq2, dq2 - dq3))
        by_pair = {s.stance: (stance[0], swing[0]), s.stance.other(): (stance[1], swing[1])}
        assert msg.name == ["inner_hip", "inner_knee", "outer_hip", "outer_knee"]
        assert msg.position == pytest.approx([by_pair[LegPair.INNER][0][0], by_pair[LegPair.INNER][0][1],
                                              by_pair[LegPair.OUTER][0][0], by_pair[LegPair.OUTER][0][1]])
        assert msg.velocity == pytest.approx([by_pair[LegPair.INNER][1][0], by_pair[LegPair.INNER][1][1],
                                              by_pair[LegPair.OUTER][1][0], by_pair[LegPair.OUTER][1][1]])
        assert msg.header.stamp == messages.stamp(s.t)
    assert samples[0].stance is LegPair.OUTER and samples[-1].stance is LegPair.OUTER  # two heel strikes


def test_the_walker_state_carries_the_samples_energies_against_the_model(walk) -> None:
    walker, _events, samples = walk
    for s in samples[::40]:
        msg = messages.walker_state(s)
        kinetic, potential = energies(list(s.q), list(s.dq), walker.params, 0.0)
        assert msg.kinetic_energy == pytest.approx(float(kinetic[0]), rel=1e-12)
        assert msg.total_energy == pytest.approx(msg.kinetic_energy + msg.potential_energy, rel=1e-15)
        assert list(msg.q) == list(s.q) and list(msg.dq) == list(s.dq)
        assert msg.step_index == s.step and msg.stance_pair == int(s.stance)
        assert msg.stance_foot_position == s.foot_position and msg.header.frame_id == "slope"
        assert msg.phase == {Phase.UNLOCKED: WalkerStateMsg.PHASE_UNLOCKED, Phase.LOCKED: WalkerStateMsg.PHASE_LOCKED}[s.phase]
    capped = SamplePoint(0.0, (0.1, -0.1, -0.1), (0.0,) * 3, 0.0, 0.0, LegPair.INNER, Phase.CAPPED, 0, 0.0, 0.0)
    assert messages.walker_state(capped).phase == WalkerStateMsg.PHASE_UNLOCKED  # the knee is free


def test_gait_events_name_the_swing_pair_and_keep_the_order_before_the_swap(walk) -> None:
    _walker, events, _samples = walk
    for event in events:
        msg = messages.gait_event(event)
        assert msg.leg_pair == int(event.pair.other())  # knee and heel strikes: the swing pair
        assert msg.step_index == event.step and msg.reason == "" and msg.header.stamp == messages.stamp(event.time)
        assert list(msg.q) == list(event.q_minus) and list(msg.dq_pre) == list(event.dq_minus)
        assert msg.energy_lost == event.energy_lost > 0
        if event.type is EventType.HEEL_STRIKE:
            assert msg.type == GaitEvent.HEEL_STRIKE
            # The swap the model made of the angles, (a, b, b) -> (b, a, a), undone on the rates.
            assert list(event.q_plus) == pytest.approx([event.q_minus[1], event.q_minus[0], event.q_minus[0]], abs=1e-12)
            d1, d2, d3 = event.dq_plus
            assert list(msg.dq_post) == [d2, d1, d1] and d2 == d3
        else:
            assert msg.type == GaitEvent.KNEE_STRIKE and list(msg.dq_post) == list(event.dq_plus)
    heel = next(e for e in events if e.type is EventType.HEEL_STRIKE)
    assert messages.describe_event(heel) == f"heel_strike of the inner pair at t = {heel.time:.9f} s, step 0"


def test_a_fall_names_the_stance_pair_and_its_reason() -> None:
    walker = walker_at_fixed_point(preset("default"), SimConfig(knee_mode="clutch"))
    walker.set_clutch(walker.stance, False)
    (fall,) = walker.advance(0.01)
    msg = messages.gait_event(fall)
    assert (msg.type, msg.leg_pair, msg.reason) == (GaitEvent.FALL, int(LegPair.INNER), "knee buckled")
    assert list(msg.dq_post) == list(msg.dq_pre) and msg.energy_lost == 0.0
    assert messages.switch_transitions(fall) == []
    assert messages.describe_event(fall) == "fall of the inner pair at t = 0.000000000 s, step 0: knee buckled"


def test_the_switches_tell_the_same_walk_as_the_events(walk) -> None:
    """Replayed from the set-down, the four switches always say which pair stands and which knee is locked."""
    walker, events, _samples = walk
    switch = {(LegPair.INNER, "knee"): SwitchEvent.SWITCH_INNER_KNEE, (LegPair.INNER, "foot"): SwitchEvent.SWITCH_INNER_FOOT,
              (LegPair.OUTER, "knee"): SwitchEvent.SWITCH_OUTER_KNEE, (LegPair.OUTER, "foot"): SwitchEvent.SWITCH_OUTER_FOOT}
    closed = {s: False for s in switch.values()}
    sid, state = messages.set_down_transition(LegPair.OUTER)
    closed[sid] = state
    stance = LegPair.OUTER
    for event in events:
        for sid, state in messages.switch_transitions(event):
            closed[sid] = state
        swing = stance.other()
        if event.type is EventType.KNEE_STRIKE:
            assert closed[switch[swing, "knee"]] and closed[switch[stance, "foot"]] and not closed[switch[swing, "foot"]]
        else:
            stance = swing  # the swing pair landed
            assert closed[switch[stance, "foot"]] and not closed[switch[stance.other(), "foot"]]
            assert not closed[switch[stance.other(), "knee"]]  # lifted off: its knee is free again
    assert stance is walker.stance


def test_a_switch_event_is_stamped_by_the_board_clock_and_the_node_clock() -> None:
    now = Time(sec=7, nanosec=5)
    msg = messages.switch_event(SwitchEvent.SWITCH_OUTER_FOOT, True, 1.5, 42, now)
    assert (msg.switch_id, msg.closed, msg.board_time_us, msg.sequence) == (3, True, 1_500_000, 42)
    assert msg.header.stamp == now and msg.header.frame_id == "sim_board"
    knee_cap = Event(EventType.KNEE_CAP, 0.3, LegPair.INNER, 0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.1)
    assert messages.switch_transitions(knee_cap) == [(SwitchEvent.SWITCH_OUTER_KNEE, True)]
    assert messages.gait_event(knee_cap).reason == "knee cap: the clutch was released, the knee stays free"
