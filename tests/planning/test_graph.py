"""Dijkstra on the memory's routing graph finds the multigraph's own paths."""

import itertools

import cv2
import numpy as np
import pytest  # noqa: F401 (parametrize)
from skimage import data

from visnav.errors import NoPathError
from visnav.geometry.camera import intrinsics_from_hfov
from visnav.memory.experience import VisualExperience
from visnav.planning import view_path

K = intrinsics_from_hfov(160, 120, np.radians(60))


def _paths(graph, weight, blocked=()):
    out = {}
    for a, b in itertools.permutations(sorted(graph.nodes), 2):
        try:
            out[a, b] = view_path(graph, a, b, weight, blocked)
        except NoPathError:
            out[a, b] = None
    return out


def _on_the_multigraph(exp, weight, blocked=()):
    """The paths planned on the multigraph itself (its routing graph set aside; a copy would reorder it)."""
    routing = exp.graph.graph.pop("routing")
    try:
        return _paths(exp.graph, weight, blocked)
    finally:
        exp.graph.graph["routing"] = routing


@pytest.mark.parametrize("weight", ["length_m", "time_s"])
def test_the_routing_graph_gives_the_multigraphs_paths_ties_included(tmp_path, weight):
    """A 4 x 4 grid of places with two views each (0-length turns) and
    random loops, equal edge lengths everywhere (many ties), parallel edges,
    edges added out of node order, one edge and one view removed: every
    path planned on the routing graph is the one planned on the multigraph
    alone. (Rebuilt from the multigraph's edge list instead, a simple graph
    visits neighbours in another order, and on this graph picks another of
    two equal paths for some pairs.)"""
    img = cv2.resize(data.astronaut(), (160, 120))
    exp = VisualExperience.create(tmp_path / "m.sqlite", K)
    ids = {}
    for p in range(16):
        for f in range(2):
            ids[p, f] = exp.add_view(np.roll(img, 11 * (2 * p + f), axis=1), [float(p % 4), float(p // 4), np.pi * f],
                                     place=p, facing=("front", "rear")[f])
    rng = np.random.default_rng(3)
    pairs = [(p, p + 1) for p in range(16) if p % 4 != 3] + [(p, p + 4) for p in range(12)]
    pairs += [tuple(int(x) for x in rng.choice(16, 2, replace=False)) for _ in range(12)]  # loops: more ties
    for k in rng.permutation(len(pairs)):  # out of node order
        a, b = pairs[k]
        exp.add_edge(ids[a, int(rng.integers(2))], ids[b, int(rng.integers(2))], length_m=1.0, time_s=5.0)
    for p in range(16):
        exp.add_edge(ids[p, 0], ids[p, 1], [0.0, 0.0, np.pi], length_m=0.0, time_s=4.0, kind="turn")
    extra = exp.add_edge(ids[5, 0], ids[6, 0], length_m=0.5, time_s=9.0)  # parallel or new, cheaper by length
    exp.add_edge(ids[0, 0], ids[15, 1], length_m=3.0, time_s=1.0, persist=False)
    assert _paths(exp.graph, weight) == _on_the_multigraph(exp, weight)
    exp.remove_edge(extra)
    exp.remove_view(ids[9, 1])
    assert _paths(exp.graph, weight) == _on_the_multigraph(exp, weight)
    blocked = [(ids[1, 0], ids[2, 0]), (ids[4, 1], ids[5, 1]), (ids[5, 0], ids[6, 0])]
    assert _paths(exp.graph, weight, blocked) == _on_the_multigraph(exp, weight, blocked)
    exp.close()
