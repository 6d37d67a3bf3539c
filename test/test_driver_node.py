"""End-to-end tests of the ``cone_driver`` node over real DDS (loopback).

The driver runs in a subprocess with the test's ROS environment (conftest.py);
this process talks to it as a client would: trajectories on
``/cone_driver/joint_trajectory``, the ``~/reset`` service, and what it
publishes. For the ros2_control backend this process also plays the
controller: it receives the forwarded trajectory and publishes the
broadcaster's joint states.
"""

import importlib
import math
import os
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm, flat_palm_beta
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.trajectory import time_parameterise
from cone_manipulator.ros.conversions import joint_trajectory_from_msg, trajectory_from_msg, trajectory_to_msg
from cone_manipulator.ros import driver_node
from cone_manipulator.ros.driver_node import DIAGNOSTICS_PERIOD, ActiveTrajectory, JointLimits, Placement, place_part
from cone_manipulator_msgs.msg import ObjectState, RestState
from cone_manipulator_msgs.srv import ResetSimulation
from conftest import process_output, stop_process

pytestmark = [pytest.mark.ros, pytest.mark.timeout(60)]

DRIVER = ["python", "-m", "cone_manipulator.ros.driver_node", "--ros-args",
          "--params-file", "config/cone_manipulator.yaml"]
PREFIX = "/cone_driver"
PHI0, BETA0 = 0.5 * math.pi, 0.0  # the initial configuration of config/cone_manipulator.yaml
PARTS = load_parts_library()
START_TIMEOUT = 30.0  # start-up and discovery
MOVE_TIMEOUT = 15.0


def start_driver(ros_process, *parameters: str):
    """The driver in a subprocess, with the project's parameters file and ``name:=value`` overrides."""
    args = list(DRIVER)
    for parameter in parameters:
        args += ["-p", parameter]
    return ros_process(args)


def duration(seconds: float) -> Duration:
    whole = math.floor(seconds)
    return Duration(sec=int(whole), nanosec=int(round((seconds - whole) * 1e9)))


def trajectory(points, joint_names=("hinge", "tilt")) -> JointTrajectory:
    """A trajectory from (time, positions) pairs."""
    msg = JointTrajectory()
    msg.joint_names = list(joint_names)
    msg.points = [JointTrajectoryPoint(positions=[float(v) for v in positions], time_from_start=duration(t))
                  for t, positions in points]
    return msg


def diagnostic_values(array: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for status in array.status if status.name.startswith("cone_driver")
            for kv in status.values}


