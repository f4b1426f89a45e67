"""Routes that get shorter with use: shortcuts through the explorer's floor map.

The view graph knows only the ways exploration drove (and loop closures
within a metre), so a mission between two places a few metres apart may
retrace a long stretch of the exploration. After every mission the
:class:`RouteLearner` looks at the places the mission's plan went through
and joins each to the other places within ``radius_m`` that the graph
reaches only the long way (at least ``min_ratio`` times the straight line
and ``min_saving_m`` more), where the straight segment between them runs on
floor the explorer saw free, with ``clearance_m`` of free floor on either
side (:meth:`visnav.memory.VisualExperience.floor_map`, frame F, checked
between the views' odometry poses, the frame the map was built in). The new
edge (kind ``"shortcut"``) has no recorded route, so the navigator drives it
straight, between the two places' stored positions, with its usual sonar
checks. What the next missions do with it decides whether it stays:

* a shortcut the navigator found blocked (``NavigationResult.blocked_edges``)
  is removed, and that pair of places is not proposed again (the refused
  pairs are stored with the memory); an explored edge found blocked (the
  furniture moved since) is kept, since it may hold the graph together, but
  each time costs ``blocked_penalty_m`` more (``info["blocked"]`` counts),
  so the planner takes another way where there is one;
* a shortcut on the plan of a mission that arrived counts one use
  (``info["uses"]``), and its length becomes what the robot drove between
  its two ends when that was more than ``detour_ratio`` times the straight
  line (the robot had to go around something the map did not show; from
  the navigator's own trace of its estimated poses, frame M): the planner
  then weighs it at what it cost, and takes the old way where that is
  shorter;
* a mission that took shortcuts, arrived without being relocalized or
  finding an edge blocked, and drove (by odometry,
  ``NavigationResult.path_length_m``: the trace's corrections jump) more than ``detour_ratio``
  times its plan's length in the graph, had its extra distance charged
  to the shortcuts on its plan, shared equally (``info["excess_m"]``
  sums it): what a learnt way costs beyond its two ends, the detours
  around obstacles near it that the explorer's map did not show, and the
  turns a goal reached from another direction needs, is not in the graph's
  lengths. So a mission that a learnt way made longer goes back to the old
  way the next time.

* a detour over the floor map that the navigator planned when the edges
  found blocked cut its goal off (``NavigationResult.detours``) and that
  the mission drove to its goal becomes a shortcut (``info["source"]``
  ``"detour"``), so the next missions take the way round the obstacle from
  the start, not after finding it again.

So the planner finds shorter routes as the robot works, and shortcuts that
do not hold are forgotten. At most ``max_per_place`` shortcuts touch one
place, which bounds the edges the memory gains.

*Route views.* A shortcut is driven blind between its two ends (nothing
stored lies along it to correct the odometry on). While a mission drives
one, the frames the navigator takes (``Navigator(on_frame=...)``, one per
correction period, with the pose it estimated) are offered to
:meth:`RouteLearner.observe`; it keeps, for each point every
``view_spacing_m`` along the shortcut, the frame taken nearest it (within
``view_offset_m`` of the line, its camera facing along it within
``view_heading_deg``).
When the mission arrives, the shortcut becomes a chain through those
frames, stored as views of new places (origin ``"route"``), so the next
missions correct their pose on the way as on an explored route; where a
stored view facing along the line (as above) already lies within
``view_reuse_m`` of a point, the chain goes through that view instead of
adding one (the memory's view serves there).
Route views stop at ``view_budget`` times the views exploration stored (as
:class:`~visnav.learning.selective.LearningConfig`'s budget).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from visnav.errors import InvalidInputError, StoreError
from visnav.geometry.pose import relative
from visnav.memory.experience import FloorMap, VisualExperience

__all__ = ["RouteLearningConfig", "RouteLearner", "RouteUpdate", "SHORTCUT"]

#: the edge kind of a learnt shortcut
SHORTCUT = "shortcut"
#: the stored record (a parameters-only model) of the place pairs whose shortcut was found blocked
REFUSED = "route_learning"


@dataclass(frozen=True)
class RouteLearningConfig:
    """Which shortcuts are proposed (module docs). Lengths in metres."""

    radius_m: float = 3.0
    min_ratio: float = 1.5
    min_saving_m: float = 0.5
    clearance_m: float = 0.3
    max_per_place: int = 3
    detour_ratio: float = 1.2
    blocked_penalty_m: float = 3.0
    #: route views (module docs): one every ``view_spacing_m`` along a driven shortcut (0: none), taken within
    #: ``view_offset_m`` of its line and ``view_heading_deg`` of its direction; a stored view within
    #: ``view_reuse_m`` serves instead; at most ``view_budget`` x the explored views in the memory
    view_spacing_m: float = 1.0
    view_offset_m: float = 0.25
    view_heading_deg: float = 30.0
    view_reuse_m: float = 0.5
    view_budget: float = 1.5

    def validate(self) -> None:
        if not (self.radius_m > 0 and self.min_ratio >= 1 and self.min_saving_m >= 0 and self.clearance_m >= 0
                and self.max_per_place >= 1 and self.detour_ratio >= 1 and self.blocked_penalty_m >= 0):
            raise InvalidInputError("radius_m > 0, min_ratio >= 1, min_saving_m and clearance_m >= 0, "
                                    "max_per_place >= 1, detour_ratio >= 1 and blocked_penalty_m >= 0 are needed")
        if not (self.view_spacing_m >= 0 and self.view_offset_m > 0 and 0 < self.view_heading_deg <= 90
                and self.view_reuse_m >= 0 and self.view_budget >= 1):
            raise InvalidInputError("view_spacing_m and view_reuse_m >= 0, view_offset_m > 0, view_heading_deg in "
                                    "(0, 90] and view_budget >= 1 are needed")


@dataclass
class RouteUpdate:
    """What one :meth:`RouteLearner.learn` changed: edge ids added and
    removed, the shortcuts whose use was counted, those whose length
    became the length driven, and the explored edges that cost more since
    they were found blocked."""

    added: list = field(default_factory=list)
    removed: list = field(default_factory=list)
    used: list = field(default_factory=list)
    measured: list = field(default_factory=list)
    penalized: list = field(default_factory=list)
    #: route views: ``(view id, the tag given to observe())`` of each new view, and the chains that replaced
    #: shortcuts (view ids from one end to the other)
    route_views: list = field(default_factory=list)
    chains: list = field(default_factory=list)
    #: shortcuts charged a share of the mission's extra distance (module docs)
    charged: list = field(default_factory=list)
    #: the navigator's detours that the mission drove to its goal, kept as shortcuts (module docs)
    adopted: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"added": list(self.added), "removed": list(self.removed), "used": list(self.used),
                "measured": list(self.measured), "penalized": list(self.penalized), "charged": list(self.charged),
                "adopted": list(self.adopted),
                "route_views": [v for v, _ in self.route_views], "chains": [list(c) for c in self.chains]}


class RouteLearner:
    """Learns shortcuts in a writable ``experience`` that has a floor map
    (module docs). InvalidInputError when the memory is read-only or has no
    floor map (memories explored before the map was stored: explore again)."""

    def __init__(self, experience: VisualExperience, config: RouteLearningConfig | None = None):
        self.cfg = config or RouteLearningConfig()
        self.cfg.validate()
        if experience.read_only:
            raise InvalidInputError("route learning writes edges: open the memory writable")
        fmap = experience.floor_map()
        if fmap is None:
            raise InvalidInputError("this memory has no floor map (it was explored by an older visnav): explore "
                                    "the world again to learn routes")
        self.exp = experience
        self.map: FloorMap = fmap
        # metres from each cell to the nearest cell not seen free (unknown or obstacle)
        self._free_m = fmap.free_distance_m()
        # route-view candidates of the mission being driven: {(edge id, slot): (error m, frame, pose, tag)}
        self._candidates: dict[tuple[int, int], tuple] = {}
        st = experience.db.model(REFUSED)
        try:
            self._refused = {frozenset(map(int, pair)) for pair in (st[0].get("refused", []) if st else [])}
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{experience.db.path}: the refused shortcuts cannot be read ({exc})") from None

    # ------------------------------------------------------------ the map
    def segment_clear(self, a_xy, b_xy) -> bool:
        """Whether the straight segment between two points (frame F, m) runs
        on free floor with ``clearance_m`` on either side."""
        return self.map.segment_clear(a_xy, b_xy, self.cfg.clearance_m, self._free_m)

    # ------------------------------------------------------------ the graph
    def _place_views(self) -> dict[int, int]:
        out: dict[int, int] = {}
        for v in self.exp.view_ids:
            out.setdefault(int(self.exp.info(v)["place"]), v)
        return out

    def shortcuts(self) -> list[tuple[int, int, int, dict]]:
        """The learnt shortcuts: ``(edge id, a, b, info)``."""
        return [(k, d["a"], d["b"], dict(d.get("info") or {}))
                for _, _, k, d in self.exp.graph.edges(keys=True, data=True) if d.get("kind") == SHORTCUT]

    def _shortcut_count(self) -> dict[int, int]:
        count: dict[int, int] = {}
        for _, a, b, _ in self.shortcuts():
            for v in (a, b):
                p = int(self.exp.info(v)["place"])
                count[p] = count.get(p, 0) + 1
        return count

    def propose(self, near_views) -> list[int]:
        """Add the shortcuts (module docs) from the places of ``near_views``
        to every place within ``radius_m`` that no edge joins already (an
        edge weighed at its detour or found blocked stays as it is), best
        saving first; returns the new edges' ids."""
        cfg = self.cfg
        views = self._place_views()
        pos = {p: np.asarray(self.exp.info(v)["odom_pose"][:2], float) for p, v in views.items()}
        odo = {p: self.exp.odometry_pose(v)[:2] for p, v in views.items()}
        count = self._shortcut_count()
        place, joined = self._places_joined()  # one edge a pair at most
        added: list[int] = []
        sources = sorted({place[v] for v in near_views if v in place})
        for pa in sources:
            to_place: dict[int, float] = {}  # the graph's distance from pa's view to each place's nearest view
            for v, d in nx.single_source_dijkstra_path_length(self.exp.graph, views[pa], weight="length_m").items():
                to_place[place[v]] = min(d, to_place.get(place[v], math.inf))
            cands = []
            for pb in views:
                if pb == pa or frozenset((pa, pb)) in self._refused or frozenset((pa, pb)) in joined:
                    continue
                straight = float(np.linalg.norm(pos[pb] - pos[pa]))
                if straight > cfg.radius_m:
                    continue
                way = to_place.get(pb, math.inf)
                if way < cfg.min_ratio * straight or way < straight + cfg.min_saving_m:
                    continue
                cands.append((way - straight, pb, straight))
            for _, pb, straight in sorted(cands, reverse=True):
                if count.get(pa, 0) >= cfg.max_per_place:
                    break
                if count.get(pb, 0) >= cfg.max_per_place or not self.segment_clear(odo[pa], odo[pb]):
                    continue
                # another shortcut added just now may have made this one pointless
                try:
                    way = nx.dijkstra_path_length(self.exp.graph, views[pa], views[pb], weight="length_m")
                except nx.NetworkXNoPath:
                    way = math.inf
                if way < cfg.min_ratio * straight or way < straight + cfg.min_saving_m:
                    continue
                va, vb = views[pa], views[pb]
                rel = relative(np.asarray(self.exp.info(va)["odom_pose"], float),
                               np.asarray(self.exp.info(vb)["odom_pose"], float))
                eid = self.exp.add_edge(va, vb, rel, length_m=straight, kind=SHORTCUT,
                                        info={"source": "floor map", "uses": 0, "saving_m": float(way - straight)})
                added.append(eid)
                joined.add(frozenset((pa, pb)))
                count[pa] = count.get(pa, 0) + 1
                count[pb] = count.get(pb, 0) + 1
        return added

    def _places_joined(self) -> tuple[dict[int, int], set[frozenset]]:
        """Each view's place, and the pairs of places an edge joins."""
        place = {v: int(self.exp.info(v)["place"]) for v in self.exp.view_ids}
        return place, {frozenset((place[a], place[b])) for a, b in self.exp.graph.edges()}

    def _adopt(self, detours, on_plan: set, up: RouteUpdate) -> None:
        """Keep as shortcuts the ``detours`` (view pairs) on the plan of a
        mission that arrived (module docs), where no edge joins their places
        yet and they were not refused."""
        place, joined = self._places_joined()
        for a, b in ((int(a), int(b)) for a, b in detours):
            if frozenset((a, b)) not in on_plan or a not in place or b not in place:
                continue
            pair = frozenset((place[a], place[b]))
            if pair in joined or pair in self._refused:
                continue
            pa, pb = (np.asarray(self.exp.info(v)["odom_pose"], float) for v in (a, b))
            eid = self.exp.add_edge(a, b, relative(pa, pb), length_m=float(np.linalg.norm(pb[:2] - pa[:2])),
                                    kind=SHORTCUT, info={"source": "detour", "uses": 0})
            joined.add(pair)
            up.adopted.append(eid)

    def _driven_between(self, trace: np.ndarray, a: int, b: int) -> float | None:
        """The length driven (m) along ``trace`` (k, 2; frame M) from where
        it passed nearest view ``a``'s base to where it then passed nearest
        ``b``'s (either way round); None when it missed either by more than
        0.5 m."""
        if len(trace) < 2:
            return None
        pa, pb = (np.asarray(self.exp.info(v)["odom_pose"][:2], float) for v in (a, b))
        da, db = np.linalg.norm(trace - pa, axis=1), np.linalg.norm(trace - pb, axis=1)
        i, j = int(np.argmin(da)), int(np.argmin(db))
        if max(da[i], db[j]) > 0.5:
            return None
        lo, hi = min(i, j), max(i, j)
        return float(np.linalg.norm(np.diff(trace[lo:hi + 1], axis=0), axis=1).sum())

    def _charge_excess(self, plan: list[int], driven: float, up: RouteUpdate) -> None:
        """Charge what the mission drove (``driven``, m) beyond ``detour_ratio``
        times its plan's length to the shortcuts it used (module docs)."""
        planned = 0.0
        for u, v in zip(plan[:-1], plan[1:]):
            data = self.exp.graph.get_edge_data(u, v)
            planned += min(d["length_m"] for d in data.values()) if data else 0.0
        if planned <= 0 or driven <= self.cfg.detour_ratio * planned:
            return
        share = (driven - planned) / len(up.used)
        for eid, a, b, info in self.shortcuts():
            if eid not in up.used:
                continue
            e = self.exp.graph.edges[a, b, eid]
            grow = (e["length_m"] + share) / max(e["length_m"], 1e-9)
            self.exp.set_edge_cost(eid, length_m=e["length_m"] + share, time_s=e["time_s"] * grow)
            self.exp.set_edge_info(eid, {**info, "excess_m": float(info.get("excess_m", 0.0)) + share})
            up.charged.append(eid)

    # ------------------------------------------------------------ route views
    def _slots(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, float, int]:
        """A shortcut's ends (frame of the views' poses), its length and its number of spans."""
        A, B = (np.asarray(self.exp.info(v)["odom_pose"][:2], float) for v in (a, b))
        L = float(np.linalg.norm(B - A))
        n = int(round(L / self.cfg.view_spacing_m)) if self.cfg.view_spacing_m > 0 else 0
        return A, B, L, n

    def observe(self, frame, pose_M, tag=None) -> None:
        """Offer one frame of the mission being driven (a :class:`~visnav.robot.Frame`
        and its estimated base pose (3,), frame M) as a route view (module
        docs). ``tag``: anything the caller wants back with the view if it
        is stored (an experiment's ground truth)."""
        cfg = self.cfg
        if cfg.view_spacing_m <= 0:
            return
        p = np.asarray(pose_M, float).reshape(3)
        for eid, a, b, info in self.shortcuts():
            if info.get("route"):
                continue
            A, B, L, n = self._slots(a, b)
            if n < 2:
                continue
            d = (B - A) / L
            along = float((p[:2] - A) @ d)
            lateral = abs(float(d[0] * (p[1] - A[1]) - d[1] * (p[0] - A[0])))
            if lateral > cfg.view_offset_m or not 0 < along < L:
                continue
            # the camera's heading (base heading + pan) along the line, in either direction
            if _off_line_deg(p[2] + float(frame.pan_rad), math.atan2(d[1], d[0])) > cfg.view_heading_deg:
                continue
            k = int(round(along / (L / n)))
            err = abs(along - k * L / n)
            if not 1 <= k <= n - 1 or err > 0.5 * cfg.view_spacing_m:
                continue
            key = (eid, k)
            if key not in self._candidates or err + lateral < self._candidates[key][0]:
                self._candidates[key] = (err + lateral, frame, p.copy(), tag)

    def _route_views(self, eid: int, a: int, b: int, info: dict, up: RouteUpdate) -> None:
        """Replace shortcut ``eid`` by the chain through its route views, if every point has one (module docs)."""
        cfg = self.cfg
        A, B, L, n = self._slots(a, b)
        if n < 2 or any((eid, k) not in self._candidates for k in range(1, n)):
            return
        heading = math.atan2(*(B - A)[::-1])
        # the stored view serving each point, looked up once, before any is added
        reuse = {k: self._reuse(self._candidates[(eid, k)][2], (a, b), heading) for k in range(1, n)}
        if len(self.exp.view_ids) + sum(v is None for v in reuse.values()) > cfg.view_budget * self.exp.explored_views():
            return
        place = max(int(self.exp.info(v)["place"]) for v in self.exp.view_ids) + 1
        chain, origin = [a], {}
        with self.exp.db.transaction():
            for k in range(1, n):
                _, frame, pose, tag = self._candidates[(eid, k)]
                vid = reuse[k]
                if vid is None:
                    vid = self.exp.add_view(frame.image, pose, pan_rad=frame.pan_rad, tilt_rad=frame.tilt_rad,
                                            timestamp_s=frame.timestamp_s, place=place, facing="front")
                    place += 1
                    origin[vid] = "route"
                    up.route_views.append((vid, tag))
                chain.append(vid)
            chain.append(b)
            self.exp.remove_edge(eid)
            for u, v in zip(chain[:-1], chain[1:]):
                pu, pv = (np.asarray(self.exp.info(x)["odom_pose"], float) for x in (u, v))
                self.exp.add_edge(u, v, relative(pu, pv), length_m=float(np.linalg.norm(pv[:2] - pu[:2])),
                                  kind=SHORTCUT, info={"source": "route views", "uses": int(info.get("uses", 0)),
                                                       "route": True})
            if origin:
                self.exp.db.update_view_stats({}, origin=origin)
        up.chains.append(chain)

    def _reuse(self, pose: np.ndarray, ends, heading_rad: float) -> int | None:
        """A stored view (not an end of the shortcut) within ``view_reuse_m``
        of ``pose`` whose camera faces along ``heading_rad`` (either way,
        within ``view_heading_deg``: a view facing across the line shows the
        robot nothing of the way), nearest first, or None."""
        best, vid = self.cfg.view_reuse_m, None
        for v in self.exp.view_ids:
            if v in ends:
                continue
            info = self.exp.info(v)
            d = float(np.linalg.norm(np.asarray(info["odom_pose"][:2], float) - pose[:2]))
            if d <= best and _off_line_deg(float(info["odom_pose"][2]) + float(info["pan_rad"]), heading_rad) \
                    <= self.cfg.view_heading_deg:
                best, vid = d, v
        return vid

    # ------------------------------------------------------------ after a mission
    def learn(self, result) -> RouteUpdate:
        """Update the memory from one mission (a ``NavigationResult`` or its
        ``to_dict()``; ``plan``, ``blocked_edges``, ``reached``, ``trace``,
        ``path_length_m``, ``relocalizations`` and ``detours`` are read): remove the shortcuts found blocked
        and make the explored edges found blocked cost more, keep the detours
        the mission drove to its goal as shortcuts, count the uses
        of the shortcuts on the plan of a mission that arrived (weigh them at
        the length driven and charge them the mission's extra distance,
        module docs; and, where :meth:`observe` saw the whole of one, turn it
        into a chain of route views), and propose new ones from the places
        its plan went through. The frames observed during the mission are
        dropped."""
        get = result.get if isinstance(result, dict) else lambda k, d=None: getattr(result, k, d)
        plan = [int(v) for v in (get("plan") or []) if int(v) in self.exp]
        blocked = [frozenset(map(int, e)) for e in (get("blocked_edges") or [])]
        up = RouteUpdate()
        for eid, a, b, info in self.shortcuts():
            pair = frozenset((a, b))
            if pair in blocked:
                self.exp.remove_edge(eid)
                self._refused.add(frozenset(int(self.exp.info(v)["place"]) for v in (a, b)))
                up.removed.append(eid)
        if up.removed:
            self.exp.db.put_model(REFUSED, {"refused": sorted(sorted(p) for p in self._refused)}, {})
        for pair in blocked:
            a, b = tuple(pair) if len(pair) == 2 else (next(iter(pair)),) * 2
            for eid, d in list((self.exp.graph.get_edge_data(a, b) or {}).items()):
                if d.get("kind") == SHORTCUT:
                    continue
                info = dict(d.get("info") or {})
                info["blocked"] = int(info.get("blocked", 0)) + 1
                grow = (d["length_m"] + self.cfg.blocked_penalty_m) / max(d["length_m"], 1e-9)
                self.exp.set_edge_cost(eid, length_m=d["length_m"] + self.cfg.blocked_penalty_m,
                                       time_s=d["time_s"] * grow if d["length_m"] > 0 else d["time_s"])
                self.exp.set_edge_info(eid, info)
                up.penalized.append(eid)
        if get("reached"):
            on_plan = {frozenset(p) for p in zip(plan[:-1], plan[1:])}
            self._adopt(get("detours") or [], on_plan, up)
            trace = np.asarray([row[1:3] for row in (get("trace") or [])], float).reshape(-1, 2)
            for eid, a, b, info in self.shortcuts():
                if frozenset((a, b)) not in on_plan:
                    continue
                info = {**info, "uses": int(info.get("uses", 0)) + 1}
                driven = self._driven_between(trace, a, b)
                e = self.exp.graph.edges[a, b, eid]
                if driven is not None and driven > self.cfg.detour_ratio * e["length_m"]:
                    info["driven_m"] = driven
                    self.exp.set_edge_cost(eid, length_m=driven, time_s=e["time_s"] * driven / max(e["length_m"], 1e-9))
                    up.measured.append(eid)
                self.exp.set_edge_info(eid, info)
                up.used.append(eid)
            if up.used and not blocked and not get("relocalizations", 0):
                driven = get("path_length_m")
                if driven is None:  # no odometry's count: the trace's length
                    driven = float(np.linalg.norm(np.diff(trace, axis=0), axis=1).sum()) if len(trace) > 1 else 0.0
                self._charge_excess(plan, float(driven), up)
            for eid, a, b, info in self.shortcuts():
                if eid in up.used and not info.get("route"):
                    self._route_views(eid, a, b, info, up)
        self._candidates.clear()
        up.added = self.propose(plan)
        return up


def _off_line_deg(heading_rad: float, line_rad: float) -> float:
    """How far (deg, 0-90) a heading is from a line's direction, either way along it."""
    return math.degrees(abs((heading_rad - line_rad + math.pi / 2) % math.pi - math.pi / 2))
