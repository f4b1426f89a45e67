"""Metric planar pose between two views from the floor, by inverse perspective mapping.

The thesis servos on the homography of a plane (Sect. 4.4) and has to live
with its unknown distance ``d`` and the two-fold ambiguity of its normal
(App. B). A ground robot has one plane whose normal and distance it always
knows: the floor, ``h`` below the camera, seen at the known tilt ``A``
(Sect. 3.3.2). Its image-to-floor homography is fixed, so each image can be
warped into a metric top view of the floor (*inverse perspective mapping*,
Mallot, Buelthoff, Little & Bohrer, "Inverse perspective mapping simplifies
optical flow computation and obstacle detection", Biological Cybernetics
64, 1991). In that top view the floor texture keeps its size and shape
whatever the robot's position, so features match across the 0.5-1 m a
perspective view's foreshortening defeats, and two top views differ by a
rigid 2-D motion only: the planar relative pose ``(x, y, theta)`` of the
two cameras, in metres, with no scale to guess and no decomposition to
choose. That motion is the floor homography ``H = K (R + t n^T / h) K^-1``
restricted to motion on the plane.

Top view: rows run from ``far_m`` (row 0) down to the nearest floor the
camera sees, columns from ``+half_width_m`` (left, column 0) to
``-half_width_m``, at ``resolution_m`` per pixel. Points are in the camera's
*ground frame* (:mod:`visnav.geometry.ground`: X forward, Y left, m).

Things that are not floor (walls, furniture) are smeared in the top view;
their features do not follow one rigid motion and RANSAC drops them. The
fit is refused unless its free scale stays within ``scale_tolerance`` of 1
(a rigid floor motion has scale 1: a check that the matches are floor).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.estimation import seed_robust_fit
from visnav.geometry.ground import floor_points, horizon_row
from visnav.vision.features import FeatureConfig, Features, detect, match

__all__ = ["BirdsEyeConfig", "FloorRegistration", "BirdsEye", "FloorMatcher", "rigid_2d"]


@dataclass(frozen=True)
class BirdsEyeConfig:
    """Top-view window, features and the acceptance of a registration.

    ``far_m``: farthest floor kept (m ahead of the camera's foot);
    ``half_width_m``: lateral half-width (m); ``resolution_m``: metres per
    top-view pixel; ``border_px``: keypoints closer than this to the edge of
    the warped area are dropped (their descriptors would see the edge, which
    sits at the same place in every top view and would pull the fit toward
    no motion). ``features`` is tried first, ``fallback`` when it fails.
    ``ransac_m``: inlier distance on the floor; ``min_inliers``;
    ``scale_tolerance``: largest accepted ``|s - 1|`` of the free-scale fit
    (a moving robot pitches by a few tenths of a degree, which stretches
    its top view by up to about 4 % against one taken at rest);
    ``min_ncc``: least normalised cross-correlation of the two top views
    over their overlap once aligned by the fit. Floors repeat (tiles,
    carpets, texture mosaics), and a patch of one can match a patch
    elsewhere with many consistent features; the whole overlap does not.
    On sim views, true fits had a median NCC of 0.76, false ones 0.15
    (95 % below 0.49).
    """

    far_m: float = 3.6
    half_width_m: float = 1.6
    resolution_m: float = 0.01
    border_px: int = 16
    features: FeatureConfig = FeatureConfig(detector="orb", max_features=2000)
    fallback: FeatureConfig | None = FeatureConfig(detector="sift", max_features=2000)
    ransac_m: float = 0.03
    min_inliers: int = 15
    scale_tolerance: float = 0.06
    min_ncc: float = 0.3

    def validate(self) -> None:
        if not (self.resolution_m > 0 and self.far_m > 0 and self.half_width_m > 0):
            raise InvalidInputError("bird's-eye window and resolution must be positive")
        if self.min_inliers < 3:
            raise InvalidInputError(f"min_inliers must be >= 3, got {self.min_inliers}")


@dataclass(frozen=True)
class FloorRegistration:
    """Result of :meth:`BirdsEye.register`.

    ``pose`` (3,): ``(x m, y m, theta rad)`` of the *reference* view's ground
    frame in the *query* camera's ground frame, or None when refused;
    ``inliers``: RANSAC inliers; ``matches``: putative matches; ``scale``:
    the free-scale fit's scale (1 for a floor motion); ``residual_m``: RMS of
    the inliers after the rigid refit; ``detector``: which features did it;
    ``ncc``: the top views' correlation once aligned (NaN when not checked).
    """

    pose: np.ndarray | None
    inliers: int
    matches: int
    scale: float
    residual_m: float
    detector: str
    ncc: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.pose is not None


def rigid_2d(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation with ``dst ~ R src + t``
    (the 2-D case of Umeyama, IEEE TPAMI 13(4), 1991, without scale).

    src, dst: (N, 2), N >= 2. Returns R (2, 2) with det +1 and t (2,).
    DegenerateGeometryError for fewer than 2 pairs.
    """
    if len(src) < 2 or len(src) != len(dst):
        raise DegenerateGeometryError(f"a rigid 2-D motion needs 2 or more point pairs, got {len(src)} and {len(dst)}")
    ms, md = src.mean(0), dst.mean(0)
    C = (dst - md).T @ (src - ms)
    U, _, Vt = np.linalg.svd(C)
    D = np.diag([1.0, float(np.sign(np.linalg.det(U @ Vt)) or 1.0)])
    R = U @ D @ Vt
    return R, md - R @ ms


class BirdsEye:
    """Top views of the floor for one calibrated camera at a known height and tilt.

    ``K`` (3, 3) intrinsics of ``width`` x ``height`` images, ``height_m``
    the optical centre above the floor, ``tilt_rad`` the downward tilt.
    """

    def __init__(self, K: np.ndarray, width: int, height: int, height_m: float, tilt_rad: float,
                 config: BirdsEyeConfig | None = None):
        self.config = cfg = config or BirdsEyeConfig()
        cfg.validate()
        self.K = np.asarray(K, float)
        self.size = (int(width), int(height))
        self.height_m, self.tilt_rad = float(height_m), float(tilt_rad)
        v_horizon = horizon_row(self.K, self.tilt_rad)
        # the image-to-top-view homography from four floor pixels (exact: the floor is a plane)
        v_top = max(v_horizon + 0.05 * height, 0.0)
        px = np.array([[0, height - 1], [width - 1, height - 1], [0, v_top], [width - 1, v_top]], float)
        g, ok = floor_points(px, self.K, self.height_m, self.tilt_rad)
        if not ok.all():
            raise InvalidInputError("the camera sees no floor at this tilt")
        self.near_m = float(g[:, 0].min())
        self.shape = (int(math.ceil((cfg.far_m - self.near_m) / cfg.resolution_m)),
                      int(math.ceil(2 * cfg.half_width_m / cfg.resolution_m)))
        self.H = cv2.getPerspectiveTransform(px.astype(np.float32), self._to_px(g).astype(np.float32))
        valid = cv2.warpPerspective(np.full((height, width), 255, np.uint8), self.H, self.shape[::-1],
                                    flags=cv2.INTER_NEAREST)
        k = 2 * cfg.border_px + 1
        self._keep = cv2.erode(valid, np.ones((k, k), np.uint8)) > 0

    def _to_px(self, ground: np.ndarray) -> np.ndarray:
        r = self.config.resolution_m
        return np.column_stack([(self.config.half_width_m - ground[:, 1]) / r, (self.config.far_m - ground[:, 0]) / r])

    def to_ground(self, top_px: np.ndarray) -> np.ndarray:
        """Top-view pixels (N, 2) ``(col, row)`` -> ground-frame points (N, 2) in metres."""
        r = self.config.resolution_m
        p = np.asarray(top_px, float).reshape(-1, 2)
        return np.column_stack([self.config.far_m - p[:, 1] * r, self.config.half_width_m - p[:, 0] * r])

    def warp(self, image: np.ndarray) -> np.ndarray:
        """The top view (rows, cols) uint8 grey of an RGB or grey image of the camera's size."""
        img = np.asarray(image)
        if img.shape[:2] != (self.size[1], self.size[0]):
            raise InvalidInputError(f"expected a {self.size[0]}x{self.size[1]} image, got {img.shape[1]}x{img.shape[0]}")
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
        return cv2.warpPerspective(grey, self.H, self.shape[::-1], flags=cv2.INTER_LINEAR)

    def features(self, image: np.ndarray, fallback: bool = False, *, top: np.ndarray | None = None) -> Features:
        """Features of the top view, positions in ground-frame metres
        (``Features.xy`` (N, 2)); ``top`` is the image's :meth:`warp` when
        already computed."""
        cfg = self.config.fallback if fallback else self.config.features
        if cfg is None:
            raise InvalidInputError("this bird's-eye configuration has no fallback detector")
        f = detect(self.warp(image) if top is None else top, cfg)
        if len(f) == 0:
            return f
        c = np.clip(np.round(f.xy).astype(int), 0, [self.shape[1] - 1, self.shape[0] - 1])
        keep = self._keep[c[:, 1], c[:, 0]]
        return Features(self.to_ground(f.xy[keep]), f.descriptors[keep], f.norm)

    def ncc(self, reference_top: np.ndarray, query_top: np.ndarray, pose: np.ndarray) -> float:
        """Normalised cross-correlation of two top views (:meth:`warp`) over
        the floor both see, once the reference is moved by ``pose`` (its
        ground frame in the query's); NaN when they overlap by < 0.05 m^2."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        P = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]])
        Q = self._to_px(self.to_ground(P) @ np.array([[c, -s], [s, c]]).T + np.asarray(pose[:2]))
        A = cv2.getAffineTransform(P.astype(np.float32), Q.astype(np.float32))
        size = self.shape[::-1]
        moved = cv2.warpAffine(reference_top, A, size, flags=cv2.INTER_LINEAR).astype(np.float32)
        both = self._keep & (cv2.warpAffine(self._keep.astype(np.uint8), A, size, flags=cv2.INTER_NEAREST) > 0)
        if both.sum() * self.config.resolution_m ** 2 < 0.05:
            return float("nan")
        a, b = moved[both], query_top[both].astype(np.float32)
        a, b = a - a.mean(), b - b.mean()
        den = math.sqrt(float((a * a).sum()) * float((b * b).sum()))
        return float((a * b).sum() / den) if den > 0 else float("nan")

    def register(self, reference: Features, query: Features, detector: str = "",
                 tops: tuple[np.ndarray, np.ndarray] | None = None) -> FloorRegistration:
        """Planar pose of the reference camera's ground frame in the query's,
        from two feature sets of :meth:`features` (same detector). With
        ``tops`` (reference and query top views) the fit must also pass the
        ``min_ncc`` check."""
        cfg = self.config
        pairs = match(reference, query, cfg.features)
        n = len(pairs)
        if n < cfg.min_inliers:
            return FloorRegistration(None, 0, n, float("nan"), float("nan"), detector)
        a = reference.xy[pairs[:, 0]].astype(np.float64)
        b = query.xy[pairs[:, 1]].astype(np.float64)
        seed_robust_fit()
        M, inl = cv2.estimateAffinePartial2D(a, b, method=cv2.RANSAC, ransacReprojThreshold=cfg.ransac_m,
                                             maxIters=3000, confidence=0.999)
        if M is None or inl is None:
            return FloorRegistration(None, 0, n, float("nan"), float("nan"), detector)
        inl = inl.ravel().astype(bool)
        scale = float(math.hypot(M[0, 0], M[1, 0]))
        if inl.sum() < cfg.min_inliers or abs(scale - 1.0) > cfg.scale_tolerance:
            return FloorRegistration(None, int(inl.sum()), n, scale, float("nan"), detector)
        R, t = rigid_2d(a[inl], b[inl])
        res = float(np.sqrt(np.mean(np.sum((a[inl] @ R.T + t - b[inl]) ** 2, axis=1))))
        pose = np.array([t[0], t[1], math.atan2(R[1, 0], R[0, 0])])
        ncc = float("nan")
        if tops is not None:
            ncc = self.ncc(tops[0], tops[1], pose)
            if not ncc >= cfg.min_ncc:  # NaN (no overlap) fails too
                return FloorRegistration(None, int(inl.sum()), n, scale, res, detector, ncc)
        return FloorRegistration(pose, int(inl.sum()), n, scale, res, detector, ncc)


class FloorMatcher:
    """Registers query images against reference images, with each
    reference's top view and features computed once (ORB, then the fallback
    detector for a query ORB cannot register), every fit checked by
    :meth:`BirdsEye.ncc`. The last query image's top view and features are
    kept too: registering one frame against several references warps and
    detects it once.

    At most ``max_references`` references stay cached, the least recently
    used dropped first. Measured on 320x240 sim views: a top view is 95 kB,
    its ORB features 28-70 kB, the fallback detector's (float descriptors,
    only for references a query needed them on) 64-220 kB more, so 512
    references hold 65-200 MB. A dropped reference is warped and detected
    again when it is next used.
    """

    def __init__(self, birdseye: BirdsEye, max_references: int = 512):
        if max_references < 1:
            raise InvalidInputError(f"max_references must be >= 1, got {max_references}")
        self.be = birdseye
        self.max_references = max_references
        # reference key -> {"top": top view, False: ORB features, True: fallback features}, oldest use first
        self._refs: OrderedDict[object, dict] = OrderedDict()
        self._query: tuple[np.ndarray | None, np.ndarray | None, dict[bool, Features]] = (None, None, {})

    def __len__(self) -> int:
        """Number of references cached now."""
        return len(self._refs)

    def forget(self, key) -> None:
        """Drop what is cached for reference ``key`` (its image changed)."""
        self._refs.pop(key, None)

    def _entry(self, key, image) -> dict:
        entry = self._refs.get(key)
        if entry is None:
            entry = {"top": self.be.warp(image() if callable(image) else image)}
            self._refs[key] = entry
            while len(self._refs) > self.max_references:
                self._refs.popitem(last=False)
        else:
            self._refs.move_to_end(key)
        return entry

    def _top(self, key, image) -> np.ndarray:
        return self._entry(key, image)["top"]

    def reference(self, key, image, fallback: bool = False) -> Features:
        """The reference ``key``'s top-view features; ``image`` is its image
        or a function returning it (called only when ``key`` is not cached)."""
        entry = self._entry(key, image)
        if fallback not in entry:
            entry[fallback] = self.be.features(None, fallback, top=entry["top"])
        return entry[fallback]

    def _query_top_and_features(self, image: np.ndarray, fallback: bool) -> tuple[np.ndarray, Features]:
        last, top, feats = self._query
        if last is None or last.shape != image.shape or not np.array_equal(last, image):  # a new query
            top, feats = self.be.warp(image), {}
            self._query = (np.array(image, copy=True), top, feats)
        if fallback not in feats:
            feats[fallback] = self.be.features(None, fallback, top=top)
        return top, feats[fallback]

    def register(self, key, ref_image, query_image: np.ndarray) -> FloorRegistration:
        """:meth:`BirdsEye.register` of ``query_image`` against the reference
        ``key`` (``ref_image`` as in :meth:`reference`)."""
        cfg = self.be.config
        q_top, q_feats = self._query_top_and_features(query_image, False)
        tops = (self._top(key, ref_image), q_top)
        reg = self.be.register(self.reference(key, ref_image), q_feats, cfg.features.detector, tops)
        if reg.ok or cfg.fallback is None:
            return reg
        _, q_fallback = self._query_top_and_features(query_image, True)
        reg2 = self.be.register(self.reference(key, ref_image, True), q_fallback, cfg.fallback.detector, tops)
        return reg2 if reg2.ok else reg
