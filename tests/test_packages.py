"""The packages and what they may import of each other: the graph drawn in docs/architecture.md.

Read from the code itself (every import of every module, by its syntax tree): the packages a
package imports are the ones the table "Imports between packages" of docs/architecture.md names,
a package uses only the public face of another (``from kw_walker import ...``, the modules of
kw_contract), and the model library stands alone (no ROS, its pip requirements what it imports).
"""
from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from harness import REPO

PACKAGES = {  # package -> the folder of its Python package
    "kw_walker": REPO / "kw_walker" / "kw_walker",
    "kw_contract": REPO / "kw_contract" / "kw_contract",
    "kw_sim_node": REPO / "kw_sim_node" / "kw_sim_node",
    "kw_controller_node": REPO / "kw_controller_node" / "kw_controller_node",
    "kw_mocap_node": REPO / "kw_mocap_node" / "kw_mocap_node",
    "kw_tools": REPO / "ros2_ws" / "src" / "kw_tools" / "kw_tools",
}
PROJECT = set(PACKAGES) | {"kw_msgs"}
# What another package may import of each: the model's public API (the package itself), every
# module of the contract, the messages, and mocap's reader options (shared by the CLIs).
PUBLIC = {"kw_walker": {"kw_walker"}, "kw_contract": {"kw_contract", "kw_contract.topics", "kw_contract.qos",
                                                      "kw_contract.codes", "kw_contract.joints",
                                                      "kw_contract.node_support", "kw_contract.startup",
                                                      "kw_contract.frames", "kw_contract.frame_msgs"},
          "kw_msgs": {"kw_msgs.msg", "kw_msgs.srv"}, "kw_mocap_node": {"kw_mocap_node.trial"}}


def imported_modules(folder: Path) -> set[str]:
    """Every absolute import in the modules under ``folder`` (``from x.y import z`` is ``x.y``)."""
    found = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module)
    return found


def drawn_graph() -> dict[str, set[str]]:
    """The table "Imports between packages" of docs/architecture.md: package -> the packages it imports."""
    text = (REPO / "docs" / "architecture.md").read_text()
    section = text.split("## Imports between packages", 1)[1].split("\n## ", 1)[0]
    graph = {}
    for row in re.findall(r"^\| `(\w+)` \|([^|]*)\|", section, re.M):
        graph[row[0]] = set(re.findall(r"`(\w+)`", row[1]))
    return graph


def test_the_import_graph_is_the_one_drawn_and_has_no_circle() -> None:
    actual = {pkg: {m.split(".")[0] for m in imported_modules(folder)} & PROJECT - {pkg}
              for pkg, folder in PACKAGES.items()}
    assert actual == drawn_graph()
    # No circle: a topological order exists.
    done: set[str] = set()
    while len(done) < len(actual):
        ready = {p for p, deps in actual.items() if p not in done and deps - {"kw_msgs"} <= done}
        assert ready, f"an import circle among {set(actual) - done}"
        done |= ready


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_uses_only_the_public_face_of_another(package: str) -> None:
    foreign = {m for m in imported_modules(PACKAGES[package]) if m.split(".")[0] in PROJECT - {package}}
    private = {m for m in foreign if m not in PUBLIC.get(m.split(".")[0], set())}
    assert not private, f"{package} imports {sorted(private)}"


def test_the_controller_installs_neither_the_simulator_nor_the_model() -> None:
    manifest = ET.parse(REPO / "kw_controller_node" / "package.xml").getroot()
    depends = {e.text for e in manifest if e.tag.endswith("depend")}
    assert not depends & {"kw_sim_node", "kw_walker"}, depends
    setup = (REPO / "kw_controller_node" / "setup.py").read_text()
    assert re.search(r"install_requires=\[\"setuptools\"\]", setup)


# Import name -> distribution name, for the model library's third-party imports.
DISTRIBUTIONS = {"numpy": "numpy", "scipy": "scipy", "sympy": "sympy", "numba": "numba", "matplotlib": "matplotlib",
                 "PIL": "pillow", "yaml": "pyyaml", "tqdm": "tqdm"}
OPTIONAL = {"distributed": "dask", "imageio_ffmpeg": "mp4"}  # extras: sweeps on a Dask cluster, MP4 animations


def test_the_model_library_needs_no_ros_and_requires_what_it_imports() -> None:
    tops = {m.split(".")[0] for m in imported_modules(PACKAGES["kw_walker"])} - {"kw_walker"}
    third_party = {t for t in tops if t not in sys.stdlib_module_names}
    assert third_party == set(DISTRIBUTIONS) | set(OPTIONAL), third_party  # nothing of ROS, nor of the project
    # setup.py run with setuptools.setup replaced: the arguments it would build with.
    query = ("import json, runpy, setuptools; captured = {}; "
             "setuptools.setup = lambda **kw: captured.update(kw); runpy.run_path('setup.py'); "
             "print(json.dumps([captured['install_requires'], captured['extras_require']]))")
    out = subprocess.run([sys.executable, "-c", query], cwd=REPO / "kw_walker", capture_output=True, text=True,
                         timeout=60, check=True)
    requires, extras = json.loads(out.stdout)
    assert set(requires) == set(DISTRIBUTIONS.values())
    # and the "test" extra that colcon test looks for to run a package's tests with pytest
    assert extras == {**{extra: [name] for name, extra in OPTIONAL.items()}, "test": ["pytest"]}


def test_the_model_library_runs_without_any_ros_module_loaded() -> None:
    """``kw_walker fixed-point`` through the public entry point, ROS's modules absent from the process."""
    probe = ("import json, sys\n"
             "from kw_walker.cli import main\n"
             "code = main(['fixed-point', '--json'])\n"
             "ros = sorted(m for m in sys.modules if m.split('.')[0] in "
             "{'rclpy', 'rosidl_parser', 'rpyutils', 'kw_msgs', 'kw_contract', 'kw_sim_node'})\n"
             "print(json.dumps({'code': code, 'ros': ros}), file=sys.stderr)\n")
    run = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, timeout=300)
    result = json.loads(run.stderr.strip().splitlines()[-1])
    assert result == {"code": 0, "ros": []}, run.stderr
    fixed = json.loads(run.stdout)
    assert fixed["period"] == pytest.approx(0.564328, abs=1e-6)


def test_the_two_leg_pair_conventions_agree() -> None:
    """kw_walker's own LegPair (it installs without kw_contract) and kw_contract's are one convention."""
    import kw_walker
    from kw_contract.joints import LegPair

    assert [(p.name, p.value) for p in kw_walker.LegPair] == [(p.name, p.value) for p in LegPair]
    assert [p.other().value for p in kw_walker.LegPair] == [p.other().value for p in LegPair]
