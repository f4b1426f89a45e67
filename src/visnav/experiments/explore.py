"""``visnav explore``: exploration of a sim world, scored against ground truth.

The explorer (:mod:`visnav.exploration.explorer`) gets a ``SimRobot`` and
a new memory; nothing else. This experiment wraps the robot to record the
true pose at every capture (for scoring only), then reports:

* ``coverage``: the fraction of the oracle's accessible floor (cells the
  robot's base fits on, reachable from its start) that the stored views saw
  -- a cell is seen when a floor pixel of a stored view, labelled floor by
  the oracle, falls in it;
* ``collisions``: bumper contacts; ``stalled``: the run ended (for any
  reason) with more than 5 % of the reachable floor unseen;
* ``floor_iou``: the IoU of both floor methods (geometric context and the
  thesis's template) against the oracle's floor on the stored views;
* path length, simulated and wall time, views, the stop reason.

The geometric-context classifier is trained on labelled views of training
worlds (:data:`TRAINING_WORLDS`, seeds 1000+) that no evaluation uses.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, TruthRecorder, prepare_out_dir, versions, write_json
from visnav.exploration.explorer import ExplorerConfig, explore
from visnav.geometry.ground import floor_points, horizon_row
from visnav.geometry.pose import apply, compose, inverse, relative, wrap_angle
from visnav.memory.experience import VisualExperience
from visnav.sim.config import RobotConfig, WorldOptions, config_to_dict
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld
from visnav.vision.floor import TemplateFloor, connected_to_bottom, floor_iou, train_geometric_context

__all__ = ["ExploreConfig", "run_explore", "TRAINING_WORLDS", "train_floor_classifier"]

TRAINING_WORLDS = tuple((layout, seed) for layout in ("lab-cluttered", "lab-open", "corridor") for seed in (1000, 1001))
_GC_CACHE: dict = {}


@dataclass(frozen=True)
class ExploreConfig:
    layout: str = "lab-cluttered"
    seed: int = 0
    robot_seed: int = 1
    method: str = "geometric-context"
    explorer: ExplorerConfig = field(default_factory=ExplorerConfig)
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)
    training_views_per_world: int = 30


def _label_views(world: SimWorld, oracle: Oracle, n: int, rng, pans=(0.0,)):
    g = oracle.accessible_grid(0.3)
    cells = np.argwhere(g)
    X, Y = world.spec.cell_centers()
    imgs, labs = [], []
    for _ in range(n):
        r, c = cells[rng.integers(len(cells))]
        world.place_robot((X[r, c], Y[r, c], rng.uniform(-math.pi, math.pi)), float(rng.choice(pans)))
        imgs.append(world.render("head"))
        lab = oracle.pixel_labels()
        gl = np.full(lab.shape, 255, np.uint8)
        gl[lab == 0] = 0
        gl[(lab == 1) | (lab == 2)] = 1
        gl[lab == 3] = 2
        labs.append(gl)
    return imgs, labs


def train_floor_classifier(robot_cfg: RobotConfig, views_per_world: int = 30, progress=None):
    """Geometric context trained on :data:`TRAINING_WORLDS` under three lighting presets."""
    key = (robot_cfg.camera, views_per_world)
    if key in _GC_CACHE:
        return _GC_CACHE[key]
    rng = np.random.default_rng(12345)
    imgs, labs = [], []
    for k, (layout, seed) in enumerate(TRAINING_WORLDS):
        if progress:
            progress(f"floor classifier: labelling views of training world {k + 1}/{len(TRAINING_WORLDS)} "
                     f"({layout} seed {seed})")
        w = SimWorld(layout, seed, robot_config=robot_cfg)
        oracle = Oracle(w)
        for light in ("normal", "dim", "warm"):
            w.set_lighting(light)  # renders as a world built with that preset, without building it again
            a, b = _label_views(w, oracle, max(1, views_per_world // 3), rng)
            imgs += a
            labs += b
        w.close()
    if progress:
        progress(f"training geometric context on {len(imgs)} labelled views of {len(TRAINING_WORLDS)} training worlds")
    from visnav.geometry.camera import intrinsics_from_hfov  # noqa: PLC0415

    cam = robot_cfg.camera
    Kc = intrinsics_from_hfov(cam.width, cam.height, math.radians(cam.hfov_deg)).K
    gc = train_geometric_context(imgs, labs, horizon_row(Kc, math.radians(cam.tilt_deg)))
    _GC_CACHE[key] = gc
    return gc


def _coverage(world: SimWorld, oracle: Oracle, truth_views: list[dict], K, h, tilt, start_xy) -> tuple[float, np.ndarray]:
    acc = oracle.accessible_grid()
    lab, _ = ndimage.label(acc)
    r0, c0 = world.spec.world_to_cell(*start_xy)
    if lab[r0, c0] == 0:
        _, (ri, ci) = ndimage.distance_transform_edt(lab == 0, return_indices=True)
        r0, c0 = ri[r0, c0], ci[r0, c0]
    reach = lab == lab[r0, c0]
    seen = np.zeros_like(reach)
    H, W = world.robot_config.camera.height, world.robot_config.camera.width
    vv, uu = np.mgrid[0:H:2, 0:W:2]
    px = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    pts, on_floor = floor_points(px, K, h, tilt)  # the same pixels, camera height and tilt for every view
    for tv in truth_views:
        world.place_robot(tv["base"], tv["pan"])
        labels = oracle.pixel_labels()[::2, ::2].ravel()
        ok = on_floor & (labels == 0)
        cam = np.asarray(tv["camera"])
        c, s = math.cos(cam[2]), math.sin(cam[2])
        wx = cam[0] + c * pts[ok, 0] - s * pts[ok, 1]
        wy = cam[1] + s * pts[ok, 0] + c * pts[ok, 1]
        r, cc = world.spec.world_to_cell(wx, wy)
        inside = (r >= 0) & (r < seen.shape[0]) & (cc >= 0) & (cc < seen.shape[1])
        seen[r[inside], cc[inside]] = True
    return float((seen & reach).sum() / max(reach.sum(), 1)), seen & reach


def _truth_of_views(exp: VisualExperience, robot: TruthRecorder) -> list[dict]:
    """The true base and camera pose of every stored view, from what the
    recorder noted at each capture (matched by time stamp and pan)."""
    out = []
    for vid in exp.view_ids:
        inf = exp.info(vid)
        rec = robot.captures.get((round(inf["timestamp_s"], 6), round(inf["pan_rad"], 3)))
        if rec is None:
            raise InvalidInputError(f"internal: no ground truth recorded for view {vid}")
        out.append({"id": vid, "pan": inf["pan_rad"], **rec})
    return out


def _floor_ious(world: SimWorld, oracle: Oracle, truth_views: list[dict], gc, template) -> tuple[list, list]:
    """Floor IoU of geometric context and of the template method against the
    oracle's labels (floor connected to the image bottom), on at most about
    40 of the stored views' poses."""
    iou_gc, iou_tp = [], []
    for tv in truth_views[:: max(1, len(truth_views) // 40)]:
        world.place_robot(tv["base"], tv["pan"])
        img = world.render("head")
        truth = connected_to_bottom(oracle.pixel_labels() == 0)
        iou_gc.append(floor_iou(gc.segment(img), truth))
        iou_tp.append(floor_iou(template.segment(img, refresh=False), truth))
    return iou_gc, iou_tp


def run_explore(cfg: ExploreConfig, out_dir, *, progress: bool = True, figures: bool = True) -> dict:
    """Explore one world and write the memory, figures and ``exploration.json``."""
    t_wall = time.perf_counter()
    if cfg.method not in ("geometric-context", "template"):
        raise InvalidInputError(f"unknown floor method {cfg.method!r}; choose geometric-context or template")
    out = prepare_out_dir(out_dir)
    say = Progress("explore", progress)
    gc = train_floor_classifier(cfg.robot, cfg.training_views_per_world, say)
    say(f"exploring {cfg.layout} seed {cfg.seed} ({cfg.explorer.strategy}, {cfg.method})")
    world = SimWorld(cfg.layout, cfg.seed, cfg.options, robot_config=cfg.robot)
    oracle = Oracle(world)
    sim_robot = SimRobot(world, cfg.robot_seed)
    robot = TruthRecorder(sim_robot, oracle)
    mount = sim_robot.camera_mount
    K = sim_robot.intrinsics.K
    world_from_F = oracle.robot_pose()
    template = TemplateFloor()
    template.set_template(sim_robot.capture().image)  # the thesis's offline step: the floor in front at start
    segment = gc.segment if cfg.method == "geometric-context" else template.segment
    exp = VisualExperience.create(out / "memory.sqlite", sim_robot.intrinsics, camera_height_m=mount.height_m,
                                  camera_tilt_rad=mount.tilt_rad, camera_forward_m=mount.forward_m,
                                  metadata={"layout": cfg.layout, "seed": cfg.seed, "source": "exploration"},
                                  overwrite=True)
    res, emap = explore(robot, exp, segment, cfg.explorer, say)
    say(f"stopped: {res.reason}; {res.places} places, {res.views} views, {res.path_length_m:.1f} m, "
        f"{res.sim_time_s:.0f} s simulated")

    # ---- scoring with ground truth
    truth_views = _truth_of_views(exp, robot)
    cov, seen = _coverage(world, oracle, truth_views, K, mount.height_m, mount.tilt_rad, world_from_F[:2])
    iou_gc, iou_tp = _floor_ious(world, oracle, truth_views, gc, template)
    stalled = cov < 0.95  # it stopped with more than 5 % of the reachable floor unseen
    summary = {
        "coverage": cov,
        "collisions": len(robot.bumps),
        "collision_poses": robot.bumps,
        "stalled": bool(stalled),
        "reason": res.reason,
        "path_length_m": res.path_length_m,
        "sim_time_s": res.sim_time_s,
        "wall_time_s": time.perf_counter() - t_wall,
        "views": res.views,
        "places": res.places,
        "waystations": res.waystations,
        "legs": res.legs,
        "failed_legs": res.failed_legs,
        "sonar_stops": res.sonar_stops,
        "camera_guard_stops": res.guard_stops,
        "path_blocked_stops": res.path_blocked,
        "blacklisted_horizons": res.blacklisted,
        "failed_horizon_retries": res.horizon_retries,
        "escapes": res.escapes,
        "tight_passage_plans": res.tight_passages,
        "coverage_per_m": cov / max(res.path_length_m, 1e-9),
        "floor_iou": {"geometric-context": float(np.mean(iou_gc)), "template": float(np.mean(iou_tp))},
        "segment_ms": res.segment_ms,
        "relative_pose_floor_vs_odometry_m_median": float(np.median(res.edge_checks)) if res.edge_checks else None,
        "loop_closure": res.loop_closure,
        "map_corrections": res.map_corrections,
        "views_moved_on_map": res.views_moved_on_map,
        "map_extent_m": res.map_extent_m,
        "leg_outcomes": {k: sum(leg["outcome"] == k for leg in res.legs_log)
                         for k in ("reached", "leg-length", "obstacle", "blocked", "timeout")},
        "look_arounds_skipped": res.looks_skipped,
        "time_budget_s": {"look_around": res.look_around_s, "waystations": res.waystation_s,
                          "legs": res.sim_time_s - res.look_around_s - res.waystation_s},
        "pose_error_m": _pose_errors(exp, truth_views, world_from_F),
        "graph": exp.stats(),
        "world": {"layout": cfg.layout, "seed": cfg.seed, "floor_area_m2": world.spec.floor_area_m2,
                  "options": config_to_dict(cfg.options)},
        "strategy": cfg.explorer.strategy,
        "floor_method": cfg.method,
        "config": config_to_dict(cfg),
        "versions": versions(),
    }
    write_json(out / "exploration.json", summary)
    write_json(out / "legs.json", {"frame": "F", "legs": res.legs_log, "horizons_left": res.horizons_left,
                                     "end": res.end})
    write_json(out / "truth.json", {"frame": "world", "world_from_F": world_from_F.tolist(),
                                    "view_camera_pose": [tv["camera"] for tv in truth_views],
                                    "view_base_pose": [tv["base"] for tv in truth_views],
                                    "trajectory": robot.track})
    if len(exp):
        say("building the retrieval index (appearance models, visual words)")
        exp.build_index()
    if figures:
        _figures(world, oracle, exp, emap, res, robot, truth_views, seen, world_from_F, gc, template, out)
    exp.close()
    world.close()
    say(f"coverage {cov:.3f}, {res.bumps} collisions -> {out / 'exploration.json'}")
    return summary


def _pose_errors(exp, truth_views: list[dict], world_from_F: np.ndarray) -> dict:
    """How far the stored base poses lie from the true ones, in frame F
    (the start pose), with odometry alone (``odometry``) and as stored after
    loop closure (``stored``): median, 90th percentile and largest position
    error (m) and the median heading error (deg); and the same for the
    relative position of pairs of views truly within 2.5 m of each other
    (``pairs_*``), the error the floor check sees when it places a query
    through one view's pose and compares it with another's."""
    true_F = np.array([compose(inverse(world_from_F), np.asarray(tv["base"], float)) for tv in truth_views])
    near = np.argwhere(np.triu(np.hypot(*(true_F[:, None, :2] - true_F[None, :, :2]).transpose(2, 0, 1)) < 2.5, 1))
    out = {}
    for name, poses in (("odometry", [exp.odometry_pose(tv["id"]) for tv in truth_views]),
                        ("stored", [exp.info(tv["id"])["odom_pose"] for tv in truth_views])):
        P = np.asarray(poses, float)
        err = np.hypot(*(P[:, :2] - true_F[:, :2]).T)
        rel = np.array([np.hypot(*(relative(P[i], P[j])[:2] - relative(true_F[i], true_F[j])[:2])) for i, j in near])
        out[name] = {"median": float(np.median(err)), "p90": float(np.percentile(err, 90)), "max": float(err.max()),
                     "heading_median_deg": float(np.degrees(np.median(np.abs(wrap_angle(P[:, 2] - true_F[:, 2]))))),
                     "pairs_median": float(np.median(rel)) if len(rel) else None,
                     "pairs_p90": float(np.percentile(rel, 90)) if len(rel) else None}
    return out


def _figures(world, oracle, exp, emap, res, robot, truth_views, seen, world_from_F, gc, template, out: Path) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from visnav.experiments.figures import draw_floor_map, floor_legend_handles  # noqa: PLC0415

    _plot_horizons(world, exp, truth_views[0], gc, template, out / "horizons.png")

    # the explored map: oracle floor, seen floor, true trajectory, places and graph
    fig, ax = plt.subplots(figsize=(10.5, 7))
    draw_floor_map(oracle.spec, ax)
    X, Y = oracle.spec.cell_centers()
    ax.scatter(X[seen], Y[seen], s=1, color="#9ecae1", label="floor seen by stored views")
    tr = np.array(robot.track)
    ax.plot(tr[:, 0], tr[:, 1], "-", color="#1f77b4", lw=1.2, label="driven (ground truth)")
    fronts = [tv for tv in truth_views if abs(tv["pan"]) < 1e-3]
    pts = {tv["id"]: tv["base"][:2] for tv in truth_views}
    for a, b in exp.graph.edges():
        if a in pts and b in pts and exp.info(a)["facing"] == "front" and exp.info(b)["facing"] == "front":
            ax.plot([pts[a][0], pts[b][0]], [pts[a][1], pts[b][1]], "-", color="#2ca02c", lw=0.8)
    for tv in fronts:
        x, y, th = tv["base"]
        ax.plot(x, y, "^", color="#d62728", ms=5)
    ax.plot([], [], "^", color="#d62728", label="a place's front view (true pose)")
    ax.plot([], [], "-", color="#2ca02c", label="graph edges between front views")
    handles = ax.get_legend_handles_labels()[0] + floor_legend_handles()
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_title(f"exploration: {oracle.spec.layout} seed {oracle.spec.seed}: {res.places} places, {res.views} views"
                 f" ({res.reason}); world frame")
    fig.tight_layout()
    fig.savefig(out / "map.png", dpi=120)
    plt.close(fig)

    _plot_explorer_map(oracle, emap, world_from_F, out / "frontier_map.png")
    # the explorer's evidence as it ended (frame F, 5 cm cells; ExplorationMap's arrays), for looking into a run
    np.savez_compressed(out / "explorer_map.npz", free_ev=emap.free_ev, occ_ev=emap.occ_ev, origin_xy=emap.origin_xy,
                        resolution_m=emap.config.resolution_m, world_from_F=np.asarray(world_from_F, float))


def _plot_horizons(world, exp, view: dict, gc, template, path: Path) -> None:
    """Figs. 3.4-3.5: what the explorer makes of one stored view -- the image
    with the horizon, the free-space boundary and distances to it
    (eqs. 3.2-3.3), the template correlation (eq. 3.1) with its scale, the
    segmentation, and both floor masks."""
    from visnav.experiments.figures import plt  # noqa: PLC0415
    from visnav.geometry.ground import floor_distance_bearing, horizon_row  # noqa: PLC0415
    from visnav.vision.floor import floor_boundary  # noqa: PLC0415

    world.place_robot(view["base"], view["pan"])
    img = world.render("head")
    mask_t, corr, seg = template.segment(img, refresh=False, return_steps=True)
    mask_gc = gc.segment(img)
    K, h, tilt = exp.intrinsics.K, exp.camera_height_m, exp.camera_tilt_rad
    fig, axes = plt.subplots(1, 5, figsize=(17, 3.3))
    a = axes[0]
    a.imshow(img)
    hr = horizon_row(K, tilt)
    if 0 <= hr < img.shape[0]:
        a.axhline(hr, color="#ffd92f", ls="--", lw=1, label="horizon")
    cols, rows = floor_boundary(mask_gc, step=4)
    ok = rows >= 0
    a.plot(cols[ok], rows[ok], "-", color="#e41a1c", lw=1.2, label="free-space boundary")
    picks = np.flatnonzero(ok)[:: max(1, ok.sum() // 4)][:4]
    d, _ = floor_distance_bearing(np.column_stack([cols[picks], rows[picks]]), K, h, tilt)
    for c, r, dist in zip(cols[picks], rows[picks], d):
        if np.isfinite(dist):
            a.annotate(f"{dist:.1f} m", (c, r), xytext=(0, -12), textcoords="offset points", color="white",
                       fontsize=7, ha="center", bbox={"boxstyle": "round", "fc": "#e41a1c", "ec": "none", "pad": 0.15})
    a.legend(loc="lower left", fontsize=6, framealpha=0.8)
    a.set_title("image; distances by eq. 3.2", fontsize=9)
    im = axes[1].imshow(corr, cmap="viridis")
    fig.colorbar(im, ax=axes[1], fraction=0.046, pad=0.02, label="mean squared difference (Lab)")
    axes[1].set_title("difference from the floor template (eq. 3.1)", fontsize=9)
    axes[2].imshow(seg % 20, cmap="tab20")
    axes[2].set_title("segmented", fontsize=9)
    for a, m, title in ((axes[3], mask_t, "floor (white): template"), (axes[4], mask_gc, "floor (white): geometric context")):
        a.imshow(m, cmap="gray", vmin=0, vmax=1)
        a.set_title(title, fontsize=9)
    for a in axes:  # frames, no ticks: every panel is an image of the same size
        a.set_xticks([])
        a.set_yticks([])
    info = exp.info(view["id"])
    fig.suptitle(f"view #{view['id']} (place {info['place']}, {info['facing']}, pan "
                 f"{np.degrees(view['pan']):.0f} deg)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_explorer_map(oracle, emap, world_from_F: np.ndarray, path: Path) -> None:
    """The explorer's own evidence map (built in its odometry frame F from
    images and sonar), drawn in the world frame through ``world_from_F`` over
    the true walls: free and obstacle cells, and the frontiers left."""
    from visnav.experiments.figures import draw_floor_map, floor_legend_handles, plt  # noqa: PLC0415
    from visnav.exploration.grid import FREE, OBSTACLE  # noqa: PLC0415

    st = emap.state()
    fig, ax = plt.subplots(figsize=(10.5, 7))
    draw_floor_map(oracle.spec, ax, items=False)
    for value, colour, label in ((FREE, "#74c476", "free (explorer's map)"),
                                 (OBSTACLE, "#252525", "obstacle (explorer's map)")):
        r, c = np.nonzero(st == value)
        if len(r):
            P = apply(world_from_F, emap.center(r, c))
            ax.scatter(P[:, 0], P[:, 1], s=2, marker="s", color=colour, label=label, linewidths=0)
    fronts = emap.frontier_clusters()
    if fronts:
        P = apply(world_from_F, emap.center(*np.vstack(fronts).T))
        ax.scatter(P[:, 0], P[:, 1], s=4, color="#fd8d3c", label="frontier left", linewidths=0)
    handles = ax.get_legend_handles_labels()[0] + floor_legend_handles()[:3]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False,
              markerscale=4)
    ax.set_title(f"explorer's map of {oracle.spec.layout} seed {oracle.spec.seed} "
                 f"({emap.config.resolution_m * 100:.0f} cm cells, built in odometry frame F, drawn in the world frame)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

