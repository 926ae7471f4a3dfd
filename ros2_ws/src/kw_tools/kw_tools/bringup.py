"""kw_bringup: start the stack without launch files, one process per node, and watch it.

    kw_bringup sim [--duration S]                 the simulator alone, passive knees
    kw_bringup hil-serial [--duration S]          simulator (clutch knees) + board emulator + controller, serial link
    kw_bringup hil-can [--duration S]             the same over CAN (python-can's serial interface on a socat pty pair)
    kw_bringup mocap-replay FILE [--map MAP.yaml] replay a Vicon CSV or C3D file on /mocap/*, to its end
    kw_bringup robot-serial PORT                  the controller on the real robot's board, serial
    kw_bringup robot-can INTERFACE                the controller on the real robot's board, CAN (socketcan)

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
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

from kw_contract import topics
from kw_contract.codes import ControllerStateCode
from kw_mocap_node.trial import add_reader_options

# How long a stopped node gets to exit on SIGINT before it is killed (s).
STOP_TIMEOUT = 10.0
STATUS_PERIOD = 0.5
LOG_TAIL = 5  # lines of a failed node's log shown on the console
REPORT_SHOWN = 3  # entries of a replay's report (gaps, holes) on the console; summary.json has all
# Profiles whose controller bringup arms once the board link is up (the robot profiles start
# disarmed unless --arm is given: arming is the user's call).
ARMED_PROFILES = ("hil-serial", "hil-can")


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


class BringupError(RuntimeError):
    """The stack could not be brought up or kept up; the message names the node and its log."""


def _sim(clutch: bool) -> NodeSpec:
    params = {"knee_mode": "clutch"} if clutch else {}
    return NodeSpec("kw_sim_node", ["kw_sim_node"], topics.WALKER_STATE.name, params)


def _controller(params: dict[str, str]) -> NodeSpec:
    return NodeSpec("kw_controller_node", ["kw_controller_node"], topics.CONTROLLER_STATE.name, params)


def profile_nodes(args: argparse.Namespace, run_dir: Path) -> tuple[list[NodeSpec], list[subprocess.Popen]]:
    """The nodes of the chosen profile, and helper processes (a socat pty pair) started for it."""
    helpers: list[subprocess.Popen] = []
    if args.profile == "sim":
        return [_sim(clutch=False)], helpers
    if args.profile == "hil-serial":
        port = run_dir / "board.pty"
        emulator = NodeSpec("kw_board_emulator", ["kw_board_emulator"], topics.BOARD_CLUTCH_STATE.name,
                            {"link": "serial", "port_link": str(port)})
        return [emulator, _controller({"board": "serial", "serial_port": str(port)}), _sim(clutch=True)], helpers
    if args.profile == "hil-can":
        # python-can's 'serial' interface carries CAN frames over a serial line: here a pty pair.
        socat = shutil.which("socat")
        if socat is None:
            raise BringupError("hil-can needs socat for its pty pair (Debian: apt-get install socat)")
        board_end, host_end = run_dir / "can_board.pty", run_dir / "can_host.pty"
        helpers.append(subprocess.Popen([socat, f"pty,raw,echo=0,link={board_end}", f"pty,raw,echo=0,link={host_end}"],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 5.0
        while not (board_end.exists() and host_end.exists()):
            if time.monotonic() > deadline:
                raise BringupError("socat did not make its pty pair within 5 s")
            time.sleep(0.02)
        emulator = NodeSpec("kw_board_emulator", ["kw_board_emulator"], topics.BOARD_CLUTCH_STATE.name,
                            {"link": "can", "can_interface": "serial", "can_channel": str(board_end)})
        controller = _controller({"board": "can", "can_interface": "serial", "can_channel": str(host_end)})
        return [emulator, controller, _sim(clutch=True)], helpers
    if args.profile == "mocap-replay":
        export = Path(args.target).resolve()
        if not export.is_file():
            raise BringupError(f"mocap-replay: no file {export}")
        params = {"exit_when_done": "true", "allow_nonfinite": str(args.allow_nonfinite).lower(),
                  "drop_truncated_row": str(args.drop_truncated_row).lower()}
        if args.map is not None:
            if not args.map.is_file():
                raise BringupError(f"mocap-replay: --map: no file {args.map}")
            params["skeleton_map"] = str(args.map.resolve())
        return [NodeSpec("kw_mocap_node", ["kw_mocap_node"], topics.MOCAP_PLANAR.name, params,
                         late_parameters={"file": str(export)}, ends_run=True,
                         streams=(topics.MOCAP_PLANAR.name, topics.MOCAP_JOINT_STATES.name))], helpers
    # On the robot a wire that cannot be opened ends the bringup at once, with the controller's reason.
    if args.profile == "robot-serial":
        return [_controller({"board": "serial", "serial_port": args.target, "exit_on_wire_error": "true"})], helpers
    if args.profile == "robot-can":
        return [_controller({"board": "can", "can_interface": "socketcan", "can_channel": args.target,
                             "exit_on_wire_error": "true"})], helpers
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


class Process:
    """A started node: its process and its log."""

    def __init__(self, spec: NodeSpec, env: dict[str, str], log_dir: Path) -> None:
        """Start the node; its output goes to ``log_dir/<name>.log``."""
        self.spec = spec
        self.log_path = log_dir / f"{spec.name}.log"
        self._log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(spec.argv(), env=env, stdout=self._log, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True)

    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.popen.poll() is None

    def ended(self, what: str) -> str:
        """``what`` happened to the node, with its exit code, its log's path and its last lines."""
        self._log.flush()
        lines = self.log_path.read_text(errors="replace").strip().splitlines()[-LOG_TAIL:]
        tail = "".join(f"\n    {line}" for line in lines)
        return f"{self.spec.name} {what} (exit code {self.popen.returncode}); see {self.log_path}:{tail}"

    def stop(self) -> int:
        """SIGINT, then SIGKILL after ``STOP_TIMEOUT``; the exit code."""
        if self.alive():
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        self._log.close()
        return self.popen.returncode


