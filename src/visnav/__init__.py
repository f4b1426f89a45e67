"""visnav: vision-based robot navigation from an online visual experience.

Importing visnav registers the Gymnasium environment ``visnav/NavWorld-v0``
(registration only records an entry point; nothing is built at import time).
"""

from __future__ import annotations

__version__ = "0.1.0"

from visnav.errors import VisnavError  # noqa: E402  (re-exported)


def _register_envs() -> None:
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # gymnasium is a hard dependency; stay importable without it
        return
    if "visnav/NavWorld-v0" not in registry:
        register(
            id="visnav/NavWorld-v0",
            entry_point="visnav.sim.env:NavWorldEnv",
            max_episode_steps=500,
        )


_register_envs()

__all__ = ["VisnavError", "__version__"]
