"""``visnav sweep``: one stage over many worlds, as tasks on a backend.

Every (layout, seed) pair of the sweep is one task: the stage's config with
that world (and the sweep's own overrides), run by
:func:`visnav.experiments.tasks.run_task` into ``OUT/<layout>-<seed>/`` with
its own ``result.json``. ``OUT/sweep.json`` records every task's status,
summary line and wall time, and one table of the tasks' headline metrics
(the scalar metrics each stage reports at the top of its result). A task
finished before by the same code with the same config is kept (resume after
an interruption: only what is missing runs); a failed task is recorded with
its error while the others go on, and is tried again next time.

Tasks start longest first by the wall time each took when it last ran
(``sweep.json`` keeps it, whatever code ran it, and the order of the last
start as ``started_in``; tasks never run before go first, in the order of
the layouts and seeds), so that the longest task is
not left to run alone at the end while the other workers idle: the rule
CTest follows with its recorded test costs (longest processing time first,
Graham 1969, whose makespan is within 4/3 of the best).

:func:`bench_sweep` (``visnav bench sweep``) times one sweep run one task
at a time and the same sweep on several workers, on the same machine in
the same run, and checks that both give the same table.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, write_json
from visnav.experiments.tasks import BACKENDS, code_version, done_before, executor, run_task

__all__ = ["SweepConfig", "BenchSweepConfig", "sweep", "bench_sweep", "start_order", "SWEEP_FILE"]

SWEEP_FILE = "sweep.json"


@dataclass(frozen=True)
class SweepConfig:
    """``stage``: a registered stage whose config has ``layout`` and ``seed``;
    ``layouts`` x ``seeds``: its worlds; ``overrides``: ``section.field=value``
    settings for every task; ``workers``: tasks at once (0: one per core);
    ``backend``/``address``: where they run (:mod:`visnav.experiments.tasks`)."""

    stage: str = ""
    layouts: tuple[str, ...] = ()
    seeds: tuple[int, ...] = ()
    overrides: tuple[str, ...] = ()
    workers: int = 0
    backend: str = "local"
    address: str = ""

    def validate(self) -> None:
        from visnav.experiments.stages import STAGES  # noqa: PLC0415

        if self.stage not in STAGES:
            raise InvalidInputError(f"unknown stage {self.stage!r}; the stages are: {', '.join(sorted(STAGES))}")
        if not self.layouts or not self.seeds:
            raise InvalidInputError("a sweep needs --layouts and --seeds")
        if self.backend not in BACKENDS:
            raise InvalidInputError(f"unknown backend {self.backend!r}; choose one of {', '.join(BACKENDS)}")
        if self.workers < 0:
            raise InvalidInputError(f"workers must be >= 0, got {self.workers}")
        for cfg in self.task_configs().values():
            STAGES[self.stage].validate(cfg)

    def task_configs(self) -> dict[str, object]:
        """Each task's name (``<layout>-<seed>``) and config."""
        import dataclasses  # noqa: PLC0415

        from visnav.experiments.configs import apply_overrides, parse_assignments  # noqa: PLC0415
        from visnav.experiments.stages import STAGES  # noqa: PLC0415

        st = STAGES[self.stage]
        names = {f.name for f in dataclasses.fields(st.config_type)}
        if not {"layout", "seed"} <= names:
            raise InvalidInputError(f"{self.stage} has no world to sweep over (its config has no layout and seed)")
        extra = parse_assignments(list(self.overrides))
        if {"layout", "seed"} & set(extra):
            raise InvalidInputError("the sweep sets layout and seed itself (--layouts, --seeds), not --set")
        return {f"{layout}-{seed}": apply_overrides(st.config_type(), {**extra, "layout": layout, "seed": seed})
                for layout in self.layouts for seed in self.seeds}


def _headline(metrics: dict) -> dict:
    """The scalar metrics at the top of a result (numbers and booleans)."""
    return {k: v for k, v in metrics.items() if isinstance(v, (int, float, bool)) and not k.endswith("wall_time_s")}


