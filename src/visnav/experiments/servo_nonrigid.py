"""``visnav eval servo-nonrigid``: servoing on a non-rigid target with
space-time curves (thesis App. A), on the free-flying 512 x 512 camera.

The target: points that move periodically, each on its own planar closed
curve (its plane's orientation and its period differ from the others'),
as the representative points of a deforming object would. At every control
step the camera watches each point for 1.5 of its periods (the paper's
assumption of a camera fast enough to see a cycle per step) and turns the
track into a space-time curve (:mod:`visnav.vision.spacetime`): the
current curves are identified with the desired view's by period and shape,
each pair gives a homography without point correspondences
(:func:`visnav.geometry.contour.homography_from_curves`), the homographies
give the reliable one through the rank-4 subspace and the weights of App.
B (:func:`visnav.geometry.multiplane.robust_homography`), whose
decomposition drives the hybrid law of App. A eq. 7
(:func:`visnav.control.laws.law_visibility`, with ``Z`` and ``d`` from
``det H``).

Runs:

``appA_fig8_servo``
    the positioning task: curve error, velocity screw, camera path (Fig. 8).
``appA_fig4_switching``
    the camera's way crosses the plane of curve A; one reference curve at a
    time switches to another when it degenerates, and the velocity screw
    jumps, against the reliable homography (Fig. 4).
``appA_fig9_noise``
    image noise sigma = 0.1 px and a 5 % focal-length error (Fig. 9).
``appA_fig10_*``
    harder starts: a large roll, and a start whose camera centre lies near
    the plane of one curve (Fig. 10).
``rendered_estimation``
    the target rendered by MuJoCo (a coloured sphere on each moving point,
    256 x 256 frames at 50 Hz), the markers found in the first frame and
    tracked with pyramidal KLT: the relative pose of the goal view from
    two starts through space-time curves, against the truth, and against
    a rigid homography of the markers at one instant of each view.
``baseline_rigid-homography``, ``baseline_rigid-points``
    servos that assume a rigid scene, on the same frames: the points'
    positions at the current instant matched to their positions in the
    desired view, through one homography and the same law, or by an
    image-based servo on the points. The points keep moving, so their
    targets are wrong: they must lose.

Convergence: the mean distance of the desired curves to the current
curves (each desired sample to the nearest current sample) under 1 px,
with ``|nu| < 1 mm/s`` and ``|omega| < 0.1 deg/s``; with image noise, where
the velocity screw never vanishes, under 1 px for 2 s while the camera
moved less than 2 mm.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from visnav.control.laws import law_3d, law_ibvs, law_visibility
from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.geometry.contour import homography_from_curves, weighted_dlt
from visnav.geometry.homography import decompose, normalize_homography, select_by_normal_prior, select_by_previous
from visnav.geometry.multiplane import PlaneObservation, robust_homography
from visnav.sim.camera_sim import FreeCamera, look_at
from visnav.vision.spacetime import SpaceTimeCurve, curves_from_tracks, identify_curves

__all__ = ["NonRigidScene", "NonRigidConfig", "RenderedServoConfig", "run_nonrigid", "rendered_servo", "eval_servo_nonrigid", "MODES"]

MODES = ("robust", "single", "rigid-homography", "rigid-points")
#: a noisy run has converged when its error stayed under 1 px for SETTLE steps (2 s) while the camera moved
#: less than SETTLE_MM over them
SETTLE, SETTLE_MM = 50, 2.0


@dataclass(frozen=True)
class NonRigidScene:
    """Moving points, one per planar curve: ``centers`` and ``normals``
    (world, m), ``radii`` (m), ``lobes`` and ``lobe_depth`` of each closed
    curve ``r(phi) = radius (1 + depth cos(lobes phi))``, ``periods_s`` and
    phases. A point's angle runs unevenly, ``phi = w t + 0.3 sin(w t)``, as
    a beating object's would."""

    centers: tuple = ((-0.12, -0.10, 0.02), (0.13, -0.08, -0.03), (0.10, 0.13, 0.04), (-0.11, 0.12, -0.02))
    normals: tuple = ((0.2, 0.1, 1.0), (-0.3, 0.2, 1.0), (0.1, -0.35, 1.0), (0.35, 0.25, 1.0))
    radii: tuple = (0.05, 0.045, 0.05, 0.04)
    lobes: tuple = (2, 3, 0, 4)
    lobe_depth: tuple = (0.3, 0.25, 0.0, 0.2)
    periods_s: tuple = (0.8, 1.0, 1.25, 1.6)
    phases: tuple = (0.0, 1.0, 2.0, 3.0)

    def position(self, i: int, t: np.ndarray) -> np.ndarray:
        """World positions (len(t), 3) of point ``i`` at times ``t`` (s)."""
        t = np.atleast_1d(np.asarray(t, float))
        n = np.asarray(self.normals[i], float)
        n = n / np.linalg.norm(n)
        a = np.cross(n, [0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        w = 2 * math.pi / self.periods_s[i]
        phi = w * t + 0.3 * np.sin(w * t) + self.phases[i]
        r = self.radii[i] * (1.0 + self.lobe_depth[i] * np.cos(self.lobes[i] * phi))
        return np.asarray(self.centers[i], float) + (r * np.cos(phi))[:, None] * a + (r * np.sin(phi))[:, None] * b

    def __len__(self) -> int:
        return len(self.centers)


@dataclass(frozen=True)
class NonRigidConfig:
    """One positioning task. ``mode``: ``robust`` (App. A), ``single`` (one
    reference curve, switching when it degenerates) or ``rigid`` (the
    baseline). The goal camera looks at the origin from ``goal_distance_m``
    (down the world z axis); the start at ``start_eye_m`` looks at
    ``start_target_m``, rolled by ``start_roll_deg``. ``track_hz`` is the
    frame rate of the fast camera that watches 1.5 periods per step."""

    mode: str = "robust"
    scene: NonRigidScene = field(default_factory=NonRigidScene)
    goal_distance_m: float = 0.7
    start_eye_m: tuple[float, float, float] = (0.2, -0.15, 1.05)
    start_target_m: tuple[float, float, float] = (0.02, -0.02, 0.0)
    start_roll_deg: float = 35.0
    gain: float = 0.6
    d_goal_error: float = 0.1
    noise_px: float = 0.0
    focal_error: float = 0.0
    track_hz: float = 100.0
    max_iterations: int = 600
    seed: int = 0

    def validate(self) -> None:
        if self.mode not in MODES:
            raise InvalidInputError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.track_hz <= 0 or self.max_iterations < 1 or self.gain <= 0:
            raise InvalidInputError("track_hz, max_iterations and gain must be positive")


def _observe_curves(cam: FreeCamera, scene: NonRigidScene, t: float, hz: float) -> tuple[list[SpaceTimeCurve], list]:
    """The space-time curves the camera sees at time ``t`` (it watches each
    point for 1.5 of its periods before ``t``), and the points' pixels at
    ``t`` (None where out of view)."""
    tracks, now = [], []
    for i in range(len(scene)):
        ts = t - np.arange(int(1.5 * scene.periods_s[i] * hz), 0, -1) / hz
        px, _, vis = cam.observe(scene.position(i, ts))
        tracks.append(px if vis.all() else np.full_like(px, np.nan))
        now.append(px[-1] if vis[-1] else None)
    ok = [k for k, tr in enumerate(tracks) if np.isfinite(tr).all()]
    curves = curves_from_tracks([tracks[k] for k in ok], 1.0 / hz)
    return [SpaceTimeCurve(c.points, c.period_s, ok[c.index]) for c in curves], now


def _nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For each point of ``a`` (N, 2) the nearest point of ``b`` (M, 2)."""
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
    return b[np.argmin(d2, axis=1)]


def _curve_error(desired: list[SpaceTimeCurve], current: list[SpaceTimeCurve]) -> float:
    """Mean px distance of each desired curve's samples to the current curve of the same point."""
    cur = {c.index: c.points for c in current}
    errs = [np.linalg.norm(d.points - _nearest(d.points, cur[d.index]), axis=1).mean() for d in desired if d.index in cur]
    return float(np.mean(errs)) if errs else math.inf


def _hybrid_velocity(cfg: NonRigidConfig, H: np.ndarray, prev, obs, now, goal_now, vis, Kinv, d_hat):
    """App. A eq. 7 from the homography ``H`` (Euclidean, goal to current):
    its decomposition (the normal prior first, then the solution nearest
    the previous one), and the law on the centroid of the matched points
    (the curves' samples; for the rigid baseline, the points now and at the
    goal). Returns ``(nu, omega, solution)``."""
    sols = decompose(H)
    sol = select_by_normal_prior(sols, np.array([0.0, 0.0, 1.0])) if prev is None else select_by_previous(sols, prev)
    if cfg.mode == "rigid-homography":
        m_cur = np.c_[np.array([now[k] for k in vis]), np.ones(len(vis))] @ Kinv.T
        m_goal = np.c_[np.array([goal_now[k] for k in vis]), np.ones(len(vis))] @ Kinv.T
    else:
        m_cur = np.vstack([o.m_cur for o in obs])
        m_goal = np.vstack([o.m_goal for o in obs])
    try:
        nu, om = law_visibility(sol.R, sol.t_over_d, sol.n, H, d_hat, m_cur[:, :2].mean(axis=0),
                                m_goal[:, :2].mean(axis=0), lambda_v=cfg.gain, lambda_xy=cfg.gain, lambda_z=cfg.gain)
    except DegenerateGeometryError:
        nu, om = law_3d(sol.R, sol.t_over_d, d_hat, lambda_v=cfg.gain, lambda_w=cfg.gain)
    return nu, om, sol


def run_nonrigid(cfg: NonRigidConfig) -> dict:
    """One servo run; returns its trace (times, curve error, velocity screw,
    camera positions, the weight of each curve) and outcome."""
    cfg.validate()
    scene = cfg.scene
    goal = look_at((0.0, 0.0, cfg.goal_distance_m), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    start = look_at(cfg.start_eye_m, cfg.start_target_m, up=(0.0, 1.0, 0.0), roll=math.radians(cfg.start_roll_deg))
    rng = np.random.default_rng(cfg.seed)
    cam_goal = FreeCamera.thesis_camera(goal)
    desired, goal_now = _observe_curves(cam_goal, scene, 0.0, cfg.track_hz)
    if len(desired) < len(scene):
        raise DegenerateGeometryError("a curve is not in the goal view")
    K_true = cam_goal.intrinsics.K
    K_bel = K_true.copy()
    K_bel[0, 0] *= 1 + cfg.focal_error
    K_bel[1, 1] *= 1 + cfg.focal_error
    cam = FreeCamera.thesis_camera(start, noise_px=cfg.noise_px, rng=rng, K_believed=K_bel)
    Kinv = np.linalg.inv(cam.K)
    d_hat = cfg.goal_distance_m * (1 + cfg.d_goal_error)
    names = [chr(ord("A") + i) for i in range(len(scene))]
    reference = 0  # the single-curve mode's current curve
    trace = {"t": [], "error_px": [], "nu": [], "omega": [], "cam_xyz": [], "weights": [], "reference": []}
    prev = None
    converged = False
    stop_reason = "max iterations"
    it = 0
    for it in range(cfg.max_iterations):
        t = it * cam.dt
        current, now = _observe_curves(cam, scene, t, cfg.track_hz)
        err = _curve_error(desired, current)
        rigid = cfg.mode.startswith("rigid")
        obs, idx = [], []
        for i, j in ([] if rigid else identify_curves(desired, current)):  # the rigid baselines use no curves
            d, c = desired[i], current[j]
            try:
                fit = homography_from_curves(d.points, c.points)
            except DegenerateGeometryError:
                continue
            H = normalize_homography(Kinv @ fit.H @ cam.K, positive_det=True)
            m_goal = np.c_[d.points, np.ones(len(d.points))] @ Kinv.T
            mapped = np.c_[d.points, np.ones(len(d.points))] @ fit.H.T
            cur_pts = _nearest(mapped[:, :2] / mapped[:, 2:3], c.points)
            m_cur = np.c_[cur_pts, np.ones(len(cur_pts))] @ Kinv.T
            margin = float(min(c.points.min(), 511 - c.points.max()))
            obs.append(PlaneObservation(H, m_goal, m_cur, 0.0, margin))
            idx.append(d.index)
        if not obs and not rigid:
            stop_reason = "stopped: no curve of the goal view is identified"
            break
        weights = [0.0] * len(scene)
        vis = [k for k in range(len(scene)) if now[k] is not None and goal_now[k] is not None]
        if rigid and len(vis) < 4:
            stop_reason = "stopped: the target is lost"
            break
        if cfg.mode == "rigid-points":  # image-based servo on the points where they are now and where they were
            m_cur = np.c_[np.array([now[k] for k in vis]), np.ones(len(vis))] @ Kinv.T
            m_goal = np.c_[np.array([goal_now[k] for k in vis]), np.ones(len(vis))] @ Kinv.T
            nu, om = law_ibvs(m_cur[:, :2], m_goal[:, :2], np.full(len(vis), d_hat), lam=cfg.gain)
            weights = [1.0 / len(vis) if k in vis else 0.0 for k in range(len(scene))]
        elif cfg.mode == "rigid-homography":
            G = weighted_dlt(np.array([goal_now[k] for k in vis]), np.array([now[k] for k in vis]))
            H = normalize_homography(Kinv @ G @ cam.K, positive_det=True)
            weights = [1.0 / len(vis) if k in vis else 0.0 for k in range(len(scene))]
        elif cfg.mode == "single":
            usable = {k: o for k, o in zip(idx, obs) if np.linalg.det(o.H) > 0.35 and o.margin_px > 20}
            if reference not in usable:
                if not usable:
                    stop_reason = "stopped: no curve is usable"
                    break
                reference = max(usable, key=lambda k: np.linalg.det(usable[k].H))
            H = usable[reference].H
            weights[reference] = 1.0
        else:
            H, lam = robust_homography(obs)
            for k, w in zip(idx, lam):
                weights[k] = float(w)
        if cfg.mode != "rigid-points":
            try:
                nu, om, prev = _hybrid_velocity(cfg, H, prev, obs, now, goal_now, vis, Kinv, d_hat)
            except DegenerateGeometryError as exc:  # no decomposition to servo on: stop where it is
                stop_reason = f"stopped: {exc}"
                break
        trace["t"].append(t)
        trace["error_px"].append(err)
        trace["nu"].append(nu.tolist())
        trace["omega"].append(om.tolist())
        trace["cam_xyz"].append(cam.world_from_cam[:3, 3].tolist())
        trace["weights"].append(weights)
        trace["reference"].append(names[reference] if cfg.mode == "single" else cfg.mode)
        if err < 1.0 and np.linalg.norm(nu) < 1e-3 and np.linalg.norm(om) < math.radians(0.1):
            converged, stop_reason = True, "converged"
            break
        if len(trace["t"]) > SETTLE and max(trace["error_px"][-SETTLE:]) < 1.0 and np.linalg.norm(
                np.subtract(trace["cam_xyz"][-1], trace["cam_xyz"][-SETTLE])) < SETTLE_MM / 1000:
            converged, stop_reason = True, "converged"  # with image noise the screw never vanishes: settled below 1 px
            break
        cam.step(nu, om)
    V = np.hstack([np.array(trace["nu"]), np.array(trace["omega"])]) if trace["nu"] else np.zeros((1, 6))
    jumps = np.linalg.norm(np.diff(V, n=2, axis=0), axis=1) if len(V) > 2 else np.zeros(1)
    tail = np.array(trace["error_px"][-50:]) if trace["error_px"] else None
    goal_xyz = goal[:3, 3]
    return {"mode": cfg.mode, "converged": converged, "stop_reason": stop_reason, "iterations": it + 1,
            "final_error_px": float(trace["error_px"][-1]) if trace["error_px"] else None,
            "final_position_error_mm": float(np.linalg.norm(cam.world_from_cam[:3, 3] - goal_xyz) * 1000),
            "error_px_last_50_mean": None if tail is None else float(tail.mean()),
            "error_px_last_50_range": None if tail is None else float(tail.max() - tail.min()),
            "max_velocity_discontinuity": float(jumps.max()),
            "target_lost": bool(not converged and it + 1 < cfg.max_iterations),
            "reference_switches": sum(1 for a, b in zip(trace["reference"], trace["reference"][1:]) if a != b),
            "trace": trace, "curves": names}


# ---------------------------------------------------------------- figures
def _plt():
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def _plot_run(res: dict, path: Path, title: str) -> None:
    plt = _plt()
    tr = res["trace"]
    t = np.array(tr["t"])
    fig = plt.figure(figsize=(16, 4.5))
    ax = fig.add_subplot(1, 3, 1)
    ax.semilogy(t, np.maximum(np.array(tr["error_px"]), 1e-3))
    ax.axhline(1.0, color="grey", ls=":", label="1 px (converged)")
    ax.set(xlabel="time (s)", ylabel="curve error (px, log)", title="error norm")
    ax.legend()
    ax = fig.add_subplot(1, 3, 2)
    nu, om = np.array(tr["nu"]), np.array(tr["omega"])
    for k in range(3):
        ax.plot(t, nu[:, k], label=f"nu_{'xyz'[k]} (m/s)")
        ax.plot(t, om[:, k], ls="--", label=f"omega_{'xyz'[k]} (rad/s)")
    ax.set(xlabel="time (s)", ylabel="velocity", title="velocity screw")
    ax.legend(fontsize=7, ncol=2)
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    xyz = np.array(tr["cam_xyz"])
    ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], label="camera centre")
    ax.scatter(*xyz[0], color="tab:green", label="start")
    ax.scatter(*xyz[-1], color="tab:red", label="end")
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title="camera path (world)")
    ax.legend(fontsize=7)
    fig.suptitle(f"{title}: {'converged' if res['converged'] else 'NOT converged'} in {res['iterations']} "
                 f"iterations, final error {res['final_error_px']:.2f} px")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_switching(single: dict, robust: dict, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    for ax, res, title in ((axes[0], single, "one reference curve, switching (Fig. 4)"),
                           (axes[1], robust, "reliable homography of all curves")):
        t = np.array(res["trace"]["t"])
        V = np.hstack([np.array(res["trace"]["nu"]), np.array(res["trace"]["omega"])])
        for k, lab in enumerate(("nu_x", "nu_y", "nu_z", "omega_x", "omega_y", "omega_z")):
            ax.plot(t, V[:, k], label=lab, ls="-" if k < 3 else "--")
        ax.set(xlabel="time (s)", ylabel="m/s, rad/s", title=f"{title}\nlargest jump {res['max_velocity_discontinuity']:.4f}")
        ax.legend(fontsize=7, ncol=2)
    W = np.array(robust["trace"]["weights"])
    t = np.array(robust["trace"]["t"])
    for k, name in enumerate(robust["curves"]):
        axes[2].plot(t, W[:, k], label=f"curve {name}")
    axes[2].set(xlabel="time (s)", ylabel="weight", title="weights of the curves' homographies", ylim=(-0.02, 1.02))
    axes[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_baseline(robust: dict, baselines: dict, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    labels = {"rigid-homography": "rigid homography of the points now (same law)",
              "rigid-points": "rigid image-based servo on the points now"}
    for res, lab in ((robust, "space-time curves (App. A)"),
                     *((r, labels[m] + (" - target lost" if r["target_lost"] else "")) for m, r in baselines.items())):
        ax.semilogy(res["trace"]["t"], np.maximum(np.array(res["trace"]["error_px"]), 1e-3), label=lab)
    ax.axhline(1.0, color="grey", ls=":", label="1 px")
    ax.set(xlabel="time (s)", ylabel="curve error (px, log)", title="a non-rigid target: the rigid servo does not settle")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_rendered_servo(servo: dict, path: Path) -> None:
    """Curve error against step for every rendered start: the space-time
    servo against the rigid homography servo from the same start."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for k, r in enumerate(servo["runs"]):
        for method, style, col in (("space-time", "-", "#1f77b4"), ("rigid", "--", "#d62728")):
            e = [np.nan if v is None else v for v in r[method]["error_px"]]
            ax.plot(np.arange(1, len(e) + 1), e, style, color=col, lw=1.1, alpha=0.8,
                    label=None if k else {"space-time": "space-time curves (App. A)", "rigid": "rigid homography"}[method])
            if r[method]["lost"]:
                ax.plot(len(e), e[-1] if np.isfinite(e[-1]) else np.nanmax(e), "x", color=col)
    ax.axhline(1.0, color="k", lw=0.8, ls=":", label="1 px")
    ax.set_yscale("log")
    ax.set_xlabel("control step (each: 1.5 periods watched, then moved)")
    ax.set_ylabel(f"curve error [px, {servo['image_px']} x {servo['image_px']}]")
    c = servo["converged"]
    ax.set_title(f"rendered target, KLT tracks: converged from {c['space-time']}/{servo['starts']} starts "
                 f"(rigid: {c['rigid']}/{servo['starts']}; x: target lost)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _summary(res: dict) -> dict:
    return {k: v for k, v in res.items() if k not in ("trace",)}


def eval_servo_nonrigid(out_dir: str | Path, *, progress: bool = True, track_hz: float = 100.0,
                        rendered: RenderedServoConfig | None = None) -> dict:
    """Every App. A run (the fast camera at ``track_hz``) and the servo loop
    on rendered frames (``rendered``, default :class:`RenderedServoConfig`);
    figures and ``servo_nonrigid.json`` in ``out_dir``."""
    servo_cfg = rendered or RenderedServoConfig()
    servo_cfg.validate()
    out = prepare_out_dir(out_dir)
    say = Progress("servo-nonrigid", progress)
    t0 = time.perf_counter()
    runs = {}
    plan = {
        "appA_fig8_servo": NonRigidConfig(track_hz=track_hz),
        "appA_fig9_noise": NonRigidConfig(noise_px=0.1, focal_error=0.05, seed=3, track_hz=track_hz),
        "appA_fig10_large_roll": NonRigidConfig(start_eye_m=(-0.25, 0.2, 1.1), start_target_m=(-0.03, 0.03, 0.0),
                                                start_roll_deg=110.0, track_hz=track_hz),
        "appA_fig10_near_a_curve_plane": NonRigidConfig(start_eye_m=(-0.42, -0.3, 0.45), start_target_m=(0.0, 0.0, 0.0),
                                                        start_roll_deg=-20.0, track_hz=track_hz),
    }
    for name, cfg in plan.items():
        res = run_nonrigid(cfg)
        runs[name] = res
        _plot_run(res, out / f"{name}.png", name)
        say(f"{name}: {'converged' if res['converged'] else 'NOT converged'} in {res['iterations']} iterations, "
            f"final error {res['final_error_px']:.2f} px")
    crossing = dict(start_eye_m=(-0.45, -0.35, 0.5), start_target_m=(0.0, 0.0, 0.0), start_roll_deg=0.0)
    single = run_nonrigid(NonRigidConfig(mode="single", track_hz=track_hz, **crossing))
    robust = run_nonrigid(NonRigidConfig(mode="robust", track_hz=track_hz, **crossing))
    runs["appA_fig4_single"], runs["appA_fig4_robust"] = single, robust
    _plot_switching(single, robust, out / "appA_fig4_switching.png")
    say(f"appA_fig4: velocity jump {single['max_velocity_discontinuity']:.4f} with {single['reference_switches']} "
        f"switches of the reference curve, {robust['max_velocity_discontinuity']:.4f} with the reliable homography")
    baselines = {}
    for mode in ("rigid-homography", "rigid-points"):
        res = run_nonrigid(NonRigidConfig(mode=mode, track_hz=track_hz))
        runs[f"baseline_{mode}"] = baselines[mode] = res
        say(f"baseline {mode}: {'converged' if res['converged'] else 'NOT converged'} after {res['iterations']} "
            f"iterations ({'target lost' if res['target_lost'] else 'target in view'}); error over its last 50 steps "
            + ("-" if res["error_px_last_50_mean"] is None else
               f"{res['error_px_last_50_mean']:.1f} px (range {res['error_px_last_50_range']:.1f} px)"))
    _plot_baseline(runs["appA_fig8_servo"], baselines, out / "rigid_baselines.png")
    estimated = rendered_estimation(RENDERED_STARTS)
    for name, r in estimated.items():
        st, rg = r.get("space_time_curves") or {}, r.get("rigid_homography") or {}
        say(f"rendered frames, KLT, start {name}: {r['curves_matched']} curves; rotation error "
            f"{st.get('rotation_error_deg', float('nan')):.1f} deg from the space-time curves, "
            f"{rg.get('rotation_error_deg', float('nan')):.1f} deg from a rigid homography of the markers")
    servo = rendered_servo(servo_cfg, progress=say)
    _plot_rendered_servo(servo, out / "rendered_servo.png")
    say(f"rendered frames: the space-time servo converged from {servo['converged']['space-time']} of "
        f"{servo['starts']} starts, the rigid homography servo from {servo['converged']['rigid']}")
    thesis_runs = [k for k in runs if k.startswith("appA_fig") and k != "appA_fig4_single"]
    payload = {
        "experiments": {k: _summary(v) for k, v in runs.items()},
        "converged": sum(runs[k]["converged"] for k in thesis_runs),
        "runs": len(thesis_runs),
        "baselines_converged": {m: bool(r["converged"]) for m, r in baselines.items()},
        "rendered_estimation": estimated,
        "rendered_servo": servo,
        "camera": {"width": 512, "height": 512, "f_px": 800.0, "T_s": 0.04},
        "convergence_rule": ("mean curve error < 1 px and |nu| < 1 mm/s and |omega| < 0.1 deg/s; or under 1 px "
                             f"for {SETTLE} steps while the camera moved less than {SETTLE_MM} mm"),
        "figures": sorted(p.name for p in out.glob("*.png")),
        "wall_time_s": time.perf_counter() - t0,
        "versions": versions(),
    }
    write_json(out / "servo_nonrigid.json", payload)
    return payload


# ---------------------------------------------------------------- rendered frames, tracked with KLT
RENDER_PX = 256  # rendered images (256 x 256, f = 400 px: the free camera's field of view)
#: start cameras of the rendered estimation: eye (m), target (m), roll (deg)
RENDERED_STARTS = {"a": ((0.2, -0.15, 1.2), (0.02, -0.02, 0.0), 25.0),
                   "b": ((-0.25, 0.2, 1.3), (-0.03, 0.03, 0.0), -40.0)}


def _scene_xml(scene: NonRigidScene) -> str:
    """MJCF of the target: a sphere on each moving point (mocap bodies), a
    textured backdrop behind them, and a camera on a mocap body."""
    colors = ("1 0.15 0.1 1", "0.1 0.9 0.2 1", "0.2 0.35 1 1", "1 0.85 0.1 1")
    balls = "".join(f'<body name="p{i}" mocap="true"><geom type="sphere" size="0.009" rgba="{colors[i % 4]}" '
                    f'contype="0" conaffinity="0"/></body>' for i in range(len(scene)))
    fovy = math.degrees(2 * math.atan(RENDER_PX / 2 / (RENDER_PX * 800.0 / 512.0)))
    return f"""<mujoco><visual><global offwidth="{RENDER_PX}" offheight="{RENDER_PX}"/><quality shadowsize="0"/></visual>
<asset><texture name="t" type="2d" builtin="checker" rgb1=".5 .5 .48" rgb2=".46 .46 .47" width="64" height="64"/>
<material name="m" texture="t" texrepeat="10 10"/></asset>
<worldbody><light pos="0 0 3" dir="0 0 -1" diffuse="0.9 0.9 0.9"/>
<geom type="plane" size="1.5 1.5 0.01" pos="0 0 -0.25" material="m"/>{balls}
<body name="eye" mocap="true"><camera name="cam" fovy="{fovy:.4f}"/></body></worldbody></mujoco>"""


class _Renderer:
    """Renders the scene's points at time ``t`` from a camera pose (OpenCV
    convention, ``world_from_cam``)."""

    def __init__(self, scene: NonRigidScene):
        from visnav.sim.gl import import_mujoco  # noqa: PLC0415

        self.mj = import_mujoco()
        self.scene = scene
        self.model = self.mj.MjModel.from_xml_string(_scene_xml(scene))
        self.data = self.mj.MjData(self.model)
        self.renderer = self.mj.Renderer(self.model, RENDER_PX, RENDER_PX)

    def frames(self, world_from_cam: np.ndarray, times: np.ndarray) -> list[np.ndarray]:
        eye = len(self.scene)
        self.data.mocap_pos[eye] = world_from_cam[:3, 3]
        # MuJoCo's camera looks down its -z with y up; OpenCV's down +z with y down
        quat = np.zeros(4)
        self.mj.mju_mat2Quat(quat, (world_from_cam[:3, :3] @ np.diag([1.0, -1.0, -1.0])).ravel())
        self.data.mocap_quat[eye] = quat
        out = []
        for t in times:
            for i in range(len(self.scene)):
                self.data.mocap_pos[i] = self.scene.position(i, t)[0]
            self.mj.mj_forward(self.model, self.data)
            self.renderer.update_scene(self.data, camera="cam")
            out.append(self.renderer.render().copy())
        return out

    def close(self) -> None:
        self.renderer.close()


def klt_tracks(frames: list[np.ndarray]) -> list[np.ndarray]:
    """The markers of the first frame (saturated colour blobs, their
    centroids) tracked through ``frames`` with pyramidal Lucas-Kanade
    (:func:`cv2.calcOpticalFlowPyrLK`); returns one (T, 2) px track per
    marker that was tracked to the end."""
    import cv2  # noqa: PLC0415

    hsv = cv2.cvtColor(frames[0], cv2.COLOR_RGB2HSV)
    mask = ((hsv[:, :, 1] > 150) & (hsv[:, :, 2] > 120)).astype(np.uint8)
    n, _, stats, cents = cv2.connectedComponentsWithStats(mask)
    pts = np.array([cents[k] for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= 4], np.float32).reshape(-1, 1, 2)
    if len(pts) == 0:
        return []
    grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
    tracks, alive = [pts.reshape(-1, 2).copy()], np.ones(len(pts), bool)
    for a, b in zip(grey, grey[1:]):
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(11, 11), maxLevel=3)
        alive &= st.ravel() == 1
        pts = nxt
        tracks.append(pts.reshape(-1, 2).copy())
    T = np.stack(tracks, axis=1)  # (markers, T, 2)
    return [T[k].astype(float) for k in range(len(T)) if alive[k]]


def curve_observations(desired: list[SpaceTimeCurve], current: list[SpaceTimeCurve], pairs, K: np.ndarray,
                       margin_px: float = 100.0) -> list[PlaneObservation]:
    """One plane observation per identified pair ``(i, j)`` of desired and
    current curves: the homography of the curves without correspondences
    (:func:`~visnav.geometry.contour.homography_from_curves`), made
    Euclidean with ``K`` (3, 3), and the desired samples with their images
    under it (normalised coordinates). A pair whose homography cannot be
    fitted is left out."""
    Kinv = np.linalg.inv(K)
    obs = []
    for i, j in pairs:
        try:
            fit = homography_from_curves(desired[i].points, current[j].points)
        except DegenerateGeometryError:
            continue
        a = desired[i].points
        b = np.c_[a, np.ones(len(a))] @ fit.H.T
        obs.append(PlaneObservation(normalize_homography(Kinv @ fit.H @ K, positive_det=True),
                                    np.c_[a, np.ones(len(a))] @ Kinv.T,
                                    np.c_[b[:, :2] / b[:, 2:3], np.ones(len(a))] @ Kinv.T, 0.0, margin_px))
    return obs


def rendered_estimation(starts: dict, *, hz: float = 50.0, scene: NonRigidScene | None = None) -> dict:
    """The relative pose of the goal view from a start view, estimated from
    rendered frames tracked with KLT (the App. A pipeline up to the
    decomposition), against the truth; and a rigid homography of the
    markers at one instant of each view on the same frames.

    ``starts``: name -> (eye, target, roll_deg) of the start cameras. Per
    start: the rotation error (deg) and the angle between the estimated and
    true translation directions (deg), for both."""
    scene = scene or NonRigidScene()
    f = RENDER_PX * 800.0 / 512.0
    K = np.array([[f, 0.0, (RENDER_PX - 1) / 2], [0.0, f, (RENDER_PX - 1) / 2], [0.0, 0.0, 1.0]])
    Kinv = np.linalg.inv(K)
    goal = look_at((0.0, 0.0, 0.9), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))  # the markers keep off the border
    span = 1.5 * max(scene.periods_s)
    ren = _Renderer(scene)
    try:
        def view(world_from_cam, t0):
            frames = ren.frames(world_from_cam, t0 + np.arange(int(span * hz)) / hz)
            tracks = klt_tracks(frames)
            return curves_from_tracks(tracks, 1.0 / hz), tracks

        desired, d_tracks = view(goal, 0.0)
        out = {}
        for name, (eye, target, roll) in starts.items():
            start = look_at(eye, target, up=(0.0, 1.0, 0.0), roll=math.radians(roll))
            current, c_tracks = view(start, 0.73)  # another instant: the points are elsewhere on their curves
            T_rel = np.linalg.inv(start) @ goal  # X_cur = R X_goal + t
            R_true, t_true = T_rel[:3, :3], T_rel[:3, 3]
            obs = curve_observations(desired, current, identify_curves(desired, current), K)
            res = {"curves_tracked": [len(desired), len(current)], "curves_matched": len(obs)}
            if len(obs) >= 1:
                H, _ = robust_homography(obs)
                res["space_time_curves"] = _pose_errors(H, R_true, t_true)
            # the rigid method: the markers' first frames matched as if the scene stood still
            if len(d_tracks) >= 4 and len(c_tracks) >= 4 and len(d_tracks) == len(c_tracks):
                a = np.array([tr[0] for tr in d_tracks])
                b = np.array([_nearest(tr[0][None], np.array([c[0] for c in c_tracks]))[0] for tr in d_tracks])
                order = [int(np.argmin(np.linalg.norm(np.array([c[0] for c in c_tracks]) - p, axis=1))) for p in b]
                b = np.array([c_tracks[k][0] for k in order])
                G = weighted_dlt(a, b)
                res["rigid_homography"] = _pose_errors(normalize_homography(Kinv @ G @ K, positive_det=True),
                                                       R_true, t_true)
            out[name] = res
        return out
    finally:
        ren.close()


@dataclass(frozen=True)
class RenderedServoConfig:
    """The servo loop on rendered frames (:func:`rendered_servo`).

    ``starts`` start cameras ``start_distance_m`` from the goal camera (which
    looks at the target from ``goal_distance_m``), turned from it by at most
    ``max_rotation_deg`` (look-at offsets and a roll), every marker in view.
    Each step watches the target for 1.5 of its longest period at
    ``track_hz`` with the camera at rest, then moves with the law's velocity
    screw for ``move_s`` (a gain of ``gain`` per second), scaled down to
    at most ``max_speed_m_s`` and ``max_turn_deg_s`` as a real arm or
    robot would. Converged: the
    mean distance of the desired curves to the current ones (each desired
    sample to the current curve, resampled densely) under ``converge_px``
    (256 x 256 images). At most ``max_steps`` steps."""

    starts: int = 10
    start_distance_m: tuple[float, float] = (0.3, 0.6)
    max_rotation_deg: float = 30.0
    goal_distance_m: float = 0.9
    track_hz: float = 50.0
    move_s: float = 0.6
    gain: float = 0.6
    d_goal_error: float = 0.1
    max_speed_m_s: float = 0.25
    max_turn_deg_s: float = 45.0
    converge_px: float = 1.0
    max_steps: int = 30
    seed: int = 0

    def validate(self) -> None:
        if self.starts < 1 or self.max_steps < 1 or min(self.track_hz, self.move_s, self.gain, self.converge_px) <= 0:
            raise InvalidInputError("starts, max_steps, track_hz, move_s, gain and converge_px must be positive")
        lo, hi = self.start_distance_m
        if not 0 <= lo <= hi < self.goal_distance_m:
            raise InvalidInputError("start_distance_m must be 0 <= lo <= hi < goal_distance_m")


def _render_K() -> np.ndarray:
    f = RENDER_PX * 800.0 / 512.0
    return np.array([[f, 0.0, (RENDER_PX - 1) / 2], [0.0, f, (RENDER_PX - 1) / 2], [0.0, 0.0, 1.0]])


def _dense_curve_error(desired: list[SpaceTimeCurve], current: list[SpaceTimeCurve], pairs) -> float:
    """Mean px distance of each desired curve's samples to its current
    curve, resampled to 400 samples (so that the sampling of the tracks does
    not count as error); infinite without pairs."""
    from visnav.geometry.contour import resample_periodic  # noqa: PLC0415

    errs = []
    for i, j in pairs:
        dense = resample_periodic(current[j].points, 400)
        errs.append(float(np.linalg.norm(desired[i].points - _nearest(desired[i].points, dense), axis=1).mean()))
    return float(np.mean(errs)) if errs else math.inf


def rendered_starts(cfg: RenderedServoConfig, scene: NonRigidScene, K: np.ndarray) -> list[np.ndarray]:
    """``cfg.starts`` start cameras (world_from_cam (4, 4)), drawn with
    ``cfg.seed`` (see :class:`RenderedServoConfig`); every curve stays 12 px
    inside the image."""
    from visnav.geometry.homography import rotation_angle_between  # noqa: PLC0415

    rng = np.random.default_rng([cfg.seed, 17])
    goal = look_at((0.0, 0.0, cfg.goal_distance_m), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    pts = np.vstack([scene.position(i, np.linspace(0.0, scene.periods_s[i], 40)) for i in range(len(scene))])
    out = []
    for _ in range(20000):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        eye = goal[:3, 3] + rng.uniform(*cfg.start_distance_m) * u
        start = look_at(eye, rng.uniform(-0.06, 0.06, 3) * (1, 1, 0), up=(0.0, 1.0, 0.0),
                        roll=math.radians(rng.uniform(-cfg.max_rotation_deg, cfg.max_rotation_deg)))
        if math.degrees(rotation_angle_between(start[:3, :3], goal[:3, :3])) > cfg.max_rotation_deg:
            continue
        Xc = (np.linalg.inv(start) @ np.c_[pts, np.ones(len(pts))].T)[:3].T
        if (Xc[:, 2] < 0.2).any():
            continue
        uv = Xc @ K.T
        uv = uv[:, :2] / uv[:, 2:]
        if uv.min() < 12 or uv.max() > RENDER_PX - 13:
            continue
        out.append(start)
        if len(out) == cfg.starts:
            return out
    raise DegenerateGeometryError("no start camera keeps the target in view at these distances and angles")


#: hue ranges (OpenCV, 0-180) of the markers' colours in _scene_xml: red, green, blue, yellow
MARKER_HUES = ((170, 10), (45, 75), (105, 130), (20, 35))


def marker_pixels(frame: np.ndarray) -> dict[int, np.ndarray]:
    """Each marker's centroid (px) in one frame, identified by its colour
    (:data:`MARKER_HUES`): the correspondences a rigid servo is given."""
    import cv2  # noqa: PLC0415

    hsv = cv2.cvtColor(frame, cv2.COLOR_RGB2HSV)
    sat = (hsv[:, :, 1] > 150) & (hsv[:, :, 2] > 120)
    out = {}
    for k, (lo, hi) in enumerate(MARKER_HUES):
        h = hsv[:, :, 0]
        m = sat & (((h >= lo) | (h <= hi)) if lo > hi else ((h >= lo) & (h <= hi)))
        if m.sum() >= 4:
            ys, xs = np.nonzero(m)
            out[k] = np.array([xs.mean(), ys.mean()])
    return out


def rendered_servo(cfg: RenderedServoConfig, scene: NonRigidScene | None = None, progress=None) -> dict:
    """App. A's servo on rendered frames: from each start, the space-time
    servo (KLT tracks -> space-time curves -> identified curves -> a
    homography per curve -> the reliable homography -> the hybrid law) and,
    from the same start, the rigid homography servo on the markers at the
    current instant (identified by colour, so its correspondences are
    right; the points move, so its homography is not). Per start and
    method: converged (see :class:`RenderedServoConfig`), steps, the final
    curve error (px), the final camera position (mm) and rotation (deg)
    errors against the goal camera, and whether the target was lost."""
    from visnav.geometry.homography import rotation_angle_between  # noqa: PLC0415
    from visnav.sim.camera_sim import se3_exp  # noqa: PLC0415

    cfg.validate()
    scene = scene or NonRigidScene()
    K = _render_K()
    Kinv = np.linalg.inv(K)
    goal = look_at((0.0, 0.0, cfg.goal_distance_m), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    span = 1.5 * max(scene.periods_s)
    d_hat = cfg.goal_distance_m * (1 + cfg.d_goal_error)
    law = NonRigidConfig(gain=cfg.gain)
    rigid_law = NonRigidConfig(mode="rigid-homography", gain=cfg.gain)
    ren = _Renderer(scene)
    clock = [0.0]

    def watch(world_from_cam):
        frames = ren.frames(world_from_cam, clock[0] + np.arange(int(span * cfg.track_hz)) / cfg.track_hz)
        clock[0] += span + cfg.move_s
        return curves_from_tracks(klt_tracks(frames), 1.0 / cfg.track_hz), frames

    def pose_errors(cam):
        return (float(np.linalg.norm(cam[:3, 3] - goal[:3, 3]) * 1000),
                float(math.degrees(rotation_angle_between(cam[:3, :3], goal[:3, :3]))))

    try:
        desired, goal_frames = watch(goal)
        goal_markers = marker_pixels(goal_frames[0])
        if len(desired) < len(scene) or len(goal_markers) < len(scene):
            raise DegenerateGeometryError("a marker is not tracked in the rendered goal view")
        runs = []
        for k, start in enumerate(rendered_starts(cfg, scene, K)):
            rec = {"start_distance_mm": pose_errors(start)[0], "start_rotation_deg": pose_errors(start)[1]}
            for method in ("space-time", "rigid"):
                cam, prev, err, lost, steps, errors = start.copy(), None, math.inf, False, 0, []
                for steps in range(1, cfg.max_steps + 1):
                    current, frames = watch(cam)
                    pairs = identify_curves(desired, current)
                    err = _dense_curve_error(desired, current, pairs) if len(pairs) == len(scene) else math.inf
                    errors.append(err)
                    if err < cfg.converge_px:
                        break
                    if method == "space-time":
                        obs = curve_observations(desired, current, pairs, K)
                        if not obs:
                            lost = True
                            break
                        try:
                            H, _ = robust_homography(obs)
                            nu, om, prev = _hybrid_velocity(law, H, prev, obs, None, None, [], Kinv, d_hat)
                        except DegenerateGeometryError:  # no decomposition to servo on: stop where it is
                            lost = True
                            break
                    else:  # the markers now, matched by colour to where they were in the goal view's first frame
                        now = marker_pixels(frames[-1])
                        vis = [m for m in now if m in goal_markers]
                        if len(vis) < 4:
                            lost = True
                            break
                        try:
                            G = weighted_dlt(np.array([goal_markers[m] for m in vis]), np.array([now[m] for m in vis]))
                            H = normalize_homography(Kinv @ G @ K, positive_det=True)
                            nu, om, prev = _hybrid_velocity(rigid_law, H, prev, [], now, goal_markers, vis, Kinv, d_hat)
                        except DegenerateGeometryError:
                            lost = True
                            break
                    nu, om = np.asarray(nu, float), np.asarray(om, float)
                    scale = max(1.0, np.linalg.norm(nu) / cfg.max_speed_m_s,
                                math.degrees(np.linalg.norm(om)) / cfg.max_turn_deg_s)
                    cam = cam @ se3_exp(nu * cfg.move_s / scale, om * cfg.move_s / scale)
                pos_mm, rot_deg = pose_errors(cam)
                rec[method] = {"converged": bool(err < cfg.converge_px), "steps": steps, "lost": lost,
                               "final_error_px": None if not math.isfinite(err) else err,
                               "error_px": [None if not math.isfinite(e) else e for e in errors],
                               "position_error_mm": pos_mm, "rotation_error_deg": rot_deg}
            runs.append(rec)
            if progress:
                st, rg = rec["space-time"], rec["rigid"]
                progress(f"rendered start {k} ({rec['start_distance_mm']:.0f} mm, {rec['start_rotation_deg']:.0f} deg "
                         f"away): space-time {'converged' if st['converged'] else 'NOT converged'} in {st['steps']} "
                         f"steps, {st['position_error_mm']:.1f} mm; rigid {'converged' if rg['converged'] else 'not'}"
                         f"{' (target lost)' if rg['lost'] else ''}, {rg['position_error_mm']:.0f} mm")
    finally:
        ren.close()
    return {"runs": runs, "converged": {m: int(sum(r[m]["converged"] for r in runs)) for m in ("space-time", "rigid")},
            "starts": len(runs), "image_px": RENDER_PX, "track_hz": cfg.track_hz,
            "convergence_rule": f"mean desired-to-current curve distance under {cfg.converge_px} px "
                                f"({RENDER_PX} x {RENDER_PX} images)"}


def _pose_errors(H: np.ndarray, R_true: np.ndarray, t_true: np.ndarray) -> dict:
    """Rotation error and translation-direction error (deg) of the
    decomposition of ``H`` nearest the truth (the truth picks among the
    solutions, so that only the estimate is judged, not the choice)."""
    from visnav.geometry.homography import rotation_angle_between  # noqa: PLC0415

    best = None
    for s in decompose(H):
        t = np.asarray(s.t_over_d, float)
        ang = math.degrees(math.acos(np.clip(t @ t_true / max(np.linalg.norm(t) * np.linalg.norm(t_true), 1e-12),
                                             -1.0, 1.0)))
        rot = math.degrees(rotation_angle_between(s.R, R_true))
        if best is None or rot + ang < best[0] + best[1]:
            best = (rot, ang)
    return {"rotation_error_deg": best[0], "translation_direction_error_deg": best[1]}
