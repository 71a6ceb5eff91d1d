"""OctoMap's computeRayKeys in plain Python: the reference the vectorised ray traversal is tested against."""

from __future__ import annotations

import math

from semmap.geometry.voxel_keys import TREE_MAX_VAL


def ray_keys_reference(origin, end, resolution: float) -> list[tuple[int, int, int]]:
    """OctoMap's computeRayKeys (3D DDA of Amanatides & Woo) in plain Python, for tests: the keys from the
    origin's voxel up to, not including, the end's voxel; [] when both lie in the same voxel."""
    import numpy as np

    o = np.asarray(origin, dtype=np.float32).astype(np.float64)
    e = np.asarray(end, dtype=np.float32).astype(np.float64)
    rf = 1.0 / resolution
    k_o = [int(math.floor(v * rf)) + TREE_MAX_VAL for v in o]
    k_e = [int(math.floor(v * rf)) + TREE_MAX_VAL for v in e]
    if k_o == k_e:
        return []
    ray = [tuple(k_o)]
    direction = (np.asarray(end, np.float32) - np.asarray(origin, np.float32)).astype(np.float32)
    squares = direction * direction  # octomath: the squared norm summed in float, its root in double
    length = np.float32(math.sqrt(float(np.float32(np.float32(squares[0] + squares[1]) + squares[2]))))
    direction = (direction / length).astype(np.float32).astype(np.float64)
    step, t_max, t_delta = [0, 0, 0], [0.0] * 3, [0.0] * 3
    current = list(k_o)
    for i in range(3):
        if direction[i] > 0:
            step[i] = 1
        elif direction[i] < 0:
            step[i] = -1
        if step[i]:
            border = (current[i] - TREE_MAX_VAL + 0.5) * resolution
            border += float(np.float32(step[i] * resolution * 0.5))
            t_max[i] = (border - o[i]) / direction[i]
            t_delta[i] = resolution / abs(direction[i])
        else:
            t_max[i] = t_delta[i] = float("inf")
    while True:
        if t_max[0] < t_max[1]:
            dim = 0 if t_max[0] < t_max[2] else 2
        else:
            dim = 1 if t_max[1] < t_max[2] else 2
        current[dim] += step[dim]
        t_max[dim] += t_delta[dim]
        if current == k_e:
            break
        if min(t_max) > float(length):
            break
        ray.append(tuple(current))
    return ray
