"""The live view's core on its own (no ROS): the topic patterns, the served set following the
graph, and what a latched topic keeps for a late viewer."""
from __future__ import annotations

import pytest

from kw_tools.live import LatchedMessages, TopicFilter, changes, parse_patterns

STACK = ["/joint_states", "/walker/state", "/walker/events", "/clock", "/robot_description", "/tf",
         "/tf_static", "/walker_a/joint_states", "/rosout"]


def test_patterns_select_by_absolute_name_and_exclude_wins():
    everything = TopicFilter.parse("*", "")
    assert [t for t in STACK if everything.wants(t)] == STACK
    walker = TopicFilter.parse(" /walker/* , /joint_states,, ", "/walker/state")
    assert [t for t in STACK if walker.wants(t)] == ["/joint_states", "/walker/events"]
    # '*' matches '/' too: one pattern takes a namespace's whole tree, or a name in any namespace.
    assert [t for t in STACK if TopicFilter.parse("*joint_states", "").wants(t)] == [
        "/joint_states", "/walker_a/joint_states"]
    no_tf = TopicFilter.parse("*", "/tf*,/rosout")
    assert [t for t in STACK if not no_tf.wants(t)] == ["/tf", "/tf_static", "/rosout"]


def test_a_relative_or_empty_pattern_is_refused_with_the_parameter_named():
    with pytest.raises(ValueError, match=r"parameter include: pattern 'joint_states' must start with '/'.*'/joint_states'"):
        TopicFilter.parse("joint_states", "")
    with pytest.raises(ValueError, match=r"parameter exclude: pattern 'clock'"):
        TopicFilter.parse("*", "/tf, clock")
    with pytest.raises(ValueError, match=r"parameter include: no pattern"):
        TopicFilter.parse(" , ", "")
    assert parse_patterns("", "exclude") == ()


def test_the_served_set_follows_the_graph():
    served = {"/a": ("T", 1), "/b": ("T", 1), "/c": ("U", 1)}
    graph = {"/a": ("T", 1), "/c": ("U", 2), "/d": ("V", 1), "/e": ("V", 1)}
    todo = changes(graph, served)
    assert (todo.added, todo.removed, todo.changed) == (["/d", "/e"], ["/b"], ["/c"])
    # Applied, nothing is left to do.
    assert changes(graph, dict(graph)) == changes({}, {})
    assert changes({}, {}).added == changes({}, {}).removed == changes({}, {}).changed == []


def test_a_latched_topic_keeps_the_newest_message_of_each_publisher_in_time_order():
    kept = LatchedMessages()
    assert list(kept.messages()) == []
    kept.keep(b"pub-2", b"tf static of 2", 20)
    kept.keep(b"pub-1", b"urdf, first", 10)
    kept.keep(b"pub-1", b"urdf, second", 30)
    assert list(kept.messages()) == [(b"tf static of 2", 20), (b"urdf, second", 30)]
    kept.clear()
    assert list(kept.messages()) == []
