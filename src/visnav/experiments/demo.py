"""``visnav demo``: explore the default world, then navigate to goal views across it.

1. Exploration (:mod:`visnav.experiments.explore`) builds the memory from
   images, as in Ch. 3.
2. A tour (Ch. 4): the robot is put back where exploration started and
   drives to ``goals`` stored views one after another, chosen far apart
   among the views that show floor (:func:`~visnav.experiments.eval_navigation.pick_destinations`),
   with nothing but its memory, camera, encoders and sonar
   (:mod:`visnav.navigation`). The oracle scores each arrival.

Writes into ``out``: the exploration's files, ``tour.json`` and ``tour.png``
(executed path on the map, the goal views).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from visnav.experiments.common import Progress, TruthRecorder, versions, write_json
from visnav.experiments.eval_navigation import pick_destinations, score_run
from visnav.experiments.explore import ExploreConfig, run_explore
from visnav.exploration.explorer import ExplorerConfig
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.navigation import NavigationConfig, Navigator
from visnav.sim.config import RobotConfig, WorldOptions
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = ["run_demo"]


def run_demo(layout: str, seed: int, out_dir, *, options: WorldOptions | None = None, robot: RobotConfig | None = None,
             goals: int = 3, progress: bool = True, explorer: ExplorerConfig | None = None,
             training_views_per_world: int | None = None) -> dict:
    """Explore, then tour ``goals`` goal views; returns the summary (also in ``tour.json``).

    ``explorer`` and ``training_views_per_world`` replace the exploration's
    defaults (:class:`~visnav.experiments.explore.ExploreConfig`); the
    tests use them to explore for a shorter simulated time.
    """
    t0 = time.perf_counter()
    options, robot = options or WorldOptions(), robot or RobotConfig()
    out = Path(out_dir)
    cfg = ExploreConfig(layout=layout, seed=seed, options=options, robot=robot)
    if explorer is not None:
        cfg = replace(cfg, explorer=explorer)
    if training_views_per_world is not None:
        cfg = replace(cfg, training_views_per_world=training_views_per_world)
    explored = run_explore(cfg, out, progress=progress)
    say = Progress("demo tour", progress)
    truth = json.loads((out / "truth.json").read_text())
    exp = VisualExperience.open(out / "memory.sqlite", read_only=True)
    base_truth = {v: np.asarray(p, float) for v, p in zip(exp.view_ids, truth["view_base_pose"])}
    world = SimWorld(layout, seed, options, robot_config=robot)
    oracle = Oracle(world)
    localizer = Localizer(exp)  # picks the goals and then navigates: the views' top views are computed once
    candidates = pick_destinations(exp, world, oracle, base_truth, 250, 0.35, localizer=localizer)
    tour = candidates[1: goals + 1] if len(candidates) > goals else candidates[:goals]
    world.reset(tuple(truth["trajectory"][0]))
    tracked = TruthRecorder(SimRobot(world, seed + 1), oracle)
    navigator = Navigator(tracked, exp, NavigationConfig(), progress=say, localizer=localizer)
    legs, arrivals = [], []  # arrivals: what the robot saw on arrival, for the figure
    for k, vid in enumerate(tour):
        say(f"goal {k + 1}/{len(tour)}: view {vid}")
        start = len(tracked.track)
        res = navigator.navigate(vid)
        sc = score_run(base_truth[vid], oracle.robot_pose())
        tracked.set_pan_tilt(exp.info(vid)["pan_rad"], exp.info(vid)["tilt_rad"])  # look as the goal view looked
        arrivals.append(tracked.capture().image)
        legs.append({"goal_view": vid, "reason": res.reason, **sc, "collisions_so_far": len(tracked.bumps),
                     "path_length_m": res.path_length_m, "sim_time_s": res.time_s, "relocalizations": res.relocalizations,
                     "checkpoints": res.checkpoints, "path_index": [start, len(tracked.track)]})
        say(f"view {vid}: {res.reason}, {sc['translational_error_mm']:.1f} mm and {sc['rotational_error_deg']:.2f} deg "
            f"from the goal ({res.time_s:.0f} s simulated)")
    summary = {"exploration": {k: explored[k] for k in ("coverage", "collisions", "views", "places", "path_length_m",
                                                         "sim_time_s", "reason")},
               "tour": legs, "collisions": len(tracked.bumps),
               "reached": int(sum(leg["translational_error_mm"] <= 100 and leg["rotational_error_deg"] <= 10 for leg in legs)),
               "wall_time_s": time.perf_counter() - t0, "versions": versions()}
    write_json(out / "tour.json", summary)
    _tour_figure(world, exp, tracked.path, legs, arrivals, base_truth, out / "tour.png")
    exp.close()
    world.close()
    return summary


def _tour_figure(world, exp, path, legs, arrivals, base_truth, png) -> None:
    """The tour on the floor map (world frame), and for each goal the stored
    view, what the robot saw on arrival with its head turned as the view's
    was, and the leg's numbers."""
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.lines import Line2D  # noqa: PLC0415

    from visnav.experiments.figures import draw_floor_map, floor_legend_handles  # noqa: PLC0415

    n = max(1, len(legs))
    fig = plt.figure(figsize=(5.5 + 2.6 * n, 6.2), layout="constrained")
    gs = fig.add_gridspec(3, n + 1, width_ratios=[2.4] + [1] * n, height_ratios=[1, 1, 0.55])
    ax = fig.add_subplot(gs[:, 0])
    draw_floor_map(world.spec, ax)
    P = np.array(path)
    ax.plot(P[:, 0], P[:, 1], "-", color="#1f77b4", lw=1.4, label="driven (ground truth)")
    ax.plot(*P[0], "o", color="#1f77b4", ms=7, label="start")
    for k, leg in enumerate(legs):
        x, y, th = base_truth[leg["goal_view"]]
        ax.arrow(x, y, 0.3 * math.cos(th), 0.3 * math.sin(th), width=0.03, color="#d62728", length_includes_head=True)
        ax.annotate(str(k + 1), (x, y), xytext=(4, 4), textcoords="offset points", color="#d62728")
        for row, (img, what) in enumerate(((exp.view(leg["goal_view"]).image, f"goal {k + 1}: stored view "
                                            f"{leg['goal_view']}"), (arrivals[k] if k < len(arrivals) else None,
                                                                     "on arrival"))):
            a = fig.add_subplot(gs[row, k + 1])
            if img is not None:
                a.imshow(img)
            a.set_title(what, fontsize=8)
            a.axis("off")
        b = fig.add_subplot(gs[2, k + 1])
        b.axis("off")
        b.text(0.0, 1.0, f"{leg['reason']}\n{leg['translational_error_mm']:.1f} mm, {leg['rotational_error_deg']:.2f} deg"
               f"\n{leg['path_length_m']:.1f} m in {leg['sim_time_s']:.0f} s\n{len(leg['checkpoints'])} checkpoints",
               fontsize=8, va="top")
    goal = Line2D([], [], color="#d62728", marker=">", lw=0, ms=8, label="goal view's base pose (numbered)")
    handles = ax.get_legend_handles_labels()[0] + [goal] + floor_legend_handles()
    fig.legend(handles=handles, loc="outside lower left", ncol=4, fontsize=7, frameon=False)
    ax.set_title("demo tour: navigating to stored views from images only (world frame)", fontsize=10)
    fig.savefig(png, dpi=110)
    plt.close(fig)
