import math

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.geometry.camera import intrinsics_from_hfov, project
from visnav.geometry.ground import floor_distance_bearing, floor_points, horizon_row

K = intrinsics_from_hfov(320, 240, math.radians(60))


def _cam_from_ground(h, tilt):
    """4x4 transform of ground-frame points (X fwd, Y left, Z up) into the tilted camera frame."""
    # level camera axes in ground coordinates: x right = -Y, y down = -Z, z forward = X
    level = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], float)
    c, s = math.cos(tilt), math.sin(tilt)
    tilt_R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # rotate the level frame down by tilt
    R = tilt_R @ level
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ np.array([0, 0, h])
    return T


@pytest.mark.parametrize("h,tilt", [(0.5, math.radians(15)), (1.2, math.radians(30)), (0.3, 0.0)])
def test_floor_points_invert_projection(h, tilt):
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(0.8, 5, 200), rng.uniform(-1.5, 1.5, 200), np.zeros(200)])
    T = _cam_from_ground(h, tilt)
    Pc = (T[:3, :3] @ P.T).T + T[:3, 3]
    uv = project(K, Pc)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < 320) & (uv[:, 1] >= 0) & (uv[:, 1] < 240) & (Pc[:, 2] > 0)
    got, ok = floor_points(uv[inside], K.K, h, tilt)
    assert ok.all()
    assert np.allclose(got, P[inside, :2], atol=1e-9)


def test_centre_column_matches_eq_3_2_and_horizon():
    h, A = 0.5, math.radians(15)
    rows = np.linspace(horizon_row(K.K, A) + 1, 239, 30)
    px = np.column_stack([np.full_like(rows, K.cx), rows])
    d, beta = floor_distance_bearing(px, K.K, h, A)
    pts, ok = floor_points(px, K.K, h, A)
    assert ok.all() and np.allclose(d, pts[:, 0]) and np.allclose(beta, 0)
    above = np.array([[K.cx, horizon_row(K.K, A) - 1]])
    assert not floor_points(above, K.K, h, A)[1][0] and np.isnan(floor_distance_bearing(above, K.K, h, A)[0][0])
    with pytest.raises(InvalidInputError):
        floor_points(px, K.K, 0.0, A)


def test_camera_motion_from_ground_pose_matches_the_mount_chain():
    """Against the pan-tilt mount's transforms of the unicycle law (an independent construction)."""
    from visnav.control.unicycle import base_from_camera
    from visnav.geometry.ground import camera_motion_from_ground_pose

    h, tilt = 0.5, math.radians(15)
    T_gc = base_from_camera(h, 0.0, tilt)  # camera in its own ground frame
    for x, y, th in [(0.7, -0.3, 0.4), (-1.2, 0.5, -2.0), (0.0, 0.0, 0.0)]:
        G = np.eye(4)
        G[:2, :2] = [[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]
        G[:2, 3] = [x, y]
        T = np.linalg.inv(T_gc) @ G @ T_gc
        R, t = camera_motion_from_ground_pose((x, y, th), h, tilt)
        assert np.allclose(R, T[:3, :3]) and np.allclose(t, T[:3, 3])
        assert np.isclose(np.linalg.det(R), 1.0)
