"""kw_record writes an MCAP file that an independent decoder (mcap-ros2-support) reads back whole."""
from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from harness import wait_until
from samples import sample_message

PUBLISHER = str(Path(__file__).resolve().parent / "peers" / "publisher.py")
STREAMS = [  # type, topic, count, rate (Hz)
    ("sensor_msgs/msg/JointState", "/joint_states", 300, 300.0),
    ("kw_msgs/msg/GaitEvent", "/walker/events", 40, 40.0),
    ("kw_msgs/msg/WalkerState", "/walker/state", 100, 100.0),
]

pytestmark = pytest.mark.ros


def _decoded_value(value):
    """A field value of mcap_ros2's dynamic message as plain Python (it has its own classes)."""
    if hasattr(value, "__slots__") and not isinstance(value, (list, tuple, str, bytes)):
        return {k: _decoded_value(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, (list, tuple)):
        return [_decoded_value(v) for v in value]
    return value


def _plain(msg) -> dict:
    """A rclpy message as plain Python, for comparison with the decoder's view."""
    from kw_tools.interfaces import to_plain

    return to_plain(msg)


def test_record_then_decode_independently(processes, ros_client, tmp_path):
    import importlib

    bag = tmp_path / "run.mcap"
    recorder = processes.start("kw_record", "kw_record", *[t for _, t, _, _ in STREAMS], "-o", str(bag))
    publishers = []
    for seed, (type_name, topic, count, rate) in enumerate(STREAMS):
        publishers.append(processes.start(
            f"publisher_{seed}", sys.executable, PUBLISHER, type_name, topic, "--rate", str(rate),
            "--count", str(count), "--wait-subscribers", "1", "--seed", str(1000 * seed)))
    for pub in publishers:
        wait_until(lambda: not pub.running(), 60.0, f"{pub.name} to publish everything")
        assert re.search(r"published (\d+) in", pub.log()), pub.log()
    recorder.stop_and_check()  # SIGINT: what is still buffered must reach the file

    with open(bag, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        decoded: dict[str, list] = {}
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            decoded.setdefault(channel.topic, []).append((message.log_time, ros_msg))
    assert "MSG: std_msgs/Header" in schemas["kw_msgs/msg/GaitEvent"].data.decode()
    assert "MSG: builtin_interfaces/Time" in schemas["sensor_msgs/msg/JointState"].data.decode()

    for seed, (type_name, topic, count, _rate) in enumerate(STREAMS):
        package, kind, name = type_name.split("/")
        msg_class = getattr(importlib.import_module(f"{package}.{kind}"), name)
        got = decoded.get(topic, [])
        assert len(got) == count, f"{topic}: {len(got)} of {count} messages in the file"
        times = [t for t, _ in got]
        assert times == sorted(times), f"{topic}: messages out of order"
        for k, (_t, ros_msg) in enumerate(got):
            expected = _plain(sample_message(msg_class, 1000 * seed + k))
            actual = _decoded_value(ros_msg)
            assert _equal(expected, actual), (
                f"{topic} message {k} differs:\nexpected {expected}\nactual   {actual}")

    info = processes.run("kw_record", "--info", str(bag))
    assert info.returncode == 0, info.stderr
    for type_name, topic, count, rate in STREAMS:
        line = next(l for l in info.stdout.splitlines() if f"Topic: {topic} " in l)
        assert f"Type: {type_name} | Count: {count} |" in line
        measured = float(re.search(r"Rate: ([\d.]+) Hz", line).group(1))
        assert measured == pytest.approx(rate, rel=0.2)
    total = int(re.search(r"Messages:\s+(\d+)", info.stdout).group(1))
    assert total >= sum(c for _, _, c, _ in STREAMS)


def _equal(expected, actual) -> bool:
    """Deep equality of plain values, floats compared exactly (the bytes are never re-encoded)."""
    if isinstance(expected, dict):
        return isinstance(actual, dict) and expected.keys() <= actual.keys() and all(
            _equal(v, actual[k]) for k, v in expected.items())
    if isinstance(expected, list):
        return len(expected) == len(list(actual)) and all(_equal(e, a) for e, a in zip(expected, actual))
    return expected == actual
