"""Planner: verified plans between all pairs of states, limits, flat starts, errors."""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import Palm, StateId, flush_psi, flush_theta
from cone_manipulator.core.part import load_parts_library
from cone_manipulator.core.planner import (_GOAL_NODE, _INSIDE_STEP, _START_NODE, Objective, PlanError, Planner,
                                           PlannerSettings, PlanningError, PlanRequest, _shortest_path,
                                           _squeeze_lifts_contact, _test_points, stable_path)
from cone_manipulator.core.regions import compute_shadows

LIBRARY = load_parts_library()
SETTINGS = PlannerSettings()


@pytest.fixture(scope="module", params=sorted(LIBRARY))
def planner(request) -> Planner:
    return Planner(LIBRARY[request.param], SETTINGS)


def _check_plan(planner: Planner, plan) -> None:
    """The plan's own replay visits exactly its states and ends in the goal; limits hold."""
    replayed = planner.replay(plan)
    assert replayed.final_state == plan.request.goal
    planned = [(s.from_state, s.to_state) for s in plan.transitions]
    assert [(t.from_state, t.to_state) for t in replayed.transitions] == planned
    limits = planner.settings.limits
    assert not plan.trajectory.check_limits(
        planner.settings.max_velocity, planner.settings.max_acceleration,
        position_bounds=[(limits.phi_min, limits.phi_max), (limits.beta_min, limits.beta_max)])
    assert np.allclose(plan.trajectory.velocities[[0, -1]], 0.0)
    assert all(s.energy_margin > 0 for s in plan.transitions) or plan.warnings


def test_all_pairs_plan_or_say_why(planner: Planner) -> None:
    reachable_pairs = 0
    for start, goal in itertools.permutations(planner.graph.states, 2):
        request = PlanRequest(start=start, goal=goal)
        try:
            plan = planner.plan(request)
        except PlanningError as exc:
            assert exc.code in (PlanError.UNREACHABLE, PlanError.INVALID_START, PlanError.INVALID_GOAL)
            assert str(start.label) in exc.reason or str(goal.label) in exc.reason
            continue
        reachable_pairs += 1
        _check_plan(planner, plan)
    assert reachable_pairs > 0


@pytest.mark.parametrize("objective", list(Objective))
def test_objectives_give_verified_plans(objective: Objective) -> None:
    planner = Planner(LIBRARY["example"], SETTINGS)
    states = planner.graph.states
    plan = planner.plan(PlanRequest(start=states[1], goal=states[6], objective=objective))
    _check_plan(planner, plan)


def test_fewest_transitions_is_no_longer_than_others() -> None:
    planner = Planner(LIBRARY["example"], SETTINGS)
    for start, goal in itertools.permutations(planner.graph.states[:4], 2):
        counts = {o: len(planner.plan(PlanRequest(start=start, goal=goal, objective=o)).transitions)
                  for o in Objective}
        assert counts[Objective.FEWEST_TRANSITIONS] == min(counts.values())


def _searched_motion(planner: Planner, plan) -> float:
    """The motion SHORTEST_MOTION minimises: straight lines from the start through the crossings to the goal."""
    crossings = {(c.source, c.target, c.overshoot): c for c in planner.crossings(plan.request.mu_max)}
    points = [tuple(plan.waypoints[0])]
    for step in plan.transitions:
        crossing = crossings[step.from_state, step.to_state, step.configuration]
        points += [crossing.approach, crossing.overshoot]
    return sum(math.dist(p, q) for p, q in zip(points, points[1:] + [plan.final_configuration]))


def test_shortest_motion_is_no_longer_than_the_other_objectives_plans() -> None:
    """By the measure its search minimises (its last leg once cost a negative amount, which Dijkstra cannot take)."""
    planner = Planner(LIBRARY["example"], SETTINGS)
    for start, goal in itertools.permutations(planner.graph.states, 2):
        motion = {o: _searched_motion(planner, planner.plan(PlanRequest(start=start, goal=goal, objective=o)))
                  for o in Objective}
        assert motion[Objective.SHORTEST_MOTION] <= min(motion.values()) + 1e-9, (start.label, goal.label, motion)


def test_a_goal_shadow_in_parts_that_do_not_connect_is_reached_in_the_part_the_part_lands_in() -> None:
    """The l bracket's e3/left, e1/right and e3/right shadows are each two parts (a gap, or at phi = pi/2 disjoint)."""
    planner = Planner(LIBRARY["l_bracket"], SETTINGS)
    states = {s.label: s for s in planner.graph.states}
    for label, phi in (("e3/left", 0.7), ("e1/right", 0.55), ("e3/right", 1.45)):
        state, shadow = states[label], planner.shadow(states[label])
        lower, upper = shadow.beta_bounds(phi)
        start = (phi, float(0.5 * (lower + upper)))
        assert shadow.connected_extent(*start) != shadow.connected_extent(*planner._interior(shadow))
        plan = planner.plan(PlanRequest(start=state, goal=state, start_configuration=start))    # UNREACHABLE or falls
        assert not plan.transitions
        _check_plan(planner, plan)
    # Reached from e1/right with mu_max 0.25 only in the part below phi = pi/2 (UNREACHABLE).
    plan = planner.plan(PlanRequest(start=states["e1/right"], goal=states["e3/right"], mu_max=0.25))
    assert plan.final_configuration[0] < math.pi / 2
    _check_plan(planner, plan)
    # With a goal theta whose line crosses both parts: its widest point lies in the other part (UNREACHABLE).
    plan = planner.plan(PlanRequest(start=states["e1/right"], goal=states["e3/right"], mu_max=0.25, goal_theta=-2.618))
    assert plan.final_configuration[0] < math.pi / 2 and plan.final_theta == pytest.approx(-2.618, abs=1e-9)
    _check_plan(planner, plan)


