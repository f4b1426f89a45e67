"""``visnav eval localization``: qualitative localization in the sim (Sect. 4.5).

Protocol
--------
1. Memory: the teach route of :mod:`visnav.experiments.teach`, its poses
   loop-closed (or a memory folder given with ``memory_dir``, e.g. one built
   by exploration, with its ``truth.json``) becomes a
   :class:`~visnav.memory.experience.VisualExperience`;
   consecutive places are joined by edges, and the appearance models are fitted.
2. Query sets, rendered by putting the robot at poses it never stored:

   * ``route``: on the driven trajectory between stored places (random
     fraction 0.25-0.75 of the way), front and rear camera;
   * ``offset``: the same poses moved 0.5 m sideways (left or right, where the
     floor is free with 0.25 m clearance; poses with neither are dropped);
   * ``viewpoint``: route positions with the heading turned by +-30 deg;
   * ``lighting``: the route poses under the other lighting presets.

3. The correctness rule. With a view's and a query's true planar camera
   pose (optical centre on the floor, heading of the optical axis), the
   distance is ``d = ||p_q - p_v|| + 0.5 m/rad * |wrap(psi_q - psi_v)|``.
   A query is localized correctly when the retrieved view is the view of
   smallest ``d``, or within ``TIE_M`` = 5 cm of that smallest ``d`` (two
   views equally near). Beside the rate, ``regret`` reports how much
   farther (in ``d``) the retrieved view is than the nearest: its median
   and the share within 0.25 m, which tells a near miss among densely
   stored views from a wrong place.

The query poses come from the memory's own trajectory, or, with
``queries_on="teach"``, from the teach route of the same world (placed
between the teach route's places), so that a memory built by exploration
and a teach-route memory can be scored on the very same queries; the
correct view is always the nearest view of the memory under test. With
``queries_on="floor"`` the base poses are drawn uniformly over the floor
the robot can reach (the oracle's accessible cells with
``floor_clearance_m``, headings uniform), the same for every memory of a
world: the kidnapped-robot question, which favours neither a memory's own
trajectory nor the teach route. Beside the rate, ``retrieved_within``
reports the share of queries whose retrieved view lies within 0.5 and
1.0 m of the query by the rule's distance, which, unlike the rate, also
counts against a memory that stored no view near the query.

Methods: ``hybrid`` (visnav's default), ``kpca`` and ``pca`` (landmark
voting, Sect. 4.2), ``orb`` (match counting against every view),
``sift`` (the thesis's SIFT matcher, Sect. 5.5: SIFT match counts against
every view), ``hybrid-sequence`` (the sequence filter over
the graph, fed with hybrid's appearance ranking before its floor check, on
the ordered route set only; the route queries are drawn at random places
along the route, so consecutive queries are often more than one graph edge
apart, which the filter's one-edge motion model only allows as a jump; it
scores below ``hybrid`` here, and is meant for a robot's query stream; not
run on ``floor`` queries, which follow no path). The eigenvalue sweep
(Fig. 4.6) refits KPCA and PCA with 7-14 components and scores them on all
query sets together.

The JSON also gives, as ``by_nearest_view``, the default method's rate
against the query's distance (the rule's) to its nearest view, all sets
together (:func:`rate_by_nearest_view`): a memory that stored no view near
where the robot stands and a retrieval that answers wrongly beside a near
view both lower the rate, and only this tells them apart.

Outputs besides the JSON (with ``out_dir``): ``eigen_sweep.png``,
``retrieval_examples.png`` (Fig. 4.7), ``query_map.png`` (every query on
the floor map, right or wrong, a far miss joined to the view it retrieved)
and ``answers.csv``, one row per query
of the default method: its set, true camera pose, the retrieved and the
nearest view, the rule's distances, the regret, the similarity and the floor
registration's inliers (0: the floor check did not place the query).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from visnav.appearance.models import make_model
from visnav.appearance.retrieval import LandmarkVoting, SequenceFilter
from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.experiments.teach import TeachConfig, run_teach
from visnav.geometry.pose import wrap_angle
from visnav.localization import Localizer
from visnav.memory.experience import HEADING_WEIGHT_M_PER_RAD, VisualExperience, join_route_graph
from visnav.sim.config import LIGHTING_PRESETS
from visnav.sim.layouts import GRID_RESOLUTION
from visnav.sim.oracle import Oracle
from visnav.sim.world import SimWorld

__all__ = ["LocalizationEvalConfig", "eval_localization", "correct_views", "view_distances", "join_route_graph",
           "rate_by_nearest_view", "format_by_nearest_view", "floor_query_poses", "poses_on_cells"]

TIE_M = 0.05
METHODS = ("hybrid", "kpca", "pca", "orb", "sift")
#: bin edges (m, the rule's distance) of the rate against the query's distance to its nearest view
NEAREST_VIEW_BINS_M = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.5)
#: where query poses can come from (LocalizationEvalConfig.queries_on)
QUERY_SOURCES = ("memory", "teach", "floor")
#: radii (m, the rule's distance) of ``retrieved_within``
RETRIEVED_WITHIN_M = (0.5, 1.0)


@dataclass(frozen=True)
class LocalizationEvalConfig:
    layout: str = "lab-cluttered"
    seed: int = 1
    queries_per_set: int = 60
    offset_m: float = 0.5
    viewpoint_deg: float = 30.0
    eigen_sweep: tuple[int, ...] = tuple(range(7, 15))
    lighting: tuple[str, ...] = tuple(p for p in LIGHTING_PRESETS if p != "normal")
    teach: TeachConfig = field(default_factory=TeachConfig)
    #: where the query poses come from: "memory" (the memory's own trajectory), "teach" (the teach
    #: route of the same world, so that two memories of one world are scored on the same queries) or
    #: "floor" (uniformly over the reachable floor, the same for every memory of the world)
    queries_on: str = "memory"
    #: least distance (m) of a "floor" query's base from obstacles (the explorer plans with 0.28 m)
    floor_clearance_m: float = 0.3
    #: a memory folder (memory.sqlite + truth.json) to score; None: a teach route of the world is driven first
    memory: str | None = None
    #: the hybrid's re-ranking gate for this run (HybridConfig.rerank_min_inliers); None: the memory's own
    rerank_min_inliers: int | None = None
    #: the hybrid's first stage standardised per dimension for this run (HybridConfig.domain_spread); None:
    #: the memory's own
    domain_spread: bool | None = None

    def validate(self) -> None:
        from visnav.sim.layouts import LAYOUTS  # noqa: PLC0415

        if self.rerank_min_inliers is not None and self.rerank_min_inliers < 0:
            raise InvalidInputError(f"rerank_min_inliers must be >= 0, got {self.rerank_min_inliers}")

        if self.layout not in LAYOUTS:
            raise InvalidInputError(f"unknown layout {self.layout!r}; choose one of {', '.join(LAYOUTS)}")
        if self.seed < 0 or self.queries_per_set < 2:
            raise InvalidInputError("seed must be >= 0 and queries per set >= 2")
        if self.queries_on not in QUERY_SOURCES:
            raise InvalidInputError(f"queries_on must be one of {', '.join(QUERY_SOURCES)}, got {self.queries_on!r}")


def correct_views(query_cam: np.ndarray, view_cams: np.ndarray) -> np.ndarray:
    """Indices of the views that count as correct for one query (the rule above).

    query_cam (3,), view_cams (N, 3): planar camera poses (x, y, psi), world frame.
    """
    d = view_distances(query_cam, view_cams)
    return np.flatnonzero(d <= d.min() + TIE_M)


def _free(oracle: Oracle, xy: np.ndarray, clearance: float) -> bool:
    grid = oracle.accessible_grid(clearance)
    r, c = oracle.spec.world_to_cell(xy[0], xy[1])
    return bool(0 <= r < grid.shape[0] and 0 <= c < grid.shape[1] and grid[r, c])


def _query_poses(traj: np.ndarray, view_cams: np.ndarray, n: int, rng) -> np.ndarray:
    """Base poses on the trajectory between stored places (N, 3), in trajectory order."""
    # trajectory samples nearest to each stored camera
    place_idx = sorted({int(np.argmin(np.linalg.norm(traj[:, :2] - c[:2], axis=1))) for c in view_cams})
    out = []
    pairs = list(zip(place_idx[:-1], place_idx[1:]))
    pairs = [p for p in pairs if p[1] - p[0] >= 2]
    if not pairs:
        raise InvalidInputError("the route is too short to place queries between its views")
    pick = np.sort(rng.choice(len(pairs), size=min(n, len(pairs)), replace=len(pairs) < n)) if len(pairs) < n else \
        np.sort(rng.choice(len(pairs), size=n, replace=False))
    for k in pick:
        a, b = pairs[k]
        i = int(round(a + rng.uniform(0.25, 0.75) * (b - a)))
        out.append(traj[i])
    return np.array(out)


def floor_query_poses(oracle: Oracle, n: int, clearance_m: float, rng) -> np.ndarray:
    """``n`` base poses (x, y, theta) (n, 3), world frame (m, rad), drawn
    uniformly over the floor the robot reaches from its start with
    ``clearance_m`` from every obstacle (:meth:`Oracle.accessible_grid`),
    each uniformly within its 5 cm cell, headings uniform in [-pi, pi)."""
    mask = oracle.accessible_grid(clearance_m)
    if not mask.any():
        raise InvalidInputError(f"no floor reachable with {clearance_m} m clearance to place queries on")
    return poses_on_cells(oracle.spec, mask, n, rng)


def poses_on_cells(spec, mask: np.ndarray, n: int, rng) -> np.ndarray:
    """``n`` base poses (x, y, theta) (n, 3), world frame (m, rad), on the
    cells of ``mask`` (bool (rows, cols) of ``spec``'s grid, not empty),
    each uniformly within its 5 cm cell, headings uniform in [-pi, pi)."""
    cells = np.flatnonzero(mask)
    k = rng.choice(cells, size=n, replace=len(cells) < n)
    X, Y = spec.cell_centers()
    x = X.flat[k] + rng.uniform(-0.5, 0.5, n) * GRID_RESOLUTION
    y = Y.flat[k] + rng.uniform(-0.5, 0.5, n) * GRID_RESOLUTION
    return np.column_stack([x, y, rng.uniform(-math.pi, math.pi, n)])


def _render_queries(world: SimWorld, poses: np.ndarray, pans) -> tuple[list[np.ndarray], np.ndarray]:
    oracle = Oracle(world)
    images, cams = [], []
    for pose, pan in zip(poses, pans):
        world.place_robot(pose, float(pan))
        images.append(world.render("head"))
        cams.append(oracle.camera_pose_2d())
    return images, np.array(cams)


def view_distances(query_cam: np.ndarray, view_cams: np.ndarray) -> np.ndarray:
    """The rule's distance ``||dp|| + 0.5 m/rad |dpsi|`` from one query camera (3,) to every view (N, 3), (N,) m."""
    return np.linalg.norm(view_cams[:, :2] - query_cam[:2], axis=1) + \
        HEADING_WEIGHT_M_PER_RAD * np.abs(wrap_angle(view_cams[:, 2] - query_cam[2]))


def _score(loc8r: Localizer, method, images, cams, view_cams, ids_index) -> tuple[float, list[dict]]:
    """Rate of correct answers, and one record per query: the retrieved and the
    nearest view (ids), the rule's distance to each (m), their difference (the
    regret, m), the similarity and whether the floor check placed the query
    (``floor_inliers`` > 0)."""
    ok, answers = 0, []
    view_ids = loc8r.memory.view_ids
    for im, c in zip(images, cams):
        loc = loc8r.localize(im, method)
        got = ids_index[loc.view_id]
        right = got in correct_views(c, view_cams)
        ok += right
        d = view_distances(c, view_cams)
        near = int(np.argmin(d))
        answers.append({"retrieved": int(loc.view_id), "nearest": int(view_ids[near]), "correct": bool(right),
                        "d_retrieved_m": float(d[got]), "d_nearest_m": float(d[near]),
                        "regret_m": float(d[got] - d[near]), "similarity": float(loc.similarity),
                        "floor_inliers": int(loc.floor_inliers)})
    return ok / max(len(images), 1), answers


def rate_by_nearest_view(records: list[dict], edges_m=NEAREST_VIEW_BINS_M) -> list[dict]:
    """The localization rate against the query's distance to its nearest view.

    ``records``: answers as ``_score`` makes them (``d_nearest_m``, the
    rule's distance ``||dp|| + 0.5 m/rad |dpsi|`` in m, and ``correct``);
    ``edges_m``: increasing bin edges, the last bin open-ended. Returns one
    dict per bin: ``from_m``, ``to_m`` (None for the last), ``queries``,
    ``correct`` and ``rate`` (None for an empty bin). It separates what a
    memory lacks (no view near where the robot stands) from what retrieval
    gets wrong (a near view there, another answered), which the overall
    rate mixes when two memories whose views stand in different places are
    compared (an explored and a teach memory).
    """
    d = np.array([r["d_nearest_m"] for r in records], float)
    ok = np.array([bool(r["correct"]) for r in records], bool)
    edges = list(edges_m)
    out = []
    for lo, hi in zip(edges, edges[1:] + [math.inf]):
        m = (d >= lo) & (d < hi)
        n = int(m.sum())
        out.append({"from_m": float(lo), "to_m": None if math.isinf(hi) else float(hi), "queries": n,
                    "correct": int(ok[m].sum()), "rate": float(ok[m].mean()) if n else None})
    return out


def format_by_nearest_view(bins: list[dict]) -> str:
    """One line for :func:`rate_by_nearest_view`'s bins, the empty ones left
    out, e.g. ``0-0.2 m: 0.98 of 170; 1.5 m and farther: 0.26 of 34``."""
    parts = []
    for b in bins:
        if b["queries"]:
            where = f"{b['from_m']:g}-{b['to_m']:g} m" if b["to_m"] is not None else f"{b['from_m']:g} m and farther"
            parts.append(f"{where}: {b['rate']:.2f} of {b['queries']}")
    return "; ".join(parts)


def _write_answers(path: Path, answers: dict[str, list[dict]], cams: dict[str, np.ndarray]) -> None:
    """One CSV row per query of the default method: the set, the query's true
    camera (x, y in m, psi in rad, world frame) and its record from ``_score``."""
    import csv  # noqa: PLC0415

    cols = ["set", "query", "x_m", "y_m", "psi_rad", *next(iter(answers.values()))[0]] if answers else []
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for name, rows in answers.items():
            for i, (rec, c) in enumerate(zip(rows, cams[name])):
                w.writerow([name, i, f"{c[0]:.3f}", f"{c[1]:.3f}", f"{c[2]:.4f}",
                            *(f"{v:.3f}" if isinstance(v, float) else v for v in rec.values())])


def _memory_folder(teach_cfg: TeachConfig, out: Path | None, json_path, memory_dir, say) -> Path:
    """The memory to score: ``memory_dir``, or a teach route driven into the output folder."""
    if memory_dir is not None:
        return Path(memory_dir)
    if out is None and json_path is None:
        raise InvalidInputError("eval localization needs an output folder or a JSON path for the teach memory")
    mem = prepare_out_dir(out / "memory" if out else Path(json_path).with_suffix("").parent / "memory-teach")
    say(f"teach route on {teach_cfg.layout} seed {teach_cfg.seed}")
    run_teach(teach_cfg, mem, progress=False)
    return mem


def _teach_route_poses(teach_cfg: TeachConfig, out: Path | None, json_path, say) -> tuple[np.ndarray, np.ndarray]:
    """The trajectory (N, 3) and view camera poses (M, 3), world frame, of the
    world's teach route, driven for its poses only (no loop closure)."""
    route = prepare_out_dir(out / "teach-queries" if out else Path(json_path).with_suffix("").parent / "teach-queries")
    say(f"teach route on {teach_cfg.layout} seed {teach_cfg.seed}, for the query poses only")
    run_teach(replace(teach_cfg, loop_closure=None), route, progress=False)
    route_truth = json.loads((route / "truth.json").read_text())
    return np.array(route_truth["trajectory"]), np.array(route_truth["view_camera_pose"])


def _query_sets(cfg: LocalizationEvalConfig, world: SimWorld, oracle: Oracle, front_rear: np.ndarray,
                pans: np.ndarray) -> dict[str, tuple[list, np.ndarray]]:
    """The rendered query images and their true camera poses, by set: on the
    base poses (``route``), ``offset_m`` to the side where free (``offset``),
    turned by +-``viewpoint_deg`` (``viewpoint``), under the other lighting
    presets (``lighting``). Leaves the world at the last preset."""
    sets: dict[str, tuple[list, np.ndarray]] = {}
    sets["route"] = _render_queries(world, front_rear, pans)
    # offset: 0.5 m to the left, else to the right
    off, off_pans = [], []
    for p, pan in zip(front_rear, pans):
        for side in (1.0, -1.0):
            q = p + side * cfg.offset_m * np.array([-math.sin(p[2]), math.cos(p[2]), 0.0])
            if _free(oracle, q[:2], 0.25):
                off.append(q)
                off_pans.append(pan)
                break
    sets["offset"] = _render_queries(world, np.array(off).reshape(-1, 3), off_pans)
    turned = front_rear.copy()
    turned[:, 2] += np.radians(cfg.viewpoint_deg) * np.where(np.arange(len(turned)) % 4 < 2, 1.0, -1.0)
    sets["viewpoint"] = _render_queries(world, turned, pans)
    light_imgs, light_cams = [], []
    for preset in cfg.lighting:
        world.set_lighting(preset)
        ims, cams = _render_queries(world, front_rear, pans)
        light_imgs += ims
        light_cams.append(cams)
    sets["lighting"] = (light_imgs, np.vstack(light_cams) if light_cams else np.zeros((0, 3)))
    return sets


def _score_sets(localizer: Localizer, sets: dict, methods, view_cams: np.ndarray, ids_index: dict, say):
    """Every method on every set: rates, regrets, the share retrieved within
    :data:`RETRIEVED_WITHIN_M`, the default method's answers and the time per query."""
    default = localizer.config.method
    results: dict[str, dict[str, float]] = {}
    regrets: dict[str, dict[str, dict]] = {}
    within: dict[str, dict[str, dict]] = {}
    answers: dict[str, list[dict]] = {}  # the default method's answer to each query
    timing = {}
    for name, (ims, cams) in sets.items():
        results[name] = {}
        for m in methods:
            t = time.perf_counter()
            results[name][m], recs = _score(localizer, m, ims, cams, view_cams, ids_index)
            reg = [r["regret_m"] for r in recs]
            if m == default and recs:
                answers[name] = recs
            regrets.setdefault(name, {})[m] = {"median_m": float(np.median(reg)) if reg else None,
                                               "within_0.25_m": float(np.mean(np.array(reg) <= 0.25)) if reg else None}
            got = np.array([r["d_retrieved_m"] for r in recs])
            within.setdefault(name, {})[m] = {f"{r}_m": float(np.mean(got <= r)) if len(got) else None
                                              for r in RETRIEVED_WITHIN_M}
            timing.setdefault(m, []).append((time.perf_counter() - t) * 1000 / max(len(ims), 1))
        say(f"{name}: " + ", ".join(f"{m} {r:.3f}" for m, r in results[name].items()))
    return results, regrets, within, answers, timing


def _sequence_rate(localizer: Localizer, route: tuple[list, np.ndarray], view_cams: np.ndarray,
                   ids_index: dict) -> float:
    """The route queries' rate with the graph's sequence filter over the
    hybrid ranking, the front and the rear camera as two streams."""
    exp = localizer.memory
    A = np.zeros((len(exp), len(exp)))
    for a, b in exp.graph.edges():
        A[ids_index[a], ids_index[b]] = A[ids_index[b], ids_index[a]] = 1.0
    ok = 0
    ims, cams = route
    for stream in (0, 1):
        filt = SequenceFilter(A)
        for im, c in zip(ims[stream::2], cams[stream::2]):
            post = filt.update(localizer.rank(im, "hybrid"))
            ok += int(np.argmax(post)) in correct_views(c, view_cams)
    return ok / max(len(ims), 1)


def _eigen_sweep(exp: VisualExperience, sets: dict, eigen_sweep, view_cams: np.ndarray, say) -> dict:
    """Fig. 4.6: the rate of KPCA and PCA landmark voting against the number
    of eigenvalues, over all query sets together (models fitted on the same
    seeded sample of the stored landmarks)."""
    all_ims = [im for ims, _ in sets.values() for im in ims]
    all_cams = np.vstack([c for _, c in sets.values() if len(c)])
    sweep: dict[str, dict[str, float]] = {"kpca": {}, "pca": {}}
    vectors = [exp.landmarks(i) for i in exp.view_ids]
    V = np.vstack(vectors)
    n_fit = exp.config.max_fit_samples
    sample = V if len(V) <= n_fit else V[np.random.default_rng(0).choice(len(V), n_fit, replace=False)]
    for kind in ("kpca", "pca"):
        for k in eigen_sweep:
            vote = LandmarkVoting(make_model(kind, k), landmarks=exp.config.landmarks)
            vote.model.fit(sample)
            vote.fit_vectors(vectors, fit_model=False)
            hits = sum(int(vote.rank(im).best) in correct_views(c, view_cams) for im, c in zip(all_ims, all_cams))
            sweep[kind][str(k)] = hits / len(all_ims)
        say(f"eigen sweep {kind}: " + " ".join(f"{k}:{r:.2f}" for k, r in sweep[kind].items()))
    return sweep


def eval_localization(cfg: LocalizationEvalConfig, json_path, out_dir=None, *, memory_dir=None,
                      methods=METHODS, progress: bool = True) -> dict:
    """Run the protocol of the module docstring and write the JSON report."""
    t0 = time.perf_counter()
    say = Progress("localization", progress)
    if cfg.queries_on not in QUERY_SOURCES:
        raise InvalidInputError(f"queries_on must be one of {', '.join(QUERY_SOURCES)}, got {cfg.queries_on!r}")
    teach_cfg = TeachConfig(**{**cfg.teach.__dict__, "layout": cfg.layout, "seed": cfg.seed})
    out = prepare_out_dir(out_dir) if out_dir is not None else None
    mem = _memory_folder(teach_cfg, out, json_path, memory_dir, say)
    truth_file = mem / "truth.json"
    if not truth_file.is_file():
        raise InvalidInputError(f"{mem} has no truth.json (the ground truth needed to score localization)")
    exp = VisualExperience.open(mem / "memory.sqlite", read_only=True)  # scoring never changes the memory
    meta = exp.db.metadata
    if meta.get("layout") not in (None, cfg.layout) or meta.get("seed") not in (None, cfg.seed):
        exp.close()
        raise InvalidInputError(f"the memory in {mem} was built in {meta.get('layout')} seed {meta.get('seed')}, "
                                f"not {cfg.layout} seed {cfg.seed}")
    try:
        truth = json.loads(truth_file.read_text())
        view_cams = np.asarray(truth["view_camera_pose"], float).reshape(-1, 3)
        traj = np.asarray(truth["trajectory"], float).reshape(-1, 3)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        exp.close()
        raise InvalidInputError(f"{truth_file} does not give the views' camera poses and the trajectory "
                                f"({type(exc).__name__}: {exc})") from None
    if exp.graph.number_of_edges() == 0:  # a teach memory from before teach routes stored their graph
        join_route_graph(exp, persist=False)
    loc_cfg = exp.config
    if cfg.rerank_min_inliers is not None:
        loc_cfg = replace(loc_cfg, retrieval=replace(loc_cfg.retrieval, rerank_min_inliers=cfg.rerank_min_inliers))
    if cfg.domain_spread is not None:
        loc_cfg = replace(loc_cfg, retrieval=replace(loc_cfg.retrieval, domain_spread=bool(cfg.domain_spread)))
    localizer = Localizer(exp, loc_cfg)
    ids_index = {vid: i for i, vid in enumerate(exp.view_ids)}
    if len(view_cams) != len(exp):
        raise InvalidInputError(f"truth.json lists {len(view_cams)} views but the memory has {len(exp)}")
    say(f"memory: {len(exp)} views, {exp.graph.number_of_edges()} edges")

    rng = np.random.default_rng([cfg.seed, 77])
    n_pos = max(1, cfg.queries_per_set // 2)
    q_traj, q_cams = traj, view_cams
    if cfg.queries_on == "teach" and memory_dir is not None:
        q_traj, q_cams = _teach_route_poses(teach_cfg, out, json_path, say)
    # where the queries truly lie: a teach memory's own trajectory is the teach route
    query_source = cfg.queries_on if memory_dir is not None or cfg.queries_on == "floor" else "teach"
    world = SimWorld(cfg.layout, cfg.seed)
    oracle = Oracle(world)
    if cfg.queries_on == "floor":
        base = floor_query_poses(oracle, n_pos, cfg.floor_clearance_m, rng)
    else:
        base = _query_poses(q_traj, q_cams, n_pos, rng)
    front_rear = np.repeat(base, 2, axis=0)
    pans = np.tile([0.0, math.pi], len(base))

    sets = _query_sets(cfg, world, oracle, front_rear, pans)
    world.close()
    say("queries: " + ", ".join(f"{k} {len(v[0])}" for k, v in sets.items()))

    results, regrets, within, answers, timing = _score_sets(localizer, sets, methods, view_cams, ids_index, say)
    # sequence consistency on the ordered route queries (front and rear streams separately); floor
    # queries are in no order a robot could have driven
    if cfg.queries_on != "floor":
        results["route"]["hybrid-sequence"] = _sequence_rate(localizer, sets["route"], view_cams, ids_index)

    sweep = _eigen_sweep(exp, sets, cfg.eigen_sweep, view_cams, say)  # Fig. 4.6, all query sets together
    orb_all = float(np.mean([results[s]["orb"] for s in sets])) if "orb" in methods else None

    if out is not None:  # figures, the map of every query, and the default method's answers
        query_cams = {k: v[1] for k, v in sets.items()}
        _figures(localizer, sets, view_cams, sweep, orb_all, out, ids_index)
        _query_map(world.spec, answers, query_cams, view_cams, ids_index,
                   f"{cfg.layout} seed {cfg.seed}, {len(exp)} views, queries on {query_source}", out / "query_map.png")
        _write_answers(out / "answers.csv", answers, query_cams)
    payload = {
        "query_sets": results,
        "default": exp.config.method,
        "eigen_sweep": sweep,
        # how much farther the retrieved view is than the nearest one (m, the rule's distance)
        "regret": regrets,
        # share of queries whose retrieved view lies within 0.5 / 1.0 m of the query (the rule's distance)
        "retrieved_within": within,
        # the default method's rate against the query's distance to its nearest view (all sets together)
        "by_nearest_view": rate_by_nearest_view([r for recs in answers.values() for r in recs]),
        "orb_all_sets": orb_all,
        "queries": {k: len(v[0]) for k, v in sets.items()},
        "ms_per_query": {m: float(np.mean(v)) for m, v in timing.items()},
        "memory": {**exp.stats(), "folder": str(mem)},
        "world": {"layout": cfg.layout, "seed": cfg.seed},
        "queries_on": query_source,
        "rule": {"distance": "||dp|| + 0.5 m/rad * |dpsi| between true planar camera poses",
                 "tie_m": TIE_M, "heading_weight_m_per_rad": HEADING_WEIGHT_M_PER_RAD},
        "wall_time_s": time.perf_counter() - t0,
        "versions": versions(),
    }
    exp.close()
    if json_path is not None:
        write_json(json_path, payload)
    return payload


def _query_map(spec, answers: dict[str, list[dict]], cams: dict[str, np.ndarray], view_cams: np.ndarray,
               ids_index: dict[int, int], title: str, path: Path) -> None:
    """Floor map with the stored views (grey) and every query of the default
    method at its true camera position: right (green), wrong but retrieved
    within the largest of :data:`RETRIEVED_WITHIN_M` (1 m) of the query
    (orange), wrong and farther (red, with a line to where the retrieved
    view truly stands)."""
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from visnav.experiments.figures import draw_floor_map  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(7, 7))
    draw_floor_map(spec, ax)
    ax.plot(view_cams[:, 0], view_cams[:, 1], ".", color="0.45", ms=3, label="stored views")
    near_m = max(RETRIEVED_WITHIN_M)
    near = f"wrong, within {near_m:g} m"
    groups = {"right": ([], "#2a9d3a"), near: ([], "#f08c00"), "wrong, farther": ([], "#d62828")}
    for name, recs in answers.items():
        for r, c in zip(recs, cams[name]):
            key = "right" if r["correct"] else near if r["d_retrieved_m"] <= near_m else "wrong, farther"
            groups[key][0].append(c[:2])
            if key == "wrong, farther":
                v = view_cams[ids_index[r["retrieved"]]]
                ax.plot([c[0], v[0]], [c[1], v[1]], "-", color="#d62828", lw=0.5, alpha=0.5)
    for name, (pts, col) in groups.items():
        if pts:
            P = np.array(pts)
            ax.plot(P[:, 0], P[:, 1], "o", color=col, ms=3.5, mfc="none", label=f"{name} ({len(P)})")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _figures(localizer: Localizer, sets, view_cams, sweep, orb_all, out: Path, ids_index) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(6, 4))
    for kind, style in (("kpca", "o-"), ("pca", "s--")):
        ks = [int(k) for k in sweep[kind]]
        ax.plot(ks, [100 * sweep[kind][str(k)] for k in ks], style, label=kind.upper())
    if orb_all is not None:
        ax.axhline(100 * orb_all, color="grey", ls=":", label="ORB matching")
    ax.set_xlabel("eigenvalues (components)")
    ax.set_ylabel("localized correctly (%)")
    ax.set_title("Localization rate against eigenvalues (cf. thesis Fig. 4.6)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "eigen_sweep.png", dpi=120)
    plt.close(fig)

    ims, cams = sets["route"]
    pick = np.linspace(0, len(ims) - 1, min(4, len(ims))).astype(int)
    fig, axes = plt.subplots(len(pick), 2, figsize=(6, 2.2 * len(pick)), squeeze=False)
    for row, i in zip(axes, pick):
        loc = localizer.localize(ims[i])
        ok = ids_index[loc.view_id] in correct_views(cams[i], view_cams)
        row[0].imshow(ims[i])
        row[0].set_title("query", fontsize=8)
        row[1].imshow(localizer.memory.view(loc.view_id).image)
        row[1].set_title(f"retrieved #{loc.view_id}, similarity {loc.similarity:.2f} ({'correct' if ok else 'wrong'})",
                         fontsize=8)
        for a in row:
            a.axis("off")
    fig.suptitle("Query and retrieved view (cf. thesis Fig. 4.7)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "retrieval_examples.png", dpi=110)
    plt.close(fig)

