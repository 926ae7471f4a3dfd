"""The command-line tools' pure parts, without a ROS graph: YAML to message and back, echo's
options, ros2cli's output formats (their shapes written here as facts from ros2cli's source),
the parameter file layout against rclpy's own reader, bw and delay statistics, interface text."""
from __future__ import annotations

import math
import re

import numpy
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from kw_tools.interfaces import (
    InterfaceError,
    interface_path,
    list_interfaces,
    message_from_yaml,
    select_field,
    show_interface,
    stamp_now,
    to_plain,
)


def _event(**fields):
    from kw_msgs.msg import GaitEvent

    return message_from_yaml(GaitEvent, yaml.safe_dump(fields))


# --- YAML to message ------------------------------------------------------------------------------

def test_yaml_values_fill_nested_fields_arrays_and_leave_the_rest_default():
    from kw_msgs.msg import GaitEvent

    msg = message_from_yaml(GaitEvent, "{header: {stamp: {sec: 5}, frame_id: slope}, q: [1, 2, 3.5], "
                                       "step_index: 7, reason: 'fell: scuff'}")
    assert msg.header.stamp.sec == 5 and msg.header.stamp.nanosec == 0 and msg.header.frame_id == "slope"
    assert list(msg.q) == [1.0, 2.0, 3.5] and list(msg.dq_pre) == [0.0, 0.0, 0.0]
    assert msg.step_index == 7 and msg.reason == "fell: scuff" and msg.energy_lost == 0.0
    assert message_from_yaml(GaitEvent, "") == GaitEvent() == message_from_yaml(GaitEvent, "{}")


def test_sequences_of_messages_and_of_strings():
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    joints = message_from_yaml(JointState, "{name: [a, b], position: [0.5, -1], velocity: []}")
    assert list(joints.name) == ["a", "b"] and list(joints.position) == [0.5, -1.0] and list(joints.velocity) == []
    array = message_from_yaml(DiagnosticArray, "{status: [{name: x, level: 2, values: [{key: k, value: v}]}, {name: y}]}")
    assert [s.name for s in array.status] == ["x", "y"] and array.status[0].level == b"\x02"
    assert array.status[0].values[0].key == "k" and array.status[1].values == []


@settings(max_examples=100, deadline=None)
@given(st.fixed_dictionaries({
    "header": st.fixed_dictionaries({"stamp": st.fixed_dictionaries({"sec": st.integers(-2**31, 2**31 - 1),
                                                                       "nanosec": st.integers(0, 2**32 - 1)}),
                                     "frame_id": st.text()}),
    "type": st.integers(0, 255), "leg_pair": st.integers(0, 255), "step_index": st.integers(0, 2**32 - 1),
    "q": st.lists(st.floats(allow_nan=False), min_size=3, max_size=3),
    "energy_lost": st.floats(allow_nan=False), "reason": st.text(),
}))
def test_values_round_trip_through_yaml_text_and_echo_plain_data(values):
    # The independent reference is the data itself: to YAML text (as a user types it), to a
    # message, back to plain data (what echo prints) equals the values.
    from kw_msgs.msg import GaitEvent

    msg = message_from_yaml(GaitEvent, yaml.safe_dump(values))
    plain = to_plain(msg)
    for key, value in values.items():
        assert plain[key] == value


