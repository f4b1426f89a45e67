"""``visnav eval planning``: the thesis's path-planning case (Figs. 5.10-5.11)."""

import math

import numpy as np
import pytest

from visnav.errors import InvalidInputError
from visnav.experiments.eval_planning import PlanningEvalConfig, eval_planning
from visnav.experiments.planning_compare import (
    METHODS,
    RandomSetConfig,
    compare_random,
    sample_displacements,
    scene_for,
)
from visnav.planning.camera_path import project_points
from visnav.sim.camera_sim import FreeCamera

NO_RANDOM = RandomSetConfig(count=0)


@pytest.mark.parametrize("noise_px", [0.0, 0.5])
def test_the_thesis_case_leaves_the_image_without_repulsion_and_is_tracked_with_it(tmp_path, noise_px):
    """Without the visibility potential points leave the image; with it the
    planned path keeps them 20 px or more inside, the image-based servo
    tracks its image trajectory within the thesis's 10 px (with 0 or 0.5 px
    of image noise), and ends below 1 px of the goal image."""
    m = eval_planning(PlanningEvalConfig(noise_px=noise_px, random=NO_RANDOM), tmp_path, progress=False)
    assert m["without_repulsion"]["min_border_px"] < -100 and m["without_repulsion"]["points_left_image"] >= 1
    assert m["with_repulsion"]["converged"] and m["with_repulsion"]["min_border_px"] > 20
    tk = m["tracking"]
    assert tk["converged"] and tk["final_error_px"] < 1.0 and tk["max_tracking_error_px"] < 10.0
    assert tk["min_border_px"] > 0  # the tracked points never left the image either
    assert tk["camera_path_m"] >= tk["straight_line_m"] * 0.99
    q = m["q_learning"]  # Fig. 5.12: learning keeps the points in view and does not raise the acceleration energy
    assert q["converged"] and 1 <= q["episodes"] <= 20 and q["min_border_px_after"] > 0
    assert q["energy_after"]["acceleration"] <= q["energy_before"]["acceleration"] * 1.01
    assert m["second_start"]["converged"] and m["second_start"]["min_border_px_after"] > 0
    assert "random" not in m
    for name in ("fig5_10_no_repulsion.png", "fig5_11_potential_field.png", "fig5_12_q_learning.png",
                 "fig5_13_second_start.png"):
        assert (tmp_path / name).stat().st_size > 20_000


def _square():
    K = FreeCamera.thesis_camera(np.eye(4)).intrinsics.K
    cfg = PlanningEvalConfig()
    s = cfg.square_m / 2
    points = np.array([[x, y, cfg.target_distance_m] for x in (-s, s) for y in (-s, s)])
    return cfg, points, K


def test_random_starts_are_large_and_keep_the_target_in_view():
    """The sampler's starts respect their ranges, see the whole target
    inside the margin, sit in front of its plane, reach large rotations, and
    are the same for the same seed."""
    cfg, points, K = _square()
    rc = RandomSetConfig(count=60, seed=4)
    Y = sample_displacements(rc, points, K, (512, 512), cfg.target_distance_m)
    assert Y.shape == (60, 6)
    angles = np.degrees(np.linalg.norm(Y[:, 3:], axis=1))
    dist = np.linalg.norm(Y[:, :3], axis=1)
    assert angles.max() <= 150.0 + 1e-9 and angles.max() > 120.0 and np.median(angles) > 45.0
    assert (dist >= 0.05 - 1e-12).all() and (dist <= 0.6 + 1e-12).all()
    assert (Y[:, 2] < cfg.target_distance_m - 0.1).all()
    for y in Y:
        px, Z = project_points(y, points, K)
        assert (Z > 0).all() and (px >= 10 - 1e-9).all() and (px <= 511 - 10 + 1e-9).all()
    np.testing.assert_array_equal(Y, sample_displacements(rc, points, K, (512, 512), cfg.target_distance_m))
    with pytest.raises(InvalidInputError):
        RandomSetConfig(methods=("pbvs",)).validate()


def test_the_potential_field_keeps_random_starts_in_view_where_the_3d_law_loses_them():
    """On random large displacements, exact and with 0.5 px noise and a 5 %
    focal error, the potential field (with and without Q-learning) keeps
    every point in the image and converges below 1 px on every start; the
    learnt path never has more energy than the potential field's; the plain
    3-D law loses points on some start of the set (seed 1 has such starts:
    the set is fixed by its seed, not by this machine)."""
    cfg, points, K = _square()
    rc = RandomSetConfig(count=8, seed=1, workers=1)
    res = compare_random(rc, scene_for(cfg, points, K, (512, 512)))
    assert res["cases"] == 8 and len(res["runs"]) == 16
    for cond in ("ideal", "noisy"):
        t = res["table"][cond]
        assert set(METHODS) <= set(t)
        for m in ("potential", "potential_q"):
            assert t[m]["converged"] == 8 and t[m]["left_view"] == 0 and t[m]["min_border_px"] > 0
        q = t["q_learning_change"]
        assert q["plan_energy_relative"]["p90"] <= 1e-12
    assert res["table"]["ideal"]["3d"]["left_view"] >= 1
    for row in res["runs"]:
        for m, r in row["methods"].items():
            assert not (r["converged"] and r["left_view"])  # a point out of view ends the run unconverged
            if r["converged"]:
                assert math.isfinite(r["path_ratio"]) and r["path_ratio"] > 0.5 and r["periods"] >= 1
