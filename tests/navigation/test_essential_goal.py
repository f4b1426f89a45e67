"""The essential-matrix measurement of a goal whose scene is not one plane
(:class:`visnav.navigation.view_servo.EssentialGoal`, navigator
``servo="essential"``), on projected points of a scene spread in depth."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from visnav.control.unicycle import base_from_camera
from visnav.geometry.pose import relative
from visnav.navigation.view_servo import EssentialGoal, ViewServoConfig

K = np.array([[554.0, 0, 319.5], [0, 554.0, 239.5], [0, 0, 1]])
HEIGHT, FORWARD, TILT = 0.5, 0.1, math.radians(15)


def _setup(seed=3, noise_px=0.2):
    rng = np.random.default_rng(seed)
    mount = SimpleNamespace(height_m=HEIGHT, forward_m=FORWARD, tilt_rad=TILT)
    robot = SimpleNamespace(camera_mount=mount, intrinsics=SimpleNamespace(K=K))
    # furniture and walls from 1.4 to 3.6 m ahead of the goal base: no plane holds most of it
    scene = np.column_stack([rng.uniform(1.4, 3.6, 200), rng.uniform(-1.0, 1.0, 200), rng.uniform(0.05, 1.3, 200)])

    def project(T_wc):
        Xc = (np.linalg.inv(T_wc) @ np.c_[scene, np.ones(len(scene))].T)[:3].T
        uv = Xc @ K.T
        return uv[:, :2] / uv[:, 2:] + rng.normal(0, noise_px, (len(scene), 2))

    def frame_at(cur, rise_m=0.0):
        """The frame of a base at ``cur`` (x, y, theta) in the goal base frame, its camera ``rise_m`` higher."""
        T_wb = np.eye(4)
        T_wb[:2, :2] = [[math.cos(cur[2]), -math.sin(cur[2])], [math.sin(cur[2]), math.cos(cur[2])]]
        T_wb[:2, 3] = cur[:2]
        b = project(T_wb @ base_from_camera(HEIGHT + rise_m, FORWARD, TILT))
        return SimpleNamespace(image=b, tilt_rad=TILT, pan_rad=0.0, odom_pose=np.asarray(cur, float))

    goal_px = project(base_from_camera(HEIGHT, FORWARD, TILT))  # the goal base at the origin
    return robot, goal_px, frame_at


def test_essential_goal_is_scaled_by_the_hint_then_by_the_scene_it_triangulated():
    """Far from the goal: no metric hint, no scale, no measurement. A hint
    2 cm off scales the first essential matrix (the camera 0.6 m from the
    goal's) and the goal scene's depths are triangulated; nearer, with no
    hint, those depths scale the essential matrix; a centimetre from the
    goal, where an essential matrix has no baseline, PnP on those depths
    measures to millimetres, and at the goal itself the estimate is the goal
    whatever the hint's error was."""
    robot, goal_px, frame_at = _setup()
    cfg = ViewServoConfig(plane="wall")
    blind = EssentialGoal(robot, cfg, 0.0, TILT, matches=lambda b: (goal_px, b))
    start = np.array([-0.6, 0.15, 0.1])  # the current base in the goal base frame
    assert blind.measure(frame_at(start)) is None and blind.models["none"] == 1
    meter = EssentialGoal(robot, cfg, 0.0, TILT, matches=lambda b: (goal_px, b))
    truth = relative(start, np.zeros(3))
    est, disp = meter.measure(frame_at(start), goal_hint=truth + np.array([0.02, -0.015, math.radians(1)]))
    assert np.linalg.norm(est[:2] - truth[:2]) < 0.04 and abs(est[2] - truth[2]) < math.radians(0.5) and disp > 10
    assert meter.models["essential"] == 1 and len(meter.depths) > 100
    for cur, tol_m in (([-0.3, 0.08, 0.05], 0.03), ([-0.01, 0.004, 0.005], 0.005), ([0.0, 0.0, 0.0], 0.003)):
        cur = np.asarray(cur)
        est, _ = meter.measure(frame_at(cur))  # no hint from here on
        truth = relative(cur, np.zeros(3))
        assert np.linalg.norm(est[:2] - truth[:2]) < tol_m, (cur, est, truth)
        assert abs(est[2] - truth[2]) < math.radians(0.3)
    assert meter.models["structure"] >= 1  # the last frames, with (almost) no baseline
    assert meter.min_inliers >= cfg.structure_min_points


def test_essential_goal_refuses_a_motion_off_the_floor_and_too_few_matches():
    """Matches that imply the camera rose 0.4 m (not a robot on a floor) give
    no measurement and teach nothing of the scene; fewer than 8 matches give
    none."""
    robot, goal_px, frame_at = _setup(seed=5)
    cfg = ViewServoConfig(plane="wall")
    cur = np.array([-0.5, 0.0, 0.0])
    hint = relative(cur, np.zeros(3))
    meter = EssentialGoal(robot, cfg, 0.0, TILT, matches=lambda b: (goal_px, b))
    assert meter.measure(frame_at(cur, rise_m=0.4), goal_hint=hint) is None
    assert meter.depths == {} and meter.models == {"essential": 0, "structure": 0, "none": 1}
    assert meter.measure(frame_at(cur), goal_hint=hint) is not None  # the same place on the floor: measured
    few = EssentialGoal(robot, cfg, 0.0, TILT, matches=lambda b: (goal_px[:7], b[:7]))
    assert few.measure(frame_at(cur), goal_hint=hint) is None and few.models["none"] == 1


def test_a_turn_on_the_spot_teaches_nothing_and_is_measured_on_the_known_scene():
    """At the goal's position, turned 4 degrees: the cameras share their
    centre (the base turns about its own axis, the camera 0.1 m ahead of it:
    a 7 mm baseline), so no depth can be triangulated: without a known scene
    there is no measurement, and the scene learns nothing; with the scene
    known from a frame 0.5 m back, PnP measures the turn."""
    robot, goal_px, frame_at = _setup(seed=8)
    cfg = ViewServoConfig(plane="wall")
    turned = np.array([0.0, 0.0, math.radians(4)])
    hint = relative(turned, np.zeros(3))
    fresh = EssentialGoal(robot, cfg, 0.0, TILT, matches=lambda b: (goal_px, b))
    assert fresh.measure(frame_at(turned), goal_hint=hint) is None and fresh.depths == {}
    meter = EssentialGoal(robot, cfg, 0.0, TILT, matches=lambda b: (goal_px, b))
    back = np.array([-0.5, 0.05, 0.0])
    assert meter.measure(frame_at(back), goal_hint=relative(back, np.zeros(3))) is not None
    known = {k: list(v) for k, v in meter.depths.items()}
    est, _ = meter.measure(frame_at(turned))
    assert meter.models["structure"] == 1 and meter.depths == known
    assert np.linalg.norm(est[:2] - hint[:2]) < 0.005 and abs(est[2] - hint[2]) < math.radians(0.2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_essential_goal_holds_under_other_noise_draws(seed):
    """The first two measurements of the hinted approach hold for other
    draws of the pixel noise (no luck of one draw)."""
    robot, goal_px, frame_at = _setup(seed=10 + seed, noise_px=0.3)
    meter = EssentialGoal(robot, ViewServoConfig(plane="wall"), 0.0, TILT, matches=lambda b: (goal_px, b))
    start = np.array([-0.8, -0.2, -0.15])
    truth = relative(start, np.zeros(3))
    est, _ = meter.measure(frame_at(start), goal_hint=truth + np.array([-0.03, 0.02, 0.0]))
    assert np.linalg.norm(est[:2] - truth[:2]) < 0.06
    cur = np.array([-0.05, 0.01, 0.01])
    est, _ = meter.measure(frame_at(cur))
    assert np.linalg.norm(est[:2] - relative(cur, np.zeros(3))[:2]) < 0.01
