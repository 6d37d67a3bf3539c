"""Time-parameterised joint trajectories for the two actuators ``hinge`` (phi) and ``tilt`` (beta).

The planner produces a geometric path: waypoints in (phi, beta) joined by
straight segments in joint space, with a settle pause (hold) after some
waypoints. :func:`time_parameterise` gives every straight segment a
synchronised trapezoidal (triangular when short) velocity profile along the
path parameter, from rest to rest, so both joints start and stop together and
the path stays exactly the straight segment.

Representation: a :class:`JointTrajectory` is a list of points whose
acceleration is constant from each point to the next (the value stored at a
point holds until the next point). Every knot of the profile (start and end of
each acceleration, cruise and hold phase, and each waypoint) is a point, so the
points describe the analytic profile exactly and :meth:`JointTrajectory.sample`
evaluates it without approximation, also after a ``to_dict``/``from_dict``
round trip. Points between the knots, at most ``sample_period`` apart, serve
followers that interpolate linearly between points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cone_manipulator.core.conventions import JOINT_NAMES

#: Default spacing of the sampled points, s.
DEFAULT_SAMPLE_PERIOD = 0.02

#: Segments shorter than this (joint-space norm, rad) are skipped.
ZERO_LENGTH_TOLERANCE = 1e-12

#: Sine of the largest angle between two joint-space directions still treated as collinear.
COLLINEAR_TOLERANCE = 1e-9

#: Smallest time step between consecutive points, s: shorter cruise phases and holds are left out,
#: and a waypoint time this close to a knot is that knot.
MIN_TIME_STEP = 1e-9

#: A stop (:func:`stop_on_path`) takes at least this long, unless the trajectory rests sooner, s.
STOP_MIN_DURATION = 0.2
#: A stop decelerates at this fraction of ``max_acceleration``: the rest is the margin for the error of where the
#: palms are on the trajectory when the stop starts (by the node's clock; the driver's control period, transport),
#: which bends the spline the driver plays from its current state (6 error / duration^2: 0.5 rad/s^2 for 5 ms of a
#: 0.5 rad/s motion stopped at 2 rad/s^2).
STOP_DECELERATION = 2.0 / 3.0
_JOINT_COUNT = len(JOINT_NAMES)


def _read_only(values: ArrayLike, shape: tuple[int, ...], what: str) -> NDArray[np.float64]:
    """A finite, read-only float copy of ``values`` with the given shape (-1 = any length)."""
    array = np.array(values, dtype=float)
    if array.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, array.shape)):
        expected = "x".join("N" if n == -1 else str(n) for n in shape)
        raise ValueError(f"{what} must have shape ({expected}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite, got {array.tolist()}")
    array.setflags(write=False)
    return array


def _joint_limits(values: ArrayLike, what: str) -> NDArray[np.float64]:
    """Per-joint limits as a (2,) array, validated finite and positive."""
    limits = _read_only(values, (_JOINT_COUNT,), f"{what} (one per joint {JOINT_NAMES})")
    if np.any(limits <= 0.0):
        raise ValueError(f"{what} must be positive, got {limits.tolist()}")
    return limits


def _evaluate_piecewise(
    knot_times: NDArray[np.float64],
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    accelerations: NDArray[np.float64],
    t: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Evaluate a constant-acceleration-between-knots profile at times ``t`` (at rest outside its span)."""
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("sample times must be finite")
    index = np.clip(np.searchsorted(knot_times, t, side="right") - 1, 0, len(knot_times) - 1)
    inside = (t >= knot_times[0]) & (t <= knot_times[-1])
    pos, vel, acc = _from_knots(knot_times, positions, velocities, accelerations, index,
                                np.where(inside, t, knot_times[index]))
    return pos, np.where(inside[..., None], vel, 0.0), np.where(inside[..., None], acc, 0.0)