def test_goal_theta_and_goal_configuration_are_met() -> None:
    planner = Planner(LIBRARY["example"], SETTINGS)
    start, goal = planner.graph.states[0], planner.graph.states[2]
    base = planner.plan(PlanRequest(start=start, goal=goal))
    phi, beta = base.final_configuration
    wanted_theta = float(flush_theta(goal.edge_normal_angle, goal.palm, phi, beta + 0.02))
    plan = planner.plan(PlanRequest(start=start, goal=goal, goal_theta=wanted_theta))
    assert math.isclose(plan.final_theta, wanted_theta, abs_tol=1e-9)
    _check_plan(planner, plan)
    config = (phi, beta + 0.01)
    plan = planner.plan(PlanRequest(start=start, goal=goal, goal_configuration=config))
    assert np.allclose(plan.final_configuration, config)


def test_flat_left_start_is_the_papers_start() -> None:
    """The paper's start: the left palm horizontal, then a pure tilt into three-point contact, no fall."""
    part = LIBRARY["example"]
    planner = Planner(part, SETTINGS)
    start = mechanics.state_id(part, 0, Palm.LEFT)
    for goal in planner.graph.states:
        if goal == start:
            continue
        plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True))
        _check_plan(planner, plan)
        (phi0, beta0), (phi1, beta1) = plan.waypoints[:2]
        assert math.isclose(beta0, math.pi / 2 - phi0 / 2, abs_tol=1e-9)   # the left palm is horizontal
        assert phi1 == phi0 and beta1 < beta0                              # tilt the cone under the part
        # Wherever the part lay, it slides flush into the start state, which is stable all the way.
        betas = np.linspace(beta0, beta1, 200)[1:]
        assert mechanics.stable_along(part, start, np.full_like(betas, phi0), betas, SETTINGS.limits.palm_length).all()


def test_flat_start_tilts_a_little_and_holds_while_the_part_slides_down_the_palm() -> None:
    part = LIBRARY["example"]
    planner = Planner(part, SETTINGS)
    start, goal = mechanics.state_id(part, 0, Palm.LEFT), mechanics.state_id(part, 2, Palm.RIGHT)
    plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True))
    (phi0, beta0), (phi1, beta1) = plan.waypoints[:2]
    assert beta0 - beta1 == pytest.approx(SETTINGS.flat_start_tilt)
    # From the far end of the palm a frictionless part needs sqrt(2 L / (g sin tilt)) to reach the hinge.
    slide = math.sqrt(2.0 * SETTINGS.limits.palm_length / (9.81 * math.sin(SETTINGS.flat_start_tilt)))
    times = plan.trajectory.times
    arrived = times[np.argmax(np.all(np.isclose(plan.trajectory.positions, [phi1, beta1], atol=1e-12), axis=1))]
    held = np.linspace(arrived, arrived + 2.0 * slide + SETTINGS.settle_time, 50)    # twice: it may rebound
    assert np.allclose(plan.trajectory.sample(held)[0], [phi1, beta1], atol=1e-12)


def test_flat_start_with_friction_ramps_slowly_past_the_friction_angle() -> None:
    """With mu_max > 0 the tilt goes on, slowly, past the friction angle; then the palms wait for the slowest slide."""
    part = LIBRARY["example"]
    planner = Planner(part, SETTINGS)
    start, goal = mechanics.state_id(part, 0, Palm.LEFT), mechanics.state_id(part, 2, Palm.RIGHT)
    plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=0.25))
    _check_plan(planner, plan)
    assert not [w for w in plan.warnings if "flat start" in w]
    (phi0, flat), (_, first), (phi2, ramped) = plan.waypoints[:3]
    assert phi2 == phi0 and flat - first == pytest.approx(SETTINGS.flat_start_tilt)
    friction_angle = math.atan(SETTINGS.friction_release_factor * 0.25)
    assert flat - ramped == pytest.approx(friction_angle + SETTINGS.flat_start_tilt)
    begin, end = plan.trajectory.waypoint_times[1:3]
    speeds = plan.trajectory.sample(np.linspace(begin, end, 200))[1]
    assert np.max(np.abs(speeds)) <= SETTINGS.flat_start_ramp_rate * (1.0 + 1e-9)
    assert end - begin >= (flat - ramped - SETTINGS.flat_start_tilt) / SETTINGS.flat_start_ramp_rate
    # A part with friction 0.25 slides from the far end with the palm past its friction angle by this much.
    excess = flat - ramped - math.atan(0.25)
    slide = math.sqrt(2.0 * SETTINGS.limits.palm_length / (9.81 * math.sin(excess)))
    held = np.linspace(end, end + 2.0 * slide + SETTINGS.settle_time, 50)
    assert np.allclose(plan.trajectory.sample(held)[0], [phi0, ramped], atol=1e-12)
    frictionless = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True))
    assert frictionless.waypoints[2][1] != pytest.approx(ramped)      # no ramp without a friction bound


