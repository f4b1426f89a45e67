"""Sonar against an independent ray cast; odometry error within the stated noise; bumper."""

import math
from dataclasses import replace

import numpy as np
import pytest

from visnav.geometry.pose import relative
from visnav.sim import OdometryNoise, Oracle, RobotConfig, SimRobot, SimWorld, SonarConfig
from visnav.sim.layouts import BLOCKING_HEIGHT, Box, Item, make_world


def _ray_box_2d(ox, oy, dx, dy, b):
    """Distance from (ox, oy) along unit (dx, dy) to a rotated rectangle (slab method), or inf."""
    c, s = math.cos(b.yaw), math.sin(b.yaw)
    rx, ry = ox - b.center[0], oy - b.center[1]
    lo = np.array([c * rx + s * ry, -s * rx + c * ry])
    ld = np.array([c * dx + s * dy, -s * dx + c * dy])
    tmin, tmax = -math.inf, math.inf
    for k in range(2):
        h = b.half[k]
        if abs(ld[k]) < 1e-12:
            if abs(lo[k]) > h:
                return math.inf
            continue
        t1, t2 = (-h - lo[k]) / ld[k], (h - lo[k]) / ld[k]
        tmin, tmax = max(tmin, min(t1, t2)), min(tmax, max(t1, t2))
    if tmax < max(tmin, 0.0):
        return math.inf
    return tmin if tmin >= 0 else math.inf


def _analytic_sonar(spec, pose, cfg: RobotConfig, bearing_deg: float = 0.0):
    x, y, th = pose
    th = th + math.radians(bearing_deg)
    z = cfg.sonar.height_m
    boxes = [b for b in spec.all_boxes() if b.label != "ceiling" and b.zmin <= z <= b.center[2] + b.half[2]]
    n, half = cfg.sonar.rays, math.radians(cfg.sonar.cone_half_angle_deg)
    best = math.inf
    for k in range(n):
        a = -half + 2 * half * k / (n - 1)
        ox = x + (cfg.base_radius_m + 0.002) * math.cos(th + a)
        oy = y + (cfg.base_radius_m + 0.002) * math.sin(th + a)
        dx, dy = math.cos(th + a), math.sin(th + a)
        best = min(best, min(_ray_box_2d(ox, oy, dx, dy, b) for b in boxes))
    return best


@pytest.mark.parametrize("layout", ["lab-cluttered", "corridor"])
def test_sonar_matches_ray_cast_ground_truth(gl_backend, layout):
    cfg = RobotConfig(sonar=SonarConfig(noise_sigma_m=0.0, max_range_m=6.0, elevations_deg=(0.0,)))  # planar fans
    world = SimWorld(layout, 2, robot_config=cfg, rendering=False)
    oracle = Oracle(world)
    acc = oracle.accessible_grid(0.3)
    X, Y = world.spec.cell_centers()
    rng = np.random.default_rng(5)
    checked = 0
    for k in rng.choice(np.flatnonzero(acc), 12, replace=False):
        world.reset((float(X.flat[k]), float(Y.flat[k]), float(rng.uniform(-math.pi, math.pi))))
        bot = SimRobot(world, 0)
        reading = bot.sonar()
        assert reading.ranges_m[0] == reading.range_m and len(reading.ranges_m) == len(cfg.sonar.bearings_deg)
        for j, bearing in enumerate(cfg.sonar.bearings_deg):  # every sonar of the front array
            truth = _analytic_sonar(world.spec, oracle.robot_pose(), cfg, bearing)
            if truth > cfg.sonar.max_range_m:
                assert reading.ranges_m[j] is None
            else:
                assert reading.ranges_m[j] is not None
                assert abs(reading.ranges_m[j] - truth) < 0.02, (bearing, reading.ranges_m[j], truth)
                checked += 1
    assert checked >= 40
    world.close()


