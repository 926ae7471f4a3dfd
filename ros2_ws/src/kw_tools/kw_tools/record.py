"""kw_record: record topics to a rosbag2 bag (MCAP storage) that rosbag2, rosbags and Foxglove open.

    kw_record TOPIC [TOPIC ...] -o OUT [--duration S]
    kw_record -a -o OUT                       every topic, including those that appear later
    kw_record --info BAG                      topics, types, counts, rates and time span

OUT ending in ``.mcap`` is one MCAP file. Any other OUT is a bag folder, as ``ros2 bag record -s
mcap -o OUT`` writes it: ``OUT/OUT_0.mcap`` and ``OUT/metadata.yaml`` (OUT must not exist yet).
``--info`` reads either, and bags written by rosbag2 (any storage rosbags reads).

Format: rosbag2's MCAP storage conventions. Messages are stored as they arrived (CDR bytes, never
re-encoded), log time = reception time, publish time = the publisher's source time. Schemas are
``ros2msg`` with the full definition (dependencies after lines of '='). Each channel's metadata
holds ``offered_qos_profiles`` (the publishers' QoS, every key rosbag2 writes, in its version 9
YAML layout: policy names, durations as {sec, nsec}) and ``topic_type_hash`` (the RIHS01 hash the
graph reports). At the end a ``rosbag2`` metadata record holds ``serialized_metadata`` (the bag
information of metadata.yaml) and ``ROS_DISTRO``. The file is written with the ``mcap`` library,
not with rosbags' writer, which (rosbags 0.11.9) names a folder's file OUT/OUT.mcap instead of
OUT_0.mcap, writes no ``topic_type_hash`` in the channels nor ``ROS_DISTRO`` in the metadata
record, sets every publish time to the log time, and cannot write a single .mcap file.

Stopping: Ctrl-C (SIGINT), SIGTERM or the end of ``--duration`` stop the recording within a
second whatever the load. What the subscriptions already hold is taken and written (a drain of
bounded time, never a wait for silence), then the file is finished: summary and index, and the
folder's metadata.yaml. A summary goes to stdout; the exit code is 0. A process killed with
SIGKILL leaves an MCAP file without summary (readable by scanning, not by ``--info``).

QoS: a topic is subscribed once it has a publisher (a subscriber alone says nothing about the
QoS needed), with a QoS that matches all its publishers (reliable only if all are, transient
local only if all are, keep last 1000). When publishers come and go and the QoS needed changes,
the new subscription is created before the old one is destroyed (once the new one has matched
every publisher), and each message is written once: a message is known by its publisher's gid
and publication sequence number (rclpy's message info), and one already written is dropped.
"""
from __future__ import annotations

import argparse
import bisect
import datetime
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import rclpy
import yaml
from mcap.writer import CompressionType, Writer
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

from kw_tools.graph import (
    GraphError,
    describe_qos,
    matching_qos,
    normalize_topic,
    qos_to_dict,
    tool_node,
)
from kw_tools.interfaces import InterfaceError, import_type, message_definition

# rosbag2's metadata version whose layout the bag follows (QoS policies by name).
ROSBAG2_VERSION = 9
# The ROS distribution of the venv's packages, for the bag's ros_distro (ROS_DISTRO overrides).
ROS_DISTRO = os.environ.get("ROS_DISTRO", "kilted")
# rosbag2's MCAP chunk size (its writer's default).
CHUNK_SIZE = 768 * 1024
# Keep-last depth of the recorder's subscriptions: room for bursts while a chunk is written.
SUBSCRIPTION_DEPTH = 1000
# How often the graph is looked at for new topics and publishers (s).
DISCOVERY_PERIOD = 0.5
# The most time one round of taking messages lasts, so that a flood cannot hold off a stop (s).
TAKE_BUDGET = 0.1
# The most time the final drain lasts (s).
DRAIN_BUDGET = 0.5
# An old subscription is destroyed once its replacement matched every publisher, or after this (s).
SWITCH_TIMEOUT = 5.0


