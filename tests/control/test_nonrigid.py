"""Servoing on a non-rigid target (App. A): the space-time-curve servo
converges below 1 px; servos that assume a rigid scene lose the target."""

import pytest

from visnav.errors import InvalidInputError
from visnav.experiments.servo_nonrigid import NonRigidConfig, run_nonrigid


@pytest.mark.slow
def test_the_space_time_curve_servo_reaches_the_goal_view_of_a_moving_target():
    res = run_nonrigid(NonRigidConfig())
    assert res["converged"] and res["final_error_px"] < 1.0
    assert res["final_position_error_mm"] < 10.0
    assert res["trace"]["error_px"][0] > 50.0  # it started far away


@pytest.mark.parametrize("mode", ["rigid-homography", "rigid-points"])
def test_servos_that_assume_a_rigid_scene_lose_the_moving_target(mode):
    res = run_nonrigid(NonRigidConfig(mode=mode, max_iterations=200))
    assert not res["converged"]
    assert res["target_lost"] or res["error_px_last_50_mean"] > 10.0


def test_a_bad_mode_is_refused():
    with pytest.raises(InvalidInputError):
        run_nonrigid(NonRigidConfig(mode="nope"))


def test_rendered_markers_tracked_with_klt_give_space_time_curves_and_a_pose_far_better_than_a_rigid_fit(gl_backend):
    from visnav.experiments.servo_nonrigid import RENDERED_STARTS, rendered_estimation

    res = rendered_estimation({"a": RENDERED_STARTS["a"]})["a"]
    assert res["curves_tracked"] == [4, 4] and res["curves_matched"] == 4
    st, rigid = res["space_time_curves"], res["rigid_homography"]
    assert st["rotation_error_deg"] < 15.0 and st["translation_direction_error_deg"] < 30.0
    assert rigid["rotation_error_deg"] > 3 * st["rotation_error_deg"]
