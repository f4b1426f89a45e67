"""``visnav eval learning``: days in a lab that changes, with learning on and off.

Protocol (Sect. 5.5, and the week of a robot that works in one place)
---------------------------------------------------------------------
1. Day 0: an explored memory of the world (``memory``, from ``visnav
   explore``, or a fresh exploration). Learning works on a copy of it
   (``<out>/memory-learning``); the original is the memory with learning
   off and is never written.
2. A schedule of conditions, one per pass (``schedule``; each a ``+``-joined
   set of: ``normal``, ``dim``, ``warm``, ``one-light-off`` (lighting),
   ``moved`` (the furniture moved), ``person`` (a person walking)).
3. Each pass: ``missions`` navigation missions between stored places in the
   pass's world, to a goal and from a start that the world leaves room for
   (oracle: moved furniture may stand on a stored place; a mission there
   cannot be done by any memory, and each mission records how many goals
   were left out); with learning on, every frame the navigator believes
   (``Navigator(on_fix=...)``) goes to the
   :class:`~visnav.learning.SelectiveLearner`. Navigation success (oracle,
   100 mm and 10 degrees, no collision) is recorded. With learning on and
   ``learn_routes``, the memory also learns its ways from each mission
   (:class:`~visnav.learning.routes.RouteLearner`, without route views: the
   ways found blocked cost more, the navigator's detours round them that
   reached the goal are kept, shortcuts over the floor map are proposed).
   Then, with learning on and ``wander.targets`` above 0, the robot wanders from
   the goal to camera poses its memory does not cover
   (:class:`~visnav.navigation.wander.Wanderer`) and offers the frame it
   re-fixes at each to the learner.
4. After each pass (and before the first), localization is measured on one
   fixed set of ``queries`` poses drawn over the reachable floor (as
   ``eval localization --queries-on floor``), rendered under the *next*
   pass's condition: the fraction whose retrieved view is the stored view
   nearest the query's true camera (``eval localization``'s rule, over the
   memory as it is then; a learnt view's true camera is the one of the frame
   it was learnt from), for each of ``methods``, with learning on and off;
   and the size of each memory.
5. The nearest-view rule gets stricter as a memory grows: a view added near
   a query becomes the one it must retrieve, so a memory that learns views
   where it had none can score lower although it localizes closer. So each
   measurement also gives a rule that does not depend on the memory's size:
   the fraction of queries whose retrieved view's true camera lies within
   the learner's own tolerance of the query's (``place_tolerance_m`` and
   ``heading_tolerance_deg``, the rule by which the learner calls a frame
   known), and the fraction of queries with any view that close (the most a
   method can reach on that memory: the coverage).
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from visnav.errors import InvalidInputError, LocalizationError
from visnav.experiments.common import Progress, TruthRecorder, check_world, prepare_out_dir, versions, write_json
from visnav.experiments.eval_localization import correct_views, floor_query_poses
from visnav.experiments.eval_navigation import (
    SUCCESS_DEG,
    SUCCESS_MM,
    first_view_per_place,
    goal_reachability,
    open_eval_memory,
    pick_destinations,
    score_run,
)
from visnav.geometry.pose import poses_within
from visnav.learning import LearningConfig, SelectiveLearner
from visnav.learning.routes import RouteLearner, RouteLearningConfig
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.navigation import NavigationConfig, Navigator, WanderConfig, Wanderer
from visnav.sim.config import LIGHTING_PRESETS, RobotConfig, WorldOptions
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = ["LearningEvalConfig", "LearnConfig", "eval_learning", "learn", "condition_options", "read_schedule"]

CONDITION_WORDS = ("normal", *(p for p in LIGHTING_PRESETS if p != "normal"), "moved", "person")


def condition_options(condition: str, base: WorldOptions | None = None) -> WorldOptions:
    """The world options of a condition such as ``"dim+moved"`` (module docs, item 2)."""
    opts = base or WorldOptions()
    for word in condition.split("+"):
        word = word.strip()
        if word in LIGHTING_PRESETS:
            opts = replace(opts, lighting=word)
        elif word == "moved":
            opts = replace(opts, scene_change=True)
        elif word == "person":
            opts = replace(opts, moving_obstacle=True)
        else:
            raise InvalidInputError(f"unknown condition {word!r} in {condition!r}; join words of "
                                    f"{', '.join(CONDITION_WORDS)} with '+'")
    return opts


@dataclass(frozen=True)
class LearningEvalConfig:
    layout: str = "lab-open"
    seed: int = 4
    #: one condition per pass; the furniture stays moved once moved (an office does not move it back)
    schedule: tuple[str, ...] = ("dim", "moved", "warm+moved", "one-light-off+moved", "dim+moved+person",
                                 "normal+moved", "warm+moved+person")
    missions: int = 4
    queries: int = 60
    methods: tuple[str, ...] = ("hybrid", "ikpca")
    floor_clearance_m: float = 0.3
    learning: LearningConfig = field(default_factory=LearningConfig)
    #: after each mission with learning on, the robot wanders to poses its memory does not cover
    #: (``--set wander.targets=0`` turns it off)
    wander: WanderConfig = field(default_factory=WanderConfig)
    #: with learning on, the memory learns its ways too (module docs; ``--set learn_routes=false``: views only)
    learn_routes: bool = True
    routes: RouteLearningConfig = field(default_factory=lambda: RouteLearningConfig(view_spacing_m=0.0))
    robot: RobotConfig = field(default_factory=RobotConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    #: a memory folder (memory.sqlite + truth.json); None: the world is explored first
    memory: str | None = None

    def validate(self) -> None:
        check_world(self.layout, self.seed, None, self.robot)
        if not self.schedule:
            raise InvalidInputError("the schedule needs at least one pass")
        for c in self.schedule:
            condition_options(c)
        if self.missions < 1 or self.queries < 1:
            raise InvalidInputError("missions and queries must be >= 1")
        from visnav.memory.experience import METHODS  # noqa: PLC0415

        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise InvalidInputError(f"unknown localization method {', '.join(bad) or '(none)'}; choose among "
                                    f"{', '.join(METHODS)}")
        self.learning.validate()
        self.wander.validate()
        self.routes.validate()
        self.navigation.validate()


def read_schedule(path) -> tuple[str, ...]:
    """The conditions of a schedule file: one per line (e.g. ``dim+moved``),
    blank lines and ``#`` comments ignored; InvalidInputError naming the
    line of an unknown condition, or for an unreadable or empty file."""
    try:
        lines = Path(path).read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"schedule {path}: cannot be read ({exc})") from None
    out = []
    for i, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        try:
            condition_options(text)
        except InvalidInputError as exc:
            raise InvalidInputError(f"schedule {path}, line {i}: {exc}") from None
        out.append(text)
    if not out:
        raise InvalidInputError(f"schedule {path} holds no condition")
    return tuple(out)


@dataclass(frozen=True)
class LearnConfig:
    """``visnav learn``: ``passes`` passes of ``missions`` missions in the
    world, learning on, each under the next condition of the schedule
    (``schedule_file`` when given, else ``schedule``; repeated when the
    passes outnumber it)."""

    layout: str | None = None
    seed: int = 0
    #: the memory folder to learn from (memory.sqlite + truth.json); it is copied, never written
    memory: str | None = None
    passes: int = 7
    schedule: tuple[str, ...] = LearningEvalConfig.schedule
    schedule_file: str | None = None
    missions: int = 4
    learning: LearningConfig = field(default_factory=LearningConfig)
    #: after each mission, the robot wanders to poses its memory does not cover (targets 0: it does not)
    wander: WanderConfig = field(default_factory=WanderConfig)
    #: the memory learns its ways too, as in :class:`LearningEvalConfig`
    learn_routes: bool = True
    routes: RouteLearningConfig = field(default_factory=lambda: RouteLearningConfig(view_spacing_m=0.0))
    robot: RobotConfig = field(default_factory=RobotConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)

    def conditions(self) -> tuple[str, ...]:
        """The condition of every pass."""
        base = read_schedule(self.schedule_file) if self.schedule_file else tuple(self.schedule)
        return tuple(base[k % len(base)] for k in range(self.passes))

    def validate(self) -> None:
        check_world(self.layout, self.seed, None, self.robot)
        if self.memory is None:
            raise InvalidInputError("learn needs --memory (a memory folder from visnav explore)")
        if self.passes < 1 or self.missions < 1:
            raise InvalidInputError("passes and missions must be >= 1")
        if not self.schedule_file and not self.schedule:
            raise InvalidInputError("the schedule needs at least one condition")
        for c in self.conditions():
            condition_options(c)
        self.learning.validate()
        self.wander.validate()
        self.routes.validate()
        self.navigation.validate()


def learn(cfg: LearnConfig, out_dir, *, progress: bool = True) -> dict:
    """Run the passes with learning on (module docs, item 3) on a copy of
    ``cfg.memory`` in ``<out_dir>/memory`` (memory.sqlite, and truth.json
    with the true poses of every view it now holds, for the evaluations);
    the given memory is never written. Returns per pass the navigation
    success, what the learner did, the views held and evicted."""
    t0 = time.perf_counter()
    cfg.validate()
    say = Progress("learn", progress)
    out = prepare_out_dir(out_dir)
    dest_dir = out / "memory"
    if (dest_dir / "memory.sqlite").exists():
        raise InvalidInputError(f"{dest_dir} holds a memory from an earlier run; use another --out")
    memory_dir, src, base_truth, cam_truth = open_eval_memory(cfg.layout, cfg.seed, cfg.robot, cfg.memory, out, say,
                                                              progress)
    src.db.copy_to(dest_dir / "memory.sqlite")
    truth = json.loads((memory_dir / "truth.json").read_text())
    with SimWorld(cfg.layout, cfg.seed, robot_config=cfg.robot) as w0:
        dests = pick_destinations(src, w0, Oracle(w0), base_truth, 250, 0.35, cfg.navigation.birdseye)
    dests = {d: int(src.info(d)["place"]) for d in dests}
    n0 = len(src)
    src.close()
    mem = VisualExperience.open(dest_dir / "memory.sqlite")
    try:
        loc = Localizer(mem)
        learner = SelectiveLearner(mem, loc, cfg.learning, forward_m=cfg.robot.camera.forward_m)
        ways = RouteLearner(mem, cfg.routes) if cfg.learn_routes and mem.floor_map() is not None else None
        conditions = cfg.conditions()
        run_cfg = replace(cfg, schedule=conditions)
        rng = np.random.default_rng([cfg.seed, 53])
        bar = say.bar(len(conditions), "passes")
        passes = []
        for k, condition in enumerate(conditions):
            before, gone = dict(learner.counts), len(learner.evicted)
            runs = _missions(run_cfg, k, mem, loc, base_truth, dests, learner, cam_truth, rng, say, ways)
            did = {a: n - before.get(a, 0) for a, n in learner.counts.items() if n - before.get(a, 0)}
            passes.append({"pass": k + 1, "condition": condition, "views": len(mem), "learner": did,
                           "evicted": learner.evicted[gone:],
                           "navigation_success": float(np.mean([r["success"] for r in runs])), "missions": runs})
            bar.step(f"pass {k + 1} ({condition}): navigation {passes[-1]['navigation_success']:.2f}; "
                     f"{len(mem)} views; " + ", ".join(f"{a} {n}" for a, n in did.items()))
        bar.close()
        truth["view_base_pose"] = [np.asarray(base_truth[v], float).tolist() for v in mem.view_ids]
        truth["view_camera_pose"] = [np.asarray(cam_truth[v], float).tolist() for v in mem.view_ids]
        result = {"passes": passes, "views_start": n0, "views_end": len(mem), "budget_views": learner.max_views,
                  "learnt_views": sum(st["origin"] == "learnt" for st in mem.view_stats().values()),
                  "evicted_views": len(learner.evicted), "memory": str(memory_dir), "learnt_memory": str(dest_dir),
                  "world": {"layout": cfg.layout, "seed": cfg.seed}, "schedule": list(conditions),
                  "wall_time_s": time.perf_counter() - t0, "versions": versions()}
    finally:
        mem.close()
    tmp = dest_dir / "truth.json.part"
    tmp.write_text(json.dumps(truth))
    shutil.move(tmp, dest_dir / "truth.json")
    return result


def _pass_options(schedule, k: int) -> WorldOptions:
    """Pass ``k``'s world: its condition, with the furniture moved if any earlier pass moved it."""
    opts = condition_options(schedule[k])
    if any("moved" in c.split("+") for c in schedule[:k]):
        opts = replace(opts, scene_change=True)
    return opts


