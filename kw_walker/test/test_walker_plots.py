"""Figures 3-3 and 3-4: the limit cycle closes with its collision jumps; the energy bookkeeping holds."""
import json

import numpy as np
import pytest

from kw_walker.analysis import fixed_point
from kw_walker.cli import main
from kw_walker.model import SimConfig
from kw_walker.params import PRESETS
from kw_walker.plots import energy_trace, limit_cycle

P = PRESETS["default"]
CFG = SimConfig()


@pytest.fixture(scope="module")
def fp():
    return fixed_point(P, CFG)


def test_limit_cycle_closes_after_a_stride_with_four_jumps(fp):
    c = limit_cycle(P, CFG)
    # One stride = two steps of the fixed point's period; the curve ends where it starts.
    assert c.t[-1] == pytest.approx(2 * fp.period, abs=1e-9)
    assert c.angle[0] == pytest.approx(fp.state.q[1], abs=1e-12)  # the thigh swings first: q2
    assert c.rate[0] == pytest.approx(fp.state.dq[1], abs=1e-12)
    assert (c.angle[-1], c.rate[-1]) == pytest.approx((c.angle[0], c.rate[0]), abs=1e-8)
    assert [j[0] for j in c.jumps] == ["knee_strike", "heel_strike"] * 2
    # At the heel strike the swing thigh becomes the stance leg: angle kept, rate jumps to dq1*.
    _k, t, a, r0, r1 = c.jumps[1]
    assert t == pytest.approx(fp.period, abs=1e-9)
    assert a == pytest.approx(fp.state.q[0], abs=1e-9) and r1 == pytest.approx(fp.state.dq[0], abs=1e-9)
    # Every jump is vertical in the figure (same angle, different rate), as in Fig. 3-3.
    for _k, t, a, r0, r1 in c.jumps:
        i = np.flatnonzero(c.t == t)
        assert len(i) == 2 and np.ptp(c.angle[i]) == 0.0 and abs(r1 - r0) > 1e-3


def test_energy_constant_between_collisions_and_drops_by_the_losses():
    tr = energy_trace(P, CFG, duration=2.0, rate_hz=500.0)
    times = [0.0] + [t for _k, t, _l in tr.collisions] + [tr.t[-1]]
    for a, b in zip(times[:-1], times[1:]):
        inside = (tr.t > a + 1e-9) & (tr.t < b - 1e-9)
        if inside.sum() > 1:
            assert np.ptp(tr.total[inside]) < 1e-9 * tr.total[0]
    losses = sum(l for _k, _t, l in tr.collisions)
    assert tr.total[0] - tr.total[-1] == pytest.approx(losses, rel=1e-9)


def test_energy_relative_to_the_stance_foot_returns_each_step(fp):
    # As in the thesis's figure: the potential energy steps up at each foot transfer and the
    # total is periodic with the gait (losses = potential energy released, per step).
    tr = energy_trace(P, CFG, duration=3 * fp.period + 0.01, rate_hz=1000.0, datum="stance")
    heel = [t for k, t, _l in tr.collisions if k == "heel_strike"]
    after = [tr.total[np.searchsorted(tr.t, t + 2e-3)] for t in heel]
    first = tr.total[np.searchsorted(tr.t, 2e-3)]
    assert after == pytest.approx([first] * len(after), abs=1e-9)


def test_cli_plots(tmp_path, capsys):
    lc, en = tmp_path / "lc.png", tmp_path / "en.png"
    assert main(["plot", "limit-cycle", "--out", str(lc), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["jumps"]) == 4 and out["pair"] == "outer"
    assert main(["plot", "energy", "--duration", "1", "--out", str(en), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["total_start"] - out["total_end"] == pytest.approx(out["collision_losses"], rel=1e-9)
    for f in (lc, en):
        assert f.read_bytes()[:4] == b"\x89PNG" and f.stat().st_size > 10_000
    assert main(["plot", "energy", "--preset", "thesis", "--integrator", "thesis", "--duration", "0.7",
                 "--out", str(en)]) == 0
    assert main(["plot", "limit-cycle", "extra.npz"]) == 2
    assert "no file argument" in capsys.readouterr().err
