"""Control laws: the interaction matrix against a numeric Jacobian, the
rotation-error Jacobian, and convergence of every law on the same starts."""


import numpy as np
import pytest

from visnav.control.laws import _L_omega, interaction_matrix, law_3d, law_ibvs
from visnav.errors import DegenerateGeometryError
from visnav.experiments.servo_sim import LAWS, ServoConfig, run_servo
from visnav.geometry.rotation import angle_axis_from_matrix, matrix_from_angle_axis
from visnav.sim.camera_sim import se3_exp


def test_interaction_matrix_matches_a_numeric_jacobian():
    rng = np.random.default_rng(2345)
    for _ in range(50):
        P = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0.5, 3.0)])
        v = rng.normal(size=6)
        h = 1e-6
        # the camera moves by exp(h v); the static point in the new camera frame:
        T = se3_exp(v[:3] * h, v[3:] * h)
        Pn = np.linalg.inv(T)[:3, :3] @ P + np.linalg.inv(T)[:3, 3]
        x0, xn = P[:2] / P[2], Pn[:2] / Pn[2]
        numeric = (xn - x0) / h
        L = interaction_matrix(P[0] / P[2], P[1] / P[2], P[2])
        assert np.allclose(L @ v, numeric, atol=1e-4)


def test_rotation_error_jacobian_numeric():
    rng = np.random.default_rng(7)
    for _ in range(30):
        tu = rng.normal(size=3)
        tu *= rng.uniform(0.1, 2.5) / np.linalg.norm(tu)
        w = rng.normal(size=3)
        h = 1e-6
        R = matrix_from_angle_axis(tu)
        Rn = R @ matrix_from_angle_axis(w * h)  # goal_from_cur turns on the right with the camera
        numeric = (angle_axis_from_matrix(Rn) - tu) / h
        assert np.allclose(_L_omega(tu) @ w, numeric, atol=1e-4)


def test_degenerate_depth_raises():
    with pytest.raises(DegenerateGeometryError):
        interaction_matrix(0.1, 0.1, 0.0)
    with pytest.raises(DegenerateGeometryError):
        law_ibvs(np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2))


def test_3d_law_points_at_the_goal():
    R = matrix_from_angle_axis([0.0, 0.0, 0.3])
    nu, om = law_3d(R, np.array([0.2, 0.0, 0.1]), 2.0, lambda_v=1.0, lambda_w=1.0)
    assert np.allclose(nu, [0.4, 0.0, 0.2]) and np.allclose(om, [0, 0, 0.3])


STARTS = [
    dict(start_eye_m=(0.25, 0.2, 1.3), start_target_m=(0.04, -0.03, 0.0), start_roll_deg=40.0),
    dict(start_eye_m=(-0.3, 0.1, 1.1), start_target_m=(-0.05, 0.0, 0.0), start_roll_deg=-70.0),
    dict(start_eye_m=(0.1, -0.25, 1.5), start_target_m=(0.0, -0.05, 0.0), start_roll_deg=10.0),
]


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("start", range(len(STARTS)))
def test_every_law_converges_on_the_same_starts(law, start):
    res = run_servo(ServoConfig(law=law, **STARTS[start]))
    assert res["converged"], (law, start, res["final_error_px"])
    assert res["final_error_px"] < 1.0
    assert res["final_translation_error_mm"] < 5.0 and res["final_rotation_error_deg"] < 0.5
    assert res["max_points_out_of_view"] == 0


def test_error_decreases_exponentially_with_the_3d_law():
    res = run_servo(ServoConfig(law="3d"))
    e = np.array(res["trace"].error_px)
    t = np.array(res["trace"].times)
    # log error is close to a straight line
    slope, icpt = np.polyfit(t, np.log(e), 1)
    resid = np.log(e) - (slope * t + icpt)
    assert slope < -0.5 and np.abs(resid).max() < 0.35


def test_noise_and_calibration_error_still_converge():
    res = run_servo(ServoConfig(law="visibility", noise_px=0.1, focal_error=0.05, seed=3))
    assert res["converged"]


def test_robust_homography_removes_the_switching_discontinuity():
    from visnav.experiments.servo_sim import run_multiplane

    single, robust = run_multiplane("single"), run_multiplane("robust")
    assert single["converged"] and robust["converged"]
    assert single["plane_switches"] >= 1
    assert robust["max_velocity_discontinuity"] < 0.5 * single["max_velocity_discontinuity"]
    W = np.array(robust["weights"])
    assert np.allclose(W.sum(axis=1), 1.0)
    assert W[:, 0].min() < 0.1  # plane A fades out near the border ...
    assert W[-1, 0] > 0.1  # ... and back in when it is well in view again
