"""Reading and writing Vicon Nexus and Vicon Tracker CSV exports."""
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

__all__ = [
    "Channel",
    "GapReport",
    "Section",
    "ViconFile",
    "ViconFormatError",
    "missing_frames",
    "read_vicon_csv",
    "read_vicon_text",
]
