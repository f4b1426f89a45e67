"""SeqSLAM sequence matching (visnav.appearance.sequence) against a brute-force
reference, on streams where single frames are mostly wrong, with and without
odometry."""

import numpy as np
import pytest

from visnav.appearance.sequence import SequenceMatcher, SequenceMatcherConfig, contrast_normalise
from visnav.errors import InvalidInputError


def _stream(rng, n_views=80, speed=1.0, noise=0.7, frames=70, start=3.0, width=1.0):
    """Similarities of a stream driven along the stored route at ``speed``
    views per frame (a list: one per frame): a bump ``width`` views wide at
    the true view under strong noise, so that a single frame is most like
    the wrong view."""
    pos = start + speed * np.arange(frames) if np.isscalar(speed) else start + np.cumsum(np.r_[0.0, speed])
    views = np.arange(n_views)
    sims = [np.exp(-0.5 * ((views - p) / width) ** 2) + noise * rng.normal(size=n_views) for p in pos]
    return sims, np.rint(pos).astype(int)


def _brute(sims, cfg, k_end):
    """SeqSLAM by loops: the best straight line of the last ``cfg.length`` frames ending at frame ``k_end``."""
    n = len(sims[0])
    D = [contrast_normalise(1.0 - s, cfg.contrast_window) for s in sims]
    L = min(cfg.length, k_end + 1)
    best, best_i = np.inf, -1
    for i in range(n):
        for v in cfg.speeds:
            c = sum(D[k_end - k][min(max(int(np.rint(i - v * k)), 0), n - 1)] for k in range(L))
            c += cfg.speed_prior * (L - 1) * abs(np.log(v))  # -log of the Laplace prior on ln v
            if c < best:
                best, best_i = c, i
    return best_i, best


@pytest.mark.parametrize("prior", [0.0, 0.75])
def test_the_vectorised_matcher_equals_a_brute_force_seqslam(prior):
    rng = np.random.default_rng(0)
    sims, _ = _stream(rng, n_views=40, frames=25)
    cfg = SequenceMatcherConfig(length=8, speeds=(0.5, 0.8, 1.0, 1.25, 2.0), speed_prior=prior, contrast_window=4)
    m = SequenceMatcher(40, cfg)
    for k, s in enumerate(sims):
        got = m.update(s)
        i, cost = _brute(sims, cfg, k)
        assert got.view == i and got.cost == pytest.approx(cost, abs=1e-9) and got.frames == min(8, k + 1)


def test_the_speed_prior_places_the_end_of_a_stream_at_the_routes_pace():
    # neighbouring views alike (a bump 3 views wide): a slower line ending short costs nearly as little as the
    # true one; the prior keeps the end in place, and a stream twice as fast is still followed
    ok = {}
    for prior in (0.0, 0.5):
        for speed in (1.0, 2.0):
            hits = []
            for trial in range(20):  # the same streams for both priors
                sims, truth = _stream(np.random.default_rng(trial), n_views=150, speed=speed, noise=0.3, frames=60, width=3.0)
                m = SequenceMatcher(150, SequenceMatcherConfig(speed_prior=prior))
                got = [m.update(s).view for s in sims]
                hits += [abs(g - t) <= 1 for g, t in zip(got[20:], truth[20:])]
            ok[prior, speed] = np.mean(hits)
    assert ok[0.5, 1.0] > ok[0.0, 1.0] + 0.03 and ok[0.5, 1.0] > 0.9  # measured 0.94 against 0.88
    assert ok[0.5, 2.0] > 0.95


def test_a_sequence_finds_the_place_where_single_frames_do_not():
    rng = np.random.default_rng(1)
    sims, truth = _stream(rng, speed=1.0)
    single = np.mean([int(np.argmax(s)) == t for s, t in zip(sims, truth)])
    m = SequenceMatcher(80)
    got = np.array([m.update(s).view for s in sims])
    late = slice(20, None)  # once a whole sequence is in
    assert single < 0.5
    assert np.mean(np.abs(got[late] - truth[late]) <= 1) > 0.95


def test_the_speed_is_found_without_odometry_and_followed_exactly_with_it():
    rng = np.random.default_rng(2)
    sims, truth = _stream(rng, speed=0.8, frames=80)
    m = SequenceMatcher(80)
    res = [m.update(s) for s in sims]
    assert np.mean([abs(r.view - t) <= 1 for r, t in zip(res[20:], truth[20:])]) >= 0.85  # measured 0.9
    assert np.median([r.speed for r in res[20:]]) == pytest.approx(0.8)
    # a robot that stops and speeds up: odometry gives the views advanced before each frame
    steps = np.r_[np.full(20, 1.0), np.zeros(10), np.full(25, 1.5)]
    sims, truth = _stream(rng, speed=steps, frames=len(steps) + 1)
    m = SequenceMatcher(80)
    with_odo = [m.update(s, step=None if k == 0 else steps[k - 1]).view for k, s in enumerate(sims)]
    m.reset()
    without = [m.update(s).view for s in sims]
    ok = lambda got: np.mean([abs(g - t) <= 1 for g, t in zip(got[20:], truth[20:])])  # noqa: E731
    assert ok(with_odo) > 0.95 and ok(with_odo) > ok(without)


def test_bad_input_is_refused():
    m = SequenceMatcher(5)
    with pytest.raises(InvalidInputError):
        m.update(np.ones(4))
    with pytest.raises(InvalidInputError):
        m.update(np.array([1.0, np.nan, 0, 0, 0]))
    with pytest.raises(InvalidInputError):
        m.update(np.ones(5), step=-1.0)
    with pytest.raises(InvalidInputError):
        SequenceMatcher(0)
    with pytest.raises(InvalidInputError):
        SequenceMatcher(5, SequenceMatcherConfig(speeds=()))
    with pytest.raises(InvalidInputError):
        SequenceMatcher(5, SequenceMatcherConfig(speeds=(0.0, 1.0)))  # ln 0 under the prior
    with pytest.raises(InvalidInputError):
        SequenceMatcher(5, SequenceMatcherConfig(speed_prior=float("nan")))


def test_a_dark_or_flat_query_is_flagged_and_can_be_normalised():
    from visnav.appearance.condition import ConditionCheck, ConditionConfig

    rng = np.random.default_rng(3)
    refs = [rng.integers(40, 220, (48, 64), dtype=np.uint8) for _ in range(6)]
    check = ConditionCheck().fit(refs)
    assert check.check(refs[0]).flags == ()
    night = (refs[0] * 0.3).astype(np.uint8)
    fog = (0.2 * refs[0] + 120).astype(np.uint8)
    assert "dark" in check.check(night).flags and check.check(fog).flags == ("low contrast",)
    assert check.check(night).image is night  # flagged, searched as it is
    fixed = ConditionCheck(ConditionConfig(normalise=True)).fit(refs).check(fog).image
    assert abs(fixed.astype(float).std() - check.contrast_) < 3 and abs(fixed.mean() - check.mean_) < 3
    with pytest.raises(InvalidInputError):
        ConditionCheck().check(refs[0])  # not fitted