def sweep(cfg: SweepConfig, out_dir: str | Path, progress: bool = True, *, reuse: bool = True,
          durations_s: dict[str, float] | None = None) -> dict:
    """Run the sweep into ``out_dir`` (see the module docs); returns and
    writes ``out_dir/sweep.json``. ``reuse=False`` runs every task again
    (a benchmark's timing must not count tasks kept from before);
    ``durations_s`` (task name -> s) gives the tasks' earlier wall times
    for the order they start in, in place of those ``sweep.json`` records."""
    from visnav.experiments.configs import config_dict  # noqa: PLC0415

    cfg.validate()
    root = Path(out_dir)
    say = Progress("sweep", enabled=progress)
    t0 = time.perf_counter()
    code = code_version()
    try:
        before = json.loads((root / SWEEP_FILE).read_text()).get("tasks", {})
    except (OSError, ValueError, AttributeError):
        before = {}
    tasks = {}
    for name, config in cfg.task_configs().items():
        tree = config_dict(config)
        rec = {"stage": cfg.stage, "config_type": f"{type(config).__module__}:{type(config).__qualname__}",
               "config": tree, "status": "to run"}
        old = before.get(name) or {}
        if reuse and old.get("status") in ("done", "reused") and done_before(root / name, cfg.stage, tree, code, old.get("code")):
            rec.update(status="reused", code=code, summary=old.get("summary"), wall_time_s=old.get("wall_time_s"))
        tasks[name] = rec

    def record():
        write_json(root / SWEEP_FILE, {"stage": cfg.stage, "backend": cfg.backend, "code": code, "started_in": todo,
                                       "tasks": {n: {k: v for k, v in t.items() if k != "config"} for n, t in tasks.items()},
                                       "table": _table(root, tasks), "wall_time_s": time.perf_counter() - t0})

    todo = start_order([n for n, t in tasks.items() if t["status"] == "to run"],
                       durations_s if durations_s is not None else
                       {n: t.get("wall_time_s") for n, t in before.items() if isinstance(t, dict)})
    say(f"{len(tasks)} tasks of {cfg.stage}: {len(tasks) - len(todo)} kept from before, {len(todo)} to run "
        f"on {cfg.backend}")
    workers = cfg.workers or os.cpu_count() or 1
    # the backend first: a cluster that does not answer is an error before anything is written
    with executor(cfg.backend, workers, cfg.address or None) if todo else contextlib.nullcontext() as pool:
        root.mkdir(parents=True, exist_ok=True)
        record()
        if todo:
            with say.bar(len(todo), "tasks") as bar:
                running = {pool.submit(run_task, cfg.stage, tasks[n]["config_type"], tasks[n]["config"],
                                       str(root / n)): n for n in todo}
                for n in todo:
                    tasks[n]["status"] = "running"
                record()
                for fut in cf.as_completed(running):
                    n = running[fut]
                    try:
                        tasks[n].update(fut.result(), code=code)
                    except Exception as exc:  # noqa: BLE001 - a worker that died
                        tasks[n].update(status="failed", error=f"{type(exc).__name__}: {exc}")
                    bar.step(f"{n}: {tasks[n]['status']} ({tasks[n].get('summary') or tasks[n].get('error')})")
                    record()
    record()
    return json.loads((root / SWEEP_FILE).read_text())


def start_order(names: list[str], durations_s: dict) -> list[str]:
    """``names`` in the order to start them: those with no earlier wall
    time (``durations_s``, s; missing or not a finite number) first as given, then
    the others longest first (ties as given)."""
    def known(n):
        d = durations_s.get(n)
        return isinstance(d, (int, float)) and not isinstance(d, bool) and math.isfinite(d)

    new = [n for n in names if not known(n)]
    timed = sorted((n for n in names if known(n)), key=lambda n: -float(durations_s[n]))
    return new + timed


