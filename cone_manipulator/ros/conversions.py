"""Conversions between ROS messages and the core's types, in one place.

Every function here either builds a message from core values or reads a
message into core values, validating it; a bad message raises
:class:`MessageError` (or the core's :class:`InvalidPartError`) with a text
that says what is wrong, which the nodes put in their answers.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Mapping, NamedTuple, Sequence

import numpy as np
from numpy.typing import NDArray
from builtin_interfaces.msg import Duration
from cone_manipulator_msgs.msg import ConeConfiguration, ObjectState, PartGeometry, RestState
from cone_manipulator_msgs.msg import DeviceLimits as DeviceLimitsMsg
from cone_manipulator_msgs.msg import PlanStep as PlanStepMsg
from cone_manipulator_msgs.msg import TransitionArc as TransitionArcMsg
from cone_manipulator_msgs.srv import Reorient
from geometry_msgs.msg import Point, Point32
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from trajectory_msgs.msg import JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from cone_manipulator.core.conventions import (EDGE_SELECT_TOLERANCE, JOINT_NAMES, Palm, StateId, flush_psis,
                                                palm_direction, rotation, wrap_angle)
from cone_manipulator.core.graph import DeviceLimits, Motion, TransitionGraph
from cone_manipulator.core.part import InvalidPartError, Part, make_part, resolve_part
from cone_manipulator.core.planner import MAX_MU, Objective, Plan, PlanRequest, PlanStep
from cone_manipulator.core.trajectory import JointTrajectory

if TYPE_CHECKING:  # the simulator (pymunk) is not needed to convert its observations
    from cone_manipulator.core.sim import RigObservation


class MessageError(ValueError):
    """A message field is missing, malformed or out of range."""


def require_finite(**values: float) -> None:
    """Raise :class:`MessageError` naming every field that is NaN or infinite."""
    bad = [name for name, value in values.items() if not math.isfinite(value)]
    if bad:
        raise MessageError(f"{', '.join(bad)} must be finite numbers (got NaN or infinity)")


# ---------------------------------------------------------------- parts and states

def part_from_msg(msg: PartGeometry, library: Mapping[str, Part]) -> Part:
    """The part a ``PartGeometry`` names (library ``name``) or outlines (``outline``, metres)."""
    outline = [(p.x, p.y) for p in msg.outline.points]
    cog = None
    if msg.has_center_of_gravity:
        cog = (msg.center_of_gravity.x, msg.center_of_gravity.y)
    if msg.name and outline:
        raise InvalidPartError("give either part.name or part.outline, not both")
    if not msg.name and not outline:
        raise InvalidPartError("part.name is empty and part.outline has no points: say which part")
    if msg.name:
        if cog is not None:
            raise InvalidPartError("part.center_of_gravity can only be given with an outline, not a library name")
        return resolve_part(name=msg.name, library=library)
    return make_part(outline, center_of_gravity=cog, name="outline")


def part_to_msg(part: Part, by_name: bool = True) -> PartGeometry:
    """A ``PartGeometry`` naming a library part, or carrying its outline and CG."""
    msg = PartGeometry()
    if by_name:
        msg.name = part.name
        return msg
    msg.outline.points = [Point32(x=float(x), y=float(y), z=0.0) for x, y in part.outline]
    msg.has_center_of_gravity = True
    msg.center_of_gravity.x, msg.center_of_gravity.y = map(float, part.center_of_gravity)
    return msg


def state_from_msg(msg: RestState, part: Part, what: str = "state") -> StateId:
    """The state a ``RestState`` names: by ``edge_index`` (>= 0) or by ``edge_normal_angle`` (index -1).

    By normal angle, the edge whose normal is within :data:`EDGE_SELECT_TOLERANCE` (the state's normal is then the
    edge's own).
    """
    if msg.palm not in (RestState.LEFT, RestState.RIGHT):
        raise MessageError(f"{what}.palm must be LEFT (0) or RIGHT (1), got {msg.palm}")
    palm = Palm(msg.palm)
    if msg.edge_index >= 0:
        if msg.edge_index >= part.vertex_count:
            raise MessageError(f"{what}.edge_index {msg.edge_index} does not exist: part {part.name!r} has "
                               f"{part.vertex_count} hull edges (0 to {part.vertex_count - 1})")
        edge = part.edges[msg.edge_index]
    elif msg.edge_index == RestState.EDGE_BY_NORMAL:
        require_finite(**{f"{what}.edge_normal_angle": msg.edge_normal_angle})
        try:
            edge = part.edges[part.edge_index(msg.edge_normal_angle, EDGE_SELECT_TOLERANCE)]
        except KeyError as exc:
            raise MessageError(f"{what}: {exc.args[0]}") from None
    else:
        raise MessageError(f"{what}.edge_index must be >= 0, or -1 to select the edge by its normal angle")
    return StateId(edge.index, edge.normal_angle, palm)


def state_to_msg(state: StateId | None, theta: float = 0.0) -> RestState:
    """A ``RestState`` with both the edge index and normal angle filled in."""
    msg = RestState()
    if state is not None:
        msg.edge_index = int(state.edge_index)
        msg.edge_normal_angle = float(state.edge_normal_angle)
        msg.palm = int(state.palm)
        msg.theta = float(theta)
    return msg


def object_state_msg(source: int, stamp, frame_id: str, x: float, y: float, theta: float,
                     contacts: tuple[bool, bool], at_rest: bool, state: StateId | None, lost: bool) -> ObjectState:
    """An ``ObjectState`` from the core's view of the part (model, simulation or sensor)."""
    msg = ObjectState()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.source = int(source)
    msg.x, msg.y, msg.theta = float(x), float(y), float(theta)
    msg.left_palm_contact, msg.right_palm_contact = bool(contacts[0]), bool(contacts[1])
    msg.at_rest = bool(at_rest)
    msg.has_rest_state = state is not None
    msg.rest_state = state_to_msg(state, theta)
    msg.lost = bool(lost)
    return msg


def observation_to_object_state(observation: RigObservation, stamp, frame_id: str = "world") -> ObjectState:
    """The ``ObjectState`` (source SIMULATION) of a simulated rig's observation."""
    contacts = (bool(observation.touching(Palm.LEFT)), bool(observation.touching(Palm.RIGHT)))
    return object_state_msg(ObjectState.SOURCE_SIMULATION, stamp, frame_id, observation.x, observation.y,
                            observation.theta, contacts, observation.at_rest and not observation.dropped,
                            observation.state, observation.dropped)


# ---------------------------------------------------------------- trajectories

def _duration(nanoseconds: int) -> Duration:
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def duration_to_seconds(duration: Duration) -> float:
    """``builtin_interfaces/Duration`` as float seconds."""
    return duration.sec + duration.nanosec * 1e-9


def trajectory_knots(trajectory: JointTrajectory) -> NDArray[np.bool_]:
    """Which points of ``trajectory`` are its profile's knots: the ends, and where the acceleration changes.

    Between two knots the acceleration is constant (the core's representation), so the
    knots alone give the profile exactly; the points in between are samples of it.
    """
    accelerations = trajectory.accelerations
    knots = np.ones(len(accelerations), dtype=bool)
    knots[1:-1] = np.any(accelerations[1:-1] != accelerations[:-2], axis=1)
    return knots


def trajectory_to_msg(trajectory: JointTrajectory, joint_names: Sequence[str] = JOINT_NAMES,
                      frame_id: str = "") -> JointTrajectoryMsg:
    """A ``trajectory_msgs/JointTrajectory``: positions and velocities at the profile's knots.

    Only the knots (:func:`trajectory_knots`) are sent, and no accelerations: between
    two knots the acceleration is constant, so positions are quadratic in time and a
    cubic spline through positions and velocities (what a joint_trajectory_controller,
    and this package's driver, interpolate when points have no accelerations) is the
    profile itself. With accelerations a joint_trajectory_controller switches to
    quintic splines, which at the acceleration jumps of a trapezoidal profile bend the
    motion away from it (by up to 0.14 rad over a two-second cruise). The message is
    some 20 times smaller than the sampled trajectory; :func:`joint_trajectory_from_msg`
    recovers the accelerations. Times are whole nanoseconds, the knots' rounded; a moving
    knot's positions are the profile's at its rounded time (its own, half a nanosecond
    off, made the speed between the points of a cruise lasting nanoseconds far above the
    limit, and of one lasting up to a millisecond just above it), its velocities its own
    (the cruise speed, zero at rest). Of knots less than a nanosecond apart (a
    zero-length phase) only the last is kept, so the times increase strictly, as a
    joint_trajectory_controller requires.
    """
    msg = JointTrajectoryMsg()
    msg.header.frame_id = frame_id
    msg.joint_names = list(joint_names)
    knots = trajectory_knots(trajectory)
    nanoseconds = np.round(trajectory.times[knots] * 1e9).astype(np.int64)
    keep = np.append(nanoseconds[:-1] < nanoseconds[1:], True)
    nanoseconds = nanoseconds[keep]
    positions, velocities = trajectory.positions[knots][keep], trajectory.velocities[knots][keep]
    moving = np.any(velocities != 0.0, axis=1)
    positions[moving] = trajectory.sample(nanoseconds[moving] * 1e-9)[0]
    msg.points = [JointTrajectoryPoint(positions=p, velocities=v, time_from_start=_duration(int(t)))
                  for t, p, v in zip(nanoseconds.tolist(), positions.tolist(), velocities.tolist())]
    return msg


#: The last point's velocities must be zero to this, rad/s: a joint_trajectory_controller (ros2_controllers since
#: Jazzy, ``allow_nonzero_velocity_at_trajectory_end: false`` by default) rejects a trajectory that ends moving,
#: with a tolerance of float epsilon.
END_VELOCITY_TOLERANCE = float(np.finfo(np.float32).eps)


class TrajectoryArrays(NamedTuple):
    """A validated trajectory message as arrays, in the receiver's joint order."""

    times: NDArray[np.float64]                  # (T,) time_from_start, s
    positions: NDArray[np.float64]              # (T, J) rad
    velocities: NDArray[np.float64] | None      # (T, J) rad/s, None unless every point has them


def trajectory_from_msg(msg: JointTrajectoryMsg, joint_names: Sequence[str] = JOINT_NAMES,
                        position_bounds: Sequence[tuple[float, float]] | None = None,
                        max_velocity: Sequence[float] | None = None) -> TrajectoryArrays:
    """Validate a trajectory message and return its times, positions and velocities in ``joint_names`` order.

    Rejects what a joint_trajectory_controller rejects: no points, unknown,
    repeated or missing joints, vectors of the wrong size, non-finite values,
    negative times, times not strictly increasing, a last point with non-zero velocities (see
    :data:`END_VELOCITY_TOLERANCE`), positions outside ``position_bounds`` and
    velocities above ``max_velocity`` (given or implied by consecutive points).
    """
    if not msg.points:
        raise MessageError("trajectory has no points")
    names = list(msg.joint_names)
    if len(set(names)) != len(names):
        raise MessageError(f"trajectory joint_names has repeated names: {names}")
    unknown = [n for n in names if n not in joint_names]
    missing = [n for n in joint_names if n not in names]
    if unknown or missing:
        raise MessageError(f"trajectory joint_names must be exactly {list(joint_names)} (any order); "
                           f"unknown: {unknown}, missing: {missing}")
    order = [names.index(n) for n in joint_names]
    times, positions, velocities = [], [], []
    for k, point in enumerate(msg.points):
        for field_name in ("positions", "velocities", "accelerations"):
            values = getattr(point, field_name)
            if field_name != "positions" and len(values) == 0:
                continue
            if len(values) != len(names):
                raise MessageError(f"point {k}: {field_name} has {len(values)} values for {len(names)} joints")
            if not all(math.isfinite(v) for v in values):
                raise MessageError(f"point {k}: {field_name} has a NaN or infinite value")
        t = duration_to_seconds(point.time_from_start)
        if t < 0.0:
            raise MessageError(f"point {k}: time_from_start {t:.6f} s is negative")
        if times and t <= times[-1]:
            raise MessageError(f"point {k}: time_from_start {t:.6f} s is not after the previous point's "
                               f"{times[-1]:.6f} s (times must increase strictly)")
        times.append(t)
        positions.append([point.positions[i] for i in order])
        velocities.append([point.velocities[i] for i in order] if len(point.velocities) else None)
    last = msg.points[-1].velocities
    moving = [joint_names[j] for j, i in enumerate(order) if len(last) and abs(last[i]) > END_VELOCITY_TOLERANCE]
    if moving:
        raise MessageError(f"point {len(msg.points) - 1} (the last): {', '.join(moving)} velocity is not zero "
                           f"(a trajectory ends at rest, as a joint_trajectory_controller requires)")
    positions_array = np.array(positions, dtype=float)
    if position_bounds is not None:
        for j, (low, high) in enumerate(position_bounds):
            bad = np.flatnonzero((positions_array[:, j] < low) | (positions_array[:, j] > high))
            if bad.size:
                raise MessageError(f"point {bad[0]}: {joint_names[j]} = {positions_array[bad[0], j]:.6f} rad is "
                                   f"outside the joint limits [{low:.6f}, {high:.6f}]")
    if max_velocity is not None:
        _check_speeds(msg, order, times, positions_array, joint_names, max_velocity)
    given = None if any(v is None for v in velocities) else np.array(velocities, dtype=float)
    return TrajectoryArrays(np.array(times), positions_array, given)


def _check_speeds(msg: JointTrajectoryMsg, order: list[int], times: list[float], positions: np.ndarray,
                  joint_names: Sequence[str], max_velocity: Sequence[float]) -> None:
    """Stated point velocities and the mean speed between points must respect the limits."""
    tol = 1e-6
    for k, point in enumerate(msg.points):
        if len(point.velocities):
            for j, i in enumerate(order):
                if abs(point.velocities[i]) > max_velocity[j] * (1 + tol):
                    raise MessageError(f"point {k}: {joint_names[j]} velocity {point.velocities[i]:.6f} rad/s "
                                       f"exceeds the limit {max_velocity[j]:.6f} rad/s")
    if len(times) > 1:
        mean_speed = np.abs(np.diff(positions, axis=0)) / np.diff(times)[:, None]
        for j in range(len(joint_names)):
            k = int(np.argmax(mean_speed[:, j]))
            if mean_speed[k, j] > max_velocity[j] * (1 + tol):
                raise MessageError(f"points {k}-{k + 1}: {joint_names[j]} moves at {mean_speed[k, j]:.6f} rad/s "
                                   f"on average, above the limit {max_velocity[j]:.6f} rad/s")


# ---------------------------------------------------------------- visualisation

#: Marker ids of :func:`rig_markers` (namespace ``cone``).
MARKER_LEFT_PALM, MARKER_RIGHT_PALM, MARKER_PART = 0, 1, 2


def _line_strip(marker_id: int, points: np.ndarray, width: float, rgb: tuple[float, float, float],
                stamp, frame_id: str) -> Marker:
    marker = Marker()
    marker.header.stamp = stamp
    marker.header.frame_id = frame_id
    marker.ns = "cone"
    marker.id = marker_id
    marker.type = Marker.LINE_STRIP
    marker.action = Marker.ADD
    marker.pose.orientation.w = 1.0
    marker.scale.x = float(width)
    marker.color.r, marker.color.g, marker.color.b = map(float, rgb)
    marker.color.a = 1.0
    marker.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in points]
    return marker


