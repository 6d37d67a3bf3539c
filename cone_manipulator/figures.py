"""Figures of a part in the cone, as in the paper (matplotlib, Agg backend, PNG files).

- ``energy.png``: the potential energy U over the part's orientation at one cone
  configuration, the stable states marked (paper Fig. 3), and the part drawn in the cone
  at each stable state;
- ``surface.png``: the constraint surfaces over (theta, x, y): the CG positions with the
  part touching one palm, meeting in the valley where it touches both (the CG curve as
  theta varies), stable states marked;
- ``shadows.png``: the shadows of all regions in (phi, beta), one colour per state
  (paper Fig. 5), and ``shadows_by_state.png``: one panel per state with its boundary
  pieces coloured by the condition that bounds them;
- ``graph.png``: the transition graph, arcs labelled by motion, arcs removed by device
  limits dashed (paper Fig. 6), the states in two columns by palm.

Command line: ``cone-manipulator figures (--part NAME | --polygon 'x1,y1 ...') --out DIR [--phi PHI]
[--beta BETA] [--params FILE] [--palm-length L] [--only NAME,...]``; the device limits (the shadows'
faint parts, the graph's dashed arcs) are those of the params file, the planner's.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import FancyArrowPatch, Polygon, Rectangle  # noqa: E402

from .core import mechanics  # noqa: E402
from .core.conventions import Palm, StateId, palm_direction, rotation  # noqa: E402
from .core.graph import DeviceLimits, Motion, TransitionGraph, build_transition_graph  # noqa: E402
from .core.part import InvalidPartError, Part  # noqa: E402
from .core.planner import PlannerSettings  # noqa: E402
from .plan_command import add_part_arguments, default_params_file, part_from_arguments  # noqa: E402
from .core.regions import BoundaryCurve, BoundaryKind, PhiBoundary, Shadow  # noqa: E402

#: Resolution of the PNG files, dots per inch; the sizes below are in inches.
DPI = 100
ENERGY_SIZE = (14.0, 9.0)
#: Most drawings of the part per row under the energy plot.
ENERGY_PANELS_PER_ROW = 6
SURFACE_SIZE = (11.0, 8.0)
SHADOWS_SIZE = (14.0, 9.0)
GRAPH_SIZE = (13.0, 10.0)
#: Width of the per-state panel figure; its height grows with the number of rows.
BY_STATE_WIDTH = 14.0
BY_STATE_ROW_HEIGHT = 3.2
BY_STATE_COLUMNS = 4

#: Default cone configuration of the energy and surface figures, rad.
DEFAULT_PHI = 1.2
DEFAULT_BETA = 0.25

#: Every figure the command can write, by name.
FIGURES = ("energy", "surface", "shadows", "graph")

KIND_COLOURS = {
    BoundaryKind.CATCH: "#d62728",
    BoundaryKind.LEFT_SLOPE: "#1f77b4",
    BoundaryKind.RIGHT_SLOPE: "#2ca02c",
    BoundaryKind.PALM_LIMIT: "#9467bd",
    BoundaryKind.DEVICE_LIMIT: "#7f7f7f",
}
MOTION_COLOURS = {Motion.TILT_UP: "#d62728", Motion.TILT_DOWN: "#1f77b4", Motion.OPEN: "#2ca02c",
                  Motion.CLOSE: "#ff7f0e"}
MOTION_LABELS = {Motion.TILT_UP: "tilt+", Motion.TILT_DOWN: "tilt-", Motion.OPEN: "open", Motion.CLOSE: "close"}
#: Markers of the motions in (phi, beta) plots: a triangle pointing the way the joint moves (beta up, phi right),
#: so that a motion is told from a state's shadow of a similar colour.
MOTION_MARKERS = {Motion.TILT_UP: "^", Motion.TILT_DOWN: "v", Motion.OPEN: ">", Motion.CLOSE: "<"}
#: The transition graph's arrows of several motions, and of arcs removed by device limits (dashed).
SEVERAL_MOTIONS_COLOUR, REMOVED_COLOUR = "#333333", "#999999"


def state_colours(states: Sequence[StateId]) -> dict[StateId, tuple]:
    """One distinct colour per state (a qualitative palette; cycling hues beyond 20 states)."""
    count = len(states)
    if count <= 10:
        palette = [plt.get_cmap("tab10")(k) for k in range(count)]
    elif count <= 20:
        palette = [plt.get_cmap("tab20")(k) for k in range(count)]
    else:
        palette = [plt.get_cmap("hsv")(k / count) for k in range(count)]
    return dict(zip(states, palette))


def _state_name(state: StateId) -> str:
    return f"e{state.edge_index}/{'L' if state.palm is Palm.LEFT else 'R'}"


# ----------------------------------------------------------------------------------------------
# The part in the cone.

def draw_part_in_cone(ax: plt.Axes, part: Part, pose: mechanics.RestPose, palm_reach: float,
                      colour: tuple | str = "#888888") -> None:
    """Draw the palms (world frame, hinge at the origin) and the part at a rest pose."""
    phi, beta = pose.phi, pose.beta
    up = rotation(beta)
    for palm in (Palm.LEFT, Palm.RIGHT):
        end = up @ (palm_reach * palm_direction(phi, palm))
        ax.plot([0.0, end[0]], [0.0, end[1]], color="k", lw=2.5, solid_capstyle="round")
    outline = part.outline - part.center_of_gravity
    world = outline @ rotation(pose.theta).T + np.array(pose.cg_world)
    ax.add_patch(Polygon(world, closed=True, facecolor=colour, edgecolor="k", lw=1.0, alpha=0.85))
    ax.plot(*pose.cg_world, "k+", ms=8)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def energy_figure(part: Part, phi: float, beta: float, palm_length: float) -> plt.Figure:
    """U over the world orientation theta at (phi, beta), stable states marked, and the part at each."""
    stable = mechanics.stable_states(part, phi, beta, palm_length)
    states = mechanics.all_states(part)
    colours = state_colours(states)
    columns = min(max(len(stable), 4), ENERGY_PANELS_PER_ROW)
    rows = max(1, int(math.ceil(len(stable) / columns)))
    fig = plt.figure(figsize=ENERGY_SIZE, dpi=DPI)
    grid = fig.add_gridspec(1 + rows, columns, height_ratios=[2.4] + [1.0] * rows, hspace=0.35, left=0.06,
                            right=0.98, top=0.94, bottom=0.02)
    ax = fig.add_subplot(grid[0, :])
    theta = np.linspace(-math.pi, math.pi, 4001)
    energy = mechanics.potential_energy(part, phi, beta, theta - beta)
    ax.plot(theta, 1000.0 * energy, color="k", lw=1.5)
    for state in states:      # every flush orientation is a (convex) kink of U
        pose = mechanics.rest_pose(part, state, phi, beta)
        ax.axvline(pose.theta, color=colours[state], lw=0.6, alpha=0.35)
    for k, pose in enumerate(stable):
        u = float(mechanics.potential_energy(part, phi, beta, pose.psi))
        ax.plot(pose.theta, 1000.0 * u, "o", ms=10, color=colours[pose.state], mec="k", zorder=5)
        ax.annotate(_state_name(pose.state), (pose.theta, 1000.0 * u), textcoords="offset points",
                    xytext=(0, -20), ha="center", fontsize=11, fontweight="bold", annotation_clip=False)
    ax.set_xlim(-math.pi, math.pi)
    ax.margins(y=0.12)
    ax.set_xticks(np.linspace(-math.pi, math.pi, 9))
    ax.set_xticklabels(["-pi", "-3pi/4", "-pi/2", "-pi/4", "0", "pi/4", "pi/2", "3pi/4", "pi"])
    ax.set_xlabel("part orientation theta (world), rad")
    ax.set_ylabel("U: CG height above the hinge, mm")
    ax.set_title(f"Potential energy of {part.name!r} in the cone at phi = {phi:.3f}, beta = {beta:.3f} rad: "
                 f"{len(stable)} stable states (dots; faint lines: flush orientations)")
    ax.grid(alpha=0.3)
    reach = 2.2 * part.radius + max((p.max_palm_coordinate for p in stable), default=0.0)
    for k, pose in enumerate(stable):
        row, column = divmod(k, columns)
        in_row = min(columns, len(stable) - row * columns)
        sub = fig.add_subplot(grid[1 + row, column + (columns - in_row) // 2])
        draw_part_in_cone(sub, part, pose, reach, colours[pose.state])
        sub.set_title(f"{_state_name(pose.state)}, theta = {pose.theta:.2f}", fontsize=9)
        sub.set_xlim(-reach, reach)
        sub.set_ylim(-0.25 * reach, reach)
    if not stable:
        fig.text(0.5, 0.2, "no stable state at this cone configuration", ha="center", fontsize=14)
    return fig


def surface_figure(part: Part, phi: float, beta: float, palm_length: float) -> plt.Figure:
    """The constraint surfaces over (theta, x, y): the part touching the left or the right palm."""
    fig = plt.figure(figsize=SURFACE_SIZE, dpi=DPI)
    ax = fig.add_subplot(projection="3d")
    theta = np.linspace(-math.pi, math.pi, 361)
    psi = theta - beta
    up = rotation(beta)
    valley = mechanics.cg_position(part, phi, psi) @ up.T          # CG touching both palms, world frame
    reach = np.linspace(0.0, 0.8 * part.radius, 8)
    for palm, colour in ((Palm.LEFT, "#e6550d"), (Palm.RIGHT, "#3182bd")):
        along = up @ palm_direction(phi, palm)     # sliding along a palm keeps that contact only
        x = valley[:, 0][None, :] + reach[:, None] * along[0]
        y = valley[:, 1][None, :] + reach[:, None] * along[1]
        t = np.broadcast_to(theta, x.shape)
        ax.plot_surface(t, 1000.0 * x, 1000.0 * y, color=colour, alpha=0.25, linewidth=0, shade=True)
    ax.plot(theta, 1000.0 * valley[:, 0], 1000.0 * valley[:, 1], color="k", lw=2.0, label="touching both palms")
    for pose in mechanics.stable_states(part, phi, beta, palm_length):
        ax.scatter([pose.theta], [1000.0 * pose.cg_world[0]], [1000.0 * pose.cg_world[1]], s=60, color="gold",
                   edgecolor="k", depthshade=False, zorder=10)
        ax.text(pose.theta, 1000.0 * pose.cg_world[0], 1000.0 * pose.cg_world[1] - 4.0, _state_name(pose.state),
                fontsize=8, ha="center", va="top")
    ax.set_xlabel("theta, rad")
    ax.set_ylabel("CG x (world), mm")
    ax.set_zlabel("CG y = U, mm")
    ax.set_title(f"Constraint surfaces of {part.name!r} at phi = {phi:.3f}, beta = {beta:.3f}: touching the left "
                 f"(orange) or right (blue) palm;\nthe black valley touches both, stable states are its minima (gold)")
    ax.view_init(elev=38, azim=-72)
    ax.legend(loc="upper left")
    return fig


# ----------------------------------------------------------------------------------------------
# Shadows.

def draw_shadow(ax: plt.Axes, shadow: Shadow, colour: tuple, alpha: float, outline: bool = True) -> None:
    """Fill a shadow's pieces and draw its boundary (not the seams between touching pieces)."""
    for polygon in shadow.outline_polygons():
        ax.add_patch(Polygon(polygon, closed=True, facecolor=colour, edgecolor="none", alpha=alpha))
    if outline:
        for boundary in shadow.boundaries:
            _draw_boundary(ax, boundary, colour, 1.6)


