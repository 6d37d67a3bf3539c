"""Transition arcs, device limits, the transition graph, and the figures command."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cone_manipulator import figures
from cone_manipulator.core import graph as graph_module
from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import flush_psi
from cone_manipulator.core.graph import (HINGE_CROSSING_REASON, ArcOutcome, DeviceLimits, Motion,
                                         build_transition_graph, corner_arcs, falls_cross_hinge,
                                         transition_arcs)
from cone_manipulator.core.mechanics import Condition, check_state
from cone_manipulator.core.part import load_parts_library, make_part
from cone_manipulator.core.regions import BoundaryKind, compute_shadow
from conftest import conformance_parts

REPO = Path(__file__).resolve().parents[1]
LIBRARY = load_parts_library()


@pytest.fixture(scope="module")
def example_graph():
    return build_transition_graph(LIBRARY["example"])


def _interior(arc, fractions=(0.25, 0.5, 0.75)):
    low, high = arc.interval
    return [low + f * (high - low) for f in fractions]


# ----------------------------------------------------------------------------------------------
# Motion and limits.

def test_motion_values_match_the_message_constants():
    text = (REPO / "msg_defs" / "msg" / "TransitionArc.msg").read_text()
    constants = dict(re.findall(r"^uint8 (\w+)=(\d+)$", text, re.M))
    assert {m.name: m.value for m in Motion} == {name: int(value) for name, value in constants.items()}
    assert Motion.TILT_UP.mirrored is Motion.TILT_DOWN and Motion.OPEN.mirrored is Motion.OPEN


def test_default_limits():
    limits = DeviceLimits()
    assert limits.phi_min == 0.5 and limits.phi_max == pytest.approx(math.pi - 0.2)
    assert (limits.beta_min, limits.beta_max) == (-1.5, 1.5)
    assert limits.palm_length == 0.25 and limits.forbid_hinge_crossing is True
    assert DeviceLimits.from_mapping(limits.to_mapping()) == limits
    assert "hinge crossing forbidden" in limits.describe()


def test_limits_from_a_mapping():
    limits = DeviceLimits.from_mapping({"phi_min": 0.6, "phi_max": "2.5", "palm_length": 0.3,
                                        "forbid_hinge_crossing": False})
    assert (limits.phi_min, limits.phi_max, limits.palm_length) == (0.6, 2.5, 0.3)
    assert limits.forbid_hinge_crossing is False and limits.beta_max == 1.5
    assert DeviceLimits.from_mapping({"palm_length": math.inf}).palm_length == math.inf


@pytest.mark.parametrize("values, message", [
    ({"phi_min": 1.0, "phi_max": 0.9}, "phi_min < phi_max"),
    ({"phi_max": 3.2}, "< pi"),
    ({"phi_min": 0.0}, "0 < phi_min"),
    ({"beta_min": -2.0}, "beta_min"),
    ({"beta_min": 0.5, "beta_max": 0.5}, "beta_min < beta_max"),
    ({"palm_length": -0.1}, "palm_length must be positive"),
    ({"phi_min": "wide"}, "phi_min must be a number"),
    ({"phi_min": math.nan}, "finite"),
    ({"forbid_hinge_crossing": "yes"}, "true or false"),
    ({"phi_minimum": 0.5}, "unknown device limit"),
])
def test_invalid_limits_are_rejected_with_a_clear_message(values, message):
    with pytest.raises(ValueError, match=message):
        DeviceLimits.from_mapping(values)


def test_limits_violation_text():
    limits = DeviceLimits()
    assert limits.violation(0.4, 0.0) == "phi 0.4000 below phi_min 0.5000"
    assert limits.violation(1.0, 1.6) == "beta 1.6000 above beta_max 1.5000"
    assert limits.violation(1.0, 0.0) == "" and limits.contains(1.0, 0.0)


def test_limits_contain_exactly_the_box_between_them():
    """contains() is True on each limit and False just past it, for each of the four limits."""
    limits = DeviceLimits(phi_min=0.6, phi_max=2.5, beta_min=-1.2, beta_max=1.1)
    phi, beta = 1.5, 0.0
    for name, past in (("phi_min", -1e-9), ("phi_max", 1e-9), ("beta_min", -1e-9), ("beta_max", 1e-9)):
        value = getattr(limits, name)
        at = (value, beta) if name.startswith("phi") else (phi, value)
        beyond = (value + past, beta) if name.startswith("phi") else (phi, value + past)
        assert limits.contains(*at) and not limits.violation(*at), name
        assert not limits.contains(*beyond) and name in limits.violation(*beyond), name
    assert limits.contains(np.array([phi, 2.6]), np.array([beta, beta])).tolist() == [True, False]


# ----------------------------------------------------------------------------------------------
# The graph.

def test_nodes_are_the_states_with_their_shadows(example_graph):
    part = example_graph.part
    assert example_graph.states == mechanics.all_states(part)
    for state, data in example_graph.graph.nodes(data=True):
        assert data["shadow"] is example_graph.shadows[state] and data["label"] == state.label
    assert example_graph.graph.number_of_edges() == len(example_graph.arcs) > 0


def test_every_arc_falls_into_a_target_that_is_stable_just_past_the_boundary(example_graph):
    part, limits = example_graph.part, example_graph.limits
    for source, target, data in example_graph.graph.edges(data=True):
        arc = data["arc"]
        assert (arc.source, arc.target, arc.motion) == (source, target, data["motion"])
        assert arc.outcome is ArcOutcome.FALL and not arc.removed and not arc.crosses_hinge
        for q in _interior(arc):
            phi, beta = arc.release_point(q)
            assert limits.phi_min <= phi <= limits.phi_max and limits.beta_min <= beta <= limits.beta_max
            assert check_state(part, target, phi, beta, limits.palm_length).stable, (arc.describe(), q)
            fall = arc.fall_at(q)
            assert fall.outcome == "fall" and fall.target == target


def test_arcs_leave_the_shadow_across_their_boundary(example_graph):
    """Just before the boundary point the source is stable, just past it (the release point) it is not."""
    part, limits = example_graph.part, example_graph.limits
    for arc in example_graph.arcs:
        q = _interior(arc, (0.5,))[0]
        back = arc.release_point(q, overshoot=-1e-6)
        assert check_state(part, arc.source, *back, limits.palm_length).stable, arc.describe()
        assert not check_state(part, arc.source, *arc.release_point(q), limits.palm_length).stable


def test_margins_bracket_the_fall_margin(example_graph):
    for arc in example_graph.arcs:
        for q in _interior(arc):
            margin = arc.margin_at(q)
            spread = arc.margin_max - arc.margin_min
            assert arc.margin_min - 0.5 * spread - 1e-6 <= margin <= arc.margin_max + 0.5 * spread + 1e-6


def test_boundary_value_is_the_moving_joint_at_the_middle(example_graph):
    for arc in example_graph.all_arcs:
        middle = 0.5 * (arc.interval[0] + arc.interval[1])
        phi, beta = arc.boundary_point(middle)
        assert arc.boundary_value == pytest.approx(beta if arc.motion.is_tilt else phi, abs=1e-9)


def test_removed_arcs_carry_their_reason(example_graph):
    limits = example_graph.limits
    assert example_graph.removed
    reasons = set()
    for arc in example_graph.removed:
        assert arc.removed and arc.outcome is ArcOutcome.FALL
        phi, beta = arc.release_point(_interior(arc, (0.5,))[0])
        if HINGE_CROSSING_REASON in arc.removed_reason:
            assert arc.crosses_hinge
            reasons.add("hinge")
        if not limits.contains(phi, beta):
            assert limits.violation(phi, beta).split(" ")[0] in arc.removed_reason
            reasons.add("limits")
        assert arc.crosses_hinge or not limits.contains(phi, beta)
    assert reasons == {"hinge", "limits"}


def test_failures_are_drops_and_unsupported(example_graph):
    part, palm = example_graph.part, example_graph.limits.palm_length
    outcomes = {arc.outcome for arc in example_graph.failures}
    assert outcomes == {ArcOutcome.DROP, ArcOutcome.UNSUPPORTED}
    for arc in example_graph.failures:
        phi, beta = arc.release_point(_interior(arc, (0.5,))[0])
        if arc.outcome is ArcOutcome.DROP:
            assert check_state(part, arc.source, phi, beta, palm).condition is Condition.NOT_CAUGHT
        elif arc.target is None:    # the start placement lies off the palm
            assert mechanics.rest_pose(part, arc.source, phi, beta).max_palm_coordinate > palm
        else:   # the fall's target lies off the palm
            assert check_state(part, arc.target, phi, beta, palm).condition is Condition.OFF_PALM
    assert any(arc.boundary is BoundaryKind.PALM_LIMIT and arc.target is None for arc in example_graph.failures)


def test_a_fall_into_a_well_beyond_the_palms_is_unsupported_not_a_transition():
    """With 10 cm palms some falls of the example end in a well whose contacts lie past the palm ends: those
    arcs are failures (unsupported, naming the well), and every transition's target is stable."""
    graph = build_transition_graph(LIBRARY["example"], DeviceLimits(palm_length=0.1))
    part, palm = graph.part, graph.limits.palm_length
    beyond = [arc for arc in graph.failures if arc.outcome is ArcOutcome.UNSUPPORTED and arc.target is not None]
    assert beyond and graph.arcs
    for arc in beyond:
        phi, beta = arc.release_point(_interior(arc, (0.5,))[0])
        assert arc.fall_at(_interior(arc, (0.5,))[0]).target == arc.target
        assert check_state(part, arc.target, phi, beta, palm).condition is Condition.OFF_PALM
    for arc in graph.arcs:
        assert check_state(part, arc.target, *arc.release_point(_interior(arc, (0.5,))[0]), palm).stable


