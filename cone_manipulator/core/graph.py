"""Transition arcs between equivalence regions, device limits, and the transition graph.

Leaving a state's shadow across a boundary by one joint motion (tilt beta up or down,
open or close phi) makes the part fall into another state, drop out of the cone, or
lose a palm contact. For every piece of every shadow's boundary and every motion that
crosses it, :func:`build_transition_graph` records that outcome as a
:class:`TransitionArc`, over the interval of the other joint in which it does not
change.

How an arc is evaluated (as the conformance vectors' exits are): at a boundary point,
the joint that moves is pushed :data:`DEFAULT_OVERSHOOT` past the boundary, the part is
released at rest in the old state's flush orientation there, and the quasi-static fall
(:func:`mechanics.release_from_state`) gives the outcome, target and energy margin; whether
that fall crosses the hinge is judged at the boundary itself (:data:`HINGE_PROBE` past it),
where the motion leaves the shadow and the fall starts, in the sense the boundary's slope
turns the part (see :meth:`_Paths.falls`). Along a boundary piece the outcome
(and target, hinge crossing, device-limit status) changes only at events known in closed
form (see :class:`_ArcFinder`): the piece is sampled on a grid, the events are tested on
either side, a change no event explains is k-sectioned to :data:`SPLIT_TOLERANCE` (a path
with many more of those at once, :data:`MAX_SPLIT_CHANGES`, has an outcome that flips at
random, which no k-section can locate: the build raises
RuntimeError). The energy margin's smallest and largest values along an arc are found from
those samples, both sides of every event (the margin can jump there) and
a short refinement about the best sample of every smooth piece between events (the best
sample of the whole arc can lie in another piece than the extreme).

Performance: all boundary paths of a part (80 to 250 for a library part) are processed
together (a larger part's in batches of :data:`ARC_BATCH_PATHS`: 64 hull vertices have
about 16,000), stage by stage: the grids of all paths,
the events of all paths on one fine grid, all event roots in one vectorised root search
(guarded secant steps), the falls of a stage in one :func:`mechanics.falls` call over
every release point, every margin search advanced one step per round (Brent's parabolic
steps, done when the vertex and the bracket's ends are within :data:`MARGIN_TOLERANCE` and twice that
of the best point). Nothing is evaluated twice:
the arcs' end points are their samples' release points, the middles of runs of two samples are
evaluated in the fall call of the event probes, a later event pass searches only the brackets it
has not searched before, a pass that added no samples updates no reach. A library part's graph
takes 5 to 16 vectorised fall calls over 1,400 to 4,500 release points, 5 to 8 rounds of event
root search per pass (the kink slopes jump at the support switches of kinks in reach: those
brackets are k-sectioned) and 5 or 6 for the squeeze arcs' middles (a smooth search: the secant pair and the
k-section points every round, the guard shrinking with the secant's convergence); what remains is the
falls' cost per release point (a large batch evaluates U only in a window of kinks about each
start, :data:`mechanics.FALL_WINDOW`, and a part with many edges finds those kinks without placing
all of them, ``mechanics.palm_kinks``; so does :func:`_kinks_in_reach`), the slopes of the kinks in
reach on the event grid (slopes only, the trigonometry once per grid point:
``mechanics.kink_slopes(..., points)``, in chunks whose temporaries stay in the cache), and the
stages' call overhead: 10,000 to 17,000 Python calls and as many calls into numpy per build (a
fifth to a third of them building the shadows, an eighth in the root searches). The number of arcs
grows with the square of the hull's vertex count;
a fall's cost with the number of kinks it passes (all of them, a whole turn, for the long
falls of a nearly round part), and the event grid's with the kinks in reach of each path
(timings: README.md, from ``bench/bench_graph.py``).

Arcs are computed on the shadows over the whole joint domain (found in one vectorised
pass with the shadows within the limits, :func:`regions.compute_shadows_in_boxes`);
device limits then remove arcs (kept, with the reason, in
:attr:`TransitionGraph.removed`): an arc whose release point lies outside the limits'
phi or beta range, and, with ``forbid_hinge_crossing``, a fall during which the part
slides over the hinge from one palm to the other, as the fall from the boundary does (a
squeeze's release point lies the overshoot beyond, across which a corner arc, below, can
open or close). Drops and unsupported outcomes are no arcs of the graph; they are kept in
:attr:`TransitionGraph.failures`.

Hinge crossing, geometrically: a hull vertex v passes through the hinge point (s = 0)
from one palm to the other. While the part touches both palm lines, v touches both
exactly when v is the support point of both, which happens on an interval of
orientations (a "corner arc") when the cone is wider than the part's interior angle at
v: from the flush orientation of the edge after v on the right palm to that of the edge
before v on the left palm (between those two kinks; none lies inside it). The fall
crosses the hinge when it traverses a corner arc: v arrives in the corner on one palm,
the part pivots about the hinge, and v leaves on the other palm.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Iterable, Iterator, Mapping, NamedTuple

import networkx as nx
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import mechanics
from .conventions import Palm, StateId, catch_limit, flush_psi, flush_psis
from .part import Part
from .regions import (BETA_DOMAIN, CURVE_KIND_CODES, PHI_DOMAIN, ROOT_TOLERANCE, BoundaryCurve, BoundaryKind,
                      CurveTable, PhiBoundary, Shadow, Side, compute_shadows_in_boxes, concatenated_grids,
                      solve_brackets, states_palm_limit_openings, support_switch_openings)

#: How far past a boundary (rad of the moving joint) an arc is evaluated. Small enough that
#: the outcome is the one at the boundary itself (except within this of a split point), far
#: above the boundaries' 1e-12 accuracy and the mechanics' 1e-9 kink snapping. The planner
#: chooses its own, larger overshoot for execution.
DEFAULT_OVERSHOOT = 1e-4

#: Largest spacing (rad of the boundary's parameter) of the samples along a boundary.
ARC_SAMPLE_SPACING = 0.2

#: Fewest samples along one boundary piece.
ARC_MIN_SAMPLES = 3

#: Split points between arcs are located to this (rad of the boundary's parameter).
SPLIT_TOLERANCE = 1e-9

#: How far past a boundary (rad of the moving joint) the hinge crossing of a fall is judged: the limit of the
#: falls from the boundary, where the motion leaves the shadow and the part starts to fall (a corner arc that
#: opens at a boundary's own phi is traversed). Above the boundaries' 1e-12 accuracy, below EVENT_PROBE.
HINGE_PROBE = 1e-10

#: Arcs start and end this far (rad) inside their boundary piece: at the piece's ends the
#: placement can be a double flush (two kinks of U merge), where the fall is degenerate.
PATH_END_INSET = 1e-8


class Motion(enum.IntEnum):
    """Joint motions; the values match ``PlanStep`` / ``TransitionArc`` constants."""

    TILT_UP = 0        # increase beta (joint "tilt")
    TILT_DOWN = 1      # decrease beta
    OPEN = 2           # increase phi (joint "hinge")
    CLOSE = 3          # decrease phi
    STABLE_MOVE = 4    # a motion inside a shadow (no transition)

    @property
    def mirrored(self) -> "Motion":
        """The motion in the part mirrored in x (beta -> -beta): TILT_UP <-> TILT_DOWN."""
        swap = {Motion.TILT_UP: Motion.TILT_DOWN, Motion.TILT_DOWN: Motion.TILT_UP}
        return swap.get(self, self)

    @property
    def is_tilt(self) -> bool:
        """True for TILT_UP and TILT_DOWN (beta moves, phi is the other joint)."""
        return self in (Motion.TILT_UP, Motion.TILT_DOWN)


class ArcOutcome(enum.Enum):
    """What happens just past a boundary."""

    FALL = "fall"                  # the part falls into a stable target state
    DROP = "drop"                  # condition 1 fails: the part leaves the cone
    UNSUPPORTED = "unsupported"    # a contact beyond a palm's end, at the start or in the fall's target


# ----------------------------------------------------------------------------------------------
# Device limits.

@dataclass(frozen=True)
class DeviceLimits:
    """Limits of the manipulator's joints and palms (SI units, radians).

    Attributes:
        phi_min: smallest hinge opening. 0.5 rad as in the paper's physical plans (a
            narrower cone wedges the part deep between the palms).
        phi_max: largest opening, pi - 0.2. Near pi the palms are almost one flat surface:
            the catch limit pi/2 - phi/2 leaves less than 0.1 rad of tilt either way, and
            a real hinge cannot open fully flat.
        beta_min, beta_max: tilt range, +-1.5 rad (the conformance vectors' range). With
            phi >= 0.5 the catch limit |beta| < pi/2 - phi/2 <= 1.32 binds first; the tilt
            range matters for other phi limits or a smaller tilt actuator.
        palm_length: length of each palm from the hinge, 0.25 m: several lengths of the
            library's parts (2 to 7 cm); condition 3 binds only in narrow cones.
        forbid_hinge_crossing: forbid falls in which the part slides over the hinge from
            one palm to the other (as the paper's physical plans did).
    """

    phi_min: float = 0.5
    phi_max: float = math.pi - 0.2
    beta_min: float = -1.5
    beta_max: float = 1.5
    palm_length: float = 0.25
    forbid_hinge_crossing: bool = True

    def __post_init__(self) -> None:
        for name in ("phi_min", "phi_max", "beta_min", "beta_max", "palm_length"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"device limit {name} must be a number, got {value!r}")
            if math.isnan(value) or (math.isinf(value) and name != "palm_length"):
                raise ValueError(f"device limit {name} must be finite, got {value!r}")
        if not 0.0 < self.phi_min < self.phi_max < math.pi:
            raise ValueError(f"device limits need 0 < phi_min < phi_max < pi (rad), got phi_min={self.phi_min}, "
                             f"phi_max={self.phi_max}")
        if not -0.5 * math.pi <= self.beta_min < self.beta_max <= 0.5 * math.pi:
            raise ValueError(f"device limits need -pi/2 <= beta_min < beta_max <= pi/2 (rad; beyond that no cone "
                             f"catches a part), got beta_min={self.beta_min}, beta_max={self.beta_max}")
        if not self.palm_length > 0.0:
            raise ValueError(f"device limit palm_length must be positive (m), got {self.palm_length}")
        if not isinstance(self.forbid_hinge_crossing, (bool, np.bool_)):
            raise ValueError(f"device limit forbid_hinge_crossing must be true or false, "
                             f"got {self.forbid_hinge_crossing!r}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "DeviceLimits":
        """Limits from a mapping (e.g. a YAML section); missing keys take the defaults.

        Raises:
            ValueError: an unknown key, or a value that is not a valid limit.
        """
        if not isinstance(values, Mapping):
            raise ValueError(f"device limits must be a mapping of name -> value, got {type(values).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown device limit(s) {', '.join(map(str, unknown))}; "
                             f"known: {', '.join(sorted(names))}")
        converted = {}
        for name, value in values.items():
            if name == "forbid_hinge_crossing" or isinstance(value, bool):
                converted[name] = value
                continue
            try:
                converted[name] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"device limit {name} must be a number, got {value!r}") from None
        return cls(**converted)

    def to_mapping(self) -> dict[str, float | bool]:
        """The limits as a plain mapping (the inverse of :meth:`from_mapping`)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def contains(self, phi: ArrayLike, beta: ArrayLike) -> bool | NDArray[np.bool_]:
        """True where (phi, beta) is within the joint limits (vectorised)."""
        return (np.greater_equal(phi, self.phi_min) & np.less_equal(phi, self.phi_max)
                & np.greater_equal(beta, self.beta_min) & np.less_equal(beta, self.beta_max))

    def violation(self, phi: float, beta: float) -> str:
        """Which joint limit (phi, beta) violates, as text ('' when none)."""
        reasons = []
        if phi < self.phi_min:
            reasons.append(f"phi {phi:.4f} below phi_min {self.phi_min:.4f}")
        if phi > self.phi_max:
            reasons.append(f"phi {phi:.4f} above phi_max {self.phi_max:.4f}")
        if beta < self.beta_min:
            reasons.append(f"beta {beta:.4f} below beta_min {self.beta_min:.4f}")
        if beta > self.beta_max:
            reasons.append(f"beta {beta:.4f} above beta_max {self.beta_max:.4f}")
        return "; ".join(reasons)

    def describe(self) -> str:
        """One-line summary, e.g. for error messages."""
        return (f"phi in [{self.phi_min:.3f}, {self.phi_max:.3f}], beta in [{self.beta_min:.3f}, "
                f"{self.beta_max:.3f}] rad, palm length {self.palm_length:g} m, hinge crossing "
                f"{'forbidden' if self.forbid_hinge_crossing else 'allowed'}")


#: Why an arc is removed when its fall crosses the hinge.
HINGE_CROSSING_REASON = "the part slides over the hinge from one palm to the other"


# ----------------------------------------------------------------------------------------------
# Hinge crossing.

def corner_arcs(part: Part, phi: ArrayLike,
                vertices: ArrayLike | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Orientation intervals in which one hull vertex touches both palm lines (it sits in the hinge).

    Returns ``(psi_start, length)``, each of shape ``phi.shape + (vertex_count,)``: vertex ``i``
    (between edges i-1 and i) is the support point of both palms for psi in [psi_start,
    psi_start + length], from the flush orientation of edge i on the right palm to that of
    edge i-1 on the left palm. It exists (length > 0) where the cone's opening exceeds the
    part's interior angle at the vertex. With ``vertices`` (hull vertex indices), of those alone.
    """
    phi = np.asarray(phi, dtype=float)[..., None]
    alpha, exterior = part.edge_normal_angles, part.vertex_turns
    if vertices is not None:
        alpha, exterior = alpha[vertices], exterior[vertices]
    return flush_psi(alpha, Palm.RIGHT, phi), exterior - (math.pi - phi)


def falls_cross_hinge(part: Part, phi: ArrayLike, psi_start: ArrayLike, psi_target: ArrayLike,
                      direction: ArrayLike) -> NDArray[np.bool_]:
    """True where a fall from ``psi_start`` to ``psi_target`` (sense ``direction``) traverses a corner arc.

    Vectorised, broadcast over the arguments; see :func:`corner_arcs`.
    """
    phi, psi_start, psi_target, direction = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (
        phi, psi_start, psi_target, direction)))
    crosses = np.zeros(phi.shape, dtype=bool)
    # Only where the cone is wider than the sharpest corner is there a corner arc, and only at the vertices
    # sharper than the widest of those openings (a corner arc's length grows with phi).
    exterior = part.vertex_turns
    sharpest = int(np.argmax(exterior))
    rows = exterior[sharpest] - (math.pi - phi) > 0.0
    if not rows.any():
        return crosses
    phi, psi_start, psi_target, direction = phi[rows], psi_start[rows], psi_target[rows], direction[rows]
    start, length = corner_arcs(part, phi, np.flatnonzero(exterior - (math.pi - phi.max()) > 0.0))
    psi_start, psi_target, direction = psi_start[..., None], psi_target[..., None], direction[..., None]
    two_pi = 2.0 * math.pi
    extent = np.mod((psi_target - psi_start) * direction, two_pi)
    begin = np.mod(np.where(direction > 0, start - psi_start, psi_start - (start + length)), two_pi)
    begin = np.where(begin > two_pi - 1e-9, 0.0, begin)
    crosses[rows] = np.any((length > 0.0) & (begin + length <= extent + 1e-9), axis=-1)
    return crosses


# ----------------------------------------------------------------------------------------------
# Arcs.

@dataclass(frozen=True, eq=False)
class BoundaryPath:
    """A piece of a shadow's boundary crossed by one motion, with a parameter u along it.

    For a curve ``beta = f(phi)`` u is phi; for a vertical boundary u is beta. ``motion``
    leaves the shadow across it; for a squeeze across a curve the curve is monotone on
    [u_start, u_end].
    """

    part: Part
    source: StateId
    boundary: BoundaryCurve | PhiBoundary
    motion: Motion
    u_start: float
    u_end: float

    def points(self, u: ArrayLike) -> tuple[NDArray, NDArray]:
        """Boundary points (phi, beta) at parameters u (vectorised)."""
        u = np.asarray(u, dtype=float)
        if isinstance(self.boundary, PhiBoundary):
            return np.full(u.shape, self.boundary.phi), u
        return u, self.boundary.beta(u)

    def release_points(self, u: ArrayLike, overshoot: float) -> tuple[NDArray, NDArray]:
        """The points ``overshoot`` past the boundary points at u, in the motion's direction (vectorised)."""
        phi, beta = self.points(u)
        step = overshoot if self.motion in (Motion.TILT_UP, Motion.OPEN) else -overshoot
        return (phi, beta + step) if self.motion.is_tilt else (phi + step, beta)

    def point(self, u: float) -> tuple[float, float]:
        """The boundary point (phi, beta) at parameter u."""
        phi, beta = self.points(np.array([u]))
        return float(phi[0]), float(beta[0])

    def release_point(self, u: float, overshoot: float) -> tuple[float, float]:
        """The point ``overshoot`` past the boundary point at u, in the motion's direction."""
        phi, beta = self.release_points(np.array([u]), overshoot)
        return float(phi[0]), float(beta[0])

    def parameter(self, other_joint: float) -> float:
        """The u at which the other joint (phi for a tilt, beta for a squeeze) has the given value."""
        if self.motion.is_tilt or isinstance(self.boundary, PhiBoundary):
            return float(other_joint)
        curve = self.boundary
        ends = curve.beta(np.array([self.u_start, self.u_end]))
        if not min(ends) - 1e-12 <= other_joint <= max(ends) + 1e-12:
            raise ValueError(f"beta {other_joint} is outside this boundary's range [{min(ends)}, {max(ends)}]")
        root = solve_brackets(lambda x, _: curve.beta(x) - other_joint, [self.u_start], [self.u_end])
        return float(root[0])


@dataclass(frozen=True, eq=False)
class TransitionArc:
    """Leaving ``source``'s shadow across one boundary piece by one motion.

    Attributes:
        source: the state left.
        motion: the joint motion (TILT_UP / TILT_DOWN move beta; OPEN / CLOSE move phi).
        boundary: the condition that fails past the boundary.
        interval: the other joint's interval (phi for a tilt, beta for a squeeze) over which
            the arc holds, rad, ascending.
        boundary_value: the moving joint's value at the boundary at the middle of ``interval``.
        outcome: FALL, DROP or UNSUPPORTED.
        target: the state fallen into (for UNSUPPORTED, the off-palm target of a fall, if any).
        margin_min, margin_max: smallest and largest energy margin of the fall along the
            interval (including its ends), m; None when there is no fall.
        crosses_hinge: the fall slides the part over the hinge from one palm to the other (the fall
            from the boundary, :data:`HINGE_PROBE` past it, in the sense the boundary's slope turns
            the part: not judged at the release point).
        removed_reason: why device limits remove the arc ('' when they do not).
        overshoot: how far past the boundary the arc was evaluated, rad.
        palm_length: the palm length it was evaluated with, m.
        path: the boundary piece, with the parameter u along it.
        u_range: the arc's part of the path, in its parameter.
    """

    source: StateId
    motion: Motion
    boundary: BoundaryKind
    interval: tuple[float, float]
    boundary_value: float
    outcome: ArcOutcome
    target: StateId | None
    margin_min: float | None
    margin_max: float | None
    crosses_hinge: bool
    removed_reason: str
    overshoot: float
    palm_length: float
    path: BoundaryPath = field(repr=False)
    u_range: tuple[float, float] = field(repr=False)

    @property
    def removed(self) -> bool:
        """True when device limits remove the arc from the graph."""
        return bool(self.removed_reason)

    @property
    def is_transition(self) -> bool:
        """True for a fall into a stable target that the limits allow (an arc of the graph)."""
        return self.outcome is ArcOutcome.FALL and not self.removed

    def boundary_point(self, other_joint: float) -> tuple[float, float]:
        """The boundary point (phi, beta) at the other joint's value ``other_joint``."""
        return self.path.point(self.path.parameter(other_joint))

    def release_point(self, other_joint: float, overshoot: float | None = None) -> tuple[float, float]:
        """The point past the boundary (default: the arc's own overshoot) at ``other_joint``."""
        return self.path.release_point(self.path.parameter(other_joint),
                                       self.overshoot if overshoot is None else overshoot)

    def fall_at(self, other_joint: float, palm_length: float | None = None,
                overshoot: float | None = None) -> mechanics.FallResult:
        """:func:`mechanics.release_from_state` at the release point at ``other_joint``.

        Defaults: the arc's own palm length and overshoot.
        """
        phi, beta = self.release_point(other_joint, overshoot)
        return mechanics.release_from_state(self.path.part, self.source, phi, beta,
                                            self.palm_length if palm_length is None else palm_length)

    def margin_at(self, other_joint: float, palm_length: float | None = None,
                  overshoot: float | None = None) -> float | None:
        """The fall's energy margin (m) at ``other_joint`` (None when the part does not fall there)."""
        return self.fall_at(other_joint, palm_length, overshoot).energy_margin

    def describe(self) -> str:
        """One-line summary."""
        joint = "phi" if self.motion.is_tilt else "beta"
        target = self.target.label if self.target is not None else "-"
        text = (f"{self.source.label} --{self.motion.name}--> {target} [{self.outcome.value}] across "
                f"{self.boundary.name} for {joint} in [{self.interval[0]:.4f}, {self.interval[1]:.4f}]")
        if self.margin_min is not None:
            text += f", margin [{self.margin_min:.2e}, {self.margin_max:.2e}] m"
        return text + (f" REMOVED: {self.removed_reason}" if self.removed else "")



def boundary_paths(shadows: Iterable[Shadow]) -> list[BoundaryPath]:
    """Every (boundary piece, motion) pair that leaves the shadows (not across DEVICE_LIMIT boundaries).

    Tilts cross every lower / upper curve; opening crosses the parts of an upper curve
    that fall with phi and of a lower curve that rise, closing the others; vertical
    boundaries are crossed by opening (at the high-phi end) or closing (at the low end).
    Shadow by shadow, in order.
    """
    shadows = list(shadows)
    curves = [curve for shadow in shadows for curve in shadow.curves if curve.kind is not BoundaryKind.DEVICE_LIMIT]
    pieces = iter(_monotone_pieces(curves))
    paths = []
    for shadow in shadows:
        for curve in shadow.curves:
            if curve.kind is BoundaryKind.DEVICE_LIMIT:
                continue
            tilt = Motion.TILT_UP if curve.side is Side.UPPER else Motion.TILT_DOWN
            paths.append(BoundaryPath(shadow.part, shadow.state, curve, tilt, curve.phi_start, curve.phi_end))
            for start, end, increasing in next(pieces):
                opens = (curve.side is Side.UPPER) != increasing
                paths.append(BoundaryPath(shadow.part, shadow.state, curve, Motion.OPEN if opens else Motion.CLOSE,
                                          start, end))
        for vertical in shadow.phi_boundaries:
            if vertical.kind is BoundaryKind.DEVICE_LIMIT:
                continue
            motion = Motion.OPEN if vertical.side is Side.PHI_HIGH else Motion.CLOSE
            paths.append(BoundaryPath(shadow.part, shadow.state, vertical, motion, vertical.beta_start,
                                      vertical.beta_end))
    return paths


#: Spacing (rad of phi) of the samples that bracket a boundary curve's extrema.
EXTREMUM_SAMPLE_SPACING = 0.02

#: Step (rad) of the central differences whose zeros are a curve's extrema.
_DERIVATIVE_STEP = 1e-6

#: Points per round of :func:`_section_roots` in a bracket on which secant steps failed (a jump, or a kink
#: near the root): its k-section narrows it 16-fold per round.
ROOT_SECTIONS = 15

#: Half-width of the guard interval about a secant estimate in :func:`_section_roots` (fraction of the bracket).
SECANT_GUARD = 0.01


def _section_roots(func: Callable[[NDArray, NDArray], NDArray], low: NDArray, high: NDArray, f_low: NDArray,
                   f_high: NDArray, tolerance: float, smooth: bool = False) -> NDArray[np.float64]:
    """Roots of a family of functions, one per bracket [low[k], high[k]] over which it changes sign (vectorised).

    ``func(x, index)`` gives the functions of brackets ``index`` at ``x``; ``f_low``,
    ``f_high`` are their values at the brackets' ends. Each round evaluates a few interior
    points of every bracket still wider than ``tolerance`` and keeps the first part over
    which the sign changes; the root is the middle of the last part (so always a point of
    the bracket, never NaN). The points: c -+ :data:`SECANT_GUARD` times the width about
    the secant (regula falsi) estimate c; where the function is smooth the root lies
    between them, so the bracket narrows 50-fold and more per round (the secant converges
    superlinearly). A bracket that narrowed less than 8-fold (a jump, as an event
    function's at a support switch, or a kink) is k-sectioned from then on
    (:data:`ROOT_SECTIONS` points). Every round is one vectorised evaluation of all
    brackets, so the rounds are what counts.

    ``smooth`` (the functions have no jumps, e.g. a boundary curve's beta): every round
    evaluates both the secant pair and the k-section points of every bracket, and the guard
    shrinks with the secant's convergence (the estimate's error is taken as
    :data:`SECANT_SAFETY` times the last correction scaled by the bracket's shrinking squared):
    the bracket narrows at least 16-fold a round, and about quadratically once the secant holds.
    """
    a, b = np.array(low, dtype=float), np.array(high, dtype=float)
    fa, fb = np.array(f_low, dtype=float), np.array(f_high, dtype=float)
    sign = np.sign(fa)
    sections = np.arange(1, ROOT_SECTIONS + 1) / (ROOT_SECTIONS + 1)
    if smooth:
        return _smooth_roots(func, a, b, fa, fb, sign, sections, tolerance)
    sectioned = np.zeros(a.size, dtype=bool)
    while True:
        live = np.flatnonzero(b - a > tolerance)
        if live.size == 0:
            return 0.5 * (a + b)
        secant, section = live[~sectioned[live]], live[sectioned[live]]
        groups, points = [], []          # (only the groups that have brackets: each costs a few dozen numpy calls)
        if secant.size:
            low, high = a[secant], b[secant]
            width = high - low
            with np.errstate(divide="ignore", invalid="ignore"):
                c = low - fa[secant] * width / (fb[secant] - fa[secant])
            guard = np.maximum(0.25 * tolerance, SECANT_GUARD * width)
            c = np.clip(np.where(np.isfinite(c), c, low + 0.5 * width), low + guard, high - guard)
            groups.append(secant)
            points.append(np.stack([c - guard, c + guard], 1))
        if section.size:
            groups.append(section)
            points.append(a[section, None] + (b - a)[section, None] * sections)
        if len(groups) == 1:
            values = [func(points[0].ravel(), np.repeat(groups[0], points[0].shape[1]))]
        else:
            values = np.split(func(np.concatenate([x.ravel() for x in points]),
                                   np.concatenate([np.repeat(group, x.shape[1]) for group, x in zip(groups, points)])),
                              [points[0].size])
        for group, x, value in zip(groups, points, values):
            width = b[group] - a[group]
            _narrow_brackets(a, b, fa, fb, sign, group, x, value.reshape(x.shape))
            sectioned[group] |= b[group] - a[group] > width / 8.0


def _narrow_brackets(a: NDArray, b: NDArray, fa: NDArray, fb: NDArray, sign: NDArray, group: NDArray, x: NDArray,
                     value: NDArray) -> None:
    """Narrow brackets ``group`` (in place) to the first sign change among their points ``x`` (rows, increasing).

    ``value`` holds the functions at ``x``; a bracket whose points show no change keeps its high end and moves
    its low end to the last point.
    """
    change = np.sign(value) != sign[group, None]
    first = np.argmax(change, axis=1)
    rows = np.arange(group.size)
    found = change[rows, first]
    before = np.maximum(first - 1, 0)
    moves = ~found | (first > 0)
    a[group] = np.where(found, np.where(first > 0, x[rows, before], a[group]), x[:, -1])
    fa[group] = np.where(moves, np.where(found, value[rows, before], value[:, -1]), fa[group])
    b[group] = np.where(found, x[rows, first], b[group])
    fb[group] = np.where(found, value[rows, first], fb[group])


#: Safety factor on the estimated error of a secant estimate in :func:`_section_roots` with ``smooth``.
SECANT_SAFETY = 10.0


def _smooth_roots(func: Callable[[NDArray, NDArray], NDArray], a: NDArray, b: NDArray, fa: NDArray, fb: NDArray,
                  sign: NDArray, sections: NDArray, tolerance: float) -> NDArray[np.float64]:
    """:func:`_section_roots` of smooth functions (``smooth``): secant pair and k-section points every round."""
    estimate, estimated_width = np.full(a.size, np.nan), np.full(a.size, np.nan)
    while True:
        live = np.flatnonzero(b - a > tolerance)
        if live.size == 0:
            return 0.5 * (a + b)
        low, high = a[live], b[live]
        width = high - low
        with np.errstate(divide="ignore", invalid="ignore"):
            c = low - fa[live] * width / (fb[live] - fa[live])
        c = np.where(np.isfinite(c), c, low + 0.5 * width)
        # The last estimate's error is about its distance from this one; this one's smaller by the squared ratio
        # of the brackets it was made from (the secant's error grows with the bracket's width squared).
        error = SECANT_SAFETY * np.abs(c - estimate[live]) * (width / estimated_width[live]) ** 2
        guard = np.maximum(0.25 * tolerance, np.fmin(SECANT_GUARD * width, error))
        estimate[live], estimated_width[live] = c, width
        c = np.clip(c, low + guard, high - guard)
        x = np.sort(np.concatenate([np.stack([c - guard, c + guard], 1), low[:, None] + width[:, None] * sections],
                                   axis=1), axis=1)
        _narrow_brackets(a, b, fa, fb, sign, live, x, func(x.ravel(), np.repeat(live, x.shape[1])).reshape(x.shape))


def _monotone_pieces(curves: list[BoundaryCurve]) -> list[list[tuple[float, float, bool]]]:
    """Split boundary curves where they turn: (phi_start, phi_end, increasing) pieces of each (all together).

    The turns are the zeros of a curve's derivative (central differences of its closed
    form), bracketed on a grid that includes the curve's ends.
    """
    if not curves:
        return []
    table = _Curves(curves)
    start, end = np.array([c.phi_start for c in curves]), np.array([c.phi_end for c in curves])
    step = np.minimum(_DERIVATIVE_STEP, 0.25 * (end - start))

    def slope(x: NDArray, index: NDArray) -> NDArray:
        x = np.clip(x, start[index] + step[index], end[index] - step[index])
        ahead, behind = np.split(table.betas(np.tile(index, 2), np.concatenate([x + step[index], x - step[index]])), 2)
        return ahead - behind

    counts = np.maximum(9, np.ceil((end - start) / EXTREMUM_SAMPLE_SPACING).astype(int) + 1)
    index, phi = concatenated_grids(np.arange(len(curves)), start, end, counts)
    slopes = slope(phi, index)
    rising = slopes > 0.0
    turns = np.flatnonzero((index[:-1] == index[1:]) & (rising[:-1] != rising[1:]))
    turning = index[turns]
    extrema = solve_brackets(lambda x, k: slope(x, turning[k]), phi[turns], phi[turns + 1], tolerance=1e-10,
                             f_lower=slopes[turns], f_upper=slopes[turns + 1])
    firsts = np.cumsum(counts) - counts
    result = []
    for k, curve in enumerate(curves):
        if curve.kind is BoundaryKind.CATCH:       # -(pi/2 - phi/2) rises, +(pi/2 - phi/2) falls
            result.append([(curve.phi_start, curve.phi_end, curve.side is Side.LOWER)])
            continue
        mine = turning == k
        cuts = [curve.phi_start, *extrema[mine].tolist(), curve.phi_end]
        directions = [bool(rising[firsts[k]]), *(bool(rising[t + 1]) for t in turns[mine])]
        result.append([(a, b, up) for a, b, up in zip(cuts[:-1], cuts[1:], directions) if b - a > SPLIT_TOLERANCE])
    return result


class _Curves:
    """Boundary curves as arrays, evaluated together from their constants (:class:`regions.CurveTable`, made once).

    None stands for a vertical boundary (not evaluated).
    """

    def __init__(self, curves: list[BoundaryCurve | None]) -> None:
        known = next((c for c in curves if c is not None), None)
        self.table: CurveTable | None = None
        if known is None:
            return
        states = {s: k for k, s in enumerate(mechanics.all_states(known.part))}
        span = np.array([(0.0, math.pi) if c is None else c.span for c in curves]).reshape(-1, 2)
        self.table = CurveTable.of(
            known.part, np.array([0 if c is None else states[c.state] for c in curves], dtype=np.intp),
            np.array([0 if c is None else CURVE_KIND_CODES[c.kind] for c in curves], dtype=np.intp),
            np.array([c is not None and c.side is Side.UPPER for c in curves]), span[:, 0], span[:, 1],
            np.array([0 if c is None else c.other_vertex for c in curves], dtype=np.intp),
            np.array([0.0 if c is None else c.level for c in curves]))

    def betas(self, index: NDArray, phi: NDArray) -> NDArray:
        """Curves ``index``'s beta at ``phi`` (elementwise; see :meth:`BoundaryCurve.beta`)."""
        return self.table.select(index).betas(phi)


#: Runs of one outcome narrower than this (rad of the path parameter) are slivers at a
#: degenerate placement (a probe right at an event) and are left out.
MIN_ARC_WIDTH = 1e-7

#: Most passes of finding events and sampling them (a pass can reveal new targets and kinks).
EVENT_PASSES = 3

#: Spacing (rad of the path parameter) of the fine grid on which events along a path are bracketed.
EVENT_SAMPLE_SPACING = 0.01

#: An event is tested this far (rad of the path parameter) on either side: more than the
#: 1e-9 within which the mechanics merges coinciding kinks (at a support switch the
#: placement is a double flush and the outcome right at the event is degenerate).
EVENT_PROBE = 5e-9

#: Points sampled per round inside each change that no event explains (k-section to SPLIT_TOLERANCE).
SPLIT_SECTIONS = 15

#: Most changes that no event explains on one path in one round of the k-section, besides two per hull vertex
#: (the part's kinks). The outcome changes only at events, so there are few (at most 2 on a path in 467 builds of
#: library and random parts, 3 to 12 vertices, palms 1 to 10 cm and as long as their edges; 4, 5 and 7 for 32,
#: 48 and 64 vertices); far more is an outcome that flips at random from sample to sample (arithmetic that
#: cannot resolve it), whose brackets the k-section would multiply up to 16-fold a round (until memory runs
#: out): the build stops with an error instead.
MAX_SPLIT_CHANGES = 64

#: Most falls spent on refining one extreme of an arc's energy margin (per search phase).
MARGIN_REFINEMENT_STEPS = 12

#: An extreme of the margin is located to this (rad of the path parameter).
MARGIN_TOLERANCE = 1e-6

#: A margin search whose three best points (after two steps) agree to this fraction is done: the margin is
#: flat there (e.g. the start and the next maximum move together), to rounding.
MARGIN_FLAT = 1e-12

_GOLDEN = 0.381966

# Outcome codes of a sample: those of mechanics.FallBatch (BATCH_OUTCOMES), and a release point outside 0 < phi < pi.
_DROP, _UNSUPPORTED, _REST, _FALL = (mechanics.BATCH_OUTCOMES.index(name) for name in (
    mechanics.OUTCOME_DROP, mechanics.OUTCOME_UNSUPPORTED, mechanics.OUTCOME_REST, mechanics.OUTCOME_FALL))
_OUTSIDE = len(mechanics.BATCH_OUTCOMES)
_OUTCOME_CODES = _OUTSIDE + 1

# Rows of event functions: the device's beta limits, the catch limit (both signs), then U's
# left and right slope at the flush orientation of state k: rows _SLOPE_ROWS + 2k and + 2k + 1.
_BETA_MIN_ROW, _BETA_MAX_ROW, _CATCH_UPPER_ROW, _CATCH_LOWER_ROW, _SLOPE_ROWS = range(5)
_FIXED = -1       # an event at a known parameter (a phi event)


def _locate(path: NDArray, u: NDArray, query_path: NDArray, query_u: NDArray) -> NDArray[np.intp]:
    """How many entries of (path, u) (sorted by path, then u) come at or before each query (path, u).

    One binary search: as complex numbers path + i u, numpy orders the pairs lexicographically.
    """
    def pairs(first: NDArray, second: NDArray) -> NDArray[np.complex128]:
        joined = np.empty(len(first), dtype=complex)
        joined.real, joined.imag = first, second       # (not first + 1j * second: 1j * inf is nan + inf j)
        return joined

    return pairs(path, u).searchsorted(pairs(query_path, query_u), side="right")


class _Falls(NamedTuple):
    """Falls at release points (arrays): the sample's key (see :meth:`_Paths.falls`) and what the events need."""

    phi: NDArray
    beta: NDArray
    key: NDArray[np.int64]
    outcome: NDArray[np.intp]
    target: NDArray[np.intp]
    theta: NDArray
    margin: NDArray
    direction: NDArray[np.intp]

    @classmethod
    def empty(cls) -> "_Falls":
        """No falls."""
        return cls(*(np.zeros(0, dtype=dtype) for dtype in (float, float, np.int64, np.intp, np.intp, float, float,
                                                             np.intp)))


class _Paths:
    """Every boundary path of a part as arrays (row p is ``paths[p]``), with what evaluating them needs."""

    def __init__(self, paths: list[BoundaryPath], limits: DeviceLimits, overshoot: float) -> None:
        part = paths[0].part
        self.part, self.paths, self.limits, self.overshoot = part, paths, limits, overshoot
        self.states = tuple(mechanics.all_states(part))
        index = {state: k for k, state in enumerate(self.states)}
        self.alphas = np.array([s.edge_normal_angle for s in self.states])
        self.is_left = np.array([s.palm is Palm.LEFT for s in self.states])
        self.source = np.array([index[p.source] for p in paths])
        self.vertical = np.array([isinstance(p.boundary, PhiBoundary) for p in paths])
        self.tilt = np.array([p.motion.is_tilt for p in paths])
        sense = np.where([p.motion in (Motion.TILT_UP, Motion.OPEN) for p in paths], 1.0, -1.0)
        self.step, self.hinge_step = overshoot * sense, HINGE_PROBE * sense
        # The sense of the fall from a boundary of condition 2: psi decreases once U's left slope turns
        # positive, increases once its right slope turns negative (0: another boundary).
        senses = {BoundaryKind.LEFT_SLOPE: -1, BoundaryKind.RIGHT_SLOPE: 1}
        self.falls_towards = np.array([senses.get(p.boundary.kind, 0) for p in paths], dtype=np.intp)
        curves = [None if isinstance(p.boundary, PhiBoundary) else p.boundary for p in paths]
        self.phi_fixed = np.array([p.boundary.phi if c is None else 0.0 for p, c in zip(paths, curves)])
        self.curves = _Curves(curves)
        self.u_start = np.array([p.u_start for p in paths])
        self.u_end = np.array([p.u_end for p in paths])
        low, high = np.minimum(self.u_start, self.u_end), np.maximum(self.u_start, self.u_end)
        inset = np.minimum(PATH_END_INSET, 0.25 * (high - low))
        self.low, self.high = low + inset, high - inset
        self.key_base = _OUTCOME_CODES * (len(self.states) + 1)

    def boundary_points(self, path: NDArray, u: NDArray) -> tuple[NDArray, NDArray]:
        """Boundary points (phi, beta) of paths ``path`` at parameters ``u`` (elementwise)."""
        vertical = self.vertical[path]
        beta = np.array(u, dtype=float)
        curve = ~vertical
        if curve.any():
            beta[curve] = self.curves.betas(path[curve], beta[curve])
        return np.where(vertical, self.phi_fixed[path], u), beta

    def release_points(self, path: NDArray, u: NDArray) -> tuple[NDArray, NDArray]:
        """The points the overshoot past the boundary points, in the paths' motions (elementwise)."""
        return self.past(path, *self.boundary_points(path, u))

    def past(self, path: NDArray, phi: NDArray, beta: NDArray) -> tuple[NDArray, NDArray]:
        """The points the overshoot past boundary points (phi, beta) of paths ``path``, in their motions."""
        tilt, step = self.tilt[path], self.step[path]
        return np.where(tilt, phi, phi + step), np.where(tilt, beta + step, beta)

    def hinge_phi(self, path: NDArray, phi: NDArray) -> NDArray:
        """The phi at which falls from boundary points at ``phi`` of paths ``path`` are judged for hinge crossing."""
        return np.where(self.tilt[path], phi, phi + self.hinge_step[path])

    def source_psi(self, path: NDArray, phi: NDArray) -> NDArray:
        """Flush orientation psi of the paths' source states at ``phi``."""
        source = self.source[path]
        alpha = self.alphas[source]
        return flush_psis(alpha, self.is_left[source], phi)

    def falls(self, path: NDArray, u: NDArray) -> _Falls:
        """Release the part past the boundary of paths ``path`` at ``u``, and classify the outcomes.

        A sample's key encodes (outcome, target, target stable, crosses the hinge, within
        the limits); arcs split where it changes. A rest keeps only its outcome, a release
        point outside 0 < phi < pi is "outside". The hinge crossing is the fall's from the
        boundary point, where the motion leaves the shadow and the part starts to fall: from
        the source's to the target's flush orientation :data:`HINGE_PROBE` past the boundary,
        in the sense in which the boundary's slope turns the part (a squeeze's release point lies
        the overshoot beyond, across which a corner arc can open or close, and near a corner of
        the shadow past a second boundary, from which the part falls the other way round;
        across a catch or palm-limit boundary, a fall only in that case, the release's sense).
        """
        limits = self.limits
        boundary_phi, boundary_beta = self.boundary_points(path, u)
        phi, beta = self.past(path, boundary_phi, boundary_beta)
        count = len(path)
        outcome, target = np.full(count, _OUTSIDE), np.full(count, -1)
        theta, margin = np.full(count, np.nan), np.full(count, np.nan)
        direction, stable = np.zeros(count, dtype=np.intp), np.zeros(count, dtype=bool)
        rows = np.flatnonzero((phi > 0.0) & (phi < math.pi))
        batch = mechanics.releases_from_states(self.part, self.source[path[rows]], phi[rows], beta[rows],
                                               limits.palm_length)
        outcome[rows], target[rows], theta[rows] = batch.outcome, batch.target, batch.theta
        margin[rows], direction[rows], stable[rows] = batch.margin, batch.direction, batch.stable
        crosses = np.zeros(count, dtype=bool)
        fallen = rows[batch.outcome == _FALL]
        start_phi, reached, sense = (self.hinge_phi(path[fallen], boundary_phi[fallen]), target[fallen],
                                     self.falls_towards[path[fallen]])
        crosses[fallen] = falls_cross_hinge(self.part, start_phi, self.source_psi(path[fallen], start_phi),
                                            flush_psis(self.alphas[reached], self.is_left[reached], start_phi),
                                            np.where(sense != 0, sense, direction[fallen]))
        inside = limits.contains(phi, beta)
        keyed = outcome != _REST
        flags = np.where(keyed & (outcome != _OUTSIDE), stable + 2 * crosses + 4 * inside, 0)
        key = outcome + _OUTCOME_CODES * (np.where(keyed, target, -1) + 1) + self.key_base * flags
        return _Falls(phi, beta, key.astype(np.int64), outcome, target, theta, margin, direction)

    def decode(self, key: NDArray[np.int64]) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
        """(outcome code, target index or -1, target stable, crosses the hinge, within the limits) of keys."""
        flags = key // self.key_base
        return (key % _OUTCOME_CODES, (key // _OUTCOME_CODES) % (len(self.states) + 1) - 1, (flags & 1) > 0,
                (flags & 2) > 0, (flags & 4) > 0)

    def fixed_rows(self, phi: NDArray, beta: NDArray) -> NDArray:
        """The event functions that are not slopes (rows _BETA_MIN_ROW to _CATCH_LOWER_ROW) at (phi, beta), (4, n)."""
        limits, catch = self.limits, np.asarray(catch_limit(phi), dtype=float)
        return np.stack([beta - limits.beta_min, beta - limits.beta_max, catch - beta, catch + beta])

    def row_values(self, path: NDArray, row: NDArray, u: NDArray) -> NDArray:
        """Event functions ``row`` (see _SLOPE_ROWS) of paths ``path`` at ``u`` (elementwise)."""
        phi, beta = self.release_points(path, u)
        values = self.fixed_rows(phi, beta)[np.minimum(row, _CATCH_LOWER_ROW), np.arange(len(row))]
        slope = row >= _SLOPE_ROWS
        if slope.any():
            kink, side = np.divmod(row[slope] - _SLOPE_ROWS, 2)
            left, right = mechanics.kink_slopes(self.part, kink, np.clip(phi[slope], 1e-9, math.pi - 1e-9),
                                                beta[slope])
            values[slope] = np.where(side == 0, left, right)
        return values


class _Samples:
    """The samples taken along all paths, sorted by (path, u), each taken once."""

    def __init__(self, paths: _Paths) -> None:
        self.paths = paths
        self.path = np.zeros(0, dtype=np.intp)
        self.u = np.zeros(0)
        self.falls = _Falls.empty()
        self.reached = np.zeros(0, dtype=bool)      # the sample's targets and kinks are in the reach tables

    def add(self, path: NDArray, u: NDArray) -> None:
        """Sample at (path, u) where not sampled yet."""
        count = len(self.path)
        all_path, all_u = np.concatenate([self.path, path]), np.concatenate([self.u, u])
        order = np.lexsort((np.arange(len(all_path)), all_u, all_path))
        duplicate = np.zeros(len(order), dtype=bool)
        duplicate[1:] = (all_path[order[1:]] == all_path[order[:-1]]) & (all_u[order[1:]] == all_u[order[:-1]])
        order = order[~duplicate]
        new = order[order >= count]
        if new.size == 0:
            return
        slot = np.empty(len(all_path), dtype=np.intp)
        slot[:count] = np.arange(count)
        slot[new] = count + np.arange(new.size)
        fresh = self.paths.falls(all_path[new], all_u[new])
        take = slot[order]
        self.path, self.u = all_path[order], all_u[order]
        self.falls = _Falls(*(np.concatenate([old, added])[take] for old, added in zip(self.falls, fresh)))
        self.reached = np.concatenate([self.reached, np.zeros(new.size, dtype=bool)])[take]

    def pairs(self) -> tuple[NDArray, NDArray]:
        """Neighbouring samples of one path: (index of the left one, their keys differ)."""
        left = np.flatnonzero(self.path[:-1] == self.path[1:])
        key = self.falls.key
        return left, key[left] != key[left + 1]


class _Events(NamedTuple):
    """Where the outcome along a path may change: at ``root``, bracketed by [low, high].

    ``row`` is the event function (_FIXED for a phi event, low == high == root); a
    ``margin_only`` event can change the fall's margin only, not its outcome or target.
    """

    path: NDArray[np.intp]
    low: NDArray
    high: NDArray
    row: NDArray[np.intp]
    margin_only: NDArray[np.bool_]
    root: NDArray

    @classmethod
    def empty(cls) -> "_Events":
        """No events."""
        return cls(*(np.zeros(0, dtype=dtype) for dtype in (np.intp, float, float, np.intp, bool, float)))

    def select(self, rows: NDArray) -> "_Events":
        """The events ``rows`` (an index or a mask)."""
        return _Events(*(column[rows] for column in self))

    @classmethod
    def join(cls, parts: list["_Events"]) -> "_Events":
        """The events of several tables, in one."""
        return cls(*(np.concatenate(columns) for columns in zip(*parts)))


class _ArcFinder:
    """The arcs along all boundary paths of a part, found stage by stage for all paths together.

    The outcome (see :meth:`_Paths.falls`) changes only at known events, in closed form:
    the release point crosses a device limit, the catch limit or the source's own
    condition 2 (a squeeze near a tangency of the boundary ends inside the shadow again);
    its phi passes a phi event of the source or of a target seen on the path (condition
    3 changes, kinks of U swap order, a corner arc of the hinge appears), or the boundary
    point's phi passes a corner arc's opening (the hinge crossing is judged there); or a kink
    between the start and the target (or just beyond it) becomes or stops being a
    minimum of U. The paths are sampled on a grid; between two samples with one outcome
    and several events the gaps between the events are sampled too (a change there
    would need two events); a change between two samples is located by sampling either
    side of each event in between, else (no event explains it) by k-section to
    :data:`SPLIT_TOLERANCE`. The events depend on the targets and kinks seen, so this is
    repeated (for the paths that saw new ones) up to :data:`EVENT_PASSES` times.
    """

    def __init__(self, paths: _Paths) -> None:
        self.paths = paths
        part, limits = paths.part, paths.limits
        count = len(paths.states)
        corners = np.mod(math.pi - part.vertex_turns, 2 * math.pi)
        per_state = [np.concatenate([limit, support_switch_openings(part, state)]) for state, limit in
                     zip(paths.states, states_palm_limit_openings(part, paths.states, limits.palm_length))]
        self.phi_events = np.concatenate([[limits.phi_min, limits.phi_max], corners, *per_state])
        self.corner_events = np.arange(2, 2 + len(corners))       # the corner arcs' openings in phi_events
        # phi_events[phi_event_start[k]:phi_event_start[k + 1]] are state k's, the ones before them every path's.
        self.phi_event_start = np.cumsum([2 + len(corners)] + [len(e) for e in per_state])
        self.samples = _Samples(paths)
        self.events = _Events.empty()
        size = (len(paths.paths), count)
        self.targets, self.kinks, self.margin_kinks = (np.zeros(size, dtype=bool) for _ in range(3))

    def run(self) -> None:
        """Sample every path until its outcome changes are located."""
        paths, samples = self.paths, self.samples
        every = np.arange(len(paths.paths))
        counts = np.maximum(ARC_MIN_SAMPLES, np.ceil((paths.high - paths.low) / ARC_SAMPLE_SPACING).astype(int) + 1)
        samples.add(*concatenated_grids(every, paths.low, paths.high, counts))
        for number in range(EVENT_PASSES):
            active = self._update_reach(first=number == 0)
            if active.size == 0:
                break
            self._find_events(active)
            self._sample_gaps(active)
            self._resolve(active)

    # -- reach -----------------------------------------------------------------------------------

    def _update_reach(self, first: bool) -> NDArray[np.intp]:
        """Add the targets and kinks the samples reach; the paths that saw new ones (all on the first pass)."""
        paths, samples = self.paths, self.samples
        fresh = np.flatnonzero(~samples.reached)
        if fresh.size == 0 and not first:
            return fresh
        samples.reached[:] = True
        falls, path = samples.falls, samples.path
        targets = np.zeros_like(self.targets)
        seen = fresh[falls.target[fresh] >= 0]
        targets[path[seen], falls.target[seen]] = True
        fallen = fresh[falls.outcome[fresh] == _FALL]
        kinks, margin_kinks = _kinks_in_reach(paths, path[fallen], falls.phi[fallen], falls.beta[fallen],
                                              falls.theta[fallen], falls.direction[fallen])
        new = ((targets & ~self.targets) | (kinks & ~self.kinks) | (margin_kinks & ~self.margin_kinks)).any(axis=1)
        self.targets |= targets
        self.kinks |= kinks
        self.margin_kinks |= margin_kinks
        return np.arange(len(paths.paths)) if first else np.flatnonzero(new)

    # -- events ----------------------------------------------------------------------------------

    def _find_events(self, active: NDArray[np.intp]) -> None:
        """The events along the paths ``active`` (replacing theirs), with their roots."""
        paths = self.paths
        is_active = _mask(len(paths.paths), active)
        tables = [self.events.select(~is_active[self.events.path])]
        curves = active[~paths.vertical[active]]
        jump_path, jump_u = np.zeros(0, dtype=np.intp), np.zeros(0)
        if curves.size:       # phi events of the source and the targets seen (and the device's phi limits)
            low = paths.low[curves]      # (u is phi on a curve: the release point's phi - u)
            offset = np.where(paths.tilt[curves], low, low + paths.step[curves]) - low
            shared = self.phi_event_start[0]
            row, owner = np.nonzero(self.targets[curves] | (np.arange(len(paths.states)) == paths.source[curves, None]))
            count = self.phi_event_start[owner + 1] - self.phi_event_start[owner]
            # The corner arcs' openings once more where a squeeze's boundary point passes them (the hinge
            # crossing is judged HINGE_PROBE past it): at those, unlike the release point's phi events, nothing jumps.
            squeeze, corners = np.flatnonzero(~paths.tilt[curves]), self.corner_events
            released = np.concatenate([np.repeat(np.arange(len(curves)), shared), np.repeat(row, count)])
            row = np.concatenate([released, np.repeat(squeeze, len(corners))])
            column = np.concatenate([np.tile(np.arange(shared), len(curves)),
                                     _concatenated_ranges(self.phi_event_start[owner], count),
                                     np.tile(corners, len(squeeze))])
            jumps = np.arange(len(row)) < len(released)
            path, u = curves[row], self.phi_events[column] - np.where(jumps, offset[row], paths.hinge_step[curves[row]])
            inside = (paths.low[path] < u) & (u < paths.high[path])
            path, u, jumps = path[inside], u[inside], jumps[inside]
            order = np.lexsort((u, path))
            path, u, jumps = path[order], u[order], jumps[order]
            # One event per place: openings of several states that coincide (to rounding) are one event.
            keep = np.ones(len(u), dtype=bool)
            keep[1:] = (path[1:] != path[:-1]) | (u[1:] - u[:-1] > EVENT_PROBE)
            phi_path, phi_u = path[keep], u[keep]
            if keep.any():
                jumps = np.logical_or.reduceat(jumps, np.flatnonzero(keep))
            jump_path, jump_u = phi_path[jumps], phi_u[jumps]
            tables.append(_Events(phi_path, phi_u, phi_u, np.full(len(phi_u), _FIXED), np.zeros(len(phi_u), dtype=bool),
                                  phi_u))
        # Sign changes on a fine grid: device limits and catch limit, the source's slopes (the
        # fall's direction follows the right one; both negative-positive means still at rest),
        # and where a kink in reach becomes or stops being a minimum of U.
        counts = np.maximum(17, np.ceil((paths.high[active] - paths.low[active]) / EVENT_SAMPLE_SPACING)
                            .astype(int) + 1)
        path, u = concatenated_grids(active, paths.low[active], paths.high[active], counts)
        # The kink slopes jump at the release point's phi events (kinks swap order there): the grid is cut at
        # each, EVENT_PROBE either side, so that a slope crossing zero next to a jump is bracketed on its own side
        # of it (a cell holding both would show no sign change); the cell across the jump is not searched.
        cut = np.zeros(len(u), dtype=bool)
        if jump_u.size:      # (the cut points merged into the sorted grid, each after the grid points it equals)
            cut_path, cut_u = np.repeat(jump_path, 2), (jump_u[:, None] + np.array([-EVENT_PROBE, EVENT_PROBE])).ravel()
            order = np.lexsort((cut_u, cut_path))
            cut_path, cut_u, cut_starts = cut_path[order], cut_u[order], np.tile([True, False], len(jump_u))[order]
            at = _locate(path, u, cut_path, cut_u) + np.arange(len(cut_u))
            grid = np.ones(len(u) + len(cut_u), dtype=bool)
            grid[at] = False
            merged_path, merged_u = np.empty(len(grid), dtype=path.dtype), np.empty(len(grid))
            merged_path[grid], merged_u[grid], merged_path[at], merged_u[at] = path, u, cut_path, cut_u
            path, u, cut = merged_path, merged_u, np.zeros(len(grid), dtype=bool)
            cut[at] = cut_starts
        phi, beta = paths.release_points(path, u)
        fixed_rows = paths.fixed_rows(phi, beta)
        source = paths.source[path]
        reach = self.kinks | self.margin_kinks
        reach[np.arange(len(reach)), paths.source] = False
        # (kink, grid point) pairs by kink, then along the grid: each path's kinks over its run of the grid.
        pair_path, kink = np.nonzero(reach[active])
        order = np.argsort(kink, kind="stable")
        pair_path, kink = active[pair_path[order]], kink[order]
        first = path.searchsorted(pair_path, side="left")
        count = path.searchsorted(pair_path, side="right") - first
        point = _concatenated_ranges(first, count)
        kink = np.repeat(kink, count)
        # The source's slopes at every grid point and those of the kinks in reach, in one call (one trigonometry).
        grid = len(path)
        left, right = mechanics.kink_slopes(paths.part, np.concatenate([source, kink]),
                                            np.clip(phi, 1e-9, math.pi - 1e-9), beta,
                                            np.concatenate([np.arange(grid), point]))
        values = np.concatenate([fixed_rows, left[None, :grid], right[None, :grid]])
        same = np.append((path[:-1] == path[1:]) & ~cut[:-1], False)
        signs = np.sign(values)
        row, cell = np.nonzero((signs[:, :-1] * signs[:, 1:] < 0) & same[:-1])
        # (cell, event row, margin only, the values at the cell's ends) of every sign change
        found = [(cell, np.where(row < 4, row, _SLOPE_ROWS + 2 * source[cell] + row - 4),
                  np.zeros(len(cell), dtype=bool), values[row, cell], values[row, cell + 1])]
        if kink.size:
            left, right = left[grid:], right[grid:]
            minimum = (left < 0.0) & (right > 0.0)
            nxt = np.flatnonzero((kink[:-1] == kink[1:]) & (point[1:] == point[:-1] + 1)
                                 & same[point[:-1]] & (minimum[:-1] != minimum[1:]))
            margin_only = ~self.kinks[path[point[nxt]], kink[nxt]]
            for side, value in ((0, left), (1, right)):
                change = np.flatnonzero(np.sign(value[nxt]) != np.sign(value[nxt + 1]))
                found.append((point[nxt[change]], _SLOPE_ROWS + 2 * kink[nxt[change]] + side, margin_only[change],
                              value[nxt[change]], value[nxt[change] + 1]))
        cell, row, margin_only, f_low, f_high = (np.concatenate(column) for column in zip(*found))
        order = np.lexsort((u[cell], path[cell]))
        cell, row, margin_only, f_low, f_high = (x[order] for x in (cell, row, margin_only, f_low, f_high))
        event_path = path[cell]
        low, high = u[cell], u[cell + 1]

        # A bracket searched in an earlier pass (the same path, event function and cell) has the root it had then.
        root = np.full(len(row), np.nan)
        earlier = self.events.select(is_active[self.events.path] & (self.events.row != _FIXED))
        if earlier.path.size:
            def brackets(*columns: NDArray) -> Iterator[tuple]:
                return zip(*(column.tolist() for column in columns))

            roots = dict(zip(brackets(earlier.path, earlier.row, earlier.low, earlier.high), earlier.root.tolist()))
            root[:] = [roots.get(bracket, math.nan) for bracket in brackets(event_path, row, low, high)]
        search = np.flatnonzero(np.isnan(root))

        def value(x: NDArray, index: NDArray) -> NDArray:
            return paths.row_values(event_path[search[index]], row[search[index]], x)

        root[search] = _section_roots(value, low[search], high[search], f_low[search], f_high[search],
                                      0.1 * EVENT_PROBE)
        tables.append(_Events(event_path, low, high, row, margin_only, root))
        self.events = _Events.join(tables)

    def _outcome_roots(self, active: NDArray[np.intp]) -> _Events:
        """The events of paths ``active`` that can change the outcome."""
        events = self.events
        return events.select(~events.margin_only & _mask(len(self.paths.paths), active)[events.path])

    # -- sampling --------------------------------------------------------------------------------

    def _sample_gaps(self, active: NDArray[np.intp]) -> None:
        """Between two samples with one outcome and several events, sample the gaps between the events."""
        samples = self.samples
        events = self._outcome_roots(active)
        order = np.lexsort((events.root, events.path))
        path, root = events.path[order], events.root[order]
        right = _locate(samples.path, samples.u, path, root)
        left = right - 1
        valid = (left >= 0) & (right < len(samples.path))
        left, right = np.where(valid, left, 0), np.where(valid, right, 0)
        key = samples.falls.key
        valid &= ((samples.path[left] == path) & (samples.path[right] == path) & (samples.u[left] < root)
                  & (root < samples.u[right]) & (key[left] == key[right]))
        path, root, left = path[valid], root[valid], left[valid]
        # (Events at one place have no gap: its middle would be the degenerate placement at the event.)
        pair = np.flatnonzero((left[:-1] == left[1:]) & (root[1:] - root[:-1] > 2.0 * EVENT_PROBE))
        samples.add(path[pair], 0.5 * (root[pair] + root[pair + 1]))

    def _resolve(self, active: NDArray[np.intp]) -> None:
        """Locate every change of outcome between neighbouring samples of paths ``active``.

        Both sides of every event inside the change are sampled; a change that no event
        explains (none between its two samples, within 2 EVENT_PROBE) is k-sectioned, in at
        most ceil(log16(pi / SPLIT_TOLERANCE)) = 8 rounds (each narrows it 16-fold). A path with
        more than :data:`MAX_SPLIT_CHANGES` plus two per hull vertex such changes in a round raises
        RuntimeError (an outcome that flips at random would multiply them every round).
        """
        samples = self.samples
        roots = self._outcome_roots(active)
        is_active = _mask(len(self.paths.paths), active)
        left, differs = samples.pairs()
        change = left[differs & is_active[samples.path[left]]]
        if change.size == 0:        # (e.g. a last pass for a path whose new kinks changed nothing)
            return
        right = _locate(samples.path[change], samples.u[change], roots.path, roots.root) - 1
        valid = right >= 0
        pair = change[np.where(valid, right, 0)]
        valid &= ((samples.path[pair] == roots.path) & (samples.u[pair] + EVENT_PROBE < roots.root)
                  & (roots.root < samples.u[pair + 1] - EVENT_PROBE))
        inside = roots.root[valid]
        samples.add(np.repeat(roots.path[valid], 2), np.stack([inside - EVENT_PROBE, inside + EVENT_PROBE], 1).ravel())
        sections = np.arange(1, SPLIT_SECTIONS + 1) / (SPLIT_SECTIONS + 1)
        while True:
            left, differs = samples.pairs()
            change = left[differs & is_active[samples.path[left]]]
            low, high = samples.u[change], samples.u[change + 1]
            # Explained: a probe pair around an event root.
            right = _locate(samples.path[change], low, roots.path, roots.root) - 1
            valid = right >= 0
            at = np.where(valid, right, 0)
            valid &= ((samples.path[change[at]] == roots.path) & (roots.root <= high[at])
                      & (high[at] - low[at] <= 2.0 * EVENT_PROBE * (1.0 + 1e-6)))
            explained = np.zeros(len(change), dtype=bool)
            explained[at[valid]] = True
            open_ = ~explained & (high - low > SPLIT_TOLERANCE)
            if not open_.any():
                break
            self._check_splits(samples.path[change[open_]])
            low, width = low[open_], (high - low)[open_]
            samples.add(np.repeat(samples.path[change[open_]], SPLIT_SECTIONS),
                        (low[:, None] + width[:, None] * sections).ravel())

    def _check_splits(self, path: NDArray[np.intp]) -> None:
        """Raise RuntimeError if a path has too many of the changes ``path`` (one entry per change; see _resolve)."""
        count = np.bincount(path, minlength=len(self.paths.paths))
        worst, limit = int(count.argmax()), MAX_SPLIT_CHANGES + 2 * self.paths.part.vertex_count
        if count[worst] > limit:
            bad = self.paths.paths[worst]
            raise RuntimeError(
                f"transition arcs of {bad.part.name}: leaving {bad.source.label} by {bad.motion.name} across its "
                f"{bad.boundary.kind.name} boundary, the outcome changes at {count[worst]} places that no event "
                f"explains (more than {limit}; {int((count > limit).sum())} such paths): it "
                f"flips from sample to sample, which the arithmetic cannot resolve (e.g. a contact exactly at the "
                f"palm's end); limits {self.paths.limits.describe()}")

    # -- runs ------------------------------------------------------------------------------------

    def runs(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """The paths split where the outcome changes: (path, key, first sample, last sample) per run, in order.

        Degenerate placements right at an event (e.g. a double flush) can give a different
        outcome on one probe only: such slivers (narrower than MIN_ARC_WIDTH) are left out
        and their neighbours joined.
        """
        samples = self.samples
        path, u, key = samples.path, samples.u, samples.falls.key
        start = np.flatnonzero(np.concatenate([[True], (path[1:] != path[:-1]) | (key[1:] != key[:-1])]))
        last = np.append(start[1:], len(path)) - 1
        run_path = path[start]
        per_path = np.bincount(run_path, minlength=len(self.paths.paths))
        kept = ~((u[last] - u[start] < MIN_ARC_WIDTH) & (per_path[run_path] > 1))
        start, last, run_path = start[kept], last[kept], run_path[kept]
        run_key = key[start]
        joined = np.concatenate([[True], (run_path[1:] != run_path[:-1]) | (run_key[1:] != run_key[:-1])])
        group = np.flatnonzero(joined)
        return run_path[group], run_key[group], start[group], np.append(last[group[1:] - 1], last[-1:])


def _mask(count: int, rows: NDArray[np.intp]) -> NDArray[np.bool_]:
    """``count`` flags, True at ``rows``: ``np.isin(x, rows)`` is ``_mask(count, rows)[x]`` (a lookup, no search)."""
    mask = np.zeros(count, dtype=bool)
    mask[rows] = True
    return mask


def _concatenated_ranges(start: NDArray[np.intp], count: NDArray[np.intp]) -> NDArray[np.intp]:
    """``np.arange(start[k], start[k] + count[k])`` for every k, concatenated (one vectorised expression)."""
    return np.repeat(start - np.cumsum(count) + count, count) + np.arange(count.sum())


#: Kinks beyond a fall's target whose U is computed at first (twice as many where U still rises there, and so on).
_REACH_KINKS = 4


#: Kinks of each palm ahead of a fall's start that :func:`_kinks_in_reach` looks at first, for parts with at least
#: four times as many edges (the rows whose kinks in reach go further: four times as many, then all kinks).
_REACH_WINDOW = 8


def _kinks_in_reach(paths: _Paths, path: NDArray, phi: NDArray, beta: NDArray, theta: NDArray,
                    direction: NDArray) -> tuple[NDArray, NDArray]:
    """The kinks that decide falls (path, phi, beta, target theta, direction): (their outcome and target, their margin).

    As (paths x states) masks. The target is decided by the kinks between the start and
    the target, the target and the first beyond it. The margin also by the kinks beyond
    the target up to the next local maximum of U and the first past it (one of them
    becoming a minimum moves the maximum: the margin jumps). A part with many edges looks
    at the first kinks of each palm ahead of the start (:func:`_kinks_ahead`, again four
    times as many for the rows they do not decide while that is fewer than a palm's), at
    all kinks only for the rows left over.
    """
    outcome = np.zeros((len(paths.paths), len(paths.states)), dtype=bool)
    margin = np.zeros_like(outcome)
    rows, count = np.arange(len(path)), paths.part.vertex_count
    window = _REACH_WINDOW if 4 * _REACH_WINDOW <= count else count
    pairs = []
    while rows.size and window + 2 < count:
        done, *found = _kinks_ahead(paths, path[rows], phi[rows], beta[rows], theta[rows], direction[rows], window)
        pairs.append((rows, *found))
        rows, window = rows[~done], 4 * window
    if rows.size:
        pairs.append((rows, *_kinks_in_turn(paths, path[rows], phi[rows], beta[rows], theta[rows], direction[rows])))
    for rows, (outcome_row, outcome_state), (margin_row, margin_state) in pairs:
        outcome[path[rows[outcome_row]], outcome_state] = True
        margin[path[rows[margin_row]], margin_state] = True
    return outcome, margin


def _rising(part: Part, phi: NDArray, beta: NDArray, psi: NDArray, valid: NDArray) -> NDArray[np.bool_]:
    """Of the kinks beyond targets (rows of orientations ``psi``, in order, where ``valid``): those on U's rise.

    U rises from the target to the next maximum: the kinks up to the first that is no higher
    than the one before. U at the first few kinks beyond the target, at twice as many where it
    still rises there, and so on.
    """
    end = min(_REACH_KINKS, psi.shape[1])
    energy = np.full(psi.shape, np.nan)
    energy[:, :end] = mechanics.potential_energy(part, phi[:, None], beta[:, None], psi[:, :end])
    rows = np.flatnonzero(valid[:, end - 1] & np.all(np.diff(energy[:, :end], axis=1) > 0.0, axis=1))
    while rows.size and end < psi.shape[1]:
        start, end = end, min(2 * end, psi.shape[1])
        energy[rows, start:end] = mechanics.potential_energy(part, phi[rows, None], beta[rows, None],
                                                             psi[rows, start:end])
        rows = rows[valid[rows, end - 1] & np.all(np.diff(energy[rows, start - 1:end], axis=1) > 0.0, axis=1)]
    drops = np.zeros_like(valid)
    drops[:, 1:] = valid[:, 1:] & (energy[:, 1:] <= energy[:, :-1])
    before = np.cumsum(drops, axis=1) - drops
    return valid & (before == 0)


def _kinks_ahead(paths: _Paths, path: NDArray, phi: NDArray, beta: NDArray, theta: NDArray, direction: NDArray,
                 window: int) -> tuple[NDArray, tuple[NDArray, NDArray], tuple[NDArray, NDArray]]:
    """:func:`_kinks_in_turn` from the first ``window`` kinks of each palm ahead of the start.

    They are found by :func:`mechanics.palm_kinks` (O(window + log N) per row). Returns (done,
    outcome pairs, margin pairs); a row is done where every kink up to the target, and beyond it
    up to the first no higher than the one before, lies within the kinks looked at.
    """
    two_pi = 2.0 * math.pi
    source = paths.source[path]
    start = flush_psis(paths.alphas[source], paths.is_left[source], phi)
    # Along the fall from the start: on each palm from two kinks behind it (the search's rounding) on.
    sense = direction[:, None, None]
    steps = np.arange(-2, window)
    cand = mechanics.palm_kinks(paths.part, phi, start, np.where(sense > 0, steps, -1 - steps))
    psi = np.stack([flush_psi(paths.alphas[cand[:, palm]], palm, phi[:, None]) for palm in Palm], axis=1)
    offsets = np.mod(sense * (psi - start[:, None, None]), two_pi)
    # A palm's first kink in offset order is where its slice wraps: from it on, the slice holds all the palm's
    # kinks up to the slice's last offset, so both slices all kinks up to the smaller of the two.
    first = offsets.argmin(axis=2)
    covered_to = offsets[..., -1].min(axis=1)
    reach = np.mod(direction * (theta - beta - start), two_pi)
    done = np.all(first >= 1, axis=1) & (reach + 1e-9 <= covered_to)
    covered = (np.arange(len(steps)) >= first[..., None]) & (offsets <= covered_to[:, None, None])
    cand, psi, offsets, covered = (x.reshape(len(path), -1) for x in (cand, psi, offsets, covered))
    ahead = covered & (offsets > 1e-12)
    within = ahead & (offsets <= reach[:, None] + 1e-9)
    beyond = ahead & ~within
    order = np.lexsort((cand, np.where(beyond, offsets, np.inf)), axis=1)     # as a stable sort over all states
    valid = np.take_along_axis(beyond, order, axis=1)
    cand_beyond = np.take_along_axis(cand, order, axis=1)
    rising = _rising(paths.part, phi, beta, np.take_along_axis(psi, order, axis=1), valid)
    # Done where the rise ends (at a kink no higher than the one before) among the kinks looked at.
    done &= np.any(valid & ~rising, axis=1)
    firsts = np.flatnonzero(done)
    r, c = np.nonzero(within & done[:, None])
    outcome_pairs = np.concatenate([r, firsts]), np.concatenate([cand[r, c], cand_beyond[firsts, 0]])
    r, c = np.nonzero(rising & done[:, None])
    return done, outcome_pairs, (r, cand_beyond[r, c])


def _kinks_in_turn(paths: _Paths, path: NDArray, phi: NDArray, beta: NDArray, theta: NDArray,
                   direction: NDArray) -> tuple[tuple[NDArray, NDArray], tuple[NDArray, NDArray]]:
    """:func:`_kinks_in_reach` over all kinks of each row: (row, state) pairs of (outcome and target, margin)."""
    two_pi = 2.0 * math.pi
    psi = flush_psis(paths.alphas, paths.is_left, phi[:, None])
    rows = np.arange(len(path))
    start = psi[rows, paths.source[path]]
    offsets = np.mod(direction[:, None] * (psi - start[:, None]), two_pi)
    reach = np.mod(direction * (theta - beta - start), two_pi)
    ahead = offsets > 1e-12
    within = ahead & (offsets <= reach[:, None] + 1e-9)
    beyond = ahead & ~within
    order = np.argsort(np.where(beyond, offsets, np.inf), axis=1, kind="stable")
    valid = np.take_along_axis(beyond, order, axis=1)
    rising = _rising(paths.part, phi, beta, np.take_along_axis(psi, order, axis=1), valid)
    within_row, within_state = np.nonzero(within)
    firsts = np.flatnonzero(valid[:, 0])
    r, c = np.nonzero(rising)
    return ((np.concatenate([within_row, firsts]), np.concatenate([within_state, order[firsts, 0]])),
            (r, order[r, c]))


# Modes of a margin refinement (see _refine_margins).
_DONE, _PARABOLIC, _PROBE = range(3)


def _margin_ranges(finder: _ArcFinder, run_path: NDArray, run_key: NDArray, first: NDArray,
                   last: NDArray) -> tuple[NDArray, NDArray]:
    """Smallest and largest energy margin along runs of falls with one target (all runs together).

    The margin is smooth between events and can jump at them (a kink beyond the target
    becomes a minimum: a new local maximum appears before the old one). So each run's
    samples are completed with both sides of every event inside it, and the best sample of
    every smooth piece (the samples between two events) is refined by :func:`_refine_margins`:
    the extreme of the run is the best of its pieces' (a piece whose samples are all below
    another piece's best sample can still hold the extreme between them).
    """
    paths, samples = finder.paths, finder.samples
    runs = len(run_path)
    u0, u1 = samples.u[first], samples.u[last]
    # The runs' samples, and both sides of each event root strictly inside a run (if they have its key).
    lengths = last - first + 1
    index = _concatenated_ranges(first, lengths)
    run_of = np.repeat(np.arange(runs), lengths)
    mine = samples.falls.key[index] == run_key[run_of]
    run_of, index = run_of[mine], index[mine]
    events = finder.events
    at = _locate(run_path, u0, events.path, events.root) - 1
    valid = at >= 0
    at = np.where(valid, at, 0)
    valid &= ((run_path[at] == events.path) & (u0[at] + EVENT_PROBE < events.root)
              & (events.root < u1[at] - EVENT_PROBE))
    root_run, root = at[valid], events.root[valid]
    probe_run = np.repeat(root_run, 2)
    probe_path, probe_u = run_path[probe_run], np.stack([root - EVENT_PROBE, root + EVENT_PROBE], 1).ravel()
    # A probe already sampled (an event that _resolve probed inside a change) is not evaluated again.
    sampled = _locate(samples.path, samples.u, probe_path, probe_u) - 1
    known = (sampled >= 0) & (samples.path[sampled] == probe_path) & (samples.u[sampled] == probe_u)
    key, margin = samples.falls.key[sampled], samples.falls.margin[sampled]
    new = np.flatnonzero(~known)
    # A run of two samples gets its middle sampled too. Those with no event inside keep two samples: their
    # middles are evaluated with the probes, in one fall call.
    u = samples.u[index]
    counts = np.bincount(run_of, minlength=runs)
    starts = np.cumsum(counts) - counts
    alone = np.flatnonzero((counts == 2) & (np.bincount(root_run, minlength=runs) == 0)
                           & (u[starts + 1] - u[starts] > SPLIT_TOLERANCE))
    probes = paths.falls(np.concatenate([probe_path[new], run_path[alone]]),
                         np.concatenate([probe_u[new], 0.5 * (u[starts[alone]] + u[starts[alone] + 1])]))
    key[new], margin[new] = probes.key[:new.size], probes.margin[:new.size]
    kept = key == run_key[probe_run]
    run_of = np.concatenate([run_of, probe_run[kept]])
    u = np.concatenate([u, probe_u[kept]])
    margin = np.concatenate([samples.falls.margin[index], margin[kept]])
    run_of, u, margin = _sorted_unique(run_of, u, margin)
    # Two samples only (the runs alone, and those whose probes all had another outcome): add the middle.
    counts = np.bincount(run_of, minlength=runs)
    starts = np.cumsum(counts) - counts
    two = np.flatnonzero((counts == 2) & (u[starts + 1] - u[starts] > SPLIT_TOLERANCE))
    if two.size:
        middle = 0.5 * (u[starts[two]] + u[starts[two] + 1])
        middle_margin = np.empty(two.size)
        evaluated = _mask(runs, alone)[two]
        middle_margin[evaluated] = probes.margin[new.size:]
        if not evaluated.all():
            middle_margin[~evaluated] = paths.falls(run_path[two[~evaluated]], middle[~evaluated]).margin
        run_of, u, margin = _sorted_unique(np.concatenate([run_of, two]), np.concatenate([u, middle]),
                                           np.concatenate([margin, middle_margin]))
        counts = np.bincount(run_of, minlength=runs)
        starts = np.cumsum(counts) - counts
    # Which neighbouring samples have an event root between them (the margin may jump there), and the runs'
    # smooth pieces: from a run's start or a jump to the next jump or the run's end.
    between = _locate(run_of, u, root_run, root) - 1
    jump = np.zeros(len(u), dtype=bool)
    jump[between[between >= 0]] = True
    run_start = _mask(len(u), starts)
    opens = run_start.copy()
    opens[1:] |= jump[:-1]
    piece_start = np.flatnonzero(opens)
    piece_end = np.append(piece_start[1:], len(u)) - 1
    piece_of = np.cumsum(opens) - 1
    starts_of = []
    for sign in (-1.0, 1.0):
        # Every piece's best sample is refined: an extreme inside one piece can beat a better sample of another.
        values = np.where(np.isnan(margin), -np.inf, sign * margin)
        best_value = np.maximum.reduceat(values, piece_start)
        best = np.minimum.reduceat(np.where(values == best_value[piece_of], np.arange(len(u)), len(u)), piece_start)
        # The search starts from the best sample and its nearest samples of the piece at least 2 MARGIN_TOLERANCE
        # away on either side (nearer ones, e.g. the probes of coinciding events, make a degenerate parabola or
        # leave no room for a step). Both: parabolic (a, x, b); one: one-sided (a the best, b that one); none: done.
        left = _locate(piece_of, u, piece_of[best], u[best] - 2.0 * MARGIN_TOLERANCE) - 1
        right = _locate(piece_of, u, piece_of[best], u[best] + 2.0 * MARGIN_TOLERANCE)
        has_left, has_right = left >= piece_start, right <= piece_end
        one_sided = has_left != has_right
        before = np.where(has_left & ~one_sided, left, best)
        after = np.where(has_right, right, np.where(has_left, left, best))
        mode = np.where(has_left & has_right, _PARABOLIC, np.where(one_sided, _PROBE, _DONE))
        starts_of.append((np.full(len(piece_start), sign), u[before], values[before], u[best], values[best],
                          u[after], values[after], mode))
    problems = [np.concatenate(column) for column in zip(*starts_of)]
    piece_run = np.tile(run_of[piece_start], 2)
    refined = _refine_margins(finder, run_path[piece_run], run_key[piece_run], *problems)
    best = np.maximum.reduceat(refined, np.flatnonzero(np.tile(run_start[piece_start], 2)))
    return -best[:runs], best[runs:]


def _sorted_unique(run: NDArray, u: NDArray, value: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """(run, u, value) sorted by run, then u, without repeated (run, u)."""
    order = np.lexsort((u, run))
    run, u, value = run[order], u[order], value[order]
    keep = np.ones(len(u), dtype=bool)
    keep[1:] = (run[1:] != run[:-1]) | (u[1:] != u[:-1])
    return run[keep], u[keep], value[keep]


def _refine_margins(finder: _ArcFinder, run_path: NDArray, run_key: NDArray, sign: NDArray, a: NDArray, fa: NDArray,
                    x: NDArray, fx: NDArray, b: NDArray, fb: NDArray, mode: NDArray) -> NDArray:
    """Largest ``sign * margin`` of runs near their best sample x (values f: sign * margin), all together.

    Search ``mode`` _PARABOLIC (both sides smooth, a < x < b): safeguarded successive
    parabolic interpolation as in Brent's method (the vertex of the parabola through the
    three best points x, w, v when it lies inside the bracket, a golden-section step into
    the larger side otherwise), until the vertex is within :data:`MARGIN_TOLERANCE` of x and
    both ends of the bracket within twice that (a vertex next to x with a wider bracket: the
    point a MARGIN_TOLERANCE from x towards the farther end is evaluated next), the bracket is
    narrower than MARGIN_TOLERANCE, or the margin is flat (:data:`MARGIN_FLAT`).
    _PROBE (an event, a jump, on one side; a = x is the best sample, b its smooth
    neighbour): a step of :data:`MARGIN_TOLERANCE` from a towards b; if the margin falls
    there, a is the extreme, otherwise the step brackets a maximum with a and b (a beats
    b) and a parabolic search starts from it. _DONE: x is the extreme. A step whose fall
    has another outcome ends the search. One round evaluates one point of every search.
    """
    paths = finder.paths
    a, fa, x, fx, b, fb, mode = (array.copy() for array in (a, fa, x, fx, b, fb, mode))
    w, fw, v, fv = a.copy(), fa.copy(), b.copy(), fb.copy()
    result = fx.copy()
    steps = np.zeros(len(a), dtype=int)
    while True:
        parabolic = mode == _PARABOLIC
        denominator = (x - w) * (fx - fv) - (x - v) * (fx - fw)
        with np.errstate(divide="ignore", invalid="ignore"):
            vertex = np.where(denominator != 0.0, x - 0.5 * ((x - w) ** 2 * (fx - fv) - (x - v) ** 2 * (fx - fw))
                              / denominator, np.nan)
        inside = (a < vertex) & (vertex < b)
        flat = (steps >= 2) & (np.maximum(np.abs(fw - fx), np.abs(fv - fx)) <= MARGIN_FLAT * np.abs(fx))
        # A vertex next to x ends the search only once the bracket confirms x (both ends within 2 MARGIN_TOLERANCE):
        # a parabola far from the extreme can have its vertex next to x too. Otherwise x's neighbour a
        # MARGIN_TOLERANCE towards the bracket's farther end is evaluated next.
        near = inside & (np.abs(vertex - x) < MARGIN_TOLERANCE)
        confirmed = near & (x - a <= 2.0 * MARGIN_TOLERANCE) & (b - x <= 2.0 * MARGIN_TOLERANCE)
        finished = parabolic & ((b - a < MARGIN_TOLERANCE) | (steps >= MARGIN_REFINEMENT_STEPS) | confirmed | flat)
        result[finished], mode[finished] = fx[finished], _DONE
        live = np.flatnonzero(mode != _DONE)
        if live.size == 0:
            return result
        la, lfa, lx, lfx, lb, lfb, lmode = a[live], fa[live], x[live], fx[live], b[live], fb[live], mode[live]
        lw, lfw, lv, lfv = w[live], fw[live], v[live], fv[live]
        farther = np.where(lb - lx > lx - la, lb - lx, la - lx)
        vertex = np.where(near[live], lx + np.copysign(MARGIN_TOLERANCE, farther),
                          np.where(inside[live], vertex[live], lx + _GOLDEN * farther))
        query = np.where(lmode == _PARABOLIC, vertex, la + np.copysign(MARGIN_TOLERANCE, lb - la))
        falls = paths.falls(run_path[live], query)
        same = falls.key == run_key[live]
        value = sign[live] * falls.margin
        # Parabolic steps.
        p = lmode == _PARABOLIC
        stop = p & ~same
        better = p & same & (value > lfx)
        worse = p & same & ~better
        below = query < lx
        b[live[better & below]], fb[live[better & below]] = lx[better & below], lfx[better & below]
        a[live[better & ~below]], fa[live[better & ~below]] = lx[better & ~below], lfx[better & ~below]
        x[live[better]], fx[live[better]] = query[better], value[better]
        a[live[worse & below]], fa[live[worse & below]] = query[worse & below], value[worse & below]
        b[live[worse & ~below]], fb[live[worse & ~below]] = query[worse & ~below], value[worse & ~below]
        # The parabola's other points (Brent): the previous best ones, or a worse point better than them.
        second = worse & ((value >= lfw) | (lw == lx))
        third = worse & ~second & ((value >= lfv) | (lv == lx) | (lv == lw))
        shift = better | second
        v[live[shift]], fv[live[shift]] = lw[shift], lfw[shift]
        w[live[better]], fw[live[better]] = lx[better], lfx[better]
        w[live[second]], fw[live[second]] = query[second], value[second]
        v[live[third]], fv[live[third]] = query[third], value[third]
        # The step away from a jump: the margin falls (a is the extreme) or a parabolic search starts.
        q = lmode == _PROBE
        away = q & (~same | (value <= lfa))
        stop |= away
        beats = q & ~away
        flip = beats & (lb < la)       # the bracket [low, query, high] sorted by u
        low, flow = np.where(flip, lb, la), np.where(flip, lfb, lfa)
        high, fhigh = np.where(flip, la, lb), np.where(flip, lfa, lfb)
        a[live[beats]], fa[live[beats]], b[live[beats]], fb[live[beats]] = \
            low[beats], flow[beats], high[beats], fhigh[beats]
        x[live[beats]], fx[live[beats]] = query[beats], value[beats]
        w[live[beats]], fw[live[beats]], v[live[beats]], fv[live[beats]] = \
            low[beats], flow[beats], high[beats], fhigh[beats]
        mode[live[beats]] = _PARABOLIC
        steps[live[beats]] = -1
        result[live[stop]] = np.where(p[stop], lfx[stop], lfa[stop])
        mode[live[stop]] = _DONE
        steps[live] += 1


#: Most boundary paths whose arcs are found together: a larger part's paths are done in batches of this many.
#: The paths are independent (the same arcs either way, in the same order), and a batch's memory grows with
#: its size: a 64-vertex part's 15,700 paths took 0.75 GB at once, 0.33 GB in batches (and 20 % less time);
#: a 256-vertex part's 198,000 paths at once took more than this machine's 23 GB.
ARC_BATCH_PATHS = 4096


def transition_arcs(shadows: Mapping[StateId, Shadow], limits: DeviceLimits,
                    overshoot: float = DEFAULT_OVERSHOOT) -> list[TransitionArc]:
    """Every arc leaving the given shadows (transitions, arcs the limits remove, drops, unsupported)."""
    boundary = boundary_paths(shadows.values())
    return [arc for start in range(0, len(boundary), ARC_BATCH_PATHS)
            for arc in _path_arcs(boundary[start:start + ARC_BATCH_PATHS], limits, overshoot)]


def _path_arcs(boundary: list[BoundaryPath], limits: DeviceLimits, overshoot: float) -> list[TransitionArc]:
    """The arcs along the boundary paths ``boundary`` (a non-empty list), all found together."""
    paths = _Paths(boundary, limits, overshoot)
    finder = _ArcFinder(paths)
    finder.run()
    run_path, run_key, first, last = finder.runs()
    decoded = paths.decode(run_key)
    arcs_at = np.flatnonzero((decoded[0] != _OUTSIDE) & (decoded[0] != _REST))
    run_path, run_key, first, last = (a[arcs_at] for a in (run_path, run_key, first, last))
    decoded = [column[arcs_at] for column in decoded]
    outcome = decoded[0]
    margin_min, margin_max = np.full(len(arcs_at), np.nan), np.full(len(arcs_at), np.nan)
    fallen = np.flatnonzero(outcome == _FALL)
    if fallen.size:       # none, e.g. on palms shorter than the part: every release drops it
        margin_min[fallen], margin_max[fallen] = _margin_ranges(finder, run_path[fallen], run_key[fallen],
                                                                first[fallen], last[fallen])
    u_start, u_end = finder.samples.u[first], finder.samples.u[last]
    tilt = paths.tilt[run_path]
    # The release points of the arcs' end samples: their other joint is the boundary point's.
    sampled = finder.samples.falls
    ends = [(sampled.phi[sample], sampled.beta[sample]) for sample in (first, last)]
    other = np.sort(np.stack([np.where(tilt, phi, beta) for phi, beta in ends], 1), axis=1)
    u_middle = 0.5 * (u_start + u_end)
    squeeze = np.flatnonzero(~tilt & ~paths.vertical[run_path])     # u is phi on a curve: invert beta(u)
    if squeeze.size:
        # beta(u) is monotone on the path: the middle level is reached between the arc's ends.
        on, level = run_path[squeeze], 0.5 * (other[squeeze, 0] + other[squeeze, 1])
        f_start, f_end = ends[0][1][squeeze] - level, ends[1][1][squeeze] - level
        u_middle[squeeze] = _section_roots(lambda x, k: paths.curves.betas(on[k], x) - level[k], u_start[squeeze],
                                           u_end[squeeze], f_start, f_end, ROOT_TOLERANCE, smooth=True)
    middle_phi, middle_beta = paths.boundary_points(run_path, u_middle)
    moved = np.where(tilt, middle_beta, middle_phi)
    release_phi, release_beta = paths.past(run_path, middle_phi, middle_beta)
    arcs = []
    rows = zip(*(column.tolist() for column in (run_path, other, moved, margin_min, margin_max, u_start, u_end,
                                                release_phi, release_beta)))
    for (code, target, target_stable, crosses, inside), row in zip(zip(*(column.tolist() for column in decoded)),
                                                                   rows):
        p, (low, high), value, lowest, highest, start, end, phi, beta = row
        path = boundary[p]
        if code == _FALL:
            kind = ArcOutcome.FALL if target_stable else ArcOutcome.UNSUPPORTED
        else:
            kind = ArcOutcome.DROP if code == _DROP else ArcOutcome.UNSUPPORTED
        reasons = []
        if not inside:
            reasons.append(limits.violation(phi, beta) or "outside the device limits")
        if crosses and limits.forbid_hinge_crossing:
            reasons.append(HINGE_CROSSING_REASON)
        falls = code == _FALL
        arcs.append(TransitionArc(path.source, path.motion, path.boundary.kind, (low, high), value, kind,
                                  paths.states[target] if target >= 0 else None, lowest if falls else None,
                                  highest if falls else None, crosses, "; ".join(reasons), overshoot,
                                  limits.palm_length, path, (start, end)))
    return arcs


# ----------------------------------------------------------------------------------------------
# The graph.

@dataclass(frozen=True, eq=False)
class TransitionGraph:
    """The transition graph of a part under device limits.

    Attributes:
        part: the part.
        limits: the device limits.
        overshoot: how far past the boundaries the arcs were evaluated, rad.
        graph: ``networkx.MultiDiGraph``; nodes are the StateIds (node data: ``state``,
            ``label``, ``shadow``), edges the transitions (edge data: ``arc``, ``motion``).
        shadows: every state's shadow within the device limits.
        domain_shadows: every state's shadow over the whole joint domain (arcs are computed on these).
        all_arcs: every arc: transitions, arcs removed by the limits, drops and unsupported outcomes.
    """

    part: Part
    limits: DeviceLimits
    overshoot: float
    graph: nx.MultiDiGraph
    shadows: dict[StateId, Shadow]
    domain_shadows: dict[StateId, Shadow]
    all_arcs: tuple[TransitionArc, ...]

    @property
    def states(self) -> list[StateId]:
        """The nodes, in :func:`mechanics.all_states` order (the order of message indices)."""
        return list(self.graph.nodes)

    @property
    def arcs(self) -> list[TransitionArc]:
        """The arcs of the graph: falls into a stable target, allowed by the limits."""
        return [arc for arc in self.all_arcs if arc.is_transition]

    @property
    def removed(self) -> list[TransitionArc]:
        """Falls into a stable target that the device limits remove (each with its reason)."""
        return [arc for arc in self.all_arcs if arc.outcome is ArcOutcome.FALL and arc.removed]

    @property
    def failures(self) -> list[TransitionArc]:
        """Drops and unsupported outcomes (no arcs of the graph)."""
        return [arc for arc in self.all_arcs if arc.outcome is not ArcOutcome.FALL]

    def index_of(self, state: StateId) -> int:
        """Index of ``state`` in :attr:`states` (as used by message node indices)."""
        return self.states.index(state)

    def summary(self) -> str:
        """Counts of nodes, arcs, removed arcs and failures."""
        return (f"{self.part.name}: {self.graph.number_of_nodes()} states, {len(self.arcs)} arcs, "
                f"{len(self.removed)} removed by limits, {len(self.failures)} drops/unsupported")

    def __iter__(self) -> Iterator[TransitionArc]:
        return iter(self.arcs)


def build_transition_graph(part: Part, limits: DeviceLimits | None = None,
                           overshoot: float = DEFAULT_OVERSHOOT) -> TransitionGraph:
    """Shadows, arcs and the transition graph of ``part`` under ``limits`` (default :class:`DeviceLimits`)."""
    limits = DeviceLimits() if limits is None else limits
    if not 0.0 < overshoot < 0.5:
        raise ValueError(f"overshoot must be in (0, 0.5) rad, got {overshoot}")
    domain_shadows, shadows = compute_shadows_in_boxes(part, limits.palm_length, [
        (PHI_DOMAIN, BETA_DOMAIN), ((limits.phi_min, limits.phi_max), (limits.beta_min, limits.beta_max))])
    arcs = tuple(transition_arcs(domain_shadows, limits, overshoot))
    graph = nx.MultiDiGraph(part=part.name)
    for state in mechanics.all_states(part):
        graph.add_node(state, state=state, label=state.label, shadow=shadows[state])
    for arc in arcs:
        if arc.is_transition:
            graph.add_edge(arc.source, arc.target, arc=arc, motion=arc.motion)
    return TransitionGraph(part, limits, overshoot, graph, shadows, domain_shadows, arcs)
