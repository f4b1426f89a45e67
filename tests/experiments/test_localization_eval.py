"""The localization experiment and the memory benchmark, small."""

import dataclasses

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.experiments.bench_memory import bench_memory
from visnav.experiments.eval_localization import (
    LocalizationEvalConfig,
    correct_views,
    eval_localization,
    floor_query_poses,
    format_by_nearest_view,
    rate_by_nearest_view,
)
from visnav.experiments.teach import TeachConfig
from visnav.sim import Oracle, SimWorld


def test_correctness_rule():
    views = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, np.pi], [0.52, 0.0, 0.0]])
    assert list(correct_views(np.array([0.1, 0.0, 0.0]), views)) == [0]
    assert list(correct_views(np.array([0.0, 0.0, 3.0]), views)) == [2]  # heading counts (0.5 m/rad)
    assert list(correct_views(np.array([0.26, 0.0, 0.0]), views)) == [0, 3]  # a tie within 5 cm


def test_rate_by_nearest_view_bins_the_queries_by_how_far_their_nearest_view_is():
    recs = [{"d_nearest_m": d, "correct": c} for d, c in
            [(0.05, True), (0.19, False), (0.2, True), (0.7, True), (2.4, False), (1.5, False)]]
    bins = rate_by_nearest_view(recs, edges_m=(0.0, 0.2, 1.0))
    assert [(b["from_m"], b["to_m"], b["queries"], b["correct"]) for b in bins] == \
        [(0.0, 0.2, 2, 1), (0.2, 1.0, 2, 2), (1.0, None, 2, 0)]
    assert bins[0]["rate"] == 0.5 and bins[2]["rate"] == 0.0
    assert format_by_nearest_view(bins) == "0-0.2 m: 0.50 of 2; 0.2-1 m: 1.00 of 2; 1 m and farther: 0.00 of 2"
    assert rate_by_nearest_view(recs, edges_m=(0.0, 5.0))[1] == {"from_m": 5.0, "to_m": None, "queries": 0,
                                                                 "correct": 0, "rate": None}


def test_floor_queries_cover_the_reachable_floor_with_the_clearance(gl_backend):
    world = SimWorld("lab-open", 3, rendering=False)
    oracle = Oracle(world)
    poses = floor_query_poses(oracle, 200, 0.3, np.random.default_rng(1))
    assert poses.shape == (200, 3)
    r, c = world.spec.world_to_cell(poses[:, 0], poses[:, 1])
    assert oracle.accessible_grid(0.3)[r, c].all()  # every base reachable, 0.3 m from every obstacle
    assert np.all(np.abs(poses[:, 2]) <= np.pi)
    xmin, ymin, xmax, ymax = world.spec.bounds  # spread over the room, not bunched near the start
    for lo, hi, v in ((xmin, xmax, poses[:, 0]), (ymin, ymax, poses[:, 1])):
        assert np.mean(v < (lo + hi) / 2) == pytest.approx(0.5, abs=0.15)
    assert np.array_equal(poses, floor_query_poses(oracle, 200, 0.3, np.random.default_rng(1)))
    with pytest.raises(InvalidInputError, match="no floor reachable"):
        floor_query_poses(oracle, 5, 50.0, np.random.default_rng(1))


