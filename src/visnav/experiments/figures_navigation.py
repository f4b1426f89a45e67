"""Figures of the navigation experiment, to set beside the thesis's Fig. 4.8 and 4.13-4.15 and Table 4.1."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from visnav.experiments.figures import draw_floor_map, save_mosaic  # noqa: E402

__all__ = ["plot_navigation", "plot_table_4_1"]


def plot_navigation(world, exp, result: dict, base_truth: dict, out: Path) -> list[Path]:
    """Write ``navigation_map.png`` (graph, destinations, executed paths),
    ``table_4_1.png`` (errors per destination against the thesis's range) and
    ``mission_views.png`` (the view sequence of the first long mission)."""
    out = Path(out)
    written = []
    spec = world.spec
    fig, ax = plt.subplots(figsize=(8.5, 7.5))
    draw_floor_map(spec, ax)
    for a, b in exp.graph.edges():
        if a in base_truth and b in base_truth and exp.info(a)["place"] != exp.info(b)["place"]:
            pa, pb = base_truth[a], base_truth[b]
            ax.plot([pa[0], pb[0]], [pa[1], pb[1]], "-", color="#2ca02c", lw=0.8, alpha=0.8)
    for r in result["runs"] + result["missions"]["runs"]:
        P = np.array(r["true_path"])
        mission = r["label"].startswith("mission")
        col = ("#1f77b4" if r["success"] else "#d62728") if mission else ("#7fbf7f" if r["success"] else "#d62728")
        ax.plot(P[:, 0], P[:, 1], "-", color=col, lw=1.8 if mission else 0.8)
        ax.plot(*P[0], "o", color=col, ms=3)
    for c in result["cases"]:
        x, y, th = c["goal_pose"]
        ax.arrow(x, y, 0.3 * math.cos(th), 0.3 * math.sin(th), width=0.025, color="k", length_includes_head=True)
        ax.annotate(str(c["destination"]), (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.plot([], [], "-", color="#2ca02c", label="view graph (true view positions)")
    ax.plot([], [], "-", color="#7fbf7f", label="Table 4.1 run (success)")
    ax.plot([], [], "-", color="#1f77b4", lw=1.8, label="long mission (success)")
    ax.plot([], [], "-", color="#d62728", label="failed run")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    ax.set_title(f"navigation: {spec.layout} seed {spec.seed}: success {result['success_rate']:.2f}, median "
                 f"{result['translational_error_mm_median']:.1f} mm / {result['rotational_error_deg_median']:.2f} deg")
    fig.tight_layout()
    fig.savefig(out / "navigation_map.png", dpi=120)
    plt.close(fig)
    written.append(out / "navigation_map.png")

    # Table 4.1 as bars, the thesis's reported ranges shaded; a compared run's bars beside
    cases = [c for c in result["cases"] if c["runs"]]
    if cases:
        written.append(plot_table_4_1(result, out / "table_4_1.png"))

    # the retrieved view sequence of the first long mission that planned (Fig. 4.8 / 4.13)
    missions = [m for m in result["missions"]["runs"] if m["checkpoints"]]  # a mission that got as far as a plan
    if missions:
        m = missions[0]
        seq = list(dict.fromkeys(m["checkpoints"]))
        imgs = [exp.view(v).image for v in seq]
        caps = [f"view {v} (place {exp.info(v)['place']})" + (" goal" if v == seq[-1] else "") for v in seq]
        save_mosaic(imgs, caps, out / "mission_views.png", cols=min(6, len(imgs)))
        written.append(out / "mission_views.png")
    return written


#: how the figures name the navigator's servo modes (NavigationConfig.servo)
SERVO_LABELS = {"visnav": "visnav (hybrid retrieval, floor registration)",
                "thesis": "the thesis's method (KPCA retrieval, image homography)",
                "essential": "KPCA retrieval, essential matrix and triangulated scene"}


def _scene_tag(case: dict) -> str:
    """A destination's scene as GRIC judged it (``case["scene"]``), for a tick label."""
    model = (case.get("scene") or {}).get("model")
    return "" if model is None else "\n" + model[0].upper()


def plot_table_4_1(result: dict, path: Path) -> Path:
    """Mean translational and rotational error per destination (bars; the
    compared run's beside when ``result["compared"]`` holds one) against the
    thesis's reported ranges (shaded)."""
    runs = [(SERVO_LABELS.get(result.get("servo", "visnav"), result.get("servo")), result["cases"], "#1f77b4")]
    if result.get("compared"):
        c = result["compared"]
        runs.append((SERVO_LABELS.get(c["label"], c["label"]), c["cases"], "#9467bd"))
    cases = [c for c in result["cases"] if c["runs"]]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    x = np.arange(len(cases))
    width = 0.8 / len(runs)
    for k, (label, cs, col) in enumerate(runs):
        by = {c["destination"]: c for c in cs}
        off = (k - (len(runs) - 1) / 2) * width
        rate = sum(by[c["destination"]]["successes"] for c in cases) / max(sum(by[c["destination"]]["runs"] for c in cases), 1)
        lab = f"{label}: success {rate:.2f}"
        a1.bar(x + off, [by[c["destination"]]["translational_error_mm_mean"] for c in cases], width, color=col, label=lab)
        a2.bar(x + off, [by[c["destination"]]["rotational_error_deg_mean"] for c in cases], width, color=col, label=lab)
    a1.axhspan(*result["thesis"]["translational_error_mm"], color="#ff7f0e", alpha=0.25, label="thesis (74-102 mm)")
    a1.set_ylabel("translational error, mean [mm]")
    a2.axhspan(*result["thesis"]["rotational_error_deg"], color="#ff7f0e", alpha=0.25, label="thesis (4-7 deg)")
    a2.set_ylabel("rotational error, mean [deg]")
    for a in (a1, a2):
        a.set_yscale("log")  # millimetres and metres on one axis: a missed goal does not flatten the rest
        a.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        a.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        a.set_xticks(x, [f"{c['destination']}\n{c['successes']}/{c['runs']}{_scene_tag(c)}" for c in cases], fontsize=7)
        a.set_xlabel("destination view (successes/runs; GRIC on its scene: E in depth, H planar)", fontsize=8)
    handles, labels = a1.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False)
    fig.suptitle("Table 4.1 protocol: starts 80-100 cm from each destination", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
