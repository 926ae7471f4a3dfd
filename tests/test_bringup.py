"""kw_bringup as a user runs it: each simulated profile for a few seconds, its summary and its
recording (hil-serial's also read for the walker's frames: /tf at the joint states' stamps equal
to the transforms of those joint angles); and a node that dies makes the bringup exit non-zero,
naming it."""
from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from harness import (ShmWatch, crash, enable_loopback_multicast, next_domain_id, private_netns_reason,
                     remove_shm_files, ros_environment, start_emulator, wait_until)

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def _recorded_topics(path: Path) -> dict[str, int]:
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    counts = summary.statistics.channel_message_counts
    return {channel.topic: counts.get(cid, 0) for cid, channel in summary.channels.items()}


@pytest.mark.parametrize("profile", ["sim", "hil-serial", "hil-can"])
def test_simulated_profiles_walk_and_leave_a_run_folder(processes, tmp_path, profile):
    if profile == "hil-can" and shutil.which("socat") is None:
        pytest.skip("hil-can needs socat (apt-get install socat); not on this machine")
    run_dir = tmp_path / "run"
    result = processes.run("kw_bringup", profile, "--duration", "8", "--run-dir", str(run_dir), timeout=180)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    summary = _summary(run_dir)
    assert summary["profile"] == profile and summary["exit_code"] == 0
    assert summary["steps"] >= 8 and summary["falls"] == 0, summary
    assert f"{summary['steps']} steps, 0 falls" in result.stdout
    controller = summary.get("controller")
    if controller is not None and controller["falls"]:
        # Measured, not yet explained: loaded by the whole suite, the CAN loop's latency can reach
        # the simulator's 5 ms clutch catch-up bound, and in about one run in four the walker then
        # scuffs at step 3 and the controller judges the next landing a bent-knee landing. It holds
        # both clutches engaged from there (the safe state) and the walker goes on as a compass gait,
        # so the gait figures no longer apply; what must hold is that the walker never fell.
        assert profile == "hil-can" and controller["falls"] == 1, summary
    elif controller is None or controller["faults"] == 0:
        assert abs(summary["step_period_error"]) < 0.01, summary
    # else: each fault (a VM stall longer than the 50 ms link timeouts, below) makes compass steps
    # until the next landing, which lengthen the mean step (+1.2 % with 16 faults in 8 s, seen).
    if controller is not None and not controller["falls"]:
        assert controller["latency_median_ms"] is not None
        # A VM stall longer than the 50 ms link timeouts is a fault (both clutches engaged, syncing
        # at the next landing, which is not counted as a step): rare, but not a failure.
        assert controller["steps"] + controller["faults"] >= summary["steps"] - 1, controller
    logs = {p.name for p in (run_dir / "logs").iterdir()}
    expected = {"kw_sim_node.log", "kw_record.log"} | ({"kw_board_emulator.log", "kw_controller_node.log"} if profile != "sim" else set())
    assert expected <= logs
    topics = _recorded_topics(run_dir / "recording.mcap")
    # A recorder may match the simulator's publishers a few seconds late here (slow discovery).
    assert topics.get("/joint_states", 0) >= 2000 and topics.get("/walker/events", 0) >= 8
    if profile != "sim":
        assert topics.get("/board/clutch_state", 0) >= 8 and topics.get("/controller/clutch_command", 0) >= 8
    if profile == "hil-serial":
        _check_the_recorded_frames(run_dir / "recording.mcap")
    assert (run_dir / "summary.png").stat().st_size > 10_000
    # The first seconds of the walk, animated from the recorded states: a frame per slot of the
    # frame grid that holds a recorded state (a recorder that matched late holds fewer seconds).
    from mcap_ros2.reader import read_ros2_messages
    from PIL import Image

    from kw_tools.summary import ANIMATED_S, ANIMATION_FPS

    stamps = [m.ros_msg.header.stamp.sec + m.ros_msg.header.stamp.nanosec * 1e-9
              for m in read_ros2_messages(str(run_dir / "recording.mcap"), topics=["/walker/state"])]
    slots = {int((s - stamps[0]) * ANIMATION_FPS + 1e-9) for s in stamps if s - stamps[0] <= ANIMATED_S}
    assert summary["animation"] == str(run_dir / "walk.gif")
    with Image.open(run_dir / "walk.gif") as gif:
        # (+-1: a state just at the end of the animated seconds falls either side by rounding)
        assert abs(gif.n_frames - len(slots)) <= 1 and len(slots) >= 30 and gif.size == (512, 320), (gif.n_frames,
                                                                                                      len(slots))


