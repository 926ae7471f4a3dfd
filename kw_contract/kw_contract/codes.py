"""Codes that cross process boundaries, for the code that must not import kw_msgs (the pure
cores): each mirrors the kw_msgs constants of the same name (``test/test_codes.py`` checks them
against kw_msgs). The leg pairs are :class:`kw_contract.joints.LegPair`."""
from __future__ import annotations

from enum import IntEnum

__all__ = ["ControllerStateCode"]


class ControllerStateCode(IntEnum):
    """``kw_msgs/ControllerState.fsm_state``: the switch the controller waits for, or why it waits for none."""

    WAIT_INNER_KNEESTRIKE = 0
    WAIT_INNER_HEELSTRIKE = 1
    WAIT_OUTER_KNEESTRIKE = 2
    WAIT_OUTER_HEELSTRIKE = 3
    FALLEN = 4
    LINK_LOST = 5
    SYNCING = 6
    DISARMED = 7

    @property
    def words(self) -> str:
        """The state in a few words, for a status line ("waits inner knee", "LINK LOST")."""
        if self <= ControllerStateCode.WAIT_OUTER_HEELSTRIKE:
            _wait, pair, switch = self.name.lower().split("_")
            return f"waits {pair} {switch.removesuffix('strike')}"
        return self.name.replace("_", " ")
