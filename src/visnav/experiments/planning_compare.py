"""Random large displacements of the free-flying camera: the potential-field
planner (with and without Q-learning) against the classical servo laws.

Each case is a start pose ``Y0 = (t, u theta)`` of the camera in the goal
camera's frame (the target: the four-point square of
:mod:`visnav.experiments.eval_planning`), drawn by
:func:`sample_displacements`: a start that sees the whole target, at up to
``max_translation_m`` from the goal and turned by up to
``max_rotation_deg`` (mostly about the optical axis, since the target must
stay in view); the kept set's ranges are reported.

Methods, each from the same start and the same images:

``3d``, ``2half_d``, ``ibvs``, ``visibility``
    :func:`visnav.experiments.servo_sim.servo_to_goal`: a homography per
    period, its decomposition, the law (PBVS; Malis et al. 1999; IBVS with
    depths from the homography; App. B's law).
``potential``, ``potential_q``
    the start pose from the first image's homography decomposition (the
    plane's distance believed ``d_error`` off, the same for all methods),
    the path of :func:`~visnav.planning.camera_path.learn_camera_path`
    (episode 0 is the potential field alone; the learnt path is the episode
    of least energy; the same number of poses, so their energies compare), its image
    trajectory, and the feed-forward tracking servo of
    :func:`visnav.experiments.eval_planning.track_trajectory`.

Per run: converged (the mean error to the goal image below ``converged_px``
at some period, the same rule for every method),
whether a point ever left the image, the least distance of a point to the
border (px), the camera centre's path over the straight line from start to
goal, the energy of the commanded velocity screw ``sum |v_{k+1} - v_k|^2``
(the discrete acceleration of eq. 5.41 on what the camera was told to do;
``v`` in m/s and rad/s), and the periods. Each condition (``ideal``: exact
images and calibration; ``noisy``: ``noise_px`` of image noise and a
``focal_error`` in the believed focal length) runs every method on every
case.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from visnav.errors import InvalidInputError
from visnav.geometry.homography import decompose, select_by_normal_prior
from visnav.geometry.rotation import angle_axis_from_matrix, matrix_from_angle_axis
from visnav.planning.camera_path import (
    CameraPathConfig,
    QLearningConfig,
    image_trajectory,
    learn_camera_path,
    project_points,
)
from visnav.sim.camera_sim import FreeCamera

__all__ = ["RandomSetConfig", "METHODS", "sample_displacements", "run_case", "compare_random", "scene_for",
           "camera_at"]

METHODS = ("3d", "2half_d", "ibvs", "visibility", "potential", "potential_q")


@dataclass(frozen=True)
class RandomSetConfig:
    """The random set (module docs). ``count`` cases from ``seed``; the
    laws' ``law_gain`` (1/s) and ``max_iterations`` periods; the tracking
    servo's gain and settling come from the planning config; ``workers``
    processes (0: one per core)."""

    count: int = 200
    seed: int = 0
    max_rotation_deg: float = 150.0
    min_translation_m: float = 0.05
    max_translation_m: float = 0.6
    margin_px: float = 10.0
    noise_px: float = 0.5
    focal_error: float = 0.05
    d_error: float = 0.1
    law_gain: float = 0.8
    max_iterations: int = 1500
    methods: tuple[str, ...] = METHODS
    workers: int = 0

    def validate(self) -> None:
        if self.count < 0 or self.workers < 0 or self.max_iterations < 1:
            raise InvalidInputError("count and workers must be >= 0 and max_iterations >= 1")
        if not (0 < self.max_rotation_deg <= 180 and 0 <= self.min_translation_m <= self.max_translation_m
                and self.margin_px >= 0 and self.noise_px >= 0 and self.law_gain > 0 and self.d_error > -1):
            raise InvalidInputError("rotation in (0, 180] deg, 0 <= min <= max translation, margin, noise >= 0, "
                                    "law_gain > 0 and d_error > -1 are needed")
        unknown = set(self.methods) - set(METHODS)
        if unknown or not self.methods:
            raise InvalidInputError(f"unknown methods {sorted(unknown)}; choose from {', '.join(METHODS)}")


@dataclass(frozen=True)
class _Scene:
    points: np.ndarray
    K: np.ndarray
    size: tuple[int, int]
    distance_m: float
    path: CameraPathConfig = field(default_factory=CameraPathConfig)
    learning: QLearningConfig = field(default_factory=QLearningConfig)
    track_gain: float = 2.0
    settle_steps: int = 250
    converged_px: float = 1.0


def scene_for(cfg, points: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> _Scene:
    """The random set's scene from a :class:`~visnav.experiments.eval_planning.PlanningEvalConfig`:
    its target ``points`` (N, 3; goal frame), planner, Q-learning and tracking settings."""
    return _Scene(np.asarray(points, float), np.asarray(K, float), tuple(size), cfg.target_distance_m, cfg.path,
                  cfg.learning, cfg.gain, cfg.settle_steps, cfg.converged_px)


def _look_from(eye: np.ndarray, target: np.ndarray, roll: float) -> np.ndarray:
    """goal_from_cam rotation (3, 3) of a camera at ``eye`` whose optical axis passes through ``target``,
    turned by ``roll`` (rad) about that axis."""
    z = target - eye
    z = z / np.linalg.norm(z)
    a = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(a, z)
    x = x / np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return R @ matrix_from_angle_axis([0.0, 0.0, roll])


def sample_displacements(cfg: RandomSetConfig, points: np.ndarray, K: np.ndarray, size: tuple[int, int],
                         plane_distance_m: float) -> np.ndarray:
    """``cfg.count`` start poses ``Y0`` (count, 6; metres, radians) for the
    target ``points`` (N, 3; goal camera frame) on the plane ``Z =
    plane_distance_m``: the camera centre at a uniform direction and a
    uniform distance in ``[min_translation_m, max_translation_m]`` from the
    goal's, in front of the plane; its optical axis through a point within
    ``0.15`` of the target's width of its centre (uniform in a square);
    turned about that axis by a uniform angle. Kept when the rotation from
    the goal is at most ``max_rotation_deg`` and the whole target is in
    view ``margin_px`` inside the image. Deterministic in ``cfg.seed``."""
    rng = np.random.default_rng(cfg.seed)
    W, H = size
    P = np.asarray(points, float)
    centre = P.mean(axis=0)
    width = float(np.ptp(P[:, :2], axis=0).max())
    out: list[np.ndarray] = []
    tries = 0
    while len(out) < cfg.count:
        tries += 1
        if tries > 10_000 * max(cfg.count, 1):
            raise InvalidInputError("no start keeps the target in view; lower the rotation or translation range")
        d = rng.normal(size=3)
        t = d / np.linalg.norm(d) * rng.uniform(cfg.min_translation_m, cfg.max_translation_m)
        if t[2] > plane_distance_m - 0.1:
            continue
        aim = centre + np.r_[rng.uniform(-0.15, 0.15, 2) * width, 0.0]
        rv = angle_axis_from_matrix(_look_from(t, aim, rng.uniform(-math.pi, math.pi)))
        if np.degrees(np.linalg.norm(rv)) > cfg.max_rotation_deg:
            continue
        Y = np.r_[t, rv]
        px, Z = project_points(Y, P, K)
        m = cfg.margin_px
        if (Z > 0.05).all() and (px[:, 0] >= m).all() and (px[:, 0] <= W - 1 - m).all() \
                and (px[:, 1] >= m).all() and (px[:, 1] <= H - 1 - m).all():
            out.append(Y)
    return np.array(out).reshape(-1, 6)


def camera_at(Y) -> np.ndarray:
    """world_from_cam (4, 4) of the camera at pose ``Y`` (6,), the goal camera's frame as the world."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_angle_axis(np.asarray(Y)[3:])
    T[:3, 3] = np.asarray(Y)[:3]
    return T