def test_arcs_found_in_batches_of_paths_are_the_same(monkeypatch):
    """A large part's boundary paths are done in batches (memory): the paths are independent, so batches of a
    few paths give the same arcs, in the same order, as all paths at once."""
    def arcs():
        return [(arc.source, arc.motion, arc.boundary, arc.interval, arc.boundary_value, arc.outcome, arc.target,
                 arc.margin_min, arc.margin_max, arc.crosses_hinge, arc.removed_reason, arc.u_range)
                for arc in build_transition_graph(LIBRARY["pentagon"]).all_arcs]

    monkeypatch.setattr(graph_module, "ARC_BATCH_PATHS", 10**9)
    together = arcs()
    monkeypatch.setattr(graph_module, "ARC_BATCH_PATHS", 7)
    assert arcs() == together and len(together) > 300


def test_allowing_hinge_crossing_keeps_those_arcs():
    part = LIBRARY["example"]
    allowed = build_transition_graph(part, DeviceLimits(forbid_hinge_crossing=False))
    forbidden = build_transition_graph(part)
    crossing = [arc for arc in allowed.arcs if arc.crosses_hinge]
    assert crossing
    assert len(allowed.arcs) == len(forbidden.arcs) + len(crossing)


def test_hinge_crossing_means_a_vertex_passes_through_the_hinge(example_graph):
    """A fall flagged as crossing passes an orientation where one vertex touches both palms; no other does."""
    part = example_graph.part
    seen = set()
    for arc in example_graph.arcs + example_graph.removed:
        q = _interior(arc, (0.5,))[0]
        phi, beta = arc.release_point(q)
        fall = arc.fall_at(q)
        psi_start = float(flush_psi(arc.source.edge_normal_angle, arc.source.palm, phi))
        travel = ((fall.target_theta - beta - psi_start) * fall.direction) % (2 * math.pi)
        psi = psi_start + fall.direction * travel * np.linspace(0.001, 0.999, 4000)
        left, right = mechanics.support_vertices(part, phi, psi)
        through_hinge = bool(np.any(left == right))
        assert through_hinge == bool(falls_cross_hinge(part, phi, psi_start, fall.target_theta - beta,
                                                       fall.direction))
        seen.add(through_hinge)
    assert seen == {True, False}


