"""The evaluation protocols choose valid runs: starts the robot can stand on in the world as it is."""

import numpy as np


def test_a_long_mission_never_starts_on_a_place_that_moved_furniture_now_covers():
    """The places of a changed world: a stored place with no room for the
    body any more is never a mission's start."""
    from types import SimpleNamespace

    from visnav.experiments.eval_navigation import NavigationEvalConfig, _long_missions

    info = {v: {"place": v} for v in range(6)}
    exp = SimpleNamespace(view_ids=list(info), info=lambda v: info[v])
    truth = {v: np.array([float(v), 1.0, 0.0]) for v in info}
    covered = {2, 4}  # furniture stands on these places now
    oracle = SimpleNamespace(clearance_at=lambda x, y: 0.05 if int(round(x)) in covered else 1.0,
                             accessible_grid=lambda c: np.ones((12, 12), bool))
    world = SimpleNamespace(spec=SimpleNamespace(person_path=None, world_to_cell=lambda x, y: (x, y)))
    starts = []

    def run(start, goal, label):
        starts.append(int(round(start[0])))
        return {"true_path": [list(start), list(truth[goal])]}

    _long_missions(world, oracle, exp, NavigationEvalConfig(missions=30), truth, [5], np.random.default_rng(0), run)
    assert len(starts) == 30 and not covered & set(starts)


def test_runs_are_compared_per_scene_kind_on_the_same_destinations():
    """``by_scene``: this run and the compared one summed over the
    destinations GRIC called in depth and over those it called planar."""
    from visnav.experiments.eval_navigation import scene_comparison

    def case(d, ok, mm, model):
        return {"destination": d, "runs": 10, "successes": ok, "translational_error_mm_mean": mm,
                "scene": {"model": model}}

    mine = [case(1, 10, 20.0, "essential"), case(2, 9, 40.0, "essential"), case(3, 8, 30.0, "homography")]
    theirs = {"cases": [case(1, 7, 90.0, None), case(2, 5, 110.0, None), case(3, 10, 10.0, None)]}
    out = scene_comparison(mine, theirs)
    assert out["essential"]["this"] == {"destinations": [1, 2], "runs": 20, "successes": 19,
                                        "translational_error_mm_mean": 30.0}
    assert out["essential"]["compared"]["successes"] == 12 and out["essential"]["compared"]["runs"] == 20
    assert out["homography"]["compared"]["translational_error_mm_mean"] == 10.0
    assert scene_comparison(mine, None) is None
