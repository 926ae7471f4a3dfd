"""Projection to the walking plane: known angles -> markers (turned, shifted) -> CSV -> angles."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kw_mocap_node.planar import (
    LINKS,
    SkeletonMapError,
    default_skeleton_map,
    fill_gaps,
    load_skeleton_map,
    project,
    skeleton_map_from_mapping,
)
from kw_mocap_node.synthetic import corrupt, markers_from_angles, write_markers
from kw_mocap_node.vicon import read_vicon_csv
from kw_mocap_node.vicon.writer import write_vicon_csv

LT, LS = 0.5, 0.5


def _walk(n: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 1.0, n)
    inner = np.column_stack([0.2 * np.cos(6 * t), 0.2 * np.cos(6 * t) - 0.3 * np.sin(3 * t) ** 2])
    outer = np.column_stack([-0.25 * np.cos(6 * t + 0.3), -0.25 * np.cos(6 * t + 0.3) - 0.1 * t])
    hip = np.column_stack([0.8 * t, 0.95 + 0.01 * np.sin(12 * t)])
    return hip, inner, outer


@pytest.mark.parametrize("phi", [0.2822, -2.5, 0.0])
def test_angles_and_plane_rotation_recovered(tmp_path: Path, phi: float) -> None:
    hip, inner, outer = _walk()
    markers = markers_from_angles(hip, inner, outer, LT, LS, plane_rotation=phi, origin=(1.5, -2.0, 0.1))
    path = tmp_path / "walk.csv"
    write_markers(path, 100.0, markers, decimals=6)  # 1e-9 m resolution
    planar = project(read_vicon_csv(path), default_skeleton_map())
    assert planar.plane_rotation == pytest.approx(phi, abs=1e-8)
    assert not planar.flipped
    np.testing.assert_allclose(planar.link("inner_thigh"), inner[:, 0], atol=1e-8)
    np.testing.assert_allclose(planar.link("inner_shank"), inner[:, 1], atol=1e-8)
    np.testing.assert_allclose(planar.link("outer_thigh"), outer[:, 0], atol=1e-8)
    np.testing.assert_allclose(planar.link("outer_shank"), outer[:, 1], atol=1e-8)
    assert np.isnan(planar.link("hip_bar")).all()  # not in the map
    np.testing.assert_allclose(planar.time, np.arange(200) / 100.0)


def test_swapped_left_right_is_flipped_and_still_right(tmp_path: Path) -> None:
    hip, inner, outer = _walk()
    markers = markers_from_angles(hip, inner, outer, LT, LS, plane_rotation=1.0)
    path = tmp_path / "walk.csv"
    write_markers(path, 100.0, markers)
    smap = default_skeleton_map()
    smap.left, smap.right = smap.right, smap.left
    planar = project(read_vicon_csv(path), smap)
    assert planar.flipped
    assert planar.plane_rotation == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(planar.link("outer_shank"), outer[:, 1], atol=1e-8)


def test_travel_method_and_y_up_vertical(tmp_path: Path) -> None:
    hip, inner, outer = _walk()
    markers = markers_from_angles(hip, inner, outer, LT, LS, plane_rotation=0.4)
    # Re-express in a Y-up frame: (X, Y, Z)_zup = (Z', X', Y')  i.e. new = (y, z, x).
    yup = {k: v[:, [1, 2, 0]] for k, v in markers.items()}
    path = tmp_path / "yup.csv"
    write_markers(path, 100.0, yup)
    smap = default_skeleton_map()
    smap.vertical = "Y"
    smap.plane_method = "travel"
    planar = project(read_vicon_csv(path), smap)
    # Travel: the hip's net horizontal displacement sets +x; the hip moved along +x in-plane.
    assert planar.plane_rotation == pytest.approx(0.4, abs=1e-7)
    np.testing.assert_allclose(planar.link("inner_shank"), inner[:, 1], atol=1e-7)


def test_segment_axis_links(tmp_path: Path) -> None:
    """A link given by a segment's helical rotation and a local axis."""
    n = 50
    theta = np.linspace(-0.4, 0.3, n)
    # The segment rotates about the lateral (y) axis: the local -z axis then points down and
    # forward by theta, which is the model's angle (lower end ahead when theta > 0).
    rotvec = np.column_stack([np.zeros(n), theta, np.zeros(n)])
    seg = np.hstack([rotvec, np.zeros((n, 3))])
    hip, inner, outer = _walk(n)
    markers = markers_from_angles(hip, inner, outer, LT, LS)
    path = tmp_path / "seg.csv"
    write_vicon_csv(path, 100.0, markers=markers, segments={"Walker:HipBar": seg})
    smap = skeleton_map_from_mapping(
        {
            "plane": {"method": "fixed", "angle": 0.0},
            "links": {
                **{k: v for k, v in _default_links().items()},
                "hip_bar": {"segment": "Walker:HipBar", "axis": [0, 0, -1]},
            },
        }
    )
    planar = project(read_vicon_csv(path), smap)
    np.testing.assert_allclose(planar.link("hip_bar"), -theta, atol=1e-8)


