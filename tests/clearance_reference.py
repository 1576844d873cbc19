"""Smallest clearance of a recorded run by brute force with shapely: every body polygon against
every obstacle placed from the file's own motion data (numpy.interp of the written waypoints,
c + v t for a velocity), the walls and the other trains' bodies. Independent of geometry.py,
clearance.py and verify.py's distance routines (only the body corners come from verify)."""

from __future__ import annotations

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import LineString, Point, Polygon

from ntrailer_sym import verify


def _offset(item: dict, anchor: list[float], t: float) -> np.ndarray:
    motion = item.get("motion")
    if not motion:
        return np.zeros(2)
    if "velocity" in motion:
        return np.asarray(motion["velocity"], float) * t
    pts = np.array([[0.0, *anchor], *motion["waypoints"]], float)
    return np.array([np.interp(t, pts[:, 0], pts[:, 1]), np.interp(t, pts[:, 0], pts[:, 2])]) - anchor


def obstacles_at(doc: dict, t: float) -> list:
    out = []
    for e in doc.get("ellipses", []):
        (cx, cy), (a, b) = e["centre"], e["semi_axes"]
        dx, dy = _offset(e, [cx, cy], t)
        out.append(affinity.translate(affinity.scale(Point(0, 0).buffer(1.0, quad_segs=512), a, b), cx + dx, cy + dy))
    for s in doc.get("lines", []):
        dx, dy = _offset(s, s["from"], t)
        out.append(LineString([(s["from"][0] + dx, s["from"][1] + dy), (s["to"][0] + dx, s["to"][1] + dy)]))
    return out


def smallest_clearance(sc, traj, every: int = 1) -> float:
    """The brute-force smallest clearance over every ``every``-th record (collision-free runs: shapely's
    distance is 0 for touching or overlapping shapes, never negative)."""
    doc = sc.document
    eta1, eta2 = sc.workspace
    corners = [verify.body_rectangles(sc.train_scenario(a), traj.train_states(a)) for a in range(len(sc.trains))]
    smallest = np.inf
    for r in range(0, len(traj.t), every):
        obstacles = obstacles_at(doc, float(traj.t[r]))
        bodies = [[Polygon(c) for c in train[r]] for train in corners]
        for a, polys in enumerate(bodies):
            walls = np.min(np.minimum(eta1 - np.abs(corners[a][r][..., 0]), eta2 - np.abs(corners[a][r][..., 1])))
            smallest = min(smallest, float(walls))
            for p in polys:
                for o in obstacles:
                    smallest = min(smallest, float(shapely.distance(p, o)))
                for other in bodies[a + 1:]:
                    for q in other:
                        smallest = min(smallest, float(shapely.distance(p, q)))
    return smallest
