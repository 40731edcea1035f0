"""Hashed uniform grid over light vertices for vertex merging (SmallVCM HashGrid).

Build: cell size 2r, hash of integer cell coordinates into a table as large as the
vertex count, counting sort (count per bucket, prefix sum, scatter): linear time,
no Python loops. The points' positions, and apart from them their rows (whatever the
caller needs at a merge), are stored in bucket order, so a query reads contiguous
memory: one cache miss per bucket instead of one per vertex and attribute. Most
points a query scans are farther than r (the 2x2x2 cells are 16 r^2 of surface
around a disk of pi r^2), so the scan reads positions alone, 24 bytes a point, and
only the points within r have their row read. Query: the 2x2x2 cells nearest to the point
(chosen by which half of its cell it lies in) hold every vertex within r; buckets
are visited once even when two of those cells hash alike, so nothing is counted twice.
A query has two phases, the table look-up (lookup) and the scan (gather_within), and a
stage makes a block of queries at once (gather_block), so that their cache misses overlap.
"""

from collections import namedtuple

import numba as nb
import numpy as np

from .parallel import parallel_for, stage, threads

Grid = namedtuple(
    "Grid",
    [
        "start",  # (size + 1,) rows of bucket b: start[b] .. start[b + 1] - 1
        "index",  # (N,) the point in row q
        "pos",  # (N, 3) pos[q] = the position of point index[q]
        "data",  # (N, k) the row of point index[q]
        "lo",  # (3,) the cells' origin
        "inv_cell",  # 1 / cell size; cells are 2r wide
        "radius2",  # r^2 of the range query
    ],
)

_P1, _P2, _P3 = np.uint64(73856093), np.uint64(19349663), np.uint64(83492791)


@nb.njit(cache=True, inline="always")
def _bucket(ix, iy, iz, size):
    h = (
        (np.uint64(np.int64(ix)) * _P1)
        ^ (np.uint64(np.int64(iy)) * _P2)
        ^ (np.uint64(np.int64(iz)) * _P3)
    )
    return np.int64(h % np.uint64(size))


@stage
def _lower_corner(lo, hi, pos):
    """The componentwise minimum of points lo .. hi - 1 (numpy's min over axis 0 of an (N, 3) array
    is ten times slower)."""
    x, y, z = np.inf, np.inf, np.inf
    for i in range(lo, hi):
        x, y, z = min(x, pos[i, 0]), min(y, pos[i, 1]), min(z, pos[i, 2])
    return x, y, z


@stage
def _count_parts(lo, hi, bounds, pos, corner, inv_cell, bucket, counts):
    """Parts lo .. hi - 1 of the points (part c: points bounds[c] .. bounds[c + 1] - 1): each
    point's bucket, and counts[c, b] the points of part c in bucket b."""
    size = counts.shape[1]
    for c in range(lo, hi):
        for i in range(bounds[c], bounds[c + 1]):
            b = _bucket(
                int(np.floor((pos[i, 0] - corner[0]) * inv_cell)),
                int(np.floor((pos[i, 1] - corner[1]) * inv_cell)),
                int(np.floor((pos[i, 2] - corner[2]) * inv_cell)),
                size,
            )
            bucket[i] = b
            counts[c, b] += 1


@nb.njit(cache=True)
def _part_offsets(counts, start):
    """The prefix sum of the counting sort: start[b] the first slot of bucket b, and counts[c, b]
    turned into the first slot of part c's points in bucket b (after those of parts 0 .. c - 1)."""
    total = 0
    for b in range(counts.shape[1]):
        start[b] = total
        for c in range(counts.shape[0]):
            k = counts[c, b]
            counts[c, b] = total
            total += k
    start[counts.shape[1]] = total


@stage
def _fill_parts(lo, hi, bounds, bucket, offsets, index, slot):
    """Parts lo .. hi - 1: each point's slot, from its part's next one in its bucket (offsets)."""
    for c in range(lo, hi):
        for i in range(bounds[c], bounds[c + 1]):
            q = offsets[c, bucket[i]]
            offsets[c, bucket[i]] = q + 1
            index[q], slot[i] = i, q


