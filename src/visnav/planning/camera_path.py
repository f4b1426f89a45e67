"""Camera paths that keep a planar target in view: a potential field in the
camera's pose space (thesis Sect. 5.4.2, eqs. 5.26-5.37, after Mezouar and
Chaumette, "Path planning for robust image-based control", IEEE T-RA 2002)
and the image trajectories it gives (eqs. 5.39-5.40).

Pose parametrization: ``Y = (t, u theta)`` (6,), the current camera in the
goal camera's frame, ``X_goal = R X_cur + t`` with ``R = R(u theta)``
(goal_from_cur; metres and radians). ``Y = 0`` is the goal.

Potentials
----------
* attractive (eq. 5.27): ``V_a = 1/2 |Y|^2``, force ``F_a = -Y`` (eq. 5.28);
* visibility (eq. 5.29, with the fourth factor read as ``(1 - v_j / v_m)``,
  one factor per image border, as ``../shared/thesis/READING-NOTES.md``
  gives it). For a feature at pixel ``(u, v)`` of a ``W x H`` image,
  ``b = (u - u_m)(u_M - u)(v - v_m)(v_M - v) / ((W/2)^2 (H/2)^2)`` is 1 at the
  centre and falls to 0 at every border. The thesis sums ``1/b`` over the
  features within ``alpha`` of a border; summed like that, the potential
  jumps when a feature enters the band. Here each feature contributes
  ``1/2 max(1/b - 1/b_alpha, 0)^2`` (``b_alpha``: ``b`` of a point ``alpha``
  from one border, mid-way along the other axis), which is zero outside the
  band and continuously differentiable, and is infinite where a feature
  leaves the image or goes behind the camera.

The force is ``F = F_a - kappa grad V_r``. Its gradient is taken through the
pose parametrization by the chain rule (the thesis's eqs. 5.31-5.37 write
the same product with the point interaction matrix and the map from the
velocity screw to ``Y``): for a point ``X_c = R^T (X_goal - t)``,
``dX_c/dt = -R^T`` and ``dX_c/d(u theta) = [X_c]_x J_r(u theta)`` with
``J_r`` the right Jacobian of SO(3); ``tests/planning/test_camera_path.py``
checks it against finite differences. The path follows eq. 5.26,
``Y_{k+1} = Y_k + epsilon F / |F|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.rotation import matrix_from_angle_axis, skew

__all__ = ["CameraPathConfig", "CameraPath", "QLearningConfig", "LearntPath", "band_potential", "visibility_potential",
           "potential_force", "plan_camera_path", "learn_camera_path", "path_energy", "image_trajectory",
           "project_points"]


@dataclass(frozen=True)
class CameraPathConfig:
    """The planner's parameters: ``alpha_px`` the border band, ``kappa`` the
    visibility potential's weight against the attractive one, ``step`` the
    length ``epsilon`` of one transition (in ``Y``'s mixed units: metres and
    radians), ``max_steps`` the most transitions. ``repulsion=False`` plans
    on the attractive potential alone (the thesis's Fig. 5.10)."""

    alpha_px: float = 60.0
    kappa: float = 1e-3
    step: float = 0.01
    max_steps: int = 2000
    repulsion: bool = True

    def validate(self) -> None:
        if not (self.alpha_px > 0 and self.kappa >= 0 and self.step > 0 and self.max_steps >= 1):
            raise InvalidInputError("alpha_px and step must be > 0, kappa >= 0 and max_steps >= 1")


@dataclass(frozen=True)
class CameraPath:
    """A planned path: ``poses`` (k, 6) ``Y`` from the start to the goal,
    ``pixels`` (k, N, 2) the target's points seen from each, ``converged``
    whether it reached the goal within ``max_steps``, and ``min_border_px``
    the least distance of any point to the image border along it (negative:
    a point left the image)."""

    poses: np.ndarray
    pixels: np.ndarray
    converged: bool
    min_border_px: float


def _pose(Y) -> tuple[np.ndarray, np.ndarray]:
    Y = np.asarray(Y, float).reshape(6)
    return Y[:3], matrix_from_angle_axis(Y[3:])


def project_points(Y, points_goal: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths (N,) of ``points_goal`` (N, 3; the goal
    camera's frame, metres) seen by the camera at pose ``Y`` (module docs)."""
    t, R = _pose(Y)
    Xc = (np.asarray(points_goal, float) - t) @ R  # R^T (X - t), row-wise
    Z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * Xc[:, 0] / Z + K[0, 2]
        v = K[1, 1] * Xc[:, 1] / Z + K[1, 2]
    return np.column_stack([u, v]), Z


def _right_jacobian(phi: np.ndarray) -> np.ndarray:
    """``J_r`` of SO(3) at ``phi = u theta``: ``R(phi + d) ~ R(phi) exp([J_r d]_x)``."""
    th = float(np.linalg.norm(phi))
    P = skew(phi)
    if th < 1e-6:
        return np.eye(3) - 0.5 * P + P @ P / 6.0
    return np.eye(3) - (1 - math.cos(th)) / th**2 * P + (th - math.sin(th)) / th**3 * P @ P


def _band(size: tuple[int, int], alpha_px: float) -> float:
    """``1 / b_alpha`` (module docs)."""
    W, H = size
    b = alpha_px * (W - alpha_px) / (W / 2.0) ** 2
    return 1.0 / b


def band_potential(pixels: np.ndarray, size: tuple[int, int], alpha_px: float, *, gradient: bool = False):
    """The visibility potential of image points (module docs) from their
    pixels (N, 2) in a ``size`` = (W, H) image: ``V`` (infinite where a point
    is outside the image or not finite); with ``gradient``, ``(V, dV/dpixels
    (N, 2))`` (zero where ``V`` is infinite)."""
    W, H = size
    px = np.asarray(pixels, float).reshape(-1, 2)
    u, v = px[:, 0], px[:, 1]
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(px).all(axis=1) & (u > 0) & (u < W) & (v > 0) & (v < H)
    if not inside.all():
        return (math.inf, np.zeros_like(px)) if gradient else math.inf
    c = 1.0 / ((W / 2.0) ** 2 * (H / 2.0) ** 2)
    fu, fv = u * (W - u), v * (H - v)
    b = c * fu * fv
    phi = np.maximum(1.0 / b - _band(size, alpha_px), 0.0)
    V = 0.5 * float(np.sum(phi**2))
    if not gradient:
        return V
    # d(1/b)/d(u, v), weighted by phi (zero outside the band)
    dinv = -np.column_stack([c * (W - 2 * u) * fv, c * fu * (H - 2 * v)]) / b[:, None] ** 2
    return V, phi[:, None] * dinv


def visibility_potential(Y, points_goal: np.ndarray, K: np.ndarray, size: tuple[int, int], alpha_px: float,
                         *, gradient: bool = False):
    """``V_r(Y)`` (module docs) for the camera at ``Y``; with ``gradient``,
    ``(V_r, grad V_r (6,))``. ``size``: image ``(W, H)`` px. Infinite (and a
    zero gradient) where a point is behind the camera or outside the image."""
    px, Z = project_points(Y, points_goal, K)
    if (Z <= 1e-9).any():
        return (math.inf, np.zeros(6)) if gradient else math.inf
    if not gradient:
        return band_potential(px, size, alpha_px)
    V, dpx = band_potential(px, size, alpha_px, gradient=True)
    if not math.isfinite(V):
        return V, np.zeros(6)
    act = np.flatnonzero(np.any(dpx != 0, axis=1))
    g = np.zeros(6)
    if len(act):
        t, R = _pose(Y)
        Xc = (np.asarray(points_goal, float)[act] - t) @ R
        Jr = _right_jacobian(np.asarray(Y, float)[3:])
        for X, w in zip(Xc, dpx[act], strict=True):
            x, y, z = X
            dpi = np.array([[K[0, 0] / z, 0.0, -K[0, 0] * x / z**2], [0.0, K[1, 1] / z, -K[1, 1] * y / z**2]])
            dX = np.hstack([-R.T, skew(X) @ Jr])  # (3, 6): dX_c / dY
            g += w @ dpi @ dX
    return V, g


def potential_force(Y, points_goal: np.ndarray, K: np.ndarray, size: tuple[int, int],
                    cfg: CameraPathConfig) -> np.ndarray:
    """``F(Y) = -Y - kappa grad V_r(Y)`` (6,) (eqs. 5.28 and 5.30; without
    ``repulsion`` the attractive force alone)."""
    F = -np.asarray(Y, float).reshape(6)
    if cfg.repulsion:
        _, g = visibility_potential(Y, points_goal, K, size, cfg.alpha_px, gradient=True)
        F = F - cfg.kappa * g
    return F


def _border(px: np.ndarray, Z: np.ndarray, size: tuple[int, int]) -> float:
    W, H = size
    if (Z <= 0).any():
        return -math.inf
    return float(np.min(np.minimum.reduce([px[:, 0], W - px[:, 0], px[:, 1], H - px[:, 1]])))


def plan_camera_path(Y0, points_goal: np.ndarray, K: np.ndarray, size: tuple[int, int],
                     cfg: CameraPathConfig | None = None) -> CameraPath:
    """The path of eq. 5.26 from ``Y0`` (6,) to the goal ``Y = 0``: steps of
    ``cfg.step`` along the force until the goal is within one step (then the
    goal itself ends the path). With repulsion, a step that would put a point
    outside the image is halved until it does not (down to 1e-6 of a step;
    then the planner stops, not converged). ``points_goal`` (N, 3): the
    target in the goal camera's frame (m); ``K`` (3, 3); ``size`` (W, H) px.
    InvalidInputError for bad shapes or a start where a point is not in front
    of the camera; DegenerateGeometryError for fewer than 3 points."""
    cfg = cfg or CameraPathConfig()
    cfg.validate()
    P = np.asarray(points_goal, float)
    if P.ndim != 2 or P.shape[1] != 3 or not np.isfinite(P).all():
        raise InvalidInputError(f"points_goal must be finite with shape (N, 3), got {P.shape}")
    if len(P) < 3:
        raise DegenerateGeometryError("a target needs at least 3 points")
    Y = np.asarray(Y0, float).reshape(6)
    if not np.isfinite(Y).all():
        raise InvalidInputError(f"the start pose must be finite, got {Y}")
    px, Z = project_points(Y, P, K)
    if (Z <= 0).any():
        raise InvalidInputError("the start pose has target points behind the camera")
    return _walk(Y, P, K, size, cfg, lambda k, Y_, F: F)[0]


def path_energy(forces: np.ndarray) -> dict:
    """The energy measures of eq. 5.41 over a path's net forces (k, 6):
    ``sum F^T F`` and the discrete acceleration ``sum dF^T dF``."""
    F = np.asarray(forces, float).reshape(-1, 6)
    dF = np.diff(F, axis=0)
    return {"force": float(np.sum(F * F)), "acceleration": float(np.sum(dF * dF))}


@dataclass(frozen=True)
class QLearningConfig:
    """Q-learning over the potential field (Sect. 5.4.2's algorithm):
    ``gamma`` the discount (the thesis: 0.7), ``points`` how many
    intermediate poses the path has (the thesis: about 100; the step
    ``epsilon`` is the start's distance ``|Y0|`` over ``points``), at most
    ``episodes`` episodes (the thesis used 20), stopping when no pose of a
    path moves more than ``tol`` (``Y``'s units) from the previous episode's."""

    gamma: float = 0.7
    points: int = 100
    episodes: int = 20
    tol: float = 1e-3

    def validate(self) -> None:
        if not (0 <= self.gamma < 1 and self.points >= 2 and self.episodes >= 1 and self.tol > 0):
            raise InvalidInputError("gamma in [0, 1), points >= 2, episodes >= 1 and tol > 0 are needed")


@dataclass(frozen=True)
class LearntPath:
    """What :func:`learn_camera_path` did: ``paths`` the potential field's
    path (episode 0) and each episode's, ``energies`` their
    :func:`path_energy`, and ``episodes`` until the path stopped changing
    (``converged``) or the limit. ``best`` indexes the learnt path: of the
    paths that reach the goal, the one of least acceleration energy (eq.
    5.41), so that an episode whose Q-values ran away (near the image
    border the visibility force is steep, and its differences grow from
    episode to episode) never replaces a better path."""

    paths: list
    energies: list
    episodes: int
    converged: bool
    best: int = 0

    @property
    def path(self) -> "CameraPath":
        """The learnt path, ``paths[best]``."""
        return self.paths[self.best]

    @property
    def energy(self) -> dict:
        """The learnt path's :func:`path_energy`."""
        return self.energies[self.best]


def _walk(Y0, P, K, size, cfg: CameraPathConfig, direction) -> tuple[CameraPath, np.ndarray]:
    """Steps of ``cfg.step`` from ``Y0`` along ``direction(k, Y, F)`` (the
    force ``F`` at ``Y`` given), halved where a point would leave the image
    (with ``cfg.repulsion``), until the goal is within a step; returns the
    path and its net forces."""
    Y = np.asarray(Y0, float).reshape(6).copy()
    px, Z = project_points(Y, P, K)
    poses, pixels, forces, border = [Y.copy()], [px], [], _border(px, Z, size)
    converged = False
    for k in range(cfg.max_steps):
        F = potential_force(Y, P, K, size, cfg)
        forces.append(F)
        if np.linalg.norm(Y) <= cfg.step:
            Y, converged = np.zeros(6), True
        else:
            d = direction(k, Y, F)
            eps = cfg.step
            while True:
                cand = Y + eps * d / max(float(np.linalg.norm(d)), 1e-12)
                if not cfg.repulsion or math.isfinite(visibility_potential(cand, P, K, size, cfg.alpha_px)):
                    break
                eps /= 2.0
                if eps < 1e-6 * cfg.step:
                    return CameraPath(np.array(poses), np.array(pixels), False, border), np.array(forces)
            Y = cand
        px, Z = project_points(Y, P, K)
        poses.append(Y.copy())
        pixels.append(px)
        border = min(border, _border(px, Z, size))
        if converged:
            forces.append(np.zeros(6))
            break
    return CameraPath(np.array(poses), np.array(pixels), converged, border), np.array(forces)


def learn_camera_path(Y0, points_goal: np.ndarray, K: np.ndarray, size: tuple[int, int],
                      cfg: CameraPathConfig | None = None, qcfg: QLearningConfig | None = None) -> LearntPath:
    """Q-learning over the potential field (Sect. 5.4.2; eq. 5.1 in the
    standard form of ``../shared/thesis/READING-NOTES.md``, the algorithm's
    update read as ``Q_k = F_k + gamma (Q_{k+1} - Q_k)``).

    Episode 0 is the potential field's path (eq. 5.26) with ``Q_k = F_k``,
    the net force at its ``k``-th pose. Each later episode walks from ``Y0``
    again: at its ``k``-th pose the force ``F`` there updates
    ``Q_k <- F + gamma (Q_{k+1} - Q_k)`` (the previous episode's values),
    and the step goes along ``Q_k`` (eq. 5.38); past the previous episode's
    last pose, along the force alone. The goal's value is 0 (absorbing).
    Steps that would put a point outside the image are halved, as in
    :func:`plan_camera_path`. ``cfg.step`` is replaced by ``|Y0| /
    qcfg.points``."""
    qcfg = qcfg or QLearningConfig()
    qcfg.validate()
    cfg = cfg or CameraPathConfig()
    cfg.validate()
    P = np.asarray(points_goal, float)
    Y0 = np.asarray(Y0, float).reshape(6)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3 or not np.isfinite(Y0).all():
        raise InvalidInputError("points_goal must be (N >= 3, 3) and the start finite")
    cfg = CameraPathConfig(**{**cfg.__dict__, "step": float(np.linalg.norm(Y0)) / qcfg.points, "repulsion": True})
    path, Q = _walk(Y0, P, K, size, cfg, lambda k, Y, F: F)
    paths, energies = [path], [path_energy(Q)]
    converged = False
    episodes = 0
    for _ in range(qcfg.episodes):
        episodes += 1
        newQ = []

        def direction(k, Y, F, Q=Q, newQ=newQ):
            if k + 1 < len(Q):
                q = F + qcfg.gamma * (Q[k + 1] - Q[k])
            else:
                q = F
            newQ.append(q)
            return q

        path, forces = _walk(Y0, P, K, size, cfg, direction)
        Q = np.array(newQ + [np.zeros(6)])
        move = _path_change(paths[-1].poses, path.poses)
        paths.append(path)
        energies.append(path_energy(forces))
        if move < qcfg.tol:
            converged = True
            break
    reach = [i for i, p in enumerate(paths) if p.converged] or [0]
    best = min(reach, key=lambda i: (energies[i]["acceleration"], i))
    return LearntPath(paths, energies, episodes, converged, best)


def _path_change(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance between the poses of two paths at the same step (the shorter padded with its end)."""
    n = max(len(a), len(b))
    pa = np.vstack([a, np.repeat(a[-1:], n - len(a), axis=0)])
    pb = np.vstack([b, np.repeat(b[-1:], n - len(b), axis=0)])
    return float(np.linalg.norm(pa - pb, axis=1).max())


def image_trajectory(poses: np.ndarray, goal_pixels: np.ndarray, K: np.ndarray, n_goal, d_goal: float) -> np.ndarray:
    """The desired image of each planned pose (eqs. 5.39-5.40): the goal
    image's points (N, 2) px on the plane ``n_goal^T X = d_goal`` (the goal
    camera's frame) mapped by the homography of pose ``Y = (t, u theta)``,
    ``H = R^T - R^T t n^T / d`` (cur_from_goal, eq. 4.5's
    ``H = R' + t' n^T / d`` with ``R' = R^T`` and ``t' = -R^T t``; the
    thesis prints it as ``R - R^T t n*^T`` in its own convention), in pixels
    ``K H K^-1``. Returns (k, N, 2)."""
    n = np.asarray(n_goal, float).reshape(3)
    n = n / np.linalg.norm(n)
    if not d_goal > 0:
        raise InvalidInputError(f"the plane's distance must be > 0, got {d_goal}")
    g = np.column_stack([np.asarray(goal_pixels, float), np.ones(len(goal_pixels))])
    Kinv = np.linalg.inv(K)
    out = []
    for Y in np.asarray(poses, float).reshape(-1, 6):
        t, R = _pose(Y)
        G = K @ (R.T - np.outer(R.T @ t, n) / d_goal) @ Kinv
        q = g @ G.T
        out.append(q[:, :2] / q[:, 2:])
    return np.array(out)
