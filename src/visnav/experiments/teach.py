"""The teach run: drive a route through a world and build the image database.

This is the classical human-guided teach phase that the thesis's exploration
(Ch. 3) replaces. The "teacher" plans a route on the oracle's floor map and
steers the robot along it with ground truth, as a person with a joystick
would; the robot itself only records what it senses. At the start and then
every ``view_spacing_m`` of travel (or ``view_turn_deg`` of turning) the
robot stops and stores a front view (pan 0) and a rear view (pan pi) with its
odometry pose ``P_k = (x, y, theta)`` in the frame F of its initial pose
(Sect. 2.2.1; front and rear views as in Sect. 3.3).

Outputs in the report folder: ``memory.sqlite`` (the image database),
``map.png`` (floor map, true route, odometry route, camera poses),
``views.png`` (mosaic of the views), ``summary.json`` and ``truth.json``
(ground truth for scoring: the true planar camera pose of every view and the
driven trajectory; no algorithm reads it).

When the route is driven, the stored poses are loop-closed as the explorer
leaves its memory (:func:`~visnav.memory.posegraph.close_loops`): a teach
route passes places more than once, and its odometry has drifted between the
passes, while the floor check of the localization places a query's nearest
view through the stored poses (views truly within 2.5 m of each other
disagreed by 0.14-0.51 m at the 90th percentile on thirteen sim worlds,
0.03-0.11 m after). The odometry's poses stay in the store;
``loop_closure=None`` keeps them as the stored poses.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from visnav.control.follow import FollowerGains, follow_command, heading_error, lookahead_point
from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.experiments.figures import draw_floor_map, save_mosaic
from visnav.geometry.pose import apply, compose, relative, wrap_angle
from visnav.memory.experience import VisualExperience, join_route_graph
from visnav.memory.posegraph import PoseGraphConfig, close_loops
from visnav.memory.store import ImageDatabase
from visnav.planning.grid import spread_route
from visnav.sim.config import RobotConfig, WorldOptions, config_to_dict
from visnav.sim.layouts import GRID_RESOLUTION
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = ["TeachConfig", "plan_teach_route", "run_teach"]


@dataclass(frozen=True)
class TeachConfig:
    """Parameters of the teach run (the demo's defaults); ``loop_closure``:
    the pose graph that corrects the stored poses when the route is driven
    (None: the odometry's poses stay the stored ones)."""

    layout: str = "lab-cluttered"
    seed: int = 0
    robot_seed: int = 1
    waypoints: int = 7
    clearance_m: float = 0.33
    view_spacing_m: float = 0.6
    view_turn_deg: float = 40.0
    #: the teacher's waypoint follower (visnav.control.follow): on the spot above 35 deg
    follow: FollowerGains = FollowerGains(turn_in_place_deg=35.0, approach_gain=0.6)
    lookahead_m: float = 0.35
    max_sim_time_s: float = 900.0
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)
    loop_closure: PoseGraphConfig | None = field(default_factory=PoseGraphConfig)


def _planning_grid(oracle: Oracle, clearance: float) -> np.ndarray:
    free = oracle.spec.free_mask()
    ok = ndimage.distance_transform_edt(free) * GRID_RESOLUTION > clearance
    lab, _ = ndimage.label(ok, structure=np.ones((3, 3)))
    r, c = oracle.spec.world_to_cell(*oracle.robot_pose()[:2])
    if lab[r, c] == 0:
        # the start itself is tighter than the clearance: use the nearest component
        _, (ri, ci) = ndimage.distance_transform_edt(lab == 0, return_indices=True)
        r, c = ri[r, c], ci[r, c]
    return lab == lab[r, c]


def plan_teach_route(oracle: Oracle, n_waypoints: int, clearance_m: float, rng: np.random.Generator) -> np.ndarray:
    """A scripted route through the world that visits spread-out places
    (:func:`visnav.planning.spread_route` on the oracle's floor with
    ``clearance_m``, shortcuts keeping 8 cm more, since the follower cuts
    corners). Returns world (x, y) points (M, 2) from the robot; raises
    NoPathError when no free floor with that clearance joins the robot."""
    spec = oracle.spec
    ok = _planning_grid(oracle, clearance_m)
    ok_wide = ok & (ndimage.distance_transform_edt(spec.free_mask()) * GRID_RESOLUTION > clearance_m + 0.08)
    X, Y = spec.cell_centers()
    return spread_route(ok, ok_wide, X, Y, spec.world_to_cell, GRID_RESOLUTION, oracle.robot_pose()[:2], n_waypoints,
                        rng)


def _capture_place(robot: SimRobot, place: int, on_capture=None) -> list[dict]:
    """Front and rear views at the current stop (pan 0 and pan pi).

    ``on_capture()`` is called right after each capture (the experiment
    records the true camera pose there)."""
    out = []
    tilt = robot.camera_mount.tilt_rad
    for facing, pan in (("front", 0.0), ("rear", math.pi)):
        robot.set_pan_tilt(pan, tilt)
        f = robot.capture()
        if on_capture is not None:
            on_capture()
        out.append({"image": f.image, "odom_pose": f.odom_pose, "pan_rad": f.pan_rad, "tilt_rad": f.tilt_rad,
                    "timestamp_s": f.timestamp_s, "place": place, "facing": facing})
    robot.set_pan_tilt(0.0, tilt)
    return out


@dataclass
class _Drive:
    """What driving the route gave: places stored, bumps, route points skipped,
    the last route point aimed at, and the true, odometry and camera tracks."""

    place: int
    bumps: int
    skipped: int
    target: int
    truth_track: list
    odom_track: list
    camera_truth: list
    base_truth: list


def _drive_route(robot: SimRobot, world: SimWorld, oracle: Oracle, route: np.ndarray, cfg: TeachConfig,
                 db: ImageDatabase, say) -> _Drive:
    """The teacher drives ``route`` by the true pose (pure pursuit with the
    shared follower), storing a place (front and rear view) every
    ``view_spacing_m`` or ``view_turn_deg``; a bump skips a route point."""
    truth_track, odom_track, camera_truth, base_truth = [oracle.robot_pose()], [robot.odometry()], [], []

    def record():
        camera_truth.append(oracle.camera_pose_2d().tolist())
        base_truth.append(oracle.robot_pose().tolist())

    db.add_views(_capture_place(robot, 0, record))
    place = 1
    last_view_odom = robot.odometry()
    bumps = 0
    skipped = 0
    target = 1
    vmax, wmax = robot.max_speed
    while target < len(route) and world.time < cfg.max_sim_time_s:
        pose = oracle.robot_pose()
        # pure pursuit on the polyline: aim at the lookahead point
        goal = route[target]
        dist = float(np.linalg.norm(goal - pose[:2]))
        if dist < 0.12:
            target += 1
            continue
        aim = lookahead_point(pose[:2], goal, cfg.lookahead_m, target == len(route) - 1)
        v, omega, turning = follow_command(heading_error(pose, aim), dist, cfg.follow, (vmax, wmax))
        rep = robot.drive(v, omega, 0.2 if turning else 0.25)
        if rep.bumped:
            # the teacher backs off and gives up on this route point
            bumps += 1
            skipped += 1
            robot.drive(-0.15, 0.0, 1.0, stop_on_bump=False)
            target += 1
        truth_track.append(oracle.robot_pose())
        odom_track.append(robot.odometry())
        od = robot.odometry()
        moved = float(np.linalg.norm(od[:2] - last_view_odom[:2]))
        turned = abs(float(wrap_angle(od[2] - last_view_odom[2])))
        if moved >= cfg.view_spacing_m or turned >= math.radians(cfg.view_turn_deg):
            db.add_views(_capture_place(robot, place, record))
            last_view_odom = robot.odometry()
            place += 1
            if place % 5 == 0:
                say(f"{place} places, {2 * place} views, sim time {world.time:.0f} s")
    db.add_views(_capture_place(robot, place, record))
    place += 1

    return _Drive(place, bumps, skipped, target, truth_track, odom_track, camera_truth, base_truth)


def _finish_memory(path: Path, cfg: TeachConfig, n_views: int, say) -> dict | None:
    """Loop-close the stored poses (unless ``cfg.loop_closure`` is None), store
    the route graph and build the retrieval index; returns the loop report."""
    loop_report = None
    with VisualExperience.open(path) as exp:
        if cfg.loop_closure is not None and n_views > 1:
            say("closing the loops of the stored poses")
            _, rep = close_loops(exp, cfg.loop_closure)
            loop_report = rep.to_dict()
        join_route_graph(exp)  # the route as driven, so that the memory can be navigated
        if n_views:
            say("building the retrieval index (appearance models, visual words)")
            exp.build_index()
    return loop_report


def run_teach(cfg: TeachConfig, out_dir: str | Path, *, progress: bool = True) -> dict:
    """Drive the teach route, save the image database and the report.

    Returns the summary dict (also written to ``summary.json``).
    """
    t_wall = time.perf_counter()
    out = prepare_out_dir(out_dir)
    say = Progress("teach", progress)
    say(f"building world {cfg.layout} seed {cfg.seed}")
    world = SimWorld(cfg.layout, cfg.seed, cfg.options, robot_config=cfg.robot)
    oracle = Oracle(world)
    robot = SimRobot(world, cfg.robot_seed)
    rng = np.random.default_rng([cfg.seed, cfg.robot_seed, 5])
    route = plan_teach_route(oracle, cfg.waypoints, cfg.clearance_m, rng)
    route_len = float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())
    say(f"route of {len(route)} points, {route_len:.1f} m; driving")

    world_from_F = oracle.robot_pose()  # frame F = initial base pose (for scoring only)
    db = ImageDatabase.create(
        out / "memory.sqlite",
        intrinsics=robot.intrinsics,
        metadata={"layout": cfg.layout, "seed": cfg.seed, "camera_height_m": robot.camera_mount.height_m,
                  "camera_tilt_rad": robot.camera_mount.tilt_rad, "camera_forward_m": robot.camera_mount.forward_m,
                  "source": "teach route"},
        overwrite=True,
    )
    drive = _drive_route(robot, world, oracle, route, cfg, db, say)
    place, bumps, skipped, target = drive.place, drive.bumps, drive.skipped, drive.target
    truth_track, odom_track, camera_truth = drive.truth_track, drive.odom_track, drive.camera_truth

    truth = np.array(truth_track)
    odom = np.array(odom_track)
    truth_in_F = np.array([relative(world_from_F, p) for p in truth])
    drift = np.linalg.norm(truth_in_F[:, :2] - odom[:, :2], axis=1)
    driven = float(np.linalg.norm(np.diff(truth[:, :2], axis=0), axis=1).sum())
    heading_err = np.abs(wrap_angle(truth_in_F[:, 2] - odom[:, 2]))

    stored = list(db.views())
    _plot_map(oracle, route, truth, odom, world_from_F, stored, out / "map.png")
    pick = stored if len(stored) <= 24 else [stored[i] for i in np.linspace(0, len(stored) - 1, 24).astype(int)]
    save_mosaic([v.image for v in pick], [f"#{v.id} place {v.place} {v.facing}" for v in pick], out / "views.png")
    db.close()
    loop_report = _finish_memory(out / "memory.sqlite", cfg, len(stored), say)

    summary = {
        "stage": "teach",
        "world": {"layout": cfg.layout, "seed": cfg.seed, "floor_area_m2": world.spec.floor_area_m2,
                  "options": config_to_dict(cfg.options)},
        "views": len(stored),
        "places": place,
        "route_planned_m": route_len,
        "path_length_m": driven,
        "reached_end": bool(target >= len(route) and skipped == 0),
        "route_points_skipped": skipped,
        "bumper_contacts": bumps,
        "odometry_drift_final_m": float(drift[-1]),
        "odometry_drift_max_m": float(drift.max()),
        "odometry_drift_fraction": float(drift[-1] / max(driven, 1e-9)),
        "odometry_heading_error_final_deg": float(np.degrees(heading_err[-1])),
        "loop_closure": loop_report,
        "sim_time_s": world.time,
        "wall_time_s": time.perf_counter() - t_wall,
        "files": {"memory": "memory.sqlite", "map": "map.png", "views": "views.png"},
        "seeds": {"world": cfg.seed, "robot": cfg.robot_seed},
        "config": config_to_dict(cfg),
        "versions": versions(),
    }
    write_json(out / "summary.json", summary)
    # ground truth for scoring only (never read by an algorithm): planar camera pose of every view, in id order
    write_json(out / "truth.json", {"frame": "world", "world_from_F": world_from_F.tolist(),
                                    "view_camera_pose": camera_truth, "view_base_pose": drive.base_truth,
                                    "trajectory": truth.tolist()})
    world.close()
    say(f"{len(stored)} views in {out / 'memory.sqlite'}; odometry drift {drift[-1]:.3f} m over {driven:.1f} m")
    return summary


