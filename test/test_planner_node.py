"""End-to-end tests of the ``cone_planner`` node over real DDS (loopback).

One planner node runs in a subprocess for the whole module (with the
project's parameters file and a short ``driver_timeout``); this process talks
to it as a client would. Without a driver running, execution requests must
time out (and a second one meanwhile be BUSY). The tests at the end of the
file (``END TO END``) also start the real ``cone_driver`` (sim backend).
"""

import contextlib
import math
import os
import subprocess
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus
from action_msgs.srv import CancelGoal
from geometry_msgs.msg import Point32
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rcl_interfaces.srv import SetParameters
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from cone_manipulator.core.params_file import load_document, node_parameters
from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm, flat_palm_beta
from cone_manipulator.core.graph import build_transition_graph
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import Planner, PlannerSettings, PlanRequest
from cone_manipulator.core.trajectory import STOP_DECELERATION, JointTrajectory
from cone_manipulator.core.tracker import PATH_TOLERANCE, VELOCITY_TOLERANCE, replay
from cone_manipulator.ros import driver_node, planner_node
from cone_manipulator.ros.conversions import joint_trajectory_from_msg, trajectory_from_msg
from cone_manipulator.ros.planner_node import CachedPlanner
from cone_manipulator_msgs.action import ReorientPart
from cone_manipulator_msgs.msg import ObjectState, PlanStep, RestState
from cone_manipulator_msgs.srv import GetTransitionGraph, Reorient, ResetSimulation
from conftest import REPO_ROOT, ROS_ENV, process_output, start_ros_process, stop_process

pytestmark = [pytest.mark.ros, pytest.mark.timeout(90)]

CONFIG = REPO_ROOT / "config" / "cone_manipulator.yaml"
PLANNER = ["python", "-m", "cone_manipulator.ros.planner_node", "--ros-args", "--params-file", str(CONFIG)]
DRIVER = ["python", "-m", "cone_manipulator.ros.driver_node", "--ros-args", "--params-file", str(CONFIG)]
DRIVER_TIMEOUT = 2.0      # the module's planner: wait this long for joint states
DRIVER_MATCH_TIMEOUT = 15.0      # the same, while a driver started by a test runs (see the driver fixture)
PARAMETERS = node_parameters(load_document(CONFIG.read_text()), "cone_planner")
SETTINGS = PlannerSettings.from_params_file(CONFIG)
PARTS = load_parts_library()
START_TIMEOUT = 30.0
ANSWER_TIMEOUT = 20.0
CODES = Reorient.Response