def _table(root: Path, tasks: dict) -> list[dict]:
    """One row per finished task: its world and the headline metrics of its result."""
    rows = []
    for name, t in tasks.items():
        if t["status"] not in ("done", "reused"):
            continue
        try:
            env = json.loads((root / name / "result.json").read_text())
        except (OSError, ValueError):
            continue
        rows.append({"task": name, "layout": t["config"]["layout"], "seed": t["config"]["seed"],
                     **_headline(env.get("metrics") or {})})
    return rows


@dataclass(frozen=True)
class BenchSweepConfig:
    """The sweep that :func:`bench_sweep` times: ``stage`` over ``layouts`` x
    ``seeds`` with ``overrides`` for every task (by default a short Table 4.1
    protocol on four lab worlds, each explored first), run with 1 worker and
    with ``workers``."""

    stage: str = "eval navigation"
    layouts: tuple[str, ...] = ("lab-open", "lab-cluttered")
    seeds: tuple[int, ...] = (12, 13)
    overrides: tuple[str, ...] = ("destinations=2", "starts_per_destination=2", "missions=0")
    workers: int = 2
    backend: str = "local"
    address: str = ""

    def sweep(self, workers: int) -> SweepConfig:
        return SweepConfig(stage=self.stage, layouts=self.layouts, seeds=self.seeds, overrides=self.overrides,
                           workers=workers, backend=self.backend, address=self.address)

    def validate(self) -> None:
        if self.workers < 2:
            raise InvalidInputError(f"the parallel sweep needs at least 2 workers, got {self.workers}")
        self.sweep(self.workers).validate()


def bench_sweep(cfg: BenchSweepConfig, out_dir: str | Path, progress: bool = True) -> dict:
    """Run ``cfg``'s sweep one task at a time into ``out_dir/one-at-a-time``,
    then on ``cfg.workers`` workers into ``out_dir/parallel`` (every task run
    again in both, started longest first by the wall times of the first
    run, as a sweep run again does by its own record), and report both wall
    times (s), their ratio (parallel / one at a time; 1 / workers would be a
    perfect split), the order the parallel run started its tasks in, and
    whether the two tables agree task by task. Only run on an otherwise idle machine: the
    load average at the start is recorded beside the times."""
    cfg.validate()
    root = Path(out_dir)
    say = Progress("bench sweep", enabled=progress)
    load_before = os.getloadavg()
    n_tasks = len(cfg.seeds) * len(cfg.layouts)
    say(f"one-at-a-time: {n_tasks} tasks of {cfg.stage} on 1 worker(s)")
    serial = sweep(cfg.sweep(1), root / "one-at-a-time", progress, reuse=False, durations_s={})
    say(f"parallel: {n_tasks} tasks of {cfg.stage} on {cfg.workers} worker(s)")
    parallel = sweep(cfg.sweep(cfg.workers), root / "parallel", progress, reuse=False,
                     durations_s={n: t.get("wall_time_s") for n, t in serial["tasks"].items()})
    runs = {"one-at-a-time": serial, "parallel": parallel}
    failed = sorted(f"{label}/{n}" for label, r in runs.items() for n, t in r["tasks"].items() if t["status"] != "done")
    rows = {label: {row["task"]: row for row in r["table"]} for label, r in runs.items()}
    differ = sorted(n for n in rows["one-at-a-time"] if rows["one-at-a-time"][n] != rows["parallel"].get(n))
    return {
        "stage": cfg.stage, "tasks": sorted(serial["tasks"]), "workers": cfg.workers, "backend": cfg.backend,
        "cpu_count": os.cpu_count(), "load_average_at_start": list(load_before),
        "one_at_a_time_s": serial["wall_time_s"], "parallel_s": parallel["wall_time_s"],
        "ratio": parallel["wall_time_s"] / serial["wall_time_s"],
        "parallel_start_order": parallel["started_in"],
        "task_wall_time_s": {label: {n: t.get("wall_time_s") for n, t in r["tasks"].items()} for label, r in runs.items()},
        "failed_tasks": failed, "tables_identical": not differ and not failed, "tasks_that_differ": differ,
        "table": serial["table"],
    }
