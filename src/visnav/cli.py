"""The ``visnav`` command.

Every command that does work is a registered stage
(:mod:`visnav.experiments.stages`): its flags set fields of the stage's
config dataclass, ``--config FILE`` (TOML, or a stage's own ``result.json``)
and repeated ``--set section.field=value`` set any field, and the run writes
``result.json`` into its output folder. Precedence, lowest first: the
config's defaults, ``--config``, the flags, ``--set``.

Every user error (a :class:`~visnav.errors.VisnavError` or a bad argument)
ends with one line on stderr, ``visnav: error: ...``, and exit code 2. Any
other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from visnav.errors import InvalidInputError, VisnavError

__all__ = ["main", "build_parser"]

SUPPRESS = argparse.SUPPRESS
#: config fields that must be given (by a flag, --config or --set), per stage
REQUIRED = {
    "teach": ("layout",), "explore": ("layout",), "navigate": ("layout", "memory", "goal"),
    "world show": ("layout",), "eval navigation": ("layout",), "eval faults": ("layout",), "eval routes": ("layout",), "eval learning": ("layout",), "learn": ("layout", "memory"), "eval localization": ("layout", "seed"),
    "eval rooms": ("layout", "seed", "memory"),
    "eval homography": ("dataset",), "sweep": ("stage", "layouts", "seeds"),
    "memory close-loops": ("memory",), "memory build-index": ("memory",), "memory check": ("memory",),
}
#: where a stage writes when neither --out nor --json is given
DEFAULT_OUT = {"demo": "out/demo"}


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit code 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"visnav: error: {message} (see '{self.prog} --help')\n")


def _floats(n: int):
    def parse(text: str) -> list[float]:
        try:
            vals = [float(x) for x in text.split(",")]
        except ValueError:
            vals = []
        if len(vals) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return vals
    return parse


def _ints(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _cfg(p: argparse.ArgumentParser, flag: str, path: str, **kw) -> None:
    """A flag that sets config field ``path`` (dotted) and only when given."""
    p.add_argument(flag, dest=f"cfg.{path}", default=SUPPRESS, **kw)


def _common(p: argparse.ArgumentParser, *, out: str | None, json: bool) -> None:
    p.add_argument("--config", default=None, metavar="FILE",
                   help="config file: TOML, or a result.json to repeat its run")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set any config field, e.g. explorer.strategy=information-gain (repeatable)")
    p.add_argument("--out", default=None, help=out or "output folder (result.json, figures)")
    if json:
        p.add_argument("--json", default=None, metavar="FILE",
                       help="also write the bare metrics here (the output folder defaults to this path "
                            "without its suffix)")


def _world_args(p: argparse.ArgumentParser) -> None:
    from visnav.sim.config import LIGHTING_PRESETS  # noqa: PLC0415

    _cfg(p, "--layout", "layout", help="world layout: lab-cluttered, lab-open, corridor or office")
    _cfg(p, "--seed", "seed", type=int, help="world seed (same seed, same world)")
    _cfg(p, "--lighting", "options.lighting", choices=LIGHTING_PRESETS, help="lighting preset (default normal)")
    _cfg(p, "--scene-change", "options.scene_change", action="store_true", help="move part of the furniture")
    _cfg(p, "--moving-obstacle", "options.moving_obstacle", action="store_true",
         help="add a person walking back and forth")
    _cfg(p, "--floor-like-walls", "options.floor_like_walls", action="store_true",
         help="fault: the floor gets the walls' texture")
    _cfg(p, "--door-width", "options.door_width_m", type=float, help="fault: doorway width of the corridor and office layouts in metres")
    _cfg(p, "--width", "robot.camera.width", type=int, help="camera width in pixels (default 320)")
    _cfg(p, "--height", "robot.camera.height", type=int, help="camera height in pixels (default 240)")


def _add_missions(sub) -> None:
    demo = sub.add_parser("demo", help="the main job: explore the default world from images, then navigate to "
                                       "goal views, report")
    _world_args(demo)
    _common(demo, out="report folder (default out/demo)", json=False)
    demo.set_defaults(stage="demo")

    teach = sub.add_parser("teach", help="a scripted teach route (the classical alternative to exploration)")
    _world_args(teach)
    _common(teach, out="report folder (memory.sqlite, summary.json, figures)", json=False)
    teach.set_defaults(stage="teach")

    ex = sub.add_parser("explore", help="explore a sim world from images and build the visual memory")
    _world_args(ex)
    _common(ex, out="output folder (memory.sqlite, figures, exploration.json)", json=False)
    _cfg(ex, "--strategy", "explorer.strategy", choices=("nearest", "information-gain"),
         help="which horizon to visit next (default nearest, the thesis's)")
    _cfg(ex, "--floor", "method", choices=("geometric-context", "template"),
         help="floor segmentation (default geometric-context)")
    ex.set_defaults(stage="explore")

    nv = sub.add_parser("navigate", help="drive to a goal view of a memory, from images only")
    _world_args(nv)
    _common(nv, out="output folder (navigation.json, navigation.png)", json=False)
    _cfg(nv, "--memory", "memory", help="memory folder (memory.sqlite, from visnav explore or teach)")
    _cfg(nv, "--goal", "goal", help="goal: a view id of the memory, or an image file to localize")
    _cfg(nv, "--start", "start", type=_floats(3),
         help="start pose 'x,y,theta' (m, m, rad; default: the memory's first place)")
    _cfg(nv, "--rerun", "rerun", metavar="FILE.rrd|connect",
         help="log the mission for the Rerun viewer as it happens (camera, pose on the map, plan, localization): "
              "to a .rrd file, or to a viewer running here; needs pip install 'visnav[rerun]'")
    nv.set_defaults(stage="navigate")

    ln = sub.add_parser("learn", help="passes of navigation missions with selective learning on, each under a "
                                      "condition of a schedule; writes the learnt memory (the given one is copied)")
    _cfg(ln, "--memory", "memory", help="memory folder (memory.sqlite + truth.json, from visnav explore)")
    _cfg(ln, "--layout", "layout", help="world layout: lab-cluttered, lab-open, corridor or office")
    _cfg(ln, "--seed", "seed", type=int, help="world seed (same seed, same world)")
    _cfg(ln, "--passes", "passes", type=int, help="passes (default 7)")
    _cfg(ln, "--missions", "missions", type=int, help="navigation missions per pass (default 4)")
    _cfg(ln, "--schedule", "schedule_file", metavar="FILE",
         help="one condition per line, e.g. dim+moved (words: normal dim warm one-light-off moved person); "
              "default: a week of lighting, moved furniture and a person")
    _common(ln, out="folder for result.json and the learnt memory (memory/)", json=False)
    ln.set_defaults(stage="learn")


def _add_memory(sub) -> None:
    mem = sub.add_parser("memory", help="work on a stored visual memory")
    msub = mem.add_subparsers(dest="memory_command", required=True, parser_class=_Parser)
    mcl = msub.add_parser("close-loops", help="correct the stored poses by the floor that views of different "
                                              "visits share (the odometry's poses are kept)")
    _cfg(mcl, "--memory", "memory", help="memory.sqlite, or a folder holding it")
    _common(mcl, out="output folder for result.json (default MEMORY/close-loops)", json=True)
    mcl.set_defaults(stage="memory close-loops")
    mbi = msub.add_parser("build-index", help="learn and store what retrieval needs beyond the views (appearance "
                                              "models, visual words); explore and teach do it themselves")
    _cfg(mbi, "--memory", "memory", help="memory.sqlite, or a folder holding it")
    _common(mbi, out="output folder for result.json (default MEMORY/build-index)", json=False)
    mbi.set_defaults(stage="memory build-index")
    mck = msub.add_parser("check", help="verify a memory: file integrity, schema, every value and array readable")
    _cfg(mck, "--memory", "memory", help="memory.sqlite, or a folder holding it")
    _common(mck, out="output folder for result.json (default MEMORY/check)", json=False)
    mck.set_defaults(stage="memory check")

    world = sub.add_parser("world", help="inspect simulated worlds")
    wsub = world.add_subparsers(dest="world_command", required=True, parser_class=_Parser)
    show = wsub.add_parser("show", help="PNGs of the map and of camera views of one world")
    _world_args(show)
    _common(show, out="output folder", json=False)
    show.set_defaults(stage="world show")


def _add_evals(sub) -> None:
    ev = sub.add_parser("eval", help="evaluations (result.json in the output folder)")
    esub = ev.add_subparsers(dest="eval_command", required=True, parser_class=_Parser)
    eh = esub.add_parser("homography", help="homography accuracy on image pairs (Oxford affine format)")
    _cfg(eh, "--dataset", "dataset", help="folder with img1.*, img2.*, ... and H1to2p, ...")
    _cfg(eh, "--detector", "detector", choices=("sift", "orb", "akaze"), help="feature detector (default sift)")
    _cfg(eh, "--no-affine", "affine", action="store_false",
         help="skip affine view synthesis (ASIFT): faster, fails on wide baselines")
    _common(eh, out=None, json=True)
    eh.set_defaults(stage="eval homography")

    vpr = esub.add_parser("vpr", help="place recognition (retrieval) on a reference/query set with a ground-truth CSV")
    _cfg(vpr, "--ref", "ref", help="folder of reference images")
    _cfg(vpr, "--query", "query", help="folder of query images")
    _cfg(vpr, "--ground-truth", "ground_truth", help="CSV with query_file and matching_ref_files")
    _cfg(vpr, "--datasets", "datasets", nargs="+", metavar="DIR",
         help="several sets instead, each a folder with ref/, query/ and ground_truth.csv: one table of methods x "
              "sets, precision-recall curves and examples")
    _cfg(vpr, "--methods", "methods", nargs="+", metavar="METHOD", help="methods to score (default all)")
    _common(vpr, out=None, json=True)
    vpr.set_defaults(stage="eval vpr")

    el = esub.add_parser("localization", help="qualitative localization in a sim world: route, offset, viewpoint "
                                              "and lighting queries")
    _cfg(el, "--layout", "layout", help="world layout")
    _cfg(el, "--seed", "seed", type=int, help="world seed")
    _cfg(el, "--memory", "memory", help="memory folder (memory.sqlite + truth.json) to use instead of a teach route")
    _cfg(el, "--queries", "queries_per_set", type=int, help="queries per set (default 60)")
    _cfg(el, "--queries-on", "queries_on", choices=("memory", "teach", "floor"),
         help="query poses along the memory's own trajectory (default), along the teach route of the same world, "
              "or uniformly over its reachable floor (both: to score two memories of one world on the same queries)")
    _common(el, out="folder for result.json, the teach memory and figures", json=True)
    el.set_defaults(stage="eval localization")

    er = esub.add_parser("rooms", help="localization in the rooms furnished alike (office): is the robot put in "
                                       "the wrong twin, from one frame and from a stream on the way in?")
    _cfg(er, "--layout", "layout", help="world layout (one with twin rooms: office)")
    _cfg(er, "--seed", "seed", type=int, help="world seed")
    _cfg(er, "--memory", "memory", help="memory folder (memory.sqlite + truth.json), e.g. an exploration's")
    _cfg(er, "--queries", "queries_per_room", type=int, help="single-frame queries per twin room (default 40)")
    _cfg(er, "--walks", "walks_per_room", type=int, help="walks from the corridor into each twin room (default 3)")
    _common(er, out="folder for result.json and rooms.png", json=True)
    er.set_defaults(stage="eval rooms")

    en = esub.add_parser("navigation", help="the Table 4.1 protocol (destinations x starts 80-100 cm away) and "
                                            "long missions")
    _world_args(en)
    _cfg(en, "--memory", "memory", help="memory folder (memory.sqlite + truth.json) instead of exploring first")
    _cfg(en, "--destinations", "destinations", type=int, help="destination views (default 8, as Table 4.1)")
    _cfg(en, "--starts", "starts_per_destination", type=int, help="starts per destination (default 10, as Table 4.1)")
    _cfg(en, "--missions", "missions", type=int, help="long missions between places (default 4)")
    _cfg(en, "--mission-min-doors", "mission_min_doors", type=int,
         help="long missions only between places whose route crosses at least this many doorways (default 0)")
    _cfg(en, "--destinations-per-room", "destinations_per_room", action="store_true",
         help="one destination in every room and corridor (a floor of many rooms) in place of --destinations")
    _cfg(en, "--servo", "navigation.servo", choices=("visnav", "thesis", "essential"),  # navigator.SERVOS
         help="visnav: the memory's retrieval and floor registration on the goal view (default); thesis: KPCA "
              "retrieval, then the image homography to the goal view, decomposed, drives the unicycle law; "
              "essential: as thesis, with the goal measured by the essential matrix and the goal scene's "
              "triangulated structure")
    _cfg(en, "--compare", "compare", metavar="RESULT",
         help="another eval navigation result (folder or result.json) on the same world and protocol, e.g. with "
              "the other --servo: drawn beside this run in table_4_1.png")
    _common(en, out="folder for result.json, figures (and the memory when exploring)", json=True)
    en.set_defaults(stage="eval navigation")

    ert = esub.add_parser("routes", help="the same long missions round after round while the memory learns "
                                         "shortcuts through the explorer's floor map (Sect. 5.4.2 on the robot)")
    _world_args(ert)
    _cfg(ert, "--memory", "memory", help="memory folder (memory.sqlite + truth.json) instead of exploring first; "
                                         "it is copied, never changed")
    _cfg(ert, "--rounds", "rounds", type=int, help="passes over the missions (default 3)")
    _cfg(ert, "--missions", "missions", type=int, help="long missions (default 8)")
    ert.add_argument("--no-learning", dest="cfg.learn", action="store_false", default=SUPPRESS,
                     help="run the rounds without learning (the reference)")
    _common(ert, out="folder for result.json, route_learning.png and the learning memory", json=True)
    ert.set_defaults(stage="eval routes")

    ef = esub.add_parser("faults", help="navigation missions with a camera, odometry or sonar fault injected on the "
                                        "way, a kidnap, or a box on the goal")
    _world_args(ef)
    _cfg(ef, "--memory", "memory", help="memory folder (memory.sqlite + truth.json) instead of exploring first")
    _cfg(ef, "--faults", "faults", nargs="+", help="faults to inject (default all: none blackout frozen blur "
                                                    "features slip encoder sonar-dead sonar-phantom kidnap "
                                                    "goal-blocked)")
    _cfg(ef, "--runs", "runs_per_fault", type=int, help="missions per fault (default 10)")
    _common(ef, out="folder for result.json, faults.png (and the memory when exploring)", json=True)
    ef.set_defaults(stage="eval faults")

    elr = esub.add_parser("learning", help="passes of navigation missions through a world that changes (light, "
                                           "furniture, a person), with selective learning on and off: "
                                           "localization and navigation after each pass")
    _cfg(elr, "--layout", "layout", help="world layout: lab-cluttered, lab-open, corridor or office")
    _cfg(elr, "--seed", "seed", type=int, help="world seed (same seed, same world)")
    _cfg(elr, "--memory", "memory", help="memory folder (memory.sqlite + truth.json) instead of exploring first")
    _cfg(elr, "--schedule", "schedule", nargs="+", help="one condition per pass, e.g. dim moved warm+moved+person")
    _cfg(elr, "--missions", "missions", type=int, help="navigation missions per pass (default 4)")
    _cfg(elr, "--queries", "queries", type=int, help="localization queries after each pass (default 60)")
    _common(elr, out="folder for result.json, learning.json, learning.png and the learning copy of the memory",
            json=True)
    elr.set_defaults(stage="eval learning")

    ee = esub.add_parser("exploration", help="explore several worlds and report every run (coverage, collisions, "
                                             "stalls)")
    _cfg(ee, "--layouts", "layouts", nargs="+", help="layouts (default both labs)")
    _cfg(ee, "--seeds", "seeds", nargs="+", type=int, help="world seeds (default 1 2 3 4 5)")
    _cfg(ee, "--strategies", "strategies", nargs="+", choices=["nearest", "information-gain"],
         help="horizon strategies to run on every world (default nearest)")
    _cfg(ee, "--floor", "floor", choices=["geometric-context", "template"],
         help="floor segmentation (default geometric-context)")
    _common(ee, out="folder for every run's memory, figures and result.json", json=True)
    ee.set_defaults(stage="eval exploration")

    es = esub.add_parser("servo-sim", help="the thesis's simulated servo experiments (Figs. 4.9-4.12, App. B Fig. 5)")
    _common(es, out="output folder for figures and result.json", json=True)
    es.set_defaults(stage="eval servo-sim")

    epl = esub.add_parser("planning", help="the thesis's path-planning case (Sect. 5.4.2, Figs. 5.10-5.13): a "
                                           "potential field that keeps the target in view, a servo tracking it, "
                                           "Q-learning, and random large displacements against the classical laws")
    _cfg(epl, "--noise", "noise_px", type=float, help="image noise of the thesis case, standard deviation in px "
                                                        "(default 0)")
    _cfg(epl, "--random", "random.count", type=int, help="random large displacements compared (default 200; 0: none)")
    _common(epl, out="folder for result.json and the figures", json=True)
    epl.set_defaults(stage="eval planning")

    evs = esub.add_parser("servo-visibility", help="the robot's potential field (the visibility constraint under the "
                                                   "non-holonomic one, Sect. 5.4.2) against the plain wall servo: on "
                                                   "the robot's kinematics, then on the MuJoCo robot from images")
    _cfg(evs, "--layout", "layout", help="world layout of the robot runs (default lab-open)")
    _cfg(evs, "--seed", "seed", type=int, help="world seed (default 0)")
    _cfg(evs, "--goals", "goals", type=int, help="goal views on the robot (default 6; 0: kinematics only)")
    _cfg(evs, "--starts", "starts_per_goal", type=int, help="starts per goal view (default 3)")
    _cfg(evs, "--kinematic", "kinematic", type=int, help="random starts on the robot's kinematics (default 200)")
    _common(evs, out="output folder for the figure and result.json", json=True)
    evs.set_defaults(stage="eval servo-visibility")

    ees = esub.add_parser("servo-essential", help="servoing on a scene that is not planar with the essential matrix "
                                                  "(Sect. 4.4), against the homography pipeline on the same scene")
    _cfg(ees, "--noise", "noise_px", type=float, help="image noise (px) of the comparison's runs (default 0)")
    _common(ees, out="output folder for the figure and result.json", json=True)
    ees.set_defaults(stage="eval servo-essential")

    enr = esub.add_parser("servo-nonrigid", help="servoing on a non-rigid target with space-time curves (App. A "
                                                 "Figs. 4, 8-10) against rigid servos on the same frames")
    _cfg(enr, "--track-hz", "track_hz", type=float, help="frame rate of the fast camera that watches a cycle per step "
                                                         "(default 100)")
    _common(enr, out="output folder for figures and result.json", json=True)
    enr.set_defaults(stage="eval servo-nonrigid")


def _sweep_args(p: argparse.ArgumentParser, *, stage: str, worlds: tuple[str, str], task_set: str,
                workers: str) -> None:
    """The flags of a sweep's stage, worlds, task settings and workers (``visnav sweep``, ``bench sweep``)."""
    _cfg(p, "--stage", "stage", help=f"the stage to sweep{stage}")
    _cfg(p, "--layouts", "layouts", nargs="+", help=f"world layouts{worlds[0]}")
    _cfg(p, "--seeds", "seeds", nargs="+", type=int, help=f"world seeds{worlds[1]}")
    _cfg(p, "--task-set", "overrides", nargs="+", metavar="KEY=VALUE", help=f"config settings of every task ({task_set})")
    _cfg(p, "--workers", "workers", type=int, help=workers)


