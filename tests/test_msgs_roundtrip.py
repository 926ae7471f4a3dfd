"""Every kw_msgs message and service crosses to another process and back with its values intact."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy

from samples import differences, sample_message

sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
from roundtrip_peer import MESSAGES, SERVICE_SEED, SERVICES  # noqa: E402

PEER = str(Path(__file__).resolve().parent / "peers" / "roundtrip_peer.py")
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)

pytestmark = pytest.mark.ros


def test_every_message_and_service_round_trips(processes, ros_client):
    import kw_msgs.msg
    import kw_msgs.srv

    peer = processes.start("roundtrip_peer", sys.executable, PEER)
    node = ros_client.node
    received: dict[str, list] = {name: [] for name in MESSAGES}
    publishers = {}
    for name in MESSAGES:
        cls = getattr(kw_msgs.msg, name)
        publishers[name] = node.create_publisher(cls, f"/roundtrip/out/{name}", RELIABLE)
        node.create_subscription(cls, f"/roundtrip/back/{name}", received[name].append, RELIABLE)
    ros_client.spin_until(
        lambda: all(p.get_subscription_count() > 0 for p in publishers.values())
        and all(node.count_publishers(f"/roundtrip/back/{n}") > 0 for n in MESSAGES),
        30.0,
        "the peer's subscriptions and publishers",
    )
    ros_client.spin_for(0.5)  # matching is symmetric only once both sides have seen each other
    sent = {}
    for seed, name in enumerate(MESSAGES):
        sent[name] = [sample_message(getattr(kw_msgs.msg, name), 10 * seed + k) for k in range(3)]
        for msg in sent[name]:
            publishers[name].publish(msg)
    ros_client.spin_until(lambda: all(len(received[n]) == 3 for n in MESSAGES), 20.0, "every message back")
    for name in MESSAGES:
        for expected, actual in zip(sent[name], received[name]):
            assert differences(expected, actual) == [], f"{name} changed on its round trip"
    # The constants are part of the contract with other processes (and of the docs).
    assert kw_msgs.msg.WalkerState.PHASE_FALLEN == 2 and kw_msgs.msg.GaitEvent.SCUFF == 3
    assert kw_msgs.msg.SwitchEvent.SWITCH_OUTER_FOOT == 3

    for index, name in enumerate(SERVICES):
        srv = getattr(kw_msgs.srv, name)
        client = node.create_client(srv, f"/roundtrip/{name}")
        response = ros_client.call(client, sample_message(srv.Request, SERVICE_SEED + index))
        assert response.success, f"{name}: the peer received a different request: {response.message}"
        expected = sample_message(srv.Response, SERVICE_SEED + index + 500)
        diffs = [d for d in differences(expected, response) if not d.startswith(("success", "message"))]
        assert diffs == [], f"{name} response changed on its way back"
    peer.stop_and_check()
