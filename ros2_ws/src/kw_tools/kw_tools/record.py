"""kw_record: record topics to an MCAP file that rosbag2 and Foxglove open, and summarise one.

    kw_record TOPIC [TOPIC ...] -o FILE.mcap [--duration S]
    kw_record -a -o FILE.mcap                 every topic, including those that appear later
    kw_record --info FILE.mcap                topics, types, counts, rates and time span

Messages are stored as they arrive on the wire (CDR bytes, never re-encoded), with the full
``ros2msg`` definition of each type as its schema, and each channel's publisher QoS in its
metadata, as rosbag2's MCAP storage writes them. Ctrl-C (SIGINT) or SIGTERM stops the recording
cleanly: what the subscriptions still hold is written before the file is closed.
"""
from __future__ import annotations

import argparse
import datetime
import signal
import sys
import time
from pathlib import Path
from typing import Sequence

import rclpy
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from kw_tools.graph import GraphError, normalize_topic, subscription_qos, tool_node, topic_types
from kw_tools.interfaces import InterfaceError, import_type, message_definition

# After a stop, the recorder keeps taking messages until none arrived for this long (s).
DRAIN_QUIET_TIME = 0.3
# How often the graph is looked at for topics that appeared since (s).
DISCOVERY_PERIOD = 0.5


def _qos_metadata(node: Node, topic: str) -> str:
    """The publishers' QoS in the YAML form rosbag2 keeps under ``offered_qos_profiles``."""
    profiles = []
    for info in node.get_publishers_info_by_topic(topic):
        qos = info.qos_profile
        profiles.append(
            {
                "history": qos.history.value,
                "depth": qos.depth,
                "reliability": qos.reliability.value,
                "durability": qos.durability.value,
                "liveliness": qos.liveliness.value,
            }
        )
    return yaml.safe_dump(profiles, sort_keys=False)


class Recorder:
    """Subscribes to topics as they appear and writes every message to an MCAP writer."""

    def __init__(self, node: Node, writer: Writer, topics: list[str] | None) -> None:
        """Record ``topics`` (absolute names), or every topic when ``topics`` is None."""
        self.node = node
        self.writer = writer
        self.wanted = topics
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.received = 0
        self._subscriptions = []
        self.subscribe_new_topics()
        node.create_timer(DISCOVERY_PERIOD, self.subscribe_new_topics)

    def subscribe_new_topics(self) -> None:
        """Subscribe to every wanted topic that is in the graph and not yet recorded."""
        for topic, types in topic_types(self.node).items():
            if topic in self.channels or (self.wanted is not None and topic not in self.wanted):
                continue
            if len(types) != 1:
                self.node.get_logger().warning(f"not recording {topic}: it has {len(types)} types {types}")
                continue
            try:
                self._subscribe(topic, types[0])
            except InterfaceError as error:
                self.node.get_logger().warning(f"not recording {topic}: {error}")

    def _subscribe(self, topic: str, type_name: str) -> None:
        msg_class = import_type(type_name)
        if type_name not in self.schemas:
            self.schemas[type_name] = self.writer.register_schema(
                name=type_name, encoding="ros2msg", data=message_definition(type_name).encode()
            )
        channel = self.writer.register_channel(
            topic=topic,
            message_encoding="cdr",
            schema_id=self.schemas[type_name],
            metadata={"offered_qos_profiles": _qos_metadata(self.node, topic)},
        )
        self.channels[topic] = channel
        self.counts[topic] = 0
        qos = subscription_qos(self.node, topic, depth=1000)

        def on_message(data: bytes, info) -> None:
            received = info["received_timestamp"]
            self.writer.add_message(
                channel_id=channel,
                log_time=received,
                data=data,
                publish_time=info["source_timestamp"] or received,
                sequence=self.counts[topic],
            )
            self.counts[topic] += 1
            self.received += 1

        self._subscriptions.append(self.node.create_subscription(msg_class, topic, on_message, qos, raw=True))
        reliability = "reliable" if qos.reliability == ReliabilityPolicy.RELIABLE else "best effort"
        latched = ", transient local" if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else ""
        self.node.get_logger().info(f"recording {topic} [{type_name}] ({reliability}{latched})")

    def drain(self) -> None:
        """Take what the subscriptions still hold, until nothing came for ``DRAIN_QUIET_TIME``."""
        quiet_since = time.monotonic()
        while time.monotonic() - quiet_since < DRAIN_QUIET_TIME:
            before = self.received
            rclpy.spin_once(self.node, timeout_sec=0.02)
            if self.received != before:
                quiet_since = time.monotonic()


