"""The explorer's safety rules on a stub robot (no simulator): where the
camera guard applies, which sonar echoes go into the map, a back-off that
stops where the rear sonars see an obstacle; and the waystations that store
views along a leg."""

import math

import numpy as np
import pytest

from visnav.exploration.explorer import ExplorerConfig, _Explorer
from visnav.exploration.grid import OBSTACLE
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.robot import CameraMount, DriveReport, Frame, RobotSpec, SonarReading


class StubRobot:
    """Drives by dead reckoning (a straight step, then the turn); the sonar ring is a fixed
    set of (range, bearing) pairs that a test can change."""

    def __init__(self):
        self.intrinsics = intrinsics_from_hfov(320, 240, math.radians(60))
        self.camera_mount = CameraMount(0.5, 0.1, math.radians(15), (-2.8, 2.8), (-0.5, 1.0))
        self.max_speed = (0.3, 1.0)
        self.spec = RobotSpec(0.17, 0.3, 1.0, self.camera_mount)
        self.pose = np.zeros(3)
        self.t = 0.0
        self.echoes = {}  # bearing (rad) -> range (m) from the base origin
        self.pan = 0.0
        self.commands = []  # (v, omega, keyword arguments beyond stop_on_bump) of every drive command

    def capture(self):
        return Frame(np.zeros((240, 320, 3), np.uint8), self.t, self.pose.copy(), self.pan, math.radians(15))

    def set_pan_tilt(self, pan, tilt, *, wait=True):
        self.pan = pan
        self.t += 0.9

    def time(self):
        return self.t

    def odometry(self):
        return self.pose.copy()

    def sonar(self):
        bearings = (0.0, math.pi)
        ranges = tuple(self.echoes.get(b) for b in bearings)
        return SonarReading(ranges[0], 4.0, ranges, bearings, ((0.0, 0.0), (0.0, 0.0)))

    def drive(self, v, omega, duration, *, stop_on_bump=True, **kw):
        self.commands.append((v, omega, kw))
        self.pose[0] += v * duration * math.cos(self.pose[2])
        self.pose[1] += v * duration * math.sin(self.pose[2])
        self.pose[2] += omega * duration
        self.t += duration
        for b in list(self.echoes):  # the echoes keep their place in the world while the robot moves
            self.echoes[b] -= v * duration * math.cos(b)
        return DriveReport(duration, v, omega, False)


def _explorer(robot):
    return _Explorer(robot, None, None, ExplorerConfig(), None)


def test_the_camera_guard_applies_only_where_the_path_crosses_its_strip():
    ex = _explorer(StubRobot())
    pose = np.zeros(3)
    assert ex._path_through_guard(pose, np.array([[0.5, 0.0], [1.5, 0.0]]))  # straight on through the strip
    assert not ex._path_through_guard(pose, np.array([[0.1, 0.3]]))  # a short leg to the side ends before it
    assert not ex._path_through_guard(pose, np.array([[0.0, 0.5], [0.0, 1.5]]))  # turns away first
    turned = np.array([0.0, 0.0, math.pi / 2])
    assert ex._path_through_guard(turned, np.array([[0.0, 0.5], [0.0, 1.5]]))  # ... unless facing that way


def test_only_the_echoes_in_the_chassis_way_go_into_the_map_and_the_back_off_stops_at_a_rear_obstacle():
    robot = StubRobot()
    ex = _explorer(robot)
    cfg = ex.cfg
    robot.echoes = {0.0: 0.45, math.pi: 0.32}  # a box 0.45 m ahead, a wall 0.32 m behind the base origin
    ex._obstacle_ahead(robot.sonar(), 0.45 - robot.spec.body_radius_m)
    r, c = ex.map.cell(np.array([[0.45, 0.0], [-0.32, 0.0]]))
    state = ex.map.state()
    assert state[r[0], c[0]] == OBSTACLE  # the echo that stopped it
    assert state[r[1], c[1]] != OBSTACLE  # the wall behind is not in its way ahead
    # it backed off until the rear corridor had less than reverse_stop_m free, not the whole backoff_m
    backed = -robot.pose[0]
    assert backed < cfg.backoff_m
    assert 0.32 - robot.spec.body_radius_m - backed < cfg.reverse_stop_m + 0.15 * 0.2 + 1e-9
    assert math.isclose(ex.res.path_length_m, backed)


