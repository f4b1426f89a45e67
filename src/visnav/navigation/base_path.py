"""The potential field of Sect. 5.4.2 for the differential-drive robot with
its pan-tilt head: the visibility constraint under the non-holonomic one
(the thesis's future work).

The free-flying camera of :mod:`visnav.planning.camera_path` moves along
the force in its 6-D pose space. The robot cannot: its base only drives
along its heading and turns, and its head only pans. Its controls are
``u = (v m/s, omega rad/s, pan rate rad/s)``, and the camera's pose in the
goal camera's frame, ``Y(q)`` (6,) with ``q = (goal base pose in the current
base frame (x m, y m, theta rad), pan rad)``, moves by ``dY = J(q) u dt``
with ``J = dY/du`` (6, 3), taken here by finite differences of the exact
kinematics (:func:`advance`).

The potential has two parts.

* *Attractive, with the non-holonomic constraint built in.* Aicardi et al.'s
  Lyapunov function ``V_a = (e^2 + alpha^2 + h phi^2) / 2`` in the polar
  coordinates of the goal (:mod:`visnav.control.unicycle`): a unicycle can
  lower it along admissible motions only, and the polar law
  (:class:`~visnav.control.unicycle.UnicycleServo`) is the control that
  does. The head pans to look along the goal's heading
  (``pan rate = k_pan (theta + goal_pan - pan)``; with ``k_pan = 1 /
  period`` the head is where the plain servo puts it after one period).
* *Visibility* (eq. 5.29, in the smooth form of
  :func:`visnav.planning.camera_path.visibility_potential`): its steepest
  descent among admissible controls is ``-J^T grad_Y V_r`` (the gradient
  projected on what the robot can do; the lateral motion it cannot make is
  left out, not approximated).

The command is ``u = u_a - kappa J^T grad_Y V_r``, saturated to the robot's
limits (the base's two controls together, so the path keeps its curvature). As in :func:`plan_camera_path`, a period
that would put a target point out of the image is halved until it does
not (:func:`plan_base_path`), so a planned path never crosses a pose where
the target leaves the view. The same command drives the MuJoCo robot from
each frame's homography estimate (``ViewServoConfig.visibility``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from visnav.control.unicycle import UnicycleGains, UnicycleServo, base_from_camera
from visnav.errors import InvalidInputError
from visnav.geometry.pose import compose, inverse, wrap_angle
from visnav.geometry.rotation import angle_axis_from_matrix
from visnav.planning.camera_path import band_potential, project_points, visibility_potential

__all__ = ["BasePathConfig", "BasePath", "MountGeometry", "advance", "camera_in_goal", "base_command",
           "plan_base_path"]


@dataclass(frozen=True)
class MountGeometry:
    """The head on the base (:class:`visnav.robot.CameraMount`'s geometry):
    height and forward offset of the pan axis (m), the tilt (rad, down
    positive), and the pan of the goal view (rad)."""

    height_m: float = 0.5
    forward_m: float = 0.1
    tilt_rad: float = math.radians(15.0)
    goal_pan_rad: float = 0.0


@dataclass(frozen=True)
class BasePathConfig:
    """The robot's potential field (module docs). ``band`` the border band
    as a fraction of the image width (``alpha`` of eq. 5.29 is ``band W``
    px; the potential's gradient does not change with the resolution, so
    one ``kappa`` serves every image size) and ``kappa`` the visibility
    weight (as :class:`~visnav.planning.camera_path.CameraPathConfig`), ``k_pan`` (1/s)
    the head's pull to the goal heading, ``period_s`` one control period,
    ``max_steps`` the most periods, the robot's limits, the polar law's
    gains, and the stop: within ``stop_m`` and ``stop_rad`` of the goal
    pose. ``repulsion=False`` is the plain servo (polar law and pan rule)."""

    band: float = 0.125
    kappa: float = 1e-3
    k_pan: float = 10.0
    period_s: float = 0.1
    max_steps: int = 1500
    v_max: float = 0.3
    omega_max: float = 1.0
    pan_rate_max: float = 3.0
    gains: UnicycleGains = field(default_factory=lambda: UnicycleGains(e_final_m=0.02))
    stop_m: float = 0.01
    stop_rad: float = math.radians(0.5)
    repulsion: bool = True

    def validate(self) -> None:
        if not (0 < self.band < 0.5 and self.kappa >= 0 and self.k_pan > 0 and self.period_s > 0
                and self.max_steps >= 1 and min(self.v_max, self.omega_max, self.pan_rate_max) > 0):
            raise InvalidInputError("band in (0, 0.5), k_pan, period_s and the limits > 0, kappa >= 0 and max_steps >= 1 are needed")

    def band_px(self, width: int) -> float:
        """``alpha`` (px) for an image ``width`` px wide."""
        return self.band * width


@dataclass(frozen=True)
class BasePath:
    """A run of :func:`plan_base_path`: ``states`` (k, 4) the goal pose in
    the base frame and the pan after each period, ``controls`` (k - 1, 3)
    the commands, ``pixels`` (k, N, 2) the target seen, ``converged``, and
    ``min_border_px`` the least distance of a target point to the image
    border (negative or ``-inf``: it left the view)."""

    states: np.ndarray
    controls: np.ndarray
    pixels: np.ndarray
    converged: bool
    min_border_px: float

    @property
    def length_m(self) -> float:
        """The base's path length (m): the chords between its positions in
        the goal base frame."""
        xy = np.array([inverse(g[:3])[:2] for g in self.states])
        return float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))


def advance(state, u, dt: float) -> np.ndarray:
    """The state (4,) after driving ``u = (v, omega, pan rate)`` for ``dt``
    seconds: the base moves on its arc (exact unicycle integration), the
    goal pose is re-expressed in the new base frame, the pan turns."""
    g = np.asarray(state, float)
    v, w, pr = (float(x) for x in u)
    th = w * dt
    if abs(th) < 1e-9:
        move = np.array([v * dt, 0.0, 0.0])
    else:
        r = v / w
        move = np.array([r * math.sin(th), r * (1 - math.cos(th)), th])
    goal = compose(inverse(move), g[:3])
    return np.array([*goal, g[3] + pr * dt])


def camera_in_goal(state, mount: MountGeometry) -> np.ndarray:
    """``Y = (t, u theta)`` (6,) of the current camera in the goal camera's
    frame (``X_goal = R X_cur + t``; :mod:`visnav.planning.camera_path`)."""
    gx, gy, gth, pan = (float(x) for x in state)
    Bg = np.eye(4)  # goal base in the current base frame
    Bg[:2, :2] = [[math.cos(gth), -math.sin(gth)], [math.sin(gth), math.cos(gth)]]
    Bg[:2, 3] = (gx, gy)
    T_bc = base_from_camera(mount.height_m, mount.forward_m, mount.tilt_rad, pan)
    T_goal = base_from_camera(mount.height_m, mount.forward_m, mount.tilt_rad, mount.goal_pan_rad)
    T = np.linalg.inv(T_goal) @ np.linalg.inv(Bg) @ T_bc
    return np.concatenate([T[:3, 3], angle_axis_from_matrix(T[:3, :3])])


def _jacobian(state, mount: MountGeometry, dt: float) -> np.ndarray:
    """``dY/du`` (6, 3) by central differences over a period of ``dt``."""
    J = np.zeros((6, 3))
    for i, step in enumerate((0.01, 0.02, 0.02)):
        e = np.zeros(3)
        e[i] = step
        Yp = camera_in_goal(advance(state, e, dt), mount)
        Ym = camera_in_goal(advance(state, -e, dt), mount)
        J[:, i] = (Yp - Ym) / (2 * step * dt)
    return J


def _pixel_jacobian(state, P: np.ndarray, K: np.ndarray, mount: MountGeometry, dt: float) -> np.ndarray:
    """``d pixels / du`` (N, 2, 3) of the target's points by central differences over a period of ``dt``."""
    J = np.zeros((len(P), 2, 3))
    for i, step in enumerate((0.01, 0.02, 0.02)):
        e = np.zeros(3)
        e[i] = step
        pp, _ = project_points(camera_in_goal(advance(state, e, dt), mount), P, K)
        pm, _ = project_points(camera_in_goal(advance(state, -e, dt), mount), P, K)
        J[:, :, i] = (pp - pm) / (2 * step * dt)
    return J


def base_command(state, steer: UnicycleServo, points_goal: np.ndarray, K: np.ndarray, size: tuple[int, int],
                 mount: MountGeometry, cfg: BasePathConfig, pixels: np.ndarray | None = None) -> np.ndarray:
    """The command ``u = (v, omega, pan rate)`` (3,) at ``state`` (4,):
    the polar law ``steer`` and the pan rule, plus (with ``cfg.repulsion``)
    ``-kappa J^T grad_Y V_r`` (module docs); ``(v, omega)`` scaled together
    to the base's limits (the path's curvature kept), the pan rate clipped.
    ``points_goal`` (N, 3): the target in the goal camera's frame (m).
    ``pixels`` (N, 2): where the same points are measured in the current
    image; given, the potential and its pixel gradient are taken there and
    only the map from controls to pixels comes from ``state`` (on a robot
    the image is measured to a pixel, the pose estimated to centimetres:
    the interaction-matrix form of eqs. 5.31-5.37)."""
    g = np.asarray(state, float)
    v, w = steer(g[:3])
    pr = cfg.k_pan * wrap_angle(g[2] + mount.goal_pan_rad - g[3])
    u = np.array([v, w, pr])
    if cfg.repulsion and not steer.done:
        band = cfg.band_px(size[0])
        if pixels is not None:
            V, dpx = band_potential(pixels, size, band, gradient=True)
            if math.isfinite(V) and V > 0:
                act = np.flatnonzero(np.any(dpx != 0, axis=1))
                Jp = _pixel_jacobian(g, np.asarray(points_goal, float)[act], K, mount, cfg.period_s)
                u = u - cfg.kappa * np.einsum("nk,nki->i", dpx[act], Jp)
        else:
            V, grad = visibility_potential(camera_in_goal(g, mount), points_goal, K, size, band, gradient=True)
            if math.isfinite(V) and V > 0:
                u = u - cfg.kappa * _jacobian(g, mount, cfg.period_s).T @ grad
    # the base's command keeps its direction under the base's limits; the head saturates on its own
    base = u[:2] / max(1.0, abs(u[0]) / cfg.v_max, abs(u[1]) / cfg.omega_max)
    return np.array([*base, float(np.clip(u[2], -cfg.pan_rate_max, cfg.pan_rate_max))])


def _border(px: np.ndarray, Z: np.ndarray, size) -> float:
    W, H = size
    if (Z <= 0).any() or not np.isfinite(px).all():
        return -math.inf
    return float(np.min(np.minimum.reduce([px[:, 0], W - px[:, 0], px[:, 1], H - px[:, 1]])))


def plan_base_path(state0, points_goal: np.ndarray, K: np.ndarray, size: tuple[int, int],
                   mount: MountGeometry = MountGeometry(), cfg: BasePathConfig | None = None) -> BasePath:
    """The robot's path from ``state0`` (4,: the goal base pose in the start
    base frame, m and rad, and the start pan) under :func:`base_command`,
    period by period, to within ``cfg.stop_m`` / ``cfg.stop_rad`` of the goal
    (or the polar law at rest). With repulsion, a period that would put a
    target point outside the image is halved (down to 1/64 of a period;
    then the path stops, not converged). ``points_goal`` (N >= 3, 3) in the
    goal camera's frame (m); ``K`` (3, 3); ``size`` (W, H) px."""
    cfg = cfg or BasePathConfig()
    cfg.validate()
    P = np.asarray(points_goal, float)
    s = np.asarray(state0, float).reshape(4)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3 or not np.isfinite(P).all() or not np.isfinite(s).all():
        raise InvalidInputError("points_goal must be finite (N >= 3, 3) and the start state finite (4,)")
    if cfg.repulsion:
        goal_px, goal_Z = project_points(np.zeros(6), P, K)
        if _border(goal_px, goal_Z, size) < cfg.band_px(size[0]):
            raise InvalidInputError(f"the target's points must lie at least {cfg.band_px(size[0]):.0f} px inside the goal "
                                    "image, or the visibility potential pushes away from the goal itself")
    steer = UnicycleServo(cfg.gains, cfg.v_max, cfg.omega_max)
    px, Z = project_points(camera_in_goal(s, mount), P, K)
    states, controls, pixels, border = [s], [], [px], _border(px, Z, size)
    converged = False
    for _ in range(cfg.max_steps):
        if math.hypot(s[0], s[1]) < cfg.stop_m and abs(wrap_angle(s[2])) < cfg.stop_rad:
            converged = True
            break
        u = base_command(s, steer, P, K, size, mount, cfg)
        if steer.done:
            converged = True
            break
        dt = cfg.period_s
        while True:
            cand = advance(s, u, dt)
            px, Z = project_points(camera_in_goal(cand, mount), P, K)
            if not cfg.repulsion or _border(px, Z, size) > 0:
                break
            dt /= 2.0
            if dt < cfg.period_s / 64:
                return BasePath(np.array(states), np.array(controls).reshape(-1, 3), np.array(pixels), False, border)
        s = cand
        states.append(s)
        controls.append(u * dt / cfg.period_s)
        pixels.append(px)
        border = min(border, _border(px, Z, size))
    return BasePath(np.array(states), np.array(controls).reshape(-1, 3), np.array(pixels), converged, border)
