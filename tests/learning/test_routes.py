"""Shortcuts learnt through the explorer's floor map (visnav.learning.routes)."""

import cv2
import numpy as np
import pytest
from skimage import data

from visnav.errors import InvalidInputError
from visnav.exploration.grid import FREE, OBSTACLE, UNKNOWN
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.learning.routes import SHORTCUT, RouteLearner, RouteLearningConfig
from visnav.memory.experience import FLOOR_FREE, FLOOR_OBSTACLE, FLOOR_UNKNOWN, FloorMap, VisualExperience
from visnav.planning import view_path

K = intrinsics_from_hfov(320, 240, np.radians(60))
RES = 0.05
ORIGIN = (-1.0, -1.0)
# a U: out along y = 0, up at x = 3, back along y = 2; places 0 and 6 are 2 m apart, 8 m by the graph
U = [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (0, 2)]


def _image(k):
    img = cv2.resize(data.astronaut(), (400, 300))
    return np.ascontiguousarray(np.roll(img, 37 * k, axis=1)[30:270, 40:360])


def _map(wall=False):
    state = np.full((100, 120), FLOOR_FREE, np.uint8)  # x -1..5, y -1..4
    if wall:  # a wall across x = 0 between the two arms
        c = int((0.0 - ORIGIN[0]) / RES)
        r0, r1 = int((0.8 - ORIGIN[1]) / RES), int((1.2 - ORIGIN[1]) / RES)
        state[r0:r1, max(0, c - 30):c + 30] = FLOOR_OBSTACLE
    return FloorMap(state, ORIGIN, RES)


def _memory(path, wall=False, floor_map=True):
    exp = VisualExperience.create(path, K)
    ids = [exp.add_view(_image(k), [float(x), float(y), 0.0], place=k) for k, (x, y) in enumerate(U)]
    for a, b in zip(ids[:-1], ids[1:]):
        exp.add_edge(a, b)
    if floor_map:
        exp.put_floor_map(_map(wall))
    return exp, ids


def test_the_floor_map_states_are_the_explorers():
    assert (FLOOR_UNKNOWN, FLOOR_FREE, FLOOR_OBSTACLE) == (UNKNOWN, FREE, OBSTACLE)


def test_a_shortcut_on_free_floor_is_learnt_used_and_kept(tmp_path):
    """After a mission through place 0, the learner joins it to place 6 (2 m
    away, 8 m by the graph) over free floor; the planner then takes it; a
    mission that arrived along it counts one use; all of it persists."""
    exp, ids = _memory(tmp_path / "m.sqlite")
    assert view_path(exp.graph, ids[0], ids[6]) == ids
    learner = RouteLearner(exp)
    up = learner.learn({"plan": ids[:2], "blocked_edges": [], "reached": True})
    assert len(up.added) >= 1
    assert view_path(exp.graph, ids[0], ids[6]) == [ids[0], ids[6]]
    (eid, a, b, info), = [s for s in learner.shortcuts() if {s[1], s[2]} == {ids[0], ids[6]}]
    assert info["uses"] == 0 and info["saving_m"] == pytest.approx(6.0)
    e = [d for _, _, k, d in exp.graph.edges(keys=True, data=True) if k == eid][0]
    assert e["kind"] == SHORTCUT and e["length_m"] == pytest.approx(2.0)
    learner.learn({"plan": [ids[0], ids[6]], "blocked_edges": [], "reached": True})
    assert [s[3]["uses"] for s in learner.shortcuts() if s[0] == eid] == [1]
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as again:
        assert view_path(again.graph, ids[0], ids[6]) == [ids[0], ids[6]]
        assert again.floor_map().state.shape == (100, 120)


def test_no_shortcut_through_a_wall_or_unseen_floor(tmp_path):
    """A wall on the map between the arms, or floor the explorer never saw
    there, keeps the graph as it was."""
    exp, ids = _memory(tmp_path / "m.sqlite", wall=True)
    learner = RouteLearner(exp)
    learner.learn({"plan": ids, "blocked_edges": [], "reached": True})
    assert all({a, b} != {ids[0], ids[6]} for _, a, b, _ in learner.shortcuts())
    assert not learner.segment_clear(U[0], U[6]) and learner.segment_clear(U[0], U[1])
    state = _map().state.copy()
    state[:, :20] = FLOOR_UNKNOWN  # x < 0: never seen
    exp.put_floor_map(FloorMap(state, ORIGIN, RES))
    assert not RouteLearner(exp).segment_clear((-0.5, 0.0), (-0.5, 2.0))
    exp.close()


