"""The robot's potential field (:mod:`visnav.navigation.base_path`) against
the plain wall servo, from starts where the goal view's features can leave
the image: first on the robot's kinematics (the unicycle with its head,
exact geometry, ``kinematic`` random starts), then on the MuJoCo robot from
images.

*Kinematic set.* A wall ``U(1.8, 3.5)`` m ahead of the goal camera carries
a target of four points, the corners of the goal image's box from 20 % to
80 % of the width and 20 % to 40 % of the height. A start is 0.5-1.5 m
from the goal, at a bearing up to 100 deg off the goal's back axis and a
heading up to 57 deg off the goal's, with the head along the goal's heading
and the target at least 10 px inside its image. It runs twice: with the head
where the plain rule puts it after every period (``k_pan = 1 / period``),
and with a head that follows with a time constant of ``slow_head_s``.

A goal view faces a wall (:func:`visnav.experiments.servo_robot.pick_goal_and_starts`'s
rule). Its *target* is the goal image's ORB features on the wall at least
the band (``BasePathConfig.band`` of the width) inside the image, placed in
the world by the oracle's ray cast. Starts are ``distance_m`` from the goal,
at a bearing up to ``bearing_deg`` off the goal's back axis and a heading
up to ``heading_deg`` off the goal's, with a free straight line to the goal
and the whole target at least 10 px inside the start image. From each start
the robot servos twice, with the plain wall servo and with
``ViewServoConfig.visibility``, from images only; after every period the
oracle projects the target into the true camera, which gives the share of
the target out of view and its least distance to the image border. The
final pose is scored as :mod:`visnav.experiments.servo_robot` scores it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from visnav.control.unicycle import base_from_camera
from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.experiments.common import Progress, check_world
from visnav.experiments.servo_robot import pick_goal_and_starts
from visnav.geometry.pose import inverse, relative
from visnav.navigation.base_path import BasePathConfig, MountGeometry, camera_in_goal, plan_base_path
from visnav.navigation.view_servo import ViewServoConfig, servo_robot_to_view
from visnav.planning.camera_path import project_points
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld
from visnav.vision.features import detect

__all__ = ["VisibilityServoConfig", "eval_servo_visibility", "kinematic_comparison", "plot_servo_visibility"]


@dataclass(frozen=True)
class VisibilityServoConfig:
    """``goals`` goal views in one world, ``starts_per_goal`` starts each
    (module docs), at ``width`` x ``height`` (the wall loop's ORB settings
    are those of :mod:`visnav.experiments.servo_robot`, at 640 x 480)."""

    layout: str = "lab-open"
    seed: int = 0
    goals: int = 6
    starts_per_goal: int = 3
    distance_m: tuple[float, float] = (0.6, 1.2)
    bearing_deg: float = 100.0
    heading_deg: float = 60.0
    min_goal_features: int = 400
    kinematic: int = 200
    kinematic_seed: int = 0
    slow_head_s: float = 0.5
    width: int = 640
    height: int = 480
    servo: ViewServoConfig = field(default_factory=lambda: ViewServoConfig(plane="wall"))

    def validate(self) -> None:
        lo, hi = self.distance_m
        if not (self.goals >= 0 and self.kinematic >= 0 and self.slow_head_s > 0 and self.starts_per_goal >= 1 and 0.2 <= lo <= hi <= 3.0
                and 0 <= self.bearing_deg <= 170 and 0 <= self.heading_deg <= 90):
            raise InvalidInputError("goals and kinematic >= 0, starts_per_goal >= 1, distances in 0.2-3 m, bearing <= 170 deg and "
                                    "heading <= 90 deg are needed")
        if self.servo.plane != "wall":
            raise InvalidInputError("the visibility comparison servos on the wall plane")
        if self.goals:
            check_world(self.layout, self.seed)


def _kinematic_case(rng: np.random.Generator, K: np.ndarray, size, mount: MountGeometry):
    """One start of the kinematic set (module docs): (state (4,), target (4, 3) in the goal camera's frame)."""
    W, H = size
    T = base_from_camera(mount.height_m, mount.forward_m, mount.tilt_rad, 0.0)
    while True:
        dw = rng.uniform(1.8, 3.5)
        P = []
        for u in (0.2 * W, 0.8 * W):
            for v in (0.2 * H, 0.4 * H):
                ray = T[:3, :3] @ np.linalg.solve(K, [u, v, 1.0])
                X = T[:3, 3] + (mount.forward_m + dw - T[:3, 3][0]) / ray[0] * ray
                P.append((np.linalg.inv(T) @ np.r_[X, 1.0])[:3])
        P = np.array(P)
        r, b, th = rng.uniform(0.5, 1.5), math.pi + rng.uniform(-1.75, 1.75), rng.uniform(-1.0, 1.0)
        g = inverse(np.array([r * math.cos(b), r * math.sin(b), th]))
        s0 = np.array([*g, g[2]])
        px, Z = project_points(camera_in_goal(s0, mount), P, K)
        if (Z > 0).all() and px[:, 0].min() >= 10 and px[:, 0].max() <= W - 10 and px[:, 1].min() >= 10 \
                and px[:, 1].max() <= H - 10:
            return s0, P


def kinematic_comparison(count: int, seed: int, path_cfg: BasePathConfig | None = None, *, size=(320, 240),
                         hfov_deg: float = 60.0, progress=None) -> dict:
    """The kinematic set (module docs): ``count`` starts, each planned with
    the plain servo and with the potential field
    (:func:`~visnav.navigation.base_path.plan_base_path`); per mode the runs
    that converged, that had a target point out of view, the least border
    distance and the base's path length; ``example`` the first start where
    the plain servo lost the target, both paths' pixels (for the figure)."""
    path_cfg = path_cfg or BasePathConfig()
    W, H = size
    f = W / (2 * math.tan(math.radians(hfov_deg) / 2))
    K = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])
    mount = MountGeometry()
    rng = np.random.default_rng([seed, 53])
    rows, example = [], None
    for i in range(count):
        s0, P = _kinematic_case(rng, K, size, mount)
        a = plan_base_path(s0, P, K, size, mount, replace(path_cfg, repulsion=False))
        b = plan_base_path(s0, P, K, size, mount, path_cfg)
        rows.append((a.converged, a.min_border_px, a.length_m, b.converged, b.min_border_px, b.length_m))
        if example is None and a.min_border_px <= 0:
            example = {"plain": a.pixels.tolist(), "potential": b.pixels.tolist(), "size": list(size)}
        if progress and (i + 1) % 50 == 0:
            progress(f"kinematic set: {i + 1}/{count} starts")
    R = np.array(rows, float).reshape(-1, 6)
    table = {}
    for k, mode in enumerate(("plain", "potential")):
        c, bd, ln = R[:, 3 * k], R[:, 3 * k + 1], R[:, 3 * k + 2]
        table[mode] = {"converged": int(c.sum()), "left_view": int((bd <= 0).sum()),
                       "min_border_px_median": float(np.median(bd)), "min_border_px_min": float(bd.min()),
                       "path_length_m_median": float(np.median(ln))}
    plain_out = R[:, 1] <= 0
    table["potential_where_plain_left_view"] = {
        "starts": int(plain_out.sum()), "converged": int(R[plain_out, 3].sum()),
        "left_view": int((R[plain_out, 4] <= 0).sum()),
        "path_length_ratio_median": float(np.median(R[plain_out, 5] / R[plain_out, 2])) if plain_out.any() else None}
    return {"starts": count, "seed": seed, "table": table, "example": example}