class RecordError(RuntimeError):
    """The recording cannot go on: its output cannot be written, or a named topic's type is unknown."""


# --- the bag: rosbag2's MCAP storage conventions (no ROS needed) -------------------------------


@dataclass
class BagTopic:
    """One topic of a bag being written."""

    name: str
    type_name: str
    offered_qos_profiles: list[dict[str, Any]]
    type_hash: str
    count: int = 0


class BagWriter:
    """Writes a rosbag2 bag with MCAP storage: one ``.mcap`` file, or a folder with metadata.yaml."""

    def __init__(self, output: Path) -> None:
        """Open ``output``: a file if it ends in ``.mcap``, else a folder that must not exist."""
        self.folder = None if output.suffix == ".mcap" else output
        try:
            if self.folder is not None:
                if self.folder.exists():
                    raise RecordError(f"output folder {self.folder} already exists: name a new one")
                self.folder.mkdir(parents=True)
                self.path = self.folder / f"{self.folder.name}_0.mcap"
            else:
                output.parent.mkdir(parents=True, exist_ok=True)
                self.path = output
            self._stream = open(self.path, "wb")
        except OSError as error:
            raise RecordError(f"cannot write {output}: {error.strerror or error}") from error
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE, compression=CompressionType.NONE)
        self._writer.start(profile="ros2", library="kw_record")
        self._schemas: dict[str, int] = {}
        self.topics: dict[int, BagTopic] = {}
        self.start_time: int | None = None
        self.end_time: int | None = None

    def add_topic(self, topic: BagTopic, definition: str) -> int:
        """Register a topic (and its type's ``ros2msg`` schema, once); return its channel id."""
        if topic.type_name not in self._schemas:
            self._schemas[topic.type_name] = self._writer.register_schema(
                name=topic.type_name, encoding="ros2msg", data=definition.encode())
        channel = self._writer.register_channel(
            topic=topic.name,
            message_encoding="cdr",
            schema_id=self._schemas[topic.type_name],
            metadata={
                "offered_qos_profiles": yaml.safe_dump(topic.offered_qos_profiles, sort_keys=False),
                "topic_type_hash": topic.type_hash,
            },
        )
        self.topics[channel] = topic
        return channel

    def write(self, channel: int, log_time: int, publish_time: int, data: bytes) -> None:
        """Write one message as received (CDR bytes); times in ns since the epoch."""
        topic = self.topics[channel]
        self._writer.add_message(channel_id=channel, log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=topic.count)
        topic.count += 1
        self.start_time = log_time if self.start_time is None else min(self.start_time, log_time)
        self.end_time = log_time if self.end_time is None else max(self.end_time, log_time)

    def information(self) -> dict[str, Any]:
        """The bag's ``rosbag2_bagfile_information`` (metadata.yaml), as rosbag2 writes it."""
        start = self.start_time or 0
        duration = (self.end_time or 0) - start
        count = sum(t.count for t in self.topics.values())
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type_name,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": t.offered_qos_profiles,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in self.topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the bag: the rosbag2 metadata record, summary and index; a folder's metadata.yaml."""
        information = self.information()
        self._writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(information, sort_keys=False),
            "ROS_DISTRO": ROS_DISTRO,
        })
        self._writer.finish()
        self._stream.close()
        if self.folder is not None:
            text = yaml.safe_dump({"rosbag2_bagfile_information": information}, sort_keys=False)
            (self.folder / "metadata.yaml").write_text(text)


class SequenceSet:
    """A set of integers (one publisher's sequence numbers), kept as sorted disjoint ranges:
    a publisher's messages arrive in order, so the set stays one range per gap."""

    def __init__(self) -> None:
        """An empty set."""
        self._starts: list[int] = []
        self._ends: list[int] = []

    def add(self, number: int) -> bool:
        """Add ``number``; False if it was in the set already."""
        starts, ends = self._starts, self._ends
        i = bisect.bisect_right(starts, number) - 1  # the range starting at or below number
        if i >= 0 and number <= ends[i]:
            return False
        joins_left = i >= 0 and ends[i] == number - 1
        joins_right = i + 1 < len(starts) and starts[i + 1] == number + 1
        if joins_left and joins_right:
            ends[i] = ends[i + 1]
            del starts[i + 1], ends[i + 1]
        elif joins_left:
            ends[i] = number
        elif joins_right:
            starts[i + 1] = number
        else:
            starts.insert(i + 1, number)
            ends.insert(i + 1, number)
        return True

    def ranges(self) -> list[tuple[int, int]]:
        """The set as (first, last) ranges."""
        return list(zip(self._starts, self._ends))


