"""``visnav eval planning``: the thesis's path-planning case (Figs. 5.10-5.11)."""

import pytest

from visnav.experiments.eval_planning import PlanningEvalConfig, eval_planning


@pytest.mark.parametrize("noise_px", [0.0, 0.5])
def test_the_thesis_case_leaves_the_image_without_repulsion_and_is_tracked_with_it(tmp_path, noise_px):
    """Without the visibility potential points leave the image; with it the
    planned path keeps them 20 px or more inside, the image-based servo
    tracks its image trajectory within the thesis's 10 px (with 0 or 0.5 px
    of image noise), and ends below 1 px of the goal image."""
    m = eval_planning(PlanningEvalConfig(noise_px=noise_px), tmp_path, progress=False)
    assert m["without_repulsion"]["min_border_px"] < -100 and m["without_repulsion"]["points_left_image"] >= 1
    assert m["with_repulsion"]["converged"] and m["with_repulsion"]["min_border_px"] > 20
    tk = m["tracking"]
    assert tk["converged"] and tk["final_error_px"] < 1.0 and tk["max_tracking_error_px"] < 10.0
    assert tk["min_border_px"] > 0  # the tracked points never left the image either
    assert tk["camera_path_m"] >= tk["straight_line_m"] * 0.99
    q = m["q_learning"]  # Fig. 5.12: learning keeps the points in view and does not raise the acceleration energy
    assert q["converged"] and 1 <= q["episodes"] <= 20 and q["min_border_px_after"] > 0
    assert q["energy_after"]["acceleration"] <= q["energy_before"]["acceleration"] * 1.01
    for name in ("fig5_10_no_repulsion.png", "fig5_11_potential_field.png", "fig5_12_q_learning.png"):
        assert (tmp_path / name).stat().st_size > 20_000
