"""The plan figure (the paper's Figure 7): the part in the cone along a plan, and its path through the shadows."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from cone_manipulator.core import mechanics  # noqa: E402
from cone_manipulator.core.graph import Motion  # noqa: E402
from cone_manipulator.core.planner import Plan, Planner  # noqa: E402
from cone_manipulator.figures import (DPI, MOTION_COLOURS, MOTION_LABELS, MOTION_MARKERS,  # noqa: E402
                                      draw_part_in_cone, draw_shadow, draw_limits, shadow_axes, state_colours)

#: Width of the figure, inches; the height follows from the number of snapshots.
PLAN_FIGURE_WIDTH = 15.0


def plan_figure(planner: Planner, plan: Plan) -> plt.Figure:
    """Snapshots of the part at the start, after each transition and at the goal, over the shadow path."""
    part, graph = planner.part, planner.graph
    colours = state_colours(graph.states)
    snapshots = [(plan.request.start, tuple(plan.waypoints[1 if plan.request.flat_start else 0]), "start")]
    snapshots += [(s.to_state, s.configuration, f"{MOTION_LABELS[s.motion]} -> {s.to_state.label}")
                  for s in plan.transitions]
    snapshots.append((plan.final_state, plan.final_configuration, "goal"))
    columns = len(snapshots)
    fig = plt.figure(figsize=(PLAN_FIGURE_WIDTH, 4.0 + PLAN_FIGURE_WIDTH / max(columns, 4)), dpi=DPI)
    grid = fig.add_gridspec(2, columns, height_ratios=[1.0, 1.6])
    reach = 2.6 * part.radius + 0.02
    for k, (state, (phi, beta), title) in enumerate(snapshots):
        ax = fig.add_subplot(grid[0, k])
        pose = mechanics.rest_pose(part, state, phi, beta)
        draw_part_in_cone(ax, part, pose, reach, colours[state])
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-0.2 * reach, 1.1 * reach)
        theta, beta = (round(value, 2) + 0.0 for value in (pose.theta, beta))     # (+0.0: no "-0.00")
        ax.set_title(f"{k}: {title}\n{state.label}, theta={theta:+.2f}\nphi={phi:.2f} beta={beta:+.2f}", fontsize=9)
    ax = fig.add_subplot(grid[1, :])
    visited = [plan.request.start] + [s.to_state for s in plan.transitions]
    for state in dict.fromkeys(visited):
        draw_shadow(ax, graph.shadows[state], colours[state], 0.18)
    path = plan.waypoints
    ax.plot(path[:, 0], path[:, 1], "-", color="k", lw=1.4, zorder=5, label="joint path")
    ax.plot(*path[0], "ko", ms=7, zorder=6)
    ax.plot(*path[-1], "k*", ms=14, zorder=6)
    for step in plan.transitions:
        ax.plot(*step.configuration, MOTION_MARKERS[step.motion], ms=10, mec="k", color=MOTION_COLOURS[step.motion],
                zorder=7, label=f"{MOTION_LABELS[step.motion]}: {step.from_state.label} -> {step.to_state.label} "
                      f"(margin {1e3 * step.energy_margin:+.1f} mm)")
    for state in dict.fromkeys(visited):
        ax.plot([], [], "s", color=colours[state], alpha=0.6, ms=10, label=f"shadow of {state.label}")
    draw_limits(ax, graph.limits, labelled=True)
    shadow_axes(ax)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=9)
    stops = [s for s in plan.steps if s.motion is not Motion.STABLE_MOVE]
    ax.set_title(f"Plan for {part.name!r}: {plan.request.start.label} -> {plan.request.goal.label}, "
                 f"{len(stops)} transitions, cycle time {plan.duration:.1f} s (dot: start, star: goal)")
    fig.tight_layout()
    return fig


def plot_plan(planner: Planner, plan: Plan, path: str | Path) -> Path:
    """Write :func:`plan_figure` as a PNG file; returns its path."""
    path = Path(path)
    fig = plan_figure(planner, plan)
    fig.savefig(path)
    plt.close(fig)
    return path

