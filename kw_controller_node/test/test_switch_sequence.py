"""Switch-event sequence numbers: gaps are lost events, repeats and older numbers duplicates, across the wrap."""
from __future__ import annotations

from kw_controller_node.boards.base import AdapterStats, SwitchSequence


def test_gaps_duplicates_and_the_wrap_of_a_16_bit_counter():
    stats = AdapterStats()
    seq = SwitchSequence(0xFFFF, stats)
    accepted = [seq.accept(n) for n in (0xFFFD, 0xFFFE, 0x0001, 0x0001, 0xFFFF, 0x0004)]
    # 0xFFFF and 0x0000 were skipped before 0x0001 (2 lost), then 0x0002 and 0x0003 (2 lost).
    assert accepted == [True, True, True, False, False, True]
    assert (stats.switch_events, stats.switch_events_lost, stats.switch_duplicates) == (4, 4, 2)
    seq.reset()  # a board that restarted counts from anything
    assert seq.accept(0x0001) and stats.switch_events == 5


def test_a_32_bit_counter_uses_its_own_width():
    stats = AdapterStats()
    seq = SwitchSequence(0xFFFFFFFF, stats)
    assert seq.accept(0x10) and seq.accept(0x10 + 0x9000)  # far ahead for 16 bits, still ahead for 32
    assert stats.switch_events_lost == 0x9000 - 1 and stats.switch_duplicates == 0
