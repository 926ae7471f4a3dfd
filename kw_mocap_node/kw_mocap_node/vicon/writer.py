"""Writer of Vicon Nexus-style CSV exports (the layout :mod:`kw_mocap_node.vicon.reader` reads).

Used by the synthetic-data generator; values are given in SI units and written in mm and deg,
NaN becomes an empty cell (a gap).
"""
from __future__ import annotations

import io
import math
import os
from typing import Mapping

import numpy as np


def _block(frames: np.ndarray, values: np.ndarray, decimals: int, sep: str) -> str:
    """Data rows: frame, sub frame 0, then the values with NaN as empty cells."""
    buf = io.StringIO()
    data = np.column_stack([frames.astype(float), np.zeros(len(frames)), values])
    fmt = ["%d", "%d"] + [f"%.{decimals}f"] * values.shape[1]
    np.savetxt(buf, data, fmt=fmt, delimiter=sep)
    return buf.getvalue().replace("nan", "")


def format_section(
    title: str,
    rate: float,
    items: Mapping[str, np.ndarray],
    components: tuple[str, ...],
    units: tuple[str, ...],
    scales: tuple[float, ...],
    first_frame: int = 1,
    decimals: int = 6,
    separator: str = ",",
) -> str:
    """One section as text: ``items`` maps ``Subject:Name`` to (n, len(components)) SI values."""
    if not items:
        raise ValueError(f"{title}: no items to write")
    sep = separator
    names = list(items)
    n = {np.asarray(v).shape[0] for v in items.values()}
    if len(n) != 1:
        raise ValueError(f"{title}: items have different numbers of frames {sorted(n)}")
    k = len(components)
    for name, v in items.items():
        if np.asarray(v).shape[1:] != (k,):
            raise ValueError(f"{title}: item {name!r} must have shape (n, {k}), got {np.asarray(v).shape}")
    rows = n.pop()
    values = np.hstack([np.asarray(items[name], dtype=float) * np.asarray(scales) for name in names])
    name_row = sep * 2 + sep.join(name + sep * (k - 1) for name in names)
    comp_row = "Frame" + sep + "Sub Frame" + sep + sep.join(components * len(names))
    unit_row = sep * 2 + sep.join(units * len(names))
    rate_text = f"{rate:g}"
    head = "\n".join([title, rate_text, name_row, comp_row, unit_row]) + "\n"
    frames = np.arange(first_frame, first_frame + rows)
    return head + _block(frames, values, decimals, sep)


def write_vicon_csv(
    path: str | os.PathLike[str],
    rate: float,
    markers: Mapping[str, np.ndarray] | None = None,
    segments: Mapping[str, np.ndarray] | None = None,
    first_frame: int = 1,
    decimals: int = 6,
    separator: str = ",",
) -> None:
    """Write a Nexus-style export.

    ``markers``: name -> (n, 3) positions in m, written as a Trajectories section in mm.
    ``segments``: name -> (n, 6) helical rotation (rad) and translation (m), written as a
    Segments section in deg and mm. ``decimals`` are the digits after the point in mm / deg.
    """
    parts = []
    if markers:
        parts.append(
            format_section("Trajectories", rate, markers, ("X", "Y", "Z"), ("mm",) * 3, (1e3,) * 3,
                           first_frame, decimals, separator)
        )
    if segments:
        d = 180.0 / math.pi
        parts.append(
            format_section("Segments", rate, segments, ("RX", "RY", "RZ", "TX", "TY", "TZ"),
                           ("deg",) * 3 + ("mm",) * 3, (d, d, d, 1e3, 1e3, 1e3), first_frame, decimals, separator)
        )
    if not parts:
        raise ValueError("write_vicon_csv: nothing to write (no markers and no segments)")
    with open(os.fspath(path), "w", encoding="utf-8", newline="") as fh:
        fh.write("\n".join(parts))
