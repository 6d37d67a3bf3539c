"""Tests of the pymunk rig (cone_manipulator.core.sim) against the quasi-static model."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import (Palm, angle_difference, catch_limit, flat_palm_beta, flush_theta,
                                               palm_direction, rotation)
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.sim import ConeRig, RigObservation

PALM_LENGTH = 0.25
LIBRARY = load_parts_library()
RECTANGLE = LIBRARY["rectangle_2to1"]
EXAMPLE = LIBRARY["example"]


@dataclass(frozen=True)
class Trajectory:
    """The smallest object satisfying the rig's trajectory protocol."""

    times: np.ndarray
    positions: np.ndarray


def _trace(rig: ConeRig, steps: int, every: int = 10) -> list[tuple]:
    """Poses, velocities and joints sampled every ``every`` steps."""
    out = []
    for _ in range(steps // every):
        rig.step(every)
        o = rig.observe()
        out.append((o.x, o.y, o.theta, o.velocity, o.angular_velocity, o.phi, o.beta, o.contact_state))
    return out


def _clear_tilt_transitions(part, phi_values, min_normalised_margin=0.1, overshoot=0.01):
    """(state, phi, start_beta, end_beta, target) for pure-tilt exits with a clearly positive margin."""
    found = []
    for phi in phi_values:
        for state in mechanics.all_states(part):
            for low, high in mechanics.stable_beta_intervals(part, state, phi, PALM_LENGTH):
                if high - low < 0.1:
                    continue
                for end, inward in ((low, +1.0), (high, -1.0)):
                    beyond = end - inward * overshoot
                    result = mechanics.fall(part, phi, beyond, flush_theta(state.edge_normal_angle, state.palm, phi,
                                                                           beyond), PALM_LENGTH)
                    if result.outcome == "fall" and result.target_stable \
                            and result.normalised_margin > min_normalised_margin:
                        found.append((state, phi, end + inward * 0.05, beyond, result.target))
    return found


def test_runs_are_bitwise_deterministic():
    def run() -> list[tuple]:
        rig = ConeRig(RECTANGLE, mu=0.1, palm_length=PALM_LENGTH)
        rig.place_in_state(mechanics.state_id(RECTANGLE, 0, Palm.LEFT), 1.5, -0.2)
        rig.command(1.5, -0.45)
        return _trace(rig, 3000)

    first, second = run(), run()
    assert first == second
    assert first[0][:3] != first[-1][:3]  # something happened


def test_a_placement_forgets_the_previous_run():
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    state = mechanics.state_id(RECTANGLE, 0, Palm.LEFT)
    traces = []
    for _ in range(2):
        rig.place_in_state(state, 1.5, -0.3)
        rig.command(1.5, -0.5)
        traces.append(_trace(rig, 1200))
    assert traces[0] == traces[1]


@pytest.mark.parametrize("mu", [0.0, 0.2])
@pytest.mark.parametrize("part", [RECTANGLE, EXAMPLE], ids=lambda p: p.name)
def test_a_stable_state_stays_while_the_cone_is_held(part, mu):
    phi, beta = math.pi / 3, 0.3
    rig = ConeRig(part, mu=mu, palm_length=PALM_LENGTH)
    poses = mechanics.stable_states(part, phi, beta, PALM_LENGTH)
    assert poses
    for pose in poses:
        rig.place_in_state(pose.state, phi, beta)
        placed = rig.observe()
        assert placed.contact_state is not None and placed.contact_state.matches(
            pose.state.edge_normal_angle, pose.state.palm)
        assert {(c.palm, c.vertex_index) for c in pose.contacts} == {(c.palm, c.vertex_index)
                                                                    for c in placed.contacts}
        rested = rig.run_until_rest(timeout=3.0)
        assert rested.at_rest and not rested.dropped
        assert rested.state is not None and rested.state.matches(pose.state.edge_normal_angle, pose.state.palm)
        assert abs(angle_difference(rested.theta, pose.theta)) < 2e-3
        assert math.dist((rested.x, rested.y), pose.cg_world) < 0.01 * part.radius


def test_a_state_that_is_no_minimum_does_not_stay():
    phi, beta = math.pi / 3, 0.3
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    unstable = [s for s in mechanics.all_states(RECTANGLE)
                if mechanics.check_state(RECTANGLE, s, phi, beta, PALM_LENGTH).condition
                is mechanics.Condition.NOT_MINIMUM]
    assert unstable
    for state in unstable:
        rig.place_in_state(state, phi, beta)
        rested = rig.run_until_rest(timeout=3.0)
        assert rested.at_rest
        assert rested.state is not None and not rested.state.matches(state.edge_normal_angle, state.palm)
        landed = mechanics.fall(RECTANGLE, phi, beta, flush_theta(state.edge_normal_angle, state.palm, phi, beta))
        assert rested.state.matches(landed.target.edge_normal_angle, landed.target.palm)


def test_with_edges_flush_on_both_palms_the_rest_state_is_the_pose_it_is_in():
    """The right triangle in e1/right at the opening of its 0.54 rad vertex: edge 0 lies flush on the left palm
    too, and the contact geometry alone names no state (it was None: the driver published no rest state)."""
    part = LIBRARY["right_triangle"]
    phi = float(math.pi - part.vertex_turns[1])
    state = mechanics.state_id(part, 1, Palm.RIGHT)
    rig = ConeRig(part, mu=0.0, palm_length=0.25)
    rig.place_in_state(state, phi, -0.6)
    for _ in range(900):
        rig.step()
    observed = rig.observe()
    assert {c.palm for c in observed.contacts if c.vertex_index in (0, 1)} == {Palm.LEFT, Palm.RIGHT}
    twins = (state, mechanics.state_id(part, 0, Palm.LEFT))      # one pose: edge 0 flush on the left palm too
    assert observed.at_rest and observed.state is not None
    assert any(observed.state.matches(twin.edge_normal_angle, twin.palm) for twin in twins)


def test_tilting_past_the_catch_limit_drops_the_part():
    phi = math.pi / 3
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    rig.place_in_state(mechanics.stable_states(RECTANGLE, phi, 0.3, PALM_LENGTH)[0].state, phi, 0.3)
    rig.command(phi, catch_limit(phi) + 0.2)
    observation = rig.run_until_rest(timeout=10.0)
    assert observation.dropped and not observation.at_rest and observation.state is None
    assert observation.beta > catch_limit(phi)
    rig.step(600)
    assert rig.observe().dropped  # latched


def test_a_part_below_the_hinge_has_dropped_while_still_within_the_palms_reach():
    """The drop latches as soon as the CG is part.radius below the hinge, not only once it is out of reach."""
    phi = math.pi / 3
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    rig.place_in_state(mechanics.stable_states(RECTANGLE, phi, 0.3, PALM_LENGTH)[0].state, phi, 0.3)
    rig.command(phi, catch_limit(phi) + 0.6)
    for _ in range(round(5.0 / rig.dt)):
        rig.step()
        if rig.dropped:
            break
    observation = rig.observe()
    assert observation.dropped and observation.y < -RECTANGLE.radius
    assert math.hypot(observation.x, observation.y) < PALM_LENGTH + RECTANGLE.radius


def test_held_in_a_stable_state_the_part_does_not_drop():
    phi = math.pi / 3
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    rig.place_in_state(mechanics.stable_states(RECTANGLE, phi, 0.3, PALM_LENGTH)[0].state, phi, 0.3)
    rig.step(1200)
    assert not rig.observe().dropped


@pytest.mark.parametrize("palm", list(Palm), ids=lambda p: p.label)
def test_the_flat_palm_start_rests_on_the_chosen_edge(palm):
    phi, position = 1.0, 0.12
    for edge in EXAMPLE.edges:
        rig = ConeRig(EXAMPLE, mu=0.2, palm_length=PALM_LENGTH)
        rig.place_on_flat_palm(palm, edge.index, position, phi)
        rested = rig.run_until_rest(timeout=3.0)
        assert rested.at_rest
        assert rested.state is not None and rested.state.matches(edge.normal_angle, palm)
        assert rested.touching(palm.other) == ()
        assert rested.beta == pytest.approx(flat_palm_beta(phi, palm))
        along = rotation(rested.beta) @ palm_direction(phi, palm)
        assert float(np.dot((rested.x, rested.y), along)) == pytest.approx(position, abs=1e-3 * EXAMPLE.radius)


@settings(max_examples=40, deadline=None)
@given(edge_index=st.integers(0, RECTANGLE.vertex_count - 1), palm=st.sampled_from(list(Palm)),
       position=st.floats(0.05, 0.2), phi=st.floats(0.6, 2.6))
def test_flat_palm_placement_geometry(edge_index, palm, position, phi):
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    try:
        rig.place_on_flat_palm(palm, edge_index, position, phi)
    except ValueError:
        assume(False)
    placed = rig.observe()
    edge_vertices = {edge_index, (edge_index + 1) % RECTANGLE.vertex_count}
    assert set(placed.touching(palm)) == edge_vertices
    assert placed.touching(palm.other) == ()
    assert all(abs(c.distance) < 1e-12 for c in placed.contacts)
    along = rotation(placed.beta) @ palm_direction(phi, palm)
    assert float(np.dot((placed.x, placed.y), along)) == pytest.approx(position, abs=1e-12)
    assert along[1] == pytest.approx(0.0, abs=1e-12)  # the palm is horizontal


def test_flat_palm_placement_rejects_impossible_starts():
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    with pytest.raises(ValueError, match="other|touch"):
        rig.place_on_flat_palm(Palm.LEFT, 0, 0.035, 0.6)  # crosses the other palm near the hinge
    with pytest.raises(ValueError, match="off the palm"):
        rig.place_on_flat_palm(Palm.LEFT, 0, 0.24, 1.0)
    with pytest.raises(ValueError, match="edge_index"):
        rig.place_on_flat_palm(Palm.LEFT, 7, 0.1, 1.0)
    with pytest.raises(ValueError, match="phi"):
        rig.place_on_flat_palm(Palm.LEFT, 0, 0.1, math.pi)


def test_following_a_trajectory_tracks_it():
    phi, beta = 1.2, 0.1
    rig = ConeRig(RECTANGLE, mu=0.1, palm_length=PALM_LENGTH)
    rig.place_in_state(mechanics.stable_states(RECTANGLE, phi, beta, PALM_LENGTH)[0].state, phi, beta)
    times = np.linspace(0.0, 3.0, 31)
    positions = np.stack([phi + 0.2 * np.sin(times), beta + 0.3 * np.sin(0.5 * times)], -1)  # within 0.2 rad/s
    steps = rig.follow(Trajectory(times, positions))
    assert steps == round(3.0 / rig.dt)
    joint_error = palm_error = 0.0
    for _ in range(steps):
        rig.step()
        o = rig.observe()
        expected = [np.interp(o.sim_time, times, positions[:, j]) for j in range(2)]
        joint_error = max(joint_error, abs(o.phi - expected[0]), abs(o.beta - expected[1]))
        for palm in Palm:
            direction = rotation(o.beta) @ palm_direction(o.phi, palm)
            palm_error = max(palm_error, abs(angle_difference(rig.palm_world_angle(palm),
                                                              math.atan2(direction[1], direction[0]))))
    assert joint_error < 1e-9
    assert palm_error < 1e-9
    assert (o.phi, o.beta) == pytest.approx(tuple(positions[-1]), abs=1e-12)


def test_a_too_fast_trajectory_lags_at_the_rate_limit_and_arrives():
    phi, beta = 1.2, 0.1
    rig = ConeRig(RECTANGLE, mu=0.1, palm_length=PALM_LENGTH, max_joint_speed=0.5)
    rig.place_in_state(mechanics.stable_states(RECTANGLE, phi, beta, PALM_LENGTH)[0].state, phi, beta)
    steps = rig.follow(Trajectory(np.array([0.0, 0.1]), np.array([[phi, beta], [phi, beta + 0.2]])))
    assert steps == math.ceil(0.2 / (0.5 * rig.dt) - 1e-9)
    rig.step()
    assert rig.observe().beta_velocity == pytest.approx(0.5)
    rig.step(steps - 1)
    assert rig.joints == pytest.approx((phi, beta + 0.2), abs=1e-12)
    rig.step()
    assert rig.observe().beta_velocity == 0.0


def test_command_moves_the_joints_in_a_straight_line_at_the_rate_limit():
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    rig.place_in_state(mechanics.state_id(RECTANGLE, 0, Palm.LEFT), 1.0, 0.0)
    rig.command(1.1, -0.2)
    samples = []
    for _ in range(math.ceil(0.2 / (rig.max_joint_speed * rig.dt)) + 5):
        rig.step()
        samples.append(rig.joints)
    samples = np.array(samples)
    assert np.max(np.abs(np.diff(samples, axis=0))) <= rig.max_joint_speed * rig.dt * (1 + 1e-9)
    assert samples[-1] == pytest.approx([1.1, -0.2], abs=1e-12)
    # straight line: phi - 1.0 = -(beta) / 2 all along
    assert np.allclose(samples[:, 0] - 1.0, -0.5 * samples[:, 1], atol=1e-12)


def test_the_part_is_at_rest_only_after_rest_hold_seconds_of_stillness():
    """at_rest (and with it the observed state) waits for rest_hold of stillness after a placement or a motion."""
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    state = mechanics.state_id(RECTANGLE, 0, Palm.LEFT)
    rig.place_in_state(state, 1.0, 0.0)
    hold = round(rig.rest_hold / rig.dt)
    rig.step(hold - 1)
    assert not rig.at_rest and rig.observe().state is None
    assert rig.run_until_rest(1.0).state == state
    rig.command(1.0, 0.05)
    rig.step(hold - 1)
    assert not rig.observe().at_rest
    rested = rig.run_until_rest(5.0)
    assert rested.at_rest and rested.state == state


def test_each_joint_keeps_its_own_rate_limit():
    phi, beta = 1.2, 0.1
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH, max_joint_speed=(0.2, 0.5))
    rig.place_in_state(mechanics.stable_states(RECTANGLE, phi, beta, PALM_LENGTH)[0].state, phi, beta)
    rig.command(phi + 0.1, beta + 0.2)  # the hinge, at 0.2 rad/s, takes longest: the tilt moves at 0.4
    samples = [rig.joints]
    for _ in range(math.ceil(0.1 / (0.2 * rig.dt)) + 2):
        rig.step()
        samples.append(rig.joints)
    samples = np.array(samples)
    assert np.max(np.abs(np.diff(samples, axis=0)), axis=0) == pytest.approx([0.2 * rig.dt, 0.4 * rig.dt])
    assert samples[-1] == pytest.approx([phi + 0.1, beta + 0.2], abs=1e-12)
    # A setpoint jump of the hinge alone, as the driver streams it over a control period of 0.01 s.
    rig.follow(Trajectory(np.array([0.0, 0.01]), np.array([samples[-1], samples[-1] + [0.009, 0.0]])))
    rig.step()
    assert rig.observe().phi_velocity == pytest.approx(0.2)
    # One number sets both limits; the substeps follow the larger one.
    rig.max_joint_speed = 0.5
    assert rig.joint_speed_limits == (0.5, 0.5)
    assert rig.substeps == ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH, max_joint_speed=(0.1, 0.5)).substeps
    with pytest.raises(ValueError, match="speed limits"):
        rig.joint_speed_limits = (0.2, 0.0)


