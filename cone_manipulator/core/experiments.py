"""The paper's experiments in simulation, on the pymunk rig (:mod:`sim`), in parallel processes.

Three experiments (issue 5):

1. :func:`paper_trial`: the paper's trial. The default plan of the example part
   from edge 0 lying on the flat left palm to edge 1 on the left palm (a quarter
   turn: theta from 0 to about -1.58 rad, the two edges' normals being 1.26 rad
   apart; both end states on the left palm as in the paper's
   Figure 7; the plan passes through the right palm), planned with
   mu_max = 0.25 and run 50 times at mu = 0.19 from uniformly random positions
   along the palm.
2. :func:`friction_sweep`: every plan between ordered pairs of states of a part
   (a flat start on the start state's palm where the planner can make one, else
   a start at rest in the start state), run from random starts at mu in
   :data:`SWEEP_MUS`; each plan is labelled robust, sensitive or other
   (:func:`label_plan`).
3. :func:`model_agreement`: random transitions of library parts (a random arc of
   the graph at a random point of its interval), the part at rest just inside the
   boundary, the cone moved a small overshoot across it at mu = 0; how often the
   simulated fall ends in the model's target, by normalised energy margin
   (over the transitions whose start held: a few placements just inside a
   boundary already slip in the rig, e.g. a vertex into the hinge; they are
   counted apart).

Every trial is a picklable spec run by a top-level function in a fresh rig, so
:func:`run_parallel` (a ``multiprocessing`` pool) gives exactly the results of a
serial run. Random choices are drawn in the parent process from
``numpy.random.default_rng([seed, ...])`` keyed by the trial's identity, so a
trial's inputs do not depend on the worker count or on the other trials.

Trial starts. Flat: the part lies on one of its edges on the horizontal palm
(``ConeRig.place_on_flat_palm``) at a palm coordinate drawn uniformly from the
positions where it neither overhangs the palm nor touches the other palm
(:func:`flat_start_interval`). At rest: the part rests in the start state at a
configuration drawn within :data:`REST_START_SPREAD` of the plan's start
configuration inside the start shadow, and the cone moves straight to the
plan's start before the plan is played (so repeated trials differ in how the
part arrived).

Results go to JSON (every trial and a summary), CSV (one row per trial) and PNG
plots (matplotlib, Agg backend) by :func:`write_results`.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing
import signal
import threading
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence, TypeVar

import numpy as np
from numpy.typing import NDArray

from .conventions import Palm, StateId
from .graph import Motion, TransitionArc
from .part import Part, load_parts_library
from .planner import Plan, PlanError, Planner, PlannerSettings, PlanningError, PlanRequest
from .sim import ConeRig, pose_state

#: Friction of the paper's air-table trials (static friction about 0.19).
PAPER_MU = 0.19
#: The friction bound the paper's trial plan is requested with.
PAPER_MU_MAX = 0.25
#: Trials of the paper's experiment.
PAPER_TRIALS = 50
#: The paper's trial: start (edge 0) and goal (edge 1), both on the left palm.
PAPER_START_EDGE, PAPER_GOAL_EDGE = 0, 1
#: Friction coefficients of the sweep.
SWEEP_MUS = (0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
#: Trials per plan and friction in the sweep.
SWEEP_TRIALS = 4
#: A robust plan succeeds in at least this fraction of trials at every mu up to :data:`ROBUST_MU`.
ROBUST_SUCCESS = 0.95
ROBUST_MU = 0.25
#: A sensitive plan succeeds up to this mu only (it fails at a larger mu up to :data:`ROBUST_MU`).
SENSITIVE_MU = 0.02
#: Edges of the normalised-margin bins of the agreement experiment.
MARGIN_BIN_EDGES = (0.0, 0.02, 0.05)
#: Normalised margins at or above this are "clearly positive".
CLEAR_MARGIN = 0.05
#: Parts of the agreement experiment.
AGREEMENT_PARTS = ("example", "rectangle_2to1", "right_triangle", "pentagon", "hex_nut", "l_bracket")
#: Transitions sampled by the agreement experiment.
AGREEMENT_TRANSITIONS = 300
#: The agreement experiment starts this far (rad of the moving joint) inside the boundary ...
AGREEMENT_INSET = 0.01
#: ... and ends this far past it.
AGREEMENT_OVERSHOOT = 0.01
#: Rest starts are drawn within this distance (rad, each joint) of the plan's start configuration.
REST_START_SPREAD = 0.05
#: Simulated seconds allowed for the part to come to rest at the end of a plan.
SETTLE_TIMEOUT = 4.0
#: Simulated seconds allowed for a transition of the agreement experiment to come to rest: without
#: friction a part that fell in a wide cone can slide to and fro for 20 s before it settles.
TRANSITION_TIMEOUT = 30.0
#: A plan trial samples the part's state every this many rig steps (0.05 s) ...
SEQUENCE_STEPS = 30
#: ... and counts a state as visited once it is seen in this many samples in a row.
SEQUENCE_PERSIST = 3
#: Default number of worker processes.
DEFAULT_WORKERS = 2
#: While a pool runs, the parent looks for a Ctrl-C this often, s.
INTERRUPT_POLL = 0.1
#: A position grid this fine (m) brackets the ends of the flat-start interval, then bisection.
_FLAT_GRID = 1e-3

SpecT = TypeVar("SpecT")
ResultT = TypeVar("ResultT")
Progress = Callable[[int, int], None]


# ---------------------------------------------------------------------------------------------
# Trial specs and results.

@dataclass(frozen=True)
class SampledTrajectory:
    """Joint positions sampled every rig step (what ``ConeRig.follow`` plays)."""

    times: NDArray[np.float64]
    positions: NDArray[np.float64]


@dataclass(frozen=True)
class PlanTrialSpec:
    """One run of a plan on the rig.

    ``flat_position`` is the flat start's palm coordinate (None: a start at rest in the
    plan's start state at ``rest_configuration``, then a straight move to the plan's start).
    ``checkpoints`` are the ends of the holds after the planned falls, with the state each
    fall is planned to reach (the planned state sequence).
    """

    experiment: str
    plan_id: str
    trial: int
    part: Part
    mu: float
    palm_length: float
    max_joint_speed: tuple[float, float]
    start: StateId
    goal: StateId
    waypoints: NDArray[np.float64]
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    checkpoints: tuple[tuple[float, StateId], ...]
    flat_position: float | None = None
    rest_configuration: tuple[float, float] | None = None


@dataclass(frozen=True)
class PlanTrialResult:
    """What happened in one plan trial (a flat record: one CSV row).

    ``visited`` is the sequence of states the part was seen in (see :class:`_StateSequence`),
    ``followed_plan`` whether it is the planned sequence and ``first_deviation`` the index
    of its first difference (-1: none); ``final_state`` is 'moving:...' if not at rest.
    """

    experiment: str
    part: str
    plan_id: str
    trial: int
    mu: float
    start_kind: str
    start_position: float
    success: bool
    followed_plan: bool
    first_deviation: int
    final_state: str
    at_rest: bool
    dropped: bool
    visited: str
    sim_time: float
    wall_time: float


@dataclass(frozen=True)
class TransitionSpec:
    """One transition of the agreement experiment: rest in ``source`` at ``approach``, move to ``overshoot``."""

    part: Part
    index: int
    source: StateId
    motion: Motion
    approach: tuple[float, float]
    overshoot: tuple[float, float]
    model_target: StateId
    normalised_margin: float
    mu: float
    palm_length: float
    max_joint_speed: tuple[float, float]


@dataclass(frozen=True)
class TransitionResult:
    """Outcome of one agreement transition (one CSV row)."""

    part: str
    index: int
    source: str
    motion: str
    phi: float
    beta: float
    model_target: str
    normalised_margin: float
    margin_bin: str
    mu: float
    held_at_start: bool
    final_state: str
    dropped: bool
    agrees: bool
    wall_time: float


@dataclass(frozen=True)
class VerificationResult:
    """Simulated check of one plan (see :func:`verify_plan_by_simulation`)."""

    trials: int
    successes: int
    mu: float
    results: tuple[PlanTrialResult, ...] = field(repr=False)

    @property
    def success_rate(self) -> float:
        """Fraction of trials that ended at rest in the goal."""
        return self.successes / self.trials if self.trials else 0.0

    @property
    def passed(self) -> bool:
        """True when at least :data:`ROBUST_SUCCESS` of the trials succeeded."""
        return self.trials > 0 and self.success_rate >= ROBUST_SUCCESS


# ---------------------------------------------------------------------------------------------
# Running trials.

def _rig(part: Part, mu: float, palm_length: float, max_joint_speed: tuple[float, float]) -> ConeRig:
    return ConeRig(part, mu=mu, palm_length=palm_length, max_joint_speed=max_joint_speed)


def _observed_label(rig: ConeRig, mark_moving: bool = False) -> str:
    """The part's state label ('moving:' first if marked and the part moves), 'dropped' or 'none'."""
    observation = rig.observe()
    if observation.dropped:
        return "dropped"
    state = observation.contact_state or pose_state(rig.part, observation.phi, observation.beta, observation.x,
                                                    observation.y, observation.theta)
    if state is None:
        return "none"
    return f"moving:{state.label}" if mark_moving and not observation.at_rest else state.label


