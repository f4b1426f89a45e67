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

Localization (Sect. 4.2) retrieves the most similar stored view with one of
:data:`METHODS`: ``hybrid`` (default), ``kpca`` or ``pca`` (the thesis's
landmark voting over that appearance model), or ``orb`` (match counting).

When the camera's height and tilt are known (they are for the thesis's
robot), ``hybrid`` adds a metric check (``floor_rerank``): the query's floor
is registered on the first candidates, each registration places the query
in the memory's frame, the views those placements put nearest are
registered too, registrations that place the query far from where the
strongest one does are dropped (``floor_consensus_m``: a floor that repeats
matches at the wrong place too), and the view whose camera is nearest the
measured query pose (``|t| + 0.5 m/rad |dtheta|``) wins (:meth:`VisualExperience._floor_check`);
its planar relative pose is returned with the result.
``floor_method="birdseye"`` (default) registers metric top views of the
floor (:mod:`visnav.vision.birdseye`); ``"perspective"`` puts the
perspective images' matched features on the floor
(:func:`~visnav.geometry.ground.floor_points`, eqs. 3.2-3.3) and fits a
rigid 2-D motion to them (``cv2.estimateAffinePartial2D``, RANSAC, scale
within 15 % of 1). When no candidate's floor registers, the query's floor
is registered on the other views as well (``floor_search_max``). The
README's localization results give the rates on worlds not used while
developing: 0.78-0.94 beside a teach route and 0.97-1.00 on it; landmark
voting alone (``kpca``, ``pca``) gets 0.19-0.39 beside it on the seed 7 worlds.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field

import networkx as nx
import numpy as np

from visnav.appearance.global_descriptor import global_descriptor
from visnav.appearance.landmarks import LandmarkConfig, extract_landmarks
from visnav.appearance.models import make_model, model_from_state, model_state
from visnav.appearance.retrieval import (FeatureMatchRetrieval, HybridConfig, HybridRetrieval, LandmarkVoting, Ranking,
                                         local_features)
from visnav.appearance.vocabulary import Vocabulary
from visnav.errors import DegenerateGeometryError, InvalidInputError, LocalizationError, NoPathError
from visnav.geometry.camera import CameraIntrinsics
from visnav.geometry.estimation import HomographyFit, estimate_homography
from visnav.geometry.homography import HomographySolution, decompose
from visnav.geometry.pose import compose, inverse, wrap_angle
from visnav.memory.store import ImageDatabase, StoredView
from visnav.vision.features import FeatureConfig, Features, match

__all__ = ["METHODS", "ExperienceConfig", "Localization", "RelativeView", "VisualExperience",
           "consistent_registrations"]

METHODS = ("hybrid", "kpca", "pca", "orb")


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
    heading_weight_m_per_rad: float = 0.5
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
            if "vocabulary" in r:  # stores written before the visual words lack it: the defaults apply
                from visnav.appearance.vocabulary import VocabularyConfig  # noqa: PLC0415

                r["vocabulary"] = VocabularyConfig(**r["vocabulary"])
            rest = {k: v for k, v in d.items() if k not in ("retrieval", "landmarks")}
            return cls(**rest, landmarks=LandmarkConfig(**d["landmarks"]), retrieval=HybridConfig(**r))
        except (KeyError, TypeError) as exc:
            raise InvalidInputError(f"stored experience configuration is incomplete: {exc}") from exc


def consistent_registrations(fixes: dict, cams: dict, radius_m: float) -> dict:
    """The floor registrations of one query that agree on where it is.

    ``fixes``: view id -> (pose (3,) of the view's camera ground frame in the
    query's, m and rad; inliers); ``cams``: view id -> that camera's planar
    pose (3,) in the memory frame ``M``. Each registration places the query
    camera in ``M`` at ``cams[v] o fixes[v][0]^-1``; the registrations that
    place it within ``radius_m`` of where the strongest one (most inliers)
    does are returned. ``radius_m`` 0 or fewer than two registrations:
    ``fixes`` unchanged.

    The anchor is the strongest registration, not the placement that most
    registrations' inliers add up to: several views of one place all match
    a floor that repeats there, so their sum outvoted a true registration
    of 392 inliers on a lab-open teach memory (seed 9), while no case of
    weak true registrations outvoting a strong false one was seen.
    """
    if radius_m <= 0 or len(fixes) < 2:
        return fixes
    at = {v: compose(cams[v], inverse(f[0]))[:2] for v, f in fixes.items()}
    anchor = max(fixes, key=lambda v: fixes[v][1])
    return {w: f for w, f in fixes.items() if math.dist(at[anchor], at[w]) <= radius_m}


