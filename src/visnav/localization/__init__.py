"""Localization against a visual memory (Sect. 4.2): which stored view the
robot's image shows, and where the robot stands relative to it.

A :class:`Localizer` is built from a :class:`~visnav.memory.VisualExperience`
and only reads it: retrieval (the whole-image descriptor, visual words,
landmark voting over KPCA / PCA, ORB match counting), the metric floor check
and relative poses by homography. Appearance models and visual words that the
memory does not hold are built in memory for the localizer's own use; storing
them is :meth:`VisualExperience.build_index` (``visnav memory build-index``).
:class:`PlaceBelief` keeps where a driving robot may be among the views, from
its frames and odometry.
"""

from visnav.localization.belief import PlaceBelief, PlaceBeliefConfig
from visnav.localization.localizer import (
    METHODS,
    Localization,
    Localizer,
    RelativeView,
    consistent_registrations,
)

__all__ = ["METHODS", "Localization", "Localizer", "PlaceBelief", "PlaceBeliefConfig", "RelativeView",
           "consistent_registrations"]
