"""``visnav eval servo-sim``: the thesis's servo simulations, re-run.

A free-flying 512x512 camera (T = 40 ms) starts away from a goal pose in
front of a planar target and servos back from images only:

``fig4_9_planar_points``
    Sect. 4.5, Figs. 4.9-4.11: points on a plane, the homography-based 3-D
    law; image trajectories, exponential error decrease, velocity screw,
    camera path.
``fig4_12_contour``
    Fig. 4.12: the same with points sampled along a planar contour.
``appB_fig5_*``
    App. B Fig. 5: the proposed (visibility) law against the 3-D law and
    2 1/2 D servoing (Malis et al. 1999), plus IBVS as the classical
    image-based reference, from one start.
``noise_calibration``
    image noise sigma = 0.1 px and a 5 % focal-length error in the
    controller's calibration.
``appB_fig3_4_multiplane``
    three planes; one plane's homography with switching when it nears the
    image border, against the weighted robust homography (App. B eq. 3):
    the largest discontinuity of the velocity screw, and the weights.
``unicycle_robot``
    the differential-drive law on the MuJoCo robot, starts 80-100 cm from
    the goal view (:mod:`visnav.experiments.servo_robot`), with the pose
    from the floor's homography (the default) and from the wall's.

Per iteration: the image points give ``H`` by the DLT (correspondences are
known), :func:`~visnav.geometry.homography.decompose` gives ``(R, t/d*, n)``,
a normal prior picks the solution on the first iteration and consistency
with the previous one afterwards, the law gives ``(nu, omega)`` and the
camera moves. A run has converged when the mean feature error is under
1 px and the speed under 1 mm/s and 0.1 deg/s.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from visnav.control.laws import depth_from_homography, law_2half_d, law_3d, law_ibvs, law_visibility
from visnav.errors import DegenerateGeometryError
from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.geometry.homography import (
    HomographySolution,
    decompose,
    normalize_homography,
    select_by_normal_prior,
    select_by_previous,
)
from visnav.geometry.rotation import angle_axis_from_matrix
from visnav.sim.camera_sim import FreeCamera, contour_points, look_at, plane_points

__all__ = ["ServoConfig", "run_servo", "servo_to_goal", "eval_servo_sim", "LAWS"]

LAWS = ("3d", "visibility", "2half_d", "ibvs")


@dataclass(frozen=True)
class ServoConfig:
    """One simulated positioning task.

    The target plane passes through the origin with normal ``+z`` (world);
    the goal camera looks straight at it from ``goal_distance_m``; the start
    camera sits at ``start_eye_m`` (world), looks at ``start_target_m`` on the
    plane and is rolled by ``start_roll_deg`` about its optical axis, so the
    whole target is in view at the start.
    """

    law: str = "3d"
    target: str = "points"
    n_points: int = 25
    target_size_m: float = 0.3
    goal_distance_m: float = 1.0
    start_eye_m: tuple[float, float, float] = (0.25, 0.2, 1.3)
    start_target_m: tuple[float, float, float] = (0.04, -0.03, 0.0)
    start_roll_deg: float = 40.0
    gain: float = 0.8
    d_goal_error: float = 0.1
    noise_px: float = 0.0
    focal_error: float = 0.0
    max_iterations: int = 1500
    seed: int = 0


@dataclass
class ServoTrace:
    times: list = field(default_factory=list)
    error_px: list = field(default_factory=list)
    nu: list = field(default_factory=list)
    omega: list = field(default_factory=list)
    cam_xyz: list = field(default_factory=list)
    pixels: list = field(default_factory=list)


def _choose(sols: list[HomographySolution], previous: HomographySolution | None, n_prior: np.ndarray) -> HomographySolution:
    """A normal prior on the first iteration, consistency with the previous one afterwards."""
    if previous is None or previous.n is None:
        return select_by_normal_prior(sols, n_prior)
    return select_by_previous(sols, previous)


def _velocity(cfg: "ServoConfig", sol, Hn: np.ndarray, m_cur: np.ndarray, m_goal: np.ndarray, vis: np.ndarray,
              d_hat: float, n_prior: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The camera's velocity screw ``(nu, omega)`` by ``cfg.law`` from one
    decomposition ``sol`` of the goal-to-current homography (``Hn`` its
    normalised form), the normalised image points now and at the goal (N, 3)
    and which are visible: 3-D (PBVS), the App. B visibility law, 2 1/2 D
    (Malis et al. 1999, on the point nearest the centroid) or IBVS with
    depths from the homography."""
    if cfg.law == "3d":
        return law_3d(sol.R, sol.t_over_d, d_hat, lambda_v=cfg.gain, lambda_w=cfg.gain)
    n = sol.n if sol.n is not None else n_prior
    if cfg.law == "visibility":
        c_cur, c_goal = m_cur[vis, :2].mean(axis=0), m_goal[vis, :2].mean(axis=0)
        return law_visibility(sol.R, sol.t_over_d, n, Hn, d_hat, c_cur, c_goal,
                              lambda_v=cfg.gain, lambda_xy=cfg.gain, lambda_z=cfg.gain)
    if cfg.law == "2half_d":
        k = int(np.argmin(np.linalg.norm(m_goal[:, :2] - m_goal[:, :2].mean(axis=0), axis=1)))
        rho = float((Hn @ m_goal[k])[2])
        Zg = d_hat / float(n @ m_goal[k])
        return law_2half_d(sol.R, m_cur[k, :2], m_goal[k, :2], math.log(max(rho, 1e-9)), rho * Zg, lam=cfg.gain)
    Zs = np.array([depth_from_homography(Hn, sol.R, n, d_hat, m) for m in m_cur[vis]])
    return law_ibvs(m_cur[vis, :2], m_goal[vis, :2], Zs, lam=cfg.gain)


