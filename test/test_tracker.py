"""Model tracker and replay: vectorised following equals step-by-step updates; falls and drops."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.tracker import ModelTracker, replay

PART = load_parts_library()["rectangle_2to1"]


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
