"""Shadows of the equivalence regions: exact boundaries, membership, closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm, flush_psi
from cone_manipulator.core.mechanics import Condition, check_state
from cone_manipulator.core.part import load_parts_library, make_part
from cone_manipulator.core.regions import (BETA_DOMAIN, PHI_DOMAIN, BoundaryCurve, BoundaryKind, PhiBoundary, Side,
                                           compute_shadow, compute_shadows, compute_shadows_in_boxes,
                                           palm_limit_openings, slope_bounds, solve_brackets, states_at,
                                           states_palm_limit_openings, support_switch_openings)
from conftest import conformance_parts

PALM_LENGTH = 0.25
#: A boundary is exact when the condition changes within this on either side of it (rad).
EXACT = 1e-9
LIBRARY = load_parts_library()

#: What check_state reports just outside a boundary of each kind.
OUTSIDE = {BoundaryKind.CATCH: Condition.NOT_CAUGHT, BoundaryKind.LEFT_SLOPE: Condition.NOT_MINIMUM,
           BoundaryKind.RIGHT_SLOPE: Condition.NOT_MINIMUM, BoundaryKind.PALM_LIMIT: Condition.OFF_PALM}


@pytest.fixture(scope="module", params=sorted(LIBRARY))
def library_shadows(request):
    part = LIBRARY[request.param]
    return part, compute_shadows(part, PALM_LENGTH)


def _interior_points(start: float, end: float, count: int = 3) -> np.ndarray:
    return start + (end - start) * np.linspace(0.2, 0.8, count)


def test_every_curve_is_exact_to_1e9(library_shadows):
    """Just inside a lower/upper curve the state is stable, just outside its condition fails."""
    part, shadows = library_shadows
    checked = 0
    for state, shadow in shadows.items():
        for curve in shadow.curves:
            outward = -1.0 if curve.side is Side.LOWER else 1.0
            for phi in _interior_points(curve.phi_start, curve.phi_end):
                beta = float(curve.beta(np.array([phi]))[0])
                inside = check_state(part, state, phi, beta - outward * EXACT, PALM_LENGTH)
                outside = check_state(part, state, phi, beta + outward * EXACT, PALM_LENGTH)
                assert inside.stable, (curve, phi, beta, inside.condition)
                if curve.kind is not BoundaryKind.DEVICE_LIMIT:
                    assert outside.condition is OUTSIDE[curve.kind], (curve, phi, beta, outside.condition)
                checked += 1
    assert checked > 20


def test_every_vertical_boundary_is_exact_to_1e9(library_shadows):
    """Across a vertical boundary (constant phi) the state stops being stable within 1e-9 rad."""
    part, shadows = library_shadows
    checked = 0
    for state, shadow in shadows.items():
        for boundary in shadow.phi_boundaries:
            if boundary.kind is BoundaryKind.DEVICE_LIMIT:
                continue
            outward = 1.0 if boundary.side is Side.PHI_HIGH else -1.0
            for beta in _interior_points(boundary.beta_start, boundary.beta_end):
                inside = check_state(part, state, boundary.phi - outward * EXACT, beta, PALM_LENGTH)
                outside = check_state(part, state, boundary.phi + outward * EXACT, beta, PALM_LENGTH)
                assert inside.stable, (boundary, beta, inside.condition)
                assert outside.condition is OUTSIDE[boundary.kind], (boundary, beta, outside.condition)
                checked += 1
    assert checked > 0


def test_pieces_close_exactly_where_lower_meets_upper(library_shadows):
    """Where a piece ends without a vertical boundary, its two bounds meet (to 1e-9)."""
    _, shadows = library_shadows
    for shadow in shadows.values():
        vertical = {round(b.phi, 12) for b in shadow.phi_boundaries}
        for piece in shadow.pieces:
            for phi in (piece.phi_start, piece.phi_end):
                lower, upper = piece.bounds(np.array([phi]))
                touching = [p for p in shadow.pieces if p is not piece and (abs(p.phi_start - phi) < 1e-12
                                                                            or abs(p.phi_end - phi) < 1e-12)]
                if round(phi, 12) not in vertical and not touching and phi not in PHI_DOMAIN:
                    assert upper[0] - lower[0] < 1e-9, (shadow, phi, lower, upper)


def test_membership_agrees_with_check_state(library_shadows):
    """Random (phi, beta) away from the boundary: contains() is check_state's verdict."""
    part, shadows = library_shadows
    rng = np.random.default_rng(7)
    phi = rng.uniform(0.05, math.pi - 0.05, 300)
    beta = rng.uniform(-1.5, 1.5, 300)
    for state, shadow in shadows.items():
        inside = shadow.contains(phi, beta)
        distance = shadow.distance_to_boundary(phi, beta)
        for k in np.flatnonzero(distance > 1e-6):
            assert bool(inside[k]) == check_state(part, state, phi[k], beta[k], PALM_LENGTH).stable