def test_the_drive_stops_short_of_a_mapped_obstacle_beside_its_way():
    ex = _explorer(StubRobot())
    ex.map.mark_obstacle(np.array([[0.16, -0.12]]), 10.0)  # a chair's base, low, at the front right
    pose = np.zeros(3)
    assert ex._too_close(pose, 0.25, 0.0)  # 10 cm on, the chassis would be within reach of it
    assert not ex._too_close(pose, -0.15, 0.0)  # backing away is fine
    assert not ex._too_close(pose, 0.0, 1.0)  # and turning on the spot


class RecordingExperience:
    """The part of VisualExperience the explorer writes to, recorded."""

    def __init__(self):
        self.views, self.edges = [], []

    def add_view(self, image, odom_pose, **kw):
        self.views.append({"odom_pose": np.asarray(odom_pose, float), **kw})
        return len(self.views) - 1

    def add_edge(self, a, b, rel, **kw):
        self.edges.append((a, b, kw.get("kind")))

    def info(self, vid):
        return self.views[vid]

    def __len__(self):
        return len(self.views)


class NoFloorLocalizer:
    """A localizer whose floor never registers (the edges keep their odometry)."""

    def floor_relative_pose(self, vid, image):
        return None, 0


def test_a_leg_stores_front_and_rear_views_every_waystation_spacing():
    robot, exp = StubRobot(), RecordingExperience()
    cfg = ExplorerConfig()
    ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), cfg, None)
    ex._localizer = NoFloorLocalizer()
    ex.look_around(store=True)  # the start: a place with six views
    assert len(exp.views) == len(cfg.pans_deg)
    outcome = ex._drive_path(np.array([[0.0, 0.0], [1.9, 0.0]]))
    assert outcome == "reached"
    stations = exp.views[len(cfg.pans_deg):]
    xs = sorted({round(float(v["odom_pose"][0]), 2) for v in stations})
    # at 0.6 and 1.2 m; not at 1.8 m, within waystation_min_gap_m of the goal
    assert ex.res.waystations == len(xs) == 2
    assert all(abs(x - k * cfg.waystation_spacing_m) < 0.1 for x, k in zip(xs, (1, 2)))
    assert sorted(v["facing"] for v in stations) == ["front", "front", "rear", "rear"]
    # each waystation: one turn edge between its two views, and drive edges to the previous place's
    first = len(cfg.pans_deg)
    assert (first, first + 1, "turn") in exp.edges
    assert (0, first, "drive") in exp.edges  # front to front
    assert (cfg.pans_deg.index(180.0), first + 1, "drive") in exp.edges  # rear to rear
    assert (first, first + 2, "drive") in exp.edges and (first + 1, first + 3, "drive") in exp.edges
    assert sum(k == "turn" for a, b, k in exp.edges if a >= first) == 2