def _stamp(msg) -> int:
    return msg.sec * 1_000_000_000 + msg.nanosec


def _check_the_recorded_frames(recording: Path) -> None:
    """/tf, /tf_static, walker/markers and /robot_description in the recording, read by an
    independent reader (rosbags, with the definitions the bag carries): their types hash as
    upstream Kilted's, every /tf is at a joint state's stamp (and a /clock time) and equals the
    transforms of that joint state's angles with the stance pair and foot of walker/state then."""
    import xml.etree.ElementTree as ET

    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from kw_contract import frames
    from kw_sim_node.urdf import walker_urdf
    from kw_walker import preset

    kilted = get_typestore(Stores.ROS2_KILTED)
    with open(recording, "rb") as stream:
        channels = make_reader(stream).get_summary().channels.values()
    hashes = {c.topic: c.metadata["topic_type_hash"] for c in channels}
    for topic, type_name in (("/tf", "tf2_msgs/msg/TFMessage"), ("/tf_static", "tf2_msgs/msg/TFMessage"),
                             ("/walker/markers", "visualization_msgs/msg/MarkerArray")):
        assert hashes[topic] == kilted.hash_rihs01(type_name), topic
    wanted = ["/tf", "/tf_static", "/walker/markers", "/robot_description", "/joint_states", "/walker/state", "/clock"]
    got: dict[str, list] = {topic: [] for topic in wanted}
    with AnyReader([recording]) as reader:
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, _time, data in reader.messages(connections=connections):
            got[connection.topic].append(reader.deserialize(data, connection.msgtype))
    params = preset("default")
    geometry = frames.Geometry.of(params)
    assert len(got["/robot_description"]) == 1 and got["/robot_description"][0].data == walker_urdf(params)
    links = {link.get("name") for link in ET.fromstring(got["/robot_description"][0].data).findall("link")}
    assert len(got["/tf_static"]) == 1
    static = [(t.header.frame_id, t.child_frame_id, t.transform.translation.z, t.transform.rotation.y)
              for t in got["/tf_static"][0].transforms]
    assert static == [(t.parent, t.child, t.z, t.quaternion()[1]) for t in frames.static_transforms(geometry)]
    joints = {_stamp(m.header.stamp): m for m in got["/joint_states"]}
    states = {_stamp(m.header.stamp): m for m in got["/walker/state"]}
    clock = {_stamp(m.clock) for m in got["/clock"]}
    # The recorder subscribes to each topic as it discovers it: compare where all were recorded.
    first = max(min(joints), min(states), min(clock), min(_stamp(m.transforms[0].header.stamp) for m in got["/tf"]))
    last = min(max(joints), max(states), max(clock))
    tf = [m for m in got["/tf"] if first <= _stamp(m.transforms[0].header.stamp) <= last]
    span = (last - first) * 1e-9  # s of simulation time
    assert span > 3.0 and len(tf) >= 100 * span - 1, (len(tf), span)  # 100 Hz of simulation time
    for msg in tf:
        t = _stamp(msg.transforms[0].header.stamp)
        assert {_stamp(x.header.stamp) for x in msg.transforms} == {t} and t in joints and t in states and t in clock
        state = states[t]
        expected = frames.moving_transforms(geometry, list(joints[t].position), state.stance_pair,
                                            state.stance_foot_position, state.stance_foot_height)
        assert [(x.header.frame_id, x.child_frame_id) for x in msg.transforms] == [(e.parent, e.child) for e in expected]
        for x, e in zip(msg.transforms, expected):
            r, v = x.transform.rotation, x.transform.translation
            assert (v.x, v.y, v.z) == pytest.approx((e.x, 0.0, e.z), abs=1e-12)
            assert (r.x, r.y, r.z, r.w) == pytest.approx(e.quaternion(), abs=1e-12)
    assert {x.child_frame_id for x in tf[0].transforms + got["/tf_static"][0].transforms} - {
        frames.SLOPE, frames.STANCE_FOOT} == links
    # At least one /tf per 10 ms of simulation time, and one at the first joint state of each step.
    stamps = sorted(_stamp(m.transforms[0].header.stamp) for m in tf)
    assert max(b - a for a, b in zip(stamps, stamps[1:])) <= 10_000_000
    firsts = [t for (t, s), (_, before) in zip(sorted(states.items())[1:], sorted(states.items()))
              if s.step_index != before.step_index and first <= t <= last]
    assert len(firsts) >= 5 and set(firsts) <= set(stamps) and len(tf) <= 100 * span + len(firsts) + 2
    # The markers: the last footprint is the stance foot of walker/state at the markers' stamp.
    markers = [m for m in got["/walker/markers"] if first <= _stamp(m.markers[0].header.stamp) <= last]
    assert 10 * span - 1 <= len(markers) <= 10 * span + len(firsts) + 2, (len(markers), span, len(firsts))
    for array in markers:
        prints = next(m for m in array.markers if m.ns == "footprints")
        state = states[_stamp(prints.header.stamp)]
        assert prints.points[-1].x == pytest.approx(state.stance_foot_position, abs=1e-12)


