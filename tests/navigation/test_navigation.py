"""Navigation missions in the sim: planning, feed-forward chaining, kidnap recovery."""

import math

import numpy as np
import pytest

from visnav.errors import InvalidInputError, NoPathError
from visnav.geometry.pose import compose, inverse, relative
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.navigation import NavigationConfig, Navigator

#: places of the line memory: along +x from START, this far apart (m)
START = (1.1, 0.7, 0.0)  # a free straight line of lab-open seed 0 (0.45 m clearance)
SPACING_M = 1.4
PLACES = 3


def _line_memory(world, path):
    """A memory of three places on a straight line of lab-open seed 0, built
    the way a robot would: drive, stop, store the front and rear view with
    the odometry pose, join consecutive places (odometry relative poses).
    Returns the memory and the true base pose of each view (for scoring)."""
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot

    world.reset(START)
    robot, oracle = SimRobot(world, 7), Oracle(world)
    acc = oracle.accessible_grid(0.4)
    r, c = world.spec.world_to_cell(START[0] + np.linspace(0, SPACING_M * (PLACES - 1), 30), np.full(30, START[1]))
    assert acc[r, c].all(), "the test's line is not free floor any more"
    m = robot.camera_mount
    exp = VisualExperience.create(path, robot.intrinsics, camera_height_m=m.height_m, camera_tilt_rad=m.tilt_rad,
                                  camera_forward_m=m.forward_m, metadata={"layout": "lab-open", "seed": 0})
    truth, fronts = {}, []
    for place in range(PLACES):
        ids = {}
        for facing, pan in (("front", 0.0), ("rear", math.pi)):
            robot.set_pan_tilt(pan, m.tilt_rad)
            f = robot.capture()
            ids[facing] = exp.add_view(f.image, f.odom_pose, pan_rad=f.pan_rad, tilt_rad=f.tilt_rad,
                                       timestamp_s=f.timestamp_s, place=place, facing=facing)
            truth[ids[facing]] = oracle.robot_pose()
        exp.add_edge(ids["front"], ids["rear"], [0.0, 0.0, 0.0], length_m=0.0, kind="turn")
        if fronts:
            exp.add_edge(fronts[-1], ids["front"])
        fronts.append(ids["front"])
        robot.set_pan_tilt(0.0, m.tilt_rad)
        if place < PLACES - 1:
            assert not robot.drive(0.2, 0.0, SPACING_M / 0.2).bumped
    return exp, truth, fronts


@pytest.fixture(scope="module")
def line_world(gl_backend, tmp_path_factory):
    from visnav.sim.world import SimWorld

    world = SimWorld("lab-open", 0)
    exp, truth, fronts = _line_memory(world, tmp_path_factory.mktemp("nav") / "memory.sqlite")
    yield world, exp, truth, fronts
    exp.close()
    world.close()


class _Kidnapper:
    """Passes a robot through; after ``after`` drive calls carries it away once."""

    def __init__(self, robot, world, after, offset):
        self._r, self._w, self.after, self.offset, self.calls, self.done = robot, world, after, offset, 0, False

    def __getattr__(self, name):
        return getattr(self._r, name)

    def drive(self, *a, **kw):
        self.calls += 1
        if self.calls == self.after and not self.done:
            from visnav.sim.oracle import Oracle

            p = Oracle(self._w).robot_pose()
            c, s = math.cos(p[2]), math.sin(p[2])
            dx, dy, dth = self.offset
            self._w.place_robot((p[0] + c * dx - s * dy, p[1] + s * dx + c * dy, p[2] + dth))
            self.done = True
        return self._r.drive(*a, **kw)


def _score(oracle, truth, vid):
    e = relative(truth[vid], oracle.robot_pose())
    return math.hypot(e[0], e[1]), abs(math.degrees(e[2]))


def test_plan_refuses_an_unjoined_goal_with_a_clear_message(line_world, tmp_path):
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    nav = Navigator(SimRobot(world, 0), exp)
    views, cps = nav.plan(fronts[0], fronts[-1])
    assert views[0] == fronts[0] and views[-1] == fronts[-1]
    assert cps == [fronts[1], fronts[2]]  # one checkpoint per intermediate place, then the goal
    # a view nobody joined to the graph
    img = exp.view(fronts[0]).image
    lone = exp.add_view(img, [5.0, 5.0, 0.0], tilt_rad=exp.info(fronts[0])["tilt_rad"], place=99)
    try:
        with pytest.raises(NoPathError, match=rf"no path from view {fronts[0]} to view {lone}"):
            nav.plan(fronts[0], lone)
        with pytest.raises(InvalidInputError, match="no view 12345"):
            nav.navigate(12345)
    finally:
        exp.graph.remove_node(lone)  # keep the module's memory as the other tests expect it


@pytest.mark.slow
def test_feed_forward_chains_through_places_to_the_goal(line_world):
    """From the first place to the last: it passes the middle place without
    stopping (feed-forward) and ends on the goal view's pose."""
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    world.reset(START)
    robot = SimRobot(world, 3)
    oracle = Oracle(world)
    speeds_near_middle = []
    mid = truth[fronts[1]]

    class Watch:
        def __getattr__(self, name):
            return getattr(robot, name)

        def drive(self, v, w, *a, **kw):
            if np.hypot(*(oracle.robot_pose()[:2] - mid[:2])) < 0.3:
                speeds_near_middle.append(v)
            return robot.drive(v, w, *a, **kw)

    fixes = []  # what an online learner would be shown: each believed frame and its fixed pose
    frames = []  # what a route learner is shown: every feed-forward frame and the pose estimated for it
    nav = Navigator(Watch(), exp, on_fix=lambda frame, pose: fixes.append((frame.timestamp_s, pose)),
                    on_frame=lambda frame, pose: frames.append((frame.timestamp_s, np.array(pose))))
    res = nav.navigate(fronts[-1])
    assert res.reached, res.reason
    assert res.relocalizations == 0 and res.belief_registrations == 0  # woken up: retrieval alone
    assert res.checkpoints == [fronts[1], fronts[2]]
    assert len(fixes) == res.corrections and np.all(np.diff([t for t, _ in fixes]) >= 0)
    assert len(frames) >= 2 and np.all(np.diff([t for t, _ in frames]) >= nav.cfg.correct_every_s - 1e-6)
    start_M = np.asarray(exp.info(fronts[0])["odom_pose"], float)
    along = [np.hypot(*(p[:2] - start_M[:2])) for _, p in frames]
    assert along[-1] > along[0] + 0.3  # the frames follow the robot down the line
    goal_M = np.asarray(exp.info(fronts[-1])["odom_pose"], float)
    assert np.hypot(*(fixes[-1][1][:2] - goal_M[:2])) < 0.05  # the last fix: at the goal
    assert speeds_near_middle and min(speeds_near_middle) > 0.05  # no stop at the checkpoint
    t, r = _score(oracle, truth, fronts[-1])
    assert t < 0.03 and r < 1.0, (t, r)


