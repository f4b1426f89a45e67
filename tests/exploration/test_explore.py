"""Exploration end to end on a world not used while developing (lab-open seed 9)."""

import json

import numpy as np
import pytest

from visnav.experiments.explore import ExploreConfig, run_explore
from visnav.exploration.explorer import ExplorerConfig
from visnav.learning.routes import RouteLearner
from visnav.memory.experience import FLOOR_FREE, VisualExperience
from visnav.planning import view_path
from visnav.sim.config import WorldOptions

# both explorations train geometric context the same way (9 views a world, about 100 s); on one
# pytest-xdist worker the second takes the first one's classifier from train_floor_classifier's cache
pytestmark = pytest.mark.xdist_group("explore")


@pytest.mark.slow
def test_explores_a_lab_without_collisions(tmp_path, gl_backend):
    # 300 simulated seconds: with a limit of 360 s this world was seen to coverage 0.992 (375 s simulated,
    # 172 views, 122 loop closure edges; 2026-12-16), so the run still revisits places and closes loops
    cfg = ExploreConfig(layout="lab-open", seed=9, training_views_per_world=9,
                        explorer=ExplorerConfig(max_sim_time_s=300.0))
    s = run_explore(cfg, tmp_path, progress=False)
    assert s["collisions"] == 0
    assert s["reason"] in ("no horizons left", "time limit") or s["reason"].endswith("failed legs in a row")
    # the target is coverage >= 0.95 and no stall (met on lab seeds 1-5, see CHANGELOG.md); this run uses a
    # classifier trained on fewer views, so it guards less: it leaves the start and sees most of the floor
    assert s["path_length_m"] >= 1.0 and s["coverage"] >= 0.4
    assert s["stalled"] == (s["coverage"] < 0.95)
    assert s["sim_time_s"] <= cfg.explorer.max_sim_time_s + 60  # the last leg may finish past the limit
    assert 0.0 <= s["floor_iou"]["template"] <= 1.0 and s["floor_iou"]["geometric-context"] > 0.7
    # loop closure found views of one place from different visits and made the stored poses agree better
    pe = s["pose_error_m"]
    assert s["loop_closure"]["accepted"] > 0 and pe["stored"]["pairs_p90"] < pe["odometry"]["pairs_p90"]
    on_disk = json.loads((tmp_path / "exploration.json").read_text())
    assert set(on_disk) >= {"coverage", "collisions", "stalled", "path_length_m", "sim_time_s", "wall_time_s", "views"}
    # every leg is logged, and the robot's time is accounted for: looking around, waystations, legs
    legs = json.loads((tmp_path / "legs.json").read_text())["legs"]
    assert len(legs) == s["legs"] == sum(s["leg_outcomes"].values())
    tb = s["time_budget_s"]
    assert tb["look_around"] > 0 and tb["legs"] > 0 and sum(tb.values()) == pytest.approx(s["sim_time_s"])
    for name in ("map.png", "horizons.png", "frontier_map.png", "truth.json"):
        assert (tmp_path / name).stat().st_size > 500
    with np.load(tmp_path / "explorer_map.npz") as saved:  # plain arrays (np.load refuses pickles by default)
        assert saved["free_ev"].shape == saved["occ_ev"].shape and saved["free_ev"].max() > 0
        assert saved["origin_xy"].shape == (2,) and saved["world_from_F"].shape == (3,)
    with VisualExperience.open(tmp_path / "memory.sqlite") as exp:
        assert len(exp) == s["views"] and exp.stats()["components"] == 1 and exp.poses_loop_closed
        first, last = exp.view_ids[0], exp.view_ids[-1]
        assert len(view_path(exp.graph, first, last)) >= 2  # the graph joins the first and the last place
        facings = {exp.info(v)["facing"] for v in exp.view_ids}
        assert facings == {"front", "rear", "side"}
        # the explorer's floor map is stored with the memory: the robot stood on floor it saw free
        fm = exp.floor_map()
        r, c = fm.cells([exp.odometry_pose(v)[:2] for v in exp.view_ids])
        assert (r >= 0).all() and np.mean(fm.state[r, c] == FLOOR_FREE) > 0.95
        # and routes can be learnt on it: every shortcut runs on free floor and saves what the rule asks
        learner = RouteLearner(exp)
        added = learner.propose(exp.view_ids)
        for _, a, b, info in learner.shortcuts():
            pa, pb = exp.odometry_pose(a)[:2], exp.odometry_pose(b)[:2]
            assert learner.segment_clear(pa, pb) and info["saving_m"] >= learner.cfg.min_saving_m
        assert len(added) == len(learner.shortcuts())


@pytest.mark.slow
def test_a_dim_world_ends_cleanly(tmp_path, gl_backend):
    cfg = ExploreConfig(layout="lab-cluttered", seed=8, options=WorldOptions(lighting="dim"),
                        training_views_per_world=9, explorer=ExplorerConfig(max_sim_time_s=90.0))
    s = run_explore(cfg, tmp_path, progress=False, figures=False)
    assert s["collisions"] == 0
    assert s["reason"] in ("no horizons left", "time limit") or s["reason"].endswith("failed legs in a row") \
        or s["reason"].startswith("no free floor recognised")
    assert s["sim_time_s"] <= cfg.explorer.max_sim_time_s + 60  # the last leg may finish past the limit
    assert np.isfinite(s["coverage"])