def test_wide_horizons_given_up_on_are_retried_once_before_the_loop_stops():
    robot, exp = StubRobot(), RecordingExperience()
    cfg = ExplorerConfig()
    ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), cfg, None)
    ex._localizer = NoFloorLocalizer()
    wide_xy, sliver_xy = np.array([2.0, 0.0]), np.array([0.0, 2.0])
    ex.failed_goals = [wide_xy, sliver_xy]  # two horizons that failed legs gave up on
    horizons = [{"xy": wide_xy, "cells": cfg.retry_min_frontier_cells, "goal": (0, 0)},
                {"xy": sliver_xy, "cells": cfg.retry_min_frontier_cells - 1, "goal": (0, 0)}]

    def targets(costs, start):  # the map's horizons, less those given up on
        return [h for h in horizons if all(np.linalg.norm(h["xy"] - g) > 0.1 for g in ex.failed_goals)], None

    class Chosen(Exception):
        pass

    def choose(ts):
        raise Chosen([t["cells"] for t in ts])

    ex._targets, ex._choose = targets, choose
    try:
        ex.run()
    except Chosen as picked:
        assert picked.args[0] == [cfg.retry_min_frontier_cells]  # only the wide one is offered again
    assert ex.res.horizon_retries == 1
    assert len(ex.failed_goals) == 1 and np.allclose(ex.failed_goals[0], sliver_xy)  # the sliver stays given up


def test_the_loop_stops_when_only_slivers_were_given_up_on():
    robot, exp = StubRobot(), RecordingExperience()
    ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), ExplorerConfig(), None)
    ex.failed_goals = [np.array([0.0, 2.0])]
    left = [{"xy": [0.0, 2.0], "cells": 9, "reason": "given up"}]

    def targets(costs, start):
        ex._left_out = list(left)
        return [], None

    ex._targets = targets
    res = ex.run()
    assert res.horizon_retries == 0 and res.reason.startswith("no ")
    assert res.horizons_left == left  # what was still there when the run stopped, and why


def test_a_robot_near_the_edge_of_a_map_that_may_not_grow_ends_the_run_and_floor_past_the_edge_is_left_out():
    from visnav.exploration.grid import ExplorationMap, MapConfig

    m = ExplorationMap(MapConfig(size_m=4.0))
    K = intrinsics_from_hfov(320, 240, math.radians(60)).K
    # a camera 1.5 m from the edge looking at it: its 3 m of floor run off the map, and nothing raises
    assert m.integrate_view([1.5, 0.0, 0.0], 0.0, np.ones((240, 320), bool), K, 0.5, math.radians(15)) > 0
    m.mark_obstacle([[2.5, 0.0], [1.0, 0.0]])
    assert m.occ_ev.sum() > 0 and m.contains([[1.9, 0.0], [2.1, 0.0]]).tolist() == [True, False]
    robot, exp = StubRobot(), RecordingExperience()
    robot.pose[:] = (6.0, 0.0, 0.0)  # 4 m from the edge of a 20 m map, the margin 4.5 m
    cfg = ExplorerConfig(map=MapConfig(size_m=20.0), map_edge_m=4.5, map_grow_m=0.0)
    ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), cfg, None)
    ex._localizer = NoFloorLocalizer()
    res = ex.run()
    assert "edge of its 20 m map" in res.reason and res.legs == 0


def test_the_map_grows_where_the_robot_comes_near_its_edge_and_keeps_what_it_holds():
    from visnav.exploration.grid import ExplorationMap, MapConfig

    m = ExplorationMap(MapConfig(size_m=4.0))
    K = intrinsics_from_hfov(320, 240, math.radians(60)).K
    m.integrate_view([0.0, 0.0, 0.0], 0.0, np.ones((240, 320), bool), K, 0.5, math.radians(15))
    m.mark_obstacle([[1.5, -1.2]])
    before = m.state()
    rr, cc = np.nonzero(np.ones_like(before))
    every_xy = m.center(rr, cc)  # each cell's centre, frame F
    assert not m.grow([[0.5, 0.0]], 1.0, 2.0)  # 1.5 m from every edge: nothing to do
    assert m.grow([[1.2, -1.5]], 1.0, 2.0)  # near the +x and -y edges: 2 m more on those two sides
    assert m.extent_m.tolist() == [6.0, 6.0] and np.allclose(m.origin_xy, [-2.0, -4.0])
    after = m.state()
    assert (after == 1).sum() == (before == 1).sum() and (after == 2).sum() == (before == 2).sum()
    assert (after[m.cell(every_xy)] == before[rr, cc]).all() and (before == 2).any()
    assert m.grow([[0.0, 9.0]], 1.0, 2.0) and m.contains([[0.0, 9.0]], 1.0)[0]  # as many steps as it takes
    robot, exp = StubRobot(), RecordingExperience()
    robot.pose[:] = (6.0, 0.0, 0.0)  # 4 m from the edge of a 20 m map: it grows before the first leg
    cfg = ExplorerConfig(map=MapConfig(size_m=20.0), map_edge_m=3.5, max_sim_time_s=8.0)
    ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), cfg, None)
    ex._localizer = NoFloorLocalizer()
    res = ex.run()
    assert "edge" not in res.reason and res.map_extent_m == [30.0, 20.0]


