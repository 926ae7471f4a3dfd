"""The sim node's messages, built from the model's samples and events: pure functions.

The kw_msgs, sensor_msgs and builtin_interfaces message classes are plain Python objects, so
nothing here needs a ROS context; the node only publishes what these return. The builders of the
per-sample messages fill a message given to them in place: the node keeps one of each (a
publish copies it out), since building a message costs more than filling one. The switch
emulation (which of the robot's four switches closes or opens at which event) is here too:
the table in docs/sim_node.md ("Events and switches").
"""
from __future__ import annotations

from typing import Optional

from builtin_interfaces.msg import Time
from kw_msgs.msg import GaitEvent, SwitchEvent, WalkerState as WalkerStateMsg
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from kw_contract import frame_msgs, frames
from kw_contract.joints import JOINT_NAMES, joint_positions, joint_velocities
from kw_sim_node.pacing import SamplePoint
from kw_walker import Event, EventType, LegPair, Phase

FRAME_ID = frames.SLOPE
"""The frame of /walker/state and /walker/events."""
BOARD_FRAME_ID = "sim_board"
"""The frame of /board/switches: the simulated board."""

_PHASE_CODES = {Phase.UNLOCKED: WalkerStateMsg.PHASE_UNLOCKED, Phase.CAPPED: WalkerStateMsg.PHASE_UNLOCKED,
                Phase.LOCKED: WalkerStateMsg.PHASE_LOCKED, Phase.FALLEN: WalkerStateMsg.PHASE_FALLEN}
_EVENT_CODES = {EventType.KNEE_STRIKE: GaitEvent.KNEE_STRIKE, EventType.KNEE_CAP: GaitEvent.KNEE_STRIKE,
                EventType.HEEL_STRIKE: GaitEvent.HEEL_STRIKE, EventType.FALL: GaitEvent.FALL,
                EventType.SCUFF: GaitEvent.SCUFF}
_KNEE_SWITCH = {LegPair.INNER: SwitchEvent.SWITCH_INNER_KNEE, LegPair.OUTER: SwitchEvent.SWITCH_OUTER_KNEE}
_FOOT_SWITCH = {LegPair.INNER: SwitchEvent.SWITCH_INNER_FOOT, LegPair.OUTER: SwitchEvent.SWITCH_OUTER_FOOT}
_SWING_EVENTS = (EventType.KNEE_STRIKE, EventType.KNEE_CAP, EventType.HEEL_STRIKE)
"""Events of the swing pair (the others, falls and scuffs, are the stance pair's)."""


def stamp(t: float, msg: Optional[Time] = None) -> Time:
    """A builtin_interfaces/Time from a simulation time in s (nanosecond resolution), into ``msg`` if given."""
    msg = Time() if msg is None else msg
    msg.sec, msg.nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
    return msg


def board_time_us(t: float) -> int:
    """The simulated board's clock at simulation time ``t``: microseconds since the start."""
    return int(round(t * 1e6))


def joint_state(sample: SamplePoint, msg: Optional[JointState] = None) -> JointState:
    """The robot's joints (kw_contract.joints) at a sample, stamped with its simulation time; into
    ``msg`` (one this function filled before) if given."""
    if msg is None:
        msg = JointState(name=list(JOINT_NAMES))
    stamp(sample.t, msg.header.stamp)
    msg.position = joint_positions(sample.q, sample.stance)
    msg.velocity = joint_velocities(sample.dq, sample.stance)
    return msg


def transforms(sample: SamplePoint, geometry: frames.Geometry, msg: Optional[TFMessage] = None) -> TFMessage:
    """``/tf`` at a sample: the walker's moving frames (kw_contract.frames) from its joints, its
    stance pair and stance foot, stamped with its simulation time; into ``msg`` if given."""
    moving = frames.moving_transforms(geometry, joint_positions(sample.q, sample.stance), sample.stance,
                                      sample.foot_position, sample.foot_height)
    return frame_msgs.tf_message(moving, stamp(sample.t), msg)


