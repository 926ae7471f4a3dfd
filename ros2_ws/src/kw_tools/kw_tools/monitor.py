"""kw_bringup's own node: which topics are up, the live figures of the status line (steps, falls,
the controller's state and latency, a replay's frames), and the calls it makes to the nodes (a
parameter set through a node's parameter service, the controller's arm service)."""
from __future__ import annotations

import math
import os
import time
from typing import Optional

from kw_contract import topics
from kw_contract.codes import ControllerStateCode
from kw_tools.profiles import BringupError


class Monitor:
    """The bringup's own node: readiness of topics, and the live figures of the status line."""

    def __init__(self, replay: bool = False) -> None:
        """Create a hidden node subscribed to the light topics (events, controller state), and
        with ``replay`` to the replay's frames and its status on /diagnostics."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from kw_msgs.msg import ControllerState, GaitEvent, PlanarKinematics

        from kw_contract.qos import qos
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        # The bringup handles SIGINT itself: it must stop the nodes, not just its own node.
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"_kw_bringup_{os.getpid()}", start_parameter_services=False)
        self.GaitEvent = GaitEvent
        self.heel_times: list[float] = []
        self.falls: list[str] = []
        self.controller: Optional[ControllerState] = None
        self.latencies: list[float] = []
        self.node.create_subscription(GaitEvent, topics.WALKER_EVENTS.name, self._on_event, qos(topics.WALKER_EVENTS))
        self.node.create_subscription(ControllerState, topics.CONTROLLER_STATE.name, self._on_controller,
                                      qos(topics.CONTROLLER_STATE))
        self.replay_frames: list[int] = []        # frame_index of each mocap/planar message received
        self.replay_status: dict[str, str] = {}   # the last replay status on /diagnostics, its values
        if replay:
            self.node.create_subscription(PlanarKinematics, topics.MOCAP_PLANAR.name, self._on_planar,
                                          qos(topics.MOCAP_PLANAR))
            self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                          qos(topics.DIAGNOSTICS))

    def _on_planar(self, msg) -> None:
        self.replay_frames.append(msg.frame_index)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name == topics.MOCAP_REPLAY_STATUS:
                self.replay_status = {"message": status.message, **{kv.key: kv.value for kv in status.values}}

    def _on_event(self, msg) -> None:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if msg.type == self.GaitEvent.HEEL_STRIKE:
            self.heel_times.append(t)
        elif msg.type == self.GaitEvent.FALL:
            self.falls.append(msg.reason)

    def _on_controller(self, msg) -> None:
        if self.controller is None or msg.steps != self.controller.steps or msg.faults != self.controller.faults:
            if math.isfinite(msg.last_latency):
                self.latencies.append(msg.last_latency)
        self.controller = msg

    def spin(self, seconds: float) -> None:
        """Process callbacks for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=max(0.0, min(0.05, end - time.monotonic())))

    def has_publisher(self, topic: str) -> bool:
        """Whether some process publishes ``topic``."""
        return self.node.count_publishers(topic) > 0

    def has_subscriber(self, topic: str) -> bool:
        """Whether some process other than this one subscribes to ``topic``."""
        return any(info.node_name != self.node.get_name() for info in self.node.get_subscriptions_info_by_topic(topic))

    def set_parameters(self, node_name: str, values: dict[str, str], timeout: float) -> None:
        """Set string parameters of a node through its parameter service; BringupError if refused."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        client = self.node.create_client(SetParameters, f"/{node_name}/set_parameters")
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise BringupError(f"{node_name}: its parameter service did not come up within {timeout:g} s")
            self.spin(0.05)
        request = SetParameters.Request(parameters=[
            Parameter(name=k, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v))
            for k, v in values.items()])
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                raise BringupError(f"{node_name}: no answer from its parameter service within {timeout:g} s")
            self.spin(0.05)
        for (name, value), result in zip(values.items(), future.result().results):
            if not result.successful:
                raise BringupError(f"{node_name} refused {name}:={value}: {result.reason}")
        self.node.destroy_client(client)

    def arm_controller(self, timeout: float) -> str:
        """Once the controller's board link is up, call ``controller/arm``; its answer, or BringupError."""
        from std_srvs.srv import Trigger

        deadline = time.monotonic() + timeout
        while self.controller is None or not self.controller.link_up:
            if time.monotonic() > deadline:
                raise BringupError(f"kw_controller_node: board link not up within {timeout:g} s, not armed")
            self.spin(0.05)
        client = self.node.create_client(Trigger, topics.CONTROLLER_ARM)
        try:
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise BringupError(f"kw_controller_node: {client.srv_name} did not come up within {timeout:g} s")
                self.spin(0.05)
            future = client.call_async(Trigger.Request())
            while not future.done():
                if time.monotonic() > deadline:
                    raise BringupError(f"kw_controller_node: no answer from {client.srv_name} within {timeout:g} s")
                self.spin(0.05)
        finally:
            self.node.destroy_client(client)
        if not future.result().success:
            raise BringupError(f"kw_controller_node refused to arm: {future.result().message}")
        return future.result().message

    def status(self, elapsed: float, profile: str) -> str:
        """The one-line status."""
        if profile == "mocap-replay":
            return f"t {elapsed:6.1f} s | frames received {len(self.replay_frames)}"
        parts = [f"t {elapsed:6.1f} s", f"steps {len(self.heel_times):4d}", f"falls {len(self.falls)}"]
        if self.controller is not None:
            c = self.controller
            try:
                state = ControllerStateCode(c.fsm_state).words
            except ValueError:  # a code this bringup does not know: shown as it came
                state = str(c.fsm_state)
            parts += [f"controller {state} {'armed' if c.armed else 'disarmed'}",
                      f"link {'up' if c.link_up else 'DOWN'}", f"faults {c.faults}"]
            if math.isfinite(c.last_latency):
                parts.append(f"latency {c.last_latency * 1e3:.2f} ms")
        return " | ".join(parts)

    def close(self) -> None:
        """Destroy the node and shut rclpy down."""
        self.node.destroy_node()
        self.rclpy.try_shutdown()
