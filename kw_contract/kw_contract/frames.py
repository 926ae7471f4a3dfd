"""The walker's coordinate frames (tf) and the transforms between them, from its joint angles.

One tree for every publisher of ``/tf`` (the simulator, the motion-capture replay), written with
the URDF's link names (``kw_sim_node/urdf.py`` takes them from here). The conventions are REP 103's:
x forward, y left, z up. The walker moves in the x-z plane (its sagittal plane), so every rotation
is a pitch about y; a positive pitch turns x towards -z (down), which is how the slope is pitched::

    world                  z up (the true vertical); origin: the first stance foot
     └ slope               static: pitched by the slope angle, x down the slope, z its normal
        └ stance_foot      the stance foot on the slope, slope-aligned; jumps at each heel strike
           └ hip           z up: the walker has no torso, the hip keeps gravity's vertical
              ├ inner_thigh     joint inner_hip, about -y (positive: the knee ahead); hangs along -z
              │  └ inner_shank  joint inner_knee, about +y (flexion), the thigh's length below the hip
              │     └ inner_foot    static, the shank's length below the knee
              └ outer_thigh     the same for the outer pair
                 └ outer_shank
                    └ outer_foot

``stance_foot`` and the standing pair's ``<pair>_foot`` are the same point (the tree reaches the
stance foot twice: once from the slope, once through the stance leg's joints), which is what lets
the hip hang from the foot the walker stands on. The joint angles are the ones published on
``joint_states`` (:mod:`kw_contract.joints`), so the transforms below the hip are what
robot_state_publisher would compute from them and the URDF.

Nothing here imports ROS: the nodes build their messages from these values with
:mod:`kw_contract.frame_msgs`, and the tests check them against the model without ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

from kw_contract.joints import JOINT_NAMES, LegPair

WORLD = "world"
SLOPE = "slope"
STANCE_FOOT = "stance_foot"
HIP = "hip"
LINKS = ("thigh", "shank", "foot")
"""The links of a leg pair below the hip, in order."""

PAIR_COLOURS = {LegPair.INNER: (0.2, 0.6, 0.2, 1.0), LegPair.OUTER: (0.2, 0.3, 0.8, 1.0)}
"""(r, g, b, a) of each pair, in the URDF's visuals and the markers alike."""


def pair_name(pair: int) -> str:
    """``inner`` or ``outer``: the prefix of a pair's links and joints."""
    return LegPair(pair).name.lower()


def link_frame(pair: int, link: str) -> str:
    """The frame (and URDF link) of a pair's ``thigh``, ``shank`` or ``foot``."""
    if link not in LINKS:
        raise ValueError(f"link {link!r}: expected one of {LINKS}")
    return f"{pair_name(pair)}_{link}"


@dataclass(frozen=True)
class Geometry:
    """What the frames and markers need of the walker (thesis Table 3.1), m, kg and rad."""

    thigh: float
    """Hip to knee (a2 + b2)."""
    shank: float
    """Knee to foot (a1 + b1)."""
    thigh_mass_below_hip: float
    """b2: the thigh's point mass below the hip."""
    shank_mass_below_knee: float
    """b1: the shank's point mass below the knee."""
    hip_mass: float
    thigh_mass: float
    shank_mass: float
    slope: float

    @classmethod
    def of(cls, params: object) -> "Geometry":
        """The geometry of model parameters: any object with ``a1 b1 a2 b2 mH mt ms slope``
        (a ``kw_walker.WalkerParams``)."""
        p = params
        return cls(thigh=p.a2 + p.b2, shank=p.a1 + p.b1, thigh_mass_below_hip=p.b2, shank_mass_below_knee=p.b1,
                   hip_mass=p.mH, thigh_mass=p.mt, shank_mass=p.ms, slope=p.slope)


@dataclass(frozen=True)
class Transform:
    """A rigid transform in the sagittal plane: the child frame's origin at (x, 0, z) in the
    parent frame, and its axes the parent's pitched by ``pitch`` about y (rad)."""

    parent: str
    child: str
    x: float
    z: float
    pitch: float = 0.0

    def quaternion(self) -> tuple[float, float, float, float]:
        """The rotation as a unit quaternion (x, y, z, w)."""
        return 0.0, math.sin(0.5 * self.pitch), 0.0, math.cos(0.5 * self.pitch)


def _rotate(x: float, z: float, pitch: float) -> tuple[float, float]:
    """The vector (x, z) of a frame pitched by ``pitch``, in its parent's axes."""
    c, s = math.cos(pitch), math.sin(pitch)
    return c * x + s * z, c * z - s * x


def _joint_angles(positions: Sequence[float], pair: int) -> tuple[float, float]:
    """(hip, knee) of a pair from joint positions in ``JOINT_NAMES`` order."""
    name = pair_name(pair)
    return positions[JOINT_NAMES.index(f"{name}_hip")], positions[JOINT_NAMES.index(f"{name}_knee")]


def static_transforms(geometry: Geometry) -> list[Transform]:
    """The transforms that never change (``/tf_static``): the slope, and each foot below its knee."""
    out = [Transform(WORLD, SLOPE, 0.0, 0.0, geometry.slope)]
    for pair in LegPair:
        out.append(Transform(link_frame(pair, "shank"), link_frame(pair, "foot"), 0.0, -geometry.shank))
    return out


def joint_transforms(geometry: Geometry, positions: Sequence[float]) -> list[Transform]:
    """Each pair's thigh below the hip and shank below the thigh, from joint positions in
    ``JOINT_NAMES`` order (rad): the hip joint turns about -y, the knee about +y."""
    out = []
    for pair in LegPair:
        hip, knee = _joint_angles(positions, pair)
        out.append(Transform(HIP, link_frame(pair, "thigh"), 0.0, 0.0, -hip))
        out.append(Transform(link_frame(pair, "thigh"), link_frame(pair, "shank"), 0.0, -geometry.thigh, knee))
    return out


