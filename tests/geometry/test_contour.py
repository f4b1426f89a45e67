"""Homography from two views of a space-time curve without point
correspondences, against the homography of the true correspondences
(OpenCV's DLT), and the period and identification of tracked curves."""

import math

import cv2
import numpy as np
import pytest

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.contour import homography_from_curves, resample_periodic, weighted_dlt
from visnav.vision.spacetime import SpaceTimeCurve, curves_from_tracks, identify_curves, period_samples


def _views(rng, lobes=3, period=80, phase_cur=0.37):
    """A point running unevenly around a lobed planar curve, one period
    seen in two views related by a random homography; the current view
    starts at another phase (a fraction of the period)."""
    t = np.arange(period) / period
    phi = 2 * math.pi * t + 0.3 * np.sin(2 * math.pi * t)
    r = 60 * (1 + 0.25 * np.cos(lobes * phi))
    ref = np.c_[250 + r * np.cos(phi), 240 + r * np.sin(phi)]
    H = np.array([[1.05, 0.12, 20.0], [-0.08, 0.95, -15.0], [4e-4, -3e-4, 1.0]])
    H[:2, :2] += rng.normal(0, 0.03, (2, 2))
    t2 = t + phase_cur
    phi2 = 2 * math.pi * t2 + 0.3 * np.sin(2 * math.pi * t2)
    r2 = 60 * (1 + 0.25 * np.cos(lobes * phi2))
    src = np.c_[250 + r2 * np.cos(phi2), 240 + r2 * np.sin(phi2)]
    cur = cv2.perspectiveTransform(src[None], H)[0]
    return ref, cur, H


@pytest.mark.parametrize("lobes", [0, 2, 3, 4])
def test_the_homography_of_a_curve_without_correspondences_equals_the_true_one(lobes):
    rng = np.random.default_rng(lobes)
    ref, cur, H_true = _views(rng, lobes=lobes)
    fit = homography_from_curves(ref, cur)
    probe = np.array([[200.0, 200.0], [300.0, 260.0], [260.0, 320.0], [180.0, 300.0]])
    mapped = cv2.perspectiveTransform(probe[None], fit.H)[0]
    want = cv2.perspectiveTransform(probe[None], H_true)[0]
    assert np.abs(mapped - want).max() < 0.05  # px, on points off the curve too
    assert fit.rms_px < 0.05
    assert fit.shift == pytest.approx((1 - 0.37) * 80, abs=0.05)  # current sample k + shift is reference sample k


def test_noise_and_outlying_samples_leave_the_homography_close():
    rng = np.random.default_rng(7)
    ref, cur, H_true = _views(rng, lobes=3)
    cur = cur + rng.normal(0, 0.1, cur.shape)
    cur[[5, 30, 61]] += 25.0  # tracking glitches
    fit = homography_from_curves(ref, cur)
    # against OpenCV's DLT on the true (clean) correspondences of the same points
    clean = cv2.perspectiveTransform(resample_periodic(ref, 80, -0.37 * 80)[None], H_true)[0]
    G, _ = cv2.findHomography(resample_periodic(ref, 80, -0.37 * 80), clean, 0)
    probe = np.array([[220.0, 230.0], [290.0, 250.0]])
    assert np.abs(cv2.perspectiveTransform(probe[None], fit.H)[0]
                  - cv2.perspectiveTransform(probe[None], G)[0]).max() < 0.5


def test_the_weighted_dlt_matches_opencv_and_refuses_collinear_points():
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 500, (20, 2))
    H = np.array([[0.9, 0.1, 12.0], [0.05, 1.1, -7.0], [2e-4, 1e-4, 1.0]])
    b = cv2.perspectiveTransform(a[None], H)[0]
    G, _ = cv2.findHomography(a, b, 0)
    assert np.allclose(weighted_dlt(a, b), G, atol=1e-6)
    line = np.c_[np.arange(10.0), 2 * np.arange(10.0)]
    with pytest.raises(DegenerateGeometryError):
        weighted_dlt(line, line)
    with pytest.raises(InvalidInputError):
        homography_from_curves(np.zeros((3, 2)), np.zeros((3, 2)))


def test_a_track_gives_its_period_and_its_curve_over_exactly_one_period():
    dt = 0.01
    t = np.arange(int(1.5 * 1.25 / dt)) * dt  # 1.5 periods of a 1.25 s point
    w = 2 * math.pi / 1.25
    track = np.c_[100 + 30 * np.cos(w * t + 0.3 * np.sin(w * t)), 80 + 20 * np.sin(w * t)]
    assert period_samples(track) == pytest.approx(125.0, abs=0.2)
    (c,) = curves_from_tracks([track], dt)
    assert c.period_s == pytest.approx(1.25, abs=0.002) and len(c.points) == 125
    with pytest.raises(InvalidInputError):
        period_samples(np.ones((60, 2)))  # does not move


def test_curves_are_identified_by_period_and_shape_whatever_their_order():
    rng = np.random.default_rng(0)
    ref = [SpaceTimeCurve(_views(rng, lobes=k)[0], p, k) for k, p in ((0, 0.8), (2, 1.0), (3, 1.25))]
    cur = [SpaceTimeCurve(_views(rng, lobes=k)[1], p * 1.01, 10 + k) for k, p in ((3, 1.25), (0, 0.8), (2, 1.0))]
    assert sorted(identify_curves(ref, cur)) == [(0, 1), (1, 2), (2, 0)]
    far = [SpaceTimeCurve(cur[0].points, 2.0, 0)]
    assert identify_curves(ref, far) == []  # no period within 10 %
