"""What the package's two nodes, each at one end of the board's wire, share: the CAN parameters,
the checks of the wire parameters, and a set-up that leaves nothing behind when it fails.

``kw_controller_node`` (the host's end) and ``kw_board_emulator`` (the board's end) declare the
same CAN parameters (:data:`CAN_PARAMETERS`: ``can_interface``, ``can_channel``, ``can_base_id``)
and read them the same way (:class:`CanWire`); both refuse a wire parameter with the same
reasons (:func:`check_wire_parameter`). :class:`WireNode` declares a node's table with its checks
registered first (so start-up values pass them too) and builds the node; if that fails (a
refused parameter, a wire that cannot be opened) the node is closed and destroyed before the
error goes on.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Optional, Sequence

from rclpy.node import Node
from rclpy.parameter import Parameter

from kw_contract.node_support import Param, add_parameter_callbacks, declare_all

from kw_controller_node.protocol.can_frames import DEFAULT_BASE_ID

CAN_PARAMETERS = (
    Param("can_interface", "socketcan", "can: python-can interface name (socketcan, virtual, udp_multicast, ...)",
          read_only=True),
    Param("can_channel", "can0", "can: the interface's channel (can0, a multicast group, ...)", read_only=True),
    Param("can_base_id", DEFAULT_BASE_ID, "can: the board's base id, a multiple of 0x10", limits=(0, 0x7F0),
          read_only=True),
)
"""The CAN parameters of both ends of the wire (the base id's range is the descriptor's; its step is checked)."""

NON_EMPTY = ("serial_port", "can_interface", "can_channel")
"""Wire parameters that name something, so an empty string is refused (where a node declares them)."""


def check_wire_parameter(parameter: Parameter) -> Optional[str]:
    """The reason a value of a wire parameter is refused, or None (for any other parameter too)."""
    if parameter.name in NON_EMPTY and not parameter.value:
        return f"parameter {parameter.name}: expected a non-empty string"
    if parameter.name == "can_base_id" and parameter.value % 0x10:
        return f"parameter can_base_id: expected a multiple of 0x10, got 0x{parameter.value:x}"
    return None


@dataclass(frozen=True)
class CanWire:
    """The CAN wire as a node's parameters give it."""

    interface: str
    channel: str
    base_id: int

    @classmethod
    def of(cls, node: Node) -> "CanWire":
        """The wire ``node``'s :data:`CAN_PARAMETERS` name."""
        value = lambda name: node.get_parameter(name).value  # noqa: E731
        return cls(value("can_interface"), value("can_channel"), value("can_base_id"))

    @property
    def location(self) -> str:
        """Where the wire is, for logs and diagnostics: ``<interface>:<channel>``."""
        return f"{self.interface}:{self.channel}"

    @property
    def parameters(self) -> str:
        """The parameters that name the wire, with their values (for a message about the wire)."""
        return f"can_interface {self.interface!r} / can_channel {self.channel!r}"


class WireNode(Node):
    """A node at one end of the wire: its :attr:`PARAMETERS` declared and checked, built by :meth:`_setup`.

    A subclass gives ``NAME`` and ``PARAMETERS``, builds itself in ``_setup`` (its parameters are
    declared by then), checks a change in ``_check_parameters`` (on-set: checks only), applies it
    in ``_apply_parameters`` (post-set), as every node of the stack does
    (:func:`kw_contract.node_support.add_parameter_callbacks`), and releases its wire in ``close``.
    """

    NAME: ClassVar[str]
    PARAMETERS: ClassVar[Sequence[Param]] = ()

    def __init__(self, **kwargs: Any) -> None:
        """Declare the parameters and build the node (``kwargs`` go to ``rclpy.node.Node``)."""
        super().__init__(self.NAME, **kwargs)
        try:
            # Registered before declaring, so that start-up values pass the same checks.
            add_parameter_callbacks(self, self.PARAMETERS, self._check_all, self._apply_parameters)
            declare_all(self, self.PARAMETERS)
            self._setup()
        except BaseException:  # a refused parameter or a wire that cannot be opened: leave nothing behind
            self.close()
            self.destroy_node()
            raise

    def value(self, name: str) -> Any:
        """The value of parameter ``name``."""
        return self.get_parameter(name).value

    def _setup(self) -> None:
        """Build the node (publishers, services, the wire)."""
        raise NotImplementedError

    def _check_parameters(self, params: Sequence[Parameter]) -> Optional[str]:
        """The subclass's own checks of a change (the wire's are made already): the reason to refuse
        it, or None. Checks only: nothing is applied here."""
        return None

    def _apply_parameters(self, params: Sequence[Parameter]) -> None:
        """Apply a change that passed the checks (also called while declaring, before :meth:`_setup`
        has built what it applies to)."""

    def close(self) -> None:
        """Release the wire (called when the set-up fails, and at the end of the node)."""

    def _check_all(self, params: Sequence[Parameter]) -> Optional[str]:
        return next(filter(None, map(check_wire_parameter, params)), None) or self._check_parameters(params)