@dataclass(frozen=True)
class Localization:
    """Result of :meth:`VisualExperience.localize`.

    ``view_id`` is the retrieved view, ``similarity`` its degree in [0, 1]
    (landmark voting: eq. 4.1's sum per query landmark; hybrid: whole-image
    descriptor similarity), ``candidates`` the view ids best first,
    ``matches`` the feature matches of each candidate where the method counts
    them.
    """

    view_id: int
    similarity: float
    candidates: np.ndarray
    similarities: np.ndarray
    matches: np.ndarray | None
    method: str
    #: planar pose (x, y, theta) of the retrieved view's camera in the query
    #: camera's ground frame (m, rad), from the floor check; None without one
    ground_pose: np.ndarray | None = None
    floor_inliers: int = 0


@dataclass(frozen=True)
class RelativeView:
    """Relative pose of a query image to a stored view by homography (Sect. 4.3).

    ``fit.H`` is ``H_query_from_view`` (pixels); ``solutions`` its Euclidean
    decompositions ``(R, t/d, n)`` that keep the matched points in front of
    both cameras (at most two remain; choosing one needs a prior, e.g. the
    floor-free wall normal, see :mod:`visnav.control.unicycle`).
    """

    view_id: int
    fit: HomographyFit
    n_matches: int
    solutions: list[HomographySolution]
    pts_view: np.ndarray
    pts_query: np.ndarray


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
        self._hybrid: HybridRetrieval | None = None
        #: the visual words of ``hybrid`` and how many views they were learned from
        self._vocabulary: tuple[Vocabulary, int] | None = None
        self._voting: dict[str, LandmarkVoting] = {}
        self._models: dict[str, object] = {}
        self._floor_matchers: dict = {}  # BirdsEyeConfig -> FloorMatcher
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
    def open(cls, path: str | os.PathLike) -> "VisualExperience":
        """Open a store and load views, derived arrays, graph and models.

        Views stored without derived arrays (a plain image database) get them
        computed and written on opening.
        """
        db = ImageDatabase.open(path)
        try:
            stored = db.config.get("experience")
            exp = cls(db, ExperienceConfig.from_dict(stored) if stored else ExperienceConfig())
            exp._load()
        except BaseException:
            db.close()
            raise
        return exp

    def _load(self) -> None:
        arrays = {name: self.db.arrays_named(name) for name in
                  ("landmarks", "landmark_xy", "kp_xy", "kp_desc", "global")}
        self._odometry = self.db.arrays_named("odometry_pose")
        self._poses_source = self.db.poses_source
        missing = []
        for v in self.db.views():
            if v.id not in arrays["global"]:
                missing.append(v)
                continue
            self._remember(v, arrays["landmarks"][v.id], arrays["landmark_xy"][v.id],
                           Features(arrays["kp_xy"][v.id], arrays["kp_desc"][v.id], self._norm()),
                           arrays["global"][v.id])
        with self.db.transaction():
            for v in missing:
                derived = self._derive(v.image)
                self.db.put_view_arrays(v.id, derived)
                self._remember_derived(v, derived)
        for e in self.db.edges():
            self._add_graph_edge(e.id, e.a, e.b, e.rel_pose, e.length_m, e.time_s, e.kind, e.info)
        for name in ("kpca", "pca"):
            st = self.db.model(name)
            if st is not None:
                self._models[name] = model_from_state(*st)
        st = self.db.model("vocabulary")
        if st is not None:
            self._vocabulary = (Vocabulary.from_state(*st), int(st[0].get("views", 0)))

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

    def _check_image(self, image: np.ndarray) -> np.ndarray:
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

    def _remember(self, v: StoredView, landmarks, landmark_xy, feats: Features, desc) -> None:
        if v.id not in self._views:
            self._ids.append(v.id)
        self._views[v.id] = {"odom_pose": v.odom_pose, "pan_rad": v.pan_rad, "tilt_rad": v.tilt_rad,
                             "place": v.place, "facing": v.facing, "timestamp_s": v.timestamp_s}
        self._landmarks[v.id] = landmarks
        self._landmark_xy[v.id] = landmark_xy
        self._features[v.id] = feats
        self._descriptors[v.id] = desc
        self.graph.add_node(v.id, place=v.place, facing=v.facing, odom_pose=tuple(map(float, v.odom_pose)))
        if self._hybrid is not None and len(self._hybrid.features_) == len(self._ids) - 1:
            self._hybrid.add([], descriptors=desc[None, :], features=[feats])  # a new view: appended, no rebuild
        else:
            self._hybrid = None
        self._voting.clear()

    def add_view(self, image: np.ndarray, odom_pose, *, pan_rad: float = 0.0, tilt_rad: float = 0.0,
                 timestamp_s: float = 0.0, place: int = 0, facing: str = "front") -> int:
        """Store one view and what is derived from it (one transaction); returns its id.

        ``image``: uint8 ``(H, W, 3)`` RGB of the memory's camera size;
        ``odom_pose``: ``(x, y, theta)`` of the base in frame F (m, rad).
        """
        img = self._check_image(image)
        derived = self._derive(img)
        view = {"image": img, "odom_pose": odom_pose, "pan_rad": pan_rad, "tilt_rad": tilt_rad,
                "timestamp_s": timestamp_s, "place": place, "facing": facing}
        with self.db.transaction():
            (vid,) = self.db.add_views([view])
            self.db.put_view_arrays(vid, derived)
        sv = StoredView(vid, img, np.asarray(odom_pose, float), pan_rad, tilt_rad, timestamp_s, place, facing)
        self._remember_derived(sv, derived)
        return vid

    def replace_view(self, view_id: int, image: np.ndarray, odom_pose=None, **kw) -> None:
        """Replace a view's image (and optionally pose) keeping its id and edges (Ch. 5)."""
        if view_id not in self._views:
            raise InvalidInputError(f"no view {view_id} in this memory")
        img = self._check_image(image)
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
        for matcher in self._floor_matchers.values():
            matcher.forget(view_id)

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

    def features(self, view_id: int) -> Features:
        """The view's stored local features (pixels of the image upscaled to
        ``retrieval.min_width``, see :func:`~visnav.appearance.retrieval.local_features`)."""
        return self._features[view_id]

    # ------------------------------------------------------------ graph
    def _add_graph_edge(self, eid, a, b, rel, length, time_s, kind, info) -> None:
        self.graph.add_edge(a, b, key=eid, a=a, b=b, rel_pose=np.asarray(rel, float), length_m=float(length),
                            time_s=float(time_s), kind=kind, info=info)

    def add_edge(self, a: int, b: int, rel_pose=None, *, length_m: float | None = None, time_s: float | None = None,
                 kind: str = "drive", info: dict | None = None, speed_m_s: float = 0.2,
                 turn_rate_rad_s: float = 0.8) -> int:
        """Join views ``a`` and ``b`` by a traversable path; returns the edge id.

        ``rel_pose`` (dx, dy, dtheta) is ``b``'s base pose in ``a``'s base
        frame; by default it comes from their odometry poses. ``length_m``
        defaults to the straight distance and ``time_s`` to driving it at
        ``speed_m_s`` plus turning ``|dtheta|`` at ``turn_rate_rad_s``.
        """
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
        eid = self.db.add_edge(a, b, rel, length_m=length_m, time_s=time_s, kind=kind, info=info)
        self._add_graph_edge(eid, a, b, rel, length_m, time_s, kind, info or {})
        return eid

    def neighbours(self, view_id: int) -> list[int]:
        if view_id not in self.graph:
            raise InvalidInputError(f"no view {view_id} in this memory")
        return sorted(self.graph.neighbors(view_id))

    def path(self, start: int, goal: int, weight: str = "length_m") -> list[int]:
        """Cheapest sequence of views from ``start`` to ``goal`` (Dijkstra, networkx).

        ``weight`` is ``"length_m"`` or ``"time_s"``. Raises NoPathError when
        the graph does not join them.
        """
        if weight not in ("length_m", "time_s"):
            raise InvalidInputError(f"weight must be 'length_m' or 'time_s', got {weight!r}")
        for v in (start, goal):
            if v not in self.graph:
                raise InvalidInputError(f"no view {v} in this memory")
        try:
            return [int(v) for v in nx.dijkstra_path(self.graph, start, goal, weight=weight)]
        except nx.NetworkXNoPath:
            comp = nx.node_connected_component(self.graph, start)
            raise NoPathError(f"no path from view {start} to view {goal}: the graph joins view {start} "
                              f"to {len(comp) - 1} other views, none of them {goal}") from None

    def edge_between(self, a: int, b: int, weight: str = "length_m") -> dict:
        """The cheapest edge joining a and b, with ``rel_pose`` turned to read a -> b."""
        data = self.graph.get_edge_data(a, b)
        if not data:
            raise NoPathError(f"views {a} and {b} are not joined by an edge")
        e = dict(min(data.values(), key=lambda d: d[weight]))
        if e["a"] != a:
            e["rel_pose"] = inverse(e["rel_pose"])
            e["a"], e["b"] = a, b
        return e

    # ------------------------------------------------------------ appearance and retrieval
    def fit_appearance(self, names=("kpca", "pca")) -> None:
        """Fit the landmark appearance models on the stored landmarks and store them."""
        if not self._ids:
            raise LocalizationError("the memory is empty: no views to learn an appearance model from")
        V = np.vstack([self._landmarks[i] for i in self._ids])
        if len(V) < max(2, self.config.n_components):
            raise LocalizationError(f"only {len(V)} landmarks in the memory; need >= {self.config.n_components}")
        rng = np.random.default_rng(0)
        sample = V if len(V) <= self.config.max_fit_samples else V[rng.choice(len(V), self.config.max_fit_samples,
                                                                              replace=False)]
        with self.db.transaction():
            for name in names:
                m = make_model(name, self.config.n_components).fit(sample)
                self.db.put_model(name, *model_state(m))
                self._models[name] = m
        self._voting.clear()

    def model(self, name: str):
        """A fitted appearance model (``"kpca"`` or ``"pca"``)."""
        if name not in self._models:
            self.fit_appearance((name,))
        return self._models[name]

    def set_model(self, name: str, model) -> None:
        """Replace a model (e.g. after an incremental update) and store it."""
        self.db.put_model(name, *model_state(model))
        self._models[name] = model
        self._voting.pop(name, None)

    def _retriever(self, method: str):
        if not self._ids:
            raise LocalizationError("the memory is empty: no views to localize against")
        if method == "hybrid":
            # the visual words are relearned whenever the memory has doubled since they were learned
            stale = self._vocabulary is not None and len(self._ids) >= 2 * max(self._vocabulary[1], 1)
            if self._hybrid is None or stale:
                D = np.stack([self._descriptors[i] for i in self._ids])
                vocab = None if self._vocabulary is None or stale else self._vocabulary[0]
                self._hybrid = HybridRetrieval.from_parts(self.config.retrieval, D,
                                                          [self._features[i] for i in self._ids], vocabulary=vocab)
                learned = self._hybrid.vocabulary_ if self._hybrid.words_ is not None else None
                if learned is not None and learned is not vocab:
                    params, arrays = learned.state()
                    self.db.put_model("vocabulary", {**params, "views": len(self._ids)}, arrays)
                    self._vocabulary = (learned, len(self._ids))
            return self._hybrid
        if method == "orb":
            rc = self.config.retrieval
            return FeatureMatchRetrieval.from_features([self._features[i] for i in self._ids], rc.features,
                                                       rc.min_width)
        if method in ("kpca", "pca"):
            if method not in self._voting:
                v = LandmarkVoting(self.model(method), k=self.config.voting_k, landmarks=self.config.landmarks)
                self._voting[method] = v.fit_vectors([self._landmarks[i] for i in self._ids], fit_model=False)
            return self._voting[method]
        raise InvalidInputError(f"unknown localization method {method!r}; choose one of {', '.join(METHODS)}")

    def rank(self, image: np.ndarray, method: str | None = None) -> Ranking:
        """Ranking over internal view indices (``view_ids`` order)."""
        method = method or self.config.method
        img = self._check_image(image)
        return self._retriever(method).rank(img)

    def localize(self, image: np.ndarray, method: str | None = None) -> Localization:
        """Retrieve the stored view most like ``image`` (Sect. 4.2).

        Raises LocalizationError for an empty memory, InvalidInputError for
        an image of the wrong size or dtype.
        """
        method = method or self.config.method
        rk = self.rank(image, method)
        ids = np.array(self._ids, dtype=np.int64)[rk.views]
        loc = Localization(int(ids[0]), float(rk.similarity[0]), ids, rk.similarity, rk.matches, method)
        if method == "hybrid" and self.config.floor_rerank and self.camera_height_m is not None:
            return self._floor_check(image, loc)
        return loc

    def query_features(self, image: np.ndarray) -> Features:
        """The local features of a query image, as the stored views' were made
        (pass them to :meth:`matched_pixels` to match one query against several views)."""
        rc = self.config.retrieval
        return local_features(self._check_image(image), rc.features, rc.min_width)

    def matched_pixels(self, view_id: int, image: np.ndarray, query_features: Features | None = None):
        """Putative matches between stored view ``view_id`` and ``image``, as
        (view pixels (M, 2), query pixels (M, 2)) in the camera's own pixels
        (features are detected on the upscaled image, see ``local_features``)."""
        if view_id not in self._features:
            raise InvalidInputError(f"no view {view_id} in this memory")
        rc = self.config.retrieval
        fq = query_features if query_features is not None else self.query_features(image)
        fv = self._features[view_id]
        pairs = match(fv, fq, rc.features)
        scale = self.intrinsics.width / max(rc.min_width, self.intrinsics.width)
        return (fv.xy[pairs[:, 0]].astype(np.float64) * scale, fq.xy[pairs[:, 1]].astype(np.float64) * scale)

    def floor_relative_pose(self, view_id: int, image: np.ndarray, query_features: Features | None = None):
        """Planar pose (x, y, theta) of view ``view_id``'s camera in the ground
        frame of the camera that took ``image``, from matched floor features,
        and the inlier count; ``(None, n)`` when the floor does not agree.

        Needs the camera height and tilt (see :meth:`create`).
        """
        import cv2  # noqa: PLC0415

        from visnav.geometry.ground import floor_points  # noqa: PLC0415

        if self.camera_height_m is None:
            raise InvalidInputError("this memory does not know its camera's height and tilt")
        cfg = self.config
        pv, pq = self.matched_pixels(view_id, image, query_features)
        if len(pv) < cfg.floor_min_inliers:
            return None, 0
        K = self.intrinsics.K
        h, tilt = self.camera_height_m, self.camera_tilt_rad
        gv, okv = floor_points(pv, K, h, tilt, cfg.floor_max_range_m)
        gq, okq = floor_points(pq, K, h, tilt, cfg.floor_max_range_m)
        ok = okv & okq
        if ok.sum() < cfg.floor_min_inliers:
            return None, int(ok.sum())
        M, inl = cv2.estimateAffinePartial2D(gv[ok], gq[ok], method=cv2.RANSAC,
                                             ransacReprojThreshold=cfg.floor_threshold_m, maxIters=2000,
                                             confidence=0.999)
        n_in = 0 if inl is None else int(inl.sum())
        if M is None or n_in < cfg.floor_min_inliers:
            return None, n_in
        if abs(math.hypot(M[0, 0], M[1, 0]) - 1.0) > cfg.floor_scale_tolerance:
            return None, n_in
        return np.array([M[0, 2], M[1, 2], math.atan2(M[1, 0], M[0, 0])]), n_in

    def floor_matcher(self, config=None):
        """The bird's-eye floor registration of this memory's camera
        (:class:`~visnav.vision.birdseye.FloorMatcher` with ``config``, a
        :class:`~visnav.vision.birdseye.BirdsEyeConfig`, default settings if
        None), one per configuration, the views' top views cached in it;
        needs the camera height and tilt."""
        if self.camera_height_m is None:
            raise InvalidInputError("this memory does not know its camera's height and tilt")
        from visnav.vision.birdseye import BirdsEye, BirdsEyeConfig, FloorMatcher  # noqa: PLC0415

        config = config or BirdsEyeConfig()
        if config not in self._floor_matchers:
            K = self.intrinsics
            self._floor_matchers[config] = FloorMatcher(BirdsEye(K.K, K.width, K.height, self.camera_height_m,
                                                                 self.camera_tilt_rad, config),
                                                        max_references=self.config.floor_cache_views)
        return self._floor_matchers[config]

    def _floor_pose(self, vid: int, image: np.ndarray, fq: Features | None):
        if self.config.floor_method == "perspective":
            return self.floor_relative_pose(vid, image, fq)
        reg = self.floor_matcher().register(vid, lambda: self.view(vid).image, image)
        return reg.pose, reg.inliers

    def camera_ground_pose(self, view_id: int) -> np.ndarray:
        """Planar pose (x, y, psi) of a view's camera ground frame in the
        memory frame ``M`` (m, rad): the stored base pose composed with the
        head's offset ``(camera_forward_m, 0, pan)``, shape (3,)."""
        inf = self.info(view_id)
        return compose(np.asarray(inf["odom_pose"], float),
                       np.array([self.camera_forward_m, 0.0, float(inf["pan_rad"])]))

    def _floor_check(self, image: np.ndarray, loc: Localization) -> Localization:
        """The metric check of ``hybrid``: which stored view is nearest the
        query camera (``|dp| + heading_weight_m_per_rad |dpsi|``), measured
        on the floor rather than guessed from appearance, which cannot tell a
        view from its neighbours on a route.

        1. Register the query's floor on the first ``floor_candidates``. When
           none registers, register it on up to ``floor_search_max`` more
           views (the rest of the ranking, then the others): the appearance
           shortlist missed the place. On the seed 7 worlds this found the
           nearest view for one more query beside the route in each lab and
           left the other query sets' rates as they were.
        2. Each registration places the query in ``M`` through the registered
           view's stored pose; the ``floor_probes`` views nearest those
           placements that were not registered yet are registered too (the
           memory's odometry may have drifted between passes through a
           place, so a placement only proposes, the registration measures).
        3. Registrations that disagree on where the query is are dropped
           (after the probes): each registration
           places the query in ``M``, and only those within
           ``floor_consensus_m`` of the strongest one's placement stay
           (:func:`consistent_registrations`). A false match on a repeating
           floor puts the query metres away, often at a small claimed
           distance, so the nearest claim alone would trust it. Then
           registrations with fewer than ``floor_keep_ratio`` of the
           strongest one's inliers are dropped (false matches are weak).
           The answer is the view nearest the query: a
           registered view by its registration, or a view within
           ``floor_hops`` graph edges of a registered one (where the stored
           odometry is consistent) through the stored poses, by a margin of
           ``floor_placed_margin_m``; ``floor_hops_loop_closed`` edges when
           loop closure corrected the stored poses (:attr:`poses_loop_closed`),
           which then agree across visits. Its similarity is 0 when it was
           not among the ranked candidates.
        """
        cfg = self.config
        rc = cfg.retrieval
        fq = local_features(image, rc.features, rc.min_width) if cfg.floor_method == "perspective" else None
        fixes = {}  # view id -> (its camera in the query's ground frame, inliers)
        tried = set()

        def register(vid):
            tried.add(vid)
            pose, n_in = self._floor_pose(vid, image, fq)
            if pose is not None:
                fixes[vid] = (np.asarray(pose, float), n_in)

        for vid in loc.candidates[: cfg.floor_candidates]:
            register(int(vid))
        if not fixes and cfg.floor_search_max > 0:
            rest = [int(v) for v in loc.candidates[cfg.floor_candidates:]]
            listed = {int(v) for v in loc.candidates}
            rest += [v for v in self._ids if v not in listed]
            for vid in rest[: cfg.floor_search_max]:
                register(vid)
        if not fixes:
            return loc

        def cost(pose):
            return math.hypot(pose[0], pose[1]) + cfg.heading_weight_m_per_rad * abs(wrap_angle(pose[2]))

        cams = {v: self.camera_ground_pose(v) for v in self._ids}

        placements: dict[int, dict] = {}

        def seen_from(r):  # every view's camera in the query's ground frame, placed through view r
            if r not in placements:
                q_M = compose(cams[r], inverse(fixes[r][0]))
                placements[r] = {v: compose(inverse(q_M), c) for v, c in cams.items()}
            return placements[r]

        if cfg.floor_probes > 0:
            proposals = {}
            for r in list(fixes):
                for v, pv in seen_from(r).items():
                    if v not in tried and (v not in proposals or cost(pv) < proposals[v]):
                        proposals[v] = cost(pv)
            for v in sorted(proposals, key=proposals.get)[: cfg.floor_probes]:
                register(v)
        # after the probes, which every registration proposes (a false one's too: the true place may be
        # among its proposals, and dropping it first lost a 392-inlier registration of the nearest view)
        fixes = consistent_registrations(fixes, cams, cfg.floor_consensus_m)
        # a registration far weaker than the strongest is most likely a false match on a repeating floor
        strongest = max(n for _, n in fixes.values())
        fixes = {v: f for v, f in fixes.items() if f[1] >= cfg.floor_keep_ratio * strongest}
        best = {v: (cost(p), p, n) for v, (p, n) in fixes.items()}  # view -> (distance, pose, inliers)
        hops = cfg.floor_hops_loop_closed if self.poses_loop_closed else cfg.floor_hops
        for r, (_, n) in fixes.items():
            if hops <= 0 or r not in self.graph:
                continue
            placed = seen_from(r)
            for v in nx.single_source_shortest_path_length(self.graph, r, cutoff=hops):
                c = cost(placed[v]) + cfg.floor_placed_margin_m  # measured beats placed when about as near
                if v not in fixes and (v not in best or c < best[v][0]):
                    best[v] = (c, placed[v], n)
        vid = min(best, key=lambda v: best[v][0])
        _, pose, n_in = best[vid]
        hit = np.flatnonzero(loc.candidates == vid)
        if len(hit) == 0:  # the nearest view was not ranked: it goes first, with no appearance similarity
            m = None if loc.matches is None else np.r_[0, loc.matches]
            return Localization(vid, 0.0, np.r_[vid, loc.candidates], np.r_[0.0, loc.similarities], m, loc.method,
                                pose, n_in)
        k = int(hit[0])
        order = np.r_[k, np.delete(np.arange(len(loc.candidates)), k)]
        return Localization(vid, float(loc.similarities[k]), loc.candidates[order], loc.similarities[order],
                            None if loc.matches is None else loc.matches[order], loc.method, pose, n_in)

    def relative_pose(self, view_id: int, image: np.ndarray, *, threshold_px: float = 3.0) -> RelativeView:
        """Homography from stored view ``view_id`` to ``image`` and its decompositions.

        Raises DegenerateGeometryError when the two share too few consistent
        matches (fewer than 8 inliers).
        """
        a, b = self.matched_pixels(view_id, image)
        fit = estimate_homography(a, b, threshold_px=threshold_px)
        sols = decompose(fit.H, self.intrinsics.K, a[fit.inliers])
        if not sols:
            raise DegenerateGeometryError(f"the homography to view {view_id} has no physically valid decomposition")
        return RelativeView(view_id, fit, len(a), sols, a[fit.inliers], b[fit.inliers])

    def stats(self) -> dict:
        """Counts for reports."""
        return {"views": len(self), "places": len({v["place"] for v in self._views.values()}),
                "edges": self.graph.number_of_edges(),
                "components": nx.number_connected_components(self.graph) if len(self.graph) else 0,
                "models": sorted(self._models), "poses": self._poses_source}

