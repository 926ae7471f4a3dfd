"""Hybrid model: thesis reproduction, fixed point, stability, energy, impacts, events, live API."""
import dataclasses
import math

import numpy as np
import pytest

from kw_walker import core as C
from kw_walker import dynamics as D
from kw_walker.analysis import (PRINTED_FIXED_POINT, fixed_point, lsq_eigenvalues, printed_reduced,
                                step_energy_balance, walker_at_fixed_point)
from kw_walker.derivation import derive, numeric
from kw_walker.model import (POINT_NAMES, EventType, FallReason, Phase, RandomTerrain, SimConfig, StepMapper,
                             Walker, WalkerState, points, state_from_reduced)
from kw_walker.pairs import LegPair
from kw_walker.params import PRESETS

THESIS = SimConfig(integrator="thesis")
ACCURATE = SimConfig()


@pytest.fixture(scope="module")
def fp_thesis():
    return fixed_point(PRESETS["thesis"], THESIS)


@pytest.fixture(scope="module")
def fp_accurate():
    return fixed_point(PRESETS["default"], ACCURATE)


def test_thesis_reproduces_printed_fixed_point(fp_thesis):
    q1, q2, q3 = fp_thesis.state.q
    d1, d2, d3 = fp_thesis.state.dq
    assert (round(q1, 4), round(q2, 4), round(d1, 4), round(d2, 4)) == PRINTED_FIXED_POINT
    assert q3 == q2 and d3 == d2
    assert fp_thesis.x[0] == pytest.approx(0.4761, abs=1e-4)  # the interleg angle of Sec. 3.3.2


def test_thesis_stride_eigenvalues_match_printed_pair(fp_thesis):
    pair = [z for z in fp_thesis.eig_stride if abs(z.imag) > 1e-6]
    assert len(pair) == 2
    for z in pair:
        assert abs(z.real - (-0.2129)) < 0.02 and abs(abs(z.imag) - 0.3454) < 0.02
    np.testing.assert_allclose(np.sort_complex(fp_thesis.eig_stride), np.sort_complex(fp_thesis.eig_step**2), atol=1e-9)


def test_accurate_fixed_point_from_printed_and_stable(fp_accurate):
    # Newton started from the printed point (the default guess) converged.
    assert fp_accurate.residual < 1e-11
    assert np.all(np.abs(fp_accurate.eig_step) < 1) and np.all(np.abs(fp_accurate.eig_stride) < 1)
    # The printed point is not a fixed point of the accurate dynamics (q2dot moves by ~0.017).
    y = state_from_reduced(printed_reduced(0.0), PRESETS["default"].slope)
    res = StepMapper(PRESETS["default"], ACCURATE).step(y)
    assert 0.01 < abs(res.y[4] - y[4]) < 0.03
    assert fp_accurate.knee_time == pytest.approx(0.349, abs=0.002)
    assert fp_accurate.period == pytest.approx(0.564, abs=0.002)


def test_fixed_point_is_a_fixed_point_of_the_live_walker(fp_accurate):
    w = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    events = w.run_steps(2)
    heel = [e for e in events if e.type is EventType.HEEL_STRIKE]
    assert len(heel) == 2 and heel[0].pair is LegPair.INNER and heel[1].pair is LegPair.OUTER
    np.testing.assert_allclose(heel[1].q_plus + heel[1].dq_plus, fp_accurate.state.q + fp_accurate.state.dq, atol=1e-9)


def test_collision_losses_equal_potential_gain(fp_accurate):
    bal = step_energy_balance(PRESETS["default"], ACCURATE, fp_accurate.x)
    assert bal["collision_loss"] > 0.3
    assert abs(bal["imbalance"]) < 1e-10


def test_energy_constant_in_each_phase(fp_accurate):
    w = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    events = w.advance(1.2)
    times = [0.0] + [e.time for e in events] + [1.2]
    for a, b in zip(times[:-1], times[1:]):
        s = w.sample(np.linspace(a, b, 60)[1:-1])
        e = s.total
        assert (e.max() - e.min()) / abs(e).max() < 1e-9
    # The total (fixed datum) drops only at collisions, by the collision losses.
    s0, s1 = w.sample([0.0]).total[0], w.sample([1.2]).total[0]
    assert s0 - s1 == pytest.approx(sum(e.energy_lost for e in events), rel=1e-8)


