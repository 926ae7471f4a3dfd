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
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
SHM = Path("/dev/shm")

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


# --- /dev/shm: Fast DDS's shared-memory files --------------------------------------------------

_SHM_BASE = re.compile(r"^(?:sem\.)?(.*?)(?:_el|_mutex)?$")


def fastdds_shm_files() -> set[str]:
    """The names of Fast DDS's files in /dev/shm now."""
    return {p.name for p in SHM.iterdir() if "fastdds" in p.name or "fastrtps" in p.name} if SHM.is_dir() else set()


def _mapped_shm_bases() -> set[str]:
    """The /dev/shm segments that some live process has mapped."""
    bases = set()
    for maps in Path("/proc").glob("[0-9]*/maps"):
        try:
            text = maps.read_text()
        except OSError:
            continue
        bases.update(m.group(1) for m in re.finditer(r"/dev/shm/(\S+)", text))
    return bases


def leaked_shm_files(before: Iterable[str]) -> list[str]:
    """Fast DDS files made since ``before`` that no live process maps any more (left behind)."""
    new = fastdds_shm_files() - set(before)
    if not new:
        return []
    mapped = _mapped_shm_bases()
    return sorted(name for name in new if _SHM_BASE.match(name).group(1) not in mapped)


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

    def start(self, name: str, *command: str, extra_env: dict[str, str] | None = None) -> NodeProcess:
        """Start ``command`` (a console script of the venv or any program) as process ``name``."""
        env = dict(self.env, **(extra_env or {}))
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