class Client:
    """A node of this test process (own context) that records what the driver publishes."""

    TOPICS = {"joint_states": ("/joint_states", JointState), "object_state": (PREFIX + "/object_state", ObjectState),
              "diagnostics": ("/diagnostics", DiagnosticArray), "markers": (PREFIX + "/markers", MarkerArray),
              "clock": ("/clock", Clock)}

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"driver_test_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {key: [] for key in self.TOPICS}
        self.wall: dict[str, list] = {key: [] for key in self.TOPICS}
        for key, (topic, msg_type) in self.TOPICS.items():
            self.node.create_subscription(msg_type, topic, self._recorder(key), 50)
        self.trajectory_publisher = self.node.create_publisher(JointTrajectory, PREFIX + "/joint_trajectory", 10)

    def _recorder(self, key: str):
        def record(msg) -> None:
            self.received[key].append(msg)
            self.wall[key].append(time.monotonic())
        return record

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for(self, predicate, timeout: float, what: str, process=None):
        """Spin until ``predicate()`` is truthy; return its value."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            if process is not None and process.poll() is not None:
                pytest.fail(f"the driver ended (status {process.returncode}) while waiting for {what}:\n"
                            f"{process_output(process)}")
            self.executor.spin_once(timeout_sec=0.02)
        output = f"\ndriver output:\n{process_output(process)}" if process is not None else ""
        pytest.fail(f"timed out after {timeout} s waiting for {what}{output}")

    def last(self, key: str):
        return self.received[key][-1] if self.received[key] else None

    def joints(self) -> np.ndarray | None:
        msg = self.last("joint_states")
        return None if msg is None else np.array(msg.position)

    def wait_ready(self, process) -> None:
        """Wait until the driver publishes and sees our trajectory publisher."""
        self.wait_for(lambda: self.received["joint_states"] and self.received["diagnostics"]
                      and self.trajectory_publisher.get_subscription_count() > 0,
                      START_TIMEOUT, "the driver's first joint_states and diagnostics", process)

    def wait_joints(self, target, timeout: float, process, tol: float = 1e-4) -> None:
        target = np.asarray(target, dtype=float)
        self.wait_for(lambda: self.joints() is not None and np.max(np.abs(self.joints() - target)) < tol,
                      timeout, f"joint_states at {target.tolist()} (last {self.joints()})", process)

    def diagnostics(self) -> dict[str, str]:
        return diagnostic_values(self.last("diagnostics")) if self.last("diagnostics") else {}

    def wait_diagnostic(self, key: str, value: str, process) -> None:
        self.wait_for(lambda: self.diagnostics().get(key) == value, 10.0, f"{key} = {value} in /diagnostics", process)

    def wait_rejections(self, count: int, process) -> dict[str, str]:
        return self.wait_for(lambda: (values := self.diagnostics()) and int(values["trajectories_rejected"]) >= count
                             and values, 10.0, f"{count} rejected trajectories in /diagnostics", process)

    def call(self, service_type, name: str, request, process, timeout: float = 10.0):
        client = self.node.create_client(service_type, name)
        self.wait_for(client.service_is_ready, START_TIMEOUT, f"service {name}", process)
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"an answer of {name}", process)
        return future.result()


@pytest.fixture
def client():
    test_client = Client()
    yield test_client
    test_client.close()


def assert_clean_exit(process) -> None:
    """Ctrl-C ends the driver with status 0 and no traceback."""
    status = stop_process(process)
    output = process_output(process)
    assert status == 0, output
    assert "Traceback" not in output, output


def rest_state_of(msg: ObjectState) -> tuple[int, Palm] | None:
    return (msg.rest_state.edge_index, Palm(msg.rest_state.palm)) if msg.has_rest_state else None


# ---------------------------------------------------------------- following, replacing, the object state

def test_the_planners_knot_points_played_as_splines_reproduce_its_profile():
    """The message carries only the profile's knots; the driver's cubic splines through them are the profile."""
    waypoints = [(1.2, 0.0), (1.2, 0.4), (1.6, 0.1), (1.0, -0.3)]
    trajectory = time_parameterise(waypoints, {1: 0.3, 2: 0.5}, max_velocity=[0.5, 0.5], max_acceleration=[2.0, 2.0])
    msg = trajectory_to_msg(trajectory)
    assert 4 <= len(msg.points) <= len(trajectory.times) // 5
    arrays = trajectory_from_msg(msg)
    assert arrays.velocities is not None
    played = ActiveTrajectory.starting(2.0, waypoints[0], *arrays)
    times = np.linspace(0.0, trajectory.duration, 2001)
    exact = trajectory.sample(times)[0]
    spline = np.array([played.setpoint(2.0 + t) for t in times])
    assert np.max(np.abs(spline - exact)) < 1e-8
    # Its peak speeds are those of the profile (at its knots), within the limits: the driver accepts it.
    speeds = np.abs(np.diff(exact, axis=0) / np.diff(times)[:, None]).max(axis=0)
    assert np.allclose(played.peak_speeds(), speeds, rtol=1e-3) and np.all(played.peak_speeds() <= 0.5 * (1 + 1e-6))
    linear = ActiveTrajectory(played.times, played.positions)       # positions only: straight between points
    assert np.max(np.abs(np.array([linear.setpoint(2.0 + t) for t in times]) - exact)) > 1e-3
    assert np.array_equal(played.setpoint(1.0), waypoints[0]) and np.allclose(played.setpoint(99.0), waypoints[-1])
    # No accelerations in the message (a joint_trajectory_controller would switch to quintic splines, which
    # leave the profile at its acceleration jumps); the core trajectory recovers them from the velocities.
    assert all(len(p.accelerations) == 0 for p in msg.points)
    recovered = joint_trajectory_from_msg(msg).sample(times)
    for got, want in zip(recovered, trajectory.sample(times)):
        assert np.max(np.abs(got - want)) < 1e-8


def test_profiles_at_the_speed_limit_with_short_cruises_pass_the_drivers_speed_checks():
    """Times are whole nanoseconds in the message: its positions are the profile's at those times.

    A cruise of 1.4 ns was sent 1 ns long with the positions 1.4 ns apart (the tilt at 0.7 rad/s between them,
    limit 0.5), and cruises up to some 0.3 ms were half a nanosecond short: the driver refused such plans.
    """
    v, a = np.array([0.37, 0.5]), np.array([1.7, 2.0])
    for direction in (np.array([0.0, 1.0]), np.array([0.6, -0.8]), np.array([-1.0, 0.0])):
        speed = np.min(v[direction != 0] / np.abs(direction[direction != 0]))         # along the path
        acceleration = np.min(a[direction != 0] / np.abs(direction[direction != 0]))
        for cruise in np.geomspace(1.1e-9, 1e-3, 60):
            end = np.array([1.5, 0.1]) + direction * (speed**2 / acceleration + speed * cruise)
            planned = time_parameterise([(1.5, 0.1), end], max_velocity=v, max_acceleration=a)
            assert not planned.check_limits(v, a)
            msg = trajectory_to_msg(planned)
            arrays = trajectory_from_msg(msg, max_velocity=v)      # raises when a chord is above the limit
            assert np.all(ActiveTrajectory(*arrays).peak_speeds() <= v * (1 + 1e-6))
            exact = planned.sample(arrays.times)
            assert np.allclose(arrays.positions, exact[0], rtol=0.0, atol=1e-12)
            # (a knot at rest keeps its zero velocities: within half a nanosecond of a ramp's end)
            assert np.allclose(arrays.velocities, exact[1], rtol=0.0, atol=0.5e-9 * a.max())
            assert np.array_equal(arrays.positions[-1], planned.positions[-1]) and not np.any(arrays.velocities[-1])


def test_the_simulated_rig_keeps_each_joints_speed_limit():
    """With limits [0.2, 0.5] the hinge moves at 0.2 rad/s at most (it moved at the larger limit, 0.5)."""
    part = load_parts_library()["rectangle_2to1"]
    limits = JointLimits(bounds=((0.1, 3.0), (-1.5, 1.5)), max_velocity=(0.2, 0.5))
    rig, _ = place_part(part, 0.0, 0.25, Placement(mechanics.state_id(part, 0, Palm.LEFT), 1.2, 0.0), limits)
    assert rig.joint_speed_limits == (0.2, 0.5)
    rig.command(1.21, 0.0)
    rig.step()
    assert rig.observe().phi_velocity == pytest.approx(0.2)


def test_valid_trajectory_is_followed_and_the_part_rests_in_the_expected_state(ros_process, client):
    driver = start_driver(ros_process)
    client.wait_ready(driver)
    assert np.allclose(client.joints(), [PHI0, BETA0], atol=1e-9)
    final = (PHI0 - 0.1, BETA0 + 0.15)
    part, state = PARTS["example"], mechanics.state_id(PARTS["example"], 0, Palm.LEFT)
    expected = mechanics.check_state(part, state, *final, palm_length=0.25)
    assert expected.stable  # the move stays inside the state's shadow
    client.trajectory_publisher.publish(trajectory([(0.5, (PHI0 - 0.05, BETA0 + 0.075)), (1.0, final)]))
    client.wait_joints(final, MOVE_TIMEOUT, driver)
    start = len(client.received["object_state"])
    rest = client.wait_for(lambda: next((m for m in client.received["object_state"][start:] if m.at_rest), None),
                           MOVE_TIMEOUT, "the part at rest after the move", driver)
    assert rest.source == ObjectState.SOURCE_SIMULATION and rest.header.frame_id == "world"
    assert not rest.lost and rest.left_palm_contact and rest.right_palm_contact
    assert rest_state_of(rest) == (0, Palm.LEFT)
    assert rest.theta == pytest.approx(expected.pose.theta, abs=0.02)
    assert (rest.x, rest.y) == pytest.approx(tuple(expected.pose.cg_world), abs=2e-3)
    velocities = np.array([m.velocity for m in client.received["joint_states"]])
    assert np.max(np.abs(velocities)) <= 0.5 * (1 + 1e-6)
    assert client.diagnostics()["trajectories_accepted"] == "1"
    assert_clean_exit(driver)


def test_new_trajectory_replaces_the_running_one_from_the_current_state(ros_process, client):
    driver = start_driver(ros_process)
    client.wait_ready(driver)
    client.trajectory_publisher.publish(trajectory([(2.0, (PHI0, 0.2))]))  # 0.1 rad/s
    client.wait_for(lambda: client.joints()[1] > 0.05, MOVE_TIMEOUT, "the tilt past 0.05 rad", driver)
    switch_beta = client.joints()[1]
    switch_index = len(client.received["joint_states"])
    client.trajectory_publisher.publish(trajectory([(0.5, (PHI0, 0.0))]))
    client.wait_joints((PHI0, 0.0), MOVE_TIMEOUT, driver)
    client.spin_for(2.0)  # past the end of the first trajectory: it must not resume
    betas = np.array([m.position[1] for m in client.received["joint_states"][switch_index:]])
    assert np.max(betas) < switch_beta + 0.03  # turned back within a few control periods
    assert abs(betas[-1]) < 1e-4
    # Starting from the current position, the second trajectory needs about 0.1 rad/s; a start from
    # elsewhere would show as a jump (a move at the 0.5 rad/s limit).
    speeds = np.abs([m.velocity[1] for m in client.received["joint_states"][switch_index:]])
    assert np.max(speeds) < 0.2
    assert client.diagnostics()["trajectories_accepted"] == "2"


def test_a_trajectory_replacing_a_moving_one_goes_on_from_its_velocity(ros_process, client):
    """A stop (one point, zero velocity, reached by a constant deceleration from the current motion) replacing a
    planned move in its cruise: the tilt slows down steadily, as a joint_trajectory_controller plays it from its
    current state (it started at rest: the tilt stopped dead within a control period, then sped up again)."""
    driver = start_driver(ros_process)
    client.wait_ready(driver)
    planned = time_parameterise([(PHI0, BETA0), (PHI0, BETA0 + 0.8)], max_velocity=[0.5, 0.5],
                                max_acceleration=[2.0, 2.0])
    client.trajectory_publisher.publish(trajectory_to_msg(planned))
    client.wait_for(lambda: client.joints()[1] > 0.25, MOVE_TIMEOUT, "the tilt in its cruise", driver)
    switch = len(client.received["joint_states"])
    beta = client.joints()[1]
    stop_time, speed = 1.0, 0.5      # (monotone for a lag of the measured tilt up to stop_time / 6)
    stop = trajectory([(stop_time, (PHI0, beta + 0.5 * speed * stop_time))])
    stop.points[0].velocities = [0.0, 0.0]
    client.trajectory_publisher.publish(stop)
    client.wait_joints((PHI0, beta + 0.5 * speed * stop_time), MOVE_TIMEOUT, driver)
    client.spin_for(0.5)
    velocities = np.array([m.velocity[1] for m in client.received["joint_states"][switch:]])
    assert velocities[0] > 0.45 and abs(velocities[-1]) < 1e-9
    assert np.all(np.diff(velocities) <= 1e-6)      # slowing down all the way, never again faster
    assert client.diagnostics()["trajectories_accepted"] == "2"


def test_joint_order_swapped_is_accepted(ros_process, client):
    driver = start_driver(ros_process)
    client.wait_ready(driver)
    client.trajectory_publisher.publish(trajectory([(0.5, (0.05, PHI0 + 0.05))], joint_names=("tilt", "hinge")))
    client.wait_joints((PHI0 + 0.05, 0.05), MOVE_TIMEOUT, driver)
    assert client.diagnostics()["trajectories_rejected"] == "0"


# ---------------------------------------------------------------- what a joint_trajectory_controller rejects

def _bad(points, joint_names=("hinge", "tilt")) -> JointTrajectory:
    return trajectory(points, joint_names)


def _mismatched() -> JointTrajectory:
    msg = _bad([(1.0, (PHI0, 0.1))])
    msg.points[0].positions = [PHI0, 0.1, 0.0]
    return msg


def _spline_too_fast() -> JointTrajectory:
    """At rest at both points, 0.45 rad/s on average: the spline through them peaks at 1.5 times that."""
    msg = _bad([(0.0, (PHI0, BETA0)), (1.0, (PHI0, BETA0 + 0.45))])
    for point in msg.points:
        point.velocities = [0.0, 0.0]
    return msg


def _moving_at_the_end() -> JointTrajectory:
    """A joint_trajectory_controller (Jazzy) rejects it: allow_nonzero_velocity_at_trajectory_end is false."""
    msg = _bad([(1.0, (PHI0, 0.05)), (2.0, (PHI0, 0.1))])
    msg.points[0].velocities, msg.points[1].velocities = [0.0, 0.05], [0.0, 0.05]
    return msg


BAD_TRAJECTORIES = {
    "empty points": (lambda: _bad([]), "no points"),
    "unknown joint": (lambda: _bad([(1.0, (PHI0, 0.1))], ("hinge", "wrist")), "unknown: ['wrist']"),
    "missing joint": (lambda: _bad([(1.0, (PHI0,))], ("hinge",)), "missing: ['tilt']"),
    "NaN position": (lambda: _bad([(1.0, (PHI0, math.nan))]), "NaN"),
    "negative time": (lambda: _bad([(-0.5, (PHI0, 0.05)), (1.0, (PHI0, 0.1))]), "-0.500000 s is negative"),
    "times not increasing": (lambda: _bad([(1.0, (PHI0, 0.05)), (0.5, (PHI0, 0.1))]), "increase strictly"),
    "mismatched sizes": (_mismatched, "3 values for 2 joints"),
    "position out of limits": (lambda: _bad([(10.0, (2.9, 0.0))]), "outside the joint limits"),
    "speed above limits": (lambda: _bad([(0.1, (PHI0, 0.3))]), "above the limit"),
    "moving at the end": (_moving_at_the_end, "point 1 (the last): tilt velocity is not zero"),
    "spline between the points too fast": (_spline_too_fast, "tilt moves at up to 0.675000 rad/s"),
}


class TestOneDriver:
    """Cases that share one driver (started once for the class, to keep the file fast)."""

    @pytest.fixture(scope="class")
    @classmethod
    def shared(cls):
        from conftest import start_ros_process

        driver = start_ros_process(DRIVER)
        test_client = Client()
        try:
            test_client.wait_ready(driver)
            yield driver, test_client
        finally:
            test_client.close()
            stop_process(driver)

    @pytest.mark.parametrize("case", list(BAD_TRAJECTORIES))
    def test_bad_trajectory_is_rejected_and_the_joints_do_not_move(self, shared, case):
        driver, client = shared
        make, reason = BAD_TRAJECTORIES[case]
        before = int(client.diagnostics()["trajectories_rejected"])
        client.trajectory_publisher.publish(make())
        values = client.wait_rejections(before + 1, driver)
        assert reason in values["last_rejection"]
        assert values["trajectories_accepted"] == "0"
        status = [s for s in client.last("diagnostics").status if s.name.startswith("cone_driver")][0]
        assert status.level == status.WARN and reason in status.message
        client.spin_for(0.2)
        assert np.allclose(client.joints(), [PHI0, BETA0], atol=1e-9)
        assert "trajectory rejected" in process_output(driver)

    def test_markers_show_both_palms_and_the_part(self, shared):
        driver, client = shared
        start = len(client.received["markers"])
        markers = client.wait_for(lambda: client.received["markers"][start:], 10.0, "markers", driver)[-1].markers
        assert [m.type for m in markers] == [Marker.LINE_STRIP] * 3
        assert all(m.header.frame_id == "world" for m in markers)
        left, right, part = markers
        assert (left.points[0].x, left.points[0].y) == (0.0, 0.0)
        assert left.points[1].x == pytest.approx(-0.25 * math.sin(PHI0 / 2))
        assert right.points[1].x == pytest.approx(0.25 * math.sin(PHI0 / 2))
        assert len(part.points) == PARTS["example"].outline.shape[0] + 1  # closed outline

    def test_parameters_are_validated_at_run_time(self, shared):
        driver, client = shared
        request = SetParameters.Request(parameters=[ParameterMsg(name="max_velocity", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[-1.0, 0.5]))])
        result = client.call(SetParameters, PREFIX + "/set_parameters", request, driver).results[0]
        assert not result.successful and "max_velocity must be two finite positive speeds" in result.reason
        # A speed limit far above a quasi-static palm's (here once hung the physics thread in its first step).
        request = SetParameters.Request(parameters=[ParameterMsg(name="max_velocity", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[1e300, 1e300]))])
        result = client.call(SetParameters, PREFIX + "/set_parameters", request, driver).results[0]
        assert not result.successful and "max_velocity must be two speeds" in result.reason
        # This driver runs in real time (no use_sim_time): a real_time_factor was taken and did nothing.
        request = SetParameters.Request(parameters=[ParameterMsg(name="real_time_factor", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=0.0))])
        result = client.call(SetParameters, PREFIX + "/set_parameters", request, driver).results[0]
        assert not result.successful and "real_time_factor applies only to the sim backend with use_sim_time; " \
            "this driver runs in real time" in result.reason
        assert client.diagnostics()["real_time_factor"] == "1"
        request = SetParameters.Request(parameters=[ParameterMsg(name="beta_max", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=0.05))])
        assert client.call(SetParameters, PREFIX + "/set_parameters", request, driver).results[0].successful
        before = int(client.diagnostics()["trajectories_rejected"])
        client.trajectory_publisher.publish(trajectory([(1.0, (PHI0, 0.1))]))  # inside the old limits only
        assert "outside the joint limits" in client.wait_rejections(before + 1, driver)["last_rejection"]


# ---------------------------------------------------------------- reset, clock, start-up, ros2_control

#: Ends of declared ranges the driver refuses on account of another parameter (checked together).
DRIVER_TOGETHER = {("phi_min", "maximum"), ("phi_max", "minimum"), ("beta_min", "maximum"), ("beta_max", "minimum"),
                   ("control_rate", "maximum"), ("publish_rate", "maximum"), ("marker_rate", "maximum"),
                   ("initial_phi", "minimum"), ("initial_phi", "maximum")}     # within phi_min and phi_max


def test_every_hinge_opening_is_declared_inside_zero_to_pi():
    """phi = 0 or pi is no cone: a declared range that includes them says they are valid (initial_phi did)."""
    for spec in (s for s in driver_node.PARAMETERS if "phi" in s.name):
        assert 0.0 < spec.minimum and spec.maximum < math.pi, spec.name


@pytest.mark.parametrize("spec", [s for s in driver_node.PARAMETERS if s.minimum is not None], ids=lambda s: s.name)
def test_each_end_of_a_declared_range_is_a_value_the_driver_accepts(spec):
    """The declared range is what the driver takes: it declared initial_flat_position from 0 and the hinge limits
    from 0 to pi, and refused 0 (and pi) at its start, after bringup's check had passed them."""
    defaults = {s.name: s.default for s in driver_node.PARAMETERS}
    for end in ("minimum", "maximum"):
        if (spec.name, end) in DRIVER_TOGETHER:
            continue
        value = getattr(spec, end)
        value = [float(value)] * 2 if isinstance(spec.default, list) else type(spec.default)(value)
        assert driver_node.parameter_problems({spec.name: value}, defaults) == [], (spec.name, end)


