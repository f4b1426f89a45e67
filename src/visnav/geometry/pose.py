"""Planar poses ``(x, y, theta)`` and their algebra (SE(2)).

A pose ``a_from_b = (x, y, theta)`` places frame b in frame a: the origin of b
is at ``(x, y)`` in a and its x axis is turned by ``theta`` (radians,
counter-clockwise). Compositions read ``a_from_c = compose(a_from_b, b_from_c)``.
"""

from __future__ import annotations

import math

import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["wrap_angle", "compose", "inverse", "relative", "se2_matrix", "apply", "poses_within"]


def wrap_angle(angle):
    """Wrap an angle (or array of angles) to ``[-pi, pi)``, radians."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


def poses_within(A, B, metres: float, degrees: float) -> np.ndarray:
    """(len(A), len(B)) bool: which planar poses of ``A`` (n, 3) lie within
    ``metres`` (position) and ``degrees`` (heading, wrapped) of which of
    ``B`` (m, 3); (x, y, theta) in one frame, m and rad."""
    A, B = np.asarray(A, float).reshape(-1, 3), np.asarray(B, float).reshape(-1, 3)
    d = np.linalg.norm(A[:, None, :2] - B[None, :, :2], axis=2)
    return (d <= metres) & (np.abs(wrap_angle(A[:, None, 2] - B[None, :, 2])) <= math.radians(degrees))


def _pose(p) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.shape != (3,):
        raise InvalidInputError(f"expected a planar pose (x, y, theta) of shape (3,), got {a.shape}")
    return a


def se2_matrix(pose) -> np.ndarray:
    """Homogeneous 3x3 matrix of a planar pose, shape ``(3, 3)``."""
    x, y, t = _pose(pose)
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def compose(a_from_b, b_from_c) -> np.ndarray:
    """``a_from_c = a_from_b * b_from_c``, shape ``(3,)``."""
    xa, ya, ta = _pose(a_from_b)
    xb, yb, tb = _pose(b_from_c)
    c, s = math.cos(ta), math.sin(ta)
    return np.array([xa + c * xb - s * yb, ya + s * xb + c * yb, float(wrap_angle(ta + tb))])


def inverse(a_from_b) -> np.ndarray:
    """``b_from_a``, shape ``(3,)``."""
    x, y, t = _pose(a_from_b)
    c, s = math.cos(t), math.sin(t)
    return np.array([-c * x - s * y, s * x - c * y, float(wrap_angle(-t))])


def relative(w_from_a, w_from_b) -> np.ndarray:
    """Pose of b in a: ``a_from_b = inverse(w_from_a) * w_from_b``."""
    return compose(inverse(w_from_a), w_from_b)


def apply(a_from_b, points_b) -> np.ndarray:
    """Map 2-D points, shape ``(N, 2)``, from frame b to frame a."""
    P = np.asarray(points_b, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2:
        raise InvalidInputError(f"expected points of shape (N, 2), got {P.shape}")
    x, y, t = _pose(a_from_b)
    c, s = math.cos(t), math.sin(t)
    return np.column_stack([c * P[:, 0] - s * P[:, 1] + x, s * P[:, 0] + c * P[:, 1] + y])