def test_a_detour_around_an_obstacle_counts_in_the_path_driven(line_world):
    """The back-off and the drive of a detour are in path_length_m (what the
    odometry counted), not only the net displacement: it matches the true
    path within 2 cm."""
    from visnav.navigation.navigator import NavigationResult
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot

    world, exp, _, fronts = line_world
    world.reset(START)
    robot, oracle = SimRobot(world, 5), Oracle(world)
    true = [oracle.robot_pose()[:2]]

    class Watch:
        def __getattr__(self, name):
            return getattr(robot, name)

        def drive(self, *a, **kw):
            rep = robot.drive(*a, **kw)
            true.append(oracle.robot_pose()[:2])
            return rep

    nav = Navigator(Watch(), exp)
    res = NavigationResult(goal_view=fronts[-1])
    nav._last_odom = nav._counted_odom = robot.odometry()
    nav._plan_avoidances = 0
    assert nav._avoid(res, reverse_m=0.2)
    assert nav._drive(0.2, 0.0, res)
    driven = float(np.linalg.norm(np.diff(np.array(true), axis=0), axis=1).sum())
    assert driven > 0.3 and res.path_length_m == pytest.approx(driven, abs=0.02)


@pytest.mark.slow
def test_relocalizes_after_a_kidnap(line_world):
    """Carried 0.4 m sideways and 0.2 m back and turned by 17 degrees on the
    way, unknown to its odometry, it notices that the floor no longer agrees,
    localizes again and still arrives."""
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    world.reset(START)
    robot = _Kidnapper(SimRobot(world, 5), world, after=25, offset=(-0.2, 0.4, 0.3))
    oracle = Oracle(world)
    # two retrieved candidates per head angle (of six views), so that the place belief adds its own
    nav = Navigator(robot, exp, NavigationConfig(candidates=2))
    res = nav.navigate(fronts[-1])
    assert robot.done
    assert res.relocalizations >= 1
    assert res.reached, res.reason
    # relocalizing, it also registered the views its place belief held (from its fixes and odometry), and the
    # fixes on the way kept the belief: at the end it is on a view of the goal's place
    assert res.belief_registrations > 0
    assert exp.info(nav.belief.candidates(1)[0])["place"] == exp.info(fronts[-1])["place"]
    t, r = _score(oracle, truth, fronts[-1])
    assert t < 0.05 and r < 1.0, (t, r)


def test_localize_answers_the_view_nearest_the_registered_pose(line_world):
    """Queries 0.45 m beside the line, between places: appearance cannot tell
    neighbouring places apart there; the floor registration places the query
    and the view nearest it (the evaluation's rule, on true poses) is the
    answer, with its relative pose within 5 cm and 1 degree."""
    from visnav.geometry.pose import compose, inverse
    from visnav.sim.oracle import Oracle

    world, exp, truth, fronts = line_world
    oracle = Oracle(world)
    fwd = exp.camera_forward_m
    assert fwd > 0
    views = [v for v in exp.view_ids if v in truth]
    cams = {v: compose(truth[v], np.array([fwd, 0.0, exp.info(v)["pan_rad"]])) for v in views}
    for along, pan in ((0.5, 0.0), (0.9, math.pi), (2.0, 0.0)):
        world.place_robot((START[0] + along, START[1] + 0.45, 0.1), pan)
        q = oracle.camera_pose_2d()
        want = min(views, key=lambda v: np.hypot(*(cams[v][:2] - q[:2])) + 0.5 * abs(
            math.remainder(cams[v][2] - q[2], 2 * math.pi)))
        loc = Localizer(exp).localize(world.render("head"))
        assert loc.view_id == want, (along, pan, loc.view_id, want)
        err = relative(compose(inverse(q), cams[want]), loc.ground_pose)
        # (a view 0.65 m behind the query registers 3 cm short: its image was taken as the base settled)
        assert math.hypot(err[0], err[1]) < 0.05 and abs(math.degrees(err[2])) < 1.0, (along, pan, err)


def test_goal_anchors_are_the_views_of_the_goal_place(line_world):
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    nav = Navigator(SimRobot(world, 0), exp)
    rear = [v for v in exp.view_ids if exp.info(v)["place"] == PLACES - 1 and v != fronts[-1]]
    assert nav.goal_anchors(fronts[-1]) == [fronts[-1]] + rear


def test_clearance_counts_only_echoes_in_the_path_of_the_body(line_world):
    """An echo 0.1 m ahead but 0.3 m to the side is not in the way; one 0.2 m
    ahead of the chassis edge, 0.1 m off the centre line, is (at 0.2 m minus
    the body's curvature there)."""
    from visnav.robot import SonarReading
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    nav = Navigator(SimRobot(world, 0), exp)
    r, half = nav.body_radius_m, nav.body_radius_m + nav.cfg.corridor_margin_m
    b = math.radians(50.0)
    origin = (r * math.cos(b), r * math.sin(b))

    def reading(x, y):  # one side sonar at 50 degrees whose echo is at (x, y) of the base frame
        rng = math.hypot(x - origin[0], y - origin[1])
        return SonarReading(None, 4.0, (None, rng), (0.0, b), ((r, 0.0), origin))

    assert nav.clearance_ahead(reading(0.1, half + 0.1)) == math.inf
    y = 0.1
    expected = (r + 0.2) - math.sqrt(r**2 - y**2)
    bearing = math.atan2(y - origin[1], r + 0.2 - origin[0])
    rd = SonarReading(None, 4.0, (None, math.hypot(r + 0.2 - origin[0], y - origin[1])), (0.0, bearing),
                      ((r, 0.0), origin))
    assert nav.clearance_ahead(rd) == pytest.approx(expected, abs=1e-9)
    assert nav.clearance_ahead(SonarReading(None, 4.0, (None, None), (0.0, b), ((r, 0.0), origin))) == math.inf
    assert nav.clearance_ahead(SonarReading(0.25, 4.0)) == 0.25  # a robot with one forward sonar


