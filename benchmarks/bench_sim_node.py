"""Benchmark of kw_sim_node as a process: publish rate, jitter, CPU, and the largest real-time factor.

    scripts/kw python benchmarks/bench_sim_node.py [--seconds S]

It runs, each in its own process and domain, on loopback:
1. a baseline: a bare rclpy node whose 1 kHz timer publishes a JointState (what any node can do here);
2. kw_sim_node at 1000 Hz and real-time factor 1: the receive rate of /joint_states, the median and
   p99 of the receive intervals, and the node's CPU use;
3. kw_sim_node at 1000 Hz of simulation time, as fast as possible (real_time_factor 0): the real-time
   factor reached, from the simulation time of the samples received per wall second.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
import psutil
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

BASELINE = """
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("baseline_publisher")
pub = node.create_publisher(JointState, "/joint_states", 10)
def tick():
    msg = JointState(name=["inner_hip", "inner_knee", "outer_hip", "outer_knee"])
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.position = [0.1, 0.0, -0.2, 0.3]
    pub.publish(msg)
node.create_timer(0.001, tick)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


def measure(command: list[str], seconds: float, domain: int, warmup: float = 3.0) -> dict:
    """Start ``command``, receive /joint_states for ``seconds`` after ``warmup``; return the figures."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_receiver", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    arrivals: list[float] = []
    stamps: list[float] = []

    def on_msg(msg: JointState) -> None:
        arrivals.append(time.monotonic())
        stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    node.create_subscription(JointState, "/joint_states", on_msg, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    ps = psutil.Process(proc.pid)
    end_warmup = time.monotonic() + warmup
    while time.monotonic() < end_warmup:
        executor.spin_once(timeout_sec=0.01)
    arrivals.clear()
    stamps.clear()
    cpu0 = ps.cpu_times()
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        executor.spin_once(timeout_sec=0.01)
    elapsed = time.monotonic() - t0
    cpu1 = ps.cpu_times()
    proc.send_signal(2)
    proc.wait(10)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    intervals = np.diff(arrivals) * 1e3
    cpu = (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / elapsed * 100.0
    sim_span = (stamps[-1] - stamps[0]) if len(stamps) > 1 else 0.0
    return {
        "rate": len(arrivals) / elapsed,
        "median_ms": float(np.median(intervals)) if intervals.size else float("nan"),
        "p99_ms": float(np.percentile(intervals, 99)) if intervals.size else float("nan"),
        "max_ms": float(intervals.max()) if intervals.size else float("nan"),
        "cpu_percent": cpu,
        "real_time_factor": sim_span / elapsed,
    }


def main() -> int:
    """Run the three measurements and print them with their ratios."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    base_domain = 20 + os.getpid() % 50
    baseline = measure([sys.executable, "-c", BASELINE], args.seconds, base_domain)
    live = measure(["kw_sim_node"], args.seconds, base_domain + 1)
    fast = measure(["kw_sim_node", "--ros-args", "-p", "real_time_factor:=0.0"], args.seconds, base_domain + 2)
    print(f"{'':38s} {'rate Hz':>9s} {'median ms':>10s} {'p99 ms':>8s} {'max ms':>8s} {'CPU %':>7s}")
    for name, r in (("baseline: bare rclpy 1 kHz timer", baseline), ("kw_sim_node 1000 Hz, real time", live)):
        print(f"{name:38s} {r['rate']:9.1f} {r['median_ms']:10.3f} {r['p99_ms']:8.3f} {r['max_ms']:8.1f} {r['cpu_percent']:7.1f}")
    print(f"kw_sim_node / baseline: rate x{live['rate'] / baseline['rate']:.3f}, "
          f"p99 x{live['p99_ms'] / baseline['p99_ms']:.2f}, CPU x{live['cpu_percent'] / max(baseline['cpu_percent'], 1e-9):.2f}")
    print(f"as fast as possible at 1000 Hz of simulation time: real-time factor {fast['real_time_factor']:.2f} "
          f"({fast['rate']:.0f} samples/s received, node CPU {fast['cpu_percent']:.0f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
