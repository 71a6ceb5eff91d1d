"""The dense CRF's compiled loops (Numba) for the CPU: the permutohedral lattice build of lattice.build_lattice,
and the products and normalisations of the mean-field steps.

Same lattice: the same enclosing simplices, barycentric weights and blur neighbours, found with one hash table
of the int64 vertex codes instead of sorts over all N * (d+1) vertices. Lattice points are numbered in order of
first appearance (the tensor build numbers them by code); filters do not depend on the numbering. Neighbouring
pixels mostly share a simplex, so a point whose simplex equals the previous point's reuses its vertices.
Compiled on first use and cached on disk (a few seconds, once per machine).
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numba
import numpy as np
from numba import njit, prange

_EMPTY = np.int64(-1)


_CHUNK = 4096  # points per parallel task


def elevation_scale(d: int) -> tuple:
    """The d float32 factors c_m / f_m of the elevation, as a tuple: its length makes d a compile-time constant
    of the loops below (numba compiles one version per d, with its small loops unrolled)."""
    return tuple(np.float32(math.sqrt(2.0 / 3.0) * (d + 1) / math.sqrt((m + 1) * (m + 2))) for m in range(d))


@njit(cache=True, nogil=True, parallel=True)
def simplices(features: np.ndarray, scale: tuple):
    """features (N,d) float32 and elevation_scale(d) -> rem0 (N,d+1) int64 (the 0-coloured vertex), rank (N,d+1)
    int64, bary (N,d+1) float32: lattice.simplices' arithmetic, one point at a time (chunks of points in
    parallel); and the smallest and largest of rem0's first d coordinates, lo (d,) and hi (d,) int64."""
    N = features.shape[0]
    d = len(scale)
    d1 = d + 1
    rem0 = np.empty((N, d1), np.int64)
    rank = np.empty((N, d1), np.int64)
    bary = np.empty((N, d1), np.float32)
    chunks = (N + _CHUNK - 1) // _CHUNK
    chunk_lo = np.empty((chunks, d), np.int64)
    chunk_hi = np.empty((chunks, d), np.int64)
    for chunk in prange(chunks):
        start, stop = chunk * _CHUNK, min(N, (chunk + 1) * _CHUNK)
        _simplices_of(features, scale, rem0, rank, bary, start, stop)
        for i in range(d):
            lo = hi = rem0[start, i]
            for n in range(start + 1, stop):
                v = rem0[n, i]
                lo = min(lo, v)
                hi = max(hi, v)
            chunk_lo[chunk, i] = lo
            chunk_hi[chunk, i] = hi
    lo = np.empty(d, np.int64)
    hi = np.empty(d, np.int64)
    for i in range(d):
        lo[i] = chunk_lo[:, i].min()
        hi[i] = chunk_hi[:, i].max()
    return rem0, rank, bary, lo, hi


