"""kw_topic: topic introspection on rclpy's graph API, for hosts without ros2cli.

Subcommands and flags follow ``ros2 topic`` (and ``ros2 node list``, ``ros2 service list``) so
that habits carry over:

    kw_topic list [-t]                      topics (with their types)
    kw_topic info TOPIC [-v]                type, publisher and subscription counts (endpoints)
    kw_topic echo TOPIC [--once | --count N] [--csv]
    kw_topic hz TOPIC [--window N]          receive rate over the last N messages, printed each second
    kw_topic nodes                          node names
    kw_topic services [-t]                  services (with their types)

Differences from ros2cli: ``--csv`` quotes a cell (RFC 4180) that holds a comma, a quote, a line
break or white space at an end, so that every row reads back equal; ``--count`` (also spelt
``--times``) stops echo after N messages; ``--duration S`` stops echo and hz after S seconds;
``--timeout S`` is how long to wait for a topic to appear before giving up (exit code 1).
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections import deque
from typing import Any, Callable, Sequence

import rclpy
import yaml
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from kw_tools.graph import GraphError, normalize_topic, subscription_qos, tool_node, topic_types, wait_for_topic_type
from kw_tools.interfaces import InterfaceError, flatten, import_type, to_plain

# Discovery of a just-started node takes up to about a second here.
DEFAULT_TIMEOUT = 5.0


# A listing waits for discovery (ros2cli has its daemon for that): at least --spin-time, then
# until what it lists has not changed for GRAPH_QUIET_TIME, at most GRAPH_MAX_WAIT in all.
# Measured here: a new participant sees an existing publisher within 0.1 s most of the time,
# but after 1-3 s in about one start out of four (Fast DDS on loopback, with or without SHM).
GRAPH_QUIET_TIME = 1.0
GRAPH_MAX_WAIT = 8.0


def settled(probe: Callable[[], object], min_wait: float) -> object:
    """The value of ``probe`` once discovery has settled: unchanged for ``GRAPH_QUIET_TIME``."""
    start = time.monotonic()
    value, since = probe(), start
    while True:
        time.sleep(0.05)
        now = time.monotonic()
        current = probe()
        if current != value:
            value, since = current, now
        if now - start >= GRAPH_MAX_WAIT or (now - start >= min_wait and now - since >= GRAPH_QUIET_TIME):
            return value


def cmd_list(node: Node, args: argparse.Namespace) -> int:
    """Print every topic, sorted, optionally with its type."""
    for name, types in sorted(settled(lambda: topic_types(node), args.spin_time).items()):
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _format_qos(profile) -> list[str]:
    depth = f" ({profile.depth})" if profile.history.name == "KEEP_LAST" else ""
    return [
        "QoS profile:",
        f"  Reliability: {profile.reliability.name}",
        f"  History (Depth): {profile.history.name}{depth}",
        f"  Durability: {profile.durability.name}",
        f"  Lifespan: {profile.lifespan.nanoseconds} nanoseconds",
        f"  Deadline: {profile.deadline.nanoseconds} nanoseconds",
        f"  Liveliness: {profile.liveliness.name}",
    ]


# What the graph reports for an endpoint whose node it has not yet matched (the first second or so).
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def _endpoints(node: Node, topic: str, timeout: float) -> tuple[list, list]:
    """Publishers and subscriptions of a topic (not this tool's own), once their node names are known."""
    deadline = time.monotonic() + timeout
    while True:
        publishers = node.get_publishers_info_by_topic(topic)
        subscriptions = node.get_subscriptions_info_by_topic(topic)
        known = all(e.node_name != UNKNOWN_NODE for e in publishers + subscriptions)
        if known or time.monotonic() >= deadline:
            return publishers, [s for s in subscriptions if s.node_name != node.get_name()]
        time.sleep(0.05)


def cmd_info(node: Node, args: argparse.Namespace) -> int:
    """Print a topic's type and its publisher and subscription counts (and endpoints)."""
    topic = normalize_topic(args.topic)
    type_name = wait_for_topic_type(node, topic, args.timeout)
    publishers, subscriptions = _endpoints(node, topic, args.timeout)
    print(f"Type: {type_name}")
    for label, endpoints in (("Publisher", publishers), ("Subscription", subscriptions)):
        print(f"{label} count: {len(endpoints)}")
        if args.verbose:
            print()
            for endpoint in endpoints:
                lines = [
                    f"Node name: {endpoint.node_name}",
                    f"Node namespace: {endpoint.node_namespace}",
                    f"Topic type: {endpoint.topic_type}",
                    f"Endpoint type: {endpoint.endpoint_type.name}",
                    *_format_qos(endpoint.qos_profile),
                ]
                print("\n".join(lines) + "\n")
    return 0


def _spin_until(node: Node, done: Callable[[], bool], duration: float | None) -> None:
    deadline = None if duration is None else time.monotonic() + duration
    while rclpy.ok() and not done():
        if deadline is not None and time.monotonic() >= deadline:
            return
        rclpy.spin_once(node, timeout_sec=0.1)


def cmd_echo(node: Node, args: argparse.Namespace) -> int:
    """Print each message of a topic, as YAML documents or as CSV rows."""
    topic = normalize_topic(args.topic)
    msg_class = import_type(wait_for_topic_type(node, topic, args.timeout))
    limit = 1 if args.once else args.count
    received = 0

    def on_message(msg) -> None:
        nonlocal received
        if limit is not None and received >= limit:
            return
        received += 1
        print(echo_csv_row(msg) if args.csv else echo_yaml_document(msg), flush=True)

    node.create_subscription(msg_class, topic, on_message, subscription_qos(node, topic))
    _spin_until(node, lambda: limit is not None and received >= limit, args.duration)
    return 0


def echo_yaml_document(msg: Any) -> str:
    """A message as ``echo`` prints it: a YAML mapping in field order, then the ``---`` line.

    Any string reads back equal with a YAML parser (``yaml.safe_load_all`` on the output):
    PyYAML quotes what a plain scalar would lose, and escapes non-ASCII characters (with them
    unescaped, as ros2cli prints, PyYAML turns a NEL, U+0085, into a space)."""
    return yaml.safe_dump(to_plain(msg), sort_keys=False, default_flow_style=False, width=1000) + "---"


def echo_csv_row(msg: Any) -> str:
    """A message as ``echo --csv`` prints it: its leaves in field order (arrays expanded), one row.

    Cells are quoted as in RFC 4180 only where needed (ros2cli quotes none): see :func:`_csv_cell`."""
    cells = [_csv_cell(v) for v in flatten(msg)]
    # A lone empty cell would make an empty line, which CSV readers skip.
    return '""' if cells == [""] else ",".join(cells)


def _csv_cell(value: Any) -> str:
    text = str(value)
    # Quoted when a reader would split it (separator, quote, line break) or could lose part of
    # it: white space at either end, trimmed by whatever strips lines (the last cell's end is the
    # end of the line).
    if any(c in text for c in ',"\r\n') or text != text.strip():
        text = '"' + text.replace('"', '""') + '"'
    return text


class RateMeter:
    """Receive-rate statistics over a window of the most recent arrivals, as ``ros2 topic hz``."""

    def __init__(self, window: int) -> None:
        """Keep the last ``window`` intervals."""
        self.intervals: deque[float] = deque(maxlen=window)
        self.last: float | None = None
        self.count = 0

    def tick(self, now: float) -> None:
        """Record one arrival at monotonic time ``now`` (s)."""
        if self.last is not None:
            self.intervals.append(now - self.last)
        self.last = now
        self.count += 1

    def report(self) -> str | None:
        """The two lines ros2cli prints, or None before two messages arrived."""
        if not self.intervals:
            return None
        mean = statistics.fmean(self.intervals)
        std = statistics.pstdev(self.intervals) if len(self.intervals) > 1 else 0.0
        rate = 1.0 / mean if mean > 0 else math.inf
        return (
            f"average rate: {rate:.3f}\n"
            f"\tmin: {min(self.intervals):.3f}s max: {max(self.intervals):.3f}s "
            f"std dev: {std:.5f}s window: {len(self.intervals) + 1}"
        )


def cmd_hz(node: Node, args: argparse.Namespace) -> int:
    """Print the receive rate of a topic once a second."""
    topic = normalize_topic(args.topic)
    msg_class = import_type(wait_for_topic_type(node, topic, args.timeout))
    meter = RateMeter(args.window)
    # Raw: the bytes are counted, never deserialised, so high rates are measured faithfully.
    node.create_subscription(
        msg_class, topic, lambda _raw: meter.tick(time.monotonic()), subscription_qos(node, topic), raw=True
    )

    def print_report() -> None:
        text = meter.report()
        print(text if text else "no new messages", flush=True)

    node.create_timer(1.0, print_report)
    _spin_until(node, lambda: False, args.duration)
    return 0


def cmd_nodes(node: Node, args: argparse.Namespace) -> int:
    """Print the full name of every node, sorted, hidden ones (leading '_') left out."""
    names = []
    for name, namespace in settled(node.get_node_names_and_namespaces, args.spin_time):
        if name.startswith("_") and not args.all:
            continue
        names.append(namespace.rstrip("/") + "/" + name)
    print("\n".join(sorted(names)) if names else "", end="\n" if names else "")
    return 0


def cmd_services(node: Node, args: argparse.Namespace) -> int:
    """Print every service, sorted, optionally with its type."""
    for name, types in sorted(settled(node.get_service_names_and_types, args.spin_time)):
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_topic."""
    parser = argparse.ArgumentParser(prog="kw_topic", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, handler, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(handler=handler)
        p.add_argument("--spin-time", type=float, default=2.0, help="s to wait for discovery before listing (default 2)")
        return p

    p = add("list", cmd_list, "list the topics")
    p.add_argument("-t", "--show-types", action="store_true", help="also print each topic's type")
    p = add("info", cmd_info, "print a topic's type and endpoint counts")
    p.add_argument("topic")
    p.add_argument("-v", "--verbose", action="store_true", help="print every endpoint with its node and QoS")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, help="s to wait for the topic (default 5)")
    p = add("echo", cmd_echo, "print the messages of a topic")
    p.add_argument("topic")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--once", action="store_true", help="print one message and exit")
    stop.add_argument("--count", "--times", type=int, default=None, metavar="N", help="print N messages and exit")
    p.add_argument("--csv", action="store_true", help="print each message as one row of comma-separated values")
    p.add_argument("--duration", type=float, default=None, help="exit after this many s")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, help="s to wait for the topic (default 5)")
    p = add("hz", cmd_hz, "print the receive rate of a topic")
    p.add_argument("topic")
    p.add_argument("-w", "--window", type=int, default=10000, help="window of messages for the statistics (default 10000)")
    p.add_argument("--duration", type=float, default=None, help="exit after this many s")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, help="s to wait for the topic (default 5)")
    p = add("nodes", cmd_nodes, "list the nodes")
    p.add_argument("-a", "--all", action="store_true", help="also hidden nodes (names starting with '_')")
    p = add("services", cmd_services, "list the services")
    p.add_argument("-t", "--show-types", action="store_true", help="also print each service's type")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_topic; exits 0 on Ctrl-C, 1 when a topic or type cannot be found."""
    args = build_parser().parse_args(argv)
    try:
        with tool_node("kw_topic") as node:
            return args.handler(node, args)
    except (GraphError, InterfaceError) as error:
        print(f"kw_topic: {error}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0


if __name__ == "__main__":
    sys.exit(main())
