"""Ray queries: Embree called directly from numba agrees with embreex's own queries, and the queue
interface holds."""

import numba
import numpy as np
import pytest

from vmlab.accel import Accel
from vmlab.parallel import (
    CHUNKS_PER_THREAD,
    GRAIN,
    STAGES_ROWS,
    TAIL_ROWS,
    parallel_for,
    parallel_stages,
    stage_bounds,
)
from vmlab.scene import load_scene


def random_rays(n, seed):
    rng = np.random.default_rng(seed)
    o = rng.uniform(-0.95, 0.95, (n, 3))
    d = rng.normal(size=(n, 3))
    return o, d / np.linalg.norm(d, axis=1)[:, None], rng.uniform(0.0, 2.5, n)


def embreex_reference(arrays, o, d, tmax):
    """Triangles only, through embreex's own batched queries: (t, prim, u, v), occluded."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(arrays.tri_v, dtype=np.float32))
    r = scene.run(o.astype(np.float32), d.astype(np.float32), output=1)
    occ = scene.run(
        o.astype(np.float32), d.astype(np.float32), dists=tmax.astype(np.float32), query="OCCLUDED"
    )
    return r["tfar"], r["primID"], r["u"], r["v"], occ >= 0


@pytest.mark.parametrize(
    "scene", ["cbox-spheres-ceiling", "cbox-glossy-mirror-ceiling", "cbox-empty-ceiling"]
)
def test_direct_embree_matches_embreex(scene):
    arrays = load_scene(scene).arrays
    tri_only = arrays._replace(sph=arrays.sph[:0])  # embreex knows no analytic spheres
    accel = Accel(tri_only)
    o, d, tmax = random_rays(3 * GRAIN + 17, 1)  # several chunks on two threads
    t, prim, u, v = accel.closest_hit(o, d)
    t_r, prim_r, u_r, v_r, occ_r = embreex_reference(arrays, o, d, tmax)
    assert np.mean(prim == prim_r) > 0.9999  # a ray grazing an edge may pick its neighbour
    hit = (prim == prim_r) & (prim >= 0)
    assert hit.mean() > 0.5 and np.all(np.isinf(t[prim < 0]))
    np.testing.assert_allclose(t[hit], t_r[hit], rtol=1e-6)
    np.testing.assert_allclose(u[hit], u_r[hit], atol=1e-5)
    np.testing.assert_allclose(v[hit], v_r[hit], atol=1e-5)
    occ = accel.occluded(o, d, tmax)
    assert 0.05 < occ.mean() < 0.95 and np.mean(occ == occ_r) > 0.9999


def test_rows_and_empty_segments():
    accel = Accel(load_scene("cbox-spheres-ceiling").arrays)
    o, d, tmax = random_rays(1000, 2)
    t_all, prim_all, _, _ = accel.closest_hit(o, d)
    rows = np.arange(1, 1000, 3, dtype=np.int64)
    t, prim, u, v = np.full(1000, -7.0), np.full(1000, -7, np.int32), np.zeros(1000), np.zeros(1000)
    accel.intersect(o, d, rows, t, prim, u, v)
    assert np.array_equal(t[rows], t_all[rows]) and np.array_equal(prim[rows], prim_all[rows])
    others = np.setdiff1d(np.arange(1000), rows)
    assert np.all(t[others] == -7.0) and np.all(prim[others] == -7)  # rows not queued are untouched
    before = accel.rays_traced
    tmax[::2] = 0.0  # "no ray": never traced, never occluded
    occ = accel.occluded(o, d, tmax)
    assert not occ[::2].any() and occ[1::2].any()
    assert accel.rays_traced - before == 500


def test_spheres_only_scene():
    arrays = load_scene("cbox-spheres-ceiling").arrays
    n_tri = len(arrays.tri_v)
    full, spheres = Accel(arrays), Accel(arrays._replace(tri_v=arrays.tri_v[:0]))
    o, d, _ = random_rays(2000, 3)
    t, prim, _, _ = full.closest_hit(o, d)
    t_s, prim_s, _, _ = spheres.closest_hit(o, d)
    on_sphere = prim >= n_tri
    assert on_sphere.any() and (prim_s < 0).any()
    assert np.array_equal(prim_s[on_sphere], prim[on_sphere] - n_tri)
    np.testing.assert_allclose(t_s[on_sphere], t[on_sphere], rtol=1e-12)
    assert np.all(np.isinf(t_s[prim_s < 0])) and not on_sphere[prim_s < 0].any()


def test_parallel_for_covers_every_row_once_in_order():
    hits = np.zeros(10 * GRAIN + 3, np.int64)

    @numba.njit(nogil=True)
    def mark(lo, hi, out):
        for i in range(lo, hi):
            out[i] += 1
        return hi - lo

    counts = parallel_for(mark, len(hits), hits)
    assert np.all(hits == 1) and sum(counts) == len(hits)
    assert parallel_for(mark, 0, hits) == [0]


def test_parallel_for_with_given_chunks_makes_that_many():
    hits = np.zeros(5, np.int64)

    @numba.njit(nogil=True)
    def mark(lo, hi, out):
        for i in range(lo, hi):
            out[i] += 1
        return hi - lo

    counts = parallel_for(mark, len(hits), hits, chunks=2)  # even below GRAIN: a band per thread
    assert np.all(hits == 1) and counts == [2, 3] and sum(counts) == len(hits)


def test_parallel_stages_run_each_stage_on_every_row_after_the_stages_before_it():
    """No barrier between stages, but a row's stages run in order: stage 2 sees stage 1's value of
    its row."""
    n = 3 * STAGES_ROWS + 7
    queue = np.arange(n, dtype=np.int64)[
        ::-1
    ].copy()  # rows reached through a queue, as the engine does
    first, second = np.zeros(n, np.int64), np.zeros(n, np.int64)

    @numba.njit(nogil=True)
    def stage_one(lo, hi, q, a):
        for k in range(lo, hi):
            a[q[k]] += 3 * q[k] + 1

    @numba.njit(nogil=True)
    def stage_two(lo, hi, q, a, b):
        for k in range(lo, hi):
            b[q[k]] += a[q[k]] + 1

    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        first[:], second[:] = 0, 0
        seconds = parallel_stages(n, (stage_one, queue, first), (stage_two, queue, first, second))
        assert np.array_equal(first, 3 * np.arange(n) + 1)
        assert np.array_equal(second, first + 1)
        assert set(seconds) == {"stage_one", "stage_two"} and min(seconds.values()) >= 0.0
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


@pytest.mark.parametrize(
    "n", [0, 1, 2 * GRAIN - 1, 2 * GRAIN, 3 * STAGES_ROWS + 7, 262144, 1_000_003]
)
@pytest.mark.parametrize("threads", [1, 2, 3, 16])
def test_stage_bounds_cover_the_rows_in_chunks_that_shrink_towards_the_end(n, threads):
    """parallel_stages' chunks: every row once, none over STAGES_ROWS, and (guided) never one larger
    than the one before it, so the last ones are small and the threads reach the barrier
    together."""
    bounds = stage_bounds(n, threads)
    sizes = np.diff(bounds)
    assert bounds[0] == 0 and bounds[-1] == n and np.all(sizes > 0) == (n > 0)
    if threads == 1 or n < 2 * GRAIN:
        assert len(sizes) == 1  # one chunk: nothing to balance
        return
    assert sizes.max() <= STAGES_ROWS and len(sizes) >= threads * CHUNKS_PER_THREAD
    assert np.all(sizes[1:] <= sizes[:-1])
    assert sizes[-2] <= max(TAIL_ROWS, sizes[0] // 2)  # the tail is finer than the bulk
