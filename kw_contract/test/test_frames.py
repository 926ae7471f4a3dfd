"""The frame tree's pure parts: composition, the step along the slope, the footprint trail and the
decimator that picks the instants of /tf and the markers. (The transforms against the model's
kinematics and the URDF: kw_sim_node/test/test_urdf.py.)"""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from kw_contract import frames
from kw_contract.frames import Decimator, FootprintTrail, Geometry, LegPair, Transform

GEOMETRY = Geometry.of(SimpleNamespace(a1=0.375, b1=0.125, a2=0.175, b2=0.325, mH=0.5, mt=0.5, ms=0.05, slope=0.05))


def test_geometry_of_the_model_parameters() -> None:
    assert (GEOMETRY.thigh, GEOMETRY.shank) == (0.5, 0.5)
    assert (GEOMETRY.thigh_mass_below_hip, GEOMETRY.shank_mass_below_knee) == (0.325, 0.125)


def test_the_tree_is_one_tree_rooted_at_world() -> None:
    every = frames.static_transforms(GEOMETRY) + frames.moving_transforms(GEOMETRY, [0.1, 0.0, -0.2, 0.3],
                                                                           LegPair.INNER, 1.5)
    children = [t.child for t in every]
    assert len(children) == len(set(children)) == 9  # every frame has one parent
    assert {t.parent for t in every} - set(children) == {frames.WORLD}
    assert set(children) == {frames.SLOPE, frames.STANCE_FOOT, frames.HIP} | {
        frames.link_frame(p, link) for p in LegPair for link in frames.LINKS}


def test_pose_in_composes_and_names_a_missing_link() -> None:
    chain = [Transform("a", "b", 1.0, 0.0, math.pi / 2), Transform("b", "c", 1.0, 0.0)]
    # b's x axis points along a's -z after a quarter turn about y.
    assert frames.pose_in(chain, "c", "a") == pytest.approx((1.0, -1.0, math.pi / 2))
    with pytest.raises(ValueError, match="'c' does not hang from 'x'"):
        frames.pose_in(chain, "c", "x")


@pytest.mark.parametrize("stance", list(LegPair))
def test_the_stance_foot_is_where_the_stance_leg_ends(stance: LegPair) -> None:
    """The tree reaches the stance foot twice: from the slope, and down the stance leg's joints."""
    positions = [0.2, 0.0, -0.25, 0.4] if stance is LegPair.INNER else [-0.25, 0.4, 0.2, 0.0]
    every = frames.static_transforms(GEOMETRY) + frames.moving_transforms(GEOMETRY, positions, stance, 2.0, 0.01)
    x, z, _ = frames.pose_in(every, frames.STANCE_FOOT, frames.WORLD)
    xf, zf, _ = frames.pose_in(every, frames.link_frame(stance, "foot"), frames.WORLD)
    assert (xf, zf) == pytest.approx((x, z), abs=1e-12)
    # The stance foot 2 m down the slope and 1 cm above it (vertically).
    assert frames.pose_in(every, frames.STANCE_FOOT, frames.SLOPE)[:2] == pytest.approx((2.0, 0.01 * math.cos(0.05)))


def test_step_along_the_slope_of_a_symmetric_stance() -> None:
    """Both legs straight at +-a from the vertical: the feet are level, 2 L sin a apart horizontally,
    which the slope's x axis (cos g, -sin g) sees as 2 L sin a cos g."""
    a = 0.2
    positions = [a, 0.0, -a, 0.0]  # inner stands with its foot ahead; outer's foot behind
    step = frames.step_along_slope(GEOMETRY, positions, LegPair.OUTER)
    horizontal = (GEOMETRY.thigh + GEOMETRY.shank) * 2 * math.sin(a)
    assert step == pytest.approx(horizontal * math.cos(0.05), abs=1e-12)


def test_the_footprint_trail_takes_each_step_once_and_starts_again_at_a_reset() -> None:
    trail = FootprintTrail(size=3)
    assert trail.update(0, LegPair.OUTER, 0.0)
    assert not trail.update(0, LegPair.OUTER, 0.0)
    for step in range(1, 5):
        assert trail.update(step, LegPair(step % 2), 0.4 * step)
    assert [f.step for f in trail.footprints] == [2, 3, 4]
    assert trail.update(0, LegPair.INNER, 0.0)  # a reset numbers the steps from 0 again
    assert [(f.step, f.pair) for f in trail.footprints] == [(0, LegPair.INNER)]
    assert trail.update(0, LegPair.OUTER, 0.0)  # a reset at step 0 onto the other pair
    assert [(f.step, f.pair) for f in trail.footprints] == [(0, LegPair.OUTER)]


def test_the_decimator_picks_the_first_instant_at_or_after_each_period() -> None:
    decimator = Decimator(100.0)
    stream = [k / 1000 for k in range(0, 101)]  # 1 kHz: every tenth instant is due
    picked = [t for t in stream if decimator.due(t)]
    assert picked == pytest.approx([k / 100 for k in range(11)], abs=1e-15)
    # A stream that does not divide: 30 Hz from 1 kHz takes the first sample at or after k / 30.
    decimator = Decimator(30.0)
    picked = [t for t in stream if decimator.due(t)]
    assert picked == pytest.approx([math.ceil(1000 * k / 30) / 1000 for k in range(4)], abs=1e-15)
    # Forced instants come on top, and the grid goes on from them.
    decimator = Decimator(10.0)
    assert [decimator.due(t, force=t == 0.05) for t in (0.0, 0.05, 0.09, 0.1)] == [True, True, False, True]
    decimator.restart(1.0)
    assert decimator.due(0.11) and not decimator.due(0.5) and decimator.due(1.0)


def test_the_frames_need_nothing_of_ros() -> None:
    """The pure cores import kw_contract.frames: it must load no ROS module (nor the messages)."""
    import subprocess
    import sys

    probe = ("import sys, kw_contract.frames; print(sorted(m for m in sys.modules if m.split('.')[0] in "
             "{'rclpy', 'rosidl_parser', 'tf2_msgs', 'visualization_msgs', 'geometry_msgs', 'builtin_interfaces'}))")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    assert run.stdout.strip() == "[]", run.stdout
