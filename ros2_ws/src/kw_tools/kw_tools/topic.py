"""kw_topic: topic introspection on rclpy's graph API, for hosts without ros2cli.

Subcommands, flags and output follow ``ros2 topic`` so that habits carry over:

    kw_topic list [-t]                      topics (with their types)
    kw_topic info TOPIC [-v]                type, publisher and subscription counts (endpoints)
    kw_topic type TOPIC                     the topic's type
    kw_topic find TYPE [-c]                 topics of a type (their count)
    kw_topic echo TOPIC [TYPE] [--once] [--field F] [--csv] ...
    kw_topic pub TOPIC TYPE [VALUES] [--once | --times N] [--rate HZ]
    kw_topic hz TOPIC [--window N]          receive rate, printed each second
    kw_topic bw TOPIC [--window N]          bandwidth, printed each second
    kw_topic delay TOPIC [--window N]       age of header.stamp on arrival, printed each second

``--timeout S`` is ros2cli's: exit after S seconds (echo, hz, bw, delay). Differences from
ros2cli: a topic that has not appeared by then is an error (exit code 1, the topic named);
``echo --once`` that received nothing is an error too; ``--count N`` stops echo after N
messages; ``--csv`` quotes a cell (RFC 4180) that holds a comma, a quote, a line break or white
space at an end, so that every row reads back equal; the YAML of echo reads back equal with any
YAML parser (non-ASCII characters escaped).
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
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSPresetProfiles, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from kw_tools.graph import (
    GraphError,
    add_verb,
    matching_qos,
    normalize_topic,
    run_tool,
    settled,
    topic_types,
    wait_for_topic_type,
)
from kw_tools.interfaces import (
    InterfaceError,
    flatten,
    import_type,
    message_from_yaml,
    select_field,
    stamp_now,
    to_plain,
)

# ros2 topic echo's default truncation of strings and sequences.
DEFAULT_TRUNCATE_LENGTH = 128


def cmd_list(node: Node, args: argparse.Namespace) -> int:
    """Print every topic, sorted, optionally with its type."""
    for name, types in sorted(settled(node, lambda: topic_types(node), args.spin_time).items()):
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def cmd_type(node: Node, args: argparse.Namespace) -> int:
    """Print the type(s) of a topic, one a line."""
    topic = normalize_topic(args.topic)
    types = settled(node, lambda: topic_types(node), args.spin_time).get(topic)
    if not types:
        raise GraphError(f"unknown topic {topic}")
    print("\n".join(types))
    return 0


def cmd_find(node: Node, args: argparse.Namespace) -> int:
    """Print the topics of a type (or their count)."""
    found = sorted(name for name, types in settled(node, lambda: topic_types(node), args.spin_time).items()
                   if args.topic_type in types)
    print(len(found) if args.count_topics else "\n".join(found), end="\n" if found or args.count_topics else "")
    return 0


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
    """Print a topic's type and its publisher and subscription counts (and endpoints, as rclpy's
    TopicEndpointInfo prints itself, which is what ros2cli prints)."""
    topic = normalize_topic(args.topic)
    type_name = wait_for_topic_type(node, topic, args.timeout)
    publishers, subscriptions = _endpoints(node, topic, args.timeout)
    line_end = "\n\n" if args.verbose else "\n"
    print(f"Type: {type_name}", end=line_end)
    for label, endpoints in (("Publisher", publishers), ("Subscription", subscriptions)):
        print(f"{label} count: {len(endpoints)}", end=line_end)
        if args.verbose:
            for endpoint in endpoints:
                print(endpoint, end=line_end)
    return 0


def _spin_until(node: Node, done: Callable[[], bool], deadline: float | None) -> None:
    while rclpy.ok() and not done():
        if deadline is not None and time.monotonic() >= deadline:
            return
        rclpy.spin_once(node, timeout_sec=0.05)


def _deadline(args: argparse.Namespace) -> float | None:
    return None if args.timeout is None else time.monotonic() + args.timeout


def _remaining(deadline: float | None) -> float | None:
    return None if deadline is None else max(0.0, deadline - time.monotonic())


# How long to wait for a topic's first publisher to be discovered when only its subscriptions
# are known yet (its type comes from either).
PUBLISHER_WAIT = 3.0


def qos_from_args(node: Node, topic: str, args: argparse.Namespace, depth: int = 100) -> QoSProfile:
    """The subscription QoS: ros2cli's preset and overrides when any is given, else one that
    matches every publisher of the topic (:func:`kw_tools.graph.matching_qos`), once one is seen:
    a latched topic's publisher must be known, or its last message is missed."""
    if args.qos_profile is None and args.qos_reliability is None and args.qos_durability is None:
        deadline = time.monotonic() + PUBLISHER_WAIT
        while not node.get_publishers_info_by_topic(topic) and time.monotonic() < deadline:
            time.sleep(0.05)
        return matching_qos([p.qos_profile for p in node.get_publishers_info_by_topic(topic)], depth)
    return qos_profile(args.qos_profile or "sensor_data", args)


