"""SPPM radii for bpm/vcm (radius_mode "sppm") and variance-aware MIS (mis "variance"), rendered.

- alpha = 1 keeps every SPPM radius at r_1: vcm with SPPM radii is then vcm with the constant
  schedule, pixel for pixel to rounding.
- Point light in a sphere (tests/test_analytic.py): merging is unbiased at every radius there, so
  vcm with SPPM radii must match the closed form within 4.5 standard errors plus 2 % (as
  tests/test_sppm.py), and the test asserts that it would see a 9 % error.
- Radii follow Hachisuka and Jensen's update from the photons at each pixel's first merging vertex,
  which are exactly the sppm algorithm's photons at its visible points;
  snapshot / restore continues a render bit for bit, an experiment interrupted after a checkpoint
  resumes to the uninterrupted run's metrics, and out-of-order iterations are refused.
- Variance-aware MIS: the factors are a pure function of the settings (a chunk after the pilot
  renders the same film as the iterations rendered in order); bpt with light-tracing factors and
  vcm with both factors agree with plain bpt in expectation (the paired gap within 4.5 standard
  errors, which the test requires to be able to see a 1 % bias; vcm may differ by merging's own
  0.2 %), so nothing but weights changed; the factors lie within their clamp and differ from 1.
- Settings: unknown values and impossible combinations fail naming the flag and the allowed values.
"""

import os
import textwrap

import numpy as np
import pytest
from test_analytic import A, M, point_in_sphere_scene

from vmlab import Renderer
from vmlab.engine.variance import FACTOR_MAX
from vmlab.errors import VmlabError

RES = 16
SCENE = "cbox-spheres-ceiling"


def test_alpha_one_is_constant_radius_vcm():
    opts = dict(resolution=RES, seed=5, radius_factor=0.02, max_length=5)
    a = Renderer(SCENE, algorithm="vcm", radius_mode="sppm", alpha=1.0, **opts).run(iterations=4)
    b = Renderer(SCENE, algorithm="vcm", schedule="constant", **opts).run(iterations=4)
    assert b.image().max() > 0
    np.testing.assert_allclose(a.image(), b.image(), rtol=1e-9, atol=1e-12 * b.image().max())
    assert np.all(a.sequential_state.state.radius2 == a.r1**2)


def test_point_light_in_a_sphere():
    R, I = 2.0, 4.0
    truth = A * I / (np.pi * R * R) * sum(A**j for j in range(M - 1))
    means = []
    for seed in range(6):
        r = Renderer(
            point_in_sphere_scene(),
            algorithm="vcm",
            radius_mode="sppm",
            resolution=RES,
            seed=seed,
            max_length=M,
            radius_factor=0.1,
            alpha=0.7,
        ).run(iterations=10)
        means.append(r.image().mean(axis=(0, 1)))
    means = np.array(means)
    mean, err = means.mean(axis=0), means.std(axis=0, ddof=1) / np.sqrt(len(means))
    assert np.all((4.5 + 1.645) * err / truth + 0.02 < 0.09), err / truth
    assert np.all(np.abs(mean - truth) < 4.5 * err + 0.02 * truth), (mean, err, truth)


def test_radii_follow_the_update_from_the_first_merging_vertex():
    r = Renderer(
        SCENE,
        algorithm="bpm",
        radius_mode="sppm",
        resolution=RES,
        seed=2,
        alpha=0.6,
        radius_factor=0.03,
        max_length=4,
    )
    st = r.sequential_state.state
    r2, n = st.radius2.copy(), st.photons.copy()
    for _ in range(3):
        r.run(iterations=1)
        grew = st.photons > n
        assert grew.any() and np.all(st.photons >= n)
        assert np.all(st.radius2[grew] < r2[grew]) and np.all(st.radius2[~grew] == r2[~grew])
        # N' = N + alpha M and R'^2 = R^2 N' / (N + M): M recovered from N' must fit R'^2
        m = (st.photons - n) / 0.6
        np.testing.assert_allclose(
            st.radius2[grew], r2[grew] * st.photons[grew] / (n[grew] + m[grew]), rtol=1e-12
        )
        r2, n = st.radius2.copy(), st.photons.copy()
    assert np.all(st.tau == 0)  # the film holds the estimate; the flux statistics stay unused