def _add_benches(sub) -> None:
    bench = sub.add_parser("bench", help="benchmarks (result.json in the output folder)")
    bsub = bench.add_subparsers(dest="bench_command", required=True, parser_class=_Parser)
    bsim = bsub.add_parser("sim", help="rendering frames/s and physics steps/s")
    _cfg(bsim, "--frames", "frames", type=int, help="frames rendered per resolution (default 300)")
    _common(bsim, out=None, json=True)
    bsim.set_defaults(stage="bench sim")
    bgeo = bsub.add_parser("geometry", help="homography decomposition accuracy and servo-iteration time")
    _cfg(bgeo, "--configs", "configs", type=int, help="random configurations (default 1000)")
    _cfg(bgeo, "--min-baseline", "min_baseline", type=float,
         help="least camera displacement |t|/d of the configurations (default 0.15; the result also scores the "
              "same seed with no bound)")
    _common(bgeo, out=None, json=True)
    bgeo.set_defaults(stage="bench geometry")
    bmem = bsub.add_parser("memory", help="retrieval latency, recall and bytes per view at 100, 1000, 10000 views; "
                                          "opening and planning on stores of 5000 and 20000 views")
    _cfg(bmem, "--sizes", "sizes", type=_ints, help="comma-separated memory sizes (default 100,1000,10000)")
    _cfg(bmem, "--store-sizes", "store_sizes", type=_ints,
         help="comma-separated sizes of the stores written whole to time opening and planning (default 5000,20000)")
    _cfg(bmem, "--queries", "queries", type=int, help="queries per size (default 200)")
    _common(bmem, out=None, json=True)
    bmem.set_defaults(stage="bench memory")
    blrn = bsub.add_parser("learning", help="incremental kernel PCA: one view's update against a batch refit at "
                                            "500-10000 landmarks, and Fig. 5.5")
    _cfg(blrn, "--sizes", "sizes", type=_ints, help="comma-separated model sizes in landmarks "
                                                     "(default 500,1000,2000,5000,10000)")
    _cfg(blrn, "--components", "n_components", type=int, help="components kept (default 10)")
    _common(blrn, out=None, json=True)
    blrn.set_defaults(stage="bench learning")
    bswp = bsub.add_parser("sweep", help="a sweep (default: a short eval navigation on four lab worlds) one task "
                                         "at a time and on several workers: wall times, their ratio, same results")
    _sweep_args(bswp, stage=" (default 'eval navigation')", worlds=(" (default lab-open lab-cluttered)",
                                                                     " (default 12 13)"),
                task_set="default: destinations=2 starts_per_destination=2 missions=0",
                workers="workers of the parallel run (default 2)")
    _common(bswp, out=None, json=True)
    bswp.set_defaults(stage="bench sweep")