@pytest.mark.parametrize("values, field, expected", [
    ("{stepz: 1}", "stepz", "unknown field 'stepz' of kw_msgs/msg/GaitEvent"),
    ("{header: {stamp: {secs: 1}}}", "header.stamp.secs", "unknown field 'header.stamp.secs'"),
    ("{step_index: -1}", "step_index", "expected an integer in [0, 4294967295]"),
    ("{step_index: 1.5}", "step_index", "expected an integer"),
    ("{step_index: true}", "step_index", "expected an integer"),
    ("{energy_lost: fast}", "energy_lost", "expected a number"),
    ("{reason: 12}", "reason", "expected a string (quote it"),
    ("{q: [1, 2]}", "q", "expected 3 items, got 2"),
    ("{q: 1}", "q", "expected a list"),
    ("{q: [1, x, 3]}", "q[1]", "expected a number"),
    ("{header: 3}", "header", "expected a mapping of its fields"),
    ("{type: 256}", "type", "expected an integer in [0, 255]"),
])
def test_a_wrong_value_is_refused_naming_its_field(values, field, expected):
    from kw_msgs.msg import GaitEvent

    with pytest.raises(InterfaceError) as error:
        message_from_yaml(GaitEvent, values)
    assert f"'{field}'" in str(error.value) and expected in str(error.value), str(error.value)


def test_bad_yaml_and_a_non_mapping_are_refused_with_the_place():
    from kw_msgs.msg import GaitEvent

    with pytest.raises(InterfaceError, match=r"VALUES are not valid YAML: .*line 1, column \d+"):
        message_from_yaml(GaitEvent, "{q: [}", "VALUES")
    with pytest.raises(InterfaceError, match="must be a YAML mapping"):
        message_from_yaml(GaitEvent, "[1, 2]")


def test_now_stamps_are_left_to_the_caller_and_set_each_time():
    from builtin_interfaces.msg import Time
    from kw_msgs.msg import GaitEvent

    now_fields: list[list[str]] = []
    msg = message_from_yaml(GaitEvent, "{header: {stamp: now, frame_id: f}}", now_fields=now_fields)
    assert now_fields == [["header", "stamp"]] and msg.header.frame_id == "f"
    stamp_now(msg, now_fields, Time(sec=12, nanosec=34))
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 34)
    with pytest.raises(InterfaceError, match="'header.stamp'"):  # 'now' only where a caller stamps it
        message_from_yaml(GaitEvent, "{header: {stamp: now}}")


# --- echo's options (ros2cli: rosidl_runtime_py's message_to_yaml) ------------------------------

def test_no_arr_no_str_and_truncation_print_ros2clis_placeholders():
    from sensor_msgs.msg import JointState

    event = _event(q=[1.0, 2.0, 3.0], reason="abcdef")
    plain = to_plain(event, no_arr=True, no_str=True)
    # Facts from ros2cli's tests: "'<array type: double[36]>'" for a fixed array,
    # "'<sequence type: T, length: N>'" for a sequence, "<string length: N>" for a string.
    assert plain["q"] == "<array type: double[3]>" and plain["dq_pre"] == "<array type: double[3]>"
    assert plain["reason"] == "<string length: 6>" and plain["header"]["frame_id"] == "<string length: 0>"
    joints = JointState(name=["a", "b"], position=[1.0, 2.0])
    assert to_plain(joints, no_arr=True)["position"] == "<sequence type: double, length: 2>"
    assert to_plain(joints, no_arr=True)["name"] == "<sequence type: string, length: 2>"
    cut = to_plain(_event(reason="x" * 200, q=[1.0, 2.0, 3.0]), truncate_length=2)
    assert cut["reason"] == "xx..." and cut["q"] == [1.0, 2.0, "..."]
    assert to_plain(_event(reason="x" * 200), truncate_length=None)["reason"] == "x" * 200


def test_field_selection_names_a_wrong_part():
    event = _event(header={"stamp": {"sec": 9}}, q=[1.0, 2.0, 3.0])
    assert select_field(event, "header.stamp.sec") == 9
    assert list(select_field(event, "q")) == [1.0, 2.0, 3.0]
    with pytest.raises(InterfaceError, match=r"header has no field 'stmp' \(fields: stamp, frame_id\)"):
        select_field(event, "header.stmp")
    with pytest.raises(InterfaceError, match="not a message"):
        select_field(event, "step_index.x")


def test_echo_prints_a_selected_scalar_bare_then_the_document_end():
    from kw_tools.topic import echo_yaml_document

    event = _event(step_index=7, reason="a: b")
    assert echo_yaml_document(select_field(event, "step_index")) == "7\n---"
    assert yaml.safe_load(echo_yaml_document(select_field(event, "reason")).removesuffix("---")) == "a: b"


