"""A free-flying camera observing points, as in the thesis's simulations
(Sect. 4.5 and 5.5: a 512x512 camera, sampling time T = 40 ms).

The camera moves with a velocity screw ``(nu, omega)`` given in its own frame
(OpenCV axes); each step integrates it exactly over ``T`` with the SE(3)
exponential. Observations are pixels of world points, optionally with
Gaussian image noise; a controller may be given wrong intrinsics
(calibration error) through :attr:`FreeCamera.K_believed`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from visnav.geometry.camera import CameraIntrinsics
from visnav.geometry.rotation import matrix_from_angle_axis, skew

__all__ = ["FreeCamera", "se3_exp", "look_at", "plane_points", "contour_points"]


def se3_exp(nu, omega) -> np.ndarray:
    """``exp`` of a twist: the (4, 4) motion after moving with ``(nu, omega)``
    for unit time (the camera's displacement in its own frame)."""
    nu = np.asarray(nu, float).reshape(3)
    w = np.asarray(omega, float).reshape(3)
    th = float(np.linalg.norm(w))
    R = matrix_from_angle_axis(w)
    W = skew(w)
    if th < 1e-9:
        V = np.eye(3) + 0.5 * W
    else:
        V = np.eye(3) + (1 - math.cos(th)) / th**2 * W + (th - math.sin(th)) / th**3 * W @ W
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = V @ nu
    return T


def look_at(eye, target, up=(0.0, 0.0, 1.0), roll: float = 0.0) -> np.ndarray:
    """``world_from_cam`` (4, 4) of a camera at ``eye`` whose optical axis
    points at ``target``, then rolled about that axis by ``roll`` radians."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z]) @ matrix_from_angle_axis([0.0, 0.0, roll])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = eye
    return T


def plane_points(center, normal, size: float, count: int, rng: np.random.Generator | None = None, grid: bool = True) -> np.ndarray:
    """Points on a square patch of a plane, shape (count, 3) (a grid, or random)."""
    n = np.asarray(normal, float)
    n /= np.linalg.norm(n)
    a = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    if grid:
        k = int(math.ceil(math.sqrt(count)))
        s = np.linspace(-size / 2, size / 2, k)
        uv = np.array([(i, j) for i in s for j in s])[:count]
    else:
        uv = (rng or np.random.default_rng(0)).uniform(-size / 2, size / 2, (count, 2))
    return np.asarray(center, float) + uv[:, :1] * a + uv[:, 1:] * b


def contour_points(center, normal, radius: float, count: int = 64, lobes: int = 3, depth: float = 0.25) -> np.ndarray:
    """Points along a closed planar contour (a rounded star), shape (count, 3)."""
    n = np.asarray(normal, float)
    n /= np.linalg.norm(n)
    a = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    phi = np.linspace(0, 2 * math.pi, count, endpoint=False)
    r = radius * (1 + depth * np.cos(lobes * phi))
    return np.asarray(center, float) + (r * np.cos(phi))[:, None] * a + (r * np.sin(phi))[:, None] * b


@dataclass
class FreeCamera:
    """A pinhole camera flying freely (no dynamics), 512x512 by default."""

    intrinsics: CameraIntrinsics
    world_from_cam: np.ndarray
    dt: float = 0.04
    noise_px: float = 0.0
    K_believed: np.ndarray | None = None
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    @classmethod
    def thesis_camera(cls, world_from_cam: np.ndarray, **kw) -> "FreeCamera":
        """512x512 pixels, f = 800 px (about 35.5 degrees), T = 40 ms."""
        K = CameraIntrinsics(512, 512, 800.0, 800.0, 255.5, 255.5)
        return cls(K, np.asarray(world_from_cam, float), **kw)

    @property
    def K(self) -> np.ndarray:
        """What the controller believes the calibration to be."""
        return self.intrinsics.K if self.K_believed is None else np.asarray(self.K_believed, float)

    def step(self, nu, omega) -> None:
        """Move with the velocity screw for one sampling period."""
        self.world_from_cam = self.world_from_cam @ se3_exp(np.asarray(nu) * self.dt, np.asarray(omega) * self.dt)

    def observe(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixels (N, 2) (with noise), depths (N,), and in-view mask (N,)."""
        T = np.linalg.inv(self.world_from_cam)
        P = points_world @ T[:3, :3].T + T[:3, 3]
        Z = P[:, 2]
        K = self.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K.fx * P[:, 0] / Z + K.cx
            v = K.fy * P[:, 1] / Z + K.cy
        px = np.column_stack([u, v])
        if self.noise_px > 0:
            px = px + self.rng.normal(0.0, self.noise_px, px.shape)
        vis = (Z > 0) & (px[:, 0] >= 0) & (px[:, 0] <= K.width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= K.height - 1)
        return px, Z, vis