def qos_profile(preset: str, args: argparse.Namespace) -> QoSProfile:
    """A preset by its short key with the reliability, durability and depth that ``args`` override."""
    profile = QoSPresetProfiles.get_from_short_key(preset)
    if args.qos_reliability:
        profile.reliability = ReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_durability:
        profile.durability = DurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_depth is not None:
        profile.depth = args.qos_depth
    elif profile.durability == DurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
        profile.depth = 1
    return profile


def cmd_echo(node: Node, args: argparse.Namespace) -> int:
    """Print each message of a topic (or one field of it), as YAML documents or as CSV rows."""
    topic = normalize_topic(args.topic)
    deadline = _deadline(args)
    msg_class = import_type(args.message_type or wait_for_topic_type(node, topic, _remaining(deadline)))
    if args.field is not None:
        select_field(msg_class(), args.field)  # a misspelt field is refused before any message
    limit = 1 if args.once else args.count
    options = dict(truncate_length=None if args.full_length else args.truncate_length,
                   no_arr=args.no_arr, no_str=args.no_str)
    received = 0

    def on_message(msg) -> None:
        nonlocal received
        if limit is not None and received >= limit:
            return
        received += 1
        value = msg if args.field is None else select_field(msg, args.field)
        print(echo_csv_row(value, **options) if args.csv else echo_yaml_document(value, **options), flush=True)

    node.create_subscription(msg_class, topic, on_message, qos_from_args(node, topic, args))
    _spin_until(node, lambda: limit is not None and received >= limit, deadline)
    if limit is not None and received < limit:
        raise GraphError(f"{received} of {limit} messages received on {topic} within {args.timeout:g} s")
    return 0


def echo_yaml_document(value: Any, **options: Any) -> str:
    """A message as ``echo`` prints it: a YAML mapping in field order, then the ``---`` line; a
    field that is not a message (``--field``) as its plain value. ``options`` are
    :func:`kw_tools.interfaces.to_plain`'s.

    Any string reads back equal with a YAML parser (``yaml.safe_load_all`` on the output):
    PyYAML quotes what a plain scalar would lose, and escapes non-ASCII characters (with them
    unescaped, as ros2cli prints, PyYAML turns a NEL, U+0085, into a space)."""
    plain = to_plain(value, **options)
    if not isinstance(plain, (dict, list)):
        # A scalar document: PyYAML would end it with "...", ros2cli prints it bare.
        text = yaml.safe_dump(plain, width=1000)
        return text.removesuffix("...\n").rstrip("\n") + "\n---"
    return yaml.safe_dump(plain, sort_keys=False, default_flow_style=False, width=1000) + "---"