def test_angular_momentum_conserved_at_impacts(fp_accurate):
    d = derive()
    p = PRESETS["default"].as_array()
    kQm, kQp = numeric(d.knee_Qm), numeric(d.knee_Qp)
    hQm, hQp = numeric(d.heel_Qm), numeric(d.heel_Qp)
    w = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    events = w.run_steps(1)
    knee = next(e for e in events if e.type is EventType.KNEE_STRIKE)
    heel = next(e for e in events if e.type is EventType.HEEL_STRIKE)
    before = np.array(kQm(knee.q_minus, knee.dq_minus, p), dtype=float) @ knee.dq_minus
    after = np.array(kQp(knee.q_plus, knee.dq_plus, p), dtype=float) @ knee.dq_plus[:2]
    np.testing.assert_allclose(after, before, rtol=1e-12)
    before = np.array(hQm(heel.q_minus, heel.dq_minus, p), dtype=float) @ heel.dq_minus[:2]
    after = np.array(hQp(heel.q_plus, heel.dq_plus, p), dtype=float) @ heel.dq_plus[:2]
    np.testing.assert_allclose(after, before, rtol=1e-12)
    assert knee.energy_lost > 0 and heel.energy_lost > 0


def test_events_located_to_1e12_s(fp_accurate):
    w = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    k = D.constants(PRESETS["default"].as_array())
    for e in w.run_steps(3):
        if e.type is EventType.KNEE_STRIKE:
            g, rate = e.q_minus[1] - e.q_minus[2], e.dq_minus[1] - e.dq_minus[2]
        elif e.type is EventType.HEEL_STRIKE:
            g, _a = D.foot_height(np.array(e.q_minus), k)
            rate = D.foot_height_rate(np.array(e.q_minus), np.array(e.dq_minus), k)
        else:
            continue
        assert abs(g / rate) < 1e-12


def test_grazing_guard_is_not_missed():
    # A segment whose q1 dips 1e-9 below -pi/2 at mid-step while both ends are above it.
    h, a, eps = 0.01, 1e-3, 1e-9
    y0 = np.zeros(6)
    F = np.zeros((C.N_POW, 6))
    y0[0] = -0.5 * math.pi + a
    F[1, 0] = -4 * (a + eps)
    y0[3] = F[1, 0] / h
    F[0, 3] = -2 * F[1, 0] / h
    k = D.constants(PRESETS["default"].as_array())
    ys = np.empty(6)
    x, _ahead = C._search_step(C.GU_FWD, y0, F, h, k, 0.0, 0.0, ys)
    assert 0.4 < x < 0.5
    C.dense_eval(y0, F, x, ys)
    assert abs(ys[0] + 0.5 * math.pi) < 1e-14
    F[1, 0] = -4 * (a - eps)  # turns back above the guard: no event
    y0[3] = F[1, 0] / h
    F[0, 3] = -2 * F[1, 0] / h
    assert C._search_step(C.GU_FWD, y0, F, h, k, 0.0, 0.0, ys)[0] == -1.0


def test_walk_without_dense_output_is_the_same_walk(fp_accurate):
    # The dense output is only interpolated, never integrated: without it every event and state is identical.
    dense = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    bare = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    assert dense.run_steps(3) == bare.run_steps(3, dense=False)
    assert dense.advance(2.5) == bare.advance(2.5, dense=False)
    assert dense.time == bare.time == 2.5
    np.testing.assert_array_equal(np.r_[dense.q, dense.dq], np.r_[bare.q, bare.dq])
    dense.sample([2.0])
    with pytest.raises(ValueError, match="dense=False"):
        bare.sample([2.0])


