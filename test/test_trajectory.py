"""Tests of cone_manipulator.core.trajectory: limits, rest, path shape, holds, closed form, round trip."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cone_manipulator.core.conventions import JOINT_NAMES
from cone_manipulator.core.trajectory import (MIN_TIME_STEP, STOP_DECELERATION, STOP_MIN_DURATION,
                                              ZERO_LENGTH_TOLERANCE, JointTrajectory, stop_on_path, time_parameterise)

SAMPLE_PERIOD = 0.05
coordinate = st.floats(-2.0, 2.0, allow_nan=False)
limit = st.floats(0.2, 5.0, allow_nan=False)
limits = st.tuples(limit, limit)


@st.composite
def paths(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """Random waypoint lists (with repeated waypoints) and per-waypoint holds (many zero)."""
    count = draw(st.integers(1, 6))
    waypoints = [draw(st.tuples(coordinate, coordinate))]
    for _ in range(count - 1):
        repeat = draw(st.booleans()) and draw(st.booleans())
        waypoints.append(waypoints[-1] if repeat else draw(st.tuples(coordinate, coordinate)))
    holds = draw(st.lists(st.sampled_from([0.0, 0.0, 0.3, 1.0]), min_size=count, max_size=count))
    return np.array(waypoints), np.array(holds)


@st.composite
def collinear_paths(draw: st.DrawFn) -> np.ndarray:
    """Waypoints along one ray (strictly advancing), so merging can join them."""
    origin = np.array(draw(st.tuples(coordinate, coordinate)))
    angle = draw(st.floats(-math.pi, math.pi))
    steps = draw(st.lists(st.floats(0.05, 1.0), min_size=2, max_size=5))
    distances = np.concatenate([[0.0], np.cumsum(steps)])
    return origin + distances[:, None] * np.array([math.cos(angle), math.sin(angle)])


def parameterise(waypoints, holds=None, v=(1.0, 1.0), a=(1.0, 1.0), **kwargs) -> JointTrajectory:
    """time_parameterise with the test's sample period."""
    return time_parameterise(waypoints, holds, max_velocity=v, max_acceleration=a, sample_period=SAMPLE_PERIOD,
                             **kwargs)