class Monitor:
    """The bringup's own node: readiness of topics, and the live figures of the status line."""

    def __init__(self, replay: bool = False) -> None:
        """Create a hidden node subscribed to the light topics (events, controller state), and
        with ``replay`` to the replay's frames and its status on /diagnostics."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from kw_msgs.msg import ControllerState, GaitEvent, PlanarKinematics

        from kw_contract.qos import qos
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        # The bringup handles SIGINT itself: it must stop the nodes, not just its own node.
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"_kw_bringup_{os.getpid()}", start_parameter_services=False)
        self.GaitEvent = GaitEvent
        self.heel_times: list[float] = []
        self.falls: list[str] = []
        self.controller: Optional[ControllerState] = None
        self.latencies: list[float] = []
        self.node.create_subscription(GaitEvent, topics.WALKER_EVENTS.name, self._on_event, qos(topics.WALKER_EVENTS))
        self.node.create_subscription(ControllerState, topics.CONTROLLER_STATE.name, self._on_controller,
                                      qos(topics.CONTROLLER_STATE))
        self.replay_frames: list[int] = []        # frame_index of each mocap/planar message received
        self.replay_status: dict[str, str] = {}   # the last replay status on /diagnostics, its values
        if replay:
            self.node.create_subscription(PlanarKinematics, topics.MOCAP_PLANAR.name, self._on_planar,
                                          qos(topics.MOCAP_PLANAR))
            self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                          qos(topics.DIAGNOSTICS))

    def _on_planar(self, msg) -> None:
        self.replay_frames.append(msg.frame_index)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name == topics.MOCAP_REPLAY_STATUS:
                self.replay_status = {"message": status.message, **{kv.key: kv.value for kv in status.values}}

    def _on_event(self, msg) -> None:
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if msg.type == self.GaitEvent.HEEL_STRIKE:
            self.heel_times.append(t)
        elif msg.type == self.GaitEvent.FALL:
            self.falls.append(msg.reason)

    def _on_controller(self, msg) -> None:
        if self.controller is None or msg.steps != self.controller.steps or msg.faults != self.controller.faults:
            if math.isfinite(msg.last_latency):
                self.latencies.append(msg.last_latency)
        self.controller = msg

    def spin(self, seconds: float) -> None:
        """Process callbacks for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=max(0.0, min(0.05, end - time.monotonic())))

    def has_publisher(self, topic: str) -> bool:
        """Whether some process publishes ``topic``."""
        return self.node.count_publishers(topic) > 0

    def has_subscriber(self, topic: str) -> bool:
        """Whether some process other than this one subscribes to ``topic``."""
        return any(info.node_name != self.node.get_name() for info in self.node.get_subscriptions_info_by_topic(topic))

    def set_parameters(self, node_name: str, values: dict[str, str], timeout: float) -> None:
        """Set string parameters of a node through its parameter service; BringupError if refused."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        client = self.node.create_client(SetParameters, f"/{node_name}/set_parameters")
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise BringupError(f"{node_name}: its parameter service did not come up within {timeout:g} s")
            self.spin(0.05)
        request = SetParameters.Request(parameters=[
            Parameter(name=k, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v))
            for k, v in values.items()])
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                raise BringupError(f"{node_name}: no answer from its parameter service within {timeout:g} s")
            self.spin(0.05)
        for (name, value), result in zip(values.items(), future.result().results):
            if not result.successful:
                raise BringupError(f"{node_name} refused {name}:={value}: {result.reason}")
        self.node.destroy_client(client)

    def arm_controller(self, timeout: float) -> str:
        """Once the controller's board link is up, call ``controller/arm``; its answer, or BringupError."""
        from std_srvs.srv import Trigger

        deadline = time.monotonic() + timeout
        while self.controller is None or not self.controller.link_up:
            if time.monotonic() > deadline:
                raise BringupError(f"kw_controller_node: board link not up within {timeout:g} s, not armed")
            self.spin(0.05)
        client = self.node.create_client(Trigger, topics.CONTROLLER_ARM)
        try:
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise BringupError(f"kw_controller_node: {client.srv_name} did not come up within {timeout:g} s")
                self.spin(0.05)
            future = client.call_async(Trigger.Request())
            while not future.done():
                if time.monotonic() > deadline:
                    raise BringupError(f"kw_controller_node: no answer from {client.srv_name} within {timeout:g} s")
                self.spin(0.05)
        finally:
            self.node.destroy_client(client)
        if not future.result().success:
            raise BringupError(f"kw_controller_node refused to arm: {future.result().message}")
        return future.result().message

    def status(self, elapsed: float, profile: str) -> str:
        """The one-line status."""
        if profile == "mocap-replay":
            return f"t {elapsed:6.1f} s | frames received {len(self.replay_frames)}"
        parts = [f"t {elapsed:6.1f} s", f"steps {len(self.heel_times):4d}", f"falls {len(self.falls)}"]
        if self.controller is not None:
            c = self.controller
            try:
                state = ControllerStateCode(c.fsm_state).words
            except ValueError:  # a code this bringup does not know: shown as it came
                state = str(c.fsm_state)
            parts += [f"controller {state} {'armed' if c.armed else 'disarmed'}",
                      f"link {'up' if c.link_up else 'DOWN'}", f"faults {c.faults}"]
            if math.isfinite(c.last_latency):
                parts.append(f"latency {c.last_latency * 1e3:.2f} ms")
        return " | ".join(parts)

    def close(self) -> None:
        """Destroy the node and shut rclpy down."""
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def model_step_period() -> float:
    """The step period of the model's fixed point (default parameters, accurate integrator), s."""
    from kw_walker import SimConfig, fixed_point, preset

    return fixed_point(preset("default"), SimConfig()).period


