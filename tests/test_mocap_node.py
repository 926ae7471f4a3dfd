"""kw_mocap_node as its own process: replay of a synthetic Vicon export (every frame once, in
order, the generator's angles; /tf putting the hip where the generator had it), the rate factor, parameter refusal, the watch folder with a
malformed file, the estimation service against the parameters that generated the walk, SIGINT."""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from harness import wait_until
from kw_contract import frames, topics
from kw_contract.joints import JOINT_NAMES, LegPair, joint_positions
from kw_contract.qos import qos
from kw_walker import PARAMETER_NAMES, WalkerParams, base_parameters
from kw_mocap_node.estimation import relative_error
from kw_mocap_node.synthetic import write_lab_export, write_synthetic_csv

pytestmark = pytest.mark.ros
TIMEOUT = 20.0
P = WalkerParams()


class Listener:
    """Subscriptions to both mocap topics; arrival times kept (QoS as the node's: reliable, deep)."""

    def __init__(self, client) -> None:
        from kw_msgs.msg import PlanarKinematics
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from tf2_msgs.msg import TFMessage

        self.client = client
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.planar: list = []
        self.joints: list = []
        self.tf: list = []
        self.tf_static: list = []
        self.arrival: list[float] = []
        self.subs = [
            client.node.create_subscription(PlanarKinematics, "/mocap/planar", self._on_planar, deep),
            client.node.create_subscription(JointState, "/mocap/joint_states", self.joints.append, deep),
            client.node.create_subscription(TFMessage, topics.TF.name, self.tf.append, deep),
            client.node.create_subscription(TFMessage, topics.TF_STATIC.name, self.tf_static.append,
                                            qos(topics.TF_STATIC)),
        ]

    def _on_planar(self, msg) -> None:
        self.planar.append(msg)
        self.arrival.append(time.monotonic())

    def matched(self) -> None:
        """Wait until both subscriptions are matched with the node's publishers."""
        self.client.spin_until(lambda: all(s.get_publisher_count() > 0 for s in self.subs), TIMEOUT,
                               "the node's publishers to match")
        self.client.spin_for(0.5)

    def clear(self) -> None:
        self.planar.clear(), self.joints.clear(), self.tf.clear(), self.tf_static.clear(), self.arrival.clear()


def set_parameter(client, name: str, value):
    """Set one parameter of kw_mocap_node; return the SetParametersResult."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    cli = client.node.create_client(SetParameters, "/kw_mocap_node/set_parameters")
    req = SetParameters.Request()
    req.parameters = [Parameter(name, value=value).to_parameter_msg()]
    return client.call(cli, req, TIMEOUT).results[0]


def link_angles(walk) -> np.ndarray:
    """(n, 4) link angles of the simulated walk in kw_msgs LINK_* order (outer thigh, shank, inner thigh, shank)."""
    inner, outer = walk.pair_angles()
    return np.column_stack([outer, inner])


def check_pass(listener: Listener, walk, path: str) -> None:
    """Every frame once, in order, with the generator's angles on both topics."""
    n = walk.time.size
    assert [m.frame_index for m in listener.planar] == list(range(1, n + 1))
    assert len(listener.joints) == n
    assert all(m.source == path for m in listener.planar)
    q = np.array([m.q for m in listener.planar])
    np.testing.assert_allclose(q[:, :4], link_angles(walk), atol=1e-6)
    assert all(m.plane_rotation == pytest.approx(0.2822, abs=1e-8) for m in listener.planar)
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in listener.planar])
    assert np.abs((stamps - stamps[0]) - np.round(walk.time * 1e9)).max() <= 2  # ns
    # Joint states: the simulator's names and convention, in the frames where the pair standing is
    # unambiguous (not at the collisions themselves).
    assert all(tuple(m.name) == JOINT_NAMES for m in listener.joints)
    event_times = np.array([t for t, _ in walk.events])
    far = np.array([np.min(np.abs(event_times - t)) > 2.5 / 100 for t in walk.time])
    pos = np.array([m.position for m in listener.joints])
    ref = np.array([joint_positions(walk.q[i], LegPair(int(walk.stance[i]))) for i in range(n)])
    assert far.sum() > 0.7 * n
    np.testing.assert_allclose(pos[far], ref[far], atol=1e-6)
    check_frames(listener, walk, stamps, far)