def run_plan_trial(spec: PlanTrialSpec) -> PlanTrialResult:
    """Play one plan on a fresh rig and report whether the part ended at rest in the goal."""
    began = time.perf_counter()
    rig = _rig(spec.part, spec.mu, spec.palm_length, spec.max_joint_speed)
    phi0, beta0 = (float(v) for v in spec.waypoints[0])
    if spec.flat_position is not None:
        rig.place_on_flat_palm(spec.start.palm, spec.start.edge_index, spec.flat_position, phi0)
        start_kind, start_position = "flat", spec.flat_position
    else:
        rig.place_in_state(spec.start, *spec.rest_configuration)
        rig.run_until_rest(SETTLE_TIMEOUT)
        rig.command(phi0, beta0)
        rig.run_until_rest(SETTLE_TIMEOUT)
        start_kind, start_position = "rest", math.nan
    steps = rig.follow(SampledTrajectory(spec.times, spec.positions))
    sequence = _StateSequence()
    sequence.add(spec.start.label, settled=True)
    for done in range(0, steps, SEQUENCE_STEPS):
        rig.step(min(SEQUENCE_STEPS, steps - done))
        sequence.add(_observed_label(rig))
    final = rig.run_until_rest(SETTLE_TIMEOUT)
    final_label = _observed_label(rig, mark_moving=True)
    sequence.add(_observed_label(rig), settled=True)
    planned = [spec.start.label] + [state.label for _, state in spec.checkpoints]
    visited = sequence.states
    deviation = next((i for i, (seen, wanted) in enumerate(zip(visited, planned)) if seen != wanted),
                     -1 if len(visited) == len(planned) else min(len(visited), len(planned)))
    return PlanTrialResult(
        experiment=spec.experiment, part=spec.part.name, plan_id=spec.plan_id, trial=spec.trial, mu=spec.mu,
        start_kind=start_kind, start_position=start_position, success=final_label == spec.goal.label,
        followed_plan=deviation < 0, first_deviation=deviation, final_state=final_label, at_rest=final.at_rest,
        dropped=final.dropped, visited=" ".join(visited), sim_time=rig.sim_time,
        wall_time=time.perf_counter() - began)


