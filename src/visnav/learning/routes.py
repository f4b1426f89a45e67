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
  shorter.

So the planner finds shorter routes as the robot works, and shortcuts that
do not hold are forgotten. At most ``max_per_place`` shortcuts touch one
place, which bounds the edges the memory gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from scipy import ndimage

from visnav.errors import InvalidInputError, StoreError
from visnav.geometry.pose import relative
from visnav.memory.experience import FLOOR_FREE, FloorMap, VisualExperience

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

    def validate(self) -> None:
        if not (self.radius_m > 0 and self.min_ratio >= 1 and self.min_saving_m >= 0 and self.clearance_m >= 0
                and self.max_per_place >= 1 and self.detour_ratio >= 1 and self.blocked_penalty_m >= 0):
            raise InvalidInputError("radius_m > 0, min_ratio >= 1, min_saving_m and clearance_m >= 0, "
                                    "max_per_place >= 1, detour_ratio >= 1 and blocked_penalty_m >= 0 are needed")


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

    def to_dict(self) -> dict:
        return {"added": list(self.added), "removed": list(self.removed), "used": list(self.used),
                "measured": list(self.measured), "penalized": list(self.penalized)}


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
        self._free_m = ndimage.distance_transform_edt(fmap.state == FLOOR_FREE) * fmap.resolution_m
        st = experience.db.model(REFUSED)
        try:
            self._refused = {frozenset(map(int, pair)) for pair in (st[0].get("refused", []) if st else [])}
        except (TypeError, ValueError) as exc:
            raise StoreError(f"{experience.db.path}: the refused shortcuts cannot be read ({exc})") from None

    # ------------------------------------------------------------ the map
    def segment_clear(self, a_xy, b_xy) -> bool:
        """Whether the straight segment between two points (frame F, m) runs
        on free floor with ``clearance_m`` on either side."""
        a, b = np.asarray(a_xy, float), np.asarray(b_xy, float)
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / (self.map.resolution_m / 2))) + 1)
        pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        r, c = self.map.cells(pts)
        if (r < 0).any():
            return False
        return bool(self._free_m[r, c].min() >= self.cfg.clearance_m)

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
        place = {v: int(self.exp.info(v)["place"]) for v in self.exp.view_ids}
        joined = {frozenset((place[a], place[b])) for a, b in self.exp.graph.edges()}  # one edge a pair at most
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

    # ------------------------------------------------------------ after a mission
    def learn(self, result) -> RouteUpdate:
        """Update the memory from one mission (a ``NavigationResult`` or its
        ``to_dict()``; ``plan``, ``blocked_edges``, ``reached`` and ``trace``
        are read): remove the shortcuts found blocked and make the explored
        edges found blocked cost more, count the uses of the shortcuts on the
        plan of a mission that arrived (and weigh them at the length driven,
        module docs), and propose new ones from the places its plan went
        through."""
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
        up.added = self.propose(plan)
        return up