def rig_markers(stamp, frame_id: str, phi: float, beta: float, palm_length: float,
                part: Part | None = None, pose: tuple[float, float, float] | None = None) -> MarkerArray:
    """RViz markers of the cone: each palm as a LINE_STRIP from the hinge, and the part's outline.

    ``pose`` = (x, y, theta) of the part's CG in the world frame; without
    ``part`` and ``pose`` only the palms are drawn.
    """
    markers = MarkerArray()
    width = 0.01 * palm_length
    for marker_id, palm, rgb in ((MARKER_LEFT_PALM, Palm.LEFT, (0.2, 0.4, 1.0)),
                                 (MARKER_RIGHT_PALM, Palm.RIGHT, (1.0, 0.4, 0.2))):
        end = rotation(beta) @ palm_direction(phi, palm) * palm_length
        markers.markers.append(_line_strip(marker_id, np.array([[0.0, 0.0], end]), width, rgb, stamp, frame_id))
    if part is not None and pose is not None:
        x, y, theta = pose
        outline = (part.outline - part.center_of_gravity) @ rotation(theta).T + np.array([x, y])
        closed = np.concatenate([outline, outline[:1]])
        markers.markers.append(_line_strip(MARKER_PART, closed, 0.5 * width, (0.1, 0.8, 0.2), stamp, frame_id))
    return markers


