import numpy as np
import pytest
from scipy import ndimage

from visnav.errors import InvalidInputError, UnknownLayoutError
from visnav.sim import LAYOUTS, WorldOptions, make_world
from visnav.sim.layouts import GRID_RESOLUTION


@pytest.mark.parametrize("layout", LAYOUTS)
def test_same_layout_and_seed_same_world(layout):
    a, b = make_world(layout, 3), make_world(layout, 3)
    assert a.walls == b.walls and a.items == b.items and a.decor == b.decor
    assert a.start_pose == b.start_pose
    c = make_world(layout, 4)
    assert c.items != a.items


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("seed", range(4))
def test_worlds_are_rooms_of_the_stated_size_with_one_free_space(layout, seed):
    w = make_world(layout, seed)
    assert 30.0 <= w.floor_area_m2 <= 80.0
    assert len(w.items) >= 5
    free = w.free_mask()
    # obstacles grown by the robot radius (0.17 m): the start's free piece holds almost all free floor
    ok = ndimage.distance_transform_edt(free) * GRID_RESOLUTION > 0.17
    lab, _ = ndimage.label(ok, structure=np.ones((3, 3)))
    r, c = w.world_to_cell(*w.start_pose[:2])
    assert lab[r, c] > 0, "robot starts inside an obstacle"
    assert (lab == lab[r, c]).sum() >= 0.9 * ok.sum()
    # the start keeps room to turn
    dist = ndimage.distance_transform_edt(free) * GRID_RESOLUTION
    assert dist[r, c] > 0.4


def test_variants():
    base = make_world("lab-open", 2)
    moved = make_world("lab-open", 2, WorldOptions(scene_change=True))
    assert moved.walls == base.walls
    changed = [a.pose != b.pose for a, b in zip(base.items, moved.items)]
    assert any(changed) and not all(changed)
    person = make_world("lab-open", 2, WorldOptions(moving_obstacle=True))
    assert person.person_path is not None and base.person_path is None
    dim = make_world("lab-open", 2, WorldOptions(lighting="dim"))
    assert max(l.diffuse[0] for l in dim.lights) < min(l.diffuse[0] for l in base.lights)
    off = make_world("lab-open", 2, WorldOptions(lighting="one-light-off"))
    assert sum(not l.on for l in off.lights) == 1


def test_bad_layout_and_options():
    with pytest.raises(UnknownLayoutError, match="unknown layout"):
        make_world("kitchen", 0)
    with pytest.raises(InvalidInputError, match="lighting"):
        make_world("corridor", 0, WorldOptions(lighting="disco"))


def test_fault_worlds_build():
    from visnav.sim.config import WorldOptions
    from visnav.sim.layouts import make_world

    narrow = make_world("corridor", 3, WorldOptions(door_width_m=0.3))
    usual = make_world("corridor", 3)
    # a 0.3 m door (narrower than the robot) leaves more wall and less free floor
    assert narrow.free_mask().sum() < usual.free_mask().sum()
    assert make_world("lab-open", 1, WorldOptions(floor_like_walls=True)).floor_material == "floor_plaster"
