"""End to end over real DDS (loopback): bringup's planner and simulated driver, reorienting parts.

One ``cone-manipulator bringup --sim-time`` runs for the whole module. Its
driver starts in real time while the planner builds each part's graph
(plan-only warm-up requests), then runs as fast as it can
(``real_time_factor`` 0) for the executions, except where a cancel must land
while the palms move. Each test places the part with the driver's
``~/reset`` at the start of the node's warm-up plan (the flat-start opening,
or the point the planner picks inside the start state's shadow); the goals
are ones whose plans the core's simulator reaches at the driver's friction
(mu = 0.19, checked with ``experiments.verify_plan_by_simulation``).
"""

import json
import math
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
import pytest
import rclpy
from cone_manipulator_msgs.action import ReorientPart
from cone_manipulator_msgs.msg import ObjectState
from cone_manipulator_msgs.srv import Reorient, ResetSimulation
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from rclpy.action.client import ClientGoalHandle
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from cone_manipulator.core.params_file import load_document, node_parameters
from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm, angle_difference, flush_theta
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import PlanRequest
from cone_manipulator.ros.conversions import object_state_from_msg, part_to_msg, plan_request_to_msg, state_to_msg
from conftest import REPO_ROOT, process_output, start_ros_process, stop_process

pytestmark = [pytest.mark.ros, pytest.mark.timeout(110)]

PARTS = load_parts_library()
#: The simulated palms' friction (the driver's parameter; the paper's air table).
FRICTION = node_parameters(load_document((REPO_ROOT / "config" / "cone_manipulator.yaml").read_text()),
                           "cone_driver")["friction"]
START_TIMEOUT = 40.0
ANSWER_TIMEOUT = 60.0
#: Friction bound of the plans (the paper's); the simulated palms have mu = 0.19.
MU_MAX = 0.25
#: At rest, the simulated part's theta and the model's flush theta differ by the contacts' penetration in the
#: rigid-body simulation: under 0.1 mm across edges of 30 to 60 mm, a few 1e-3 rad (seen: below 1e-3).
THETA_TOLERANCE = 0.01
#: A state held this long counts as at rest (about the simulator's own rest test), s.
REST_TIME = 0.5
#: The part is where ~/reset placed it when its theta is this close to the flush theta, rad.
PLACED_TOLERANCE = 0.02
#: The palms move when a joint speed exceeds this, rad/s.
MOVING_SPEED = 1e-3
#: Joint states this long (by their stamps) without motion: the palms are held, not pausing in the plan (its holds
#: last the planner's settle time, 0.8 s), s.
HELD_TIME = 2.0


@dataclass(frozen=True)
class Case:
    """A part, start and goal states (edge, palm), and whether the part starts lying on the flat start palm."""

    part: str
    start: tuple[int, Palm]
    goal: tuple[int, Palm]
    flat: bool = False

    def states(self):
        part = PARTS[self.part]
        return mechanics.state_id(part, *self.start), mechanics.state_id(part, *self.goal)

    def request(self) -> PlanRequest:
        start, goal = self.states()
        return PlanRequest(start=start, goal=goal, flat_start=self.flat, mu_max=MU_MAX)


