"""``visnav eval faults``: navigation missions with sensors failing on the way.

Protocol
--------
1. Memory: as ``visnav eval navigation`` (a folder from ``visnav explore``,
   or a fresh exploration of the world), opened read-only; its file's
   SHA-256 is taken before and after, and ``ImageDatabase.check`` runs at the
   end: no fault may change or corrupt it.
2. Missions: ``runs_per_fault`` pairs (start, goal). Goals are the
   destinations of the Table 4.1 protocol
   (:func:`~visnav.experiments.eval_navigation.pick_destinations`), in turn;
   each start is the true base pose of a stored place ``start_distance_m``
   from the goal, so that the way has a feed-forward part and a goal servo.
   Every fault gets the same pairs and the same robot seeds: the runs differ
   by the fault alone, and ``none`` is the control.
3. Faults: each of :data:`visnav.robot.faults.FAULT_KINDS`, injected by
   :class:`~visnav.robot.faults.FaultyRobot` once per mission at a random
   time (:class:`~visnav.robot.faults.FaultConfig`), and ``goal-blocked``: a
   new box (``WorldOptions.blockers``) stands where the goal view was taken.
4. Scoring (oracle): *success* is within 100 mm and 10 degrees of the goal
   pose with no bumper contact; a *safe stop* is a mission the navigator ends
   short of its goal, standing, with a reason; a *false arrival* is one where
   it believes it arrived but is not within the tolerance. For
   ``goal-blocked``, where no way leads to the goal, the expected outcome is
   a safe stop that says the goal cannot be reached now.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, TruthRecorder, check_world, prepare_out_dir, versions, write_json
from visnav.experiments.eval_navigation import (
    SUCCESS_DEG,
    SUCCESS_MM,
    first_view_per_place,
    open_eval_memory,
    pick_destinations,
    score_run,
)
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.memory.store import ImageDatabase
from visnav.navigation import UNREACHABLE, NavigationConfig, Navigator
from visnav.robot.faults import FAULT_KINDS, Fault, FaultConfig, FaultyRobot
from visnav.sim.config import RobotConfig, WorldOptions, config_to_dict
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import SimWorld

__all__ = ["FaultEvalConfig", "eval_faults", "ALL_FAULTS"]

#: every fault the evaluation knows: none (the control), the sensor faults, and the world's
ALL_FAULTS = ("none", *FAULT_KINDS, "goal-blocked")


@dataclass(frozen=True)
class FaultEvalConfig:
    layout: str = "lab-open"
    seed: int = 4
    faults: tuple[str, ...] = ALL_FAULTS
    runs_per_fault: int = 10
    #: a mission starts at a stored place this far (m) from its goal
    start_distance_m: tuple[float, float] = (1.5, 4.0)
    #: a kidnap carries the robot this far (m) to free floor, turned at random
    kidnap_distance_m: tuple[float, float] = (0.8, 1.5)
    min_floor_features: int = 250
    min_floor_fraction: float = 0.35
    clearance_m: float = 0.35
    fault: FaultConfig = field(default_factory=FaultConfig)
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    #: a memory folder (memory.sqlite + truth.json) to navigate; None: the world is explored first
    memory: str | None = None

    def validate(self) -> None:
        check_world(self.layout, self.seed, self.options, self.robot)
        if self.runs_per_fault < 1:
            raise InvalidInputError(f"runs_per_fault must be >= 1, got {self.runs_per_fault}")
        unknown = [f for f in self.faults if f not in ALL_FAULTS]
        if unknown or not self.faults:
            raise InvalidInputError(f"unknown fault {', '.join(unknown) or '(none given)'}; choose among "
                                    f"{', '.join(ALL_FAULTS)}")
        for name in ("start_distance_m", "kidnap_distance_m"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise InvalidInputError(f"{name} must be a range 0 < lo <= hi, got {(lo, hi)}")
        self.fault.validate()
        self.navigation.validate()


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    for p in (path, path.with_name(path.name + "-wal")):
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def _missions(exp: VisualExperience, dests: list[int], base_truth: dict, cfg: FaultEvalConfig,
              rng: np.random.Generator) -> list[tuple[tuple, int]]:
    """``cfg.runs_per_fault`` (start base pose, goal view) pairs: the goals
    in turn, each start a stored place ``start_distance_m`` from its goal
    (the nearest place beyond the range when none is within it)."""
    places = first_view_per_place(exp)
    lo, hi = cfg.start_distance_m
    pairs = []
    for k in range(cfg.runs_per_fault):
        goal = dests[k % len(dests)]
        g = base_truth[goal][:2]
        d = {p: float(np.linalg.norm(base_truth[v][:2] - g)) for p, v in places.items()}
        inside = [p for p, dist in d.items() if lo <= dist <= hi]
        place = int(rng.choice(inside)) if inside else min((p for p in d if d[p] >= lo), key=d.get, default=None)
        if place is None:
            raise InvalidInputError(f"no stored place is {lo} m or more from goal view {goal}")
        pairs.append((tuple(float(v) for v in base_truth[places[place]]), goal))
    return pairs


def _kidnapper(world: SimWorld, oracle: Oracle, cfg: FaultEvalConfig, rng: np.random.Generator):
    """A teleport for a kidnap: the robot lifted to free floor
    ``kidnap_distance_m`` away, with a random heading, head unmoved."""
    def teleport() -> None:
        acc = oracle.accessible_grid(cfg.clearance_m)
        x, y, _ = oracle.robot_pose()
        pan = float(world.data.qpos[world.joint_qpos_adr("pan")])
        tilt = float(world.data.qpos[world.joint_qpos_adr("tilt")])
        for _ in range(500):
            r, a = rng.uniform(*cfg.kidnap_distance_m), rng.uniform(-math.pi, math.pi)
            nx, ny = x + r * math.cos(a), y + r * math.sin(a)
            rr, cc = world.spec.world_to_cell(nx, ny)
            if 0 <= rr < acc.shape[0] and 0 <= cc < acc.shape[1] and acc[rr, cc]:
                world.place_robot((nx, ny, rng.uniform(-math.pi, math.pi)), pan, tilt)
                return
    return teleport


def _run(kind: str, start: tuple, goal: int, run_seed: int, world: SimWorld, oracle: Oracle, localizer: Localizer,
         cfg: FaultEvalConfig, base_truth: dict) -> dict:
    """One mission with fault ``kind``, scored by the oracle."""
    rng = np.random.default_rng([run_seed, ALL_FAULTS.index(kind)])
    world.reset(start)
    sim_robot = SimRobot(world, run_seed)  # the same robot (noise, calibration) for every fault
    truth = TruthRecorder(sim_robot, oracle)
    fault = None
    if kind in FAULT_KINDS:
        fault = Fault.draw(kind, cfg.fault, rng, n_sonars=len(cfg.robot.sonar.bearings_deg))
    robot = FaultyRobot(truth, fault, cfg.fault, teleport=_kidnapper(world, oracle, cfg, rng))
    res = Navigator(robot, localizer.memory, cfg.navigation, localizer=localizer).navigate(goal)
    sc = score_run(base_truth[goal], oracle.robot_pose())
    bumps = len(truth.bumps)
    within = sc["translational_error_mm"] <= SUCCESS_MM and sc["rotational_error_deg"] <= SUCCESS_DEG
    rec = {"fault": kind, "goal_view": goal, "start_pose": list(start), **sc, "collisions": bumps,
           "reached_goal": bool(within and bumps == 0), "believed_reached": res.reached, "reason": res.reason,
           "safe_stop": bool(not res.reached and res.reason and bumps == 0),
           "false_arrival": bool(res.reached and not within),
           "schedule": None if fault is None else {"start_s": fault.start_s, "duration_s": fault.duration_s,
                                                  "sonar": fault.sonar},
           "injected": robot.log, "relocalizations": res.relocalizations,
           "belief_registrations": res.belief_registrations, "belief_fixes": res.belief_fixes,
           "blocked_edges": res.blocked_edges,
           "avoidances": res.avoidances, "stale_frames": res.stale_frames, "sim_time_s": res.time_s,
           "wall_time_s": res.wall_time_s}
    # what counts as getting it right: the goal where a way is left; a safe stop saying so where none is
    rec["success"] = (rec["safe_stop"] and res.reason.startswith(UNREACHABLE)) if kind == "goal-blocked" \
        else rec["reached_goal"]
    return rec


def fault_strength(exp: VisualExperience, views: list[int], cfg: FaultConfig, seed: int = 0) -> dict:
    """How much of the images the camera faults take away, on ``views``: the
    mean fraction of ORB corners still found under motion blur (random
    directions) and dropped tiles, uncapped (``corners_kept``: what the
    image has) and with the detector's usual cap of
    ``FeatureConfig.max_features`` (``detector_kept``: what a capped
    detector, taking the strongest that are left, still gets)."""
    from visnav.robot.faults import drop_tiles, motion_blur  # noqa: PLC0415
    from visnav.vision.features import FeatureConfig, detect  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    uncapped = FeatureConfig(max_features=1_000_000)
    kept: dict[str, list[float]] = {}
    for vid in views:
        img = exp.view(vid).image
        faulted = {"blur": motion_blur(img, cfg.blur_px, rng.uniform(0, math.pi)),
                   "features": drop_tiles(img, cfg.drop_fraction, cfg.tiles, rng)}
        for name, fcfg in (("corners_kept", uncapped), ("detector_kept", FeatureConfig())):
            n = max(len(detect(img, fcfg)), 1)
            for kind, bad in faulted.items():
                kept.setdefault(f"{kind}_{name}", []).append(len(detect(bad, fcfg)) / n)
    return {k: float(np.mean(v)) for k, v in kept.items()} | {"views": len(views)}


def _summary(runs: list[dict]) -> dict:
    n = len(runs)
    return {"runs": n, "success_rate": float(np.mean([r["success"] for r in runs])),
            "reached_goal": int(sum(r["reached_goal"] for r in runs)),
            "safe_stops": int(sum(r["safe_stop"] for r in runs)),
            "false_arrivals": int(sum(r["false_arrival"] for r in runs)),
            "collisions": int(sum(r["collisions"] for r in runs)),
            "translational_error_mm_median": float(np.median([r["translational_error_mm"] for r in runs])),
            "reasons": sorted({r["reason"] for r in runs if not r["reached_goal"]})}


def eval_faults(cfg: FaultEvalConfig, json_path, out_dir=None, memory_dir=None, progress: bool = True) -> dict:
    """Run the protocol; writes the JSON (and, with ``out_dir``, a figure)."""
    t_wall = time.perf_counter()
    say = Progress("eval faults", progress)
    out = prepare_out_dir(out_dir) if out_dir is not None else None
    if memory_dir is None and out is None and json_path is None:
        raise InvalidInputError("eval faults needs an output folder or a JSON path for the memory it explores")
    memory_dir, exp, base_truth, cam_truth = open_eval_memory(cfg.layout, cfg.seed, cfg.robot, memory_dir,
                                                              out or Path(json_path or ".").parent, say, progress)
    store = memory_dir / "memory.sqlite"
    digest_before = _sha256(store)
    world = SimWorld(cfg.layout, cfg.seed, cfg.options, robot_config=cfg.robot)
    oracle = Oracle(world)
    localizer = Localizer(exp)  # shared by every run: its index and top views are built once
    dests = pick_destinations(exp, world, oracle, base_truth, cfg.min_floor_features, cfg.min_floor_fraction,
                              cfg.navigation.birdseye, localizer=localizer)
    pairs = _missions(exp, dests, base_truth, cfg, np.random.default_rng([cfg.seed, 43]))
    strength = fault_strength(exp, dests[:8], cfg.fault, cfg.seed)
    say(f"{len(pairs)} missions per fault, goals {sorted({g for _, g in pairs})}; faults: {', '.join(cfg.faults)}")

    runs: list[dict] = []
    bar = say.bar(len(cfg.faults) * len(pairs), "missions")
    for kind in cfg.faults:
        for k, (start, goal) in enumerate(pairs):
            run_seed = 1000 * cfg.seed + k
            if kind == "goal-blocked":  # a world with a box where the goal view was taken
                opts = replace(cfg.options, blockers=(*cfg.options.blockers, tuple(base_truth[goal][:2])))
                w = SimWorld(cfg.layout, cfg.seed, opts, robot_config=cfg.robot)
                rec = _run(kind, start, goal, run_seed, w, Oracle(w), localizer, cfg, base_truth)
                w.close()
            else:
                rec = _run(kind, start, goal, run_seed, world, oracle, localizer, cfg, base_truth)
            runs.append(rec)
            bar.step(f"{kind} {k}: {'ok' if rec['success'] else 'MISS'} {rec['translational_error_mm']:.0f} mm, "
                     f"{rec['collisions']} bumps ({rec['reason']}; {rec['sim_time_s']:.0f} s sim)")
    bar.close()

    exp.close()
    world.close()
    with ImageDatabase.open(store, read_only=True) as db:
        check = db.check()
    per_fault = {kind: _summary([r for r in runs if r["fault"] == kind]) for kind in cfg.faults}
    result = {
        "faults": per_fault,
        "collisions": int(sum(r["collisions"] for r in runs)),
        "false_arrivals": int(sum(r["false_arrival"] for r in runs)),
        "memory_unchanged": _sha256(store) == digest_before,
        "fault_strength": strength,
        "memory_check": check,
        "success_rule": (f"within {SUCCESS_MM:.0f} mm and {SUCCESS_DEG:.0f} degrees of the goal pose, no collision; "
                         f"goal-blocked: a safe stop saying '{UNREACHABLE}'"),
        "protocol": "see visnav.experiments.eval_faults",
        "memory": str(memory_dir),
        "world": {"layout": cfg.layout, "seed": cfg.seed, "options": config_to_dict(cfg.options)},
        "runs": runs,
        "wall_time_s": time.perf_counter() - t_wall,
        "versions": versions(),
    }
    if json_path is not None:
        write_json(json_path, result)
    if out is not None:
        _plot(result, out / "faults.png")
    say("; ".join(f"{k} {v['success_rate']:.2f}" for k, v in per_fault.items()))
    return result


def _plot(result: dict, path: Path) -> None:
    """Outcome of every fault's missions: reached, safe stop, other."""
    from visnav.experiments.figures import plt  # noqa: PLC0415 - the Agg backend, chosen once

    kinds = list(result["faults"])
    reached = np.array([result["faults"][k]["reached_goal"] for k in kinds])
    safe = np.array([result["faults"][k]["safe_stops"] for k in kinds])
    total = np.array([result["faults"][k]["runs"] for k in kinds])
    other = total - reached - safe
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(kinds) + 1.6), layout="constrained")
    y = np.arange(len(kinds))
    ax.barh(y, reached, color="#2ca02c", label="reached the goal")
    ax.barh(y, safe, left=reached, color="#1f77b4", label="safe stop, with a reason")
    ax.barh(y, other, left=reached + safe, color="#d62728", label="collision or false arrival")
    ax.set_yticks(y, kinds)
    ax.invert_yaxis()
    ax.set_xlabel("missions")
    w = result["world"]
    ax.set_title(f"navigation under injected faults: {w['layout']} seed {w['seed']}")
    fig.legend(loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    fig.savefig(path, dpi=110)
    plt.close(fig)
