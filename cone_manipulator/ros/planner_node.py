"""The ROS 2 planner node of the cone manipulator (``cone_planner``).

Thin: it validates requests, converts them (:mod:`cone_manipulator.ros.conversions`)
and calls the core (:class:`cone_manipulator.core.planner.Planner`,
:class:`cone_manipulator.core.tracker.ModelTracker`).

Interface (names relative to the node, node name ``cone_planner``):

- ``~/reorient`` (``srv/Reorient``): plan; with ``execute`` also run the plan on
  the driver (INVALID_START, before the palms move, if the driver's object state
  after the request has the part at rest in another state): publish its
  trajectory on ``driver_trajectory_topic``, follow ``joint_states_topic`` and
  ``driver_object_state_topic``, and answer once the trajectory's duration has
  passed (on the node's clock: the simulated time with ``use_sim_time``, as is
  ``execution_timeout``), the joints are at its end and the part is at rest:
  success only if the observed rest state is the goal (EXECUTION_FAILED at once
  if the joints have not left the trajectory's start ``driver_timeout`` after
  the plan does, also in wall time: a driver that rejected it; and if the
  joints jump, placed as a simulation's ``~/reset`` places them, not moved). Without a
  driver object state (e.g. a ros2_control rig without a part sensor) the
  model's estimate is the observation.
- ``~/reorient_part`` (``action/ReorientPart``): the same, always executing,
  with feedback at each step; a cancel before the joints have reached the
  trajectory's end stops the palms on its path (decelerating from its motion at
  2/3 of ``max_acceleration`` from where the node estimates them, the rest of the
  limit a margin for that estimate's lag:
  :func:`~cone_manipulator.core.trajectory.stop_on_path`) and returns CANCELED. Once
  they have, nothing is left to stop: a cancel is rejected, and one accepted
  just before is not acted on; the goal ends with the execution's outcome
  (SUCCEEDED or ABORTED), the part being judged at rest.
- ``~/get_transition_graph`` (``srv/GetTransitionGraph``): states and arcs,
  the arcs removed by device limits included (flagged, with the reason).
- publishes ``~/object_state_estimate`` (``ObjectState``, source MODEL) at
  ``estimate_rate``: the state the model predicts from the measured joint
  angles and the plan last executed (``has_rest_state`` false when nothing is
  known). While the joint states are on the executed plan's joint path, the
  model follows that path between them (:meth:`ModelTracker.measure`), so
  joint states the node drops when it falls behind (a simulation faster than
  real time, a loaded machine) miss no transition of the plan. Once one is off
  the path (a hold, a tracking error beyond the tolerances; warned once) it
  moves straight between them, which can cut a corner of the path between
  sparse joint states. Joint states without a stamp bound no times (see
  :mod:`cone_manipulator.core.tracker`: passes through the same point are then
  told apart by velocities and order only). The model knows the state only from
  an execution's start on: between executions, once the joints jump (between
  two stamped joint states farther than :data:`JUMP_SPEED_FACTOR` times the
  speed limits allow, and :data:`JUMP_TOLERANCE` more: placed, as the
  simulation's ``~/reset`` does, not moved)
  or the driver's object state has the part at rest in another state (or lost,
  or the model has it lost and the driver does not), the estimate is forgotten
  (warned): ``has_rest_state`` false, ``lost`` false, until the next execution.
- parameters: :data:`PARAMETERS` (``cone_planner`` section of
  ``config/cone_manipulator.yaml``), validated as a whole whenever one changes;
  a change of limits, speeds or margins empties the planner cache. The driver's
  topics are relative names (``cone_driver/joint_trajectory``,
  ``cone_driver/object_state``, ``joint_states``): both nodes run in one namespace
  (``__ns``) and find each other there, as the driver's own names are resolved.

Request conventions: ``start_configuration`` (0, 0) means not given (phi = 0
is no cone): plan-only, the planner picks a point well inside the start
state's shadow; executing, the measured joints. Executing, a given start
configuration (and a flat start's first point) must be within
:data:`START_TOLERANCE` of the measured joints: the trajectory starts where
the palms are. ``objective`` 0 and ``mu_max`` 0 take the node's defaults.

Concurrency: a :class:`SingleThreadedExecutor` (its overhead per request is a
fraction of a :class:`MultiThreadedExecutor`'s, which rebuilds its wait set in
contention with its threads), whose thread answers the plan-only requests that
take milliseconds and runs the subscriptions and the estimate timer (these feed
a :class:`threading.Condition` on which an execution waits: no callback spins).
Quick are: a remembered answer, an invalid request, and a plan by a cached
planner whose latest plan of the same kind (the request but for its start
configuration) took at most :data:`QUICK_PLAN_TIME` of CPU time, with no
simulation check, if no other request holds the planner (its lock is taken
without blocking). Planned there, such a request costs no hand-off to a thread
and back (two executor wake-ups) and no contention for the GIL between planning
threads. Everything that takes long (a graph, crossings or a new kind of plan
to compute, simulation checks, transition graphs, executions) runs on a pool of
:data:`WORKER_THREADS` threads, awaited by coroutine callbacks (services and
the action server in a reentrant callback group), so that the executor serves
on meanwhile: plan-only requests are served while an execution runs or a graph
is built. One execution at a time (a lock taken without blocking: BUSY
otherwise). Planners (each with its transition graph) are cached by part
geometry and settings (LRU, ``graph_cache_size``) under a lock; each cached
planner has its own lock around ``plan`` and remembers its latest plan-only
answers (a repeated request is answered without planning).
"""

from __future__ import annotations

import math
import sys
import threading
import time
import traceback
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.task import Future
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from cone_manipulator_msgs.action import ReorientPart
from cone_manipulator_msgs.msg import ObjectState
from cone_manipulator_msgs.srv import GetTransitionGraph, Reorient

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import JOINT_NAMES, StateId, angle_difference
from cone_manipulator.core.part import InvalidPartError, Part, load_parts_library
from cone_manipulator.core.planner import (ACCELERATION_LIMIT_RANGE, MAX_MU, MIN_FLAT_START_TILT, SPEED_LIMIT_RANGE,
                                          Objective, Plan, Planner, PlannerSettings, PlanningError, PlanRequest)
from cone_manipulator.core.tracker import ModelTracker
from cone_manipulator.core.trajectory import JointTrajectory, stop_on_path
from cone_manipulator.ros import process
from cone_manipulator.ros.parameters import (MIN_ANGLE, MIN_RATE, MIN_TIME, PHI_RANGE, ParameterSpec,
                                            resolve_topic)
from cone_manipulator.ros.conversions import (MessageError, RequestError, fill_plan_response, limits_from_msg,
                                              nonfinite_fields, object_state_from_msg, object_state_msg,
                                              part_from_msg, plan_request_from_msg, state_to_msg, trajectory_to_msg,
                                              transition_graph_to_msgs)

