"""The ROS 2 driver node of the cone manipulator (``cone_driver``): a simulated rig or a ros2_control controller.

Thin: it validates, converts (:mod:`cone_manipulator.ros.conversions`) and
calls the core (:class:`cone_manipulator.core.sim.ConeRig`).

Interface (names relative to the node's namespace, node name ``cone_driver``):

- subscribes ``~/joint_trajectory`` (``trajectory_msgs/JointTrajectory``):
  checked as a joint_trajectory_controller checks it (joint names in any
  order, no points, sizes, non-finite values, times, joint limits, speed
  limits, a last point that still moves (Jazzy's controller refuses it), the
  spline it plays between the points, and the mean speed from the current
  position to the first point: the spline of that join may peak above it, up
  to 1.5 times from rest to rest, for a cancel's stop, one point placed where
  the planner estimates the moving palms will come to rest, must not be
  refused); a bad
  one is logged, counted in ``/diagnostics`` and ignored (a running trajectory
  goes on). A good one replaces the running one: its ``time_from_start`` counts
  from the control period in which it is received, it starts from the current
  joint positions and, if its points have velocities, the running one's
  velocities (as a joint_trajectory_controller starts from its current state;
  at rest when none runs), and the last point is held. ``header.stamp`` is ignored.
- publishes ``joint_states`` (``sensor_msgs/JointState``; hinge and tilt
  position and velocity; ros2_control: all the broadcaster's joints),
  ``~/object_state`` (``cone_manipulator_msgs/ObjectState``, sim only: the
  rig's true state, source SIMULATION), ``~/markers``
  (``visualization_msgs/MarkerArray``: the palms and the part, frame ``world``),
  ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, status
  ``<namespace/>cone_driver: driver``; WARN after a rejected trajectory, a
  dropped part, or, sim in real time, a physics loop running under half its
  control rate) and, with the sim backend and ``use_sim_time``, ``/clock`` (``rosgraph_msgs/Clock``).
- serves ``~/reset`` (``cone_manipulator_msgs/ResetSimulation``, sim only).
- parameters: :data:`PARAMETERS` (see also the ``cone_driver`` section of
  ``config/cone_manipulator.yaml``); the joint limits, ``max_velocity`` and
  ``real_time_factor`` (sim with ``use_sim_time`` only: elsewhere a change is
  refused, as it would do nothing) may change at run time, the others are read-only.

Stepping (sim backend): one dedicated thread owns the rig and runs control
periods of ``k = round(physics_rate / control_rate)`` physics steps, and
publishes every n-th period, the nearest to ``publish_rate`` and ``marker_rate``
(rates that come out otherwise are warned at start; ``/diagnostics`` has them). At the
start of each period it applies what the ROS callbacks queued (new
trajectories, resets), then streams one setpoint: the trajectory's position
at the period's end, reached by a straight joint move over the period
(``ConeRig.follow``), steps the rig ``k`` times, and publishes what is due.
Without ``use_sim_time`` the periods are paced to wall time (``time.monotonic``);
with it the node is the single ``/clock`` source, publishes the sim time after
every period and is paced to ``real_time_factor`` times wall time, or runs as
fast as it can with 0. The loop never waits on a ROS timer (a sim-time timer
would need the very ``/clock`` the loop produces); the ROS callbacks run in
the executor's thread and talk to the loop only through a queue and
immutable snapshots, so no lock is held across a physics step.

ros2_control backend: an accepted trajectory is forwarded unchanged to
``<controller_name>/joint_trajectory`` (a joint_trajectory_controller; refused
while nothing subscribes to that topic, where it would be lost), and the
joint states of ``controller_joint_states_topic`` are relayed to
``joint_states``: every joint of the robot (robot_state_publisher needs them all),
hinge and tilt first in ``joint_names`` order, then the others in the
broadcaster's order, with velocities and efforts when given for every joint, the
header kept; a message without hinge or tilt is ignored. A NaN position is
relayed as it is but makes the current position unknown, as stale joint
states do (``/diagnostics`` WARN, no markers; a trajectory is then forwarded
without the check from the current position, which the controller starts it
from). That topic is a parameter, by default ``joint_state_broadcaster/joint_states`` (the
broadcaster's topic with ``use_local_topics: true``): the driver owns
``joint_states``, so relaying from ``joint_states`` itself would loop and is
refused.
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from visualization_msgs.msg import MarkerArray

from cone_manipulator_msgs.msg import ObjectState
from cone_manipulator_msgs.srv import ResetSimulation

from cone_manipulator.core import mechanics
from cone_manipulator.core.conventions import JOINT_NAMES, Palm, StateId, flat_palm_beta
from cone_manipulator.core.graph import DeviceLimits
from cone_manipulator.core.part import InvalidPartError, Part, load_parts_library
from cone_manipulator.core.planner import MAX_MU, SPEED_LIMIT_RANGE
from cone_manipulator.core.sim import DEFAULT_DT, ConeRig
from cone_manipulator.ros import process
from cone_manipulator.ros.parameters import MIN_LENGTH, PHI_RANGE, ParameterSpec, resolve_topic
from cone_manipulator.ros.conversions import (MessageError, observation_to_object_state, part_from_msg,
                                              require_finite, rig_markers, state_from_msg, trajectory_from_msg,
                                              TrajectoryArrays)

#: The node's default name.
NODE_NAME = "cone_driver"
#: Values of the ``backend`` parameter.
BACKEND_SIM, BACKEND_ROS2_CONTROL = "sim", "ros2_control"
#: Values of the ``initial_placement`` parameter.
PLACEMENT_STATE, PLACEMENT_FLAT = "state", "flat"
#: Frame of the object state and the markers.
WORLD_FRAME = "world"
#: Period of ``/diagnostics``, s (node clock: sim time with use_sim_time).
DIAGNOSTICS_PERIOD = 1.0
#: A trajectory whose first point is at time 0 may start this far from the current joint positions, rad.
START_TOLERANCE = 1e-2
#: Pacing: when the loop lags wall time by more than this it starts pacing afresh (counted as an overrun), s.
MAX_LAG = 0.25
#: How long ``~/reset`` waits for the physics loop to apply a reset, s (wall time).
RESET_TIMEOUT = 5.0
#: Sim in real time: the diagnostics WARN when fewer than half the control periods ran over this long or more, s.
STALL_WINDOW = 0.5
#: ros2_control: joint states older than this (wall time) make the diagnostics WARN, s.
JOINT_STATES_TIMEOUT = 1.0


#: The joint limits and palm length by default: the planner's (``cone_planner`` without a params file plans within
#: them, and the driver must accept its plans).
_DEFAULT_LIMITS = DeviceLimits()

#: The driver's parameters, in declaration order (a validator may look at those declared before it).
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("backend", BACKEND_SIM, "'sim' (the pymunk rig) or 'ros2_control' (a joint_trajectory_controller)",
                  read_only=True),
    ParameterSpec("joint_names", list(JOINT_NAMES), "names of the hinge (phi) and tilt (beta) joints, in that order",
                  read_only=True),
    ParameterSpec("control_rate", 100.0, "setpoint streaming rate, Hz (sim: at most the physics rate, 600 Hz; the "
                  "nearest whole number of physics steps a period, warned at start when that differs)",
                  minimum=1.0, maximum=1000.0, read_only=True),
    ParameterSpec("publish_rate", 50.0, "rate of joint_states and ~/object_state (sim), Hz; at most control_rate "
                  "(sim: every n-th control period, the nearest; warned at start when that differs)",
                  minimum=0.1, maximum=1000.0, read_only=True),
    ParameterSpec("marker_rate", 10.0, "rate of ~/markers, Hz; 0: no markers (sim: rounded as publish_rate)",
                  minimum=0.0, maximum=1000.0, read_only=True),
    ParameterSpec("parts_library", "", "parts library YAML file; empty: the package's config/parts.yaml",
                  read_only=True),
    ParameterSpec("part", "example", "sim: library name of the part at start-up (~/reset changes it)", read_only=True),
    ParameterSpec("friction", 0.19, "sim: Coulomb friction part/palms at start-up (~/reset changes it)",
                  minimum=0.0, maximum=MAX_MU, read_only=True),
    ParameterSpec("palm_length", _DEFAULT_LIMITS.palm_length, "length of each palm from the hinge, m",
                  minimum=1e-3, maximum=10.0, read_only=True),
    ParameterSpec("real_time_factor", 1.0, "sim with use_sim_time: sim time per wall time; 0: as fast as possible",
                  minimum=0.0, maximum=1000.0),
    ParameterSpec("controller_name", "joint_trajectory_controller",
                  "ros2_control: trajectories go to <controller_name>/joint_trajectory", read_only=True),
    ParameterSpec("controller_joint_states_topic", "joint_state_broadcaster/joint_states",
                  "ros2_control: joint states relayed to joint_states (must be another topic)", read_only=True),
    ParameterSpec("phi_min", _DEFAULT_LIMITS.phi_min, "lower limit of the hinge opening phi, rad", *PHI_RANGE),
    ParameterSpec("phi_max", _DEFAULT_LIMITS.phi_max, "upper limit of the hinge opening phi, rad", *PHI_RANGE),
    ParameterSpec("beta_min", _DEFAULT_LIMITS.beta_min, "lower limit of the tilt beta, rad",
                  minimum=-math.pi, maximum=math.pi),
    ParameterSpec("beta_max", _DEFAULT_LIMITS.beta_max, "upper limit of the tilt beta, rad",
                  minimum=-math.pi, maximum=math.pi),
    ParameterSpec("max_velocity", [0.5, 0.5], "speed limits [hinge, tilt], rad/s", *SPEED_LIMIT_RANGE),
    ParameterSpec("initial_placement", PLACEMENT_STATE,
                  "sim: 'state' (the part in a rest state) or 'flat' (lying on a horizontal palm)", read_only=True),
    ParameterSpec("initial_palm", "left", "sim: palm of the initial state, or the flat palm: 'left' or 'right'",
                  read_only=True),
    ParameterSpec("initial_edge_index", 0, "sim: hull edge of the initial state, or lying on the flat palm",
                  minimum=0, maximum=10_000, read_only=True),
    ParameterSpec("initial_phi", 0.5 * math.pi, "sim: initial hinge opening, rad (within phi_min, phi_max)",
                  *PHI_RANGE, read_only=True),
    ParameterSpec("initial_beta", 0.0, "sim: initial tilt, rad (placement 'flat': ignored)",
                  minimum=-math.pi, maximum=math.pi, read_only=True),
    ParameterSpec("initial_flat_position", 0.1, "sim, placement 'flat': palm coordinate of the CG, m",
                  minimum=MIN_LENGTH, maximum=10.0, read_only=True),
)


# ---------------------------------------------------------------- parameter validation

def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_choice(choices: Sequence[str]) -> Callable[[Any, Mapping[str, Any]], str | None]:
    def check(value: Any, values: Mapping[str, Any]) -> str | None:
        return None if value in choices else f"must be one of {list(choices)}, got {value!r}"
    return check


def _check_joint_names(value: Any, values: Mapping[str, Any]) -> str | None:
    names = list(value)
    if len(names) != 2 or len(set(names)) != 2 or not all(isinstance(n, str) and n for n in names):
        return f"must be two different non-empty names [hinge, tilt], got {names}"
    return None


def _check_control_rate(value: Any, values: Mapping[str, Any]) -> str | None:
    if not (_is_number(value) and value > 0):
        return f"must be a positive number of Hz, got {value!r}"
    if values.get("backend") == BACKEND_SIM and value > 1.0 / DEFAULT_DT * (1 + 1e-9):
        return f"must be at most the physics rate {1.0 / DEFAULT_DT:g} Hz with the sim backend, got {value}"
    return None


def _check_rate_up_to_control(allow_zero: bool) -> Callable[[Any, Mapping[str, Any]], str | None]:
    def check(value: Any, values: Mapping[str, Any]) -> str | None:
        if not (_is_number(value) and (value > 0 or allow_zero and value == 0)):
            return f"must be a {'non-negative' if allow_zero else 'positive'} number of Hz, got {value!r}"
        if value > values.get("control_rate", math.inf):
            return f"must be at most control_rate ({values['control_rate']} Hz), got {value}"
        return None
    return check


def _check_positive(value: Any, values: Mapping[str, Any]) -> str | None:
    return None if _is_number(value) and value > 0 else f"must be a finite positive number, got {value!r}"


def _check_non_negative(value: Any, values: Mapping[str, Any]) -> str | None:
    return None if _is_number(value) and value >= 0 else f"must be a finite number >= 0, got {value!r}"


def _check_finite(value: Any, values: Mapping[str, Any]) -> str | None:
    return None if _is_number(value) else f"must be a finite number, got {value!r}"


def _check_parts_library(value: Any, values: Mapping[str, Any]) -> str | None:
    try:
        load_parts_library(value or None)
    except (OSError, InvalidPartError, ValueError) as exc:
        return f"cannot read the parts library {value or '(default)'!r}: {exc}"
    return None


def _check_part(value: Any, values: Mapping[str, Any]) -> str | None:
    if values.get("backend") != BACKEND_SIM:
        return None
    library = load_parts_library(values.get("parts_library") or None)
    return None if value in library else f"is not in the parts library; known parts: {sorted(library)}"


def _check_name(value: Any, values: Mapping[str, Any]) -> str | None:
    if not isinstance(value, str) or not value or any(c.isspace() for c in value):
        return f"must be a non-empty ROS name without spaces, got {value!r}"
    return None


def _check_interval(low: str, high: str, lowest: float, highest: float
                    ) -> Callable[[Any, Mapping[str, Any]], str | None]:
    def check(value: Any, values: Mapping[str, Any]) -> str | None:
        if not _is_number(value):
            return f"must be a finite number, got {value!r}"
        lo, hi = values.get(low, lowest), values.get(high, highest)
        if not lowest <= lo < hi <= highest:
            return (f"gives the limits [{low}, {high}] = [{lo}, {hi}]: "
                    f"need {lowest:.6g} <= {low} < {high} <= {highest:.6g}")
        return None
    return check


def _check_phi_limits(value: Any, values: Mapping[str, Any]) -> str | None:
    reason = _check_interval("phi_min", "phi_max", 0.0, math.pi)(value, values)
    low, high = values.get("phi_min", 1.0), values.get("phi_max", 1.0)
    if reason is None and not (0.0 < low and high < math.pi):
        return f"gives phi limits [{low}, {high}]: the hinge opening must stay inside (0, pi)"
    return reason


def _check_max_velocity(value: Any, values: Mapping[str, Any]) -> str | None:
    speeds = list(value)
    if len(speeds) != 2 or not all(_is_number(v) and v > 0 for v in speeds):
        return f"must be two finite positive speeds [hinge, tilt] in rad/s, got {speeds}"
    low, high = SPEED_LIMIT_RANGE
    if not all(low <= v <= high for v in speeds):
        return f"must be two speeds [hinge, tilt] in [{low:g}, {high:g}] rad/s, got {speeds}"
    return None


def _check_palm(value: Any, values: Mapping[str, Any]) -> str | None:
    try:
        Palm.parse(value)
    except ValueError as exc:
        return str(exc)
    return None


def _check_within(low: str, high: str) -> Callable[[Any, Mapping[str, Any]], str | None]:
    def check(value: Any, values: Mapping[str, Any]) -> str | None:
        if not _is_number(value):
            return f"must be a finite number, got {value!r}"
        lo, hi = values.get(low, -math.inf), values.get(high, math.inf)
        return None if lo <= value <= hi else f"must lie within the joint limits [{lo}, {hi}], got {value}"
    return check


_VALIDATORS: dict[str, Callable[[Any, Mapping[str, Any]], str | None]] = {
    "backend": _check_choice((BACKEND_SIM, BACKEND_ROS2_CONTROL)),
    "joint_names": _check_joint_names,
    "control_rate": _check_control_rate,
    "publish_rate": _check_rate_up_to_control(allow_zero=False),
    "marker_rate": _check_rate_up_to_control(allow_zero=True),
    "parts_library": _check_parts_library,
    "part": _check_part,
    "friction": _check_non_negative,
    "palm_length": _check_positive,
    "real_time_factor": _check_non_negative,
    "controller_name": _check_name,
    "controller_joint_states_topic": _check_name,
    "phi_min": _check_phi_limits,
    "phi_max": _check_phi_limits,
    "beta_min": _check_interval("beta_min", "beta_max", -math.pi, math.pi),
    "beta_max": _check_interval("beta_min", "beta_max", -math.pi, math.pi),
    "max_velocity": _check_max_velocity,
    "initial_placement": _check_choice((PLACEMENT_STATE, PLACEMENT_FLAT)),
    "initial_palm": _check_palm,
    "initial_edge_index": _check_non_negative,
    "initial_phi": _check_within("phi_min", "phi_max"),
    "initial_beta": _check_finite,
    "initial_flat_position": _check_positive,
}


def parameter_problems(proposed: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """Why the ``proposed`` parameter values are invalid given the ``current`` ones (empty: valid)."""
    values = {**current, **proposed}
    problems = []
    for name, value in proposed.items():
        check = _VALIDATORS.get(name)
        reason = check(value, values) if check is not None else None
        if reason:
            problems.append(f"{name} {reason}")
    return problems


# ---------------------------------------------------------------- trajectories in the driver's time

@dataclass(frozen=True)
class JointLimits:
    """Joint position bounds [(phi_min, phi_max), (beta_min, beta_max)] and speed limits [hinge, tilt]."""

    bounds: tuple[tuple[float, float], tuple[float, float]]
    max_velocity: tuple[float, float]


class _Samples(NamedTuple):
    """Times (T,) and [phi, beta] positions (T, 2): what ``ConeRig.follow`` plays."""

    times: np.ndarray
    positions: np.ndarray


@dataclass(frozen=True)
class ActiveTrajectory:
    """A trajectory placed on the driver's time axis: absolute times (T,), positions (T, 2), velocities or None.

    Played as a joint_trajectory_controller plays it: with velocities, a cubic Hermite
    spline per joint between points (exact for the planner's profiles, whose acceleration
    is constant between the knots it sends); without, linear interpolation of positions.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None = None

    @classmethod
    def starting(cls, now: float, current: Sequence[float], times: np.ndarray, positions: np.ndarray,
                 velocities: np.ndarray | None = None, current_velocity: Sequence[float] | None = None
                 ) -> ActiveTrajectory:
        """``times`` counted from ``now``, starting from ``current`` unless the first point is at time 0.

        With velocities the start moves at ``current_velocity`` (None: at rest): a trajectory that replaces
        a running one goes on from its motion, without a jump of the velocity.
        """
        if times[0] > 0.0:
            times = np.concatenate([[0.0], times])
            positions = np.concatenate([np.asarray(current, dtype=float)[None], positions])
            if velocities is not None:
                start = np.zeros(velocities.shape[1]) if current_velocity is None else current_velocity
                velocities = np.concatenate([np.asarray(start, dtype=float)[None], velocities])
        return cls(now + times, positions, velocities)

    def peak_speeds(self) -> np.ndarray:
        """The largest speed of each joint as played, rad/s (J,).

        Linear: the segments' mean speeds. Spline: on a segment the velocity is quadratic in time, so its
        extremes are at the points or at the quadratic's vertex (with zero velocities at both ends, 1.5 times
        the mean speed).
        """
        times, positions, velocities = self.times, self.positions, self.velocities
        if len(times) == 1:
            return np.zeros(positions.shape[1])
        chord = np.diff(positions, axis=0) / np.diff(times)[:, None]
        if velocities is None:
            return np.abs(chord).max(axis=0)
        v0, v1 = velocities[:-1], velocities[1:]
        linear, quadratic = 6.0 * chord - 4.0 * v0 - 2.0 * v1, 3.0 * (v0 + v1) - 6.0 * chord  # v(s), s in [0, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.clip(np.where(quadratic != 0.0, -0.5 * linear / quadratic, 0.0), 0.0, 1.0)
        vertex = v0 + linear * s + quadratic * s**2
        return np.abs(np.concatenate([velocities, vertex])).max(axis=0)

    @property
    def end(self) -> float:
        """Time of the last point."""
        return float(self.times[-1])

    def _segment(self, t: float) -> tuple[int, float, float] | None:
        """(k, h, s): ``t`` lies in the interval from point k, of length h, at fraction s; None outside them."""
        times = self.times
        if not times[0] <= t <= times[-1] or len(times) == 1:
            return None
        k = min(int(np.searchsorted(times, t, side="right")) - 1, len(times) - 2)
        h = times[k + 1] - times[k]
        return k, h, (t - times[k]) / h

    def velocity(self, t: float) -> np.ndarray:
        """The velocities at ``t`` as played (the spline's or the segment's); zero outside the points' span."""
        segment, positions = self._segment(t), self.positions
        if segment is None:
            return np.zeros(positions.shape[1])
        k, h, s = segment
        if self.velocities is None:
            return (positions[k + 1] - positions[k]) / h
        d00, d10, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, 3 * s**2 - 2 * s     # (the derivative of h01 is -d00)
        return d00 * (positions[k] - positions[k + 1]) / h + d10 * self.velocities[k] + d11 * self.velocities[k + 1]

    def setpoint(self, t: float) -> np.ndarray:
        """The positions at ``t``: the first point before the start, the last after the end."""
        segment, positions = self._segment(t), self.positions
        if segment is None:
            return positions[0 if t <= self.times[0] else -1].copy()
        k, h, s = segment
        if self.velocities is None:
            return positions[k] + s * (positions[k + 1] - positions[k])
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return (h00 * positions[k] + h10 * h * self.velocities[k] + h01 * positions[k + 1]
                + h11 * h * self.velocities[k + 1])