# --- the recorder: subscriptions that follow the graph -----------------------------------------


@dataclass
class _Subscription:
    handle: Subscription
    qos: QoSProfile
    created: float


@dataclass
class _Topic:
    name: str
    type_name: str
    msg_class: type
    channel: int
    subscriptions: list[_Subscription] = field(default_factory=list)
    written: dict[bytes, SequenceSet] = field(default_factory=dict)
    duplicates: int = 0
    unidentified: int = 0  # messages without publisher gid or sequence number (not deduplicated)


class Recorder:
    """Subscribes to topics as their publishers appear and writes every message once to a bag."""

    def __init__(self, node: Node, writer: BagWriter, topics: list[str] | None) -> None:
        """Record ``topics`` (absolute names), or every topic when ``topics`` is None."""
        self.node = node
        self.writer = writer
        self.wanted = topics
        self.topics: dict[str, _Topic] = {}
        self.skipped: dict[str, str] = {}  # topic -> why it is not recorded
        self.update()
        node.create_timer(DISCOVERY_PERIOD, self.update)

    def update(self) -> None:
        """Subscribe to wanted topics that have publishers, follow changes of the QoS they need,
        and destroy subscriptions that a replacement has taken over from."""
        for name, _types in self.node.get_topic_names_and_types():
            if (self.wanted is not None and name not in self.wanted) or name in self.skipped:
                continue
            publishers = self.node.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # wait for one: only publishers say which QoS matches
            topic = self.topics.get(name)
            if topic is None:
                self._start(name, publishers)
            else:
                self._follow(topic, publishers)
        for topic in self.topics.values():
            self._retire(topic)

    def _start(self, name: str, publishers: list) -> None:
        types = sorted({p.topic_type for p in publishers})
        try:
            if len(types) != 1:
                raise InterfaceError(f"it has {len(types)} types: {', '.join(types)}")
            type_name = types[0]
            msg_class = import_type(type_name)
            definition = message_definition(type_name)
        except InterfaceError as error:
            if self.wanted is not None:
                raise RecordError(f"cannot record {name}: {error}") from error
            self.skipped[name] = str(error)
            print(f"kw_record: not recording {name}: {error}", file=sys.stderr, flush=True)
            return
        bag_topic = BagTopic(name, type_name, [qos_to_dict(p.qos_profile) for p in publishers],
                             str(publishers[0].topic_type_hash))
        topic = _Topic(name, type_name, msg_class, self.writer.add_topic(bag_topic, definition))
        self.topics[name] = topic
        self._subscribe(topic, matching_qos([p.qos_profile for p in publishers], SUBSCRIPTION_DEPTH))

    def _follow(self, topic: _Topic, publishers: list) -> None:
        needed = matching_qos([p.qos_profile for p in publishers], SUBSCRIPTION_DEPTH)
        current = topic.subscriptions[-1].qos
        if (needed.reliability, needed.durability) != (current.reliability, current.durability):
            self._subscribe(topic, needed)

    def _subscribe(self, topic: _Topic, qos: QoSProfile) -> None:
        def on_message(data: bytes, info: dict) -> None:
            self._on_message(topic, data, info)

        handle = self.node.create_subscription(topic.msg_class, topic.name, on_message, qos, raw=True)
        change = "" if not topic.subscriptions else f" (was {describe_qos(topic.subscriptions[-1].qos)})"
        topic.subscriptions.append(_Subscription(handle, qos, time.monotonic()))
        self.node.get_logger().info(f"recording {topic.name} [{topic.type_name}] ({describe_qos(qos)}){change}")

    def _retire(self, topic: _Topic) -> None:
        """Destroy the subscriptions older than the newest once it matched every publisher."""
        if len(topic.subscriptions) < 2:
            return
        newest = topic.subscriptions[-1]
        matched = newest.handle.get_publisher_count() >= self.node.count_publishers(topic.name)
        if not matched and time.monotonic() - newest.created < SWITCH_TIMEOUT:
            return
        for old in topic.subscriptions[:-1]:
            self._take(topic, old, time.monotonic() + TAKE_BUDGET)  # what it still holds
            self.node.destroy_subscription(old.handle)
        topic.subscriptions = [newest]

    def _on_message(self, topic: _Topic, data: bytes, info: dict) -> None:
        gid, number = info.get("publisher_gid"), info.get("publication_sequence_number")
        if gid is None or number is None:
            topic.unidentified += 1
        elif not topic.written.setdefault(bytes(gid["data"]), SequenceSet()).add(number):
            topic.duplicates += 1  # taken by the old and the new subscription both
            return
        received = info["received_timestamp"]
        self.writer.write(topic.channel, received, info["source_timestamp"] or received, data)

    def _take(self, topic: _Topic, subscription: _Subscription, deadline: float) -> None:
        """Take what one subscription holds (until it is empty or ``deadline``), without waiting."""
        handle = subscription.handle
        with handle.handle:
            while time.monotonic() < deadline:
                taken = handle.handle.take_message(topic.msg_class, True)
                if taken is None:
                    return
                self._on_message(topic, *taken)

    def take_all(self, budget: float) -> None:
        """Take what every subscription holds now, for at most ``budget`` s."""
        deadline = time.monotonic() + budget
        for topic in list(self.topics.values()):
            for subscription in topic.subscriptions:
                self._take(topic, subscription, deadline)