def _screw_energy(nu: list, omega: list) -> float:
    v = np.c_[np.asarray(nu, float).reshape(-1, 3), np.asarray(omega, float).reshape(-1, 3)]
    return float(np.sum(np.diff(v, axis=0) ** 2)) if len(v) > 1 else 0.0


def _path_ratio(xyz: list, start: np.ndarray) -> float:
    p = np.asarray(xyz, float).reshape(-1, 3)
    straight = float(np.linalg.norm(start))
    if len(p) < 2 or straight <= 0:
        return math.nan
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) / straight


def _border(pixels: list, size: tuple[int, int]) -> float:
    p = np.asarray(pixels, float).reshape(-1, 2)
    if not len(p):
        return -math.inf
    W, H = size
    return float(np.min(np.minimum.reduce([p[:, 0], W - 1 - p[:, 0], p[:, 1], H - 1 - p[:, 1]])))


def _estimate_start(cam: FreeCamera, scene: _Scene, px_goal: np.ndarray, d_hat: float) -> tuple[np.ndarray, np.ndarray]:
    """The start pose ``Y0`` and the target's points (goal frame) as the
    camera believes them: the first image's homography, decomposed with the
    believed ``K`` and plane distance ``d_hat``."""
    px, _, _ = cam.observe(scene.points)
    G, _ = cv2.findHomography(px_goal, px, 0)
    sol = select_by_normal_prior(decompose(G, K=cam.K, points_ref=px_goal), [0.0, 0.0, 1.0])
    R_gc = sol.R.T
    Y0 = np.r_[-R_gc @ (np.asarray(sol.t_over_d, float) * d_hat), angle_axis_from_matrix(R_gc)]
    rays = np.c_[px_goal, np.ones(len(px_goal))] @ np.linalg.inv(cam.K).T
    n = sol.n if sol.n is not None else np.array([0.0, 0.0, 1.0])
    points = rays * (d_hat / (rays @ n))[:, None]
    return Y0, points


