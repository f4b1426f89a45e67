"""Degenerate and out-of-range input to the geometry API gives typed errors, never raw library errors."""

import numpy as np
import pytest

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.epipolar import estimate_essential
from visnav.geometry.estimation import estimate_homography, normalized_reprojection_error
from visnav.geometry.homography import decompose
from visnav.vision.birdseye import rigid_2d
from visnav.vision.features import detect

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])


def test_the_essential_matrix_refuses_points_on_a_line_and_identical_points():
    x = np.linspace(0.0, 100.0, 30)
    line = np.c_[x, 2 * x + 1]
    with pytest.raises(DegenerateGeometryError, match="on a line"):
        estimate_essential(line, line + 1.0, K)
    same = np.tile([[10.0, 20.0]], (30, 1))
    with pytest.raises(DegenerateGeometryError):
        estimate_essential(same, same, K)
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 300, (30, 2))
    with pytest.raises(InvalidInputError, match="threshold"):
        estimate_essential(a, a + 1.0, K, threshold_px=-1.0)
    with pytest.raises(InvalidInputError, match="singular"):
        estimate_essential(a, a + 1.0, np.zeros((3, 3)))


def test_homography_estimation_and_decomposition_check_their_parameters():
    rng = np.random.default_rng(2)
    a = rng.uniform(0, 300, (20, 2))
    with pytest.raises(InvalidInputError, match="threshold_px"):
        estimate_homography(a, a, threshold_px=-1.0)
    with pytest.raises(InvalidInputError, match="confidence"):
        estimate_homography(a, a, confidence=1.5)
    with pytest.raises(InvalidInputError, match="singular"):
        decompose(np.eye(3), np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match="not finite"):
        decompose(np.eye(3), np.full((3, 3), np.nan))
    with pytest.raises(DegenerateGeometryError, match="non-zero"):
        normalized_reprojection_error(np.zeros((3, 3)), a / 300, a / 300)


def test_rigid_fit_and_detection_refuse_what_they_cannot_use():
    with pytest.raises(DegenerateGeometryError, match="2 or more"):
        rigid_2d(np.zeros((0, 2)), np.zeros((0, 2)))
    with pytest.raises(DegenerateGeometryError):
        rigid_2d(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(InvalidInputError, match="too small"):
        detect(np.zeros((1, 1), np.uint8))
    assert len(detect(np.zeros((16, 16), np.uint8))) == 0  # small but usable: no features, no error
