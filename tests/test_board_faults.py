"""Faults injected on the board's wire while the walker walks: kw_sim_node (clutch knees),
kw_board_emulator and kw_controller_node, each its own process, over serial (a pty pair) and
over CAN (python-can's ``serial`` interface on a socat pty pair, as ``kw_bringup hil-can``).

One walk per wire; the faults go in one after the other, through the emulator's parameters and
services as a user would set them: loss, corruption (bad CRC), duplicate, replay, reorder,
truncate, forge (a valid CRC), jitter, a stall, a reset with and without a clock jump. Each must
show in the controller's counters under its own reason (``/controller/state``, ``/diagnostics``),
and throughout:

* **the invariant**, at every instant of the board's applied clutch state: the pair whose foot
  landed last has its clutch engaged;
* no fall with a buckled knee (a released stance clutch).

Clocks. ``/walker/events`` (GaitEvent) is stamped in simulation time, which starts at 0 and drops
the lag after a stall of the machine: it is not comparable with any host time. ``/board/clutch_state``
is stamped by the emulator with its ROS clock (system time) at the moment the board applied the
state. ``/board/switches`` carries both: ``board_time_us`` is the simulation time of the event,
``header.stamp`` the simulator's system time when it published it, right after it published the
GaitEvent. So each heel strike is placed on the host's system clock by its foot switch, and both
streams are replayed on that one clock. The order is causal: a release the controller made in
answer to a heel strike is applied after that heel strike's switch was published.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import pytest

from harness import TIMEOUT, Watch, socat_pty_pair, start_controller, start_emulator, status_values

FOOT_SWITCH = {0: 1, 1: 3}  # leg pair -> SwitchEvent.SWITCH_*_FOOT
EMULATOR = "kw_board_emulator"
KNEE_BUCKLED = "knee buckled"


@dataclass
class Streams:
    """The deep, reliable recordings the invariant is checked on (the Watch's clutch topic is depth 1)."""

    heels: list = field(default_factory=list)  # (simulation time in us, landing pair)
    falls: list = field(default_factory=list)  # reasons of GaitEvent FALLs
    scuffs: int = 0  # the swing foot through the ground: not a fall here (scuff:=ignore, as kw_bringup)
    foot_closings: dict = field(default_factory=dict)  # (switch_id, board_time_us) -> host ns
    clutches: list = field(default_factory=list)  # (host ns, (inner, outer))

    def subscribe(self, client) -> None:
        """Subscribe to /walker/events, /board/switches and /board/clutch_state."""
        from kw_msgs.msg import ClutchState, GaitEvent, SwitchEvent
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)

        def on_event(msg) -> None:
            if msg.type == GaitEvent.HEEL_STRIKE:
                self.heels.append((round(_ns(msg.header.stamp) / 1000), msg.leg_pair))
            elif msg.type == GaitEvent.FALL:
                self.falls.append(f"step {msg.step_index}: {msg.reason}")
            elif msg.type == GaitEvent.SCUFF:
                self.scuffs += 1

        def on_switch(msg) -> None:
            if msg.closed and msg.switch_id in FOOT_SWITCH.values():
                self.foot_closings[(msg.switch_id, msg.board_time_us)] = _ns(msg.header.stamp)

        client.node.create_subscription(GaitEvent, "/walker/events", on_event, deep)
        client.node.create_subscription(SwitchEvent, "/board/switches", on_switch, deep)
        client.node.create_subscription(
            ClutchState, "/board/clutch_state",
            lambda m: self.clutches.append((_ns(m.header.stamp), tuple(bool(x) for x in m.engaged))), latched)

    def heel_strikes_on_host_clock(self) -> list[tuple[int, int]]:
        """(host ns, landing pair) of every heel strike, placed by its foot switch. The simulator
        publishes the GaitEvent just before the switch: only the last heel strike may lack its
        switch (SIGINT came between the two; the board never heard of it)."""
        out = []
        for k, (t_us, pair) in enumerate(self.heels):
            switch = FOOT_SWITCH[pair]
            # stamp() and board_time_us() round the same simulation time separately: 1 us apart at most.
            host = next((self.foot_closings[key] for key in ((switch, t_us), (switch, t_us - 1), (switch, t_us + 1))
                         if key in self.foot_closings), None)
            if host is None and k == len(self.heels) - 1:
                break
            assert host is not None, f"no foot switch {switch} published for the heel strike at {t_us} us"
            out.append((host, pair))
        return out


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def invariant_violations(heels: list[tuple[int, int]], clutches: list[tuple[int, tuple[bool, bool]]],
                         initial_stance: Optional[int]) -> list[str]:
    """Replay heel strikes and applied clutch states in time order (an independent model of who
    stands): every instant at which the pair that landed last had its clutch released. With
    ``initial_stance`` None, the check starts at the first heel strike."""
    timeline = sorted([(t, "heel", pair) for t, pair in heels] + [(t, "clutch", c) for t, c in clutches],
                      key=lambda e: e[0])
    stands, engaged, bad = initial_stance, None, []
    for k, (t, kind, value) in enumerate(timeline):
        if kind == "heel":
            stands = value
        else:
            engaged = value
        if engaged is not None and stands is not None and not engaged[stands]:
            context = ", ".join(f"{(t2 - t) / 1e6:+.1f} ms {kind2} {value2}" for t2, kind2, value2 in timeline[max(0, k - 4):k + 3])
            bad.append(f"t={t} ns: pair {stands} landed last, clutches {engaged} ({kind}); around it: {context}")
    return bad


