"""kw_bringup's profiles as data: which nodes each starts, with which parameters, in which order,
what shows each is up, and the serial lines (pty pairs) a profile needs made before its nodes.

Nothing here starts a process or touches ROS: :func:`profile_stack` only describes the stack, so
that a test can check every profile's parameters against the nodes' own parameter tables.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

from kw_contract import topics

PROFILES = ("sim", "hil-serial", "hil-can", "mocap-replay", "robot-serial", "robot-can")
# Profiles that need their target on the command line (a capture file, a port, a CAN channel).
TARGETED_PROFILES = ("mocap-replay", "robot-serial", "robot-can")
# Profiles in which the walker is simulated: their summary has the step period against the model's.
WALKING_PROFILES = ("sim", "hil-serial", "hil-can")
# Profiles whose controller bringup arms once the board link is up (the robot profiles start
# disarmed unless --arm is given: arming is the user's call).
ARMED_PROFILES = ("hil-serial", "hil-can")


class BringupError(RuntimeError):
    """The stack could not be brought up or kept up; the message names the node and its log."""


@dataclass
class NodeSpec:
    """One process of a profile: its name (and log), command, and a topic that shows it is up."""

    name: str
    command: list[str]
    ready_topic: Optional[str]
    parameters: dict[str, str] = field(default_factory=dict)
    # Parameters set through the node's parameter service once it is up and its topics have
    # subscribers (the recorder), e.g. the file a replay starts with: nothing is published unseen.
    late_parameters: dict[str, str] = field(default_factory=dict)
    # A node whose exit with code 0 ends the run (a replay at the end of its file).
    ends_run: bool = False
    # Topics the recorder must have subscribed to before the late parameters are set.
    streams: tuple[str, ...] = ()

    def argv(self) -> list[str]:
        """The command line, with the node's ROS parameters."""
        if not self.parameters:
            return list(self.command)
        ros_args = ["--ros-args"] + [a for k, v in self.parameters.items() for a in ("-p", f"{k}:={v}")]
        return list(self.command) + ros_args


@dataclass
class Stack:
    """What a profile starts: pty pairs (both ends' paths, made first, by socat), then its nodes in order."""

    nodes: list[NodeSpec]
    pty_pairs: list[tuple[Path, Path]] = field(default_factory=list)


def _sim(clutch: bool) -> NodeSpec:
    params = {"knee_mode": "clutch"} if clutch else {}
    return NodeSpec("kw_sim_node", ["kw_sim_node"], topics.WALKER_STATE.name, params)


def _emulator(params: dict[str, str]) -> NodeSpec:
    return NodeSpec("kw_board_emulator", ["kw_board_emulator"], topics.BOARD_CLUTCH_STATE.name, params)


def _controller(params: dict[str, str]) -> NodeSpec:
    return NodeSpec("kw_controller_node", ["kw_controller_node"], topics.CONTROLLER_STATE.name, params)


def _mocap_replay(args: argparse.Namespace) -> NodeSpec:
    export = Path(args.target).resolve()
    if not export.is_file():
        raise BringupError(f"mocap-replay: no file {export}")
    params = {"exit_when_done": "true", "allow_nonfinite": str(args.allow_nonfinite).lower(),
              "drop_truncated_row": str(args.drop_truncated_row).lower()}
    if args.map is not None:
        if not args.map.is_file():
            raise BringupError(f"mocap-replay: --map: no file {args.map}")
        params["skeleton_map"] = str(args.map.resolve())
    return NodeSpec("kw_mocap_node", ["kw_mocap_node"], topics.MOCAP_PLANAR.name, params,
                    late_parameters={"file": str(export)}, ends_run=True,
                    streams=(topics.MOCAP_PLANAR.name, topics.MOCAP_JOINT_STATES.name, topics.TF.name))


def _foxglove(port: int) -> NodeSpec:
    # It publishes nothing of its own: nothing to wait for; a port in use ends the bringup.
    return NodeSpec("kw_foxglove", ["kw_foxglove"], None, {"port": str(port)})


def profile_stack(args: argparse.Namespace, run_dir: Path) -> Stack:
    """The stack of ``args.profile`` (its target and reader options in ``args``), with the live
    view first if ``args.foxglove`` names its port (so that it shows the stack from its start);
    the serial lines it makes are links in ``run_dir``. BringupError for a target that is not there."""
    stack = _profile_stack(args, run_dir)
    if args.foxglove is not None:
        stack.nodes.insert(0, _foxglove(args.foxglove))
    return stack


def _profile_stack(args: argparse.Namespace, run_dir: Path) -> Stack:
    if args.profile == "sim":
        return Stack([_sim(clutch=False)])
    if args.profile == "hil-serial":
        port_link = str(run_dir / "board.pty")  # made by the emulator itself; the controller's port
        return Stack([_emulator({"link": "serial", "port_link": port_link}),
                      _controller({"board": "serial", "serial_port": port_link}), _sim(clutch=True)])
    if args.profile == "hil-can":
        # python-can's 'serial' interface carries CAN frames over a serial line: here a pty pair.
        board_end, host_end = run_dir / "can_board.pty", run_dir / "can_host.pty"
        return Stack([_emulator({"link": "can", "can_interface": "serial", "can_channel": str(board_end)}),
                      _controller({"board": "can", "can_interface": "serial", "can_channel": str(host_end)}),
                      _sim(clutch=True)], pty_pairs=[(board_end, host_end)])
    if args.profile == "mocap-replay":
        return Stack([_mocap_replay(args)])
    # On the robot a wire that cannot be opened ends the bringup at once, with the controller's reason.
    if args.profile == "robot-serial":
        return Stack([_controller({"board": "serial", "serial_port": args.target, "exit_on_wire_error": "true"})])
    if args.profile == "robot-can":
        return Stack([_controller({"board": "can", "can_interface": "socketcan", "can_channel": args.target,
                                   "exit_on_wire_error": "true"})])
    raise BringupError(f"unknown profile {args.profile!r}")


def apply_extra_parameters(nodes: list[NodeSpec], extra: Sequence[str]) -> None:
    """Add ``NODE:NAME:=VALUE`` parameters to the named nodes; a bad one is an error naming it."""
    by_name = {n.name: n for n in nodes}
    for item in extra:
        node_name, sep, assignment = item.partition(":")
        name, sep2, value = assignment.partition(":=")
        if not sep or not sep2 or not name:
            raise BringupError(f"--param {item!r}: expected NODE:NAME:=VALUE, e.g. kw_sim_node:real_time_factor:=2.0")
        if node_name not in by_name:
            raise BringupError(f"--param {item!r}: no node {node_name!r} in this profile ({', '.join(by_name)})")
        by_name[node_name].parameters[name] = value