class ShiftingCloser:
    """A loop closer whose corrected poses are the odometry moved by a
    correction the test sets (0.3 m along y and 5 degrees, say)."""

    def __init__(self, exp):
        self.exp, self.C = exp, np.zeros(3)

    def update(self):
        from visnav.geometry.pose import compose

        return {v: compose(self.C, self.exp.views[v]["odom_pose"]) for v in range(len(self.exp.views))}


def test_online_correction_moves_the_map_and_the_robot_with_the_corrected_poses():
    """With online correction, what was seen is put on the map through the
    correction of the stored view it belongs to: when the loop closer moves
    the views, the map is built again where the views now are, and the
    robot's pose on the map follows; a correction below rebuild_shift_m
    leaves the map as it is."""
    from visnav.geometry.pose import compose

    robot, exp = StubRobot(), RecordingExperience()
    exp.odometry_pose = lambda v: exp.views[v]["odom_pose"]
    exp.camera_height_m = 0.5
    ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), ExplorerConfig(), None)
    ex._localizer = NoFloorLocalizer()
    ex._closer = ShiftingCloser(exp)
    ex.look_around(store=True)  # place 0 at the origin: the map as seen, uncorrected
    ex._observe("obstacle", (np.array([[1.0, 0.0]]), 10.0))
    before = ex.map.state().copy()
    assert ex.map.state()[ex.map.cell([1.0, 0.0])][0] == OBSTACLE
    ex._closer.C = np.array([0.0, 0.01, 0.0])  # below rebuild_shift_m: the map stays
    ex.look_around(store=True)
    assert ex.res.map_corrections == 0 and (ex.map.state() == before).all()
    ex._closer.C = np.array([0.0, 0.3, math.radians(5)])
    ex.look_around(store=True)
    assert ex.res.map_corrections == 1 and ex.res.views_moved_on_map == 3
    moved = ex._points(ex._closer.C, [[1.0, 0.0]])[0]
    assert ex.map.state()[ex.map.cell(moved)][0] == OBSTACLE
    # the map is the one built from scratch with every view's share where it is now
    from visnav.exploration.grid import ExplorationMap

    fresh, ex.map = ex.map, ExplorationMap(ex.cfg.map)
    for v, seen in ex._seen.items():
        for kind, data in seen:
            ex._apply(ex._used[v], kind, data)
    assert np.array_equal(fresh.free_ev, ex.map.free_ev) and np.array_equal(fresh.occ_ev, ex.map.occ_ev)
    assert np.allclose(ex._pose(), compose(ex._closer.C, robot.odometry()))


def test_continuous_driving_keeps_the_wheels_turning_along_a_leg_and_brakes_at_its_end():
    for continuous in (False, True):
        robot, exp = StubRobot(), RecordingExperience()
        cfg = ExplorerConfig(continuous_drive=continuous, waystation_spacing_m=0.0)
        ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), cfg, None)
        ex._localizer = NoFloorLocalizer()
        assert ex._drive_path(np.array([[0.0, 0.0], [1.5, 0.0]])) == "reached"
        moving = [c for c in robot.commands if c[0] or c[1]]
        assert len(moving) > 10
        if not continuous:  # a robot whose drive() knows no ``stop`` still works: it is never passed
            assert all(kw == {} for _, _, kw in robot.commands)
        else:
            assert all(kw == {"stop": False} for _, _, kw in moving)
            assert robot.commands[-1] == (0.0, 0.0, {})  # the leg ends with the robot braked