def _draw_boundary(ax: plt.Axes, boundary: BoundaryCurve | PhiBoundary, colour: tuple | str, width: float) -> None:
    if isinstance(boundary, BoundaryCurve):
        phi = np.linspace(boundary.phi_start, boundary.phi_end, max(2, int(200 * (boundary.phi_end
                                                                                  - boundary.phi_start)) + 2))
        ax.plot(phi, boundary.beta(phi), color=colour, lw=width)
    else:
        ax.plot([boundary.phi, boundary.phi], [boundary.beta_start, boundary.beta_end], color=colour, lw=width)


def draw_limits(ax: plt.Axes, limits: DeviceLimits, labelled: bool = False) -> None:
    """Draw the device limits (dashed box) and the catch limits |beta| = pi/2 - phi/2 (dotted).

    ``labelled``: with legend labels (an axes legend then names them).
    """
    phi_box = [limits.phi_min, limits.phi_max, limits.phi_max, limits.phi_min, limits.phi_min]
    beta_box = [limits.beta_min, limits.beta_min, limits.beta_max, limits.beta_max, limits.beta_min]
    ax.plot(phi_box, beta_box, color="k", lw=1.5, ls="--", label="device limits" if labelled else None)
    phi = np.linspace(1e-3, math.pi - 1e-3, 200)
    for sign in (1.0, -1.0):
        ax.plot(phi, sign * (0.5 * math.pi - 0.5 * phi), color="k", lw=0.8, ls=":",
                label="catch limit |beta| = pi/2 - phi/2" if labelled and sign > 0 else None)


