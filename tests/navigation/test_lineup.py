"""The end game's line-up (NavigationConfig.lineup_*), closed round a kinematic unicycle (no simulator).

A goal in a pocket: furniture stands either side of the goal's line of heading, 0.3 m from it, from
0.3 m behind the goal to 0.2 m beyond it; the robot comes at the goal from the side. A stand-in sonar sees the furniture's
points inside the corridor the body sweeps straight ahead (as SonarReading.corridor_clearance does); a stand-in
sonar ring (seven cones on the rim, each echo placed on its cone's axis, as a sonar reports it) checks the margin of
the line-up's straight leg in a narrower pocket."""

import math

import numpy as np
import pytest

from visnav.control.unicycle import UnicycleServo
from visnav.errors import InvalidInputError
from visnav.geometry.pose import relative
from visnav.navigation.navigator import NavigationConfig, Navigator
from visnav.robot import SonarReading, corridor_clearance

GOAL = np.array([0.0, 0.0, 0.0])  # facing +x; the pocket opens toward -x
WALLS = np.array([(x, y) for x in np.arange(-0.3, 0.21, 0.02) for y in (-0.3, 0.3)])


class _Robot:
    max_speed = (0.3, 1.0)


class _Nav(Navigator):
    """The feedback's command and line-up decisions, without a camera, a memory or a localizer."""

    def __init__(self, **cfg):
        self.cfg = NavigationConfig(**cfg)
        self.robot, self.say, self.body_radius_m = _Robot(), None, 0.17
        self._turning = self._backing = self.settled = False
        self._lining_up, self._lineups = None, 0
        self._park_attempts = 0


def _in_base(pose: np.ndarray, walls: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (walls - pose[:2]) @ np.array([[c, -s], [s, c]])


def _clearance(pose: np.ndarray, body: float, margin: float) -> float:
    return corridor_clearance(_in_base(pose, WALLS), body, margin)


RING_DEG = (0.0, 25.0, -25.0, 50.0, -50.0, 75.0, -75.0)  # the simulated robot's front sonars


def _ring(pose: np.ndarray, walls: np.ndarray, rim: float = 0.172, half_deg: float = 12.5) -> SonarReading:
    """Each sonar's range: the nearest wall point inside its cone (from its place on the rim)."""
    pts = _in_base(pose, walls)
    ranges, origins = [], []
    for b in np.radians(RING_DEG):
        o = rim * np.array([math.cos(b), math.sin(b)])
        d = pts - o
        off = np.abs(np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - b))))
        r = np.hypot(d[:, 0], d[:, 1])[off <= math.radians(half_deg)]
        ranges.append(float(r.min()) if len(r) else None)
        origins.append(tuple(o))
    return SonarReading(ranges[0], 4.0, tuple(ranges), tuple(np.radians(RING_DEG)), tuple(origins))


def _run(start, walls=None, **cfg) -> tuple[np.ndarray, bool, int]:
    """Drive the end game from ``start`` (x, y, theta) with perfect pose; returns the final pose, whether the
    robot stopped at rest (settled and aligned, or the servo done) and how many line-ups it started. With
    ``walls`` the stand-in sonar ring checks the way, in the navigator's margin for the approach."""
    nav = _Nav(**cfg)
    cfg = nav.cfg
    steer = UnicycleServo(cfg.gains, *nav.robot.max_speed, aligned_rad=math.radians(cfg.aligned_deg))
    pose, dt, body = np.array(start, float), cfg.period_s, 0.17
    for _ in range(3000):
        g = relative(pose, GOAL)
        v, w = nav._feedback_command(g, steer)
        if steer.done or (nav.settled and abs(math.degrees(g[2])) < cfg.aligned_deg):
            return pose, True, nav._lineups
        if walls is None:
            free = _clearance(pose, body, cfg.corridor_margin_m)
        else:
            free = nav.clearance_ahead(_ring(pose, walls), margin_m=nav._approach_margin())
        if v > 0 and free <= min(cfg.sonar_stop_m, nav._still_to_go(g) + 0.1):
            if not nav._line_up():
                return pose, False, nav._lineups  # the usual detours would take over here
            continue
        pose = pose + dt * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
    return pose, False, nav._lineups


def test_a_robot_that_comes_at_a_goal_in_a_pocket_from_the_side_lines_up_and_comes_in_straight():
    pose, at_rest, lineups = _run((-0.8, 0.6, -0.64))
    assert lineups >= 1
    assert at_rest
    assert np.hypot(*(pose[:2] - GOAL[:2])) < 0.05  # at the goal's depth, on its line
    assert abs(math.degrees(pose[2])) < 1.0


def test_without_the_line_up_the_same_approach_meets_the_furniture():
    pose, at_rest, lineups = _run((-0.8, 0.6, -0.64), lineup_attempts=0)
    assert lineups == 0
    assert not at_rest
    assert np.hypot(*(pose[:2] - GOAL[:2])) > 0.2


def test_an_approach_along_the_line_needs_no_line_up():
    pose, at_rest, lineups = _run((-0.8, 0.0, 0.0))
    assert lineups == 0 and at_rest
    assert np.hypot(*(pose[:2] - GOAL[:2])) < 0.02


NARROW = np.array([(x, y) for x in np.arange(-0.4, 0.21, 0.01) for y in (-0.23, 0.23)])  # 6 cm beside the body


def test_on_the_straight_leg_a_narrower_margin_lets_the_robot_in_between_furniture_close_beside_its_line():
    # the side sonars place the furniture's echoes on their axes, within 5 cm of the body's path: the approach
    # stops short, lines up, and comes in on the line
    pose, at_rest, lineups = _run((-1.0, 0.0, 0.0), walls=NARROW)
    assert lineups >= 1 and at_rest
    assert np.hypot(*(pose[:2] - GOAL[:2])) < 0.05
    assert abs(math.degrees(pose[2])) < 1.0
    pose, at_rest, lineups = _run((-1.0, 0.0, 0.0), walls=NARROW, lineup_margin_m=0.05)
    assert not at_rest and lineups == 3 and np.hypot(*(pose[:2] - GOAL[:2])) > 0.3


def test_line_ups_are_limited_and_a_blocked_way_to_the_line_drops_the_line_up():
    nav = _Nav(lineup_attempts=2)
    assert nav._line_up() and nav._lining_up == "point"
    assert not nav._line_up() and nav._lining_up is None  # blocked on the way to the line: the usual detour
    assert nav._line_up()
    nav._lining_up = "straight"
    assert not nav._line_up()  # no attempts left


@pytest.mark.parametrize("field", [dict(lineup_m=0.0), dict(lineup_attempts=-1), dict(lineup_face_deg=0.0),
                                   dict(lineup_reached_m=-0.1), dict(lineup_lookahead_m=-0.1),
                                   dict(lineup_margin_m=-0.01), dict(lineup_margin_m=0.1)])
def test_a_line_up_that_cannot_work_is_refused(field):
    with pytest.raises(InvalidInputError, match="lineup"):
        NavigationConfig(**field).validate()