def test_hinge_crossing_of_many_falls_at_once_is_each_fall_alone():
    part = LIBRARY["hex_nut"]
    rng = np.random.default_rng(3)
    phi, start, target = rng.uniform(0.1, 3.0, 200), rng.uniform(-4, 4, 200), rng.uniform(-4, 4, 200)
    direction = rng.choice([-1, 1], 200)
    many = falls_cross_hinge(part, phi, start, target, direction)
    alone = []
    for p, a, b, d in zip(phi, start, target, direction):
        two_pi, extent = 2 * math.pi, ((b - a) * d) % (2 * math.pi)
        crossed = False
        starts, lengths = corner_arcs(part, p)
        for arc_start, length in zip(starts[lengths > 0.0], lengths[lengths > 0.0]):     # one corner arc at a time
            begin = ((arc_start - a) if d > 0 else (a - (arc_start + length))) % two_pi
            crossed |= (0.0 if begin > two_pi - 1e-9 else begin) + length <= extent + 1e-9
        alone.append(crossed)
    assert many.tolist() == alone and 0 < sum(alone) < 200


def _assert_hinge_crossing_judged_at_the_boundary(graph):
    """Every fall arc crosses the hinge as the falls from its boundary do (ends included); those removed say so.

    The falls from 1e-9 past the boundary, where the motion leaves the shadow (not from the arc's release point:
    a squeeze's lies DEFAULT_OVERSHOOT beyond), each with its own sense; compared where the fall reaches the arc's
    target (elsewhere, next to another event, the arc has the release point's). Returns the crossing values seen.
    """
    part, arcs = graph.part, graph.arcs + graph.removed
    u = [np.linspace(*arc.u_range, 5) for arc in arcs]      # (the arc's ends: its first and last samples)
    points = np.concatenate([np.stack(arc.path.release_points(x, 1e-9), -1) for arc, x in zip(arcs, u)])
    arcs_at = np.repeat(arcs, 5)
    falls = mechanics.releases_from_states(part, [mechanics.state_index(part, arc.source) for arc in arcs_at],
                                           points[:, 0], points[:, 1], graph.limits.palm_length).results(part)
    same = [k for k, (arc, fall) in enumerate(zip(arcs_at, falls))
            if fall.outcome == mechanics.OUTCOME_FALL and fall.target == arc.target]
    assert len(same) > 0.85 * len(falls)
    phi, beta = points[same, 0], points[same, 1]
    start = [flush_psi(arcs_at[k].source.edge_normal_angle, arcs_at[k].source.palm, points[k, 0]) for k in same]
    crosses = falls_cross_hinge(part, phi, start, [falls[k].target_theta for k in same] - beta,
                                [falls[k].direction for k in same])
    for k, crossing in zip(same, crosses.tolist()):
        assert crossing == arcs_at[k].crosses_hinge, (arcs_at[k].describe(), k % 5)
    for arc in arcs:
        assert (HINGE_CROSSING_REASON in arc.removed_reason) == arc.crosses_hinge, arc.describe()
    return {arc.crosses_hinge for arc in arcs}


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_an_arc_crosses_the_hinge_as_the_falls_from_its_boundary_do(name):
    """A squeeze's release point lies DEFAULT_OVERSHOOT past the boundary; a corner arc that opens or closes in
    between (phi = a vertex's interior angle) gave arcs the hinge crossing of the release point, not of the falls
    from the boundary: the l_bracket kept CLOSE arcs 5e-5 rad wide just above pi/2 whose falls cross the hinge
    (every library part had such arcs, or OPEN arcs removed whose falls do not). Near a corner of a shadow the
    release point can lie past a second boundary too, from which the part falls the other way round: the example
    kept an arc (e3/left -> e0/right closing at phi 1.1904) whose falls from the boundary cross the hinge."""
    assert _assert_hinge_crossing_judged_at_the_boundary(build_transition_graph(LIBRARY[name])) == {True, False}


