"""Reorientation plans: a region path in the transition graph, then joint motions.

Section 3.1 of the paper: search the transition graph for a sequence of
regions, move inside each region's shadow along straight segments to where the
next transition starts, cross the boundary with an overshoot, hold still while
the part settles, and end at the goal. The result is a time-parameterised
trajectory of the joints ``hinge`` (phi) and ``tilt`` (beta).

Every plan is replayed through the model (:func:`tracker.replay`) on dense
samples of its whole joint path before it is returned: a plan whose replay does
not visit exactly the planned states and end in the goal is never an output.
The replay of a segment from a state is memoised per planner, as are the paths
inside shadows and the search's edges: plans share most of their legs.

Choices, and why:

- An arc of the graph holds over an interval of the other joint; the planner
  tries a few points of it and keeps the most robust crossing: the smallest
  energy margin of the fall over every point where the part could let go
  between the boundary and the overshoot (friction holds it past the
  frictionless boundary), and the clearance of the approach. With hinge
  crossings forbidden, none of those falls may cross the hinge: an arc knows
  its hinge crossing only 1e-4 rad past the boundary, and a corner arc can
  open or close between the boundary and the overshoot.
- The overshoot is at least ``min_overshoot``. With a friction bound
  ``mu_max`` > 0 it is sized by friction statics (``_friction_crossing_at``):
  the smallest overshoot at which friction ``1.1 * mu_max`` can no longer hold
  the part in its state, with every let-go point before it falling into the
  same target without a frictional stop on the way (checked in the pymunk rig:
  cone_manipulator.core.experiments). Arcs without such an overshoot keep the
  frictionless rule plus the friction angle, marked unverified; the search
  takes them only when no verified sequence exists
  (:meth:`Planner.unverified_transitions` names them in a plan).
- With ``mu_max`` > 0 the palms stop ``min_overshoot`` past the boundary for a
  settle time before they go on to the overshoot (:meth:`Planner._pause_point`):
  a part with little friction falls there with the palms still. In the rig this
  turned two more of the example's 56 all-pairs plans robust to mu = 0.25, and
  with it the longer friction overshoots (``max_overshoot`` 0.8) pass the
  end-to-end tests at mu = 0 that failed without it.
- A flat start tilts the palm only ``flat_start_tilt`` past flat and holds the
  palms still while the part slides down to the hinge, wherever it lay: the slide
  ends in an impact, and a steeper palm (0.1 rad) tipped parts over on arrival.
  With ``mu_max`` > 0 the tilt then ramps on slowly (``flat_start_ramp_rate``) to
  ``flat_start_tilt`` past the friction angle: friction holds a part on a palm
  tilted less, and on the slow ramp a part starts to slide where the ramp passes
  its friction angle and arrives slowly. Such a start is friction-verified only
  if the shadow has room for the ramp and the part cannot tip over while it
  slides (:meth:`Planner._flat_start_friction_problem`).
- A goal without a configuration or theta ends at a point well inside the goal's shadow; where that
  shadow is in parts that do not connect (:meth:`Shadow.connected_extent`), inside the part the plan
  enters the goal state in (no path inside the shadow leads from one part to the other).
- Inside a shadow, paths keep ``clearance`` (rad of tilt) from its boundary
  where the shadow is wide enough, else half its local width. With ``mu_max`` >
  0 a squeeze (phi changing) slides the contacts along the palms against
  friction, which can lift one (:func:`_squeeze_lifts_contact`) and roll the
  part out of its state: such a move is replaced by a tilt to where the squeeze
  lifts nothing, the squeeze, and a tilt back; the search first looks for a
  crossing sequence whose legs are all safe. A plan that is not friction-verified
  in any of these ways says why (``Plan.friction_problems``).
"""

from __future__ import annotations

import enum
import functools
import heapq
import itertools
import math
import os
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable, Iterator, Mapping, NamedTuple, Sequence

import networkx as nx
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import mechanics
from .conventions import (GRAVITY, Palm, StateId, catch_limit, flat_palm_beta, flush_psi, palm_direction, palm_frames,
                          palm_normal, rotation, world_up_in_cone, wrap_angle)
from .graph import DeviceLimits, Motion, TransitionArc, TransitionGraph, build_transition_graph, falls_cross_hinge
from .part import Part
from .regions import Shadow
from .tracker import ReplayResult, replay
from .trajectory import JointTrajectory, time_parameterise

if TYPE_CHECKING:
    from .experiments import VerificationResult

Point = tuple[float, float]


class Objective(enum.IntEnum):
    """What a plan optimises; values match ``srv/Reorient`` (0 there means the default).

    Among the crossing sequences whose legs can be realised: MOST_ROBUST weighs each fall by its
    score (margin and clearances) and the motion a little; FEWEST_TRANSITIONS counts falls, ties broken
    by the motion; SHORTEST_MOTION the motion, measured along straight lines from the start through
    each crossing's approach and overshoot points to the goal (the detours of the paths inside the
    shadows are not counted, so another objective's plan can move the joints a little less).
    """

    MOST_ROBUST = 1
    FEWEST_TRANSITIONS = 2
    SHORTEST_MOTION = 3

    @classmethod
    def parse(cls, text: "str | int | Objective") -> "Objective":
        """Read ``most_robust`` / ``fewest_transitions`` / ``shortest_motion`` (or their values)."""
        if isinstance(text, (int, np.integer)):
            return cls(int(text))
        try:
            return cls[str(text).strip().upper().replace("-", "_")]
        except KeyError:
            choices = ", ".join(o.name.lower() for o in cls)
            raise ValueError(f"objective must be one of {choices}, got {text!r}") from None


class PlanError(enum.IntEnum):
    """Why a plan could not be made; values match ``srv/Reorient``'s error codes."""

    OK = 0
    INVALID_PART = 1
    INVALID_START = 2
    INVALID_GOAL = 3
    UNREACHABLE = 4
    OUT_OF_LIMITS = 5
    INVALID_REQUEST = 9


class PlanningError(Exception):
    """A request the planner cannot serve, with the error code and a human reason."""

    def __init__(self, code: PlanError, reason: str) -> None:
        """Keep the code next to the message."""
        super().__init__(reason)
        self.code = code
        self.reason = reason


