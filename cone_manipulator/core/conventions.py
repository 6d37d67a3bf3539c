"""The cone model's conventions, in one place (see docs/cone-model.md).

Frames: the cone frame has its origin at the hinge and +y bisecting the
opening; it is rotated by beta (joint ``tilt``) counter-clockwise from the
world frame, in which gravity is -y. phi (joint ``hinge``) is the opening
angle between the palms, 0 < phi < pi. Angles are radians, lengths metres.

Every other module takes palm directions, normals, angle wrapping and state
identities from here, so that a convention lives in exactly one place.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Joint names of the two actuators, in the order used for joint vectors.
HINGE_JOINT = "hinge"
TILT_JOINT = "tilt"
JOINT_NAMES: tuple[str, str] = (HINGE_JOINT, TILT_JOINT)

#: Standard gravity, m/s^2 (world -y).
GRAVITY = 9.81

#: Tolerance for comparing edge identities (normal angles), rad.
EDGE_ANGLE_TOLERANCE = 1e-6
#: How near a normal angle given to select an edge (``n=`` on the command line, ``RestState.edge_normal_angle``
#: with ``EDGE_BY_NORMAL`` in a request) must be to the edge's, rad: the 4 decimals states are printed with
#: (``e0/left (n=-1.5708)``) can be typed back. Hull edges' normals are far further apart.
EDGE_SELECT_TOLERANCE = 1e-4


class Palm(enum.IntEnum):
    """A palm of the cone; the values match ``RestState.LEFT/RIGHT``."""

    LEFT = 0
    RIGHT = 1

    @property
    def other(self) -> "Palm":
        """The opposite palm."""
        return Palm.RIGHT if self is Palm.LEFT else Palm.LEFT

    @property
    def label(self) -> str:
        """Lower-case name, as used in files and on the command line."""
        return self.name.lower()

    @classmethod
    def parse(cls, text: "str | int | Palm") -> "Palm":
        """Read a palm from ``"left"``/``"right"`` (any case), 0/1 or a Palm."""
        if isinstance(text, Palm):
            return text
        if isinstance(text, (int, np.integer)):
            return cls(int(text))
        try:
            return cls[str(text).strip().upper()]
        except KeyError:
            raise ValueError(f"palm must be 'left' or 'right', got {text!r}") from None


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap angles to (-pi, pi]."""
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def angle_difference(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64] | float:
    """Signed difference a - b wrapped to (-pi, pi]."""
    return wrap_angle(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))


def angles_close(a: float, b: float, tol: float = EDGE_ANGLE_TOLERANCE) -> bool:
    """True when two angles agree modulo 2*pi within ``tol``."""
    return abs(angle_difference(a, b)) <= tol