#: The node's default name.
NODE_NAME = "cone_planner"
#: Frame of the object state estimate.
WORLD_FRAME = "world"
#: Executing, the trajectory must start this close to the measured joints, rad (the driver's own tolerance).
START_TOLERANCE = 1e-2
#: The joints count as at the trajectory's end this close to its last point, rad.
FINAL_TOLERANCE = 1e-3
#: Joints slower than this are at rest, rad/s.
REST_SPEED = 1e-3
#: How often waits re-check timeouts, cancels and shutdown, s.
POLL_PERIOD = 0.05
#: Threads for the requests that take long (an execution, and plans and graphs with a graph or crossings to compute).
WORKER_THREADS = 8
#: Executing with a goal theta, the observed theta must be this close to it, rad.
GOAL_THETA_TOLERANCE = 0.05
#: Plan-only answers remembered per planner (repeated requests are answered without planning again).
ANSWER_CACHE_SIZE = 64
#: A plan-only request is planned on the executor's thread if the latest plan of its kind (the same request but
#: for the start configuration) took at most this much CPU time, s: moved starts plan about as fast (library
#: parts: the same medians, about 1 ms), while a first plan of a kind can take up to a second (crossings, memos).
QUICK_PLAN_TIME = 0.01
#: Kinds of plan-only request whose latest planning time each planner remembers.
PLAN_TIMES_SIZE = 1024
#: Queue depth of the services (requests waiting, answers not yet acknowledged).
SERVICE_QUEUE_DEPTH = 100
#: Queue depth of the joint states. The latest one is what counts (the execution's end, the estimate's pose); the
#: model does not need them all (between two it follows the plan's path), and a deeper queue only adds to the lag
#: of a node that falls behind: it would take every old joint state before the latest.
JOINT_STATES_DEPTH = 10
#: Executing, the joints planned from are measured at most this long (node clock) before the request, s
#: (more than a lagging real-time driver's stamps and the transport take).
JOINT_FRESHNESS = 0.5
#: Joints that moved farther between two stamped joint states than this many times the speed limits allow, and
#: JUMP_TOLERANCE more, jumped: they were placed (a reset of the simulation), not moved. Between executions the
#: estimate is then forgotten; during one the execution ends.
JUMP_SPEED_FACTOR = 2.0
#: The slack of a jump, rad: the motion of 0.1 s at the default speed limits (a real rig's receive-time stamps
#: can bunch joint states taken tens of milliseconds apart).
JUMP_TOLERANCE = 0.05

_CODES = Reorient.Response
_LIMIT_NAMES = ("phi_min", "phi_max", "beta_min", "beta_max", "palm_length", "forbid_hinge_crossing")
#: Parameters that make the planner settings (a change empties the planner cache).
SETTINGS_NAMES = _LIMIT_NAMES + ("max_velocity", "max_acceleration", "settle_time", "clearance",
                                 "min_overshoot", "max_overshoot", "flat_start_tilt", "flat_start_ramp_rate",
                                 "simulation_trials",
                                 "require_friction_verified")


_DEFAULT_SETTINGS = PlannerSettings()
_DEFAULT_LIMITS = _DEFAULT_SETTINGS.limits

#: The node's parameters; defaults of the planner settings are the core's.
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("parts_library", "", "parts library YAML file; empty: the package's config/parts.yaml"),
    ParameterSpec("phi_min", _DEFAULT_LIMITS.phi_min, "lower limit of the hinge opening phi, rad", *PHI_RANGE),
    ParameterSpec("phi_max", _DEFAULT_LIMITS.phi_max, "upper limit of the hinge opening phi, rad", *PHI_RANGE),
    ParameterSpec("beta_min", _DEFAULT_LIMITS.beta_min, "lower limit of the tilt beta, rad",
                  -0.5 * math.pi, 0.5 * math.pi),
    ParameterSpec("beta_max", _DEFAULT_LIMITS.beta_max, "upper limit of the tilt beta, rad",
                  -0.5 * math.pi, 0.5 * math.pi),
    ParameterSpec("palm_length", _DEFAULT_LIMITS.palm_length, "length of each palm from the hinge, m", 1e-3, 10.0),
    ParameterSpec("forbid_hinge_crossing", _DEFAULT_LIMITS.forbid_hinge_crossing,
                  "forbid falls in which the part slides over the hinge from one palm to the other"),
    ParameterSpec("max_velocity", list(_DEFAULT_SETTINGS.max_velocity), "speed limits [hinge, tilt], rad/s",
                  *SPEED_LIMIT_RANGE),
    ParameterSpec("max_acceleration", list(_DEFAULT_SETTINGS.max_acceleration),
                  "acceleration limits [hinge, tilt], rad/s^2", *ACCELERATION_LIMIT_RANGE),
    ParameterSpec("settle_time", _DEFAULT_SETTINGS.settle_time, "hold after each fall while the part settles, s",
                  MIN_TIME, 60.0),
    ParameterSpec("clearance", _DEFAULT_SETTINGS.clearance,
                  "wanted tilt clearance of stable moves from shadow boundaries, rad", MIN_ANGLE, 1.0),
    ParameterSpec("min_overshoot", _DEFAULT_SETTINGS.min_overshoot, "smallest overshoot past a boundary, rad",
                  MIN_ANGLE, 1.0),
    ParameterSpec("max_overshoot", _DEFAULT_SETTINGS.max_overshoot, "largest overshoot past a boundary, rad",
                  MIN_ANGLE, 1.0),
    ParameterSpec("flat_start_tilt", _DEFAULT_SETTINGS.flat_start_tilt,
                  "with a flat start, tilt past flat (rad) at which the palms hold while the part slides to the hinge",
                  MIN_FLAT_START_TILT, 0.5),
    ParameterSpec("flat_start_ramp_rate", _DEFAULT_SETTINGS.flat_start_ramp_rate,
                  "with a flat start and mu_max > 0, tilt rate (rad/s) of the slow ramp past the friction angle",
                  1e-3, 0.5),
    ParameterSpec("simulation_trials", _DEFAULT_SETTINGS.simulation_trials,
                  "simulated trials (pymunk rig, friction mu_max) that check each plan before it is returned; "
                  "0: off, for speed", 0, 1000),
    ParameterSpec("require_friction_verified", _DEFAULT_SETTINGS.require_friction_verified,
                  "with mu_max > 0, refuse (UNREACHABLE) rather than return a plan with crossings that are not "
                  "friction-verified (such plans otherwise carry a warning)"),
    ParameterSpec("default_objective", Objective.MOST_ROBUST.name.lower(),
                  "objective of requests with objective 0: most_robust, fewest_transitions or shortest_motion"),
    ParameterSpec("default_mu_max", 0.0, "friction bound of requests with mu_max 0", 0.0, MAX_MU),
    ParameterSpec("joint_names", list(JOINT_NAMES), "names of the hinge (phi) and tilt (beta) joints, in that order"),
    ParameterSpec("execution_timeout", 60.0, "longest execution, from sending the trajectory to rest, s",
                  MIN_TIME, 3600.0),
    ParameterSpec("driver_timeout", 2.0, "longest wait for joint states (and the driver's trajectory "
                  "subscription) before an execution times out, s", MIN_TIME, 60.0),
    ParameterSpec("graph_cache_size", 16, "planners (transition graphs) kept, least recently used dropped", 1, 10_000),
    ParameterSpec("estimate_rate", 10.0, "rate of ~/object_state_estimate, Hz", MIN_RATE, 1000.0),
    ParameterSpec("driver_trajectory_topic", "cone_driver/joint_trajectory",
                  "where executed trajectories go (the driver's ~/joint_trajectory); relative: in the node's namespace",
                  read_only=True),
    ParameterSpec("driver_object_state_topic", "cone_driver/object_state",
                  "the driver's observed object state; relative: in the node's namespace", read_only=True),
    ParameterSpec("joint_states_topic", "joint_states", "measured joint states; relative: in the node's namespace",
                  read_only=True),
)
_SPECS = {spec.name: spec for spec in PARAMETERS}


