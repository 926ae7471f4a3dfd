"""Topic and service names: relative (but /clock, /diagnostics and tf's), valid, resolved as rcl does."""
from __future__ import annotations

import pytest
from rclpy.expand_topic_name import expand_topic_name
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name

from kw_contract import topics
from kw_contract.qos import qos

ABSOLUTE = {"/clock", "/diagnostics", "/tf", "/tf_static"}


def test_every_name_is_relative_but_clock_diagnostics_and_tf() -> None:
    assert {t.name for t in topics.TOPICS if t.name.startswith("/")} == ABSOLUTE
    assert not [s for s in topics.SERVICES if s.startswith("/")]
    names = [t.name for t in topics.TOPICS] + list(topics.SERVICES)
    assert len(set(names)) == len(names)


@pytest.mark.parametrize("namespace", ["/", "/walker_a", "/lab/walker_b"])
@pytest.mark.parametrize("name", [t.name for t in topics.TOPICS] + list(topics.SERVICES))
def test_resolve_expands_as_rcl_does(name: str, namespace: str) -> None:
    expected = expand_topic_name(name, "kw_board_emulator", namespace)
    assert topics.resolve(name, namespace, "kw_board_emulator") == expected
    validate_full_topic_name(expected)  # raises for an invalid name
    if not name.startswith("~"):
        assert topics.resolve(name, namespace) == expected


def test_resolve_refuses_what_it_cannot_expand() -> None:
    with pytest.raises(ValueError, match="private"):
        topics.resolve(topics.EMULATOR_STALL, "/walker_a")
    with pytest.raises(ValueError, match="absolute namespace"):
        topics.resolve(topics.JOINT_STATES.name, "walker_a")


@pytest.mark.parametrize("topic", topics.TOPICS, ids=lambda t: t.name)
def test_qos_of_each_topic(topic: topics.Topic) -> None:
    profile = qos(topic)
    assert profile.reliability == ReliabilityPolicy.RELIABLE and profile.history == HistoryPolicy.KEEP_LAST
    assert profile.depth == topic.depth
    assert profile.durability == (DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE)

