"""The tools' pure parts: type names, ros2msg definitions, plain conversion, rate statistics,
the recorder's sequence sets and QoS in rosbag2's layout."""
from __future__ import annotations

import re

import pytest

from kw_tools.interfaces import InterfaceError, flatten, message_definition, split_type_name, to_plain
from kw_tools.topic import RateMeter


def test_definition_lists_each_dependency_once_after_the_main_text():
    text = message_definition("kw_msgs/msg/GaitEvent")
    sections = re.split(r"^={80}\n", text, flags=re.M)
    assert sections[0].startswith("# A discrete event")
    assert [s.splitlines()[0] for s in sections[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]


def test_definition_of_a_message_without_dependencies_is_its_own_text():
    text = message_definition("builtin_interfaces/msg/Time")
    assert "MSG:" not in text and "int32 sec" in text


def test_malformed_and_unknown_names_are_refused_with_the_name():
    with pytest.raises(InterfaceError, match="'nonsense'"):
        split_type_name("nonsense")
    with pytest.raises(InterfaceError, match="no_such_pkg"):
        message_definition("no_such_pkg/msg/X")


def test_plain_and_flat_views_follow_field_order():
    from kw_msgs.msg import ClutchState

    msg = ClutchState(engaged=[True, False], command_sequence=9, board_time_us=12)
    plain = to_plain(msg)
    assert list(plain) == ["header", "engaged", "command_sequence", "board_time_us"]
    assert plain["engaged"] == [True, False]
    assert flatten(msg) == [0, 0, "", True, False, 9, 12]


def test_rate_meter_on_exact_ticks():
    meter = RateMeter(window=5)
    assert meter.report() is None
    for k in range(20):
        meter.tick(k * 0.004)  # 250 Hz
    report = meter.report()
    assert report.startswith("average rate: 250.000")
    assert "window: 6" in report and "std dev: 0.00000s" in report


def test_definitions_are_found_in_the_running_prefix_without_ament_prefix_path(monkeypatch):
    import sys
    from pathlib import Path

    from kw_tools.interfaces import ament_prefixes, package_share

    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    assert ament_prefixes() == [Path(sys.prefix)]
    assert package_share("kw_msgs") == Path(sys.prefix) / "share" / "kw_msgs"
    assert "MSG: std_msgs/Header" in message_definition("kw_msgs/msg/GaitEvent")


def test_sequence_set_knows_each_number_once_in_any_order():
    import random

    from kw_tools.record import SequenceSet

    numbers = list(range(1, 500)) + list(range(600, 700))
    rng = random.Random(3)
    order = numbers + rng.sample(numbers, len(numbers))  # every number twice, the second time shuffled
    seen = SequenceSet()
    added = [seen.add(n) for n in order]
    assert added == [True] * len(numbers) + [False] * len(numbers)
    assert seen.ranges() == [(1, 499), (600, 699)]
    shuffled = SequenceSet()
    assert all(shuffled.add(n) for n in rng.sample(numbers, len(numbers)))
    assert shuffled.ranges() == [(1, 499), (600, 699)]


def test_qos_round_trips_through_rosbag2s_yaml_layout():
    from rclpy.duration import Duration, Infinite
    from rclpy.qos import DurabilityPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    from kw_tools.graph import QOS_KEYS, qos_from_dict, qos_to_dict

    qos = QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     deadline=Duration(seconds=1, nanoseconds=5), lifespan=Infinite,
                     liveliness=LivelinessPolicy.MANUAL_BY_TOPIC)
    profile = qos_to_dict(qos)
    assert tuple(profile) == QOS_KEYS
    assert profile["reliability"] == "best_effort" and profile["durability"] == "transient_local"
    assert profile["deadline"] == {"sec": 1, "nsec": 5}
    assert profile["lifespan"] == {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE
    assert qos_from_dict(profile, "here") == qos
    # Version 8 numbers and Foxy's Fast DDS infinity read the same.
    old = dict(profile, history=1, reliability=2, durability=1, liveliness=3,
               lifespan={"sec": 2147483647, "nsec": 4294967295})
    assert qos_from_dict(old, "here") == qos
    with pytest.raises(ValueError, match="bag /x: QoS reliability 'sometimes'"):
        qos_from_dict(dict(profile, reliability="sometimes"), "bag /x")
    with pytest.raises(ValueError, match="without deadline"):
        qos_from_dict({k: v for k, v in profile.items() if k != "deadline"}, "bag /x")