def _localization(localizer: Localizer, images, cams, view_cams: dict, methods,
                  within: tuple[float, float]) -> tuple[dict, dict, float]:
    """``(nearest, close, covered)`` for queries ``images`` with true
    cameras ``cams`` (n, 3) (world frame): each method's rate of queries
    whose retrieved view is the one nearest the query's true camera
    (``eval localization``'s rule), its rate of queries whose retrieved
    view's true camera is within ``within`` = (metres, degrees) of the
    query's (module docs, item 4), and the fraction of queries with any
    view that close (the most any method can reach on this memory)."""
    ids = localizer.memory.view_ids
    V = np.array([view_cams[v] for v in ids])
    near_ok = poses_within(cams, V, *within)  # (queries, views)
    out, close = {}, {}
    for m in methods:
        ok = hit = 0
        for q, (img, cam) in enumerate(zip(images, cams)):
            try:
                vid = localizer.localize(img, m).view_id
            except LocalizationError:
                continue
            ok += ids.index(vid) in set(correct_views(cam, V).tolist())
            hit += bool(near_ok[q, ids.index(vid)])
        out[m] = ok / len(images)
        close[m] = hit / len(images)
    return out, close, float(near_ok.any(axis=1).mean())


def _render(layout, seed, options, robot_cfg, poses) -> tuple[list, np.ndarray]:
    with SimWorld(layout, seed, options, robot_config=robot_cfg) as world:
        oracle = Oracle(world)
        images, cams = [], []
        for p in poses:
            world.place_robot(p, 0.0)
            images.append(world.render("head"))
            cams.append(oracle.camera_pose_2d())
    return images, np.array(cams)


