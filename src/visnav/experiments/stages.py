"""The registered stages: every command of ``visnav`` that does work, each a
config dataclass and a ``run(config, out_dir, progress) -> metrics``.

Importing this module registers them in :data:`visnav.experiments.stage.STAGES`;
the experiment modules themselves are imported only when a stage runs.
Configs that the experiment modules do not define themselves (the demo's, a
mission's, the benchmarks') are defined here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from visnav.errors import InvalidInputError
from visnav.experiments.common import check_world
from visnav.experiments.eval_faults import FaultEvalConfig
from visnav.experiments.eval_learning import LearnConfig, LearningEvalConfig
from visnav.experiments.eval_localization import LocalizationEvalConfig
from visnav.experiments.eval_navigation import NavigationEvalConfig
from visnav.experiments.eval_planning import PlanningEvalConfig
from visnav.experiments.eval_rooms import RoomsEvalConfig
from visnav.experiments.eval_routes import RouteEvalConfig
from visnav.experiments.explore import ExploreConfig
from visnav.experiments.servo_nonrigid import RenderedServoConfig
from visnav.experiments.servo_visibility import VisibilityServoConfig
from visnav.experiments.stage import STAGES, Stage, register
from visnav.experiments.sweep import BenchSweepConfig, SweepConfig
from visnav.experiments.teach import TeachConfig
from visnav.exploration.explorer import ExplorerConfig
from visnav.memory.posegraph import PoseGraphConfig
from visnav.navigation import NavigationConfig
from visnav.sim.config import RobotConfig, WorldOptions

__all__ = ["STAGES", "DemoConfig", "NavigateConfig", "MemoryConfig", "CloseLoopsConfig", "WorldShowConfig",
           "HomographyEvalConfig", "VprEvalConfig", "ExplorationEvalConfig", "ServoSimConfig", "BenchSimConfig",
           "BenchGeometryConfig", "BenchMemoryConfig", "ReproduceConfig", "NonRigidServoConfig",
           "EssentialServoEvalConfig", "check_world"]


def _memory_file(memory: str) -> Path:
    if not memory:
        raise InvalidInputError("no memory given (--memory DIR)")
    p = Path(memory)
    p = p / "memory.sqlite" if p.is_dir() else p
    if not p.is_file():
        raise InvalidInputError(f"no memory at {p} (no memory.sqlite there; make one with visnav explore or teach)")
    return p


# ---------------------------------------------------------------- configs defined here
@dataclass(frozen=True)
class DemoConfig:
    """The main job: explore ``layout``/``seed``, then navigate to ``goals`` stored views."""

    layout: str = "lab-cluttered"
    seed: int = 0
    goals: int = 3
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)
    explorer: ExplorerConfig = field(default_factory=ExplorerConfig)
    training_views_per_world: int = 30

    def validate(self) -> None:
        check_world(self.layout, self.seed, self.options, self.robot)
        if self.goals < 1:
            raise InvalidInputError(f"goals must be >= 1, got {self.goals}")
        self.explorer.validate()


@dataclass(frozen=True)
class NavigateConfig:
    """One mission: drive to ``goal`` (a view id or an image file) of the memory in ``memory``."""

    memory: str = ""
    goal: str = ""
    #: start pose (x m, y m, theta rad) in the world; None: the memory's first place
    start: tuple[float, float, float] | None = None
    layout: str = "lab-cluttered"
    seed: int = 0
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    #: log the mission for the Rerun viewer: a .rrd file, or "connect" to a running viewer ("" off)
    rerun: str = ""

    def validate(self) -> None:
        check_world(self.layout, self.seed, self.options, self.robot)
        _memory_file(self.memory)
        if self.rerun and self.rerun != "connect" and not self.rerun.endswith(".rrd"):
            raise InvalidInputError(f"--rerun takes a .rrd file or 'connect', got {self.rerun}")
        if not self.goal:
            raise InvalidInputError("no goal given (--goal VIEW_ID or --goal image.png)")
        if self.start is not None and not all(math.isfinite(v) for v in self.start):
            raise InvalidInputError(f"start must be three finite numbers, got {self.start}")
        self.navigation.validate()


@dataclass(frozen=True)
class MemoryConfig:
    """A command on one stored memory (``memory``: a folder or its memory.sqlite)."""

    memory: str = ""

    def validate(self) -> None:
        _memory_file(self.memory)


@dataclass(frozen=True)
class CloseLoopsConfig:
    memory: str = ""
    loop_closure: PoseGraphConfig = field(default_factory=PoseGraphConfig)

    def validate(self) -> None:
        _memory_file(self.memory)


@dataclass(frozen=True)
class WorldShowConfig:
    layout: str = "lab-cluttered"
    seed: int = 0
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)

    def validate(self) -> None:
        check_world(self.layout, self.seed, self.options, self.robot)


@dataclass(frozen=True)
class HomographyEvalConfig:
    dataset: str = ""
    detector: str = "sift"
    #: affine view synthesis (ASIFT); without it, faster, and wide baselines fail
    affine: bool = True

    def validate(self) -> None:
        if not self.dataset:
            raise InvalidInputError("no dataset given (--dataset DIR)")
        if self.detector not in ("sift", "orb", "akaze"):
            raise InvalidInputError(f"detector must be sift, orb or akaze, got {self.detector!r}")


@dataclass(frozen=True)
class VprEvalConfig:
    """One set (``ref``, ``query``, ``ground_truth``) or several set folders
    (``datasets``, each with ref/, query/ and ground_truth.csv); ``methods``
    to score (default all of :data:`visnav.experiments.eval_vpr.METHODS`)."""

    ref: str = ""
    query: str = ""
    ground_truth: str = ""
    datasets: tuple[str, ...] = ()
    methods: tuple[str, ...] = ()

    def validate(self) -> None:
        from visnav.experiments.eval_vpr import METHODS, dataset_parts  # noqa: PLC0415

        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise InvalidInputError(f"unknown vpr methods {unknown}; choose from {', '.join(METHODS)}")
        if self.datasets:
            if self.ref or self.query or self.ground_truth:
                raise InvalidInputError("give either --datasets or --ref/--query/--ground-truth, not both")
            for d in self.datasets:
                dataset_parts(d)
            return
        for name in ("ref", "query", "ground_truth"):
            if not getattr(self, name):
                raise InvalidInputError(f"no {name.replace('_', '-')} given (--{name.replace('_', '-')}, or --datasets)")


@dataclass(frozen=True)
class ExplorationEvalConfig:
    layouts: tuple[str, ...] = ("lab-cluttered", "lab-open")
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5)
    strategies: tuple[str, ...] = ("nearest",)
    floor: str = "geometric-context"

    def validate(self) -> None:
        for layout in self.layouts:
            for seed in self.seeds:
                check_world(layout, seed)
        bad = [s for s in self.strategies if s not in ("nearest", "information-gain")]
        if bad or not self.layouts or not self.seeds or not self.strategies:
            raise InvalidInputError(f"need layouts, seeds and strategies (nearest, information-gain); got {bad}")


@dataclass(frozen=True)
class ServoSimConfig:
    #: also run the differential-drive law on the MuJoCo robot (floor and wall)
    robot_runs: bool = True


@dataclass(frozen=True)
class NonRigidServoConfig:
    """The App. A runs (see :mod:`visnav.experiments.servo_nonrigid`); their
    starts and scene are fixed there, the fast camera's rate here; and the
    servo loop on rendered frames (``rendered``)."""

    track_hz: float = 100.0
    rendered: RenderedServoConfig = field(default_factory=RenderedServoConfig)

    def validate(self) -> None:
        if not 20.0 <= self.track_hz <= 1000.0:
            raise InvalidInputError(f"track_hz must be in 20-1000 Hz, got {self.track_hz}")
        self.rendered.validate()


@dataclass(frozen=True)
class EssentialServoEvalConfig:
    """The essential-matrix servo runs (see
    :mod:`visnav.experiments.servo_essential`); ``noise_px`` of the
    comparison's two runs (the third always has 0.1 px)."""

    noise_px: float = 0.0

    def validate(self) -> None:
        if not 0.0 <= self.noise_px <= 5.0:
            raise InvalidInputError(f"noise_px must be in 0-5 px, got {self.noise_px}")


