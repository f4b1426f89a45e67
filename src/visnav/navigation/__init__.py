"""Navigation from the visual memory (Ch. 4): localize, plan, feed forward, servo."""

from visnav.navigation.navigator import UNREACHABLE, NavigationConfig, NavigationResult, Navigator, PoseFix, navigate
from visnav.navigation.wander import WanderConfig, Wanderer, WanderResult

__all__ = ["NavigationConfig", "NavigationResult", "Navigator", "PoseFix", "navigate", "UNREACHABLE", "WanderConfig",
           "Wanderer", "WanderResult"]
