"""Relative pose of two views of a scene that need not be planar, and the
choice between a homography and an essential matrix (Sect. 4.4).

The essential matrix comes from OpenCV's five-point solver inside USAC
(``cv2.findEssentialMat``) and is decomposed with the cheirality check
(``cv2.recoverPose``): ``X_cur = R X_ref + t`` with ``|t| = 1``.

The model is chosen by Torr's Geometric Robust Information Criterion
(GRIC; P. Torr, "Geometric motion segmentation and model selection",
Phil. Trans. R. Soc. A 356, 1998):

.. math:: \\mathrm{GRIC} = \\sum_i \\rho(e_i^2 / \\sigma^2) + \\lambda_1 d\\, n + \\lambda_2 k,
          \\quad \\rho(x) = \\min(x, \\lambda_3 (r - d))

with ``r = 4`` (two image points), ``d`` the model's dimension (H: 2,
E: 3), ``k`` its parameters (H: 8, E: 5), ``lambda_1 = log r``,
``lambda_2 = log(r n)``, ``lambda_3 = 2``. Errors are the symmetric
transfer error for H and the Sampson distance for E, in pixels. A planar
scene (or a pure rotation) makes H win; depth variation with translation
makes E win.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.camera import check_intrinsics
from visnav.geometry.estimation import _collinear, estimate_homography, seed_robust_fit, transfer_error
from visnav.geometry.ground import camera_motion_from_ground_pose
from visnav.geometry.rotation import skew

__all__ = ["EssentialFit", "estimate_essential", "triangulate", "sampson_distance", "epipolar_support", "gric",
           "ModelChoice", "choose_model"]


@dataclass(frozen=True)
class EssentialFit:
    """``E`` (3, 3); ``R`` (3, 3) and unit ``t`` (3,) ``cur_from_ref``;
    ``inliers`` bool mask; ``in_front`` the inliers triangulated in front of both cameras."""

    E: np.ndarray
    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    in_front: int


def _pts(p, name) -> np.ndarray:
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or not np.isfinite(a).all():
        raise InvalidInputError(f"{name} must be finite with shape (N, 2), got {a.shape}")
    return a


def estimate_essential(pts_ref, pts_cur, K, *, threshold_px: float = 1.0, confidence: float = 0.999) -> EssentialFit:
    """Robust essential matrix and the relative pose it implies (pixels in, same K for both views).

    Raises DegenerateGeometryError for fewer than 8 matches, points that lie
    on a line in either image (no epipolar geometry is determined by them) or
    no model; InvalidInputError for a threshold or confidence out of range or
    a K that is not a finite invertible (3, 3) matrix.
    """
    a, b = _pts(pts_ref, "pts_ref"), _pts(pts_cur, "pts_cur")
    if len(a) != len(b):
        raise InvalidInputError("pts_ref and pts_cur differ in length")
    if not threshold_px > 0 or not 0 < confidence < 1:
        raise InvalidInputError(f"threshold_px must be > 0 and confidence in (0, 1), got {threshold_px}, {confidence}")
    if len(a) < 8:
        raise DegenerateGeometryError(f"an essential matrix needs at least 8 matches here, got {len(a)}")
    if _collinear(a) or _collinear(b):
        raise DegenerateGeometryError("the matched points lie on a line: they determine no essential matrix")
    K = check_intrinsics(K)
    seed_robust_fit()
    E, mask = cv2.findEssentialMat(a, b, K, method=cv2.USAC_MAGSAC, prob=confidence, threshold=threshold_px)
    if E is None or E.shape != (3, 3) or mask is None:
        raise DegenerateGeometryError("no essential matrix found for these matches")
    inl = mask.ravel().astype(bool)
    n_front, R, t, mask2 = cv2.recoverPose(E, a[inl], b[inl], K)
    return EssentialFit(E, R, t.ravel() / max(np.linalg.norm(t), 1e-12), inl, int(n_front))


def triangulate(K, R, t, pts_ref, pts_cur) -> np.ndarray:
    """Points (N, 3) in the reference camera's frame (units of ``t``) from
    matches ``pts_ref`` -> ``pts_cur`` (N, 2) px of one camera ``K`` (3, 3)
    whose views are related by ``X_cur = R X_ref + t`` (linear DLT,
    :func:`cv2.triangulatePoints`; Hartley and Zisserman Sect. 12.2). A point
    at infinity (homogeneous weight ~0) comes back with very large
    coordinates; callers check depths."""
    a, b = _pts(pts_ref, "pts_ref"), _pts(pts_cur, "pts_cur")
    K = np.asarray(K, float)
    Xh = cv2.triangulatePoints(K @ np.eye(3, 4), K @ np.column_stack([np.asarray(R, float), np.asarray(t, float)]),
                               a.T, b.T)
    return (Xh[:3] / np.where(np.abs(Xh[3]) < 1e-12, 1e-12, Xh[3])).T


def sampson_distance(F, pts_ref, pts_cur) -> np.ndarray:
    """First-order geometric distance to the epipolar constraint ``x_cur^T F x_ref = 0`` (pixels), shape (N,)."""
    a, b = _pts(pts_ref, "pts_ref"), _pts(pts_cur, "pts_cur")
    x1 = np.column_stack([a, np.ones(len(a))])
    x2 = np.column_stack([b, np.ones(len(b))])
    Fx1 = x1 @ F.T
    Ftx2 = x2 @ F
    num = np.sum(x2 * Fx1, axis=1)
    den = Fx1[:, 0] ** 2 + Fx1[:, 1] ** 2 + Ftx2[:, 0] ** 2 + Ftx2[:, 1] ** 2
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-300))


def epipolar_support(pts_view, pts_query, K, ground_pose, height_m: float, tilt_rad: float,
                     threshold_px: float) -> int:
    """How many matches ``pts_view`` (N, 2) -> ``pts_query`` (N, 2), pixels of
    one camera ``K`` at ``height_m`` and ``tilt_rad``, agree with the camera
    motion that a floor registration implies (``ground_pose``: the view
    camera's ground frame in the query's, x, y, theta): Sampson distance
    (Hartley and Zisserman, eq. 11.9) under ``threshold_px`` to the essential
    matrix ``[t]x R`` of that metric motion, and, triangulated with it, in
    front of both cameras at 0.1-20 m (a chance epipolar agreement usually
    triangulates behind a camera). With (almost) no baseline (< 2 cm) the
    matches must map by the rotation alone, within twice the threshold. A
    floor that repeats can register falsely; the walls and furniture of the
    whole image then rarely agree."""
    pv, pq = _pts(pts_view, "pts_view"), _pts(pts_query, "pts_query")
    if len(pv) < 8:
        return 0
    K = np.asarray(K, float)
    R, t = camera_motion_from_ground_pose(np.asarray(ground_pose, float), height_m, tilt_rad)
    n = float(np.linalg.norm(t))
    if n < 0.02:
        p = np.column_stack([pv, np.ones(len(pv))]) @ (K @ R @ np.linalg.inv(K)).T
        return int((np.linalg.norm(p[:, :2] / p[:, 2:] - pq, axis=1) < 2 * threshold_px).sum())
    Kinv = np.linalg.inv(K)
    ok = sampson_distance(Kinv.T @ skew(t / n) @ R @ Kinv, pv, pq) < threshold_px
    if not ok.any():
        return 0
    # view camera b = reference (identity), query camera a: X_a = R X_b + t
    Xb = triangulate(K, R, t, pv[ok], pq[ok])
    za, zb = (Xb @ R.T + t)[:, 2], Xb[:, 2]
    return int(((za > 0.1) & (za < 20) & (zb > 0.1) & (zb < 20)).sum())


def gric(residuals_px: np.ndarray, sigma_px: float, model_dim: int, n_params: int, data_dim: int = 4) -> float:
    """Torr's GRIC score (lower is better) of residuals under a model."""
    e2 = np.asarray(residuals_px, float) ** 2 / sigma_px**2
    n = len(e2)
    rho = np.minimum(e2, 2.0 * (data_dim - model_dim))
    return float(rho.sum() + math.log(data_dim) * model_dim * n + math.log(data_dim * n) * n_params)