CASES = {
    "example": Case("example", (0, Palm.LEFT), (1, Palm.LEFT), flat=True),   # the paper's trial, 2 transitions
    "rectangle_2to1": Case("rectangle_2to1", (0, Palm.LEFT), (2, Palm.RIGHT)),   # 1 transition
    "pentagon": Case("pentagon", (0, Palm.LEFT), (4, Palm.LEFT)),   # 2 transitions, through e1/right
}
def stamp_seconds(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _describe_estimates(model: list[ObjectState]) -> str:
    """The estimates as runs of one state: "state from-to (count)", for the assertions' messages."""
    runs: list[list] = []
    for msg in model:
        state = str(object_state_from_msg(msg)) if msg.has_rest_state else f"none (lost={msg.lost})"
        if runs and runs[-1][0] == state:
            runs[-1][2:] = [stamp_seconds(msg), runs[-1][3] + 1]
        else:
            runs.append([state, stamp_seconds(msg), stamp_seconds(msg), 1])
    return "; ".join(f"{state} {first:.2f}-{last:.2f} s ({count})" for state, first, last, count in runs)


class Client:
    """This process's node (own context, spun in a thread): the services, the action, and recorded topics."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"end_to_end_test_{os.getpid()}", context=self.context)
        self.reorient = self.node.create_client(Reorient, "/cone_planner/reorient")
        self.reset = self.node.create_client(ResetSimulation, "/cone_driver/reset")
        self.driver_parameters = self.node.create_client(SetParameters, "/cone_driver/set_parameters")
        self.action = ActionClient(self.node, ReorientPart, "/cone_planner/reorient_part")
        self.lock = threading.Lock()
        self.simulation: list[ObjectState] = []
        self.model: list[ObjectState] = []
        self.joint_states: list[JointState] = []
        # The action's feedback as published: rclpy's ActionClient drops a goal's feedback that comes after its
        # result (ros2/rclpy#927), and feedback and result take separate channels (ros2/rclcpp#2612).
        self.feedback: list = []
        self.clock, self.clocks = -math.inf, 0    # the latest /clock (s) and how many came
        self.starts: dict[Case, tuple[float, float]] = {}   # where each case's plan starts (see the fixture)
        for topic, kind, store in (("/cone_driver/object_state", ObjectState, self.simulation),
                                   ("/cone_planner/object_state_estimate", ObjectState, self.model),
                                   ("/joint_states", JointState, self.joint_states),
                                   ("/cone_planner/reorient_part/_action/feedback", ReorientPart.Impl.FeedbackMessage,
                                    self.feedback)):
            self.node.create_subscription(kind, topic, lambda msg, store=store: self._store(store, msg), 2000)
        self.node.create_subscription(Clock, "/clock", self._on_clock, 1)     # the latest only: never behind
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, name="end-to-end client", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stopping.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _store(self, store: list, msg) -> None:
        with self.lock:
            store.append(msg)

    def _on_clock(self, msg: Clock) -> None:
        with self.lock:
            self.clock, self.clocks = msg.clock.sec + 1e-9 * msg.clock.nanosec, self.clocks + 1

    def sim_now(self) -> float:
        """The driver's simulated time now, s: a /clock that came after the call.

        The recorded topics lag on a loaded machine (seconds at real_time_factor 0: the driver outruns this
        process, whose queues keep 2000 messages), so a test reads them from this time on: older states may be
        the last execution's, alike to this one's (the same start, the same plan).
        """
        with self.lock:
            count = self.clocks
        self.wait_until(lambda: self.clocks >= count + 2, "/clock")   # the one the queue held may be older
        with self.lock:
            return self.clock

    def close(self) -> None:
        self.stopping.set()
        self.thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    @staticmethod
    def wait_until(condition, what: str, timeout: float = ANSWER_TIMEOUT):
        """Poll ``condition()`` until it is truthy (returned), failing the test after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not (value := condition()):
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} within {timeout} s")
            time.sleep(0.01)
        return value

    def wait(self, future, what: str, timeout: float = ANSWER_TIMEOUT):
        self.wait_until(future.done, what, timeout)
        return future.result()

    def on_spin_thread(self, function, *args):
        """``function(*args)`` run by the spinning thread: the action client's requests must be sent there.

        rclpy's ActionClient registers a request only after sending it: an answer the spinning thread takes
        meanwhile is dropped ("Ignoring unexpected goal response"), its future never done (ros2/rclpy#1123).
        """
        return self.wait(self.executor.create_task(function, *args), f"call of {function.__name__}")

    def send_goal(self, goal: ReorientPart.Goal) -> ClientGoalHandle:
        return self.wait(self.on_spin_thread(self.action.send_goal_async, goal), "goal acceptance")

    def feedback_of(self, handle: ClientGoalHandle) -> list[ReorientPart.Feedback]:
        """The feedback of ``handle``'s goal received so far."""
        goal_id = bytes(handle.goal_id.uuid)
        with self.lock:
            return [m.feedback for m in self.feedback if bytes(m.goal_id.uuid) == goal_id]

    def result(self, handle) -> ReorientPart.Result:
        return self.wait(self.on_spin_thread(handle.get_result_async), "action result").result

    def held_joints(self, since: float) -> tuple[float, ...] | None:
        """The latest joint positions if the joint states of the last HELD_TIME (by stamps), all stamped at
        ``since`` or later, have them."""
        with self.lock:
            latest = self.joint_states[-1] if self.joint_states else None
            for msg in reversed(self.joint_states):
                if stamp_seconds(msg) < since or np.abs(np.subtract(msg.position, latest.position)).max() > 1e-6:
                    return None
                if stamp_seconds(latest) - stamp_seconds(msg) >= HELD_TIME:
                    return tuple(latest.position)
        return None

    def call(self, client, request, timeout: float = ANSWER_TIMEOUT):
        return self.wait(client.call_async(request), f"answer of {client.srv_name}", timeout)

    def set_real_time_factor(self, value: float) -> None:
        request = SetParameters.Request(parameters=[Parameter("real_time_factor", value=float(value))
                                                    .to_parameter_msg()])
        assert self.call(self.driver_parameters, request).results[0].successful

    def place(self, case: Case, friction: float = FRICTION) -> None:
        """Reset the simulated part into the case's start (with ``friction``) and wait until it rests there."""
        part = PARTS[case.part]
        start, _ = case.states()
        phi, beta = self.starts[case]
        request = ResetSimulation.Request(part=part_to_msg(part), state=state_to_msg(start), flat=case.flat,
                                          flat_position=0.08, friction=float(friction))
        request.configuration.phi, request.configuration.beta = float(phi), float(beta)
        response = self.call(self.reset, request)
        assert response.success, response.message
        since = self.sim_now()      # the reset is done: states from then on are of the new placement
        theta = float(flush_theta(start.edge_normal_angle, start.palm, phi, beta))

        def placed() -> bool:
            # The joint states too: each topic of this process lags on its own (on a loaded machine, seconds at
            # real_time_factor 0), the tests read the palms' latest joint state.
            with self.lock:
                msg = self.simulation[-1] if self.simulation else None
                joints = self.joint_states[-1] if self.joint_states else None
            state = object_state_from_msg(msg) if msg is not None and msg.at_rest else None
            return state is not None and stamp_seconds(msg) >= since and \
                start.matches(state.edge_normal_angle, state.palm) and \
                abs(angle_difference(msg.theta, theta)) < PLACED_TOLERANCE and joints is not None and \
                stamp_seconds(joints) >= stamp_seconds(msg)

        self.wait_until(placed, f"rest in {start} after the reset", 20.0)

    def request(self, case: Case, execute: bool) -> Reorient.Request:
        return plan_request_to_msg(case.request(), part_to_msg(PARTS[case.part]), execute=execute)


