"""Visual words: k-majority binary words, tf-idf cosine search, persistence in a memory."""

import cv2
import numpy as np
import pytest
from skimage import data

from visnav.appearance.global_descriptor import global_descriptor
from visnav.appearance.retrieval import HybridConfig, HybridRetrieval, local_features
from visnav.appearance.vocabulary import BagOfWords, Vocabulary, VocabularyConfig
from visnav.errors import InvalidInputError, StoreError
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.localization import Localizer
from visnav.memory.experience import VisualExperience


def _binary_clusters(rng, k=6, per=200, flips=12):
    """``k`` random 256-bit centres and noisy copies of each (``flips`` bits flipped)."""
    centres = rng.integers(0, 2, (k, 256)).astype(np.uint8)
    X, y = [], []
    for c in range(k):
        b = np.repeat(centres[c][None], per, axis=0)
        for row in b:
            row[rng.choice(256, flips, replace=False)] ^= 1
        X.append(np.packbits(b, axis=1))
        y += [c] * per
    return np.packbits(centres, axis=1), np.vstack(X), np.array(y)


def test_binary_words_are_the_cluster_majorities():
    rng = np.random.default_rng(0)
    centres, X, y = _binary_clusters(rng)
    voc = Vocabulary.fit([X[:600], X[600:]], cv2.NORM_HAMMING, VocabularyConfig(words=6, descriptors_per_word=1))
    assert len(voc) == 6 and voc.words.dtype == np.uint8
    # every true centre is one of the words (the bitwise majority of 200 copies with 12 of 256 bits flipped)
    for c in centres:
        assert (np.unpackbits(voc.words, axis=1) != np.unpackbits(c)).sum(axis=1).min() == 0
    a = voc.assign(X)
    for c in range(6):  # a cluster's descriptors share one word
        assert len(np.unique(a[y == c])) == 1
    assert len(voc.assign(np.zeros((0, 32), np.uint8))) == 0


def test_small_memories_get_fewer_words_and_bad_input_is_refused():
    rng = np.random.default_rng(1)
    _, X, _ = _binary_clusters(rng, k=3, per=20)
    assert len(Vocabulary.fit([X], cv2.NORM_HAMMING, VocabularyConfig(words=1024))) == 6  # 60 descriptors / 10
    with pytest.raises(InvalidInputError):
        Vocabulary.fit([np.zeros((0, 32), np.uint8)], cv2.NORM_HAMMING)
    with pytest.raises(InvalidInputError):
        VocabularyConfig(words=1).validate()
    voc = Vocabulary.fit([X], cv2.NORM_HAMMING)
    with pytest.raises(InvalidInputError):
        voc.assign(np.zeros((3, 16), np.uint8))
    with pytest.raises(StoreError):
        Vocabulary.from_state({"kind": "kpca"}, {})
    again = Vocabulary.from_state(*voc.state())
    assert np.array_equal(again.words, voc.words) and again.norm == voc.norm


def test_float_words_use_the_l2_distance():
    rng = np.random.default_rng(2)
    centres = rng.normal(0, 10, (4, 8)).astype(np.float32)
    X = np.vstack([c + rng.normal(0, 0.1, (50, 8)) for c in centres]).astype(np.float32)
    voc = Vocabulary.fit([X], cv2.NORM_L2, VocabularyConfig(words=4, descriptors_per_word=1))
    a = voc.assign(X)
    assert all(len(np.unique(a[50 * c: 50 * (c + 1)])) == 1 for c in range(4))
    assert len(np.unique(a)) == 4


def test_tf_idf_search_finds_the_view_with_the_same_words():
    rng = np.random.default_rng(3)
    _, X, y = _binary_clusters(rng, k=8, per=60)
    voc = Vocabulary.fit([X], cv2.NORM_HAMMING, VocabularyConfig(words=8, descriptors_per_word=1))
    # view v holds clusters v and v+1; cluster 0 is in every view, so its idf is 0
    views = [np.vstack([X[y == 0], X[y == v][:30], X[y == v + 1][:30]]) for v in range(1, 7)]
    bow = BagOfWords(voc)
    with pytest.raises(InvalidInputError):
        bow.similarities(views[0])
    bow.add(views)
    for v in range(6):
        q = np.vstack([X[y == v + 1][30:], X[y == v + 2][30:]])  # other descriptors of the same clusters
        s = bow.similarities(q)
        assert int(np.argmax(s)) == v and s[v] == pytest.approx(1.0, abs=1e-9)
        assert np.all((s >= -1e-12) & (s <= 1 + 1e-12))
    only_common = bow.similarities(X[y == 0])
    assert np.allclose(only_common, 0.0)


def _photo(name, dx):
    img = cv2.resize(getattr(data, name)(), (480, 300))
    return np.ascontiguousarray(img[30:270, 40 + dx: 360 + dx])


def test_hybrid_with_words_shortlists_a_view_seen_after_a_sideways_step():
    """A query shifted by a third of the image: the words still name its view first (the grid
    descriptor prefers another photo for "coffee")."""
    names = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry")
    views = [_photo(n, 0) for n in names]
    r = HybridRetrieval().fit(views)
    assert r.words_ is not None and len(r.vocabulary_) >= 2
    for i, n in enumerate(names):
        q = _photo(n, 100)
        w = r.words_.similarities(local_features(q, r.config.features, r.config.min_width).descriptors)
        assert int(np.argmax(w)) == i, n
        assert r.rank(q).best == i, n
    _, grid_first = r.index_.search(global_descriptor(_photo("coffee", 100)), 1)
    assert int(grid_first[0, 0]) != 1  # the grid alone is fooled by the shift
    plain = HybridRetrieval(HybridConfig(bag_of_words=False)).fit(views)
    assert plain.words_ is None and plain.rank(_photo("coffee", 10)).best == 1


def test_a_memory_stores_its_words_and_relearns_them_when_it_has_doubled(tmp_path):
    K = intrinsics_from_hfov(320, 240, np.radians(60))
    names = ("astronaut", "coffee", "chelsea", "rocket", "immunohistochemistry", "hubble_deep_field")
    exp = VisualExperience.create(tmp_path / "m.sqlite", K)
    for i, n in enumerate(names[:2]):
        exp.add_view(_photo(n, 0), [float(i), 0.0, 0.0], place=i)
    loc8r = Localizer(exp)
    loc8r.localize(_photo("coffee", 30))
    assert exp.db.model("vocabulary") is None  # localizing never writes: the words live in the localizer
    assert loc8r.learned_vocabulary()[1] == 2
    exp.build_index(models=())
    words = exp.db.model("vocabulary")
    assert words is not None and words[0]["views"] == 2
    exp.add_view(_photo(names[2], 0), [2.0, 0.0, 0.0], place=2)
    assert loc8r.localize(_photo("chelsea", 30)).view_id == exp.view_ids[2]
    assert loc8r.learned_vocabulary()[1] == 2  # grown by half: the same words
    exp.close()
    with VisualExperience.open(tmp_path / "m.sqlite") as again:
        loc8r = Localizer(again)
        assert np.array_equal(loc8r.learned_vocabulary()[0].words, words[1]["words"])
        again.add_view(_photo(names[3], 0), [3.0, 0.0, 0.0], place=3)
        assert loc8r.localize(_photo("rocket", 30)).view_id == again.view_ids[3]
        assert loc8r.learned_vocabulary()[1] == 4  # doubled: learned again from all four
        assert again.db.model("vocabulary")[0]["views"] == 2  # and the store still holds what was built