def shadow_axes(ax: plt.Axes) -> None:
    """Limits, labels and grid of a (phi, beta) plot."""
    ax.set_xlim(0.0, math.pi)
    ax.set_ylim(-0.5 * math.pi, 0.5 * math.pi)
    ax.set_xlabel("phi (hinge opening), rad")
    ax.set_ylabel("beta (tilt), rad")
    ax.grid(alpha=0.3)


def shadows_figure(graph: TransitionGraph) -> plt.Figure:
    """All shadows in (phi, beta), one colour per state, device limits dashed."""
    states = graph.states
    colours = state_colours(states)
    fig, ax = plt.subplots(figsize=SHADOWS_SIZE, dpi=DPI)
    for state in states:
        draw_shadow(ax, graph.domain_shadows[state], colours[state], 0.06, outline=False)
    for state in states:
        draw_shadow(ax, graph.shadows[state], colours[state], 0.12)
    draw_limits(ax, graph.limits, labelled=True)
    handles = [Rectangle((0, 0), 1, 1, facecolor=colours[s], alpha=0.6, edgecolor=colours[s]) for s in states]
    labels = [f"{_state_name(s)}  (normal {s.edge_normal_angle:+.3f})" for s in states]
    limit_handles, limit_labels = ax.get_legend_handles_labels()       # the limits' own lines
    ax.legend(handles + limit_handles, labels + limit_labels, loc="center left", bbox_to_anchor=(1.01, 0.5),
              fontsize=10, title="state (edge/palm)")
    shadow_axes(ax)
    ax.set_title(f"Shadows of the equivalence regions of {graph.part.name!r} (palm length "
                 f"{graph.limits.palm_length:g} m); faint: outside the device limits; dotted: catch limit")
    fig.tight_layout()
    return fig