def test_visible_unknown_floor_stops_at_mapped_walls():
    from visnav.exploration.grid import FREE, OBSTACLE, ExplorationMap, MapConfig

    m = ExplorationMap(MapConfig(size_m=10.0))
    r, c = m.cell([[0.0, 0.0]])
    # a corridor 1 m wide along x, seen free, between mapped walls; unknown floor beyond its ends and walls
    m.free_ev[r[0] - 10:r[0] + 10, c[0] - 60:c[0] + 60] = 1.0
    m.occ_ev[r[0] + 10, :] = m.occ_ev[r[0] - 11, :] = 5.0
    s = m.state()
    assert s[r[0], c[0]] == FREE and s[r[0] + 10, c[0]] == OBSTACLE
    inside = m.visible_unknown_m2([0.0, 0.0], 3.0)
    assert inside == 0.0  # the walls hide the unknown beyond them, the corridor runs 3 m each way
    near_end = m.visible_unknown_m2([2.0, 0.0], 3.0)  # 1 m from the corridor's end: unknown floor there
    assert 0.3 < near_end < 1.0 * 3.0
    m.occ_ev[:] = 0.0  # no walls: the unknown all around counts
    assert m.visible_unknown_m2([0.0, 0.0], 3.0) > 5 * near_end


def test_a_leg_cut_short_in_mapped_floor_goes_on_without_a_look_around():
    robot, exp = StubRobot(), RecordingExperience()
    cfg = ExplorerConfig(transit_unknown_m2=0.5, max_sim_time_s=60.0, max_leg_m=0.5, waystation_spacing_m=0.0)
    ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), cfg, None)
    ex._localizer = NoFloorLocalizer()
    ex.map.visible_unknown_m2 = lambda xy, rng: 0.0  # everything around is mapped
    res = ex.run()
    cut = sum(leg["outcome"] == "leg-length" for leg in res.legs_log)
    assert cut > 0 and res.looks_skipped == cut and res.places == 1  # only the start's look-around stored views


def test_horizons_that_show_next_to_nothing_are_left_out():
    """Two horizons on a mapped floor: a sliver of unknown walled in behind
    a cabinet, and the open end of the floor; with min_visible_unknown_m2
    only the open end is a target."""
    from visnav.exploration.grid import MapConfig

    def explorer(min_m2):
        cfg = ExplorerConfig(map=MapConfig(size_m=12.0), min_visible_unknown_m2=min_m2)
        ex = _Explorer(StubRobot(), RecordingExperience(), lambda img: np.ones(img.shape[:2], bool), cfg, None)
        m = ex.map
        r0, c0 = m.cell([[0.0, 0.0]])
        r0, c0 = int(r0[0]), int(c0[0])
        m.free_ev[r0 - 40:r0 + 40, c0 - 40:c0 + 40] = 1.0  # 4 m x 4 m seen free; unknown beyond x = 2 m
        m.occ_ev[r0 - 41, :] = m.occ_ev[r0 + 40, :] = m.occ_ev[:, c0 - 41] = 5.0  # three walls mapped
        # a cabinet 1 m x 0.6 m at x = -1.5 .. -0.9 with an unknown pocket of 0.2 m x 0.5 m behind it
        m.occ_ev[r0 + 10:r0 + 21, c0 - 30:c0 - 17] = 5.0
        m.free_ev[r0 + 12:r0 + 19, c0 - 28:c0 - 19] = 0.0
        m.occ_ev[r0 + 12:r0 + 19, c0 - 28:c0 - 19] = 0.0
        m.occ_ev[r0 + 10:r0 + 21, c0 - 19] = 0.0  # the pocket opens to the free floor on one side
        return ex, (r0, c0)

    goals, left = {}, {}
    for min_m2 in (0.0, 1.0):
        ex, start = explorer(min_m2)
        targets, _ = ex._targets(ex._costs(), start)
        goals[min_m2] = sorted(round(float(t["xy"][0]), 1) for t in targets)
        left[min_m2] = ex._left_out
    assert len(goals[0.0]) == 2 and min(goals[0.0]) < 0 < max(goals[0.0])  # the pocket and the open end
    assert len(goals[1.0]) == 1 and goals[1.0][0] > 1.0  # only the open end
    # the pocket is recorded as left out, with the reason (what legs.json reports when the run stops)
    assert left[0.0] == [] and len(left[1.0]) == 1 and left[1.0][0]["xy"][0] < 0
    assert left[1.0][0]["reason"].endswith("m2 of unknown floor in view")


