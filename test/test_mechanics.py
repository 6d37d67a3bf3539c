"""The cone model's mechanics: the paper's facts, invariances, and agreement with brute force and the fall oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from cone_manipulator.core.conventions import (Palm, StateId, angle_difference, catch_limit, flush_psi, palm_direction,
                                               palm_normal, rotation, wrap_angle)
from cone_manipulator.core.mechanics import (BATCH_OUTCOMES, Condition, all_states, cg_position, check_state, fall,
                                             falls, flush_slopes, kink_slopes, palm_kinks, potential_energy,
                                             release_from_state, releases_from_states, rest_pose, stable_along,
                                             stable_beta_intervals, stable_states, state_id, state_placements,
                                             support_vertices)
from cone_manipulator.core.part import Part, load_parts_library, make_part

from fall_oracle import check_batch, contacts, flush_orientation, maxima, oracle_fall

GRID = 40000
PSI_GRID = np.linspace(-math.pi, math.pi, GRID, endpoint=False)


def random_convex_part(rng: np.random.Generator, count: int | None = None, size: float = 0.03) -> Part:
    """A random convex polygon (points on a random ellipse) with a random CG strictly inside."""
    count = int(rng.integers(3, 10)) if count is None else count
    while True:
        angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, count))
        gaps = np.diff(np.append(angles, angles[0] + 2.0 * math.pi))
        if gaps.min() > 0.15 and gaps.max() < math.pi - 0.1:
            break
    axes = size * rng.uniform(0.4, 1.0, 2)
    points = np.stack([axes[0] * np.cos(angles), axes[1] * np.sin(angles)], -1) @ rotation(rng.uniform(-3, 3)).T
    weights = rng.dirichlet(np.ones(count))
    centroid = points.mean(axis=0)
    cg = centroid + 0.8 * (weights @ points - centroid)
    offset = rng.uniform(-0.01, 0.01, 2)
    return make_part(points + offset, center_of_gravity=cg + offset, name="random")


def random_parts(seed: int, how_many: int) -> list[Part]:
    rng = np.random.default_rng(seed)
    return [random_convex_part(rng) for _ in range(how_many)]


def random_configuration(rng: np.random.Generator, margin: float = 0.05) -> tuple[float, float]:
    phi = float(rng.uniform(0.3, 2.8))
    limit = catch_limit(phi) - margin
    return phi, float(rng.uniform(-limit, limit))


def kink_distance(part: Part, state, phi: float, beta: float) -> float:
    """How far (in dU/dpsi, m/rad) condition 2 is from an equality: small means near-degenerate."""
    a_l, b_l, a_r, b_r = flush_slopes(part, state.edge_index, state.palm, phi)
    left = a_l * math.sin(beta) + b_l * math.cos(beta)
    right = a_r * math.sin(beta) + b_r * math.cos(beta)
    return float(min(abs(left), abs(right)))


@pytest.fixture(scope="module")
def library() -> dict[str, Part]:
    return load_parts_library()


# ---------------------------------------------------------------------------------------------
# Placement and energy.

def test_cg_touches_both_palm_lines():
    part = random_parts(1, 1)[0]
    phi = 1.1
    psi = np.linspace(-3, 3, 50)
    t = cg_position(part, phi, psi)
    for palm in (Palm.LEFT, Palm.RIGHT):
        normal = palm_normal(phi, palm)
        points = t[:, None, :] + np.einsum("kij,nj->kni", rotation(psi), part.hull_from_cg)
        distances = points @ normal
        assert np.allclose(distances.min(axis=1), 0.0, atol=1e-15)
        left, right = support_vertices(part, phi, psi)
        index = left if palm is Palm.LEFT else right
        assert np.allclose(distances[np.arange(len(psi)), index], 0.0, atol=1e-15)


def test_potential_energy_vectorised_equals_pointwise():
    part = random_parts(2, 1)[0]
    phi, beta = 0.9, 0.2
    vectorised = potential_energy(part, phi, beta, PSI_GRID[::97])
    pointwise = [float(potential_energy(part, phi, beta, float(p))) for p in PSI_GRID[::97]]
    assert np.allclose(vectorised, pointwise, rtol=0, atol=1e-15)
    phis = np.linspace(0.3, 2.8, 7)[:, None]
    grid = potential_energy(part, phis, beta, PSI_GRID[None, ::997])
    assert grid.shape == (7, len(PSI_GRID[::997]))
    assert np.allclose(grid[3], potential_energy(part, float(phis[3, 0]), beta, PSI_GRID[::997]), atol=1e-15)


def test_potential_energy_is_world_height_of_cg():
    part = random_parts(3, 1)[0]
    phi, beta, psi = 1.3, -0.4, 0.7
    cg_world = rotation(beta) @ cg_position(part, phi, psi)
    assert float(potential_energy(part, phi, beta, psi)) == pytest.approx(cg_world[1], abs=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_flush_slopes_agree_with_finite_differences(seed):
    rng = np.random.default_rng(100 + seed)
    part = random_convex_part(rng)
    phi, beta = random_configuration(rng)
    step = 1e-6
    for state in all_states(part):
        psi = float(flush_psi(state.edge_normal_angle, state.palm, phi))
        a_l, b_l, a_r, b_r = flush_slopes(part, state.edge_index, state.palm, phi)
        u0, u_minus, u_plus = potential_energy(part, phi, beta, np.array([psi, psi - step, psi + step]))
        assert (u0 - u_minus) / step == pytest.approx(a_l * math.sin(beta) + b_l * math.cos(beta), abs=1e-6)
        assert (u_plus - u0) / step == pytest.approx(a_r * math.sin(beta) + b_r * math.cos(beta), abs=1e-6)


def test_flush_slopes_vectorised_over_phi():
    part = random_parts(4, 1)[0]
    phis = np.linspace(0.3, 2.8, 9)
    slopes = np.array(flush_slopes(part, 1, Palm.RIGHT, phis))
    for i, phi in enumerate(phis):
        assert np.allclose(slopes[:, i], flush_slopes(part, 1, "right", float(phi)), atol=1e-15)


# ---------------------------------------------------------------------------------------------
# Stable states.

def grid_minima(part: Part, phi: float, beta: float) -> np.ndarray:
    """psi of the strict local minima of U on the dense grid."""
    u = potential_energy(part, phi, beta, PSI_GRID)
    is_min = (u < np.roll(u, 1)) & (u < np.roll(u, -1))
    return PSI_GRID[is_min]


@pytest.mark.parametrize("seed", range(8))
def test_stable_states_are_the_local_minima_of_u(seed):
    rng = np.random.default_rng(200 + seed)
    part = random_convex_part(rng)
    phi, beta = random_configuration(rng)
    poses = stable_states(part, phi, beta)
    if any(kink_distance(part, state, phi, beta) < 1e-4 for state in all_states(part)):
        pytest.skip("near-degenerate configuration")
    minima = grid_minima(part, phi, beta)
    assert len(poses) == len(minima) >= 1
    step = 2 * math.pi / GRID
    for pose in poses:
        assert np.min(np.abs(angle_difference(minima, pose.psi))) <= 1.5 * step


def test_stable_states_none_when_not_caught(library):
    part = library["example"]
    phi = 1.0
    assert stable_states(part, phi, catch_limit(phi) + 1e-9) == []
    assert stable_states(part, phi, -catch_limit(phi) - 1e-9) == []
    assert stable_states(part, phi, catch_limit(phi) - 1e-3)


def test_the_catch_limit_itself_does_not_catch(library):
    """Condition 1 is strict: exactly at |beta| = pi/2 - phi/2 (a palm level, the flat start) nothing is stable.

    The scalar check (check_state, stable_states) and the vectorised one (stable_along) agree on it.
    """
    part = library["example"]
    for phi in (0.6, 1.2, 2.0):
        for beta in (catch_limit(phi), -catch_limit(phi)):
            assert stable_states(part, phi, beta) == []
            assert {check_state(part, state, phi, beta).condition for state in all_states(part)} \
                == {Condition.NOT_CAUGHT}
            assert not any(stable_along(part, state, phi, beta) for state in all_states(part))
        assert stable_states(part, phi, np.nextafter(catch_limit(phi), 0.0))


def test_stable_states_match_check_state(library):
    rng = np.random.default_rng(5)
    for part in library.values():
        for _ in range(20):
            phi, beta = random_configuration(rng, margin=-0.1)
            stable = {p.state for p in stable_states(part, phi, beta, 0.04)}
            for state in all_states(part):
                assert check_state(part, state, phi, beta, 0.04).stable == (state in stable)


def test_check_state_reports_each_condition(library):
    part = library["rectangle_2to1"]
    state = state_id(part, 0, Palm.LEFT)
    phi = 1.2
    assert check_state(part, state, phi, 0.0).condition is Condition.STABLE
    assert check_state(part, state, phi, catch_limit(phi) + 0.01).condition is Condition.NOT_CAUGHT
    pose = rest_pose(part, state, phi, 0.0)
    assert check_state(part, state, phi, 0.0, pose.max_palm_coordinate - 1e-6).condition is Condition.OFF_PALM
    assert check_state(part, state, phi, 0.0, pose.max_palm_coordinate + 1e-6).stable
    short_edge = state_id(part, 1, Palm.LEFT)  # stable only for beta > 0.285 at phi = 1.2
    assert check_state(part, short_edge, phi, 0.3).stable
    assert check_state(part, short_edge, phi, 0.2).condition is Condition.NOT_MINIMUM


def test_rest_pose_geometry(library):
    part = library["pentagon"]
    phi, beta = 1.4, 0.1
    for state in all_states(part):
        pose = rest_pose(part, state, phi, beta)
        assert pose.theta == pytest.approx(wrap_angle(pose.psi + beta))
        assert np.allclose(pose.cg_cone, cg_position(part, phi, pose.psi), atol=1e-14)
        assert np.allclose(pose.cg_world, rotation(beta) @ np.array(pose.cg_cone), atol=1e-14)
        assert [c.palm for c in pose.contacts] == [state.palm, state.palm, state.palm.other]
        assert pose.contacts[0].vertex_index == state.edge_index
        for contact in pose.contacts:
            vertex = np.array(pose.cg_cone) + rotation(pose.psi) @ part.hull_from_cg[contact.vertex_index]
            assert np.allclose(vertex, contact.point_cone, atol=1e-14)
            assert np.allclose(contact.point_cone, contact.s * palm_direction(phi, contact.palm), atol=1e-14)
            assert contact.s >= 0.0


def double_flush_opening(part: Part, left_edge: int, right_edge: int) -> float:
    """The opening at which edge ``left_edge`` on the left palm and ``right_edge`` on the right are flush at once."""
    alpha = part.edge_normal_angles
    return float(np.mod(alpha[left_edge] - alpha[right_edge] - math.pi, 2.0 * math.pi))


def assert_one_placement(part: Part, first, second) -> None:
    """Two StateChecks of the names of one double-flush placement: same condition and pose; the oracle's contacts."""
    assert first.condition is second.condition
    assert abs(angle_difference(first.pose.theta, second.pose.theta)) < 1e-12
    for check in (first, second):
        pose = check.pose
        touching = {(palm, vertex): s for palm, vertex, s in contacts(part, pose.phi, pose.psi)}
        assert len(touching) == 4 == len(pose.contacts)
        assert {(c.palm.label, c.vertex_index) for c in pose.contacts} == set(touching)
        assert all(abs(c.s - touching[c.palm.label, c.vertex_index]) < 1e-12 for c in pose.contacts)
        assert pose.max_palm_coordinate == pytest.approx(max(touching.values()), abs=1e-12)


