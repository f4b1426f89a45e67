"""``docs/results.md`` from result files, never typed by hand.

:func:`write_results_doc` reads every ``result.json`` under a folder (the
envelopes :func:`~visnav.experiments.stage.run_stage` writes), and writes one
Markdown page: a section per result with the world and seeds it ran on, its
headline numbers beside the thesis's where the thesis has one, and the
versions and commit it was measured with.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from visnav.errors import InvalidInputError
from visnav.experiments.stage import ENVELOPE_VERSION, RESULT_FILE, check_output_path

__all__ = ["collect_results", "render_results", "write_results_doc"]

Row = tuple[str, str, str]  # quantity, visnav's value, the thesis's value


def _f(x, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _demo(m: dict) -> list[Row]:
    e = m["exploration"]
    legs = ", ".join(f"{g['translational_error_mm']:.0f} mm / {g['rotational_error_deg']:.2f} deg" for g in m["tour"])
    return [("coverage of the reachable floor", _f(e["coverage"]), "entire workspace"),
            ("collisions (exploration, tour)", f"{e['collisions']}, {m['collisions']}", "-"),
            ("views, places", f"{e['views']}, {e['places']}", "-"),
            ("goal views reached within 100 mm and 10 deg", f"{m['reached']} of {len(m['tour'])}", "-"),
            ("error at each goal", legs, "74-102 mm, 4-7 deg (Table 4.1)")]


def _explore(m: dict) -> list[Row]:
    rows = [("coverage of the reachable floor", _f(m["coverage"]), "entire workspace"),
            ("collisions", str(m["collisions"]), "-"),
            ("views, path driven", f"{m['views']}, {m['path_length_m']:.1f} m", "-"),
            ("simulated time", f"{m['sim_time_s'] / 60:.1f} min ({m['reason']})", "15-30 min (Sect. 3.4)")]
    pe = m.get("pose_error_m") or {}
    if "stored" in pe and "odometry" in pe:
        online = (m.get("config") or {}).get("explorer", {}).get("online_correction")
        rows.append((f"stored poses' error, median / max (the odometry's){'; loops closed while exploring' * bool(online)}",
                     f"{pe['stored']['median']:.2f} / {pe['stored']['max']:.2f} m "
                     f"({pe['odometry']['median']:.2f} / {pe['odometry']['max']:.2f} m)", "-"))
    return rows


def _navigation(m: dict) -> list[Row]:
    mis = m.get("missions") or {}
    servo = {"visnav": "", "thesis": " with the thesis's pipeline (KPCA, image homography)",
             "essential": " with KPCA and the essential matrix (scene triangulated, PnP near the goal)"}.get(
        m.get("servo", "visnav"), "")
    rows = [(f"Table 4.1 runs{servo}, success (100 mm, 10 deg, no collision)", f"{len(m['runs'])}, {_f(m['success_rate'])}", "-"),
            ("median error at arrival", f"{m['translational_error_mm_median']:.1f} mm, "
                                        f"{m['rotational_error_deg_median']:.2f} deg", "74-102 mm, 4-7 deg"),
            ("collisions", str(m["collisions"]), "-")]
    c = m.get("compared")
    if c:
        rows.append((f"the same runs with servo {c['label']}: success, median error", f"{_f(c['success_rate'])}, "
                     f"{c['translational_error_mm_median']:.1f} mm, {c['rotational_error_deg_median']:.2f} deg",
                     "74-102 mm, 4-7 deg"))
    for model, pair in (m.get("by_scene") or {}).items():
        a, b = pair["this"], pair["compared"]
        rows.append((f"destinations GRIC calls {'in depth (E)' if model == 'essential' else model} "
                     f"({len(a['destinations'])}): successes, mean error, this / {c['label']}",
                     f"{a['successes']}/{a['runs']}, {a['translational_error_mm_mean']:.1f} mm / "
                     f"{b['successes']}/{b['runs']}, {b['translational_error_mm_mean']:.1f} mm", "-"))
    if mis.get("runs"):
        rows.append((f"long missions ({len(mis['runs'])}): success, median path ratio", f"{_f(mis['success_rate'])}, "
                     f"{_f(mis.get('path_ratio_median'), 2)}", "-"))
        doors = [r["doors"] for r in mis["runs"] if r.get("doors") is not None]
        paths = [r["shortest_path_m"] for r in mis["runs"] if r.get("shortest_path_m")]
        if doors and paths:
            rows.append(("long missions: doorways on the route, shortest path", f"{min(doors)}-{max(doors)}, "
                         f"{min(paths):.1f}-{max(paths):.1f} m", "-"))
    if m.get("destinations_per_room"):
        rows.append(("destinations: one in each room and corridor explored", str(len(m["cases"])), "-"))
    return rows


def _localization(m: dict) -> list[Row]:
    d = m["default"]
    rows = [(f"{name} ({d})", _f(rates[d]), "81 / 83 % in its two labs (KPCA)" if name == "route" else "-")
            for name, rates in m["query_sets"].items()]
    others = [k for k in ("kpca", "pca", "orb", "sift") if all(k in r for r in m["query_sets"].values())]
    if others:  # the thesis's comparison (Sect. 5.5) on the same queries
        rows.append((f"{' / '.join(others)} on " + ", ".join(m["query_sets"]),
                     "; ".join(" / ".join(_f(r[k]) for k in others) for r in m["query_sets"].values()),
                     "SIFT matching more accurate than KPCA (Sect. 5.5)" if "sift" in others else "-"))
    for kind in ("kpca", "pca"):
        sweep = (m.get("eigen_sweep") or {}).get(kind)
        if sweep:
            rows.append((f"{kind.upper()} voting, 7-14 eigenvalues (Fig. 4.6)",
                         f"{min(sweep.values()):.3f}-{max(sweep.values()):.3f}", "KPCA above PCA"))
    return rows


def _vpr(m: dict) -> list[Row]:
    rows = []
    for set_name, res in (m.get("sets") or {"": m}).items():
        rows += [(f"{set_name + ': ' if set_name else ''}{name} recall@1 / @5, ms per query"
                  + (" (the default)" if name == res["default"] else ""),
                  f"{_f(r.get('recall@1'))} / {_f(r.get('recall@5'))}, {r.get('ms_per_query', float('nan')):.0f} ms",
                  "SIFT matching more accurate than KPCA (Sect. 5.5)" if name in ("sift", "kpca") else "-")
                 for name, r in res["methods"].items()]
        rows += [(f"{set_name + ': ' if set_name else ''}queries resampled: {pace}, sequence / sequence-constant",
                  f"{_f(r.get('sequence'))} / {_f(r.get('sequence-constant'))}", "-")
                 for pace, r in (res.get("streams") or {}).items()]
    return rows


def _geometry(m: dict) -> list[Row]:
    return [("decomposition correct (R, n within 1 deg, t/d within 2 %)", _f(m["decomposition_correct_rate"]), "-"),
            ("servo iteration, visnav / OpenCV pipeline", f"{m['servo_iteration_ms_median']:.1f} / "
                                                          f"{m['opencv_pipeline_ms_median']:.1f} ms", "-")]


def _servo_sim(m: dict) -> list[Row]:
    runs = m["experiments"]
    rows = [("free-flying camera runs converged below 1 px", f"{sum(e['converged'] for e in runs.values())} of "
                                                              f"{len(runs)}", "all (Figs. 4.9-4.12, App. B)")]
    for plane, v in (m.get("unicycle_robot") or {}).items():
        rows.append((f"robot servo on the {plane}: success, median error", f"{_f(v['success_rate'], 2)}, "
                                                                             f"{v['translational_error_mm_median']:.1f} mm",
                     "-"))
    return rows


def _servo_nonrigid(m: dict) -> list[Row]:
    ex = m["experiments"]
    rows = [("space-time-curve runs converged below 1 px (Figs. 8-10, Fig. 4 robust)", f"{m['converged']} of {m['runs']}",
             "converged (App. A Figs. 8-10)")]
    if "appA_fig4_single" in ex and "appA_fig4_robust" in ex:
        rows.append(("largest velocity jump: one reference curve with switching / the reliable homography",
                     f"{ex['appA_fig4_single']['max_velocity_discontinuity']:.4f} / "
                     f"{ex['appA_fig4_robust']['max_velocity_discontinuity']:.4f}", "a jump / none (Fig. 4)"))
    for name, r in (m.get("rendered_estimation") or {}).items():
        st, rg = r.get("space_time_curves") or {}, r.get("rigid_homography") or {}
        if st and rg:
            rows.append((f"rendered frames tracked with KLT, start {name}: rotation / translation direction error, "
                         "space-time curves vs a rigid homography",
                         f"{st['rotation_error_deg']:.1f} / {st['translation_direction_error_deg']:.1f} deg vs "
                         f"{rg['rotation_error_deg']:.1f} / {rg['translation_direction_error_deg']:.1f} deg",
                         "close to the truth (App. A Sect. IV)"))
    for k, v in ex.items():
        if k.startswith("baseline_"):
            rows.append((f"{k[9:]} servo on the same frames", "converged" if v["converged"] else
                         f"lost after {v['iterations']} steps" if v["target_lost"] else "did not settle", "-"))
    rs = m.get("rendered_servo")
    if rs:
        def done(method):
            ok = [r[method] for r in rs["runs"] if r[method]["converged"]]
            errs = sorted(r["position_error_mm"] for r in ok)
            return (f"{len(ok)} of {rs['starts']}" + (f" ({errs[0]:.0f}-{errs[-1]:.0f} mm from the goal camera)"
                                                      if errs else ""))
        lost = sum(r["rigid"]["lost"] for r in rs["runs"])
        dist = [r["start_distance_mm"] for r in rs["runs"]]
        rot = [r["start_rotation_deg"] for r in rs["runs"]]
        rows.append((f"servo loop on rendered frames (KLT), starts {min(dist):.0f}-{max(dist):.0f} mm and up to "
                     f"{max(rot):.0f} deg away: converged below 1 px, space-time curves / rigid homography",
                     f"{done('space-time')} / {done('rigid')}, the target lost from {lost}", "-"))
    return rows


def _servo_essential(m: dict) -> list[Row]:
    rows = []
    for name, v in m["experiments"].items():
        rows.append((f"{name}: converged, final error, distance to the goal pose",
                     f"{'yes' if v['converged'] else 'no'}, {v['final_error_px']:.2f} px, "
                     f"{v['final_translation_error_mm']:.1f} mm", "E for scenes that are not planar (Sect. 4.4)"
                     if name == "essential" else "-"))
    return rows


def _homography(m: dict) -> list[Row]:
    return [("pairs under the threshold, median corner error",
             f"{_f(m['success_rate'], 2)}, {m['median_corner_error_px']:.2f} px", "-")]


def _bench_memory(m: dict) -> list[Row]:
    rows = [(f"{n} views: HNSW / exact, ms per query (median); recall@1 HNSW less exact; the default (hybrid), "
             f"ms per query", f"{v['hnsw']['ms_per_query_median']:.1f} / {v['exact']['ms_per_query_median']:.1f}; "
             f"{v['recall_difference']:+.3f}; {v['hybrid_ms_per_query_median']:.0f}"
             if "hybrid_ms_per_query_median" in v else
             f"{v['hnsw']['ms_per_query_median']:.1f} / {v['exact']['ms_per_query_median']:.1f}", "-")
            for n, v in m["sizes"].items()]
    for n, st in (m.get("stores") or {}).items():
        if "open_s_max" in st:
            rows.append((f"a store of {n} views: file, opening (median / max of {st['open_repeats']}), one view's "
                         f"local arrays read when first used, planning (median / max)",
                         f"{st['file_bytes'] / 1e9:.2f} GB, {st['open_s']:.2f} / {st['open_s_max']:.2f} s, "
                         f"{st['local_arrays_first_read_ms_median']:.1f} ms, {st['planning_ms_median']:.0f} / "
                         f"{st['planning_ms_max']:.0f} ms", "-"))
        else:
            rows.append((f"a store of {n} views: file, opening, planning (median / max)",
                         f"{st['file_bytes'] / 1e9:.2f} GB, {st['open_s']:.1f} s, {st['planning_ms_median']:.0f} / "
                         f"{st['planning_ms_max']:.0f} ms", "-"))
    return rows


def _planning(m: dict) -> list[Row]:
    tk = m["tracking"]
    return [("the thesis's case without repulsion: points out of the image, farthest", f"{m['without_repulsion']['points_left_image']} of 4, "
             f"{-m['without_repulsion']['min_border_px']:.0f} px out", "out of view (Fig. 5.10)"),
            ("with the visibility potential: least distance to the border", f"{m['with_repulsion']['min_border_px']:.0f} px",
             "all in view (Fig. 5.11)"),
            ("tracking the planned image trajectory: largest error; final error to the goal image",
             f"{tk['max_tracking_error_px']:.1f} px; {tk['final_error_px']:.2f} px", "below 10 px")] + (
        [("Q-learning (Fig. 5.12): episodes; acceleration energy before -> after",
          f"{m['q_learning']['episodes']}; {m['q_learning']['energy_before']['acceleration']:.3f} -> "
          f"{m['q_learning']['energy_after']['acceleration']:.3f}", "20 episodes; lower energy")]
        if m.get("q_learning") else []) + _planning_random(m.get("random"))


def _planning_random(r: dict | None) -> list[Row]:
    """The random set: per condition and method, converged and out of view, and the path ratio's median."""
    if not r:
        return []
    st = r["starts"]
    rows: list[Row] = [("random starts: count; rotation median / max; translation median / max",
                        f"{r['cases']}; {st['rotation_deg']['median']:.0f} / {st['rotation_deg']['max']:.0f} deg; "
                        f"{st['translation_m']['median']:.2f} / {st['translation_m']['max']:.2f} m", "-")]
    for cond, table in r["table"].items():
        for name, t in table.items():
            if name == "q_learning_change":
                e, ln = t["plan_energy_relative"], t["plan_translation_relative"]
                rows.append((f"{cond}: Q-learning against the potential field alone, planned energy and "
                             f"translation (mean +- sd)", f"{100 * e['mean']:+.2f} +- {100 * e['std']:.2f} %; "
                             f"{100 * ln['mean']:+.2f} +- {100 * ln['std']:.2f} %; learnt path kept on "
                             f"{t['cases_learnt_path_kept']} of {t['cases']}", "lower energy"))
                continue
            pr = t["path_ratio"]["median"]
            rows.append((f"{cond}, {name}: converged below 1 px; runs with a point out of view; path ratio (median)",
                         f"{t['converged']}/{t['runs']}; {t['left_view']}; {_f(pr, 2) if pr is not None else '-'}",
                         "-"))
    return rows


