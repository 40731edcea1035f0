"""An image depends only on the seed: never on thread count or on how iterations are chunked."""

import numba
import numpy as np
import pytest

from vmlab.render import Renderer


@pytest.mark.parametrize("algorithm", ["pt", "vcm", "lt", "bpm"])
def test_same_image_with_1_and_2_threads(algorithm):
    out = []
    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        r = Renderer(
            "cbox-spheres-ceiling", algorithm=algorithm, resolution=24, seed=7, technique_layers=3
        )
        r.run(iterations=3)
        out.append((r.image().copy(), r.film.layers.copy()))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert np.array_equal(out[0][0], out[1][0])
    assert np.array_equal(out[0][1], out[1][1])


def test_chunks_merge_to_the_whole_and_seeds_differ():
    r = Renderer("cbox-spheres-ceiling", algorithm="vcm", resolution=16, seed=3)
    whole = r.render_chunk(1, 4)
    parts = r.render_chunk(3, 2).merge(r.render_chunk(1, 2))
    assert np.allclose(whole.sum, parts.sum, rtol=1e-12, atol=0)
    other = Renderer("cbox-spheres-ceiling", algorithm="vcm", resolution=16, seed=4).render_chunk(
        1, 4
    )
    assert not np.allclose(whole.sum, other.sum)
