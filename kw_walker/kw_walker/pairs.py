"""The walker's two leg pairs (thesis section 4.1): which one stands, which one swings.

The model's stance leg and swing leg are, on the robot, the inner pair (the two inner legs, one
link in the model) and the outer pair, and they change roles at every heel strike. The values
are those of the kw_msgs ``LEG_PAIR_*`` constants; ``kw_contract.joints.LegPair`` is the same
convention for the packages that must not install the model (the controller): a test of the
stack (``tests/test_packages.py``) checks that the two agree, member by member. The model keeps
its own so that it installs with pip alone, with no ROS package.
"""
from __future__ import annotations

from enum import IntEnum


class LegPair(IntEnum):
    """A pair of legs of the robot; the values match the kw_msgs LEG_PAIR_* constants."""

    INNER = 0
    OUTER = 1

    def other(self) -> "LegPair":
        """Return the other pair (the one that swings when this one stands)."""
        return LegPair(1 - self)