def walker_state(sample: SamplePoint, msg: Optional[WalkerStateMsg] = None) -> WalkerStateMsg:
    """The model state of a sample: angles, phase, pairs, energies, step and stance foot; into
    ``msg`` (one this function filled before) if given."""
    if msg is None:
        msg = WalkerStateMsg()
        msg.header.frame_id = FRAME_ID
    stamp(sample.t, msg.header.stamp)
    msg.phase = _PHASE_CODES[sample.phase]
    msg.stance_pair = int(sample.stance)
    msg.q[:] = sample.q
    msg.dq[:] = sample.dq
    msg.kinetic_energy = sample.kinetic
    msg.potential_energy = sample.potential
    msg.total_energy = sample.kinetic + sample.potential
    msg.step_index = sample.step
    msg.stance_foot_position = sample.foot_position
    msg.stance_foot_height = sample.foot_height
    return msg


def event_pair(event: Event) -> LegPair:
    """The pair a GaitEvent names: the swing pair at a knee or heel strike, else the stance pair."""
    return event.pair.other() if event.type in _SWING_EVENTS else event.pair


def gait_event(event: Event) -> GaitEvent:
    """The GaitEvent of a model event; rates in the order before the leg swap, as GaitEvent documents them."""
    msg = GaitEvent()
    msg.header.stamp = stamp(event.time)
    msg.header.frame_id = FRAME_ID
    msg.type = _EVENT_CODES[event.type]
    msg.leg_pair = int(event_pair(event))
    msg.step_index = event.step
    msg.q = list(event.q_minus)
    msg.dq_pre = list(event.dq_minus)
    if event.type is EventType.HEEL_STRIKE:
        # The model's post-strike rates are swapped (the new stance leg first): unswap them.
        d1, d2, _d3 = event.dq_plus
        msg.dq_post = [d2, d1, d1]
    else:
        msg.dq_post = list(event.dq_plus)
    msg.energy_lost = float(event.energy_lost)
    msg.reason = event_reason(event)
    return msg


def event_reason(event: Event) -> str:
    """Why a fall, scuff or knee cap happened, in words; empty for a knee or heel strike."""
    if event.type in (EventType.KNEE_STRIKE, EventType.HEEL_STRIKE):
        return ""
    if event.type is EventType.SCUFF:
        return "the swing foot passed below the ground"
    if event.type is EventType.KNEE_CAP:
        return "knee cap: the clutch was released, the knee stays free"
    return event.reason.value.replace("_", " ")


def describe_event(event: Event) -> str:
    """The node's log line for an event (its type, pair, exact time, step, and reason if any)."""
    reason = event_reason(event)
    return (f"{event.type.value} of the {event_pair(event).name.lower()} pair at t = {event.time:.9f} s, "
            f"step {event.step}" + (f": {reason}" if reason else ""))


def switch_transitions(event: Event) -> list[tuple[int, bool]]:
    """The switches (switch_id, closed) the robot's board reports at ``event``, in order.

    A knee strike (or a knee-cap impact) closes the swing pair's knee switch; at a heel strike
    the landing pair's foot closes, the other pair lifts off (its foot opens) and its knee is
    free again (its knee opens). Falls and scuffs move no switch.
    """
    swing = event.pair.other()
    if event.type in (EventType.KNEE_STRIKE, EventType.KNEE_CAP):
        return [(_KNEE_SWITCH[swing], True)]
    if event.type is EventType.HEEL_STRIKE:
        return [(_FOOT_SWITCH[swing], True), (_FOOT_SWITCH[event.pair], False), (_KNEE_SWITCH[event.pair], False)]
    return []


def set_down_transition(stance: LegPair) -> tuple[int, bool]:
    """The switch (switch_id, closed) that the robot set down on pair ``stance`` closes: its foot."""
    return _FOOT_SWITCH[LegPair(stance)], True


def switch_event(switch_id: int, closed: bool, t: float, sequence: int, now: Time) -> SwitchEvent:
    """A SwitchEvent at simulation time ``t`` (the board's clock), numbered ``sequence``, stamped ``now``."""
    msg = SwitchEvent(switch_id=switch_id, closed=closed, board_time_us=board_time_us(t), sequence=sequence)
    msg.header.stamp = now
    msg.header.frame_id = BOARD_FRAME_ID
    return msg