# ---------------------------------------------------------------- planner requests and answers

_CODES = Reorient.Response

#: Error code (``srv/Reorient``) of a bad value in a top-level request field; other fields: INVALID_REQUEST.
_FIELD_CODES = {"part": _CODES.INVALID_PART, "start": _CODES.INVALID_START,
                "start_flat_position": _CODES.INVALID_START, "start_configuration": _CODES.INVALID_START,
                "goal": _CODES.INVALID_GOAL, "goal_configuration": _CODES.INVALID_GOAL}


class RequestError(MessageError):
    """A request that cannot be served, with its ``srv/Reorient`` error code (``code``)."""

    def __init__(self, code: int, message: str) -> None:
        """Keep the code next to the message."""
        super().__init__(message)
        self.code = int(code)


def nonfinite_fields(msg, prefix: str = "") -> list[str]:
    """Dotted names of every NaN or infinite float in a message, nested messages and arrays included."""
    found: list[str] = []

    def visit(value, path: str) -> None:
        if isinstance(value, float):
            if not math.isfinite(value):
                found.append(path)
        elif hasattr(value, "get_fields_and_field_types"):
            for name in _field_names(type(value)):
                visit(getattr(value, name), f"{path}.{name}" if path else name)
        elif not isinstance(value, (str, bytes)) and hasattr(value, "__len__"):
            for i, item in enumerate(value):
                visit(item, f"{path}[{i}]")

    visit(msg, prefix)
    return found


