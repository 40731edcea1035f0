"""Merge-radius schedules against their formulas, and that the schedule reaches the kernels.

closed-form (VCM paper, Sec. 5):   r_i = r_1 i^((alpha - 1) / 2)
knaus-zwicker (Knaus and Zwicker 2011, eq. 14):  r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1)
constant:                           r_i = r_1
The merging normalisation of iteration i is 1 / (pi r_i^2 N_light) and eta_VCM = pi r_i^2
N_light (tech. rep. (18), (20)). The slow test shows PPM's and BPM's bias falling with the
iteration on a scene where the first radii blur the box's corners visibly.
"""

import math

import numpy as np
import pytest
from stats import batches

from vmlab.engine import SCHEDULES, make_params, radius_at
from vmlab.errors import VmlabError
from vmlab.render import Renderer
from vmlab.scene import load_scene

ITERS = np.arange(1, 301)


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.75, 0.99])
def test_closed_form_schedule(alpha):
    r1 = 0.07
    got = np.array([radius_at(int(i), r1, alpha, "closed-form") for i in ITERS])
    np.testing.assert_allclose(got, r1 * ITERS ** ((alpha - 1) / 2), rtol=1e-13)


@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.75, 0.99])
def test_knaus_zwicker_schedule_follows_its_recursion(alpha):
    r1 = 0.07
    r2 = [r1 * r1]
    for i in ITERS[:-1]:
        r2.append(r2[-1] * (i + alpha) / (i + 1))
    got = np.array([radius_at(int(i), r1, alpha, "knaus-zwicker") for i in ITERS])
    np.testing.assert_allclose(got, np.sqrt(r2), rtol=1e-11)
    # asymptotically r_i^2 ~ r_1^2 i^(alpha - 1) Gamma(1 + alpha)^-1: the same rate as closed-form
    ratio = got[-1] ** 2 / (r1 * r1 * ITERS[-1] ** (alpha - 1.0))
    assert ratio == pytest.approx(1.0 / math.gamma(1.0 + alpha), rel=0.01)


@pytest.mark.parametrize("schedule", ["closed-form", "knaus-zwicker"])
def test_radius_shrinks_for_alpha_below_one(schedule):
    r = np.array([radius_at(int(i), 0.1, 0.6, schedule) for i in ITERS])
    assert r[0] == 0.1
    assert np.all(np.diff(r) < 0)
    assert r[-1] < 0.1 * 300**-0.15  # at least the closed-form rate r_1 i^((alpha - 1) / 2)
    # the sum of r_i^2 diverges (every region keeps being merged) while r_i^2 -> 0 (Knaus and
    # Zwicker)
    assert r[-1] ** 2 * 300 > r[0] ** 2


def test_constant_and_alpha_one_keep_the_radius():
    for i in (1, 2, 17, 1000):
        assert radius_at(i, 0.05, 0.75, "constant") == 0.05
        assert radius_at(i, 0.05, 1.0, "closed-form") == pytest.approx(0.05, rel=1e-15)
        assert radius_at(i, 0.05, 1.0, "knaus-zwicker") == pytest.approx(0.05, rel=1e-13)


def test_unknown_schedule_is_named():
    with pytest.raises(VmlabError, match="--schedule.*closed-form"):
        radius_at(1, 0.1, 0.75, "linear")
    assert set(SCHEDULES) == {"closed-form", "knaus-zwicker", "constant"}


@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_merging_normalisation_and_eta(beta):
    r, n_light = 0.013, 4096
    prm = make_params(
        1, 5, 10, n_light, 4096, ("s0", "nee", "conn", "lt", "merge"), False, beta, r, 0
    )
    eta = math.pi * r * r * n_light
    assert prm.radius == r
    assert prm.vm_norm == pytest.approx(1.0 / eta, rel=1e-15)
    assert prm.vm_w == pytest.approx(eta**beta, rel=1e-15)
    assert prm.vc_w == pytest.approx(eta**-beta, rel=1e-15)
    off = make_params(1, 5, 10, n_light, 4096, ("s0", "nee", "conn", "lt"), False, beta, r, 0)
    assert off.vm_w == 0.0  # no merging: connections do not count it


@pytest.mark.parametrize("schedule", ["closed-form", "knaus-zwicker"])
def test_renderer_uses_the_radius_of_each_iteration(schedule):
    """Iteration i with a schedule renders exactly what a constant radius r_i renders at iteration
    i."""
    opts = dict(algorithm="bpm", resolution=8, seed=3, max_length=4)
    r = Renderer("cbox-empty-ceiling", radius_factor=0.2, alpha=0.4, schedule=schedule, **opts)
    for i in (1, 7):
        ri = radius_at(i, r.r1, 0.4, schedule)
        assert r.params(i).radius == ri
        fixed = Renderer("cbox-empty-ceiling", radius=ri, schedule="constant", **opts)
        np.testing.assert_array_equal(
            r.render_chunk(i, 1).image(), fixed.render_chunk(i, 1).image()
        )
    assert r.radius(7) < r.radius(1)


def noncentrality(a, b, block=4):
    """(sum of squared per-block z-scores - blocks, p-value of no difference): Welch t-tests
    between batch sets a and b turned into z-scores; the excess over the number of blocks
    estimates sum bias^2 / variance (a chi-square's noncentrality)."""
    from scipy import stats as st
    from stats import block_means

    t, p = st.ttest_ind(block_means(a, block), block_means(b, block), equal_var=False)
    keep = np.isfinite(p)
    z2 = float((st.norm.isf(p[keep] / 2) ** 2).sum())
    return z2 - keep.sum(), st.chi2.sf(z2, keep.sum())


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["bpm", "ppm"])
def test_merging_bias_falls_with_the_iteration(algorithm):
    """r_1 = 0.6 R blurs the box's corners. With alpha = 0.7 the radius of iteration 10^6 is
    0.126 r_1 while iterations 1-48 have 0.56-1 r_1. Both windows are rendered with 32 seeds
    (independent estimates of the same iterations) and compared block by block with bpt:
    the early bias is resolved (p < 1e-10) and its noncentrality, bias^2 / variance at equal
    sample counts, is more than 5 times the late one's (measured: about 15 times)."""
    sc = load_scene("cbox-empty-ceiling")
    ref = batches(sc, "bpt", 16, 24, 64, seed=100, max_length=5)[0]
    early, late = [], []
    for seed in range(32):
        r = Renderer(
            sc,
            algorithm=algorithm,
            resolution=16,
            seed=seed,
            max_length=5,
            radius_factor=0.6,
            alpha=0.7,
            schedule="closed-form",
        )
        early.append(r.render_chunk(1, 48).image())
        late.append(r.render_chunk(10**6, 48).image())
    lam_early, p_early = noncentrality(ref, np.array(early))
    lam_late, _ = noncentrality(ref, np.array(late))
    assert p_early < 1e-10, (lam_early, p_early)
    assert lam_late < lam_early / 5, (lam_early, lam_late)
