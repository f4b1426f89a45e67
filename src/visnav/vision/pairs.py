"""Homography between two images: detect, match, robust fit.

The servo loop uses the fast path (ORB on the frame as it is). For wide
viewpoint changes (an evaluation, or relocalization against a view taken
from far away) ``affine=True`` detects on affine-simulated views (ASIFT):
the descriptors of a strongly tilted plane then still match.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from visnav.geometry.estimation import HomographyFit, estimate_homography
from visnav.vision.features import FeatureConfig, Features, detect, match

__all__ = ["PairConfig", "PairResult", "homography_between"]


@dataclass(frozen=True)
class PairConfig:
    """Features plus the robust estimator's settings."""

    features: FeatureConfig = field(default_factory=FeatureConfig)
    method: str = "magsac"
    threshold_px: float = 3.0


@dataclass(frozen=True)
class PairResult:
    fit: HomographyFit
    n_matches: int
    pts_ref: np.ndarray
    pts_cur: np.ndarray


def homography_between(img_ref, img_cur, cfg: PairConfig | None = None, *, feats_ref: Features | None = None) -> PairResult:
    """``H_cur_from_ref`` between two uint8 images (pixels).

    Raises DegenerateGeometryError when too few consistent matches exist.
    """
    cfg = cfg or PairConfig()
    fa = feats_ref if feats_ref is not None else detect(img_ref, cfg.features)
    fb = detect(img_cur, cfg.features)
    pairs = match(fa, fb, cfg.features)
    a = fa.xy[pairs[:, 0]].astype(np.float64)
    b = fb.xy[pairs[:, 1]].astype(np.float64)
    fit = estimate_homography(a, b, method=cfg.method, threshold_px=cfg.threshold_px)
    return PairResult(fit, len(pairs), a, b)