@functools.cache
def _field_names(message_type: type) -> tuple[str, ...]:
    """The field names of a message type, once per type (``get_fields_and_field_types`` copies a dict per call)."""
    return tuple(message_type.get_fields_and_field_types())


def configuration_from_msg(msg: ConeConfiguration) -> tuple[float, float] | None:
    """(phi, beta) of a ``ConeConfiguration``; None for the unset message (0, 0): phi = 0 is no cone."""
    return None if msg.phi == 0.0 and msg.beta == 0.0 else (float(msg.phi), float(msg.beta))


def plan_request_from_msg(msg, part: Part, default_objective: Objective, default_mu_max: float,
                          palm_length: float = math.inf) -> PlanRequest:
    """The core request of a ``Reorient`` request or ``ReorientPart`` goal (same fields).

    A NaN or infinity anywhere is refused with the code of its field. ``start_configuration``
    (0, 0) means not given; ``objective`` 0 means ``default_objective``; ``mu_max`` 0 means
    ``default_mu_max``. ``start_flat_position`` is checked (finite; with ``start_flat``, on
    the palm: at most ``palm_length``) but not used (the plan holds wherever the part lies
    on the flat palm).

    Raises:
        RequestError: a bad field, with the error code of its kind.
    """
    bad = nonfinite_fields(msg)
    if bad:
        code = _FIELD_CODES.get(bad[0].split(".")[0].split("[")[0], _CODES.INVALID_REQUEST)
        raise RequestError(code, f"{', '.join(bad)} must be finite numbers (got NaN or infinity)")
    if msg.start_flat and msg.start_flat_position > palm_length:
        raise RequestError(_CODES.INVALID_START, f"start_flat_position {msg.start_flat_position:g} m is off the palm "
                                                 f"(palm length {palm_length:g} m; < 0: unknown)")
    states = {}
    for what, code in (("start", _CODES.INVALID_START), ("goal", _CODES.INVALID_GOAL)):
        try:
            states[what] = state_from_msg(getattr(msg, what), part, what)
        except MessageError as exc:
            raise RequestError(code, str(exc)) from None
    if msg.objective == Reorient.Request.OBJECTIVE_DEFAULT:
        objective = default_objective
    elif msg.objective in {o.value for o in Objective}:
        objective = Objective(msg.objective)
    else:
        raise RequestError(_CODES.INVALID_REQUEST, f"objective must be 0 (default), "
                           f"{', '.join(f'{o.value} ({o.name.lower()})' for o in Objective)}; got {msg.objective}")
    if not 0.0 <= msg.mu_max <= MAX_MU:
        raise RequestError(_CODES.INVALID_REQUEST, f"mu_max must be in [0, {MAX_MU:g}] (0: the node's default), "
                                                   f"got {msg.mu_max}")
    return PlanRequest(start=states["start"], goal=states["goal"],
                       start_configuration=configuration_from_msg(msg.start_configuration),
                       flat_start=bool(msg.start_flat),
                       goal_theta=float(msg.goal.theta) if msg.has_goal_theta else None,
                       goal_configuration=((float(msg.goal_configuration.phi), float(msg.goal_configuration.beta))
                                           if msg.has_goal_configuration else None),
                       objective=objective, mu_max=float(msg.mu_max) if msg.mu_max > 0.0 else float(default_mu_max))