def shadows_by_state_figure(graph: TransitionGraph) -> plt.Figure:
    """One panel per state: its shadow, boundary pieces coloured by the condition that bounds them."""
    states = graph.states
    rows = int(math.ceil(len(states) / BY_STATE_COLUMNS))
    fig, axes = plt.subplots(rows, BY_STATE_COLUMNS, figsize=(BY_STATE_WIDTH, BY_STATE_ROW_HEIGHT * rows + 0.8),
                             dpi=DPI, squeeze=False, sharex=True, sharey=True)
    colours = state_colours(states)
    for ax, state in zip(axes.flat, states):
        shadow = graph.domain_shadows[state]
        draw_shadow(ax, shadow, colours[state], 0.25, outline=False)
        for boundary in shadow.boundaries:
            _draw_boundary(ax, boundary, KIND_COLOURS[boundary.kind], 1.6)
        draw_limits(ax, graph.limits)
        ax.set_xlim(0.0, math.pi)
        ax.set_ylim(-0.5 * math.pi, 0.5 * math.pi)
        ax.set_title(f"{_state_name(state)} (normal {state.edge_normal_angle:+.3f})", fontsize=10)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(states):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("phi, rad")
    for ax in axes[:, 0]:
        ax.set_ylabel("beta, rad")
    handles = [plt.Line2D([], [], color=c, lw=2) for c in KIND_COLOURS.values()]
    fig.legend(handles, [k.name.lower().replace("_", " ") for k in KIND_COLOURS], loc="upper center", ncol=5,
               fontsize=10, title="boundary: the condition that fails beyond it")
    fig.tight_layout(rect=(0, 0, 1, 1.0 - 0.9 / (BY_STATE_ROW_HEIGHT * rows + 0.8)))
    return fig


# ----------------------------------------------------------------------------------------------
# The transition graph.

def _node_positions(states: Sequence[StateId]) -> dict[StateId, tuple[float, float]]:
    """Two columns: left-palm states at x = 0, right-palm states at x = 1, in edge order."""
    positions = {}
    for palm, x in ((Palm.LEFT, 0.0), (Palm.RIGHT, 1.0)):
        ours = sorted((s for s in states if s.palm is palm), key=lambda s: s.edge_index)
        for k, state in enumerate(ours):
            positions[state] = (x, 1.0 - (k + 0.5) / max(1, len(ours)))
    return positions