@pytest.mark.slow
def test_servo_turns_to_another_view_of_the_goal_place_when_the_goal_view_is_covered(line_world, tmp_path):
    """A crate put on the floor the goal view looked at: the goal view no
    longer registers, the servo turns the head to the rear view of the same
    place and still arrives."""
    from dataclasses import replace

    from visnav.sim.layouts import Box, Item
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    world, exp, truth, fronts = line_world
    goal = fronts[-1]
    gx, gy, gth = truth[goal]
    c = (gx + 1.1 * math.cos(gth), gy + 1.1 * math.sin(gth), 0.4)
    crate = Box("item/crate", c, (0.45, 0.7, 0.4), gth, "rgba:0.6,0.4,0.2,1", "object")
    spec = replace(world.spec, items=world.spec.items + (Item("crate", "box", (c[0], c[1], gth), (crate,), True),),
                   _cache={})
    changed = SimWorld(spec=spec)
    try:
        changed.reset((gx - 0.9 * math.cos(gth), gy - 0.9 * math.sin(gth), gth))
        oracle = Oracle(changed)
        res = Navigator(SimRobot(changed, 11), exp).navigate(goal)
        assert res.reached, res.reason
        assert any(v != goal for v in res.goal_anchors_used), res.goal_anchors_used
        t, r = _score(oracle, truth, goal)
        assert t < 0.03 and r < 1.0, (t, r)
    finally:
        changed.close()


@pytest.mark.slow
def test_parks_from_beside_the_goal(line_world):
    """Started 5 cm beside the goal pose, facing its way: it cannot creep
    sideways, so it backs off and approaches again (at most three times) and ends
    within 2 cm and half a degree of the goal."""
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    goal = fronts[1]
    gx, gy, gth = truth[goal]
    world.reset((gx - 0.05 * math.sin(gth), gy + 0.05 * math.cos(gth), gth))
    oracle = Oracle(world)
    nav = Navigator(SimRobot(world, 9), exp)
    res = nav.navigate(goal)
    assert res.reached, res.reason
    assert 1 <= nav._park_attempts <= nav.cfg.park_attempts
    t, r = _score(oracle, truth, goal)
    assert t < 0.02 and r < 0.5, (t, r)


def test_recorded_routes_move_with_loop_closed_poses(tmp_path):
    """An edge's route was recorded in the odometry's frame; once loop
    closure moved the poses of its end views, the route moves with them
    (here: both ends turned by 90 degrees about the start, so the route turns too)."""
    from types import SimpleNamespace

    from visnav.geometry.camera import intrinsics_from_hfov

    rng = np.random.default_rng(0)
    exp = VisualExperience.create(tmp_path / "m.sqlite", intrinsics_from_hfov(64, 48, 1.0))
    a, b = (exp.add_view(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), pose, place=k)
            for k, pose in enumerate(([0.0, 0.0, 0.0], [2.0, 0.0, 0.0])))
    exp.add_edge(a, b, info={"via": [[0.5, 0.2], [1.0, 0.3], [1.5, 0.2]]})
    edge = next(iter(exp.graph.get_edge_data(a, b).values()))
    stub = SimpleNamespace(exp=exp)
    assert np.allclose(Navigator._via_in_M(stub, edge), [[0.5, 0.2], [1.0, 0.3], [1.5, 0.2]])
    exp.set_poses({a: [0.0, 0.0, math.pi / 2], b: [0.0, 2.0, math.pi / 2]}, source="loop closure")
    assert np.allclose(Navigator._via_in_M(stub, edge), [[-0.2, 0.5], [-0.3, 1.0], [-0.2, 1.5]], atol=1e-9)
    exp.set_poses({a: [1.0, 0.0, 0.0], b: [3.0, 0.5, 0.0]}, source="loop closure")  # ends moved apart: blended
    assert np.allclose(Navigator._via_in_M(stub, edge), [[1.5, 0.2], [2.0, 0.55], [2.5, 0.7]], atol=1e-9)
    exp.close()


@pytest.mark.slow
def test_the_navigate_command_reads_its_memory_and_never_writes_it(line_world, tmp_path):
    """visnav navigate on a memory: the mission succeeds, and memory.sqlite
    and its write-ahead log are byte for byte what they were; memory check
    reads it too."""
    import hashlib
    import subprocess
    import sys

    world, exp, truth, fronts = line_world
    mem = exp.db.path.parent

    def digest():  # the data: the file and its write-ahead log (readers update SQLite's -shm index)
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(mem.glob("memory.sqlite*"))
                if not p.name.endswith("-shm")}

    before = digest()
    start = ",".join(str(v) for v in START)
    proc = subprocess.run([sys.executable, "-m", "visnav.cli", "--quiet", "navigate", "--layout", "lab-open", "--seed",
                           "0", "--memory", str(mem), "--goal", str(fronts[-1]), "--start", start,
                           "--out", str(tmp_path / "nav")], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "navigate: reached" in proc.stdout
    check = subprocess.run([sys.executable, "-m", "visnav.cli", "--quiet", "memory", "check", "--memory", str(mem),
                            "--out", str(tmp_path / "check")], capture_output=True, text=True, timeout=300)
    assert check.returncode == 0 and "is sound" in check.stdout, check.stderr
    assert digest() == before


@pytest.mark.slow
def test_a_goal_image_must_come_from_the_memorys_world(line_world, tmp_path):
    """A goal given as an image: one taken 27 cm and 8 degrees from a stored
    view is resolved to a view of that place; one of another world, or noise, is refused with
    'no stored view matches', whatever its appearance similarity."""
    import cv2

    from visnav.errors import InvalidInputError
    from visnav.experiments.navigate import resolve_goal
    from visnav.sim.world import SimWorld

    world, exp, truth, fronts = line_world
    near = truth[fronts[1]] + np.array([0.25, 0.1, math.radians(8.0)])  # not where any view was taken
    world.place_robot(near, 0.0)
    cv2.imwrite(str(tmp_path / "here.png"), cv2.cvtColor(world.render("head"), cv2.COLOR_RGB2BGR))
    vid, how = resolve_goal(exp, str(tmp_path / "here.png"))
    assert exp.info(vid)["place"] == exp.info(fronts[1])["place"] and how["floor_inliers"] >= 40 and how["epipolar_support"] >= 8
    with SimWorld("corridor", 1) as other:
        other.place_robot((2.0, 1.0, 0.3), 0.0)
        cv2.imwrite(str(tmp_path / "elsewhere.png"), cv2.cvtColor(other.render("head"), cv2.COLOR_RGB2BGR))
    with pytest.raises(InvalidInputError, match="no stored view matches"):  # its floor alone registers
        resolve_goal(exp, str(tmp_path / "elsewhere.png"))
    noise = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "noise.png"), noise)
    with pytest.raises(InvalidInputError, match="no stored view matches"):
        resolve_goal(exp, str(tmp_path / "noise.png"))


