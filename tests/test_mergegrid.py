"""The hashed merge grid returns exactly the vertices a brute-force search returns."""
import numpy as np
from hypothesis import given, settings, strategies as st

from vmlab.mergegrid import build_grid, query


def brute_force(pos, q, r):
    return [np.sort(np.flatnonzero(((pos - x) ** 2).sum(1) <= r * r)) for x in q]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2000), st.integers(1, 50), st.floats(1e-3, 0.5), st.integers(0, 2 ** 31 - 1),
       st.booleans())
def test_grid_equals_brute_force(n, nq, r, seed, clustered):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1, 1, (n, 3))
    if clustered and n:  # many points in few cells, and points exactly on cell borders
        pos = np.round(pos * 4) / 4 + rng.normal(0, r / 3, (n, 3))
    q = np.concatenate([rng.uniform(-1.2, 1.2, (nq, 3)), pos[:nq]]) if n else rng.uniform(-1, 1, (nq, 3))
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
