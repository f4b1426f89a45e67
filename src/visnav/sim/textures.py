"""Textures made from real photographs that scikit-image ships in its wheel.

Only files present in ``skimage/data`` after ``pip install scikit-image`` are
used (no download), so a world builds with nothing but the package's
dependencies. Each texture is encoded to PNG bytes in memory and handed to
MuJoCo as an asset (MuJoCo reads PNG, not JPEG); nothing is written to disk.

Surface textures (floor, walls, furniture) are tinted, contrast-reduced crops
of grey photographs: ``gravel`` reads as a terrazzo or speckled vinyl floor,
``grass`` (desaturated) as a carpet, ``brick`` as a brick wall, ``moon`` as a
painted plaster wall. Posters are the colour photographs as they are.

A surface name may carry a variant number, ``"wall_plaster__17"``: the same
recipe made as a small patchwork of other crops of the photograph (see
:func:`variant_of`), so that walls built of many panels do not show one
image again and again (the ``office`` layout gives every wall panel its own).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

__all__ = ["TextureRecipe", "SURFACES", "POSTERS", "VARIANT_SEP", "variant_of", "texture_png", "texture_rgb",
           "poster_aspect"]

#: separates a surface name from its variant number (``"wall_plaster__17"``)
VARIANT_SEP = "__"
#: side (px) and patchwork of a wall variant: a 1.3 m panel at 5 mm a texel, 2 x 2 crops
VARIANT_SIZE = 256
VARIANT_MOSAIC = 2

# Photographs shipped in scikit-image's wheel (loader name in skimage.data).
POSTERS = (
    "astronaut",
    "chelsea",
    "coffee",
    "rocket",
    "motorcycle_left",
    "hubble_deep_field",
    "coins",
    "camera",
    "retina",
    "immunohistochemistry",
    "horse",
    "page",
)


@dataclass(frozen=True)
class TextureRecipe:
    """How a surface texture is made from a photograph.

    ``tint`` is the mean RGB colour (0-255); ``contrast`` scales the
    photograph's grey deviations around its mean; ``size`` is the square side
    in pixels; ``blur`` a Gaussian sigma in pixels applied first;
    ``mosaic > 1`` builds a ``mosaic x mosaic`` patchwork of randomly chosen,
    flipped and rotated crops, so that a large floor does not repeat the same
    pattern within one view (repetition makes feature matching ambiguous).
    """

    photo: str
    tint: tuple[int, int, int]
    contrast: float
    size: int = 512
    blur: float = 0.0
    mosaic: int = 1


SURFACES: dict[str, TextureRecipe] = {
    "floor_terrazzo": TextureRecipe("gravel", (150, 146, 138), 0.9, size=2048, mosaic=8),
    "floor_carpet": TextureRecipe("grass", (88, 96, 112), 1.1, size=2048, mosaic=8),
    "floor_vinyl": TextureRecipe("gravel", (182, 170, 150), 0.55, blur=1.0, size=2048, mosaic=8),
    "wall_plaster": TextureRecipe("moon", (210, 206, 194), 0.6),
    # the fault "floor looks like the walls": the plaster, at floor size
    "floor_plaster": TextureRecipe("moon", (210, 206, 194), 0.6, size=2048, mosaic=8),
    "wall_plaster_blue": TextureRecipe("moon", (168, 186, 203), 0.6),
    # a poorly textured wall: fresh paint, almost no grain
    "wall_plain": TextureRecipe("moon", (214, 212, 204), 0.08, blur=2.0),
    # an office floor: 32 x 32 mosaic cells of 0.625 m, so the pattern repeats only every 20 m
    "floor_office": TextureRecipe("gravel", (168, 160, 146), 0.7, blur=0.5, size=4096, mosaic=32),
    "wall_brick": TextureRecipe("brick", (170, 110, 86), 0.8),
    "desk_laminate": TextureRecipe("gravel", (196, 176, 140), 0.25, blur=2.0),
    "desk_grey": TextureRecipe("gravel", (120, 124, 128), 0.3, blur=2.0),
    "fabric_blue": TextureRecipe("grass", (40, 60, 110), 0.6),
    "fabric_red": TextureRecipe("grass", (120, 40, 40), 0.6),
    "cardboard": TextureRecipe("gravel", (168, 128, 84), 0.35, blur=1.5),
    "metal_dark": TextureRecipe("gravel", (45, 47, 52), 0.3, blur=2.0),
    "door_wood": TextureRecipe("brick", (130, 90, 60), 0.25, blur=3.0),
}


#: Files in ``skimage/data`` (present in the wheel, no download needed).
_FILES = {
    "astronaut": "astronaut.png",
    "brick": "brick.png",
    "camera": "camera.png",
    "chelsea": "chelsea.png",
    "coffee": "coffee.png",
    "coins": "coins.png",
    "grass": "grass.png",
    "gravel": "gravel.png",
    "horse": "horse.png",
    "hubble_deep_field": "hubble_deep_field.jpg",
    "immunohistochemistry": "ihc.png",
    "moon": "moon.png",
    "motorcycle_left": "motorcycle_left.png",
    "page": "page.png",
    "retina": "retina.jpg",
    "rocket": "rocket.jpg",
}


def _load_photo(name: str) -> np.ndarray:
    """RGB uint8 photograph from scikit-image's data folder."""
    import os  # noqa: PLC0415

    import skimage  # noqa: PLC0415  (only when a world is built)
    from PIL import Image  # noqa: PLC0415

    path = os.path.join(os.path.dirname(skimage.__file__), "data", _FILES[name])
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"scikit-image's photograph {path} is missing; reinstall scikit-image") from exc


