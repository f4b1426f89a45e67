"""``visnav bench geometry``: decomposition accuracy and servo-iteration speed.

``decomposition_correct_rate``
    1000 seeded random configurations: a plane 1-4 m away with a random
    normal within 60 degrees of facing the reference camera; a current
    camera placed at random around the reference (up to 1.2 m, and at least
    0.15 d from it) looking at the plane with any roll (large rotations); 50
    plane points visible in both 640x480 images (f = 500 px), 0.5 px
    Gaussian noise. H comes from a least-squares DLT on the noisy points,
    then :func:`decompose` with the visibility constraint, then one solution
    by the thesis's rule (App. B): the compatible pair with a second plane
    (another 50 noisy points), whose shared motion is then refined on both
    point sets. Both planes face the current camera from the reference's
    side (opaque planes). Correct: the returned rotation and normal within 1
    degree and ``t/d`` within 2 % of the truth.

    Why a least baseline: as ``t -> 0`` the homography tends to R and the
    normal becomes unobservable; a 2 % bound on a tiny ``t/d`` is a few
    millimetres. Without the bound (``all_baselines`` in the JSON, the same
    seed) the misses are all draws with ``|t|/d`` under 0.23, where 0.5 px
    of noise leaves the normal uncertain by about a degree: a Gold-Standard
    fit (motion, normals and every point's true position by maximum
    likelihood) gave the same errors on them, so they are the noise's limit,
    not the estimator's. The same configurations are also scored with a
    coarse normal prior (the true normal turned by 20 degrees), and the rate
    at which the truth is among the (at most two) visible solutions.
``servo_iteration_ms_median``
    one servo iteration on rendered 320x240 frames of a sim world, one
    thread: ORB on the current frame, ratio-test matching against the goal
    view's stored features, robust homography (MAGSAC++ and refinement),
    decomposition, solution choice, the 3-D control law. The features are
    ``servo_features``; by default the ORB settings of the robot's wall-plane
    servo loop (:class:`~visnav.navigation.view_servo.ViewServoConfig`,
    FAST threshold 20) with 500 features for the quarter of its pixels. The
    JSON also has the 90th percentiles.
``opencv_pipeline_ms_median``
    the same frames through ``cv2`` detect (the same ORB settings) + brute-
    force k-NN match + ratio test + ``findHomography`` alone, the reference.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from visnav.control.laws import law_3d
from visnav.errors import DegenerateGeometryError
from visnav.experiments.common import Progress, versions, write_json
from visnav.geometry.estimation import estimate_homography
from visnav.geometry.homography import (
    decompose,
    refine_two_planes,
    rotation_angle_between,
    select_by_normal_prior,
    select_by_previous,
    select_by_second_plane,
)
from visnav.geometry.rotation import matrix_from_angle_axis
from visnav.sim.camera_sim import look_at
from visnav.vision.features import FeatureConfig, detect, match, orb_detector

__all__ = ["bench_geometry", "random_configuration", "solution_correct"]

_K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])


def _random_normal_facing(rng, max_deg=60.0) -> np.ndarray:
    # a normal n with n^T X = d > 0 for points ahead: n near +z, tilted up to max_deg
    ang = math.radians(rng.uniform(0, max_deg))
    az = rng.uniform(0, 2 * math.pi)
    return np.array([math.sin(ang) * math.cos(az), math.sin(ang) * math.sin(az), math.cos(ang)])


def _plane_points_in_view(rng, n, d, cur_from_ref, count):
    """``count`` points of the plane seen inside both images, (count, 3) in the reference frame."""
    out = []
    R, t = cur_from_ref[:3, :3], cur_from_ref[:3, 3]
    for _ in range(200):
        m = np.column_stack([rng.uniform(0, 640, 400), rng.uniform(0, 480, 400), np.ones(400)]) @ np.linalg.inv(_K).T
        depth = d / (m @ n)
        X = m[depth > 0] * depth[depth > 0, None]
        Xc = X @ R.T + t
        ok = Xc[:, 2] > 0.1
        uv = Xc[ok] @ _K.T
        uv = uv[:, :2] / uv[:, 2:]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
        out.extend(X[ok][inside])
        if len(out) >= count:
            return np.array(out[:count])
    return None


def random_configuration(rng: np.random.Generator, n_points: int = 50, min_baseline: float = 0.0):
    """A random plane, a random displacement and the plane points in view.

    ``min_baseline`` is the least camera displacement, as a fraction of the
    plane's distance d (``|t|/d``). Returns ``(cur_from_ref (4, 4), n (3,),
    d, X_ref (N, 3))`` or None when the draw leaves too few points in view or
    too small a baseline (then draw again)."""
    n = _random_normal_facing(rng)
    d = rng.uniform(1.0, 4.0)
    centre = np.array([0.0, 0.0, d / n[2]])  # the plane point on the optical axis
    eye = rng.uniform(-1.2, 1.2, 3)
    look = centre + rng.uniform(-0.3, 0.3, 3)
    world_from_cur = look_at(eye, look, up=(0.0, -1.0, 0.0), roll=rng.uniform(-math.pi, math.pi))
    cur_from_ref = np.linalg.inv(world_from_cur)  # reference camera = world frame
    if np.linalg.norm(cur_from_ref[:3, 3]) < min_baseline * d:
        return None
    # the current camera must be on the same side of the plane as the reference
    if n @ eye >= d - 0.2:
        return None
    X = _plane_points_in_view(rng, n, d, cur_from_ref, n_points)
    if X is None:
        return None
    return cur_from_ref, n, d, X


def _observe(X, T, rng, noise):
    Xc = X @ T[:3, :3].T + T[:3, 3]
    uv = Xc @ _K.T
    uv = uv[:, :2] / uv[:, 2:]
    return uv + rng.normal(0.0, noise, uv.shape)


def solution_correct(sol, R, t_over_d, n, *, deg: float = 1.0, rel: float = 0.02) -> bool:
    """Rotation and normal within ``deg`` degrees, ``t/d`` within ``rel`` (relative)."""
    if sol.n is None:
        return False
    ok_r = math.degrees(rotation_angle_between(sol.R, R)) <= deg
    ok_n = math.degrees(math.acos(float(np.clip(sol.n @ n, -1, 1)))) <= deg
    ok_t = np.linalg.norm(sol.t_over_d - t_over_d) <= rel * max(np.linalg.norm(t_over_d), 1e-12)
    return bool(ok_r and ok_n and ok_t)


def _decomposition_rates(configs: int, seed: int, noise_px: float, say, min_baseline: float = 0.0) -> dict:
    rng = np.random.default_rng(seed)
    counts = {"second_plane": 0, "second_plane_unrefined": 0, "normal_prior": 0, "big_baseline": 0, "big_baseline_ok": 0, "truth_among_visible": 0, "visible_solutions": []}
    rot_deg = []
    done = 0
    while done < configs:
        cfg = random_configuration(rng, min_baseline=min_baseline)
        if cfg is None:
            continue
        T, n, d, X = cfg
        R, t = T[:3, :3], T[:3, 3]
        # a second plane seen in the same two views
        n2 = _random_normal_facing(rng)
        d2 = rng.uniform(1.0, 4.0)
        X2 = _plane_points_in_view(rng, n2, d2, T, 50)
        # an opaque plane: the current camera sees it from the reference's side, as for plane 1
        centre_cur = -R.T @ t
        if X2 is None or abs(n2 @ n) > math.cos(math.radians(15)) or n2 @ centre_cur >= d2 - 0.2:
            continue
        done += 1
        rot_deg.append(math.degrees(rotation_angle_between(np.eye(3), R)))
        ref1, cur1 = _observe(X, np.eye(4), rng, noise_px), _observe(X, T, rng, noise_px)
        ref2, cur2 = _observe(X2, np.eye(4), rng, noise_px), _observe(X2, T, rng, noise_px)
        G1, _ = cv2.findHomography(ref1, cur1, 0)
        G2, _ = cv2.findHomography(ref2, cur2, 0)
        try:
            s1 = decompose(G1, K=_K, points_ref=ref1)
            s2 = decompose(G2, K=_K, points_ref=ref2)
        except DegenerateGeometryError:
            continue
        counts["visible_solutions"].append(len(s1))
        t_d = t / d
        counts["truth_among_visible"] += any(solution_correct(s, R, t_d, n) for s in s1)
        a, b = select_by_second_plane(s1, s2)
        counts["second_plane_unrefined"] += solution_correct(a, R, t_d, n)
        a = refine_two_planes(a, b, ref1, cur1, ref2, cur2, K=_K)
        ok = solution_correct(a, R, t_d, n)
        counts["second_plane"] += ok
        big = bool(np.linalg.norm(t_d) >= 0.3)
        counts["big_baseline"] += big
        counts["big_baseline_ok"] += ok and big
        axis = rng.normal(size=3)
        axis -= (axis @ n) * n
        prior = matrix_from_angle_axis(axis / np.linalg.norm(axis) * math.radians(20)) @ n
        counts["normal_prior"] += solution_correct(select_by_normal_prior(s1, prior), R, t_d, n)
        if done % 250 == 0:
            say(f"decomposition: {done}/{configs} configurations (baseline >= {min_baseline:g} d)")
    return {
        "configurations": configs,
        "min_baseline_over_d": min_baseline,
        "second_plane": counts["second_plane"] / configs,
        "second_plane_unrefined": counts["second_plane_unrefined"] / configs,
        # the plane's normal is barely observable when the baseline is small against its distance
        "second_plane_where_t_over_d_ge_0.3": counts["big_baseline_ok"] / max(counts["big_baseline"], 1),
        "share_t_over_d_ge_0.3": counts["big_baseline"] / configs,
        "normal_prior_20deg": counts["normal_prior"] / configs,
        "truth_among_visible": counts["truth_among_visible"] / configs,
        "mean_visible_solutions": float(np.mean(counts["visible_solutions"])),
        "rotation_deg_median": float(np.median(rot_deg)),
        "rotation_deg_max": float(np.max(rot_deg)),
    }


def _servo_frames(n_frames: int) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """A goal view and current views from nearby poses, rendered in lab-open."""
    from visnav.sim.robot import SimRobot  # noqa: PLC0415
    from visnav.sim.world import SimWorld  # noqa: PLC0415

    world = SimWorld("lab-open", 0)
    robot = SimRobot(world, 0)
    goal = robot.capture().image
    frames = []
    for k in range(n_frames):
        robot.drive(-0.1 if k % 2 == 0 else 0.08, 0.15 * (1 if k % 4 < 2 else -1), 0.2)
        frames.append(robot.capture().image)
    K = robot.intrinsics.K
    world.close()
    return goal, frames, K


def _servo_timings(n_frames: int, repeats: int, features: FeatureConfig) -> dict:
    cv2.setNumThreads(1)
    goal, frames, K = _servo_frames(n_frames)
    f_goal = detect(goal, features)
    orb = orb_detector(features)
    ours, ref = [], []
    prev = None
    for _ in range(repeats):
        for img in frames:
            t0 = time.perf_counter()
            f = detect(img, features)
            pairs = match(f_goal, f, features)
            try:
                fit = estimate_homography(f_goal.xy[pairs[:, 0]], f.xy[pairs[:, 1]])
                sols = decompose(fit.H, K=K, points_ref=f_goal.xy[pairs[fit.inliers, 0]])
                sol = sols[0] if prev is None else select_by_previous(sols, prev)
                prev = sol
                law_3d(sol.R, sol.t_over_d, 2.0)
            except DegenerateGeometryError:
                pass
            ours.append((time.perf_counter() - t0) * 1000)
            t0 = time.perf_counter()
            g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
            kp, desc = orb.detectAndCompute(g, None)
            knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(f_goal.descriptors, desc, k=2)
            good = [m[0] for m in knn if len(m) == 2 and m[0].distance < features.ratio * m[1].distance]
            a = np.float32([f_goal.xy[m.queryIdx] for m in good])
            b = np.float32([kp[m.trainIdx].pt for m in good])
            if len(a) >= 4:
                cv2.findHomography(a, b, cv2.USAC_MAGSAC, 3.0)
            ref.append((time.perf_counter() - t0) * 1000)
    cv2.setNumThreads(-1)
    return {"servo_iteration_ms_median": float(np.median(ours)), "opencv_pipeline_ms_median": float(np.median(ref)),
            "servo_iteration_ms_p90": float(np.percentile(ours, 90)),
            "opencv_pipeline_ms_p90": float(np.percentile(ref, 90)),
            "frames": n_frames * repeats, "features_goal": len(f_goal),
            "features": {"detector": features.detector, "max_features": features.max_features,
                         "levels": features.levels, "fast_threshold": features.fast_threshold}}


def bench_geometry(json_path: str | Path, *, configs: int = 1000, seed: int = 2024, noise_px: float = 0.5,
                   min_baseline: float = 0.15, servo_frames: int = 20, repeats: int = 5,
                   servo_features: FeatureConfig | None = None, progress: bool = True) -> dict:
    """Run both benchmarks and write the JSON.

    ``min_baseline`` is the least ``|t|/d`` of the headline configurations;
    the same seed is also run with no bound (``decomposition.all_baselines``)."""
    say = Progress("bench-geometry", progress)
    rates = _decomposition_rates(configs, seed, noise_px, say, min_baseline=min_baseline)
    unbounded = _decomposition_rates(configs, seed, noise_px, say)
    say(f"decomposition correct: {rates['second_plane']:.3f} (second plane), {rates['normal_prior_20deg']:.3f} "
        f"(normal prior); {unbounded['second_plane']:.3f} with no least baseline")
    if servo_features is None:
        # the robot's wall-servo ORB settings, with 500 features for a quarter of its 640x480 pixels
        from visnav.navigation.view_servo import ViewServoConfig  # noqa: PLC0415

        servo_features = replace(ViewServoConfig().features, max_features=500)
    timing = _servo_timings(servo_frames, repeats, servo_features)
    say(f"servo iteration {timing['servo_iteration_ms_median']:.2f} ms, OpenCV pipeline {timing['opencv_pipeline_ms_median']:.2f} ms")
    payload = {
        "decomposition_correct_rate": rates["second_plane"],
        "servo_iteration_ms_median": timing["servo_iteration_ms_median"],
        "opencv_pipeline_ms_median": timing["opencv_pipeline_ms_median"],
        "servo_over_opencv": timing["servo_iteration_ms_median"] / timing["opencv_pipeline_ms_median"],
        "decomposition": rates | {"all_baselines": unbounded, "noise_px": noise_px, "points": 50, "seed": seed,
                                  "rule": "rotation and normal within 1 deg, t/d within 2 %",
                                  "disambiguation": "compatible pair with a second plane (App. B), motion refined on both planes"},
        "servo": timing | {"image": "320x240 rendered, lab-open seed 0", "threads": 1},
        "versions": versions(),
    }
    if json_path is not None:
        write_json(json_path, payload)
    return payload