def rotation(angle: ArrayLike) -> NDArray[np.float64]:
    """2x2 rotation matrices for ``angle`` (shape ``(..., 2, 2)``)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def palm_direction(phi: ArrayLike, palm: Palm) -> NDArray[np.float64]:
    """Unit vector from the hinge along a palm, cone frame."""
    return np.stack(palm_frames(phi)[palm][0], -1)


def palm_normal(phi: ArrayLike, palm: Palm) -> NDArray[np.float64]:
    """Inward unit normal of a palm (pointing into the cone), cone frame."""
    return np.stack(palm_frames(phi)[palm][1], -1)


Components = tuple[NDArray[np.float64], NDArray[np.float64]]


def palm_frames(phi: ArrayLike) -> tuple[tuple[Components, Components], tuple[Components, Components]]:
    """Per palm (indexed by :class:`Palm`): its direction and its inward normal as (x, y) components, arrays over phi.

    :func:`palm_direction` and :func:`palm_normal` of both palms from one sine and cosine of phi/2, unstacked
    (callers that work on components save numpy's per-call overhead on small arrays).
    """
    half = 0.5 * np.asarray(phi, dtype=float)
    sin_half, cos_half = np.sin(half), np.cos(half)
    return (((-sin_half, cos_half), (cos_half, sin_half)),
            ((sin_half, cos_half), (-cos_half, sin_half)))


def world_up_in_cone(beta: ArrayLike) -> NDArray[np.float64]:
    """World-up direction expressed in the cone frame: (sin beta, cos beta)."""
    beta = np.asarray(beta, dtype=float)
    return np.stack([np.sin(beta), np.cos(beta)], -1)


def gravity_weights(phi: ArrayLike, beta: ArrayLike) -> tuple[NDArray, NDArray]:
    """(lam_L, lam_R) with world-up = lam_L n_L + lam_R n_R (cone frame).

    Both positive means the cone catches the part (condition 1).
    Closed form: lam_L = cos(phi/2 - beta) / sin(phi), lam_R = cos(phi/2 + beta) / sin(phi).
    """
    phi = np.asarray(phi, dtype=float)
    beta = np.asarray(beta, dtype=float)
    s = np.sin(phi)
    return np.cos(0.5 * phi - beta) / s, np.cos(0.5 * phi + beta) / s


def catch_limit(phi: ArrayLike) -> NDArray[np.float64] | float:
    """Largest |beta| at which the cone still catches a part: pi/2 - phi/2."""
    limit = 0.5 * np.pi - 0.5 * np.asarray(phi, dtype=float)
    return float(limit) if limit.ndim == 0 else limit


def is_caught(phi: float, beta: float) -> bool:
    """Condition 1: gravity points into the cone (|beta| < pi/2 - phi/2)."""
    return abs(beta) < catch_limit(phi)


def flush_psi(edge_normal_angle: ArrayLike, palm: Palm, phi: ArrayLike) -> NDArray | float:
    """Cone-frame orientation psi at which the edge lies flush on the palm.

    The edge's outward normal then points against the palm's inward normal.
    """
    half = 0.5 * np.asarray(phi, dtype=float)
    alpha = np.asarray(edge_normal_angle, dtype=float)
    psi = half + np.pi - alpha if palm is Palm.LEFT else -half - alpha
    return wrap_angle(psi)


def flush_psis(edge_normal_angle: ArrayLike, is_left: ArrayLike, phi: ArrayLike) -> NDArray[np.float64]:
    """:func:`flush_psi` of many edges, each on its own palm: the left one where ``is_left``, else the right.

    Broadcast over the three arguments; for arrays of states that mix the palms.
    """
    alpha = np.asarray(edge_normal_angle, dtype=float)
    return np.where(is_left, flush_psi(alpha, Palm.LEFT, phi), flush_psi(alpha, Palm.RIGHT, phi))


def flush_theta(edge_normal_angle: ArrayLike, palm: Palm, phi: ArrayLike, beta: ArrayLike) -> NDArray | float:
    """World orientation theta of the part in the flush state (theta = beta + psi)."""
    return wrap_angle(np.asarray(beta, dtype=float) + flush_psi(edge_normal_angle, palm, phi))


@dataclass(frozen=True)
class StateId:
    """Identity of a stable state: a hull edge (by its normal angle) on a palm.

    ``edge_index`` is the edge's index in the part's canonical hull order; it is
    carried for messages and display, but identity is the normal angle.
    """

    edge_index: int
    edge_normal_angle: float
    palm: Palm

    def matches(self, edge_normal_angle: float, palm: Palm, tol: float = EDGE_ANGLE_TOLERANCE) -> bool:
        """Same palm and the same edge normal angle modulo 2*pi."""
        return self.palm is Palm.parse(palm) and angles_close(self.edge_normal_angle, edge_normal_angle, tol)

    @property
    def label(self) -> str:
        """Short label ``e<index>/<palm>`` for tables and figures."""
        return f"e{self.edge_index}/{self.palm.label}"

    def __str__(self) -> str:
        """Label with the normal angle, e.g. ``e2/left (n=1.5708)``."""
        return f"{self.label} (n={self.edge_normal_angle:.4f})"


def flat_palm_beta(phi: ArrayLike, palm: Palm) -> NDArray[np.float64] | float:
    """Tilt at which ``palm`` lies horizontal with the cone above it (the paper's start).

    This is the catch limit itself: +(pi/2 - phi/2) for the left palm, -(pi/2 - phi/2) for the right.
    """
    limit = catch_limit(phi)
    return limit if Palm.parse(palm) is Palm.LEFT else -limit