def test_flat_start_that_tips_with_friction_is_not_friction_verified() -> None:
    """Sliding with friction mu, a part tips over its downhill vertex when that is less than mu CG heights ahead.

    The pentagon's edge 0 on the left palm has it 0.14 heights ahead: fine for mu_max 0.1 (0.11 with the release
    factor), a warning for 0.25, and a refusal with require_friction_verified.
    """
    part = LIBRARY["pentagon"]
    planner = Planner(part, SETTINGS)
    strict = Planner(part, PlannerSettings(require_friction_verified=True), graph=planner.graph)
    start, goal = mechanics.state_id(part, 0, Palm.LEFT), mechanics.state_id(part, 4, Palm.LEFT)
    low = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=0.1))
    assert not [w for w in low.warnings if "flat start" in w]
    high = PlanRequest(start=start, goal=goal, flat_start=True, mu_max=0.25)
    notes = [w for w in planner.plan(high).warnings if "flat start" in w]
    assert len(notes) == 1 and "tips over its downhill vertex (0.14 CG heights" in notes[0]
    with pytest.raises(PlanningError) as refusal:
        strict.plan(high)
    assert refusal.value.code is PlanError.UNREACHABLE and "tips over" in refusal.value.reason
    # Opened to 2.2 rad, the start shadow is too thin at the flat palm for the tilt past the friction angle.
    thin = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=0.1,
                                    start_configuration=(2.2, 0.0)))
    notes = [w for w in thin.warnings if "flat start" in w]
    assert len(notes) == 1 and "only 0.090 rad past flat" in notes[0] and "0.116 rad" in notes[0]
    # Not a flat start: the part is placed in its state, nothing slides down the palm.
    assert not [w for w in planner.plan(PlanRequest(start=start, goal=goal, mu_max=0.25)).warnings
                if "flat start" in w]


def test_a_squeeze_with_friction_lifts_a_contact_where_the_rig_rolled_the_part_out() -> None:
    """Closing the cone in the pentagon's e0/right at beta -0.52 lifts its edge from mu 0.08; at 0.2, not up to 0.25."""
    part = LIBRARY["pentagon"]
    state = mechanics.state_id(part, 0, Palm.RIGHT)
    phi, beta = np.array([1.55, 1.3]), np.array([-0.521, 0.2])
    assert not _squeeze_lifts_contact(part, state, phi, beta, False, 0.05).any()
    assert _squeeze_lifts_contact(part, state, phi, beta, False, 0.1).tolist() == [True, False]
    assert _squeeze_lifts_contact(part, state, phi, beta, False, 0.25).tolist() == [True, False]


def test_a_squeeze_that_would_lift_a_contact_goes_at_a_tilt_where_it_does_not() -> None:
    """In the example's e3/left the straight move lifts a contact with friction 0.275; tilting first avoids it."""
    planner = Planner(LIBRARY["example"], SETTINGS)
    state = mechanics.state_id(planner.part, 3, Palm.LEFT)
    start, end = (1.0244, 0.9483), (1.5987, 0.3501)
    assert stable_path(planner.shadow(state), start, end, SETTINGS.clearance) == [end]
    assert not planner._squeezes_hold(state, [start, end], 0.25)
    route, safe = planner._stable_path(state, start, end, 0.25)
    assert safe and len(route) == 3 and route[-1] == end
    (phi0, tilt), (phi1, tilt1) = route[:2]
    assert phi0 == start[0] and phi1 == end[0] and tilt == tilt1      # a pure tilt, then a pure squeeze
    assert planner._squeezes_hold(state, [start] + route, 0.25)
    assert planner.shadow(state).contains(np.array([p[0] for p in route]), np.array([p[1] for p in route])).all()
    assert planner._stable_path(state, start, end) == ([end], True)   # no friction bound: the straight move


@pytest.mark.parametrize("part, edge, palm, start, end", [
    # The example's e0/right shadow steps down at phi 1.19029 (upper bound 0.397 to 0.133): a straight move from
    # the landing of e3/left's fall passed 0.001 rad above the step's corner, between two samples, and the part
    # fell into e3/left and back (two transitions the plan e3/left -> e0/left did not list, nor its replay).
    ("example", 0, Palm.RIGHT, (1.1602899496825316, 0.17690428618521198), (2.937713346474425, -0.009854240448221849)),
    # The hex nut's e2/left lower bound has a corner at phi 2 pi / 3 (two slope curves meet at beta 0): with an
    # end 2e-6 rad inside, the move passed 2e-4 rad below the corner, between two samples.
    ("hex_nut", 2, Palm.LEFT, (2.053649545826894, -0.01811249872796191), (2.74986640092254, -0.11526561642873721)),
])
def test_a_stable_path_does_not_cut_a_corner_of_its_shadow(part: str, edge: int, palm: Palm, start, end) -> None:
    planner = Planner(LIBRARY[part], SETTINGS)
    state = mechanics.state_id(planner.part, edge, palm)
    path = stable_path(planner.shadow(state), start, end, SETTINGS.clearance)
    assert path is not None and path[-1] == end
    t = np.linspace(0.0, 1.0, 100_001)[:, None]
    for p, q in zip([start] + path[:-1], path):
        points = (1.0 - t) * np.array(p) + t * np.array(q)
        assert mechanics.stable_along(planner.part, state, points[:, 0], points[:, 1],
                                      SETTINGS.limits.palm_length).all()


