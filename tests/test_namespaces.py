"""Two complete simulated stacks in one ROS domain, under two namespaces, do not hear each other.

Each stack is a robot and its controller: kw_sim_node with clutch knees and kw_controller_node
playing the board (``board:=sim``: it takes the switches and publishes the clutch state itself),
all started with ``--ros-args -r __ns:=/walker_a`` or ``/walker_b``. Each controller is armed
once its link is up (its own simulator is heard) and walks its walker from the next landing: the
walk is closed through the controller at every knee strike and heel strike. A controller that
heard the other stack's switches would count faults (foreign sequence numbers, landings out of
turn), and a walker whose clutches obeyed the other controller would not walk the kneed gait.

The two simulators publish on different grids of simulation time (50 Hz and 40 Hz), so a joint
state says which simulator made it; ``/clock`` is off in both (``publish_clock:=false``: it is
absolute by design, one clock per domain). The graph is checked too: every endpoint of a stack's topic belongs to a node of its
namespace (or to this test's client), and no name of the contract is used in the root namespace.
"""
from __future__ import annotations

import pytest

from kw_contract import topics
from kw_contract.codes import ControllerStateCode
from kw_contract.qos import qos

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STACKS = {"/walker_a": 50.0, "/walker_b": 40.0}  # namespace -> publish_rate (Hz of simulation time)
STEPS = 8
TIMEOUT = 60.0
STACK_TOPICS = [t for t in topics.TOPICS if not t.name.startswith("/")]


class StackView:
    """What the test's client receives from one namespace's topics."""

    def __init__(self, client, namespace: str) -> None:
        from kw_msgs.msg import ControllerState, GaitEvent, SwitchEvent
        from sensor_msgs.msg import JointState

        self.namespace = namespace
        self.joint_stamps: list[int] = []
        self.heel_strikes: list = []
        self.falls: list = []
        self.switch_sequences: list[int] = []
        self.controller: list = []
        # A scuff is no fall here (the simulator ignores them, see below); a fall is.
        self._heel, self._fall = GaitEvent.HEEL_STRIKE, (GaitEvent.FALL,)
        node = client.node
        for msg_type, topic, callback in ((JointState, topics.JOINT_STATES, self._on_joints),
                                          (GaitEvent, topics.WALKER_EVENTS, self._on_event),
                                          (SwitchEvent, topics.BOARD_SWITCHES, self._on_switch),
                                          (ControllerState, topics.CONTROLLER_STATE, self.controller.append)):
            node.create_subscription(msg_type, self.name(topic.name), callback, qos(topic))

    def name(self, relative: str) -> str:
        """The full name of one of the stack's topics or services."""
        return topics.resolve(relative, self.namespace)

    def _on_joints(self, msg) -> None:
        self.joint_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def _on_event(self, msg) -> None:
        if msg.type == self._heel:
            self.heel_strikes.append(msg)
        elif msg.type in self._fall:
            self.falls.append(f"{msg.type} at step {msg.step_index}: {msg.reason}")

    def _on_switch(self, msg) -> None:
        self.switch_sequences.append(msg.sequence)


def _ros_args(namespace: str, *params: str) -> list[str]:
    return ["--ros-args", "-r", f"__ns:={namespace}", *(a for p in params for a in ("-p", p))]


# tf's topics are absolute (tf2's listeners read /tf): two stacks in one domain move theirs into
# their namespaces by remapping, as docs/sim_node.md says.
TF_REMAPS = ["-r", f"{topics.TF.name}:=tf", "-r", f"{topics.TF_STATIC.name}:=tf_static"]


