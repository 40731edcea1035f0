"""Unbiased estimators agree; consistent ones converge to them; technique layers add up.

Every comparison is a per-block Welch t-test between independent batch means, Sidak-
corrected over blocks (tests/stats.py), at significance ALPHA. Power, as the power check
below asserts: the whole-image mean alone rejects a uniform error of 30 % with >= 95 %
probability (stats.detectable_error, from the batches themselves: 12 x 8 iterations at
16^2 are few); a uniform 8 % error is rejected through the blocks that see the light
directly, which are nearly noise-free, and a local +50 % one through its blocks. The
stronger uniform checks are in test_light_agreement.py (10-20 %) and the analytic tests."""

import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

EMPTY = dict(scene="cbox-empty-ceiling", resolution=16, max_length=5)
B, PER = 12, 8


def run(algorithm, cfg=EMPTY, b=B, per=PER, seed=1, **opts):
    cfg = dict(cfg)
    scene = cfg.pop("scene")
    return batches(scene, algorithm, cfg.pop("resolution"), b, per, seed=seed, **cfg, **opts)[0]


@pytest.fixture(scope="module")
def bpt_empty():
    return run("bpt", seed=100)


@pytest.mark.full
@pytest.mark.parametrize(
    "algorithm, techniques, beta",
    [
        ("pt", None, 2.0),
        ("bpt", None, 1.0),
        ("bpt", "s0", 2.0),
        ("bpt", "nee", 2.0),
        ("bpt", "lt", 2.0),
        ("bpt", "s0,lt", 2.0),
        ("bpt", "nee,conn", 2.0),
        ("bpt", "lt,conn", 2.0),
        ("bpt", "s0,nee,conn", 2.0),
        ("vcm", "s0,nee,lt", 2.0),
    ],
)
def test_unbiased_estimators_agree_in_a_diffuse_box(bpt_empty, algorithm, techniques, beta):
    imgs = run(algorithm, techniques=techniques, mis_beta=beta)
    p = agreement_pvalue(bpt_empty, imgs)
    assert p > ALPHA, f"{algorithm} [{techniques}] disagrees with bpt: p = {p:.2e}"


def test_traditional_light_tracing_agrees_except_on_the_light(bpt_empty):
    """`lt` traces no camera paths, so the light seen directly is black: elsewhere it agrees."""
    imgs = run("lt")
    light = bpt_empty.mean(axis=(0, 3)) > 5.0  # pixels that see the emitter
    assert light.any() and np.all(imgs.mean(axis=(0, 3))[light] < 1.0)
    blocks = ~light.reshape(4, 4, 4, 4).any(axis=(1, 3))
    p = agreement_pvalue(bpt_empty, imgs, mask=np.repeat(blocks.reshape(-1), 3))
    assert p > ALPHA, f"lt disagrees with bpt away from the light: p = {p:.2e}"


def test_the_agreement_test_has_power(bpt_empty):
    imgs = run("bpt", seed=5)
    assert agreement_pvalue(bpt_empty, imgs) > ALPHA
    assert detectable_error(bpt_empty, imgs) < 0.30
    assert agreement_pvalue(bpt_empty, imgs * 1.08) < ALPHA  # an 8 % error over the image is caught
    local = imgs.copy()
    local[:, :4, :4] *= 1.5  # so is a local one
    assert agreement_pvalue(bpt_empty, local) < ALPHA


@pytest.mark.full
@pytest.mark.parametrize("algorithm, techniques", [("pt", None), ("bpt", "s0,nee,conn")])
def test_unbiased_estimators_agree_with_specular_spheres(algorithm, techniques):
    cfg = dict(scene="cbox-spheres-ceiling", resolution=16, max_length=5)
    ref = run("bpt", cfg, seed=100)
    p = agreement_pvalue(ref, run(algorithm, cfg, techniques=techniques))
    assert p > ALPHA, f"{algorithm} [{techniques}] disagrees with bpt: p = {p:.2e}"


def test_vcm_with_small_radius_agrees_with_bpt(bpt_empty):
    imgs = run("vcm", radius_factor=0.01, schedule="constant")
    assert agreement_pvalue(bpt_empty, imgs) > ALPHA


def test_bpm_converges_to_bpt_as_the_radius_shrinks(bpt_empty):
    big = run("bpm", radius_factor=0.3, schedule="constant")  # r = 0.66: blurs the box's corners
    assert agreement_pvalue(bpt_empty, big) < ALPHA
    small = run("bpm", radius_factor=0.03, schedule="constant")
    assert agreement_pvalue(bpt_empty, small) > ALPHA


@pytest.mark.parametrize("algorithm", ["bpt", "vcm"])
def test_unweighted_techniques_agree_at_each_path_length(algorithm):
    """In the furnace every technique has a non-zero pdf for every path, so each unweighted
    technique image estimates the same per-length image; s1t1 (the light's own point seen
    by the camera) is never sampled and stays out."""
    from test_analytic import furnace_scene

    imgs, layers = batches(
        furnace_scene(),
        algorithm,
        16,
        12,
        4,
        seed=2,
        max_length=4,
        technique_layers=3,
        layers=True,
        radius_factor=0.1,
        schedule="constant",
    )
    for k in (2, 3):
        ref = layers[f"k{k}.s1t{k}.unweighted"]
        assert abs(ref.mean() - 0.5 ** (k - 1)) < 0.02 * 0.5 ** (k - 1)
        for s in range(k + 1):
            if s == 1:
                continue
            p = agreement_pvalue(ref, layers[f"k{k}.s{s}t{k + 1 - s}.unweighted"])
            assert p > ALPHA, (
                f"unweighted k{k}.s{s}t{k + 1 - s} disagrees with k{k}.s1t{k}: p = {p:.2e}"
            )


@pytest.mark.parametrize("algorithm", ["vcm", "bpt", "bpm", "pt", "lt"])
def test_weighted_layers_sum_to_each_length_share(algorithm):
    """With paths of at most K segments and layers for every k <= K, the layers sum to the image;
    and each length's layers sum to what that length adds to the image."""
    from vmlab.render import Renderer

    K = 4
    full = Renderer(
        "cbox-spheres-ceiling",
        algorithm=algorithm,
        resolution=16,
        seed=4,
        max_length=K,
        technique_layers=K,
        radius_factor=0.05,
    )
    full.run(iterations=3)
    layers = full.layer_images()
    total = sum(v for n, v in layers.items() if n.endswith(".weighted"))
    assert np.allclose(total, full.image(), rtol=1e-9, atol=1e-12)
    shorter = Renderer(
        "cbox-spheres-ceiling",
        algorithm=algorithm,
        resolution=16,
        seed=4,
        max_length=K - 1,
        radius_factor=0.05,
    )
    shorter.run(iterations=3)
    k_share = sum(
        v for n, v in layers.items() if n.startswith(f"k{K}.") and n.endswith(".weighted")
    )
    # same seed: the only difference between the two renders is the paths of length K
    assert np.allclose(full.image() - shorter.image(), k_share, rtol=1e-6, atol=1e-9)