@functools.lru_cache(maxsize=None)
def _library_planner(name: str) -> Planner:
    return Planner(LIBRARY[name], SETTINGS)


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(LIBRARY)), st.integers(0, 11), st.floats(0.0, 1.0), st.floats(0.05, 0.95),
       st.booleans())
def test_without_friction_a_squeeze_inside_a_shadow_lifts_no_contact(name, state_index, at_phi, at_beta, opening):
    """Frictionless, the three normal forces of a state inside its shadow are all positive: nothing lifts."""
    planner = _library_planner(name)
    state = planner.graph.states[state_index % len(planner.graph.states)]
    shadow = planner.shadow(state)
    phis = np.linspace(*shadow.phi_extent, 50)
    lower, upper = shadow.beta_bounds(phis)
    inside = np.flatnonzero(np.isfinite(lower) & (upper - lower > 1e-3))
    assume(inside.size > 0)
    k = inside[int(at_phi * (inside.size - 1))]
    beta = lower[k] + at_beta * (upper[k] - lower[k])
    assume(shadow.contains(phis[k:k + 1], np.array([beta]))[0])
    assert not _squeeze_lifts_contact(planner.part, state, phis[k:k + 1], np.array([beta]), opening, 0.0)[0]


def test_flat_start_at_the_devices_opening() -> None:
    part = LIBRARY["example"]
    planner = Planner(part, SETTINGS)
    start, goal = mechanics.state_id(part, 0, Palm.LEFT), mechanics.state_id(part, 2, Palm.LEFT)
    phi0, beta0 = planner.flat_start_configuration(start)
    assert math.isclose(beta0, math.pi / 2 - phi0 / 2)
    plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, start_configuration=(phi0 - 0.1, 0.0)))
    assert math.isclose(plan.waypoints[0][0], phi0 - 0.1)
    _check_plan(planner, plan)
    # An opening outside the device limits is out of limits (it said the shadow did not reach the flat palm there).
    with pytest.raises(PlanningError) as info:
        planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, start_configuration=(0.3, 0.0)))
    assert info.value.code is PlanError.OUT_OF_LIMITS and "phi=0.3000" in info.value.reason
    with pytest.raises(PlanningError) as info:
        planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, start_configuration=(math.nan, 0.0)))
    assert info.value.code is PlanError.INVALID_START and "finite" in info.value.reason


def test_bad_requests_say_what_is_wrong() -> None:
    part = LIBRARY["example"]
    planner = Planner(part, SETTINGS)
    start, goal = planner.graph.states[0], planner.graph.states[2]
    with pytest.raises(PlanningError) as info:
        planner.plan(PlanRequest(start=start, goal=goal, start_configuration=(0.2, 0.0)))
    assert info.value.code is PlanError.OUT_OF_LIMITS and "outside the device limits" in info.value.reason
    with pytest.raises(PlanningError) as info:
        planner.plan(PlanRequest(start=start, goal=goal, start_configuration=(1.5, -1.2)))
    assert info.value.code is PlanError.INVALID_START and "not stable" in info.value.reason
    with pytest.raises(PlanningError) as info:
        planner.plan(PlanRequest(start=start, goal=goal, goal_configuration=(1.5, 1.3)))
    assert info.value.code is PlanError.INVALID_GOAL
    with pytest.raises(PlanningError) as info:
        planner.plan(PlanRequest(start=start, goal=goal, mu_max=float("nan")))
    assert info.value.code is PlanError.INVALID_REQUEST and "mu_max" in info.value.reason


def test_a_state_of_another_part_is_an_invalid_start_or_goal() -> None:
    planner = Planner(LIBRARY["example"], SETTINGS)
    state = planner.graph.states[0]
    for other in (StateId(9, 0.0, Palm.LEFT), StateId(state.edge_index, state.edge_normal_angle + 0.1, state.palm)):
        for request, code in ((PlanRequest(start=other, goal=state), PlanError.INVALID_START),
                              (PlanRequest(start=state, goal=other), PlanError.INVALID_GOAL)):
            with pytest.raises(PlanningError) as info:          # was a KeyError
                planner.plan(request)
            assert info.value.code is code and "is not a state of part 'example'" in info.value.reason


@pytest.mark.parametrize("which", ["start_configuration", "goal_configuration"])
def test_configurations_past_any_joint_limit_are_out_of_limits(which: str) -> None:
    planner = Planner(LIBRARY["example"], SETTINGS)
    start, goal = planner.graph.states[0], planner.graph.states[2]
    limits = SETTINGS.limits
    for point in ((limits.phi_min - 0.01, 0.0), (limits.phi_max + 0.01, 0.0), (1.0, limits.beta_min - 0.01),
                  (1.0, limits.beta_max + 0.01)):
        with pytest.raises(PlanningError) as info:
            planner.plan(PlanRequest(start=start, goal=goal, **{which: point}))
        assert info.value.code is PlanError.OUT_OF_LIMITS, (point, info.value.reason)


def test_limits_that_cut_the_graph_make_goals_unreachable() -> None:
    part = LIBRARY["example"]
    tight = PlannerSettings.from_mapping({"phi_min": 1.2, "phi_max": 1.3, "beta_min": -0.1, "beta_max": 0.1})
    planner = Planner(part, tight)
    outcomes = set()
    for start, goal in itertools.permutations(planner.graph.states, 2):
        try:
            planner.plan(PlanRequest(start=start, goal=goal))
            outcomes.add(PlanError.OK)
        except PlanningError as exc:
            outcomes.add(exc.code)
            assert exc.reason
    assert outcomes - {PlanError.OK}, "tight limits should leave some goals unreachable or never stable"