class _StateSequence:
    """The states a run visits: a label seen in :data:`SEQUENCE_PERSIST` samples in a row, repeats merged."""

    def __init__(self) -> None:
        self.states: list[str] = []
        self._candidate: str | None = None
        self._count = 0

    def add(self, label: str, settled: bool = False) -> None:
        """One sample ('none' breaks a run; ``settled`` counts at once, as does 'dropped')."""
        if label == "none":
            self._candidate, self._count = None, 0
            return
        self._count = self._count + 1 if label == self._candidate else 1
        self._candidate = label
        if (settled or label == "dropped" or self._count >= SEQUENCE_PERSIST) \
                and (not self.states or self.states[-1] != label):
            self.states.append(label)


def run_transition(spec: TransitionSpec) -> TransitionResult:
    """Rest the part just inside the boundary, cross it by the overshoot, and compare with the model."""
    began = time.perf_counter()
    rig = _rig(spec.part, spec.mu, spec.palm_length, spec.max_joint_speed)
    rig.place_in_state(spec.source, *spec.approach)
    rig.run_until_rest(SETTLE_TIMEOUT)
    held_at_start = _observed_label(rig, mark_moving=True) == spec.source.label
    rig.command(*spec.overshoot)
    final = rig.run_until_rest(TRANSITION_TIMEOUT)
    final_label = _observed_label(rig, mark_moving=True)
    return TransitionResult(
        part=spec.part.name, index=spec.index, source=spec.source.label, motion=spec.motion.name,
        phi=spec.overshoot[0], beta=spec.overshoot[1], model_target=spec.model_target.label,
        normalised_margin=spec.normalised_margin, margin_bin=margin_bin(spec.normalised_margin), mu=spec.mu,
        held_at_start=held_at_start, final_state=final_label, dropped=final.dropped,
        agrees=final_label == spec.model_target.label, wall_time=time.perf_counter() - began)


#: A pool worker's work: (function, specs), set by its initializer.
_worker_work: tuple[Callable[[Any], Any], Sequence[Any]] | None = None


def _start_worker(function: Callable[[SpecT], ResultT], specs: Sequence[SpecT]) -> None:
    """A pool worker's initializer: keep the work, and leave Ctrl-C to the parent.

    The specs come once, with the worker (inherited when forked), so that a task is a range of their indexes:
    specs in the tasks (a plan's trajectory, the part) filled the task pipe, and Pool.terminate, which a
    Ctrl-C runs, then hung on the pool's task thread, blocked writing to workers it had killed. SIGINT, which
    Ctrl-C sends the whole process group, is ignored here: the parent alone stops on it (each worker printed its
    own KeyboardInterrupt traceback).
    """
    global _worker_work
    _worker_work = (function, specs)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_range(bounds: tuple[int, int]) -> list[Any]:
    """A pool task: the worker's function over its specs ``bounds[0]`` to ``bounds[1] - 1``."""
    function, specs = _worker_work
    return [function(specs[k]) for k in range(*bounds)]


