"""ros2cli's other verbs (kw_node, kw_service, kw_param, kw_topic's pub/type/find/bw/delay and
echo's options) against the stack's real nodes: one kw_sim_node and one kw_controller_node
(board sim), each its own process, serve every test of the module; each tool runs as its own
process too. The expected shapes of the output are ros2cli's, written here from its source."""
from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest
import yaml

from harness import ProcessGroup, ShmWatch, next_domain_id, ros_environment, wait_until

pytestmark = pytest.mark.ros

# ros2service/verb/call.py: "requester: making request: %r\n" then "response:\n%r\n".
CALL = re.compile(r"^requester: making request: (?P<request>.+)\n\nresponse:\n(?P<response>.+)\n\n$", re.S)
STEP_RESPONSE = re.compile(r"^kw_msgs\.srv\.StepWalker_Response\(success=(?P<success>True|False), message='[^']*', "
                           r"step_index=(?P<step>\d+), sim_time=builtin_interfaces\.msg\.Time\(sec=(?P<sec>\d+), "
                           r"nanosec=(?P<nanosec>\d+)\)\)$")
# ros2node/verb/info.py: the node's name, then six sections of "    name: type[, type]" lines.
NODE_SECTIONS = ["Subscribers", "Publishers", "Service Servers", "Service Clients", "Action Servers",
                 "Action Clients"]
# rclpy's TopicEndpointInfo, which ros2topic/verb/info.py prints for -v.
ENDPOINT = [r"Node name: \S+", r"Node namespace: /\S*", r"Topic type: \S+/msg/\S+", r"Topic type hash: RIHS01_[0-9a-f]{64}",
            r"Endpoint type: (PUBLISHER|SUBSCRIPTION)", r"GID: ([0-9a-f]{2}\.){15}[0-9a-f]{2}", r"QoS profile:",
            r"  Reliability: \w+", r"  History \(Depth\): \w+( \(\d+\))?", r"  Durability: \w+",
            r"  Lifespan: (Infinite|\d+ nanoseconds)", r"  Deadline: (Infinite|\d+ nanoseconds)", r"  Liveliness: \w+",
            r"  Liveliness lease duration: (Infinite|\d+ nanoseconds)"]
BW = re.compile(r"^(\d+ B|\d+\.\d\d KB|\d+\.\d\d MB)/s from (\d+) messages\n"
                r"\tMessage size mean: (\S+) (B|KB|MB) min: \S+ \S+ max: \S+ \S+$", re.M)
DELAY = re.compile(r"^average delay: (-?\d+\.\d{3})\n\tmin: -?\d+\.\d{3}s max: -?\d+\.\d{3}s "
                   r"std dev: \d+\.\d{5}s window: \d+$", re.M)
# The walker's gait: the default preset's fixed point (README: 0.564328 s a step).
STEP_PERIOD = 0.564328
# Listings wait for discovery, which takes up to ~3 s here now and then (test_kw_topic.py too).
SPIN = ("--spin-time", "4")