def _from_knots(
    knot_times: NDArray[np.float64],
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    accelerations: NDArray[np.float64],
    index: NDArray[np.intp],
    t: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The profile at times ``t`` from the knots ``index`` in effect there (constant acceleration since each)."""
    tau = (t - knot_times[index])[..., None]
    acc = accelerations[index]
    return positions[index] + velocities[index] * tau + 0.5 * acc * tau**2, velocities[index] + acc * tau, acc


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """A trajectory of the joints ``hinge`` and ``tilt``: points with constant acceleration between them.

    ``waypoint_times[k]`` is the time at which the trajectory reaches the
    planner's waypoint ``k`` (the start of its hold); it is empty when the
    trajectory did not come from :func:`time_parameterise` (e.g. ``from_dict``).
    """

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    accelerations: NDArray[np.float64]
    waypoint_times: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))

    def __post_init__(self) -> None:
        """Validate shapes and time order, and freeze the arrays."""
        times = _read_only(self.times, (-1,), "times")
        if times.size == 0:
            raise ValueError("a trajectory needs at least one point")
        if times[0] < 0.0 or np.any(np.diff(times) <= 0.0):
            raise ValueError("times must be non-negative and strictly increasing")
        object.__setattr__(self, "times", times)
        for name in ("positions", "velocities", "accelerations"):
            object.__setattr__(self, name, _read_only(getattr(self, name), (times.size, _JOINT_COUNT), name))
        object.__setattr__(self, "waypoint_times", _read_only(self.waypoint_times, (-1,), "waypoint_times"))

    @property
    def joint_names(self) -> tuple[str, str]:
        """Names of the joints, in column order."""
        return JOINT_NAMES

    @property
    def duration(self) -> float:
        """Time of the last point, s."""
        return float(self.times[-1])

    def sample(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Exact (position, velocity, acceleration) at times ``t``, each of shape ``t.shape + (2,)``.

        The acceleration is right-continuous; before the first and after the
        last point the joints are at rest at the first/last position.
        """
        return _evaluate_piecewise(self.times, self.positions, self.velocities, self.accelerations, t)

    def check_limits(
        self,
        max_velocity: ArrayLike,
        max_acceleration: ArrayLike,
        position_bounds: Sequence[tuple[float, float]] | None = None,
        tol: float = 1e-9,
    ) -> list[str]:
        """Violations of per-joint velocity, acceleration and (optional) position limits; empty when fine.

        The check is exact for the whole profile, not only the points: speed is
        linear and acceleration constant between points, and a position
        extremum inside an interval is checked where the velocity crosses zero.
        """
        v_max = _joint_limits(max_velocity, "max_velocity")
        a_max = _joint_limits(max_acceleration, "max_acceleration")
        step = np.diff(self.times)[:, None]
        arriving = self.velocities[:-1] + self.accelerations[:-1] * step  # left limit at the next point
        checks = (
            ("velocity", np.concatenate([self.velocities, arriving]), np.concatenate([self.times, self.times[1:]]),
             v_max, "rad/s"),
            ("acceleration", self.accelerations, self.times, a_max, "rad/s^2"),
        )
        violations = []
        for kind, values, times, limit, unit in checks:
            magnitudes = np.abs(values)
            for joint, name in enumerate(JOINT_NAMES):
                worst = int(np.argmax(magnitudes[:, joint]))
                if magnitudes[worst, joint] > limit[joint] + tol:
                    violations.append(f"{name} {kind} {magnitudes[worst, joint]:.6g} {unit} exceeds the limit "
                                      f"{limit[joint]:.6g} {unit} at t={times[worst]:.6g} s")
        if position_bounds is not None:
            violations += self._position_violations(position_bounds, tol)
        return violations

    def _position_violations(self, position_bounds: Sequence[tuple[float, float]], tol: float) -> list[str]:
        """Violations of per-joint (low, high) position bounds, including extrema between points."""
        bounds = _read_only(position_bounds, (_JOINT_COUNT, 2), "position_bounds (a (low, high) pair per joint)")
        if np.any(bounds[:, 0] > bounds[:, 1]):
            raise ValueError(f"position_bounds must have low <= high, got {bounds.tolist()}")
        step = np.diff(self.times)[:, None]
        vel, acc = self.velocities[:-1], self.accelerations[:-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(acc != 0.0, -vel / acc, -1.0)
        interior = (tau > 0.0) & (tau < step)
        tau = np.where(interior, tau, 0.0)
        extrema = np.where(interior, self.positions[:-1] + vel * tau + 0.5 * acc * tau**2, self.positions[:-1])
        candidates = np.concatenate([self.positions, extrema])
        candidate_times = np.concatenate([np.repeat(self.times[:, None], _JOINT_COUNT, 1),
                                          self.times[:-1, None] + tau])
        violations = []
        for joint, name in enumerate(JOINT_NAMES):
            low, high = bounds[joint]
            for side, excess in (("below", low - candidates[:, joint]), ("above", candidates[:, joint] - high)):
                worst = int(np.argmax(excess))
                if excess[worst] > tol:
                    violations.append(f"{name} position {candidates[worst, joint]:.6g} rad is {side} the bound "
                                      f"[{low:.6g}, {high:.6g}] at t={candidate_times[worst, joint]:.6g} s")
        return violations

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict ``{"joint_names": [...], "points": [{"t", "positions", "velocities", "accelerations"}]}``."""
        return {
            "joint_names": list(JOINT_NAMES),
            "points": [
                {"t": t, "positions": q, "velocities": v, "accelerations": a}
                for t, q, v, a in zip(self.times.tolist(), self.positions.tolist(),
                                      self.velocities.tolist(), self.accelerations.tolist())
            ],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "JointTrajectory":
        """Read a trajectory written by :meth:`to_dict`."""
        try:
            names, points = data["joint_names"], data["points"]
        except (KeyError, TypeError):
            raise ValueError("a trajectory dict needs the keys 'joint_names' and 'points'") from None
        if tuple(names) != JOINT_NAMES:
            raise ValueError(f"joint_names must be {list(JOINT_NAMES)}, got {list(names)}")
        keys = ("t", "positions", "velocities", "accelerations")
        try:
            columns = {key: [point[key] for point in points] for key in keys}
        except (KeyError, TypeError):
            raise ValueError(f"every trajectory point needs the keys {list(keys)}") from None
        return cls(times=columns["t"], positions=columns["positions"],
                   velocities=columns["velocities"], accelerations=columns["accelerations"])


@dataclass(frozen=True)
class _Profile:
    """A rest-to-rest trapezoidal motion of path length ``length`` along unit joint-space ``direction``.

    ``cruise_time`` is the duration of the constant-speed phase: 0 (a triangular profile) or at
    least :data:`MIN_TIME_STEP`.
    """

    start: tuple[float, float]
    direction: tuple[float, float]     # unit
    length: float
    peak_speed: float
    acceleration: float
    cruise_time: float

    @classmethod
    def fastest(cls, start: tuple[float, float], end: tuple[float, float],
                max_velocity: Sequence[float], max_acceleration: Sequence[float]) -> "_Profile":
        """The minimum-time straight profile from ``start`` to ``end`` within per-joint limits.

        Scalar arithmetic (two joints): numpy's per-call overhead would dominate a plan's timing.
        """
        dx, dy = end[0] - start[0], end[1] - start[1]
        length = math.sqrt(dx * dx + dy * dy)
        direction = (dx / length, dy / length)
        speed_limit = min(limit / abs(u) if u else math.inf for limit, u in zip(max_velocity, direction))
        acceleration = min(limit / abs(u) if u else math.inf for limit, u in zip(max_acceleration, direction))
        peak_speed = min(speed_limit, math.sqrt(acceleration * length))
        cruise_time = (length - peak_speed * peak_speed / acceleration) / peak_speed
        if cruise_time < MIN_TIME_STEP:
            # No cruise phase (it would put two knots closer than MIN_TIME_STEP): ramps that meet
            # at the peak speed, at most the same acceleration and at most MIN_TIME_STEP slower.
            acceleration, cruise_time = min(acceleration, peak_speed * peak_speed / length), 0.0
        return cls(start, direction, length, peak_speed, acceleration, cruise_time)

    def point_at(self, distance: float) -> tuple[float, float]:
        """The joints where the path parameter is ``distance``."""
        return self.start[0] + self.direction[0] * distance, self.start[1] + self.direction[1] * distance

    def along(self, value: float) -> tuple[float, float]:
        """``value`` (a speed or acceleration along the path) per joint."""
        return self.direction[0] * value, self.direction[1] * value

    @property
    def ramp_time(self) -> float:
        """Duration of the acceleration (and of the deceleration) phase, s."""
        return self.peak_speed / self.acceleration

    @property
    def ramp_length(self) -> float:
        """Path length covered while accelerating, rad."""
        return 0.5 * self.peak_speed * self.ramp_time

    @property
    def duration(self) -> float:
        """Total duration, s."""
        return 2.0 * self.ramp_time + self.cruise_time

    def time_at(self, distance: float) -> float:
        """Time at which the path parameter reaches ``distance`` (0 <= distance <= length)."""
        if distance <= self.ramp_length:
            return math.sqrt(2.0 * distance / self.acceleration)
        if distance <= self.length - self.ramp_length:
            return self.ramp_time + (distance - self.ramp_length) / self.peak_speed
        return self.duration - math.sqrt(2.0 * max(0.0, self.length - distance) / self.acceleration)

    def phases(self) -> list[tuple[float, float, float, float]]:
        """(start time, start distance, start speed, acceleration) of each phase of positive duration."""
        phases = [(0.0, 0.0, 0.0, self.acceleration)]
        if self.cruise_time > 0.0:
            phases.append((self.ramp_time, self.ramp_length, self.peak_speed, 0.0))
        phases.append((self.ramp_time + self.cruise_time, self.length - self.ramp_length, self.peak_speed,
                       -self.acceleration))
        return phases


def _holds_per_waypoint(holds: Sequence[float] | Mapping[int, float] | None, count: int) -> NDArray[np.float64]:
    """Hold durations as a (count,) array from a per-waypoint sequence, an {index: seconds} mapping or None."""
    if holds is None:
        return np.zeros(count)
    if isinstance(holds, Mapping):
        per_waypoint = np.zeros(count)
        for index, seconds in holds.items():
            if not isinstance(index, (int, np.integer)) or not -count <= index < count:
                raise ValueError(f"hold index {index!r} is not a waypoint index (0..{count - 1})")
            per_waypoint[index] = seconds
        holds = per_waypoint
    per_waypoint = np.asarray(holds, dtype=float)
    if per_waypoint.shape != (count,):
        raise ValueError(f"holds must give one duration per waypoint ({count}), got shape {per_waypoint.shape}")
    if not np.all(np.isfinite(per_waypoint)) or np.any(per_waypoint < 0.0):
        raise ValueError(f"holds must be finite and non-negative, got {per_waypoint.tolist()}")
    return per_waypoint


def _stop_indices(waypoints: Sequence[tuple[float, float]], holds: Sequence[float], merge_collinear: bool,
                  slow_ends: set[int]) -> list[int]:
    """Indices of the waypoints at which the trajectory comes to rest (always the first and the last).

    A slow segment (ending at an index in ``slow_ends``) stops at both of its ends.
    """
    count = len(waypoints)
    if not merge_collinear:
        return list(range(count))
    # The unit direction of segment k (waypoint k to k + 1), None for a zero-length one.
    directions: list[tuple[float, float] | None] = []
    for (x0, y0), (x1, y1) in zip(waypoints[:-1], waypoints[1:]):
        length = math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)
        directions.append(((x1 - x0) / length, (y1 - y0) / length) if length > ZERO_LENGTH_TOLERANCE else None)
    # The direction of the first moving segment from waypoint k on.
    outgoing_from: list[tuple[float, float] | None] = [None] * len(directions)
    for k in range(len(directions) - 1, -1, -1):
        outgoing_from[k] = directions[k] or (outgoing_from[k + 1] if k + 1 < len(directions) else None)
    stops = [0]
    incoming = None      # the direction of the last moving segment before waypoint k
    for k in range(1, count - 1):
        incoming = directions[k - 1] or incoming
        outgoing = outgoing_from[k]
        if holds[k] > 0.0 or k in slow_ends or k + 1 in slow_ends or incoming is None or outgoing is None:
            stops.append(k)
            continue
        (ux, uy), (wx, wy) = incoming, outgoing
        if abs(ux * wy - uy * wx) > COLLINEAR_TOLERANCE or ux * wx + uy * wy <= 0.0:
            stops.append(k)
    return stops + [count - 1] if count > 1 else stops


def time_parameterise(
    waypoints: ArrayLike,
    holds: Sequence[float] | Mapping[int, float] | None = None,
    *,
    max_velocity: ArrayLike,
    max_acceleration: ArrayLike,
    sample_period: float = DEFAULT_SAMPLE_PERIOD,
    merge_collinear: bool = False,
    slow_segments: Mapping[int, float] | None = None,
) -> JointTrajectory:
    """Time-parameterise a straight-segment joint path (N x (phi, beta)) from rest to rest.

    ``holds`` gives the pause (s, at zero velocity) after each waypoint, as a
    length-N sequence or an ``{index: seconds}`` mapping. Each segment is a
    minimum-time trapezoidal profile within the per-joint limits, starting and
    ending at rest; with ``merge_collinear``, consecutive collinear segments
    without a hold between them share one profile (no stop in between).
    ``slow_segments`` maps a waypoint index k to a lower speed limit (rad/s, of
    every joint) of the segment that ends at waypoint k (a slow ramp; the
    segment always stops at both ends). Zero-length segments are skipped.
    """
    points = _read_only(waypoints, (-1, _JOINT_COUNT), "waypoints (N x (phi, beta))")
    if len(points) == 0:
        raise ValueError("waypoints must contain at least one point")
    hold_times = _holds_per_waypoint(holds, len(points))
    v_max = _joint_limits(max_velocity, "max_velocity")
    a_max = _joint_limits(max_acceleration, "max_acceleration")
    if not (math.isfinite(sample_period) and sample_period > 0.0):
        raise ValueError(f"sample_period must be positive and finite, got {sample_period!r}")
    slow = dict(slow_segments or {})
    for index, speed in slow.items():
        if not (isinstance(index, (int, np.integer)) and 0 < index < len(points)):
            raise ValueError(f"slow segment index {index!r} is not the index of a segment's end (1..{len(points) - 1})")
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"the speed of slow segment {index} must be positive and finite, got {speed!r}")

    # Scalar arithmetic on (phi, beta) tuples: numpy's per-call overhead would dominate (a plan has ~10 segments).
    path = [tuple(point) for point in points.tolist()]
    holds_list, v_list, a_list = hold_times.tolist(), v_max.tolist(), a_max.tolist()
    knot_times: list[float] = []
    knot_states: list[tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = []
    waypoint_times = [0.0] * len(path)
    rest = (0.0, 0.0)
    clock, here = 0.0, path[0]

    def hold(index: int) -> None:
        nonlocal clock
        if holds_list[index] >= MIN_TIME_STEP:
            knot_times.append(clock)
            knot_states.append((here, rest, rest))
            clock += holds_list[index]

    stops = _stop_indices(path, holds_list, merge_collinear, set(slow))
    hold(stops[0])
    for first, last in zip(stops[:-1], stops[1:]):
        if math.dist(path[last], here) > ZERO_LENGTH_TOLERANCE:
            speed_limit = [min(v, slow[last]) for v in v_list] if last in slow else v_list
            profile = _Profile.fastest(here, path[last], speed_limit, a_list)
            for start_time, distance, speed, acceleration in profile.phases():
                knot_times.append(clock + start_time)
                knot_states.append((profile.point_at(distance), profile.along(speed), profile.along(acceleration)))
            (sx, sy), (ux, uy) = profile.start, profile.direction
            for k in range(first + 1, last):
                distance = min(max((path[k][0] - sx) * ux + (path[k][1] - sy) * uy, 0.0), profile.length)
                waypoint_times[k] = clock + profile.time_at(distance)
            clock, here = clock + profile.duration, path[last]
        else:
            waypoint_times[first + 1:last] = [clock] * (last - first - 1)
        waypoint_times[last] = clock
        hold(last)
    knot_times.append(clock)
    knot_states.append((here, rest, rest))
    return _sampled_trajectory(np.array(knot_times), knot_states, np.array(waypoint_times), sample_period)


def subdivided(points: NDArray[np.float64], steps: NDArray[np.intp]) -> NDArray[np.float64]:
    """Ascending ``points`` with gap ``k`` divided into ``steps[k]`` equal steps (the points kept; one expression)."""
    within = np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps)
    return np.append(np.repeat(points[:-1], steps) + within * np.repeat(np.diff(points) / steps, steps), points[-1])


def _sampled_trajectory(
    knot_times: NDArray[np.float64],
    knot_states: list[tuple[tuple[float, float], tuple[float, float], tuple[float, float]]],
    waypoint_times: NDArray[np.float64],
    sample_period: float,
) -> JointTrajectory:
    """Sample the knot profile at every knot, every waypoint time and at most ``sample_period`` apart.

    Every sample lies in a gap between two anchors (knots and waypoint times), so the knot in effect at a
    sample is the one at its gap's start: looked up once per gap, not per sample as :func:`_evaluate_piecewise` does.
    """
    positions, velocities, accelerations = (np.array(column, dtype=float) for column in zip(*knot_states))
    extra = waypoint_times[np.min(np.abs(waypoint_times[:, None] - knot_times[None, :]), axis=1) > MIN_TIME_STEP]
    anchors = np.unique(np.concatenate([knot_times, extra]))
    steps = np.maximum(1, np.ceil(np.diff(anchors) / sample_period - 1e-9)).astype(int)
    times = subdivided(anchors, steps)
    gap_knots = np.searchsorted(knot_times, anchors[:-1], side="right") - 1
    index = np.append(np.repeat(gap_knots, steps), len(knot_times) - 1)
    pos, vel, acc = _from_knots(knot_times, positions, velocities, accelerations, index, times)
    return JointTrajectory(times=times, positions=pos, velocities=vel, accelerations=acc,
                           waypoint_times=waypoint_times)


def stop_on_path(trajectory: JointTrajectory, elapsed: float, measured: Sequence[float],
               max_acceleration: Sequence[float]) -> tuple[float, np.ndarray]:
    """(time, position) of a stop ``elapsed`` s into ``trajectory``: where the palms come to rest, and when.

    What a cancel sends: one point at rest, played by the driver from the palms' current motion.

    From the trajectory's velocity at ``elapsed`` the palms decelerate at a constant rate, at most
    :data:`STOP_DECELERATION` of ``max_acceleration``, over :data:`STOP_MIN_DURATION` at least, unless the trajectory
    comes to rest sooner: then they stop where it does, decelerating no faster than it would. The profile
    moves along a straight line between its rests, so the stop stays on its path; the cubic spline from the
    palms' position and velocity to the point at rest (what the driver and a joint_trajectory_controller play)
    is this deceleration, no reversal. Where the trajectory is at rest at ``elapsed`` (a settle pause, its
    end) the palms stop at the ``measured`` joints. Moving, the measured joints are not where the stop goes:
    they lag the palms, which turned back to them.
    """
    position, velocity = (values[0] for values in trajectory.sample([elapsed])[:2])
    speed = float(np.linalg.norm(velocity))
    if speed == 0.0:
        return STOP_MIN_DURATION, np.array(measured, dtype=float)
    deceleration = STOP_DECELERATION * np.asarray(max_acceleration, dtype=float)
    duration = max(float(np.max(np.abs(velocity) / deceleration)), STOP_MIN_DURATION)
    resting = np.flatnonzero(~np.any(trajectory.velocities, axis=1) & (trajectory.times > elapsed))
    ahead = float(np.linalg.norm(trajectory.positions[resting[0]] - position)) if resting.size else 0.0
    duration = min(duration, 2.0 * ahead / speed)      # (the trajectory comes to rest there at most as fast)
    return duration, position + 0.5 * duration * velocity
