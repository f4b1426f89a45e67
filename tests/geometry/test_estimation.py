"""Features, robust homography estimation and the homography evaluation."""

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.experiments.eval_homography import corner_error, eval_homography, find_pairs
from visnav.geometry.estimation import estimate_homography, normalized_reprojection_error, transfer_error
from visnav.vision.features import FeatureConfig, detect, match, orb_detector
from visnav.vision.pairs import PairConfig, homography_between

GRAF = Path(__file__).resolve().parents[3] / "shared" / "data" / "oxford_affine" / "graf"


def _photo(name="astronaut"):
    import skimage
    from PIL import Image

    p = Path(skimage.__file__).parent / "data" / f"{name}.png"
    return np.asarray(Image.open(p).convert("L"))


def _tilt_homography(w, h, tilt_deg, rot_deg, scale):
    """A view of the image plane from a camera tilted by tilt_deg (a wide baseline)."""
    f = 1.2 * w
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]])
    t, r = math.radians(tilt_deg), math.radians(rot_deg)
    Rt = cv2.Rodrigues(np.array([0.0, t, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, 0.0, r]))[0]
    # plane z = 1 in the reference camera; new camera rotated about the plane centre
    n, d = np.array([0, 0, 1.0]), 1.0
    C = np.array([0, 0, 1.0]) - Rt.T @ np.array([0, 0, 1.0]) / scale
    H = K @ (Rt - np.outer(Rt @ C, n) / d) @ np.linalg.inv(K)
    return H / H[2, 2]


def test_robust_fit_recovers_a_homography_with_outliers():
    rng = np.random.default_rng(3)
    H = np.array([[0.9, 0.1, 12.0], [-0.05, 1.1, -7.0], [1e-4, -2e-4, 1.0]])
    a = rng.uniform(0, 320, (200, 2))
    hb = np.c_[a, np.ones(200)] @ H.T
    b = hb[:, :2] / hb[:, 2:] + rng.normal(0, 0.5, (200, 2))
    b[:60] = rng.uniform(0, 320, (60, 2))  # 30 % outliers
    fit = estimate_homography(a, b)
    assert corner_error(fit.H, H, 320, 240) < 1.0
    assert fit.inliers[60:].mean() > 0.95 and fit.inliers[:60].mean() < 0.1
    assert fit.rms_px < 1.2
    assert np.median(transfer_error(fit.H, a[60:], b[60:])) < 1.0


def test_degenerate_inputs_raise():
    with pytest.raises(DegenerateGeometryError, match="at least 4"):
        estimate_homography(np.zeros((3, 2)), np.zeros((3, 2)))
    line = np.column_stack([np.linspace(0, 100, 20), np.linspace(0, 50, 20)])
    with pytest.raises(DegenerateGeometryError, match="collinear"):
        estimate_homography(line, line + 1)
    pts = np.random.default_rng(0).uniform(0, 100, (10, 2))
    bad = pts.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        estimate_homography(bad, pts)
    with pytest.raises(InvalidInputError):
        estimate_homography(pts, pts[:5])
    with pytest.raises(InvalidInputError):
        estimate_homography(pts[:, :1], pts)


def test_normalized_reprojection_error_is_scale_free_and_zero_for_the_truth():
    rng = np.random.default_rng(1)
    H = np.array([[1.0, 0.02, 0.1], [0.01, 0.98, -0.05], [0.01, 0.0, 1.0]])
    m = np.c_[rng.uniform(-0.5, 0.5, (30, 2)), np.ones(30)]
    q = m @ H.T
    q /= q[:, 2:]
    assert normalized_reprojection_error(H, m, q) < 1e-12
    assert normalized_reprojection_error(-3.0 * H, m, q) < 1e-12
    assert normalized_reprojection_error(np.eye(3), m, q) > 0.05


@pytest.mark.parametrize("detector", ["orb", "sift", "akaze"])
def test_detectors_match_a_shifted_image(detector):
    img = _photo("camera")
    moved = np.roll(img, (7, -11), axis=(0, 1))
    cfg = FeatureConfig(detector=detector, max_features=500)
    res = homography_between(img, moved, PairConfig(cfg))
    assert res.fit.n_inliers > 30
    assert abs(res.fit.H[0, 2] + 11) < 1.0 and abs(res.fit.H[1, 2] - 7) < 1.0


