"""Parser tests on hand-written Vicon exports (one per format feature) and on malformed ones."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kw_mocap_node.vicon import ViconFormatError, missing_frames, read_vicon_csv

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