def _missions(cfg, k: int, exp: VisualExperience, localizer: Localizer, base_truth: dict, dests: dict, learner,
              view_cams: dict, rng, say, ways: RouteLearner | None = None) -> list[dict]:
    """Pass ``k``'s missions in its world; frames go to ``learner`` when
    given, and each mission's result to ``ways`` (the route learner). ``dests``: ``{destination view: its place}``; a destination that
    learning evicted is stood in for by its place's first view (every place
    keeps one). ``base_truth`` and ``view_cams`` gain the true base
    and camera pose of every view learnt (they score it, and a learnt
    memory's truth.json holds them)."""
    world = SimWorld(cfg.layout, cfg.seed, _pass_options(cfg.schedule, k), robot_config=cfg.robot)
    oracle = Oracle(world)
    body = cfg.robot.base_radius_m + cfg.navigation.corridor_margin_m
    runs = []
    for m in range(cfg.missions):
        places = first_view_per_place(exp, [v for v in exp.view_ids if v in base_truth])
        goals = {d: d if d in exp else places[dests[d]] for d in dests}
        # a mission the pass's world allows: moved furniture may stand on a stored place (oracle)
        open_goals = [d for d, g in goals.items() if goal_reachability(oracle, base_truth[g], body)["goal_reachable"]]
        dest = (open_goals or list(dests))[int(rng.integers(len(open_goals or dests)))]
        goal = goals[dest]
        far = [v for v in places.values() if np.hypot(*(base_truth[v][:2] - base_truth[goal][:2])) > 1.5
               and oracle.clearance_at(*base_truth[v][:2]) >= body]
        start = base_truth[int(rng.choice(far))] if far else base_truth[places[min(places)]]
        world.reset(tuple(start))
        truth = TruthRecorder(SimRobot(world, int(rng.integers(1 << 30))), oracle)

        def on_fix(frame, pose_M, registered_on=None, truth=truth) -> bool:
            d = learner.observe(frame, pose_M, registered_on)
            if d.learnt:  # the learnt view's true poses, for scoring
                rec = truth.captures[(round(frame.timestamp_s, 6), round(frame.pan_rad, 3))]
                view_cams[d.view_id] = np.asarray(rec["camera"], float)
                base_truth[d.view_id] = np.asarray(rec["base"], float)
            return d.learnt

        nav = Navigator(truth, exp, cfg.navigation, localizer=localizer, on_fix=on_fix if learner else None)
        res = nav.navigate(goal)
        learnt_ways = ways.learn(res).to_dict() if ways is not None else None
        sc = score_run(base_truth[goal], oracle.robot_pose())
        ok = sc["translational_error_mm"] <= SUCCESS_MM and sc["rotational_error_deg"] <= SUCCESS_DEG and \
            not truth.bumps
        bumps = len(truth.bumps)
        wandered = None
        if learner is not None and cfg.wander.targets and nav.T_M_F is not None and exp.floor_map() is not None:
            wandered = Wanderer(nav, cfg.wander, on_frame=lambda f, fix: on_fix(f, fix.pose_M, fix.view_id)).wander()
            wandered = wandered.to_dict()
            wandered["collisions"] = len(truth.bumps) - bumps
        if learner is not None:
            learner.settle()  # between missions: evictions to the budget
        runs.append({"goal_view": goal, **sc, "success": bool(ok), "collisions": bumps, "reason": res.reason,
                     "goals_left_out": len(dests) - len(open_goals), "blocked_edges": res.blocked_edges,
                     "detours": res.detours, "sim_time_s": res.time_s, "path_length_m": res.path_length_m,
                     "avoidances": res.avoidances, "relocalizations": res.relocalizations,
                     **({"ways": learnt_ways} if learnt_ways is not None else {}),
                     **({"wander": wandered} if wandered is not None else {})})
        say(f"pass {k + 1} mission {m + 1}: {'ok' if ok else 'MISS'} {sc['translational_error_mm']:.0f} mm "
            f"({res.reason}); " + (f"wandered to {wandered['visited']} poses, learnt {wandered['learnt']}; "
                                   if wandered else "") + f"memory {len(exp)} views")
    world.close()
    return runs