# ---------------------------------------------------------------- configuration

@dataclass(frozen=True)
class PlannerNodeConfig:
    """The node's validated configuration (replaced as a whole when a parameter changes)."""

    parts_library: str
    library: Mapping[str, Part]
    settings: PlannerSettings
    default_objective: Objective
    default_mu_max: float
    joint_names: tuple[str, str]
    execution_timeout: float
    driver_timeout: float
    graph_cache_size: int
    estimate_rate: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any], previous: "PlannerNodeConfig | None" = None
                    ) -> "PlannerNodeConfig":
        """Validate parameter values; the library is re-read only when ``parts_library`` changes.

        Raises:
            ValueError: every problem found, joined.
        """
        problems: list[str] = []

        def check(action: Callable[[], Any], what: str) -> Any:
            try:
                return action()
            except (ValueError, InvalidPartError, OSError) as exc:
                problems.append(f"{what}: {exc}")
                return None

        path = values["parts_library"]
        library = previous.library if previous is not None and previous.parts_library == path else check(
            lambda: load_parts_library(path or None), f"parts_library {path or '(default)'!r}")
        settings = check(lambda: PlannerSettings.from_mapping({k: values[k] for k in SETTINGS_NAMES}),
                         "planner settings")
        objective = check(lambda: Objective.parse(values["default_objective"]), "default_objective")
        names = list(values["joint_names"])
        if len(names) != 2 or len(set(names)) != 2 or not all(isinstance(n, str) and n for n in names):
            problems.append(f"joint_names must be two different non-empty names [hinge, tilt], got {names}")
        if not (math.isfinite(values["default_mu_max"]) and values["default_mu_max"] >= 0.0):
            problems.append(f"default_mu_max must be a finite number >= 0, got {values['default_mu_max']}")
        for name in ("execution_timeout", "driver_timeout", "estimate_rate"):
            if not (math.isfinite(values[name]) and values[name] > 0.0):
                problems.append(f"{name} must be a finite positive number, got {values[name]}")
        if values["graph_cache_size"] < 1:
            problems.append(f"graph_cache_size must be >= 1, got {values['graph_cache_size']}")
        if problems:
            raise ValueError("; ".join(problems))
        return cls(path, library, settings, objective, float(values["default_mu_max"]), tuple(names),
                   float(values["execution_timeout"]), float(values["driver_timeout"]),
                   int(values["graph_cache_size"]), float(values["estimate_rate"]))


# ---------------------------------------------------------------- the planner cache

class CachedPlanner:
    """A planner shared between requests, with a lock around planning, and its latest plan-only answers.

    The planner is deterministic, so a plan-only request equal to an earlier one (same core request
    and joint names) gets the earlier answer: the same, never modified, response message. It also
    remembers how long the latest plan of each kind of request took (:meth:`plan_if_quick`).
    """

    def __init__(self, planner: Planner) -> None:
        """Wrap ``planner``."""
        self.planner = planner
        self._lock = threading.Lock()
        self._answers: OrderedDict[tuple, Reorient.Response] = OrderedDict()
        self._answers_lock = threading.Lock()
        self._plan_times: OrderedDict[PlanRequest, float] = OrderedDict()     # under the lock

    def plan(self, request: PlanRequest) -> Plan:
        """:meth:`Planner.plan`, one request at a time."""
        with self._lock:
            return self._plan(request)

    def plan_if_quick(self, request: PlanRequest) -> Plan | None:
        """:meth:`plan` if it takes milliseconds, else None; never waits.

        Quick: no simulation check, the latest plan of the request's kind (the request but for its start
        configuration) took at most :data:`QUICK_PLAN_TIME` of CPU time, and no other request holds the planner (its
        lock is taken without blocking: another request may hold it for seconds).
        """
        if not self._lock.acquire(blocking=False):
            return None
        try:
            kind = _kind(request)
            took = self._plan_times.get(kind)
            if self.planner.settings.simulation_trials or took is None or took > QUICK_PLAN_TIME:
                return None
            return self._plan(request, kind)
        finally:
            self._lock.release()

    def _plan(self, request: PlanRequest, kind: PlanRequest | None = None) -> Plan:
        """Plan (the lock held) and remember how long it took, for the request's ``kind`` (:func:`_kind`).

        The thread's CPU time, which waits for the GIL or the CPU (other planning threads, a loaded
        machine) do not lengthen.
        """
        began = time.thread_time()
        plan = self.planner.plan(request)
        kind = _kind(request) if kind is None else kind
        self._plan_times[kind] = time.thread_time() - began
        self._plan_times.move_to_end(kind)
        while len(self._plan_times) > PLAN_TIMES_SIZE:
            self._plan_times.popitem(last=False)
        return plan

    def answer(self, key: tuple) -> Reorient.Response | None:
        """The answer remembered for ``key`` (a request and the joint names), or None."""
        with self._answers_lock:
            answer = self._answers.get(key)
            if answer is not None:
                self._answers.move_to_end(key)
            return answer

    def remember(self, key: tuple, answer: Reorient.Response) -> Reorient.Response:
        """Keep ``answer`` for ``key`` (the ANSWER_CACHE_SIZE latest); returns it."""
        with self._answers_lock:
            self._answers[key] = answer
            while len(self._answers) > ANSWER_CACHE_SIZE:
                self._answers.popitem(last=False)
        return answer


def _kind(request: PlanRequest) -> PlanRequest:
    """The request without its start configuration: requests of one kind plan about as fast."""
    return replace(request, start_configuration=None)


class PlannerCache:
    """Planners by (part geometry, settings), least recently used dropped first; thread-safe."""

    def __init__(self, size: int) -> None:
        """An empty cache of at most ``size`` planners."""
        self._size = size
        self._entries: OrderedDict[tuple, CachedPlanner] = OrderedDict()
        self._lock = threading.Lock()

    @staticmethod
    def _key(part: Part, settings: PlannerSettings) -> tuple:
        return part.hull.tobytes(), np.asarray(part.center_of_gravity, dtype=float).tobytes(), settings

    def find(self, part: Part, settings: PlannerSettings) -> CachedPlanner | None:
        """The cached planner, or None."""
        with self._lock:
            entry = self._entries.get(key := self._key(part, settings))
            if entry is not None:
                self._entries.move_to_end(key)
            return entry

    def get(self, part: Part, settings: PlannerSettings) -> CachedPlanner:
        """The cached planner, or a new one (its graph is built outside the lock)."""
        entry = self.find(part, settings)
        if entry is not None:
            return entry
        key = self._key(part, settings)
        built = CachedPlanner(Planner(part, settings))
        with self._lock:
            entry = self._entries.setdefault(key, built)
            self._entries.move_to_end(key)
            self._trim()
        return entry

    def configure(self, size: int, clear: bool) -> None:
        """Change the size; with ``clear`` drop every planner."""
        with self._lock:
            self._size = size
            if clear:
                self._entries.clear()
            self._trim()

    def _trim(self) -> None:
        while len(self._entries) > self._size:
            self._entries.popitem(last=False)