def test_a_blocked_edge_is_planned_around_and_the_last_way_stops_safely():
    """view_path leaves out blocked edges: around them where the graph has
    another way, NoPathError (saying so) where it has none."""
    import networkx as nx

    from visnav.planning import view_path

    g = nx.MultiGraph()
    for v in range(4):
        g.add_node(v, place=v)
    for a, b, m in ((0, 1, 1.0), (1, 3, 1.0), (0, 2, 1.5), (2, 3, 1.5)):
        g.add_edge(a, b, a=a, b=b, length_m=m, time_s=m)
    assert view_path(g, 0, 3) == [0, 1, 3]
    assert view_path(g, 0, 3, blocked=[(3, 1)]) == [0, 2, 3]  # either direction names the edge
    with pytest.raises(NoPathError, match="without the 2 blocked edges"):
        view_path(g, 0, 3, blocked=[(1, 3), (2, 3)])


@pytest.mark.slow
def test_a_mission_whose_only_way_is_blocked_stops_and_says_why(line_world, monkeypatch):
    """The first leg reports its way blocked (as when the detours give up):
    the navigator leaves that edge out and plans again; the line memory has no
    other way, so it stops with 'the goal cannot be reached now'."""
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    world.reset(START)
    nav = Navigator(SimRobot(world, 4), exp)
    monkeypatch.setattr(nav, "_run_plan", lambda checkpoints, res, t_end: "blocked on the way")
    res = nav.navigate(fronts[-1])
    assert not res.reached and res.reason.startswith("the goal cannot be reached now")
    assert len(res.blocked_edges) == 1 and set(res.blocked_edges[0]) == {fronts[0], fronts[1]}


@pytest.mark.slow
def test_eval_faults_reaches_the_goal_says_when_it_is_blocked_and_keeps_the_memory(line_world, tmp_path):
    """``eval faults`` on the line memory: with no fault the robot arrives;
    a kidnap is recovered or ends in a safe stop; with a box where the goal
    view was taken it stops, without touching the box, saying the goal
    cannot be reached now. The memory's bytes are unchanged and it checks sound."""
    import json

    from visnav.experiments.eval_faults import FaultEvalConfig, eval_faults
    from visnav.geometry.pose import compose

    world, exp, truth, fronts = line_world
    mem = exp.db.path.parent
    fwd = exp.camera_forward_m
    cams = [compose(truth[v], [fwd, 0.0, exp.info(v)["pan_rad"]]).tolist() for v in exp.view_ids]
    (mem / "truth.json").write_text(json.dumps({"view_base_pose": [truth[v].tolist() for v in exp.view_ids],
                                                "view_camera_pose": cams}))
    cfg = FaultEvalConfig(layout="lab-open", seed=0, faults=("none", "kidnap", "goal-blocked"), runs_per_fault=1,
                          start_distance_m=(2.0, 3.0), kidnap_distance_m=(0.4, 0.6))
    r = eval_faults(cfg, tmp_path / "faults.json", tmp_path, memory_dir=mem, progress=False)
    f = r["faults"]
    assert f["none"]["success_rate"] == 1.0
    assert f["kidnap"]["collisions"] == 0 and f["kidnap"]["reached_goal"] + f["kidnap"]["safe_stops"] == 1
    blocked = [run for run in r["runs"] if run["fault"] == "goal-blocked"][0]
    assert blocked["success"] and blocked["collisions"] == 0, blocked
    assert blocked["reason"].startswith("the goal cannot be reached now")
    assert r["memory_unchanged"] and r["memory_check"]["views"] == len(exp)
    assert (tmp_path / "faults.png").is_file() and json.loads((tmp_path / "faults.json").read_text())["runs"]


def test_a_frame_that_repeats_the_last_image_after_the_robot_moved_is_not_registered(line_world):
    """A frozen camera: the image of a moment ago stamped with the odometry
    of now would fix the robot where it was. The navigator calls it stale
    and does not register it; a new image after the same motion registers."""
    from dataclasses import replace

    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    world.reset(tuple(truth[fronts[0]]))
    robot = SimRobot(world, 3)
    nav = Navigator(robot, exp)
    first = robot.capture()
    assert not nav.stale(first) and nav.register(fronts[0], first) is not None
    robot.drive(0.2, 0.0, 0.5)
    frozen = replace(first, timestamp_s=robot.time(), odom_pose=robot.odometry())
    assert nav.stale(frozen) and nav.register(fronts[0], frozen) is None
    assert not nav.stale(replace(first))  # standing still, the same image is no fault
    fresh = robot.capture()
    assert not nav.stale(fresh) and nav.register(fronts[0], fresh) is not None
    assert nav.stale_frames == 1


