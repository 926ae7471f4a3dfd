"""Synthetic motion capture: a walk and a marker layout -> a Vicon-format CSV.

The marker layout (:class:`MarkerLayout`) puts markers at the hip, knee and foot of each of
the four legs (outer left/right, inner left/right) at their lateral offsets, named
``Subject:{Hip,Knee,Foot}{O,I}{L,R}``; :func:`kw_mocap_node.planar.default_skeleton_map`
reads this layout. The walk is drawn in its own plane (x forward, z up), then turned about the
vertical by ``plane_rotation`` and moved to ``origin``, as a trial in a lab would be.
Noise (Gaussian, per coordinate) and gaps (runs of empty cells) are optional and seeded.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from kw_mocap_node.planar import rotation_about_vertical
from kw_mocap_node.vicon.writer import write_vicon_csv

PAIR_LEGS: dict[str, tuple[str, str]] = {"inner": ("IL", "IR"), "outer": ("OL", "OR")}
"""The legs of each pair, as marker-name suffixes."""


@dataclass(frozen=True)
class MarkerLayout:
    """Where the synthetic markers sit: lateral half-widths (m) of the outer and inner legs."""

    subject: str = "Walker"
    outer_half_width: float = 0.12
    inner_half_width: float = 0.04


def pair_points(
    hip: np.ndarray, thigh: np.ndarray, shank: np.ndarray, thigh_length: float, shank_length: float
) -> dict[str, np.ndarray]:
    """Hip, knee and foot (n, 2) positions (x forward, z up) of a leg from its link angles."""
    knee = hip + thigh_length * np.column_stack([np.sin(thigh), -np.cos(thigh)])
    foot = knee + shank_length * np.column_stack([np.sin(shank), -np.cos(shank)])
    return {"Hip": hip, "Knee": knee, "Foot": foot}


def markers_from_angles(
    hip: np.ndarray,
    inner: np.ndarray,
    outer: np.ndarray,
    thigh_length: float,
    shank_length: float,
    layout: MarkerLayout = MarkerLayout(),
    plane_rotation: float = 0.0,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> dict[str, np.ndarray]:
    """Marker positions (name -> (n, 3), m, Vicon axes with Z up) of the whole walker.

    ``hip``: (n, 2) hip position in the walking plane; ``inner``/``outer``: (n, 2) thigh and
    shank angles of each pair (model convention). The data are turned by ``-plane_rotation``
    about the vertical, so that :func:`kw_mocap_node.planar.project` finds ``plane_rotation``.
    """
    out: dict[str, np.ndarray] = {}
    widths = {"inner": layout.inner_half_width, "outer": layout.outer_half_width}
    for pair, angles in (("inner", inner), ("outer", outer)):
        pts = pair_points(hip, angles[:, 0], angles[:, 1], thigh_length, shank_length)
        for side, sign in zip(PAIR_LEGS[pair], (1.0, -1.0)):
            for part, p in pts.items():
                xyz = np.column_stack([p[:, 0], np.full(len(p), sign * widths[pair]), p[:, 1]])
                out[f"{layout.subject}:{part}{side}"] = rotation_about_vertical(xyz, -plane_rotation) + np.asarray(origin)
    return out


def corrupt(
    markers: Mapping[str, np.ndarray],
    noise: float = 0.0,
    gap_rate: float = 0.0,
    gap_length: int = 3,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Add Gaussian noise (std ``noise`` m per coordinate) and gaps to marker trajectories.

    Gaps: each marker, at each frame, starts a gap of ``gap_length`` frames with probability
    ``gap_rate``. Returns new arrays; the inputs are not changed.
    """
    if noise < 0 or not 0 <= gap_rate <= 1 or gap_length < 1:
        raise ValueError(f"corrupt: need noise >= 0, 0 <= gap_rate <= 1, gap_length >= 1; got {noise}, {gap_rate}, {gap_length}")
    rng = np.random.default_rng(seed)
    out = {}
    for name, p in markers.items():
        q = np.array(p, dtype=float, copy=True)
        if noise:
            q += rng.normal(0.0, noise, q.shape)
        if gap_rate:
            starts = np.flatnonzero(rng.random(len(q)) < gap_rate)
            for s in starts:
                q[s: s + gap_length] = np.nan
        out[name] = q
    return out


def write_markers(
    path: str | os.PathLike[str], rate: float, markers: Mapping[str, np.ndarray], decimals: int = 6
) -> None:
    """Write marker trajectories as a Nexus-style Trajectories CSV (mm)."""
    write_vicon_csv(path, rate, markers=markers, decimals=decimals)
