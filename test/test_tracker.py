"""Model tracker and replay: vectorised following equals step-by-step updates; falls and drops; measured samples
follow the executed trajectory's path however sparse they come, and a straight move off it."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import Planner, PlannerSettings, PlanRequest
from cone_manipulator.core.tracker import PATH_TOLERANCE, ModelTracker, replay
from cone_manipulator.core.trajectory import time_parameterise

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
@given(st.lists(st.integers(1, 250), min_size=1, max_size=40), st.integers(0, 50))
def test_sparse_joint_states_follow_the_plan_path_to_the_plans_states(gaps, delay) -> None:
    """Whichever joint states a slow subscriber keeps (gaps of 1 to 250 publish periods, 5 s), the transitions are
    the plan's; samples at rest before the trajectory starts (``delay`` periods) and after its end included."""
    publish = np.arange(-delay, int(PLAN.duration / PUBLISH_PERIOD) + 100) * PUBLISH_PERIOD
    kept = np.unique(np.clip(np.cumsum(gaps), 0, len(publish) - 1))
    kept = np.append(kept[kept < len(publish) - 1], len(publish) - 1)     # the latest, at rest after the end
    positions, stamps = _measured(PLAN.trajectory, publish[kept])
    tracker = _executing(PLAN, 100.0 + publish[0] - PUBLISH_PERIOD)
    for position, stamp in zip(positions, stamps):
        tracker.measure(position, stamp)
    assert tracker.on_path
    assert [t.to_state for t in tracker.transitions] == _planned(PLAN) and tracker.state == PLAN.final_state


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


def test_the_stamps_tell_apart_two_passes_through_one_point() -> None:
    """A path out past a boundary (a fall) and back through a point it passed on the way out: measured there, the
    palms are on the first pass or the second by the stamp, and the model has fallen only on the second."""
    start = mechanics.state_id(PART, 0, Palm.LEFT)
    phi = 1.2
    (low, high), = mechanics.stable_beta_intervals(PART, start, phi, SETTINGS.limits.palm_length)
    inside, near, beyond = 0.5 * (low + high), low + 0.1, low - 0.05
    trajectory = time_parameterise([(phi, inside), (phi, near), (phi, beyond), (phi, near), (phi + 0.2, near)],
                                   max_velocity=SETTINGS.max_velocity, max_acceleration=SETTINGS.max_acceleration)
    out, back = trajectory.waypoint_times[1], trajectory.waypoint_times[3]
    fallen = replay(PART, start, [(phi, inside), (phi, beyond)], SETTINGS.limits.palm_length).final_state
    assert fallen is not None and fallen != start
    for when, state in ((out, start), (back, fallen)):
        tracker = ModelTracker(PART, start, SETTINGS.limits.palm_length)
        tracker.update(phi, inside)
        tracker.expect(trajectory, 10.0)
        tracker.measure(trajectory.sample(0.5 * out)[0], 10.0 + 0.5 * out)      # on the way out
        tracker.measure((phi, near), 10.0 + when)
        assert tracker.on_path and tracker.state == state


def test_joint_states_off_the_path_end_following_it_and_the_tracker_moves_straight() -> None:
    tracker = _executing(PLAN, 99.0)
    tracker.measure(PLAN.trajectory.positions[0] + 2 * PATH_TOLERANCE, 100.0)
    assert not tracker.on_path
    assert (tracker.phi, tracker.beta) == tuple(PLAN.trajectory.positions[0] + 2 * PATH_TOLERANCE)
    assert len(tracker.transitions) == 0


def test_joint_states_later_than_the_stamps_allow_are_off_the_path() -> None:
    """The end of the path, measured right after the start: the palms cannot be there yet (another trajectory)."""
    tracker = _executing(PLAN, 99.0)
    tracker.measure(PLAN.trajectory.positions[-1], 99.0 + PUBLISH_PERIOD)
    assert not tracker.on_path
