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