def _routes(m: dict) -> list[Row]:
    rows: list[Row] = []
    for r in m["rounds"]:
        views = f"; {r['views']} ({r['route_views']})" if "views" in r else ""
        rows.append((f"round {r['round']}{' (learning on)' if m['learn'] else ' (no learning)'}: success; path ratio "
                     f"median / max; error at the goal, median; shortcut edges in the memory"
                     f"{'; views (route views added this round)' if views else ''}",
                     f"{r['success_rate']:.2f}; {r['path_ratio_median']:.2f} / {r['path_ratio_max']:.2f}; "
                     f"{r['translational_error_mm_median']:.1f} mm; {r['shortcuts']}{views}",
                     "shorter paths with use" if r is m["rounds"][-1] else "-"))
    return rows


def _servo_visibility(m: dict) -> list[Row]:
    rows: list[Row] = []
    kin = m.get("kinematic") or {}
    for head in ("fast_head", "slow_head"):
        if not kin.get(head):
            continue
        k, t = kin[head], kin[head]["table"]
        w = t["potential_where_plain_left_view"]
        name = "slow head ({:.1f} s)".format(kin.get("slow_head_s", 0)) if head == "slow_head" else "fast head"
        rows.append((f"the robot's kinematics, {name}, {k['starts']} starts: converged; target "
                     f"out of view, plain servo / potential field; path length, median",
                     f"{t['plain']['converged']} / {t['potential']['converged']}; {t['plain']['left_view']} / "
                     f"{t['potential']['left_view']}; {t['plain']['path_length_m_median']:.2f} / "
                     f"{t['potential']['path_length_m_median']:.2f} m", "features kept in view (Sect. 5.4.2)"))
        if w["starts"]:
            rows.append((f"{name}: the potential field on the starts where the plain servo lost "
                         "the target: converged, out of view; path length over the plain servo's (median)",
                         f"{w['converged']} / {w['starts']}, {w['left_view']}; {_f(w['path_length_ratio_median'], 3)}",
                         "-"))
    for mode, v in (m.get("summary") or {}).items():
        rows.append((f"MuJoCo robot, {mode}: within 100 mm and 10 deg; target partly out of view; error, median",
                     f"{v['success']} / {v['runs']}; {v['left_view']}; {v['translational_error_mm_median']:.0f} mm, "
                     f"{v['rotational_error_deg_median']:.2f} deg", "-"))
    if m.get("starts_where_plain_left_view"):
        p = m["potential_on_those"]
        rows.append(("MuJoCo robot, the starts where the plain servo lost the target: the potential field's "
                     "successes, out of view", f"{p['success']} / {m['starts_where_plain_left_view']}, "
                                               f"{p['left_view']}", "-"))
    return rows


