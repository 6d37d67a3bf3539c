"""Quasi-static prediction of the part's state along a joint motion.

One place for "what does the model say the part does when the cone moves":
the planner replays every plan through :func:`replay` before returning it, and
the planner node's object-state estimate follows the measured joint angles
with a :class:`ModelTracker` (:meth:`ModelTracker.measure`).

Between two measured samples the tracker needs the joint path in between; the
samples may be seconds apart (a subscriber that falls behind a simulation
faster than real time keeps only the latest few), and a straight move between
them (a chord) can cut a corner of the path, miss a crossing or make one the
palms never made. So while a trajectory is executed (:meth:`ModelTracker.expect`)
the tracker follows the trajectory's own path, sampled at most
:data:`TRACK_STEP` apart, up to the point where the sample is on it: one within
:data:`PATH_TOLERANCE` of the sample (and, for a sample with velocities, whose
velocity is within :data:`VELOCITY_TOLERANCE` of them), among the points of the
trajectory times the samples' stamps allow (the palms follow the trajectory in
time: between two samples its time advances as much as their stamps, within
:data:`TIME_SLACK`; a non-finite stamp sets no bound). Of several passes through
the sample's point, the first is taken: a wrong choice only makes the model
late (the next sample's time window keeps every pass, and the model follows
the path from the pass it took), where a later one would skip the loop between.

What remains ambiguous: the start of the trajectory is not bounded in time (the
driver may start it late: a loaded node, sim time far faster than real time),
so until a sample puts the joints past its first point every pass the stamps
allow so far is a candidate. Velocities tell apart passes in opposite
directions and the joints before the start (at rest) from a pass in motion, not
two passes at rest (a waypoint the path stops at twice, or its start where it
comes back to it), nor samples without velocities: then the model stays on the
first pass until a sample on the path beyond it. The model never goes back on
the path: joints that do (another trajectory taking them back) are off it once further back
than the tolerances (with velocities, at once). Joints that stop on the path
stay on it while samples come less than :data:`TIME_SLACK` apart (with
velocities only where the path is slower than :data:`VELOCITY_TOLERANCE`, near
a waypoint), the model at their point: right, though not the plan.

Samples off the path (another trajectory, a tracking
error beyond the tolerances) end path following: from then on the tracker
moves straight from sample to sample, in steps of :data:`TRACK_STEP`, which can
cut a corner of the path between sparse samples.

Non-finite joint positions are refused (ValueError) before the tracker changes: a NaN tilt would otherwise
read as a drop, and a NaN sample on the expected path would end path following.

Rule (docs/cone-model.md): while the current state is stable the part stays in
it (theta follows the flush orientation); when it stops being stable the part
is released at rest in its flush orientation and falls quasi-statically to the
next minimum of U, or drops / becomes unsupported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .conventions import StateId, flush_theta
from .mechanics import (OUTCOME_FALL, OUTCOME_REST, OUTCOME_UNSUPPORTED, FallResult, release_from_state,
                        stable_along)
from .part import Part
from .trajectory import JointTrajectory, subdivided

#: The tracker moves in steps of at most this between the points it checks, rad (the planner's replay step).
TRACK_STEP = 0.002
#: A measured sample is on the expected path where a point of the path is this close to it in each joint, rad
#: (the driver's tolerance at a trajectory's start). Noise in the measured positions must stay below a third of it:
#: on a noisy sample the model may go a point ahead, and a sample as far the other way is still to be on the path.
PATH_TOLERANCE = 1e-2
#: Between two samples the trajectory's time advances as much as their stamps, within this, s.
TIME_SLACK = 0.1
#: A measured sample with velocities is on the expected path where a point of the path moves this close to them in
#: each joint, rad/s (a fifth of the planner's default speed; room for a controller's tracking lag and noise).
VELOCITY_TOLERANCE = 0.1
#: The expected path's points are at most this far apart in time too, s (the velocities of neighbouring points
#: then differ by at most the acceleration limit times this: 0.02 rad/s at the planner's default).
PATH_TIME_STEP = 0.01


@dataclass(frozen=True)
class Transition:
    """A change of state predicted at sample ``index`` (configuration ``phi``, ``beta``)."""

    index: int
    phi: float
    beta: float
    from_state: StateId
    to_state: StateId | None
    outcome: str
    energy_margin: float | None


@dataclass
class ModelTracker:
    """Follows the part's predicted state as the cone configuration changes.

    Attributes:
        part: the part.
        state: the current state, None once the part is lost (dropped or unsupported).
        palm_length: palm length for condition 3, m.
        transitions: every state change so far.
    """

    part: Part
    state: StateId | None
    palm_length: float = math.inf
    transitions: list[Transition] = field(default_factory=list)
    phi: float = float("nan")
    beta: float = float("nan")
    _samples: int = 0
    _path: _ExpectedPath | None = field(default=None, repr=False, compare=False)

    @property
    def lost(self) -> bool:
        """True once the part has dropped or become unsupported."""
        return self.state is None

    @property
    def theta(self) -> float | None:
        """Predicted world orientation of the part (the current state's flush orientation)."""
        if self.state is None or math.isnan(self.phi):
            return None
        return float(flush_theta(self.state.edge_normal_angle, self.state.palm, self.phi, self.beta))

    def update(self, phi: float, beta: float) -> Transition | None:
        """Move the cone to (phi, beta); return the transition it causes, if any."""
        _require_finite(np.array([phi, beta], dtype=float))
        index = self._move(phi, beta)
        if self.state is None or bool(stable_along(self.part, self.state, phi, beta, self.palm_length)):
            return None
        return self._release(index)

    def _move(self, phi: float, beta: float) -> int:
        """Count the sample and take its configuration; its index."""
        index = self._samples
        self._samples += 1
        self.phi, self.beta = float(phi), float(beta)
        return index

    def _release(self, index: int) -> Transition:
        """The current state is not stable at the current configuration: the part falls (or is lost)."""
        result: FallResult = release_from_state(self.part, self.state, self.phi, self.beta, self.palm_length)
        if result.outcome not in (OUTCOME_FALL, OUTCOME_REST):
            to_state, outcome = None, result.outcome
        elif result.target_stable:
            to_state, outcome = result.target, result.outcome
        else:  # the well it falls into lies beyond the palms
            to_state, outcome = None, OUTCOME_UNSUPPORTED
        transition = Transition(index, self.phi, self.beta, self.state, to_state, outcome, result.energy_margin)
        self.state = transition.to_state
        self.transitions.append(transition)
        return transition

    def follow(self, positions: ArrayLike) -> list[Transition]:
        """Update through every row (phi, beta) of ``positions``; the transitions they cause.

        Same result as calling :meth:`update` row by row; stretches in which the current
        state stays stable are checked at once (:func:`mechanics.stable_along`).
        """
        positions = _require_finite(np.asarray(positions, dtype=float).reshape(-1, 2))
        found: list[Transition] = []
        start = 0
        while start < len(positions) and self.state is not None:
            stable = stable_along(self.part, self.state, positions[start:, 0], positions[start:, 1],
                                  self.palm_length)
            unstable = np.flatnonzero(~stable)
            end = start + (int(unstable[0]) if unstable.size else len(stable))
            self._samples += end - start
            self.phi, self.beta = (float(v) for v in positions[end - 1]) if end > start else (self.phi, self.beta)
            if end == len(positions):
                break
            found.append(self._release(self._move(*positions[end])))     # known unstable: no second check
            start = end + 1
        return found

    def expect(self, trajectory: JointTrajectory | None, stamp: float = math.nan) -> None:
        """Follow ``trajectory``'s path between the samples :meth:`measure` gets from now on (None: straight moves).

        ``stamp`` is the time (s, the samples' clock) of the latest sample measured before the trajectory was sent:
        the joints leave its first point no earlier (non-finite: unknown, the first sample's time is not bounded).
        """
        self._path = None if trajectory is None else _ExpectedPath.of(trajectory, stamp)

    @property
    def on_path(self) -> bool:
        """Whether the tracker follows an expected trajectory's path (:meth:`expect`) that the samples are on."""
        return self._path is not None

    def measure(self, positions: ArrayLike, stamp: float, velocities: ArrayLike | None = None) -> list[Transition]:
        """Move to the measured joint positions (phi, beta) stamped ``stamp`` (s); the transitions on the way.

        Along the expected path (:meth:`expect`) up to the sample's point on it, the path's first point left out
        (the tracker starts there: :meth:`update`, or not at all for a flat start on the catch boundary); off it,
        straight from the last configuration (see the module docstring). A non-finite ``stamp`` sets no time
        bound; ``velocities`` (rad/s, None or non-finite: unknown) tell apart passes through the same point.
        """
        target = _require_finite(np.asarray(positions, dtype=float).reshape(2))
        path = self._path
        if path is not None:
            speed = None if velocities is None else np.asarray(velocities, dtype=float).reshape(2)
            index = path.locate(target, float(stamp), speed if speed is not None and np.all(np.isfinite(speed))
                                else None)
            if index is not None:
                found = self.follow(path.positions[path.followed + 1:index + 1])
                path.followed = max(path.followed, index)
                return found
            self._path = None
        previous = np.array([self.phi, self.beta])
        if not np.all(np.isfinite(previous)):
            return self.follow(target[None])
        count = max(1, int(math.ceil(np.abs(target - previous).max() / TRACK_STEP)))
        return self.follow(previous + (target - previous) * (np.arange(1, count + 1) / count)[:, None])


def _require_finite(positions: np.ndarray) -> np.ndarray:
    """``positions`` ((phi, beta) or rows of them) if all finite; else ValueError naming the first bad row."""
    if not np.all(np.isfinite(positions)):
        rows = positions.reshape(-1, 2)
        bad = int(np.flatnonzero(~np.isfinite(rows).all(axis=1))[0])
        raise ValueError(f"joint positions (phi, beta) must be finite, got {rows[bad].tolist()} (row {bad})")
    return positions


@dataclass
class _ExpectedPath:
    """The path of a trajectory being executed, and where on it the samples so far put the joints.

    ``times`` are the trajectory's times at which ``positions`` and ``velocities`` are taken, at most
    :data:`TRACK_STEP` apart in each joint and :data:`PATH_TIME_STEP` in time. ``earliest`` and ``latest`` bound
    the trajectory time of the latest sample (stamped ``stamp``, NaN: unknown): before the trajectory starts the
    joints are at its first point (``earliest`` -inf), after its end at its last. ``followed`` is the index of the
    last point the model went through.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    stamp: float
    earliest: float = -math.inf
    latest: float = 0.0
    followed: int = 0

    @classmethod
    def of(cls, trajectory: JointTrajectory, stamp: float) -> _ExpectedPath:
        """The path of ``trajectory``, whose first point the joints were at (or short of) at ``stamp``."""
        base = np.linspace(0.0, trajectory.duration, int(math.ceil(trajectory.duration / PATH_TIME_STEP)) + 1)
        steps = np.abs(np.diff(trajectory.sample(base)[0], axis=0)).max(axis=1)
        times = subdivided(base, np.maximum(1, np.ceil(steps / TRACK_STEP).astype(int)))
        positions, velocities, _ = trajectory.sample(times)
        return cls(times, positions, velocities, stamp)

    def locate(self, positions: np.ndarray, stamp: float, velocities: np.ndarray | None) -> int | None:
        """The index of the sample's point on the path (None: off it), not before ``followed``; updates the bounds.

        Candidates are the points whose times the stamps allow (all, a stamp not finite) that are within
        :data:`PATH_TOLERANCE` of the sample (and :data:`VELOCITY_TOLERANCE` of its ``velocities``, if known); the
        bounds keep all of them, also those before ``followed`` (the model may be a few points ahead of the joints,
        within the tolerance). The point is the nearest of the first run of consecutive candidates from
        ``followed`` on (the latest of equally near ones: a hold ends there), or ``followed`` itself where the
        candidates end just before it (the model went a point ahead of the joints on a noisy sample). Near and
        nearest count positions and velocities alike, each in its tolerance.
        """
        end = len(self.times) - 1
        first, last, high = 0, end + 1, math.inf
        if math.isfinite(stamp) and math.isfinite(self.stamp):
            elapsed = max(stamp - self.stamp, 0.0)
            low, high = self.earliest + elapsed - TIME_SLACK, self.latest + elapsed + TIME_SLACK
            first = int(np.searchsorted(self.times, min(low, self.times[end]), side="left"))
            last = int(np.searchsorted(self.times, high, side="right"))
        # How far each point is from the sample, in tolerances: at most 1 is near; the nearest is taken.
        # With velocities both count: at rest, positions alone would pick a point moving at the tolerance.
        score = np.abs(self.positions[first:last] - positions).max(axis=1) / PATH_TOLERANCE
        if velocities is not None:
            score = np.maximum(score, np.abs(self.velocities[first:last] - velocities).max(axis=1) / VELOCITY_TOLERANCE)
        near = np.flatnonzero(score <= 1.0)
        ahead = near[near >= self.followed - first]
        if ahead.size == 0 and not (near.size and near[-1] == self.followed - first - 1):
            return None
        self.stamp = stamp
        self.earliest = -math.inf if first + near[0] == 0 else float(self.times[first + near[0] - 1])
        self.latest = high if first + near[-1] == end else float(self.times[first + near[-1] + 1])
        if ahead.size == 0:
            return self.followed
        gaps = np.flatnonzero(np.diff(ahead) > 1)
        run = ahead[:gaps[0] + 1] if gaps.size else ahead
        closest = run[::-1][int(np.argmin(score[run][::-1]))]
        return first + int(closest)


@dataclass(frozen=True)
class ReplayResult:
    """What the model predicts for a whole joint path (see :func:`replay`)."""

    transitions: tuple[Transition, ...]
    final_state: StateId | None

    @property
    def states(self) -> tuple[StateId | None, ...]:
        """The sequence of states visited, the start first."""
        if not self.transitions:
            return (self.final_state,)
        return (self.transitions[0].from_state,) + tuple(t.to_state for t in self.transitions)


def replay(part: Part, start: StateId, positions: ArrayLike, palm_length: float = math.inf) -> ReplayResult:
    """Predict the states visited when the cone follows ``positions`` ((T, 2) rows of phi, beta).

    The part starts in ``start``; samples must be dense enough that a region is
    never crossed between two of them (the planner samples at a fraction of its
    clearance).
    """
    tracker = ModelTracker(part, start, palm_length)
    tracker.follow(positions)
    return ReplayResult(tuple(tracker.transitions), tracker.state)
