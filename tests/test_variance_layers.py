"""Per-technique variance layers: the sample variance over iterations of each technique's weighted
contribution, checked against a naive twin (every iteration rendered on its own, numpy's var)."""

import numpy as np
import pytest

from vmlab.film import Film
from vmlab.render import Renderer

OPTS = dict(algorithm="vcm", resolution=8, seed=5, technique_layers=3, max_length=4)
N = 6


@pytest.fixture(scope="module")
def naive():
    """Each iteration's film on its own, from fresh renderers (what the variance layers
    summarise)."""
    return [Renderer("cbox-spheres-ceiling", **OPTS).render_chunk(i, 1) for i in range(1, N + 1)]


def test_variance_layers_are_the_sample_variance_over_iterations(naive):
    r = Renderer("cbox-spheres-ceiling", **OPTS).run(iterations=N)
    got = r.layer_images()
    shape = (8, 8, 3)
    for li, name in enumerate(r.layer_names):
        per = np.array([f.layers[li, 0].reshape(shape) for f in naive])
        want = per.var(axis=0, ddof=1)
        np.testing.assert_allclose(
            got[name + ".variance"], want, rtol=1e-9, atol=1e-12 * max(1.0, want.max())
        )
    pixel = np.array([f.sum.reshape(shape) for f in naive]).var(axis=0, ddof=1)
    np.testing.assert_allclose(got["pixel.variance"], pixel, rtol=1e-9, atol=1e-12 * pixel.max())
    techniques = sum(got[n + ".variance"] for n in r.layer_names)
    np.testing.assert_allclose(got["techniques.variance"], techniques, rtol=1e-12)
    assert pixel.max() > 0 and any(got[n + ".variance"].max() > 0 for n in r.layer_names)


def test_chunks_and_merges_keep_the_second_moments(naive):
    """A chunk of iterations, and films merged from chunks (as the Dask executor does), give the
    same variances."""
    r = Renderer("cbox-spheres-ceiling", **OPTS)
    whole = r.render_chunk(1, N)
    merged = Film(8, 8, r.layer_names)
    for first, count in ((1, 2), (3, 4)):
        merged.merge(r.render_chunk(first, count))
    a, b = whole.layer_images(), merged.layer_images()
    for name in a:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-9, atol=1e-14)


def test_one_iteration_has_no_variance_layers():
    r = Renderer("cbox-spheres-ceiling", **OPTS).run(iterations=1)
    assert not any(n.endswith(".variance") for n in r.layer_images())


@pytest.mark.full
def test_techniques_figure_has_a_deviation_block(tmp_path):
    from vmlab.cli import main

    out = tmp_path / "layers.exr"
    assert (
        main(
            [
                "render",
                "--algorithm",
                "bpt",
                "--resolution",
                "8",
                "--iterations",
                "3",
                "--quiet",
                "--techniques",
                str(out),
                "--techniques-max-length",
                "2",
            ]
        )
        == 0
    )
    from vmlab.film import read_exr

    _, meta, layers = read_exr(str(out), with_layers=True)
    assert "k2.s1t2.variance" in layers and "pixel.variance" in layers
    assert (tmp_path / "layers.png").stat().st_size > 0


def test_pixel_variance_is_the_techniques_sum_where_one_technique_contributes():
    """With next-event estimation alone and paths of at most 2 segments, a pixel that never sees the
    light gets only k2.s1t2: there the pixel's variance is that technique's (no covariance)."""
    r = Renderer(
        "cbox-spheres-ceiling",
        algorithm="pt",
        techniques="nee",
        resolution=8,
        seed=2,
        max_length=2,
        technique_layers=2,
    ).run(iterations=8)
    got = r.layer_images()
    only_nee = (got["k1.s0t2.weighted"] == 0).all(axis=2)
    assert only_nee.sum() > 40 and got["pixel.variance"][only_nee].max() > 0
    np.testing.assert_allclose(
        got["pixel.variance"][only_nee], got["techniques.variance"][only_nee], rtol=1e-9
    )
    np.testing.assert_allclose(
        got["pixel.variance"][only_nee], got["k2.s1t2.variance"][only_nee], rtol=1e-9
    )
