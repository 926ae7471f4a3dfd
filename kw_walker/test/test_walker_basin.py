"""Basin of attraction slice: the thesis's criterion, policy inclusion, engines, save and resume."""
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from kw_walker.analysis import fixed_point
from kw_walker.basin import CONVERGED, FELL, WALKED, BasinResult, compute_basin, walk_outcome
from kw_walker.cli import main
from kw_walker.model import (FallReason, SimConfig, StepMapper, Walker, WalkerState, reduced_from_state,
                             state_from_reduced)
from kw_walker.params import PRESETS

P = PRESETS["default"]
CFG = SimConfig()
# A small slice around the fixed point (dq1 -1.11, dq2 -0.06) reaching far outside it.
SMALL = dict(dq1=(-1.6, -0.6), dq2=(-1.5, 3.5), n=(9, 11), max_steps=30)


@pytest.fixture(scope="module")
def fp():
    return fixed_point(P, CFG)


@pytest.fixture(scope="module")
def small(fp):
    return compute_basin(P, CFG, workers=1, chunk=7, **SMALL)


def _walk_live(x, scuff, max_steps, tol=1e-3):
    """Independent classification with the live Walker, one heel strike at a time, restarted on
    the section from the reduced state (as the criterion defines the sequence)."""
    def on_section(x):
        y = state_from_reduced(x, P.slope)
        return WalkerState(tuple(y[:3]), tuple(y[3:]))

    x = np.asarray(x, dtype=float)
    w = Walker(P, SimConfig(scuff=scuff), on_section(x))
    for n in range(max_steps):
        w.run_steps(1, t_max=w.time + 50.0)
        if w.fallen:
            return FELL, n
        xn = reduced_from_state(np.r_[w.q, w.dq])
        if np.linalg.norm(xn - x) < tol:
            return CONVERGED, n + 1
        x = xn
        w.reset(on_section(x))
    return WALKED, max_steps


def test_every_fall_policy_walker_walks_when_scuffing_is_ignored(small):
    ignore, fall = small.walks("ignore"), small.walks("fall")
    assert small.complete and fall.any()
    assert np.all(ignore[fall])  # inclusion: scuffing as a fall can only shrink the basin
    assert ignore.sum() > fall.sum()  # and here it does (thesis Fig. 3-6: a smaller region inside)


def test_fixed_point_is_inside_and_far_points_fall(fp, small):
    m = StepMapper(P, CFG)
    assert walk_outcome(m, fp.x, 50) == (CONVERGED, 1)
    i = np.argmin(np.abs(small.dq1 - fp.x[1]))
    j = np.argmin(np.abs(small.dq2 - fp.x[2]))
    assert small.walks("fall")[i, j] and small.walks("ignore")[i, j]
    # Standing still with the stance leg behind the vertical: it falls back in the first step.
    assert walk_outcome(m, np.array([fp.x[0], 0.0, 0.0]), 50) == (FELL, 0)
    res = m.step(state_from_reduced([fp.x[0], 0.0, 0.0], P.slope))
    assert res.fall_reason is FallReason.FELL_BACKWARD
    # Every corner of the small grid is far outside the basin.
    assert not small.walks("ignore")[[0, 0, -1, -1], [0, -1, 0, -1]].any()


def test_grid_matches_the_live_walker(small):
    # A row through the basin, classified independently with the live Walker.
    i = int(np.argmax(small.walks("ignore").sum(axis=1)))
    for p, pol in enumerate(small.policies):
        for j, d2 in enumerate(small.dq2):
            ref = _walk_live(np.array([small.angle, small.dq1[i], d2]), pol, small.max_steps)
            assert (int(small.outcome[p, i, j]), int(small.steps[p, i, j])) == ref


def test_max_steps_means_walks_forever(fp):
    # With a tolerance nothing meets, a walking point runs exactly max_steps and counts as walking.
    m = StepMapper(P, CFG)
    x = fp.x + np.array([0.0, 0.02, 0.05])
    assert walk_outcome(m, x, 7, tol=1e-300) == (WALKED, 7)
    out, n = walk_outcome(m, x, 50)
    assert out == CONVERGED and 1 < n < 50


