"""Convergence-rate fits on synthetic data with known slopes, and their bootstrap intervals."""

import numpy as np
import pytest

from vmlab.exp.fit import (
    Gram,
    bootstrap_weights,
    fit_statistic,
    loglog_fit,
    mse_stat,
    slopes,
    theory,
    window_index,
)


def test_loglog_fit_exact_power_law():
    x = 2.0 ** np.arange(4, 12)
    s, c = loglog_fit(x, 3.0 * x**-0.7)
    assert s == pytest.approx(-0.7) and c == pytest.approx(np.log(3.0))
    y = 3.0 * x**-0.7
    y[2] = -1.0  # non-positive points are left out
    assert loglog_fit(x, y)[0] == pytest.approx(-0.7)
    assert np.isnan(loglog_fit([1, 2], [1.0, 0.0])[0])


def test_vectorized_slopes_match_polyfit():
    rng = np.random.default_rng(1)
    x = 2.0 ** np.arange(6)
    Y = np.exp(rng.normal(size=(50, 6)))
    Y[3, 2] = 0.0
    s = slopes(x, Y)
    for i in (0, 3, 17):
        ok = Y[i] > 0
        assert s[i] == pytest.approx(np.polyfit(np.log(x[ok]), np.log(Y[i, ok]), 1)[0])


def test_window_is_last_four_octaves_by_default():
    x = [16, 32, 64, 128, 256, 512, 1024, 2048]
    assert [x[i] for i in window_index(x)] == [128, 256, 512, 1024, 2048]
    assert [x[i] for i in window_index(x, octaves=3)] == [256, 512, 1024, 2048]
    assert [x[i] for i in window_index(x, window=(32, 128))] == [32, 64, 128]


def test_bootstrap_weights_are_resamplings():
    W = bootstrap_weights(5, 100, seed=3)
    assert W.shape == (100, 5) and np.all(W.sum(axis=1) == 5) and np.all(W >= 0)
    assert np.array_equal(W, bootstrap_weights(5, 100, seed=3))


def synthetic_mse(slope, R, x, rng, spread=0.3):
    """Per-repetition MSE curves A N^s with multiplicative repetition noise (mean 1)."""
    noise = rng.lognormal(-(spread**2) / 2, spread, size=(R, len(x)))
    return 0.5 * np.asarray(x, float)[None, :] ** slope * noise


@pytest.mark.parametrize("true", [-1.0, -2.0 / 3.0, -0.4])
def test_fit_recovers_known_slope(true):
    rng = np.random.default_rng(7)
    x = 2.0 ** np.arange(4, 12)
    M = synthetic_mse(true, 16, x, rng)
    f = fit_statistic(x, mse_stat(M), 16, B=1000, seed=1)
    assert f["slope"] == pytest.approx(true, abs=0.05)
    lo, hi = f["ci"]
    assert lo < f["slope"] < hi and lo <= true <= hi
    assert hi - lo < 0.2


def test_confidence_interval_coverage():
    """Over many synthetic experiments, the 95 % interval holds the true slope about 95 % of the
    time."""
    rng = np.random.default_rng(11)
    x = 2.0 ** np.arange(7, 12)
    true, trials, hits = -0.8, 200, 0
    for t in range(trials):
        M = synthetic_mse(true, 12, x, rng)
        lo, hi = fit_statistic(x, mse_stat(M), 12, B=400, seed=t)["ci"]
        hits += lo <= true <= hi
    assert 0.85 <= hits / trials <= 1.0


def test_one_repetition_has_no_interval():
    x = [1, 2, 4, 8]
    f = fit_statistic(x, mse_stat(np.array([[1.0, 0.5, 0.25, 0.125]])), 1)
    assert f["slope"] == pytest.approx(-1.0) and f["ci"] is None


