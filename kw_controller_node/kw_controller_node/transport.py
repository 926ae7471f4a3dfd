"""What both ends of a wire share beside the protocol: the error of a failed transport and the CAN bus factory.

The host's board adapters (:mod:`.boards`) and the emulated board (:mod:`.emulator`) open their
wires through these, so that neither side imports the other: a transport that cannot be opened
or that fails raises :class:`LinkDown` (an ``OSError``, naming the wire), and a python-can bus is
made by :func:`make_bus` on both sides alike.
"""
from __future__ import annotations

from typing import Any

import can


class LinkDown(OSError):
    """The transport failed (or cannot be opened now); its owner closes it and tries again."""


def make_bus(interface: str, channel: Any, **bus_kwargs: Any) -> can.BusABC:
    """A python-can bus by interface name; raises LinkDown naming the interface if it cannot be made."""
    try:
        return can.Bus(interface=interface, channel=channel, **bus_kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise LinkDown(f"cannot open CAN interface {interface!r} channel {channel!r}: {exc}") from exc