def recorded_replay_frames(recording: Path) -> list[int]:
    """frame_index of every mocap/planar message in a recording, in the order written."""
    from mcap_ros2.reader import read_ros2_messages

    recorded = read_ros2_messages(str(recording), topics=[topics.resolve(topics.MOCAP_PLANAR.name)])
    return [m.ros_msg.frame_index for m in recorded]


def summarise(monitor: Monitor, profile: str, elapsed: float, run_dir: Path, recording: Optional[Path]) -> dict:
    """The run's summary, with what is known: the profile's own figures (steps, falls and step
    period of a walk; frames of a replay), the controller's, and the recording's. A recording
    that cannot be read is said in ``recording_error``, never raised."""
    import numpy as np

    summary: dict = {"profile": profile, "wall_time_s": round(elapsed, 3), "run_dir": str(run_dir)}
    if profile == "mocap-replay":
        status = monitor.replay_status
        received = monitor.replay_frames
        summary["replay"] = {
            "file": status.get("file"), "frames_in_file": int(status["frames"]) if "frames" in status else None,
            "published": int(status["published"]) if "published" in status else None,
            "received": len(received), "received_distinct": len(set(received)),
            "report": status.get("report") or status.get("message"),
        }
    else:
        summary.update(steps=len(monitor.heel_times), falls=len(monitor.falls), fall_reasons=monitor.falls)
    if profile in ("sim", "hil-serial", "hil-can"):
        periods = np.diff(monitor.heel_times)
        summary["step_period_s"] = float(np.mean(periods)) if periods.size else None
        summary["model_step_period_s"] = model_step_period()
        if periods.size:
            summary["step_period_error"] = summary["step_period_s"] / summary["model_step_period_s"] - 1.0
    if monitor.controller is not None:
        lat = np.array(monitor.latencies)
        summary["controller"] = {
            "faults": int(monitor.controller.faults), "falls": int(monitor.controller.falls),
            "steps": int(monitor.controller.steps), "bad_frames": int(monitor.controller.bad_frames),
            "latency_median_ms": float(np.median(lat) * 1e3) if lat.size else None,
            "latency_p99_ms": float(np.percentile(lat, 99) * 1e3) if lat.size else None,
        }
    if recording is not None:
        summary["recording"] = str(recording)
        try:
            if not recording.exists():
                raise OSError("the recorder wrote no file")
            if profile == "mocap-replay":
                frames = recorded_replay_frames(recording)
                summary["replay"].update(recorded=len(frames), recorded_distinct=len(set(frames)))
            summary["plot"] = str(plot_recording(recording, run_dir / "summary.png"))
        except Exception as exc:  # noqa: BLE001 - a broken recording is reported, the summary still written
            summary["recording_error"] = f"{type(exc).__name__}: {exc}"
    return summary