def test_random_parts_cross_the_hinge_as_the_falls_from_their_boundaries_do():
    rng = np.random.default_rng(11)
    for _ in range(6):
        count = int(rng.integers(3, 8))
        angles = (np.arange(count) + rng.uniform(-0.25, 0.25, count)) * 2.0 * math.pi / count
        radii = rng.uniform(0.01, 0.03, count)
        part = make_part(np.stack([radii * np.cos(angles), radii * np.sin(angles)], -1), name="random")
        _assert_hinge_crossing_judged_at_the_boundary(build_transition_graph(part))


def test_resolving_paths_whose_outcome_does_not_change_adds_no_samples():
    """A pass can be left with active paths whose samples all agree (a random 4-vertex part's third pass had one,
    with 7 event roots): locating their changes raised IndexError indexing the empty list of changes."""
    from cone_manipulator.core.graph import _ArcFinder, _Paths, boundary_paths

    graph = build_transition_graph(LIBRARY["example"])
    finder = _ArcFinder(_Paths(boundary_paths(graph.domain_shadows.values()), graph.limits, graph.overshoot))
    finder.run()
    samples = finder.samples
    left, differs = samples.pairs()
    changing = set(samples.path[left[differs]].tolist())
    steady = np.array([p for p in set(finder.events.path.tolist()) - changing
                       if (finder.events.path[~finder.events.margin_only] == p).any()])
    assert steady.size
    before = samples.u.copy()
    finder._resolve(steady)
    np.testing.assert_array_equal(samples.u, before)


