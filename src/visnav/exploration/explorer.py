"""Image-based exploration (Ch. 3): go to the horizons the camera infers.

The loop (Sect. 3.3) as :func:`explore` runs it on any :class:`~visnav.robot.Robot`:

1. Look around: the head turns to ``pans_deg``; each image is segmented
   into floor (geometric context or template), and its free-space boundary
   enters the :class:`~visnav.exploration.grid.ExplorationMap` through the
   camera's height and tilt (eqs. 3.2-3.3).
2. Store the views of this place in the visual experience (front, rear and
   side views with the odometry pose), join them to the previous place's
   views with edges whose relative pose is measured from matched floor
   features (metric, from the camera height) and checked against odometry.
3. Horizons are the clusters of map cells that are seen free and touch
   unseen ones. Each gets a goal cell that the robot can reach with
   ``clearance_m``; the next goal is the nearest by path length
   (``nearest``, the thesis) or the one with the most unseen floor around it
   per metre of path (``information-gain``, its Sect. 3.5 future work).
   When no horizon has such a path, two fallbacks keep the run going: a
   robot stranded in a tight spot leaves it through cells with its own
   margin (``escape_radius_m``), and with ``tight_passages`` the whole plan
   is made again with that margin (a doorway that stray obstacle cells
   narrowed in the map).
4. Drive there along the planned path (minimum-cost path on the map,
   ``skimage.graph.MCP_Geometric``), watching the sonar and the bumper: an
   echo closer than ``sonar_stop_m`` or a bump ends the leg, the robot backs
   up ``backoff_m``, marks the obstacle and looks again.
5. A horizon that cannot be reached (no path, a leg that makes no progress,
   repeated obstacles) is blacklisted around its goal; the run ends when no
   horizon remains or at ``max_sim_time_s`` -- it never spins in place. The
   map is ``map.size_m`` square around the start at first and grows by
   ``map_grow_m`` on a side the robot comes near (with ``map_grow_m = 0``
   the run ends near the edge instead, and floor seen past it is left out).
6. Close the loops: views of one place stored on different visits register
   on their shared floor, and a pose graph over odometry and those
   registrations corrects the stored poses
   (:func:`~visnav.memory.posegraph.close_loops`), so that the memory's
   poses agree across visits (odometry had drifted by up to 1.5-3 m).

With ``online_correction`` the loops are closed while exploring
(:class:`~visnav.memory.posegraph.LoopCloser` after every stored place) and
the map is kept in the corrected frame: every floor boundary and obstacle
mark is kept with the stored view it was seen nearest to, and when a
correction moves a stored view by more than ``rebuild_shift_m`` the share
of each view that moved is taken out of the map and put in again where the
view is now; the robot's pose on the map is the correction of its
latest stored view applied to its odometry. On a floor of many rooms the
odometry alone drifted by metres over half an hour (its heading by 15
degrees), and rooms came to overlap in the map and hid each other's
horizons.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from visnav.control.avoid import drive_checked
from visnav.control.follow import FollowerGains, advance, follow_command, heading_error
from visnav.errors import InvalidInputError
from visnav.exploration.grid import FREE, UNKNOWN, ExplorationMap, MapConfig
from visnav.geometry.pose import compose, inverse
from visnav.localization import Localizer
from visnav.memory.experience import FloorMap, VisualExperience
from visnav.memory.posegraph import LoopCloser, PoseGraphConfig, close_loops
from visnav.robot import Robot
from visnav.vision.floor import floor_boundary

__all__ = ["ExplorerConfig", "ExplorationResult", "explore", "STRATEGIES"]

STRATEGIES = ("nearest", "information-gain")


@dataclass(frozen=True)
class ExplorerConfig:
    """Parameters of the exploration loop (speeds within the thesis's 0.3 m/s).

    ``clearance_m``: least distance of a planned path from mapped obstacles
    (the chassis's ``body_radius_m`` plus 11 cm for odometry and map error;
    paths still keep to the middle of free space through their cost);
    ``sonar_stop_m``: least free run of the chassis, by the sonar ring, along
    its heading and toward the next waypoint (a corridor ``body_radius_m +
    corridor_margin_m`` either side); ``reverse_stop_m``: backing off stops
    where the rear sonars see less than this; ``guard_*``: the camera guard,
    a floor strip ahead that must stay floor while the path runs through it.

    ``failed_horizon_retries``: when no horizon is left but some were given
    up after failed legs, those whose frontier still has at least
    ``retry_min_frontier_cells`` cells (a wide stretch of unknown floor, not
    a sliver beside furniture) are tried again, this many times (the map has
    grown since, and the robot stands elsewhere) before the loop stops.

    ``waystation_spacing_m``: along a leg, every this much driving the robot
    stops and stores a front and a rear view (as the teach route does), so
    that the memory holds views between the look-around places, which lie
    up to ``max_leg_m`` apart; none within ``waystation_min_gap_m`` of a
    stored place or of the leg's goal (0 disables waystations).

    ``loop_closure``: when the run ends, the stored poses are corrected by
    the floor that views of different visits share
    (:func:`~visnav.memory.posegraph.close_loops`); None keeps the
    odometry's poses.
    """

    strategy: str = "nearest"
    pans_deg: tuple[float, ...] = (0.0, 60.0, 120.0, 180.0, -120.0, -60.0)
    clearance_m: float = 0.28
    #: the waypoint follower of a leg (visnav.control.follow): turn on the spot above 30 deg, slow down
    #: over the last few decimetres
    follow: FollowerGains = field(default_factory=FollowerGains)
    turn_speed_rad_s: float = 0.8
    lookahead_m: float = 0.3
    goal_tolerance_m: float = 0.12
    sonar_stop_m: float = 0.32
    corridor_margin_m: float = 0.03
    reverse_stop_m: float = 0.1
    backoff_m: float = 0.25
    max_leg_m: float = 2.0
    leg_timeout_s: float = 60.0
    blacklist_radius_m: float = 0.35
    min_frontier_cells: int = 6
    gain_radius_m: float = 1.5
    max_sim_time_s: float = 900.0
    max_failures_in_row: int = 25
    failed_horizon_retries: int = 1
    retry_min_frontier_cells: int = 20
    recheck_every_s: float = 0.5
    min_floor_m2: float = 2.0
    guard_ahead_m: tuple[float, float] = (0.55, 0.95)
    guard_half_width_m: float = 0.25
    guard_max_blocked: float = 0.25
    waystation_spacing_m: float = 0.6
    waystation_min_gap_m: float = 0.35
    #: the map (``map.size_m`` square around the start at first) grows by this much on a side when the robot comes
    #: within ``map_edge_m + max_leg_m`` of that edge; 0 keeps its size, and the run ends when the robot comes
    #: within ``map_edge_m`` of the edge
    map_grow_m: float = 10.0
    map_edge_m: float = 3.5
    map: MapConfig = field(default_factory=MapConfig)
    loop_closure: PoseGraphConfig | None = field(default_factory=PoseGraphConfig)
    #: close the loops while exploring and keep the map in the corrected frame (module docs); needs loop_closure
    online_correction: bool = False
    #: the map is built again when a correction moves a stored view's base by more than this (m; a heading change
    #: counts as the shift it gives 1 m away)
    rebuild_shift_m: float = 0.05
    #: a horizon is given up (until the retries of ``failed_horizon_retries``) after this many failed legs toward
    #: it: a leg stopped by an obstacle metres before its goal says little about the goal, and on a floor of many
    #: rooms the way to the far horizons is long (the map has the obstacle, the next plan goes round it)
    failures_to_give_up: int = 1
    #: a horizon's goal is the traversable cell nearest to it; when that cell lies in a patch of floor the robot
    #: cannot reach (floor seen through a doorway, cut off by unknown cells), take the nearest cell the robot can
    #: reach instead (within the same 0.6 m of the horizon) rather than leave it out (off: left out, as before)
    reachable_goals: bool = False
    #: when no horizon has a path from where the robot stands and it stands off the floor it fits on, or on a
    #: pocket of it smaller than a disc of this radius (a tight spot between furniture that a sonar stop backed
    #: it into), it may leave through free cells within this distance that are at least ``body_radius_m +
    #: corridor_margin_m`` from obstacles (the chassis's own margin, as the map check while driving has it), not
    #: only through the 0.35 m around it; 0: only those 0.35 m, and the run ends there
    escape_radius_m: float = 1.5
    #: when no horizon has a path at ``clearance_m`` (and none through the escape above), plan once more with the
    #: chassis's own margin (``body_radius_m + corridor_margin_m``) as the least clearance, everywhere: a doorway
    #: that stray obstacle cells narrowed in the map (where the camera saw the door's posts against the floor
    #: beyond) opens again; the leg is then checked against that margin. Off by default: in a furnished room it
    #: would also take the robot between chairs, under seats the floor boundary does not show
    tight_passages: bool = False
    #: horizons from whose goal a turn all the way round could see less than this much unknown floor
    #: (``ExplorationMap.visible_unknown_m2``; m2) are left out: slivers behind furniture and in corners that
    #: would keep the robot going back and forth across a room it has seen (0: every horizon counts)
    min_visible_unknown_m2: float = 0.0
    #: a leg cut short by ``max_leg_m`` on its way to a horizon ends without a look-around where a turn all the
    #: way round could see less than this much unknown floor (``ExplorationMap.visible_unknown_m2``; m2; 0:
    #: always look around)
    transit_unknown_m2: float = 0.0
    #: along a leg, keep the wheels turning from one command to the next (``Robot.drive(..., stop=False)``)
    #: instead of braking after each: a third less time per metre, and far less wheel slip (measured in the
    #: simulation: 0.4 deg of heading error over a 250 deg arc, 13 deg when braking after every 0.2 s command)
    continuous_drive: bool = False

    def validate(self) -> None:
        if self.loop_closure is not None:
            self.loop_closure.validate()
        if self.strategy not in STRATEGIES:
            raise InvalidInputError(f"unknown strategy {self.strategy!r}; choose one of {', '.join(STRATEGIES)}")
        if not 0 < self.follow.cruise_speed_m_s <= 0.3:
            raise InvalidInputError(f"cruise speed must be in (0, 0.3] m/s, got {self.follow.cruise_speed_m_s}")
        if self.waystation_spacing_m < 0 or self.waystation_min_gap_m < 0:
            raise InvalidInputError("waystation spacing and gap must be >= 0 m")
        if self.failures_to_give_up < 1:
            raise InvalidInputError(f"failures_to_give_up must be >= 1, got {self.failures_to_give_up}")
        if self.escape_radius_m < 0:
            raise InvalidInputError(f"escape_radius_m must be >= 0, got {self.escape_radius_m}")
        if self.transit_unknown_m2 < 0 or self.map_grow_m < 0 or self.min_visible_unknown_m2 < 0:
            raise InvalidInputError(f"transit_unknown_m2, min_visible_unknown_m2 and map_grow_m must be >= 0, got "
                                    f"{self.transit_unknown_m2}, {self.min_visible_unknown_m2}, {self.map_grow_m}")


@dataclass
class ExplorationResult:
    """What the explorer did, in its own frame F (no ground truth here)."""

    reason: str
    places: int = 0
    views: int = 0
    path_length_m: float = 0.0
    bumps: int = 0
    sonar_stops: int = 0
    guard_stops: int = 0
    path_blocked: int = 0
    waystations: int = 0
    blacklisted: int = 0
    horizon_retries: int = 0  # horizons tried again after being given up (see failed_horizon_retries)
    escapes: int = 0  # plans out of a tight spot through the chassis's own margin (see escape_radius_m)
    tight_passages: int = 0  # plans with the chassis's own margin as the least clearance (see tight_passages)
    legs: int = 0
    failed_legs: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    odometry_track: list = field(default_factory=list)
    place_poses: list = field(default_factory=list)
    horizons_at_places: list = field(default_factory=list)
    edge_checks: list = field(default_factory=list)
    segment_ms: float = 0.0
    loop_closure: dict = field(default_factory=dict)  # LoopClosureReport.to_dict() when loop closure ran
    map_corrections: int = 0  # times the map was moved to newly corrected poses (online_correction)
    views_moved_on_map: int = 0  # stored views whose share of the map was moved, over all corrections
    map_extent_m: list = field(default_factory=list)  # the map's size (x, y) at the end, m (it grows, map_grow_m)
    #: every leg: robot time at its start (s), goal (x, y; frame F), planned path (m), expected gain (m2),
    #: horizon cells, outcome ("reached", "leg-length", "obstacle", "blocked", "timeout") and distance moved (m)
    legs_log: list = field(default_factory=list)
    #: where the robot's time went (s): looking around at places, stopping at waystations, the rest is legs
    look_around_s: float = 0.0
    looks_skipped: int = 0  # look-arounds left out on the way through mapped floor (transit_unknown_m2)
    waystation_s: float = 0.0
    #: when no horizon was left to go to: the horizons there still were (centre or goal, x, y in frame F; cells)
    #: and why each was left out
    horizons_left: list = field(default_factory=list)
    #: where the robot stood when no horizon was left (frame F, corrected) and whether it was stranded there
    end: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("odometry_track",)}


def _facing(pan_deg: float) -> str:
    a = abs(((pan_deg + 180.0) % 360.0) - 180.0)
    return "front" if a < 1.0 else "rear" if a > 179.0 else "side"


class _Explorer:
    def __init__(self, robot: Robot, experience: VisualExperience, segment, cfg: ExplorerConfig, say):
        self.robot, self.exp, self.segment, self.cfg, self.say = robot, experience, segment, cfg, say
        self.map = ExplorationMap(cfg.map)
        self.mount = robot.camera_mount
        self.body_radius_m = robot.spec.body_radius_m
        self.K = robot.intrinsics.K
        self.blacklist: list[np.ndarray] = []  # horizons reached that stayed horizons
        self._left_out: list[dict] = []  # the horizons the last choice of targets left out, and why
        self.failed_goals: list[np.ndarray] = []  # horizons given up after a failed leg (retried, see config)
        self._goal_failures: list[list] = []  # [goal xy (frame F), failed legs toward it]
        self.res = ExplorationResult(reason="running")
        self.place = 0
        self.prev_views: dict[float, int] = {}
        self._track_mark = 0  # where the odometry track of the current leg between places starts
        self.seg_time = 0.0
        self.seg_count = 0
        self.t_start = robot.time()
        self.guard = self._guard_region()
        self._clear_cache = None  # the map's obstacle clearance, recomputed when the map changes
        self._path_need = cfg.clearance_m - 0.05  # least map clearance along the leg being driven (_path_clear)
        self._since_view_m = 0.0  # driven since views were last stored
        self._localizer: Localizer | None = None  # measures an edge by the floor its two views share
        # online correction (module docs): the loop closer, the correction C of frame F into the map's frame M
        # (pose_M = C o pose_F), what the map was built from and the correction each stored view's share used
        self._closer = None
        if cfg.online_correction and cfg.loop_closure is not None and experience is not None \
                and experience.camera_height_m is not None:
            self._closer = LoopCloser(experience, cfg.loop_closure)
        self._C = np.zeros(3)
        self._seen: dict[int, list] = {}  # anchor view -> its observations (kind, data in frame F)
        self._pending: list[tuple] = []  # observations since the last stored place
        self._used: dict[int, np.ndarray] = {}  # anchor view -> the correction its share of the map was built with

    # ------------------------------------------------------------ frames
    def _pose(self) -> np.ndarray:
        """The base's pose on the map: its odometry, corrected (online correction) or as it is."""
        odo = self.robot.odometry()
        return odo if self._closer is None else compose(self._C, odo)

    @staticmethod
    def _points(C: np.ndarray | None, pts) -> np.ndarray:
        """Points (N, 2) of frame F moved by the correction ``C`` (None: as they are)."""
        p = np.asarray(pts, float).reshape(-1, 2)
        if C is None:
            return p
        c, s = math.cos(C[2]), math.sin(C[2])
        return np.column_stack([C[0] + c * p[:, 0] - s * p[:, 1], C[1] + s * p[:, 0] + c * p[:, 1]])

    def _apply(self, C: np.ndarray | None, kind: str, data, weight: float = 1.0) -> None:
        """Put one observation (frame F) into the map through the correction
        ``C`` (None: the map is frame F itself; ``weight=-1``: take it back out)."""
        if kind == "view":
            pose, pan, cols, rows, h, tilt = data
            self.map.integrate_boundary(pose if C is None else compose(C, pose), pan, cols, rows, h, self.K,
                                        self.mount.height_m, tilt, self.mount.forward_m, weight)
        elif kind == "disc":
            self.map.mark_free_disc(self._points(C, data)[0], 0.2, weight)
        else:
            pts, w = data
            self.map.mark_obstacle(self._points(C, pts), w * weight)
        self._clear_cache = None

    def _observe(self, kind: str, data) -> None:
        """An observation (frame F) into the map now, and (online correction)
        remembered with the place it will belong to."""
        if self._closer is None:
            self._apply(None, kind, data)
            return
        self._pending.append((kind, data))
        self._apply(self._C, kind, data)

    def _correct(self, anchor: int) -> None:
        """After a place is stored: the observations since the last one belong
        to view ``anchor``; close the loops on the new views and take the
        correction of the latest. When a stored view's correction moved by
        more than ``rebuild_shift_m``, the map is corrected: the share of
        every view that moved by more than half that is taken out where it
        was put and put in where the view is now (the evidence is additive)."""
        self._seen.setdefault(anchor, []).extend(self._pending)
        self._pending = []
        self._used.setdefault(anchor, self._C.copy())
        poses = self._closer.update()
        corr = {v: compose(poses[v], inverse(self.exp.odometry_pose(v))) for v in self._used}
        self._C = corr[anchor]

        def shift(v):  # a heading change counts as the shift it gives 1 m away
            d = corr[v] - self._used[v]
            return float(np.hypot(d[0], d[1]) + abs(math.remainder(d[2], 2 * math.pi)))

        shifts = {v: shift(v) for v in self._used}
        if max(shifts.values()) <= self.cfg.rebuild_shift_m:
            return
        for v, d in shifts.items():
            if d > self.cfg.rebuild_shift_m / 2:
                for kind, data in self._seen[v]:
                    self._apply(self._used[v], kind, data, -1.0)
                    self._apply(corr[v], kind, data)
                self._used[v] = corr[v]
                self.res.views_moved_on_map += 1
        self.res.map_corrections += 1

    def _floor_localizer(self) -> Localizer:
        if self._localizer is None:
            self._localizer = Localizer(self.exp)
        return self._localizer

    def _guard_region(self) -> np.ndarray:
        """Pixels of the floor strip ahead of the robot (its width, ``guard_ahead_m`` from the camera)."""
        from visnav.geometry.ground import floor_points  # noqa: PLC0415

        w, h = self.robot.intrinsics.width, self.robot.intrinsics.height
        vv, uu = np.mgrid[0:h, 0:w]
        pts, ok = floor_points(np.column_stack([uu.ravel(), vv.ravel()]).astype(float), self.K, self.mount.height_m,
                               self.mount.tilt_rad)
        a, b = self.cfg.guard_ahead_m
        x = np.nan_to_num(pts[:, 0], nan=-1.0)
        y = np.nan_to_num(pts[:, 1], nan=99.0)
        g = ok & (x >= a) & (x <= b) & (np.abs(y) <= self.cfg.guard_half_width_m)
        return g.reshape(h, w)

    # ------------------------------------------------------------ sensing
    def _sense(self):
        """Capture, segment the floor and add the view to the map; returns (frame, floor mask)."""
        f = self.robot.capture()
        t = time.perf_counter()
        mask = self.segment(f.image)
        self.seg_time += time.perf_counter() - t
        self.seg_count += 1
        cols, rows = floor_boundary(mask, self.map.config.column_step)
        self._observe("view", (np.asarray(f.odom_pose, float), f.pan_rad, cols, rows, mask.shape[0], f.tilt_rad))
        return f, mask

    def look_around(self, store: bool) -> None:
        t0 = self.robot.time()
        self._look_around(store)
        self.res.look_around_s += self.robot.time() - t0

    def _look_around(self, store: bool) -> None:
        self._observe("disc", self.robot.odometry()[:2])
        tilt = self.mount.tilt_rad
        views: dict[float, tuple] = {}
        for pan in self.cfg.pans_deg:
            self.robot.set_pan_tilt(math.radians(pan), tilt)
            views[pan], _ = self._sense()
        self.robot.set_pan_tilt(0.0, tilt)
        if store:
            self._store(views)

    def _store(self, frames: dict) -> None:
        ids = {}
        for pan, f in frames.items():
            ids[pan] = self.exp.add_view(f.image, f.odom_pose, pan_rad=f.pan_rad, tilt_rad=f.tilt_rad,
                                         timestamp_s=f.timestamp_s, place=self.place, facing=_facing(pan))
        pans = list(frames)
        ring = list(zip(pans, pans[1:] + pans[:1])) if len(pans) > 2 else list(zip(pans, pans[1:]))
        for a, b in ring:  # turning on the spot joins neighbouring pans
            turn = abs(math.radians(((b - a + 180) % 360) - 180))
            self.exp.add_edge(ids[a], ids[b], [0.0, 0.0, 0.0], length_m=0.0, time_s=turn / self.cfg.turn_speed_rad_s,
                              kind="turn")
        via, driven = self._route_since_last_place()
        if self.prev_views:
            for pan, vid in ids.items():
                prev = self.prev_views.get(pan)
                if prev is None:
                    continue
                odo = compose(inverse(self.exp.info(prev)["odom_pose"]), self.exp.info(vid)["odom_pose"])
                # the route actually driven (frame F), so that navigation can follow it around obstacles
                info = {"source": "odometry", "via": via}
                if pan == 0.0:
                    # relative pose of the new front view from the floor it shares with the previous one
                    ground, n_in = self._floor_localizer().floor_relative_pose(prev, frames[pan].image)
                    if ground is not None:
                        # ground frame of the camera = base frame shifted by the camera's forward offset
                        cam_b = np.array([self.mount.forward_m, 0.0, 0.0])
                        meas = compose(compose(cam_b, inverse(ground)), inverse(cam_b))
                        info |= {"floor_inliers": n_in, "floor_pose": meas.tolist(),
                                 "floor_minus_odometry_m": float(np.hypot(*(meas[:2] - odo[:2])))}
                        self.res.edge_checks.append(info["floor_minus_odometry_m"])
                self.exp.add_edge(prev, vid, odo, kind="drive", info=info,
                                  length_m=max(driven, float(np.hypot(odo[0], odo[1]))))
        self.prev_views = ids
        self._since_view_m = 0.0
        if self._closer is not None:
            self._correct(next(iter(ids.values())))
        self.res.place_poses.append(self._pose().tolist())
        self.place += 1
        self.res.places = self.place
        self.res.views = len(self.exp)

    def _waystation_due(self, pose: np.ndarray, goal_xy: np.ndarray) -> bool:
        """Whether to stop here and store a front and a rear view (see
        ``waystation_spacing_m``): far enough driven, and not near a stored
        place or the leg's goal (frame F)."""
        cfg = self.cfg
        if cfg.waystation_spacing_m <= 0 or self._since_view_m < cfg.waystation_spacing_m:
            return False
        if np.linalg.norm(goal_xy - pose[:2]) < cfg.waystation_min_gap_m:
            return False
        placed = np.asarray(self.res.place_poses)[:, :2] if self.res.place_poses else np.zeros((0, 2))
        return not (len(placed) and np.linalg.norm(placed - pose[:2], axis=1).min() < cfg.waystation_min_gap_m)

    def _waystation(self) -> None:
        """Stop, store the front view and, with the head turned, the rear view."""
        t0 = self.robot.time()
        tilt = self.mount.tilt_rad
        self.robot.drive(0.0, 0.0, 0.1)
        front, _ = self._sense()
        self.robot.set_pan_tilt(math.pi, tilt)
        rear, _ = self._sense()
        self.robot.set_pan_tilt(0.0, tilt)
        self._store({0.0: front, 180.0: rear})
        self.res.waystations += 1
        self.res.waystation_s += self.robot.time() - t0

    def _route_since_last_place(self, spacing_m: float = 0.3) -> tuple[list, float]:
        """The odometry track driven since the previous place, thinned to a
        point every ``spacing_m`` (frame F, [[x, y], ...] without the ends),
        and its length (m)."""
        track = [p[:2] for p in self.res.odometry_track[self._track_mark:]]
        self._track_mark = len(self.res.odometry_track)
        via, driven, since = [], 0.0, 0.0
        for a, b in zip(track, track[1:]):
            step = float(math.hypot(b[0] - a[0], b[1] - a[1]))
            driven += step
            since += step
            if since >= spacing_m:
                via.append([float(b[0]), float(b[1])])
                since = 0.0
        return via[:-1] if via else via, driven

    # ------------------------------------------------------------ planning
    def _costs(self, least_clearance_m: float | None = None) -> np.ndarray:
        """Cost of driving over each cell (inf where the chassis does not fit:
        closer than ``least_clearance_m``, by default ``clearance_m``, to an
        obstacle, or 0.1 m to unknown floor)."""
        trav = self.map.traversable(self.cfg.clearance_m if least_clearance_m is None else least_clearance_m)
        # cells near obstacles cost more: paths keep to the middle of free space, away from overhangs
        # that the floor boundary cannot show (chair seats)
        clear = self.map.clearance()
        costs = np.where(trav, 1.0 + 2.0 * np.exp(-(clear - self.cfg.clearance_m) / 0.15), np.inf)
        return costs

    def _targets(self, costs: np.ndarray, start_rc, escape_m: float = 0.0):
        """The horizons to go to and the cost field that reaches them from
        ``start_rc``; ``escape_m`` > 0 lets a robot off the floor it fits on
        leave through cells with its own margin that far (``escape_radius_m``)."""
        from skimage.graph import MCP_Geometric  # noqa: PLC0415

        clusters = self.map.frontier_clusters(self.cfg.min_frontier_cells)
        if not clusters:
            return [], None
        trav = np.isfinite(costs)
        if not trav[start_rc] or escape_m > 0:
            # the robot stands in a tight spot: let it leave through its own free neighbourhood
            r0, c0 = start_rc
            res = self.map.config.resolution_m
            k = int(round(max(0.35, escape_m) / res))
            costs = costs.copy()
            patch = (slice(max(r0 - k, 0), r0 + k + 1), slice(max(c0 - k, 0), c0 + k + 1))
            st = self.map.state()[patch]
            rr, cc = np.mgrid[patch]
            near = np.hypot(rr - r0, cc - c0) * res
            way_out = (st == FREE) & (near <= 0.35)
            if escape_m > 0:
                clear = self._map_clearance()[patch]
                way_out |= (st == FREE) & (near <= escape_m) & (clear >= self.body_radius_m + self.cfg.corridor_margin_m)
            costs[patch] = np.where(np.isfinite(costs[patch]), costs[patch], np.where(way_out, 20.0, np.inf))
            costs[start_rc] = 20.0
            trav = np.isfinite(costs)
        mcp = MCP_Geometric(costs, fully_connected=True)
        cum, _ = mcp.find_costs([start_rc])
        res = self.map.config.resolution_m
        dist_to_trav, (ri, ci) = ndimage.distance_transform_edt(~trav, return_indices=True)
        unknown = self.map.state() == UNKNOWN
        kern = int(self.cfg.gain_radius_m / res)
        gain_map = None
        if self.cfg.strategy == "information-gain":
            yy, xx = np.mgrid[-kern:kern + 1, -kern:kern + 1]
            disc = (yy**2 + xx**2 <= kern * kern).astype(float)
            from scipy.signal import fftconvolve  # noqa: PLC0415

            gain_map = fftconvolve(unknown.astype(float), disc, mode="same")
        excluded = self.blacklist + self.failed_goals
        targets, self._left_out = [], []
        reach = None  # the cells the robot can reach, when a horizon's nearest floor is cut off (reachable_goals)
        near_m = 0.6  # a horizon farther than this from floor for its goal is left out

        def leave_out(cells, reason, xy=None):  # a horizon that is not a target, and why (legs.json)
            at = self.map.center([int(cells[:, 0].mean())], [int(cells[:, 1].mean())])[0] if xy is None else xy
            self._left_out.append({"xy": [float(v) for v in at], "cells": len(cells), "reason": reason})

        for cells in clusters:
            # goal: the traversable cell nearest to the cluster, preferring cluster cells near its centroid
            cen = cells.mean(axis=0)
            score = dist_to_trav[cells[:, 0], cells[:, 1]] + 0.25 * np.linalg.norm(cells - cen, axis=1)
            anchor = cells[np.argmin(score)]
            if dist_to_trav[anchor[0], anchor[1]] * res > near_m:
                leave_out(cells, f"{dist_to_trav[anchor[0], anchor[1]] * res:.2f} m from floor the robot fits on")
                continue
            g = (int(ri[anchor[0], anchor[1]]), int(ci[anchor[0], anchor[1]]))
            if not np.isfinite(cum[g]) or cum[g] > 1e8:
                g = None
                if self.cfg.reachable_goals:  # the horizon's cell nearest to floor the robot can reach
                    if reach is None:
                        reach = np.isfinite(cum) & (cum <= 1e8)
                        dist_to_reach, (rri, rci) = ndimage.distance_transform_edt(~reach, return_indices=True)
                        dist_to_reach *= res
                    k = int(np.argmin(dist_to_reach[cells[:, 0], cells[:, 1]] + 0.25 * res *
                                      np.linalg.norm(cells - cen, axis=1)))
                    if dist_to_reach[cells[k, 0], cells[k, 1]] <= near_m:
                        g = (int(rri[cells[k, 0], cells[k, 1]]), int(rci[cells[k, 0], cells[k, 1]]))
                if g is None:
                    leave_out(cells, "no path to it")
                    continue
            gxy = self.map.center([g[0]], [g[1]])[0]
            if any(np.linalg.norm(gxy - b) < self.cfg.blacklist_radius_m for b in excluded):
                leave_out(cells, "given up", gxy)
                continue
            path_m = float(cum[g]) * res
            if self.cfg.min_visible_unknown_m2 > 0:
                seen = self.map.visible_unknown_m2(gxy, self.map.config.max_range_m)
                if seen < self.cfg.min_visible_unknown_m2:
                    # a sliver of unknown (behind furniture, in a corner): going there would show next to nothing
                    leave_out(cells, f"{seen:.2f} m2 of unknown floor in view", gxy)
                    continue
            gain = float(gain_map[g]) * res * res if gain_map is not None else float(len(cells)) * res * res
            targets.append({"goal": g, "xy": gxy, "path_m": path_m, "gain_m2": gain, "cells": len(cells)})
        return targets, mcp

    def _stranded(self, costs: np.ndarray, start_rc) -> bool:
        """Whether the robot stands off the floor it fits on, or on a pocket
        of it smaller than a disc of ``escape_radius_m`` (cut off by the
        obstacles a sonar stop put in the map, or by the scatter of furniture
        legs around it)."""
        trav = np.isfinite(costs)
        if not trav[start_rc]:
            return True
        lab, _ = ndimage.label(trav, structure=np.ones((3, 3)))
        area = float((lab == lab[start_rc]).sum()) * self.map.config.resolution_m ** 2
        return area < math.pi * self.cfg.escape_radius_m ** 2

    def _count_failure(self, goal_xy) -> int:
        """One more failed leg toward the horizon goal at ``goal_xy`` (those
        within ``blacklist_radius_m`` count as one); returns its count."""
        for entry in self._goal_failures:
            if np.linalg.norm(entry[0] - goal_xy) < self.cfg.blacklist_radius_m:
                entry[1] += 1
                return entry[1]
        self._goal_failures.append([np.asarray(goal_xy, float), 1])
        return 1

    def _choose(self, targets):
        if self.cfg.strategy == "nearest":
            return min(targets, key=lambda t: t["path_m"])
        return max(targets, key=lambda t: t["gain_m2"] / (t["path_m"] + 1.0))

    # ------------------------------------------------------------ motion
    def _waypoints(self, mcp, goal) -> np.ndarray:
        path = np.array(mcp.traceback(goal))
        xy = self.map.center(path[:, 0], path[:, 1])
        # keep a point every 0.25 m (and the goal)
        keep = [0]
        acc = 0.0
        for i in range(1, len(xy)):
            acc += float(np.linalg.norm(xy[i] - xy[i - 1]))
            if acc >= 0.25:
                keep.append(i)
                acc = 0.0
        if keep[-1] != len(xy) - 1:
            keep.append(len(xy) - 1)
        return xy[keep]

    def _drive_path(self, wps: np.ndarray) -> str:
        """Follow waypoints by odometry; returns 'reached', 'leg-length', 'obstacle', 'blocked' or 'timeout'.
        The robot stands still when it returns."""
        if not self.cfg.continuous_drive:
            return self._follow(wps)
        try:
            return self._follow(wps)
        finally:
            self.robot.drive(0.0, 0.0, 0.0)  # the last command kept the wheels turning: brake

    def _follow(self, wps: np.ndarray) -> str:
        cfg = self.cfg
        keep = {"stop": False} if cfg.continuous_drive else {}
        vmax, wmax = self.robot.max_speed
        t0 = self.robot.time()
        k = 1 if len(wps) > 1 else 0
        driven = 0.0
        last = self._pose()
        next_check = self.robot.time() + cfg.recheck_every_s
        while True:
            pose = self._pose()
            if self.robot.time() - t0 > cfg.leg_timeout_s:
                return "timeout"
            k = advance(wps, k, pose[:2], cfg.lookahead_m)
            goal = wps[k]
            err = heading_error(pose, goal)
            if self.robot.time() >= next_check:
                # keep looking ahead while driving: a new obstacle on the rest of the path ends the leg
                next_check = self.robot.time() + cfg.recheck_every_s
                _, mask = self._sense()
                # the guard strip lies straight ahead: it tells about the path only where the path crosses it
                if self._path_through_guard(pose, wps[max(k - 1, 0):]) and self.guard.any() and (~mask[self.guard]).mean() > cfg.guard_max_blocked:
                    # something that is not floor stands in the strip the robot is about to drive over
                    # (it is at least guard_ahead_m away: stop, the map has it now, plan again)
                    self.res.guard_stops += 1
                    self.robot.drive(0.0, 0.0, 0.1)
                    return "blocked"
                if not self._path_clear(wps[k:]):
                    self.res.path_blocked += 1
                    return "blocked"
            dist_goal = float(np.linalg.norm(wps[-1] - pose[:2]))
            if dist_goal < cfg.goal_tolerance_m:
                return "reached"
            if driven >= cfg.max_leg_m:
                return "leg-length"
            v, omega, turning = follow_command(err, float(np.linalg.norm(goal - pose[:2])), cfg.follow, (vmax, wmax))
            if turning:
                rep = self.robot.drive(0.0, omega, 0.2, **keep)
            else:
                son = self.robot.sonar()
                # the free run of the chassis straight on and toward the waypoint, by the sonar ring
                ahead = min(self._clearance(son, 0.0), self._clearance(son, float(np.clip(err, -0.5, 0.5))))
                if ahead < cfg.sonar_stop_m:
                    self.res.sonar_stops += 1
                    if keep:  # still rolling on the last command
                        self.robot.drive(0.0, 0.0, 0.0)
                    self._obstacle_ahead(son, ahead)
                    return "obstacle"
                if math.isfinite(ahead):
                    v = min(v, max(0.05, 0.6 * (ahead - cfg.sonar_stop_m + 0.05)))
                if self._too_close(pose, v, omega):
                    # the map has an obstacle where the chassis is about to be (a chair's low base beside
                    # the path, below the sonars' beams): stop and plan again from here
                    self.res.path_blocked += 1
                    return "blocked"
                rep = self.robot.drive(v, omega, 0.2, **keep)
            now = self._pose()
            step = float(np.linalg.norm(now[:2] - last[:2]))
            driven += step
            self._since_view_m += step
            self.res.path_length_m += step
            last = now
            self.res.odometry_track.append(self.robot.odometry().tolist())
            if rep.bumped:
                self.res.bumps += 1
                self._obstacle_ahead(self.robot.sonar(), 0.0)
                return "obstacle"
            if not turning and self._waystation_due(now, wps[-1]):
                self._waystation()
                last = self._pose()

    def _too_close(self, pose: np.ndarray, v: float, omega: float, dt: float = 0.4) -> bool:
        """Whether the chassis, driving ``(v, omega)`` for ``dt`` from ``pose``
        (frame F), comes within ``body_radius_m + corridor_margin_m`` of an
        obstacle in the map, where it was not already (it may leave a tight spot)."""
        clear = self._map_clearance()
        th = pose[2] + omega * dt / 2
        nxt = pose[:2] + v * dt * np.array([math.cos(th), math.sin(th)])
        if not self.map.contains(np.array([pose[:2], nxt])).all():
            return True  # off the map nothing is known
        (r0, r1), (c0, c1) = self.map.cell(np.array([pose[:2], nxt]))
        need = self.body_radius_m + self.cfg.corridor_margin_m
        now, then = clear[r0, c0], clear[r1, c1]
        return bool(then < need and then < now)

    def _path_through_guard(self, pose: np.ndarray, wps: np.ndarray) -> bool:
        """Whether the rest of the path (waypoints (N, 2), frame F) runs through
        the floor strip the camera guard watches (``guard_ahead_m`` ahead of
        the camera, ``guard_half_width_m`` to each side)."""
        pts = [pose[:2]] + list(wps)
        dense = [a + (b - a) * s for a, b in zip(pts[:-1], pts[1:]) for s in np.linspace(0, 1, 8)]
        if not dense:
            return False
        d = np.asarray(dense) - pose[:2]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        x = c * d[:, 0] + s * d[:, 1] - self.mount.forward_m
        y = -s * d[:, 0] + c * d[:, 1]
        a, b = self.cfg.guard_ahead_m
        return bool(((x >= a) & (x <= b) & (np.abs(y) <= self.cfg.guard_half_width_m)).any())

    def _path_clear(self, wps: np.ndarray) -> bool:
        """No cell of the remaining path lies closer to an obstacle than the
        leg allows (5 cm less than the planning clearance, or the chassis's
        own margin on a way out of a tight spot)."""
        if len(wps) == 0:
            return True
        pts = [wps[0]]
        for a, b in zip(wps[:-1], wps[1:]):
            n = max(int(np.linalg.norm(b - a) / 0.05), 1)
            pts += [a + (b - a) * s for s in np.linspace(0, 1, n + 1)[1:]]
        r, c = self.map.cell(np.array(pts))
        return bool((self._map_clearance()[r, c] >= self._path_need).all())

    def _map_clearance(self) -> np.ndarray:
        """:meth:`ExplorationMap.clearance`, computed once per change of the map."""
        if self._clear_cache is None:
            self._clear_cache = self.map.clearance()
        return self._clear_cache

    def _clearance(self, reading, heading_rad: float) -> float:
        """Free distance (m) for the chassis driving along ``heading_rad``
        (base frame) by the sonar ring (:meth:`SonarReading.corridor_clearance`)."""
        return reading.corridor_clearance(self.body_radius_m, self.cfg.corridor_margin_m, heading_rad)

    def _obstacle_ahead(self, reading, ahead_m: float) -> None:
        """Sonar stop or bump (Sect. 3.4): put the obstacle in the map (the
        ring's echoes, else a short wall ``ahead_m`` in front of the chassis;
        only the echoes in the chassis's way, ahead of it, are marked),
        then back off ``backoff_m``, one period at a time while the
        rear sonars see room."""
        cfg = self.cfg
        pose = self.robot.odometry()  # frame F: the marks are remembered there (see _observe)
        echoes = reading.echoes_base()
        if len(echoes):
            # the echoes in the chassis's way that stopped it (not every wall the ring sees around)
            near = (echoes[:, 0] > 0) & (echoes[:, 0] < self.body_radius_m + cfg.sonar_stop_m + 0.1)
            echoes = echoes[near & (np.abs(echoes[:, 1]) < self.body_radius_m + cfg.corridor_margin_m)]
        if len(echoes):
            c, s = math.cos(pose[2]), math.sin(pose[2])
            pts = pose[:2] + echoes @ np.array([[c, s], [-s, c]])
        else:
            hit = pose[:2] + (ahead_m + 0.05 + self.body_radius_m) * np.array([math.cos(pose[2]), math.sin(pose[2])])
            side = np.array([-math.sin(pose[2]), math.cos(pose[2])])
            pts = np.array([hit + k * side for k in np.linspace(-0.15, 0.15, 7)])
        self._observe("obstacle", (pts, 10.0))
        self.res.path_length_m += drive_checked(self.robot, -0.15, cfg.backoff_m, stop_m=cfg.reverse_stop_m,
                                                body_radius_m=self.body_radius_m, margin_m=cfg.corridor_margin_m)

    # ------------------------------------------------------------ loop
    def run(self) -> ExplorationResult:
        cfg = self.cfg
        self.look_around(store=True)
        failures = 0
        retries = cfg.failed_horizon_retries
        while True:
            if self.robot.time() - self.t_start > cfg.max_sim_time_s:
                self.res.reason = "time limit"
                break
            pose = self._pose()
            if cfg.map_grow_m > 0:
                # a whole leg from here stays map_edge_m inside the map, so that what it sees lands on the map
                self.map.grow(pose[:2], cfg.map_edge_m + cfg.max_leg_m, cfg.map_grow_m)
            elif not self.map.contains(pose[:2], cfg.map_edge_m)[0]:
                self.res.reason = (f"the robot reached the edge of its {self.map.config.size_m:.0f} m map "
                                   f"(ExplorerConfig.map.size_m)")
                break
            costs = self._costs()
            start = tuple(int(v[0]) for v in self.map.cell(pose[:2]))
            targets, mcp = self._targets(costs, start)
            self._path_need = cfg.clearance_m - 0.05
            if (not targets and cfg.escape_radius_m > 0 and self._stranded(costs, start)
                    and any(h["reason"] == "no path to it" for h in self._left_out)):
                # stranded in a tight spot with horizons beyond it: leave through the chassis's own margin
                targets, mcp = self._targets(costs, start, escape_m=cfg.escape_radius_m)
                if targets:
                    self.res.escapes += 1
                    self._path_need = self.body_radius_m + cfg.corridor_margin_m
            if not targets and cfg.tight_passages and any(h["reason"] == "no path to it" for h in self._left_out):
                # horizons beyond a passage the map narrowed: plan with the chassis's own margin
                need = self.body_radius_m + cfg.corridor_margin_m
                targets, mcp = self._targets(self._costs(need), start)
                if targets:
                    self.res.tight_passages += 1
                    self._path_need = need
            self.res.horizons_at_places.append(len(targets))
            if not targets and self.failed_goals and retries > 0:
                # the wide horizons given up on may be reachable now: the map has grown, the robot stands elsewhere
                retries -= 1
                given_up, self.failed_goals = self.failed_goals, []
                wide = [t for t in self._targets(costs, start)[0] if t["cells"] >= cfg.retry_min_frontier_cells]
                self.failed_goals = [g for g in given_up
                                     if all(np.linalg.norm(g - t["xy"]) >= cfg.blacklist_radius_m for t in wide)]
                if wide:
                    self.res.horizon_retries += len(wide)
                    failures = 0
                    continue
            if not targets:
                self.res.horizons_left = list(self._left_out)
                self.res.end = {"pose": [float(v) for v in pose], "stranded": self._stranded(costs, start)}
                # say why when the camera never recognised enough floor to go anywhere
                seen = self.map.free_area_m2()
                self.res.reason = ("no horizons left" if seen >= self.cfg.min_floor_m2 else
                                   f"no free floor recognised in the images ({seen:.2f} m2 seen)")
                break
            t = self._choose(targets)
            wps = self._waypoints(mcp, t["goal"])
            self.res.legs += 1
            t_leg = self.robot.time()
            outcome = self._drive_path(wps)
            self.res.legs_log.append({"t_s": t_leg - self.t_start, "goal_xy": [float(v) for v in t["xy"]],
                                      "path_m": t["path_m"], "gain_m2": t["gain_m2"], "cells": t["cells"],
                                      "outcome": outcome,
                                      "moved_m": float(np.linalg.norm(self._pose()[:2] - pose[:2]))})
            if self.say is not None and self.res.legs % 5 == 0:  # what it has done so far, every few legs
                corrected = (f", map corrected {self.res.map_corrections} times" if self._closer is not None else "")
                self.say(f"{self.res.legs} legs, {self.place} places, {len(self.exp)} views, "
                         f"{self.map.free_area_m2():.1f} m2 free seen, {self.robot.time() - self.t_start:.0f} s "
                         f"simulated{corrected}")
            moved = float(np.linalg.norm(self._pose()[:2] - pose[:2]))
            if outcome == "blocked" and moved > 0.1:
                # the camera found the path blocked on the way: plan again from here, nothing is blacklisted
                if moved > 0.5:
                    self.look_around(store=True)
                continue
            if outcome in ("reached", "leg-length") and moved > 0.1:
                failures = 0
                if outcome == "leg-length" and cfg.transit_unknown_m2 > 0 and self.map.visible_unknown_m2(
                        self._pose()[:2], self.map.config.max_range_m) < cfg.transit_unknown_m2:
                    # on the way through mapped floor (a corridor seen before): a look-around would add
                    # nothing to the map, and the waystations keep the memory's views along the way
                    self.res.looks_skipped += 1
                    continue
                self.look_around(store=True)
                if outcome == "reached":
                    # the horizon's goal is visited: if it stays a horizon it is one the camera cannot resolve
                    self.blacklist.append(t["xy"])
                    self.res.blacklisted += 1
                continue
            self.res.failed_legs += 1
            failures += 1
            if self._count_failure(t["xy"]) >= cfg.failures_to_give_up:
                self.failed_goals.append(t["xy"])
                self.res.blacklisted += 1
            if outcome == "obstacle":
                self.look_around(store=moved > 0.3)
            if failures >= cfg.max_failures_in_row:
                self.res.reason = f"{failures} failed legs in a row"
                break
        self.res.sim_time_s = self.robot.time() - self.t_start
        self.res.map_extent_m = [float(v) for v in self.map.extent_m]
        self.res.segment_ms = 1000.0 * self.seg_time / max(self.seg_count, 1)
        return self.res


def explore(robot: Robot, experience: VisualExperience, segment, config: ExplorerConfig | None = None,
            progress=None) -> tuple[ExplorationResult, ExplorationMap]:
    """Explore with ``robot`` until no horizon is left; views go into
    ``experience``, and at the end the explorer's map of the floor
    (:meth:`VisualExperience.put_floor_map`, frame F).

    ``segment`` maps an RGB image to a boolean floor mask (H, W), e.g.
    ``GeometricContext.segment`` or ``TemplateFloor.segment``. ``progress``
    is an optional callable taking a message.
    """
    cfg = config or ExplorerConfig()
    cfg.validate()
    t0 = time.perf_counter()
    ex = _Explorer(robot, experience, segment, cfg, progress)
    res = ex.run()
    if cfg.loop_closure is not None and len(experience) > 1 and experience.camera_height_m is not None:
        if progress is not None:
            progress(f"loop closure over {len(experience)} views")
        if ex._closer is not None:  # the loops closed while exploring: store what they found
            _, report = ex._closer.finish()
        else:
            _, report = close_loops(experience, cfg.loop_closure)
        res.loop_closure = report.to_dict()
        if progress is not None:
            progress(f"loop closure: {report.accepted} floor edges, stored poses moved by up to "
                     f"{report.max_shift_m:.2f} m ({report.wall_time_s:.0f} s)")
    m = ex.map
    experience.put_floor_map(FloorMap(m.state(), tuple(map(float, m.origin_xy)), m.config.resolution_m))
    res.wall_time_s = time.perf_counter() - t0
    return res, ex.map

