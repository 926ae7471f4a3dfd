"""kw_foxglove between real processes and a real WebSocket client: the simulator (and, for a
while, the controller) publish over Fast DDS, the bridge serves the graph over the Foxglove
WebSocket protocol, and a client of the ``websockets`` package (not the server's SDK) checks what a
Foxglove viewer gets: the server's info, the advertised channels (topics, schema names,
encodings), the binary message frames (opcode, subscription id, receive time, payload), each
payload decoded by mcap_ros2's CDR decoder from the schema the channel advertised and compared
with what a plain rclpy client received from the same publisher; a topic that appears and one
that vanishes; a latched topic for a viewer that comes late; a ROS subscription only while a
viewer watches; the layout's topics; and a port in use, or a bad pattern, refused at start."""
from __future__ import annotations

import contextlib
import itertools
import json
import re
import socket
import struct
import threading
import time
import xml.etree.ElementTree as ET
from typing import Any, Optional

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from harness import NodeProcess, wait_until

pytestmark = pytest.mark.ros

SUBPROTOCOL = "foxglove.sdk.v1"  # the subprotocol of foxglove-sdk's server (Foxglove 2.0 and later offer it)
MESSAGE_DATA = 0x01  # the opcode of a server's binary message frame (ws-protocol spec, "Message Data")
START_TIMEOUT = 60.0  # s for a node to come up (numba's kernels are compiled by the setup; a cold start)
TIMEOUT = 30.0
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SIM_TOPICS = {"/joint_states": "sensor_msgs/msg/JointState", "/walker/events": "kw_msgs/msg/GaitEvent",
              "/robot_description": "std_msgs/msg/String", "/clock": "rosgraph_msgs/msg/Clock"}
EXCLUDED = ("/walker/state", "/board/switches", "/board/clutch_state")


def free_port() -> int:
    """A TCP port free on loopback now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class Viewer:
    """A Foxglove viewer: a WebSocket client whose thread keeps everything the server sends."""

    def __init__(self, port: int) -> None:
        """Connect to ws://127.0.0.1:``port`` offering the SDK's subprotocol."""
        from websockets.sync.client import connect

        self._connection = contextlib.ExitStack()
        self.ws = self._connection.enter_context(
            connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=10, max_size=None))
        self._lock = threading.Lock()
        self.info: Optional[dict] = None
        self.advertised: dict[int, dict] = {}  # channel id -> the channel as advertised
        self.unadvertised: list[int] = []
        self._frames: dict[int, list[tuple[int, int, bytes]]] = {}  # subscription id -> (opcode, time, payload)
        self._ids = itertools.count(1)
        self._thread = threading.Thread(target=self._receive, name="viewer", daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            for message in self.ws:
                with self._lock:
                    if isinstance(message, bytes):
                        subscription, log_time = struct.unpack_from("<IQ", message, 1)
                        self._frames.setdefault(subscription, []).append((message[0], log_time, message[13:]))
                        continue
                    data = json.loads(message)
                    if data["op"] == "serverInfo":
                        self.info = data
                    elif data["op"] == "advertise":
                        self.advertised.update((c["id"], c) for c in data["channels"])
                    elif data["op"] == "unadvertise":
                        self.unadvertised.extend(data["channelIds"])
        except ConnectionClosed:
            pass

    def channel(self, topic: str) -> Optional[dict]:
        """The channel advertised for ``topic`` and not withdrawn, if any."""
        with self._lock:
            live = [c for i, c in self.advertised.items() if c["topic"] == topic and i not in self.unadvertised]
        return live[-1] if live else None

    def subscribe(self, topic: str) -> tuple[int, dict]:
        """Subscribe to ``topic``'s channel: (subscription id, channel)."""
        channel = self.channel(topic)
        assert channel is not None, f"{topic} is not advertised"
        subscription = next(self._ids)
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": subscription, "channelId": channel["id"]}]}))
        return subscription, channel

    def unsubscribe(self, subscription: int) -> None:
        """End a subscription."""
        self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [subscription]}))

    def frames(self, subscription: int) -> list[tuple[int, int, bytes]]:
        """The binary frames received for a subscription so far."""
        with self._lock:
            return list(self._frames.get(subscription, []))

    def close(self) -> None:
        """Close the connection."""
        self._connection.close()
        self._thread.join(10)