def test_shadows_are_open_sets(library_shadows):
    """A shadow holds its interior but not its boundary: exactly on a bound beta, contains() is False.

    The bounds are where a condition becomes an equality, and the conditions are strict (the doc's < and >).
    """
    part, shadows = library_shadows
    checked = 0
    for shadow in shadows.values():
        for piece in shadow.pieces:
            phi = _interior_points(piece.phi_start, piece.phi_end)
            lower, upper = shadow.beta_bounds(phi)
            assert shadow.contains(phi, 0.5 * (lower + upper)).all()
            assert not shadow.contains(phi, lower).any() and not shadow.contains(phi, upper).any()
            assert (shadow.interior_tilt_clearance(phi, lower) == -np.inf).all()
            checked += 1
    assert checked


def test_beta_bounds_agree_with_stable_beta_intervals(library_shadows):
    """At fixed phi the shadow's beta interval is mechanics' closed-form stable interval."""
    part, shadows = library_shadows
    phis = np.random.default_rng(3).uniform(0.02, math.pi - 0.02, 60)
    for state, shadow in shadows.items():
        lower, upper = shadow.beta_bounds(phis)
        for k, phi in enumerate(phis):
            intervals = mechanics.stable_beta_intervals(part, state, phi, PALM_LENGTH, BETA_DOMAIN)
            if not intervals:
                assert np.isnan(lower[k]), (state, phi)
                continue
            assert len(intervals) == 1
            assert intervals[0][0] == pytest.approx(lower[k], abs=1e-9)
            assert intervals[0][1] == pytest.approx(upper[k], abs=1e-9)


def _piecewise_bounds(shadow, phi):
    """The definition beta_bounds follows: the first piece containing phi gives the bounds (ShadowPiece.bounds)."""
    lower, upper = np.full(phi.shape, np.nan), np.full(phi.shape, np.nan)
    for piece in shadow.pieces:
        inside = (phi >= piece.phi_start) & (phi <= piece.phi_end) & np.isnan(lower)
        lower[inside], upper[inside] = piece.bounds(phi[inside])
    return lower, upper


def _random_parts():
    rng = np.random.default_rng(5)
    parts = []
    for n in (5, 7, 9):
        angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
        points = np.stack([np.cos(angles), np.sin(angles)], -1) * rng.uniform(0.015, 0.025, (n, 1))
        parts.append(make_part(points, center_of_gravity=points.mean(0) + rng.uniform(-0.002, 0.002, 2),
                               name=f"random_{n}"))
    return parts


@pytest.mark.parametrize("part", list(LIBRARY.values()) + _random_parts(), ids=lambda p: p.name)
def test_region_queries_follow_the_pieces_on_dense_points(part):
    """beta_bounds, contains and interior_tilt_clearance match the pieces' own bounds exactly (1e-12).

    Random points plus every piece end, curve end, span end and vertical boundary (the ties), for
    the domain shadows with and without palm limit and for device-limited ones.
    """
    rng = np.random.default_rng(13)
    box = ((0.4, math.pi - 0.3), (-1.2, 1.0))
    for palm_length, ranges in ((PALM_LENGTH, ()), (math.inf, ()), (PALM_LENGTH, box)):
        for shadow in compute_shadows(part, palm_length, *ranges).values():
            ends = [x for c in shadow.curves for x in (c.phi_start, c.phi_end, *c.span)]
            ends += [x for p in shadow.pieces for x in (p.phi_start, p.phi_end)]
            vertical = [(b.phi, beta) for b in shadow.phi_boundaries for beta in (b.beta_start, b.beta_end,
                                                                                    0.5 * (b.beta_start + b.beta_end))]
            phi = np.concatenate([rng.uniform(0.0, math.pi, 3000), ends, np.nextafter(ends, 0.0),
                                  np.nextafter(ends, 4.0), [v[0] for v in vertical], [math.nan]])
            beta = np.concatenate([rng.uniform(-1.6, 1.6, len(phi) - len(vertical) - 1),
                                   [v[1] for v in vertical], [0.0]])
            expected = _piecewise_bounds(shadow, phi)
            got = shadow.beta_bounds(phi)
            for want, have in zip(expected, got):
                assert np.array_equal(np.isnan(want), np.isnan(have)), shadow
                assert np.allclose(want, have, rtol=0.0, atol=1e-12, equal_nan=True), shadow
            lower, upper = expected
            with np.errstate(invalid="ignore"):
                inside = (beta > lower) & (beta < upper)
            for b in shadow.phi_boundaries:
                inside &= ~((phi == b.phi) & (beta >= b.beta_start) & (beta <= b.beta_end))
            assert np.array_equal(shadow.contains(phi, beta), inside), shadow
            clearance = shadow.interior_tilt_clearance(phi, beta)
            assert np.array_equal(clearance[inside], np.minimum(beta - lower, upper - beta)[inside])
            assert np.all(clearance[~inside] == -np.inf)
            assert np.shape(shadow.beta_bounds(1.0)[0]) == ()
            assert shadow.beta_bounds(phi[:6].reshape(2, 3))[0].shape == (2, 3)