def _target(world: SimWorld, oracle: Oracle, image: np.ndarray, cfg: VisibilityServoConfig) -> np.ndarray:
    """The goal view's target (module docs): (N, 3) world points (m)."""
    f = detect(image, cfg.servo.features)
    h, w = image.shape[:2]
    band = cfg.servo.visibility_path.band_px(w)
    labels = oracle.pixel_labels()
    T = oracle.world_from_camera()
    Kinv = np.linalg.inv(SimRobot(world, 0).intrinsics.K)
    pts = []
    for u, v in f.xy:
        if not (band <= u <= w - band and band <= v <= h - band) or labels[int(v), int(u)] != 1:
            continue
        ray = T[:3, :3] @ (Kinv @ np.array([u, v, 1.0]))
        dist = oracle.ray_cast(T[:3, 3], ray)
        if dist is not None:
            pts.append(T[:3, 3] + dist * ray / np.linalg.norm(ray))
    return np.array(pts).reshape(-1, 3)


def _seen(oracle: Oracle, K: np.ndarray, size, P: np.ndarray) -> tuple[float, float]:
    """(share of the target out of view, least border distance of the ones in view (px)) from the true camera."""
    Tc = oracle.camera_from_world()
    Xc = P @ Tc[:3, :3].T + Tc[:3, 3]
    W, H = size
    Z = Xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * Xc[:, 0] / Z + K[0, 2]
        v = K[1, 1] * Xc[:, 1] / Z + K[1, 2]
    border = np.where(Z > 0, np.minimum.reduce([u, W - u, v, H - v]), -np.inf)
    return float(np.mean(border <= 0)), float(np.min(border))


