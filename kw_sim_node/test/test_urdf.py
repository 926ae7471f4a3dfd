"""The URDF carries the model's masses and, through its joints, the model's geometry; the /tf
tree puts the walker where the model's own kinematics put it, and agrees with the URDF.

Both are checked against references of their own: the URDF read as XML with forward kinematics
written here (Rodrigues' formula on each joint's axis), the tf messages composed here as 4x4
matrices from their quaternions, and the model's named points (``kw_walker.points``) with the
stance foot where the walker put it (``Event.stance_foot``, ``Walker.stance_foot_xy``).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from kw_contract import frame_msgs, frames
from kw_contract.joints import JOINT_NAMES, LegPair, joint_positions
from kw_sim_node import messages
from kw_sim_node.pacing import PublishGrid, SamplePoint, timeline
from kw_sim_node.urdf import walker_urdf
from kw_walker import EventType, RandomTerrain, SimConfig, points, preset, walker_at_fixed_point

SHIPPED = Path(__file__).resolve().parents[1] / "urdf" / "kneed_walker.urdf"


def _rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix."""
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _frames(robot: ET.Element, positions: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pose (R, p) of every link in the root 'hip', walking the joints (revolute and fixed) from it."""
    poses = {"hip": (np.eye(3), np.zeros(3))}
    joints = robot.findall("joint")
    while len(poses) < len(robot.findall("link")):
        for joint in joints:
            parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
            if parent in poses and child not in poses:
                R, p = poses[parent]
                origin = np.array([float(v) for v in joint.find("origin").get("xyz").split()])
                if joint.get("type") == "fixed":
                    turn = np.eye(3)
                else:
                    axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
                    turn = _rot_axis(axis, positions[joint.get("name")])
                poses[child] = (R @ turn, p + R @ origin)
    return poses


def _matrix(transform) -> np.ndarray:
    """The 4x4 homogeneous matrix of a geometry_msgs/TransformStamped (unit quaternion to rotation)."""
    q, t = transform.transform.rotation, transform.transform.translation
    x, y, z, w = q.x, q.y, q.z, q.w
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = t.x, t.y, t.z
    return m


def _composed(messages_: list, root: str) -> dict[str, np.ndarray]:
    """Every frame's 4x4 pose in ``root``, composing the TransformStamped of tf messages down the tree."""
    edges = {t.child_frame_id: t for msg in messages_ for t in msg.transforms}
    assert len(edges) == sum(len(msg.transforms) for msg in messages_), "a frame has two parents"
    poses = {root: np.eye(4)}
    while True:
        grown = {child: poses[t.header.frame_id] @ _matrix(t) for child, t in edges.items()
                 if child not in poses and t.header.frame_id in poses}
        if not grown:
            return poses
        poses.update(grown)


def test_shipped_urdf_is_the_generated_one():
    assert SHIPPED.read_text() == walker_urdf(preset("default"))


def test_masses_and_joints():
    params = preset("default")
    robot = ET.fromstring(walker_urdf(params))
    assert {j.get("name") for j in robot.findall("joint") if j.get("type") == "revolute"} == set(JOINT_NAMES)
    assert {j.get("name") for j in robot.findall("joint") if j.get("type") == "fixed"} == {"inner_sole", "outer_sole"}
    # The feet are massless points (no inertial), as in the model.
    total = sum(float(link.find("inertial/mass").get("value")) for link in robot.findall("link")
                if link.find("inertial") is not None)
    assert [link.get("name") for link in robot.findall("link") if link.find("inertial") is None] == ["inner_foot",
                                                                                                    "outer_foot"]
    assert total == pytest.approx(params.mH + 2 * (params.mt + params.ms))


@pytest.mark.parametrize("stance", list(LegPair))
def test_urdf_kinematics_match_the_model(stance):
    """Knee and foot of the swing pair where the model puts them: hip + lt e(q2) + ls e(q3),
    e(q) = (sin q, 0, -cos q) in x forward, z up; the stance foot at hip + L e(q1)."""
    params = preset("default")
    robot = ET.fromstring(walker_urdf(params))
    q = (0.1877, -0.2884, -0.6)
    positions = dict(zip(JOINT_NAMES, joint_positions(q, stance)))
    poses = _frames(robot, positions)
    e = lambda a: np.array([math.sin(a), 0.0, -math.cos(a)])  # noqa: E731
    swing, stand = stance.other().name.lower(), stance.name.lower()
    R_shank, p_knee = poses[f"{swing}_shank"]
    np.testing.assert_allclose(p_knee, params.lt * e(q[1]), atol=1e-12)
    np.testing.assert_allclose(p_knee + R_shank @ np.array([0, 0, -params.ls]), params.lt * e(q[1]) + params.ls * e(q[2]), atol=1e-12)
    R_stance, p_stance_knee = poses[f"{stand}_shank"]
    np.testing.assert_allclose(p_stance_knee + R_stance @ np.array([0, 0, -params.ls]), params.L * e(q[0]), atol=1e-12)


def _model_frame(point: np.ndarray, foot: tuple[float, float]) -> np.ndarray:
    """A model point (x forward, y up, from the stance foot) in world coordinates (x, y=0, z up)."""
    return np.array([foot[0] + point[0], 0.0, foot[1] + point[1]])


def _check_against_the_model(tf: dict[str, np.ndarray], q, stance: LegPair, foot: tuple[float, float], params) -> None:
    """Hip, knees, feet and point masses composed from tf (in world) where the model puts them."""
    model = {name: _model_frame(p[0], foot) for name, p in points(np.array(q), params).items()}
    stand, swing = stance, stance.other()

    def at(frame: str, z: float = 0.0) -> np.ndarray:
        return (tf[frame] @ np.array([0.0, 0.0, z, 1.0]))[:3]

    expected = {
        frames.STANCE_FOOT: _model_frame((0.0, 0.0), foot), frames.link_frame(stand, "foot"): _model_frame((0.0, 0.0), foot),
        frames.HIP: model["hip"], frames.link_frame(swing, "shank"): model["swing_knee"],
        frames.link_frame(swing, "foot"): model["swing_foot"],
    }
    for frame, point in expected.items():
        np.testing.assert_allclose(at(frame), point, atol=1e-9, err_msg=frame)
    masses = {"stance_thigh_mass": (stand, "thigh", params.b2), "stance_shank_mass": (stand, "shank", params.b1),
              "swing_thigh_mass": (swing, "thigh", params.b2), "swing_shank_mass": (swing, "shank", params.b1)}
    for name, (pair, link, below) in masses.items():
        np.testing.assert_allclose(at(frames.link_frame(pair, link), -below), model[name], atol=1e-9, err_msg=name)
    # The hip keeps the vertical; the slope frame is pitched down the slope.
    np.testing.assert_allclose(tf[frames.HIP][:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(tf[frames.SLOPE][:3, 0], [math.cos(params.slope), 0.0, -math.sin(params.slope)], atol=1e-15)


def test_the_tf_tree_puts_the_walker_where_the_model_does_on_random_states():
    """Angles anywhere (not only on a gait), either pair standing, the stance foot anywhere on a slope."""
    params = preset("default")
    geometry = frames.Geometry.of(params)
    static = frame_msgs.tf_message(frames.static_transforms(geometry), messages.stamp(0.0))
    rng = np.random.default_rng(7)
    for _ in range(300):
        q = rng.uniform(-0.8, 0.8, 3)
        stance = LegPair(int(rng.integers(2)))
        position, height = rng.uniform(-5, 30), rng.uniform(-0.05, 0.05)
        moving = frames.moving_transforms(geometry, joint_positions(q, stance), stance, position, height)
        tf = _composed([static, frame_msgs.tf_message(moving, messages.stamp(1.0))], frames.WORLD)
        # Where the stance foot is in the model's world: along the nominal slope line, then up.
        along = position + height * math.sin(params.slope)
        foot = (along * math.cos(params.slope), height - along * math.sin(params.slope))
        _check_against_the_model(tf, q, stance, foot, params)


@pytest.mark.parametrize("sigma", [0.0, 0.004])
def test_the_sims_tf_follows_the_walk_to_1e_9_m(sigma: float):
    """/tf as the node builds it, from the samples of a walk over flat and rough ground: the stance
    foot moves at each heel strike to where the walker put it."""
    params = preset("default")
    geometry = frames.Geometry.of(params)
    walker = walker_at_fixed_point(params, SimConfig(), stance=LegPair.OUTER, terrain=RandomTerrain(sigma, seed=3))
    events = walker.advance(3.5)
    heels = [e for e in events if e.type is EventType.HEEL_STRIKE]
    assert len(heels) >= 5 and not walker.fallen
    static = frame_msgs.tf_message(frames.static_transforms(geometry), messages.stamp(0.0))
    samples = [s for s in timeline(walker, PublishGrid(200.0, 0.0).take(0.0, walker.time), events)
               if isinstance(s, SamplePoint)]
    assert len(samples) == 701
    msg = None
    for sample in samples:
        msg = messages.transforms(sample, geometry, msg)
        assert {t.header.stamp.sec * 10**9 + t.header.stamp.nanosec for t in msg.transforms} == {round(sample.t * 1e9)}
        later = [h for h in heels if h.time > sample.t]
        foot = later[0].stance_foot if later else walker.stance_foot_xy
        _check_against_the_model(_composed([static, msg], frames.WORLD), sample.q, sample.stance, foot, params)


def test_the_urdf_and_the_tf_tree_give_every_link_the_same_pose():
    """For the same joint angles, each link's pose in the hip frame: the URDF's forward kinematics
    against the tf messages' (joints and static transforms)."""
    params = preset("thesis")
    geometry = frames.Geometry.of(params)
    robot = ET.fromstring(walker_urdf(params))
    links = {link.get("name") for link in robot.findall("link")}
    rng = np.random.default_rng(11)
    for _ in range(200):
        positions = rng.uniform(-1.2, 1.2, 4)
        urdf = _frames(robot, dict(zip(JOINT_NAMES, positions)))
        tf = _composed([frame_msgs.tf_message(frames.joint_transforms(geometry, positions) +
                                              frames.static_transforms(geometry)[1:], messages.stamp(0.0))], frames.HIP)
        assert set(tf) == links
        for link in links:
            R, p = urdf[link]
            np.testing.assert_allclose(tf[link][:3, :3], R, atol=1e-12, err_msg=link)
            np.testing.assert_allclose(tf[link][:3, 3], p, atol=1e-12, err_msg=link)
