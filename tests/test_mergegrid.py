"""The hashed merge grid returns exactly the vertices a brute-force search returns."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vmlab.mergegrid import build_grid, query


def brute_force(pos, q, r):
    return [np.sort(np.flatnonzero(((pos - x) ** 2).sum(1) <= r * r)) for x in q]


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2000),
    st.integers(1, 50),
    st.floats(1e-3, 0.5),
    st.integers(0, 2**31 - 1),
    st.booleans(),
)
def test_grid_equals_brute_force(n, nq, r, seed, clustered):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (n, 3))
    if clustered and n:  # many points in few cells, and points exactly on cell borders
        pos = np.round(pos * 4) / 4 + rng.normal(0, r / 3, (n, 3))
    q = (
        np.concatenate([rng.uniform(-1.2, 1.2, (nq, 3)), pos[:nq]])
        if n
        else rng.uniform(-1, 1, (nq, 3))
    )
    grid = build_grid(pos, r)
    got = query(grid, q)
    want = brute_force(pos, q, r)
    for g, w in zip(got, want):
        assert np.array_equal(g, w)


def test_each_vertex_found_once_even_when_cells_collide():
    # a table of size 1 maps every cell to one bucket: it must be visited once, not 8 times
    pos = np.array([[0.0, 0.0, 0.0]])
    grid = build_grid(pos, 0.1)
    assert [len(x) for x in query(grid, np.array([[0.01, 0.0, 0.0], [0.5, 0.5, 0.5]]))] == [1, 0]


@pytest.mark.full
def test_build_in_parts_is_the_serial_stable_sort():
    """Above 64k points the counting sort runs in a part per thread (at most 4); the grid must be
    the same whatever the threads, with each bucket's points in increasing order (a stable sort)."""
    import numba

    rng = np.random.default_rng(3)
    pos = np.round(rng.uniform(-1, 1, (3 * 65536 + 11, 3)) * 8) / 8 + rng.normal(
        0, 0.01, (3 * 65536 + 11, 3)
    )
    grids = []
    for threads in (1, min(3, numba.config.NUMBA_NUM_THREADS)):
        numba.set_num_threads(threads)
        try:
            grids.append(build_grid(pos, 0.02))
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    (one, many) = grids
    for name in ("start", "index", "pos", "data"):
        assert np.array_equal(getattr(one, name), getattr(many, name)), name
    runs = np.split(one.index, one.start[1:-1])
    assert all(np.all(np.diff(r) > 0) for r in runs)
    q = pos[:40] + 0.005
    assert all(np.array_equal(g, w) for g, w in zip(query(one, q), brute_force(pos, q, 0.02)))