def _starts(world, oracle, rng, goal, P, K, size, cfg: VisibilityServoConfig):
    acc = oracle.accessible_grid(0.35)
    spec = world.spec
    out = []
    for _ in range(400):
        r = rng.uniform(*cfg.distance_m)
        beta = math.radians(rng.uniform(-cfg.bearing_deg, cfg.bearing_deg))
        sx, sy = goal[0] - r * math.cos(goal[2] + beta), goal[1] - r * math.sin(goal[2] + beta)
        rr, cc = spec.world_to_cell(np.linspace(sx, goal[0], 25), np.linspace(sy, goal[1], 25))
        inside = (rr >= 0) & (rr < acc.shape[0]) & (cc >= 0) & (cc < acc.shape[1])
        if not inside.all() or not acc[rr, cc].all():
            continue
        start = (sx, sy, goal[2] + math.radians(rng.uniform(-cfg.heading_deg, cfg.heading_deg)))
        world.reset(start)
        # the plain servo's rule turns the head along the goal's heading; the start sees the target that way
        SimRobot(world, 0).set_pan_tilt(float(relative(start, goal)[2]), SimRobot(world, 0).camera_mount.tilt_rad)
        share, border = _seen(oracle, K, size, P)
        if share == 0 and border >= 10:
            out.append(start)
        if len(out) == cfg.starts_per_goal:
            break
    return out


def eval_servo_visibility(cfg: VisibilityServoConfig, progress: bool = True) -> dict:
    """Every goal and start with both servos (module docs): per-run results
    and a summary per mode."""
    cfg.validate()
    t0 = time.perf_counter()
    say = Progress("eval servo-visibility", enabled=progress)
    kin = None
    if cfg.kinematic:
        fast = cfg.servo.visibility_path
        kin = {"fast_head": kinematic_comparison(cfg.kinematic, cfg.kinematic_seed, fast, progress=say),
               "slow_head": kinematic_comparison(cfg.kinematic, cfg.kinematic_seed,
                                                 replace(fast, k_pan=1.0 / cfg.slow_head_s), progress=say),
               "slow_head_s": cfg.slow_head_s}
    from visnav.sim.config import CameraConfig, RobotConfig  # noqa: PLC0415

    world = SimWorld(cfg.layout, cfg.seed, robot_config=RobotConfig(camera=CameraConfig(width=cfg.width, height=cfg.height)))
    oracle = Oracle(world)
    rng = np.random.default_rng([cfg.seed, 47])
    modes = {"plain": replace(cfg.servo, visibility=False), "potential": replace(cfg.servo, visibility=True)}
    runs = []
    for g in range(cfg.goals):
        P = np.zeros((0, 3))
        for _ in range(50):
            try:
                goal, _ = pick_goal_and_starts(world, oracle, rng, 1, cfg.servo.features, cfg.min_goal_features)
            except DegenerateGeometryError:
                continue
            world.reset(goal)
            probe = SimRobot(world, 0)
            image = probe.capture().image
            P = _target(world, oracle, image, cfg)
            K, size = probe.intrinsics.K, (probe.intrinsics.width, probe.intrinsics.height)
            starts = _starts(world, oracle, rng, goal, P, K, size, cfg) if len(P) >= 12 else []
            if starts:
                break
        else:
            raise DegenerateGeometryError("no goal view with a wall target and free starts was found in this world")
        world.reset(goal)
        goal_true = oracle.robot_pose()
        for s, start in enumerate(starts):
            seed = int(rng.integers(1 << 30))
            for mode, scfg in modes.items():
                world.reset(start)
                robot = SimRobot(world, seed)
                robot.set_pan_tilt(float(relative(start, goal)[2]), robot.camera_mount.tilt_rad)
                trace = [_seen(oracle, K, size, P)]
                res = servo_robot_to_view(robot, image, scfg, on_step=lambda: trace.append(_seen(oracle, K, size, P)))
                err = relative(goal_true, oracle.robot_pose())
                share = [t[0] for t in trace]
                res |= {
                    "goal": g, "start": s, "mode": mode, "target_points": len(P),
                    "start_distance_m": float(np.hypot(*(np.array(start[:2]) - goal_true[:2]))),
                    "max_share_out_of_view": float(max(share)),
                    "left_view": bool(max(share) > 0),
                    "min_border_px": float(min(t[1] for t in trace)),
                    "translational_error_mm": float(np.linalg.norm(err[:2]) * 1000),
                    "rotational_error_deg": float(abs(math.degrees(err[2]))),
                    "start_pose": list(start), "goal_pose": goal_true.tolist(),
                }
                res["success"] = bool(res["translational_error_mm"] <= 100 and res["rotational_error_deg"] <= 10)
                runs.append(res)
                say(f"goal {g} start {s} {mode}: {res['translational_error_mm']:.0f} mm, "
                    f"{res['rotational_error_deg']:.1f} deg, {100 * res['max_share_out_of_view']:.0f} % of the target "
                    f"out of view at most ({res['stop_reason']})")
    world.close()
    summary = {}
    for mode in modes:
        rs = [r for r in runs if r["mode"] == mode]
        ok = [r for r in rs if r["success"]]
        if not rs:
            continue
        summary[mode] = {
            "runs": len(rs),
            "success": len(ok),
            "left_view": sum(r["left_view"] for r in rs),
            "max_share_out_of_view_median": float(np.median([r["max_share_out_of_view"] for r in rs])),
            "min_border_px_median": float(np.median([r["min_border_px"] for r in rs])),
            "translational_error_mm_median": float(np.median([r["translational_error_mm"] for r in ok])) if ok else None,
            "rotational_error_deg_median": float(np.median([r["rotational_error_deg"] for r in ok])) if ok else None,
            "iterations_median": float(np.median([r["iterations"] for r in rs])),
        }
    plain_out = {(r["goal"], r["start"]) for r in runs if r["mode"] == "plain" and r["left_view"]}
    on_those = [r for r in runs if r["mode"] == "potential" and (r["goal"], r["start"]) in plain_out]
    return {
        "kinematic": kin,
        "runs": runs,
        "summary": summary,
        "starts_where_plain_left_view": len(plain_out),
        "potential_on_those": {"success": sum(r["success"] for r in on_those),
                               "left_view": sum(r["left_view"] for r in on_those)},
        "success_rule": "within 100 mm and 10 degrees of the goal pose",
        "wall_time_s": time.perf_counter() - t0,
    }


