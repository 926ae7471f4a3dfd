"""The QoS profile of each topic of :mod:`kw_contract.topics`, for rclpy publishers and subscribers."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from kw_contract.topics import Topic

__all__ = ["qos"]


def qos(topic: Topic) -> QoSProfile:
    """Reliable, keep last ``topic.depth``, transient local if ``topic.latched`` (else volatile)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic.depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE)
