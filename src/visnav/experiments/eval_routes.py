"""``visnav eval routes``: the same long missions, round after round, with
the memory learning shortcuts (:mod:`visnav.learning.routes`) between them.

Protocol
--------
1. Memory: a folder from ``visnav explore`` (``memory``; or a fresh
   exploration into ``<out>/explore``), copied into ``<out>/memory``:
   learning writes the copy, never the original.
2. Missions: ``missions`` goals among the servoable destinations of ``eval
   navigation`` (:func:`~visnav.experiments.eval_navigation.pick_destinations`),
   each from a stored place at least ``min_straight_m`` from it, on free
   floor. The same missions, from the same start poses, run in every round.
3. Rounds: ``rounds`` passes over the missions. With ``learn``, after each
   mission the :class:`~visnav.learning.routes.RouteLearner` updates the
   memory from what the navigator reported (its plan, the edges it found
   blocked, whether it believed it arrived, the trace of its estimated
   poses: no ground truth), and the frames it took on the way are offered
   as route views (:meth:`~visnav.learning.routes.RouteLearner.observe`;
   the oracle's pose of each is kept for the scoring and the figure only).
4. Scoring (oracle), per mission as in ``eval navigation``: success (within
   100 mm and 10 degrees, no contact), the errors, and the path ratio (the
   true path driven over the shortest collision-free path on the oracle's
   grid with ``clearance_m``).
"""

from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, check_world, prepare_out_dir, versions
from visnav.experiments.eval_navigation import (
    NavigationEvalConfig,
    _destinations,
    _run_mission,
    first_view_per_place,
    open_eval_memory,
)
from visnav.learning.routes import SHORTCUT, RouteLearner, RouteLearningConfig
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.navigation import NavigationConfig
from visnav.planning.grid import shortest_free_path_m
from visnav.sim.config import RobotConfig, WorldOptions
from visnav.sim.layouts import GRID_RESOLUTION
from visnav.sim.oracle import Oracle
from visnav.sim.world import SimWorld

__all__ = ["RouteEvalConfig", "eval_routes"]


@dataclass(frozen=True)
class RouteEvalConfig:
    """The protocol's settings (module docs)."""

    layout: str = "lab-open"
    seed: int = 12
    memory: str | None = None
    rounds: int = 3
    missions: int = 8
    min_straight_m: float = 2.0
    learn: bool = True
    clearance_m: float = 0.35
    routes: RouteLearningConfig = field(default_factory=RouteLearningConfig)
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)

    def validate(self) -> None:
        check_world(self.layout, self.seed, self.options, self.robot)
        if self.rounds < 1 or self.missions < 1 or not (self.min_straight_m >= 0 and self.clearance_m > 0):
            raise InvalidInputError("rounds and missions must be >= 1, min_straight_m >= 0 and clearance_m > 0")
        self.routes.validate()
        self.navigation.validate()

    def navigation_eval(self) -> NavigationEvalConfig:
        """The ``eval navigation`` settings its destinations and missions are made with."""
        return NavigationEvalConfig(layout=self.layout, seed=self.seed, destinations=self.missions,
                                    starts_per_destination=1, missions=0, clearance_m=self.clearance_m,
                                    options=self.options, robot=self.robot, navigation=self.navigation)


