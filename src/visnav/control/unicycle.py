"""A homography-based law for a differential-drive robot (Sect. 4.6's open problem).

The robot can only move forward and turn, so the 6-dof laws of
:mod:`visnav.control.laws` do not apply. The law here has two parts:

1. *Pose from the views.* The decomposed homography gives the camera motion
   ``cur_from_goal`` (``R``, ``t/d*``); with the known camera mount
   (``base_from_cam``: height, forward offset, tilt ``A``) it becomes the goal
   base pose ``(x, y, theta)`` in the current base frame, up to the scale
   ``d*`` (the goal plane's distance; a rough estimate acts as a gain, as
   in App. B where ``d*`` is "considered as a gain ratio").
   Among the decompositions, planar motion picks the one whose rotation is
   (nearly) a turn about the robot's vertical axis
   (:func:`select_planar_solution`), as in Fang et al. (2005) and
   Lopez-Nicolas, Guerrero & Sagues (2010), who exploit the same constraint.
   While the base turns, the pan-tilt head turns the camera back toward the
   goal's heading, so the goal view's features stay in the field of view
   (the mount at each frame enters through ``base_from_cam``).
2. *Steering.* The polar-coordinate law of Aicardi, Casalino, Bicchi &
   Balestrino ("Closed loop steering of unicycle-like vehicles via Lyapunov
   techniques", IEEE Robotics & Automation Magazine 2(1), 1995):
   with ``e`` the distance to the goal, ``alpha`` the angle between the
   robot's heading and the direction to the goal, ``phi`` that direction in
   the goal frame,

   .. math:: v = \\gamma \\cos\\alpha\\, e, \\qquad
             \\omega = k\\, \\alpha + \\gamma \\frac{\\cos\\alpha \\sin\\alpha}{\\alpha} (\\alpha + h\\, \\phi)

   and ``V = (e^2 + alpha^2 + h phi^2) / 2`` is a Lyapunov function
   (``dV/dt <= 0``) for any ``gamma, k, h > 0``: the robot converges to the
   goal pose along smooth paths that head toward the goal, which keeps the
   goal view's features (ahead of it) in the field of view. Near the goal
   the angles become ill-defined; there the law turns in place to the
   goal heading (:func:`unicycle_command`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from visnav.errors import DegenerateGeometryError
from visnav.geometry.homography import HomographySolution
from visnav.geometry.rotation import angle_axis_from_matrix

__all__ = ["UnicycleGains", "UnicycleServo", "PlaneDistance", "base_from_camera", "goal_pose_in_base",
           "is_floor_plane", "select_planar_solution", "polar_law", "unicycle_command"]


@dataclass(frozen=True)
class UnicycleGains:
    """Gains of the polar law and the final alignment.

    ``gamma`` (1/s), ``k`` (1/s), ``h`` (dimensionless) of Aicardi et al.;
    ``k_turn`` for the final in-place alignment; ``e_final_m`` the distance
    below which only the heading is corrected; within ``reverse_within_m``
    a goal behind the robot is reached driving backwards (the law with
    ``e -> -e``), so a small overshoot is undone without a loop.
    """

    gamma: float = 0.6
    k: float = 1.2
    h: float = 2.0
    k_turn: float = 1.0
    e_final_m: float = 0.02
    reverse_within_m: float = 0.15


def base_from_camera(height_m: float, forward_m: float, tilt_rad: float, pan_rad: float = 0.0) -> np.ndarray:
    """``base_from_cam`` (4, 4) of a camera at ``forward_m`` ahead of the base
    origin, ``height_m`` above the floor (the base origin is on the floor),
    panned by ``pan_rad`` (left positive) and tilted down by ``tilt_rad``.
    Camera axes as OpenCV; base x forward, y left, z up."""
    cA, sA = math.cos(tilt_rad), math.sin(tilt_rad)
    z = np.array([cA, 0.0, -sA])
    x = np.array([0.0, -1.0, 0.0])
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    cp, sp = math.cos(pan_rad), math.sin(pan_rad)
    Rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = Rz @ R
    T[:3, 3] = (forward_m, 0.0, height_m)
    return T


def select_planar_solution(solutions: list[HomographySolution], base_from_cam: np.ndarray,
                           base_from_cam_goal: np.ndarray | None = None) -> HomographySolution:
    """The decomposition that fits a ground robot best: its rotation is
    (nearly) a turn about the robot's vertical axis, and its plane is the
    floor or a vertical wall. ``base_from_cam_goal`` is the mount at the
    goal view (default: the same as now)."""
    if not solutions:
        raise DegenerateGeometryError("no decomposition to choose from")
    Rc = base_from_cam[:3, :3]
    Rg = (base_from_cam if base_from_cam_goal is None else base_from_cam_goal)[:3, :3]
    up_goal_cam = Rg.T @ np.array([0.0, 0.0, 1.0])  # world vertical in the goal camera frame

    def score(s):
        Rb = Rc @ s.R @ Rg.T
        w = angle_axis_from_matrix(Rb)
        off = float(np.hypot(w[0], w[1]))  # rotation about base x or y: not planar motion
        if s.n is not None:
            c = abs(float(s.n @ up_goal_cam))
            off += 0.5 * min(c, 1.0 - c)  # neither floor (c = 1) nor wall (c = 0)
        return off

    return min(solutions, key=score)


def is_floor_plane(sol: HomographySolution, base_from_cam_goal: np.ndarray) -> bool:
    """True when the solution's plane normal (goal camera frame) is nearer
    the world vertical than the horizontal: the floor, not a wall."""
    up_goal_cam = base_from_cam_goal[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return sol.n is not None and abs(float(sol.n @ up_goal_cam)) > 0.5


def goal_pose_in_base(sol: HomographySolution, d_goal_hat: float, base_from_cam: np.ndarray,
                      base_from_cam_goal: np.ndarray | None = None) -> np.ndarray:
    """The goal base pose ``(x, y, theta)`` in the current base frame.

    ``sol`` is the camera's ``cur_from_goal``; the metric translation is
    ``(t/d*) d*_hat``. With the head's mount now (``base_from_cam``) and at
    the goal view (``base_from_cam_goal``, default the same):
    ``base_cur_from_base_goal = T_bc,now T_cur_from_goal T_bc,goal^-1``.
    """
    T = np.eye(4)
    T[:3, :3] = sol.R
    T[:3, 3] = np.asarray(sol.t_over_d) * d_goal_hat
    goal_mount = base_from_cam if base_from_cam_goal is None else base_from_cam_goal
    Tb = base_from_cam @ T @ np.linalg.inv(goal_mount)
    yaw = math.atan2(Tb[1, 0], Tb[0, 0])
    return np.array([Tb[0, 3], Tb[1, 3], yaw])


class PlaneDistance:
    """The distance ``d*`` of the servoed plane from the goal camera, from
    the camera's motion: the homography measures where the camera is in the
    goal camera's frame in units of ``d*`` (``p = -R^T t/d*``), the wheel
    odometry measures in metres how far the camera moved, and distances agree
    in both, so ``|o_i - o_j| = d* |p_i - p_j|`` for any two frames ``i, j``.

    ``update`` takes each frame's solution and the camera centre's position
    ``(x, y)`` in the odometry frame (m) and returns the median of that ratio
    over the pairs of frames at least ``min_baseline_m`` apart (on the same
    plane: a normal more than ``same_plane_deg`` from the first one's starts
    afresh), or ``prior_m`` until ``min_pairs`` such pairs exist; clipped to
    ``bounds_m``. Without it, the guessed ``d*`` scales the camera's metric
    lever arm (the head sits ahead of the wheel axis) differently from the
    measured translation, and a base turned on the goal's spot reads as a
    goal some centimetres away.
    """

    def __init__(self, prior_m: float, *, min_baseline_m: float = 0.05, min_pairs: int = 3,
                 same_plane_deg: float = 15.0, bounds_m: tuple[float, float] = (0.2, 20.0)):
        if prior_m <= 0:
            raise DegenerateGeometryError(f"the plane's prior distance must be positive, got {prior_m}")
        self.prior_m, self.min_baseline_m, self.min_pairs = float(prior_m), min_baseline_m, min_pairs
        self.same_plane_cos, self.bounds_m = math.cos(math.radians(same_plane_deg)), bounds_m
        self._o: list[np.ndarray] = []
        self._p: list[np.ndarray] = []
        self._ratios: list[float] = []
        self._normal: np.ndarray | None = None

    def update(self, sol: HomographySolution, camera_xy_odom) -> float:
        """Add one frame (``sol``: ``cur_from_goal``; the camera's position in
        the odometry frame, (2,) m); returns the distance (m) to use now."""
        if sol.n is not None:
            n = np.asarray(sol.n, float)
            if self._normal is None or float(n @ self._normal) < self.same_plane_cos:
                self._o, self._p, self._ratios, self._normal = [], [], [], n
        o = np.asarray(camera_xy_odom, float)[:2]
        p = -np.asarray(sol.R, float).T @ np.asarray(sol.t_over_d, float)
        for oj, pj in zip(self._o, self._p):
            do, dp = float(np.linalg.norm(o - oj)), float(np.linalg.norm(p - pj))
            if do >= self.min_baseline_m and dp > 1e-9:
                self._ratios.append(do / dp)
        self._o.append(o)
        self._p.append(p)
        return self.distance_m

    @property
    def measured(self) -> bool:
        """Whether the camera's motion measures the distance yet (else the prior is used)."""
        return len(self._ratios) >= self.min_pairs

    def set_prior(self, prior_m: float) -> None:
        """Use ``prior_m`` (clipped to ``bounds_m``) until the motion measures the distance."""
        if not (prior_m > 0 and math.isfinite(prior_m)):
            raise DegenerateGeometryError(f"the plane's prior distance must be positive, got {prior_m}")
        self.prior_m = float(np.clip(prior_m, *self.bounds_m))

    @property
    def distance_m(self) -> float:
        if len(self._ratios) < self.min_pairs:
            return self.prior_m
        return float(np.clip(np.median(self._ratios), *self.bounds_m))