def _faults(m: dict) -> list[Row]:
    rows = [(f"{kind}: successes, safe stops, median error",
             f"{round(v['success_rate'] * v['runs'])} of {v['runs']}, {v['safe_stops']}, "
             f"{v['translational_error_mm_median']:.0f} mm", "-") for kind, v in m["faults"].items()]
    rows.append(("collisions, false arrivals, memory unchanged",
                 f"{m['collisions']}, {m['false_arrivals']}, {'yes' if m['memory_unchanged'] else 'NO'}", "-"))
    return rows


def _learning(m: dict) -> list[Row]:
    last = m["passes"][-1]
    rows = [(f"{meth} localization: day 0, last pass with learning on / off",
             f"{_f(m['day0']['off'][meth], 2)}, {_f(last['localization_on'][meth], 2)} / "
             f"{_f(last['localization_off'][meth], 2)}",
             "81 -> 85 %, 83 -> 88 % (KPCA -> IKPCA)" if meth in ("kpca", "ikpca") else "-")
            for meth in last["localization_on"]]
    if "within" in m:
        w = m["within"]
        rows += [(f"{meth} within {w['metres']:g} m and {w['degrees']:g} deg: day 0, last pass on / off",
                  f"{_f(m['day0']['within_off'][meth], 2)}, {_f(last['localization_within_on'][meth], 2)} / "
                  f"{_f(last['localization_within_off'][meth], 2)}", "-") for meth in last["localization_within_on"]]
        rows.append(("queries with a view that close: day 0, last pass on / off",
                     f"{_f(m['day0']['covered_off'], 2)}, {_f(last['covered_on'], 2)} / {_f(last['covered_off'], 2)}",
                     "-"))
    rows.append(("navigation success, lowest pass (learning on)", _f(min(p["navigation_success"] for p in m["passes"]), 2),
                 "-"))
    rows.append(("views: day 0, last pass (budget)", f"{m['passes'][0]['views_off']}, {last['views_on']} "
                                                     f"({m['budget_views']})", "-"))
    return rows