def test_side_sonar_sees_what_the_forward_sonar_misses(gl_backend):
    """A box 50 degrees to the left, just off the chassis: only the sonar
    at 50 degrees has the echo, and its echo point is where the box is."""
    cfg = RobotConfig(sonar=SonarConfig(noise_sigma_m=0.0))
    spec = make_world("lab-open", 0)
    x, y, th = spec.start_pose
    a = th + math.radians(50.0)
    c = (x + 0.35 * math.cos(a), y + 0.35 * math.sin(a), 0.3)
    box = Box("item/test-box", c, (0.05, 0.05, 0.3), 0.0, "rgba:1,0,0,1", "object")
    spec = replace(spec, items=spec.items + (Item("test-box", "box", (c[0], c[1], 0.0), (box,), False),), _cache={})
    world = SimWorld(spec=spec, robot_config=cfg, rendering=False)
    reading = SimRobot(world, 0).sonar()
    j = cfg.sonar.bearings_deg.index(50.0)
    assert reading.range_m is None or reading.range_m > 1.0
    assert reading.ranges_m[j] is not None and reading.ranges_m[j] < 0.2
    pts = reading.echoes_base()
    near = pts[np.argmin(np.hypot(*pts.T))]
    assert np.hypot(*(near - 0.35 * np.array([math.cos(math.radians(50)), math.sin(math.radians(50))]))) < 0.08
    world.close()


@pytest.mark.parametrize("elevations", [(0.0,), (0.0, -20.0)])
def test_the_cone_sees_a_low_slab_below_its_axis(gl_backend, elevations):
    """A 6 cm slab (a chair's base) 0.3 m ahead lies below the sonars'
    axis (0.15 m): the planar fan misses it; the cone's downward rays see it
    (and the bare floor gives no echo)."""
    cfg = RobotConfig(sonar=SonarConfig(noise_sigma_m=0.0, elevations_deg=elevations))
    spec = make_world("lab-open", 0)
    x, y, th = spec.start_pose
    world = SimWorld(spec=spec, robot_config=cfg, rendering=False)
    clear = SimRobot(world, 0).sonar()
    world.close()
    d = 0.3 + cfg.base_radius_m + 0.28
    c = (x + d * math.cos(th), y + d * math.sin(th), 0.03)
    slab = Box("item/slab", c, (0.28, 0.28, 0.03), th, "rgba:0.2,0.2,0.2,1", "object")
    spec = replace(spec, items=spec.items + (Item("slab", "box", (c[0], c[1], th), (slab,), False),), _cache={})
    world = SimWorld(spec=spec, robot_config=cfg, rendering=False)
    reading = SimRobot(world, 0).sonar()
    world.close()
    assert clear.range_m is None or clear.range_m > 0.45  # the start keeps > 0.4 m to obstacles: no floor echo
    if len(elevations) == 1:
        assert reading.range_m == clear.range_m
    else:
        assert reading.range_m is not None and reading.range_m < 0.45


def test_sonar_reports_no_echo_not_zero(gl_backend):
    cfg = RobotConfig(sonar=SonarConfig(max_range_m=0.3))
    world = SimWorld("lab-open", 0, robot_config=cfg, rendering=False)
    reading = SimRobot(world, 0).sonar()  # the start keeps > 0.4 m to obstacles
    assert reading.range_m is None and not reading.has_echo and reading.max_range_m == 0.3
    world.close()


def _drive_square_route(bot):
    for _ in range(4):
        bot.drive(0.25, 0.0, 2.0)
        bot.drive(0.0, 0.8, 1.2)


