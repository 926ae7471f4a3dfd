"""A lab's own export: its markers listed, a skeleton map written for it and checked, the
derivatives taken around frames missing from the file, and every gap and hole reported."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from kw_mocap_node.info_cli import main as info_main
from kw_mocap_node.planar import (
    TEMPLATE_PLACEHOLDER,
    SkeletonMapError,
    default_skeleton_map,
    load_skeleton_map,
    project,
    skeleton_map_template,
)
from kw_mocap_node.synthetic import LAB_SUBJECT, lab_marker_name, write_lab_export, write_synthetic_csv
from kw_mocap_node.trial import load_trial
from kw_mocap_node.vicon import read_capture


def _fill_template(template: str) -> dict:
    """What a user does with the template: the lab's marker names in place of FILL_IN."""
    data = yaml.safe_load(template)
    default = default_skeleton_map()

    def lab(p):
        return [lab(q) for q in p] if isinstance(p, list) else lab_marker_name(p)

    data["plane"].update(left=lab(default.left), right=lab(default.right))
    data["links"] = {name: [{"upper": lab(d["upper"]), "lower": lab(d["lower"])} for d in defs]
                     for name, defs in default.links.items()}
    return data


def test_a_lab_export_needs_its_own_map_and_the_error_names_the_closest_markers(tmp_path):
    path = tmp_path / "lab.csv"
    write_lab_export(path)
    with pytest.raises(SkeletonMapError) as err:
        load_trial(path)
    text = str(err.value)
    assert "12 of 12 names missing" in text and str(path) in text
    # Each missing marker with the fields that use it and the lab's names that look like it.
    line = next(x for x in text.splitlines() if "'Walker:KneeOL'" in x)
    assert "links.outer_thigh[0].lower" in line and "KW2:KNEE_L_OUT" in line
    assert f"subjects: {LAB_SUBJECT}, Wand" in text and "--map-template" in text


def test_the_template_lists_the_markers_and_once_filled_projects_like_the_default_layout(tmp_path):
    lab, synthetic = tmp_path / "lab.csv", tmp_path / "synthetic.csv"
    write_lab_export(lab, gap_rate=0.0)
    write_synthetic_csv(synthetic)  # the same walk in the default layout
    template = skeleton_map_template(read_capture(lab))
    for name in ("Wand:W1", "KW2:HIP_L_OUT", "KW2:TOE_R_IN"):
        assert f"#     {name}" in template
    raw = tmp_path / "template.yaml"
    raw.write_text(template)
    with pytest.raises(SkeletonMapError, match=f"still {TEMPLATE_PLACEHOLDER}"):
        load_trial(lab, raw)
    filled = tmp_path / "map.yaml"
    filled.write_text(yaml.safe_dump(_fill_template(template)))
    q_lab = load_trial(lab, filled, cutoff=None).kin.q
    q_default = project(read_capture(synthetic), default_skeleton_map()).q
    np.testing.assert_allclose(q_lab, q_default, atol=1e-9)


def test_a_template_for_the_default_layout_needs_no_filling(tmp_path):
    path = tmp_path / "synthetic.csv"
    write_synthetic_csv(path)
    out = tmp_path / "map.yaml"
    out.write_text(skeleton_map_template(read_capture(path)))
    assert TEMPLATE_PLACEHOLDER not in out.read_text().split("vertical:", 1)[1]
    planar = project(read_capture(path), load_skeleton_map(out))
    np.testing.assert_allclose(planar.q, project(read_capture(path), default_skeleton_map()).q, atol=1e-12)


def _drop_frames(path: Path, first: int, last: int) -> None:
    """Delete the data rows of frames first..last (a hole in the frame numbers, as a lab's tool
    that cut a trial leaves it)."""
    lines = path.read_text().splitlines(keepends=True)
    keep = [x for x in lines if not (x.split(",", 1)[0].isdigit() and first <= int(x.split(",", 1)[0]) <= last)]
    path.write_text("".join(keep))


