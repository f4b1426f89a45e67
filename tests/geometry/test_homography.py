"""Homography decomposition: round trips over seeded random poses, agreement
with OpenCV, the degenerate cases."""

import math

import cv2
import numpy as np
import pytest

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.homography import decompose, homography_from_pose
from visnav.geometry.rotation import angle_axis_from_matrix, matrix_from_angle_axis


def _random_case(rng, max_angle=math.pi * 0.9):
    w = rng.normal(size=3)
    R = matrix_from_angle_axis(w / np.linalg.norm(w) * rng.uniform(0.05, max_angle / 3))
    n = rng.normal(size=3)
    n[2] = -abs(n[2]) - 0.5  # plane facing the reference camera ...
    n = -n / np.linalg.norm(n)  # ... with n^T X = d > 0 for points ahead
    d = rng.uniform(1.0, 4.0)
    t = rng.normal(size=3) * rng.uniform(0.1, 1.0)
    return R, t, n, d


def _points_on_plane(rng, n, d, count=50):
    # rays through the image, intersected with the plane n^T X = d
    m = np.column_stack([rng.uniform(-0.5, 0.5, count), rng.uniform(-0.4, 0.4, count), np.ones(count)])
    depth = d / (m @ n)
    return m[depth > 0] * depth[depth > 0, None]


def test_angle_axis_round_trip_and_branches():
    rng = np.random.default_rng(2345)
    for theta in [0.0, 1e-9, 1e-7, 1e-3, 0.5, 2.0, math.pi - 1e-2, math.pi - 1e-5, math.pi]:
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        R = matrix_from_angle_axis(u * theta)
        ref, _ = cv2.Rodrigues(u * theta)
        assert np.allclose(R, ref, atol=1e-9)
        back = angle_axis_from_matrix(R)
        assert np.allclose(matrix_from_angle_axis(back), R, atol=1e-7), theta
        assert abs(np.linalg.norm(back) - theta) < 1e-6


def test_decomposition_recovers_the_pose_among_its_solutions():
    rng = np.random.default_rng(2345)
    for _ in range(300):
        R, t, n, d = _random_case(rng)
        X = _points_on_plane(rng, n, d)
        # both cameras on the same side of the plane, points in front of both
        if len(X) < 4 or 1 + n @ R.T @ t / d <= 0 or ((X @ R.T + t)[:, 2] <= 0).any():
            continue
        H = homography_from_pose(R, t, n, d)
        sols = decompose(7.3 * H, points_ref=X / X[:, 2:3])
        assert 1 <= len(sols) <= 2
        for s in sols:
            assert abs(np.linalg.det(s.R) - 1) < 1e-9
        err = min(np.abs(s.R - R).max() + np.abs(s.t_over_d - t / d).max() + np.abs(s.n - n).max() for s in sols)
        assert err < 1e-6


def test_four_solutions_agree_with_opencv():
    rng = np.random.default_rng(99)
    K = np.array([[277.0, 0, 159.5], [0, 277.0, 119.5], [0, 0, 1]])
    for _ in range(50):
        R, t, n, d = _random_case(rng)
        G = K @ homography_from_pose(R, t, n, d) @ np.linalg.inv(K)
        ours = decompose(G, K=K)
        assert len(ours) == 4
        _, Rs, ts, ns = cv2.decomposeHomographyMat(G, K)
        for Rc, tc, nc in zip(Rs, ts, ns):
            match = min(np.abs(s.R - Rc).max() + np.abs(s.t_over_d - tc.ravel()).max() + np.abs(s.n - nc.ravel()).max() for s in ours)
            assert match < 1e-6


def test_pure_rotation_is_an_explicit_degenerate_result():
    R = matrix_from_angle_axis([0.1, -0.3, 0.2])
    (s,) = decompose(2.0 * R)
    assert s.n is None and np.allclose(s.t_over_d, 0) and np.allclose(s.R, R)


@pytest.mark.parametrize("H", [np.zeros((3, 3)), np.outer([1, 2, 3], [1, 0, 1.0])])
def test_singular_homography_raises(H):
    with pytest.raises(DegenerateGeometryError, match="singular"):
        decompose(H)


def test_bad_shapes_and_nan():
    with pytest.raises(InvalidInputError):
        decompose(np.eye(4))
    H = np.eye(3)
    H[0, 0] = np.nan
    with pytest.raises(InvalidInputError):
        decompose(H)
    with pytest.raises(InvalidInputError):
        homography_from_pose(np.eye(3), [0, 0, 0], [0, 0, 0], 1.0)
    with pytest.raises(InvalidInputError):
        homography_from_pose(np.diag([1, 1, -1.0]), [0, 0, 0], [0, 0, 1], 1.0)


def test_second_plane_picks_the_compatible_pair_and_refines():
    from visnav.experiments.bench_geometry import (
        _K,
        _observe,
        _plane_points_in_view,
        _random_normal_facing,
        random_configuration,
        solution_correct,
    )
    from visnav.geometry.homography import (
        refine_two_planes,
        select_by_normal_prior,
        select_by_previous,
        select_by_second_plane,
    )

    rng = np.random.default_rng(5)
    good = total = 0
    while total < 40:
        cfg = random_configuration(rng)
        if cfg is None:
            continue
        T, n, d, X = cfg
        n2 = _random_normal_facing(rng)
        X2 = _plane_points_in_view(rng, n2, rng.uniform(1, 4), T, 50)
        if X2 is None or abs(n2 @ n) > 0.96:
            continue
        total += 1
        r1, c1 = _observe(X, np.eye(4), rng, 0.0), _observe(X, T, rng, 0.0)
        r2, c2 = _observe(X2, np.eye(4), rng, 0.0), _observe(X2, T, rng, 0.0)
        s1 = decompose(cv2.findHomography(r1, c1, 0)[0], K=_K, points_ref=r1)
        s2 = decompose(cv2.findHomography(r2, c2, 0)[0], K=_K, points_ref=r2)
        a, b = select_by_second_plane(s1, s2)
        a = refine_two_planes(a, b, r1, c1, r2, c2, K=_K)
        good += solution_correct(a, T[:3, :3], T[:3, 3] / d, n, deg=0.01, rel=1e-3)
        # the other two rules agree on noise-free data
        assert solution_correct(select_by_normal_prior(s1, n), T[:3, :3], T[:3, 3] / d, n, deg=0.01, rel=1e-3)
        assert select_by_previous(s1, a) is not None
    assert good == total