class Client:
    """A node of this test process (own context, spun in a thread) that calls the planner and records topics."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"planner_test_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.reorient = self.node.create_client(Reorient, "/cone_planner/reorient")
        self.graph = self.node.create_client(GetTransitionGraph, "/cone_planner/get_transition_graph")
        self.parameters = self.node.create_client(SetParameters, "/cone_planner/set_parameters")
        self.action = ActionClient(self.node, ReorientPart, "/cone_planner/reorient_part")
        self.estimates: list[tuple[float, ObjectState]] = []
        self.joint_states: list[JointState] = []
        self.node.create_subscription(ObjectState, "/cone_planner/object_state_estimate",
                                      lambda msg: self.estimates.append((time.monotonic(), msg)), 50)
        self.node.create_subscription(JointState, "/joint_states", self.joint_states.append, 50)
        self.thread = threading.Thread(target=self.executor.spin, name="planner test client", daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    @staticmethod
    def wait(future, what: str, timeout: float = ANSWER_TIMEOUT, process=None):
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                output = f"\nplanner output:\n{process_output(process)}" if process is not None else ""
                pytest.fail(f"no {what} within {timeout} s{output}")
            time.sleep(0.01)
        return future.result()

    def call(self, request: Reorient.Request, timeout: float = ANSWER_TIMEOUT, process=None) -> Reorient.Response:
        return self.wait(self.reorient.call_async(request), "Reorient answer", timeout, process)

    def get_graph(self, request: GetTransitionGraph.Request) -> GetTransitionGraph.Response:
        return self.wait(self.graph.call_async(request), "GetTransitionGraph answer")

    def set_parameters(self, **values):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()
                                                    for name, value in values.items()])
        return self.wait(self.parameters.call_async(request), "SetParameters answer").results


@pytest.fixture(scope="module")
def planner():
    process = start_ros_process(PLANNER + ["-p", f"driver_timeout:={DRIVER_TIMEOUT}"])
    yield process
    status = stop_process(process)
    output = process_output(process)
    assert status == 0 and "Traceback" not in output and "never retrieved" not in output, output


@pytest.fixture(scope="module")
def client(planner):
    test_client = Client()
    for service in (test_client.reorient, test_client.graph, test_client.parameters):
        if not service.wait_for_service(timeout_sec=START_TIMEOUT):
            pytest.fail(f"service {service.srv_name} did not appear:\n{process_output(planner)}")
    yield test_client
    test_client.close()


def reorient_request(part: str = "example", start: int = 0, goal: int = 1, execute: bool = False,
                     palm: int = RestState.LEFT) -> Reorient.Request:
    request = Reorient.Request(execute=execute)
    request.part.name = part
    request.start = RestState(edge_index=start, palm=palm)
    request.goal = RestState(edge_index=goal, palm=palm)
    return request


def outline(*points) -> list[Point32]:
    return [Point32(x=float(x), y=float(y), z=0.0) for x, y in points]


def assert_good_plan_is_served(client: Client) -> Reorient.Response:
    response = client.call(reorient_request())
    assert response.success and response.error_code == CODES.OK, response.message
    return response


# ---------------------------------------------------------------- planning

def test_plan_only_request_returns_steps_and_a_trajectory_that_satisfies_the_plan(client):
    response = assert_good_plan_is_served(client)
    part = PARTS["example"]
    start, goal = mechanics.state_id(part, 0, Palm.LEFT), mechanics.state_id(part, 1, Palm.LEFT)
    assert not response.executed
    assert response.steps and response.steps[0].from_state.edge_index == 0
    assert (response.predicted_final_state.edge_index, response.predicted_final_state.palm) == (1, RestState.LEFT)
    assert response.planning_time > 0.0 and "transitions" in response.message

    trajectory = response.trajectory
    assert list(trajectory.joint_names) == ["hinge", "tilt"]
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in trajectory.points])
    positions = np.array([p.positions for p in trajectory.points])
    velocities = np.array([p.velocities for p in trajectory.points])
    assert np.all(np.diff(times) > 0) and times[0] == 0.0
    assert times[-1] == pytest.approx(response.duration, abs=1e-6)
    assert np.all(np.abs(velocities) <= np.array(PARAMETERS["max_velocity"]) * (1 + 1e-6))
    limits = SETTINGS.limits
    assert np.all((positions[:, 0] >= limits.phi_min) & (positions[:, 0] <= limits.phi_max))
    assert np.all((positions[:, 1] >= limits.beta_min) & (positions[:, 1] <= limits.beta_max))
    # Each step ends at its configuration, at or after its start time.
    for step in response.steps:
        reached = np.flatnonzero(np.max(np.abs(positions - [step.configuration.phi, step.configuration.beta]),
                                        axis=1) < 1e-9)
        assert reached.size and times[reached].max() >= step.start_time - 1e-9
    # The model, following the trajectory (densely resampled), visits the planned states and ends in the goal.
    dense_times = np.linspace(0.0, times[-1], int(times[-1] / 0.004) + 1)
    dense = joint_trajectory_from_msg(trajectory).sample(dense_times)[0]
    predicted = replay(part, start, dense, limits.palm_length)
    planned = [(s.from_state.edge_index, s.to_state.edge_index) for s in response.steps
               if s.motion != PlanStep.STABLE_MOVE]
    assert [(t.from_state.edge_index, t.to_state.edge_index) for t in predicted.transitions] == planned
    assert predicted.final_state == goal


def _set(request, path: str, value) -> None:
    *parents, last = path.split(".")
    target = request
    for name in parents:
        target = getattr(target, name)
    setattr(target, last, value)


#: (id, changes to the good request, parameter overrides, expected code, words of the message)
BAD_REQUESTS = [
    ("unknown part", {"part.name": "no_such_part"}, {}, CODES.INVALID_PART, "unknown part"),
    ("fewer than 3 vertices", {"part.name": "", "part.outline.points": outline((0, 0), (0.04, 0))}, {},
     CODES.INVALID_PART, "at least 3 vertices"),
    ("NaN coordinate", {"part.name": "", "part.outline.points": outline((0, 0), (0.04, math.nan), (0, 0.03))}, {},
     CODES.INVALID_PART, "finite"),
    ("infinite coordinate", {"part.name": "", "part.outline.points": outline((0, 0), (math.inf, 0), (0, 0.03))}, {},
     CODES.INVALID_PART, "finite"),
    ("absurd coordinates", {"part.name": "", "part.outline.points": outline((0, 0), (40.0, 0), (0, 30.0))}, {},
     CODES.INVALID_PART, "absurd"),
    ("zero area", {"part.name": "", "part.outline.points": outline((0, 0), (0.02, 0), (0.04, 0))}, {},
     CODES.INVALID_PART, "zero area"),
    ("self-intersecting", {"part.name": "", "part.outline.points": outline((0, 0), (0.04, 0.03), (0.04, 0),
                                                                          (0, 0.03))}, {},
     CODES.INVALID_PART, "intersects itself"),
    ("CG outside", {"part.name": "", "part.outline.points": outline((0, 0), (0.04, 0), (0.04, 0.04), (0, 0.04)),
                    "part.has_center_of_gravity": True, "part.center_of_gravity.x": 0.1}, {},
     CODES.INVALID_PART, "centre of gravity"),
    # A 4 m part on 0.25 m palms: nothing falls within reach (the graph's build failed with an IndexError), and no
    # edge lies on a palm whole, so no state is ever stable there (its shadows were kept whole: UNREACHABLE); the
    # start's problem is said first.
    ("part longer than the palms", {"part.name": "", "part.outline.points": outline((0, 0), (4, 0), (0, 3))}, {},
     CODES.INVALID_START, "start state e0/left (n=-1.5708) is never stable within the device limits"),
    ("NaN mu_max", {"mu_max": math.nan}, {}, CODES.INVALID_REQUEST, "mu_max"),
    ("negative mu_max", {"mu_max": -0.1}, {}, CODES.INVALID_REQUEST, "mu_max"),
    # The friction checks grow with mu_max: at 1e6 the plan took minutes and held the part's planner meanwhile.
    ("huge mu_max", {"mu_max": 1e6}, {}, CODES.INVALID_REQUEST, "mu_max must be in [0, 10]"),
    ("flat start off the palm", {"start_flat": True, "start_flat_position": 5.0}, {}, CODES.INVALID_START,
     "off the palm"),
    ("infinite start configuration", {"start_configuration.beta": math.inf}, {}, CODES.INVALID_START,
     "start_configuration.beta"),
    ("NaN goal theta", {"goal.theta": math.nan, "has_goal_theta": True}, {}, CODES.INVALID_GOAL, "goal.theta"),
    ("unknown objective", {"objective": 7}, {}, CODES.INVALID_REQUEST, "objective"),
    ("start edge out of range", {"start.edge_index": 4}, {}, CODES.INVALID_START, "does not exist"),
    ("goal edge out of range", {"goal.edge_index": 9}, {}, CODES.INVALID_GOAL, "does not exist"),
    ("no edge with that normal", {"goal.edge_index": RestState.EDGE_BY_NORMAL, "goal.edge_normal_angle": 0.123},
     {}, CODES.INVALID_GOAL, "no hull edge"),
    ("bad palm", {"start.palm": 5}, {}, CODES.INVALID_START, "palm"),
    ("start configuration out of limits", {"start_configuration.phi": 2.9}, {}, CODES.OUT_OF_LIMITS,
     "outside the device limits"),
    ("start not stable there", {"start_configuration.phi": 1.5, "start_configuration.beta": 1.3}, {},
     CODES.INVALID_START, "not stable"),
    # With palms of 4 cm, e0/right of the example part never has its contacts on the palms.
    ("goal never stable within the limits", {"start.edge_index": 1, "goal.palm": RestState.RIGHT, "goal.edge_index": 0},
     {"palm_length": 0.04}, CODES.INVALID_GOAL, "never stable"),
    # A narrow joint range leaves e0/left no transition towards e1/left.
    ("unreachable", {}, {"phi_min": 1.4, "phi_max": 1.7, "beta_min": -0.1, "beta_max": 0.1},
     CODES.UNREACHABLE, "cannot be reached"),
]


@pytest.mark.parametrize("changes, overrides, code, words", [case[1:] for case in BAD_REQUESTS],
                         ids=[case[0] for case in BAD_REQUESTS])
def test_bad_request_gets_its_code_and_a_message_and_the_node_serves_on(client, changes, overrides, code, words):
    request = reorient_request()
    for path, value in changes.items():
        _set(request, path, value)
    if overrides:
        assert all(r.successful for r in client.set_parameters(**overrides))
    try:
        response = client.call(request)
    finally:
        if overrides:
            assert all(r.successful for r in client.set_parameters(**{k: PARAMETERS[k] for k in overrides}))
    assert not response.success and not response.executed
    assert response.error_code == code, response.message
    assert words in response.message
    assert_good_plan_is_served(client)


def test_states_selected_by_their_normals_as_the_node_prints_them_are_planned(client):
    """``e1/left (n=-0.3081)``, as the node prints a state, typed back as edge_normal_angle: it was refused (no edge
    within 1e-6 rad of -0.3081: the edge's normal is -0.308053), while ``plan --from n=-0.3081/left`` took it."""
    part = PARTS["example"]
    request = reorient_request()
    for state, edge in ((request.start, 0), (request.goal, 1)):
        state.edge_index, state.edge_normal_angle = RestState.EDGE_BY_NORMAL, round(part.edges[edge].normal_angle, 4)
    response = client.call(request)
    assert response.success and response.error_code == CODES.OK, response.message
    final = response.predicted_final_state
    assert (final.edge_index, final.edge_normal_angle) == (1, part.edges[1].normal_angle)
    assert (response.steps[0].from_state.edge_index, response.steps[0].from_state.edge_normal_angle) == (
        0, part.edges[0].normal_angle)


def test_a_flat_start_lies_on_the_start_states_palm_with_its_edge(client):
    """Reorient.srv said ``start`` is ignored with start_flat; it names the edge on the flat palm and the palm."""
    part = PARTS["example"]
    for edge, palm in ((0, RestState.LEFT), (2, RestState.RIGHT)):
        request = reorient_request(start=edge, goal=1)
        request.start.palm, request.start_flat = palm, True
        response = client.call(request)
        assert response.success, response.message
        phi, beta = response.trajectory.points[0].positions
        assert beta == pytest.approx(float(flat_palm_beta(phi, Palm(palm))))
        first = response.steps[0].from_state
        assert (first.edge_index, first.palm, first.edge_normal_angle) == (edge, palm, part.edges[edge].normal_angle)


def test_invalid_parameters_are_rejected_with_a_reason(client):
    results = client.set_parameters(phi_min=2.7)
    assert not results[0].successful and "phi_min" in results[0].reason
    results = client.set_parameters(default_objective="fastest")
    assert not results[0].successful and "objective" in results[0].reason
    results = client.set_parameters(max_velocity=[0.5, -1.0])
    assert not results[0].successful and "max_velocity" in results[0].reason
    # Array ranges (rclpy checks only those of single numbers): at 1e-300 rad/s^2 every plan was an internal error.
    for name, value in (("max_acceleration", [1e-300, 2.0]), ("max_velocity", [1e300, 0.5])):
        results = client.set_parameters(**{name: value})
        assert not results[0].successful and f"{name} must be two numbers (hinge, tilt) in [" in results[0].reason
    # Inconsistent overshoots (the planner then overshot max_overshoot only, below min_overshoot).
    results = client.set_parameters(max_overshoot=0.02)
    assert not results[0].successful and "min_overshoot" in results[0].reason
    assert_good_plan_is_served(client)


#: Ends of declared ranges the node refuses on their own account of another parameter (checked together).
PLANNER_TOGETHER = {("phi_min", "maximum"), ("phi_max", "minimum"), ("beta_min", "maximum"), ("beta_max", "minimum"),
                    ("min_overshoot", "maximum"), ("max_overshoot", "minimum")}


@pytest.mark.parametrize("spec", [s for s in planner_node.PARAMETERS if s.minimum is not None], ids=lambda s: s.name)
def test_each_end_of_a_declared_range_is_a_value_the_planner_accepts(spec):
    """The declared range (``ros2 param describe``, bringup's check of a params file) is what the node takes: it
    declared 0 valid for settle_time, clearance, the overshoots, the timeouts and estimate_rate, and 0 and pi for the
    hinge limits, and refused them ('must be a positive number'); bringup passed them and the node exited."""
    defaults = {s.name: s.default for s in planner_node.PARAMETERS}
    for end in ("minimum", "maximum"):
        if (spec.name, end) in PLANNER_TOGETHER:
            continue
        value = getattr(spec, end)
        value = [float(value)] * 2 if isinstance(spec.default, list) else type(spec.default)(value)
        planner_node.PlannerNodeConfig.from_values(defaults | {spec.name: value})   # raises if refused


@pytest.mark.parametrize("parameter, topic, reason", [
    ("driver_trajectory_topic", "9x", "topic name token must not start with a number"),
    ("joint_states_topic", "a//b", "topic name must not contain repeated '/'"),
    ("driver_object_state_topic", "a b", "must not contain characters other than alphanumerics"),
])
def test_a_topic_parameter_that_is_no_topic_name_stops_the_start_with_a_reason(ros_process, parameter, topic, reason):
    """It was an RCLError traceback of resolve_topic_name."""
    process = ros_process(PLANNER + ["-p", f"{parameter}:={topic}"])
    assert process.wait(timeout=START_TIMEOUT) == 1
    process.reader.join(timeout=5.0)
    output = process_output(process)
    assert f"cone_planner: cannot start: {parameter} gives {topic!r}, which is not a valid topic name: " in output
    assert reason in output and "Traceback" not in output, output


# ---------------------------------------------------------------- the transition graph

def test_get_transition_graph_returns_states_and_arcs_with_consistent_indices(client):
    request = GetTransitionGraph.Request()
    request.part.name = "example"
    request.limits.use_defaults = True
    response = client.get_graph(request)
    assert response.success and response.error_code == GetTransitionGraph.Response.OK, response.message
    part = PARTS["example"]
    expected = build_transition_graph(part, SETTINGS.limits)
    assert [(s.edge_index, s.palm) for s in response.states] == [(s.edge_index, int(s.palm)) for s in expected.states]
    assert all(s.theta == 0.0 for s in response.states)
    assert len(response.arcs) == len(expected.arcs) + len(expected.removed)
    for arc in response.arcs:
        assert 0 <= arc.from_node < len(response.states) and 0 <= arc.to_node < len(response.states)
        assert arc.other_joint_min <= arc.other_joint_max
        assert bool(arc.removed_reason) == arc.removed
    kept = sorted((a.from_node, a.to_node, a.motion) for a in response.arcs if not a.removed)
    assert kept == sorted((expected.index_of(a.source), expected.index_of(a.target), int(a.motion))
                          for a in expected.arcs)
    assert sum(a.removed for a in response.arcs) == len(expected.removed) > 0


def test_get_transition_graph_refuses_bad_limits_and_parts(client):
    codes = GetTransitionGraph.Response
    request = GetTransitionGraph.Request()
    request.part.name = "example"
    request.limits.phi_min, request.limits.phi_max = 2.0, 1.0
    request.limits.beta_min, request.limits.beta_max, request.limits.palm_length = -1.0, 1.0, 0.25
    response = client.get_graph(request)
    assert (response.success, response.error_code) == (False, codes.OUT_OF_LIMITS) and "phi_min" in response.message
    request.limits.phi_min, request.limits.phi_max = 1.0, math.nan
    response = client.get_graph(request)
    assert response.error_code == codes.OUT_OF_LIMITS and "limits.phi_max" in response.message
    request.part.name = "no_such_part"
    response = client.get_graph(request)
    assert response.error_code == codes.INVALID_PART and "unknown part" in response.message
    # Limits left as constructed (use_defaults is false by default): say how to get the configured ones.
    request = GetTransitionGraph.Request()
    request.part.name = "example"
    response = client.get_graph(request)
    assert response.error_code == codes.OUT_OF_LIMITS and "set limits.use_defaults" in response.message, \
        response.message


# ---------------------------------------------------------------- the estimate, execution without a driver

def test_object_state_estimate_is_published_at_its_rate_while_idle(client):
    time.sleep(0.5)
    begin = len(client.estimates)
    time.sleep(2.0)
    received = client.estimates[begin:]
    rate = PARAMETERS["estimate_rate"]
    assert 0.5 * 2.0 * rate <= len(received) <= 1.5 * 2.0 * rate
    for _, msg in received:
        assert msg.source == ObjectState.SOURCE_MODEL and msg.header.frame_id == "world"
        assert not msg.has_rest_state and not msg.lost


def test_execute_while_executing_is_busy_and_planning_goes_on_then_timeout_without_driver(client):
    assert_good_plan_is_served(client)  # the planner is cached: planning takes milliseconds
    waiting = client.reorient.call_async(reorient_request(execute=True))
    time.sleep(0.3 * DRIVER_TIMEOUT)
    assert not waiting.done()
    busy = client.call(reorient_request(execute=True))
    assert (busy.success, busy.error_code, busy.executed) == (False, CODES.BUSY, False) and "another" in busy.message
    assert_good_plan_is_served(client)
    assert not waiting.done(), "the plan-only request was answered only after the execution ended"
    timed_out = client.wait(waiting, "the waiting execution's answer")
    assert (timed_out.success, timed_out.error_code, timed_out.executed) == (False, CODES.TIMEOUT, False)
    assert "joint states" in timed_out.message


def test_an_execution_with_only_unusable_joint_states_times_out_saying_why(client):
    """Joint states with a NaN hinge (a broken encoder) are ignored: the answer said 'is the driver running?'."""
    publisher = client.node.create_publisher(JointState, "/joint_states", 10)
    timer = client.node.create_timer(0.05, lambda: publisher.publish(JointState(
        name=["hinge", "tilt"], position=[math.nan, 0.0])))
    try:
        answer = client.call(reorient_request(execute=True))
    finally:
        client.node.destroy_timer(timer)
        client.node.destroy_publisher(publisher)
    assert (answer.success, answer.error_code) == (False, CODES.TIMEOUT)
    assert "joint states came but were ignored, with NaN or infinite positions" in answer.message, answer.message


def test_an_execution_whose_joint_states_publisher_sends_nothing_times_out_saying_so(client):
    """A driver with the ros2_control backend and no joint_state_broadcaster publishes /joint_states but sends
    nothing: the answer asked 'is the driver running?' of a running driver."""
    publisher = client.node.create_publisher(JointState, "/joint_states", 10)
    try:
        deadline = time.monotonic() + START_TIMEOUT     # until the planner has discovered it
        while True:
            answer = client.call(reorient_request(execute=True))
            if "publisher" in answer.message or time.monotonic() > deadline:
                break
    finally:
        client.node.destroy_publisher(publisher)
    assert (answer.success, answer.error_code) == (False, CODES.TIMEOUT)
    assert "of it sent nothing" in answer.message and "joint_state_broadcaster" in answer.message, answer.message


#: An octagon not in the library: a graph and crossings to compute (a second or more), on a worker thread.
OCTAGON = outline((0.03, 0.0), (0.0212, 0.0141), (0.0, 0.02), (-0.0212, 0.0141), (-0.03, 0.0), (-0.0212, -0.0141),
                  (0.0, -0.02), (0.0212, -0.0141))


def moved_start(first: Reorient.Response, offset: float) -> Reorient.Request:
    """The good request from the start of ``first`` (its answer) moved by ``offset`` in beta: a new request."""
    request = reorient_request()
    phi, beta = first.trajectory.points[0].positions
    request.start_configuration.phi, request.start_configuration.beta = phi, beta + offset
    return request


def assert_planned_from(request: Reorient.Request, response: Reorient.Response) -> None:
    assert response.success and response.error_code == CODES.OK, response.message
    start = request.start_configuration
    assert tuple(response.trajectory.points[0].positions) == (start.phi, start.beta)


def test_new_plan_only_requests_are_planned_during_an_execution_and_while_a_graph_is_built(client):
    first = assert_good_plan_is_served(client)
    assert_planned_from(moved := moved_start(first, 1e-4), client.call(moved))   # this kind now plans quickly
    waiting = client.reorient.call_async(reorient_request(execute=True))
    cold = reorient_request(part="")
    cold.part.outline.points = OCTAGON
    building = client.reorient.call_async(cold)
    moved = moved_start(first, 2e-4)        # not a remembered answer: planned (on the executor's thread)
    assert_planned_from(moved, client.call(moved))
    assert not waiting.done(), "the plan-only request was answered only after the execution ended"
    assert not building.done(), "the plan-only request was answered only after the new part's graph was built"
    built = client.wait(building, "the new part's plan")
    assert built.success and built.error_code == CODES.OK, built.message
    timed_out = client.wait(waiting, "the waiting execution's answer")
    assert (timed_out.success, timed_out.error_code) == (False, CODES.TIMEOUT)


def test_a_planner_computing_new_crossings_holds_up_neither_the_executor_nor_the_requests_for_it(client):
    first = assert_good_plan_is_served(client)
    assert_planned_from(moved := moved_start(first, 3e-4), client.call(moved))   # this kind now plans quickly
    friction = reorient_request()
    friction.mu_max = 0.3      # the crossings for a new friction bound: a second or more, holding the planner
    computing = client.reorient.call_async(friction)
    time.sleep(0.2)        # the crossings are being computed
    moved = moved_start(first, 4e-4)
    queued = client.reorient.call_async(moved)    # a quick kind, but the planner is busy: it waits on a worker
    assert_good_plan_is_served(client)            # a remembered answer
    assert not computing.done(), "a request was answered only after another had computed its crossings"
    response = client.wait(computing, "the plan with friction")
    assert response.success and response.error_code == CODES.OK, response.message
    assert_planned_from(moved, client.wait(queued, "the plan from a moved start"))


def test_cached_planner_plans_quickly_only_kinds_it_planned_quickly_and_only_when_free(monkeypatch):
    part = PARTS["example"]
    request = PlanRequest(start=mechanics.state_id(part, 0, Palm.LEFT), goal=mechanics.state_id(part, 1, Palm.LEFT))
    cached = CachedPlanner(Planner(part, SETTINGS))
    monkeypatch.setattr(planner_node, "QUICK_PLAN_TIME", math.inf)
    assert cached.plan_if_quick(request) is None        # a kind never planned
    start = tuple(cached.plan(request).trajectory.positions[0])
    moved = replace(request, start_configuration=(start[0], start[1] + 1e-4))
    plan = cached.plan_if_quick(moved)
    assert plan is not None and plan.request == moved
    assert np.array_equal(plan.trajectory.positions, Planner(part, SETTINGS).plan(moved).trajectory.positions)
    with cached._lock:                                  # another request plans
        assert cached.plan_if_quick(moved) is None
    monkeypatch.setattr(planner_node, "QUICK_PLAN_TIME", 0.0)
    assert cached.plan_if_quick(moved) is None          # the kind's latest plan took longer


def test_only_plan_only_requests_of_a_quick_kind_are_answered_on_the_executors_thread():
    """The node's dispatch (a node of this process, not spun): ``_serve(quick_only=True)`` is what the executor's
    thread answers itself; None hands the request to a worker."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = planner_node.ConePlannerNode(f"planner_dispatch_test_{os.getpid()}", context=context)
    try:
        def quick(request: Reorient.Request) -> Reorient.Response | None:
            return node._serve(request, Reorient.Response(), False, quick_only=True)

        request = reorient_request()
        assert quick(request) is None                       # no planner for the part yet: a graph to build
        first = node._serve(request, Reorient.Response(), False)     # as a worker plans it
        assert first.success, first.message
        assert quick(request) is first                      # the remembered answer
        # The kind's first plans (crossings, memos) take longer than QUICK_PLAN_TIME; from a moved start it plans in
        # milliseconds, and from then on its new requests are planned on the executor's thread.
        assert_planned_from(moved := moved_start(first, 1e-4), node._serve(moved, Reorient.Response(), False))
        moved = moved_start(first, 2e-4)
        assert_planned_from(moved, quick(moved))
        assert quick(reorient_request(goal=2)) is None      # a kind not planned yet
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_action_without_driver_times_out(client):
    assert client.action.wait_for_server(timeout_sec=START_TIMEOUT)
    goal = ReorientPart.Goal()
    goal.part.name = "example"
    goal.start, goal.goal = RestState(edge_index=0), RestState(edge_index=1)
    handle = client.wait(client.action.send_goal_async(goal), "goal acceptance")
    assert handle.accepted
    result = client.wait(handle.get_result_async(), "action result").result
    assert (result.success, result.error_code) == (False, ReorientPart.Result.TIMEOUT) and "joint states" in \
        result.message


# ---------------------------------------------------------------- END TO END: planner and the real driver (sim)

@pytest.fixture
def driver(client, ros_process):
    process = ros_process(DRIVER)
    deadline = time.monotonic() + START_TIMEOUT
    begin = len(client.joint_states)
    while len(client.joint_states) <= begin + 5:
        if time.monotonic() > deadline or process.poll() is not None:
            pytest.fail(f"the driver did not publish joint states:\n{process_output(process)}")
        time.sleep(0.05)
    # This client hearing the new driver does not mean the planner does yet (discovery is per pair of processes;
    # a loaded CI machine took the planner past DRIVER_TIMEOUT): a longer wait for joint states meanwhile.
    assert all(r.successful for r in client.set_parameters(driver_timeout=DRIVER_MATCH_TIMEOUT))
    yield process
    assert all(r.successful for r in client.set_parameters(driver_timeout=DRIVER_TIMEOUT))


#: What the planner logs when the joint states leave the executed trajectory's path.
OFF_PATH = "joint states left the executed trajectory's path"


def test_end_to_end_execute_reaches_the_goal_with_the_sim_driver(client, driver, planner):
    logged = len(planner.output_lines)
    response = client.call(reorient_request(execute=True), timeout=40.0)
    assert response.success and response.error_code == CODES.OK, response.message
    observed = response.observed_final_state
    assert response.executed and observed.source == ObjectState.SOURCE_SIMULATION and observed.at_rest
    assert (observed.has_rest_state, observed.rest_state.edge_index, observed.rest_state.palm) == (
        True, 1, RestState.LEFT)
    assert observed.theta == pytest.approx(response.predicted_final_state.theta, abs=0.05)
    estimate = client.estimates[-1][1]
    assert estimate.has_rest_state and estimate.rest_state.edge_index == 1
    assert not any(OFF_PATH in line for line in planner.output_lines[logged:]), process_output(planner)


def test_end_to_end_cancel_stops_the_palms_with_the_sim_driver(client, driver, planner):
    """The palms stop on the way and stay there."""
    assert client.action.wait_for_server(timeout_sec=START_TIMEOUT)
    goal = ReorientPart.Goal()
    goal.part.name = "example"
    goal.start, goal.goal = RestState(edge_index=0), RestState(edge_index=1)
    feedback: list[ReorientPart.Feedback] = []
    handle = client.wait(client.action.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback)),
                         "goal acceptance", timeout=40.0)
    deadline = time.monotonic() + 40.0
    while len(feedback) < 2:   # the second step has begun: the palms move
        assert time.monotonic() < deadline, "no feedback of the second step"
        time.sleep(0.02)
    assert feedback[0].step_index == 0 and feedback[1].step_index == 1 and feedback[0].step_count >= 3
    client.wait(handle.cancel_goal_async(), "cancel answer")
    result = client.wait(handle.get_result_async(), "action result").result
    assert (result.success, result.error_code) == (False, ReorientPart.Result.CANCELED), result.message
    assert result.executed      # the trajectory was sent (Reorient.srv: executed)
    deadline = time.monotonic() + 10.0
    while np.any(client.joint_states[-1].velocity):     # the stop on the path takes a few tenths of a second
        assert time.monotonic() < deadline, f"the palms did not stop: {client.joint_states[-1]}"
        time.sleep(0.02)
    held = np.array(client.joint_states[-1].position)
    time.sleep(0.5)
    assert np.allclose(client.joint_states[-1].position, held, atol=1e-6)
    final = np.array(result.trajectory.points[-1].positions)
    assert np.max(np.abs(held - final)) > 0.05  # stopped on the way, not at the plan's end



def stamp_seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def test_end_to_end_after_a_driver_reset_the_estimate_says_it_no_longer_knows_the_state(client, driver, planner):
    """The model knows nothing of the driver's ~/reset: after an execution the estimate went on with the plan's
    final state, moved straight to the reset's joints, while the simulated part rested where the reset put it.
    Now a reset that moves the joints (they jump) ends the estimate's state at once, and one at the same joints
    once the driver's object state has the part at rest in another state."""
    observed: list[ObjectState] = []
    client.node.create_subscription(ObjectState, "/cone_driver/object_state", observed.append, 50)
    reset = client.node.create_client(ResetSimulation, "/cone_driver/reset")
    assert reset.wait_for_service(timeout_sec=START_TIMEOUT)

    def place(edge_index: int, palm: int, configuration) -> None:
        """Reset the part into a state and wait until the driver's object state has it at rest there."""
        request = ResetSimulation.Request(state=RestState(edge_index=edge_index, palm=palm))
        request.part.name = "example"
        request.configuration.phi, request.configuration.beta = map(float, configuration)
        answer = client.wait(reset.call_async(request), "the reset's answer")
        assert answer.success, answer.message
        deadline = time.monotonic() + 20.0
        # The driver's states from the placement on (an earlier one may have the part at rest there already)
        while not np.allclose(client.joint_states[-1].position, configuration, atol=1e-9):
            assert time.monotonic() < deadline, "the joints did not go where the reset placed them"
            time.sleep(0.01)
        begin = len(observed)
        while not any(m.at_rest and m.has_rest_state and (m.rest_state.edge_index, m.rest_state.palm)
                      == (edge_index, palm) for m in observed[begin:]):
            assert time.monotonic() < deadline, "the part did not come to rest where the reset placed it"
            time.sleep(0.05)

    def estimate_without_a_state(begin: float) -> list[ObjectState]:
        """The estimates received from ``begin`` (monotonic) on, once one of them has no rest state."""
        deadline = time.monotonic() + 10.0
        while not any(when >= begin and not msg.has_rest_state for when, msg in client.estimates):
            assert time.monotonic() < deadline, f"every estimate kept a state: {client.estimates[-1][1]}"
            time.sleep(0.05)
        return [msg for when, msg in client.estimates if when >= begin]

    response = client.call(reorient_request(execute=True), timeout=40.0, process=planner)
    assert response.success, response.message
    assert client.estimates[-1][1].has_rest_state and client.estimates[-1][1].rest_state.edge_index == 1
    end = tuple(response.trajectory.points[-1].positions)
    # At the same joints, into e0/left (stable there): the estimate keeps e1/left until the driver sees e0/left.
    begin = time.monotonic()
    place(0, RestState.LEFT, end)
    latest = estimate_without_a_state(begin)[-1]
    assert not latest.has_rest_state and not latest.lost, latest
    # Elsewhere, after another execution: from the first joint state at the new joints on, no estimate has a state.
    place(0, RestState.LEFT, (0.5 * math.pi, 0.0))
    response = client.call(reorient_request(execute=True), timeout=40.0, process=planner)
    assert response.success, response.message
    assert client.estimates[-1][1].has_rest_state and client.estimates[-1][1].rest_state.edge_index == 1
    moved = (1.8, -0.2)     # e2/right is stable there
    begin, joints_seen = time.monotonic(), len(client.joint_states)
    place(2, RestState.RIGHT, moved)
    first = next(m for m in client.joint_states[joints_seen:] if np.allclose(m.position, moved, atol=1e-9))
    after = [m for m in estimate_without_a_state(begin)
             if stamp_seconds(m.header.stamp) >= stamp_seconds(first.header.stamp)]
    assert after and all(not m.has_rest_state and not m.lost for m in after), after
    assert "the joints jumped" in process_output(planner) and "the driver observes" in process_output(planner)


def test_end_to_end_a_driver_reset_during_an_execution_fails_it_at_once(client, driver, planner):
    """The driver's ~/reset stops the trajectory and places the palms elsewhere: the planner waited for the joints
    to reach the trajectory's end until execution_timeout (60 s), then answered TIMEOUT; now the jump of the joints
    ends the execution at once, EXECUTION_FAILED, and the estimate has no state."""
    reset = client.node.create_client(ResetSimulation, "/cone_driver/reset")
    assert reset.wait_for_service(timeout_sec=START_TIMEOUT)
    assert client.action.wait_for_server(timeout_sec=START_TIMEOUT)
    goal = ReorientPart.Goal(start=RestState(edge_index=0), goal=RestState(edge_index=1))
    goal.part.name = "example"
    feedback: list[ReorientPart.Feedback] = []
    handle = client.wait(client.action.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback)),
                         "goal acceptance", timeout=40.0)
    outcome = handle.get_result_async()
    deadline = time.monotonic() + 40.0
    while len(feedback) < 2:   # the second step has begun: the palms move
        assert not outcome.done(), f"the goal ended before its second step: {outcome.result().result.message}"
        assert time.monotonic() < deadline, f"no feedback of the second step:\n{process_output(planner)}"
        time.sleep(0.02)
    request = ResetSimulation.Request(state=RestState(edge_index=2, palm=RestState.RIGHT))
    request.part.name = "example"
    request.configuration.phi, request.configuration.beta = 1.8, -0.2      # e2/right is stable there
    answer = client.wait(reset.call_async(request), "the reset's answer")
    assert answer.success, answer.message
    result = client.wait(outcome, "action result", timeout=20.0, process=planner).result    # (not execution_timeout)
    assert (result.success, result.error_code) == (False, ReorientPart.Result.EXECUTION_FAILED), result.message
    assert "the joints jumped" in result.message
    assert not result.observed_final_state.has_rest_state or \
        result.observed_final_state.source == ObjectState.SOURCE_SIMULATION, result.observed_final_state
    deadline = time.monotonic() + 5.0
    while client.estimates[-1][1].has_rest_state:
        assert time.monotonic() < deadline, f"the estimate kept a state: {client.estimates[-1][1]}"
        time.sleep(0.05)