def run_parallel(function: Callable[[SpecT], ResultT], specs: Sequence[SpecT], workers: int = DEFAULT_WORKERS,
                 progress: Progress | None = None) -> list[ResultT]:
    """``[function(s) for s in specs]``, in ``workers`` processes (1: in this one), in order.

    Ctrl-C (SIGINT, in the main thread) stops the pool and raises KeyboardInterrupt here, between results, not
    inside the pool's own waits; the tasks are index ranges (see :func:`_start_worker`): with the specs in them a
    Ctrl-C could leave the command hanging in the pool's shutdown, its workers ended but never reaped.
    """
    if int(workers) < 1:
        raise ValueError(f"workers must be at least 1, got {workers!r}")
    results: list[ResultT] = []
    total = len(specs)
    if progress is not None:
        progress(0, total)
    if workers == 1 or total <= 1:
        for spec in specs:
            results.append(function(spec))
            if progress is not None:
                progress(len(results), total)
        return results
    chunk = max(1, min(8, total // (4 * workers)))
    interrupted = threading.Event()
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set()) if in_main else None
    try:
        with multiprocessing.get_context().Pool(int(workers), _start_worker, (function, specs)) as pool:
            # (chunks by hand: imap with a chunksize returns a generator, which cannot wait with a timeout)
            pending = pool.imap(_run_range, [(start, min(start + chunk, total)) for start in range(0, total, chunk)])
            while len(results) < total:
                if interrupted.is_set():
                    raise KeyboardInterrupt     # (leaving the pool terminates its workers)
                try:
                    results.extend(pending.next(timeout=INTERRUPT_POLL))
                except multiprocessing.TimeoutError:
                    continue
                if progress is not None:
                    progress(len(results), total)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if interrupted.is_set():        # (a Ctrl-C after the last result, or while the pool closed)
        raise KeyboardInterrupt
    return results


# ---------------------------------------------------------------------------------------------
# Building plan trials.

def flat_start_interval(part: Part, palm: Palm, edge_index: int, phi: float, palm_length: float) -> tuple[float, float]:
    """The palm coordinates at which the part can lie on ``edge_index`` on the flat ``palm`` (the rig's rules).

    Raises:
        ValueError: when there is no such position.
    """
    rig = ConeRig(part, mu=0.0, palm_length=palm_length)

    def valid(position: float) -> bool:
        try:
            rig.place_on_flat_palm(palm, edge_index, position, phi)
        except ValueError:
            return False
        return True

    grid = np.arange(0.0, palm_length + _FLAT_GRID, _FLAT_GRID)
    inside = np.flatnonzero([valid(float(s)) for s in grid])
    if inside.size == 0:
        raise ValueError(f"part {part.name!r} cannot lie on edge {edge_index} on the flat {palm.label} palm "
                         f"at phi = {phi:.4f} (palm length {palm_length} m)")

    def bisect(good: float, bad: float) -> float:
        for _ in range(40):
            middle = 0.5 * (good + bad)
            good, bad = (middle, bad) if valid(middle) else (good, middle)
        return good

    low, high = float(grid[inside[0]]), float(grid[inside[-1]])
    if inside[0] > 0:
        low = bisect(low, float(grid[inside[0] - 1]))
    if inside[-1] < len(grid) - 1:
        high = bisect(high, float(grid[inside[-1] + 1]))
    return low, high


def _checkpoints(plan: Plan, settle_time: float) -> tuple[tuple[float, StateId], ...]:
    """(end of the hold after each fall, state the plan expects then)."""
    return tuple((step.end_time + settle_time, step.to_state) for step in plan.transitions)


def sampled_trajectory(plan: Plan, dt: float) -> SampledTrajectory:
    """The plan's trajectory sampled exactly (``JointTrajectory.sample``) every ``dt`` from its start."""
    trajectory = plan.trajectory
    count = math.ceil(trajectory.duration / dt - 1e-9)
    times = trajectory.times[0] + dt * np.arange(count + 1)
    return SampledTrajectory(times, trajectory.sample(times)[0])


def _rest_configurations(planner: Planner, plan: Plan, rng: np.random.Generator, count: int) -> list[tuple]:
    """Random rest configurations near the plan's start, joined to it by a straight move inside the shadow."""
    shadow = planner.shadow(plan.request.start)
    start = tuple(float(v) for v in plan.waypoints[0])
    found: list[tuple[float, float]] = []
    for _ in range(50 * count):
        if len(found) == count:
            break
        candidate = tuple(float(v) for v in np.asarray(start) + rng.uniform(-REST_START_SPREAD, REST_START_SPREAD, 2))
        line = np.linspace(candidate, start, 25)[:-1]
        if bool(np.all(shadow.contains(line[:, 0], line[:, 1]))):
            found.append(candidate)
    return found + [start] * (count - len(found))


def plan_trial_specs(planner: Planner, plan: Plan, mus: Iterable[float], trials: int, seed: int,
                     experiment: str, plan_key: int = 0) -> list[PlanTrialSpec]:
    """Specs of ``trials`` runs of ``plan`` at each mu; the random starts are the same at every mu."""
    settings = planner.settings
    palm_length = settings.limits.palm_length
    speed = settings.max_velocity       # the rig's limit per joint
    dt = ConeRig(planner.part, mu=0.0, palm_length=palm_length, max_joint_speed=speed).dt
    sampled = sampled_trajectory(plan, dt)
    rng = np.random.default_rng([int(seed), int(plan_key)])
    request = plan.request
    flat_positions: list[float | None] = [None] * trials
    rest: list[tuple[float, float] | None] = [None] * trials
    if request.flat_start:
        low, high = flat_start_interval(planner.part, request.start.palm, request.start.edge_index,
                                        float(plan.waypoints[0][0]), palm_length)
        flat_positions = [float(s) for s in rng.uniform(low, high, trials)]
    else:
        rest = list(_rest_configurations(planner, plan, rng, trials))
    plan_id = plan_label(plan)
    return [PlanTrialSpec(experiment, plan_id, k, planner.part, float(mu), palm_length, speed, request.start,
                          request.goal, plan.waypoints, sampled.times, sampled.positions,
                          _checkpoints(plan, settings.settle_time),
                          flat_positions[k], rest[k])
            for mu in mus for k in range(trials)]


def plan_label(plan: Plan) -> str:
    """``start->goal`` with the state labels (``flat:`` marks a flat start)."""
    prefix = "flat:" if plan.request.flat_start else ""
    return f"{prefix}{plan.request.start.label}->{plan.request.goal.label}"


def verify_plan_by_simulation(planner: Planner, plan: Plan, trials: int, mu: float, seed: int = 0,
                              workers: int = 1) -> VerificationResult:
    """Run ``plan`` ``trials`` times on the rig at friction ``mu`` from random starts; count the successes."""
    if int(trials) != trials or trials < 1:
        raise ValueError(f"trials must be a whole number >= 1, got {trials!r}")
    specs = plan_trial_specs(planner, plan, [mu], int(trials), seed, "verification")
    results = run_parallel(run_plan_trial, specs, workers)
    return VerificationResult(int(trials), sum(r.success for r in results), float(mu), tuple(results))


# ---------------------------------------------------------------------------------------------
# Experiment 1: the paper's trial.

def paper_plan(planner: Planner, mu_max: float = PAPER_MU_MAX) -> Plan:
    """The paper's plan: edge 0 lying on the flat left palm to edge 1 on the left palm."""
    part = planner.part
    start = StateId(PAPER_START_EDGE, part.edges[PAPER_START_EDGE].normal_angle, Palm.LEFT)
    goal = StateId(PAPER_GOAL_EDGE, part.edges[PAPER_GOAL_EDGE].normal_angle, Palm.LEFT)
    return planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=mu_max))


