"""``visnav reproduce``: every stage that stands for a result of the thesis,
with fixed seeds, in one command.

A :class:`Step` is one thesis result: the registered stage that measures
it, the config it runs with (a quick one and a full one), and the steps
whose output it needs (the localization and navigation evaluations use the
memory the exploration step built). :data:`STEPS` lists them in the order
of the thesis; a new experiment joins the reproduction by
:func:`register_step`.

:func:`reproduce` runs the steps over the machine's cores
(:class:`concurrent.futures.ProcessPoolExecutor`, a fresh interpreter per
worker, since the simulator's GL context cannot be forked), each into
``out/<step>/`` with its ``result.json`` and its log. A step whose
``result.json`` already holds the same stage, the same config and the same
code version (the git commit of a clean checkout, else the package
version) is not run again. A step that fails is recorded with its error and
the others go on; the steps that need it are marked as not run.
``out/reproduce.json`` says what happened to every step; ``visnav report``
renders all of it (:mod:`visnav.experiments.report`).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from visnav.errors import VisnavError
from visnav.experiments.common import Progress, write_json
from visnav.experiments.stages import ReproduceConfig
from visnav.experiments.tasks import code_version, done_before, executor, run_task

__all__ = ["STEPS", "Step", "ReproduceConfig", "register_step", "reproduce", "default_data_dir", "REPRODUCE_FILE"]

REPRODUCE_FILE = "reproduce.json"
#: the quick run's learning: two passes of two missions through a changed world, 20 queries each
QUICK_LEARNING = {"schedule": ("dim+moved", "warm+moved+person"), "missions": 2, "queries": 20}
#: the quick run's random large displacements for the path planner (the full run: 200)
QUICK_RANDOM_STARTS = 40
SKIP = "skip"  # a step's config factory returns (SKIP, why) when it cannot run here


@dataclass(frozen=True)
class Step:
    """One thesis result and the stage run that measures it.

    ``config(quick, out_root, data_root)`` returns the stage's config,
    ``None`` for a step that only the full run makes, or ``(SKIP, why)``
    when it cannot run here (its data is absent). ``needs`` are the names
    of the steps whose output folders the config reads.
    """

    name: str
    stage: str
    thesis: str
    config: Callable[[bool, Path, Path | None], Any]
    needs: tuple[str, ...] = ()
    #: what visnav means to reach on it, in one line
    target: str = ""
    #: rough wall minutes on one core of this machine (full run, quick run): only to start the longest chains first
    minutes: float = 1.0
    quick_minutes: float = 1.0


#: every step of the reproduction, in the thesis's order
STEPS: dict[str, Step] = {}


def register_step(step: Step) -> Step:
    """Add ``step`` to :data:`STEPS` (a name registered twice is a bug)."""
    if step.name in STEPS and STEPS[step.name] is not step:
        raise ValueError(f"reproduce step {step.name!r} is registered twice")
    STEPS[step.name] = step
    return step


def default_data_dir() -> Path | None:
    """The real image sets: ``$VISNAV_DATA``, else ``shared/data`` beside
    the checkout (where the tests look too); None when neither exists."""
    env = os.environ.get("VISNAV_DATA")
    if env:
        return Path(env)
    beside = Path(__file__).resolve().parents[4] / "shared" / "data"
    return beside if beside.is_dir() else None


# ---------------------------------------------------------------- the thesis's results
def _steps() -> None:
    from visnav.experiments.eval_learning import LearningEvalConfig  # noqa: PLC0415
    from visnav.experiments.eval_localization import LocalizationEvalConfig  # noqa: PLC0415
    from visnav.experiments.eval_navigation import NavigationEvalConfig  # noqa: PLC0415
    from visnav.experiments.eval_planning import PlanningEvalConfig  # noqa: PLC0415
    from visnav.experiments.eval_routes import RouteEvalConfig  # noqa: PLC0415
    from visnav.experiments.explore import ExploreConfig  # noqa: PLC0415
    from visnav.experiments.planning_compare import RandomSetConfig  # noqa: PLC0415
    from visnav.experiments.servo_nonrigid import RenderedServoConfig  # noqa: PLC0415
    from visnav.experiments.servo_visibility import VisibilityServoConfig  # noqa: PLC0415
    from visnav.experiments.stages import (  # noqa: PLC0415
        BenchGeometryConfig,
        BenchLearningConfig,
        EssentialServoEvalConfig,
        ExplorationEvalConfig,
        HomographyEvalConfig,
        NonRigidServoConfig,
        ServoSimConfig,
    )
    from visnav.navigation import NavigationConfig  # noqa: PLC0415

    world = {"layout": "lab-cluttered", "seed": 0}

    def memory(root: Path) -> str:
        return str(root / "ch3-exploration")

    def oxford(quick, root, data):
        graf = data / "oxford_affine" / "graf" if data else None
        if graf is None or not graf.is_dir():
            return (SKIP, "the Oxford graf pairs are not here (see shared/data/oxford_affine/SOURCE.md; --data DIR)")
        return HomographyEvalConfig(dataset=str(graf))

    register_step(Step("ch3-exploration", "explore",
                       "Ch. 3: exploration from images (Figs. 3.4-3.9: horizons and distances, the floor map, "
                       "coverage and time)",
                       lambda quick, root, data: ExploreConfig(**world),
                       target="the whole reachable floor seen (coverage >= 0.95), no collision", minutes=7, quick_minutes=7))
    register_step(Step("ch3-exploration-worlds", "eval exploration",
                       "Ch. 3: coverage, collisions and time of exploration on one more world of each layout "
                       "(the thesis explored its two labs)",
                       lambda quick, root, data: None if quick else ExplorationEvalConfig(seeds=(1,)),
                       target="coverage >= 0.95 on every world, no collision", minutes=14))
    register_step(Step("ch4-localization", "eval localization",
                       "Ch. 4.2-4.3: localization by retrieval (rates, Fig. 4.6 eigenvalue sweep, Fig. 4.7 examples)",
                       lambda quick, root, data: LocalizationEvalConfig(**world, memory=memory(root),
                                                                        queries_per_set=15 if quick else 60),
                       needs=("ch3-exploration",), target="route queries at or above the thesis's 81-83 %",
                       minutes=5, quick_minutes=2))
    register_step(Step("ch4-table-4.1", "eval navigation",
                       "Ch. 4.4: navigation to goal views (Table 4.1, Figs. 4.8 and 4.13-4.15)",
                       lambda quick, root, data: NavigationEvalConfig(
                           **world, memory=memory(root), destinations=2 if quick else 8,
                           starts_per_destination=2 if quick else 10, missions=1 if quick else 4),
                       needs=("ch3-exploration",),
                       target="success >= 0.95 within 100 mm and 10 deg, errors below the thesis's 74-102 mm",
                       minutes=20, quick_minutes=2))
    register_step(Step("ch4-table-4.1-thesis", "eval navigation",
                       "Ch. 4.4 Table 4.1 with the thesis's own pipeline (KPCA retrieval, the image homography to the "
                       "goal view, its decomposition), drawn beside visnav's floor registration",
                       lambda quick, root, data: NavigationEvalConfig(
                           **world, memory=memory(root), destinations=2 if quick else 8,
                           starts_per_destination=2 if quick else 10, missions=0,
                           navigation=NavigationConfig(servo="thesis"), compare=str(root / "ch4-table-4.1")),
                       needs=("ch3-exploration", "ch4-table-4.1"),
                       target="within the thesis's 74-102 mm and 4-7 deg or better, where the goal view's homography holds",
                       minutes=20, quick_minutes=2))
    register_step(Step("ch4-table-4.1-essential", "eval navigation",
                       "Ch. 4.4 Table 4.1 with the essential matrix for goal views that are not one plane "
                       "(the scene triangulated, PnP on it near the goal), drawn beside the homography pipeline",
                       lambda quick, root, data: NavigationEvalConfig(
                           **world, memory=memory(root), destinations=2 if quick else 8,
                           starts_per_destination=2 if quick else 10, missions=0,
                           navigation=NavigationConfig(servo="essential"),
                           compare=str(root / "ch4-table-4.1-thesis")),
                       needs=("ch3-exploration", "ch4-table-4.1-thesis"),
                       target="on goals GRIC calls non-planar, at least the homography pipeline's success",
                       minutes=20, quick_minutes=2))
    register_step(Step("ch4-servo", "eval servo-sim",
                       "Ch. 4.5 Figs. 4.9-4.12 and App. B Figs. 3-5: homography-based servoing, the robust "
                       "multi-plane homography and the visibility law",
                       lambda quick, root, data: ServoSimConfig(robot_runs=not quick),
                       target="every simulated run converges below 1 px", minutes=6, quick_minutes=0.3))
    register_step(Step("ch4-essential", "eval servo-essential",
                       "Ch. 4.4: the essential matrix for scenes that are not planar",
                       lambda quick, root, data: EssentialServoEvalConfig(),
                       target="below 1 px on a scene 0.4 m deep, where one homography cannot hold"))
    register_step(Step("appA-nonrigid", "eval servo-nonrigid",
                       "App. A: servoing on a non-rigid target with space-time curves (Figs. 4, 8-10)",
                       lambda quick, root, data: NonRigidServoConfig(
                           rendered=RenderedServoConfig(starts=3 if quick else 10)),
                       target="every run below 1 px; one reference curve jumps where the reliable homography does not",
                       minutes=5, quick_minutes=5))
    register_step(Step("appB-decomposition", "bench geometry",
                       "App. B: the homography decomposition the control laws rest on (accuracy and time)",
                       lambda quick, root, data: BenchGeometryConfig(configs=200 if quick else 1000),
                       target="the right (R, t/d, n) on nearly every configuration"))
    register_step(Step("appB-homography", "eval homography",
                       "App. B: homographies between real images of a plane (Oxford graf, wide baselines)", oxford,
                       target="every pair registered, corner error of a few pixels"))
    register_step(Step("ch5-ikpca", "bench learning",
                       "Ch. 5.4.1 Fig. 5.5: incremental kernel PCA against a batch refit",
                       lambda quick, root, data: BenchLearningConfig(sizes=(500, 1000, 2000) if quick
                                                                     else (500, 1000, 2000, 5000, 10000)),
                       target="one view's update <= 0.05 x a refit at 2000 landmarks, growth at most linear",
                       minutes=5, quick_minutes=1))
    register_step(Step("ch5-learning", "eval learning",
                       "Ch. 5.5: localization and navigation while the world changes, learning on and off",
                       lambda quick, root, data: LearningEvalConfig(
                           **world, memory=memory(root), **(QUICK_LEARNING if quick else {})),
                       needs=("ch3-exploration",), target="localization rises with learning (thesis: +4-5 points)",
                       minutes=30, quick_minutes=5))
    register_step(Step("ch5-routes", "eval routes",
                       "Ch. 5.4.2 on the robot: the same long missions round after round while the memory learns "
                       "shortcuts through the explorer's floor map",
                       lambda quick, root, data: RouteEvalConfig(**world, memory=memory(root),
                                                                 missions=2 if quick else 8, rounds=2 if quick else 3),
                       needs=("ch3-exploration",),
                       target="after three rounds, path ratio median <= 1.3 and every mission <= 2.0, success >= 0.95",
                       minutes=10, quick_minutes=2))
    register_step(Step("ch5-servo-visibility", "eval servo-visibility",
                       "Ch. 5.4.2 on the robot: the visibility potential under the base's non-holonomic constraint "
                       "and the pan head, against the plain servo, on its kinematics and on goal views of the world",
                       lambda quick, root, data: VisibilityServoConfig(**world, goals=1 if quick else 6,
                                                                       starts_per_goal=2 if quick else 3,
                                                                       kinematic=40 if quick else 200),
                       target="no start of the kinematics with the target out of view under the potential field",
                       minutes=5, quick_minutes=1))
    register_step(Step("ch5-planning", "eval planning",
                       "Ch. 5.4.2 Figs. 5.10-5.13: a potential field that keeps the target in view, a servo "
                       "tracking its image trajectory, Q-learning, and random large displacements against the "
                       "classical laws",
                       lambda quick, root, data: PlanningEvalConfig(
                           random=RandomSetConfig(count=QUICK_RANDOM_STARTS if quick else RandomSetConfig.count)),
                       target="no point out of view with the visibility potential; tracking error below 10 px; "
                              "on random starts, no point out of view and at least 98 % converged",
                       minutes=3.5, quick_minutes=0.8))


_steps()


# ---------------------------------------------------------------- running
def _done_before(out: Path, stage: str, config_tree: dict, code: str, before: dict | None) -> bool:
    """Whether the step in ``out`` was made by this code (``before``: its
    record in the previous ``reproduce.json``) with this stage and config
    (:func:`visnav.experiments.tasks.done_before`)."""
    if not before or before.get("status") not in ("done", "reused"):
        return False
    return done_before(out, stage, config_tree, code, before.get("code"))


def _chain_minutes(name: str, quick: bool) -> float:
    """The rough minutes of ``name`` and of the longest chain of steps that need it."""
    step = STEPS[name]
    own = step.quick_minutes if quick else step.minutes
    after = [_chain_minutes(n, quick) for n, s in STEPS.items() if name in s.needs]
    return own + max(after, default=0.0)


def _plan(cfg: ReproduceConfig, root: Path) -> dict[str, dict]:
    """Each step's fate before anything runs: its config or why it does not run."""
    from visnav.experiments.configs import config_dict  # noqa: PLC0415
    from visnav.experiments.stages import STAGES as STAGE_REGISTRY  # noqa: PLC0415

    data = Path(cfg.data) if cfg.data else default_data_dir()
    chosen = cfg.steps or tuple(STEPS)
    plan = {}
    for name in STEPS:
        step = STEPS[name]
        entry: dict[str, Any] = {"stage": step.stage, "thesis": step.thesis, "target": step.target,
                                 "needs": list(step.needs), "out": name}
        if name not in chosen:
            entry.update(status="not chosen")
        else:
            made = step.config(cfg.quick, root, data)
            if made is None:
                entry.update(status="full run only")
            elif isinstance(made, tuple) and made and made[0] == SKIP:
                entry.update(status="skipped", error=made[1])
            else:
                entry.update(status="to run", config=config_dict(made),
                             config_type=f"{type(made).__module__}:{type(made).__qualname__}")
                try:
                    if not step.needs:  # a step that reads another's output is checked when it runs
                        STAGE_REGISTRY[step.stage].validate(made)
                except VisnavError as exc:
                    entry.update(status="failed", error=" ".join(str(exc).split()))
        plan[name] = entry
    for name, entry in plan.items():  # a step whose input will not be made does not run
        if entry["status"] == "to run":
            missing = [n for n in entry["needs"] if plan[n]["status"] not in ("to run",)]
            if missing:
                entry.update(status="not run", error=f"needs {', '.join(missing)}, which is not part of this run")
    return plan


