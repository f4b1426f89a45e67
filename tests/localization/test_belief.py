"""The place belief of a driving robot (visnav.localization.belief): a fix
centres it, odometry carries it, frames weigh it, a kidnap can leave it."""

import math

import numpy as np
import pytest

from visnav.appearance.retrieval import Ranking
from visnav.errors import InvalidInputError
from visnav.geometry.pose import compose
from visnav.localization import PlaceBelief, PlaceBeliefConfig

#: views every 0.5 m along a corridor (y = 0) facing +x, and their rear views facing -x
XS = np.arange(0.0, 10.01, 0.5)
POSES = np.r_[np.c_[XS, np.zeros_like(XS), np.zeros_like(XS)], np.c_[XS, np.zeros_like(XS), np.full_like(XS, math.pi)]]
IDS = list(range(100, 100 + len(POSES)))


def _flat(ids):
    """A ranking with no opinion (every view alike)."""
    return Ranking(np.array(ids), np.full(len(ids), 0.5))


def test_a_fix_centres_the_belief_and_odometry_carries_it_along_the_views():
    b = PlaceBelief(IDS, POSES)
    assert not b.informed and np.allclose(b.belief, 1 / len(IDS))
    odom = np.array([5.0, -2.0, 1.0])  # the robot's odometry frame is anywhere
    b.fix(np.array([1.0, 0.0, 0.0]), odom)
    assert b.informed and b.candidates(1) == [IDS[2]]  # the front view at x = 1
    # drive 3 m forward (in the camera's own frame), seeing nothing useful: the belief follows to x = 4
    b.observe(_flat(IDS), compose(odom, np.array([3.0, 0.0, 0.0])))
    top = b.candidates(3)
    assert IDS[8] in top and all(abs(POSES[IDS.index(v), 0] - 4.0) <= 0.5 for v in top)
    assert all(abs(POSES[IDS.index(v), 2]) < 1e-9 for v in top)  # still facing +x: the front views
    # turned around on the spot: the rear views at x = 4
    b.observe(_flat(IDS), compose(odom, np.array([3.0, 0.0, math.pi])))
    assert b.candidates(1)[0] == IDS[len(XS) + 8]


def test_frames_weigh_the_belief_and_a_kidnap_is_found_again():
    b = PlaceBelief(IDS, POSES, PlaceBeliefConfig(jump=0.05))
    b.fix(np.array([1.0, 0.0, 0.0]), np.zeros(3))
    # carried to x = 8 unknown to odometry (which says it stood still); every frame retrieves x = 8
    seen = Ranking(np.array([IDS[16], IDS[15], IDS[17], IDS[3]]), np.array([0.9, 0.7, 0.7, 0.3]))
    tops = [b.observe(seen, np.zeros(3)) for _ in range(4)]
    assert b.candidates(1) == [IDS[16]]
    assert tops[0][IDS.index(IDS[16])] < tops[-1][IDS.index(IDS[16])]  # the evidence builds up
    # views a ranking names that the belief does not hold (added since) are ignored
    b.observe(Ranking(np.array([999, IDS[16]]), np.array([0.9, 0.8])), np.zeros(3))
    assert b.candidates(2, exclude=[IDS[16]])[0] != IDS[16]


def test_of_memory_reads_the_views_camera_poses_and_bad_input_is_refused():
    class _Memory:
        view_ids = IDS[:3]

        def camera_ground_pose(self, v):
            return POSES[IDS.index(v)]

    b = PlaceBelief.of_memory(_Memory())
    assert b.view_ids == IDS[:3] and np.allclose(b.filter.P, POSES[:3])
    with pytest.raises(InvalidInputError):
        PlaceBelief(IDS, POSES[:-1])
    with pytest.raises(InvalidInputError):
        PlaceBeliefConfig(jump=0.0).validate()
    with pytest.raises(InvalidInputError):
        PlaceBeliefConfig(candidates=-1).validate()
    with pytest.raises(InvalidInputError):
        b.observe(_flat(IDS[:3]), np.array([np.nan, 0.0, 0.0]))
    b.reset()
    assert not b.informed