def test_end_to_end_a_trajectory_the_driver_rejects_fails_the_execution_at_once(client, ros_process):
    """A driver with narrower joint limits rejects the plan (it goes down to phi 0.79): the joints never leave the
    start, and the answer says so (it was a TIMEOUT after the whole execution_timeout, 60 s)."""
    process = ros_process(DRIVER + ["-p", "phi_min:=1.0"])
    begin = len(client.joint_states)
    deadline = time.monotonic() + START_TIMEOUT
    while len(client.joint_states) <= begin + 5:
        if time.monotonic() > deadline or process.poll() is not None:
            pytest.fail(f"the driver did not publish joint states:\n{process_output(process)}")
        time.sleep(0.05)
    response = client.call(reorient_request(execute=True), timeout=40.0)
    assert (response.success, response.error_code) == (False, CODES.EXECUTION_FAILED), response.message
    assert "the driver did not play it" in response.message
    assert "trajectory rejected" in process_output(process)


def test_planner_and_driver_in_a_namespace_find_each_other(client, ros_process):
    """Both nodes with ``__ns`` (two cones on one network): the planner's default driver topics were absolute
    (/joint_states, /cone_driver/...), so it never heard the namespaced driver and every execution was a TIMEOUT."""
    namespace = f"/cone_ns_{os.getpid()}"
    remap = ["-r", f"__ns:={namespace}"]
    planner = ros_process([*PLANNER, *remap, "-p", "driver_timeout:=5.0"])
    ros_process([*DRIVER, *remap])
    reorient = client.node.create_client(Reorient, f"{namespace}/cone_planner/reorient")
    try:
        if not reorient.wait_for_service(timeout_sec=START_TIMEOUT):
            pytest.fail(f"the namespaced planner's service did not appear:\n{process_output(planner)}")
        response = client.wait(reorient.call_async(reorient_request(execute=True)), "the namespaced execution", 60.0)
    finally:
        client.node.destroy_client(reorient)
    assert response.success and response.error_code == CODES.OK, response.message
    assert response.executed and response.observed_final_state.source == ObjectState.SOURCE_SIMULATION
    # The command-line client reaches them with --namespace (it called /cone_planner/reorient only).
    command = subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "reorient", "--namespace", namespace,
                              "--part", "example", "--from", "0/left", "--to", "1/left", "--timeout", "20"],
                             env=ROS_ENV, capture_output=True, text=True, timeout=60.0)
    assert command.returncode == 0 and "ok: plan:" in command.stdout, command.stdout + command.stderr