def _bench_learning(m: dict) -> list[Row]:
    rows = [(f"{r['landmarks']} landmarks: one view's update / refit (visnav, sklearn randomized)",
             f"{r['update_ms_median']:.1f} ms / {r['refit_s_visnav']:.2f} s, {r['refit_s_sklearn_randomized']:.2f} s",
             "-") for r in m["sizes"]]
    rows.append(("update over refit at 2000 landmarks; cost growth exponent",
                 f"{_f(m.get('ratio_at_2000'), 4)}; {_f(m.get('growth_exponent'), 2)}", "-"))
    return rows


def _bench_sweep(m: dict) -> list[Row]:
    return [(f"{len(m['tasks'])} tasks of {m['stage']}: one at a time, on {m['workers']} workers",
             f"{m['one_at_a_time_s'] / 60:.1f} min, {m['parallel_s'] / 60:.1f} min", "-"),
            ("ratio (target <= 0.6); tables the same", f"{m['ratio']:.2f}; {'yes' if m['tables_identical'] else 'NO'}",
             "-")] + ([("parallel run started (longest first by the one-at-a-time times)",
                        ", ".join(m["parallel_start_order"]), "-")] if m.get("parallel_start_order") else [])


def _rooms(m: dict) -> list[Row]:
    s, st = m["single"], m["stream"]
    views = ", ".join(f"room {k}: {v}" for k, v in m["views_in_room"].items())
    rows = [(f"twin rooms {m['twin_rooms']}, views stored ({views})", str(sum(m["views_in_room"].values())), "-"),
            (f"single frames in the twin rooms ({s['queries']}): answer in the own room / the twin / another room",
             f"{_f(s['own_room'])} / {_f(s['twin_room'])} / {_f(s['other_room'])}", "-"),
            ("single frames: the view nearest the query retrieved", _f(s["correct"]), "-")]
    if st.get("frames_in_room"):
        names = {"single": "one frame (retrieval and floor check)", "ranking": "retrieval alone",
                 "sequence": "the graph's sequence filter", "odometry": "the odometry's place filter"}
        rows += [(f"walks in from the corridor, {st['frames_in_room']} frames in the room, {name}: own room / twin",
                  f"{_f(st[k]['own_room'])} / {_f(st[k]['twin_room'])}", "-")
                 for k, name in names.items() if k in st]
        rows.append(("walk frames: the view nearest the frame retrieved, one frame / sequence filter / with odometry",
                     " / ".join(_f(st.get(f"{k}_correct")) for k in ("single", "sequence", "odometry")), "-"))
    return rows


