"""The workspace builds with colcon from the venv, `colcon test` runs each package's own tests, and
what it installs runs from the install space: the first start of the sim node finds the walker's
kernels compiled by the build, and SIGINT at any moment of its start ends it with exit code 0."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest

from harness import COLCON_RUN, ColconRun, NodeProcess, start_colcon_run, wait_until

pytestmark = pytest.mark.slow

VENV = Path(sys.executable).parent.parent
CONSOLE_SCRIPTS = {
    "kw_walker": ["kw_walker"],
    "kw_contract": [],
    "kw_sim_node": ["kw_sim_node"],
    "kw_controller_node": ["kw_controller_node", "kw_board_emulator"],
    "kw_mocap_node": ["kw_mocap_node", "kw_estimate"],
    "kw_tools": ["kw_topic", "kw_node", "kw_service", "kw_param", "kw_interface", "kw_record", "kw_bringup"],
}
RESULT_LINE = re.compile(r"^build/(\w+)/pytest\.xml: (\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped$", re.M)


@pytest.fixture(scope="module")
def colcon_run(request: pytest.FixtureRequest) -> ColconRun:
    """The session's workspace run (started now if the session did not start it)."""
    if COLCON_RUN not in request.config.stash:
        start_colcon_run(request.config)
    return request.config.stash[COLCON_RUN]


@pytest.fixture(scope="module")
def workspace(colcon_run: ColconRun) -> Path:
    """The workspace built once for the session: its build/ and install/ spaces."""
    build = colcon_run.result("build")
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "7 packages finished" in build.stdout, build.stdout[-2000:]
    return colcon_run.path


