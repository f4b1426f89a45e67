"""A skeleton for plugging a real robot into visnav: implement the Robot protocol.

Replace ``FakeHardware`` by your robot's drivers (wheel encoders, sonar ring,
bumper, camera on a pan-tilt head). Everything visnav needs is in the ten
members of :class:`visnav.robot.Robot`; nothing there reports ground truth.
Run this file to check an adapter: it drives a square and prints what the
odometry integrated. The test suite runs it too.
"""

from __future__ import annotations

import math
import time

import numpy as np

from visnav.geometry.camera import intrinsics_from_hfov
from visnav.robot import CameraMount, DriveReport, Frame, Robot, RobotSpec, SonarReading


class FakeHardware:
    """Stands in for the drivers: wheels that turn as commanded, a camera that
    sees noise, one forward sonar 2 m from a wall, a bumper never pressed."""

    TICKS_PER_M = 10_000.0
    WHEEL_BASE_M = 0.33

    def __init__(self) -> None:
        self.ticks = np.zeros(2)  # left, right encoder counts
        self.clock_s = 0.0
        self.rng = np.random.default_rng(0)

    def set_wheel_speeds(self, left_m_s: float, right_m_s: float, seconds: float) -> None:
        self.ticks += np.array([left_m_s, right_m_s]) * seconds * self.TICKS_PER_M
        self.clock_s += seconds

    def grab_image(self) -> np.ndarray:
        return self.rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)

    def sonar_m(self) -> float | None:
        return 2.0


class MyRobot:
    """The adapter: a differential-drive robot seen through the Robot protocol."""

    max_speed = (0.3, 1.0)  # m/s, rad/s

    def __init__(self, hw: FakeHardware) -> None:
        self.hw = hw
        self.intrinsics = intrinsics_from_hfov(320, 240, math.radians(60))  # from your calibration
        self.camera_mount = CameraMount(height_m=0.5, forward_m=0.1, tilt_rad=math.radians(15),
                                        pan_limits_rad=(-math.pi, math.pi), tilt_limits_rad=(-0.5, 1.0))
        # the chassis facts missions plan with: footprint, speed limits, camera
        self.spec = RobotSpec(body_radius_m=0.2, max_speed_m_s=self.max_speed[0],
                              max_turn_rate_rad_s=self.max_speed[1], camera_mount=self.camera_mount)
        self._pan, self._tilt = 0.0, self.camera_mount.tilt_rad
        self._pose = np.zeros(3)
        self._last_ticks = hw.ticks.copy()

    def _integrate(self) -> None:
        """Dead reckoning from the encoders (the midpoint rule of a differential drive)."""
        d = (self.hw.ticks - self._last_ticks) / self.hw.TICKS_PER_M
        self._last_ticks = self.hw.ticks.copy()
        ds, dth = d.mean(), (d[1] - d[0]) / self.hw.WHEEL_BASE_M
        x, y, th = self._pose
        self._pose = np.array([x + ds * math.cos(th + dth / 2), y + ds * math.sin(th + dth / 2),
                               math.remainder(th + dth, 2 * math.pi)])

    def capture(self) -> Frame:
        return Frame(self.hw.grab_image(), self.time(), self.odometry(), self._pan, self._tilt)

    def sonar(self) -> SonarReading:
        return SonarReading(self.hw.sonar_m(), max_range_m=4.0)

    def bumper(self) -> bool:
        return False

    def odometry(self) -> np.ndarray:
        self._integrate()
        return self._pose.copy()

    def reset_odometry(self) -> None:
        self._integrate()
        self._pose = np.zeros(3)

    def drive(self, v: float, omega: float, duration: float, *, stop_on_bump: bool = True,
              stop: bool = True) -> DriveReport:
        v = float(np.clip(v, -self.max_speed[0], self.max_speed[0]))
        omega = float(np.clip(omega, -self.max_speed[1], self.max_speed[1]))
        half = omega * self.hw.WHEEL_BASE_M / 2
        # (this hardware's wheels stop the moment a command ends, so ``stop`` changes nothing here)
        steps = max(1, round(duration / 0.02))  # read the encoders at 50 Hz while driving
        for _ in range(steps):
            self.hw.set_wheel_speeds(v - half, v + half, duration / steps)
            self._integrate()
        return DriveReport(duration, v, omega, bumped=False)

    def set_pan_tilt(self, pan: float, tilt: float, wait: bool = True) -> None:
        lo, hi = self.camera_mount.pan_limits_rad
        self._pan, self._tilt = float(np.clip(pan, lo, hi)), float(tilt)

    def time(self) -> float:
        return self.hw.clock_s


if __name__ == "__main__":
    robot = MyRobot(FakeHardware())
    assert isinstance(robot, Robot), "the adapter misses a member of visnav.robot.Robot"
    t0 = time.perf_counter()
    for _ in range(4):  # a 1 m square: forward, then a quarter turn
        robot.drive(0.25, 0.0, 4.0)
        robot.drive(0.0, math.pi / 8, 4.0)
    x, y, th = robot.odometry()
    print(f"odometry after a 1 m square: x {x:+.4f} m, y {y:+.4f} m, theta {math.degrees(th):+.2f} deg; "
          f"frame {robot.capture().image.shape}, sonar {robot.sonar().range_m} m")
