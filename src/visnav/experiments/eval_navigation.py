"""``visnav eval navigation``: the thesis's Table 4.1 protocol, and long missions.

Protocol
--------
1. Memory: a folder with ``memory.sqlite`` and ``truth.json`` from
   ``visnav explore`` (``memory_dir``), or a fresh exploration of the world
   into ``<out>/memory``.
2. Destinations (Table 4.1: 8): stored views with enough floor texture to
   servo on (at least ``min_floor_features`` top-view features,
   :mod:`visnav.vision.birdseye`), spread over the memory's places.
3. Starts (Table 4.1: 10 per destination, 80-100 cm away): the base is put
   ``start_distance_m`` from the destination's base position, behind its
   camera within +-60 degrees of the camera's axis, heading along that axis
   within +-30 degrees, on floor with 0.35 m clearance and a free straight
   line to the destination. Nothing else is given to the robot: it
   localizes from its images (:mod:`visnav.navigation`).
4. Scoring (oracle): the translational error of the base position and the
   rotational error of its heading against the pose where the destination
   view was taken; success = within 100 mm and 10 degrees, with no
   bumper contact.
5. Long missions: ``missions`` goals at other places, each from a start at
   a random stored place, scored the same way; ``path_ratio`` is the driven
   length over the length of the shortest collision-free path on the
   oracle's occupancy grid (0.35 m clearance). With ``mission_min_doors``
   the start and goal are drawn so that the route between them crosses at
   least that many doorways (the world's own geometry,
   :func:`visnav.sim.layouts.doors_between`), each mission's count recorded.

On a floor of many rooms (the ``office``), ``destinations_per_room`` puts
one destination in every room and corridor that has a candidate view, in
place of ``destinations`` spread over the places.

The world under test can differ from the explored one by
``WorldOptions.scene_change`` (moved furniture) and ``moving_obstacle`` (a
walking person): the faults of the issue's robustness test.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from visnav.errors import DegenerateGeometryError, InvalidInputError
from visnav.experiments.common import Progress, TruthRecorder, check_world, prepare_out_dir, versions, write_json
from visnav.geometry.epipolar import choose_model
from visnav.geometry.pose import relative
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.navigation import NavigationConfig, Navigator
from visnav.planning.grid import shortest_free_path_m
from visnav.sim.config import RobotConfig, WorldOptions, config_to_dict
from visnav.sim.layouts import GRID_RESOLUTION, doors_between, room_cells
from visnav.sim.oracle import Oracle
from visnav.sim.robot import SimRobot
from visnav.sim.world import PERSON_RADIUS, SimWorld

__all__ = ["NavigationEvalConfig", "eval_navigation", "open_eval_memory", "goal_reachability", "goal_scene_model",
           "first_view_per_place", "pick_destinations", "pick_starts", "scene_comparison", "score_run"]

SUCCESS_MM, SUCCESS_DEG = 100.0, 10.0


@dataclass(frozen=True)
class NavigationEvalConfig:
    layout: str = "lab-cluttered"
    seed: int = 3
    destinations: int = 8
    starts_per_destination: int = 10
    start_distance_m: tuple[float, float] = (0.8, 1.0)
    missions: int = 4
    #: long missions only between places whose route crosses at least this many doorways (0: any two places)
    mission_min_doors: int = 0
    #: one destination in every room (and corridor) of the world in place of ``destinations`` spread over the places
    destinations_per_room: bool = False
    min_floor_features: int = 250
    min_floor_fraction: float = 0.35
    clearance_m: float = 0.35
    options: WorldOptions = field(default_factory=WorldOptions)
    robot: RobotConfig = field(default_factory=RobotConfig)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    #: a memory folder (memory.sqlite + truth.json) to navigate; None: the world is explored first
    memory: str | None = None
    #: another eval navigation result (its folder or result.json) on the same world, destinations and starts, for
    #: example with the other ``navigation.servo``: drawn beside this run in table_4_1.png
    compare: str | None = None

    def validate(self) -> None:
        check_world(self.layout, self.seed, self.options, self.robot)
        if min(self.destinations, self.starts_per_destination) < 1 or self.missions < 0 or self.mission_min_doors < 0:
            raise InvalidInputError("destinations and starts must be >= 1, missions and mission_min_doors >= 0")
        self.navigation.validate()
        if self.compare is not None:
            load_comparison(self)


def load_comparison(cfg: NavigationEvalConfig) -> dict:
    """The metrics of the result ``cfg.compare`` names (a folder with
    result.json, or the file), refused unless it is an eval navigation run on
    the same world with the same numbers of destinations and starts."""
    path = Path(cfg.compare)
    path = path / "result.json" if path.is_dir() else path
    try:
        env = json.loads(path.read_text())
        m, c = env["metrics"], env["config"]
        same = (env["stage"] == "eval navigation" and c["layout"] == cfg.layout and c["seed"] == cfg.seed
                and c["destinations"] == cfg.destinations and c["starts_per_destination"] == cfg.starts_per_destination)
        servo = c["navigation"].get("servo", "visnav")
        m["cases"], m["success_rate"]  # noqa: B018 (the fields the figure needs)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise InvalidInputError(f"--compare {cfg.compare}: not an eval navigation result.json ({exc})") from None
    if not same:
        raise InvalidInputError(f"--compare {cfg.compare}: another world or protocol (it ran {c.get('layout')} seed "
                                f"{c.get('seed')}, {c.get('destinations')} x {c.get('starts_per_destination')} runs)")
    return {"label": servo, "source": str(path), "cases": m["cases"], "success_rate": m["success_rate"],
            "translational_error_mm_median": m["translational_error_mm_median"],
            "rotational_error_deg_median": m["rotational_error_deg_median"], "collisions": m["collisions"]}


def score_run(goal_true: np.ndarray, final_true: np.ndarray) -> dict:
    """Errors of the final base pose against the goal's (both (3,) world frame)."""
    err = relative(goal_true, final_true)
    t_mm = float(np.hypot(err[0], err[1]) * 1000)
    r_deg = float(abs(math.degrees(err[2])))
    return {"translational_error_mm": t_mm, "rotational_error_deg": r_deg}