def test_gram_matches_direct_statistics():
    rng = np.random.default_rng(5)
    K, R = 3, 6
    ref = rng.random((4, 5, 3))
    images = ref[None, None] + 0.1 * rng.normal(size=(K, R, 4, 5, 3)) + 0.05
    g = Gram.from_images(images, ref)
    W = np.ones((1, R))
    var = g.variance(W)[0]
    bias2 = g.bias2(W)[0]
    mse = g.mse(W)[0]
    for k in range(K):
        I = images[k]
        assert var[k] == pytest.approx(np.mean(np.var(I, axis=0, ddof=1)))
        assert bias2[k] == pytest.approx(np.mean((I.mean(axis=0) - ref) ** 2) - var[k] / R)
        assert mse[k] == pytest.approx(np.mean((I - ref) ** 2))
        assert mse[k] == pytest.approx(var[k] + bias2[k])  # E[MSE] = variance + bias^2, exactly
    # a resampling with counts w is the same as the statistics of the repeated images
    w = np.array([[2.0, 0, 1, 0, 3, 0]])
    idx = np.repeat(np.arange(R), w[0].astype(int))
    assert g.variance(w)[0, 1] == pytest.approx(np.mean(np.var(images[1, idx], axis=0, ddof=1)))
    assert g.bias2(w)[0, 1] == pytest.approx(
        np.mean((images[1, idx].mean(axis=0) - ref) ** 2)
        - np.mean(np.var(images[1, idx], axis=0, ddof=1)) / R
    )


def test_variance_and_bias_slopes_of_a_known_model():
    """Images with variance s^2 N^-0.5 and bias b N^-0.5 (bias^2 ~ N^-1)."""
    rng = np.random.default_rng(2)
    x = 2.0 ** np.arange(4, 11)
    R = 24
    ref = np.zeros((8, 8, 3))
    images = np.stack(
        [0.5 * xi**-0.5 + 0.1 * xi**-0.25 * rng.normal(size=(R, 8, 8, 3)) for xi in x]
    )
    g = Gram.from_images(images, ref)
    fv = fit_statistic(x, g.variance, R, B=500)
    fb = fit_statistic(x, g.bias2, R, B=500)
    assert fv["slope"] == pytest.approx(-0.5, abs=0.05)
    assert fb["slope"] == pytest.approx(-1.0, abs=0.1)
    assert fv["ci"][0] <= -0.5 <= fv["ci"][1]


def test_theory_slopes():
    t = theory(dict(algorithm="ppm", alpha=2 / 3, schedule="closed-form", techniques=None))
    assert t["theory_slope"] == pytest.approx(-2 / 3)
    t = theory(dict(algorithm="bpm", alpha=0.9, schedule="closed-form", techniques=None))
    assert t["theory_slope"] == pytest.approx(-0.2) and t["theory_variance_slope"] == -0.9
    assert t["theory_bias2_slope"] == pytest.approx(-0.2)
    assert theory(dict(algorithm="ppm", alpha=0.3, schedule="knaus-zwicker", techniques=None))[
        "theory_slope"
    ] == pytest.approx(-0.3)
    assert (
        theory(dict(algorithm="ppm", alpha=0.5, schedule="constant", techniques=None))[
            "theory_slope"
        ]
        is None
    )
    assert (
        theory(dict(algorithm="bpt", alpha=0.75, schedule="closed-form", techniques=None))[
            "theory_slope"
        ]
        == -1.0
    )
    t = theory(dict(algorithm="vcm", alpha=0.75, schedule="closed-form", techniques=None))
    assert t["theory_slope"] is None and t["theory_slope_merging"] == pytest.approx(-0.5)
    t = theory(dict(algorithm="vcm", alpha=0.75, schedule="closed-form", techniques=("merge",)))
    assert t["theory_slope"] == pytest.approx(-0.5)


def test_trimmed_mse_drops_the_worst_pixels():
    from vmlab.exp.fit import trimmed_mse

    ref = np.zeros((10, 10, 3))
    img = np.full((10, 10, 3), 0.1)
    img[3, 4] = 100.0  # one firefly in 100 pixels
    assert trimmed_mse(img, ref, 0.01) == pytest.approx(0.01)
    assert trimmed_mse(img, ref, 0.0) == pytest.approx((99 * 0.01 + 1e4) / 100)
    both = trimmed_mse(np.stack([img, img * 2]), ref, 0.01)
    assert both == pytest.approx([0.01, 0.04])


def test_bootstrap_bias2_is_centred_on_the_estimate():
    """Under resampling, plain bias2 drifts up by variance / R; the corrected one does not."""
    rng = np.random.default_rng(9)
    R = 6
    ref = np.zeros((6, 6, 3))
    images = 0.01 + 0.3 * rng.normal(size=(1, R, 6, 6, 3))  # tiny bias, large variance
    g = Gram.from_images(images, ref)
    W = bootstrap_weights(R, 20000, seed=1)
    est = g.bias2(np.ones((1, R)))[0, 0]
    var = g.variance(np.ones((1, R)))[0, 0]
    assert np.mean(g.bias2_bootstrap(W)) == pytest.approx(est, abs=0.05 * var / R)
    assert np.mean(g.bias2(W)) - est == pytest.approx(var / R, rel=0.1)


