"""kw_bringup's profiles against the nodes they start: every ``-p name:=value`` a profile passes
(and every parameter it sets later through a node's parameter service) is one the target node
declares in its table, with a value of the type and among the choices declared. No process is
started here: tests/test_bringup.py starts every profile."""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import pytest
import yaml

from harness import NODE_MODULES
from kw_tools.bringup import build_parser
from kw_tools.profiles import PROFILES, NodeSpec, profile_stack

TARGETS = {"mocap-replay": "trial.csv", "robot-serial": "/dev/ttyUSB0", "robot-can": "can0"}


def parameter_problems(spec: NodeSpec) -> list[str]:
    """What is wrong with the parameters ``spec`` gives its node, judged by the node's table: a name
    it does not declare, a value of another type (read as rcl reads a ``-p`` value: YAML), a value
    that is not one of its choices. Late parameters are sent as strings."""
    module = importlib.import_module(NODE_MODULES[spec.command[0]])
    table = {p.name: p for p in module.PARAMETERS}
    model = set(getattr(module, "MODEL_PARAMETERS", ()))  # declared as doubles, outside the table
    given = [(name, yaml.safe_load(value)) for name, value in spec.parameters.items()]
    given += list(spec.late_parameters.items())
    problems = []
    for name, value in given:
        if name not in table and name not in model:
            problems.append(f"{spec.name}: no parameter {name!r}")
            continue
        expected = type(table[name].default) if name in table else float
        if type(value) is not expected:
            problems.append(f"{spec.name}: {name}:={value!r} is a {type(value).__name__}, declared {expected.__name__}")
        elif name in table and table[name].choices and value not in table[name].choices:
            problems.append(f"{spec.name}: {name}:={value!r} is not one of {table[name].choices}")
    return problems


def _args(profile: str, tmp_path: Path, *options: str) -> argparse.Namespace:
    argv = [profile]
    if profile == "mocap-replay":
        (tmp_path / TARGETS[profile]).write_text("")
        (tmp_path / "map.yaml").write_text("")
        argv += [str(tmp_path / TARGETS[profile]), "--map", str(tmp_path / "map.yaml")]
    elif profile in TARGETS:
        argv.append(TARGETS[profile])
    return build_parser().parse_args(argv + list(options))


@pytest.mark.parametrize("profile", PROFILES)
def test_a_profile_passes_only_parameters_its_nodes_declare(profile, tmp_path):
    stack = profile_stack(_args(profile, tmp_path), tmp_path)
    assert stack.nodes and all(spec.command[0] in NODE_MODULES for spec in stack.nodes), stack
    assert [problem for spec in stack.nodes for problem in parameter_problems(spec)] == []
    # Every profile passes parameters: the check above judged something.
    assert any(spec.parameters for spec in stack.nodes) or profile == "sim"


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("option, port", [(["--foxglove"], 8765), (["--foxglove", "9090"], 9090)])
def test_the_live_view_starts_first_beside_any_profile_on_its_port(profile, option, port, tmp_path):
    alone = profile_stack(_args(profile, tmp_path), tmp_path)
    stack = profile_stack(_args(profile, tmp_path, *option), tmp_path)
    assert [spec.name for spec in stack.nodes] == ["kw_foxglove"] + [spec.name for spec in alone.nodes]
    assert stack.nodes[0].parameters == {"port": str(port)} and parameter_problems(stack.nodes[0]) == []


@pytest.mark.parametrize("port", ["0", "65536", "http"])
def test_a_live_view_port_out_of_range_is_refused_naming_it(port, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["sim", "--foxglove", port])
    assert f"argument --foxglove: {port!r}: expected a TCP port, 1..65535" in capsys.readouterr().err


def test_the_check_catches_a_misspelt_name_a_wrong_type_and_a_wrong_choice():
    spec = NodeSpec("kw_sim_node", ["kw_sim_node"], None,
                    {"knee_mod": "clutch", "publish_rate": "50", "knee_mode": "locked", "slope": "0.05",
                     "publish_clock": "false"})
    assert parameter_problems(spec) == [
        "kw_sim_node: no parameter 'knee_mod'",
        "kw_sim_node: publish_rate:=50 is a int, declared float",
        "kw_sim_node: knee_mode:='locked' is not one of ('passive', 'clutch')",
    ]
    late = NodeSpec("kw_mocap_node", ["kw_mocap_node"], None, late_parameters={"exit_when_done": "true"})
    assert parameter_problems(late) == ["kw_mocap_node: exit_when_done:='true' is a str, declared bool"]