def first_view_per_place(exp: VisualExperience, view_ids=None) -> dict[int, int]:
    """Each place's first stored view (of ``view_ids``, default all), by place number."""
    places: dict[int, int] = {}
    for vid in exp.view_ids if view_ids is None else view_ids:
        places.setdefault(exp.info(vid)["place"], vid)
    return places


def goal_reachability(oracle: Oracle, goal_base: np.ndarray, need_m: float) -> dict:
    """Whether the robot can stand at a goal in the world as it is now
    (oracle; furniture may have moved onto it): ``goal_clearance_m``, the
    distance from the goal's base position to the nearest obstacle, and
    ``goal_reachable``, that clearance above ``need_m`` (the body's radius
    and the navigator's safety margin) on floor joined to the rest."""
    clear = oracle.clearance_at(goal_base[0], goal_base[1])
    r, c = oracle.spec.world_to_cell(goal_base[0], goal_base[1])
    joined = bool(oracle.accessible_grid(need_m)[r, c])
    return {"goal_clearance_m": clear, "goal_reachable": bool(clear > need_m and joined)}


def pick_destinations(exp: VisualExperience, world: SimWorld, oracle: Oracle, base_truth: dict, min_features: int,
                      min_floor_fraction: float, birdseye=None, localizer: Localizer | None = None) -> list[int]:
    """Views taken at the memory's camera tilt that show floor (at least
    ``min_floor_fraction`` of the image by the oracle's labels, and
    ``min_features`` top-view features with the ``birdseye`` settings), in
    farthest-point order of their stored positions (the first few are
    spread over the places). ``localizer``: the one the missions will use,
    so that the views' top views are computed once."""
    matcher = (localizer or Localizer(exp)).floor_matcher(birdseye)
    ok = []
    for vid in exp.view_ids:
        if abs(exp.info(vid)["tilt_rad"] - exp.camera_tilt_rad) >= 1e-3:
            continue
        world.place_robot(base_truth[vid], exp.info(vid)["pan_rad"])
        if (oracle.pixel_labels() == 0).mean() < min_floor_fraction:
            continue
        f = matcher.reference(vid, lambda v=vid: exp.view(v).image)
        if len(f) >= min_features:
            ok.append(vid)
    if not ok:
        raise InvalidInputError("no stored view shows enough floor texture to servo on")
    P = np.array([exp.info(v)["odom_pose"][:2] for v in ok])
    chosen = [0]
    d = np.linalg.norm(P - P[0], axis=1)
    while len(chosen) < len(ok):
        d[chosen] = -1.0
        k = int(np.argmax(d))  # the view farthest from those chosen (views of one place tie: the first)
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(P - P[k], axis=1))
    return [ok[k] for k in chosen]


