"""Obstacle avoidance on the sonar ring: the corridor check, the free
heading, and the short-term echo memory that bridges the ring's blind spots."""

import math

import numpy as np
import pytest

from visnav.control.avoid import EchoMemory, EchoMemoryConfig, drive_checked, free_heading
from visnav.errors import InvalidInputError
from visnav.robot import DriveReport, SonarReading, corridor_clearance

R = 0.17  # body radius (m)


def ring(ranges, bearings_deg):
    """A reading of sonars on the rim at ``bearings_deg`` with ``ranges`` (m or None)."""
    b = tuple(math.radians(d) for d in bearings_deg)
    return SonarReading(ranges[0], 4.0, tuple(ranges), b, tuple((R * math.cos(x), R * math.sin(x)) for x in b))


def test_the_corridor_counts_only_points_in_the_swept_band_and_measures_from_the_body_edge():
    pts = np.array([[1.0, 0.0], [0.5, 0.3], [-0.5, 0.0]])  # ahead; beside the band; behind
    assert corridor_clearance(pts, R) == pytest.approx(1.0 - R)
    assert corridor_clearance(pts, R, margin_m=0.2) == pytest.approx(0.5)  # |y| = 0.3 < 0.37: edge at x = 0.5
    assert corridor_clearance(pts, R, heading_rad=math.pi) == pytest.approx(0.5 - R)
    assert corridor_clearance(np.zeros((0, 2)), R) == math.inf


def test_an_echo_seen_on_the_way_in_still_counts_when_the_reading_no_longer_has_it():
    mem = EchoMemory(EchoMemoryConfig(keep_s=2.0, keep_travel_m=0.6, radius_m=1.0, near_m=0.5))
    seen = ring([0.4, None], [0.0, 90.0])  # something 0.4 m ahead of the rim, at (0.57, 0) in the base frame
    blind = ring([None, None], [0.0, 90.0])  # then it drops out of the cone
    e0 = mem.observe(seen, np.array([0.0, 0.0, 0.0]), 0.0)
    assert e0.corridor_clearance(R) == pytest.approx(0.4)
    # 0.2 m on and turned 90 degrees left: the point is now 0.37 m to the right
    e1 = mem.observe(blind, np.array([0.2, 0.0, math.pi / 2]), 1.0)
    assert np.allclose(e1.points_base, [[0.0, -0.37]], atol=1e-9)
    assert e1.corridor_clearance(R, heading_rad=-math.pi / 2) == pytest.approx(0.37 - R)
    assert blind.corridor_clearance(R, heading_rad=-math.pi / 2) == math.inf  # the reading alone has forgotten it


@pytest.mark.parametrize("odom, t, why", [((0.0, 0.0, 0.0), 2.5, "too old"),
                                          ((0.7, 0.0, 0.0), 1.0, "driven too far"),
                                          ((-0.9, 0.0, 0.0), 0.1, "too far away")])
def test_echoes_are_forgotten_when_old_far_driven_or_far_away(odom, t, why):
    mem = EchoMemory(EchoMemoryConfig(keep_s=2.0, keep_travel_m=0.6, radius_m=1.0))
    mem.observe(ring([0.2, None], [0.0, 90.0]), np.zeros(3), 0.0)
    e = mem.observe(ring([None, None], [0.0, 90.0]), np.array(odom), t)
    assert len(e.points_base) == 0, why
    assert len(mem) == 0


def test_no_memory_and_a_single_forward_sonar_fall_back_to_the_reading():
    off = EchoMemory(EchoMemoryConfig(keep_s=0.0))
    off.observe(ring([0.2, None], [0.0, 90.0]), np.zeros(3), 0.0)
    assert off.observe(ring([None, None], [0.0, 90.0]), np.zeros(3), 0.1).corridor_clearance(R) == math.inf
    single = SonarReading(0.8, 4.0)
    assert EchoMemory().observe(single, np.zeros(3), 0.0).corridor_clearance(R) == pytest.approx(0.8)
    with pytest.raises(InvalidInputError):
        EchoMemory(EchoMemoryConfig(keep_s=-1.0))


def test_only_echoes_near_the_rim_are_remembered():
    mem = EchoMemory(EchoMemoryConfig(near_m=0.15))
    mem.observe(ring([0.4, 0.1], [0.0, 90.0]), np.zeros(3), 0.0)  # far ahead: the sonar keeps seeing it
    e = mem.observe(ring([None, None], [0.0, 90.0]), np.zeros(3), 0.2)
    assert np.allclose(e.points_base, [[0.0, R + 0.1]]) and len(mem) == 1


def test_the_free_heading_avoids_a_remembered_obstacle():
    mem = EchoMemory(EchoMemoryConfig(near_m=0.5))
    mem.observe(ring([0.3, None], [0.0, 90.0]), np.zeros(3), 0.0)  # wall ahead
    e = mem.observe(ring([None, None], [0.0, 90.0]), np.zeros(3), 0.2)
    heads = [math.radians(d) for d in (0, 45, -45)]
    assert free_heading(e.reading, 0.0, 0.5, heads, body_radius_m=R) == 0.0
    assert free_heading(e, 0.0, 0.5, heads, body_radius_m=R) == pytest.approx(math.radians(45))


class LowObstacleRobot:
    """Drives straight along x toward a low obstacle at x = 0.6 m that its
    sonar hears only from 0.12 m of the rim on out (nearer, it passes under
    the fans), and there only every other reading (its edge flickers)."""

    def __init__(self):
        self.x, self.t, self.n = 0.0, 0.0, 0
        self.max_speed = (0.3, 1.0)

    def sonar(self):
        self.n += 1
        r = 0.6 - self.x - R
        r = r if r > 0.12 and self.n % 2 == 0 else None
        return ring([r, None], [0.0, 90.0])

    def odometry(self):
        return np.array([self.x, 0.0, 0.0])

    def time(self):
        return self.t

    def drive(self, v, omega, duration, stop_on_bump=True):
        self.x += v * duration
        self.t += duration
        return DriveReport(duration, v, omega, False)


def test_a_low_flickering_obstacle_stops_a_drive_only_with_the_memory():
    bare = LowObstacleRobot()
    drive_checked(bare, 0.2, 0.5, stop_m=0.1, body_radius_m=R, period_s=0.1)
    assert bare.x == pytest.approx(0.5)  # it never heard it nearer than the stop distance: into it
    robot, mem = LowObstacleRobot(), EchoMemory()
    done = drive_checked(robot, 0.2, 0.5, stop_m=0.1, body_radius_m=R, period_s=0.1,
                         sense=lambda: mem.observe(robot.sonar(), robot.odometry(), robot.time()))
    assert done < 0.5
    assert 0.1 - 0.02 - 1e-9 <= 0.6 - robot.x - R < 0.1  # stopped at the stop distance (one period late at most)