def test_two_stacks_in_one_domain_hear_only_themselves(processes, ros_client) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    from kw_walker import SimConfig, fixed_point, preset

    period = fixed_point(preset("default"), SimConfig()).period
    views = {ns: StackView(ros_client, ns) for ns in STACKS}
    diagnostics: list = []
    clock: list = []
    ros_client.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, diagnostics.append,
                                        qos(topics.DIAGNOSTICS))
    ros_client.node.create_subscription(Clock, topics.CLOCK.name, clock.append, qos(topics.CLOCK))
    controllers = {ns: processes.start(f"controller{ns.replace('/', '_')}", "kw_controller_node",
                                       *_ros_args(ns, "board:=sim")) for ns in STACKS}
    # Scuffs ignored: a robot set down before its controller is armed takes its first steps with
    # both knees locked (a compass gait), until the controller syncs on a heel strike.
    sims = {ns: processes.start(f"sim{ns.replace('/', '_')}", "kw_sim_node",
                                *_ros_args(ns, "knee_mode:=clutch", "publish_clock:=false", f"publish_rate:={rate}"),
                                *TF_REMAPS)
            for ns, rate in STACKS.items()}
    for ns, view in views.items():
        ros_client.spin_until(lambda: bool(view.controller) and view.controller[-1].link_up, TIMEOUT,
                              f"the link of {ns}'s controller up")
        arm = ros_client.node.create_client(Trigger, view.name(topics.CONTROLLER_ARM))
        answer = ros_client.call(arm, Trigger.Request(), TIMEOUT)
        assert answer.success, f"{ns}: {answer.message}"

    def walked() -> bool:
        return all(v.falls or v.controller[-1].steps >= STEPS for v in views.values())

    try:
        ros_client.spin_until(walked, TIMEOUT, f"{STEPS} steps of each controller")
    except AssertionError as exc:
        logs = "\n".join(f"{p.name}:\n{p.log()[-1500:]}" for p in processes.processes)
        raise AssertionError(f"{exc}: {[v.controller[-1].steps for v in views.values()]} seen\n{logs}") from None
    graph = ros_client.node

    for ns, view in views.items():
        assert not view.falls, f"{ns} fell: {view.falls}"
        # Each joint state on the grid of its own simulator, in order (samples may be lost, the
        # stream being keep-last; a sample of the other simulator would be off the grid).
        step_ns = round(1e9 / STACKS[ns])
        assert len(view.joint_stamps) > 50, ns
        off_grid = [s for s in view.joint_stamps if min(s % step_ns, -s % step_ns) > 1]  # 1 ns: the stamp's rounding
        assert not off_grid, f"{ns}: joint states off its {STACKS[ns]:g} Hz grid at {off_grid[:5]} ns"
        assert all(b > a for a, b in zip(view.joint_stamps, view.joint_stamps[1:])), f"{ns}: stamps out of order"
        # One walker's steps, numbered one by one; the last ones walked the kneed gait (its clutches
        # obey its own controller): one model period apart.
        steps = [e.step_index for e in view.heel_strikes]
        assert steps == list(range(steps[0], steps[0] + len(steps))), f"{ns}: heel strikes {steps}"
        times = [e.header.stamp.sec + e.header.stamp.nanosec * 1e-9 for e in view.heel_strikes]
        intervals = [b - a for a, b in zip(times[-4:], times[-3:])]
        assert all(abs(dt / period - 1.0) < 0.03 for dt in intervals), f"{ns}: step periods {intervals}, {period}"
        # One simulator's switches: its own numbering, none missing, none foreign.
        seq = view.switch_sequences
        assert seq == list(range(seq[0], seq[0] + len(seq))), f"{ns}: switch sequence numbers {seq}"
        # Its controller walked this walker only: every landing in turn, no fault, no foreign event.
        state = view.controller[-1]
        assert state.board == "sim" and state.armed and state.link_up, state
        assert state.faults == 0 and state.events_lost == 0, f"{ns}: {state.faults} faults: {state.last_fault}"
        assert ControllerStateCode(state.fsm_state).name.startswith("WAIT_"), ControllerStateCode(state.fsm_state)
        # Each step it counted is a landing of its own walker (the event may still be on its way
        # to this client when the controller's state arrives: wait for it).
        ros_client.spin_until(lambda: view.controller[-1].steps <= len(view.heel_strikes), 10.0,
                              f"{ns}: the landings of its controller's steps")

        # The graph: the stack's names are its own.
        for topic in STACK_TOPICS:
            name = view.name(topic.name)
            for info in graph.get_publishers_info_by_topic(name):
                assert info.node_namespace == ns, f"{name} published by {info.node_namespace}/{info.node_name}"
            for info in graph.get_subscriptions_info_by_topic(name):
                assert info.node_namespace == ns or info.node_name == graph.get_name(), \
                    f"{name} subscribed by {info.node_namespace}/{info.node_name}"
        published = {t.name for t in STACK_TOPICS if graph.count_publishers(view.name(t.name))}
        assert published == {"joint_states", "walker/state", "walker/events", "robot_description", "board/switches",
                             "board/clutch_state", "controller/state", "controller/clutch_command",
                             "walker/markers"}, published
        for name in ("tf", "tf_static"):  # remapped into the namespace
            assert [i.node_namespace for i in graph.get_publishers_info_by_topic(view.name(name))] == [ns], name
    for topic in STACK_TOPICS:  # nothing of either stack in the root namespace
        name = topics.resolve(topic.name)
        assert not graph.get_publishers_info_by_topic(name) and not graph.get_subscriptions_info_by_topic(name), name
    assert not clock, "a simulator published /clock"
    assert not graph.get_publishers_info_by_topic(topics.TF.name) and not graph.get_publishers_info_by_topic(
        topics.TF_STATIC.name), "a remapped simulator published /tf"
    # /diagnostics is shared by design: each status says whose it is.
    owners = {status.name.split(": ")[0] for array in diagnostics for status in array.status}
    assert owners == {f"{ns.strip('/')}/kw_controller_node" for ns in STACKS}, owners

    for proc in (*sims.values(), *controllers.values()):
        proc.stop_and_check()
