"""Parser tests on hand-written Vicon exports (one per format feature) and on malformed ones."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kw_mocap_node.vicon import ViconFormatError, missing_frames, read_vicon_csv, read_vicon_text
from kw_mocap_node.vicon.writer import write_vicon_csv

DATA = Path(__file__).parent / "data"


def test_nexus_trajectories_values_units_and_gaps() -> None:
    vf = read_vicon_csv(DATA / "nexus_trajectories.csv")
    assert vf.separator == ","
    tr = vf.trajectories
    assert tr.rate == 100.0
    assert list(tr.channels) == ["Walker:HipL", "Walker:KneeL", "Walker:Ankle"]
    knee = tr.channel("KneeL")
    assert knee.subject == "Walker" and knee.label == "KneeL"
    assert knee.source_units == ("mm",) * 3 and knee.units == ("m",) * 3
    assert knee.file_column == 6
    np.testing.assert_allclose(tr.position("HipL")[:, 0], [0.0105, 0.0115, 0.0125, 0.0135, 0.0145], rtol=0, atol=1e-15)
    np.testing.assert_allclose(tr.position("Walker:KneeL")[0], [0.012, -0.020, 0.55025], rtol=0, atol=1e-15)
    assert np.isnan(tr.position("KneeL")[1:3]).all()
    np.testing.assert_allclose(tr.time, [0.0, 0.01, 0.02, 0.03, 0.04])
    gaps = tr.gaps()
    assert gaps["Walker:HipL"].missing == 0 and gaps["Walker:HipL"].runs == ()
    assert gaps["Walker:KneeL"].missing == 2 and gaps["Walker:KneeL"].runs == ((2, 3),)
    assert gaps["Walker:Ankle"].runs == ((5, 5),)
    assert set(vf.gap_summary()["Trajectories"]) == {"Walker:KneeL", "Walker:Ankle"}


def test_sections_in_any_order_with_bom_crlf_padding_and_devices() -> None:
    path = DATA / "nexus_sections_crlf_bom.csv"
    raw = path.read_bytes()
    assert raw.startswith(b"\xef\xbb\xbf") and b"\r\n" in raw  # the fixture really has both
    vf = read_vicon_csv(path)
    assert list(vf.sections) == ["Devices", "Segments", "Trajectories", "Model Outputs", "Joints"]
    dev = vf.section("Devices")
    assert dev.rate == 200.0 and dev.sub_frames == 2
    np.testing.assert_allclose(dev.time, [0.0, 0.005, 0.01, 0.015])
    np.testing.assert_allclose(dev.get("Imported Force Plate #1 - Force", ["Fz"])[:, 0], [-9.8, -9.75, -9.7, -9.65])
    seg = vf.section("Segments")
    np.testing.assert_allclose(seg.rotation("Hip")[:, 1], math.radians(16.17))
    np.testing.assert_allclose(seg.position("Walker:Hip")[1], [0.110, 0.0, 0.799])
    tr = vf.trajectories
    assert tr.gaps()["Walker:Spare"].empty
    mo = vf.section("Model Outputs")
    np.testing.assert_allclose(mo.get("KneeAngle", ["X"])[:, 0], [math.pi / 2, math.pi / 4])
    assert mo.channel("Power").units == ("W",) * 3
    jt = vf.section("Joints")
    np.testing.assert_allclose(jt.rotation("Knee")[1], [0.4, 0.5, 0.6])
    np.testing.assert_allclose(jt.position("Knee")[1], [0.004, 0.005, 0.006])


def test_semicolon_with_decimal_comma() -> None:
    vf = read_vicon_csv(DATA / "semicolon_decimal_comma.csv")
    assert vf.separator == ";"
    tr = vf.trajectories
    assert tr.rate == pytest.approx(119.88)
    p = tr.position("Toe")
    np.testing.assert_allclose(p[0], [0.0015, -0.00225, 1.0])
    np.testing.assert_allclose(p[2], [0.0035, -0.00275, 1.0025])
    assert np.isnan(p[1]).all()


def test_tracker_objects_merge_angle_and_position() -> None:
    vf = read_vicon_csv(DATA / "tracker_objects.csv")
    obj = vf.section("Objects")
    ch = obj.channel("Walker")
    assert ch.components == ("RX", "RY", "RZ", "TX", "TY", "TZ")
    np.testing.assert_allclose(obj.rotation("Walker:Walker")[2], [0.03, 0.04, 0.05])
    np.testing.assert_allclose(obj.position("Walker")[0], [0.1, 0.2, 0.3])


def test_tracker_unlabeled_markers_without_subject() -> None:
    vf = read_vicon_csv(DATA / "tracker_unlabeled_semicolon.csv")
    tr = vf.trajectories
    ch = tr.channel("1 1937")
    assert ch.subject is None
    np.testing.assert_allclose(tr.position("1 1936")[1], [-0.391978, -6.18003, 1.73443])


def test_padding_empty_column_other_units_and_missing_frames() -> None:
    vf = read_vicon_csv(DATA / "padded_empty_column.csv")
    tr = vf.trajectories
    assert tr.rate == 60.0
    assert tr.values.shape == (3, 6)
    np.testing.assert_allclose(tr.position("A")[2], [0.13, 0.23, 0.33])
    assert tr.channel("Dead").units == ("m",) * 3
    assert tr.gaps()["Walker:Dead"].empty
    np.testing.assert_array_equal(missing_frames(tr), [12])
    np.testing.assert_allclose(tr.time, np.array([9, 10, 12]) / 60.0)


GOOD_HEAD = "Trajectories\n100\n,,S:A,,\nFrame,Sub Frame,X,Y,Z\n,,mm,mm,mm\n"


@pytest.mark.parametrize(
    ("text", "line", "column", "words"),
    [
        (GOOD_HEAD + "1,0,1,2,3\n2,0,1,x2,3\n", 7, 4, "expected a number"),
        (GOOD_HEAD + "1,0,1,2,3,4\n", 6, 6, "beyond the last"),
        (GOOD_HEAD.replace(",,mm,mm,mm", ",,mm,inch,mm") + "1,0,1,2,3\n", 5, 4, "unknown unit 'inch'"),
        (GOOD_HEAD.replace("100", "fast") + "1,0,1,2,3\n", 2, 1, "rate line"),
        (GOOD_HEAD.replace("Trajectories", "Trajectorys") + "1,0,1,2,3\n", 1, 1, "section title"),
        (GOOD_HEAD.replace(",,mm,mm,mm\n", "") + "1,0,1,2,3\n", 5, 1, "units row"),
        (GOOD_HEAD + "2,0,1,2,3\n1,0,1,2,3\n", 7, 1, "increasing order"),
        (GOOD_HEAD + "1.5,0,1,2,3\n", 6, 1, "whole Frame"),
        (GOOD_HEAD + ",0,1,2,3\n", 6, 1, "whole Frame"),
        (GOOD_HEAD.replace(",,S:A,,", ",,,,S:A") + "1,0,1,2,3\n", 3, 3, "item name"),
        (GOOD_HEAD.replace("Frame,Sub Frame,X,Y,Z", "Frame,Sub Frame,X,,Z") + "1,0,1,2,3\n", 4, 4, "component label"),
        (GOOD_HEAD.replace(",,S:A,,", ",,S:A,,S:A") + "1,0,1,2,3\n", 3, 5, "appears twice"),
        (GOOD_HEAD.replace("X,Y,Z", "X,X,Z") + "1,0,1,2,3\n", 4, 3, "repeated component"),
        (GOOD_HEAD + "1,0,1,2,3\n\n" + GOOD_HEAD + "1,0,1,2,3\n", 8, 1, "second 'Trajectories'"),
        ("Trajectories\n100\n", None, None, "no component row"),
        # Strict cells: words, out-of-range numbers, quotes, digit groups, a carriage return.
        (GOOD_HEAD + "1,0,1,inf,3\n2,0,1,2,3\n", 6, 4, "expected a finite number or an empty cell, found 'inf'"),
        (GOOD_HEAD + "1,0,1,2,3\n2,0,-Infinity,2,3\n", 7, 3, "found '-Infinity'"),
        (GOOD_HEAD + "1,0,1,2,+NaN\n2,0,1,2,3\n", 6, 5, "found '+NaN'"),
        (GOOD_HEAD + "1,0,1,2,3\n2,0,1,1e999,3\n", 7, 4, "out of the range of float64, found '1e999'"),
        (GOOD_HEAD + '1,0,"1",2,3\n', 6, 3, "expected a number or an empty cell, found '\"1\"'"),
        (GOOD_HEAD + "1,0,1_000,2,3\n", 6, 3, "found '1_000'"),
        (GOOD_HEAD + "1,0,1,2,3\r2,0,1,2,3\n", 6, 5, "carriage return inside a line"),
        # Row widths: short rows, a value in the padding, a header wider than the data.
        (GOOD_HEAD + "1,0,1,2\n2,0,1,2,3\n", 6, 5, "expected 5 cells (as many as the component row), found 4"),
        (GOOD_HEAD + "1,0,1,2,3,,7\n2,0,1,2,3\n", 6, 7, "beyond the last of the 5 header columns, found '7'"),
        (GOOD_HEAD.replace(",,S:A,,", ",,S:A,,,S:B,,").replace("X,Y,Z", "X,Y,Z,X,Y,Z").replace(",,mm,mm,mm", ",,mm,mm,mm,mm,mm,mm")
         + "1,0,1,2,3\n2,0,1,2,3\n", 6, 6, "expected 8 cells (as many as the component row), found 5"),
        (GOOD_HEAD.replace(",,S:A,,", ",,S:A,,,S:B") + "1,0,1,2,3\n", 3, 6, "a name 'S:B' beyond the last component column (5)"),
        # A truncated last row, with or without its line end.
        (GOOD_HEAD + "1,0,1,2,3\n2,0,90", 7, 4, "the file seems truncated: its last row has 3 of the 5 cells"),
        (GOOD_HEAD + "1,0,1,2,3\n2,0,90\n", 7, 4, "the file seems truncated"),
        # Frames strictly increase.
        (GOOD_HEAD + "1,0,1,2,3\n2,0,1,2,3\n2,0,1,2,3\n", 8, 1, "frame 2 sub frame 0 repeats the row before"),
        (GOOD_HEAD + "1,0,1,2,3\n3,0,1,2,3\n2,0,1,2,3\n", 8, 1, "frame 2 sub frame 0 goes back after frame 3 sub frame 0"),
        # A header-only section is not a non-Vicon file.
        (GOOD_HEAD, 1, None, "Trajectories section has no data rows (its header is lines 1-5; line 6 is the end of the file)"),
        (GOOD_HEAD + "\n" + GOOD_HEAD.replace("Trajectories", "Segments"), 1, None,
         "Trajectories section has no data rows (its header is lines 1-5; line 6 ends the section)"),
    ],
)
def test_malformed_files_name_line_column_and_expectation(
    tmp_path: Path, text: str, line: int | None, column: int | None, words: str
) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ViconFormatError) as err:
        read_vicon_csv(path)
    e = err.value
    assert (e.line, e.column) == (line, column), str(e)
    assert words in str(e)
    assert str(path) in str(e)


def test_truncated_header_names_the_missing_row(tmp_path: Path) -> None:
    path = tmp_path / "short.csv"
    path.write_text("Trajectories\n100\n,,S:A,,\nFrame,Sub Frame,X,Y,Z\n")
    with pytest.raises(ViconFormatError, match=r"line 5, column 1: Trajectories: expected the units row"):
        read_vicon_csv(path)


def test_unknown_channel_lookup_lists_what_exists() -> None:
    tr = read_vicon_csv(DATA / "nexus_trajectories.csv").trajectories
    with pytest.raises(KeyError, match="HipL"):
        tr.channel("Nose")
    with pytest.raises(KeyError, match="no component 'W'"):
        tr.get("HipL", ["W"])


def test_large_block_equals_values_written(tmp_path: Path) -> None:
    """A generated file with gaps in random places reads back exactly (numeric fast path)."""
    rng = np.random.default_rng(3)
    n, m = 2000, 7
    vals = rng.normal(0.0, 500.0, (n, 3 * m)).round(4)
    holes = rng.random((n, m)) < 0.05
    lines = []
    for k in range(n):
        row = [f"{v:.4f}" for v in vals[k]]
        for j in np.flatnonzero(holes[k]):
            row[3 * j: 3 * j + 3] = ["", "", ""]
        lines.append(f"{k + 1},0," + ",".join(row))
    head = "Trajectories\n250\n,," + ",".join(f"S:M{j},," for j in range(m)) + "\nFrame,Sub Frame," + ",".join(["X,Y,Z"] * m) + "\n,," + ",".join(["mm"] * 3 * m) + "\n"
    path = tmp_path / "gen.csv"
    path.write_text(head + "\n".join(lines) + "\n")
    tr = read_vicon_csv(path).trajectories
    expect = vals * 1e-3
    expect[np.repeat(holes, 3, axis=1)] = np.nan
    np.testing.assert_array_equal(tr.values, expect)
    assert sum(g.missing for g in tr.gaps().values()) == int(holes.sum())


SPACE_GAPS = GOOD_HEAD + "1,0,1, ,3\n2,0,\t , ,\n3,0,4,5,6\n4,0,  7 ,8,9\n"


@pytest.mark.parametrize("block_bytes", [1, 16, 1 << 20])
def test_whitespace_cells_are_gaps_in_the_gap_report(block_bytes: int) -> None:
    tr = read_vicon_text(SPACE_GAPS, block_bytes=block_bytes).trajectories
    np.testing.assert_array_equal(tr.values, np.array([[1, np.nan, 3], [np.nan] * 3, [4, 5, 6], [7, 8, 9]]) * 1e-3)
    gap = tr.gaps()["S:A"]
    assert (gap.missing, gap.total, gap.runs) == (2, 4, ((1, 2),))


def test_nonfinite_words_when_allowed_nan_is_a_gap_inf_a_value() -> None:
    text = GOOD_HEAD + "1,0,NaN,inf,3\n2,0,-nan,-Infinity,+INF\n3,0,1,2,3\n"
    tr = read_vicon_text(text, allow_nonfinite=True).trajectories
    np.testing.assert_array_equal(tr.values, np.array([[np.nan, np.inf, 3], [np.nan, -np.inf, np.inf], [1, 2, 3]]) * 1e-3)
    assert tr.gaps()["S:A"].runs == ((1, 2),)  # the nan cells; inf is no gap but a value
    with pytest.raises(ViconFormatError, match="line 6, column 3: Trajectories: expected a finite number"):
        read_vicon_text(text)


@pytest.mark.parametrize("end", ["", "\n", "\r\n"])
def test_truncated_last_row_dropped_on_request_and_recorded(tmp_path: Path, end: str) -> None:
    path = tmp_path / "cut.csv"
    path.write_bytes((GOOD_HEAD + "1,0,1,2,3\n2,0,4,5,6\n3,0,903.981,1" + end).encode())
    with pytest.raises(ViconFormatError) as err:
        read_vicon_csv(path)
    assert (err.value.line, err.value.column) == (8, 5) and "seems truncated" in str(err.value)
    vf = read_vicon_csv(path, drop_truncated_last_row=True)
    assert vf.dropped_rows == {"Trajectories": 8}
    np.testing.assert_array_equal(vf.trajectories.frame, [1, 2])
    np.testing.assert_array_equal(vf.trajectories.values, np.array([[1, 2, 3], [4, 5, 6]]) * 1e-3)
    assert read_vicon_text(GOOD_HEAD + "1,0,1,2,3\n", drop_truncated_last_row=True).dropped_rows == {}


def test_short_row_before_a_blank_line_is_no_truncation() -> None:
    with pytest.raises(ViconFormatError, match="line 7, column 4: Trajectories: expected 5 cells"):
        read_vicon_text(GOOD_HEAD + "1,0,1,2,3\n2,0,1\n\n", drop_truncated_last_row=True)


def test_quoted_header_cells_follow_csv_rules() -> None:
    text = ('"Trajectories"\n100\n,,"Walker:Hip,L",,,"Walker:""Knee""",,\n"Frame","Sub Frame",X,Y,Z,X,Y,Z\n'
            ',,mm,mm,mm,mm,"mm",mm\n1,0,1,2,3,4,5,6\n')
    tr = read_vicon_text(text).trajectories
    assert list(tr.channels) == ["Walker:Hip,L", 'Walker:"Knee"']
    assert tr.channel("Hip,L").file_column == 3 and tr.channel('"Knee"').file_column == 6
    np.testing.assert_array_equal(tr.position('Walker:"Knee"')[0], np.array([4, 5, 6]) * 1e-3)


