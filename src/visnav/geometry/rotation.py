"""Rotations: skew matrices and the angle-axis form the thesis uses.

The thesis writes a rotation as ``u theta`` with ``theta = arccos((tr R - 1) / 2)``
and ``[u]_x = (R - R^T) / (2 sin theta)`` (Sect. 4.4). Both formulas lose
precision near ``theta = 0`` (0/0) and ``theta = pi`` (``sin theta -> 0``); the
functions here switch to stable branches there, as noted in each docstring.
"""

from __future__ import annotations

import math

import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["skew", "matrix_from_angle_axis", "angle_axis_from_matrix", "check_rotation"]

_SMALL = 1e-6


def skew(v) -> np.ndarray:
    """The cross-product matrix ``[v]_x`` of a 3-vector, shape ``(3, 3)``."""
    x, y, z = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def check_rotation(R, tol: float = 1e-6) -> np.ndarray:
    """Return ``R`` as float64 ``(3, 3)``; raise for anything that is not a
    proper rotation (orthonormal within ``tol``, det +1)."""
    M = np.asarray(R, dtype=float)
    if M.shape != (3, 3):
        raise InvalidInputError(f"expected rotation matrix with shape (3, 3), got {M.shape}")
    if not np.isfinite(M).all():
        raise InvalidInputError("rotation matrix has NaN or infinite entries")
    if np.abs(M.T @ M - np.eye(3)).max() > tol or abs(np.linalg.det(M) - 1.0) > tol:
        raise InvalidInputError("matrix is not a rotation (not orthonormal with det +1)")
    return M


def matrix_from_angle_axis(u_theta) -> np.ndarray:
    """Rodrigues' formula: ``R = I + sin(t) [u]_x + (1 - cos(t)) [u]_x^2``.

    Parameters
    ----------
    u_theta : array, shape (3,)
        Rotation axis times angle (radians). Below ``1e-6`` rad the
        second-order Taylor form ``I + [w]_x + [w]_x^2 / 2`` is used.
    """
    w = np.asarray(u_theta, dtype=float).reshape(3)
    t = float(np.linalg.norm(w))
    W = skew(w)
    if t < _SMALL:
        return np.eye(3) + W + 0.5 * W @ W
    return np.eye(3) + (math.sin(t) / t) * W + ((1.0 - math.cos(t)) / t**2) * W @ W


def angle_axis_from_matrix(R) -> np.ndarray:
    """``u theta`` of a rotation matrix, shape ``(3,)``, with ``theta`` in [0, pi].

    ``theta = arccos((tr R - 1) / 2)`` and ``[u]_x = (R - R^T) / (2 sinc(theta) theta)``
    (Sect. 4.4). Near 0 the antisymmetric part itself is ``[u theta]_x`` to
    first order; near pi (``theta > pi - 1e-3``) the axis comes from the
    symmetric part, ``((R + R^T) / 2 - cos(theta) I) / (1 - cos(theta)) = u u^T``,
    with its sign taken from the antisymmetric part.
    """
    M = check_rotation(R, tol=1e-5)
    c = float(np.clip((np.trace(M) - 1.0) / 2.0, -1.0, 1.0))
    theta = math.acos(c)
    a = np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]]) / 2.0  # sin(theta) u
    if theta < _SMALL:
        return a  # sin(theta) ~ theta
    if theta < math.pi - 1e-3:
        return a * (theta / math.sin(theta))
    # symmetric part: (R + R^T) / 2 = cos(theta) I + (1 - cos(theta)) u u^T
    S = ((M + M.T) / 2.0 - c * np.eye(3)) / (1.0 - c)
    k = int(np.argmax(np.diag(S)))
    u = S[:, k] / math.sqrt(max(S[k, k], 1e-300))
    u /= np.linalg.norm(u)
    if np.dot(u, a) < 0:
        u = -u
    return u * theta