def polar_law(goal_in_base: np.ndarray, gains: UnicycleGains = UnicycleGains()) -> tuple[float, float]:
    """Aicardi et al. (1995) on the goal pose expressed in the robot frame.

    Returns ``(v m/s, omega rad/s)`` (unsaturated).
    """
    xg, yg, thg = (float(v) for v in goal_in_base)
    e = math.hypot(xg, yg)
    if e < 1e-9:
        return 0.0, gains.k_turn * thg
    # angle of the goal direction in the robot frame: alpha (robot heading error);
    # the same direction in the goal frame: phi = alpha - theta_g
    alpha = math.atan2(yg, xg)
    phi = _wrap(alpha - thg)
    if math.cos(alpha) < 0 and e < gains.reverse_within_m:
        # the goal is behind: the same law for the robot driving backwards
        # (heading turned by pi), so a small overshoot is undone by reversing
        e, alpha, phi = -e, _wrap(alpha + math.pi), _wrap(phi + math.pi)
    sinc_term = math.cos(alpha) * (math.sin(alpha) / alpha if abs(alpha) > 1e-9 else 1.0)
    v = gains.gamma * math.cos(alpha) * e
    omega = gains.k * alpha + gains.gamma * sinc_term * (alpha + gains.h * phi)
    return v, omega


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def unicycle_command(goal_in_base: np.ndarray, gains: UnicycleGains = UnicycleGains(), v_max: float = 0.3,
                     omega_max: float = 1.0) -> tuple[float, float]:
    """The polar law far from the goal, an in-place turn to the goal heading
    within ``gains.e_final_m``; both saturated to the robot's limits."""
    xg, yg, thg = (float(v) for v in goal_in_base)
    if math.hypot(xg, yg) < gains.e_final_m:
        v, omega = 0.0, gains.k_turn * _wrap(thg)
    else:
        v, omega = polar_law(goal_in_base, gains)
    scale = max(1.0, abs(v) / v_max, abs(omega) / omega_max)  # keep the path's curvature
    return v / scale, omega / scale