def test_named_item_empty_throughout_is_kept_trailing_empty_names_are_padding() -> None:
    text = ",,S:A,,,S:B,,,,,\nFrame,Sub Frame,X,Y,Z,X,Y,Z,,,\n,,mm,mm,mm,mm,mm,mm,,,\n"
    tr = read_vicon_text("Trajectories\n100\n" + text + "1,0,1,2,3,,,,,,\n2,0,1,2,3,,,\n").trajectories
    assert list(tr.channels) == ["S:A", "S:B"] and tr.values.shape == (2, 6)
    assert tr.gaps()["S:B"].empty


def test_missing_frames_of_a_section_are_its_holes() -> None:
    rows = [1, 2, 5, 6, 7, 10, 12]
    tr = read_vicon_text(GOOD_HEAD + "".join(f"{f},0,1,2,3\n" for f in rows)).trajectories
    expect = np.setdiff1d(np.arange(1, 13), rows)
    np.testing.assert_array_equal(tr.missing_frames, expect)
    np.testing.assert_array_equal(missing_frames(tr), expect)
    assert tr.missing_frames.dtype == np.int64


@pytest.mark.parametrize("name", sorted(p.name for p in DATA.glob("*.csv")))
def test_block_size_does_not_change_what_is_read(name: str) -> None:
    """Blocks of one line, of a few lines and of the whole file read the same sections."""
    ref = read_vicon_csv(DATA / name)
    for block_bytes in (1, 37, 200):
        vf = read_vicon_csv(DATA / name, block_bytes=block_bytes)
        assert list(vf.sections) == list(ref.sections)
        for title, sec in ref.sections.items():
            np.testing.assert_array_equal(vf.sections[title].values, sec.values)
            np.testing.assert_array_equal(vf.sections[title].frame, sec.frame)
            np.testing.assert_array_equal(vf.sections[title].sub_frame, sec.sub_frame)


