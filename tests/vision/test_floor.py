import math

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.exploration.grid import FREE, OBSTACLE, UNKNOWN, ExplorationMap
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.geometry.ground import floor_points, horizon_row
from visnav.vision.floor import TemplateFloor, connected_to_bottom, floor_boundary, floor_iou

K = intrinsics_from_hfov(320, 240, math.radians(60)).K
H, A = 0.5, math.radians(15)


def _scene(boundary_row=150, floor_rgb=(90, 110, 140), wall_rgb=(220, 210, 190), seed=0):
    rng = np.random.default_rng(seed)
    img = np.empty((240, 320, 3), np.float64)
    img[:] = wall_rgb
    img[boundary_row:] = floor_rgb
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_template_floor_finds_the_floor_and_survives_dimming():
    img = _scene()
    truth = np.zeros((240, 320), bool)
    truth[150:] = True
    tf = TemplateFloor()
    tf.set_template(img)
    assert floor_iou(tf.segment(img), truth) > 0.85  # the 15-px window blurs the boundary by a few rows
    dim = (img * 0.55).astype(np.uint8)  # a global change of light
    assert floor_iou(tf.segment(dim), truth) > 0.85
    with pytest.raises(InvalidInputError, match="template"):
        TemplateFloor().segment(img)


def test_boundary_and_connectivity():
    m = np.zeros((240, 320), bool)
    m[150:] = True
    m[20:40, 10:30] = True  # floor-coloured patch not connected to the robot
    assert floor_iou(connected_to_bottom(m), np.pad(np.ones((90, 320), bool), ((150, 0), (0, 0)))) == 1.0
    cols, rows = floor_boundary(m, step=8)
    assert (rows == 150).all() and cols[0] == 4


def test_map_marks_free_floor_and_the_obstacle_at_the_right_distance():
    m = np.zeros((240, 320), bool)
    row = 180
    m[row:] = True
    emap = ExplorationMap()
    emap.integrate_view([0.0, 0.0, 0.0], 0.0, m, K, H, A, forward_m=0.0)
    st = emap.state()
    d = floor_points(np.array([[K[0, 2], row]]), K, H, A)[0][0, 0]
    r, c = emap.cell([[d * 0.5, 0.0]])
    assert st[r[0], c[0]] == FREE
    r, c = emap.cell([[d + 0.025, 0.0]])
    assert st[r[0], c[0]] == OBSTACLE
    r, c = emap.cell([[-1.0, 0.0]])  # behind the camera: not seen
    assert st[r[0], c[0]] == UNKNOWN
    # floor up to the horizon: open boundary, no obstacle marked
    m2 = np.zeros_like(m)
    m2[int(horizon_row(K, A)) + 2:] = True
    e2 = ExplorationMap()
    e2.integrate_view([0.0, 0.0, 0.0], 0.0, m2, K, H, A)
    assert (e2.state() == OBSTACLE).sum() == 0 and len(e2.frontier_clusters()) >= 1
