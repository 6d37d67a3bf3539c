"""``cone-manipulator bringup``: start the planner and the driver together, watch them, stop them together.

What ``ros2 launch`` would do, without launch (not on PyPI): each node runs as
a subprocess (``python -m cone_manipulator.ros.process cone_planner`` and
``... cone_driver``, which catch Ctrl-C before their imports) with ``--ros-args --params-file FILE`` and the overrides
of the command line. Their output is copied, line by line and prefixed with
the node's name, to this terminal and to ``<log dir>/<node>.log``; ROS's own
log files go to the same folder (``ROS_LOG_DIR``).

If one node exits, the other is stopped and bringup exits with status 1,
naming the node that died. Ctrl-C (SIGINT) or SIGTERM stops both: SIGINT to
each, then SIGTERM and SIGKILL to whatever is still running after
``--stop-timeout`` seconds; the exit status is 0 when both ended cleanly.
The nodes run in sessions of their own, so only bringup's forwarded signal
reaches them, and they get SIGTERM if bringup itself is killed.

The ROS environment (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``) is
passed on unchanged.

Before anything starts, the params file is checked for both nodes
(:mod:`cone_manipulator.ros.params_file`, then rcl's own parse): a file that is
not in the ROS params-file format, lacks a node's section, or has a parameter
the nodes do not declare or a value of the wrong type or range is refused with
what is wrong, exit status 2 (as for bad options); sections for other nodes are
a warning. The driver's backend is the params file's unless ``--backend`` says
otherwise.
"""

from __future__ import annotations

import argparse
import ctypes
import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Sequence

from cone_manipulator.plan_command import default_params_file
from cone_manipulator.ros import process
from cone_manipulator.core.params_file import load_document, node_parameters
from cone_manipulator.ros.params_file import ParamsFileCheck, params_file_problems

#: Values of ``--backend`` (the driver's ``backend`` parameter).
BACKENDS = ("sim", "ros2_control")
#: Seconds between two checks of the nodes.
WATCH_PERIOD = 0.1
#: After SIGTERM, wait this long before SIGKILL, s.
KILL_TIMEOUT = 3.0

_PR_SET_PDEATHSIG = 1

#: Lock files by which the test runs (test/conftest.py), demos and benchmarks on this machine claim ROS domain
#: ids, so that they never share one: domain_<id>.lock, held (flock) for the life of the process.
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "cone_manipulator_test_domains"
#: Domain ids claimed that way (Fast DDS: ids up to 101 are safe on Linux).
DOMAIN_ID_MIN, DOMAIN_ID_MAX = 1, 100
_DOMAIN_LOCKS: list[IO[str]] = []   # held open for the life of the process


def lock_domain(domain: int) -> bool:
    """Take the lock of ``domain`` (kept for the life of the process); False when another process holds it."""
    DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
    handle = open(DOMAIN_LOCK_DIR / f"domain_{domain}.lock", "w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return False
    _DOMAIN_LOCKS.append(handle)
    return True


def use_local_ros_environment() -> str:
    """Keep this process's ROS traffic (and its children's) on this machine, in a domain no other run uses.

    Sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, drops ``ROS_STATIC_PEERS`` and, unless
    ``ROS_DOMAIN_ID`` is set, claims a free domain id (see :data:`DOMAIN_LOCK_DIR`). Call it before
    ``rclpy.init``. Returns a description of the environment, with a warning when the given domain
    is in use by another run on this machine.
    """
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    given = os.environ.get("ROS_DOMAIN_ID", "").strip()
    note = ""
    if given:
        if given.isdigit() and DOMAIN_ID_MIN <= int(given) <= DOMAIN_ID_MAX and not lock_domain(int(given)):
            note = " (WARNING: another test, demo or benchmark on this machine uses this domain too)"
    else:
        span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
        domain = next((DOMAIN_ID_MIN + (os.getpid() + k) % span for k in range(span)
                       if lock_domain(DOMAIN_ID_MIN + (os.getpid() + k) % span)), None)
        if domain is None:
            raise RuntimeError(f"every ROS domain id {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} is in use on this machine; "
                               f"set ROS_DOMAIN_ID")
        os.environ["ROS_DOMAIN_ID"] = str(domain)
    return f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}{note}, discovery on localhost only"


def _prepare_node_process() -> None:
    """In the child before exec: the stop signals blocked until the node catches them; SIGTERM when bringup dies.

    The SIGTERM on bringup's death (Linux) makes sure no node outlives it.
    """
    process.block_stop_signals()
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the signal forwarding still stops the nodes
        pass


def default_log_root() -> Path:
    """Where ROS keeps logs: ``ROS_LOG_DIR``, else ``ROS_HOME/log``, else ``~/.ros/log``."""
    if os.environ.get("ROS_LOG_DIR"):
        return Path(os.environ["ROS_LOG_DIR"])
    return Path(os.environ.get("ROS_HOME", Path.home() / ".ros")) / "log"