def test_reset_places_the_part_and_refuses_bad_requests(ros_process, client):
    driver = start_driver(ros_process)
    client.wait_ready(driver)
    client.wait_diagnostic("friction", "0.19", driver)        # the params file's
    request = ResetSimulation.Request()      # friction not given: kept (a default of 0 made the part frictionless)
    request.part.name = "rectangle_2to1"
    request.state = RestState(edge_index=0, palm=RestState.RIGHT)
    request.configuration.phi, request.configuration.beta = 1.2, 0.05  # at pi/2 the rectangle fills the corner
    answer = client.call(ResetSimulation, PREFIX + "/reset", request, driver)
    assert answer.success, answer.message
    client.wait_joints((1.2, 0.05), 5.0, driver, tol=1e-9)
    start = len(client.received["object_state"])
    rest = client.wait_for(lambda: next((m for m in client.received["object_state"][start:] if m.at_rest), None),
                           MOVE_TIMEOUT, "the part at rest after the reset", driver)
    assert rest_state_of(rest) == (0, Palm.RIGHT)
    client.wait_diagnostic("part", "rectangle_2to1", driver)
    assert client.diagnostics()["friction"] == "0.19"

    bad = ResetSimulation.Request()
    bad.state = RestState(edge_index=7, palm=RestState.LEFT)
    bad.configuration.phi = PHI0
    answer = client.call(ResetSimulation, PREFIX + "/reset", bad, driver)
    assert not answer.success and "edge_index 7 does not exist" in answer.message
    bad.state.edge_index, bad.configuration.phi = 0, 3.0
    answer = client.call(ResetSimulation, PREFIX + "/reset", bad, driver)
    assert not answer.success and "outside the joint limits" in answer.message
    bad.configuration.phi, bad.friction = PHI0, 1e9      # beyond the friction parameter's range
    answer = client.call(ResetSimulation, PREFIX + "/reset", bad, driver)
    assert not answer.success and "friction must be in [0, 10], got 1e+09" in answer.message
    bad.friction = -1.0      # a centre of gravity without an outline: it was ignored (the part kept as it was)
    bad.part.has_center_of_gravity, bad.part.center_of_gravity.x = True, 0.01
    answer = client.call(ResetSimulation, PREFIX + "/reset", bad, driver)
    assert not answer.success and "center_of_gravity can only be given with an outline" in answer.message
    bad.part.has_center_of_gravity = False

    flat = ResetSimulation.Request(flat=True, flat_position=0.1, friction=0.3)
    flat.state = RestState(edge_index=0, palm=RestState.LEFT)
    flat.configuration.phi = PHI0
    answer = client.call(ResetSimulation, PREFIX + "/reset", flat, driver)
    assert answer.success, answer.message
    client.wait_joints((PHI0, flat_palm_beta(PHI0, Palm.LEFT)), 5.0, driver, tol=1e-9)
    start = len(client.received["object_state"])
    state = client.wait_for(lambda: client.received["object_state"][start + 1:], 5.0, "object states", driver)[-1]
    assert state.left_palm_contact and not state.right_palm_contact and not state.lost
    client.wait_diagnostic("friction", "0.3", driver)


