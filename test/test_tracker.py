"""Model tracker and replay: vectorised following equals step-by-step updates; falls and drops; measured samples
follow the executed trajectory's path however sparse they come, and a straight move off it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import Planner, PlannerSettings, PlanRequest
from cone_manipulator.core.tracker import PATH_TOLERANCE, VELOCITY_TOLERANCE, ModelTracker, replay
from cone_manipulator.core.trajectory import JointTrajectory, time_parameterise

PART = load_parts_library()["rectangle_2to1"]
SETTINGS = PlannerSettings()
#: A plan of 3 transitions (11 s) whose end a straight move between joint states 2 s apart misses.
PLAN = Planner(PART, SETTINGS).plan(PlanRequest(start=mechanics.state_id(PART, 1, Palm.RIGHT),
                                                goal=mechanics.state_id(PART, 2, Palm.LEFT)))
#: The driver's joint states: 50 Hz.
PUBLISH_PERIOD = 0.02


def test_stable_along_matches_check_state() -> None:
    rng = np.random.default_rng(3)
    phi, beta = rng.uniform(0.1, 3.0, 400), rng.uniform(-1.5, 1.5, 400)
    for state in mechanics.all_states(PART):
        expected = [mechanics.check_state(PART, state, a, b, 0.08).stable for a, b in zip(phi, beta)]
        assert (mechanics.stable_along(PART, state, phi, beta, 0.08) == np.array(expected)).all()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(0.3, 2.8), st.floats(-1.4, 1.4)), min_size=2, max_size=6),
       st.integers(0, 3), st.sampled_from(list(Palm)))
def test_follow_equals_updates(corners, edge, palm) -> None:
    path = np.concatenate([np.linspace(p, q, 60) for p, q in zip(corners[:-1], corners[1:])])
    start = mechanics.state_id(PART, edge, palm)
    one_by_one = ModelTracker(PART, start, 0.25)
    for phi, beta in path:
        one_by_one.update(phi, beta)
    at_once = ModelTracker(PART, start, 0.25)
    at_once.follow(path)
    assert at_once.state == one_by_one.state
    assert [(t.index, t.to_state, t.outcome) for t in at_once.transitions] == \
        [(t.index, t.to_state, t.outcome) for t in one_by_one.transitions]


def test_tilting_out_of_a_region_falls_into_the_model_target() -> None:
    start = mechanics.state_id(PART, 0, Palm.LEFT)
    phi = 1.2
    (low, high), = mechanics.stable_beta_intervals(PART, start, phi, 0.25)
    inside = 0.5 * (low + high)
    expected = mechanics.release_from_state(PART, start, phi, low - 1e-3, 0.25)
    result = replay(PART, start, np.stack([np.full(50, phi), np.linspace(inside, low - 1e-3, 50)], -1), 0.25)
    assert len(result.transitions) == 1
    assert result.transitions[0].to_state == expected.target == result.final_state
    assert result.transitions[0].beta < low


def test_tilting_past_the_catch_limit_drops_the_part() -> None:
    start = mechanics.state_id(PART, 0, Palm.LEFT)
    result = replay(PART, start, [(1.2, 0.0), (1.2, 1.2)], 0.25)
    assert result.final_state is None and result.transitions[-1].outcome == mechanics.OUTCOME_DROP


def test_a_fall_into_a_well_beyond_the_palms_loses_the_part() -> None:
    """The model's fall ends in a well whose contacts lie past short palms: the part is unsupported, not there."""
    start, phi, palm_length = mechanics.state_id(PART, 1, Palm.LEFT), 2.0, 0.03
    (low, high), = mechanics.stable_beta_intervals(PART, start, phi, palm_length)
    fall = mechanics.release_from_state(PART, start, phi, low - 1e-3, palm_length)
    assert fall.outcome == mechanics.OUTCOME_FALL and not fall.target_stable      # the case under test
    result = replay(PART, start, np.stack([np.full(40, phi), np.linspace(0.5 * (low + high), low - 1e-3, 40)], -1),
                    palm_length)
    assert result.final_state is None
    assert [(t.from_state, t.to_state, t.outcome) for t in result.transitions] == \
        [(start, None, mechanics.OUTCOME_UNSUPPORTED)]


