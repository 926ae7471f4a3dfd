"""The workspace builds with colcon from the venv, and what it installs runs from the install space."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from harness import REPO

pytestmark = pytest.mark.slow

CONSOLE_SCRIPTS = {
    "kw_walker": ["kw_walker"],
    "kw_contract": [],
    "kw_sim_node": ["kw_sim_node"],
    "kw_controller_node": ["kw_controller_node", "kw_board_emulator"],
    "kw_mocap_node": ["kw_mocap_node", "kw_estimate"],
    "kw_tools": ["kw_topic", "kw_record", "kw_bringup"],
}


def test_colcon_build_of_the_workspace(tmp_path: Path, ros_env):
    venv = Path(sys.executable).parent.parent
    build = subprocess.run(
        [str(venv / "bin" / "colcon"), "build", "--base-paths", str(REPO / "ros2_ws" / "src"),
         "--build-base", "build", "--install-base", "install",
         "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}"],
        cwd=tmp_path, env=ros_env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    assert "7 packages finished" in build.stdout, build.stdout[-2000:]
    install = tmp_path / "install"
    # `ros2 run <pkg> <exe>` looks for the executable in install/<pkg>/lib/<pkg>/.
    for package, scripts in CONSOLE_SCRIPTS.items():
        assert (install / package / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()
        for script in scripts:
            assert (install / package / "lib" / package / script).is_file(), f"{package}/{script} not installed"
    # The generated interfaces, used from the install space as a sourced workspace would.
    probe = (f"export AMENT_PREFIX_PATH={venv}; source {install}/setup.bash; "
             "python -c 'import kw_msgs.msg as m; s = m.WalkerState(step_index=7); print(m.__file__, s.step_index)'")
    run = subprocess.run(["bash", "-c", probe], env=ros_env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    path, value = run.stdout.split()
    assert path.startswith(str(install / "kw_msgs")) and value == "7"
