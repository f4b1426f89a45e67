"""Localization over a stream of frames: sequence matching (SeqSLAM).

A single frame under strong appearance change (summer against winter, day
against night) is often most like the wrong place; a run of frames is much
less often so. :class:`SequenceMatcher` is SeqSLAM (Milford and Wyeth,
"SeqSLAM: Visual route-based navigation for sunny summer days and stormy
winter nights", ICRA 2012), causal, one frame at a time:

1. each frame's similarities to the stored views (any single-frame
   retrieval's, (N,)) become differences ``1 - s``, normalised against
   their neighbours along the stored views (local contrast enhancement:
   the mean and spread over ``contrast_window`` views either side), so that
   a frame similar to everything counts little;
2. the last ``length`` frames' normalised differences are summed along
   straight lines through the (frame, view) plane: a line ending at view
   ``i`` at speed ``v`` (views per frame) visits view ``i - v k`` ``k``
   frames back;
3. the view where the best line ends wins; its cost is the score.

Without odometry the speed is searched, and a search over speeds buys
robustness to a stream driven faster or slower than the stored route at the
price of the line's end being less well placed (a slower line ending a few
views short costs nearly as little as the true one). A prior on the speed
settles this: a line at speed ``v`` pays ``speed_prior * (frames - 1) *
|ln v|`` on top of its summed differences, the negative log of a Laplace
prior on ``ln v`` centred on one stored view per frame (the MAP speed, not
the least-cost one). With the prior the search spans 0.5-2 views per frame
and still places the end as well as one speed when the stream keeps pace
with the route.

The stored views must be in travel order (a route, an image folder in the
order it was taken): a line is a stretch of route driven at one speed.
Without odometry the speed is searched over ``speeds`` (SeqSLAM's
``v_min .. v_max``); a robot passes the views it advanced since the last
frame (``step``, from odometry and the views' spacing), and the line
follows them exactly (Pepperell, Corke and Milford 2014 used odometry the
same way), which also covers stops (step 0) and changes of speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from visnav.errors import InvalidInputError

__all__ = ["SequenceMatcherConfig", "SequenceMatch", "SequenceMatcher", "contrast_normalise"]


@dataclass(frozen=True)
class SequenceMatcherConfig:
    """Settings of :class:`SequenceMatcher`.

    ``length``: frames in a sequence (SeqSLAM's ``d_s``; 20); ``speeds``:
    the views-per-frame speeds searched without odometry (SeqSLAM's
    ``v_min .. v_max``, here 0.5 .. 2); ``speed_prior``: the weight of the
    prior on the speed, in normalised difference per frame and unit of
    ``|ln v|`` (0: SeqSLAM's least-cost speed; 0.5 had the best mean
    recall@1 over corridor_vpr and nordland_dev in their own order and
    resampled to other paces, see ``visnav eval vpr``'s streams); ``contrast_window``: views either
    side in the local contrast normalisation (10)."""

    length: int = 20
    speeds: tuple[float, ...] = (0.5, 0.67, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0)
    speed_prior: float = 0.5
    contrast_window: int = 10

    def validate(self) -> None:
        if self.length < 1 or self.contrast_window < 1:
            raise InvalidInputError(f"length and contrast_window must be >= 1, got {self.length}, {self.contrast_window}")
        if not self.speeds or any(not (v >= 0 and np.isfinite(v)) for v in self.speeds):
            raise InvalidInputError(f"speeds must be finite and >= 0, got {self.speeds}")
        if not (self.speed_prior >= 0 and np.isfinite(self.speed_prior)):
            raise InvalidInputError(f"speed_prior must be finite and >= 0, got {self.speed_prior}")
        if self.speed_prior > 0 and len(self.speeds) > 1 and min(self.speeds) <= 0:
            raise InvalidInputError(f"a prior on the speed needs speeds > 0, got {self.speeds}")


@dataclass(frozen=True)
class SequenceMatch:
    """One frame's answer: ``view`` (index into the stored views) where the
    best sequence ends, ``cost`` its summed normalised difference (lower is
    better), ``speed`` its views per frame (None when odometry gave the
    steps), ``scores`` (N,) the best line's negated cost ending at every
    view (a ranking of all views), ``frames`` how many frames it spans.
    With a prior on the speed, costs and scores include its penalty."""

    view: int
    cost: float
    speed: float | None
    scores: np.ndarray
    frames: int


def contrast_normalise(differences: np.ndarray, window: int) -> np.ndarray:
    """``(d - local mean) / local std`` of differences ``(N,)`` (or ``(T, N)``,
    each row on its own) over ``window`` views either side along the last
    axis (edges: the nearest view repeated)."""
    d = np.asarray(differences, float)
    size = 2 * window + 1
    mean = uniform_filter1d(d, size, axis=-1, mode="nearest")
    sq = uniform_filter1d(d * d, size, axis=-1, mode="nearest")
    std = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    return (d - mean) / (std + 1e-9)


class SequenceMatcher:
    """SeqSLAM over a stream (see the module docs) against ``n_views``
    stored views in travel order."""

    def __init__(self, n_views: int, config: SequenceMatcherConfig | None = None):
        if n_views < 1:
            raise InvalidInputError(f"a sequence matcher needs stored views, got {n_views}")
        self.cfg = config or SequenceMatcherConfig()
        self.cfg.validate()
        self.n = int(n_views)
        self.reset()

    def reset(self) -> None:
        """Forget the stream (after a kidnap, or for a new sequence)."""
        self._D: list[np.ndarray] = []  # normalised differences, oldest first
        self._steps: list[float] = []  # views advanced before each frame (odometry), or nan

    def update(self, similarities: np.ndarray, step: float | None = None) -> SequenceMatch:
        """Fold in one frame's similarities ``(N,)`` to the stored views
        (higher: more alike; any scale); ``step``: views advanced since the
        previous frame, from odometry (None: search ``speeds``). Returns
        the best sequence ending at this frame."""
        s = np.asarray(similarities, float)
        if s.shape != (self.n,) or not np.isfinite(s).all():
            raise InvalidInputError(f"similarities must be {self.n} finite values, got shape {s.shape}")
        if step is not None and not (np.isfinite(step) and step >= 0):
            raise InvalidInputError(f"step must be finite and >= 0, got {step}")
        self._D.append(contrast_normalise(1.0 - s, self.cfg.contrast_window))
        self._steps.append(np.nan if step is None else float(step))
        if len(self._D) > self.cfg.length:
            self._D.pop(0)
            self._steps.pop(0)
        D = np.array(self._D[::-1])  # (L, N), newest first
        L = len(D)
        ends = np.arange(self.n)
        rows = np.arange(L)[:, None]
        steps = np.array(self._steps[::-1])  # steps[k]: advanced between frame k (back) and frame k - 1
        if L == 1 or np.isfinite(steps[: L - 1]).all():
            back = np.r_[0.0, np.cumsum(steps[: L - 1])]  # views back to each older frame
            lines = [(None, back)]
        else:
            lines = [(v, v * np.arange(L)) for v in self.cfg.speeds]
        prior = self.cfg.speed_prior * (L - 1) if len(lines) > 1 else 0.0
        best_scores, best_speed = None, None
        for v, back in lines:
            idx = np.clip(np.rint(ends[None, :] - back[:, None]).astype(int), 0, self.n - 1)
            cost = D[rows, idx].sum(axis=0)
            if prior:
                cost = cost + prior * abs(np.log(v))
            if best_scores is None:
                best_scores, best_speed = cost, np.full(self.n, np.nan if v is None else v)
            else:
                better = cost < best_scores
                best_scores = np.where(better, cost, best_scores)
                best_speed = np.where(better, v, best_speed)
        i = int(np.argmin(best_scores))
        sp = best_speed[i]
        return SequenceMatch(i, float(best_scores[i]), None if np.isnan(sp) else float(sp), -best_scores, L)