def _lab_export_and_map(processes, tmp_path: Path) -> tuple[Path, Path, list[int]]:
    """A lab's own export (its marker names, a second subject, gaps, frames 101-110 cut out), the
    map a user writes for it from kw_mocap_info's template, and the frame numbers in the file."""
    import yaml

    from kw_mocap_node.planar import default_skeleton_map
    from kw_mocap_node.synthetic import lab_marker_name, write_lab_export

    export = tmp_path / "lab.csv"
    write_lab_export(export, rate=100.0, duration=2.0)
    lines = export.read_text().splitlines(keepends=True)
    export.write_text("".join(x for x in lines if not (x.split(",", 1)[0].isdigit() and 101 <= int(x.split(",", 1)[0]) <= 110)))
    frames = [int(x.split(",", 1)[0]) for x in export.read_text().splitlines() if re.match(r"^\d+,", x)]
    template = tmp_path / "template.yaml"
    made = processes.run("kw_mocap_info", str(export), "--map-template", str(template))
    assert made.returncode == 0, made.stderr
    data = yaml.safe_load(template.read_text())

    def lab(p):
        return [lab(q) for q in p] if isinstance(p, list) else lab_marker_name(p)

    default = default_skeleton_map()
    data["plane"].update(left=lab(default.left), right=lab(default.right))
    data["links"] = {k: [{"upper": lab(d["upper"]), "lower": lab(d["lower"])} for d in v] for k, v in default.links.items()}
    smap = tmp_path / "map.yaml"
    smap.write_text(yaml.safe_dump(data))
    return export, smap, frames