def _add_reproduce(sub) -> None:
    rp = sub.add_parser("reproduce", help="run every stage that stands for a result of the thesis (resumable); "
                                          "then visnav report DIR")
    _cfg(rp, "--quick", "quick", action="store_true",
         help="fewer runs per step and none of the full-run-only steps (7 minutes on 2 cores here)")
    _cfg(rp, "--data", "data", help="folder of the real image sets (default: $VISNAV_DATA, or shared/data beside "
                                    "the checkout)")
    _cfg(rp, "--workers", "workers", type=int, help="steps run at once (default: one per core)")
    _cfg(rp, "--steps", "steps", nargs="+", help="only these steps (default all)")
    _cfg(rp, "--backend", "backend", choices=("local", "dask"),
         help="where the steps run: worker processes here (default) or a Dask cluster (pip install 'visnav[dask]')")
    _cfg(rp, "--address", "address", help="the Dask scheduler's address (default: a local cluster started here)")
    _common(rp, out="folder for every step's results (a step already done with the same config and code is kept)",
            json=False)
    rp.set_defaults(stage="reproduce")
    sw = sub.add_parser("sweep", help="one stage over many worlds, one task per (layout, seed), on this machine's "
                                      "cores or a Dask cluster (resumable)")
    _sweep_args(sw, stage=", e.g. 'eval navigation' (its config needs layout and seed)", worlds=("", ""),
                task_set="e.g. navigation.servo=thesis", workers="tasks at once (default: one per core)")
    _cfg(sw, "--backend", "backend", choices=("local", "dask"),
         help="worker processes here (default) or a Dask cluster (pip install 'visnav[dask]')")
    _cfg(sw, "--address", "address", help="the Dask scheduler's address (default: a local cluster started here)")
    _common(sw, out="folder for every task's results and sweep.json (tasks done before with the same config and "
                    "code are kept)", json=False)
    sw.set_defaults(stage="sweep")
    rep = sub.add_parser("report", help="one self-contained report.html of every result under a folder")
    rep.add_argument("folder", help="a folder of results (from visnav reproduce, or any result.json files)")
    rep.add_argument("--out", default=None, help="the page to write (default FOLDER/report.html)")
    rep.set_defaults(stage=None)