def eval_learning(cfg: LearningEvalConfig, out_dir, *, memory_dir=None, progress: bool = True) -> dict:
    """Run the protocol (module docs); writes ``learning.json`` and ``learning.png`` into ``out_dir``."""
    t0 = time.perf_counter()
    say = Progress("eval learning", progress)
    out = prepare_out_dir(out_dir)
    memory_dir, off, base_truth, cam_truth = open_eval_memory(cfg.layout, cfg.seed, cfg.robot, memory_dir, out, say,
                                                              progress)
    say(f"copying {memory_dir / 'memory.sqlite'} for learning; the original stays as it is (learning off)")
    learn_dir = out / "memory-learning"
    if (learn_dir / "memory.sqlite").exists():
        raise InvalidInputError(f"{learn_dir} holds a learning memory from an earlier run; use another --out")
    off.db.copy_to(learn_dir / "memory.sqlite")
    on = VisualExperience.open(learn_dir / "memory.sqlite")
    loc_on, loc_off = Localizer(on), Localizer(off)
    learner = SelectiveLearner(on, loc_on, cfg.learning, forward_m=cfg.robot.camera.forward_m)
    ways = RouteLearner(on, cfg.routes) if cfg.learn_routes and on.floor_map() is not None else None
    cams_on, cams_off = dict(cam_truth), dict(cam_truth)
    base_on = dict(base_truth)  # gains the learnt views
    rng = np.random.default_rng([cfg.seed, 51])
    say(f"{len(off)} views; drawing {cfg.queries} floor queries and the mission goals")
    with SimWorld(cfg.layout, cfg.seed, robot_config=cfg.robot) as w0:
        oracle0 = Oracle(w0)
        poses = floor_query_poses(oracle0, cfg.queries, cfg.floor_clearance_m, rng)
        dests = pick_destinations(off, w0, oracle0, base_truth, 250, 0.35, cfg.navigation.birdseye, localizer=loc_off)
    dests = {d: int(off.info(d)["place"]) for d in dests}
    passes = []
    bar = say.bar(len(cfg.schedule), "passes")
    images, cams = _render(cfg.layout, cfg.seed, _pass_options(cfg.schedule, 0), cfg.robot, poses)
    within = (cfg.learning.place_tolerance_m, cfg.learning.heading_tolerance_deg)

    def score(loc, view_cams, tag: str, images, cams) -> dict:
        near, close, covered = _localization(loc, images, cams, view_cams, cfg.methods, within)
        return {f"localization_{tag}": near, f"localization_within_{tag}": close, f"covered_{tag}": covered}

    d_on, d_off = score(loc_on, cams_on, "on", images, cams), score(loc_off, cams_off, "off", images, cams)
    day0 = {"on": d_on["localization_on"], "off": d_off["localization_off"],
            "within_on": d_on["localization_within_on"], "within_off": d_off["localization_within_off"],
            "covered_on": d_on["covered_on"], "covered_off": d_off["covered_off"]}
    say(f"day 0 under {cfg.schedule[0]}: " + ", ".join(f"{m} {r:.2f}" for m, r in day0["off"].items()))
    for k, condition in enumerate(cfg.schedule):
        runs = _missions(cfg, k, on, loc_on, base_on, dests, learner, cams_on, rng, say, ways)
        nxt = min(k + 1, len(cfg.schedule) - 1)
        images, cams = _render(cfg.layout, cfg.seed, _pass_options(cfg.schedule, nxt), cfg.robot, poses)
        rec = {"pass": k + 1, "condition": condition, "measured_under": cfg.schedule[nxt],
               "navigation_success": float(np.mean([r["success"] for r in runs])), "missions": runs,
               **score(loc_on, cams_on, "on", images, cams), **score(loc_off, cams_off, "off", images, cams),
               "views_on": len(on), "views_off": len(off), "learner": dict(learner.counts),
               "evicted_on": len(learner.evicted)}
        passes.append(rec)
        bar.step(f"pass {k + 1} ({condition}): navigation {rec['navigation_success']:.2f}; " + ", ".join(
            f"{m} {rec['localization_on'][m]:.2f} on / {rec['localization_off'][m]:.2f} off" for m in cfg.methods)
            + f"; within {within[0]} m / {within[1]:.0f} deg: " + ", ".join(
            f"{m} {rec['localization_within_on'][m]:.2f} on / {rec['localization_within_off'][m]:.2f} off"
            for m in cfg.methods) + f"; {len(on)} views")
    bar.close()
    result = {"day0": day0, "passes": passes, "budget_views": learner.max_views,
              "within": {"metres": within[0], "degrees": within[1]},
              "memory": str(memory_dir), "learning_memory": str(learn_dir / "memory.sqlite"),
              "world": {"layout": cfg.layout, "seed": cfg.seed}, "schedule": list(cfg.schedule),
              "thesis": {"kpca_to_ikpca_percent": [[81, 85], [83, 88]]},
              "wall_time_s": time.perf_counter() - t0, "versions": versions()}
    on.close()
    off.close()
    write_json(out / "learning.json", result)
    _plot(result, cfg.methods, out / "learning.png")
    return result


