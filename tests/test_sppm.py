"""Stochastic progressive photon mapping (engine/sppm.py): exact reductions, analytic scenes, state.

- alpha = 1 keeps every photon and every radius, so SPPM's estimate is the mean of constant-radius
  density estimates: PPM with the constant schedule, pixel for pixel to rounding.
- In the point-light-in-a-sphere scene (tests/test_analytic.py) the irradiance is uniform and the
  part of the sphere within chord distance r of a point has area pi r^2 exactly, so the density
  estimate is unbiased at every radius: SPPM's mean over independent renders must equal the closed
  form within 4.5 standard errors plus 2 % (the normals' mismatch inside r), and the test asserts
  that it would see a 9 % error.
- The per-pixel statistics follow Hachisuka and Jensen's update: radii never grow, and shrink where
  photons arrive, photon counts never fall.
- The state is sequential: out-of-order iterations are refused; snapshot/restore continues a render
  bit for bit; with_seed starts afresh.
"""

import numpy as np
import pytest
from test_analytic import A, M, point_in_sphere_scene

from vmlab import Renderer
from vmlab.errors import VmlabError

RES = 16


def test_alpha_one_is_constant_radius_ppm():
    opts = dict(resolution=RES, seed=5, radius_factor=0.02, max_length=6)
    sppm = Renderer("cbox-spheres-ceiling", algorithm="sppm", alpha=1.0, **opts).run(iterations=6)
    ppm = Renderer("cbox-spheres-ceiling", algorithm="ppm", schedule="constant", **opts).run(
        iterations=6
    )
    a, b = sppm.image(), ppm.image()
    assert b.max() > 0
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * b.max())
    st = sppm.sequential_state.state
    assert np.all(st.radius2 == sppm.r1**2)  # alpha = 1: no radius ever shrinks


def test_point_light_in_a_sphere():
    R, I = 2.0, 4.0
    truth = A * I / (np.pi * R * R) * sum(A**j for j in range(M - 1))
    means = []
    for seed in range(8):
        r = Renderer(
            point_in_sphere_scene(),
            algorithm="sppm",
            resolution=RES,
            seed=seed,
            max_length=M,
            radius_factor=0.1,
            alpha=0.7,
        ).run(iterations=24)
        means.append(r.image().mean(axis=(0, 1)))
    means = np.array(means)
    mean, err = means.mean(axis=0), means.std(axis=0, ddof=1) / np.sqrt(len(means))
    assert np.all((4.5 + 1.645) * err / truth + 0.02 < 0.09), err / truth
    assert np.all(np.abs(mean - truth) < 4.5 * err + 0.02 * truth), (mean, err, truth)


def test_statistics_follow_the_update():
    r = Renderer(
        "cbox-spheres-ceiling",
        algorithm="sppm",
        resolution=RES,
        seed=2,
        alpha=0.6,
        radius_factor=0.02,
    )
    st = r.sequential_state.state
    r2, n = st.radius2.copy(), st.photons.copy()
    for _ in range(4):
        r.run(iterations=1)
        assert np.all(st.radius2 <= r2) and np.all(st.photons >= n)
        grew = st.photons > n
        assert grew.any()
        # a pixel that found M photons: N' = N + alpha M and R'^2 = R^2 N' / (N + M) < R^2
        assert np.all(st.radius2[grew] < r2[grew])
        assert np.all(st.radius2[~grew] == r2[~grew])
        r2, n = st.radius2.copy(), st.photons.copy()
    assert np.all(st.found == 0) and np.all(st.flux == 0)  # cleared after each update


def test_sequential_state():
    opts = dict(algorithm="sppm", resolution=RES, seed=3, radius_factor=0.02)
    whole = Renderer("cbox-spheres-ceiling", **opts).run(iterations=5)
    part = Renderer("cbox-spheres-ceiling", **opts).run(iterations=3)
    snap, film = part.sequential_state.snapshot(), part.film
    resumed = Renderer("cbox-spheres-ceiling", **opts)
    resumed.sequential_state.restore(snap)
    resumed.film.merge(film)
    resumed.run(iterations=2)
    assert np.array_equal(resumed.image(), whole.image())
    with pytest.raises(
        VmlabError, match="sppm renders its iterations in order.*iteration 6 is next, iteration 2"
    ):
        whole.render_chunk(2, 1)
    fresh = whole.with_seed(3)
    assert fresh.sequential_state is not whole.sequential_state
    assert np.array_equal(fresh.run(iterations=5).image(), whole.image())  # same seed, same render


def test_no_technique_layers():
    with pytest.raises(
        VmlabError, match="--techniques-max-length: sppm has no per-technique layers"
    ):
        Renderer("cbox-spheres-ceiling", algorithm="sppm", technique_layers=2)
