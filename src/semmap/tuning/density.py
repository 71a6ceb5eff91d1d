"""The density model of section 5.2: the number of points the single-view map holds is proportional to r^2 c^2 / s."""

from __future__ import annotations

import numpy as np


def density(r, c, s) -> np.ndarray:
    """f_density(r, c, s) = r^2 c^2 / s (1 = every pixel of every keyframe)."""
    r, c, s = (np.asarray(v, dtype=np.float64) for v in (r, c, s))
    return r ** 2 * c ** 2 / s


def fit_density(densities, points) -> dict:
    """points ~ k * density through the origin (least squares); the fit's relative errors per run.

    Returns points_per_unit (k: the points of the full-density map), max_rel_error, mean_rel_error, relative
    errors per run (predicted / measured - 1)."""
    d = np.asarray(densities, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    if d.size == 0 or not np.any(d > 0) or not np.all(p > 0):
        return {"points_per_unit": float("nan"), "max_rel_error": float("nan"), "mean_rel_error": float("nan"),
                "rel_errors": []}
    k = float((d * p).sum() / (d * d).sum())
    rel = k * d / p - 1.0
    return {"points_per_unit": k, "max_rel_error": float(np.abs(rel).max()),
            "mean_rel_error": float(np.abs(rel).mean()), "rel_errors": [float(v) for v in rel]}