def test_chunked_advance_matches_one_advance_and_samples_are_dense(fp_accurate):
    one = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    ev1 = one.advance(1.5)
    many = Walker(PRESETS["default"], ACCURATE, fp_accurate.state)
    ev2 = []
    for t in np.arange(1, 151) * 0.01:
        ev2 += many.advance(float(t))
        s = many.sample([float(t)])
        np.testing.assert_allclose(s.q[0], many.q, atol=1e-12)
    assert [e.type for e in ev1] == [e.type for e in ev2]
    np.testing.assert_allclose([e.time for e in ev1], [e.time for e in ev2], atol=1e-9)
    np.testing.assert_allclose(one.q, many.q, atol=1e-8)
    assert one.time == 1.5 and one.step == 2
    assert one.stance_foot == pytest.approx(2 * fp_accurate.step_length, rel=1e-9)


def test_reset_validation():
    w = Walker(PRESETS["default"], ACCURATE, WalkerState((0.18, -0.28, -0.28), (-1.1, -0.05, -0.05)))
    with pytest.raises(ValueError, match="hyperextended"):
        w.reset(WalkerState((0.18, -0.28, -0.2), (0, 0, 0)))
    with pytest.raises(ValueError, match="hip"):
        w.reset(WalkerState((1.6, -0.28, -0.28), (0, 0, 0)))
    with pytest.raises(ValueError, match="finite"):
        w.reset(WalkerState((math.nan, 0, 0), (0, 0, 0)))
    with pytest.raises(ValueError, match="locked"):
        w.reset(WalkerState((0.1, 0.2, 0.1), (0, 0, 0), Phase.LOCKED))
    with pytest.raises(ValueError, match="dq3"):
        w.reset({"q1": 0.1, "q2": 0.1, "q3": 0.1, "dq1": 0, "dq2": 0})


def test_falls_are_reported():
    # Too slow to vault over the stance leg: falls backwards.
    w = Walker(PRESETS["default"], ACCURATE, WalkerState((0.19, -0.29, -0.29), (-0.2, 0.0, 0.0)))
    ev = w.advance(10.0)
    assert w.fallen and ev[-1].type is EventType.FALL
    assert ev[-1].reason in (FallReason.FELL_BACKWARD, FallReason.BENT_KNEE_HEEL_STRIKE, FallReason.TIMEOUT)


def test_scuff_policy_and_compass_mode(fp_accurate):
    # The equivalent compass gait always passes its foot through the ground at mid-stance.
    ignore = StepMapper(PRESETS["default"], SimConfig(model="compass")).step(fp_accurate_state(fp_accurate))
    fall = StepMapper(PRESETS["default"], SimConfig(model="compass", scuff="fall")).step(fp_accurate_state(fp_accurate))
    assert any(int(r[C.E_TYPE]) == C.EV_SCUFF for r in ignore.events)
    assert not fall.ok and fall.fall_reason is FallReason.SCUFF
    # The kneed walker clears the ground at its fixed point under either policy.
    assert StepMapper(PRESETS["default"], SimConfig(scuff="fall")).step(fp_accurate_state(fp_accurate)).ok


def fp_accurate_state(fp):
    return np.r_[fp.state.q, fp.state.dq]


def test_compass_fixed_point_zero_shank_mass():
    cp = dataclasses.replace(PRESETS["default"], ms=0.0).validated("compass")
    fp = fixed_point(cp, SimConfig(model="compass"), guess=np.array([0.45, -1.1, -0.1]))
    assert fp.residual < 1e-11
    bal = step_energy_balance(cp, SimConfig(model="compass"), fp.x)
    assert bal["knee_strike_loss"] == 0.0 and abs(bal["imbalance"]) < 1e-10


def test_rough_terrain_is_seeded():
    t = RandomTerrain(sigma=0.005, seed=3)
    np.testing.assert_array_equal(t.heights(5, 4), RandomTerrain(0.005, 3).heights(5, 4))
    np.testing.assert_array_equal(t.heights(5, 4)[1:], t.heights(6, 3))
    w = walker_at_fixed_point(PRESETS["default"], ACCURATE, terrain=RandomTerrain(sigma=0.002, seed=1))
    ev = w.run_steps(5, t_max=20.0)
    heel = [e for e in ev if e.type is EventType.HEEL_STRIKE]
    h = t.__class__(0.002, 1).heights(1, len(heel))
    s = PRESETS["default"].slope
    for e, z in zip(heel, h):
        # The foot lands on the footstep's height: vertical offset from the nominal slope line.
        r, _J = D.point_kinematics(np.array(e.q_minus), PRESETS["default"].as_array())
        fx, fy = e.stance_foot[0] + r[6, 0], e.stance_foot[1] + r[6, 1]
        assert fy + fx * math.tan(s) == pytest.approx(z, abs=1e-10)