def test_a_goal_out_of_reach_for_want_of_crossings_at_mu_max_says_so() -> None:
    """At mu_max 0.25 the l bracket's arcs e4/left -> e4/right have no crossing (at phi 2.5 to 2.9 the catch limit
    leaves less tilt than the 0.27 rad overshoot past the friction angle): the search could not take them."""
    planner = Planner(LIBRARY["l_bracket"], SETTINGS)
    states = {s.label: s for s in planner.graph.states}
    request = PlanRequest(start=states["e4/left"], goal=states["e4/right"], mu_max=0.25)
    assert planner.plan(replace(request, mu_max=0.0)).transitions
    with pytest.raises(PlanningError) as info:
        planner.plan(request)
    assert info.value.code is PlanError.UNREACHABLE
    assert "not with mu_max=0.25" in info.value.reason and "e4/left -> e4/right" in info.value.reason
    assert "realised inside the shadows" not in info.value.reason
    assert "none of them sliding over the hinge (forbidden)" in info.value.reason    # a reason to refuse too


def test_a_palm_shorter_than_the_parts_edges_leaves_no_state_to_plan_for() -> None:
    """Palm 2 cm, the example's edges 2.3 to 4.5 cm: no state is stable (condition 3), none a start (checked first)."""
    planner = Planner(LIBRARY["example"], PlannerSettings.from_mapping({"palm_length": 0.02}))
    for state in planner.graph.states:
        assert planner.shadow(state).is_empty
        with pytest.raises(PlanningError) as info:
            planner.plan(PlanRequest(start=state, goal=state))       # was UNREACHABLE for e0/left to e2/left
        assert info.value.code is PlanError.INVALID_START
        assert f"start state {state} is never stable within the device limits" in info.value.reason


def test_settings_from_params_file_and_errors(tmp_path) -> None:
    from cone_manipulator.plan_command import default_params_file

    settings = PlannerSettings.from_params_file(default_params_file())
    assert settings.limits.phi_min == 0.5
    with pytest.raises(ValueError, match="unknown planner settings"):
        PlannerSettings.from_mapping({"bogus": 1.0})
    with pytest.raises(ValueError, match="settle_time"):
        PlannerSettings.from_mapping({"settle_time": -1.0})
    with pytest.raises(ValueError, match="min_overshoot"):
        PlannerSettings.from_mapping({"min_overshoot": 0.9, "max_overshoot": 0.01})
    # The limits' ranges are the core's, so that a params file read by the CLI is checked as the node checks it.
    with pytest.raises(ValueError, match=r"max_acceleration must be two numbers \(hinge, tilt\) in \[0.001, 100\]"):
        PlannerSettings.from_mapping({"max_acceleration": [1e-300, 2.0]})
    with pytest.raises(ValueError, match=r"max_velocity must be two numbers \(hinge, tilt\) in \[0.001, 10\]"):
        PlannerSettings.from_mapping({"max_velocity": [0.5, 1e300]})
    bad = tmp_path / "p.yaml"
    bad.write_text("other: {}\n")
    with pytest.raises(ValueError, match="ros__parameters"):
        PlannerSettings.from_params_file(bad)