def replay_problem(summary: dict) -> Optional[str]:
    """What went wrong with a replay's frames (none published, some lost or repeated), or None."""
    replay = summary.get("replay")
    if replay is None or not replay["complete"]:  # stopped by Ctrl-C or --duration before the end
        return None
    if not replay["published"]:
        return "no frame was published"
    if replay["published"] != replay["frames_in_file"]:
        return f"{replay['published']} of the file's {replay['frames_in_file']} frames were published"
    if "recorded" in replay and not replay["recorded"] == replay["recorded_distinct"] == replay["published"]:
        return (f"the recording holds {replay['recorded']} mocap/planar messages ({replay['recorded_distinct']} distinct "
                f"frames) for {replay['published']} published")
    return None


def plot_recording(recording: Path, out: Path) -> Path:
    """Joint angles, events and energy from a run's MCAP recording, as a PNG."""
    from mcap_ros2.reader import read_ros2_messages

    from kw_walker import pyplot, save_figure

    # The recording holds the names as resolved: the stack's nodes run in the root namespace.
    joint_states, walker_state, walker_events = (topics.resolve(t.name) for t in
                                                 (topics.JOINT_STATES, topics.WALKER_STATE, topics.WALKER_EVENTS))
    joints_t, joints, energy_t, energy, events = [], [], [], [], []
    names: list[str] = []
    for m in read_ros2_messages(str(recording), topics=[joint_states, walker_state, walker_events]):
        msg = m.ros_msg
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if m.channel.topic == joint_states:
            joints_t.append(t)
            joints.append(list(msg.position))
            names = list(msg.name)
        elif m.channel.topic == walker_state:
            energy_t.append(t)
            energy.append((msg.kinetic_energy, msg.potential_energy, msg.total_energy))
        else:
            events.append((t, msg.type))
    fig, (ax1, ax2) = pyplot().subplots(2, 1, figsize=(10, 6), sharex=True)
    if joints:
        for i, name in enumerate(names):
            ax1.plot(joints_t, [j[i] for j in joints], label=name, lw=1)
        ax1.legend(loc="upper right", fontsize=8)
    ax1.set_ylabel("joint angle (rad)")
    for t, kind in events:
        ax1.axvline(t, color="k" if kind == 1 else "0.7", lw=0.5)
    if energy:
        for i, label in enumerate(("kinetic", "potential", "total")):
            ax2.plot(energy_t, [e[i] for e in energy], label=label, lw=1)
        ax2.legend(loc="upper right", fontsize=8)
    ax2.set_ylabel("energy (J)")
    ax2.set_xlabel("simulation time (s); grey lines: knee strikes, black: heel strikes")
    return save_figure(fig, out, dpi=100)