@pytest.mark.slow
def test_localization_report(tmp_path, gl_backend):
    cfg = LocalizationEvalConfig(layout="lab-open", seed=6, queries_per_set=8, eigen_sweep=(8, 10),
                                 lighting=("dim",), teach=TeachConfig(waypoints=3))
    res = eval_localization(cfg, tmp_path / "loc.json", tmp_path / "out", progress=False)
    assert set(res["query_sets"]) >= {"route", "offset", "lighting"}
    assert res["default"] == "hybrid"
    assert set(res["query_sets"]["route"]) >= {"hybrid", "kpca", "pca", "orb", "sift"}  # the thesis's comparison
    for name, rates in res["query_sets"].items():
        assert all(0.0 <= r <= 1.0 for r in rates.values()), name
    assert res["query_sets"]["route"]["hybrid"] >= 0.6  # far above chance (1 of ~40 views)
    reg = res["regret"]["route"]["hybrid"]
    assert reg["median_m"] >= 0.0 and reg["within_0.25_m"] >= res["query_sets"]["route"]["hybrid"]
    by_near = res["by_nearest_view"]  # every query in one bin, the bins' hits adding up to the sets' rates
    assert sum(b["queries"] for b in by_near) == sum(res["queries"].values())
    assert sum(b["correct"] for b in by_near) == round(sum(res["query_sets"][k]["hybrid"] * n
                                                          for k, n in res["queries"].items()))
    assert set(res["eigen_sweep"]) == {"kpca", "pca"} and set(res["eigen_sweep"]["kpca"]) == {"8", "10"}
    assert (tmp_path / "out" / "eigen_sweep.png").stat().st_size > 1000
    # one row per query of the default method, agreeing with its rate
    import csv

    rows = list(csv.DictReader(open(tmp_path / "out" / "answers.csv")))
    assert len(rows) == sum(res["queries"].values())
    route = [r for r in rows if r["set"] == "route"]
    assert np.mean([r["correct"] == "True" for r in route]) == pytest.approx(res["query_sets"]["route"]["hybrid"])
    for r in rows:  # correct means within the 5 cm tie of the nearest (3 decimals in the file)
        assert float(r["regret_m"]) >= 0.0
        assert float(r["regret_m"]) <= 0.0505 if r["correct"] == "True" else float(r["regret_m"]) >= 0.0495
    # the same memory scored on queries placed along the teach route: the very same queries and answers
    again = eval_localization(dataclasses.replace(cfg, queries_on="teach", lighting=(), eigen_sweep=(8,)),
                              tmp_path / "loc2.json", memory_dir=tmp_path / "out" / "memory",
                              methods=("hybrid",), progress=False)
    assert again["queries_on"] == "teach"
    for name in ("route", "offset", "viewpoint"):
        assert again["queries"][name] == res["queries"][name]
        assert again["query_sets"][name]["hybrid"] == res["query_sets"][name]["hybrid"], name
    # queries drawn over the reachable floor: the same for any memory of the world, in no driven order
    floor = eval_localization(dataclasses.replace(cfg, queries_on="floor", lighting=(), eigen_sweep=()),
                              tmp_path / "loc3.json", tmp_path / "out3", memory_dir=tmp_path / "out" / "memory",
                              methods=("hybrid",), progress=False)
    assert floor["queries_on"] == "floor" and "hybrid-sequence" not in floor["query_sets"]["route"]
    assert (tmp_path / "out3" / "query_map.png").stat().st_size > 10_000
    within = floor["retrieved_within"]["route"]["hybrid"]
    assert 0.0 <= within["0.5_m"] <= within["1.0_m"] <= 1.0


def test_unknown_query_source_is_rejected(tmp_path):
    with pytest.raises(InvalidInputError, match="queries_on"):
        eval_localization(LocalizationEvalConfig(queries_on="elsewhere"), tmp_path / "x.json", memory_dir=tmp_path,
                          progress=False)


@pytest.mark.slow
def test_bench_memory_small(tmp_path, gl_backend):
    res = bench_memory(tmp_path / "m.json", sizes=(20, 60), queries=10, store_sizes=(40, 200), plans=5, progress=False)
    for n in ("20", "60"):
        row = res["sizes"][n]
        assert row["exact"]["recall@1"] >= row["hnsw"]["recall@1"] - 0.2
        assert row["exact"]["ms_per_query_median"] > 0 and row["hybrid_ms_per_query_median"] > 0
        assert row["sequence_ms_per_frame_median"] > 0
        for kind in ("exact", "hnsw"):  # the latency's two parts
            r = row[kind]
            assert r["descriptor_ms_median"] > 0 and r["search_ms_median"] >= 0
            assert r["descriptor_ms_median"] <= r["ms_per_query_median"]
    assert res["bytes_per_view"]["total"] > res["bytes_per_view"]["png"] > 1000
    for n in (40, 200):  # the stores written whole: they open with every view and plan across the grid of places
        st = res["stores"][str(n)]
        assert st["views"] == n and st["edges"] >= n - 1 and st["open_s"] > 0 and st["planning_ms_median"] > 0
        assert st["open_s_max"] >= st["open_s"] and st["local_arrays_first_read_ms_median"] > 0
    assert res["stores"]["200"]["file_bytes"] > 4 * res["stores"]["40"]["file_bytes"]