# ---------------------------------------------------------------- the model estimate when joint states are dropped

#: The stand-in driver's joint states during the motion: one every GAP_TIME of its (simulated) time, as a depth-10
#: queue keeps them for a node whose thread takes one every 100 published at 50 Hz (a loaded machine, a simulation
#: faster than real time).
GAP_TIME = 2.0
#: The stand-in's simulated time step (its joint states at rest come every step) and the wall time per step, s.
SIM_STEP, WALL_STEP = 0.02, 0.004
#: The stand-in starts a trajectory this long after it came (simulated time) and its stamps are off by up to this, s.
START_DELAY, STAMP_JITTER = 0.5, 0.05


class StandInDriver:
    """A node of this process standing in for the driver: /clock, joint states (sparse while the palms move).

    It plays the trajectories it gets (the core's :meth:`JointTrajectory.sample`) START_DELAY late on a simulated
    clock that runs 5 times faster than real time, and rests at ``rest`` before the first one. Its measurements are
    noisy: positions by up to a third of the tracker's tolerance while moving (half the node's final tolerance at
    rest), velocities by a fifth of theirs (half the rest speed at rest), stamps by up to STAMP_JITTER.
    """

    def __init__(self, context, prefix: str) -> None:
        self.node = rclpy.create_node(f"stand_in_driver_{os.getpid()}", context=context)
        self.clock = self.node.create_publisher(Clock, "/clock", 10)
        self.joint_states = self.node.create_publisher(JointState, f"{prefix}/joint_states", 10)
        self.node.create_subscription(JointTrajectoryMsg, f"{prefix}/joint_trajectory", self._on_trajectory, 10)
        self.lock = threading.Lock()
        self.rest: tuple[float, float] | None = None
        self.trajectory: tuple[JointTrajectory, float] | None = None     # and the sim time it came at
        self.sim_time = 100.0
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._run, name="stand-in driver", daemon=True)
        self.thread.start()

    def _on_trajectory(self, msg: JointTrajectoryMsg) -> None:
        with self.lock:
            self.trajectory = (joint_trajectory_from_msg(msg), self.sim_time)

    def _run(self) -> None:
        next_kept = 0.0
        rng = np.random.default_rng(11)
        while not self.stopping.is_set():
            with self.lock:
                now, rest, playing = self.sim_time, self.rest, self.trajectory
            self.clock.publish(Clock(clock=Time(nanoseconds=round(now * 1e9)).to_msg()))
            position, velocity, publish, moving = rest, (0.0, 0.0), rest is not None, False
            if playing is not None:
                trajectory, start = playing
                elapsed = now - start - START_DELAY
                position, velocity = trajectory.sample(elapsed)[:2]
                moving = 0.0 <= elapsed <= trajectory.duration
                publish = not moving or elapsed >= next_kept
                if moving and elapsed >= next_kept:
                    next_kept += GAP_TIME
            if publish:
                noise, speed_noise = (PATH_TOLERANCE / 3, VELOCITY_TOLERANCE / 5) if moving else \
                    (planner_node.FINAL_TOLERANCE / 2, planner_node.REST_SPEED / 2)
                position = position + rng.uniform(-noise, noise, 2)
                velocity = velocity + rng.uniform(-speed_noise, speed_noise, 2)
                msg = JointState(name=["hinge", "tilt"], position=list(map(float, position)),
                                 velocity=list(map(float, velocity)))
                stamp = now + rng.uniform(-STAMP_JITTER, STAMP_JITTER)
                msg.header.stamp = Time(nanoseconds=round(stamp * 1e9)).to_msg()
                self.joint_states.publish(msg)
            with self.lock:
                self.sim_time += SIM_STEP
            time.sleep(WALL_STEP)

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(timeout=5.0)


