"""Procedural indoor worlds: a :class:`WorldSpec` from ``(layout, seed, options)``.

A world is a set of boxes (walls, furniture parts, posters, lamps) on a floor
made of axis-aligned rectangles. The same layout, seed and options always give
the same spec (all randomness comes from ``numpy.random.default_rng`` seeded
with them), and so the same MuJoCo scene and the same images.

Layouts, after the thesis's two labs (Sect. 3.4) and a third kind of place:

``lab-cluttered``
    about 6.0-7.0 m by 5.5-6.5 m: workstations (desk, monitor, PC tower,
    chair) along the walls, a desk island, cabinets and boxes; narrow aisles.
``lab-open``
    about 8-9 m by 7-8 m: a large open floor with a few tables and chairs,
    small boxes, shelves along the walls.
``corridor``
    a hallway of 10-12 m by 1.8-2.2 m with doors into two rooms
    (furnished) on one side and closed doors and posters on the other.
``office``
    a floor of 24-27 m by 14-16 m (more than 300 m2): a corridor along
    the floor that turns at a T into a second one across it, 8-11 rooms of
    different sizes on both sides, each with one door of 0.8-1.0 m onto a
    corridor; offices, meeting rooms, labs and store rooms, two neighbouring
    rooms of the same size furnished alike, a few walls of plain paint
    with nothing on them. Every wall panel has its own texture and the
    floor's pattern repeats only every 20 m. MuJoCo's renderer lights a scene
    with at most 8 lights, so the floor has 8 lamps spread over it.

Every layout is checked to have one connected free space for the robot
(obstacles inflated by the robot radius plus a margin); a seed whose random
furniture would cut the space apart is re-drawn from the same generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import networkx as nx
import numpy as np
from scipy import ndimage

from visnav.errors import UnknownLayoutError
from visnav.sim.config import WorldOptions
from visnav.sim.textures import POSTERS, VARIANT_SEP, poster_aspect

__all__ = [
    "LAYOUTS",
    "Box",
    "Item",
    "Light",
    "WorldSpec",
    "make_world",
    "door_graph",
    "doors_between",
    "rasterize_boxes",
    "room_cells",
    "room_at",
    "relight",
]

LAYOUTS = ("lab-cluttered", "lab-open", "corridor", "office")

WALL_HEIGHT = 2.6
#: a ceiling lamp's diffuse RGB under the "normal" preset
LAMP_DIFFUSE = (0.5, 0.5, 0.5)
WALL_HALF_THICKNESS = 0.05
#: Walls are built of panels at most this wide (metres).
WALL_PANEL_M = 1.3
GRID_RESOLUTION = 0.05
GRID_MARGIN = 0.25
#: Boxes whose bottom is below this height block the robot (metres); it is a
#: little above the robot's own height (0.55 m).
BLOCKING_HEIGHT = 0.6
#: Free space is checked with obstacles inflated by this much (robot radius
#: 0.17 m plus margin).
ROBOT_CLEARANCE = 0.25
#: Side of the boxes that WorldOptions.blockers puts on the floor (m).
BLOCKER_SIZE_M = 0.4


@dataclass(frozen=True)
class Box:
    """A box geom in world coordinates.

    ``center`` (x, y, z) and ``half`` (half sizes along the box's own axes) in
    metres; ``yaw`` about world z in radians; ``material`` names a texture of
    :mod:`visnav.sim.textures` or ``rgba:r,g,b,a``; ``label`` is the oracle's
    class: ``wall``, ``object`` or ``ceiling``.
    """

    name: str
    center: tuple[float, float, float]
    half: tuple[float, float, float]
    yaw: float
    material: str
    label: str

    @property
    def zmin(self) -> float:
        return self.center[2] - self.half[2]


@dataclass(frozen=True)
class Item:
    """A piece of furniture: boxes placed by one planar pose."""

    name: str
    kind: str
    pose: tuple[float, float, float]
    boxes: tuple[Box, ...]
    movable: bool


@dataclass(frozen=True)
class Light:
    """A ceiling lamp: position (metres) and diffuse RGB in [0, 1]."""

    name: str
    pos: tuple[float, float, float]
    diffuse: tuple[float, float, float]
    on: bool = True


@dataclass(frozen=True)
class WorldSpec:
    """Everything needed to build and score a world.

    Attributes
    ----------
    rooms : tuple of (xmin, ymin, xmax, ymax)
        Floor rectangles (inner wall faces); their union is the floor.
    start_pose : (x, y, theta)
        The robot's start in the world frame.
    person_path : ((x0, y0), (x1, y1)) or None
        End points of the moving person's back-and-forth walk.
    alike_rooms : tuple of (i, j)
        Pairs of :attr:`rooms` indices furnished alike (the ``office``'s twin
        rooms: the same size, door and furniture, their own posters and
        floor); ground truth for scoring, empty for the other layouts.
    """

    layout: str
    seed: int
    options: WorldOptions
    rooms: tuple[tuple[float, float, float, float], ...]
    walls: tuple[Box, ...]
    items: tuple[Item, ...]
    decor: tuple[Box, ...]
    lights: tuple[Light, ...]
    floor_material: str
    start_pose: tuple[float, float, float]
    person_path: tuple[tuple[float, float], tuple[float, float]] | None
    wall_height: float = WALL_HEIGHT
    ambient: float = 0.3
    alike_rooms: tuple[tuple[int, int], ...] = ()
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        r = np.array(self.rooms)
        return (float(r[:, 0].min()), float(r[:, 1].min()), float(r[:, 2].max()), float(r[:, 3].max()))

    @property
    def floor_area_m2(self) -> float:
        return float(self.floor_mask().sum()) * GRID_RESOLUTION**2

    def all_boxes(self) -> list[Box]:
        out = list(self.walls) + list(self.decor)
        for it in self.items:
            out.extend(it.boxes)
        return out

    def grid_bounds(self) -> tuple[float, float, float, float]:
        """The floor grid's extent: :attr:`bounds` grown by :data:`GRID_MARGIN`
        so that the outer walls lie inside the grid."""
        xmin, ymin, xmax, ymax = self.bounds
        return (xmin - GRID_MARGIN, ymin - GRID_MARGIN, xmax + GRID_MARGIN, ymax + GRID_MARGIN)

    def grid_shape(self) -> tuple[int, int]:
        """(rows, cols) of the floor grid; rows run along y, columns along x."""
        xmin, ymin, xmax, ymax = self.grid_bounds()
        return (
            int(math.ceil((ymax - ymin) / GRID_RESOLUTION)),
            int(math.ceil((xmax - xmin) / GRID_RESOLUTION)),
        )

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y of grid cell centres, each shape (rows, cols)."""
        if "centers" not in self._cache:
            xmin, ymin, _, _ = self.grid_bounds()
            rows, cols = self.grid_shape()
            xs = xmin + (np.arange(cols) + 0.5) * GRID_RESOLUTION
            ys = ymin + (np.arange(rows) + 0.5) * GRID_RESOLUTION
            self._cache["centers"] = np.meshgrid(xs, ys)
        return self._cache["centers"]

    def floor_mask(self) -> np.ndarray:
        """Floor cells, bool (rows, cols); row = y index, col = x index.

        Every layout is enclosed by its outer walls, so the floor is the rooms'
        bounding rectangle less the inner walls (door gaps are floor).
        """
        if "floor" not in self._cache:
            X, Y = self.cell_centers()
            xmin, ymin, xmax, ymax = self.bounds
            hull = (X >= xmin) & (X <= xmax) & (Y >= ymin) & (Y <= ymax)
            self._cache["floor"] = hull & ~rasterize_boxes(self, self.walls, inflate=0.0)
        return self._cache["floor"]

    def floor_mask_rooms(self) -> np.ndarray:
        """Cells inside the room rectangles (doorways excluded), bool (rows, cols)."""
        X, Y = self.cell_centers()
        m = np.zeros(X.shape, bool)
        for x0, y0, x1, y1 in self.rooms:
            m |= (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1)
        return m

    def occupied_mask(self) -> np.ndarray:
        """Cells whose column up to :data:`BLOCKING_HEIGHT` touches a box, bool (rows, cols)."""
        if "occ" not in self._cache:
            blocking = [b for b in self.all_boxes() if b.zmin < BLOCKING_HEIGHT and b.label != "ceiling"]
            # conservative: a cell touched by a box is occupied (a 3 cm desk panel
            # can fall between 5 cm cell centres)
            self._cache["occ"] = rasterize_boxes(self, blocking, inflate=GRID_RESOLUTION / 2)
        return self._cache["occ"]

    def free_mask(self) -> np.ndarray:
        """Free floor cells (floor and not occupied), bool (rows, cols)."""
        return self.floor_mask() & ~self.occupied_mask()

    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Grid (row, col) indices of world points (clipped to the grid)."""
        xmin, ymin, _, _ = self.grid_bounds()
        rows, cols = self.grid_shape()
        c = np.clip(np.floor((np.asarray(x) - xmin) / GRID_RESOLUTION).astype(int), 0, cols - 1)
        r = np.clip(np.floor((np.asarray(y) - ymin) / GRID_RESOLUTION).astype(int), 0, rows - 1)
        return r, c


def room_cells(spec: WorldSpec) -> np.ndarray:
    """Index of the :attr:`WorldSpec.rooms` rectangle each floor cell lies
    in, -1 elsewhere (walls, doorways, outside), int (rows, cols); do not modify."""
    if "room_cells" in spec._cache:
        return spec._cache["room_cells"]
    X, Y = spec.cell_centers()
    lab = np.full(X.shape, -1, int)
    floor = spec.floor_mask()
    for i, (x0, y0, x1, y1) in enumerate(spec.rooms):
        lab[floor & (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1) & (lab < 0)] = i
    spec._cache["room_cells"] = lab
    return lab


def door_graph(spec: WorldSpec) -> nx.Graph:
    """The rooms of a world (indices of :attr:`WorldSpec.rooms`) joined by
    what joins their floors: an edge of ``doors=1`` for each doorway (floor
    between two rooms that is in neither), ``doors=0`` where two rectangles
    meet without a wall (the corridors of the ``office``). Ground truth
    (the sim's own geometry), for scoring only."""
    if "door_graph" in spec._cache:
        return spec._cache["door_graph"]
    lab = room_cells(spec)
    G = nx.Graph()
    G.add_nodes_from(range(len(spec.rooms)))
    for a, b in ((lab[:, :-1], lab[:, 1:]), (lab[:-1, :], lab[1:, :])):  # rectangles that touch
        pairs = {(int(u), int(v)) for u, v in zip(a.ravel(), b.ravel()) if u >= 0 and v >= 0 and u != v}
        G.add_edges_from(pairs, doors=0)
    gaps, n = ndimage.label(spec.floor_mask() & (lab < 0), structure=np.ones((3, 3)))
    for k in range(1, n + 1):
        near = lab[ndimage.binary_dilation(gaps == k, iterations=2)]
        touched = sorted({int(v) for v in near if v >= 0})
        for i, u in enumerate(touched):
            for v in touched[i + 1:]:
                if not G.has_edge(u, v):
                    G.add_edge(u, v, doors=1)
    spec._cache["door_graph"] = G
    return G


def room_at(spec: WorldSpec, xy) -> int:
    """Index of the :attr:`WorldSpec.rooms` rectangle a floor point (x, y)
    (m, world frame) lies in; a point in a doorway or a wall counts as in the
    room of the nearest room cell. Ground truth, for scoring only."""
    lab = room_cells(spec)
    x, y = float(xy[0]), float(xy[1])
    r, c = spec.world_to_cell(x, y)
    if lab[r, c] < 0:
        X, Y = spec.cell_centers()
        d = np.where(lab >= 0, (X - x) ** 2 + (Y - y) ** 2, np.inf)
        r, c = np.unravel_index(int(np.argmin(d)), d.shape)
    return int(lab[r, c])


def doors_between(spec: WorldSpec, a_xy, b_xy) -> int | None:
    """Doorways on the route between two floor points that crosses the
    fewest (:func:`door_graph`); None when their rooms are not joined. A
    point in a doorway counts as in the nearest room."""
    rooms = [room_at(spec, a_xy), room_at(spec, b_xy)]
    try:
        return int(nx.shortest_path_length(door_graph(spec), rooms[0], rooms[1], weight="doors"))
    except nx.NetworkXNoPath:
        return None


def rasterize_boxes(spec: WorldSpec, boxes, inflate: float = 0.0) -> np.ndarray:
    """Footprints of boxes on the floor grid, bool (rows, cols).

    A cell is set when its centre lies inside a box's rotated rectangle grown
    by ``inflate`` metres on every side.
    """
    X, Y = spec.cell_centers()
    out = np.zeros(X.shape, bool)
    xmin, ymin, _, _ = spec.grid_bounds()
    for b in boxes:
        _mark_rect(out, X, Y, xmin, ymin, b.center[0], b.center[1], b.half[0] + inflate, b.half[1] + inflate, b.yaw)
    return out


def _mark_rect(out, X, Y, xmin, ymin, cx, cy, hx, hy, yaw) -> None:
    rad = math.hypot(hx, hy) + GRID_RESOLUTION
    c0 = max(int((cx - rad - xmin) / GRID_RESOLUTION), 0)
    c1 = min(int((cx + rad - xmin) / GRID_RESOLUTION) + 2, out.shape[1])
    r0 = max(int((cy - rad - ymin) / GRID_RESOLUTION), 0)
    r1 = min(int((cy + rad - ymin) / GRID_RESOLUTION) + 2, out.shape[0])
    if c0 >= c1 or r0 >= r1:
        return
    dx = X[r0:r1, c0:c1] - cx
    dy = Y[r0:r1, c0:c1] - cy
    c, s = math.cos(yaw), math.sin(yaw)
    lx = c * dx + s * dy
    ly = -s * dx + c * dy
    out[r0:r1, c0:c1] |= (np.abs(lx) <= hx) & (np.abs(ly) <= hy)


# --------------------------------------------------------------------------- furniture

def _place(name: str, pose, parts, material_default: str = "desk_grey"):
    """Boxes of an item from parts in the item frame.

    Each part is ``(suffix, (lx, ly, z), (hx, hy, hz), material, label)``;
    local x runs along the item's width, local y from front (negative) to back.
    """
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    boxes = []
    for suffix, (lx, ly, z), half, material, label in parts:
        boxes.append(
            Box(
                name=f"{name}/{suffix}",
                center=(x + c * lx - s * ly, y + s * lx + c * ly, z),
                half=half,
                yaw=yaw,
                material=material or material_default,
                label=label,
            )
        )
    return tuple(boxes)


def desk_parts(w: float, d: float, top: str, monitor: str | None, tower: bool):
    h = 0.74
    parts = [
        ("top", (0.0, 0.0, h - 0.015), (w / 2, d / 2, 0.015), top, "object"),
        ("side_l", (-w / 2 + 0.015, 0.0, (h - 0.03) / 2), (0.015, d / 2 - 0.01, (h - 0.03) / 2), top, "object"),
        ("side_r", (w / 2 - 0.015, 0.0, (h - 0.03) / 2), (0.015, d / 2 - 0.01, (h - 0.03) / 2), top, "object"),
        ("modesty", (0.0, d / 2 - 0.03, 0.40), (w / 2 - 0.03, 0.01, 0.3), top, "object"),
    ]
    if monitor is not None:
        parts += [
            ("monitor", (0.0, d / 4, h + 0.22), (0.26, 0.025, 0.17), "metal_dark", "object"),
            ("screen", (0.0, d / 4 - 0.028, h + 0.22), (0.24, 0.003, 0.15), monitor, "object"),
            ("stand", (0.0, d / 4 + 0.02, h + 0.03), (0.08, 0.06, 0.03), "metal_dark", "object"),
        ]
    if tower:
        parts.append(("tower", (w / 2 - 0.16, 0.0, 0.22), (0.1, 0.22, 0.22), "metal_dark", "object"))
    return parts


def chair_parts(fabric: str):
    return [
        ("base", (0.0, 0.0, 0.03), (0.28, 0.28, 0.03), "metal_dark", "object"),
        ("column", (0.0, 0.0, 0.24), (0.03, 0.03, 0.18), "metal_dark", "object"),
        ("seat", (0.0, 0.0, 0.46), (0.23, 0.23, 0.04), fabric, "object"),
        ("back", (0.0, 0.21, 0.78), (0.21, 0.03, 0.26), fabric, "object"),
    ]


def table_parts(w: float, d: float, top: str):
    h = 0.74
    parts = [("top", (0.0, 0.0, h - 0.02), (w / 2, d / 2, 0.02), top, "object")]
    for i, (sx, sy) in enumerate(((-1, -1), (1, -1), (-1, 1), (1, 1))):
        parts.append(
            (f"leg{i}", (sx * (w / 2 - 0.05), sy * (d / 2 - 0.05), (h - 0.04) / 2), (0.03, 0.03, (h - 0.04) / 2), "metal_dark", "object")
        )
    return parts


def cabinet_parts(w: float, d: float, h: float, poster: str | None):
    parts = [("body", (0.0, 0.0, h / 2), (w / 2, d / 2, h / 2), "desk_grey", "object")]
    if poster is not None:
        parts.append(("label", (0.0, -d / 2 - 0.004, h * 0.6), (w * 0.35, 0.003, h * 0.2), poster, "object"))
    return parts


def box_parts(s: float, h: float):
    return [("body", (0.0, 0.0, h / 2), (s / 2, s / 2, h / 2), "cardboard", "object")]


# --------------------------------------------------------------------------- builder

class _Builder:
    """Accumulates walls, items and decor while keeping aisles open."""

    def __init__(self, layout: str, seed: int, options: WorldOptions, rooms, rng: np.random.Generator):
        self.layout = layout
        self.seed = seed
        self.options = options
        self.rooms = tuple(tuple(float(v) for v in r) for r in rooms)
        self.rng = rng
        self.walls: list[Box] = []
        self.items: list[Item] = []
        self.decor: list[Box] = []
        self.lights: list[Light] = []
        self._posters = list(rng.permutation(POSTERS))
        self._proto = None
        #: give every wall panel its own texture variant (``material__k``), so that no wall image repeats
        self.unique_panels = False
        # grids of what is placed so far, kept up to date as walls and items are appended: a lab
        # tries hundreds of placements, and rasterizing every box again for each took about 1 s a world
        # (how many walls / items they cover, grid)
        self._walls_grid: tuple[int, np.ndarray] | None = None
        self._items_grids: dict[float, tuple[int, np.ndarray]] = {}
        self._free_dist: tuple[tuple[int, int], np.ndarray] | None = None

    # a throwaway spec for grid helpers (bounds and rooms only)
    def proto(self) -> WorldSpec:
        if self._proto is None:
            self._proto = WorldSpec(
                self.layout, self.seed, self.options, self.rooms, (), (), (), (), "", (0, 0, 0), None
            )
        return self._proto

    def next_poster(self) -> str:
        if not self._posters:
            self._posters = list(self.rng.permutation(POSTERS))
        return str(self._posters.pop())

    # walls ---------------------------------------------------------------
    def wall(self, name: str, x0: float, y0: float, x1: float, y1: float, gaps=(), material="wall_plaster"):
        """An axis-aligned wall along the segment (x0, y0)-(x1, y1) (its
        centre line), with door gaps given as (s0, s1) distances along it."""
        horizontal = abs(y1 - y0) < 1e-9
        length = abs(x1 - x0) if horizontal else abs(y1 - y0)
        cuts = [0.0]
        for s0, s1 in sorted(gaps):
            cuts += [s0, s1]
        cuts.append(length)
        t = WALL_HALF_THICKNESS
        for k in range(0, len(cuts), 2):
            a0, b0 = cuts[k], cuts[k + 1]
            if b0 - a0 < 1e-6:
                continue
            # panels of at most WALL_PANEL_M: each face shows its texture once, at a real-world scale
            n = max(1, math.ceil((b0 - a0) / WALL_PANEL_M))
            for j in range(n):
                a, b = a0 + (b0 - a0) * j / n, a0 + (b0 - a0) * (j + 1) / n
                mid = (a + b) / 2
                pad_lo = t if j == 0 else 0.0
                pad_hi = t if j == n - 1 else 0.0
                if horizontal:
                    cx, cy = min(x0, x1) + mid + (pad_hi - pad_lo) / 2, y0
                    half = ((b - a) / 2 + (pad_lo + pad_hi) / 2, t, WALL_HEIGHT / 2)
                else:
                    cx, cy = x0, min(y0, y1) + mid + (pad_hi - pad_lo) / 2
                    half = (t, (b - a) / 2 + (pad_lo + pad_hi) / 2, WALL_HEIGHT / 2)
                look = f"{material}{VARIANT_SEP}{len(self.walls)}" if self.unique_panels else material
                self.walls.append(Box(f"wall/{name}{k // 2}-{j}", (cx, cy, WALL_HEIGHT / 2), half, 0.0, look, "wall"))

    def room_walls(self, x0, y0, x1, y1, material, gaps=None):
        gaps = gaps or {}
        t = WALL_HALF_THICKNESS
        self.wall("s", x0 - t, y0 - t, x1 + t, y0 - t, gaps.get("s", ()), material)
        self.wall("n", x0 - t, y1 + t, x1 + t, y1 + t, gaps.get("n", ()), material)
        self.wall("w", x0 - t, y0 - t, x0 - t, y1 + t, gaps.get("w", ()), material)
        self.wall("e", x1 + t, y0 - t, x1 + t, y1 + t, gaps.get("e", ()), material)

    def poster_on(self, name: str, x: float, y: float, yaw: float, width: float, height: float | None, z: float):
        """A poster whose face looks along ``yaw`` (the direction into the room);
        ``height=None`` keeps the photograph's aspect ratio."""
        photo = self.next_poster()
        if height is None:
            height = min(width / poster_aspect(photo), 1.0)
            width = height * poster_aspect(photo)
        c, s = math.cos(yaw), math.sin(yaw)
        # the box's local y is the facing direction turned by -90 degrees
        self.decor.append(
            Box(f"poster/{name}", (x + 0.008 * c, y + 0.008 * s, z), (width / 2, 0.004, height / 2), yaw - math.pi / 2, photo, "wall")
        )

    def door_on(self, name: str, x: float, y: float, yaw: float):
        c, s = math.cos(yaw), math.sin(yaw)
        self.decor.append(Box(f"door/{name}", (x + 0.01 * c, y + 0.01 * s, 1.03), (0.45, 0.008, 1.03), yaw - math.pi / 2, "door_wood", "wall"))

    def lamps(self, x0, y0, x1, y1, spacing=3.0, max_lamps=6):
        nx = max(1, round((x1 - x0) / spacing))
        ny = max(1, round((y1 - y0) / spacing))
        while nx * ny > max_lamps:
            if nx >= ny:
                nx -= 1
            else:
                ny -= 1
        for i in range(nx):
            for j in range(ny):
                x = x0 + (i + 0.5) * (x1 - x0) / nx
                y = y0 + (j + 0.5) * (y1 - y0) / ny
                k = len(self.lights)
                self.lights.append(Light(f"lamp{k}", (x, y, WALL_HEIGHT - 0.05), LAMP_DIFFUSE))

    # furniture -----------------------------------------------------------
    def walls_grid(self) -> np.ndarray:
        """Cells of the walls and outside the rooms, bool (rows, cols); do not modify."""
        if self._walls_grid is None or self._walls_grid[0] != len(self.walls):
            spec = self.proto()
            self._walls_grid = (len(self.walls), rasterize_boxes(spec, self.walls) | ~spec.floor_mask_rooms())
        return self._walls_grid[1]

    def items_grid(self, inflate: float = 0.0) -> np.ndarray:
        """Footprints of the items' blocking boxes (below ``BLOCKING_HEIGHT``)
        grown by ``inflate`` metres, bool (rows, cols); do not modify.

        Equals ``rasterize_boxes`` of all those boxes: only the items added
        since the last call are rasterized (a footprint is a union of boxes;
        items and walls are only ever appended).
        """
        done, grid = self._items_grids.get(inflate, (0, None))
        if grid is None:
            grid = np.zeros(self.proto().cell_centers()[0].shape, bool)
        new = [b for it in self.items[done:] for b in it.boxes if b.zmin < BLOCKING_HEIGHT]
        if new:
            grid = grid | rasterize_boxes(self.proto(), new, inflate=inflate)
        self._items_grids[inflate] = (len(self.items), grid)
        return grid

    def blocked(self) -> np.ndarray:
        """Cells blocked by walls, furniture or the outside, bool (rows, cols), a new array."""
        return self.walls_grid() | self.items_grid()

    def free_distance(self) -> np.ndarray:
        """Distance of each cell to the nearest blocked cell, (rows, cols) metres; do not modify."""
        key = (len(self.walls), len(self.items))
        if self._free_dist is None or self._free_dist[0] != key:
            self._free_dist = (key, ndimage.distance_transform_edt(~self.blocked()) * GRID_RESOLUTION)
        return self._free_dist[1]

    def try_add(self, kind: str, pose, parts, movable: bool, clearance: float, against_wall: bool = False, group=()) -> bool:
        """Add an item (plus items in ``group`` placed with it) if it keeps
        ``clearance`` metres to other furniture and, unless ``against_wall``,
        to the walls. Returns whether it was added."""
        spec = self.proto()
        candidates = [(kind, pose, parts, movable)] + list(group)
        new_items = []
        for k, (knd, p, prts, mov) in enumerate(candidates):
            name = f"item/{len(self.items) + k}-{knd}"
            new_items.append(Item(name, knd, tuple(float(v) for v in p), _place(name, p, prts), mov))
        walls_grid = self.walls_grid()
        others_grid = self.items_grid(clearance)
        for it in new_items:
            blocking = [b for b in it.boxes if b.zmin < BLOCKING_HEIGHT] or list(it.boxes)
            own = rasterize_boxes(spec, blocking)
            if not own.any():
                return False
            if (own & others_grid).any():
                return False
            wall_check = own if against_wall else rasterize_boxes(spec, blocking, inflate=clearance)
            if (wall_check & walls_grid).any():
                return False
        self.items.extend(new_items)
        return True

    def finish(self, floor_material: str, start_pose, person_path, wall_height=WALL_HEIGHT, alike_rooms=()) -> WorldSpec:
        return WorldSpec(
            layout=self.layout,
            seed=self.seed,
            options=self.options,
            rooms=self.rooms,
            walls=tuple(self.walls),
            items=tuple(self.items),
            decor=tuple(self.decor),
            lights=tuple(self.lights),
            floor_material=floor_material,
            start_pose=tuple(float(v) for v in start_pose),
            person_path=person_path,
            wall_height=wall_height,
            alike_rooms=tuple(alike_rooms),
        )


def _wall_row(b: _Builder, x0, y0, x1, y1, inward_yaw, rng, make, gap_range=(0.5, 1.2), start_pad=0.15):
    """Walk along a wall segment placing items produced by ``make(rng)``
    (returns (width, depth, kind, parts, movable, group_fn) or None) with their
    backs to the wall; returns the number placed."""
    length = math.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    nx, ny = math.cos(inward_yaw), math.sin(inward_yaw)
    s = start_pad + rng.uniform(0.0, 0.6)
    placed = 0
    while s < length - 0.5:
        spec = make(rng)
        if spec is None:
            s += rng.uniform(*gap_range)
            continue
        w, d, kind, parts, movable, group_fn = spec
        if s + w > length - start_pad:
            break
        cx = x0 + ux * (s + w / 2) + nx * (d / 2 + 0.005)
        cy = y0 + uy * (s + w / 2) + ny * (d / 2 + 0.005)
        yaw = inward_yaw + math.pi / 2  # local -y (front) points into the room
        group = group_fn((cx, cy, yaw), d) if group_fn else ()
        if b.try_add(kind, (cx, cy, yaw), parts, movable, clearance=0.6, against_wall=True, group=group):
            placed += 1
            s += w + rng.uniform(*gap_range)
        else:
            s += 0.3
    return placed


def _chair_in_front(rng, fabric):
    def group(pose, depth):
        x, y, yaw = pose
        # front of the desk is local -y; a chair 0.35-0.5 m in front, facing the desk
        off = depth / 2 + rng.uniform(0.3, 0.45)
        lx = rng.uniform(-0.15, 0.15)
        c, s = math.cos(yaw), math.sin(yaw)
        cx = x + c * lx + s * off
        cy = y + s * lx - c * off
        cyaw = yaw + math.pi + rng.uniform(-0.5, 0.5)
        return [("chair", (cx, cy, cyaw), chair_parts(fabric), True)]

    return group


def _workstation_maker(top: str, p_desk: float, fabrics=("fabric_blue", "fabric_red")):
    def make(rng):
        if rng.random() > p_desk:
            return None
        w = float(rng.choice([1.2, 1.4, 1.6]))
        d = 0.7
        monitor = str(rng.choice(["page", "text", "camera", "coins", "astronaut", "chelsea"]))
        if monitor == "text":
            monitor = "page"
        parts = desk_parts(w, d, top, monitor if rng.random() < 0.85 else None, bool(rng.random() < 0.7))
        return w, d, "workstation", parts, False, _chair_in_front(rng, str(rng.choice(fabrics)))

    return make


def _storage_maker(p: float):
    def make(rng):
        if rng.random() > p:
            return None
        if rng.random() < 0.5:
            w, d, h = float(rng.uniform(0.8, 1.0)), 0.45, float(rng.uniform(1.2, 1.9))
            return w, d, "cabinet", cabinet_parts(w, d, h, None), False, None
        s = float(rng.uniform(0.35, 0.6))
        return s, s, "box", box_parts(s, float(rng.uniform(0.3, 0.6))), True, None

    return make


def _free_point(b: _Builder, rng, clearance: float, tries: int = 400, region=None):
    """A uniformly drawn point whose distance to obstacles exceeds ``clearance``."""
    spec = b.proto()
    dist = b.free_distance()
    X, Y = spec.cell_centers()
    ok = dist > clearance
    if region is not None:
        x0, y0, x1, y1 = region
        ok &= (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return None
    k = int(rng.choice(idx))
    return float(X.flat[k]), float(Y.flat[k])


def _scatter(b: _Builder, rng, n: int, make_free, clearance: float, region=None, tries_each: int = 40):
    placed = 0
    for _ in range(n):
        for _ in range(tries_each):
            p = _free_point(b, rng, clearance=0.5, region=region)
            if p is None:
                return placed
            kind, parts, movable, group = make_free(rng, p)
            yaw = float(rng.uniform(-math.pi, math.pi))
            grp = group((p[0], p[1], yaw)) if group else ()
            if b.try_add(kind, (p[0], p[1], yaw), parts, movable, clearance=clearance, group=grp):
                placed += 1
                break
    return placed


def _table_with_chairs(rng, p, top="desk_laminate"):
    w, d = float(rng.choice([1.2, 1.4, 1.6])), float(rng.choice([0.7, 0.8]))
    n_chairs = int(rng.integers(1, 4))

    def group(pose):
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        out = []
        sides = rng.permutation([(0.0, -1.0), (0.0, 1.0), (-1.0, 0.0), (1.0, 0.0)])[:n_chairs]
        for sx, sy in sides:
            lx = sx * (w / 2 + 0.25) + (rng.uniform(-0.2, 0.2) if sx == 0 else 0.0)
            ly = sy * (d / 2 + 0.25)
            cyaw = math.atan2(-(s * lx + c * ly), -(c * lx - s * ly)) + math.pi / 2 + rng.uniform(-0.3, 0.3)
            out.append(("chair", (x + c * lx - s * ly, y + s * lx + c * ly, cyaw), chair_parts("fabric_blue"), True))
        return out

    return "table", table_parts(w, d, top), True, group


def _small_box(rng, p):
    s = float(rng.uniform(0.3, 0.55))
    return "box", box_parts(s, float(rng.uniform(0.25, 0.55))), True, None


def _poster_count(rng, wall) -> int:
    """Posters, notice boards and the like: labs have one every 1.5-2 m of wall."""
    length = math.hypot(wall[2] - wall[0], wall[3] - wall[1])
    return int(rng.integers(max(1, int(length / 2.0)), max(2, int(length / 1.4)) + 1))


def _wall_decor(b: _Builder, rng, x0, y0, x1, y1, inward_yaw, n_posters, n_doors=0):
    length = math.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    slots = rng.permutation(max(1, int(length // 1.3)))
    used = 0
    for k in slots:
        s = (k + 0.5) * length / max(1, int(length // 1.3))
        x, y = x0 + ux * s, y0 + uy * s
        if used < n_doors:
            b.door_on(f"{len(b.decor)}", x, y, inward_yaw)
        elif used < n_doors + n_posters:
            w = float(rng.uniform(0.5, 0.9))
            # posters, notice boards and pictures hang low enough for a 0.5 m high camera to see them
            b.poster_on(f"{len(b.decor)}", x, y, inward_yaw, w, None, float(rng.uniform(0.75, 1.3)))
        else:
            break
        used += 1


# --------------------------------------------------------------------------- layouts

def _lab_cluttered(b: _Builder, rng) -> tuple[str, tuple]:
    (x0, y0, x1, y1), = b.rooms
    b.room_walls(x0, y0, x1, y1, "wall_plaster")
    for wall in _walls_inward(x0, y0, x1, y1):
        _wall_decor(b, rng, *wall, n_posters=_poster_count(rng, wall))
    ws = _workstation_maker("desk_laminate", 0.8)
    st = _storage_maker(0.6)
    for k, wall in enumerate(_walls_inward(x0, y0, x1, y1)):
        _wall_row(b, *wall, rng, ws if k % 2 == 0 else _mix(ws, st, rng), gap_range=(0.6, 1.0))
    # a desk island (two desks back to back, chairs on both sides), if there is room
    w = float(rng.choice([1.2, 1.4]))
    for _ in range(25):
        cx = (x0 + x1) / 2 + rng.uniform(-1.0, 1.0)
        cy = (y0 + y1) / 2 + rng.uniform(-1.0, 1.0)
        yaw = float(rng.choice([0.0, math.pi / 2]))
        c, s = math.cos(yaw), math.sin(yaw)
        front = _chair_in_front(rng, "fabric_red")
        pose_a = (cx + s * 0.355, cy - c * 0.355, yaw)
        pose_b = (cx - s * 0.355, cy + c * 0.355, yaw + math.pi)
        grp = [("desk", pose_b, desk_parts(w, 0.7, "desk_grey", "page", False), False)]
        grp += front(pose_a, 0.7) + front(pose_b, 0.7)
        if b.try_add("desk", pose_a, desk_parts(w, 0.7, "desk_grey", "camera", False), False, clearance=0.6, group=grp):
            break
    _scatter(b, rng, int(rng.integers(1, 4)), _small_box, clearance=0.6)
    b.lamps(x0, y0, x1, y1, spacing=2.6)
    return "floor_carpet", ()


def _lab_open(b: _Builder, rng) -> tuple[str, tuple]:
    (x0, y0, x1, y1), = b.rooms
    b.room_walls(x0, y0, x1, y1, "wall_plaster_blue")
    walls = _walls_inward(x0, y0, x1, y1)
    for wall in walls:
        _wall_decor(b, rng, *wall, n_posters=_poster_count(rng, wall))
    order = rng.permutation(4)
    _wall_row(b, *walls[order[0]], rng, _workstation_maker("desk_grey", 0.7), gap_range=(0.8, 1.5))
    _wall_row(b, *walls[order[1]], rng, _storage_maker(0.45), gap_range=(1.0, 2.0))
    inner = (x0 + 1.4, y0 + 1.4, x1 - 1.4, y1 - 1.4)
    _scatter(b, rng, int(rng.integers(2, 4)), _table_with_chairs, clearance=1.0, region=inner)
    _scatter(b, rng, int(rng.integers(4, 8)), _small_box, clearance=0.8, region=inner)
    b.lamps(x0, y0, x1, y1, spacing=3.0)
    return "floor_terrazzo", ()


def _corridor(b: _Builder, rng) -> tuple[str, tuple]:
    # rooms: hallway (index 0), then two rooms north of it
    hall, room_a, room_b = b.rooms
    hx0, hy0, hx1, hy1 = hall
    t = WALL_HALF_THICKNESS
    mid = room_a[2]
    door_w = float(rng.uniform(0.95, 1.1))
    if b.options.door_width_m is not None:
        door_w = float(b.options.door_width_m)
    da = float(rng.uniform(0.6, mid - hx0 - door_w - 0.6))
    db = float(rng.uniform(0.6, hx1 - mid - door_w - 0.6))
    # walls: hallway south, east, west; the shared hallway/room wall with two doors; rooms' outer walls
    b.wall("hall_s", hx0 - t, hy0 - t, hx1 + t, hy0 - t, (), "wall_brick")
    b.wall("hall_w", hx0 - t, hy0 - t, hx0 - t, hy1 + t, (), "wall_brick")
    b.wall("hall_e", hx1 + t, hy0 - t, hx1 + t, hy1 + t, (), "wall_brick")
    b.wall("hall_n", hx0 - t, hy1 + t, hx1 + t, hy1 + t, ((t + da, t + da + door_w), (t + mid - hx0 + 2 * t + db, t + mid - hx0 + 2 * t + db + door_w)), "wall_plaster")
    ry1 = room_a[3]
    b.wall("rooms_n", hx0 - t, ry1 + t, hx1 + t, ry1 + t, (), "wall_plaster")
    b.wall("rooms_w", hx0 - t, hy1 + t, hx0 - t, ry1 + t, (), "wall_plaster")
    b.wall("rooms_e", hx1 + t, hy1 + t, hx1 + t, ry1 + t, (), "wall_plaster")
    b.wall("rooms_mid", mid + t, hy1 + t, mid + t, ry1 + t, (), "wall_plaster")
    # south wall of the hallway: closed doors and posters
    _wall_decor(b, rng, hx0, hy0, hx1, hy0, math.pi / 2, n_posters=_poster_count(rng, (hx0, hy0, hx1, hy0)), n_doors=2)
    _wall_decor(b, rng, hx0, ry1, mid, ry1, -math.pi / 2, n_posters=1)
    _wall_decor(b, rng, mid + 2 * t, ry1, hx1, ry1, -math.pi / 2, n_posters=1)
    # hallway furniture against the south wall, keeping at least 1.2 m passage
    _wall_row(b, hx0, hy0, hx1, hy0, math.pi / 2, rng, _bench_maker(), gap_range=(2.0, 3.5), start_pad=1.0)
    for rx0, ry0_, rx1, ry1_ in (room_a, room_b):
        walls = _walls_inward(rx0, ry0_, rx1, ry1_)
        _wall_row(b, *walls[2], rng, _workstation_maker("desk_laminate", 0.8), gap_range=(0.5, 1.0))
        _wall_row(b, *walls[1], rng, _storage_maker(0.5), gap_range=(0.8, 1.5))
        b.lamps(rx0, ry0_, rx1, ry1_, spacing=3.0, max_lamps=2)
    b.lamps(hx0, hy0, hx1, hy1, spacing=4.0, max_lamps=3)
    return "floor_vinyl", ()


# office: the floor's outer size (x and y ranges, m), corridor width, door width, room widths along a row
OFFICE_SIZE_M = ((24.0, 27.0), (14.0, 16.0))
OFFICE_CORRIDOR_M = (1.6, 2.0)
OFFICE_DOOR_M = (0.8, 1.0)
OFFICE_ROOM_M = (3.6, 6.5)
#: MuJoCo's OpenGL renderer uses at most 8 lights (measured: a 9th lamp lights nothing)
MAX_LAMPS = 8


def _split(rng, length: float, lo: float, hi: float, pair: bool = False) -> list[float]:
    """Widths of rooms along ``length`` m with a wall of 2t between
    neighbours, each in [lo, hi]; with ``pair`` two neighbours are equally
    wide (rooms furnished alike)."""
    t2 = 2 * WALL_HALF_THICKNESS
    k = max(2, round(length / ((lo + hi) / 2)))
    inner = length - t2 * (k - 1)
    for _ in range(200):
        w = rng.dirichlet(np.full(k, 6.0)) * inner
        if pair:
            j = int(rng.integers(0, k - 1))
            w[j] = w[j + 1] = (w[j] + w[j + 1]) / 2
        if w.min() >= lo and w.max() <= hi:
            return [float(v) for v in w]
    return [inner / k] * k


def _office_rooms(rng) -> list[tuple[float, float, float, float]]:
    """Rectangles (inner wall faces) of an office floor: the corridor along
    x (index 0), the corridor across it (1), then the south row, the north
    row and the east column of rooms."""
    t = WALL_HALF_THICKNESS
    W = round(float(rng.uniform(*OFFICE_SIZE_M[0])), 2)
    H = round(float(rng.uniform(*OFFICE_SIZE_M[1])), 2)
    cw = round(float(rng.uniform(*OFFICE_CORRIDOR_M)), 2)
    east = round(float(rng.uniform(5.0, 6.5)), 2)
    xv = W - east - cw - 2 * t  # the cross corridor's west face
    ds = round(float(rng.uniform(5.0, 6.2)), 2)  # depth of the south rooms
    yh0, yh1 = ds + 2 * t, ds + 2 * t + cw
    rooms = [(0.0, yh0, xv, yh1), (xv, 0.0, xv + cw, H)]
    for y0, y1, pair in ((0.0, ds, False), (yh1 + 2 * t, H, True)):
        x = 0.0
        for w in _split(rng, xv - 2 * t, *OFFICE_ROOM_M, pair=pair):
            rooms.append((x, y0, x + w, y1))
            x += w + 2 * t
    y = 0.0
    for h in _split(rng, H, 4.5, 8.0):
        rooms.append((xv + cw + 2 * t, y, W, y + h))
        y += h + 2 * t
    return [tuple(round(v, 4) for v in r) for r in rooms]


def _segment(b: _Builder, name: str, axis: str, at: float, lo: float, hi: float, doors=(), material="wall_plaster"):
    """A wall of thickness 2t whose centre line is ``axis = at`` ("x" or
    "y") and which covers exactly ``[lo, hi]`` along the other axis (walls
    meet face to face, never overlapping, so no two faces lie in one
    plane); ``doors`` are (start, end) openings in the same coordinate."""
    t = WALL_HALF_THICKNESS
    # :meth:`_Builder.wall` grows each piece by t at its ends, doorways included: cut t more on each side
    gaps = [(d0 - lo - 2 * t, d1 - lo) for d0, d1 in doors]
    if axis == "y":
        b.wall(name, lo + t, at, hi - t, at, gaps, material)
    else:
        b.wall(name, at, lo + t, at, hi - t, gaps, material)


def _office_lamps(b: _Builder) -> None:
    """:data:`MAX_LAMPS` lamps on a 4 x 2 grid over the floor, each moved to
    the nearest point at least 0.5 m from any wall."""
    spec = b.proto()
    xmin, ymin, xmax, ymax = spec.bounds
    dist = ndimage.distance_transform_edt(~b.walls_grid()) * GRID_RESOLUTION
    X, Y = spec.cell_centers()
    ok = dist > 0.5
    for i in range(4):
        for j in range(2):
            gx, gy = xmin + (i + 0.5) * (xmax - xmin) / 4, ymin + (j + 0.5) * (ymax - ymin) / 2
            k = int(np.argmin(np.where(ok, (X - gx) ** 2 + (Y - gy) ** 2, np.inf)))
            b.lights.append(Light(f"lamp{len(b.lights)}", (float(X.flat[k]), float(Y.flat[k]), WALL_HEIGHT - 0.05),
                                  LAMP_DIFFUSE))


def _trim(wall, at_start: float, at_end: float):
    """A wall face (xa, ya, xb, yb, yaw) shortened at its ends (m)."""
    xa, ya, xb, yb, yaw = wall
    L = math.hypot(xb - xa, yb - ya)
    ux, uy = (xb - xa) / L, (yb - ya) / L
    return (xa + ux * at_start, ya + uy * at_start, xb - ux * at_end, yb - uy * at_end, yaw)


def _furnish_room(b: _Builder, rng, room, door_side: int, kind: str, clear=(1.0, 1.0)) -> None:
    """Furniture of one office room; ``door_side`` indexes
    :func:`_walls_inward` (0 S, 1 E, 2 N, 3 W). Nothing stands against the
    door's wall, and the side walls ``door_side + 1`` and ``door_side + 3``
    stay free for ``clear`` metres from it (more where a side has a door
    into the next room)."""
    x0, y0, x1, y1 = room
    walls = _walls_inward(x0, y0, x1, y1)
    far = walls[(door_side + 2) % 4]
    # walls are walked with the room on the left: side (door_side + 1) starts at the door's wall, (door_side + 3) ends there
    side_a = _trim(walls[(door_side + 1) % 4], clear[0], 0.15)
    side_b = _trim(walls[(door_side + 3) % 4], 0.15, clear[1])
    inner = (x0 + 1.4, y0 + 1.4, x1 - 1.4, y1 - 1.4)
    if kind == "office":
        _wall_row(b, *far, rng, _workstation_maker("desk_laminate", 0.85), gap_range=(0.5, 1.0))
        _wall_row(b, *side_a, rng, _workstation_maker("desk_grey", 0.7), gap_range=(0.6, 1.2))
        _wall_row(b, *side_b, rng, _storage_maker(0.6), gap_range=(0.8, 1.6))
    elif kind == "meeting":
        _scatter(b, rng, int(rng.integers(1, 3)), _table_with_chairs, clearance=1.0, region=inner)
        _wall_row(b, *far, rng, _storage_maker(0.5), gap_range=(1.0, 2.0))
    elif kind == "lab":
        ws = _workstation_maker("desk_grey", 0.8)
        _wall_row(b, *far, rng, ws, gap_range=(0.6, 1.0))
        _wall_row(b, *side_a, rng, _mix(ws, _storage_maker(0.6), rng), gap_range=(0.6, 1.0))
        _wall_row(b, *side_b, rng, ws, gap_range=(0.6, 1.0))
        _scatter(b, rng, int(rng.integers(1, 3)), _small_box, clearance=0.7, region=inner)
    else:  # a store room
        for wall in (far, side_a, side_b):
            _wall_row(b, *wall, rng, _storage_maker(0.85), gap_range=(0.3, 0.8))
        _scatter(b, rng, int(rng.integers(2, 5)), _small_box, clearance=0.7, region=inner)


def _posters_between(b: _Builder, rng, wall, openings, every: float = 2.5) -> None:
    """Posters along a corridor wall face, one in about ``every`` metres,
    none over a doorway (``openings`` along the face's axis)."""
    xa, ya, xb, yb, yaw = wall
    L = math.hypot(xb - xa, yb - ya)
    ux, uy = (xb - xa) / L, (yb - ya) / L
    horizontal = abs(yb - ya) < 1e-9
    s = float(rng.uniform(0.8, 1.6))
    while s < L - 0.8:
        x, y = xa + ux * s, ya + uy * s
        c = x if horizontal else y
        if all(c < d0 - 0.6 or c > d1 + 0.6 for d0, d1 in openings):
            b.poster_on(f"{len(b.decor)}", x, y, yaw, float(rng.uniform(0.5, 0.9)), None, float(rng.uniform(0.8, 1.3)))
            s += every * float(rng.uniform(0.8, 1.3))
        else:
            s += 0.3


def _office(b: _Builder, rng) -> tuple[str, tuple]:
    t = WALL_HALF_THICKNESS
    b.unique_panels = True
    hall, cross, *rooms = b.rooms
    W, H = max(r[2] for r in b.rooms), max(r[3] for r in b.rooms)
    xv, cw = cross[0], cross[2] - cross[0]
    yh0, yh1 = hall[1], hall[3]
    south = [r for r in rooms if r[3] <= yh0]
    north = [r for r in rooms if r[1] >= yh1]
    east = [r for r in rooms if r[0] >= xv + cw]
    dw_range = OFFICE_DOOR_M if b.options.door_width_m is None else (b.options.door_width_m,) * 2

    def door(lo, hi):  # an opening at least 0.8 m from the room's corners
        w = float(rng.uniform(*dw_range))
        d0 = float(rng.uniform(lo + 0.8, max(lo + 0.8, hi - 0.8 - w)))
        return (d0, d0 + w)

    # the pair of equally wide north rooms (furnished alike)
    widths = [r[2] - r[0] for r in north]
    pair = next((j for j in range(len(north) - 1) if abs(widths[j] - widths[j + 1]) < 1e-3), None)
    doors_s = [door(r[0], r[2]) for r in south]
    doors_n = [door(r[0], r[2]) for r in north]
    if pair is not None:  # the same door, at the same place in both rooms
        off = doors_n[pair][0] - north[pair][0]
        doors_n[pair + 1] = (north[pair + 1][0] + off, north[pair + 1][0] + off + doors_n[pair][1] - doors_n[pair][0])
    doors_e = [door(r[1], r[3]) for r in east]
    # a suite in the south row and one in the east column: two rooms joined by a door near the corridor, one of
    # them reached only through the other (so some routes cross three doors)
    suites = {}  # (row name, partition k) -> the opening along the partition
    clear = {}  # (row name, room k) -> (clear from the door wall at side door+1, at side door+3)
    for name, row, doors, side_lo in (("ps", south, doors_s, True), ("pe", east, doors_e, False)):
        k = int(rng.integers(0, len(row) - 1))
        w = float(rng.uniform(*dw_range))
        if name == "ps":  # the partition runs along y; the corridor is at its north end (y = ds)
            opening = (row[k][3] - 0.3 - w, row[k][3] - 0.3)
            clear[(name, k)], clear[(name, k + 1)] = (1.0, 0.3 + w + 0.6), (0.3 + w + 0.6, 1.0)
        else:  # along x; the corridor is at its west end
            opening = (row[k][0] + 0.3, row[k][0] + 0.3 + w)
            clear[(name, k)], clear[(name, k + 1)] = (1.0, 0.3 + w + 0.6), (0.3 + w + 0.6, 1.0)
        suites[(name, k)] = opening
        doors[k + int(rng.integers(0, 2))] = None  # the inner room of the suite
    # outer walls, then the corridors' walls with the doors, then the walls between rooms
    _segment(b, "out_s", "y", -t, -2 * t, W + 2 * t, material="wall_plaster")
    _segment(b, "out_n", "y", H + t, -2 * t, W + 2 * t, material="wall_plaster")
    _segment(b, "out_w", "x", -t, 0.0, H, material="wall_plaster")
    _segment(b, "out_e", "x", W + t, 0.0, H, material="wall_plaster")
    _segment(b, "hall_s", "y", yh0 - t, 0.0, xv - 2 * t, [d for d in doors_s if d], "wall_plaster_blue")
    _segment(b, "hall_n", "y", yh1 + t, 0.0, xv - 2 * t, doors_n, "wall_plaster_blue")
    _segment(b, "cross_ws", "x", xv - t, 0.0, yh0, material="wall_brick")
    _segment(b, "cross_wn", "x", xv - t, yh1, H, material="wall_brick")
    _segment(b, "cross_e", "x", xv + cw + t, 0.0, H, [d for d in doors_e if d], "wall_brick")
    # two or three of the walls between rooms are plain paint (and get no posters)
    between = [(name, k) for row, name in ((south, "ps"), (north, "pn")) for k in range(len(row) - 1)]
    plain = {between[i] for i in rng.permutation(len(between))[:int(rng.integers(2, 4))]}
    for row, name in ((south, "ps"), (north, "pn")):
        for k, r in enumerate(row[:-1]):
            material = "wall_plain" if (name, k) in plain else "wall_plaster"
            _segment(b, f"{name}{k}", "x", r[2] + t, r[1], r[3], [suites[(name, k)]] if (name, k) in suites else (), material)
    for k, r in enumerate(east[:-1]):
        _segment(b, f"pe{k}", "y", r[3] + t, r[0], r[2], [suites[("pe", k)]] if ("pe", k) in suites else (), "wall_plaster")
    bare = plain | set(suites)  # walls without posters: plain paint, or a door in them
    # posters: along the corridors between the doors, and on the rooms' walls but the door's and plain ones
    _posters_between(b, rng, (0.0, yh0, xv - 2 * t, yh0, math.pi / 2), [d for d in doors_s if d])
    _posters_between(b, rng, (xv - 2 * t, yh1, 0.0, yh1, -math.pi / 2), doors_n)
    _posters_between(b, rng, (xv + cw, 0.0, xv + cw, H, math.pi), [d for d in doors_e if d])
    _posters_between(b, rng, (xv, H, xv, yh1, 0.0), ())
    _posters_between(b, rng, (xv, yh0, xv, 0.0, 0.0), ())
    kinds = ("office", "meeting", "lab", "store")
    groups = [(south, 2, "ps"), (north, 0, "pn"), (east, 3, "pe")]
    for row, door_side, pname in groups:
        # the walls between rooms: partition k-1 is room k's west (south of it in the east column), k its east (north)
        before, after = (0, 2) if pname == "pe" else (3, 1)
        for k, r in enumerate(row):
            walls = _walls_inward(*r)
            for side, wall in enumerate(walls):
                if side == door_side or (side == before and (pname, k - 1) in bare) or \
                        (side == after and (pname, k) in bare):
                    continue
                _wall_decor(b, rng, *wall, n_posters=max(1, _poster_count(rng, wall) - 1))
            if pname == "pn" and pair is not None and k == pair + 1:
                continue  # furnished below, as a copy of its twin
            kind = kinds[int(rng.integers(len(kinds)))]
            start = len(b.items)
            _furnish_room(b, rng, r, door_side, kind, clear.get((pname, k), (1.0, 1.0)))
            if pname == "pn" and k == pair:
                dx = row[pair + 1][0] - r[0]
                for it in b.items[start:]:
                    twin = _shift_item(it, dx, 0.0, 0.0)
                    b.items.append(replace(twin, name=f"item/{len(b.items)}-{it.kind}",
                                           boxes=tuple(replace(bx, name=bx.name.replace(it.name, f"item/{len(b.items)}-{it.kind}"))
                                                       for bx in twin.boxes)))
    _office_lamps(b)
    alike = () if pair is None else ((b.rooms.index(north[pair]), b.rooms.index(north[pair + 1])),)
    return "floor_office", alike


def _bench_maker():
    def make(rng):
        if rng.random() < 0.5:
            w = float(rng.uniform(1.2, 1.6))
            return w, 0.4, "bench", [("seat", (0.0, 0.0, 0.225), (w / 2, 0.2, 0.225), "door_wood", "object")], False, None
        return 0.35, 0.35, "bin", box_parts(0.35, 0.6), True, None

    return make


def _mix(a, b, rng):
    def make(r):
        return a(r) if r.random() < 0.5 else b(r)

    return make


def _walls_inward(x0, y0, x1, y1):
    """The four inner wall faces of a room as (xa, ya, xb, yb, inward_yaw),
    each walked so that the room is on its left."""
    return [
        (x0, y0, x1, y0, math.pi / 2),  # south wall, faces north
        (x1, y0, x1, y1, math.pi),  # east wall, faces west
        (x1, y1, x0, y1, -math.pi / 2),  # north wall, faces south
        (x0, y1, x0, y0, 0.0),  # west wall, faces east
    ]


def _rooms_for(layout: str, rng) -> list[tuple[float, float, float, float]]:
    if layout == "lab-cluttered":
        return [(0.0, 0.0, round(float(rng.uniform(6.0, 7.0)), 2), round(float(rng.uniform(5.5, 6.5)), 2))]
    if layout == "lab-open":
        return [(0.0, 0.0, round(float(rng.uniform(8.0, 9.0)), 2), round(float(rng.uniform(7.0, 8.0)), 2))]
    if layout == "office":
        return _office_rooms(rng)
    length = round(float(rng.uniform(10.0, 12.0)), 2)
    width = round(float(rng.uniform(1.8, 2.2)), 2)
    depth = round(float(rng.uniform(2.6, 3.2)), 2)
    mid = round(length / 2 + float(rng.uniform(-1.0, 1.0)), 2)
    t2 = 2 * WALL_HALF_THICKNESS
    return [
        (0.0, 0.0, length, width),
        (0.0, width + t2, mid, width + t2 + depth),
        (mid + t2, width + t2, length, width + t2 + depth),
    ]


_LAYOUT_FN = {"lab-cluttered": _lab_cluttered, "lab-open": _lab_open, "corridor": _corridor, "office": _office}


def _connected(spec: WorldSpec) -> tuple[bool, np.ndarray]:
    """Is the free space, with obstacles inflated for the robot, one piece?
    Returns (ok, mask of the largest piece)."""
    free = spec.free_mask()
    dist = ndimage.distance_transform_edt(free) * GRID_RESOLUTION
    ok_cells = dist > ROBOT_CLEARANCE
    lab, n = ndimage.label(ok_cells, structure=np.ones((3, 3)))
    if n == 0:
        return False, ok_cells
    sizes = ndimage.sum(ok_cells, lab, index=np.arange(1, n + 1))
    big = int(np.argmax(sizes)) + 1
    # pockets that are not reachable (under desks, behind chairs) are allowed if small
    return bool(sizes[big - 1] >= 0.93 * sizes.sum()), lab == big


def _pick_start(spec: WorldSpec, reachable: np.ndarray, rng) -> tuple[float, float, float]:
    free = spec.free_mask()
    dist = ndimage.distance_transform_edt(free) * GRID_RESOLUTION
    ok = reachable & (dist > 0.6)
    if not ok.any():
        ok = reachable & (dist > 0.4)
    X, Y = spec.cell_centers()
    k = int(rng.choice(np.flatnonzero(ok)))
    return float(X.flat[k]), float(Y.flat[k]), float(rng.uniform(-math.pi, math.pi))


def _pick_person_path(spec: WorldSpec, reachable: np.ndarray, rng):
    """End points of a straight walk through free floor, away from the robot's
    start; the longest found, with looser limits where the floor is tight."""
    free = spec.free_mask()
    dist = ndimage.distance_transform_edt(free) * GRID_RESOLUTION
    X, Y = spec.cell_centers()
    start = np.array(spec.start_pose[:2])
    for min_len, clear, away in ((2.5, 0.45, 1.0), (1.5, 0.35, 0.7), (1.0, 0.3, 0.5)):
        ok = reachable & (dist > clear)
        idx = np.flatnonzero(ok)
        if idx.size < 2:
            continue
        best = None
        for _ in range(400):
            a, c = rng.choice(idx, 2)
            p, q = np.array([X.flat[a], Y.flat[a]]), np.array([X.flat[c], Y.flat[c]])
            length = float(np.linalg.norm(q - p))
            if length < min_len:
                continue
            n = int(length / 0.05) + 2
            pts = p[None] + np.linspace(0, 1, n)[:, None] * (q - p)[None]
            r, cc = spec.world_to_cell(pts[:, 0], pts[:, 1])
            if not ok[r, cc].all():
                continue
            t = np.clip(np.dot(start - p, q - p) / length**2, 0, 1)
            if np.linalg.norm(p + t * (q - p) - start) < away:
                continue
            if best is None or length > best[0]:
                best = (length, (tuple(map(float, p)), tuple(map(float, q))))
            if length > 4.0:
                break
        if best is not None:
            return best[1]
    return None


def _move_furniture(spec: WorldSpec, rng) -> WorldSpec:
    """Scene change: shift and turn about a third of the movable items."""
    items = list(spec.items)
    movable = [i for i, it in enumerate(items) if it.movable]
    chosen = rng.permutation(movable)[: max(1, len(movable) // 3)] if movable else []
    for i in chosen:
        it = items[i]
        for _ in range(30):
            ang = rng.uniform(-math.pi, math.pi)
            r = rng.uniform(0.3, 0.8)
            dx, dy, dyaw = r * math.cos(ang), r * math.sin(ang), rng.uniform(-0.8, 0.8)
            moved = _shift_item(it, dx, dy, dyaw)
            trial = replace(spec, items=tuple(items[:i] + [moved] + items[i + 1 :]), _cache={})
            others = [b for j, o in enumerate(trial.items) if j != i for b in o.boxes if b.zmin < BLOCKING_HEIGHT]
            own = rasterize_boxes(trial, [b for b in moved.boxes if b.zmin < BLOCKING_HEIGHT], inflate=0.3)
            blocked = rasterize_boxes(trial, list(trial.walls) + others) | ~trial.floor_mask_rooms()
            if (own & blocked).any():
                continue
            sx, sy = spec.start_pose[:2]
            if math.hypot(moved.pose[0] - sx, moved.pose[1] - sy) < 0.9:
                continue
            if _connected(trial)[0]:
                items[i] = moved
                break
    return replace(spec, items=tuple(items), _cache={})


def _shift_item(it: Item, dx: float, dy: float, dyaw: float) -> Item:
    x, y, yaw = it.pose
    c, s = math.cos(dyaw), math.sin(dyaw)
    boxes = []
    for b in it.boxes:
        rx, ry = b.center[0] - x, b.center[1] - y
        boxes.append(replace(b, center=(x + dx + c * rx - s * ry, y + dy + s * rx + c * ry, b.center[2]), yaw=b.yaw + dyaw))
    return replace(it, pose=(x + dx, y + dy, yaw + dyaw), boxes=tuple(boxes))


def _apply_lighting(spec: WorldSpec) -> WorldSpec:
    preset = spec.options.lighting
    lights = list(spec.lights)
    ambient = 0.3
    if preset == "dim":
        lights = [replace(l, diffuse=(0.18, 0.18, 0.18)) for l in lights]
        ambient = 0.12
    elif preset == "warm":
        lights = [replace(l, diffuse=(0.62, 0.5, 0.32)) for l in lights]
        ambient = 0.26
    elif preset == "one-light-off":
        lights[0] = replace(lights[0], on=False, diffuse=(0.0, 0.0, 0.0))
    return replace(spec, lights=tuple(lights), ambient=ambient, _cache={})


def relight(spec: WorldSpec, preset: str) -> WorldSpec:
    """``spec`` under another lighting preset (one of ``LIGHTING_PRESETS``):
    the same world with its lamps and ambient light as :func:`make_world`
    sets them for ``options.lighting == preset``.

    Raises
    ------
    InvalidInputError
        For an unknown preset.
    """
    options = replace(spec.options, lighting=preset)
    options.validate()
    lamps = tuple(replace(li, diffuse=LAMP_DIFFUSE, on=True) for li in spec.lights)
    return _apply_lighting(replace(spec, options=options, lights=lamps, _cache={}))


def make_world(layout: str, seed: int = 0, options: WorldOptions | None = None) -> WorldSpec:
    """Build the deterministic spec of a world.

    Parameters
    ----------
    layout : str
        One of :data:`LAYOUTS`.
    seed : int
        Any non-negative integer; the same seed gives the same world.
    options : WorldOptions, optional
        Lighting preset, scene change, moving obstacle.

    Raises
    ------
    UnknownLayoutError
        For a layout name not in :data:`LAYOUTS`.
    """
    if layout not in LAYOUTS:
        raise UnknownLayoutError(f"unknown layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    if int(seed) < 0:
        raise UnknownLayoutError(f"seed must be a non-negative integer, got {seed}")
    options = options or WorldOptions()
    options.validate()
    rng = np.random.default_rng([int(seed), LAYOUTS.index(layout)])
    for _attempt in range(20):
        rooms = _rooms_for(layout, rng)
        b = _Builder(layout, int(seed), options, rooms, rng)
        floor_material, alike = _LAYOUT_FN[layout](b, rng)
        if options.floor_like_walls:
            floor_material = "floor_plaster"
        spec = b.finish(floor_material, (0.0, 0.0, 0.0), None, alike_rooms=alike)
        ok, reachable = _connected(spec)
        if ok or options.door_width_m is not None:  # a forced narrow door may cut the rooms off
            break
    else:  # pragma: no cover - every layout succeeds within a few attempts
        raise RuntimeError(f"could not build a connected {layout} world for seed {seed}")
    spec = replace(spec, start_pose=_pick_start(spec, reachable, rng), _cache={})
    if options.moving_obstacle:
        spec = replace(spec, person_path=_pick_person_path(spec, reachable, np.random.default_rng([int(seed), 77])))
    if options.scene_change:
        spec = _move_furniture(spec, np.random.default_rng([int(seed), 99]))
    if options.blockers:
        spec = _add_blockers(spec, options.blockers)
    return _apply_lighting(spec)


def _add_blockers(spec: WorldSpec, points) -> WorldSpec:
    """Fault: a cardboard box of :data:`BLOCKER_SIZE_M` (0.55 m high: the
    sonars see it) standing at each floor point, a new obstacle no stored
    view has seen."""
    s = BLOCKER_SIZE_M
    items = [Item(f"blocker{k}", "box", (float(x), float(y), 0.0),
                  _place(f"blocker{k}", (float(x), float(y), 0.0), box_parts(s, 0.55), "cardboard"), False)
             for k, (x, y) in enumerate(points)]
    return replace(spec, items=spec.items + tuple(items), _cache={})
