"""The ROS graph as the command-line tools see it: a hidden node, topic types, matching QoS."""
from __future__ import annotations

import contextlib
import os
import time
from typing import Iterator

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions


class GraphError(RuntimeError):
    """The graph does not hold what a tool was asked about (a topic that is not there)."""


@contextlib.contextmanager
def tool_node(tool: str, handle_signals: bool = True) -> Iterator[Node]:
    """A hidden node for a command-line tool: no parameter or type-description services.

    Its name starts with '_' so that ``nodes`` leaves it out, as ros2cli leaves out its daemon.
    With ``handle_signals`` False, SIGINT is left to the caller (the recorder drains its queue).
    """
    rclpy.init(signal_handler_options=SignalHandlerOptions.ALL if handle_signals else SignalHandlerOptions.NO)
    node = Node(
        f"_{tool}_{os.getpid()}",
        start_parameter_services=False,
        parameter_overrides=[Parameter("start_type_description_service", value=False)],
    )
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def normalize_topic(topic: str) -> str:
    """A topic name as the graph reports it: absolute, no trailing slash."""
    topic = topic.strip()
    if not topic.startswith("/"):
        topic = "/" + topic
    return topic.rstrip("/") or "/"


def topic_types(node: Node) -> dict[str, list[str]]:
    """Every topic of the graph with its types."""
    return {name: list(types) for name, types in node.get_topic_names_and_types()}


def wait_for_topic_type(node: Node, topic: str, timeout: float) -> str:
    """The type of a topic, waiting up to ``timeout`` s for discovery to report it."""
    deadline = time.monotonic() + timeout
    while True:
        types = topic_types(node).get(topic)
        if types:
            if len(types) > 1:
                raise GraphError(f"topic {topic} has more than one type: {', '.join(types)}")
            return types[0]
        if time.monotonic() >= deadline:
            raise GraphError(f"topic {topic} does not appear to be published (waited {timeout:g} s)")
        time.sleep(0.05)


def subscription_qos(node: Node, topic: str, depth: int = 100) -> QoSProfile:
    """A QoS that matches every publisher of a topic, as ros2cli chooses it.

    Reliable only if all publishers are reliable; transient local only if all are; otherwise
    best effort and volatile, which match any publisher.
    """
    publishers = node.get_publishers_info_by_topic(topic)
    reliable = bool(publishers) and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = bool(publishers) and all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