def record(output: Path, topics: list[str] | None, duration: float | None) -> int:
    """Record until SIGINT, SIGTERM or the end of ``duration``; print a summary; return the exit code."""
    stop: list[str] = []

    def request_stop(signum: int, _frame: Any) -> None:
        stop.append(signal.Signals(signum).name)

    writer = BagWriter(output)
    recorder: Recorder | None = None
    code = 0
    started = time.monotonic()
    try:
        with tool_node("kw_record", handle_signals=False) as node:
            previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
            try:
                recorder = Recorder(node, writer, topics)
                started = time.monotonic()
                deadline = None if duration is None else started + duration
                while not stop:
                    if deadline is not None and time.monotonic() >= deadline:
                        stop.append(f"--duration {duration:g}")
                        break
                    rclpy.spin_once(node, timeout_sec=0.05)  # timers; wakes on a message
                    recorder.take_all(TAKE_BUDGET)
                recorder.take_all(DRAIN_BUDGET)  # the bounded drain
            except RecordError as error:
                print(f"kw_record: {error}", file=sys.stderr, flush=True)
                stop.append("an error")
                code = 1
            finally:
                for sig, handler in previous.items():
                    signal.signal(sig, handler)
    finally:
        elapsed = time.monotonic() - started
        writer.close()
    _print_summary(writer, recorder, stop[0] if stop else "an error", elapsed)
    return code


def _print_summary(writer: BagWriter, recorder: Recorder | None, reason: str, elapsed: float) -> None:
    total = sum(t.count for t in writer.topics.values())
    where = writer.folder if writer.folder is not None else writer.path
    lines = [f"kw_record: stopped by {reason} after {elapsed:.3f} s: "
             f"{total} messages on {len(writer.topics)} topics in {where}"]
    width = max((len(t.name) for t in writer.topics.values()), default=0)
    for topic in sorted(writer.topics.values(), key=lambda t: t.name):
        lines.append(f"  {topic.name:<{width}}  {topic.count:>8}  {topic.type_name}")
    if recorder is not None:
        for topic in recorder.topics.values():
            if topic.duplicates:
                lines.append(f"  {topic.name}: {topic.duplicates} messages taken twice while its QoS changed, written once")
            if topic.unidentified:
                lines.append(f"  {topic.name}: {topic.unidentified} messages without publisher gid or sequence "
                             "number (the middleware gave none): not checked for duplicates")
        lines += [f"  not recorded: {name}: {why}" for name, why in sorted(recorder.skipped.items())]
        if recorder.wanted is not None:
            lines += [f"  never published: {name}" for name in recorder.wanted if name not in recorder.topics]
    print("\n".join(lines), flush=True)