def test_plan_command_json(capsys, tmp_path) -> None:
    import json

    from cone_manipulator.plan_command import cli_main

    assert cli_main(["--part", "example", "--from", "0/left", "--to", "n=1.3734/left", "--flat-start", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["success"] and document["duration"] > 0
    points = document["trajectory"]["points"]
    assert document["trajectory"]["joint_names"] == ["hinge", "tilt"]
    assert points[0]["t"] == 0.0 and points[-1]["velocities"] == [0.0, 0.0]
    assert cli_main(["--part", "example", "--from", "7/left", "--to", "0/left"]) == 2
    assert "hull edges 0 to 3" in capsys.readouterr().err
    assert cli_main(["--part", "example", "--from", "n=-1.5708/left", "--to", "n=-0.3081/left"]) == 0   # as printed
    assert "e0/left (n=-1.5708) -> e1/left (n=-0.3081)" in capsys.readouterr().out
    assert cli_main(["--polygon", "", "--from", "0/left", "--to", "1/left"]) == 2     # empty: not the library file
    assert "polygon must be" in capsys.readouterr().err
    assert cli_main(["--part", "example", "--from", "0/up", "--to", "1/left"]) == 2
    assert "palm must be 'left' or 'right', got 'up'" in capsys.readouterr().err
    for normal in ("nan", "inf"):      # was planned from (or to) edge 0
        assert cli_main(["--part", "example", "--from", "0/left", "--to", f"n={normal}/right"]) == 2
        assert f"no hull edge with normal angle {normal} rad" in capsys.readouterr().err
    for mu in ("-1", "nan", "11"):      # bad input (exit 2, as documented), not a planner refusal (1)
        with pytest.raises(SystemExit) as stopped:
            cli_main(["--part", "example", "--from", "0/left", "--to", "1/left", "--mu-max", mu])
        assert stopped.value.code == 2 and "friction coefficient" in capsys.readouterr().err
    for option, values in (("--goal-theta", ["nan"]), ("--start-config", ["nan", "0"]),
                           ("--goal-config", ["1.5", "inf"])):       # bad input (2), was a planner refusal (1)
        with pytest.raises(SystemExit) as stopped:
            cli_main(["--part", "example", "--from", "0/left", "--to", "1/left", option, *values])
        assert stopped.value.code == 2 and "must be a finite number" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stopped:       # two goals: refused, not one of them silently dropped
        cli_main(["--part", "example", "--from", "0/left", "--to", "1/left", "--goal-config", "1.5", "0.3",
                  "--goal-theta", "0.1"])
    assert stopped.value.code == 2 and "not allowed with" in capsys.readouterr().err
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert cli_main(["--part", "example", "--from", "0/left", "--to", "1/left", "--figure",
                     str(blocker / "plan.png")]) == 2
    assert "a_file" in capsys.readouterr().err
    (tmp_path / "a_folder.png").mkdir()
    assert cli_main(["--part", "example", "--from", "0/left", "--to", "1/left", "--figure",
                     str(tmp_path / "a_folder.png")]) == 2
    assert "cannot write the figure" in capsys.readouterr().err
    figure = tmp_path / "out" / "plan.png"
    assert cli_main(["--part", "example", "--from", "0/left", "--to", "1/left", "--json", "--figure", str(figure)]) == 0
    written = capsys.readouterr()
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"wrote {figure}" in written.err
    assert json.loads(written.out)["steps"]       # the figure's line is not in the JSON on stdout
    assert StateId  # the state type the command parses into


def test_plan_figure_names_what_it_draws() -> None:
    import matplotlib.pyplot as plt

    from cone_manipulator.plan_figure import plan_figure

    planner = _library_planner("example")
    states = planner.graph.states
    plan = planner.plan(PlanRequest(start=states[0], goal=states[1]))
    fig = plan_figure(planner, plan)
    legend = fig.axes[-1].get_legend()
    labels = [text.get_text() for text in legend.get_texts()]
    # The limits' entries are the drawn box and dotted line themselves, in their styles.
    styles = {text.get_text(): handle.get_linestyle()
              for text, handle in zip(legend.get_texts(), legend.legend_handles)}
    plt.close(fig)
    assert styles["device limits"] in ("--", "dashed")
    assert styles["catch limit |beta| = pi/2 - phi/2"] in (":", "dotted")
    visited = {plan.request.start} | {step.to_state for step in plan.transitions}
    assert {f"shadow of {state.label}" for state in visited} <= set(labels)
    assert "device limits" in labels and any(label.startswith("catch limit") for label in labels)   # the box, dots


def test_unverified_transitions_are_named_in_a_warning() -> None:
    """With mu_max > 0, a plan that has to use crossings not verified for friction says which and why."""
    planner = Planner(LIBRARY["example"], SETTINGS)
    states = planner.graph.states
    warned = quiet = 0
    for start, goal in itertools.permutations(states[:4], 2):
        plan = planner.plan(PlanRequest(start=start, goal=goal, mu_max=0.25))
        unverified = planner.unverified_transitions(plan)
        notes = [w for w in plan.warnings if "not friction-verified" in w]
        if unverified:
            warned += 1
            assert len(notes) == 1 and "mu_max=0.25" in notes[0]
            assert all(f"{s.from_state.label} -> {s.to_state.label}" in notes[0] for s in unverified)
        else:
            quiet += 1
            assert not notes
    assert warned > 0
    frictionless = planner.plan(PlanRequest(start=states[0], goal=states[1]))
    assert not planner.unverified_transitions(frictionless) and not frictionless.warnings


def test_segment_replay_memo_matches_one_replay_of_all_samples() -> None:
    """The planner's memoised segment-by-segment replay is the tracker's replay of the whole sample path.

    The path's samples are built here segment by segment with np.linspace (the transitions compare
    their configurations exactly).
    """
    from cone_manipulator.core.tracker import replay

    def samples_after_start(p, q):
        t = np.linspace(0.0, 1.0, max(2, int(math.ceil(math.dist(p, q) / SETTINGS.replay_step)) + 1))[1:, None]
        return (1.0 - t) * p + t * q

    planner = Planner(LIBRARY["l_bracket"], SETTINGS)
    checked = 0
    for (start, goal), flat in itertools.product(itertools.permutations(planner.graph.states[:4], 2), (False, True)):
        try:
            plan = planner.plan(PlanRequest(start=start, goal=goal, flat_start=flat))
        except PlanningError:
            continue
        points = plan.waypoints
        samples = np.concatenate([points[:1]] + [samples_after_start(p, q) for p, q in zip(points[:-1], points[1:])])
        whole = replay(planner.part, start, samples[1:] if flat else samples, SETTINGS.limits.palm_length)
        assert planner.replay(plan) == whole and planner.replay(plan) == whole      # the second from the memo
        assert len(whole.transitions) == len(plan.transitions)
        checked += 1
    assert checked >= 4


def test_segment_samples_are_those_of_linspace_segment_by_segment() -> None:
    """All segments sampled at once give each segment's np.linspace samples bit for bit."""
    from cone_manipulator.core.planner import _segment_samples

    rng = np.random.default_rng(3)
    starts = [tuple(p) for p in rng.uniform(0.0, 2.0, (40, 2))]
    ends = [tuple(q) for q in rng.uniform(0.0, 2.0, (40, 2))]
    ends[:3] = starts[:3]                                   # zero-length segments
    ends[3] = (starts[3][0] + 0.003, starts[3][1])          # shorter than a step: no interior sample
    for with_ends in (True, False):
        samples, counts = _segment_samples(starts, ends, 0.004, with_ends)
        expected = []
        for p, q in zip(starts, ends):
            t = np.linspace(0.0, 1.0, max(2, int(math.ceil(math.dist(p, q) / 0.004)) + 1))[:, None]
            points = (1.0 - t) * np.asarray(p) + t * np.asarray(q)
            expected.append(points[1:] if with_ends else points[1:-1])
        assert counts.tolist() == [len(e) for e in expected]
        assert np.array_equal(samples, np.concatenate(expected))
    assert counts[:4].tolist() == [0, 0, 0, 0]            # without ends


def _pauses_before_transitions(plan, settle_time: float) -> list[bool]:
    """For each transition: is the path at rest for a settle time at a waypoint on its way to the overshoot?"""
    waypoints, times = plan.waypoints, plan.trajectory.waypoint_times
    paused = []
    for step in plan.transitions:
        k = int(np.flatnonzero(np.all(np.abs(waypoints - step.configuration) < 1e-12, axis=1))[0])
        before = waypoints[k - 1]
        during = np.linspace(times[k - 1], times[k - 1] + settle_time, 9)
        at_rest = np.allclose(plan.trajectory.sample(during)[1], 0.0)
        (dx, dy), (ex, ey) = step.configuration - before, waypoints[k - 2] - before
        on_the_way = abs(dx * ey - dy * ex) < 1e-9          # the pause lies on the line of the crossing
        paused.append(at_rest and on_the_way)
    return paused


def test_crossings_with_friction_pause_just_past_the_boundary() -> None:
    """With mu_max > 0 the palms stop min_overshoot past each boundary for a settle time, then overshoot.

    A part with little friction falls there with the palms still; without a friction bound there is no pause.
    """
    planner = Planner(LIBRARY["example"], SETTINGS)
    start, goal = mechanics.state_id(planner.part, 0, Palm.LEFT), mechanics.state_id(planner.part, 1, Palm.LEFT)
    with_friction = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=0.25))
    _check_plan(planner, with_friction)
    assert all(_pauses_before_transitions(with_friction, SETTINGS.settle_time))
    frictionless = planner.plan(PlanRequest(start=start, goal=goal, flat_start=True))
    assert not any(_pauses_before_transitions(frictionless, SETTINGS.settle_time))


