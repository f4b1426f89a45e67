"""The robot's memory: the image database (Sect. 2.2.1) and, later, the visual experience."""

from visnav.memory.store import SCHEMA_VERSION, ImageDatabase, StoredView

__all__ = ["SCHEMA_VERSION", "ImageDatabase", "StoredView"]