def goal_scene_model(exp: VisualExperience, localizer: Localizer, vid: int, radius_m=(0.3, 1.2),
                     heading_deg: float = 30.0) -> dict:
    """Whether view ``vid`` shows one plane or a scene in depth, as Torr's
    GRIC judges it (:func:`visnav.geometry.epipolar.choose_model`) on the
    stored matches between the view and each stored view taken at the same
    tilt ``radius_m`` (m) from it and looking within ``heading_deg`` of its
    direction (odometry poses and head angles; no ground truth). ``{"pairs":
    views compared, "essential": pairs GRIC gave the essential matrix,
    "homography": pairs it gave the homography, "model": "essential" when
    at least half of the decided pairs chose it, "homography" otherwise,
    None with no decided pair}``."""
    i = exp.info(vid)
    p, h = np.asarray(i["odom_pose"], float), float(i["odom_pose"][2] + i["pan_rad"])
    counts = {"pairs": 0, "essential": 0, "homography": 0}
    for o in exp.view_ids:
        j = exp.info(o)
        if o == vid or abs(j["tilt_rad"] - i["tilt_rad"]) > 1e-3:
            continue
        q = np.asarray(j["odom_pose"], float)
        d = float(np.hypot(*(q[:2] - p[:2])))
        if not (radius_m[0] <= d <= radius_m[1]) or abs(math.remainder(q[2] + j["pan_rad"] - h, 2 * math.pi)) > math.radians(heading_deg):
            continue
        counts["pairs"] += 1
        a, b = localizer.matched_pixels(vid, exp.view(o).image)
        if len(a) < 8:
            continue
        try:
            counts[choose_model(a, b, exp.intrinsics.K).model] += 1
        except DegenerateGeometryError:
            continue
    decided = counts["essential"] + counts["homography"]
    counts["model"] = None if decided == 0 else ("essential" if 2 * counts["essential"] >= decided else "homography")
    return counts


def scene_comparison(cases: list[dict], compared: dict | None) -> dict | None:
    """This run against ``compared`` (:func:`load_comparison`) on the
    destinations whose ``scene`` GRIC called non-planar and on the others:
    runs, successes and the mean of the destinations' mean errors of each."""
    if compared is None:
        return None
    other = {c["destination"]: c for c in compared["cases"]}
    out = {}
    for model in ("essential", "homography", None):
        mine = [c for c in cases if (c.get("scene") or {}).get("model") == model]
        if not mine:
            continue
        theirs = [other[c["destination"]] for c in mine]

        def row(cs):
            return {"destinations": [c["destination"] for c in cs], "runs": int(sum(c["runs"] for c in cs)),
                    "successes": int(sum(c["successes"] for c in cs)),
                    "translational_error_mm_mean": float(np.mean([c["translational_error_mm_mean"] for c in cs]))}
        out[model or "undecided"] = {"this": row(mine), "compared": row(theirs)}
    return out