def test_clearance_is_signed_distance(library_shadows):
    part, shadows = library_shadows
    shadow = next(s for s in shadows.values() if not s.is_empty)
    piece = shadow.pieces[0]
    phi = 0.5 * (piece.phi_start + piece.phi_end)
    lower, upper = piece.bounds(np.array([phi]))
    middle = 0.5 * (lower[0] + upper[0])
    assert shadow.clearance(phi, middle) > 0.0
    assert shadow.clearance(phi, upper[0] + 0.05) < 0.0
    assert shadow.clearance(phi, middle) <= 0.5 * (upper[0] - lower[0]) + 1e-6
    assert float(shadow.tilt_clearance(phi, middle)) == pytest.approx(0.5 * (upper[0] - lower[0]))
    assert abs(float(shadow.distance_to_boundary(phi, upper[0]))) < 1e-6


def test_device_limited_shadows_are_inside_the_limits_and_the_domain_shadows():
    part = LIBRARY["example"]
    box = ((0.5, math.pi - 0.2), (-1.0, 1.0))
    limited = compute_shadows(part, PALM_LENGTH, *box)
    domain = compute_shadows(part, PALM_LENGTH)
    rng = np.random.default_rng(11)
    phi, beta = rng.uniform(0.0, math.pi, 2000), rng.uniform(-1.6, 1.6, 2000)
    for state in limited:
        inside = limited[state].contains(phi, beta)
        assert np.all(domain[state].contains(phi[inside], beta[inside]))
        assert np.all((phi[inside] >= 0.5) & (phi[inside] <= math.pi - 0.2))
        assert np.all(np.abs(beta[inside]) <= 1.0)
        in_box = (phi > 0.5) & (phi < math.pi - 0.2) & (np.abs(beta) < 1.0)
        assert np.array_equal(inside, domain[state].contains(phi, beta) & in_box & ~np.isclose(phi, 0.5))
    kinds = {b.kind for s in limited.values() for b in s.boundaries}
    assert BoundaryKind.DEVICE_LIMIT in kinds


@pytest.mark.parametrize("name", ["example", "l_bracket"])
def test_shadows_in_several_boxes_are_each_box_alone(name):
    """One pass over several boxes gives every box's shadows as computing it alone does."""
    part = LIBRARY[name]
    boxes = [(PHI_DOMAIN, BETA_DOMAIN), ((0.5, math.pi - 0.2), (-1.0, 1.0)), ((0.3, 2.0), (-0.4, 0.7))]

    def outline(shadow):
        """(the discrete structure, its numbers: the pieces' and curves' ends, the vertical boundaries)."""
        curves = [(c.kind, c.side, c.other_vertex) for c in shadow.curves]
        vertical = [(b.kind, b.side) for b in shadow.phi_boundaries]
        numbers = ([x for p in shadow.pieces for x in (p.phi_start, p.phi_end)]
                   + [x for c in shadow.curves for x in (c.phi_start, c.phi_end, c.level)]
                   + [x for b in shadow.phi_boundaries for x in (b.phi, b.beta_start, b.beta_end)])
        return (len(shadow.pieces), curves, vertical, shadow.phi_range, shadow.beta_range), numbers

    together = compute_shadows_in_boxes(part, PALM_LENGTH, boxes)
    assert len(together) == len(boxes)
    for box, shadows in zip(boxes, together):
        alone = compute_shadows(part, PALM_LENGTH, *box)
        assert list(shadows) == list(alone)
        for state in alone:
            (structure, numbers), (expected_structure, expected) = outline(shadows[state]), outline(alone[state])
            assert structure == expected_structure
            assert numbers == pytest.approx(expected, abs=1e-12)
    assert any(c.kind is BoundaryKind.DEVICE_LIMIT for s in together[2].values() for c in s.curves)


