"""An independent oracle for the quasi-static fall of docs/cone-model.md, for the tests.

Written from the model document alone; it shares no code with ``cone_manipulator.core``
(only the Part's hull vertices relative to the CG):

- U(psi) from its definition: rotate the hull by psi, push it into the cone until it touches
  both palm lines (a 2x2 solve), take the CG's world height;
- drop: world-up is not a positive combination of the palms' inward normals;
- unsupported: a vertex touching a palm line at the start lies beyond the palm length;
- rest: the start is a strict local minimum of U (one-sided differences);
- fall: walk U on a psi grid from the start in the direction in which U decreases until it
  first rises, zoom in on that minimum; walk on until U first falls, zoom in on that maximum;
- the target is the edge whose two vertices touch a palm at the minimum, and its stability
  (condition 3) is read off the contact points there.

Tolerances, and the ties it reports instead of deciding (``oracle_fall`` returns None):

- ``SLOPE_STEP`` = 1e-8 rad for the one-sided differences that decide rest and the direction: U's
  rounding (~1e-17 m) and curvature (|U''| < 0.1 m/rad^2 for parts of a few cm) make their error
  below 1e-9 m/rad, so a one-sided slope under ``TIE_SLOPE`` = 1e-7 m/rad is a tie (a start within
  a few 1e-6 rad of a smooth maximum, or a flush start on a boundary of condition 2). A start within
  ``SLOPE_STEP`` of a flush kink but not on it cannot be judged (the implementation snaps starts
  within 1e-9 rad onto the kink): the tests start exactly on kinks or at least 1e-6 rad off them.
- the walk's grid: every ``STEP`` = 2e-3 rad, every flush kink, and points 1e-10 to 1e-3 rad
  (``FINE``) either side of each kink, less points within 1e-12 rad of the one before (at which
  U's rounding would make false turns). Between kinks U is a concave sinusoid (the doc), so the
  samples of one span rise and then fall: no turning point between kinks is missed, and a kink is
  seen as a minimum when its one-sided slopes exceed U's rounding over 1e-10 rad (about TIE_SLOPE).
  The zoom brackets the grid's turning point and narrows it 200-fold per round down to 1e-10 rad.
- ``TOUCH`` = 1e-9 part radii: a vertex that close to a palm line touches it. Two edges flush at
  the minimum (a double flush, or kinks within ~1e-9 rad) make the target ambiguous: the oracle
  returns every flush edge as a possible target.
- a drop with a gravity weight under 1e-12, or a contact within 1e-12 m of the palm's end, is a tie.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

SLOPE_STEP = 1e-8
TIE_SLOPE = 1e-7
STEP = 2e-3
FINE = np.geomspace(1e-10, 1e-3, 15)
MERGE = 1e-12
ZOOM_POINTS = 401
ZOOM_WIDTH = 1e-10
TOUCH = 1e-9
TIE_LENGTH = 1e-12
TIE_WEIGHT = 1e-12
LEFT, RIGHT = "left", "right"


class OracleFall(NamedTuple):
    """The oracle's fall: outcome, possible targets as (palm, edge normal angle), theta, stable, margins, direction.

    ``normalised`` is the margin over the part's largest CG-to-vertex distance.
    """

    outcome: str
    targets: tuple[tuple[str, float], ...] = ()
    theta: float | None = None
    stable: bool = False
    margin: float | None = None
    direction: int = 0
    normalised: float | None = None


def palms(phi: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows (left, right): the palms' inward normals n_P and their directions u_P from the hinge (cone frame)."""
    c, s = math.cos(0.5 * phi), math.sin(0.5 * phi)
    return np.array([[c, s], [-c, s]]), np.array([[-s, c], [s, c]])


def placement(part, phi: float, psi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, cg) at orientations psi (G,): the rotated hull R(psi) v_i (G, N) and the CG (G, 2), cone frame.

    The CG is where the hull touches both palm lines: ``n_P . t = -min_i n_P . R(psi) v_i``.
    """
    v = np.asarray(part.hull_from_cg, dtype=float)
    psi = np.atleast_1d(np.asarray(psi, dtype=float))
    c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
    x, y = c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]
    normals, _ = palms(phi)
    distance = -np.stack([np.min(x * n[0] + y * n[1], axis=1) for n in normals])
    return x, y, np.linalg.solve(normals, distance).T


def radius(part) -> float:
    """The part's largest CG-to-vertex distance (m)."""
    return float(np.max(np.hypot(*np.asarray(part.hull_from_cg, dtype=float).T)))