def check_start(times: np.ndarray, positions: np.ndarray, current: Sequence[float] | None,
                joint_names: Sequence[str], max_velocity: Sequence[float]) -> None:
    """Raise :class:`MessageError` if the move from ``current`` to the first point breaks the speed limits."""
    if current is None:
        return
    gap = np.abs(positions[0] - np.asarray(current, dtype=float))
    for j, name in enumerate(joint_names):
        if times[0] <= 0.0:
            if gap[j] > START_TOLERANCE:
                raise MessageError(f"point 0 is at time 0 but {name} is {gap[j]:.6f} rad away from the current "
                                   f"position (tolerance {START_TOLERANCE} rad)")
        elif gap[j] / times[0] > max_velocity[j] * (1 + 1e-6):
            raise MessageError(f"reaching point 0 from the current position moves {name} at "
                               f"{gap[j] / times[0]:.6f} rad/s, above the limit {max_velocity[j]:.6f} rad/s")


# ---------------------------------------------------------------- the sim backend

@dataclass(frozen=True)
class Placement:
    """Where to put the part: a rest state at (phi, beta), or flat on ``state.palm`` at ``flat_position``."""

    state: StateId
    phi: float
    beta: float
    flat: bool = False
    flat_position: float = 0.0


def place_part(part: Part, friction: float, palm_length: float, placement: Placement,
               limits: JointLimits) -> tuple[ConeRig, str]:
    """A new rig with the part placed; returns it and a note (empty, or why the model calls the state unstable).

    Raises ValueError (with the reason) when the placement is impossible or outside the joint limits.
    """
    require_finite(**{"configuration.phi": placement.phi, "configuration.beta": placement.beta,
                      "flat_position": placement.flat_position, "friction": friction})
    if not 0.0 <= friction <= MAX_MU:
        raise ValueError(f"friction must be in [0, {MAX_MU:g}], got {friction:g}")
    beta = float(flat_palm_beta(placement.phi, placement.state.palm)) if placement.flat else placement.beta
    for name, value, (low, high) in (("phi", placement.phi, limits.bounds[0]), ("beta", beta, limits.bounds[1])):
        if not low <= value <= high:
            flat = f" (the tilt that makes the {placement.state.palm.label} palm flat)" if placement.flat else ""
            raise ValueError(f"{name} = {value:.6f} rad{flat} is outside the joint limits [{low}, {high}]")
    rig = ConeRig(part, mu=friction, palm_length=palm_length, max_joint_speed=limits.max_velocity)
    if placement.flat:
        rig.place_on_flat_palm(placement.state.palm, placement.state.edge_index, placement.flat_position,
                               placement.phi)
        return rig, ""
    rig.place_in_state(placement.state, placement.phi, beta)
    check = mechanics.check_state(part, placement.state, placement.phi, beta, palm_length)
    return rig, "" if check.stable else f"; the model says it is not stable there ({check.condition.name})"