def test_median_of_means_groups_in_order():
    from vmlab.exp.fit import median_of_means

    M = np.array(
        [
            [1.0, 10.0],
            [3.0, 10.0],
            [5.0, 10.0],
            [7.0, 10.0],
            [100.0, 10.0],
            [200.0, 10.0],
            [9.0, 1.0],
        ]
    )
    # groups of 3, 2, 2 rows (array_split): means [3, 10], [53.5, 10], [104.5, 5.5]
    # -> medians 53.5, 10
    assert median_of_means(M, 3) == pytest.approx([53.5, 10.0])
    assert median_of_means(M, 1) == pytest.approx(M.mean(axis=0))
    # on a stack of resamplings (B, R, K) it works row by row
    stack = np.stack([M, 2 * M])
    assert np.allclose(median_of_means(stack, 3), [[53.5, 10.0], [107.0, 20.0]])


def test_median_of_means_slope_is_consistent_and_tighter_under_heavy_tails():
    """Per-repetition MSE = c N^s times a heavy-tailed factor (Pareto, tail index 1.2: a finite
    mean, no variance) whose law does not depend on N: the slope of the median of means is the true
    one, and its interval is narrower than the mean's, which the rare huge factors set."""
    from vmlab.exp.fit import fit_median_of_means

    x = 2.0 ** np.arange(7, 12)
    true = -1.0
    widths, hits = [], 0
    for t in range(20):
        rng = np.random.default_rng(100 + t)
        M = 0.3 * x[None, :] ** true * (1.0 + rng.pareto(1.2, size=(64, len(x))))
        mean = fit_statistic(x, mse_stat(M), 64, B=400, seed=t)
        mom = fit_median_of_means(x, M, 8, B=400, seed=t)
        assert mom["groups"] == 8 and np.all(mom["values"] < M.mean(axis=0) * 1.5)
        widths.append((mom["ci"][1] - mom["ci"][0], mean["ci"][1] - mean["ci"][0]))
        hits += mom["ci"][0] <= true <= mom["ci"][1]
        assert mom["slope"] == pytest.approx(true, abs=0.25)
    w = np.array(widths)
    assert np.median(w[:, 0]) < 0.8 * np.median(w[:, 1])
    assert hits >= 15


def test_local_slopes_follow_a_sum_of_two_power_laws():
    """MSE = a/N + b/N^0.75 (VCM inside a mask with connection and merging-only paths): the local
    slope over two-octave windows goes from about -1 to about -0.75, through the crossover
    a/N = b/N^0.75."""
    from vmlab.exp.fit import local_slopes, two_rate_local, two_rate_model

    x = 2.0 ** np.arange(0, 19)
    a, b = 4.0, 0.5  # crossover at (a / b)^4 = 4096
    y = a / x + b * x**-0.75
    rng = np.random.default_rng(3)
    M = y[None, :] * rng.lognormal(0.0, 0.03, size=(16, len(x)))
    loc = local_slopes(x, M, 2, B=200)
    assert [w["lo"] for w in loc] == list(x[:-2]) and all(w["hi"] == 4 * w["lo"] for w in loc)
    s = np.array([w["slope"] for w in loc])
    assert s[0] < -0.93 and s[-1] > -0.85  # from the -1 part toward the -0.75 part
    assert all(w["ci"][0] < w["slope"] < w["ci"][1] for w in loc)
    m = two_rate_model(x, y, (-1.0, -0.75))
    assert m["a"] == pytest.approx(a, rel=1e-6) and m["b"] == pytest.approx(b, rel=1e-6)
    assert m["crossover"] == pytest.approx((a / b) ** 4, rel=1e-6) and m["residual"] < 1e-9
    centre = np.array([w["centre"] for w in loc])
    want = two_rate_local(m, centre)
    assert np.max(np.abs(s - want)) < 0.05  # local fits match the model's local slope
    assert two_rate_local(m, m["crossover"]) == pytest.approx(
        -0.875
    )  # equal shares: the mean slope


def test_two_rate_model_keeps_its_terms_non_negative():
    from vmlab.exp.fit import two_rate_model

    x = 2.0 ** np.arange(0, 10)
    m = two_rate_model(x, 3.0 * x**-0.75, (-1.0, -0.75))  # no -1 part at all
    assert m["a"] == pytest.approx(0.0, abs=1e-9) and m["b"] == pytest.approx(3.0, rel=1e-6)
    assert m["crossover"] is None
