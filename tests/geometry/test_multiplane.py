import numpy as np
import pytest

from visnav.errors import DegenerateGeometryError
from visnav.geometry.homography import decompose, homography_from_pose
from visnav.geometry.multiplane import (
    PlaneObservation,
    one_sided_normal,
    plane_weights,
    rank4_project,
    robust_homography,
)
from visnav.geometry.rotation import matrix_from_angle_axis


def test_one_sided_normal():
    assert one_sided_normal(0.9, 0.5, 0.1, good_above=True) == 1.0
    assert np.isclose(one_sided_normal(0.4, 0.5, 0.1, good_above=True), np.exp(-0.5))
    assert one_sided_normal(0.1, 0.2, 0.1, good_above=False) == 1.0


def test_homographies_of_one_view_pair_span_rank_four():
    rng = np.random.default_rng(0)
    R = matrix_from_angle_axis([0.1, -0.2, 0.3])
    t = np.array([0.2, -0.1, 0.3])
    Hs = [homography_from_pose(R, t, rng.normal(size=3) + [0, 0, 3], rng.uniform(1, 3)) for _ in range(8)]
    A = np.column_stack([H.ravel() for H in Hs])
    s = np.linalg.svd(A, compute_uv=False)
    assert s[4] < 1e-10 * s[0] and s[3] > 1e-3 * s[0]
    noisy = [H + rng.normal(0, 1e-3, (3, 3)) for H in Hs]
    P = rank4_project(noisy)
    err_before = np.mean([np.abs(a - b).max() for a, b in zip(noisy, Hs)])
    err_after = np.mean([np.abs(a - b).max() for a, b in zip(P, Hs)])
    assert err_after < err_before


def _obs(H, margin=100.0, rate=0.0):
    m = np.c_[np.random.default_rng(1).uniform(-0.3, 0.3, (20, 2)), np.ones(20)]
    q = m @ H.T
    return PlaneObservation(H, m, q / q[:, 2:], rate, margin)


def test_weighted_homography_keeps_the_motion():
    R = matrix_from_angle_axis([0.05, 0.1, -0.2])
    t = np.array([0.1, 0.05, -0.2])
    planes = [_obs(homography_from_pose(R, t, n, d)) for n, d in (([0, 0, 1], 1.0), ([0.3, 0, 1], 1.5), ([0, -0.3, 1], 0.8))]
    H, lam = robust_homography(planes)
    assert np.isclose(lam.sum(), 1.0)
    sols = decompose(H)
    assert min(np.abs(s.R - R).max() for s in sols) < 1e-9
    # the translation direction is shared by every plane (up to the (t, n) -> (-t, -n) twin)
    best = min(sols, key=lambda s: np.abs(s.R - R).max())
    cos = best.t_over_d @ t / (np.linalg.norm(best.t_over_d) * np.linalg.norm(t))
    assert abs(abs(cos) - 1.0) < 1e-9


def test_degenerate_planes_lose_weight():
    R = np.eye(3)
    good = _obs(homography_from_pose(R, [0.1, 0, 0], [0, 0, 1], 1.0))
    near_border = _obs(homography_from_pose(R, [0.1, 0, 0], [0, 0.2, 1], 1.2), margin=5.0)
    shrinking = _obs(homography_from_pose(R, [0.1, 0, 0], [0.2, 0, 1], 0.9), rate=-1.5)
    lam = plane_weights([good, near_border, shrinking])
    assert lam[0] > lam[2] > lam[1]
    with pytest.raises(DegenerateGeometryError):
        plane_weights([_obs(np.eye(3), margin=-500.0)])
