"""The contract's codes are the kw_msgs constants of the same names (the messages are the reference)."""
from __future__ import annotations

import kw_msgs.msg
import pytest

from kw_contract.codes import ControllerStateCode
from kw_contract.joints import LegPair


def test_controller_state_codes_are_the_message_constants() -> None:
    constants = {name: value for name, value in vars(kw_msgs.msg.ControllerState).items()
                 if name.isupper() and not name.startswith("LEG_PAIR_") and isinstance(value, int)}
    assert constants == {code.name: code.value for code in ControllerStateCode}


@pytest.mark.parametrize("message", ["ClutchCommand", "ClutchState", "ControllerState", "GaitEvent", "WalkerState"])
def test_leg_pairs_are_the_message_constants(message: str) -> None:
    msg = getattr(kw_msgs.msg, message)
    assert {pair.name: pair.value for pair in LegPair} == {"INNER": msg.LEG_PAIR_INNER, "OUTER": msg.LEG_PAIR_OUTER}
    assert [pair.other() for pair in LegPair] == [LegPair.OUTER, LegPair.INNER]


def test_controller_states_in_words() -> None:
    assert [code.words for code in ControllerStateCode] == [
        "waits inner knee", "waits inner heel", "waits outer knee", "waits outer heel",
        "FALLEN", "LINK LOST", "SYNCING", "DISARMED"]
