"""Visual servo control laws.

Conventions: the camera velocity screw ``(nu, omega)`` is expressed in the
current camera frame (OpenCV axes), metres/s and rad/s. The geometric
estimate relates the current view to the goal view: ``R`` and ``t`` are
``cur_from_goal`` (``X_cur = R X_goal + t``), so the goal's optical centre
sits at ``t`` in the current frame; the plane is ``n^T X_goal = d*``
(normal ``n`` and distance ``d*`` in the goal frame), and the Euclidean
homography is ``H = R + t n^T / d*`` (eq. 4.5 with the roles of the views
as in DESIGN.md: ``H_cur_from_goal``).

Laws
----
* :func:`law_3d` -- position-based control (thesis App. B Sect. 4, after
  Chaumette & Hutchinson 2006): ``nu = lambda_v (t/d*) d*_hat``,
  ``omega = lambda_w theta u`` with ``theta u`` the angle-axis of ``R``.
  The thesis writes both with a minus sign because its ``(R, t)`` is
  ``goal_from_cur``; the motion is the same: a straight line of the optical
  centre to the goal and an exponential decrease of the rotation.
* :func:`law_visibility` -- the thesis's modified law (App. B eq. 9): the
  3-D law for ``nu`` and ``omega_z``, while ``omega_x, omega_y`` make one
  image point move straight to its goal position, compensating the image
  motion caused by ``nu`` and ``omega_z`` (eq. 5). Depth from eqs. 6-8.
* :func:`law_ibvs` -- image-based control with the point interaction
  matrix, ``v = -lambda L^+ (s - s*)``.
* :func:`law_2half_d` -- 2 1/2 D visual servoing (Malis, Chaumette &
  Boudet, IEEE T-RA 1999).
* :func:`displacement_step` -- the discrete "move a pre-specified distance in
  the prescribed direction" of Sect. 4.4.
"""

from __future__ import annotations

import math

import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.rotation import angle_axis_from_matrix, check_rotation, skew

__all__ = [
    "interaction_matrix",
    "depth_from_homography",
    "law_3d",
    "law_visibility",
    "law_ibvs",
    "law_2half_d",
    "displacement_step",
]


def interaction_matrix(x: float, y: float, Z: float) -> np.ndarray:
    """Interaction matrix of a normalised image point (Chaumette & Hutchinson
    2006; thesis App. B eq. 4 in its standard form), shape ``(2, 6)``:
    ``[xdot, ydot] = L [nu, omega]`` for a static point seen by a camera
    moving with velocity ``(nu, omega)`` in its own frame.

    Raises DegenerateGeometryError for ``Z <= 0`` (eq. 9's only singularity).
    """
    if not (Z > 0) or not math.isfinite(Z):
        raise DegenerateGeometryError(f"point depth must be positive and finite, got {Z}")
    iz = 1.0 / Z
    return np.array(
        [
            [-iz, 0.0, x * iz, x * y, -(1.0 + x * x), y],
            [0.0, -iz, y * iz, 1.0 + y * y, -x * y, -x],
        ]
    )


def depth_from_homography(H: np.ndarray, R: np.ndarray, n: np.ndarray, d_goal: float, p: np.ndarray) -> float:
    """Depth ``Z`` of a current-image point on the plane (App. B eqs. 6-8).

    With ``H`` scaled so that ``H = R + t n^T / d*`` exactly, ``det H = d/d*``
    where ``d`` is the plane's distance in the current frame; the plane's
    normal there is ``R n``, so ``Z = d* det(H) / ((R n)^T p)`` for the
    normalised point ``p = (x, y, 1)``.
    """
    det = float(np.linalg.det(H))
    nc = np.asarray(R) @ np.asarray(n)
    den = float(nc @ np.asarray(p, float))
    if det <= 0 or abs(den) < 1e-9:
        raise DegenerateGeometryError("plane seen edge-on or behind the camera: depth undefined")
    return d_goal * det / den


