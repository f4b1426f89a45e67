import numpy as np
import pytest

from visnav.appearance.global_descriptor import GlobalDescriptorConfig, global_descriptor
from visnav.appearance.index import ExactIndex, HNSWIndex, make_index
from visnav.appearance.retrieval import HybridRetrieval, Ranking, SequenceFilter
from visnav.errors import InvalidInputError, LocalizationError


def _unit(rng, n, d):
    x = rng.normal(size=(n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_exact_and_hnsw_agree_on_nearest_neighbours():
    rng = np.random.default_rng(0)
    X = _unit(rng, 3000, 64)
    Q = X[:200] + 0.05 * rng.normal(size=(200, 64)).astype(np.float32)
    ex, hn = ExactIndex(64), HNSWIndex(64)
    ex.add(X)
    hn.add(X)
    se, ie = ex.search(Q, 5)
    sh, ih = hn.search(Q, 5)
    assert (ie[:, 0] == np.arange(200)).all()
    assert (ih[:, 0] == ie[:, 0]).mean() >= 0.98
    assert np.all(np.diff(se, axis=1) <= 1e-6)
    # the exact index's similarities are the true inner products
    assert np.allclose(se[:, 0], np.einsum("ij,ij->i", Q, X[ie[:, 0]]), atol=1e-5)


def test_index_errors():
    with pytest.raises(InvalidInputError, match="empty"):
        ExactIndex(4).search(np.zeros(4), 1)
    with pytest.raises(InvalidInputError, match=r"\(N, 4\)"):
        ExactIndex(4).add(np.zeros((2, 5)))
    with pytest.raises(InvalidInputError, match="unknown index"):
        make_index("kd", 4)
    assert make_index("auto", 4, 10).kind == "exact" and make_index("auto", 4, 10**5).kind == "hnsw"


def test_global_descriptor_shape_and_invariance():
    import cv2
    from skimage import data

    img = cv2.resize(data.camera(), (320, 240))
    d = global_descriptor(img)
    cfg = GlobalDescriptorConfig()
    assert d.shape == (cfg.dim,) and d.dtype == np.float32 and abs(np.linalg.norm(d) - 1) < 1e-5
    brighter = np.clip(img.astype(int) * 1.2 + 10, 0, 255).astype(np.uint8)
    other = cv2.resize(data.coins(), (320, 240))
    assert d @ global_descriptor(brighter) > 0.95 > d @ global_descriptor(other)
    with pytest.raises(InvalidInputError, match="uint8"):
        global_descriptor(img.astype(np.float32))
    with pytest.raises(InvalidInputError, match="sigma"):
        global_descriptor(img, GlobalDescriptorConfig(sigma=0.0))
    # 80 x 60 with half of SIFT's smoothing describes the image as 160 x 120 with the usual one did
    assert d @ global_descriptor(img, GlobalDescriptorConfig(size=(160, 120), step=16, sigma=1.6)) > 0.99


def test_hybrid_empty_memory_is_a_typed_error():
    with pytest.raises(LocalizationError, match="empty"):
        HybridRetrieval().fit([])


def test_sequence_filter_follows_a_path_and_recovers_from_a_jump():
    n = 30
    A = (np.abs(np.arange(n)[:, None] - np.arange(n)[None, :]) <= 1).astype(float)
    f = SequenceFilter(A, jump=0.05)
    rng = np.random.default_rng(2)
    picks = []
    for t in range(20):
        place = t if t < 12 else 25  # kidnapped to 25 after 12 queries
        s = rng.normal(0, 1.0, n)
        s[place] += 2.5
        if t % 4 == 3:
            s[(place + 9) % n] += 6.0  # every 4th query a strong wrong match
        picks.append(int(np.argmax(f.update(Ranking(np.arange(n), s)))))
    # the strong wrong matches (9 places away) are rejected: the belief stays within a place of the truth
    assert all(abs(picks[t] - t) <= 1 for t in (3, 7, 11)), picks
    assert picks[-1] == 25  # found again after the jump
    with pytest.raises(InvalidInputError):
        SequenceFilter(np.zeros((3, 2)))