def test_use_sim_time_publishes_clock_faster_than_real_time(ros_process, client):
    driver = start_driver(ros_process, "use_sim_time:=true", "real_time_factor:=0.0")
    client.wait_ready(driver)
    client.wait_for(lambda: len(client.received["clock"]) > 10, 10.0, "/clock", driver)
    first_sim, first_wall = client.received["clock"][-1].clock, client.wall["clock"][-1]
    client.trajectory_publisher.publish(trajectory([(4.0, (PHI0, 0.2))]))  # 4 s of sim time
    client.wait_joints((PHI0, 0.2), MOVE_TIMEOUT, driver)
    last_sim, last_wall = client.received["clock"][-1].clock, client.wall["clock"][-1]
    stamp = client.last("joint_states").header.stamp     # sim time of the joint state that reached the end
    # The joints come within wait_joints' tolerance of the last point up to a control period early. (The
    # stamp, not the last /clock received: under load this process can take the clock in late.)
    reached = (stamp.sec - first_sim.sec) + 1e-9 * (stamp.nanosec - first_sim.nanosec)
    assert reached >= 4.0 - 0.05
    sim_elapsed = (last_sim.sec - first_sim.sec) + 1e-9 * (last_sim.nanosec - first_sim.nanosec)
    assert sim_elapsed / (last_wall - first_wall) > 2.0  # as fast as the machine allows: well above real time
    assert abs((stamp.sec + 1e-9 * stamp.nanosec) - (last_sim.sec + 1e-9 * last_sim.nanosec)) < 1.0  # sim-time stamps
    assert client.diagnostics()["clock_source"] == "true"
    # The diagnostics timer runs on sim time: about once per simulated second, far more than once per wall second.
    # Counted by their (sim-time) stamps within the move, once they have all come in (a loaded client takes
    # messages in late, so their arrival times say little).
    def seconds(t) -> float:
        return t.sec + 1e-9 * t.nanosec

    def during() -> list:
        return [m for m in client.received["diagnostics"]
                if seconds(first_sim) <= seconds(m.header.stamp) <= seconds(stamp)]

    client.wait_for(lambda: any(seconds(m.header.stamp) > seconds(stamp) for m in client.received["diagnostics"]),
                    10.0, "a diagnostics message after the move", driver)
    assert len(during()) >= 2 and len(during()) > (last_wall - first_wall) / DIAGNOSTICS_PERIOD
    assert all(m.header.stamp.sec < 1000 for m in during())  # sim time starts at 0; wall time is ~1.8e9 s