def _plot(result: dict, methods, path: Path) -> None:
    """Rates against pass by both rules (module docs, items 4-5), with
    learning on and off, and the memory's size; a result without the
    within-tolerance rule (written before it was measured) gets two panels."""
    from visnav.experiments.figures import plt  # noqa: PLC0415

    passes = result["passes"]
    x = [0] + [p["pass"] for p in passes]
    within = "within" in result
    fig, axes = plt.subplots(1, 3 if within else 2, figsize=(17 if within else 12, 4.2), layout="constrained")
    a, b = axes[0], axes[-1]
    colours = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
    panels = [(a, "", "on", "off")] + ([(axes[1], "within_", "within_on", "within_off")] if within else [])
    for ax, key, d_on, d_off in panels:
        for m, colour in zip(methods, colours):
            ax.plot(x, [result["day0"][d_on][m]] + [p[f"localization_{key}on"][m] for p in passes], "o-",
                    color=colour, label=f"{m}, learning on")
            ax.plot(x, [result["day0"][d_off][m]] + [p[f"localization_{key}off"][m] for p in passes], "s--",
                    color=colour, alpha=0.6, label=f"{m}, learning off")
        ax.set_xticks(x)
        ax.set_xlabel("pass (0: day 0)")
        ax.set_ylim(0, 1.02)
    a.set_ylabel("queries localized at the nearest view")
    a.set_title("localization under the next pass's condition: the nearest view", fontsize=9)
    for j, (lo, hi) in enumerate(result["thesis"]["kpca_to_ikpca_percent"]):
        xpos = len(passes) + 0.15 + 0.2 * j
        a.annotate("", (xpos, hi / 100), (xpos, lo / 100), arrowprops={"arrowstyle": "->", "color": "#777777"})
    a.text(len(passes) + 0.5, 0.78, "the thesis:\nKPCA -> IKPCA\n81 -> 85 %,\n83 -> 88 %", fontsize=7,
           color="#555555", va="top")
    a.set_xlim(-0.2, len(passes) + 1.2)
    a.legend(fontsize=7)
    if within:
        c, w = axes[1], result["within"]
        c.plot(x, [result["day0"]["covered_on"]] + [p["covered_on"] for p in passes], ":", color="#444444",
               label="queries with a view that close, learning on")
        c.plot(x, [result["day0"]["covered_off"]] + [p["covered_off"] for p in passes], ":", color="#aaaaaa",
               label="the same, learning off")
        c.set_ylabel(f"retrieved view within {w['metres']:g} m and {w['degrees']:g} deg")
        c.set_title("the same queries: a rule that does not tighten as the memory grows", fontsize=9)
        c.legend(fontsize=7)
    b.plot(x, [result["passes"][0]["views_off"]] + [p["views_on"] for p in passes], "o-", label="learning on")
    b.axhline(result["budget_views"], color="#777777", ls=":", label="view budget")
    b.plot(x, [p["views_off"] for p in passes[:1]] * len(x), "s--", label="learning off")
    b.set_xticks(x)
    b.set_xlabel("pass")
    b.set_ylabel("views in the memory")
    b.legend(fontsize=7)
    wd = result["world"]
    fig.suptitle(f"learning over {len(passes)} passes: {wd['layout']} seed {wd['seed']}", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
