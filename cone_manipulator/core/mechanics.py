"""Quasi-static, frictionless mechanics of a planar part in the two-palm cone.

Implements the model of ``docs/cone-model.md`` (conventions in :mod:`conventions`):

- placement: at cone-frame orientation psi the part is pushed into the cone until it
  touches both palm LINES (:func:`cg_position`, :func:`support_vertices`);
- the potential energy U(psi), the world height of the CG (:func:`potential_energy`);
- the candidate states, an edge flush on a palm (:func:`all_states`), their flush
  placement (:func:`rest_pose`) and the three stability conditions
  (:func:`check_state`, :func:`stable_states`, :func:`stable_beta_intervals`), with
  U's one-sided slopes at the flush orientation in closed form (:func:`flush_slopes`);
- the quasi-static fall from any orientation and its energy margin (:func:`fall`).

Closed forms used throughout. Let ``h(a) = max_i v_i . (cos a, sin a)`` be the support
function of the hull (v_i relative to the CG, part frame). The CG's distance from the
palm line P is ``d_P(psi) = h(theta_P)`` with ``theta_L = phi/2 + pi - psi`` and
``theta_R = -phi/2 - psi`` (the part-frame direction of the outward normal -n_P), and
``U = lam_L d_L + lam_R d_R`` with (lam_L, lam_R) the gravity weights. Between flush
orientations the touching vertices do not change, so U = A cos psi + B sin psi there:
a concave sinusoid (U > 0 when the part is caught), with a convex kink at each flush
orientation. Minima of U are therefore flush kinks and maxima have the value hypot(A, B).

At the flush orientation of edge k on palm P everything is written in the palm frame F
(x along u_P from the hinge, y along the inward normal n_P): the part's shape in F does
not depend on phi and the other palm is the ray at angle phi from the x axis, for either
palm. Per part these tables are computed once and cached (keyed by the Part object).

Double flush. At some openings (phi = pi/2 for a rectangle) an edge is flush on each palm
at one orientation (flush orientations within :data:`KINK_MERGE`): one placement, four
contacts, two names. The doc is silent on it, but states its conditions per name in terms
of U at the flush orientation and of every contact point, so both names meet them or
neither: :func:`check_state` gives both the same condition, :func:`stable_states` lists
both (in :func:`all_states` order) and a fall that ends there names the first of the two
in that order. U's one-sided slopes there take the other palm's contact separately on each
side of the kink (the other flush edge's vertex that stays in contact just below, and just
above), and condition 3 checks all four contacts. The shadows (:mod:`regions`) split phi
at these openings and are open sets: exactly at one, ``Shadow.contains`` holds a name only
where it is stable on both sides of it, so it can leave out names that :func:`check_state`
reports stable there (a line of measure zero), even both names of a placement where the
name changes across the opening (one name stable just below it, the other just above).
"""

from __future__ import annotations

import enum
import math
import weakref
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .conventions import (Palm, StateId, catch_limit, flush_psi, flush_psis, flush_theta, gravity_weights, is_caught,
                          palm_direction, palm_frames, palm_normal, rotation, world_up_in_cone, wrap_angle)
from .part import Part

TWO_PI = 2.0 * math.pi

#: A start orientation within this of a flush orientation (rad) is taken to be at that kink.
KINK_SNAP = 1e-9

#: Flush orientations closer than this (rad) are one kink (a double-flush placement).
KINK_MERGE = 1e-12

#: Distance (relative to the part's radius) within which a vertex counts as touching a palm line.
TOUCH_TOLERANCE = 1e-9

#: How far (relative to the size of a placement's arithmetic, :func:`_unsupported`) a contact may lie past
#: ``palm_length`` and still count as on the palm (condition 3 is ``s <= palm_length``). Rounding puts a contact
#: that lies exactly at the palm's end (a hull edge as long as the palm, flush with a vertex at the hinge: for
#: every phi in an interval) up to about 1e-15 of it either side, at random along a boundary.
PALM_END_TOLERANCE = 1e-12

#: Outcomes of :func:`fall`.
OUTCOME_REST = "rest"
OUTCOME_FALL = "fall"
OUTCOME_DROP = "drop"
OUTCOME_UNSUPPORTED = "unsupported"


class Condition(enum.Enum):
    """Result of checking a state: STABLE, or the first of the doc's conditions 1, 2, 3 that fails."""

    STABLE = 0
    NOT_CAUGHT = 1
    NOT_MINIMUM = 2
    OFF_PALM = 3


@dataclass(frozen=True)
class Contact:
    """A hull vertex touching a palm; ``s`` is its distance from the hinge along the palm (m)."""

    palm: Palm
    vertex_index: int
    point_cone: tuple[float, float]
    s: float


class FlushPlacement(NamedTuple):
    """Where a state's flush placement puts the part: palm coordinates of the CG and of the contacts.

    The other palm's contact is the vertex that stays on it just above the flush orientation;
    ``*_below`` is the one just below, the same vertex except at a double flush (then the two
    are the end vertices of the edge flush on the other palm).
    """

    s_cg: float              # CG's coordinate along the flush palm, m
    height: float            # CG's height above the flush palm, m
    s_first: float           # palm coordinate of the flush edge's vertex k
    s_second: float          # palm coordinate of the flush edge's vertex k+1
    s_other: float           # palm coordinate of the vertex on the other palm
    second_vertex: int       # index of vertex k+1
    other_vertex: int        # index of the vertex on the other palm
    s_other_below: float     # palm coordinate of the other palm's contact just below the flush orientation
    other_vertex_below: int  # its index


@dataclass(frozen=True)
class RestPose:
    """The flush placement of a state at (phi, beta): its edge on ``state.palm``, a vertex on the other.

    At a double flush (an edge flush on the other palm too) two vertices touch the other palm.

    Attributes:
        state: the state (edge, palm).
        phi, beta: the cone configuration.
        theta: world orientation of the part frame, in (-pi, pi].
        psi: cone-frame orientation (theta - beta), in (-pi, pi].

    ``placement``, ``cg_cone``, ``cg_world`` and ``contacts`` are derived on first use
    (so that :func:`stable_states` stays fast).
    """

    state: StateId
    phi: float
    beta: float
    theta: float
    psi: float
    part: Part = field(repr=False, compare=False)

    @cached_property
    def placement(self) -> FlushPlacement:
        """Palm coordinates of the CG and the contacts, and the contact vertices."""
        placement = flush_placements(self.part, self.state, self.phi)
        return FlushPlacement(*(float(v) for v in placement[:5]), int(placement.second_vertex),
                              int(placement.other_vertex), float(placement.s_other_below),
                              int(placement.other_vertex_below))

    @cached_property
    def cg_cone(self) -> tuple[float, float]:
        """CG position in the cone frame (hinge at the origin), m."""
        palm = self.state.palm
        placement = self.placement
        point = placement.s_cg * palm_direction(self.phi, palm) + placement.height * palm_normal(self.phi, palm)
        return float(point[0]), float(point[1])

    @cached_property
    def cg_world(self) -> tuple[float, float]:
        """CG position in the world frame (hinge at the origin), m."""
        point = rotation(self.beta) @ np.array(self.cg_cone)
        return float(point[0]), float(point[1])

    @cached_property
    def contacts(self) -> tuple[Contact, ...]:
        """The flush edge's end vertices k and k+1 on ``state.palm``, then the vertex on the other palm.

        At a double flush the other palm's second contact (``other_vertex_below``) comes last: four contacts.
        """
        palm, edge = self.state.palm, self.state.edge_index
        p = self.placement
        on_palm = palm_direction(self.phi, palm)
        on_other = palm_direction(self.phi, palm.other)

        def contact(which: Palm, vertex: int, s: float, direction: NDArray) -> Contact:
            return Contact(which, vertex, (float(s * direction[0]), float(s * direction[1])), s)

        contacts = (contact(palm, edge, p.s_first, on_palm), contact(palm, p.second_vertex, p.s_second, on_palm),
                    contact(palm.other, p.other_vertex, p.s_other, on_other))
        if p.other_vertex_below == p.other_vertex:
            return contacts
        return (*contacts, contact(palm.other, p.other_vertex_below, p.s_other_below, on_other))

    @property
    def max_palm_coordinate(self) -> float:
        """Largest palm coordinate s of the contacts (condition 3 is ``<= palm_length``), m."""
        p = self.placement
        return max(p.s_first, p.s_second, p.s_other, p.s_other_below)