def format_summary(summary: dict) -> str:
    """The summary as the few lines printed at the end."""
    replay = summary.get("replay")
    if replay is not None:
        recorded = f", {replay['recorded']} recorded" if "recorded" in replay else ""
        if replay["complete"]:
            lines = [f"{summary['profile']}: {replay['file']}: {replay['frames_in_file']} frames in the file, "
                     f"{replay['published']} published, {replay['received']} received{recorded} in {summary['wall_time_s']:.1f} s"]
        else:
            lines = [f"{summary['profile']}: stopped before the end of the file: {replay['received']} frames received"
                     f"{recorded} in {summary['wall_time_s']:.1f} s"]
        if replay["report"]:
            entries = replay["report"].split("; ")
            more = f" (+{len(entries) - REPORT_SHOWN} more in summary.json)" if len(entries) > REPORT_SHOWN else ""
            lines.append(f"report: {'; '.join(entries[:REPORT_SHOWN])}{more}")
    else:
        lines = [f"{summary['profile']}: {summary['steps']} steps, {summary['falls']} falls in {summary['wall_time_s']:.1f} s"]
    if summary.get("step_period_s") is not None:
        lines.append(f"step period {summary['step_period_s']:.6f} s, model fixed point {summary['model_step_period_s']:.6f} s "
                     f"({summary['step_period_error'] * 100:+.3f} %)")
    ctrl = summary.get("controller")
    if ctrl:
        lat = (f"latency median {ctrl['latency_median_ms']:.3f} ms, p99 {ctrl['latency_p99_ms']:.3f} ms"
               if ctrl["latency_median_ms"] is not None else "no latency measured")
        lines.append(f"controller: {ctrl['steps']} steps, {ctrl['faults']} faults, {ctrl['bad_frames']} bad frames, {lat}")
    if "recording_error" in summary:
        lines.append(f"recording {summary['recording']}: cannot be read: {summary['recording_error']}")
    lines.append(f"run folder: {summary['run_dir']}")
    return "\n".join(lines)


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
    helpers: list[subprocess.Popen] = []
    monitor = Monitor(replay=args.profile == "mocap-replay")
    recording = None if args.no_record else run_dir / "recording.mcap"
    code = 0
    done = False  # a node that ends the run (the replay) finished its work
    start = time.monotonic()
    try:
        nodes, helpers = profile_nodes(args, run_dir)
        apply_extra_parameters(nodes, args.param)
        if recording is not None:
            processes.append(Process(NodeSpec("kw_record", ["kw_record", "-a", "-o", str(recording)], None), env, log_dir))
        for spec in nodes:
            proc = Process(spec, env, log_dir)
            processes.append(proc)
            print(f"[bringup] started {spec.name}: {' '.join(spec.argv())}", flush=True)
            if spec.ready_topic is not None:
                deadline = time.monotonic() + args.timeout
                while not monitor.has_publisher(spec.ready_topic):
                    if not proc.alive():
                        raise BringupError(proc.ended("exited while starting"))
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
            for proc in processes:
                if proc.alive():
                    continue
                if proc.spec.ends_run and proc.popen.returncode == 0:
                    print(f"\n[bringup] {proc.spec.name} is done", flush=True)
                    done = True
                else:
                    raise BringupError(proc.ended("failed" if proc.spec.ends_run else "died"))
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
    for proc in reversed(processes):  # the recorder, started first, stops last
        exit_code = proc.stop()
        if exit_code not in (0, -signal.SIGINT) and code == 0:
            print(f"[bringup] {proc.spec.name} exited with {exit_code}; see {proc.log_path}", file=sys.stderr)
            code = 1
    for helper in helpers:
        helper.terminate()
        helper.wait(5)
    summary = summarise(monitor, args.profile, elapsed, run_dir, recording)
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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_bringup."""
    parser = argparse.ArgumentParser(prog="kw_bringup", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    parser.add_argument("profile", choices=["sim", "hil-serial", "hil-can", "mocap-replay", "robot-serial", "robot-can"])
    parser.add_argument("target", nargs="?", help="mocap-replay: the Vicon CSV or C3D file; robot-serial: the port; robot-can: the interface")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many s (default: run until Ctrl-C)")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0),
                        help="ROS_DOMAIN_ID of every node (default: $ROS_DOMAIN_ID or 0)")
    parser.add_argument("--discovery", choices=["LOCALHOST", "SUBNET"], default="LOCALHOST",
                        help="ROS_AUTOMATIC_DISCOVERY_RANGE of every node (default LOCALHOST)")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                        help="an extra node parameter, e.g. kw_sim_node:real_time_factor:=2.0 (repeatable)")
    parser.add_argument("--no-record", action="store_true", help="do not record the topics")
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
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of kw_bringup."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.profile in ("mocap-replay", "robot-serial", "robot-can") and not args.target:
        parser.error(f"profile {args.profile} needs its target (see --help)")
    if not 0 <= args.domain_id <= 232:
        parser.error(f"--domain-id {args.domain_id}: expected 0..232")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