def _measured(trajectory, times, start: float = 100.0):
    """Joint states of ``trajectory`` played from ``start`` (s on the samples' clock), at trajectory ``times``."""
    return trajectory.sample(np.asarray(times))[0], start + np.asarray(times)


def _executing(plan, stamp: float) -> ModelTracker:
    """A tracker as the planner node starts one: at the plan's start, expecting its trajectory."""
    tracker = ModelTracker(PART, plan.request.start, SETTINGS.limits.palm_length)
    tracker.update(*plan.trajectory.positions[0])
    tracker.expect(plan.trajectory, stamp)
    return tracker


def _planned(plan) -> list:
    return [step.to_state for step in plan.transitions]


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 250), min_size=1, max_size=40), st.floats(0.0, 5.0), st.booleans(),
       st.integers(0, 2**32 - 1))
def test_sparse_noisy_joint_states_follow_the_plan_path_to_the_plans_states(gaps, delay, velocities, seed) -> None:
    """Whichever joint states a slow subscriber keeps (gaps of 1 to 250 publish periods, 5 s), the transitions are
    the plan's: the driver starts ``delay`` s after the trajectory is sent (samples at rest before, and after the
    end), positions off by up to a third of the tolerance (the model may go a point ahead on one sample, and one
    as far the other way is still on the path), stamps by up to 0.05 s, velocities (if any) by a fifth of theirs."""
    tracker = _played_with_noise(gaps, delay, velocities, seed)
    assert tracker.on_path
    assert [t.to_state for t in tracker.transitions] == _planned(PLAN) and tracker.state == PLAN.final_state


@pytest.mark.parametrize("seed", range(6))
def test_every_noisy_joint_state_with_velocities_stays_on_the_plan_path_through_its_stops(seed) -> None:
    """A node that keeps up gets every joint state: at the plan's stops (at rest, noisy), the nearest point by
    position alone may move at the velocity tolerance, and the next sample's velocity then puts it off the path."""
    tracker = _played_with_noise([1] * 2000, 0.5, True, seed)
    assert tracker.on_path
    assert [t.to_state for t in tracker.transitions] == _planned(PLAN) and tracker.state == PLAN.final_state


def _played_with_noise(gaps: list[int], delay: float, velocities: bool, seed: int) -> ModelTracker:
    """A tracker of PLAN after the joint states kept ``gaps`` publish periods apart, noisy as said above."""
    rng = np.random.default_rng(seed)
    publish = np.arange(int((delay + PLAN.duration) / PUBLISH_PERIOD) + 100) * PUBLISH_PERIOD
    kept = np.unique(np.clip(np.cumsum(gaps), 0, len(publish) - 1))
    kept = np.append(kept[kept < len(publish) - 1], len(publish) - 1)     # the latest, at rest after the end
    positions, speeds, _ = PLAN.trajectory.sample(publish[kept] - delay)
    positions = positions + rng.uniform(-1.0, 1.0, positions.shape) * PATH_TOLERANCE / 3
    speeds = speeds + rng.uniform(-1.0, 1.0, speeds.shape) * VELOCITY_TOLERANCE / 5
    stamps = 100.0 + publish[kept] + rng.uniform(-0.05, 0.05, len(kept))
    tracker = _executing(PLAN, 100.0 + rng.uniform(-0.05, 0.05))
    for position, speed, stamp in zip(positions, speeds, stamps):
        tracker.measure(position, stamp, speed if velocities else None)
    return tracker


def test_an_expected_path_without_stamps_is_followed_by_the_positions_alone() -> None:
    """No stamp at the start (the default) or at the samples sets no time bound; the path is still followed."""
    positions, stamps = _measured(PLAN.trajectory, np.arange(0.0, PLAN.duration + 2.0, 2.0))
    for stamp_of in (lambda stamp: stamp, lambda stamp: math.nan):
        tracker = ModelTracker(PART, PLAN.request.start, SETTINGS.limits.palm_length)
        tracker.update(*PLAN.trajectory.positions[0])
        tracker.expect(PLAN.trajectory)
        for position, stamp in zip(positions, stamps):
            tracker.measure(position, stamp_of(stamp))
        assert tracker.on_path and tracker.state == PLAN.final_state


