"""``visnav navigate``: one mission in a sim world from a stored memory.

The goal is a view id of the memory or an image file (PNG/JPEG of the
memory's camera size), which is localized in the memory first. The robot
starts at ``start`` (x, y, theta in the world, metres and radians) or, by
default, where the memory's first place was stored (from ``truth.json``),
and navigates with :mod:`visnav.navigation` only. With the memory's
``truth.json`` the final pose is scored against the goal view's true pose.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, TruthRecorder, prepare_out_dir, versions, write_json
from visnav.geometry.epipolar import epipolar_support
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.navigation import NavigationConfig, Navigator
from visnav.sim.config import RobotConfig, WorldOptions, config_to_dict
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = ["resolve_goal", "run_navigate"]


def resolve_goal(exp: VisualExperience, goal: str, *, min_floor_inliers: int = 40, min_support: int = 8,
                 epipolar_px: float = 1.5) -> tuple[int, dict]:
    """A goal given as a view id or an image path -> (view id, how it was found).

    An image must be of this memory's world: the view it retrieves must
    register on its floor with at least ``min_floor_inliers`` inliers, and at
    least ``min_support`` of the whole image's matches with that view must
    agree with the motion the registration implies
    (:func:`~visnav.geometry.epipolar.epipolar_support`; floors look alike,
    walls and furniture less so, and the whole-image similarity alone is high
    for any indoor image). Else InvalidInputError: no stored view matches."""
    if goal.strip().lstrip("-").isdigit():
        vid = int(goal)
        if vid not in exp.view_ids:
            raise InvalidInputError(f"no view {vid} in this memory (its views are {exp.view_ids[0]}..{exp.view_ids[-1]})")
        return vid, {"goal": "view", "view_id": vid}
    p = Path(goal)
    if not p.is_file():
        raise InvalidInputError(f"goal {goal!r} is neither a view id of the memory nor an image file")
    import cv2  # noqa: PLC0415

    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise InvalidInputError(f"cannot read {p} as an image")
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    localizer = Localizer(exp)
    loc = localizer.localize(img)
    support = 0
    if loc.ground_pose is not None and loc.floor_inliers >= min_floor_inliers:
        pv, pq = localizer.matched_pixels(loc.view_id, img)
        support = epipolar_support(pv, pq, exp.intrinsics.K, loc.ground_pose, exp.camera_height_m,
                                   exp.camera_tilt_rad, epipolar_px)
    if support < min_support:
        raise InvalidInputError(f"no stored view matches the goal image {p}: the nearest in appearance, view "
                                f"{loc.view_id} (similarity {loc.similarity:.2f}), shares {loc.floor_inliers} floor "
                                f"inliers and {support} consistent image matches with it ({min_floor_inliers} and "
                                f"{min_support} needed)")
    return loc.view_id, {"goal": "image", "image": str(p), "view_id": loc.view_id, "similarity": loc.similarity,
                         "floor_inliers": loc.floor_inliers, "epipolar_support": support}


def _on_free_floor(oracle: Oracle, pose, clearance_m: float = 0.2) -> bool:
    """Whether the base at planar ``pose`` stands on reachable free floor with ``clearance_m`` to obstacles."""
    grid = oracle.accessible_grid(clearance_m)
    r, c = oracle.spec.world_to_cell(float(pose[0]), float(pose[1]))
    return bool(0 <= r < grid.shape[0] and 0 <= c < grid.shape[1] and grid[r, c])


def run_navigate(memory_dir, layout: str, seed: int, goal: str, out_dir, *, start=None,
                 options: WorldOptions | None = None, robot: RobotConfig | None = None,
                 config: NavigationConfig | None = None, progress: bool = True, rerun: str = "") -> dict:
    """Run one mission; writes ``navigation.json`` and ``navigation.png`` into
    ``out_dir``; with ``rerun`` (a ``.rrd`` path or ``connect``) it is also
    logged for the Rerun viewer as it happens (:mod:`visnav.experiments.live`)."""
    say = Progress("navigate", progress)
    live = None
    if rerun:
        from visnav.experiments.live import LiveLog  # noqa: PLC0415

        live = LiveLog(rerun)  # before any work: a missing rerun-sdk is a clear error
    memory_dir = Path(memory_dir)
    if not (memory_dir / "memory.sqlite").is_file():
        raise InvalidInputError(f"no memory.sqlite in {memory_dir} (make one with visnav explore)")
    out = prepare_out_dir(out_dir)
    exp = VisualExperience.open(memory_dir / "memory.sqlite", read_only=True)  # a mission reads its memory
    meta = exp.db.metadata
    if meta.get("layout") not in (None, layout) or meta.get("seed") not in (None, seed):
        raise InvalidInputError(f"the memory in {memory_dir} was built in {meta.get('layout')} seed {meta.get('seed')}, "
                                f"not {layout} seed {seed}")
    goal_vid, how = resolve_goal(exp, goal)
    base_truth = _base_truth(memory_dir, exp)
    if start is None:
        start = tuple(base_truth[exp.view_ids[0]]) if base_truth else None
    world = SimWorld(layout, seed, options or WorldOptions(), robot_config=robot or RobotConfig())
    oracle = Oracle(world)
    if start is not None and not _on_free_floor(oracle, start):
        x0, y0, x1, y1 = world.spec.bounds
        world.close()
        raise InvalidInputError(f"start {tuple(start)} is not on the free floor of {layout} seed {seed} "
                                f"(its rooms span x {x0:.1f}-{x1:.1f} m, y {y0:.1f}-{y1:.1f} m)")
    world.reset(start)
    from visnav.experiments.eval_navigation import score_run  # noqa: PLC0415

    tracked = TruthRecorder(SimRobot(world, seed), oracle)
    say(f"goal: view {goal_vid} ({how['goal']}); start {np.round(oracle.robot_pose(), 2).tolist()}")
    if live is None:
        nav = Navigator(tracked, exp, config, progress=say)
        res = nav.navigate(goal_vid)
    else:
        res = _navigate_live(live, tracked, exp, config, say, goal_vid)
    summary = {"goal": how, "result": res.to_dict(), "collisions": len(tracked.bumps), "true_path": tracked.path,
               "world": {"layout": layout, "seed": seed, "options": config_to_dict(options or WorldOptions())},
               "versions": versions()}
    if base_truth:
        summary["score"] = score_run(base_truth[goal_vid], oracle.robot_pose())
    write_json(out / "navigation.json", summary)
    tracked.set_pan_tilt(exp.info(goal_vid)["pan_rad"], exp.info(goal_vid)["tilt_rad"])  # after scoring: look as
    arrival = tracked.capture().image  # the goal view did, for the figure
    _figure(world, exp, summary, base_truth, goal_vid, arrival, out / "navigation.png")
    exp.close()
    world.close()
    sc = summary.get("score")
    say(f"{res.reason}" + (f": {sc['translational_error_mm']:.1f} mm, {sc['rotational_error_deg']:.2f} deg from the goal"
                           if sc else "") + f" -> {out / 'navigation.json'}")
    return summary


def _navigate_live(live, robot, exp: VisualExperience, config, say, goal_vid: int):
    """The mission with every frame, pose, plan, fix and message logged to ``live``."""
    from visnav.experiments.live import LiveRobot  # noqa: PLC0415

    def tell(msg: str) -> None:
        say(msg)
        live.text(msg)

    logged = LiveRobot(robot, live)
    nav = Navigator(logged, exp, config, progress=tell, on_plan=lambda views, cps: live.plan(views, [exp.info(v)["odom_pose"][:2] for v in views]),
                    on_fix=lambda frame, pose: live.fix(pose))
    logged.pose_M = lambda: nav.pose_M() if nav.T_M_F is not None else None
    live.at(robot.time())
    live.views(np.array([exp.info(v)["odom_pose"][:2] for v in exp.view_ids]))
    try:
        return nav.navigate(goal_vid)
    finally:
        live.close()


def _base_truth(memory_dir: Path, exp: VisualExperience) -> dict:
    """The true base pose of each view ((3,), world frame) from the memory's
    ``truth.json``, for scoring; empty when there is none (a real robot's
    memory, or an older one that stored camera poses only)."""
    path = memory_dir / "truth.json"
    if not path.is_file():
        return {}
    try:
        poses = json.loads(path.read_text()).get("view_base_pose")
        if poses is None:
            return {}
        return {v: np.asarray(p, float).reshape(3) for v, p in zip(exp.view_ids, poses, strict=True)}
    except (OSError, UnicodeDecodeError, ValueError, TypeError, AttributeError) as exc:
        raise InvalidInputError(f"{path} does not give a true base pose for each view ({exc})") from None


def _figure(world, exp, summary, base_truth, goal_vid, arrival, path) -> None:
    """The mission on the floor map (world frame) and the goal view beside
    what the robot saw on arrival, its head turned as the view's was."""
    from matplotlib.lines import Line2D  # noqa: PLC0415

    from visnav.experiments.figures import draw_floor_map, floor_legend_handles, plt  # noqa: PLC0415

    fig = plt.figure(figsize=(13, 6), layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=[2, 1])
    ax = fig.add_subplot(gs[:, 0])
    draw_floor_map(world.spec, ax)
    P = np.array(summary["true_path"])
    ax.plot(P[:, 0], P[:, 1], "-", color="#1f77b4", lw=1.5, label="executed (ground truth)")
    cps = summary["result"]["checkpoints"]
    handles = []
    if base_truth:
        C = np.array([base_truth[v][:2] for v in cps])
        ax.plot(C[:, 0], C[:, 1], "s--", color="#ff7f0e", ms=5, lw=0.8, label="planned checkpoints")
        gx, gy, gth = base_truth[goal_vid]
        ax.arrow(gx, gy, 0.3 * math.cos(gth), 0.3 * math.sin(gth), width=0.03, color="k", length_includes_head=True)
        handles.append(Line2D([], [], color="k", marker=">", lw=0, ms=8, label="goal view's base pose"))
    ax.plot(*P[0], "o", color="#1f77b4", label="start")
    ax.legend(handles=ax.get_legend_handles_labels()[0] + handles + floor_legend_handles(), loc="upper left",
              fontsize=7, framealpha=0.85)
    sc = summary.get("score")
    ax.set_title(f"navigate to view {goal_vid}: {summary['result']['reason']}"
                 + (f", {sc['translational_error_mm']:.0f} mm / {sc['rotational_error_deg']:.1f} deg" if sc else "")
                 + " (world frame)", fontsize=10)
    for row, (img, title) in enumerate(((exp.view(goal_vid).image, f"goal view {goal_vid}"), (arrival, "on arrival"))):
        a = fig.add_subplot(gs[row, 1])
        a.imshow(img)
        a.set_title(title, fontsize=9)
        a.axis("off")
    fig.savefig(path, dpi=110)
    plt.close(fig)
