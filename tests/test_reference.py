"""docs/reference.md is what the code declares: regenerated, it must not change."""
from __future__ import annotations

import subprocess
import sys

from harness import REPO


def test_the_reference_is_up_to_date():
    check = subprocess.run([sys.executable, str(REPO / "scripts" / "gen_reference.py"), "--check"],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr


def test_the_reference_names_every_parameter_and_tool():
    from kw_sim_node.sim_node import PARAMETERS as SIM

    text = (REPO / "docs" / "reference.md").read_text()
    for p in SIM:
        assert f"| `{p.name}` |" in text
    for tool in ("kw_walker", "kw_estimate", "kw_topic", "kw_node", "kw_service", "kw_param", "kw_interface",
                 "kw_record", "kw_bringup"):
        assert f"### `{tool}`" in text