def test_selective_learning_keeps_what_it_knows_learns_what_it_gets_wrong_and_refuses_foreign_frames(
        gl_backend, tmp_path):
    """On a copy of the line memory: a frame where a view was taken is
    known (nothing stored); a frame 0.6 m beside the line, registered on the
    nearest view's floor, is added as a view of that place with an edge and
    an updated incremental KPCA, all stored; a frame of another world at the
    same pose never registers and changes nothing; at the view budget a new
    view is refused."""
    import hashlib

    from visnav.learning import LearningConfig, SelectiveLearner
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    world = SimWorld("lab-open", 0)
    exp, truth, fronts = _line_memory(world, tmp_path / "memory.sqlite")
    robot = SimRobot(world, 5)
    # 0.2 m: the nearest stored view, 0.35 m away, is a wrong answer here (the default tolerance is 0.5 m)
    learner = SelectiveLearner(exp, config=LearningConfig(min_interval_s=0.0, place_tolerance_m=0.2),
                               forward_m=robot.camera_mount.forward_m)
    n0 = len(exp)

    def frame_at(w, base_M):  # the memory frame M is the world here up to the line's start
        w.place_robot(base_M, 0.0)
        return SimRobot(w, 5).capture()

    world_from_M = compose(truth[fronts[0]], inverse(np.asarray(exp.info(fronts[0])["odom_pose"], float)))
    known_M = np.asarray(exp.info(fronts[1])["odom_pose"], float)
    d = learner.observe(frame_at(world, compose(world_from_M, known_M)), known_M)
    assert d.action == "known" and len(exp) == n0
    beside_M = compose(known_M, [0.0, 0.35, 0.35])  # 0.35 m to the left, turned 20 degrees
    before = hashlib.sha256(exp.db.path.read_bytes()).hexdigest()
    with SimWorld("corridor", 3) as other:
        foreign = learner.observe(frame_at(other, compose(world_from_M, beside_M)), beside_M)
    assert foreign.action == "unverified" and len(exp) == n0
    assert hashlib.sha256(exp.db.path.read_bytes()).hexdigest() == before
    d = learner.observe(frame_at(world, compose(world_from_M, beside_M)), beside_M)
    assert d.action == "learnt-added" and len(exp) == n0 + 1 and d.floor_inliers >= 60, d
    new = d.view_id
    assert exp.info(new)["place"] == exp.info(d.expected)["place"] and d.expected in exp.neighbours(new)
    pos_err = np.hypot(*(np.asarray(exp.info(new)["odom_pose"][:2]) - beside_M[:2]))
    assert pos_err < 0.05  # the added view's pose is the registered one
    ik = exp.stored_model("ikpca")
    assert ik is not None and ik.n_samples_seen_ > 0
    seen = int(ik.n_samples_seen_)
    again_d = learner.observe(frame_at(world, compose(world_from_M, beside_M)), beside_M)
    assert again_d.action == "known" and again_d.retrieved == new  # the memory now answers right there
    assert learner.max_views == int(1.5 * n0)  # the budget counts the explored views only
    far_M = compose(known_M, [0.0, -0.35, -0.35])
    far = frame_at(world, compose(world_from_M, far_M))
    strict = SelectiveLearner(exp, config=LearningConfig(min_interval_s=0.0, place_tolerance_m=0.2, evict=False),
                              forward_m=robot.camera_mount.forward_m)
    strict.max_views = len(exp)  # the budget reached: without eviction a new view is refused
    assert strict.observe(far, far_M).action == "budget" and len(exp) == n0 + 1
    # with eviction (the default) the new view runs over the budget until settle() evicts the view of least
    # utility, never a place's last view
    learner.max_views = len(exp)
    u = learner.utilities()
    assert all(0.0 <= x <= 1.0 for x in u.values())
    places_before = {exp.info(v)["place"] for v in exp.view_ids}
    d = learner.observe(far, far_M)
    assert d.action == "learnt-added" and len(exp) == n0 + 2, d
    assert learner.observe(frame_at(world, compose(world_from_M, compose(far_M, [0.3, 0, 0]))),
                           compose(far_M, [0.3, 0, 0])).action == "budget"  # the overflow (1 view here) is full
    u = learner.utilities()
    per_place = {pl: sum(exp.info(v)["place"] == pl for v in exp.view_ids) for pl in places_before}
    may_go = [v for v in exp.view_ids if per_place[exp.info(v)["place"]] > 1 and v != d.view_id]  # d: new
    (gone,) = learner.settle()
    assert gone == min(may_go, key=lambda v: (u[v], v))  # the least useful view that may go
    assert len(exp) == n0 + 1 and gone not in exp and d.view_id in exp and learner.evicted == [gone]
    assert places_before == {exp.info(v)["place"] for v in exp.view_ids}  # every place keeps a view
    assert learner.counts == {"known": 2, "unverified": 1, "learnt-added": 2, "budget": 1}
    stats = exp.view_stats()
    assert stats[new]["origin"] == "learnt" and stats[d.view_id]["origin"] == "learnt"
    assert stats[again_d.retrieved]["confirmed"] >= 1  # the counts reached the store with the learnt frame
    exp.close()
    with VisualExperience.open(tmp_path / "memory.sqlite", read_only=True) as again:  # the learnt state survives
        assert len(again) == n0 + 1 and gone not in again
        assert again.stored_model("ikpca").n_samples_seen_ > seen
        assert again.view_stats()[d.view_id]["origin"] == "learnt"
    world.close()


def test_a_read_only_memory_cannot_learn(line_world):
    from visnav.learning import LearningConfig, SelectiveLearner

    _, exp, _, _ = line_world
    with VisualExperience.open(exp.db.path, read_only=True) as ro:
        with pytest.raises(InvalidInputError, match="read-only"):
            SelectiveLearner(ro)
    with pytest.raises(InvalidInputError, match="budget"):
        LearningConfig(budget=0.5).validate()


def _write_truth(exp, truth):
    """The line memory's truth.json (the true base and camera pose of each view); returns its folder."""
    import json

    mem = exp.db.path.parent
    cams = [compose(truth[v], [exp.camera_forward_m, 0.0, exp.info(v)["pan_rad"]]).tolist() for v in exp.view_ids]
    (mem / "truth.json").write_text(json.dumps({"view_base_pose": [truth[v].tolist() for v in exp.view_ids],
                                                "view_camera_pose": cams}))
    return mem