def test_event_roots_are_found_at_jumps_too():
    from cone_manipulator.core.graph import _section_roots
    low, high = np.array([0.0, 0.0, 1.0]), np.array([1.0, 2.0, 3.0])
    jump = 1.0 / 3.0

    def func(x, index):
        return np.select([index == 0, index == 1], [np.where(x < jump, -1.0, 2.0), x ** 2 - 2.0], np.cos(x))

    index = np.arange(3)
    roots = _section_roots(func, low, high, func(low, index), func(high, index), 1e-12)
    assert roots == pytest.approx([jump, math.sqrt(2.0), 0.5 * math.pi], abs=1e-12)


def test_corner_arcs_exist_only_when_the_cone_is_wider_than_the_vertex():
    part = LIBRARY["rectangle_2to1"]          # right angles everywhere
    assert not np.any(corner_arcs(part, math.pi / 2 - 0.01)[1] > 0.0)
    assert corner_arcs(part, math.pi / 2 + 0.2)[1] == pytest.approx([0.2] * 4)


def test_conformance_exits_match_the_tilt_arcs():
    """The conformance vectors' exits at fixed phi: outcome and target of the tilt arcs there."""
    checked = 0
    for entry in conformance_parts():
        part = make_part(entry["polygon"], name=entry["name"])
        limits = DeviceLimits(phi_min=0.01, phi_max=math.pi - 0.01, beta_min=-1.5, beta_max=1.5,
                              palm_length=entry["palm_length"], forbid_hinge_crossing=False)
        graph = build_transition_graph(part, limits)
        for boundary in entry["tilt_boundaries"]:
            state = mechanics.state_id(part, part.edge_index(boundary["edge_normal_angle"]), boundary["palm"])
            exits = boundary["stable_beta_intervals"][0]["exits"]
            for motion, key in ((Motion.TILT_UP, "increasing_beta"), (Motion.TILT_DOWN, "decreasing_beta")):
                (arc,) = [a for a in graph.all_arcs if a.source == state and a.motion is motion
                          and a.interval[0] <= boundary["phi"] <= a.interval[1]]
                expected = exits[key]
                assert arc.outcome.value == expected["outcome"], (arc.describe(), expected)
                if expected["outcome"] == "fall":
                    assert arc.target.matches(expected["edge_normal_angle"], expected["palm"])
                checked += 1
    assert checked == 48


def _near_regular_part(vertices: int):
    """The benchmark's near-regular part with ``vertices`` hull vertices (bench/bench_graph.py)."""
    spec = importlib.util.spec_from_file_location("bench_graph", REPO / "bench" / "bench_graph.py")
    bench_graph = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_graph)
    return bench_graph.near_regular_part(vertices, seed=vertices)


