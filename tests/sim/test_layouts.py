import numpy as np
import pytest
from scipy import ndimage

from visnav.errors import InvalidInputError, UnknownLayoutError
from visnav.sim import LAYOUTS, WorldOptions, make_world
from visnav.sim.layouts import GRID_RESOLUTION, door_graph, doors_between


def _centre(r):
    return ((r[0] + r[2]) / 2, (r[1] + r[3]) / 2)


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
    if layout == "office":
        assert 300.0 <= w.floor_area_m2 <= 420.0
        assert len(w.items) >= 30
    else:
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


def _openings(walls, prefix, axis):
    """(start, end) of the doorways along the wall boxes named ``prefix``."""
    k = 0 if axis == "x" else 1
    spans = sorted((b.center[k] - b.half[k], b.center[k] + b.half[k]) for b in walls if b.name.startswith(prefix))
    return [(a[1], b[0]) for a, b in zip(spans, spans[1:]) if b[0] - a[1] > 1e-6]


@pytest.mark.parametrize("seed", range(3))
def test_an_office_is_a_floor_of_rooms_off_turning_corridors_each_reached_through_its_door(seed):
    w = make_world("office", seed)
    hall, cross, *rooms = w.rooms
    assert len(rooms) >= 8
    # the corridors: one along x, one across it (the turn), joined without a wall
    assert hall[2] - hall[0] > 3 * (hall[3] - hall[1]) and cross[3] - cross[1] > 3 * (cross[2] - cross[0])
    assert hall[2] == pytest.approx(cross[0])
    areas = sorted(round((r[2] - r[0]) * (r[3] - r[1]), 1) for r in rooms)
    assert areas[-1] > 1.3 * areas[0]  # rooms of different sizes
    walls = [("wall/hall_s", "x"), ("wall/hall_n", "x"), ("wall/cross_e", "y")]
    walls += [(f"wall/{row}{k}", axis) for row, axis in (("ps", "y"), ("pe", "x")) for k in range(9)]  # between rooms
    doors = [d for prefix, axis in walls for d in _openings(w.walls, prefix, axis)]
    assert len(doors) == len(rooms)  # one door a room: two are reached only through a neighbour (a suite)
    assert all(0.8 - 1e-6 <= d1 - d0 <= 1.0 + 1e-6 for d0, d1 in doors)
    G = door_graph(w)
    assert G.number_of_nodes() == len(w.rooms) and G.edges[0, 1]["doors"] == 0  # the corridors meet openly
    assert sum(d for _, _, d in G.edges(data="doors")) == len(doors)
    # the inner room of a suite is three doors from a room across the corridor
    far = max(doors_between(w, _centre(a), _centre(b)) for a in rooms for b in rooms)
    assert far >= 3
    # every room is reached from the start through its door (obstacles grown by the robot's clearance)
    free = w.free_mask()
    ok = ndimage.distance_transform_edt(free) * GRID_RESOLUTION > 0.25
    lab, _ = ndimage.label(ok, structure=np.ones((3, 3)))
    start = lab[w.world_to_cell(*w.start_pose[:2])]
    X, Y = w.cell_centers()
    for x0, y0, x1, y1 in rooms:
        inside = (X > x0) & (X < x1) & (Y > y0) & (Y < y1)
        assert (lab[inside] == start).sum() * GRID_RESOLUTION**2 > 3.0, (x0, y0)


def test_an_office_has_no_wall_image_twice_a_floor_that_repeats_after_20_m_twin_rooms_and_plain_walls():
    from visnav.sim.mjcf import _material_xml
    from visnav.sim.textures import texture_rgb, variant_of

    w = make_world("office", 0)
    looks = [b.material for b in w.walls]
    assert len(set(looks)) == len(looks)  # every wall panel its own texture
    a, b = texture_rgb(looks[0]), texture_rgb(looks[1])
    assert a.shape == b.shape and np.abs(a.astype(int) - b.astype(int)).mean() > 5
    assert any(variant_of(m)[0] == "wall_plain" for m in looks)  # a few walls of plain paint
    xml = _material_xml(w.floor_material)
    rep = float(xml.split('texrepeat="')[1].split()[0])
    assert 1 / rep >= 20.0  # the floor texture spans 20 m before it repeats
    # two rooms furnished alike: the same furniture at the same place in each
    _, _, *rooms = w.rooms

    def layout_of(r):
        return sorted((it.kind, round(it.pose[0] - r[0], 3), round(it.pose[1] - r[1], 3)) for it in w.items
                      if r[0] < it.pose[0] < r[2] and r[1] < it.pose[1] < r[3])

    furnished = [layout_of(r) for r in rooms]
    assert any(f and f == g for i, f in enumerate(furnished) for g in furnished[i + 1:])
    (i, j), = w.alike_rooms  # and the spec names them, for scoring
    assert layout_of(w.rooms[i]) and layout_of(w.rooms[i]) == layout_of(w.rooms[j])
    assert make_world("lab-open", 0).alike_rooms == () == make_world("corridor", 0).alike_rooms
