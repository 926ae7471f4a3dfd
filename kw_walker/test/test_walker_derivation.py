"""The compiled kernels and the regressor against the symbolic derivation, at random states."""
import numpy as np
import pytest

from kw_walker import _dop853_tableau as tab
from kw_walker import dynamics as D
from kw_walker.derivation import derive, numeric
from kw_walker.params import WalkerParams
from kw_walker.regressor import base_parameters, reduced_parameters, reduced_regressor, regressor_matrix

RNG = np.random.default_rng(7)


def _random_params():
    v = RNG.uniform(0.1, 0.6, 4)
    m = RNG.uniform(0.05, 2.0, 3)
    return WalkerParams(*v, *m, g=RNG.uniform(5, 15), slope=RNG.uniform(0.01, 0.3))


def _states(n=20):
    return RNG.uniform(-1.2, 1.2, (n, 3)), RNG.uniform(-3, 3, (n, 3))


@pytest.fixture(scope="module")
def d():
    return derive()


def test_unlocked_dynamics_match_derivation(d):
    s = d.sym
    fH, fC, fG = numeric(d.H3), numeric(d.C3), numeric(d.G3)
    for _ in range(5):
        pr = _random_params()
        p, k = pr.as_array(), D.constants(pr.as_array())
        for q, dq in zip(*_states()):
            H = np.array(fH(q, dq, p), dtype=float)
            bias = np.array(fC(q, dq, p), dtype=float).ravel() + np.array(fG(q, dq, p), dtype=float).ravel()
            np.testing.assert_allclose(D.mass_matrix(D.UNLOCKED, q, k), H, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(D.bias_unlocked(q, dq, k), bias, rtol=1e-12, atol=1e-12)
            dy = np.empty(6)
            D.rhs(D.UNLOCKED, np.r_[q, dq], k, dy)
            np.testing.assert_allclose(dy[3:], np.linalg.solve(H, -bias), rtol=1e-9, atol=1e-9)
    assert s.q[0].name == "q1"


def test_locked_dynamics_match_derivation(d):
    fH, fC, fG = numeric(d.H2), numeric(d.C2), numeric(d.G2)
    for _ in range(5):
        pr = _random_params()
        p, k = pr.as_array(), D.constants(pr.as_array())
        for q, dq in zip(*_states()):
            q[2], dq[2] = q[1], dq[1]
            H = np.array(fH(q, dq, p), dtype=float)
            bias = np.array(fC(q, dq, p), dtype=float).ravel() + np.array(fG(q, dq, p), dtype=float).ravel()
            np.testing.assert_allclose(D.mass_matrix(D.LOCKED, q, k), H, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(D.bias_locked(q, dq, k), bias, rtol=1e-12, atol=1e-12)
            dy = np.empty(6)
            D.rhs(D.LOCKED, np.r_[q, dq], k, dy)
            np.testing.assert_allclose(dy[3:5], np.linalg.solve(H, -bias), rtol=1e-9, atol=1e-9)
            assert dy[5] == dy[4]


def test_energies_match_derivation(d):
    fT, fV = numeric(d.kinetic3), numeric(d.potential3)
    pr = _random_params()
    p = pr.as_array()
    for q, dq in zip(*_states()):
        assert D.kinetic_energy(q, dq, p) == pytest.approx(float(fT(q, dq, p)), rel=1e-12)
        assert D.potential_energy(q, p, 0.3) == pytest.approx(float(fV(q, dq, p)) + pr.total_mass * pr.g * 0.3, rel=1e-12)


def test_knee_strike_matches_symbolic_momentum_balance(d):
    fQm, fQp = numeric(d.knee_Qm), numeric(d.knee_Qp)
    for _ in range(3):
        pr = _random_params()
        p = pr.as_array()
        for q, dq in zip(*_states(10)):
            y = np.r_[q, dq]
            yp = D.knee_strike(y, p)
            Qm, Qp = np.array(fQm(q, dq, p), dtype=float), np.array(fQp(q, dq, p), dtype=float)
            np.testing.assert_allclose(Qp @ yp[3:5], Qm @ dq, rtol=1e-10, atol=1e-10)
            assert yp[5] == yp[4] and np.array_equal(yp[:3], q)
            np.testing.assert_allclose(D.angular_momenta_knee(q, p), Qm, rtol=1e-12, atol=1e-12)


def test_heel_strike_matches_symbolic_momentum_balance(d):
    fQm, fQp = numeric(d.heel_Qm), numeric(d.heel_Qp)
    for _ in range(3):
        pr = _random_params()
        p = pr.as_array()
        for q, dq in zip(*_states(10)):
            q[2], dq[2] = q[1], dq[1]
            yp = D.heel_strike(np.r_[q, dq], p)
            assert tuple(yp[:3]) == (q[1], q[0], q[0]) and yp[5] == yp[4]
            Qm = np.array(fQm(q, dq, p), dtype=float)
            Qp = np.array(fQp(yp[:3], yp[3:], p), dtype=float)
            np.testing.assert_allclose(Qp @ yp[3:5], Qm @ dq[:2], rtol=1e-10, atol=1e-10)


def test_regressor_matches_derivation_and_vanishes_on_motion(d):
    fW, fa = numeric(d.regressor, extra=(d.sym.ddq,)), numeric(d.base_parameters)
    pr = _random_params()
    p, k = pr.as_array(), D.constants(pr.as_array())
    q, dq = _states(30)
    ddq = np.empty_like(q)
    for i in range(len(q)):
        out = np.empty(6)
        D.rhs(D.UNLOCKED, np.r_[q[i], dq[i]], k, out)
        ddq[i] = out[3:]
    W = regressor_matrix(q, dq, ddq)
    a = base_parameters(pr)
    np.testing.assert_allclose(a, np.array(fa(q[0], dq[0], p), dtype=float).ravel(), rtol=1e-13)
    for i in range(len(q)):
        np.testing.assert_allclose(W[i], np.array(fW(q[i], dq[i], p, ddq[i]), dtype=float), rtol=1e-12, atol=1e-12)
    scale = np.abs(W).max() * np.abs(a).max()
    assert np.abs(W @ a).max() < 1e-12 * scale
    W7, y = reduced_regressor(q, dq, ddq, pr.ms, pr.b1, pr.g)
    assert np.abs(y[:, :2]).max() == 0.0 and np.abs(y[:, 2]).max() > 0
    np.testing.assert_allclose(W7 @ reduced_parameters(pr), y, atol=1e-12 * scale)
    # Least squares on the reduced form recovers the parameters (the thesis's a_hat = a test).
    est = np.linalg.lstsq(W7.reshape(-1, 7), y.reshape(-1), rcond=None)[0]
    np.testing.assert_allclose(est, reduced_parameters(pr), rtol=1e-8)


def test_stored_tableau_is_scipys():
    sc = pytest.importorskip("scipy.integrate._ivp.dop853_coefficients")
    for name in ("A", "B", "C", "D", "E3", "E5"):
        assert np.array_equal(getattr(tab, name), getattr(sc, name)), name
