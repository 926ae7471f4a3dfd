"""A separate process that publishes sample messages, for the kw_topic and kw_record tests.

    publisher.py TYPE TOPIC --rate HZ [--count N] [--wait-subscribers K] [--settle S] [--seed S]
                 [--best-effort] [--transient-local]

Message i is samples.sample_message(TYPE, seed + i), published reliable (keep last 5000) unless
--best-effort. It first waits for K matched subscribers, then --settle s more (a subscriber's side
of the match may come after the publisher's), publishes N messages (or until SIGINT or SIGTERM)
and prints "published N in T s" on exit: the count the recorder tests compare with.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from samples import sample_message  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("type")
    parser.add_argument("topic")
    parser.add_argument("--rate", type=float, required=True)
    parser.add_argument("--count", type=int, default=None)
    parser.add_argument("--wait-subscribers", type=int, default=0)
    parser.add_argument("--settle", type=float, default=0.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--best-effort", action="store_true")
    parser.add_argument("--transient-local", action="store_true")
    args = parser.parse_args()
    # SIGINT and SIGTERM end the loop between two messages, so the count printed is exact.
    stopping = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stopping.append(signum))
    package, kind, name = args.type.split("/")
    msg_class = getattr(importlib.import_module(f"{package}.{kind}"), name)

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("sample_publisher")
    qos = QoSProfile(
        depth=5000,
        reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if args.transient_local else DurabilityPolicy.VOLATILE,
    )
    publisher = node.create_publisher(msg_class, args.topic, qos)
    sent = 0
    first = None
    try:
        while publisher.get_subscription_count() < args.wait_subscribers and not stopping:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(args.settle)
        period = 1.0 / args.rate
        start = time.monotonic()
        while not stopping and (args.count is None or sent < args.count):
            # Absolute schedule, so the rate does not drift with the loop's own cost.
            delay = start + sent * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            publisher.publish(sample_message(msg_class, args.seed + sent))
            first = first or time.monotonic()
            sent += 1
        # Give reliable delivery time to finish before the writer goes away.
        time.sleep(0 if stopping else 1.0)
    except ExternalShutdownException:
        pass
    finally:
        elapsed = time.monotonic() - (first or time.monotonic())
        print(f"published {sent} in {elapsed:.6f} s", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
