"""What the cross-process tests share: DDS kept on loopback in a domain of its own, node
processes started, waited for, stopped with SIGINT, and checked for files left in /dev/shm.
"""
from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import psutil
import pytest

from kw_tools import shm

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent

# Domain ids 1..101 are safe with Fast DDS's port formula; the walk starts at a place that
# depends on the process so that test runs side by side rarely meet.
_domain_ids = itertools.count((os.getpid() * 7) % 101)


def next_domain_id() -> int:
    """A ROS_DOMAIN_ID for the next test."""
    return 1 + next(_domain_ids) % 101


def ros_environment(domain_id: int) -> dict[str, str]:
    """The environment of every ROS process of a test: loopback discovery, its own domain."""
    env = dict(os.environ)
    env.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
        PYTHONUNBUFFERED="1",
        PATH=f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}",
    )
    env.pop("ROS_STATIC_PEERS", None)
    return env


def wait_until(condition: Callable[[], bool], timeout: float, what: str, poll: float = 0.05) -> None:
    """Poll ``condition`` until it holds; fail the test naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(poll)


NODE_MODULES = {  # each node's console script -> the module with its PARAMETERS table
    "kw_sim_node": "kw_sim_node.sim_node",
    "kw_board_emulator": "kw_controller_node.emulator_node",
    "kw_controller_node": "kw_controller_node.controller_node",
    "kw_mocap_node": "kw_mocap_node.mocap_node",
    "kw_foxglove": "kw_tools.foxglove_node",
}


# --- /dev/shm: Fast DDS's shared-memory files (whose they are: kw_tools.shm) ----------------------

_SHM_BASE = re.compile(r"^(?:sem\.)?(.*?)(?:_el|_mutex)?$")
fastdds_shm_files = shm.fastdds_files
remove_shm_files = shm.remove


class ShmWatch:
    """The Fast DDS files in /dev/shm that the processes of one test leave behind.

    The watch polls the lock files (:mod:`kw_tools.shm`) while the test runs and keeps those held
    by the watched process tree (``root`` and its descendants, by default the test process; a watch
    may start after the process it watches); :meth:`leaked` gives what their holders left behind.
    A file made and locked only by a process outside the tree is never counted.
    """

    def __init__(self, root: int | None = None, poll: float = 0.02) -> None:
        """Watch ``root`` (default: this process) and its descendants, polling every ``poll`` s."""
        self.root = os.getpid() if root is None else root
        self.poll = poll
        self._owner: dict[str, int] = {}  # lock file -> the watched process that held it
        self._in_tree: dict[int, bool] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="shm-watch", daemon=True)

    def start(self) -> "ShmWatch":
        """Start polling in a background thread."""
        self.sample()
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop polling (a last sample is taken)."""
        self._stop.set()
        self._thread.join()
        self.sample()

    def _run(self) -> None:
        while not self._stop.wait(self.poll):
            self.sample()

    def _watched(self, pid: int) -> bool:
        """Whether ``pid`` is the root or one of its descendants (remembered once seen, because a
        process whose parent died is re-parented and would not be found again)."""
        if pid not in self._in_tree:
            try:
                self._in_tree[pid] = pid == self.root or any(p.pid == self.root for p in psutil.Process(pid).parents())
            except psutil.Error:
                return False  # gone already; its next lock, if any, is asked about again
        return self._in_tree[pid]

    def sample(self) -> None:
        """Note the Fast DDS lock files that watched processes hold now."""
        for name, pids in shm.fastdds_locks().items():
            for pid in pids:
                if self._watched(pid):
                    self._owner.setdefault(name, pid)

    def leaked(self) -> list[str]:
        """The files left behind so far by watched processes (:func:`kw_tools.shm.left_behind`)."""
        self.sample()
        return shm.left_behind(self._owner)