def test_execution_without_a_part_sensor_judges_by_the_plan_also_when_joint_states_are_dropped():
    """The node (in this process, on sim time) executes a plan while the stand-in driver's joint states reach it
    GAP_TIME apart during the motion: the model follows the plan's path between them, not a chord, so its estimate
    (the observation, without a driver object state) reaches the goal."""
    prefix = "/sparse_joints_test"
    with planner_in_process(prefix) as (_, name, client, executor):
        driver = StandInDriver(client.context, prefix)
        executor.add_node(driver.node)
        try:
            reorient = client.create_client(Reorient, f"/{name}/reorient")
            assert reorient.wait_for_service(timeout_sec=START_TIMEOUT)
            # rectangle_2to1 from e1/right to e2/left: a chord between joint states 2 s apart ends elsewhere.
            request = reorient_request("rectangle_2to1", 1, 2, palm=RestState.RIGHT)
            request.goal.palm = RestState.LEFT
            planned = Client.wait(reorient.call_async(request), "the plan")
            assert planned.success, planned.message
            with driver.lock:
                driver.rest = tuple(planned.trajectory.points[0].positions)
            request.execute = True
            response = Client.wait(reorient.call_async(request), "the execution's answer", timeout=60.0)
            assert response.success and response.error_code == CODES.OK, response.message
            observed = response.observed_final_state
            assert observed.source == ObjectState.SOURCE_MODEL and (observed.rest_state.edge_index,
                                                                     observed.rest_state.palm) == (2, RestState.LEFT)
        finally:
            driver.close()