def node_commands(params: Path, backend: str, sim_time: bool, real_time_factor: float | None
                  ) -> dict[str, list[str]]:
    """The command line of each node (name -> argv)."""
    common = ["--ros-args", "--params-file", str(params)]
    if sim_time:
        common += ["-p", "use_sim_time:=true"]
    driver = ["-p", f"backend:={backend}"]
    if real_time_factor is not None:
        driver += ["-p", f"real_time_factor:={float(real_time_factor)!r}"]
    extra = {"cone_planner": [], "cone_driver": driver}
    return {name: [sys.executable, "-m", "cone_manipulator.ros.process", name, *common, *extra[name]]
            for name in process.NODE_MODULES}


@dataclass
class NodeProcess:
    """A running node: its process, log file and the thread that copies its output (to the terminal if ``echo``)."""

    name: str
    process: subprocess.Popen
    log: IO[str]
    echo: bool = True
    pump: threading.Thread = field(init=False)

    def __post_init__(self) -> None:
        """Start copying the node's output."""
        self.pump = threading.Thread(target=self._copy_output, name=f"output of {self.name}", daemon=True)
        self.pump.start()

    def _copy_output(self) -> None:
        for line in self.process.stdout:
            self.log.write(line)
            self.log.flush()
            if self.echo:
                sys.stdout.write(f"[{self.name}] {line}")
                sys.stdout.flush()

    def signal(self, signum: int) -> None:
        """Send ``signum`` if the process still runs."""
        if self.process.poll() is None:
            try:
                self.process.send_signal(signum)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        """After the process ended: finish copying and close the log."""
        self.pump.join(timeout=5.0)
        self.log.close()