def pick_starts(world: SimWorld, oracle: Oracle, goal_base: np.ndarray, goal_cam_heading: float, n: int,
                rng: np.random.Generator, distance_m=(0.8, 1.0), clearance_m: float = 0.35) -> list[tuple]:
    """Start base poses for one destination (the protocol's item 3). With a
    walking person, a start is also ``clearance_m`` clear of where the
    person stands when a run begins (the start of its walk)."""
    acc = oracle.accessible_grid(clearance_m)
    spec = world.spec
    person = spec.person_path[0] if spec.person_path is not None else None
    starts = []
    for _ in range(2000):
        r, beta, delta = rng.uniform(*distance_m), rng.uniform(-1.05, 1.05), rng.uniform(-0.52, 0.52)
        a = goal_cam_heading + math.pi + beta
        sx, sy = goal_base[0] + r * math.cos(a), goal_base[1] + r * math.sin(a)
        if person is not None and math.hypot(sx - person[0], sy - person[1]) < PERSON_RADIUS + clearance_m:
            continue
        rr, cc = spec.world_to_cell(np.linspace(sx, goal_base[0], 25), np.linspace(sy, goal_base[1], 25))
        inside = (rr >= 0) & (rr < acc.shape[0]) & (cc >= 0) & (cc < acc.shape[1])
        if inside.all() and acc[rr, cc].all():
            starts.append((float(sx), float(sy), float(goal_cam_heading + delta)))
            if len(starts) == n:
                break
    return starts


def _destinations(world: SimWorld, oracle: Oracle, localizer: Localizer, cfg: NavigationEvalConfig, base_truth: dict,
                  cam_truth: dict, rng: np.random.Generator) -> tuple[list[int], list[int], list[list]]:
    """The candidate views (:func:`pick_destinations`), then the first
    ``cfg.destinations`` of them with room for all their starts behind them,
    and those starts."""
    candidates = pick_destinations(localizer.memory, world, oracle, base_truth, cfg.min_floor_features,
                                   cfg.min_floor_fraction, cfg.navigation.birdseye, localizer=localizer)
    dests, dest_starts, rooms_done = [], [], set()
    room_of = room_cells(world.spec) if cfg.destinations_per_room else None
    for vid in candidates:  # the first that have room for the starts behind them (one a room, if asked)
        room = None
        if room_of is not None:
            room = int(room_of[world.spec.world_to_cell(*base_truth[vid][:2])])
            if room < 0 or room in rooms_done:
                continue
        starts = pick_starts(world, oracle, base_truth[vid], float(cam_truth[vid][2]), cfg.starts_per_destination, rng,
                             cfg.start_distance_m, cfg.clearance_m)
        if len(starts) == cfg.starts_per_destination:
            dests.append(vid)
            dest_starts.append(starts)
            rooms_done.add(room)
        if room_of is None and len(dests) == cfg.destinations:
            break
    return candidates, dests, dest_starts