@pytest.mark.parametrize("beta", [-0.7, -0.1, 0.0, 0.45])
def test_double_flush_of_the_rectangle(library, beta):
    """At phi = pi/2 each corner of the rectangle fits in the hinge: edge k on the left, edge k+1 on the right.

    Each placement has two names and four contacts; U has a strict minimum there (the oracle's rest), so
    both names are stable and the rest names the first of them. Condition 3 looks at all four contacts:
    every placement has one end of a long edge (0.06 m) on a palm.
    """
    part = library["rectangle_2to1"]
    phi = 0.5 * math.pi
    states = all_states(part)
    assert [pose.state for pose in stable_states(part, phi, beta)] == states
    for k in range(part.vertex_count):
        left, right = state_id(part, k, Palm.LEFT), state_id(part, (k + 1) % part.vertex_count, Palm.RIGHT)
        assert_one_placement(part, check_state(part, left, phi, beta), check_state(part, right, phi, beta))
        expected = oracle_fall(part, phi, beta, rest_pose(part, left, phi, beta).theta)
        assert expected.outcome == "rest" and len(expected.targets) == 2
        for state in (left, right):
            assert any(state.matches(angle, palm) for palm, angle in expected.targets)
            result = release_from_state(part, state, phi, beta)
            assert result.outcome == "rest" and result.target_stable
            assert result.target == min(left, right, key=states.index)
            assert check_state(part, state, phi, beta, 0.06 - 1e-6).condition is Condition.OFF_PALM
            assert check_state(part, state, phi, beta, 0.06 + 1e-6).stable
    assert stable_states(part, phi, beta, 0.06 - 1e-6) == []