@dataclass(frozen=True)
class ModelChoice:
    """The chosen model (``"homography"`` or ``"essential"``), both GRIC
    scores, and the fits (either may be None when it could not be estimated)."""

    model: str
    gric_h: float
    gric_e: float
    homography: object | None
    essential: EssentialFit | None


def choose_model(pts_ref, pts_cur, K, *, sigma_px: float = 1.0) -> ModelChoice:
    """Fit both H and E and keep the one with the lower GRIC."""
    a, b = _pts(pts_ref, "pts_ref"), _pts(pts_cur, "pts_cur")
    K = np.asarray(K, float)
    try:
        hfit = estimate_homography(a, b, threshold_px=3.0 * sigma_px)
        Hinv = np.linalg.inv(hfit.H)
        e_h = np.sqrt((transfer_error(hfit.H, a, b) ** 2 + transfer_error(Hinv, b, a) ** 2) / 2.0)
        g_h = gric(np.nan_to_num(e_h, nan=1e6, posinf=1e6), sigma_px, 2, 8)
    except DegenerateGeometryError:
        hfit, g_h = None, math.inf
    try:
        efit = estimate_essential(a, b, K, threshold_px=sigma_px)
        Kinv = np.linalg.inv(K)
        F = Kinv.T @ efit.E @ Kinv
        g_e = gric(sampson_distance(F, a, b), sigma_px, 3, 5)
    except DegenerateGeometryError:
        efit, g_e = None, math.inf
    if hfit is None and efit is None:
        raise DegenerateGeometryError("neither a homography nor an essential matrix fits these matches")
    return ModelChoice("homography" if g_h <= g_e else "essential", g_h, g_e, hfit, efit)
