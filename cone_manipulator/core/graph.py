"""Transition arcs between equivalence regions, device limits, and the transition graph.

Leaving a state's shadow across a boundary by one joint motion (tilt beta up or down,
open or close phi) makes the part fall into another state, drop out of the cone, or
lose a palm contact. For every piece of every shadow's boundary and every motion that
crosses it, :func:`build_transition_graph` records that outcome as a
:class:`TransitionArc`, over the interval of the other joint in which it does not
change.

How an arc is evaluated (as the conformance vectors' exits are): at a boundary point,
the joint that moves is pushed :data:`DEFAULT_OVERSHOOT` past the boundary, the part is
released at rest in the old state's flush orientation there, and
:func:`mechanics.release_from_state` gives the outcome, target and energy margin. Along
a boundary piece the outcome (and target, hinge crossing, device-limit status) changes
only at events known in closed form (see :class:`_PathSampler`): the piece is sampled on
a grid, the events are tested on either side, a change no event explains is bisected to
:data:`SPLIT_TOLERANCE`. The energy margin's smallest and largest values along an arc
are found from those samples, both sides of every event (the margin can jump there) and
a short refinement of interior extremes.

Performance: each sample is one scalar :func:`mechanics.release_from_state` call (about
0.2 ms), and a graph needs thousands (see ``bench/bench_graph.py``): those calls are the
cost of a graph. A fall vectorised over release points would remove it.

Arcs are computed on the shadows over the whole joint domain; device limits then remove
arcs (kept, with the reason, in :attr:`TransitionGraph.removed`): an arc whose release
point lies outside the limits' phi or beta range, and, with ``forbid_hinge_crossing``,
a fall during which the part slides over the hinge from one palm to the other. Drops and
unsupported outcomes are no arcs of the graph; they are kept in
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
from typing import Any, Iterator, Mapping

import networkx as nx
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import mechanics
from .conventions import Palm, StateId, flush_psi
from .part import Part
from .conventions import catch_limit
from .regions import (BETA_DOMAIN, PHI_DOMAIN, BoundaryCurve, BoundaryKind, PhiBoundary, Shadow, Side,
                      compute_shadows, palm_limit_openings, solve_brackets, support_switch_openings)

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

    def contains(self, phi: float, beta: float) -> bool:
        """True when (phi, beta) is within the joint limits."""
        return self.phi_min <= phi <= self.phi_max and self.beta_min <= beta <= self.beta_max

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

def corner_arcs(part: Part, phi: float) -> list[tuple[int, float, float]]:
    """Orientation intervals in which one hull vertex touches both palm lines (it sits in the hinge).

    Returns ``(vertex, psi_start, length)``: vertex ``i`` (between edges i-1 and i) is the
    support point of both palms for psi in [psi_start, psi_start + length], from the flush
    orientation of edge i on the right palm to that of edge i-1 on the left palm. It exists
    when the cone's opening exceeds the part's interior angle at the vertex.
    """
    alpha = part.edge_normal_angles
    exterior = np.mod(alpha - np.roll(alpha, 1), 2.0 * math.pi)      # turn at vertex i
    length = exterior - (math.pi - phi)
    arcs = []
    for vertex in np.flatnonzero(length > 0.0):
        start = float(flush_psi(alpha[vertex], Palm.RIGHT, phi))
        arcs.append((int(vertex), start, float(length[vertex])))
    return arcs


def fall_crosses_hinge(part: Part, phi: float, psi_start: float, psi_target: float, direction: int) -> bool:
    """True when a fall from ``psi_start`` to ``psi_target`` (sense ``direction``) traverses a corner arc."""
    two_pi = 2.0 * math.pi
    extent = ((psi_target - psi_start) * direction) % two_pi
    for _, start, length in corner_arcs(part, phi):
        begin = ((start - psi_start) if direction > 0 else (psi_start - (start + length))) % two_pi
        if begin > two_pi - 1e-9:
            begin = 0.0
        if begin + length <= extent + 1e-9:
            return True
    return False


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

    def other_joint(self, u: float) -> float:
        """The other joint's value at u: phi for a tilt, beta for a squeeze."""
        phi, beta = self.point(u)
        return phi if self.motion.is_tilt else beta

    def moved_joint(self, u: float) -> float:
        """The moving joint's value at the boundary point at u."""
        phi, beta = self.point(u)
        return beta if self.motion.is_tilt else phi

    def parameter(self, other_joint: float) -> float:
        """The u at which the other joint has the given value (inverse of :meth:`other_joint`)."""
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
        margin_min, margin_max: smallest and largest energy margin of the fall at the samples
            of the interval (including its ends), m; None when there is no fall.
        crosses_hinge: the fall slides the part over the hinge from one palm to the other.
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