def echo_csv_row(msg: Any, **options: Any) -> str:
    """A message as ``echo --csv`` prints it: its leaves in field order (arrays expanded), one row;
    ``options`` are :func:`kw_tools.interfaces.to_plain`'s.

    Cells are quoted as in RFC 4180 only where needed (ros2cli quotes none): see :func:`_csv_cell`."""
    cells = [_csv_cell(v) for v in flatten(to_plain(msg, **options))]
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


class BandwidthMeter:
    """Received bytes over a window of the most recent messages, as ``ros2 topic bw`` counts them."""

    def __init__(self, window: int) -> None:
        """Keep the last ``window`` messages' arrival times and sizes."""
        self.times: deque[float] = deque(maxlen=window)
        self.sizes: deque[int] = deque(maxlen=window)

    def tick(self, now: float, size: int) -> None:
        """Record one message of ``size`` bytes (serialised) arriving at monotonic time ``now`` (s)."""
        self.times.append(now)
        self.sizes.append(size)

    def report(self, now: float) -> str | None:
        """ros2cli's two lines: bytes per second from the window's first arrival to ``now``, the
        messages counted and their sizes; None before two messages arrived."""
        if len(self.times) < 2 or now <= self.times[0]:
            return None
        total = sum(self.sizes)
        rate = total / (now - self.times[0])
        unit = _bytes_unit(rate)
        return (f"{unit(rate)}/s from {len(self.sizes)} messages\n"
                f"\tMessage size mean: {unit(total / len(self.sizes))} min: {unit(min(self.sizes))} "
                f"max: {unit(max(self.sizes))}")


def _bytes_unit(rate: float) -> Callable[[float], str]:
    """ros2cli's unit for a bandwidth (and, for consistency, the sizes next to it): B, KB, MB (10^3)."""
    if rate < 1000:
        return lambda n: f"{n:.0f} B"
    if rate < 1_000_000:
        return lambda n: f"{n / 1000:.2f} KB"
    return lambda n: f"{n / 1e6:.2f} MB"


class DelayMeter:
    """Delays of header stamps behind the receiver's clock over a window, as ``ros2 topic delay``."""

    def __init__(self, window: int) -> None:
        """Keep the last ``window`` delays."""
        self.delays: deque[int] = deque(maxlen=window)
        self.new = False

    def add(self, delay_ns: int) -> None:
        """Record one message's delay (receive time minus header.stamp), ns."""
        self.delays.append(delay_ns)
        self.new = True

    def report(self) -> str | None:
        """ros2cli's two lines (seconds), "no new messages" when none came since the last report,
        None before the first."""
        if not self.delays:
            return None
        if not self.new:
            return "no new messages"
        self.new = False
        values = [d * 1e-9 for d in self.delays]
        return (f"average delay: {statistics.fmean(values):.3f}\n"
                f"\tmin: {min(values):.3f}s max: {max(values):.3f}s std dev: {statistics.pstdev(values):.5f}s "
                f"window: {len(values)}")


def _monitor(node: Node, args: argparse.Namespace, raw: bool, on_message: Callable[[Any], None],
             report: Callable[[], str | None], banner: str | None = None) -> int:
    """Subscribe, then print ``report()`` once a second until --timeout (hz, bw, delay)."""
    topic = normalize_topic(args.topic)
    deadline = _deadline(args)
    msg_class = import_type(wait_for_topic_type(node, topic, _remaining(deadline)))
    if not raw and not hasattr(msg_class(), "header"):
        raise InterfaceError(f"topic {topic}'s type {msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__} "
                             "has no header to take a stamp from")
    node.create_subscription(msg_class, topic, on_message, qos_from_args(node, topic, args), raw=raw)
    if banner:
        print(banner, flush=True)

    def print_report() -> None:
        text = report()
        if text:
            print(text, flush=True)

    node.create_timer(1.0, print_report)
    _spin_until(node, lambda: False, deadline)
    return 0


