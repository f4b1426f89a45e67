"""Paths through the memory's graph of views (Sect. 4.3).

The graph is the memory's networkx ``MultiGraph`` (nodes: view ids with a
``place`` attribute; edges: traversable paths with ``a``, ``b``, ``rel_pose``
(``b``'s base pose in ``a``'s base frame, m and rad), ``length_m`` and
``time_s``). Planning uses networkx's own Dijkstra. A memory's multigraph
carries (graph attribute ``"routing"``) a simple graph of the same nodes
with one edge per pair, holding the least ``length_m`` and ``time_s`` of its
parallel edges and built in the same order; Dijkstra on it visits the same
neighbours in the same order with the same costs, so it finds the same
path, about four times faster (the multigraph's cost of an edge is a
minimum over its parallel edges, taken on every relaxation).
"""

from __future__ import annotations

from collections.abc import Iterable

import networkx as nx

from visnav.errors import InvalidInputError, NoPathError
from visnav.geometry.pose import inverse

__all__ = ["WEIGHTS", "checkpoints", "edge_between", "view_path"]

#: edge costs a path can minimise: metres driven or seconds taken
WEIGHTS = ("length_m", "time_s")


def view_path(graph: nx.MultiGraph, start: int, goal: int, weight: str = "length_m",
              blocked: Iterable[tuple[int, int]] = ()) -> list[int]:
    """Cheapest sequence of view ids from ``start`` to ``goal`` (Dijkstra,
    ``networkx.dijkstra_path``; on a multigraph the cheapest parallel edge
    counts), never along an edge between a pair of views in ``blocked``.

    ``weight`` is one of :data:`WEIGHTS`. Raises InvalidInputError for an
    unknown view or weight, NoPathError when the graph (without the blocked
    edges) does not join them.
    """
    cut = {frozenset(e) for e in blocked}
    routing = graph.graph.get("routing") if graph.is_multigraph() else None
    if routing is not None and routing.number_of_nodes() == graph.number_of_nodes():
        graph = routing  # kept in step with the multigraph by VisualExperience (module docs)
    if cut:
        graph = nx.subgraph_view(graph, filter_edge=lambda u, v, *k: frozenset((u, v)) not in cut)
    if weight not in WEIGHTS:
        raise InvalidInputError(f"weight must be 'length_m' or 'time_s', got {weight!r}")
    for v in (start, goal):
        if v not in graph:
            raise InvalidInputError(f"no view {v} in this memory")
    try:
        return [int(v) for v in nx.dijkstra_path(graph, start, goal, weight=weight)]
    except nx.NetworkXNoPath:
        comp = nx.node_connected_component(graph, start)
        why = f" without the {len(cut)} blocked edges" if cut else ""
        raise NoPathError(f"no path from view {start} to view {goal}: the graph{why} joins view {start} "
                          f"to {len(comp) - 1} other views, none of them {goal}") from None


def edge_between(graph: nx.MultiGraph, a: int, b: int, weight: str = "length_m") -> dict:
    """The cheapest edge joining ``a`` and ``b`` (a copy of its attributes),
    with ``rel_pose`` (3,) turned to read ``a -> b``; NoPathError when none."""
    data = graph.get_edge_data(a, b)
    if not data:
        raise NoPathError(f"views {a} and {b} are not joined by an edge")
    e = dict(min(data.values(), key=lambda d: d[weight]))
    if e["a"] != a:
        e["rel_pose"] = inverse(e["rel_pose"])
        e["a"], e["b"] = a, b
    return e


def checkpoints(graph: nx.MultiGraph, views: list[int]) -> list[int]:
    """The views a mission drives through along the view path ``views``
    (start first, goal last): one view per place passed, in order, leaving
    out the start's and the goal's places, then the goal view itself."""
    places = [graph.nodes[v]["place"] for v in views]
    out: list[int] = []
    for v, p in zip(views[:-1], places[:-1]):
        if p != places[0] and (not out or graph.nodes[out[-1]]["place"] != p):
            out.append(v)
    return [v for v in out if graph.nodes[v]["place"] != places[-1]] + [views[-1]]