def boundary_paths(shadow: Shadow) -> list[BoundaryPath]:
    """Every (boundary piece, motion) pair that leaves ``shadow`` (not across DEVICE_LIMIT boundaries).

    Tilts cross every lower / upper curve; opening crosses the parts of an upper curve
    that fall with phi and of a lower curve that rise, closing the others; vertical
    boundaries are crossed by opening (at the high-phi end) or closing (at the low end).
    """
    paths = []
    for curve in shadow.curves:
        if curve.kind is BoundaryKind.DEVICE_LIMIT:
            continue
        tilt = Motion.TILT_UP if curve.side is Side.UPPER else Motion.TILT_DOWN
        paths.append(BoundaryPath(shadow.part, shadow.state, curve, tilt, curve.phi_start, curve.phi_end))
        for start, end, increasing in _monotone_pieces(curve):
            opens = (curve.side is Side.UPPER) != increasing
            paths.append(BoundaryPath(shadow.part, shadow.state, curve, Motion.OPEN if opens else Motion.CLOSE,
                                      start, end))
    for vertical in shadow.phi_boundaries:
        if vertical.kind is BoundaryKind.DEVICE_LIMIT:
            continue
        motion = Motion.OPEN if vertical.side is Side.PHI_HIGH else Motion.CLOSE
        paths.append(BoundaryPath(shadow.part, shadow.state, vertical, motion, vertical.beta_start, vertical.beta_end))
    return paths


#: Spacing (rad of phi) of the samples that bracket a boundary curve's extrema.
EXTREMUM_SAMPLE_SPACING = 0.02

#: Step (rad) of the central differences whose zeros are a curve's extrema.
_DERIVATIVE_STEP = 1e-6


def _monotone_pieces(curve: BoundaryCurve) -> list[tuple[float, float, bool]]:
    """Split a boundary curve where it turns: (phi_start, phi_end, increasing) pieces.

    The turns are the zeros of the curve's derivative (central differences of its closed
    form), bracketed on a grid that includes the curve's ends.
    """
    if curve.kind is BoundaryKind.CATCH:       # -(pi/2 - phi/2) rises, +(pi/2 - phi/2) falls
        return [(curve.phi_start, curve.phi_end, curve.side is Side.LOWER)]
    step = min(_DERIVATIVE_STEP, 0.25 * (curve.phi_end - curve.phi_start))

    def slope(x: NDArray, _: NDArray | None = None) -> NDArray:
        x = np.clip(x, curve.phi_start + step, curve.phi_end - step)
        return curve.beta(x + step) - curve.beta(x - step)

    count = max(9, int(math.ceil((curve.phi_end - curve.phi_start) / EXTREMUM_SAMPLE_SPACING)) + 1)
    phi = np.linspace(curve.phi_start, curve.phi_end, count)
    rising = slope(phi) > 0.0
    turns = np.flatnonzero(rising[:-1] != rising[1:])
    extrema = solve_brackets(slope, phi[turns], phi[turns + 1], tolerance=1e-10).tolist() if turns.size else []
    cuts = [curve.phi_start, *extrema, curve.phi_end]
    directions = [bool(rising[0]), *(bool(rising[t + 1]) for t in turns)]
    return [(a, b, up) for a, b, up in zip(cuts[:-1], cuts[1:], directions) if b - a > SPLIT_TOLERANCE]


