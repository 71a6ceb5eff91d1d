"""The Pareto front of predicted accuracy against density (both maximised), among the feasible settings."""

from __future__ import annotations

import numpy as np


def pareto_front(accuracy, density, feasible=None) -> np.ndarray:
    """Mask (N,) of the points no other feasible point dominates (at least as accurate and as dense, better in one).

    Points equal in both are all on the front. Infeasible points are never on it. O(N log N): groups of equal
    accuracy in decreasing order; a group's densest points are on the front if denser than every more accurate one.
    """
    acc = np.asarray(accuracy, dtype=np.float64)
    dens = np.asarray(density, dtype=np.float64)
    ok = np.ones(acc.shape, dtype=bool) if feasible is None else np.asarray(feasible, dtype=bool)
    front = np.zeros(acc.shape, dtype=bool)
    idx = np.flatnonzero(ok & ~np.isnan(acc) & ~np.isnan(dens))
    if idx.size == 0:
        return front
    idx = idx[np.lexsort((-dens[idx], -acc[idx]))]
    best = -np.inf
    start = 0
    while start < idx.size:
        stop = start
        while stop < idx.size and acc[idx[stop]] == acc[idx[start]]:
            stop += 1
        group = idx[start:stop]
        top = dens[group[0]]  # sorted by density within equal accuracy
        if top > best:
            front[group[dens[group] == top]] = True
            best = top
        start = stop
    return front


def realtime(pred_ms, skip, keyframe_ms: float) -> np.ndarray:
    """The real-time filter of section 5.4: (t_net + t_crf) / s <= the keyframe interval."""
    return np.asarray(pred_ms, dtype=np.float64) / np.asarray(skip, dtype=np.float64) <= float(keyframe_ms)
