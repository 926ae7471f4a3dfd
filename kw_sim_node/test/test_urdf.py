"""The URDF carries the model's masses and, through its joints, the model's geometry."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from kw_contract.joints import JOINT_NAMES, LegPair, joint_positions
from kw_sim_node.urdf import walker_urdf
from kw_walker import preset

SHIPPED = Path(__file__).resolve().parents[1] / "urdf" / "kneed_walker.urdf"


def _rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix."""
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _frames(robot: ET.Element, positions: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World pose (R, p) of every link, walking the joints from the root 'hip'."""
    poses = {"hip": (np.eye(3), np.zeros(3))}
    joints = robot.findall("joint")
    while len(poses) < len(robot.findall("link")):
        for joint in joints:
            parent, child = joint.find("parent").get("link"), joint.find("child").get("link")
            if parent in poses and child not in poses:
                R, p = poses[parent]
                origin = np.array([float(v) for v in joint.find("origin").get("xyz").split()])
                axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
                poses[child] = (R @ _rot_axis(axis, positions[joint.get("name")]), p + R @ origin)
    return poses


def test_shipped_urdf_is_the_generated_one():
    assert SHIPPED.read_text() == walker_urdf(preset("default"))


def test_masses_and_joints():
    params = preset("default")
    robot = ET.fromstring(walker_urdf(params))
    assert {j.get("name") for j in robot.findall("joint")} == set(JOINT_NAMES)
    total = sum(float(link.find("inertial/mass").get("value")) for link in robot.findall("link"))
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
