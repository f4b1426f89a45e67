"""Fault injection: a :class:`~visnav.robot.Robot` whose sensors fail on schedule.

:class:`FaultyRobot` wraps any robot (the simulator's or a real one) and,
for one window of its clock, corrupts what the mission sees, the way such
faults show on a real platform:

==============  ==============================================================
kind            what the mission sees while the fault is on
==============  ==============================================================
blackout        black images (a camera that drops out)
frozen          the last good image again and again, stamped with the current
                time and odometry (a driver that stops updating its buffer)
blur            each image smeared by a linear motion-blur kernel
features        half the image, in random tiles, smoothed flat (features lost)
slip            odometry that jumps by a burst of error and keeps it (a wheel
                spinning on the floor)
encoder         odometry that stops; the motion meanwhile is lost for good
sonar-dead      one sonar of the ring never reports an echo again
sonar-phantom   sonars reporting echoes of nothing, at random
kidnap          the robot carried off once (``teleport``; odometry sees nothing)
==============  ==============================================================

A fault that is not a sensor's (the goal's place blocked by a new
obstacle) belongs to the world: ``visnav.sim.WorldOptions.blockers``.

Nothing here knows the truth; the experiments score the missions with the
simulator's oracle (``visnav eval faults``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from visnav.errors import InvalidInputError
from visnav.geometry.pose import compose, relative
from visnav.robot import DriveReport, Frame, Robot, SonarReading

__all__ = ["FAULT_KINDS", "FaultConfig", "Fault", "FaultyRobot", "motion_blur", "drop_tiles"]

#: The sensor faults :class:`FaultyRobot` injects.
FAULT_KINDS = ("blackout", "frozen", "blur", "features", "slip", "encoder", "sonar-dead", "sonar-phantom", "kidnap")


@dataclass(frozen=True)
class FaultConfig:
    """How strong each fault is, and when it comes.

    Times are seconds of the robot's clock after the wrapper is made (the
    mission's start); ranges ``(lo, hi)`` are drawn uniformly per run.
    """

    #: the fault begins this long after the start
    start_s: tuple[float, float] = (3.0, 12.0)
    #: and lasts this long (blackout, frozen, encoder); blur, features and phantom echoes last window_s
    duration_s: tuple[float, float] = (1.0, 3.0)
    window_s: tuple[float, float] = (4.0, 8.0)
    #: length of the motion-blur kernel (px, along a random direction)
    blur_px: int = 21
    #: fraction of the image's tiles (tiles x tiles grid) smoothed flat
    drop_fraction: float = 0.5
    tiles: int = 8
    #: wheel slip: the odometry error it leaves (m along the heading, degrees of heading), built up over burst_s
    slip_m: float = 0.15
    slip_deg: float = 8.0
    burst_s: float = 0.5
    #: phantom echoes: the chance that a reading gets one, and its range (m)
    phantom_rate: float = 0.3
    phantom_range_m: tuple[float, float] = (0.12, 0.5)

    def validate(self) -> None:
        for name in ("start_s", "duration_s", "window_s", "phantom_range_m"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi and math.isfinite(hi)):
                raise InvalidInputError(f"{name} must be a range 0 <= lo <= hi, got {(lo, hi)}")
        if self.blur_px < 1 or self.tiles < 1 or not 0 <= self.drop_fraction <= 1 or not 0 <= self.phantom_rate <= 1:
            raise InvalidInputError("blur_px and tiles must be >= 1, drop_fraction and phantom_rate in [0, 1]")


@dataclass(frozen=True)
class Fault:
    """One scheduled fault: ``kind`` (one of :data:`FAULT_KINDS`) on from
    ``start_s`` to ``start_s + duration_s`` (robot clock, s, from the
    wrapper's start); ``sonar`` the ring index a sonar fault hits;
    ``angle_rad`` the blur direction; ``seed`` the fault's own random stream."""

    kind: str
    start_s: float
    duration_s: float
    sonar: int = 0
    angle_rad: float = 0.0
    seed: int = 0

    @classmethod
    def draw(cls, kind: str, config: FaultConfig, rng: np.random.Generator, n_sonars: int = 1) -> Fault:
        """A fault of ``kind`` with its times and details drawn from ``config``."""
        if kind not in FAULT_KINDS:
            raise InvalidInputError(f"unknown fault {kind!r}; choose one of {', '.join(FAULT_KINDS)}")
        long = kind in ("blur", "features", "sonar-phantom")
        dur = rng.uniform(*(config.window_s if long else config.duration_s))
        if kind == "slip":
            dur = config.burst_s
        if kind in ("sonar-dead", "kidnap"):
            dur = math.inf if kind == "sonar-dead" else 0.0
        return cls(kind, float(rng.uniform(*config.start_s)), float(dur), int(rng.integers(max(1, n_sonars))),
                   float(rng.uniform(0, math.pi)), int(rng.integers(1 << 30)))


def motion_blur(image: np.ndarray, length_px: int, angle_rad: float) -> np.ndarray:
    """``image`` (H, W[, 3]) smeared along ``angle_rad`` (image x axis, radians)
    by a line kernel of ``length_px`` pixels (``cv2.filter2D``)."""
    k = np.zeros((length_px, length_px), np.float32)
    c = (length_px - 1) / 2.0
    dx, dy = math.cos(angle_rad) * c, math.sin(angle_rad) * c
    cv2.line(k, (round(c - dx), round(c - dy)), (round(c + dx), round(c + dy)), 1.0, 1)
    return cv2.filter2D(image, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)


def drop_tiles(image: np.ndarray, fraction: float, tiles: int, rng: np.random.Generator) -> np.ndarray:
    """``image`` with ``fraction`` of its ``tiles`` x ``tiles`` grid cells,
    chosen at random, replaced by a strong Gaussian blur of themselves (no
    corners left inside them; their borders blend with the neighbours)."""
    h, w = image.shape[:2]
    smooth = cv2.GaussianBlur(image, (0, 0), sigmaX=max(h, w) / tiles / 2)
    out = image.copy()
    cells = rng.permutation(tiles * tiles)[: round(fraction * tiles * tiles)]
    for cell in cells:
        r, c = divmod(int(cell), tiles)
        rs, cs = slice(r * h // tiles, (r + 1) * h // tiles), slice(c * w // tiles, (c + 1) * w // tiles)
        out[rs, cs] = smooth[rs, cs]
    return out


class FaultyRobot:
    """A :class:`~visnav.robot.Robot` that passes everything through to
    ``robot`` except while ``fault`` is on (see the module's table).

    ``teleport``: for a kidnap, a callable that carries the real robot away
    (the simulator's experiments give one; a real robot's operator lifts it).
    ``log`` lists what was injected: (robot time s, what).
    """

    def __init__(self, robot: Robot, fault: Fault | None, config: FaultConfig | None = None,
                 teleport: Callable[[], None] | None = None):
        self._r = robot
        self.fault, self.cfg = fault, config or FaultConfig()
        self._t0 = robot.time()
        self._rng = np.random.default_rng(fault.seed if fault else 0)
        self._teleport = teleport
        self._last_image: np.ndarray | None = None
        # odometry as reported = compose(_rep_base, compose(_extra, relative(_raw_base, raw)))
        self._raw_base = self._rep_base = np.zeros(3)
        self._extra = np.zeros(3)
        self._phase = "before"
        self.log: list[tuple[float, str]] = []
        if fault is not None and fault.kind == "kidnap" and teleport is None:
            raise InvalidInputError("a kidnap fault needs a teleport callable")

    def __getattr__(self, name):  # intrinsics, camera_mount, spec, max_speed, set_pan_tilt, bumper, time, ...
        return getattr(self._r, name)

    # ------------------------------------------------------------ schedule
    def _on(self, kind: str) -> bool:
        f = self.fault
        if f is None or f.kind != kind:
            return False
        t = self._r.time() - self._t0
        on = f.start_s <= t < f.start_s + f.duration_s
        if on and self._phase == "before":
            self._phase = "on"
            self.log.append((self._r.time(), f"{kind} begins"))
        elif not on and self._phase == "on" and t >= f.start_s + f.duration_s:
            self._phase = "after"
            self.log.append((self._r.time(), f"{kind} ends"))
        return on

    def _update_odometry_fault(self) -> None:
        """Advance the slip / encoder state machine to the robot's clock."""
        f = self.fault
        if f is None or f.kind not in ("slip", "encoder", "kidnap") or self._phase == "after":
            return
        t = self._r.time() - self._t0
        raw = self._r.odometry()
        if self._phase == "before" and t >= f.start_s:
            self._raw_base, self._rep_base = raw, self._report(raw)
            self._extra = np.zeros(3)
            self._phase = "on"
            self.log.append((self._r.time(), f"{f.kind} begins"))
            if f.kind == "kidnap":
                self._teleport()
                self._phase = "after"
                return
        if self._phase != "on":
            return
        if f.kind == "slip":
            frac = min(1.0, (t - f.start_s) / f.duration_s) if f.duration_s > 0 else 1.0
            self._extra = frac * np.array([self.cfg.slip_m, 0.0, math.radians(self.cfg.slip_deg)])
        if t >= f.start_s + f.duration_s:
            if f.kind == "encoder":  # counts come back; what was driven meanwhile is lost
                self._rep_base, self._raw_base = self._report(self._raw_base), raw
            self._phase = "after"
            self.log.append((self._r.time(), f"{f.kind} ends"))

    def _report(self, raw: np.ndarray) -> np.ndarray:
        if self._phase == "on" and self.fault.kind == "encoder":
            raw = self._raw_base  # the encoders stopped counting
        return compose(self._rep_base, compose(self._extra, relative(self._raw_base, np.asarray(raw, float))))

    # ------------------------------------------------------------ sensors
    def odometry(self) -> np.ndarray:
        self._update_odometry_fault()
        return self._report(self._r.odometry())

    def reset_odometry(self) -> None:
        self._r.reset_odometry()
        self._raw_base = self._rep_base = self._extra = np.zeros(3)

    def capture(self) -> Frame:
        self._update_odometry_fault()
        frame = self._r.capture()
        image = frame.image
        if self._on("blackout"):
            image = np.zeros_like(image)
        elif self._on("frozen") and self._last_image is not None:
            image = self._last_image
        elif self._on("blur"):
            image = motion_blur(image, self.cfg.blur_px, self.fault.angle_rad)
        elif self._on("features"):
            image = drop_tiles(image, self.cfg.drop_fraction, self.cfg.tiles, self._rng)
        else:
            self._last_image = image
        return replace(frame, image=image, odom_pose=self._report(frame.odom_pose))

    def sonar(self) -> SonarReading:
        reading = self._r.sonar()
        f = self.fault
        if f is None or f.kind not in ("sonar-dead", "sonar-phantom"):
            return reading
        ranges = list(reading.ranges_m) or [reading.range_m]
        j = f.sonar % len(ranges)
        if self._on("sonar-dead"):
            ranges[j] = None
        elif self._on("sonar-phantom") and self._rng.random() < self.cfg.phantom_rate:
            ranges[int(self._rng.integers(len(ranges)))] = float(self._rng.uniform(*self.cfg.phantom_range_m))
        else:
            return reading
        if reading.ranges_m:
            return replace(reading, range_m=ranges[0], ranges_m=tuple(ranges))
        return replace(reading, range_m=ranges[0])

    def drive(self, v: float, omega: float, duration: float, *, stop_on_bump: bool = True,
              stop: bool = True) -> DriveReport:
        # ``stop`` passed on only when asked for, so that a robot whose drive() lacks it works as before
        rep = self._r.drive(v, omega, duration, stop_on_bump=stop_on_bump, **({} if stop else {"stop": False}))
        self._update_odometry_fault()
        return rep
