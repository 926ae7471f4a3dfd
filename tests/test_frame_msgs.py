"""The tf and marker messages are the real ones: the installed tf2_msgs (built from fallback_msgs/
where the install had none) and visualization_msgs have the upstream Kilted type hashes, and what
kw_contract.frame_msgs builds, serialized by rclpy, decodes with rosbags' own Kilted definitions
(an independent CDR decoder) to the values of kw_contract.frames."""
from __future__ import annotations

import json

import pytest
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore

from kw_contract import frame_msgs, frames
from kw_contract.joints import LegPair
from kw_tools.interfaces import package_share, split_type_name
from kw_walker import preset

KILTED = get_typestore(Stores.ROS2_KILTED)
TYPES = ["tf2_msgs/msg/TFMessage", "visualization_msgs/msg/MarkerArray", "visualization_msgs/msg/Marker",
         "visualization_msgs/msg/UVCoordinate", "visualization_msgs/msg/MeshFile"]
GEOMETRY = frames.Geometry.of(preset("default"))


@pytest.mark.parametrize("type_name", TYPES)
def test_the_installed_types_hash_as_upstream_kilted(type_name: str) -> None:
    package, kind, name = split_type_name(type_name)
    description = json.loads((package_share(package) / kind / f"{name}.json").read_text())
    hashes = {h["type_name"]: h["hash_string"] for h in description["type_hashes"]}
    assert hashes[type_name] == KILTED.hash_rihs01(type_name)


def test_a_tf_message_decodes_with_the_upstream_definition() -> None:
    from builtin_interfaces.msg import Time

    transforms = frames.static_transforms(GEOMETRY) + frames.moving_transforms(
        GEOMETRY, [0.1, 0.0, -0.3, 0.2], LegPair.INNER, 3.25, 0.002)
    msg = frame_msgs.tf_message(transforms, Time(sec=12, nanosec=345_000_000))
    decoded = KILTED.deserialize_cdr(bytes(serialize_message(msg)), "tf2_msgs/msg/TFMessage")
    assert len(decoded.transforms) == len(transforms)
    for got, want in zip(decoded.transforms, transforms):
        assert (got.header.frame_id, got.child_frame_id) == (want.parent, want.child)
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == (12, 345_000_000)
        t, r = got.transform.translation, got.transform.rotation
        assert (t.x, t.y, t.z) == (want.x, 0.0, want.z)
        assert (r.x, r.y, r.z, r.w) == want.quaternion()


def test_the_markers_decode_with_the_upstream_definition() -> None:
    from builtin_interfaces.msg import Time

    trail = frames.FootprintTrail()
    for step in range(4):
        trail.update(step, LegPair(step % 2), 0.45 * step, 0.001 * step)
    msg = frame_msgs.markers(GEOMETRY, trail.footprints, Time(sec=3))
    decoded = KILTED.deserialize_cdr(bytes(serialize_message(msg)), "visualization_msgs/msg/MarkerArray")
    by_ns: dict[str, list] = {}
    for marker in decoded.markers:
        by_ns.setdefault(marker.ns, []).append(marker)
    assert {ns: len(m) for ns, m in by_ns.items()} == {"slope": 1, "links": 4, "masses": 5, "footprints": 1}
    prints = by_ns["footprints"][0]
    assert prints.header.frame_id == frames.SLOPE
    assert [p.x for p in prints.points] == pytest.approx([0.0, 0.45, 0.9, 1.35])
    # Each link's line runs down its own frame, as long as the link; the masses sit where the model has them.
    lines = {m.header.frame_id: m.points[1].z for m in by_ns["links"]}
    assert lines == {"inner_thigh": -0.5, "inner_shank": -0.5, "outer_thigh": -0.5, "outer_shank": -0.5}
    masses = {m.header.frame_id: m.pose.position.z for m in by_ns["masses"]}
    assert masses == {"hip": 0.0, "inner_thigh": -0.325, "outer_thigh": -0.325, "inner_shank": -0.125,
                      "outer_shank": -0.125}
    assert all(m.frame_locked for m in decoded.markers)