@dataclass(frozen=True)
class BenchSimConfig:
    frames: int = 300

    def validate(self) -> None:
        if self.frames < 1:
            raise InvalidInputError(f"frames must be >= 1, got {self.frames}")


@dataclass(frozen=True)
class BenchGeometryConfig:
    configs: int = 1000
    #: least camera displacement |t|/d of the configurations (the result also scores the same seed with no bound)
    min_baseline: float = 0.15

    def validate(self) -> None:
        if self.configs < 1:
            raise InvalidInputError(f"configs must be >= 1, got {self.configs}")
        if not 0.0 <= self.min_baseline < 1.0:
            raise InvalidInputError(f"min_baseline must be in [0, 1), got {self.min_baseline}")


@dataclass(frozen=True)
class BenchMemoryConfig:
    sizes: tuple[int, ...] = (100, 1000, 10000)
    queries: int = 200
    #: memories written whole to time opening and planning (views; empty: none)
    store_sizes: tuple[int, ...] = (5000, 20000)
    plans: int = 50

    def validate(self) -> None:
        if not self.sizes or min(self.sizes) < 2 or max(self.sizes) > 1_000_000:
            raise InvalidInputError(f"sizes must be between 2 and 1000000 views, got {self.sizes}")
        if self.store_sizes and (min(self.store_sizes) < 4 or max(self.store_sizes) > 200_000):
            raise InvalidInputError(f"store sizes must be between 4 and 200000 views, got {self.store_sizes}")
        if self.plans < 1:
            raise InvalidInputError(f"plans must be >= 1, got {self.plans}")
        if self.queries < 1:
            raise InvalidInputError(f"queries must be >= 1, got {self.queries}")