def cmd_hz(node: Node, args: argparse.Namespace) -> int:
    """Print the receive rate of a topic once a second."""
    meter = RateMeter(args.window)
    # Raw: the bytes are counted, never deserialised, so high rates are measured faithfully.
    return _monitor(node, args, True, lambda _raw: meter.tick(time.monotonic()),
                    lambda: meter.report() or "no new messages")


def cmd_bw(node: Node, args: argparse.Namespace) -> int:
    """Print the bandwidth a topic uses once a second."""
    meter = BandwidthMeter(args.window)
    return _monitor(node, args, True, lambda raw: meter.tick(time.monotonic(), len(raw)),
                    lambda: meter.report(time.monotonic()), banner=f"Subscribed to [{normalize_topic(args.topic)}]")


def cmd_delay(node: Node, args: argparse.Namespace) -> int:
    """Print how old each message's header.stamp is on arrival, once a second."""
    meter = DelayMeter(args.window)
    clock = node.get_clock()
    return _monitor(node, args, False,
                    lambda msg: meter.add((clock.now() - Time.from_msg(msg.header.stamp)).nanoseconds),
                    meter.report)


def cmd_pub(node: Node, args: argparse.Namespace) -> int:
    """Publish a message built from YAML values: once, N times, or until Ctrl-C, at --rate Hz."""
    topic = normalize_topic(args.topic)
    msg_class = import_type(args.message_type)
    now_fields: list[list[str]] = []
    msg = message_from_yaml(msg_class, args.values, "VALUES", now_fields)
    times = 1 if args.once else args.times
    profile = qos_profile(args.qos_profile or "system_default", args)
    publisher = node.create_publisher(msg_class, topic, profile)
    wait_for = args.wait_matching_subscriptions
    if wait_for is None:
        wait_for = 1 if times else 0
    if wait_for:
        print(f"Waiting for at least {wait_for} matching subscription(s)...", flush=True)
        deadline = None if args.max_wait_time_secs is None else time.monotonic() + args.max_wait_time_secs
        while publisher.get_subscription_count() < wait_for:
            if deadline is not None and time.monotonic() >= deadline:
                raise GraphError(f"fewer than {wait_for} subscriptions of {topic} matched within "
                                 f"{args.max_wait_time_secs:g} s")
            rclpy.spin_once(node, timeout_sec=0.05)
    print("publisher: beginning loop", flush=True)
    count = 0

    def publish() -> None:
        nonlocal count
        if times and count >= times:
            return
        count += 1
        if now_fields:
            stamp_now(msg, now_fields, node.get_clock().now().to_msg())
        if args.print and count % args.print == 0:
            print(f"publishing #{count}: {msg!r}\n", flush=True)
        publisher.publish(msg)

    publish()
    node.create_timer(1.0 / args.rate, publish)
    _spin_until(node, lambda: bool(times) and count >= times, None)
    # The last message reaches the wire (and, reliable, its subscribers) before the process exits.
    if profile.reliability == ReliabilityPolicy.RELIABLE:
        publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
    else:
        time.sleep(0.1)
    return 0


def _positive(kind: type) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{text} must be greater than zero")
        return value
    return parse


def _add_qos(parser: argparse.ArgumentParser, action: str, default: str) -> None:
    """ros2cli's QoS options: a preset and overrides of it."""
    parser.add_argument("--qos-profile", choices=QoSPresetProfiles.short_keys(), default=None,
                        help=f"QoS preset to {action} with (default: {default})")
    parser.add_argument("--qos-reliability", choices=["reliable", "best_effort", "system_default"],
                        help="overrides the preset's reliability")
    parser.add_argument("--qos-durability", choices=["volatile", "transient_local", "system_default"],
                        help="overrides the preset's durability")
    parser.add_argument("--qos-depth", type=int, metavar="N", help="overrides the preset's queue depth")


