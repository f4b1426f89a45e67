"""The differential-drive law: kinematic convergence, pose from the views,
and the closed loop on the MuJoCo robot."""

import math

import numpy as np
import pytest

from visnav.control.unicycle import (
    UnicycleGains,
    UnicycleServo,
    base_from_camera,
    goal_pose_in_base,
    polar_law,
    select_planar_solution,
)
from visnav.geometry.homography import HomographySolution
from visnav.geometry.pose import compose, relative
from visnav.geometry.rotation import matrix_from_angle_axis


def _integrate(p, v, w, dt):
    if abs(w) < 1e-9:
        return compose(p, [v * dt, 0.0, 0.0])
    return compose(p, [v / w * math.sin(w * dt), v / w * (1 - math.cos(w * dt)), w * dt])


@pytest.mark.parametrize("seed", range(5))
def test_polar_law_converges_from_80_to_100_cm(seed):
    rng = np.random.default_rng(seed)
    for _ in range(10):
        r, beta, delta = rng.uniform(0.8, 1.0), rng.uniform(-1.2, 1.2), rng.uniform(-0.6, 0.6)
        p = np.array([-r * math.cos(beta), -r * math.sin(beta), delta])
        steer = UnicycleServo(UnicycleGains(e_final_m=0.005))
        for _ in range(1500):
            v, w = steer(relative(p, np.zeros(3)))
            assert abs(v) <= 0.3 + 1e-9 and abs(w) <= 1.0 + 1e-9
            p = _integrate(p, v, w, 0.05)
            if steer.done:
                break
        assert steer.done
        assert np.linalg.norm(p[:2]) < 0.006 and abs(p[2]) < math.radians(0.6)


def test_lyapunov_function_decreases():
    g = UnicycleGains()
    p = np.array([-0.9, 0.3, 0.4])
    prev = math.inf
    for _ in range(300):
        goal = relative(p, np.zeros(3))
        e = math.hypot(goal[0], goal[1])
        if e < 0.05:
            break
        alpha = math.atan2(goal[1], goal[0])
        phi = (alpha - goal[2] + math.pi) % (2 * math.pi) - math.pi
        V = 0.5 * (e**2 + alpha**2 + g.h * phi**2)
        assert V <= prev + 1e-6
        prev = V
        v, w = polar_law(goal, g)
        p = _integrate(p, v, w, 0.01)


