"""``visnav eval rooms``: localization in rooms that look alike.

An ``office`` floor has two neighbouring rooms of the same size, door and
furniture (:attr:`~visnav.sim.layouts.WorldSpec.alike_rooms`); only their
posters and their patch of floor differ. This stage asks how often the
robot's localization puts it in the wrong one of the two, from one image and
from a stream of images taken on the way in.

Protocol
--------
1. The memory (a folder with ``memory.sqlite`` and ``truth.json``, e.g. an
   exploration's) is opened read-only; each stored view belongs to the room
   its base stands in (:func:`~visnav.sim.layouts.room_at`, ground truth).
2. Single frames: ``queries_per_room`` base poses uniformly on the floor of
   each twin room that the robot reaches with ``floor_clearance_m``
   clearance, headings uniform, the front camera. The default localization
   (retrieval and the floor check, :meth:`Localizer.localize`) answers each;
   the answer is scored by the room of the retrieved view: the query's own
   room, its twin, or another room; and by the rule of
   :mod:`~visnav.experiments.eval_localization` (the view nearest the query's
   true camera pose, or within 5 cm of it).
3. Streams: ``walks_per_room`` walks into each twin room, from a point of
   the corridor 1-3 m from the room to a point inside it at least 2 m from
   that start, along the shortest path on the reachable floor (scikit-image's
   minimum-cost path), a frame every ``walk_step_m`` with the camera along the
   path. Every frame is answered three ways: the default localization of that
   frame alone; the appearance ranking of that frame alone
   (:meth:`Localizer.rank`, before the floor check); the graph's sequence
   filter (:class:`~visnav.appearance.retrieval.SequenceFilter`, a hidden
   Markov model over the stored views moving along the memory's edges) fed
   with those rankings in order; and the odometry's place filter
   (:class:`~visnav.appearance.retrieval.OdometryPlaceFilter`, the belief
   moved by the camera's motion between frames over the views' stored camera
   poses), with the true motion spoilt as a robot's odometry is (a seeded
   ``odometry_noise`` share of each step's length, and as many radians per
   metre, both as a standard deviation). Scored as above, on the frames taken
   inside the twin room.

The JSON gives the shares per twin room and together, and the figure
``rooms.png`` shows the two rooms with every query and walk frame coloured
by the room its answer lies in.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from visnav.appearance.retrieval import OdometryPlaceFilter, SequenceFilter
from visnav.errors import InvalidInputError
from visnav.experiments.common import Progress, prepare_out_dir, versions, write_json
from visnav.experiments.eval_localization import correct_views, poses_on_cells
from visnav.geometry.pose import relative
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience
from visnav.sim.layouts import LAYOUTS, door_graph, make_world, room_at, room_cells
from visnav.sim.oracle import Oracle
from visnav.sim.world import SimWorld

__all__ = ["RoomsEvalConfig", "eval_rooms", "room_queries", "walk_into_room", "room_shares"]

#: the answers' classes, by the room of the retrieved view
ROOM_CLASSES = ("own room", "twin room", "other room")


@dataclass(frozen=True)
class RoomsEvalConfig:
    layout: str = "office"
    seed: int = 0
    #: the memory folder (memory.sqlite + truth.json) to localize against
    memory: str | None = None
    #: single-frame queries in each twin room
    queries_per_room: int = 40
    #: walks from the corridor into each twin room
    walks_per_room: int = 3
    #: spacing (m) of a walk's frames
    walk_step_m: float = 0.3
    #: least distance (m) of a query's or a walk's base from obstacles
    floor_clearance_m: float = 0.3
    #: the walks' odometry error: standard deviation of a step's length and heading, as a share of its length
    #: (m/m) and in rad per m
    odometry_noise: float = 0.05

    def validate(self) -> None:
        if self.layout not in LAYOUTS:
            raise InvalidInputError(f"unknown layout {self.layout!r}; choose one of {', '.join(LAYOUTS)}")
        if self.seed < 0:
            raise InvalidInputError(f"seed must be >= 0, got {self.seed}")
        if self.memory is None:
            raise InvalidInputError("eval rooms needs --memory (a folder with memory.sqlite and truth.json)")
        if self.queries_per_room < 1 or self.walks_per_room < 0:
            raise InvalidInputError("queries per room must be >= 1 and walks per room >= 0")
        if not self.walk_step_m > 0 or not self.floor_clearance_m >= 0 or not self.odometry_noise >= 0:
            raise InvalidInputError("walk_step_m must be > 0, floor_clearance_m and odometry_noise >= 0")


def room_queries(spec, accessible: np.ndarray, room: int, n: int, rng) -> np.ndarray:
    """``n`` base poses (x, y, theta) (n, 3), world frame (m, rad), uniformly
    on the cells of room ``room`` (an index of ``spec.rooms``) that are
    ``accessible`` (bool (rows, cols), the reachable floor), headings uniform."""
    mask = accessible & (room_cells(spec) == room)
    if not mask.any():
        raise InvalidInputError(f"room {room} has no reachable floor to place queries on")
    return poses_on_cells(spec, mask, n, rng)


def walk_into_room(spec, accessible: np.ndarray, room: int, rng, step_m: float) -> np.ndarray:
    """Base poses (K, 3), world frame, every ``step_m`` metres along the
    shortest path on the ``accessible`` floor from a cell 1-3 m from room
    ``room``'s rectangle in a room its door opens onto (a neighbour of
    :func:`~visnav.sim.layouts.door_graph` other than its twin: the corridor) to a cell of the room at
    least 2 m from that start, heading along the path (the last pose keeps the
    heading of the step before it). Minimum-cost path of
    :func:`skimage.graph.route_through_array` (8-connected, geometric)."""
    from skimage.graph import route_through_array  # noqa: PLC0415

    lab = room_cells(spec)
    X, Y = spec.cell_centers()
    x0, y0, x1, y1 = spec.rooms[room]
    dx = np.maximum(np.maximum(x0 - X, X - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - Y, Y - y1), 0.0)
    outside = np.hypot(dx, dy)
    twins = {i for p in spec.alike_rooms for i in p}
    G = door_graph(spec)
    beyond = [n for n in G.neighbors(room) if n not in twins and G.edges[room, n]["doors"] == 1]
    starts = np.flatnonzero(accessible & np.isin(lab, beyond) & (outside >= 1.0) & (outside <= 3.0))
    inside = np.flatnonzero(accessible & (lab == room))
    if len(starts) == 0 or len(inside) == 0:
        raise InvalidInputError(f"room {room} has no reachable floor, or no corridor floor 1-3 m from it")
    s = int(rng.choice(starts))
    far = inside[np.hypot(X.flat[inside] - X.flat[s], Y.flat[inside] - Y.flat[s]) >= 2.0]
    g = int(rng.choice(far if len(far) else inside))
    cost = np.where(accessible, 1.0, 1e6)
    path, _ = route_through_array(cost, np.unravel_index(s, lab.shape), np.unravel_index(g, lab.shape),
                                  fully_connected=True, geometric=True)
    pts = np.array([(X[r, c], Y[r, c]) for r, c in path])
    seg = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    at = np.arange(0.0, seg[-1] + 1e-9, step_m)
    xy = np.column_stack([np.interp(at, seg, pts[:, 0]), np.interp(at, seg, pts[:, 1])])
    ahead = np.column_stack([np.interp(np.minimum(at + step_m, seg[-1]), seg, pts[:, 0]),
                             np.interp(np.minimum(at + step_m, seg[-1]), seg, pts[:, 1])])
    d = ahead - xy
    theta = np.arctan2(d[:, 1], d[:, 0])
    if len(theta) > 1:
        theta[-1] = theta[-2]
    return np.column_stack([xy, theta])


def room_shares(query_rooms, answer_rooms, twin_of: dict[int, int]) -> dict[str, float | int]:
    """Shares of answers in the query's own room, in its twin and in another
    room; ``query_rooms``, ``answer_rooms``: room indices (-1: none), one per
    query; ``twin_of``: each twin room's twin."""
    q, a = np.asarray(query_rooms, int), np.asarray(answer_rooms, int)
    if len(q) == 0:
        return {"queries": 0} | {k.replace(" ", "_"): None for k in ROOM_CLASSES}
    twin = np.array([twin_of.get(int(r), -2) for r in q])
    own, other_twin = a == q, a == twin
    return {"queries": int(len(q)), "own_room": float(own.mean()), "twin_room": float(other_twin.mean()),
            "other_room": float((~own & ~other_twin).mean())}