def energy(part, phi: float, beta: float, psi) -> np.ndarray:
    """U(psi): the world height of the CG (m), at the orientations psi."""
    return placement(part, phi, psi)[2] @ np.array([math.sin(beta), math.cos(beta)])


def contacts(part, phi: float, psi: float) -> list[tuple[str, int, float]]:
    """(palm, vertex index, palm coordinate s) of every vertex touching a palm line at psi."""
    x, y, cg = placement(part, phi, psi)
    points = np.stack([x[0], y[0]], -1) + cg[0]
    normals, directions = palms(phi)
    tolerance = TOUCH * radius(part)
    return [(palm, int(i), float(points[i] @ directions[k]))
            for k, palm in enumerate((LEFT, RIGHT)) for i in np.flatnonzero(points @ normals[k] <= tolerance)]


def flush_edges(part, touching: list[tuple[str, int, float]]) -> tuple[tuple[str, float], ...]:
    """(palm, outward normal angle) of every hull edge (v_k, v_k+1) with both vertices touching that palm."""
    v = np.asarray(part.hull_from_cg, dtype=float)
    n = len(v)
    on = {(palm, i) for palm, i, _ in touching}
    edges = []
    for palm, k in sorted(on):
        if (palm, (k + 1) % n) in on:
            ex, ey = v[(k + 1) % n] - v[k]
            edges.append((palm, math.atan2(-ex, ey)))      # outward normal of a counter-clockwise hull
    return tuple(edges)


def zoom(f, a: float, b: float) -> float:
    """Where f (vectorised) is smallest on [a, b], narrowing the bracket around a grid's argmin to ZOOM_WIDTH."""
    while True:
        grid = np.linspace(a, b, ZOOM_POINTS)
        j = int(np.argmin(f(grid)))
        if abs(b - a) <= ZOOM_WIDTH:
            return float(grid[j])
        a, b = grid[max(j - 1, 0)], grid[min(j + 1, ZOOM_POINTS - 1)]


def flush_orientation(edge_normal_angle, left: bool, phi: float):
    """psi at which the edge lies flush on the left (or right) palm, from the doc: theta - beta."""
    return 0.5 * phi + math.pi - edge_normal_angle if left else -0.5 * phi - edge_normal_angle


def kinks(part, phi: float) -> np.ndarray:
    """The flush orientations psi of every hull edge on either palm (the doc's formula; normals from the vertices)."""
    v = np.asarray(part.hull_from_cg, dtype=float)
    edge = np.roll(v, -1, axis=0) - v
    alpha = np.arctan2(-edge[:, 0], edge[:, 1])         # outward normals of a counter-clockwise hull
    return np.concatenate([flush_orientation(alpha, True, phi), flush_orientation(alpha, False, phi)])


def first_minimum(f, psi: float, direction: int, kink_psi: np.ndarray) -> float:
    """The first local minimum of f (vectorised) walking a turn from psi in ``direction``, zoomed in.

    The walk's grid: every STEP, every kink, and points FINE either side of each kink (a point within
    MERGE of the one before it dropped).
    """
    ahead = np.mod(direction * (kink_psi - psi), 2.0 * math.pi)
    near = (ahead[:, None] + np.concatenate([-FINE, [0.0], FINE])[None, :]).ravel()
    offsets = np.unique(np.concatenate([np.arange(0.0, 2.0 * math.pi, STEP), near[near > 0.0]]))
    offsets = offsets[np.diff(offsets, prepend=-1.0) > MERGE]     # U's rounding would make a turn of nearer ones
    grid = psi + direction * offsets
    rises = np.flatnonzero(np.diff(f(grid)) > 0.0)
    if not rises.size:
        raise AssertionError("oracle: U does not turn within a turn")
    i = int(rises[0])
    return zoom(f, grid[max(i - 1, 0)], grid[i + 1])


