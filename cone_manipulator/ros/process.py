"""A node process's start and stop: rclpy without its signal handlers; SIGINT and SIGTERM end the spin loop.

rclpy's own handlers shut the context down at once, under the executor's running takes and callbacks: a
subscription's take then fails (seen in the driver as bringup stopped it: pybind11's "Unable to convert call
argument '0' to Python object" from ``take_message``), or the wait set is built on a context no longer valid.
So a node process initialises rclpy with :func:`init`, spins with :func:`spin_until` until a signal sets the
stop event, then ends its own work, destroys its node and shuts rclpy down, in that order.
"""

from __future__ import annotations

import signal
import threading
from typing import Sequence

import rclpy
from rclpy.executors import Executor
from rclpy.signals import SignalHandlerOptions

#: How often :func:`spin_until` checks the stop event while nothing arrives, s.
STOP_POLL_PERIOD = 0.05


def init(argv: Sequence[str] | None = None) -> threading.Event:
    """``rclpy.init(argv)`` without rclpy's signal handlers; returns the event that SIGINT and SIGTERM set."""
    rclpy.init(args=list(argv) if argv is not None else None, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


def spin_until(executor: Executor, stop: threading.Event, poll_period: float = STOP_POLL_PERIOD) -> None:
    """Spin ``executor`` until ``stop`` is set or the context is shut down (checked every ``poll_period`` s)."""
    while not stop.is_set() and rclpy.ok():
        executor.spin_once(timeout_sec=poll_period)
