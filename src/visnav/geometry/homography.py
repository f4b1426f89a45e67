"""Homographies induced by a plane, and their decomposition into ``(R, t/d, n)``.

Convention (DESIGN.md): ``H_cur_from_ref`` maps reference points to current
points. With ``X_cur = R X_ref + t`` and the plane ``n^T X_ref = d`` (``n``
unit, ``d > 0`` its distance from the reference camera), normalised image
points satisfy ``m_cur ~ H m_ref`` with the Euclidean homography

.. math::  H = R + \\frac{t}{d} n^T \\qquad \\text{(thesis eq. 4.5)}

and pixels with ``G = K H K^{-1}``.

The decomposition follows the SVD construction of Ma, Soatto, Kosecka & Sastry
(*An Invitation to 3-D Vision*, 2004, Sect. 5.3.3), equivalent to Faugeras &
Lustman (1988) and to the analytical form of Malis & Vargas (INRIA RR-6303,
2007): four solutions with det R = +1, two pairs related by ``(t/d, n) ->
(-t/d, -n)``. The visibility constraint (reference points in front of the
plane's camera side, ``n^T m_ref > 0``) leaves two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.camera import check_intrinsics
from visnav.geometry.rotation import check_rotation, skew

__all__ = [
    "HomographySolution",
    "homography_from_pose",
    "normalize_homography",
    "decompose",
    "filter_visible",
    "rotation_angle_between",
    "select_by_normal_prior",
    "select_by_previous",
    "select_by_second_plane",
    "refine_two_planes",
]

#: Below this relative gap between the largest and smallest singular value
#: the homography is a pure rotation and the plane is not observable.
PURE_ROTATION_TOL = 1e-6


@dataclass(frozen=True)
class HomographySolution:
    """One decomposition ``H = R + t_over_d n^T``.

    ``R`` (3, 3) is ``cur_from_ref``; ``t_over_d`` (3,) the translation divided
    by the plane's distance in the reference frame; ``n`` (3,) the plane's unit
    normal in the reference frame, or None for a pure rotation (then
    ``t_over_d`` is zero and the plane is unobservable).
    """

    R: np.ndarray
    t_over_d: np.ndarray
    n: np.ndarray | None


def homography_from_pose(R, t, n, d: float = 1.0) -> np.ndarray:
    """``H_cur_from_ref = R + t n^T / d`` (eq. 4.5), shape ``(3, 3)``.

    Parameters
    ----------
    R : (3, 3) rotation ``cur_from_ref``;  t : (3,) translation (metres);
    n : (3,) plane normal in the reference frame (normalised here);
    d : distance of the plane from the reference camera, metres (> 0).
    """
    R = check_rotation(R)
    t = np.asarray(t, dtype=float).reshape(3)
    n = np.asarray(n, dtype=float).reshape(3)
    nn = float(np.linalg.norm(n))
    if nn == 0 or not np.isfinite(nn):
        raise InvalidInputError("plane normal must be a finite non-zero 3-vector")
    if not (d > 0):
        raise InvalidInputError(f"plane distance d must be > 0, got {d}")
    return R + np.outer(t, n / nn) / d


def normalize_homography(H, *, positive_det: bool = False) -> np.ndarray:
    """Scale a homography so that its middle singular value is 1 (the scale at
    which ``H = R + t n^T / d`` holds exactly, up to sign); with
    ``positive_det`` also fix that sign (``det H = d_cur / d > 0`` for a plane
    in front of both cameras).

    Raises
    ------
    DegenerateGeometryError
        For a singular or non-finite matrix.
    """
    M = np.asarray(H, dtype=float)
    if M.shape != (3, 3):
        raise InvalidInputError(f"expected a (3, 3) homography, got shape {M.shape}")
    if not np.isfinite(M).all():
        raise InvalidInputError("homography has NaN or infinite entries")
    s = np.linalg.svd(M, compute_uv=False)
    if s[2] <= 1e-9 * s[0]:
        raise DegenerateGeometryError("homography is singular (det near 0): the points do not define a plane mapping")
    M = M / s[1]
    # det(R + t n^T / d) = d_cur / d > 0 for a plane both cameras see
    return -M if positive_det and np.linalg.det(M) < 0 else M


def decompose(H, K=None, points_ref=None) -> list[HomographySolution]:
    """All decompositions of a plane-induced homography.

    Parameters
    ----------
    H : (3, 3)
        ``H_cur_from_ref``, Euclidean (normalised coordinates), or in pixels
        when ``K`` is given (then ``K^{-1} H K`` is decomposed).
    K : (3, 3), optional
        Camera matrix, the same for both views.
    points_ref : (N, 2) or (N, 3), optional
        Reference image points (pixels if ``K`` is given, else normalised);
        when given, the sign of ``H`` is fixed by positive depth and the
        visibility constraint is applied (:func:`filter_visible`).

    Returns
    -------
    list of HomographySolution
        Four solutions (two with ``points_ref``), each with det R = +1; a
        single one with ``n = None`` for a pure rotation.
    """
    G = np.asarray(H, dtype=float)
    if K is not None:
        K = check_intrinsics(K)
        G = np.linalg.inv(K) @ G @ K
    Hn = normalize_homography(G, positive_det=True)
    m_ref = None
    if points_ref is not None:
        m_ref = _as_rays(points_ref, K)
    U, s, Vt = np.linalg.svd(Hn.T @ Hn)
    s1, s3 = float(s[0]), float(s[2])
    if s1 - s3 < PURE_ROTATION_TOL * s1:
        # H^T H = I: H is a rotation; project onto SO(3) for safety
        u, _, vt = np.linalg.svd(Hn)
        R = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
        return [HomographySolution(R, np.zeros(3), None)]
    V = U  # symmetric: eigenvectors
    if np.linalg.det(V) < 0:
        V = -V
    v1, v2, v3 = V[:, 0], V[:, 1], V[:, 2]
    a, b = np.sqrt(max(1.0 - s3, 0.0)), np.sqrt(max(s1 - 1.0, 0.0))
    den = np.sqrt(s1 - s3)
    sols = []
    for sign in (1.0, -1.0):
        u = (a * v1 + sign * b * v3) / den
        Um = np.column_stack([v2, u, skew(v2) @ u])
        Wm = np.column_stack([Hn @ v2, Hn @ u, skew(Hn @ v2) @ (Hn @ u)])
        R = Wm @ Um.T
        n = skew(v2) @ u
        t = (Hn - R) @ n
        sols.append(HomographySolution(R, t, n))
        sols.append(HomographySolution(R, -t, -n))
    if m_ref is not None:
        sols = filter_visible(sols, m_ref)
    return sols


def _as_rays(points, K) -> np.ndarray:
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] not in (2, 3):
        raise InvalidInputError(f"expected points of shape (N, 2) or (N, 3), got {P.shape}")
    if not np.isfinite(P).all():
        raise InvalidInputError("points have NaN or infinite entries")
    if P.shape[1] == 2:
        P = np.column_stack([P, np.ones(len(P))])
    if K is not None:
        P = P @ np.linalg.inv(np.asarray(K, float)).T
    return P


def filter_visible(solutions: list[HomographySolution], rays_ref) -> list[HomographySolution]:
    """Keep the solutions whose plane lies in front of the reference camera for
    the observed points: ``n^T m_ref > 0`` for (nearly) all of them (Malis &
    Vargas 2007, Sect. 4.1). ``rays_ref`` is (N, 3), normalised (z = 1)."""
    m = np.asarray(rays_ref, dtype=float)
    out = []
    for s in solutions:
        if s.n is None:
            out.append(s)
            continue
        if np.mean(m @ s.n > 0) >= 0.9:
            out.append(s)
    return out


def rotation_angle_between(Ra, Rb) -> float:
    """Angle (radians) of ``Ra^T Rb``."""
    c = (np.trace(np.asarray(Ra).T @ np.asarray(Rb)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def select_by_normal_prior(solutions: list[HomographySolution], n_prior) -> HomographySolution:
    """The solution whose plane normal is closest to a prior (reference frame)."""
    if not solutions:
        raise DegenerateGeometryError("no decomposition to choose from")
    n0 = np.asarray(n_prior, float) / np.linalg.norm(n_prior)
    return max(solutions, key=lambda s: -np.inf if s.n is None else float(s.n @ n0))


def select_by_previous(solutions: list[HomographySolution], previous: HomographySolution) -> HomographySolution:
    """The solution closest to the previous step's (rotation angle plus normal
    angle): the motion between two servo iterations is small."""
    if not solutions:
        raise DegenerateGeometryError("no decomposition to choose from")

    def cost(s):
        c = rotation_angle_between(s.R, previous.R)
        if s.n is not None and previous.n is not None:
            c += float(np.arccos(np.clip(s.n @ previous.n, -1.0, 1.0)))
        return c

    return min(solutions, key=cost)


def select_by_second_plane(solutions_a: list[HomographySolution], solutions_b: list[HomographySolution]
                           ) -> tuple[HomographySolution, HomographySolution]:
    """The compatible pair of two planes' decompositions (App. B Sect. 2).

    Both planes share the camera motion: the right solutions have the same
    ``R`` and translations ``t/d_a`` and ``t/d_b`` that differ only by a
    positive scale. Returns the pair minimising the rotation angle between
    them plus the angle between the translation directions.
    """
    best, pair = np.inf, None
    for a in solutions_a:
        for b in solutions_b:
            c = rotation_angle_between(a.R, b.R)
            na, nb = np.linalg.norm(a.t_over_d), np.linalg.norm(b.t_over_d)
            if na > 1e-12 and nb > 1e-12:
                c += float(np.arccos(np.clip(a.t_over_d @ b.t_over_d / (na * nb), -1.0, 1.0)))
            if c < best:
                best, pair = c, (a, b)
    if pair is None:
        raise DegenerateGeometryError("no decomposition to choose from")
    return pair


def _normal_from_angles(a: float, b: float) -> np.ndarray:
    return np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), math.cos(a)])


def _angles_from_normal(n: np.ndarray) -> tuple[float, float]:
    n = n / np.linalg.norm(n)
    return math.acos(float(np.clip(n[2], -1.0, 1.0))), math.atan2(float(n[1]), float(n[0]))


def refine_two_planes(sol_a: HomographySolution, sol_b: HomographySolution, ref_a, cur_a, ref_b, cur_b, K=None
                      ) -> HomographySolution:
    """Refine the motion shared by two planes on all their points.

    Starting from a compatible pair (:func:`select_by_second_plane`), the
    parameters ``R`` (rotation vector), ``t/d_a``, the two normals and the
    ratio ``d_a/d_b`` are fitted by non-linear least squares (scipy's
    trust-region reflective solver) on the symmetric transfer errors of both
    point sets, ``cur ~ (R + t n_i^T / d_i) ref`` and back. Points are pixels when ``K`` is
    given, else normalised coordinates (N, 2). Returns plane a's solution.
    """
    from scipy.optimize import least_squares  # noqa: PLC0415

    from visnav.geometry.rotation import angle_axis_from_matrix, matrix_from_angle_axis  # noqa: PLC0415

    if sol_a.n is None or sol_b.n is None:
        return sol_a
    Kinv = np.eye(3) if K is None else np.linalg.inv(np.asarray(K, float))

    def norm_pts(p):
        p = np.asarray(p, float)
        q = np.column_stack([p, np.ones(len(p))]) @ Kinv.T
        return q

    ra, ca, rb, cb = (norm_pts(p) for p in (ref_a, cur_a, ref_b, cur_b))
    nb_ = float(np.linalg.norm(sol_b.t_over_d))
    na_ = float(np.linalg.norm(sol_a.t_over_d))
    ratio0 = nb_ / na_ if na_ > 1e-12 else 1.0  # (t/d_b) / (t/d_a) = d_a / d_b
    x0 = np.concatenate([angle_axis_from_matrix(sol_a.R), sol_a.t_over_d, _angles_from_normal(sol_a.n),
                         _angles_from_normal(sol_b.n), [math.log(max(ratio0, 1e-9))]])

    def residuals(x):
        R = matrix_from_angle_axis(x[:3])
        ta = x[3:6]
        na, nb = _normal_from_angles(*x[6:8]), _normal_from_angles(*x[8:10])
        tb = ta * math.exp(x[10])
        out = []
        for H, r, c in ((R + np.outer(ta, na), ra, ca), (R + np.outer(tb, nb), rb, cb)):
            # symmetric transfer error: both images are noisy
            h = r @ H.T
            out.append((h[:, :2] / h[:, 2:3] - c[:, :2]).ravel())
            g = c @ np.linalg.inv(H).T
            out.append((g[:, :2] / g[:, 2:3] - r[:, :2]).ravel())
        return np.concatenate(out)

    res = least_squares(residuals, x0, method="trf", x_scale="jac")
    x = res.x
    return HomographySolution(matrix_from_angle_axis(x[:3]), x[3:6].copy(), _normal_from_angles(*x[6:8]))
