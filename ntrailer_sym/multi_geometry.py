"""Rectangle-to-rectangle clearance for several trains, independent of the barrier kernels.

Disjointness is decided by the separating-axis theorem over the four edge normals of the two
rectangles; disjoint rectangles are as far apart as their closest pair of sides, so the
distance is the least of the 16 exact segment-segment distances (``geometry``). Overlapping
rectangles get minus the smallest overlap of their projections (a penetration measure).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import geometry


def _axes(corners: np.ndarray) -> np.ndarray:
    """Unit normals (..., 2, 2) of two adjacent sides of each rectangle (..., 4, 2)."""
    d = corners[..., 1:3, :] - corners[..., 0:2, :]
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def rectangle_rectangle_clearance_many(c1: ArrayLike, c2: ArrayLike) -> np.ndarray:
    """Clearance between filled rectangles c1 and c2, corners (..., 4, 2), broadcast."""
    c1, c2 = np.broadcast_arrays(np.asarray(c1, dtype=float), np.asarray(c2, dtype=float))
    axes = np.concatenate([_axes(c1), _axes(c2)], axis=-2)                       # (..., 4, 2)
    p1 = np.einsum("...kd,...jd->...kj", axes, c1)                                # (..., 4 axes, 4 corners)
    p2 = np.einsum("...kd,...jd->...kj", axes, c2)
    gap = np.maximum(p2.min(-1) - p1.max(-1), p1.min(-1) - p2.max(-1))           # (..., 4)
    separation = gap.max(-1)
    s1a, s1b = c1, np.roll(c1, -1, axis=-2)
    s2a, s2b = c2, np.roll(c2, -1, axis=-2)
    dist = geometry.segment_distance_many(s1a[..., :, None, :], s1b[..., :, None, :],
                                          s2a[..., None, :, :], s2b[..., None, :, :])
    dist = dist.reshape(dist.shape[:-2] + (16,)).min(-1)
    return np.where(separation > 0.0, dist, np.minimum(separation, 0.0))
