"""The ``visnav`` command.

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

DEFAULT_LAYOUT = "lab-cluttered"


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit code 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"visnav: error: {message} (see '{self.prog} --help')\n")


def _world_args(p: argparse.ArgumentParser, *, required: bool) -> None:
    from visnav.sim.config import LIGHTING_PRESETS  # noqa: PLC0415

    p.add_argument("--layout", default=None if required else DEFAULT_LAYOUT, required=required,
                   help="world layout: lab-cluttered, lab-open or corridor")
    p.add_argument("--seed", type=int, default=0, help="world seed (same seed, same world)")
    p.add_argument("--lighting", default="normal", choices=LIGHTING_PRESETS, help="lighting preset")
    p.add_argument("--scene-change", action="store_true", help="move part of the furniture")
    p.add_argument("--moving-obstacle", action="store_true", help="add a person walking back and forth")
    p.add_argument("--floor-like-walls", action="store_true", help="fault: the floor gets the walls' texture")
    p.add_argument("--door-width", type=float, default=None, help="fault: corridor doorway width in metres")
    p.add_argument("--width", type=int, default=320, help="camera width in pixels (default 320)")
    p.add_argument("--height", type=int, default=240, help="camera height in pixels (default 240)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="visnav", description="Vision-based robot navigation from an online visual experience.")
    parser.add_argument("--quiet", action="store_true", help="no progress messages")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    demo = sub.add_parser("demo", help="the main job: explore the default world from images, then navigate to goal views, report")
    _world_args(demo, required=False)
    demo.add_argument("--out", default="out/demo", help="report folder (default out/demo)")

    teach = sub.add_parser("teach", help="a scripted teach route (the classical alternative to exploration)")
    _world_args(teach, required=True)
    teach.add_argument("--out", required=True, help="report folder")

    ex = sub.add_parser("explore", help="explore a sim world from images and build the visual memory")
    _world_args(ex, required=True)
    ex.add_argument("--out", required=True, help="output folder (memory.sqlite, figures, exploration.json)")
    ex.add_argument("--strategy", default="nearest", choices=("nearest", "information-gain"),
                    help="which horizon to visit next (default nearest, the thesis's)")
    ex.add_argument("--floor", default="geometric-context", choices=("geometric-context", "template"),
                    help="floor segmentation (default geometric-context)")

    nv = sub.add_parser("navigate", help="drive to a goal view of a memory, from images only")
    _world_args(nv, required=True)
    nv.add_argument("--memory", required=True, help="memory folder (memory.sqlite, from visnav explore)")
    nv.add_argument("--goal", required=True, help="goal: a view id of the memory, or an image file to localize")
    nv.add_argument("--out", required=True, help="output folder (navigation.json, navigation.png)")
    nv.add_argument("--start", default=None, help="start pose 'x,y,theta' (m, m, rad; default: the memory's first place)")

    mem = sub.add_parser("memory", help="work on a stored visual memory")
    msub = mem.add_subparsers(dest="memory_command", required=True, parser_class=_Parser)
    mcl = msub.add_parser("close-loops", help="correct the stored poses by the floor that views of different visits "
                                              "share (the odometry's poses are kept)")
    mcl.add_argument("--memory", required=True, help="memory.sqlite, or a folder holding it")
    mcl.add_argument("--json", default=None, help="write the loop-closure report here")
    mbi = msub.add_parser("build-index", help="learn and store what retrieval needs beyond the views (appearance "
                                              "models, visual words); explore and teach do it themselves")
    mbi.add_argument("--memory", required=True, help="memory.sqlite, or a folder holding it")

    world = sub.add_parser("world", help="inspect simulated worlds")
    wsub = world.add_subparsers(dest="world_command", required=True, parser_class=_Parser)
    show = wsub.add_parser("show", help="PNGs of the map and of camera views of one world")
    _world_args(show, required=True)
    show.add_argument("--out", required=True, help="output folder")

    ev = sub.add_parser("eval", help="evaluations that write JSON")
    esub = ev.add_subparsers(dest="eval_command", required=True, parser_class=_Parser)
    eh = esub.add_parser("homography", help="homography accuracy on image pairs (Oxford affine format)")
    eh.add_argument("--dataset", required=True, help="folder with img1.*, img2.*, ... and H1to2p, ...")
    eh.add_argument("--json", required=True, help="output JSON file")
    eh.add_argument("--detector", default="sift", choices=("sift", "orb", "akaze"), help="feature detector (default sift)")
    eh.add_argument("--no-affine", action="store_true", help="skip affine view synthesis (ASIFT): faster, fails on wide baselines")

    ev_vpr = esub.add_parser("vpr", help="place recognition (retrieval) on a reference/query set with a ground-truth CSV")
    ev_vpr.add_argument("--ref", required=True, help="folder of reference images")
    ev_vpr.add_argument("--query", required=True, help="folder of query images")
    ev_vpr.add_argument("--ground-truth", required=True, help="CSV with query_file and matching_ref_files")
    ev_vpr.add_argument("--json", required=True, help="output JSON file")

    el = esub.add_parser("localization", help="qualitative localization in a sim world: route, offset, viewpoint and lighting queries")
    el.add_argument("--layout", required=True, help="world layout")
    el.add_argument("--seed", type=int, required=True, help="world seed")
    el.add_argument("--json", required=True, help="output JSON file")
    el.add_argument("--out", help="folder for the memory and figures")
    el.add_argument("--memory", help="memory folder (memory.sqlite + truth.json) to use instead of a teach route")
    el.add_argument("--queries", type=int, default=60, help="queries per set (default 60)")
    el.add_argument("--queries-on", choices=("memory", "teach", "floor"), default="memory",
                    help="query poses along the memory's own trajectory (default), along the teach route of the "
                         "same world, or uniformly over its reachable floor (both: to score two memories of one "
                         "world on the same queries)")

    en = esub.add_parser("navigation", help="the Table 4.1 protocol (destinations x starts 80-100 cm away) and long missions")
    _world_args(en, required=True)
    en.add_argument("--json", required=True, help="output JSON file")
    en.add_argument("--out", help="folder for figures (and the memory when exploring)")
    en.add_argument("--memory", help="memory folder (memory.sqlite + truth.json) instead of exploring first")
    en.add_argument("--destinations", type=int, default=8, help="destination views (default 8, as Table 4.1)")
    en.add_argument("--starts", type=int, default=10, help="starts per destination (default 10, as Table 4.1)")
    en.add_argument("--missions", type=int, default=4, help="long missions between places (default 4)")

    ee = esub.add_parser("exploration", help="explore several worlds and report every run (coverage, collisions, stalls)")
    ee.add_argument("--layouts", nargs="+", default=["lab-cluttered", "lab-open"], help="layouts (default both labs)")
    ee.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5], help="world seeds (default 1 2 3 4 5)")
    ee.add_argument("--strategies", nargs="+", default=["nearest"], choices=["nearest", "information-gain"],
                    help="horizon strategies to run on every world (default nearest)")
    ee.add_argument("--floor", default="geometric-context", choices=["geometric-context", "template"],
                    help="floor segmentation (default geometric-context)")
    ee.add_argument("--json", required=True, help="output JSON file")
    ee.add_argument("--out", required=True, help="folder for every run's memory, figures and exploration.json")

    es = esub.add_parser("servo-sim", help="the thesis's simulated servo experiments (Figs. 4.9-4.12, App. B Fig. 5)")
    es.add_argument("--out", required=True, help="output folder for figures and result.json")
    es.add_argument("--json", required=True, help="output JSON file")

    bench = sub.add_parser("bench", help="benchmarks that write JSON")
    bsub = bench.add_subparsers(dest="bench_command", required=True, parser_class=_Parser)
    bsim = bsub.add_parser("sim", help="rendering frames/s and physics steps/s")
    bsim.add_argument("--json", required=True, help="output JSON file")
    bsim.add_argument("--frames", type=int, default=300, help="frames rendered per resolution")
    bgeo = bsub.add_parser("geometry", help="homography decomposition accuracy and servo-iteration time")
    bgeo.add_argument("--json", required=True, help="output JSON file")
    bgeo.add_argument("--configs", type=int, default=1000, help="random configurations (default 1000)")
    bgeo.add_argument("--min-baseline", type=float, default=0.15,
                      help="least camera displacement |t|/d of the configurations (default 0.15; "
                           "the JSON also scores the same seed with no bound)")
    bmem = bsub.add_parser("memory", help="retrieval latency, recall and bytes per view at 100, 1000, 10000 views")
    bmem.add_argument("--json", required=True, help="output JSON file")
    bmem.add_argument("--sizes", default="100,1000,10000", help="comma-separated memory sizes (default 100,1000,10000)")
    bmem.add_argument("--queries", type=int, default=200, help="queries per size (default 200)")
    return parser


def _configs(args):
    from visnav.sim.config import CameraConfig, RobotConfig, WorldOptions  # noqa: PLC0415
    from visnav.sim.layouts import LAYOUTS  # noqa: PLC0415

    if args.layout not in LAYOUTS:
        raise InvalidInputError(f"unknown layout {args.layout!r}; choose one of {', '.join(LAYOUTS)}")
    if args.seed < 0:
        raise InvalidInputError(f"seed must be >= 0, got {args.seed}")
    camera = CameraConfig(width=args.width, height=args.height)
    camera.validate()
    options = WorldOptions(lighting=args.lighting, scene_change=args.scene_change, moving_obstacle=args.moving_obstacle,
                           floor_like_walls=args.floor_like_walls, door_width_m=args.door_width)
    options.validate()
    return options, RobotConfig(camera=camera)


def _memory_path(arg: str) -> Path:
    path = Path(arg)
    path = path / "memory.sqlite" if path.is_dir() else path
    if not path.is_file():
        raise InvalidInputError(f"no memory at {path}")
    return path


def _run(args) -> int:
    progress = not args.quiet
    if args.command == "demo":
        from visnav.experiments.demo import run_demo  # noqa: PLC0415

        options, robot = _configs(args)
        s = run_demo(args.layout, args.seed, args.out, options=options, robot=robot, progress=progress)
        out, e = Path(args.out), s["exploration"]
        legs = "; ".join(f"view {g['goal_view']} {g['translational_error_mm']:.0f} mm/{g['rotational_error_deg']:.1f} deg"
                         for g in s["tour"])
        print(f"demo: explored {args.layout} seed {args.seed}: coverage {e['coverage']:.3f}, {e['collisions']} "
              f"collisions, {e['views']} views at {e['places']} places ({e['reason']}); then navigated to "
              f"{s['reached']}/{len(s['tour'])} goal views within 100 mm and 10 deg ({legs}), {s['collisions']} "
              f"collisions; report {out / 'tour.png'}, {out / 'map.png'}, {out / 'tour.json'}")
        return 0
    if args.command == "teach":
        from visnav.experiments.teach import TeachConfig, run_teach  # noqa: PLC0415

        options, robot = _configs(args)
        summary = run_teach(TeachConfig(layout=args.layout, seed=args.seed, options=options, robot=robot), args.out,
                            progress=progress)
        lc = summary["loop_closure"]
        closed = f", poses loop-closed by {lc['accepted']} floor edges" if lc else ""
        print(f"teach: {summary['views']} views stored in {Path(args.out) / 'memory.sqlite'}{closed}")
        return 0
    if args.command == "explore":
        from visnav.experiments.explore import ExploreConfig, run_explore  # noqa: PLC0415
        from visnav.exploration.explorer import ExplorerConfig  # noqa: PLC0415

        options, robot = _configs(args)
        cfg = ExploreConfig(layout=args.layout, seed=args.seed, method=args.floor, options=options, robot=robot,
                            explorer=ExplorerConfig(strategy=args.strategy))
        s = run_explore(cfg, args.out, progress=progress)
        lc = s.get("loop_closure") or {}
        closed = (f"; loop closure: {lc['accepted']} floor edges, poses moved by up to {lc['max_shift_m']:.2f} m"
                  if lc else "")
        print(f"explore: coverage {s['coverage']:.3f}, {s['collisions']} collisions, {s['views']} views, "
              f"{s['path_length_m']:.1f} m, {s['sim_time_s']:.0f} s simulated ({s['reason']}){closed} -> "
              f"{Path(args.out) / 'exploration.json'}")
        return 0
    if args.command == "navigate":
        from visnav.experiments.navigate import run_navigate  # noqa: PLC0415

        options, robot = _configs(args)
        start = None
        if args.start is not None:
            try:
                start = tuple(float(x) for x in args.start.split(","))
            except ValueError:
                start = ()
            if len(start) != 3:
                raise InvalidInputError(f"--start must be 'x,y,theta', got {args.start!r}")
        s = run_navigate(args.memory, args.layout, args.seed, args.goal, args.out, start=start, options=options,
                         robot=robot, progress=progress)
        sc = s.get("score")
        print(f"navigate: {s['result']['reason']}" + (f", {sc['translational_error_mm']:.1f} mm and "
                                                        f"{sc['rotational_error_deg']:.2f} deg from the goal" if sc else "")
              + f", {s['collisions']} collisions -> {Path(args.out) / 'navigation.json'}")
        return 0
    if args.command == "eval" and args.eval_command == "navigation":
        from visnav.experiments.eval_navigation import NavigationEvalConfig, eval_navigation  # noqa: PLC0415

        options, robot = _configs(args)
        if min(args.destinations, args.starts) < 1 or args.missions < 0:
            raise InvalidInputError("--destinations and --starts must be >= 1, --missions >= 0")
        cfg = NavigationEvalConfig(layout=args.layout, seed=args.seed, destinations=args.destinations,
                                   starts_per_destination=args.starts, missions=args.missions, options=options,
                                   robot=robot)
        res = eval_navigation(cfg, args.json, args.out, memory_dir=args.memory, progress=progress)
        print(f"eval navigation: success {res['success_rate']:.3f}, median {res['translational_error_mm_median']:.1f} mm "
              f"and {res['rotational_error_deg_median']:.2f} deg, {res['collisions']} collisions -> {args.json}")
        return 0
    if args.command == "eval" and args.eval_command == "exploration":
        from visnav.experiments.eval_exploration import eval_exploration  # noqa: PLC0415
        from visnav.experiments.explore import ExploreConfig  # noqa: PLC0415
        from visnav.sim.layouts import LAYOUTS  # noqa: PLC0415

        bad = [x for x in args.layouts if x not in LAYOUTS]
        if bad or min(args.seeds) < 0:
            raise InvalidInputError(f"layouts must be among {', '.join(LAYOUTS)} and seeds >= 0 (got {bad or args.seeds})")
        res = eval_exploration(args.layouts, args.seeds, args.json, args.out, strategies=args.strategies,
                               base=ExploreConfig(method=args.floor), progress=progress)
        print("eval exploration: " + "; ".join(
            f"{k}: coverage min {v['coverage_min']:.3f} median {v['coverage_median']:.3f}, {v['collisions']} collisions, "
            f"{v['stalled_runs']} stalled of {v['runs']}" for k, v in res["summary"].items()) + f" -> {args.json}")
        return 0
    if args.command == "memory" and args.memory_command == "build-index":
        from visnav.memory.experience import VisualExperience  # noqa: PLC0415

        path = _memory_path(args.memory)
        with VisualExperience.open(path) as exp:
            built = exp.build_index()
        print(f"memory build-index: {', '.join(built['models'])} and {built['vocabulary_words']} visual words from "
              f"{built['views']} views -> {path}")
        return 0
    if args.command == "memory" and args.memory_command == "close-loops":
        from visnav.experiments.common import Progress, write_json  # noqa: PLC0415
        from visnav.memory.experience import VisualExperience  # noqa: PLC0415
        from visnav.memory.posegraph import close_loops  # noqa: PLC0415

        path = _memory_path(args.memory)
        with VisualExperience.open(path) as exp:
            _, rep = close_loops(exp, progress=Progress("close-loops", progress))
        if args.json:
            write_json(args.json, rep.to_dict())
        print(f"memory close-loops: {rep.accepted} floor edges of {rep.tried} registrations tried ({rep.gated} gated, "
              f"{rep.rejected} rejected); stored poses moved by up to {rep.max_shift_m:.2f} m -> {path}")
        return 0
    if args.command == "world":
        from visnav.experiments.world_show import show_world  # noqa: PLC0415

        options, robot = _configs(args)
        show_world(args.layout, args.seed, args.out, options=options, robot=robot, progress=progress)
        print(f"world: pictures in {args.out}")
        return 0
    if args.command == "eval" and args.eval_command == "homography":
        from visnav.experiments.eval_homography import eval_homography  # noqa: PLC0415

        res = eval_homography(args.dataset, args.json, detector=args.detector, affine=not args.no_affine, progress=progress)
        print(f"eval homography: {sum(r['success'] for r in res['pairs'])}/{len(res['pairs'])} pairs under "
              f"{res['success_threshold_px']:.0f} px, median corner error {res['median_corner_error_px']:.2f} px -> {args.json}")
        return 0
    if args.command == "eval" and args.eval_command == "vpr":
        from visnav.experiments.eval_vpr import eval_vpr  # noqa: PLC0415

        res = eval_vpr(args.ref, args.query, args.ground_truth, args.json, progress=progress)
        best = res["methods"][res["default"]]
        print(f"eval vpr: default {res['default']} recall@1 {best['recall@1']:.3f}, recall@5 {best['recall@5']:.3f} -> {args.json}")
        return 0
    if args.command == "eval" and args.eval_command == "localization":
        from visnav.experiments.eval_localization import (  # noqa: PLC0415
            LocalizationEvalConfig,
            eval_localization,
            format_by_nearest_view,
        )
        from visnav.sim.layouts import LAYOUTS  # noqa: PLC0415

        if args.layout not in LAYOUTS:
            raise InvalidInputError(f"unknown layout {args.layout!r}; choose one of {', '.join(LAYOUTS)}")
        if args.seed < 0 or args.queries < 2:
            raise InvalidInputError("seed must be >= 0 and --queries >= 2")
        cfg = LocalizationEvalConfig(layout=args.layout, seed=args.seed, queries_per_set=args.queries,
                                     queries_on=args.queries_on)
        res = eval_localization(cfg, args.json, args.out, memory_dir=args.memory, progress=progress)
        d = res["default"]
        print("eval localization: " + ", ".join(f"{k} {v[d]:.3f}" for k, v in res["query_sets"].items())
              + f" ({d}) -> {args.json}")
        print("  by distance to the nearest view: " + format_by_nearest_view(res["by_nearest_view"]))
        within = res["retrieved_within"]
        radii = " / ".join(k.removesuffix("_m") for k in next(iter(within.values()))[d])
        print(f"  retrieved view within {radii} m of the query: " + ", ".join(
            f"{k} " + " / ".join(f"{x:.2f}" for x in w[d].values()) for k, w in within.items()))
        return 0
    if args.command == "eval" and args.eval_command == "servo-sim":
        from visnav.experiments.servo_sim import eval_servo_sim  # noqa: PLC0415

        res = eval_servo_sim(args.out, args.json, progress=progress)
        ok = sum(e["converged"] for e in res["experiments"].values())
        uni = "".join(f"; unicycle robot ({p}) {v['success_rate']:.2f} within 100 mm, median "
                      f"{v['translational_error_mm_median']:.1f} mm" for p, v in (res["unicycle_robot"] or {}).items())
        print(f"eval servo-sim: {ok}/{len(res['experiments'])} camera runs converged{uni}; figures in {args.out} -> {args.json}")
        return 0
    if args.command == "bench" and args.bench_command == "memory":
        from visnav.experiments.bench_memory import bench_memory  # noqa: PLC0415

        try:
            sizes = tuple(int(x) for x in args.sizes.split(","))
        except ValueError:
            raise InvalidInputError(f"--sizes must be comma-separated integers, got {args.sizes!r}") from None
        if args.queries < 1:
            raise InvalidInputError(f"--queries must be >= 1, got {args.queries}")
        res = bench_memory(args.json, sizes=sizes, queries=args.queries, progress=progress)
        big = res["sizes"][str(max(sizes))]
        print(f"bench memory: {max(sizes)} views, hnsw {big['hnsw']['ms_per_query_median']:.2f} ms "
              f"(exact {big['exact']['ms_per_query_median']:.2f} ms), recall difference "
              f"{big['recall_difference']:+.3f} -> {args.json}")
        return 0
    if args.command == "bench" and args.bench_command == "geometry":
        from visnav.experiments.bench_geometry import bench_geometry  # noqa: PLC0415

        if args.configs < 1:
            raise InvalidInputError(f"--configs must be >= 1, got {args.configs}")
        if not 0.0 <= args.min_baseline < 1.0:
            raise InvalidInputError(f"--min-baseline must be in [0, 1), got {args.min_baseline}")
        res = bench_geometry(args.json, configs=args.configs, min_baseline=args.min_baseline, progress=progress)
        print(f"bench geometry: decomposition correct {res['decomposition_correct_rate']:.3f}, servo iteration "
              f"{res['servo_iteration_ms_median']:.2f} ms vs OpenCV {res['opencv_pipeline_ms_median']:.2f} ms -> {args.json}")
        return 0
    if args.command == "bench":
        from visnav.experiments.bench_sim import bench_sim  # noqa: PLC0415

        if args.frames < 1:
            raise InvalidInputError(f"--frames must be >= 1, got {args.frames}")
        res = bench_sim(args.json, frames=args.frames, progress=progress)
        print(f"bench: render {res['render_fps_320x240']:.0f} fps at 320x240, {res['render_fps_640x480']:.0f} fps at "
              f"640x480, physics {res['physics_steps_per_s']:.0f} steps/s -> {args.json}")
        return 0
    raise AssertionError(f"unhandled command {args.command}")  # pragma: no cover


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except VisnavError as exc:
        print(f"visnav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("visnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
