"""kw_bringup: start the stack without launch files, one process per node, and watch it.

    kw_bringup sim [--duration S]                 the simulator alone, passive knees
    kw_bringup hil-serial [--duration S]          simulator (clutch knees) + board emulator + controller, serial link
    kw_bringup hil-can [--duration S]             the same over CAN (python-can's serial interface on a socat pty pair)
    kw_bringup mocap-replay FILE [--map MAP.yaml] replay a Vicon CSV or C3D file on /mocap/*, to its end
    kw_bringup robot-serial PORT                  the controller on the real robot's board, serial
    kw_bringup robot-can CHANNEL                  the controller on the real robot's board, CAN (socketcan)
    kw_bringup PROFILE [TARGET] --foxglove [PORT] any of them, live in Foxglove (kw_foxglove, ws://127.0.0.1:8765)

Every node runs as its own process in one ROS domain (``--domain-id``, default: $ROS_DOMAIN_ID or
0) with DDS discovery on this host (``--discovery SUBNET`` to reach other hosts). The script waits
for each node's topics (``--timeout``), prints a one-line status (steps, falls, controller state,
latency), and stops everything cleanly on Ctrl-C, at the end of ``--duration``, or when a node
dies or refuses its input (then it exits 1, with the node's reason and the end of its log on the
console). A replay ends by itself at the end of its file; a lab's own export needs its own
skeleton map (``kw_mocap_info FILE --map-template MAP.yaml`` writes one to fill in), else the
node's refusal names the markers it misses. Each run leaves a folder (``--run-dir``, default
``runs/<time>-<profile>``) with one log per node, an MCAP recording of every topic (unless
``--no-record``), and ``summary.json`` + ``summary.png``; the summary is written whatever
happened, with what is known, and says what the profile is for: steps and falls of a walk,
frames in the file, published, received and recorded of a replay (the bringup exits 1 if the
recording lost or repeated a frame).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Optional, Sequence

from kw_contract import topics
from kw_mocap_node.trial import add_reader_options
from kw_tools.live import DEFAULT_PORT as DEFAULT_FOXGLOVE_PORT
from kw_tools.monitor import Monitor
from kw_tools.profiles import (ARMED_PROFILES, PROFILES, TARGETED_PROFILES, BringupError, NodeSpec,
                               apply_extra_parameters, profile_stack)
from kw_tools.summary import format_summary, replay_problem, summarise
from kw_tools.supervise import STOP_TIMEOUT, Process, finished, start_pty_pair, stop_all

STATUS_PERIOD = 0.5


def arm_controller(monitor: Monitor, args: argparse.Namespace) -> None:
    """Arm the controller where the profile (or ``--arm``) says so; else say how to."""
    if args.arm or (args.profile in ARMED_PROFILES and not args.no_arm):
        print(f"[bringup] /controller/arm: {monitor.arm_controller(args.timeout)}", flush=True)
    else:
        print("[bringup] the controller is disarmed (both clutches engaged); arm it with /controller/arm "
              "(std_srvs/Trigger), or start with --arm", flush=True)


def run(args: argparse.Namespace) -> int:
    """Bring the profile up, watch it, stop it, and write the summary; the exit code."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.run_dir or Path("runs") / f"{stamp}-{args.profile}").resolve()
    log_dir = run_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE=args.discovery,
               PYTHONUNBUFFERED="1")
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], ROS_AUTOMATIC_DISCOVERY_RANGE=args.discovery)

    stop_requested = False

    def request_stop(_signum, _frame) -> None:
        nonlocal stop_requested
        stop_requested = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    processes: list[Process] = []
    helpers: list = []  # the pty pairs' socat processes
    monitor = Monitor(replay=args.profile == "mocap-replay")
    recording = None if args.no_record else run_dir / "recording.mcap"
    code = 0
    done = False  # a node that ends the run (the replay) finished its work
    start = time.monotonic()
    try:
        stack = profile_stack(args, run_dir)
        apply_extra_parameters(stack.nodes, args.param)
        for ends in stack.pty_pairs:
            helpers.append(start_pty_pair(ends))
        if recording is not None:
            processes.append(Process(NodeSpec("kw_record", ["kw_record", "-a", "-o", str(recording)], None), env, log_dir))
        for spec in stack.nodes:
            proc = Process(spec, env, log_dir)
            processes.append(proc)
            print(f"[bringup] started {spec.name}: {' '.join(spec.argv())}", flush=True)
            if spec.name == "kw_foxglove":
                print(f"[bringup] live view: in Foxglove, open ws://127.0.0.1:{args.foxglove} and import the layout "
                      "docs/foxglove/kw_walker.json", flush=True)
            if spec.ready_topic is not None:
                deadline = time.monotonic() + args.timeout
                while not monitor.has_publisher(spec.ready_topic):
                    for started in processes:  # this node, or one started before it (a port in use)
                        if not started.alive():
                            raise BringupError(started.ended("exited while starting"))
                    if time.monotonic() > deadline:
                        raise BringupError(f"{spec.name} did not come up: no {topics.resolve(spec.ready_topic)} "
                                           f"within {args.timeout:g} s; see {proc.log_path}")
                    if stop_requested:
                        raise KeyboardInterrupt
                    monitor.spin(0.05)
            if spec.name == "kw_controller_node":
                # Armed before the simulator starts, so that its first landing (the robot set down) is seen.
                arm_controller(monitor, args)
            if spec.late_parameters:
                if recording is not None:
                    deadline = time.monotonic() + args.timeout
                    for topic in spec.streams:
                        while not monitor.has_subscriber(topic):
                            if time.monotonic() > deadline:
                                raise BringupError(f"the recorder did not subscribe to {topics.resolve(topic)} "
                                                   f"within {args.timeout:g} s")
                            monitor.spin(0.05)
                monitor.set_parameters(spec.name, spec.late_parameters, args.timeout)
        start = time.monotonic()
        last_status = 0.0
        interactive = sys.stdout.isatty()
        while not done and not stop_requested and (args.duration is None or time.monotonic() - start < args.duration):
            monitor.spin(0.05)
            finisher = finished(processes)
            if finisher is not None:
                print(f"\n[bringup] {finisher.spec.name} is done", flush=True)
                done = True
            now = time.monotonic()
            if now - last_status >= (STATUS_PERIOD if interactive else 5.0):
                line = monitor.status(now - start, args.profile)
                print(f"\r{line}" if interactive else line, end="" if interactive else "\n", flush=True)
                last_status = now
        if interactive:
            print()
    except BringupError as error:
        print(f"\n[bringup] error: {error}", file=sys.stderr, flush=True)
        code = 1
    except KeyboardInterrupt:
        pass
    elapsed = time.monotonic() - start
    monitor.spin(0.3)  # the last events on their way
    problems = stop_all(processes, helpers, args.stop_timeout)
    for problem in problems:
        print(f"[bringup] {problem}", file=sys.stderr, flush=True)
        code = 1
    summary = summarise(monitor, args.profile, elapsed, run_dir, recording, animate=not args.no_animation)
    if problems:
        summary["stop_problems"] = problems
    monitor.close()
    if "replay" in summary:
        summary["replay"]["complete"] = done
    problem = replay_problem(summary) if code == 0 else None
    if problem is not None:
        print(f"[bringup] error: {problem}", file=sys.stderr, flush=True)
        code = 1
    if "recording_error" in summary:
        code = 1
    summary["exit_code"] = code
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(format_summary(summary), flush=True)
    return code