@pytest.fixture(scope="module")
def nodes(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("bringup_logs")
    process = start_ros_process(["python", "-m", "cone_manipulator.cli", "bringup", "--sim-time",
                                 "--real-time-factor", "1", "--log-dir", str(log_dir)])
    yield process
    status = stop_process(process, timeout=20.0)
    output = process_output(process)
    assert status == 0 and "Traceback" not in output, output


@pytest.fixture(scope="module")
def client(nodes):
    test_client = Client()
    for service in (test_client.reorient, test_client.reset, test_client.driver_parameters):
        if not service.wait_for_service(timeout_sec=START_TIMEOUT):
            pytest.fail(f"service {service.srv_name} did not appear:\n{process_output(nodes)}")
    # Warm up the planner's caches (graph and crossings of each part) while the simulation runs in real time;
    # where the plans start is where the tests place the parts.
    for case in CASES.values():
        response = test_client.call(test_client.reorient, test_client.request(case, execute=False))
        assert response.success, response.message
        test_client.starts[case] = tuple(response.trajectory.points[0].positions)
    test_client.set_real_time_factor(0.0)
    yield test_client
    test_client.close()


@pytest.mark.parametrize("name", list(CASES))
def test_execute_reorients_the_simulated_part_to_the_goal(client, name):
    case = CASES[name]
    _, goal = case.states()
    client.place(case)
    response = client.call(client.reorient, client.request(case, execute=True))
    assert response.success and response.error_code == Reorient.Response.OK, response.message
    observed = response.observed_final_state
    assert response.executed and observed.source == ObjectState.SOURCE_SIMULATION and observed.at_rest
    state = object_state_from_msg(observed)
    assert state is not None and goal.matches(state.edge_normal_angle, state.palm), response.message
    assert abs(angle_difference(observed.theta, response.predicted_final_state.theta)) < THETA_TOLERANCE
    assert len([s for s in response.steps if s.from_state.edge_index != s.to_state.edge_index
                or s.from_state.palm != s.to_state.palm]) >= 1


def test_both_object_state_topics_publish_and_model_and_simulation_agree_at_rest(client):
    case = CASES["pentagon"]
    start, goal = case.states()
    # Frictionless, as the model: with friction the part may rest for a while past a frictionless boundary
    # before it falls, and there the two rightly differ.
    client.place(case, friction=0.0)
    with client.lock:
        begin = len(client.simulation), len(client.model)
    requested = client.sim_now()    # the request goes after it: this execution's states are stamped later
    response = client.call(client.reorient, client.request(case, execute=True))
    assert response.success, response.message
    end = response.observed_final_state

    def received() -> tuple:
        """The execution's simulated states and estimates received so far."""
        with client.lock:
            return client.simulation[begin[0]:], client.model[begin[1]:]

    def paired(simulation: list, model: list) -> list:
        """Pairs (simulated, estimate) at the same stamp where the part is at rest and the model held its state."""
        # The simulation calls the part at rest after REST_TIME without motion and still does at the instant the
        # palms cross a boundary (the fall starts from rest): the model too must have held its state that long.
        by_stamp = {stamp_seconds(m): m for m in simulation
                    if m.at_rest and object_state_from_msg(m) is not None and stamp_seconds(m) >= requested}
        settled, since, previous = [], -math.inf, None
        for m in model:
            state = object_state_from_msg(m) if m.has_rest_state else None
            since = stamp_seconds(m) if state != previous else since
            previous = state
            if state is not None and stamp_seconds(m) - since >= REST_TIME:
                settled.append(m)
        return [(by_stamp[stamp_seconds(m)], m) for m in settled if stamp_seconds(m) in by_stamp]

    def this_execution(model: list) -> list:
        """This execution's estimates: from the first one in the start state stamped after the request went.

        Until the node starts this execution's model, it estimates the last execution's state until it sees the
        reset (the joints jump, or the driver's part rests in another state), then no state. Not dated by this
        process's joint states: on a loaded machine its streams miss states (the driver's publishers keep the last
        10; at real_time_factor 0 the driver outruns this process), nor by the end's stamp (the node may see the
        end seconds late).
        """
        states = [object_state_from_msg(m) if m.has_rest_state else None for m in model]
        first = next((k for k, (m, state) in enumerate(zip(model, states)) if stamp_seconds(m) >= requested and
                      state is not None and start.matches(state.edge_normal_angle, state.palm)), len(model))
        return model[first:]

    def pair_after_the_end() -> bool:
        # Both streams miss states on a loaded machine (see received): wait for a pair of states at rest after
        # the end, at rest the streams go on.
        simulation, model = received()
        return any(stamp_seconds(sim) >= stamp_seconds(end) for sim, _ in paired(simulation, this_execution(model)))

    deadline = time.monotonic() + 20.0
    while not pair_after_the_end() and time.monotonic() < deadline:
        time.sleep(0.1)
    simulation, model = received()
    assert simulation and all(m.source == ObjectState.SOURCE_SIMULATION for m in simulation)
    assert model and all(m.source == ObjectState.SOURCE_MODEL for m in model)
    assert all(m.header.frame_id == "world" for m in simulation + model)
    history = _describe_estimates(model)
    model = this_execution(model)
    # The estimate is stamped with the joint states it follows, the driver's states with the same stamps:
    # pair them, wherever the simulated part is at rest in a rest state, during the execution and after it.
    pairs = paired(simulation, model)
    assert any(stamp_seconds(sim) >= stamp_seconds(end) for sim, _ in pairs), f"no pair at rest after the end: " \
        f"{history}"
    for sim, estimate in pairs:
        simulated, modelled = object_state_from_msg(sim), object_state_from_msg(estimate)
        assert modelled.matches(simulated.edge_normal_angle, simulated.palm), (sim, estimate, history)
        assert abs(angle_difference(sim.theta, estimate.theta)) < THETA_TOLERANCE, (sim.theta, estimate.theta)
    assert goal.matches(object_state_from_msg(pairs[-1][1]).edge_normal_angle, goal.palm)
    # While the palms move, the estimate goes through the plan's states, in order.
    tracked = [object_state_from_msg(m) for m in model if m.has_rest_state]
    visited = [state for k, state in enumerate(tracked) if k == 0 or state != tracked[k - 1]]
    planned = [response.steps[0].from_state] + [s.to_state for s in response.steps]
    planned = [(p.edge_index, p.palm) for k, p in enumerate(planned)
               if k == 0 or (p.edge_index, p.palm) != (planned[k - 1].edge_index, planned[k - 1].palm)]
    assert [(v.edge_index, int(v.palm)) for v in visited] == planned, history


def test_action_reports_feedback_for_every_step_and_its_cancel_holds_the_palms(client):
    assert client.action.wait_for_server(timeout_sec=START_TIMEOUT)
    case = CASES["pentagon"]
    goal = ReorientPart.Goal()
    plan_request_to_msg(case.request(), part_to_msg(PARTS[case.part]), msg=goal)

    client.place(case)
    handle = client.send_goal(goal)
    assert handle.accepted
    result = client.result(handle)
    assert result.success, result.message

    def every_step() -> list | None:   # the feedback has a topic of its own: the last of it may come after the result
        feedback = client.feedback_of(handle)
        return feedback if len(feedback) >= len(result.steps) else None

    feedback = client.wait_until(every_step, "feedback of every step")
    assert [f.step_index for f in feedback] == list(range(len(result.steps)))
    assert all(f.step_count == len(result.steps) for f in feedback)
    assert feedback[-1].predicted_state.edge_index == result.predicted_final_state.edge_index

    client.set_real_time_factor(1.0)   # slow enough to cancel while the palms move
    try:
        client.place(case)
        handle = client.send_goal(goal)
        since = client.sim_now()

        def moving_in_second_step() -> bool:   # a step may start with the palms held (a settle time)
            with client.lock:
                latest = client.joint_states[-1]
            feedback = client.feedback_of(handle)
            return bool(feedback) and feedback[-1].step_index >= 1 and stamp_seconds(latest) >= since and \
                np.abs(latest.velocity).max() > MOVING_SPEED

        client.wait_until(moving_in_second_step, "motion of the palms in the second step", 30.0)
        client.wait(client.on_spin_thread(handle.cancel_goal_async), "cancel answer")
        result = client.result(handle)
        assert (result.success, result.error_code) == (False, ReorientPart.Result.CANCELED), result.message
        # Held: joint states longer than any hold of the plan without motion, short of the trajectory's end.
        since = client.sim_now()     # the hold was sent
        held = client.wait_until(lambda: client.held_joints(since), "palms held (they still move)", 30.0)
        with client.lock:
            latest = f"latest joint state {client.joint_states[-1]}, object state {client.simulation[-1]}"
        assert np.abs(np.array(held) - np.array(result.trajectory.points[-1].positions)).max() > 0.05, latest
    finally:
        client.set_real_time_factor(0.0)


def reorient_command(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cone_manipulator.cli", "reorient", *args], capture_output=True,
                          text=True, timeout=90, env=dict(os.environ))


def test_reorient_command_plans_executes_and_refuses_with_a_message(client):
    planned = reorient_command("--part", "rectangle_2to1", "--from", "0/left", "--to", "2/right", "--mu-max", "0.25")
    assert planned.returncode == 0, planned.stdout + planned.stderr
    assert "plan for e0/left" in planned.stdout and "ok: plan:" in planned.stdout

    client.place(CASES["rectangle_2to1"])
    executed = reorient_command("--part", "rectangle_2to1", "--from", "0/left", "--to", "2/right", "--mu-max",
                                "0.25", "--execute", "--json")
    assert executed.returncode == 0, executed.stdout + executed.stderr
    answer = json.loads(executed.stdout)
    assert answer["success"] and answer["executed"] and answer["error"] == "OK"
    assert answer["observed_final_state"]["rest_state"]["edge_index"] == 2
    assert answer["observed_final_state"]["rest_state"]["palm"] == "right"
    assert answer["steps"] and answer["trajectory"]["points"]
    # The part rests in e2/right now: an execution from e0/left is refused before the palms move.
    wrong_start = reorient_command("--part", "rectangle_2to1", "--from", "0/left", "--to", "2/right", "--execute")
    assert wrong_start.returncode == 1, wrong_start.stdout + wrong_start.stderr
    assert "failed (INVALID_START)" in wrong_start.stdout and "the part rests in e2/right" in wrong_start.stdout

    no_edge = reorient_command("--part", "example", "--from", "9/left", "--to", "1/left")
    assert no_edge.returncode == 2 and "part 'example' has hull edges 0 to 3" in no_edge.stderr

    refused = reorient_command("--part", "example", "--from", "0/left", "--to", "3/left", "--goal-theta",
                               f"{math.pi:.4f}")
    assert refused.returncode == 1, refused.stdout + refused.stderr
    assert "failed (INVALID_GOAL)" in refused.stdout and "theta" in refused.stdout