@pytest.fixture
def installed_env(workspace: Path, ros_env: dict[str, str]) -> dict[str, str]:
    """The test's environment with the install space sourced (the venv stays the underlay)."""
    script = f"export AMENT_PREFIX_PATH={VENV}; source {workspace / 'install' / 'setup.bash'}; env -0"
    out = subprocess.run(["bash", "-c", script], env=ros_env, capture_output=True, check=True, timeout=60).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def test_colcon_build_of_the_workspace(workspace: Path, installed_env: dict[str, str]):
    install = workspace / "install"
    # `ros2 run <pkg> <exe>` looks for the executable in install/<pkg>/lib/<pkg>/.
    for package, scripts in CONSOLE_SCRIPTS.items():
        assert (install / package / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()
        for script in scripts:
            assert (install / package / "lib" / package / script).is_file(), f"{package}/{script} not installed"
    # The generated interfaces, used from the install space as a sourced workspace would.
    probe = "import kw_msgs.msg as m; s = m.WalkerState(step_index=7); print(m.__file__, s.step_index)"
    run = subprocess.run([sys.executable, "-c", probe], env=installed_env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    path, value = run.stdout.split()
    assert path.startswith(str(install / "kw_msgs")) and value == "7"


def test_colcon_test_runs_each_packages_tests(workspace: Path, colcon_run: ColconRun):
    test = colcon_run.result("test")
    assert test.returncode == 0, test.stdout[-3000:] + test.stderr[-3000:]
    results = colcon_run.colcon("test-result", "--all", "--test-result-base", "build")
    counts = {m[1]: tuple(map(int, m.groups()[1:])) for m in RESULT_LINE.finditer(results.stdout)}
    assert set(counts) == set(CONSOLE_SCRIPTS), results.stdout
    for package, (tests, errors, failures, _) in counts.items():
        assert tests > 0 and errors == 0 and failures == 0, f"{package}: {results.stdout}"
    assert results.returncode == 0, results.stdout


def _kernel_cache(install: Path) -> dict[str, float]:
    """numba's cache files of the installed kw_walker, with their modification times."""
    folder = next((install / "kw_walker" / "lib").glob("python3*/site-packages/kw_walker/__pycache__"))
    return {p.name: p.stat().st_mtime for p in folder.iterdir() if p.suffix in (".nbi", ".nbc")}


def _start_sim_node(install: Path, env: dict[str, str], log_dir: Path, name: str) -> NodeProcess:
    """The sim node started from the install space, as `ros2 run kw_sim_node kw_sim_node` would."""
    script = install / "kw_sim_node" / "lib" / "kw_sim_node" / "kw_sim_node"
    return NodeProcess(name, [sys.executable, str(script)], env, log_dir / f"{name}.log").start()


def test_first_start_from_the_install_space_compiles_nothing(workspace: Path, installed_env: dict[str, str],
                                                             shm_guard: None, tmp_path: Path):
    install = workspace / "install"
    cache = _kernel_cache(install)
    assert len(cache) > 20, "kw_walker's install step left no compiled kernels"
    started = time.monotonic()
    node = _start_sim_node(install, installed_env, tmp_path, "sim_node")
    try:
        wait_until(lambda: "walking" in node.log() or not node.running(), 30.0, "the sim node to walk")
        took = time.monotonic() - started
    finally:
        node.stop_and_check()
    assert "walking" in node.log(), node.log()
    assert "JIT" not in node.log()  # the compiled kernels were copied in and are current
    # Deterministic: no kernel was compiled (numba rewrites an index when it compiles); the time
    # is 1.2 s here against 13-18 s with an empty cache, so the bound has a margin for load.
    assert _kernel_cache(install) == cache
    assert took < 3.0, f"first start took {took:.1f} s:\n{node.log()}"


@pytest.fixture
def empty_kernel_cache(workspace: Path) -> Iterator[None]:
    """The installed kw_walker's compiled kernels (the module compiled ahead of time and numba's
    cache) moved aside for a test (a source edited since the build, say), then put back."""
    folder = next((workspace / "install" / "kw_walker" / "lib").glob("python3*/site-packages/kw_walker/__pycache__"))
    aside = folder.with_name("__pycache__.aside")
    modules = sorted(folder.parent.glob("_kernels_aot_*"))
    folder.rename(aside)
    for module in modules:
        module.rename(aside / module.name)
    try:
        yield
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        for module in modules:
            (aside / module.name).rename(module)
        aside.rename(folder)


def _interrupt_during_start(install: Path, env: dict[str, str], log_dir: Path, name: str, delay: float) -> None:
    """Start the sim node, send SIGINT after ``delay`` s, and check exit code 0 and no traceback."""
    node = _start_sim_node(install, env, log_dir, name)
    try:
        time.sleep(delay)
        assert node.running(), f"{name} ended before SIGINT:\n{node.log()}"
        up = "walking" in node.log()
    finally:
        code = node.stop(timeout=15.0)  # a failed check leaves no node walking behind it
    assert not up, f"{name} was up before SIGINT; the delay {delay} s is too long"
    assert code == 0 and "Traceback" not in node.log() and "Error" not in node.log(), \
        f"{name}: exit code {code} after SIGINT {delay} s into its start:\n{node.log()}"


@pytest.mark.parametrize("kernels, delay", [("compiled", 0.3), ("jit", 0.7)])
def test_sigint_while_the_node_starts_ends_it_with_code_0(workspace: Path, installed_env: dict[str, str],
                                                          shm_guard: None, tmp_path: Path, kernels: str, delay: float):
    # With the kernels compiled ahead of time the node walks 0.4-0.8 s after its start: 0.3 s falls
    # in the imports. With numba's JIT (its cache warm, as the install leaves it: what a user
    # without the compiled module gets) the start takes about 1.2 s, and 0.7 s falls near the
    # node's making. The first 0.1-0.2 s (the interpreter, the ROS wheels' re-exec, the console
    # script's entry-point lookup) come before any code of the project, where Python's own handler
    # still prints.
    env = installed_env if kernels == "compiled" else dict(installed_env, KW_WALKER_KERNELS="jit")
    _interrupt_during_start(workspace / "install", env, tmp_path, "sim_node", delay)


def test_sigint_while_the_kernels_compile_ends_the_node_with_code_0(workspace: Path, installed_env: dict[str, str],
                                                                    empty_kernel_cache: None, shm_guard: None,
                                                                    tmp_path: Path):
    _interrupt_during_start(workspace / "install", installed_env, tmp_path, "sim_node", 3.0)