def _add_docs(sub) -> None:
    docs = sub.add_parser("docs", help="documents generated from result files")
    dsub = docs.add_subparsers(dest="docs_command", required=True, parser_class=_Parser)
    res = dsub.add_parser("results", help="docs/results.md from every result.json under a folder")
    res.add_argument("--results", default="results", help="folder of result folders (default results)")
    res.add_argument("--out", default="docs/results.md", help="the page to write (default docs/results.md)")
    res.set_defaults(stage=None)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="visnav", description="Vision-based robot navigation from an online visual experience.")
    parser.add_argument("--quiet", action="store_true", help="no progress messages")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_missions(sub)
    _add_memory(sub)
    _add_evals(sub)
    _add_benches(sub)
    _add_reproduce(sub)
    _add_docs(sub)
    return parser


def _has(tree: dict, dotted: str) -> bool:
    node = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def _flag_overrides(args) -> dict:
    """The config fields the flags given set, as a nested mapping."""
    tree: dict = {}
    for key, value in vars(args).items():
        if key.startswith("cfg."):
            *parents, leaf = key[4:].split(".")
            node = tree
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
    return tree


def stage_config(args):
    """The stage's effective config: defaults, then --config, the flags, --set."""
    from visnav.experiments.configs import apply_overrides, load_config_file, merge, parse_assignments  # noqa: PLC0415
    from visnav.experiments.stages import STAGES  # noqa: PLC0415

    st = STAGES[args.stage]
    tree = load_config_file(args.config, args.stage) if args.config else {}
    tree = merge(merge(tree, _flag_overrides(args)), parse_assignments(args.set))
    cfg = apply_overrides(st.config_type(), tree)  # an unknown or ill-typed key first: it is what the user mistyped
    missing = [k for k in REQUIRED.get(args.stage, ()) if not _has(tree, k)]
    if missing:
        flags = ", ".join(f"--{k.replace('_', '-')}" for k in missing)
        raise InvalidInputError(f"{args.stage} needs {flags} (or the same in --config / --set)")
    return cfg


