"""The body every algorithm talks to: the :class:`Robot` protocol and its data.

The thesis's platform (Sect. 1.5) is a differential-drive base with wheel
encoders, a forward ultrasonic range finder and a camera on a pan-tilt head.
:class:`Robot` is exactly that, and nothing more: no method returns ground
truth. ``visnav.sim.SimRobot`` implements it in MuJoCo; a real robot joins
visnav by implementing the same methods (see the README).

Frames: the odometry frame F is the base pose at the last
:meth:`Robot.reset_odometry` (Sect. 2.2.1: poses ``P_k = (x, y, theta)`` "in a
relative coordinate reference frame with respect to an initial camera pose").
The base frame has x forward, y left, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from visnav.geometry.camera import CameraIntrinsics

__all__ = ["Frame", "SonarReading", "corridor_clearance", "DriveReport", "CameraMount", "RobotSpec", "Robot"]


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits on the base.

    Attributes
    ----------
    height_m : float
        Height ``h`` of the optical centre above the floor (Sect. 3.3.2).
    forward_m : float
        Offset of the pan axis ahead of the base origin along base x.
    tilt_rad : float
        Default downward tilt ``A`` of the optical axis below the horizontal
        (Sect. 3.3.2; positive looks down).
    pan_limits_rad, tilt_limits_rad : tuple of float
        Mechanical range of the head.
    """

    height_m: float
    forward_m: float
    tilt_rad: float
    pan_limits_rad: tuple[float, float]
    tilt_limits_rad: tuple[float, float]


@dataclass(frozen=True)
class RobotSpec:
    """The chassis facts that missions plan with; a robot states them once.

    Attributes
    ----------
    body_radius_m : float
        Radius of the round footprint that must stay clear of obstacles.
    max_speed_m_s, max_turn_rate_rad_s : float
        Speed limits of the base (commands beyond are clipped).
    camera_mount : CameraMount
        Where the camera sits (height, tilt, head limits).
    max_accel_m_s2 : float or None
        Acceleration limit of the base; None where the drive reaches a
        commanded speed within one control period.
    """

    body_radius_m: float
    max_speed_m_s: float
    max_turn_rate_rad_s: float
    camera_mount: CameraMount
    max_accel_m_s2: float | None = None


@dataclass(frozen=True)
class Frame:
    """One capture from the robot's camera.

    Attributes
    ----------
    image : uint8 array, shape (H, W, 3)
        RGB image.
    timestamp_s : float
        Robot clock at capture, seconds.
    odom_pose : float array, shape (3,)
        Odometry estimate ``(x, y, theta)`` of the base in frame F, metres and
        radians. This is dead reckoning from the encoders, not ground truth.
    pan_rad, tilt_rad : float
        Head angles at capture (pan: positive turns left; tilt: positive down).
    """

    image: np.ndarray
    timestamp_s: float
    odom_pose: np.ndarray
    pan_rad: float
    tilt_rad: float


@dataclass(frozen=True)
class SonarReading:
    """Ultrasonic ranges of the sonar ring (or of one forward sonar).

    ``range_m`` is the forward sonar's distance to the nearest echo inside
    its cone, or ``None`` when there is no echo within ``max_range_m`` (never
    reported as 0). A robot with more sonars also gives, for each of them
    (the forward one first), ``ranges_m`` (m, or None), ``bearings_rad``
    (its axis in the base frame, counter-clockwise from forward) and
    ``origins_m`` (its position (x, y) in the base frame, m). A robot with
    one sonar leaves the three empty.
    """

    range_m: float | None
    max_range_m: float
    ranges_m: tuple = ()
    bearings_rad: tuple = ()
    origins_m: tuple = ()

    @property
    def has_echo(self) -> bool:
        return self.range_m is not None

    def echoes_base(self) -> np.ndarray:
        """Echo points of all sonars with an echo, in the base frame, shape (N, 2), m."""
        pts = [(ox + r * math.cos(b), oy + r * math.sin(b))
               for r, b, (ox, oy) in zip(self.ranges_m, self.bearings_rad, self.origins_m) if r is not None]
        return np.array(pts, float).reshape(-1, 2)

    def corridor_clearance(self, body_radius_m: float, margin_m: float = 0.0, heading_rad: float = 0.0) -> float:
        """Free distance (m) for a round body of ``body_radius_m`` driving
        straight along ``heading_rad`` (base frame; pi = backwards): from the
        body's edge to the nearest echo point inside the corridor it sweeps
        (``body_radius_m + margin_m`` either side of its path); infinity when
        none is inside (:func:`corridor_clearance`). A reading without the
        array's echoes gives the forward range (heading 0) or infinity (no
        knowledge)."""
        pts = self.echoes_base()
        if len(pts) == 0:
            single = not self.ranges_m and self.range_m is not None and abs(heading_rad) < 1e-9
            return float(self.range_m) if single else math.inf
        return corridor_clearance(pts, body_radius_m, margin_m, heading_rad)