def test_a_horizon_is_given_up_after_failures_to_give_up_failed_legs_toward_it():
    for give_up in (1, 3):
        robot, exp = StubRobot(), RecordingExperience()
        cfg = ExplorerConfig(failures_to_give_up=give_up, failed_horizon_retries=0)
        ex = _Explorer(robot, exp, lambda img: np.ones(img.shape[:2], bool), cfg, None)
        ex._localizer = NoFloorLocalizer()
        far = {"xy": np.array([12.0, 0.0]), "cells": 50, "goal": (0, 0), "path_m": 12.0, "gain_m2": 1.0}
        tries = []

        def targets(costs, start):  # one far horizon, unless given up
            return ([] if any(np.linalg.norm(far["xy"] - g) < 0.1 for g in ex.failed_goals) else [far]), None

        def drive(wps):  # every leg toward it is stopped by an obstacle on the way, 0.5 m on
            tries.append(robot.t)
            robot.pose[0] += 0.5
            return "obstacle"

        ex._targets, ex._waypoints, ex._drive_path = targets, lambda mcp, goal: None, drive
        ex.look_around = lambda store: None
        res = ex.run()
        assert res.reason.startswith("no ") and len(tries) == give_up == res.failed_legs  # no horizons left
        assert res.blacklisted == 1


def test_a_horizon_whose_nearest_floor_is_cut_off_gets_a_goal_on_floor_the_robot_reaches():
    """A room walled on its east side but for a 0.5 m doorway; through it the
    camera saw a thin ray of floor and, at its end, a patch 1.5 m across,
    cut off from the room by unknown cells. The horizon (doorway, ray and
    patch in one cluster) has its nearest traversable cell in the patch: left
    out as unreachable before, and with reachable_goals its goal is on the
    room's side of the doorway."""
    from visnav.exploration.grid import MapConfig

    def explorer(reachable):
        cfg = ExplorerConfig(map=MapConfig(size_m=12.0), reachable_goals=reachable)
        ex = _Explorer(StubRobot(), RecordingExperience(), lambda img: np.ones(img.shape[:2], bool), cfg, None)
        m = ex.map
        r0, c0 = (int(v[0]) for v in m.cell([[0.0, 0.0]]))
        m.free_ev[r0 - 40:r0 + 40, c0 - 40:c0 + 40] = 1.0  # the room, 4 m x 4 m around the start
        m.occ_ev[r0 - 41, c0 - 41:c0 + 41] = m.occ_ev[r0 + 40, c0 - 41:c0 + 41] = 5.0
        m.occ_ev[r0 - 41:r0 + 41, c0 - 41] = 5.0
        m.occ_ev[r0 - 41:r0 + 41, c0 + 40] = 5.0  # the east wall ...
        m.occ_ev[r0 - 5:r0 + 5, c0 + 40] = 0.0  # ... with its doorway at y = 0
        m.free_ev[r0 - 5:r0 + 5, c0 + 40] = 1.0
        m.free_ev[r0 - 1:r0 + 1, c0 + 41:c0 + 70] = 1.0  # a ray of floor seen through it, 0.1 m wide
        m.free_ev[r0 - 15:r0 + 15, c0 + 70:c0 + 100] = 1.0  # and the patch at its end
        return ex, (r0, c0)

    found = {}
    for reachable in (False, True):
        ex, start = explorer(reachable)
        targets, _ = ex._targets(ex._costs(), start)
        found[reachable] = (targets, ex._left_out)
    assert not found[False][0] and any(h["reason"] == "no path to it" for h in found[False][1])
    (goal,) = found[True][0]
    assert 1.0 < goal["xy"][0] < 2.0 and abs(goal["xy"][1]) < 0.5  # in the room, before the doorway
    assert np.isfinite(goal["path_m"]) and goal["path_m"] < 3.0


