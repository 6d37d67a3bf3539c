"""Shadows of the equivalence regions in (phi, beta), and their boundaries.

The shadow of a state (edge e flush on palm P) is the set of cone configurations
(phi, beta) at which the state is stable (docs/cone-model.md). Its structure:

- Condition 3 (every contact on its palm) depends on phi only: in the cone frame
  the flush placement depends on phi only. With D the depth of the other palm's
  contact vertex below the flush edge's line, the contacts' palm coordinates are
  ``s = D cot(phi) + c`` (the flush edge's two vertices, constants c) and
  ``s = D / sin(phi)`` (the other contact), so ``s <= palm_length`` is a phi
  interval in closed form. (``s >= 0`` holds by construction.) D and c are read
  from the flush placement (:func:`mechanics.state_placements`, the source of
  :attr:`mechanics.RestPose.placement`) at each smooth span's middle, every span
  of every state in one call.
- At fixed phi the beta set is one interval: condition 1 is
  ``|beta| < pi/2 - phi/2`` and each of condition 2's inequalities
  ``a sin(beta) + b cos(beta) < 0`` (or ``> 0``) is, for ``|beta| < pi/2``,
  ``beta < atan(-b/a)`` or ``beta > atan(-b/a)`` depending on the sign of a
  (a, b from :func:`mechanics.flush_slopes`).
- a(phi), b(phi) are smooth between the openings at which the other palm's
  contact vertex changes (an edge of the part lies flush on the other palm too);
  those openings are known in closed form and split phi into smooth spans.

So a shadow is a union of pieces over phi intervals, each bounded below and above by
boundary curves ``beta = f(phi)`` tagged by the condition that bounds them, and by
vertical segments (constant phi) at the ends of the pieces. Every curve is a closed
form function of phi; the corners (where the bounding condition changes, where the
interval closes, where a curve meets a limit) are roots of closed form functions,
found by bracketing on a sample grid and refining to :data:`ROOT_TOLERANCE`. Only a
feature narrower than the grid spacing (:data:`SAMPLE_SPACING`) could be missed;
no boundary value is ever read off a grid.

All states are computed together, and so are several joint boxes
(:func:`compute_shadows_in_boxes`: the transition graph needs the joint domain's shadows
and the device limits'); every curve is evaluated by one closed form, :func:`curve_betas`.
"""

from __future__ import annotations

import enum
import math
import weakref
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Mapping, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import mechanics
from .conventions import Palm, StateId, catch_limit, flush_psi, flush_psis, palm_normal, wrap_angle
from .part import Part

#: Margin (rad) kept from the hinge's mathematical range (0, pi): the joint domain.
JOINT_DOMAIN_MARGIN = 1e-3

#: The joint domain in phi: the widest phi range a shadow is computed over.
PHI_DOMAIN: tuple[float, float] = (JOINT_DOMAIN_MARGIN, math.pi - JOINT_DOMAIN_MARGIN)

#: The beta range beyond which no opening catches a part (condition 1).
BETA_DOMAIN: tuple[float, float] = (-0.5 * math.pi, 0.5 * math.pi)

#: Accuracy (rad) to which corners of shadows are located.
ROOT_TOLERANCE = 1e-12

#: Largest spacing (rad) of the grid on which changes of the bounding condition are bracketed.
SAMPLE_SPACING = 0.05

#: Fewest grid samples per smooth span.
MIN_SAMPLES = 8

#: Spans shorter than this (rad) are left out (numerically coincident support switches).
MIN_SPAN = 1e-10

#: Boundary curves shorter than this (rad of phi) are merged into their neighbour.
MIN_CURVE = 1e-9

#: Boundary curves are evaluated this far (rad) inside their smooth span, where the
#: other palm's contact vertex is unambiguous.
SPAN_INSET = 1e-11

#: Spacing (rad) of the polyline through a boundary curve used for distances.
OUTLINE_SPACING = 2e-3

# Candidate bounds that do not bound (e.g. a slope condition that is an upper bound is no
# lower bound): -pi/2 and +pi/2, beyond the catch limits, and the values the bound tends
# to as it stops bounding (a -> 0), so that a candidate changes continuously there.
_NO_LOWER = -0.5 * math.pi
_NO_UPPER = 0.5 * math.pi


class BoundaryKind(enum.Enum):
    """Which condition bounds a shadow along a boundary."""

    CATCH = "catch"                  # condition 1: |beta| = pi/2 - phi/2 (leaving it drops the part)
    LEFT_SLOPE = "left_slope"        # condition 2: U's left derivative at the flush orientation is 0
    RIGHT_SLOPE = "right_slope"      # condition 2: U's right derivative at the flush orientation is 0
    PALM_LIMIT = "palm_limit"        # condition 3: a contact at the far end of its palm
    DEVICE_LIMIT = "device_limit"    # the joint range the shadow was computed in


class Side(enum.Enum):
    """Where a boundary lies relative to the shadow (and the motion that leaves across it)."""

    LOWER = "lower"          # beta = f(phi) below the shadow: tilting down leaves
    UPPER = "upper"          # beta = f(phi) above the shadow: tilting up leaves
    PHI_LOW = "phi_low"      # phi = const at the low-phi end: closing the cone leaves
    PHI_HIGH = "phi_high"    # phi = const at the high-phi end: opening the cone leaves


_LOWER_KINDS = (BoundaryKind.CATCH, BoundaryKind.LEFT_SLOPE, BoundaryKind.RIGHT_SLOPE, BoundaryKind.DEVICE_LIMIT)
_UPPER_KINDS = _LOWER_KINDS


