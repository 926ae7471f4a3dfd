"""A URDF of the planar walker, from its parameters, for RViz through robot_state_publisher.

The tree is rooted at ``hip``, a frame that keeps gravity's vertical (the walker has no torso).
Each leg pair hangs from it: ``<pair>_thigh`` on joint ``<pair>_hip``, ``<pair>_shank`` on joint
``<pair>_knee``, with the joint conventions of :mod:`kw_contract.joints` (hip: axis (0, -1, 0),
positive with the knee ahead; knee: axis (0, 1, 0), flexion positive). The inertias are the
model's point masses (Fig. 3-1): ``mH`` at the hip, ``mt`` on each thigh at ``b2`` below the hip,
``ms`` on each shank at ``b1`` below the knee; a pair of legs is one link, as in the model. The
visuals draw the robot's four legs: the inner pair close together, the outer pair wider apart.
"""
from __future__ import annotations

from kw_walker import WalkerParams

# Lateral offsets of the drawn legs (m): visual only, the model is planar.
_LEG_OFFSETS = {"inner": (-0.04, 0.04), "outer": (-0.16, 0.16)}
_COLOURS = {"inner": "0.2 0.6 0.2 1", "outer": "0.2 0.3 0.8 1"}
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


def _leg_visuals(pair: str, length: float) -> str:
    parts = []
    for y in _LEG_OFFSETS[pair]:
        parts.append(
            f'    <visual>\n      <origin xyz="0 {y:.6g} {-length / 2:.6g}"/>\n'
            f'      <geometry><box size="0.03 0.02 {length:.6g}"/></geometry>\n'
            f'      <material name="{pair}"><color rgba="{_COLOURS[pair]}"/></material>\n    </visual>\n'
        )
    return "".join(parts)


def walker_urdf(params: WalkerParams, name: str = "kneed_walker") -> str:
    """The URDF text of the walker with these parameters."""
    links = [
        f'  <link name="hip">\n{_inertial(params.mH, 0.0)}'
        f'    <visual>\n      <geometry><box size="0.05 {2 * _LEG_OFFSETS["outer"][1] + 0.04:.6g} 0.04"/></geometry>\n'
        f'      <material name="hip"><color rgba="0.5 0.5 0.5 1"/></material>\n    </visual>\n  </link>\n'
    ]
    joints = []
    for pair in ("inner", "outer"):
        hip_joint, knee_joint = f"{pair}_hip", f"{pair}_knee"
        links.append(f'  <link name="{pair}_thigh">\n{_inertial(params.mt, -params.b2)}{_leg_visuals(pair, params.lt)}  </link>\n')
        links.append(f'  <link name="{pair}_shank">\n{_inertial(params.ms, -params.b1)}{_leg_visuals(pair, params.ls)}  </link>\n')
        joints.append(
            f'  <joint name="{hip_joint}" type="revolute">\n    <parent link="hip"/>\n    <child link="{pair}_thigh"/>\n'
            f'    <origin xyz="0 0 0"/>\n    <axis xyz="0 -1 0"/>\n'
            f'    <limit lower="{_HIP_LIMITS[0]}" upper="{_HIP_LIMITS[1]}" effort="0" velocity="100"/>\n  </joint>\n'
        )
        joints.append(
            f'  <joint name="{knee_joint}" type="revolute">\n    <parent link="{pair}_thigh"/>\n'
            f'    <child link="{pair}_shank"/>\n    <origin xyz="0 0 {-params.lt:.6g}"/>\n    <axis xyz="0 1 0"/>\n'
            f'    <limit lower="{_KNEE_LIMITS[0]}" upper="{_KNEE_LIMITS[1]}" effort="0" velocity="100"/>\n  </joint>\n'
        )
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n{"".join(links)}{"".join(joints)}</robot>\n'


def main() -> None:
    """Print the URDF of the default parameters (the file shipped in ``urdf/``)."""
    from kw_walker import preset

    print(walker_urdf(preset("default")), end="")


if __name__ == "__main__":
    main()