def test_a_blocked_shortcut_is_forgotten_for_good(tmp_path):
    """The navigator found the shortcut blocked: the learner removes it and
    does not propose that pair again, also after the memory is reopened."""
    exp, ids = _memory(tmp_path / "m.sqlite")
    learner = RouteLearner(exp)
    learner.learn({"plan": [ids[0]], "blocked_edges": [], "reached": False})
    assert any({a, b} == {ids[0], ids[6]} for _, a, b, _ in learner.shortcuts())
    up = learner.learn({"plan": [ids[0], ids[6]], "blocked_edges": [[ids[0], ids[6]]], "reached": False})
    assert up.removed and all({a, b} != {ids[0], ids[6]} for _, a, b, _ in learner.shortcuts())
    exp.close()
    exp = VisualExperience.open(tmp_path / "m.sqlite")
    learner = RouteLearner(exp)
    learner.learn({"plan": ids, "blocked_edges": [], "reached": True})
    assert all({a, b} != {ids[0], ids[6]} for _, a, b, _ in learner.shortcuts())
    assert view_path(exp.graph, ids[0], ids[6])[-2] != ids[0]
    exp.close()


def test_shortcuts_per_place_are_bounded(tmp_path):
    exp, ids = _memory(tmp_path / "m.sqlite")
    learner = RouteLearner(exp, RouteLearningConfig(max_per_place=1, min_ratio=1.0, min_saving_m=0.0, radius_m=10))
    for _ in range(3):
        learner.learn({"plan": ids, "blocked_edges": [], "reached": True})
    per_place = {}
    for _, a, b, _ in learner.shortcuts():
        for v in (a, b):
            per_place[v] = per_place.get(v, 0) + 1
    assert learner.shortcuts() and max(per_place.values()) == 1
    exp.close()


def test_route_learning_refuses_what_it_cannot_use(tmp_path):
    """A read-only memory, one without a floor map, a bad config or a bad
    floor map: typed errors, nothing stored changes."""
    exp, ids = _memory(tmp_path / "m.sqlite", floor_map=False)
    with pytest.raises(InvalidInputError, match="floor map"):
        RouteLearner(exp)
    with pytest.raises(InvalidInputError):
        RouteLearner(exp, RouteLearningConfig(radius_m=0))
    for bad in (np.zeros((4, 4), np.float32), np.full((4, 4), 7, np.uint8), np.zeros(4, np.uint8)):
        with pytest.raises(InvalidInputError):
            exp.put_floor_map(FloorMap(bad, ORIGIN, RES))
    with pytest.raises(InvalidInputError):
        FloorMap(np.zeros((4, 4), np.uint8), ORIGIN, 0.0)
    assert exp.floor_map() is None
    exp.put_floor_map(_map())
    edges = len(exp.graph.edges)
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as ro:
        with pytest.raises(InvalidInputError, match="writable"):
            RouteLearner(ro)
        assert len(ro.graph.edges) == edges
    with VisualExperience.open(tmp_path / "m.sqlite") as rw:
        with pytest.raises(InvalidInputError):
            rw.remove_edge(10_000)
        with pytest.raises(InvalidInputError):
            rw.set_edge_info(10_000, {})
        assert len(rw.graph.edges) == edges


def _trace(points, step=0.05):
    """A trace (rows of t, x, y, theta, phase) along straight legs through ``points``, a sample every ``step`` m."""
    rows, t = [], 0.0
    for (x0, y0), (x1, y1) in zip(points[:-1], points[1:]):
        n = max(1, int(np.hypot(x1 - x0, y1 - y0) / step))
        for k in range(n):
            rows.append([t, x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n, 0.0, "feed-forward"])
            t += 0.1
    rows.append([t, *points[-1], 0.0, "feedback"])
    return rows