def slope_bounds(slopes: tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike]
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Condition 2 as beta bounds: (left_lower, left_upper, right_lower, right_upper).

    From :func:`mechanics.flush_slopes`' (a_left, b_left, a_right, b_right): for
    ``|beta| < pi/2``, ``a_left sin(beta) + b_left cos(beta) < 0`` is ``beta < atan(-b/a)``
    when a > 0 (an upper bound) and ``beta > atan(-b/a)`` when a < 0 (a lower bound);
    the right derivative's ``> 0`` the other way round. A bound that does not apply is
    -pi/2 (lower) or +pi/2 (upper); a condition that holds for no beta gives lower bound pi/2.
    """
    a_left, b_left, a_right, b_right = (np.asarray(x, dtype=float) for x in slopes)

    def bounds(a: NDArray, b: NDArray, negative: bool) -> tuple[NDArray, NDArray]:
        # The condition is  s * (a tan(beta) + b) > 0  with s = -1 for "< 0", +1 for "> 0".
        s = -1.0 if negative else 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            level = np.arctan(-b / a)
        lower_when = s * a > 0.0             # beta > level
        upper_when = s * a < 0.0             # beta < level
        never = (a == 0.0) & (s * b <= 0.0)
        lower = np.where(lower_when, level, np.where(never, 0.5 * math.pi, _NO_LOWER))
        upper = np.where(upper_when, level, _NO_UPPER)
        return lower, upper

    left_lower, left_upper = bounds(a_left, b_left, negative=True)
    right_lower, right_upper = bounds(a_right, b_right, negative=False)
    return left_lower, left_upper, right_lower, right_upper


def solve_brackets(func: Callable[[NDArray, NDArray], NDArray], lower: ArrayLike, upper: ArrayLike,
                   tolerance: float = ROOT_TOLERANCE, max_iterations: int = 200, f_lower: ArrayLike | None = None,
                   f_upper: ArrayLike | None = None) -> NDArray[np.float64]:
    """Roots of a family of functions, one per bracket [lower[k], upper[k]] (vectorised).

    ``func(x, index)`` returns the values of the functions of brackets ``index`` at ``x``
    (arrays of the same length). Each must change sign (or vanish) over its bracket; it
    may jump (then the jump is found). Illinois regula falsi, bisecting where the secant
    step fails or a bracket shrank by less than half in three steps, and stepping at
    least ``tolerance / 2`` from the ends; only unfinished brackets are evaluated. Each
    bracket ends narrower than ``tolerance``. ``f_lower``, ``f_upper``: the functions'
    values at the brackets' ends, when the caller has them (else they are evaluated).
    """
    a = np.array(lower, dtype=float)
    b = np.array(upper, dtype=float)
    if a.size == 0:
        return a
    everything = np.arange(a.size)
    fa = func(a, everything) if f_lower is None else np.array(f_lower, dtype=float)
    fb = func(b, everything) if f_upper is None else np.array(f_upper, dtype=float)
    kept = np.zeros(a.size, dtype=int)      # Illinois: the end kept last time (-1 a, +1 b)
    width_before = b - a
    for iteration in range(max_iterations):
        index = np.flatnonzero((b - a > tolerance) & (fa != 0.0) & (fb != 0.0))
        if index.size == 0:
            break
        ai, bi, fai, fbi = a[index], b[index], fa[index], fb[index]
        with np.errstate(divide="ignore", invalid="ignore"):
            c = bi - fbi * (bi - ai) / (fbi - fai)
        bad = ~np.isfinite(c)
        if iteration % 3 == 2:
            bad |= bi - ai > 0.5 * width_before[index]
            width_before[index] = bi - ai
        # Step at least half the tolerance from either end, so that a root next to one end
        # closes the bracket instead of creeping towards it.
        c = np.clip(np.where(bad, 0.5 * (ai + bi), c), ai + 0.5 * tolerance, bi - 0.5 * tolerance)
        fc = func(c, index)
        move_a = np.sign(fc) == np.sign(fai)
        move_b = ~move_a
        # Illinois: halve the value kept at the end that stays twice in a row.
        fb[index] = np.where(move_a & (kept[index] == 1), 0.5 * fbi, fbi)
        fa[index] = np.where(move_b & (kept[index] == -1), 0.5 * fai, fai)
        a[index[move_a]], fa[index[move_a]] = c[move_a], fc[move_a]
        b[index[move_b]], fb[index[move_b]] = c[move_b], fc[move_b]
        kept[index] = np.where(move_a, 1, -1)
    return np.where(fa == 0.0, a, np.where(fb == 0.0, b, 0.5 * (a + b)))


# ----------------------------------------------------------------------------------------------
# Boundaries.

@dataclass(frozen=True, eq=False)
class BoundaryCurve:
    """A piece of a shadow's lower or upper boundary: ``beta = f(phi)`` for phi in [phi_start, phi_end].

    Attributes:
        state: the state whose shadow this bounds.
        kind: the bounding condition (CATCH, LEFT_SLOPE, RIGHT_SLOPE or DEVICE_LIMIT).
        side: LOWER or UPPER.
        phi_start, phi_end: the curve's phi interval.
        span: the smooth span (rad) of phi the curve's closed form holds in.
        other_vertex: the hull vertex on the other palm over the span (a slope curve's closed form takes it).
        level: the constant beta of a DEVICE_LIMIT curve.
    """

    part: Part
    state: StateId
    kind: BoundaryKind
    side: Side
    phi_start: float
    phi_end: float
    span: tuple[float, float]
    other_vertex: int
    level: float = 0.0

    def beta(self, phi: ArrayLike) -> NDArray[np.float64]:
        """The boundary's beta at ``phi`` (vectorised).

        Its closed form, which extends past [phi_start, phi_end] within the smooth span.
        """
        return curve_betas(self.part, mechanics.state_index(self.part, self.state), CURVE_KIND_CODES[self.kind],
                           self.side is Side.UPPER, phi, self.span[0], self.span[1], self.other_vertex, self.level)

    def __repr__(self) -> str:
        return (f"BoundaryCurve({self.state.label}, {self.kind.name}, {self.side.name}, "
                f"phi=[{self.phi_start:.6f}, {self.phi_end:.6f}])")


@dataclass(frozen=True)
class PhiBoundary:
    """A vertical piece of a shadow's boundary: phi = ``phi`` for beta in [beta_start, beta_end].

    ``side`` is PHI_LOW (closing the cone leaves the shadow) or PHI_HIGH (opening leaves it);
    ``kind`` is the condition that fails just beyond it.
    """

    state: StateId
    kind: BoundaryKind
    side: Side
    phi: float
    beta_start: float
    beta_end: float

    def __repr__(self) -> str:
        return (f"PhiBoundary({self.state.label}, {self.kind.name}, {self.side.name}, phi={self.phi:.6f}, "
                f"beta=[{self.beta_start:.6f}, {self.beta_end:.6f}])")


#: Codes of the kinds of boundary curves in :func:`curve_betas`.
CURVE_KIND_CODES = {BoundaryKind.CATCH: 0, BoundaryKind.LEFT_SLOPE: 1, BoundaryKind.RIGHT_SLOPE: 2,
                    BoundaryKind.DEVICE_LIMIT: 3}


def curve_betas(part: Part, state_index: ArrayLike, kind: ArrayLike, upper: ArrayLike, phi: ArrayLike,
                span_low: ArrayLike, span_high: ArrayLike, other_vertex: ArrayLike,
                level: ArrayLike) -> NDArray[np.float64]:
    """Closed forms of many boundary curves' beta at ``phi`` (elementwise, broadcast; phi clamped into the span).

    Curve k is of state ``all_states(part)[state_index[k]]``, of kind ``kind[k]`` (see
    :data:`CURVE_KIND_CODES`), an upper curve where ``upper[k]``, in the smooth span
    [span_low[k], span_high[k]] with hull vertex ``other_vertex[k]`` on the other palm, at
    constant ``level[k]`` for a DEVICE_LIMIT curve. A slope curve is where its one-sided
    slope vanishes (see :func:`slope_bounds`).
    """
    return CurveTable.of(part, state_index, kind, upper, span_low, span_high, other_vertex, level).betas(phi)


class CurveTable(NamedTuple):
    """The phi-independent constants of :func:`curve_betas` for many curves, to evaluate them at many phi.

    ``low`` and ``high`` are the span's ends moved SPAN_INSET inside, ``catch`` and ``limit`` mark
    CATCH and DEVICE_LIMIT curves, ``slopes`` the constants of their slope closed form.
    """

    low: NDArray
    high: NDArray
    catch: NDArray[np.bool_]
    limit: NDArray[np.bool_]
    upper: NDArray[np.bool_]
    level: NDArray
    slopes: mechanics.SlopeLevelTable

    @classmethod
    def of(cls, part: Part, state_index: ArrayLike, kind: ArrayLike, upper: ArrayLike, span_low: ArrayLike,
           span_high: ArrayLike, other_vertex: ArrayLike, level: ArrayLike) -> "CurveTable":
        """The table of the curves :func:`curve_betas` takes (broadcast over the arguments)."""
        kind = np.asarray(kind)
        return cls(np.asarray(span_low) + SPAN_INSET, np.asarray(span_high) - SPAN_INSET,
                   kind == CURVE_KIND_CODES[BoundaryKind.CATCH], kind == CURVE_KIND_CODES[BoundaryKind.DEVICE_LIMIT],
                   np.asarray(upper), np.asarray(level),
                   mechanics.slope_level_table(part, state_index, kind == CURVE_KIND_CODES[BoundaryKind.RIGHT_SLOPE],
                                               other_vertex))

    def select(self, rows: NDArray) -> "CurveTable":
        """The curves ``rows`` (of a one-dimensional table)."""
        return CurveTable(*(column[rows] for column in self[:-1]), self.slopes.select(rows))

    def betas(self, phi: ArrayLike) -> NDArray[np.float64]:
        """The curves' beta at ``phi`` (broadcast; :func:`curve_betas`)."""
        phi = np.asarray(phi, dtype=float)
        slope_zero = mechanics.slope_levels(self.slopes, np.clip(phi, self.low, self.high))
        catch = np.asarray(catch_limit(phi), dtype=float)
        return np.where(self.catch, np.where(self.upper, catch, -catch), np.where(self.limit, self.level, slope_zero))


# ----------------------------------------------------------------------------------------------
# Shadows.

@dataclass(frozen=True, eq=False)
class ShadowPiece:
    """The shadow over one phi interval: ``lower(phi) < beta < upper(phi)``.

    ``lower`` and ``upper`` are the boundary curves covering [phi_start, phi_end], in
    increasing phi.
    """

    phi_start: float
    phi_end: float
    lower: tuple[BoundaryCurve, ...]
    upper: tuple[BoundaryCurve, ...]

    def bounds(self, phi: ArrayLike) -> tuple[NDArray, NDArray]:
        """(lower, upper) beta bounds at ``phi`` (vectorised; NaN outside the piece)."""
        phi = np.asarray(phi, dtype=float)
        result = []
        for curves in (self.lower, self.upper):
            values = np.full(phi.shape, np.nan)
            for curve in curves:
                inside = (phi >= curve.phi_start) & (phi <= curve.phi_end)
                if inside.any():
                    values[inside] = curve.beta(phi[inside])
            result.append(values)
        return result[0], result[1]


class _ShadowCells:
    """A shadow's boundary curves as arrays over cells of phi: its bounds at many phis in a few numpy calls.

    The cells partition the phi axis (one starts at each curve start, after each piece a cell
    with no curves); in a cell, phi has the same lower and the same upper curve, the ones
    :meth:`Shadow.beta_bounds` takes: those of the first piece containing phi and, in it, the
    last curve containing it (:meth:`ShadowPiece.bounds` lets a later curve overwrite an
    earlier one at their shared end). The curves are evaluated from one :class:`CurveTable`
    (:func:`curve_betas`'s constants), made once.
    """

    #: Rows of ``cells``: curve code, upper curve (1.0) or lower (0.0), DEVICE_LIMIT level, the smooth span's
    #: ends, the other palm's contact vertex over the span, the curve's ends.
    CODE, UPPER, LEVEL, SPAN_LOW, SPAN_HIGH, OTHER_VERTEX, CURVE_START, CURVE_END = range(8)
    #: Code of the cells outside the shadow.
    NONE = len(CURVE_KIND_CODES)

    def __init__(self, part: Part, state: StateId, pieces: tuple[ShadowPiece, ...]) -> None:
        outside = [float(self.NONE), 0.0, 0.0, 1.0, 1.0, 0.0, math.inf, -math.inf]     # contains no phi
        starts: list[float] = []
        columns: list[list[list[float]]] = []           # per cell: the rows for the lower, the upper curve
        taken = -math.inf                                 # phis up to here belong to an earlier piece
        for piece in pieces:
            for x in sorted({c.phi_start for c in piece.lower + piece.upper}):
                rows = []
                for curves in (piece.lower, piece.upper):
                    c = [c for c in curves if c.phi_start <= x][-1]
                    rows.append([float(CURVE_KIND_CODES[c.kind]), float(c.side is Side.UPPER), c.level, c.span[0],
                                 c.span[1], float(c.other_vertex), c.phi_start, c.phi_end])
                starts.append(max(x, float(np.nextafter(taken, math.inf))))
                columns.append(rows)
            taken = max(taken, piece.phi_end)
            starts.append(float(np.nextafter(taken, math.inf)))
            columns.append([outside, outside])
        # Cells that start at the same phi: the last one wins (searchsorted), as in the pieces.
        self.starts = np.array(starts)
        self.cells = np.array(columns).transpose(2, 1, 0)          # (row, side, cell)
        # The curves' constants (curve_betas), made once: the lower curves of all cells, then the upper ones.
        code, upper, level, span_low, span_high, vertex = (self.cells[row].ravel() for row in (
            self.CODE, self.UPPER, self.LEVEL, self.SPAN_LOW, self.SPAN_HIGH, self.OTHER_VERTEX))
        self.table = CurveTable.of(part, np.full(code.shape, mechanics.state_index(part, state)), code, upper > 0.0,
                                   span_low, span_high, vertex.astype(np.intp), level)

    def bounds(self, phi: NDArray) -> NDArray[np.float64]:
        """(2, n): the lower and the upper bound at the phis ``phi`` (n,) (NaN outside the shadow)."""
        # Before the first cell, and NaN, index the last cell: outside the shadow.
        cell = np.searchsorted(self.starts, phi, side="right") - 1
        start, end = self.cells[self.CURVE_START:, :, cell]
        rows = np.concatenate([cell, cell + len(self.starts)])
        values = self.table.select(rows).betas(np.concatenate([phi, phi])).reshape(2, -1)
        return np.where((phi >= start) & (phi <= end), values, np.nan)


@dataclass(frozen=True, eq=False)
class Shadow:
    """The shadow of one state's equivalence region in (phi, beta), within a joint box.

    Attributes:
        part: the part.
        state: the state (edge, palm).
        palm_length: the palm length of condition 3, m.
        phi_range, beta_range: the box of joint values the shadow was computed in.
        pieces: the shadow over disjoint (or touching) phi intervals, in increasing phi.
        phi_boundaries: the vertical parts of its boundary.
    """

    part: Part
    state: StateId
    palm_length: float
    phi_range: tuple[float, float]
    beta_range: tuple[float, float]
    pieces: tuple[ShadowPiece, ...]
    phi_boundaries: tuple[PhiBoundary, ...] = field(default=())

    @property
    def is_empty(self) -> bool:
        """True when the state is stable nowhere in the box."""
        return not self.pieces

    @property
    def curves(self) -> tuple[BoundaryCurve, ...]:
        """All lower and upper boundary curves, piece by piece."""
        return tuple(c for piece in self.pieces for c in piece.lower + piece.upper)

    @property
    def boundaries(self) -> tuple[BoundaryCurve | PhiBoundary, ...]:
        """The whole boundary: the curves and the vertical segments."""
        return self.curves + self.phi_boundaries

    @property
    def phi_extent(self) -> tuple[float, float] | None:
        """Smallest and largest phi of the shadow, or None when it is empty."""
        return (self.pieces[0].phi_start, self.pieces[-1].phi_end) if self.pieces else None

    def beta_bounds(self, phi: ArrayLike) -> tuple[NDArray, NDArray]:
        """(lower, upper) beta bounds of the shadow at ``phi`` (vectorised; NaN where it is empty).

        Those of the first piece containing phi (:meth:`ShadowPiece.bounds`), evaluated for
        all phis and curves at once from the shadow's cells (:class:`_ShadowCells`).
        """
        phi = np.asarray(phi, dtype=float)
        cells = self._cells
        if cells is None:
            return np.full(phi.shape, np.nan), np.full(phi.shape, np.nan)
        lower, upper = cells.bounds(phi.ravel())
        return lower.reshape(phi.shape), upper.reshape(phi.shape)

    def connected_extent(self, phi: float, beta: float) -> tuple[float, float] | None:
        """The phi extent of the connected part of the shadow that holds (phi, beta); None when it is outside.

        Neighbouring pieces connect where they touch and their beta intervals there overlap (the l
        bracket's e3/right is two parts at phi = pi/2: where the support switches, the intervals are
        disjoint).
        """
        for k, piece in enumerate(self.pieces):
            if piece.phi_start <= phi <= piece.phi_end:
                low, high = piece.bounds(phi)
                if low < beta < high:
                    first, last = next(part for part in self._connected_parts if part[0] <= k <= part[1])
                    return self.pieces[first].phi_start, self.pieces[last].phi_end
        return None

    @property
    def is_connected(self) -> bool:
        """Whether the shadow is one connected part (or empty): :meth:`connected_extent` is then its extent."""
        return len(self._connected_parts) <= 1

    @cached_property
    def _connected_parts(self) -> tuple[tuple[int, int], ...]:
        """The (first, last) indices of the runs of pieces that connect (:meth:`connected_extent`), made once."""
        parts, first = [], 0
        for k in range(len(self.pieces) - 1):
            left, right = self.pieces[k], self.pieces[k + 1]
            (low_left, high_left), (low_right, high_right) = left.bounds(left.phi_end), right.bounds(left.phi_end)
            if right.phi_start > left.phi_end or not max(low_left, low_right) < min(high_left, high_right):
                parts.append((first, k))
                first = k + 1
        return tuple(parts + [(first, len(self.pieces) - 1)]) if self.pieces else ()

    @cached_property
    def _cells(self) -> "_ShadowCells | None":
        """The pieces and curves as arrays (None when the shadow is empty)."""
        return _ShadowCells(self.part, self.state, self.pieces) if self.pieces else None

    def contains(self, phi: ArrayLike, beta: ArrayLike) -> NDArray[np.bool_]:
        """True where (phi, beta) lies strictly inside the shadow (vectorised)."""
        phi, beta = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(beta, dtype=float))
        return self._strictly_inside(phi, beta, *self.beta_bounds(phi))

    def _strictly_inside(self, phi: NDArray, beta: NDArray, lower: NDArray, upper: NDArray) -> NDArray[np.bool_]:
        """Inside, given the beta bounds at phi: between them and on no vertical boundary."""
        with np.errstate(invalid="ignore"):
            inside = (beta > lower) & (beta < upper)
        if self.phi_boundaries:
            b = self.vertical_table
            on = phi[..., None] == b[0]
            if on.any():            # rarely: a phi exactly that of a vertical boundary
                on &= (beta[..., None] >= b[1]) & (beta[..., None] <= b[2])
                inside &= ~on.any(-1)
        return inside

    @cached_property
    def vertical_table(self) -> NDArray[np.float64]:
        """The vertical boundaries as rows phi, beta_start, beta_end (3, K); computed once."""
        return np.array([[b.phi, b.beta_start, b.beta_end] for b in self.phi_boundaries]).T.reshape(3, -1)

    @cached_property
    def curve_openings(self) -> NDArray[np.float64]:
        """The openings phi at which its boundary curves start or end (where two meet in a corner), sorted; once."""
        return np.unique([(curve.phi_start, curve.phi_end) for curve in self.curves]).astype(float)

    def tilt_clearance(self, phi: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
        """How far beta can change at fixed phi before leaving: min(beta - lower, upper - beta).

        Negative outside the beta interval, NaN where the shadow is empty at phi.
        """
        lower, upper = self.beta_bounds(phi)
        beta = np.asarray(beta, dtype=float)
        return np.minimum(beta - lower, upper - beta)

    def interior_tilt_clearance(self, phi: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
        """:meth:`tilt_clearance` where :meth:`contains` holds, -inf elsewhere (the bounds evaluated once).

        So ``interior_tilt_clearance(phi, beta) >= t`` is
        ``contains(phi, beta) & (tilt_clearance(phi, beta) >= t)`` for any t >= 0.
        """
        return self.clearances(phi, beta)[1]

    def clearances(self, phi: ArrayLike, beta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`tilt_clearance` and :meth:`interior_tilt_clearance` at once (the bounds evaluated once)."""
        phi, beta = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(beta, dtype=float))
        lower, upper = self.beta_bounds(phi)
        clearance = np.minimum(beta - lower, upper - beta)
        return clearance, np.where(self._strictly_inside(phi, beta, lower, upper), clearance, -np.inf)

    @cached_property
    def _outline_segments(self) -> NDArray[np.float64]:
        """The boundary as line segments (K, 2, 2) of (phi, beta) points (polyline through the curves)."""
        segments = []
        for curve in self.curves:
            count = max(2, int(math.ceil((curve.phi_end - curve.phi_start) / OUTLINE_SPACING)) + 1)
            phi = np.linspace(curve.phi_start, curve.phi_end, count)
            points = np.stack([phi, curve.beta(phi)], -1)
            segments.append(np.stack([points[:-1], points[1:]], 1))
        for b in self.phi_boundaries:
            segments.append(np.array([[[b.phi, b.beta_start], [b.phi, b.beta_end]]]))
        return np.concatenate(segments) if segments else np.zeros((0, 2, 2))

    def distance_to_boundary(self, phi: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
        """Euclidean distance (rad, in the (phi, beta) plane) to the shadow's boundary (vectorised).

        The curves are followed by a polyline with vertices :data:`OUTLINE_SPACING` apart,
        so the distance is accurate to about 1e-6 rad. Infinite when the shadow is empty.
        """
        phi, beta = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(beta, dtype=float))
        segments = self._outline_segments
        if len(segments) == 0:
            return np.full(phi.shape, np.inf)
        points = np.stack([phi.ravel(), beta.ravel()], -1)[:, None, :]
        start, delta = segments[None, :, 0, :], segments[None, :, 1, :] - segments[None, :, 0, :]
        length2 = np.maximum(np.sum(delta * delta, -1), 1e-300)
        t = np.clip(np.sum((points - start) * delta, -1) / length2, 0.0, 1.0)
        nearest = start + t[..., None] * delta
        return np.sqrt(np.min(np.sum((points - nearest) ** 2, -1), axis=1)).reshape(phi.shape)

    def clearance(self, phi: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
        """Signed distance to the boundary: positive inside the shadow, negative outside (vectorised)."""
        distance = self.distance_to_boundary(phi, beta)
        return np.where(self.contains(phi, beta), distance, -distance)

    def outline_polygons(self, spacing: float = OUTLINE_SPACING) -> list[NDArray[np.float64]]:
        """Closed (phi, beta) polygons, one per piece, for drawing (lower curve out, upper curve back)."""
        polygons = []
        for piece in self.pieces:
            count = max(2, int(math.ceil((piece.phi_end - piece.phi_start) / spacing)) + 1)
            phi = np.linspace(piece.phi_start, piece.phi_end, count)
            lower, upper = piece.bounds(phi)
            polygons.append(np.concatenate([np.stack([phi, lower], -1), np.stack([phi[::-1], upper[::-1]], -1)]))
        return polygons

    def __repr__(self) -> str:
        extent = "empty" if self.is_empty else f"phi in [{self.phi_extent[0]:.4f}, {self.phi_extent[1]:.4f}]"
        return f"Shadow({self.state.label}, {len(self.pieces)} pieces, {extent})"


# ----------------------------------------------------------------------------------------------
# Computing a shadow.

_SWITCH_CACHE: "weakref.WeakKeyDictionary[Part, dict[StateId, NDArray[np.float64]]]" = weakref.WeakKeyDictionary()


def support_switch_openings(part: Part, state: StateId) -> NDArray[np.float64]:
    """Openings phi in (0, pi) at which the other palm's contact vertex of ``state`` changes.

    At the flush orientation the other palm's outward normal -n_Q points, in the part
    frame, in a direction that turns linearly with phi; the contact vertex changes where
    that direction crosses an edge normal (an edge lies flush on the other palm too).
    Cached per Part object (as :mod:`mechanics` caches its tables; a graph asks for every
    state's three times): the array is read-only.
    """
    known = _SWITCH_CACHE.setdefault(part, {})
    openings = known.get(state)
    if openings is None:
        openings = known[state] = _support_switch_openings(part, state)
        openings.flags.writeable = False
    return openings


def _support_switch_openings(part: Part, state: StateId) -> NDArray[np.float64]:
    """:func:`support_switch_openings`, computed."""
    other = state.palm.other

    def direction(phi: float) -> float:
        normal = palm_normal(phi, other)
        return math.atan2(-normal[1], -normal[0]) - float(flush_psi(state.edge_normal_angle, state.palm, phi))

    start = direction(0.0)
    rate = float(wrap_angle(direction(1.0) - start))          # +1 or -1 rad per rad of phi
    openings = np.mod((part.edge_normal_angles - start) / rate, 2.0 * math.pi / abs(rate))
    return np.sort(openings[(openings > 0.0) & (openings < math.pi)])


@dataclass(frozen=True)
class _Span:
    """A smooth span of one state's phi and the part of it where condition 3 holds."""

    start: float
    end: float
    on_palm: tuple[float, float] | None                               # condition 3's interval, or None
    end_kinds: tuple[BoundaryKind | None, BoundaryKind | None]        # what ends it; None: a support switch


def _on_palm_interval(start: float, end: float, placement: tuple[float, float, float],
                      palm_length: float) -> tuple[tuple[float, float] | None, list[BoundaryKind | None]]:
    """Condition 3's phi interval within a smooth span, in closed form (None when it is empty).

    ``placement``: (s_first, s_second, s_other) of the state's flush placement at the span's middle.
    """
    kinds: list[BoundaryKind | None] = [None, None]
    if math.isinf(palm_length):
        return (start, end), kinds
    middle = 0.5 * (start + end)
    first, second, other = placement
    # s_other = D / sin(phi), D >= 0: a vertex in the hinge gives D = 0 (or -1e-18 by rounding, which would turn
    # the atan2 below from pi to -pi: a flush contact beyond a short palm's end then seemed on it at every phi)
    depth = max(0.0, other * math.sin(middle))
    if depth > palm_length:
        return None, kinds
    cot = math.cos(middle) / math.sin(middle)
    low, high = start, end
    reach = math.asin(depth / palm_length)                # D / sin(phi) <= L: reach <= phi <= pi - reach
    # s = D cot(phi) + c <= L  <=>  phi >= atan2(D, L - c)
    for bound in (math.atan2(depth, palm_length - (s - depth * cot)) for s in (first, second)):
        if bound > low:
            low, kinds[0] = bound, BoundaryKind.PALM_LIMIT
    if reach > low:
        low, kinds[0] = reach, BoundaryKind.PALM_LIMIT
    if math.pi - reach < high:
        high, kinds[1] = math.pi - reach, BoundaryKind.PALM_LIMIT
    return ((low, high), kinds) if high - low > MIN_SPAN else (None, [None, None])


def _state_spans(part: Part, jobs: list[tuple[StateId, tuple[float, float]]], palm_length: float,
                 switches: Mapping[StateId, NDArray[np.float64]]) -> list[list[_Span]]:
    """Per job (a state and a phi range): its smooth spans in the range, with condition 3's interval in each.

    ``switches[state]``: the state's :func:`support_switch_openings`. The flush placements at the
    spans' middles (condition 3's D and c) are read in one call for all jobs.
    """
    bounds = []                                     # (job, start, end) of every span
    for job, (state, (low, high)) in enumerate(jobs):
        cuts = np.concatenate([[low], switches[state][(switches[state] > low) & (switches[state] < high)],
                               [high]]).tolist()
        bounds.extend((job, start, end) for start, end in zip(cuts[:-1], cuts[1:]) if end - start > MIN_SPAN)
    if math.isinf(palm_length) or not bounds:
        placements = [(math.nan, math.nan, math.nan)] * len(bounds)     # condition 3 always holds
    else:
        index = [mechanics.state_index(part, jobs[job][0]) for job, _, _ in bounds]
        placement = mechanics.state_placements(part, index, [0.5 * (start + end) for _, start, end in bounds])
        placements = list(zip(placement.s_first.tolist(), placement.s_second.tolist(), placement.s_other.tolist()))
    spans: list[list[_Span]] = [[] for _ in jobs]
    for (job, start, end), placement in zip(bounds, placements):
        low, high = jobs[job][1]
        on_palm, kinds = _on_palm_interval(start, end, placement, palm_length)
        if on_palm is not None:
            kinds = [kind or (BoundaryKind.DEVICE_LIMIT if phi in (low, high) else None)
                     for kind, phi in zip(kinds, on_palm)]
        spans[job].append(_Span(start, end, on_palm, (kinds[0], kinds[1])))
    return spans


def palm_limit_openings(part: Part, state: StateId, palm_length: float) -> NDArray[np.float64]:
    """Openings phi in the joint domain at which condition 3 of ``state`` starts or stops holding.

    Closed form (see the module docstring); empty for an infinite palm.
    """
    return states_palm_limit_openings(part, [state], palm_length)[0]


def states_palm_limit_openings(part: Part, states: list[StateId], palm_length: float) -> list[NDArray[np.float64]]:
    """:func:`palm_limit_openings` of several states, computed together (one placement call)."""
    if math.isinf(palm_length):
        return [np.zeros(0) for _ in states]
    switches = {state: support_switch_openings(part, state) for state in states}
    result = []
    for state_spans in _state_spans(part, [(state, PHI_DOMAIN) for state in states], palm_length, switches):
        merged: list[list[float]] = []
        for span in state_spans:
            if span.on_palm is None:
                continue
            if merged and abs(span.on_palm[0] - merged[-1][1]) <= ROOT_TOLERANCE:
                merged[-1][1] = span.on_palm[1]
            else:
                merged.append(list(span.on_palm))
        result.append(np.array([phi for interval in merged for phi in interval if phi not in PHI_DOMAIN]))
    return result


class _Envelope:
    """The candidate bounds of several owners (a state in a beta range each), evaluated together (vectorised)."""

    def __init__(self, part: Part, states: list[StateId], beta_range: list[tuple[float, float]]) -> None:
        self.part, self.states, self.beta_range = part, states, beta_range
        self.index = np.array([mechanics.state_index(part, state) for state in states], dtype=np.intp)
        self.beta_low, self.beta_high = np.array(beta_range, dtype=float).reshape(-1, 2).T

    def candidates(self, phi: NDArray, owner: NDArray) -> tuple[NDArray, NDArray]:
        """Lower and upper candidate bounds, (4, n) each, rows in the order of ``_LOWER_KINDS``.

        ``owner[k]`` is the index (in ``states``) of the state evaluated at ``phi[k]``.
        """
        slopes = mechanics.state_slopes(self.part, self.index[owner], phi)
        left_lower, left_upper, right_lower, right_upper = slope_bounds(slopes)
        catch = np.asarray(catch_limit(phi), dtype=float)
        lower = np.stack([-catch, left_lower, right_lower, self.beta_low[owner]])
        upper = np.stack([catch, left_upper, right_upper, self.beta_high[owner]])
        return lower, upper

    def interval(self, phi: NDArray, owner: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """(lower bound, upper bound, index of the lower condition, index of the upper condition)."""
        lower, upper = self.candidates(phi, owner)
        return lower.max(0), upper.min(0), lower.argmax(0), upper.argmin(0)


@dataclass(frozen=True)
class _Segment:
    """A phi interval of one state, inside one smooth span, where condition 3 holds."""

    owner: int
    span_index: int
    start: float
    end: float
    span: tuple[float, float]
    end_kinds: tuple[BoundaryKind | None, BoundaryKind | None]


def concatenated_grids(owner: NDArray[np.intp], low: NDArray, high: NDArray,
                       counts: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """``np.linspace(low[k], high[k], counts[k])`` for every k, concatenated, with the owner of each point.

    One vectorised expression for many grids (the shadows' corner search, the graph's boundary paths).
    """
    rows = np.repeat(np.arange(len(owner)), counts)
    step = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
    values = low[rows] + step * ((high - low) / (counts - 1))[rows]
    values[np.cumsum(counts) - 1] = high
    return owner[rows], values


_GAP, _LOWER_SWITCH, _UPPER_SWITCH = 0, 1, 2


def _find_corners(envelope: _Envelope, segments: list[_Segment]) -> list[tuple[list, list, list]]:
    """Per segment: the exact phis where the interval closes or opens, or its bounding conditions change.

    Roots of closed-form functions bracketed on a grid. First the interval's ends (roots
    of upper - lower), then the changes of bounding condition inside the open parts only:
    there every candidate bound is continuous (a bound jumps only where its condition
    holds for no beta, which empties the interval).
    """
    # Each segment's grid: np.linspace from just inside its start to just inside its end (all in one expression).
    start, end = np.array([seg.start for seg in segments]), np.array([seg.end for seg in segments])
    counts = np.maximum(MIN_SAMPLES, np.ceil((end - start) / SAMPLE_SPACING).astype(int) + 1)
    inset = np.minimum(SPAN_INSET, 0.25 * (end - start))
    low, high = start + inset, end - inset
    where, phi = concatenated_grids(np.arange(len(segments)), low, high, counts)
    owner_of_segment = np.array([seg.owner for seg in segments])
    lower, upper = envelope.candidates(phi, owner_of_segment[where])
    gap = upper.min(0) - lower.max(0)
    same = where[:-1] == where[1:]
    cells = np.flatnonzero(same & (np.sign(gap[:-1]) * np.sign(gap[1:]) < 0))
    found: list[tuple[list, list, list]] = [([], [], []) for _ in segments]

    def gap_function(x: NDArray, index: NDArray) -> NDArray:
        lo, hi = envelope.candidates(x, owner_of_segment[where[cells[index]]])
        return hi.min(0) - lo.max(0)

    gap_roots = solve_brackets(gap_function, phi[cells], phi[cells + 1], f_lower=gap[cells], f_upper=gap[cells + 1])
    for cell, root in zip(cells, gap_roots):
        found[where[cell]][_GAP].append(float(root))

    # The grid with the interval's ends added, and the cells where the interval is open.
    phi = np.concatenate([phi, gap_roots])
    where = np.concatenate([where, where[cells]])
    order = np.lexsort((phi, where))
    phi, where = phi[order], where[order]
    lower, upper = envelope.candidates(phi, owner_of_segment[where])
    gap = upper.min(0) - lower.max(0)
    open_cells = (where[:-1] == where[1:]) & (gap[:-1] >= -1e-9) & (gap[1:] >= -1e-9)
    brackets = []                    # (x0, x1, what, i, j, segment)
    for what, best in ((_LOWER_SWITCH, lower.argmax(0)), (_UPPER_SWITCH, upper.argmin(0))):
        brackets += [(phi[k], phi[k + 1], what, int(best[k]), int(best[k + 1]), where[k])
                     for k in np.flatnonzero(open_cells & (best[:-1] != best[1:]))]
    while brackets:
        x0, x1, what, i, j, seg = (np.array(column) for column in zip(*brackets))
        owners = owner_of_segment[seg]

        def switch_function(x: NDArray, index: NDArray) -> NDArray:
            lo, hi = envelope.candidates(x, owners[index])
            rows = np.arange(len(index))
            ii, jj = i[index], j[index]
            return np.where(what[index] == _LOWER_SWITCH, lo[ii, rows] - lo[jj, rows], hi[jj, rows] - hi[ii, rows])

        roots = solve_brackets(switch_function, x0, x1)
        lo, hi = envelope.candidates(roots, owners)
        split = []
        for n, (a, b, kind, ci, cj, segment) in enumerate(brackets):
            r = float(roots[n])
            table = lo[:, n] if kind == _LOWER_SWITCH else -hi[:, n]
            best = int(np.argmax(table))
            if best not in (ci, cj) and table[best] - table[ci] > 1e-12 and b - a > 4 * ROOT_TOLERANCE:
                # A third condition bounds at the crossing: split the bracket there.
                split += [(a, r, kind, ci, best, segment), (r, b, kind, best, cj, segment)]
            else:
                found[segment][kind].append(r)
        brackets = split
    return [(sorted(g), sorted(lo_), sorted(hi_)) for g, lo_, hi_ in found]


def _inside(phi: float, span: tuple[float, float]) -> float:
    """Phi moved just inside a smooth span (where the other palm's contact vertex is unambiguous)."""
    return min(max(phi, span[0] + SPAN_INSET), span[1] - SPAN_INSET)


@dataclass
class _PieceDraft:
    """A piece of a shadow before its curves are tagged."""

    segment: _Segment
    start: float
    end: float
    start_closes: bool          # the beta interval closes to a point at the start
    end_closes: bool
    lower_cuts: list[float]
    upper_cuts: list[float]


def compute_shadows(part: Part, palm_length: float = math.inf, phi_range: tuple[float, float] = PHI_DOMAIN,
                    beta_range: tuple[float, float] = BETA_DOMAIN,
                    states: list[StateId] | None = None) -> dict[StateId, Shadow]:
    """The shadows of ``states`` (default: all, in :func:`mechanics.all_states` order).

    Each is computed within ``phi_range`` x ``beta_range`` with that palm length; all
    states are evaluated together (vectorised).

    Raises:
        ValueError: an empty range, phi outside (0, pi), or a palm length that is not positive.
    """
    return compute_shadows_in_boxes(part, palm_length, [(phi_range, beta_range)], states)[0]


def compute_shadows_in_boxes(part: Part, palm_length: float,
                             boxes: list[tuple[tuple[float, float], tuple[float, float]]],
                             states: list[StateId] | None = None) -> list[dict[StateId, Shadow]]:
    """:func:`compute_shadows` in several (phi_range, beta_range) boxes at once, one dict per box.

    Every (state, box) is computed as :func:`compute_shadows` computes it alone, all of them in
    the same vectorised evaluations (the numpy calls' fixed cost is paid once, not per box).

    Raises:
        ValueError: an empty range, phi outside (0, pi), or a palm length that is not positive.
    """
    checked = []
    for phi_range, beta_range in boxes:
        phi_lo, phi_hi = float(phi_range[0]), float(phi_range[1])
        beta_lo, beta_hi = float(beta_range[0]), float(beta_range[1])
        if not 0.0 < phi_lo < phi_hi < math.pi:
            raise ValueError(f"phi_range must satisfy 0 < min < max < pi, got {phi_range}")
        if not beta_lo < beta_hi:
            raise ValueError(f"beta_range must satisfy min < max, got {beta_range}")
        checked.append(((phi_lo, phi_hi), (beta_lo, beta_hi)))
    if not palm_length > 0.0:
        raise ValueError(f"palm_length must be positive, got {palm_length}")
    states = mechanics.all_states(part) if states is None else list(states)
    # Owner k: state states[k % len(states)] in box checked[k // len(states)].
    jobs = [(state, box) for box in checked for state in states]
    envelope = _Envelope(part, [state for state, _ in jobs], [box[1] for _, box in jobs])
    switches = {state: support_switch_openings(part, state) for state in states}
    spans = _state_spans(part, [(state, box[0]) for state, box in jobs], palm_length, switches)
    segments = [_Segment(owner, k, span.on_palm[0], span.on_palm[1], (span.start, span.end), span.end_kinds)
                for owner, state_spans in enumerate(spans) for k, span in enumerate(state_spans)
                if span.on_palm is not None]
    corners = _find_corners(envelope, segments) if segments else []

    # Where the beta interval is open: between consecutive corner phis (tested at the middle).
    cut_lists = [[seg.start, *gaps, seg.end] for seg, (gaps, _, _) in zip(segments, corners)]
    middles, owners = _middles(cut_lists, [seg.owner for seg in segments])
    low, high, _, _ = envelope.interval(middles, owners)
    drafts: list[_PieceDraft] = []
    k = 0
    for seg, cuts, (_, lower_cuts, upper_cuts) in zip(segments, cut_lists, corners):
        for n in range(len(cuts) - 1):
            if high[k] > low[k] and cuts[n + 1] - cuts[n] > MIN_SPAN:
                drafts.append(_PieceDraft(seg, cuts[n], cuts[n + 1], n > 0, n < len(cuts) - 2,
                                          lower_cuts, upper_cuts))
            k += 1

    pieces = _tag_pieces(part, envelope, drafts)
    by_owner: dict[int, list[tuple[ShadowPiece, _PieceDraft]]] = {owner: [] for owner in range(len(jobs))}
    for piece, draft in zip(pieces, drafts):
        by_owner[draft.segment.owner].append((piece, draft))
    boundaries = _phi_boundaries(envelope, by_owner, spans)
    shadows = [(state, Shadow(part, state, float(palm_length), box[0], box[1],
                              tuple(piece for piece, _ in by_owner[owner]), tuple(boundaries[owner])))
               for owner, (state, box) in enumerate(jobs)]
    return [dict(shadows[n * len(states):(n + 1) * len(states)]) for n in range(len(checked))]


def _middles(cut_lists: list[list[float]], owners: list[int]) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """The middles between consecutive cuts of every list, concatenated, with the owner of the list of each."""
    counts = np.array([len(cuts) for cuts in cut_lists], dtype=np.intp)
    cuts = np.array([x for c in cut_lists for x in c], dtype=float)
    within = np.ones(max(len(cuts) - 1, 0), dtype=bool)
    within[np.cumsum(counts)[:-1] - 1] = False          # (no middle between one list's last cut and the next's first)
    return (0.5 * (cuts[:-1] + cuts[1:]))[within], np.repeat(np.array(owners, dtype=np.intp), counts - 1)


def _tag_pieces(part: Part, envelope: _Envelope, drafts: list[_PieceDraft]) -> list[ShadowPiece]:
    """Split each piece's lower and upper boundary where the bounding condition changes, and tag it."""
    cut_sets = []
    for draft in drafts:
        for switches in (draft.lower_cuts, draft.upper_cuts):
            cuts = [draft.start]
            for x in switches:      # curves shorter than MIN_CURVE (a switch at a corner) are left out
                if cuts[-1] + MIN_CURVE < x < draft.end - MIN_CURVE:
                    cuts.append(x)
            cut_sets.append([*cuts, draft.end])
    if not cut_sets:
        return []
    middles, owners = _middles(cut_sets, [drafts[n // 2].segment.owner for n in range(len(cut_sets))])
    _, _, lower_index, upper_index = envelope.interval(middles, owners)
    other_vertices = _other_vertices(part, [envelope.states[d.segment.owner] for d in drafts],
                                     [d.segment.span for d in drafts])
    pieces, k = [], 0
    for n, draft in enumerate(drafts):
        owner, span = draft.segment.owner, draft.segment.span
        state = envelope.states[owner]
        sides = []
        for side, cuts, index in ((Side.LOWER, cut_sets[2 * n], lower_index),
                                  (Side.UPPER, cut_sets[2 * n + 1], upper_index)):
            level = envelope.beta_range[owner][0 if side is Side.LOWER else 1]
            curves: list[BoundaryCurve] = []
            for a, b in zip(cuts[:-1], cuts[1:]):
                kind = _LOWER_KINDS[int(index[k])]
                k += 1
                if curves and curves[-1].kind is kind:      # a switch between ties of one condition
                    a = curves.pop().phi_start
                curves.append(BoundaryCurve(part, state, kind, side, a, b, span, int(other_vertices[n]), level))
            sides.append(tuple(curves))
        pieces.append(ShadowPiece(draft.start, draft.end, sides[0], sides[1]))
    return pieces


def _other_vertices(part: Part, states: list[StateId], spans: list[tuple[float, float]]) -> NDArray[np.intp]:
    """The other palm's contact vertex of each state over its smooth span (at the span's middle; vectorised)."""
    if not states:
        return np.zeros(0, dtype=np.intp)
    middle = np.array([_inside(0.5 * (low + high), (low, high)) for low, high in spans])
    alpha = np.array([state.edge_normal_angle for state in states])
    left = np.array([state.palm is Palm.LEFT for state in states])
    on_left, on_right = mechanics.support_vertices(part, middle, flush_psis(alpha, left, middle))
    return np.where(left, on_right, on_left)


#: Vertical boundary segments shorter than this (rad) are left out.
MIN_BOUNDARY_LENGTH = 1e-9


def _phi_boundaries(envelope: _Envelope, by_owner: dict[int, list[tuple[ShadowPiece, _PieceDraft]]],
                    spans: list[list[_Span]]) -> dict[int, list[PhiBoundary]]:
    """The vertical boundary segments at the ends of the pieces.

    At a limit (palm, device) the whole beta interval there is boundary. At a support
    switch it is the part of the interval outside the neighbouring span's interval at
    the same phi, tagged with the condition that bounds the neighbour there.
    """
    ends = []           # (owner, phi, side, kind or None, span, neighbour span or None)
    for owner, pieces in by_owner.items():
        for piece, draft in pieces:
            seg = draft.segment
            for closes, phi, side, kind, step in ((draft.start_closes, draft.start, Side.PHI_LOW, seg.end_kinds[0], -1),
                                                  (draft.end_closes, draft.end, Side.PHI_HIGH, seg.end_kinds[1], +1)):
                if closes:
                    continue
                neighbour = None
                if kind is None:
                    candidate = spans[owner][seg.span_index + step]
                    on = candidate.on_palm
                    if on is not None and on[0] - ROOT_TOLERANCE <= phi <= on[1] + ROOT_TOLERANCE:
                        neighbour = candidate
                    else:
                        kind = BoundaryKind.PALM_LIMIT
                ends.append((owner, phi, side, kind, seg.span, neighbour))
    result: dict[int, list[PhiBoundary]] = {owner: [] for owner in by_owner}
    if not ends:
        return result
    owners = np.array([e[0] for e in ends] * 2)
    phis = np.array([_inside(e[1], e[4]) for e in ends]
                    + [_inside(e[1], (e[5].start, e[5].end)) if e[5] is not None else _inside(e[1], e[4])
                       for e in ends])
    low, high, lower_index, upper_index = envelope.interval(phis, owners)
    count = len(ends)
    for n, (owner, phi, side, kind, _, neighbour) in enumerate(ends):
        lo, hi = float(low[n]), float(high[n])
        state = envelope.states[owner]
        if hi - lo <= MIN_BOUNDARY_LENGTH:
            continue
        if neighbour is None:
            result[owner].append(PhiBoundary(state, kind, side, phi, lo, hi))
            continue
        n_lo, n_hi = float(low[count + n]), float(high[count + n])
        lower_kind, upper_kind = _LOWER_KINDS[int(lower_index[count + n])], _UPPER_KINDS[int(upper_index[count + n])]
        if n_lo > n_hi:     # the neighbour's interval is empty: split where its two bounds cross over
            n_lo = n_hi = 0.5 * (n_lo + n_hi)
        if min(hi, n_lo) - lo > MIN_BOUNDARY_LENGTH:
            result[owner].append(PhiBoundary(state, lower_kind, side, phi, lo, min(hi, n_lo)))
        if hi - max(lo, n_hi) > MIN_BOUNDARY_LENGTH:
            result[owner].append(PhiBoundary(state, upper_kind, side, phi, max(lo, n_hi), hi))
    return result


def compute_shadow(part: Part, state: StateId, palm_length: float = math.inf,
                   phi_range: tuple[float, float] = PHI_DOMAIN,
                   beta_range: tuple[float, float] = BETA_DOMAIN) -> Shadow:
    """The shadow of one state within ``phi_range`` x ``beta_range`` (see :func:`compute_shadows`)."""
    return compute_shadows(part, palm_length, phi_range, beta_range, [state])[state]


def states_at(shadows: Mapping[StateId, Shadow], phi: float, beta: float) -> list[StateId]:
    """The states whose shadows contain (phi, beta)."""
    return [state for state, shadow in shadows.items() if bool(shadow.contains(phi, beta))]