def test_pose_from_camera_motion_round_trip():
    """A known base displacement, seen as camera motion through the mount,
    comes back as the goal pose in the base frame."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        pan_now, pan_goal = rng.uniform(-1, 1), rng.uniform(-0.3, 0.3)
        Tn = base_from_camera(0.5, 0.1, math.radians(15), pan_now)
        Tg = base_from_camera(0.5, 0.1, math.radians(15), pan_goal)
        x, y, th = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)
        B = np.eye(4)
        B[:3, :3] = matrix_from_angle_axis([0, 0, th])
        B[:3, 3] = (x, y, 0.0)
        cam = np.linalg.inv(Tn) @ B @ Tg  # cur_from_goal of the camera
        d = 1.7
        sol = HomographySolution(cam[:3, :3], cam[:3, 3] / d, np.array([0.0, 0.0, 1.0]))
        assert np.allclose(goal_pose_in_base(sol, d, Tn, Tg), [x, y, th], atol=1e-9)


def test_planar_solution_is_preferred():
    T = base_from_camera(0.5, 0.1, math.radians(15))
    yaw = np.eye(4)
    yaw[:3, :3] = matrix_from_angle_axis([0, 0, 0.3])
    planar = (np.linalg.inv(T) @ yaw @ T)[:3, :3]
    tilted = matrix_from_angle_axis([0.2, 0.1, 0.3])
    wall_n = np.linalg.inv(T)[:3, :3] @ np.array([1.0, 0.0, 0.0])
    sols = [HomographySolution(tilted, np.zeros(3), wall_n), HomographySolution(planar, np.zeros(3), wall_n)]
    assert select_planar_solution(sols, T) is sols[1]


def _servo_runs(cfg, distance_m, rng_seed, n):
    from visnav.experiments.servo_robot import pick_goal_and_starts
    from visnav.navigation.view_servo import servo_robot_to_view
    from visnav.sim import CameraConfig, Oracle, RobotConfig, SimRobot, SimWorld

    world = SimWorld("lab-open", 0, robot_config=RobotConfig(camera=CameraConfig(width=640, height=480)))
    oracle = Oracle(world)
    rng = np.random.default_rng([rng_seed, 31])
    goal, starts = pick_goal_and_starts(world, oracle, rng, n, cfg.servo.features, cfg.min_goal_features,
                                        distance_m=distance_m)
    world.reset(goal)
    goal_image = SimRobot(world, 0).capture().image
    goal_true = oracle.robot_pose()
    out = []
    for k, start in enumerate(starts):
        world.reset(start)
        res = servo_robot_to_view(SimRobot(world, 5 + k), goal_image, cfg.servo)
        out.append((res, relative(goal_true, oracle.robot_pose())))
    world.close()
    return out


@pytest.mark.slow
def test_robot_servos_on_the_floor_from_80_to_100_cm(gl_backend):
    """Images only, on the MuJoCo robot, the default floor-plane homography:
    from starts 80-100 cm behind a goal view (a goal the eval does not use)
    the loop converges within 30 mm and 1 degree of the goal pose."""
    from visnav.experiments.servo_robot import RobotServoConfig
    from visnav.navigation.view_servo import ViewServoConfig

    for k, (res, err) in enumerate(_servo_runs(RobotServoConfig(servo=ViewServoConfig(plane="floor")), (0.8, 1.0), 1, 2)):
        assert res["stop_reason"] == "converged", (k, res)
        assert np.linalg.norm(err[:2]) < 0.03 and abs(math.degrees(err[2])) < 1.0, (k, err)


@pytest.mark.slow
def test_robot_servos_on_the_wall_from_40_to_50_cm(gl_backend):
    """The wall-plane variant (decomposition, guessed depth): from starts
    40-50 cm behind a goal view it converges within 100 mm and 10 degrees.
    (From 80-100 cm it loses the wall's features in some runs; ``visnav
    eval servo-sim`` reports the rate.)"""
    from visnav.experiments.servo_robot import RobotServoConfig
    from visnav.navigation.view_servo import ViewServoConfig

    for k, (res, err) in enumerate(_servo_runs(RobotServoConfig(servo=ViewServoConfig(plane="wall")), (0.4, 0.5), 0, 3)):
        assert res["stop_reason"] == "converged", (k, res)
        assert np.linalg.norm(err[:2]) < 0.1 and abs(math.degrees(err[2])) < 10.0, (k, err)


def test_robot_servo_rejects_an_unknown_plane():
    from visnav.errors import InvalidInputError
    from visnav.navigation.view_servo import ViewServoConfig, servo_robot_to_view

    class _Mount:
        tilt_rad = 0.26

    class _Robot:
        camera_mount = _Mount()

    with pytest.raises(InvalidInputError, match="plane"):
        servo_robot_to_view(_Robot(), np.zeros((4, 4, 3), np.uint8), ViewServoConfig(plane="ceiling"))


def test_wall_plane_is_found_among_the_floors_outliers_and_gives_the_goal_pose():
    """Two planes in view, the floor with more matches: the robust fit takes the
    floor, the wall servo refits on its outliers and finds the wall, whose
    decomposition with the wall's true distance gives the goal pose."""
    from visnav.control.unicycle import is_floor_plane
    from visnav.geometry.estimation import estimate_homography
    from visnav.geometry.homography import decompose
    from visnav.navigation.view_servo import _wall_fit

    rng = np.random.default_rng(4)
    K = np.array([[554.0, 0, 319.5], [0, 554.0, 239.5], [0, 0, 1]])
    height, forward, tilt = 0.5, 0.1, math.radians(15)
    T_goal = base_from_camera(height, forward, tilt)  # the goal base is the world frame
    cur = np.array([-0.6, 0.2, 0.12])  # the current base pose in the goal base frame
    T_wb = np.eye(4)
    T_wb[:2, :2] = [[math.cos(cur[2]), -math.sin(cur[2])], [math.sin(cur[2]), math.cos(cur[2])]]
    T_wb[:2, 3] = cur[:2]
    T_bc = base_from_camera(height, forward, tilt)
    floor = np.column_stack([rng.uniform(1.0, 2.2, 300), rng.uniform(-0.5, 0.5, 300), np.zeros(300)])
    wall = np.column_stack([np.full(120, 2.6), rng.uniform(-0.8, 0.8, 120), rng.uniform(0.4, 1.1, 120)])
    X = np.vstack([floor, wall])

    def project(T_wc):
        Xc = (np.linalg.inv(T_wc) @ np.c_[X, np.ones(len(X))].T)[:3].T
        assert (Xc[:, 2] > 0).all()
        uv = Xc @ K.T
        return uv[:, :2] / uv[:, 2:] + rng.normal(0, 0.3, (len(X), 2))

    a, b = project(T_goal), project(T_wb @ T_bc)
    fit = estimate_homography(a, b, threshold_px=2.0, min_inliers=12)
    floor_sol = select_planar_solution(decompose(fit.H, K=K, points_ref=a[fit.inliers]), T_bc, T_goal)
    assert is_floor_plane(floor_sol, T_goal) and fit.inliers[:300].mean() > 0.9
    wall_fit, _, wall_sol = _wall_fit(a, b, fit, K, T_bc, T_goal, 2.0, 12)
    assert not is_floor_plane(wall_sol, T_goal) and wall_fit.inliers[300:].mean() > 0.9 and not wall_fit.inliers[:300].any()
    est = goal_pose_in_base(wall_sol, 2.6 - forward, T_bc, T_goal)
    truth = relative(cur, np.zeros(3))
    assert np.linalg.norm(est[:2] - truth[:2]) < 0.03 and abs(est[2] - truth[2]) < math.radians(1)
    # the floor's homography with the camera height gives the same pose
    est_floor = goal_pose_in_base(floor_sol, height, T_bc, T_goal)
    assert np.linalg.norm(est_floor[:2] - truth[:2]) < 0.03
    # with the floor alone in view there is no wall to find
    only = np.arange(300)
    f2 = estimate_homography(a[only], b[only], threshold_px=2.0)
    assert _wall_fit(a[only], b[only], f2, K, T_bc, T_goal, 2.0, 12) is None


