"""Loop closure: the memory's stored poses corrected by the floor its views share.

A memory's poses come from wheel odometry, which drifts: a calibration error
of the track width of 0.6 % turns every turn a little too far, and after tens
of metres two visits of one place are stored a metre apart. The floor check
of :class:`~visnav.memory.experience.VisualExperience` places a query through
those stored poses, so drift makes it drop true floor registrations (they
disagree with each other) and trust placements that are wrong.

Where two views taken at different times see the same floor, their
bird's-eye registration (:mod:`visnav.vision.birdseye`) measures the relative
pose of their cameras in metres. Odometry between consecutive views and
these measurements form a *pose graph* (Lu & Milios, "Globally consistent
range scan alignment for environment mapping", Autonomous Robots 4, 1997;
Grisetti, Kuemmerle, Stachniss & Burgard, "A tutorial on graph-based SLAM",
IEEE ITS Magazine 2010), whose maximum-likelihood poses minimise

    sum_edges || W_e (z_e - h_e(x_a, x_b)) ||^2,

``h_e`` the relative pose predicted by the two poses and ``W_e`` the
inverse standard deviations of the measurement. It is solved here with
``scipy.optimize.least_squares`` (sparse trust region, Huber loss so that a
false registration pulls the graph less; Agarwal, Tipaldi, Spinello,
Stachniss & Burgard, "Robust map optimization using dynamic covariance
scaling", ICRA 2013, motivate robust kernels for the same reason).

Loops are closed place by place in the order the views were stored (as a
robot would do it online), so each new view is searched for and checked
against poses that earlier closures already corrected:

1. candidates: earlier views at least ``min_place_gap`` places back whose
   current camera pose lies within ``search_radius_m`` and
   ``max_heading_deg`` of the new view's (floors overlap only then);
2. a candidate whose floor registers with ``min_inliers`` (and the
   matcher's correlation check) and agrees with the current poses within
   ``gate_m`` and ``gate_deg`` becomes a loop-closure edge (a floor that
   repeats registers metres from where the views are, and is rejected here);
3. after each place with new edges the graph is solved again; while the
   worst loop-closure edge's whitened residual stays above ``reject_sigma``
   (no poses can satisfy it together with the others), it is dropped and
   the graph solved once more.

Frames: poses ``(x, y, theta)`` of the base in the memory frame ``F``
(m, rad); a view's camera ground frame is its base pose composed with
``(camera_forward_m, 0, pan)`` (see ``VisualExperience.camera_ground_pose``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from visnav.errors import InvalidInputError
from visnav.geometry.pose import compose, inverse, relative, wrap_angle
from visnav.vision.birdseye import FloorMatcher

__all__ = ["PoseGraphConfig", "LoopClosureReport", "LoopCloser", "close_loops", "solve_pose_graph"]


@dataclass(frozen=True)
class PoseGraphConfig:
    """Search, acceptance and noise model of :func:`close_loops`.

    Odometry between consecutive views: standard deviation
    ``odom_sigma_m + odom_sigma_m_per_m * d`` in position and
    ``odom_sigma_rad + odom_sigma_rad_per_m * d + odom_sigma_rad_per_rad * |dtheta|``
    in heading, ``d`` the distance between them (m). The sim's encoders
    (track calibration error 0.6 %, slip 2 %) stay well inside these. A floor
    registration: ``floor_sigma_m`` and ``floor_sigma_rad`` (its RANSAC
    threshold is 3 cm; the views' top views are 1 cm per pixel).
    """

    search_radius_m: float = 2.0
    max_heading_deg: float = 60.0
    candidates_per_view: int = 6
    min_place_gap: int = 2
    min_inliers: int = 40
    gate_m: float = 1.0
    gate_deg: float = 15.0
    odom_sigma_m: float = 0.01
    odom_sigma_m_per_m: float = 0.04
    odom_sigma_rad: float = 0.005
    odom_sigma_rad_per_m: float = 0.01
    odom_sigma_rad_per_rad: float = 0.02
    floor_sigma_m: float = 0.03
    floor_sigma_rad: float = 0.01
    robust_scale: float = 3.0
    reject_sigma: float = 6.0
    #: an accepted closure whose two bases lie within this distance (m, corrected poses) also becomes a
    #: traversable graph edge (kind "loop"): the views share floor, so the robot can drive between them,
    #: and the planner finds the way back to a place without retracing the whole exploration; 0: none
    loop_edge_max_m: float = 1.0

    def validate(self) -> None:
        if self.search_radius_m <= 0 or self.gate_m <= 0 or self.candidates_per_view < 1:
            raise InvalidInputError("search_radius_m, gate_m and candidates_per_view must be positive")
        if min(self.odom_sigma_m, self.odom_sigma_rad, self.floor_sigma_m, self.floor_sigma_rad) <= 0:
            raise InvalidInputError("the noise model's standard deviations must be positive")
        if self.min_inliers < 3 or self.min_place_gap < 1:
            raise InvalidInputError("min_inliers must be >= 3 and min_place_gap >= 1")


@dataclass
class LoopClosureReport:
    """What :func:`close_loops` did: registrations tried, loop-closure edges
    accepted, gated out (too far from the current poses) and rejected after
    solving, the largest correction of a stored position (m) and heading
    (rad), and the wall time (s)."""

    tried: int = 0
    registered: int = 0
    accepted: int = 0
    gated: int = 0
    rejected: int = 0
    max_shift_m: float = 0.0
    max_turn_rad: float = 0.0
    wall_time_s: float = 0.0
    #: traversable edges the closures added to the graph (PoseGraphConfig.loop_edge_max_m)
    loop_edges: int = 0
    closures: list = field(default_factory=list)  # (query view, reference view, inliers)

    def to_dict(self) -> dict:
        """The counts and corrections (JSON-ready; the closures' list stays out)."""
        return {k: v for k, v in self.__dict__.items() if k != "closures"}


# ----------------------------------------------------------------- SE(2), vectorised over rows
def _compose_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack([a[:, 0] + c * b[:, 0] - s * b[:, 1], a[:, 1] + s * b[:, 0] + c * b[:, 1], a[:, 2] + b[:, 2]], 1)


def _inverse_rows(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack([-c * a[:, 0] - s * a[:, 1], s * a[:, 0] - c * a[:, 1], -a[:, 2]], 1)


def _predict(x: np.ndarray, ia, ib, ca, cb) -> np.ndarray:
    """Frame ``b ∘ cb`` in frame ``a ∘ ca`` for every edge (E, 3)."""
    return _compose_rows(_inverse_rows(_compose_rows(x[ia], ca)), _compose_rows(x[ib], cb))


def _whitened(x, edges) -> np.ndarray:
    ia, ib, ca, cb, z, w = edges
    d = _predict(x, ia, ib, ca, cb) - z
    d[:, 2] = wrap_angle(d[:, 2])
    return d * w


def solve_pose_graph(x0: np.ndarray, edges: tuple, fixed: int = 0, robust_scale: float = 3.0,
                     loss: str = "huber") -> np.ndarray:
    """Poses minimising the whitened edge residuals (module docstring).

    x0 (N, 3): initial poses; ``edges`` = (ia (E,), ib (E,), ca (E, 3),
    cb (E, 3), z (E, 3), w (E, 3)): edge e measures frame ``x[ib] ∘ cb`` in
    frame ``x[ia] ∘ ca`` as ``z`` with inverse standard deviations ``w``;
    node ``fixed`` keeps its pose (the gauge). Returns (N, 3).
    """
    from scipy.optimize import least_squares  # noqa: PLC0415
    from scipy.sparse import lil_matrix  # noqa: PLC0415

    n = len(x0)
    free = np.array([i for i in range(n) if i != fixed])
    col = -np.ones(n, int)
    col[free] = np.arange(len(free))
    ia, ib = edges[0], edges[1]
    if len(free) == 0 or len(ia) == 0:
        return np.array(x0, float)
    sparsity = lil_matrix((3 * len(ia), 3 * len(free)), dtype=int)
    for e, (a, b) in enumerate(zip(ia, ib)):
        for node in (a, b):
            if col[node] >= 0:
                sparsity[3 * e:3 * e + 3, 3 * col[node]:3 * col[node] + 3] = 1
    base = np.array(x0, float)

    def fun(v):
        x = base.copy()
        x[free] = v.reshape(-1, 3)
        return _whitened(x, edges).ravel()

    sol = least_squares(fun, base[free].ravel(), jac_sparsity=sparsity, loss=loss, f_scale=robust_scale,
                        method="trf", x_scale="jac", max_nfev=200)
    out = base.copy()
    out[free] = sol.x.reshape(-1, 3)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def _odometry_edges(odo: np.ndarray, cfg: PoseGraphConfig) -> tuple:
    n = len(odo)
    ia, ib = np.arange(n - 1), np.arange(1, n)
    z = np.array([compose(inverse(odo[i]), odo[i + 1]) for i in range(n - 1)]).reshape(-1, 3)
    d = np.hypot(z[:, 0], z[:, 1])
    s_xy = cfg.odom_sigma_m + cfg.odom_sigma_m_per_m * d
    s_th = cfg.odom_sigma_rad + cfg.odom_sigma_rad_per_m * d + cfg.odom_sigma_rad_per_rad * np.abs(wrap_angle(z[:, 2]))
    w = np.stack([1 / s_xy, 1 / s_xy, 1 / s_th], 1)
    zero = np.zeros((n - 1, 3))
    return ia, ib, zero, zero, z, w


def _stack(*parts: tuple) -> tuple:
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(6))


def close_loops(exp, config: PoseGraphConfig | None = None, *, write: bool = True, progress=None):
    """Correct the stored poses of ``exp`` (a
    :class:`~visnav.memory.experience.VisualExperience` that knows its
    camera's height and tilt) by the floor its views share; see the module
    docstring. Views are taken in the order of their timestamps, and their
    ``place`` numbers must grow in that order (as the explorer and the teach
    route store them). With ``write`` the corrected poses replace the stored ones in
    one transaction (the odometry poses are kept with each view, see
    ``VisualExperience.set_poses``). Returns the corrected poses ``{view id:
    (3,)}`` and a :class:`LoopClosureReport`.
    """
    return LoopCloser(exp, config, progress=progress).finish(write=write)


class LoopCloser:
    """:func:`close_loops` as the views arrive: each :meth:`update` takes
    the places stored since the last one (the explorer calls it after each
    place, so that its map can follow the corrected poses), and
    :meth:`finish` writes the result. The poses it gives are those
    :func:`close_loops` would give on the memory as it is at that moment."""

    def __init__(self, exp, config: PoseGraphConfig | None = None, *, progress=None):
        self.cfg = config or PoseGraphConfig()
        self.cfg.validate()
        if exp.camera_height_m is None:
            raise InvalidInputError("loop closure needs the memory's camera height and tilt")
        self.exp, self.progress = exp, progress
        self.rep = LoopClosureReport()
        self.matcher = FloorMatcher(exp.birdseye(), max_references=exp.config.floor_cache_views)
        self.ids: list[int] = []
        self.odo = np.zeros((0, 3))
        self.cam_off = np.zeros((0, 3))
        self.place = np.zeros(0, int)
        self.x = np.zeros((0, 3))
        self.closures: list[tuple] = []  # (ia=query, ib=reference, inliers, z)
        self.done = 0  # views [0, done) have been processed
        self.wall_time_s = 0.0

    def _take_new_views(self) -> None:
        exp = self.exp
        ids = sorted(exp.view_ids, key=lambda v: (exp.info(v)["timestamp_s"], v))
        if ids[:len(self.ids)] != self.ids:
            raise InvalidInputError("loop closure follows a memory that only grows; views were removed or inserted")
        new = ids[len(self.ids):]
        if not new:
            return
        self.ids = ids
        odo = np.array([exp.odometry_pose(v) for v in new], float).reshape(-1, 3)
        self.odo = np.vstack([self.odo, odo])
        self.cam_off = np.vstack([self.cam_off, [[exp.camera_forward_m, 0.0, float(exp.info(v)["pan_rad"])] for v in new]])
        self.place = np.concatenate([self.place, [int(exp.info(v)["place"]) for v in new]]).astype(int)
        self.x = np.vstack([self.x, odo])

    def update(self) -> dict[int, np.ndarray]:
        """Process the places stored since the last call; returns the
        corrected poses of every view so far ``{view id: (3,)}`` (frame F)."""
        t0 = time.perf_counter()
        self._take_new_views()
        cfg, rep, x, odo, place, cam_off = self.cfg, self.rep, self.x, self.odo, self.place, self.cam_off
        if len(self.ids) >= 2:
            odom_edges = _odometry_edges(odo, cfg)
            max_head = math.radians(cfg.max_heading_deg)
            gate_rad = math.radians(cfg.gate_deg)
            todo = sorted(set(place[self.done:].tolist()))
            for p in todo:
                members = np.flatnonzero(place == p)
                if self.done:  # carry the corrections of earlier places forward along the odometry
                    for k in range(self.done, members.max() + 1):
                        x[k] = compose(x[k - 1], compose(inverse(odo[k - 1]), odo[k]))
                new = 0
                cams = _compose_rows(x, cam_off)
                for j in members:
                    older = np.flatnonzero(place <= p - cfg.min_place_gap)
                    if len(older) == 0:
                        continue
                    dist = np.hypot(*(cams[older, :2] - cams[j, :2]).T)
                    turn = np.abs(wrap_angle(cams[older, 2] - cams[j, 2]))
                    near = older[(dist < cfg.search_radius_m) & (turn < max_head)]
                    near = near[np.argsort(np.hypot(*(cams[near, :2] - cams[j, :2]).T))][: cfg.candidates_per_view]
                    image_j = self.exp.view(self.ids[j]).image if len(near) else None
                    for i in near:
                        rep.tried += 1
                        vi = self.ids[int(i)]
                        reg = self.matcher.register(vi, lambda vi=vi: self.exp.view(vi).image, image_j)
                        if not reg.ok or reg.inliers < cfg.min_inliers:
                            continue
                        rep.registered += 1
                        pred = relative(cams[j], cams[i])  # reference camera in the query camera's ground frame
                        if (math.hypot(*(pred[:2] - reg.pose[:2])) > cfg.gate_m
                                or abs(wrap_angle(pred[2] - reg.pose[2])) > gate_rad):
                            rep.gated += 1
                            continue
                        self.closures.append((int(j), int(i), reg.inliers, np.asarray(reg.pose, float)))
                        new += 1
                self.done = int(members.max()) + 1
                if new:
                    x[:self.done], self.closures, dropped = _solve_rejecting(x[:self.done], odom_edges, self.closures,
                                                                             cam_off, cfg)
                    rep.rejected += dropped
                    if self.progress is not None:
                        self.progress(f"loop closure: place {p}, {len(self.closures)} floor edges")
        self.done = len(self.ids)
        self.wall_time_s += time.perf_counter() - t0
        return {v: x[k].copy() for k, v in enumerate(self.ids)}

    def finish(self, *, write: bool = True) -> tuple[dict[int, np.ndarray], LoopClosureReport]:
        """:meth:`update`, then the report; with ``write`` the corrected poses
        are stored (``VisualExperience.set_poses``) and the loop edges added."""
        poses = self.update()
        rep = self.rep
        if len(self.ids) < 2:
            rep.wall_time_s = self.wall_time_s
            return poses, rep
        x, odo = self.x, self.odo
        rep.accepted = len(self.closures)
        rep.closures = [(self.ids[j], self.ids[i], n) for j, i, n, _ in self.closures]
        shift = np.hypot(*(x[:, :2] - odo[:, :2]).T)
        rep.max_shift_m = float(shift.max())
        rep.max_turn_rad = float(np.abs(wrap_angle(x[:, 2] - odo[:, 2])).max())
        t0 = time.perf_counter()
        if write:
            self.exp.set_poses(poses, source="loop closure")
            rep.loop_edges = _add_loop_edges(self.exp, poses, rep.closures, self.cfg.loop_edge_max_m)
        rep.wall_time_s = self.wall_time_s + time.perf_counter() - t0
        return poses, rep


def _add_loop_edges(exp, poses: dict, closures: list, max_m: float) -> int:
    """Traversable edges (kind ``"loop"``) between the views of accepted
    closures whose bases lie within ``max_m`` of each other in the corrected
    poses ``{view id: (3,)}``, where the graph has no edge between them yet;
    the relative pose is the corrected poses'. Returns how many were added."""
    added = 0
    if max_m <= 0:
        return added
    for q, r, inliers in closures:
        rel = compose(inverse(poses[q]), poses[r])
        if math.hypot(rel[0], rel[1]) > max_m or exp.graph.has_edge(q, r):
            continue
        exp.add_edge(q, r, rel, kind="loop", info={"source": "floor registration", "inliers": int(inliers)})
        added += 1
    return added


def _solve_rejecting(x0: np.ndarray, odom_edges: tuple, closures: list, cam_off: np.ndarray,
                     cfg: PoseGraphConfig) -> tuple[np.ndarray, list, int]:
    """Solve the graph of the first ``len(x0)`` nodes; while the worst
    loop-closure edge's whitened residual exceeds ``reject_sigma``, drop it
    and solve again (one at a time: one false edge inflates the residuals of
    the true ones near it). Returns the poses, the edges kept and how many
    were dropped."""
    n, dropped = len(x0), 0
    while True:
        x = solve_pose_graph(x0, _graph(odom_edges, closures, cam_off, cfg, n), 0, cfg.robust_scale)
        if not closures:
            return x, closures, dropped
        r = np.linalg.norm(_whitened(x, _graph([], closures, cam_off, cfg, n)), axis=1)
        worst = int(np.argmax(r))
        if r[worst] <= cfg.reject_sigma:
            return x, closures, dropped
        closures = closures[:worst] + closures[worst + 1:]
        dropped += 1


def _graph(odom_edges: tuple, closures: list, cam_off: np.ndarray, cfg: PoseGraphConfig, n: int) -> tuple:
    """Odometry edges among the first ``n`` nodes (none for ``[]``) and the loop-closure edges."""
    if len(odom_edges):
        ia, ib, ca, cb, z, w = odom_edges
        m = ib < n
        odom = (ia[m], ib[m], ca[m], cb[m], z[m], w[m])
    else:
        odom = (np.zeros(0, int), np.zeros(0, int), *(np.zeros((0, 3)) for _ in range(4)))
    if not closures:
        return odom
    j = np.array([c[0] for c in closures])
    i = np.array([c[1] for c in closures])
    zc = np.array([c[3] for c in closures])
    wc = np.tile([1 / cfg.floor_sigma_m, 1 / cfg.floor_sigma_m, 1 / cfg.floor_sigma_rad], (len(closures), 1))
    return _stack(odom, (j, i, cam_off[j], cam_off[i], zc, wc))
