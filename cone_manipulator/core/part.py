"""Planar parts: validation, convex hull, centre of gravity, the parts library.

A part is a simple polygon in its own frame (metres). Only its convex hull
touches the palms; its centre of gravity (CG) is the area centroid of the
polygon itself unless given. Hull edges are identified by the angle of their
outward normal in the part frame (see :mod:`conventions`).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .conventions import wrap_angle

#: Coordinates beyond this magnitude (m) are rejected as absurd for a palm-sized part.
MAX_COORDINATE = 10.0
#: Parts smaller than this (largest extent, m) are rejected as degenerate.
MIN_EXTENT = 1e-5
#: Relative tolerance for collinearity and duplicate detection (times the part's extent).
RELATIVE_TOLERANCE = 1e-9

#: Environment variable that overrides the location of the parts library.
PARTS_LIBRARY_ENV = "CONE_MANIPULATOR_PARTS"


class InvalidPartError(ValueError):
    """The outline or centre of gravity given for a part is not a valid part."""


@dataclass(frozen=True)
class HullEdge:
    """One edge of the part's convex hull, counter-clockwise, in the part frame."""

    index: int
    normal_angle: float
    start: tuple[float, float]
    end: tuple[float, float]

    @property
    def length(self) -> float:
        """Edge length, m."""
        return math.dist(self.start, self.end)


@dataclass(frozen=True, eq=False)
class Part:
    """A validated planar part.

    Attributes:
        name: library name or a label for the outline.
        outline: the cleaned polygon (duplicates and collinear vertices removed),
            counter-clockwise, part frame.
        hull: convex hull vertices, counter-clockwise, in canonical order: starting
            at the lowest (x, then y) vertex, as the monotone-chain hull gives them.
        center_of_gravity: CG in the part frame.
        edges: hull edges; ``edges[i]`` runs from ``hull[i]`` to ``hull[i+1]``.
        description: free text from the library.
    """

    name: str
    outline: NDArray[np.float64]
    hull: NDArray[np.float64]
    center_of_gravity: NDArray[np.float64]
    edges: tuple[HullEdge, ...]
    description: str = ""

    @cached_property
    def hull_from_cg(self) -> NDArray[np.float64]:
        """Hull vertices relative to the CG, part frame (what the mechanics uses)."""
        return self.hull - self.center_of_gravity

    @cached_property
    def edge_normal_angles(self) -> NDArray[np.float64]:
        """Outward normal angles of the hull edges, part frame, in (-pi, pi]."""
        return np.array([e.normal_angle for e in self.edges])

    @cached_property
    def vertex_turns(self) -> NDArray[np.float64]:
        """Exterior angle at each hull vertex i (from edge i-1's normal to edge i's), rad in (0, pi); computed once."""
        alpha = self.edge_normal_angles
        return np.mod(alpha - np.roll(alpha, 1), 2.0 * math.pi)

    @property
    def vertex_count(self) -> int:
        """Number of hull vertices (= number of hull edges)."""
        return len(self.hull)

    @cached_property
    def radius(self) -> float:
        """Largest distance from the CG to a hull vertex, m (the scale for margins; computed once)."""
        return float(np.max(np.linalg.norm(self.hull_from_cg, axis=1)))

    @property
    def area(self) -> float:
        """Area of the outline, m^2."""
        return abs(_signed_area(self.outline))

    def edge_index(self, normal_angle: float, tol: float = 1e-6) -> int:
        """Index of the hull edge with this outward normal angle (modulo 2*pi).

        Raises:
            KeyError: no hull edge has that normal (also for a NaN or infinite angle, which is no normal).
        """
        if math.isfinite(normal_angle):
            diff = np.abs(wrap_angle(self.edge_normal_angles - normal_angle))
            best = int(np.argmin(diff))
            if diff[best] <= tol:
                return best
        raise KeyError(
            f"part {self.name!r} has no hull edge with normal angle {normal_angle:.6f} rad; "
            f"its edges have {', '.join(f'{a:.6f}' for a in self.edge_normal_angles)}"
        )

    def transformed(self, rotation_angle: float = 0.0, offset: ArrayLike = (0.0, 0.0), scale: float = 1.0,
                    mirror_x: bool = False) -> "Part":
        """The same part with its outline (and CG) mirrored, scaled, rotated and moved.

        Used to check the model's invariances; the CG is carried along explicitly.
        """
        flip = np.array([-1.0, 1.0]) if mirror_x else np.ones(2)
        c, s = math.cos(rotation_angle), math.sin(rotation_angle)
        rot = np.array([[c, -s], [s, c]])

        def move(points: NDArray) -> NDArray:
            return (scale * (np.asarray(points) * flip)) @ rot.T + np.asarray(offset, dtype=float)

        outline = move(self.outline)
        if mirror_x:
            outline = outline[::-1]
        return make_part(outline, center_of_gravity=move(self.center_of_gravity), name=self.name,
                         description=self.description)