def connect_viewer(port: int, bridge: NodeProcess) -> Viewer:
    """A viewer connected once the bridge listens (it fails the test if the bridge died)."""
    viewer: list[Viewer] = []

    def connected() -> bool:
        assert bridge.running(), bridge.log()
        try:
            viewer.append(Viewer(port))
        except OSError:  # not listening yet
            return False
        return True

    wait_until(connected, START_TIMEOUT, f"kw_foxglove listening on port {port}", poll=0.2)
    return viewer[0]


_decoders: dict[tuple[str, str], Any] = {}


def decode(channel: dict, payload: bytes) -> Any:
    """A payload decoded by mcap_ros2's CDR decoder, generated from the channel's advertised schema."""
    from mcap_ros2._dynamic import generate_dynamic

    key = (channel["schemaName"], channel["schema"])
    if key not in _decoders:
        _decoders[key] = generate_dynamic(*key)[channel["schemaName"]]
    return _decoders[key](payload)


def stamp_ns(stamp: Any) -> int:
    """A builtin_interfaces/Time (rclpy's or mcap_ros2's) in ns."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_parameter(ros_client, name: str, value: Any):
    """Set one of the bridge's parameters through its parameter service: the SetParametersResult."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = ros_client.node.create_client(SetParameters, "/kw_foxglove/set_parameters")
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return ros_client.call(client, request).results[0]


def layout_topics(data: dict) -> set[str]:
    """Every topic a Foxglove layout's panels name: plot and state paths, raw messages, the 3D
    view's topics and its URDF layers' topics."""
    named: set[str] = set()
    for config in data["configById"].values():
        named.update(path["value"].split(".", 1)[0] for path in config.get("paths", []))
        if "topicPath" in config:
            named.add(config["topicPath"].split(".", 1)[0])
        named.update(config.get("topics", {}))
        for layer in config.get("layers", {}).values():
            named.update(layer[key] for key in ("topic", "jointStatesTopic") if layer.get(key))
    return named


