"""Robust estimation of homographies from point matches, and their errors.

Estimation uses OpenCV's USAC framework (MAGSAC++ by default; RANSAC and
LMedS selectable), then refines the model on its inliers by Levenberg-
Marquardt on the transfer error (``cv2.findHomography`` with method 0 on the
inlier set is a least-squares DLT; OpenCV's USAC already runs LM on the
final inliers, we re-run it with a tighter threshold to polish).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError

__all__ = ["HomographyFit", "estimate_homography", "transfer_error", "normalized_reprojection_error", "METHODS",
           "ROBUST_FIT_SEED", "seed_robust_fit"]

#: OpenCV's random generator is seeded with this before every robust fit of visnav's, so that a fit is a
#: function of its input alone, not of the fits made before it in the same thread (RANSAC draws from it)
ROBUST_FIT_SEED = 0


def seed_robust_fit() -> None:
    """Seed OpenCV's (thread-local) random generator for the next robust fit
    (``cv2.setRNGSeed(ROBUST_FIT_SEED)``)."""
    cv2.setRNGSeed(ROBUST_FIT_SEED)

METHODS = {
    "magsac": cv2.USAC_MAGSAC,
    "usac": cv2.USAC_DEFAULT,
    "accurate": cv2.USAC_ACCURATE,
    "ransac": cv2.RANSAC,
    "lmeds": cv2.LMEDS,
}


@dataclass(frozen=True)
class HomographyFit:
    """``H`` (3, 3) maps reference pixels to current pixels; ``inliers`` is a
    bool mask over the input matches; ``rms_px`` the inliers' RMS transfer error."""

    H: np.ndarray
    inliers: np.ndarray
    rms_px: float

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def _pts(p, name) -> np.ndarray:
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise InvalidInputError(f"{name} must have shape (N, 2), got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidInputError(f"{name} has NaN or infinite entries")
    return a


def _collinear(p: np.ndarray, tol_px: float = 1.0) -> bool:
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return len(s) < 2 or s[1] / np.sqrt(len(p)) < tol_px


def estimate_homography(pts_ref, pts_cur, *, method: str = "magsac", threshold_px: float = 3.0,
                        confidence: float = 0.9999, max_iters: int = 10000, refine: bool = True,
                        min_inliers: int = 8) -> HomographyFit:
    """Robustly fit ``H`` with ``pts_cur ~ H pts_ref``.

    Parameters
    ----------
    pts_ref, pts_cur : (N, 2)
        Matched pixel coordinates.
    method : str
        A key of :data:`METHODS`.

    Raises
    ------
    DegenerateGeometryError
        Fewer than 4 matches, (nearly) collinear points, no model found, or
        fewer than ``min_inliers`` inliers.
    """
    a, b = _pts(pts_ref, "pts_ref"), _pts(pts_cur, "pts_cur")
    if len(a) != len(b):
        raise InvalidInputError(f"pts_ref and pts_cur differ in length: {len(a)} vs {len(b)}")
    if len(a) < 4:
        raise DegenerateGeometryError(f"a homography needs at least 4 matches, got {len(a)}")
    if method not in METHODS:
        raise InvalidInputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if not threshold_px > 0 or not 0 < confidence < 1 or max_iters < 1:
        raise InvalidInputError(f"threshold_px must be > 0, confidence in (0, 1) and max_iters >= 1, got "
                                f"{threshold_px}, {confidence}, {max_iters}")
    if _collinear(a) or _collinear(b):
        raise DegenerateGeometryError("the matched points are (nearly) collinear: no homography is defined")
    seed_robust_fit()
    H, mask = cv2.findHomography(a, b, METHODS[method], threshold_px, maxIters=max_iters, confidence=confidence)
    if H is None or mask is None:
        raise DegenerateGeometryError("no homography found for these matches")
    inl = mask.ravel().astype(bool)
    if inl.sum() < max(4, min_inliers):
        raise DegenerateGeometryError(f"only {int(inl.sum())} inliers (need {max(4, min_inliers)})")
    err = None
    if refine:
        # one least-squares + Levenberg-Marquardt pass on the inliers, then the inliers of the refined H
        H2, _ = cv2.findHomography(a[inl], b[inl], 0)
        if H2 is not None:
            err2 = transfer_error(H2, a, b)
            inl2 = err2 < threshold_px
            if inl2.sum() >= inl.sum() * 0.9:
                H, inl, err = H2, inl2, err2
    if abs(np.linalg.det(H)) < 1e-12 * np.abs(H).max() ** 3:
        raise DegenerateGeometryError("estimated homography is singular")
    H = H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H
    e_in = (err if err is not None else transfer_error(H, a, b))[inl]
    rms = float(np.sqrt(np.mean(e_in ** 2)))
    return HomographyFit(H, inl, rms)


def transfer_error(H, pts_ref, pts_cur) -> np.ndarray:
    """Pixel distances ``|| pts_cur - H(pts_ref) ||``, shape (N,); inf where
    the mapped point goes to infinity."""
    a, b = _pts(pts_ref, "pts_ref"), _pts(pts_cur, "pts_cur")
    h = np.column_stack([a, np.ones(len(a))]) @ np.asarray(H, float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        m = h[:, :2] / h[:, 2:3]
        e = np.linalg.norm(m - b, axis=1)
    e[~np.isfinite(e)] = np.inf
    return e


def normalized_reprojection_error(H, m_ref, m_cur) -> float:
    """The thesis's reprojection error (Appendix B, Sect. 3.1):
    ``e = sum_k || p*_k / ||p*_k|| - H p_k / ||H p_k|| ||`` on homogeneous
    normalised points (N, 3) (or (N, 2), then z = 1). Scale-free in H; the
    sign of H is chosen to make it smallest. DegenerateGeometryError for a
    zero or non-finite H, or one that maps a point to zero."""
    def hom(p):
        p = np.asarray(p, float)
        return np.column_stack([p, np.ones(len(p))]) if p.shape[1] == 2 else p

    p, q = hom(m_ref), hom(m_cur)
    H = np.asarray(H, float)
    if H.shape != (3, 3) or not np.isfinite(H).all() or not np.abs(H).max() > 0:
        raise DegenerateGeometryError("the reprojection error needs a finite, non-zero 3x3 homography")
    Hp = p @ H.T
    norms = np.linalg.norm(Hp, axis=1, keepdims=True)
    if not (norms > 0).all():
        raise DegenerateGeometryError("the homography maps a point to zero: it is singular there")
    Hp /= norms
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return float(min(np.linalg.norm(q - Hp, axis=1).sum(), np.linalg.norm(q + Hp, axis=1).sum()))