def crash(pid: int) -> set[str]:
    """SIGKILL process ``pid`` (a crash: no exit handler runs), wait until it is gone, and return
    the /dev/shm names it had mapped (for :func:`remove_left_by`)."""
    maps = Path(f"/proc/{pid}/maps").read_text()
    mine = {line.split("/dev/shm/", 1)[1].split()[0] for line in maps.splitlines() if "/dev/shm/" in line}
    victim = psutil.Process(pid)
    victim.kill()
    victim.wait(10)
    return mine


def remove_left_by(names: set[str]) -> None:
    """Remove the Fast DDS files of ``names`` (a crashed process's: its creator is dead, so they are
    garbage; by the time this runs, every other process of the test has gone too)."""
    remove_shm_files(name for name in fastdds_shm_files()
                     if name in names or _SHM_BASE.match(name).group(1) in names)


# --- the colcon workspace, built in the background ---------------------------------------------

COLCON_SRC = REPO / "ros2_ws" / "src"


class ColconRun:
    """``colcon build`` then ``colcon test`` of the workspace into ``path``, on a thread, started when
    the session begins (tests/conftest.py) at the lowest CPU priority (nice 19): a minute and a half
    of compiling that runs on the CPU the other tests leave idle instead of in a test of its own.
    ``test_args`` are ``colcon test``'s own (the packages' quick modules)."""

    def __init__(self, path: Path, env: dict[str, str], test_args: Sequence[str]) -> None:
        """Start both runs (one after the other) in ``path``."""
        self.path = path
        self._env = env
        self._test_args = list(test_args)
        self._results: dict[str, subprocess.CompletedProcess] = {}
        self._current: Optional[subprocess.Popen] = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="colcon", daemon=True)
        self._thread.start()

    def colcon(self, *args: str, timeout: float = 900.0) -> subprocess.CompletedProcess:
        """Run colcon in the workspace (at nice 19) and return what it printed."""
        with subprocess.Popen([str(VENV_BIN / "colcon"), *args], cwd=self.path, env=self._env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                              preexec_fn=lambda: os.nice(19)) as proc:
            self._current = proc
            out, err = proc.communicate(timeout=timeout)
        return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)

    def stop(self) -> None:
        """End a colcon still running (the session ends before its tests asked for it)."""
        proc = self._current
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
        self._thread.join(30.0)

    def _run(self) -> None:
        try:
            spaces = ["--base-paths", str(COLCON_SRC), "--build-base", "build", "--install-base", "install"]
            self._results["build"] = self.colcon("build", *spaces, "--cmake-args", "-DBUILD_TESTING=OFF",
                                                 f"-DPython3_EXECUTABLE={sys.executable}")
            if self._results["build"].returncode == 0:
                self._results["test"] = self.colcon("test", *spaces, *self._test_args)
        finally:
            self._done.set()

    def result(self, step: str, timeout: float = 900.0) -> subprocess.CompletedProcess:
        """What ``step`` ("build" or "test") printed, once it is done; AssertionError if it never ran."""
        assert self._done.wait(timeout), f"colcon did not finish within {timeout:g} s"
        assert step in self._results, f"colcon {step} did not run: {self._results.get('build')}"
        return self._results[step]


# `colcon test` of every package in full takes about 110 s here (kw_walker 60 s, kw_controller_node
# 24 s, kw_mocap_node 13 s, the other three 12 s), and the suite runs the same files anyway (the
# testpaths of pytest.ini). What is checked here is that colcon finds and runs each package's
# tests, so under colcon one quick module of each runs (a few seconds in all).
QUICK_MODULES = {"kw_walker": "test_walker_params", "kw_contract": "test_codes or test_topics",
                 "kw_sim_node": "test_urdf", "kw_controller_node": "test_acceptance", "kw_mocap_node": "test_planar",
                 "kw_tools": "test_topic_format"}

# Started when the session begins (tests/conftest.py), so that it runs beside the other tests.
COLCON_RUN = pytest.StashKey[ColconRun]()


def start_colcon_run(config: pytest.Config) -> None:
    """Start the workspace's build and test in the background (see :class:`harness.ColconRun`)."""
    path = config._tmp_path_factory.mktemp("colcon")  # noqa: SLF001 - the session's tmp_path_factory
    quick = ["--executor", "sequential", "--pytest-args", "-k", " or ".join(QUICK_MODULES.values())]
    config.stash[COLCON_RUN] = ColconRun(path, ros_environment(next_domain_id()), quick)


