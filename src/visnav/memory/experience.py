"""The visual experience (Ch. 2): stored views, their appearance, and the
topological graph that joins them, kept in one persistent store.

A view is an image with the odometry pose of the base (frame F), the head
angles and the place it was taken at (front and rear view share a place).
On :meth:`VisualExperience.add_view` visnav derives and stores, in the same
transaction as the image:

* the thesis's landmarks (20 normalised 15 x 15 patches, Sect. 2.3.2),
* local features (ORB keypoints and descriptors) for re-ranking and for the
  relative pose by homography (Sect. 4.3),
* the dense-SIFT whole-image descriptor of the retrieval index.

The graph (Sect. 2.3.2, 3.3) is a networkx ``MultiGraph``: nodes are view
ids, edges traversable paths with the relative pose ``b`` in ``a``'s base
frame and the costs ``length_m`` and ``time_s``; several edges between two
views are several ways between them. Edge direction is kept in the edge's
``a``/``b`` attributes, since the graph itself is undirected.

Localizing against the memory is :class:`visnav.localization.Localizer`'s
work, which only reads it. What retrieval needs beyond the per-view arrays
(the landmark appearance models and the visual words) is built and stored by
:meth:`VisualExperience.build_index`, an explicit step at the end of
exploration or teaching (``visnav memory build-index``).

Every change to the memory is also noted in :attr:`VisualExperience.change_log`
(``("add", view id)``, ``("replace", view id)``, ``("model", name)``), so that
a localizer built earlier follows it.
"""

from __future__ import annotations

import math
import os
import sqlite3
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field

import networkx as nx
import numpy as np
from scipy import ndimage

from visnav.appearance.global_descriptor import global_descriptor
from visnav.appearance.landmarks import LandmarkConfig, extract_landmarks
from visnav.appearance.models import make_model, model_from_state, model_state
from visnav.appearance.retrieval import HybridConfig, HybridRetrieval, local_features
from visnav.appearance.vocabulary import Vocabulary
from visnav.errors import InvalidInputError, LocalizationError, StoreError
from visnav.geometry.camera import CameraIntrinsics
from visnav.geometry.pose import compose, inverse
from visnav.memory.store import ImageDatabase, StoredView
from visnav.vision.features import FeatureConfig, Features

__all__ = ["METHODS", "HEADING_WEIGHT_M_PER_RAD", "ExperienceConfig", "FloorMap", "VisualExperience", "fit_appearance_models",
           "join_route_graph", "FLOOR_UNKNOWN", "FLOOR_FREE", "FLOOR_OBSTACLE"]

#: the arrays derived from each view: landmarks and local features (read when first used), whole-image descriptor
_LOCAL_ARRAYS = ("landmarks", "landmark_xy", "kp_xy", "kp_desc")
_ARRAYS = (*_LOCAL_ARRAYS, "global")

#: the cell states of a :class:`FloorMap`
FLOOR_UNKNOWN, FLOOR_FREE, FLOOR_OBSTACLE = 0, 1, 2
#: the model name a floor map is stored under
FLOOR_MAP = "floor_map"