def segment_cross(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Cross product of (point - start) with the unit direction of start -> end."""
    direction = (end - start) / np.linalg.norm(end - start)
    offset = points - start
    return offset[:, 0] * direction[1] - offset[:, 1] * direction[0]


@settings(max_examples=60, deadline=None)
@given(paths(), limits, limits, st.booleans())
def test_limits_hold_at_every_sample_and_between(path, v, a, merge):
    waypoints, holds = path
    trajectory = parameterise(waypoints, holds, v, a, merge_collinear=merge)
    assert trajectory.check_limits(v, a) == []
    assert np.all(np.abs(trajectory.velocities) <= np.array(v) + 1e-9)
    assert np.all(np.abs(trajectory.accelerations) <= np.array(a) + 1e-9)
    dense = np.linspace(0.0, trajectory.duration, 997)
    _, velocity, acceleration = trajectory.sample(dense)
    assert np.all(np.abs(velocity) <= np.array(v) + 1e-9)
    assert np.all(np.abs(acceleration) <= np.array(a) + 1e-9)


@settings(max_examples=60, deadline=None)
@given(paths(), limits, limits, st.booleans())
def test_starts_and_ends_at_rest_and_samples_are_dense(path, v, a, merge):
    waypoints, holds = path
    trajectory = parameterise(waypoints, holds, v, a, merge_collinear=merge)
    assert trajectory.times[0] == 0.0
    np.testing.assert_array_equal(trajectory.velocities[[0, -1]], 0.0)
    np.testing.assert_array_equal(trajectory.accelerations[-1], 0.0)
    np.testing.assert_array_equal(trajectory.positions[0], waypoints[0])
    np.testing.assert_allclose(trajectory.positions[-1], waypoints[-1], rtol=0.0, atol=1e-12)
    assert np.all(np.diff(trajectory.times) <= SAMPLE_PERIOD + 1e-9)


@settings(max_examples=60, deadline=None)
@given(paths(), limits, limits)
def test_passes_every_waypoint_at_rest_at_its_knot_time(path, v, a):
    waypoints, holds = path
    trajectory = parameterise(waypoints, holds, v, a)
    assert np.all(np.diff(trajectory.waypoint_times) >= 0.0)
    knots = np.searchsorted(trajectory.times, trajectory.waypoint_times)
    np.testing.assert_array_equal(trajectory.times[knots], trajectory.waypoint_times)
    np.testing.assert_allclose(trajectory.positions[knots], waypoints, atol=1e-12)
    np.testing.assert_array_equal(trajectory.velocities[knots], 0.0)
    position, velocity, _ = trajectory.sample(trajectory.waypoint_times)
    np.testing.assert_allclose(position, waypoints, atol=1e-12)
    np.testing.assert_array_equal(velocity, 0.0)


@settings(max_examples=60, deadline=None)
@given(paths(), limits, limits)
def test_path_between_waypoints_is_the_straight_segment(path, v, a):
    waypoints, holds = path
    trajectory = parameterise(waypoints, holds, v, a)
    for k in range(len(waypoints) - 1):
        start, end = waypoints[k], waypoints[k + 1]
        length = np.linalg.norm(end - start)
        if length <= ZERO_LENGTH_TOLERANCE:
            continue
        times = np.linspace(trajectory.waypoint_times[k], trajectory.waypoint_times[k + 1], 101)
        position, velocity, _ = trajectory.sample(times)
        assert np.all(np.abs(segment_cross(position, start, end)) <= 1e-9)
        along = (position - start) @ (end - start) / length
        assert np.all(along >= -1e-9) and np.all(along <= length + 1e-9)
        assert np.all(np.diff(along) >= -1e-12), "the path parameter never goes back"
        assert np.all(np.abs(velocity[:, 0] * (end - start)[1] - velocity[:, 1] * (end - start)[0]) <= 1e-9)


@settings(max_examples=60, deadline=None)
@given(paths(), limits, limits)
def test_holds_are_zero_velocity_intervals_of_the_asked_length(path, v, a):
    waypoints, holds = path
    trajectory = parameterise(waypoints, holds, v, a)
    moves = [np.linalg.norm(end - start) > ZERO_LENGTH_TOLERANCE for start, end in zip(waypoints[:-1], waypoints[1:])]
    for k in np.flatnonzero(holds):
        start = trajectory.waypoint_times[k]
        position, velocity, acceleration = trajectory.sample(np.linspace(start, start + holds[k], 53))
        np.testing.assert_array_equal(velocity, 0.0)
        np.testing.assert_array_equal(acceleration[:-1], 0.0)
        np.testing.assert_allclose(position, np.broadcast_to(waypoints[k], position.shape), atol=1e-12)
        if k + 1 < len(waypoints) and moves[k]:
            assert trajectory.waypoint_times[k + 1] > start + holds[k]
            _, moving, _ = trajectory.sample(start + holds[k] + 1e-6)
            assert np.any(moving != 0.0), "the motion starts right after the hold"


def single_segment_duration(distance: float, v: float, a: float) -> float:
    """Closed-form rest-to-rest minimum time for one joint: trapezoid or triangle."""
    return distance / v + v / a if distance >= v * v / a else 2.0 * math.sqrt(distance / a)


@pytest.mark.parametrize(
    ("end", "v", "a", "expected"),
    [
        ((1.0, 0.5), (0.5, 0.5), (1.0, 1.0), 2.5),  # hinge limits, trapezoid: 1/0.5 + 0.5/1
        ((0.1, 0.05), (0.5, 0.5), (1.0, 1.0), 2.0 * math.sqrt(0.1)),  # hinge limits, triangle
        ((1.0, 0.5), (10.0, 0.1), (10.0, 1.0), 0.5 / 0.1 + 0.1 / 1.0),  # tilt limits
        ((0.0, -2.0), (1.0, 0.4), (1.0, 0.2), 2.0 / 0.4 + 0.4 / 0.2),  # pure tilt, hinge at rest
    ],
)
def test_single_segment_duration_matches_closed_form(end, v, a, expected):
    trajectory = parameterise([(0.0, 0.0), end], v=v, a=a)
    assert trajectory.duration == pytest.approx(expected, rel=1e-12)
    slowest = max(single_segment_duration(abs(end[j]), v[j], a[j]) for j in range(2) if end[j] != 0.0)
    assert trajectory.duration == pytest.approx(slowest, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.tuples(coordinate, coordinate), st.tuples(coordinate, coordinate), limits, limits)
def test_single_segment_duration_is_the_synchronised_minimum(start, end, v, a):
    distance = np.abs(np.subtract(end, start))
    if np.linalg.norm(distance) <= 1e-6:
        return
    trajectory = parameterise([start, end], v=v, a=a)
    moving = distance > 1e-9  # a joint moving less cannot bind a limit
    # Synchronised joints: the normalised path (0 -> 1) gets the tightest per-joint speed and acceleration.
    expected = single_segment_duration(1.0, np.min(np.array(v)[moving] / distance[moving]),
                                       np.min(np.array(a)[moving] / distance[moving]))
    assert trajectory.duration == pytest.approx(expected, rel=1e-9)
    alone = max(single_segment_duration(distance[j], v[j], a[j]) for j in np.flatnonzero(moving))
    assert trajectory.duration >= alone * (1.0 - 1e-12), "no faster than its slowest joint alone"
    reached = np.max(np.abs(trajectory.accelerations) / np.array(a))
    assert reached == pytest.approx(1.0, rel=1e-9), "the profile uses the full acceleration of a joint"


@settings(max_examples=40, deadline=None)
@given(paths(), limits, limits, st.booleans())
def test_sample_is_continuous_in_position_and_velocity(path, v, a, merge):
    waypoints, holds = path
    trajectory = parameterise(waypoints, holds, v, a, merge_collinear=merge)
    step = 1e-7
    times = np.concatenate([trajectory.times, np.linspace(0.0, trajectory.duration, 211)])
    before, after = trajectory.sample(times - step), trajectory.sample(times + step)
    assert np.all(np.abs(after[0] - before[0]) <= 2.0 * step * np.array(v) + 1e-12)
    assert np.all(np.abs(after[1] - before[1]) <= 2.0 * step * np.array(a) + 1e-12)


@settings(max_examples=40, deadline=None)
@given(paths(), limits, limits)
def test_sampled_points_agree_with_the_profile_integrated(path, v, a):
    waypoints, holds = path
    trajectory = parameterise(waypoints, holds, v, a)
    step = np.diff(trajectory.times)[:, None]
    predicted = (trajectory.positions[:-1] + trajectory.velocities[:-1] * step
                 + 0.5 * trajectory.accelerations[:-1] * step**2)
    np.testing.assert_allclose(predicted, trajectory.positions[1:], atol=1e-9)
    np.testing.assert_allclose(trajectory.velocities[:-1] + trajectory.accelerations[:-1] * step,
                               trajectory.velocities[1:], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(collinear_paths(), limits, limits)
def test_merging_collinear_segments_keeps_the_line_and_shortens_the_cycle(waypoints, v, a):
    stopping = parameterise(waypoints, v=v, a=a)
    merged = parameterise(waypoints, v=v, a=a, merge_collinear=True)
    single = parameterise(waypoints[[0, -1]], v=v, a=a)
    assert merged.duration == pytest.approx(single.duration, rel=1e-12)
    assert merged.duration < stopping.duration
    position, velocity, _ = merged.sample(merged.waypoint_times)
    np.testing.assert_allclose(position, waypoints, atol=1e-9)
    assert np.all(np.any(velocity[1:-1] != 0.0, axis=1)), "no stop at the intermediate waypoints"
    dense = merged.sample(np.linspace(0.0, merged.duration, 301))[0]
    assert np.all(np.abs(segment_cross(dense, waypoints[0], waypoints[-1])) <= 1e-9)
    assert merged.check_limits(v, a) == []


def test_merging_stops_at_a_hold_and_at_a_reversal():
    line = [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0)]
    held = parameterise(line, {1: 0.5}, merge_collinear=True)
    assert held.duration == pytest.approx(parameterise(line, {1: 0.5}).duration)
    back = [(0.0, 0.0), (1.0, 0.0), (0.5, 0.0)]
    reversal = parameterise(back, merge_collinear=True)
    assert reversal.duration == pytest.approx(parameterise(back).duration)
    np.testing.assert_array_equal(reversal.sample(reversal.waypoint_times[1])[1], 0.0)


def test_a_slow_segment_keeps_its_speed_and_stops_at_both_ends():
    line = [(0.0, 0.0), (0.5, 0.0), (0.7, 0.1), (1.0, 0.1)]
    slow = parameterise(line, merge_collinear=True, slow_segments={2: 0.05})
    assert slow.check_limits((1.0, 1.0), (1.0, 1.0)) == []
    first, second = slow.waypoint_times[1:3]
    inside = np.linspace(first, second, 101)
    assert np.max(np.abs(slow.sample(inside)[1])) <= 0.05 * (1.0 + 1e-12)
    # The hinge, the faster joint here, cruises at the slow speed: 0.2 rad in 4 s, plus one ramp time (its speed
    # over its acceleration limit).
    assert second - first == pytest.approx(0.2 / 0.05 + 0.05 / 1.0, abs=1e-9)
    np.testing.assert_array_equal(slow.sample(np.array([first, second]))[1], 0.0)
    fast = parameterise(line, merge_collinear=True)
    assert fast.waypoint_times[2] - fast.waypoint_times[1] < 1.0


@pytest.mark.parametrize("joint", [0, 1])
def test_a_slow_segment_limits_whichever_joint_moves(joint):
    """The slow speed binds every joint: a slow segment that moves only the hinge, or only the tilt, is slow."""
    step = np.zeros(2)
    step[joint] = 0.2
    line = [(1.0, 0.0), tuple(np.array([1.0, 0.0]) + step), tuple(np.array([1.0, 0.0]) + 2.0 * step)]
    slow = parameterise(line, slow_segments={2: 0.05})
    first, second = slow.waypoint_times[1:3]
    assert np.max(np.abs(slow.sample(np.linspace(first, second, 101))[1][:, joint])) <= 0.05 * (1.0 + 1e-12)
    assert second - first == pytest.approx(0.2 / 0.05 + 0.05 / 1.0, abs=1e-9)


def test_zero_length_segments_are_skipped_and_holds_add_time():
    trajectory = parameterise([(0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (1.0, 0.0)], [0.0, 0.5, 0.0, 2.0])
    assert trajectory.duration == pytest.approx(0.5 + 2.0 + 2.0)
    np.testing.assert_allclose(trajectory.waypoint_times, [0.0, 0.0, 2.5, 2.5])
    assert trajectory.velocities[-1].tolist() == [0.0, 0.0]


def test_single_waypoint_with_and_without_hold():
    still = parameterise([(0.3, 0.1)])
    assert still.duration == 0.0 and still.times.tolist() == [0.0]
    held = parameterise([(0.3, 0.1)], [1.0])
    assert held.duration == 1.0
    np.testing.assert_array_equal(held.velocities, 0.0)


def test_to_dict_is_json_ready_and_round_trips():
    trajectory = parameterise([(0.5, 0.0), (1.0, 0.4), (1.0, -0.2)], [0.0, 0.3, 0.0], v=(0.4, 0.3), a=(1.0, 2.0))
    data = json.loads(json.dumps(trajectory.to_dict()))
    assert data["joint_names"] == ["hinge", "tilt"] == list(JOINT_NAMES)
    assert set(data["points"][0]) == {"t", "positions", "velocities", "accelerations"}
    assert all(isinstance(x, float) for x in data["points"][3]["positions"])
    restored = JointTrajectory.from_dict(data)
    for name in ("times", "positions", "velocities", "accelerations"):
        np.testing.assert_array_equal(getattr(restored, name), getattr(trajectory, name))
    times = np.linspace(-0.5, trajectory.duration + 0.5, 503)
    for original, copy in zip(trajectory.sample(times), restored.sample(times)):
        np.testing.assert_array_equal(original, copy)


def test_sample_shapes_and_rest_outside_the_span():
    trajectory = parameterise([(0.0, 0.0), (1.0, 1.0)])
    assert trajectory.sample(0.3)[0].shape == (2,)
    assert trajectory.sample(np.zeros((4, 3)))[1].shape == (4, 3, 2)
    position, velocity, acceleration = trajectory.sample([-1.0, trajectory.duration + 1.0])
    np.testing.assert_array_equal(position, [[0.0, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(velocity, 0.0)
    np.testing.assert_array_equal(acceleration, 0.0)


def test_check_limits_reports_each_violation():
    trajectory = parameterise([(0.0, 0.0), (2.0, 1.0)], v=(1.0, 1.0), a=(2.0, 2.0))
    violations = trajectory.check_limits((0.5, 1.0), (2.0, 0.5), position_bounds=[(0.0, 1.5), (0.0, 1.0)])
    assert len(violations) == 3
    assert any(v.startswith("hinge velocity 1 rad/s exceeds the limit 0.5") for v in violations)
    assert any(v.startswith("tilt acceleration") for v in violations)
    assert any(v.startswith("hinge position 2 rad is above") for v in violations)
    assert trajectory.check_limits((1.0, 1.0), (2.0, 2.0), position_bounds=[(0.0, 2.0), (0.0, 1.0)]) == []


def test_check_limits_finds_a_position_extremum_between_points():
    overshoot = JointTrajectory(times=[0.0, 2.0], positions=[[0.0, 0.0], [0.0, 0.0]],
                                velocities=[[1.0, 0.0], [-1.0, 0.0]], accelerations=[[-1.0, 0.0], [0.0, 0.0]])
    violations = overshoot.check_limits((1.0, 1.0), (1.0, 1.0), position_bounds=[(-1.0, 0.4), (-1.0, 1.0)])
    assert violations == ["hinge position 0.5 rad is above the bound [-1, 0.4] at t=1 s"]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"waypoints": [(0.0, math.nan)]}, "waypoints .* finite"),
        ({"waypoints": [(0.0, 1.0, 2.0)]}, r"waypoints .*shape \(Nx2\)"),
        ({"waypoints": np.empty((0, 2))}, "at least one"),
        ({"holds": [0.0]}, "one duration per waypoint"),
        ({"holds": [0.0, -1.0]}, "non-negative"),
        ({"holds": {5: 1.0}}, "not a waypoint index"),
        ({"max_velocity": (1.0, 0.0)}, "max_velocity must be positive"),
        ({"max_acceleration": (1.0, math.inf)}, "max_acceleration .* finite"),
        ({"max_velocity": (1.0,)}, r"max_velocity .*shape \(2\)"),
        ({"sample_period": 0.0}, "sample_period"),
        ({"slow_segments": {0: 0.1}}, "not the index of a segment's end"),
        ({"slow_segments": {1: 0.0}}, "slow segment 1 must be positive"),
    ],
)
def test_bad_input_raises_a_clear_value_error(kwargs, message):
    arguments = {"waypoints": [(0.0, 0.0), (1.0, 0.0)], "max_velocity": (1.0, 1.0), "max_acceleration": (1.0, 1.0)}
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=message):
        time_parameterise(**arguments)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"points": []}, "joint_names"),
        ({"joint_names": ["tilt", "hinge"], "points": []}, "joint_names must be"),
        ({"joint_names": ["hinge", "tilt"], "points": [{"t": 0.0}]}, "every trajectory point"),
        ({"joint_names": ["hinge", "tilt"], "points": []}, "at least one point"),
    ],
)
def test_from_dict_rejects_bad_data(data, message):
    with pytest.raises(ValueError, match=message):
        JointTrajectory.from_dict(data)


def test_trajectory_rejects_unordered_times_and_is_immutable():
    point = {"positions": [[0.0, 0.0]] * 2, "velocities": [[0.0, 0.0]] * 2, "accelerations": [[0.0, 0.0]] * 2}
    with pytest.raises(ValueError, match="strictly increasing"):
        JointTrajectory(times=[0.0, 0.0], **point)
    trajectory = JointTrajectory(times=[0.0, 1.0], **point)
    with pytest.raises(ValueError):
        trajectory.positions[0, 0] = 1.0


def test_check_limits_sees_the_velocity_reached_just_before_a_point():
    ramp = JointTrajectory(times=[0.0, 1.0], positions=[[0.0, 0.0], [0.0, 0.0]],
                           velocities=[[0.0, 0.0], [0.0, 0.0]], accelerations=[[0.0, 2.0], [0.0, 0.0]])
    assert ramp.check_limits((1.0, 1.0), (3.0, 3.0)) == ["tilt velocity 2 rad/s exceeds the limit 1 rad/s at t=1 s"]


def _assert_spaced_and_continuous(trajectory: JointTrajectory, v, a) -> None:
    """Points at least MIN_TIME_STEP apart; limits hold; the stored points integrate into each other."""
    assert np.min(np.diff(trajectory.times)) >= MIN_TIME_STEP
    assert trajectory.check_limits(v, a) == []
    step = np.diff(trajectory.times)[:, None]
    np.testing.assert_allclose(trajectory.positions[:-1] + trajectory.velocities[:-1] * step
                               + 0.5 * trajectory.accelerations[:-1] * step**2, trajectory.positions[1:], atol=1e-12)
    np.testing.assert_allclose(trajectory.velocities[:-1] + trajectory.accelerations[:-1] * step,
                               trajectory.velocities[1:], atol=1e-12)


def test_a_segment_on_the_triangle_trapezoid_edge_has_no_near_duplicate_points():
    """A tilt of 0.1 rad at 0.5 rad/s and 2 rad/s^2 (the planner's flat start) once had a 3e-17 s cruise."""
    v, a = (0.5, 0.5), (2.0, 2.0)
    trajectory = time_parameterise([(1.2, 0.5), (1.2, 0.4)], max_velocity=v, max_acceleration=a, sample_period=0.02)
    _assert_spaced_and_continuous(trajectory, v, a)
    assert trajectory.duration == pytest.approx(2.0 * math.sqrt(0.1 / 2.0), abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(-1e-8, 1e-8), limit, limit, st.floats(-math.pi, math.pi), st.sampled_from([0.0, 1e-10, 0.5]))
def test_profiles_near_the_triangle_edge_keep_points_apart(relative, v, a, angle, hold):
    """Lengths within 1e-8 of where the cruise phase vanishes, tiny holds: every point step is sane."""
    direction = np.array([math.cos(angle), math.sin(angle)])
    with np.errstate(divide="ignore", over="ignore"):
        speed = float(np.min(v / np.abs(direction)))
        acceleration = float(np.min(a / np.abs(direction)))
    length = speed * speed / acceleration * (1.0 + relative)
    waypoints = [(0.0, 0.0), tuple(length * direction), tuple(length * direction)]
    trajectory = parameterise(waypoints, [hold, hold, 0.0], (v, v), (a, a))
    _assert_spaced_and_continuous(trajectory, (v, v), (a, a))
    np.testing.assert_allclose(trajectory.positions[-1], waypoints[-1], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(path=paths(), v=limits, a=limits, fraction=st.floats(0.0, 1.0))
def test_a_stop_stays_on_the_path_within_the_deceleration_and_short_of_the_next_rest(path, v, a, fraction):
    """stop_on_path: the palms come to rest on the segment they move along, decelerating at most
    STOP_DECELERATION of the acceleration limit (or as the profile itself would), never past its next rest;
    where the profile is at rest they stop at the measured joints."""
    trajectory = parameterise(*path, v=v, a=a)
    elapsed = fraction * trajectory.duration
    measured = (0.3, -0.2)
    duration, stop = stop_on_path(trajectory, elapsed, measured, a)
    position, velocity = (values[0] for values in trajectory.sample([elapsed])[:2])
    if not np.any(velocity):
        assert duration == STOP_MIN_DURATION and np.array_equal(stop, measured)
        return
    speed = np.linalg.norm(velocity)
    assume(speed > 1e-9)        # (not the denormal speeds an instant after a rest)
    following = np.flatnonzero(~np.any(trajectory.velocities, axis=1) & (trajectory.times > elapsed))[0]
    rest = trajectory.positions[following]
    travel, ahead = stop - position, rest - position
    assert abs(travel[0] * velocity[1] - travel[1] * velocity[0]) <= 1e-9 * (1.0 + speed)
    assert np.dot(travel, velocity) >= 0.0 and np.linalg.norm(travel) <= np.linalg.norm(ahead) + 1e-9
    deceleration = np.abs(velocity) / duration
    profile_deceleration = speed / (2.0 * np.linalg.norm(ahead)) * np.abs(velocity)     # to rest within ahead
    assert np.all(deceleration <= np.maximum(STOP_DECELERATION * np.array(a), profile_deceleration) * (1 + 1e-9))