def _generic(m: dict) -> list[Row]:
    return [(k, _f(v) if isinstance(v, float) else str(v), "-") for k, v in m.items()
            if isinstance(v, (int, float, str)) and not isinstance(v, bool) and k != "wall_time_s"][:12]


FORMATS: dict[str, Callable[[dict], list[Row]]] = {
    "demo": _demo, "explore": _explore, "eval navigation": _navigation, "eval localization": _localization,
    "eval vpr": _vpr, "bench geometry": _geometry, "eval servo-sim": _servo_sim, "eval homography": _homography,
    "bench memory": _bench_memory, "eval planning": _planning, "eval routes": _routes, "eval faults": _faults, "bench learning": _bench_learning,
    "bench sweep": _bench_sweep, "eval rooms": _rooms,
    "eval learning": _learning, "eval servo-nonrigid": _servo_nonrigid,
    "eval servo-essential": _servo_essential, "eval servo-visibility": _servo_visibility,
}


def collect_results(folder: str | Path) -> list[tuple[Path, dict]]:
    """Every ``result.json`` envelope under ``folder`` (sorted by path);
    InvalidInputError when there is none, or one is not an envelope of this
    version."""
    root = Path(folder)
    if not root.is_dir():
        raise InvalidInputError(f"{root} is not a folder of results")
    found = []
    for p in sorted(root.rglob(RESULT_FILE)):
        try:
            env = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InvalidInputError(f"{p} is not JSON: {exc}") from exc
        if not isinstance(env, dict) or "stage" not in env or "metrics" not in env:
            raise InvalidInputError(f"{p} is not a visnav result file (no stage and metrics)")
        if env.get("envelope_version") != ENVELOPE_VERSION:
            raise InvalidInputError(f"{p} has result format {env.get('envelope_version')!r}; this visnav reads "
                                    f"{ENVELOPE_VERSION} (run its stage again)")
        found.append((p, env))
    if not found:
        raise InvalidInputError(f"no {RESULT_FILE} under {root}")
    return found