def plan_request_to_msg(request: PlanRequest, part: PartGeometry, msg=None, execute: bool = False):
    """Fill a ``Reorient`` request (default) or a ``ReorientPart`` goal ``msg`` from a core request; return it.

    An unset ``start_configuration`` is sent as (0, 0); the flat start position as unknown (-1).
    """
    msg = Reorient.Request() if msg is None else msg
    msg.part = part
    msg.start = state_to_msg(request.start)
    msg.start_flat = bool(request.flat_start)
    msg.start_flat_position = -1.0
    if request.start_configuration is not None:
        msg.start_configuration = ConeConfiguration(phi=float(request.start_configuration[0]),
                                                    beta=float(request.start_configuration[1]))
    msg.goal = state_to_msg(request.goal, 0.0 if request.goal_theta is None else request.goal_theta)
    msg.has_goal_theta = request.goal_theta is not None
    msg.has_goal_configuration = request.goal_configuration is not None
    if request.goal_configuration is not None:
        msg.goal_configuration = ConeConfiguration(phi=float(request.goal_configuration[0]),
                                                   beta=float(request.goal_configuration[1]))
    if hasattr(msg, "execute"):
        msg.execute = bool(execute)
    msg.mu_max = float(request.mu_max)
    msg.objective = int(request.objective)
    return msg