def _mosaic(grey: np.ndarray, size: int, tiles: int, seed: int) -> np.ndarray:
    """A patchwork of random crops of one photograph (deterministic per seed)."""
    rng = np.random.default_rng(seed)
    cell = size // tiles
    crop = grey.shape[0] // 2
    out = np.zeros((size, size), np.float32)
    for i in range(tiles):
        for j in range(tiles):
            y0, x0 = rng.integers(0, grey.shape[0] - crop + 1, 2)
            patch = grey[y0 : y0 + crop, x0 : x0 + crop]
            patch = np.rot90(patch, int(rng.integers(4)))
            if rng.random() < 0.5:
                patch = patch[:, ::-1]
            out[i * cell : (i + 1) * cell, j * cell : (j + 1) * cell] = cv2.resize(
                np.ascontiguousarray(patch), (cell, cell), interpolation=cv2.INTER_LINEAR)
    return out


def variant_of(name: str) -> tuple[str, int | None]:
    """``(surface, variant)`` of a texture name: ``"wall_plaster__17"`` ->
    ``("wall_plaster", 17)``, ``"wall_brick"`` -> ``("wall_brick", None)``."""
    base, sep, k = name.partition(VARIANT_SEP)
    if sep and k.isdigit() and base in SURFACES:
        return base, int(k)
    return name, None


@lru_cache(maxsize=None)
def texture_rgb(name: str) -> np.ndarray:
    """RGB texture ``(S, S, 3)`` uint8 for a surface name, a surface variant
    (:func:`variant_of`: ``VARIANT_SIZE`` px, a ``VARIANT_MOSAIC`` patchwork
    seeded by the variant number) or a poster name.

    Raises KeyError for an unknown name.
    """
    base, variant = variant_of(name)
    if base in SURFACES:
        r = SURFACES[base]
        seed = sum(map(ord, base))
        if variant is not None:
            r = TextureRecipe(r.photo, r.tint, r.contrast, size=VARIANT_SIZE, blur=r.blur / 2, mosaic=VARIANT_MOSAIC)
            seed = seed * 100_003 + variant
        grey = cv2.cvtColor(_load_photo(r.photo), cv2.COLOR_RGB2GRAY).astype(np.float32)
        h, w = grey.shape
        side = min(h, w)
        grey = grey[(h - side) // 2 : (h - side) // 2 + side, (w - side) // 2 : (w - side) // 2 + side]
        if r.mosaic > 1:
            grey = _mosaic(grey, r.size, r.mosaic, seed=seed)
        else:
            grey = cv2.resize(grey, (r.size, r.size), interpolation=cv2.INTER_AREA)
        if r.blur > 0:
            grey = cv2.GaussianBlur(grey, (0, 0), r.blur)
        dev = (grey - grey.mean()) / max(float(grey.std()), 1e-6)
        rgb = np.asarray(r.tint, np.float32)[None, None, :] + (r.contrast * 40.0) * dev[..., None]
        return np.clip(rgb, 0, 255).astype(np.uint8)
    if name in POSTERS:
        # square (MuJoCo's cube textures need it); a poster box of the photo's
        # aspect ratio (poster_aspect) shows it undistorted
        return cv2.resize(_load_photo(name), (512, 512), interpolation=cv2.INTER_AREA)
    raise KeyError(f"unknown texture {name!r}")


@lru_cache(maxsize=None)
def poster_aspect(name: str) -> float:
    """Width / height of a poster photograph."""
    h, w = _load_photo(name).shape[:2]
    return w / h


@lru_cache(maxsize=None)
def texture_png(name: str) -> bytes:
    """PNG bytes of :func:`texture_rgb` (what MuJoCo's asset loader takes)."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(texture_rgb(name), cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - cv2 fails only on invalid arrays
        raise RuntimeError(f"could not encode texture {name}")
    return buf.tobytes()
