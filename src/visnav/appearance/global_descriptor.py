"""A whole-image descriptor for the first, coarse stage of retrieval.

SIFT descriptors (Lowe 2004) computed on a fixed grid of keypoints over the
image resized to ``size`` ("dense SIFT"), each mapped to RootSIFT (L1
normalise, square root: Arandjelovic & Zisserman 2012, so that the dot
product is the Hellinger kernel), concatenated in grid order and L2
normalised. The grid keeps the layout of the scene, which small indoor
images (a corridor at 160 x 120) need: in tests on a real corridor it found
the right place about twice as often as whole-image correlation of
thumbnails. The dot product of two descriptors is their similarity, in
[0, 1] since every entry is non-negative.

The grid is computed by ``cv2.SIFT.compute`` on given keypoints, so only the
layout is ours.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from visnav.errors import InvalidInputError
from visnav.vision.features import to_grey

__all__ = ["GlobalDescriptorConfig", "global_descriptor", "global_descriptors"]


@dataclass(frozen=True)
class GlobalDescriptorConfig:
    """Grid of ``step``-pixel cells over the image resized to ``size`` (W, H);
    each cell centre described by one SIFT descriptor of keypoint size
    ``step``, on the image smoothed by SIFT's Gaussian of ``sigma`` pixels.
    OpenCV's descriptor window for that size is four histogram cells of
    ``3 * step / 2`` pixels, 6 x ``step`` across (48 of the 80 pixels), so
    neighbouring descriptors overlap and each sees a large part of the
    image.

    The window's area is what the descriptor's time goes to, so the grid
    works on 80 x 60 pixels, a quarter of the 160 x 120 it used before,
    with half of SIFT's usual smoothing (``sigma`` 0.8 instead of
    OpenCV's 1.6) so that it smooths the scene as much as before: it is the
    descriptor of 160 x 120 with step 16 at about a quarter of the time.
    Measured on 60 corridor images (2026-12-16): mean cosine 0.999 (lowest
    0.997) to the 160 x 120 descriptor, against 0.977 with ``sigma`` 1.6;
    4.7 against 17.3 ms with two threads, 10.5 against 39.7 ms with one.

    Memories keep the grid they were built with (it is part of their stored
    configuration); configurations stored without ``sigma`` were built
    with 1.6."""

    size: tuple[int, int] = (80, 60)
    step: int = 8
    sigma: float = 0.8

    def validate(self) -> None:
        w, h = self.size
        if self.step < 4 or w < self.step or h < self.step:
            raise InvalidInputError(f"descriptor grid step {self.step} does not fit the size {w}x{h}")
        if not self.sigma > 0:
            raise InvalidInputError(f"descriptor sigma must be > 0 pixels, got {self.sigma}")

    @property
    def grid(self) -> tuple[int, int]:
        """(columns, rows) of the grid."""
        return self.size[0] // self.step, self.size[1] // self.step

    @property
    def dim(self) -> int:
        c, r = self.grid
        return c * r * 128


_SIFT: dict[float, cv2.SIFT] = {}  # one extractor per smoothing


def global_descriptor(image: np.ndarray, cfg: GlobalDescriptorConfig | None = None) -> np.ndarray:
    """Dense RootSIFT descriptor of one uint8 image.

    Returns
    -------
    float32 array, shape (cfg.dim,)
        Unit L2 norm (all zeros for a flat image).
    """
    cfg = cfg or GlobalDescriptorConfig()
    cfg.validate()
    grey = to_grey(image)
    w, h = cfg.size
    area = grey.shape[1] > w
    small = cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA if area else cv2.INTER_LINEAR)
    sift = _SIFT.get(cfg.sigma)
    if sift is None:
        sift = _SIFT[cfg.sigma] = cv2.SIFT_create(sigma=cfg.sigma)
    cols, rows = cfg.grid
    s = cfg.step
    kps = [cv2.KeyPoint(float(s // 2 + i * s), float(s // 2 + j * s), float(s)) for j in range(rows) for i in range(cols)]
    _, d = sift.compute(small, kps)
    if d is None or len(d) != len(kps):  # pragma: no cover - compute keeps grid points inside the image
        raise InvalidInputError("dense SIFT dropped grid points; the grid does not fit the image")
    d = d.astype(np.float32)
    d = np.sqrt(d / (d.sum(axis=1, keepdims=True) + 1e-12))
    v = d.ravel()
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def global_descriptors(images, cfg: GlobalDescriptorConfig | None = None) -> np.ndarray:
    """Descriptors of several images, shape (N, cfg.dim) float32."""
    cfg = cfg or GlobalDescriptorConfig()
    if len(images) == 0:
        return np.zeros((0, cfg.dim), np.float32)
    return np.stack([global_descriptor(im, cfg) for im in images])
