import math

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


def _dense_predict(P, belief, u, sigma_m, sigma_per_m, w, jump):
    """The odometry filter's prediction written out pair by pair (the reference)."""
    n = len(P)
    sig = sigma_m + sigma_per_m * math.hypot(u[0], u[1])
    moved, lost = np.zeros(n), 0.0
    for i in range(n):
        c, s = math.cos(P[i, 2]), math.sin(P[i, 2])
        q = (P[i, 0] + c * u[0] - s * u[1], P[i, 1] + s * u[0] + c * u[1], P[i, 2] + u[2])
        wts = np.zeros(n)
        for j in range(n):
            if math.hypot(P[j, 0] - q[0], P[j, 1] - q[1]) <= 3 * sig:
                dpsi = abs((P[j, 2] - q[2] + math.pi) % (2 * math.pi) - math.pi)
                d = math.hypot(P[j, 0] - q[0], P[j, 1] - q[1]) + w * dpsi
                wts[j] = math.exp(-0.5 * (d / sig) ** 2)
        if wts.sum() > 0:
            moved += belief[i] * wts / wts.sum()
        else:
            lost += belief[i]
    return (1 - jump) * moved + (jump * (1 - lost) + lost) / n


def test_the_odometry_filter_predicts_as_the_pair_by_pair_reference():
    from visnav.appearance.retrieval import OdometryPlaceFilter

    rng = np.random.default_rng(4)
    P = np.column_stack([rng.uniform(0, 6, 40), rng.uniform(0, 3, 40), rng.uniform(-math.pi, math.pi, 40)])
    f = OdometryPlaceFilter(P, sigma_m=0.4, sigma_per_m=0.2, jump=0.07)
    f.belief = rng.dirichlet(np.ones(40))
    for u in ([0.5, 0.1, 0.2], [0.0, 0.0, 0.0], [9.0, 0.0, 0.0]):  # the last: most views have none within reach
        got = f.predict(u)
        assert np.allclose(got, _dense_predict(P, f.belief, u, 0.4, 0.2, 0.5, 0.07), atol=1e-12)
        assert abs(got.sum() - 1.0) < 1e-12


def test_the_odometry_filter_carries_the_place_through_frames_that_look_alike_and_recovers_from_a_kidnap():
    """Views every 0.5 m along two parallel corridors 3 m apart that look
    alike (equal scores in both); one telling frame at the start, then
    odometry alone keeps the robot at its place in its own corridor, frame
    after frame. After a kidnap strong evidence wins."""
    from visnav.appearance.retrieval import OdometryPlaceFilter

    xs = np.arange(0.0, 10.0, 0.5)
    P = np.vstack([np.column_stack([xs, np.full_like(xs, y), np.zeros_like(xs)]) for y in (0.0, 3.0)])
    n, k = len(P), len(xs)
    f = OdometryPlaceFilter(P)
    s = np.zeros(n)
    s[0] = 5.0  # the start, in the first corridor, is told apart once
    f.update(Ranking(np.arange(n), s))
    for t in range(1, 12):
        s = np.zeros(n)
        s[[t, k + t]] = 3.0  # both corridors' views at the robot's x look the same
        post = f.update(Ranking(np.arange(n), s), motion=(0.5, 0.0, 0.0))
        assert int(np.argmax(post)) == t and post[:k].sum() > 0.9
    for _ in range(6):  # carried to the far corridor's x = 2 m; odometry says nothing happened
        s = np.zeros(n)
        s[k + 4] = 6.0
        post = f.update(Ranking(np.arange(n), s), motion=(0.0, 0.0, 0.0))
    assert int(np.argmax(post)) == k + 4
    with pytest.raises(InvalidInputError):
        OdometryPlaceFilter(np.zeros((3, 2)))
    with pytest.raises(InvalidInputError):
        f.predict([np.nan, 0.0, 0.0])