def test_rates_the_sim_cannot_run_as_given_are_warned_with_the_rates_it_runs(ros_process, client):
    """A control period is a whole number of physics steps and publications come every n-th period: 250 Hz ran at
    300 Hz and a publish_rate of 40 Hz at 37.5 Hz with nothing said but the diagnostics' effective rates."""
    driver = start_driver(ros_process, "control_rate:=250.0", "publish_rate:=40.0")
    client.wait_ready(driver)
    client.wait_diagnostic("control_rate_effective", "300", driver)
    assert (client.diagnostics()["publish_rate_effective"], client.diagnostics()["marker_rate_effective"]) == (
        "37.5", "10")
    assert "control_rate 250 Hz runs at 300 Hz; publish_rate 40 Hz runs at 37.5 Hz: the nearest whole number of " \
           "600 Hz physics steps a control period" in process_output(driver), process_output(driver)
    assert "marker_rate" not in process_output(driver)


def test_without_a_params_file_the_driver_accepts_the_limits_the_planner_plans_within(ros_process, client):
    """Both nodes run bare (``ros2 run`` without parameters): the driver's limits are the planner's defaults (its
    default phi_max was 2.6 against the planner's pi - 0.2: 16 of the example part's plans were rejected)."""
    from cone_manipulator.ros.planner_node import PARAMETERS as PLANNER_PARAMETERS
    from cone_manipulator.ros.driver_node import PARAMETERS as DRIVER_PARAMETERS

    planner = {spec.name: spec.default for spec in PLANNER_PARAMETERS}
    assert {spec.name: spec.default for spec in DRIVER_PARAMETERS if spec.name in planner} == {
        name: planner[name] for name in ("phi_min", "phi_max", "beta_min", "beta_max", "max_velocity", "palm_length",
                                         "joint_names", "parts_library")}
    driver = ros_process(["python", "-m", "cone_manipulator.ros.driver_node"])
    client.wait_ready(driver)
    edge = (planner["phi_max"] - 0.01, planner["beta_max"] - 0.01)    # inside the planner's limits, at their edge
    client.trajectory_publisher.publish(trajectory([(2.0 * max(edge[0] - PHI0, edge[1]) / 0.4, edge)]))
    client.wait_joints(edge, 2.0 * MOVE_TIMEOUT, driver)
    assert client.diagnostics()["trajectories_rejected"] == "0"