def _run_mission(world: SimWorld, oracle: Oracle, localizer: Localizer, cfg: NavigationEvalConfig, base_truth: dict,
                 start, goal_vid: int, label: str, rng: np.random.Generator, say, *, keep_trace: bool = False,
                 on_frame=None) -> dict:
    """One mission from the true pose ``start`` to view ``goal_vid``, scored
    by the oracle (the navigator sees only the robot and the memory). The
    missions share ``localizer``, whose index and top views are built once.
    ``keep_trace``: also return the navigator's trace of its estimated poses.
    ``on_frame(frame, pose_M, true_pose)``: the navigator's ``on_frame`` hook,
    with the base's true pose (3,) at the frame (for the experiment's books)."""
    world.reset(start)
    sim_robot = SimRobot(world, int(rng.integers(1 << 30)))
    robot = TruthRecorder(sim_robot, oracle)
    hook = None if on_frame is None else (lambda frame, pose: on_frame(frame, pose, oracle.robot_pose()))
    nav = Navigator(robot, localizer.memory, cfg.navigation, localizer=localizer, on_frame=hook)
    res = nav.navigate(goal_vid)
    sc = score_run(base_truth[goal_vid], oracle.robot_pose())
    bumps = len(robot.bumps)
    reach = goal_reachability(oracle, base_truth[goal_vid], cfg.robot.base_radius_m + cfg.navigation.corridor_margin_m)
    ok = sc["translational_error_mm"] <= SUCCESS_MM and sc["rotational_error_deg"] <= SUCCESS_DEG and bumps == 0
    rec = {"label": label, "goal_view": goal_vid, "start_pose": list(start), **sc, "success": bool(ok),
           "collisions": bumps, "reason": res.reason, "believed_reached": res.reached, **reach,
           "relocalizations": res.relocalizations,
           "belief_registrations": res.belief_registrations, "belief_fixes": res.belief_fixes,
           "blocked_edges": res.blocked_edges, "corrections": res.corrections,
           "rejected_corrections": res.rejected_corrections, "avoidances": res.avoidances,
           "feedback_iterations": res.feedback_iterations, "goal_measurements": res.goal_measurements,
           "plan": res.plan, "checkpoints": res.checkpoints,
           "path_length_m": res.path_length_m, "sim_time_s": res.time_s, "wall_time_s": res.wall_time_s,
           "true_path": robot.path}
    if keep_trace:  # the navigator's own estimate of its path (frame M), for learning
        rec["trace"] = res.trace
    say(f"{label}: {sc['translational_error_mm']:.1f} mm, {sc['rotational_error_deg']:.2f} deg, "
        f"{bumps} bumps ({res.reason}; {res.time_s:.0f} s sim, {res.wall_time_s:.0f} s wall)")
    return rec


def _long_missions(world: SimWorld, oracle: Oracle, exp: VisualExperience, cfg: NavigationEvalConfig, base_truth: dict,
                   dests: list[int], rng: np.random.Generator, run) -> list[dict]:
    """``cfg.missions`` missions from a random stored place to a destination
    (or another place), each with its path against the shortest free path.
    A start is a stored place with room for the body in the world as it is
    now, away from where the walking person begins."""
    missions = []
    places = first_view_per_place(exp)
    place_ids = sorted(places)
    person = world.spec.person_path[0] if world.spec.person_path is not None else None
    body = cfg.robot.base_radius_m + cfg.navigation.corridor_margin_m
    # a start on free floor of the world as it is now (moved furniture may stand on a stored place)...
    free = [p for p in place_ids if oracle.clearance_at(*base_truth[places[p]][:2]) >= body]
    clear = [p for p in free if person is None or math.hypot(base_truth[places[p]][0] - person[0],
                                                             base_truth[places[p]][1] - person[1])
             >= PERSON_RADIUS + cfg.clearance_m]  # ...and not where the walking person stands at first
    for m in range(cfg.missions if len(free) > 1 and clear else 0):
        for _ in range(200 if cfg.mission_min_doors else 1):  # a pair whose route crosses enough doors
            if person is None:
                a, b = rng.choice(free, 2, replace=False)
            else:
                a = rng.choice(clear)
                b = rng.choice([p for p in place_ids if p != a])
            goal_vid = dests[m % len(dests)] if exp.info(dests[m % len(dests)])["place"] != a else places[b]
            if not cfg.mission_min_doors:
                doors = None
                break
            goal_vid = places[b]
            doors = doors_between(world.spec, base_truth[places[a]][:2], base_truth[goal_vid][:2])
            if doors is not None and doors >= cfg.mission_min_doors:
                break
        else:
            raise InvalidInputError(f"no two stored places of this memory are {cfg.mission_min_doors} doors apart")
        start = base_truth[places[a]]
        rec = run(tuple(start), goal_vid, f"mission {m}: place {a} -> view {goal_vid}")
        shortest = shortest_free_path_m(oracle.accessible_grid(cfg.clearance_m), world.spec.world_to_cell(*start[:2]),
                                        world.spec.world_to_cell(*base_truth[goal_vid][:2]), GRID_RESOLUTION)
        rec["shortest_path_m"] = shortest
        rec["doors"] = doors
        rec["true_path_length_m"] = float(np.sum(np.linalg.norm(np.diff(np.array(rec["true_path"]), axis=0), axis=1)))
        rec["path_ratio"] = rec["true_path_length_m"] / shortest if shortest else None
        missions.append(rec)
    return missions


