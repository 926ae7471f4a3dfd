"""Hardware in the loop, emulated: kw_sim_node in clutch knee mode, kw_board_emulator and
kw_controller_node, each in its own process, over serial (a pty pair) and over CAN (python-can
udp_multicast). The controller keeps the walker walking; stopped, it no longer does: its board
engages both clutches once the host's heartbeat stops (the safe state), the walker becomes a
compass gait, and its straight swing leg scuffs the ground (a fall under ``scuff:=fall``).

The walker's knees are held only by the clutches here: each lock is a switch event through the
emulated board, the controller's state machine, a command back over the wire and a clutch state
into the simulation, so a walk of 20 steps is 80 round trips without a miss.
"""
from __future__ import annotations

import signal
import time
from dataclasses import dataclass

import pytest

from harness import (
    SAFE, TIMEOUT, Watch, enable_loopback_multicast, private_netns_reason, start_controller, start_emulator, status_values)

WALK_STEPS = 20
REAL_TIME_FACTOR = 1.0  # real time: a stall of the machine is a late clutch in simulation time


class Gait:
    """Counts of /walker/events: heel strikes, and falls (a scuff is one when ``scuff_is_fall``: the
    simulator runs with ``scuff:=fall``, as a real foot cannot pass through the ground)."""

    def __init__(self, client, scuff_is_fall: bool = True) -> None:
        from kw_msgs.msg import GaitEvent
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.client = client
        self.heel_strikes = 0
        self.falls: list[str] = []
        self.fall_codes = (GaitEvent.FALL, GaitEvent.SCUFF) if scuff_is_fall else (GaitEvent.FALL,)
        self.heel_code = GaitEvent.HEEL_STRIKE
        client.node.create_subscription(GaitEvent, "/walker/events", self._on_event,
                                        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def _on_event(self, msg) -> None:
        if msg.type == self.heel_code:
            self.heel_strikes += 1
        elif msg.type in self.fall_codes:
            self.falls.append(f"step {msg.step_index}: {msg.reason}")


@pytest.mark.parametrize("wire", ["serial", "can"])
def test_walk_needs_the_controller(wire, processes, ros_client, tmp_path) -> None:
    """20 steps without a fall with the controller in the loop; with the controller stopped, a fall
    within a few steps."""
    reason = private_netns_reason() if wire == "can" else ""
    if reason:
        pytest.skip(reason)
    if wire == "can":
        enable_loopback_multicast()
    gait = Gait(ros_client)
    watch = Watch(ros_client)
    emulator, reach = start_emulator(processes, "emulator", wire, tmp_path)
    controller = start_controller(processes, *reach)
    # Armed before the simulator starts: the robot set down on its stance foot is the landing the
    # controller syncs on, so the first swing is free (with both knees locked it would scuff).
    watch.until(lambda: watch.state is not None and watch.state.link_up, "the controller's link up")
    assert watch.call("arm").success
    watch.wait_clutches(SAFE, "armed: both clutches engaged until a landing")
    sim = processes.start("sim", "kw_sim_node", "--ros-args", "-p", "knee_mode:=clutch", "-p", "scuff:=fall",
                          "-p", "initial_stance:=outer", "-p", "publish_rate:=50.0", "-p", "publish_clock:=false",
                          "-p", f"real_time_factor:={REAL_TIME_FACTOR}")
    walk_time = 3 * WALK_STEPS * 0.6 / REAL_TIME_FACTOR + TIMEOUT
    try:
        ros_client.spin_until(lambda: gait.heel_strikes >= WALK_STEPS or gait.falls, walk_time,
                              f"{WALK_STEPS} heel strikes")
    except AssertionError as exc:
        raise AssertionError(f"{exc}: {gait.heel_strikes} seen\nsimulator:\n{sim.log()[-2000:]}\n"
                             f"controller:\n{controller.log()[-2000:]}\nemulator:\n{emulator.log()[-1000:]}") from None
    assert not gait.falls, f"fell after {gait.heel_strikes} steps: {gait.falls}\n{controller.log()[-2000:]}"
    walked = gait.heel_strikes

    controller.stop_and_check()
    ros_client.spin_until(lambda: bool(gait.falls), 10 * 0.6 / REAL_TIME_FACTOR + TIMEOUT,
                          "a fall with the controller stopped")
    after = gait.heel_strikes - walked
    assert after <= 5, f"{after} steps after the controller stopped before the fall"
    sim.stop_and_check()
    emulator.stop_and_check()


def stamp_ns(stamp) -> int:
    """A header stamp in ns."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@dataclass
class ArmedWalk:
    """A walk under an armed controller, serial wire, scuffs ignored (see :func:`armed_walk`)."""

    gait: Gait
    watch: Watch
    emulator: object
    controller: object
    sim: object
    reach: list


def armed_walk(processes, ros_client, tmp_path, steps: int = 4) -> ArmedWalk:
    """Emulator and controller up, the controller armed, then the simulator (clutch knees, scuffs
    ignored: a compass step while the clutches are both engaged is not a fall), ``steps`` walked."""
    gait = Gait(ros_client, scuff_is_fall=False)
    watch = Watch(ros_client)
    emulator, reach = start_emulator(processes, "emulator", "serial", tmp_path)
    controller = start_controller(processes, *reach)
    watch.until(lambda: watch.state is not None and watch.state.link_up, "the controller's link up")
    assert watch.call("arm").success
    sim = processes.start("sim", "kw_sim_node", "--ros-args", "-p", "knee_mode:=clutch", "-p", "publish_rate:=50.0",
                          "-p", "publish_clock:=false")
    ros_client.spin_until(lambda: gait.heel_strikes >= steps, 60.0, f"{steps} heel strikes")
    return ArmedWalk(gait, watch, emulator, controller, sim, reach)


def test_a_restarted_controller_releases_nothing_before_a_landing(processes, ros_client, tmp_path) -> None:
    """The controller dies mid-walk and a new one starts: it is disarmed (both clutches engaged,
    the walker goes on as a compass gait, scuffs ignored); armed, it releases no clutch before the
    next heel strike, and then walks the kneed gait again."""
    from kw_msgs.msg import SwitchEvent
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    FEET = (SwitchEvent.SWITCH_INNER_FOOT, SwitchEvent.SWITCH_OUTER_FOOT)
    walk = armed_walk(processes, ros_client, tmp_path)
    gait, watch, emulator, sim = walk.gait, walk.watch, walk.emulator, walk.sim

    walk.controller.stop_and_check()
    second = start_controller(processes, *walk.reach)
    watch.until(lambda: watch.state is not None and watch.state.link_up and not watch.state.armed,
                "the new controller up, disarmed")
    n_states, heel_before = len(watch.clutch_states), gait.heel_strikes
    ros_client.spin_until(lambda: gait.heel_strikes >= heel_before + 2, 30.0, "two compass steps, disarmed")
    disarmed = [tuple(bool(x) for x in cs.engaged) for cs in watch.clutch_states[n_states:]]
    assert all(c == SAFE for c in disarmed), disarmed
    assert watch.clutches() == SAFE

    # On one clock (the host's): foot switches as the simulator publishes them, clutch states as the
    # board applies them (both stamped so); the first landing after the arm call, and what came before.
    landings: list[int] = []
    ros_client.node.create_subscription(
        SwitchEvent, "/board/switches",
        lambda m: landings.append(stamp_ns(m.header.stamp)) if m.closed and m.switch_id in FEET else None,
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    ros_client.spin_for(1.0)  # the subscription matched
    armed_at = time.time_ns()
    assert watch.call("arm").success
    ros_client.spin_until(lambda: any(t > armed_at for t in landings), 30.0, "a landing after arming")
    ros_client.spin_for(0.5)
    landed_at = min(t for t in landings if t > armed_at)
    before_landing = [tuple(bool(x) for x in cs.engaged) for cs in watch.clutch_states
                      if armed_at <= stamp_ns(cs.header.stamp) < landed_at]
    assert all(c == SAFE for c in before_landing), f"released before a landing: {before_landing}"
    n_states = len(watch.clutch_states)
    ros_client.spin_until(lambda: watch.state.steps >= 4, 30.0, "the kneed gait again under the new controller")
    assert not gait.falls, gait.falls
    assert any(tuple(bool(x) for x in cs.engaged) != SAFE for cs in watch.clutch_states[n_states - 1:])
    second.stop_and_check()
    sim.stop_and_check()
    emulator.stop_and_check()


def test_a_stalled_controller_comes_back_safe(processes, ros_client, tmp_path) -> None:
    """The controller process is stopped mid-walk (SIGSTOP): once for 2 s at no particular moment,
    then four times for 0.8 s the moment a foot lands (0 to 2.25 ms after the simulator publishes
    it), i.e. while the controller handles that landing and may have decided a release it has not
    written yet. Each time its board engages both clutches by itself; running again, the
    controller reports its own stall (or, when the stop outlasted a serial write, a lost link that
    it makes again), holds both clutches engaged, and walks again from a fresh landing; a release
    decided before the stall and written after it is refused by the board (its landings show the
    pair has landed since). The walker never buckles a knee (scuffs ignored: the stalled walker is
    a compass gait)."""
    from kw_msgs.msg import SwitchEvent
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    walk = armed_walk(processes, ros_client, tmp_path)
    gait, watch, emulator, controller, sim = walk.gait, walk.watch, walk.emulator, walk.controller, walk.sim
    landing_stop = {"armed": False, "delay": 0.0}

    def on_switch(msg) -> None:
        if landing_stop["armed"] and msg.closed and msg.switch_id in (SwitchEvent.SWITCH_INNER_FOOT,
                                                                      SwitchEvent.SWITCH_OUTER_FOOT):
            time.sleep(landing_stop["delay"])
            controller.process.send_signal(signal.SIGSTOP)
            landing_stop["armed"] = False

    ros_client.node.create_subscription(SwitchEvent, "/board/switches", on_switch,
                                        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def faults() -> dict[str, str]:
        st = watch.status("state machine")
        return {} if st is None else status_values(st)

    def noticed() -> int:
        """The controller's own notices of being stopped: its stall, or its wire failing under it (a
        serial write that the stop outlasted times out: the link is lost and made again)."""
        f = faults()
        return int(f.get("faults_host_stall", 0)) + int(f.get("faults_link_lost", 0))

    def applied_at(t_ns: int) -> tuple[bool, ...]:
        """The clutch state the board had applied at wall time t_ns, by the stamps of its states
        (not by when they reached the test: on a loaded machine one was seen 750 ms late)."""
        states = [c for c in watch.clutch_states if stamp_ns(c.header.stamp) <= t_ns]
        return tuple(bool(x) for x in states[-1].engaged)

    for stall in range(5):
        steps_before, noticed_before = watch.state.steps, noticed()
        held_before = emulator.log().count("board held for")
        if stall == 0:
            controller.process.send_signal(signal.SIGSTOP)
        else:
            landing_stop.update(armed=True, delay=0.00075 * (stall - 1))
            ros_client.spin_until(lambda: not landing_stop["armed"], 30.0, "a landing to stop the controller at")
        try:
            ros_client.spin_for(2.0 if stall == 0 else 0.8)
        finally:
            resumed_at = time.time_ns()
            controller.process.send_signal(signal.SIGCONT)
        watch.until(lambda: noticed() > noticed_before, f"stall {stall}: the controller noticed its stall")
        # Each stop is seen by the board, unless the machine held the emulator itself meanwhile
        # (a real board never stalls; the emulator says when it did).
        seen = emulator.log().count(": safe state taken") + emulator.log().count("board held for")
        assert seen >= stall + 1, (stall, emulator.log()[-1500:])
        watch.until(lambda: watch.state.steps >= steps_before + 3, f"stall {stall}: walking again", timeout=60.0)
        assert not gait.falls, (stall, gait.falls, controller.log()[-3000:], emulator.log()[-2000:])
        # Walking again, the board has applied states since the stop: all those before it are here
        # (one publisher, reliable, in order), and the last of them is the safe state.
        assert stamp_ns(watch.clutch_states[-1].header.stamp) > resumed_at
        states = [(stamp_ns(c.header.stamp), tuple(c.engaged)) for c in watch.clutch_states[-12:]]
        held = emulator.log().count("board held for") > held_before  # the board could not see this stop
        assert applied_at(resumed_at) == SAFE or held, (
            f"stall {stall}: the board did not hold its safe state when its host resumed at {resumed_at}; "
            f"states (stamp, engaged): {states}\nemulator log:\n{emulator.log()[-1500:]}")
    controller.stop_and_check()
    sim.stop_and_check()
    emulator.stop_and_check()