def test_margin_extremes_bound_the_margin_along_the_arc():
    """Every fall's margin along every arc lies within [margin_min, margin_max] (dense samples, to 1e-9).

    On the 16-vertex bench part, e12/left's and e1/left's arcs have interior margin extremes that a
    search stopping short of convergence missed by up to 5e-4 (relative); e11/right's arcs into
    e4/left have their largest margin inside the smooth piece before an event, whose samples are all
    below the best sample after it: a search from that best sample alone missed it by 1.6e-3 (relative).
    """
    part = _near_regular_part(16)
    graph = build_transition_graph(part)
    arcs = [arc for arc in graph.all_arcs if arc.outcome is ArcOutcome.FALL]
    assert len(arcs) > 1000
    samples = 100
    phi, beta = np.concatenate([arc.path.release_points(np.linspace(*arc.u_range, samples), arc.overshoot)
                                for arc in arcs], axis=1)
    source = np.repeat([mechanics.state_index(part, arc.source) for arc in arcs], samples)
    target = np.repeat([mechanics.state_index(part, arc.target) for arc in arcs], samples)
    falls = mechanics.releases_from_states(part, source, phi, beta, graph.limits.palm_length)
    assert (falls.target == target).all()
    margin = falls.margin.reshape(len(arcs), samples)
    low, high = np.array([arc.margin_min for arc in arcs]), np.array([arc.margin_max for arc in arcs])
    slack = 1e-9 * np.maximum(np.abs(low), np.abs(high))
    outside = np.flatnonzero((margin.max(axis=1) > high + slack) | (margin.min(axis=1) < low - slack))
    assert outside.size == 0, [arcs[k].describe() for k in outside]


@pytest.mark.parametrize("source", [(11, "left"), (16, "left")])
def test_margin_extremes_are_those_of_dense_samples(source):
    """On the 32-vertex bench part no margin of 20,001 samples along an arc is beyond its extremes (by 1e-8 m).

    e11/left's TILT_UP arc into e10/left for phi in [1.2589, 1.4173] has its smallest margin 3e-4 rad
    before an event, where a parabola through the bracket had its vertex next to a point 0.7e-3 rad
    away (3.5e-6 m above it); e16/left's OPEN arc into e22/right has two coinciding events, whose
    probes 7e-11 rad apart made the search's first bracket degenerate (4.8e-8 m). The slack is an
    extreme at an event: probed EVENT_PROBE away from it, where the margin's slope is below 1 m/rad.
    """
    part = _near_regular_part(32)
    state, limits = mechanics.state_id(part, *source), DeviceLimits()
    index = mechanics.state_index(part, state)
    arcs = [a for a in transition_arcs({state: compute_shadow(part, state, limits.palm_length)}, limits)
            if a.outcome is ArcOutcome.FALL]
    assert len(arcs) > 10
    for arc in arcs:
        phi, beta = arc.path.release_points(np.linspace(*arc.u_range, 20001), arc.overshoot)
        falls = mechanics.releases_from_states(part, index, phi, beta, limits.palm_length)
        margin = falls.margin[falls.target == mechanics.state_index(part, arc.target)]
        assert margin.min() >= arc.margin_min - 1e-8 and margin.max() <= arc.margin_max + 1e-8, arc.describe()


def test_a_target_next_to_a_kink_swap_is_found():
    """On the 64-vertex bench part's e9/left LEFT_SLOPE piece e33/right is the target on a 7e-4 wide stretch.

    It lies inside e10/left's arcs, between the opening where the e10/left and e33/right kinks swap
    order (their slopes jump) and, next to it, e10/left's left slope crossing zero: both in one cell of
    the event grid. Every arc of the piece agrees with the scalar fall inside it.
    """
    part = _near_regular_part(64)
    state, limits = mechanics.state_id(part, 9, "left"), DeviceLimits()
    arcs = transition_arcs({state: compute_shadow(part, state, limits.palm_length)}, limits)
    for motion in (Motion.TILT_UP, Motion.CLOSE):
        piece = [a for a in arcs if a.motion is motion and a.path.boundary.kind is BoundaryKind.LEFT_SLOPE
                 and a.path.u_start < 0.9 < a.path.u_end]
        targets = [(a.target.edge_index, a.target.palm.value) for a in piece]
        assert targets == [(32, 1), (33, 1), (10, 0), (33, 1), (10, 0), (32, 1), (33, 1)], motion
        sliver = piece[3].u_range
        assert 0.931 < sliver[0] < sliver[1] < 0.934 and sliver[1] - sliver[0] > 5e-4
        for arc in piece:
            for other in _interior(arc):
                assert arc.fall_at(other).target == arc.target, (arc.describe(), other)


