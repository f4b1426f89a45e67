"""Retrieval by landmark voting, and the place-recognition evaluation."""

from pathlib import Path

import numpy as np
import pytest
from sklearn.decomposition import PCA

from visnav.appearance.kpca import KernelPCA
from visnav.appearance.retrieval import LandmarkVoting
from visnav.errors import InvalidInputError, LocalizationError
from visnav.experiments.eval_vpr import eval_vpr, load_vpr_set

CORRIDOR = Path(__file__).resolve().parents[3] / "shared" / "data" / "corridor_vpr"


def _photos():
    import skimage
    from PIL import Image

    names = ["camera", "coins", "moon", "page", "astronaut", "coffee", "chelsea", "rocket"]
    out = []
    for n in names:
        p = next((Path(skimage.__file__).parent / "data").glob(f"{n}.*"))
        out.append(np.asarray(Image.open(p).convert("L").resize((320, 240))))
    return out


@pytest.mark.parametrize("model", [KernelPCA(10), PCA(10, random_state=0)])
def test_voting_retrieves_the_same_place_under_small_changes(model):
    refs = _photos()
    index = LandmarkVoting(model).fit(refs)
    rng = np.random.default_rng(0)
    for i, im in enumerate(refs):
        q = np.clip(im.astype(float) * 0.9 + 10 + rng.normal(0, 2, im.shape), 0, 255).astype(np.uint8)
        rk = index.rank(q)
        assert rk.best == i
        assert 0.0 <= rk.similarity[-1] <= rk.similarity[0] <= 1.0


def test_empty_memory_and_unfitted_index():
    with pytest.raises(LocalizationError, match="empty"):
        LandmarkVoting(KernelPCA(5)).fit([])
    with pytest.raises(InvalidInputError, match="not built"):
        LandmarkVoting(KernelPCA(5)).rank(np.zeros((50, 50), np.uint8))


def _vpr_folder(tmp_path, n=3):
    import cv2

    for sub in ("ref", "query"):
        (tmp_path / sub).mkdir(exist_ok=True)
        for i in range(n):
            cv2.imwrite(str(tmp_path / sub / f"{i:03d}.png"), np.full((32, 48), 40 * i, np.uint8))
    return tmp_path / "ref", tmp_path / "query"


def test_bad_ground_truth(tmp_path):
    ref, query = _vpr_folder(tmp_path)
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_vpr_set(ref, query, tmp_path / "nope.csv")
    gt = tmp_path / "gt.csv"
    gt.write_text("a,b\n1,2\n")
    with pytest.raises(InvalidInputError, match="columns"):
        load_vpr_set(ref, query, gt)
    gt.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InvalidInputError, match="not a CSV text file"):
        load_vpr_set(ref, query, gt)
    gt.write_text("query_file,matching_ref_files\nquery/000.png,../../etc/passwd\n")
    with pytest.raises(InvalidInputError, match="not inside"):
        load_vpr_set(ref, query, gt)
    gt.write_text("query_file,matching_ref_files\nquery/000.png,ref/009.png\n")
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_vpr_set(ref, query, gt)
    empty = tmp_path / "empty"
    empty.mkdir()
    gt.write_text("query_file,matching_ref_files\nquery/000.png,ref/000.png\n")
    with pytest.raises(InvalidInputError, match="holds no images"):
        load_vpr_set(empty, query, gt)
    gt.write_text("query_file,matching_ref_files\nquery/000.png,ref/001.png ref/002.png\nquery/001.png,\n")
    refs, queries, truth, unmatched = load_vpr_set(ref, query, gt)
    assert [p.name for p in refs] == ["000.png", "001.png", "002.png"] and truth == [{1, 2}] and unmatched == 1


