"""Local features and their matching (OpenCV).

ORB is the default (fast enough for the servo loop: about 3 ms per 320x240
frame); SIFT and AKAZE are selectable. Matching is a brute-force k-NN with
Lowe's ratio test (Lowe 2004), optionally a mutual (cross) check. For wide viewpoint
changes, :func:`detect` with ``affine=True`` runs the detector on affine
simulated views (ASIFT, Morel & Yu 2009, as ``cv2.AffineFeature``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from visnav.errors import InvalidInputError

__all__ = ["FeatureConfig", "Features", "DETECTORS", "MIN_IMAGE_SIDE", "to_grey", "detect", "match", "orb_detector"]

#: the least image side (px) features are detected on (ORB's pyramid and patch need room)
MIN_IMAGE_SIDE = 16

DETECTORS = ("orb", "sift", "akaze")
#: Above this many float descriptors matching uses FLANN instead of brute force.
FLANN_ABOVE = 3000


@dataclass(frozen=True)
class FeatureConfig:
    """Detector and matcher settings.

    ``ratio`` is Lowe's ratio test threshold (0 disables it); ``cross_check``
    keeps only mutual nearest neighbours; ``affine`` simulates affine views
    (ASIFT) before detection, for wide baselines (slow: about 15x).
    ``levels`` and ``fast_threshold`` are ORB's (pyramid levels at scale
    1.2, and the FAST corner threshold in grey levels): five levels cover a
    scale change of 2x between the views, eight 3.6x.
    """

    detector: str = "orb"
    max_features: int = 500
    ratio: float = 0.8
    cross_check: bool = False
    affine: bool = False
    levels: int = 8
    fast_threshold: int = 10

    def validate(self) -> None:
        if self.detector not in DETECTORS:
            raise InvalidInputError(f"unknown detector {self.detector!r}; choose one of {', '.join(DETECTORS)}")
        if not (0.0 <= self.ratio < 1.0):
            raise InvalidInputError(f"ratio must be in [0, 1), got {self.ratio}")
        if self.max_features < 8:
            raise InvalidInputError(f"max_features must be >= 8, got {self.max_features}")
        if not (1 <= self.levels <= 16):
            raise InvalidInputError(f"levels must be in [1, 16], got {self.levels}")
        if not (1 <= self.fast_threshold <= 255):
            raise InvalidInputError(f"fast_threshold must be in [1, 255], got {self.fast_threshold}")


@dataclass(frozen=True)
class Features:
    """Keypoints ``xy`` (N, 2) in pixels (u, v) and descriptors (N, D)."""

    xy: np.ndarray
    descriptors: np.ndarray
    norm: int

    def __len__(self) -> int:
        return len(self.xy)


def to_grey(image: np.ndarray) -> np.ndarray:
    """uint8 grey image from ``(H, W)`` grey or ``(H, W, 3)`` RGB uint8."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise InvalidInputError(f"expected a uint8 image, got dtype {img.dtype}")
    if img.ndim == 2:
        return img
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    raise InvalidInputError(f"expected an (H, W) or (H, W, 3) image, got shape {img.shape}")


def _detector(cfg: FeatureConfig):
    if cfg.detector == "orb":
        return (cv2.ORB_create(nfeatures=cfg.max_features, nlevels=cfg.levels, fastThreshold=cfg.fast_threshold),
                cv2.NORM_HAMMING)
    if cfg.detector == "sift":
        return cv2.SIFT_create(nfeatures=cfg.max_features), cv2.NORM_L2
    # OpenCV 5 moved AKAZE to the contrib module xfeatures2d; 4.x has it at the top level
    create = getattr(cv2, "AKAZE_create", None) or cv2.xfeatures2d.AKAZE_create
    return create(threshold=5e-4), cv2.NORM_HAMMING