def joint_trajectory_from_msg(msg: JointTrajectoryMsg, joint_names: Sequence[str] = JOINT_NAMES
                              ) -> JointTrajectory:
    """The core trajectory of a trajectory message of knots (:func:`trajectory_to_msg`), validated.

    The points need positions and velocities; the acceleration from each point to the next
    is the constant one that joins their velocities (zero at the last point).
    """
    times, positions, velocities = trajectory_from_msg(msg, joint_names)
    if velocities is None:
        raise MessageError("trajectory points need velocities (a planner's trajectory has them)")
    accelerations = np.zeros_like(velocities)
    if len(times) > 1:
        accelerations[:-1] = np.diff(velocities, axis=0) / np.diff(times)[:, None]
    return JointTrajectory(times=times, positions=positions, velocities=velocities, accelerations=accelerations)


def plan_from_response(response, request: PlanRequest, part: Part) -> Plan:
    """The core :class:`Plan` of a ``Reorient`` response (or ``ReorientPart`` result) to ``request``.

    Its waypoints are the trajectory's points (consecutive repeats dropped); the warnings are
    left in the response's message. Raises :class:`MessageError` when the response has no plan.
    """
    if not response.steps or not response.trajectory.points:
        raise MessageError("the response holds no plan")
    trajectory = joint_trajectory_from_msg(response.trajectory)
    starts = [float(m.start_time) for m in response.steps] + [float(trajectory.duration)]
    steps = tuple(PlanStep(state_from_msg(m.from_state, part, "from_state"),
                           state_from_msg(m.to_state, part, "to_state"), Motion(m.motion),
                           (float(m.configuration.phi), float(m.configuration.beta)),
                           float(m.energy_margin), starts[k], starts[k + 1])
                  for k, m in enumerate(response.steps))
    positions = trajectory.positions
    moved = np.concatenate([[True], np.any(np.diff(positions, axis=0) != 0.0, axis=1)])
    final = response.predicted_final_state
    return Plan(request, steps, positions[moved].copy(), trajectory,
                state_from_msg(final, part, "predicted_final_state"), float(final.theta), (),
                float(response.planning_time))