@dataclass(frozen=True)
class FloorMap:
    """What the explorer saw of the floor, in the odometry frame F.

    ``state`` (rows, cols) uint8: :data:`FLOOR_UNKNOWN`, :data:`FLOOR_FREE`
    or :data:`FLOOR_OBSTACLE` per cell; cell ``(r, c)`` covers ``x`` from
    ``origin_m[0] + c * resolution_m`` and ``y`` from ``origin_m[1] + r *
    resolution_m`` (metres, frame F)."""

    state: np.ndarray
    origin_m: tuple[float, float]
    resolution_m: float

    def __post_init__(self) -> None:
        s = np.asarray(self.state)
        if s.ndim != 2 or s.dtype != np.uint8 or s.size == 0 or int(s.max(initial=0)) > FLOOR_OBSTACLE:
            raise InvalidInputError(f"a floor map is a 2-D uint8 grid of 0, 1 and 2, got {s.dtype} {s.shape}")
        o = np.asarray(self.origin_m, float)
        if o.shape != (2,) or not np.isfinite(o).all() or not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise InvalidInputError(f"a floor map needs a finite (2,) origin and a resolution > 0, got {self.origin_m}, "
                                    f"{self.resolution_m}")

    def cells(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) of points (N, 2) in frame F; off-map points get -1."""
        p = np.asarray(xy, float).reshape(-1, 2)
        c = np.floor((p[:, 0] - self.origin_m[0]) / self.resolution_m).astype(int)
        r = np.floor((p[:, 1] - self.origin_m[1]) / self.resolution_m).astype(int)
        off = (r < 0) | (c < 0) | (r >= self.state.shape[0]) | (c >= self.state.shape[1])
        r[off], c[off] = -1, -1
        return r, c

    def free_distance_m(self) -> np.ndarray:
        """(rows, cols) float: metres from each cell to the nearest cell not
        seen free (unknown or obstacle); 0 on those (Euclidean distance
        transform, ``scipy.ndimage.distance_transform_edt``)."""
        return ndimage.distance_transform_edt(self.state == FLOOR_FREE) * self.resolution_m

    def segment_clear(self, a_xy, b_xy, clearance_m: float, free_m: np.ndarray | None = None) -> bool:
        """Whether the straight segment between two points (2,) (frame F, m)
        runs on floor seen free with ``clearance_m`` on either side, sampled
        every half cell; ``free_m``: :meth:`free_distance_m`, when the caller
        keeps it (it is computed otherwise)."""
        a, b = np.asarray(a_xy, float), np.asarray(b_xy, float)
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / (self.resolution_m / 2))) + 1)
        r, c = self.cells(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
        if (r < 0).any():
            return False
        free = self.free_distance_m() if free_m is None else free_m
        return bool(free[r, c].min() >= clearance_m)

METHODS = ("hybrid", "kpca", "ikpca", "pca", "orb", "sift")
#: how much a turn of the camera counts against a displacement when telling which view is nearest a
#: camera (m per rad): ``|dp| + 0.5 m/rad |dpsi|``, the rule that localization is scored by too
HEADING_WEIGHT_M_PER_RAD = 0.5


@dataclass(frozen=True)
class ExperienceConfig:
    """What a visual experience derives from its views, and how it localizes.

    ``n_components`` is the number of eigenvalues of the appearance model
    (the thesis: 9-11 best, Fig. 4.6); ``method`` is the default retrieval.
    """

    method: str = "hybrid"
    n_components: int = 10
    landmarks: LandmarkConfig = field(default_factory=LandmarkConfig)
    retrieval: HybridConfig = field(default_factory=HybridConfig)
    voting_k: int = 5
    max_fit_samples: int = 2000
    floor_rerank: bool = True
    #: "birdseye": top views of the floor registered rigidly (visnav.vision.birdseye); "perspective":
    #: matched perspective features put on the floor (floor_relative_pose)
    floor_method: str = "birdseye"
    floor_candidates: int = 10
    floor_min_inliers: int = 12
    floor_threshold_m: float = 0.04
    floor_max_range_m: float = 4.0
    floor_scale_tolerance: float = 0.15
    heading_weight_m_per_rad: float = HEADING_WEIGHT_M_PER_RAD
    #: the floor check also registers this many views that the first registrations place nearest
    floor_probes: int = 4
    #: views this many graph edges from a registered one are placed through the stored poses, and count
    #: as nearer than a registered view only by this margin (m)
    floor_hops: int = 2
    #: the same once loop closure corrected the stored poses (VisualExperience.poses_loop_closed)
    floor_hops_loop_closed: int = 10_000
    floor_placed_margin_m: float = 0.05
    #: registrations with fewer inliers than this share of the strongest one are not believed
    floor_keep_ratio: float = 0.25
    #: registrations must agree on where the query is: each places the query in M through its view's
    #: stored pose, and only those within this distance (m) of the strongest one's placement are kept
    #: (false matches on a repeating floor placed it 2-5 m away; the stored poses of views within 2.5 m
    #: of each other disagree by 0.36-0.62 m at the 90th percentile in lab-cluttered memories, 1.15 m
    #: in an explored lab-open one); 0: no consensus
    floor_consensus_m: float = 1.2
    #: when no candidate's floor registers, register the query's floor on up to this many more views,
    #: the rest of the ranking first, then the other views (a shortlist that missed the place; about
    #: 12 ms a view, so 400 bounds the search at about 5 s; 0: no search)
    floor_search_max: int = 400
    #: the floor check's matcher caches the top views and features of at most this many views, the
    #: least recently used dropped first (130-390 kB a view at 320x240, see FloorMatcher; above
    #: floor_search_max, so that one search does not evict its own shortlist)
    floor_cache_views: int = 512

    def validate(self) -> None:
        if self.method not in METHODS:
            raise InvalidInputError(f"unknown localization method {self.method!r}; choose one of {', '.join(METHODS)}")
        if self.n_components < 1:
            raise InvalidInputError(f"n_components must be >= 1, got {self.n_components}")
        if self.floor_search_max < 0:
            raise InvalidInputError(f"floor_search_max must be >= 0, got {self.floor_search_max}")
        if self.floor_consensus_m < 0:
            raise InvalidInputError(f"floor_consensus_m must be >= 0, got {self.floor_consensus_m}")
        if self.floor_cache_views < 1:
            raise InvalidInputError(f"floor_cache_views must be >= 1, got {self.floor_cache_views}")
        if self.floor_method not in ("birdseye", "perspective"):
            raise InvalidInputError(f"floor_method must be 'birdseye' or 'perspective', got {self.floor_method!r}")
        self.landmarks.validate()
        self.retrieval.validate()

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ExperienceConfig":
        try:
            r = dict(d["retrieval"])
            r["features"] = FeatureConfig(**r["features"])
            from visnav.appearance.global_descriptor import GlobalDescriptorConfig  # noqa: PLC0415

            # stores written before the descriptor's smoothing was a setting were built with SIFT's 1.6
            r["descriptor"] = GlobalDescriptorConfig(**{"sigma": 1.6, **r["descriptor"],
                                                        "size": tuple(r["descriptor"]["size"])})
            # stores written before re-ranking was gated on evidence re-ranked every query, and still do
            r.setdefault("rerank_min_inliers", 0)
            if "vocabulary" in r:  # stores written before the visual words lack it: the defaults apply
                from visnav.appearance.vocabulary import VocabularyConfig  # noqa: PLC0415

                r["vocabulary"] = VocabularyConfig(**r["vocabulary"])
            rest = {k: v for k, v in d.items() if k not in ("retrieval", "landmarks")}
            return cls(**rest, landmarks=LandmarkConfig(**d["landmarks"]), retrieval=HybridConfig(**r))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise StoreError(f"the stored experience configuration is incomplete or of the wrong kind: "
                             f"{type(exc).__name__}: {exc}") from None


def join_route_graph(memory: "VisualExperience", *, persist: bool = True) -> int:
    """Join the views of a route memory (views of consecutive places, in
    place order) as the route was driven: front-front and rear-rear between
    consecutive places, front-rear at each place (a turn on the spot, pi
    rad at 0.8 rad/s). Returns the number of edges added; ``persist`` as in
    :meth:`VisualExperience.add_edge`."""
    by_place: dict[int, dict[str, int]] = {}
    for vid in memory.view_ids:
        inf = memory.info(vid)
        by_place.setdefault(inf["place"], {})[inf["facing"]] = vid
    places = sorted(by_place)
    n = 0
    for p in places:
        v = by_place[p]
        if "front" in v and "rear" in v:
            memory.add_edge(v["front"], v["rear"], [0.0, 0.0, 0.0], length_m=0.0, time_s=math.pi / 0.8, kind="turn",
                            persist=persist)
            n += 1
    for p, q in zip(places[:-1], places[1:]):
        for facing in ("front", "rear"):
            if facing in by_place[p] and facing in by_place[q]:
                memory.add_edge(by_place[p][facing], by_place[q][facing], persist=persist)
                n += 1
    return n


def fit_appearance_models(memory: "VisualExperience", names=("kpca", "pca"),
                          config: ExperienceConfig | None = None) -> dict:
    """Landmark appearance models (``"kpca"``, ``"pca"``; Sect. 2.3) fitted
    on ``memory``'s stored landmark vectors, at most ``max_fit_samples`` of
    them (a seeded draw), with ``n_components`` components; stores nothing.
    Raises LocalizationError when the memory holds too few landmarks."""
    cfg = config or memory.config
    ids = memory.view_ids
    if not ids:
        raise LocalizationError("the memory is empty: no views to learn an appearance model from")
    V = np.vstack([memory.landmarks(i) for i in ids])
    if len(V) < max(2, cfg.n_components):
        raise LocalizationError(f"only {len(V)} landmarks in the memory; need >= {cfg.n_components}")
    rng = np.random.default_rng(0)
    sample = V if len(V) <= cfg.max_fit_samples else V[rng.choice(len(V), cfg.max_fit_samples, replace=False)]
    return {name: make_model(name, cfg.n_components).fit(sample) for name in names}


class VisualExperience:
    """Views, appearance model, retrieval index and graph over one store.

    Create with :meth:`create` (new store) or :meth:`open`; both write through:
    every change lands in the store in one transaction before the call
    returns. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, db: ImageDatabase, config: ExperienceConfig):
        config.validate()
        self.db = db
        self.config = config
        self.intrinsics: CameraIntrinsics = db.intrinsics
        meta = db.metadata
        for key in ("camera_height_m", "camera_tilt_rad", "camera_forward_m"):
            v = meta.get(key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise StoreError(f"{db.path}: metadata {key!r} is {v!r}, not a finite number")
        #: camera height (m) and downward tilt (rad), None where unknown
        self.camera_height_m: float | None = meta.get("camera_height_m")
        self.camera_tilt_rad: float | None = meta.get("camera_tilt_rad")
        #: the camera's optical centre ahead of the base origin (m; 0 where the memory does not say)
        self.camera_forward_m: float = float(meta.get("camera_forward_m", 0.0))
        self._ids: list[int] = []
        self._views: dict[int, dict] = {}
        self._features: dict[int, Features] = {}
        self._landmarks: dict[int, np.ndarray] = {}
        self._landmark_xy: dict[int, np.ndarray] = {}
        self._descriptors: dict[int, np.ndarray] = {}
        self.graph = nx.MultiGraph()
        # the same graph with one edge per pair of views, carrying the least length and time of its parallel
        # edges, built in the same order (so that Dijkstra on it finds the multigraph's own paths, ties
        # included): what visnav.planning.view_path plans on (graph attribute "routing")
        self._routing = nx.Graph()
        self.graph.graph["routing"] = self._routing
        #: the stored visual words of ``hybrid`` and how many views they were learned from
        self._vocabulary: tuple[Vocabulary, int] | None = None
        self._models: dict[str, object] = {}  # the stored appearance models
        #: what changed since opening, oldest first: ("add" | "replace" | "remove", view id) or ("model", name)
        self.change_log: list[tuple[str, int | str]] = []
        self.read_only = db.read_only
        self._odometry: dict[int, np.ndarray] = {}  # view id -> odometry pose, for views whose pose was corrected
        self._poses_source = "odometry"

    # ------------------------------------------------------------ open / create
    @classmethod
    def create(cls, path: str | os.PathLike, intrinsics: CameraIntrinsics, config: ExperienceConfig | None = None, *,
               camera_height_m: float | None = None, camera_tilt_rad: float | None = None,
               camera_forward_m: float = 0.0, metadata: dict | None = None,
               overwrite: bool = False) -> "VisualExperience":
        """A new, empty memory at ``path``. Height and tilt of the camera
        (fixed mount, the head's tilt during captures) enable the floor check;
        ``camera_forward_m`` is the optical centre's offset ahead of the base
        origin (the head turns about it), for :meth:`camera_ground_pose`."""
        config = config or ExperienceConfig()
        config.validate()
        meta = dict(metadata or {})
        if camera_height_m is not None:
            meta["camera_height_m"] = float(camera_height_m)
            meta["camera_tilt_rad"] = float(camera_tilt_rad or 0.0)
            meta["camera_forward_m"] = float(camera_forward_m)
        db = ImageDatabase.create(path, intrinsics=intrinsics, metadata=meta, overwrite=overwrite)
        db.set_config({"experience": config.to_dict()})
        return cls(db, config)

    @classmethod
    def open(cls, path: str | os.PathLike, *, read_only: bool = False) -> "VisualExperience":
        """Open a store and load views, whole-image descriptors, graph and
        models. Each view's landmarks and local features are read when first
        asked for (:meth:`features`, :meth:`landmarks`); one that is damaged or
        inconsistent is a :class:`~visnav.errors.StoreError` then, and the
        store stays as it is.

        Views stored without derived arrays (a plain image database) get them
        computed, and written on opening unless ``read_only``, in which case
        the store is opened read-only and never changes (every write then
        raises :class:`~visnav.errors.StoreError`).
        """
        db = ImageDatabase.open(path, read_only=read_only)
        try:
            stored = db.config.get("experience")
            config = ExperienceConfig.from_dict(stored) if stored else ExperienceConfig()
            try:
                config.validate()
            except InvalidInputError as exc:
                raise StoreError(f"{path}: the stored experience configuration is not valid: {exc}") from None
            exp = cls(db, config)
            try:
                exp._load()
            except sqlite3.DatabaseError as exc:  # a damaged page (the store does not check the whole file)
                raise StoreError(f"{path} is corrupt: {' '.join(str(exc).split())[:300]}") from None
        except BaseException:
            db.close()
            raise
        return exp

    def _load(self) -> None:
        # the whole-image descriptors (the retrieval index is built from all of them) and the odometry poses are
        # read now; a view's landmarks and local features when first asked for (_load_local): at 20 000 views
        # they are 1.5 GB that planning and most of localization never touch
        stored = self.db.arrays_of(("global", "odometry_pose"))
        incomplete = self.db.views_lacking_arrays(_ARRAYS)
        self._odometry = stored["odometry_pose"]
        self._poses_source = self.db.poses_source
        # what _remember does for each view, in bulk (the graphs' nodes in the same order); images are decoded
        # only where arrays must be derived
        missing, nodes, descriptors = [], [], stored["global"]
        for v in self.db.views_at_open():
            g = descriptors.get(v.id)
            if g is None:
                missing.append(self.db.view(v.id))
                continue
            if v.id in incomplete:
                lacking = sorted(set(_ARRAYS) - set(self.db.view_arrays(v.id)))
                raise StoreError(f"{self.db.path}: view {v.id} lacks its derived arrays {', '.join(lacking)}")
            self._check_global(v.id, g)
            self._ids.append(v.id)
            self._views[v.id], node = self._record(v)
            self._descriptors[v.id] = g
            nodes.append((v.id, node))
        self.graph.add_nodes_from(nodes)
        self._routing.add_nodes_from(vid for vid, _ in nodes)
        derived = {v.id: self._derive(v.image) for v in missing}
        if derived and not self.read_only:
            with self.db.transaction():
                for vid, d in derived.items():
                    self.db.put_view_arrays(vid, d)
        for v in missing:
            self._remember_derived(v, derived[v.id])
        # the graphs in bulk, as _add_graph_edge would build them edge by edge in id order (the routing graph's
        # pairs in the order they first occur, with the least length and time of their parallel edges)
        edges = self.db.edges()
        self.graph.add_edges_from((e.a, e.b, e.id, {"a": e.a, "b": e.b, "rel_pose": np.asarray(e.rel_pose, float),
                                                    "length_m": float(e.length_m), "time_s": float(e.time_s),
                                                    "kind": e.kind, "info": e.info}) for e in edges)
        pairs: dict[tuple[int, int], list[float]] = {}
        for e in edges:
            key = (e.a, e.b) if (e.b, e.a) not in pairs else (e.b, e.a)
            lm, ts = float(e.length_m), float(e.time_s)
            best = pairs.get(key)
            if best is None:
                pairs[key] = [lm, ts]
            else:
                best[0], best[1] = (lm if lm < best[0] else best[0]), (ts if ts < best[1] else best[1])
        self._routing.add_edges_from((a, b, {"length_m": lm, "time_s": ts}) for (a, b), (lm, ts) in pairs.items())
        try:
            for name in ("kpca", "ikpca", "pca"):
                st = self.db.model(name)
                if st is not None:
                    self._models[name] = model_from_state(*st)
            st = self.db.model("vocabulary")
            if st is not None:
                self._vocabulary = (Vocabulary.from_state(*st), int(st[0].get("views", 0)))
        except (KeyError, TypeError, ValueError, InvalidInputError) as exc:
            raise StoreError(f"{self.db.path}: a stored model cannot be read ({type(exc).__name__}: {exc})") from None

    def _check_global(self, vid: int, g: np.ndarray) -> None:
        """View ``vid``'s whole-image descriptor is numeric, finite and of the configured length (StoreError)."""
        dim = self.config.retrieval.descriptor.dim
        if g.dtype.kind not in "fiu" or g.shape != (dim,) or not np.isfinite(g).all():
            raise StoreError(f"{self.db.path}: view {vid}: its descriptor is not {dim} finite numbers "
                             f"({g.dtype} {g.shape})")

    def _load_local(self, vid: int) -> None:
        """Read view ``vid``'s landmarks and local features from the store
        and check them: all there, numeric, finite where they are
        measurements, of shapes that agree (StoreError otherwise, the store
        unchanged)."""
        where = f"{self.db.path}: view {vid}"
        try:
            got = {k: a for k, a in self.db.view_arrays(vid).items() if k in _LOCAL_ARRAYS}
        except sqlite3.DatabaseError as exc:  # a damaged page met only now (see open)
            raise StoreError(f"{self.db.path} is corrupt: {' '.join(str(exc).split())[:300]}") from None
        missing = [k for k in _LOCAL_ARRAYS if k not in got]
        if missing:
            raise StoreError(f"{where} lacks its derived arrays {', '.join(missing)}")
        for k, a in got.items():
            if a.dtype.kind not in "fiu":
                raise StoreError(f"{where}: array {k!r} is of dtype {a.dtype}, not numbers")
        lm, lxy, kxy, kd = (got[k] for k in _LOCAL_ARRAYS)
        if lm.ndim != 2 or lxy.shape != (len(lm), 2) or kxy.ndim != 2 or kxy.shape[1:] != (2,) or \
                kd.ndim != 2 or len(kd) != len(kxy):
            raise StoreError(f"{where}: its arrays disagree in shape (landmarks {lm.shape}, landmark_xy {lxy.shape}, "
                             f"kp_xy {kxy.shape}, kp_desc {kd.shape})")
        if not (np.isfinite(lm).all() and np.isfinite(kxy).all()):
            raise StoreError(f"{where}: its landmarks or keypoints are not finite")
        self._landmarks[vid], self._landmark_xy[vid] = lm, lxy
        self._features[vid] = Features(kxy, kd, self._norm())

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> "VisualExperience":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ views
    def _norm(self) -> int:
        import cv2  # noqa: PLC0415

        return cv2.NORM_HAMMING if self.config.retrieval.features.detector in ("orb", "akaze") else cv2.NORM_L2

    def check_image(self, image: np.ndarray) -> np.ndarray:
        """``image`` as an array, checked to be a uint8 ``(H, W)`` or
        ``(H, W, 3)`` image of the memory camera's size (InvalidInputError)."""
        img = np.asarray(image)
        K = self.intrinsics
        if img.dtype != np.uint8:
            raise InvalidInputError(f"expected a uint8 image, got dtype {img.dtype}")
        if img.shape[:2] != (K.height, K.width) or img.ndim not in (2, 3):
            raise InvalidInputError(f"expected a {K.width}x{K.height} image like the memory's camera, got shape {img.shape}")
        return img

    def _derive(self, image: np.ndarray) -> dict[str, np.ndarray]:
        cfg = self.config
        lm = extract_landmarks(image, cfg.landmarks)
        f = local_features(image, cfg.retrieval.features, cfg.retrieval.min_width)
        return {"landmarks": lm.vectors, "landmark_xy": lm.xy, "kp_xy": f.xy, "kp_desc": f.descriptors,
                "global": global_descriptor(image, cfg.retrieval.descriptor)}

    def _remember_derived(self, v: StoredView, d: dict[str, np.ndarray]) -> None:
        self._remember(v, d["landmarks"], d["landmark_xy"], Features(d["kp_xy"], d["kp_desc"], self._norm()), d["global"])

    @staticmethod
    def _record(v: StoredView) -> tuple[dict, dict]:
        """A view's entry in the memory and its node's attributes in the graph."""
        return ({"odom_pose": v.odom_pose, "pan_rad": v.pan_rad, "tilt_rad": v.tilt_rad, "place": v.place,
                 "facing": v.facing, "timestamp_s": v.timestamp_s},
                {"place": v.place, "facing": v.facing, "odom_pose": tuple(map(float, v.odom_pose))})

    def _remember(self, v: StoredView, landmarks, landmark_xy, feats: Features, desc) -> None:
        if v.id not in self._views:
            self._ids.append(v.id)
        self._views[v.id], node = self._record(v)
        self._landmarks[v.id] = landmarks
        self._landmark_xy[v.id] = landmark_xy
        self._features[v.id] = feats
        self._descriptors[v.id] = desc
        self.graph.add_node(v.id, **node)
        self._routing.add_node(v.id)

    def add_view(self, image: np.ndarray, odom_pose, *, pan_rad: float = 0.0, tilt_rad: float = 0.0,
                 timestamp_s: float = 0.0, place: int = 0, facing: str = "front") -> int:
        """Store one view and what is derived from it (one transaction); returns its id.

        ``image``: uint8 ``(H, W, 3)`` RGB of the memory's camera size;
        ``odom_pose``: ``(x, y, theta)`` of the base in frame F (m, rad).
        """
        self._writable()
        img = self.check_image(image)
        derived = self._derive(img)
        view = {"image": img, "odom_pose": odom_pose, "pan_rad": pan_rad, "tilt_rad": tilt_rad,
                "timestamp_s": timestamp_s, "place": place, "facing": facing}
        with self.db.transaction():
            (vid,) = self.db.add_views([view])
            self.db.put_view_arrays(vid, derived)
        sv = StoredView(vid, img, np.asarray(odom_pose, float), pan_rad, tilt_rad, timestamp_s, place, facing)
        self._remember_derived(sv, derived)
        self.change_log.append(("add", vid))
        return vid

    def replace_view(self, view_id: int, image: np.ndarray, odom_pose=None, **kw) -> None:
        """Replace a view's image (and optionally pose) keeping its id and edges (Ch. 5)."""
        self._writable()
        if view_id not in self._views:
            raise InvalidInputError(f"no view {view_id} in this memory")
        img = self.check_image(image)
        old = self._views[view_id]
        view = {"image": img, "odom_pose": old["odom_pose"] if odom_pose is None else odom_pose,
                **{k: kw.get(k, old[k]) for k in ("pan_rad", "tilt_rad", "timestamp_s", "place", "facing")}}
        derived = self._derive(img)
        if odom_pose is not None:  # a new pose from the robot: the odometry's, uncorrected
            self._odometry.pop(view_id, None)
        with self.db.transaction():
            self.db.replace_view(view_id, view)
            self.db.put_view_arrays(view_id, derived)
            if view_id in self._odometry:  # the corrected pose stays, and so does the odometry's
                self.db.put_view_arrays(view_id, {"odometry_pose": self._odometry[view_id]})
        sv = StoredView(view_id, img, np.asarray(view["odom_pose"], float), view["pan_rad"], view["tilt_rad"],
                        view["timestamp_s"], view["place"], view["facing"])
        self._remember_derived(sv, derived)
        self.change_log.append(("replace", view_id))

    def remove_view(self, view_id: int) -> list[int]:
        """Forget one view (online learning's eviction), keeping the graph's
        paths through it: every pair of its neighbours ``a``, ``b`` not yet
        joined gets an edge ``a -> b`` of kind ``"bridged"`` whose relative
        pose is the composition of ``a -> view`` and ``view -> b``, whose
        length and time are the sums, and whose route (``info["via"]``, xy in
        the odometry frame F) is the two edges' routes through the view's
        position (the path is still drivable: it is the one driven before;
        ``info["bridged_over"]`` names the view). The view's arrays, edges
        and statistics go with it; all in one transaction. Returns the ids of
        the bridging edges. InvalidInputError for an unknown view or the last
        view of the memory."""
        self._writable()
        if view_id not in self._views:
            raise InvalidInputError(f"no view {view_id} in this memory")
        if len(self._ids) == 1:
            raise InvalidInputError("the last view of a memory cannot be removed")
        # per neighbour, over its cheapest edge: its pose in the view's frame, length, time, route from the view
        via = {}
        for _, nb, d in self.graph.edges(view_id, data=True):
            if nb == view_id:
                continue
            out = d["a"] == view_id
            rel = d["rel_pose"] if out else inverse(d["rel_pose"])
            route = [list(map(float, q)) for q in (d.get("info") or {}).get("via", [])]
            if nb not in via or d["length_m"] < via[nb][1]:
                via[nb] = (np.asarray(rel, float), d["length_m"], d["time_s"], route if out else route[::-1])
        here = [float(c) for c in self.odometry_pose(view_id)[:2]]
        nbs = sorted(via)
        new = []
        with self.db.transaction():
            for i, a in enumerate(nbs):
                for b in nbs[i + 1:]:
                    if self.graph.has_edge(a, b):
                        continue
                    (ra, la, ta, va), (rb, lb, tb, vb) = via[a], via[b]
                    rel = compose(inverse(ra), rb)  # b in a's frame, through the removed view
                    info = {"source": "bridged", "via": va[::-1] + [here] + vb, "bridged_over": int(view_id)}
                    eid = self.db.add_edge(a, b, rel, length_m=la + lb, time_s=ta + tb, kind="bridged", info=info)
                    new.append((eid, a, b, rel, la + lb, ta + tb, info))
            self.db.remove_view(view_id)
        self.graph.remove_node(view_id)
        self._routing.remove_node(view_id)
        for eid, a, b, rel, length, t, info in new:
            self._add_graph_edge(eid, a, b, rel, length, t, "bridged", info)
        self._ids.remove(view_id)
        for cache in (self._views, self._features, self._landmarks, self._landmark_xy, self._descriptors,
                      self._odometry):
            cache.pop(view_id, None)
        self.change_log.append(("remove", view_id))
        return [e[0] for e in new]

    def view_stats(self) -> dict[int, dict]:
        """What learning counted for each view (:meth:`ImageDatabase.view_stats`)."""
        return self.db.view_stats()

    def explored_views(self) -> int:
        """How many views exploration stored (origin ``"explored"``): what view budgets are multiples of."""
        return sum(st["origin"] == "explored" for st in self.db.view_stats().values())

    def odometry_pose(self, view_id: int) -> np.ndarray:
        """The base pose odometry gave when ``view_id`` was stored (3,), frame
        F: its stored pose, unless :meth:`set_poses` corrected that."""
        if view_id not in self._views:
            raise InvalidInputError(f"no view {view_id} in this memory")
        return np.array(self._odometry.get(view_id, self._views[view_id]["odom_pose"]), float)

    @property
    def poses_loop_closed(self) -> bool:
        """Whether the stored poses were corrected by loop closure (and so
        agree between visits of a place, which lets the floor check place
        a query's nearest view through any view's pose)."""
        return self._poses_source == "loop closure"

    def set_poses(self, poses: dict[int, np.ndarray], source: str = "edited") -> None:
        """Replace the stored base poses of views (``{view id: (x, y,
        theta)}``, frame F, m and rad), e.g. by loop closure
        (:func:`visnav.memory.posegraph.close_loops`), in one transaction;
        the odometry poses stay readable with :meth:`odometry_pose`. Edges
        keep their odometry relative poses (they are what was driven).
        ``source`` says what the poses are (``"loop closure"``: see
        :attr:`poses_loop_closed`)."""
        self._writable()
        for v in poses:
            if v not in self._views:
                raise InvalidInputError(f"no view {v} in this memory")
        self.db.set_poses(poses, source)
        self._poses_source = source
        for v, p in poses.items():
            self._odometry.setdefault(v, np.array(self._views[v]["odom_pose"], float))
            self._views[v]["odom_pose"] = np.array(p, float)
            self.graph.nodes[v]["odom_pose"] = tuple(map(float, p))

    def __len__(self) -> int:
        return len(self._ids)

    def __contains__(self, view_id) -> bool:
        """Whether ``view_id`` is a view of this memory."""
        return view_id in self._views

    @property
    def view_ids(self) -> list[int]:
        return list(self._ids)

    def view(self, view_id: int) -> StoredView:
        """The stored view with its image (read from the store)."""
        return self.db.view(view_id)

    def info(self, view_id: int) -> dict:
        """Pose, head angles, place and facing of a view (no image)."""
        if view_id not in self._views:
            raise InvalidInputError(f"no view {view_id} in this memory")
        return dict(self._views[view_id])

    def _writable(self) -> None:
        if self.read_only:
            raise StoreError(f"{self.db.path} was opened read-only; open it for writing to change it")

    def _known(self, view_id: int) -> None:
        if view_id not in self._views:
            raise InvalidInputError(f"no view {view_id} in this memory")

    def features(self, view_id: int) -> Features:
        """The view's stored local features (pixels of the image upscaled to
        ``retrieval.min_width``, see :func:`~visnav.appearance.retrieval.local_features`)."""
        self._known(view_id)
        if view_id not in self._features:
            self._load_local(view_id)
        return self._features[view_id]

    def landmarks(self, view_id: int) -> np.ndarray:
        """The view's landmark vectors, shape (n_landmarks, patch**2) (Sect. 2.3.2)."""
        self._known(view_id)
        if view_id not in self._landmarks:
            self._load_local(view_id)
        return self._landmarks[view_id]

    def descriptors(self, view_ids: Iterable[int]) -> np.ndarray:
        """The whole-image descriptors of ``view_ids``, shape (len, dim), in that order."""
        ids = list(view_ids)
        for v in ids:
            self._known(v)
        if not ids:
            return np.zeros((0, 0), np.float32)
        return np.stack([self._descriptors[i] for i in ids])

    def camera_ground_pose(self, view_id: int) -> np.ndarray:
        """Planar pose (x, y, psi) of a view's camera ground frame in the
        memory frame ``M`` (m, rad): the stored base pose composed with the
        head's offset ``(camera_forward_m, 0, pan)``, shape (3,)."""
        inf = self.info(view_id)
        return compose(np.asarray(inf["odom_pose"], float),
                       np.array([self.camera_forward_m, 0.0, float(inf["pan_rad"])]))

    def birdseye(self, config=None):
        """The metric top view of the floor for this memory's camera
        (:class:`~visnav.vision.birdseye.BirdsEye`, inverse perspective
        mapping from its height and tilt; ``config`` a
        :class:`~visnav.vision.birdseye.BirdsEyeConfig`, defaults if None)."""
        if self.camera_height_m is None:
            raise InvalidInputError("this memory does not know its camera's height and tilt")
        from visnav.vision.birdseye import BirdsEye, BirdsEyeConfig  # noqa: PLC0415

        K = self.intrinsics
        return BirdsEye(K.K, K.width, K.height, self.camera_height_m, self.camera_tilt_rad, config or BirdsEyeConfig())

    # ------------------------------------------------------------ graph
    def _add_graph_edge(self, eid, a, b, rel, length, time_s, kind, info) -> None:
        self.graph.add_edge(a, b, key=eid, a=a, b=b, rel_pose=np.asarray(rel, float), length_m=float(length),
                            time_s=float(time_s), kind=kind, info=info)
        self._route_pair(a, b)

    def _route_pair(self, a: int, b: int) -> None:
        """Refresh the routing graph's edge between ``a`` and ``b`` from the multigraph's parallel edges."""
        data = self.graph.get_edge_data(a, b)
        if not data:
            if self._routing.has_edge(a, b):
                self._routing.remove_edge(a, b)
            return
        self._routing.add_edge(a, b, length_m=min(d["length_m"] for d in data.values()),
                               time_s=min(d["time_s"] for d in data.values()))

    def add_edge(self, a: int, b: int, rel_pose=None, *, length_m: float | None = None, time_s: float | None = None,
                 kind: str = "drive", info: dict | None = None, speed_m_s: float = 0.2,
                 turn_rate_rad_s: float = 0.8, persist: bool = True) -> int:
        """Join views ``a`` and ``b`` by a traversable path; returns the edge id.

        ``rel_pose`` (dx, dy, dtheta) is ``b``'s base pose in ``a``'s base
        frame; by default it comes from their odometry poses. ``length_m``
        defaults to the straight distance and ``time_s`` to driving it at
        ``speed_m_s`` plus turning ``|dtheta|`` at ``turn_rate_rad_s``.
        ``persist=False`` adds the edge to this object's graph only (a
        negative id), leaving the store as it is (e.g. on a read-only memory).
        """
        if persist:
            self._writable()
        for v in (a, b):
            if v not in self._views:
                raise InvalidInputError(f"no view {v} in this memory")
        if rel_pose is None:
            rel_pose = compose(inverse(self._views[a]["odom_pose"]), self._views[b]["odom_pose"])
        rel = np.asarray(rel_pose, float)
        if length_m is None:
            length_m = float(math.hypot(rel[0], rel[1]))
        if time_s is None:
            time_s = length_m / speed_m_s + abs(float(rel[2])) / turn_rate_rad_s
        if persist:
            eid = self.db.add_edge(a, b, rel, length_m=length_m, time_s=time_s, kind=kind, info=info)
        else:
            eid = -1 - sum(1 for *_, k in self.graph.edges(keys=True) if k < 0)
        self._add_graph_edge(eid, a, b, rel, length_m, time_s, kind, info or {})
        return eid

    def remove_edge(self, edge_id: int) -> None:
        """Forget one edge of the graph (and the store); InvalidInputError when there is none of that id."""
        self._writable()
        for a, b, k in self.graph.edges(keys=True):
            if k == edge_id:
                self.db.remove_edge(edge_id)
                self.graph.remove_edge(a, b, key=k)
                self._route_pair(a, b)
                return
        raise InvalidInputError(f"no edge {edge_id} in this memory")

    def set_edge_cost(self, edge_id: int, *, length_m: float, time_s: float) -> None:
        """Replace one edge's length (m) and time (s) in the graph and the store."""
        self._writable()
        for a, b, k, d in self.graph.edges(keys=True, data=True):
            if k == edge_id:
                self.db.set_edge_cost(edge_id, length_m=length_m, time_s=time_s)
                d["length_m"], d["time_s"] = float(length_m), float(time_s)
                self._route_pair(a, b)
                return
        raise InvalidInputError(f"no edge {edge_id} in this memory")

    def set_edge_info(self, edge_id: int, info: dict) -> None:
        """Replace one edge's ``info`` in the graph and the store."""
        self._writable()
        for a, b, k, d in self.graph.edges(keys=True, data=True):
            if k == edge_id:
                self.db.set_edge_info(edge_id, info)
                d["info"] = dict(info)
                return
        raise InvalidInputError(f"no edge {edge_id} in this memory")

    def put_floor_map(self, floor_map: FloorMap) -> None:
        """Store the explorer's floor map (one per memory; replaces the previous one)."""
        self._writable()
        self.db.put_model(FLOOR_MAP, {"origin_m": [float(v) for v in floor_map.origin_m],
                                      "resolution_m": float(floor_map.resolution_m), "frame": "F"},
                          {"state": np.ascontiguousarray(floor_map.state)})

    def floor_map(self) -> FloorMap | None:
        """The stored floor map, or None when the memory has none (StoreError when it cannot be read)."""
        st = self.db.model(FLOOR_MAP)
        if st is None:
            return None
        params, arrays = st
        try:
            return FloorMap(arrays["state"], tuple(params["origin_m"]), float(params["resolution_m"]))
        except (KeyError, TypeError, ValueError, InvalidInputError) as exc:
            raise StoreError(f"{self.db.path}: the stored floor map cannot be read ({type(exc).__name__}: {exc})") from None

    def neighbours(self, view_id: int) -> list[int]:
        if view_id not in self.graph:
            raise InvalidInputError(f"no view {view_id} in this memory")
        return sorted(self.graph.neighbors(view_id))

    # ------------------------------------------------------------ appearance and retrieval
    def fit_appearance(self, names=("kpca", "pca")) -> None:
        """Fit the landmark appearance models on the stored landmarks and
        store them (:func:`fit_appearance_models`), in one transaction."""
        self._writable()
        models = fit_appearance_models(self, names)
        with self.db.transaction():
            for name, m in models.items():
                self.db.put_model(name, *model_state(m))
        for name, m in models.items():
            self._models[name] = m
            self.change_log.append(("model", name))

    def stored_model(self, name: str):
        """The stored appearance model ``name`` (``"kpca"``, ``"ikpca"`` or ``"pca"``), or None."""
        return self._models.get(name)

    def stored_vocabulary(self) -> tuple[Vocabulary, int] | None:
        """The stored visual words of ``hybrid`` and how many views they were learned from, or None."""
        return self._vocabulary

    def set_model(self, name: str, model) -> None:
        """Replace a model (e.g. after an incremental update) and store it."""
        self._writable()
        self.db.put_model(name, *model_state(model))
        self._models[name] = model
        self.change_log.append(("model", name))

    def build_index(self, models=("kpca", "pca")) -> dict:
        """Learn and store what retrieval needs beyond the per-view arrays:
        the landmark appearance models ``models`` (KPCA and PCA, Sect. 2.3)
        and the visual words of ``hybrid``, learned from all stored views'
        features (one transaction). The explicit step that makes a memory
        ready for :class:`~visnav.localization.Localizer` without it having
        to build them on every start; returns what was built."""
        self._writable()
        if not self._ids:
            raise LocalizationError("the memory is empty: nothing to build an index from")
        fitted = fit_appearance_models(self, models) if models else {}
        hybrid = HybridRetrieval.from_parts(self.config.retrieval, np.stack([self._descriptors[i] for i in self._ids]),
                                            [self.features(i) for i in self._ids])
        vocab = hybrid.vocabulary_ if hybrid.words_ is not None else None
        with self.db.transaction():
            for name, m in fitted.items():
                self.db.put_model(name, *model_state(m))
            if vocab is not None:
                params, arrays = vocab.state()
                self.db.put_model("vocabulary", {**params, "views": len(self._ids)}, arrays)
        for name, m in fitted.items():
            self._models[name] = m
            self.change_log.append(("model", name))
        if vocab is not None:
            self._vocabulary = (vocab, len(self._ids))
            self.change_log.append(("model", "vocabulary"))
        return {"models": sorted(fitted), "vocabulary_words": 0 if vocab is None else len(vocab),
                "views": len(self._ids)}

    def stats(self) -> dict:
        """Counts for reports."""
        return {"views": len(self), "places": len({v["place"] for v in self._views.values()}),
                "edges": self.graph.number_of_edges(),
                "components": nx.number_connected_components(self.graph) if len(self.graph) else 0,
                "models": sorted(self._models), "poses": self._poses_source}