@dataclass(frozen=True)
class ReproduceConfig:
    """``quick``: fewer runs per step (7 minutes on 2 cores here) and none
    of the steps only the full run makes; ``data``: the folder of real image
    sets (empty: :func:`visnav.experiments.reproduce.default_data_dir`);
    ``workers``: steps run at once (0: one per core); ``steps``: only these
    (empty: every registered step); ``backend`` and ``address``: where the
    steps run (:mod:`visnav.experiments.tasks`)."""

    quick: bool = False
    data: str = ""
    workers: int = 0
    steps: tuple[str, ...] = ()
    backend: str = "local"
    address: str = ""

    def validate(self) -> None:
        from visnav.experiments.reproduce import STEPS  # noqa: PLC0415
        from visnav.experiments.tasks import BACKENDS  # noqa: PLC0415

        if self.backend not in BACKENDS:
            raise InvalidInputError(f"unknown backend {self.backend!r}; choose one of {', '.join(BACKENDS)}")

        unknown = [s for s in self.steps if s not in STEPS]
        if unknown:
            raise InvalidInputError(f"unknown reproduce steps {unknown}; the steps are: {', '.join(STEPS)}")
        if self.workers < 0:
            raise InvalidInputError(f"workers must be >= 0, got {self.workers}")
        if self.data and not Path(self.data).is_dir():
            raise InvalidInputError(f"data folder {self.data} does not exist")


@dataclass(frozen=True)
class BenchLearningConfig:
    #: model sizes, in landmarks (20 per view)
    sizes: tuple[int, ...] = (500, 1000, 2000, 5000, 10000)
    n_components: int = 10
    #: view updates timed per size, and batch refits timed per size
    updates: int = 10
    refits: int = 1

    def validate(self) -> None:
        if not self.sizes or min(self.sizes) < 40 or max(self.sizes) > 50_000:
            raise InvalidInputError(f"sizes must be between 40 and 50000 landmarks, got {self.sizes}")
        if not 1 <= self.n_components <= min(self.sizes) - 1:
            raise InvalidInputError(f"n_components must be in [1, {min(self.sizes) - 1}], got {self.n_components}")
        if self.updates < 1 or self.refits < 1:
            raise InvalidInputError("updates and refits must be >= 1")


