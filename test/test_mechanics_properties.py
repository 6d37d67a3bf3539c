"""Property-based tests (hypothesis) of the cone model's mechanics on random convex parts."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cone_manipulator.core.conventions import catch_limit, flush_theta, rotation
from cone_manipulator.core.mechanics import (all_states, cg_position, check_state, fall, falls, potential_energy,
                                             stable_states)
from cone_manipulator.core.part import Part, make_part

from fall_oracle import check_batch

PSI_GRID = np.linspace(-math.pi, math.pi, 20000, endpoint=False)
SETTINGS = settings(deadline=None, max_examples=150)


@st.composite
def convex_parts(draw) -> Part:
    """Convex polygons of 3..12 vertices, a few cm in size, with a random CG strictly inside."""
    count = draw(st.integers(3, 12))
    gaps = np.array(draw(st.lists(st.floats(0.2, 1.0), min_size=count, max_size=count)))
    angles = np.cumsum(gaps / gaps.sum() * 2.0 * math.pi)
    if np.max(gaps / gaps.sum() * 2.0 * math.pi) >= math.pi - 0.05:   # keep the CG well inside
        gaps = np.ones(count)
        angles = np.cumsum(gaps / count * 2.0 * math.pi)
    axis_x, axis_y = draw(st.floats(0.01, 0.04)), draw(st.floats(0.01, 0.04))
    turn = draw(st.floats(-math.pi, math.pi))
    points = np.stack([axis_x * np.cos(angles), axis_y * np.sin(angles)], -1) @ rotation(turn).T
    weights = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=count, max_size=count)))
    shrink = draw(st.floats(0.0, 0.9))
    centroid = points.mean(axis=0)
    cg = centroid + shrink * (weights @ points / weights.sum() - centroid)
    return make_part(points, center_of_gravity=cg, name="hypothesis")


@st.composite
def caught_configurations(draw) -> tuple[float, float]:
    """(phi, beta) with the part caught, away from the catch limit."""
    phi = draw(st.floats(0.2, 2.9))
    limit = catch_limit(phi) - 0.01
    return phi, draw(st.floats(-limit, limit))


@SETTINGS
@given(part=convex_parts(), configuration=caught_configurations())
def test_a_caught_part_always_has_a_stable_state(part, configuration):
    phi, beta = configuration
    assert stable_states(part, phi, beta)


@SETTINGS
@given(part=convex_parts(), phi=st.floats(0.2, 2.9), beta=st.floats(-1.5, 1.5), theta=st.floats(-math.pi, math.pi))
def test_a_fall_ends_in_a_stable_state_or_a_drop(part, phi, beta, theta):
    result = fall(part, phi, beta, theta)
    if abs(beta) >= catch_limit(phi):
        assert result.outcome == "drop" and result.target is None
    else:
        assert result.outcome in ("fall", "rest")
        assert result.target_stable
        assert check_state(part, result.target, phi, beta).stable


@SETTINGS
@given(part=convex_parts(), configuration=caught_configurations(), theta=st.floats(-math.pi, math.pi))
def test_the_fall_target_is_a_local_minimum_of_u(part, configuration, theta):
    phi, beta = configuration
    result = fall(part, phi, beta, theta)
    psi = result.target_theta - beta
    u_target, u_below, u_above = potential_energy(part, phi, beta, np.array([psi, psi - 1e-5, psi + 1e-5]))
    assert u_below > u_target and u_above > u_target
    u_start = float(potential_energy(part, phi, beta, theta - beta))
    assert u_target <= u_start + 1e-15


@SETTINGS
@given(part=convex_parts(), configuration=caught_configurations(), theta=st.floats(-math.pi, math.pi))
def test_the_energy_margin_is_bounded_by_the_range_of_u(part, configuration, theta):
    phi, beta = configuration
    result = fall(part, phi, beta, theta)
    u = potential_energy(part, phi, beta, PSI_GRID)
    u_range = float(u.max() - u.min())
    assert -u_range - 1e-12 <= result.energy_margin <= u_range + 1e-12
    assert math.isclose(result.normalised_margin, result.energy_margin / part.radius)


@SETTINGS
@given(part=convex_parts(), palm_length=st.sampled_from([math.inf, 0.06, 0.03]),
       points=st.lists(st.tuples(st.floats(0.05, 3.09), st.floats(-1.6, 1.6), st.floats(-math.pi, math.pi),
                                 st.integers(-1, 23)), min_size=1, max_size=10))
def test_falls_at_many_points_agree_with_the_oracle(part, palm_length, points):
    """Mixed drops, unsupported starts, rests (flush starts) and falls in one batch, each against the oracle."""
    states = all_states(part)
    phi, beta, theta = (np.array(column, dtype=float) for column in list(zip(*points))[:3])
    for k, (_, _, _, which) in enumerate(points):
        if which >= 0:       # start flush in a state: a rest or a release from that state
            state = states[which % len(states)]
            theta[k] = flush_theta(state.edge_normal_angle, state.palm, phi[k], beta[k])
    check_batch(part, falls(part, phi, beta, theta, palm_length), phi, beta, theta, palm_length)


@SETTINGS
@given(part=convex_parts(), phi=st.floats(0.01, math.pi - 0.01), psi=st.floats(-math.pi, math.pi))
def test_the_cg_is_within_the_unsupported_checks_bound(part, phi, psi):
    """|t| <= radius max(2 cos(phi/2), 1) / sin(phi): the bound by which falls skip the palm-length check."""
    t = cg_position(part, phi, psi)
    bound = part.radius * max(2.0 * math.cos(0.5 * phi), 1.0) / math.sin(phi)
    assert math.hypot(*t) <= bound * (1.0 + 1e-9)
