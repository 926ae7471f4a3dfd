"""The board's signals shared by the state machine, the protocols, the adapters and the emulator.

Nothing here depends on ROS. The integer values of :class:`Switch` are part of the wire
protocols (``docs/board-protocol.md``) and are mirrored by the kw_msgs switch constants, so
they never change.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from kw_contract.joints import LegPair


class Switch(IntEnum):
    """The robot's four contact switches (thesis section 4.1.3): one knee and one foot per pair."""

    INNER_KNEE = 0
    INNER_FOOT = 1
    OUTER_KNEE = 2
    OUTER_FOOT = 3

    @property
    def pair(self) -> LegPair:
        """The leg pair the switch sits on."""
        return LegPair.INNER if self in (Switch.INNER_KNEE, Switch.INNER_FOOT) else LegPair.OUTER

    @property
    def is_knee(self) -> bool:
        """True for a knee switch (closes at kneestrike), False for a foot switch (heelstrike)."""
        return self in (Switch.INNER_KNEE, Switch.OUTER_KNEE)

    @staticmethod
    def knee(pair: LegPair) -> "Switch":
        """The knee switch of ``pair``."""
        return Switch.INNER_KNEE if pair is LegPair.INNER else Switch.OUTER_KNEE

    @staticmethod
    def foot(pair: LegPair) -> "Switch":
        """The foot switch of ``pair``."""
        return Switch.INNER_FOOT if pair is LegPair.INNER else Switch.OUTER_FOOT


@dataclass(frozen=True)
class ClutchCommand:
    """The commanded (or reported) state of the two knee clutches: True = engaged (knee locked)."""

    inner: bool
    outer: bool

    def engaged(self, pair: LegPair) -> bool:
        """Whether the clutch of ``pair`` is engaged."""
        return self.inner if pair is LegPair.INNER else self.outer

    def with_pair(self, pair: LegPair, engaged: bool) -> "ClutchCommand":
        """A copy with the clutch of ``pair`` set to ``engaged``."""
        if pair is LegPair.INNER:
            return ClutchCommand(engaged, self.outer)
        return ClutchCommand(self.inner, engaged)

    def to_bits(self) -> int:
        """Bit 0 = inner engaged, bit 1 = outer engaged (the wire encoding)."""
        return int(self.inner) | (int(self.outer) << 1)

    @staticmethod
    def from_bits(bits: int) -> "ClutchCommand":
        """Inverse of :meth:`to_bits`; bits above bit 1 are ignored."""
        return ClutchCommand(bool(bits & 1), bool(bits & 2))


SAFE_CLUTCHES = ClutchCommand(inner=True, outer=True)
"""The safe state: both clutches engaged, both legs straight. A walker with both knees locked is a
compass gait: it can stand, be held and be caught, and no stance knee can buckle. The controller
commands it when disarmed, after a fall and when the board link is lost; the board applies it by
itself when the host's heartbeat stops."""