@dataclass(frozen=True)
class _Sample:
    """The outcome at one release point along a boundary path."""

    u: float
    key: tuple
    fall: mechanics.FallResult | None


def _release(path: BoundaryPath, us: list[float], limits: DeviceLimits, overshoot: float) -> list[_Sample]:
    """Release the part at the points past the boundary at parameters ``us``, and classify the outcomes.

    The key of a sample is (outcome, target, target_stable, crosses the hinge, within the
    limits); arcs split where it changes. One :func:`mechanics.release_from_state` call
    per point: the cost of a graph is dominated by these calls.
    """
    phis, betas = path.release_points(np.array(us), overshoot)
    samples = []
    for u, phi, beta in zip(us, phis.tolist(), betas.tolist()):
        if not 0.0 < phi < math.pi:
            samples.append(_Sample(u, ("outside",), None))
            continue
        fall = mechanics.release_from_state(path.part, path.source, phi, beta, limits.palm_length)
        crosses = False
        if fall.outcome == mechanics.OUTCOME_FALL:
            psi_start = float(flush_psi(path.source.edge_normal_angle, path.source.palm, phi))
            crosses = fall_crosses_hinge(path.part, phi, psi_start, fall.target_theta - beta, fall.direction)
        if fall.outcome == mechanics.OUTCOME_REST:
            samples.append(_Sample(u, ("rest",), fall))
            continue
        samples.append(_Sample(u, (fall.outcome, fall.target, fall.target_stable, crosses,
                                   limits.contains(phi, beta)), fall))
    return samples


#: Runs of one outcome narrower than this (rad of the path parameter) are slivers at a
#: degenerate placement (a probe right at an event) and are left out.
MIN_ARC_WIDTH = 1e-7

#: Most passes of finding events and sampling them along one path (a pass can reveal new targets).
EVENT_PASSES = 3

#: Spacing (rad of the path parameter) of the fine grid on which events along a path are bracketed.
EVENT_SAMPLE_SPACING = 0.01

#: An event is tested this far (rad of the path parameter) on either side: more than the
#: 1e-9 within which the mechanics merges coinciding kinks (at a support switch the
#: placement is a double flush and the outcome right at the event is degenerate).
EVENT_PROBE = 5e-9


@dataclass(frozen=True)
class _Event:
    """Where the outcome along a path may change: at ``low`` (== ``high``), or at a root of row ``row`` in between."""

    low: float
    high: float
    row: int = -1
    margin_only: bool = False      # can change the fall's margin only, not its outcome or target

    @property
    def centre(self) -> float:
        """Middle of the bracket."""
        return 0.5 * (self.low + self.high)


@dataclass(frozen=True)
class _PartTables:
    """Per-part data the samplers share: the states, and each state's phi events."""

    states: tuple[StateId, ...]
    alphas: NDArray
    is_left: NDArray
    phi_events: Mapping[StateId, NDArray]