def test_invalid_overshoot_is_rejected():
    with pytest.raises(ValueError, match="overshoot"):
        build_transition_graph(LIBRARY["example"], overshoot=0.0)


# ----------------------------------------------------------------------------------------------
# Figures.

def _png_size(path: Path) -> tuple[int, int]:
    header = path.read_bytes()[:24]
    assert header[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", header[16:24])


def test_figures_command_writes_the_pngs(tmp_path):
    status = figures.cli_main(["--part", "right_triangle", "--out", str(tmp_path), "--phi", "1.1", "--beta", "0.2"])
    assert status == 0
    expected = {"energy.png": figures.ENERGY_SIZE, "surface.png": figures.SURFACE_SIZE,
                "shadows.png": figures.SHADOWS_SIZE, "graph.png": figures.GRAPH_SIZE}
    for name, (width, height) in expected.items():
        path = tmp_path / name
        assert path.stat().st_size > 20_000, name
        assert _png_size(path) == (round(width * figures.DPI), round(height * figures.DPI)), name
    rows = math.ceil(6 / figures.BY_STATE_COLUMNS)
    assert _png_size(tmp_path / "shadows_by_state.png") == (
        round(figures.BY_STATE_WIDTH * figures.DPI), round((figures.BY_STATE_ROW_HEIGHT * rows + 0.8) * figures.DPI))


def test_palms_shorter_than_the_part_give_a_graph_of_drops():
    # Every release from the example (about 5 cm) drops it off 1 cm palms: no fall to take margins of.
    graph = build_transition_graph(LIBRARY["example"], DeviceLimits(palm_length=0.01))
    assert not graph.arcs and not graph.removed and "drops/unsupported" in graph.summary()


def test_a_palm_as_long_as_an_edge_at_the_hinge_gives_its_arcs_in_bounded_memory():
    """The L bracket on 4 cm palms: its 4 cm leg lies flush with its end at the hinge and its far vertex exactly at
    the palm's end (every phi above pi/2). The build used to split those boundaries without end (the outcome
    flipped with rounding, the k-section's brackets grew about 7-fold a round until memory ran out), so it runs
    in a process with 3 GB of address space; its arcs are those of a palm 1e-9 m longer (the vertex on it; that
    palm adds a sliver below pi/2 to e4/right's shadow, more arcs and a longer palm limit)."""
    code = ("import json, resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))\n"
            "from cone_manipulator.core.graph import DeviceLimits, build_transition_graph\n"
            "from cone_manipulator.core.part import load_parts_library\n"
            "graph = build_transition_graph(load_parts_library()['l_bracket'], DeviceLimits(palm_length=0.04))\n"
            "json.dump([(a.source.label, a.motion.name, a.boundary.name, a.outcome.value,\n"
            "            a.target and a.target.label, a.interval) for a in graph.all_arcs], sys.stdout)\n")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=os.pathsep.join(sys.path))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    arcs = json.loads(done.stdout)
    longer = build_transition_graph(LIBRARY["l_bracket"], DeviceLimits(palm_length=0.04 + 1e-9)).all_arcs
    for label in ("e4/left", "e4/right"):      # (the part in the corner, on the leg: the states that flipped)
        mine = [(*arc[:5], tuple(arc[5])) for arc in arcs if arc[0] == label and arc[5][1] - arc[5][0] > 1e-6]
        theirs = [(a.source.label, a.motion.name, a.boundary.name, a.outcome.value, a.target and a.target.label,
                   a.interval) for a in longer if a.source.label == label and a.interval[1] - a.interval[0] > 1e-6]
        if label == "e4/right":
            assert {arc[:5] for arc in mine} <= {arc[:5] for arc in theirs} and len(mine) > 5
            continue
        assert [arc[:5] for arc in mine] == [arc[:5] for arc in theirs] and len(mine) > 5
        assert np.allclose([arc[5] for arc in mine], [arc[5] for arc in theirs], rtol=0.0, atol=1e-6)


