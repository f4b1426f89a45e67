"""A reliable homography from several scene planes (thesis App. B, Sect. 3).

All homographies between two fixed views, ``H_i = R + t n_i^T / d_i``, lie in
a linear subspace of dimension at most 4 of R^9 (Shashua & Avidan 1996;
Zelnik-Manor & Irani 2002): stacking them as 9-vectors gives a matrix of
rank <= 4. A weighted sum with weights that add up to one,

.. math:: H_{res} = \\sum_i \\lambda_i H_i = R + t \\Big(\\sum_i \\lambda_i \\frac{n_i}{d_i}\\Big)^T,

is again the homography of a (virtual) plane and decomposes into the same
``R`` and a translation scaled by that plane. The weights favour good planes
and let a degenerating one fade out before it is lost, so the control does
not jump when a plane is dropped (App. B Fig. 3 against Fig. 4). Each
criterion gives a weight through a one-sided Normal function: 1 on the good
side of its threshold and a Gaussian of the distance past it (READING-NOTES):

* reprojection error (the normalised-vector form of App. B) -- small is good;
* ``det H`` -- the plane's distance ratio ``d/d*``; near 0 the camera is
  reaching the plane;
* the rate of change of the region's image area -- a fast shrink announces
  an occlusion or the region leaving the image;
* visibility -- the region's points keep a margin to the image border.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.estimation import normalized_reprojection_error
from visnav.geometry.homography import normalize_homography

__all__ = ["one_sided_normal", "WeightConfig", "PlaneObservation", "rank4_project",
           "plane_weights", "robust_homography"]


def one_sided_normal(value: float, threshold: float, sigma: float, *, good_above: bool) -> float:
    """1 on the good side of ``threshold``; ``exp(-(distance past it)^2 / (2 sigma^2))`` beyond."""
    past = (threshold - value) if good_above else (value - threshold)
    if past <= 0:
        return 1.0
    return math.exp(-0.5 * (past / sigma) ** 2)


@dataclass(frozen=True)
class WeightConfig:
    """Thresholds and widths of the one-sided Normal weights (App. B Sect. 3.1)."""

    error_threshold: float = 2e-3  # mean normalised-vector reprojection error
    error_sigma: float = 2e-3
    det_threshold: float = 0.5  # det H = d / d*
    det_sigma: float = 0.15
    area_rate_threshold: float = -0.3  # relative area change per second
    area_rate_sigma: float = 0.2
    margin_threshold_px: float = 40.0
    margin_sigma_px: float = 15.0


@dataclass(frozen=True)
class PlaneObservation:
    """One planar region between the goal and the current view.

    ``H`` (3, 3) Euclidean ``H_cur_from_goal``; ``m_goal``/``m_cur`` (N, 3)
    normalised points; ``area_rate`` the relative change of the region's
    image area per second; ``margin_px`` the smallest distance of its points
    to the image border (negative when some are outside).
    """

    H: np.ndarray
    m_goal: np.ndarray
    m_cur: np.ndarray
    area_rate: float
    margin_px: float


def rank4_project(Hs: list[np.ndarray]) -> list[np.ndarray]:
    """Project homographies of one view pair onto their best rank-4 subspace.

    Returns the projected matrices (the same list when there are at most 4).
    """
    if len(Hs) <= 4:
        return [np.asarray(H, float) for H in Hs]
    A = np.column_stack([np.asarray(H, float).ravel() for H in Hs])
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    A4 = U[:, :4] @ np.diag(s[:4]) @ Vt[:4]
    return [A4[:, k].reshape(3, 3) for k in range(A.shape[1])]


def plane_weights(planes: list[PlaneObservation], cfg: WeightConfig = WeightConfig()) -> np.ndarray:
    """Normalised weights ``lambda_i`` (sum 1), shape (k,).

    Per plane: the mean of the error, determinant and area-rate weights
    (App. B: "normalized and summed together"), times the visibility weight.
    """
    if not planes:
        raise InvalidInputError("no planes to weigh")
    w = []
    for p in planes:
        e = normalized_reprojection_error(p.H, p.m_goal, p.m_cur) / max(len(p.m_goal), 1)
        we = one_sided_normal(e, cfg.error_threshold, cfg.error_sigma, good_above=False)
        wd = one_sided_normal(float(np.linalg.det(p.H)), cfg.det_threshold, cfg.det_sigma, good_above=True)
        wa = one_sided_normal(p.area_rate, cfg.area_rate_threshold, cfg.area_rate_sigma, good_above=True)
        wv = one_sided_normal(p.margin_px, cfg.margin_threshold_px, cfg.margin_sigma_px, good_above=True)
        w.append(wv * (we + wd + wa) / 3.0)
    w = np.array(w)
    if w.sum() <= 1e-12:
        raise DegenerateGeometryError("every plane is degenerate: no reliable homography")
    return w / w.sum()


def robust_homography(planes: list[PlaneObservation], cfg: WeightConfig = WeightConfig()) -> tuple[np.ndarray, np.ndarray]:
    """``H_res = sum_i lambda_i H_i`` over the rank-4-projected, Euclidean-scaled
    homographies (App. B eq. 3); returns ``(H_res, lambda)``."""
    Hs = rank4_project([normalize_homography(p.H, positive_det=True) for p in planes])
    lam = plane_weights([PlaneObservation(H, p.m_goal, p.m_cur, p.area_rate, p.margin_px) for H, p in zip(Hs, planes)], cfg)
    H = sum(l * h for l, h in zip(lam, Hs))
    return H, lam