def _expected_from_text(path: Path, ncols: int) -> np.ndarray:
    """The data block of a one-section file parsed cell by cell with Python's float (an
    independent reference): mm -> m, empty -> NaN."""
    rows = path.read_text().splitlines()[5:]
    out = np.full((len(rows), ncols), np.nan)
    for r, line in enumerate(rows):
        for c, cell in enumerate(line.split(",")[2:]):
            if cell:
                out[r, c] = float(cell) * 1e-3
    return out


@pytest.mark.parametrize("block_bytes", [4096, 1 << 20])
def test_round_trip_of_a_generated_nexus_file_with_gaps(tmp_path: Path, block_bytes: int) -> None:
    """writer -> reader, bit for bit, through pyarrow block by block (4 kB: hundreds of blocks)."""
    rng = np.random.default_rng(7)
    n = 3000
    markers = {}
    for k in range(8):
        xyz = rng.uniform(-2.0, 2.0, (n, 3)) * rng.choice([1e-3, 1.0, 10.0])
        for _ in range(3):
            s = int(rng.integers(0, n))
            xyz[s:s + int(rng.integers(1, 200))] = np.nan
        markers[f"{'Walker' if k < 4 else 'Rig'}:M{k}"] = xyz
    path = tmp_path / "gen.csv"
    write_vicon_csv(path, 1000.0, markers=markers, first_frame=11, decimals=3)
    tr = read_vicon_csv(path, block_bytes=block_bytes).trajectories
    expect = _expected_from_text(path, 24)
    assert tr.values.shape == expect.shape and tr.values.flags.c_contiguous
    np.testing.assert_array_equal(tr.values, expect)
    np.testing.assert_array_equal(tr.frame, np.arange(11, 11 + n))
    missing = np.isnan(np.stack(list(markers.values()), axis=1)).any(axis=2)
    for j, (name, gap) in enumerate(tr.gaps().items()):
        assert gap.missing == int(missing[:, j].sum()), name


def test_error_deep_in_a_late_block_names_its_line_and_column(tmp_path: Path) -> None:
    lines = [f"{k},0,{k}.5,-{k}.25,{k}" for k in range(1, 5001)]
    lines[4321] = "4322,0,1.5,x,2"
    path = tmp_path / "late.csv"
    path.write_text(GOOD_HEAD + "\n".join(lines) + "\n")
    with pytest.raises(ViconFormatError, match=r"line 4327, column 4: Trajectories: expected a number or an empty cell, found 'x'"):
        read_vicon_csv(path, block_bytes=2048)