def law_3d(R, t_over_d, d_goal_hat: float, *, lambda_v: float = 0.5, lambda_w: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Position-based law: ``nu = lambda_v (t/d*) d*_hat``, ``omega = lambda_w theta u``.

    Returns ``(nu (3,), omega (3,))``.
    """
    R = check_rotation(R, tol=1e-5)
    nu = lambda_v * np.asarray(t_over_d, float).reshape(3) * float(d_goal_hat)
    omega = lambda_w * angle_axis_from_matrix(R)
    return nu, omega


def law_visibility(R, t_over_d, n, H, d_goal_hat: float, x_cur, x_goal, *, lambda_v: float = 0.5,
                   lambda_xy: float = 0.5, lambda_z: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The thesis's modified control (App. B eq. 9).

    ``x_cur`` and ``x_goal`` are one point's normalised coordinates (2,) in
    the current and goal images (e.g. the centroid of the features).
    ``nu`` and ``omega_z`` come from the 3-D law; ``omega_xy`` solves eq. 5
    so that the point's image motion is ``-lambda_xy (x - x*)`` (a straight
    line in the image).
    """
    nu, omega = law_3d(R, t_over_d, d_goal_hat, lambda_v=lambda_v, lambda_w=lambda_z)
    x, y = float(x_cur[0]), float(x_cur[1])
    Z = depth_from_homography(H, R, n, d_goal_hat, np.array([x, y, 1.0]))
    L = interaction_matrix(x, y, Z)
    Lv, Lxy, Lz = L[:, :3], L[:, 3:5], L[:, 5]
    e = np.array([x, y]) - np.asarray(x_goal, float).reshape(2)
    wz = omega[2]
    rhs = -lambda_xy * e - Lv @ nu - Lz * wz
    if abs(np.linalg.det(Lxy)) < 1e-9:
        raise DegenerateGeometryError("rotation part of the interaction matrix is singular")
    wxy = np.linalg.solve(Lxy, rhs)
    return nu, np.array([wxy[0], wxy[1], wz])


def law_ibvs(x_cur, x_goal, Z, *, lam: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Image-based law ``v = -lambda L^+ (s - s*)`` on N >= 3 points.

    ``x_cur``, ``x_goal``: (N, 2) normalised points; ``Z``: (N,) depths used in
    the interaction matrix (current depths, or the goal's for the common
    constant-matrix variant).
    """
    xc, xg = np.asarray(x_cur, float), np.asarray(x_goal, float)
    Z = np.asarray(Z, float).reshape(-1)
    if xc.shape != xg.shape or xc.ndim != 2 or xc.shape[1] != 2 or len(Z) != len(xc):
        raise InvalidInputError(f"expected (N, 2) point sets and (N,) depths, got {xc.shape}, {xg.shape}, {Z.shape}")
    if len(xc) < 3:
        raise DegenerateGeometryError("IBVS needs at least 3 points")
    L = np.vstack([interaction_matrix(x, y, z) for (x, y), z in zip(xc, Z)])
    v = -lam * np.linalg.pinv(L) @ (xc - xg).reshape(-1)
    return v[:3], v[3:]


def _L_omega(theta_u: np.ndarray) -> np.ndarray:
    """``d(theta u)/dt = L_w omega`` for ``theta u`` of ``goal_from_cur`` and
    ``omega`` in the current frame (Malis et al. 1999's ``L_w``; with this
    convention the rotation is perturbed on the right, hence ``+ theta/2``:
    the inverse right Jacobian of SO(3))."""
    th = float(np.linalg.norm(theta_u))
    if th < 1e-9:
        return np.eye(3)
    u = theta_u / th
    U = skew(u)
    sinc = lambda a: 1.0 if abs(a) < 1e-12 else math.sin(a) / a  # noqa: E731
    return np.eye(3) + (th / 2) * U + (1 - sinc(th) / sinc(th / 2) ** 2) * U @ U


def law_2half_d(R, x_cur, x_goal, log_rho: float, Z: float, *, lam: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """2 1/2 D visual servoing (Malis, Chaumette & Boudet 1999).

    Error ``e = (x - x*, y - y*, log(Z/Z*), theta u)`` with ``theta u`` the
    rotation from the current to the goal frame (``goal_from_cur``, i.e. the
    inverse of ``R = cur_from_goal``); ``Z`` is the current depth of the
    reference point. The interaction matrix is block upper-triangular, so
    ``omega = -lambda L_w^-1 theta u`` and ``nu = -L_v^-1 (lambda m_e + L_vw omega)``.
    """
    R = check_rotation(R, tol=1e-5)
    x, y = float(x_cur[0]), float(x_cur[1])
    if not (Z > 0):
        raise DegenerateGeometryError(f"reference point depth must be positive, got {Z}")
    tu = angle_axis_from_matrix(R.T)
    omega = -lam * np.linalg.solve(_L_omega(tu), tu)
    me = np.array([x - x_goal[0], y - x_goal[1], log_rho])
    Lv = (1.0 / Z) * np.array([[-1.0, 0.0, x], [0.0, -1.0, y], [0.0, 0.0, -1.0]])
    Lvw = np.array([[x * y, -(1 + x * x), y], [1 + y * y, -x * y, -x], [-y, x, 0.0]])
    nu = -np.linalg.solve(Lv, lam * me + Lvw @ omega)
    return nu, omega


def displacement_step(R, t_over_d, d_goal_hat: float, *, step_m: float = 0.1, rot_fraction: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The discrete servo step of Sect. 4.4: a translation of at most
    ``step_m`` metres toward the goal's optical centre and a rotation of
    ``rot_fraction`` of the remaining angle-axis, both in the current frame.

    Returns ``(translation (3,) m, rotation vector (3,) rad)``.
    """
    t = np.asarray(t_over_d, float).reshape(3) * float(d_goal_hat)
    dist = float(np.linalg.norm(t))
    move = t if dist <= step_m else t * (step_m / dist)
    return move, rot_fraction * angle_axis_from_matrix(check_rotation(R, tol=1e-5))
