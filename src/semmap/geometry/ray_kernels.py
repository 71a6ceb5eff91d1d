"""The slab traversal of ray_traversal._mark_rays_fast as a compiled loop (Numba), one ray after another.

The same float64 arithmetic in the same order, so the same voxels are marked (tests compare both, and both with
OctoMap); the loop visits each ray's voxels once instead of building (rays, length) tensors, and needs no
padding. Compiled on first use and cached on disk (about a second, once per machine).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def mark_rays(mask: np.ndarray, a: np.ndarray, b: np.ndarray, ka: np.ndarray, kb: np.ndarray, lo: np.ndarray,
              strides: np.ndarray, first_slab: np.ndarray) -> int:
    """Mark in the flat box `mask` (bool) every voxel the segments a->b pass through, their end voxels included.

    a (3,) float64 origin and b (N,3) ends in voxel units, ka (3,) / kb (N,3) int64 floor keys, lo (3,) the box's
    first key, strides (3,) its flat strides; first_slab (N,) int64 slabs to skip per ray (zeros: none).
    Returns the number of ray-voxel visits.
    """
    visits = 0
    for r in range(b.shape[0]):
        d0, d1, d2 = b[r, 0] - a[0], b[r, 1] - a[1], b[r, 2] - a[2]
        if abs(d0) >= abs(d1) and abs(d0) >= abs(d2):
            m, u, v = 0, 1, 2
        elif abs(d1) >= abs(d2):
            m, u, v = 1, 0, 2
        else:
            m, u, v = 2, 0, 1
        d = (d0, d1, d2)
        dm = d[m]
        step = 1 if dm >= 0 else -1
        n = abs(kb[r, m] - ka[m])
        ru, rv = d[u] / dm, d[v] / dm
        plane0 = ka[m] + (1 if step > 0 else 0) - step
        cu0 = a[u] + (plane0 - a[m]) * ru
        cv0 = a[v] + (plane0 - a[m]) * rv
        su, sv = step * ru, step * rv
        st_m, st_u, st_v = float(strides[m]), float(strides[u]), float(strides[v])
        offset = float((ka[m] - lo[m]) * strides[m] - lo[u] * strides[u] - lo[v] * strides[v])
        j0 = min(max(first_slab[r], 0), n)
        prev_u = prev_v = 0.0
        prev_pu = prev_pv = 0.0
        prev_base = 0.0
        for J in range(j0, n + 2):
            if J == n + 1:
                pu, pv = b[r, u], b[r, v]
            elif J == 0:
                pu, pv = a[u], a[v]
            else:
                pu, pv = cu0 + J * su, cv0 + J * sv
            U, V = math.floor(pu), math.floor(pv)
            uv = U * st_u + V * st_v
            base = offset + step * st_m * min(J, n)
            mask[int(base + uv)] = True
            visits += 1
            if J > j0:
                mask[int(prev_base + uv)] = True  # the previous slab's exit voxel
                visits += 1
                if U != prev_u and V != prev_v:  # both other keys change inside the slab: one corner voxel
                    lam_u = (max(prev_u, U) - prev_pu) / (pu - prev_pu)
                    lam_v = (max(prev_v, V) - prev_pv) / (pv - prev_pv)
                    if lam_u < lam_v:
                        corner = U * st_u + prev_v * st_v
                    else:
                        corner = prev_u * st_u + V * st_v
                    mask[int(prev_base + corner)] = True
                    visits += 1
            prev_u, prev_v, prev_pu, prev_pv, prev_base = U, V, pu, pv, base
    return visits
