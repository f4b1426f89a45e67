"""The :class:`Localizer`: retrieval, the floor check and relative poses over
one visual memory, which it never writes to.

Localization (Sect. 4.2) retrieves the most similar stored view with one of
:data:`METHODS`: ``hybrid`` (default), ``kpca``, ``ikpca`` or ``pca`` (the
thesis's landmark voting over that appearance model; ``ikpca`` the
incremental KPCA that learning updates, Sect. 5.4.1), ``orb`` (match
counting over the stored ORB features) or ``sift`` (the thesis's SIFT
matcher, Sect. 5.5: SIFT match counts, its features computed here from the
views' images when first used).

When the camera's height and tilt are known (they are for the thesis's
robot), ``hybrid`` adds a metric check (``floor_rerank``): the query's floor
is registered on the first candidates, each registration places the query
in the memory's frame, the views those placements put nearest are
registered too, registrations that place the query far from where the
strongest one does are dropped (``floor_consensus_m``: a floor that repeats
matches at the wrong place too), and the view whose camera is nearest the
measured query pose (``|t| + 0.5 m/rad |dtheta|``) wins
(:meth:`Localizer.floor_check`); its planar relative pose is returned with
the result. ``floor_method="birdseye"`` (default) registers metric top views
of the floor (:mod:`visnav.vision.birdseye`); ``"perspective"`` puts the
perspective images' matched features on the floor
(:func:`~visnav.geometry.ground.floor_points`, eqs. 3.2-3.3) and fits a
rigid 2-D motion to them (``cv2.estimateAffinePartial2D``, RANSAC, scale
within 15 % of 1). When no candidate's floor registers, the query's floor
is registered on the other views as well (``floor_search_max``).

The localizer follows the memory it was built from: views added to the
memory are appended to its index, replaced views re-index it, and models
stored by :meth:`~visnav.memory.VisualExperience.build_index` or
:meth:`~visnav.memory.VisualExperience.set_model` replace its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import networkx as nx
import numpy as np

from visnav.appearance.retrieval import FeatureMatchRetrieval, HybridRetrieval, LandmarkVoting, Ranking, local_features
from visnav.errors import DegenerateGeometryError, InvalidInputError, LocalizationError
from visnav.geometry.estimation import HomographyFit, estimate_homography, seed_robust_fit
from visnav.geometry.homography import HomographySolution, decompose
from visnav.geometry.pose import compose, inverse, wrap_angle
from visnav.memory.experience import METHODS, ExperienceConfig, VisualExperience, fit_appearance_models
from visnav.vision.features import FeatureConfig, Features, match

#: the thesis's SIFT matcher (Sect. 5.5), method ``"sift"``: ratio-test SIFT match counts against every view
SIFT_MATCHING = FeatureConfig(detector="sift", max_features=1000)

__all__ = ["METHODS", "Localization", "Localizer", "RelativeView", "consistent_registrations"]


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
    a floor that repeats there, so their sum can outvote a true registration
    of several hundred inliers, while weak true registrations outvoting a
    strong false one was not seen.
    """
    if radius_m <= 0 or len(fixes) < 2:
        return fixes
    at = {v: compose(cams[v], inverse(f[0]))[:2] for v, f in fixes.items()}
    anchor = max(fixes, key=lambda v: fixes[v][1])
    return {w: f for w, f in fixes.items() if math.dist(at[anchor], at[w]) <= radius_m}


