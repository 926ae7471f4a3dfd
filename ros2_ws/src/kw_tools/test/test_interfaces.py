"""The tools' pure parts: type names, ros2msg definitions, plain conversion, rate statistics."""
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