def _where(cfg: dict) -> str:
    parts = []
    if "layout" in cfg:
        parts.append(f"{cfg['layout']} seed {cfg.get('seed')}")
    if "layouts" in cfg:
        parts.append(f"{', '.join(cfg['layouts'])}, seeds {', '.join(map(str, cfg.get('seeds', [])))}")
    from visnav.experiments.configs import config_dict  # noqa: PLC0415
    from visnav.sim.config import WorldOptions  # noqa: PLC0415

    default = config_dict(WorldOptions())
    opts = {k: v for k, v in (cfg.get("options") or {}).items() if default.get(k) != v}
    if opts:
        parts.append(", ".join(f"{k} {v}" for k, v in opts.items()))
    return "; ".join(parts)


def render_results(results: list[tuple[Path, dict]], root: Path) -> str:
    """The Markdown page for ``results`` (paths relative to ``root``)."""
    lines = ["# Results", "",
             "Generated by `visnav docs results` from the result files under "
             f"`{root.as_posix()}`; do not edit by hand. Each section is one run: the command's "
             "stage, the world it ran on, its numbers beside the thesis's, and what it ran with. "
             "The full config of a run is in its `result.json`; `visnav <stage> --config "
             "<that file> --out DIR` repeats it.", ""]
    for p, env in results:
        rel = p.relative_to(root).parent.as_posix()
        cfg, m = env.get("config") or {}, env["metrics"]
        where = _where(cfg)
        lines += [f"## {env['stage']}" + (f": {where}" if where else ""), "", f"From `{rel}/{RESULT_FILE}`.", "",
                  "| quantity | visnav | the thesis |", "|---|---|---|"]
        try:
            rows = FORMATS.get(env["stage"], _generic)(m)
        except (KeyError, TypeError, ValueError):
            rows = _generic(m)
        lines += [f"| {q} | {v} | {t} |" for q, v, t in rows]
        vers = env.get("versions") or {}
        lib = ", ".join(f"{k} {vers[k]}" for k in ("visnav", "mujoco", "cv2", "numpy") if k in vers)
        raw = env.get("git_commit") or "no git checkout"
        # the short hash, and whether the tree had changes not yet committed when it ran
        commit = raw.split("+")[0][:12] + (" with changes not yet committed" if raw.endswith("+changes") else "")
        lines += ["", f"Measured with {lib}; commit {commit}; {env.get('wall_time_s', 0) / 60:.1f} min of wall time.",
                  ""]
    return "\n".join(lines).rstrip() + "\n"


def write_results_doc(results_dir: str | Path, out_path: str | Path) -> Path:
    """Write the page for every result under ``results_dir`` to ``out_path``."""
    root = Path(results_dir)
    out = check_output_path(out_path, kind="file")
    text = render_results(collect_results(root), root)  # the results are read before anything is made
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(out)
    return out