def record(output: Path, topics: list[str] | None, duration: float | None) -> int:
    """Record until SIGINT, SIGTERM or the end of ``duration``; return the exit code."""
    stop_requested = False

    def request_stop(_signum, _frame) -> None:
        nonlocal stop_requested
        stop_requested = True

    output.parent.mkdir(parents=True, exist_ok=True)
    with open(output, "wb") as stream, tool_node("kw_record", handle_signals=False) as node:
        signal.signal(signal.SIGINT, request_stop)
        signal.signal(signal.SIGTERM, request_stop)
        writer = Writer(stream)
        writer.start(profile="ros2", library="kw_record")
        recorder = Recorder(node, writer, topics)
        deadline = None if duration is None else time.monotonic() + duration
        while not stop_requested and (deadline is None or time.monotonic() < deadline):
            rclpy.spin_once(node, timeout_sec=0.05)
        recorder.drain()
        writer.finish()
        total = sum(recorder.counts.values())
        node.get_logger().info(f"wrote {total} messages on {len(recorder.counts)} topics to {output}")
    return 0


def _format_time(ns: int) -> str:
    stamp = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
    return f"{stamp:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} ({ns / 1e9:.9f})"


def info(path: Path) -> int:
    """Print a summary of an MCAP file in the layout of ``ros2 bag info``, with rates."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            print(f"kw_record: {path} has no summary section (was the recording stopped cleanly?)", file=sys.stderr)
            return 1
        # Per-topic first and last log times, for each topic's own rate.
        spans: dict[int, list[int]] = {}
        for _schema, channel, message in reader.iter_messages():
            span = spans.setdefault(channel.id, [message.log_time, message.log_time])
            span[1] = message.log_time
    stats = summary.statistics
    span_ns = max(stats.message_end_time - stats.message_start_time, 0)
    span = span_ns / 1e9
    size = path.stat().st_size
    lines = [
        f"Files:             {path.name}",
        f"Bag size:          {size / 1024:.1f} KiB",
        "Storage id:        mcap",
        f"Duration:          {span:.9f}s",
    ]
    if stats.message_count:
        lines += [f"Start:             {_format_time(stats.message_start_time)}",
                  f"End:               {_format_time(stats.message_end_time)}"]
    lines.append(f"Messages:          {stats.message_count}")
    label = "Topic information: "
    for channel_id, channel in sorted(summary.channels.items(), key=lambda item: item[1].topic):
        count = stats.channel_message_counts.get(channel_id, 0)
        schema = summary.schemas.get(channel.schema_id)
        first, last = spans.get(channel_id, (0, 0))
        rate = f"{(count - 1) * 1e9 / (last - first):.1f} Hz" if count > 1 and last > first else "n/a"
        lines.append(
            f"{label}Topic: {channel.topic} | Type: {schema.name if schema else '?'} | Count: {count} | "
            f"Rate: {rate} | Serialization Format: {channel.message_encoding}"
        )
        label = " " * len(label)
    print("\n".join(lines))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_record."""
    parser = argparse.ArgumentParser(prog="kw_record", description=__doc__.split("\n\n")[0])
    parser.add_argument("topics", nargs="*", help="topics to record")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic, also those that appear later")
    parser.add_argument("-o", "--output", type=Path, help="the MCAP file to write")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many s")
    parser.add_argument("--info", type=Path, metavar="FILE", help="summarise an MCAP file and exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_record."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.info is not None:
        return info(args.info)
    if args.output is None:
        parser.error("-o/--output FILE.mcap is required to record")
    if not args.all and not args.topics:
        parser.error("name the topics to record, or -a for all")
    topics = None if args.all else [normalize_topic(t) for t in args.topics]
    try:
        return record(args.output, topics, args.duration)
    except (GraphError, InterfaceError, OSError) as error:
        print(f"kw_record: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
