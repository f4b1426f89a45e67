"""``eval rooms``: localization in the office's twin rooms."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import ndimage

from visnav.experiments.eval_rooms import RoomsEvalConfig, eval_rooms, room_queries, room_shares, walk_into_room
from visnav.sim.layouts import GRID_RESOLUTION, door_graph, make_world, room_at


def _reachable(spec, clearance=0.3):
    ok = ndimage.distance_transform_edt(spec.free_mask()) * GRID_RESOLUTION > clearance
    lab, _ = ndimage.label(ok, structure=np.ones((3, 3)))
    r, c = spec.world_to_cell(*spec.start_pose[:2])
    return lab == lab[r, c]


@pytest.mark.parametrize("seed", [5, 7])
def test_a_walk_comes_from_the_corridor_through_the_door_into_the_room_on_reachable_floor(seed):
    spec = make_world("office", seed)
    acc = _reachable(spec)
    rng = np.random.default_rng(0)
    for room in spec.alike_rooms[0]:
        w = walk_into_room(spec, acc, room, rng, 0.3)
        rooms = [room_at(spec, p[:2]) for p in w]
        assert rooms[0] in set(door_graph(spec).neighbors(room)) - set(spec.alike_rooms[0])
        assert rooms[-1] == room and len(w) >= 8  # at least 2 m
        steps = np.linalg.norm(np.diff(w[:, :2], axis=0), axis=1)
        assert steps.max() <= 0.3 + 1e-9 and steps[:-1].min() > 0.2  # about one step apart along the path
        r, c = spec.world_to_cell(w[:, 0], w[:, 1])
        assert acc[r, c].all()
        ahead = np.arctan2(np.diff(w[:, 1]), np.diff(w[:, 0]))
        assert np.abs(np.angle(np.exp(1j * (w[:-1, 2] - ahead)))).max() < math.radians(60)  # looking along it
        q = room_queries(spec, acc, room, 20, rng)
        assert all(room_at(spec, p[:2]) == room for p in q)


def test_room_shares_count_own_twin_and_other_rooms():
    s = room_shares([6, 6, 7, 7, 7], [6, 7, 7, 0, 6], {6: 7, 7: 6})
    assert s == {"queries": 5, "own_room": 0.4, "twin_room": 0.4, "other_room": 0.2}
    assert room_shares([], [], {})["own_room"] is None


@pytest.mark.slow
def test_eval_rooms_scores_single_frames_and_walks_against_a_small_memory(tmp_path, gl_backend):
    """A memory of views taken in the two twin rooms and the corridor before
    them (office seed 5, placed by hand): every query and walk frame is
    answered and scored by room; the memory is not changed."""
    from visnav.geometry.camera import intrinsics_from_hfov
    from visnav.memory.experience import VisualExperience
    from visnav.sim.config import RobotConfig
    from visnav.sim.oracle import Oracle
    from visnav.sim.world import SimWorld

    spec = make_world("office", 5)
    acc = _reachable(spec)
    rng = np.random.default_rng(1)
    cam = RobotConfig().camera
    mem = tmp_path / "mem"
    mem.mkdir()
    base, cams = [], []
    with SimWorld("office", 5) as world, VisualExperience.create(
            mem / "memory.sqlite", intrinsics_from_hfov(cam.width, cam.height, math.radians(cam.hfov_deg)),
            camera_height_m=cam.height_m, camera_tilt_rad=math.radians(cam.tilt_deg),
            metadata={"layout": "office", "seed": 5}) as exp:
        oracle = Oracle(world)
        poses = np.vstack([room_queries(spec, acc, r, 6, rng) for r in (*spec.alike_rooms[0], 0)])
        prev = None
        for k, p in enumerate(poses):
            world.place_robot(tuple(p), 0.0)
            vid = exp.add_view(world.render("head"), p, place=k)
            if prev is not None:
                exp.add_edge(prev, vid)
            prev = vid
            base.append(p.tolist())
            cams.append(oracle.camera_pose_2d().tolist())
    (mem / "truth.json").write_text(json.dumps({"view_base_pose": base, "view_camera_pose": cams}))
    before = (mem / "memory.sqlite").read_bytes()
    cfg = RoomsEvalConfig(layout="office", seed=5, memory=str(mem), queries_per_room=2, walks_per_room=1,
                          walk_step_m=0.6)
    r = eval_rooms(cfg, tmp_path / "out" / "result.json", tmp_path / "out", progress=False)
    assert r["single"]["queries"] == 4 and r["views_in_room"] == {str(i): 6 for i in spec.alike_rooms[0]}
    s = r["single"]
    assert abs(s["own_room"] + s["twin_room"] + s["other_room"] - 1.0) < 1e-9
    st = r["stream"]
    assert st["frames_in_room"] >= 4 and {"single", "ranking", "sequence", "odometry", "odometry_correct"} <= set(st)
    assert all(len(w["frames"]) >= 4 for w in r["walks"]) and len(r["walks"]) == 2
    assert (tmp_path / "out" / "rooms.png").stat().st_size > 10_000
    assert (mem / "memory.sqlite").read_bytes() == before
