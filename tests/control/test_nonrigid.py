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


@pytest.mark.slow
def test_the_space_time_servo_converges_on_rendered_frames_where_the_rigid_homography_servo_does_not(gl_backend):
    """The servo loop on MuJoCo frames of the moving target, tracked with KLT:
    from a start 30-60 cm and up to 30 degrees away, the space-time servo
    brings the curves below 1 px and the camera within 5 cm of the goal
    camera; the rigid homography servo on the same frames, with correct
    correspondences (the markers' colours), does not converge."""
    from visnav.experiments.servo_nonrigid import RenderedServoConfig, rendered_servo

    res = rendered_servo(RenderedServoConfig(starts=1, max_steps=20))
    run = res["runs"][0]
    assert 300 <= run["start_distance_mm"] <= 600 and run["start_rotation_deg"] <= 30
    st, rigid = run["space-time"], run["rigid"]
    assert st["converged"] and st["final_error_px"] < 1.0 and st["error_px"][0] > 10.0
    assert st["position_error_mm"] < 50.0 and st["rotation_error_deg"] < 3.0
    assert not rigid["converged"]


def test_rendered_servo_settings_are_checked():
    from visnav.experiments.servo_nonrigid import RenderedServoConfig

    with pytest.raises(InvalidInputError):
        RenderedServoConfig(starts=0).validate()
    with pytest.raises(InvalidInputError):
        RenderedServoConfig(start_distance_m=(0.5, 0.95)).validate()


def test_bad_curves_give_typed_errors_and_a_servo_without_a_decomposition_stops_where_it_is(monkeypatch):
    """A track too short to show a period, and a curve too short to fit, are
    refused with InvalidInputError; a target of one curve is servoed on
    that curve alone without losing it; when no decomposition of the
    homography is left, the servo stops and says so."""
    import numpy as np

    import visnav.experiments.servo_nonrigid as nr
    from visnav.errors import DegenerateGeometryError
    from visnav.experiments.servo_nonrigid import NonRigidScene
    from visnav.geometry.contour import homography_from_curves
    from visnav.vision.spacetime import period_samples

    with pytest.raises(InvalidInputError, match="T >= 12"):
        period_samples(np.random.default_rng(0).random((5, 2)))
    with pytest.raises(InvalidInputError, match="N >= 8"):
        homography_from_curves(np.zeros((5, 2)), np.ones((5, 2)))
    one = NonRigidScene(centers=((0.0, 0.0, 0.02),), normals=((0.2, 0.1, 1.0),), radii=(0.05,), lobes=(2,),
                        lobe_depth=(0.3,), periods_s=(1.0,), phases=(0.0,))
    res = run_nonrigid(NonRigidConfig(scene=one, max_iterations=150))
    assert not res["target_lost"] and res["trace"]["error_px"][-1] < 0.5 * res["trace"]["error_px"][0]

    def no_solution(*a, **kw):
        raise DegenerateGeometryError("no decomposition keeps the points in front of the camera")

    monkeypatch.setattr(nr, "select_by_normal_prior", no_solution)
    res = run_nonrigid(NonRigidConfig(max_iterations=50))
    assert not res["converged"] and res["iterations"] == 1
    assert res["stop_reason"] == "stopped: no decomposition keeps the points in front of the camera"