# --- ros2 param's formats ---------------------------------------------------------------------------

def test_param_get_labels_are_ros2params():
    from rcl_interfaces.msg import ParameterType, ParameterValue

    from kw_tools.param import format_get

    # Facts from ros2param/verb/get.py.
    assert format_get(ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.5)) == "Double value is: 0.5"
    assert format_get(ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=3)) == "Integer value is: 3"
    assert format_get(ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True)) == "Boolean value is: True"
    assert format_get(ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="x")) == "String value is: x"
    assert format_get(ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=["a"])) \
        == "String values are: ['a']"
    assert format_get(ParameterValue(type=ParameterType.PARAMETER_NOT_SET)) == "Parameter not set."
    assert format_get(ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.5), hide_type=True) == "0.5"


def test_param_describe_lines_are_ros2params():
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType

    from kw_tools.param import format_descriptor

    descriptor = ParameterDescriptor(name="rate", type=ParameterType.PARAMETER_DOUBLE, description="Hz",
                                     read_only=True, floating_point_range=[FloatingPointRange(from_value=1.0,
                                                                                              to_value=10.0)])
    assert format_descriptor(descriptor) == [
        "Parameter name: rate", "  Type: double", "  Description: Hz", "  Constraints:", "    Read only: true",
        "    Min value: 1.0", "    Max value: 10.0"]


def test_parameter_file_reads_back_with_rclpys_own_reader(tmp_path):
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python

    from kw_tools.param import parameter_file

    values = {"publish_rate": 500.0, "auto_reset": True, "terrain": "flat", "initial_state": [0.1, -0.2],
              "max_step_request": 10, "filter.cutoff": 10.0, "filter.order": 2}
    layout = parameter_file("/walker_a/kw_sim_node", values)
    assert layout["/walker_a/kw_sim_node"]["ros__parameters"]["filter"] == {"cutoff": 10.0, "order": 2}
    path = tmp_path / "params.yaml"
    path.write_text(yaml.dump(layout, default_flow_style=False))
    read = parameter_dict_from_yaml_file(str(path), target_nodes=["/walker_a/kw_sim_node"])
    assert {name: parameter_value_to_python(p.value) for name, p in read.items()} == values


# --- bw and delay ---------------------------------------------------------------------------------------

BW_LINES = re.compile(r"^(\d+ B|\d+\.\d\d KB|\d+\.\d\d MB)/s from (\d+) messages\n"
                      r"\tMessage size mean: (\S+ \S+) min: (\S+ \S+) max: (\S+ \S+)$")  # ros2topic/verb/bw.py
DELAY_LINES = re.compile(r"^average delay: (-?\d+\.\d{3})\n\tmin: (-?\d+\.\d{3})s max: (-?\d+\.\d{3})s "
                         r"std dev: (\d+\.\d{5})s window: (\d+)$")  # ros2topic/verb/delay.py


def test_bandwidth_is_bytes_over_the_window_span_in_ros2clis_units():
    from kw_tools.topic import BandwidthMeter

    meter = BandwidthMeter(window=4)
    assert meter.report(0.0) is None
    for k, size in enumerate([100, 200, 300, 400, 500]):  # the first falls out of the window
        meter.tick(k * 0.1, size)
    report = meter.report(0.5)
    match = BW_LINES.match(report)
    assert match, report
    # 1400 B over 0.5 - 0.1 s: 3500 B/s, in KB (10^3) as ros2cli's units switch at 1000 B/s.
    assert match.group(1) == "3.50 KB" and match.group(2) == "4"
    assert match.groups()[2:] == ("0.35 KB", "0.20 KB", "0.50 KB")
    slow = BandwidthMeter(window=10)
    slow.tick(0.0, 10)
    slow.tick(1.0, 30)
    assert BW_LINES.match(slow.report(2.0)).group(1) == "20 B"
    fast = BandwidthMeter(window=10)
    fast.tick(0.0, 2_000_000)
    fast.tick(0.5, 2_000_000)
    assert BW_LINES.match(fast.report(1.0)).group(1) == "4.00 MB"


