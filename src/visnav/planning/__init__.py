"""Planning (Sect. 4.3): paths through the memory's graph of views, and paths
on occupancy grids.

* :mod:`visnav.planning.graph`: Dijkstra through the view graph
  (:func:`view_path`), the cheapest edge between two views
  (:func:`edge_between`) and the checkpoints a mission drives through
  (:func:`checkpoints`).
* :mod:`visnav.planning.grid`: the 8-connected graph of a grid's free cells
  (:func:`grid_graph`), shortest free paths on it (:func:`shortest_free_path_m`,
  the reference of path ratios), line-of-sight shortening (:func:`shortcut`)
  and a route through spread-out places (:func:`spread_route`, the teach
  route's planner).
* :mod:`visnav.planning.camera_path`: camera paths that keep a planar target
  in view, on a potential field in the camera's pose space (Sect. 5.4.2), and
  their image trajectories.
"""

from visnav.planning.graph import checkpoints, edge_between, view_path
from visnav.planning.grid import grid_graph, shortcut, shortest_free_path_m, spread_route

__all__ = ["checkpoints", "edge_between", "grid_graph", "shortcut", "shortest_free_path_m", "spread_route",
           "view_path"]
