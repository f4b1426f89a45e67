"""Pinhole camera model.

Conventions (DESIGN.md): camera axes as OpenCV (x right, y down, z forward);
pixel coordinates ``(u, v)`` = (column, row) with the centre of the top-left
pixel at ``(0, 0)``; arrays of points have shape ``(N, 2)`` or ``(N, 3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav.errors import InvalidInputError

__all__ = [
    "CameraIntrinsics",
    "check_intrinsics",
    "intrinsics_from_hfov",
    "project",
    "pixel_to_ray",
    "transform_points",
]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics of a pinhole camera without distortion.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (OpenCV convention: centre of the top-left
        pixel is ``(0, 0)``).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """The calibration matrix, shape ``(3, 3)``."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]]
        )

    @property
    def hfov_rad(self) -> float:
        """Horizontal field of view, radians."""
        return 2.0 * math.atan(self.width / (2.0 * self.fx))

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view, radians."""
        return 2.0 * math.atan(self.height / (2.0 * self.fy))

    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
        }


def check_intrinsics(K) -> np.ndarray:
    """``K`` as a float (3, 3) array, checked to be finite and invertible
    (InvalidInputError otherwise, naming what is wrong)."""
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise InvalidInputError(f"expected K of shape (3, 3), got {K.shape}")
    if not np.isfinite(K).all():
        raise InvalidInputError("K has entries that are not finite")
    cond = float(np.linalg.cond(K))
    if not np.isfinite(cond) or cond > 1e12:
        raise InvalidInputError(f"K is singular (condition number {cond:.3g}): not a camera's intrinsics")
    return K


def intrinsics_from_hfov(width: int, height: int, hfov_rad: float) -> CameraIntrinsics:
    """Square-pixel intrinsics for a given horizontal field of view.

    ``fx = fy = width / (2 tan(hfov / 2))``; the principal point is the image
    centre, ``((width - 1) / 2, (height - 1) / 2)`` in the OpenCV pixel
    convention (a renderer whose pixel ``i`` spans ``[i, i + 1]`` has its
    optical axis at ``width / 2`` in its own convention, which is this).

    Raises
    ------
    InvalidInputError
        For a non-positive size or a field of view outside (0, pi).
    """
    if int(width) <= 0 or int(height) <= 0:
        raise InvalidInputError(f"image size must be positive, got {width}x{height}")
    if not (0.0 < hfov_rad < math.pi):
        raise InvalidInputError(f"horizontal field of view must be in (0, pi) rad, got {hfov_rad}")
    f = width / (2.0 * math.tan(hfov_rad / 2.0))
    return CameraIntrinsics(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def transform_points(b_from_a: np.ndarray, points_a: np.ndarray) -> np.ndarray:
    """Apply a rigid transform to points.

    Parameters
    ----------
    b_from_a : array, shape (4, 4)
        Homogeneous transform taking frame-a coordinates to frame b.
    points_a : array, shape (N, 3)
        Points in frame a.

    Returns
    -------
    array, shape (N, 3)
        ``R @ p + t`` for each point.
    """
    T = np.asarray(b_from_a, dtype=float)
    P = np.asarray(points_a, dtype=float)
    if T.shape != (4, 4):
        raise InvalidInputError(f"expected a (4, 4) transform, got shape {T.shape}")
    if P.ndim != 2 or P.shape[1] != 3:
        raise InvalidInputError(f"expected points of shape (N, 3), got {P.shape}")
    return P @ T[:3, :3].T + T[:3, 3]


def project(intrinsics: CameraIntrinsics, points_cam: np.ndarray) -> np.ndarray:
    """Project points given in the camera frame to pixels.

    ``u = fx x / z + cx``, ``v = fy y / z + cy`` (pinhole model, OpenCV axes).

    Parameters
    ----------
    points_cam : array, shape (N, 3)
        Points in the camera frame, metres.

    Returns
    -------
    array, shape (N, 2)
        Pixel coordinates ``(u, v)``; rows for points with ``z <= 0`` (behind
        the camera) are NaN.
    """
    P = np.asarray(points_cam, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InvalidInputError(f"expected points of shape (N, 3), got {P.shape}")
    out = np.full((P.shape[0], 2), np.nan)
    front = P[:, 2] > 0
    z = P[front, 2]
    out[front, 0] = intrinsics.fx * P[front, 0] / z + intrinsics.cx
    out[front, 1] = intrinsics.fy * P[front, 1] / z + intrinsics.cy
    return out


def pixel_to_ray(intrinsics: CameraIntrinsics, pixels: np.ndarray) -> np.ndarray:
    """Normalised viewing rays of pixels, ``K^-1 [u, v, 1]^T``.

    Parameters
    ----------
    pixels : array, shape (N, 2)

    Returns
    -------
    array, shape (N, 3)
        Rays in the camera frame with ``z = 1`` (not unit length).
    """
    px = np.asarray(pixels, dtype=float)
    if px.ndim != 2 or px.shape[1] != 2:
        raise InvalidInputError(f"expected pixels of shape (N, 2), got {px.shape}")
    x = (px[:, 0] - intrinsics.cx) / intrinsics.fx
    y = (px[:, 1] - intrinsics.cy) / intrinsics.fy
    return np.column_stack([x, y, np.ones_like(x)])
