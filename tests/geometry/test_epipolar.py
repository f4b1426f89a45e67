import math

import numpy as np
import pytest

from visnav.errors import DegenerateGeometryError
from visnav.geometry.epipolar import choose_model, estimate_essential, gric
from visnav.geometry.homography import rotation_angle_between
from visnav.geometry.rotation import matrix_from_angle_axis

K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])


def _views(X, R, t, rng, noise=0.5):
    def proj(P):
        uv = P @ K.T
        return uv[:, :2] / uv[:, 2:]

    return proj(X) + rng.normal(0, noise, (len(X), 2)), proj(X @ R.T + t) + rng.normal(0, noise, (len(X), 2))


def test_essential_recovers_rotation_and_translation_direction():
    rng = np.random.default_rng(0)
    for _ in range(10):
        X = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(3, 8, 200)])
        R = matrix_from_angle_axis(rng.normal(size=3) * 0.1)
        t = rng.normal(size=3)
        t = 0.5 * t / np.linalg.norm(t)
        a, b = _views(X, R, t, rng)
        fit = estimate_essential(a, b, K)
        assert math.degrees(rotation_angle_between(fit.R, R)) < 0.5
        assert math.degrees(math.acos(np.clip(fit.t @ (t / np.linalg.norm(t)), -1, 1))) < 3.0
        assert fit.inliers.mean() > 0.9 and fit.in_front > 150


def test_model_selection_planar_vs_general():
    rng = np.random.default_rng(1)
    R = matrix_from_angle_axis([0.02, -0.1, 0.05])
    t = np.array([0.4, 0.05, 0.1])
    # a plane 4 m ahead
    P = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1.5, 1.5, 200), np.full(200, 4.0)])
    assert choose_model(*_views(P, R, t, rng), K).model == "homography"
    # depth from 2 to 10 m
    Q = np.column_stack([rng.uniform(-2, 2, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(2, 10, 200)])
    assert choose_model(*_views(Q, R, t, rng), K).model == "essential"


def test_gric_penalises_parameters():
    r = np.zeros(100)
    assert gric(r, 1.0, 2, 8) < gric(r, 1.0, 3, 5)  # same fit: the lower-dimensional model wins


def test_too_few_matches():
    with pytest.raises(DegenerateGeometryError):
        estimate_essential(np.zeros((5, 2)), np.zeros((5, 2)), K)