@dataclass(frozen=True)
class StateCheck:
    """Result of :func:`check_state`: the first failing condition (or STABLE) and the flush pose."""

    condition: Condition
    pose: RestPose

    @property
    def stable(self) -> bool:
        """True when all three conditions hold."""
        return self.condition is Condition.STABLE


@dataclass(frozen=True)
class FallResult:
    """Quasi-static fall of a part released at rest (see :func:`fall`).

    Attributes:
        outcome: "rest", "fall", "drop" or "unsupported".
        target: the state the part ends in ("rest"/"fall"), else None.
        target_theta: world orientation in that state, else None.
        target_stable: the target satisfies all three conditions at (phi, beta) with the palm length.
        energy_margin: U(next local maximum beyond the target, in the fall direction) - U(start), m;
            for "rest" the depth of the well (the lower of its two maxima minus U); None otherwise.
        direction: +1 or -1, the sense of the rotation in psi (0 for rest, drop, unsupported).
        normalised_margin: energy_margin / part.radius (dimensionless), or None.
    """

    outcome: str
    target: StateId | None = None
    target_theta: float | None = None
    target_stable: bool = False
    energy_margin: float | None = None
    direction: int = 0
    normalised_margin: float | None = None


# ----------------------------------------------------------------------------------------------
# Per-part tables.

class _Geometry:
    """Phi-independent tables of one part, indexed by candidate c (left edges 0..N-1, then right).

    ``x_table[c, i]``, ``y_table[c, i]``: vertex i relative to the CG in the palm frame F of
    candidate c (x along the palm away from the hinge, y along the inward normal).
    """

    def __init__(self, part: Part) -> None:
        v = np.array(part.hull_from_cg, dtype=float)
        n = len(v)
        alpha = np.array(part.edge_normal_angles, dtype=float)
        self.vertices = v
        self.z = v[:, 0] + 1j * v[:, 1]    # complex vertices, for U's sinusoid segments
        self.count = n
        self.radius = part.radius
        self.alpha0 = float(alpha[0])
        # Normal angles measured from edge 0's, ascending in [0, 2pi) for a CCW hull.
        self.normal_offsets = np.mod(alpha - self.alpha0, TWO_PI)
        if np.any(np.diff(self.normal_offsets) <= 0.0):
            raise ValueError(f"part {part.name!r}: hull edge normals are not in counter-clockwise order")
        # The other palm's one-sided contacts (_flush): breaks KINK_MERGE either side of each normal offset, over
        # three turns (the directions in _flush need no mod), so that an odd count of breaks below a direction means
        # that an edge is flush there.
        turns = (self.normal_offsets + TWO_PI * np.arange(-1, 2)[:, None]).ravel()
        self.support_breaks = np.stack([turns - KINK_MERGE, turns + KINK_MERGE], -1).ravel()
        if np.any(np.diff(self.support_breaks) <= 0.0):
            raise ValueError(f"part {part.name!r}: two hull edge normals are within {2 * KINK_MERGE} rad")
        breaks_below = np.arange(len(self.support_breaks) + 1)
        # By the count of breaks below a direction: the support vertex just above and just below the flush
        # orientation (psi), and the length of the edge flush on the other palm (0 where there is none).
        self.support_above = breaks_below // 2 % n
        self.support_below = (breaks_below + 1) // 2 % n
        edge_length = np.hypot(*(np.roll(v, -1, axis=0) - v).T)
        self.flush_edge_length = np.where(breaks_below % 2 == 1, edge_length[self.support_above], 0.0)
        self.states: tuple[StateId, ...] = tuple(
            StateId(k, float(alpha[k]), palm) for palm in (Palm.LEFT, Palm.RIGHT) for k in range(n))
        edge = np.tile(np.arange(n), 2)
        self.edge = edge
        self.is_left = np.repeat([True, False], n)
        #: +1 on the right palm, -1 on the left: the other palm's outward normal, in the part
        #: frame, is at alpha + pi + sign*phi in the flush orientation.
        self.sign = np.where(self.is_left, -1.0, 1.0)
        alpha_c = alpha[edge]
        self.other_base = np.mod(alpha_c + math.pi - self.alpha0, TWO_PI)
        # The flush orientation is affine in phi (slope +-1/2, the paper's eq. 3); take it from
        # conventions.flush_psis once: psi_flush(phi) = psi_at_zero + psi_rate * phi.
        self.psi_at_zero = flush_psis(alpha_c, self.is_left, 0.0)
        at_one = flush_psis(alpha_c, self.is_left, 1.0)
        self.psi_rate = np.round(2.0 * wrap_angle(at_one - self.psi_at_zero)) / 2.0
        # So on one palm the kinks' cyclic order in psi is fixed (it does not depend on phi): each palm's
        # candidates sorted by psi_at_zero, for finding the kinks near an orientation (palm_kinks).
        by_palm = np.arange(2 * n).reshape(2, n)
        self.palm_order = np.take_along_axis(by_palm, self.psi_at_zero[by_palm].argsort(axis=1), axis=1)
        self.palm_psi_at_zero = self.psi_at_zero[self.palm_order]
        self.palm_rate = self.psi_rate[by_palm[:, 0]]
        normal = np.stack([np.cos(alpha_c), np.sin(alpha_c)], -1)
        tangent = np.stack([-normal[:, 1], normal[:, 0]], -1)
        self.x_table = self.sign[:, None] * (tangent @ v.T)
        self.y_table = -(normal @ v.T)
        rows = np.arange(2 * n)
        self.height = -self.y_table[rows, edge]                    # CG height above the flush palm
        self.x_first = self.x_table[rows, edge]                    # vertex k
        self.x_second = self.x_table[rows, (edge + 1) % n]         # vertex k+1
        self.x_flat = self.x_table.ravel()
        self.y_flat = self.y_table.ravel()
        self.depth_flat = (self.height[:, None] + self.y_table).ravel()   # vertex height above the flush palm
        self.row_offset = rows * n
        self.edge_zero = np.array([0, n])                           # edge 0's candidates (left, right)

    def support_offsets(self, direction_offset: NDArray) -> NDArray[np.intp]:
        """Support vertex for part-frame directions given as offsets from edge 0's normal.

        For a direction exactly on an edge normal it is the edge's start vertex (the
        support just below that direction).
        """
        return self.normal_offsets.searchsorted(np.mod(direction_offset, TWO_PI), side="left") % self.count

    def candidate(self, edge_index: int, palm: Palm | str) -> int:
        """Candidate index of (edge, palm)."""
        return int(edge_index) + (0 if Palm.parse(palm) is Palm.LEFT else self.count)


_GEOMETRY_CACHE: "weakref.WeakKeyDictionary[Part, _Geometry]" = weakref.WeakKeyDictionary()


def _geometry(part: Part) -> _Geometry:
    """The cached tables of ``part`` (keyed by the Part object itself, not its name)."""
    geometry = _GEOMETRY_CACHE.get(part)
    if geometry is None:
        geometry = _GEOMETRY_CACHE[part] = _Geometry(part)
    return geometry


class _Flush(NamedTuple):
    """Flush placements of candidates (arrays broadcast over candidates and phi).

    The other palm's contact is the one just above the flush orientation; ``*_below`` the one just
    below, the same except at a double flush (an edge flush on the other palm too, within
    KINK_MERGE), where the two are that edge's vertices.
    """

    other_vertex: NDArray          # index of the vertex on the other palm
    other_below: NDArray           # index of the other palm's contact just below the flush orientation
    s_cg: NDArray                  # CG's coordinate along the flush palm
    height: NDArray                # CG's height above the flush palm
    s_first: NDArray               # palm coordinate of edge vertex k
    s_second: NDArray              # palm coordinate of edge vertex k+1
    s_other: NDArray               # palm coordinate of the other contact
    s_other_below: NDArray         # palm coordinate of the other palm's contact just below
    slopes: tuple[NDArray, NDArray, NDArray, NDArray]
    depth_other: NDArray           # the other contact's height above the flush palm's line


def _trig(phi: ArrayLike) -> tuple:
    """cos(phi), sin(phi), 2 cos(phi/2), 2 sin(phi/2) (math for a scalar: this is the hot path)."""
    if np.ndim(phi) == 0:
        phi = float(phi)  # type: ignore[arg-type]
        return math.cos(phi), math.sin(phi), 2.0 * math.cos(0.5 * phi), 2.0 * math.sin(0.5 * phi)
    return np.cos(phi), np.sin(phi), 2.0 * np.cos(0.5 * phi), 2.0 * np.sin(0.5 * phi)


