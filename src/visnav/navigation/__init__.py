"""Navigation from the visual memory (Ch. 4): localize, plan, feed forward, servo."""

from visnav.navigation.navigator import UNREACHABLE, NavigationConfig, NavigationResult, Navigator, PoseFix, navigate

__all__ = ["NavigationConfig", "NavigationResult", "Navigator", "PoseFix", "navigate", "UNREACHABLE"]