@dataclass
class Fault:
    """One fault of the sequence: how it is put in and taken out, and what must count it."""

    name: str
    start: Callable[[Watch], None]
    evidence: Callable[[dict, dict], bool]  # (board link values, state machine values) before -> now
    stop: Callable[[Watch], None] = lambda w: None


def _set(**values) -> Callable[[Watch], None]:
    def apply(watch: Watch) -> None:
        for name, value in values.items():
            result = watch.set_parameter(name, value, node=EMULATOR)
            assert result.successful, f"{name}:={value!r} refused: {result.reason}"
    return apply


def _service(name: str, **params) -> Callable[[Watch], None]:
    def call(watch: Watch) -> None:
        _set(**params)(watch)
        response = watch.client.call(watch.client.node.create_client(_trigger(), f"/{EMULATOR}/{name}"),
                                     _trigger().Request())
        assert response.success, response.message
    return call


def _trigger():
    from std_srvs.srv import Trigger
    return Trigger


def _grew(*keys: str) -> Callable[[dict, dict], bool]:
    """Evidence: one of ``keys`` (a /diagnostics value of the board link or the state machine) grew."""
    def check(before: dict, now: dict) -> bool:
        return any(int(now[k]) > int(before[k]) for k in keys)
    return check


FORGED = ("rejected_wrong_boot", "rejected_stale_time", "rejected_future_time", "rejected_duplicate",
          "rejected_stale_heartbeat", "rejected_future_heartbeat", "board_restarts", "events_lost")

FAULTS = [
    Fault("loss", _set(loss=0.3), _grew("events_lost", "faults_events_lost"), _set(loss=0.0)),
    # CAN: the bus's own CRC stops a corrupted frame (an error frame), so the host sees it lost.
    Fault("corruption", _set(corruption=0.3), _grew("bad_frames", "events_lost"), _set(corruption=0.0)),
    Fault("duplicate", _set(duplicate=0.5), _grew("rejected_duplicate"), _set(duplicate=0.0)),
    Fault("replay", _set(replay=0.5, replay_depth=4), _grew("rejected_duplicate"), _set(replay=0.0)),
    Fault("reorder", _set(reorder=0.3), _grew("rejected_duplicate", "rejected_stale_heartbeat"), _set(reorder=0.0)),
    Fault("truncate", _set(truncate=0.3, truncate_bytes=2), _grew("bad_frames"), _set(truncate=0.0)),
    Fault("forge", _set(forge=0.2), _grew(*FORGED), _set(forge=0.0)),
    # FIFO: jitter delays, never reorders, so nothing is rejected; the walk goes on.
    Fault("jitter", _set(jitter=0.02), lambda before, now: True, _set(jitter=0.0)),
    Fault("stall", _service("stall", stall_duration=0.3), _grew("link_losses", "faults_link_lost")),
    Fault("reset with clock jump", _service("reset", reset_clock_jump=True),
          _grew("board_restarts", "faults_board_restart")),
    Fault("reset, clock going on", _service("reset", reset_clock_jump=False),
          _grew("board_restarts", "faults_board_restart")),
]
NO_REORDERING = ("rejected_duplicate", "rejected_stale_heartbeat", "rejected_stale_time")


def diagnostic_values(watch: Watch) -> dict:
    """The board link's and the state machine's /diagnostics values, in one dict."""
    link, fsm = watch.status("board link"), watch.status("state machine")
    return {} if link is None or fsm is None else {**status_values(link), **status_values(fsm)}