def run_servo(cfg: ServoConfig) -> dict:
    """Run one task; returns metrics and the trace (lists) for plotting."""
    if cfg.law not in LAWS:
        raise ValueError(f"unknown law {cfg.law!r}")
    rng = np.random.default_rng(cfg.seed)
    if cfg.target == "contour":
        pts = contour_points((0, 0, 0), (0, 0, 1), cfg.target_size_m / 2, count=max(cfg.n_points, 48))
    else:
        pts = plane_points((0, 0, 0), (0, 0, 1), cfg.target_size_m, cfg.n_points)
    goal = look_at((0.0, 0.0, cfg.goal_distance_m), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    start = look_at(cfg.start_eye_m, cfg.start_target_m, up=(0.0, 1.0, 0.0), roll=math.radians(cfg.start_roll_deg))
    K_bel = FreeCamera.thesis_camera(goal).intrinsics.K.copy()
    K_bel[0, 0] *= 1 + cfg.focal_error
    K_bel[1, 1] *= 1 + cfg.focal_error
    cam = FreeCamera.thesis_camera(start, noise_px=cfg.noise_px, K_believed=K_bel, rng=rng)
    return {"config": cfg} | servo_to_goal(cfg.law, cam, pts, goal, cfg.goal_distance_m * (1 + cfg.d_goal_error),
                                           gain=cfg.gain, max_iterations=cfg.max_iterations)


def servo_to_goal(law: str, cam: FreeCamera, pts: np.ndarray, goal: np.ndarray, d_hat: float, *, gain: float,
                  max_iterations: int, n_prior=(0.0, 0.0, 1.0), converged_px: float = 1.0,
                  at_rest: bool = True) -> dict:
    """Servo ``cam`` (moved in place) from its pose to ``goal`` (4, 4
    world_from_cam) by ``law`` (one of :data:`LAWS`), on the planar target
    ``pts`` (N, 3; world, metres) that the goal camera sees whole. Every
    period: the homography from the goal image to the current one (DLT on
    the visible points), its decomposition with the camera's believed ``K``
    and the plane's believed distance ``d_hat`` (m), the law's velocity
    screw. ``n_prior`` (3,): the plane's normal in the goal camera, for the
    first decomposition. Stops on convergence (the mean error to the goal
    image below ``converged_px`` and, with ``at_rest``, the speed below 1
    mm/s and 0.1 deg/s), when fewer than
    4 points are in view or the homography has no decomposition with the
    points in front of both cameras, or after ``max_iterations`` periods. Returns the
    outcome, the errors to the goal pose and the trace."""
    if law not in LAWS:
        raise ValueError(f"unknown law {law!r}")
    cam_goal = FreeCamera.thesis_camera(goal)
    px_goal, _, vis_goal = cam_goal.observe(pts)
    if not vis_goal.all():
        raise DegenerateGeometryError("target not fully visible from the goal pose")
    cfg = ServoConfig(law=law, gain=gain)
    K_bel = cam.K
    Kinv = np.linalg.inv(K_bel)
    m_goal = np.c_[px_goal, np.ones(len(px_goal))] @ Kinv.T
    n_prior = np.asarray(n_prior, float)
    tr = ServoTrace()
    prev = None
    converged = False
    lost = 0
    it = 0
    for it in range(max_iterations):
        px, Z_true, vis = cam.observe(pts)
        lost = max(lost, int((~vis).sum()))
        if vis.sum() < 4:
            break
        err = float(np.linalg.norm(px[vis] - px_goal[vis], axis=1).mean())
        G, _ = cv2.findHomography(px_goal[vis], px[vis], 0)
        if G is None:
            break
        try:
            sol = _choose(decompose(G, K=K_bel, points_ref=px_goal[vis]), prev, n_prior)
            Hn = normalize_homography(Kinv @ G @ K_bel, positive_det=True)
            m_cur = np.c_[px, np.ones(len(px))] @ Kinv.T
            nu, om = _velocity(cfg, sol, Hn, m_cur, m_goal, vis, d_hat, n_prior)
        except DegenerateGeometryError:  # no decomposition puts the points in front of both cameras
            break
        prev = sol
        tr.times.append(it * cam.dt)
        tr.error_px.append(err)
        tr.nu.append(nu.tolist())
        tr.omega.append(om.tolist())
        tr.cam_xyz.append(cam.world_from_cam[:3, 3].tolist())
        tr.pixels.append(px.tolist())
        if err < converged_px and (not at_rest or (np.linalg.norm(nu) < 1e-3
                                                    and np.linalg.norm(om) < math.radians(0.1))):
            converged = True
            break
        cam.step(nu, om)
    T_err = np.linalg.inv(goal) @ cam.world_from_cam
    return {
        "converged": converged,
        "iterations": it + 1,
        "time_s": (it + 1) * cam.dt,
        "final_error_px": tr.error_px[-1] if tr.error_px else None,
        "final_translation_error_mm": float(np.linalg.norm(T_err[:3, 3]) * 1000),
        "final_rotation_error_deg": float(np.degrees(np.linalg.norm(angle_axis_from_matrix(T_err[:3, :3])))),
        "max_points_out_of_view": lost,
        "trace": tr,
        "goal_pixels": px_goal.tolist(),
    }


def _plot_run(res: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    tr = res["trace"]
    P = np.array(tr.pixels)
    t = np.array(tr.times)
    fig = plt.figure(figsize=(13, 9))
    ax = fig.add_subplot(2, 2, 1)
    for k in range(P.shape[1]):
        ax.plot(P[:, k, 0], P[:, k, 1], "-", lw=0.7, color="#1f77b4")
    g = np.array(res["goal_pixels"])
    ax.plot(P[0, :, 0], P[0, :, 1], "o", ms=3, color="#d62728", label="start")
    ax.plot(g[:, 0], g[:, 1], "x", ms=5, color="#2ca02c", label="goal")
    ax.set_xlim(0, 511)
    ax.set_ylim(511, 0)
    ax.set_aspect("equal")
    ax.set_title("feature trajectories in the image (512x512)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(2, 2, 2)
    ax.semilogy(t, tr.error_px)
    ax.axhline(1.0, color="k", ls=":", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("mean feature error [px]")
    ax.set_title("error (straight line on a log scale = exponential decrease)")
    ax = fig.add_subplot(2, 2, 3)
    nu, om = np.array(tr.nu), np.array(tr.omega)
    for k, name in enumerate("xyz"):
        ax.plot(t, nu[:, k], label=f"nu_{name} [m/s]")
    for k, name in enumerate("xyz"):
        ax.plot(t, om[:, k], "--", label=f"omega_{name} [rad/s]")
    ax.set_xlabel("time [s]")
    ax.set_title("velocity screw")
    ax.legend(fontsize=7, ncol=2)
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    C = np.array(tr.cam_xyz)
    ax.plot(C[:, 0], C[:, 1], C[:, 2], "-", color="#1f77b4")
    ax.scatter(*C[0], color="#d62728", label="start")
    ax.scatter(*C[-1], color="#2ca02c", label="end")
    ax.set_title("camera path (world, metres); target at z = 0")
    ax.legend(fontsize=8)
    fig.suptitle(title + ("" if res["converged"] else "  (NOT converged)"))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _plot_comparison(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = list(results)
    fig, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 8), squeeze=False)
    for j, name in enumerate(names):
        res = results[name]
        tr = res["trace"]
        t = np.array(tr.times)
        nu, om = np.array(tr.nu), np.array(tr.omega)
        ax = axes[0, j]
        for k in range(3):
            ax.plot(t, nu[:, k], label=f"nu_{'xyz'[k]}")
            ax.plot(t, om[:, k], "--", label=f"omega_{'xyz'[k]}")
        ax.set_title(f"{name}: velocity screw")
        ax.set_xlabel("time [s]")
        if j == 0:
            ax.legend(fontsize=7, ncol=2)
        ax = axes[1, j]
        P = np.array(tr.pixels)
        for k in range(P.shape[1]):
            ax.plot(P[:, k, 0], P[:, k, 1], "-", lw=0.7)
        ax.set_xlim(0, 511)
        ax.set_ylim(511, 0)
        ax.set_aspect("equal")
        ax.set_title(f"{name}: features ({res['iterations']} it., {'ok' if res['converged'] else 'NOT converged'})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _summary(res: dict) -> dict:
    keep = ("converged", "iterations", "time_s", "final_error_px", "final_translation_error_mm",
            "final_rotation_error_deg", "max_points_out_of_view")
    return {k: res[k] for k in keep} | {"config": res["config"]}


def eval_servo_sim(out_dir: str | Path, json_path: str | Path | None = None, *, progress: bool = True,
                   robot: bool = True) -> dict:
    """Run all simulated servo experiments; figures and ``servo_sim.json`` in ``out_dir``."""
    out = prepare_out_dir(out_dir)
    say = Progress("servo-sim", progress)
    t0 = time.perf_counter()
    runs: dict[str, dict] = {}
    single = {
        "fig4_9_planar_points": ServoConfig(law="3d", target="points"),
        "fig4_12_contour": ServoConfig(law="3d", target="contour", start_eye_m=(-0.2, 0.15, 1.25),
                                        start_target_m=(-0.03, 0.02, 0.0), start_roll_deg=-30.0),
        "noise_calibration": ServoConfig(law="visibility", noise_px=0.1, focal_error=0.05, seed=3),
    }
    for name, cfg in single.items():
        res = run_servo(cfg)
        _plot_run(res, out / f"{name}.png", name)
        runs[name] = res
        say(f"{name}: {'converged' if res['converged'] else 'NOT converged'} in {res['iterations']} iterations")
    comp = {}
    # a large roll and a start whose optical axis points off the target centre: the 3-D law's
    # straight camera path lets features drift in the image, the proposed law keeps them in view
    start = dict(start_eye_m=(0.45, -0.35, 1.2), start_target_m=(0.1, -0.08, 0.0), start_roll_deg=120.0)
    for law, label in (("visibility", "proposed"), ("3d", "3d"), ("2half_d", "2half_d"), ("ibvs", "ibvs")):
        res = run_servo(ServoConfig(law=law, **start))
        comp[label] = res
        runs[f"appB_fig5_{label}"] = res
        say(f"appB_fig5 {label}: {'converged' if res['converged'] else 'NOT converged'} in {res['iterations']} iterations, "
            f"{res['max_points_out_of_view']} points out of view at most")
    _plot_comparison(comp, out / "appB_fig5_laws.png")
    single, robust = run_multiplane("single"), run_multiplane("robust")
    plot_multiplane(single, robust, out / "appB_fig3_4_multiplane.png")
    multiplane = {m["mode"]: {k: v for k, v in m.items() if k not in ("trace", "weights")} for m in (single, robust)}
    say(f"appB_fig3_4: velocity discontinuity {single['max_velocity_discontinuity']:.4f} with plane switching, "
        f"{robust['max_velocity_discontinuity']:.4f} with the robust homography")
    robot_summary = None
    if robot:
        from visnav.experiments.servo_robot import RobotServoConfig, eval_servo_robot, plot_robot_runs  # noqa: PLC0415
        from visnav.navigation.view_servo import ViewServoConfig  # noqa: PLC0415

        robot_summary = {}
        for plane in ("floor", "wall"):
            say(f"unicycle law on the MuJoCo robot ({plane} homography): 3 goal views x 3 starts 80-100 cm away")
            rr = eval_servo_robot(RobotServoConfig(servo=ViewServoConfig(plane=plane)), progress=say)
            plot_robot_runs(rr, out / f"unicycle_robot_{plane}.png", title=f"{plane} homography")
            rs = {k: v for k, v in rr.items() if k != "_spec"}
            for run in rs["runs"]:
                run.pop("path", None)
            robot_summary[plane] = rs
            say(f"unicycle ({plane}): {rs['success_rate']:.2f} within 100 mm and 10 deg, median "
                f"{rs['translational_error_mm_median']:.1f} mm, {rs['rotational_error_deg_median']:.2f} deg")
    payload = {
        "experiments": {k: _summary(v) for k, v in runs.items()},
        "all_converged": all(v["converged"] for v in runs.values()),
        "unicycle_robot": robot_summary,
        "multiplane": multiplane,
        "camera": {"width": 512, "height": 512, "f_px": 800.0, "T_s": 0.04},
        "convergence_rule": "mean feature error < 1 px and |nu| < 1 mm/s and |omega| < 0.1 deg/s",
        "figures": sorted(p.name for p in out.glob("*.png")),
        "wall_time_s": time.perf_counter() - t0,
        "versions": versions(),
    }
    write_json(out / "servo_sim.json", payload)
    if json_path is not None:
        write_json(json_path, payload)
    return payload


# --------------------------------------------------------------------------- App. B Figs. 3-4

def _multiplane_scene():
    """Three planar patches at different depths and slants (world, metres).
    Plane A sits near the right border of the goal image, so that the large
    roll of the start makes its points leave the image on the way."""
    def patch(center, normal, size, k=16):
        return plane_points(center, normal, size, k)

    return {
        "A": patch((0.19, -0.19, -0.05), (0.25, 0.0, 1.0), 0.05),
        "B": patch((-0.08, 0.05, 0.0), (0.0, 0.3, 1.0), 0.1),
        "C": patch((0.0, -0.09, 0.08), (-0.3, 0.1, 1.0), 0.08),
    }


def _observe_planes(cam: FreeCamera, planes: dict, goal_px: dict, m_goal: dict, prev_area: dict):
    """What the camera sees of each plane now: a
    :class:`~visnav.geometry.multiplane.PlaneObservation` (its homography to
    the goal view, the rate of change of its image area, its least distance to
    the image border) for every plane with 6 or more visible points, the
    visible pixels now and at the goal, and the visible counts by plane.
    Updates ``prev_area`` (plane -> last image area, px^2)."""
    from visnav.geometry.multiplane import PlaneObservation  # noqa: PLC0415

    K = cam.intrinsics.K
    Kinv = np.linalg.inv(K)
    obs = []
    px_all, goal_all = [], []
    vis_count = {}
    for n in planes:
        px, _, vis = cam.observe(planes[n])
        vis_count[n] = int(vis.sum())
        px_all.append(px[vis])
        goal_all.append(goal_px[n][vis])
        if vis.sum() < 6:
            continue
        G, _ = cv2.findHomography(goal_px[n][vis], px[vis], 0)
        if G is None:
            continue
        H = Kinv @ G @ K
        hull = cv2.convexHull(px[vis].astype(np.float32))
        area = float(cv2.contourArea(hull))
        rate = 0.0 if prev_area[n] is None or prev_area[n] <= 0 else (area - prev_area[n]) / prev_area[n] / cam.dt
        prev_area[n] = area
        inside = px[vis]
        margin = float(min(inside[:, 0].min(), inside[:, 1].min(), 511 - inside[:, 0].max(), 511 - inside[:, 1].max()))
        if vis.sum() < len(vis):
            margin = min(margin, 0.0)
        m_cur = np.c_[px[vis], np.ones(int(vis.sum()))] @ Kinv.T
        obs.append((n, PlaneObservation(H, m_goal[n][vis], m_cur, rate, margin)))
    return obs, px_all, goal_all, vis_count


def run_multiplane(mode: str, *, gain: float = 0.8, max_iterations: int = 1200) -> dict:
    """Servo on the three-plane scene with the 3-D law.

    ``mode="single"``: one plane's homography at a time, starting with A and
    switching to the plane with the most visible points when A's points come
    within 20 px of the border (the classical behaviour, App. B Fig. 3). ``mode="robust"``:
    ``H_res`` of :func:`~visnav.geometry.multiplane.robust_homography` over all
    planes (App. B Fig. 4). Returns the trace, the weights and the largest
    discontinuity of the velocity screw (norm of its second difference).
    """
    from visnav.geometry.multiplane import robust_homography  # noqa: PLC0415

    planes = _multiplane_scene()
    names = list(planes)
    goal = look_at((0.0, 0.0, 0.7), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    start = look_at((-0.15, 0.12, 1.0), (-0.02, 0.01, 0.0), up=(0.0, 1.0, 0.0), roll=math.radians(100))
    cam_goal = FreeCamera.thesis_camera(goal)
    cam = FreeCamera.thesis_camera(start)
    K = cam.intrinsics.K
    Kinv = np.linalg.inv(K)
    goal_px = {n: cam_goal.observe(P)[0] for n, P in planes.items()}
    for n, P in planes.items():
        if not cam_goal.observe(P)[2].all():
            raise DegenerateGeometryError(f"plane {n} not in the goal view")
    m_goal = {n: np.c_[goal_px[n], np.ones(len(goal_px[n]))] @ Kinv.T for n in names}
    d_hat = 0.7
    current = "A"
    prev_area = {n: None for n in names}
    tr = ServoTrace()
    weights, chosen = [], []
    prev_sol = None
    it = 0
    converged = False
    for it in range(max_iterations):
        obs, px_all, goal_all, vis_count = _observe_planes(cam, planes, goal_px, m_goal, prev_area)
        px_all = np.vstack(px_all)
        goal_all = np.vstack(goal_all)
        err = float(np.linalg.norm(px_all - goal_all, axis=1).mean())
        if not obs:
            break
        if mode == "single":
            # the classical rule: a plane about to be lost (its points within 20 px of the border) is dropped
            if current not in dict(obs) or dict(obs)[current].margin_px < 20.0:
                current = max((n for n, o in obs if o.margin_px >= 20.0), key=lambda n: vis_count[n], default=obs[0][0])
            H = dict(obs)[current].H
            lam = {n: float(n == current) for n in names}
        else:
            Hres, lam_arr = robust_homography([o for _, o in obs])
            H = Hres
            lam = {n: 0.0 for n in names}
            for (n, _), l in zip(obs, lam_arr):
                lam[n] = float(l)
        sols = decompose(H)
        sol = _choose(sols, prev_sol, np.array([0.0, 0.0, 1.0]))
        prev_sol = sol
        nu, om = law_3d(sol.R, sol.t_over_d, d_hat, lambda_v=gain, lambda_w=gain)
        tr.times.append(it * cam.dt)
        tr.error_px.append(err)
        tr.nu.append(nu.tolist())
        tr.omega.append(om.tolist())
        tr.cam_xyz.append(cam.world_from_cam[:3, 3].tolist())
        weights.append([lam[n] for n in names])
        chosen.append(current if mode == "single" else "res")
        if err < 1.0 and np.linalg.norm(nu) < 1e-3 and np.linalg.norm(om) < math.radians(0.1):
            converged = True
            break
        cam.step(nu, om)
    V = np.hstack([np.array(tr.nu), np.array(tr.omega)])
    # a discontinuity shows as a spike of the second difference (a smooth,
    # exponentially decaying screw has a tiny one)
    jumps = np.linalg.norm(np.diff(V, n=2, axis=0), axis=1) if len(V) > 2 else np.zeros(1)
    switches = sum(1 for a, b in zip(chosen, chosen[1:]) if a != b)
    return {"mode": mode, "converged": converged, "iterations": it + 1, "final_error_px": tr.error_px[-1] if tr.error_px else None,
            "max_velocity_discontinuity": float(jumps.max()), "plane_switches": switches, "trace": tr, "weights": weights,
            "planes": names}


def plot_multiplane(single: dict, robust: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    for ax, res, title in ((axes[0], single, "single plane with switching (App. B Fig. 3)"),
                           (axes[1], robust, "robust H_res (App. B Fig. 4)")):
        t = np.array(res["trace"].times)
        nu, om = np.array(res["trace"].nu), np.array(res["trace"].omega)
        for k in range(3):
            ax.plot(t, nu[:, k], label=f"nu_{'xyz'[k]}")
            ax.plot(t, om[:, k], "--", label=f"omega_{'xyz'[k]}")
        ax.set_title(f"{title}\nlargest discontinuity {res['max_velocity_discontinuity']:.4f}")
        ax.set_xlabel("time [s]")
    axes[0].legend(fontsize=7, ncol=2)
    W = np.array(robust["weights"])
    t = np.array(robust["trace"].times)
    for k, n in enumerate(robust["planes"]):
        axes[2].plot(t, W[:, k], label=f"plane {n}")
    axes[2].set_title("normalised weights lambda_i")
    axes[2].set_xlabel("time [s]")
    axes[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