def test_a_viewer_watches_the_stack_through_the_bridge(processes, ros_client):
    from kw_msgs.msg import ControllerState, GaitEvent
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from harness import REPO
    from kw_contract.joints import JOINT_NAMES

    direct: dict[str, list] = {"joints": [], "events": [], "urdf": []}
    node = ros_client.node
    node.create_subscription(JointState, "/joint_states", direct["joints"].append, DEEP)
    node.create_subscription(GaitEvent, "/walker/events", direct["events"].append, DEEP)
    node.create_subscription(String, "/robot_description", direct["urdf"].append, LATCHED)

    def bridge_subscriptions(topic: str) -> list:
        return [s for s in node.get_subscriptions_info_by_topic(topic) if s.node_name == "kw_foxglove"]

    started = time.time_ns()
    sim = processes.start("kw_sim_node", "kw_sim_node", "--ros-args", "-p", "publish_rate:=100.0")
    port = free_port()
    bridge = processes.start("kw_foxglove", "kw_foxglove", "--ros-args", "-p", f"port:={port}",
                             "-p", "exclude:=/walker/state,/board/*")
    ros_client.wait_for_topics(list(SIM_TOPICS), timeout=START_TIMEOUT)
    viewer = connect_viewer(port, bridge)
    late: Optional[Viewer] = None
    try:
        assert viewer.ws.subprotocol == SUBPROTOCOL
        ros_client.spin_until(lambda: viewer.info is not None and all(map(viewer.channel, SIM_TOPICS)), TIMEOUT,
                              f"serverInfo and the channels of {sorted(SIM_TOPICS)}")
        assert viewer.info["name"] == "/kw_foxglove"
        assert viewer.info["metadata"]["fg-library"].startswith("foxglove-sdk-python/")
        for topic, type_name in SIM_TOPICS.items():
            channel = viewer.channel(topic)
            assert (channel["schemaName"], channel["encoding"], channel["schemaEncoding"]) == (type_name, "cdr", "ros2msg")
        # The schema is the full definition: JointState's, then its dependencies' (rosbag2's layout).
        schema = viewer.channel("/joint_states")["schema"]
        assert "string[] name" in schema and "MSG: std_msgs/Header" in schema and "MSG: builtin_interfaces/Time" in schema

        # A ROS subscription only while a viewer watches: none yet, once the graph knows the bridge.
        ros_client.spin_until(lambda: any(p.node_name == "kw_foxglove" for p in node.get_publishers_info_by_topic("/rosout")),
                              TIMEOUT, "the bridge's node in the graph")
        assert bridge_subscriptions("/joint_states") == []
        joints, joints_channel = viewer.subscribe("/joint_states")
        urdf, urdf_channel = viewer.subscribe("/robot_description")
        events, events_channel = viewer.subscribe("/walker/events")
        ros_client.spin_until(lambda: len(viewer.frames(joints)) >= 100 and len(viewer.frames(events)) >= 4
                              and viewer.frames(urdf), TIMEOUT, "100 joint states, 4 gait events and the URDF")
        ros_client.spin_until(lambda: bridge_subscriptions("/joint_states") and bridge_subscriptions("/robot_description"),
                              TIMEOUT, "the bridge's subscriptions in the graph")
        # QoS that matches the publishers: the latched description transient local, the stream volatile.
        assert [s.qos_profile.durability for s in bridge_subscriptions("/robot_description")] == [DurabilityPolicy.TRANSIENT_LOCAL]
        assert [(s.qos_profile.reliability, s.qos_profile.durability) for s in bridge_subscriptions("/joint_states")] == [
            (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)]
        ros_client.spin_for(0.5)  # the direct subscriptions have what the bridge forwarded

        frames = viewer.frames(joints)
        assert {opcode for opcode, _, _ in frames} == {MESSAGE_DATA}
        log_times = [t for _, t, _ in frames]
        assert log_times == sorted(log_times) and log_times[0] < log_times[-1]
        assert started <= log_times[0] and log_times[-1] <= time.time_ns()  # receive times, ns since the epoch
        decoded = [decode(joints_channel, payload) for _, _, payload in frames]
        assert all(list(m.name) == list(JOINT_NAMES) for m in decoded)
        stamps = [stamp_ns(m.header.stamp) for m in decoded]
        assert all(a < b for a, b in zip(stamps, stamps[1:])), "header stamps must increase"
        # The bytes are the publisher's own: each message equals the one rclpy received with its stamp.
        by_stamp = {stamp_ns(m.header.stamp): m for m in direct["joints"]}
        for m in decoded:
            twin = by_stamp[stamp_ns(m.header.stamp)]
            assert (list(m.position), list(m.velocity)) == (list(twin.position), list(twin.velocity))

        (description,) = [decode(urdf_channel, payload).data for _, _, payload in viewer.frames(urdf)]
        assert direct["urdf"] and description == direct["urdf"][-1].data
        # The URDF's moving joints are the contract's (its fixed ones hold the feet to the shanks).
        joints_in_urdf = {j.get("name") for j in ET.fromstring(description).iter("joint") if j.get("type") != "fixed"}
        assert joints_in_urdf == set(JOINT_NAMES)

        events_by_stamp = {stamp_ns(e.header.stamp): e for e in direct["events"]}
        gait = [decode(events_channel, payload) for _, _, payload in viewer.frames(events)]
        assert {e.type for e in gait} <= {GaitEvent.KNEE_STRIKE, GaitEvent.HEEL_STRIKE}
        for e in gait:
            twin = events_by_stamp[stamp_ns(e.header.stamp)]
            assert (e.type, e.leg_pair, e.step_index, list(e.q)) == (twin.type, twin.leg_pair, twin.step_index, list(twin.q))

        # A viewer that comes late still gets the latched description: the one the bridge kept.
        late = connect_viewer(port, bridge)
        ros_client.spin_until(lambda: late.channel("/robot_description") is not None, TIMEOUT, "the late viewer's channels")
        late_urdf, late_channel = late.subscribe("/robot_description")
        ros_client.spin_until(lambda: late.frames(late_urdf), TIMEOUT, "the URDF for the late viewer")
        ros_client.spin_for(0.5)
        ((_, late_time, late_payload),) = late.frames(late_urdf)
        assert decode(late_channel, late_payload).data == description and late_time == viewer.frames(urdf)[0][1]

        # A topic that appears is advertised: the controller (its board simulated) comes up.
        controller = processes.start("controller", "kw_controller_node", "--ros-args", "-p", "board:=sim")
        ros_client.spin_until(lambda: viewer.channel("/controller/state") is not None, START_TIMEOUT,
                              "/controller/state advertised")
        state, state_channel = viewer.subscribe("/controller/state")
        assert state_channel["schemaName"] == "kw_msgs/msg/ControllerState"
        ros_client.spin_until(lambda: viewer.frames(state), TIMEOUT, "a controller state")
        first = decode(state_channel, viewer.frames(state)[0][2])
        assert (first.fsm_state, first.armed, first.board) == (ControllerState.DISARMED, False, "sim")
        # ... and one that vanishes is withdrawn: the controller stops.
        controller.stop_and_check()
        ros_client.spin_until(lambda: state_channel["id"] in viewer.unadvertised, TIMEOUT, "/controller/state withdrawn")
        assert viewer.channel("/controller/state") is None

        # Excluded topics were never advertised, though published all along.
        assert [topic for topic in EXCLUDED if any(c["topic"] == topic for c in viewer.advertised.values())] == []
        # Every topic of the layout is served.
        layout = json.loads((REPO / "docs" / "foxglove" / "kw_walker.json").read_text())
        served = {c["topic"] for c in viewer.advertised.values()}
        assert layout_topics(layout) - served == set()
        assert {"/joint_states", "/robot_description", "/walker/events", "/controller/state"} <= layout_topics(layout)

        # The patterns change while it runs: /clock, excluded now, is withdrawn; a relative pattern is refused.
        clock = viewer.channel("/clock")["id"]
        assert set_parameter(ros_client, "exclude", "/walker/state,/board/*,/clock").successful
        ros_client.spin_until(lambda: clock in viewer.unadvertised, TIMEOUT, "/clock withdrawn")
        refused = set_parameter(ros_client, "include", "joint_states")
        assert not refused.successful and "pattern 'joint_states' must start with '/'" in refused.reason
        assert viewer.channel("/joint_states") is not None

        # The last viewer of a topic gone, the bridge's subscription goes too.
        viewer.unsubscribe(joints)
        ros_client.spin_until(lambda: not bridge_subscriptions("/joint_states"), TIMEOUT,
                              "the bridge's /joint_states subscription to go")
    finally:
        viewer.close()
        if late is not None:
            late.close()
    bridge.stop_and_check()
    sim.stop_and_check()