@pytest.mark.parametrize("wire", ["serial", "can"])
def test_faults_never_release_a_stance_clutch(wire, processes, ros_client, tmp_path) -> None:
    """Every fault is counted under its reason, and the pair that landed last stays engaged throughout."""
    watch = Watch(ros_client)
    streams = Streams()
    streams.subscribe(ros_client)
    seed = ("-p", "seed:=7")
    if wire == "serial":
        emulator, reach = start_emulator(processes, "emulator", "serial", tmp_path, *seed)
    else:
        board_end, host_end = socat_pty_pair(processes, tmp_path)
        emulator = processes.start("emulator", "kw_board_emulator", "--ros-args", "-p", "link:=can",
                                   "-p", "can_interface:=serial", "-p", f"can_channel:={board_end}", *seed)
        reach = ["-p", "board:=can", "-p", "can_interface:=serial", "-p", f"can_channel:={host_end}"]
    controller = start_controller(processes, *reach)
    watch.until(lambda: watch.state is not None and watch.state.link_up, "the controller's board link up")
    assert watch.call("arm").success
    sim = processes.start("sim", "kw_sim_node", "--ros-args", "-p", "knee_mode:=clutch",
                          "-p", "initial_stance:=outer", "-p", "publish_rate:=50.0", "-p", "publish_clock:=false")

    def logs() -> str:
        return (f"\ncontroller:\n{controller.log()[-3000:]}\nemulator:\n{emulator.log()[-1500:]}\n"
                f"simulator:\n{sim.log()[-1500:]}")

    def walking_again(after_steps: int, what: str) -> None:
        """A heel strike past ``after_steps``, the controller walking (out of SYNCING)."""
        try:
            watch.until(lambda: streams.falls or (len(streams.heels) > after_steps and watch.state.fsm_state <= 3),
                        what, TIMEOUT)
        except AssertionError as exc:
            raise AssertionError(f"{exc}: state {watch.state}{logs()}") from None
        assert not streams.falls, f"fell {what}: {streams.falls}{logs()}"

    walking_again(0, "walking before the faults")
    counted = {}
    phases = []  # (host ns, fault): when each fault went in, to name the one a violation falls in
    for fault in FAULTS:
        # The baseline: a /diagnostics published after the previous fault ended (1 Hz).
        fresh = len(watch.diagnostics)
        watch.until(lambda: len(watch.diagnostics) > fresh and diagnostic_values(watch), "/diagnostics")
        stamp = len(watch.diagnostics)
        before = diagnostic_values(watch)
        phases.append((time.time_ns(), fault.name))
        fault.start(watch)
        try:
            # A /diagnostics of after the fault began (1 Hz) that shows it.
            watch.until(lambda: len(watch.diagnostics) > stamp and fault.evidence(before, diagnostic_values(watch)),
                        f"{fault.name} counted", TIMEOUT)
        finally:
            fault.stop(watch)
        now = diagnostic_values(watch)
        counted[fault.name] = {k: int(now[k]) - int(before[k]) for k in now
                               if now[k].isdigit() and before.get(k, "").isdigit() and now[k] != before[k]}
        if fault.name == "jitter":
            assert all(now[k] == before[k] for k in NO_REORDERING), counted[fault.name]
        walking_again(len(streams.heels), f"after {fault.name}")

    sim.stop_and_check()
    controller.stop_and_check()
    emulator.stop_and_check()
    ros_client.spin_for(0.2)
    heels = streams.heel_strikes_on_host_clock()
    assert len(heels) > len(FAULTS)
    # From the first heel strike this client saw: a new subscription may match the simulator's
    # publishers a few seconds late here (slow discovery), and the first landings are then unseen.
    bad = invariant_violations(heels, streams.clutches, None)
    assert not bad, (f"{len(bad)} instants with the standing pair's clutch released: {bad[:5]}\n"
                     f"faults from (host ns): {phases}\n{counted}")
    assert not [f for f in streams.falls if KNEE_BUCKLED in f], streams.falls
    print(f"{wire}: {len(heels)} heel strikes, {streams.scuffs} scuffs, {len(streams.clutches)} clutch states; "
          f"counted per fault: {counted}")


def test_the_invariant_check_catches_a_released_stance_clutch() -> None:
    """The checker itself: a release of the standing pair is found, a release after the other
    pair landed is not, and a landing with a released clutch is."""
    engaged, inner_free, outer_free = (True, True), (False, True), (True, False)
    ok = invariant_violations([(10, 0)], [(0, engaged), (12, outer_free)], initial_stance=1)
    early = invariant_violations([(10, 0)], [(0, engaged), (8, outer_free)], initial_stance=1)
    bent = invariant_violations([(10, 0)], [(0, inner_free)], initial_stance=1)
    assert ok == [] and len(early) == 1 and "pair 1" in early[0] and len(bent) == 1 and "pair 0" in bent[0]