class _PathSampler:
    """The outcomes along one boundary path, sampled where they can change.

    The outcome (see :func:`_release`) changes only at known events, in closed form:
    the release point crosses a device limit, the catch limit or the source's own
    condition 2 (a squeeze near a tangency of the boundary ends inside the shadow again);
    its phi passes a phi event of the source or of a target seen on the path (condition
    3 changes, kinks of U swap order, a corner arc of the hinge appears); or a kink
    between the start and the target (or just beyond it) becomes or stops being a
    minimum of U. The path is sampled on a grid; between two samples with one outcome
    and several events the gaps between the events are sampled too (a change there
    would need two events); a change between two samples is located by sampling either
    side of each event in between (the first that explains it), else by bisection to
    :data:`SPLIT_TOLERANCE`.
    """

    def __init__(self, path: BoundaryPath, limits: DeviceLimits, overshoot: float, tables: _PartTables) -> None:
        self.path, self.limits, self.overshoot, self.tables = path, limits, overshoot, tables
        low, high = sorted((path.u_start, path.u_end))
        inset = min(PATH_END_INSET, 0.25 * (high - low))
        self.low, self.high = low + inset, high - inset
        self.samples: dict[float, _Sample] = {}
        self.rows: list = []
        self.events: list[_Event] = []
        self.roots: dict[_Event, float | None] = {}

    def sample(self, us: list[float]) -> list[_Sample]:
        """Outcomes at parameters ``us`` (each evaluated once)."""
        new = sorted({u for u in us if u not in self.samples})
        for sample in _release(self.path, new, self.limits, self.overshoot):
            self.samples[sample.u] = sample
        return [self.samples[u] for u in us]

    def runs(self) -> list[list[_Sample]]:
        """The path split where the outcome changes: runs of samples with one outcome, in order."""
        count = max(ARC_MIN_SAMPLES, int(math.ceil((self.high - self.low) / ARC_SAMPLE_SPACING)) + 1)
        self.sample(np.linspace(self.low, self.high, count).tolist())
        targets: set[StateId] = set()
        kinks: set[StateId] = set()
        margin_kinks: set[StateId] = set()
        for _ in range(EVENT_PASSES):
            # The events depend on the targets and kinks seen; a pass can reveal new ones.
            samples = list(self.samples.values())
            new_targets = {s.fall.target for s in samples if s.fall is not None and s.fall.target is not None}
            new_kinks, new_margin_kinks = self._kinks_in_reach(samples)
            if self.events and new_targets <= targets and new_kinks <= kinks and new_margin_kinks <= margin_kinks:
                break
            targets |= new_targets
            kinks |= new_kinks
            margin_kinks |= new_margin_kinks
            self.events = self._find_events(targets, kinks, margin_kinks - kinks)
            centres = [e.centre for e in self.events if not e.margin_only]
            ordered = sorted(self.samples.values(), key=lambda s: s.u)
            gaps = []
            for left, right in zip(ordered[:-1], ordered[1:]):
                if left.key == right.key:
                    inside = [c for c in centres if left.u < c < right.u]
                    gaps += [0.5 * (x + y) for x, y in zip(inside[:-1], inside[1:])]
            self.sample(gaps)
            ordered = sorted(self.samples.values(), key=lambda s: s.u)
            for left, right in zip(ordered[:-1], ordered[1:]):
                if left.key != right.key:
                    self._resolve(left, right)
        runs: list[list[_Sample]] = []
        for sample in sorted(self.samples.values(), key=lambda s: s.u):
            if runs and sample.key == runs[-1][-1].key:
                runs[-1].append(sample)
            else:
                runs.append([sample])
        # Degenerate placements right at an event (e.g. a double flush) can give a different
        # outcome on one probe only: leave out such slivers and join their neighbours.
        kept: list[list[_Sample]] = []
        for run in runs:
            if run[-1].u - run[0].u < MIN_ARC_WIDTH and len(runs) > 1:
                continue
            if kept and kept[-1][-1].key == run[0].key:
                kept[-1].extend(run)
            else:
                kept.append(run)
        return kept

    def _resolve(self, left: _Sample, right: _Sample) -> None:
        """Sample the changes between ``left`` and ``right`` (different outcomes) until each is located."""
        low = left
        while low.key != right.key:
            high = right
            while high.u - low.u > SPLIT_TOLERANCE:      # find the first change after `low`
                root = self._first_root(low.u + EVENT_PROBE, high.u - EVENT_PROBE)
                if root is None:
                    middle = self.sample([0.5 * (low.u + high.u)])[0]
                    low, high = (middle, high) if middle.key == low.key else (low, middle)
                    continue
                before, after = self.sample([root - EVENT_PROBE, root + EVENT_PROBE])
                if before.key != low.key:
                    high = before
                    continue
                low = before
                if after.key != low.key:
                    high = after
                    break                               # the event explains the change
                low = after
            low = high

    def events_in(self, low: float, high: float) -> list[_Event]:
        """The events whose brackets meet [low, high], in order."""
        return [e for e in self.events if e.high >= low and e.low <= high]

    def root_of(self, event: _Event) -> float | None:
        """Where an event's function vanishes (refined on first use; None if it does not in its bracket)."""
        if event not in self.roots:
            self.roots[event] = self._refine(event)
        return self.roots[event]

    def _first_root(self, low: float, high: float) -> float | None:
        """The first root in (low, high) of an event that can change the outcome."""
        for event in self.events_in(low, high):
            if event.margin_only:
                continue
            root = self.root_of(event)
            if root is not None and low < root < high:
                return root
        return None

    def _refine(self, event: _Event) -> float | None:
        if event.row < 0:
            return event.low
        row = self.rows[event.row]

        def value(u: NDArray, _: NDArray) -> NDArray:
            return row(*self.path.release_points(u, self.overshoot))

        ends = value(np.array([event.low, event.high]), np.zeros(2, dtype=int))
        if not np.sign(ends[0]) * np.sign(ends[1]) <= 0:
            return None
        return float(solve_brackets(value, [event.low], [event.high], tolerance=0.1 * EVENT_PROBE)[0])

    # -- events --------------------------------------------------------------------------------

    def _find_events(self, targets: set[StateId], kinks: set[StateId], margin_kinks: set[StateId]) -> list[_Event]:
        """The events along the path, given the targets and the kinks seen so far (see :meth:`_kinks_in_reach`)."""
        path, limits, source = self.path, self.limits, self.path.source
        self.roots = {}
        events: list[_Event] = []
        if not isinstance(path.boundary, PhiBoundary):
            offset = path.release_point(self.low, self.overshoot)[0] - self.low
            phis = np.concatenate([[limits.phi_min, limits.phi_max]]
                                  + [self.tables.phi_events[s] for s in {source} | targets])
            events += [_Event(u, u) for u in (phis - offset).tolist() if self.low < u < self.high]
        # Sign changes: device limits and catch limit; the source's slopes (the fall's
        # direction follows the right one; both negative-positive means still at rest).
        self.rows = [lambda phi, beta: beta - limits.beta_min, lambda phi, beta: beta - limits.beta_max,
                     lambda phi, beta: np.asarray(catch_limit(phi)) - beta,
                     lambda phi, beta: np.asarray(catch_limit(phi)) + beta,
                     _slope_row(path.part, source, 0), _slope_row(path.part, source, 1)]
        count = max(17, int(math.ceil((self.high - self.low) / EVENT_SAMPLE_SPACING)) + 1)
        fine = np.linspace(self.low, self.high, count)
        phi, beta = path.release_points(fine, self.overshoot)
        for index, row in enumerate(self.rows):
            value = row(phi, beta)
            events += [_Event(float(fine[c]), float(fine[c + 1]), index)
                       for c in np.flatnonzero(np.sign(value[:-1]) * np.sign(value[1:]) < 0)]
        for kink in sorted((kinks | margin_kinks) - {source}, key=lambda s: (s.palm, s.edge_index)):
            # Where the kink becomes or stops being a minimum of U.
            left_row, right_row = _slope_row(path.part, kink, 0), _slope_row(path.part, kink, 1)
            left, right = left_row(phi, beta), right_row(phi, beta)
            minimum = (left < 0.0) & (right > 0.0)
            for cell in np.flatnonzero(minimum[:-1] != minimum[1:]):
                for row, value in ((left_row, left), (right_row, right)):
                    if np.sign(value[cell]) != np.sign(value[cell + 1]):
                        self.rows.append(row)
                        events.append(_Event(float(fine[cell]), float(fine[cell + 1]), len(self.rows) - 1,
                                             kink not in kinks))
        return sorted(events, key=lambda e: e.centre)

    def _kinks_in_reach(self, samples: list[_Sample]) -> tuple[set[StateId], set[StateId]]:
        """The kinks that decide the falls sampled: (their outcome and target, their margin).

        The target is decided by the kinks between the start and the target, the target
        and the first beyond it. The margin also by the kinks beyond the target up to the
        next local maximum of U and the first past it (one of them becoming a minimum
        moves the maximum: the margin jumps).
        """
        tables = self.tables
        outcome: set[StateId] = set()
        margin: set[StateId] = set()
        for sample in samples:
            fall = sample.fall
            if fall is None or fall.outcome != mechanics.OUTCOME_FALL:
                continue
            phi, beta = self.path.release_point(sample.u, self.overshoot)
            psi = np.where(tables.is_left, flush_psi(tables.alphas, Palm.LEFT, phi),
                           flush_psi(tables.alphas, Palm.RIGHT, phi))
            start = float(flush_psi(self.path.source.edge_normal_angle, self.path.source.palm, phi))
            offsets = np.mod(fall.direction * (psi - start), 2.0 * math.pi)
            reach = (fall.direction * (fall.target_theta - beta - start)) % (2.0 * math.pi)
            ahead = offsets > 1e-12
            within = ahead & (offsets <= reach + 1e-9)
            outcome.update(tables.states[k] for k in np.flatnonzero(within))
            beyond = np.flatnonzero(ahead & ~within)
            beyond = beyond[np.argsort(offsets[beyond])]
            if beyond.size:
                outcome.add(tables.states[int(beyond[0])])
            energy = mechanics.potential_energy(self.path.part, phi, beta, psi[beyond])
            for k, kink in enumerate(beyond):          # U rises from the target to the next maximum
                margin.add(tables.states[int(kink)])
                if k > 0 and energy[k] <= energy[k - 1]:
                    break
        return outcome, margin