@pytest.mark.slow
def test_eval_learning_runs_its_passes_on_a_copy_and_leaves_the_memory_as_it_was(line_world, tmp_path):
    """One pass of ``eval learning`` on the line memory: the missions run on
    a copy that learning may grow, localization is scored on both, and the
    original memory's bytes do not change."""
    import hashlib

    from visnav.experiments.eval_learning import LearningEvalConfig, eval_learning

    world, exp, truth, fronts = line_world
    mem = _write_truth(exp, truth)
    before = hashlib.sha256(exp.db.path.read_bytes()).hexdigest()
    cfg = LearningEvalConfig(layout="lab-open", seed=0, schedule=("dim",), missions=1, queries=6, methods=("hybrid",))
    r = eval_learning(cfg, tmp_path, memory_dir=mem, progress=False)
    (p,) = r["passes"]
    assert p["condition"] == "dim" and p["navigation_success"] == 1.0
    assert p["views_on"] >= p["views_off"] == len(exp) and 0 <= p["localization_on"]["hybrid"] <= 1
    # the size-independent rule: never above the coverage; the memory with learning off keeps its coverage
    assert 0 <= p["localization_within_on"]["hybrid"] <= p["covered_on"] <= 1
    assert p["covered_off"] == r["day0"]["covered_off"]
    assert hashlib.sha256(exp.db.path.read_bytes()).hexdigest() == before
    with VisualExperience.open(tmp_path / "memory-learning" / "memory.sqlite", read_only=True) as copy:
        assert len(copy) == p["views_on"]
    assert (tmp_path / "learning.png").stat().st_size > 10_000


@pytest.mark.slow
def test_learn_writes_a_learnt_memory_within_its_budget_and_leaves_the_given_one_as_it_was(line_world, tmp_path):
    """``visnav learn`` for one pass of one mission on the line memory, with
    the budget at the explored views and a similarity floor that makes
    every frame a candidate: the learnt memory (schema 3) stays within the
    budget (a new view evicts one), its truth.json gives a true pose for
    each view it now holds, the counts of retrievals reached its store, and
    the given memory's bytes do not change."""
    import hashlib
    import json

    from visnav.experiments.eval_learning import LearnConfig, learn
    from visnav.learning import LearningConfig

    world, exp, truth, fronts = line_world
    mem = _write_truth(exp, truth)
    before = hashlib.sha256(exp.db.path.read_bytes()).hexdigest()
    cfg = LearnConfig(layout="lab-open", seed=0, memory=str(mem), passes=1, missions=1, schedule=("warm",),
                      learning=LearningConfig(budget=1.0, min_similarity=0.99, min_interval_s=1.0))
    r = learn(cfg, tmp_path, progress=False)
    (p,) = r["passes"]
    assert p["condition"] == "warm" and p["navigation_success"] == 1.0
    assert r["views_start"] == len(exp) == r["budget_views"] and r["views_end"] <= r["budget_views"]
    assert sum(n for a, n in p["learner"].items() if a.startswith("learnt")) >= 1, p["learner"]
    # the views learnt in the pass survive its settles (none had a chance to be retrieved yet)
    assert r["evicted_views"] == len(p["evicted"]) and r["learnt_views"] == p["learner"].get("learnt-added", 0)
    assert hashlib.sha256(exp.db.path.read_bytes()).hexdigest() == before
    t = json.loads((tmp_path / "memory" / "truth.json").read_text())
    with VisualExperience.open(tmp_path / "memory" / "memory.sqlite", read_only=True) as learnt:
        assert learnt.db.schema_version == 3 and len(learnt) == r["views_end"] == len(t["view_base_pose"])
        assert all(v not in learnt for v in p["evicted"])
        stats = learnt.view_stats()
        assert sum(s_["retrieved"] for s_ in stats.values()) >= 1
        assert sum(s_["origin"] == "learnt" for s_ in stats.values()) == r["learnt_views"]


@pytest.mark.slow
def test_the_thesis_servo_retrieves_by_kpca_and_servos_by_the_image_homography(line_world):
    """``servo="thesis"``: the retrieval asks the KPCA model, and the final
    approach measures the goal by the image homography to the goal view in
    every period; from 0.9 m behind the goal it arrives within the Table 4.1
    tolerance (100 mm, 10 degrees)."""
    from visnav.navigation import NavigationConfig
    from visnav.navigation.view_servo import HomographyGoal
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    goal = fronts[-1]
    g = truth[goal]
    world.reset((g[0] - 0.9, g[1] + 0.1, g[2] + 0.2))
    oracle = Oracle(world)
    localizer = Localizer(exp)
    methods = []
    ask = localizer.localize
    localizer.localize = lambda image, method=None: methods.append(method) or ask(image, method)
    nav = Navigator(SimRobot(world, 11), exp, NavigationConfig(servo="thesis"), localizer=localizer)
    homography = HomographyGoal.measure
    counted = []
    try:
        HomographyGoal.measure = lambda self, frame, goal_hint=None: (counted.append(1), homography(self, frame, goal_hint))[1]
        res = nav.navigate(goal)
    finally:
        HomographyGoal.measure = homography
    assert methods and set(methods) == {"kpca"}
    assert res.reached, res.reason
    assert len(counted) >= res.feedback_iterations > 5  # every feedback period measured the homography
    t, r = _score(oracle, truth, goal)
    assert t < 0.1 and r < 10.0, (t, r)


def test_the_navigators_servo_mode_is_checked():
    from visnav.navigation import NavigationConfig

    with pytest.raises(InvalidInputError, match="servo must be"):
        NavigationConfig(servo="wall").validate()
    with pytest.raises(InvalidInputError, match="thesis_retrieval"):
        NavigationConfig(servo="thesis", thesis_retrieval="surf").validate()


def test_gric_judges_a_goal_views_scene_from_the_stored_views_around_it(line_world):
    """:func:`goal_scene_model`: the front view of the middle place, against
    the front views of the places before and after it on the line (1.4 m
    away, looking the same way), gets GRIC's verdict on each pair; a radius
    that holds no stored view gives no verdict."""
    from visnav.experiments.eval_navigation import goal_scene_model
    from visnav.localization import Localizer

    _, exp, _, fronts = line_world
    loc = Localizer(exp)
    m = goal_scene_model(exp, loc, fronts[1], radius_m=(1.0, 1.6))
    assert m["pairs"] == 2 and m["essential"] + m["homography"] >= 1 and m["model"] in ("essential", "homography")
    none = goal_scene_model(exp, loc, fronts[1], radius_m=(5.0, 6.0))
    assert none == {"pairs": 0, "essential": 0, "homography": 0, "model": None}