@pytest.mark.parametrize("pocket", [False, True])
def test_a_robot_backed_into_a_tight_spot_leaves_it_through_its_own_margin(pocket):
    """The robot stands at the closed end of a slot 0.44 m wide and 1 m long
    (its walls 0.22 m from the middle: room for the 0.17 m chassis and its
    3 cm margin, not for the 0.28 m planning clearance); past the slot lies
    a room whose far side is unknown. No horizon has a path through the
    planning clearance; with escape_radius_m the plan runs out through the
    slot, and the leg is checked against the chassis's margin, not the
    planning clearance. ``pocket``: the slot's end widens into a nook 0.9 m
    across, so that the robot stands on floor it fits on, but a pocket of it
    with no way out at the planning clearance."""
    from visnav.exploration.grid import MapConfig

    def explorer(escape_m):
        cfg = ExplorerConfig(map=MapConfig(size_m=12.0), escape_radius_m=escape_m)
        ex = _Explorer(StubRobot(), RecordingExperience(), lambda img: np.ones(img.shape[:2], bool), cfg, None)
        m = ex.map
        r0, c0 = (int(v[0]) for v in m.cell([[0.0, 0.0]]))
        m.free_ev[r0 - 4:r0 + 5, c0 - 10:c0 + 21] = 1.0  # the slot, x from -0.5 to 1.0 m
        m.occ_ev[r0 - 5, c0 - 11:c0 + 21] = m.occ_ev[r0 + 5, c0 - 11:c0 + 21] = 5.0  # its walls, 0.22 m off
        m.occ_ev[r0 - 5:r0 + 6, c0 - 11] = 5.0  # its closed end behind the robot
        if pocket:  # the nook: 0.45 m from the robot to its walls
            m.free_ev[r0 - 8:r0 + 9, c0 - 10:c0 + 6] = 1.0
            m.occ_ev[r0 - 5:r0 + 6, c0 - 11:c0 + 6] = 0.0
            m.occ_ev[r0 - 9, c0 - 11:c0 + 7] = m.occ_ev[r0 + 9, c0 - 11:c0 + 7] = 5.0
            m.occ_ev[r0 - 9:r0 + 10, c0 - 11] = 5.0
            m.occ_ev[r0 - 9:r0 - 4, c0 + 6] = m.occ_ev[r0 + 5:r0 + 10, c0 + 6] = 5.0
        m.free_ev[r0 - 40:r0 + 40, c0 + 21:c0 + 60] = 1.0  # the room past it; beyond x = 3 m unknown
        m.occ_ev[r0 - 41, c0 + 21:c0 + 60] = m.occ_ev[r0 + 40, c0 + 21:c0 + 60] = 5.0
        m.occ_ev[r0 - 41:r0 - 5, c0 + 20] = m.occ_ev[r0 + 5:r0 + 41, c0 + 20] = 5.0
        return ex, (r0, c0)

    ex, start = explorer(0.0)
    assert np.isfinite(ex._costs()[start]) == pocket  # off the floor it fits on, or on a pocket of it
    wide, _ = explorer(1.5)
    assert wide._stranded(wide._costs(), start)
    targets, _ = ex._targets(ex._costs(), start)
    assert not targets and any(h["reason"] == "no path to it" for h in ex._left_out)
    (goal,) = ex._targets(ex._costs(), start, escape_m=1.5)[0]
    assert 2.5 < goal["xy"][0] < 3.1 and np.isfinite(goal["path_m"])  # at the room's far side

    needs = {}
    for escape_m in (0.0, 1.5):
        ex, start = explorer(escape_m)
        legs = []

        def drive(wps, ex=ex, legs=legs):  # the leg arrives; the room's far side is seen as wall
            legs.append(ex._path_need)
            ex.robot.pose[:2] = wps[-1]
            r, c = start
            ex.map.occ_ev[r - 41:r + 41, c + 60:c + 62] = 5.0
            return "reached"

        ex._drive_path, ex.look_around = drive, (lambda store: None)
        res = ex.run()
        assert res.reason == "no horizons left"
        needs[escape_m] = (legs, res.escapes)
        if escape_m == 0.0:  # where it stood when the run ended, and that it was stuck there
            assert res.end["pose"][:2] == pytest.approx([0.0, 0.0]) and res.end["stranded"] == (not pocket)
    assert needs[0.0] == ([], 0)  # stranded: the run ends where it stands
    assert needs[1.5][1] == 1 and needs[1.5][0] == [pytest.approx(0.17 + 0.03)]


