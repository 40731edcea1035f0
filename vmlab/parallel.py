"""Parallel for over a queue: serial `nogil` kernels run on chunks by a pool of threads.

Every stage kernel is `kernel(lo, hi, *arrays)`, a plain `@njit(nogil=True)` loop over
queue rows lo .. hi - 1 (pbrt-v4's ParallelFor over a work queue). Compared with numba's
`prange` this compiles in about half the time (no parfor passes), balances load
dynamically (rows cost very different amounts: a vertex in a dense photon region merges
with many), and degrades gracefully when other processes share the cores (a busy thread
takes fewer chunks instead of stalling an OpenMP barrier).

The thread count is numba's (`NUMBA_NUM_THREADS`, `numba.set_num_threads`), so one
setting governs all parallelism. Rows are independent and each is written by exactly one
chunk, so results never depend on the thread count or on the chunking.
"""

import itertools
import threading
import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from ._numba_internals import jit_without_refcounts

GRAIN = 2048  # rows per chunk at least: a chunk's launch (~10 us) stays small beside its work
CHUNKS_PER_THREAD = 4  # chunks are taken dynamically: a thread that finishes early takes the next
STAGES_ROWS = 8192  # rows per chunk at most in parallel_stages: a chunk's path state stays in
# one core's cache
TAIL_ROWS = 1024  # rows per chunk at least in parallel_stages' last, smaller chunks (stage_bounds)


def stage(kernel):
    """Compile a stage kernel: a serial `nogil` loop over rows [lo, hi) that allocates nothing.

    It is compiled without numba's reference counting (`_nrt=False`): kernels read their
    state's arrays through named tuples (`ps.vcm[i]`), and with reference counting every such
    read inside the row loop is an atomic incref/decref pair that LLVM cannot remove (camera_hit
    ran 4x slower). A stage kernel that allocates fails to compile, so the flag cannot hide a
    leak."""
    return jit_without_refcounts(kernel, cache=True, nogil=True)


_pool = None
_pool_size = 0
_lock = threading.Lock()
kernel_seconds = defaultdict(
    float
)  # wall time per kernel name, for `vmlab bench` (always on: ~1 us a call)
count_rays = False  # `vmlab bench` sets it: kernel_rays then counts each kernel's rays
kernel_rays = defaultdict(
    lambda: np.zeros(2, np.int64)
)  # (closest-hit, occlusion) rays per kernel name, while count_rays


def _ray_counters(args):
    """The distinct `traced` arrays (accel.RayQuery: rays per row, closest-hit and occlusion
    apart) among a kernel's arguments."""
    found = {}
    for a in args:
        traced = getattr(a, "traced", None) if isinstance(a, tuple) else None
        if traced is not None:
            found[id(traced)] = traced
    return list(found.values())


def _rays(counters, lo=0, hi=None):
    """Rays counted in rows lo .. hi - 1 of every counter, (closest-hit, occlusion)."""
    return sum((c[lo:hi].sum(axis=0) for c in counters), np.zeros(2, np.int64))


def threads():
    return numba.get_num_threads()


def _executor(n):
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size < n:
            _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="vmlab")
            _pool_size = n
        return _pool


def parallel_for(kernel, n, *args, chunks=None):
    """Run kernel(lo, hi, *args) over rows [0, n) in chunks on threads() threads (the caller's
    among them); return the chunks' results in row order. chunks: exactly that many equal chunks
    (for kernels whose every call has a cost of its own), else as many as GRAIN and the threads
    make. With count_rays, kernel_rays gets the rays the kernel traced (its RayQuery arguments'
    counters before and after the call)."""
    counters = _ray_counters(args) if count_rays else ()
    before = _rays(counters) if counters else None
    t0 = time.perf_counter()
    try:
        return _run(kernel, n, args, chunks)
    finally:
        kernel_seconds[kernel.__name__] += time.perf_counter() - t0
        if counters:
            kernel_rays[kernel.__name__] += _rays(counters) - before