def test_photon_statistics_are_those_of_sppm_visible_points():
    """bpm's first merging vertex is SPPM's visible point and both trace the same light sub-paths,
    so with SPPM radii bpm's per-pixel statistics are the sppm algorithm's, iteration after
    iteration."""
    opts = dict(resolution=RES, seed=6, alpha=0.7, radius_factor=0.03, max_length=5)
    a = (
        Renderer(SCENE, algorithm="bpm", radius_mode="sppm", **opts)
        .run(iterations=3)
        .sequential_state.state
    )
    b = Renderer(SCENE, algorithm="sppm", **opts).run(iterations=3).sequential_state.state
    assert np.array_equal(a.photons, b.photons) and a.photons.any()
    assert np.array_equal(a.radius2, b.radius2)


def test_sequential_state_resumes_bit_for_bit():
    opts = dict(
        algorithm="vcm",
        radius_mode="sppm",
        resolution=RES,
        seed=3,
        radius_factor=0.03,
        max_length=4,
    )
    whole = Renderer(SCENE, **opts).run(iterations=4)
    part = Renderer(SCENE, **opts).run(iterations=2)
    resumed = Renderer(SCENE, **opts)
    resumed.sequential_state.restore(part.sequential_state.snapshot())
    resumed.film.merge(part.film)
    resumed.run(iterations=2)
    assert np.array_equal(resumed.image(), whole.image())
    with pytest.raises(
        VmlabError, match="--radius-mode sppm renders its iterations in order.*iteration 5 is next"
    ):
        whole.render_chunk(2, 1)


EXPERIMENT = """
name = "sppm-radii"
scenes = ["cbox-spheres-ceiling"]
resolution = 8
max_length = 4
repetitions = 1
[checkpoints]
iterations = [1, 2, 4]
[[methods]]
name = "vcm-sppm"
algorithm = "vcm"
radius_mode = "sppm"
radius_factor = 0.05
[reference]
algorithm = "pt"
iterations = 8
[plots]
enabled = false
"""


def _run(cfg, where):
    from vmlab.exp import run_experiment

    os.makedirs(where, exist_ok=True)
    old = os.getcwd()
    os.chdir(where)
    try:
        return run_experiment(cfg, "run", progress=False, analyse=False, log=lambda s: None)
    finally:
        os.chdir(old)


def test_experiment_resumes_exactly(tmp_path, monkeypatch):
    """The radii are part of the committed state: a run cut after its first checkpoint and resumed
    gives the uninterrupted run's metrics."""
    from vmlab.exp import records

    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    cfg = tmp_path / "x.toml"
    cfg.write_text(textwrap.dedent(EXPERIMENT))
    whole = _run(str(cfg), str(tmp_path / "whole"))
    st = records.read_json(os.path.join(whole, "state", SCENE, "vcm-sppm", "rep000", "state.json"))
    assert sorted(st["accum"]["sequential"]) == ["iterations", "photons", "radius2", "tau"]
    real, calls = records.write_csv, []

    def write_csv(*a, **kw):
        real(*a, **kw)
        calls.append(1)
        if len(calls) > 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(records, "write_csv", write_csv)
    with pytest.raises(KeyboardInterrupt):
        _run(str(cfg), str(tmp_path / "cut"))
    monkeypatch.setattr(records, "write_csv", real)
    out = _run(str(cfg), str(tmp_path / "cut"))
    a, b = (
        records.read_csv(os.path.join(out, "metrics.csv")),
        records.read_csv(os.path.join(whole, "metrics.csv")),
    )
    assert [r["checkpoint"] for r in a] == [1, 2, 4]
    for x, y in zip(a, b):
        assert x["mse"] == pytest.approx(y["mse"], rel=1e-9, abs=0), x["checkpoint"]