@pytest.mark.parametrize("parameters, reason", [
    (("phi_min:=2.7",), "phi_min < phi_max"),
    (("part:=no_such_part",), "known parts"),
    (("backend:=ros2_control", "controller_joint_states_topic:=/joint_states"), "would loop"),
    (("backend:=ros2_control", "controller_name:=9jtc"), "controller_name gives '9jtc/joint_trajectory', which is "
                                                          "not a valid topic name: failed to resolve name: topic name "
                                                          "token must not start with a number"),
    (("initial_placement:=flat", "initial_flat_position:=0.3"), "off the palm"),
])
def test_bad_parameters_stop_the_start_with_a_reason(ros_process, parameters, reason):
    driver = start_driver(ros_process, *parameters)
    assert driver.wait(timeout=START_TIMEOUT) == 1
    driver.reader.join(timeout=5.0)
    output = process_output(driver)
    assert "cannot start" in output and reason in output and "Traceback" not in output


@pytest.mark.parametrize("node", ["cone_driver", "cone_planner"])
def test_a_params_file_rcl_cannot_parse_stops_the_start_with_its_reason(ros_process, tmp_path, node):
    """Both nodes printed a traceback of rclpy.init."""
    params = tmp_path / "params.yaml"
    params.write_text(f"{node}:\n  phi_min: 0.5\n")      # no ros__parameters
    process = ros_process(["python", "-m", "cone_manipulator.ros.process", node, "--ros-args", "--params-file",
                           str(params)])
    assert process.wait(timeout=START_TIMEOUT) == 1
    process.reader.join(timeout=5.0)
    output = process_output(process)
    assert (f"{node}: cannot start: bad ROS arguments: Couldn't parse params file: '--params-file {params}'. Error: "
            "Cannot have a value before ros__parameters at line 2\n" in output + "\n"), output
    assert "Traceback" not in output, output


