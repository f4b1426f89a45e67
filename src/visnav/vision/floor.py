"""Free floor in a camera image, two ways (Sect. 3.3.1).

:class:`TemplateFloor` -- the thesis's plane segmentation: the sum of
squared differences between a 15 x 15 floor template and every image
window (eq. 3.1), graph-based segmentation of that "correlated image"
(Felzenszwalb & Huttenlocher 2004, ``skimage.segmentation.felzenszwalb``),
and a threshold on each segment's mean. Two changes make it usable on
textured floors and under other lighting: the SSD is taken on a smoothed
CIE-Lab image divided by its median lightness (a global gain of the
light leaves it nearly unchanged), and the template is refreshed from floor the
robot has just classified with confidence (``refresh``).

:class:`GeometricContext` -- after Hoiem, Efros & Hebert's photo pop-up:
SLIC superpixels (``skimage.segmentation.slic``), per-superpixel colour,
texture, position and perspective features, and a scikit-learn random
forest for ground / vertical / ceiling, trained on labelled views of other
worlds (:func:`train_geometric_context`).

Both return a boolean floor mask ``(H, W)``; :func:`floor_boundary` turns a
mask into the free-space boundary per image column, the horizon of
Sect. 3.3.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage
from skimage.segmentation import felzenszwalb, slic

from visnav.errors import InvalidInputError

__all__ = ["TemplateConfig", "TemplateFloor", "GeometricContextConfig", "GeometricContext", "superpixel_features",
           "train_geometric_context", "floor_boundary", "connected_to_bottom", "floor_iou", "GC_CLASSES"]

GC_CLASSES = ("ground", "vertical", "ceiling")


def _check_rgb(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise InvalidInputError(f"expected a uint8 (H, W, 3) RGB image, got {img.dtype} {img.shape}")
    return img


def connected_to_bottom(mask: np.ndarray) -> np.ndarray:
    """The parts of ``mask`` connected (4-neighbours) to the bottom image row:
    the free floor the robot could drive onto."""
    lab, n = ndimage.label(mask)
    if n == 0:
        return np.zeros_like(mask, bool)
    keep = np.unique(lab[-1][lab[-1] > 0])
    return np.isin(lab, keep)


def floor_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    u = np.logical_or(pred, truth).sum()
    return float(np.logical_and(pred, truth).sum() / u) if u else 1.0


# ---------------------------------------------------------------- template (plane segmentation)
@dataclass(frozen=True)
class TemplateConfig:
    """Thesis defaults: a 15 x 15 template; segmentation and threshold settings.

    ``threshold`` multiplies the template's own spread (the mean SSD of the
    floor strip it was taken from) to give the per-segment threshold.
    """

    size: int = 15
    blur_sigma: float = 2.0
    lightness_weight: float = 0.5
    fz_scale: float = 200.0
    fz_sigma: float = 0.8
    fz_min_size: int = 60
    threshold: float = 3.0
    min_threshold: float = 20.0
    refresh_rate: float = 0.3


def _lab_normalised(img: np.ndarray, cfg: TemplateConfig) -> np.ndarray:
    lab = cv2.cvtColor(img, cv2.COLOR_RGB2LAB).astype(np.float32)
    lab = cv2.GaussianBlur(lab, (0, 0), cfg.blur_sigma)
    # 8-bit Lab: L* = 255/100 L, a*, b* offset by 128. A gain g on the sRGB values scales (L* + 16), a*
    # and b* alike (by about g^(2.2/3), the cube root of the linear gain), so dividing all three by the
    # image's median (L* + 16) removes a global change of light.
    L = lab[..., 0] * (100.0 / 255.0) + 16.0
    scale = 100.0 / max(float(np.median(L)), 1.0)
    lab[..., 0] = cfg.lightness_weight * L * scale
    lab[..., 1:] = (lab[..., 1:] - 128.0) * scale
    return lab


class TemplateFloor:
    """Plane segmentation with a floor template (eq. 3.1).

    Call :meth:`set_template` with an image whose bottom centre is floor (the
    thesis's offline step: the floor right in front of the robot at start),
    then :meth:`segment`.
    """

    def __init__(self, config: TemplateConfig | None = None):
        self.config = config or TemplateConfig()
        self.template: np.ndarray | None = None
        self.spread: float | None = None

    def set_template(self, image: np.ndarray) -> None:
        """Take the template from the bottom centre of ``image``."""
        img = _check_rgb(image)
        cfg = self.config
        lab = _lab_normalised(img, cfg)
        h, w = lab.shape[:2]
        s = cfg.size
        if h < 3 * s or w < 3 * s:
            raise InvalidInputError(f"image {w}x{h} too small for a {s}x{s} template")
        y0, x0 = h - s - 4, w // 2 - s // 2
        self.template = lab[y0 : y0 + s, x0 : x0 + s].copy()
        strip = lab[h - 3 * s : h - 2, w // 4 : 3 * w // 4]
        d = cv2.matchTemplate(strip, self.template, cv2.TM_SQDIFF) / (s * s)
        self.spread = float(np.mean(d))

    def correlate(self, image: np.ndarray) -> np.ndarray:
        """The correlated image of eq. 3.1: mean squared difference between
        the template and the window centred at each pixel, (H, W) float32
        (edges padded by replication)."""
        if self.template is None:
            raise InvalidInputError("no floor template; call set_template first")
        lab = _lab_normalised(_check_rgb(image), self.config)
        s = self.config.size
        r = s // 2
        pad = cv2.copyMakeBorder(lab, r, r, r, r, cv2.BORDER_REPLICATE)
        return cv2.matchTemplate(pad, self.template, cv2.TM_SQDIFF) / (s * s)

    def segment(self, image: np.ndarray, *, refresh: bool = True, return_steps: bool = False):
        """Boolean floor mask (H, W), connected to the bottom row.

        With ``return_steps`` also the correlated image scaled to uint8 and
        the segment labels (for figures like Fig. 3.5).
        """
        cfg = self.config
        corr = self.correlate(image)
        thr = max(cfg.min_threshold, cfg.threshold * (self.spread or 0.0))
        scaled = np.clip(corr / (2.0 * thr) * 255.0, 0, 255).astype(np.uint8)
        seg = felzenszwalb(scaled, scale=cfg.fz_scale, sigma=cfg.fz_sigma, min_size=cfg.fz_min_size)
        means = ndimage.mean(corr, labels=seg, index=np.arange(seg.max() + 1))
        mask = connected_to_bottom(np.asarray(means)[seg] < thr)
        if refresh and mask[-2 * cfg.size :, :].mean() > 0.8:
            self._refresh(image, mask)
        if return_steps:
            return mask, scaled, seg
        return mask

    def _refresh(self, image: np.ndarray, mask: np.ndarray) -> None:
        """Blend the template towards the confident floor in front of the robot."""
        cfg = self.config
        lab = _lab_normalised(_check_rgb(image), cfg)
        h, w = mask.shape
        s = cfg.size
        y0, x0 = h - s - 4, w // 2 - s // 2
        if mask[y0 : y0 + s, x0 : x0 + s].all():
            new = lab[y0 : y0 + s, x0 : x0 + s]
            self.template = (1 - cfg.refresh_rate) * self.template + cfg.refresh_rate * new


# ---------------------------------------------------------------- geometric context
@dataclass(frozen=True)
class GeometricContextConfig:
    n_segments: int = 160
    compactness: float = 10.0
    n_trees: int = 80
    max_depth: int = 14


def superpixel_features(image: np.ndarray, segments: np.ndarray, horizon_row: float) -> np.ndarray:
    """Features of each superpixel, (n_segments, 24) float32.

    Colour: mean and std of RGB, mean HSV (RGB and V divided by the image
    mean); texture: mean gradient magnitude
    and a 4-bin gradient-orientation histogram, Laplacian energy; position:
    centroid (x, y), top and bottom row (10th/90th percentile), all divided
    by the image size; perspective: the centroid and bottom rows relative to
    the horizon row (known from the camera tilt), the area, and the
    brightness relative to the image's mean.
    """
    img = _check_rgb(image)
    h, w = segments.shape
    n = int(segments.max()) + 1
    idx = np.arange(n)
    # colours and gradients divided by the image's mean: a global change of
    # light (a dim room) leaves the features as they were
    f = img.astype(np.float32)
    f = 0.5 * f / (f.reshape(-1, 3).mean(axis=0) + 1.0)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32) / np.array([180, 255, 255], np.float32)
    hsv[..., 2] = 0.5 * hsv[..., 2] / (float(hsv[..., 2].mean()) + 1e-3)
    grey = f.mean(axis=2)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    ang = (np.arctan2(gy, gx) % np.pi) / np.pi  # orientation in [0, 1)
    lap = np.abs(cv2.Laplacian(grey, cv2.CV_32F))
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float32)

    def mean(a):
        return np.asarray(ndimage.mean(a, labels=segments, index=idx), np.float32)

    feats = [mean(f[..., c]) for c in range(3)]
    feats += [np.sqrt(np.maximum(mean(f[..., c] ** 2) - mean(f[..., c]) ** 2, 0)) for c in range(3)]
    feats += [mean(hsv[..., c]) for c in range(3)]
    feats += [mean(mag), mean(lap)]
    for b in range(4):
        sel = ((ang >= b / 4) & (ang < (b + 1) / 4)).astype(np.float32) * mag
        feats.append(mean(sel))
    cy, cx = mean(rows), mean(cols)
    lo = np.asarray(ndimage.labeled_comprehension(rows, segments, idx, lambda v: np.percentile(v, 10), np.float32, 0))
    hi = np.asarray(ndimage.labeled_comprehension(rows, segments, idx, lambda v: np.percentile(v, 90), np.float32, 0))
    area = np.bincount(segments.ravel(), minlength=n).astype(np.float32) / (h * w)
    feats += [cx / w, cy / h, lo / h, hi / h, (cy - horizon_row) / h, (hi - horizon_row) / h,
              (lo - horizon_row) / h, area, mean(grey) - float(grey.mean())]
    return np.column_stack(feats).astype(np.float32)


class GeometricContext:
    """Ground / vertical / ceiling per superpixel with a fitted classifier."""

    def __init__(self, classifier, config: GeometricContextConfig, horizon_row: float):
        self.classifier = classifier
        self.config = config
        self.horizon_row = horizon_row

    def superpixels(self, image: np.ndarray) -> np.ndarray:
        return slic(_check_rgb(image), n_segments=self.config.n_segments, compactness=self.config.compactness,
                    start_label=0)

    def classify(self, image: np.ndarray) -> np.ndarray:
        """Class index per pixel (H, W), into :data:`GC_CLASSES`."""
        seg = self.superpixels(image)
        X = superpixel_features(image, seg, self.horizon_row)
        return self.classifier.predict(X)[seg]

    def segment(self, image: np.ndarray) -> np.ndarray:
        """Boolean floor mask (H, W), connected to the bottom row."""
        return connected_to_bottom(self.classify(image) == 0)


def train_geometric_context(images, labels, horizon_row: float, config: GeometricContextConfig | None = None,
                            seed: int = 0) -> GeometricContext:
    """Fit the classifier on labelled views.

    ``labels``: per view an (H, W) array of 0 ground, 1 vertical, 2 ceiling
    (anything else is ignored); each superpixel takes its majority label.
    """
    from sklearn.ensemble import RandomForestClassifier  # noqa: PLC0415

    config = config or GeometricContextConfig()
    if len(images) == 0 or len(images) != len(labels):
        raise InvalidInputError("training needs as many label maps as images, at least one")
    gc = GeometricContext(None, config, horizon_row)
    Xs, ys = [], []
    for img, lab in zip(images, labels):
        seg = gc.superpixels(img)
        X = superpixel_features(img, seg, horizon_row)
        n = len(X)
        votes = np.zeros((n, 3))
        for c in range(3):
            votes[:, c] = np.bincount(seg.ravel(), weights=(lab == c).ravel().astype(float), minlength=n)
        ok = votes.sum(1) > 0
        Xs.append(X[ok])
        ys.append(votes[ok].argmax(1))
    clf = RandomForestClassifier(n_estimators=config.n_trees, max_depth=config.max_depth, n_jobs=2,
                                 random_state=seed, class_weight="balanced")
    clf.fit(np.vstack(Xs), np.concatenate(ys))
    gc.classifier = clf
    return gc


# ---------------------------------------------------------------- horizon boundary
def floor_boundary(mask: np.ndarray, step: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The free-space boundary: for every ``step``-th column, the row of the
    highest floor pixel reached from the bottom row without leaving the floor.

    Returns
    -------
    cols : (M,) int, the columns
    rows : (M,) int, boundary row per column (-1 where the bottom pixel of
        that column is not floor)
    """
    m = np.asarray(mask, bool)
    h, w = m.shape
    cols = np.arange(step // 2, w, step)
    rows = np.full(len(cols), -1, int)
    for k, c in enumerate(cols):
        col = m[:, c]
        if not col[-1]:
            continue
        above = np.flatnonzero(~col[::-1])
        run = above[0] if len(above) else h  # floor pixels counted from the bottom
        rows[k] = h - run
    return cols, rows