def test_unreadable_tiny_and_truncated_images_are_refused(tmp_path):
    import cv2

    from visnav.experiments.eval_vpr import read_grey

    (tmp_path / "tiny.png").write_bytes(cv2.imencode(".png", np.zeros((1, 1), np.uint8))[1].tobytes())
    with pytest.raises(InvalidInputError, match="need 16 px"):
        read_grey(tmp_path / "tiny.png")
    jpg = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (64, 64), dtype=np.uint8))[1].tobytes()
    (tmp_path / "cut.jpg").write_bytes(jpg[: len(jpg) // 2])
    with pytest.raises(InvalidInputError, match="cannot read image"):
        read_grey(tmp_path / "cut.jpg")
    (tmp_path / "text.png").write_text("not an image")
    with pytest.raises(InvalidInputError, match="cannot read image"):
        read_grey(tmp_path / "text.png")


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.skipif(not CORRIDOR.is_dir(), reason=f"corridor_vpr not found at {CORRIDOR} (see shared/data/corridor_vpr/SOURCE.md)")
def test_corridor_vpr_report(tmp_path):
    # ``orb`` alone (48 s here) is left to the command; ``hybrid`` is scored by the two-set test below
    methods = ("kpca", "pca", "correlation", "global")
    res = eval_vpr(CORRIDOR / "ref", CORRIDOR / "query", CORRIDOR / "ground_truth.csv", tmp_path / "v.json",
                   methods=methods, progress=False)
    m = res["methods"]
    assert set(m) == set(methods)
    for name, r in m.items():
        assert {"recall@1", "recall@5", "pr_auc", "ms_per_query", "per_query"} <= set(r)
        assert r["recall@1"] > 5 / 111 * 3, name  # well above chance (5 matches among 111)
        assert r["recall@5"] >= r["recall@1"]
    assert m["global"]["recall@1"] > m["correlation"]["recall@1"]


NORDLAND = CORRIDOR.parent / "nordland_dev"


@pytest.mark.data
@pytest.mark.skipif(not (CORRIDOR.is_dir() and NORDLAND.is_dir()),
                    reason=f"corridor_vpr and nordland_dev not both found in {CORRIDOR.parent} (see their SOURCE.md)")
def test_the_default_holds_its_first_stage_and_the_sequence_matcher_beats_single_frames_on_both_sets(tmp_path):
    """Two real sets in one call: on the indoor corridor and on summer
    against winter railway frames (64 x 32 px). The default (``hybrid``) is
    not below its first stage (the global descriptor moved onto the
    references' mean, itself above the raw descriptor) on either: where local
    matches carry no evidence (the railway frames) it keeps the descriptor's
    order, where they do (the corridor) it re-ranks and gains. SeqSLAM over
    the global descriptor beats its single frames and the first published
    SeqSLAM (patch-normalised thumbnails) computed on the same stream, and
    on the queries resampled to other paces it follows where one speed is
    lost; one table, the precision-recall figure and the examples are
    written."""
    from visnav.experiments.eval_vpr import eval_vpr_sets

    res = eval_vpr_sets([CORRIDOR, NORDLAND], tmp_path / "v.json", tmp_path,
                        methods=("global", "global-adapted", "hybrid", "sequence", "sequence-baseline"), progress=False)
    assert set(res["sets"]) == {"corridor_vpr", "nordland_dev"} and res["default"] == "hybrid"
    for name in res["sets"]:
        assert res["sets"][name]["default"] == "hybrid"
        t = {m: res["table"][m][name]["recall@1"] for m in res["table"]}
        # measured: 0.820 >= 0.739 >= 0.658, 0.312 >= 0.312 >= 0.234
        assert t["hybrid"] >= t["global-adapted"] >= t["global"], (name, t)
        assert t["sequence"] > t["global"] + 0.2 and t["sequence"] > t["sequence-baseline"], (name, t)
        paced = res["sets"][name]["streams"]
        for pace in ("half", "one and a half"):  # measured: 0.62 / 0.68 against 0.09 / 0.23; 0.47 / 0.59 against 0.03 / 0.00
            assert paced[pace]["sequence"] > paced[pace]["sequence-constant"] + 0.3, (name, pace, paced[pace])
    assert res["table"]["hybrid"]["corridor_vpr"]["recall@1"] >= 0.78  # measured: 0.820
    assert res["table"]["hybrid"]["nordland_dev"]["recall@1"] >= 0.28  # measured: 0.312
    assert res["table"]["sequence"]["corridor_vpr"]["recall@1"] >= 0.9  # measured: 0.937
    assert res["table"]["sequence"]["nordland_dev"]["recall@1"] >= 0.75  # measured: 0.840
    assert (tmp_path / "pr_curves.png").is_file() and (tmp_path / "examples_nordland_dev.png").is_file()


def _textures(seed: int, n: int) -> list[np.ndarray]:
    import cv2

    rng = np.random.default_rng(seed)
    return [cv2.resize(rng.integers(0, 255, (30, 40), dtype=np.uint8), (320, 240), interpolation=cv2.INTER_CUBIC)
            for _ in range(n)]


def _noisy(image: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(image.astype(int) + rng.integers(-6, 7, image.shape), 0, 255).astype(np.uint8)


def _global_order(refs, query, k):
    from visnav.appearance.global_descriptor import global_descriptors

    return list(np.argsort(-(global_descriptors(refs) @ global_descriptors([query])[0]), kind="stable")[:k])


def test_the_gated_hybrid_keeps_the_descriptors_order_unless_a_view_verifies():
    """On each query's own evidence (no stream): match counts re-rank only
    when one of the best-matched shortlisted views has rerank_min_inliers
    homography inliers with the query; otherwise the ranking is the global
    descriptor's own."""
    from visnav.appearance.retrieval import HybridConfig, HybridRetrieval

    refs = _textures(5, 8)
    query = _noisy(refs[3], 5)
    confident = HybridRetrieval(HybridConfig(shortlist=5, rerank_min_inliers=20, evidence_window=0,
                                             bag_of_words=False)).fit(refs)
    rk = confident.rank(query)
    assert rk.views[0] == 3 and rk.matches.max() > 20  # verified: re-ranked by the matches
    never = HybridRetrieval(HybridConfig(shortlist=5, rerank_min_inliers=10**6, evidence_window=0,
                                         bag_of_words=False, domain_prior_frames=0)).fit(refs)
    rk = never.rank(query)
    assert list(rk.views) == _global_order(refs, query, 5) and not rk.matches.any()


def test_a_stream_whose_local_evidence_is_strong_re_ranks_its_weak_queries_and_one_whose_is_not_does_not():
    """The stream's evidence: after queries that verify (noisy copies of
    stored views), a query with no match among the views (an unrelated
    texture) is still re-ranked by its matches; after a run of such queries
    it gets the descriptor's order, until verifying queries fill the window
    again. ``reset_evidence`` forgets the stream."""
    from visnav.appearance.retrieval import HybridConfig, HybridRetrieval

    refs, strangers = _textures(5, 8), _textures(6, 12)
    h = HybridRetrieval(HybridConfig(shortlist=5, evidence_window=4, evidence_min_share=0.5,
                                     bag_of_words=False, domain_prior_frames=0)).fit(refs)  # the raw order
    assert h.evidence_share is None
    assert h.rank(strangers[0]).matches.any()  # the first query of a stream: nothing against re-ranking it
    h.reset_evidence()
    for k in range(4):
        rk = h.rank(_noisy(refs[k], k))
        assert rk.views[0] == k and rk.matches.max() >= 25
    assert h.evidence_share == 1.0
    assert h.rank(strangers[0]).matches.any()  # weak itself, but the stream's evidence is strong
    for s in strangers[1:4]:
        h.rank(s)
    assert h.evidence_share == 0.0  # 4 weak queries fill the window
    rk = h.rank(strangers[4])
    assert list(rk.views) == _global_order(refs, strangers[4], 5) and not rk.matches.any()
    for k in range(2):  # half the window verifies again: re-ranking is back
        h.rank(_noisy(refs[k], 10 + k))
    assert h.evidence_share == 0.5 and h.rank(strangers[5]).matches.any()


def test_the_mean_shift_moves_a_streams_common_change_out_of_its_descriptors():
    """DescriptorMeanShift against its formula, and on a stream whose every
    descriptor moved the same way (a change of conditions): the shift finds
    the places the raw dot product loses; the memory's mean follows added
    views; reset forgets the stream."""
    from visnav.appearance.retrieval import DescriptorMeanShift

    rng = np.random.default_rng(7)
    # places alike in the large (a common part b, as whole-image descriptors are) and apart in a small one
    b, P = np.abs(rng.normal(size=64)), np.abs(rng.normal(size=(40, 64)))
    R = b + 0.3 * P
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    change = np.abs(rng.normal(size=64)) * np.linspace(0, 2, 64)  # the same for every query
    order = rng.permutation(40)
    Q = b + 0.3 * P[order] + change + 0.02 * rng.normal(size=(40, 64))
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    shift = DescriptorMeanShift.of(R, prior_frames=0)
    got = [shift(q) for q in Q]
    for k in (0, 5, 39):  # the formula, the running mean including this query
        v = Q[k] - Q[: k + 1].mean(axis=0) + R.mean(axis=0)
        assert np.allclose(got[k], v / np.linalg.norm(v), atol=1e-6)
    raw = np.mean([int(np.argmax(R @ q)) == t for q, t in zip(Q, order)])
    late = np.mean([int(np.argmax(R @ g)) == t for g, t in zip(got[10:], order[10:])])
    assert late > 0.9 and late > raw + 0.5, (raw, late)  # measured: 1.0 against 0.1
    prior = DescriptorMeanShift.of(R, prior_frames=20)
    first = prior(Q[0])
    v = Q[0] - (Q[0] + 20 * R.mean(axis=0)) / 21 + R.mean(axis=0)
    assert np.allclose(first, v / np.linalg.norm(v), atol=1e-6)  # the first query nearly as it is
    prior.reset()
    assert np.allclose(prior(Q[0]), first, atol=1e-7)
    prior.add_views(R[:10])
    assert np.allclose(prior.mean_M, np.r_[R, R[:10]].mean(axis=0))


def test_an_ungated_hybrid_re_ranks_every_query():
    from visnav.appearance.retrieval import HybridConfig, HybridRetrieval

    refs, strangers = _textures(5, 8), _textures(6, 6)
    h = HybridRetrieval(HybridConfig(shortlist=5, rerank_min_inliers=0, bag_of_words=False)).fit(refs)
    assert all(h.rank(s).matches.any() for s in strangers) and h.evidence_share is None


def test_the_standardiser_weighs_down_dimensions_a_new_condition_turned_to_clutter():
    """DescriptorStandardiser against its formulas (memory and stream
    moments, the floor), and on a stream in which a quarter of the
    dimensions turned to clutter (a change of conditions that the mean
    shift cannot undo, for the clutter has no common direction): divided
    by the stream's own spread those dimensions weigh less, and the places
    the mean shift loses are found; views added later keep the build's
    moments; reset forgets the stream."""
    from visnav.appearance.retrieval import DescriptorMeanShift, DescriptorStandardiser

    rng = np.random.default_rng(3)
    b, P = np.abs(rng.normal(size=64)), np.abs(rng.normal(size=(40, 64)))
    R = b + 0.3 * P
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    order = rng.permutation(40)
    clutter = np.r_[np.ones(16), np.zeros(48)]
    Q = R[order] + 0.05 + clutter * 0.1 * rng.normal(size=(40, 64))
    std = DescriptorStandardiser.of(R, prior_frames=0, floor=1.0)
    f = R.std(axis=0).mean()
    Z, norms = std.memory(R)
    want = (R - R.mean(axis=0)) / (R.std(axis=0) + f)
    assert np.allclose(Z, want / np.linalg.norm(want, axis=1, keepdims=True), atol=1e-6)
    assert np.allclose(std.original(Z, norms), R, atol=1e-6)
    got = [std(q) for q in Q]
    for k in (1, 5, 39):  # the stream's running moments, this query included
        v = (Q[k] - Q[: k + 1].mean(axis=0)) / (Q[: k + 1].std(axis=0) + f)
        assert np.allclose(got[k], v / np.linalg.norm(v), atol=1e-5)
    shift = DescriptorMeanShift.of(R, prior_frames=0)
    by_shift = np.mean([int(np.argmax(R @ shift(q))) == t for q, t in zip(Q[10:], order[10:])])
    by_std = np.mean([int(np.argmax(Z @ z)) == t for z, t in zip(got[10:], order[10:])])
    assert by_std > 0.9 and by_std > by_shift + 0.15, (by_shift, by_std)  # measured: 1.0 against 0.73
    prior = DescriptorStandardiser.of(R, prior_frames=20, floor=1.0)
    first = prior(Q[0])
    prior.reset()
    assert np.allclose(prior(Q[0]), first, atol=1e-7)
    more, _ = prior.memory(R[:3] * 1.1)
    assert np.allclose(prior.mean_M, R.mean(axis=0)) and more.shape == (3, 64)


def test_a_hybrid_with_standardised_first_stage_reports_the_descriptors_cosine_and_grows():
    from visnav.appearance.global_descriptor import global_descriptors
    from visnav.appearance.retrieval import HybridConfig, HybridRetrieval

    refs, more = _textures(5, 8), _textures(9, 3)
    cfg = HybridConfig(shortlist=5, bag_of_words=False, domain_spread=True)
    h = HybridRetrieval(cfg).fit(refs)
    D = global_descriptors(refs)
    assert np.allclose(h.descriptors(np.arange(8)), D, atol=1e-5)  # given back from the standardised rows
    q = _noisy(refs[3], 1)
    rk = h.rank(q)
    assert rk.views[0] == 3
    h.reset_evidence()
    plain = HybridRetrieval(HybridConfig(shortlist=5, bag_of_words=False)).fit(refs).rank(q)
    sims = dict(zip(plain.views.tolist(), plain.similarity.tolist()))
    for v, s in zip(rk.views.tolist(), rk.similarity.tolist()):  # the mean-shifted query's cosine, as without
        assert abs(sims[v] - s) < 1e-4
    h.add(more)
    assert np.allclose(h.descriptors(np.arange(8, 11)), global_descriptors(more), atol=1e-5)
    assert h.rank(_noisy(more[1], 2)).views[0] == 9
    with pytest.raises(InvalidInputError, match="domain_spread"):
        HybridRetrieval.from_parts(cfg, D, h.features_[:8], index=h.index_)


@pytest.mark.data
@pytest.mark.skipif(not (CORRIDOR.is_dir() and NORDLAND.is_dir()),
                    reason=f"corridor_vpr and nordland_dev not both found in {CORRIDOR.parent} (see their SOURCE.md)")
def test_standardising_the_descriptors_per_dimension_lifts_the_corridor_and_the_railway_sequence(tmp_path):
    """The first stage standardised by each domain's own mean and spread
    (``HybridConfig.domain_spread``) against the mean shift alone: on the
    corridor the single frames gain, on the railway frames they hold, and
    the sequence matcher over the standardised similarities gains on both
    counts there (the hybrid on that first stage, 0.865 / 0.296, is left to
    ``visnav eval vpr``: two minutes)."""
    from visnav.experiments.eval_vpr import eval_vpr_sets

    res = eval_vpr_sets([CORRIDOR, NORDLAND], tmp_path / "v.json", None, progress=False,
                        methods=("global-adapted", "global-standardised", "sequence", "sequence-standardised"))
    t = {(m, s): res["table"][m][s]["recall@1"] for m in res["table"] for s in res["sets"]}
    # measured: 0.865 against 0.739; 0.296 against 0.312; sequence 0.916 against 0.840 (speeds searched)
    assert t["global-standardised", "corridor_vpr"] >= t["global-adapted", "corridor_vpr"] + 0.08
    assert t["global-standardised", "nordland_dev"] >= t["global-adapted", "nordland_dev"] - 0.03
    assert t["sequence-standardised", "nordland_dev"] >= t["sequence", "nordland_dev"] + 0.04
