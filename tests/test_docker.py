"""The container files install what the setup installs, and run commands that exist.

No Docker engine runs on the machines of this project's CI, so the image is not built here; these
tests check the files against the setup and the code instead.
"""
from __future__ import annotations

import importlib
import re

import yaml

from harness import NODE_MODULES, REPO

DOCKERFILE = (REPO / "docker" / "Dockerfile").read_text()
COMPOSE = yaml.safe_load((REPO / "docker" / "compose.yaml").read_text())


def test_the_image_installs_exactly_the_pins_through_the_setup():
    instructions = [line for line in DOCKERFILE.splitlines() if line and not line.startswith("#")]
    runs = " ".join(line for line in instructions if line.startswith("RUN") or line.startswith("    "))
    # The one source of packages and versions: requirements.txt, installed by scripts/setup.
    assert re.search(r"^COPY requirements\.txt", DOCKERFILE, re.M)
    assert "scripts/setup" in runs
    assert "pip install" not in runs, "the image installs Python packages outside the setup"
    # The interpreter the pins were made for.
    assert re.search(r"^FROM python:3\.11", DOCKERFILE, re.M)
    assert "(Python 3.11, Linux x86_64)" in (REPO / "requirements.txt").read_text().splitlines()[0]
    # Everything the setup builds from is copied in.
    for path in ("msgs/", "fallback_msgs/", "kw_walker/", "kw_contract/", "kw_sim_node/", "kw_controller_node/",
                 "kw_mocap_node/", "ros2_ws/src/", "scripts/"):
        assert re.search(rf"^COPY {re.escape(path)}", DOCKERFILE, re.M), path


def test_compose_runs_the_nodes_with_parameters_they_declare():
    services = COMPOSE["services"]
    assert set(services) == {"sim", "emulator", "controller"}
    domains = {s.get("environment", {}).get("ROS_DOMAIN_ID") or COMPOSE["x-stack"]["environment"]["ROS_DOMAIN_ID"]
               for s in services.values()}
    assert len(domains) == 1
    for name, service in services.items():
        command = service["command"]
        module = importlib.import_module(NODE_MODULES[command[0]])
        declared = {p.name for p in module.PARAMETERS}
        assigned = [command[i + 1].split(":=")[0] for i, arg in enumerate(command) if arg == "-p"]
        assert assigned and set(assigned) <= declared, f"{name}: {set(assigned) - declared} not declared by {command[0]}"
