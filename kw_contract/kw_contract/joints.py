"""The one place that maps the model's angles onto the robot's joints.

The model (thesis Fig. 3-1) describes a step with three absolute link angles, each measured
from the true vertical, positive when the link's lower end is ahead of its upper end (the
walker moves towards +x):

- q1: the stance leg, one straight link from the stance foot to the hip;
- q2: the swing thigh; q3: the swing shank.

The robot has two leg pairs, the inner pair (the two inner legs, one link in the model) and
the outer pair. Which pair stands changes at every heel strike. The robot's joints, as
published on ``joint_states`` (sensor_msgs/JointState) and written in the URDF, are:

- ``inner_hip``, ``outer_hip``: the thigh's angle from the vertical hip frame (the hip frame
  keeps gravity's vertical, it has no torso to follow), rad, positive when the knee is
  ahead of the hip (flexion). URDF axis (0, -1, 0) in the ROS frame x forward, y left, z up.
- ``inner_knee``, ``outer_knee``: knee flexion, thigh angle minus shank angle, rad, 0 with
  the leg straight and positive when the shank trails the thigh. URDF axis (0, 1, 0). The
  knee cap keeps it at or above 0.

A stance leg is straight, so its knee is 0 and its hip is q1. Velocities follow the same
maps. Nothing here depends on ROS, so the simulator, the motion capture, the controller and the
tests share it. The model library keeps the same pair convention as ``kw_walker.LegPair`` (it
installs without this package); the maps take either, by value.
"""
from __future__ import annotations

from enum import IntEnum
from typing import Sequence, TypeVar

JOINT_NAMES: tuple[str, str, str, str] = ("inner_hip", "inner_knee", "outer_hip", "outer_knee")
"""The order of the joints in every JointState this project publishes."""


class LegPair(IntEnum):
    """A pair of legs of the robot; the values match the kw_msgs LEG_PAIR_* constants."""

    INNER = 0
    OUTER = 1

    def other(self) -> "LegPair":
        """Return the other pair (the one that swings when this one stands)."""
        return LegPair(1 - self)


T = TypeVar("T")


def inner_outer(stance_value: T, swing_value: T, stance: int) -> tuple[T, T]:
    """(inner pair's, outer pair's) value from (stance pair's, swing pair's) value, with the pair
    ``stance`` (a :class:`LegPair`, or the model's, or the value of either) standing.

    Any value per pair: angles, their rates, a leg's link values, arrays of them.
    """
    return (stance_value, swing_value) if stance == LegPair.INNER else (swing_value, stance_value)


def stance_swing(inner_value: T, outer_value: T, stance: int) -> tuple[T, T]:
    """(stance pair's, swing pair's) value from (inner pair's, outer pair's): the inverse of
    :func:`inner_outer` (the same swap, read the other way)."""
    return inner_outer(inner_value, outer_value, stance)


def _pair_joints(thigh: float, shank: float) -> tuple[float, float]:
    """Hip and knee of one pair from its thigh and shank angles from the vertical."""
    return thigh, thigh - shank


def joint_positions(q: Sequence[float], stance: int) -> list[float]:
    """Joint positions in ``JOINT_NAMES`` order from the model angles (q1, q2, q3), rad, with the
    pair ``stance`` (a :class:`LegPair`, or the model's, or the value of either) standing."""
    q1, q2, q3 = q
    stance_joints = _pair_joints(q1, q1)
    swing_joints = _pair_joints(q2, q3)
    inner, outer = inner_outer(stance_joints, swing_joints, stance)
    return [inner[0], inner[1], outer[0], outer[1]]


def joint_velocities(dq: Sequence[float], stance: int) -> list[float]:
    """Joint velocities in ``JOINT_NAMES`` order from the model rates (dq1, dq2, dq3), rad/s.

    The maps are linear, so the rates map exactly as the angles do.
    """
    return joint_positions(dq, stance)