@dataclass(frozen=True)
class PlannerSettings:
    """Device limits, speeds and the planner's geometric margins (see config/cone_manipulator.yaml).

    Attributes:
        limits: joint ranges, palm length, hinge-crossing rule.
        max_velocity: per-joint speed limits (hinge, tilt), rad/s; quasi-static: slow against gravity.
        max_acceleration: per-joint acceleration limits, rad/s^2.
        settle_time: hold after each fall, s.
        clearance: wanted tilt clearance from shadow boundaries along stable moves, rad.
        min_overshoot: smallest overshoot past a boundary, rad.
        max_overshoot: largest overshoot tried, rad.
        replay_step: largest joint step between replay samples, rad.
        sample_period: spacing of the trajectory's points, s.
        friction_release_factor: with ``mu_max`` > 0, friction ``factor * mu_max`` must be unable to
            hold the part in the source state at a crossing's overshoot point.
        friction_min_margin: with ``mu_max`` > 0, smallest normalised energy margin of the falls from
            the let-go points up to ``min_overshoot`` past the boundary, where a part with little
            friction falls (farther on the margin must be positive: friction brakes those falls).
        friction_catch_clearance: with ``mu_max`` > 0, smallest distance (rad of tilt) from the catch
            limit of those let-go points (without friction, a part that lands on a nearly level palm
            slides on).
        friction_hinge_clearance: with ``mu_max`` > 0, smallest palm coordinate of the target's
            contacts at the overshoot point, as a fraction of the part's radius (a vertex in the hinge
            wedges with friction when the cone moves on).
        flat_start_tilt: with a flat start, how far (rad) the first motion tilts the palm past flat, after
            which the palms hold still while the part slides down to the hinge (see
            :meth:`Planner._flat_slide_time`). Small, because the slide ends in an impact: in the rig,
            sliding 10 cm down a palm tilted 0.02 rad tipped the pentagon over into a neighbouring state
            on arrival; a whole 0.25 m palm at 0.006 rad arrives no faster (0.17 m/s).
        flat_start_ramp_rate: with a flat start and ``mu_max`` > 0, the tilt rate (rad/s) of the slow
            ramp from ``flat_start_tilt`` on to ``flat_start_tilt`` past the friction angle of
            ``friction_release_factor * mu_max`` (friction holds a part on a palm tilted less than
            its friction angle): a part with friction mu starts sliding where the ramp passes its
            friction angle and arrives at the hinge about as slowly as a frictionless part on a ramp
            from flat (0.3 m/s from 0.2 m at 0.02 rad/s).
        simulation_trials: simulated trials that :meth:`Planner.verify_by_simulation` runs (0: off).
        require_friction_verified: with ``mu_max`` > 0, refuse (UNREACHABLE, naming the transitions)
            rather than return a plan whose crossings are not all friction-verified. In the rig the
            friction-verified plans of the example part all reached their goal up to mu = 0.25; the
            others carry a warning and about a third of them did.
    """

    limits: DeviceLimits = field(default_factory=DeviceLimits)
    max_velocity: tuple[float, float] = (0.5, 0.5)
    max_acceleration: tuple[float, float] = (2.0, 2.0)
    settle_time: float = 0.8
    clearance: float = 0.05
    min_overshoot: float = 0.03
    max_overshoot: float = 0.8
    replay_step: float = 0.002
    sample_period: float = 0.02
    friction_release_factor: float = 1.1
    friction_min_margin: float = 0.02
    friction_catch_clearance: float = 0.1
    friction_hinge_clearance: float = 0.1
    flat_start_tilt: float = 0.006
    flat_start_ramp_rate: float = 0.02
    simulation_trials: int = 0
    require_friction_verified: bool = False

    def __post_init__(self) -> None:
        """Check the friction settings; ``simulation_trials`` becomes an int."""
        if not isinstance(self.require_friction_verified, (bool, np.bool_)):
            raise ValueError(f"require_friction_verified must be true or false, got {self.require_friction_verified!r}")
        trials = self.simulation_trials
        if isinstance(trials, bool) or not float(trials).is_integer() or trials < 0:
            raise ValueError(f"simulation_trials must be a whole number >= 0, got {trials!r}")
        object.__setattr__(self, "simulation_trials", int(trials))
        if not (math.isfinite(self.friction_release_factor) and self.friction_release_factor >= 1.0):
            raise ValueError(f"friction_release_factor must be >= 1, got {self.friction_release_factor}")
        for name in ("friction_min_margin", "friction_catch_clearance", "friction_hinge_clearance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")

    @classmethod
    def from_mapping(cls, values: Mapping) -> "PlannerSettings":
        """Settings from a flat mapping (a ROS parameter dict); unknown keys are an error."""
        values = dict(values)
        limit_keys = {k: values.pop(k) for k in list(values) if k in DeviceLimits.__dataclass_fields__}
        known = set(cls.__dataclass_fields__) - {"limits"}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown planner settings: {', '.join(sorted(unknown))}")

        def converted(name: str, value: Any) -> Any:
            try:
                return (tuple(float(x) for x in value) if name in ("max_velocity", "max_acceleration")
                        else value if name == "require_friction_verified" else float(value))
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a number (two for the speed and acceleration limits), "
                                 f"got {value!r}") from None

        kwargs = {k: converted(k, v) for k, v in values.items()}
        settings = cls(limits=DeviceLimits.from_mapping(limit_keys), **kwargs)
        for name in ("settle_time", "clearance", "min_overshoot", "max_overshoot", "replay_step",
                     "sample_period", "flat_start_tilt", "flat_start_ramp_rate"):
            value = getattr(settings, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if settings.min_overshoot > settings.max_overshoot:
            raise ValueError(f"min_overshoot ({settings.min_overshoot}) must not exceed max_overshoot "
                             f"({settings.max_overshoot})")
        if settings.flat_start_tilt < MIN_FLAT_START_TILT:
            raise ValueError(f"flat_start_tilt must be at least {MIN_FLAT_START_TILT} rad, "
                             f"got {settings.flat_start_tilt}")
        for name, (low, high), unit in (("max_velocity", SPEED_LIMIT_RANGE, "rad/s"),
                                        ("max_acceleration", ACCELERATION_LIMIT_RANGE, "rad/s^2")):
            value = getattr(settings, name)
            if len(value) != 2 or not all(low <= v <= high for v in value):
                raise ValueError(f"{name} must be two numbers (hinge, tilt) in [{low:g}, {high:g}] {unit}, "
                                 f"got {list(value)}")
        return settings

    @classmethod
    def from_params_file(cls, path: str | os.PathLike, node: str = "cone_planner") -> "PlannerSettings":
        """Settings from a ROS params file: the sections that apply to ``node``, as rcl reads them.

        Other parameters of the node (topics, timeouts) are skipped.
        """
        from .params_file import load_document, node_parameters

        with open(path, encoding="utf-8") as stream:
            document = load_document(stream.read()) or {}
        try:
            params = node_parameters(document, node)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        if params is None:
            raise ValueError(f"{path}: no '{node}: ros__parameters:' section")
        wanted = (set(cls.__dataclass_fields__) - {"limits"}) | set(DeviceLimits.__dataclass_fields__)
        return cls.from_mapping({k: v for k, v in params.items() if k in wanted})

    def with_palm_length(self, palm_length: float) -> "PlannerSettings":
        """The same settings with another palm length."""
        return replace(self, limits=DeviceLimits.from_mapping(self.limits.to_mapping() | {"palm_length": palm_length}))


@dataclass(frozen=True)
class PlanRequest:
    """What to plan (see ``srv/Reorient``).

    Attributes:
        start: the start state.
        start_configuration: (phi, beta) where the part rests at the start; None picks a point
            well inside the start shadow. With ``flat_start`` only its phi is used (the opening
            at which the palm lies flat); None lets the planner choose it.
        flat_start: the paper's start: the part lies on ``start``'s edge on that palm held
            horizontal, anywhere along it; the first motion brings it into three-point contact.
        goal: the goal state.
        goal_theta: exact world orientation wanted at the end, or None.
        goal_configuration: exact (phi, beta) wanted at the end, or None.
        objective: what to optimise.
        mu_max: friction coefficient the plan is meant to tolerate.
    """

    start: StateId
    goal: StateId
    start_configuration: Point | None = None
    flat_start: bool = False
    goal_theta: float | None = None
    goal_configuration: Point | None = None
    objective: Objective = Objective.MOST_ROBUST
    mu_max: float = 0.0


@dataclass(frozen=True)
class PlanStep:
    """One step of a plan: a stable move inside a shadow, or a transition (fall) across a boundary.

    ``configuration`` is where the step ends (for a transition: the overshoot point where the
    part settles); ``energy_margin`` is the smallest margin of the fall (m), 0 for stable moves.
    """

    from_state: StateId
    to_state: StateId
    motion: Motion
    configuration: Point
    energy_margin: float
    start_time: float = 0.0
    end_time: float = 0.0

    @property
    def is_transition(self) -> bool:
        """True for a fall into another state."""
        return self.motion is not Motion.STABLE_MOVE


@dataclass(frozen=True)
class Plan:
    """A verified plan: steps, the joint path, its trajectory, and what the model predicts.

    Attributes:
        steps: stable moves and transitions, in order.
        waypoints: the joint path (phi, beta), straight segments between the points.
        trajectory: the time-parameterised trajectory of (hinge, tilt).
        final_state, final_theta, final_configuration: where the part ends, by the model.
        warnings: e.g. that no plan with positive energy margins exists, or which transitions are
            not friction-verified for ``mu_max`` (:meth:`Planner.unverified_transitions`).
        friction_problems: why the plan is not friction-verified for its ``mu_max`` (each also in
            ``warnings``): crossings without a friction-verified overshoot, squeezes that lift a
            contact with friction, a flat start where friction holds or tips the part. Empty
            when it is verified (always with ``mu_max`` 0).
        planning_time: seconds spent planning (the simulation check, if any, not included).
        simulation: the simulated check of the plan (``settings.simulation_trials`` > 0), else None.
    """

    request: PlanRequest
    steps: tuple[PlanStep, ...]
    waypoints: NDArray[np.float64]
    trajectory: JointTrajectory
    final_state: StateId
    final_theta: float
    warnings: tuple[str, ...] = ()
    planning_time: float = 0.0
    simulation: "VerificationResult | None" = None
    friction_problems: tuple[str, ...] = ()

    @property
    def duration(self) -> float:
        """Cycle time of the reorientation, s."""
        return self.trajectory.duration

    @property
    def transitions(self) -> tuple[PlanStep, ...]:
        """Only the steps that are falls."""
        return tuple(s for s in self.steps if s.is_transition)

    @property
    def final_configuration(self) -> Point:
        """The cone configuration at the end."""
        return float(self.waypoints[-1, 0]), float(self.waypoints[-1, 1])


@dataclass(frozen=True)
class Crossing:
    """A chosen way to take one arc: approach point, boundary, overshoot point and margins."""

    source: StateId
    target: StateId
    motion: Motion
    approach: Point
    boundary: Point
    overshoot: Point
    margin: float            # smallest energy margin over the crossing points, m
    score: float             # robustness: smallest normalised margin, tempered by clearance


@dataclass(frozen=True)
class _Side:
    """Where a crossing meets its boundary: the point, the moved joint (0 phi, 1 beta), its direction, the depth."""

    boundary: Point
    axis: int
    sign: float
    depth: float

    @property
    def approach(self) -> Point:
        """The point ``depth`` back from the boundary, inside the source shadow."""
        return self.past(-self.depth)

    def past(self, overshoot: float) -> Point:
        """The point ``overshoot`` past the boundary in the motion's direction."""
        moved = list(self.boundary)
        moved[self.axis] += self.sign * overshoot
        return float(moved[0]), float(moved[1])


# ---------------------------------------------------------------------------------------------
# Geometry inside a shadow.

def _segment_samples(starts: Sequence[Point], ends: Sequence[Point], step: float,
                     with_ends: bool = True) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Samples of the segments ``starts[k]`` -> ``ends[k]`` at most ``step`` apart, without their starts.

    Each segment has ``max(2, ceil(length / step) + 1)`` evenly spaced samples, its ends
    included (``np.linspace`` of the parameter, computed the same way for all segments at
    once); returned are those after its start (and before its end unless ``with_ends``),
    concatenated segment after segment, and how many each segment gave. One segment (the most common
    call) and a few segments (a replay's) take a shorter way to the same values.
    """
    if len(starts) == 1:
        count = max(2, int(math.ceil(math.dist(starts[0], ends[0]) / step)) + 1)
        kept = count - (1 if with_ends else 2)
        t = np.arange(1, kept + 1) * (1.0 / (count - 1))
        if with_ends:
            t[-1] = 1.0
        t = t[:, None]
        return ((1.0 - t) * np.asarray(starts[0], dtype=float) + t * np.asarray(ends[0], dtype=float),
                np.array([kept], dtype=np.intp))
    if 1 < len(starts) <= _FEW_SEGMENTS:
        pieces = [_segment_samples([p], [q], step, with_ends) for p, q in zip(starts, ends)]
        return np.concatenate([samples for samples, _ in pieces]), np.concatenate([count for _, count in pieces])
    lengths = [math.dist(p, q) for p, q in zip(starts, ends)]
    counts = np.array([max(2, int(math.ceil(length / step)) + 1) for length in lengths], dtype=np.intp)
    kept = counts - (1 if with_ends else 2)
    segment = np.repeat(np.arange(len(counts)), kept)
    index = np.arange(segment.size) - np.repeat(np.cumsum(kept) - kept, kept) + 1       # 1 .. kept
    t = index * (1.0 / (counts - 1))[segment]
    if with_ends:
        t[np.cumsum(kept) - 1] = 1.0          # as np.linspace: the end exactly
    t = t[:, None]
    starts_, ends_ = np.asarray(starts, dtype=float).reshape(-1, 2), np.asarray(ends, dtype=float).reshape(-1, 2)
    return (1.0 - t) * starts_[segment] + t * ends_[segment], kept


#: Up to this many segments, :func:`_segment_samples` samples them one by one (numpy's per-call overhead).
_FEW_SEGMENTS = 4

#: :func:`_segments_inside` first tests every ``_COARSE_STRIDE``-th sample when it has more than this many.
_COARSE_FIRST = 1000
_COARSE_STRIDE = 8


def _crosses_vertical_boundary(shadow: Shadow, p: Point, ends: Sequence[Point]) -> NDArray[np.bool_]:
    """For each q of ``ends``: True when segment p-q meets one of the shadow's vertical boundaries.

    Exact, where the samples of :func:`_segments_inside` are not: the tilt clearance says nothing about a
    vertical boundary, so with a small threshold a segment can cut a step's corner between two samples.
    """
    crosses = np.zeros(len(ends), dtype=bool)
    if shadow.phi_boundaries and len(ends):
        phi, low, high = shadow.vertical_table
        points, segment, which = _points_at_openings(p, ends, phi)
        crosses[segment[(points[:, 1] >= low[which]) & (points[:, 1] <= high[which])]] = True
    return crosses


def _points_at_openings(p: Point, ends: Sequence[Point],
                        openings: NDArray) -> tuple[NDArray, NDArray[np.intp], NDArray[np.intp]]:
    """The points of the segments p-q (q of ``ends``) strictly between their ends at the given openings phi.

    Returns the points (K, 2), the index in ``ends`` of each one's segment and that in ``openings`` of its phi.
    """
    q = np.asarray(ends, dtype=float).reshape(-1, 2)
    d_phi = q[:, :1] - p[0]
    moves = d_phi != 0.0
    t = np.where(moves, (np.asarray(openings, dtype=float)[None, :] - p[0]) / np.where(moves, d_phi, 1.0), np.nan)
    segment, column = np.nonzero((t > 0.0) & (t < 1.0))
    t = t[segment, column][:, None]
    return (1.0 - t) * np.asarray(p, dtype=float) + t * q[segment], segment, column


#: Largest joint step between the samples :func:`_segments_inside` tests, rad.
_INSIDE_STEP = 0.004


def _test_points(shadow: Shadow, p: Point, ends: Sequence[Point], step: float) -> tuple[NDArray, NDArray[np.intp]]:
    """The points :func:`_segments_inside` tests on the segments p-q (q of ``ends``), and the index of each's segment.

    The samples at most ``step`` apart without the segments' ends, then the points at the openings where two
    boundary curves meet: there the bound has a corner that can reach between two samples.
    """
    samples, counts = _segment_samples([p] * len(ends), ends, step, with_ends=False)
    corners, segment_at, _ = _points_at_openings(p, ends, shadow.curve_openings)
    return (np.concatenate([samples, corners]),
            np.concatenate([np.repeat(np.arange(len(ends)), counts), segment_at]))


def _segments_inside(shadow: Shadow, p: Point, ends: Sequence[Point], threshold: float,
                     step: float = _INSIDE_STEP) -> NDArray[np.bool_]:
    """For each q of ``ends``: True when every sample of p-q but its endpoints is inside with clearance.

    And when p-q meets none of the shadow's vertical boundaries (:func:`_crosses_vertical_boundary`) and its
    points at the openings where two boundary curves meet are inside with clearance too.

    All segments are sampled at once and the shadow is evaluated for all of them together:
    with many samples, first every ``_COARSE_STRIDE``-th one (a segment failing there is out,
    as most are when the search looks far), then the remaining segments' samples.
    """
    samples, segment = _test_points(shadow, p, ends, step)
    inside = ~_crosses_vertical_boundary(shadow, p, ends)
    if len(samples) > _COARSE_FIRST:
        coarse = np.arange(0, len(samples), _COARSE_STRIDE)
        inside[segment[coarse[~(shadow.interior_tilt_clearance(samples[coarse, 0], samples[coarse, 1])
                                >= threshold)]]] = False
        left = inside[segment]
        samples, segment = samples[left], segment[left]
    if len(samples):
        inside[segment[~(shadow.interior_tilt_clearance(samples[:, 0], samples[:, 1]) >= threshold)]] = False
    return inside


def stable_path(shadow: Shadow, start: Point, end: Point, clearance: float) -> list[Point] | None:
    """Straight segments inside ``shadow`` from ``start`` to ``end`` (returned without ``start``).

    Tries the straight line, else follows the shadow's centre line over phi and
    shortcuts it greedily (from each route point, to the farthest route point it
    sees; candidates are tested in blocks of doubling size, farthest first). None
    when no such path exists (the points are not connected).
    """
    samples, _ = _test_points(shadow, start, [end], _INSIDE_STEP)
    few = len(samples) <= _COARSE_FIRST
    # The ends' clearances and (unless there are many) the straight segment's test points' in one evaluation of
    # the shadow: the same values as evaluated apart (elementwise), for one call's overhead less.
    points = np.concatenate([[start, end], samples]) if few else np.array([start, end])
    clearances, interior = shadow.clearances(points[:, 0], points[:, 1])
    threshold = min(clearance, 0.5 * float(clearances[0]), 0.5 * float(clearances[1]))
    if threshold <= 0.0:
        return None
    if few:
        straight = not _crosses_vertical_boundary(shadow, start, [end])[0] and bool(np.all(interior[2:] >= threshold))
    else:
        straight = bool(_segments_inside(shadow, start, [end], threshold)[0])
    if straight:
        return [end]
    phis = np.linspace(start[0], end[0], max(3, int(math.ceil(abs(end[0] - start[0]) / 0.02)) + 1))
    lower, upper = shadow.beta_bounds(phis)
    route = [start] + list(zip(phis.tolist(), (0.5 * (lower + upper)).tolist())) + [end]
    if any(not math.isfinite(p[1]) for p in route):
        return None
    path: list[Point] = []
    current = 0
    while current < len(route) - 1:
        last = len(route) - (2 if current == 0 else 1)        # the start does not see the end (tested above)
        candidates, size, nxt = list(range(last, current, -1)), 1, None
        while candidates and nxt is None:
            block, candidates, size = candidates[:size], candidates[size:], 2 * size
            seen = _segments_inside(shadow, route[current], [route[k] for k in block], threshold)
            nxt = block[int(np.argmax(seen))] if seen.any() else None
        if nxt is None:
            return None
        path.append(route[nxt])
        current = nxt
    return path


def _best_interior_point(shadow: Shadow, phi_candidates: NDArray, clearance: float) -> Point | None:
    """The centre of the widest slice among ``phi_candidates`` (capped at twice the clearance)."""
    lower, upper = shadow.beta_bounds(phi_candidates)
    width = np.where(np.isfinite(lower), upper - lower, -np.inf)
    if not np.any(width > 0):
        return None
    # Prefer slices wide enough; among them, the one nearest the middle of the wide phi range.
    wide = width >= min(4.0 * clearance, float(np.max(width)))
    index = np.flatnonzero(wide)[len(np.flatnonzero(wide)) // 2]
    return float(phi_candidates[index]), float(0.5 * (lower[index] + upper[index]))


# ---------------------------------------------------------------------------------------------
# Friction statics, for crossings meant to work up to a friction bound mu_max.
#
# A part at rest can stay where frictional contact forces balance gravity: each contact (a hull
# vertex on a palm line) pushes along n +- mu u (n the palm's inward normal, u along it), and
# gravity is balanced when (world up, zero torque about the CG) lies in the cone spanned by those
# wrenches. In R^3 that cone membership is decided by the triples of generators (Caratheodory).
# Checked against the pymunk rig (tilts and squeezes of three parts, mu 0.1 to 0.25): where the
# test says friction cannot hold the part, it left its state in all 142 cases; where it says it
# can, the rig held it in 55 of 71 tilts (squeezes slide the contacts and release more often).

#: Contacts: the two hull vertices nearest each palm line, if within this fraction of the radius.
_CONTACT_TOLERANCE = 1e-6
_GENERATOR_TRIPLES = np.array([(a, b, c) for a in range(8) for b in range(a + 1, 8) for c in range(b + 1, 8)])
#: Spacing of the let-go points along a crossing and of the friction values checked, rad and 1.
_LETGO_STEP = 0.02
_MU_STEP = 0.05
#: A fall is checked for a frictional stop from just after its start to this far (rad) before its target.
_JAM_END = 0.05
#: The fall into the target must turn the part by at least this (rad): else both states are one pose.
_MIN_FALL_ROTATION = 0.05
#: Largest joint step between the samples at which a squeeze is checked for lifting a contact, rad.
_SQUEEZE_CHECK_STEP = 0.01
#: A squeeze that lifts a contact over less than this much phi (rad) lets the part settle back in its state. In
#: the rig, the pentagon in states e3/left and e4/right, closed to phi 0.65 to 0.7 with a contact lifting from mu 0.1
#: over the last 0.01 to 0.08 rad, stayed in its state at every mu up to 0.25; in e0/right and e2/left, lifting over
#: 0.3 rad or more (closed from 1.55 to 1.2 at beta -0.52 and 0.52), it rolled out at mu >= 0.1.
_LIFT_SPAN = 0.15
#: With a friction bound, how many openings a flat start the planner places tries (the widest first).
_FLAT_START_OPENINGS = 6
#: Tilts tried for the squeeze of a friction-safe route inside a shadow.
_ROUTE_TILTS = 41
#: Crossings without a friction-verified overshoot keep the frictionless rule, scored this much lower.
_UNVERIFIED_SCORE_OFFSET = 10.0
#: Search cost of taking a crossing that is not verified for the requested mu_max.
_UNVERIFIED_COST = 1000.0


def _friction_can_hold(part: Part, phi: NDArray, beta: NDArray, psi: NDArray, mu: NDArray) -> NDArray[np.bool_]:
    """True where friction ``mu`` can hold the part at rest at cone orientation ``psi`` (rows broadcast)."""
    phi, beta, psi, mu = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=float)) for a in (phi, beta, psi, mu)))
    rows = np.arange(psi.size)
    cg = mechanics.cg_position(part, phi, psi)
    offsets = np.einsum("nij,vj->nvi", rotation(psi), np.asarray(part.hull_from_cg))      # vertex - CG
    columns = []
    for palm in Palm:
        normal, along = palm_normal(phi, palm), palm_direction(phi, palm)
        distance = np.einsum("nvi,ni->nv", cg[:, None, :] + offsets, normal)
        for index in np.argsort(distance, axis=1)[:, :2].T:
            lever = offsets[rows, index]
            touching = distance[rows, index] <= _CONTACT_TOLERANCE * part.radius
            for sign in (1.0, -1.0):
                force = normal + sign * mu[:, None] * along
                torque = (lever[:, 0] * force[:, 1] - lever[:, 1] * force[:, 0]) / part.radius
                columns.append(np.stack([force[:, 0], force[:, 1], torque], -1) * touching[:, None])
    generators = np.stack(columns, -1)                                                      # (N, 3, 8)
    triples = [tuple(generators[:, row, _GENERATOR_TRIPLES[:, k]] for row in range(3)) for k in range(3)]  # (N, T)
    up = world_up_in_cone(beta)
    determinant, weights = _balance_weights(*triples, up[:, :1], up[:, 1:])
    balanced = (np.abs(determinant) > 1e-12) & (weights[0] >= -1e-9) & (weights[1] >= -1e-9) & (weights[2] >= -1e-9)
    return np.any(balanced, axis=-1)


def _mu_key(mu_max: float) -> float:
    """A friction bound as the planner's caches key it: exactly the value computed with (-0.0 as 0.0).

    Not rounded: a cache keyed by a rounded bound would hold what the first bound of its key computed, and a
    request's answer would depend on the requests before it.
    """
    return float(mu_max) + 0.0


def _friction_grid(mu: float) -> NDArray[np.float64]:
    """The friction values checked up to ``mu``: every ``_MU_STEP`` and ``mu`` itself (read-only, memoised)."""
    return _friction_grid_of(float(mu).hex())


@functools.lru_cache(maxsize=64)
def _friction_grid_of(mu: str) -> NDArray[np.float64]:
    """:func:`_friction_grid` of the float ``mu`` given by its hex form (0.0 and -0.0 give different grids)."""
    value = float.fromhex(mu)
    grid = np.unique(np.round(np.append(np.arange(_MU_STEP, value, _MU_STEP), value), 9))
    grid.setflags(write=False)
    return grid


def _squeeze_lifts_contact(part: Part, state: StateId, phi: NDArray, beta: NDArray, opening: bool,
                           mu: ArrayLike) -> NDArray[np.bool_]:
    """True where opening (or closing) the cone with friction ``mu`` lifts a contact of ``state`` off its palm.

    As phi changes, the contacts slide along the palms (:func:`mechanics.flush_sliding_rates`)
    and friction ``mu`` acts on each against its sliding. Quasi-statically the three normal
    forces that balance gravity with those friction forces are determinate (three contacts,
    three equations); one below zero means that contact lifts: the part rolls off its state.
    Frictionless, a state inside its shadow has all three positive. In the rig: the
    pentagon's edge 0 on the right palm, closed at beta -0.52, lifted its edge at mu >= 0.1
    (here from mu 0.08 on) and rolled into a neighbouring state; tilted to beta >= 0.2 first,
    it closes with every normal force positive up to mu 0.25.

    ``phi``, ``beta`` and ``mu`` broadcast (the placement is computed at the shape of phi and
    beta: give many friction values as a trailing axis of ``mu`` against a (N, 1) phi); the
    three-by-three systems are solved in closed form (:func:`_balance_weights`).
    """
    phi, beta = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(beta, dtype=float))
    placement, rates = mechanics.flush_placements_and_rates(part, state, phi)
    frames = palm_frames(phi)
    (along_x, along_y), (normal_x, normal_y) = frames[state.palm]
    cg_x = placement.s_cg * along_x + placement.height * normal_x
    cg_y = placement.s_cg * along_y + placement.height * normal_y
    mu = np.asarray(mu, dtype=float)
    palm_forces = []          # per palm: its direction and the contact force of a contact on it
    for ((along_x, along_y), (normal_x, normal_y)), rate in zip((frames[state.palm], frames[state.palm.other]), rates):
        friction = mu * np.where(np.abs(rate) > 1e-12, np.sign(rate) * (1.0 if opening else -1.0), 0.0)
        palm_forces.append((along_x, along_y, normal_x - friction * along_x, normal_y - friction * along_y))
    columns = []
    # The two vertices of the flush edge slide together: one friction force for both, their levers differ.
    for s_contact, (along_x, along_y, force_x, force_y) in ((placement.s_first, palm_forces[0]),
                                                            (placement.s_second, palm_forces[0]),
                                                            (placement.s_other, palm_forces[1])):
        torque = ((s_contact * along_x - cg_x) * force_y - (s_contact * along_y - cg_y) * force_x) / part.radius
        columns.append((force_x, force_y, torque))
    up = world_up_in_cone(beta)
    determinant, forces = _balance_weights(*columns, up[..., 0], up[..., 1])
    return ~(np.abs(determinant) > 1e-12) | (forces[0] < 0.0) | (forces[1] < 0.0) | (forces[2] < 0.0)


Wrench = tuple[NDArray, NDArray, NDArray]


def _balance_weights(a: Wrench, b: Wrench, c: Wrench, up_x: NDArray,
                     up_y: NDArray) -> tuple[NDArray, tuple[NDArray, NDArray, NDArray]]:
    """Weights x with x0 a + x1 b + x2 c = (up_x, up_y, 0), and the system's determinant, by Cramer's rule.

    ``a``, ``b``, ``c`` are wrenches (force x, force y, torque), each component an array; all
    broadcast. Many tiny systems cost a few dozen array operations this way, where
    np.linalg's det and solve cost far more per call. The weights are not finite where the
    determinant is 0 (callers mask by the determinant).
    """
    (ax, ay, at), (bx, by, bt), (cx, cy, ct) = a, b, c
    minors = (by * ct - bt * cy, cy * at - ct * ay, ay * bt - at * by)      # each used twice
    determinant = ax * minors[0] + bx * minors[1] + cx * minors[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        weights = ((up_x * minors[0] + up_y * (bt * cx - bx * ct)) / determinant,
                   (up_x * minors[1] + up_y * (ct * ax - cx * at)) / determinant,
                   (up_x * minors[2] + up_y * (at * bx - ax * bt)) / determinant)
    return determinant, weights


def _fall_can_stop(part: Part, phi: float, beta: float, psi_start: float, fall: mechanics.FallResult,
                   mu: float) -> bool:
    """True when friction ``mu`` could stop the fall from ``psi_start`` in the valley before its target."""
    span = (fall.direction * (fall.target_theta - beta - psi_start)) % (2.0 * math.pi)
    if span <= 2e-3 + _JAM_END:
        return False
    psi = psi_start + fall.direction * np.linspace(1e-3, span - _JAM_END, max(3, math.ceil(span / 0.01)))
    return bool(np.any(_friction_can_hold(part, phi, beta, psi, mu)))


def is_friction_verified(crossing: Crossing) -> bool:
    """True unless the crossing is the frictionless fallback of an arc without a friction-verified one."""
    return crossing.score > -0.5 * _UNVERIFIED_SCORE_OFFSET


# ---------------------------------------------------------------------------------------------
# The planner.

#: Smallest flat-start tilt, rad: there the hold for the slide (``Planner._flat_slide_time``) is 15 s for a 0.25 m palm.
MIN_FLAT_START_TILT = 1e-3
#: Largest friction coefficient the package takes: a request's bound ``mu_max``, the simulated rig's friction (a
#: friction angle of 84 degrees; real palms are far below). The friction checks grow with mu_max (every 0.05 up
#: to it): at 1e6 a plan took 160 s of CPU, and larger values allocate gigabytes.
MAX_MU = 10.0
#: Range of each joint's speed limit (``max_velocity``), rad/s. Above it the simulated rig splits every physics
#: step into thousands of pymunk steps (at 1e300 rad/s its physics thread never finished one); below it a plan
#: takes days.
SPEED_LIMIT_RANGE = (1e-3, 10.0)
#: Range of each joint's acceleration limit (``max_acceleration``), rad/s^2 (at 1e-300 every plan failed).
ACCELERATION_LIMIT_RANGE = (1e-3, 100.0)

#: How many times the search may drop an unrealisable edge and search again.
MAX_SEARCH_ROUNDS = 50
#: How many in-shadow paths and replayed segments (each with its replays from the states it was replayed from) a
#: planner keeps (legs recur from plan to plan); a memo that would grow past this is emptied.
_CACHE_SIZE = 20000

#: Edges out of one search node: (next node, cost).
_Edges = list[tuple[int, float]]


class _Candidates(NamedTuple):
    """The crossings a search may take, and their indices by source and by target state."""

    crossings: list[Crossing]
    by_source: dict[StateId, list[int]]
    by_target: dict[StateId, list[int]]


class Planner:
    """Plans reorientations of one part under one set of settings (graph built once, on creation)."""

    def __init__(self, part: Part, settings: PlannerSettings | None = None,
                 graph: TransitionGraph | None = None) -> None:
        """Build (or take) the transition graph of ``part`` under the settings' device limits."""
        self.part = part
        self.settings = settings or PlannerSettings()
        self.graph = graph if graph is not None else build_transition_graph(part, self.settings.limits)
        self._crossings: dict[float, list[Crossing]] = {}
        self._unverified: dict[float, set[tuple[StateId, StateId, Point]]] = {}     # per crossing list, as its key
        self._candidate_lists: dict[tuple[float, bool], _Candidates] = {}
        self._edges: dict[tuple[float, bool, Objective], list[_Edges | None]] = {}
        self._paths: dict[tuple[StateId, Point, Point], tuple[Point, ...] | None] = {}
        self._replays: dict[tuple[Point, Point], dict[StateId, tuple[ReplayResult, int]]] = {}
        self._interiors: dict[tuple[StateId, tuple[float, float] | None], Point] = {}
        self._goal_ends: dict[tuple[StateId, float | None, Point, Point], Point] = {}     # _goal_point_after

    # -- public API -----------------------------------------------------------------------------

    def plan(self, request: PlanRequest) -> Plan:
        """A verified plan for ``request``; with ``settings.simulation_trials`` > 0 also checked on the rig.

        Raises:
            PlanningError: invalid start or goal, out of limits, or unreachable (with the reason).
        """
        began = time.perf_counter()
        if not (math.isfinite(request.mu_max) and 0.0 <= request.mu_max <= MAX_MU):
            raise PlanningError(PlanError.INVALID_REQUEST, f"mu_max must be a finite number in [0, {MAX_MU:g}], got "
                                                           f"{request.mu_max}")
        start_candidates = self._start_candidates(request)      # the start's problems are said before the goal's
        goal_point = self._goal_point(request)
        attempt = None
        for start_points in start_candidates:
            found = self._attempt(request, start_points, goal_point)
            attempt = attempt or found
            if found is not None and not found.friction_problems:
                attempt = found
                break
        if attempt is None:
            raise PlanningError(PlanError.UNREACHABLE, self._unreachable_reason(request))
        if attempt.friction_problems and self.settings.require_friction_verified:
            raise PlanningError(PlanError.UNREACHABLE,
                                f"no friction-verified plan exists for mu_max={request.mu_max:g} "
                                f"(require_friction_verified): " + "; ".join(p for _, p in attempt.friction_problems))
        warnings = list(attempt.warnings) + [f"{what} for mu_max={request.mu_max:g}: {problem}"
                                             for what, problem in attempt.friction_problems]
        start_points, steps, waypoints, holds = attempt.start_points, attempt.steps, attempt.waypoints, attempt.holds
        ramp = {2: self.settings.flat_start_ramp_rate} if request.flat_start and len(start_points) == 3 else None
        trajectory = time_parameterise(np.array(waypoints), holds, max_velocity=self.settings.max_velocity,
                                       max_acceleration=self.settings.max_acceleration,
                                       sample_period=self.settings.sample_period, merge_collinear=True,
                                       slow_segments=ramp)
        steps = self._timed(steps, trajectory)
        final_theta = mechanics.rest_pose(self.part, request.goal, *waypoints[-1]).theta
        plan = Plan(request, tuple(steps), np.array(waypoints), trajectory, request.goal, final_theta,
                    tuple(warnings), time.perf_counter() - began,
                    friction_problems=tuple(problem for _, problem in attempt.friction_problems))
        check = self.verify_by_simulation(plan)
        if check is None:
            return plan
        if not check.passed:
            warnings.append(f"simulation check: only {check.successes} of {check.trials} simulated trials at "
                            f"mu = {check.mu:g} reached the goal")
        return replace(plan, warnings=tuple(warnings), simulation=check)

    def _attempt(self, request: PlanRequest, start_points: list[Point], goal_point: Point) -> "_Attempt | None":
        """The search's plan from ``start_points`` (None: unreachable), with what makes it not friction-verified."""
        warnings: list[str] = []
        # With a friction bound, first only legs whose squeezes are friction-safe; then any.
        friction_modes = (True, False) if request.mu_max > 0 else (False,)
        for positive_only, friction_safe in itertools.product((True, False), friction_modes):
            result = self._search(request, start_points, goal_point, positive_only, friction_safe)
            if result is not None:
                break
        if result is None:
            return None
        if not positive_only:
            warnings.append("no plan with positive energy margins exists: this plan has a fall with a "
                            "margin <= 0, so the part may roll past its target")
        steps, waypoints, holds, unsafe_moves = result
        problems: list[tuple[str, str]] = []
        unverified = self._unverified_steps(request.mu_max, steps)
        if unverified:
            names = ", ".join(f"{s.from_state.label} -> {s.to_state.label}" for s in unverified)
            problems.append(("no sequence of friction-verified crossings was found",
                             f"the transitions {names} are not friction-verified and may fail at friction up to "
                             f"mu_max (the part may stay in its state or stop short of the target)"))
        if unsafe_moves:
            names = ", ".join(dict.fromkeys(state.label for state in unsafe_moves))
            problems.append(("the plan's squeezes are not friction-safe",
                             f"opening or closing the cone in {names} lifts a contact with friction up to mu_max "
                             f"(the part may roll out of its state), and no route that tilts first avoids that"))
        flat_start_problem = self._flat_start_friction_problem(request, start_points)
        if flat_start_problem is not None:
            problems.append(("the flat start is not friction-safe and may not bring the part to its start state",
                             flat_start_problem))
        return _Attempt(start_points, steps, waypoints, holds, tuple(warnings), tuple(problems))

    def crossings(self, mu_max: float = 0.0) -> list[Crossing]:
        """The best crossing of every arc of the graph for a friction bound (cached per mu_max)."""
        key = _mu_key(mu_max)
        if key not in self._crossings:
            found = []
            for arc in self.graph.arcs:
                crossing = self._best_crossing(arc, mu_max)
                if crossing is not None:
                    found.append(crossing)
            self._crossings[key] = found
        return self._crossings[key]

    def replay(self, plan: Plan) -> ReplayResult:
        """The model's prediction along the plan's whole joint path (dense samples)."""
        return self._replay_path(plan.request, plan.waypoints)

    def _replay_path(self, request: PlanRequest, waypoints: NDArray[np.float64]) -> ReplayResult:
        """:func:`tracker.replay` of the joint path through ``waypoints``, samples ``replay_step`` apart.

        The samples are the first waypoint (left out for a flat start: it lies on the catch
        boundary), then each segment's samples after its start. Segment by segment, the replay
        from a state is memoised (the model is deterministic and the legs between crossings
        recur from plan to plan); chained, the pieces give the replay of the whole sample path.
        A run of segments not memoised from the state it starts in is replayed in one go, up to
        the next segment memoised from any state (a plan from a new start configuration replays
        only its first leg: the legs after it recur).
        """
        transitions, state = [], request.start
        for piece, offset in self._replay_pieces(request, waypoints):
            transitions += [replace(t, index=t.index + offset) for t in piece.transitions]
            state = piece.final_state
        return ReplayResult(tuple(transitions), state)

    def _replay_pieces(self, request: PlanRequest,
                       waypoints: NDArray[np.float64]) -> Iterator[tuple[ReplayResult, int]]:
        """The memoised replay pieces (:meth:`_replay_path`) of the path's segments in turn, each with its offset.

        The offset is the index of the segment's first sample in the whole path, from which a piece's transitions are
        indexed; the pieces end where the part is lost.
        """
        points = [tuple(map(float, w)) for w in waypoints]
        segments = list(zip(points[:-1], points[1:]))
        if not request.flat_start:
            segments.insert(0, (points[0], points[0]))     # a zero-length segment: the first sample alone
        state, offset = request.start, 0
        for k, segment in enumerate(segments):
            if state is None:
                break
            if state not in self._replays.get(segment, {}):
                known = (j for j in range(k + 1, len(segments)) if segments[j] in self._replays)
                self._replay_segments(state, segments[k:next(known, len(segments))])
            piece, count = self._replays[segment][state]
            yield piece, offset
            state, offset = piece.final_state, offset + count

    def _replay_segments(self, state: StateId, segments: Sequence[tuple[Point, Point]]) -> None:
        """Replay ``segments`` from ``state`` in one :func:`tracker.replay` and memoise each segment's piece.

        A segment's piece is the part of the replay between its samples, from the state it starts
        in (what replaying it alone from that state gives: the model goes sample by sample).
        """
        samples, counts = _segment_samples([p for p, _ in segments], [q for _, q in segments],
                                           self.settings.replay_step)
        whole = replay(self.part, state, samples, self.settings.limits.palm_length).transitions
        if len(self._replays) + len(segments) > _CACHE_SIZE:
            self._replays.clear()
        offset, taken = 0, 0
        for (p, q), count in zip(segments, counts.tolist()):
            if state is None:
                break
            end = taken
            while end < len(whole) and whole[end].index < offset + count:
                end += 1
            piece = tuple(replace(t, index=t.index - offset) for t in whole[taken:end])
            final = piece[-1].to_state if piece else state
            self._replays.setdefault((p, q), {})[state] = (ReplayResult(piece, final), count)
            state, offset, taken = final, offset + count, end

    def unverified_transitions(self, plan: Plan) -> tuple[PlanStep, ...]:
        """The plan's falls whose crossings are not friction-verified for its ``mu_max`` (none when it is 0)."""
        return self._unverified_steps(plan.request.mu_max, plan.steps)

    def _unverified_steps(self, mu_max: float, steps: Sequence[PlanStep]) -> tuple[PlanStep, ...]:
        """The falls among ``steps`` whose crossings are not friction-verified for ``mu_max``."""
        if mu_max <= 0:
            return ()
        key = _mu_key(mu_max)            # that of crossings(mu_max): one set per crossing list
        if key not in self._unverified:
            self._unverified[key] = {(c.source, c.target, c.overshoot) for c in self.crossings(mu_max)
                                     if not is_friction_verified(c)}
        unverified = self._unverified[key]
        return tuple(s for s in steps if s.is_transition and (s.from_state, s.to_state, s.configuration) in unverified)

    def verify_by_simulation(self, plan: Plan, seed: int = 0) -> "VerificationResult | None":
        """Run ``plan`` ``settings.simulation_trials`` times on the pymunk rig at friction ``mu_max``.

        None when ``simulation_trials`` is 0. See :func:`experiments.verify_plan_by_simulation`.
        """
        if self.settings.simulation_trials <= 0:
            return None
        from .experiments import verify_plan_by_simulation   # imports pymunk only when asked for

        return verify_plan_by_simulation(self, plan, self.settings.simulation_trials, plan.request.mu_max, seed)

    # -- start and goal -------------------------------------------------------------------------

    def shadow(self, state: StateId) -> Shadow:
        """The shadow of ``state`` within the device limits."""
        return self.graph.shadows[state]

    def _within_limits(self, point: Point) -> bool:
        limits = self.settings.limits
        return limits.phi_min <= point[0] <= limits.phi_max and limits.beta_min <= point[1] <= limits.beta_max

    def _endpoint_shadow(self, state: StateId, which: str, code: PlanError) -> Shadow:
        """The shadow of the ``which`` ("start" or "goal") state; error ``code`` when it is empty or not the part's."""
        if state not in self.graph.shadows:
            raise PlanningError(code, f"{which} state {state} is not a state of part {self.part.name!r} (its states: "
                                      f"{', '.join(s.label for s in self.graph.states)})")
        shadow = self.shadow(state)
        if shadow.is_empty:
            raise PlanningError(code, f"{which} state {state} is never stable within the device limits")
        return shadow

    def _requested_point(self, configuration: Sequence[float], which: str, code: PlanError) -> Point:
        """A requested ``which`` ("start" or "goal") configuration: finite (else ``code``) and within the limits."""
        point = tuple(map(float, configuration))
        if not all(map(math.isfinite, point)):
            raise PlanningError(code, f"{which} configuration must be finite numbers")
        if not self._within_limits(point):
            raise PlanningError(PlanError.OUT_OF_LIMITS,
                                f"{which} configuration phi={point[0]:.4f}, beta={point[1]:.4f} is outside the "
                                f"device limits {self.settings.limits.describe()}")
        return point

    def _start_candidates(self, request: PlanRequest) -> list[list[Point]]:
        """The choices of the configurations the joint path starts with, best first.

        One point, or for a flat start two or three (flat, a little inside, the end of the ramp
        past the friction angle): one choice, except for a flat start with ``mu_max`` > 0 at an
        opening the planner chooses, which gets a few openings (:meth:`_flat_starts`).
        """
        shadow = self._endpoint_shadow(request.start, "start", PlanError.INVALID_START)
        if request.flat_start:
            phi = None
            if request.start_configuration is not None:     # the device's opening: its flat palm within the limits
                phi = float(request.start_configuration[0])
                self._requested_point((phi, float(flat_palm_beta(phi, request.start.palm))), "flat start",
                                      PlanError.INVALID_START)
            return self._flat_starts(request.start, shadow, phi, request.mu_max)
        if request.start_configuration is None:
            point = self._interior(shadow)
            return [[point]]
        point = self._requested_point(request.start_configuration, "start", PlanError.INVALID_START)
        check = mechanics.check_state(self.part, request.start, point[0], point[1],
                                      self.settings.limits.palm_length)
        if not check.stable:
            raise PlanningError(PlanError.INVALID_START,
                                f"start state {request.start} is not stable at phi={point[0]:.4f}, "
                                f"beta={point[1]:.4f}: {check.condition.name.lower().replace('_', ' ')}")
        return [[point]]

    def flat_start_configuration(self, state: StateId) -> Point:
        """Where a flat start of ``state`` begins: its palm horizontal at the planner's choice of phi.

        A device (or simulator) places the part there before executing a flat-start plan.
        """
        return self._flat_starts(state, self.shadow(state), None)[0][0]

    def _flat_starts(self, state: StateId, shadow: Shadow, phi: float | None,
                     mu_max: float = 0.0) -> list[list[Point]]:
        """Flat palm at phi0, then a pure tilt ``flat_start_tilt`` into the shadow: no fall wherever the part lay.

        With ``mu_max`` > 0 a third point: the end of the slow ramp on to ``flat_start_tilt`` past
        the friction angle (:meth:`_friction_start_depth`), as far as the shadow allows.
        ``phi`` fixes phi0 (the device's opening); None lets the planner choose: the widest slice
        first, and with ``mu_max`` > 0 then up to ``_FLAT_START_OPENINGS`` - 1 other openings
        spread over the flat palm's range (the moves that follow differ: some squeeze the part
        where friction lifts a contact).
        """
        extent = shadow.phi_extent
        phis = np.linspace(extent[0], extent[1], 101) if phi is None else np.array([float(phi)])
        flat = np.asarray(flat_palm_beta(phis, state.palm), dtype=float)
        lower, upper = shadow.beta_bounds(phis)
        edge = upper if state.palm is Palm.LEFT else lower
        touches = np.isfinite(edge) & (np.abs(edge - flat) < 1e-9)
        limits = self.settings.limits
        touches &= (flat >= limits.beta_min) & (flat <= limits.beta_max)
        if not touches.any():
            where = "within the device limits" if phi is None else f"at phi={float(phi):.4f}"
            raise PlanningError(PlanError.INVALID_START,
                                f"start state {state} cannot be reached from a flat {state.palm.label} palm {where} "
                                f"(its shadow does not reach the flat-palm tilt there)")
        width = np.where(touches, upper - lower, -np.inf)
        wanted = 4 * self.settings.clearance
        if mu_max > 0:
            wanted = max(wanted, self._friction_start_depth(mu_max) + self.settings.clearance)
        score = np.minimum(width, wanted) - 1e-3 * np.abs(phis - phis[touches].mean())
        best = int(np.argmax(score))
        indices = [best]
        if phi is None and mu_max > 0:
            others = np.unique(np.flatnonzero(touches)[np.linspace(0, touches.sum() - 1,
                                                                  _FLAT_START_OPENINGS - 1).astype(int)])
            indices += [int(i) for i in others[np.argsort(-score[others])] if i != best]
        into = -1.0 if state.palm is Palm.LEFT else 1.0      # the tilt direction from flat into the shadow
        starts = []
        for index in indices:
            phi0 = float(phis[index])
            depth = min(self.settings.flat_start_tilt, 0.5 * float(width[index]))
            if depth < MIN_FLAT_START_TILT:
                if index == best:
                    raise PlanningError(PlanError.INVALID_START,
                                        f"start state {state} cannot be reached from a flat {state.palm.label} palm: "
                                        f"its shadow there is only {float(width[index]):.2e} rad wide (a part lying "
                                        f"on the palm would need a tilt under {MIN_FLAT_START_TILT} rad and a very "
                                        f"long hold)")
                continue
            points = [(phi0, float(flat[index])), (phi0, float(flat[index]) + into * depth)]
            if mu_max > 0:
                room = float(width[index]) - min(self.settings.clearance, 0.5 * float(width[index]))
                ramp = min(self._friction_start_depth(mu_max), room)
                if ramp > depth:
                    points.append((phi0, float(flat[index]) + into * ramp))
            starts.append(points)
        return starts

    def _friction_start_depth(self, mu_max: float) -> float:
        """How far past flat a flat start's ramp goes so that friction up to ``mu_max`` cannot hold the part, rad."""
        return math.atan(self.settings.friction_release_factor * mu_max) + self.settings.flat_start_tilt

    def _flat_start_friction_problem(self, request: PlanRequest, start_points: Sequence[Point]) -> str | None:
        """Why a flat start may fail with friction up to ``request.mu_max`` (None: it is friction-verified).

        Two reasons: the start shadow is too thin for the ramp past the friction angle (friction
        holds the part on the palm, away from the hinge); or the part tips over while it slides.
        Sliding on its edge with friction mu, the part's contact force acts mu * h ahead of its
        CG's projection (h: the CG's height above the palm), so it tips over the downhill vertex
        when that is nearer than mu * h. In the rig: the pentagon's edges 0 on the left palm and 2 on
        the right (downhill vertex 0.14 h and 0.18 h ahead) tipped at mu = 0.19 and 0.25 from every
        start position, and slid into their state at mu <= 0.1.
        """
        if not request.flat_start or request.mu_max <= 0:
            return None
        (_, flat), (phi0, beta) = start_points[0], start_points[-1]
        needed = self._friction_start_depth(request.mu_max)
        if abs(beta - flat) < needed - 1e-12:
            return (f"the start shadow at the flat {request.start.palm.label} palm lets the tilt go only "
                    f"{abs(beta - flat):.3f} rad past flat (keeping clear of its boundary), under the {needed:.3f} rad "
                    f"at which friction up to mu_max cannot hold the part on the palm")
        placement = mechanics.rest_pose(self.part, request.start, phi0, beta).placement
        ahead = placement.s_cg - min(placement.s_first, placement.s_second)
        mu = self.settings.friction_release_factor * request.mu_max
        if mu * placement.height >= ahead:
            return (f"sliding down the palm on edge {request.start.edge_index} with friction {mu:.3g}, the part "
                    f"tips over its downhill vertex ({ahead / placement.height:.2f} CG heights ahead of the CG)")
        return None

    def _interior(self, shadow: Shadow, extent: tuple[float, float] | None = None) -> Point:
        """A point well inside ``shadow`` over phi in ``extent`` (None: all of it): a default start or goal; cached."""
        key = (shadow.state, extent)
        if key not in self._interiors:
            low, high = shadow.phi_extent if extent is None else extent
            point = _best_interior_point(shadow, np.linspace(low, high, 61), self.settings.clearance)
            if point is None:
                raise PlanningError(PlanError.INVALID_GOAL, f"state {shadow.state} has an empty shadow")
            self._interiors[key] = point
        return self._interiors[key]

    def _goal_point_after(self, request: PlanRequest, goal_point: Point, landing: Point) -> Point:
        """Where a plan ends whose part enters the goal state at ``landing`` (a fall's overshoot, or the start).

        ``goal_point``, unless the request fixes no goal configuration and the goal's shadow is in parts that do
        not connect (:meth:`Shadow.connected_extent`; the l bracket's e3/right), the landing in another part than
        ``goal_point``: no path inside the shadow leads there, so the plan ends in the landing's part, at its point
        well inside (or, with a goal theta, its widest point on the theta line; ``goal_point`` when the line
        misses that part). Cached per goal, theta, goal point and landing (the search asks for every crossing
        into the goal).
        """
        shadow = self.shadow(request.goal)
        if request.goal_configuration is not None or shadow.is_connected:
            return goal_point       # connected: goal_point (well inside the shadow) is in the landing's part
        key = (request.goal, request.goal_theta, goal_point, landing)
        if key not in self._goal_ends:
            if len(self._goal_ends) >= _CACHE_SIZE:
                self._goal_ends.clear()
            extent = shadow.connected_extent(*landing)
            if extent is None or extent == shadow.connected_extent(*goal_point):
                end = goal_point
            elif request.goal_theta is not None:
                end = self._theta_line_point(request.goal, shadow, request.goal_theta, extent) or goal_point
            else:
                end = self._interior(shadow, extent)
            self._goal_ends[key] = end
        return self._goal_ends[key]

    def _goal_point(self, request: PlanRequest) -> Point:
        shadow = self._endpoint_shadow(request.goal, "goal", PlanError.INVALID_GOAL)
        if request.goal_configuration is not None:
            point = self._requested_point(request.goal_configuration, "goal", PlanError.INVALID_GOAL)
            if not bool(shadow.contains(*point)):
                raise PlanningError(PlanError.INVALID_GOAL,
                                    f"goal state {request.goal} is not stable at phi={point[0]:.4f}, "
                                    f"beta={point[1]:.4f}")
            return point
        if request.goal_theta is not None:
            if not math.isfinite(request.goal_theta):
                raise PlanningError(PlanError.INVALID_GOAL, "goal theta must be a finite number")
            return self._goal_theta_point(request.goal, shadow, request.goal_theta)
        return self._interior(shadow)

    def _goal_theta_point(self, goal: StateId, shadow: Shadow, theta: float) -> Point:
        """The widest point of the shadow on the line theta(phi, beta) = theta of the flush state."""
        point = self._theta_line_point(goal, shadow, theta, shadow.phi_extent)
        if point is None:
            raise PlanningError(PlanError.INVALID_GOAL,
                                f"no cone configuration within the limits holds goal state {goal} at "
                                f"theta={theta:.4f}")
        return point

    @staticmethod
    def _theta_line_point(goal: StateId, shadow: Shadow, theta: float, extent: tuple[float, float]) -> Point | None:
        """The widest point of the shadow over phi in ``extent`` on the theta line of the flush state; None: none.

        The extent's ends are not tried: there a part of the shadow pinches or meets another part.
        """
        phis = np.linspace(extent[0], extent[1], 401)[1:-1]
        betas = np.asarray(wrap_angle(theta - np.asarray(flush_psi(goal.edge_normal_angle, goal.palm, phis))))
        clearance = shadow.tilt_clearance(phis, betas)
        clearance = np.where(np.isfinite(clearance), clearance, -np.inf)
        best = int(np.argmax(clearance))
        return (float(phis[best]), float(betas[best])) if clearance[best] > 0.0 else None

    # -- crossings ------------------------------------------------------------------------------

    def _overshoots(self, mu_max: float) -> NDArray[np.float64]:
        first = self.settings.min_overshoot + (math.atan(mu_max) if mu_max > 0 else 0.0)
        return np.unique(np.clip(first * np.array([1.0, 2.0, 4.0]), first, self.settings.max_overshoot))

    def _best_crossing(self, arc: TransitionArc, mu_max: float) -> Crossing | None:
        """The most robust crossing of ``arc`` over sample points of its interval.

        With ``mu_max`` > 0 a friction-verified crossing (:meth:`_friction_crossing_at`) when
        the arc has one; else the frictionless rule's, marked unverified (see
        :func:`is_friction_verified`) so that the search takes it only when it must.
        """
        low, high = arc.interval
        points = np.linspace(low, high, 7)[1:-1] if high - low > 1e-6 else [0.5 * (low + high)]
        if mu_max > 0:
            verified = [self._friction_crossing_at(arc, float(q), mu_max) for q in points]
            best = max((c for c in verified if c is not None), key=lambda c: c.score, default=None)
            if best is not None:
                return best
        crossings = [self._crossing_at(arc, float(q), mu_max) for q in points]
        best = max((c for c in crossings if c is not None), key=lambda c: c.score, default=None)
        if best is None or mu_max <= 0:
            return best
        return replace(best, score=best.score - _UNVERIFIED_SCORE_OFFSET)

    def _approach(self, arc: TransitionArc, q: float) -> "_Side | None":
        """The boundary point of ``arc`` at ``q`` and the approach point inside the source shadow, or None.

        The approach lies ``min(clearance, half the shadow's depth there)`` back from the boundary
        along the motion's axis; None when that is under 1e-4 rad or outside the shadow.
        """
        shadow = self.shadow(arc.source)
        boundary = arc.boundary_point(q)
        axis = 1 if arc.motion.is_tilt else 0
        sign = 1.0 if arc.motion in (Motion.TILT_UP, Motion.OPEN) else -1.0
        depth = min(self.settings.clearance, 0.5 * self._depth_inside(shadow, boundary, axis, sign))
        side = _Side(boundary, axis, sign, depth)
        if depth <= 1e-4 or not bool(shadow.contains(*side.approach)):
            return None
        return side

    def _releases(self, source: StateId, points: Sequence[Point]) -> list[mechanics.FallResult]:
        """:func:`mechanics.release_from_state` from ``source`` at each of ``points``, in one vectorised call."""
        table = np.asarray(points, dtype=float).reshape(-1, 2)
        return mechanics.releases_from_states(self.part, mechanics.state_index(self.part, source), table[:, 0],
                                              table[:, 1], self.settings.limits.palm_length).results(self.part)

    def _falls_into(self, arc: TransitionArc, points: Sequence[Point]) -> list[mechanics.FallResult] | None:
        """The falls from ``points`` when all of them reach the arc's target, stable there; else None.

        None too when one of them slides over the hinge and the limits forbid that
        (:meth:`_forbidden_hinge_crossings`).
        """
        falls = self._releases(arc.source, points)
        if any(fall.outcome != mechanics.OUTCOME_FALL or fall.target != arc.target or not fall.target_stable
               for fall in falls) or self._forbidden_hinge_crossings(arc.source, points, falls).any():
            return None
        return falls

    def _forbidden_hinge_crossings(self, source: StateId, points: Sequence[Point],
                                   falls: Sequence[mechanics.FallResult]) -> NDArray[np.bool_]:
        """Per fall from ``source`` at ``points``: it slides over the hinge and the limits forbid that.

        An arc's hinge crossing is that of its falls from the boundary; a crossing's let-go points reach
        from just past the boundary to its own overshoot (up to ``max_overshoot``), and where a corner
        arc opens or closes in between (at phi = a hull vertex's interior angle) their falls can cross
        the hinge when the arc's do not: e.g. the rectangle's e0/left -> e1/right opening from phi 1.476
        at mu 0.2, let go past pi/2 (without this check 0 to 12 crossings of each library part at mu 0
        and 0.2 had such let-go points).
        """
        crosses = np.zeros(len(falls), dtype=bool)
        fallen = [k for k, fall in enumerate(falls) if fall.outcome == mechanics.OUTCOME_FALL]
        if not self.settings.limits.forbid_hinge_crossing or not fallen:
            return crosses
        table = np.asarray(points, dtype=float).reshape(-1, 2)[fallen]
        psi = flush_psi(source.edge_normal_angle, source.palm, table[:, 0])
        target_psi = np.array([falls[k].target_theta for k in fallen]) - table[:, 1]
        crosses[fallen] = falls_cross_hinge(self.part, table[:, 0], psi, target_psi,
                                            np.array([falls[k].direction for k in fallen]))
        return crosses

    def _crossing_at(self, arc: TransitionArc, q: float, mu_max: float) -> Crossing | None:
        """Crossing of ``arc`` at other-joint value ``q``, or None when no overshoot works there.

        Every point between the boundary and the overshoot must release the part into the
        arc's target, stable there, with a positive or (at worst) the same-signed margin and,
        with ``forbid_hinge_crossing``, without sliding over the hinge, and the target must
        stay stable from the boundary to the overshoot point.
        """
        side = self._approach(arc, q)
        if side is None:
            return None
        target_shadow = self.shadow(arc.target)
        for overshoot in self._overshoots(mu_max):
            landing = side.past(float(overshoot))
            if not self._within_limits(landing):
                break
            lets_go = [side.past(float(x)) for x in np.linspace(1e-6, overshoot, 4)]
            if not _segments_inside(target_shadow, lets_go[0], [landing], 0.0, step=0.002)[0] \
                    or not bool(target_shadow.contains(*landing)):
                continue
            falls = self._falls_into(arc, lets_go)
            if falls is None:
                continue
            return self._scored(arc, side, landing, falls)
        return None

    def _scored(self, arc: TransitionArc, side: "_Side", landing: Point,
                falls: Sequence[mechanics.FallResult]) -> Crossing:
        """The crossing landing at ``landing``, scored by its smallest margin and its clearances."""
        margin = float(min(f.energy_margin for f in falls))
        landing_clearance = float(self.shadow(arc.target).tilt_clearance(*landing))
        score = (min(margin / self.part.radius, 0.2) + 0.05 * min(landing_clearance, self.settings.clearance)
                 + 0.05 * side.depth)
        return Crossing(arc.source, arc.target, arc.motion, side.approach, side.boundary, landing, margin, score)

    def _friction_crossing_at(self, arc: TransitionArc, q: float, mu_max: float) -> Crossing | None:
        """A crossing of ``arc`` at ``q`` that works for every friction up to ``mu_max``, or None.

        The overshoot is the smallest (from ``min_overshoot`` in steps of 0.02 rad up to
        ``max_overshoot``) at which friction ``friction_release_factor * mu_max`` can no longer hold
        the part in the source state, such that from every let-go point between the boundary and
        it (where a part with less friction lets go) the fall reaches the target, stable, with a
        positive margin (and, with ``forbid_hinge_crossing``, without sliding over the hinge), and
        cannot be stopped by that friction on the way; the let-go points of a
        part with (almost) no friction have margins of at least ``friction_min_margin`` and keep
        ``friction_catch_clearance`` from the catch limit, the target's contacts keep
        ``friction_hinge_clearance`` from the hinge at the overshoot, and the part turns by at
        least 0.05 rad.
        """
        side = self._approach(arc, q)
        if side is None:
            return None
        settings = self.settings
        source, target, target_shadow = arc.source, arc.target, self.shadow(arc.target)
        part = self.part
        overshoots = 1e-6 + _LETGO_STEP * np.arange(int((settings.max_overshoot - 1e-6) // _LETGO_STEP) + 1)
        offsets = np.arange(0.002, overshoots[-1] + 1e-9, 0.002)
        direction = np.zeros(2)
        direction[side.axis] = side.sign
        line = np.asarray(side.boundary) + offsets[:, None] * direction
        in_target = np.logical_and.accumulate(target_shadow.contains(line[:, 0], line[:, 1]))
        line_index = np.searchsorted(offsets, overshoots, side="right") - 1
        mus = _friction_grid(mu_max)
        points: list[Point] = []
        falls: list[mechanics.FallResult] = []
        flush: list[float] = []
        holds: list[NDArray[np.bool_]] = []       # per let-go point: can each friction value of mus hold it
        can_stop: dict[tuple[int, int], bool] = {}

        def stops(i: int, j: int) -> bool:
            """True when friction ``mus[j]`` can stop the fall from let-go point ``i`` (memoised)."""
            if (i, j) not in can_stop:
                can_stop[i, j] = _fall_can_stop(part, *points[i], flush[i], falls[i], float(mus[j]))
            return can_stop[i, j]

        # The let-go points up to the first outside the limits or the target's shadow (where this fails), and
        # their releases in one vectorised call.
        let_go_points: list[Point] = []
        for overshoot, index in zip(overshoots, line_index):
            point = side.past(float(overshoot))
            if not self._within_limits(point) or (index >= 0 and not in_target[index]):
                break
            let_go_points.append(point)
        releases = self._releases(source, let_go_points) if let_go_points else []
        over_hinge = self._forbidden_hinge_crossings(source, let_go_points, releases)
        for overshoot, point, fall, crosses in zip(overshoots, let_go_points, releases, over_hinge):
            frictionless = overshoot <= settings.min_overshoot    # where a part with (almost) no friction falls
            if fall.outcome != mechanics.OUTCOME_FALL or fall.target != target or not fall.target_stable or crosses \
                    or fall.normalised_margin < (settings.friction_min_margin if frictionless else 1e-9) \
                    or (frictionless and catch_limit(point[0]) - abs(point[1]) < settings.friction_catch_clearance):
                return None
            psi = mechanics.rest_pose(part, source, point[0], point[1]).psi
            points.append(point)
            falls.append(fall)
            flush.append(psi)
            if overshoot < settings.min_overshoot \
                    or abs(math.remainder(fall.target_theta - point[1] - psi, 2.0 * math.pi)) < _MIN_FALL_ROTATION \
                    or min(c.s for c in mechanics.rest_pose(part, target, *point).contacts) \
                    < settings.friction_hinge_clearance * part.radius - 1e-9 * part.radius \
                    or _friction_can_hold(part, point[0], point[1], psi, settings.friction_release_factor * mu_max)[0]:
                continue
            table = np.array(points[len(holds):])
            count = len(table)
            holds += list(_friction_can_hold(part, np.repeat(table[:, 0], len(mus)), np.repeat(table[:, 1], len(mus)),
                                             np.repeat(flush[len(holds):], len(mus)),
                                             np.tile(mus, count)).reshape(count, len(mus)))
            let_go = np.argmin(np.array(holds), axis=0)       # where a part with each friction value lets go
            if any(stops(i, j) for j, i in enumerate(let_go.tolist())):
                continue
            return self._scored(arc, side, point, falls)
        return None

    @staticmethod
    def _depth_inside(shadow: Shadow, boundary: Point, axis: int, sign: float) -> float:
        """How far the shadow extends back from the boundary along the motion's axis."""
        if axis == 1:
            lower, upper = shadow.beta_bounds(np.array([boundary[0]]))
            return float(upper[0] - lower[0])
        steps = np.linspace(0.0, 0.5, 101)[1:]
        phis = boundary[0] - sign * steps
        inside = shadow.contains(phis, np.full_like(phis, boundary[1]))
        outside = np.flatnonzero(~inside)
        return float(steps[outside[0] - 1]) if outside.size and outside[0] > 0 else (
            0.0 if outside.size else float(steps[-1]))

    # -- search ---------------------------------------------------------------------------------

    def _cost(self, objective: Objective, crossing: Crossing, distance: float) -> float:
        penalty = 0.0 if is_friction_verified(crossing) else _UNVERIFIED_COST
        if objective is Objective.FEWEST_TRANSITIONS:
            return 1.0 + 1e-3 * distance + penalty
        if objective is Objective.SHORTEST_MOTION:
            return distance + 1e-3 + penalty
        return 1.0 + 0.02 / max(crossing.score, 1e-3) + 0.05 * distance + penalty

    def _search(self, request: PlanRequest, start_points: list[Point], goal_point: Point, positive_only: bool,
                friction_safe: bool = False):
        """Cheapest crossing sequence whose in-shadow paths exist; None when there is none.

        Dijkstra over the crossings (nodes) from a start node to a goal node; the edges between
        crossings and their costs are the same for every request and cached per crossing list
        and objective (:meth:`_crossing_edges`); ``positive_only`` keeps the crossings with positive
        energy margins. Each edge that a leg cannot realise (with ``friction_safe``: without a
        squeeze that lifts a contact with friction up to ``mu_max``) is dropped and the search
        repeated.
        """
        candidates = self._candidates(request.mu_max, positive_only)
        crossings = candidates.crossings
        successors = self._crossing_edges(request.mu_max, positive_only, request.objective)
        entry = start_points[-1]

        def goal_cost(point: Point) -> float:
            # The last leg's motion, without what a crossing costs: >= 0, as Dijkstra needs (SHORTEST_MOTION's
            # cost has no 1 per crossing to take off).
            no_motion = self._cost(request.objective, _NO_CROSSING, 0.0)
            end = self._goal_point_after(request, goal_point, point)
            return self._cost(request.objective, _NO_CROSSING, math.dist(point, end)) - no_motion

        start_edges = [(_GOAL_NODE, goal_cost(entry))] if request.start == request.goal else []
        start_edges += [(i, self._cost(request.objective, crossings[i], math.dist(entry, crossings[i].approach)
                                       + math.dist(crossings[i].approach, crossings[i].overshoot)))
                        for i in candidates.by_source.get(request.start, [])]
        goal_edges = {i: goal_cost(crossings[i].overshoot) for i in candidates.by_target.get(request.goal, [])}

        def edges(node: int) -> list[tuple[int, float]]:
            if node == _START_NODE:
                return start_edges
            return ([(_GOAL_NODE, goal_edges[node])] if node in goal_edges else []) + successors(node)

        removed: set[tuple[int, int]] = set()
        for _ in range(MAX_SEARCH_ROUNDS):
            nodes = _shortest_path(edges, removed)
            if nodes is None:
                return None
            try:
                return self._build(request, start_points, goal_point, [crossings[n] for n in nodes[1:-1]],
                                   friction_safe)
            except _BrokenLeg as broken:
                removed.add((nodes[broken.leg], nodes[broken.leg + 1]))
        return None

    def _candidates(self, mu_max: float, positive_only: bool) -> _Candidates:
        """The crossings for ``mu_max``, or only those with positive energy margins, indexed by state (cached)."""
        key = (_mu_key(mu_max), positive_only)
        if key not in self._candidate_lists:
            crossings = self.crossings(mu_max)
            crossings = [c for c in crossings if c.margin > 0.0] if positive_only else crossings
            by_source: dict[StateId, list[int]] = {}
            by_target: dict[StateId, list[int]] = {}
            for i, c in enumerate(crossings):
                by_source.setdefault(c.source, []).append(i)
                by_target.setdefault(c.target, []).append(i)
            self._candidate_lists[key] = _Candidates(crossings, by_source, by_target)
        return self._candidate_lists[key]

    def _crossing_edges(self, mu_max: float, positive_only: bool, objective: Objective) -> Callable[[int], _Edges]:
        """Per crossing of :meth:`_candidates`, the (next crossing, cost) edges out of its overshoot.

        Each crossing's edges are computed when the search first leaves it (a search visits only
        the crossings cheaper to reach than the goal) and cached.
        """
        key = (_mu_key(mu_max), positive_only, objective)
        crossings, by_source, _ = self._candidates(mu_max, positive_only)
        edges = self._edges.setdefault(key, [None] * len(crossings))

        def successors(i: int) -> _Edges:
            found = edges[i]
            if found is None:
                c = crossings[i]
                found = edges[i] = [(j, self._cost(objective, crossings[j],
                                                   math.dist(c.overshoot, crossings[j].approach)
                                                   + math.dist(crossings[j].approach, crossings[j].overshoot)))
                                    for j in by_source.get(c.target, [])]
            return found

        return successors

    def _build(self, request: PlanRequest, start_points: list[Point], goal_point: Point,
               chosen: list[Crossing], friction_safe: bool = False):
        """Steps, waypoints and holds for a crossing sequence, and the states whose moves are not friction-safe.

        Raises:
            _BrokenLeg: leg i (from the i-th node of the search path to the next) cannot be
                realised inside its shadow (with ``friction_safe``: without a squeeze that lifts
                a contact with friction), or the model's replay leaves the plan there.
        """
        waypoints: list[Point] = list(start_points)
        holds: list[float] = [0.0] * len(start_points)
        steps: list[PlanStep] = []
        unsafe_moves: list[StateId] = []
        state, point = request.start, start_points[-1]
        if request.flat_start:
            first_tilt = abs(start_points[1][1] - start_points[0][1])
            holds[1] = self._flat_slide_time(first_tilt)
            if len(start_points) == 3:      # after the ramp: the slide of a part with friction mu_max
                excess = abs(start_points[2][1] - start_points[0][1]) - math.atan(request.mu_max)
                holds[2] = self._flat_slide_time(max(excess, first_tilt))
            steps.append(PlanStep(state, state, Motion.STABLE_MOVE, point, 0.0))
        end = self._goal_point_after(request, goal_point, chosen[-1].overshoot if chosen else start_points[-1])
        legs = [(c.approach, c) for c in chosen] + [(end, None)]
        for leg, (target_point, crossing) in enumerate(legs):
            found = self._stable_path(state, point, target_point, request.mu_max)
            if found is None:
                raise _BrokenLeg(leg)
            path, safe = found
            if not safe:
                if friction_safe:
                    raise _BrokenLeg(leg)
                unsafe_moves.append(state)
            if math.dist(point, target_point) > 1e-9:
                waypoints += path
                holds += [0.0] * len(path)
                steps.append(PlanStep(state, state, Motion.STABLE_MOVE, target_point, 0.0))
            if crossing is None:
                break
            pause = self._pause_point(crossing) if request.mu_max > 0 else None
            if pause is not None:
                waypoints.append(pause)
                holds.append(self.settings.settle_time)
            waypoints.append(crossing.overshoot)
            holds.append(self.settings.settle_time)
            steps.append(PlanStep(state, crossing.target, crossing.motion, crossing.overshoot, crossing.margin))
            state, point = crossing.target, crossing.overshoot
        predicted, final_state = [], request.start       # the replay's transitions (their indices are not needed)
        for piece, _ in self._replay_pieces(request, np.array(waypoints)):
            predicted += [(t.from_state, t.to_state) for t in piece.transitions]
            final_state = piece.final_state
        planned = [(s.from_state, s.to_state) for s in steps if s.is_transition]
        if predicted != planned or final_state != request.goal:
            # The first transition the model does not confirm breaks its leg.
            raise _BrokenLeg(next((i for i, (p, q) in enumerate(zip(predicted, planned)) if p != q),
                                  max(len(planned) - 1, 0)))
        return steps, waypoints, holds, unsafe_moves

    def _flat_slide_time(self, excess_tilt: float) -> float:
        """The hold after a flat start's tilt: twice a slide down the whole palm, then the settle time, s.

        ``excess_tilt`` is the palm's tilt past the friction angle of the slowest part to wait for
        (past flat for a frictionless one): the part accelerates at g sin(excess) / cos(friction
        angle), at least g sin(excess).
        The part may lie anywhere on the palm; the palms wait until it has reached the hinge and
        come to rest before they move on (an unbounded palm gives no bound: the settle time only).
        Twice: the impact at the hinge can send the part back up the palm (in the rig, a part
        arriving from 0.2 m rebounded 5 cm), and it comes down again in less than the first slide.
        """
        length = self.settings.limits.palm_length
        if not math.isfinite(length):
            return self.settings.settle_time
        slide = math.sqrt(2.0 * length / (GRAVITY * math.sin(excess_tilt)))
        return 2.0 * slide + self.settings.settle_time

    def _pause_point(self, crossing: Crossing) -> Point | None:
        """Where a crossing of a plan with ``mu_max`` > 0 pauses for a settle time (None: no pause).

        A friction-sized overshoot is long (up to ``max_overshoot``); a part with little friction
        lets go just past the boundary and would fall while the palms still move at speed, which
        carried it past its target in simulation. Pausing ``min_overshoot`` past the boundary lets
        such a part fall with the palms still; a part that friction holds there lets go later on.
        """
        step = np.subtract(crossing.overshoot, crossing.boundary)
        length = float(np.linalg.norm(step))
        if length <= self.settings.min_overshoot + 1e-9:
            return None
        pause = np.asarray(crossing.boundary) + step * (self.settings.min_overshoot / length)
        return float(pause[0]), float(pause[1])

    def _stable_path(self, state: StateId, start: Point, end: Point,
                     mu_max: float = 0.0) -> tuple[list[Point], bool] | None:
        """:func:`stable_path` in ``state``'s shadow with the planner's clearance, and whether it is friction-safe.

        With ``mu_max`` > 0 the path's squezes must not lift a contact with friction up to
        ``friction_release_factor * mu_max`` (:func:`_squeeze_lifts_contact`); when the straight
        path's do, a route that tilts first, squeezes at a tilt where that is safe and tilts on
        (:meth:`_friction_safe_route`) replaces it; without one the path is kept, not friction-safe.
        Cached.
        """
        key = (state, start, end, _mu_key(mu_max))
        if key not in self._paths:
            if len(self._paths) >= _CACHE_SIZE:
                self._paths.clear()
            path = stable_path(self.shadow(state), start, end, self.settings.clearance)
            safe = True
            if path is not None and mu_max > 0 and not self._squeezes_hold(state, [start] + path, mu_max):
                route = self._friction_safe_route(state, start, end, mu_max)
                path, safe = (path, False) if route is None else (route, True)
            self._paths[key] = None if path is None else (tuple(path), safe)
        cached = self._paths[key]
        return None if cached is None else (list(cached[0]), cached[1])

    def _squeezes_hold(self, state: StateId, points: Sequence[Point], mu_max: float) -> bool:
        """True when no squeeze along the path through ``points`` rolls the part out of ``state`` with friction.

        A squeeze rolls it out when it lifts a contact (:func:`_squeeze_lifts_contact`, friction up
        to ``friction_release_factor * mu_max``) over ``_LIFT_SPAN`` of phi or more without a break.
        """
        mus = _friction_grid(self.settings.friction_release_factor * mu_max)
        for p, q in zip(points[:-1], points[1:]):
            if abs(q[0] - p[0]) <= 1e-12:
                continue                      # a pure tilt slides no contact
            samples, _ = _segment_samples([p], [q], _SQUEEZE_CHECK_STEP)
            samples = np.concatenate([[p], samples])
            lifts = _squeeze_lifts_contact(self.part, state, samples[:, :1], samples[:, 1:], q[0] > p[0], mus)
            lifted = np.flatnonzero(lifts.any(axis=1))
            if lifted.size == 0:
                continue
            runs = np.split(lifted, np.flatnonzero(np.diff(lifted) > 1) + 1)     # consecutive lifted samples
            spans = [abs(samples[min(r[-1] + 1, len(samples) - 1), 0] - samples[max(r[0] - 1, 0), 0]) for r in runs]
            if max(spans) >= _LIFT_SPAN:
                return False
        return True

    def _friction_safe_route(self, state: StateId, start: Point, end: Point, mu_max: float) -> list[Point] | None:
        """Tilt to some beta*, squeeze there from start's phi to end's, tilt to end: the shortest such safe route.

        Each leg must stay inside the shadow with the clearance :func:`stable_path` keeps, and
        the squeeze must hold with friction (:meth:`_squeezes_hold`). None when no beta* works.
        """
        shadow = self.shadow(state)
        phis = np.linspace(start[0], end[0], 21)
        lower, upper = shadow.beta_bounds(phis)
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            return None
        ends = shadow.tilt_clearance(np.array([start[0], end[0]]), np.array([start[1], end[1]]))
        threshold = min(self.settings.clearance, 0.5 * float(ends[0]), 0.5 * float(ends[1]))
        tilts = np.linspace(float(np.min(lower)), float(np.max(upper)), _ROUTE_TILTS)
        for tilt in sorted(tilts.tolist(), key=lambda b: abs(b - start[1]) + abs(b - end[1])):
            route = [(start[0], tilt), (end[0], tilt), end]
            legs = zip([start] + route[:-1], route)
            if all(_segments_inside(shadow, p, [q], threshold)[0] for p, q in legs if math.dist(p, q) > 1e-12) \
                    and self._squeezes_hold(state, [route[0], route[1]], mu_max):
                return [p for p, q in zip(route, [start] + route[:-1]) if math.dist(p, q) > 1e-12]
        return None

    def _timed(self, steps: list[PlanStep], trajectory: JointTrajectory) -> list[PlanStep]:
        """Steps with start and end times read off the trajectory."""
        ends = _times_at(trajectory, [step.configuration for step in steps])
        return [replace(step, start_time=start, end_time=end) for step, start, end in zip(steps, [0.0] + ends, ends)]

    def _unreachable_reason(self, request: PlanRequest) -> str:
        reachable = nx.descendants(self.graph.graph, request.start) | {request.start}
        if request.goal not in reachable:
            removed = [a for a in self.graph.removed if a.target == request.goal]
            hint = f" ({len(removed)} arcs into it were removed by device limits)" if removed else ""
            return (f"goal state {request.goal} cannot be reached from {request.start}: no sequence of "
                    f"transitions within the device limits leads there{hint}")
        crossings = nx.DiGraph([(c.source, c.target) for c in self.crossings(request.mu_max)])
        crossings.add_node(request.start)
        crossed = nx.descendants(crossings, request.start) | {request.start}
        if request.goal not in crossed:
            # The search takes only arcs with a crossing (_crossing_at, _friction_crossing_at): none left the set.
            names = ", ".join(dict.fromkeys(f"{a.source.label} -> {a.target.label}" for a in self.graph.arcs
                                            if a.source in crossed and a.target not in crossed))
            why = ("none is friction-verified, and no overshoot of min_overshoot plus the friction angle"
                   if request.mu_max > 0 else "no overshoot from min_overshoot to max_overshoot")
            return (f"goal state {request.goal} is in the graph's reach from {request.start}, but not with "
                    f"mu_max={request.mu_max:g}: the arcs out of the states reachable from the start ({names}) have no "
                    f"crossing ({why} past their boundary lands the part in the target's shadow within the device "
                    f"limits with every point on the way releasing it into the target"
                    + (", none of them sliding over the hinge (forbidden)" if self.settings.limits.forbid_hinge_crossing
                       else "") + ")")
        return (f"goal state {request.goal} is in the graph's reach from {request.start}, but no sequence of "
                f"transitions could be realised inside the shadows with a verified replay")


_START_NODE, _GOAL_NODE = -1, -2


class _Attempt(NamedTuple):
    """A plan from one choice of start points, before its trajectory is timed."""

    start_points: list[Point]
    steps: list[PlanStep]
    waypoints: list[Point]
    holds: list[float]
    warnings: tuple[str, ...]
    friction_problems: tuple[tuple[str, str], ...]     # (what is not friction-verified, why) per problem


def _shortest_path(edges: Callable[[int], Sequence[tuple[int, float]]],
                   removed: set[tuple[int, int]]) -> list[int] | None:
    """Dijkstra from the start node to the goal node over ``edges(node)`` without the ``removed`` edges.

    Ties go to the node pushed first, in edge order, as in networkx's Dijkstra.
    """
    done: set[int] = set()
    best: dict[int, float] = {_START_NODE: 0.0}
    previous: dict[int, int] = {}
    order = itertools.count(1)
    fringe: list[tuple[float, int, int]] = [(0.0, 0, _START_NODE)]
    while fringe:
        distance, _, node = heapq.heappop(fringe)
        if node in done:
            continue
        done.add(node)
        if node == _GOAL_NODE:
            path = [node]
            while path[-1] in previous:
                path.append(previous[path[-1]])
            return path[::-1]
        for successor, cost in edges(node):
            if successor in done or (removed and (node, successor) in removed):
                continue
            total = distance + cost
            if successor not in best or total < best[successor]:
                best[successor] = total
                previous[successor] = node
                heapq.heappush(fringe, (total, next(order), successor))
    return None


def _times_at(trajectory: JointTrajectory, points: Sequence[Point]) -> list[float]:
    """For each of ``points`` in turn: the first trajectory time at which the joints are there, from the previous on.

    From time 0 for the first point; where a point is not reached, the trajectory's duration (a plan's
    steps are timed one after the other). The distances of all points from all trajectory points are
    computed at once.
    """
    times, positions = trajectory.times, trajectory.positions
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    # The Euclidean distance as np.linalg.norm computes it (x * x + y * y), by components: a reduction over an
    # axis of two is slow.
    dx, dy = positions[:, 0] - points[:, :1], positions[:, 1] - points[:, 1:]
    near = np.sqrt(dx * dx + dy * dy) < 1e-9
    found, after = [], 0.0
    for row in near:
        first = int(np.searchsorted(times, after - 1e-12))
        candidates = np.flatnonzero(row[first:])
        after = float(times[first + candidates[0]]) if candidates.size else float(trajectory.duration)
        found.append(after)
    return found


class _BrokenLeg(Exception):
    """Leg ``leg`` of a candidate crossing sequence cannot be realised (search removes that edge)."""

    def __init__(self, leg: int) -> None:
        super().__init__(f"leg {leg} cannot be realised")
        self.leg = leg


_NO_CROSSING = Crossing(StateId(-1, 0.0, Palm.LEFT), StateId(-1, 0.0, Palm.LEFT), Motion.STABLE_MOVE,
                        (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 0.0, 1.0)
