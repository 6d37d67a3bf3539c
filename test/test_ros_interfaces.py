"""End-to-end tests of the cone_manipulator_msgs interfaces over real DDS.

A stub node (``cone_manipulator.ros.stub_reorient_server``) runs in a separate
process with the test's ROS environment (see conftest.py); this process calls
its service and subscribes to the ObjectState it publishes.
"""

import math
import os
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from cone_manipulator_msgs.action import ReorientPart
from cone_manipulator_msgs.msg import (
    ConeConfiguration,
    DeviceLimits,
    ObjectState,
    PartGeometry,
    PlanStep,
    RestState,
    TransitionArc,
)
from cone_manipulator_msgs.srv import GetTransitionGraph, Reorient
from cone_manipulator.ros import bringup
import conftest
from conftest import process_output, stop_process, wait_for_line

pytestmark = [pytest.mark.ros, pytest.mark.timeout(90)]

STUB = ["python", "-m", "cone_manipulator.ros.stub_reorient_server"]

#: Seconds to wait for a subprocess to come up, for discovery, for an answer.
START_TIMEOUT = 30.0
DISCOVERY_TIMEOUT = 20.0
ANSWER_TIMEOUT = 10.0


@pytest.fixture
def node():
    """A node of this test process, in a context of its own."""
    context = rclpy.Context()
    rclpy.init(context=context)
    test_node = rclpy.create_node(f"test_client_{os.getpid()}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(test_node)
    test_node.executor_for_test = executor
    try:
        yield test_node
    finally:
        executor.shutdown()
        test_node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_interface_constants():
    """The constants keep the values of interface version 1."""
    assert (RestState.LEFT, RestState.RIGHT) == (0, 1)
    assert (ObjectState.SOURCE_MODEL, ObjectState.SOURCE_SIMULATION, ObjectState.SOURCE_SENSOR) == (0, 1, 2)
    motions = ["TILT_UP", "TILT_DOWN", "OPEN", "CLOSE", "STABLE_MOVE"]
    for cls in (PlanStep, TransitionArc):
        assert [getattr(cls, name) for name in motions] == [0, 1, 2, 3, 4]
    codes = ["OK", "INVALID_PART", "INVALID_START", "INVALID_GOAL", "UNREACHABLE", "OUT_OF_LIMITS", "BUSY",
             "EXECUTION_FAILED", "TIMEOUT", "INVALID_REQUEST", "CANCELED"]
    for cls in (Reorient.Response, ReorientPart.Result):
        assert [getattr(cls, name) for name in codes] == list(range(11))
    for name in ("OK", "INVALID_PART", "OUT_OF_LIMITS", "INVALID_REQUEST"):
        assert getattr(GetTransitionGraph.Response, name) == getattr(Reorient.Response, name)
    objectives = ["OBJECTIVE_DEFAULT", "OBJECTIVE_MOST_ROBUST", "OBJECTIVE_FEWEST_TRANSITIONS",
                  "OBJECTIVE_SHORTEST_MOTION"]
    for cls in (Reorient.Request, ReorientPart.Goal):
        assert [getattr(cls, name) for name in objectives] == [0, 1, 2, 3]


def test_action_goal_mirrors_service_request():
    """ReorientPart's goal is Reorient's request minus ``execute``; its result is the response."""
    request_fields = set(Reorient.Request.get_fields_and_field_types())
    assert set(ReorientPart.Goal.get_fields_and_field_types()) == request_fields - {"execute"}
    assert ReorientPart.Result.get_fields_and_field_types() == Reorient.Response.get_fields_and_field_types()
    assert set(ReorientPart.Feedback.get_fields_and_field_types()) == {
        "step_index", "step_count", "predicted_state", "observed_state"}
    assert set(DeviceLimits.get_fields_and_field_types()) == {
        "use_defaults", "phi_min", "phi_max", "beta_min", "beta_max", "palm_length", "forbid_hinge_crossing"}
    assert set(ConeConfiguration.get_fields_and_field_types()) == {"phi", "beta"}


def _field_comments(path, section: int = 0) -> dict[str, str]:
    """The comment block above each field of a section (0: the request or goal) of an interface file."""
    comments, block = {}, []
    for line in (conftest.REPO_ROOT / "msg_defs" / path).read_text().split("---\n")[section].splitlines():
        line = line.strip()
        if line.startswith("#"):
            block.append(line)
        elif not line:
            block = []
        elif "=" not in line.split("#")[0]:     # a field, not a constant
            comments[line.split()[1]] = "\n".join(block)
            block = []
    return comments


def test_action_goal_fields_say_what_the_request_fields_say():
    """A goal field means what the request field means: the action's start_configuration said only 'Cone
    configuration at the start', not that (0, 0) is the measured joints nor that a given one must be where the
    device is; start_flat_position did not say that the plan does not depend on it."""
    request, goal = _field_comments("srv/Reorient.srv"), _field_comments("action/ReorientPart.action")
    assert set(goal) == set(request) - {"execute"}
    for name, comment in goal.items():
        assert comment == request[name], name
    assert "Executing: the plan starts at the measured joints" in goal["start_configuration"]
    assert "the plan does not depend on it" in goal["start_flat_position"]


def _spin_until(node, predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        node.executor_for_test.spin_once(timeout_sec=0.1)
    return True


def test_reorient_command_refuses_a_nan_goal_theta_as_bad_input(capsys):
    from cone_manipulator.ros.reorient_command import cli_main

    with pytest.raises(SystemExit) as stopped:      # before any ROS call: was sent, and refused by the node (1)
        cli_main(["--part", "example", "--from", "0/left", "--to", "1/left", "--goal-theta", "nan"])
    assert stopped.value.code == 2 and "--goal-theta: must be a finite number, got 'nan'" in capsys.readouterr().err


def test_reorient_service_across_processes(node, ros_process):
    """A client here calls the stub's Reorient service in another process."""
    service = f"/cone_test_{os.getpid()}/reorient"
    server = ros_process(STUB + ["--service", service])
    wait_for_line(server, "READY", START_TIMEOUT)

    client = node.create_client(Reorient, service)
    assert client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT), "Reorient service not discovered"

    request = Reorient.Request()
    request.part = PartGeometry(name="rectangle_2to1")
    request.start = RestState(edge_index=0, edge_normal_angle=-math.pi / 2, palm=RestState.LEFT, theta=0.1)
    request.goal = RestState(edge_index=1, edge_normal_angle=0.0, palm=RestState.RIGHT)
    request.start_configuration = ConeConfiguration(phi=math.pi / 3, beta=0.0)
    request.objective = Reorient.Request.OBJECTIVE_MOST_ROBUST
    request.mu_max = 0.2
    future = client.call_async(request)
    assert _spin_until(node, future.done, ANSWER_TIMEOUT), "no answer from the Reorient service"

    response = future.result()
    assert response.success is False
    assert response.error_code == Reorient.Response.INVALID_REQUEST
    assert response.message == "not implemented"
    assert response.executed is False
    assert len(response.steps) == 0
    node.destroy_client(client)

    assert stop_process(server) == 0, f"the stub did not exit cleanly on SIGINT:\n{process_output(server)}"


def test_object_state_across_processes(node, ros_process):
    """ObjectState published in another process arrives here with its field values."""
    topic = f"/cone_test_{os.getpid()}/object_state"
    publisher = ros_process(STUB + ["--service", f"/cone_test_{os.getpid()}/unused", "--object-state-topic", topic,
                                    "--rate", "20"])
    wait_for_line(publisher, "READY", START_TIMEOUT)

    received: list = []
    node.create_subscription(ObjectState, topic, received.append, 10)
    assert _spin_until(node, lambda: len(received) >= 2, DISCOVERY_TIMEOUT), "no ObjectState received"

    state = received[-1]
    assert state.header.frame_id == "world"
    assert state.header.stamp.sec > 0
    assert state.source == ObjectState.SOURCE_SIMULATION
    assert (state.x, state.y, state.theta) == (0.0125, -0.25, 1.25)
    assert (state.left_palm_contact, state.right_palm_contact) == (True, False)
    assert state.at_rest is True
    assert state.has_rest_state is True
    assert state.rest_state.edge_index == 2
    assert state.rest_state.edge_normal_angle == -1.5
    assert state.rest_state.palm == RestState.RIGHT
    assert state.rest_state.theta == 1.25
    assert state.lost is False

    assert stop_process(publisher) == 0, f"the stub did not exit cleanly on SIGINT:\n{process_output(publisher)}"


def test_environment_is_local(ros_env):
    """Subprocesses get loopback-only discovery and this process's domain id."""
    assert ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert ros_env["ROS_DOMAIN_ID"] == os.environ["ROS_DOMAIN_ID"]
    assert 0 <= int(ros_env["ROS_DOMAIN_ID"]) <= 232
    assert len(bringup._DOMAIN_LOCKS) <= 1, "conftest.py was imported twice and claimed two domains"


def test_other_domain_is_not_heard(node, ros_process, ros_env):
    """A publisher in another ROS domain is not received: the domain id reaches the processes."""
    topic = f"/cone_test_{os.getpid()}/other_domain_state"
    other_domain = dict(ros_env, ROS_DOMAIN_ID=str((int(ros_env["ROS_DOMAIN_ID"]) + 50) % 101))
    publisher = ros_process(STUB + ["--service", f"/cone_test_{os.getpid()}/unused2", "--object-state-topic", topic,
                                    "--rate", "20"], env=other_domain)
    wait_for_line(publisher, "READY", START_TIMEOUT)
    received: list = []
    node.create_subscription(ObjectState, topic, received.append, 10)
    assert not _spin_until(node, lambda: len(received) > 0, 2.0), "heard a publisher of another ROS domain"