def corridor_clearance(points_base: np.ndarray, body_radius_m: float, margin_m: float = 0.0,
                       heading_rad: float = 0.0) -> float:
    """Free distance (m) for a round body of ``body_radius_m`` centred at the
    base origin driving straight along ``heading_rad`` (rad, base frame):
    from the body's edge to the nearest of ``points_base`` ((N, 2) obstacle
    points in the base frame, m) inside the corridor the body sweeps
    (``body_radius_m + margin_m`` either side of its path); infinity when none
    is inside."""
    pts = np.asarray(points_base, float).reshape(-1, 2)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    pts = pts @ np.array([[c, -s], [s, c]])  # into the frame turned by heading_rad
    inside = (pts[:, 0] > 0) & (np.abs(pts[:, 1]) < body_radius_m + margin_m)
    if not inside.any():
        return math.inf
    x, y = pts[inside].T
    return float(np.min(x - np.sqrt(np.maximum(body_radius_m**2 - y**2, 0.0))))


@dataclass(frozen=True)
class DriveReport:
    """What happened during one :meth:`Robot.drive` call.

    Attributes
    ----------
    duration_s : float
        Time actually driven (shorter than asked when ``stopped_by_bumper``).
    v_mps, omega_radps : float
        The command after clipping to the robot's speed limits.
    bumped : bool
        The bumper touched something during the motion.
    stopped_by_bumper : bool
        Motion was cut short because ``stop_on_bump`` was set and it bumped.
    """

    duration_s: float
    v_mps: float
    omega_radps: float
    bumped: bool
    stopped_by_bumper: bool = False
    extra: dict = field(default_factory=dict)


@runtime_checkable
class Robot(Protocol):
    """A differential-drive robot with encoders, sonar, bumper and a pan-tilt camera."""

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Calibrated camera intrinsics (known, Sect. 1.5)."""
        ...

    @property
    def camera_mount(self) -> CameraMount:
        """Known camera height and tilt (Sect. 3.3.2)."""
        ...

    @property
    def spec(self) -> RobotSpec:
        """The chassis: body radius, speed limits, camera mount (:class:`RobotSpec`)."""
        ...

    @property
    def max_speed(self) -> tuple[float, float]:
        """Speed limits ``(v_max m/s, omega_max rad/s)``."""
        ...

    def capture(self) -> Frame:
        """Take one camera frame."""
        ...

    def sonar(self) -> SonarReading:
        """Read the sonars (:class:`SonarReading`)."""
        ...

    def bumper(self) -> bool:
        """True while the bumper touches something."""
        ...

    def odometry(self) -> np.ndarray:
        """Current odometry pose ``(x, y, theta)`` in frame F, shape ``(3,)``."""
        ...

    def reset_odometry(self) -> None:
        """Make the current base pose the origin of frame F."""
        ...

    def drive(self, v: float, omega: float, duration: float, *, stop_on_bump: bool = True,
              stop: bool = True) -> DriveReport:
        """Drive with forward speed ``v`` (m/s) and yaw rate ``omega`` (rad/s,
        positive left) for ``duration`` seconds, then stop. Commands beyond
        :attr:`max_speed` are clipped. With ``stop=False`` the wheels keep
        the command when the call returns, until the next one: a controller
        that sends a command every few tenths of a second then drives
        without braking between them (braking and speeding up again makes the
        wheels slip, which odometry cannot see)."""
        ...

    def set_pan_tilt(self, pan: float, tilt: float, *, wait: bool = True) -> None:
        """Move the head to ``pan`` and ``tilt`` radians; with ``wait`` return
        when it is there, otherwise at once (it keeps moving meanwhile)."""
        ...

    def time(self) -> float:
        """The robot's clock, seconds."""
        ...