def stage_bounds(n, nt):
    """The chunks of parallel_stages over rows [0, n) on nt threads, as their bounds: chunks of at
    most STAGES_ROWS (at least CHUNKS_PER_THREAD a thread), and towards the end ever smaller ones (a
    share of what is left, down to TAIL_ROWS: guided scheduling), so that the threads reach the
    barrier together instead of one waiting out the other's last large chunk."""
    if nt <= 1 or n < 2 * GRAIN:
        return [0, n]
    size = min(STAGES_ROWS, -(-n // (nt * CHUNKS_PER_THREAD)))
    bounds = [0]
    while bounds[-1] < n:
        left = n - bounds[-1]
        bounds.append(bounds[-1] + min(left, size, max(TAIL_ROWS, left // (2 * nt))))
    return bounds


def parallel_stages(n, *stages):
    """Run stages, each a tuple (kernel, *args), over rows [0, n): each chunk of rows runs stage 1,
    then stage 2, ... on its own rows, and a thread goes on to the next chunk without waiting for
    the other chunks (one barrier at the end, not one per stage). For stages whose row k reads only
    what earlier stages wrote for row k (a bounce of the camera pass: closest hit, hit, merge,
    connect, scatter): the same rows in the same order as stage-by-stage parallel_for calls, so the
    results are the same, while a chunk's path state is read by one core, still in its cache, and a
    bounce pays one thread wake-up instead of one per stage (about 50 us each here;
    docs/performance.md, "Fourth round"). kernel_seconds gets each kernel's time summed over chunks,
    divided by the threads (its share of the call's wall time); returns {kernel name: that time} for
    this call. With count_rays, kernel_rays gets each kernel's rays: a stage traces the rays of its
    chunk's rows on those rows' RayQuery slots (accel.py), so what the chunk's rows of the counters
    gained during the stage is that stage's (counted outside the stage's clock)."""
    nt = threads()
    bounds = stage_bounds(n, nt)
    chunks = len(bounds) - 1
    next_chunk = itertools.count()
    spent = [[0.0] * len(stages) for _ in range(nt)]
    counters = _ray_counters([a for _, *args in stages for a in args]) if count_rays else ()
    rays = [[np.zeros(2, np.int64) for _ in stages] for _ in range(nt)] if counters else [()] * nt

    def work(t):
        mine, my_rays = spent[t], rays[t]
        while True:
            c = next(next_chunk)
            if c >= chunks:
                return
            lo, hi = bounds[c], bounds[c + 1]
            seen = _rays(counters, lo, hi) if counters else None
            for j, (kernel, *args) in enumerate(stages):
                t0 = time.perf_counter()
                kernel(lo, hi, *args)
                mine[j] += time.perf_counter() - t0
                if counters:
                    now = _rays(counters, lo, hi)
                    my_rays[j] += now - seen
                    seen = now

    helpers = [_executor(nt - 1).submit(work, t) for t in range(1, min(nt, chunks))]
    work(0)
    for h in helpers:
        h.result()
    out = {}
    for j, (kernel, *_) in enumerate(stages):
        out[kernel.__name__] = out.get(kernel.__name__, 0.0) + sum(s[j] for s in spent) / min(
            nt, chunks
        )
    for name, seconds in out.items():
        kernel_seconds[name] += seconds
    if counters:
        for j, (kernel, *_) in enumerate(stages):
            kernel_rays[kernel.__name__] += sum(r[j] for r in rays)
    return out


def _run(kernel, n, args, chunks=None):
    nt = threads()
    if chunks is None:
        chunks = 1 if nt <= 1 or n < 2 * GRAIN else max(2, min(nt * CHUNKS_PER_THREAD, n // GRAIN))
    chunks = max(1, min(chunks, n))
    if chunks == 1:
        return [kernel(0, n, *args)]
    bounds = [n * c // chunks for c in range(chunks + 1)]
    results = [None] * chunks
    next_chunk = itertools.count()  # next() on a count is atomic under the GIL

    def work():
        while True:
            c = next(next_chunk)
            if c >= chunks:
                return
            results[c] = kernel(bounds[c], bounds[c + 1], *args)

    helpers = [_executor(nt - 1).submit(work) for _ in range(nt - 1)]
    work()
    for h in helpers:
        h.result()
    return results
