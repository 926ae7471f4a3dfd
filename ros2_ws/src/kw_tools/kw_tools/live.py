"""The live view's core (no ROS): which topics kw_foxglove serves, how its served set follows the
graph, and what it keeps of a latched topic for a viewer that subscribes late.

* :class:`TopicFilter`: the ``include`` and ``exclude`` parameters, comma-separated glob patterns
  (``fnmatch``: ``*`` also matches ``/``) matched against absolute topic names;
* :func:`changes`: how the served topics must change for the graph's topics (each described by a
  hashable key: its type and the QoS its subscription needs), as three sorted lists;
* :class:`LatchedMessages`: the last message of each publisher of a latched topic, which a
  viewer that subscribes after it arrived is sent again (the WebSocket server keeps nothing).
"""
from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from typing import Hashable, Iterable, Mapping

DEFAULT_PORT = 8765
"""The port a Foxglove WebSocket server is usually on, and where Foxglove looks first."""


def parse_patterns(text: str, parameter: str) -> tuple[str, ...]:
    """The glob patterns of a comma-separated list (blanks around each ignored, empty items
    dropped); ValueError naming ``parameter`` for a pattern that is not absolute: topics are
    matched by their absolute names, so a pattern starts with ``/`` or a wildcard."""
    patterns = tuple(p.strip() for p in text.split(",") if p.strip())
    for pattern in patterns:
        if not pattern.startswith(("/", "*", "?", "[")):
            raise ValueError(f"parameter {parameter}: pattern {pattern!r} must start with '/' or a wildcard "
                             f"(topics are matched by their absolute names: '/{pattern}')")
    return patterns


@dataclass(frozen=True)
class TopicFilter:
    """The topics to serve: those matching an ``include`` pattern and no ``exclude`` pattern."""

    include: tuple[str, ...]
    exclude: tuple[str, ...] = ()

    @classmethod
    def parse(cls, include: str, exclude: str) -> "TopicFilter":
        """The filter of the two parameters' texts (:func:`parse_patterns`); ValueError if
        ``include`` holds no pattern (nothing would be served)."""
        included = parse_patterns(include, "include")
        if not included:
            raise ValueError("parameter include: no pattern, so no topic would be served (all of them: '*')")
        return cls(included, parse_patterns(exclude, "exclude"))

    def wants(self, topic: str) -> bool:
        """Whether ``topic`` (an absolute name) is served."""
        return (any(fnmatch.fnmatchcase(topic, p) for p in self.include)
                and not any(fnmatch.fnmatchcase(topic, p) for p in self.exclude))


@dataclass(frozen=True)
class Changes:
    """What must change for the served topics to follow the graph (each list sorted)."""

    added: list[str]
    """In the graph, not served yet: advertise and subscribe."""
    removed: list[str]
    """Served, gone from the graph (no publisher left): unadvertise."""
    changed: list[str]
    """Served, whose key (type, QoS needed) is another now: served again, anew."""


def changes(graph: Mapping[str, Hashable], served: Mapping[str, Hashable]) -> Changes:
    """The changes that make ``served`` (topic -> key) follow ``graph`` (topic -> key)."""
    return Changes(
        added=sorted(set(graph) - set(served)),
        removed=sorted(set(served) - set(graph)),
        changed=sorted(t for t in set(graph) & set(served) if graph[t] != served[t]),
    )


class LatchedMessages:
    """The last message of each publisher of a latched topic, with its log time: what a
    transient-local subscription of depth 1 per publisher holds (robot_description, /tf_static)."""

    def __init__(self) -> None:
        """Nothing kept yet."""
        self._last: dict[bytes, tuple[bytes, int]] = {}

    def keep(self, publisher: bytes, data: bytes, log_time: int) -> None:
        """Keep ``data``, the newest message of ``publisher`` (its gid), logged at ``log_time`` (ns)."""
        self._last[publisher] = (data, log_time)

    def messages(self) -> Iterable[tuple[bytes, int]]:
        """The kept messages with their log times, oldest first."""
        return sorted(self._last.values(), key=lambda kept: kept[1])

    def clear(self) -> None:
        """Forget every message (the subscription they came from is gone)."""
        self._last.clear()
