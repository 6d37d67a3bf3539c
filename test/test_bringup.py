"""``cone-manipulator bringup``: it starts both nodes, stops both cleanly on Ctrl-C, and exits naming a node that died.

Bringup runs as a subprocess with the test's ROS environment (conftest.py); a
client node of this process checks that the nodes' services are there.
"""

import os
import re
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from cone_manipulator_msgs.srv import Reorient, ResetSimulation

from conftest import REPO_ROOT, process_output, start_ros_process, stop_process

pytestmark = [pytest.mark.ros, pytest.mark.timeout(100)]

BRINGUP = ["python", "-m", "cone_manipulator.cli", "bringup"]
START_TIMEOUT = 40.0
STOP_TIMEOUT = 20.0


def started_pids(process, timeout: float = START_TIMEOUT) -> dict[str, int]:
    """The node pids bringup reports ("bringup: started NAME (pid N)")."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = dict(re.findall(r"bringup: started (\w+) \(pid (\d+)\)", process_output(process)))
        if len(found) == 2:
            return {name: int(pid) for name, pid in found.items()}
        if process.poll() is not None:
            break
        time.sleep(0.05)
    pytest.fail(f"bringup did not start both nodes:\n{process_output(process)}")


def running(pid: int) -> bool:
    """True while ``pid`` is a live (not zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def wait_exit(process, timeout: float = STOP_TIMEOUT) -> int:
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"bringup did not exit within {timeout} s:\n{process_output(process)}")


@pytest.fixture
def bringup(tmp_path):
    process = start_ros_process(BRINGUP + ["--sim-time", "--real-time-factor", "2", "--log-dir", str(tmp_path)])
    yield process
    stop_process(process)


@pytest.fixture
def client_node():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"bringup_test_{os.getpid()}", context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_bringup_starts_both_nodes_and_ctrl_c_stops_both_cleanly(bringup, client_node, tmp_path):
    pids = started_pids(bringup)
    assert set(pids) == {"cone_planner", "cone_driver"}
    for service_type, name in ((Reorient, "/cone_planner/reorient"), (ResetSimulation, "/cone_driver/reset")):
        client = client_node.create_client(service_type, name)
        assert client.wait_for_service(timeout_sec=START_TIMEOUT), f"{name} missing:\n{process_output(bringup)}"
    assert all(running(pid) for pid in pids.values())

    bringup.send_signal(signal.SIGINT)      # Ctrl-C reaches bringup (the nodes run in sessions of their own)
    status = wait_exit(bringup)
    output = process_output(bringup)
    assert status == 0, output
    assert "bringup: both nodes stopped" in output and "Traceback" not in output
    assert not any(running(pid) for pid in pids.values()), output
    # The nodes' output went to the log folder, and bringup said where.
    assert str(tmp_path) in output
    assert "ready" in (tmp_path / "cone_planner.log").read_text()
    assert "sim backend" in (tmp_path / "cone_driver.log").read_text()


def test_a_node_dying_stops_the_other_and_bringup_exits_nonzero_naming_it(bringup):
    pids = started_pids(bringup)
    time.sleep(2.0)     # let both get going
    os.kill(pids["cone_driver"], signal.SIGKILL)
    status = wait_exit(bringup)
    output = process_output(bringup)
    assert status != 0
    assert re.search(r"bringup: cone_driver exited \(status -9 \(SIGKILL\)\); stopped cone_planner", output), output
    assert not running(pids["cone_planner"]), output


def test_sigterm_stops_both_cleanly(bringup):
    pids = started_pids(bringup)
    time.sleep(2.0)
    bringup.send_signal(signal.SIGTERM)
    assert wait_exit(bringup) == 0, process_output(bringup)
    assert not any(running(pid) for pid in pids.values())


def test_ctrl_c_while_the_nodes_start_stops_both_cleanly(bringup):
    # Sent as soon as bringup has started them: the nodes are starting their interpreters or importing rclpy,
    # numpy and the core, and the signal must neither end them nor raise in those imports.
    pids = started_pids(bringup)
    bringup.send_signal(signal.SIGINT)
    status = wait_exit(bringup)
    output = process_output(bringup)
    assert status == 0, output
    assert "bringup: both nodes stopped" in output and "Traceback" not in output
    assert not any(running(pid) for pid in pids.values()), output


def test_bad_options_are_refused_before_anything_starts():
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "bringup", "--real-time-factor", "0"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "--real-time-factor needs --sim-time" in result.stderr and "started" not in result.stdout


def test_reorient_without_a_planner_says_the_service_is_not_available(ros_env):
    # Nothing runs in this test process's ROS domain here.
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "reorient", "--part", "example",
                             "--from", "0/left", "--to", "1/left", "--timeout", "1"],
                            capture_output=True, text=True, timeout=60, env=ros_env)
    assert result.returncode == 3, result.stderr
    assert "/cone_planner/reorient is not available after 1 s" in result.stderr