@pytest.mark.parametrize("node", ["cone_driver", "cone_planner"])
def test_help_prints_the_usage_and_parameters_and_starts_no_node(ros_process, node):
    """``cone_planner --help`` started the node (rclpy ignores --help)."""
    process = ros_process(["python", "-m", "cone_manipulator.ros.process", node, "--help"])
    assert process.wait(timeout=START_TIMEOUT) == 0
    process.reader.join(timeout=5.0)
    output = process_output(process)
    module = driver_node if node == "cone_driver" else importlib.import_module("cone_manipulator.ros.planner_node")
    assert output.startswith(f"usage: {node} [--ros-args") and "ready" not in output, output
    assert all(f"\n  {spec.name} (default " in output for spec in module.PARAMETERS), output


def test_ros2_control_backend_forwards_trajectories_and_relays_joint_states(ros_process, client):
    driver = start_driver(ros_process, "backend:=ros2_control")
    forwarded = []
    client.node.create_subscription(JointTrajectory, "/joint_trajectory_controller/joint_trajectory",
                                    forwarded.append, 10)
    broadcaster = client.node.create_publisher(JointState, "/joint_state_broadcaster/joint_states", 10)
    controller_joints = {"tilt": 0.1, "hinge": 1.2, "other": 7.0}  # the controller's order, and a foreign joint

    def broadcast() -> None:
        msg = JointState(name=list(controller_joints), position=list(controller_joints.values()),
                         velocity=[0.0] * len(controller_joints))
        msg.header.stamp = client.node.get_clock().now().to_msg()
        broadcaster.publish(msg)

    client.node.create_timer(0.02, broadcast)
    client.wait_ready(driver)
    client.wait_for(lambda: client.joints() is not None and list(client.joints()) == [1.2, 0.1, 7.0], 10.0,
                    "the relayed joint states", driver)
    # Every joint of the robot (robot_state_publisher reads joint_states), ours first; only ours were relayed.
    relayed = client.last("joint_states")
    assert list(relayed.name) == ["hinge", "tilt", "other"] and list(relayed.velocity) == [0.0, 0.0, 0.0]
    assert relayed.header.stamp.sec > 0
    assert client.received["object_state"] == []  # no part sensing with a real controller

    good = trajectory([(1.0, (0.1, 1.25))], joint_names=("tilt", "hinge"))
    client.wait_for(lambda: client.node.count_subscribers(PREFIX + "/joint_trajectory") > 0, START_TIMEOUT,
                    "the driver's trajectory subscription", driver)
    client.wait_diagnostic("controller_subscribers", "1", driver)     # the driver sees the controller
    client.trajectory_publisher.publish(good)
    client.wait_for(lambda: forwarded, 10.0, "the forwarded trajectory", driver)
    assert list(forwarded[0].joint_names) == ["tilt", "hinge"]
    assert list(forwarded[0].points[0].positions) == [0.1, 1.25]
    client.trajectory_publisher.publish(trajectory([(0.1, (1.2, 1.0))]))  # too fast: not forwarded
    values = client.wait_rejections(1, driver)
    assert "above the limit" in values["last_rejection"] and values["trajectories_forwarded"] == "1"
    client.spin_for(0.2)
    assert len(forwarded) == 1
    assert_clean_exit(driver)