# --- node processes -----------------------------------------------------------------------------


@dataclass
class NodeProcess:
    """A node (or tool) started as its own process, its output in a log file."""

    name: str
    command: Sequence[str]
    env: dict[str, str]
    log_path: Path
    process: subprocess.Popen | None = field(default=None, init=False)

    def start(self) -> "NodeProcess":
        """Start the process; stdout and stderr go to ``log_path``."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "wb")
        self.process = subprocess.Popen(
            list(self.command), env=self.env, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
        return self

    def log(self) -> str:
        """Everything the process printed so far."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def running(self) -> bool:
        """Whether the process is still alive."""
        return self.process is not None and self.process.poll() is None

    def stop(self, timeout: float = 15.0, sig: int = signal.SIGINT) -> int:
        """Send ``sig`` (SIGINT, as Ctrl-C would) and wait for the exit code; kill after ``timeout``."""
        assert self.process is not None, f"{self.name} was never started"
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
                raise AssertionError(f"{self.name} did not exit within {timeout:g} s of signal {sig}:\n{self.log()}")
        self._log.close()
        return self.process.returncode

    def stop_and_check(self, timeout: float = 15.0) -> None:
        """Stop with SIGINT and assert that the process exited with code 0."""
        code = self.stop(timeout)
        assert code == 0, f"{self.name} exited with {code} after SIGINT:\n{self.log()[-4000:]}"


