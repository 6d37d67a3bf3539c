"""Quasi-static prediction of the part's state along a joint motion.

One place for "what does the model say the part does when the cone moves":
the planner replays every plan through :func:`replay` before returning it, and
the planner node's object-state estimate follows the measured joint angles
with a :class:`ModelTracker`.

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
