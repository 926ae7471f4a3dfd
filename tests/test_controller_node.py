"""kw_controller_node in its own process, with kw_board_emulator in another (serial over a pty pair,
CAN over python-can udp_multicast) or on its own (board sim), over DDS on loopback.

The reference for the clutch sequence is the thesis's rule (section 4.1.3), written out here
independently of the state machine: at a kneestrike the pair that struck is locked, at a
heelstrike the other pair is released.
"""
from __future__ import annotations

import pytest

from harness import (
    INNER_FOOT, INNER_KNEE, OUTER_FOOT, SAFE, START_CLUTCHES, STRIDE, TIMEOUT, Watch, crash,
    enable_loopback_multicast, private_netns_reason, start_controller, start_emulator, status_values, thesis_clutches,
    wait_until)
from kw_msgs.msg import ControllerState


@pytest.mark.parametrize("wire", ["serial", "can"])
def test_stride_through_the_board(wire, processes, ros_client, tmp_path) -> None:
    """A stride of switch events through the emulated board: the thesis's clutch sequence, the counters,
    a bent-knee landing, reset and arm; SIGINT exits 0 for both."""
    if wire == "can":
        reason = private_netns_reason()
        if reason:
            pytest.skip(reason)
        enable_loopback_multicast()
    watch = Watch(ros_client)
    emulator, reach = start_emulator(processes, "emulator", wire, tmp_path)
    controller = start_controller(processes, *reach)
    watch.until(lambda: watch.state is not None and watch.state.link_up, "the controller's link up")
    # Disarmed at start: both clutches engaged, whatever the board reports.
    watch.wait_clutches(SAFE, "disarmed at start")
    assert not watch.state.armed and watch.state.board == wire and watch.state.fsm_state == ControllerState.DISARMED
    watch.arm_and_sync()

    seen = watch.stride(STRIDE)
    assert seen == [(True, True), (True, False), (True, True), (False, True)]
    watch.until(lambda: watch.state.steps == 2, "two steps counted")
    watch.until(lambda: sum(c.trigger_board_time_us > 0 for c in watch.commands) == 5, "five caused commands")
    s = watch.state
    assert (s.fsm_state, s.switch_events, s.faults, s.falls, s.bad_frames) == (INNER_KNEE, 4, 0, 0, 0)
    # A frame the board sent before the connection's first heartbeat reached the host is refused
    # (NOT_SYNCED), as the rules say, when the host opens a port the board already talks on: no
    # other rule may have refused anything. Diagnostics (1 Hz) name the rule of every refusal.
    def by_rule() -> dict[str, int]:
        st = watch.status("board link")
        values = {} if st is None else status_values(st)
        return {k: int(v) for k, v in values.items() if k.startswith("rejected_") and v != "0"}

    watch.until(lambda: sum(by_rule().values()) >= s.frames_rejected, "diagnostics naming every refused frame")
    others = {k: n for k, n in by_rule().items() if k != "rejected_not_synced"}
    assert not others and s.events_lost == 0, (others, s.events_lost)
    assert tuple(s.clutch_engaged) == START_CLUTCHES and s.last_fault == ""
    assert 0 < s.last_latency < 1.0

    # Every command the board applied was published by the controller, same sequence number and state.
    caused = [c for c in watch.commands if c.trigger_board_time_us > 0][1:]  # after the synchronising one
    assert [tuple(bool(x) for x in c.engage) for c in caused] == thesis_clutches(STRIDE)
    by_seq = {c.sequence: tuple(bool(x) for x in c.engage) for c in watch.commands}
    applied = [cs for cs in watch.clutch_states if cs.command_sequence in by_seq]
    assert [by_seq[cs.command_sequence] for cs in applied[-4:]] == [tuple(bool(x) for x in cs.engaged) for cs in applied[-4:]]
    trigger_times = [c.trigger_board_time_us for c in caused]
    assert trigger_times == sorted(trigger_times)
    # Board sequence numbers of the four switch events, consecutive.
    assert [c.trigger_sequence - caused[0].trigger_sequence for c in caused] == [0, 1, 2, 3]

    # The inner foot lands while the machine waits for the inner knee: a bent-knee landing.
    watch.switch(INNER_FOOT)
    watch.until(lambda: watch.state.falls == 1, "a fall counted")
    assert watch.state.fsm_state == ControllerState.FALLEN and "BENT_KNEE_LANDING" in watch.state.last_fault
    watch.wait_clutches(SAFE, "after the fall")
    assert not watch.call("arm").success  # latched until reset
    assert watch.call("reset").success
    watch.until(lambda: not watch.state.armed and watch.state.faults == 0, "reset: disarmed, counters cleared")
    watch.arm_and_sync()

    # Latencies: the two synchronising landings, the stride and the fall.
    watch.until(lambda: watch.status("latency") is not None and status_values(watch.status("latency"))["count"] == "7",
                "diagnostics with seven latencies")
    lat = status_values(watch.status("latency"))
    assert 0 < float(lat["median_s"]) <= float(lat["p99_s"]) < 1.0
    assert status_values(watch.status("board link"))["link_up"] == "True"
    controller.stop_and_check()
    emulator.stop_and_check()