def _port(text: str) -> int:
    """A TCP port of the command line; argparse's error names the option and the value."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a TCP port, 1..65535")
    return port


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_bringup."""
    parser = argparse.ArgumentParser(prog="kw_bringup", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    parser.add_argument("profile", choices=PROFILES)
    parser.add_argument("target", nargs="?", help="mocap-replay: the Vicon CSV or C3D file; robot-serial: the port (serial_port); "
                        "robot-can: the socketcan channel (can_channel, e.g. can0)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many s (default: run until Ctrl-C)")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0),
                        help="ROS_DOMAIN_ID of every node (default: $ROS_DOMAIN_ID or 0)")
    parser.add_argument("--discovery", choices=["LOCALHOST", "SUBNET"], default="LOCALHOST",
                        help="ROS_AUTOMATIC_DISCOVERY_RANGE of every node (default LOCALHOST)")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                        help="an extra node parameter, e.g. kw_sim_node:real_time_factor:=2.0 (repeatable)")
    parser.add_argument("--foxglove", nargs="?", type=_port, const=DEFAULT_FOXGLOVE_PORT, default=None, metavar="PORT",
                        help=f"serve every topic live to Foxglove (kw_foxglove) on ws://127.0.0.1:PORT "
                             f"(default {DEFAULT_FOXGLOVE_PORT}); its parameters with --param kw_foxglove:NAME:=VALUE")
    parser.add_argument("--no-record", action="store_true", help="do not record the topics")
    parser.add_argument("--no-animation", action="store_true",
                        help="walking profiles: leave the walk's animation (walk.gif) out of the run folder")
    parser.add_argument("--map", type=Path, default=None, metavar="MAP.yaml",
                        help="mocap-replay: the file's skeleton map (default: the synthetic walker's markers; "
                             "kw_mocap_info FILE --map-template MAP.yaml writes one to fill in)")
    add_reader_options(parser)
    arming = parser.add_mutually_exclusive_group()
    arming.add_argument("--arm", action="store_true", help="arm the controller once its board link is up "
                        "(default in hil-serial and hil-can; it walks from the next heel strike)")
    arming.add_argument("--no-arm", action="store_true", help="leave the controller disarmed")
    parser.add_argument("--run-dir", type=Path, default=None, help="the run folder (default runs/<time>-<profile>)")
    parser.add_argument("--timeout", type=float, default=60.0, help="s to wait for each node's topics (default 60)")
    parser.add_argument("--stop-timeout", type=float, default=STOP_TIMEOUT,
                        help=f"s each node gets to exit on SIGINT at the end before it is killed, its Fast DDS files "
                             f"then removed from /dev/shm; a kill fails the run (default {STOP_TIMEOUT:g})")
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of kw_bringup."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.profile in TARGETED_PROFILES and not args.target:
        parser.error(f"profile {args.profile} needs its target (see --help)")
    if not 0 <= args.domain_id <= 232:
        parser.error(f"--domain-id {args.domain_id}: expected 0..232")
    for option in ("duration", "timeout", "stop_timeout"):
        value = getattr(args, option)
        if value is not None and not value > 0:
            parser.error(f"--{option.replace('_', '-')} {value:g}: expected a time > 0 s")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