def test_support_switch_openings_change_the_other_contact():
    part = LIBRARY["pentagon"]
    for state in mechanics.all_states(part):
        for phi in support_switch_openings(part, state):
            vertices = []
            for side in (-1e-7, 1e-7):
                psi = flush_psi(state.edge_normal_angle, state.palm, phi + side)
                left, right = mechanics.support_vertices(part, phi + side, psi)
                vertices.append(int(right if state.palm is Palm.LEFT else left))
            assert vertices[0] != vertices[1], (state, phi)


def test_support_switch_openings_are_cached_read_only_per_part_object():
    part = LIBRARY["pentagon"]
    twin = make_part(part.outline, center_of_gravity=part.center_of_gravity, name=part.name)
    for state in mechanics.all_states(part):
        openings = support_switch_openings(part, state)
        assert support_switch_openings(part, state) is openings
        assert not openings.flags.writeable
        assert np.array_equal(openings, support_switch_openings(twin, mechanics.all_states(twin)[
            mechanics.state_index(part, state)]))


def test_palm_limit_openings_of_several_states_are_each_state_alone():
    part = LIBRARY["l_bracket"]
    states = mechanics.all_states(part)
    together = states_palm_limit_openings(part, states[::-1], PALM_LENGTH)
    for state, openings in zip(states[::-1], together):
        alone = palm_limit_openings(part, state, PALM_LENGTH)
        assert np.array_equal(openings, alone)
    assert sum(len(openings) for openings in together) > 0


def test_palm_limit_openings_are_where_a_contact_reaches_the_palm_end():
    part = LIBRARY["rectangle_2to1"]
    for state in mechanics.all_states(part):
        openings = palm_limit_openings(part, state, PALM_LENGTH)
        assert len(openings) >= 1
        for phi in openings:
            longest = [mechanics.rest_pose(part, state, phi + side, 0.0).max_palm_coordinate for side in (-1e-9, 1e-9)]
            assert min(longest) <= PALM_LENGTH + 1e-9 and max(longest) >= PALM_LENGTH - 1e-9, (state, phi, longest)
    assert palm_limit_openings(part, mechanics.all_states(part)[0], math.inf).size == 0


@pytest.mark.parametrize("palm_length", [0.005, 0.02, 0.03])
def test_a_palm_shorter_than_a_flush_edge_leaves_no_shadow_where_the_edge_overhangs(palm_length):
    """With a vertex in the hinge the other contact's depth is 0 or -1e-18: the latter once kept every shadow whose
    flush edge runs from the hinge past the palm's end (condition 3 failing everywhere) as it was."""
    phi, beta = np.meshgrid(np.linspace(0.52, 2.9, 60), np.linspace(-1.3, 1.3, 61))
    for name in ("example", "pentagon", "rectangle_2to1", "right_triangle", "l_bracket"):
        part = LIBRARY[name]
        shadows = compute_shadows(part, palm_length)
        for state, shadow in shadows.items():
            stable = mechanics.stable_along(part, state, phi, beta, palm_length)
            assert np.array_equal(shadow.contains(phi, beta), stable), (name, state.label)


def test_infinite_palm_shadow_reaches_the_narrow_end_of_the_domain():
    part = LIBRARY["example"]
    shadows = compute_shadows(part)
    assert any(s.phi_extent[0] == PHI_DOMAIN[0] for s in shadows.values() if not s.is_empty)
    assert not any(b.kind is BoundaryKind.PALM_LIMIT for s in shadows.values() for b in s.boundaries)