def test_variance_factors_are_pure_and_clamped():
    opts = dict(
        algorithm="vcm",
        mis="variance",
        mis_pilot=2,
        resolution=RES,
        seed=4,
        max_length=4,
        radius_factor=0.02,
    )
    seq = Renderer(SCENE, **opts).run(iterations=4)
    later = Renderer(SCENE, **opts)
    film = later.render_chunk(
        3, 2
    )  # starts after the pilot: renders the pilot aside for its factors
    seq34 = Renderer(SCENE, **opts)
    seq34.run(iterations=2)
    rest = seq34.render_chunk(3, 2)
    assert np.array_equal(film.sum, rest.sum) and film.sum.any()
    it = seq.sequential_state or seq._iterate
    for f in (it.f_lt, it.f_merge):
        assert np.all((f >= 1 / FACTOR_MAX) & (f <= FACTOR_MAX)) and np.ptp(f) > 0
    np.testing.assert_array_equal(later._iterate.f_lt, it.f_lt)
    plain = Renderer(SCENE, **dict(opts, mis="power")).run(iterations=4)
    first2 = Renderer(SCENE, **dict(opts, mis="power")).render_chunk(1, 2)
    # the pilot is the heuristic's (each of its iterations is added to the film whole: rounding
    # differs)
    np.testing.assert_allclose(
        Renderer(SCENE, **opts).render_chunk(1, 2).sum, first2.sum, rtol=1e-13
    )
    assert not np.array_equal(plain.film.sum, seq.film.sum)  # after it, the weights changed


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ["bpt", "vcm"])
def test_variance_aware_agrees_with_bpt(algorithm):
    """Paired by seed (the same camera rays: the light seen directly, most of the image's variance
    at this size, cancels), variance-aware bpt / vcm minus plain bpt has mean zero."""
    opts = dict(resolution=RES, max_length=5, radius_factor=0.005)
    diff, ref = [], []
    for seed in range(8):
        b = Renderer(SCENE, algorithm="bpt", seed=seed, **opts).run(iterations=32).image().mean()
        v = (
            Renderer(SCENE, algorithm=algorithm, mis="variance", seed=seed, **opts)
            .run(iterations=32)
            .image()
            .mean()
        )
        diff.append(v - b)
        ref.append(b)
    diff, mean = np.array(diff), np.mean(ref)
    err = diff.std(ddof=1) / np.sqrt(len(diff))
    assert (4.5 + 1.645) * err < 0.01 * mean, err / mean  # it would see a 1 % bias
    assert abs(diff.mean()) < 4.5 * err + (0.002 * mean if algorithm == "vcm" else 0.0), (
        diff.mean(),
        err,
        mean,
    )


@pytest.mark.parametrize(
    "opts,msg",
    [
        (
            dict(algorithm="vcm", radius_mode="pixel"),
            "--radius-mode: unknown radius mode 'pixel'; allowed: global, sppm",
        ),
        (
            dict(algorithm="bpt", radius_mode="sppm"),
            "--radius-mode: sppm sets the radii of bpm's and vcm's merges",
        ),
        (dict(algorithm="ppm", radius_mode="sppm"), "--radius-mode: sppm .*use --algorithm sppm"),
        (
            dict(algorithm="vcm", mis="optimal"),
            "--mis: unknown MIS weighting 'optimal'; "
            "allowed: power, balance, correlation, variance",
        ),
        (
            dict(algorithm="ppm", mis="variance"),
            "--mis: variance weights the techniques of pt, bpt, bpm or vcm",
        ),
        (
            dict(algorithm="vcm", mis="variance", mis_pilot=1),
            "--mis-pilot: expected an integer >= 2",
        ),
        (
            dict(algorithm="vcm", mis="variance", radius_mode="sppm"),
            "--mis: variance with --radius-mode sppm",
        ),
    ],
)
def test_settings_errors(opts, msg):
    from vmlab.settings import RenderSettings

    with pytest.raises(VmlabError, match=msg):
        RenderSettings(scene=SCENE, resolution=8, **opts)


def test_cli_and_config(tmp_path, capsys):
    from vmlab.cli import main
    from vmlab.exp.config import load_config

    assert (
        main(
            [
                "render",
                "--scene",
                SCENE,
                "--algorithm",
                "bpt",
                "--radius-mode",
                "sppm",
                "--resolution",
                "8",
                "--iterations",
                "1",
                "--quiet",
            ]
        )
        != 0
    )
    assert "vmlab: error: --radius-mode: sppm sets the radii" in capsys.readouterr().err
    p = tmp_path / "bad.toml"
    p.write_text(
        textwrap.dedent(EXPERIMENT).replace('radius_mode = "sppm"', 'radius_mode = "per-pixel"')
    )
    with pytest.raises(
        VmlabError, match=r"bad.toml: methods\[0\].radius_mode: .*allowed: global, sppm"
    ):
        load_config(str(p))