class Stack:
    """The module's nodes and a way to run the tools in their domain."""

    def __init__(self, group: ProcessGroup) -> None:
        """Tools run with ``group``'s environment."""
        self.group = group

    def run(self, *command: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """Run one tool to its end."""
        return self.group.run(*command, timeout=timeout)

    def run_all(self, *commands: tuple[str, ...], timeout: float = 60.0) -> list[subprocess.CompletedProcess]:
        """Run several tools at once (each its own process) and return their results in order."""
        procs = [subprocess.Popen(list(c), env=self.group.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True) for c in commands]
        results = []
        for command, proc in zip(commands, procs):
            out, err = proc.communicate(timeout=timeout)
            results.append(subprocess.CompletedProcess(command, proc.returncode, out, err))
        return results


def ok(result: subprocess.CompletedProcess) -> str:
    """The output of a tool that must have succeeded, quietly (no traceback)."""
    assert result.returncode == 0, f"{result.args}: exit {result.returncode}\n{result.stdout}\n{result.stderr}"
    assert "Traceback" not in result.stderr, result.stderr
    return result.stdout


def refused(result: subprocess.CompletedProcess, *words: str, code: int = 1) -> str:
    """The one-line complaint of a tool that must have refused its input, naming ``words``."""
    assert result.returncode == code, f"{result.args}: exit {result.returncode}\n{result.stdout}\n{result.stderr}"
    assert "Traceback" not in result.stderr and result.stderr.strip(), result.stderr
    for word in words:
        assert word in result.stderr, f"{word!r} not in {result.stderr!r}"
    return result.stderr


@pytest.fixture(scope="module")
def stack(tmp_path_factory) -> Iterator[Stack]:
    """kw_sim_node and kw_controller_node (board sim) in a domain of the module's own; the
    walker paused once both answer, so that every test sees a still clock unless it walks."""
    env = ros_environment(next_domain_id())
    watch = ShmWatch().start()
    group = ProcessGroup(env, tmp_path_factory.mktemp("cli") / "logs")
    sim = group.start("kw_sim_node", "kw_sim_node")
    controller = group.start("kw_controller_node", "kw_controller_node", "--ros-args", "-p", "board:=sim")
    stack = Stack(group)
    try:
        ok(stack.run("kw_service", "call", "/walker/pause", "std_srvs/srv/Trigger", "--timeout", "60"))
        yield stack
        for proc in (controller, sim):
            proc.stop_and_check()
        wait_until(lambda: not watch.leaked(), 5.0, "Fast DDS files in /dev/shm to go")
    finally:
        group.stop_all()
        watch.stop()


def _quiet(read, seconds: float) -> bool:
    """Whether ``read()`` stays the same for ``seconds``."""
    before = read()
    time.sleep(seconds)
    return read() == before


def step(stack: Stack, steps: int) -> tuple[int, float]:
    """Call /walker/step; the step index and simulation time (s) of its answer."""
    return step_answer(ok(stack.run("kw_service", "call", "/walker/step", "kw_msgs/srv/StepWalker",
                                    f"{{steps: {steps}}}")), steps)


def step_answer(out: str, steps: int) -> tuple[int, float]:
    """The step index and simulation time (s) of a /walker/step call's printed answer."""
    call = CALL.match(out)
    assert call and call["request"] == f"kw_msgs.srv.StepWalker_Request(steps={steps})", out
    answer = STEP_RESPONSE.match(call["response"])
    assert answer and answer["success"] == "True", out
    return int(answer["step"]), int(answer["sec"]) + int(answer["nanosec"]) * 1e-9


def test_service_call_steps_the_sim_by_the_asked_steps_and_its_clock_follows(stack):
    # Refusals of bad input, beside the first step (none of them reaches the walker but the last,
    # whose 0 steps it refuses, or finds a request running: a refusal either way).
    first, wrong_field, wrong_type, bad_yaml, wrong_srv, refused_call = stack.run_all(
        ("kw_service", "call", "/walker/step", "kw_msgs/srv/StepWalker", "{steps: 1}"),
        ("kw_service", "call", "/walker/step", "kw_msgs/srv/StepWalker", "{stepz: 1}"),
        ("kw_service", "call", "/walker/step", "kw_msgs/srv/StepWalker", "{steps: many}"),
        ("kw_service", "call", "/walker/step", "kw_msgs/srv/StepWalker", "{steps: [}"),
        ("kw_service", "call", "/walker/step", "std_srvs/srv/Trigger"),
        ("kw_service", "call", "/walker/step", "kw_msgs/srv/StepWalker", "{steps: 0}"))
    refused(wrong_field, "unknown field 'stepz'", "fields: steps")
    refused(wrong_type, "'steps'", "uint32", "'many'")
    refused(bad_yaml, "not valid YAML", "line 1")
    refused(wrong_srv, "/walker/step", "kw_msgs/srv/StepWalker", "not std_srvs/srv/Trigger")
    # A refused request is printed as ros2cli prints it, and exits 2.
    assert refused_call.returncode == 2 and "success=False" in CALL.match(refused_call.stdout)["response"]
    index, at = step_answer(ok(first), 1)  # on a heel strike of the limit cycle from here on
    # /clock as echo sees it while the walker walks three steps (the walker is paused before and after).
    clock = stack.group.start("clock", "kw_topic", "echo", "/clock", "--field", "clock", "--qos-profile",
                              "system_default", "--qos-depth", "10000")
    wait_until(lambda: "Subscription count: 1" in stack.run("kw_topic", "info", "/clock").stdout, 30.0,
               "echo's subscription to /clock")
    index3, at3 = step(stack, 3)
    assert index3 == index + 3
    # Three steps of the gait: the clock moved by three periods of the model's fixed point.
    assert at3 - at == pytest.approx(3 * STEP_PERIOD, abs=2e-3)
    # The walk comes as a burst of /clock messages: stop echo once it has printed them all.
    wait_until(lambda: f"sec: {int(at3)}" in clock.log() and _quiet(clock.log, 1.0), 30.0, "echo to print the burst")
    clock.stop_and_check()
    stamps = [d["sec"] + d["nanosec"] * 1e-9 for d in yaml.safe_load_all(clock.log()) if d]
    assert stamps == sorted(stamps) and len(stamps) > 100
    assert stamps[0] == pytest.approx(at, abs=5e-3) and stamps[-1] == pytest.approx(at3, abs=5e-3)
    # Reset: the steps count from 0 again.
    ok(stack.run("kw_service", "call", "/walker/reset", "std_srvs/srv/Trigger"))
    assert step(stack, 2)[0] == 2


def test_listings_node_info_topic_info_and_arming_the_controller(stack):
    # Every listing at once, each its own process, as a user's terminals would.
    (nodes, node_count, info, no_node, services, srv_type, srv_count, topic_type, found, found_count, topic_info,
     arm) = stack.run_all(
        ("kw_node", "list", *SPIN), ("kw_node", "list", "-c", *SPIN), ("kw_node", "info", "/kw_sim_node", *SPIN),
        ("kw_node", "info", "/no_such_node"),
        ("kw_service", "list", "-t", *SPIN), ("kw_service", "type", "/walker/step"),
        ("kw_service", "list", "-c", *SPIN),
        ("kw_topic", "type", "/walker/state", *SPIN), ("kw_topic", "find", "kw_msgs/msg/WalkerState", *SPIN),
        ("kw_topic", "find", "std_msgs/msg/String", "-c", *SPIN), ("kw_topic", "info", "/walker/events", "-v"),
        ("kw_service", "call", "/controller/arm", "std_srvs/srv/Trigger"))

    assert ok(nodes).splitlines() == ["/kw_controller_node", "/kw_sim_node"]  # the tools' own nodes hidden
    assert ok(node_count) == "2\n"
    lines = ok(info).splitlines()
    assert lines[0] == "/kw_sim_node"
    titles = [line for line in lines[1:] if not line.startswith("    ")]
    assert titles == [f"  {t}:" for t in NODE_SECTIONS]
    assert all(re.fullmatch(r"    /\S+: \S+/(msg|srv|action)/\S+(, \S+)*", line) for line in lines[1:] if line not in titles)
    section = {t: lines[lines.index(f"  {t}:") + 1:] for t in NODE_SECTIONS}
    assert "    /board/clutch_state: kw_msgs/msg/ClutchState" in section["Subscribers"][:5]
    assert "    /walker/step: kw_msgs/srv/StepWalker" in section["Service Servers"]
    assert "    /walker/state: kw_msgs/msg/WalkerState" in section["Publishers"]
    refused(no_node, "/no_such_node")

    lines = ok(services).splitlines()
    for name, srv in [("/walker/pause", "std_srvs/srv/Trigger"), ("/walker/resume", "std_srvs/srv/Trigger"),
                      ("/walker/step", "kw_msgs/srv/StepWalker"), ("/walker/reset", "std_srvs/srv/Trigger"),
                      ("/controller/arm", "std_srvs/srv/Trigger"),
                      ("/kw_sim_node/set_parameters", "rcl_interfaces/srv/SetParameters")]:
        assert f"{name} [{srv}]" in lines  # ros2service/verb/list.py: "name [type]"
    assert lines == sorted(lines) and not any("/_" in line for line in lines)
    assert ok(srv_type) == "kw_msgs/srv/StepWalker\n"
    assert int(ok(srv_count)) == len(lines)

    assert ok(topic_type) == "kw_msgs/msg/WalkerState\n"
    assert ok(found) == "/walker/state\n" and ok(found_count) == "1\n"  # /robot_description
    # ros2topic/verb/info.py -v: each part followed by a blank line.
    blocks = ok(topic_info).split("\n\n")
    assert blocks[0] == "Type: kw_msgs/msg/GaitEvent" and blocks[1] == "Publisher count: 1"
    endpoint = blocks[2].splitlines()
    assert len(endpoint) == len(ENDPOINT) and all(re.fullmatch(p, line) for p, line in zip(ENDPOINT, endpoint)), endpoint
    assert "Node name: kw_sim_node" in endpoint and "Endpoint type: PUBLISHER" in endpoint
    assert "  Lifespan: Infinite" in endpoint and "  Reliability: RELIABLE" in endpoint
    assert blocks[3].startswith("Subscription count: ")

    # Armed: the controller's latched state says so.
    assert "success=True" in CALL.match(ok(arm))["response"]
    state = yaml.safe_load(ok(stack.run("kw_topic", "echo", "/controller/state", "--once", "--timeout", "20"))
                           .removesuffix("---\n"))
    assert state["armed"] is True and state["board"] == "sim"


def test_pub_once_is_echoed_with_the_same_values(stack):
    values = {"header": {"stamp": {"sec": 12, "nanosec": 34}, "frame_id": "slope"}, "type": 2, "leg_pair": 1,
              "step_index": 7, "q": [0.25, -0.5, 1.0], "dq_pre": [1.0, 2.0, 3.0], "dq_post": [0.0, 0.5, -0.5],
              "energy_lost": 0.125, "reason": "a test: 'quoted', #not a comment"}
    echo = stack.group.start("echo", "kw_topic", "echo", "/cli/events", "kw_msgs/msg/GaitEvent", "--once",
                             "--timeout", "30")
    published, bad_field, bad_type = stack.run_all(
        ("kw_topic", "pub", "/cli/events", "kw_msgs/msg/GaitEvent", yaml.safe_dump(values), "--once"),
        ("kw_topic", "pub", "/cli/events", "kw_msgs/msg/GaitEvent", "{q: [1, 2]}", "--once"),
        ("kw_topic", "pub", "/cli/events", "kw_msgs/msg/NoSuch", "{}", "--once"))
    refused(bad_field, "'q'", "expected 3 items")
    refused(bad_type, "kw_msgs/msg/NoSuch")
    out = ok(published)
    # ros2topic/verb/pub.py: the wait for a subscription, "publisher: beginning loop", "publishing #1: %r".
    assert re.search(r"^publisher: beginning loop\npublishing #1: kw_msgs\.msg\.GaitEvent\(header=", out, re.M), out
    wait_until(lambda: echo.process.poll() is not None, 30.0, "echo --once to exit")
    assert echo.process.returncode == 0, echo.log()
    docs = list(yaml.safe_load_all(echo.log()[echo.log().index("header:"):]))
    assert docs[0] == values and docs[1] is None

    # --times N at --rate: N messages, each printed.
    echo = stack.group.start("echo3", "kw_topic", "echo", "/cli/events", "kw_msgs/msg/GaitEvent", "--count", "3",
                             "--field", "step_index", "--timeout", "30")
    out = ok(stack.run("kw_topic", "pub", "/cli/events", "kw_msgs/msg/GaitEvent", "{step_index: 9}", "--times", "3",
                       "--rate", "20"))
    assert re.findall(r"^publishing #(\d+): ", out, re.M) == ["1", "2", "3"]
    wait_until(lambda: echo.process.poll() is not None, 30.0, "echo --count 3 to exit")
    assert echo.process.returncode == 0 and echo.log().splitlines()[-6:] == ["9", "---"] * 3, echo.log()


def test_while_walking_echo_options_bw_and_delay(stack):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from kw_tools.interfaces import message_from_yaml

    ok(stack.run("kw_service", "call", "/walker/resume", "std_srvs/srv/Trigger"))
    stamped = stack.group.start("stamped", "kw_topic", "pub", "/cli/stamped", "kw_msgs/msg/GaitEvent",
                                "{header: {stamp: now, frame_id: x}}", "--rate", "50", "--print", "0")
    try:
        began = time.monotonic()
        (full, cut, no_arr, field, best_effort, mismatched, timed, bad_field, no_topic, bw, delay,
         sample) = stack.run_all(
            ("kw_topic", "echo", "/robot_description", "--once", "--full-length", "--timeout", "20"),
            ("kw_topic", "echo", "/robot_description", "--once", "--timeout", "20"),
            ("kw_topic", "echo", "/walker/state", "--once", "--no-arr", "--timeout", "20"),
            ("kw_topic", "echo", "/walker/state", "--once", "--field", "header.frame_id", "--timeout", "20"),
            ("kw_topic", "echo", "/walker/state", "--once", "--qos-profile", "sensor_data", "--timeout", "20"),
            # A transient-local subscription never matches the volatile publisher: nothing arrives.
            ("kw_topic", "echo", "/walker/state", "--once", "--qos-durability", "transient_local",
             "--qos-reliability", "reliable", "--timeout", "4"),
            # ros2cli's --timeout: stop after 3 s, whatever arrived.
            ("kw_topic", "echo", "/clock", "--timeout", "3"),
            ("kw_topic", "echo", "/walker/state", "--once", "--field", "q.x", "--timeout", "20"),
            ("kw_topic", "echo", "/no/topic", "--timeout", "1"),
            ("kw_topic", "bw", "/joint_states", "--timeout", "6"),
            ("kw_topic", "delay", "/cli/stamped", "--timeout", "6"),
            ("kw_topic", "echo", "/joint_states", "--once", "--timeout", "20"))
        took = time.monotonic() - began
    finally:
        stamped.stop_and_check()
        ok(stack.run("kw_service", "call", "/walker/pause", "std_srvs/srv/Trigger", "--timeout", "30"))
    urdf = yaml.safe_load(ok(full).removesuffix("---\n"))["data"]
    assert urdf.startswith("<?xml") and len(urdf) > 200
    assert yaml.safe_load(ok(cut).removesuffix("---\n"))["data"] == urdf[:128] + "..."  # default --truncate-length 128
    state = yaml.safe_load(ok(no_arr).removesuffix("---\n"))
    assert state["q"] == "<array type: double[3]>" and state["dq"] == "<array type: double[3]>"
    assert ok(field) == "slope\n---\n"
    assert "header" in yaml.safe_load(ok(best_effort).removesuffix("---\n"))
    refused(mismatched, "0 of 1 messages", "/walker/state")
    clocks = [d for d in yaml.safe_load_all(ok(timed)) if d]
    assert clocks and all("clock" in d for d in clocks)
    assert took < 25.0
    refused(bad_field, "'q.x'")
    refused(no_topic, "/no/topic", "does not appear")

    text = ok(bw)
    assert text.startswith("Subscribed to [/joint_states]\n")  # ros2topic/verb/bw.py
    reports = BW.findall(text)
    assert reports, text
    # The mean size is the serialised size of a JointState as the simulator publishes it.
    msg = message_from_yaml(JointState, ok(sample).removesuffix("---\n"))
    size = len(serialize_message(msg))
    mean, unit = reports[-1][2], reports[-1][3]
    assert float(mean) * {"B": 1, "KB": 1000, "MB": 1e6}[unit] == pytest.approx(size, abs=10 if unit == "KB" else 1)
    delays = [float(d) for d in DELAY.findall(ok(delay))]
    assert delays, delay.stdout
    # Stamped at publishing on this host's clock, received within a fraction of a second.
    assert all(0.0 <= d < 0.5 for d in delays), delays


def test_param_verbs_and_dump_then_load_restores_the_values(stack, tmp_path):
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python

    listed, typed, every, got, described, dump = stack.run_all(
        ("kw_param", "list", "/kw_sim_node"), ("kw_param", "list", "/kw_sim_node", "--param-type"),
        ("kw_param", "list", *SPIN),
        ("kw_param", "get", "/kw_sim_node", "publish_rate"),
        ("kw_param", "describe", "/kw_sim_node", "publish_rate", "preset"),
        ("kw_param", "dump", "/kw_sim_node", "--output-dir", str(tmp_path)))
    names = [line.strip() for line in ok(listed).splitlines()]
    assert all(line.startswith("  ") for line in ok(listed).splitlines())  # ros2param/verb/list.py
    assert "publish_rate" in names and "real_time_factor" in names and names == sorted(names)
    assert "  publish_rate (type: double)" in ok(typed).splitlines()
    assert "  auto_reset (type: boolean)" in ok(typed).splitlines()
    every = ok(every).splitlines()  # every node that serves parameters, under its name
    assert every[0] == "/kw_controller_node:" and "/kw_sim_node:" in every
    assert every[every.index("/kw_sim_node:") + 1:] == ok(listed).splitlines()
    assert ok(got) == "Double value is: 1000.0\n"  # ros2param/verb/get.py
    assert ok(described).splitlines() == [
        "Parameter name: publish_rate", "  Type: double", "  Description: samples per second of simulation time, Hz",
        "  Constraints:", "    Min value: 1.0", "    Max value: 10000.0",
        "Parameter name: preset", "  Type: string", "  Description: model parameters when no file is given",
        "  Constraints:", "    Read only: true", "    Additional constraints: one of: default, thesis"]

    dumped = tmp_path / "kw_sim_node.yaml"
    assert ok(dump) == f"Saving to:  {dumped}\n"  # ros2param/verb/dump.py
    # ros2's parameter file format, read with rclpy's own reader.
    before = {n: parameter_value_to_python(p.value)
              for n, p in parameter_dict_from_yaml_file(str(dumped), target_nodes=["/kw_sim_node"]).items()}
    assert before["publish_rate"] == 1000.0 and before["auto_reset"] is False and set(before) == set(names)

    changed, out_of_range, read_only, wrong_node, missing = stack.run_all(
        ("kw_param", "set", "/kw_sim_node", "real_time_factor", "2.5", "auto_reset", "true"),
        ("kw_param", "set", "/kw_sim_node", "publish_rate", "50000.0"),
        ("kw_param", "set", "/kw_sim_node", "preset", "thesis"),
        ("kw_param", "get", "/no_node", "x", "--timeout", "1"),
        ("kw_param", "load", "/kw_sim_node", str(tmp_path / "missing.yaml")))
    assert ok(changed).splitlines() == ["real_time_factor: Set parameter successful",
                                        "auto_reset: Set parameter successful"]
    assert ok(stack.run("kw_param", "get", "/kw_sim_node", "real_time_factor", "--hide-type")) == "2.5\n"
    refused(out_of_range, "Setting parameter failed", "publish_rate")
    refused(read_only, "Setting parameter failed", "read-only")
    refused(wrong_node, "/no_node")
    refused(missing, "missing.yaml")

    loaded = stack.run("kw_param", "load", "/kw_sim_node", str(dumped))
    assert "Set parameter real_time_factor successful" in ok(loaded).splitlines()
    assert "Parameter preset unchanged (read-only)" in loaded.stdout.splitlines()
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("/kw_sim_node:\n  ros__parameters:\n    preset: thesis\n")
    again, wrong_load = stack.run_all(("kw_param", "dump", "/kw_sim_node", "--print"),
                                      ("kw_param", "load", "/kw_sim_node", str(wrong)))
    assert yaml.safe_load(ok(again)) == yaml.safe_load(dumped.read_text())  # every value as it was
    refused(wrong_load, "Set parameter preset failed")


def test_the_tools_say_what_they_are_for():
    # Every tool prints its usage (no ROS needed) and lists ros2cli's verbs.
    tools = {"kw_node": ["list", "info"], "kw_service": ["list", "type", "call"],
             "kw_param": ["list", "get", "set", "describe", "dump", "load"],
             "kw_topic": ["list", "info", "type", "find", "echo", "pub", "hz", "bw", "delay"],
             "kw_interface": ["list", "show"]}
    procs = {tool: subprocess.Popen([str(Path(sys.executable).parent / tool), "--help"], stdout=subprocess.PIPE,
                                    text=True) for tool in tools}
    for tool, verbs in tools.items():
        usage, _ = procs[tool].communicate(timeout=60)
        assert procs[tool].returncode == 0 and all(verb in usage for verb in verbs), usage