@pytest.mark.parametrize("tight", [False, True])
def test_a_doorway_the_map_narrowed_is_planned_through_with_the_chassis_margin(tight):
    """A room walled on its east side but for a doorway whose free cells in
    the map are 0.5 m across (stray obstacle cells where the camera saw the
    posts: 0.25 m from its middle to them, less than the 0.28 m planning
    clearance, more than the chassis's 0.2 m); past it a room whose far side
    is unknown. With tight_passages the plan goes through, and the leg is
    checked against the chassis's margin."""
    from visnav.exploration.grid import MapConfig

    cfg = ExplorerConfig(map=MapConfig(size_m=12.0), tight_passages=tight)
    ex = _Explorer(StubRobot(), RecordingExperience(), lambda img: np.ones(img.shape[:2], bool), cfg, None)
    m = ex.map
    r0, c0 = (int(v[0]) for v in m.cell([[0.0, 0.0]]))
    m.free_ev[r0 - 40:r0 + 40, c0 - 40:c0 + 80] = 1.0  # the room, and the one past the doorway (x 2-4 m)
    m.occ_ev[r0 - 41, c0 - 41:c0 + 81] = m.occ_ev[r0 + 40, c0 - 41:c0 + 81] = 5.0
    m.occ_ev[r0 - 41:r0 + 41, c0 - 41] = 5.0
    m.occ_ev[r0 - 41:r0 - 5, c0 + 40] = m.occ_ev[r0 + 5:r0 + 41, c0 + 40] = 5.0  # the wall, the doorway at y = 0
    legs = []

    def drive(wps):  # the leg arrives; the far side is seen as wall
        legs.append((ex._path_need, float(wps[-1][0])))
        ex.robot.pose[:2] = wps[-1]
        ex.map.occ_ev[r0 - 41:r0 + 41, c0 + 80:c0 + 82] = 5.0
        return "reached"

    ex._drive_path, ex.look_around = drive, (lambda store: None)
    res = ex.run()
    assert res.reason == "no horizons left" and res.escapes == 0
    if not tight:
        assert legs == [] and res.tight_passages == 0
        assert any(h["reason"] == "no path to it" for h in res.horizons_left)
    else:
        assert res.tight_passages == 1 and len(legs) == 1
        need, goal_x = legs[0]
        assert need == pytest.approx(0.17 + 0.03) and 3.5 < goal_x < 4.1  # through the doorway to the far side
