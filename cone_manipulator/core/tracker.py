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
:data:`PATH_TOLERANCE` of the sample, among the points of the trajectory times
the samples' stamps allow (the palms follow the trajectory in time: between two
samples its time advances as much as their stamps, within :data:`TIME_SLACK`;
this tells apart the passes of a path that comes back to a point). Samples off
the path (a hold after a cancel, another trajectory, a tracking error beyond the
tolerance) end that: from then on the tracker moves straight from sample to
sample, in steps of :data:`TRACK_STEP`. No queue depth makes a chord safe; this
does not depend on how many samples arrive.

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
from .trajectory import JointTrajectory

#: The tracker moves in steps of at most this between the points it checks, rad (the planner's replay step).
TRACK_STEP = 0.002
#: A measured sample is on the expected path where a point of the path is this close to it in each joint, rad
#: (the driver's tolerance at a trajectory's start).
PATH_TOLERANCE = 1e-2
#: Between two samples the trajectory's time advances as much as their stamps, within this, s.
TIME_SLACK = 0.1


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
    _path: _ExpectedPath | None = field(default=None, repr=False)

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
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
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
        the joints leave its first point no earlier.
        """
        self._path = None if trajectory is None else _ExpectedPath.of(trajectory, stamp)

    @property
    def on_path(self) -> bool:
        """Whether the tracker follows an expected trajectory's path (:meth:`expect`) that the samples are on."""
        return self._path is not None

    def measure(self, positions: ArrayLike, stamp: float) -> list[Transition]:
        """Move to the measured joint positions (phi, beta) stamped ``stamp`` (s); the transitions on the way.

        Along the expected path (:meth:`expect`) up to the sample's point on it, the path's first point left out
        (the tracker starts there: :meth:`update`, or not at all for a flat start on the catch boundary); off it,
        straight from the last configuration (see the module docstring).
        """
        target = np.asarray(positions, dtype=float).reshape(2)
        path = self._path
        if path is not None:
            index = path.locate(target, float(stamp))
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


@dataclass
class _ExpectedPath:
    """The path of a trajectory being executed, and where on it the samples so far put the joints.

    ``times`` are the trajectory's times at which ``positions`` are taken, at most :data:`TRACK_STEP` apart in
    each joint. ``earliest`` and ``latest`` bound the trajectory time of the latest sample (stamped ``stamp``):
    before the trajectory starts the joints are at its first point (``earliest`` -inf), after its end at its
    last. ``followed`` is the index of the last point the model went through.
    """

    times: np.ndarray
    positions: np.ndarray
    stamp: float
    earliest: float = -math.inf
    latest: float = 0.0
    followed: int = 0

    @classmethod
    def of(cls, trajectory: JointTrajectory, stamp: float) -> _ExpectedPath:
        """The path of ``trajectory``, whose first point the joints were at (or short of) at ``stamp``."""
        speed = float(np.abs(trajectory.velocities).max()) if len(trajectory.times) > 1 else 0.0
        count = max(2, int(math.ceil(trajectory.duration * speed / TRACK_STEP)) + 1)
        times = np.linspace(0.0, trajectory.duration, count)
        return cls(times, trajectory.sample(times)[0], stamp)

    def locate(self, positions: np.ndarray, stamp: float) -> int | None:
        """The index of the sample's point on the path (None: off it), not before ``followed``; updates the bounds.

        Candidates are the points whose times the stamps allow; of those within :data:`PATH_TOLERANCE`, the
        nearest of the first run of consecutive ones (the latest of equally near ones: a hold ends there).
        """
        elapsed = max(stamp - self.stamp, 0.0) if math.isfinite(self.stamp) else math.inf
        low, high = self.earliest + elapsed - TIME_SLACK, self.latest + elapsed + TIME_SLACK
        end = len(self.times) - 1
        first = max(self.followed, int(np.searchsorted(self.times, min(low, self.times[end]), side="left")))
        last = int(np.searchsorted(self.times, high, side="right"))
        distance = np.abs(self.positions[first:last] - positions).max(axis=1)
        near = np.flatnonzero(distance <= PATH_TOLERANCE)
        if near.size == 0:
            return None
        self.stamp = stamp
        self.earliest = -math.inf if first + near[0] == 0 else float(self.times[first + near[0] - 1])
        self.latest = high if first + near[-1] == end else float(self.times[first + near[-1] + 1])
        run = near[:int(np.argmax(np.diff(near) > 1)) + 1] if np.any(np.diff(near) > 1) else near
        closest = run[::-1][int(np.argmin(distance[run][::-1]))]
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
