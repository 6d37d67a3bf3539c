"""``cone-manipulator plan``: plan a reorientation from the command line (no ROS needed).

State syntax (shared with ``cone-manipulator reorient``): ``EDGE/PALM`` with
EDGE a hull edge index (canonical hull order) or ``n=<normal angle, rad>`` (to
1e-4 rad: the 4 decimals states are printed with) and PALM ``left`` or ``right``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Sequence

from cone_manipulator.core.conventions import EDGE_SELECT_TOLERANCE, Palm, StateId
from cone_manipulator.core.part import InvalidPartError, Part, load_parts_library, parse_polygon, resolve_part
from cone_manipulator.core.planner import (MAX_MU, Objective, Plan, Planner, PlannerSettings, PlanningError,
                                           PlanRequest)


def parse_state(text: str, part: Part) -> StateId:
    """A state from ``EDGE/PALM`` (EDGE: index or ``n=<normal angle>``; PALM: left/right)."""
    try:
        edge_text, palm_text = text.split("/")
    except ValueError:
        raise ValueError(f"state must be EDGE/PALM, e.g. 0/left or n=1.5708/right; got {text!r}") from None
    try:
        palm = Palm.parse(palm_text)
    except ValueError as exc:
        raise ValueError(f"state {text!r}: {exc}") from None
    edge_text = edge_text.strip()
    if edge_text.startswith("n="):
        try:
            index = part.edge_index(float(edge_text[2:]), EDGE_SELECT_TOLERANCE)
        except (KeyError, ValueError) as exc:
            raise ValueError(f"state {text!r}: {exc.args[0] if exc.args else exc}") from None
    else:
        try:
            index = int(edge_text)
        except ValueError:
            raise ValueError(f"state {text!r}: EDGE must be an edge index or n=<normal angle>") from None
        if not 0 <= index < part.vertex_count:
            raise ValueError(f"state {text!r}: part {part.name!r} has hull edges 0 to {part.vertex_count - 1}")
    return StateId(index, part.edges[index].normal_angle, palm)


def friction(text: str) -> float:
    """An argparse type: a friction coefficient in [0, MAX_MU], so that a bad one is bad input (exit 2)."""
    value = float(text)
    if not 0.0 <= value <= MAX_MU:
        raise argparse.ArgumentTypeError(f"a friction coefficient must be a number in [0, {MAX_MU:g}], got {text!r}")
    return value


def finite_number(text: str) -> float:
    """An argparse type: a finite number, so that NaN or infinity is bad input (exit 2), not a planner refusal (1)."""
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def add_part_arguments(parser: argparse.ArgumentParser) -> None:
    """``--part NAME | --polygon 'x,y ...' | --part-file FILE.yaml``, shared by plan and reorient."""
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--part", help="library part name (config/parts.yaml)")
    group.add_argument("--polygon", help="outline 'x1,y1 x2,y2 ...' in metres, part frame")
    group.add_argument("--part-file", type=Path, help="YAML file with one part (vertices, center_of_gravity)")


def add_state_arguments(parser: argparse.ArgumentParser, flat_start_help: str) -> None:
    """``--from EDGE/PALM --to EDGE/PALM [--flat-start]``, shared by plan and reorient."""
    parser.add_argument("--from", dest="start", required=True, help="start state EDGE/PALM")
    parser.add_argument("--to", dest="goal", required=True, help="goal state EDGE/PALM")
    parser.add_argument("--flat-start", action="store_true", help=flat_start_help)


def part_from_arguments(args: argparse.Namespace) -> Part:
    """The part the command line names."""
    if args.part is not None:
        return resolve_part(name=args.part)
    if args.polygon is not None:
        return resolve_part(vertices=parse_polygon(args.polygon))
    library = load_parts_library(args.part_file)
    if len(library) != 1:
        raise InvalidPartError(f"{args.part_file}: expected exactly one part, found {len(library)}")
    return next(iter(library.values()))


def default_params_file() -> Path:
    """The package's params file (config/cone_manipulator.yaml next to the parts library)."""
    from cone_manipulator.core.part import default_library_path

    return default_library_path().with_name("cone_manipulator.yaml")


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The plan as the documented JSON document."""
    def state(s: StateId) -> dict[str, Any]:
        return {"edge_index": s.edge_index, "edge_normal_angle": s.edge_normal_angle, "palm": s.palm.label}

    return {
        "success": True,
        "reason": "; ".join(plan.warnings) or "ok",
        "steps": [{"from": state(s.from_state), "to": state(s.to_state), "motion": s.motion.name,
                   "configuration": {"phi": s.configuration[0], "beta": s.configuration[1]},
                   "energy_margin": s.energy_margin, "start_time": s.start_time, "end_time": s.end_time}
                  for s in plan.steps],
        "duration": plan.duration,
        "final_state": state(plan.final_state) | {"theta": plan.final_theta},
        "planning_time": plan.planning_time,
        "trajectory": plan.trajectory.to_dict(),
    }


def describe_plan(plan: Plan) -> str:
    """A human-readable table of the plan."""
    count = len(plan.transitions)
    lines = [f"plan for {plan.request.start} -> {plan.request.goal}: {count} transition{'' if count == 1 else 's'}, "
             f"cycle time {plan.duration:.2f} s, planned in {1e3 * plan.planning_time:.1f} ms"]
    for i, step in enumerate(plan.steps):
        phi, beta = step.configuration
        margin = f"margin {1e3 * step.energy_margin:+.2f} mm" if step.is_transition else ""
        lines.append(f"  {i:2d}  t={step.start_time:6.2f}-{step.end_time:6.2f} s  {step.motion.name:<11} "
                     f"{step.from_state.label:>8} -> {step.to_state.label:<8} at phi={phi:.3f} beta={beta:+.3f}  "
                     f"{margin}")
    lines.append(f"  final: {plan.final_state.label}, theta={plan.final_theta:+.4f} rad at phi="
                 f"{plan.final_configuration[0]:.3f}, beta={plan.final_configuration[1]:+.3f}")
    lines += [f"  warning: {w}" for w in plan.warnings]
    return "\n".join(lines)


def cli_main(argv: Sequence[str]) -> int:
    """Plan and print; exit 0 on a plan, 1 when none exists, 2 on bad input."""
    parser = argparse.ArgumentParser(prog="cone-manipulator plan", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_part_arguments(parser)
    add_state_arguments(parser, "the paper's start: the start palm horizontal, the part lying on that edge")
    parser.add_argument("--start-config", nargs=2, type=finite_number, metavar=("PHI", "BETA"),
                        help="cone configuration of the start state (default: well inside its shadow)")
    goal = parser.add_mutually_exclusive_group()      # the planner would take the configuration and drop theta
    goal.add_argument("--goal-theta", type=finite_number, help="exact world orientation at the goal, rad")
    goal.add_argument("--goal-config", nargs=2, type=finite_number, metavar=("PHI", "BETA"),
                      help="exact cone configuration at the goal")
    parser.add_argument("--palm-length", type=float, help="palm length, m (default from the params file)")
    parser.add_argument("--objective", default="most_robust",
                        choices=[o.name.lower() for o in Objective])
    parser.add_argument("--mu-max", type=friction, default=0.0, help="friction the plan must tolerate")
    parser.add_argument("--params", type=Path, default=None, help="params file (default config/cone_manipulator.yaml)")
    parser.add_argument("--json", action="store_true", help="print the plan as JSON")
    parser.add_argument("--figure", type=Path, help="write the plan figure (PNG) here")
    args = parser.parse_args(list(argv))
    try:
        part = part_from_arguments(args)
        settings = PlannerSettings.from_params_file(args.params or default_params_file())
        if args.palm_length is not None:
            settings = settings.with_palm_length(args.palm_length)
        request = PlanRequest(start=parse_state(args.start, part), goal=parse_state(args.goal, part),
                              start_configuration=tuple(args.start_config) if args.start_config else None,
                              flat_start=args.flat_start, goal_theta=args.goal_theta,
                              goal_configuration=tuple(args.goal_config) if args.goal_config else None,
                              objective=Objective.parse(args.objective), mu_max=args.mu_max)
        if args.figure:       # before planning, which can take seconds
            args.figure.parent.mkdir(parents=True, exist_ok=True)
    except (InvalidPartError, ValueError, OSError) as exc:
        print(f"cone-manipulator plan: {exc}", file=sys.stderr)
        return 2
    try:
        planner = Planner(part, settings)
        plan = planner.plan(request)
    except PlanningError as exc:
        if args.json:
            print(json.dumps({"success": False, "reason": exc.reason, "error": exc.code.name, "steps": [],
                              "duration": 0.0, "trajectory": None}, indent=1))
        else:
            print(f"no plan ({exc.code.name}): {exc.reason}")
        return 1
    if args.figure:
        from cone_manipulator.plan_figure import plot_plan

        try:
            plot_plan(planner, plan, args.figure)
        except OSError as exc:
            print(f"cone-manipulator plan: cannot write the figure: {exc}", file=sys.stderr)
            return 2
        print(f"cone-manipulator plan: wrote {args.figure}", file=sys.stderr)     # (stdout: the plan, or its JSON)
    print(json.dumps(plan_to_dict(plan), indent=1, allow_nan=False) if args.json else describe_plan(plan))
    return 0