def _planner(planner: Planner | None, part: Part | None, settings: PlannerSettings | None) -> Planner:
    """The given planner, else one for ``part`` (default: the example part) and ``settings``."""
    if planner is not None:
        return planner
    return Planner(part or load_parts_library()["example"], settings)


def paper_trial(part: Part | None = None, trials: int = PAPER_TRIALS, mu: float = PAPER_MU,
                mu_max: float = PAPER_MU_MAX, seed: int = 0, workers: int = DEFAULT_WORKERS,
                settings: PlannerSettings | None = None, progress: Progress | None = None,
                planner: Planner | None = None) -> dict[str, Any]:
    """Experiment 1: the paper's plan run ``trials`` times at ``mu`` from random positions on the left palm.

    ``planner`` (optional) replaces the one built from ``part`` and ``settings``.
    """
    began = time.perf_counter()
    planner = _planner(planner, part, settings)
    part = planner.part
    plan = paper_plan(planner, mu_max)
    specs = plan_trial_specs(planner, plan, [mu], trials, seed, "trial")
    results = run_parallel(run_plan_trial, specs, workers, progress)
    successes = sum(r.success for r in results)
    return {
        "experiment": "trial", "part": part.name, "plan": plan_label(plan), "mu": mu, "mu_max": mu_max,
        "seed": seed, "workers": workers, "trials": len(results), "successes": successes,
        "followed_plan": sum(r.followed_plan for r in results),
        "plan_steps": [f"{s.from_state.label}-{s.motion.name}->{s.to_state.label}" for s in plan.transitions],
        "plan_duration": plan.duration, "paper_hardware": "46/50 at mu about 0.19",
        "elapsed": time.perf_counter() - began, "results": results,
    }


