"""C3D files: round trips, the same trial as C3D and CSV, units, analog scaling, malformed files.

References: the values written (C3D stores float32), the CSV export of the same walk, raw
words read from the file's bytes with numpy (the C3D layout, not the library), and the scaling
``(raw - offset) * scale * gen_scale`` worked out by hand from the specification.
"""
from __future__ import annotations

import struct
import warnings
from pathlib import Path

import c3d
import numpy as np
import pytest

from kw_mocap_node.planar import LINK_INDEX, default_skeleton_map, project
from kw_mocap_node.synthetic import corrupt, simulate_walk, walk_markers
from kw_mocap_node.vicon import Channel, Section, ViconFile, ViconFormatError, read_c3d, read_capture, read_vicon_csv, write_c3d
from kw_mocap_node.vicon.writer import write_vicon_csv

F32 = 2.0 ** -24  # float32 rounding, relative


def _markers(items: dict[str, np.ndarray], rate: float, first_frame: int = 1) -> Section:
    """A Trajectories section (m) built directly from arrays, as the readers build it."""
    n = len(next(iter(items.values())))
    channels = {
        name: Channel(name, name.partition(":")[0], name.partition(":")[2], ("X", "Y", "Z"), ("m",) * 3,
                      ("m",) * 3, (3 * k, 3 * k + 1, 3 * k + 2), k + 1)
        for k, name in enumerate(items)
    }
    frame = np.arange(first_frame, first_frame + n)
    return Section("Trajectories", rate, frame, np.zeros(n, dtype=np.int64), np.hstack(list(items.values())), channels, 0)


def _devices(items: dict[str, tuple[str, np.ndarray]], rate: float, frames: np.ndarray, sub: int) -> Section:
    """A Devices section of one-component channels (SI unit, (n * sub,) samples)."""
    channels = {name: Channel(name, None, name, (name,), (unit,), (unit,), (k,), k + 1) for k, (name, (unit, _)) in enumerate(items.items())}
    values = np.column_stack([v for _, v in items.values()])
    return Section("Devices", rate, np.repeat(frames, sub), np.tile(np.arange(sub), len(frames)), values, channels, 0)


