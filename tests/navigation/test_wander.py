"""The wander's choice of targets (no simulator): uncovered, reachable, most new coverage."""

import math

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.geometry.pose import poses_within
from visnav.memory.experience import FLOOR_FREE, FLOOR_OBSTACLE, FloorMap
from visnav.navigation.wander import WanderConfig, Wanderer


class _Mount:
    forward_m = 0.1
    tilt_rad = 0.26


class _Memory:
    def __init__(self, fmap):
        self._map = fmap

    def floor_map(self):
        return self._map


class _Nav:
    """What a Wanderer reads of a navigator before it drives."""

    def __init__(self, fmap):
        self.exp, self.mount = _Memory(fmap), _Mount()


def _room(wall_x=None) -> FloorMap:
    """4 m x 4 m of free floor around the origin (5 cm cells), walled round; a wall across at ``wall_x``."""
    state = np.full((80, 80), FLOOR_FREE, np.uint8)
    state[[0, -1], :] = state[:, [0, -1]] = FLOOR_OBSTACLE
    if wall_x is not None:
        state[:, int((wall_x + 2.0) / 0.05)] = FLOOR_OBSTACLE
    return FloorMap(state, (-2.0, -2.0), 0.05)


def test_candidates_keep_their_clearance_and_a_straight_way_from_the_robot():
    w = Wanderer(_Nav(_room(wall_x=0.8)), WanderConfig(radius_m=1.5, clearance_m=0.3, headings=4))
    C = w.candidates(np.zeros(3))
    assert len(C) and len(C) % 4 == 0
    base = C[:, :2] - 0.1 * np.column_stack([np.cos(C[:, 2]), np.sin(C[:, 2])])  # the camera is 0.1 m ahead
    assert np.linalg.norm(base, axis=1).max() <= 1.5 + 1e-9
    assert base[:, 0].max() <= 0.8 - 0.3 + 1e-9  # nothing behind (or within clearance of) the wall
    assert set(np.round(np.degrees(C[:, 2])).astype(int)) == {-180, -90, 0, 90}


def test_the_target_is_uncovered_reachable_and_covers_most():
    cfg = WanderConfig(covered_m=0.5, covered_deg=30.0, reach_m=0.7, reach_deg=36.0)
    w = Wanderer(_Nav(_room()), cfg)
    V = np.array([[0.0, 0.0, 0.0]])
    C = np.array([[0.3, 0.0, 0.0],  # covered by the view
                  [0.6, 0.0, 0.0],  # uncovered, within reach
                  [0.65, 0.0, 0.0],  # as well
                  [1.0, 0.0, 0.0], [1.12, 0.0, 0.0],  # uncovered, beyond reach
                  [0.0, 0.0, math.radians(90.0)]])  # uncovered (turned), out of reach by heading
    j = w.pick(C, V, np.zeros(3))
    assert j == 2  # 0.65 m covers 0.6, 0.65, 1.0 and 1.12 m; 0.6 m is 0.52 m from 1.12 m
    w._tried.append(C[1])  # a pose that gave nothing to learn: it and what lies within 0.1 m of it are left out
    assert w.pick(C, V, np.zeros(3)) is None
    w._tried[:] = [C[2] + [0.09, 0.0, 0.0]]  # 0.09 m from 0.65 m, 0.14 m from 0.6 m
    assert w.pick(C, V, np.zeros(3)) == 1
    assert w.pick(C[:1], V, np.zeros(3)) is None  # everything covered


def test_the_heading_wraps_and_bad_settings_are_refused():
    a = np.array([[0.0, 0.0, math.radians(179.0)]])
    b = np.array([[0.0, 0.0, math.radians(-179.0)]])
    assert poses_within(a, b, 0.1, 5.0)[0, 0] and not poses_within(a, b, 0.1, 1.0)[0, 0]
    with pytest.raises(InvalidInputError, match="reach"):
        WanderConfig(reach_m=0.3, covered_m=0.5).validate()
    with pytest.raises(InvalidInputError, match="floor map"):
        Wanderer(_Nav(None))