# ---------------------------------------------------------------------------------------------
# Experiment 2: the friction sweep.

def all_pair_plans(planner: Planner, mu_max: float) -> tuple[list[Plan], list[dict[str, str]]]:
    """A plan for every ordered pair of states (flat start when possible); and the pairs without a plan."""
    plans, missing = [], []
    for start in planner.graph.states:
        for goal in planner.graph.states:
            if start == goal:
                continue
            try:
                plans.append(planner.plan(PlanRequest(start=start, goal=goal, flat_start=True, mu_max=mu_max)))
                continue
            except PlanningError as exc:
                if exc.code is not PlanError.INVALID_START:
                    missing.append({"start": start.label, "goal": goal.label, "reason": exc.reason})
                    continue
            try:
                plans.append(planner.plan(PlanRequest(start=start, goal=goal, mu_max=mu_max)))
            except PlanningError as exc:
                missing.append({"start": start.label, "goal": goal.label, "reason": exc.reason})
    return plans, missing


def label_plan(success_by_mu: dict[float, float]) -> str:
    """Robust (>= 95 % success at every mu up to 0.25), sensitive (only up to mu 0.02) or other.

    "Sensitive" is the paper's "fails above mu = 0.02": the plan works without friction (and
    at mu <= 0.02) but not at some mu up to 0.25; "other" fails already at mu <= 0.02.
    """
    def works(mus: Iterable[float]) -> bool:
        return all(success_by_mu[m] >= ROBUST_SUCCESS for m in mus)

    if works(m for m in success_by_mu if m <= ROBUST_MU + 1e-12):
        return "robust"
    return "sensitive" if works(m for m in success_by_mu if m <= SENSITIVE_MU + 1e-12) else "other"


def friction_sweep(part: Part | None = None, mus: Sequence[float] = SWEEP_MUS, trials: int = SWEEP_TRIALS,
                   mu_max: float = PAPER_MU_MAX, seed: int = 0, workers: int = DEFAULT_WORKERS,
                   settings: PlannerSettings | None = None, progress: Progress | None = None,
                   planner: Planner | None = None) -> dict[str, Any]:
    """Experiment 2: every all-pairs plan at every mu; success rates and a label per plan."""
    began = time.perf_counter()
    planner = _planner(planner, part, settings)
    part = planner.part
    plans, missing = all_pair_plans(planner, mu_max)
    specs = [spec for key, plan in enumerate(plans)
             for spec in plan_trial_specs(planner, plan, mus, trials, seed, "sweep", key)]
    results = run_parallel(run_plan_trial, specs, workers, progress)
    table = []
    for plan in plans:
        plan_id = plan_label(plan)
        rates = {}
        for mu in mus:
            runs = [r for r in results if r.plan_id == plan_id and r.mu == float(mu)]
            rates[float(mu)] = sum(r.success for r in runs) / len(runs)
        table.append({"plan": plan_id, "transitions": len(plan.transitions),
                      "min_margin": min((s.energy_margin / part.radius for s in plan.transitions), default=0.0),
                      "success": rates, "label": label_plan(rates), "friction_verified": not plan.friction_problems,
                      "friction_problems": list(plan.friction_problems)})
    labels = ("robust", "sensitive", "other")
    split = {label: sum(row["label"] == label for row in table) for label in labels}
    verified_split = {label: sum(row["label"] == label and row["friction_verified"] for row in table)
                      for label in labels}
    return {"experiment": "sweep", "part": part.name, "mu_max": mu_max, "mus": list(map(float, mus)),
            "trials_per_point": trials, "seed": seed, "workers": workers, "plans": len(plans), "split": split,
            "verified_split": verified_split,
            "table": table, "no_plan": missing, "elapsed": time.perf_counter() - began, "results": results}


# ---------------------------------------------------------------------------------------------
# Experiment 3: the model against physics.

def margin_bin(normalised_margin: float) -> str:
    """The bin label of a normalised margin: '<0', '0-0.02', '0.02-0.05' or '>=0.05'."""
    edges = MARGIN_BIN_EDGES
    labels = [f"<{edges[0]:g}"] + [f"{a:g}-{b:g}" for a, b in zip(edges[:-1], edges[1:])] + [f">={edges[-1]:g}"]
    return labels[int(np.searchsorted(edges, normalised_margin, side="right"))]


