"""A URDF of the planar walker, from its parameters, for RViz and Foxglove (with ``/tf``).

The tree is rooted at ``hip``, a frame that keeps gravity's vertical (the walker has no torso).
Each leg pair hangs from it: ``<pair>_thigh`` on joint ``<pair>_hip``, ``<pair>_shank`` on joint
``<pair>_knee``, with the joint conventions of :mod:`kw_contract.joints` (hip: axis (0, -1, 0),
positive with the knee ahead; knee: axis (0, 1, 0), flexion positive), and ``<pair>_foot`` at the
shank's end on the fixed joint ``<pair>_sole``. The link names are the frames of
:mod:`kw_contract.frames`, whose tree hangs the hip from the stance foot on the slope. The inertias
are the model's point masses (Fig. 3-1): ``mH`` at the hip, ``mt`` on each thigh at ``b2`` below
the hip, ``ms`` on each shank at ``b1`` below the knee; a pair of legs is one link, as in the model.
The visuals draw the robot's four legs: the inner pair close together, the outer pair wider apart.
"""
from __future__ import annotations

from kw_contract.frames import HIP, PAIR_COLOURS, Geometry, link_frame, pair_name
from kw_contract.joints import LegPair
from kw_walker import WalkerParams

# Lateral offsets of the drawn legs (m): visual only, the model is planar.
_LEG_OFFSETS = {LegPair.INNER: (-0.04, 0.04), LegPair.OUTER: (-0.16, 0.16)}
_FOOT_DIAMETER = 0.03
# Point masses get a tiny inertia: URDF consumers reject zero inertia tensors.
_POINT_INERTIA = 1e-6
# The knee cap stops the knee at straight; the hip and knee limits are generous.
_HIP_LIMITS = (-1.5, 1.5)
_KNEE_LIMITS = (0.0, 2.5)


def _inertial(mass: float, z: float) -> str:
    i = _POINT_INERTIA
    return (
        f'    <inertial>\n      <origin xyz="0 0 {z:.6g}"/>\n      <mass value="{mass:.6g}"/>\n'
        f'      <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/>\n    </inertial>\n'
    )


def _material(pair: LegPair) -> str:
    rgba = " ".join(f"{c:g}" for c in PAIR_COLOURS[pair])
    return f'      <material name="{pair_name(pair)}"><color rgba="{rgba}"/></material>\n'


def _leg_visuals(pair: LegPair, length: float) -> str:
    parts = []
    for y in _LEG_OFFSETS[pair]:
        parts.append(
            f'    <visual>\n      <origin xyz="0 {y:.6g} {-length / 2:.6g}"/>\n'
            f'      <geometry><box size="0.03 0.02 {length:.6g}"/></geometry>\n{_material(pair)}    </visual>\n'
        )
    return "".join(parts)


def _foot_visuals(pair: LegPair) -> str:
    return "".join(
        f'    <visual>\n      <origin xyz="0 {y:.6g} 0"/>\n'
        f'      <geometry><sphere radius="{_FOOT_DIAMETER / 2:.6g}"/></geometry>\n{_material(pair)}    </visual>\n'
        for y in _LEG_OFFSETS[pair])


def walker_urdf(params: WalkerParams, name: str = "kneed_walker") -> str:
    """The URDF text of the walker with these parameters."""
    geometry = Geometry.of(params)
    links = [
        f'  <link name="{HIP}">\n{_inertial(params.mH, 0.0)}'
        f'    <visual>\n      <geometry><box size="0.05 {2 * _LEG_OFFSETS[LegPair.OUTER][1] + 0.04:.6g} 0.04"/></geometry>\n'
        f'      <material name="hip"><color rgba="0.5 0.5 0.5 1"/></material>\n    </visual>\n  </link>\n'
    ]
    joints = []
    for pair in LegPair:
        prefix = pair_name(pair)
        thigh, shank, foot = (link_frame(pair, link) for link in ("thigh", "shank", "foot"))
        links.append(f'  <link name="{thigh}">\n{_inertial(params.mt, -params.b2)}'
                     f'{_leg_visuals(pair, geometry.thigh)}  </link>\n')
        links.append(f'  <link name="{shank}">\n{_inertial(params.ms, -params.b1)}'
                     f'{_leg_visuals(pair, geometry.shank)}  </link>\n')
        links.append(f'  <link name="{foot}">\n{_foot_visuals(pair)}  </link>\n')
        joints.append(
            f'  <joint name="{prefix}_hip" type="revolute">\n    <parent link="{HIP}"/>\n    <child link="{thigh}"/>\n'
            f'    <origin xyz="0 0 0"/>\n    <axis xyz="0 -1 0"/>\n'
            f'    <limit lower="{_HIP_LIMITS[0]}" upper="{_HIP_LIMITS[1]}" effort="0" velocity="100"/>\n  </joint>\n'
        )
        joints.append(
            f'  <joint name="{prefix}_knee" type="revolute">\n    <parent link="{thigh}"/>\n'
            f'    <child link="{shank}"/>\n    <origin xyz="0 0 {-geometry.thigh:.6g}"/>\n    <axis xyz="0 1 0"/>\n'
            f'    <limit lower="{_KNEE_LIMITS[0]}" upper="{_KNEE_LIMITS[1]}" effort="0" velocity="100"/>\n  </joint>\n'
        )
        joints.append(
            f'  <joint name="{prefix}_sole" type="fixed">\n    <parent link="{shank}"/>\n'
            f'    <child link="{foot}"/>\n    <origin xyz="0 0 {-geometry.shank:.6g}"/>\n  </joint>\n'
        )
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n{"".join(links)}{"".join(joints)}</robot>\n'


def main() -> None:
    """Print the URDF of the default parameters (the file shipped in ``urdf/``)."""
    from kw_walker import preset

    print(walker_urdf(preset("default")), end="")


if __name__ == "__main__":
    main()