def _signed_area(points: NDArray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _polygon_centroid(points: NDArray) -> NDArray:
    x, y = points[:, 0], points[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum()
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)


def _cross(o: NDArray, a: NDArray, b: NDArray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _remove_duplicates_and_collinear(points: NDArray, tol: float) -> NDArray:
    """Drop repeated vertices (including a closing repeat) and vertices on a straight run."""
    kept = list(points)
    changed = True
    while changed and len(kept) >= 3:
        changed = False
        for i in range(len(kept)):
            prev, cur, nxt = kept[i - 1], kept[i], kept[(i + 1) % len(kept)]
            if np.linalg.norm(cur - prev) <= tol:
                del kept[i]
                changed = True
                break
            seg = nxt - prev
            seg_len = np.linalg.norm(seg)
            if seg_len > tol and abs(_cross(prev, cur, nxt)) <= tol * seg_len \
                    and np.dot(cur - prev, nxt - cur) >= 0.0:
                del kept[i]
                changed = True
                break
    return np.array(kept)


def _segments_intersect(p1: NDArray, p2: NDArray, q1: NDArray, q2: NDArray, tol: float) -> bool:
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    if ((d1 > tol and d2 < -tol) or (d1 < -tol and d2 > tol)) and \
            ((d3 > tol and d4 < -tol) or (d3 < -tol and d4 > tol)):
        return True

    def on_segment(a: NDArray, b: NDArray, p: NDArray, d: float) -> bool:
        return abs(d) <= tol and min(a[0], b[0]) - tol <= p[0] <= max(a[0], b[0]) + tol \
            and min(a[1], b[1]) - tol <= p[1] <= max(a[1], b[1]) + tol

    return on_segment(q1, q2, p1, d1) or on_segment(q1, q2, p2, d2) or \
        on_segment(p1, p2, q1, d3) or on_segment(p1, p2, q2, d4)


def _first_self_intersection(points: NDArray, tol: float) -> tuple[int, int] | None:
    n = len(points)
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # neighbouring edges share a vertex
            if _segments_intersect(points[i], points[(i + 1) % n], points[j], points[(j + 1) % n], tol):
                return i, j
    return None


def _convex_hull_indices(points: NDArray, tol: float) -> list[int]:
    """Indices of the strict convex hull (no collinear points), counter-clockwise."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))

    def chain(indices: Iterable[int]) -> list[int]:
        out: list[int] = []
        for i in indices:
            while len(out) >= 2 and _cross(points[out[-2]], points[out[-1]], points[i]) <= tol:
                out.pop()
            out.append(i)
        return out

    lower, upper = chain(order), chain(reversed(order))
    return lower[:-1] + upper[:-1]


def make_part(vertices: ArrayLike, center_of_gravity: ArrayLike | None = None, name: str = "polygon",
              description: str = "") -> Part:
    """Validate an outline and build a :class:`Part`.

    Args:
        vertices: polygon vertices in the part frame, metres, either orientation.
        center_of_gravity: CG in the part frame; default the polygon's area centroid.
        name: label for messages and figures.
        description: free text.

    Raises:
        InvalidPartError: fewer than 3 vertices, non-finite or absurd coordinates,
            zero area, a self-intersecting outline, a collinear hull, or a CG
            that is not strictly inside the hull.
    """
    try:
        points = np.array(vertices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidPartError(f"part {name!r}: vertices must be a list of (x, y) numbers ({exc})") from None
    if points.ndim != 2 or points.shape[1] != 2:
        raise InvalidPartError(f"part {name!r}: vertices must be a list of (x, y) pairs, got shape {points.shape}")
    if len(points) < 3:
        raise InvalidPartError(f"part {name!r}: a polygon needs at least 3 vertices, got {len(points)}")
    if not np.all(np.isfinite(points)):
        raise InvalidPartError(f"part {name!r}: vertex coordinates must be finite numbers (found NaN or inf)")
    if np.max(np.abs(points)) > MAX_COORDINATE:
        raise InvalidPartError(
            f"part {name!r}: vertex coordinates up to {np.max(np.abs(points)):.3g} m are absurd for a palm-sized part "
            f"(limit {MAX_COORDINATE} m; coordinates are metres)")
    extent = float(np.max(np.ptp(points, axis=0)))
    if extent < MIN_EXTENT:
        raise InvalidPartError(f"part {name!r}: the outline spans only {extent:.3g} m (zero area)")
    tol = RELATIVE_TOLERANCE * extent
    cleaned = _remove_duplicates_and_collinear(points, tol)
    crossing = _first_self_intersection(cleaned, tol * extent) if len(cleaned) >= 4 else None
    if crossing is not None:
        raise InvalidPartError(
            f"part {name!r}: the outline intersects itself (edges {crossing[0]} and {crossing[1]} cross)")
    if len(cleaned) < 3 or abs(_signed_area(cleaned)) <= tol * extent:
        raise InvalidPartError(f"part {name!r}: the outline has zero area (all vertices on one line)")
    if _signed_area(cleaned) < 0:
        cleaned = cleaned[::-1]
    hull_idx = _convex_hull_indices(cleaned, tol * extent)
    if len(hull_idx) < 3:
        raise InvalidPartError(f"part {name!r}: the convex hull is collinear")
    hull = cleaned[hull_idx]

    cg = _polygon_centroid(cleaned) if center_of_gravity is None else np.array(center_of_gravity, dtype=float)
    if cg.shape != (2,) or not np.all(np.isfinite(cg)):
        raise InvalidPartError(f"part {name!r}: the centre of gravity must be two finite numbers, got {cg.tolist()}")
    nxt = np.roll(hull, -1, axis=0)
    edge_vectors = nxt - hull
    lengths = np.linalg.norm(edge_vectors, axis=1)
    # Distance of the CG inside each hull edge's line; all must be positive.
    inside = (edge_vectors[:, 0] * (cg[1] - hull[:, 1]) - edge_vectors[:, 1] * (cg[0] - hull[:, 0])) / lengths
    if np.min(inside) <= tol:
        raise InvalidPartError(
            f"part {name!r}: the centre of gravity {cg.tolist()} is not strictly inside the convex hull")
    normals = np.arctan2(-edge_vectors[:, 0], edge_vectors[:, 1])
    edges = tuple(
        HullEdge(i, float(wrap_angle(normals[i])), tuple(map(float, hull[i])), tuple(map(float, nxt[i])))
        for i in range(len(hull)))
    return Part(name=name, outline=cleaned, hull=hull, center_of_gravity=cg, edges=edges, description=description)


def default_library_path() -> Path:
    """Where the parts library is.

    In order: ``$CONE_MANIPULATOR_PARTS``; the checkout's ``config/parts.yaml``;
    the installed package's share folder found through the ament index (colcon
    installs); ``<sys.prefix>/share/cone_manipulator/config/parts.yaml``.
    """
    override = os.environ.get(PARTS_LIBRARY_ENV)
    if override:
        return Path(override)
    checkout = Path(__file__).resolve().parents[2] / "config" / "parts.yaml"
    if checkout.exists():
        return checkout
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # the core runs without ROS; fall through to the prefix
        pass
    else:
        try:
            return Path(get_package_share_directory("cone_manipulator")) / "config" / "parts.yaml"
        except (PackageNotFoundError, OSError):     # OSError: AMENT_PREFIX_PATH unset (no ROS environment)
            pass
    return Path(sys.prefix) / "share" / "cone_manipulator" / "config" / "parts.yaml"


def parts_from_mapping(entries: Mapping[str, Mapping]) -> dict[str, Part]:
    """Build parts from a ``name -> {vertices, center_of_gravity?, description?}`` mapping."""
    parts = {}
    for name, entry in entries.items():
        if not isinstance(entry, Mapping) or "vertices" not in entry:
            raise InvalidPartError(f"part {name!r}: a library entry needs 'vertices'")
        parts[name] = make_part(entry["vertices"], entry.get("center_of_gravity"), name=str(name),
                                description=str(entry.get("description", "")))
    return parts


def load_parts_library(path: str | os.PathLike | None = None) -> dict[str, Part]:
    """Read a parts library YAML file (``parts: {name: {vertices: [[x, y], ...], ...}}``)."""
    import yaml

    path = Path(path) if path is not None else default_library_path()
    with open(path, encoding="utf-8") as stream:
        document = yaml.safe_load(stream) or {}
    entries = document.get("parts", document) if isinstance(document, Mapping) else None
    if not isinstance(entries, Mapping):
        raise InvalidPartError(f"{path}: expected a mapping 'parts: {{name: {{vertices: ...}}}}'")
    return parts_from_mapping(entries)


def parse_polygon(text: str) -> list[tuple[float, float]]:
    """Parse ``'x1,y1 x2,y2 ...'`` (metres) as used on the command line.

    Raises:
        InvalidPartError: no points, a point that is not two comma-separated numbers.
    """
    try:
        points = [tuple(float(c) for c in pair.split(",")) for pair in text.split()]
    except ValueError:
        points = []
    if not points or any(len(point) != 2 for point in points):
        raise InvalidPartError(f"polygon must be 'x1,y1 x2,y2 ...' in metres, got {text!r}")
    return points  # type: ignore[return-value]


def resolve_part(name: str | None = None, vertices: Sequence | None = None,
                 center_of_gravity: ArrayLike | None = None, library: Mapping[str, Part] | None = None) -> Part:
    """A part from a library name or from an outline (exactly one of them)."""
    if bool(name) == (vertices is not None and len(vertices) > 0):
        raise InvalidPartError("give either a library part name or an outline, not both or neither")
    if name:
        library = load_parts_library() if library is None else library
        if name not in library:
            raise InvalidPartError(f"unknown part {name!r}; the library has: {', '.join(sorted(library))}")
        return library[name]
    return make_part(vertices, center_of_gravity)  # type: ignore[arg-type]
