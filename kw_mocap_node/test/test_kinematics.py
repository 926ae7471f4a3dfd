"""Derivatives, resampling and phase detection against analytic signals and a simulated walk."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kw_contract.joints import LegPair
from kw_mocap_node.kinematics import (
    DEFAULT_SLOPE,
    HEEL_STRIKE,
    KNEE_STRIKE,
    differentiate,
    lowpass,
    resample,
    stance_foot_places,
)
from kw_mocap_node.synthetic import simulate_walk, write_synthetic_csv
from kw_mocap_node.trial import load_trial


def test_central_differences_match_analytic_derivatives() -> None:
    rate, w = 200.0, 2 * np.pi * 1.5
    t = np.arange(0, 2, 1 / rate)
    q = np.sin(w * t)
    dq, ddq = differentiate(q, rate, cutoff=None)
    h = 1 / rate
    # Central-difference truncation: dq error <= w^3 h^2 / 6, ddq error <= w^4 h^2 / 12 (interior).
    assert np.abs(dq[1:-1] - w * np.cos(w * t[1:-1])).max() <= w**3 * h**2 / 6 * 1.01
    assert np.abs(ddq[1:-1] + w**2 * np.sin(w * t[1:-1])).max() <= w**4 * h**2 / 12 * 1.01
    # Ends: second-order one-sided, still O(h^2).
    assert abs(dq[0] - w) < 5 * w**3 * h**2


def test_filter_is_zero_phase_and_removes_noise() -> None:
    rate = 120.0
    t = np.arange(0, 5, 1 / rate)
    clean = np.sin(2 * np.pi * 1.0 * t)
    noisy = clean + np.random.default_rng(0).normal(0, 0.01, t.size)
    y = lowpass(noisy, rate, 10.0)
    mid = slice(60, -60)
    # No lag: the residual is not the derivative-shaped error a delay would leave.
    assert np.abs(y[mid] - clean[mid]).max() < 0.02
    assert np.std(y[mid] - clean[mid]) < 0.5 * np.std(noisy[mid] - clean[mid])
    lag = np.argmax(np.correlate(y[mid], clean[mid], "full")) - (clean[mid].size - 1)
    assert lag == 0
    with pytest.raises(ValueError, match="cutoff 70"):
        lowpass(noisy, rate, 70.0)


def test_breaks_and_gaps_split_the_derivatives() -> None:
    rate = 100.0
    t = np.arange(0, 1, 1 / rate)
    q = np.where(t < 0.5, t, 1.0 - t)  # a kink: velocity jumps from +1 to -1 at frame 50
    dq, _ = differentiate(q, rate, cutoff=None, breaks=[50])
    np.testing.assert_allclose(dq[:50], 1.0, atol=1e-9)
    np.testing.assert_allclose(dq[50:], -1.0, atol=1e-9)
    q2 = q.copy()
    q2[20:22] = np.nan
    dq2, _ = differentiate(q2, rate, cutoff=None, breaks=[50])
    assert np.isnan(dq2[20:22]).all() and np.isfinite(dq2[22:50]).all()


def test_resample_linear_and_nan_outside() -> None:
    t = np.array([0.0, 1.0, 2.0])
    v = np.array([[0.0, 10.0], [1.0, 20.0], [np.nan, 30.0]])
    out = resample(t, v, np.array([-0.5, 0.25, 1.0, 1.5, 2.5]))
    np.testing.assert_allclose(out[1], [0.25, 12.5])
    np.testing.assert_allclose(out[2], [1.0, 20.0])
    assert np.isnan(out[3, 0]) and out[3, 1] == 25.0
    assert np.isnan(out[0]).all() and np.isnan(out[4]).all()


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    path = tmp_path_factory.mktemp("kin") / "walk.csv"
    walk = write_synthetic_csv(path, rate=200.0, duration=2.0)
    return path, walk


def test_events_and_model_angles_match_the_simulation(trial: tuple[Path, object]) -> None:
    path, walk = trial
    kin = load_trial(str(path), cutoff=None).kin
    assert kin.plane_rotation == pytest.approx(0.2822, abs=1e-8)
    sim_events = [(t, k) for t, k in walk.events]
    assert [e.kind for e in kin.events] == [KNEE_STRIKE if k == "knee_strike" else HEEL_STRIKE for _, k in sim_events]
    for ev, (ts, _) in zip(kin.events, sim_events):
        # The knee strike is seen when the flexion falls below lock_tol, slightly before the
        # collision; the heel strike is interpolated at the crossing.
        assert abs(ev.time - ts) < 2.5 / kin.rate
        assert kin.time[ev.index - 1] < ts + 1e-9 or ev.kind == KNEE_STRIKE
    assert kin.segments[0].stance is LegPair.INNER
    assert kin.segments[2].stance is LegPair.OUTER
    # Model angles of the swing phases equal the simulated ones (CSV resolution 1e-9 m).
    for seg in kin.swing_segments():
        sl = slice(seg.start, seg.stop)
        np.testing.assert_allclose(kin.model_q[sl], walk.q[sl], atol=1e-7)
        assert (kin.stance[sl] == walk.stance[sl]).all()
        # Unfiltered central differences inside the phase: O(h^2) of the true rates.
        inner = slice(seg.start + 2, seg.stop - 2)
        np.testing.assert_allclose(kin.model_dq[inner], walk.dq[inner], atol=5e-3)
        np.testing.assert_allclose(kin.model_ddq[inner], walk.ddq[inner], atol=0.2)


def test_simulated_walk_step_times_match_the_documented_figures() -> None:
    walk = simulate_walk(duration=0.6, rate=100.0)
    (tk, k1), (th, k2) = walk.events[:2]
    assert (k1, k2) == ("knee_strike", "heel_strike")
    assert tk == pytest.approx(0.349, abs=2e-3) and th == pytest.approx(0.564, abs=3e-3)


@pytest.mark.parametrize("slope", [0.0, 0.03, 0.06])
def test_the_slope_moves_each_heel_strike_to_its_own_crossing(trial: tuple[Path, object], slope: float) -> None:
    """A heel strike is where q_inner_thigh + q_outer_thigh + 2 slope crosses zero going down
    (the thesis's condition, in the plane's angles): given another slope, the trial's heel strikes
    move to that slope's crossings, computed here by linear interpolation of the file's angles."""
    from kw_mocap_node.planar import LINK_INDEX

    path, _walk = trial
    true = [e.time for e in load_trial(str(path), cutoff=None).kin.events if e.kind == HEEL_STRIKE]
    kin = load_trial(str(path), cutoff=None, slope=slope).kin
    found = [e.time for e in kin.events if e.kind == HEEL_STRIKE]
    s = kin.q[:, LINK_INDEX["inner_thigh"]] + kin.q[:, LINK_INDEX["outer_thigh"]] + 2.0 * slope
    down = np.flatnonzero((s[:-1] > 0) & (s[1:] <= 0))
    crossings = kin.time[down] + s[down] / (s[down] - s[down + 1]) * (kin.time[down + 1] - kin.time[down])
    assert found, "no heel strike found"
    # Each heel strike found is one of the crossings (the others fall where the swing leg is behind).
    for t in found:
        assert np.min(np.abs(crossings - t)) < 1e-9, (t, crossings)
    # ... and moved from the true slope's by more than the frame interval, the way the slope says:
    # the sum falls through the swing, so a steeper slope is crossed later.
    shift = np.array(found[: len(true)]) - np.array(true[: len(found)])
    assert np.all(np.abs(shift) > 1.0 / kin.rate), shift
    assert np.all(np.sign(shift) == (1.0 if slope > DEFAULT_SLOPE else -1.0)), shift


def test_the_stance_foot_moves_by_each_measured_step(trial: tuple[Path, object]) -> None:
    """The feet placed from the angles alone land where the simulation put them (its stance foot
    per frame, ``walk.foot``, down the slope), within a millimetre per step (0.2 to 0.6 mm
    measured): the step extrapolated to the strike over the last 5 ms frame before it."""
    from kw_contract.frames import Geometry
    from kw_walker import down_slope

    path, walk = trial
    kin = load_trial(str(path), cutoff=None).kin
    steps, places = stance_foot_places(kin, Geometry.of(walk.params))
    heels = [e.index for e in kin.events if e.kind == HEEL_STRIKE]
    assert len(heels) == 3 and list(np.flatnonzero(np.diff(steps)) + 1) == heels and steps[-1] == 3
    expected = np.array([down_slope(foot, walk.params.slope) for foot in walk.foot])
    same = kin.stance == walk.stance  # the frame just at a strike may be taken either side
    assert same.sum() >= len(kin) - 3
    error = np.abs(places[same] - expected[same])
    assert (error <= 1e-3 * steps[same] + 1e-9).all(), error.max()
    assert expected[-1] > 1.0  # three steps of about 0.47 m
