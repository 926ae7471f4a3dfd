"""What a board link tells its listener: believed switch events, acknowledgements, faults and link changes.

Every adapter (serial, CAN, the simulated board) and the pure link core (:mod:`.link`) speak
these; the controller node answers them (:func:`kw_controller_node.boards.link.react`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Union

from kw_controller_node.fsm import FaultKind
from kw_controller_node.protocol.messages import ClutchAck, SwitchEvent


@dataclass(frozen=True)
class SwitchReceived:
    """A switch event from the board, believed.

    ``host_ns``: time.monotonic_ns() when the frame was decoded. ``board_us``: the board's time on
    the timeline of its boot (64 bits). ``board_host_ns``: the board time mapped onto the host
    clock (the earliest the event could have reached the host).
    """

    event: SwitchEvent
    host_ns: int
    board_us: int
    board_host_ns: int


@dataclass(frozen=True)
class AckReceived:
    """The board applied a clutch command; ``rtt_s`` is write-to-ack time, or None if the command is unknown."""

    ack: ClutchAck
    host_ns: int
    rtt_s: Optional[float]


@dataclass(frozen=True)
class LinkChanged:
    """The link went up or down; ``reason`` says why (for logs and diagnostics)."""

    up: bool
    reason: str
    host_ns: int


@dataclass(frozen=True)
class BoardFault:
    """Something on the link that leaves the controller unsure of who stands: ``kind`` (a doubt), in words ``detail``."""

    kind: FaultKind
    detail: str
    host_ns: int


BoardEvent = Union[SwitchReceived, AckReceived, LinkChanged, BoardFault]
Listener = Callable[[BoardEvent], None]