def test_a_shortcut_that_needed_a_detour_is_weighed_at_what_it_cost(tmp_path):
    """The robot drove the 2 m shortcut but had to go around something: the
    edge's length becomes the 5 m it drove (the planner still takes it
    against the 8 m way); after a 10 m detour the planner goes the old way.
    A mission that did not arrive changes nothing."""
    exp, ids = _memory(tmp_path / "m.sqlite")
    learner = RouteLearner(exp, RouteLearningConfig(radius_m=2.1))  # only places 0 and 6 are that close
    learner.learn({"plan": [ids[0]], "blocked_edges": [], "reached": False})
    plan = [ids[0], ids[6]]
    learner.learn({"plan": plan, "blocked_edges": [], "reached": False,
                   "trace": _trace([(0, 0), (1.5, 0), (1.5, 2), (0, 2)])})
    eid = next(s[0] for s in learner.shortcuts() if {s[1], s[2]} == set(plan))
    assert exp.graph.edges[ids[0], ids[6], eid]["length_m"] == pytest.approx(2.0)
    up = learner.learn({"plan": plan, "blocked_edges": [], "reached": True,
                        "trace": _trace([(0, 0), (1.5, 0), (1.5, 2), (0, 2)])})
    assert up.measured == [eid] and exp.graph.edges[ids[0], ids[6], eid]["length_m"] == pytest.approx(5.0, abs=0.06)
    assert view_path(exp.graph, ids[0], ids[6]) == plan
    learner.learn({"plan": plan, "blocked_edges": [], "reached": True,
                   "trace": _trace([(0, 0), (4, 0), (4, 2), (0, 2)])})
    assert exp.graph.edges[ids[0], ids[6], eid]["length_m"] == pytest.approx(10.0, abs=0.06)
    assert view_path(exp.graph, ids[0], ids[6]) == ids
    straight = learner.learn({"plan": ids, "blocked_edges": [], "reached": True, "trace": _trace(U)})
    assert eid not in straight.measured
    exp.close()


def test_a_mission_a_shortcut_made_longer_is_charged_to_it(tmp_path):
    """The shortcut was driven straight (2 m, no detour), but the robot then
    looped 3.4 m to park on the goal's heading: that extra is charged to the
    shortcut. Not after a mission that was relocalized on the way; not
    again after the same mission (its plan's length is what it drove now);
    after a mission that looped twice the shortcut costs more than the 8 m
    way, and the planner goes the old way."""
    exp, ids = _memory(tmp_path / "m.sqlite")
    learner = RouteLearner(exp, RouteLearningConfig(radius_m=2.1))
    learner.learn({"plan": [ids[0]], "blocked_edges": [], "reached": True})
    plan = [ids[0], ids[6]]
    eid = next(s[0] for s in learner.shortcuts() if {s[1], s[2]} == set(plan))
    looped = _trace([(0, 0), (0, 1), (0, 2), (0.6, 2.6), (0, 3.2), (-0.6, 2.6), (0, 2)])
    loop_m = 4 * np.hypot(0.6, 0.6)
    up = learner.learn({"plan": plan, "blocked_edges": [], "reached": True, "trace": looped, "relocalizations": 1})
    assert up.charged == [] and exp.graph.edges[ids[0], ids[6], eid]["length_m"] == pytest.approx(2.0)
    up = learner.learn({"plan": plan, "blocked_edges": [], "reached": True, "trace": looped})
    assert up.measured == [] and up.charged == [eid]
    assert exp.graph.edges[ids[0], ids[6], eid]["length_m"] == pytest.approx(2.0 + loop_m, abs=0.01)
    assert dict(exp.graph.edges[ids[0], ids[6], eid]["info"])["excess_m"] == pytest.approx(loop_m, abs=0.01)
    assert view_path(exp.graph, ids[0], ids[6]) == plan
    assert learner.learn({"plan": plan, "blocked_edges": [], "reached": True, "trace": looped}).charged == []
    twice = _trace([(0, 0), (0, 2)] + [(0.6, 2.6), (0, 3.2), (-0.6, 2.6), (0, 2)] * 2)
    # the odometry's count of the distance, where the navigator gives it, is what counts (the trace's jumps do not)
    assert learner.learn({"plan": plan, "blocked_edges": [], "reached": True, "trace": twice,
                          "path_length_m": 2.0 + loop_m}).charged == []
    assert learner.learn({"plan": plan, "blocked_edges": [], "reached": True, "trace": twice}).charged == [eid]
    assert view_path(exp.graph, ids[0], ids[6]) == ids
    exp.close()


