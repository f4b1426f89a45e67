"""Servoing a ground robot onto one goal view, from images only, with the
polar law of :mod:`visnav.control.unicycle` (Aicardi et al. 1995) on the
goal pose in the base frame. That pose comes from the homography of one
plane the two views share, chosen by ``ViewServoConfig.plane``:

``"floor"`` (default)
    the floor, the one plane a ground robot always sees, at the known
    camera height: both images are warped to metric top views (the
    image-to-floor homography of :mod:`visnav.vision.birdseye`), and the
    floor homography between the views reduces to a rigid 2-D motion, fitted
    by RANSAC on ORB (SIFT as fallback) matches. ``n`` and ``d`` are known,
    so there is no decomposition to choose and no depth to guess.
``"wall"``
    the wall the goal faces (the thesis's assumption of a dominant plane):
    ORB features of the current frame matched to the goal view (SIFT where
    ORB finds no consistent plane), a robust homography, its decomposition
    (the planar-motion choice at every frame) with the wall's distance
    guessed (``d_goal_hat_m``) until the camera's odometry measures it
    (:class:`~visnav.control.unicycle.PlaneDistance`), the head turned to
    keep the wall in view.
    When the robust fit takes the floor (it often has more matches), the
    loop fits again on the floor's outliers and servos on the wall found
    there; without one it uses the floor at its known distance, the camera
    height (``prefer_wall``).

It stops when the estimated pose error is below 5 mm and 0.3 degrees (for
the wall also when the matched features move less than 1 px), or after
``max_iterations`` periods. The robot is any :class:`~visnav.robot.Robot`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from visnav.control.unicycle import (
    PlaneDistance,
    UnicycleGains,
    UnicycleServo,
    base_from_camera,
    goal_pose_in_base,
    is_floor_plane,
    select_planar_solution,
)
from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.geometry.epipolar import choose_model, triangulate
from visnav.geometry.estimation import HomographyFit, estimate_homography, seed_robust_fit
from visnav.geometry.homography import HomographySolution, decompose
from visnav.geometry.pose import compose, inverse, relative, wrap_angle
from visnav.navigation.base_path import BasePathConfig, MountGeometry, base_command
from visnav.robot import Robot
from visnav.vision.birdseye import BirdsEye, FloorMatcher
from visnav.vision.features import FeatureConfig, detect, match

__all__ = ["EssentialGoal", "HomographyGoal", "ViewServoConfig", "servo_robot_to_view"]


@dataclass(frozen=True)
class ViewServoConfig:
    """Parameters of :func:`servo_robot_to_view` (metres, degrees where the
    name says so, seconds of the robot's clock)."""

    #: the plane whose homography measures the pose: "floor" or "wall" (see the module docs)
    plane: str = "floor"
    #: weight of each floor measurement against the odometry prediction (1: measurements only)
    floor_blend: float = 0.4
    #: the floor's pose is accurate to millimetres at rest: the polar law may run down to 6 mm
    floor_gains: UnicycleGains = UnicycleGains(e_final_m=0.006)
    d_goal_hat_m: float = 2.0
    #: when the robust fit finds the floor, look for a wall plane among its outliers first
    prefer_wall: bool = True
    #: wall loop: inlier threshold (px) and least inliers of each frame's homography
    fit_threshold_px: float = 2.0
    fit_min_inliers: int = 12
    period_s: float = 0.1
    max_iterations: int = 400
    stop_translation_m: float = 0.005
    stop_rotation_deg: float = 0.3
    #: the wall loop's goal pose is noisy to 2-5 cm at 40-50 cm from the goal: below that the direction to the
    #: goal is noise, and the polar law chasing it turned the base away from the goal heading until the wall left
    #: the view, so within 5 cm only the heading is corrected
    gains: UnicycleGains = UnicycleGains(e_final_m=0.05)
    #: ORB of the wall-plane loop: a FAST threshold of 20 (the library default is 10) detects as many
    #: features on the goal walls about 25 % faster (`visnav bench geometry` times these settings)
    features: FeatureConfig = FeatureConfig(max_features=1000, fast_threshold=20)
    fallback: FeatureConfig | None = FeatureConfig(detector="sift", max_features=2000)
    #: the essential-matrix measurement (:class:`EssentialGoal`): GRIC's noise level (px), the least goal features
    #: with a triangulated depth that scale an essential matrix or measure by PnP, the least camera baseline (m)
    #: whose triangulations enter the goal scene's depths, the PnP inlier threshold (px), how far from planar
    #: a decomposed motion may be (the camera centre's height change over its displacement; the rotation's tilt, deg)
    gric_sigma_px: float = 1.0
    structure_min_points: int = 12
    structure_baseline_m: float = 0.15
    pnp_threshold_px: float = 3.0
    planar_max_rise: float = 0.35
    planar_max_tilt_deg: float = 6.0
    #: least median angle (deg) at which an essential matrix's inliers meet, for it to be used
    min_parallax_deg: float = 1.0
    #: the wall loop steers by the robot's potential field (:mod:`visnav.navigation.base_path`): the polar law and
    #: the pan rule plus the visibility potential of the goal's matched features, so they stay in view
    visibility: bool = False
    visibility_path: BasePathConfig = field(default_factory=BasePathConfig)
    #: the features kept in view: at most this many of the goal's inliers, all at least the band inside the goal image
    visibility_points: int = 60


def _homography(a: np.ndarray, b: np.ndarray, threshold_px: float, min_inliers: int) -> HomographyFit | None:
    """The robust homography of matches ``a`` -> ``b`` (N, 2) px, or None."""
    try:
        return estimate_homography(a, b, threshold_px=threshold_px, min_inliers=min_inliers)
    except DegenerateGeometryError:
        return None


def _fit(f_goal, image, feat_cfg, threshold_px: float, min_inliers: int):
    """Goal-to-current matches and their homography (inliers within
    ``threshold_px``, at least ``min_inliers``), or (.., .., None)."""
    f = detect(image, feat_cfg)
    pairs = match(f_goal, f, feat_cfg)
    a, b = f_goal.xy[pairs[:, 0]].astype(float), f.xy[pairs[:, 1]].astype(float)
    return a, b, _homography(a, b, threshold_px, min_inliers)


def _wall_fit(a, b, fit, K, T_bc, T_goal, threshold_px: float, min_inliers: int):
    """``(fit, solutions, chosen solution)`` of a wall plane among the
    matches that the floor's homography ``fit`` leaves out, or None. ``a``, ``b`` (N, 2): goal and
    current pixels; ``K`` (3, 3); ``T_bc``, ``T_goal`` (4, 4): base-from-
    camera now and at the goal."""
    rest = ~fit.inliers
    try:
        wall = estimate_homography(a[rest], b[rest], threshold_px=threshold_px, min_inliers=min_inliers)
        sols = decompose(wall.H, K=K, points_ref=a[rest][wall.inliers])
    except DegenerateGeometryError:
        return None
    if not sols:
        return None
    sol = select_planar_solution(sols, T_bc, T_goal)
    if is_floor_plane(sol, T_goal):
        return None
    inliers = np.zeros(len(a), bool)
    inliers[np.flatnonzero(rest)[wall.inliers]] = True
    return HomographyFit(wall.H, inliers, wall.rms_px), sols, sol


def _camera_in_goal_camera(goal_hint, T_bc: np.ndarray, T_goal: np.ndarray) -> np.ndarray:
    """The current camera's centre (3,) in the goal camera's frame (m) when
    the goal base is at ``goal_hint`` (x, y, theta) in the current base
    frame; ``T_bc``, ``T_goal`` (4, 4): base-from-camera now and at the goal."""
    x, y, th = (float(v) for v in inverse(np.asarray(goal_hint, float)))  # current base in the goal base frame
    B = np.eye(4)
    B[:2, :2] = [[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]]
    B[:2, 3] = (x, y)
    return (np.linalg.inv(T_goal) @ B @ T_bc)[:3, 3]


class HomographyGoal:
    """The goal base pose from one frame by the image homography to the goal
    view and its decomposition (the thesis's pipeline, Sect. 4.3 and App. B):
    the ``plane="wall"`` measurement of :func:`servo_robot_to_view`, also the
    final approach of the navigator's ``servo="thesis"``.

    ``goal_image`` uint8 (H, W, 3) taken with the head at ``goal_pan``,
    ``goal_tilt`` (rad); ``robot`` gives the mount and intrinsics. Each
    :meth:`measure` matches ORB features (SIFT when ORB finds no consistent
    plane), fits a robust homography, decomposes it, keeps the planar-motion
    solution, prefers a wall among the floor's outliers (``prefer_wall``),
    and scales ``t/d*`` by the camera height for the floor or by the wall's
    distance measured from the camera's motion
    (:class:`~visnav.control.unicycle.PlaneDistance`, ``d_goal_hat_m`` until
    then). The estimator keeps that distance's history, so one instance
    serves one approach. ``matches``: a callable from a frame's image to
    its putative matches with the goal view, ``(goal pixels (M, 2), frame
    pixels (M, 2))``, used instead of ``cfg.features`` (for example a
    memory's stored features of the goal view,
    :meth:`visnav.localization.Localizer.matched_pixels`).
    """

    def __init__(self, robot: Robot, goal_image: np.ndarray, cfg: ViewServoConfig, goal_pan: float, goal_tilt: float,
                 matches=None):
        self.cfg, self.goal_image, self.matches = cfg, goal_image, matches
        self.mount = robot.camera_mount
        self.K = robot.intrinsics.K
        self.f_goal = detect(goal_image, cfg.features) if matches is None else None
        self.f_goal_fallback = None
        self.T_goal = base_from_camera(self.mount.height_m, self.mount.forward_m, goal_tilt, goal_pan)
        self.distance = PlaneDistance(cfg.d_goal_hat_m)
        #: the wall's distance fixed by a hint (m), or None (see :meth:`measure`)
        self.hinted_distance_m: float | None = None
        self.hint_baseline_m = 0.3
        #: fewest homography inliers of any measured frame
        self.min_inliers = 10**9
        #: the last measurement's plane: (normal in the goal camera's frame, d* m, goal inlier pixels (M, 2)), or None
        self.last_plane = None

    def measure(self, frame, goal_hint: np.ndarray | None = None) -> tuple[np.ndarray, float] | None:
        """``(goal pose (x m, y m, theta rad) in the base frame at the frame's
        capture, mean image motion (px) of the inliers between the goal view
        and the frame)``, or None when no plane with enough consistent
        matches decomposes.

        ``goal_hint`` (3,): where the goal is believed to be (base frame,
        metric; for example from a fix in the memory, then the odometry's
        prediction). Of the decomposition's solutions, the one nearest the
        hint is taken. And the first hint with the camera at least
        ``hint_baseline_m`` from the goal camera fixes the wall's distance
        for the rest of the approach (``d*`` is a constant of the goal view):
        the homography gives the camera's position in the goal camera's frame
        in units of ``d*``, the hint in metres, and their ratio is ``d*``.
        Without hints, the camera's motion measures it (PlaneDistance)."""
        cfg, mount = self.cfg, self.mount
        T_bc = base_from_camera(mount.height_m, mount.forward_m, frame.tilt_rad, frame.pan_rad)
        if self.matches is None:
            a, b, fit = _fit(self.f_goal, frame.image, cfg.features, cfg.fit_threshold_px, cfg.fit_min_inliers)
        else:
            a, b = self.matches(frame.image)
            fit = _homography(a, b, cfg.fit_threshold_px, cfg.fit_min_inliers)
        if fit is None and cfg.fallback is not None:
            # ORB finds no consistent plane on this frame: try SIFT (slower, more robust)
            if self.f_goal_fallback is None:
                self.f_goal_fallback = detect(self.goal_image, cfg.fallback)
            a, b, fit = _fit(self.f_goal_fallback, frame.image, cfg.fallback, cfg.fit_threshold_px, cfg.fit_min_inliers)
        if fit is None:
            return None
        try:
            sols = decompose(fit.H, K=self.K, points_ref=a[fit.inliers])
        except DegenerateGeometryError:
            return None
        if not sols:
            return None  # no decomposition puts the plane in front of the camera
        # the robot moves on the floor: the planar-motion rule applies at every frame
        sol = select_planar_solution(sols, T_bc, self.T_goal)
        if cfg.prefer_wall and is_floor_plane(sol, self.T_goal):
            # the floor won the robust fit; the wall is the plane this loop servos on (the floor's tiled
            # texture repeats every 0.6-1.25 m, so its homography can lock onto the wrong tile): fit again on
            # the floor's outliers, and keep the floor only when no wall plane is among them
            wall = _wall_fit(a, b, fit, self.K, T_bc, self.T_goal, cfg.fit_threshold_px, cfg.fit_min_inliers)
            if wall is not None:
                fit, sols, sol = wall
        self.min_inliers = min(self.min_inliers, fit.n_inliers)
        floor = is_floor_plane(sol, self.T_goal)
        if goal_hint is not None:
            # the decomposition's two-fold ambiguity: of the solutions of this plane, the one nearest the hint
            same = [s_ for s_ in sols if is_floor_plane(s_, self.T_goal) == floor]
            sol = min(same, key=lambda s_: _pose_gap(goal_pose_in_base(s_, self._distance(s_, floor, goal_hint, T_bc),
                                                                        T_bc, self.T_goal), goal_hint))
        # the plane's distance from the goal camera: the camera height for the floor, which the robot knows
        # (a floor homography's t/d scaled by the wall guess overstated the motion up to 7 times); for a wall,
        # the hint's or the guess until the camera's motion measures it (PlaneDistance)
        d_goal = self._distance(sol, floor, goal_hint, T_bc)
        if not floor and self.hinted_distance_m is None and goal_hint is not None:
            self.hinted_distance_m = self._scale_from_hint(sol, goal_hint, T_bc, self.hint_baseline_m)
        if not floor and self.hinted_distance_m is None:
            th = frame.odom_pose[2]
            rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
            d_goal = self.distance.update(sol, frame.odom_pose[:2] + rot @ T_bc[:2, 3])
        est = goal_pose_in_base(sol, d_goal, T_bc, self.T_goal)
        disp = float(np.linalg.norm(a[fit.inliers] - b[fit.inliers], axis=1).mean())
        self.last_plane = (None if sol.n is None else np.asarray(sol.n, float), d_goal, a[fit.inliers], b[fit.inliers])
        return est, disp

    def target_points(self, band_px: float, size: tuple[int, int], most: int):
        """The last measured frame's inlier features of the goal view that lie
        at least ``band_px`` inside the goal image of ``size`` (W, H):
        ``(points (M <= most, 3) on the measured plane in the goal camera's
        frame (m), their pixels in that frame (M, 2))``, or None (no plane
        yet, or fewer than 3 such points). A feature at goal pixel ``a`` is
        ``d* r / (n^T r)``, ``r = K^-1 (a, 1)``."""
        if self.last_plane is None or self.last_plane[0] is None:
            return None
        n, d, a, b = self.last_plane
        W, H = size
        keep = (a[:, 0] >= band_px) & (a[:, 0] <= W - band_px) & (a[:, 1] >= band_px) & (a[:, 1] <= H - band_px)
        a, b = a[keep], b[keep]
        if len(a) > most:
            pick = np.linspace(0, len(a) - 1, most).round().astype(int)
            a, b = a[pick], b[pick]
        r = np.column_stack([a, np.ones(len(a))]) @ np.linalg.inv(self.K).T
        den = r @ n
        ok = den > 1e-6
        if ok.sum() < 3:
            return None
        return d * r[ok] / den[ok, None], b[ok]

    def _distance(self, sol, floor: bool, goal_hint, T_bc: np.ndarray) -> float:
        """``d*`` (m) for solution ``sol``: the camera height for the floor;
        for a wall the motion's measurement, else the hint's, else the prior."""
        if floor:
            return self.mount.height_m
        if self.hinted_distance_m is not None:
            return self.hinted_distance_m
        if goal_hint is not None:
            d = self._scale_from_hint(sol, goal_hint, T_bc, 0.0)
            if d is not None:
                return d
        return self.distance.distance_m

    def _scale_from_hint(self, sol, goal_hint: np.ndarray, T_bc: np.ndarray, baseline_m: float) -> float | None:
        """The wall's distance ``d*`` (m) that puts the camera where the metric
        goal pose ``goal_hint`` does (see :meth:`measure`), or None when the
        camera is nearer the goal camera than ``baseline_m`` (or 1 cm)."""
        metric = _camera_in_goal_camera(goal_hint, T_bc, self.T_goal)
        unit = -np.asarray(sol.R, float).T @ np.asarray(sol.t_over_d, float)  # the same in units of d*
        if np.linalg.norm(metric) >= max(baseline_m, 0.01) and np.linalg.norm(unit) > 1e-6:
            return float(np.clip(np.linalg.norm(metric) / np.linalg.norm(unit), *self.distance.bounds_m))
        return None


class EssentialGoal:
    """The goal base pose from one frame when the goal view's scene is not
    one plane (thesis Sect. 4.4): the essential matrix of the matches with
    the goal view gives the relative pose while the goal scene is unknown,
    and triangulates that scene; once enough of it is known, PnP on it
    gives the metric pose at any baseline. The final approach of the
    navigator's ``servo="essential"``; one instance serves one approach (it
    keeps the scene).

    Each :meth:`measure`:

    1. takes the frame's putative matches with the goal view
       (``matches(image) -> (goal pixels (M, 2), frame pixels (M, 2))``, for
       example :meth:`visnav.localization.Localizer.matched_pixels`) and lets
       Torr's GRIC choose between a homography and an essential matrix
       (:func:`visnav.geometry.epipolar.choose_model`);
    2. **essential** (GRIC chose it; ``X_cur = R X_goal + t``, ``|t| = 1``,
       ``cv2.recoverPose``): a motion that is not planar (the camera centre
       rising more than ``planar_max_rise`` of its displacement, or the
       rotation tilted more than ``planar_max_tilt_deg``) or whose inliers
       meet at a median angle under ``min_parallax_deg`` (a turn on the
       spot: the direction of ``t`` is noise) is not used. The inliers are
       triangulated with the unit baseline
       (:func:`~visnav.geometry.epipolar.triangulate`); the metric baseline
       ``s`` is the median ratio of the depths already known for the same
       goal features to these (at least ``structure_min_points``), or,
       before any are known, the distance between the cameras that
       ``goal_hint`` implies once it is at least ``hint_baseline_m``. Frames
       with ``s >= structure_baseline_m`` add their depths ``s Z`` to the
       goal scene (in the goal camera's frame, a median per feature);
    3. **structure** (at least ``structure_min_points`` matched goal
       features with depths known before this frame): they are 3-D points of the goal camera,
       and ``cv2.solvePnPRansac`` with the frame's pixels, refined by
       Levenberg-Marquardt, gives the metric pose (Hartley and Zisserman
       Sect. 7.1). This is the measurement whenever it exists; the
       essential matrix's pose is used only without it. An error in the
       hinted scale scales the scene and so the pose, but not the place
       where the images coincide, which is the goal;
    4. the pose (cur_from_goal camera) becomes the goal base pose in the
       base frame (:func:`~visnav.control.unicycle.goal_pose_in_base`).

    ``robot`` gives the mount and intrinsics; ``goal_pan``, ``goal_tilt``
    (rad) the goal view's head. :attr:`models` counts the frames measured
    by each route.
    """

    def __init__(self, robot: Robot, cfg: ViewServoConfig, goal_pan: float, goal_tilt: float, matches):
        self.cfg, self.matches = cfg, matches
        self.mount = robot.camera_mount
        self.K = np.asarray(robot.intrinsics.K, float)
        self.T_goal = base_from_camera(self.mount.height_m, self.mount.forward_m, goal_tilt, goal_pan)
        self.hint_baseline_m = 0.3
        #: the goal scene: a goal feature's pixel key -> its triangulated depths (m) in the goal camera
        self.depths: dict[tuple[int, int], list[float]] = {}
        #: frames measured by each route ("essential", "structure") and not at all ("none")
        self.models = {"essential": 0, "structure": 0, "none": 0}
        self.min_inliers = 10**9

    @staticmethod
    def _keys(a: np.ndarray) -> list[tuple[int, int]]:
        """A goal feature's key: its pixel to 1/8 px (stored features repeat exactly)."""
        q = np.round(np.asarray(a, float) * 8).astype(np.int64)
        return [(int(u), int(v)) for u, v in q]

    def measure(self, frame, goal_hint: np.ndarray | None = None) -> tuple[np.ndarray, float] | None:
        """``(goal pose (x m, y m, theta rad) in the base frame at the frame's
        capture, mean image motion (px) of the inliers between the goal view
        and the frame)``, or None when neither route measures (see the class
        docs). ``goal_hint`` (3,): where the goal is believed to be (base
        frame, metric), which scales the first essential matrices."""
        a, b = self.matches(frame.image)
        a, b = np.asarray(a, float).reshape(-1, 2), np.asarray(b, float).reshape(-1, 2)
        T_bc = base_from_camera(self.mount.height_m, self.mount.forward_m, frame.tilt_rad, frame.pan_rad)
        out = route = None
        if len(a) >= 8:
            keys = self._keys(a)
            pnp = self._from_structure(a, b, keys, T_bc)  # on the scene as known before this frame
            try:
                choice = choose_model(a, b, self.K, sigma_px=self.cfg.gric_sigma_px)
            except DegenerateGeometryError:
                choice = None
            if choice is not None and choice.model == "essential" and choice.essential is not None:
                out, route = self._from_essential(choice.essential, a, b, keys, T_bc, goal_hint), "essential"
            if pnp is not None:
                out, route = pnp, "structure"
        if out is None:
            self.models["none"] += 1
            return None
        self.models[route] += 1
        est, inliers = out
        self.min_inliers = min(self.min_inliers, int(inliers.sum()))
        return est, float(np.linalg.norm(a[inliers] - b[inliers], axis=1).mean())

    def _planar(self, R: np.ndarray, t_unit: np.ndarray, T_bc: np.ndarray) -> bool:
        """Whether ``cur_from_goal`` (R, unit t) is a motion of a robot on the floor."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t_unit
        Tb = T_bc @ T @ np.linalg.inv(self.T_goal)  # the goal base in the current base (unit translation)
        rise = abs(Tb[2, 3]) / max(float(np.linalg.norm(Tb[:3, 3])), 1e-9)
        tilt = math.degrees(math.acos(float(np.clip(Tb[2, 2], -1.0, 1.0))))
        return rise <= self.cfg.planar_max_rise and tilt <= self.cfg.planar_max_tilt_deg

    def _from_essential(self, e, a, b, keys, T_bc, goal_hint):
        cfg = self.cfg
        if not self._planar(e.R, e.t, T_bc):
            return None
        idx = np.flatnonzero(e.inliers)
        X = triangulate(self.K, e.R, e.t, a[idx], b[idx])
        zg, zc = X[:, 2], (X @ e.R.T + e.t)[:, 2]
        ok = np.isfinite(zg) & (zg > 1e-3) & (zc > 1e-3) & (zg < 1e3)
        idx, zg, X = idx[ok], zg[ok], X[ok]
        if len(idx) < 8:
            return None
        centre = -e.R.T @ e.t  # the current camera's centre in the goal camera's frame (unit baseline)
        cos = np.sum(X * (X - centre), axis=1) / np.maximum(
            np.linalg.norm(X, axis=1) * np.linalg.norm(X - centre, axis=1), 1e-12)
        if math.degrees(float(np.median(np.arccos(np.clip(cos, -1.0, 1.0))))) < cfg.min_parallax_deg:
            return None  # (almost) a turn on the spot: the baseline's direction is noise
        ratios = [float(np.median(self.depths[keys[i]])) / z for i, z in zip(idx, zg, strict=True) if keys[i] in self.depths]
        if len(ratios) >= cfg.structure_min_points:
            s = float(np.median(ratios))
        elif goal_hint is not None:
            s = self._hint_baseline(goal_hint, T_bc)
            if s is None:
                return None
        else:
            return None
        if s >= cfg.structure_baseline_m:
            for i, z in zip(idx, zg, strict=True):
                self.depths.setdefault(keys[i], []).append(s * float(z))
        inliers = np.zeros(len(a), bool)
        inliers[idx] = True
        est = goal_pose_in_base(HomographySolution(e.R, e.t, None), s, T_bc, self.T_goal)
        return est, inliers

    def _hint_baseline(self, goal_hint: np.ndarray, T_bc: np.ndarray) -> float | None:
        """The metric distance (m) between the goal camera and the current one
        that ``goal_hint`` implies, or None under ``hint_baseline_m``."""
        d = float(np.linalg.norm(_camera_in_goal_camera(goal_hint, T_bc, self.T_goal)))
        return d if d >= self.hint_baseline_m else None

    def _from_structure(self, a, b, keys, T_bc):
        cfg = self.cfg
        idx = [i for i, k in enumerate(keys) if k in self.depths]
        if len(idx) < cfg.structure_min_points:
            return None
        Z = np.array([np.median(self.depths[keys[i]]) for i in idx])
        rays = np.column_stack([a[idx], np.ones(len(idx))]) @ np.linalg.inv(self.K).T
        X = rays * Z[:, None]  # the goal features in the goal camera's frame (m)
        seed_robust_fit()
        ok, rvec, tvec, inl = cv2.solvePnPRansac(X, b[idx], self.K, None, reprojectionError=cfg.pnp_threshold_px,
                                                 iterationsCount=200, confidence=0.999, flags=cv2.SOLVEPNP_EPNP)
        if not ok or inl is None or len(inl) < cfg.structure_min_points:
            return None
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], b[idx][inl], self.K, None, rvec, tvec)
        R = cv2.Rodrigues(rvec)[0]
        t = tvec.ravel()
        if not self._planar(R, t / max(float(np.linalg.norm(t)), 1e-9), T_bc) and np.linalg.norm(t) > 0.02:
            return None
        inliers = np.zeros(len(a), bool)
        inliers[np.asarray(idx)[inl]] = True
        return goal_pose_in_base(HomographySolution(R, t, None), 1.0, T_bc, self.T_goal), inliers


def _pose_gap(a: np.ndarray, b: np.ndarray) -> float:
    """How far apart two planar poses (3,) are: metres plus 0.5 m per radian."""
    d = relative(a, b)
    return math.hypot(d[0], d[1]) + 0.5 * abs(float(d[2]))


def servo_robot_to_view(robot: Robot, goal_image: np.ndarray, cfg: ViewServoConfig, *, goal_pan: float = 0.0,
                        goal_tilt: float | None = None, on_step=None) -> dict:
    """Servo the robot to the pose where ``goal_image`` was taken (images
    only); ``goal_pan``/``goal_tilt`` are the head angles of the goal view."""
    goal_tilt = robot.camera_mount.tilt_rad if goal_tilt is None else goal_tilt
    if cfg.plane == "floor":
        return _servo_on_floor(robot, goal_image, cfg, goal_pan, goal_tilt, on_step)
    if cfg.plane != "wall":
        raise InvalidInputError(f"unknown servo plane {cfg.plane!r}; choose floor or wall")
    goal = HomographyGoal(robot, goal_image, cfg, goal_pan, goal_tilt)
    mount = robot.camera_mount
    pan_lim = min(abs(mount.pan_limits_rad[0]), abs(mount.pan_limits_rad[1]), math.radians(100))
    steer = UnicycleServo(cfg.gains, *robot.max_speed)
    failures = 0
    reason = "max iterations"
    it = 0
    est = np.zeros(3)
    for it in range(cfg.max_iterations):
        frame = robot.capture()
        m = goal.measure(frame)
        if m is None:
            failures += 1
            if failures >= 5:
                reason = "lost the goal view's features"
                break
            robot.drive(0.0, 0.0, cfg.period_s)  # a bad frame: wait for the next
            continue
        failures = 0
        est, disp = m
        if cfg.visibility:
            done = _act_visibility(robot, goal, frame.pan_rad, steer, est, cfg, goal_pan, goal_tilt, pan_lim, on_step, still=disp < 1.0)
        else:
            done = _act(robot, steer, est, cfg, goal_pan, goal_tilt, pan_lim, on_step, still=disp < 1.0)
        if done:
            reason = "converged"
            break
    robot.set_pan_tilt(goal_pan, goal_tilt)
    return {"iterations": it + 1, "stop_reason": reason, "min_inliers": int(goal.min_inliers), "final_estimate": est.tolist()}


def _act(robot: Robot, steer: UnicycleServo, est: np.ndarray, cfg: ViewServoConfig, goal_pan: float,
         goal_tilt: float, pan_lim: float, on_step, still: bool = False) -> bool:
    """One servo period on the goal pose ``est`` (x m, y m, theta rad; base
    frame): True when converged (``est`` within the stop tolerances, the
    image ``still``, or the polar law at rest), else the polar law drives
    for ``period_s`` with the head turned along the goal view's heading."""
    if still or (math.hypot(est[0], est[1]) < cfg.stop_translation_m and abs(math.degrees(est[2])) < cfg.stop_rotation_deg):
        return True
    v, w = steer(est)
    if steer.done:
        return True
    # keep the camera looking along the goal's heading: the goal view's features (or floor) stay in view
    robot.set_pan_tilt(float(np.clip(est[2] + goal_pan, -pan_lim, pan_lim)), goal_tilt, wait=False)
    robot.drive(v, w, cfg.period_s, stop_on_bump=True)
    if on_step is not None:
        on_step()
    return False


def _act_visibility(robot: Robot, goal: HomographyGoal, pan: float, steer: UnicycleServo, est: np.ndarray, cfg: ViewServoConfig,
                    goal_pan: float, goal_tilt: float, pan_lim: float, on_step, still: bool = False) -> bool:
    """One period of :func:`_act` steered by the robot's potential field
    (:func:`visnav.navigation.base_path.base_command`) on the goal's matched
    features (:meth:`HomographyGoal.target_points`); where too few of them
    lie inside the band, the plain law drives this period."""
    if still or (math.hypot(est[0], est[1]) < cfg.stop_translation_m and abs(math.degrees(est[2])) < cfg.stop_rotation_deg):
        return True
    intr, mount = robot.intrinsics, robot.camera_mount
    pcfg = cfg.visibility_path
    target = goal.target_points(pcfg.band_px(intr.width), (intr.width, intr.height), cfg.visibility_points)
    if target is None:
        return _act(robot, steer, est, cfg, goal_pan, goal_tilt, pan_lim, on_step, still)
    P, pixels = target
    geom = MountGeometry(mount.height_m, mount.forward_m, goal_tilt, goal_pan)
    v, w, pan_rate = base_command(np.array([*est, pan]), steer, P, intr.K, (intr.width, intr.height), geom,
                                  BasePathConfig(**{**pcfg.__dict__, "period_s": cfg.period_s}), pixels=pixels)
    if steer.done:
        return True
    robot.set_pan_tilt(float(np.clip(pan + pan_rate * cfg.period_s, -pan_lim, pan_lim)), goal_tilt, wait=False)
    robot.drive(v, w, cfg.period_s, stop_on_bump=True)
    if on_step is not None:
        on_step()
    return False


def _servo_on_floor(robot: Robot, goal_image: np.ndarray, cfg: ViewServoConfig, goal_pan: float, goal_tilt: float,
                    on_step) -> dict:
    """The ``plane="floor"`` loop of :func:`servo_robot_to_view`: each frame's
    floor is registered against the goal view's; the goal base pose is
    ``G_c o P o G_g^-1`` (``P`` the goal camera's ground frame in the current
    one's, ``G = (forward_m, 0, pan)`` a camera's ground frame in its base
    frame) and drives the polar law; the head pans to look along the goal
    view's heading, so that both views keep seeing the same floor while the
    base turns (the visibility constraint of a ground robot)."""
    mount = robot.camera_mount
    robot.set_pan_tilt(goal_pan, goal_tilt)
    intr = robot.intrinsics
    matcher = FloorMatcher(BirdsEye(intr.K, intr.width, intr.height, mount.height_m, goal_tilt))
    goal_ground = np.array([mount.forward_m, 0.0, goal_pan])
    pan_lim = min(abs(mount.pan_limits_rad[0]), abs(mount.pan_limits_rad[1]), math.radians(100))
    steer = UnicycleServo(cfg.floor_gains, *robot.max_speed)
    failures, min_inliers, reason, est = 0, 10**9, "max iterations", np.zeros(3)
    have, odo_prev = False, robot.odometry()
    it = 0
    for it in range(cfg.max_iterations):
        frame = robot.capture()
        if have:
            # predict the goal in the new base frame from the wheel odometry since the last frame
            est = compose(inverse(relative(odo_prev, frame.odom_pose)), est)
        odo_prev = frame.odom_pose
        reg = matcher.register("goal", goal_image, frame.image)
        if not reg.ok:
            failures += 1
            if failures >= 5:
                reason = "lost the goal view's floor"
                break
            robot.drive(0.0, 0.0, cfg.period_s)  # a bad frame: wait for the next
            continue
        failures = 0
        min_inliers = min(min_inliers, reg.inliers)
        cur_ground = np.array([mount.forward_m, 0.0, frame.pan_rad])
        meas = compose(compose(cur_ground, reg.pose), inverse(goal_ground))
        # blend with the prediction: the base pitches as it accelerates, and a few tenths of a degree of
        # camera tilt move the top view's far floor by centimetres (an alpha filter on odometry)
        est = meas if not have else est + cfg.floor_blend * np.array([*(meas[:2] - est[:2]), wrap_angle(meas[2] - est[2])])
        have = True
        if _act(robot, steer, est, cfg, goal_pan, goal_tilt, pan_lim, on_step):
            reason = "converged"
            break
    robot.set_pan_tilt(goal_pan, goal_tilt)
    return {"iterations": it + 1, "stop_reason": reason, "min_inliers": int(min_inliers), "final_estimate": est.tolist()}
