"""kw_topic against a publisher that the test starts: list, info, echo (YAML and CSV), hz."""
from __future__ import annotations

import csv
import io
import re
import sys
from pathlib import Path

import pytest
import yaml

from samples import sample_message

PUBLISHER = str(Path(__file__).resolve().parent / "peers" / "publisher.py")

pytestmark = pytest.mark.ros
# Discovery of an existing publisher by a new process takes up to ~3 s here now and then.
SPIN = ("--spin-time", "4")


def seed_by_stamp(msg_class, count: int = 5000) -> dict[int, int]:
    """The seed of each sample, by its header.stamp.sec (unique for these seeds)."""
    return {sample_message(msg_class, s).header.stamp.sec: s for s in range(count)}


def gait_event_row(msg) -> list[str]:
    """A GaitEvent's CSV row as ros2cli's --csv writes it: fields in definition order, arrays expanded."""
    values = [msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id, msg.type, msg.leg_pair,
              msg.step_index, *msg.q, *msg.dq_pre, *msg.dq_post, msg.energy_lost, msg.reason]
    return [str(float(v)) if isinstance(v, float) or hasattr(v, "dtype") else str(v) for v in values]


def test_list_info_echo(processes, ros_client):
    from kw_msgs.msg import GaitEvent

    pub = processes.start("publisher", sys.executable, PUBLISHER, "kw_msgs/msg/GaitEvent", "/walker/events", "--rate", "20", "--seed", "0")
    ros_client.wait_for_topics(["/walker/events"])

    listed = processes.run("kw_topic", "list", "-t", *SPIN)
    assert listed.returncode == 0, listed.stderr
    assert "/walker/events [kw_msgs/msg/GaitEvent]" in listed.stdout.splitlines()
    plain = processes.run("kw_topic", "list", *SPIN).stdout.splitlines()
    assert "/walker/events" in plain and plain == sorted(plain)

    info = processes.run("kw_topic", "info", "/walker/events", "-v")
    assert info.returncode == 0, info.stderr
    assert "Type: kw_msgs/msg/GaitEvent" in info.stdout
    assert "Publisher count: 1" in info.stdout
    assert "Node name: sample_publisher" in info.stdout and "Reliability: RELIABLE" in info.stdout

    # echo: the messages are samples of known seeds; each printed one must equal its sample.
    once = processes.run("kw_topic", "echo", "/walker/events", "--once")
    assert once.returncode == 0, once.stderr
    # Read as a YAML stream: each document ends with a '---' line (a split on the text "---" would
    # cut a string that ends so).
    docs = list(yaml.safe_load_all(once.stdout))
    assert len(docs) == 2 and docs[1] is None, once.stdout
    printed = docs[0]
    seeds = seed_by_stamp(GaitEvent)
    assert printed["header"]["stamp"]["sec"] in seeds, "the echoed message is none of the published ones"
    expected = sample_message(GaitEvent, seeds[printed["header"]["stamp"]["sec"]])
    assert printed["type"] == expected.type and printed["reason"] == expected.reason
    assert printed["header"]["frame_id"] == expected.header.frame_id
    assert printed["dq_post"] == pytest.approx(list(expected.dq_post))
    assert printed["energy_lost"] == pytest.approx(expected.energy_lost)

    echoed = processes.run("kw_topic", "echo", "/walker/events", "--count", "3", "--csv")
    assert echoed.returncode == 0, echoed.stderr
    # Read as CSV, the output untouched (stripped, the last cell would lose white space at its end).
    rows = list(csv.reader(io.StringIO(echoed.stdout, newline="")))
    assert len(rows) == 3
    # Consecutive messages come from consecutive seeds.
    seed = seeds[int(rows[0][0])]
    for k, row in enumerate(rows):
        assert row == gait_event_row(sample_message(GaitEvent, seed + k))

    missing = processes.run("kw_topic", "echo", "/no/such/topic", "--once", "--timeout", "1")
    assert missing.returncode == 1 and "/no/such/topic" in missing.stderr
    pub.stop_and_check()


def test_hz_matches_the_true_rate(processes, ros_client):
    pub = processes.start("publisher", sys.executable, PUBLISHER, "sensor_msgs/msg/JointState", "/joint_states", "--rate", "200")
    ros_client.wait_for_topics(["/joint_states"])
    hz = processes.run("kw_topic", "hz", "/joint_states", "--window", "400", "--timeout", "8")
    assert hz.returncode == 0, hz.stderr
    pub.stop_and_check()
    sent, elapsed = map(float, re.search(r"published (\d+) in ([\d.]+) s", pub.log()).groups())
    true_rate = (sent - 1) / elapsed
    rates = [float(r) for r in re.findall(r"average rate: ([\d.]+)", hz.stdout)]
    assert len(rates) >= 3, hz.stdout
    assert rates[-1] == pytest.approx(true_rate, rel=0.05), f"hz {rates[-1]} vs true {true_rate}"
    assert re.search(r"min: [\d.]+s max: [\d.]+s std dev: [\d.]+s window: \d+", hz.stdout)