# ---------------------------------------------------------------- runs
def _demo(cfg: DemoConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.demo import run_demo  # noqa: PLC0415

    return run_demo(cfg.layout, cfg.seed, out, options=cfg.options, robot=cfg.robot, goals=cfg.goals,
                    progress=progress, explorer=cfg.explorer, training_views_per_world=cfg.training_views_per_world)


def _demo_line(s: dict) -> str:
    e = s["exploration"]
    legs = "; ".join(f"view {g['goal_view']} {g['translational_error_mm']:.0f} mm/{g['rotational_error_deg']:.1f} deg"
                     for g in s["tour"])
    return (f"demo: explored: coverage {e['coverage']:.3f}, "
            f"{e['collisions']} collisions, {e['views']} views at {e['places']} places ({e['reason']}); then "
            f"navigated to {s['reached']}/{len(s['tour'])} goal views within 100 mm and 10 deg ({legs}), "
            f"{s['collisions']} collisions")


def _teach(cfg: TeachConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.teach import run_teach  # noqa: PLC0415

    return run_teach(cfg, out, progress=progress)


def _teach_line(s: dict) -> str:
    lc = s["loop_closure"]
    closed = f", poses loop-closed by {lc['accepted']} floor edges" if lc else ""
    return f"teach: {s['views']} views stored{closed}"


def _explore(cfg: ExploreConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.explore import run_explore  # noqa: PLC0415

    return run_explore(cfg, out, progress=progress)


def _explore_line(s: dict) -> str:
    lc = s.get("loop_closure") or {}
    closed = (f"; loop closure: {lc['accepted']} floor edges, poses moved by up to {lc['max_shift_m']:.2f} m"
              if lc else "")
    return (f"explore: coverage {s['coverage']:.3f}, {s['collisions']} collisions, {s['views']} views, "
            f"{s['path_length_m']:.1f} m, {s['sim_time_s']:.0f} s simulated ({s['reason']}){closed}")


def _navigate(cfg: NavigateConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.navigate import run_navigate  # noqa: PLC0415

    return run_navigate(cfg.memory, cfg.layout, cfg.seed, cfg.goal, out, start=cfg.start, options=cfg.options,
                        robot=cfg.robot, config=cfg.navigation, progress=progress, rerun=cfg.rerun)


def _navigate_line(s: dict) -> str:
    sc = s.get("score")
    at = f", {sc['translational_error_mm']:.1f} mm and {sc['rotational_error_deg']:.2f} deg from the goal" if sc else ""
    return f"navigate: {s['result']['reason']}{at}, {s['collisions']} collisions"


def _close_loops(cfg: CloseLoopsConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.common import Progress  # noqa: PLC0415
    from visnav.memory.experience import VisualExperience  # noqa: PLC0415
    from visnav.memory.posegraph import close_loops  # noqa: PLC0415

    path = _memory_file(cfg.memory)
    with VisualExperience.open(path) as exp:
        _, rep = close_loops(exp, cfg.loop_closure, progress=Progress("close-loops", progress))
    return {**rep.to_dict(), "memory": str(path)}


def _close_loops_line(r: dict) -> str:
    return (f"memory close-loops: {r['accepted']} floor edges of {r['tried']} registrations tried ({r['gated']} "
            f"gated, {r['rejected']} rejected); stored poses moved by up to {r['max_shift_m']:.2f} m, {r['loop_edges']} "
            f"traversable loop edges added to {r['memory']}")


def _build_index(cfg: MemoryConfig, out: Path, progress: bool) -> dict:
    from visnav.memory.experience import VisualExperience  # noqa: PLC0415

    path = _memory_file(cfg.memory)
    with VisualExperience.open(path) as exp:
        return {**exp.build_index(), "memory": str(path)}


def _build_index_line(r: dict) -> str:
    return (f"memory build-index: {', '.join(r['models'])} and {r['vocabulary_words']} visual words from "
            f"{r['views']} views -> {r['memory']}")


def _check_memory(cfg: MemoryConfig, out: Path, progress: bool) -> dict:
    from visnav.memory.experience import VisualExperience  # noqa: PLC0415
    from visnav.memory.store import ImageDatabase  # noqa: PLC0415

    path = _memory_file(cfg.memory)
    with ImageDatabase.open(path, read_only=True) as db:
        counts = db.check()  # the file's integrity, and every array and image decodes
    with VisualExperience.open(path, read_only=True) as exp:  # every value is of its kind and the arrays agree
        return {**counts, **exp.stats(), "memory": str(path), "metadata": exp.db.metadata}


def _check_memory_line(r: dict) -> str:
    return (f"memory check: {r['memory']} is sound: schema {r['schema_version']}, {r['views']} views at "
            f"{r['places']} places, {r['edges']} edges, models {', '.join(r['models']) or 'none'}, poses {r['poses']}")


def _world_show(cfg: WorldShowConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.world_show import show_world  # noqa: PLC0415

    return show_world(cfg.layout, cfg.seed, out, options=cfg.options, robot=cfg.robot, progress=progress)


def _homography(cfg: HomographyEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_homography import eval_homography  # noqa: PLC0415

    return eval_homography(cfg.dataset, None, detector=cfg.detector, affine=cfg.affine, progress=progress)


def _homography_line(r: dict) -> str:
    return (f"eval homography: {sum(p['success'] for p in r['pairs'])}/{len(r['pairs'])} pairs under "
            f"{r['success_threshold_px']:.0f} px, median corner error {r['median_corner_error_px']:.2f} px")


def _vpr(cfg: VprEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_vpr import METHODS, eval_vpr, eval_vpr_sets  # noqa: PLC0415

    methods = cfg.methods or METHODS
    if cfg.datasets:
        return eval_vpr_sets(cfg.datasets, None, out, methods=methods, progress=progress)
    return eval_vpr(cfg.ref, cfg.query, cfg.ground_truth, None, methods=methods, progress=progress)


def _vpr_line(r: dict) -> str:
    sets = r.get("sets") or {"": r}
    out = []
    for name, res in sets.items():
        best = res["methods"][res["default"]]
        seq = res["methods"].get("sequence")
        out.append(f"eval vpr{' ' + name if name else ''}: default {res['default']} recall@1 {best['recall@1']:.3f}, "
                   f"recall@5 {best['recall@5']:.3f}" + (f"; sequence {seq['recall@1']:.3f}" if seq else ""))
    return "\n".join(out)


def _localization(cfg: LocalizationEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_localization import eval_localization  # noqa: PLC0415

    return eval_localization(cfg, None, out, memory_dir=cfg.memory, progress=progress)


def _localization_line(r: dict) -> str:
    from visnav.experiments.eval_localization import format_by_nearest_view  # noqa: PLC0415

    d = r["default"]
    lines = ["eval localization: " + ", ".join(f"{k} {v[d]:.3f}" for k, v in r["query_sets"].items()) + f" ({d})",
             "  by distance to the nearest view: " + format_by_nearest_view(r["by_nearest_view"])]
    within = r["retrieved_within"]
    radii = " / ".join(k.removesuffix("_m") for k in next(iter(within.values()))[d])
    lines.append(f"  retrieved view within {radii} m of the query: " + ", ".join(
        f"{k} " + " / ".join(f"{x:.2f}" for x in w[d].values()) for k, w in within.items()))
    return "\n".join(lines)


def _rooms(cfg: RoomsEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_rooms import eval_rooms  # noqa: PLC0415

    return eval_rooms(cfg, None, out, progress=progress)


def _rooms_line(r: dict) -> str:
    s, st = r["single"], r["stream"]
    line = (f"eval rooms: single frames in the twin rooms: own room {s['own_room']:.3f}, twin {s['twin_room']:.3f}, "
            f"other {s['other_room']:.3f} ({s['queries']} queries)")
    if st.get("frames_in_room"):
        line += (f"\n  walks in, {st['frames_in_room']} frames in the room: one frame own {st['single']['own_room']:.3f} "
                 f"/ twin {st['single']['twin_room']:.3f}; sequence filter own {st['sequence']['own_room']:.3f} / "
                 f"twin {st['sequence']['twin_room']:.3f}"
                 + (f"; with odometry own {st['odometry']['own_room']:.3f} / twin {st['odometry']['twin_room']:.3f}"
                    if "odometry" in st else ""))
    return line


def _navigation(cfg: NavigationEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_navigation import eval_navigation  # noqa: PLC0415

    return eval_navigation(cfg, None, out, memory_dir=cfg.memory, progress=progress)


def _navigation_line(r: dict) -> str:
    return (f"eval navigation: success {r['success_rate']:.3f}, median {r['translational_error_mm_median']:.1f} mm "
            f"and {r['rotational_error_deg_median']:.2f} deg, {r['collisions']} collisions")


def _routes(cfg, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_routes import eval_routes  # noqa: PLC0415

    return eval_routes(cfg, out, progress=progress)


def _routes_line(r: dict) -> str:
    last = r["rounds"][-1]
    first = r["rounds"][0]
    return (f"eval routes: {r['missions']} missions x {len(r['rounds'])} rounds; path ratio median "
            f"{first['path_ratio_median']:.2f} -> {last['path_ratio_median']:.2f}, max {first['path_ratio_max']:.2f} -> "
            f"{last['path_ratio_max']:.2f}; success {first['success_rate']:.2f} -> {last['success_rate']:.2f}; "
            f"{len(r['shortcuts'])} shortcut edges, {len(r.get('route_views', []))} route views; views "
            f"{r.get('views_explored', '?')} explored -> {r.get('views_last_round', '?')}")


def _faults(cfg: FaultEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_faults import eval_faults  # noqa: PLC0415

    return eval_faults(cfg, None, out, memory_dir=cfg.memory, progress=progress)


def _faults_line(r: dict) -> str:
    worst = min(r["faults"].items(), key=lambda kv: kv[1]["success_rate"])
    return (f"eval faults: {len(r['faults'])} faults x {next(iter(r['faults'].values()))['runs']} missions, "
            f"lowest success {worst[1]['success_rate']:.2f} ({worst[0]}), {r['collisions']} collisions, "
            f"{r['false_arrivals']} false arrivals, memory {'unchanged' if r['memory_unchanged'] else 'CHANGED'}")


def _learning(cfg: LearningEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_learning import eval_learning  # noqa: PLC0415

    return eval_learning(cfg, out, memory_dir=cfg.memory, progress=progress)


def _learn(cfg: LearnConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_learning import learn  # noqa: PLC0415

    return learn(cfg, out, progress=progress)


def _learn_line(r: dict) -> str:
    nav = min(p["navigation_success"] for p in r["passes"])
    return (f"learn: {len(r['passes'])} passes, navigation success >= {nav:.2f}; {r['views_start']} -> "
            f"{r['views_end']} views (budget {r['budget_views']}; {r['learnt_views']} learnt, {r['evicted_views']} "
            f"evicted); learnt memory in {r['learnt_memory']}")


def _learning_line(r: dict) -> str:
    last = r["passes"][-1]
    rates = ", ".join(f"{m} {r['day0']['off'][m]:.2f} -> {last['localization_on'][m]:.2f} on / "
                      f"{last['localization_off'][m]:.2f} off" for m in last["localization_on"])
    if "within" in r:
        w = r["within"]
        rates += f"; within {w['metres']:g} m / {w['degrees']:g} deg: " + ", ".join(
            f"{m} {r['day0']['within_off'][m]:.2f} -> {last['localization_within_on'][m]:.2f} on / "
            f"{last['localization_within_off'][m]:.2f} off" for m in last["localization_within_on"])
    nav = min(p["navigation_success"] for p in r["passes"])
    return (f"eval learning: {len(r['passes'])} passes, localization {rates}; navigation success >= {nav:.2f}; "
            f"{last['views_on']} views (budget {r['budget_views']})")


def _exploration(cfg: ExplorationEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_exploration import eval_exploration  # noqa: PLC0415

    return eval_exploration(list(cfg.layouts), list(cfg.seeds), None, out, strategies=cfg.strategies,
                            base=ExploreConfig(method=cfg.floor), progress=progress)


def _exploration_line(r: dict) -> str:
    return "eval exploration: " + "; ".join(
        f"{k}: coverage min {v['coverage_min']:.3f} median {v['coverage_median']:.3f}, {v['collisions']} collisions, "
        f"{v['stalled_runs']} stalled of {v['runs']}" for k, v in r["summary"].items())


def _servo_sim(cfg: ServoSimConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.servo_sim import eval_servo_sim  # noqa: PLC0415

    return eval_servo_sim(out, None, progress=progress, robot=cfg.robot_runs)


def _servo_sim_line(r: dict) -> str:
    ok = sum(e["converged"] for e in r["experiments"].values())
    uni = "".join(f"; unicycle robot ({p}) {v['success_rate']:.2f} within 100 mm, median "
                  f"{v['translational_error_mm_median']:.1f} mm" for p, v in (r["unicycle_robot"] or {}).items())
    return f"eval servo-sim: {ok}/{len(r['experiments'])} camera runs converged{uni}"


def _servo_nonrigid(cfg: NonRigidServoConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.servo_nonrigid import eval_servo_nonrigid  # noqa: PLC0415

    return eval_servo_nonrigid(out, progress=progress, track_hz=cfg.track_hz, rendered=cfg.rendered)


def _servo_nonrigid_line(r: dict) -> str:
    lost = [m for m, ok in r["baselines_converged"].items() if not ok]
    rs = r["rendered_servo"]
    return (f"eval servo-nonrigid: {r['converged']}/{r['runs']} space-time-curve runs converged below 1 px; "
            f"the rigid baselines that did not: {', '.join(lost) or 'none'}; rendered frames: "
            f"{rs['converged']['space-time']}/{rs['starts']} starts converged (rigid homography: "
            f"{rs['converged']['rigid']})")


def _planning(cfg, out: Path, progress: bool) -> dict:
    from visnav.experiments.eval_planning import eval_planning  # noqa: PLC0415

    return eval_planning(cfg, out, progress=progress)


def _planning_line(r: dict) -> str:
    tk = r["tracking"]
    line = (f"eval planning: without repulsion the points leave the image by {-r['without_repulsion']['min_border_px']:.0f}"
            f" px; with it they stay {r['with_repulsion']['min_border_px']:.0f} px inside; tracking error at most "
            f"{tk['max_tracking_error_px']:.1f} px, {'converged' if tk['converged'] else 'NOT converged'} at "
            f"{tk['final_error_px']:.2f} px")
    rnd = r.get("random")
    if rnd:
        t = rnd["table"].get("noisy") or next(iter(rnd["table"].values()))
        line += ("; on " + str(rnd["cases"]) + " random starts (noisy): " + ", ".join(
            f"{m} {t[m]['converged']} converged, {t[m]['left_view']} out of view" for m in t if m != "q_learning_change"))
    return line


def _servo_visibility(cfg, out: Path, progress: bool) -> dict:
    from visnav.experiments.servo_visibility import eval_servo_visibility, plot_servo_visibility  # noqa: PLC0415

    r = eval_servo_visibility(cfg, progress=progress)
    plot_servo_visibility(r, out / "servo_visibility.png")
    return r


def _servo_visibility_line(r: dict) -> str:
    parts = []
    for head in ("fast_head", "slow_head"):
        k = (r.get("kinematic") or {}).get(head)
        if k:
            t = k["table"]
            parts.append(f"kinematics ({head.replace('_', ' ')}), {k['starts']} starts: target out of view plain "
                         f"{t['plain']['left_view']}, potential field {t['potential']['left_view']} "
                         f"({t['potential']['converged']} converged)")
    for mode, v in r["summary"].items():
        parts.append(f"robot {mode}: {v['success']}/{v['runs']} within 100 mm and 10 deg, {v['left_view']} with the "
                     "target partly out of view")
    return "eval servo-visibility: " + "; ".join(parts)


def _servo_essential(cfg: EssentialServoEvalConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.servo_essential import eval_servo_essential  # noqa: PLC0415

    return eval_servo_essential(out, progress=progress, noise_px=cfg.noise_px)


def _servo_essential_line(r: dict) -> str:
    e = r["experiments"]
    return (f"eval servo-essential: essential {'converged' if e['essential']['converged'] else 'NOT converged'} "
            f"({e['essential']['final_translation_error_mm']:.1f} mm), homography pipeline "
            f"{'converged' if e['homography']['converged'] else 'NOT converged'} "
            f"({e['homography']['final_translation_error_mm']:.0f} mm) on a scene 0.4 m deep")


def _bench_sim(cfg: BenchSimConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.bench_sim import bench_sim  # noqa: PLC0415

    return bench_sim(None, frames=cfg.frames, progress=progress)


def _bench_sim_line(r: dict) -> str:
    return (f"bench sim: render {r['render_fps_320x240']:.0f} fps at 320x240, {r['render_fps_640x480']:.0f} fps at "
            f"640x480, physics {r['physics_steps_per_s']:.0f} steps/s")


def _bench_geometry(cfg: BenchGeometryConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.bench_geometry import bench_geometry  # noqa: PLC0415

    return bench_geometry(None, configs=cfg.configs, min_baseline=cfg.min_baseline, progress=progress)


def _bench_geometry_line(r: dict) -> str:
    return (f"bench geometry: decomposition correct {r['decomposition_correct_rate']:.3f}, servo iteration "
            f"{r['servo_iteration_ms_median']:.2f} ms vs OpenCV {r['opencv_pipeline_ms_median']:.2f} ms")


def _bench_memory(cfg: BenchMemoryConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.bench_memory import bench_memory  # noqa: PLC0415

    return bench_memory(None, sizes=cfg.sizes, queries=cfg.queries, store_sizes=cfg.store_sizes, plans=cfg.plans,
                        progress=progress)


def _bench_memory_line(r: dict) -> str:
    big_n = max(int(k) for k in r["sizes"])
    big = r["sizes"][str(big_n)]
    stores = "".join(f"; a store of {n} views opens in {st['open_s']:.2f} s, plans in {st['planning_ms_median']:.1f} ms"
                     for n, st in (r.get("stores") or {}).items())
    return (f"bench memory: {big_n} views, hnsw {big['hnsw']['ms_per_query_median']:.2f} ms "
            f"(exact {big['exact']['ms_per_query_median']:.2f} ms), recall difference "
            f"{big['recall_difference']:+.3f}{stores}")


def _bench_learning(cfg: BenchLearningConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.bench_learning import bench_learning  # noqa: PLC0415

    return bench_learning(None, out, sizes=cfg.sizes, n_components=cfg.n_components, updates=cfg.updates,
                          refits=cfg.refits, progress=progress)


def _bench_learning_line(r: dict) -> str:
    at = f", {r['ratio_at_2000']:.4f} x the refit at 2000" if r["ratio_at_2000"] is not None else ""
    growth = f", cost growing as N^{r['growth_exponent']:.2f}" if r["growth_exponent"] is not None else ""
    big = r["sizes"][-1]
    return (f"bench learning: one view's update {big['update_ms_median']:.1f} ms at {big['landmarks']} landmarks"
            f"{at}{growth}")


def _reproduce(cfg: ReproduceConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.reproduce import reproduce  # noqa: PLC0415

    return reproduce(cfg, out, progress)


def _reproduce_line(r: dict) -> str:
    counts = ", ".join(f"{n} {k}" for k, n in sorted(r["counts"].items()))
    return (f"reproduce{' --quick' if r['quick'] else ''}: {counts} in {r['wall_time_s'] / 60:.1f} min "
            f"(visnav report DIR renders them)")


def _sweep(cfg: SweepConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.sweep import sweep  # noqa: PLC0415

    return sweep(cfg, out, progress)


def _sweep_line(r: dict) -> str:
    counts: dict[str, int] = {}
    for t in r["tasks"].values():
        counts[t["status"]] = counts.get(t["status"], 0) + 1
    return (f"sweep {r['stage']} on {r['backend']}: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))
            + f" in {r['wall_time_s'] / 60:.1f} min")


def _bench_sweep(cfg: BenchSweepConfig, out: Path, progress: bool) -> dict:
    from visnav.experiments.sweep import bench_sweep  # noqa: PLC0415

    return bench_sweep(cfg, out, progress)


def _bench_sweep_line(r: dict) -> str:
    same = "the same tables" if r["tables_identical"] else f"tables that differ ({', '.join(r['tasks_that_differ'])})"
    return (f"bench sweep: {len(r['tasks'])} tasks of {r['stage']}, one at a time {r['one_at_a_time_s'] / 60:.1f} min, "
            f"on {r['workers']} workers {r['parallel_s'] / 60:.1f} min (ratio {r['ratio']:.2f}), {same}")


def _check_teach(cfg: TeachConfig) -> None:
    check_world(cfg.layout, cfg.seed, cfg.options, cfg.robot)


def _check_explore(cfg: ExploreConfig) -> None:
    check_world(cfg.layout, cfg.seed, cfg.options, cfg.robot)
    if cfg.method not in ("geometric-context", "template"):
        raise InvalidInputError(f"floor method must be geometric-context or template, got {cfg.method!r}")
    cfg.explorer.validate()


for _stage in (
    Stage("demo", DemoConfig, _demo, _demo_line, "explore the default world, then navigate to goal views"),
    Stage("teach", TeachConfig, _teach, _teach_line, "a scripted teach route and its memory", check=_check_teach),
    Stage("explore", ExploreConfig, _explore, _explore_line, "explore a world from images and build its memory",
          check=_check_explore),
    Stage("navigate", NavigateConfig, _navigate, _navigate_line, "drive to a goal view of a memory"),
    Stage("memory close-loops", CloseLoopsConfig, _close_loops, _close_loops_line, "correct a memory's poses",
          writes_memory=True),
    Stage("memory build-index", MemoryConfig, _build_index, _build_index_line,
          "store a memory's appearance models and visual words", writes_memory=True),
    Stage("memory check", MemoryConfig, _check_memory, _check_memory_line,
          "verify a memory: file integrity, schema, every value and array readable"),
    Stage("world show", WorldShowConfig, _world_show, lambda r: "world: pictures written", "pictures of one world"),
    Stage("eval homography", HomographyEvalConfig, _homography, _homography_line, "homography corner error"),
    Stage("eval vpr", VprEvalConfig, _vpr, _vpr_line, "place recognition on a real image set"),
    Stage("eval localization", LocalizationEvalConfig, _localization, _localization_line, "localization in a world"),
    Stage("eval rooms", RoomsEvalConfig, _rooms, _rooms_line,
          "localization in the rooms furnished alike: one frame, and a stream on the way in"),
    Stage("eval navigation", NavigationEvalConfig, _navigation, _navigation_line, "Table 4.1 and long missions"),
    Stage("eval faults", FaultEvalConfig, _faults, _faults_line, "navigation with sensors failing on the way"),
    Stage("eval routes", RouteEvalConfig, _routes, _routes_line,
          "the same long missions round after round, the memory learning shortcuts between them"),
    Stage("learn", LearnConfig, _learn, _learn_line, "passes of missions with learning on; writes the learnt memory"),
    Stage("eval learning", LearningEvalConfig, _learning, _learning_line,
          "passes through a changing world, learning on and off"),
    Stage("eval exploration", ExplorationEvalConfig, _exploration, _exploration_line, "exploration over worlds"),
    Stage("eval servo-sim", ServoSimConfig, _servo_sim, _servo_sim_line, "the thesis's servo figures"),
    Stage("eval planning", PlanningEvalConfig, _planning, _planning_line,
          "the thesis's path-planning case: a potential field that keeps the target in view (Sect. 5.4.2)"),
    Stage("eval servo-visibility", VisibilityServoConfig, _servo_visibility, _servo_visibility_line,
          "the robot's potential field keeping the goal view's features in view, against the plain servo"),
    Stage("eval servo-essential", EssentialServoEvalConfig, _servo_essential, _servo_essential_line,
          "servoing on a scene that is not planar with the essential matrix (Sect. 4.4)"),
    Stage("eval servo-nonrigid", NonRigidServoConfig, _servo_nonrigid, _servo_nonrigid_line,
          "servoing on a non-rigid target with space-time curves (App. A)"),
    Stage("bench sim", BenchSimConfig, _bench_sim, _bench_sim_line, "rendering and physics speed"),
    Stage("bench geometry", BenchGeometryConfig, _bench_geometry, _bench_geometry_line, "decomposition, servo time"),
    Stage("bench learning", BenchLearningConfig, _bench_learning, _bench_learning_line,
          "incremental KPCA update against a refit"),
    Stage("bench memory", BenchMemoryConfig, _bench_memory, _bench_memory_line, "retrieval latency and size"),
    Stage("reproduce", ReproduceConfig, _reproduce, _reproduce_line, "every stage that stands for a thesis result"),
    Stage("sweep", SweepConfig, _sweep, _sweep_line, "one stage over many worlds"),
    Stage("bench sweep", BenchSweepConfig, _bench_sweep, _bench_sweep_line,
          "one sweep one task at a time and on several workers: time and agreement"),
):
    register(_stage)