@dataclass(frozen=True)
class Localization:
    """Result of :meth:`Localizer.localize`.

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


class Localizer:
    """Read-only localization over one :class:`VisualExperience`.

    ``config`` defaults to the memory's own (the settings its views were
    derived with); a different one may change how the memory is searched,
    never what it holds. Nothing here writes to the store.
    """

    def __init__(self, memory: VisualExperience, config: ExperienceConfig | None = None):
        self.memory = memory
        self.config = config or memory.config
        self.config.validate()
        self._hybrid: HybridRetrieval | None = None
        self._hybrid_views = 0  # how many of the memory's views the hybrid index holds
        #: the visual words of ``hybrid`` and how many views they were learned from
        self._vocabulary = memory.stored_vocabulary()
        self._models: dict[str, object] = {}
        self._voting: dict[str, LandmarkVoting] = {}
        self._sift: FeatureMatchRetrieval | None = None  # method "sift": SIFT features of every view, made here
        self._floor_matchers: dict = {}  # BirdsEyeConfig -> FloorMatcher
        self._seen = len(memory.change_log)

    # ------------------------------------------------------------ following the memory
    def _sync(self) -> None:
        """Take in what changed in the memory since the last call."""
        log = self.memory.change_log
        for kind, key in log[self._seen:]:
            if kind == "add":
                self._voting.clear()
                self._sift = None
            elif kind in ("replace", "remove"):
                self._hybrid, self._voting, self._sift = None, {}, None
                for matcher in self._floor_matchers.values():
                    matcher.forget(key)
            elif kind == "model":
                self._models.pop(key, None)
                self._voting.pop(key, None)
                if key == "vocabulary":
                    self._vocabulary, self._hybrid = self.memory.stored_vocabulary(), None
        self._seen = len(log)

    def model(self, name: str):
        """The appearance model ``name`` (``"kpca"``, ``"ikpca"`` or ``"pca"``): the
        memory's stored one, else one fitted here on the stored landmarks
        (kept in this localizer only)."""
        self._sync()
        if name not in self._models:
            stored = self.memory.stored_model(name)
            self._models[name] = stored if stored is not None else fit_appearance_models(
                self.memory, (name,), self.config)[name]
        return self._models[name]

    def _hybrid_retriever(self) -> HybridRetrieval:
        mem = self.memory
        ids = mem.view_ids
        # the visual words are learned again whenever the memory has doubled since they were learned
        stale = self._vocabulary is not None and len(ids) >= 2 * max(self._vocabulary[1], 1)
        if self._hybrid is not None and not stale and self._hybrid_views < len(ids):
            new = ids[self._hybrid_views:]  # views added since: appended, no rebuild
            self._hybrid.add([], descriptors=mem.descriptors(new), features=[mem.features(i) for i in new])
            self._hybrid_views = len(ids)
        if self._hybrid is None or stale:
            vocab = None if self._vocabulary is None or stale else self._vocabulary[0]
            self._hybrid = HybridRetrieval.from_parts(self.config.retrieval, mem.descriptors(ids),
                                                      [mem.features(i) for i in ids], vocabulary=vocab)
            self._hybrid_views = len(ids)
            learned = self._hybrid.vocabulary_ if self._hybrid.words_ is not None else None
            if learned is not None and learned is not vocab:
                self._vocabulary = (learned, len(ids))
        return self._hybrid

    def learned_vocabulary(self):
        """``(Vocabulary, views it was learned from)`` that ``hybrid`` uses, or None."""
        self._sync()
        if self._vocabulary is None and len(self.memory):
            self._hybrid_retriever()
        return self._vocabulary

    def _retriever(self, method: str):
        self._sync()
        if not len(self.memory):
            raise LocalizationError("the memory is empty: no views to localize against")
        if method == "hybrid":
            return self._hybrid_retriever()
        ids = self.memory.view_ids
        if method == "orb":
            rc = self.config.retrieval
            return FeatureMatchRetrieval.from_features([self.memory.features(i) for i in ids], rc.features,
                                                       rc.min_width)
        if method == "sift":  # the memory stores ORB features: SIFT ones are computed from its views once
            if self._sift is None:
                self._sift = FeatureMatchRetrieval(SIFT_MATCHING, self.config.retrieval.min_width).fit(
                    [self.memory.view(i).image for i in ids])
            return self._sift
        if method in ("kpca", "ikpca", "pca"):
            if method not in self._voting:
                v = LandmarkVoting(self.model(method), k=self.config.voting_k, landmarks=self.config.landmarks)
                self._voting[method] = v.fit_vectors([self.memory.landmarks(i) for i in ids], fit_model=False)
            return self._voting[method]
        raise InvalidInputError(f"unknown localization method {method!r}; choose one of {', '.join(METHODS)}")

    # ------------------------------------------------------------ retrieval
    def rank(self, image: np.ndarray, method: str | None = None) -> Ranking:
        """Ranking over internal view indices (``memory.view_ids`` order)."""
        method = method or self.config.method
        img = self.memory.check_image(image)
        return self._retriever(method).rank(img)

    def localize(self, image: np.ndarray, method: str | None = None, *, ranking: Ranking | None = None) -> Localization:
        """Retrieve the stored view most like ``image`` (Sect. 4.2).

        ``image``: uint8 ``(H, W, 3)`` of the memory's camera size;
        ``ranking``: this image's :meth:`rank` with ``method`` when the caller
        has it already (it is not retrieved again). Raises LocalizationError
        for an empty memory, InvalidInputError for an image of the wrong size
        or dtype or an unknown method.
        """
        method = method or self.config.method
        rk = ranking if ranking is not None else self.rank(image, method)
        ids = np.array(self.memory.view_ids, dtype=np.int64)[rk.views]
        loc = Localization(int(ids[0]), float(rk.similarity[0]), ids, rk.similarity, rk.matches, method)
        if method == "hybrid" and self.config.floor_rerank and self.memory.camera_height_m is not None:
            return self.floor_check(image, loc)
        return loc

    def query_features(self, image: np.ndarray) -> Features:
        """The local features of a query image, as the stored views' were made
        (pass them to :meth:`matched_pixels` to match one query against several views)."""
        rc = self.config.retrieval
        return local_features(self.memory.check_image(image), rc.features, rc.min_width)

    def matched_pixels(self, view_id: int, image: np.ndarray, query_features: Features | None = None):
        """Putative matches between stored view ``view_id`` and ``image``, as
        (view pixels (M, 2), query pixels (M, 2)) in the camera's own pixels
        (features are detected on the upscaled image, see ``local_features``)."""
        fv = self.memory.features(view_id)
        rc = self.config.retrieval
        fq = query_features if query_features is not None else self.query_features(image)
        pairs = match(fv, fq, rc.features)
        scale = self.memory.intrinsics.width / max(rc.min_width, self.memory.intrinsics.width)
        return (fv.xy[pairs[:, 0]].astype(np.float64) * scale, fq.xy[pairs[:, 1]].astype(np.float64) * scale)

    # ------------------------------------------------------------ the floor
    def _need_mount(self) -> None:
        if self.memory.camera_height_m is None:
            raise InvalidInputError("this memory does not know its camera's height and tilt")

    def floor_relative_pose(self, view_id: int, image: np.ndarray, query_features: Features | None = None):
        """Planar pose (x, y, theta) of view ``view_id``'s camera in the ground
        frame of the camera that took ``image``, from matched floor features
        (eqs. 3.2-3.3, then a RANSAC similarity fit with its scale within
        ``floor_scale_tolerance`` of 1), and the inlier count; ``(None, n)``
        when the floor does not agree. Needs the camera height and tilt.
        """
        import cv2  # noqa: PLC0415

        from visnav.geometry.ground import floor_points  # noqa: PLC0415

        self._need_mount()
        cfg = self.config
        pv, pq = self.matched_pixels(view_id, image, query_features)
        if len(pv) < cfg.floor_min_inliers:
            return None, 0
        K = self.memory.intrinsics.K
        h, tilt = self.memory.camera_height_m, self.memory.camera_tilt_rad
        gv, okv = floor_points(pv, K, h, tilt, cfg.floor_max_range_m)
        gq, okq = floor_points(pq, K, h, tilt, cfg.floor_max_range_m)
        ok = okv & okq
        if ok.sum() < cfg.floor_min_inliers:
            return None, int(ok.sum())
        seed_robust_fit()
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
        self._need_mount()
        self._sync()
        from visnav.vision.birdseye import BirdsEyeConfig, FloorMatcher  # noqa: PLC0415

        config = config or BirdsEyeConfig()
        if config not in self._floor_matchers:
            self._floor_matchers[config] = FloorMatcher(self.memory.birdseye(config),
                                                        max_references=self.config.floor_cache_views)
        return self._floor_matchers[config]

    def nearest_view(self, camera_M: np.ndarray, *, tilt_rad: float | None = None, exclude=(),
                     forward_m: float | None = None) -> int | None:
        """The stored view whose camera ground pose is nearest ``camera_M``
        ((3,) planar camera pose in ``M``), by ``|dp| + heading_weight_m_per_rad
        |dpsi|``; with ``tilt_rad``, among the views taken at that tilt
        (within 1e-3 rad). ``forward_m``: the pan axis's offset on the base
        to place the stored cameras with (default the memory's). None when no
        view qualifies."""
        best, best_d = None, math.inf
        w = self.config.heading_weight_m_per_rad
        fwd = self.memory.camera_forward_m if forward_m is None else forward_m
        for v in self.memory.view_ids:
            info = self.memory.info(v)
            if v in exclude or (tilt_rad is not None and abs(info["tilt_rad"] - tilt_rad) >= 1e-3):
                continue
            vc = compose(np.asarray(info["odom_pose"], float), np.array([fwd, 0.0, float(info["pan_rad"])]))
            d = math.hypot(vc[0] - camera_M[0], vc[1] - camera_M[1]) + w * abs(float(wrap_angle(vc[2] - camera_M[2])))
            if d < best_d:
                best, best_d = v, d
        return best

    def floor_pose(self, vid: int, image: np.ndarray, query_features: Features | None = None):
        """View ``vid``'s camera ground pose in the ground frame of the camera
        that took ``image`` ((3,), m and rad) by the configured floor
        registration (``floor_method``), and the inlier count; ``(None, n)``
        when the floor does not agree."""
        return self._floor_pose(vid, image, query_features)

    def _floor_pose(self, vid: int, image: np.ndarray, fq: Features | None):
        if self.config.floor_method == "perspective":
            return self.floor_relative_pose(vid, image, fq)
        reg = self.floor_matcher().register(vid, lambda: self.memory.view(vid).image, image)
        return reg.pose, reg.inliers

    def _cost(self, pose) -> float:
        """How far a camera at planar ``pose`` (in the query's ground frame) is from the query."""
        return math.hypot(pose[0], pose[1]) + self.config.heading_weight_m_per_rad * abs(wrap_angle(pose[2]))

    def floor_check(self, image: np.ndarray, loc: Localization) -> Localization:
        """The metric check of ``hybrid``: which stored view is nearest the
        query camera (``|dp| + heading_weight_m_per_rad |dpsi|``), measured
        on the floor rather than guessed from appearance, which cannot tell a
        view from its neighbours on a route.

        1. Register the query's floor on the first ``floor_candidates``. When
           none registers, register it on up to ``floor_search_max`` more
           views (the rest of the ranking, then the others): the appearance
           shortlist missed the place.
        2. Each registration places the query in ``M`` through the registered
           view's stored pose; the ``floor_probes`` views nearest those
           placements that were not registered yet are registered too (the
           memory's odometry may have drifted between passes through a
           place, so a placement only proposes, the registration measures).
        3. Registrations that disagree on where the query is are dropped
           (:func:`consistent_registrations`, ``floor_consensus_m``): a false
           match on a repeating floor puts the query metres away, often at a
           small claimed distance. Then registrations with fewer than
           ``floor_keep_ratio`` of the strongest one's inliers are dropped
           (false matches are weak).
        4. The answer is the view nearest the query: a registered view by its
           registration, or a view within ``floor_hops`` graph edges of a
           registered one through the stored poses, by a margin of
           ``floor_placed_margin_m`` (``floor_hops_loop_closed`` once loop
           closure corrected the poses, which then agree across visits). Its
           similarity is 0 when it was not among the ranked candidates.
        """
        cfg = self.config
        rc = cfg.retrieval
        fq = local_features(image, rc.features, rc.min_width) if cfg.floor_method == "perspective" else None
        fixes: dict[int, tuple[np.ndarray, int]] = {}  # view id -> (its camera in the query's ground frame, inliers)
        tried: set[int] = set()

        def register(vid: int) -> None:
            tried.add(vid)
            pose, n_in = self._floor_pose(vid, image, fq)
            if pose is not None:
                fixes[vid] = (np.asarray(pose, float), n_in)

        for vid in loc.candidates[: cfg.floor_candidates]:
            register(int(vid))
        if not fixes and cfg.floor_search_max > 0:
            listed = {int(v) for v in loc.candidates}
            rest = [int(v) for v in loc.candidates[cfg.floor_candidates:]]
            rest += [v for v in self.memory.view_ids if v not in listed]
            for vid in rest[: cfg.floor_search_max]:
                register(vid)
        if not fixes:
            return loc
        cams = {v: self.memory.camera_ground_pose(v) for v in self.memory.view_ids}
        placements = _Placements(cams, fixes)
        if cfg.floor_probes > 0:
            proposals: dict[int, float] = {}
            for r in list(fixes):
                for v, pv in placements.seen_from(r).items():
                    if v not in tried and (v not in proposals or self._cost(pv) < proposals[v]):
                        proposals[v] = self._cost(pv)
            for v in sorted(proposals, key=proposals.get)[: cfg.floor_probes]:
                register(v)
        # after the probes, which every registration proposes (a false one's too: the true place may be
        # among its proposals, and dropping it first can lose a strong registration of the nearest view)
        fixes = consistent_registrations(fixes, cams, cfg.floor_consensus_m)
        strongest = max(n for _, n in fixes.values())
        fixes = {v: f for v, f in fixes.items() if f[1] >= cfg.floor_keep_ratio * strongest}
        return self._nearest_answer(loc, fixes, placements)

    def _nearest_answer(self, loc: Localization, fixes: dict, placements: "_Placements") -> Localization:
        """Step 4 of :meth:`floor_check`: the view nearest the query among the
        registered views and those placed through them, moved to the front."""
        cfg = self.config
        best = {v: (self._cost(p), p, n) for v, (p, n) in fixes.items()}  # view -> (distance, pose, inliers)
        hops = cfg.floor_hops_loop_closed if self.memory.poses_loop_closed else cfg.floor_hops
        graph = self.memory.graph
        for r, (_, n) in fixes.items():
            if hops <= 0 or r not in graph:
                continue
            placed = placements.seen_from(r)
            for v in nx.single_source_shortest_path_length(graph, r, cutoff=hops):
                c = self._cost(placed[v]) + cfg.floor_placed_margin_m  # measured beats placed when about as near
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

    # ------------------------------------------------------------ relative pose
    def relative_pose(self, view_id: int, image: np.ndarray, *, threshold_px: float = 3.0) -> RelativeView:
        """Homography ``H_query_from_view`` from stored view ``view_id`` to
        ``image`` and its decompositions (Sect. 4.3; Malis and Vargas 2007).

        Raises DegenerateGeometryError when the two share too few consistent
        matches (fewer than 8 inliers) or no decomposition is physically valid.
        """
        a, b = self.matched_pixels(view_id, image)
        fit = estimate_homography(a, b, threshold_px=threshold_px)
        sols = decompose(fit.H, self.memory.intrinsics.K, a[fit.inliers])
        if not sols:
            raise DegenerateGeometryError(f"the homography to view {view_id} has no physically valid decomposition")
        return RelativeView(view_id, fit, len(a), sols, a[fit.inliers], b[fit.inliers])


class _Placements:
    """Every view's camera in the query's ground frame, as placed through
    each registered view ``r`` (computed once per ``r``)."""

    def __init__(self, cams: dict, fixes: dict):
        self.cams, self.fixes, self._cache = cams, fixes, {}

    def seen_from(self, r: int) -> dict:
        if r not in self._cache:
            q_M = compose(self.cams[r], inverse(self.fixes[r][0]))
            q_from_M = inverse(q_M)
            self._cache[r] = {v: compose(q_from_M, c) for v, c in self.cams.items()}
        return self._cache[r]