# ---------------------------------------------------------------- a cancel once the trajectory has ended

class PlayingStandIn:
    """A node of this process standing in for the sim driver: /clock, dense joint states and object states.

    It plays each trajectory it gets as the driver (and a joint_trajectory_controller) does: from the simulated
    time it came, starting from the current position and velocity (:class:`driver_node.ActiveTrajectory`), and
    records what it played. Before the first one the part rests in ``start``; after it, it settles (not at rest,
    no rest state) until ``release`` is set, then rests in ``goal``. Its simulated time advances by ``step`` a
    cycle, ``speed`` times as fast as the wall clock (about).
    """

    def __init__(self, context, prefix: str, joints, start: RestState, goal: RestState, speed: float,
                 step: float) -> None:
        self.node = rclpy.create_node(f"playing_stand_in_{os.getpid()}", context=context)
        self.clock = self.node.create_publisher(Clock, "/clock", 10)
        self.joint_states = self.node.create_publisher(JointState, f"{prefix}/joint_states", 10)
        self.object_states = self.node.create_publisher(ObjectState, f"{prefix}/object_state", 10)
        self.node.create_subscription(JointTrajectoryMsg, f"{prefix}/joint_trajectory", self._on_trajectory, 10)
        self.lock = threading.Lock()
        self.start, self.goal, self.step, self.wall_step = start, goal, step, step / speed
        self.trajectories: list[driver_node.ActiveTrajectory] = []
        self.played: list[tuple[float, np.ndarray, np.ndarray]] = []        # (sim time, positions, velocities)
        self.position, self.sim_time = np.array(joints, dtype=float), 100.0
        self.release, self.stopping = threading.Event(), threading.Event()
        self.thread = threading.Thread(target=self._run, name="playing stand-in", daemon=True)
        self.thread.start()

    def _on_trajectory(self, msg: JointTrajectoryMsg) -> None:
        arrays = trajectory_from_msg(msg)
        with self.lock:
            running, now = (self.trajectories[-1] if self.trajectories else None), self.sim_time
            self.trajectories.append(driver_node.ActiveTrajectory.starting(
                now, self.position, *arrays, None if running is None else running.velocity(now)))

    def playing(self) -> tuple[float, np.ndarray] | None:
        """How long the first trajectory has played and its velocities then (None before it)."""
        with self.lock:
            if not self.trajectories:
                return None
            return self.sim_time - self.trajectories[0].times[0], self.trajectories[0].velocity(self.sim_time)

    def _run(self) -> None:
        while not self.stopping.is_set():
            with self.lock:
                now, playing = self.sim_time, self.trajectories[-1] if self.trajectories else None
                if playing is not None:
                    self.position = playing.setpoint(now)
                position, velocity = self.position, np.zeros(2) if playing is None else playing.velocity(now)
                self.played.append((now, position, velocity))
            state = self.start if playing is None else self.goal if self.release.is_set() else None
            stamp = Time(nanoseconds=round(now * 1e9)).to_msg()
            self.clock.publish(Clock(clock=stamp))
            msg = JointState(name=["hinge", "tilt"], position=list(map(float, position)),
                             velocity=list(map(float, velocity)))
            msg.header.stamp = stamp
            self.joint_states.publish(msg)
            observed = ObjectState(source=ObjectState.SOURCE_SIMULATION, at_rest=state is not None,
                                   has_rest_state=state is not None, left_palm_contact=True, right_palm_contact=True)
            observed.header.stamp = stamp
            if state is not None:
                observed.rest_state = state
            self.object_states.publish(observed)
            with self.lock:
                self.sim_time += self.step
            time.sleep(self.wall_step)

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(timeout=5.0)