class Supervisor:
    """Starts the nodes, watches them, and stops them all when one dies or a stop is asked for."""

    def __init__(self, commands: dict[str, list[str]], log_dir: Path, stop_timeout: float, echo: bool = True) -> None:
        """Remember what to start (the nodes get this process's environment); nothing runs yet."""
        self.commands = commands
        self.log_dir = log_dir
        self.stop_timeout = stop_timeout
        self.echo = echo
        self.nodes: list[NodeProcess] = []
        self.stop_requested = threading.Event()
        self._signals = 0

    def request_stop(self, signum: int, frame=None) -> None:
        """Signal handler: the first signal stops the nodes gently, a second one with SIGTERM at once."""
        self._signals += 1
        self.stop_requested.set()
        if self._signals > 1:
            for node in self.nodes:
                node.signal(signal.SIGTERM)

    def start(self) -> None:
        """Start every node, its output going to this terminal and its log file."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, PYTHONUNBUFFERED="1", ROS_LOG_DIR=str(self.log_dir))
        for name, argv in self.commands.items():
            log = open(self.log_dir / f"{name}.log", "w", encoding="utf-8")
            process = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, text=True, start_new_session=True,
                                       preexec_fn=_prepare_node_process)
            self.nodes.append(NodeProcess(name, process, log, self.echo))
            if self.echo:
                print(f"bringup: started {name} (pid {process.pid})", flush=True)

    def watch(self) -> NodeProcess | None:
        """Wait until a stop is requested (None) or a node exits (that node)."""
        while not self.stop_requested.wait(WATCH_PERIOD):
            for node in self.nodes:
                if node.process.poll() is not None:
                    return node
        return None

    def stop(self) -> list[str]:
        """Stop every node (SIGINT, then SIGTERM, then SIGKILL); the problems seen, empty when all is clean."""
        problems: list[str] = []
        for signum, timeout in ((signal.SIGINT, self.stop_timeout), (signal.SIGTERM, KILL_TIMEOUT),
                                (signal.SIGKILL, KILL_TIMEOUT)):
            running = [node for node in self.nodes if node.process.poll() is None]
            if not running:
                break
            if signum != signal.SIGINT:
                names = ", ".join(node.name for node in running)
                problems.append(f"{names} still running after the previous signal: sent {signal.Signals(signum).name}")
            for node in running:
                node.signal(signum)
            deadline = time.monotonic() + timeout
            for node in running:
                try:
                    node.process.wait(timeout=max(deadline - time.monotonic(), 0.0))
                except subprocess.TimeoutExpired:
                    pass
        for node in self.nodes:
            node.close()
            status = node.process.returncode
            if status not in (0, None):
                problems.append(f"{node.name} exited with status {_describe_status(status)}")
        return problems


def _describe_status(status: int) -> str:
    """``3``, or ``-9 (SIGKILL)`` for a process ended by a signal."""
    if status < 0:
        try:
            return f"{status} ({signal.Signals(-status).name})"
        except ValueError:
            pass
    return str(status)


def check_params_file(params: Path) -> ParamsFileCheck:
    """What is wrong with ``params`` for the two nodes (:func:`params_file_problems`), and then what rcl refuses.

    rcl's own parse (a throwaway context, which starts no DDS participant) is the last word on the format.
    """
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation

    from cone_manipulator.ros.driver_node import PARAMETERS as DRIVER_PARAMETERS
    from cone_manipulator.ros.planner_node import PARAMETERS as PLANNER_PARAMETERS

    check = params_file_problems(params, {"cone_planner": PLANNER_PARAMETERS, "cone_driver": DRIVER_PARAMETERS})
    if check.problems:
        return check
    context = rclpy.Context()
    try:
        context.init(["bringup", "--ros-args", "--params-file", str(params)], initialize_logging=False)
    except rclpy_implementation.RCLError as exc:
        return ParamsFileCheck([f"refused by rcl: {process.rcl_error_reason(exc)}"], check.warnings)
    context.try_shutdown()
    return check


def cli_main(argv: Sequence[str]) -> int:
    """Run both nodes until Ctrl-C, SIGTERM or one of them exits; 0 only after a clean stop on request."""
    parser = argparse.ArgumentParser(prog="cone-manipulator bringup", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--params", type=Path, default=None,
                        help="ROS params file of both nodes (default: the package's config/cone_manipulator.yaml)")
    parser.add_argument("--backend", choices=BACKENDS, default=None,
                        help="the driver's backend: the simulated rig or a ros2_control controller (default: the "
                             "params file's, else sim)")
    parser.add_argument("--sim-time", action="store_true",
                        help="use_sim_time for both nodes (the sim driver publishes /clock)")
    parser.add_argument("--real-time-factor", type=float, default=None, metavar="X",
                        help="with --sim-time and the sim backend: sim seconds per wall second, 0 as fast as "
                             "possible (default: the params file's)")
    parser.add_argument("--log-dir", type=Path, default=None,
                        help="folder for the nodes' logs (default: a new folder under ROS_LOG_DIR or ~/.ros/log)")
    parser.add_argument("--stop-timeout", type=float, default=10.0, metavar="S",
                        help="on stop, wait this long after SIGINT before SIGTERM (default 10)")
    args = parser.parse_args(list(argv))
    params = args.params or default_params_file()
    problem = None
    if not params.is_file():
        problem = f"params file {params} {'is not a file' if params.exists() else 'does not exist'}"
    elif args.real_time_factor is not None and not 0.0 <= args.real_time_factor <= 1000.0:
        problem = f"--real-time-factor must be between 0 and 1000, got {args.real_time_factor}"
    elif not args.stop_timeout >= 0.0:
        problem = f"--stop-timeout must be >= 0, got {args.stop_timeout}"
    if problem:
        print(f"cone-manipulator bringup: {problem}", file=sys.stderr)
        return 2
    check = check_params_file(params)
    for warning in check.warnings:
        print(f"bringup: params file {params}: warning: {warning}", file=sys.stderr, flush=True)
    if check.problems:
        print("\n".join(f"cone-manipulator bringup: params file {params}: {problem}" for problem in check.problems),
              file=sys.stderr)
        return 2
    driver_parameters = node_parameters(load_document(params.read_text(encoding="utf-8")), "cone_driver") or {}
    backend = args.backend or driver_parameters.get("backend", "sim")
    sim_time = args.sim_time or driver_parameters.get("use_sim_time") is True      # the driver's own, from the file
    if args.real_time_factor is not None and not (sim_time and backend == "sim"):
        print("cone-manipulator bringup: --real-time-factor needs --sim-time (or use_sim_time: true in the params "
              "file's driver section) and the sim backend (in real time the rig runs at 1x)", file=sys.stderr)
        return 2
    log_dir = args.log_dir or default_log_root() / f"cone_manipulator_bringup_{time.strftime('%Y%m%d-%H%M%S')}_" \
                                                   f"{os.getpid()}"
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"cone-manipulator bringup: cannot make the log folder {log_dir}: {exc}", file=sys.stderr)
        return 2
    supervisor = Supervisor(node_commands(params.resolve(), backend, args.sim_time, args.real_time_factor),
                            log_dir, args.stop_timeout)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, supervisor.request_stop)
    print(f"bringup: params {params}, backend {backend}{', sim time' if sim_time else ''}; "
          f"logs in {log_dir}", flush=True)
    try:
        supervisor.start()
        print("bringup: running; Ctrl-C stops both nodes", flush=True)
        died = supervisor.watch()
    finally:
        if supervisor.stop_requested.is_set():
            print("bringup: stopping the nodes", flush=True)
        problems = supervisor.stop()
    if died is not None:
        others = [node.name for node in supervisor.nodes if node is not died]
        print(f"bringup: {died.name} exited (status {_describe_status(died.process.returncode)}); "
              f"stopped {', '.join(others)}. See {log_dir / (died.name + '.log')}", file=sys.stderr, flush=True)
        return 1
    if problems:
        print(f"bringup: stopped, but not cleanly: {'; '.join(problems)}", file=sys.stderr, flush=True)
        return 1
    print("bringup: both nodes stopped", flush=True)
    return 0