def test_an_explored_edge_found_blocked_costs_more_and_stays(tmp_path):
    """Furniture moved onto an explored edge: the edge stays (it holds the
    chain together) but costs the penalty more each time it is found
    blocked, and the planner goes another way where there is one."""
    exp, ids = _memory(tmp_path / "m.sqlite", wall=True)  # no shortcut across the wall
    exp.add_edge(ids[2], ids[4], length_m=2.5)  # a second way around place 3
    learner = RouteLearner(exp, RouteLearningConfig(blocked_penalty_m=2.0))
    assert view_path(exp.graph, ids[2], ids[4]) == [ids[2], ids[3], ids[4]]
    up = learner.learn({"plan": ids[2:5], "blocked_edges": [[ids[2], ids[3]]], "reached": False})
    (eid,) = up.penalized
    e = exp.graph.edges[ids[2], ids[3], eid]
    assert e["length_m"] == pytest.approx(3.0) and e["info"]["blocked"] == 1
    assert view_path(exp.graph, ids[2], ids[4]) == [ids[2], ids[4]]
    learner.learn({"plan": ids[2:5], "blocked_edges": [[ids[3], ids[2]]], "reached": False})
    assert exp.graph.edges[ids[2], ids[3], eid]["length_m"] == pytest.approx(5.0)
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as again:
        assert again.graph.edges[ids[2], ids[3], eid]["info"]["blocked"] == 2
        assert again.graph.has_edge(ids[2], ids[3])  # kept: no edge is removed for being blocked once


def test_a_trace_that_missed_one_end_of_a_shortcut_measures_nothing(tmp_path):
    """The length driven between a shortcut's ends is read only from a trace
    that passed within 0.5 m of both: one that came near place 0 but ended
    a metre short of place 6 says nothing about the shortcut."""
    exp, ids = _memory(tmp_path / "m.sqlite")
    learner = RouteLearner(exp, RouteLearningConfig(radius_m=2.1))
    assert learner._driven_between(np.array(_trace([(0, 0), (1.5, 0), (1.5, 2), (0, 2)]))[:, 1:3].astype(float),
                                   ids[0], ids[6]) == pytest.approx(5.0, abs=0.06)
    short = np.array(_trace([(0, 0), (1.5, 0), (1.5, 1.0)]))[:, 1:3].astype(float)
    assert learner._driven_between(short, ids[0], ids[6]) is None
    exp.close()


def _frame(k, pose, pan_rad=0.0):
    from visnav.robot import Frame

    return Frame(_image(k), 1.0, np.asarray(pose, float), pan_rad, 0.0)


def test_a_driven_shortcut_becomes_a_chain_of_route_views(tmp_path):
    """The 2 m shortcut from place 0 to place 6 gets one route view at its
    middle, from the frame taken nearest (0, 1) whose camera faces along it
    (either way, whatever the base's heading); a frame facing across the
    shortcut or off its line is not taken. The chain
    replaces the shortcut, persists, and its view is marked "route"."""
    exp, ids = _memory(tmp_path / "m.sqlite")
    learner = RouteLearner(exp, RouteLearningConfig(radius_m=2.1))
    learner.learn({"plan": [ids[0]], "blocked_edges": [], "reached": True})
    (eid, *_), = learner.shortcuts()
    learner.observe(_frame(20, (0.0, 1.05, 0.0)), (0.0, 1.05, 0.0), tag="across")  # faces across the line
    learner.observe(_frame(21, (0.4, 1.0, 1.57)), (0.4, 1.0, 1.57), tag="off the line")
    learner.observe(_frame(22, (0.05, 0.8, 1.5)), (0.05, 0.8, 1.5), tag="near")
    # the base faces across, the head turns the camera along the line (the other way): the camera is what counts
    learner.observe(_frame(23, (0.02, 0.97, 0.0), pan_rad=-1.6), (0.02, 0.97, 0.0), tag="nearest")
    up = learner.learn({"plan": [ids[0], ids[6]], "blocked_edges": [], "reached": True})
    (vid, tag), = up.route_views
    assert tag == "nearest"
    assert up.chains == [[ids[0], vid, ids[6]]]
    assert view_path(exp.graph, ids[0], ids[6]) == [ids[0], vid, ids[6]]
    assert not exp.graph.has_edge(ids[0], ids[6])
    assert all(s[3].get("route") and s[3]["uses"] == 1 for s in learner.shortcuts())
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite", read_only=True) as again:
        assert again.db.view_stats()[vid]["origin"] == "route"
        assert view_path(again.graph, ids[0], ids[6]) == [ids[0], vid, ids[6]]
        assert np.allclose(again.info(vid)["odom_pose"], (0.02, 0.97, 0.0)) and again.info(vid)["pan_rad"] == -1.6


