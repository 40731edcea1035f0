"""Hashed uniform grid over light vertices for vertex merging (SmallVCM HashGrid).

Build: cell size 2r, hash of integer cell coordinates into a table as large as the
vertex count, counting sort (count per bucket, prefix sum, scatter): linear time,
no Python loops. Query: the 2x2x2 cells nearest to the point (chosen by which half
of its cell it lies in) hold every vertex within r; buckets are visited once even
when two of those cells hash alike, so nothing is counted twice.
"""
from collections import namedtuple

import numba as nb
import numpy as np

Grid = namedtuple("Grid", ["start", "index", "lo", "inv_cell", "radius2"])

_P1, _P2, _P3 = np.uint64(73856093), np.uint64(19349663), np.uint64(83492791)


@nb.njit(cache=True, inline="always")
def _bucket(ix, iy, iz, size):
    h = (np.uint64(np.int64(ix)) * _P1) ^ (np.uint64(np.int64(iy)) * _P2) ^ (np.uint64(np.int64(iz)) * _P3)
    return np.int64(h % np.uint64(size))


@nb.njit(cache=True)
def _build(pos, lo, inv_cell, size):
    n = pos.shape[0]
    bucket = np.empty(n, np.int64)
    count = np.zeros(size + 1, np.int64)
    for i in range(n):
        b = _bucket(int(np.floor((pos[i, 0] - lo[0]) * inv_cell)), int(np.floor((pos[i, 1] - lo[1]) * inv_cell)),
                    int(np.floor((pos[i, 2] - lo[2]) * inv_cell)), size)
        bucket[i] = b
        count[b + 1] += 1
    for b in range(size):
        count[b + 1] += count[b]
    fill = count[:-1].copy()
    index = np.empty(n, np.int64)
    for i in range(n):
        index[fill[bucket[i]]] = i
        fill[bucket[i]] += 1
    return count, index


def build_grid(pos, radius):
    """Grid over points pos (N, 3) for range queries of the given radius."""
    pos = np.ascontiguousarray(pos, np.float64).reshape(-1, 3)
    lo = pos.min(axis=0) if len(pos) else np.zeros(3)
    inv_cell = 1.0 / (2.0 * radius)
    size = max(len(pos), 1)
    start, index = _build(pos, lo, inv_cell, size)
    return Grid(start=start, index=index, lo=lo, inv_cell=inv_cell, radius2=radius * radius)


@nb.njit(cache=True)
def query_buckets(grid, px, py, pz, out):
    """Fill out[0:m] with the distinct buckets holding every point within r of p; returns m."""
    size = grid.start.shape[0] - 1
    fx = (px - grid.lo[0]) * grid.inv_cell
    fy = (py - grid.lo[1]) * grid.inv_cell
    fz = (pz - grid.lo[2]) * grid.inv_cell
    cx, cy, cz = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(fz))
    bx = cx - 1 if fx - cx < 0.5 else cx
    by = cy - 1 if fy - cy < 0.5 else cy
    bz = cz - 1 if fz - cz < 0.5 else cz
    m = 0
    for dx in range(2):
        for dy in range(2):
            for dz in range(2):
                b = _bucket(bx + dx, by + dy, bz + dz, size)
                seen = False
                for j in range(m):
                    if out[j] == b:
                        seen = True
                if not seen:
                    out[m] = b
                    m += 1
    return m


@nb.njit(cache=True)
def _query_all(grid, pos, queries):
    """For tests: (counts, flat indices) of points within r of each query point."""
    out = np.empty(8, np.int64)
    counts = np.zeros(queries.shape[0], np.int64)
    found = []
    for q in range(queries.shape[0]):
        m = query_buckets(grid, queries[q, 0], queries[q, 1], queries[q, 2], out)
        for j in range(m):
            b = out[j]
            for k in range(grid.start[b], grid.start[b + 1]):
                i = grid.index[k]
                d0 = pos[i, 0] - queries[q, 0]
                d1 = pos[i, 1] - queries[q, 1]
                d2 = pos[i, 2] - queries[q, 2]
                if d0 * d0 + d1 * d1 + d2 * d2 <= grid.radius2:
                    counts[q] += 1
                    found.append(i)
    return counts, np.array(found, dtype=np.int64)


def query(grid, pos, queries):
    """Indices of the points within r of each query point, as a list of sorted arrays."""
    queries = np.ascontiguousarray(queries, np.float64).reshape(-1, 3)
    if len(pos) == 0:
        return [np.zeros(0, np.int64) for _ in queries]
    counts, flat = _query_all(grid, np.ascontiguousarray(pos, np.float64), queries)
    return [np.sort(a) for a in np.split(flat, np.cumsum(counts)[:-1])]
