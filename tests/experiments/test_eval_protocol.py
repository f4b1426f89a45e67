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


def test_long_missions_asked_to_cross_three_doors_cross_three_doors():
    """On an office floor, missions drawn with mission_min_doors=3 go
    between places whose route crosses at least three doorways (the suites'
    inner rooms to rooms across the corridor), and say how many."""
    from types import SimpleNamespace

    from visnav.experiments.eval_navigation import NavigationEvalConfig, _long_missions
    from visnav.sim.layouts import doors_between, make_world

    spec = make_world("office", 7)
    centres = [((r[0] + r[2]) / 2, (r[1] + r[3]) / 2) for r in spec.rooms]
    info = {v: {"place": v} for v in range(len(centres))}
    exp = SimpleNamespace(view_ids=list(info), info=lambda v: info[v])
    truth = {v: np.array([x, y, 0.0]) for v, (x, y) in enumerate(centres)}
    oracle = SimpleNamespace(clearance_at=lambda x, y: 1.0, accessible_grid=lambda c: spec.free_mask())
    pairs = []

    def run(start, goal, label):
        pairs.append((tuple(start[:2]), tuple(truth[goal][:2])))
        return {"true_path": [list(start), list(truth[goal])]}

    cfg = NavigationEvalConfig(layout="office", seed=7, missions=6, mission_min_doors=3)
    recs = _long_missions(SimpleNamespace(spec=spec), oracle, exp, cfg, truth, [0], np.random.default_rng(1), run)
    assert len(recs) == 6 and all(r["doors"] >= 3 for r in recs)
    assert all(doors_between(spec, a, b) >= 3 for a, b in pairs)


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


def test_destinations_per_room_puts_one_in_every_room_that_has_a_candidate(monkeypatch):
    from types import SimpleNamespace

    from visnav.experiments import eval_navigation as ev
    from visnav.sim.layouts import make_world

    spec = make_world("office", 7)
    # candidate views: two in every room but the last, none in the last
    centres = [((r[0] + r[2]) / 2, (r[1] + r[3]) / 2) for r in spec.rooms]
    truth = {}
    for i, (x, y) in enumerate(centres[:-1]):
        truth[2 * i], truth[2 * i + 1] = np.array([x, y, 0.0]), np.array([x + 0.3, y, 0.0])
    monkeypatch.setattr(ev, "pick_destinations", lambda *a, **k: sorted(truth))
    monkeypatch.setattr(ev, "pick_starts", lambda world, oracle, base, cam, n, *a: [base] * n)
    cfg = ev.NavigationEvalConfig(layout="office", seed=7, destinations_per_room=True, starts_per_destination=2)
    localizer = SimpleNamespace(memory=None)
    _, dests, starts = ev._destinations(SimpleNamespace(spec=spec), None, localizer, cfg, truth, truth,
                                        np.random.default_rng(0))
    assert dests == [2 * i for i in range(len(spec.rooms) - 1)] and all(len(s) == 2 for s in starts)


def test_the_learning_rule_within_tolerance_compares_distance_and_wrapped_heading():
    """``eval learning``'s size-independent rule (``poses_within``): a view counts for a query
    when its camera is within the distance and the heading (wrapped, so
    179 and -179 degrees are 2 apart) of the query's; a view added far away
    changes nothing, unlike the nearest-view rule."""
    from visnav.geometry.pose import poses_within

    q = np.array([[0.0, 0.0, np.radians(179.0)], [2.0, 0.0, 0.0]])
    v = np.array([[0.3, 0.3, np.radians(-179.0)],  # 0.42 m, 2 deg from the first query
                  [0.0, 0.0, np.radians(140.0)],  # same place, 39 deg off
                  [2.0, 0.6, 0.0]])  # 0.6 m from the second
    assert poses_within(q, v, 0.5, 30.0).tolist() == [[True, False, False], [False, False, False]]
    assert poses_within(q, v, 0.65, 40.0).tolist() == [[True, True, False], [False, False, True]]
    more = np.vstack([v, [[5.0, 5.0, 0.0]]])
    assert (poses_within(q, more, 0.5, 30.0)[:, :3] == poses_within(q, v, 0.5, 30.0)).all()