def test_route_views_keep_to_the_budget_and_reuse_stored_views(tmp_path):
    """With the budget at the explored views no route view is added (the
    shortcut stays as it is); with a stored view within view_reuse_m of the
    point facing along the line, the chain goes through it and adds nothing
    (a nearer one facing across the line is passed over); a mission that did
    not arrive adds nothing either."""
    for cfg, expect in ((RouteLearningConfig(radius_m=2.1, view_budget=1.0), "none"),
                        (RouteLearningConfig(radius_m=2.1), "reuse")):
        exp, ids = _memory(tmp_path / f"{expect}.sqlite")
        if expect == "reuse":
            along = exp.add_view(_image(8), [0.3, 1.1, -1.5], place=7)  # 0.32 m from (0, 1), facing down the line
            exp.add_view(_image(9), [0.1, 0.95, 0.0], place=8)  # nearer, facing across
        stored = len(exp.view_ids)
        learner = RouteLearner(exp, cfg)
        learner.learn({"plan": [ids[0]], "blocked_edges": [], "reached": True})
        learner.observe(_frame(22, (0.0, 1.0, 1.57)), (0.0, 1.0, 1.57))
        assert learner.learn({"plan": [ids[0], ids[6]], "blocked_edges": [], "reached": False}).chains == []
        learner.observe(_frame(22, (0.0, 1.0, 1.57)), (0.0, 1.0, 1.57))
        up = learner.learn({"plan": [ids[0], ids[6]], "blocked_edges": [], "reached": True})
        assert up.route_views == [] and len(exp.view_ids) == stored
        if expect == "none":
            assert up.chains == [] and exp.graph.has_edge(ids[0], ids[6])
        else:
            assert up.chains == [[ids[0], along, ids[6]]]
        exp.close()


def test_a_detour_the_mission_drove_to_its_goal_is_kept_as_a_shortcut(tmp_path):
    """The navigator found the way 2 -> 3 blocked and detoured 2 -> 4 over
    the floor map: the memory keeps the detour (a shortcut of source
    "detour") once the mission arrives along it, and the next plan takes it
    at once; a detour off the final plan, or of a mission that did not
    arrive, is not kept."""
    exp, ids = _memory(tmp_path / "m.sqlite", wall=True)
    learner = RouteLearner(exp, RouteLearningConfig(radius_m=0.5))  # proposes nothing of its own here
    plan = [ids[1], ids[2], ids[4], ids[5]]
    up = learner.learn({"plan": plan, "blocked_edges": [[ids[2], ids[3]]], "reached": False,
                        "detours": [[ids[2], ids[4]]]})
    assert not up.adopted and not learner.shortcuts()
    up = learner.learn({"plan": plan, "blocked_edges": [[ids[2], ids[3]]], "reached": True,
                        "detours": [[ids[2], ids[4]], [ids[0], ids[6]]]})
    ((eid, a, b, info),) = learner.shortcuts()
    assert up.adopted == [eid] and {a, b} == {ids[2], ids[4]} and info["source"] == "detour"
    assert exp.graph.edges[a, b, eid]["length_m"] == pytest.approx(np.hypot(1.0, 1.0))
    assert view_path(exp.graph, ids[1], ids[5]) == plan
    again = learner.learn({"plan": plan, "blocked_edges": [], "reached": True, "detours": [[ids[4], ids[2]]]})
    assert not again.adopted and len(learner.shortcuts()) == 1  # one edge a pair of places
    exp.close()
