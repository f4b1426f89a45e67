"""Experiments as stages: one signature and one result file for all of them.

A :class:`Stage` is a name, a config dataclass and a function
``run(config, out_dir, progress) -> metrics``. :func:`run_stage` runs one and
writes ``out_dir/result.json``, whose envelope is the same for every stage::

    {"stage": ..., "envelope_version": 1,
     "config_type": "module:Class", "config": {...every field...},
     "seeds": {...}, "versions": {...}, "git_commit": ... or null,
     "started_utc": ..., "finished_utc": ..., "wall_time_s": ...,
     "metrics": {...}, "figures": ["map.png", ...]}

The effective config is recorded whole, so a run can be repeated from its
own result file (``visnav explore --config out/x/result.json --out out/y``).
Stages register themselves in :data:`STAGES` (see
:mod:`visnav.experiments.stages`); the CLI and the reproduce command run what
is registered.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import os
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from visnav.errors import InvalidInputError
from visnav.experiments.common import Heartbeat, prepare_out_dir, versions, write_json
from visnav.experiments.configs import config_dict

__all__ = ["ENVELOPE_VERSION", "RESULT_FILE", "STAGES", "Result", "Stage", "register", "run_stage", "check_output_path"]

RESULT_FILE = "result.json"
ENVELOPE_VERSION = 1


@dataclass(frozen=True)
class Stage:
    """One experiment: ``run(config, out_dir, progress) -> metrics`` (a
    JSON-ready dict), ``config_type`` its config dataclass, ``summary`` the
    one line the CLI prints from the metrics, ``writes_memory`` whether it
    changes a memory it is given (only the commands that say so do)."""

    name: str
    config_type: type
    run: Callable[[Any, Path, bool], dict]
    summary: Callable[[dict], str]
    description: str = ""
    writes_memory: bool = False
    #: checks of a config (InvalidInputError); default: the config's own ``validate()``, if it has one
    check: Callable[[Any], None] | None = None

    def validate(self, config) -> None:
        """The stage's checks of ``config``, which must be a ``config_type``."""
        if not isinstance(config, self.config_type):
            raise InvalidInputError(f"stage {self.name!r} takes a {self.config_type.__name__}, "
                                    f"got {type(config).__name__}")
        if self.check is not None:
            self.check(config)
        elif hasattr(config, "validate"):
            config.validate()


@dataclass(frozen=True)
class Result:
    """What :func:`run_stage` wrote: the envelope of ``result.json``."""

    stage: str
    out_dir: Path
    metrics: dict
    figures: list[str]
    envelope: dict

    @property
    def path(self) -> Path:
        return self.out_dir / RESULT_FILE


#: every registered stage by name ("explore", "eval navigation", ...)
STAGES: dict[str, Stage] = {}


def register(stage: Stage) -> Stage:
    """Add ``stage`` to :data:`STAGES` (a name registered twice is a bug)."""
    if stage.name in STAGES and STAGES[stage.name] is not stage:
        raise ValueError(f"stage {stage.name!r} is registered twice")
    STAGES[stage.name] = stage
    return stage


def _git_commit() -> str | None:
    """The commit of the source tree visnav runs from, when it is a git
    checkout, with ``+changes`` when the tree differs from it."""
    here = str(Path(__file__).resolve().parent)
    try:
        head = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                              check=False)
        if head.returncode != 0 or not head.stdout.strip():
            return None
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no", "--", "."],
                               capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


def _seeds(config) -> dict:
    """Every field named ``seed``, ``seeds`` or ``*_seed`` of the config, by its path."""
    found = {}

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                walk(v, f"{prefix}{f.name}.")
            elif f.name in ("seed", "seeds") or f.name.endswith("_seed"):
                found[prefix + f.name] = list(v) if isinstance(v, tuple) else v

    walk(config, "")
    return found


def check_output_path(path: str | Path, *, kind: str) -> Path:
    """Refuse, before any work, an output ``path`` that cannot be written:
    ``kind="folder"`` must be a folder or not exist, with its nearest
    existing parent a writable folder; ``kind="file"`` must not be a folder,
    and its parent likewise."""
    p = Path(path)
    if kind == "folder" and p.exists() and not p.is_dir():
        raise InvalidInputError(f"output folder {p} exists and is not a folder")
    if kind == "file" and p.is_dir():
        raise InvalidInputError(f"output file {p} is a folder")
    parent = p if kind == "folder" else p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InvalidInputError(f"cannot write {p}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InvalidInputError(f"cannot write {p}: {parent} is not writable")
    return p


def _utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def run_stage(name: str, config, out_dir: str | Path, *, progress: bool = True,
              json_path: str | Path | None = None) -> Result:
    """Run the registered stage ``name`` with ``config`` into ``out_dir``;
    writes ``result.json`` (and the bare metrics to ``json_path`` where
    given, for scripts written against the older per-command files)."""
    if name not in STAGES:
        raise InvalidInputError(f"unknown stage {name!r}; the stages are: {', '.join(sorted(STAGES))}")
    st = STAGES[name]
    st.validate(config)
    check_output_path(out_dir, kind="folder")
    if json_path is not None:
        check_output_path(json_path, kind="file")
    started, t0, wall0, commit = _utc(), time.perf_counter(), time.time(), _git_commit()  # the code that runs
    created = not Path(out_dir).exists()
    out = prepare_out_dir(out_dir)
    try:
        with Heartbeat(name, enabled=progress):
            metrics = st.run(config, out, progress)
    except BaseException:
        if created and not any(out.iterdir()):
            out.rmdir()  # a failed run leaves no empty folder behind
        raise
    figures = sorted(str(p.relative_to(out)) for p in out.rglob("*.png") if p.stat().st_mtime >= wall0 - 1.0)
    envelope = {
        "stage": name,
        "envelope_version": ENVELOPE_VERSION,
        "config_type": f"{st.config_type.__module__}:{st.config_type.__qualname__}",
        "config": config_dict(config),
        "seeds": _seeds(config),
        "versions": versions(),
        "git_commit": commit,
        "started_utc": started,
        "finished_utc": _utc(),
        "wall_time_s": time.perf_counter() - t0,
        "metrics": metrics,
        "figures": figures,
    }
    write_json(out / RESULT_FILE, envelope)
    if json_path is not None:
        write_json(json_path, metrics)
    return Result(name, out, metrics, figures, envelope)
