"""The kernels compiled ahead of time against numba's JIT of the same functions, and the choice
between them (kw_walker.kernels): a missing or stale compiled module falls back to the JIT, saying so."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kw_walker import kernels
from kw_walker.model import SimConfig, StepMapper, Walker, WalkerState, state_from_reduced
from kw_walker.pairs import LegPair
from kw_walker.params import PRESETS

PACKAGE = Path(kernels.__file__).resolve().parent
GAIT = np.array([0.4772, -1.1096, -0.0571])  # near the default preset's period-one gait


# Section states: near the gait (they walk), and farther (some fall, depending on the model and the
# integrator). Not farther at random: from some of those the thesis integrator never ends (its step
# halving goes below the resolution of the time, where the state still moves and the time does not).
STATES = np.vstack([GAIT + np.random.default_rng(1).normal(0.0, 0.01, (8, 3)),
                    GAIT * [[0.7, 1.0, 1.0], [1.0, 1.0, 3.0], [1.0, 1.0, -2.0], [1.0, 1.0, 1.5]]])


def _walk(config: SimConfig, x: np.ndarray, clutch_release: bool) -> tuple:
    """Everything a walk gives from a section state: events, dense samples, final state, one step map."""
    p = PRESETS["default"]
    y = state_from_reduced(x, p.slope)
    state = WalkerState(tuple(y[:3]), tuple(y[3:]))
    w = Walker(p, config, state)
    events = w.advance(0.4)
    if clutch_release:
        w.set_clutch(LegPair.OUTER, False)  # the swing pair's clutch released: the knee frees at its cap
    events += w.advance(1.3)
    s = w.sample(np.linspace(0.41, 1.3, 25))
    step = StepMapper(p, config).step(y)
    rows = [(e.type, e.time, e.q_minus, e.dq_minus, e.q_plus, e.dq_plus, e.energy_lost, e.reason, e.stance_foot)
            for e in events]
    return rows, s.t, s.q, s.dq, s.kinetic, s.potential, w.q, w.dq, w.time, step.ok, step.y, step.events


def _assert_same(a: object, b: object) -> None:
    """Equal to the bit (NaN where NaN), recursively through tuples and lists."""
    if isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for u, v in zip(a, b):
            _assert_same(u, v)
    elif isinstance(a, np.ndarray):
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), np.max(np.abs(a - b))
    else:
        assert a == b or (a != a and b != b), (a, b)


def test_the_compiled_module_is_what_runs():
    # The setup builds it; a built module that is not loaded would leave every start 1 s slower.
    assert kernels.KIND == "aot"
    assert kernels.module_path().is_file()
    assert type(kernels.run).__name__ == "builtin_function_or_method"  # no numba dispatcher


@pytest.mark.parametrize("model", ["kneed", "compass"])
@pytest.mark.parametrize("integrator", ["accurate", "thesis"])
def test_compiled_and_jit_kernels_walk_identically(model, integrator):
    configs = [SimConfig(model=model, integrator=integrator, scuff=scuff) for scuff in ("ignore", "fall")]
    if model == "kneed":
        configs.append(SimConfig(model=model, integrator=integrator, knee_mode="clutch"))
    runs = [(c, x, c.knee_mode == "clutch" and i % 2 == 0) for c in configs for i, x in enumerate(STATES)]
    compiled = [_walk(*r) for r in runs]
    with kernels.using_jit():
        assert type(kernels.run).__name__ == "CPUDispatcher"
        jitted = [_walk(*r) for r in runs]
    assert sum(r[9] for r in compiled) >= 5 and sum(not r[9] for r in compiled) >= 1  # some walked, some fell
    for a, b in zip(compiled, jitted):
        _assert_same(a, b)


def test_compiled_and_jit_dynamics_agree_at_random_states():
    rng = np.random.default_rng(3)
    p = PRESETS["thesis"].as_array()
    ys = np.column_stack([rng.uniform(-0.6, 0.6, (200, 3)), rng.uniform(-3.0, 3.0, (200, 3))])

    def evaluate() -> list:
        k = kernels.constants(p)
        out = [k]
        for y in ys:
            a_u, a_l = np.empty(3), np.empty(3)
            kernels.accel_unlocked(y, k, a_u)
            kernels.accel_locked(y, k, a_l)
            q, dq = y[:3].copy(), y[3:].copy()
            out += [a_u, a_l, kernels.foot_height(q, k), *kernels.point_kinematics(q, p),
                    kernels.kinetic_energy(q, dq, p), kernels.potential_energy(q, p, 0.1),
                    kernels.flex_acceleration(y, k)]
        return out

    compiled = evaluate()
    with kernels.using_jit():
        jitted = evaluate()
    _assert_same(compiled, jitted)


def _python(code: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    """``python -c code`` in a fresh process, the kw_walker package of ``cwd`` first on sys.path."""
    environ = {k: v for k, v in os.environ.items() if k != "KW_WALKER_KERNELS"}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env={**environ, **env}, capture_output=True,
                          text=True, timeout=300)


SIMULATE = ("import sys; from kw_walker.cli import main; main(['simulate', '--steps', '10', '--model', '{model}', "
            "'--json']); print(sorted({{m.split('.')[0] for m in sys.modules}} & {{'numba', 'scipy'}}))")


@pytest.mark.parametrize("model", ["kneed", "compass"])
def test_simulate_imports_neither_numba_nor_scipy_and_matches_the_jit(model):
    code = SIMULATE.format(model=model)
    compiled = _python(code, PACKAGE.parent)
    jitted = _python(code, PACKAGE.parent, KW_WALKER_KERNELS="jit")
    assert compiled.returncode == 0 and jitted.returncode == 0, compiled.stderr + jitted.stderr
    assert compiled.stderr == "" and jitted.stderr == ""  # the JIT chosen by name is not announced
    out_c, mods_c = compiled.stdout.rsplit("\n", 2)[:2]
    out_j, mods_j = jitted.stdout.rsplit("\n", 2)[:2]
    assert mods_c == "[]" and mods_j == "['numba', 'scipy']"  # numba's start pulls in scipy
    summary = json.loads(out_c)
    assert summary["steps"] == 10 and not summary["fallen"]
    assert summary == json.loads(out_j)


@pytest.fixture
def package_copy(tmp_path: Path) -> Path:
    """A copy of the kw_walker package (its compiled module and numba's cache with it, times kept)."""
    shutil.copytree(PACKAGE, tmp_path / "kw_walker", copy_function=shutil.copy2)
    return tmp_path


PROBE = ("import numpy as np; from kw_walker import kernels as K; "
         "print(K.KIND, K.constants(np.arange(1.0, 10.0))[0], K.constants(np.arange(1.0, 10.0))[0])")


def test_a_stale_compiled_module_is_said_once_and_the_jit_runs(package_copy: Path):
    tableau = package_copy / "kw_walker" / "_dop853_tableau.py"
    tableau.write_text(tableau.read_text() + "# edited\n")  # a source changed since the build
    run = _python(PROBE, package_copy)
    assert run.returncode == 0, run.stderr
    stale = kernels.module_path().name
    assert run.stderr.count("kw_walker: ") == 1
    assert f"the compiled kernels ({stale}) were built from other sources than these or for another processor" \
        in run.stderr
    assert "python -m kw_walker.aot" in run.stderr
    kind, first, again = run.stdout.split()
    assert kind == "jit" and first == again == repr(float(kernels.constants(np.arange(1.0, 10.0))[0]))


def test_a_missing_compiled_module_is_said_and_the_jit_runs(package_copy: Path):
    for module in (package_copy / "kw_walker").glob(kernels.MODULE_PREFIX + "*"):
        module.unlink()
    run = _python(PROBE, package_copy)
    assert run.returncode == 0, run.stderr
    assert run.stderr.count("kw_walker: ") == 1 and "not compiled ahead of time" in run.stderr
    assert run.stdout.split()[0] == "jit"


def test_a_bad_choice_of_kernels_is_refused_by_name():
    run = _python("from kw_walker.cli import main; raise SystemExit(main(['simulate', '--steps', '1']))",
                  PACKAGE.parent, KW_WALKER_KERNELS="fast")
    assert run.returncode == 2
    assert "KW_WALKER_KERNELS='fast': expected 'aot' or 'jit'" in run.stderr and "Traceback" not in run.stderr
