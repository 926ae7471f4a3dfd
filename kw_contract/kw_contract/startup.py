"""SIGINT while a node process starts: exit code 0 and a clean console, whenever it comes.

A node's modules can take long to load (the sim node loads the walker's compiled kernels, about
10 s when numba has to compile them), and Python's default SIGINT handler would print a traceback
from wherever the import was, or numba would turn the KeyboardInterrupt into an error of its own.
:func:`run_main` loads the node's module with SIGINT ending the process at once, with code 0:
nothing of ROS exists yet, so nothing needs cleaning up. From ``rclpy.init`` on,
:func:`kw_contract.node_support.spin_node` takes over.

This module imports nothing of ROS, so that the window before its handler is as short as the
interpreter's own start.
"""
from __future__ import annotations

import os
import signal
import sys
from importlib import import_module
from types import FrameType
from typing import Optional


def _exit_at_once(signum: int, frame: Optional[FrameType]) -> None:
    """Flush what was printed and end the process with exit code 0."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def run_main(module: str) -> int:
    """Import ``module`` with SIGINT ending the process (exit 0), then return its ``main()``.

    The SIGINT handler stays until ``main`` replaces it (``spin_node`` does, before ``rclpy.init``).
    """
    signal.signal(signal.SIGINT, _exit_at_once)
    return import_module(module).main()