def _slope_row(part: Part, kink: StateId, side: int):
    """U's left (side 0) or right (side 1) slope at ``kink``'s flush orientation, at (phi, beta)."""
    def row(phi: NDArray, beta: NDArray) -> NDArray:
        slopes = mechanics.flush_slopes(part, kink.edge_index, kink.palm, np.clip(phi, 1e-9, math.pi - 1e-9))
        a, b = slopes[2 * side], slopes[2 * side + 1]
        return a * np.sin(beta) + b * np.cos(beta)
    return row


def _arc_of_run(sampler: _PathSampler, run: list[_Sample]) -> TransitionArc | None:
    """The arc of one run of samples with one outcome (None: no arc there)."""
    path, limits, overshoot = sampler.path, sampler.limits, sampler.overshoot
    outcome_name, target, target_stable, crosses, inside = run[0].key if len(run[0].key) == 5 else (None,) * 5
    if outcome_name in (None, mechanics.OUTCOME_REST):
        return None     # outside the joint domain, or still inside the shadow (within an overshoot of a tangency)
    if outcome_name == mechanics.OUTCOME_FALL:
        outcome = ArcOutcome.FALL if target_stable else ArcOutcome.UNSUPPORTED
    else:
        outcome = ArcOutcome.DROP if outcome_name == mechanics.OUTCOME_DROP else ArcOutcome.UNSUPPORTED
    u_start, u_end = run[0].u, run[-1].u
    other = sorted((path.other_joint(u_start), path.other_joint(u_end)))
    u_middle = 0.5 * (u_start + u_end) if path.motion.is_tilt or isinstance(path.boundary, PhiBoundary) \
        else path.parameter(0.5 * (other[0] + other[1]))
    reasons = []
    if not inside:
        reasons.append(limits.violation(*path.release_point(u_middle, overshoot)) or "outside the device limits")
    if crosses and limits.forbid_hinge_crossing:
        reasons.append(HINGE_CROSSING_REASON)
    margin_min, margin_max = _margin_range(sampler, run) if outcome_name == mechanics.OUTCOME_FALL else (None, None)
    return TransitionArc(path.source, path.motion, path.boundary.kind, (other[0], other[1]), path.moved_joint(u_middle),
                         outcome, target, margin_min, margin_max, crosses, "; ".join(reasons), overshoot,
                         limits.palm_length, path, (u_start, u_end))