def test_reorient_refuses_a_bad_namespace_before_calling(ros_env):
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "reorient", "--namespace", "a b",
                             "--part", "example", "--from", "0/left", "--to", "1/left", "--timeout", "1"],
                            capture_output=True, text=True, timeout=60, env=ros_env)
    assert result.returncode == 2, result.stderr
    assert "--namespace: Invalid namespace" in result.stderr and "Traceback" not in result.stderr


PLANNER_SECTION = "cone_planner:\n  ros__parameters:\n    settle_time: 0.8\n"
DRIVER_SECTION = "cone_driver:\n  ros__parameters:\n    friction: 0.19\n"


@pytest.mark.parametrize("text, reason", [
    ("cone_planner:\n  phi_min: 0.5\n" + DRIVER_SECTION, "section 'cone_planner' must hold exactly 'ros__parameters:'"),
    ("[1, 2\n", "not valid YAML: expected ',' or ']'"),
    (PLANNER_SECTION + "    max_velocty: [0.5, 0.5]\n" + DRIVER_SECTION,
     "cone_planner: unknown parameter 'max_velocty', which the node would ignore (did you mean 'max_velocity'?)"),
    (PLANNER_SECTION + DRIVER_SECTION + "    phi_min: 1\n",
     "section 'cone_driver': phi_min must be a float, got an integer 1 (write 1.0, not 1)"),
    (PLANNER_SECTION, "no section for cone_driver"),
    (PLANNER_SECTION + DRIVER_SECTION + "other_node:\n  x: 1\n",
     "refused by rcl: Couldn't parse params file: '--params-file {params}'. Error: Cannot have a value before "
     "ros__parameters at line 8\n"),
], ids=["no ros__parameters", "not YAML", "unknown name", "wrong type", "missing node section", "refused by rcl"])
def test_a_bad_params_file_is_refused_before_anything_starts_saying_what_is_wrong(tmp_path, ros_env, text, reason):
    """The nodes printed rclpy tracebacks (or silently ignored the parameter, or ran on defaults); bringup exited 1."""
    params = tmp_path / "params.yaml"
    params.write_text(text)
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "bringup", "--params", str(params),
                             "--log-dir", str(tmp_path / "logs")], capture_output=True, text=True, timeout=60,
                            env=ros_env)
    assert result.returncode == 2, result.stdout + result.stderr
    assert f"cone-manipulator bringup: params file {params}: " in result.stderr
    assert reason.format(params=params) in result.stderr
    assert "Traceback" not in result.stderr and "started" not in result.stdout


def test_a_missing_params_file_is_refused(tmp_path):
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "bringup", "--params",
                             str(tmp_path / "none.yaml")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and f"params file {tmp_path / 'none.yaml'} does not exist" in result.stderr
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "bringup", "--params", str(tmp_path)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and f"params file {tmp_path} is not a file" in result.stderr   # "does not exist"


def test_a_log_folder_that_cannot_be_made_is_refused_before_the_nodes_start(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "bringup", "--log-dir",
                             str(blocker / "logs")], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr          # was a NotADirectoryError traceback
    assert f"cone-manipulator bringup: cannot make the log folder {blocker / 'logs'}" in result.stderr
    assert "Traceback" not in result.stderr and "started" not in result.stdout


def test_the_backend_is_the_params_files_unless_the_command_line_says_otherwise(tmp_path, ros_env):
    """bringup passed backend:=sim by default, which overrode a params file's backend: ros2_control."""
    params = tmp_path / "robot.yaml"
    params.write_text((REPO_ROOT / "config" / "cone_manipulator.yaml").read_text().replace(
        "    backend: sim\n", "    backend: ros2_control\n"))
    for options, backend in (([], "ros2_control"), (["--backend", "sim"], "sim")):
        process = start_ros_process(BRINGUP + ["--params", str(params), "--log-dir", str(tmp_path / backend),
                                               *options])
        try:
            started_pids(process)
            assert f"bringup: params {params}, backend {backend}; " in process_output(process)
        finally:
            stop_process(process)
    result = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "bringup", "--params", str(params),
                             "--sim-time", "--real-time-factor", "2"], capture_output=True, text=True, timeout=60,
                            env=ros_env)
    assert result.returncode == 2 and "--real-time-factor needs --sim-time (or use_sim_time: true" in result.stderr


def test_a_params_file_with_sim_time_for_the_driver_takes_a_real_time_factor(tmp_path):
    """--real-time-factor was refused unless --sim-time was given, also when the params file's driver section set
    use_sim_time itself."""
    params = tmp_path / "sim_time.yaml"
    params.write_text((REPO_ROOT / "config" / "cone_manipulator.yaml").read_text().replace(
        "    backend: sim\n", "    backend: sim\n    use_sim_time: true\n"))
    process = start_ros_process(BRINGUP + ["--params", str(params), "--real-time-factor", "0", "--log-dir",
                                           str(tmp_path / "logs")])
    try:
        started_pids(process)
        assert f"bringup: params {params}, backend sim, sim time; " in process_output(process)
    finally:
        stop_process(process)
