"""``visnav eval exploration``: the exploration of several worlds, every run reported.

Issue protocol (Ch. 3): each ``(layout, seed)`` is explored by
:func:`visnav.experiments.explore.run_explore` with each requested horizon
strategy; every run's ``exploration.json`` lands in ``OUT/<layout>-<seed>-<strategy>/``
and the summary JSON lists all runs (none dropped) with, per layout and
strategy, the worst and median coverage, the total of collisions, the
number of stalled runs and the coverage per metre driven (the measure on
which the information-gain choice is compared with nearest-first, Sect. 3.5).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, versions, write_json
from visnav.experiments.explore import ExploreConfig, run_explore

__all__ = ["eval_exploration"]

#: the fields of each run copied into the summary
_RUN_FIELDS = ("coverage", "collisions", "stalled", "reason", "path_length_m", "sim_time_s", "wall_time_s", "views",
               "places", "coverage_per_m", "floor_iou")


def eval_exploration(layouts: list[str], seeds: list[int], json_path, out_dir, *, strategies=("nearest",),
                     base: ExploreConfig | None = None, progress: bool = True) -> dict:
    """Explore every ``layout`` x ``seed`` x ``strategy``; write and return the summary.

    ``base`` supplies everything but layout, seed and strategy (floor
    method, world options, robot). Coverage per metre is coverage divided by
    the path driven (1/m).
    """
    base = base or ExploreConfig()
    for s in strategies:  # before the first run, not after hours of them
        replace(base.explorer, strategy=s).validate()
    if not layouts or not seeds:
        raise InvalidInputError("give at least one layout and one seed")
    say = Progress("eval-exploration", progress)
    out = Path(out_dir)
    runs = []
    bar = say.bar(len(layouts) * len(seeds) * len(strategies), "explorations")
    for layout in layouts:
        for seed in seeds:
            for strategy in strategies:
                cfg = replace(base, layout=layout, seed=seed, explorer=replace(base.explorer, strategy=strategy))
                s = run_explore(cfg, out / f"{layout}-{seed}-{strategy}", progress=progress)
                runs.append({"layout": layout, "seed": seed, "strategy": strategy} | {k: s[k] for k in _RUN_FIELDS})
                bar.step(f"{layout} seed {seed} {strategy}: coverage {s['coverage']:.3f}, {s['collisions']} "
                         f"collisions, {s['sim_time_s'] / 60:.1f} sim min, {s['path_length_m']:.1f} m ({s['reason']})")
    bar.close()
    summary = {}
    for layout in layouts:
        for strategy in strategies:
            rs = [r for r in runs if r["layout"] == layout and r["strategy"] == strategy]
            cov = [r["coverage"] for r in rs]
            summary[f"{layout}/{strategy}"] = {
                "runs": len(rs),
                "coverage_min": float(np.min(cov)),
                "coverage_median": float(np.median(cov)),
                "collisions": int(sum(r["collisions"] for r in rs)),
                "stalled_runs": int(sum(r["stalled"] for r in rs)),
                "sim_time_s_max": float(max(r["sim_time_s"] for r in rs)),
                "coverage_per_m_median": float(np.median([r["coverage_per_m"] for r in rs])),
                "floor_iou_median": {m: float(np.median([r["floor_iou"][m] for r in rs]))
                                     for m in rs[0]["floor_iou"]},
            }
    payload = {"runs": runs, "summary": summary, "floor_method": base.method, "versions": versions()}
    if json_path is not None:
        write_json(json_path, payload)
    return payload
