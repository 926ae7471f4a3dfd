"""Rough-terrain Monte Carlo: the cap, the trend with roughness, seeds, intervals, the live walker."""
import json

import numpy as np
import pytest
from scipy import stats

from kw_walker.analysis import fixed_point
from kw_walker.cli import main
from kw_walker.model import RandomTerrain, SimConfig, StepMapper, Walker, WalkerState, state_from_reduced
from kw_walker.params import PRESETS
from kw_walker.terrain_mc import rough_terrain, steps_before_fall, trial_seed

P = PRESETS["default"]
CFG = SimConfig()


@pytest.fixture(scope="module")
def sweep():
    return rough_terrain(P, CFG, [0.0, 0.003, 0.01], trials=24, cap=40, seed=7, workers=1, chunk=10)


def test_zero_roughness_walks_to_the_cap(sweep):
    assert np.all(sweep.steps[0] == 40)
    s = sweep.stats[0]
    assert (s.mean_steps, s.ci_low, s.ci_high, s.reached_cap, s.falls) == (40.0, 40.0, 40.0, 24, 0)
    assert s.mfpt == np.inf


def test_mean_steps_decrease_with_roughness(sweep):
    means = [s.mean_steps for s in sweep.stats]
    assert means[0] > means[1] > means[2]
    assert sweep.stats[2].falls == 24 and means[2] < 10


def test_same_seed_same_result_other_seed_other_terrain(sweep):
    again = rough_terrain(P, CFG, [0.0, 0.003, 0.01], trials=24, cap=40, seed=7, workers=2, chunk=7)
    np.testing.assert_array_equal(again.steps, sweep.steps)
    other = rough_terrain(P, CFG, [0.01], trials=24, cap=40, seed=8, workers=1)
    assert not np.array_equal(other.steps[0], sweep.steps[2])


def test_confidence_interval_and_mfpt(sweep):
    for s, steps in zip(sweep.stats[1:], sweep.steps[1:]):
        assert s.ci_low <= s.mean_steps <= s.ci_high
        lo, hi = stats.t.interval(0.95, steps.size - 1, loc=steps.mean(), scale=stats.sem(steps))
        assert (s.ci_low, s.ci_high) == pytest.approx((lo, hi), rel=1e-12)
    # Without censoring the geometric-law estimate is the plain mean.
    s = sweep.stats[2]
    assert s.reached_cap == 0 and s.mfpt == pytest.approx(s.mean_steps, rel=1e-12)


def test_steps_before_fall_agrees_with_the_live_walker_on_the_same_terrain():
    fp = fixed_point(P, CFG)
    m = StepMapper(P, CFG)
    y = state_from_reduced(fp.x, P.slope)
    for j in range(4):
        terrain = RandomTerrain(0.004, trial_seed(3, j))
        w = Walker(P, CFG, WalkerState(tuple(y[:3]), tuple(y[3:])), terrain=terrain)
        w.run_steps(60, t_max=1e3)
        assert steps_before_fall(m, fp.x, terrain, 60) == (w.step if w.fallen else 60)


def test_cli_rough_terrain_json_and_png(tmp_path, capsys):
    png = tmp_path / "r.png"
    assert main(["rough-terrain", "--roughness", "0", "0.01", "--trials", "5", "--cap", "15", "--seed", "2",
                 "--workers", "1", "--no-progress", "--png", str(png), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["sigma"] for r in out["rows"]] == [0.0, 0.01]
    assert out["rows"][0]["mean_steps"] == 15.0 and out["rows"][0]["mfpt"] == "inf"
    assert out["rows"][1]["mean_steps"] == pytest.approx(np.mean(out["steps"][1]))
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["rough-terrain", "--roughness", "-0.1", "--no-progress", "--workers", "1"]) == 2
    assert "roughness" in capsys.readouterr().err


def test_ctrl_c_during_a_pooled_run_exits_130_with_the_reason_and_no_traceback(tmp_path):
    """SIGINT to the whole process group, as a terminal sends it, once the sweep is under way."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import psutil

    cmd = [sys.executable, "-m", "kw_walker.cli", "rough-terrain", "--trials", "100000", "--workers", "2",
           "--png", str(tmp_path / "rough.png")]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, cwd=tmp_path, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None and len(psutil.Process(proc.pid).children(recursive=True)) < 2:
            time.sleep(0.1)  # until its pool's workers run
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)
        _out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "kw_walker rough-terrain: interrupted before it finished; nothing saved" in err
    assert "Traceback" not in err and not (tmp_path / "rough.png").exists()