# ---------------------------------------------------------------- inputs

@dataclass(frozen=True)
class JointSample:
    """Latest measured joints (in ``joint_names`` order), when they came (monotonic) and whether they moved.

    ``stamp`` is the joint state's header stamp: the time of the measurement (zero: unstamped); ``measured`` the
    same in seconds, NaN when unstamped (for the model tracker: no time bound; the receive time would bunch up
    when the node lags).
    """

    positions: tuple[float, float]
    moving: bool
    received: float
    stamp: Any
    measured: float

    @property
    def stamped(self) -> bool:
        """Whether the joint state came with a stamp."""
        return math.isfinite(self.measured)

    @property
    def stamp_ns(self) -> int:
        """The stamp in nanoseconds (0: unstamped)."""
        return self.stamp.sec * 1_000_000_000 + self.stamp.nanosec


def _jump(previous: JointSample | None, latest: JointSample, max_velocity: Sequence[float]) -> str:
    """How the joints jumped from ``previous`` to ``latest``; empty if they did not, or the stamps do not tell.

    Jumped: a joint moved farther than :data:`JUMP_SPEED_FACTOR` times its speed limit over the time between the
    stamps, and :data:`JUMP_TOLERANCE` more. Unstamped joint states, or stamps going back, tell nothing.
    """
    if previous is None or not (previous.stamped and latest.stamped) or latest.measured < previous.measured:
        return ""
    elapsed = latest.measured - previous.measured
    reach = JUMP_TOLERANCE + JUMP_SPEED_FACTOR * elapsed * np.asarray(max_velocity, dtype=float)
    if np.all(np.abs(np.subtract(latest.positions, previous.positions)) <= reach):
        return ""
    return (f"from phi={previous.positions[0]:.4f}, beta={previous.positions[1]:.4f} to "
            f"phi={latest.positions[0]:.4f}, beta={latest.positions[1]:.4f} in {elapsed:.3f} s")


@dataclass(frozen=True)
class DriverStateSample:
    """Latest object state of the driver, when it came (monotonic) and its running count."""

    msg: ObjectState
    received: float
    count: int


@dataclass(frozen=True)
class Outcome:
    """How an execution ended: error code, message and the observed object state."""

    code: int
    message: str
    observed: ObjectState | None = None


def _describe_observed(msg: ObjectState) -> str:
    source = {ObjectState.SOURCE_MODEL: "model", ObjectState.SOURCE_SIMULATION: "simulation",
              ObjectState.SOURCE_SENSOR: "sensor"}.get(msg.source, str(msg.source))
    if msg.lost:
        return f"the part is lost (dropped or unsupported) ({source})"
    if not msg.has_rest_state:
        return f"no rest state, theta={msg.theta:.4f} ({source})"
    state = object_state_from_msg(msg)
    return f"state {state}, theta={msg.theta:.4f}{'' if msg.at_rest else ', moving'} ({source})"


# ---------------------------------------------------------------- the node

