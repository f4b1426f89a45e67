"""The robot's potential field (visnav.navigation.base_path): its kinematics,
the admissible descent of the visibility potential, and the target kept in
view where the plain servo loses it."""

import math

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.experiments.servo_visibility import _kinematic_case, kinematic_comparison
from visnav.navigation.base_path import (
    BasePathConfig,
    MountGeometry,
    _jacobian,
    advance,
    camera_in_goal,
    plan_base_path,
)
from visnav.planning.camera_path import visibility_potential

W, H = 320, 240
F = W / (2 * math.tan(math.radians(30)))
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])


def test_the_goal_state_is_the_goal_camera_and_advance_integrates_the_arc():
    mount = MountGeometry(goal_pan_rad=0.3)
    assert np.allclose(camera_in_goal([0, 0, 0, 0.3], mount), 0, atol=1e-12)
    s = np.array([1.0, 0.4, 0.2, 0.0])
    u = np.array([0.25, 0.6, -0.4])
    fine = s.copy()
    for _ in range(2000):  # Euler in small steps converges to the exact arc
        fine = advance(fine, u, 1e-4)
    assert np.allclose(advance(s, u, 0.2), fine, atol=1e-6)


def test_the_visibility_command_descends_the_potential_along_admissible_motions():
    rng = np.random.default_rng(4)
    mount = MountGeometry()
    checked = 0
    for _ in range(40):
        s, P = _kinematic_case(rng, K, (W, H), mount)
        band = BasePathConfig().band_px(W)
        V, g = visibility_potential(camera_in_goal(s, mount), P, K, (W, H), band, gradient=True)
        if not V > 0:
            continue
        J = _jacobian(s, mount, 0.1)
        u = -J.T @ g  # the steepest admissible descent
        dt = 1e-4 / max(np.linalg.norm(u), 1e-9)
        V2 = visibility_potential(camera_in_goal(advance(s, u, dt), mount), P, K, (W, H), band)
        assert V2 < V
        # and J is the kinematics' derivative: a small move changes Y by J u dt
        dY = camera_in_goal(advance(s, u, dt), mount) - camera_in_goal(s, mount)
        assert np.allclose(dY, J @ u * dt, atol=1e-6 * np.linalg.norm(dY) + 1e-9, rtol=1e-2)
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("seed", [1, 4])
def test_the_potential_field_keeps_the_target_in_view_where_the_plain_servo_loses_it(seed):
    # a head that follows the goal heading with a 0.5 s time constant: the plain rule loses the target
    r = kinematic_comparison(25, seed, BasePathConfig(k_pan=2.0))["table"]
    assert r["plain"]["left_view"] >= 1
    assert r["potential"]["left_view"] == 0
    assert r["potential"]["converged"] == 25
    assert r["potential"]["min_border_px_min"] > 0
    # the detour is small: the base's path stays within a few percent of the plain law's
    assert r["potential_where_plain_left_view"]["path_length_ratio_median"] < 1.2


def test_a_target_inside_the_band_at_the_goal_and_bad_shapes_are_refused():
    mount = MountGeometry()
    s, P = _kinematic_case(np.random.default_rng(1), K, (W, H), mount)
    with pytest.raises(InvalidInputError, match="inside the goal"):
        plan_base_path(s, P, K, (W, H), mount, BasePathConfig(band=0.4))
    with pytest.raises(InvalidInputError):
        plan_base_path(s, P[:2], K, (W, H), mount)
    with pytest.raises(InvalidInputError):
        plan_base_path([np.nan, 0, 0, 0], P, K, (W, H), mount)
    with pytest.raises(InvalidInputError):
        BasePathConfig(band=0.6).validate()


def test_the_measured_pixels_give_the_same_command_as_the_model_where_they_agree():
    """With the target's pixels measured where the state says they are, the
    interaction-matrix form (pixels) and the pose form give one command."""
    from visnav.control.unicycle import UnicycleServo
    from visnav.navigation.base_path import base_command
    from visnav.planning.camera_path import project_points

    rng = np.random.default_rng(11)
    mount, cfg = MountGeometry(), BasePathConfig(k_pan=2.0)
    compared = 0
    for _ in range(60):
        s, P = _kinematic_case(rng, K, (W, H), mount)
        px, _ = project_points(camera_in_goal(s, mount), P, K)
        a = base_command(s, UnicycleServo(cfg.gains), P, K, (W, H), mount, cfg)
        b = base_command(s, UnicycleServo(cfg.gains), P, K, (W, H), mount, cfg, pixels=px)
        assert np.allclose(a, b, atol=1e-4)
        compared += int(visibility_potential(camera_in_goal(s, mount), P, K, (W, H), cfg.band_px(W)) > 0)
    assert compared >= 5  # some of them with the repulsion acting