def test_matches_the_conformance_vectors_stable_intervals():
    """The independent implementation's stable beta intervals at fixed phi (interval ends to 1e-5)."""
    checked = 0
    for entry in conformance_parts():
        part = make_part(entry["polygon"], name=entry["name"])
        shadows = compute_shadows(part, entry["palm_length"], beta_range=(-1.5, 1.5))
        for boundary in entry["tilt_boundaries"]:
            state = mechanics.state_id(part, part.edge_index(boundary["edge_normal_angle"]), boundary["palm"])
            lower, upper = shadows[state].beta_bounds(np.array([boundary["phi"]]))
            (expected,) = boundary["stable_beta_intervals"]
            assert lower[0] == pytest.approx(expected["beta_min"], abs=1e-5)
            assert upper[0] == pytest.approx(expected["beta_max"], abs=1e-5)
            checked += 1
    assert checked == 24


def test_states_at_lists_the_stable_states():
    part = LIBRARY["example"]
    shadows = compute_shadows(part, PALM_LENGTH)
    expected = {pose.state for pose in mechanics.stable_states(part, 1.1, 0.2, PALM_LENGTH)}
    assert set(states_at(shadows, 1.1, 0.2)) == expected


def test_slope_bounds_are_where_the_slopes_vanish():
    a_left, b_left, a_right, b_right = np.array([0.3, -0.2]), np.array([0.1, 0.4]), np.array([-0.5, 0.2]), \
        np.array([0.2, 0.3])
    left_lower, left_upper, right_lower, right_upper = slope_bounds((a_left, b_left, a_right, b_right))
    # a_left > 0: the left slope is negative below atan(-b/a); a_left < 0: above it.
    assert left_upper[0] == pytest.approx(math.atan(-0.1 / 0.3)) and left_lower[0] == -0.5 * math.pi
    assert left_lower[1] == pytest.approx(math.atan(0.4 / 0.2)) and left_upper[1] == 0.5 * math.pi
    assert right_upper[0] == pytest.approx(math.atan(0.2 / 0.5)) and right_lower[1] == pytest.approx(math.atan(-1.5))


def test_solve_brackets_finds_roots_and_jumps():
    roots = solve_brackets(lambda x, k: np.where(k == 0, np.cos(x) - x, np.where(x < 0.3, -1.0, 2.0)),
                           [0.0, 0.0], [1.0, 1.0])
    assert roots[0] == pytest.approx(0.7390851332151607, abs=1e-12)
    assert roots[1] == pytest.approx(0.3, abs=1e-12)


def test_invalid_ranges_are_rejected():
    part = LIBRARY["example"]
    state = mechanics.all_states(part)[0]
    with pytest.raises(ValueError, match="phi_range"):
        compute_shadow(part, state, phi_range=(0.0, 1.0))
    with pytest.raises(ValueError, match="beta_range"):
        compute_shadow(part, state, beta_range=(1.0, -1.0))
    with pytest.raises(ValueError, match="palm_length"):
        compute_shadow(part, state, palm_length=0.0)


def test_boundaries_are_typed():
    part = LIBRARY["example"]
    shadow = compute_shadow(part, mechanics.all_states(part)[0], PALM_LENGTH)
    assert all(isinstance(b, (BoundaryCurve, PhiBoundary)) for b in shadow.boundaries)
    assert {c.side for c in shadow.curves} == {Side.LOWER, Side.UPPER}


def test_connected_parts_of_a_shadow(library_shadows):
    """Each piece's interior points lie in one connected part, whose extent is a run of pieces; a shadow of one
    part gives its whole extent. The l bracket's e3/left, e1/right and e3/right are two parts each (at phi = pi/2
    the support switches and the beta intervals there are disjoint)."""
    part, shadows = library_shadows
    disconnected = set()
    for state, shadow in shadows.items():
        extents = set()
        for piece in shadow.pieces:
            phi = 0.5 * (piece.phi_start + piece.phi_end)
            low, high = piece.bounds(phi)
            extent = shadow.connected_extent(phi, 0.5 * (low + high))
            assert extent is not None and extent[0] <= piece.phi_start and piece.phi_end <= extent[1]
            assert shadow.connected_extent(phi, high + 1e-3) is None
            extents.add(extent)
        assert shadow.is_connected == (len(extents) <= 1)
        if shadow.is_connected and shadow.pieces:
            assert extents == {(shadow.pieces[0].phi_start, shadow.pieces[-1].phi_end)}
        else:
            disconnected.add(state.label)
    assert disconnected == ({"e3/left", "e1/right", "e3/right"} if part.name == "l_bracket" else set())