@contextlib.contextmanager
def planner_in_process(prefix: str):
    """A planner node of this process on sim time, its driver topics under ``prefix``, and a client node in a
    context of its own, both spinning: yields (the planner node, its name, the client node, the client's executor)."""
    overrides = [Parameter("use_sim_time", value=True), Parameter("joint_states_topic", value=f"{prefix}/joint_states"),
                 Parameter("driver_trajectory_topic", value=f"{prefix}/joint_trajectory"),
                 Parameter("driver_object_state_topic", value=f"{prefix}/object_state")]
    planner_context, client_context = rclpy.Context(), rclpy.Context()
    rclpy.init(context=planner_context)
    rclpy.init(context=client_context)
    name = f"planner{prefix.replace('/', '_')}_{os.getpid()}"
    node = planner_node.ConePlannerNode(name, context=planner_context, parameter_overrides=overrides)
    client = rclpy.create_node(f"client{prefix.replace('/', '_')}_{os.getpid()}", context=client_context)
    executors = [SingleThreadedExecutor(context=planner_context), SingleThreadedExecutor(context=client_context)]
    executors[0].add_node(node)
    executors[1].add_node(client)
    threads = [threading.Thread(target=executor.spin, daemon=True) for executor in executors]
    try:
        for thread in threads:
            thread.start()
        yield node, name, client, executors[1]
    finally:
        for executor in executors:
            executor.shutdown()
        for thread in threads:
            thread.join(timeout=5.0)
        node.destroy_node()
        client.destroy_node()
        rclpy.try_shutdown(context=planner_context)
        rclpy.try_shutdown(context=client_context)


@contextlib.contextmanager
def planner_with_stand_in(prefix: str, speed: float, step: float):
    """:func:`planner_in_process`, the plan of the module's request, a :class:`PlayingStandIn` at its start and
    an action client: yields (plan, stand-in, action client, planner node)."""
    with planner_in_process(prefix) as (node, name, client, executor):
        reorient = client.create_client(Reorient, f"/{name}/reorient")
        action = ActionClient(client, ReorientPart, f"/{name}/reorient_part")
        assert reorient.wait_for_service(timeout_sec=START_TIMEOUT)
        assert action.wait_for_server(timeout_sec=START_TIMEOUT)
        planned = Client.wait(reorient.call_async(reorient_request()), "the plan")
        assert planned.success, planned.message
        driver = PlayingStandIn(client.context, prefix, planned.trajectory.points[0].positions,
                                planned.steps[0].from_state, planned.predicted_final_state, speed, step)
        executor.add_node(driver.node)
        try:
            yield joint_trajectory_from_msg(planned.trajectory), driver, action, node
        finally:
            driver.close()


