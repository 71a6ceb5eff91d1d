"""Map points to a PLY file (plyfile): position, colour, observation count, segment; written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from semmap.tracking.map import MapPoints
from semmap.utils.io import atomic_path


def write_map_points_ply(path: str | Path, points: MapPoints) -> Path:
    """Binary PLY with one vertex per map point: x y z (double), red green blue, observations, segment."""
    vertex = np.zeros(len(points), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("red", "u1"), ("green", "u1"),
                                          ("blue", "u1"), ("observations", "i4"), ("segment", "i4")])
    xyz = points.positions_w.numpy()
    vertex["x"], vertex["y"], vertex["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    vertex["red"], vertex["green"], vertex["blue"] = points.colors[:, 0], points.colors[:, 1], points.colors[:, 2]
    vertex["observations"] = points.num_observations
    vertex["segment"] = points.segment
    path = Path(path)
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(vertex, "vertex")], text=False).write(str(tmp))
    return path