# --- --info --------------------------------------------------------------------------------------


def _format_time(ns: int) -> str:
    stamp = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
    return f"{stamp:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} ({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})"


def open_bag(path: Path):
    """A rosbags reader, open, of a bag folder or a single .mcap file; RecordError naming the
    path if it is missing or unreadable (e.g. a recording killed before its summary was written)."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    if not path.exists():
        raise RecordError(f"no bag {path}")
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError) as error:
        raise RecordError(f"cannot read the bag {path}: {error} "
                          "(an MCAP file without summary was not closed: was its recorder killed?)") from error
    return reader


def info(path: Path) -> int:
    """Print a summary of a bag (folder or .mcap) in the layout of ``ros2 bag info``, with rates."""
    reader = open_bag(path)
    try:
        spans: dict[int, list[int]] = {}  # per connection: first and last log time
        for connection, stamp, _data in reader.messages():
            span = spans.setdefault(connection.id, [stamp, stamp])
            span[1] = stamp
        files = [path]
        if path.is_dir():
            metadata = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
            files = [path / Path(name).name for name in metadata["relative_file_paths"]]
        size = sum(f.stat().st_size for f in files if f.exists())
        lines = [
            f"Files:             {', '.join(f.name for f in files)}",
            f"Bag size:          {size / 1024:.1f} KiB",
            f"Storage id:        {'mcap' if all(f.suffix == '.mcap' for f in files) else 'sqlite3'}",
            f"Duration:          {max(reader.duration - 1, 0) / 1e9:.9f}s" if reader.message_count else "Duration:          0s",
        ]
        if reader.message_count:
            lines += [f"Start:             {_format_time(reader.start_time)}",
                      f"End:               {_format_time(reader.end_time - 1)}"]
        lines.append(f"Messages:          {reader.message_count}")
        label = "Topic information: "
        for connection in sorted(reader.connections, key=lambda c: c.topic):
            count = connection.msgcount
            first, last = spans.get(connection.id, (0, 0))
            rate = f"{(count - 1) * 1e9 / (last - first):.1f} Hz" if count > 1 and last > first else "n/a"
            lines.append(f"{label}Topic: {connection.topic} | Type: {connection.msgtype} | Count: {count} | "
                         f"Rate: {rate} | Serialization Format: {connection.ext.serialization_format}")
            label = " " * len(label)
    finally:
        reader.close()
    print("\n".join(lines))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_record."""
    parser = argparse.ArgumentParser(prog="kw_record", description=__doc__.split("\n\n")[0])
    parser.add_argument("topics", nargs="*", help="topics to record")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic, also those that appear later")
    parser.add_argument("-o", "--output", type=Path,
                        help="FILE.mcap: one MCAP file; any other name: a bag folder (OUT/OUT_0.mcap, metadata.yaml)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many s")
    parser.add_argument("--info", type=Path, metavar="BAG", help="summarise a bag (folder or .mcap file) and exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_record."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.info is not None:
            return info(args.info)
        if args.output is None:
            parser.error("-o/--output is required to record")
        if not args.all and not args.topics:
            parser.error("name the topics to record, or -a for all")
        if args.duration is not None and args.duration <= 0:
            parser.error(f"--duration must be > 0, not {args.duration:g}")
        topics = None if args.all else [normalize_topic(t) for t in args.topics]
        return record(args.output, topics, args.duration)
    except (RecordError, GraphError, InterfaceError) as error:
        print(f"kw_record: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