def test_a_straight_move_between_the_same_sparse_joint_states_misses_the_goal() -> None:
    """Why the path matters: joint states 2 s apart, followed by straight moves (nothing expected), end elsewhere."""
    positions, stamps = _measured(PLAN.trajectory, np.arange(0.0, PLAN.duration + 2.0, 2.0))
    tracker = ModelTracker(PART, PLAN.request.start, SETTINGS.limits.palm_length)
    for position, stamp in zip(positions, stamps):
        tracker.measure(position, stamp)
    assert tracker.state != PLAN.final_state
    expecting = _executing(PLAN, 99.0)
    for position, stamp in zip(positions, stamps):
        expecting.measure(position, stamp)
    assert expecting.state == PLAN.final_state


def _out_and_back(*, to_the_start: bool = False):
    """A path out past a boundary (a fall) and back (to the start, or through a point passed on the way out and on);
    the start state, the state fallen into and the trajectory."""
    start = mechanics.state_id(PART, 0, Palm.LEFT)
    phi = 1.2
    (low, high), = mechanics.stable_beta_intervals(PART, start, phi, SETTINGS.limits.palm_length)
    inside, near, beyond = 0.5 * (low + high), low + 0.1, low - 0.05
    points = [(phi, inside), (phi, beyond), (phi, inside)] if to_the_start else \
        [(phi, inside), (phi, near), (phi, beyond), (phi, near), (phi + 0.2, near)]
    trajectory = time_parameterise(points, max_velocity=SETTINGS.max_velocity,
                                   max_acceleration=SETTINGS.max_acceleration)
    fallen = replay(PART, start, [(phi, inside), (phi, beyond)], SETTINGS.limits.palm_length).final_state
    assert fallen is not None and fallen != start
    return start, fallen, trajectory


def _started(start, trajectory, stamp: float = 10.0) -> ModelTracker:
    tracker = ModelTracker(PART, start, SETTINGS.limits.palm_length)
    tracker.update(*trajectory.positions[0])
    tracker.expect(trajectory, stamp)
    return tracker


def test_the_stamps_tell_apart_two_passes_through_one_point() -> None:
    """Measured at a point passed on the way out and back, after a sample on the way out: the palms are on the
    first pass or the second by the stamp, and the model has fallen only on the second."""
    start, fallen, trajectory = _out_and_back()
    out, back = trajectory.waypoint_times[1], trajectory.waypoint_times[3]
    for when, state in ((out, start), (back, fallen)):
        tracker = _started(start, trajectory)
        tracker.measure(trajectory.sample(0.5 * out)[0], 10.0 + 0.5 * out)      # on the way out
        tracker.measure(trajectory.sample(when)[0], 10.0 + when)
        assert tracker.on_path and tracker.state == state


def test_the_velocities_tell_apart_passes_the_stamps_allow_before_the_start_is_known() -> None:
    """The first sample, on the way back: the start may have been late, so the stamp allows the way out too; the
    velocity (the other way) does not. Without velocities the model takes the way out and is late, not wrong: the
    next sample takes it through the fall."""
    start, fallen, trajectory = _out_and_back()
    back = 0.5 * (trajectory.waypoint_times[2] + trajectory.waypoint_times[3])
    position, velocity, _ = trajectory.sample(back)
    assert np.abs(velocity).max() > 2 * VELOCITY_TOLERANCE
    tracker = _started(start, trajectory)
    tracker.measure(position, 10.0 + back, velocity)
    assert tracker.on_path and tracker.state == fallen
    tracker = _started(start, trajectory)
    tracker.measure(position, 10.0 + back)
    assert tracker.on_path and tracker.state == start
    tracker.measure(trajectory.positions[-1], 10.0 + trajectory.duration)
    assert tracker.on_path and tracker.state == replay(PART, start, trajectory.sample(
        np.linspace(0.0, trajectory.duration, 2000))[0], SETTINGS.limits.palm_length).final_state == fallen