def foot_below_hip(geometry: Geometry, positions: Sequence[float], pair: int) -> tuple[float, float]:
    """(x, z) of a pair's foot in the hip frame, through its joints."""
    hip, knee = _joint_angles(positions, pair)
    kx, kz = _rotate(0.0, -geometry.thigh, -hip)
    fx, fz = _rotate(0.0, -geometry.shank, knee - hip)
    return kx + fx, kz + fz


def stance_foot_on_slope(geometry: Geometry, position: float, height: float) -> tuple[float, float]:
    """(x, z) in the slope frame of the stance foot ``position`` m down the slope (along the
    nominal slope line) and ``height`` m above it, measured vertically as terrain heights are."""
    return position, height * math.cos(geometry.slope)


def base_transforms(geometry: Geometry, positions: Sequence[float], stance: int, foot_position: float,
                    foot_height: float = 0.0) -> list[Transform]:
    """The stance foot on the slope, and the hip above it: the hip where the standing pair's joints
    put it, seen from its foot, and turned back to the vertical."""
    fx, fz = foot_below_hip(geometry, positions, stance)
    # The hip from the foot is minus the foot from the hip, in the hip's (vertical) axes: into the
    # slope-aligned foot frame, the inverse of the slope's pitch.
    hx, hz = _rotate(-fx, -fz, -geometry.slope)
    return [Transform(SLOPE, STANCE_FOOT, *stance_foot_on_slope(geometry, foot_position, foot_height)),
            Transform(STANCE_FOOT, HIP, hx, hz, -geometry.slope)]


def moving_transforms(geometry: Geometry, positions: Sequence[float], stance: int, foot_position: float,
                      foot_height: float = 0.0) -> list[Transform]:
    """Every transform of ``/tf`` at one instant: :func:`base_transforms`, then :func:`joint_transforms`."""
    return base_transforms(geometry, positions, stance, foot_position, foot_height) + joint_transforms(
        geometry, positions)


def pose_in(transforms: Iterable[Transform], frame: str, base: str) -> tuple[float, float, float]:
    """(x, z, pitch) of ``frame`` in ``base``, composing the transforms from ``base`` down to
    ``frame``; ValueError if the transforms do not link them."""
    parent_of = {t.child: t for t in transforms}
    chain = []
    node = frame
    while node != base:
        if node not in parent_of:
            raise ValueError(f"frame {frame!r} does not hang from {base!r} in these transforms")
        chain.append(parent_of[node])
        node = parent_of[node].parent
    x = z = pitch = 0.0
    for t in reversed(chain):
        dx, dz = _rotate(t.x, t.z, pitch)
        x, z, pitch = x + dx, z + dz, pitch + t.pitch
    return x, z, pitch


def step_along_slope(geometry: Geometry, positions: Sequence[float], stance: int) -> float:
    """How far down the slope the swing foot is from the stance foot (m): at a heel strike, the
    distance the stance foot moves."""
    sx, sz = foot_below_hip(geometry, positions, stance)
    wx, wz = foot_below_hip(geometry, positions, LegPair(stance).other())
    return _rotate(wx - sx, wz - sz, -geometry.slope)[0]


@dataclass(frozen=True)
class Footprint:
    """A foot set down: the step it began, its pair, and its place (as :func:`stance_foot_on_slope`)."""

    step: int
    pair: LegPair
    position: float
    height: float


class FootprintTrail:
    """The last ``size`` footprints, from the stance foot of each sample or frame."""

    def __init__(self, size: int = 12) -> None:
        """An empty trail keeping at most ``size`` footprints."""
        self.size = size
        self.footprints: list[Footprint] = []

    def update(self, step: int, pair: int, position: float, height: float = 0.0) -> bool:
        """Take the stance foot of step ``step``; True if the trail changed: a new step, a reset (a
        step number lower than the last one starts a new trail), or the last step's foot set
        elsewhere (a reset that kept the step number)."""
        footprint = Footprint(step, LegPair(pair), position, height)
        last: Optional[Footprint] = self.footprints[-1] if self.footprints else None
        if (last is not None and (last.step, last.pair) == (step, footprint.pair)
                and abs(last.position - position) <= 1e-9 and abs(last.height - height) <= 1e-9):
            return False  # the same foot (a place computed another way may differ in its last bits)
        if last is not None and step <= last.step:
            del self.footprints[next(i for i, f in enumerate(self.footprints) if f.step >= step):]
        self.footprints.append(footprint)
        del self.footprints[:-self.size]
        return True


class Decimator:
    """Which instants of a faster stream also carry a slower message (tf, markers): the first
    instant at or after each k / ``rate`` s, or any instant it is told to force."""

    def __init__(self, rate: float) -> None:
        """A decimator to ``rate`` Hz of the stream's time; the first instant it sees is due."""
        self.rate = rate
        self._next = -math.inf

    def due(self, t: float, force: bool = False) -> bool:
        """Whether the instant ``t`` (s) carries the message; if so, the next one is the first at
        or after the next grid time (a time within 1 ns of the grid counts as on it)."""
        if not force and t < self._next - 1e-9:
            return False
        self._next = (math.floor(t * self.rate + 1e-9) + 1) / self.rate
        return True

    def restart(self, rate: Optional[float] = None) -> None:
        """Start again (at a new ``rate`` if given): the next instant is due."""
        if rate is not None:
            self.rate = rate
        self._next = -math.inf
