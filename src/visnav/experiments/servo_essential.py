"""``visnav eval servo-essential``: servoing on a scene that is not planar
with the essential matrix (thesis Sect. 4.4), on the free-flying 512 x 512
camera, against the homography pipeline on the same scene.

The target is a cloud of points spread in depth. Per control step:

* **the model**: a homography and an essential matrix are fitted to the
  matches with the goal view and Torr's GRIC keeps one
  (:func:`visnav.geometry.epipolar.choose_model`). Away from the goal the
  depth spread makes the essential matrix win; near it (little
  translation) the homography does, as it must when the baseline vanishes.
* **essential**: ``R`` and the direction of ``t`` (``X_cur = R X_goal +
  t``, :func:`~visnav.geometry.epipolar.estimate_essential`); the inliers
  are triangulated (:func:`cv2.triangulatePoints`) with a unit baseline,
  and the scale comes from the believed distance of the target at the goal
  (``d*``, 10 % off as in the other servo runs): ``t`` is scaled so that
  the triangulated median depth in the goal view equals ``d*``. The
  position-based law ``nu = lambda t``, ``omega = lambda theta u`` drives
  the camera, and the triangulated depths are kept for the end game.
* **near the goal** (the homography wins): an image-based servo on all
  points with the depths last triangulated (an IBVS with depth estimates
  converges to the goal image exactly, whatever small errors they have).

The comparison (``homography``): the planar pipeline of ``eval
servo-sim`` (one homography of all points, its decomposition, the 3-D law)
on the same cloud. A homography cannot map a scene with depth exactly, so
its pose is biased by the parallax.

Convergence: mean pixel error under 1 px with ``|nu| < 1 mm/s`` and
``|omega| < 0.1 deg/s``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from visnav.control.laws import law_3d, law_ibvs
from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.geometry.epipolar import choose_model, triangulate
from visnav.geometry.homography import decompose, select_by_normal_prior, select_by_previous
from visnav.geometry.rotation import angle_axis_from_matrix
from visnav.sim.camera_sim import FreeCamera, look_at

__all__ = ["EssentialServoConfig", "run_essential_servo", "eval_servo_essential", "LAWS"]

LAWS = ("essential", "homography")


@dataclass(frozen=True)
class EssentialServoConfig:
    """One task: ``n_points`` points uniformly in a box of
    ``target_size_m`` by ``target_size_m`` by ``depth_spread_m`` around the
    origin; the goal camera looks down the world z axis from
    ``goal_distance_m``; the start as in :class:`~visnav.experiments.servo_sim.ServoConfig`."""

    law: str = "essential"
    n_points: int = 40
    target_size_m: float = 0.4
    depth_spread_m: float = 0.4
    goal_distance_m: float = 1.0
    start_eye_m: tuple[float, float, float] = (0.3, -0.2, 1.35)
    start_target_m: tuple[float, float, float] = (0.03, -0.02, 0.0)
    start_roll_deg: float = 30.0
    gain: float = 0.6
    d_goal_error: float = 0.1
    noise_px: float = 0.0
    max_iterations: int = 800
    seed: int = 0

    def validate(self) -> None:
        if self.law not in LAWS:
            raise InvalidInputError(f"law must be one of {LAWS}, got {self.law!r}")
        if self.n_points < 8 or self.depth_spread_m < 0 or self.max_iterations < 1:
            raise InvalidInputError("n_points >= 8, depth_spread_m >= 0 and max_iterations >= 1 are needed")


def _triangulated_depths(K: np.ndarray, R: np.ndarray, t_unit: np.ndarray, a: np.ndarray, b: np.ndarray):
    """Depths (N,) of the matches in the goal view ``a`` and the current
    view ``b`` (px) for the pose ``X_cur = R X_goal + t_unit`` (a unit
    baseline): ``(Z_goal, Z_cur)``."""
    X = triangulate(K, R, t_unit, a, b)
    return X[:, 2], (X @ R.T + t_unit)[:, 2]


def run_essential_servo(cfg: EssentialServoConfig) -> dict:
    """One servo run; returns its trace (times, error, velocity, camera
    positions, the model used) and outcome."""
    cfg.validate()
    rng = np.random.default_rng(cfg.seed)
    s, dz = cfg.target_size_m / 2, cfg.depth_spread_m / 2
    pts = np.c_[rng.uniform(-s, s, (cfg.n_points, 2)), rng.uniform(-dz, dz, cfg.n_points)]
    goal = look_at((0.0, 0.0, cfg.goal_distance_m), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    start = look_at(cfg.start_eye_m, cfg.start_target_m, up=(0.0, 1.0, 0.0), roll=math.radians(cfg.start_roll_deg))
    cam_goal = FreeCamera.thesis_camera(goal)
    px_goal, _, vis_goal = cam_goal.observe(pts)
    if not vis_goal.all():
        raise DegenerateGeometryError("target not fully visible from the goal pose")
    cam = FreeCamera.thesis_camera(start, noise_px=cfg.noise_px, rng=rng)
    K = cam.K
    Kinv = np.linalg.inv(K)
    d_hat = cfg.goal_distance_m * (1 + cfg.d_goal_error)
    Z_est = np.full(len(pts), d_hat)  # the end game's depths, replaced by each triangulation
    trace = {"t": [], "error_px": [], "nu": [], "omega": [], "cam_xyz": [], "model": []}
    prev, converged, it = None, False, 0
    for it in range(cfg.max_iterations):
        px, _, vis = cam.observe(pts)
        if vis.sum() < 8:
            break
        err = float(np.linalg.norm(px[vis] - px_goal[vis], axis=1).mean())
        a, b = px_goal[vis], px[vis]
        if cfg.law == "homography":
            G, _ = cv2.findHomography(a, b, 0)
            if G is None:
                break
            sols = decompose(G, K=K, points_ref=a)
            sol = select_by_normal_prior(sols, np.array([0.0, 0.0, 1.0])) if prev is None else select_by_previous(sols, prev)
            prev = sol
            nu, om = law_3d(sol.R, sol.t_over_d, d_hat, lambda_v=cfg.gain, lambda_w=cfg.gain)
            model = "homography"
        else:
            try:
                choice = choose_model(a, b, K, sigma_px=max(cfg.noise_px, 0.5))
            except DegenerateGeometryError:
                choice = None
            if choice is not None and choice.model == "essential" and choice.essential.in_front >= 8:
                e = choice.essential
                inl = e.inliers
                Zg, Zc = _triangulated_depths(K, e.R, e.t, a[inl], b[inl])
                ok = (Zg > 0) & (Zc > 0)
                if ok.sum() < 8:
                    break
                scale = d_hat / float(np.median(Zg[ok]))
                Z_now = np.full(int(vis.sum()), np.nan)
                Z_now[np.flatnonzero(inl)[ok]] = Zc[ok] * scale
                Z_vis = Z_est[vis]
                Z_vis[np.isfinite(Z_now)] = Z_now[np.isfinite(Z_now)]
                Z_est[vis] = Z_vis
                nu, om = law_3d(e.R, e.t * scale / d_hat, d_hat, lambda_v=cfg.gain, lambda_w=cfg.gain)
                model = "essential"
            else:  # little translation left: the image-based end game with the depths triangulated last
                m_cur = np.c_[b, np.ones(len(b))] @ Kinv.T
                m_goal = np.c_[a, np.ones(len(a))] @ Kinv.T
                nu, om = law_ibvs(m_cur[:, :2], m_goal[:, :2], Z_est[vis], lam=cfg.gain)
                model = "image-based"
        trace["t"].append(it * cam.dt)
        trace["error_px"].append(err)
        trace["nu"].append(nu.tolist())
        trace["omega"].append(om.tolist())
        trace["cam_xyz"].append(cam.world_from_cam[:3, 3].tolist())
        trace["model"].append(model)
        if err < 1.0 and np.linalg.norm(nu) < 1e-3 and np.linalg.norm(om) < math.radians(0.1):
            converged = True
            break
        cam.step(nu, om)
    T_err = np.linalg.inv(goal) @ cam.world_from_cam
    models = trace["model"]
    return {"law": cfg.law, "converged": converged, "iterations": it + 1,
            "final_error_px": float(trace["error_px"][-1]) if trace["error_px"] else None,
            "final_translation_error_mm": float(np.linalg.norm(T_err[:3, 3]) * 1000),
            "final_rotation_error_deg": float(np.degrees(np.linalg.norm(angle_axis_from_matrix(T_err[:3, :3])))),
            "steps_by_model": {m: models.count(m) for m in sorted(set(models))}, "trace": trace}


def _plot(runs: dict, path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    for name, res in runs.items():
        t = np.array(res["trace"]["t"])
        axes[0].semilogy(t, np.maximum(np.array(res["trace"]["error_px"]), 1e-3), label=name)
        xyz = np.array(res["trace"]["cam_xyz"])
        axes[2].plot(xyz[:, 0], xyz[:, 2], label=name)
    axes[0].axhline(1.0, color="grey", ls=":", label="1 px")
    axes[0].set(xlabel="time (s)", ylabel="mean pixel error (px, log)", title="error norm")
    axes[0].legend(fontsize=8)
    ess = runs.get("essential")
    if ess is not None:
        t = np.array(ess["trace"]["t"])
        V = np.hstack([np.array(ess["trace"]["nu"]), np.array(ess["trace"]["omega"])])
        for k, lab in enumerate(("nu_x", "nu_y", "nu_z", "omega_x", "omega_y", "omega_z")):
            axes[1].plot(t, V[:, k], label=lab, ls="-" if k < 3 else "--")
        switch = [k for k, m in enumerate(ess["trace"]["model"]) if m != "essential"]
        if switch:
            axes[1].axvline(t[switch[0]], color="grey", ls=":", label="end game (H wins the GRIC)")
        axes[1].set(xlabel="time (s)", ylabel="m/s, rad/s", title="velocity screw (essential)")
        axes[1].legend(fontsize=7, ncol=2)
    axes[2].scatter([0.0], [1.0], marker="*", s=120, color="k", label="goal")
    axes[2].set(xlabel="x (m)", ylabel="z (m)", title="camera path (world, seen from the side)")
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def eval_servo_essential(out_dir: str | Path, *, progress: bool = True, noise_px: float = 0.0) -> dict:
    """Both laws on the same non-planar target, and the essential law with
    image noise; ``servo_essential.json`` and ``servo_essential.png`` in ``out_dir``."""
    out = prepare_out_dir(out_dir)
    say = Progress("servo-essential", progress)
    t0 = time.perf_counter()
    runs = {}
    for name, cfg in (("essential", EssentialServoConfig(noise_px=noise_px)),
                      ("homography", EssentialServoConfig(law="homography", noise_px=noise_px)),
                      ("essential_noise_0.1px", EssentialServoConfig(noise_px=0.1, seed=3))):
        res = run_essential_servo(cfg)
        runs[name] = res
        say(f"{name}: {'converged' if res['converged'] else 'NOT converged'} in {res['iterations']} iterations, "
            f"final {res['final_error_px']:.2f} px, {res['final_translation_error_mm']:.1f} mm from the goal "
            f"(steps by model: {res['steps_by_model']})")
    _plot({k: v for k, v in runs.items() if k in ("essential", "homography")}, out / "servo_essential.png")
    payload = {"experiments": {k: {kk: vv for kk, vv in v.items() if kk != "trace"} for k, v in runs.items()},
               "scene": {"points": EssentialServoConfig().n_points, "box_m": [0.4, 0.4, 0.4]},
               "convergence_rule": "mean pixel error < 1 px and |nu| < 1 mm/s and |omega| < 0.1 deg/s",
               "figures": ["servo_essential.png"], "wall_time_s": time.perf_counter() - t0, "versions": versions()}
    write_json(out / "servo_essential.json", payload)
    return payload
