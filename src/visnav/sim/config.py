"""Configuration of the simulated robot and worlds.

Defaults follow the thesis's platform (Sect. 1.5): a small differential-drive
lab robot, a camera of about 60 degrees horizontal field of view on a pan-tilt
head at a known height and tilt, wheel encoders and a forward ultrasonic range
finder. Numbers the thesis does not give are chosen like a small lab robot and
stated here, not in the code that uses them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from visnav.errors import InvalidInputError

__all__ = [
    "CameraConfig",
    "OdometryNoise",
    "SonarConfig",
    "RobotConfig",
    "WorldOptions",
    "LIGHTING_PRESETS",
    "config_to_dict",
]

LIGHTING_PRESETS = ("normal", "dim", "warm", "one-light-off")

#: The largest render size the offscreen buffer is allocated for.
MAX_RESOLUTION = (1920, 1440)


@dataclass(frozen=True)
class CameraConfig:
    """The pan-tilt camera.

    ``height_m`` is ``h`` and ``tilt_deg`` is ``A`` of Sect. 3.3.2 (downward
    tilt of the optical axis). The optical centre lies on both head axes, so
    ``h`` does not change when the head moves.
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = 60.0
    height_m: float = 0.50
    tilt_deg: float = 15.0
    forward_m: float = 0.10
    pan_limit_deg: float = 185.0
    tilt_limits_deg: tuple[float, float] = (-30.0, 60.0)

    def validate(self) -> None:
        w, h = self.width, self.height
        if not (isinstance(w, int) and isinstance(h, int)) or w < 16 or h < 16:
            raise InvalidInputError(f"camera resolution must be at least 16x16 pixels, got {w}x{h}")
        if w > MAX_RESOLUTION[0] or h > MAX_RESOLUTION[1]:
            raise InvalidInputError(
                f"camera resolution {w}x{h} is larger than the supported "
                f"{MAX_RESOLUTION[0]}x{MAX_RESOLUTION[1]}"
            )
        if not (10.0 <= self.hfov_deg <= 150.0):
            raise InvalidInputError(f"horizontal field of view must be 10-150 degrees, got {self.hfov_deg}")

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view for square pixels, degrees."""
        f = self.width / (2.0 * math.tan(math.radians(self.hfov_deg) / 2.0))
        return math.degrees(2.0 * math.atan(self.height / (2.0 * f)))


@dataclass(frozen=True)
class OdometryNoise:
    """Encoder and dead-reckoning errors.

    ``wheel_radius_sigma`` and ``track_sigma`` are relative calibration errors
    drawn once per episode (systematic drift); ``slip_sigma`` is a relative
    random error of each wheel's travel over one control interval (slip and
    uneven floor). ``ticks_per_rev`` quantizes the encoders. On top of these,
    the wheels really slip a little in MuJoCo's contact model (most in
    turns), which no encoder sees.

    Stated noise, with the defaults: the heading error stays below 6 % of
    the angle turned plus 1 degree, and on a loop of straight legs and turns
    the position error below 3 % of the distance driven plus 2 cm
    (``tests/test_sensors.py`` checks both after every leg). On long routes
    with many turns the position error grows faster (it integrates the
    heading error): the demo's 26-33 m teach routes end 1-6 % off.
    """

    ticks_per_rev: int = 2048
    wheel_radius_sigma: float = 0.004
    track_sigma: float = 0.006
    slip_sigma: float = 0.02

    @classmethod
    def none(cls) -> "OdometryNoise":
        """Perfect encoders (no calibration error, no slip, fine ticks)."""
        return cls(ticks_per_rev=1 << 20, wheel_radius_sigma=0.0, track_sigma=0.0, slip_sigma=0.0)


@dataclass(frozen=True)
class SonarConfig:
    """The sonar ring (ultrasonic range finders on the chassis rim, as on
    the thesis's lab robot). Each sonar is modelled as a fan of ``rays``
    MuJoCo rangefinder rays over its cone; its reading is the nearest echo.
    ``bearings_deg`` are the sonars' axes in the base frame (0 = forward,
    counter-clockwise positive); the first is the forward sonar that
    :attr:`SonarReading.range_m` reports. Seven front sonars 25 degrees
    apart see from -87.5 to 87.5 degrees without gaps; three rear ones see
    the 75 degrees behind the robot, where it backs off. A reading is the
    horizontal distance from the rim to the nearest echo."""

    max_range_m: float = 4.0
    min_range_m: float = 0.02
    cone_half_angle_deg: float = 12.5
    rays: int = 9
    height_m: float = 0.15
    noise_sigma_m: float = 0.01
    bearings_deg: tuple[float, ...] = (0.0, 25.0, -25.0, 50.0, -50.0, 75.0, -75.0, 180.0, 155.0, -155.0)
    #: elevations of the fans (deg, up positive): the beam is a cone, so it also sees what lies below
    #: its axis (a chair's 6 cm base: the -20 deg fan from 0.25 to 0.34 m, the -40 deg fan nearer, where
    #: the base passes under the -20 deg fan); a downward ray's floor echo is rejected (floor_reject_m),
    #: as a sonar mounted at a known height does
    elevations_deg: tuple[float, ...] = (0.0, -20.0, -40.0)
    floor_reject_m: float = 0.08  # echoes this near the floor range are the floor (the base pitches)


@dataclass(frozen=True)
class RobotConfig:
    """A small differential-drive lab robot."""

    v_max: float = 0.3
    omega_max: float = 1.0
    wheel_radius_m: float = 0.05
    track_m: float = 0.30
    base_radius_m: float = 0.17
    height_m: float = 0.55
    control_dt_s: float = 0.02
    camera: CameraConfig = field(default_factory=CameraConfig)
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    sonar: SonarConfig = field(default_factory=SonarConfig)


@dataclass(frozen=True)
class WorldOptions:
    """Variants of a world that a seed or a flag switches on.

    ``lighting`` is one of :data:`LIGHTING_PRESETS`; ``scene_change`` moves a
    part of the movable furniture (chairs, boxes, tables) the same way for the
    same seed; ``moving_obstacle`` adds a person walking back and forth.

    The person walks at 0.5 m/s, faster than the robot, and passes through
    furniture (it is a kinematic body). With ``person_yields`` it behaves as
    a pedestrian does: it stops while the robot stands on its way less than
    ``person_yield_distance_m`` (surface to surface) ahead of it, walks on
    when the way is clear, and turns back after waiting 3 s. Without it the
    person walks blindly into the robot from any side, which no sonar
    can prevent.
    """

    lighting: str = "normal"
    scene_change: bool = False
    moving_obstacle: bool = False
    person_yields: bool = True
    person_yield_distance_m: float = 0.4
    #: fault: the floor gets the walls' plaster texture (the floor looks like the walls)
    floor_like_walls: bool = False
    #: fault: width of the doorways of the corridor (the opening is 0.1 m less) and office layouts (m); None for
    #: their usual 0.95-1.1 m and 0.8-1.0 m
    door_width_m: float | None = None
    #: fault: new obstacles, cardboard boxes BLOCKER_SIZE_M wide standing at these floor points (x, y), m
    blockers: tuple[tuple[float, float], ...] = ()

    def validate(self) -> None:
        if self.lighting not in LIGHTING_PRESETS:
            raise InvalidInputError(
                f"unknown lighting preset {self.lighting!r}; choose one of {', '.join(LIGHTING_PRESETS)}"
            )
        if self.door_width_m is not None and not 0.1 <= self.door_width_m <= 1.5:
            raise InvalidInputError(f"door width must be in [0.1, 1.5] m, got {self.door_width_m}")
        for point in self.blockers:
            if len(point) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in point):
                raise InvalidInputError(f"a blocker is a finite floor point (x, y) in metres, got {point!r}")


def config_to_dict(cfg) -> dict:
    """A JSON-ready dict of a config dataclass (for result files)."""
    return asdict(cfg)
