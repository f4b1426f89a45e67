"""``SimRobot``: the :class:`~visnav.robot.Robot` protocol on a MuJoCo world.

Everything it returns is what a real robot would measure: camera images,
encoder dead reckoning (with calibration error, slip and quantization),
a noisy sonar, a bumper. Ground truth stays in :class:`~visnav.sim.oracle.Oracle`.
"""

from __future__ import annotations

import math

import numpy as np

from visnav.errors import InvalidInputError
from visnav.geometry.camera import CameraIntrinsics, intrinsics_from_hfov
from visnav.geometry.pose import wrap_angle
from visnav.robot import CameraMount, DriveReport, Frame, RobotSpec, SonarReading
from visnav.sim.mjcf import sonar_ray_name
from visnav.sim.world import SimWorld

__all__ = ["SimRobot"]

HEAD_TOLERANCE_RAD = math.radians(0.3)
HEAD_TIMEOUT_S = 3.0


class SimRobot:
    """A differential-drive robot in a :class:`SimWorld`.

    Parameters
    ----------
    world : SimWorld
    rng : numpy.random.Generator or int, optional
        Source of sensor noise and of the episode's calibration errors.
    """

    def __init__(self, world: SimWorld, rng: np.random.Generator | int | None = None):
        self.world = world
        self.config = world.robot_config
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._side_rng = self._rng.spawn(1)[0]  # side sonars' noise: the forward sonar's stream stays as it was
        cam = self.config.camera
        self._intrinsics = intrinsics_from_hfov(cam.width, cam.height, math.radians(cam.hfov_deg))
        self._mount = CameraMount(
            height_m=cam.height_m,
            forward_m=cam.forward_m,
            tilt_rad=math.radians(cam.tilt_deg),
            pan_limits_rad=(-math.radians(cam.pan_limit_deg), math.radians(cam.pan_limit_deg)),
            tilt_limits_rad=tuple(math.radians(v) for v in cam.tilt_limits_deg),
        )
        n = self.config.odometry
        # systematic calibration errors of this episode (the robot believes the nominal values)
        self._true_scale_left = 1.0 + self._rng.normal(0.0, n.wheel_radius_sigma)
        self._true_scale_right = 1.0 + self._rng.normal(0.0, n.wheel_radius_sigma)
        self._track_belief = self.config.track_m * (1.0 + self._rng.normal(0.0, n.track_sigma))
        self._steps_per_control = max(1, round(self.config.control_dt_s / world.timestep))
        self._bump_geoms = self._robot_geoms()
        self._floor_geom = world.mj.mj_name2id(world.model, world.mj.mjtObj.mjOBJ_GEOM, "floor")
        self.reset_odometry()

    # ---------------------------------------------------------------- protocol
    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._intrinsics

    @property
    def camera_mount(self) -> CameraMount:
        return self._mount

    @property
    def max_speed(self) -> tuple[float, float]:
        return (self.config.v_max, self.config.omega_max)

    @property
    def spec(self) -> RobotSpec:
        c = self.config
        return RobotSpec(body_radius_m=c.base_radius_m, max_speed_m_s=c.v_max, max_turn_rate_rad_s=c.omega_max,
                         camera_mount=self._mount)

    def time(self) -> float:
        return self.world.time

    def capture(self) -> Frame:
        img = self.world.render("head")
        return Frame(
            image=img,
            timestamp_s=self.world.time,
            odom_pose=self.odometry(),
            pan_rad=self._joint("pan"),
            tilt_rad=self._joint("tilt"),
        )

    def sonar(self) -> SonarReading:
        """The sonar ring: each sonar's nearest echo over its rays (horizontal
        distance; a downward ray's floor echo rejected), with Gaussian range
        noise. Sensors are computed here only (the world steps with MuJoCo's
        sensor stage disabled)."""
        cfg = self.config.sonar
        mj, m, d = self.world.mj, self.world.model, self.world.data
        n_rays = max(1, cfg.rays)
        with self.world.sensors_enabled():
            mj.mj_forward(m, d)
            per_sonar = n_rays * len(cfg.elevations_deg)
            rays = np.array([[self.world.sensor(sonar_ray_name(j, k))[0] for k in range(per_sonar)]
                             for j in range(len(cfg.bearings_deg))])
        elev = np.repeat(np.radians(cfg.elevations_deg), n_rays)
        down = elev < -1e-6
        floor_r = np.where(down, cfg.height_m / np.sin(np.where(down, -elev, 1.0)), np.inf)  # along the ray
        ranges = []
        for j, rr in enumerate(rays):
            echo = (rr >= 0.0) & ~(down & (rr > floor_r - cfg.floor_reject_m))  # a downward ray's floor echo: no echo
            rr = np.where(echo, rr * np.cos(elev), -1.0)  # horizontal distance
            hit = (rr >= 0.0) & (rr <= cfg.max_range_m)
            if not hit.any():
                ranges.append(None)
                continue
            r = float(rr[hit].min())
            if cfg.noise_sigma_m > 0:  # the forward sonar keeps its own noise stream
                r += float((self._rng if j == 0 else self._side_rng).normal(0.0, cfg.noise_sigma_m))
            ranges.append(min(max(r, cfg.min_range_m), cfg.max_range_m))
        rim = self.config.base_radius_m + 0.002
        bearings = tuple(math.radians(b) for b in cfg.bearings_deg)
        return SonarReading(ranges[0], cfg.max_range_m, tuple(ranges), bearings,
                            tuple((rim * math.cos(b), rim * math.sin(b)) for b in bearings))

    def bumper(self) -> bool:
        d = self.world.data
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in self._bump_geoms) != (g2 in self._bump_geoms):
                other = g2 if g1 in self._bump_geoms else g1
                if other != self._floor_geom:
                    return True
        return False

    def odometry(self) -> np.ndarray:
        return self._odom.copy()

    def reset_odometry(self) -> None:
        self._odom = np.zeros(3)
        self._last_ticks = self._ticks()

    def drive(self, v: float, omega: float, duration: float, *, stop_on_bump: bool = True,
              stop: bool = True) -> DriveReport:
        """Drive with ``(v, omega)`` for ``duration`` s (see :class:`~visnav.robot.Robot`).

        The wheels get ``(v -+ omega * track / 2) / r`` rad/s; the physics runs at
        its own timestep and odometry is integrated every ``control_dt_s``.
        With ``stop`` (default) the wheels are braked to rest at the end (0.1 s
        more); without, they keep turning at the commanded speeds until the
        next command (a bump still stops them).
        """
        for name, val in (("v", v), ("omega", omega), ("duration", duration)):
            if not math.isfinite(float(val)):
                raise InvalidInputError(f"{name} must be finite, got {val}")
        if duration < 0:
            raise InvalidInputError(f"duration must be >= 0 s, got {duration}")
        vmax, wmax = self.max_speed
        v = float(np.clip(v, -vmax, vmax))
        omega = float(np.clip(omega, -wmax, wmax))
        r, b = self.config.wheel_radius_m, self.config.track_m
        wl, wr = (v - omega * b / 2) / r, (v + omega * b / 2) / r
        self._set_wheels(wl, wr)
        n_ctrl = int(round(duration / self.config.control_dt_s))
        bumped = stopped = False
        t0 = self.world.time
        for _ in range(n_ctrl):
            self.world.step(self._steps_per_control)
            self._integrate_odometry()
            if self.bumper():
                bumped = True
                if stop_on_bump and v > 0:
                    stopped = True
                    break
        if not stop and not stopped:
            return DriveReport(self.world.time - t0, v, omega, bumped, stopped)
        self._set_wheels(0.0, 0.0)
        # brake: let the wheels come to rest (the base is light; this takes ~0.1 s)
        for _ in range(5):
            self.world.step(self._steps_per_control)
            self._integrate_odometry()
        return DriveReport(self.world.time - t0, v, omega, bumped, stopped)

    def set_pan_tilt(self, pan: float, tilt: float, *, wait: bool = True) -> None:
        """Command the head; with ``wait`` (default) step until it is there,
        otherwise return at once and let it move during the next motions."""
        lo, hi = self._mount.pan_limits_rad
        tlo, thi = self._mount.tilt_limits_rad
        if not (lo <= pan <= hi) or not (tlo <= tilt <= thi):
            raise InvalidInputError(
                f"pan {pan:.3f} rad / tilt {tilt:.3f} rad outside the head's range "
                f"[{lo:.2f}, {hi:.2f}] / [{tlo:.2f}, {thi:.2f}]"
            )
        d = self.world.data
        d.ctrl[self.world.actuator_id("pan")] = pan
        d.ctrl[self.world.actuator_id("tilt")] = tilt
        if not wait:
            return
        t_end = self.world.time + HEAD_TIMEOUT_S
        while self.world.time < t_end:
            self.world.step(self._steps_per_control)
            self._integrate_odometry()
            if abs(self._joint("pan") - pan) < HEAD_TOLERANCE_RAD and abs(self._joint("tilt") - tilt) < HEAD_TOLERANCE_RAD:
                vel = abs(d.qvel[self.world.joint_dof_adr("pan")]) + abs(d.qvel[self.world.joint_dof_adr("tilt")])
                if vel < 0.02:
                    break

    # ---------------------------------------------------------------- internals
    def _robot_geoms(self) -> set[int]:
        mj, m = self.world.mj, self.world.model
        out = set()
        for g in range(m.ngeom):
            name = mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or ""
            if name.startswith("robot/") and "caster" not in name:
                out.add(g)
        return out

    def _joint(self, name: str) -> float:
        return float(self.world.data.qpos[self.world.joint_qpos_adr(name)])

    def _set_wheels(self, wl: float, wr: float) -> None:
        d = self.world.data
        d.ctrl[self.world.actuator_id("wheel_left")] = wl
        d.ctrl[self.world.actuator_id("wheel_right")] = wr

    def _ticks(self) -> np.ndarray:
        tpr = self.config.odometry.ticks_per_rev
        ang = np.array([self._joint("wheel_left"), self._joint("wheel_right")])  # absolute encoders
        return np.floor(ang / (2 * math.pi) * tpr)

    def _integrate_odometry(self) -> None:
        """Dead reckoning from encoder ticks (midpoint rule).

        The true wheels differ from the nominal radius by the episode's
        calibration error and slip randomly; the robot integrates with the
        nominal radius and its believed track width.
        """
        n = self.config.odometry
        ticks = self._ticks()
        dticks = ticks - self._last_ticks
        self._last_ticks = ticks
        if not dticks.any():
            return
        r = self.config.wheel_radius_m
        dl, dr = dticks * (2 * math.pi / n.ticks_per_rev) * r
        # what the encoders count is what the wheels turned; the ground travel
        # differs by the calibration error and slip, which the robot does not know:
        # we model that as an error on the robot's estimate.
        dl /= self._true_scale_left
        dr /= self._true_scale_right
        if n.slip_sigma > 0:
            dl *= 1.0 + self._rng.normal(0.0, n.slip_sigma)
            dr *= 1.0 + self._rng.normal(0.0, n.slip_sigma)
        ds = (dl + dr) / 2
        dth = (dr - dl) / self._track_belief
        x, y, th = self._odom
        mid = th + dth / 2
        self._odom = np.array([x + ds * math.cos(mid), y + ds * math.sin(mid), float(wrap_angle(th + dth))])