def _margin_range(sampler: _PathSampler, run: list[_Sample]) -> tuple[float, float]:
    """Smallest and largest energy margin along a run of falls with one target.

    The margin is smooth between events and can jump at them (a kink beyond the target
    becomes a minimum: a new local maximum appears before the old one). So the run's
    samples are completed with both sides of every event inside it, and an extreme at a
    sample between two others with no event in between is refined by
    :func:`_refine_extreme`.
    """
    key = run[0].key
    roots = sorted(r for r in (sampler.root_of(e) for e in sampler.events_in(run[0].u, run[-1].u))
                   if r is not None and run[0].u + EVENT_PROBE < r < run[-1].u - EVENT_PROBE)
    extra = sampler.sample([x for r in roots for x in (r - EVENT_PROBE, r + EVENT_PROBE)])
    samples = sorted({s.u: s for s in [*run, *(s for s in extra if s.key == key)]}.values(), key=lambda s: s.u)
    if len(samples) == 2 and samples[1].u - samples[0].u > SPLIT_TOLERANCE:
        samples.insert(1, sampler.sample([0.5 * (samples[0].u + samples[1].u)])[0])
    us = [s.u for s in samples]
    margins = [s.fall.energy_margin for s in samples]
    extremes = []
    for sign in (-1.0, 1.0):
        values = [sign * m for m in margins]
        i = int(np.argmax(values))
        smooth = [0 <= j < len(samples) and not any(min(us[i], us[j]) < r < max(us[i], us[j]) for r in roots)
                  for j in (i - 1, i + 1)]
        if all(smooth):
            best = _refine_extreme(sampler, key, [(us[j], values[j]) for j in (i - 1, i, i + 1)], sign)
        elif any(smooth):       # an event (a jump) on one side: search the smooth side only
            j = i - 1 if smooth[0] else i + 1
            best = _refine_one_sided(sampler, key, (us[i], values[i]), (us[j], values[j]), sign)
        else:
            best = values[i]
        extremes.append(sign * best)
    return extremes[0], extremes[1]