class ConePlannerNode(Node):
    """The ``cone_planner`` node (see the module docstring for its interface)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        """Declare and validate the parameters; create the services, the action, topics and timer."""
        super().__init__(node_name, **kwargs)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, spec.descriptor())
        self.config = PlannerNodeConfig.from_values(self._values())
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.planners = PlannerCache(self.config.graph_cache_size)
        self._execution_lock = threading.Lock()
        self._stopping = threading.Event()
        self._workers = ThreadPoolExecutor(WORKER_THREADS, thread_name_prefix=node_name)
        self._in_workers = 0       # requests handed to the workers and not answered yet (executor thread only)
        self._inputs = threading.Condition()
        self._joints: JointSample | None = None
        self._driver_state: DriverStateSample | None = None
        self._ignored_joint_states: tuple[float, str] = (-math.inf, "")     # when (monotonic) and why
        self._tracker: ModelTracker | None = None
        # A flat start lies on the catch boundary, where the model has no stable state (as in the planner's
        # replay): the tracker ignores the joints while they are within START_TOLERANCE of the plan's first point.
        self._flat_start: np.ndarray | None = None
        # Jumps of the joints seen (every pair of joint states, see _jump), counted, and the latest's description;
        # while an execution runs they are judged by the speed limits it planned with.
        self._joint_jumps: tuple[int, str] = (0, "")
        self._jump_speeds: Sequence[float] | None = None
        # ReorientPart goals being served (by goal id): set once the joints have reached the trajectory's end.
        self._motion_ended: dict[bytes, threading.Event] = {}

        requests = ReentrantCallbackGroup()
        value = self._value
        self.trajectory_topic = resolve_topic(self, "driver_trajectory_topic", value("driver_trajectory_topic"))
        self.joint_states_topic = resolve_topic(self, "joint_states_topic", value("joint_states_topic"))
        driver_state_topic = resolve_topic(self, "driver_object_state_topic", value("driver_object_state_topic"))
        self._trajectory_publisher = self.create_publisher(JointTrajectoryMsg, self.trajectory_topic, 10)
        self._estimate_publisher = self.create_publisher(ObjectState, "~/object_state_estimate", 10)
        self.create_subscription(JointState, self.joint_states_topic, self._on_joint_states, JOINT_STATES_DEPTH)
        self.create_subscription(ObjectState, driver_state_topic, self._on_driver_state, 10)
        self._estimate_timer = self.create_timer(1.0 / self.config.estimate_rate, self.publish_estimate)
        # The services' default queue (10, reliable, volatile) drops requests, and answers, when more
        # clients call at once: the same profile with a deeper queue.
        services_qos = QoSProfile(depth=SERVICE_QUEUE_DEPTH)
        self.create_service(Reorient, "~/reorient", self._on_reorient, qos_profile=services_qos,
                            callback_group=requests)
        self.create_service(GetTransitionGraph, "~/get_transition_graph", self._on_get_transition_graph,
                            qos_profile=services_qos, callback_group=requests)
        self._action_server = ActionServer(self, ReorientPart, "~/reorient_part", self._on_reorient_part,
                                           cancel_callback=self._on_cancel,
                                           callback_group=requests)
        self.get_logger().info(f"ready: limits {self.config.settings.limits.describe()}; trajectories to "
                               f"{self.trajectory_topic}")

    # -- parameters

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _values(self) -> dict[str, Any]:
        return {spec.name: self._value(spec.name) for spec in PARAMETERS}

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters if p.name in _SPECS}
        try:
            PlannerNodeConfig.from_values(self._values() | proposed, self.config)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        previous, self.config = self.config, PlannerNodeConfig.from_values(self._values(), self.config)
        settings_changed = previous.settings != self.config.settings or previous.library is not self.config.library
        self.planners.configure(self.config.graph_cache_size, clear=settings_changed)
        if previous.estimate_rate != self.config.estimate_rate:
            self.destroy_timer(self._estimate_timer)
            self._estimate_timer = self.create_timer(1.0 / self.config.estimate_rate, self.publish_estimate)
        if settings_changed:
            self.get_logger().info(f"planner settings changed: cache emptied; limits "
                                   f"{self.config.settings.limits.describe()}")

    # -- inputs (on the executor's thread)

    def _no_joint_states(self, what: str, otherwise: str) -> str:
        """``what`` (no usable joint states) and why: those ignored within ``driver_timeout``, else ``otherwise``."""
        when, why = self._ignored_joint_states
        recent = time.monotonic() - when <= self.config.driver_timeout
        return f"{what}: joint states came but were ignored, {why}" if recent else f"{what}: {otherwise}"

    def _on_joint_states(self, msg: JointState) -> None:
        names = list(msg.name)
        joint_names = self.config.joint_names
        if any(n not in names for n in joint_names) or len(msg.position) != len(names):
            self._ignored_joint_states = (time.monotonic(), f"without {list(joint_names)} (got {names} with "
                                                            f"{len(msg.position)} positions)")
            self.get_logger().warn(f"ignoring joint states {self._ignored_joint_states[1]}", throttle_duration_sec=5.0)
            return
        index = [names.index(n) for n in joint_names]
        positions = (float(msg.position[index[0]]), float(msg.position[index[1]]))
        if not all(map(math.isfinite, positions)):
            self._ignored_joint_states = (time.monotonic(), f"with NaN or infinite positions {list(positions)}")
            self.get_logger().warn(f"ignoring joint states {self._ignored_joint_states[1]}", throttle_duration_sec=5.0)
            return
        velocities = (float(msg.velocity[index[0]]), float(msg.velocity[index[1]])) \
            if len(msg.velocity) == len(names) else None
        if velocities is not None and not all(map(math.isfinite, velocities)):
            velocities = None   # e.g. ros2_control's broadcaster for a joint without a velocity interface: unknown
        with self._inputs:
            if velocities is not None:
                moving = max(map(abs, velocities)) > REST_SPEED
            else:
                moving = self._joints is not None and max(
                    abs(a - b) for a, b in zip(positions, self._joints.positions)) > 1e-6
            stamp = msg.header.stamp
            measured = stamp.sec + 1e-9 * stamp.nanosec if stamp.sec or stamp.nanosec else math.nan
            previous, self._joints = self._joints, JointSample(positions, moving, time.monotonic(), stamp, measured)
            speeds = self.config.settings.max_velocity if self._jump_speeds is None else self._jump_speeds
            jump = _jump(previous, self._joints, speeds)
            if jump:
                self._joint_jumps = (self._joint_jumps[0] + 1, jump)
                if self._tracker is not None and not self._execution_lock.locked():
                    self._forget_estimate(f"the joints jumped {jump} (placed, not moved: a reset of the simulation?)")
            if self._flat_start is not None and np.abs(np.subtract(positions, self._flat_start)).max() > \
                    START_TOLERANCE:
                self._flat_start = None   # the palms have left the flat start: the part is in the start state
            if self._tracker is not None and self._flat_start is None:
                try:
                    on_path = self._tracker.on_path
                    self._tracker.measure(positions, measured, velocities)
                    if on_path and not self._tracker.on_path:
                        when = f"stamp {measured:.3f} s" if math.isfinite(measured) else "unstamped"
                        self.get_logger().warn(
                            f"joint states left the executed trajectory's path at phi={positions[0]:.4f}, "
                            f"beta={positions[1]:.4f} ({when}): the model estimate moves straight "
                            f"between joint states from here on (a hold, another trajectory or a tracking error)")
                except Exception:  # e.g. joints outside the model's domain: forget the estimate, keep serving
                    self.get_logger().error(f"model tracking failed at phi={positions[0]:.4f}, "
                                            f"beta={positions[1]:.4f}; estimate reset:\n{traceback.format_exc()}")
                    self._tracker = None
            self._inputs.notify_all()

    def _on_driver_state(self, msg: ObjectState) -> None:
        with self._inputs:
            count = self._driver_state.count + 1 if self._driver_state is not None else 1
            self._driver_state = DriverStateSample(msg, time.monotonic(), count)
            tracker = self._tracker
            if tracker is not None and not self._execution_lock.locked() and (msg.lost or msg.at_rest
                                                                             and msg.has_rest_state):
                try:
                    observed = object_state_from_msg(msg)
                except MessageError as exc:
                    self.get_logger().warn(f"ignoring the driver's object state: {exc}", throttle_duration_sec=5.0)
                else:
                    if (observed is None) != (tracker.state is None) or observed is not None and not \
                            tracker.state.matches(observed.edge_normal_angle, observed.palm):
                        self._forget_estimate(f"the driver observes {_describe_observed(msg)}, the model "
                                              f"{tracker.state or 'the part lost'} (the part did not follow the "
                                              f"plan, or was placed elsewhere)")
            self._inputs.notify_all()

    def _jumped(self) -> str:
        """An execution's end by a jump of the joints: the estimate forgotten, and why (inputs lock held)."""
        jump = self._joint_jumps[1]
        self._forget_estimate(f"the joints jumped {jump} during an execution")
        return f"the joints jumped {jump} (placed, not moved: a reset of the simulation?); the execution is abandoned"

    def _forget_estimate(self, why: str) -> None:
        """The model cannot know the part's state any more (placed, or seen elsewhere): say so (inputs lock held)."""
        self._tracker, self._flat_start = None, None
        self.get_logger().warn(f"model estimate forgotten: {why}; ~/object_state_estimate has no rest state until "
                               f"the next execution")

    def _estimate(self) -> ObjectState:
        """The model's object state now (call with the inputs lock held).

        Stamped with the measured joints' stamp when it is based on them (the node's clock may lag a
        simulation that runs faster than real time), else with the node's clock.
        """
        stamp = self.get_clock().now().to_msg()
        tracker, joints = self._tracker, self._joints
        pose = None
        if tracker is not None and joints is not None and tracker.state is not None:
            try:
                pose = mechanics.rest_pose(tracker.part, tracker.state, *joints.positions)
            except Exception:  # e.g. joints outside the model's domain
                self.get_logger().error(f"no model estimate at {joints.positions}:\n{traceback.format_exc()}",
                                        throttle_duration_sec=5.0)
        if pose is None:
            lost = tracker is not None and tracker.state is None
            return object_state_msg(ObjectState.SOURCE_MODEL, stamp, WORLD_FRAME, 0.0, 0.0, 0.0, (False, False),
                                    False, None, lost)
        if joints.stamped:   # else the node's clock
            stamp = joints.stamp
        return object_state_msg(ObjectState.SOURCE_MODEL, stamp, WORLD_FRAME, *pose.cg_world, pose.theta,
                                (True, True), not joints.moving, tracker.state, False)

    def publish_estimate(self) -> None:
        """Publish ``~/object_state_estimate``."""
        with self._inputs:
            msg = self._estimate()
        self._estimate_publisher.publish(msg)

    def _wait(self, ready: Callable[[], bool], timeout: float, cancelled: Callable[[], bool] = lambda: False
              ) -> bool:
        """Wait (no spinning) until ``ready()`` holds, at most ``timeout`` s, unless cancelled or stopping."""
        deadline = time.monotonic() + timeout
        with self._inputs:
            while not ready():
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or cancelled() or self._stopping.is_set():
                    return False
                self._inputs.wait(min(remaining, POLL_PERIOD))
        return True

    # -- requests (the requests callback group)

    async def _in_worker(self, function: Callable[..., Any], *args: Any) -> Any:
        """``function(*args)`` on a worker thread, awaited: the executor's thread serves on meanwhile."""
        done, executor = Future(), self.executor

        def run() -> None:
            try:
                done.set_result(function(*args))
            except BaseException as exc:  # handed to the awaiting callback
                done.set_exception(exc)
            executor.wake()     # the executor resumes the awaiting callback now

        self._in_workers += 1
        try:
            self._workers.submit(run)
            return await done
        finally:
            self._in_workers -= 1

    def serving(self) -> bool:
        """Whether requests handed to the worker threads are still unanswered."""
        return self._in_workers > 0

    async def _on_reorient(self, request: Reorient.Request, response: Reorient.Response) -> Reorient.Response:
        execute = bool(request.execute)
        quick = None if execute else self._serve(request, response, False, quick_only=True)
        return quick if quick is not None else await self._in_worker(self._serve, request, response, execute)

    def _on_cancel(self, goal_handle) -> CancelResponse:
        """Accept a cancel unless the goal's joints have reached its trajectory's end (nothing left to stop)."""
        ended = self._motion_ended.get(bytes(goal_handle.goal_id.uuid))
        return CancelResponse.REJECT if ended is not None and ended.is_set() else CancelResponse.ACCEPT

    async def _on_reorient_part(self, goal_handle) -> ReorientPart.Result:
        def feedback(index: int, count: int, predicted, observed: ObjectState) -> None:
            goal_handle.publish_feedback(ReorientPart.Feedback(step_index=index, step_count=count,
                                                               predicted_state=predicted, observed_state=observed))

        key = bytes(goal_handle.goal_id.uuid)
        self._motion_ended[key] = ended = threading.Event()
        try:
            result = await self._in_worker(self._serve, goal_handle.request, ReorientPart.Result(), True, feedback,
                                           lambda: goal_handle.is_cancel_requested, False, ended)
        finally:
            del self._motion_ended[key]
        if result.error_code == _CODES.CANCELED:
            goal_handle.canceled()
        elif result.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result

    def _serve(self, request, response, execute: bool, feedback: Callable | None = None,
               cancelled: Callable[[], bool] = lambda: False, quick_only: bool = False,
               ended: threading.Event | None = None):
        """Answer a Reorient request or ReorientPart goal; never raises.

        With ``quick_only`` (plan-only, on the executor's thread): None where the answer would take long
        (no cached planner, a plan not known to be quick, or the planner busy). ``ended`` is set once the
        joints have reached the executed trajectory's end (from then on cancels are not acted on).
        """
        try:
            config = self.config
            part = part_from_msg(request.part, config.library)
            plan_request = plan_request_from_msg(request, part, config.default_objective, config.default_mu_max,
                                                 config.settings.limits.palm_length)
            if not execute:
                key = (plan_request, config.joint_names)
                planner = (self.planners.find if quick_only else self.planners.get)(part, config.settings)
                if planner is None:     # quick_only: the graph is to be built
                    return None
                answer = planner.answer(key)
                if answer is not None:
                    return answer
                plan = planner.plan_if_quick(plan_request) if quick_only else planner.plan(plan_request)
                if plan is None:
                    return None
                fill_plan_response(response, plan, config.joint_names)
                return planner.remember(key, self._succeed(response, self._plan_summary(plan)))
            if not self._execution_lock.acquire(blocking=False):
                raise RequestError(_CODES.BUSY, "another execution is running; try again when it has ended "
                                                "(plan-only requests are served meanwhile)")
            try:
                outcome = self._execute(part, plan_request, response, config, feedback, cancelled, ended)
            finally:
                with self._inputs:
                    self._jump_speeds = None
                self._execution_lock.release()
            if outcome.observed is not None:
                response.executed = True
                response.observed_final_state = outcome.observed
            if outcome.code != _CODES.OK:
                return self._fail(response, outcome.code, outcome.message)
            return self._succeed(response, outcome.message)
        except InvalidPartError as exc:
            return self._fail(response, _CODES.INVALID_PART, f"invalid part: {exc}")
        except RequestError as exc:
            return self._fail(response, exc.code, str(exc))
        except PlanningError as exc:
            return self._fail(response, int(exc.code), exc.reason)
        except Exception as exc:  # never crash on a request, never swallow silently
            self.get_logger().error(f"internal error serving a reorientation:\n{traceback.format_exc()}")
            return self._fail(response, _CODES.INVALID_REQUEST, f"internal error: {type(exc).__name__}: {exc}")

    @staticmethod
    def _plan_summary(plan: Plan) -> str:
        text = (f"plan: {len(plan.steps)} steps, {len(plan.transitions)} transitions, {plan.duration:.2f} s, "
                f"planned in {1e3 * plan.planning_time:.1f} ms")
        if plan.simulation is not None:
            text += (f"; simulation check: {plan.simulation.successes}/{plan.simulation.trials} trials at "
                     f"mu = {plan.simulation.mu:g} reached the goal")
        return text + "".join(f"; warning: {w}" for w in plan.warnings)

    def _succeed(self, response, message: str):
        response.success, response.error_code, response.message = True, _CODES.OK, message
        return response

    def _fail(self, response, code: int, message: str):
        response.success, response.error_code, response.message = False, int(code), message
        self.get_logger().warn(f"request refused ({code}): {message}")
        return response

    async def _on_get_transition_graph(self, request: GetTransitionGraph.Request,
                                       response: GetTransitionGraph.Response) -> GetTransitionGraph.Response:
        return await self._in_worker(self._transition_graph, request, response)

    def _transition_graph(self, request: GetTransitionGraph.Request, response: GetTransitionGraph.Response
                          ) -> GetTransitionGraph.Response:
        """Answer a GetTransitionGraph request; never raises."""
        codes = GetTransitionGraph.Response
        try:
            config = self.config
            part = part_from_msg(request.part, config.library)
            bad = nonfinite_fields(request.part, "part")
            if bad:
                raise InvalidPartError(f"{', '.join(bad)} must be finite numbers (got NaN or infinity)")
            try:
                limits = limits_from_msg(request.limits, config.settings.limits)
            except MessageError as exc:
                raise RequestError(codes.OUT_OF_LIMITS, f"invalid device limits: {exc}") from None
            graph = self.planners.get(part, replace(config.settings, limits=limits)).planner.graph
            response.states, response.arcs = transition_graph_to_msgs(graph)
            return self._succeed(response, graph.summary())
        except InvalidPartError as exc:
            return self._fail(response, codes.INVALID_PART, f"invalid part: {exc}")
        except RequestError as exc:
            return self._fail(response, exc.code, str(exc))
        except Exception as exc:  # never crash on a request, never swallow silently
            self.get_logger().error(f"internal error computing a transition graph:\n{traceback.format_exc()}")
            return self._fail(response, codes.INVALID_REQUEST, f"internal error: {type(exc).__name__}: {exc}")

    # -- execution

    def _execute(self, part: Part, request: PlanRequest, response, config: PlannerNodeConfig,
                 feedback: Callable | None, cancelled: Callable[[], bool],
                 ended: threading.Event | None = None) -> Outcome:
        """Plan from the measured joints, send the trajectory and follow it to rest (holds the execution lock)."""
        timeout = config.driver_timeout
        arrived = self.get_clock().now().nanoseconds
        # Joints measured about when the request came (by their stamps; unstamped ones count as fresh): when
        # the inputs lag (a simulation far faster than real time), the last sample taken may predate e.g. a reset.
        since = arrived - round(JOINT_FRESHNESS * 1e9)

        def fresh() -> bool:
            joints = self._joints
            if joints is None or time.monotonic() - joints.received > timeout:
                return False
            return not joints.stamped or joints.stamp_ns >= since

        if not self._wait(fresh, timeout, cancelled):
            if cancelled():
                return Outcome(_CODES.CANCELED, "canceled before execution")
            joints = self._joints
            if joints is not None and time.monotonic() - joints.received <= timeout:
                raise RequestError(_CODES.TIMEOUT, f"the joint states on {self.joint_states_topic} are stamped "
                                   f"{(since - joints.stamp_ns) * 1e-9 + JOINT_FRESHNESS:.2f} s before the request "
                                   f"came (node clock): is the driver's clock (use_sim_time) the node's?")
            publishers = self.count_publishers(self.joint_states_topic)
            raise RequestError(_CODES.TIMEOUT, self._no_joint_states(
                f"no usable joint states on {self.joint_states_topic} within {timeout:g} s",
                f"{publishers} publisher{'' if publishers == 1 else 's'} of it sent nothing (the ros2_control backend "
                f"relays its controller's joint_state_broadcaster: is that running?)" if publishers else
                "nobody publishes it: is the driver running?"))
        resting = self._resting_state_after(arrived, timeout, cancelled)
        if cancelled():
            return Outcome(_CODES.CANCELED, "canceled before execution")
        # Measured once the driver's state after the request has come (its joint states come with it): a reset
        # of the simulation just before the request is then seen, not taken for a jump during the execution.
        with self._inputs:      # an execution ends if the joints jump from here on
            self._jump_speeds, jumps_before = config.settings.max_velocity, self._joint_jumps[0]
            measured = np.array(self._joints.positions)
        if request.start_configuration is not None and not request.flat_start:
            phi, beta = request.start_configuration
            if np.abs(np.array([phi, beta]) - measured).max() > START_TOLERANCE:
                raise RequestError(_CODES.INVALID_START, f"start configuration (phi={phi:.4f}, beta={beta:.4f}) is not "
                                   f"where the device is (measured phi={measured[0]:.4f}, beta={measured[1]:.4f}); "
                                   f"leave it (0, 0) to start there")
        if resting is not None and not request.start.matches(resting.edge_normal_angle, resting.palm):
            raise RequestError(_CODES.INVALID_START, f"the part rests in {resting} (the driver's object state), not "
                                                     f"in the start {request.start}: give the state it is in")
        # Plan from where the device is (a flat start uses the measured opening).
        request = replace(request, start_configuration=(float(measured[0]), float(measured[1])))
        plan = self.planners.get(part, config.settings).plan(request)
        fill_plan_response(response, plan, config.joint_names)
        start = plan.trajectory.positions[0]
        if np.abs(start - measured).max() > START_TOLERANCE:
            raise RequestError(_CODES.INVALID_START, f"the plan starts at phi={start[0]:.4f}, beta={start[1]:.4f} but "
                               f"the device is at phi={measured[0]:.4f}, beta={measured[1]:.4f}; move it there first")
        if not self._wait(lambda: self._trajectory_publisher.get_subscription_count() > 0, timeout, cancelled):
            if cancelled():
                return Outcome(_CODES.CANCELED, "canceled before execution")
            raise RequestError(_CODES.TIMEOUT, f"nobody subscribes to {self.trajectory_topic} within {timeout:g} s: "
                                               f"is the driver running?")
        if cancelled():     # (planning can take seconds)
            return Outcome(_CODES.CANCELED, "canceled before execution")
        with self._inputs:
            if self._joint_jumps[0] > jumps_before:     # placed while it waited or planned: the plan starts elsewhere
                return Outcome(_CODES.EXECUTION_FAILED, self._jumped(), None)
            self._tracker = ModelTracker(part, request.start, config.settings.limits.palm_length)
            self._flat_start = start if request.flat_start else None
            if self._flat_start is None:
                self._tracker.update(*self._joints.positions)
            # Between the joint states (some may be dropped) the model follows the plan's path, not a chord.
            self._tracker.expect(plan.trajectory, self._joints.measured)
            driver_count = self._driver_state.count if self._driver_state is not None else 0
        self._trajectory_publisher.publish(trajectory_to_msg(plan.trajectory, config.joint_names))
        self.get_logger().info(f"executing: {self._plan_summary(plan)}")
        outcome = self._follow(part, plan, config, jumps_before, driver_count, feedback, cancelled, ended)
        outcome = replace(outcome, message=f"{outcome.message} ({self._plan_summary(plan)})")
        self.get_logger().info(f"execution ended ({outcome.code}): {outcome.message}")
        return outcome

    def _resting_state_after(self, stamp_ns: int, timeout: float, cancelled: Callable[[], bool]) -> StateId | None:
        """The rest state of the driver's first object state stamped from ``stamp_ns`` on (node clock), if at rest.

        None without a driver object state (a rig without a part sensor), when none comes within ``timeout`` s,
        and when the part is moving, lost or between states: then the execution goes by the request's start.
        """
        if self._driver_state is None:
            return None
        count = self._driver_state.count

        def fresh() -> bool:     # (unstamped: received after the request)
            stamp = self._driver_state.msg.header.stamp
            taken = stamp.sec * 1_000_000_000 + stamp.nanosec
            return taken >= stamp_ns if taken > 0 else self._driver_state.count > count

        if not self._wait(fresh, timeout, cancelled):
            return None
        msg = self._driver_state.msg
        return object_state_from_msg(msg) if msg.at_rest else None

    def _follow(self, part: Part, plan: Plan, config: PlannerNodeConfig, jumps_before: int, driver_count: int,
                feedback: Callable | None, cancelled: Callable[[], bool], ended: threading.Event | None = None
                ) -> Outcome:
        """Wait for the end of the trajectory and the part at rest; feedback at each step.

        A cancel counts only until the joints have reached the trajectory's end (then ``ended`` is set): after
        that nothing is left to stop, and the part is judged once at rest. A jump of the joints (:func:`_jump`, by
        the speed limits planned with) since the joints were measured to plan from (``jumps_before`` jumps seen
        then) ends the execution at once: the palms were placed elsewhere (a simulation's ``~/reset``), no stop
        is sent, and the estimate is forgotten.
        """
        clock = self.get_clock()     # sim time with use_sim_time: the driver may run faster than real time
        started = clock.now()
        final = plan.trajectory.positions[-1]
        step_starts = np.array([step.start_time for step in plan.steps])
        step_index = -1
        settled_count: int | None = None     # driver object states counted when the joints reached the end
        # When the plan leaves its start (by more than START_TOLERANCE), and whether the joints have left it.
        first = plan.trajectory.positions[0]
        away = np.flatnonzero(np.abs(plan.trajectory.positions - first).max(axis=1) > START_TOLERANCE)
        leaves = float(plan.trajectory.times[away[0]]) if away.size else math.inf
        moved, published, arrived = False, time.monotonic(), False
        while True:
            with self._inputs:
                self._inputs.wait(POLL_PERIOD)
                joints, driver = self._joints, self._driver_state
                jumped = self._jumped() if self._joint_jumps[0] > jumps_before else ""
                estimate = self._estimate()
            now = time.monotonic()
            elapsed = (clock.now() - started).nanoseconds * 1e-9
            driver_seen = driver is not None and driver.count > driver_count
            observed = driver.msg if driver_seen else estimate
            at_end = elapsed >= plan.duration and np.abs(np.asarray(joints.positions) - final).max() <= FINAL_TOLERANCE
            if at_end and not arrived:
                arrived = True
                if ended is not None:
                    ended.set()
            if jumped:      # before a cancel: no stop, the palms are no longer on the trajectory's path
                return Outcome(_CODES.EXECUTION_FAILED, jumped, observed)
            if cancelled() and not arrived:
                held = self._stop(plan.trajectory, elapsed, joints.positions, config)
                return Outcome(_CODES.CANCELED, f"canceled after {elapsed:.2f} s; palms stopped at phi={held[0]:.4f}, "
                                                f"beta={held[1]:.4f}", observed)
            if self._stopping.is_set():
                self._stop(plan.trajectory, elapsed, joints.positions, config)
                return Outcome(_CODES.EXECUTION_FAILED, "the node is shutting down: palms stopped", observed)
            if now - joints.received > config.driver_timeout:
                return Outcome(_CODES.TIMEOUT, self._no_joint_states(
                    f"no usable joint states on {self.joint_states_topic} for {now - joints.received:.1f} s",
                    "the driver stopped answering"), observed)
            # Judged by when the joints were measured (sparse joint states may come seconds apart), and by the wall
            # clock too: a simulation running faster than real time passes driver_timeout of its time while the
            # trajectory is still on its way.
            measured = joints.measured - started.nanoseconds * 1e-9 if joints.stamped else elapsed
            moved = moved or np.abs(np.asarray(joints.positions) - first).max() > 0.5 * START_TOLERANCE
            if not moved and measured > leaves + config.driver_timeout and now - published > config.driver_timeout:
                return Outcome(_CODES.EXECUTION_FAILED, f"the joints have not left the trajectory's start "
                               f"{measured - leaves:.1f} s after it does: the driver did not play it (a driver "
                               f"rejects a trajectory outside its joint or speed limits: see /diagnostics)", observed)
            if elapsed > config.execution_timeout:
                return Outcome(_CODES.TIMEOUT, f"execution took longer than execution_timeout = "
                                               f"{config.execution_timeout:g} s; last observed: "
                                               f"{_describe_observed(observed)}", observed)
            current_step = max(int(np.searchsorted(step_starts, elapsed, side="right")) - 1, 0)
            # Every step gets its feedback, also steps a fast simulation passed between two polls.
            while feedback is not None and step_index < min(current_step, len(plan.steps) - 1):
                step_index += 1
                step = plan.steps[step_index]
                theta = mechanics.rest_pose(part, step.to_state, *step.configuration).theta
                feedback(step_index, len(plan.steps), state_to_msg(step.to_state, theta), observed)
            if not at_end:
                continue
            if driver_seen:
                if settled_count is None:
                    settled_count = driver.count
                if driver.count <= settled_count or not (driver.msg.at_rest or driver.msg.lost):
                    continue
            elif joints.moving:
                continue
            return self._judge(plan, observed)

    @staticmethod
    def _judge(plan: Plan, observed: ObjectState) -> Outcome:
        """Success when the observed rest state (and theta, if asked for) is the goal."""
        goal = plan.request.goal
        state = object_state_from_msg(observed)
        if state is None or not goal.matches(state.edge_normal_angle, state.palm):
            return Outcome(_CODES.EXECUTION_FAILED, f"the part did not reach goal {goal}: observed "
                                                    f"{_describe_observed(observed)}", observed)
        theta = plan.request.goal_theta
        if theta is not None and abs(angle_difference(observed.theta, theta)) > GOAL_THETA_TOLERANCE:
            return Outcome(_CODES.EXECUTION_FAILED, f"the part reached {goal} but at theta={observed.theta:.4f}, "
                                                    f"not the goal theta {theta:.4f}", observed)
        return Outcome(_CODES.OK, f"executed: reached {goal}, observed {_describe_observed(observed)}", observed)

    def _stop(self, trajectory: JointTrajectory, elapsed: float, measured: Sequence[float],
              config: PlannerNodeConfig) -> np.ndarray:
        """Stop the palms on the executed trajectory's path, ``elapsed`` s into it; return where they stop.

        One point at rest (:func:`~cone_manipulator.core.trajectory.stop_on_path`), which the driver (or a
        joint_trajectory_controller) reaches from its current position and velocity.
        """
        time_from_start, position = stop_on_path(trajectory, elapsed, measured, config.settings.max_acceleration)
        stop = JointTrajectory(times=np.array([time_from_start]), positions=position[None],
                               velocities=np.zeros((1, 2)), accelerations=np.zeros((1, 2)))
        self._trajectory_publisher.publish(trajectory_to_msg(stop, config.joint_names))
        return position

    def stop(self) -> None:
        """End every wait (before the executor shuts down)."""
        self._stopping.set()
        with self._inputs:
            self._inputs.notify_all()

    def destroy_node(self) -> None:
        """End the worker threads (after their requests), then destroy the node."""
        self._workers.shutdown(wait=True)
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the planner node until Ctrl-C or SIGTERM; return the exit status.

    A signal ends the spin loop (:mod:`cone_manipulator.ros.process`), then every wait ends, the
    requests being served get their answers, and only then the executor, node and context go.
    """
    def finish(node: ConePlannerNode, executor: Executor) -> int:
        node.stop()
        while node.serving() and rclpy.ok():     # the workers' answers are sent from the executor's thread
            executor.spin_once(timeout_sec=POLL_PERIOD)
        return 0

    return process.serve(argv, NODE_NAME, ConePlannerNode, finish)


if __name__ == "__main__":
    sys.exit(main())