def test_derivatives_restart_after_frames_missing_from_the_file(tmp_path):
    whole, holed = tmp_path / "whole.csv", tmp_path / "holed.csv"
    write_synthetic_csv(whole, rate=200.0, duration=2.0)
    write_synthetic_csv(holed, rate=200.0, duration=2.0)
    _drop_frames(holed, 101, 110)
    full = load_trial(whole, cutoff=None)
    trial = load_trial(holed, cutoff=None)
    assert trial.kin.holes == [(101, 110)]
    assert any("10 frame numbers absent from the file, frames 101-110" in line for line in trial.report)
    assert full.kin.holes == [] and not any("absent" in line for line in full.report)
    # Every frame kept has the velocity of the whole file's frame, up to the one-sided
    # differences at the edges of the hole, and never the difference taken across it.
    rows = np.flatnonzero(~np.isin(full.kin.frame, np.arange(101, 111)))
    dq_full, dq = full.kin.dq[rows, :4], trial.kin.dq[:, :4]  # the four legs' links (no hip bar here)
    both = np.isfinite(dq_full).all(axis=1) & np.isfinite(dq).all(axis=1)
    err = np.abs(dq - dq_full)[both].max(axis=1)
    edges = np.isin(trial.kin.frame[both], [99, 100, 111, 112])
    assert err[~edges].max() < 1e-9
    assert err[edges].max() < 0.05  # second-order one-sided differences at 200 Hz
    # The difference across the hole with the frame time, as a fixed-dt reader takes it, is
    # far from the true velocity (here about 11 times the frame time passed, not one).
    i = int(np.flatnonzero(trial.kin.frame == 111)[0])
    naive = (trial.kin.q[i] - trial.kin.q[i - 1]) * 200.0
    truth = full.kin.dq[int(np.flatnonzero(full.kin.frame == 111)[0])]
    moving = np.abs(truth[:4]) > 0.3
    assert moving.any()
    assert (np.abs(naive[:4] - truth[:4])[moving] > 5 * np.abs(trial.kin.dq[i, :4] - truth[:4])[moving] + 0.1).all()


def test_kw_mocap_info_lists_writes_a_template_and_checks_a_map(tmp_path, capsys):
    lab = tmp_path / "lab.csv"
    write_lab_export(lab)
    template = tmp_path / "template.yaml"
    assert info_main([str(lab), "--map-template", str(template)]) == 0
    out = capsys.readouterr().out
    assert "Trajectories: 201 rows at 100 Hz, frames 1-201, 17 items" in out
    assert "KW2: HIP_L_IN" in out and "Wand: W1" in out and "frames missing" in out
    filled = tmp_path / "map.yaml"
    filled.write_text(yaml.safe_dump(_fill_template(template.read_text())))
    assert info_main([str(lab), "--map", str(filled)]) == 0
    assert "fits: plane rotation 0.2822 rad" in capsys.readouterr().out
    assert info_main([str(lab), "--map", str(template)]) == 2
    assert f"still {TEMPLATE_PLACEHOLDER}" in capsys.readouterr().err


def test_a_lab_export_as_c3d_replays_and_estimates_like_its_csv(tmp_path, capsys):
    from kw_mocap_node.estimate_cli import main as estimate_main
    from kw_mocap_node.vicon import write_c3d

    csv, c3d = tmp_path / "lab.csv", tmp_path / "lab.c3d"
    write_lab_export(csv)
    write_c3d(c3d, read_capture(csv))
    smap = tmp_path / "map.yaml"
    smap.write_text(yaml.safe_dump(_fill_template(skeleton_map_template(read_capture(c3d)))))
    from_csv, from_c3d = load_trial(csv, smap, cutoff=None), load_trial(c3d, smap, cutoff=None)
    assert from_c3d.report == from_csv.report  # the same gaps, item by item
    np.testing.assert_array_equal(from_c3d.kin.frame, from_csv.kin.frame)
    np.testing.assert_allclose(from_c3d.kin.q, from_csv.kin.q, atol=2e-6)  # float32 in the C3D file
    assert [e.index for e in from_c3d.kin.events] == [e.index for e in from_csv.kin.events]
    assert estimate_main(["estimate", str(c3d), "--map", str(smap)]) == 0
    out = capsys.readouterr().out
    assert "KW2:KNEE_L_IN: 11 of 201 frames missing" in out and "swing phases" in out
