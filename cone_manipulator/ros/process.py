"""A node process's start and stop: stop signals caught first, rclpy without its signal handlers.

rclpy's own handlers shut the context down at once, under the executor's running takes and callbacks: a
subscription's take then fails (seen in the driver as bringup stopped it: pybind11's "Unable to convert call
argument '0' to Python object" from ``take_message``), or the wait set is built on a context no longer valid.
So a node process initialises rclpy with :func:`init`, spins with :func:`spin_until` until a signal sets the
stop event, then ends its own work, destroys its node and shuts rclpy down, in that order.

A node's imports (rclpy, numpy, the core) take a second or more on a loaded machine; a Ctrl-C in that time
would raise KeyboardInterrupt inside them (a traceback, exit status 1). :func:`run_node` (the console scripts
``cone_planner`` and ``cone_driver``, and ``python -m cone_manipulator.ros.process NODE``, which bringup runs)
catches the stop signals before it imports the node's module, and ends with status 0 when one came meanwhile.
This module imports rclpy only when a node initialises it, so that catching comes first. Bringup starts the
nodes with the stop signals blocked, so that even one sent before the interpreter runs this waits for it.
(``python -m cone_manipulator.ros.planner_node`` runs a node too, but catches them only after its imports.)
"""

from __future__ import annotations

import importlib
import re
import signal
import sys
import threading
from typing import TYPE_CHECKING, Callable, Sequence, TypeVar

if TYPE_CHECKING:
    from rclpy.executors import Executor
    from rclpy.node import Node

NodeT = TypeVar("NodeT", bound="Node")

#: How often :func:`spin_until` checks the stop event while nothing arrives, s.
STOP_POLL_PERIOD = 0.05
#: The node executables: name -> module with a ``main(argv) -> int``.
NODE_MODULES: dict[str, str] = {"cone_planner": "cone_manipulator.ros.planner_node",
                                "cone_driver": "cone_manipulator.ros.driver_node"}

#: The signals that stop a node.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_stop = threading.Event()


def catch_stop_signals() -> threading.Event:
    """Make SIGINT and SIGTERM set this process's stop event (instead of raising or ending it); return the event.

    Then unblocks them: bringup starts the nodes with both blocked (:func:`block_stop_signals`), so that one sent
    before this point waits, and comes now.
    """
    for signum in STOP_SIGNALS:
        signal.signal(signum, lambda *_: _stop.set())
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    return _stop


def block_stop_signals() -> None:
    """Block SIGINT and SIGTERM (in a child before exec: the mask survives it) until :func:`catch_stop_signals`."""
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


def init(argv: Sequence[str] | None = None) -> threading.Event:
    """``rclpy.init(argv)`` without rclpy's signal handlers; returns the event that SIGINT and SIGTERM set.

    Raises:
        ValueError: rcl refuses the arguments (a params file it cannot parse), with rcl's reason.
    """
    stop = catch_stop_signals()
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.signals import SignalHandlerOptions
    try:
        rclpy.init(args=list(argv) if argv is not None else None, signal_handler_options=SignalHandlerOptions.NO)
    except rclpy_implementation.RCLError as exc:   # e.g. a params file rcl cannot parse: say so, no traceback
        raise ValueError(f"bad ROS arguments: {rcl_error_reason(exc)}") from None
    return stop


def start_node(argv: Sequence[str] | None, name: str, make_node: Callable[[], NodeT]
               ) -> tuple[threading.Event, NodeT] | None:
    """:func:`init`, then ``make_node()``: the stop event and the node, or None (said on stderr) if either fails.

    A node that cannot start (bad ROS arguments, a parameter the node refuses) says why in one line, without a
    traceback, and leaves rclpy shut down.
    """
    from rclpy.exceptions import ParameterException
    try:
        stop = init(argv)
        return stop, make_node()
    except (ValueError, ParameterException) as exc:
        print(f"{name}: cannot start: {exc}", file=sys.stderr, flush=True)
        import rclpy
        rclpy.try_shutdown()
        return None


def rcl_error_reason(error: Exception) -> str:
    """An ``RCLError``'s text without rcl's prefix and the C source locations it appends (", at /src/x.c:1")."""
    return re.sub(r", at \S+\.c:\d+", "", str(error)).removeprefix("failed to initialize rcl: ")


def spin_until(executor: Executor, stop: threading.Event, poll_period: float = STOP_POLL_PERIOD) -> None:
    """Spin ``executor`` until ``stop`` is set or the context is shut down (checked every ``poll_period`` s)."""
    import rclpy
    while not stop.is_set() and rclpy.ok():
        executor.spin_once(timeout_sec=poll_period)


def serve(argv: Sequence[str] | None, name: str, make_node: Callable[[], NodeT],
          finish: Callable[[NodeT, Executor], int]) -> int:
    """Start the node (:func:`start_node`), spin it until a stop signal, then end it; the exit status.

    ``finish(node, executor)`` ends the node's own work (it may spin the executor meanwhile) and returns the
    exit status; then the executor, the node and rclpy go, in that order. Status 1 if the node cannot start.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    started = start_node(argv, name, make_node)
    if started is None:
        return 1
    stop, node = started
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        spin_until(executor, stop)
    finally:
        status = finish(node, executor)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return status


def run_node(name: str, argv: Sequence[str]) -> int:
    """Run node ``name`` (of :data:`NODE_MODULES`) with command line ``argv``; its exit status.

    The stop signals are caught before the node's module is imported: one that comes meanwhile ends the process
    with status 0 before the node starts. ``-h`` or ``--help`` (before ``--ros-args``) prints the node's usage
    and parameters instead of starting it.
    """
    stop = catch_stop_signals()     # a signal bringup's mask held back comes now
    if stop.is_set():
        return 0
    module = importlib.import_module(NODE_MODULES[name])
    own = list(argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:])
    if "-h" in own or "--help" in own:
        from cone_manipulator.ros.parameters import help_text
        print(help_text(name, module.__doc__.splitlines()[0], module.PARAMETERS))
        return 0
    return 0 if stop.is_set() else module.main(argv)


def planner() -> int:
    """Console script ``cone_planner``."""
    return run_node("cone_planner", sys.argv)


def driver() -> int:
    """Console script ``cone_driver``."""
    return run_node("cone_driver", sys.argv)


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in NODE_MODULES:
        sys.exit(f"usage: python -m cone_manipulator.ros.process {{{','.join(NODE_MODULES)}}} [--ros-args ...]")
    # The nodes import this module by its name: run that module's copy, which they share, not __main__'s.
    entry = importlib.import_module("cone_manipulator.ros.process")
    sys.exit(entry.run_node(sys.argv[1], [sys.argv[0], *sys.argv[2:]]))
