"""Global routes on the static map, for the leg-by-leg escape strategy (``escape``).

The tractor's reference point (midpoint between its axles) is planned for, with every
obstacle inflated by ``r = B + margin`` (B: the bodies' half width with clearance) and the
walls moved in by r. The plan is, first, a **clearance route** (``clearance``): a
shortest path on a grid of exact obstacle distances (scipy.sparse.csgraph) whose cost per unit
length grows as the clearance falls below the inflation plus ``turn_reach`` (the trailers of a
turning train run up to about that far inside the tractor's path), so it runs down the middle of
gaps and corridors and keeps away from corners where there is room; every passage (a narrow
stretch) gets an approach and an exit point on its axis, so the train enters and leaves it
straight; the path is simplified with every segment checked against the collision polygons
below, and given a point every ``ROUTE_STEP``. Where the grid has no path (a passage narrower
than its spacing resolves) the plan falls back to a shortest path in the reduced visibility
graph of the inflated obstacles (shapely for the geometry, networkx for the search):

* inflated obstacles are convex polygons that **contain** the true inflated sets (an
  ellipse's offset curve enclosed by tangent lines, a segment's stadium by shapely's
  buffer with the chord error added back), so a planned segment that misses the polygons
  keeps at least r from the true obstacle;
* nodes are the polygons' vertices pushed out by a small ``node_gap`` (so edges touching
  them do not touch the collision polygons), kept only where they are free;
* an edge is kept only if it is tangent to the polygon at both ends (the classic reduced
  visibility graph: a shortest path bends only around convex corners) and misses every
  collision polygon (shapely STRtree, one vectorised query) and stays inside the walls.

Infeasibility is decided separately and conservatively (``feasibility``): the tractor's
rectangle contains the disc of radius ``min(A_0, B)`` about its reference point, so if the
free space of the obstacles inflated by that radius (polygons *inscribed* in the true
inflated sets, so the free space is over-estimated) does not connect start and target, no
collision-free motion exists and the scene is reported as ``no-route`` up front.

Modules: ``polygons`` (the inflated map), ``clearance`` (grid routes), ``visibility`` (the
graph fallback), ``planner`` (which route), ``feasibility`` (no-route up front), ``memo``
(recent maps remembered), ``results`` (Route, NoRoute, subdivide).
"""

from .clearance import GRID_CELLS, SIMPLIFY, clearance_grid, grid_steps, wanted_clearance
from .feasibility import feasibility
from .planner import plan
from .polygons import (
    clear_segments,
    ellipse_polygon,
    obstacle_distances,
    obstacle_polygons,
    robot_radius,
    segment_clear,
    turn_reach,
    wall_distance,
)
from .results import NoRoute, Route, subdivide
from .visibility import TIGHT

__all__ = ["GRID_CELLS", "SIMPLIFY", "TIGHT", "NoRoute", "Route", "clear_segments", "clearance_grid",
           "ellipse_polygon", "feasibility", "grid_steps", "obstacle_distances", "obstacle_polygons", "plan",
           "robot_radius", "segment_clear", "subdivide", "turn_reach", "wall_distance", "wanted_clearance"]