def test_same_grid_with_one_and_two_workers(small):
    two = compute_basin(P, CFG, workers=2, chunk=7, **SMALL)
    np.testing.assert_array_equal(two.outcome, small.outcome)
    np.testing.assert_array_equal(two.steps, small.steps)


def test_resume_after_interruption_equals_uninterrupted_run(small, tmp_path):
    path = tmp_path / "basin.npz"
    seen = []

    def stop_after_two_batches(done):
        seen.append(done)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        compute_basin(P, CFG, workers=1, chunk=7, out=path, on_chunk=stop_after_two_batches, **SMALL)
    part = BasinResult.load(path)
    assert int(part.done.sum()) == 14 and not part.complete
    with pytest.raises(ValueError, match="max_steps"):
        compute_basin(P, CFG, workers=1, out=path, resume=True, **dict(SMALL, max_steps=20))
    with pytest.raises(ValueError, match="dq2"):
        compute_basin(P, CFG, workers=1, out=path, resume=True, **dict(SMALL, dq2=(-1.5, 3.0)))
    counts = []
    full = compute_basin(P, CFG, workers=2, chunk=7, out=path, resume=True, on_chunk=counts.append, **SMALL)
    assert counts[0] > 14 and counts[-1] == small.done.size  # only the missing points were computed
    for r in (full, BasinResult.load(path)):
        assert r.complete
        np.testing.assert_array_equal(r.outcome, small.outcome)
        np.testing.assert_array_equal(r.steps, small.steps)
        assert r.angle == small.angle and np.array_equal(r.dq2, small.dq2)


def test_cli_basin_json_and_replot(tmp_path, capsys):
    npz, png, png2 = tmp_path / "b.npz", tmp_path / "b.png", tmp_path / "again.png"
    args = ["basin", "--grid", "5", "6", "--dq1", "-1.4", "-0.8", "--dq2", "-1", "1", "--max-steps", "20",
            "--workers", "1", "--no-progress", "--out", str(npz), "--png", str(png), "--json"]
    assert main(args) == 0
    out = __import__("json").loads(capsys.readouterr().out)
    r = BasinResult.load(npz)
    assert out["points"] == 30 and out["done"] == 30
    for p, pol in enumerate(r.policies):
        assert out["policies"][pol]["fell"] == int(np.sum(r.outcome[p] == FELL))
    assert out["angle"] == pytest.approx(0.477171, abs=1e-6)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", "basin", str(npz), "--out", str(png2)]) == 0
    assert png2.stat().st_size > 10_000
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(2))
    assert main(["plot", "basin", str(bad), "--out", str(png2)]) == 2
    assert "missing field" in capsys.readouterr().err


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="max_steps"):
        compute_basin(P, CFG, max_steps=0, workers=1)
    with pytest.raises(ValueError, match="scuff"):
        compute_basin(P, CFG, policies=("slide",), workers=1, n=(2, 2))
    assert math.isfinite(compute_basin(P, CFG, workers=1, n=(2, 2), policies=("fall",)).summary()["angle"])


def test_sigint_saves_the_partial_data(tmp_path):
    """A real Ctrl-C (SIGINT to the whole process group) during a pooled run: exit 130, the data
    saved so far are consistent and the message says how to continue."""
    npz = tmp_path / "big.npz"
    cmd = [sys.executable, "-m", "kw_walker.cli", "basin", "--grid", "300", "300", "--workers", "2",
           "--no-progress", "--out", str(npz), "--png", str(tmp_path / "big.png")]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, cwd=tmp_path, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not npz.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert npz.exists(), "no partial data saved"
        os.killpg(proc.pid, signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "--resume" in err
    part = BasinResult.load(npz)
    assert 0 < part.done.sum() < part.done.size
    # The points saved as done hold the right outcomes.
    m = {pol: StepMapper(P, SimConfig(scuff=pol)) for pol in part.policies}
    idx = np.argwhere(part.done)[:: max(1, int(part.done.sum()) // 15)]
    for i, j in idx:
        for p, pol in enumerate(part.policies):
            x = np.array([part.angle, part.dq1[i], part.dq2[j]])
            assert walk_outcome(m[pol], x, part.max_steps) == (part.outcome[p, i, j], part.steps[p, i, j])