def detect(image: np.ndarray, cfg: FeatureConfig | None = None) -> Features:
    """Detect keypoints and compute descriptors on a uint8 image of at least
    :data:`MIN_IMAGE_SIDE` pixels a side (InvalidInputError for a smaller one)."""
    cfg = cfg or FeatureConfig()
    cfg.validate()
    grey = to_grey(image)
    if min(grey.shape[:2]) < MIN_IMAGE_SIDE:
        raise InvalidInputError(f"an image of {grey.shape[1]}x{grey.shape[0]} px is too small to detect features in "
                                f"(need {MIN_IMAGE_SIDE} px a side)")
    det, norm = _detector(cfg)
    if cfg.affine:
        det = cv2.AffineFeature_create(det)
    kps, desc = det.detectAndCompute(grey, None)
    if desc is None or len(kps) == 0:
        dim = 32 if norm == cv2.NORM_HAMMING else 128
        return Features(np.zeros((0, 2), np.float32), np.zeros((0, dim), np.uint8 if dim == 32 else np.float32), norm)
    xy = cv2.KeyPoint_convert(kps).astype(np.float32, copy=False)
    return Features(xy, desc, norm)


def _dist_type(norm: int) -> int:
    return cv2.CV_32S if norm in (cv2.NORM_HAMMING, cv2.NORM_HAMMING2) else cv2.CV_32F


def orb_detector(cfg: FeatureConfig):
    """The ``cv2.ORB`` object :func:`detect` uses for ``cfg`` (for references
    that time OpenCV alone on the same settings)."""
    return _detector(cfg)[0]


def _hamming_two_nearest(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact two nearest neighbours in ``b`` (M, bytes) of each row of ``a``
    (N, bytes), binary descriptors by Hamming distance: distances (N, 2)
    int32 (bits) and indices (N, 2).

    FAISS's brute-force binary index on one thread (its OpenMP threads only
    compete with the test or mission workers on a small machine): 7-9 ms for
    1000 by 1000 ORB descriptors against 18-30 ms for ``cv2.batchDistance``
    (2026-12-16). Ties may be ordered differently, which no ratio test below
    1 can see: a tie of the first two neighbours fails it either way.
    """
    import faiss  # noqa: PLC0415 - heavy import

    index = faiss.IndexBinaryFlat(8 * b.shape[1])
    index.add(np.ascontiguousarray(b))
    threads = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(1)
    try:
        dist, idx = index.search(np.ascontiguousarray(a), 2)
    finally:
        faiss.omp_set_num_threads(threads)
    return dist, idx


def match(a: Features, b: Features, cfg: FeatureConfig | None = None) -> np.ndarray:
    """Putative matches between two feature sets.

    Binary descriptors with a ratio test find their two nearest neighbours
    with FAISS (:func:`_hamming_two_nearest`), others with OpenCV's
    brute force (``cv2.batchDistance``) or, for large float sets, FLANN.

    Returns
    -------
    int array, shape (M, 2)
        Index pairs ``(i in a, j in b)``.
    """
    cfg = cfg or FeatureConfig()
    if len(a) < 2 or len(b) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if a.norm == cv2.NORM_L2 and min(len(a), len(b)) > FLANN_ABOVE:
        # large float sets (affine-simulated views): approximate k-NN with KD-trees
        flann = cv2.FlannBasedMatcher(dict(algorithm=1, trees=4), dict(checks=64))
        knn = flann.knnMatch(a.descriptors, b.descriptors, k=2)
        dist = np.array([[m[0].distance, m[1].distance] if len(m) == 2 else [0.0, 0.0] for m in knn], np.float32)
        idx = np.array([[m[0].trainIdx, m[1].trainIdx] if len(m) == 2 else [-1, -1] for m in knn], np.int64)
    elif a.norm == cv2.NORM_HAMMING and 0.0 < cfg.ratio < 1.0 and not cfg.cross_check:
        dist, idx = _hamming_two_nearest(a.descriptors, b.descriptors)
    else:
        # exact k-NN, vectorised (no per-match Python objects: this is the servo loop's hot path)
        dist, idx = cv2.batchDistance(a.descriptors, b.descriptors, _dist_type(a.norm), normType=a.norm, K=2)
    i = np.arange(len(a))
    keep = idx[:, 0] >= 0
    if cfg.ratio > 0:
        keep &= dist[:, 0] < cfg.ratio * dist[:, 1]
    out = np.column_stack([i[keep], idx[keep, 0]]).astype(np.int64)
    if cfg.cross_check and len(out):
        _, back = cv2.batchDistance(b.descriptors, a.descriptors, _dist_type(a.norm), normType=a.norm, K=1)
        out = out[back[out[:, 1], 0] == out[:, 0]]
    return out
