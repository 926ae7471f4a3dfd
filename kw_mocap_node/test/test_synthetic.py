"""The synthetic walk is the model library's walker: samples, events, feet and accelerations
against the library's Walker run independently and against the symbolic derivation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from kw_contract.joints import LegPair
from kw_walker import EventType, Phase, SimConfig, Walker, WalkerParams, WalkerState, derive, numeric
from kw_mocap_node.synthetic import simulate_walk, thesis_fixed_point

P = WalkerParams()


@pytest.fixture(scope="module")
def walk():
    return simulate_walk(P, duration=2.0, rate=200.0)


def test_samples_and_events_equal_one_run_of_the_library_walker(walk) -> None:
    """One advance over the whole walk, sampled on the same grid: the step-by-step run agrees."""
    y = thesis_fixed_point()
    w = Walker(P, SimConfig(rtol=1e-12, atol=1e-12), WalkerState(tuple(y[:3]), tuple(y[3:]), Phase.UNLOCKED),
               stance=LegPair.INNER)
    events = [(e.time, e.type.value) for e in w.advance(2.0) if e.type is not EventType.SCUFF]
    s = w.sample(walk.time)
    assert walk.time.size == 401 and walk.time[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(walk.q, s.q, atol=1e-9)
    np.testing.assert_allclose(walk.dq, s.dq, atol=1e-8)
    assert [k for _, k in walk.events] == [k for _, k in events] == ["knee_strike", "heel_strike"] * 3
    np.testing.assert_allclose([t for t, _ in walk.events], [t for t, _ in events], atol=1e-9)
    assert list(walk.stance) == [int(pair) for pair in s.stance]
    assert list(walk.unlocked) == [ph is Phase.UNLOCKED for ph in s.phase]
    assert not walk.fell


def test_accelerations_satisfy_the_derived_equations_of_motion(walk) -> None:
    d = derive()
    pa = P.as_array()
    eom = {True: (numeric(d.H3), numeric(d.C3), numeric(d.G3)), False: (numeric(d.H2), numeric(d.C2), numeric(d.G2))}
    worst = 0.0
    for q, dq, ddq, free in zip(walk.q, walk.dq, walk.ddq, walk.unlocked):
        fH, fC, fG = eom[bool(free)]
        n = 3 if free else 2
        if not free:
            assert q[2] == q[1] and dq[2] == dq[1] and ddq[2] == ddq[1]
        r = np.asarray(fH(q, dq, pa), float) @ ddq[:n] + np.ravel(fC(q, dq, pa)) + np.ravel(fG(q, dq, pa))
        worst = max(worst, float(np.abs(r).max()))
    assert worst < 1e-10
    # And they are the time derivatives of the sampled rates (central differences inside each phase).
    fine = simulate_walk(P, duration=0.3, rate=4000.0)
    fd = (fine.dq[2:] - fine.dq[:-2]) * 2000.0
    np.testing.assert_allclose(fd, fine.ddq[1:-1], atol=2e-4 * np.abs(fine.ddq).max())


def test_feet_lie_on_the_ramp_and_the_hip_does_not_jump(walk) -> None:
    heel_times = [t for t, k in walk.events if k == "heel_strike"]
    feet = np.unique(walk.foot, axis=0)
    assert feet.shape[0] == len(heel_times) + 1
    # Every stance foot is on the ground line through the first one, downhill (+x).
    np.testing.assert_allclose(feet[:, 1], -feet[:, 0] * math.tan(P.slope), atol=1e-12)
    xs = np.sort(feet[:, 0])
    assert xs[0] == 0.0 and np.all(np.diff(xs) > 0.2)
    # The hip is one point, moving at L |dq1| about the stance foot: from one sample to the next
    # it moves no further than that speed allows, also across a change of stance foot.
    hip = walk.hip()
    jumps = np.linalg.norm(np.diff(hip, axis=0), axis=1)
    speed = P.L * np.abs(walk.dq[:, 0])
    assert np.all(jumps <= np.maximum(speed[:-1], speed[1:]) * 0.005 * 1.01)
    np.testing.assert_allclose(hip[0], [-P.L * math.sin(walk.q[0, 0]), P.L * math.cos(walk.q[0, 0])], atol=1e-12)


def test_stop_at_knee_strike_fall_and_refused_states() -> None:
    w = simulate_walk(P, duration=1.0, rate=100.0, stop_at_knee_strike=True)
    assert [k for _, k in w.events] == ["knee_strike"]
    assert w.time[-1] <= w.events[0][0] and w.unlocked.all()
    # Too slow to reach the next step: the walker falls backwards, and nothing is sampled after it.
    y = thesis_fixed_point()
    y[3] = -0.3
    fell = simulate_walk(P, y0=y, duration=3.0, rate=100.0)
    assert fell.fell and fell.time[-1] < 3.0
    with pytest.raises(ValueError, match="hyperextended"):
        simulate_walk(P, y0=[0.18, -0.28, -0.2, -1.1, 0.0, 0.0])
    with pytest.raises(ValueError, match="y0"):
        simulate_walk(P, y0=[0.18, -0.28])