def test_plane_distance_is_measured_from_the_cameras_motion():
    """Camera centres known in metres (odometry) and in units of d* (the
    homography's p = -R^T t/d*): the ratio of their distances gives d*, the
    prior stands until enough motion was seen, and a new plane starts afresh."""
    from visnav.control.unicycle import PlaneDistance
    from visnav.geometry.homography import HomographySolution
    from visnav.geometry.rotation import matrix_from_angle_axis

    rng = np.random.default_rng(3)
    d_true, n = 2.7, np.array([0.0, 0.0, 1.0])
    est = PlaneDistance(2.0)
    assert est.distance_m == 2.0
    for k in range(12):
        c = np.array([0.02 * k, 0.0, -0.5 + 0.04 * k])  # the camera centre in the goal camera's frame (m)
        R = matrix_from_angle_axis(np.array([0.0, 0.02 * k, 0.0]))
        t_over_d = -R @ c / d_true * (1 + 1e-3 * rng.standard_normal())
        odo = np.array([c[2], -c[0]]) + np.array([5.0, -1.0])  # the same motion in the odometry frame
        d = est.update(HomographySolution(R, t_over_d, n), odo)
        if k == 0:
            assert d == 2.0  # nothing measured yet: the prior
    assert d == pytest.approx(d_true, rel=0.01)
    other = HomographySolution(np.eye(3), np.zeros(3), np.array([1.0, 0.0, 0.0]))  # another plane
    assert est.update(other, np.zeros(2)) == 2.0