class ProcessGroup:
    """The processes of one test: started in the test's environment, all stopped at its end."""

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        """Start processes with ``env``; their logs go to ``log_dir``."""
        self.env = env
        self.log_dir = log_dir
        self.processes: list[NodeProcess] = []

    def start(self, name: str, *command: str, extra_env: dict[str, str] | None = None,
              drop_env: Sequence[str] = ()) -> NodeProcess:
        """Start ``command`` (a console script of the venv or any program) as process ``name``,
        with ``extra_env`` added to the test's environment and the variables ``drop_env`` removed."""
        env = {k: v for k, v in dict(self.env, **(extra_env or {})).items() if k not in drop_env}
        proc = NodeProcess(name, command, env, self.log_dir / f"{name}.log").start()
        self.processes.append(proc)
        return proc

    def run(self, *command: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """Run a command to its end in the test's environment and return its output."""
        return subprocess.run(list(command), env=self.env, capture_output=True, text=True, timeout=timeout)

    def stop_all(self) -> None:
        """Stop every process still running (SIGINT, then kill)."""
        for proc in reversed(self.processes):
            if proc.process is not None and proc.process.poll() is None:
                try:
                    proc.stop(timeout=10.0)
                except AssertionError:
                    pass


# --- serial lines -------------------------------------------------------------------------------


def socat_pty_pair(processes: ProcessGroup, directory: Path, name: str = "socat") -> tuple[Path, Path]:
    """A pty pair made by socat as process ``name`` of ``processes`` (as ``kw_bringup hil-can``
    makes one for python-can's ``serial`` interface): the paths of its two ends, symbolic links
    in ``directory``. Fails the test if socat is missing or makes no pair in time."""
    import shutil

    socat = shutil.which("socat")
    assert socat is not None, "socat is needed for a pty pair (Debian: apt-get install socat)"
    ends = directory / f"{name}_a.pty", directory / f"{name}_b.pty"
    proc = processes.start(name, socat, *(f"pty,raw,echo=0,link={end}" for end in ends))
    wait_until(lambda: all(end.exists() for end in ends) or not proc.running(), 10.0, f"{name}'s pty pair")
    assert proc.running(), proc.log()
    return ends


# --- the emulated board ---------------------------------------------------------------------------

CAN_GROUP = "239.74.163.9"  # the udp_multicast group of the tests' CAN bus


def private_netns_reason() -> str:
    """Empty if this process sees loopback only (a private network namespace, as ``scripts/test``
    makes), else why udp_multicast is not used here."""
    # /proc/self/net/dev lists the interfaces of this process's namespace (/sys may show the host's).
    with open("/proc/self/net/dev") as f:
        interfaces = sorted(line.split(":", 1)[0].strip() for line in f.readlines()[2:])
    if interfaces == ["lo"]:
        return ""
    return (f"network interfaces {interfaces} besides loopback: not in a private network namespace "
            "(run through scripts/test), and udp_multicast is not used on the host's network")


def enable_loopback_multicast() -> None:
    """In the private namespace: multicast on lo, and a route for it (idempotent)."""
    subprocess.run(["ip", "link", "set", "lo", "multicast", "on"], check=True)
    subprocess.run(["ip", "route", "replace", "224.0.0.0/4", "dev", "lo"], check=True)


def start_emulator(processes: ProcessGroup, name: str, wire: str, tmp_path: Path, *params: str,
                   timeout: float = 20.0) -> tuple[NodeProcess, list[str]]:
    """Start kw_board_emulator on ``wire`` (serial: a pty it makes, linked in ``tmp_path``; can: the
    udp_multicast group ``CAN_GROUP``), waiting up to ``timeout`` s for its port; return (process,
    the controller's ``-p`` parameters to reach it)."""
    if wire == "serial":
        port_link = str(tmp_path / "ttyKW")
        proc = processes.start(name, "kw_board_emulator", "--ros-args", "-p", "link:=serial",
                               "-p", f"port_link:={port_link}", *params)
        wait_until(lambda: os.path.exists(port_link) or not proc.running(), timeout, f"the pty link {port_link}")
        assert proc.running(), proc.log()
        return proc, ["-p", "board:=serial", "-p", f"serial_port:={port_link}"]
    can = ["-p", "can_interface:=udp_multicast", "-p", f"can_channel:={CAN_GROUP}"]
    proc = processes.start(name, "kw_board_emulator", "--ros-args", "-p", "link:=can", *can, *params)
    return proc, ["-p", "board:=can", *can]


# -- the controller and its board, as a test client sees them ----------------------------------

INNER_KNEE, INNER_FOOT, OUTER_KNEE, OUTER_FOOT = 0, 1, 2, 3
STRIDE = [INNER_KNEE, INNER_FOOT, OUTER_KNEE, OUTER_FOOT]
START_CLUTCHES = (False, True)  # after the outer foot landed: inner free (swings), outer locked (stands)
SAFE = (True, True)
TIMEOUT = 20.0  # generous: the machine stalls at times


def thesis_clutches(switches: list[int], start: tuple[bool, bool] = START_CLUTCHES) -> list[tuple[bool, bool]]:
    """The clutches after each closing of ``switches``, by the thesis's rule (an independent model)."""
    engaged = list(start)
    out = []
    for sw in switches:
        pair = 0 if sw in (INNER_KNEE, INNER_FOOT) else 1
        if sw in (INNER_KNEE, OUTER_KNEE):
            engaged[pair] = True  # kneestrike: lock the pair that struck
        else:
            engaged[1 - pair] = False  # heelstrike: release the other pair, the new swing pair
        out.append(tuple(engaged))
    return out


class Watch:
    """The test client's view of the controller's and the board's topics."""

    def __init__(self, client) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from kw_msgs.msg import ClutchCommand, ClutchState, ControllerState, SwitchEvent
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_srvs.srv import Trigger

        self.client = client
        node = client.node
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        deep = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.clutch_states: list = []
        self.commands: list = []
        self.states: list = []
        self.diagnostics: list = []
        node.create_subscription(ClutchState, "/board/clutch_state", self.clutch_states.append, latched)
        node.create_subscription(ClutchCommand, "/controller/clutch_command", self.commands.append, deep)
        node.create_subscription(ControllerState, "/controller/state", self.states.append, latched)
        node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.switch_pub = node.create_publisher(SwitchEvent, "/board/switches", deep)
        self._switch_cls = SwitchEvent
        self.trigger = {name: node.create_client(Trigger, f"/controller/{name}") for name in ("arm", "disarm", "reset")}
        self._trigger_req = Trigger.Request
        self._set_srv = SetParameters
        self._set_clients: dict = {}
        self.seq = 0

    @property
    def state(self):
        """The last /controller/state."""
        return self.states[-1] if self.states else None

    def arm_and_sync(self) -> None:
        """Arm (SYNCING, both clutches engaged), then land the outer foot: the machine walks, inner swinging."""
        from kw_msgs.msg import ControllerState

        assert self.call("arm").success
        self.until(lambda: self.state.armed and self.state.fsm_state == ControllerState.SYNCING, "armed: syncing")
        # The board's state comes on its own topic, maybe after the controller's: wait for it.
        self.wait_clutches(SAFE, "armed: both clutches engaged before a heel strike")
        self.switch(OUTER_FOOT)
        self.wait_clutches(START_CLUTCHES, "synchronised by the outer landing")
        self.until(lambda: self.state.fsm_state == INNER_KNEE, "walking: waiting for the inner knee")

    def until(self, cond, what: str, timeout: float = TIMEOUT) -> None:
        """Spin until ``cond`` holds."""
        self.client.spin_until(cond, timeout, what)

    def switch(self, switch_id: int, closed: bool = True, board_time_us: Optional[int] = None) -> None:
        """Publish one switch transition (sequence numbers counted here)."""
        self.seq += 1
        msg = self._switch_cls()
        msg.header.stamp = self.client.node.get_clock().now().to_msg()
        msg.switch_id = switch_id
        msg.closed = closed
        msg.board_time_us = board_time_us if board_time_us is not None else 1_000_000 + self.seq * 250_000
        msg.sequence = self.seq
        self.switch_pub.publish(msg)

    def clutches(self) -> Optional[tuple[bool, bool]]:
        """The last /board/clutch_state, as (inner, outer)."""
        return tuple(bool(x) for x in self.clutch_states[-1].engaged) if self.clutch_states else None

    def wait_clutches(self, expected: tuple[bool, bool], what: str) -> None:
        """Spin until /board/clutch_state reports ``expected``."""
        self.until(lambda: self.clutches() == expected, f"{what}: clutch state {expected} (now {self.clutches()})")

    def stride(self, switches: list[int] = STRIDE) -> list[tuple[bool, bool]]:
        """Play ``switches`` (closings), each after the board applied the previous command; return the states seen."""
        seen = []
        for sw, expected in zip(switches, thesis_clutches(switches)):
            n = len(self.clutch_states)
            self.switch(sw)
            self.until(lambda: len(self.clutch_states) > n and self.clutches() == expected,
                       f"the clutch state {expected} after switch {sw} (seen {self.clutches()})")
            seen.append(self.clutches())
        return seen

    def call(self, name: str):
        """Call /controller/<name> (std_srvs/Trigger)."""
        return self.client.call(self.trigger[name], self._trigger_req())

    def set_parameter(self, name: str, value, node: str = "kw_controller_node"):
        """Set one parameter of ``node``; return the SetParametersResult."""
        from rclpy.parameter import Parameter

        if node not in self._set_clients:
            self._set_clients[node] = self.client.node.create_client(self._set_srv, f"/{node}/set_parameters")
        req = self._set_srv.Request()
        req.parameters = [Parameter(name, value=value).to_parameter_msg()]
        return self.client.call(self._set_clients[node], req).results[0]

    def status(self, name: str):
        """The last diagnostic status named ``kw_controller_node: <name>``."""
        for array in reversed(self.diagnostics):
            for st in array.status:
                if st.name == f"kw_controller_node: {name}":
                    return st
        return None


def status_values(status) -> dict[str, str]:
    """The key/values of a DiagnosticStatus."""
    return {kv.key: kv.value for kv in status.values}


def start_controller(processes: ProcessGroup, *params: str):
    """Start kw_controller_node with ``params`` (``-p name:=value`` pairs)."""
    return processes.start("controller", "kw_controller_node", "--ros-args", *params)