#: Most falls spent on refining one extreme of an arc's energy margin.
MARGIN_REFINEMENT_STEPS = 12

#: An extreme of the margin is located to this (rad of the path parameter).
MARGIN_TOLERANCE = 1e-6


def _refine_one_sided(sampler: _PathSampler, key: tuple, best: tuple[float, float], other: tuple[float, float],
                      sign: float) -> float:
    """Largest ``sign * margin`` between ``best`` (the larger end, at a jump) and ``other``.

    If the margin falls away from ``best``, that end is the extreme. Otherwise
    golden-section steps towards ``best`` until a point beats it (then
    :func:`_refine_extreme` on the bracket found), or the interval is small.
    """
    (a, fa), (b, fb) = best, other
    if abs(b - a) < 2.0 * MARGIN_TOLERANCE:
        return fa
    step = sampler.sample([a + math.copysign(MARGIN_TOLERANCE, b - a)])[0]
    if step.key != key or sign * step.fall.energy_margin <= fa:
        return fa       # falling away from the end: the end is the extreme
    for _ in range(MARGIN_REFINEMENT_STEPS):
        if abs(b - a) < MARGIN_TOLERANCE:
            break
        c = a + 0.381966 * (b - a)
        sample = sampler.sample([float(c)])[0]
        if sample.key != key:
            break
        fc = sign * sample.fall.energy_margin
        if fc > fa:
            low, high = sorted([(a, fa), (b, fb)])
            return _refine_extreme(sampler, key, [low, (c, fc), high], sign)
        b, fb = c, fc
    return fa


