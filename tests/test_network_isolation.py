"""DDS cannot reach beyond this host during the tests."""
from __future__ import annotations

import os
import socket

import pytest

from harness import ros_environment


def test_every_ros_process_of_a_test_discovers_on_localhost_only():
    env = ros_environment(7)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] == "7" and "ROS_STATIC_PEERS" not in env
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


@pytest.mark.skipif(os.environ.get("KW_PRIVATE_NETNS") != "1", reason="not run by scripts/test in a private network namespace")
def test_the_private_namespace_holds_only_loopback():
    # Asked of the kernel for this namespace (sysfs may still show the host's).
    interfaces = sorted(name for _index, name in socket.if_nameindex())
    assert interfaces == ["lo"], f"network interfaces visible to the tests: {interfaces}"
