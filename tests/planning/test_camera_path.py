"""The potential-field camera path of Sect. 5.4.2 (``visnav.planning.camera_path``)."""

import math

import numpy as np
import pytest

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.planning.camera_path import (
    CameraPathConfig,
    image_trajectory,
    plan_camera_path,
    project_points,
    visibility_potential,
)

K = np.array([[800.0, 0, 255.5], [0, 800.0, 255.5], [0, 0, 1]])
SIZE = (512, 512)
#: a 0.1 m square 0.4 m ahead of the goal camera, and the thesis's displacement (the camera at -t, turned by
#: u theta = (28, 78, 147) deg: the convention in which the target is in view at the start)
SQUARE = np.array([[x, y, 0.4] for x in (-0.05, 0.05) for y in (-0.05, 0.05)])
THESIS_START = np.r_[-np.array([0.30, 0.55, 0.12]), np.radians([28.0, 78.0, 147.0])]


@pytest.mark.parametrize("seed", range(6))
def test_the_visibility_gradient_matches_finite_differences(seed):
    """At poses along the thesis's path where points are inside the border
    band, the analytic gradient (chain rule through Y = (t, u theta)) equals
    central differences to 1e-5 relative."""
    path = plan_camera_path(THESIS_START, SQUARE, K, SIZE, CameraPathConfig())
    rng = np.random.default_rng(seed)
    tested = 0
    for k in rng.permutation(len(path.poses)):
        Y = path.poses[k]
        V, g = visibility_potential(Y, SQUARE, K, SIZE, 60.0, gradient=True)
        if not (0 < V < math.inf):
            continue
        num = np.zeros(6)
        for i in range(6):
            d = np.zeros(6)
            d[i] = 1e-6
            num[i] = (visibility_potential(Y + d, SQUARE, K, SIZE, 60.0)
                      - visibility_potential(Y - d, SQUARE, K, SIZE, 60.0)) / 2e-6
        assert np.allclose(g, num, rtol=1e-5, atol=1e-6 * np.abs(num).max()), (k, g, num)
        tested += 1
        if tested == 3:
            break
    assert tested == 3


def test_the_homography_of_a_planned_pose_maps_the_goal_image_onto_what_the_camera_sees():
    """Eqs. 5.39-5.40: the goal image's points mapped by H = R^T - R^T t n^T / d
    of each pose are the points projected from that pose."""
    path = plan_camera_path(THESIS_START, SQUARE, K, SIZE, CameraPathConfig())
    goal_px, _ = project_points(np.zeros(6), SQUARE, K)
    traj = image_trajectory(path.poses[::25], goal_px, K, [0.0, 0.0, 1.0], 0.4)
    assert np.allclose(traj, path.pixels[::25], atol=1e-6)


def test_the_thesis_case_leaves_the_image_without_repulsion_and_stays_in_it_with():
    """Fig. 5.10 against Fig. 5.11: the attractive potential alone (a straight
    line in Y) takes the points more than 100 px out of the image; with the
    visibility potential every point stays inside, at least 20 px from the
    border, and the path still ends at the goal."""
    plain = plan_camera_path(THESIS_START, SQUARE, K, SIZE, CameraPathConfig(repulsion=False))
    assert plain.converged and plain.min_border_px < -100
    safe = plan_camera_path(THESIS_START, SQUARE, K, SIZE, CameraPathConfig())
    assert safe.converged and safe.min_border_px > 20
    assert np.allclose(safe.poses[-1], 0.0) and np.allclose(safe.poses[0], THESIS_START)
    steps = np.linalg.norm(np.diff(safe.poses, axis=0), axis=1)
    assert steps.max() <= CameraPathConfig().step + 1e-12  # eq. 5.26: steps of epsilon


def test_bad_targets_and_starts_are_refused():
    with pytest.raises(InvalidInputError):
        plan_camera_path(THESIS_START, SQUARE[:, :2], K, SIZE)
    with pytest.raises(DegenerateGeometryError):
        plan_camera_path(THESIS_START, SQUARE[:2], K, SIZE)
    with pytest.raises(InvalidInputError, match="behind"):
        plan_camera_path(np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], SQUARE, K, SIZE)
    with pytest.raises(InvalidInputError):
        plan_camera_path(np.full(6, np.nan), SQUARE, K, SIZE)
    with pytest.raises(InvalidInputError):
        CameraPathConfig(step=0.0).validate()
    with pytest.raises(InvalidInputError):
        image_trajectory(np.zeros((1, 6)), np.zeros((4, 2)), K, [0, 0, 1], 0.0)


def test_q_learning_over_the_field_keeps_the_target_in_view_and_settles():
    """Episode 0 is the potential field's path (Q = F); later episodes walk
    along Q_k = F + gamma (Q_{k+1} - Q_k); every path keeps the points in
    view, ends at the goal, has about 100 poses, and the episodes stop when
    the path stops changing."""
    from visnav.planning.camera_path import QLearningConfig, learn_camera_path

    lp = learn_camera_path(THESIS_START, SQUARE, K, SIZE)
    assert lp.converged and 1 <= lp.episodes <= 20 and len(lp.paths) == lp.episodes + 1
    for path in lp.paths:
        assert path.converged and path.min_border_px > 0 and np.allclose(path.poses[-1], 0.0)
        assert 90 <= len(path.poses) <= 130
    assert lp.energies[-1]["acceleration"] <= lp.energies[0]["acceleration"] * 1.01
    with pytest.raises(InvalidInputError):
        QLearningConfig(gamma=1.0).validate()
