"""The fault injector: each fault shows only in its window, as it would on a real robot."""

import math

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.geometry.pose import relative
from visnav.robot import DriveReport, Frame, SonarReading
from visnav.robot.faults import FAULT_KINDS, Fault, FaultConfig, FaultyRobot, drop_tiles, motion_blur


class ClockRobot:
    """A robot on a rail: it drives straight along x at the commanded speed,
    its odometry exact, its images a fixed texture shifted by the distance
    driven, its three sonars always 1 m."""

    def __init__(self):
        self.t, self.x = 0.0, 0.0
        self.texture = np.random.default_rng(0).integers(0, 256, (120, 200, 3), dtype=np.uint8)

    def time(self):
        return self.t

    def odometry(self):
        return np.array([self.x, 0.0, 0.0])

    def reset_odometry(self):
        self.x = 0.0

    def capture(self):
        shift = int(round(self.x * 100)) % 40
        return Frame(self.texture[:, shift:shift + 160].copy(), self.t, self.odometry(), 0.0, 0.26)

    def sonar(self):
        return SonarReading(1.0, 3.0, (1.0, 1.0, 1.0), (0.0, 0.5, -0.5), ((0.17, 0), (0.15, 0.08), (0.15, -0.08)))

    def drive(self, v, omega, duration, *, stop_on_bump=True):
        self.t += duration
        self.x += v * duration
        return DriveReport(duration, v, omega, False)


def _at(robot, t):
    """Drive at 0.1 m/s until the robot's clock reads ``t``."""
    robot.drive(0.1, 0.0, t - robot.time())


def test_image_faults_show_only_inside_their_window():
    for kind in ("blackout", "frozen", "blur", "features"):
        r, clean = FaultyRobot(ClockRobot(), Fault(kind, start_s=2.0, duration_s=1.0, seed=3)), ClockRobot()
        frames = {}
        for t in (1.5, 2.5, 3.5):
            _at(r, t)
            _at(clean, t)
            frames[t] = (r.capture(), clean.capture().image)
        (before, ok_before), (during, ok_during), (after, ok_after) = frames.values()
        assert np.array_equal(before.image, ok_before) and np.array_equal(after.image, ok_after)
        assert not np.array_equal(during.image, ok_during)
        assert during.timestamp_s == pytest.approx(2.5) and during.odom_pose[0] == pytest.approx(0.25)
        if kind == "blackout":
            assert during.image.max() == 0
        if kind == "frozen":  # the last good image, stamped now
            assert np.array_equal(during.image, before.image)


def test_blur_and_dropped_tiles_take_away_features():
    import cv2

    img = cv2.GaussianBlur(np.random.default_rng(1).integers(0, 256, (240, 320), dtype=np.uint8), (0, 0), 1.5)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)  # a speckled texture: corners everywhere
    fast = cv2.FastFeatureDetector_create(20)
    n = len(fast.detect(img))
    n_blur = len(fast.detect(motion_blur(img, 21, 0.3)))
    n_drop = len(fast.detect(drop_tiles(img, 0.5, 8, np.random.default_rng(2))))
    assert n > 1000
    assert n_blur < 0.05 * n
    assert 0.35 * n < n_drop < 0.65 * n  # about half the tiles keep their corners


def test_a_slip_leaves_a_lasting_odometry_error_and_later_motion_adds_up():
    cfg = FaultConfig(slip_m=0.15, slip_deg=8.0, burst_s=0.5)
    r = FaultyRobot(ClockRobot(), Fault("slip", start_s=1.0, duration_s=0.5), cfg)
    _at(r, 0.9)
    assert r.odometry() == pytest.approx([0.09, 0.0, 0.0])
    _at(r, 2.0)
    p2 = r.odometry()
    _at(r, 4.0)
    p4 = r.odometry()
    # the error: 0.15 m ahead and 8 degrees, the same from then on
    truth2, truth4 = np.array([0.2, 0, 0]), np.array([0.4, 0, 0])
    err2 = relative(truth2, p2)
    assert abs(math.degrees(p2[2])) == pytest.approx(8.0)
    assert relative(p2, p4) == pytest.approx(relative(truth2, truth4), abs=1e-9)  # increments exact again
    assert np.hypot(*err2[:2]) > 0.1


def test_a_failed_encoder_stops_the_odometry_and_its_motion_is_lost():
    r = FaultyRobot(ClockRobot(), Fault("encoder", start_s=1.0, duration_s=2.0))
    _at(r, 1.0)
    r.odometry()
    _at(r, 2.0)
    assert r.odometry()[0] == pytest.approx(0.1)  # stuck
    _at(r, 3.0)
    _at(r, 5.0)
    assert r.odometry()[0] == pytest.approx(0.3)  # 0.5 m driven, the 0.2 m during the failure lost


def test_sonar_faults():
    dead = FaultyRobot(ClockRobot(), Fault("sonar-dead", start_s=1.0, duration_s=math.inf, sonar=1))
    assert dead.sonar().ranges_m == (1.0, 1.0, 1.0)
    _at(dead, 1.5)
    assert dead.sonar().ranges_m == (1.0, None, 1.0)
    _at(dead, 100.0)
    assert dead.sonar().ranges_m[1] is None
    ph = FaultyRobot(ClockRobot(), Fault("sonar-phantom", start_s=0.0, duration_s=5.0, seed=1),
                     FaultConfig(phantom_rate=0.5))
    short = [min(r for r in ph.sonar().ranges_m) < 0.6 for _ in range(200)]
    assert 60 < sum(short) < 140
    _at(ph, 6.0)
    assert all(ph.sonar().ranges_m == (1.0, 1.0, 1.0) for _ in range(20))


def test_a_kidnap_carries_the_robot_once_and_the_odometry_does_not_notice():
    carried = []
    r = FaultyRobot(ClockRobot(), Fault("kidnap", start_s=1.0, duration_s=0.0), teleport=lambda: carried.append(1))
    _at(r, 0.5)
    r.capture()
    assert carried == []
    _at(r, 1.2)
    r.capture()
    _at(r, 3.0)
    assert carried == [1] and r.odometry()[0] == pytest.approx(0.3)


def test_bad_fault_settings_are_refused():
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidInputError, match="unknown fault"):
        Fault.draw("lightning", FaultConfig(), rng)
    with pytest.raises(InvalidInputError, match="start_s"):
        FaultConfig(start_s=(5.0, 1.0)).validate()
    with pytest.raises(InvalidInputError, match="drop_fraction"):
        FaultConfig(drop_fraction=1.5).validate()
    with pytest.raises(InvalidInputError, match="teleport"):
        FaultyRobot(ClockRobot(), Fault("kidnap", 1.0, 0.0))
    for kind in FAULT_KINDS:  # every kind draws a schedule inside the configured ranges
        f = Fault.draw(kind, FaultConfig(), rng, n_sonars=5)
        assert 3.0 <= f.start_s <= 12.0 and 0 <= f.sonar < 5