def test_the_learner_refuses_frames_it_cannot_read_and_changes_nothing(line_world, tmp_path):
    """A frame of the wrong size or dtype, or a pose that is not finite: a
    typed error, and the store's bytes as they were."""
    import hashlib
    from dataclasses import replace as dc_replace

    from visnav.learning import LearningConfig, SelectiveLearner
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    with VisualExperience.open(exp.db.path, read_only=True) as ro:
        ro.db.copy_to(tmp_path / "memory.sqlite")
    world.place_robot(truth[fronts[1]], 0.0)
    frame = SimRobot(world, 3).capture()
    pose = np.asarray(exp.info(fronts[1])["odom_pose"], float)
    before = hashlib.sha256((tmp_path / "memory.sqlite").read_bytes()).hexdigest()
    mem = VisualExperience.open(tmp_path / "memory.sqlite")
    learner = SelectiveLearner(mem, config=LearningConfig(min_interval_s=0.0))
    bad = [(dc_replace(frame, image=frame.image[:100]), pose), (dc_replace(frame, image=frame.image.astype(float)), pose),
           (frame, np.array([np.nan, 0.0, 0.0]))]
    for f, p in bad:
        with pytest.raises(InvalidInputError):
            learner.observe(f, p)
    learner.flush()
    mem.close()
    assert hashlib.sha256((tmp_path / "memory.sqlite").read_bytes()).hexdigest() == before


@pytest.mark.slow
def test_a_pass_of_foreign_frames_changes_no_view_and_no_answer(line_world, tmp_path):
    """Learning never makes the memory unusable: a whole pass of frames from
    another world (a corridor), each with a pose on the line, registers on
    no stored floor, so nothing is learnt or counted, the store's bytes stay
    as they were, and the memory answers frames of its own world as before."""
    import hashlib

    from visnav.learning import LearningConfig, SelectiveLearner
    from visnav.localization import Localizer
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    world, exp, truth, fronts = line_world
    with VisualExperience.open(exp.db.path, read_only=True) as ro:
        ro.db.copy_to(tmp_path / "memory.sqlite")
    world_from_M = compose(truth[fronts[0]], inverse(np.asarray(exp.info(fronts[0])["odom_pose"], float)))
    poses_M = [compose(np.asarray(exp.info(f)["odom_pose"], float), [dx, dy, dth])
               for f in fronts for dx, dy, dth in ((0.0, 0.0, 0.0), (0.3, 0.2, 0.3))]

    def frames(w):
        out = []
        for p in poses_M:
            w.place_robot(compose(world_from_M, p), 0.0)
            out.append(SimRobot(w, 9).capture())
        return out

    own = frames(world)
    before_answers = [Localizer(exp).localize(f.image).view_id for f in own]
    before = hashlib.sha256((tmp_path / "memory.sqlite").read_bytes()).hexdigest()
    mem = VisualExperience.open(tmp_path / "memory.sqlite")
    learner = SelectiveLearner(mem, config=LearningConfig(min_interval_s=0.0, min_similarity=0.99))
    with SimWorld("corridor", 3) as other:
        decisions = [learner.observe(f, p).action for f, p in zip(frames(other), poses_M)]
    learner.settle()
    assert set(decisions) == {"unverified"}, decisions  # nothing learnt, nothing counted
    assert [Localizer(mem).localize(f.image).view_id for f in own] == before_answers
    mem.close()
    assert hashlib.sha256((tmp_path / "memory.sqlite").read_bytes()).hexdigest() == before


def test_the_time_limit_grows_with_the_length_of_the_plan(line_world):
    """A mission's limit is max_time_s, or time_per_m_s for every metre of
    its plan where that is more: with 1 s alone it stops on the limit, with
    1 s plus 100 s/m it has the time to reach the goal."""
    from dataclasses import replace

    from visnav.navigation import NavigationConfig
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    results = {}
    for per_m in (0.0, 100.0):
        world.reset(START)
        nav = Navigator(SimRobot(world, 3), exp, replace(NavigationConfig(), max_time_s=1.0, time_per_m_s=per_m))
        results[per_m] = nav.navigate(fronts[-1])
    length = nav.plan_length_m(results[100.0].plan)
    assert length == pytest.approx(sum(min(d["length_m"] for d in exp.graph.get_edge_data(u, v).values())
                                       for u, v in zip(results[100.0].plan, results[100.0].plan[1:])))
    assert length > 0.5
    # (the limit is checked between steps: the first localization, a look around, comes before the first check)
    assert results[0.0].reason == "time limit" and results[0.0].time_s < results[100.0].time_s / 3
    assert results[100.0].reached, results[100.0].reason
    assert 1.0 < results[100.0].time_s < 100.0 * length
    with pytest.raises(InvalidInputError, match="time_per_m_s"):
        replace(NavigationConfig(), time_per_m_s=-1.0).validate()


def _floor_map_of(world, world_from_M, half_m=(4.5, 3.0), res=0.05):
    """The world's free floor as a :class:`FloorMap` in the memory frame M (what an explorer would have
    stored), over x in [-1, 2 half_m[0] - 1] and y in [-half_m[1], half_m[1]] of M."""
    from visnav.memory.experience import FLOOR_FREE, FLOOR_OBSTACLE, FloorMap

    free = world.spec.free_mask()
    rows, cols = int(2 * half_m[1] / res), int(2 * half_m[0] / res)
    origin = (-1.0, -half_m[1])
    ys, xs = np.mgrid[0:rows, 0:cols]
    pts = np.column_stack([origin[0] + (xs.ravel() + 0.5) * res, origin[1] + (ys.ravel() + 0.5) * res])
    c, s = math.cos(world_from_M[2]), math.sin(world_from_M[2])
    wx = world_from_M[0] + c * pts[:, 0] - s * pts[:, 1]
    wy = world_from_M[1] + s * pts[:, 0] + c * pts[:, 1]
    r, k = world.spec.world_to_cell(wx, wy)
    inside = (r >= 0) & (k >= 0) & (r < free.shape[0]) & (k < free.shape[1])
    ok = np.zeros(len(pts), bool)
    ok[inside] = free[r[inside], k[inside]]
    state = np.where(ok, FLOOR_FREE, FLOOR_OBSTACLE).astype(np.uint8).reshape(rows, cols)
    return FloorMap(state, origin, res)