def test_double_flush_of_two_edges_apart(library):
    """The pentagon's edge 4 on the left and edge 1 on the right (not adjacent: no corner in the hinge).

    Their common opening is not exact in floating point (the two kinks are ~1e-16 rad apart): one placement.
    """
    part = library["pentagon"]
    phi = double_flush_opening(part, 4, 1)
    left, right = state_id(part, 4, Palm.LEFT), state_id(part, 1, Palm.RIGHT)
    for beta in (-0.9, -0.2, 0.3, 1.1):
        first, second = check_state(part, left, phi, beta), check_state(part, right, phi, beta)
        assert_one_placement(part, first, second)
        assert first.stable and {left, right} <= {pose.state for pose in stable_states(part, phi, beta)}
        result = release_from_state(part, right, phi, beta)
        assert result.outcome == "rest" and result.target == left and result.target_stable


def test_condition_2_at_a_double_flush_agrees_with_the_oracle():
    """At every double flush of random parts: both names get one condition, and it is the oracle's strict minimum."""
    rng = np.random.default_rng(8)
    seen = set()
    for part in random_parts(21, 4):
        for i in range(part.vertex_count):
            for j in range(part.vertex_count):
                phi = double_flush_opening(part, i, j)
                if not 0.3 < phi < 2.8:
                    continue
                left, right = state_id(part, i, Palm.LEFT), state_id(part, j, Palm.RIGHT)
                for beta in rng.uniform(-1.0, 1.0, 2) * (catch_limit(phi) - 0.05):
                    first, second = check_state(part, left, phi, beta), check_state(part, right, phi, beta)
                    assert_one_placement(part, first, second)
                    expected = oracle_fall(part, phi, beta, first.pose.theta)
                    if expected is None:
                        continue
                    assert first.stable == (expected.outcome == "rest"), (i, j, phi, beta)
                    seen.add(first.condition)
    assert seen == {Condition.STABLE, Condition.NOT_MINIMUM}


