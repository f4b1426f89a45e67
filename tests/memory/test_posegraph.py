"""Loop closure of stored poses (visnav.memory.posegraph)."""

import math

import numpy as np
import pytest

from visnav.geometry.pose import compose, inverse, wrap_angle
from visnav.memory.posegraph import PoseGraphConfig, _odometry_edges, _solve_rejecting, _stack, solve_pose_graph


def _square_loop(side_m=2.0, step_m=0.5):
    """True poses around a square, back to the start (N, 3)."""
    poses, p = [], np.zeros(3)
    for _ in range(4):
        for _ in range(int(side_m / step_m)):
            poses.append(p.copy())
            p = compose(p, [step_m, 0.0, 0.0])
        poses.append(p.copy())
        p = compose(p, [0.0, 0.0, math.pi / 2])
    return np.array(poses)


def _drifted(truth, turn_bias=0.04):
    """Dead reckoning that overestimates every turn by ``turn_bias`` (4 %, a
    track-width error), the drift of the sim's encoders made large."""
    odo = [truth[0]]
    for a, b in zip(truth[:-1], truth[1:]):
        rel = compose(inverse(a), b)
        rel[2] *= 1.0 + turn_bias
        odo.append(compose(odo[-1], rel))
    return np.array(odo)


def _closure(truth, j, i, offset=(0.0, 0.0, 0.0)):
    """An edge measuring node i in node j's frame (as a floor registration does)."""
    z = compose(compose(inverse(truth[j]), truth[i]), offset)
    return (np.array([j]), np.array([i]), np.zeros((1, 3)), np.zeros((1, 3)), z[None], np.array([[33.0, 33.0, 100.0]]))


def test_a_closed_loop_pulls_drifted_odometry_back_to_the_truth():
    truth = _square_loop()
    odo = _drifted(truth)
    end_error = np.hypot(*(odo[-1, :2] - truth[-1, :2]))
    assert end_error > 0.3  # the drift to correct
    cfg = PoseGraphConfig()
    edges = _stack(_odometry_edges(odo, cfg), _closure(truth, len(truth) - 1, 0))
    x = solve_pose_graph(odo, edges, fixed=0)
    err = np.hypot(*(x[:, :2] - truth[:, :2]).T)
    assert err[-1] < 0.05 and err.max() < 0.35 * end_error
    assert np.abs(wrap_angle(x[-1, 2] - truth[-1, 2])) < math.radians(1.0)
    assert np.allclose(x[0], odo[0])  # the gauge stays


def test_a_false_closure_among_true_ones_is_dropped():
    """A registration on a repeating floor (placed 1.5 m off) against three
    true ones: no poses satisfy it with the others, so it is dropped, and the
    poses are those of the true closures alone."""
    truth = _square_loop()
    odo = _drifted(truth)
    n = len(truth)
    cfg = PoseGraphConfig()
    odom = _odometry_edges(odo, cfg)
    off = np.zeros((n, 3))

    def closure(j, i, offset=(0.0, 0.0, 0.0)):
        return (j, i, 50, compose(compose(inverse(truth[j]), truth[i]), offset))

    true_ones = [closure(n - 1, 0), closure(n - 2, 1), closure(n - 1, 1)]
    x_true, kept, dropped = _solve_rejecting(odo, odom, true_ones, off, cfg)
    assert dropped == 0 and len(kept) == 3
    assert np.hypot(*(x_true[:, :2] - truth[:, :2]).T).max() < 0.05
    x, kept, dropped = _solve_rejecting(odo, odom, [*true_ones[:2], closure(n - 2, 0, (1.5, 0.0, 0.0)), true_ones[2]],
                                        off, cfg)
    assert dropped == 1 and [c[:2] for c in kept] == [c[:2] for c in true_ones]
    assert np.allclose(x, x_true, atol=1e-6)


def test_pose_graph_config_is_checked():
    with pytest.raises(Exception, match="positive"):
        PoseGraphConfig(floor_sigma_m=0.0).validate()


def test_loop_closure_corrects_a_drifted_memory_of_sim_views(gl_backend, tmp_path):
    """Out along a lab and back beside the outbound lane, front and rear
    views every 0.5 m, stored with odometry whose 180 degree turn came out 8
    degrees too far (the return lane drifts sideways). The return's rear views
    see the outbound front views' floor; loop closure brings the stored poses
    back to the truth, keeps the odometry and survives reopening. Followed
    place by place as the views arrive (as the explorer does), it gives the
    same poses."""
    from visnav.memory.experience import VisualExperience
    from visnav.memory.posegraph import LoopCloser, close_loops
    from visnav.sim.robot import SimRobot
    from visnav.sim.world import SimWorld

    xs = np.arange(1.0, 4.51, 0.5)
    truth = [np.array([x, 0.6, 0.0]) for x in xs] + [np.array([x, 0.85, math.pi]) for x in xs[::-1]]
    odo = [truth[0]]
    for a, b in zip(truth[:-1], truth[1:]):
        rel = compose(inverse(a), b)
        rel[2] *= 1.0 + math.radians(8.0) / math.pi if abs(rel[2]) > 1.0 else 1.0
        odo.append(compose(odo[-1], rel))
    odo = np.array(odo)
    before = np.hypot(*(odo[:, :2] - np.array(truth)[:, :2]).T)
    assert before.max() > 0.4
    with SimWorld("lab-open", 0) as world:
        robot = SimRobot(world, 0)
        m = robot.camera_mount
        exp = VisualExperience.create(tmp_path / "m.sqlite", robot.intrinsics, camera_height_m=m.height_m,
                                      camera_tilt_rad=m.tilt_rad, camera_forward_m=m.forward_m)
        ids = []
        online = LoopCloser(exp)
        for k, (t, o) in enumerate(zip(truth, odo)):
            for pan, facing in ((0.0, "front"), (math.pi, "rear")):
                world.place_robot(t, pan)
                ids.append(exp.add_view(robot.capture().image, o, pan_rad=pan, timestamp_s=2.0 * k + pan / 10,
                                        place=k, facing=facing))
            online.update()
        online_poses, online_rep = online.finish(write=False)
        poses, rep = close_loops(exp)
        assert online_rep.accepted == rep.accepted
        assert all(np.allclose(online_poses[v], poses[v], atol=1e-9) for v in ids)
        assert rep.accepted >= 3 and rep.rejected <= rep.accepted
        true_of = {v: truth[k // 2] for k, v in enumerate(ids)}
        after = np.array([np.hypot(*(poses[v][:2] - true_of[v][:2])) for v in ids])
        assert after.max() < 0.15, (before.max(), after.max(), rep)
        assert all(np.allclose(exp.info(v)["odom_pose"], poses[v]) for v in ids)
        # the closures between the lanes (0.25 m apart) became traversable edges, the return lane's way
        # back to the outbound one without retracing the route
        loops = [(a, b, d) for a, b, d in exp.graph.edges(data=True) if d["kind"] == "loop"]
        assert rep.loop_edges == len(loops) >= 2
        assert all(np.hypot(*(poses[a][:2] - poses[b][:2])) <= 1.0 for a, b, _ in loops)
        assert close_loops(exp)[1].loop_edges == 0  # closing again adds no edge twice
        exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite") as again:
        assert again.poses_loop_closed
        for k, v in enumerate(ids):
            assert np.allclose(again.info(v)["odom_pose"], poses[v])
            assert np.allclose(again.odometry_pose(v), odo[k // 2])