def test_delay_statistics_match_numpy_and_say_when_nothing_came():
    from kw_tools.topic import DelayMeter

    delays_ns = [10_000_000, 30_000_000, 20_000_000, 80_000_000]
    meter = DelayMeter(window=3)
    assert meter.report() is None
    for d in delays_ns:
        meter.add(d)
    match = DELAY_LINES.match(meter.report())
    assert match, meter.report()
    window = numpy.array(delays_ns[-3:]) * 1e-9
    assert float(match.group(1)) == pytest.approx(window.mean(), abs=5e-4)
    assert float(match.group(4)) == pytest.approx(window.std(), abs=5e-6)
    assert (match.group(2), match.group(3), match.group(5)) == ("0.020", "0.080", "3")
    assert meter.report() == "no new messages"


# --- ros2 node info and ros2 interface ----------------------------------------------------------------

def test_node_info_sections_in_ros2clis_order_hidden_names_left_out():
    from kw_tools.node import node_info_lines

    lines = node_info_lines("/sim", [("/board/clutch_state", ["kw_msgs/msg/ClutchState"])],
                            [("/clock", ["rosgraph_msgs/msg/Clock"]), ("/_hidden", ["std_msgs/msg/Empty"])],
                            [("/walker/step", ["kw_msgs/srv/StepWalker"]),
                             ("/fib/_action/send_goal", ["x_msgs/action/Fib_SendGoal"])], [])
    assert lines == ["/sim", "  Subscribers:", "    /board/clutch_state: kw_msgs/msg/ClutchState",
                     "  Publishers:", "    /clock: rosgraph_msgs/msg/Clock",
                     "  Service Servers:", "    /walker/step: kw_msgs/srv/StepWalker",
                     "  Service Clients:", "  Action Servers:", "    /fib: x_msgs/action/Fib", "  Action Clients:"]


def test_interface_show_expands_nested_types_one_tab_deeper():
    text = show_interface("kw_msgs/srv/StepWalker")
    own = interface_path("kw_msgs/srv/StepWalker").read_text().splitlines()
    lines = text.splitlines()
    # The file's own lines, in order, each nested type's fields after its line, indented by a tab.
    assert [line for line in lines if not line.startswith("\t")] == [line.rstrip() for line in own]
    at = lines.index(next(line for line in lines if line.startswith("builtin_interfaces/Time sim_time")))
    assert lines[at + 1:at + 3] == ["\tint32 sec", "\tuint32 nanosec"]
    bare = show_interface("kw_msgs/srv/StepWalker", comments=False).splitlines()
    assert all("#" not in line and line.strip() for line in bare)
    assert bare == ["uint32 steps", "---", "bool success", "string message", "uint32 step_index",
                    "builtin_interfaces/Time sim_time", "\tint32 sec", "\tuint32 nanosec"]
    with pytest.raises(InterfaceError, match="kw_msgs/msg/NoSuch"):
        show_interface("kw_msgs/msg/NoSuch")


def test_interface_list_holds_every_installed_definition():
    from kw_tools.interface import list_text

    found = list_interfaces()
    assert "kw_msgs/msg/GaitEvent" in found["msg"] and "kw_msgs/srv/StepWalker" in found["srv"]
    assert "std_srvs/srv/Trigger" in found["srv"] and found["msg"] == sorted(found["msg"])
    assert all(interface_path(name).is_file() for kind in found for name in found[kind])
    text = list_text(["msg", "srv"]).splitlines()
    assert text[0] == "Messages:" and "Services:" in text and "Actions:" not in text
    assert "    kw_msgs/srv/StepWalker" in text[text.index("Services:"):]
    assert math.isfinite(len(text))