@njit(cache=True, nogil=True)
def _simplices_of(features, scale, rem0, rank, bary, start, stop):
    """simplices of points start..stop-1, written into rem0, rank and bary."""
    d = len(scale)
    d1 = d + 1
    down = np.float32(1.0 / d1)
    elevated = np.empty(d1, np.float32)
    diff = np.empty(d1, np.float32)
    placed = np.empty(d1, np.float32)
    for n in range(start, stop):
        # row j of the elevation: sum_{m>=j} c_m - j c_{j-1}, c_m = f_m scale_m
        tail = np.float32(0.0)
        for j in range(d, -1, -1):
            if j < d:
                tail += features[n, j] * scale[j]
            elevated[j] = tail - (j * features[n, j - 1] * scale[j - 1] if j > 0 else np.float32(0.0))
        vsum = 0
        for j in range(d1):
            v = np.rint(elevated[j] * down)
            rem0[n, j] = np.int64(v) * d1
            diff[j] = elevated[j] - np.float32(v * d1)
            vsum += np.int64(v)
        for j in range(d1):
            # rank_j = #{k > j: diff_k > diff_j} + #{k < j: diff_k >= diff_j}, counted in a register
            dj = diff[j]
            r = vsum
            for k in range(d1):
                if k < j:
                    r += np.int64(diff[k] >= dj)
                elif k > j:
                    r += np.int64(diff[k] > dj)
            rank[n, j] = r
        for j in range(d1):
            r = rank[n, j]
            wrap = 0  # floor(r / (d+1)) * (d+1), without a division in the common case 0 <= r <= d
            if r < 0 or r > d:
                wrap = (r // d1) * d1
            rank[n, j] = r - wrap
            rem0[n, j] -= wrap
            diff[j] += np.float32(wrap)
        for j in range(d1):
            placed[d - rank[n, j]] = diff[j] * down
        for j in range(1, d1):
            bary[n, j] = placed[j] - placed[j - 1]
        bary[n, 0] = np.float32(1.0) + placed[0] - placed[d]
    return rem0, rank, bary


@njit(cache=True, nogil=True)
def _slot(table_keys, key) -> int:
    """The slot of key in the hash table, or the empty slot where it would go. Linear probing, power-of-two size."""
    mask = table_keys.shape[0] - 1
    slot = (key * np.int64(0x9E3779B97F4A7C15)) >> np.int64(20) & mask
    while table_keys[slot] != key and table_keys[slot] != _EMPTY:
        slot = (slot + 1) & mask
    return slot


@njit(cache=True, nogil=True)
def _insert(table_keys, table_values, key, value) -> int:
    """Insert key -> value unless present; returns the stored value."""
    slot = _slot(table_keys, key)
    if table_keys[slot] == _EMPTY:
        table_keys[slot] = key
        table_values[slot] = value
    return table_values[slot]


@njit(cache=True, nogil=True)
def _find(table_keys, table_values, key) -> int:
    """The value of key, -1 when absent."""
    slot = _slot(table_keys, key)
    return table_values[slot] if table_keys[slot] == key else -1


@njit(cache=True, nogil=True)
def _same_simplex(rem0, rank, a, b, d1) -> bool:
    for j in range(d1):
        if rem0[a, j] != rem0[b, j] or rank[a, j] != rank[b, j]:
            return False
    return True


@njit(cache=True, nogil=True)
def _vertices_of(rem0, rank, lo, strides, row, start, stop, offsets, table_keys, table_values, codes) -> int:
    """The vertices of points start..stop-1 into offsets (1-based, numbered in this part's own table, in order of
    first appearance); returns the number of lattice points found, or -1 when codes (capacity/2) is full."""
    d = len(strides)
    d1 = d + 1
    by_rank = np.empty(d1, np.int64)
    total = np.int64(0)
    for i in range(d):
        total += strides[i]
    M = 0
    for n in range(start, stop):
        source = -1
        if n > start and _same_simplex(rem0, rank, n, n - 1, d1):
            source = n - 1
        elif row > 0 and n - row >= start and _same_simplex(rem0, rank, n, n - row, d1):
            source = n - row
        if source >= 0:
            for r in range(d1):
                offsets[n, r] = offsets[source, r]
            continue
        code = np.int64(0)
        for i in range(d1):  # by_rank[k]: the coded stride of the coordinate of rank k (0 for the last)
            by_rank[rank[n, i]] = strides[i] if i < d else 0
            if i < d:
                code += (rem0[n, i] - lo[i]) * strides[i]
        for r in range(d1):
            if r > 0:  # vertex r moves by (r, ..., r) - (d+1) e_i for the coordinates of rank > d - r
                code += total - d1 * by_rank[d - r + 1]
            index = _insert(table_keys, table_values, code, M)
            if index == M:
                if M == codes.shape[0]:
                    return -1
                codes[M] = code
                M += 1
            offsets[n, r] = index + 1
    return M


_PARTS = 2  # vertices: parts of the points hashed in parallel, then merged


@njit(cache=True, nogil=True, parallel=True)
def vertices(rem0, rank, lo, strides, capacity, row):
    """The lattice points of the simplices: offsets (N,d+1) int32 (1-based point of each vertex), codes (M,) int64
    of the points, and the hash table (keys, values) of the codes; an empty offsets array when more than
    capacity/2 points appear (the caller retries with a larger table). lo (d,) int64 and strides (a tuple of d
    ints, so that d is a compile-time constant): the code's mixed radix. row: the points' image width when they are pixels in row-major order (0 if not): a point whose
    simplex is its left or upper neighbour's takes its vertices from there.

    The points are hashed in _PARTS parts in parallel (whole rows each), each into its own table; the later
    parts' points are then added to the first part's table and their offsets renumbered.
    """
    N, d1 = rem0.shape
    parts = _PARTS if N >= 4 * _CHUNK else 1
    unit = row if row > 0 else 1
    bounds = np.empty(parts + 1, np.int64)
    for p in range(parts + 1):
        bounds[p] = min(N, ((N * p // parts) // unit) * unit) if p < parts else N
    offsets = np.empty((N, d1), np.int32)
    keys = np.full((parts, capacity), _EMPTY, np.int64)
    values = np.empty((parts, capacity), np.int64)
    codes = np.empty((parts, capacity // 2), np.int64)
    found = np.empty(parts, np.int64)
    for p in prange(parts):
        found[p] = _vertices_of(rem0, rank, lo, strides, row, bounds[p], bounds[p + 1], offsets, keys[p], values[p],
                                codes[p])
    if found.min() < 0:
        return np.empty((0, d1), np.int32), codes[0, :0], keys[0], values[0]
    M = found[0]
    for p in range(1, parts):
        renumber = np.empty(found[p] + 1, np.int32)
        renumber[0] = 0
        for m in range(found[p]):
            index = _insert(keys[0], values[0], codes[p, m], M)
            if index == M:
                if M == codes.shape[1]:
                    return np.empty((0, d1), np.int32), codes[0, :0], keys[0], values[0]
                codes[0, M] = codes[p, m]
                M += 1
            renumber[m + 1] = index + 1
        for n in prange(bounds[p], bounds[p + 1]):
            for r in range(d1):
                offsets[n, r] = renumber[offsets[n, r]]
    return offsets, codes[0, :M], keys[0], values[0]


@njit(cache=True, nogil=True, parallel=True)
def blur_neighbours(codes, table_keys, table_values, steps):
    """(d+1, M+1, 3) int32: per axis, each point (1-based; row 0 the empty point) then its neighbours at code -
    step and code + step (0 = none)."""
    M = codes.shape[0]
    axes = steps.shape[0]
    out = np.zeros((axes, M + 1, 3), np.int32)
    for axis in prange(axes):
        for m in range(M):
            out[axis, m + 1, 0] = m + 1
            out[axis, m + 1, 1] = _find(table_keys, table_values, codes[m] - steps[axis]) + 1
            out[axis, m + 1, 2] = _find(table_keys, table_values, codes[m] + steps[axis]) + 1
    return out


@njit(cache=True, nogil=True)
def group_by_point(flat, num_points):
    """A stable counting sort of flat (K,) int32 lattice points in 1..num_points: order (K,) int32 and bags
    (num_points+1,) int32, where point p's entries start (bags[0] = 0 for the empty point)."""
    counts = np.zeros(num_points + 2, np.int64)
    for k in range(flat.shape[0]):
        counts[flat[k] + 1] += 1
    for p in range(1, num_points + 2):
        counts[p] += counts[p - 1]
    bags = counts[:num_points + 1].astype(np.int32)
    order = np.empty(flat.shape[0], np.int32)
    for k in range(flat.shape[0]):
        p = flat[k]
        order[counts[p]] = k
        counts[p] += 1
    return order, bags


_TILE = 256  # pixels per tile of weighted_normalise: their rows of factors stay in the L1 cache


@njit(cache=True, nogil=True, parallel=True)
def weighted_normalise(probs, factors, clip):
    """out (C,N) = clip(probs) (C,N) * factors (N,C) transposed, each column divided by its sum: a pixel's
    normalised product of its clipped probabilities and exp(messages). Tiles of pixels in parallel, each class
    row of a tile in turn (contiguous in probs and out)."""
    C, N = probs.shape
    low = np.float32(clip)
    out = np.empty((C, N), np.float32)
    for tile in prange((N + _TILE - 1) // _TILE):
        start = tile * _TILE
        stop = min(N, start + _TILE)
        total = np.zeros(stop - start, np.float32)
        for c in range(C):
            for i in range(start, stop):
                v = max(probs[c, i], low) * factors[i, c]
                out[c, i] = v
                total[i - start] += v
        for i in range(stop - start):
            total[i] = np.float32(1.0) / total[i]
        for c in range(C):
            for i in range(start, stop):
                out[c, i] *= total[i - start]
    return out


@njit(cache=True, nogil=True, parallel=True)
def weighted_normalise_rows(probs, factors):
    """factors (N,C) <- probs (N,C) * factors, each row divided by its sum, in place (rows in parallel)."""
    N, C = probs.shape
    for tile in prange((N + _TILE - 1) // _TILE):
        for i in range(tile * _TILE, min(N, (tile + 1) * _TILE)):
            total = np.float32(0.0)
            for c in range(C):
                v = probs[i, c] * factors[i, c]
                factors[i, c] = v
                total += v
            inverse = np.float32(1.0) / total
            for c in range(C):
                factors[i, c] *= inverse
    return factors


@njit(cache=True, nogil=True, parallel=True)
def final_plan(height, width, step, b_off, b_w, b_ones, b_alpha, b_weight, b_row, s_off, s_w, s_row):
    """kernels.plan_tensors' gather plan: index (N, kb+ks) int32, weights (N, kb+ks) float32 for N = height *
    width pixels. Bilateral: b_off, b_w (N,kb) each pixel's vertices and barycentric weights, b_ones (M+1,) the
    blurred splat of ones, so that 1 / sqrt(b_alpha * slice(b_ones) + 1e-20) is the pixel's norm; its entries
    weigh b_w * norm * b_alpha * b_weight. Spatial: s_off, s_w (n,ks) the coarse pixels' vertices and slice
    weights, taken for the coarse pixel of each pixel's block. Rows are offset by b_row and s_row."""
    N = height * width
    kb, ks = b_off.shape[1], s_off.shape[1]
    coarse_width = (width + step - 1) // step
    index = np.empty((N, kb + ks), np.int32)
    weights = np.empty((N, kb + ks), np.float32)
    for y in prange(height):
        block_row = (y // step) * coarse_width
        for x in range(width):
            i = y * width + x
            if kb:
                total = np.float32(0.0)
                for r in range(kb):
                    total += b_w[i, r] * b_ones[b_off[i, r]]
                scale = b_alpha * b_weight / np.sqrt(b_alpha * total + np.float32(1e-20))
                for r in range(kb):
                    index[i, r] = b_off[i, r] + b_row
                    weights[i, r] = b_w[i, r] * scale
            block = block_row + x // step
            for r in range(ks):
                index[i, kb + r] = s_off[block, r] + s_row
                weights[i, kb + r] = s_w[block, r]
    return index, weights


@contextmanager
def compiled_threads(count: int):
    """Run the parallel loops above on `count` threads (at most the machine's) inside the block."""
    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(count), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(before)