@pytest.mark.parametrize("transition", _clear_tilt_transitions(RECTANGLE, [1.0, 1.3, 1.6])[::3],
                         ids=lambda t: f"{t[0].label}@phi={t[1]}->{t[4].label}")
def test_a_clear_tilt_transition_reaches_the_model_target(transition):
    state, phi, start_beta, end_beta, target = transition
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    rig.place_in_state(state, phi, start_beta)
    assert rig.run_until_rest(timeout=3.0).state.matches(state.edge_normal_angle, state.palm)
    rig.command(phi, end_beta)
    rested = rig.run_until_rest(timeout=10.0)
    assert rested.at_rest and rested.state is not None
    assert rested.state.matches(target.edge_normal_angle, target.palm), f"landed in {rested.state}"


def test_there_are_clear_transitions_to_test():
    assert len(_clear_tilt_transitions(RECTANGLE, [1.0, 1.3, 1.6])) >= 4


def test_bad_input_is_rejected_with_a_message():
    with pytest.raises(ValueError, match="mu"):
        ConeRig(RECTANGLE, mu=-0.1, palm_length=PALM_LENGTH)
    with pytest.raises(ValueError, match="palm_length"):
        ConeRig(RECTANGLE, mu=0.0, palm_length=0.0)
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    with pytest.raises(RuntimeError, match="place the part"):
        rig.step()
    rig.place_in_state(mechanics.state_id(RECTANGLE, 0, Palm.LEFT), 1.0, 0.0)
    with pytest.raises(ValueError, match="phi"):
        rig.command(3.5, 0.0)
    with pytest.raises(ValueError, match="positions"):
        rig.follow(Trajectory(np.array([0.0, 1.0]), np.zeros((3, 2))))
    with pytest.raises(ValueError, match="increasing"):
        rig.follow(Trajectory(np.array([0.0, 0.0]), np.ones((2, 2))))