def graph_figure(graph: TransitionGraph) -> plt.Figure:
    """The transition graph: one arrow per (source, target, motion), coloured and labelled by the motion."""
    states = graph.states
    positions = _node_positions(states)
    colours = state_colours(states)
    fig, ax = plt.subplots(figsize=GRAPH_SIZE, dpi=DPI)
    ax.set_xlim(-0.35, 1.35)
    ax.set_ylim(-0.05, 1.08)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.subplots_adjust(left=0.02, right=0.98, top=0.9, bottom=0.08)
    kept: dict[tuple[StateId, StateId], set[Motion]] = defaultdict(set)
    removed: dict[tuple[StateId, StateId], set[Motion]] = defaultdict(set)
    for arc in graph.arcs:
        kept[(arc.source, arc.target)].add(arc.motion)
    for arc in graph.removed:
        removed[(arc.source, arc.target)].add(arc.motion)
    radius = 0.045
    for pair in sorted(set(kept) | set(removed), key=lambda p: (p[0].palm, p[0].edge_index, p[1].palm,
                                                               p[1].edge_index)):
        source, target = pair
        if source == target:
            continue
        if pair in kept:
            _draw_arc(ax, positions[source], positions[target], kept[pair], False, radius)
        only_removed = removed.get(pair, set()) - kept.get(pair, set())
        if only_removed:
            _draw_arc(ax, positions[source], positions[target], only_removed, True, radius,
                      extra_bend=0.1 if pair in kept else 0.0)
    for state, (x, y) in positions.items():
        ax.add_patch(plt.Circle((x, y), radius, facecolor=colours[state], edgecolor="k", lw=1.5, zorder=4,
                                alpha=0.9))
        ax.text(x, y, _state_name(state), ha="center", va="center", fontsize=10, fontweight="bold", zorder=5)
        ax.text(x + (-1.4 if x < 0.5 else 1.4) * radius, y, f"n = {state.edge_normal_angle:+.2f}", fontsize=8,
                ha="right" if x < 0.5 else "left", va="center", color="#444444")
    handles = [plt.Line2D([], [], color=MOTION_COLOURS[m], lw=2) for m in MOTION_COLOURS]
    labels = [f"{MOTION_LABELS[m]} ({m.name.lower()})" for m in MOTION_COLOURS]
    handles += [plt.Line2D([], [], color=SEVERAL_MOTIONS_COLOUR, lw=2),
                plt.Line2D([], [], color=REMOVED_COLOUR, lw=1.5, ls="--")]
    labels += ["several motions (its labels)", "removed by device limits"]
    ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=3, fontsize=10)
    ax.text(0.0, 1.04, "left palm", ha="center", fontsize=13, fontweight="bold")
    ax.text(1.0, 1.04, "right palm", ha="center", fontsize=13, fontweight="bold")
    ax.set_title(f"Transition graph of {graph.part.name!r}: {graph.summary().split(': ', 1)[1]}\n"
                 f"limits: {graph.limits.describe()}", fontsize=11)
    return fig


#: Where along an arrow (0 at the source, 1 at the target) its motion label sits.
LABEL_POSITION = 0.72


