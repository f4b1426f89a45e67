"""The simulated world: determinism, camera geometry, labels."""

import math
from dataclasses import replace

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.geometry.camera import project, transform_points
from visnav.robot import Robot
from visnav.sim import Oracle, SimRobot, SimWorld, WorldOptions, make_world
from visnav.sim.layouts import Box


@pytest.fixture(scope="module")
def world(gl_backend):
    w = SimWorld("lab-open", 1)
    yield w
    w.close()


def test_sim_robot_is_a_robot(world):
    assert isinstance(SimRobot(world, 0), Robot)


def test_same_layout_and_seed_identical_images(gl_backend):
    imgs = []
    for _ in range(2):
        w = SimWorld("corridor", 5, WorldOptions(moving_obstacle=True))
        r = SimRobot(w, 3)
        r.drive(0.2, 0.3, 1.0)
        imgs.append(r.capture().image)
        w.close()
    assert imgs[0].shape == (240, 320, 3) and imgs[0].dtype == np.uint8
    assert np.array_equal(imgs[0], imgs[1])
    w = SimWorld("corridor", 6)
    other = SimRobot(w, 3).capture().image
    w.close()
    assert not np.array_equal(imgs[0], other)


def test_lighting_switched_in_place_renders_as_a_world_built_with_it(gl_backend):
    w = SimWorld("lab-open", 2)
    pose = (*w.spec.start_pose[:2], 0.4)
    w.place_robot(pose, 0.0)
    normal = w.render("head")
    for preset in ("dim", "one-light-off", "normal"):
        ref = SimWorld("lab-open", 2, WorldOptions(lighting=preset))
        ref.place_robot(pose, 0.0)
        w.set_lighting(preset)
        assert w.spec == ref.spec and w.spec.options.lighting == preset
        img = w.render("head")
        assert np.array_equal(img, ref.render("head")), preset
        assert np.array_equal(img, normal) == (preset == "normal"), preset
        ref.close()
    with pytest.raises(InvalidInputError, match="lighting"):
        w.set_lighting("disco")
    assert w.spec.options.lighting == "normal"
    w.close()


def test_images_are_textured_not_flat(world):
    img = SimRobot(world, 0).capture().image
    grey = img.mean(axis=2)
    # a floor made of photographs has texture: the bottom rows vary
    assert grey[-40:].std() > 8.0


def test_known_point_projects_to_predicted_pixel(gl_backend):
    """A 2 cm cube at a known world point: the centroid of its pixels in the
    rendered segmentation is where the intrinsics and the oracle's camera pose
    project its centre (within 1 px), over seeded head angles and points."""
    spec = make_world("lab-open", 1)
    marker = Box("item/marker", (0.0, 0.0, -5.0), (0.01, 0.01, 0.01), 0.0, "rgba:1,0,0,1", "object")
    w = SimWorld(spec=replace(spec, decor=spec.decor + (marker,), _cache={}))
    bot, oracle = SimRobot(w, 0), Oracle(w)
    gid = w.mj.mj_name2id(w.model, w.mj.mjtObj.mjOBJ_GEOM, "item/marker")
    K = bot.intrinsics
    rng = np.random.default_rng(11)
    for trial in range(8):
        bot.set_pan_tilt(float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-0.2, 0.5)))
        # a point in the camera frame: somewhere in the image, 0.35-0.6 m deep
        z = float(rng.uniform(0.35, 0.6))
        u, v = rng.uniform(20, K.width - 20), rng.uniform(20, K.height - 20)
        p_cam = np.array([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z])
        p_world = transform_points(oracle.world_from_camera(), p_cam[None])[0]
        w.model.geom_pos[gid] = p_world
        w.mj.mj_forward(w.model, w.data)
        ids = w.render(segmentation=True)
        vs, us = np.nonzero(ids == gid)
        assert len(us) > 4, "marker not visible"
        uv = project(K, transform_points(oracle.camera_from_world(), p_world[None]))[0]
        centroid = np.array([us.mean(), vs.mean()])
        assert np.linalg.norm(centroid - uv) < 1.0, f"trial {trial}: centroid {centroid} vs projection {uv}"
    w.close()


def test_camera_height_and_tilt_are_as_configured(world):
    bot, oracle = SimRobot(world, 0), Oracle(world)
    T = oracle.world_from_camera()
    assert abs(T[2, 3] - bot.camera_mount.height_m) < 0.005
    z_axis = T[:3, 2]
    tilt = -math.asin(z_axis[2])
    assert abs(tilt - bot.camera_mount.tilt_rad) < math.radians(0.3)
    f = bot.capture()
    assert abs(f.tilt_rad - bot.camera_mount.tilt_rad) < math.radians(0.3)


def test_pixel_labels(world):
    oracle = Oracle(world)
    before = world.render("head")
    labels = oracle.pixel_labels()
    assert labels.shape == (240, 320)
    assert np.array_equal(world.render("head"), before)  # one renderer serves labels and colour
    # the camera looks 15 degrees down from 0.5 m: the bottom row is floor
    assert (labels[-1] == 0).mean() > 0.5
    assert set(np.unique(labels)) <= {0, 1, 2, 3}


def test_pan_tilt_limits_and_render_size(world):
    bot = SimRobot(world, 0)
    with pytest.raises(InvalidInputError):
        bot.set_pan_tilt(0.0, math.radians(80))
    with pytest.raises(InvalidInputError):
        world.render(width=5000, height=10)
    with pytest.raises(InvalidInputError):
        bot.drive(float("nan"), 0.0, 1.0)


def test_occupancy_grid_matches_the_world(world):
    oracle = Oracle(world)
    free, meta = oracle.occupancy_grid()
    assert meta["resolution_m"] == 0.05
    acc = oracle.accessible_grid()
    assert acc.sum() > 0.6 * free.sum()
    # every furniture box that reaches the floor blocks its centre cell
    for it in world.spec.items:
        for b in it.boxes:
            if b.zmin < 0.1 and min(b.half[:2]) > 0.05:
                r, c = world.spec.world_to_cell(b.center[0], b.center[1])
                assert not free[r, c], b.name


@pytest.mark.parametrize("yields", [True, False])
def test_walking_person_yields_to_a_robot_on_its_way(gl_backend, yields):
    """A pedestrian stops in front of a robot standing on its path (no
    contact); a blind one walks into it."""
    opts = WorldOptions(moving_obstacle=True, person_yields=yields)
    w = SimWorld("lab-open", 2, opts, rendering=False)
    (x0, y0), (x1, y1) = w.spec.person_path
    heading = math.atan2(y1 - y0, x1 - x0)
    w.reset((x0 + 0.45 * (x1 - x0), y0 + 0.45 * (y1 - y0), heading + math.pi / 2))
    oracle = Oracle(w)
    closest = np.inf
    for _ in range(int(8.0 / w.timestep / 10)):
        w.step(10)
        closest = min(closest, float(np.hypot(*(oracle.person_position() - oracle.robot_pose()[:2]))))
    reach = 0.2 + w.robot_config.base_radius_m
    if yields:
        assert closest > reach + 0.3
    else:
        assert closest < reach
    w.close()