def test_each_transition_holds_still_at_its_overshoot_for_the_settle_time() -> None:
    """After each fall the palms stay at the overshoot point for settle_time before the next move."""
    planner = Planner(LIBRARY["rectangle_2to1"], SETTINGS)
    plan = planner.plan(PlanRequest(start=mechanics.state_id(planner.part, 1, Palm.RIGHT),
                                    goal=mechanics.state_id(planner.part, 2, Palm.LEFT)))
    waypoints, times = plan.waypoints, plan.trajectory.waypoint_times
    assert len(plan.transitions) >= 2
    for step in plan.transitions:
        k = int(np.flatnonzero(np.all(np.abs(waypoints - step.configuration) < 1e-12, axis=1))[-1])
        during = np.linspace(times[k], times[k] + SETTINGS.settle_time, 9)
        positions, velocities, _ = plan.trajectory.sample(during)
        np.testing.assert_array_equal(velocities, 0.0)
        np.testing.assert_allclose(positions, np.broadcast_to(step.configuration, positions.shape), atol=1e-12)


def test_a_straight_move_that_keeps_the_clearance_is_taken() -> None:
    """A straight move whose points all keep the clearance is taken, though it passes nearer the boundary than
    its ends do (a stricter threshold would make the plan detour)."""
    part = LIBRARY["rectangle_2to1"]
    shadow = compute_shadows(part, SETTINGS.limits.palm_length)[mechanics.state_id(part, 1, Palm.LEFT)]
    start, end = ((phi, float(np.mean(shadow.beta_bounds(phi)))) for phi in (0.93, 2.3))
    points, _ = _test_points(shadow, start, [end], _INSIDE_STEP)
    nearest = float(np.min(shadow.interior_tilt_clearance(points[:, 0], points[:, 1])))
    ends = shadow.tilt_clearance(*np.transpose([start, end]))
    assert SETTINGS.clearance < nearest < 0.5 * float(np.min(ends))      # the case under test
    assert stable_path(shadow, start, end, SETTINGS.clearance) == [end]


def test_the_search_finds_the_cheapest_path_as_networkx_does() -> None:
    """The crossing search's Dijkstra gives the cheapest start-goal path (costs checked with networkx), also
    without the edges it was told to drop."""
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(60):
        nodes = [_START_NODE, _GOAL_NODE, *range(6)]
        graph = nx.DiGraph()
        graph.add_nodes_from(nodes)
        graph.add_weighted_edges_from((a, b, float(rng.uniform(0.1, 2.0))) for a in nodes for b in nodes
                                      if a != b and a != _GOAL_NODE and b != _START_NODE and rng.random() < 0.35)

        def edges(node: int, graph: nx.DiGraph = graph) -> list[tuple[int, float]]:
            return [(b, data["weight"]) for b, data in graph[node].items()]

        path = _shortest_path(edges, set())
        if not nx.has_path(graph, _START_NODE, _GOAL_NODE):
            assert path is None
            continue
        assert path[0] == _START_NODE and path[-1] == _GOAL_NODE
        assert nx.path_weight(graph, path, "weight") == pytest.approx(
            nx.dijkstra_path_length(graph, _START_NODE, _GOAL_NODE))
        without = graph.copy()
        without.remove_edge(path[0], path[1])
        again = _shortest_path(edges, {(path[0], path[1])})     # edges() still offers the removed edge
        if nx.has_path(without, _START_NODE, _GOAL_NODE):
            assert nx.path_weight(without, again, "weight") == pytest.approx(
                nx.dijkstra_path_length(without, _START_NODE, _GOAL_NODE))
        else:
            assert again is None
        checked += 1
    assert checked > 20