def reproduce(cfg: ReproduceConfig, out_dir: str | Path, progress: bool = True) -> dict:
    """Run the steps of :data:`STEPS` into ``out_dir``; returns (and writes
    to ``out_dir/reproduce.json``) every step's status, summary or error and
    wall time."""
    cfg.validate()
    root = Path(out_dir)
    say = Progress("reproduce", enabled=progress)
    plan = _plan(cfg, root)
    code = code_version()
    try:
        before = json.loads((root / REPRODUCE_FILE).read_text())["steps"]
    except (OSError, ValueError, KeyError, TypeError):
        before = {}
    todo = {n: e for n, e in plan.items() if e["status"] == "to run"}
    for name, e in todo.items():
        if _done_before(root / name, e["stage"], e["config"], code, before.get(name)):
            e.update(status="reused", code=code, summary=before[name].get("summary"),
                     wall_time_s=before[name].get("wall_time_s"))
    if code.endswith("+changes"):
        say("the checkout has uncommitted changes: no step is taken from an earlier run")
    todo = {n: e for n, e in todo.items() if e["status"] == "to run"}
    workers = cfg.workers or os.cpu_count() or 1
    say(f"{len(todo)} steps to run on {workers} workers, {sum(e['status'] == 'reused' for e in plan.values())} "
        f"done before; results under {root}")
    t0 = time.perf_counter()

    def record() -> None:
        write_json(root / REPRODUCE_FILE, {"quick": cfg.quick, "code": code, "wall_time_s": time.perf_counter() - t0,
                                           "steps": plan})

    record()
    running: dict[cf.Future, str] = {}
    with say.bar(len(todo), "steps") as bar, executor(cfg.backend, workers, cfg.address or None) as pool:
        while todo or running:
            for name in list(todo):  # a step whose input failed will not run
                e = todo[name]
                if any(plan[n]["status"] in ("failed", "not run") for n in e["needs"]):
                    e.update(status="not run", error=f"needs {', '.join(e['needs'])}, which failed")
                    del todo[name]
                    bar.step(f"{name}: not run ({e['error']})")
            ready = [n for n in todo if all(plan[m]["status"] in ("done", "reused") for m in todo[n]["needs"])]
            # a free worker takes the ready step on the longest chain of work still to come (critical path)
            for name in sorted(ready, key=lambda n: -_chain_minutes(n, cfg.quick))[: max(0, workers - len(running))]:
                e = todo.pop(name)
                e["status"] = "running"
                running[pool.submit(run_task, e["stage"], e["config_type"], e["config"], str(root / name))] = name
                say(f"{name}: {e['stage']} started")
            record()
            if not running:
                continue
            finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for fut in finished:
                name = running.pop(fut)
                try:
                    plan[name].update(fut.result(), code=code)
                except Exception as exc:  # noqa: BLE001 - a worker that died
                    plan[name].update(status="failed", error=f"{type(exc).__name__}: {exc}")
                e = plan[name]
                bar.step(f"{name}: {e['status']} in {e.get('wall_time_s', 0) / 60:.1f} min"
                         + (f" ({e.get('summary') or e.get('error')})"))
            record()
    record()
    counts: dict[str, int] = {}
    for e in plan.values():
        counts[e["status"]] = counts.get(e["status"], 0) + 1
    return {"steps": {n: {k: v for k, v in e.items() if k not in ("config",)} for n, e in plan.items()},
            "counts": counts, "quick": cfg.quick, "wall_time_s": time.perf_counter() - t0}