def test_bad_input_raises_clearly(library):
    part = library["example"]
    with pytest.raises(ValueError, match="phi"):
        stable_states(part, 0.0, 0.0)
    with pytest.raises(ValueError, match="phi"):
        fall(part, math.pi, 0.0, 0.0)
    with pytest.raises(KeyError, match="no hull edge"):
        rest_pose(part, StateId(0, 0.123, Palm.LEFT), 1.0, 0.0)
    with pytest.raises(IndexError):
        state_id(part, part.vertex_count, "left")
    with pytest.raises(ValueError, match="palm"):
        state_id(part, 0, "middle")


def test_cache_is_per_part_object_not_per_name():
    first = make_part([[0, 0], [0.06, 0], [0.06, 0.03], [0, 0.03]], name="same")
    second = make_part([[0, 0], [0.05, 0], [0.0, 0.03]], name="same")
    assert len(all_states(first)) == 8 and len(all_states(second)) == 6
    assert {p.state.edge_normal_angle for p in stable_states(second, 1.0, 0.1)} <= set(second.edge_normal_angles)


# ---------------------------------------------------------------------------------------------
# The paper's facts and the model's invariances.

def generic_stable_poses(part: Part, phi: float, beta: float, epsilon: float):
    return [p for p in stable_states(part, phi, beta) if kink_distance(part, p.state, phi, beta) > 1e-4
            and check_state(part, p.state, phi + epsilon, beta + epsilon).stable]


@pytest.mark.parametrize("seed", range(5))
def test_theta_follows_beta_one_for_one_and_phi_by_a_half(seed):
    rng = np.random.default_rng(300 + seed)
    part = random_convex_part(rng)
    phi, beta = random_configuration(rng, margin=0.2)
    epsilon = 1e-4
    poses = generic_stable_poses(part, phi, beta, epsilon)
    assert poses, "a caught part has a stable state"
    for pose in poses:
        tilted = rest_pose(part, pose.state, phi, beta + epsilon)
        opened = rest_pose(part, pose.state, phi + epsilon, beta)
        assert check_state(part, pose.state, phi, beta + epsilon).stable
        assert angle_difference(tilted.theta, pose.theta) / epsilon == pytest.approx(1.0, abs=1e-9)
        expected = 0.5 if pose.state.palm is Palm.LEFT else -0.5
        assert angle_difference(opened.theta, pose.theta) / epsilon == pytest.approx(expected, abs=1e-9)


