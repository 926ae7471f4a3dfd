"""Reading and writing Vicon Nexus and Vicon Tracker CSV exports, and C3D files."""
from __future__ import annotations

import os
from typing import Any

from kw_mocap_node.vicon.c3d_file import read_c3d, write_c3d
from kw_mocap_node.vicon.reader import (
    Channel,
    GapReport,
    Section,
    ViconFile,
    ViconFormatError,
    missing_frames,
    read_vicon_csv,
    read_vicon_text,
)


def read_capture(path: str | os.PathLike[str], **options: Any) -> ViconFile:
    """Read a capture by its extension: ``.c3d`` (any case) with :func:`read_c3d`, any other
    with :func:`read_vicon_csv` (``options`` passed through, e.g. ``separator``).

    A C3D file takes no options; giving some is a ``ValueError`` naming the file.
    """
    p = os.fspath(path)
    if p.lower().endswith(".c3d"):
        if options:
            raise ValueError(f"{p}: options {sorted(options)} apply to CSV exports, a C3D file takes none")
        return read_c3d(p)
    return read_vicon_csv(p, **options)


__all__ = [
    "Channel",
    "GapReport",
    "Section",
    "ViconFile",
    "ViconFormatError",
    "missing_frames",
    "read_capture",
    "read_c3d",
    "read_vicon_csv",
    "read_vicon_text",
    "write_c3d",
]