def _add_timeout(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--timeout", type=_positive(float), default=None, metavar="S",
                        help="exit after S seconds (an error if the topic has not appeared by then)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_topic."""
    parser = argparse.ArgumentParser(prog="kw_topic", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = add_verb(sub, "list", cmd_list, "list the topics")
    p.add_argument("-t", "--show-types", action="store_true", help="also print each topic's type")
    p = add_verb(sub, "info", cmd_info, "print a topic's type and endpoint counts")
    p.add_argument("topic")
    p.add_argument("-v", "--verbose", action="store_true", help="print every endpoint with its node and QoS")
    p.add_argument("--timeout", type=_positive(float), default=5.0, metavar="S",
                   help="s to wait for the topic (default 5)")
    p = add_verb(sub, "type", cmd_type, "print a topic's type")
    p.add_argument("topic")
    p = add_verb(sub, "find", cmd_find, "list the topics of a type")
    p.add_argument("topic_type", help="e.g. kw_msgs/msg/GaitEvent")
    p.add_argument("-c", "--count-topics", action="store_true", help="print only the number of topics")
    p = add_verb(sub, "echo", cmd_echo, "print the messages of a topic")
    p.add_argument("topic")
    p.add_argument("message_type", nargs="?", help="the type, if the topic is not published yet")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--once", action="store_true", help="print one message and exit")
    stop.add_argument("--count", type=_positive(int), default=None, metavar="N", help="print N messages and exit")
    p.add_argument("--field", help="print only this field ('.' between sub-fields, e.g. header.stamp)")
    p.add_argument("--csv", action="store_true", help="print each message as one row of comma-separated values")
    p.add_argument("-l", "--truncate-length", type=int, default=DEFAULT_TRUNCATE_LENGTH, metavar="N",
                   help=f"cut strings and sequences after N items, with '...' (default {DEFAULT_TRUNCATE_LENGTH})")
    p.add_argument("-f", "--full-length", action="store_true", help="never cut strings and sequences")
    p.add_argument("--no-arr", action="store_true", help="print array fields as their type and length only")
    p.add_argument("--no-str", action="store_true", help="print string fields as their length only")
    _add_qos(p, "subscribe", "one that matches every publisher")
    _add_timeout(p)
    p = add_verb(sub, "pub", cmd_pub, "publish a message built from YAML values")
    p.add_argument("topic")
    p.add_argument("message_type", help="e.g. std_msgs/msg/String")
    p.add_argument("values", nargs="?", default="{}",
                   help="the fields in YAML (e.g. '{data: hello}'); a builtin_interfaces/Time field may be 'now'")
    p.add_argument("-r", "--rate", type=_positive(float), default=1.0, metavar="HZ", help="publishing rate (default 1)")
    p.add_argument("-p", "--print", type=int, default=1, metavar="N", help="print every N-th message (0: none)")
    count = p.add_mutually_exclusive_group()
    count.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    count.add_argument("-t", "--times", type=_positive(int), default=0, metavar="N",
                       help="publish N messages and exit")
    p.add_argument("-w", "--wait-matching-subscriptions", type=int, default=None, metavar="N",
                   help="wait for N matching subscriptions first (default 1 with --once or --times, else 0)")
    p.add_argument("--max-wait-time-secs", type=_positive(float), default=None, metavar="S",
                   help="give up waiting for subscriptions after S seconds (an error)")
    _add_qos(p, "publish", "system_default")
    for name, handler, text, window in (("hz", cmd_hz, "print the receive rate of a topic", 10000),
                                        ("bw", cmd_bw, "print the bandwidth a topic uses", 100),
                                        ("delay", cmd_delay, "print the delay of a topic's header stamps", 10000)):
        p = add_verb(sub, name, handler, text)
        p.add_argument("topic")
        p.add_argument("-w", "--window", type=_positive(int), default=window,
                       help=f"window of messages for the statistics (default {window})")
        _add_qos(p, "subscribe", "one that matches every publisher")
        _add_timeout(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_topic; exits 0 on Ctrl-C, 1 when a topic, type or value is wrong."""
    return run_tool("kw_topic", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