def state_set(poses, palm_map=lambda p: p, normal_map=lambda a: a, theta_map=lambda t: t):
    return sorted((palm_map(p.state.palm).value, round(float(wrap_angle(normal_map(p.state.edge_normal_angle))), 7),
                   round(float(wrap_angle(theta_map(p.theta))), 7)) for p in poses)


def assert_same_states(first, second):
    assert len(first) == len(second)
    for a, b in zip(first, second):
        assert a[0] == b[0]
        assert abs(angle_difference(a[1], b[1])) < 1e-6 and abs(angle_difference(a[2], b[2])) < 1e-6


@pytest.mark.parametrize("seed", range(5))
def test_mirrored_part_has_mirrored_stable_states(seed):
    rng = np.random.default_rng(400 + seed)
    part = random_convex_part(rng)
    mirrored = part.transformed(mirror_x=True)
    for _ in range(5):
        phi, beta = random_configuration(rng)
        expected = state_set(stable_states(part, phi, beta, 0.05), palm_map=lambda p: p.other,
                             normal_map=lambda a: math.pi - a, theta_map=lambda t: -t)
        assert_same_states(expected, state_set(stable_states(mirrored, phi, -beta, 0.05)))


@pytest.mark.parametrize("seed", range(5))
def test_moving_or_rotating_the_polygon_only_relabels(seed):
    rng = np.random.default_rng(500 + seed)
    part = random_convex_part(rng)
    turn = float(rng.uniform(-3, 3))
    moved = part.transformed(rotation_angle=turn, offset=(0.3, -0.2))
    for _ in range(5):
        phi, beta = random_configuration(rng)
        poses, moved_poses = stable_states(part, phi, beta, 0.05), stable_states(moved, phi, beta, 0.05)
        expected = state_set(poses, normal_map=lambda a: a + turn, theta_map=lambda t: t - turn)
        assert_same_states(expected, state_set(moved_poses))
        for pose in moved_poses:
            original = next(p for p in poses if pose.state.matches(p.state.edge_normal_angle + turn, p.state.palm))
            assert np.allclose(pose.cg_world, original.cg_world, atol=1e-12)
            assert np.allclose([c.s for c in pose.contacts], [c.s for c in original.contacts], atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_scaling_part_and_palm_together_changes_no_angle(seed):
    rng = np.random.default_rng(600 + seed)
    part = random_convex_part(rng)
    scale = float(rng.uniform(0.2, 5.0))
    scaled = part.transformed(scale=scale)
    palm = 0.05
    for _ in range(5):
        phi, beta = random_configuration(rng)
        assert_same_states(state_set(stable_states(part, phi, beta, palm)),
                           state_set(stable_states(scaled, phi, beta, scale * palm)))
        state = all_states(part)[int(rng.integers(len(all_states(part))))]
        assert np.allclose(stable_beta_intervals(part, state, phi, palm),
                           stable_beta_intervals(scaled, state, phi, scale * palm), atol=1e-12)
        theta = float(rng.uniform(-3, 3))
        original, big = fall(part, phi, beta, theta), fall(scaled, phi, beta, theta)
        assert big.outcome == original.outcome
        assert big.target.matches(original.target.edge_normal_angle, original.target.palm)
        assert big.energy_margin == pytest.approx(scale * original.energy_margin, rel=1e-9)
        assert big.normalised_margin == pytest.approx(original.normalised_margin, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Stable beta intervals.

@pytest.mark.parametrize("seed", range(6))
def test_stable_beta_intervals_agree_with_a_beta_grid(seed):
    rng = np.random.default_rng(700 + seed)
    part = random_convex_part(rng)
    betas = np.linspace(-1.5, 1.5, 1201)
    step = betas[1] - betas[0]
    for state in all_states(part):
        phi = float(rng.uniform(0.3, 2.8))
        intervals = stable_beta_intervals(part, state, phi)
        inside = np.zeros(len(betas), dtype=bool)
        for low, high in intervals:
            assert -1.5 <= low < high <= 1.5
            inside |= (betas > low) & (betas < high)
        checked = np.array([check_state(part, state, phi, float(b)).stable for b in betas])
        boundary = np.zeros(len(betas), dtype=bool)
        for low, high in intervals:
            boundary |= (np.abs(betas - low) < step) | (np.abs(betas - high) < step)
        assert np.array_equal(inside[~boundary], checked[~boundary])


def test_stable_beta_intervals_ends_are_where_a_condition_switches(library):
    part = library["example"]
    for state in all_states(part):
        for phi in (0.5, 1.2, 2.5):
            for low, high in stable_beta_intervals(part, state, phi):
                for end, inward in ((low, 1.0), (high, -1.0)):
                    if abs(abs(end) - 1.5) < 1e-12:
                        continue
                    assert check_state(part, state, phi, end + inward * 1e-9).stable
                    assert not check_state(part, state, phi, end - inward * 1e-9).stable


def test_stable_beta_intervals_empty_off_the_palm(library):
    part = library["rectangle_2to1"]
    state = state_id(part, 0, Palm.RIGHT)
    assert stable_beta_intervals(part, state, 1.0)
    assert stable_beta_intervals(part, state, 1.0, palm_length=0.01) == []


# ---------------------------------------------------------------------------------------------
# Falls.

def _random_state_rows(part, seed: int, count: int, phi_range: tuple[float, float]):
    """The part's states, and ``count`` random (state index, phi, beta) rows."""
    rng = np.random.default_rng(seed)
    states = all_states(part)
    return states, rng.integers(0, len(states), count), rng.uniform(*phi_range, count), rng.uniform(-1.5, 1.5, count)


LIBRARY_PALM_LENGTH = 0.041   # shorter than some parts' edges, equal to none of their contact coordinates


def test_falls_agree_with_the_oracle_on_library_parts(library):
    """Random release points (drops, unsupported starts, falls) and releases from states, against the oracle."""
    rng = np.random.default_rng(11)
    seen = []
    for part in library.values():
        phi, beta, theta = rng.uniform(0.05, 3.09, 30), rng.uniform(-1.6, 1.6, 30), rng.uniform(-math.pi, math.pi, 30)
        for palm_length in (math.inf, LIBRARY_PALM_LENGTH):
            ties, outcomes = check_batch(part, falls(part, phi, beta, theta, palm_length), phi, beta, theta,
                                         palm_length)
            assert ties == 0
            seen += outcomes
        states, index, phi, beta = _random_state_rows(part, 12, 30, (0.05, 3.09))
        theta = [b + flush_orientation(states[i].edge_normal_angle, states[i].palm is Palm.LEFT, p)
                 for i, p, b in zip(index, phi, beta)]
        batch = releases_from_states(part, index, phi, beta, LIBRARY_PALM_LENGTH)
        ties, outcomes = check_batch(part, batch, phi, beta, theta, LIBRARY_PALM_LENGTH)
        assert ties <= 1    # a flush start on a boundary of condition 2
        seen += outcomes
    assert set(seen) == {"drop", "unsupported", "rest", "fall"}


def test_a_contact_at_the_palm_end_is_on_the_palm(library):
    """The L bracket's 4 cm leg flush on a 4 cm palm with its end at the hinge (every phi above pi/2, either
    palm): its far vertex lies exactly at the palm's end, on the palm (condition 3 is s <= palm_length), as the
    state's own closed-form check has it. Rounding used to put it past the end at random (the graph's build
    then split such boundaries without end); 1e-9 m shorter palms leave it past the end, unsupported."""
    part = library["l_bracket"]
    rng = np.random.default_rng(3)
    states = [state for state in all_states(part) if state.label in ("e4/left", "e4/right")]
    index = rng.integers(0, 2, 4000)
    phi = rng.uniform(0.5 * math.pi + 1e-6, math.pi - 0.1, index.size)
    beta = rng.uniform(-0.99, 0.99, index.size) * catch_limit(phi)
    rows = np.array([all_states(part).index(state) for state in states])[index]
    assert np.allclose([check_state(part, states[i], p, 0.0, 0.04).pose.max_palm_coordinate
                        for i, p in zip(index[:20], phi[:20])], 0.04, rtol=0.0, atol=1e-15)
    unsupported = BATCH_OUTCOMES.index("unsupported")
    assert not np.any(releases_from_states(part, rows, phi, beta, 0.04).outcome == unsupported)
    assert np.all(releases_from_states(part, rows, phi, beta, 0.04 - 1e-9).outcome == unsupported)


@pytest.mark.parametrize("seed", range(4))
def test_falls_from_near_kinks_and_maxima_agree_with_the_oracle(seed):
    """Starts on every flush kink, 1e-6 rad either side of it, and 1e-4 rad either side of every maximum of U.

    Closer to a maximum the direction is a tie the oracle does not judge (see fall_oracle); closer to a
    kink the implementation snaps onto it (within 1e-9 rad) and the oracle cannot tell.
    """
    rng = np.random.default_rng(900 + seed)
    part = random_convex_part(rng)
    for _ in range(2):
        phi, beta = random_configuration(rng)
        kinks = np.array([flush_orientation(s.edge_normal_angle, s.palm is Palm.LEFT, phi) for s in all_states(part)])
        peaks = np.array(maxima(part, phi, beta))
        theta = beta + np.concatenate([kinks, kinks - 1e-6, kinks + 1e-6, peaks - 1e-4, peaks + 1e-4])
        batch = falls(part, phi, beta, theta, 0.25)
        ties, outcomes = check_batch(part, batch, phi, beta, theta, 0.25)
        assert ties <= 1 and "rest" in outcomes and "fall" in outcomes
        sides = batch.direction[-2 * len(peaks):].reshape(2, -1)
        assert np.all(sides[0] == -1) and np.all(sides[1] == 1)     # either side of a maximum: away from it


def test_falls_at_a_double_flush_agree_with_the_oracle(library):
    """At phi = pi/2 every flush orientation of the rectangle is two (a corner in the hinge)."""
    part = library["rectangle_2to1"]
    rng = np.random.default_rng(13)
    beta, theta = rng.uniform(-0.7, 0.7, 20), rng.uniform(-math.pi, math.pi, 20)
    check_batch(part, falls(part, 0.5 * math.pi, beta, theta), 0.5 * math.pi, beta, theta, math.inf)


def test_fall_outcomes(library):
    part = library["rectangle_2to1"]
    phi = 1.2
    assert fall(part, phi, catch_limit(phi) + 1e-6, 0.0).outcome == "drop"
    pose = stable_states(part, phi, 0.1)[0]
    rest = fall(part, phi, 0.1, pose.theta)
    assert rest.outcome == "rest" and rest.target == pose.state and rest.target_stable and rest.direction == 0
    assert rest.energy_margin > 0.0
    assert abs(angle_difference(rest.target_theta, pose.theta)) < 1e-12
    assert fall(part, phi, 0.1, pose.theta, palm_length=pose.max_palm_coordinate - 1e-6).outcome == "unsupported"
    assert fall(part, phi, 0.1, pose.theta, palm_length=pose.max_palm_coordinate + 1e-6).outcome == "rest"


def test_release_just_outside_an_interval_falls_elsewhere(library):
    part = library["pentagon"]
    for state in all_states(part):
        for low, high in stable_beta_intervals(part, state, 1.3):
            for beta in (low - 0.002, high + 0.002):
                result = release_from_state(part, state, 1.3, beta)
                if abs(beta) < catch_limit(1.3):
                    assert result.outcome == "fall" and result.target != state
                else:
                    assert result.outcome == "drop"


def test_batch_rows_are_the_scalar_calls(library):
    """API: row p of falls / releases_from_states is fall / release_from_state at point p.

    The batch mixes drops, unsupported starts, rests and falls, and landscapes with merged kinks (at
    phi = pi/2 two flush orientations of the rectangle coincide: one kink fewer), so that rows take
    different paths through the batch.
    """
    part = library["rectangle_2to1"]
    rng = np.random.default_rng(5)
    phi = np.where(np.arange(40) % 2 == 0, 0.5 * math.pi, rng.uniform(0.3, 2.8, 40))
    beta = rng.uniform(-0.6, 0.6, 40)
    theta = rng.uniform(-math.pi, math.pi, 40)
    batch = falls(part, phi, beta, theta, 0.25)
    assert set(batch.outcome.tolist()) <= {0, 1, 2, 3} and (batch.outcome == 3).sum() > 10
    for k, row in enumerate(batch.results(part)):
        assert row == fall(part, phi[k], beta[k], theta[k], 0.25)
    states, index, phi, beta = _random_state_rows(library["pentagon"], 6, 60, (0.2, 2.9))
    releases = releases_from_states(library["pentagon"], index, phi, beta, 0.05).results(library["pentagon"])
    assert releases == [release_from_state(library["pentagon"], states[i], p, b, 0.05)
                        for i, p, b in zip(index, phi, beta)]
    assert {row.outcome for row in releases} >= {"fall", "drop"}


def many_edged_part(angles: NDArray, seed: int) -> Part:
    """The polygon of the points at ``angles`` on a circle of 2 cm, with its CG off-centre."""
    points = 0.02 * np.stack([np.cos(angles), np.sin(angles)], -1)
    offset = np.random.default_rng(seed).uniform(-0.002, 0.002, 2)
    return make_part(points, center_of_gravity=points.mean(axis=0) + offset, name="many")


def jittered_angles(count: int, jitter: float, seed: int) -> NDArray:
    """``count`` angles about a circle, each jittered by up to ``jitter`` steps."""
    return (np.arange(count) + jitter * np.random.default_rng(seed).uniform(-1.0, 1.0, count)) * (2.0 * math.pi / count)


def test_palm_kinks_are_each_palms_kinks_in_order():
    """Slice 0 is each palm's first flush kink at or after psi; the slice goes on in ascending psi."""
    part = many_edged_part(jittered_angles(24, 0.25, 3), 3)
    rng = np.random.default_rng(4)
    phi, psi = rng.uniform(0.1, 3.0, 50), rng.uniform(-math.pi, math.pi, 50)
    cand = palm_kinks(part, phi, psi, np.arange(-1, 3))
    states = all_states(part)
    for k in range(50):
        for palm in Palm:
            kinks = [flush_psi(states[c].edge_normal_angle, palm, phi[k]) for c in cand[k, palm]]
            assert all(states[c].palm is palm for c in cand[k, palm])
            ahead = np.mod(np.array(kinks) - psi[k], 2.0 * math.pi)
            assert ahead[1] == min(np.mod(flush_psi(part.edge_normal_angles, palm, phi[k]) - psi[k], 2.0 * math.pi))
            assert np.all(np.diff(np.unwrap(kinks)) > 0.0)


@pytest.mark.parametrize("angles", [jittered_angles(40, 0.0, 8), jittered_angles(40, 0.25, 8),
                                    np.r_[np.linspace(0.0, 1.2, 34), 2.0:6.0]])
def test_large_batch_rows_of_a_many_edged_part_are_the_scalar_calls(angles):
    """A large batch of a part with many edges finds the kinks about each start alone (windows ahead, either side,
    the whole turn for the rows left over); each row is the scalar call (one row: the whole turn at once).

    Nearly round, the part falls far (past many kinks); the regular one has every kink doubled at
    phi = pi/2 (merged kinks, which the windows leave to the whole turn); the one with most of its
    edges on a quarter of the circle has runs of kinks of one palm (slices about a start that do
    not hold the window); starts on kinks are rests or falls from a kink.
    """
    part = many_edged_part(angles, 8)
    rng = np.random.default_rng(9)
    count = 300
    phi = np.where(np.arange(count) % 3 == 0, 0.5 * math.pi, rng.uniform(0.2, 2.9, count))
    beta = rng.uniform(-0.9, 0.9, count) * catch_limit(phi)
    theta = rng.uniform(-math.pi, math.pi, count)
    on_kink = np.arange(count) % 4 == 1
    index = rng.integers(0, 2 * part.vertex_count, count)
    theta[on_kink] = [b + flush_psi(all_states(part)[i].edge_normal_angle, all_states(part)[i].palm, p)
                      for i, p, b in zip(index[on_kink], phi[on_kink], beta[on_kink])]
    batch = falls(part, phi, beta, theta, 0.1)
    assert {"rest", "fall"} <= {row.outcome for row in batch.results(part)}
    assert np.abs(batch.direction).sum() > 150
    for k, row in enumerate(batch.results(part)):
        assert row == fall(part, phi[k], beta[k], theta[k], 0.1), k
    ties, _ = check_batch(part, type(batch)(*(column[:40] for column in batch)), phi[:40], beta[:40], theta[:40], 0.1)
    assert ties <= 2


def test_kink_slopes_are_the_flush_slopes_at_beta(library):
    part = library["l_bracket"]
    states, index, phi, beta = _random_state_rows(part, 7, 50, (0.1, 3.0))
    left, right = kink_slopes(part, index, phi, beta)
    for k in range(50):
        state = states[index[k]]
        a_left, b_left, a_right, b_right = flush_slopes(part, state.edge_index, state.palm, phi[k])
        assert left[k] == pytest.approx(a_left * math.sin(beta[k]) + b_left * math.cos(beta[k]), abs=1e-15)
        assert right[k] == pytest.approx(a_right * math.sin(beta[k]) + b_right * math.cos(beta[k]), abs=1e-15)


def test_state_placements_are_the_rest_poses_placements(library):
    part = library["hex_nut"]
    states, index, phi, _ = _random_state_rows(part, 11, 40, (0.1, 3.0))
    placements = state_placements(part, index, phi)
    for k in range(40):
        expected = rest_pose(part, states[index[k]], phi[k], 0.3).placement
        assert tuple(field[k] for field in placements) == expected