def plot_servo_visibility(result: dict, path) -> None:
    """Left: the kinematic example's image trajectories of the target's four
    points, plain and with the potential field, in the image frame. Right:
    on the MuJoCo robot, each start's largest share of the target out of
    view, plain against the potential field."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    ax = axes[0]
    ex = ((result.get("kinematic") or {}).get("slow_head") or {}).get("example")
    if ex:
        W, H = ex["size"]
        ax.add_patch(plt.Rectangle((0, 0), W, H, fill=False, lw=1.5, color="k"))
        for mode, col in (("plain", "#d62728"), ("potential", "#1f77b4")):
            px = np.array(ex[mode])
            for j in range(px.shape[1]):
                ax.plot(px[:, j, 0], px[:, j, 1], "-", color=col, lw=1.2, label=mode if j == 0 else None)
            ax.plot(px[-1, :, 0], px[-1, :, 1], "o", color=col, ms=4)
        ax.set_xlim(-0.3 * W, 1.3 * W)
        ax.set_ylim(1.3 * H, -0.3 * H)
        ax.set_aspect("equal")
        ax.legend(loc="lower right", fontsize=8)
    ax.set_title("robot kinematics, slow head: the target's image paths (box: the image)", fontsize=9)
    ax = axes[1]
    runs = result.get("runs") or []
    pairs = {}
    for r in runs:
        pairs.setdefault((r["goal"], r["start"]), {})[r["mode"]] = r
    keys = sorted(pairs)
    x = np.arange(len(keys))
    for off, mode, col in ((-0.2, "plain", "#d62728"), (0.2, "potential", "#1f77b4")):
        vals = [100 * pairs[k][mode]["max_share_out_of_view"] if mode in pairs[k] else np.nan for k in keys]
        ok = [pairs[k].get(mode, {}).get("success", False) for k in keys]
        ax.bar(x + off, vals, width=0.4, color=col, label=mode)
        for xi, v, o in zip(x + off, vals, ok, strict=True):
            ax.text(xi, (0 if np.isnan(v) else v) + 2, "ok" if o else "x", ha="center", fontsize=7)
    ax.set_xticks(x, [f"{g}.{s}" for g, s in keys], fontsize=7)
    ax.set_xlabel("goal.start (ok: within 100 mm and 10 deg)")
    ax.set_ylabel("largest share of the target out of view (%)")
    ax.set_ylim(0, 115)
    ax.legend(fontsize=8)
    ax.set_title("MuJoCo robot, from images")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
