"""Is a query taken under a condition unlike the memory's (night, a tunnel, fog)?

A retrieval ranks a very dark or flat query as confidently as any other,
although its descriptor is mostly noise. :class:`ConditionCheck` learns the
stored views' brightness (mean grey level) and contrast (standard deviation
of the grey levels), and judges each query against their medians: much
darker (``dark``) or much flatter (``low contrast``) is flagged, and, with
``normalise``, the query is normalised (a gain and offset so that its mean
and spread match the memory's medians, as a camera's auto-exposure would)
before it is searched. On nordland_dev (winter queries against summer
references) 163 of 500 queries were flagged, nearly all for low contrast
(snow); the global descriptor found 12 % of them against 29 % of the
others, and normalising them changed its recall@1 from 0.234 to 0.228 (the
dense-SIFT descriptor normalises its gradients already), so ``normalise``
is off by default and the flag is what a user gets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visnav.errors import InvalidInputError
from visnav.vision.features import to_grey

__all__ = ["ConditionConfig", "Condition", "ConditionCheck", "image_condition"]


@dataclass(frozen=True)
class ConditionConfig:
    """A query is ``dark`` when its mean grey level is below ``dark_fraction``
    of the memory's median, ``low contrast`` when its spread is below
    ``contrast_fraction`` of the memory's median spread."""

    dark_fraction: float = 0.5
    contrast_fraction: float = 0.5
    normalise: bool = False

    def validate(self) -> None:
        if not (0 < self.dark_fraction < 1 and 0 < self.contrast_fraction < 1):
            raise InvalidInputError("dark_fraction and contrast_fraction must be in (0, 1)")


@dataclass(frozen=True)
class Condition:
    """One query's judgement: ``flags`` (empty, or ``"dark"`` and/or
    ``"low contrast"``), its ``mean`` and ``contrast`` (grey levels), and
    ``image``: the query as searched (normalised when flagged and the
    config says so, else as given)."""

    flags: tuple[str, ...]
    mean: float
    contrast: float
    image: np.ndarray


def image_condition(image: np.ndarray) -> tuple[float, float]:
    """``(mean, standard deviation)`` of an image's grey levels (0-255)."""
    g = to_grey(np.asarray(image)).astype(np.float64)
    if g.size == 0:
        raise InvalidInputError("an empty image has no condition")
    return float(g.mean()), float(g.std())


class ConditionCheck:
    """Learns the stored views' condition (:meth:`fit`), judges queries (:meth:`check`)."""

    def __init__(self, config: ConditionConfig | None = None):
        self.config = config or ConditionConfig()
        self.config.validate()

    def fit(self, images) -> "ConditionCheck":
        """``images``: the stored views (uint8, grey or colour)."""
        stats = np.array([image_condition(im) for im in images])
        if len(stats) == 0:
            raise InvalidInputError("no stored views to learn the memory's condition from")
        self.mean_, self.contrast_ = (float(v) for v in np.median(stats, axis=0))
        return self

    def check(self, image: np.ndarray) -> Condition:
        """Judge ``image`` against the memory (see the module docs)."""
        if not hasattr(self, "mean_"):
            raise InvalidInputError("the condition check has not seen the memory; call fit first")
        cfg = self.config
        mean, sd = image_condition(image)
        flags = tuple(name for name, bad in (("dark", mean < cfg.dark_fraction * self.mean_),
                                             ("low contrast", sd < cfg.contrast_fraction * self.contrast_)) if bad)
        if not flags or not cfg.normalise:
            return Condition(flags, mean, sd, image)
        img = np.asarray(image).astype(np.float64)
        out = (img - mean) * (self.contrast_ / max(sd, 1.0)) + self.mean_
        return Condition(flags, mean, sd, np.clip(np.rint(out), 0, 255).astype(np.uint8))
