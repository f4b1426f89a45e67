"""The main job end to end: exploration, the navigation tour, the report; and the teach route."""

import json
import math

import numpy as np
import pytest

from visnav.experiments.teach import TeachConfig, run_teach
from visnav.memory.experience import VisualExperience
from visnav.memory.store import ImageDatabase


@pytest.mark.slow
def test_demo_builds_the_image_database(tmp_path, gl_backend):
    summary = run_teach(TeachConfig(layout="lab-open", seed=4, waypoints=3), tmp_path, progress=False)
    assert summary["reached_end"]
    assert summary["bumper_contacts"] == 0 and summary["route_points_skipped"] == 0
    assert summary["views"] >= 6 and summary["views"] % 2 == 0
    assert summary["odometry_drift_fraction"] < 0.05
    for name in ("map.png", "views.png", "summary.json", "memory.sqlite"):
        assert (tmp_path / name).stat().st_size > 1000
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["views"] == summary["views"] and on_disk["seeds"] == {"world": 4, "robot": 1}
    with ImageDatabase.open(tmp_path / "memory.sqlite") as db:
        views = list(db.views())
        assert len(views) == summary["views"]
        # poses in frame F: the first place is the origin; front and rear views alternate
        assert np.allclose(views[0].odom_pose, 0.0, atol=0.02)
        assert [v.facing for v in views[:4]] == ["front", "rear", "front", "rear"]
        assert abs(abs(views[1].pan_rad) - math.pi) < 0.01
        assert db.intrinsics.width == 320 and views[0].image.shape == (240, 320, 3)
    # the stored poses are loop-closed; the odometry's stay readable beside them
    lc = summary["loop_closure"]
    assert lc is not None and lc["accepted"] <= lc["registered"] <= lc["tried"]
    with VisualExperience.open(tmp_path / "memory.sqlite") as exp:
        assert exp.poses_loop_closed
        odo = np.array([exp.odometry_pose(v) for v in exp.view_ids])
        stored = np.array([exp.info(v)["odom_pose"] for v in exp.view_ids])
        assert np.allclose(odo[0], 0.0, atol=0.02) and np.allclose(stored[0], odo[0])  # the first view anchors F
        assert np.abs(stored[:, :2] - odo[:, :2]).max() <= lc["max_shift_m"] + 1e-9
        assert exp.graph.number_of_edges() >= len(exp) - 1  # the route joins the places
        goal = [v for v in exp.view_ids if exp.info(v)["facing"] == "front"][-1]
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert len(truth["view_base_pose"]) == len(truth["view_camera_pose"]) == summary["views"]
    # a teach memory navigates like an explored one: from where the route began to its last place; the
    # mission is logged for the Rerun viewer on the way (camera, estimated pose, plan, fixes, messages)
    from visnav.experiments.navigate import run_navigate

    live = tmp_path / "nav" / "live.rrd"
    nav = run_navigate(tmp_path, "lab-open", 4, str(goal), tmp_path / "nav", progress=False, rerun=str(live))
    assert nav["result"]["reached"] and nav["score"]["translational_error_mm"] < 100, nav["result"]["reason"]
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(live)).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows.get("/camera/image", 0) >= 10 and rows.get("/map/robot", 0) >= 10
    assert rows.get("/map/plan", 0) >= 1 and rows.get("/map/fixes", 0) >= 1 and rows.get("/log", 0) >= 2
    assert rows.get("/map/views", 0) == 1  # the memory's views, logged once


@pytest.mark.slow
def test_demo_explores_then_navigates_to_a_goal_view(tmp_path, gl_backend):
    """`visnav demo` end to end: exploration, then a tour leg scored by the oracle.

    The exploration stops at 240 simulated seconds (the demo runs until no
    horizon is left, 466 s on this world) with the explore tests' smaller
    classifier training: on 2026-12-16 it reached coverage 0.995 with 102
    views in 244 s simulated, and the whole test took 6-7 min instead of
    11-14. It runs beside the explore tests (not in their xdist group, whose
    trained classifier it could share): the two workers then finish together.
    """
    from visnav.experiments.demo import run_demo
    from visnav.exploration.explorer import ExplorerConfig

    s = run_demo("lab-cluttered", 0, tmp_path, goals=1, progress=False,
                 explorer=ExplorerConfig(max_sim_time_s=240.0), training_views_per_world=9)
    assert s["exploration"]["collisions"] == 0 and s["exploration"]["coverage"] > 0.8
    assert s["exploration"]["reason"] in ("time limit", "no horizons left")
    (leg,) = s["tour"]
    assert leg["reason"] == "reached", leg
    assert leg["translational_error_mm"] < 100 and leg["rotational_error_deg"] < 10
    assert s["collisions"] == 0 and s["reached"] == 1
    for name in ("tour.png", "tour.json", "map.png", "memory.sqlite", "exploration.json"):
        assert (tmp_path / name).stat().st_size > 1000
    assert json.loads((tmp_path / "tour.json").read_text())["tour"][0]["goal_view"] == leg["goal_view"]