def _default_links() -> dict:
    s = "Walker"
    return {
        "outer_thigh": {"upper": f"{s}:HipOL", "lower": f"{s}:KneeOL"},
        "outer_shank": {"upper": f"{s}:KneeOL", "lower": f"{s}:FootOL"},
        "inner_thigh": {"upper": [f"{s}:HipIL", f"{s}:HipIR"], "lower": [f"{s}:KneeIL", f"{s}:KneeIR"]},
        "inner_shank": {"upper": [{"segment": "Walker:HipBar"}], "lower": f"{s}:FootIL"},
    }


def test_fill_gaps_linear_up_to_n() -> None:
    x = np.array([0.0, np.nan, np.nan, 3.0, np.nan, np.nan, np.nan, 7.0, np.nan])
    np.testing.assert_array_equal(fill_gaps(x[:, None], 2)[:, 0][:4], [0, 1, 2, 3])
    out = fill_gaps(x[:, None], 2)[:, 0]
    assert np.isnan(out[4:7]).all() and np.isnan(out[8])
    np.testing.assert_array_equal(fill_gaps(x[:, None], 3)[:, 0][3:8], [3, 4, 5, 6, 7])


def test_gap_policy_in_projection(tmp_path: Path) -> None:
    hip, inner, outer = _walk()
    markers = markers_from_angles(hip, inner, outer, LT, LS)
    markers["Walker:KneeOL"][50:53] = np.nan
    markers["Walker:KneeOL"][100:110] = np.nan
    path = tmp_path / "gaps.csv"
    write_markers(path, 100.0, markers)
    vf = read_vicon_csv(path)
    assert vf.trajectories.gaps()["Walker:KneeOL"].runs == ((51, 53), (101, 110))
    leave = project(vf, default_skeleton_map())
    assert np.isnan(leave.link("outer_thigh")[50:53]).all()
    smap = default_skeleton_map()
    smap.gaps = type(smap.gaps)("fill", 5)
    filled = project(vf, smap)
    assert np.isfinite(filled.link("outer_thigh")[50:53]).all()
    # Linear filling of a 3-frame gap of a smooth curve: error of the order of (3 dt)^2 curvature.
    np.testing.assert_allclose(filled.link("outer_thigh")[50:53], outer[50:53, 0], atol=2e-3)
    assert np.isnan(filled.link("outer_thigh")[100:110]).all()


def test_noise_is_seeded_and_sized() -> None:
    hip, inner, outer = _walk()
    m = markers_from_angles(hip, inner, outer, LT, LS)
    a = corrupt(m, noise=1e-3, seed=4)
    b = corrupt(m, noise=1e-3, seed=4)
    d = np.concatenate([(a[k] - m[k]).ravel() for k in m])
    assert np.array_equal(a["Walker:HipIL"], b["Walker:HipIL"])
    assert np.std(d) == pytest.approx(1e-3, rel=0.05)


_GOOD = {k: {"upper": "A", "lower": "B"} for k in LINKS[:4]}


@pytest.mark.parametrize(
    ("data", "words"),
    [
        ({"links": {}}, "missing"),
        ({"links": {**_GOOD, "outer_thigh": {"upper": "A"}}}, r"links.outer_thigh\[0\]: expected keys"),
        ({"vertical": "W", "links": _GOOD}, "vertical"),
        ({"plane": {"method": "moon"}, "links": _GOOD}, "plane.method"),
        ({"plane": {"method": "hip_axis"}, "links": _GOOD}, "plane.left"),
        ({"plane": {"method": "fixed"}, "gaps": {"policy": "fill", "max_frames": 0}, "links": _GOOD}, "max_frames"),
        ({"links": {**_GOOD, "knee": {}}}, "unknown link"),
        ({"links": {**_GOOD, "hip_bar": {"segment": "S", "axis": [0, 0]}}}, "axis: expected three"),
    ],
)
def test_bad_skeleton_maps_name_the_field(data: dict, words: str) -> None:
    with pytest.raises(SkeletonMapError, match=words):
        skeleton_map_from_mapping(data, source="map.yaml")


def test_yaml_map_and_unknown_marker(tmp_path: Path) -> None:
    p = tmp_path / "map.yaml"
    p.write_text(
        "plane: {method: fixed, angle: 0.1}\nlinks:\n"
        + "".join(f"  {k}: {{upper: Walker:HipIL, lower: Walker:Nope}}\n" for k in LINKS[:4])
    )
    smap = load_skeleton_map(p)
    assert smap.plane_angle == 0.1
    hip, inner, outer = _walk(10)
    csv = tmp_path / "w.csv"
    write_markers(csv, 100.0, markers_from_angles(hip, inner, outer, LT, LS))
    with pytest.raises(SkeletonMapError, match="Nope"):
        project(read_vicon_csv(csv), smap)
    p.write_text("links: [unclosed\n")
    with pytest.raises(SkeletonMapError, match="line 2"):
        load_skeleton_map(p)
    assert math.isfinite(smap.plane_angle)
