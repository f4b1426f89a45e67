import math

import numpy as np
import pytest

from conftest import assert_pose_close
from visnav.errors import InvalidInputError
from visnav.geometry.pose import relative
from visnav.vision.birdseye import BirdsEye, BirdsEyeConfig, FloorMatcher, rigid_2d


def test_rigid_2d_recovers_a_known_motion():
    rng = np.random.default_rng(0)
    src = rng.uniform(-2, 2, (40, 2))
    th, t = 0.7, np.array([0.3, -1.2])
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    dst = src @ R.T + t + rng.normal(0, 1e-4, src.shape)
    R2, t2 = rigid_2d(src, dst)
    assert np.linalg.det(R2) == pytest.approx(1.0)
    assert math.atan2(R2[1, 0], R2[0, 0]) == pytest.approx(th, abs=1e-4)
    assert np.allclose(t2, t, atol=1e-4)


def test_top_view_maps_pixels_to_the_floor_points_of_the_ground_model():
    from visnav.geometry.camera import intrinsics_from_hfov
    from visnav.geometry.ground import floor_points

    K = intrinsics_from_hfov(320, 240, math.radians(60))
    be = BirdsEye(K.K, 320, 240, 0.5, math.radians(15))
    px = np.array([[160.0, 230.0], [30.0, 200.0], [300.0, 180.0]])
    g, ok = floor_points(px, K.K, 0.5, math.radians(15))
    assert ok.all()
    top = (be.H @ np.column_stack([px, np.ones(3)]).T).T
    top = top[:, :2] / top[:, 2:]
    assert np.allclose(be.to_ground(top), g, atol=1e-6)
    with pytest.raises(InvalidInputError):
        be.warp(np.zeros((100, 100, 3), np.uint8))
    with pytest.raises(InvalidInputError):
        BirdsEyeConfig(resolution_m=0.0).validate()


def test_floor_matcher_keeps_at_most_max_references_least_recently_used_first():
    """The reference cache is bounded: the least recently used reference is
    dropped, a dropped one is warped again from its image on its next use,
    and a recently used one stays."""
    from visnav.geometry.camera import intrinsics_from_hfov

    K = intrinsics_from_hfov(320, 240, math.radians(60))
    fm = FloorMatcher(BirdsEye(K.K, 320, 240, 0.5, math.radians(15)), max_references=2)
    rng = np.random.default_rng(0)
    images = {k: rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) for k in "abc"}
    loads = []

    def loader(k):
        return lambda: loads.append(k) or images[k]

    for k in "ab":
        fm.reference(k, loader(k))
    fm.reference("a", loader("a"))  # a is now the most recent: b goes first
    fm.reference("c", loader("c"))
    assert len(fm) == 2 and loads == ["a", "b", "c"]
    fm.reference("a", loader("a"))
    assert loads == ["a", "b", "c"]  # still cached
    fm.reference("b", loader("b"))
    assert loads == ["a", "b", "c", "b"]  # dropped, warped again
    fm.forget("b")
    assert len(fm) == 1
    with pytest.raises(InvalidInputError):
        FloorMatcher(fm.be, max_references=0)


@pytest.mark.parametrize("distance_m", [0.1, 0.5, 0.9])
def test_floor_registration_matches_the_true_relative_camera_pose(gl_backend, distance_m):
    """Registered against a reference view, a view from up to 0.9 m behind
    gives the true relative pose of the two cameras' ground frames."""
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    with SimWorld("lab-open", 0) as world:
        oracle, robot = Oracle(world), SimRobot(world, 0)
        K, m = robot.intrinsics, robot.camera_mount
        fm = FloorMatcher(BirdsEye(K.K, K.width, K.height, m.height_m, m.tilt_rad))
        ref_base = np.array([1.0, 0.5, 0.3])
        world.place_robot(ref_base)
        ref_cam = oracle.camera_pose_2d()
        ref = robot.capture().image
        rng = np.random.default_rng(int(distance_m * 10))
        for _ in range(3):
            a = ref_base[2] + math.pi + rng.uniform(-0.5, 0.5)
            pose = (ref_base[0] + distance_m * math.cos(a), ref_base[1] + distance_m * math.sin(a),
                    ref_base[2] + rng.uniform(-0.3, 0.3))
            world.place_robot(pose, pan_rad=rng.uniform(-0.2, 0.2))
            reg = fm.register("ref", ref, robot.capture().image)
            assert reg.ok, reg
            truth = relative(oracle.camera_pose_2d(), ref_cam)
            tol = 0.01 if distance_m < 0.6 else 0.03
            assert_pose_close(reg.pose, truth, pos_tol=tol, ang_tol=math.radians(0.5 if distance_m < 0.6 else 1.5))
            assert abs(reg.scale - 1.0) < 0.03


def test_a_view_of_a_blank_wall_does_not_register(gl_backend):
    """A view with no floor texture in common is refused, not guessed."""
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    with SimWorld("lab-open", 0) as world:
        robot = SimRobot(world, 0)
        K, m = robot.intrinsics, robot.camera_mount
        fm = FloorMatcher(BirdsEye(K.K, K.width, K.height, m.height_m, m.tilt_rad))
        world.place_robot((1.0, 0.5, 0.3))
        ref = robot.capture().image
        world.place_robot((1.0, 0.5, 0.3 + math.pi))  # looking the other way: no floor in common
        reg = fm.register("ref", ref, robot.capture().image)
        assert not reg.ok


def test_floor_check_searches_every_view_when_no_candidate_registers(gl_backend, tmp_path):
    """An appearance shortlist that misses the place: none of its first
    candidates' floors registers, so the floor check registers the query on
    the other stored views and answers with the view of the query's place, with
    its measured pose. Without that search the shortlist's first view stands."""
    import dataclasses

    from visnav.localization import Localization, Localizer
    from visnav.memory.experience import ExperienceConfig, VisualExperience
    from visnav.sim.oracle import Oracle
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    with SimWorld("lab-open", 0) as world:
        _oracle, robot = Oracle(world), SimRobot(world, 0)
        m = robot.camera_mount
        exp = VisualExperience.create(tmp_path / "m.sqlite", robot.intrinsics, ExperienceConfig(floor_candidates=2),
                                      camera_height_m=m.height_m, camera_tilt_rad=m.tilt_rad,
                                      camera_forward_m=m.forward_m)
        ids = []
        for pose in ((1.0, 0.5, 0.3), (1.0, 0.5, 0.3 + math.pi), (1.0, 0.5, 0.3 + math.pi / 2)):
            world.place_robot(pose)
            ids.append(exp.add_view(robot.capture().image, pose))
        world.place_robot((1.2, 0.55, 0.35))  # 0.2 m ahead of the first view, looking its way
        query = robot.capture().image
        shortlist = Localization(ids[1], 0.9, np.array([ids[1], ids[2], ids[0]]), np.array([0.9, 0.8, 0.1]), None,
                                 "hybrid")
        got = Localizer(exp).floor_check(query, shortlist)
        assert got.view_id == ids[0] and got.ground_pose is not None and got.floor_inliers >= 12
        assert np.hypot(*got.ground_pose[:2]) == pytest.approx(0.2, abs=0.05)
        narrow = Localizer(exp, dataclasses.replace(exp.config, floor_search_max=0))
        assert narrow.floor_check(query, shortlist).view_id == ids[1]
        exp.close()