def _add_frames(w: c3d.Writer, frames: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """Frames to the library's Writer as an (n, 2) object array (a list of equal shapes would be merged)."""
    arr = np.empty((len(frames), 2), dtype=object)
    for k, (points, analog) in enumerate(frames):
        arr[k, 0], arr[k, 1] = points, analog
    w.add_frames(arr)


def _data_words(path: Path, dtype: str) -> np.ndarray:
    """Every word of the data section, from the bytes: the header's word 9 is its first block."""
    raw = path.read_bytes()
    (data_block,) = struct.unpack_from("<H", raw, 16)
    return np.frombuffer(raw[(data_block - 1) * 512:], dtype=dtype)


def test_round_trip_markers_gaps_analogs_rates_units(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    n, sub = 40, 10
    hip = rng.uniform(-2.0, 2.0, (n, 3))
    knee = rng.uniform(-2.0, 2.0, (n, 3))
    knee[5:9] = np.nan  # a gap of 4 frames
    knee[20, 1] = np.nan  # one coordinate missing: the whole point is missing
    markers = _markers({"Robot:Hip": hip, "Robot:Knee": knee}, 100.0, first_frame=7)
    volts = rng.normal(0.0, 2.0, n * sub)
    force = rng.normal(0.0, 500.0, n * sub)
    devices = _devices({"EMG": ("V", volts), "Plate:Fz": ("N", force)}, 1000.0, markers.frame, sub)
    path = tmp_path / "trial.c3d"
    write_c3d(path, markers, devices)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a valid file reads without a warning
        vf = read_c3d(path)
    assert list(vf.sections) == ["Trajectories", "Devices"] and vf.path == str(path)
    tr, dev = vf.trajectories, vf.section("Devices")
    assert tr.rate == 100.0 and dev.rate == 1000.0 and dev.sub_frames == sub
    np.testing.assert_array_equal(tr.frame, np.arange(7, 7 + n))
    np.testing.assert_allclose(tr.time, (np.arange(7, 7 + n) - 1) / 100.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dev.time, (6 * sub + np.arange(n * sub)) / 1000.0, rtol=0, atol=1e-15)
    assert list(tr.channels) == ["Robot:Hip", "Robot:Knee"] and list(dev.channels) == ["EMG", "Plate:Fz"]
    knee_ch = tr.channel("Knee")
    assert (knee_ch.subject, knee_ch.label, knee_ch.units, knee_ch.source_units) == ("Robot", "Knee", ("m",) * 3, ("mm",) * 3)
    assert dev.channel("Plate:Fz").units == ("N",) and dev.channel("EMG").units == ("V",)
    # Stored as float32 mm, read back as m: exactly the float32 of the written value.
    whole = np.where(np.isnan(knee).any(axis=1, keepdims=True), np.nan, knee)
    for name, v in (("Robot:Hip", hip), ("Robot:Knee", whole)):
        want = np.float32(v / 1e-3).astype(np.float64) * 1e-3
        np.testing.assert_array_equal(tr.position(name), want)
        np.testing.assert_allclose(tr.position(name), v, rtol=F32, atol=0)  # NaN where v is NaN
    np.testing.assert_allclose(dev.get("EMG")[:, 0], volts, rtol=F32, atol=0)
    np.testing.assert_allclose(dev.get("Fz")[:, 0], force, rtol=F32, atol=0)
    gaps = tr.gaps()
    assert gaps["Robot:Hip"].missing == 0
    assert gaps["Robot:Knee"].runs == ((12, 15), (27, 27)) and gaps["Robot:Knee"].missing == 5
    assert np.isnan(tr.position("Knee")[20]).all()  # not only the missing coordinate
    # The file itself, through the library's own reader: residual -1 at exactly the gaps.
    with open(path, "rb") as fh:
        r = c3d.Reader(fh)
        residual = np.array([p[:, 3] for _, p, _ in r.read_frames()])
    np.testing.assert_array_equal(residual[:, 1] < 0, np.isnan(knee).any(axis=1))
    assert (residual[:, 0] >= 0).all()


def _same_trial(tmp_path: Path) -> tuple[ViconFile, ViconFile, dict[str, np.ndarray]]:
    """One synthetic walk with gaps, exported as CSV (writer.write_vicon_csv) and as C3D."""
    walk = simulate_walk(duration=1.5, rate=100.0)
    markers = corrupt(walk_markers(walk), noise=0.0, gap_rate=0.01, gap_length=3, seed=5)
    csv, c3d_path = tmp_path / "walk.csv", tmp_path / "walk.c3d"
    write_vicon_csv(csv, 100.0, markers=markers)  # mm with 6 decimals: 1e-9 m
    write_c3d(c3d_path, _markers(markers, 100.0))
    return read_vicon_csv(csv), read_capture(c3d_path), markers


def test_same_trial_as_csv_and_c3d_reads_the_same(tmp_path: Path) -> None:
    from_csv, from_c3d, markers = _same_trial(tmp_path)
    a, b = from_csv.trajectories, from_c3d.trajectories
    assert list(a.channels) == list(b.channels) == list(markers)
    assert a.rate == b.rate
    np.testing.assert_array_equal(a.frame, b.frame)
    np.testing.assert_array_equal(a.time, b.time)
    assert np.isnan(a.values).sum() > 0  # the trial really has gaps
    np.testing.assert_array_equal(np.isnan(a.values), np.isnan(b.values))
    assert a.gaps() == b.gaps()
    # CSV: rounded to 1e-6 mm; C3D: float32 of the mm value.
    np.testing.assert_allclose(b.values, a.values, rtol=F32, atol=1e-9)
    for name, ch in b.channels.items():
        assert (ch.components, ch.units, ch.source_units) == (a.channels[name].components, ("m",) * 3, ("mm",) * 3)


def test_same_trial_projects_to_the_same_link_angles(tmp_path: Path) -> None:
    from_csv, from_c3d, _ = _same_trial(tmp_path)
    smap = default_skeleton_map()
    pa, pb = project(from_csv, smap), project(from_c3d, smap)
    np.testing.assert_array_equal(pa.time, pb.time)
    np.testing.assert_array_equal(pa.frame, pb.frame)
    mapped = [LINK_INDEX[name] for name in smap.links]
    ok = np.isfinite(pa.q[:, mapped])
    assert ok.sum() > 0.8 * ok.size and not ok.all()
    np.testing.assert_array_equal(np.isfinite(pa.q), np.isfinite(pb.q))
    # Positions agree to ~1e-7 m on links of 0.5 m: angles to well below 1e-6 rad.
    np.testing.assert_allclose(pb.q[:, mapped][ok], pa.q[:, mapped][ok], rtol=0, atol=1e-6)
    assert pb.plane_rotation == pytest.approx(pa.plane_rotation, abs=1e-6) and pb.flipped == pa.flipped
    assert pa.plane_rotation == pytest.approx(0.2822, abs=1e-6)  # the rotation the walk was written with


@pytest.mark.parametrize("units", ["m", "cm"])
def test_units_mm_and_other_lengths_read_the_same(tmp_path: Path, units: str) -> None:
    rng = np.random.default_rng(11)
    pts = {"S:A": rng.uniform(-3.0, 3.0, (25, 3)), "S:B": rng.uniform(-3.0, 3.0, (25, 3))}
    section = _markers(pts, 50.0)
    in_mm, other = tmp_path / "mm.c3d", tmp_path / f"{units}.c3d"
    write_c3d(in_mm, section)
    write_c3d(other, section, point_units=units)
    a, b = read_c3d(in_mm).trajectories, read_c3d(other).trajectories
    assert a.channel("S:A").source_units == ("mm",) * 3 and b.channel("S:A").source_units == (units,) * 3
    np.testing.assert_allclose(b.values, a.values, rtol=2 * F32, atol=0)
    # Independent of the reader: the raw float32 words of the two files differ by the unit ratio.
    per_m = {"m": 1.0, "cm": 100.0}[units]
    words_mm = _data_words(in_mm, "<f4")[: 25 * 2 * 4].reshape(25, 2, 4)
    words_other = _data_words(other, "<f4")[: 25 * 2 * 4].reshape(25, 2, 4)
    np.testing.assert_allclose(words_mm[:, :, :3], words_other[:, :, :3] * (1000.0 / per_m), rtol=4 * F32, atol=0)
    np.testing.assert_allclose(words_mm[:, 0, :3], pts["S:A"] * 1000.0, rtol=F32, atol=0)
    with open(other, "rb") as fh:
        assert c3d.Reader(fh).get("POINT:UNITS").string_value.strip() == units


def _integer_file(path: Path, raw_points: np.ndarray, raw_analog: np.ndarray, scales: list[float],
                  offsets: list[int], gen_scale: float, units: list[str], point_units: str = "mm") -> None:
    """A C3D file in integer storage (POINT:SCALE > 0) written with the library's own Writer.

    raw_points: (n, points, 3) int16 words, -32768 marks a missing point; raw_analog: (n,
    channels, sub) int16 words. Scales and offsets are powers of two and integers, so that the
    Writer's division of the values given lands exactly on the raw words."""
    point_scale = 0.125
    n, used, _ = raw_points.shape
    sub = raw_analog.shape[2]
    w = c3d.Writer(point_rate=50.0, analog_rate=50.0 * sub, point_scale=point_scale, point_units=point_units, gen_scale=gen_scale)
    w.set_point_labels([f"Walker:P{i}" for i in range(used)])
    w.set_analog_labels(["EMG:Left", "Force.Fz"])
    w.set_analog_scales(scales)
    w.set_analog_offsets(offsets)
    width = max(len(u) for u in units)
    w.analog_group.add_str("UNITS", "units", "".join(u.ljust(width) for u in units), width, len(units))
    w.set_start_frame(3)
    scale = np.array(scales)[:, None] * gen_scale
    off = np.array(offsets)[:, None]
    frames = []
    for k in range(n):
        points = np.zeros((used, 5), dtype=np.float32)
        points[:, :3] = raw_points[k] * point_scale
        points[:, 3] = np.where((raw_points[k] == -32768).any(axis=1), -1.0, 0.0)
        frames.append((points, (raw_analog[k] - off) * scale))
    _add_frames(w, frames)
    with open(path, "wb") as fh:
        w.write(fh)


def test_integer_storage_analog_scale_offset_by_hand(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    n, used, sub = 6, 2, 4
    raw_points = rng.integers(-8000, 8000, (n, used, 3)).astype(np.int16)
    raw_points[2, 1] = -32768  # point 2 missing in the third frame
    raw_analog = rng.integers(-3000, 3000, (n, 2, sub)).astype(np.int16)
    path = tmp_path / "int.c3d"
    _integer_file(path, raw_points, raw_analog, scales=[0.5, 0.25], offsets=[3, -2], gen_scale=2.0, units=["mV", "N"])
    # The words in the file, from its bytes: per frame 4 words per point, then sub x channels.
    words = _data_words(path, "<i2")[: n * (4 * used + 2 * sub)].reshape(n, 4 * used + 2 * sub)
    file_analog = words[:, 4 * used:].reshape(n, sub, 2)
    np.testing.assert_array_equal(file_analog.transpose(0, 2, 1), raw_analog)
    assert (words[2, 4 * 1 + 3] < 0) and (words[:, 3] >= 0).all()  # residual word of the missing point
    vf = read_c3d(path)
    dev, tr = vf.section("Devices"), vf.trajectories
    assert dev.rate == 200.0 and dev.sub_frames == sub and tr.rate == 50.0
    # By hand: (raw - offset) * scale * gen_scale, then mV -> V for the first channel.
    emg = (raw_analog[:, 0, :].astype(float) - 3) * 0.5 * 2.0 * 1e-3
    fz = (raw_analog[:, 1, :].astype(float) + 2) * 0.25 * 2.0
    np.testing.assert_allclose(dev.get("EMG:Left")[:, 0], emg.ravel(), rtol=1e-15, atol=0)
    np.testing.assert_allclose(dev.get("Force.Fz")[:, 0], fz.ravel(), rtol=1e-15, atol=0)
    left = dev.channel("EMG:Left")
    assert (left.subject, left.label, left.components, left.units, left.source_units) == ("EMG", "Left", ("Left",), ("V",), ("mV",))
    np.testing.assert_array_equal(dev.frame[:sub], [3] * sub)
    np.testing.assert_array_equal(dev.sub_frame[:sub], np.arange(sub))
    # Points: raw word * POINT:SCALE, in mm -> m.
    want = raw_points.astype(float) * 0.125 * 1e-3
    want[2, 1] = np.nan
    np.testing.assert_allclose(tr.position("Walker:P1"), want[:, 1], rtol=1e-15, atol=0)
    np.testing.assert_allclose(tr.position("P0"), want[:, 0], rtol=1e-15, atol=0)
    assert tr.gaps()["Walker:P1"].runs == ((5, 5),)


def test_model_outputs_in_their_own_units(tmp_path: Path) -> None:
    """Points that POINT:ANGLES/MOMENTS list are Model Outputs in ANGLE_UNITS/MOMENT_UNITS, as Nexus writes them."""
    n = 5
    labels = ["Walker:HipOL", "Walker:LKneeAngles", "Walker:LKneeMoment"]
    values = np.stack([np.full((n, 3), 800.0), np.full((n, 3), 90.0), np.full((n, 3), 2500.0)], axis=1)
    w = c3d.Writer(point_rate=100.0)
    w.set_point_labels(labels)
    for name, text in (("ANGLES", "Walker:LKneeAngles"), ("ANGLE_UNITS", "deg"), ("MOMENTS", "Walker:LKneeMoment"), ("MOMENT_UNITS", "Nmm")):
        w.point_group.add_str(name, name, text, len(text))
    frames = []
    for k in range(n):
        points = np.zeros((3, 5), dtype=np.float32)
        points[:, :3] = values[k]
        frames.append((points, np.empty((0, 0))))
    _add_frames(w, frames)
    path = tmp_path / "outputs.c3d"
    with open(path, "wb") as fh:
        w.write(fh)
    vf = read_c3d(path)
    assert list(vf.trajectories.channels) == ["Walker:HipOL"]
    mo = vf.section("Model Outputs")
    assert list(mo.channels) == ["Walker:LKneeAngles", "Walker:LKneeMoment"]
    assert mo.channel("LKneeAngles").units == ("rad",) * 3 and mo.channel("LKneeMoment").units == ("N.m",) * 3
    np.testing.assert_allclose(mo.get("LKneeAngles"), np.pi / 2, rtol=1e-15)
    np.testing.assert_allclose(mo.get("LKneeMoment"), 2.5, rtol=1e-15)
    np.testing.assert_allclose(vf.trajectories.position("HipOL"), 0.8, rtol=1e-15)
    # And the writer puts them back in the same sections.
    again = tmp_path / "again.c3d"
    write_c3d(again, vf)
    vf2 = read_c3d(again)
    assert list(vf2.sections) == ["Trajectories", "Model Outputs"]
    np.testing.assert_allclose(vf2.section("Model Outputs").values, mo.values, rtol=F32)


def test_csv_fixture_with_devices_and_model_outputs_through_c3d(tmp_path: Path) -> None:
    csv = read_vicon_csv(Path(__file__).parent / "data" / "nexus_sections_crlf_bom.csv")
    keep = ViconFile(csv.path, csv.separator, {t: csv.sections[t] for t in ("Trajectories", "Model Outputs", "Devices")})
    with pytest.raises(ValueError, match=r"sections \['Segments', 'Joints'\] have no place in a C3D file"):
        write_c3d(tmp_path / "all.c3d", csv)
    write_c3d(tmp_path / "fixture.c3d", keep)
    back = read_c3d(tmp_path / "fixture.c3d")
    for title, sec in keep.sections.items():
        got = back.section(title)
        assert got.rate == sec.rate
        np.testing.assert_array_equal(got.time, sec.time)
        np.testing.assert_allclose(got.values, sec.values, rtol=F32, atol=0)
        np.testing.assert_array_equal(np.isnan(got.values), np.isnan(sec.values))
    assert list(back.section("Devices").channels) == [f"Imported Force Plate #1 - Force.{c}" for c in ("Fx", "Fy", "Fz")]


def test_read_capture_picks_by_extension(tmp_path: Path) -> None:
    section = _markers({"S:A": np.ones((3, 3))}, 100.0)
    write_c3d(tmp_path / "t.C3D", section)
    write_vicon_csv(tmp_path / "t.txt", 100.0, markers={"S:A": np.ones((3, 3))})
    assert read_capture(tmp_path / "t.C3D").separator == ""
    assert read_capture(tmp_path / "t.txt", separator=",").separator == ","
    with pytest.raises(ValueError, match=r"t\.C3D: options \['separator'\] apply to CSV exports"):
        read_capture(tmp_path / "t.C3D", separator=",")


def _valid(tmp_path: Path) -> bytes:
    path = tmp_path / "valid.c3d"
    write_c3d(path, _markers({"S:A": np.ones((200, 3)), "S:B": np.zeros((200, 3))}, 100.0))
    return path.read_bytes()


def _large_truncated(tmp_path: Path) -> bytes:
    """More than 65535 bytes of data (the library's counts are uint16), cut short."""
    path = tmp_path / "large.c3d"
    write_c3d(path, _markers({f"S:M{i}": np.ones((120, 3)) for i in range(50)}, 100.0))
    return path.read_bytes()[:-2000]


def _label_mismatch(tmp_path: Path) -> bytes:
    w = c3d.Writer(point_rate=100.0)
    w.set_point_labels(["S:A", "S:B"])  # two labels for three points
    _add_frames(w, [(np.zeros((3, 5), dtype=np.float32), np.empty((0, 0)))] * 2)
    path = tmp_path / "labels.c3d"
    with open(path, "wb") as fh:
        w.write(fh)
    return path.read_bytes()


def _unit(tmp_path: Path) -> bytes:
    w = c3d.Writer(point_rate=100.0, point_units="inch")
    w.set_point_labels(["S:A"])
    _add_frames(w, [(np.zeros((1, 5), dtype=np.float32), np.empty((0, 0)))] * 2)
    path = tmp_path / "inch.c3d"
    with open(path, "wb") as fh:
        w.write(fh)
    return path.read_bytes()


def _bad_params(tmp_path: Path) -> bytes:
    raw = bytearray(_valid(tmp_path))
    raw[516:1024] = np.random.default_rng(0).integers(0, 256, 508, dtype=np.uint8).tobytes()
    return bytes(raw)


MALFORMED = {
    "truncated data": (lambda t: _valid(t)[:-1800], r"truncated: the 200 frames 1\.\.200 its header declares need 6400 bytes of data from byte 2048, the file has 4856"),
    "truncated, large": (_large_truncated, r"truncated: the 120 frames 1\.\.120 its header declares need 96000 bytes of data"),
    "truncated header": (lambda t: _valid(t)[:300], r"not a C3D file \(or truncated\): 300 bytes, shorter than the 512-byte C3D header"),
    "wrong magic": (lambda t: bytes([2, 0x51]) + _valid(t)[2:], r"not a C3D file: header byte 2 is 0x51, a C3D file has 0x50 there"),
    "csv renamed": (lambda t: b"Trajectories\n100\n,,S:A,,\nFrame,Sub Frame,X,Y,Z\n" * 20, r"header byte 2 is 0x72"),
    "garbage": (lambda t: bytes([2, 0x50]) + np.random.default_rng(1).integers(0, 256, 4094, dtype=np.uint8).tobytes(), r"processor type \d+ in the parameter section"),
    "garbage parameters": (_bad_params, r"no POINT:LABELS for the 2 points \(POINT:USED\)"),
    "header against parameters": (lambda t: _valid(t)[:2] + struct.pack("<H", 3) + _valid(t)[4:],
                                  r"malformed C3D file, the c3d library failed on the header or parameters: AssertionError: inconsistent point count! 3 header != 2 POINT:USED"),
    "label count": (_label_mismatch, r"POINT:LABELS has 2 entries for 3 points \(POINT:USED\)"),
    "unknown unit": (_unit, r"POINT:UNITS: unknown unit 'inch'; known: mm, cm, m"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_files_name_the_file_and_the_problem(tmp_path: Path, case: str) -> None:
    make, message = MALFORMED[case]
    path = tmp_path / "bad.c3d"
    path.write_bytes(make(tmp_path))
    with pytest.raises(ViconFormatError, match=message) as err:
        read_capture(path)
    assert str(err.value).startswith(f"{path}: ")
    assert err.value.path == str(path)


def test_writer_refuses_what_c3d_cannot_hold(tmp_path: Path) -> None:
    section = _markers({"S:A": np.ones((4, 3))}, 100.0)
    with pytest.raises(ValueError, match="point_units 'deg' is not a length unit"):
        write_c3d(tmp_path / "x.c3d", section, point_units="deg")
    holes = Section("Trajectories", 100.0, np.array([1, 2, 4, 5]), np.zeros(4, dtype=np.int64), section.values, section.channels, 0)
    with pytest.raises(ValueError, match="consecutive frames"):
        write_c3d(tmp_path / "x.c3d", holes)
    devices = _devices({"EMG": ("V", np.zeros(12))}, 500.0, section.frame, 3)
    with pytest.raises(ValueError, match=r"rate 500.0 Hz is not 3 sub frames x 100.0 Hz"):
        write_c3d(tmp_path / "x.c3d", section, devices)
    assert not (tmp_path / "x.c3d").exists()
