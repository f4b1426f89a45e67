"""``visnav eval planning``: the thesis's path-planning case (Sect. 5.4.2,
Figs. 5.10 and 5.11) on the free-flying 512 x 512 camera (T = 40 ms).

The target is a square of four points, ``square_m`` wide and
``target_distance_m`` ahead of the goal camera (the thesis does not give its
size or distance; this one is in view at the start). The start is the
thesis's displacement, ``t = (300, 550, 120)`` mm and ``u theta = (28, 78,
147)`` deg, read as the camera at ``-t`` in the goal camera's frame turned
by ``u theta`` (of the readings of the printed numbers, the one in which the
target is in view at the start).

1. **Fig. 5.10**: the path of the attractive potential alone (a straight
   line in ``Y = (t, u theta)``); the points leave the image.
2. **Fig. 5.11**: the path with the visibility potential
   (:func:`visnav.planning.camera_path.plan_camera_path`), its image
   trajectory (eqs. 5.39-5.40, :func:`~visnav.planning.camera_path.image_trajectory`),
   and the camera tracking it with an image-based servo that feeds the
   desired image's motion forward: ``v = L^+ (ds*/dt - lambda (s - s*))``
   (``L`` the point interaction matrix at the planned depths; Chaumette and
   Hutchinson 2007, Sect. 3). Measured: the tracking error
   ``|s - s*|`` (the thesis: below 10 px), the final error to the goal
   image, the least distance of a point to the border, and the camera path.
3. **Fig. 5.12**: Q-learning over the potential field
   (:func:`~visnav.planning.camera_path.learn_camera_path`, gamma 0.7, about
   100 poses): the energy measures of eq. 5.41 per episode, the episodes to
   converge, and the camera paths before and after learning.
4. **Fig. 5.13**: the same from a second start (``second_start_*``, read
   like the thesis case): the start and goal images, the image trajectories
   and the camera paths of the potential field and of Q-learning.
5. **The random set** (:mod:`visnav.experiments.planning_compare`): 200
   random large displacements, every classical law against the potential
   field with and without Q-learning, exact and with image noise and a focal
   error; one table and a comparison figure.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from visnav.control.laws import interaction_matrix
from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.experiments.planning_compare import RandomSetConfig, camera_at, compare_random, scene_for
from visnav.planning.camera_path import (
    CameraPathConfig,
    QLearningConfig,
    image_trajectory,
    learn_camera_path,
    plan_camera_path,
    project_points,
)
from visnav.sim.camera_sim import FreeCamera

__all__ = ["PlanningEvalConfig", "eval_planning", "track_trajectory"]


@dataclass(frozen=True)
class PlanningEvalConfig:
    """The thesis case (module docs); ``gain`` the tracking servo's
    ``lambda`` (1/s), ``settle_steps`` the periods it may take at the goal
    image after the trajectory ends, to get below ``converged_px``."""

    start_t_m: tuple[float, float, float] = (0.30, 0.55, 0.12)
    start_u_theta_deg: tuple[float, float, float] = (28.0, 78.0, 147.0)
    second_start_t_m: tuple[float, float, float] = (-0.35, 0.25, 0.30)
    second_start_u_theta_deg: tuple[float, float, float] = (-38.0, 5.0, 118.0)
    square_m: float = 0.1
    target_distance_m: float = 0.4
    path: CameraPathConfig = field(default_factory=CameraPathConfig)
    learning: QLearningConfig = field(default_factory=QLearningConfig)
    gain: float = 2.0
    settle_steps: int = 250
    converged_px: float = 1.0
    noise_px: float = 0.0
    random: RandomSetConfig = field(default_factory=RandomSetConfig)

    def validate(self) -> None:
        self.path.validate()
        self.learning.validate()
        self.random.validate()
        if not (self.square_m > 0 and self.target_distance_m > 0 and self.gain > 0 and self.settle_steps >= 0
                and self.converged_px > 0 and self.noise_px >= 0):
            raise InvalidInputError("square_m, target_distance_m, gain and converged_px must be > 0, "
                                    "settle_steps and noise_px >= 0")


def track_trajectory(cam: FreeCamera, points: np.ndarray, desired: np.ndarray, depths: np.ndarray, gain: float,
                     settle_steps: int, converged_px: float) -> dict:
    """Follow ``desired`` (k, N, 2) px, one image per period, with the
    feed-forward image-based law (module docs), then hold the last image for
    up to ``settle_steps`` periods until the mean error is below
    ``converged_px``. ``depths`` (k, N): the planned depths. Returns the
    traces (errors, velocities, camera positions) and the outcome (stopped
    early with ``left_view`` when a point left the image)."""
    K = cam.K
    f = np.array([K[0, 0], K[1, 1]])
    c = np.array([K[0, 2], K[1, 2]])
    trace = {"tracking_px": [], "goal_px": [], "nu": [], "omega": [], "cam_xyz": [], "tracked": []}
    n_plan = len(desired)
    converged, left_view, k = False, False, 0
    for k in range(n_plan + settle_steps):
        i = min(k, n_plan - 1)
        s, _, vis = cam.observe(points)
        if not vis.all():
            left_view = True
            break
        s_star = desired[i]
        ds = (desired[min(i + 1, n_plan - 1)] - s_star) / cam.dt
        e_goal = float(np.linalg.norm(s - desired[-1], axis=1).mean())
        x = (s_star - c) / f  # the desired image's normalised coordinates and depths: the law's interaction matrix
        L = np.vstack([interaction_matrix(xi, yi, z) * f[:, None] for (xi, yi), z in zip(x, depths[i], strict=True)])
        v = np.linalg.pinv(L) @ (ds.ravel() - gain * (s - s_star).ravel())
        trace["tracking_px"].append(float(np.linalg.norm(s - s_star, axis=1).max()))
        trace["goal_px"].append(e_goal)
        trace["tracked"].append(s.tolist())
        trace["nu"].append(v[:3].tolist())
        trace["omega"].append(v[3:].tolist())
        trace["cam_xyz"].append(cam.world_from_cam[:3, 3].tolist())
        if i == n_plan - 1 and e_goal < converged_px:
            converged = True
            break
        cam.step(v[:3], v[3:])
    return {"trace": trace, "converged": converged, "left_view": left_view, "periods": k + 1,
            "final_error_px": trace["goal_px"][-1] if trace["goal_px"] else math.inf}


def eval_planning(cfg: PlanningEvalConfig, out_dir, *, progress: bool = True) -> dict:
    """Run the thesis case (module docs); figures into ``out_dir``."""
    cfg.validate()
    t0 = time.perf_counter()
    say = Progress("eval planning", progress)
    out = prepare_out_dir(out_dir)
    s = cfg.square_m / 2
    points = np.array([[x, y, cfg.target_distance_m] for x in (-s, s) for y in (-s, s)])
    Y0 = np.r_[-np.asarray(cfg.start_t_m, float), np.radians(cfg.start_u_theta_deg)]
    cam = FreeCamera.thesis_camera(camera_at(Y0), noise_px=cfg.noise_px)
    K, size = cam.intrinsics.K, (cam.intrinsics.width, cam.intrinsics.height)
    plain = plan_camera_path(Y0, points, K, size, CameraPathConfig(**{**cfg.path.__dict__, "repulsion": False}))
    safe = plan_camera_path(Y0, points, K, size, cfg.path)
    say(f"planned: without repulsion the points leave the image by {-plain.min_border_px:.0f} px; with it they stay "
        f"{safe.min_border_px:.0f} px inside ({len(safe.poses)} poses)")
    goal_px, _ = project_points(np.zeros(6), points, K)
    desired = image_trajectory(safe.poses, goal_px, K, [0.0, 0.0, 1.0], cfg.target_distance_m)
    depths = np.array([project_points(Y, points, K)[1] for Y in safe.poses])
    run = track_trajectory(cam, points, desired, depths, cfg.gain, cfg.settle_steps, cfg.converged_px)
    tr = run["trace"]
    tracked = np.array(tr["tracked"])
    border = float(np.min(np.minimum.reduce([tracked[..., 0], size[0] - tracked[..., 0], tracked[..., 1],
                                             size[1] - tracked[..., 1]]))) if len(tracked) else -math.inf
    xyz = np.array(tr["cam_xyz"])
    length = float(np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum()) if len(xyz) > 1 else 0.0
    learnt = learn_camera_path(Y0, points, K, size, cfg.path, cfg.learning)

    def trans_len(path):
        return float(np.linalg.norm(np.diff(path.poses[:, :3], axis=0), axis=1).sum())
    metrics = {
        "thesis_case": {"start_t_m": list(cfg.start_t_m), "start_u_theta_deg": list(cfg.start_u_theta_deg)},
        "without_repulsion": {"min_border_px": plain.min_border_px, "poses": len(plain.poses),
                              "points_left_image": int(np.any(_outside(plain.pixels, size), axis=0).sum())},
        "with_repulsion": {"min_border_px": safe.min_border_px, "poses": len(safe.poses), "converged": safe.converged},
        "tracking": {"max_tracking_error_px": float(max(tr["tracking_px"][: len(desired)], default=math.inf)),
                     "final_error_px": run["final_error_px"], "converged": run["converged"],
                     "periods": run["periods"], "min_border_px": border, "camera_path_m": length,
                     "straight_line_m": float(np.linalg.norm(Y0[:3]))},
        "q_learning": {"episodes": learnt.episodes, "converged": learnt.converged,
                       "energy_before": learnt.energies[0], "energy_after": learnt.energy, "best_episode": learnt.best,
                       "translation_path_m_before": trans_len(learnt.paths[0]),
                       "translation_path_m_after": trans_len(learnt.path),
                       "min_border_px_after": learnt.path.min_border_px},
        "thesis": {"tracking_error_px": "below 10", "features_out_of_view_with_repulsion": 0, "episodes": 20},
        "wall_time_s": time.perf_counter() - t0, "versions": versions(),
    }
    _plot(plain, safe, desired, tracked, tr, size, out)
    _plot_learning(learnt, out)
    say(f"tracked: largest tracking error {metrics['tracking']['max_tracking_error_px']:.1f} px, final error "
        f"{run['final_error_px']:.2f} px after {run['periods']} periods")
    Y1 = np.r_[-np.asarray(cfg.second_start_t_m, float), np.radians(cfg.second_start_u_theta_deg)]
    second = learn_camera_path(Y1, points, K, size, cfg.path, cfg.learning)
    _plot_second_start(second, points, K, size, cfg.target_distance_m, out / "fig5_13_second_start.png")
    metrics["second_start"] = {"start_t_m": list(cfg.second_start_t_m),
                               "start_u_theta_deg": list(cfg.second_start_u_theta_deg),
                               "episodes": second.episodes, "converged": second.converged,
                               "energy_before": second.energies[0], "energy_after": second.energy, "best_episode": second.best,
                               "translation_path_m_before": trans_len(second.paths[0]),
                               "translation_path_m_after": trans_len(second.path),
                               "min_border_px_after": second.path.min_border_px}
    if cfg.random.count:
        say(f"the random set: {cfg.random.count} starts x {len(cfg.random.methods)} methods, exact and noisy")
        comp = compare_random(cfg.random, scene_for(cfg, points, K, size), say=say)
        write_json(out / "random_runs.json", {"runs": comp["runs"]})
        metrics["random"] = {k: v for k, v in comp.items() if k != "runs"}
        _plot_random(comp["table"], cfg.random.methods, out / "random_comparison.png")
        for cond, rows in comp["table"].items():
            say(f"{cond}: " + "; ".join(f"{m} {rows[m]['converged']}/{rows[m]['runs']} ({rows[m]['left_view']} left "
                                           f"the image)" for m in cfg.random.methods))
    metrics["wall_time_s"] = time.perf_counter() - t0
    return metrics


def _outside(pixels: np.ndarray, size) -> np.ndarray:
    W, H = size
    return (pixels[..., 0] < 0) | (pixels[..., 0] > W) | (pixels[..., 1] < 0) | (pixels[..., 1] > H)


def _plot(plain, safe, desired, tracked, tr, size, out: Path) -> None:
    from visnav.experiments.figures import plt  # noqa: PLC0415

    W, H = size
    fig, ax = plt.subplots(figsize=(5, 5), layout="constrained")
    for j in range(plain.pixels.shape[1]):
        ax.plot(plain.pixels[:, j, 0], plain.pixels[:, j, 1], "-", lw=1)
    ax.add_patch(plt.Rectangle((0, 0), W, H, fill=False, color="k", lw=1.5, label="image border"))
    ax.plot(*plain.pixels[0].T, "go", label="start")
    ax.plot(*plain.pixels[-1].T, "r*", ms=10, label="goal")
    ax.set_xlim(min(-50, plain.pixels[..., 0].min() - 20), max(W + 50, plain.pixels[..., 0].max() + 20))
    ax.set_ylim(max(H + 50, plain.pixels[..., 1].max() + 20), min(-50, plain.pixels[..., 1].min() - 20))
    ax.set_aspect("equal")
    ax.legend(fontsize=7)
    ax.set_title(f"Fig. 5.10: no repulsion, points leave the image by {-plain.min_border_px:.0f} px", fontsize=8)
    fig.savefig(out / "fig5_10_no_repulsion.png", dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(2, 3, figsize=(13, 8), layout="constrained")
    for j in range(desired.shape[1]):
        axs[0, 0].plot(desired[:, j, 0], desired[:, j, 1], "-", lw=1)
        if len(tracked):
            axs[0, 1].plot(tracked[:, j, 0], tracked[:, j, 1], "-", lw=1)
    for a, title in ((axs[0, 0], "(a) planned image trajectories"), (axs[0, 1], "(b) tracked")):
        a.add_patch(plt.Rectangle((0, 0), W, H, fill=False, color="k", lw=1.5))
        a.set_xlim(-10, W + 10)
        a.set_ylim(H + 10, -10)
        a.set_aspect("equal")
        a.set_title(title, fontsize=9)
    t = np.arange(len(tr["tracking_px"])) * 0.04
    axs[0, 2].plot(t, tr["tracking_px"])
    axs[0, 2].axhline(10, color="#777777", ls=":", label="the thesis's bound (10 px)")
    axs[0, 2].set_title("(c) tracking error, largest point [px]", fontsize=9)
    axs[0, 2].legend(fontsize=7)
    axs[1, 0].plot(t, tr["goal_px"])
    axs[1, 0].set_yscale("log")
    axs[1, 0].set_title("(d) error to the goal image, mean [px]", fontsize=9)
    axs[1, 1].plot(t, np.array(tr["nu"]), lw=1)
    axs[1, 1].plot(t, np.array(tr["omega"]), "--", lw=1)
    axs[1, 1].set_title("(e) velocity screw (m/s solid, rad/s dashed)", fontsize=9)
    for a in (axs[0, 2], axs[1, 0], axs[1, 1]):
        a.set_xlabel("time [s]")
    axs[1, 2].remove()
    a3 = fig.add_subplot(2, 3, 6, projection="3d")
    xyz = np.array(tr["cam_xyz"])
    if len(xyz):
        a3.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], label="camera")
        a3.scatter(*xyz[0], color="g", label="start")
    a3.scatter(0, 0, 0, color="r", marker="*", s=80, label="goal")
    a3.set_title("(f) camera trajectory [m]", fontsize=9)
    a3.legend(fontsize=7)
    fig.suptitle("Fig. 5.11: the potential field with the visibility constraint, planned and tracked", fontsize=10)
    fig.savefig(out / "fig5_11_potential_field.png", dpi=110)
    plt.close(fig)


def _plot_second_start(learnt, points, K, size, distance_m: float, path: Path) -> None:
    """Fig. 5.13: start and goal images, image trajectories and camera paths before and after Q-learning."""
    from visnav.experiments.figures import plt  # noqa: PLC0415

    W, H = size
    goal_px, _ = project_points(np.zeros(6), points, K)
    fig = plt.figure(figsize=(14, 3.8), layout="constrained")
    before, after = learnt.paths[0], learnt.path
    panels = (("(a) start image", before.pixels[:1]), ("(b) goal image", goal_px[None]))
    for i, (title, px) in enumerate(panels):
        a = fig.add_subplot(1, 4, i + 1)
        a.plot(px[0, :, 0], px[0, :, 1], "o", color="g" if i == 0 else "r")
        a.set_title(title, fontsize=9)
    a = fig.add_subplot(1, 4, 3)
    for planned, style, label in ((before, "-", "potential field"), (after, "--", "after Q-learning")):
        traj = image_trajectory(planned.poses, goal_px, K, [0.0, 0.0, 1.0], distance_m)
        for j in range(traj.shape[1]):
            a.plot(traj[:, j, 0], traj[:, j, 1], style, lw=1, color=f"C{j}", label=label if j == 0 else None)
    a.legend(fontsize=7)
    a.set_title("(c) image trajectories", fontsize=9)
    for a in fig.axes:
        a.add_patch(plt.Rectangle((0, 0), W, H, fill=False, color="k", lw=1.2))
        a.set_xlim(-10, W + 10)
        a.set_ylim(H + 10, -10)
        a.set_aspect("equal")
    a3 = fig.add_subplot(1, 4, 4, projection="3d")
    for p, label in ((before, "potential field"), (after, f"after Q-learning ({learnt.episodes} episodes)")):
        a3.plot(p.poses[:, 0], p.poses[:, 1], p.poses[:, 2], label=label)
    a3.scatter(0, 0, 0, color="r", marker="*", s=80, label="goal")
    a3.set_title("(d) camera trajectory (goal frame, m)", fontsize=9)
    a3.legend(fontsize=7)
    fig.suptitle("Fig. 5.13: a second start", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_random(table: dict, methods, path: Path) -> None:
    """Per method and condition: convergence, runs with a point out of view, the path ratio's median and the
    commanded screw's energy (medians over the converged runs, bars to the 90th percentile)."""
    from visnav.experiments.figures import plt  # noqa: PLC0415

    conds = list(table)
    fig, axs = plt.subplots(1, 4, figsize=(15, 3.8), layout="constrained")
    x = np.arange(len(methods))
    w = 0.8 / max(len(conds), 1)
    for ci, cond in enumerate(conds):
        rows = [table[cond][m] for m in methods]
        off = x + (ci - (len(conds) - 1) / 2) * w
        axs[0].bar(off, [r["convergence_rate"] for r in rows], w, label=cond)
        axs[1].bar(off, [r["left_view"] for r in rows], w, label=cond)
        for ax, key in ((axs[2], "path_ratio"), (axs[3], "energy")):
            med = np.array([np.nan if r[key]["median"] is None else r[key]["median"] for r in rows])
            p90 = np.array([np.nan if r[key]["p90"] is None else r[key]["p90"] for r in rows])
            ax.bar(off, med, w, yerr=[np.zeros_like(med), np.nan_to_num(p90 - med)], capsize=2, label=cond)
    titles = ("converged (mean error < 1 px)", "runs with a point out of the image",
              "camera path / straight line (median, to p90)", "screw energy sum |dv|^2 (median, to p90)")
    for ax, title in zip(axs, titles, strict=True):
        ax.set_xticks(x, [m.replace("_", " ") for m in methods], rotation=35, fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    axs[3].set_yscale("log")
    fig.suptitle("Random large displacements: the classical laws against the potential field", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_learning(learnt, out: Path) -> None:
    from visnav.experiments.figures import plt  # noqa: PLC0415

    fig = plt.figure(figsize=(11, 4.2), layout="constrained")
    a = fig.add_subplot(1, 2, 1)
    ep = np.arange(len(learnt.energies))
    a.plot(ep, [e["acceleration"] for e in learnt.energies], "o-", label="sum dF^T dF (eq. 5.41, discrete)")
    a.set_xlabel("episode (0: the potential field)")
    a.set_ylabel("energy")
    a.set_xticks(ep)
    a.legend(fontsize=7)
    a.set_title(f"Q-learning: {learnt.episodes} episodes, {'converged' if learnt.converged else 'not converged'}",
                fontsize=9)
    a3 = fig.add_subplot(1, 2, 2, projection="3d")
    for path, label in ((learnt.paths[0], "potential field"), (learnt.path, f"learnt (episode {learnt.best})")):
        a3.plot(path.poses[:, 0], path.poses[:, 1], path.poses[:, 2], label=label)
    a3.scatter(0, 0, 0, color="r", marker="*", s=80, label="goal")
    a3.set_title("camera trajectory (goal frame, m)", fontsize=9)
    a3.legend(fontsize=7)
    fig.suptitle("Fig. 5.12: Q-learning over the potential field", fontsize=10)
    fig.savefig(out / "fig5_12_q_learning.png", dpi=110)
    plt.close(fig)