#: Leave the final alignment for a new approach only beyond this many ``e_final_m``.
REAPPROACH_FACTOR = 4.0


class UnicycleServo:
    """:func:`unicycle_command` with hysteresis between approaching and the
    final alignment: image noise makes the direction to a goal a few
    centimetres away meaningless, so once within ``e_final_m`` the robot only
    turns to the goal heading; only when that is done (within
    ``aligned_rad``) and the estimated distance is above
    ``REAPPROACH_FACTOR e_final_m`` does it approach again (a lateral offset
    of a few centimetres needs a parking manoeuvre that costs more heading
    accuracy than it gains in position). :attr:`done` tells when it is at rest on the goal.
    """

    def __init__(self, gains: UnicycleGains = UnicycleGains(), v_max: float = 0.3, omega_max: float = 1.0,
                 aligned_rad: float = math.radians(0.5)):
        self.gains, self.v_max, self.omega_max, self.aligned_rad = gains, v_max, omega_max, aligned_rad
        self.aligning = False
        self.done = False

    def __call__(self, goal_in_base: np.ndarray) -> tuple[float, float]:
        e = math.hypot(float(goal_in_base[0]), float(goal_in_base[1]))
        th = _wrap(float(goal_in_base[2]))
        self.done = False
        if not self.aligning and e < self.gains.e_final_m:
            self.aligning = True
        if self.aligning:
            if abs(th) > self.aligned_rad:
                return 0.0, float(np.clip(self.gains.k_turn * th, -self.omega_max, self.omega_max))
            if e > REAPPROACH_FACTOR * self.gains.e_final_m:
                self.aligning = False
            else:
                self.done = True
                return 0.0, 0.0
        return unicycle_command(goal_in_base, self.gains, self.v_max, self.omega_max)