def _noisy_motion(u: np.ndarray, noise: float, rng) -> np.ndarray:
    """A planar motion (x, y, psi) as odometry reports it: its length scaled
    by ``1 + noise * N(0, 1)`` and its heading change off by
    ``noise * length * N(0, 1)`` rad."""
    length = math.hypot(u[0], u[1])
    scale = 1.0 + noise * float(rng.standard_normal())
    return np.array([u[0] * scale, u[1] * scale, u[2] + noise * length * float(rng.standard_normal())])


def _render(world: SimWorld, oracle: Oracle, poses: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    images, cams = [], []
    for p in poses:
        world.place_robot(tuple(p), 0.0)
        images.append(world.render("head"))
        cams.append(oracle.camera_pose_2d())
    return images, np.array(cams)


def eval_rooms(cfg: RoomsEvalConfig, json_path, out_dir=None, *, progress: bool = True) -> dict:
    """Run the protocol of the module docstring; write and return the report."""
    cfg.validate()
    t0 = time.perf_counter()
    say = Progress("rooms", progress)
    mem = Path(cfg.memory)
    if not (mem / "memory.sqlite").is_file() or not (mem / "truth.json").is_file():
        raise InvalidInputError(f"{mem} needs memory.sqlite and truth.json (an exploration's or a teach route's)")
    spec = make_world(cfg.layout, cfg.seed)
    if not spec.alike_rooms:
        raise InvalidInputError(f"{cfg.layout} has no rooms furnished alike (the office layout has a pair)")
    exp = VisualExperience.open(mem / "memory.sqlite", read_only=True)  # scoring never changes the memory
    try:
        meta = exp.db.metadata
        if meta.get("layout") not in (None, cfg.layout) or meta.get("seed") not in (None, cfg.seed):
            raise InvalidInputError(f"the memory in {mem} was built in {meta.get('layout')} seed "
                                    f"{meta.get('seed')}, not {cfg.layout} seed {cfg.seed}")
        try:
            truth = json.loads((mem / "truth.json").read_text())
            view_cams = np.asarray(truth["view_camera_pose"], float).reshape(-1, 3)
            view_base = np.asarray(truth["view_base_pose"], float).reshape(-1, 3)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise InvalidInputError(f"{mem / 'truth.json'} does not give the views' poses "
                                    f"({type(exc).__name__}: {exc})") from None
        if len(view_cams) != len(exp) or len(view_base) != len(exp):
            raise InvalidInputError(f"truth.json lists {len(view_cams)} views but the memory has {len(exp)}")
        with SimWorld(cfg.layout, cfg.seed) as world:
            payload = _run(cfg, world, spec, exp, view_cams, view_base, say)
    finally:
        exp.close()
    payload["wall_time_s"] = time.perf_counter() - t0
    if out_dir is not None:
        out = prepare_out_dir(out_dir)
        _figure(spec, payload, view_base, out / "rooms.png")
    if json_path is not None:
        write_json(json_path, payload)
    return payload


def _run(cfg: RoomsEvalConfig, world, spec, exp, view_cams, view_base, say) -> dict:
    localizer = Localizer(exp)
    ids_index = {vid: i for i, vid in enumerate(exp.view_ids)}
    view_room = np.array([room_at(spec, p[:2]) for p in view_base])
    twin_of = {a: b for a, b in spec.alike_rooms} | {b: a for a, b in spec.alike_rooms}
    A = np.zeros((len(exp), len(exp)))
    for a, b in exp.graph.edges():
        A[ids_index[a], ids_index[b]] = A[ids_index[b], ids_index[a]] = 1.0
    view_poses_M = np.array([exp.camera_ground_pose(v) for v in exp.view_ids])  # what the robot knows
    oracle = Oracle(world)
    accessible = oracle.accessible_grid(cfg.floor_clearance_m)
    rng = np.random.default_rng([cfg.seed, 78])
    odo_rng = np.random.default_rng([cfg.seed, 79])
    say(f"memory: {len(exp)} views; twin rooms {sorted(twin_of)}, with "
        + ", ".join(f"{int((view_room == r).sum())}" for r in sorted(twin_of)) + " views")

    single = []
    rooms = sorted(twin_of)
    bar = say.bar(len(rooms) * (cfg.queries_per_room + cfg.walks_per_room), "queries and walks")
    for r in rooms:
        images, cams = _render(world, oracle, room_queries(spec, accessible, r, cfg.queries_per_room, rng))
        for im, c in zip(images, cams):
            loc = localizer.localize(im)
            j = ids_index[loc.view_id]
            single.append({"room": r, "camera": c.tolist(), "answer_room": int(view_room[j]),
                           "correct": bool(j in correct_views(c, view_cams))})
            bar.step()
    walks = []
    for r in rooms:
        for _ in range(cfg.walks_per_room):
            poses = walk_into_room(spec, accessible, r, rng, cfg.walk_step_m)
            images, cams = _render(world, oracle, poses)
            filt = SequenceFilter(A)
            odo = OdometryPlaceFilter(view_poses_M)
            frames = []
            for k, (im, c, p) in enumerate(zip(images, cams, poses)):
                rk = localizer.rank(im)
                loc = localizer.localize(im, ranking=rk)
                seq = int(np.argmax(filt.update(rk)))
                motion = None if k == 0 else _noisy_motion(relative(cams[k - 1], c), cfg.odometry_noise, odo_rng)
                by_odo = int(np.argmax(odo.update(rk, motion)))
                frames.append({"room": room_at(spec, p[:2]), "camera": c.tolist(),
                               "single_room": int(view_room[ids_index[loc.view_id]]),
                               "ranking_room": int(view_room[int(rk.views[0])]),
                               "sequence_room": int(view_room[seq]), "odometry_room": int(view_room[by_odo]),
                               "single_correct": bool(ids_index[loc.view_id] in correct_views(c, view_cams)),
                               "sequence_correct": bool(seq in correct_views(c, view_cams)),
                               "odometry_correct": bool(by_odo in correct_views(c, view_cams))})
            walks.append({"room": r, "frames": frames})
            bar.step()
    bar.close()

    def shares(recs, key):
        return room_shares([x["room"] for x in recs], [x[key] for x in recs], twin_of)

    per_room = {}
    for r in rooms:
        s = [x for x in single if x["room"] == r]
        f = [x for w in walks if w["room"] == r for x in w["frames"] if x["room"] == r]
        per_room[str(r)] = {"single": shares(s, "answer_room") | {"correct": float(np.mean([x["correct"] for x in s]))},
                            "walk_frames_in_room": len(f)}
    inside = [x for w in walks for x in w["frames"] if x["room"] == w["room"]]
    stream = {"frames_in_room": len(inside)}
    if inside:
        stream |= {"single": shares(inside, "single_room"), "ranking": shares(inside, "ranking_room"),
                   "sequence": shares(inside, "sequence_room"), "odometry": shares(inside, "odometry_room")}
        stream |= {f"{k}_correct": float(np.mean([x[f"{k}_correct"] for x in inside]))
                   for k in ("single", "sequence", "odometry")}
    out = {"twin_rooms": [list(p) for p in spec.alike_rooms],
           "rooms": {str(r): [float(v) for v in spec.rooms[r]] for r in rooms},
           "views_in_room": {str(r): int((view_room == r).sum()) for r in rooms},
           "single": shares(single, "answer_room") | {"correct": float(np.mean([x["correct"] for x in single]))},
           "per_room": per_room, "stream": stream,
           "queries": single, "walks": walks,
           "memory": {**exp.stats(), "folder": str(cfg.memory)},
           "world": {"layout": cfg.layout, "seed": cfg.seed}, "versions": versions()}
    s = out["single"]
    say(f"single frames: own room {s['own_room']:.3f}, twin {s['twin_room']:.3f}, other {s['other_room']:.3f}")
    if inside:
        say("walk frames in the room: " + ", ".join(
            f"{k} own {stream[k]['own_room']:.3f} / twin {stream[k]['twin_room']:.3f}"
            for k in ("single", "ranking", "sequence", "odometry")))
    return out


def _figure(spec, payload: dict, view_base: np.ndarray, path: Path) -> Path:
    """The twin rooms and the corridor before them: stored views (grey), each
    single-frame query (dots) and walk frame (small squares, the sequence
    filter's answer) coloured by the room its answer lies in."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    colour = {"own room": "tab:green", "twin room": "tab:red", "other room": "tab:orange"}
    twin_of = {a: b for a, b in spec.alike_rooms} | {b: a for a, b in spec.alike_rooms}

    def cls(room, answer):
        return "own room" if answer == room else ("twin room" if answer == twin_of.get(room) else "other room")

    rooms = [spec.rooms[int(r)] for r in payload["rooms"]]
    x0, y0 = min(r[0] for r in rooms) - 3.0, min(r[1] for r in rooms) - 3.0
    x1, y1 = max(r[2] for r in rooms) + 1.0, max(r[3] for r in rooms) + 1.0
    fig, ax = plt.subplots(figsize=(8, 8 * (y1 - y0) / max(x1 - x0, 1e-6)))
    xmin, ymin, xmax, ymax = spec.grid_bounds()
    ax.imshow(~spec.free_mask(), cmap="Greys", origin="lower", extent=(xmin, xmax, ymin, ymax), alpha=0.5)
    ax.scatter(view_base[:, 0], view_base[:, 1], s=4, c="0.55", label="stored views")
    for q in payload["queries"]:
        ax.scatter(q["camera"][0], q["camera"][1], s=18, c=colour[cls(q["room"], q["answer_room"])])
    for w in payload["walks"]:
        xy = np.array([f["camera"][:2] for f in w["frames"]])
        ax.plot(xy[:, 0], xy[:, 1], lw=0.8, c="0.3")
        for f in w["frames"]:
            ax.scatter(f["camera"][0], f["camera"][1], s=10, marker="s", c=colour[cls(f["room"], f["sequence_room"])])
    for k, c in colour.items():
        ax.scatter([], [], c=c, label=f"answer in the {k}")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    s = payload["single"]
    ax.set_title(f"twin rooms {payload['twin_rooms']}: single frames own {s['own_room']:.2f} / twin "
                 f"{s['twin_room']:.2f}; squares: walks, the sequence filter's answer", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
