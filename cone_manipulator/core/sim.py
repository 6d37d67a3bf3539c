"""The simulated rig: two kinematic palms holding a dynamic polygon, in pymunk 7.

The world frame is the model's (see docs/cone-model.md): the hinge at the
origin, gravity ``GRAVITY`` along -y. Each palm is a kinematic body of its own
whose origin is the hinge, carrying one segment of length ``palm_length``;
the segment is shifted outwards by its radius so that its contact surface
lies on the model's palm line. The palm angles follow from the joint values
(phi, beta) through :mod:`conventions` (``palm_direction`` rotated by beta).
Every step each palm is driven by velocity, ``angular_velocity = (target -
angle) / dt``, so it lands on its target without being teleported (only the
``place_*`` methods set the scene directly). The part is a dynamic convex
polygon, its hull relative to the CG (so the body's origin is the CG and its
angle is the model's theta), elasticity 0, friction mu against the palms
(palms 1.0, part mu: pymunk multiplies the two).

Numerical choices, for parts of a few centimetres (scale ``part.radius``,
the largest CG-to-vertex distance). Measured on 284 pure-tilt transitions
of three library parts (frictionless, tilting 0.01 rad past the model's
boundary) and 1158 placements in stable states:

- ``dt = 1/600 s``: a falling part (up to ~0.5 m/s after a centimetre's
  fall) moves under 1 mm per step; halving dt changed no transition outcome
  with a clearly positive energy margin; one rig runs about 130x real time
  with the default 3 substeps per step (below).
- ``iterations = 30``: 10, 30 and 60 gave the same transition outcomes; the
  median orientation error at rest fell from 8e-5 rad (10) to 5e-5 (30) and
  2e-5 (60), so 30 is the compromise.
- ``collision_slop = 1e-3 * part.radius`` (pymunk's default of 0.1 m would be
  several part sizes): the overlap tolerated at rest, hence the contact
  error, is a few hundredths of a millimetre (CG within 0.4 % of the radius
  of the model's rest pose); ten times more slop more than doubled the
  orientation error.
- Segment radius ``0.02 * part.radius``: thin next to the part; it rounds the
  palm ends, and the part, being far larger, cannot tunnel through it.
- Joint rate limits: each joint moves at most its own limit
  (``joint_speed_limits``, [hinge, tilt]) times ``dt`` per step; the
  default, ``DEFAULT_MAX_JOINT_SPEED`` = 0.5 rad/s for both, is the
  planner's default joint speed (``PlannerSettings.max_velocity``), so the
  rig follows the planner's trajectories without lag (set them from the
  planner's settings when they differ). Each step of ``dt`` is split into
  ``substeps = ceil(3 * max_joint_speed * dt / SLOP_FRACTION)`` pymunk steps,
  ``max_joint_speed`` being the larger limit
  (3 at the default: 1800 Hz physics), so that at the rate limit a palm
  point within three part radii of the hinge (where a resting part touches
  it) moves at most one slop per pymunk step (contacts appear only once
  shapes overlap). That holds for one joint moving alone: a palm turns at the
  tilt's speed plus half the hinge's, so with both at their limits (0.75 rad/s
  at the default) a palm point moves up to 1.5 times as far per pymunk step
  (1.25 slops at the default; measured while opening and tilting at once:
  contact penetration up to 1.7e-3 part radii, 0.8e-3 with 4 substeps, the
  same rest states). Neither depends on the part's size. The palms' angular
  velocity is set once per step and is constant over its substeps, so they
  still land exactly on each step's target.
- Mass from ``part.area`` times an areal density; the moment of inertia is
  pymunk's ``moment_for_poly`` of the HULL about the CG with that mass (an
  approximation for a non-convex part; the quasi-static model has no
  inertia in it).

Known difference from the quasi-static model: a frictionless fall that ends
on a nearly horizontal palm (close to the catch limit) keeps its kinetic
energy as sliding along that palm and may slide off its far end (a drop),
although the model's energy margin is positive.

pymunk never lets a body touching a kinematic body sleep, so rest is
detected by thresholds: the palms still, the CG speed and the angular speed
times ``part.radius`` below ``rest_speed``, held for ``rest_hold`` seconds.
The part has **dropped** (latched) once its CG is more than ``part.radius``
below the hinge or farther than ``palm_length + part.radius`` from it: a part
caught by the cone rests with its CG above the hinge, inside the palms' reach.

Runs are deterministic: the same calls on a rig give bitwise the same
results (each ``place_*`` builds a fresh pymunk space, so no contact cache
survives from earlier runs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np
import pymunk
from numpy.typing import ArrayLike, NDArray

from . import mechanics
from .conventions import (GRAVITY, Palm, StateId, flat_palm_beta, flush_theta, palm_direction, palm_normal, rotation,
                          wrap_angle)
from .part import Part

#: Default time step, s.
DEFAULT_DT = 1.0 / 600.0
#: Default solver iterations per step.
DEFAULT_ITERATIONS = 30
#: collision_slop as a fraction of ``part.radius``.
SLOP_FRACTION = 1e-3
#: Palm segment radius as a fraction of ``part.radius``.
SEGMENT_RADIUS_FRACTION = 0.02
#: Default areal density of the part, kg/m^2 (about a 4 mm aluminium plate).
DEFAULT_AREAL_DENSITY = 10.0
#: Time the rest thresholds must hold before the part counts as at rest, s.
DEFAULT_REST_HOLD = 0.5
#: Default rest speed threshold as a fraction of ``part.radius`` per second.
REST_SPEED_FRACTION = 0.02
#: Default contact tolerance (vertex to palm line) as a fraction of ``part.radius``.
CONTACT_TOLERANCE_FRACTION = 5e-3
#: At the rate limit, a palm point this many part radii from the hinge moves at most one slop per pymunk step.
RATE_LIMIT_REACH = 3.0
#: Default joint rate limit, rad/s: the planner's default joint speed.
DEFAULT_MAX_JOINT_SPEED = 0.5
#: A part whose orientation and CG are this close (rad; fraction of its radius) to a state's model rest pose is in
#: that state (:func:`pose_state`).
POSE_ANGLE_TOLERANCE = 0.01
POSE_DISTANCE_FRACTION = 0.02


class JointTrajectoryLike(Protocol):
    """A joint trajectory: sample times and [hinge, tilt] = (phi, beta) positions."""

    @property
    def times(self) -> NDArray[np.float64]:
        """Sample times, s, shape (T,), strictly increasing."""
        ...

    @property
    def positions(self) -> NDArray[np.float64]:
        """Joint positions [phi, beta], rad, shape (T, 2)."""
        ...


@dataclass(frozen=True)
class VertexContact:
    """A hull vertex on a palm: within the contact tolerance of its line and within its length."""

    vertex_index: int
    palm: Palm
    s: float
    distance: float  #: signed distance from the palm line, positive inside the cone, m


@dataclass(frozen=True)
class RigObservation:
    """What the rig's sensors see after a step.

    ``contact_state`` is the state the contact geometry shows right now (one
    hull edge flush on exactly one palm: a three-point contact, or the edge
    contact of the flat-palm start; with edges flush on both palms, the state
    whose model rest pose the part is in), whether or not the part is moving;
    ``state`` is the same only once the part is at rest.
    """

    sim_time: float
    x: float
    y: float
    theta: float
    velocity: tuple[float, float]
    angular_velocity: float
    phi: float
    beta: float
    phi_velocity: float
    beta_velocity: float
    contacts: tuple[VertexContact, ...]
    contact_state: StateId | None
    at_rest: bool
    dropped: bool

    @property
    def state(self) -> StateId | None:
        """The rest state (edge and palm) when at rest in an edge contact, else None."""
        return self.contact_state if self.at_rest and not self.dropped else None

    def touching(self, palm: Palm) -> tuple[int, ...]:
        """Indices of the hull vertices touching ``palm``."""
        return tuple(c.vertex_index for c in self.contacts if c.palm is palm)


def _to_world(beta: ArrayLike, cone_vectors: NDArray) -> NDArray:
    """Cone-frame vectors (..., 2) rotated by beta into the world frame."""
    return np.einsum("...ij,...j->...i", rotation(beta), cone_vectors)


def _check_phi(phi: ArrayLike) -> None:
    phi = np.asarray(phi, dtype=float)
    if not np.all(np.isfinite(phi)) or np.any(phi <= 0.0) or np.any(phi >= math.pi):
        raise ValueError(f"the hinge angle phi must lie in (0, pi), got {np.min(phi):.6g}..{np.max(phi):.6g}")


def pose_state(part: Part, phi: float, beta: float, x: float, y: float, theta: float) -> StateId | None:
    """The state whose model rest pose at (phi, beta) has the part's orientation ``theta`` and CG (x, y), if any.

    Within :data:`POSE_ANGLE_TOLERANCE` and :data:`POSE_DISTANCE_FRACTION` of the part's radius; the nearest
    in orientation when several do, the first in :func:`mechanics.all_states` order on a tie (two edges
    flush on both palms: the two states are one pose).
    """
    nearest, nearest_error = None, POSE_ANGLE_TOLERANCE
    for state in mechanics.all_states(part):
        pose = mechanics.rest_pose(part, state, phi, beta)
        error = abs(math.remainder(theta - pose.theta, 2.0 * math.pi))
        nearer = error < nearest_error or (nearest is None and error <= nearest_error)
        if nearer and math.dist((x, y), pose.cg_world) <= POSE_DISTANCE_FRACTION * part.radius:
            nearest, nearest_error = state, error
    return nearest


class ConeRig:
    """Two palms hinged at the world origin holding one part, simulated with pymunk.

    Args:
        part: the part.
        mu: Coulomb friction between the part and the palms (>= 0).
        palm_length: length of each palm from the hinge, m.
        dt: time step, s.
        iterations: pymunk solver iterations.
        areal_density: kg/m^2; the mass is ``part.area * areal_density``.
        max_joint_speed: rate limit, rad/s: one for both joints or [hinge, tilt] (default: see the module
            docstring).
        rest_speed: rest threshold for the CG speed and angular speed times ``part.radius``, m/s.
        rest_hold: how long the thresholds must hold, s.
        contact_tolerance: a vertex within this distance of a palm line (and on the palm) touches it, m.
    """

    def __init__(self, part: Part, mu: float, palm_length: float, dt: float = DEFAULT_DT,
                 iterations: int = DEFAULT_ITERATIONS, areal_density: float = DEFAULT_AREAL_DENSITY,
                 max_joint_speed: float | Sequence[float] | None = None, rest_speed: float | None = None,
                 rest_hold: float = DEFAULT_REST_HOLD, contact_tolerance: float | None = None) -> None:
        for name, value in (("palm_length", palm_length), ("dt", dt), ("areal_density", areal_density),
                            ("rest_speed", rest_speed), ("contact_tolerance", contact_tolerance)):
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite positive number, got {value!r}")
        for name, value in (("mu", mu), ("rest_hold", rest_hold)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (np.ndim(iterations) == 0 and float(iterations).is_integer() and iterations >= 1):
            raise ValueError(f"iterations must be a whole number >= 1, got {iterations!r}")
        self.part = part
        self.mu = float(mu)
        self.palm_length = float(palm_length)
        self.dt = float(dt)
        self.iterations = int(iterations)
        self.areal_density = float(areal_density)
        scale = part.radius
        self.collision_slop = SLOP_FRACTION * scale
        self.segment_radius = SEGMENT_RADIUS_FRACTION * scale
        self.joint_speed_limits = DEFAULT_MAX_JOINT_SPEED if max_joint_speed is None else max_joint_speed
        self.rest_speed = REST_SPEED_FRACTION * scale if rest_speed is None else float(rest_speed)
        self.rest_hold = float(rest_hold)
        self.contact_tolerance = CONTACT_TOLERANCE_FRACTION * scale if contact_tolerance is None \
            else float(contact_tolerance)
        self._drop_depth = scale
        self._reach_squared = (self.palm_length + scale) ** 2
        self._rest_hold_steps = max(1, round(self.rest_hold / self.dt))
        self._space: pymunk.Space | None = None  # built by the first placement

    @property
    def joint_speed_limits(self) -> tuple[float, float]:
        """Rate limits (hinge, tilt), rad/s; set one number for both or a pair (also sets :attr:`substeps`)."""
        return self._joint_speed_limits

    @joint_speed_limits.setter
    def joint_speed_limits(self, value: float | Sequence[float]) -> None:
        limits = (value, value) if np.ndim(value) == 0 else tuple(value)
        if len(limits) != 2 or not all(math.isfinite(v) and v > 0.0 for v in limits):
            raise ValueError(f"the joint speed limits must be one or two (hinge, tilt) finite positive numbers, "
                             f"got {value!r}")
        self._joint_speed_limits = (float(limits[0]), float(limits[1]))
        self._max_steps = np.array(self._joint_speed_limits) * self.dt
        per_step_motion = RATE_LIMIT_REACH * self.max_joint_speed * self.dt  # in part radii
        self.substeps = max(1, math.ceil(per_step_motion / SLOP_FRACTION - 1e-9))

    @property
    def max_joint_speed(self) -> float:
        """The larger of the two joint rate limits, rad/s; setting it sets both limits to it."""
        return max(self._joint_speed_limits)

    @max_joint_speed.setter
    def max_joint_speed(self, value: float) -> None:
        if np.ndim(value) != 0:
            raise ValueError(f"max_joint_speed is one number (set joint_speed_limits for one per joint), got {value!r}")
        self.joint_speed_limits = value

    def _steps_to_cover(self, change: NDArray) -> int:
        """The number of steps a joint move of ``change`` (2,) takes at the rate limits."""
        return math.ceil(float(np.max(np.abs(change) / self._max_steps)) - 1e-9)

    # ----------------------------------------------------------------- scene set-up

    def _build_space(self) -> None:
        """A fresh pymunk space with the two palms and the part (no contact history)."""
        space = pymunk.Space()
        space.gravity = (0.0, -GRAVITY)
        space.iterations = self.iterations
        space.collision_slop = self.collision_slop
        self._palm_bodies: dict[Palm, pymunk.Body] = {}
        radius = self.segment_radius
        for palm in Palm:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            # Local +x runs along the palm; shift the segment against the inward normal's local y sign.
            along, inward = palm_direction(0.5 * math.pi, palm), palm_normal(0.5 * math.pi, palm)
            inward_local_y = float(along[0] * inward[1] - along[1] * inward[0])
            offset = -math.copysign(radius, inward_local_y)
            segment = pymunk.Segment(body, (0.0, offset), (self.palm_length, offset), radius)
            segment.friction = 1.0
            segment.elasticity = 0.0
            space.add(body, segment)
            self._palm_bodies[palm] = body
        mass = self.part.area * self.areal_density
        vertices = [tuple(map(float, v)) for v in self.part.hull_from_cg]
        self._body = pymunk.Body(mass, pymunk.moment_for_poly(mass, vertices))
        shape = pymunk.Poly(self._body, vertices)
        shape.friction = self.mu
        shape.elasticity = 0.0
        space.add(self._body, shape)
        self._space = space
        self._steps = 0
        self._last_motion_step = 0
        self._dropped = False
        self._clear_schedule()

    def _clear_schedule(self) -> None:
        self._schedule_phi: list[float] = []
        self._schedule_beta: list[float] = []
        self._schedule_angles: dict[Palm, list[float]] = {palm: [] for palm in Palm}
        self._cursor = 0

    def _palm_angles(self, phi: ArrayLike, beta: ArrayLike) -> dict[Palm, NDArray]:
        """World angles of the palms' local +x axes, continuous from the bodies' current angles."""
        angles = {}
        for palm in Palm:
            direction = _to_world(beta, palm_direction(phi, palm))
            raw = np.atleast_1d(np.arctan2(direction[..., 1], direction[..., 0]))
            unwrapped = np.unwrap(np.concatenate([[self._palm_bodies[palm].angle], raw]))[1:]
            angles[palm] = unwrapped
        return angles

    def _set_joints(self, phi: float, beta: float) -> None:
        """Put the palms at (phi, beta) directly (scene set-up only) and stop them."""
        _check_phi(phi)
        self._phi = self._previous_phi = float(phi)
        self._beta = self._previous_beta = float(beta)
        for palm, angle in self._palm_angles(phi, beta).items():
            body = self._palm_bodies[palm]
            body.angle = float(angle[0])
            body.angular_velocity = 0.0
            self._space.reindex_shapes_for_body(body)
        self._clear_schedule()
        self._targets = {palm: self._palm_bodies[palm].angle for palm in Palm}

    def _place_part(self, cg_world: NDArray, theta: float) -> None:
        body = self._body
        body.position = (float(cg_world[0]), float(cg_world[1]))
        body.angle = float(theta)
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        self._space.reindex_shapes_for_body(body)

    def place_in_state(self, state: StateId, phi: float, beta: float) -> None:
        """Start a new run: the cone at (phi, beta), the part in ``state``'s flush pose (``mechanics.rest_pose``).

        The pose is placed whether or not the model calls it stable.
        """
        if not math.isfinite(beta):
            raise ValueError(f"the tilt beta must be finite, got {beta!r}")
        pose = mechanics.rest_pose(self.part, state, phi, beta)
        self._build_space()
        self._set_joints(phi, beta)
        self._place_part(np.asarray(pose.cg_world, dtype=float), float(pose.theta))

    def place_on_flat_palm(self, palm: Palm, edge_index: int, position: float, phi: float) -> None:
        """Start a new run as in the paper: ``palm`` horizontal, the part lying flush on it on one edge.

        Args:
            palm: the horizontal palm (beta = ``flat_palm_beta(phi, palm)``).
            edge_index: the hull edge lying on the palm.
            position: palm coordinate s of the CG's orthogonal projection onto the palm, m.
            phi: the cone opening.

        Raises:
            ValueError: the edge would overhang the palm, the CG's projection is not strictly
                inside the edge (the part would tip), or the part would touch the other palm.
        """
        palm = Palm.parse(palm)
        if not 0 <= edge_index < self.part.vertex_count:
            raise ValueError(f"edge_index must be in 0..{self.part.vertex_count - 1}, got {edge_index}")
        _check_phi(phi)
        beta = float(flat_palm_beta(phi, palm))
        edge = self.part.edges[edge_index]
        theta = float(flush_theta(edge.normal_angle, palm, phi, beta))
        outward = np.array([math.cos(edge.normal_angle), math.sin(edge.normal_angle)])
        height = float(self.part.hull_from_cg[edge_index] @ outward)  # CG to the edge's line
        along = _to_world(beta, palm_direction(phi, palm))
        inward = _to_world(beta, palm_normal(phi, palm))
        cg_world = position * along + height * inward
        vertices = cg_world + self.part.hull_from_cg @ rotation(theta).T
        s_edge = sorted(float(vertices[i % self.part.vertex_count] @ along) for i in (edge_index, edge_index + 1))
        if s_edge[0] < 0.0 or s_edge[1] > self.palm_length:
            raise ValueError(f"edge {edge_index} would span s = {s_edge[0]:.4g}..{s_edge[1]:.4g} m, "
                             f"off the palm [0, {self.palm_length}]")
        if not s_edge[0] < position < s_edge[1]:
            raise ValueError(f"the CG's projection s = {position:.4g} m is not inside edge {edge_index} "
                             f"(s = {s_edge[0]:.4g}..{s_edge[1]:.4g} m): the part would tip over")
        other_inward = _to_world(beta, palm_normal(phi, palm.other))
        clearance = float(np.min(vertices @ other_inward))
        if clearance <= self.contact_tolerance:
            raise ValueError(f"at s = {position:.4g} m the part would touch or cross the {palm.other.label} palm "
                             f"(clearance {clearance:.3g} m); move it farther from the hinge")
        self._build_space()
        self._set_joints(phi, beta)
        self._place_part(cg_world, theta)

    # ----------------------------------------------------------------- commanding

    def command(self, phi: float, beta: float) -> None:
        """Stream one setpoint: the joints move toward it in a straight line, within each joint's rate limit."""
        self._require_scene()
        _check_phi(phi)
        if not math.isfinite(beta):
            raise ValueError(f"the tilt beta must be finite, got {beta!r}")
        steps = self._steps_to_cover(np.array([phi - self._phi, beta - self._beta]))
        if steps == 0:
            self._clear_schedule()
            return
        fraction = np.arange(1, steps + 1) / steps
        self._load_schedule(self._phi + fraction * (phi - self._phi), self._beta + fraction * (beta - self._beta))

    def follow(self, trajectory: JointTrajectoryLike) -> int:
        """Load a trajectory to be played from the next step; returns the number of steps it takes.

        The trajectory's time ``times[0]`` is now; sample k (after k steps) is its
        linear interpolation at ``times[0] + k * dt``. Faster than a joint's rate limit,
        the joints lag and catch up with the last point at the limit. Call
        :meth:`step` to play it (a later ``command`` or ``follow`` replaces it).
        """
        self._require_scene()
        times = np.asarray(trajectory.times, dtype=float)
        positions = np.asarray(trajectory.positions, dtype=float)
        if times.ndim != 1 or positions.shape != (len(times), 2) or len(times) == 0:
            raise ValueError(f"a trajectory needs times (T,) and positions (T, 2), got {times.shape} "
                             f"and {positions.shape}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
            raise ValueError("trajectory times and positions must be finite")
        if np.any(np.diff(times) <= 0.0):
            raise ValueError("trajectory times must be strictly increasing")
        _check_phi(positions[:, 0])
        count = math.ceil((times[-1] - times[0]) / self.dt - 1e-9)
        sample_times = np.minimum(times[0] + self.dt * np.arange(1, count + 1), times[-1])
        targets = np.stack([np.interp(sample_times, times, positions[:, j]) for j in range(2)], -1)
        current = np.array([self._phi, self._beta])
        path = self._rate_limited(current, targets)
        end = path[-1] if len(path) else current
        catch_up = self._steps_to_cover(positions[-1] - end)
        if catch_up > 0:
            fraction = np.arange(1, catch_up + 1)[:, None] / catch_up
            path = np.concatenate([path, end + fraction * (positions[-1] - end)], 0)
        self._load_schedule(path[:, 0], path[:, 1])
        return len(path)

    def _rate_limited(self, start: NDArray, targets: NDArray) -> NDArray:
        """Joint path tracking ``targets`` (K, 2) from ``start`` with at most each joint's rate limit per step."""
        max_step = self._max_steps
        steps = np.diff(np.concatenate([start[None], targets]), axis=0)
        if len(targets) == 0 or np.all(np.abs(steps) <= max_step * (1.0 + 1e-9)):
            return targets
        path = np.empty_like(targets)
        current = start.copy()
        for k, target in enumerate(targets):
            current = current + np.clip(target - current, -max_step, max_step)
            path[k] = current
        return path

    def _load_schedule(self, phis: NDArray, betas: NDArray) -> None:
        _check_phi(phis)
        angles = self._palm_angles(phis, betas)
        self._schedule_phi = np.asarray(phis, dtype=float).tolist()
        self._schedule_beta = np.asarray(betas, dtype=float).tolist()
        self._schedule_angles = {palm: angles[palm].tolist() for palm in Palm}
        self._cursor = 0

    # ----------------------------------------------------------------- running

    @property
    def sim_time(self) -> float:
        """Simulated time since the last placement, s."""
        return self._steps * self.dt

    @property
    def joints(self) -> tuple[float, float]:
        """Current joint values (phi, beta), rad."""
        return self._phi, self._beta

    @property
    def at_rest(self) -> bool:
        """True when the palms and the part have been still for ``rest_hold`` seconds."""
        return not self._dropped and self._steps - self._last_motion_step >= self._rest_hold_steps

    @property
    def dropped(self) -> bool:
        """True once the part has left the palms (latched until the next placement)."""
        return self._dropped

    def step(self, n: int = 1) -> None:
        """Advance the simulation by ``n`` steps of ``dt``."""
        if int(n) != n or n < 0:
            raise ValueError(f"the number of steps must be a whole number >= 0, got {n!r}")
        self._run(int(n), stop_at_rest=False)

    def run_until_rest(self, timeout: float) -> RigObservation:
        """Step until the part is at rest or has dropped, or ``timeout`` simulated seconds (>= 0) passed."""
        if not (math.isfinite(timeout) and timeout >= 0.0):
            raise ValueError(f"the timeout must be a finite number of seconds >= 0, got {timeout!r}")
        self._run(math.ceil(timeout / self.dt - 1e-9), stop_at_rest=True)
        return self.observe()

    def _run(self, n: int, stop_at_rest: bool) -> None:
        """The step loop (kept flat: it is the rig's hot path)."""
        self._require_scene()
        space, body, dt = self._space, self._body, self.dt
        substeps = self.substeps
        substep = dt / substeps
        left, right = self._palm_bodies[Palm.LEFT], self._palm_bodies[Palm.RIGHT]
        schedule_phi, schedule_beta = self._schedule_phi, self._schedule_beta
        schedule_left, schedule_right = self._schedule_angles[Palm.LEFT], self._schedule_angles[Palm.RIGHT]
        target_left, target_right = self._targets[Palm.LEFT], self._targets[Palm.RIGHT]
        length = len(schedule_phi)
        rest_speed = self.rest_speed
        rest_speed_squared = rest_speed * rest_speed
        rest_omega = rest_speed / self.part.radius
        drop_depth, reach_squared = self._drop_depth, self._reach_squared
        for _ in range(n):
            cursor = self._cursor
            self._previous_phi, self._previous_beta = self._phi, self._beta
            moving = cursor < length
            if moving:
                self._phi, self._beta = schedule_phi[cursor], schedule_beta[cursor]
                target_left, target_right = schedule_left[cursor], schedule_right[cursor]
                self._cursor = cursor + 1
            left.angular_velocity = (target_left - left.angle) / dt
            right.angular_velocity = (target_right - right.angle) / dt
            for _ in range(substeps):
                space.step(substep)
            self._steps += 1
            velocity = body.velocity
            if moving or velocity.x * velocity.x + velocity.y * velocity.y > rest_speed_squared \
                    or abs(body.angular_velocity) > rest_omega:
                self._last_motion_step = self._steps
            if not self._dropped:
                position = body.position
                if position.y < -drop_depth or position.x * position.x + position.y * position.y > reach_squared:
                    self._dropped = True
            if stop_at_rest and (self._dropped or self._steps - self._last_motion_step >= self._rest_hold_steps):
                break
        self._targets = {Palm.LEFT: target_left, Palm.RIGHT: target_right}

    # ----------------------------------------------------------------- sensing

    def palm_world_angle(self, palm: Palm) -> float:
        """World angle of the palm body (its direction from the hinge), rad, unwrapped."""
        self._require_scene()
        return self._palm_bodies[Palm.parse(palm)].angle

    def _require_scene(self) -> None:
        if self._space is None:
            raise RuntimeError("place the part first (place_in_state or place_on_flat_palm)")

    def observe(self) -> RigObservation:
        """The part's pose and velocity, its contacts, its rest state and the joint state."""
        self._require_scene()
        body = self._body
        position = np.array(body.position)
        theta = float(body.angle)
        vertices = position + self.part.hull_from_cg @ rotation(theta).T
        contacts = []
        tol = self.contact_tolerance
        for palm in Palm:
            along = _to_world(self._beta, palm_direction(self._phi, palm))
            inward = _to_world(self._beta, palm_normal(self._phi, palm))
            distance, s = vertices @ inward, vertices @ along
            on_palm = (np.abs(distance) <= tol) & (s >= -tol) & (s <= self.palm_length + tol)
            contacts += [VertexContact(int(i), palm, float(s[i]), float(distance[i])) for i in np.flatnonzero(on_palm)]
        velocity = body.velocity
        return RigObservation(
            sim_time=self.sim_time, x=float(position[0]), y=float(position[1]), theta=float(wrap_angle(theta)),
            velocity=(float(velocity.x), float(velocity.y)), angular_velocity=float(body.angular_velocity),
            phi=self._phi, beta=self._beta,
            phi_velocity=(self._phi - self._previous_phi) / self.dt,
            beta_velocity=(self._beta - self._previous_beta) / self.dt,
            contacts=tuple(contacts),
            contact_state=self._contact_state(contacts, float(position[0]), float(position[1]),
                                              float(wrap_angle(theta))),
            at_rest=self.at_rest, dropped=self._dropped)

    def _contact_state(self, contacts: list[VertexContact], x: float, y: float, theta: float) -> StateId | None:
        """The edge flush on exactly one palm (both its end vertices touching), if there is one.

        With edges flush on both palms (a vertex in the hinge, the opening about the part's angle there),
        the state whose model rest pose the part is in (:func:`pose_state`), if any.
        """
        count = self.part.vertex_count
        flush: list[tuple[float, int, Palm]] = []
        for palm in Palm:
            depth = {c.vertex_index: abs(c.distance) for c in contacts if c.palm is palm}
            flush += [(depth[i] + depth[(i + 1) % count], i, palm) for i in range(count)
                      if i in depth and (i + 1) % count in depth]
        if not flush:
            return None
        if len({palm for _, _, palm in flush}) > 1:
            return pose_state(self.part, self._phi, self._beta, x, y, theta)
        _, edge_index, palm = min(flush)
        return mechanics.state_id(self.part, edge_index, palm)