def _run_planner(Y_true: np.ndarray, scene: _Scene, cam: FreeCamera, d_hat: float) -> dict:
    """Both planner methods from one learnt path (module docs)."""
    from visnav.experiments.eval_planning import track_trajectory  # noqa: PLC0415

    cam0 = FreeCamera.thesis_camera(np.eye(4))
    px_goal, _, _ = cam0.observe(scene.points)
    Y0, believed = _estimate_start(cam, scene, px_goal, d_hat)
    learnt = learn_camera_path(Y0, believed, cam.K, scene.size, scene.path, scene.learning)
    out = {}
    start_T = cam.world_from_cam.copy()
    for method, path, energy in (("potential", learnt.paths[0], learnt.energies[0]),
                                 ("potential_q", learnt.path, learnt.energy)):
        cam.world_from_cam = start_T.copy()
        row = {"planned_converged": bool(path.converged), "plan_energy": energy["acceleration"],
               "plan_translation_m": float(np.linalg.norm(np.diff(path.poses[:, :3], axis=0), axis=1).sum()),
               "episodes": learnt.episodes if method == "potential_q" else 0,
               "best_episode": learnt.best if method == "potential_q" else 0}
        if not path.converged:
            out[method] = row | {"converged": False, "left_view": False, "min_border_px": path.min_border_px,
                                 "path_ratio": math.nan, "energy": math.nan, "periods": 0}
            continue
        desired = image_trajectory(path.poses, px_goal, cam.K, [0.0, 0.0, 1.0], d_hat)
        depths = np.array([project_points(Y, believed, cam.K)[1] for Y in path.poses])
        run = track_trajectory(cam, scene.points, desired, depths, scene.track_gain, scene.settle_steps,
                               scene.converged_px)
        tr = run["trace"]
        out[method] = row | {"converged": bool(run["converged"]), "left_view": bool(run["left_view"]),
                             "min_border_px": _border(tr["tracked"], scene.size),
                             "path_ratio": _path_ratio(tr["cam_xyz"] + [cam.world_from_cam[:3, 3].tolist()], Y_true[:3]),
                             "energy": _screw_energy(tr["nu"], tr["omega"]), "periods": run["periods"],
                             "max_tracking_px": float(max(tr["tracking_px"], default=math.inf))}
    return out


def run_case(Y0: np.ndarray, scene: _Scene, cfg: RandomSetConfig, condition: str, case: int) -> dict:
    """Every method of ``cfg.methods`` from start ``Y0`` (6,) under
    ``condition`` (``ideal`` or ``noisy``); one row per method."""
    from visnav.experiments.servo_sim import servo_to_goal  # noqa: PLC0415

    noisy = condition == "noisy"
    K_bel = scene.K.copy()
    if noisy:
        K_bel[0, 0] *= 1 + cfg.focal_error
        K_bel[1, 1] *= 1 + cfg.focal_error
    d_hat = scene.distance_m * (1 + cfg.d_error)

    def camera(offset: int) -> FreeCamera:
        rng = np.random.default_rng([cfg.seed, case, offset])
        return FreeCamera.thesis_camera(camera_at(Y0), noise_px=cfg.noise_px if noisy else 0.0, K_believed=K_bel,
                                        rng=rng)

    rows = {}
    for j, law in enumerate(m for m in cfg.methods if not m.startswith("potential")):
        res = servo_to_goal(law, camera(j), scene.points, np.eye(4), d_hat, gain=cfg.law_gain,
                            max_iterations=cfg.max_iterations, converged_px=scene.converged_px, at_rest=False)
        tr = res["trace"]
        rows[law] = {"converged": bool(res["converged"]), "left_view": res["max_points_out_of_view"] > 0,
                     "min_border_px": _border(tr.pixels, scene.size),
                     "path_ratio": _path_ratio(tr.cam_xyz, Y0[:3]), "energy": _screw_energy(tr.nu, tr.omega),
                     "periods": res["iterations"]}
    if any(m.startswith("potential") for m in cfg.methods):
        planned = _run_planner(Y0, scene, camera(len(METHODS)), d_hat)
        rows |= {m: planned[m] for m in cfg.methods if m in planned}
    return {"case": case, "condition": condition, "start": Y0.tolist(), "methods": rows}


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not len(v):
        return {"mean": None, "std": None, "median": None, "p90": None}
    return {"mean": float(v.mean()), "std": float(v.std()), "median": float(np.median(v)),
            "p90": float(np.percentile(v, 90))}


