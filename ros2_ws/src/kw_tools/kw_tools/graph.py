"""The ROS graph as the command-line tools see it: a hidden node, discovery that has settled,
topic, service and node names, service calls, matching QoS, and QoS profiles in the YAML layout
rosbag2 keeps them in; and the frame every command-line tool runs in (:func:`run_tool`)."""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from typing import Any, Callable, Iterator, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.duration import Duration, Infinite
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from kw_tools.interfaces import InterfaceError


class GraphError(RuntimeError):
    """The graph does not hold what a tool was asked about (a topic that is not there)."""


def run_tool(prog: str, parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run the chosen subcommand (``args.handler(node, args)``) with a hidden
    node: exit code 0 on Ctrl-C, 1 with one line naming what was wrong (never a traceback) when
    the graph or an interface, a value or a file is not what was asked for."""
    args = parser.parse_args(argv)
    try:
        with tool_node(prog) as node:
            return args.handler(node, args)
    except (GraphError, InterfaceError, OSError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0


# A listing waits for discovery (ros2cli has its daemon for that): at least --spin-time, then
# until what it lists has not changed for GRAPH_QUIET_TIME, at most GRAPH_MAX_WAIT in all.
# Measured here: a new participant sees an existing publisher within 0.1 s most of the time,
# but after 1-3 s in about one start out of four (Fast DDS on loopback, with or without SHM).
GRAPH_QUIET_TIME = 1.0
GRAPH_MAX_WAIT = 8.0


def settled(node: Node, probe: Callable[[], Any], min_wait: float) -> Any:
    """The value of ``probe`` once discovery has settled: unchanged for ``GRAPH_QUIET_TIME``, and
    some node besides ``node`` seen (on a loaded machine a new participant can see nothing else
    for longer than ``min_wait``; an empty graph costs GRAPH_MAX_WAIT)."""
    start = time.monotonic()
    value, since = probe(), start
    while True:
        time.sleep(0.05)
        now = time.monotonic()
        current = probe()
        if current != value:
            value, since = current, now
        quiet = now - start >= min_wait and now - since >= GRAPH_QUIET_TIME
        if now - start >= GRAPH_MAX_WAIT or (quiet and len(node.get_node_names()) > 1):
            return value


def add_verb(subparsers: Any, name: str, handler: Callable[..., int], help_text: str) -> argparse.ArgumentParser:
    """A tool's subcommand ``name`` run by ``handler``, with the ``--spin-time`` option every
    subcommand that reads the graph has."""
    parser = subparsers.add_parser(name, help=help_text, description=help_text)
    parser.set_defaults(handler=handler)
    parser.add_argument("--spin-time", type=float, default=2.0, help="s to wait for discovery (default 2)")
    return parser


def full_name(namespace: str, name: str) -> str:
    """A node's fully qualified name from its namespace and name."""
    return namespace.rstrip("/") + "/" + name


def node_names(node: Node, include_hidden: bool = False) -> list[str]:
    """The full names of the graph's nodes, sorted; hidden ones (a name starting with '_') only
    if asked."""
    return sorted(full_name(ns, name) for name, ns in node.get_node_names_and_namespaces()
                  if include_hidden or not name.startswith("_"))


def wait_for_node(node: Node, name: str, timeout: float) -> str:
    """The absolute name of a node once the graph lists it; GraphError naming it after ``timeout`` s."""
    wanted = normalize_topic(name)
    deadline = time.monotonic() + timeout
    while wanted not in node_names(node, include_hidden=True):
        if time.monotonic() >= deadline:
            raise GraphError(f"node {wanted} not found (waited {timeout:g} s)")
        time.sleep(0.05)
    return wanted


def service_type(node: Node, service: str, timeout: float) -> str:
    """The type of a service, waiting up to ``timeout`` s for discovery to report it."""
    deadline = time.monotonic() + timeout
    while True:
        types = dict(node.get_service_names_and_types()).get(service)
        if types:
            return types[0]
        if time.monotonic() >= deadline:
            raise GraphError(f"service {service} not found (waited {timeout:g} s)")
        time.sleep(0.05)


def call_service(node: Node, srv_class: type, service: str, request: Any, timeout: float) -> Any:
    """The response of one call, waiting up to ``timeout`` s for the server and as long again for
    its answer; GraphError naming the service otherwise."""
    client = node.create_client(srv_class, service)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            raise GraphError(f"service {service} is not available (waited {timeout:g} s)")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        if not future.done():
            raise GraphError(f"service {service} did not answer within {timeout:g} s")
        if future.exception() is not None:
            raise GraphError(f"service {service} failed: {future.exception()}")
        return future.result()
    finally:
        node.destroy_client(client)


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
    """A topic (or node, or service) name as the graph reports it: absolute, no trailing slash."""
    topic = topic.strip()
    if not topic.startswith("/"):
        topic = "/" + topic
    return topic.rstrip("/") or "/"


def topic_types(node: Node) -> dict[str, list[str]]:
    """Every topic of the graph with its types."""
    return {name: list(types) for name, types in node.get_topic_names_and_types()}


def wait_for_topic_type(node: Node, topic: str, timeout: float | None) -> str:
    """The type of a topic, waiting up to ``timeout`` s for discovery to report it (None: as long
    as it takes, saying so once on stderr, as ros2cli does)."""
    deadline = None if timeout is None else time.monotonic() + timeout
    warned = False
    while True:
        types = topic_types(node).get(topic)
        if types:
            if len(types) > 1:
                raise GraphError(f"topic {topic} has more than one type: {', '.join(types)}; give the type")
            return types[0]
        if deadline is not None and time.monotonic() >= deadline:
            raise GraphError(f"topic {topic} does not appear to be published (waited {timeout:g} s)")
        if not warned and deadline is None:
            print(f"WARNING: topic [{topic}] does not appear to be published yet", file=sys.stderr, flush=True)
            warned = True
        time.sleep(0.05)


def matching_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """The subscription QoS that matches every one of these publisher QoS profiles.

    Reliable only if all publishers are reliable; transient local only if all are; otherwise
    best effort and volatile, which match any publisher (rosbag2's ``adapt_request_to_offers``).
    """
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def describe_qos(qos: QoSProfile) -> str:
    """A QoS in a few words for a log line: "reliable, transient local, keep last 1000"."""
    words = [qos.reliability.name.lower().replace("_", " "), qos.durability.name.lower().replace("_", " ")]
    history = qos.history.name.lower().replace("_", " ")
    words.append(f"{history} {qos.depth}" if qos.history == HistoryPolicy.KEEP_LAST else history)
    return ", ".join(words)


# --- QoS in rosbag2's YAML layout (metadata version 9) ---------------------------------------------

# Durations are {sec, nsec}, as rmw_time_t; the "infinite" that Fast DDS reported before
# RMW_DURATION_INFINITE existed (rosbag2 reads both as infinite).
_FOXY_FASTDDS_INFINITE = (0x7FFFFFFF, 0xFFFFFFFF)
_POLICIES = {"history": HistoryPolicy, "reliability": ReliabilityPolicy, "durability": DurabilityPolicy,
             "liveliness": LivelinessPolicy}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
QOS_KEYS = ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions")


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """A QoS as rosbag2 writes it in ``offered_qos_profiles`` (version 9: policy names, {sec, nsec})."""
    def duration(value: Duration) -> dict[str, int]:
        sec, nsec = divmod(value.nanoseconds, 1_000_000_000)
        return {"sec": sec, "nsec": nsec}

    return {
        "history": qos.history.name.lower(),
        "depth": qos.depth,
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": duration(qos.deadline),
        "lifespan": duration(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def qos_from_dict(profile: dict[str, Any], where: str) -> QoSProfile:
    """The QoS of one ``offered_qos_profiles`` entry (policy names of version 9, or the numbers of
    earlier versions); ``where`` names the bag and topic in the error for a malformed entry."""
    missing = [key for key in QOS_KEYS if key not in profile]
    if missing:
        raise ValueError(f"{where}: QoS profile without {', '.join(missing)}")
    values: dict[str, Any] = {}
    for key, policy in _POLICIES.items():
        value = profile[key]
        try:
            values[key] = policy(value) if isinstance(value, int) else policy[str(value).upper()]
        except (KeyError, ValueError):
            choices = ", ".join(p.name.lower() for p in policy)
            raise ValueError(f"{where}: QoS {key} {value!r} is not one of {choices}") from None
    for key in _DURATIONS:
        value = profile[key]
        if not isinstance(value, dict) or not {"sec", "nsec"} <= value.keys():
            raise ValueError(f"{where}: QoS {key} {value!r} is not a {{sec, nsec}} duration")
        sec, nsec = int(value["sec"]), int(value["nsec"])
        values[key] = (Infinite if (sec, nsec) == _FOXY_FASTDDS_INFINITE
                       else Duration(nanoseconds=sec * 1_000_000_000 + nsec))
    return QoSProfile(depth=int(profile["depth"]),
                      avoid_ros_namespace_conventions=bool(profile["avoid_ros_namespace_conventions"]), **values)