def _plot_map(oracle, route, truth, odom, world_from_F, stored, path) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(8, 7))
    draw_floor_map(oracle.spec, ax)
    ax.plot(route[:, 0], route[:, 1], ":", color="#999999", lw=1, label="planned route")
    ax.plot(truth[:, 0], truth[:, 1], "-", color="#1f77b4", lw=1.6, label="driven (ground truth)")
    odom_w = apply(world_from_F, odom[:, :2])
    ax.plot(odom_w[:, 0], odom_w[:, 1], "-", color="#ff7f0e", lw=1.0, label="odometry (frame F drawn at start)")
    for v in stored:
        p = compose(world_from_F, v.odom_pose)
        heading = p[2] + v.pan_rad
        ax.arrow(p[0], p[1], 0.25 * math.cos(heading), 0.25 * math.sin(heading), width=0.015,
                 color="#2ca02c" if v.facing == "front" else "#d62728", length_includes_head=True)
    ax.plot([], [], color="#2ca02c", lw=3, label="front view (odometry pose)")
    ax.plot([], [], color="#d62728", lw=3, label="rear view")
    ax.plot(*truth[0, :2], "k^", ms=9, label="start")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    ax.set_title(f"teach route: {oracle.spec.layout} seed {oracle.spec.seed}, {len(stored)} views")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
