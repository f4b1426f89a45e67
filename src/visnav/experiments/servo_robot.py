"""The differential-drive servo on the MuJoCo robot
(:func:`visnav.navigation.view_servo.servo_robot_to_view`), scored.

A goal view is taken at a pose facing a wall 1.8-3.5 m away; the robot is
put 80-100 cm away (behind the goal within +-40 degrees of its axis,
heading within +-15 degrees) and servos back from images only, on the floor
or the wall plane (``RobotServoConfig.servo.plane``). The oracle scores the
final pose.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from visnav.errors import DegenerateGeometryError
from visnav.geometry.pose import relative
from visnav.navigation.view_servo import ViewServoConfig, servo_robot_to_view
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld
from visnav.vision.features import FeatureConfig, detect

__all__ = ["RobotServoConfig", "servo_robot_to_view", "eval_servo_robot", "pick_goal_and_starts"]


@dataclass(frozen=True)
class RobotServoConfig:
    """The robot servo experiment: ``goals`` goal views in one world, each
    approached from ``starts_per_goal`` starts, at ``width`` x ``height``."""

    layout: str = "lab-open"
    seed: int = 0
    goals: int = 3
    starts_per_goal: int = 3
    width: int = 640
    height: int = 480
    min_goal_features: int = 400
    servo: ViewServoConfig = field(default_factory=ViewServoConfig)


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


def eval_servo_robot(cfg: RobotServoConfig, progress=None) -> dict:
    """Run every goal/start pair; returns per-run results and the summary."""
    t0 = time.perf_counter()
    from visnav.sim.config import CameraConfig, RobotConfig  # noqa: PLC0415

    world = SimWorld(cfg.layout, cfg.seed, robot_config=RobotConfig(camera=CameraConfig(width=cfg.width, height=cfg.height)))
    oracle = Oracle(world)
    rng = np.random.default_rng([cfg.seed, 31])
    runs = []
    for g in range(cfg.goals):
        goal, starts = pick_goal_and_starts(world, oracle, rng, cfg.starts_per_goal, cfg.servo.features, cfg.min_goal_features)
        world.reset(goal)
        goal_robot = SimRobot(world, 0)
        goal_image = goal_robot.capture().image
        goal_true = oracle.robot_pose()
        for s, start in enumerate(starts):
            world.reset(start)
            robot = SimRobot(world, int(rng.integers(1 << 30)))
            start_true = oracle.robot_pose()
            path = [start_true[:2].tolist()]
            res = servo_robot_to_view(robot, goal_image, cfg.servo, on_step=lambda: path.append(oracle.robot_pose()[:2].tolist()))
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
        "plane": cfg.servo.plane,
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