def _flush(geo: _Geometry, cand: ArrayLike | slice, phi: ArrayLike) -> _Flush:
    """Closed-form flush placement and one-sided slopes of candidates ``cand`` at opening ``phi``."""
    sign = geo.sign[cand]
    breaks_below, flat = _other_contact(geo, cand, sign, phi)
    x_o, depth = geo.x_flat[flat], geo.depth_flat[flat]
    trig = cos_phi, sin_phi, _, _ = _trig(phi)
    # The other palm is the ray (cos phi, sin phi) in F: a contact at height D above the flush palm is at
    # s = D / sin(phi) on it, and the CG at s_cg = D cot(phi) - x.
    s_cg = depth * (cos_phi / sin_phi) - x_o
    s_other = depth / sin_phi
    slopes, step = _contact_slopes(geo, cand, sign, breaks_below, x_o * cos_phi + geo.y_flat[flat] * sin_phi, trig)
    return _Flush(geo.support_above[breaks_below], geo.support_below[breaks_below], s_cg, geo.height[cand],
                  s_cg + geo.x_first[cand], s_cg + geo.x_second[cand], s_other, s_other - step, slopes, depth)


def _other_contact(geo: _Geometry, cand: ArrayLike | slice, sign: NDArray, phi: ArrayLike) -> tuple[NDArray, NDArray]:
    """(count of support breaks below, flat table index) of the other palm's contact of candidates at ``phi``."""
    # other_base + sign * phi is in (-pi, 3pi): within the breaks' three turns.
    breaks_below = geo.support_breaks.searchsorted(geo.other_base[cand] + sign * phi, side="right")
    return breaks_below, geo.row_offset[cand] + geo.support_above[breaks_below]


def _contact_slopes(geo: _Geometry, cand: ArrayLike | slice, sign: NDArray, breaks_below: NDArray,
                    along_other: NDArray, trig: tuple) -> tuple[tuple[NDArray, NDArray, NDArray, NDArray], NDArray]:
    """The one-sided slopes (a_left, b_left, a_right, b_right) and the double flush's step of the other contact.

    ``along_other`` is u_O . (other contact - CG), ``trig`` :func:`_trig` of the openings.
    """
    two_cos, two_sin = trig[2], trig[3]
    # At a double flush the contact just below is the other end of the edge flush on the other palm: further
    # along it by the edge's length on the right palm (vertex k+1 is the far one there), nearer on the left.
    step = sign * geo.flush_edge_length[breaks_below]
    # Vertex k+1 stays in contact just before the flush orientation, k just after.
    return (*_one_sided_slope(geo.x_second[cand], along_other - step, sign, two_cos, two_sin),
            *_one_sided_slope(geo.x_first[cand], along_other, sign, two_cos, two_sin)), step


def _one_sided_slope(x: NDArray, along_other: NDArray, sign: NDArray, two_cos: NDArray,
                     two_sin: NDArray) -> tuple[NDArray, NDArray]:
    """(a, b) of dU/dpsi = a sin(beta) + b cos(beta) on the side where the flush vertex at x stays in contact.

    ``a = (x + along_other) / (2 cos(phi/2))``, ``b = sign * (along_other - x) / (2 sin(phi/2))``.
    """
    return (x + along_other) / two_cos, sign * (along_other - x) / two_sin


def _slope_values(slopes: tuple[NDArray, ...], beta: ArrayLike) -> tuple[NDArray, NDArray]:
    """U's left and right psi-derivatives at the flush orientation at tilt beta (vectorised over beta)."""
    if np.ndim(beta) == 0:
        return _slopes_at(slopes, math.sin(beta), math.cos(beta))  # type: ignore[arg-type]
    return _slopes_at(slopes, np.sin(beta), np.cos(beta))


def _slopes_at(slopes: tuple[NDArray, ...], sin_beta: ArrayLike, cos_beta: ArrayLike) -> tuple[NDArray, NDArray]:
    """:func:`_slope_values` from sin(beta) and cos(beta)."""
    a_left, b_left, a_right, b_right = slopes
    return a_left * sin_beta + b_left * cos_beta, a_right * sin_beta + b_right * cos_beta


def _is_minimum(slopes: tuple[NDArray, ...], beta: ArrayLike) -> NDArray[np.bool_]:
    """Condition 2 from the flush slopes: left derivative < 0 < right derivative (vectorised over beta)."""
    left, right = _slope_values(slopes, beta)
    return (left < 0.0) & (right > 0.0)


def _on_palm(flush: _Flush, palm_length: float) -> NDArray[np.bool_] | bool:
    """Condition 3: every contact within the palm length (s >= 0 holds by construction)."""
    if math.isinf(palm_length):
        return True
    return np.maximum(np.maximum(flush.s_first, flush.s_second), np.maximum(flush.s_other, flush.s_other_below)) \
        <= palm_length


def _stable_at(geo: _Geometry, cand: ArrayLike, phi: ArrayLike, beta: ArrayLike,
               palm_length: float) -> NDArray[np.bool_]:
    """All three conditions for candidates ``cand`` at (phi, beta), elementwise (broadcast)."""
    flush = _flush(geo, cand, phi)
    return (np.abs(beta) < catch_limit(phi)) & _is_minimum(flush.slopes, beta) & _on_palm(flush, palm_length)


def _check_phi(phi: float) -> None:
    if not 0.0 < phi < math.pi:
        raise ValueError(f"cone opening phi must be in (0, pi), got {phi!r}")


def _flush_psis(geo: _Geometry, cands: NDArray[np.intp] | slice, phi: float) -> NDArray[np.float64]:
    """Flush orientations psi of candidates, in (-pi, pi] (:func:`conventions.flush_psi`, all at once)."""
    return wrap_angle(geo.psi_at_zero[cands] + geo.psi_rate[cands] * phi)


def palm_kinks(part: Part, phi: ArrayLike, psi: ArrayLike, steps: ArrayLike) -> NDArray[np.intp]:
    """Candidates (indices into :func:`all_states`) of the flush kinks about orientations ``psi``: (..., 2, L).

    On one palm all kinks move with phi at the same rate (the paper's eq. 3), so their cyclic order in psi
    is fixed: element [..., P, l] is the kink ``steps[..., l]`` places along it (ascending psi) from the
    first kink of palm P at or after psi at opening phi, found by a search in a sorted table (O(log N); at
    a tie to rounding either one). phi and psi have one shape (...); ``steps`` broadcasts to (..., 1, L).
    For the few kinks about a point of a part with many: callers compute the kinks' offsets exactly
    and check that the slice holds the ones they need.
    """
    geo = _geometry(part)
    phi, psi = np.asarray(phi, dtype=float), np.asarray(psi, dtype=float)
    key = wrap_angle(psi[..., None] - geo.palm_rate * phi[..., None])
    first = np.stack([geo.palm_psi_at_zero[palm].searchsorted(key[..., palm]) for palm in range(2)], -1)
    position = (first[..., None] + np.asarray(steps, dtype=np.intp)) % geo.count
    return geo.palm_order[np.arange(2)[:, None], position]


def _poses(part: Part, cands: NDArray[np.intp], phi: float, beta: float) -> list[RestPose]:
    """RestPose objects of the candidates ``cands`` at (phi, beta)."""
    geo = _geometry(part)
    psi = _flush_psis(geo, cands, phi)
    theta = wrap_angle(psi + beta)
    states = geo.states
    return [RestPose(states[cand], phi, beta, theta_c, psi_c, part)
            for cand, theta_c, psi_c in zip(cands.tolist(), theta.tolist(), psi.tolist())]


# ----------------------------------------------------------------------------------------------
# States.

def state_id(part: Part, edge_index: int, palm: Palm | str) -> StateId:
    """The state "hull edge ``edge_index`` flush on ``palm``"."""
    if not 0 <= int(edge_index) < part.vertex_count:
        raise IndexError(f"part {part.name!r} has hull edges 0..{part.vertex_count - 1}, got {edge_index}")
    geo = _geometry(part)
    return geo.states[geo.candidate(edge_index, palm)]