def test_sim_board(processes, ros_client) -> None:
    """Board sim: the controller subscribes the switches and publishes the clutch state itself;
    board times and sequence numbers reach the commands unchanged; a bounce is filtered."""
    watch = Watch(ros_client)
    controller = start_controller(processes, "-p", "board:=sim", "-p", "debounce:=0.01")
    watch.wait_clutches(SAFE, "disarmed at start (transient local clutch state)")
    watch.until(lambda: watch.state is not None and watch.state.link_up, "link up (a switch publisher exists)")
    watch.arm_and_sync()
    seen = watch.stride(STRIDE)
    assert seen == thesis_clutches(STRIDE)
    watch.until(lambda: sum(c.trigger_board_time_us > 0 for c in watch.commands) == 5, "five caused commands")
    caused = [c for c in watch.commands if c.trigger_board_time_us > 0]
    assert [c.trigger_board_time_us for c in caused] == [1_000_000 + i * 250_000 for i in range(1, 6)]
    assert [c.trigger_sequence for c in caused] == [1, 2, 3, 4, 5]
    # The inner knee closes, then bounces 2 ms (board time) later: inside the 10 ms window.
    t = 1_000_000 + 6 * 250_000
    watch.switch(INNER_KNEE, True, t)
    watch.wait_clutches(SAFE, "after the inner kneestrike")
    watch.switch(INNER_KNEE, False, t + 1000)
    watch.switch(INNER_KNEE, True, t + 2000)
    watch.until(lambda: watch.state.bounces_filtered == 1, "the bounce counted")
    s = watch.state
    assert (s.board, s.switch_events, s.faults, s.steps, s.fsm_state) == ("sim", 5, 0, 2, INNER_FOOT)
    controller.stop_and_check()


def test_bad_parameters_refused(processes, ros_client) -> None:
    """Bad values are refused with the reason and the node keeps publishing; a good one is applied;
    a bad start-up value stops the node with exit code 2, naming the parameter."""
    watch = Watch(ros_client)
    controller = start_controller(processes, "-p", "board:=sim")
    watch.until(lambda: watch.state is not None, "the first state")
    for name, value, words in (("debounce", -1.0, "debounce"), ("board", "usb", "board"),
                               ("heartbeat_timeout", 0.0, "heartbeat_timeout"), ("debounce", "fast", "debounce")):
        result = watch.set_parameter(name, value)
        assert not result.successful, (name, value)
        assert words in result.reason or "read-only" in result.reason or "type" in result.reason.lower(), result.reason
    assert watch.set_parameter("debounce", 0.02).successful
    n = len(watch.states)
    ros_client.spin_for(1.0)
    assert len(watch.states) - n >= 4, "the node stopped publishing its state at 10 Hz"
    assert controller.running()
    controller.stop_and_check()

    bad = processes.start("bad", "kw_controller_node", "--ros-args", "-p", "board:=usb")
    bad.process.wait(TIMEOUT)
    assert bad.process.returncode == 2
    assert "board" in bad.log() and "usb" in bad.log()


