"""The CAN adapter and the emulated board in two processes over ``udp_multicast``, in a private
network namespace (so no packet leaves the test). Skipped, with the reason, where the machine
does not allow ``unshare -n``."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
NETNS_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"


def _netns_reason() -> str:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip is not installed"
    probe = subprocess.run(["unshare", "-n", "sh", "-c", NETNS_SETUP], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"cannot make a private network namespace: {probe.stderr.strip() or probe.returncode}"
    return ""


def test_udp_multicast_across_processes() -> None:
    reason = _netns_reason()
    if reason:
        pytest.skip(reason)
    cmd = f"{NETNS_SETUP} && exec {sys.executable} {os.path.join(HERE, 'udp_peer.py')} host"
    run = subprocess.run(["unshare", "-n", "sh", "-c", cmd], capture_output=True, text=True, timeout=90)
    assert run.returncode == 0, run.stderr
    sides = {d["side"]: d for d in (json.loads(line) for line in run.stdout.splitlines() if line.startswith("{"))}
    host, board = sides["host"], sides["board"]
    assert host["link_up"] and host["faults"] == 0
    assert host["switches"] == [3] + [0, 1, 2, 3] * 2
    # The board's clutch outputs: the landing releases the inner pair, then the thesis cycle twice.
    cycle = [[True, True], [True, False], [True, True], [False, True]]
    assert board["clutches"] == [[False, True]] + cycle * 2
    # udp_multicast loops our own frames back: they are recognised and skipped.
    assert host["own_frames_skipped"] > 0