def all_states(part: Part) -> list[StateId]:
    """All 2N candidate states: every hull edge on the left palm, then every edge on the right."""
    return list(_geometry(part).states)


def state_index(part: Part, state: StateId) -> int:
    """Index of ``state`` in :func:`all_states` (checked against the part's edge normals)."""
    return _resolve(part, state)


def _resolve(part: Part, state: StateId) -> int:
    """Candidate index of ``state``, checked against the part's edge normals."""
    geo = _geometry(part)
    if 0 <= state.edge_index < geo.count:
        cand = geo.candidate(state.edge_index, state.palm)
        known = geo.states[cand]
        # Mostly the part's own state, or one equal to it (a request's, read from a message).
        if known is state or known == state or known.matches(state.edge_normal_angle, state.palm):
            return cand
    return geo.candidate(part.edge_index(state.edge_normal_angle), state.palm)  # KeyError lists the edges


# ----------------------------------------------------------------------------------------------
# Placement and potential energy.

def _touching_normal_angles(phi: ArrayLike, psi: ArrayLike) -> tuple[NDArray, NDArray]:
    """Part-frame directions of the outward normals -n_L, -n_R at cone orientation psi.

    That is the normal angle an edge must have to lie flush on the palm at psi:
    ``flush_psi(alpha, P, phi) = psi`` gives ``alpha = flush_psi(0, P, phi) - psi``.
    """
    psi = np.asarray(psi, dtype=float)
    return flush_psi(0.0, Palm.LEFT, phi) - psi, flush_psi(0.0, Palm.RIGHT, phi) - psi