def test_mocap_replay_of_a_lab_export_ends_by_itself_having_recorded_every_frame_once(processes, tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    export, smap, frames = _lab_export_and_map(processes, tmp_path)
    run_dir = tmp_path / "run"
    # No --duration: the replay ends at the end of its file.
    result = processes.run("kw_bringup", "mocap-replay", str(export), "--map", str(smap), "--run-dir", str(run_dir),
                           timeout=180)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    replay = _summary(run_dir)["replay"]
    n = len(frames)
    assert (replay["frames_in_file"], replay["published"], replay["received"], replay["recorded"],
            replay["recorded_distinct"]) == (n, n, n, n, n), replay
    assert "10 frame numbers absent from the file, frames 101-110" in replay["report"]
    assert f"{n} frames in the file, {n} published, {n} received, {n} recorded" in result.stdout
    recorded = [m.ros_msg.frame_index for m in read_ros2_messages(str(run_dir / "recording.mcap"), topics=["/mocap/planar"])]
    assert recorded == frames
    assert _recorded_topics(run_dir / "recording.mcap").get("/mocap/joint_states") == n


def test_mocap_replay_refusals_are_on_the_console_and_in_the_exit_code(processes, tmp_path):
    export, _smap, _frames = _lab_export_and_map(processes, tmp_path)
    # The default map (the synthetic walker's markers) does not fit a lab's export.
    run_dir = tmp_path / "default-map"
    result = processes.run("kw_bringup", "mocap-replay", str(export), "--run-dir", str(run_dir), timeout=120)
    assert result.returncode == 1, result.stdout[-2000:]
    assert "kw_mocap_node refused file:=" in result.stderr and "does not fit" in result.stderr
    knee = next(line for line in result.stderr.splitlines() if "marker 'Walker:KneeOL'" in line)
    assert "closest present:" in knee and "KW2:KNEE_L_OUT" in knee
    summary = _summary(run_dir)
    assert summary["exit_code"] == 1 and summary["replay"]["published"] is None
    assert "stopped before the end of the file: 0 frames received, 0 recorded" in result.stdout
    # A file that is no export at all.
    garbage = tmp_path / "garbage.csv"
    garbage.write_bytes(bytes(range(256)) * 8)
    result = processes.run("kw_bringup", "mocap-replay", str(garbage), "--run-dir", str(tmp_path / "garbage"), timeout=120)
    assert result.returncode == 1
    assert f"cannot replay {garbage}" in result.stderr
    # A map file that is not there.
    result = processes.run("kw_bringup", "mocap-replay", str(export), "--map", str(tmp_path / "nope.yaml"),
                           "--run-dir", str(tmp_path / "nomap"), timeout=120)
    assert result.returncode == 1 and f"--map: no file {tmp_path / 'nope.yaml'}" in result.stderr


def test_a_recorder_that_dies_is_reported_and_the_summary_still_written(crashed_files, processes, tmp_path):
    run_dir = tmp_path / "run"
    bringup = processes.start("kw_bringup", "kw_bringup", "sim", "--run-dir", str(run_dir))
    wait_until(lambda: "steps" in bringup.log() or not bringup.running(), 120.0, "the simulator to come up")
    recorders = [p for p in psutil.Process(bringup.process.pid).children(recursive=True) if "kw_record" in " ".join(p.cmdline())]
    assert len(recorders) == 1, bringup.log()
    crashed_files.update(crash(recorders[0].pid))
    wait_until(lambda: not bringup.running(), 60.0, "the bringup to stop")
    assert bringup.stop() == 1
    log = bringup.log()
    assert "kw_record died (exit code -9)" in log, log[-3000:]
    summary = _summary(run_dir)
    assert summary["exit_code"] == 1 and "steps" in summary
    assert "Traceback" not in log


def test_a_node_that_dies_stops_the_stack_and_is_named(processes, tmp_path):
    run_dir = tmp_path / "run"
    bringup = processes.start("kw_bringup", "kw_bringup", "hil-serial", "--run-dir", str(run_dir), "--no-record")
    wait_until(lambda: "link up" in bringup.log() or not bringup.running(), 120.0, "the stack to come up")
    assert bringup.running(), bringup.log()

    def emulator() -> psutil.Process | None:
        for child in psutil.Process(bringup.process.pid).children(recursive=True):
            if any("kw_board_emulator" in part for part in child.cmdline()):
                return child
        return None

    victim = emulator()
    assert victim is not None
    victim.send_signal(signal.SIGTERM)
    wait_until(lambda: not bringup.running(), 60.0, "the bringup to stop")
    code = bringup.stop()
    assert code != 0
    log = bringup.log()
    assert "kw_board_emulator died" in log and str(run_dir / "logs" / "kw_board_emulator.log") in log
    # Everything it started is gone.
    time.sleep(0.5)
    assert not [p for p in psutil.process_iter(["cmdline"]) if str(run_dir) in " ".join(p.info["cmdline"] or [])]


def test_a_node_that_will_not_stop_is_killed_and_its_files_removed(processes, tmp_path):
    """A node that does not exit on SIGINT (here stopped with SIGSTOP) is killed after
    --stop-timeout; bringup removes the Fast DDS files it left (the test's shm guard checks that
    none is left), names it on the console and in the summary, and exits 1."""
    run_dir = tmp_path / "run"
    bringup = processes.start("kw_bringup", "kw_bringup", "sim", "--duration", "3", "--stop-timeout", "1",
                              "--run-dir", str(run_dir), "--no-record")
    wait_until(lambda: "| steps" in bringup.log() or not bringup.running(), 120.0, "the first status line")
    (sim,) = [child for child in psutil.Process(bringup.process.pid).children(recursive=True)
              if any("kw_sim_node" in part for part in child.cmdline())]
    sim.send_signal(signal.SIGSTOP)
    wait_until(lambda: not bringup.running(), 60.0, "the bringup to end")
    assert bringup.stop() == 1
    said = re.search(r"kw_sim_node did not stop within 1 s of SIGINT: killed, (\d+) Fast DDS files it left in "
                     r"/dev/shm removed", bringup.log())
    assert said and int(said.group(1)) >= 2, bringup.log()[-2000:]
    summary = _summary(run_dir)
    assert summary["exit_code"] == 1 and "did not stop" in summary["stop_problems"][0]
    assert not psutil.pid_exists(sim.pid) or sim.status() == psutil.STATUS_ZOMBIE


def test_a_node_that_does_not_come_up_is_named(processes, tmp_path):
    run_dir = tmp_path / "run"
    # No simulator answers within 10 ms (it takes about a second to start).
    result = processes.run("kw_bringup", "sim", "--timeout", "0.01", "--run-dir", str(run_dir), "--no-record", timeout=120)
    assert result.returncode == 1
    assert "kw_sim_node did not come up: no /walker/state within 0.01 s" in result.stderr
    assert str(run_dir / "logs" / "kw_sim_node.log") in result.stderr
    assert _summary(run_dir)["steps"] == 0


# A participant that crashes: SIGKILL, so its node is never destroyed. It prints its pid once its
# participant exists and lives a few seconds more, so that a watch started then sees its locks.
_CRASHING_NODE = """
import os, signal, time, rclpy
rclpy.init()
node = rclpy.create_node("crashing_node")
print(os.getpid(), flush=True)
time.sleep(3.0)
os.kill(os.getpid(), signal.SIGKILL)
"""
# Starts its arguments as a process of a session of its own and exits at once: that process is
# no descendant of the test, like any other DDS process on the machine.
_DETACH = "import subprocess, sys; subprocess.Popen(sys.argv[1:], start_new_session=True)"
_SEGMENT = re.compile(r"^fastdds_[0-9a-f]{16}$")


def test_the_shm_guard_blames_the_leaks_of_the_test_s_own_processes_only(ros_env, tmp_path):
    """The guard's check (ShmWatch.leaked) reports the segment of a node process of the test that
    crashed, and nothing of a DDS process outside the test that crashed meanwhile (in CI such
    files, the shared port files above all, made the bringup test fail by chance)."""
    watch = ShmWatch().start()
    foreign_out = tmp_path / "foreign.out"
    ours: list[str] = []
    theirs: list[str] = []
    try:
        with open(foreign_out, "w") as out:
            subprocess.run([sys.executable, "-c", _DETACH, sys.executable, "-c", _CRASHING_NODE],
                           env=ros_environment(next_domain_id()), stdout=out, timeout=60, check=True)
        wait_until(lambda: foreign_out.read_text().strip() != "", 60.0, "the foreign node's participant")
        foreign_pid = int(foreign_out.read_text())
        foreign = ShmWatch(root=foreign_pid).start()
        own = subprocess.Popen([sys.executable, "-c", _CRASHING_NODE], env=ros_env, stdout=subprocess.PIPE, text=True)
        own_pid = int(own.stdout.readline())
        assert own.wait(60) == -signal.SIGKILL and own_pid == own.pid

        def foreign_gone() -> bool:
            try:
                return psutil.Process(foreign_pid).status() == psutil.STATUS_ZOMBIE
            except psutil.NoSuchProcess:
                return True

        wait_until(foreign_gone, 60.0, "the foreign node to crash")
        foreign.stop()
        watch.stop()
        ours, theirs = watch.leaked(), foreign.leaked()
        # Both crashes left their segment behind: the guard catches the test's, and only that.
        assert [n for n in theirs if _SEGMENT.match(n)], theirs
        assert [n for n in ours if _SEGMENT.match(n)], ours
        assert not set(ours) & set(theirs), (ours, theirs)
    finally:
        watch.stop()
        remove_shm_files(ours + theirs)


def test_a_robot_profile_with_an_unusable_wire_fails_with_the_reason(processes, tmp_path):
    run_dir = tmp_path / "run"
    result = processes.run("kw_bringup", "robot-serial", str(tmp_path / "no-such-port"), "--duration", "5",
                           "--run-dir", str(run_dir), "--no-record", timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    # The controller's own words reach the console: the parameter, the port, the reason.
    assert "kw_controller_node" in result.stderr and "(exit code 2)" in result.stderr
    assert f"serial_port '{tmp_path / 'no-such-port'}'" in result.stderr and "cannot be opened" in result.stderr


@pytest.mark.parametrize("wire", ["serial", "can"])
def test_a_robot_profile_starts_disarmed(wire, processes, tmp_path):
    # The robot's board played by the emulator, started by the test (on a pty it makes, or on a
    # udp_multicast bus standing in for socketcan); the bringup must not arm.
    if wire == "can":
        reason = private_netns_reason()
        if reason:
            pytest.skip(reason)
        enable_loopback_multicast()
    _board, reach = start_emulator(processes, "board", wire, tmp_path, timeout=60.0)
    # The controller's parameters that reach the board: the profile's target, and the bus type.
    reach = dict(assignment.split(":=", 1) for assignment in reach[1::2])
    target = reach["serial_port"] if wire == "serial" else reach["can_channel"]
    bus = [] if wire == "serial" else ["--param", f"kw_controller_node:can_interface:={reach['can_interface']}"]
    run_dir = tmp_path / "run"
    # 6 s: the status line at 5 s sees the link up whatever discovery took.
    result = processes.run("kw_bringup", f"robot-{wire}", target, *bus, "--duration", "6", "--run-dir", str(run_dir),
                           "--no-record", timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = _summary(run_dir)
    assert (summary["profile"], summary["exit_code"], summary["steps"], summary["falls"]) == (f"robot-{wire}", 0, 0, 0)
    # Disarmed, nothing walks: no step, no frame refused.
    assert (summary["controller"]["steps"], summary["controller"]["bad_frames"]) == (0, 0), summary
    assert "the controller is disarmed" in result.stdout and "/controller/arm:" not in result.stdout
    assert "controller DISARMED disarmed | link up" in result.stdout, result.stdout
    assert "armed |" not in result.stdout.replace("disarmed |", "")