def test_joint_states_at_the_start_before_the_driver_starts_stay_there_though_the_path_comes_back() -> None:
    """The driver starts late (after the trajectory's duration, in stamps): the joints at rest at its first point,
    which is also its last, are not yet started; once the driver starts the model goes through the path's falls."""
    start, fallen, trajectory = _out_and_back(to_the_start=True)
    delay = 2.0 * trajectory.duration
    tracker = _started(start, trajectory)
    for waiting in (0.5, delay):
        tracker.measure(trajectory.positions[0], 10.0 + waiting, (0.0, 0.0))
        assert tracker.on_path and tracker.state == start
    for when in np.arange(0.0, trajectory.duration + 1.0, 0.5):
        position, velocity, _ = trajectory.sample(when)
        tracker.measure(position, 10.0 + delay + when, velocity)
    expected = replay(PART, start, trajectory.sample(np.linspace(0.0, trajectory.duration, 2000))[0],
                      SETTINGS.limits.palm_length)
    assert expected.states[1] == fallen
    assert tracker.on_path and [t.to_state for t in tracker.transitions] == list(expected.states[1:])


def test_a_trajectory_whose_velocities_do_not_tell_its_speed_is_followed_densely() -> None:
    """Zero velocities at both points of a constant acceleration: the path is still sampled along the motion."""
    trajectory = JointTrajectory(times=np.array([0.0, 1.0]), positions=np.array([[1.0, 0.0], [1.25, 0.0]]),
                                 velocities=np.zeros((2, 2)), accelerations=np.array([[0.5, 0.0], [0.0, 0.0]]))
    tracker = ModelTracker(PART, mechanics.state_id(PART, 0, Palm.LEFT), SETTINGS.limits.palm_length)
    tracker.update(1.0, 0.0)
    tracker.expect(trajectory, 10.0)
    tracker.measure(trajectory.sample(0.5)[0], 10.5)
    assert tracker.on_path


def test_trackers_compare_with_an_expected_path() -> None:
    assert _executing(PLAN, 99.0) == _executing(PLAN, 99.0)


def test_joint_states_off_the_path_end_following_it_and_the_tracker_moves_straight() -> None:
    tracker = _executing(PLAN, 99.0)
    tracker.measure(PLAN.trajectory.positions[0] + 2 * PATH_TOLERANCE, 100.0)
    assert not tracker.on_path
    assert (tracker.phi, tracker.beta) == pytest.approx(tuple(PLAN.trajectory.positions[0] + 2 * PATH_TOLERANCE))
    assert len(tracker.transitions) == 0


def test_joint_states_back_along_the_path_end_following_it() -> None:
    """Palms going back along the path (another trajectory): off it, with velocities (the other way) at once,
    without them once further back than the tolerance."""
    for velocities in (True, False):
        tracker = _executing(PLAN, 99.0)
        position, velocity, _ = PLAN.trajectory.sample(3.0)
        tracker.measure(position, 100.0 + 3.0, velocity if velocities else None)
        assert tracker.on_path
        back = 3.0 - (0.02 if velocities else 0.05)     # within the time window: off by the rule alone
        position, velocity, _ = PLAN.trajectory.sample(back)
        tracker.measure(position, 100.0 + 3.02, -velocity if velocities else None)
        assert not tracker.on_path
        assert (tracker.phi, tracker.beta) == pytest.approx(tuple(position))


def test_joint_states_later_than_the_stamps_allow_are_off_the_path() -> None:
    """The end of the path, measured right after the start: the palms cannot be there yet (another trajectory)."""
    tracker = _executing(PLAN, 99.0)
    tracker.measure(PLAN.trajectory.positions[-1], 99.0 + PUBLISH_PERIOD)
    assert not tracker.on_path


def test_non_finite_joint_positions_are_refused_before_the_tracker_changes() -> None:
    """A NaN tilt read as a drop, and a NaN sample on the expected path ended path following."""
    tracker = _executing(PLAN, 99.0)
    before = (tracker.state, tracker.phi, tracker.beta, tracker.on_path)
    for bad in ((math.nan, 0.0), (1.0, math.nan), (math.inf, 0.0)):
        with pytest.raises(ValueError, match="must be finite"):
            tracker.measure(bad, 100.0)
        with pytest.raises(ValueError, match="must be finite"):
            tracker.update(*bad)
        with pytest.raises(ValueError, match="must be finite"):
            tracker.follow([PLAN.trajectory.positions[0], bad])
    assert (tracker.state, tracker.phi, tracker.beta, tracker.on_path) == before and not tracker.transitions
    position, stamp = _measured(PLAN.trajectory, [PLAN.duration])
    tracker.measure(position[0], stamp[0])
    assert tracker.on_path and tracker.state == PLAN.final_state
