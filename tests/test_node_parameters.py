"""Every node of the project refuses, at start-up, an override of a parameter it does not declare
(a misspelt name would otherwise be ignored silently): exit code 2, the name and the closest
declared one on stderr, nothing left in /dev/shm; a correct override still starts the node."""
from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros

# A node process starts in about a second; the VM stalls now and then.
TIMEOUT = 60.0

# Console script (= node name), what it needs to start without a wire, a misspelt override and
# the declared name it should suggest, and a correct override with the value it must then hold.
NODES = {
    "kw_sim_node": ([], "real_time_facter:=2.0", "real_time_factor", ("real_time_factor", "2.0", 2.0)),
    "kw_controller_node": (["-p", "board:=sim"], "serial_prot:=/dev/x", "serial_port", ("debounce", "0.01", 0.01)),
    "kw_board_emulator": ([], "lattency:=0.001", "latency", ("seed", "7", 7)),
    "kw_mocap_node": ([], "rate_facto:=3.0", "rate_factor", ("rate_factor", "3.0", 3.0)),
    "kw_foxglove": (["-p", "port:=0"], "exclud:=/clock", "exclude", ("refresh_period", "0.2", 0.2)),
}


def _refusal(node: str, unknown: str, hint: str | None) -> str:
    """The line a node prints on stderr when it refuses an unknown parameter."""
    return f"{node}: refused to start: unknown parameter '{unknown}'" + (f" (did you mean '{hint}'?)" if hint else "")


@pytest.mark.parametrize("node", list(NODES))
def test_a_misspelt_parameter_is_refused_at_start(node, processes):
    needs, misspelt, hint, _good = NODES[node]
    result = processes.run(node, "--ros-args", *needs, "-p", misspelt, timeout=TIMEOUT)
    assert result.returncode == 2, result.stdout[-2000:] + result.stderr[-2000:]
    assert _refusal(node, misspelt.split(":=")[0], hint) in result.stderr, result.stderr


def test_a_name_close_to_nothing_gets_no_hint_and_a_params_file_is_checked_too(processes, tmp_path):
    # For every node (/**), as a shared parameter file would give it.
    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    zzqx: 1\n    publish_rate: 500.0\n")
    result = processes.run("kw_sim_node", "--ros-args", "--params-file", str(params), timeout=TIMEOUT)
    assert result.returncode == 2, result.stderr
    assert _refusal("kw_sim_node", "zzqx", None) + "\n" in result.stderr, result.stderr
    assert "did you mean" not in result.stderr
    # For the node by name.
    params.write_text("kw_sim_node:\n  ros__parameters:\n    terrain_sed: 3\n")
    result = processes.run("kw_sim_node", "--ros-args", "--params-file", str(params), timeout=TIMEOUT)
    assert result.returncode == 2 and _refusal("kw_sim_node", "terrain_sed", "terrain_seed") in result.stderr, result.stderr


@pytest.mark.parametrize("node", list(NODES))
def test_a_correct_override_starts_the_node(node, processes, ros_client):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    needs, _misspelt, _hint, (name, text, value) = NODES[node]
    proc = processes.start(node, node, "--ros-args", *needs, "-p", f"{name}:={text}")
    client = ros_client.node.create_client(GetParameters, f"/{node}/get_parameters")
    answer = ros_client.call(client, GetParameters.Request(names=[name]), timeout=TIMEOUT)
    assert parameter_value_to_python(answer.values[0]) == value
    assert proc.running(), proc.log()
    proc.stop_and_check()
