"""Test-wide set-up: every test process gets a ROS 2 environment of its own.

At import time (before any test module, hence before rclpy, is imported) this
sets, in ``os.environ``:

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: DDS discovery stays on the
  loopback interface (the only network this project may use in tests);
- ``ROS_DOMAIN_ID``: ``CONE_TEST_DOMAIN_ID`` if that is set, otherwise a
  domain derived from the process id; either is made unique among concurrent
  test processes on this machine by an exclusive lock file per domain (a given
  id that another process holds stops the run).

Fixtures:

- ``ros_env``: a copy of that environment, for subprocesses;
- ``ros_process``: a factory that starts a subprocess with that environment
  and always terminates it when the test ends.

The helper :func:`start_ros_process` does the same outside a fixture.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from cone_manipulator.ros.bringup import lock_domain, use_local_ros_environment

import pytest

def _configure_ros_environment() -> None:
    """Loopback discovery and a ROS domain id of this process's own (bringup's locks, shared with demos and benches)."""
    if "rclpy" in sys.modules:  # pragma: no cover - a guard, not a path
        raise RuntimeError("rclpy was imported before test/conftest.py could set the ROS environment")
    os.environ.pop("ROS_DOMAIN_ID", None)       # (the Makefile's, for the demo): each test process its own
    override = os.environ.get("CONE_TEST_DOMAIN_ID")
    if override:
        domain = int(override)
        if not 0 <= domain <= 232:
            raise ValueError(f"CONE_TEST_DOMAIN_ID={override} is not a valid ROS domain id")
        if not lock_domain(domain):     # (a process picking its own id could have taken it)
            raise RuntimeError(f"CONE_TEST_DOMAIN_ID={override}: another test process holds that ROS domain id")
        os.environ["ROS_DOMAIN_ID"] = str(domain)       # (then only checked again, and found held by this one)
    use_local_ros_environment()


_configure_ros_environment()

#: The ROS environment of this test process, for subprocesses.
ROS_ENV: dict[str, str] = dict(os.environ)

#: The repository's root folder.
REPO_ROOT = Path(__file__).resolve().parents[1]
#: The shared conformance vectors (the shared/ folder beside the checkout).
CONFORMANCE_VECTORS = REPO_ROOT.parent / "shared" / "conformance" / "cone_model_v1.json"


def conformance_parts() -> list[dict]:
    """The parts of the shared conformance vectors (the test is skipped when they are not there)."""
    import json

    if not CONFORMANCE_VECTORS.exists():
        pytest.skip(f"conformance vectors not found at {CONFORMANCE_VECTORS} (the shared/ folder beside the checkout)")
    return json.loads(CONFORMANCE_VECTORS.read_text())["parts"]


def pytest_configure(config):
    """Register this project's markers."""
    config.addinivalue_line("markers", "slow: a slow test (tens of seconds or more)")
    config.addinivalue_line("markers", "ros: a test that uses ROS 2 over DDS")


def pytest_report_header(config):
    """Show the ROS environment in pytest's header."""
    return (f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}")


def ros_subprocess_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """Return the environment for a ROS subprocess of this test process."""
    env = dict(ROS_ENV)
    env["PYTHONUNBUFFERED"] = "1"
    if extra:
        env.update(extra)
    return env


def start_ros_process(args, env: dict[str, str] | None = None, **popen_kwargs) -> subprocess.Popen:
    """Start ``args`` with this test process's ROS environment.

    A list whose first item is ``"python"`` runs with this interpreter.
    stdout is a pipe (text) and stderr is merged into it unless overridden;
    a thread reads the pipe (so the child never blocks on a full pipe) and
    collects its lines for :func:`wait_for_line` and :func:`process_output`.
    The process is a session leader, so :func:`stop_process` can end its
    whole process group.
    """
    args = list(args)
    if args and args[0] == "python":
        args[0] = sys.executable
    popen_kwargs.setdefault("stdout", subprocess.PIPE)
    popen_kwargs.setdefault("stderr", subprocess.STDOUT)
    popen_kwargs.setdefault("text", True)
    popen_kwargs.setdefault("cwd", str(REPO_ROOT))
    process = subprocess.Popen(args, env=env if env is not None else ros_subprocess_env(),
                               start_new_session=True, **popen_kwargs)
    process.output_lines = []
    process.output_queue = queue.Queue()
    if process.stdout is not None:
        def pump() -> None:
            for line in process.stdout:
                line = line.rstrip("\n")
                process.output_lines.append(line)
                process.output_queue.put(line)
            process.output_queue.put(None)  # end of output

        process.reader = threading.Thread(target=pump, name=f"output of {args[:3]}", daemon=True)
        process.reader.start()
    return process


def process_output(process: subprocess.Popen) -> str:
    """Return what ``process`` (started by :func:`start_ros_process`) printed so far."""
    return "\n".join(process.output_lines)


def stop_process(process: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """End ``process`` and its process group: SIGINT, then SIGTERM, then SIGKILL.

    Returns the exit status.
    """
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        if process.poll() is not None:
            break
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            break
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            continue
    reader = getattr(process, "reader", None)
    if reader is not None:
        reader.join(timeout=timeout)
    return process.poll()


def wait_for_line(process: subprocess.Popen, expected: str, timeout: float) -> None:
    """Wait until ``process`` (started by :func:`start_ros_process`) prints the line ``expected``.

    Fails the test if the process ends or the line does not come within
    ``timeout`` seconds.
    """
    deadline = time.monotonic() + timeout
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            pytest.fail(f"no line {expected!r} from {process.args} within {timeout} s; "
                        f"output:\n{process_output(process)}")
        try:
            line = process.output_queue.get(timeout=remaining)
        except queue.Empty:
            continue
        if line is None:
            process.wait(timeout=5)
            pytest.fail(f"{process.args} ended (exit status {process.returncode}) before printing "
                        f"{expected!r}; output:\n{process_output(process)}")
        if line == expected:
            return


@pytest.fixture(scope="session")
def ros_env() -> dict[str, str]:
    """The environment (a copy) with which to start ROS subprocesses."""
    return ros_subprocess_env()


@pytest.fixture
def ros_process():
    """Start subprocesses with the test's ROS environment; all end when the test ends."""
    started: list[subprocess.Popen] = []

    def start(args, env: dict[str, str] | None = None, **popen_kwargs) -> subprocess.Popen:
        process = start_ros_process(args, env=env, **popen_kwargs)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        stop_process(process)