def _transition_spec(planner: Planner, arc: TransitionArc, rng: np.random.Generator, index: int,
                     mu: float) -> TransitionSpec | None:
    """A random point of ``arc``: rest inside the boundary, end past it; None when the point is unusable."""
    low, high = arc.interval
    inset = min(1e-3, 0.25 * (high - low))
    q = float(rng.uniform(low + inset, high - inset)) if high - low > 1e-6 else 0.5 * (low + high)
    palm_length = planner.settings.limits.palm_length
    approach = arc.release_point(q, -AGREEMENT_INSET)
    overshoot = arc.release_point(q, AGREEMENT_OVERSHOOT)
    limits = planner.settings.limits
    if not (limits.contains(*approach) and limits.contains(*overshoot)):
        return None
    if not bool(planner.shadow(arc.source).contains(*approach)):
        return None
    result = arc.fall_at(q, palm_length, AGREEMENT_OVERSHOOT)
    if result.outcome != "fall" or not result.target_stable:
        return None
    return TransitionSpec(planner.part, index, arc.source, arc.motion, approach, overshoot, result.target,
                          float(result.normalised_margin), float(mu), palm_length,
                          planner.settings.max_velocity)


def transition_specs(part_names: Sequence[str], count: int, seed: int, mu: float = 0.0,
                     settings: PlannerSettings | None = None) -> list[TransitionSpec]:
    """``count`` random transitions spread evenly over the parts (a random arc, a random point of it)."""
    library = load_parts_library()
    specs: list[TransitionSpec] = []
    for part_index, name in enumerate(part_names):
        planner = Planner(library[name], settings)
        arcs = [a for a in planner.graph.arcs if a.is_transition]
        rng = np.random.default_rng([int(seed), part_index])
        wanted = count // len(part_names) + (1 if part_index < count % len(part_names) else 0)
        made = 0
        for _ in range(20 * wanted):
            if made == wanted or not arcs:
                break
            spec = _transition_spec(planner, arcs[int(rng.integers(len(arcs)))], rng, len(specs), mu)
            if spec is not None:
                specs.append(spec)
                made += 1
    return specs


def agreement_table(results: Sequence[TransitionResult]) -> list[dict[str, Any]]:
    """Agreement per normalised-margin bin (in bin order), with the counts.

    The agreement is over the transitions whose start held (the part stayed in the source state
    when placed at rest inside the boundary); those whose start did not hold are counted apart.
    """
    order = [margin_bin(x) for x in (-1.0, *MARGIN_BIN_EDGES)]
    rows = []
    for label in order:
        inside = [r for r in results if r.margin_bin == label]
        held = [r for r in inside if r.held_at_start]
        agreed = sum(r.agrees for r in held)
        rows.append({"bin": label, "transitions": len(held), "agree": agreed,
                     "agreement": agreed / len(held) if held else math.nan,
                     "start_not_held": len(inside) - len(held), "dropped": sum(r.dropped for r in held)})
    return rows


def model_agreement(parts: Sequence[str] = AGREEMENT_PARTS, transitions: int = AGREEMENT_TRANSITIONS,
                    mu: float = 0.0, seed: int = 0, workers: int = DEFAULT_WORKERS,
                    settings: PlannerSettings | None = None, progress: Progress | None = None) -> dict[str, Any]:
    """Experiment 3: simulated falls against the model's targets, by normalised energy margin."""
    began = time.perf_counter()
    specs = transition_specs(parts, transitions, seed, mu, settings)
    results = run_parallel(run_transition, specs, workers, progress)
    clear = [r for r in results if r.normalised_margin >= CLEAR_MARGIN and r.held_at_start]
    return {"experiment": "agreement", "parts": list(parts), "mu": mu, "seed": seed, "workers": workers,
            "transitions": len(results), "by_margin": agreement_table(results),
            "clear_margin": CLEAR_MARGIN, "clear_agreement": (sum(r.agrees for r in clear) / len(clear)
                                                              if clear else math.nan),
            "elapsed": time.perf_counter() - began, "results": results}


# ---------------------------------------------------------------------------------------------
# Output.