class SimBackend:
    """The simulated rig, stepped by a thread of its own (see the module docstring)."""

    def __init__(self, node: ConeDriverNode, rig: ConeRig) -> None:
        self.node = node
        self.rig = rig
        self.lock_step = bool(node.get_parameter("use_sim_time").value)
        self.dt = rig.dt
        self.steps_per_period = max(1, round(1.0 / (node.control_rate * self.dt)))
        self.period = self.steps_per_period * self.dt
        self.publish_every = max(1, round(1.0 / (node.publish_rate * self.period)))
        self.markers_every = 0 if node.marker_rate == 0 else max(1, round(1.0 / (node.marker_rate * self.period)))
        self.steps = 0  # physics steps since the start, monotonic across resets (rig.sim_time restarts)
        self.periods = 0
        self.overruns = 0
        self.trajectory: ActiveTrajectory | None = None
        self.joints: tuple[float, float] = rig.joints  # snapshot for the ROS callbacks
        self._commands: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="cone_driver physics", daemon=True)
        self._measured = (time.monotonic(), 0, 0)  # wall time, periods, steps at the last diagnostics
        self._stamp_offset_ns = 0  # stamp = offset + sim time (0 in lock step; see stamp())
        self._clock_publisher = None
        if self.lock_step:
            self._clock_publisher = node.create_publisher(
                Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self._object_publisher = node.create_publisher(ObjectState, "~/object_state", 10)

    def effective_rates(self) -> dict[str, float]:
        """The rates the loop runs, Hz, by parameter (marker_rate 0: no markers).

        Whole numbers of physics steps a control period and of control periods between publications, the nearest
        to the parameters.
        """
        return {"control_rate": 1.0 / self.period, "publish_rate": 1.0 / (self.period * self.publish_every),
                "marker_rate": 1.0 / (self.period * self.markers_every) if self.markers_every else 0.0}

    # -- from the ROS callbacks; the physics thread runs the queued commands in order

    def current_joints(self) -> tuple[float, float]:
        """The joint positions after the last control period."""
        return self.joints

    def execute(self, msg: JointTrajectoryMsg, arrays: TrajectoryArrays) -> None:
        """Queue a validated trajectory; it starts at the next control period."""
        def start() -> None:
            running, now = self.trajectory, self.sim_time
            self.trajectory = ActiveTrajectory.starting(now, self.rig.joints, *arrays,
                                                        None if running is None else running.velocity(now))
        self._commands.put(start)

    def reset(self, rig: ConeRig) -> bool:
        """Swap in a freshly placed rig at the next control period; False (and no swap) if the loop is too late."""
        applied, withdrawn, decision = threading.Event(), threading.Event(), threading.Lock()

        def swap() -> None:
            with decision:
                if not withdrawn.is_set():
                    self.rig, self.trajectory, self.joints = rig, None, rig.joints
                    applied.set()

        self._commands.put(swap)
        pace = self._pace()
        if not applied.wait(RESET_TIMEOUT + (self.period / pace if pace > 0.0 else 0.0)):
            with decision:  # either the swap is done, or it will see the withdrawal
                withdrawn.set()
        return applied.is_set()

    # -- the loop

    def start(self) -> None:
        """Start the physics thread."""
        self._thread.start()

    def stop(self) -> None:
        """Stop the physics thread and wait for it."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)

    @property
    def sim_time(self) -> float:
        """Driver time, s: physics steps since the start times dt."""
        return self.steps * self.dt

    def _pace(self) -> float:
        """Sim seconds per wall second the loop aims at; 0: as fast as possible."""
        return self.node.real_time_factor if self.lock_step else 1.0

    def _loop(self) -> None:
        try:
            anchor_wall, anchor_sim, anchor_pace = self._anchor(), self.sim_time, self._pace()
            while not self._stop.is_set():
                pace = self._pace()
                if pace != anchor_pace:
                    anchor_wall, anchor_sim, anchor_pace = self._anchor(), self.sim_time, pace
                if pace > 0.0:
                    delay = anchor_wall + (self.sim_time - anchor_sim) / pace - time.monotonic()
                    if delay > 0.0:
                        self._stop.wait(min(delay, 0.1))  # short waits: a new real_time_factor applies at once
                        continue
                    if delay < -MAX_LAG:
                        anchor_wall, anchor_sim = self._anchor(), self.sim_time
                        self.overruns += 1
                self._control_period()
        except Exception as exc:  # report it, do not die silently
            if self.node.context.ok() and not self._stop.is_set():
                self.node.get_logger().fatal(f"the physics loop stopped: {type(exc).__name__}: {exc}")
                self.node.failed = True
                rclpy.try_shutdown(context=self.node.context)

    def _anchor(self) -> float:
        """Start pacing afresh from now: returns the wall time; in real time, ties the stamps to it too."""
        if not self.lock_step:
            self._stamp_offset_ns = self.node.get_clock().now().nanoseconds - round(self.sim_time * 1e9)
        return time.monotonic()

    def _control_period(self) -> None:
        """Apply the queued commands, stream one setpoint, step ``k`` times, publish what is due."""
        while True:
            try:
                command = self._commands.get_nowait()
            except queue.Empty:
                break
            command()
        rig, k = self.rig, self.steps_per_period
        rig.joint_speed_limits = self.node.limits.max_velocity
        period_end = (self.steps + k) * self.dt
        if self.trajectory is not None:
            target = self.trajectory.setpoint(period_end)
            current = np.array(rig.joints)
            if np.any(np.abs(target - current) > 1e-12):
                rig.follow(_Samples(np.array([0.0, self.period]), np.stack([current, target])))
            if period_end >= self.trajectory.end:
                self.trajectory = None  # the last point is held
        rig.step(k)
        self.steps += k
        self.periods += 1
        self.joints = rig.joints
        stamp = self.stamp()
        if self._clock_publisher is not None:
            self._clock_publisher.publish(Clock(clock=stamp))
        publish_state = self.periods % self.publish_every == 0
        publish_markers = self.markers_every and self.periods % self.markers_every == 0
        if not (publish_state or publish_markers):
            return
        seen = rig.observe()
        if publish_state:
            self.node.publish_joint_states(stamp, (seen.phi, seen.beta), (seen.phi_velocity, seen.beta_velocity))
            self._object_publisher.publish(observation_to_object_state(seen, stamp, WORLD_FRAME))
        if publish_markers:
            self.node.publish_markers(rig_markers(stamp, WORLD_FRAME, seen.phi, seen.beta, rig.palm_length,
                                                  rig.part, (seen.x, seen.y, seen.theta)))

    def stamp(self):
        """Stamp of the rig's current state: the sim time in lock step, else the wall time it is due at.

        In real time the stamps advance with the physics (offset from the node clock at the last pacing
        anchor), so a late control period does not bunch them up.
        """
        return Time(nanoseconds=self._stamp_offset_ns + round(self.sim_time * 1e9)).to_msg()

    def diagnostics(self) -> tuple[list[tuple[str, str]], str]:
        """Key-value pairs of this backend for ``/diagnostics``, and a warning (empty: none)."""
        wall, periods, steps = time.monotonic(), self.periods, self.steps
        last_wall, last_periods, last_steps = self._measured
        self._measured = (wall, periods, steps)
        elapsed = max(wall - last_wall, 1e-9)
        rate = (periods - last_periods) / elapsed
        rig = self.rig
        effective = self.effective_rates()
        values = [
            ("control_rate_effective", f"{effective['control_rate']:g}"),
            ("control_rate_measured", f"{rate:.1f}"),
            ("publish_rate_effective", f"{effective['publish_rate']:g}"),
            ("marker_rate_effective", f"{effective['marker_rate']:g}"),
            ("physics_rate", f"{1.0 / self.dt:g}"),
            ("real_time_factor_measured", f"{(steps - last_steps) * self.dt / elapsed:.2f}"),
            ("clock_source", str(self.lock_step).lower()),
            ("sim_time", f"{self.sim_time:.3f}"),
            ("overruns", str(self.overruns)),
            ("trajectory_active", str(self.trajectory is not None).lower()),
            ("part", rig.part.name),
            ("friction", f"{rig.mu:g}"),
            ("part_dropped", str(rig.dropped).lower()),
        ]
        if rig.dropped:
            return values, "the part has dropped (reset the simulation)"
        # In real time the diagnostics run on wall time (in lock step on the loop's own /clock, which stops with it).
        if not self.lock_step and elapsed >= STALL_WINDOW and rate < 0.5 / self.period:
            return values, (f"the physics loop runs {rate:.1f} control periods per second, under half of "
                            f"{1.0 / self.period:g}: stalled or overloaded")
        return values, ""


# ---------------------------------------------------------------- the ros2_control backend

class ControllerBackend:
    """Forwards trajectories to a joint_trajectory_controller and relays the joint states."""

    def __init__(self, node: ConeDriverNode) -> None:
        self.node = node
        controller = node.get_parameter("controller_name").value
        self.trajectory_topic = node.resolve_topic_name(f"{controller}/joint_trajectory")
        self.joint_states_topic = node.resolve_topic_name(node.get_parameter("controller_joint_states_topic").value)
        self._publisher = node.create_publisher(JointTrajectoryMsg, self.trajectory_topic, 10)
        node.create_subscription(JointState, self.joint_states_topic, self._relay, 10)
        self.joints: tuple[float, float] | None = None
        self._received_wall: float | None = None
        self.forwarded = 0
        self.relayed = 0
        self._measured = (time.monotonic(), 0)
        if node.marker_rate > 0:
            node.create_timer(1.0 / node.marker_rate, self._publish_markers)

    def start(self) -> None:
        """Nothing to start: everything runs in ROS callbacks."""

    def stop(self) -> None:
        """Nothing to stop."""

    def current_joints(self) -> tuple[float, float] | None:
        """The last relayed joint positions; None when unknown.

        Unknown: none came within ``JOINT_STATES_TIMEOUT``, or they are not finite (a broadcaster's NaN: a joint
        without a position interface, or a hardware fault).
        """
        if self._received_wall is None or time.monotonic() - self._received_wall > JOINT_STATES_TIMEOUT:
            return None
        return self.joints if all(map(math.isfinite, self.joints)) else None

    def execute(self, msg: JointTrajectoryMsg, arrays: TrajectoryArrays) -> None:
        """Forward the (validated) message unchanged: the controller interpolates and starts from its state.

        Raises :class:`MessageError` when no controller subscribes to the topic: the message would be lost.
        """
        if self._publisher.get_subscription_count() == 0:
            raise MessageError(f"no controller subscribes to {self.trajectory_topic} (is the "
                               f"joint_trajectory_controller loaded and configured?): the trajectory would be lost")
        self._publisher.publish(msg)
        self.forwarded += 1

    def _relay(self, msg: JointState) -> None:
        names = list(msg.name)
        missing = [n for n in self.node.joint_names if n not in names]
        if missing or len(msg.position) != len(names):
            self.node.get_logger().warn(f"ignoring joint states on {self.joint_states_topic}: missing joints "
                                        f"{missing} or {len(msg.position)} positions for {len(names)} names",
                                        throttle_duration_sec=5.0)
            return
        ours = [names.index(n) for n in self.node.joint_names]
        order = ours + [i for i in range(len(names)) if i not in ours]     # hinge and tilt first, then the others
        self.joints = tuple(float(msg.position[i]) for i in ours)
        self._received_wall = time.monotonic()
        self.relayed += 1
        relayed = JointState(header=msg.header, name=[names[i] for i in order],
                             position=[float(msg.position[i]) for i in order])
        for field_name in ("velocity", "effort"):   # each only when given for every joint (else empty)
            values = getattr(msg, field_name)
            setattr(relayed, field_name, [float(values[i]) for i in order] if len(values) == len(names) else [])
        self.node.publish_joint_state_msg(relayed)

    def _publish_markers(self) -> None:
        if self.joints is not None and all(map(math.isfinite, self.joints)):
            self.node.publish_markers(rig_markers(self.node.get_clock().now().to_msg(), WORLD_FRAME,
                                                  *self.joints, self.node.palm_length))

    def diagnostics(self) -> tuple[list[tuple[str, str]], str]:
        """Key-value pairs of this backend for ``/diagnostics``, and a warning (empty: none)."""
        wall, relayed = time.monotonic(), self.relayed
        last_wall, last_relayed = self._measured
        self._measured = (wall, relayed)
        values = [("controller_trajectory_topic", self.trajectory_topic),
                  ("controller_joint_states_topic", self.joint_states_topic),
                  ("trajectories_forwarded", str(self.forwarded)),
                  ("controller_subscribers", str(self._publisher.get_subscription_count())),
                  ("joint_states_rate_measured", f"{(relayed - last_relayed) / max(wall - last_wall, 1e-9):.1f}")]
        if self.current_joints() is not None:
            return values, ""
        if self._received_wall is None or time.monotonic() - self._received_wall > JOINT_STATES_TIMEOUT:
            return values, f"no joint states on {self.joint_states_topic} in the last {JOINT_STATES_TIMEOUT} s"
        bad = [name for name, value in zip(self.node.joint_names, self.joints) if not math.isfinite(value)]
        return values, (f"the joint states on {self.joint_states_topic} give no finite position for "
                        f"{', '.join(bad)}: the current position is unknown (relayed as it is; trajectories "
                        "are forwarded unchecked against it)")


# ---------------------------------------------------------------- the node

class ConeDriverNode(Node):
    """The ``cone_driver`` node (see the module docstring for its interface)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.failed = False
        self.trajectories_accepted = 0
        self.trajectories_rejected = 0
        self.last_rejection = ""
        self._last_trajectory_rejected = False
        self._started = False
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for spec in PARAMETERS:
            self.declare_parameter(spec.name, spec.default, spec.descriptor())
        value = self._value
        self.backend_name: str = value("backend")
        self.joint_names: tuple[str, str] = tuple(value("joint_names"))
        self.control_rate: float = value("control_rate")
        self.publish_rate: float = value("publish_rate")
        self.marker_rate: float = value("marker_rate")
        self.palm_length: float = value("palm_length")
        self._read_dynamic_parameters()
        self.add_post_set_parameters_callback(lambda parameters: self._read_dynamic_parameters())
        self._joint_state_publisher = self.create_publisher(JointState, "joint_states", 10)
        self._marker_publisher = self.create_publisher(MarkerArray, "~/markers", 1)
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        if self.backend_name == BACKEND_SIM:
            self.library = load_parts_library(value("parts_library") or None)
            rig, note = self._initial_rig()
            self.backend: SimBackend | ControllerBackend = SimBackend(self, rig)
            self.create_service(ResetSimulation, "~/reset", self._on_reset)
            if not self.backend.lock_step and self.real_time_factor != 1.0:
                self.get_logger().warn("real_time_factor applies only with use_sim_time; running in real time")
            self.get_logger().info(f"sim backend: part {rig.part.name!r}{note}, "
                                   f"{'lock step with /clock' if self.backend.lock_step else 'real time'}")
            rounded = [f"{name} {getattr(self, name):g} Hz runs at {rate:g} Hz"
                       for name, rate in self.backend.effective_rates().items()
                       if abs(rate - getattr(self, name)) > 1e-9 * getattr(self, name)]
            if rounded:
                self.get_logger().warn(f"{'; '.join(rounded)}: the nearest whole number of {1.0 / rig.dt:g} Hz "
                                       "physics steps a control period, and of control periods between publications")
        else:
            self.backend = ControllerBackend(self)
            self.get_logger().info(f"ros2_control backend: trajectories to {self.backend.trajectory_topic}, "
                                   f"joint states from {self.backend.joint_states_topic}")
        self.create_subscription(JointTrajectoryMsg, "~/joint_trajectory", self._on_trajectory, 10)
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_diagnostics)
        self._started = True
        self.backend.start()

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    # -- parameters

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        proposed = {p.name: p.value for p in parameters}
        if self._started and "use_sim_time" in proposed and proposed["use_sim_time"] != self._value("use_sim_time"):
            return SetParametersResult(successful=False, reason="use_sim_time cannot change while the driver runs; "
                                                                "restart it")
        current = {spec.name: self._value(spec.name) for spec in PARAMETERS if self.has_parameter(spec.name)}
        problems = parameter_problems(proposed, current)
        paced = self.backend_name == BACKEND_SIM and self.backend.lock_step if self._started else True
        if not paced and proposed.get("real_time_factor", self.real_time_factor) != self.real_time_factor:
            problems.append("real_time_factor applies only to the sim backend with use_sim_time; this driver runs "
                            f"{'in real time' if self.backend_name == BACKEND_SIM else 'a ros2_control controller'}")
        if "controller_name" in proposed and not problems:
            problems += self._topic_problems("controller_name", f"{proposed['controller_name']}/joint_trajectory")
        if "controller_joint_states_topic" in proposed and not problems:
            topic = proposed["controller_joint_states_topic"]
            problems += self._topic_problems("controller_joint_states_topic", topic)
            if not problems and self.resolve_topic_name(topic) == self.resolve_topic_name("joint_states"):
                problems.append(f"controller_joint_states_topic {topic!r} is the driver's own "
                                f"{self.resolve_topic_name(topic)}: relaying it would loop; have the broadcaster "
                                "publish elsewhere (use_local_topics: true) or remap it")
        return SetParametersResult(successful=not problems, reason="; ".join(problems))

    def _topic_problems(self, parameter: str, topic: str) -> list[str]:
        """Why ``topic`` (made from ``parameter``) is not a valid topic name; empty when it is."""
        try:
            resolve_topic(self, parameter, topic)
        except ValueError as exc:
            return [str(exc)]
        return []

    def _read_dynamic_parameters(self) -> None:
        value = self._value
        self.limits = JointLimits(bounds=((value("phi_min"), value("phi_max")), (value("beta_min"), value("beta_max"))),
                                  max_velocity=tuple(value("max_velocity")))
        self.real_time_factor: float = value("real_time_factor")

    def _initial_rig(self) -> tuple[ConeRig, str]:
        value = self._value
        part = self.library[value("part")]
        edge_index = value("initial_edge_index")
        if edge_index >= part.vertex_count:
            raise ValueError(f"initial_edge_index {edge_index} does not exist: part {part.name!r} has "
                             f"{part.vertex_count} hull edges")
        state = mechanics.state_id(part, edge_index, Palm.parse(value("initial_palm")))
        placement = Placement(state, value("initial_phi"), value("initial_beta"),
                              value("initial_placement") == PLACEMENT_FLAT, value("initial_flat_position"))
        try:
            return place_part(part, value("friction"), self.palm_length, placement, self.limits)
        except ValueError as exc:
            raise ValueError(f"the initial placement is impossible: {exc}") from None

    # -- trajectories

    def _on_trajectory(self, msg: JointTrajectoryMsg) -> None:
        try:
            arrays = trajectory_from_msg(msg, self.joint_names, self.limits.bounds, self.limits.max_velocity)
            times, positions = arrays.times, arrays.positions
            check_start(times, positions, self.backend.current_joints(), self.joint_names, self.limits.max_velocity)
            # Between its own points only: the join from the current state is checked by its mean speed, as a
            # cancel's stop (one point where the planner estimates the moving palms come to rest) must not be refused.
            played = ActiveTrajectory(*arrays)
            for name, speed, limit in zip(self.joint_names, played.peak_speeds(), self.limits.max_velocity):
                if speed > limit * (1 + 1e-6):
                    raise MessageError(f"played as a spline through the points' positions and velocities, {name} "
                                       f"moves at up to {speed:.6f} rad/s, above the limit {limit:.6f} rad/s")
            self.backend.execute(msg, arrays)
        except ValueError as exc:
            self._reject(str(exc))
            return
        except Exception as exc:  # never crash on a message
            self._reject(f"internal error handling the trajectory: {type(exc).__name__}: {exc}")
            return
        self.trajectories_accepted += 1
        self._last_trajectory_rejected = False
        self.get_logger().info(f"trajectory accepted: {len(times)} points, {times[-1]:.3f} s")

    def _reject(self, reason: str) -> None:
        self.trajectories_rejected += 1
        self.last_rejection = reason
        self._last_trajectory_rejected = True
        self.get_logger().error(f"trajectory rejected: {reason}")
        self.publish_diagnostics()

    # -- reset (sim)

    def _on_reset(self, request: ResetSimulation.Request, response: ResetSimulation.Response
                  ) -> ResetSimulation.Response:
        current = self.backend.rig
        try:
            keep_part = not request.part.name and not request.part.outline.points
            if keep_part and request.part.has_center_of_gravity:
                raise InvalidPartError("part.center_of_gravity can only be given with an outline (an empty name "
                                       "and outline keep the current part, its centre of gravity too)")
            part = current.part if keep_part else part_from_msg(request.part, self.library)
            friction = current.mu if request.friction < 0.0 else request.friction
            placement = Placement(state_from_msg(request.state, part), request.configuration.phi,
                                  request.configuration.beta, request.flat, request.flat_position)
            rig, note = place_part(part, friction, self.palm_length, placement, self.limits)
        except ValueError as exc:
            response.success, response.message = False, f"reset refused: {exc}"
            self.get_logger().warn(response.message)
            return response
        if not self.backend.reset(rig):
            response.success, response.message = False, "reset refused: the physics loop did not take it in time"
            return response
        where = (f"flat on the {placement.state.palm.label} palm at s = {placement.flat_position:g} m, edge "
                 f"{placement.state.edge_index}" if placement.flat else f"in state {placement.state}")
        phi, beta = rig.joints
        response.success = True
        response.message = (f"placed part {part.name!r} {where}, phi = {phi:.4f}, beta = {beta:.4f}, "
                            f"mu = {friction:g}{note}")
        self.get_logger().info(response.message)
        return response

    # -- publishing

    def publish_joint_states(self, stamp, positions: Sequence[float], velocities: Sequence[float] | None) -> None:
        """Publish ``joint_states`` for the hinge and tilt joints."""
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = list(self.joint_names)
        msg.position = [float(v) for v in positions]
        msg.velocity = [float(v) for v in velocities] if velocities is not None else []
        self.publish_joint_state_msg(msg)

    def publish_joint_state_msg(self, msg: JointState) -> None:
        """Publish a ``joint_states`` message as it is."""
        self._joint_state_publisher.publish(msg)

    def publish_markers(self, markers: MarkerArray) -> None:
        """Publish ``~/markers``."""
        self._marker_publisher.publish(markers)

    def publish_diagnostics(self) -> None:
        """Publish the driver's status on ``/diagnostics``."""
        backend_values, warning = self.backend.diagnostics()
        # The node's full name without the leading slash: drivers in two namespaces publish apart.
        status = DiagnosticStatus(name=f"{self.get_fully_qualified_name().lstrip('/')}: driver",
                                  hardware_id=self.backend_name)
        if self._last_trajectory_rejected:
            status.level, status.message = DiagnosticStatus.WARN, f"last trajectory rejected: {self.last_rejection}"
        elif warning:
            status.level, status.message = DiagnosticStatus.WARN, warning
        else:
            status.level, status.message = DiagnosticStatus.OK, "running"
        values = [("backend", self.backend_name), ("control_rate", f"{self.control_rate:g}"),
                  ("publish_rate", f"{self.publish_rate:g}"), ("real_time_factor", f"{self.real_time_factor:g}"),
                  ("trajectories_accepted", str(self.trajectories_accepted)),
                  ("trajectories_rejected", str(self.trajectories_rejected)),
                  ("last_rejection", self.last_rejection)] + backend_values
        status.values = [KeyValue(key=k, value=v) for k, v in values]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)

    def shutdown(self) -> None:
        """Stop the backend (the physics thread)."""
        self.backend.stop()


def main(argv: Sequence[str] | None = None) -> int:
    """Run the driver until Ctrl-C or SIGTERM; return the exit status (1 if the backend failed).

    A signal ends the spin loop (:mod:`cone_manipulator.ros.process`); then the backend stops and the
    executor, node and context go.
    """
    def finish(node: ConeDriverNode, executor: Executor) -> int:
        node.shutdown()
        return 1 if node.failed else 0

    return process.serve(argv, NODE_NAME, ConeDriverNode, finish)


if __name__ == "__main__":
    sys.exit(main())
