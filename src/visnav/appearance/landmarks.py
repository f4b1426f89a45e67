"""Landmarks of a view (Sect. 2.3.2 and 4.5): distinctive grey patches.

Each view gives up to ``count`` (thesis: 20) patches of ``size x size``
pixels (thesis: 15 x 15) around Shi-Tomasi corners (Shi & Tomasi 1994, as
``cv2.goodFeaturesToTrack``; its minimum distance is the non-maximum
suppression). A patch is photometrically normalised -- zero mean, unit
Euclidean norm -- so that a brightness offset or gain does not change it,
and vectorised row by row.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from visnav.errors import InvalidInputError
from visnav.vision.features import to_grey

__all__ = ["LandmarkConfig", "Landmarks", "extract_landmarks"]


@dataclass(frozen=True)
class LandmarkConfig:
    """Thesis defaults: 20 landmarks of 15 x 15 pixels per view."""

    count: int = 20
    size: int = 15
    quality: float = 0.01
    min_distance_px: float = 12.0

    def validate(self) -> None:
        if self.count < 1:
            raise InvalidInputError(f"landmark count must be >= 1, got {self.count}")
        if self.size < 3 or self.size % 2 == 0:
            raise InvalidInputError(f"patch size must be odd and >= 3, got {self.size}")


@dataclass(frozen=True)
class Landmarks:
    """``vectors`` (N, size*size) float64, normalised; ``xy`` (N, 2) patch centres (u, v)."""

    vectors: np.ndarray
    xy: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


def extract_landmarks(image: np.ndarray, cfg: LandmarkConfig | None = None) -> Landmarks:
    """Up to ``cfg.count`` normalised patches of a uint8 grey or RGB image.

    Corners whose patch would cross the border are skipped; flat patches
    (zero variance) are dropped. Fewer than ``count`` come back from an image
    with little texture (possibly none).
    """
    cfg = cfg or LandmarkConfig()
    cfg.validate()
    grey = to_grey(image)
    h, w = grey.shape
    r = cfg.size // 2
    if h < cfg.size or w < cfg.size:
        raise InvalidInputError(f"image {w}x{h} is smaller than one {cfg.size}x{cfg.size} patch")
    mask = np.zeros_like(grey)
    mask[r : h - r, r : w - r] = 255
    pts = cv2.goodFeaturesToTrack(grey, maxCorners=cfg.count * 2, qualityLevel=cfg.quality,
                                  minDistance=cfg.min_distance_px, mask=mask, blockSize=5)
    vecs, xy = [], []
    if pts is not None:
        g = grey.astype(np.float64)
        for u, v in pts.reshape(-1, 2):
            c, rr = int(round(u)), int(round(v))
            if not (r <= c < w - r and r <= rr < h - r):
                continue
            patch = g[rr - r : rr + r + 1, c - r : c + r + 1].ravel()
            patch = patch - patch.mean()
            norm = np.linalg.norm(patch)
            if norm < 1e-9:
                continue
            vecs.append(patch / norm)
            xy.append((float(c), float(rr)))
            if len(xy) == cfg.count:
                break
    d = cfg.size * cfg.size
    return Landmarks(np.array(vecs, dtype=np.float64).reshape(-1, d), np.array(xy, dtype=np.float64).reshape(-1, 2))