def _out_dir(args, cfg) -> Path:
    if args.out:
        return Path(args.out)
    json_path = getattr(args, "json", None)
    if json_path:
        return Path(json_path).with_suffix("")
    if args.stage in DEFAULT_OUT:
        return Path(DEFAULT_OUT[args.stage])
    if args.stage.startswith("memory "):
        mem = Path(cfg.memory)
        return (mem if mem.is_dir() else mem.parent) / args.stage.split()[1]
    raise InvalidInputError(f"{args.stage} needs --out DIR" + (" or --json FILE" if hasattr(args, "json") else ""))


def _run(args) -> int:
    if args.command == "report":
        from visnav.experiments.report import write_report  # noqa: PLC0415

        print(f"report -> {write_report(args.folder, args.out)}")
        return 0
    if args.command == "docs":
        from visnav.experiments.results_doc import collect_results, write_results_doc  # noqa: PLC0415

        path = write_results_doc(args.results, args.out)
        print(f"docs results: {len(collect_results(args.results))} results -> {path}")
        return 0
    from visnav.experiments.stage import run_stage  # noqa: PLC0415
    from visnav.experiments.stages import STAGES  # noqa: PLC0415

    cfg = stage_config(args)
    out = _out_dir(args, cfg)  # run_stage checks the config, then the output paths, before any work
    res = run_stage(args.stage, cfg, out, progress=not args.quiet, json_path=getattr(args, "json", None))
    print(f"{STAGES[args.stage].summary(res.metrics)} -> {res.path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except VisnavError as exc:
        print(f"visnav: error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line, whatever the message
        return 2
    except KeyboardInterrupt:
        print("visnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