def test_values_the_rig_would_misread_are_refused_not_taken():
    """A NaN rest speed made a moving part count as at rest, a negative contact tolerance showed no contacts (no
    state, ever), 2.9 iterations ran 2, a NaN tilt placed the part at NaN and a negative timeout ran no step: all
    without a word."""
    for keywords, name in (({"rest_speed": math.nan}, "rest_speed"), ({"rest_speed": -1.0}, "rest_speed"),
                           ({"contact_tolerance": -1.0}, "contact_tolerance"),
                           ({"contact_tolerance": math.inf}, "contact_tolerance"), ({"iterations": 2.9}, "iterations")):
        with pytest.raises(ValueError, match=name):
            ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH, **keywords)
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH)
    state = mechanics.state_id(RECTANGLE, 0, Palm.LEFT)
    for beta in (math.nan, math.inf):
        with pytest.raises(ValueError, match="beta"):
            rig.place_in_state(state, 1.0, beta)
    rig.place_in_state(state, 1.0, 0.0)
    for timeout in (-1.0, math.nan):
        with pytest.raises(ValueError, match="timeout"):
            rig.run_until_rest(timeout)
    assert ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH, iterations=30.0).iterations == 30


def test_the_clock_advances_by_dt_per_step():
    rig = ConeRig(RECTANGLE, mu=0.0, palm_length=PALM_LENGTH, dt=1.0 / 500.0)
    rig.place_in_state(mechanics.state_id(RECTANGLE, 0, Palm.LEFT), 1.0, 0.0)
    assert rig.sim_time == 0.0
    rig.step(250)
    assert isinstance(rig.observe(), RigObservation)
    assert rig.observe().sim_time == pytest.approx(0.5, abs=1e-12)
