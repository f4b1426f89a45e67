"""Detours over the floor map when the edges found blocked cut the goal off (no simulator)."""

import networkx as nx
import numpy as np
import pytest

from visnav.errors import NoPathError
from visnav.memory.experience import FLOOR_FREE, FLOOR_OBSTACLE, FloorMap
from visnav.navigation.navigator import NavigationConfig, Navigator

# two rows of places, y = 0 and y = 1.5, joined only at x = 2 (a bridge)
POSES = {0: (0.0, 0.0), 1: (1.0, 0.0), 2: (2.0, 0.0), 3: (2.0, 1.5), 4: (1.0, 1.5), 5: (0.0, 1.5)}
CHAIN = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5)]


class _Memory:
    """What the planner reads of a memory: views with places and poses, the graph, the floor map."""

    def __init__(self, fmap):
        self._map = fmap
        self.graph = nx.MultiGraph()
        for v, xy in POSES.items():
            self.graph.add_node(v, place=v)
        for a, b in CHAIN:
            L = float(np.hypot(*np.subtract(POSES[a], POSES[b])))
            self.graph.add_edge(a, b, a=a, b=b, length_m=L, time_s=L / 0.3, rel_pose=np.zeros(3), kind="explored")

    def info(self, v):
        return {"place": v, "odom_pose": [*POSES[v], 0.0]}

    def odometry_pose(self, v):  # the frame the floor map was built in: here the same as the stored poses
        return np.array([*POSES[v], 0.0])

    def floor_map(self):
        return self._map


class _Robot:
    max_speed = (0.3, 1.0)


class _Nav(Navigator):
    """A navigator's planner over :class:`_Memory`, without a robot's camera or a localizer."""

    def __init__(self, fmap, **cfg):
        self.cfg = NavigationConfig(**cfg)
        self.exp, self.robot, self.say = _Memory(fmap), _Robot(), None
        self._blocked, self._blocked_at, self._detours, self._floor = set(), [], [], None


def _room(wall_to_x=None) -> FloorMap:
    """5 m x 4 m of free floor (5 cm cells) from (-1, -1), walled round; a wall along y = 0.75 from
    the left to ``wall_to_x``."""
    state = np.full((80, 100), FLOOR_FREE, np.uint8)
    state[[0, -1], :] = state[:, [0, -1]] = FLOOR_OBSTACLE
    if wall_to_x is not None:
        state[int(1.75 / 0.05), : int((wall_to_x + 1.0) / 0.05)] = FLOOR_OBSTACLE
    return FloorMap(state, (-1.0, -1.0), 0.05)


def test_with_the_bridge_blocked_the_plan_takes_the_cheapest_clear_detour_away_from_the_obstacle():
    nav = _Nav(_room(wall_to_x=0.5))
    assert nav.plan(0, 5)[0] == [0, 1, 2, 3, 4, 5]
    nav._blocked.add(frozenset((2, 3)))
    nav._blocked_at.append(np.array([2.0, 0.75]))
    views, checkpoints = nav.plan(0, 5)
    # (0, 0)-(0, 1.5) and the diagonals through x = 0.5 cross the wall; those from place 2 pass by the
    # obstacle: the way round is along x = 1
    assert views == [0, 1, 4, 5] and checkpoints == [1, 4, 5]
    assert [frozenset((e["a"], e["b"])) for e in nav._detours][0] == frozenset((1, 4))
    for e in nav._detours:
        assert e["kind"] == "detour" and e["length_m"] <= nav.cfg.detour_radius_m
        assert frozenset((e["a"], e["b"])) != frozenset((2, 3))
    assert len(nav._detours) <= nav.cfg.detour_edges
    assert not any(d.get("kind") == "detour" for _, _, d in nav.exp.graph.edges(data=True))  # memory unchanged
    assert nav.plan_length_m(views) == pytest.approx(1.0 + 1.5 + 1.0)
    # the 1.5 m detour (longer than approach_m, no recorded route) gets points at most 0.6 m apart
    assert [p.tolist() for p, _ in nav.waypoints(views, checkpoints)] == [[1.0, 0.0], [1.0, 0.5], [1.0, 1.0],
                                                                            [1.0, 1.5], [0.0, 1.5]]


def test_no_detour_without_free_floor_a_floor_map_or_with_detours_off():
    walled = _room(wall_to_x=4.0)  # the wall runs across the whole room
    for nav in (_Nav(walled), _Nav(None), _Nav(_room(), detour_edges=0)):
        nav._blocked.add(frozenset((2, 3)))
        with pytest.raises(NoPathError, match="blocked"):
            nav.plan(0, 5)
        assert nav._detours == []


def test_a_detour_found_blocked_is_left_out_with_those_passing_its_obstacle():
    nav = _Nav(_room(wall_to_x=0.5), detour_avoid_m=0.3)
    nav._blocked.add(frozenset((2, 3)))
    nav._blocked_at.append(np.array([2.0, 0.75]))
    nav.plan(0, 5)
    assert len(nav._detours) == nav.cfg.detour_edges  # (1, 4), (1, 3), and the two long diagonals
    nav._blocked.add(frozenset((1, 4)))
    nav._blocked_at.append(np.array([1.0, 1.2]))
    views, _ = nav.plan(0, 5)
    assert views[0] == 0 and views[-1] == 5
    steps = {frozenset(p) for p in zip(views, views[1:])}
    assert not steps & nav._blocked
    for a, b in zip(views, views[1:]):
        if frozenset((a, b)) not in {frozenset(e) for e in CHAIN}:  # a detour: clear of both obstacles
            assert not nav._passes_obstacle(a, b)


def test_other_edges_past_the_obstacle_are_left_out_but_at_the_goal():
    nav = _Nav(_room())
    g = nav.exp.graph
    g.add_edge(2, 4, a=2, b=4, length_m=1.8, time_s=6.0, rel_pose=np.zeros(3), kind="explored")  # 0.42 m by it
    g.add_edge(0, 5, a=0, b=5, length_m=1.5, time_s=5.0, rel_pose=np.zeros(3), kind="explored")  # 2 m from it
    nav._blocked.add(frozenset((2, 3)))
    nav._blocked_at.append(np.array([2.0, 0.75]))
    assert nav._cut(0, 5, g) == {frozenset((2, 3)), frozenset((2, 4))}
    assert nav._cut(0, 4, g) == {frozenset((2, 3))}  # an obstacle by the goal's place is the end game's to judge
    assert nav._cut(2, 5, g) == {frozenset((2, 3))}  # nor are the other ways from where the robot stands
    assert nav.plan(1, 4)[0] == [1, 2, 4] and nav.plan(1, 5)[0] == [1, 0, 5]


def test_with_no_detour_the_plan_tries_the_edges_near_the_obstacle_that_were_not_found_blocked():
    nav = _Nav(_room(wall_to_x=4.0))  # a wall across the room: no detour over the floor
    g = nav.exp.graph
    g.add_edge(2, 4, a=2, b=4, length_m=1.8, time_s=6.0, rel_pose=np.zeros(3), kind="explored")  # 0.42 m by it
    nav._blocked.add(frozenset((2, 3)))
    nav._blocked_at.append(np.array([2.0, 0.75]))
    assert frozenset((2, 4)) in nav._cut(0, 5, g)
    assert nav.plan(0, 5)[0] == [0, 1, 2, 4, 5] and nav._detours == []
    nav._blocked.add(frozenset((2, 4)))  # that one blocked too: no way left
    with pytest.raises(NoPathError):
        nav.plan(0, 5)