def test_require_friction_verified_refuses_plans_with_unverified_crossings() -> None:
    """The strict setting turns the warnings into a refusal that says why; verified plans still come."""
    strict = Planner(LIBRARY["example"], PlannerSettings(require_friction_verified=True))
    lenient = Planner(LIBRARY["example"], SETTINGS, graph=strict.graph)
    refused = served = 0
    for start, goal in itertools.permutations(strict.graph.states, 2):
        request = PlanRequest(start=start, goal=goal, mu_max=0.25)
        plan = lenient.plan(request)
        unverified = lenient.unverified_transitions(plan)
        assert bool(unverified) <= bool(plan.friction_problems)
        assert all(any(problem in warning for warning in plan.warnings) for problem in plan.friction_problems)
        if plan.friction_problems:
            with pytest.raises(PlanningError) as refusal:
                strict.plan(request)
            assert refusal.value.code is PlanError.UNREACHABLE and "friction-verified" in refusal.value.reason
            assert all(problem in refusal.value.reason for problem in plan.friction_problems)
            assert all(f"{s.from_state.label} -> {s.to_state.label}" in refusal.value.reason for s in unverified)
            refused += 1
        else:
            assert [s.to_state for s in strict.plan(request).steps] == [s.to_state for s in plan.steps]
            served += 1
    assert refused and served
    assert strict.plan(PlanRequest(start=strict.graph.states[0], goal=strict.graph.states[1]))  # no bound: no check
    with pytest.raises(ValueError, match="require_friction_verified"):
        PlannerSettings(require_friction_verified="yes")


@pytest.mark.parametrize("mu_max", [0.0, 0.2])
def test_no_let_go_point_of_a_crossing_falls_over_the_hinge_when_forbidden(planner: Planner, mu_max: float) -> None:
    """A part may let go anywhere from the boundary to the overshoot: no such fall crosses a forbidden hinge.

    The arcs' hinge crossing is known at their release point only, 1e-4 past the boundary. At the l_bracket's
    corners of pi/2 the graph has CLOSE arcs about 5e-5 rad wide just above phi = pi/2 whose release point lies
    below pi/2 (no corner arc, no crossing) while the falls from their boundary cross the hinge (their neighbours
    on the same boundary are removed for it); the planner took them (e0/right -> e4/left with the top score).
    """
    from cone_manipulator.core.graph import falls_cross_hinge

    assert planner.settings.limits.forbid_hinge_crossing
    part = planner.part
    for crossing in planner.crossings(mu_max):
        boundary, overshoot = np.array(crossing.boundary), np.array(crossing.overshoot)
        length = math.dist(crossing.boundary, crossing.overshoot)
        offsets = np.concatenate([np.geomspace(1e-6, length, 8), np.linspace(0.0, length, 17)[1:]])
        points = boundary + np.outer(offsets / length, overshoot - boundary)
        falls = mechanics.releases_from_states(part, mechanics.state_index(part, crossing.source), points[:, 0],
                                               points[:, 1], planner.settings.limits.palm_length).results(part)
        fallen = [k for k, fall in enumerate(falls) if fall.outcome == mechanics.OUTCOME_FALL]
        psi = [float(flush_psi(crossing.source.edge_normal_angle, crossing.source.palm, points[k, 0])) for k in fallen]
        crosses = falls_cross_hinge(part, points[fallen, 0], psi,
                                    [falls[k].target_theta - points[k, 1] for k in fallen],
                                    [falls[k].direction for k in fallen])
        assert not crosses.any(), (f"{crossing.source.label} -> {crossing.target.label} ({crossing.motion.name} at "
                                   f"{crossing.boundary}): the fall from {offsets[fallen][crosses][0]:.1e} rad past "
                                   f"the boundary crosses the hinge")


def test_an_answer_does_not_depend_on_the_friction_bounds_planned_before() -> None:
    """The caches were keyed by mu_max rounded to 1e-6 but held what the first bound of a key computed: a plan at
    mu_max 4e-7 crossed elsewhere after a plan at mu_max 0 than on a fresh planner."""
    part = LIBRARY["example"]
    start, goal = mechanics.state_id(part, 0, Palm.LEFT), mechanics.state_id(part, 1, Palm.LEFT)
    fresh = Planner(part, SETTINGS).plan(PlanRequest(start=start, goal=goal, mu_max=4e-7))
    planner = Planner(part, SETTINGS)
    planner.plan(PlanRequest(start=start, goal=goal, mu_max=0.0))
    after = planner.plan(PlanRequest(start=start, goal=goal, mu_max=4e-7))
    assert [s.configuration for s in after.steps] == [s.configuration for s in fresh.steps]
    np.testing.assert_array_equal(after.waypoints, fresh.waypoints)