def test_clutch_mode_walks_when_engaged_and_falls_when_released(fp_accurate):
    w = Walker(PRESETS["default"], SimConfig(knee_mode="clutch"), fp_accurate.state)
    ev = w.advance(3.0)
    assert not w.fallen and sum(e.type is EventType.HEEL_STRIKE for e in ev) >= 5
    w = Walker(PRESETS["default"], SimConfig(knee_mode="clutch"), fp_accurate.state)
    w.set_clutch(w.stance, False)
    ev = w.advance(1.0)
    assert w.fallen and ev[-1].reason is FallReason.KNEE_BUCKLED


def test_lsq_estimate_thesis(fp_thesis):
    r = lsq_eigenvalues(PRESETS["thesis"], THESIS, fp_thesis, runs=5)
    assert r.converged == 5
    np.testing.assert_allclose(np.sort_complex(r.eig_step), np.sort_complex(fp_thesis.eig_step), atol=0.05)


def test_a_walker_needs_a_state(fp_accurate):
    """No state, no walker (a Newton solve is never implicit); walker_at_fixed_point is the explicit way."""
    with pytest.raises(TypeError):
        Walker(PRESETS["default"], ACCURATE)  # type: ignore[call-arg]
    w = walker_at_fixed_point(PRESETS["default"], ACCURATE, stance=LegPair.OUTER)
    np.testing.assert_allclose(np.r_[w.q, w.dq], np.r_[fp_accurate.state.q, fp_accurate.state.dq], atol=1e-9)
    assert w.stance is LegPair.OUTER and w.time == 0.0 and w.step == 0


def test_named_points_are_the_derivation_s_positions():
    """points() against the symbolic derivation's positions, at random states."""
    d = derive()
    rows = {"stance_shank_mass": "st_s", "stance_thigh_mass": "st_t", "hip": "hip", "swing_thigh_mass": "sw_t",
            "swing_shank_mass": "sw_s", "swing_knee": "knee", "swing_foot": "foot"}
    assert set(rows) == set(POINT_NAMES)
    P = PRESETS["default"]
    q = np.random.default_rng(7).uniform(-1.0, 1.0, (5, 3))
    got = points(q, P)
    for name, symbolic in rows.items():
        f = numeric(d.positions[symbolic])
        want = np.array([np.ravel(f(qi, np.zeros(3), P.as_array())) for qi in q])
        np.testing.assert_allclose(got[name], want, atol=1e-14, err_msg=name)




# States from which the thesis integrator's bisection at a guard once halved its step below the
# resolution of t (t + h == t): the state kept moving while the time stood still, and the step
# never ended. Run in a process of its own, so that a relapse fails by its timeout, not by a hang.
_STUCK_STEPS = """
import numpy as np
from kw_walker.analysis import fixed_point
from kw_walker.model import FallReason, SimConfig, StepMapper, state_from_reduced
from kw_walker.params import PRESETS
params, config = PRESETS["default"], SimConfig(integrator="thesis")
mapper = StepMapper(params, config)
x_star = fixed_point(params, config).x
starts = [np.array([0.28188261, -0.96562341, 0.03443327])] + [x_star * s for s in (1.1, 1.2, 1.3, 1.4, 1.5)]
for x in starts:
    result = mapper.step(state_from_reduced(x, params.slope))
    print("walks" if result.ok else result.fall_reason.value)
"""


def test_thesis_integrator_ends_where_its_halving_reaches_the_resolution_of_time():
    """Each of those steps ends: at a heel strike, or in a fall with its reason."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _STUCK_STEPS], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    outcomes = out.stdout.split()
    assert len(outcomes) == 6 and FallReason.NONE.value not in outcomes