@pytest.mark.parametrize("seed", range(4))
def test_odometry_error_grows_within_the_stated_noise(gl_backend, seed):
    """Drive the same loop with the default noise: after every leg the
    position error stays under 3 % of the distance driven (plus 2 cm) and the
    heading error under 6 % of the angle turned (plus 1 degree), as stated in
    OdometryNoise; perfect encoders stay within the physical slip alone."""
    errs = {}
    for name, noise in (("default", OdometryNoise()), ("perfect", OdometryNoise.none())):
        world = SimWorld("lab-open", 0, robot_config=RobotConfig(odometry=noise), rendering=False)
        oracle = Oracle(world)
        bot = SimRobot(world, seed)
        p0 = oracle.robot_pose()
        dist = turned = 0.0
        last = p0
        out = []
        for leg in range(3):
            rep = bot.drive(0.25, 0.0, 2.0)
            assert not rep.bumped
            bot.drive(0.0, 0.8, 1.2)
            now = oracle.robot_pose()
            dist += float(np.linalg.norm(now[:2] - last[:2]))
            turned += abs(relative(last, now)[2])
            last = now
            truth = relative(p0, now)
            od = bot.odometry()
            pos_err = float(np.linalg.norm(truth[:2] - od[:2]))
            ang_err = abs((truth[2] - od[2] + math.pi) % (2 * math.pi) - math.pi)
            assert pos_err <= 0.03 * dist + 0.02, (name, leg, pos_err, dist)
            assert ang_err <= 0.06 * turned + math.radians(1), (name, leg, math.degrees(ang_err), turned)
            out.append(pos_err)
        errs[name] = out
        world.close()
    # the error grows as the robot drives (dead reckoning never gets better on its own)
    assert errs["default"][-1] > 0.3 * max(errs["default"])


def test_odometry_starts_at_frame_f_origin(gl_backend):
    world = SimWorld("lab-open", 0, rendering=False)
    bot = SimRobot(world, 0)
    assert np.allclose(bot.odometry(), 0.0)
    bot.drive(0.2, 0.0, 1.0)
    assert bot.odometry()[0] > 0.1
    bot.reset_odometry()
    assert np.allclose(bot.odometry(), 0.0)
    world.close()


def test_bumper_and_stop_on_bump(gl_backend):
    world = SimWorld("corridor", 0, rendering=False)
    oracle = Oracle(world)
    bot = SimRobot(world, 0)
    # turn to face the nearest wall-side obstacle by sonar, then drive into it
    best = None
    for k in range(16):
        r = bot.sonar().range_m
        if r is not None and (best is None or r < best[0]):
            best = (r, k)
        bot.drive(0.0, 0.8, math.tau / 16 / 0.8)
    assert best is not None
    for _ in range(best[1]):
        bot.drive(0.0, 0.8, math.tau / 16 / 0.8)
    rep = bot.drive(0.2, 0.0, best[0] / 0.2 + 4.0)
    assert rep.bumped and rep.stopped_by_bumper
    assert rep.duration_s < best[0] / 0.2 + 4.0
    assert bot.bumper() or bot.sonar().range_m < 0.1
    _ = oracle
    world.close()


def test_blocking_height_is_above_the_robot():
    assert BLOCKING_HEIGHT > RobotConfig().height_m


def test_commands_that_keep_the_wheels_turning_drive_with_less_slip_than_braking_after_each(gl_backend):
    """The same arc as 60 commands of 0.2 s, braking after each (the default)
    and keeping the wheels turning (``stop=False``): without the brakes the
    odometry's heading stays within 2 deg of the truth, and braking after every
    command makes it several times worse (the wheels slip at every stop and
    start); the robot moves on after a ``stop=False`` call and stands after a
    default one."""
    errs = {}
    for stop in (True, False):
        world = SimWorld("office", 16, rendering=False)
        world.place_robot((23.0, 3.5, 0.0), 0.0)
        oracle, bot = Oracle(world), SimRobot(world, 1)
        p0 = oracle.robot_pose()
        for _ in range(60):
            bot.drive(0.2, 0.4, 0.2, stop=stop)
        before = oracle.robot_pose()
        bot.world.step(50)
        rolled = float(np.hypot(*(oracle.robot_pose()[:2] - before[:2])))
        assert (rolled > 0.01) == (not stop)
        bot.drive(0.0, 0.0, 0.0)
        p1, q = oracle.robot_pose(), bot.odometry()
        errs[stop] = abs(math.degrees(math.remainder((p1[2] - p0[2]) - q[2], 2 * math.pi)))
        world.close()
    assert errs[False] < 2.0 and errs[True] > 3 * errs[False], errs
