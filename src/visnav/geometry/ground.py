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

__all__ = ["floor_points", "horizon_row", "floor_distance_bearing"]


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
