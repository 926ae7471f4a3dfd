"""The ROS messages of the walker's frames: ``/tf``, ``/tf_static`` and ``walker/markers``.

Built from the pure values of :mod:`kw_contract.frames`, by the simulator and the motion-capture
replay alike. The message classes are plain Python objects: nothing here needs a ROS context.

The markers draw the model itself, beside the URDF's robot: the slope under the walker, each link
as a line and each point mass as a sphere (in the links' own frames and ``frame_locked``, so that
RViz and Foxglove move them with every ``/tf`` between two marker arrays), and the last
footprints on the slope.
"""
from __future__ import annotations

from typing import Optional, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, TransformStamped
from std_msgs.msg import ColorRGBA
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from kw_contract.frames import (
    HIP, PAIR_COLOURS, SLOPE, Footprint, Geometry, Transform, link_frame, stance_foot_on_slope,
)
from kw_contract.joints import LegPair

SLOPE_AHEAD = 2.0
"""m of slope drawn ahead of the stance foot (and behind it)."""
SLOPE_WIDTH = 0.5
SLOPE_THICKNESS = 0.01
LINE_WIDTH = 0.015
HIP_MASS_DIAMETER = 0.06
"""m: the hip's sphere; the others scale with the cube root of their mass."""
FOOTPRINT_SIZE = (0.06, 0.04, 0.004)
_SLOPE_COLOUR = (0.55, 0.5, 0.45, 0.8)
_MASS_COLOUR = (0.85, 0.3, 0.1, 1.0)


def tf_message(transforms: Sequence[Transform], stamp: Time, msg: Optional[TFMessage] = None) -> TFMessage:
    """The TFMessage of ``transforms``, each stamped ``stamp``; into ``msg`` (one this function
    filled before with the same frames) if given, since filling costs less than building."""
    if msg is None or len(msg.transforms) != len(transforms):
        msg = TFMessage(transforms=[TransformStamped() for _ in transforms])
    for out, t in zip(msg.transforms, transforms):
        out.header.stamp = stamp
        out.header.frame_id = t.parent
        out.child_frame_id = t.child
        translation, rotation = out.transform.translation, out.transform.rotation
        translation.x, translation.y, translation.z = t.x, 0.0, t.z
        rotation.x, rotation.y, rotation.z, rotation.w = t.quaternion()
    return msg


def _colour(rgba: tuple[float, float, float, float]) -> ColorRGBA:
    return ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _marker(ns: str, marker_id: int, kind: int, frame: str, stamp: Time, rgba: tuple[float, float, float, float],
            scale: tuple[float, float, float], position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Marker:
    marker = Marker(ns=ns, id=marker_id, type=kind, action=Marker.ADD, color=_colour(rgba), frame_locked=True)
    marker.header.stamp = stamp
    marker.header.frame_id = frame
    marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = position
    marker.pose.orientation.w = 1.0
    marker.scale.x, marker.scale.y, marker.scale.z = scale
    return marker


def _mass_marker(marker_id: int, frame: str, z: float, mass: float, geometry: Geometry, stamp: Time) -> Marker:
    d = HIP_MASS_DIAMETER * (mass / geometry.hip_mass) ** (1.0 / 3.0)
    return _marker("masses", marker_id, Marker.SPHERE, frame, stamp, _MASS_COLOUR, (d, d, d), (0.0, 0.0, z))


def markers(geometry: Geometry, footprints: Sequence[Footprint], stamp: Time) -> MarkerArray:
    """The slope (around the last footprint), the links, the point masses and ``footprints``."""
    around = footprints[-1].position if footprints else 0.0
    slope = _marker("slope", 0, Marker.CUBE, SLOPE, stamp, _SLOPE_COLOUR,
                    (2 * SLOPE_AHEAD, SLOPE_WIDTH, SLOPE_THICKNESS), (around, 0.0, -0.5 * SLOPE_THICKNESS))
    out = [slope, _mass_marker(0, HIP, 0.0, geometry.hip_mass, geometry, stamp)]
    for pair in LegPair:
        for k, (link, length) in enumerate((("thigh", geometry.thigh), ("shank", geometry.shank))):
            line = _marker("links", 2 * int(pair) + k, Marker.LINE_STRIP, link_frame(pair, link), stamp,
                           PAIR_COLOURS[pair], (LINE_WIDTH, 0.0, 0.0))
            line.points = [Point(), Point(z=-length)]
            out.append(line)
        out.append(_mass_marker(1 + 2 * int(pair), link_frame(pair, "thigh"), -geometry.thigh_mass_below_hip,
                                geometry.thigh_mass, geometry, stamp))
        out.append(_mass_marker(2 + 2 * int(pair), link_frame(pair, "shank"), -geometry.shank_mass_below_knee,
                                geometry.shank_mass, geometry, stamp))
    prints = _marker("footprints", 0, Marker.CUBE_LIST, SLOPE, stamp, (1.0, 1.0, 1.0, 1.0), FOOTPRINT_SIZE)
    for footprint in footprints:
        x, z = stance_foot_on_slope(geometry, footprint.position, footprint.height)
        prints.points.append(Point(x=x, z=z + 0.5 * FOOTPRINT_SIZE[2]))
        prints.colors.append(_colour(PAIR_COLOURS[footprint.pair]))
    out.append(prints)
    return MarkerArray(markers=out)