def test_ros2_control_backend_refuses_a_trajectory_no_controller_would_receive(ros_process, client):
    """Without a controller subscribed the trajectory was counted as forwarded and lost (the planner then waited
    for a motion that never came)."""
    driver = start_driver(ros_process, "backend:=ros2_control")
    broadcaster = client.node.create_publisher(JointState, "/joint_state_broadcaster/joint_states", 10)
    client.node.create_timer(0.02, lambda: broadcaster.publish(JointState(name=["hinge", "tilt"],
                                                                          position=[1.2, 0.1])))
    client.wait_ready(driver)
    client.trajectory_publisher.publish(trajectory([(1.0, (1.25, 0.1))]))
    values = client.wait_rejections(1, driver)
    assert "no controller subscribes to /joint_trajectory_controller/joint_trajectory" in values["last_rejection"]
    assert values["trajectories_forwarded"] == "0" and values["controller_subscribers"] == "0"


def test_ros2_control_backend_with_nan_positions_warns_and_draws_no_markers(ros_process, client):
    """A broadcaster's NaN position (no position interface, a fault) is relayed as it is and makes the current
    position unknown, as stale joint states do: /diagnostics said OK and the markers had NaN points."""
    driver = start_driver(ros_process, "backend:=ros2_control")
    forwarded = []
    client.node.create_subscription(JointTrajectory, "/joint_trajectory_controller/joint_trajectory",
                                    forwarded.append, 10)
    broadcaster = client.node.create_publisher(JointState, "/joint_state_broadcaster/joint_states", 10)
    client.node.create_timer(0.02, lambda: broadcaster.publish(JointState(name=["tilt", "hinge"],
                                                                          position=[0.1, math.nan])))
    client.wait_ready(driver)
    relayed = client.last("joint_states")
    assert list(relayed.name) == ["hinge", "tilt"] and math.isnan(relayed.position[0]) and list(relayed.velocity) == []
    client.wait_for(lambda: "no finite position for hinge" in client.last("diagnostics").status[0].message
                             and client.diagnostics(), 10.0, "a warning of the unknown position", driver)
    assert client.last("diagnostics").status[0].level == DiagnosticStatus.WARN
    assert client.received["markers"] == []
    client.wait_diagnostic("controller_subscribers", "1", driver)
    # Unknown, so not checked: a first point at time 0 anywhere goes to the controller, which starts from its state.
    client.trajectory_publisher.publish(trajectory([(0.0, (2.0, 0.1))]))
    client.wait_for(lambda: forwarded, 10.0, "the forwarded trajectory", driver)
    client.wait_diagnostic("trajectories_accepted", "1", driver)      # accepted (counted after it), not rejected
    assert client.diagnostics()["trajectories_rejected"] == "0"


def test_diagnostics_warn_when_the_physics_loop_stalls(client):
    """The node in this process (real time): once its physics loop stops running control periods, /diagnostics
    says so (it said OK "running" with control_rate_measured 0.0 while the loop hung)."""
    from cone_manipulator.ros.driver_node import ConeDriverNode

    context = rclpy.Context()
    rclpy.init(context=context)
    node = ConeDriverNode(f"stall_test_driver_{os.getpid()}", namespace=f"/stall_ns_{os.getpid()}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    # Named by the node's full name: two drivers in two namespaces must not publish one status name.
    name = f"stall_ns_{os.getpid()}/stall_test_driver_{os.getpid()}: driver"

    def status():
        arrays = [a for a in client.received["diagnostics"] if a.status and a.status[0].name == name]
        return arrays[-1].status[0] if arrays else None

    try:
        def spin_both() -> None:
            executor.spin_once(timeout_sec=0.01)

        client.wait_for(lambda: (spin_both(), status())[1] is not None and status().level == status().OK, 10.0,
                        "an OK status of the running driver")
        node.backend.stop()        # the physics loop ends: no more control periods
        stalled = client.wait_for(lambda: (spin_both(), status())[1] is not None and status().level == status().WARN
                                  and status(), 10.0, "a WARN status of the stalled driver")
        assert "physics loop" in stalled.message and "stalled" in stalled.message
    finally:
        node.shutdown()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