def _transform(t) -> frames.Transform:
    """A geometry_msgs/TransformStamped as a planar transform (its rotation is a pitch about y)."""
    r = t.transform.rotation
    assert r.x == r.z == 0.0 and t.transform.translation.y == 0.0
    return frames.Transform(t.header.frame_id, t.child_frame_id, t.transform.translation.x,
                            t.transform.translation.z, 2.0 * np.arctan2(r.y, r.w))


def check_frames(listener: Listener, walk, stamps: np.ndarray, far: np.ndarray) -> None:
    """/tf at every frame's stamp (no link is missing), hanging from the static slope: the hip where
    the generator had it, from the angles alone (within the feet's placement, a few mm a step)."""
    assert [m.header.stamp for m in listener.joints] == [t.transforms[0].header.stamp for t in listener.tf]
    static = [_transform(t) for t in listener.tf_static[-1].transforms]
    assert static[0] == frames.Transform(frames.WORLD, frames.SLOPE, 0.0, 0.0, pytest.approx(walk.params.slope))
    hips = np.array([frames.pose_in(static + [_transform(t) for t in m.transforms], frames.HIP, frames.WORLD)[:2]
                     for m in listener.tf])
    truth = walk.hip()  # x forward, y up, from the first stance foot: the world frame's x and z
    steps = np.array([sum(1 for t, kind in walk.events if kind == "heel_strike" and t <= time) for time in walk.time])
    error = np.linalg.norm(hips - truth, axis=1)
    assert steps[-1] >= 1 and (error[far] <= 0.005 * steps[far] + 1e-6).all(), error[far].max()


def test_replay_parameters_and_estimate(processes, ros_client, tmp_path: Path) -> None:
    from kw_msgs.srv import EstimateParameters

    path = str(tmp_path / "walk.csv")
    walk = write_synthetic_csv(path, rate=100.0, duration=2.0)
    node = processes.start("mocap", "kw_mocap_node", "--ros-args", "-p", "rate_factor:=0.0", "-p", "cutoff:=0.0")
    listener = Listener(ros_client)
    ros_client.wait_for_topics(["/mocap/planar", "/mocap/joint_states"], TIMEOUT)
    listener.matched()

    # Bad values are refused with the reason; the node keeps running.
    res = set_parameter(ros_client, "rate_factor", -1.0)
    assert not res.successful and "rate_factor" in res.reason
    res = set_parameter(ros_client, "file", str(tmp_path / "missing.csv"))
    assert not res.successful and "missing.csv" in res.reason
    # A lab's export is read in the call, and refused: the default map does not fit it.
    lab = tmp_path / "lab.csv"
    write_lab_export(lab)
    res = set_parameter(ros_client, "file", str(lab))
    knee = next(line for line in res.reason.splitlines() if "'Walker:KneeOL'" in line)
    assert not res.successful and "does not fit" in res.reason and "closest present:" in knee and "KW2:KNEE_L_OUT" in knee
    assert node.running()

    # As fast as possible: every frame once, in order, the generator's angles.
    assert set_parameter(ros_client, "file", path).successful
    ros_client.spin_until(lambda: len(listener.planar) >= walk.time.size and len(listener.joints) >= walk.time.size,
                          TIMEOUT, "all frames")
    ros_client.spin_for(0.3)
    check_pass(listener, walk, path)
    n = walk.time.size
    wait_until(lambda: f"finished {path}: {n} of {n} frames published" in node.log(), TIMEOUT, "the end-of-file report")
    assert "report: none" in node.log()

    # The estimate service over the loaded data: the thesis's LLSE (unfiltered at 100 Hz, noise
    # free: within 1 % like the library's round trip) and the weak-form fit.
    cli = ros_client.node.create_client(EstimateParameters, "/mocap/estimate")
    req = EstimateParameters.Request(method="llse", fixed_ms=P.ms, fixed_b1=P.b1)
    resp = ros_client.call(cli, req, TIMEOUT)
    assert resp.success, resp.message
    assert list(resp.parameter_names) == list(PARAMETER_NAMES[:7])
    a = base_parameters(P)
    assert relative_error(np.array(list(resp.parameters) + [a[7], a[8]]), a) < 0.01
    assert len(resp.singular_values) == 7 and resp.condition_number >= 1.0
    full = resp.samples
    req = EstimateParameters.Request(method="weak", fixed_ms=P.ms, fixed_b1=P.b1)
    resp = ros_client.call(cli, req, TIMEOUT)
    assert resp.success, resp.message
    np.testing.assert_allclose(resp.parameters, [P.a1, P.a2, P.b2, P.mH, P.mt], rtol=0.05)
    # An interval: only the first second of the capture (stamps as published).
    first = listener.planar[0].header.stamp
    end_ns = first.sec * 1_000_000_000 + first.nanosec + 1_000_000_000
    req = EstimateParameters.Request(method="llse", fixed_ms=P.ms, fixed_b1=P.b1)
    req.end.sec, req.end.nanosec = divmod(end_ns, 1_000_000_000)
    resp = ros_client.call(cli, req, TIMEOUT)
    assert resp.success and 0 < resp.samples < full, (resp.samples, full)
    resp = ros_client.call(cli, EstimateParameters.Request(method="nope"), TIMEOUT)
    assert not resp.success and "nope" in resp.message

    # The rate factor: 2 s recorded at 4x takes about 0.5 s (generous bounds).
    listener.clear()
    assert set_parameter(ros_client, "rate_factor", 4.0).successful
    assert set_parameter(ros_client, "file", path).successful
    ros_client.spin_until(lambda: len(listener.planar) >= walk.time.size, TIMEOUT, "all frames at 4x")
    took = listener.arrival[-1] - listener.arrival[0]
    assert 0.35 < took < 3.0, took
    assert [m.frame_index for m in listener.planar] == list(range(1, walk.time.size + 1))

    node.stop_and_check()


