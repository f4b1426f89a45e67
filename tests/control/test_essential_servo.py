"""Servoing on a scene that is not planar: the essential-matrix servo
reaches the goal image; one homography of the same points does not."""

import pytest

from visnav.errors import InvalidInputError
from visnav.experiments.servo_essential import EssentialServoConfig, run_essential_servo


def test_the_essential_matrix_servo_reaches_the_goal_of_a_deep_scene_where_the_homography_pipeline_fails():
    ess = run_essential_servo(EssentialServoConfig())
    assert ess["converged"] and ess["final_error_px"] < 1.0 and ess["final_translation_error_mm"] < 5.0
    # far from the goal the GRIC keeps the essential matrix; near it, the homography wins and the end game runs
    assert ess["steps_by_model"]["essential"] >= 20 and ess["steps_by_model"].get("image-based", 0) >= 1
    hom = run_essential_servo(EssentialServoConfig(law="homography"))
    assert not hom["converged"] and hom["final_error_px"] > 10.0


def test_image_noise_still_converges():
    res = run_essential_servo(EssentialServoConfig(noise_px=0.1, seed=3))
    assert res["converged"] and res["final_translation_error_mm"] < 5.0


def test_a_bad_law_is_refused():
    with pytest.raises(InvalidInputError):
        run_essential_servo(EssentialServoConfig(law="nope"))
