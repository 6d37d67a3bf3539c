"""The planner's shorter ways and memos give, bit for bit, what the plain computations they replace give.

A plan must not change with them (and must not depend on what was planned before): each test compares
one shortcut with the straightforward computation, written out here, on many inputs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm, palm_direction, palm_frames, palm_normal, world_up_in_cone
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import (_MU_STEP, Planner, PlannerSettings, PlanRequest, _balance_weights,
                                           _friction_grid, _segment_samples, _squeeze_lifts_contact, _times_at)

LIBRARY = load_parts_library()


def _reference_lifts(part, state, phi, beta, opening, mu):
    """:func:`_squeeze_lifts_contact` as first written: two flush placements, stacked palm vectors."""
    phi, beta = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(beta, dtype=float))
    placement = mechanics.flush_placements(part, state, phi)
    rates = mechanics.flush_sliding_rates(part, state, phi)
    half = 0.5 * phi
    sign_along = -1.0 if state.palm is Palm.LEFT else 1.0
    along = [np.stack([sign_along * np.sin(half), np.cos(half)], -1),
             np.stack([-sign_along * np.sin(half), np.cos(half)], -1)]
    normal = [np.stack([-sign_along * np.cos(half), np.sin(half)], -1),
              np.stack([sign_along * np.cos(half), np.sin(half)], -1)]
    cg = placement.s_cg[..., None] * along[0] + placement.height[..., None] * normal[0]
    columns = []
    for s_contact, palm, rate in ((placement.s_first, 0, rates[0]), (placement.s_second, 0, rates[0]),
                                  (placement.s_other, 1, rates[1])):
        sliding = np.where(np.abs(rate) > 1e-12, np.sign(rate) * (1.0 if opening else -1.0), 0.0)
        friction = np.asarray(mu, dtype=float) * sliding
        force = (normal[palm][..., 0] - friction * along[palm][..., 0],
                 normal[palm][..., 1] - friction * along[palm][..., 1])
        lever = s_contact[..., None] * along[palm] - cg
        torque = (lever[..., 0] * force[1] - lever[..., 1] * force[0]) / part.radius
        columns.append((*force, torque))
    up = world_up_in_cone(beta)
    (ax, ay, at), (bx, by, bt), (cx, cy, ct) = columns
    determinant = ax * (by * ct - bt * cy) + bx * (cy * at - ct * ay) + cx * (ay * bt - at * by)
    with np.errstate(divide="ignore", invalid="ignore"):
        weights = ((up[..., 0] * (by * ct - bt * cy) + up[..., 1] * (bt * cx - bx * ct)) / determinant,
                   (up[..., 0] * (cy * at - ct * ay) + up[..., 1] * (ct * ax - cx * at)) / determinant,
                   (up[..., 0] * (ay * bt - at * by) + up[..., 1] * (at * bx - ax * bt)) / determinant)
    return determinant, ~(np.abs(determinant) > 1e-12) | (weights[0] < 0.0) | (weights[1] < 0.0) | (weights[2] < 0.0)


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_squeeze_check_is_the_first_formulation_bit_for_bit(name: str) -> None:
    """Every state, both directions, many (phi, beta) against the friction grid: the same lifts, some of each."""
    part = LIBRARY[name]
    rng = np.random.default_rng(len(name))
    phi, beta = rng.uniform(0.3, 2.8, (300, 1)), rng.uniform(-1.2, 1.2, (300, 1))
    mus = _friction_grid(0.275)
    lifted = 0
    for state in mechanics.all_states(part):
        for opening in (False, True):
            lifts = _squeeze_lifts_contact(part, state, phi, beta, opening, mus)
            assert np.array_equal(lifts, _reference_lifts(part, state, phi, beta, opening, mus)[1])
            lifted += int(lifts.sum())
    assert 0 < lifted < 300 * len(mus) * 2 * len(mechanics.all_states(part))


def test_balance_weights_reuse_their_minors_bit_for_bit() -> None:
    """Cramer's rule with each minor computed once: the first formulation's determinant and weights."""
    rng = np.random.default_rng(5)
    a, b, c = (tuple(rng.normal(size=(50, 4)) for _ in range(3)) for _ in range(3))
    up_x, up_y = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    determinant, weights = _balance_weights(a, b, c, up_x, up_y)
    (ax, ay, at), (bx, by, bt), (cx, cy, ct) = a, b, c
    assert np.array_equal(determinant, ax * (by * ct - bt * cy) + bx * (cy * at - ct * ay) + cx * (ay * bt - at * by))
    assert np.array_equal(weights[2], (up_x * (ay * bt - at * by) + up_y * (at * bx - ax * bt)) / determinant)


def test_palm_frames_are_palm_direction_and_normal() -> None:
    """Both palms' components from one sine and cosine: the stacked vectors' components, bit for bit."""
    phi = np.linspace(0.01, 3.1, 97)
    frames = palm_frames(phi)
    for palm in Palm:
        half = 0.5 * phi
        sign = -1.0 if palm is Palm.LEFT else 1.0
        assert np.array_equal(np.stack(frames[palm][0], -1), np.stack([sign * np.sin(half), np.cos(half)], -1))
        assert np.array_equal(np.stack(frames[palm][1], -1), np.stack([-sign * np.cos(half), np.sin(half)], -1))
        assert np.array_equal(palm_direction(phi, palm), np.stack(frames[palm][0], -1))
        assert np.array_equal(palm_normal(phi, palm), np.stack(frames[palm][1], -1))


def test_flush_placements_and_rates_are_both_functions() -> None:
    """One flush placement for both: :func:`flush_placements` and :func:`flush_sliding_rates` bit for bit."""
    part = LIBRARY["hex_nut"]
    phi = np.linspace(0.2, 2.9, 61)[:, None]
    for state in mechanics.all_states(part):
        placement, rates = mechanics.flush_placements_and_rates(part, state, phi)
        alone = mechanics.flush_placements(part, state, phi)
        for field in alone._fields:
            assert np.array_equal(getattr(placement, field), getattr(alone, field))
        for got, expected in zip(rates, mechanics.flush_sliding_rates(part, state, phi)):
            assert np.array_equal(got, expected)


def test_friction_grid_is_memoised_by_the_exact_float() -> None:
    """The memo gives the grid computed afresh, read-only; 0.0 and -0.0 keep their own grids."""
    for mu in (0.01, 0.05, 0.1, 0.25 * 1.1, 0.3, 1.0, 0.0, -0.0):
        fresh = np.unique(np.round(np.append(np.arange(_MU_STEP, mu, _MU_STEP), mu), 9))
        grid = _friction_grid(mu)
        assert grid.tobytes() == fresh.tobytes() and not grid.flags.writeable
        assert _friction_grid(mu) is grid
    assert math.copysign(1.0, _friction_grid(-0.0)[0]) == -1.0 and math.copysign(1.0, _friction_grid(0.0)[0]) == 1.0


def test_one_segment_samples_are_those_of_the_batch() -> None:
    """One segment or a few, sampled the short way, give their samples among many segments bit for bit."""
    rng = np.random.default_rng(11)
    starts = [tuple(p) for p in rng.uniform(0.0, 2.0, (30, 2))]
    ends = [tuple(q) for q in rng.uniform(0.0, 2.0, (30, 2))]
    ends[0] = starts[0]
    ends[1] = (starts[1][0] + 0.001, starts[1][1])
    for step in (0.002, 0.004, 0.01):
        for with_ends in (True, False):
            samples, counts = _segment_samples(starts, ends, step, with_ends)
            pieces = np.split(samples, np.cumsum(counts)[:-1])
            for p, q, piece, count in zip(starts, ends, pieces, counts.tolist()):
                alone, alone_count = _segment_samples([p], [q], step, with_ends)
                assert alone_count.tolist() == [count] and np.array_equal(alone, piece)
            for first in range(0, 24, 4):      # a few segments (sampled one by one) as in the batch
                for k in (2, 3, 4):
                    few, few_counts = _segment_samples(starts[first:first + k], ends[first:first + k], step, with_ends)
                    assert few_counts.tolist() == counts[first:first + k].tolist()
                    assert np.array_equal(few, np.concatenate(pieces[first:first + k]))


def test_step_times_are_those_of_one_search_per_step() -> None:
    """All steps' distances at once: each step ends where a search from the previous step's end finds it."""
    planner = Planner(LIBRARY["example"], PlannerSettings())
    states = mechanics.all_states(planner.part)
    checked = 0
    for start, goal in ((states[0], states[1]), (states[0], states[6]), (states[2], states[5])):
        plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=0.25))
        trajectory, after, expected = plan.trajectory, 0.0, []
        for step in plan.steps:
            first = int(np.searchsorted(trajectory.times, after - 1e-12))
            distance = np.linalg.norm(trajectory.positions[first:] - np.asarray(step.configuration), axis=1)
            candidates = np.flatnonzero(distance < 1e-9)
            after = float(trajectory.times[first + candidates[0]]) if candidates.size else trajectory.duration
            expected.append(after)
        assert _times_at(trajectory, [s.configuration for s in plan.steps]) == expected
        assert [s.end_time for s in plan.steps] == expected
        checked += len(expected)
    assert checked >= 6


@pytest.mark.parametrize("name", ["example", "pentagon", "l_bracket"])
def test_shadow_bounds_are_elementwise_so_evaluations_can_be_merged(name: str) -> None:
    """A shadow's bounds at many points are those at each few alone (stable_path merges two evaluations)."""
    planner = Planner(LIBRARY[name], PlannerSettings())
    rng = np.random.default_rng(2)
    phi, beta = rng.uniform(0.3, 2.8, 200), rng.uniform(-1.3, 1.3, 200)
    for shadow in planner.graph.shadows.values():
        together = shadow.clearances(phi, beta)
        assert together[0].tobytes() == shadow.tilt_clearance(phi, beta).tobytes()
        assert together[1].tobytes() == shadow.interior_tilt_clearance(phi, beta).tobytes()
        for k, count in ((1, 16), (3, 200), (64, 200)):
            alone = [shadow.clearances(phi[i:i + k], beta[i:i + k]) for i in range(0, count, k)]
            for which in (0, 1):
                assert np.concatenate([a[which] for a in alone]).tobytes() == together[which][:count].tobytes()


def test_unverified_crossings_are_memoised_per_crossing_list() -> None:
    """The memoised set of unverified crossings names the steps a fresh set names, for each friction bound."""
    planner = Planner(LIBRARY["pentagon"], PlannerSettings())
    states = mechanics.all_states(planner.part)
    named = 0
    for mu in (0.1, 0.25, 0.25):
        for goal in states[1:6]:
            plan = planner.plan(PlanRequest(start=states[0], goal=goal, mu_max=mu))
            fresh = {(c.source, c.target, c.overshoot) for c in planner.crossings(mu) if c.score <= -5.0}
            expected = tuple(s for s in plan.steps if s.is_transition
                             and (s.from_state, s.to_state, s.configuration) in fresh)
            assert planner.unverified_transitions(plan) == expected
            named += len(expected)
    assert named > 0 and planner._unverified.keys() == {0.1, 0.25}