@pytest.mark.slow
def test_the_wander_learns_views_where_the_memory_had_none_each_measured_on_the_floor(line_world, tmp_path):
    """After a fix at the middle place of the line memory (front and rear
    views only), the wander drives to camera poses no view covers and the
    learner adds the frames it re-fixes there: no collision, every learnt
    view's stored pose within 8 cm and 3 degrees of the true one (it was
    measured by floor registration), and taken where no earlier view's true
    camera lay within the coverage tolerance (less a margin for the
    estimate's error)."""
    from visnav.experiments.common import TruthRecorder
    from visnav.learning import LearningConfig, SelectiveLearner
    from visnav.navigation import WanderConfig, Wanderer
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot

    world, exp, truth, fronts = line_world
    with VisualExperience.open(exp.db.path, read_only=True) as ro:
        ro.db.copy_to(tmp_path / "memory.sqlite")
    world_from_M = compose(truth[fronts[0]], inverse(np.asarray(exp.info(fronts[0])["odom_pose"], float)))
    mem = VisualExperience.open(tmp_path / "memory.sqlite")
    mem.put_floor_map(_floor_map_of(world, world_from_M))
    fwd = mem.camera_forward_m
    cams = {v: compose(truth[v], [fwd, 0.0, mem.info(v)["pan_rad"]]) for v in mem.view_ids}
    world.reset(tuple(truth[fronts[1]]))
    oracle = Oracle(world)
    robot = TruthRecorder(SimRobot(world, 11), oracle)
    loc = Localizer(mem)
    nav = Navigator(robot, mem, localizer=loc)
    nav.localize()
    learner = SelectiveLearner(mem, loc, LearningConfig(min_interval_s=0.0), forward_m=fwd)
    learnt = []

    def on_frame(frame, fix):
        d = learner.observe(frame, fix.pose_M, fix.view_id)
        if d.learnt and d.action == "learnt-added":
            rec = robot.captures[(round(frame.timestamp_s, 6), round(frame.pan_rad, 3))]
            learnt.append((d.view_id, np.asarray(rec["base"], float), np.asarray(rec["camera"], float)))
        return d.learnt

    n0 = len(mem)
    res = Wanderer(nav, WanderConfig(targets=6), on_frame=on_frame).wander()
    assert res.visited >= 1 and not robot.bumps
    assert len(learnt) >= 1 and len(mem) == n0 + len(learnt)
    for vid, base, cam in learnt:
        stored = compose(world_from_M, np.asarray(mem.info(vid)["odom_pose"], float))
        err = relative(base, stored)
        assert math.hypot(err[0], err[1]) < 0.08 and abs(math.degrees(err[2])) < 3.0, (vid, err)
        V = np.array(list(cams.values()))
        d = np.linalg.norm(V[:, :2] - cam[:2], axis=1)
        dpsi = np.degrees(np.abs((V[:, 2] - cam[2] + np.pi) % (2 * np.pi) - np.pi))
        assert not ((d < 0.4) & (dpsi < 24.0)).any(), (vid, d.min(), dpsi.min())
        cams[vid] = cam
    mem.close()


@pytest.mark.slow
def test_with_furniture_across_the_only_way_the_robot_detours_over_the_floor_map(line_world, tmp_path):
    """A memory of three places in a V (P0 -> P1 -> P2, no edge P0 - P2;
    four views a place, the head turned a quarter each time) with the
    explorer's floor map, and a row of boxes between P0 and P1 (across both
    edges): the robot finds the way blocked, plans a straight detour over
    the map from P0 to P2 (on P0's side of the boxes) and arrives at P2's
    view without a collision. (One sonar detour a way, not ten: the robot
    is still by P0 when it finds the way blocked and plans again.)"""
    from visnav.experiments.common import TruthRecorder
    from visnav.sim.config import WorldOptions
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    world = line_world[0]
    places = [(1.1, 0.8, 0.0), (2.6, 0.8, 0.0), (1.1, 2.6, math.pi / 2)]  # base poses (world = memory frame)
    m = SimRobot(world, 0).camera_mount
    mem = VisualExperience.create(tmp_path / "memory.sqlite", SimRobot(world, 0).intrinsics, camera_height_m=m.height_m,
                                  camera_tilt_rad=m.tilt_rad, camera_forward_m=m.forward_m)
    fronts = []
    for k, pose in enumerate(places):
        ids = []
        for facing, pan in (("front", 0.0), ("side", math.pi / 2), ("rear", math.pi), ("side", -math.pi / 2)):
            world.place_robot(pose, pan, m.tilt_rad)
            ids.append(mem.add_view(world.render("head"), list(pose), pan_rad=pan, tilt_rad=m.tilt_rad, place=k,
                                    facing=facing))
        for a, b in zip(ids, ids[1:]):
            mem.add_edge(a, b, [0.0, 0.0, 0.0], length_m=0.0, kind="turn")
        if fronts:
            mem.add_edge(fronts[-1], ids[0])
        fronts.append(ids[0])
    mem.put_floor_map(_floor_map_of(world, np.zeros(3)))
    # 0.55 m boxes from the wall at y = 0 to y = 2.78: the sonar detours cannot get round them to P1
    boxes = tuple((1.85, y) for y in (0.3, 0.85, 1.4, 1.95, 2.5))
    with SimWorld("lab-open", 0, WorldOptions(blockers=boxes)) as blocked:
        blocked.reset(places[0])
        oracle = Oracle(blocked)
        robot = TruthRecorder(SimRobot(blocked, 5), oracle)
        res = Navigator(robot, mem, NavigationConfig(max_avoidances=1)).navigate(fronts[2])
        err = relative(np.array(places[2]), oracle.robot_pose())
    assert res.reached, res.reason
    assert res.blocked_edges and {0, 2} in [{mem.info(v)["place"] for v in d} for d in res.detours], res.detours
    assert math.hypot(err[0], err[1]) < 0.1 and abs(math.degrees(err[2])) < 10.0
    assert not robot.bumps
    assert not any(d.get("kind") == "detour" for _, _, d in mem.graph.edges(data=True))  # the memory is as it was
    mem.close()
