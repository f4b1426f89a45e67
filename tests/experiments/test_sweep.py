"""``visnav sweep``: one stage over several worlds as tasks, the same results on
the local process pool and on a Dask cluster started by the test, resumable."""

import json

import pytest

from visnav.errors import InvalidInputError
from visnav.experiments.sweep import SweepConfig, sweep


def _metrics(root, task):
    m = json.loads((root / task / "result.json").read_text())["metrics"]
    m.pop("versions", None)
    return m


def test_a_sweep_gives_the_same_results_on_both_backends_and_resumes(gl_backend, tmp_path, monkeypatch):
    import visnav.experiments.sweep as sw

    cfg = SweepConfig(stage="world show", layouts=("lab-open",), seeds=(1, 2), workers=2,
                      overrides=("robot.camera.width=160", "robot.camera.height=120"))
    local = sweep(cfg, tmp_path / "local", progress=False)
    dask = sweep(SweepConfig(**{**cfg.__dict__, "backend": "dask"}), tmp_path / "dask", progress=False)
    assert set(local["tasks"]) == {"lab-open-1", "lab-open-2"}
    assert all(t["status"] == "done" for r in (local, dask) for t in r["tasks"].values())
    for task in local["tasks"]:
        assert _metrics(tmp_path / "local", task) == _metrics(tmp_path / "dask", task)
        assert _metrics(tmp_path / "local", task)["intrinsics"]["width"] == 160  # the task settings reached it
    assert local["table"] == dask["table"] and {r["seed"] for r in local["table"]} == {1, 2}
    # the same code again: both tasks are kept; one task's result gone: only it runs again
    monkeypatch.setattr(sw, "code_version", lambda: "commit-under-test")
    sweep(cfg, tmp_path / "again", progress=False)
    (tmp_path / "again" / "lab-open-2" / "result.json").unlink()
    again = sweep(cfg, tmp_path / "again", progress=False)
    assert again["tasks"]["lab-open-1"]["status"] == "reused" and again["tasks"]["lab-open-2"]["status"] == "done"


def test_a_sweep_refuses_what_it_cannot_run():
    with pytest.raises(InvalidInputError, match="unknown stage"):
        SweepConfig(stage="fly", layouts=("lab-open",), seeds=(1,)).validate()
    with pytest.raises(InvalidInputError, match="no world to sweep"):
        SweepConfig(stage="eval vpr", layouts=("lab-open",), seeds=(1,)).validate()
    with pytest.raises(InvalidInputError, match="sets layout and seed itself"):
        SweepConfig(stage="world show", layouts=("lab-open",), seeds=(1,), overrides=("seed=3",)).validate()
    with pytest.raises(InvalidInputError, match="unknown layout"):
        SweepConfig(stage="world show", layouts=("moon",), seeds=(1,)).validate()
    with pytest.raises(InvalidInputError, match="--layouts and --seeds"):
        SweepConfig(stage="world show").validate()


def test_the_sweep_benchmark_runs_every_task_twice_and_compares_the_tables(gl_backend, tmp_path, monkeypatch):
    import visnav.experiments.sweep as sw
    from visnav.experiments.sweep import BenchSweepConfig, bench_sweep

    # the same code as a finished run before: the benchmark must still run every task (nothing kept)
    monkeypatch.setattr(sw, "code_version", lambda: "commit-under-test")
    cfg = BenchSweepConfig(stage="world show", layouts=("lab-open",), seeds=(1, 2),
                           overrides=("robot.camera.width=160", "robot.camera.height=120"))
    # a finished run of the same code where the benchmark's one-at-a-time run writes
    sweep(cfg.sweep(1), tmp_path / "one-at-a-time", progress=False)
    r = bench_sweep(cfg, tmp_path, progress=False)
    assert r["tasks"] == ["lab-open-1", "lab-open-2"] and r["workers"] == 2
    assert r["tables_identical"] and not r["failed_tasks"] and not r["tasks_that_differ"]
    for label in ("one-at-a-time", "parallel"):
        done = json.loads((tmp_path / label / "sweep.json").read_text())["tasks"]
        assert {t["status"] for t in done.values()} == {"done"}  # run again, not "reused"
    assert r["one_at_a_time_s"] > 0 and r["parallel_s"] > 0
    assert r["ratio"] == pytest.approx(r["parallel_s"] / r["one_at_a_time_s"])
    serial = r["task_wall_time_s"]["one-at-a-time"]
    assert r["parallel_start_order"] == sorted(serial, key=lambda n: -serial[n])  # longest first
    with pytest.raises(InvalidInputError, match="at least 2 workers"):
        BenchSweepConfig(workers=1).validate()
    with pytest.raises(InvalidInputError, match="unknown stage"):
        BenchSweepConfig(stage="fly").validate()


def test_tasks_start_longest_first_by_the_wall_times_recorded_before(tmp_path, monkeypatch):
    import concurrent.futures as cf
    import contextlib

    import visnav.experiments.sweep as sw
    from visnav.experiments.sweep import start_order

    assert start_order(["a", "b", "c", "d"], {"a": 3.0, "b": None, "c": 9.0, "d": float("nan")}) == ["b", "d", "c", "a"]
    assert start_order(["a", "b"], {"a": 1.0, "b": 1.0}) == ["a", "b"]  # ties keep the sweep's order
    started = []

    class Recorder:  # runs each task at once, in the order it is submitted
        def submit(self, fn, stage, config_type, tree, out):
            started.append(out.rsplit("/", 1)[-1])
            fut = cf.Future()
            fut.set_result({"status": "done", "summary": "ok", "wall_time_s": 1.0})
            return fut

    monkeypatch.setattr(sw, "executor", lambda *a, **k: contextlib.nullcontext(Recorder()))
    (tmp_path / "sweep.json").write_text(json.dumps({"tasks": {
        "lab-open-1": {"status": "done", "wall_time_s": 5.0}, "lab-open-2": {"status": "failed", "wall_time_s": 50.0}}}))
    cfg = SweepConfig(stage="world show", layouts=("lab-open",), seeds=(1, 2, 3), workers=2)
    sweep(cfg, tmp_path, progress=False, reuse=False)
    assert started == ["lab-open-3", "lab-open-2", "lab-open-1"]  # never run first, then the longest
    started.clear()
    sweep(cfg, tmp_path / "given", progress=False, durations_s={"lab-open-1": 7.0, "lab-open-3": 2.0})
    assert started == ["lab-open-2", "lab-open-1", "lab-open-3"]
