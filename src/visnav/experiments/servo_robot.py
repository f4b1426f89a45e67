"""The differential-drive homography law on the MuJoCo robot.

A goal view is taken at a pose facing a wall 1.8-3.5 m away; the robot is
put 80-100 cm away (behind the goal within +-40 degrees of its axis,
heading within +-15 degrees) and servos back from images only, with the
polar law of :mod:`visnav.control.unicycle` (Aicardi et al. 1995) on the
goal pose in the base frame. That pose comes from the homography of one
plane the two views share, chosen by ``RobotServoConfig.plane``:

``"floor"`` (default)
    the floor, the one plane a ground robot always sees, at the known
    camera height: both images are warped to metric top views (the
    image-to-floor homography of :mod:`visnav.vision.birdseye`), and the
    floor homography between the views reduces to a rigid 2-D motion, fitted
    by RANSAC on ORB (SIFT as fallback) matches. ``n`` and ``d`` are known,
    so there is no decomposition to choose and no depth to guess.
``"wall"``
    the wall the goal faces (the thesis's assumption of a dominant plane):
    ORB features of the current frame matched to the goal view (SIFT where
    ORB finds no consistent plane), a robust homography, its decomposition
    (the planar-motion choice at every frame) with the wall's distance
    guessed (``d_goal_hat_m``), the head turned to keep the wall in view.
    When the robust fit takes the floor (it often has more matches), the
    loop fits again on the floor's outliers and servos on the wall found
    there; without one it uses the floor at its known distance, the camera
    height (``prefer_wall``).

It stops when the estimated pose error is below 5 mm and 0.3 degrees (for
the wall also when the matched features move less than 1 px), or after
``max_iterations`` periods. The oracle scores the final pose.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from visnav.control.unicycle import (
    UnicycleGains,
    UnicycleServo,
    base_from_camera,
    goal_pose_in_base,
    is_floor_plane,
    select_planar_solution,
)
from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.estimation import HomographyFit, estimate_homography
from visnav.geometry.homography import decompose
from visnav.geometry.pose import compose, inverse, relative, wrap_angle
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld
from visnav.vision.birdseye import BirdsEye, FloorMatcher
from visnav.vision.features import FeatureConfig, detect, match

__all__ = ["RobotServoConfig", "servo_robot_to_view", "eval_servo_robot", "pick_goal_and_starts"]


@dataclass(frozen=True)
class RobotServoConfig:
    layout: str = "lab-open"
    seed: int = 0
    #: the plane whose homography measures the pose: "floor" or "wall" (see the module docs)
    plane: str = "floor"
    #: weight of each floor measurement against the odometry prediction (1: measurements only)
    floor_blend: float = 0.4
    #: the floor's pose is accurate to millimetres at rest: the polar law may run down to 6 mm
    floor_gains: UnicycleGains = UnicycleGains(e_final_m=0.006)
    goals: int = 3
    starts_per_goal: int = 3
    d_goal_hat_m: float = 2.0
    #: when the robust fit finds the floor, look for a wall plane among its outliers first
    prefer_wall: bool = True
    #: wall loop: inlier threshold (px) and least inliers of each frame's homography
    fit_threshold_px: float = 2.0
    fit_min_inliers: int = 12
    period_s: float = 0.1
    max_iterations: int = 400
    stop_translation_m: float = 0.005
    stop_rotation_deg: float = 0.3
    gains: UnicycleGains = UnicycleGains()
    width: int = 640
    height: int = 480
    #: ORB of the wall-plane loop: a FAST threshold of 20 (the library default is 10) detects as many
    #: features on the goal walls about 25 % faster (`visnav bench geometry` times these settings)
    features: FeatureConfig = FeatureConfig(max_features=1000, fast_threshold=20)
    fallback: FeatureConfig | None = FeatureConfig(detector="sift", max_features=2000)
    min_goal_features: int = 400


def pick_goal_and_starts(world: SimWorld, oracle: Oracle, rng: np.random.Generator, n_starts: int,
                         feature_cfg: FeatureConfig | None = None, min_features: int = 0,
                         distance_m: tuple[float, float] = (0.8, 1.0)):
    """A goal pose facing a wall 1.8-3.5 m away (at least 40 % of the goal view is
    wall: the homography needs a dominant plane) and starts ``distance_m`` from it."""
    spec = world.spec
    acc = oracle.accessible_grid(0.35)
    X, Y = spec.cell_centers()
    idx = np.flatnonzero(acc)
    for _ in range(500):
        k = int(rng.choice(idx))
        goal = (float(X.flat[k]), float(Y.flat[k]), float(rng.uniform(-math.pi, math.pi)))
        world.reset(goal)
        probe = SimRobot(world, 0).sonar()
        if probe.range_m is None or not (1.8 <= probe.range_m <= 3.5):
            continue
        # the homography law needs a dominant plane: a view that is mostly wall (posters, doors)
        if (oracle.pixel_labels() == 1).mean() < 0.4:
            continue
        # and texture to servo on
        if min_features and len(detect(SimRobot(world, 0).capture().image, feature_cfg)) < min_features:
            continue
        starts = []
        for _ in range(200):
            r, beta, delta = rng.uniform(*distance_m), rng.uniform(-0.7, 0.7), rng.uniform(-0.26, 0.26)
            sx = goal[0] - r * math.cos(goal[2] + beta)
            sy = goal[1] - r * math.sin(goal[2] + beta)
            rr, cc = spec.world_to_cell(np.linspace(sx, goal[0], 20), np.linspace(sy, goal[1], 20))
            if acc[rr, cc].all():
                starts.append((sx, sy, goal[2] + delta))
            if len(starts) == n_starts:
                return goal, starts
    raise DegenerateGeometryError("no goal pose with room behind it was found in this world")


def _fit(f_goal, image, feat_cfg, threshold_px: float, min_inliers: int):
    """Goal-to-current matches and their homography (inliers within
    ``threshold_px``, at least ``min_inliers``), or (.., .., None)."""
    f = detect(image, feat_cfg)
    pairs = match(f_goal, f, feat_cfg)
    a, b = f_goal.xy[pairs[:, 0]].astype(float), f.xy[pairs[:, 1]].astype(float)
    try:
        return a, b, estimate_homography(a, b, threshold_px=threshold_px, min_inliers=min_inliers)
    except DegenerateGeometryError:
        return a, b, None


def _wall_fit(a, b, fit, K, T_bc, T_goal, threshold_px: float, min_inliers: int):
    """``(fit, solution)`` of a wall plane among the matches that the floor's
    homography ``fit`` leaves out, or None. ``a``, ``b`` (N, 2): goal and
    current pixels; ``K`` (3, 3); ``T_bc``, ``T_goal`` (4, 4): base-from-
    camera now and at the goal."""
    rest = ~fit.inliers
    try:
        wall = estimate_homography(a[rest], b[rest], threshold_px=threshold_px, min_inliers=min_inliers)
        sols = decompose(wall.H, K=K, points_ref=a[rest][wall.inliers])
    except DegenerateGeometryError:
        return None
    if not sols:
        return None
    sol = select_planar_solution(sols, T_bc, T_goal)
    if is_floor_plane(sol, T_goal):
        return None
    inliers = np.zeros(len(a), bool)
    inliers[np.flatnonzero(rest)[wall.inliers]] = True
    return HomographyFit(wall.H, inliers, wall.rms_px), sol


def servo_robot_to_view(robot: SimRobot, goal_image: np.ndarray, cfg: RobotServoConfig, *, goal_pan: float = 0.0,
                        goal_tilt: float | None = None, on_step=None) -> dict:
    """Servo the robot to the pose where ``goal_image`` was taken (images
    only); ``goal_pan``/``goal_tilt`` are the head angles of the goal view."""
    goal_tilt = robot.camera_mount.tilt_rad if goal_tilt is None else goal_tilt
    if cfg.plane == "floor":
        return _servo_on_floor(robot, goal_image, cfg, goal_pan, goal_tilt, on_step)
    if cfg.plane != "wall":
        raise InvalidInputError(f"unknown servo plane {cfg.plane!r}; choose floor or wall")
    feat_cfg = cfg.features
    f_goal = detect(goal_image, feat_cfg)
    mount = robot.camera_mount
    T_goal = base_from_camera(mount.height_m, mount.forward_m, goal_tilt, goal_pan)
    K = robot.intrinsics.K
    pan_lim = min(abs(mount.pan_limits_rad[0]), abs(mount.pan_limits_rad[1]), math.radians(100))
    steer = UnicycleServo(cfg.gains, *robot.max_speed)
    f_goal_fallback = None
    failures = 0
    min_inliers = 10**9
    reason = "max iterations"
    it = 0
    est = np.zeros(3)
    for it in range(cfg.max_iterations):
        frame = robot.capture()
        T_bc = base_from_camera(mount.height_m, mount.forward_m, frame.tilt_rad, frame.pan_rad)
        try:
            a, b, fit = _fit(f_goal, frame.image, feat_cfg, cfg.fit_threshold_px, cfg.fit_min_inliers)
            if fit is None and cfg.fallback is not None:
                # ORB finds no consistent plane on this frame: try SIFT (slower, more robust)
                if f_goal_fallback is None:
                    f_goal_fallback = detect(goal_image, cfg.fallback)
                a, b, fit = _fit(f_goal_fallback, frame.image, cfg.fallback, cfg.fit_threshold_px, cfg.fit_min_inliers)
            if fit is None:
                raise DegenerateGeometryError("too few consistent matches with the goal view")
            sols = decompose(fit.H, K=K, points_ref=a[fit.inliers])
            if not sols:
                raise DegenerateGeometryError("no decomposition puts the plane in front of the camera")
            failures = 0
        except DegenerateGeometryError:
            failures += 1
            if failures >= 5:
                reason = "lost the goal view's features"
                break
            robot.drive(0.0, 0.0, cfg.period_s)  # a bad frame: wait for the next
            continue
        # the robot moves on the floor: the planar-motion rule applies at every frame
        sol = select_planar_solution(sols, T_bc, T_goal)
        if cfg.prefer_wall and is_floor_plane(sol, T_goal):
            # the floor won the robust fit; the wall is the plane this loop servos on (the floor's tiled
            # texture repeats every 0.6-1.25 m, so its homography can lock onto the wrong tile): fit again on
            # the floor's outliers, and keep the floor only when no wall plane is among them
            wall = _wall_fit(a, b, fit, K, T_bc, T_goal, cfg.fit_threshold_px, cfg.fit_min_inliers)
            if wall is not None:
                fit, sol = wall
        min_inliers = min(min_inliers, fit.n_inliers)
        # the plane's distance from the goal camera: the camera height for the floor, which the robot knows;
        # the guessed wall distance otherwise (a floor homography's t/d scaled by the wall guess overstated
        # the motion up to 7 times and lost the goal)
        est = goal_pose_in_base(sol, mount.height_m if is_floor_plane(sol, T_goal) else cfg.d_goal_hat_m, T_bc, T_goal)
        disp = float(np.linalg.norm(a[fit.inliers] - b[fit.inliers], axis=1).mean())
        if _act(robot, steer, est, cfg, goal_pan, goal_tilt, pan_lim, on_step, still=disp < 1.0):
            reason = "converged"
            break
    robot.set_pan_tilt(goal_pan, goal_tilt)
    return {"iterations": it + 1, "stop_reason": reason, "min_inliers": int(min_inliers), "final_estimate": est.tolist()}


def _act(robot: SimRobot, steer: UnicycleServo, est: np.ndarray, cfg: RobotServoConfig, goal_pan: float,
         goal_tilt: float, pan_lim: float, on_step, still: bool = False) -> bool:
    """One servo period on the goal pose ``est`` (x m, y m, theta rad; base
    frame): True when converged (``est`` within the stop tolerances, the
    image ``still``, or the polar law at rest), else the polar law drives
    for ``period_s`` with the head turned along the goal view's heading."""
    if still or (math.hypot(est[0], est[1]) < cfg.stop_translation_m and abs(math.degrees(est[2])) < cfg.stop_rotation_deg):
        return True
    v, w = steer(est)
    if steer.done:
        return True
    # keep the camera looking along the goal's heading: the goal view's features (or floor) stay in view
    robot.set_pan_tilt(float(np.clip(est[2] + goal_pan, -pan_lim, pan_lim)), goal_tilt, wait=False)
    robot.drive(v, w, cfg.period_s, stop_on_bump=True)
    if on_step is not None:
        on_step()
    return False


