import math

import numpy as np
import pytest

from conftest import assert_pose_close
from visnav.errors import InvalidInputError
from visnav.geometry import pose
from visnav.geometry.camera import intrinsics_from_hfov, pixel_to_ray, project, transform_points


def test_compose_inverse_round_trip_seeded():
    rng = np.random.default_rng(2345)
    for _ in range(200):
        a = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)])
        b = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)])
        assert_pose_close(pose.compose(pose.inverse(a), pose.compose(a, b)), b, pos_tol=1e-9, ang_tol=1e-9)
        assert_pose_close(pose.relative(a, pose.compose(a, b)), b, pos_tol=1e-9, ang_tol=1e-9)
        # the matrix form agrees
        M = pose.se2_matrix(a) @ pose.se2_matrix(b)
        ab = pose.compose(a, b)
        assert np.allclose(M[:2, 2], ab[:2]) and math.isclose(math.atan2(M[1, 0], M[0, 0]), ab[2], abs_tol=1e-9)


def test_apply_matches_matrix():
    p = np.array([1.0, 2.0, 0.7])
    pts = np.array([[0.0, 0.0], [1.0, -1.0]])
    M = pose.se2_matrix(p)
    expect = (M @ np.c_[pts, np.ones(2)].T).T[:, :2]
    assert np.allclose(pose.apply(p, pts), expect)


def test_wrap_angle_range():
    a = pose.wrap_angle(np.linspace(-20, 20, 1001))
    assert a.min() >= -math.pi and a.max() < math.pi


def test_intrinsics_from_hfov_reference_values():
    K = intrinsics_from_hfov(320, 240, math.radians(60))
    # f = 160 / tan(30 deg) = 277.128 px (hand computation)
    assert math.isclose(K.fx, 277.1281292, rel_tol=1e-9) and K.fx == K.fy
    assert (K.cx, K.cy) == (159.5, 119.5)
    assert math.isclose(math.degrees(K.hfov_rad), 60.0, rel_tol=1e-12)


def test_project_and_ray_are_inverse():
    K = intrinsics_from_hfov(640, 480, math.radians(60))
    rng = np.random.default_rng(7)
    P = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(0.5, 5, 50)])
    uv = project(K, P)
    rays = pixel_to_ray(K, uv)
    assert np.allclose(rays * P[:, 2:3], P)


def test_project_behind_camera_is_nan():
    K = intrinsics_from_hfov(320, 240, math.radians(60))
    uv = project(K, np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    assert np.isnan(uv[0]).all() and np.allclose(uv[1], [K.cx, K.cy])


@pytest.mark.parametrize("bad", [np.zeros((3, 2)), np.zeros(3), np.zeros((2, 4))])
def test_shapes_are_checked(bad):
    K = intrinsics_from_hfov(320, 240, 1.0)
    with pytest.raises(InvalidInputError):
        project(K, bad)
    with pytest.raises(InvalidInputError):
        transform_points(np.eye(4), bad)


def test_bad_intrinsics():
    with pytest.raises(InvalidInputError):
        intrinsics_from_hfov(0, 240, 1.0)
    with pytest.raises(InvalidInputError):
        intrinsics_from_hfov(320, 240, 4.0)