def reorient_goal() -> ReorientPart.Goal:
    """The ReorientPart goal of the module's request (example, e0/left to e1/left)."""
    goal = ReorientPart.Goal(start=RestState(edge_index=0), goal=RestState(edge_index=1))
    goal.part.name = "example"
    return goal


def test_a_cancel_once_the_trajectory_has_ended_is_rejected_and_the_goal_ends_with_its_outcome():
    """The palms have reached the trajectory's end and the part is still settling: nothing is left to stop, so the
    cancel is rejected and the goal succeeds once the part rests in the goal (it was CANCELED, "palms held", though
    the whole trajectory ran and the part then came to rest in the goal)."""
    with planner_with_stand_in("/settling_test", speed=5.0, step=SIM_STEP) as (plan, driver, action, node):
        handle = Client.wait(action.send_goal_async(reorient_goal()), "goal acceptance")
        assert handle.accepted
        deadline = time.monotonic() + 60.0
        while (driver.playing() or (-1.0,))[0] <= plan.duration + driver.step:
            assert time.monotonic() < deadline, "the stand-in did not play the trajectory to its end"
            time.sleep(0.01)
        while not all(ended.is_set() for ended in node._motion_ended.values()):     # the node sees the end
            assert time.monotonic() < deadline, "the node did not see the joints at the trajectory's end"
            time.sleep(0.01)
        cancel = Client.wait(handle.cancel_goal_async(), "the cancel answer")
        # (rclpy answers a rejected cancel with ERROR_NONE and no goal canceling)
        assert cancel.return_code in (CancelGoal.Response.ERROR_NONE, CancelGoal.Response.ERROR_REJECTED)
        assert not cancel.goals_canceling
        driver.release.set()
        answer = Client.wait(handle.get_result_async(), "the result", timeout=30.0)
        result = answer.result
        assert answer.status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
        assert result.error_code == CODES.OK and result.executed and len(driver.trajectories) == 1   # no stop sent


def test_a_jump_of_the_joints_while_the_node_plans_an_execution_ends_it_before_anything_is_sent(monkeypatch):
    """The palms placed elsewhere (a reset) after the node measured them to plan from: the plan starts where they
    were. The execution went on and was judged on the jump only once following, after the trajectory had been
    sent (before that, it waited for the trajectory's end until execution_timeout)."""
    with planner_with_stand_in("/jump_test", speed=1.0, step=0.01) as (plan, driver, action, node):
        cached = node.planners.get

        def get(part, settings):        # the planner, whose plan first waits for the node to see a jump
            planner = cached(part, settings)
            plan = planner.plan

            def plan_after_a_jump(request):
                jumps = node._joint_jumps[0]
                with driver.lock:
                    driver.position = driver.position + np.array([0.3, -0.2])
                deadline = time.monotonic() + 10.0
                while node._joint_jumps[0] == jumps:
                    assert time.monotonic() < deadline, "the node saw no jump"
                    time.sleep(0.01)
                return plan(request)

            monkeypatch.setattr(planner, "plan", plan_after_a_jump)
            return planner

        monkeypatch.setattr(node.planners, "get", get)
        handle = Client.wait(action.send_goal_async(reorient_goal()), "goal acceptance")
        result = Client.wait(handle.get_result_async(), "the result", timeout=30.0).result
        assert (result.error_code, result.executed) == (CODES.EXECUTION_FAILED, False), result.message
        assert "the joints jumped" in result.message and not driver.trajectories


def test_a_cancel_in_a_cruise_stops_the_palms_on_the_path_within_the_acceleration_limits():
    """Canceled at full speed, the palms slow down along the plan's path at most at max_acceleration and come to
    rest ahead, played from their motion as a joint_trajectory_controller plays the stop. The stop was a point at
    the last measured joints, which lag the palms: the palms overshot it, turned back (at 11 rad/s^2) and
    reversed onto it."""
    with planner_with_stand_in("/stop_test", speed=1.0, step=0.01) as (plan, driver, action, _):
        handle = Client.wait(action.send_goal_async(reorient_goal()), "goal acceptance")
        assert handle.accepted
        cruise = plan.times[np.flatnonzero(np.max(np.abs(plan.velocities), axis=1) >= 0.5 - 1e-9)[:2]]
        assert cruise[1] - cruise[0] > 1.0      # the first cruise of the plan: 1.4 s at 0.5 rad/s
        deadline = time.monotonic() + 60.0
        while (driver.playing() or (-1.0,))[0] < cruise[0] + 0.3:
            assert time.monotonic() < deadline, "the stand-in did not play the trajectory's first cruise"
            time.sleep(0.002)
        cancels = [handle.cancel_goal_async(), handle.cancel_goal_async()]      # twice: one stop
        answers = [Client.wait(cancel, "a cancel answer") for cancel in cancels]
        assert [len(a.goals_canceling) for a in answers] == [1, 0]
        answer = Client.wait(handle.get_result_async(), "the result", timeout=30.0)
        assert answer.status == GoalStatus.STATUS_CANCELED and answer.result.executed, answer.result.message
        deadline = time.monotonic() + 10.0
        while len(driver.trajectories) < 2 or driver.played[-1][0] < driver.trajectories[1].end + 0.5:
            assert time.monotonic() < deadline, "the stand-in did not get and play a stop"
            time.sleep(0.01)
        assert len(driver.trajectories) == 2
        stop = driver.trajectories[1]
        assert stop.times[0] < cruise[1] - cruise[0] + driver.trajectories[0].times[0]   # (still in the cruise)
        times, positions, velocities = (np.array(column) for column in zip(*driver.played))
        after = times >= stop.times[0]
        start_velocity = velocities[after][0]
        assert np.max(np.abs(start_velocity)) == pytest.approx(0.5, abs=1e-6)
        assert np.all(velocities[after] @ start_velocity >= 0.0)        # slowing down, never turning back
        # The stop decelerates at STOP_DECELERATION of max_acceleration, but for the error of the node's estimate
        # of where the palms are when the stop starts (this process runs the node, the stand-in and the clock: the
        # node lags): a cubic from the palms' state at the stop's arrival, (begin, v), to the stop point at rest
        # after duration T accelerates v/T -+ 6 error/T^2 at its ends, error = (stop - begin) - v T/2.
        rest, begin = positions[-1], positions[after][0]
        duration = stop.times[-1] - stop.times[0]
        error = np.abs(stop.positions[-1] - begin - 0.5 * duration * start_velocity)
        assert np.max(error) <= 0.5 * 0.1, error        # (the node lagged the palms by less than 0.1 s)
        deceleration = STOP_DECELERATION * np.array(SETTINGS.max_acceleration)
        accelerations = np.diff(velocities[after], axis=0) / driver.step
        assert np.all(np.abs(accelerations) <= deceleration + 6.0 * error / duration ** 2 + 1e-6), error
        # At rest on the plan's straight path, ahead of where the stop began, within its stopping distance.
        direction = start_velocity / np.linalg.norm(start_velocity)
        travelled = float((rest - begin) @ direction)
        assert np.linalg.norm(rest - begin - travelled * direction) < 1e-3
        stopping = 0.5 * np.linalg.norm(start_velocity) * np.max(np.abs(start_velocity) / deceleration)
        assert 0.0 < travelled <= stopping + np.linalg.norm(error) + 1e-9
        assert not np.any(velocities[-1])