def _servo_on_floor(robot: SimRobot, goal_image: np.ndarray, cfg: RobotServoConfig, goal_pan: float, goal_tilt: float,
                    on_step) -> dict:
    """The ``plane="floor"`` loop of :func:`servo_robot_to_view`: each frame's
    floor is registered against the goal view's; the goal base pose is
    ``G_c o P o G_g^-1`` (``P`` the goal camera's ground frame in the current
    one's, ``G = (forward_m, 0, pan)`` a camera's ground frame in its base
    frame) and drives the polar law; the head pans to look along the goal
    view's heading, so that both views keep seeing the same floor while the
    base turns (the visibility constraint of a ground robot)."""
    mount = robot.camera_mount
    robot.set_pan_tilt(goal_pan, goal_tilt)
    intr = robot.intrinsics
    matcher = FloorMatcher(BirdsEye(intr.K, intr.width, intr.height, mount.height_m, goal_tilt))
    goal_ground = np.array([mount.forward_m, 0.0, goal_pan])
    pan_lim = min(abs(mount.pan_limits_rad[0]), abs(mount.pan_limits_rad[1]), math.radians(100))
    steer = UnicycleServo(cfg.floor_gains, *robot.max_speed)
    failures, min_inliers, reason, est = 0, 10**9, "max iterations", np.zeros(3)
    have, odo_prev = False, robot.odometry()
    it = 0
    for it in range(cfg.max_iterations):
        frame = robot.capture()
        if have:
            # predict the goal in the new base frame from the wheel odometry since the last frame
            est = compose(inverse(relative(odo_prev, frame.odom_pose)), est)
        odo_prev = frame.odom_pose
        reg = matcher.register("goal", goal_image, frame.image)
        if not reg.ok:
            failures += 1
            if failures >= 5:
                reason = "lost the goal view's floor"
                break
            robot.drive(0.0, 0.0, cfg.period_s)  # a bad frame: wait for the next
            continue
        failures = 0
        min_inliers = min(min_inliers, reg.inliers)
        cur_ground = np.array([mount.forward_m, 0.0, frame.pan_rad])
        meas = compose(compose(cur_ground, reg.pose), inverse(goal_ground))
        # blend with the prediction: the base pitches as it accelerates, and a few tenths of a degree of
        # camera tilt move the top view's far floor by centimetres (an alpha filter on odometry)
        est = meas if not have else est + cfg.floor_blend * np.array([*(meas[:2] - est[:2]), wrap_angle(meas[2] - est[2])])
        have = True
        if _act(robot, steer, est, cfg, goal_pan, goal_tilt, pan_lim, on_step):
            reason = "converged"
            break
    robot.set_pan_tilt(goal_pan, goal_tilt)
    return {"iterations": it + 1, "stop_reason": reason, "min_inliers": int(min_inliers), "final_estimate": est.tolist()}


