"""Test helpers for recordings: a recorder's node in the graph, a bag's messages as stored."""
from __future__ import annotations

from pathlib import Path

from harness import NodeProcess

RECORDER_START_TIMEOUT = 60.0
"""s for a recorder's node to appear (discovery is slow on these machines at times)."""


def wait_for_recorder(ros_client, recorder: NodeProcess) -> None:
    """Wait until the recorder's node is in the graph (its subscriptions follow within a period)."""
    node_name = f"_kw_record_{recorder.process.pid}"
    ros_client.spin_until(lambda: node_name in ros_client.node.get_node_names() or not recorder.running(),
                          RECORDER_START_TIMEOUT, f"{recorder.name}'s node")
    assert recorder.running(), recorder.log()


def recorded_bytes(bag: Path) -> dict[str, list[bytes]]:
    """Every message of a bag as stored, per topic, read with rosbags (folder or file)."""
    from rosbags.highlevel import AnyReader

    got: dict[str, list[bytes]] = {}
    with AnyReader([bag]) as reader:
        for connection, _stamp, data in reader.messages():
            got.setdefault(connection.topic, []).append(bytes(data))
    return got