def test_a_port_in_use_or_a_relative_pattern_is_refused_at_start_with_the_reason(processes, tmp_path):
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        done = processes.run("kw_foxglove", "--ros-args", "-p", f"port:={port}", timeout=60)
        refusal = f"kw_foxglove: refused to start: parameters host, port: cannot serve on ws://127.0.0.1:{port}"
        assert done.returncode == 2, done
        assert refusal in done.stderr
        assert "Address already in use" in done.stderr and f"is another server on port {port}?" in done.stderr
        # Beside a stack, the bringup ends at once (not at --duration's end), naming the bridge and why.
        run_dir = tmp_path / "run"
        begun = time.monotonic()
        bringup = processes.run("kw_bringup", "sim", "--foxglove", str(port), "--duration", "60", "--no-record",
                                "--no-animation", "--run-dir", str(run_dir), timeout=120)
    assert bringup.returncode == 1 and time.monotonic() - begun < 60, bringup
    # Seen while it started, or just after, when the next node had begun: either way named, with its code.
    assert re.search(r"kw_foxglove (exited while starting|died) \(exit code 2\)", bringup.stderr), bringup.stderr
    assert refusal in bringup.stderr
    done = processes.run("kw_foxglove", "--ros-args", "-p", "port:=0", "-p", "include:=/clock,joint_states", timeout=60)
    assert done.returncode == 2, done
    assert "parameter include: pattern 'joint_states' must start with '/'" in done.stderr
    assert "Traceback" not in done.stderr + done.stdout
