"""Fixtures of the controller package's tests (helpers in board_rig.py)."""
from __future__ import annotations

import os
import sys
from typing import Iterator

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from board_rig import TIMEOUT, Rig, make_rig  # noqa: E402


@pytest.fixture(params=["serial", "can"])
def rig(request, tmp_path) -> Iterator[Rig]:
    """A started rig, over each wire in turn, with the link up."""
    r = make_rig(request.param, tmp_path, heartbeat_timeout=1.0, reconnect_interval=0.05)
    r.emulator.start()
    r.adapter.open()
    assert r.adapter.wait_link(TIMEOUT), f"{request.param}: link did not come up: {r.adapter.stats.last_error}"
    yield r
    r.adapter.close()
    r.emulator.stop()