def support_vertices(part: Part, phi: ArrayLike, psi: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Hull vertex indices touching the left and the right palm line at cone orientation psi.

    Vectorised (broadcast) over phi and psi. At a flush orientation (two vertices touch)
    the one returned is the vertex that stays in contact as psi increases.
    """
    geo = _geometry(part)
    angle_left, angle_right = _touching_normal_angles(phi, psi)
    return geo.support_offsets(angle_left - geo.alpha0), geo.support_offsets(angle_right - geo.alpha0)


def cg_position(part: Part, phi: ArrayLike, psi: ArrayLike) -> NDArray[np.float64]:
    """Cone-frame CG position (..., 2) at orientation psi, pushed in until it touches both palm lines.

    Solves ``n_P . t = d_P = max_i (-n_P) . R(psi) v_i`` for both palms (d_P: the CG's distance
    from palm line P); vectorised (broadcast) over phi and psi.
    """
    geo = _geometry(part)
    v = geo.vertices
    angle_left, angle_right = _touching_normal_angles(phi, psi)
    left, right = geo.support_offsets(angle_left - geo.alpha0), geo.support_offsets(angle_right - geo.alpha0)
    d_left = v[left, 0] * np.cos(angle_left) + v[left, 1] * np.sin(angle_left)
    d_right = v[right, 0] * np.cos(angle_right) + v[right, 1] * np.sin(angle_right)
    (_, (left_x, left_y)), (_, (right_x, right_y)) = palm_frames(phi)      # the palms' inward normals
    det = left_x * right_y - left_y * right_x
    # Cramer's rule for the 2x2 system.
    return np.stack([(d_left * right_y - d_right * left_y) / det, (d_right * left_x - d_left * right_x) / det], -1)


def potential_energy(part: Part, phi: ArrayLike, beta: ArrayLike, psi: ArrayLike) -> NDArray[np.float64]:
    """U(psi) = t . (sin beta, cos beta): world height of the CG above the hinge (m).

    Vectorised (broadcast) over phi, beta and psi.
    """
    return np.sum(cg_position(part, phi, psi) * world_up_in_cone(beta), axis=-1)


def flush_slopes(part: Part, edge_index: int, palm: Palm | str,
                 phi: ArrayLike) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """(a_left, b_left, a_right, b_right): U's one-sided psi-derivatives at the flush orientation.

    dU/dpsi just below the flush orientation is ``a_left*sin(beta) + b_left*cos(beta)``
    and just above it ``a_right*sin(beta) + b_right*cos(beta)`` (m/rad). Condition 2 is
    left < 0 < right. Vectorised over phi. With F the palm frame, x_k and x_k1 the flush
    edge's end vertices and w the other contact's position along the other palm (all
    relative to the CG): ``a = (x + w) / (2 cos(phi/2))``, ``b = +-(w - x) / (2 sin(phi/2))``
    (+ on the right palm), x = x_k1 for the left derivative and x_k for the right one. At a
    double flush w differs too: the other palm's contact just below, and just above.
    """
    geo = _geometry(part)
    cand = _resolve(part, state_id(part, edge_index, palm))
    return _flush(geo, cand, np.asarray(phi, dtype=float)).slopes


class SlopeLevelTable(NamedTuple):
    """The phi-independent constants of :func:`slope_levels` for some (state, side, other contact), as arrays.

    ``x`` is the flush edge's vertex that stays in contact on that side, ``x_other`` and
    ``y_other`` the other palm's contact, ``sign`` the palm's sign (as in :func:`flush_slopes`).
    """

    x: NDArray
    x_other: NDArray
    y_other: NDArray
    sign: NDArray

    def select(self, rows: NDArray) -> "SlopeLevelTable":
        """The entries ``rows`` (of a one-dimensional table)."""
        return SlopeLevelTable(*(column[rows] for column in self))


def slope_level_table(part: Part, index: ArrayLike, right: ArrayLike, other_vertex: ArrayLike) -> SlopeLevelTable:
    """The constants of :func:`slope_levels` of states ``index``, left slopes (right ones where ``right``).

    ``index`` indexes :func:`all_states`; the other palm's contact is given, hull vertex
    ``other_vertex`` (constant over a smooth span of phi, where it is what :func:`flush_slopes`
    finds), instead of being searched for. Broadcast over the arguments.
    """
    geo = _geometry(part)
    cand = np.asarray(index, dtype=np.intp)
    flat = geo.row_offset[cand] + np.asarray(other_vertex, dtype=np.intp)
    return SlopeLevelTable(np.where(right, geo.x_first[cand], geo.x_second[cand]), geo.x_flat[flat], geo.y_flat[flat],
                           geo.sign[cand])


def slope_levels(table: SlopeLevelTable, phi: ArrayLike) -> NDArray[np.float64]:
    """``atan(-b/a)`` of the flush slopes (:func:`state_slopes`) of ``table`` at ``phi`` (broadcast).

    The beta at which that slope vanishes: a bound of condition 2 (regions.slope_bounds). The
    table (:func:`slope_level_table`) is made once for many evaluations, as a boundary curve's.
    """
    cos_phi, sin_phi, two_cos, two_sin = _trig(np.asarray(phi, dtype=float))
    along_other = table.x_other * cos_phi + table.y_other * sin_phi
    a, b = _one_sided_slope(table.x, along_other, table.sign, two_cos, two_sin)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.arctan(-b / a)


def flush_placements(part: Part, state: StateId, phi: ArrayLike) -> FlushPlacement:
    """:attr:`RestPose.placement` at many openings at once: fields are arrays over phi (the tilt changes nothing)."""
    return state_placements(part, _resolve(part, state), phi)


def state_placements(part: Part, index: ArrayLike, phi: ArrayLike) -> FlushPlacement:
    """:func:`flush_placements` of states ``index`` (indices into :func:`all_states`), elementwise over both."""
    geo = _geometry(part)
    cand = np.asarray(index)
    return _placement(geo, cand, _flush(geo, cand, np.asarray(phi, dtype=float)))


def _placement(geo: _Geometry, cand: ArrayLike, flush: _Flush) -> FlushPlacement:
    """The :class:`FlushPlacement` of candidates ``cand`` from their flush placement."""
    return FlushPlacement(flush.s_cg, flush.height, flush.s_first, flush.s_second, flush.s_other,
                          (geo.edge[cand] + 1) % geo.count, flush.other_vertex, flush.s_other_below,
                          flush.other_below)


def flush_sliding_rates(part: Part, state: StateId, phi: ArrayLike) -> tuple[NDArray, NDArray]:
    """How fast a state's contacts slide along their palms as the cone opens: (edge, other), d s / d phi, m/rad.

    ``edge`` is the rate of both vertices of the flush edge (they slide together), ``other`` that
    of the vertex on the other palm; vectorised over phi. In the flush palm's frame the other
    palm turns with phi and ``s_cg = (h + y_o) cot(phi) - x_o`` (h: the CG's height, (x_o, y_o):
    the other contact relative to the CG), so ``d s_cg / d phi = -(h + y_o) / sin(phi)^2``, and
    the other contact slides at that times cos(phi). A pure tilt slides nothing: a state's
    placement in the cone frame depends on phi alone.
    """
    phi = np.asarray(phi, dtype=float)
    return _sliding_rates(_flush(_geometry(part), _resolve(part, state), phi), phi)


def flush_placements_and_rates(part: Part, state: StateId,
                               phi: ArrayLike) -> tuple[FlushPlacement, tuple[NDArray, NDArray]]:
    """:func:`flush_placements` and :func:`flush_sliding_rates` at once (one flush placement computed, not two)."""
    geo, phi = _geometry(part), np.asarray(phi, dtype=float)
    cand = _resolve(part, state)
    flush = _flush(geo, cand, phi)
    return _placement(geo, cand, flush), _sliding_rates(flush, phi)


def _sliding_rates(flush: _Flush, phi: NDArray) -> tuple[NDArray, NDArray]:
    """:func:`flush_sliding_rates` from the flush placement at ``phi``."""
    edge = -flush.depth_other / np.sin(phi) ** 2
    return edge, edge * np.cos(phi)


def state_slopes(part: Part, index: ArrayLike, phi: ArrayLike) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """:func:`flush_slopes` of states ``index`` (indices into :func:`all_states`), elementwise over index and phi."""
    return _flush(_geometry(part), np.asarray(index), np.asarray(phi, dtype=float)).slopes


def kink_slopes(part: Part, index: ArrayLike, phi: ArrayLike, beta: ArrayLike,
                points: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
    """U's left and right psi-derivatives (m/rad) at the flush orientations of states ``index`` at (phi, beta).

    ``index`` indexes :func:`all_states`; elementwise (broadcast) over index, phi and beta:
    :func:`flush_slopes` of many states, evaluated at their beta (condition 2 is left < 0 < right).
    With ``points``, phi and beta are configurations and element k is at configuration ``points[k]``
    (many states at one configuration share its trigonometry). Only the slopes are computed, not the
    placements (the hot path of the transition graph's events).
    """
    geo = _geometry(part)
    phi, beta = np.asarray(phi, dtype=float), np.asarray(beta, dtype=float)
    trig, sin_b, cos_b = _trig(phi), np.sin(beta), np.cos(beta)
    cand = np.asarray(index)
    if points is None:
        return _kink_slopes(geo, cand, phi, trig, sin_b, cos_b)
    points = np.asarray(points, dtype=np.intp)
    # In chunks (the same values): the few temporaries of a chunk stay in the cache.
    left, right = np.empty(points.shape), np.empty(points.shape)
    for start in range(0, points.size, _SLOPE_CHUNK):
        at = points[start:start + _SLOPE_CHUNK]
        left[start:start + _SLOPE_CHUNK], right[start:start + _SLOPE_CHUNK] = _kink_slopes(
            geo, cand[start:start + _SLOPE_CHUNK], phi[at], tuple(x[at] for x in trig), sin_b[at], cos_b[at])
    return left, right


#: Elements per chunk of :func:`kink_slopes` at configurations ``points``: a chunk's temporaries (32 KB each) stay
#: in the cache and below the allocator's mmap threshold (the pentagon's event grid, 58,000 slopes: 3.0 ms in chunks
#: of 4096, 5.6 ms in chunks of 65536).
_SLOPE_CHUNK = 1 << 12


def _kink_slopes(geo: _Geometry, cand: NDArray, phi: NDArray, trig: tuple, sin_b: NDArray,
                 cos_b: NDArray) -> tuple[NDArray, NDArray]:
    """:func:`kink_slopes` of candidates ``cand`` at openings ``phi`` (``trig``: :func:`_trig` of them) and tilts."""
    sign = geo.sign[cand]
    breaks_below, flat = _other_contact(geo, cand, sign, phi)
    along_other = geo.x_flat[flat] * trig[0] + geo.y_flat[flat] * trig[1]
    return _slopes_at(_contact_slopes(geo, cand, sign, breaks_below, along_other, trig)[0], sin_b, cos_b)


def rest_pose(part: Part, state: StateId, phi: float, beta: float) -> RestPose:
    """The flush placement of ``state`` at (phi, beta), whether stable or not."""
    _check_phi(phi)
    return _poses(part, np.array([_resolve(part, state)]), phi, beta)[0]


def check_state(part: Part, state: StateId, phi: float, beta: float, palm_length: float = math.inf) -> StateCheck:
    """Check the doc's three stability conditions for ``state`` at (phi, beta).

    ``condition`` is the first that fails, in the doc's order (caught, minimum, on the palm).
    """
    _check_phi(phi)
    cand = _resolve(part, state)
    flush = _flush(_geometry(part), cand, phi)
    pose = _poses(part, np.array([cand]), phi, beta)[0]
    if not is_caught(phi, beta):
        condition = Condition.NOT_CAUGHT
    elif not bool(_is_minimum(flush.slopes, beta)):
        condition = Condition.NOT_MINIMUM
    elif not bool(_on_palm(flush, palm_length)):
        condition = Condition.OFF_PALM
    else:
        condition = Condition.STABLE
    return StateCheck(condition, pose)


def stable_along(part: Part, state: StateId, phi: ArrayLike, beta: ArrayLike,
                 palm_length: float = math.inf) -> NDArray[np.bool_]:
    """``check_state(...).stable`` for many configurations at once (vectorised over phi and beta).

    The hot path of replaying a joint path through the model.
    """
    phi, beta = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(beta, dtype=float))
    if np.any((phi <= 0.0) | (phi >= math.pi)):
        raise ValueError("cone opening phi must be in (0, pi)")
    return _stable_at(_geometry(part), _resolve(part, state), phi, beta, palm_length)


def stable_states(part: Part, phi: float, beta: float, palm_length: float = math.inf) -> list[RestPose]:
    """All stable states at (phi, beta) with that palm length, in :func:`all_states` order."""
    _check_phi(phi)
    if not is_caught(phi, beta):
        return []
    geo = _geometry(part)
    flush = _flush(geo, slice(None), phi)
    stable = _is_minimum(flush.slopes, beta) & _on_palm(flush, palm_length)
    return _poses(part, np.flatnonzero(stable), phi, beta)


# ----------------------------------------------------------------------------------------------
# Stable beta intervals (closed form).

def _positive_arcs(a: float, b: float, low: float, high: float) -> list[tuple[float, float]]:
    """Maximal sub-intervals of [low, high] where ``a sin(beta) + b cos(beta) > 0``."""
    radius = math.hypot(a, b)
    if radius == 0.0:
        return []
    gamma = math.atan2(b, a)   # a sin + b cos = radius * sin(beta + gamma)
    arcs = []
    first = math.floor((low + gamma) / TWO_PI) - 1
    for k in range(first, first + 3 + int((high - low) // TWO_PI)):
        start, end = -gamma + k * TWO_PI, math.pi - gamma + k * TWO_PI
        lo, hi = max(start, low), min(end, high)
        if hi > lo:
            arcs.append((lo, hi))
    return arcs


def _intersect(first: list[tuple[float, float]], second: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Intersection of two sorted lists of disjoint intervals."""
    out, i, j = [], 0, 0
    while i < len(first) and j < len(second):
        lo, hi = max(first[i][0], second[j][0]), min(first[i][1], second[j][1])
        if hi > lo:
            out.append((lo, hi))
        if first[i][1] < second[j][1]:
            i += 1
        else:
            j += 1
    return out


def stable_beta_intervals(part: Part, state: StateId, phi: float, palm_length: float = math.inf,
                          beta_range: tuple[float, float] = (-1.5, 1.5)) -> list[tuple[float, float]]:
    """Maximal beta intervals inside ``beta_range`` where ``state`` is stable at fixed phi.

    Closed form, ascending: condition 1 is ``|beta| < pi/2 - phi/2``; condition 2's two
    inequalities (see :func:`flush_slopes`) are each a half-circle of beta; condition 3
    depends on phi only (the flush placement in the cone frame does not depend on beta).
    The ends are where a condition becomes an equality (the open set's closure), or the
    ends of ``beta_range``.
    """
    _check_phi(phi)
    geo = _geometry(part)
    flush = _flush(geo, _resolve(part, state), phi)
    if not bool(_on_palm(flush, palm_length)):
        return []
    low, high = beta_range
    limit = 0.5 * (math.pi - phi)
    intervals = [(max(low, -limit), min(high, limit))] if min(high, limit) > max(low, -limit) else []
    a_left, b_left, a_right, b_right = (float(x) for x in flush.slopes)
    intervals = _intersect(intervals, _positive_arcs(-a_left, -b_left, low, high))
    return _intersect(intervals, _positive_arcs(a_right, b_right, low, high))


# ----------------------------------------------------------------------------------------------
# Falls.

#: The outcomes of :class:`FallBatch`, by their code.
BATCH_OUTCOMES = (OUTCOME_DROP, OUTCOME_UNSUPPORTED, OUTCOME_REST, OUTCOME_FALL)
_DROP, _UNSUPPORTED, _REST, _FALL = range(4)


class FallBatch(NamedTuple):
    """Falls at many release points (see :func:`falls`), as arrays; row p is :func:`fall` at point p.

    ``outcome`` indexes ("drop", "unsupported", "rest", "fall"); ``target`` is the target's
    candidate index in :func:`all_states` order (-1 for none); ``theta`` and ``margin`` are NaN
    where there is no target.
    """

    outcome: NDArray[np.intp]
    target: NDArray[np.intp]
    theta: NDArray[np.float64]
    stable: NDArray[np.bool_]
    margin: NDArray[np.float64]
    direction: NDArray[np.intp]

    def result(self, part: Part, index: int) -> FallResult:
        """Row ``index`` as a :class:`FallResult`."""
        outcome = BATCH_OUTCOMES[int(self.outcome[index])]
        if outcome in (OUTCOME_DROP, OUTCOME_UNSUPPORTED):
            return FallResult(outcome)
        geo = _geometry(part)
        margin = float(self.margin[index])
        return FallResult(outcome, geo.states[int(self.target[index])], float(self.theta[index]),
                          bool(self.stable[index]), margin, int(self.direction[index]), margin / geo.radius)

    def results(self, part: Part) -> list[FallResult]:
        """Every row as a :class:`FallResult`."""
        return [self.result(part, index) for index in range(len(self.outcome))]


def _unsupported(part: Part, phi: NDArray, psi: NDArray, palm_length: float) -> NDArray[np.bool_]:
    """A vertex touching a palm line at orientation psi lies beyond ``palm_length`` (per point).

    Beyond it by more than rounding (:data:`PALM_END_TOLERANCE`): a contact at the palm's end is on the palm,
    as condition 3 (``s <= palm_length``) has it. Without the tolerance such a start came out supported or not
    at random, and the graph's search for where the outcome changes split its boundary without end.
    """
    beyond = np.zeros(phi.shape, dtype=bool)
    if math.isinf(palm_length) or phi.size == 0:
        return beyond
    geo = _geometry(part)
    # Every palm coordinate is at most |t| + radius, and the CG is within the radius of both palm lines, so
    # |t| <= radius max(2 cos(phi/2), 1) / sin(phi): only the rows that could exceed it are placed and checked.
    # That bound is also the size of the placement's arithmetic (its rounding grows as 1 / sin(phi)): a contact
    # past palm_length by at most PALM_END_TOLERANCE times it is at the palm's end, on the palm.
    reach = geo.radius * (1.0 + np.maximum(2.0 * np.cos(0.5 * phi), 1.0) / np.sin(phi))
    rows = np.flatnonzero(reach > palm_length)
    if rows.size == 0:
        return beyond
    t = cg_position(part, phi[rows], psi[rows])
    near = np.hypot(t[:, 0], t[:, 1]) + geo.radius > palm_length
    if not near.any():
        return beyond
    rows, phi, t = rows[near], phi[rows[near]], t[near]
    end = (palm_length + PALM_END_TOLERANCE * reach[rows])[:, None]
    cos_psi, sin_psi = np.cos(psi[rows])[:, None], np.sin(psi[rows])[:, None]
    vx, vy = geo.vertices[:, 0], geo.vertices[:, 1]
    x = t[:, 0, None] + cos_psi * vx - sin_psi * vy
    y = t[:, 1, None] + sin_psi * vx + cos_psi * vy
    tol = TOUCH_TOLERANCE * geo.radius
    for (direction_x, direction_y), (normal_x, normal_y) in palm_frames(phi[:, None]):
        touching = x * normal_x + y * normal_y <= tol
        s = x * direction_x + y * direction_y
        beyond[rows] |= np.any(touching & (s > end), axis=1)
    return beyond


#: Half-width (kinks either side of psi0) of the first window of U that the falls of a large batch look at
#: (:func:`_falls_with_kinks`): most falls end at the first or second kink and their next maximum soon after,
#: so U is not evaluated at all 2N kinks of every row.
FALL_WINDOW = 4

#: Batches with fewer (rows x kinks) than this evaluate U over the whole turn at once (one pass: the per-call
#: overhead of a second pass would outweigh the work saved).
FALL_WHOLE_TURN = 4096


def _first_along(flags: NDArray, start: NDArray, sense: NDArray, cyclic: bool) -> tuple[NDArray, NDArray | None]:
    """(index, found) of the first True of ``flags[..., p, :]`` walking from ``start[..., p]`` in ``sense`` (+-1).

    ``flags`` (..., P, L); ``start`` and ``sense`` broadcast to (..., P). Cyclic: the walk wraps around
    (``start`` is taken mod L) and found is None (the index is 0 where a row has no True), else it stops
    at the ends and found tells where a True was found.
    """
    length = flags.shape[-1]
    distance = sense[..., None] * (np.arange(length) - start[..., None])
    if cyclic:
        return np.where(flags, distance % length, length).argmin(axis=-1), None
    flags = flags & (distance >= 0)
    first = np.where(flags, distance, length).argmin(axis=-1)
    return first, np.take_along_axis(flags, first[..., None], axis=-1)[..., 0]


def _falls_in_window(geo: _Geometry, phi: NDArray, beta: NDArray, psi0: NDArray, kink: NDArray,
                     edge_zero: NDArray, half: int, after: int | None = None) -> tuple[NDArray, ...]:
    """Falls of rows with M kinks, looking at U's segments within ``half`` segments behind psi0 and ``after`` ahead.

    ``kink`` (P, M + 1): the kinks' offsets from psi0, ascending, the first repeated a turn on; segment m runs
    from kink m to kink m + 1 and psi0 lies on the last (or at kink 0). ``after`` is ``half`` unless given.
    Window position q is segment (q - half) mod M; with ``half + after >= M`` the window is the whole turn
    (cyclic), q = m. Returns (resolved, is rest, target kink, margin, direction) per row; a row is unresolved
    where its fall or next maximum lies beyond the window (a rest's on either side), or (whole turn) where U
    has no local minimum. The direction is found for unresolved rows too (from psi0's segment and the next).
    """
    rows, m = kink.shape[0], kink.shape[1] - 1
    after = half if after is None else after
    cyclic = half + after >= m
    if cyclic:      # the window is the turn from kink 0: its last segment, q = -1, is psi0's
        half, segment, kinks = 0, None, kink
        low_at, high_at = slice(0, m), slice(1, m + 1)
    else:           # the window's kinks: M - half, ..., M (kink 0 a turn on), then 0, ..., after
        width = half + after
        segment = (np.arange(width) - half) % m
        kinks = kink[:, np.r_[m - half:m + 1, 0:after + 1]]
        low_at = np.arange(width) + (np.arange(width) >= half)
        high_at = low_at + 1
    low, high = kinks[:, low_at], kinks[:, high_at]
    # The touching vertices on each segment (support_vertices at its middle, psi0 + t): the outward normal -n_P
    # is at edge_zero_P - t from edge 0's normal, since it is edge 0's normal when edge 0 lies flush on P.
    middle = 0.5 * (low + high)
    left, right = geo.support_offsets(edge_zero[:, :1] - middle), geo.support_offsets(edge_zero[:, 1:] - middle)
    lam_left, lam_right = gravity_weights(phi, beta)
    # With complex vertices z = x + iy and gravity g_P = lam_P n_P (palm_normal: n_L = (cos(phi/2), sin(phi/2)) =
    # exp(i phi/2), n_R = (-cos(phi/2), sin(phi/2)) = -exp(-i phi/2)), g . R(psi) v = Re(conj(g) exp(i psi) z).
    # Between kinks U = -Re(exp(i psi) W) (so dU/dpsi = Im(exp(i psi) W) and the segment's maximum is |W|).
    half_turn = np.exp(0.5j * phi)
    w = (lam_left * half_turn.conj())[:, None] * geo.z[left] - (lam_right * half_turn)[:, None] * geo.z[right]
    turn = np.exp(1j * (psi0[:, None] + kinks))
    slope_start = (turn[:, low_at] * w).imag
    slope_end = (turn[:, high_at] * w).imag
    # Kink q (the start of window segment q) is a minimum when U falls into it and rises out of it.
    falls_in = np.concatenate([slope_end[:, -1:], slope_end[:, :-1]], axis=1) < 0.0
    if not cyclic:
        falls_in[:, 0] = False       # the segment before the window's first kink is not evaluated
    is_minimum = falls_in & (slope_start > 0.0)
    start = np.exp(1j * psi0) * w[:, half - 1]
    at_kink = kink[:, 0] == 0.0
    rest = at_kink & is_minimum[:, half]
    forward = np.where(at_kink, slope_start[:, half], start.imag) <= 0.0
    sense = np.where(forward, 1, -1)
    # Kinks in the fall direction from psi0: ahead the one at psi0 (for a rest) or the next, behind the last.
    target, resolved = _first_along(is_minimum, half + np.where(rest, 0, np.where(forward, at_kink, -1)), sense,
                                    cyclic)
    if cyclic:
        resolved = is_minimum.any(axis=1)
    # The next maximum in the fall direction (on the first segment on which U stops rising: the kink's own
    # segment ahead, the one before it behind), and the other way (from a rest kink: the well's two sides).
    senses = sense * np.array([[1], [-1]])
    forwards = senses[..., None] > 0
    peaks = np.where(forwards, slope_end <= 0.0, slope_start >= 0.0)
    first, found = _first_along(peaks, np.where(forwards[..., 0], target, target - 1), senses, cyclic)
    ahead, behind = np.abs(w[np.arange(rows), first])
    margin = np.where(rest, np.minimum(ahead, behind), ahead) + start.real
    if found is not None:
        resolved &= found[0] & (found[1] | ~rest)
    return resolved, rest, target if cyclic else segment[target], margin, np.where(rest, 0, sense)


def _falls_with_kinks(part: Part, phi: NDArray, beta: NDArray, psi0: NDArray, offsets: NDArray,
                      cands: NDArray, edge_zero: NDArray, half: int = FALL_WINDOW) -> tuple[NDArray, ...]:
    """The falls of rows whose U has the same number M of kinks (after merging).

    ``offsets`` (P, M) are the kinks' offsets from psi0 (ascending, the first 0 at a kink),
    ``cands`` (P, M) their candidates, ``edge_zero`` (P, 2) the offsets (unsnapped) at which edge 0
    is flush on the left and on the right palm. U is evaluated on a window of ``half`` segments
    either side of psi0 (the whole turn for small batches, :data:`FALL_WHOLE_TURN`, or a window
    wider than a quarter of it); the rows whose fall or next maximum lies beyond it are done again
    in a window four times as wide.
    Returns (is rest, target candidate, offset of the target's kink, margin, direction) per row.
    """
    geo = _geometry(part)
    rows, m = offsets.shape
    kink = np.concatenate([offsets, offsets[:, :1] + TWO_PI], axis=1)
    half = half if rows * m >= FALL_WHOLE_TURN and m > 4 * half else m
    done, rest, target, margin, direction = _falls_in_window(geo, phi, beta, psi0, kink, edge_zero, half)
    pending = np.flatnonzero(~done) if not done.all() else ()
    while len(pending):
        if 2 * half >= m:
            raise RuntimeError(f"no local minimum of U found for part {part.name!r}")
        half *= 4
        done, *values = _falls_in_window(geo, phi[pending], beta[pending], psi0[pending], kink[pending],
                                         edge_zero[pending], half)
        for column, value in zip((rest, target, margin, direction), values):
            column[pending] = value
        pending = pending[~done]
    row = np.arange(rows)
    return rest, cands[row, target], kink[row, target], margin, direction


def _window_falls(part: Part, phi: NDArray, beta: NDArray, psi0: NDArray, before: int,
                  after: int) -> tuple[NDArray, ...]:
    """:func:`_falls_in_window` (``before`` segments behind psi0, ``after`` ahead) from those kinks alone.

    The kinks are found by :func:`palm_kinks`: O(window + log N) per row, for parts with many kinks
    (:func:`_window_fits`). Returns (done, is rest, target candidate, offset of the target's kink,
    margin, direction); a row is not done where its fall or next maximum lies beyond the window, where
    two of the window's kinks or the next ones merge (KINK_MERGE: the whole turn names merged kinks),
    or where the slices about psi0 do not hold all of the window's kinks. The direction is found where
    the slices hold the window and no kinks merge, even if the fall is not resolved.
    """
    geo = _geometry(part)
    rows = phi.size
    ahead, behind = after + 2, before + 1       # the window's kinks and the next ones, for the merge test
    steps = np.arange(-_palm_share(behind) - 1, _palm_share(ahead) + 1)
    cand = palm_kinks(part, phi, psi0, steps)
    offsets = np.mod(_flush_psis(geo, cand, phi[:, None, None]) - psi0[:, None, None], TWO_PI)
    offsets[(offsets < KINK_SNAP) | (offsets > TWO_PI - KINK_SNAP)] = 0.0
    # Where a palm's slice wraps (descends to its first kink in offset order), it holds all the palm's kinks
    # from its first offset on and up to its last: both slices all kinks up to the smaller last offset and
    # from the larger first one.
    wraps = np.all(offsets.argmin(axis=2) >= 1, axis=1)
    up_to, down_to = offsets[..., -1].min(axis=1), offsets[..., 0].max(axis=1)
    cand, offsets = cand.reshape(rows, -1), offsets.reshape(rows, -1)
    order = offsets.argsort(axis=1)
    cand, offsets = np.take_along_axis(cand, order, axis=1), np.take_along_axis(offsets, order, axis=1)
    near, far = offsets[:, :ahead], offsets[:, -behind:]
    done = wraps & (near[:, -1] <= up_to) & (far[:, 0] >= down_to)
    done &= np.all(np.diff(near, axis=1) > KINK_MERGE, axis=1) & np.all(np.diff(far, axis=1) > KINK_MERGE, axis=1)
    # The window's M = before + after + 1 kinks as _falls_in_window takes them: kinks 0..after, the last
    # `before`, kink 0 again.
    columns = np.r_[0:after + 1, offsets.shape[1] - before:offsets.shape[1]]
    kink = np.concatenate([offsets[:, columns], offsets[:, :1] + TWO_PI], axis=1)
    cand = cand[:, columns]
    edge_zero = np.mod(_flush_psis(geo, geo.edge_zero, phi[:, None]) - psi0[:, None], TWO_PI)
    rest, target = np.zeros(rows, dtype=bool), np.zeros(rows, dtype=np.intp)
    margin, direction = np.zeros(rows), np.zeros(rows, dtype=np.intp)
    clean = np.flatnonzero(done)
    if clean.size == 0:
        return done, rest, target, margin, margin, direction
    resolved, rest[clean], target[clean], margin[clean], direction[clean] = _falls_in_window(
        geo, phi[clean], beta[clean], psi0[clean], kink[clean], edge_zero[clean], before, after)
    done[clean] = resolved
    row = np.arange(rows)
    return done, rest, cand[row, target], kink[row, target], margin, direction


def _palm_share(kinks: int) -> int:
    """Kinks of each palm's slice in :func:`_window_falls` for ``kinks`` of both (their share, and a margin)."""
    return (kinks + 1) // 2 + 2


def _window_fits(geo: _Geometry, before: int, after: int) -> bool:
    """Whether :func:`_window_falls` can look at this window: its slice of each palm is shorter than the palm."""
    return _palm_share(before + 1) + _palm_share(after + 2) + 2 < geo.count


def _turn_falls(part: Part, phi: NDArray, beta: NDArray, psi0: NDArray,
                half: int = FALL_WINDOW) -> tuple[NDArray, ...]:
    """The falls of caught, supported release points from all 2N kinks of each row (sorted, merged).

    ``half``: the first window of :func:`_falls_with_kinks`. Returns (is rest, target candidate,
    offset of the target's kink, margin, direction).
    """
    geo = _geometry(part)
    rows = phi.size
    offsets = np.mod(_flush_psis(geo, slice(None), phi[:, None]) - psi0[:, None], TWO_PI)
    edge_zero = offsets[:, geo.edge_zero]
    offsets[(offsets < KINK_SNAP) | (offsets > TWO_PI - KINK_SNAP)] = 0.0
    order = offsets.argsort(axis=1, kind="stable")
    offsets = offsets[np.arange(rows)[:, None], order]
    # Flush orientations closer than KINK_MERGE are one kink: rows are grouped by their kink count.
    merged = offsets[:, 1:] - offsets[:, :-1] <= KINK_MERGE
    if not merged.any():
        return _falls_with_kinks(part, phi, beta, psi0, offsets, order, edge_zero, half)
    keep = np.concatenate([np.ones((rows, 1), dtype=bool), ~merged], axis=1)
    kinks = keep.sum(axis=1)
    # A merged kink is named by its first candidate in all_states order (as stable_states lists them).
    order[keep] = np.minimum.reduceat(order.ravel(), np.flatnonzero(keep.ravel()))
    rest, cand = np.empty(rows, dtype=bool), np.empty(rows, dtype=np.intp)
    offset, margin, direction = np.empty(rows), np.empty(rows), np.empty(rows, dtype=np.intp)
    for m in np.unique(kinks).tolist():
        group = np.flatnonzero(kinks == m)
        mask = keep[group]
        rest[group], cand[group], offset[group], margin[group], direction[group] = _falls_with_kinks(
            part, phi[group], beta[group], psi0[group], offsets[group][mask].reshape(-1, m),
            order[group][mask].reshape(-1, m), edge_zero[group], half)
    return rest, cand, offset, margin, direction


def _supported_falls(part: Part, phi: NDArray, beta: NDArray, psi0: NDArray,
                     palm_length: float) -> tuple[NDArray, ...]:
    """The falls of caught, supported release points: (is rest, target, theta, stable, margin, direction).

    A large batch of a part with many kinks looks at windows of kinks about each start first
    (:func:`_window_falls`), for the rows left over again four times as far while the window fits:
    ahead only where the first window found the fall's direction (a long fall of a nearly round
    part passes many kinks), either side for a rest. The rows still left over are done over all
    kinks (:func:`_turn_falls`, from the next wider window on). A row's result does not depend on
    which window resolves it.
    """
    geo = _geometry(part)
    half, count = FALL_WINDOW, phi.size
    # (A palm with fewer than about twice the first slice's kinks is as quick to do over the whole turn.)
    if count * 2 * geo.count < FALL_WHOLE_TURN or not _window_fits(geo, 2 * half, 2 * half):
        rest, cand, offset, margin, direction = _turn_falls(part, phi, beta, psi0)
    else:
        values = rest, cand, offset, margin, direction = (np.empty(count, dtype=bool), np.empty(count, dtype=np.intp),
                                                          np.empty(count), np.empty(count),
                                                          np.empty(count, dtype=np.intp))
        direction[:] = 0
        pending, turn = np.arange(count), [np.zeros(0, dtype=np.intp)]
        while pending.size:
            # A fall whose direction is known looks ahead only (a rest, or one not known yet, either side).
            sense, left_over = direction[pending], []
            for rows, before, after in ((pending[sense == 0], half, half), (pending[sense > 0], 1, half),
                                        (pending[sense < 0], half, 1)):
                if not _window_fits(geo, before, after):
                    turn.append(rows)
                elif rows.size:
                    done, *found = _window_falls(part, phi[rows], beta[rows], psi0[rows], before, after)
                    for column, value in zip(values, found):
                        column[rows[done]] = value[done]
                    direction[rows[~done]] = found[-1][~done]
                    left_over.append(rows[~done])
            pending, half = np.concatenate([pending[:0], *left_over]), 4 * half
        turn = np.sort(np.concatenate(turn))
        if turn.size:
            for column, value in zip(values, _turn_falls(part, phi[turn], beta[turn], psi0[turn], half)):
                column[turn] = value
    flush = _flush(geo, cand, phi)      # the target's three conditions (the points are caught)
    stable = _is_minimum(flush.slopes, beta) & _on_palm(flush, palm_length)
    return rest, cand, wrap_angle(psi0 + offset + beta), stable, margin, direction


def falls(part: Part, phi: ArrayLike, beta: ArrayLike, theta_start: ArrayLike,
          palm_length: float = math.inf) -> FallBatch:
    """:func:`fall` at many release points at once (vectorised, broadcast over phi, beta, theta_start).

    Row p of the result is ``fall(part, phi[p], beta[p], theta_start[p], palm_length)``
    (flattened); the scalar :func:`fall` is this with one point.
    """
    points = (np.asarray(phi, dtype=float), np.asarray(beta, dtype=float), np.asarray(theta_start, dtype=float))
    if not points[0].shape == points[1].shape == points[2].shape:
        points = np.broadcast_arrays(*points)
    phi, beta, theta_start = (x.ravel() for x in points)
    if phi.size and not 0.0 < phi.min() <= phi.max() < math.pi:
        _check_phi(float(phi[(phi <= 0.0) | (phi >= math.pi) | np.isnan(phi)][0]))
    psi0 = wrap_angle(theta_start - beta)
    caught = np.abs(beta) < catch_limit(phi)
    unsupported = _unsupported(part, phi, psi0, palm_length) & caught
    live = caught & ~unsupported
    if live.all():      # the common case (and a single point): no row selection
        rest, target, theta, stable, margin, direction = _supported_falls(part, phi, beta, psi0, palm_length)
        return FallBatch(np.where(rest, _REST, _FALL), target, theta, stable, margin, direction)
    count = phi.size
    batch = FallBatch(np.where(caught, _UNSUPPORTED, _DROP), np.full(count, -1), np.full(count, np.nan),
                      np.zeros(count, dtype=bool), np.full(count, np.nan), np.zeros(count, dtype=np.intp))
    if live.any():
        rows = np.flatnonzero(live)
        rest, *values = _supported_falls(part, phi[rows], beta[rows], psi0[rows], palm_length)
        batch.outcome[rows] = np.where(rest, _REST, _FALL)
        for column, value in zip(batch[1:], values):
            column[rows] = value
    return batch


def fall(part: Part, phi: float, beta: float, theta_start: float, palm_length: float = math.inf) -> FallResult:
    """Quasi-static fall of the part released at rest at world orientation ``theta_start``.

    The part touches both palm lines. Outcomes, checked in this order:

    - "drop": condition 1 fails at (phi, beta);
    - "unsupported": a contact of the start placement lies beyond ``palm_length``;
    - "rest": the start is a flush kink that is a local minimum of U (within 1e-9 rad);
    - "fall": the part rotates in the sense in which U decreases, through the two-contact
      valley, to the next local minimum of U, a flush kink (the target). An orientation
      exactly at a smooth maximum of U falls towards +psi.

    The target's ``target_stable`` checks all three conditions with ``palm_length``.
    One row of :func:`falls`.
    """
    return falls(part, phi, beta, theta_start, palm_length).result(part, 0)


def releases_from_states(part: Part, index: ArrayLike, phi: ArrayLike, beta: ArrayLike,
                         palm_length: float = math.inf) -> FallBatch:
    """:func:`release_from_state` at many configurations at once (vectorised :func:`falls`).

    Row p releases the part in state ``all_states(part)[index[p]]`` at (phi[p], beta[p]) (broadcast).
    """
    index, phi, beta = np.broadcast_arrays(np.asarray(index), np.asarray(phi, dtype=float),
                                           np.asarray(beta, dtype=float))
    geo = _geometry(part)
    alpha = np.asarray(part.edge_normal_angles, dtype=float)[geo.edge[index]]
    psi = flush_psis(alpha, geo.is_left[index], phi)
    return falls(part, phi, beta, wrap_angle(beta + psi), palm_length)


def release_from_state(part: Part, state: StateId, phi: float, beta: float,
                       palm_length: float = math.inf) -> FallResult:
    """:func:`fall` of the part released at rest in ``state``'s flush orientation at (phi, beta).

    This is what happens just outside a shadow's boundary (the conformance vectors' exits).
    """
    return fall(part, phi, beta, float(flush_theta(state.edge_normal_angle, state.palm, phi, beta)), palm_length)