def summarize(rows: list[dict], methods) -> dict:
    """Per condition and method: the convergence rate, the runs in which a
    point left the image, the least border distance, and statistics of the
    path ratio, energy and periods over the converged runs."""
    table: dict = {}
    for cond in sorted({r["condition"] for r in rows}):
        rs = [r for r in rows if r["condition"] == cond]
        table[cond] = {}
        for m in methods:
            ms = [r["methods"][m] for r in rs if m in r["methods"]]
            ok = [x for x in ms if x["converged"]]
            entry = {"runs": len(ms), "converged": len(ok), "convergence_rate": len(ok) / max(len(ms), 1),
                     "left_view": sum(bool(x["left_view"]) for x in ms),
                     "min_border_px": min((x["min_border_px"] for x in ms), default=None),
                     "path_ratio": _stats(x["path_ratio"] for x in ok),
                     "energy": _stats(x["energy"] for x in ok),
                     "periods": _stats(x["periods"] for x in ok)}
            if m.startswith("potential"):
                entry["plan_energy"] = _stats(x["plan_energy"] for x in ms)
                entry["plan_translation_m"] = _stats(x["plan_translation_m"] for x in ms)
            if m == "potential_q":
                entry["episodes"] = _stats(x["episodes"] for x in ms)
            table[cond][m] = entry
        if {"potential", "potential_q"} <= set(methods):
            # paired: the same start, before and after learning
            pairs = [(r["methods"]["potential"], r["methods"]["potential_q"]) for r in rs]
            e = [(b["plan_energy"] - a["plan_energy"]) / a["plan_energy"] for a, b in pairs if a["plan_energy"] > 0]
            ln = [(b["plan_translation_m"] - a["plan_translation_m"]) / a["plan_translation_m"]
                  for a, b in pairs if a["plan_translation_m"] > 0]
            both = [(a, b) for a, b in pairs if a["converged"] and b["converged"]]
            table[cond]["q_learning_change"] = {
                "plan_energy_relative": _stats(e), "plan_translation_relative": _stats(ln),
                "cases_energy_lower": sum(x < 0 for x in e), "cases_path_shorter": sum(x < 0 for x in ln),
                "cases_learnt_path_kept": sum(b["best_episode"] > 0 for _, b in pairs), "cases": len(pairs),
                "executed_path_ratio_relative": _stats((b["path_ratio"] - a["path_ratio"]) / a["path_ratio"]
                                                       for a, b in both),
                "executed_energy_relative": _stats((b["energy"] - a["energy"]) / a["energy"]
                                                   for a, b in both if a["energy"] > 0)}
    return table


def compare_random(cfg: RandomSetConfig, scene: _Scene, *, conditions=("ideal", "noisy"), say=None) -> dict:
    """Sample the set and run every case under every condition (in
    ``cfg.workers`` processes); returns the starts' ranges, the per-run
    rows and :func:`summarize`'s table."""
    cfg.validate()
    starts = sample_displacements(cfg, scene.points, scene.K, scene.size, scene.distance_m)
    jobs = [(Y, c, i) for c in conditions for i, Y in enumerate(starts)]
    rows: list[dict] = []
    workers = cfg.workers or (len(__import__("os").sched_getaffinity(0)) or 1)
    bar = say.bar(len(jobs), "cases") if say is not None else None
    if workers > 1 and len(jobs) > 1:
        with cf.ProcessPoolExecutor(workers) as pool:
            futs = [pool.submit(run_case, Y, scene, cfg, c, i) for Y, c, i in jobs]
            for f in futs:
                rows.append(f.result())
                if bar is not None:
                    bar.step(f"{rows[-1]['condition']} case {rows[-1]['case']}")
    else:
        for Y, c, i in jobs:
            rows.append(run_case(Y, scene, cfg, c, i))
            if bar is not None:
                bar.step(f"{c} case {i}")
    if bar is not None:
        bar.close()
    angles = np.degrees(np.linalg.norm(starts[:, 3:], axis=1)) if len(starts) else np.zeros(0)
    trans = np.linalg.norm(starts[:, :3], axis=1) if len(starts) else np.zeros(0)
    ranges = {"rotation_deg": _stats(angles) | {"max": float(angles.max()) if len(angles) else None},
              "translation_m": _stats(trans) | {"max": float(trans.max()) if len(trans) else None}}
    return {"cases": len(starts), "starts": ranges, "table": summarize(rows, cfg.methods), "runs": rows}