def test_link_lost_and_recovered(crashed_files, processes, ros_client, tmp_path) -> None:
    """The emulator is killed: the controller reports the link down, holds the safe state and says so
    in /diagnostics; a new emulator on the same port link brings the link back, the machine syncs
    again at the next heel strike, and the walk goes on."""
    watch = Watch(ros_client)
    emulator, reach = start_emulator(processes, "emulator", "serial", tmp_path)
    controller = start_controller(processes, *reach)
    watch.until(lambda: watch.state is not None and watch.state.link_up, "the link up")
    watch.arm_and_sync()

    crashed_files.update(crash(emulator.process.pid))
    watch.until(lambda: not watch.state.link_up, "the link reported down")
    s = watch.state
    assert s.fsm_state == ControllerState.LINK_LOST and tuple(s.clutch_engaged) == SAFE
    assert "LINK_LOST" in s.last_fault
    assert s.faults == 1 and s.falls == 0
    watch.until(lambda: watch.status("board link") is not None
                and status_values(watch.status("board link"))["link_up"] == "False", "diagnostics: link down")
    assert watch.status("board link").level == b"\x02"  # ERROR
    assert watch.status("state machine").level == b"\x02"
    assert controller.running()

    n_states = len(watch.clutch_states)
    emulator2, _ = start_emulator(processes, "emulator2", "serial", tmp_path)
    watch.until(lambda: watch.state.link_up, "the link back up with the new emulator")
    watch.until(lambda: len(watch.clutch_states) > n_states and watch.clutches() == SAFE, "the new board in the safe state")
    watch.until(lambda: watch.state.fsm_state == ControllerState.SYNCING, "armed, syncing after the link came back")
    watch.switch(OUTER_FOOT)
    watch.wait_clutches(START_CLUTCHES, "synchronised by a landing")

    # A burst of corrupted frames from the board: counted, the node goes on.
    assert watch.set_parameter("corruption", 0.5, node="kw_board_emulator").successful
    watch.until(lambda: watch.state.bad_frames >= 5, "bad frames counted by the controller")
    assert watch.set_parameter("corruption", 0.0, node="kw_board_emulator").successful
    ros_client.spin_for(1.0)  # the last frames of the burst judged, the state settled
    watch.until(lambda: watch.state.link_up, "the link up after the burst")
    if watch.state.fsm_state != INNER_KNEE:  # the burst may have lost events or the link: both engaged, syncing
        assert watch.state.fsm_state in (ControllerState.SYNCING, ControllerState.LINK_LOST), watch.state
        assert watch.clutches() == SAFE
        watch.until(lambda: watch.state.fsm_state == ControllerState.SYNCING, "syncing after the burst")
        watch.switch(OUTER_FOOT)
        watch.wait_clutches(START_CLUTCHES, "synchronised after the burst")
    assert watch.stride(STRIDE[:2]) == thesis_clutches(STRIDE[:2])
    assert controller.running()
    controller.stop_and_check()
    emulator2.stop_and_check()


@pytest.mark.parametrize("wire, params, words", [
    ("serial", ["-p", "board:=serial", "-p", "serial_port:=/nonexistent/ttyKW9"], "serial_port '/nonexistent/ttyKW9'"),
    ("serial", ["-p", "board:=serial", "-p", "serial_port:=/dev/null"], "serial_port '/dev/null'"),
    ("can", ["-p", "board:=can", "-p", "can_interface:=no_such_interface"], "can_interface 'no_such_interface'"),
    ("can", ["-p", "board:=can", "-p", "can_interface:=udp_multicast", "-p", "can_channel:=300.1.2.3"],
     "can_channel '300.1.2.3'"),
])
def test_an_unusable_wire_is_loud(wire, params, words, processes, ros_client) -> None:
    """A wire that cannot be opened: on the console at once and again, naming the parameter; NOT READY in
    /diagnostics; the node keeps trying. With exit_on_wire_error it exits 2 with the same words."""
    watch = Watch(ros_client)
    controller = start_controller(processes, *params)
    wait_until(lambda: words in controller.log() and "NOT READY" in controller.log(), TIMEOUT, "the console line")
    first = controller.log().count("NOT READY")
    watch.until(lambda: watch.status("board link") is not None, "diagnostics")
    link = watch.status("board link")
    assert link.level == b"\x02" and link.message.startswith("NOT READY") and words in link.message
    assert not watch.state.link_up and not watch.state.armed
    assert not watch.call("arm").success  # nothing to arm without a board
    wait_until(lambda: controller.log().count("NOT READY") > first, TIMEOUT, "the console line repeated")
    controller.stop_and_check()

    strict = processes.start("strict", "kw_controller_node", "--ros-args", *params, "-p", "exit_on_wire_error:=true")
    strict.process.wait(TIMEOUT)
    assert strict.process.returncode == 2, strict.log()
    assert words in strict.log() and "refused to start" in strict.log()