def open_eval_memory(layout: str, seed: int, robot: RobotConfig, memory_dir, work_dir: Path, say, progress: bool,
                     figures: bool = False) -> tuple[Path, VisualExperience, dict, dict]:
    """The memory an evaluation navigates, opened read-only: ``memory_dir``
    (memory.sqlite + truth.json from ``visnav explore``) or, when None, a
    fresh exploration of the world into ``work_dir/memory``. Refuses a memory
    of another world. Returns the folder, the memory and the true base and
    camera poses of its views (world frame, (3,) each, keyed by view id)."""
    if memory_dir is None:
        from visnav.experiments.explore import ExploreConfig, run_explore  # noqa: PLC0415

        memory_dir = Path(work_dir) / "memory"
        say(f"no memory given: exploring {layout} seed {seed} first")
        run_explore(ExploreConfig(layout=layout, seed=seed, robot=robot), memory_dir, progress=progress, figures=figures)
    memory_dir = Path(memory_dir)
    if not (memory_dir / "memory.sqlite").is_file() or not (memory_dir / "truth.json").is_file():
        raise InvalidInputError(f"{memory_dir} needs memory.sqlite and truth.json (from visnav explore)")
    try:
        truth = json.loads((memory_dir / "truth.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"{memory_dir / 'truth.json'} is not readable JSON ({exc})") from None
    exp = VisualExperience.open(memory_dir / "memory.sqlite", read_only=True)  # scoring never changes the memory
    meta = exp.db.metadata
    if meta.get("layout") not in (None, layout) or meta.get("seed") not in (None, seed):
        exp.close()
        raise InvalidInputError(f"the memory in {memory_dir} was built in {meta.get('layout')} seed {meta.get('seed')}, "
                                f"not {layout} seed {seed}")
    try:
        base_truth = {vid: np.asarray(p, float) for vid, p in zip(exp.view_ids, truth["view_base_pose"], strict=True)}
        cam_truth = {vid: np.asarray(p, float) for vid, p in zip(exp.view_ids, truth["view_camera_pose"], strict=True)}
    except (KeyError, TypeError, ValueError) as exc:
        exp.close()
        raise InvalidInputError(f"{memory_dir / 'truth.json'} does not give a true pose for each of the memory's "
                                f"{len(exp)} views ({exc})") from None
    return memory_dir, exp, base_truth, cam_truth


def eval_navigation(cfg: NavigationEvalConfig, json_path, out_dir=None, memory_dir=None, progress: bool = True) -> dict:
    """Run the protocol; writes the JSON (and figures into ``out_dir``)."""
    t_wall = time.perf_counter()
    say = Progress("eval navigation", progress)
    out = prepare_out_dir(out_dir) if out_dir is not None else None
    if memory_dir is None and out is None and json_path is None:
        raise InvalidInputError("eval navigation needs an output folder or a JSON path for the memory it explores")
    memory_dir, exp, base_truth, cam_truth = open_eval_memory(cfg.layout, cfg.seed, cfg.robot, memory_dir,
                                                              out or Path(json_path or ".").parent, say, progress,
                                                              figures=out is not None)

    world = SimWorld(cfg.layout, cfg.seed, cfg.options, robot_config=cfg.robot)
    oracle = Oracle(world)
    rng = np.random.default_rng([cfg.seed, 41])
    localizer = Localizer(exp)  # one for the destinations and every mission: its index and top views are built once
    candidates, dests, dest_starts = _destinations(world, oracle, localizer, cfg, base_truth, cam_truth, rng)
    say(f"{len(dests)} destinations among {len(exp)} views ({len(candidates)} with floor texture): {dests}")
    compared = load_comparison(cfg) if cfg.compare is not None else None
    if compared is not None and [c["destination"] for c in compared["cases"]] != dests:
        exp.close()
        world.close()
        raise InvalidInputError(f"--compare {cfg.compare}: its destinations {[c['destination'] for c in compared['cases']]} "
                                f"are not this run's {dests} (another memory?)")

    bar = say.bar(sum(len(st) for st in dest_starts) + (cfg.missions if len(exp) > 1 else 0), "runs")

    def run(start, goal_vid, label):
        return _run_mission(world, oracle, localizer, cfg, base_truth, start, goal_vid, label, rng, bar.step)

    cases, runs = [], []
    for i, (vid, starts) in enumerate(zip(dests, dest_starts)):
        rs = [run(s, vid, f"destination {i} (view {vid}) start {k}") for k, s in enumerate(starts)]
        runs += rs
        cases.append({"destination": vid, "runs": len(rs), "successes": int(sum(r["success"] for r in rs)),
                      "translational_error_mm_mean": float(np.mean([r["translational_error_mm"] for r in rs])) if rs else None,
                      "rotational_error_deg_mean": float(np.mean([r["rotational_error_deg"] for r in rs])) if rs else None,
                      "goal_pose": base_truth[vid].tolist(), "scene": goal_scene_model(exp, localizer, vid)})

    missions = _long_missions(world, oracle, exp, cfg, base_truth, dests, rng, run)  # place to far place
    bar.close()

    t_err = [r["translational_error_mm"] for r in runs]
    r_err = [r["rotational_error_deg"] for r in runs]
    result = {
        "cases": cases,
        "success_rate": float(np.mean([r["success"] for r in runs])) if runs else 0.0,
        #: every run that missed, with whether its goal could be reached at all (oracle) and what the robot said
        "misses": [{k: r[k] for k in ("label", "goal_view", "reason", "goal_reachable", "goal_clearance_m",
                                      "translational_error_mm", "collisions")} for r in runs if not r["success"]],
        "success_rate_reachable_goals": float(np.mean([r["success"] for r in runs if r["goal_reachable"]]))
        if any(r["goal_reachable"] for r in runs) else None,
        "translational_error_mm_median": float(np.median(t_err)) if runs else None,
        "rotational_error_deg_median": float(np.median(r_err)) if runs else None,
        "collisions": int(sum(r["collisions"] for r in runs + missions)),
        "missions": {"runs": missions,
                     "success_rate": float(np.mean([r["success"] for r in missions])) if missions else None,
                     "path_ratio_median": float(np.median([r["path_ratio"] for r in missions if r["path_ratio"]]))
                     if any(r["path_ratio"] for r in missions) else None},
        "success_rule": f"within {SUCCESS_MM:.0f} mm and {SUCCESS_DEG:.0f} degrees of the goal pose, no collision",
        "protocol": "Table 4.1: destinations x starts 80-100 cm away (see visnav.experiments.eval_navigation)",
        "thesis": {"translational_error_mm": [74, 102], "rotational_error_deg": [4, 7]},
        "memory": str(memory_dir), "memory_stats": exp.stats(),
        "world": {"layout": cfg.layout, "seed": cfg.seed, "options": config_to_dict(cfg.options)},
        "config": config_to_dict(cfg.navigation),
        "destinations_per_room": cfg.destinations_per_room,
        "servo": cfg.navigation.servo,
        #: the run given by ``compare`` (same world, destinations and starts), as drawn in table_4_1.png
        "compared": compared,
        #: this run and the compared one on the destinations GRIC calls non-planar ("essential") and planar
        "by_scene": scene_comparison(cases, compared),
        "runs": runs,
        "wall_time_s": time.perf_counter() - t_wall,
        "versions": versions(),
    }
    if json_path is not None:
        write_json(json_path, result)
    if out is not None:
        from visnav.experiments.figures_navigation import plot_navigation  # noqa: PLC0415

        plot_navigation(world, exp, result, base_truth, out)
    exp.close()
    world.close()
    say(f"success {result['success_rate']:.3f}, median {result['translational_error_mm_median']:.1f} mm / "
        f"{result['rotational_error_deg_median']:.2f} deg -> {json_path}")
    return result