def eval_servo_robot(cfg: RobotServoConfig, progress=None) -> dict:
    """Run every goal/start pair; returns per-run results and the summary."""
    t0 = time.perf_counter()
    from visnav.sim.config import CameraConfig, RobotConfig  # noqa: PLC0415

    world = SimWorld(cfg.layout, cfg.seed, robot_config=RobotConfig(camera=CameraConfig(width=cfg.width, height=cfg.height)))
    oracle = Oracle(world)
    rng = np.random.default_rng([cfg.seed, 31])
    runs = []
    for g in range(cfg.goals):
        goal, starts = pick_goal_and_starts(world, oracle, rng, cfg.starts_per_goal, cfg.features, cfg.min_goal_features)
        world.reset(goal)
        goal_robot = SimRobot(world, 0)
        goal_image = goal_robot.capture().image
        goal_true = oracle.robot_pose()
        for s, start in enumerate(starts):
            world.reset(start)
            robot = SimRobot(world, int(rng.integers(1 << 30)))
            start_true = oracle.robot_pose()
            path = [start_true[:2].tolist()]
            res = servo_robot_to_view(robot, goal_image, cfg, on_step=lambda: path.append(oracle.robot_pose()[:2].tolist()))
            err = relative(goal_true, oracle.robot_pose())
            res |= {
                "goal": g,
                "start_distance_m": float(np.linalg.norm(start_true[:2] - goal_true[:2])),
                "start_heading_error_deg": float(abs(math.degrees(relative(goal_true, start_true)[2]))),
                "translational_error_mm": float(np.linalg.norm(err[:2]) * 1000),
                "rotational_error_deg": float(abs(math.degrees(err[2]))),
                "sim_time_s": world.time,
                "goal_pose": goal_true.tolist(),
                "start_pose": start_true.tolist(),
                "final_pose": oracle.robot_pose().tolist(),
                "path": path,
            }
            res["success"] = bool(res["translational_error_mm"] <= 100 and res["rotational_error_deg"] <= 10)
            runs.append(res)
            if progress:
                progress(f"goal {g} start {s}: {res['start_distance_m'] * 100:.0f} cm away -> {res['translational_error_mm']:.1f} mm, "
                         f"{res['rotational_error_deg']:.2f} deg ({res['stop_reason']}, {res['iterations']} it.)")
    spec = world.spec
    world.close()
    t_err = [r["translational_error_mm"] for r in runs]
    r_err = [r["rotational_error_deg"] for r in runs]
    return {
        "runs": runs,
        "success_rate": float(np.mean([r["success"] for r in runs])),
        "translational_error_mm_median": float(np.median(t_err)),
        "rotational_error_deg_median": float(np.median(r_err)),
        "success_rule": "within 100 mm and 10 degrees of the goal pose",
        "plane": cfg.plane,
        "wall_time_s": time.perf_counter() - t0,
        "_spec": spec,
    }


def plot_robot_runs(result: dict, path, title: str = "") -> None:
    """Floor map with every servo run: start, path, end, goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from visnav.experiments.figures import draw_floor_map  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(8, 7))
    draw_floor_map(result["_spec"], ax)
    for r in result["runs"]:
        P = np.array(r["path"])
        col = "#2ca02c" if r["success"] else "#d62728"
        ax.plot(P[:, 0], P[:, 1], "-", color=col, lw=1.2)
        gx, gy, gth = r["goal_pose"]
        ax.arrow(gx, gy, 0.3 * math.cos(gth), 0.3 * math.sin(gth), width=0.02, color="k", length_includes_head=True)
        ax.plot(*r["start_pose"][:2], "o", color=col, ms=4)
    ax.set_title(f"unicycle servo, {title or 'homography'}: {sum(r['success'] for r in result['runs'])}/{len(result['runs'])} within "
                 "100 mm and 10 deg (green)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