def _refine_extreme(sampler: _PathSampler, key: tuple, points: list[tuple[float, float]], sign: float) -> float:
    """Largest ``sign * margin`` near the middle of three points (u, sign * margin), the middle one the largest.

    Safeguarded successive parabolic interpolation: the parabola's vertex when it lies
    inside the bracket, a golden-section step into the larger side otherwise.
    """
    (a, fa), (x, fx), (b, fb) = points
    for _ in range(MARGIN_REFINEMENT_STEPS):
        if b - a < MARGIN_TOLERANCE:
            break
        denominator = (x - a) * (fx - fb) - (x - b) * (fx - fa)
        vertex = x - 0.5 * ((x - a) ** 2 * (fx - fb) - (x - b) ** 2 * (fx - fa)) / denominator \
            if denominator != 0.0 else x
        if not a < vertex < b or abs(vertex - x) < 0.1 * MARGIN_TOLERANCE:
            vertex = x + 0.381966 * ((b - x) if b - x > x - a else (a - x))
        sample = sampler.sample([float(vertex)])[0]
        if sample.key != key:
            break
        value = sign * sample.fall.energy_margin
        if value > fx:
            if vertex < x:
                b, fb = x, fx
            else:
                a, fa = x, fx
            x, fx = vertex, value
        elif vertex < x:
            a, fa = vertex, value
        else:
            b, fb = vertex, value
    return fx


def transition_arcs(shadows: Mapping[StateId, Shadow], limits: DeviceLimits,
                    overshoot: float = DEFAULT_OVERSHOOT) -> list[TransitionArc]:
    """Every arc leaving the given shadows (transitions, arcs the limits remove, drops, unsupported)."""
    paths = [path for shadow in shadows.values() for path in boundary_paths(shadow)]
    if not paths:
        return []
    part = paths[0].part
    states = tuple(mechanics.all_states(part))
    alpha = part.edge_normal_angles
    corners = np.mod(math.pi - np.mod(alpha - np.roll(alpha, 1), 2 * math.pi), 2 * math.pi)
    phi_events = {state: np.concatenate([palm_limit_openings(part, state, limits.palm_length),
                                         support_switch_openings(part, state), corners]) for state in states}
    tables = _PartTables(states, np.array([s.edge_normal_angle for s in states]),
                         np.array([s.palm is Palm.LEFT for s in states]), phi_events)
    arcs = []
    for path in paths:
        sampler = _PathSampler(path, limits, overshoot, tables)
        for run in sampler.runs():
            arc = _arc_of_run(sampler, run)
            if arc is not None:
                arcs.append(arc)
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

    def arcs_from(self, state: StateId) -> list[TransitionArc]:
        """The graph's arcs leaving ``state``."""
        return [data["arc"] for _, _, data in self.graph.out_edges(state, data=True)]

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
    domain_shadows = compute_shadows(part, limits.palm_length, PHI_DOMAIN, BETA_DOMAIN)
    shadows = compute_shadows(part, limits.palm_length, (limits.phi_min, limits.phi_max),
                              (limits.beta_min, limits.beta_max))
    arcs = tuple(transition_arcs(domain_shadows, limits, overshoot))
    graph = nx.MultiDiGraph(part=part.name)
    for state in mechanics.all_states(part):
        graph.add_node(state, state=state, label=state.label, shadow=shadows[state])
    for arc in arcs:
        if arc.is_transition:
            graph.add_edge(arc.source, arc.target, arc=arc, motion=arc.motion)
    return TransitionGraph(part, limits, overshoot, graph, shadows, domain_shadows, arcs)