def test_an_outcome_that_flips_at_random_stops_the_build_with_an_error(monkeypatch):
    """An outcome that flips from sample to sample (as with rounding) between events cannot be located: the
    k-section would multiply its brackets every round. The build raises instead, after a bounded number of falls."""
    original = graph_module._Paths.falls
    sizes = []

    def flipping(self, path, u):
        falls = original(self, path, u)
        sizes.append(len(path))
        assert sum(sizes) < 10**5, "the k-section grows without bound"
        bit = (np.asarray(u, dtype=float).view(np.uint64) >> np.uint64(3)) & np.uint64(1)      # like rounding
        return falls._replace(key=np.where((path == 0) & (bit == 1), falls.key + (1 << 40), falls.key))

    monkeypatch.setattr(graph_module._Paths, "falls", flipping)
    with pytest.raises(RuntimeError, match=r"example: leaving .* flips from sample to sample"):
        build_transition_graph(LIBRARY["example"])
    assert max(sizes) <= (graph_module.MAX_SPLIT_CHANGES + 2 * LIBRARY["example"].vertex_count) \
        * graph_module.SPLIT_SECTIONS


def test_figures_command_draws_the_limits_of_the_params_file(tmp_path, monkeypatch):
    from cone_manipulator.core.planner import PlannerSettings
    from cone_manipulator.plan_command import default_params_file

    used = []
    monkeypatch.setattr(figures, "write_figures", lambda part, out, phi, beta, limits, which: used.append(limits) or [])
    planners = PlannerSettings.from_params_file(default_params_file()).limits
    assert figures.cli_main(["--part", "example", "--out", str(tmp_path)]) == 0
    assert used[-1] == planners and planners != DeviceLimits()     # the planner's limits, not the defaults
    assert figures.cli_main(["--part", "example", "--out", str(tmp_path), "--palm-length", "0.3"]) == 0
    assert used[-1].palm_length == 0.3 and used[-1].phi_max == planners.phi_max
    assert figures.cli_main(["--part", "example", "--out", str(tmp_path), "--params", str(tmp_path / "none")]) == 2


def test_figures_command_takes_a_part_file_as_plan_does(tmp_path, capsys):
    part_file = tmp_path / "triangle.yaml"
    part_file.write_text("parts:\n  triangle: {vertices: [[0, 0], [0.04, 0], [0, 0.03]]}\n")
    assert figures.cli_main(["--part-file", str(part_file), "--out", str(tmp_path / "figs"), "--only", "energy"]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "figs" / "energy.png")]


def test_figures_command_reports_bad_input(tmp_path, capsys):
    assert figures.cli_main(["--part", "no_such_part", "--out", str(tmp_path)]) == 2
    assert "unknown part" in capsys.readouterr().err
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert figures.cli_main(["--part", "example", "--out", str(blocker / "figs"), "--only", "energy"]) == 2
    assert "a_file" in capsys.readouterr().err
    assert figures.cli_main(["--polygon", "", "--out", str(tmp_path)]) == 2
    assert "polygon must be" in capsys.readouterr().err
    assert figures.cli_main(["--part", "example", "--out", str(tmp_path), "--only", "nonsense"]) == 2
    assert figures.cli_main(["--part", "example", "--out", str(tmp_path), "--phi", "4"]) == 2
    one_part = tmp_path / "two_parts.yaml"         # --part-file, as plan takes it: one part
    one_part.write_text("parts:\n  a: {vertices: [[0, 0], [0.04, 0], [0, 0.03]]}\n"
                        "  b: {vertices: [[0, 0], [0.03, 0], [0, 0.03]]}\n")
    assert figures.cli_main(["--part-file", str(one_part), "--out", str(tmp_path), "--only", "energy"]) == 2
    assert "expected exactly one part, found 2" in capsys.readouterr().err
    for beta in ("nan", "inf", "5"):        # were drawn as an empty energy figure, exit 0
        assert figures.cli_main(["--part", "example", "--out", str(tmp_path), "--beta", beta, "--only", "energy"]) == 2
        assert "beta must be" in capsys.readouterr().err