def plan_steps_to_msgs(plan: Plan) -> list[PlanStepMsg]:
    """``PlanStep`` messages of a plan; each state's theta is its flush orientation where the step starts / ends.

    The thetas of all steps are computed at once (:func:`flush_psis`; a response is built per request).
    """
    steps = plan.steps
    states = [s.from_state for s in steps] + [s.to_state for s in steps]
    where = np.array([tuple(plan.waypoints[0])] + [s.configuration for s in steps[:-1]]
                     + [s.configuration for s in steps], dtype=float).reshape(-1, 2)
    thetas = np.asarray(wrap_angle(where[:, 1] + flush_psis([s.edge_normal_angle for s in states],
                                                            [s.palm is Palm.LEFT for s in states], where[:, 0])))
    return [PlanStepMsg(from_state=state_to_msg(step.from_state, float(thetas[k])),
                        to_state=state_to_msg(step.to_state, float(thetas[len(steps) + k])), motion=int(step.motion),
                        configuration=ConeConfiguration(phi=float(step.configuration[0]),
                                                        beta=float(step.configuration[1])),
                        energy_margin=float(step.energy_margin), start_time=float(step.start_time))
            for k, step in enumerate(steps)]


def fill_plan_response(response, plan: Plan, joint_names: Sequence[str] = JOINT_NAMES):
    """Fill the plan fields of a ``Reorient`` response or ``ReorientPart`` result (same fields); return it."""
    response.steps = plan_steps_to_msgs(plan)
    response.trajectory = trajectory_to_msg(plan.trajectory, joint_names)
    response.duration = float(plan.duration)
    response.predicted_final_state = state_to_msg(plan.final_state, plan.final_theta)
    response.planning_time = float(plan.planning_time)
    return response


def limits_from_msg(msg: DeviceLimitsMsg, defaults: DeviceLimits) -> DeviceLimits:
    """The core limits of a ``DeviceLimits`` message (``defaults`` when ``use_defaults``)."""
    if msg.use_defaults:
        return defaults
    values = {name: float(getattr(msg, name)) for name in ("phi_min", "phi_max", "beta_min", "beta_max",
                                                           "palm_length")}
    require_finite(**{f"limits.{name}": value for name, value in values.items()})
    try:
        return DeviceLimits(**values, forbid_hinge_crossing=bool(msg.forbid_hinge_crossing))
    except ValueError as exc:
        unset = not any(values.values())     # a DeviceLimits left as constructed: use_defaults is false
        hint = " (limits left unset: set limits.use_defaults for the configured ones)" if unset else ""
        raise MessageError(f"{exc}{hint}") from None


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def transition_graph_to_msgs(graph: TransitionGraph) -> tuple[list[RestState], list[TransitionArcMsg]]:
    """The graph's states (theta 0) and its arcs, the arcs removed by device limits included (flagged)."""
    index = {state: i for i, state in enumerate(graph.states)}
    arcs = [TransitionArcMsg(from_node=index[arc.source], to_node=index[arc.target], motion=int(arc.motion),
                             other_joint_min=float(arc.interval[0]), other_joint_max=float(arc.interval[1]),
                             boundary_value=float(arc.boundary_value), energy_margin_min=_or_nan(arc.margin_min),
                             energy_margin_max=_or_nan(arc.margin_max), removed=arc.removed,
                             removed_reason=arc.removed_reason)
            for arc in graph.arcs + graph.removed]
    return [state_to_msg(state) for state in graph.states], arcs


def object_state_from_msg(msg: ObjectState) -> StateId | None:
    """The rest state an ``ObjectState`` reports (None when it has none or the part is lost)."""
    if not msg.has_rest_state or msg.lost:
        return None
    if msg.rest_state.palm not in (RestState.LEFT, RestState.RIGHT):
        raise MessageError(f"object state rest_state.palm must be LEFT (0) or RIGHT (1), got {msg.rest_state.palm}")
    return StateId(int(msg.rest_state.edge_index), float(msg.rest_state.edge_normal_angle), Palm(msg.rest_state.palm))
