"""Estimation round trips: simulate, (write a Vicon CSV, read, project, differentiate), estimate."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kw_walker import WalkerParams, base_parameters, regressor_matrix
from kw_mocap_node import estimate_cli
from kw_mocap_node.estimation import (
    compare_swing,
    estimate_bounded,
    estimate_llse,
    relative_error,
    swing_samples,
)
from kw_mocap_node.trial import load_trial
from kw_mocap_node.synthetic import simulate_walk, write_synthetic_csv

P = WalkerParams()


@pytest.fixture(scope="module")
def walk():
    return simulate_walk(P, duration=2.0, rate=200.0)


def _exact_samples(w) -> list:
    u = w.unlocked
    return [(w.q[u], w.dq[u], w.ddq[u])]


def test_exact_derivatives_recover_the_base_parameters(walk) -> None:
    est = estimate_llse(_exact_samples(walk), ms=P.ms, b1=P.b1, g=P.g)
    assert relative_error(est.a, base_parameters(P)) < 1e-9
    assert est.residual < 1e-20
    assert est.unidentified == ()
    assert est.singular_values.shape == (7,) and np.all(np.diff(est.singular_values) <= 0)
    assert est.condition_number == pytest.approx(est.singular_values[0] / est.singular_values[-1])


def test_fixed_pair_sets_only_the_scale(walk) -> None:
    """Doubling ms scales every estimated entry by two (the thesis's scale argument)."""
    a = estimate_llse(_exact_samples(walk), ms=P.ms, b1=P.b1, g=P.g).a
    a2 = estimate_llse(_exact_samples(walk), ms=2 * P.ms, b1=P.b1, g=P.g).a
    np.testing.assert_allclose(a2, 2 * a, rtol=1e-9)


def test_bounded_estimate_recovers_physical_parameters_from_far_away(walk) -> None:
    start = WalkerParams(a1=0.2, b1=P.b1, a2=0.3, b2=0.2, mH=2.0, mt=0.1, ms=P.ms)
    est = estimate_bounded(_exact_samples(walk), ms=P.ms, b1=P.b1, g=P.g, initial=start)
    np.testing.assert_allclose(est.parameters, [P.a1, P.a2, P.b2, P.mH, P.mt], rtol=1e-6)
    assert est.physical["ms"] == P.ms


def test_pipeline_from_noise_free_csv_within_one_percent(tmp_path: Path) -> None:
    """100 Hz, no filter, 20 ms trimmed at each collision: well within 1 %."""
    path = tmp_path / "walk.csv"
    write_synthetic_csv(path, rate=100.0, duration=3.0)
    kin = load_trial(str(path), cutoff=None).kin
    est = estimate_llse(swing_samples(kin, margin=0.02), ms=P.ms, b1=P.b1, g=P.g)
    err = relative_error(est.a, base_parameters(P))
    assert err < 0.01
    # The thesis's 10 Hz filter at 100 Hz smears the short swing phases: far worse.
    kin10 = load_trial(str(path), cutoff=10.0).kin
    err10 = relative_error(estimate_llse(swing_samples(kin10, margin=0.02), ms=P.ms, b1=P.b1, g=P.g).a, base_parameters(P))
    assert err10 > 10 * err


def test_error_grows_with_noise_and_bounded_stays_physical(tmp_path: Path) -> None:
    errs = []
    for noise in (0.0, 1e-5, 1e-4):
        path = tmp_path / f"n{noise}.csv"
        write_synthetic_csv(path, rate=200.0, duration=3.0, noise=noise, seed=1)
        kin = load_trial(str(path), cutoff=40.0).kin
        s = swing_samples(kin, margin=0.05)
        errs.append(relative_error(estimate_llse(s, ms=P.ms, b1=P.b1, g=P.g).a, base_parameters(P)))
        b = estimate_bounded(s, ms=P.ms, b1=P.b1, g=P.g)
        assert (b.parameters > 0).all()
    assert errs[0] < errs[1] < errs[2]


def test_swing_comparison_and_plot(tmp_path: Path) -> None:
    path = tmp_path / "walk.csv"
    write_synthetic_csv(path, rate=200.0, duration=1.0)
    kin = load_trial(str(path), cutoff=None).kin
    cmp = compare_swing(kin, 0, P)
    assert (cmp.rms < 1e-3).all()
    assert cmp.simulated_duration == pytest.approx(cmp.measured_duration, abs=2.5 / kin.rate)
    png = tmp_path / "cmp.png"
    cmp.plot(str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(IndexError, match="swing phases"):
        compare_swing(kin, 9)


def test_cli_synth_estimate_and_bad_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.csv"
    assert estimate_cli.main(["synth", str(out), "--rate", "100", "--duration", "1.5"]) == 0
    png = tmp_path / "c.png"
    rc = estimate_cli.main(["estimate", str(out), "--cutoff", "0", "--ms", str(P.ms), "--b1", str(P.b1),
                            "--method", "bounded", "--compare", str(png)])
    text = capsys.readouterr().out
    assert rc == 0 and "method bounded" in text and png.exists()
    assert estimate_cli.main(["estimate", str(out), "--method", "weak", "--ms", str(P.ms), "--b1", str(P.b1)]) == 0
    assert "method weak" in capsys.readouterr().out
    bad = tmp_path / "bad.csv"
    bad.write_text("Trajectories\n100\n,,S:A,,\nFrame,Sub Frame,X,Y,Z\n,,mm,mm,mm\n1,0,1,2,oops\n")
    assert estimate_cli.main(["estimate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "line 6, column 5" in err and "oops" in err
    assert estimate_cli.main(["estimate", str(out), "--phases", "7"]) == 2


def test_weak_form_is_the_integrated_regressor(walk) -> None:
    """The weak-form rows equal the regressor integrated against the test function (by parts),
    vanish on the true parameter vector, and converge as O(h^4) with the rate."""
    from kw_mocap_node.estimation import weak_form_rows

    fine = simulate_walk(P, duration=0.3, rate=2000.0)
    assert fine.unlocked.all()
    rows = weak_form_rows(fine.q, 2000.0, width=0.2, stride=0.05)
    # Reference: integral of phi(t) W(q, dq, ddq) dt with the simulation's exact derivatives.
    m = int(round(0.2 * 2000.0)) + 1
    phi = np.sin(np.pi * np.linspace(0, 1, m)) ** 4
    W = regressor_matrix(fine.q, fine.dq, fine.ddq)
    ref = np.array([np.tensordot(phi, W[a:a + m], 1) / 2000.0 for a in range(0, fine.q.shape[0] - m + 1, 100)])
    # dq by fourth-order central differences.
    np.testing.assert_allclose(rows, ref, atol=3e-5 * np.abs(ref).max())
    a = base_parameters(P)
    err = {}
    for rate in (100.0, 200.0):
        w = simulate_walk(P, duration=0.3, rate=rate)
        err[rate] = np.abs(weak_form_rows(w.q, rate, width=0.2) @ a).max()
    assert err[100.0] / err[200.0] > 10  # O(h^4): 16
    assert weak_form_rows(fine.q[:10], 2000.0, width=0.2).shape == (0, 3, 9)


def test_weak_estimate_grows_smoothly_with_noise_where_llse_collapses(tmp_path: Path) -> None:
    """200 Hz CSV pipeline: the weak-form fit stays within a few per cent up to 0.1 mm of marker
    noise and degrades gradually to 1 mm; the thesis's LLSE is already off by more than half at 0.1 mm."""
    from kw_mocap_node.estimation import estimate_weak

    truth = base_parameters(P)
    errs, llse = [], []
    for noise in (0.0, 1e-4, 5e-4, 1e-3):
        path = tmp_path / f"n{noise}.csv"
        write_synthetic_csv(path, rate=200.0, duration=3.0, noise=noise, seed=2)
        kin = load_trial(str(path), cutoff=None).kin
        s = swing_samples(kin, margin=0.02)
        est = estimate_weak(s, kin.rate, ms=P.ms, b1=P.b1, g=P.g)
        assert est.method == "weak" and (est.parameters > 0).all()
        errs.append(relative_error(est.a, truth))
        llse.append(relative_error(estimate_llse(s, ms=P.ms, b1=P.b1, g=P.g).a, truth))
    assert errs[0] < 0.005 and errs[1] < 0.02
    assert errs[1] < errs[2] < errs[3] < 0.6
    assert llse[1] > 0.5
    with pytest.raises(ValueError, match="window"):
        estimate_weak([(kin.model_q[:5], None, None)], kin.rate)


def test_weak_split_of_the_derivation_agrees_with_the_library_regressor() -> None:
    """W(q, dq, ddq) = d/dt P(q, dq) + R(q, dq): the symbolic split against the library's W,
    d/dt P taken numerically along (dq, ddq) at random states."""
    from kw_mocap_node.estimation import _weak_functions

    fP, fR = _weak_functions()
    rng = np.random.default_rng(3)
    q, dq, ddq = rng.uniform(-0.6, 0.6, (20, 3)), rng.uniform(-2, 2, (20, 3)), rng.uniform(-10, 10, (20, 3))
    h = 1e-6
    dP = (fP(q + h * dq, dq + h * ddq) - fP(q - h * dq, dq - h * ddq)) / (2 * h)
    W = regressor_matrix(q, dq, ddq)
    np.testing.assert_allclose(dP + fR(q, dq), W, atol=1e-7 * np.abs(W).max())
    # P is the momentum part, linear in the rates and free of gravity: W(q, 0, dq) without the sin q columns.
    grav = [3, 6, 8]
    Wm = regressor_matrix(q, np.zeros_like(dq), dq)
    Wm[:, :, grav] = 0.0
    np.testing.assert_allclose(fP(q, dq), Wm, atol=1e-12)


def test_estimate_dispatches_by_name_and_names_the_library_parameters(walk) -> None:
    from kw_walker import PARAMETER_NAMES
    from kw_mocap_node.estimation import METHODS, estimate

    s = _exact_samples(walk)
    est = estimate("llse", s, 200.0, ms=P.ms, b1=P.b1, g=P.g)
    assert est.names == PARAMETER_NAMES[:7] and est.method == "llse"
    np.testing.assert_allclose(est.a, estimate_llse(s, ms=P.ms, b1=P.b1, g=P.g).a, rtol=0, atol=0)
    assert estimate("bounded", s, 200.0, ms=P.ms, b1=P.b1, g=P.g).names == ("a1", "a2", "b2", "mH", "mt")
    assert METHODS == ("llse", "bounded", "weak")
    with pytest.raises(ValueError, match="expected one of llse, bounded, weak, got 'lsq'"):
        estimate("lsq", s, 200.0)


def test_swing_comparison_starts_a_seemingly_hyperextended_knee_straight(tmp_path: Path) -> None:
    path = tmp_path / "walk.csv"
    write_synthetic_csv(path, rate=200.0, duration=1.0)
    kin = load_trial(str(path), cutoff=None).kin
    start = kin.swing_segments()[0].start
    kin.model_q[start, 2] = kin.model_q[start, 1] + 1e-5  # as marker noise may show it
    cmp = compare_swing(kin, 0, P)
    assert (cmp.rms < 1e-3).all()
    assert cmp.simulated[0, 2] == kin.model_q[start, 1]
