"""kw_topic echo's formats on their own (no ROS graph): every string a message can hold reads back
equal from the printed output, with a YAML parser for the documents and a CSV reader for the rows."""
from __future__ import annotations

import csv
import io

import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from kw_tools.topic import echo_csv_row, echo_yaml_document

# Strings that a formatter gets wrong: white space at the ends (the last CSV cell ends the line),
# quotes, separators, YAML indicators and document markers, line breaks of every kind, non-ASCII.
NASTY = [
    "", " ", "  ", "a ", " a", " a ", "\t", "a\t", "ab ---", "ab---", "---", "--- a", "...", "a: b", "a:", ":",
    "- a", "-", "#a", "a #b", "'", "''", '"', '""', "'a' ", '"a" ', ",", "a,b", "a,", ",a ", "\n", "a\n", "\na",
    "a\nb", "a \nb", "a\n\nb", "a\r", "a\rb", "\r\n", "a\x85b", "a\x85", "\u2028", "a\u2029b", "\x0b\x0c",
    "é", "日本語 ", "\U0001f600", "\ufeffa", "\xa0", "a\xa0", "\x00", "null", "~", "yes", "1", "0x1f", "1e3",
    ".inf", "&a", "*a", "!a", "%a", "@a", "`a", "{a}", "[a]", "|", ">", "?", "a" * 3000, "a " * 1500,
]


def _event(text: str):
    from kw_msgs.msg import GaitEvent

    msg = GaitEvent(reason=text, energy_lost=0.25, step_index=7)
    msg.header.frame_id = text
    return msg


def _printed(lines: list[str]) -> str:
    """What ``echo`` writes to stdout: each formatted message printed as one line."""
    return "".join(line + "\n" for line in lines)


def _yaml_round_trip(texts: list[str]) -> None:
    out = _printed([echo_yaml_document(_event(t)) for t in texts])
    docs = list(yaml.safe_load_all(out))
    assert docs[-1] is None and len(docs) == len(texts) + 1  # each document ends with its '---' line
    for doc, text in zip(docs, texts):
        assert doc["reason"] == text and doc["header"]["frame_id"] == text
        assert doc["step_index"] == 7 and doc["energy_lost"] == 0.25


def _csv_round_trip(texts: list[str], out_filter=lambda out: out) -> None:
    out = out_filter(_printed([echo_csv_row(_event(t)) for t in texts]))
    rows = list(csv.reader(io.StringIO(out, newline="")))
    assert len(rows) == len(texts)
    for row, text in zip(rows, texts):
        # Header (sec, nanosec, frame_id), type, leg_pair, step_index, q, dq_pre, dq_post, energy_lost, reason.
        assert len(row) == 17 and row[2] == text and row[-1] == text
        assert row[5] == "7" and row[-2] == "0.25"


def test_yaml_documents_read_back_every_nasty_string():
    _yaml_round_trip(NASTY)


def test_csv_rows_read_back_every_nasty_string():
    _csv_round_trip(NASTY)


def test_csv_white_space_at_a_line_end_survives_a_reader_that_strips_lines():
    # The last cell of a row ends its line: unquoted, its trailing space is lost to any reader that
    # trims lines or the whole output (the kw_topic test once lost one so).
    for text in ("a ", "KO_gdbb \" ", " ", "a\t", "a\xa0"):
        _csv_round_trip([text, text], out_filter=str.strip)
        _csv_round_trip([text], out_filter=lambda out: "\n".join(line.strip() for line in out.splitlines()))


def test_csv_row_of_one_empty_string_is_not_an_empty_line():
    from std_msgs.msg import Empty, String

    assert list(csv.reader(io.StringIO(_printed([echo_csv_row(String(data=""))])))) == [[""]]
    assert echo_csv_row(String(data="x")) == "x"  # plain cells stay as ros2cli prints them
    assert echo_csv_row(Empty()) == ""


@settings(max_examples=400, deadline=None)
@given(st.lists(st.text(alphabet=st.characters(blacklist_categories=("Cs",))), min_size=1, max_size=4))
def test_any_strings_read_back_in_both_formats(texts):
    _yaml_round_trip(texts)
    _csv_round_trip(texts)
