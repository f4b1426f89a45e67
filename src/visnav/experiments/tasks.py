"""Stage runs as tasks in worker processes, on this machine or a cluster.

:func:`run_task` runs one registered stage from its config tree (plain
data, so that it can travel to another process) into its own folder and
reports its status, summary line or error. :func:`executor` gives the
``concurrent.futures`` executor a backend stands for:

``local``
    worker processes on this machine (:class:`concurrent.futures.ProcessPoolExecutor`,
    started with ``spawn``, so that a worker shares no simulator or OpenGL
    state with its parent).
``dask``
    a Dask cluster (``pip install 'visnav[dask]'``): the scheduler at
    ``address``, or a ``distributed.LocalCluster`` of ``workers`` processes
    started here. Dask was chosen over Ray because its distributed
    scheduler runs as plain Python processes (no object store, no daemon to
    install) and its ``Client.get_executor()`` is a ``concurrent.futures``
    executor, so every backend runs the same code path.

Tasks are deterministic given their config (every stage seeds its worlds,
robots and robust fits), so a task gives the same result on every backend;
``visnav sweep`` and ``visnav reproduce`` run their tasks through here.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import multiprocessing
import sys
import time
import traceback
from pathlib import Path

from visnav.errors import InvalidInputError

__all__ = ["BACKENDS", "run_task", "done_before", "code_version", "executor"]

BACKENDS = ("local", "dask")


def code_version() -> str:
    """The code that runs: the checkout's commit (``+changes`` when the
    tree differs from it), else the installed package's version."""
    from visnav.experiments.common import versions  # noqa: PLC0415
    from visnav.experiments.stage import _git_commit  # noqa: PLC0415

    return _git_commit() or f"visnav {versions()['visnav']}"


def done_before(out: Path, stage: str, config_tree: dict, code: str, recorded_code: str | None) -> bool:
    """Whether the task in ``out`` was finished by this code (``recorded_code``:
    the code its record names) and its ``result.json`` holds this stage and
    config. A checkout with uncommitted changes has no version to compare:
    its tasks always run."""
    if code.endswith("+changes") or recorded_code != code:
        return False
    try:
        env = json.loads((Path(out) / "result.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(env, dict) and env.get("stage") == stage and env.get("config") == config_tree


def run_task(stage: str, config_type: str, config_tree: dict, out: str) -> dict:
    """One stage run in a worker: the config rebuilt from ``config_tree``
    (``config_type`` is ``module:Class``), the run into ``out``, its log in
    ``out/log.txt``. Returns ``{"status": "done", "summary", "metrics",
    "wall_time_s"}`` or ``{"status": "failed", "error", "wall_time_s"}``."""
    import importlib  # noqa: PLC0415

    from visnav.experiments.configs import apply_overrides  # noqa: PLC0415
    from visnav.experiments.stage import run_stage  # noqa: PLC0415
    from visnav.experiments.stages import STAGES  # noqa: PLC0415 - importing it registers the stages

    mod, _, cls = config_type.partition(":")
    config = apply_overrides(getattr(importlib.import_module(mod), cls)(), config_tree)
    Path(out).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(Path(out) / "log.txt", "w") as log:
        old = sys.stderr
        sys.stderr = log
        try:
            res = run_stage(stage, config, out, progress=True)
        except BaseException as exc:  # noqa: BLE001 - recorded, the other tasks go on
            log.write(traceback.format_exc())
            return {"status": "failed", "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                    "wall_time_s": time.perf_counter() - t0}
        finally:
            sys.stderr = old
    return {"status": "done", "summary": STAGES[stage].summary(res.metrics), "wall_time_s": time.perf_counter() - t0}


@contextlib.contextmanager
def executor(backend: str = "local", workers: int = 1, address: str | None = None):
    """A ``concurrent.futures`` executor for ``backend`` (see the module
    docs), closed (and a cluster it started stopped) on leaving the block."""
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if workers < 1:
        raise InvalidInputError(f"workers must be >= 1, got {workers}")
    if backend == "local":
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            yield pool
        return
    try:
        from distributed import Client, LocalCluster  # noqa: PLC0415
    except ImportError:
        raise InvalidInputError("the dask backend needs Dask's distributed scheduler: "
                                "pip install 'visnav[dask]'") from None
    cluster = None if address else LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                dashboard_address=None)
    try:
        try:
            client = Client(address or cluster, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InvalidInputError(f"no Dask scheduler answers at {address} ({exc})") from None
        with client:
            yield client.get_executor(pure=False)
    finally:
        if cluster is not None:
            cluster.close()
