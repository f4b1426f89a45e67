"""Paths on occupancy grids: a boolean array ``ok`` of shape (rows, cols),
True where the robot's centre may be, with square cells of ``resolution_m``.

A grid comes with ``world_to_cell(x, y) -> (row, col)`` (arrays or scalars,
world metres to integer cells) and the cell centres ``X, Y`` (rows, cols)
in world metres, as :class:`visnav.sim.layouts.LayoutSpec` provides them;
nothing here knows where the grid came from (a robot's own map or a world's
ground truth).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import networkx as nx
import numpy as np

from visnav.errors import NoPathError

__all__ = ["grid_graph", "shortcut", "shortest_free_path_m", "spread_route"]

WorldToCell = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def grid_graph(ok: np.ndarray) -> nx.Graph:
    """The 8-connected graph of the True cells of a (rows, cols) grid, edge
    ``weight`` in cells (1 or sqrt 2); a diagonal step only where both cells
    beside it are free too (no corner cutting)."""
    G = nx.grid_2d_graph(*ok.shape)
    G.remove_nodes_from([tuple(n) for n in np.argwhere(~ok)])
    for (r, c) in list(G.nodes):
        for dr, dc in ((1, 1), (1, -1)):
            if (r + dr, c + dc) in G and (r + dr, c) in G and (r, c + dc) in G:
                G.add_edge((r, c), (r + dr, c + dc), weight=math.sqrt(2))
    nx.set_edge_attributes(G, {e: 1.0 for e in G.edges if "weight" not in G.edges[e]}, "weight")
    return G


def shortest_free_path_m(ok: np.ndarray, a_cell, b_cell, resolution_m: float, step: int = 2) -> float | None:
    """Length (m) of the shortest 8-connected path over ``ok`` between the
    free cells nearest ``a_cell`` and ``b_cell`` ((row, col), may be
    fractional), on the grid subsampled by ``step`` (a smaller graph; the
    length is then good to about a cell of the coarse grid); None when the
    free floor does not join them. networkx A* with no heuristic."""
    G = grid_graph(ok[::step, ::step])
    nodes = np.array(list(G.nodes))
    if len(nodes) == 0:
        return None

    def node(rc):
        return tuple(nodes[int(np.argmin(np.hypot(nodes[:, 0] - rc[0] / step, nodes[:, 1] - rc[1] / step)))])

    try:
        return float(nx.astar_path_length(G, node(a_cell), node(b_cell), weight="weight") * resolution_m * step)
    except nx.NetworkXNoPath:
        return None


def _farthest_in_sight(xy: np.ndarray, i: int, ok, world_to_cell: WorldToCell, resolution_m: float,
                       steps: dict) -> int:
    """The last route point ``j > i + 1`` joined to ``xy[i]`` by a straight
    line over ``ok`` cells, else ``i + 1``.

    A line is sampled every half grid cell (``n`` points, ends included);
    all candidate lines are tested at once. ``steps`` caches
    ``np.linspace(0, 1, n)`` by ``n``.
    """
    js = np.arange(i + 2, len(xy))
    if len(js) == 0:
        return i + 1
    a = xy[i]
    ns = [int(np.linalg.norm(xy[j] - a) / (resolution_m / 2)) + 2 for j in js]
    for n in ns:
        if n not in steps:
            steps[n] = np.linspace(0, 1, n)
    s = np.concatenate([steps[n] for n in ns])[:, None]
    b = np.repeat(xy[js], ns, axis=0)
    p = a[None] * (1 - s) + b * s
    r, c = world_to_cell(p[:, 0], p[:, 1])
    starts = np.concatenate([[0], np.cumsum(ns)[:-1]])
    free = np.logical_and.reduceat(ok[r, c], starts)
    return int(js[free].max()) if free.any() else i + 1


def shortcut(xy: np.ndarray, ok: np.ndarray, world_to_cell: WorldToCell, resolution_m: float) -> np.ndarray:
    """Route points ``xy`` (N, 2), world metres, thinned by line of sight over
    ``ok``: from each kept point straight to the farthest later point it sees."""
    out = [xy[0]]
    i, steps = 0, {}
    while i < len(xy) - 1:
        i = _farthest_in_sight(xy, i, ok, world_to_cell, resolution_m, steps)
        out.append(xy[i])
    return np.array(out)


def _visit_order(points: list[np.ndarray]) -> list[int]:
    """Greedy nearest-neighbour order of ``points`` from the first."""
    order = [0]
    left = set(range(1, len(points)))
    while left:
        last = points[order[-1]]
        nxt = min(left, key=lambda i: float(np.linalg.norm(points[i] - last)))
        order.append(nxt)
        left.remove(nxt)
    return order


def spread_route(ok: np.ndarray, ok_wide: np.ndarray, X: np.ndarray, Y: np.ndarray, world_to_cell: WorldToCell,
                 resolution_m: float, start_xy: np.ndarray, n_waypoints: int, rng: np.random.Generator) -> np.ndarray:
    """A route from ``start_xy`` that visits spread-out places of the free floor ``ok``.

    Waypoints are chosen by farthest-point sampling over ``ok`` (with a
    little noise from ``rng``), visited greedily nearest-first, joined by
    shortest grid paths (networkx A*, Euclidean heuristic) and each leg
    shortened by line of sight over ``ok_wide`` (a wider margin than ``ok``:
    a follower cuts corners).

    Returns the route's world (x, y) points, shape (M, 2), starting at
    ``start_xy``. Raises NoPathError when ``ok`` has fewer than 4 cells or
    no waypoint is reachable.
    """
    cells = np.argwhere(ok)
    if len(cells) < 4:
        raise NoPathError("no free floor with the clearance around the robot")
    start = np.asarray(start_xy, float)
    pts = np.column_stack([X[ok], Y[ok]])
    chosen = [start]
    d = np.linalg.norm(pts - start, axis=1)
    for _ in range(n_waypoints):
        k = int(np.argmax(d + rng.uniform(0, 0.3, len(d))))
        chosen.append(pts[k])
        d = np.minimum(d, np.linalg.norm(pts - pts[k], axis=1))
    order = _visit_order(chosen)
    G = grid_graph(ok)

    def cell_of(p):
        r, c = world_to_cell(p[0], p[1])
        if (int(r), int(c)) in G:
            return int(r), int(c)
        k = int(np.argmin(np.linalg.norm(cells - np.array([r, c]), axis=1)))
        return int(cells[k, 0]), int(cells[k, 1])

    def h(a, b):
        return math.hypot(a[0] - b[0], a[1] - b[1])

    legs = []
    here = cell_of(chosen[order[0]])
    for i in order[1:]:
        goal = cell_of(chosen[i])
        try:
            path = nx.astar_path(G, here, goal, heuristic=h, weight="weight")
        except nx.NetworkXNoPath:
            continue
        leg = np.array([[X[r, c], Y[r, c]] for r, c in path])
        if not legs:
            leg[0] = start
        # shorten each leg on its own: shortcuts across legs would skip places
        legs.append(shortcut(leg, ok_wide, world_to_cell, resolution_m) if len(leg) > 1 else leg)
        here = goal
    if not legs:
        raise NoPathError("no waypoint is reachable from the robot's start")
    return np.vstack([legs[0]] + [leg[1:] for leg in legs[1:]])