def _copy_memory(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    with VisualExperience.open(src / "memory.sqlite", read_only=True) as exp:
        exp.db.copy_to(dst / "memory.sqlite")
    shutil.copyfile(src / "truth.json", dst / "truth.json")
    return dst


def _missions(world, oracle, exp, cfg: RouteEvalConfig, base_truth: dict, dests: list[int], rng) -> list[tuple]:
    """``(start pose, goal view)`` per mission (module docs)."""
    places = first_view_per_place(exp)
    body = cfg.robot.base_radius_m + cfg.navigation.corridor_margin_m
    free = [p for p in sorted(places) if oracle.clearance_at(*base_truth[places[p]][:2]) >= body]
    out = []
    for m in range(cfg.missions):
        goal = dests[m % len(dests)]
        far = [p for p in free if p != exp.info(goal)["place"]
               and math.hypot(*(base_truth[places[p]][:2] - base_truth[goal][:2])) >= cfg.min_straight_m]
        if not far:
            continue
        out.append((tuple(base_truth[places[int(rng.choice(far))]]), goal))
    return out


def eval_routes(cfg: RouteEvalConfig, out_dir, *, progress: bool = True) -> dict:
    """Run the protocol (module docs); ``route_learning.png`` into ``out_dir``."""
    cfg.validate()
    t_wall = time.perf_counter()
    say = Progress("eval routes", progress)
    out = prepare_out_dir(out_dir)
    src, exp0, _, _ = open_eval_memory(cfg.layout, cfg.seed, cfg.robot, cfg.memory, out / "explore", say, progress)
    has_map = exp0.floor_map() is not None
    exp0.close()
    if cfg.learn and not has_map:
        raise InvalidInputError(f"the memory in {src} has no floor map (explored by an older visnav, or taught): "
                                f"explore the world again to learn routes")
    mem = _copy_memory(Path(src), out / "memory")
    _, ro, base_truth, cam_truth = open_eval_memory(cfg.layout, cfg.seed, cfg.robot, mem, out, say, progress)
    ro.close()
    exp = VisualExperience.open(mem / "memory.sqlite")
    learner = RouteLearner(exp, cfg.routes) if cfg.learn else None
    world = SimWorld(cfg.layout, cfg.seed, cfg.options, robot_config=cfg.robot)
    oracle = Oracle(world)
    rng = np.random.default_rng([cfg.seed, 43])
    localizer = Localizer(exp)
    ncfg = cfg.navigation_eval()
    _, dests, _ = _destinations(world, oracle, localizer, ncfg, base_truth, cam_truth, rng)
    if not dests:
        raise InvalidInputError(f"{cfg.layout} seed {cfg.seed}: no stored view has the floor texture to servo on")
    plan = _missions(world, oracle, exp, cfg, base_truth, dests, rng)
    grid = oracle.accessible_grid(cfg.clearance_m)
    shortest = [shortest_free_path_m(grid, world.spec.world_to_cell(*s[:2]), world.spec.world_to_cell(*base_truth[g][:2]),
                                     GRID_RESOLUTION) for s, g in plan]
    say(f"{len(plan)} missions x {cfg.rounds} rounds, learning {'on' if cfg.learn else 'off'}; "
        f"{len(exp.graph.edges)} edges in the memory")
    bar = say.bar(len(plan) * cfg.rounds, "missions")
    rounds = []
    for rnd in range(cfg.rounds):
        recs = []
        for m, ((start, goal), best) in enumerate(zip(plan, shortest, strict=True)):
            seen = None if learner is None else (lambda frame, pose, true: learner.observe(frame, pose, tag=true))
            rec = _run_mission(world, oracle, localizer, ncfg, base_truth, start, goal,
                               f"round {rnd + 1} mission {m}", rng, bar.step, keep_trace=True, on_frame=seen)
            rec["shortest_path_m"] = best
            rec["true_path_length_m"] = float(np.sum(np.linalg.norm(np.diff(np.array(rec["true_path"]), axis=0), axis=1)))
            rec["path_ratio"] = rec["true_path_length_m"] / best if best else None
            rec.pop("true_path")
            trace = rec.pop("trace")
            if learner is not None:
                up = learner.learn({"plan": rec["plan"], "blocked_edges": rec["blocked_edges"],
                                    "reached": rec["believed_reached"], "trace": trace,
                                    "relocalizations": rec["relocalizations"], "path_length_m": rec["path_length_m"]})
                for vid, true in up.route_views:
                    base_truth[vid] = np.asarray(true, float)
                rec["learnt"] = up.to_dict()
            recs.append(rec)
        rounds.append(_round_summary(rnd + 1, recs, exp))
        say(f"round {rnd + 1}: success {rounds[-1]['success_rate']:.2f}, path ratio median "
            f"{rounds[-1]['path_ratio_median']:.2f}, max {rounds[-1]['path_ratio_max']:.2f}; "
            f"{rounds[-1]['shortcuts']} shortcut edges and {rounds[-1]['views']} views in the memory")
    bar.close()
    shortcuts = [{"edge": eid, "a": a, "b": b, "a_true": base_truth[a][:2].tolist(), "b_true": base_truth[b][:2].tolist(),
                  **info} for eid, a, b, info in (learner.shortcuts() if learner is not None else [])]
    route_views = [{"view": v, "true": base_truth[v][:2].tolist()} for v, st in exp.db.view_stats().items()
                   if st["origin"] == "route"]
    result = {"rounds": rounds, "missions": len(plan), "learn": cfg.learn, "shortcuts": shortcuts,
              "route_views": route_views,
              "edges_explored": sum(1 for *_, d in exp.graph.edges(data=True) if d.get("kind") != SHORTCUT),
              "views_explored": exp.explored_views(),
              "views_last_round": len(exp.view_ids),
              "memory": str(mem), "source_memory": str(src),
              "targets": {"path_ratio_median_last_round": 1.3, "path_ratio_max_last_round": 2.0, "success_rate": 0.95},
              "wall_time_s": time.perf_counter() - t_wall, "versions": versions()}
    _plot(result, world, exp, base_truth, out / "route_learning.png")
    exp.close()
    world.close()
    return result


def _round_summary(rnd: int, recs: list[dict], exp: VisualExperience) -> dict:
    ratios = [r["path_ratio"] for r in recs if r["path_ratio"]]
    return {"round": rnd, "runs": recs, "success_rate": float(np.mean([r["success"] for r in recs])) if recs else 0.0,
            "path_ratio_median": float(np.median(ratios)) if ratios else math.nan,
            "path_ratio_max": float(np.max(ratios)) if ratios else math.nan,
            "translational_error_mm_median": float(np.median([r["translational_error_mm"] for r in recs])),
            "rotational_error_deg_median": float(np.median([r["rotational_error_deg"] for r in recs])),
            "collisions": int(sum(r["collisions"] for r in recs)),
            "shortcuts": sum(1 for *_, d in exp.graph.edges(data=True) if d.get("kind") == SHORTCUT),
            "views": len(exp.view_ids),
            "route_views": sum(len(r.get("learnt", {}).get("route_views", [])) for r in recs),
            "driven_m": float(sum(r["true_path_length_m"] for r in recs))}


def _plot(result: dict, world, exp: VisualExperience, base_truth: dict, path: Path) -> None:
    """(a) each mission's path ratio per round, the medians, the targets; (b) the graph's edges and the learnt
    shortcuts at the views' true positions over the world's plan."""
    from visnav.experiments.figures import draw_floor_map, plt  # noqa: PLC0415

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8), layout="constrained")
    rounds = result["rounds"]
    x = [r["round"] for r in rounds]
    n = len(rounds[0]["runs"]) if rounds else 0
    for m in range(n):
        a.plot(x, [r["runs"][m]["path_ratio"] or np.nan for r in rounds], "-o", ms=3, lw=0.8, color="#999999")
    a.plot(x, [r["path_ratio_median"] for r in rounds], "-o", lw=2, color="C0", label="median")
    a.axhline(1.3, color="C2", ls=":", label="target median 1.3")
    a.axhline(2.0, color="C3", ls=":", label="target for every mission 2.0")
    a.set_xticks(x, [f"round {i}\n{r['success_rate']:.2f} success" for i, r in zip(x, rounds, strict=True)])
    a.set_ylabel("driven / shortest free path")
    a.set_title(f"{n} long missions, learning {'on' if result['learn'] else 'off'}", fontsize=9)
    a.legend(fontsize=7)
    draw_floor_map(world.spec, b)
    for _, _, d in exp.graph.edges(data=True):
        if d.get("kind") == SHORTCUT:
            continue
        p, q = base_truth[d["a"]][:2], base_truth[d["b"]][:2]
        b.plot([p[0], q[0]], [p[1], q[1]], "-", color="#bbbbbb", lw=0.8)
    for s in result["shortcuts"]:
        b.plot([s["a_true"][0], s["b_true"][0]], [s["a_true"][1], s["b_true"][1]], "-", color="C1", lw=1.5)
    if result.get("route_views"):
        P = np.array([r["true"] for r in result["route_views"]])
        b.plot(P[:, 0], P[:, 1], "o", ms=3, color="C1", label=f"route views ({len(P)})")
    b.plot([], [], "-", color="#bbbbbb", label="explored edges")
    b.plot([], [], "-", color="C1", label=f"learnt shortcuts ({len(result['shortcuts'])})")
    b.set_aspect("equal")
    b.set_title("the view graph at the views' true positions (m)", fontsize=9)
    b.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