def _draw_arc(ax: plt.Axes, start: tuple[float, float], end: tuple[float, float], motions: set[Motion],
              dashed: bool, radius: float, extra_bend: float = 0.0) -> None:
    """One arrow for all ``motions`` from ``start`` to ``end``, bent to the right of its direction.

    Coloured by the motion when there is one (grey dashed when removed), labelled near
    the target with every motion, so that arrows between the same two states in opposite
    directions and their labels stay apart.
    """
    p0, p2 = np.array(start), np.array(end)
    same_column = abs(p0[0] - p2[0]) < 1e-9
    bend = (0.5 if same_column else 0.12) + extra_bend
    chord = p2 - p0
    control = 0.5 * (p0 + p2) + bend * np.array([chord[1], -chord[0]])     # matplotlib's arc3 control point
    # End on the node circles, not at their centres.
    a = p0 + radius * (control - p0) / np.linalg.norm(control - p0)
    b = p2 + radius * (control - p2) / np.linalg.norm(control - p2)
    ordered = sorted(motions)
    colour = REMOVED_COLOUR if dashed else (MOTION_COLOURS[ordered[0]] if len(ordered) == 1 else
                                            SEVERAL_MOTIONS_COLOUR)
    ax.add_patch(FancyArrowPatch(tuple(a), tuple(b), connectionstyle=f"arc3,rad={bend}", arrowstyle="-|>",
                                 mutation_scale=13, lw=1.1 if dashed else 1.5, ls="--" if dashed else "-",
                                 color=colour, shrinkA=0, shrinkB=0, zorder=2))
    control = 0.5 * (a + b) + bend * np.array([(b - a)[1], -(b - a)[0]])
    t = LABEL_POSITION
    label_at = (1 - t) ** 2 * a + 2 * t * (1 - t) * control + t ** 2 * b
    for k, motion in enumerate(ordered):       # one coloured word per motion, stacked
        offset = (k - 0.5 * (len(ordered) - 1)) * 0.022
        ax.text(label_at[0], label_at[1] + offset, MOTION_LABELS[motion], fontsize=7, ha="center", va="center",
                color="#777777" if dashed else MOTION_COLOURS[motion], fontweight="bold",
                bbox=dict(boxstyle="round,pad=0.05", fc="white", ec="none", alpha=0.8), zorder=3)


# ----------------------------------------------------------------------------------------------
# Command line.

def write_figures(part: Part, out_dir: str | Path, phi: float = DEFAULT_PHI, beta: float = DEFAULT_BETA,
                  limits: DeviceLimits | None = None, which: Sequence[str] = FIGURES) -> list[Path]:
    """Write the figures named in ``which`` to ``out_dir``; returns the files written."""
    unknown = sorted(set(which) - set(FIGURES))
    if unknown:
        raise ValueError(f"unknown figure(s) {', '.join(unknown)}; choose from {', '.join(FIGURES)}")
    if not 0.0 < phi < math.pi:
        raise ValueError(f"phi must be in (0, pi) rad, got {phi}")
    if not -0.5 * math.pi <= beta <= 0.5 * math.pi:      # beyond, no cone catches a part: an empty figure
        raise ValueError(f"beta must be in [-pi/2, pi/2] rad, got {beta}")
    limits = DeviceLimits() if limits is None else limits
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig: plt.Figure, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        written.append(path)

    if "energy" in which:
        save(energy_figure(part, phi, beta, limits.palm_length), "energy.png")
    if "surface" in which:
        save(surface_figure(part, phi, beta, limits.palm_length), "surface.png")
    if "shadows" in which or "graph" in which:
        graph = build_transition_graph(part, limits)
        if "shadows" in which:
            save(shadows_figure(graph), "shadows.png")
            save(shadows_by_state_figure(graph), "shadows_by_state.png")
        if "graph" in which:
            save(graph_figure(graph), "graph.png")
    return written


def cli_main(argv: Sequence[str]) -> int:
    """``cone-manipulator figures (--part NAME | --polygon P | --part-file F) --out DIR [--phi PHI] ...``."""
    parser = argparse.ArgumentParser(prog="cone-manipulator figures",
                                     description="Write PNG figures of a part's energy, shadows and transition graph.")
    add_part_arguments(parser)
    parser.add_argument("--out", required=True, help="directory to write the PNG files to")
    parser.add_argument("--phi", type=float, default=DEFAULT_PHI, help="opening of the energy figures, rad")
    parser.add_argument("--beta", type=float, default=DEFAULT_BETA, help="tilt of the energy figures, rad")
    parser.add_argument("--params", type=Path, default=None,
                        help="params file of the device limits (default config/cone_manipulator.yaml, as plan uses)")
    parser.add_argument("--palm-length", type=float, default=None, help="palm length, m (default from the params file)")
    parser.add_argument("--only", default=",".join(FIGURES),
                        help=f"comma-separated figures to write (default all: {','.join(FIGURES)})")
    args = parser.parse_args(list(argv))
    try:
        part = part_from_arguments(args)
        settings = PlannerSettings.from_params_file(args.params or default_params_file())
        if args.palm_length is not None:
            settings = settings.with_palm_length(args.palm_length)
        limits = settings.limits
        which = [name.strip() for name in args.only.split(",") if name.strip()]
        written = write_figures(part, args.out, args.phi, args.beta, limits, which)
    except (InvalidPartError, ValueError, OSError) as exc:
        print(f"cone-manipulator figures: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0