def _jsonable(value: Any) -> Any:
    if hasattr(value, "__dataclass_fields__"):
        return {k: _jsonable(v) for k, v in asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    return value


def write_results(document: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """Write ``<name>.json``, ``<name>.csv`` (every trial), the sweep's ``<name>_table.csv`` and ``<name>.png``.

    ``name`` is the experiment's (``sweep_<part>`` for a sweep); returns the paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = document["experiment"] + (f"_{document['part']}" if document["experiment"] == "sweep" else "")
    json_path, csv_path = out / f"{name}.json", out / f"{name}.csv"
    json_path.write_text(json.dumps(_jsonable(document), indent=1) + "\n", encoding="utf-8")
    results = document["results"]
    with csv_path.open("w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream)
        columns = [f.name for f in fields(type(results[0]))] if results else []
        writer.writerow(columns)
        for result in results:
            writer.writerow([getattr(result, c) for c in columns])
    paths = [json_path, csv_path]
    if document["experiment"] == "sweep":
        table_path = out / f"{name}_table.csv"
        with table_path.open("w", newline="", encoding="utf-8") as stream:
            writer = csv.writer(stream)
            writer.writerow(["plan", "label", "friction_verified", "transitions", "min_normalised_margin"]
                            + [f"success_mu_{m:g}" for m in document["mus"]])
            for row in document["table"]:
                writer.writerow([row["plan"], row["label"], row["friction_verified"], row["transitions"],
                                 f"{row['min_margin']:.4f}"] + [f"{row['success'][m]:.3f}" for m in document["mus"]])
        paths.append(table_path)
    plotters = {"trial": _plot_trial, "sweep": _plot_sweep, "agreement": _plot_agreement}
    png_path = out / f"{name}.png"
    plotters[document["experiment"]](document, png_path)
    return paths + [png_path]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_trial(document: dict[str, Any], path: Path) -> None:
    plt = _pyplot()
    results = document["results"]
    figure, axes = plt.subplots(figsize=(7.0, 2.8), constrained_layout=True)
    for success, colour, text in ((True, "tab:green", "goal reached"), (False, "tab:red", "failed")):
        chosen = [r for r in results if r.success is success]
        axes.scatter([1000 * r.start_position for r in chosen], [1 if success else 0] * len(chosen), c=colour,
                     label=f"{text} ({len(chosen)})", s=30, edgecolors="black", linewidths=0.5)
    axes.set_yticks([0, 1], ["failed", "goal"])
    axes.set_ylim(-0.6, 1.6)
    axes.set_xlabel("start position of the CG along the flat left palm, mm")
    axes.set_title(f"{document['part']}: {document['plan']} at mu = {document['mu']:g} (planned for mu_max = "
                   f"{document['mu_max']:g}): {document['successes']}/{document['trials']}", fontsize=9)
    axes.legend(loc="upper right", fontsize=8, ncol=2)
    axes.grid(alpha=0.3)
    figure.savefig(path, dpi=120)
    plt.close(figure)


_LABEL_COLOURS = {"robust": "tab:green", "sensitive": "tab:red", "other": "tab:orange"}


def _plot_sweep(document: dict[str, Any], path: Path) -> None:
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7.5, 4.5), constrained_layout=True)
    mus = document["mus"]
    rng = np.random.default_rng(0)   # a small vertical jitter keeps coinciding lines apart
    for row in document["table"]:
        rates = np.array([row["success"][m] for m in mus]) + rng.uniform(-0.006, 0.006)
        axes.plot(mus, 100 * rates, "-o", color=_LABEL_COLOURS[row["label"]], alpha=0.55, lw=1.2, ms=3)
    for label, colour in _LABEL_COLOURS.items():
        axes.plot([], [], "-o", color=colour, label=f"{label} ({document['split'][label]})")
    axes.axvline(ROBUST_MU, color="grey", ls=":", lw=1)
    axes.axhline(100 * ROBUST_SUCCESS, color="grey", ls=":", lw=1)
    axes.set_xlabel("friction coefficient mu")
    axes.set_ylabel("trials reaching the goal, %")
    axes.set_ylim(-5, 105)
    axes.set_title(f"{document['part']}: {document['plans']} plans (mu_max = {document['mu_max']:g}), "
                   f"{document['trials_per_point']} trials per point", fontsize=9)
    axes.legend(loc="lower left", fontsize=8)
    axes.grid(alpha=0.3)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _plot_agreement(document: dict[str, Any], path: Path) -> None:
    plt = _pyplot()
    rows = document["by_margin"]
    figure, axes = plt.subplots(figsize=(6.0, 3.6), constrained_layout=True)
    values = [100 * r["agreement"] if r["transitions"] else 0.0 for r in rows]
    bars = axes.bar([r["bin"] for r in rows], values, color="tab:blue", edgecolor="black")
    for bar, row in zip(bars, rows):
        axes.text(bar.get_x() + bar.get_width() / 2, bar.get_height() + 1.5, f"{row['agree']}/{row['transitions']}",
                  ha="center", fontsize=8)
    axes.axhline(95, color="grey", ls=":", lw=1)
    axes.set_ylim(0, 112)
    axes.set_xlabel("normalised energy margin of the model's fall")
    axes.set_ylabel("simulated fall reaches the model's target, %")
    held = sum(r["transitions"] for r in rows)
    slipped = sum(r["start_not_held"] for r in rows)
    axes.set_title(f"model against pymunk at mu = {document['mu']:g}: {held} transitions of {len(document['parts'])} "
                   f"part(s)\n({slipped} more whose start slipped, left out)", fontsize=9)   # one line overflowed
    figure.savefig(path, dpi=120)
    plt.close(figure)

