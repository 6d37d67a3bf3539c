"""Round trips and validation of the message conversions (:mod:`cone_manipulator.ros.conversions`), no DDS."""

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from hypothesis import given, settings
from hypothesis import strategies as st
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from trajectory_msgs.msg import JointTrajectoryPoint

from cone_manipulator.core.conventions import Palm, StateId
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import Objective, PlanRequest
from cone_manipulator.core.trajectory import time_parameterise
from cone_manipulator.ros import conversions

PARTS = load_parts_library()

joint = st.tuples(st.floats(0.6, 2.5), st.floats(-1.3, 1.3))


@settings(max_examples=60, deadline=None)
@given(st.lists(joint, min_size=2, max_size=6), st.lists(st.floats(0.0, 2.0), min_size=6, max_size=6),
       st.tuples(st.floats(0.05, 2.0), st.floats(0.05, 2.0)), st.tuples(st.floats(0.1, 20.0), st.floats(0.1, 20.0)))
def test_a_trajectory_of_knots_gives_back_the_profile(waypoints, holds, velocity, acceleration):
    """Knots only, in whole nanoseconds: times to 0.5 ns, the profile's positions at those times (exact at rest),
    the knots' velocities, the profile to 1e-8."""
    trajectory = time_parameterise(waypoints, dict(enumerate(holds[:len(waypoints)])), max_velocity=velocity,
                                   max_acceleration=acceleration)
    msg = conversions.trajectory_to_msg(trajectory)
    times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
    assert all(0 <= p.time_from_start.nanosec < 1_000_000_000 for p in msg.points) and np.all(np.diff(times) > 0)
    back = conversions.joint_trajectory_from_msg(msg)
    knots = conversions.trajectory_knots(trajectory)
    kept = np.isin(np.round(trajectory.times[knots] * 1e9), np.round(back.times * 1e9))
    assert np.all(np.abs(back.times - trajectory.times[knots][kept]) <= 0.5e-9 + 1e-12 * trajectory.duration)
    exact = trajectory.sample(back.times)
    assert np.allclose(back.positions, exact[0], rtol=0.0, atol=1e-12)
    at_rest = ~np.any(trajectory.velocities[knots][kept] != 0.0, axis=1)
    assert np.array_equal(back.positions[at_rest], trajectory.positions[knots][kept][at_rest])
    assert np.array_equal(back.velocities, trajectory.velocities[knots][kept])
    t = np.linspace(0.0, trajectory.duration, 1001)
    assert np.max(np.abs(back.sample(t)[0] - trajectory.sample(t)[0])) < 1e-8


@settings(deadline=None)
@given(st.integers(-2**62, 2**62))
def test_durations_are_whole_nanoseconds_with_a_non_negative_nanosec(nanoseconds):
    duration = conversions._duration(nanoseconds)
    assert 0 <= duration.nanosec < 1_000_000_000 and duration.sec * 1_000_000_000 + duration.nanosec == nanoseconds


def test_a_negative_time_is_a_message_error():
    points = [JointTrajectoryPoint(positions=[1.0, 0.0], velocities=[0.0, 0.0], time_from_start=Duration(sec=s))
              for s in (-1, 1)]
    with pytest.raises(conversions.MessageError):
        conversions.joint_trajectory_from_msg(JointTrajectoryMsg(joint_names=["hinge", "tilt"], points=points))


states = st.builds(lambda part, k, palm: (part, StateId(k % PARTS[part].vertex_count,
                                                        float(PARTS[part].edges[k % PARTS[part].vertex_count]
                                                              .normal_angle), palm)),
                   st.sampled_from(sorted(PARTS)), st.integers(0, 100), st.sampled_from(list(Palm)))


@settings(max_examples=100, deadline=None)
@given(states, st.integers(0, 100), st.booleans(), st.none() | joint, st.none() | st.floats(-math.pi, math.pi),
       st.none() | joint, st.sampled_from(list(Objective)), st.floats(0.0, 1.0))
def test_a_plan_request_round_trips(part_state, goal_edge, flat, start, theta, goal_configuration, objective, mu):
    name, start_state = part_state
    part = PARTS[name]
    goal_state = StateId(goal_edge % part.vertex_count, float(part.edges[goal_edge % part.vertex_count].normal_angle),
                         Palm.RIGHT)
    request = PlanRequest(start_state, goal_state, start, flat, theta, goal_configuration, objective, mu)
    msg = conversions.plan_request_to_msg(request, conversions.part_to_msg(part))
    back = conversions.plan_request_from_msg(msg, conversions.part_from_msg(msg.part, PARTS), Objective.SHORTEST_MOTION,
                                             0.7 if mu == 0.0 else 0.0)
    assert back == (request if mu > 0.0 else PlanRequest(start_state, goal_state, start, flat, theta,
                                                         goal_configuration, objective, 0.7))