def test_watch_folder_survives_a_malformed_file(processes, ros_client, tmp_path: Path) -> None:
    folder = tmp_path / "exports"
    folder.mkdir()
    src = str(tmp_path / "walk.csv")
    walk = write_synthetic_csv(src, rate=100.0, duration=1.0)
    node = processes.start("mocap", "kw_mocap_node", "--ros-args", "-p", f"watch_folder:={folder}",
                           "-p", "rate_factor:=0.0")
    listener = Listener(ros_client)
    ros_client.wait_for_topics(["/mocap/planar"], TIMEOUT)
    listener.matched()

    bad = folder / "a_bad.csv"
    bad.write_text("Trajectories\n100\n,,S:A,,\nFrame,Sub Frame,X,Y,Z\n,,mm,mm,mm\n1,0,1,2,oops\n")
    wait_until(lambda: "a_bad.csv, line 6, column 5" in node.log(), TIMEOUT, "the malformed file's report")
    assert "oops" in node.log() and node.running()

    good = str(folder / "b_walk.csv")
    shutil.copy(src, str(folder / ".b_walk.tmp"))
    os.replace(str(folder / ".b_walk.tmp"), good)
    ros_client.spin_until(lambda: len(listener.planar) >= walk.time.size, TIMEOUT, "the new export's frames")
    ros_client.spin_for(0.3)
    check_pass(listener, walk, good)
    node.stop_and_check()


def test_exit_when_done_ends_after_the_last_frame_or_with_the_reason(processes, ros_client, tmp_path: Path) -> None:
    path = str(tmp_path / "walk.csv")
    walk = write_synthetic_csv(path, rate=100.0, duration=1.0)
    listener = Listener(ros_client)
    node = processes.start("mocap", "kw_mocap_node", "--ros-args", "-p", "rate_factor:=0.0", "-p", "exit_when_done:=true")
    ros_client.wait_for_topics(["/mocap/planar", "/mocap/joint_states"], TIMEOUT)
    listener.matched()
    assert set_parameter(ros_client, "file", path).successful
    wait_until(lambda: not node.running(), TIMEOUT, "the node to exit at the end of its file")
    assert node.process.returncode == 0, node.log()
    assert f"kw_mocap_node: replayed {path}: {walk.time.size} frames" in node.log()
    # It waited for its subscribers' acknowledgements: this one has every frame, once, in order.
    ros_client.spin_for(0.5)
    assert [m.frame_index for m in listener.planar] == list(range(1, walk.time.size + 1))

    bad = tmp_path / "bad.csv"
    bad.write_text(open(path).read().replace("\n5,0,", "\n5,0,x", 1))
    # A start-up file that cannot be read: exit 1 with the reason.
    failing = processes.start("failing", "kw_mocap_node", "--ros-args", "-p", "exit_when_done:=true", "-p", f"file:={bad}")
    wait_until(lambda: not failing.running(), TIMEOUT, "the node to exit on its unreadable file")
    assert failing.process.returncode == 1
    assert f"kw_mocap_node: cannot replay {bad}: {bad}, line 10, column 3" in failing.log(), failing.log()
