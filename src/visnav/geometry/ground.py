"""Pixels on the floor plane, from the camera's height and tilt (Sect. 3.3.2).

A camera at height ``h`` above a flat floor, its optical axis tilted down by
``A`` (no roll), sees the floor point of pixel ``(u, v)`` at

.. math:: d = h \\cot(A + B), \\quad B = \\arctan((v - c_y) / f_y)

ahead of the optical centre's foot, at bearing ``beta = arctan((u - c_x)/f_x)``
(eqs. 3.2-3.3; these hold for the centre column, and the full ray
intersection below is exact for every pixel). Rows at or above the horizon
``v <= c_y - f_y tan A`` have no floor point.

The *ground frame* of a camera has its origin on the floor below the
optical centre, X along the optical axis's horizontal direction, Y to the
left, in metres.
"""

from __future__ import annotations

import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["floor_points", "horizon_row", "floor_distance_bearing", "camera_motion_from_ground_pose"]


def _check(K, height_m) -> np.ndarray:
    K = np.asarray(K, float)
    if K.shape != (3, 3):
        raise InvalidInputError(f"K must be 3x3, got {K.shape}")
    if not height_m > 0:
        raise InvalidInputError(f"camera height must be > 0, got {height_m}")
    return K


def floor_points(pixels, K, height_m: float, tilt_rad: float, max_range_m: float = np.inf):
    """Floor points of pixels in the camera's ground frame.

    Parameters
    ----------
    pixels : (N, 2) array of (u, v)
    K : (3, 3) intrinsics
    height_m : optical centre above the floor (m)
    tilt_rad : downward tilt of the optical axis (rad, > 0 looks down)
    max_range_m : points farther than this are marked invalid

    Returns
    -------
    points : (N, 2) float64, (X forward, Y left) in metres (NaN where invalid)
    valid : (N,) bool, the ray meets the floor within ``max_range_m``
    """
    K = _check(K, height_m)
    p = np.asarray(pixels, float).reshape(-1, 2)
    rays = np.linalg.solve(K, np.column_stack([p, np.ones(len(p))]).T).T  # camera frame (x right, y down, z fwd)
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    # the same rays in a level frame (x right, y down, z forward horizontal)
    down = rays[:, 1] * c + rays[:, 2] * s
    fwd = -rays[:, 1] * s + rays[:, 2] * c
    right = rays[:, 0]
    valid = down > 1e-9
    scale = np.where(valid, height_m / np.where(valid, down, 1.0), np.nan)
    X, Y = scale * fwd, -scale * right
    valid &= np.hypot(X, Y) <= max_range_m
    out = np.column_stack([X, Y])
    out[~valid] = np.nan
    return out, valid


def horizon_row(K, tilt_rad: float) -> float:
    """Image row of the horizon (rows below it can see the floor)."""
    K = np.asarray(K, float)
    return float(K[1, 2] - K[1, 1] * np.tan(tilt_rad))


def floor_distance_bearing(pixels, K, height_m: float, tilt_rad: float):
    """Eqs. 3.2-3.3 as written: ``d = h cot(A + B)`` and ``beta = arctan((u - c_x)/f_x)``.

    Returns (d (N,), beta (N,)) in metres and radians (beta > 0 to the right,
    as the thesis measures it); d is NaN above the horizon. ``floor_points``
    is the exact intersection; for off-centre columns d here is the forward
    distance along the optical axis's vertical plane of that pixel's row.
    """
    K = _check(K, height_m)
    p = np.asarray(pixels, float).reshape(-1, 2)
    B = np.arctan((p[:, 1] - K[1, 2]) / K[1, 1])
    ang = tilt_rad + B
    d = np.where(ang > 1e-9, height_m / np.tan(np.where(ang > 1e-9, ang, 1.0)), np.nan)
    beta = np.arctan((p[:, 0] - K[0, 2]) / K[0, 0])
    return d, beta


def camera_motion_from_ground_pose(pose, height_m: float, tilt_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The 3-D motion between two cameras at the same height and tilt whose
    ground frames differ by the planar ``pose`` = ``(x, y, theta)`` of camera
    b's ground frame in camera a's (m, rad).

    Returns ``(R (3, 3), t (3,))`` with ``X_a = R X_b + t`` in OpenCV camera
    coordinates (x right, y down, z forward), metres; the essential matrix
    of the pair is ``[t]x R`` (``x_a^T E x_b = 0``).
    """
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    # camera axes in its ground frame (X forward, Y left, Z up): x right, y down, z along the tilted axis
    R_gc = np.column_stack([[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]])
    o_gc = np.array([0.0, 0.0, height_m])
    x, y, th = (float(v) for v in pose)
    ct, st = np.cos(th), np.sin(th)
    R_ab = np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])  # ground b -> ground a
    t_ab = np.array([x, y, 0.0])
    # X_a = R_gc^T (R_ab (R_gc X_b + o) + t_ab - o)
    R = R_gc.T @ R_ab @ R_gc
    t = R_gc.T @ (R_ab @ o_gc + t_ab - o_gc)
    return R, t