def oracle_fall(part, phi: float, beta: float, theta: float, palm_length: float = math.inf) -> OracleFall | None:
    """The fall of the doc from world orientation ``theta`` at (phi, beta); None for a tie (see the module)."""
    normals, _ = palms(phi)
    weights = np.linalg.solve(normals.T, [math.sin(beta), math.cos(beta)])     # up = lam_L n_L + lam_R n_R
    if np.min(np.abs(weights)) < TIE_WEIGHT:
        return None
    if np.min(weights) < 0.0:
        return OracleFall("drop")
    psi0 = theta - beta

    def u(psi):
        return energy(part, phi, beta, psi)

    def outside(touching) -> bool | None:
        beyond = [s - palm_length for _, _, s in touching]
        return None if min(abs(b) for b in beyond) < TIE_LENGTH else max(beyond) > 0.0

    unsupported = outside(contacts(part, phi, psi0))
    if unsupported is None:
        return None
    if unsupported:
        return OracleFall("unsupported")
    u_behind, u0, u_ahead = u(psi0 + SLOPE_STEP * np.array([-1.0, 0.0, 1.0]))
    ahead, behind = (u_ahead - u0) / SLOPE_STEP, (u0 - u_behind) / SLOPE_STEP
    if min(abs(ahead), abs(behind)) < TIE_SLOPE:
        return None

    kink_psi = kinks(part, phi)

    def top(psi: float, sense: int) -> float:
        return float(u(first_minimum(lambda p: -u(p), psi, sense, kink_psi))[0])

    if behind < 0.0 < ahead:
        outcome, bottom, direction = "rest", psi0, 0
        margin = min(top(psi0, 1), top(psi0, -1)) - u0
    else:
        outcome, direction = "fall", 1 if ahead < 0.0 else -1
        bottom = first_minimum(u, psi0, direction, kink_psi)
        margin = top(bottom, direction) - u0
    touching = contacts(part, phi, bottom)
    targets = flush_edges(part, touching)
    assert targets, f"oracle: no edge is flush at the minimum psi = {bottom}"
    off_palm = outside(touching)
    if off_palm is None:
        return None
    theta_end = math.remainder(bottom + beta, 2.0 * math.pi)
    return OracleFall(outcome, targets, theta_end, not off_palm, margin, direction, margin / radius(part))


def mismatch(result, oracle: OracleFall) -> str | None:
    """How a mechanics FallResult disagrees with the oracle's fall (None when it agrees).

    Angles to 1e-8 rad (the zoom's 1e-10 rad, and slack for a target among kinks ~1e-9 rad
    apart), margins to 1e-10 m (the zoomed maximum is exact to U's rounding), normalised margins
    to 1e-8.
    """
    if result.outcome != oracle.outcome:
        return f"outcome {result.outcome} != oracle {oracle.outcome}"
    if oracle.outcome in ("drop", "unsupported"):
        return None if result.target is None and result.energy_margin is None else "a target without a rest"
    if not any(result.target.matches(angle, palm) for palm, angle in oracle.targets):
        return f"target {result.target} not among the oracle's {oracle.targets}"
    if result.direction != oracle.direction:
        return f"direction {result.direction} != oracle {oracle.direction}"
    if abs(math.remainder(result.target_theta - oracle.theta, 2.0 * math.pi)) > 1e-8:
        return f"target theta {result.target_theta} != oracle {oracle.theta}"
    if result.target_stable != oracle.stable:
        return f"target stable {result.target_stable} != oracle {oracle.stable}"
    if abs(result.energy_margin - oracle.margin) > 1e-10:
        return f"margin {result.energy_margin} != oracle {oracle.margin}"
    if abs(result.normalised_margin - oracle.normalised) > 1e-8:
        return f"normalised margin {result.normalised_margin} != oracle {oracle.normalised}"
    return None


def maxima(part, phi: float, beta: float) -> list[float]:
    """psi of U's local maxima (smooth: the kinks are convex), located on a grid and zoomed in."""
    grid = np.linspace(-math.pi, math.pi, 20000, endpoint=False)
    u = energy(part, phi, beta, grid)
    peaks = np.flatnonzero((u > np.roll(u, 1)) & (u > np.roll(u, -1)))
    step = grid[1] - grid[0]
    return [zoom(lambda p: -energy(part, phi, beta, p), grid[i] - step, grid[i] + step) for i in peaks]


def check_batch(part, batch, phi, beta, theta, palm_length: float) -> tuple[int, list[str]]:
    """Compare every row of a mechanics FallBatch with the oracle at its point: (ties skipped, outcomes seen)."""
    phi, beta, theta = (np.ravel(x) for x in np.broadcast_arrays(phi, beta, theta))
    ties, outcomes = 0, []
    for k, row in enumerate(batch.results(part)):
        expected = oracle_fall(part, float(phi[k]), float(beta[k]), float(theta[k]), palm_length)
        if expected is None:
            ties += 1
            continue
        problem = mismatch(row, expected)
        assert problem is None, (f"{part.name}: fall at phi={phi[k]!r}, beta={beta[k]!r}, theta={theta[k]!r}, "
                                 f"palm_length={palm_length}: {problem}")
        outcomes.append(row.outcome)
    return ties, outcomes