def test_homography_goal_takes_the_wall_distance_and_the_solution_from_a_metric_hint():
    """The thesis's final approach (navigator ``servo="thesis"``): a wall of
    unknown distance, the current camera 0.6 m from the goal's. Without a hint
    the wall's distance is the prior guess and the estimate is off by the
    guess's scale; a metric hint two centimetres off (where a floor fix puts
    the goal) fixes the distance (2.5 m, the wall from the goal camera) and
    the estimate; later frames keep that distance and follow the camera
    without any hint's help."""
    from types import SimpleNamespace

    from visnav.navigation.view_servo import HomographyGoal, ViewServoConfig

    rng = np.random.default_rng(7)
    K = np.array([[554.0, 0, 319.5], [0, 554.0, 239.5], [0, 0, 1]])
    height, forward, tilt = 0.5, 0.1, math.radians(15)
    mount = SimpleNamespace(height_m=height, forward_m=forward, tilt_rad=tilt)
    robot = SimpleNamespace(camera_mount=mount, intrinsics=SimpleNamespace(K=K))
    T_goal = base_from_camera(height, forward, tilt)
    wall = np.column_stack([np.full(150, 2.6), rng.uniform(-0.9, 0.9, 150), rng.uniform(0.3, 1.2, 150)])

    def project(T_wc):
        Xc = (np.linalg.inv(T_wc) @ np.c_[wall, np.ones(len(wall))].T)[:3].T
        uv = Xc @ K.T
        return uv[:, :2] / uv[:, 2:] + rng.normal(0, 0.2, (len(wall), 2))

    def frame_at(cur):
        T_wb = np.eye(4)
        T_wb[:2, :2] = [[math.cos(cur[2]), -math.sin(cur[2])], [math.sin(cur[2]), math.cos(cur[2])]]
        T_wb[:2, 3] = cur[:2]
        b = project(T_wb @ base_from_camera(height, forward, tilt))
        return SimpleNamespace(image=b, tilt_rad=tilt, pan_rad=0.0, odom_pose=np.asarray(cur, float))

    a = project(T_goal)
    cfg = ViewServoConfig(plane="wall", prefer_wall=False, d_goal_hat_m=1.0)
    start = np.array([-0.6, 0.15, 0.1])  # the current base in the goal base frame (= odometry frame here)
    truth = relative(start, np.zeros(3))
    blind = HomographyGoal(robot, None, cfg, 0.0, tilt, matches=lambda b: (a, b))
    est, _ = blind.measure(frame_at(start))
    assert blind.hinted_distance_m is None
    assert np.linalg.norm(est[:2] - truth[:2]) > 0.2  # scaled by the 1 m guess instead of 2.5 m
    meter = HomographyGoal(robot, None, cfg, 0.0, tilt, matches=lambda b: (a, b))
    hint = truth + np.array([0.02, -0.015, math.radians(1)])  # a fix two centimetres off
    est, disp = meter.measure(frame_at(start), goal_hint=hint)
    assert meter.hinted_distance_m == pytest.approx(2.5, rel=0.05)
    assert np.linalg.norm(est[:2] - truth[:2]) < 0.04 and abs(est[2] - truth[2]) < math.radians(1) and disp > 10
    # nearer the goal, with no hint now: the fixed distance still scales the homography
    near = np.array([-0.2, 0.05, 0.03])
    est, _ = meter.measure(frame_at(near))
    assert np.linalg.norm(est[:2] - relative(near, np.zeros(3))[:2]) < 0.02