@pytest.mark.parametrize("detector", ["orb", "akaze"])
def test_binary_matching_equals_brute_force_with_opencv(detector):
    # match() takes binary descriptors' two nearest neighbours from FAISS; the ratio test must keep
    # exactly the pairs that OpenCV's brute force gives (ties of the first two fail it either way)
    cfg = FeatureConfig(detector, 1000)
    imgs = [_photo("camera"), _photo("astronaut"), np.roll(_photo("camera"), (9, -4), axis=(0, 1)),
            cv2.resize(_photo("camera"), None, fx=0.8, fy=0.8)]
    feats = [detect(im, cfg) for im in imgs]
    for a in feats:
        for b in feats:
            dist, idx = cv2.batchDistance(a.descriptors, b.descriptors, cv2.CV_32S, normType=cv2.NORM_HAMMING, K=2)
            keep = dist[:, 0] < cfg.ratio * dist[:, 1]
            want = np.column_stack([np.flatnonzero(keep), idx[keep, 0]])
            assert np.array_equal(match(a, b, cfg), want)


def test_cross_check_is_mutual():
    img = _photo("camera")
    a = detect(img, FeatureConfig("orb", 300))
    b = detect(np.roll(img, 5, axis=1), FeatureConfig("orb", 300))
    pairs = match(a, b, FeatureConfig("orb", 300, ratio=0.0, cross_check=True))
    assert len(pairs) > 50 and len(set(pairs[:, 1].tolist())) == len(pairs)


@pytest.mark.slow
@pytest.mark.parametrize("photo,tilt", [("astronaut", 60), ("coffee", 65), ("chelsea", 55)])
def test_wide_baseline_on_photos_it_was_not_tuned_on(photo, tilt):
    """Planar photographs seen from 55-65 degrees of tilt: affine view
    synthesis recovers H under 3 px where the fast path is not needed to."""
    img = _photo(photo)
    img = cv2.resize(img, (400, int(400 * img.shape[0] / img.shape[1])))
    h, w = img.shape
    H = _tilt_homography(w, h, tilt, 25, 1.3)
    warped = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR)
    cfg = PairConfig(FeatureConfig("sift", 1000, affine=True), "magsac", 1.5)
    res = homography_between(img, warped, cfg)
    # score only the part of img1 that lands in view: its centre region
    assert corner_error(res.fit.H, H, w, h) < 3.0


def test_find_pairs_rejects_bad_folders(tmp_path):
    with pytest.raises(InvalidInputError, match="does not exist"):
        find_pairs(tmp_path / "nope")
    with pytest.raises(InvalidInputError, match="no img1"):
        find_pairs(tmp_path)
    cv2.imwrite(str(tmp_path / "img1.png"), np.zeros((8, 8), np.uint8))
    with pytest.raises(InvalidInputError, match="no pair"):
        find_pairs(tmp_path)


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.skipif(not GRAF.is_dir(), reason=f"Oxford graf data not found at {GRAF} (see shared/data/oxford_affine/SOURCE.md)")
def test_graf_pairs_under_three_pixels(tmp_path):
    res = eval_homography(GRAF, tmp_path / "h.json", progress=False)
    assert sum(r["success"] for r in res["pairs"]) >= 4
    assert set(res) >= {"pairs", "success_rate", "median_corner_error_px"}
    assert all(set(r) >= {"name", "corner_error_px", "success"} for r in res["pairs"])


def test_orb_pyramid_settings_are_used_and_validated():
    img = _photo("camera")
    few = detect(img, FeatureConfig("orb", 500, levels=1, fast_threshold=40))
    many = detect(img, FeatureConfig("orb", 500, levels=8, fast_threshold=10))
    assert 0 < len(few) < len(many)
    assert orb_detector(FeatureConfig(levels=5, fast_threshold=20)).getNLevels() == 5
    with pytest.raises(InvalidInputError, match="levels"):
        FeatureConfig(levels=0).validate()
    with pytest.raises(InvalidInputError, match="fast_threshold"):
        FeatureConfig(fast_threshold=0).validate()