def _counting_sort(pos, corner, inv_cell, size):
    """Counting sort of the points by the bucket of their cell: (start, index, slot), index[q] the
    point in slot q and slot[i] the slot of point i. Stable, and so the same whatever the threads:
    the points are cut into a part per thread (at most 4: each has a count per bucket), each part
    counts its points per bucket, a prefix sum over (bucket, part) places part c's points of
    bucket b after those of parts before it, and each part fills its own slots."""
    n = len(pos)
    parts = max(
        1, min(threads(), 4, n // 65536)
    )  # below 64k points the counts' zeroing outweighs a thread
    bounds = np.array([n * c // parts for c in range(parts + 1)], np.int64)
    bucket, counts = np.empty(n, np.int64), np.zeros((parts, size), np.int64)
    parallel_for(_count_parts, parts, bounds, pos, corner, inv_cell, bucket, counts, chunks=parts)
    start = np.empty(size + 1, np.int64)
    _part_offsets(counts, start)
    index, slot = np.empty(n, np.int64), np.empty(n, np.int64)
    parallel_for(_fill_parts, parts, bounds, bucket, counts, index, slot, chunks=parts)
    return start, index, slot


@stage
def _scatter_rows(lo, hi, src, slot, dst):
    """Row i of src into row slot[i] of dst."""
    for i in range(lo, hi):
        for c in range(src.shape[1]):
            dst[slot[i], c] = src[i, c]


def build_grid(points, radius):
    """Grid over points (N, k >= 3; columns 0-2 the position, and the rows as grid.data) for range
    queries of radius r."""
    points = np.asarray(points, np.float64)
    points = np.ascontiguousarray(
        points.reshape(len(points), -1) if points.size else np.zeros((0, 3))
    )
    return build_grid_with(points[:, :3], radius, points.shape[1], _scatter_rows, points)


def empty_grid(radius, columns):
    """A grid of no points (for algorithms that never merge: nothing to sort, nothing compiled)."""
    return Grid(
        start=np.zeros(2, np.int64),
        index=np.zeros(0, np.int64),
        pos=np.zeros((0, 3)),
        data=np.zeros((0, columns)),
        lo=np.zeros(3),
        inv_cell=1.0 / (2.0 * radius),
        radius2=radius * radius,
    )


def build_grid_with(pos, radius, columns, fill, *args):
    """Grid over the points at pos (N, 3) whose rows (`columns` wide) the stage kernel
    fill(lo, hi, *args, slot, data) writes: point i to data[slot[i]]. The caller writes
    the rows straight into bucket order, in one pass and without a copy in point order."""
    n = len(pos)
    lo = np.min(np.array(parallel_for(_lower_corner, n, pos)), axis=0) if n else np.zeros(3)
    inv_cell = 1.0 / (2.0 * radius)
    start, index, slot = _counting_sort(pos, lo, inv_cell, max(n, 1))
    data, sorted_pos = np.empty((n, columns)), np.empty((n, 3))
    parallel_for(_scatter_rows, n, pos, slot, sorted_pos)
    parallel_for(fill, n, *args, slot, data)
    return Grid(
        start=start,
        index=index,
        pos=sorted_pos,
        data=data,
        lo=lo,
        inv_cell=inv_cell,
        radius2=radius * radius,
    )


@nb.njit(cache=True, inline="always")
def query_buckets(grid, px, py, pz):
    """The buckets of the 2x2x2 cells nearest p, which hold every point within r of p, as a
    tuple of 8 (on the stack); a bucket that an earlier
    cell also hashed to is -1, so no bucket is visited twice."""
    size = grid.start.shape[0] - 1
    fx = (px - grid.lo[0]) * grid.inv_cell
    fy = (py - grid.lo[1]) * grid.inv_cell
    fz = (pz - grid.lo[2]) * grid.inv_cell
    cx, cy, cz = int(np.floor(fx)), int(np.floor(fy)), int(np.floor(fz))
    bx = cx - 1 if fx - cx < 0.5 else cx
    by = cy - 1 if fy - cy < 0.5 else cy
    bz = cz - 1 if fz - cz < 0.5 else cz
    b0 = _bucket(bx, by, bz, size)
    b1 = _bucket(bx, by, bz + 1, size)
    b2 = _bucket(bx, by + 1, bz, size)
    b3 = _bucket(bx, by + 1, bz + 1, size)
    b4 = _bucket(bx + 1, by, bz, size)
    b5 = _bucket(bx + 1, by, bz + 1, size)
    b6 = _bucket(bx + 1, by + 1, bz, size)
    b7 = _bucket(bx + 1, by + 1, bz + 1, size)
    b1 = -1 if b1 == b0 else b1
    b2 = -1 if b2 == b0 or b2 == b1 else b2
    b3 = -1 if b3 == b0 or b3 == b1 or b3 == b2 else b3
    b4 = -1 if b4 == b0 or b4 == b1 or b4 == b2 or b4 == b3 else b4
    b5 = -1 if b5 == b0 or b5 == b1 or b5 == b2 or b5 == b3 or b5 == b4 else b5
    b6 = -1 if b6 == b0 or b6 == b1 or b6 == b2 or b6 == b3 or b6 == b4 or b6 == b5 else b6
    b7 = (
        -1
        if b7 == b0 or b7 == b1 or b7 == b2 or b7 == b3 or b7 == b4 or b7 == b5 or b7 == b6
        else b7
    )
    return (b0, b1, b2, b3, b4, b5, b6, b7)


QUERY_BLOCK = 8  # queries a stage makes together (gather_block)


@nb.njit(cache=True, inline="always")
def lookup(grid, px, py, pz, ranges, a):
    """Phase one of the range query at p: the rows of the 2x2x2 cells nearest p (query_buckets),
    as 8 (first, end) pairs in ranges[a] (16 wide; an empty pair for a repeated bucket)."""
    buckets = query_buckets(grid, px, py, pz)
    for c in range(8):
        b = buckets[c]
        first = grid.start[b] if b >= 0 else 0
        ranges[a, 2 * c], ranges[a, 2 * c + 1] = first, (grid.start[b + 1] if b >= 0 else first)


@nb.njit(cache=True, inline="always")
def gather_within(grid, ranges, a, px, py, pz, found, first):
    """Phase two of the range query at p, after lookup(grid, px, py, pz, ranges, a): the rows q of
    grid.data within r of p (|pos[q] - p|^2 <= r^2), in bucket order, written to found[first],
    found[first + 1], ... while it has room; returns how many there are."""
    n = 0
    pos, r2, room = grid.pos, grid.radius2, found.shape[0] - first
    for c in range(8):
        for q in range(ranges[a, 2 * c], ranges[a, 2 * c + 1]):
            dx, dy, dz = pos[q, 0] - px, pos[q, 1] - py, pos[q, 2] - pz
            if dx * dx + dy * dy + dz * dz <= r2:
                if n < room:
                    found[first + n] = q
                n += 1
    return n


@nb.njit(cache=True, inline="always")
def gather_block(grid, pos, queue, k0, k1, wanted, ranges, found, offsets):
    """The range queries of the queue rows k0 <= k < k1 whose point p = queue[k] queries
    (wanted[p]), at pos[p]: row k's rows within r are
    found[offsets[k - k0] .. offsets[k - k0 + 1] - 1]. Returns found, or a larger array if found had
    too little room (callers allocate: numba's reference counting). All lookups come first, then all
    scans, then the caller's work on the rows: the table reads and row reads of different queries do
    not depend on each other, so their cache misses overlap, where one query after another waits for
    its table read, then for its rows, then for the caller's work (docs/performance.md,
    "Fifth round")."""
    for k in range(k0, k1):
        p = queue[k]
        if wanted[p]:
            lookup(grid, pos[p, 0], pos[p, 1], pos[p, 2], ranges, k - k0)
    while True:
        n = 0
        for k in range(k0, k1):
            offsets[k - k0] = n
            p = queue[k]
            if wanted[p]:
                n += gather_within(grid, ranges, k - k0, pos[p, 0], pos[p, 1], pos[p, 2], found, n)
        offsets[k1 - k0] = n
        if n <= found.shape[0]:
            return found
        found = np.empty(2 * n, np.int64)


@nb.njit(cache=True, inline="always")
def within(grid, q, px, py, pz, radius2):
    """Whether row q of the grid lies within sqrt(radius2) of p (a query radius of its own,
    at most the grid's r: stochastic progressive photon mapping's per-pixel radii)."""
    dx, dy, dz = grid.pos[q, 0] - px, grid.pos[q, 1] - py, grid.pos[q, 2] - pz
    return dx * dx + dy * dy + dz * dz <= radius2


@nb.njit(cache=True)
def _query_all(grid, queries):
    """For tests: (counts, flat indices) of points within r of each query point, found as the engine
    does."""
    counts = np.zeros(queries.shape[0], np.int64)
    found = []
    rows, ranges, offsets = (
        np.empty(8, np.int64),
        np.empty((QUERY_BLOCK, 16), np.int64),
        np.empty(QUERY_BLOCK + 1, np.int64),
    )
    order, wanted = np.arange(queries.shape[0]), np.ones(queries.shape[0], np.bool_)
    for k0 in range(0, queries.shape[0], QUERY_BLOCK):
        k1 = min(k0 + QUERY_BLOCK, queries.shape[0])
        rows = gather_block(grid, queries, order, k0, k1, wanted, ranges, rows, offsets)
        for k in range(k0, k1):
            counts[k] = offsets[k - k0 + 1] - offsets[k - k0]
            for j in range(offsets[k - k0], offsets[k - k0 + 1]):
                found.append(grid.index[rows[j]])
    return counts, np.array(found, dtype=np.int64)


def query(grid, queries):
    """Indices of the points within r of each query point, as a list of sorted arrays."""
    queries = np.ascontiguousarray(queries, np.float64).reshape(-1, 3)
    if len(grid.index) == 0:
        return [np.zeros(0, np.int64) for _ in queries]
    counts, flat = _query_all(grid, queries)
    return [np.sort(a) for a in np.split(flat, np.cumsum(counts)[:-1])]
