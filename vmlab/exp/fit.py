"""Convergence-rate fits of a run folder: reads it, never renders.

For each (scene, method) and each mask ('all' = the whole image), at each checkpoint N over the
R repetitions that finished the whole fit window:

    MSE(N)      = mean over repetitions of the per-repetition MSE (metrics.csv)
    variance(N) = mean over pixels and channels of the sample variance (ddof 1) across repetitions
    bias2(N)    = mean over pixels of (mean image - reference)^2 - variance / R
                  (unbiased for the squared bias against the reference; it includes the reference's
                  own noise floor, and is noisy where it is small: it can come out negative)

and E[MSE] = variance + bias2 exactly. Each of the three is fitted as log y = c + s log N by least
squares over the window (default: the last `fit.octaves` = 4 octaves of checkpoints, N_max / 16
to N_max), and the 95 % confidence interval of s is the percentile interval of s over
`fit.bootstrap` resamplings of the repetitions with replacement. Points with y <= 0 are left out
of a fit.

Variance and bias for a resampling with counts w_r follow from the per-checkpoint Gram matrix
G_rs = mean_p I_r(p) I_s(p), g_r = mean_p I_r(p) Ref(p), c = mean_p Ref(p)^2, so the bootstrap
needs no pass over the pixels.

fit.estimator = "median-of-means" adds a fit of a lighter-tailed MSE statistic (docs/experiments.md,
"Median of means"): the repetitions split into G groups, the MSE at each N the median over groups
of the group's mean per-repetition MSE (Nemirovsky and Yudin 1983; Lugosi and Mendelson 2019).
"""

import math
import os

import numpy as np

from ..engine.params import merges, merging_only
from ..errors import VmlabError
from ..film import read_exr
from . import records, states
from .clock import column as time_column
from .config import load_config
from .measure import read_rows
from .metrics import column, crop, efficiency
from .rundir import checkpoint_array, rerun_hint, state_dir
from .summary import write_summary

ENSEMBLE_COLUMNS = (
    "scene",
    "method",
    "mask",
    "checkpoint",
    "repetitions",
    "iterations",
    "time_s",
    "cpu_s",
    "mse",
    "mse_stderr",
    "rmse",
    "relmse",
    "efficiency",
    "variance",
    "bias2",
    "mse_trim",
    "noise_floor",
    "near_floor",
)


# ----------------------------------------------------------------------------------------------
# the statistics


def loglog_fit(x, y, min_points=2):
    """(slope, intercept) of log y = intercept + slope log x over the points with y > 0."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    ok = (y > 0) & np.isfinite(y)
    if ok.sum() < max(2, min_points):
        return math.nan, math.nan
    s, c = np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)
    return float(s), float(c)


def slopes(x, Y, min_points=2):
    """Least-squares log-log slope of every row of Y (B, K) against x (K), skipping y <= 0."""
    lx = np.log(np.asarray(x, np.float64))[None, :]
    Y = np.asarray(Y, np.float64)
    ok = (Y > 0) & np.isfinite(Y)
    ly = np.where(ok, np.log(np.where(ok, Y, 1.0)), 0.0)
    n = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = (lx * ok).sum(axis=1) / n
        my = (ly * ok).sum(axis=1) / n
        dx = (lx - mx[:, None]) * ok
        sxx = (dx * dx).sum(axis=1)
        s = (dx * (ly - my[:, None])).sum(axis=1) / sxx
    s[(n < max(2, min_points)) | ~(sxx > 0)] = np.nan
    return s


def window_index(x, window=None, octaves=4.0):
    """Indices of the checkpoints in the fit window: [lo, hi] if given, else the last `octaves`
    octaves."""
    x = np.asarray(x, np.float64)
    if window is not None:
        lo, hi = window
    else:
        hi = float(x.max())
        lo = hi / 2.0**octaves
    idx = np.nonzero((x >= lo * (1 - 1e-9)) & (x <= hi * (1 + 1e-9)))[0]
    return idx


def bootstrap_weights(R, B, seed):
    """(B, R) multinomial counts (each row sums to R): resamplings of R repetitions with
    replacement."""
    rng = np.random.default_rng(seed)
    return rng.multinomial(R, np.full(R, 1.0 / R), size=B).astype(np.float64)


def fit_statistic(
    x, stat, R, B=2000, confidence=0.95, seed=0, min_points=2, boot_stat=None, min_reps=2
):
    """Fit log stat(w) against log x: stat(W) maps (n, R) repetition weights to (n, K) values.
    Points <= 0 are left out; with fewer than `min_points` left there is no fit. `boot_stat`
    (default `stat`) is used on the bootstrap resamplings, for statistics that need a correction
    there. Returns dict(slope, intercept, ci, values, points, bootstrap_ok)."""
    ones = np.ones((1, R))
    values = stat(ones)[0]
    s, c = loglog_fit(x, values, min_points)
    out = dict(slope=s, intercept=c, ci=None, values=values, points=int(np.sum(values > 0)))
    if R >= max(2, min_reps) and B > 0 and math.isfinite(s):
        boot = slopes(x, (boot_stat or stat)(bootstrap_weights(R, B, seed)), min_points)
        good = boot[np.isfinite(boot)]
        if len(good) >= max(10, B // 2):
            a = (1 - confidence) / 2
            out["ci"] = [float(np.quantile(good, a)), float(np.quantile(good, 1 - a))]
        out["bootstrap_ok"] = int(len(good))
    return out


def median_of_means(M, groups):
    """Median over `groups` groups of consecutive rows of the row means: M (..., R, K) -> (..., K).
    Groups differ in size by at most one (numpy.array_split)."""
    M = np.asarray(M, np.float64)
    parts = np.array_split(np.arange(M.shape[-2]), groups)
    means = np.stack([M[..., p, :].mean(axis=-2) for p in parts], axis=-2)
    return np.median(means, axis=-2)


def fit_median_of_means(x, M, groups, B=2000, confidence=0.95, seed=0):
    """Log-log fit of the median of means of per-repetition values M (R, K) against x (K), with the
    percentile interval over B resamplings of the repetitions with replacement (each resampling is
    grouped in its drawn order, so its groups are random). Returns dict(slope, intercept, ci,
    values)."""
    M = np.asarray(M, np.float64)
    R = M.shape[0]
    values = median_of_means(M, groups)
    s, c = loglog_fit(x, values)
    out = dict(slope=s, intercept=c, ci=None, values=values, groups=int(groups))
    if B > 0 and math.isfinite(s):
        idx = np.random.default_rng(seed).integers(0, R, size=(B, R))
        boot = slopes(x, median_of_means(M[idx], groups))
        good = boot[np.isfinite(boot)]
        if len(good) >= max(10, B // 2):
            a = (1 - confidence) / 2
            out["ci"] = [float(np.quantile(good, a)), float(np.quantile(good, 1 - a))]
    return out


def local_slopes(x, M, octaves, B=2000, confidence=0.95, seed=0, groups=None):
    """MSE slopes over sliding windows [x_i, x_i 2^octaves] of the checkpoints x (K) of
    per-repetition values M (R, K), each with its bootstrap interval: [dict(lo, hi, centre, slope,
    ci)], with groups: also the median-of-means slope (mom_slope, mom_ci). A window needs two
    checkpoints; windows that would reach past the last checkpoint are left out."""
    x = np.asarray(x, np.float64)
    M = np.asarray(M, np.float64)
    out = []
    for i in range(len(x)):
        hi = x[i] * 2.0**octaves
        if hi > x[-1] * (1 + 1e-9):
            break
        idx = np.nonzero((x >= x[i]) & (x <= hi * (1 + 1e-9)))[0]
        if len(idx) < 2:
            continue
        f = fit_statistic(x[idx], mse_stat(M[:, idx]), M.shape[0], B, confidence, seed)
        w = dict(
            lo=float(x[idx[0]]),
            hi=float(x[idx[-1]]),
            centre=float(np.sqrt(x[idx[0]] * x[idx[-1]])),
            slope=f["slope"],
            ci=f["ci"],
        )
        if groups and M.shape[0] >= 2 * groups:
            fm = fit_median_of_means(x[idx], M[:, idx], groups, B, confidence, seed)
            w.update(mom_slope=fm["slope"], mom_ci=fm["ci"])
        out.append(w)
    return out


def two_rate_model(x, y, slopes):
    """The MSE as a sum of two power laws with given slopes: y ~ a x^s1 + b x^s2, a, b >= 0,
    fitted by non-negative least squares on the relative error. Returns dict(a, b, slopes,
    crossover, residual, local): crossover is the x where the two terms are equal (None if one term
    is 0), residual the rms of log(model / y), local(x) the model's local slope
    d log y / d log x."""
    from scipy.optimize import nnls  # on first use: it takes a second to import

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    ok = (y > 0) & np.isfinite(y)
    x, y = x[ok], y[ok]
    s1, s2 = slopes
    A = np.stack([x**s1 / y, x**s2 / y], axis=1)
    (a, b), _ = nnls(A, np.ones(len(x)))
    a, b = (v if v > 1e-9 * max(a, b) else 0.0 for v in (a, b))  # round-off of a term nnls set to 0
    model = a * x**s1 + b * x**s2
    cross = (a / b) ** (1.0 / (s2 - s1)) if a > 0 and b > 0 and s1 != s2 else None
    return dict(
        a=float(a),
        b=float(b),
        slopes=[float(s1), float(s2)],
        crossover=None if cross is None else float(cross),
        residual=float(np.sqrt(np.mean(np.log(model / y) ** 2))) if np.all(model > 0) else None,
    )


def two_rate_local(model, x):
    """The local slope of a two_rate_model at x: the terms' slopes weighted by their shares."""
    x = np.asarray(x, np.float64)
    (s1, s2), a, b = model["slopes"], model["a"], model["b"]
    t1, t2 = a * x**s1, b * x**s2
    return (s1 * t1 + s2 * t2) / (t1 + t2)


def mse_stat(M):
    """stat() for the mean over repetitions of per-repetition values M (R, K)."""
    M = np.asarray(M, np.float64)
    R = M.shape[0]
    return lambda W: W @ M / R


class Gram:
    """Per-checkpoint G (K, R, R), g (K, R), c (K) of R repetition images against a reference."""

    def __init__(self, G, g, c):
        self.G, self.g, self.c = np.asarray(G), np.asarray(g), np.asarray(c)
        self.R = self.G.shape[1]

    @classmethod
    def from_images(cls, images, reference):
        """images (K, R, ...) and reference (...) -> Gram."""
        I = np.asarray(images, np.float64)
        K, R = I.shape[:2]
        I = I.reshape(K, R, -1)
        ref = np.asarray(reference, np.float64).reshape(-1)
        P = I.shape[2]
        return cls(np.einsum("krp,ksp->krs", I, I) / P, I @ ref / P, np.full(K, ref @ ref / P))

    def _quad(self, W):
        return np.einsum("br,krs,bs->bk", W, self.G, W)

    def variance(self, W):
        R = self.R
        diag = np.einsum("krr->kr", self.G)
        return (W @ diag.T - self._quad(W) / R) / (R - 1)

    def bias2(self, W):
        R = self.R
        mean_sq = self._quad(W) / R**2 - 2.0 / R * (W @ self.g.T) + self.c[None, :]
        return mean_sq - self.variance(W) / R

    def bias2_bootstrap(self, W):
        """bias2 on a bootstrap resampling, corrected so that its bootstrap mean is the estimate.

        A resampling with replacement has E*[variance*] = (R - 1) / R * variance and
        E*[mean (Ibar* - Ref)^2] = mean (Ibar - Ref)^2 + (R - 1) / R * variance / R, so subtracting
        variance* (2R - 1) / (R (R - 1)) gives E*[bias2*] = bias2. (Plain `bias2` is biased up by
        variance / R under resampling, which shifts percentile intervals off the estimate when the
        squared bias is small.)"""
        R = self.R
        mean_sq = self._quad(W) / R**2 - 2.0 / R * (W @ self.g.T) + self.c[None, :]
        return mean_sq - self.variance(W) * (2 * R - 1) / (R * (R - 1))

    def mse(self, W):
        diag = np.einsum("krr->kr", self.G)
        per_rep = diag - 2 * self.g + self.c[:, None]  # (K, R)
        return W @ per_rep.T / self.R


def trimmed_mse(images, reference, trim):
    """Per-image MSE after dropping the fraction `trim` of pixels with the largest squared error
    (mean over RGB): images (..., H, W, 3) -> (...). Shows how much of the MSE is fireflies."""
    err = np.mean(
        (np.asarray(images, np.float64) - np.asarray(reference, np.float64)) ** 2, axis=-1
    )
    err = err.reshape(err.shape[:-2] + (-1,))
    P = err.shape[-1]
    keep = P - int(math.ceil(trim * P)) if trim > 0 else P
    keep = max(1, keep)
    part = np.partition(err, keep - 1, axis=-1)[..., :keep] if keep < P else err
    return part.mean(axis=-1)


def theory(method_settings):
    """Theoretical asymptotic slopes (Knaus and Zwicker 2011) for progressive-radius methods."""
    s = method_settings
    a = s.get("alpha")
    only = merging_only(s["algorithm"], s.get("techniques"))
    if not merges(s["algorithm"], s.get("techniques")):
        return dict(
            theory_slope=-1.0,
            theory_variance_slope=-1.0,
            theory_bias2_slope=None,
            theory_note="unbiased: MSE = variance ~ 1/N",
        )
    if s.get("schedule") == "constant":
        return dict(
            theory_slope=None,
            theory_note="constant radius: variance ~ 1/N but the bias does not "
            "vanish, so the MSE levels off",
        )
    kz = dict(theory_variance_slope=-a, theory_bias2_slope=-2 * (1 - a))
    if only:
        return dict(
            theory_slope=-min(a, 2 * (1 - a)),
            theory_note="-min(alpha, 2(1-alpha)), Knaus and Zwicker 2011",
            **kz,
        )
    return dict(
        theory_slope=None,
        theory_slope_merging=-min(a, 2 * (1 - a)),
        theory_note="paths reachable by connections converge at -1, paths reachable only by "
        "merging at -min(alpha, 2(1-alpha))",
        **kz,
    )


# ----------------------------------------------------------------------------------------------
# a run folder


def _image_loader(run_dir, scene, method, kind):
    """load(v, rep) -> float32 image of a finished checkpoint, or None; memoized."""

    memo, saved = {}, {}

    def load(v, rep):
        if (v, rep) not in memo:
            sd = state_dir(run_dir, scene, method, rep)
            name = os.path.basename(checkpoint_array(run_dir, scene, method, rep, kind, v))
            if rep not in saved:
                saved[rep] = states.read_state(os.path.join(sd, "state.json"))
            ok = saved[rep] is not None and os.path.isfile(os.path.join(sd, name))
            memo[(v, rep)] = states.load_npy(sd, name, saved[rep]) if ok else None
        return memo[(v, rep)]

    return load


def crop_stack(images, rect):
    """Crop (..., H, W, 3) images to rect."""
    if rect is None:
        return images
    x0, y0, x1, y1 = rect
    return images[..., y0:y1, x0:x1, :]


def _mean_or_none(vals):
    """Mean of the values, None if any is missing (a run begun before CPU time was recorded)."""
    if not vals or any(v is None or v == "" for v in vals):
        return None
    return float(np.mean(vals))


def _local(fitc, method, by_rep, x_all, mname):
    """Local slopes over every checkpoint (fit.local_octaves), from the repetitions that finished
    all of them; for a method that merges and connects (VCM) also the two-rate model: the MSE as a
    part converging at -1 (paths connections reach) plus a part at -alpha (paths only merging
    reaches; the variance rate, which leads while the squared bias -2(1 - alpha) is below it)."""
    reps = sorted(rep for rep, d in by_rep.items() if all(v in d for v in x_all))
    if len(reps) < 2 or len(x_all) < 2:
        return {}
    M = np.array(
        [[by_rep[rep][v][column("mse", mname)] for v in x_all] for rep in reps], np.float64
    )
    groups = fitc.groups if fitc.estimator == "median-of-means" else None
    out = dict(
        local=local_slopes(
            x_all, M, fitc.local_octaves, fitc.bootstrap, fitc.confidence, fitc.seed, groups
        ),
        local_octaves=fitc.local_octaves,
        local_repetitions=len(reps),
    )
    a = method.settings.get("alpha")
    if (
        method.uses_merging
        and not method.merging_only
        and a is not None
        and a < 1
        and method.settings.get("schedule") != "constant"
    ):
        out["two_rate"] = two_rate_model(x_all, M.mean(axis=0), (-1.0, -float(a)))
    return out


def _fit_method(run_dir, cfg, scene, method, mrows, reference, floors, window):
    """(fit record, ensemble rows, warnings) of one (scene, method)."""
    fitc = cfg.fit
    masks = [("all", None)] + [(m.name, m.rect) for m in cfg.masks_for(scene.key)]
    x_all = sorted({r["checkpoint"] for r in mrows})
    by_rep = {}
    for r in mrows:
        by_rep.setdefault(r["repetition"], {})[r["checkpoint"]] = r
    widx = window_index(x_all, window, fitc.octaves)
    if len(widx) < 2:
        widx = np.arange(len(x_all))
    xs = [x_all[i] for i in widx]
    reps = sorted(rep for rep, d in by_rep.items() if all(v in d for v in xs))
    load = _image_loader(run_dir, scene.key, method.name, method.checkpoints.kind)
    rec = dict(
        scene=scene.key,
        method=method.name,
        label=method.label,
        algorithm=method.algorithm,
        alpha=method.settings.get("alpha"),
        radius_factor=method.settings.get("radius_factor"),
        settings=method.render_kwargs(),
        x=method.checkpoints.kind,
        window=[xs[0], xs[-1]] if len(xs) >= 2 else None,
        points=len(xs),
        repetitions=len(reps),
        time_basis=cfg.time_basis,
    )
    rec.update(theory(method.settings))
    warnings, ensemble = [], []

    # per-checkpoint ensemble statistics over every repetition that finished that checkpoint
    for v in x_all:
        have = sorted(rep for rep in by_rep if v in by_rep[rep])
        imgs = None
        if reference is not None and len(have) >= 2:
            got = [load(v, rep) for rep in have]
            if all(g is not None for g in got):
                imgs = np.asarray(got)[None]  # (1, R, H, W, 3)
        for mname, rect in masks:
            vals = np.array([by_rep[rep][v][column("mse", mname)] for rep in have], np.float64)
            rel = np.array([by_rep[rep][v][column("relmse", mname)] for rep in have], np.float64)
            floor = floors.get(mname)
            e = dict(
                scene=scene.key,
                method=method.name,
                mask=mname,
                checkpoint=v,
                repetitions=len(have),
                iterations=float(np.mean([by_rep[rep][v]["iterations"] for rep in have])),
                time_s=float(np.mean([by_rep[rep][v]["time_s"] for rep in have])),
                cpu_s=_mean_or_none([by_rep[rep][v].get("cpu_s") for rep in have]),
                mse=float(vals.mean()),
                rmse=float(math.sqrt(vals.mean())),
                relmse=float(rel.mean()),
                mse_stderr=float(vals.std(ddof=1) / math.sqrt(len(vals)))
                if len(vals) > 1
                else None,
                noise_floor=floor,
                near_floor=int(bool(floor and vals.mean() < cfg.floor_factor * floor)),
            )
            # of the mean error at the mean time, on the config's clock
            e["efficiency"] = efficiency(e["mse"], e[time_column(cfg.time_basis)])
            if imgs is not None:
                g = Gram.from_images(crop_stack(imgs, rect), crop(reference, rect))
                W = np.ones((1, len(have)))
                e["variance"] = float(g.variance(W)[0, 0])
                e["bias2"] = float(g.bias2(W)[0, 0])
                if cfg.trim > 0:
                    e["mse_trim"] = float(
                        np.mean(
                            trimmed_mse(crop_stack(imgs, rect), crop(reference, rect), cfg.trim)
                        )
                    )
            ensemble.append(e)

    if len(xs) < 2 or not reps:
        rec["warnings"] = ["fewer than two checkpoints finished by the same repetitions: no fit"]
        return rec, ensemble, warnings

    window_imgs = None
    if reference is not None and len(reps) >= 2:
        got = [[load(v, rep) for rep in reps] for v in xs]
        if all(g is not None for row in got for g in row):
            window_imgs = np.asarray(got)  # (K, R, H, W, 3)
    per_mask = {}
    for mname, rect in masks:
        M = np.array(
            [[by_rep[rep][v][column("mse", mname)] for v in xs] for rep in reps], np.float64
        )
        floor = floors.get(mname)
        f = fit_statistic(xs, mse_stat(M), len(reps), fitc.bootstrap, fitc.confidence, fitc.seed)
        near = [v for v, y in zip(xs, f["values"]) if floor and y < cfg.floor_factor * floor]
        res = {}
        if fitc.exclude_near_floor and near:
            use = np.array([v not in near for v in xs])
            if use.sum() >= 2:
                xs_u = [v for v, u in zip(xs, use) if u]
                f = fit_statistic(
                    xs_u, mse_stat(M[:, use]), len(reps), fitc.bootstrap, fitc.confidence, fitc.seed
                )
                res["excluded_near_floor"] = near
        res.update(slope=f["slope"], intercept=f["intercept"], ci=f["ci"])
        if fitc.estimator == "median-of-means" and len(reps) >= 2 * fitc.groups:
            use = [v in res.get("excluded_near_floor", ()) for v in xs]
            keep = ~np.array(use, bool)
            fm = fit_median_of_means(
                [v for v, k in zip(xs, keep) if k],
                M[:, keep],
                fitc.groups,
                fitc.bootstrap,
                fitc.confidence,
                fitc.seed,
            )
            res.update(
                mom_slope=fm["slope"],
                mom_intercept=fm["intercept"],
                mom_ci=fm["ci"],
                mom_groups=fm["groups"],
            )
        elif fitc.estimator == "median-of-means":
            res.setdefault("warnings", []).append(
                f"median of means: {len(reps)} repetitions finished the window, fewer than two "
                f"per group ({fitc.groups} groups): no median-of-means fit"
            )
        res.update(
            variance_slope=None,
            variance_intercept=None,
            variance_ci=None,
            bias2_slope=None,
            bias2_intercept=None,
            bias2_ci=None,
        )
        if window_imgs is not None and cfg.trim > 0:
            T = trimmed_mse(
                crop_stack(window_imgs, rect), crop(reference, rect), cfg.trim
            ).T  # (R, K)
            ft = fit_statistic(
                xs, mse_stat(T), len(reps), fitc.bootstrap, fitc.confidence, fitc.seed
            )
            res.update(trim=cfg.trim, trimmed_slope=ft["slope"], trimmed_ci=ft["ci"])
        if window_imgs is not None:
            gram = Gram.from_images(crop_stack(window_imgs, rect), crop(reference, rect))
            # resamplings of two repetitions are too few to say anything about a spread across them
            fv = fit_statistic(
                xs, gram.variance, len(reps), fitc.bootstrap, fitc.confidence, fitc.seed, min_reps=3
            )
            fb = fit_statistic(
                xs,
                gram.bias2,
                len(reps),
                fitc.bootstrap,
                fitc.confidence,
                fitc.seed,
                min_points=min(3, len(xs)),
                boot_stat=gram.bias2_bootstrap,
                min_reps=3,
            )
            res.update(
                variance_slope=fv["slope"],
                variance_intercept=fv["intercept"],
                variance_ci=fv["ci"],
                bias2_slope=fb["slope"],
                bias2_intercept=fb["intercept"],
                bias2_ci=fb["ci"],
            )
            nonpos = [v for v, y in zip(xs, fb["values"]) if not y > 0]
            if nonpos:
                res.setdefault("warnings", []).append(
                    "bias^2 estimate <= 0 (below its own noise) at "
                    f"{', '.join(map(str, nonpos))}: left out of "
                    "the bias2 fit"
                    + ("" if math.isfinite(fb["slope"]) else "; too few points left: no bias2 fit")
                )
            res["bias2_points"] = fb["points"]
            if (
                math.isfinite(fb["slope"])
                and fb["ci"] is None
                and len(reps) >= 3
                and fitc.bootstrap > 0
            ):
                res.setdefault("warnings", []).append(
                    "bias^2 is within its own noise: only "
                    f"{fb.get('bootstrap_ok', 0)} of {fitc.bootstrap} "
                    "resamplings of the repetitions give a bias2 fit, so its slope is not resolved "
                    "(no interval)"
                )
            bnear = [
                v for v, y in zip(xs, fb["values"]) if floor and 0 < y < cfg.floor_factor * floor
            ]
            if bnear:
                res.setdefault("warnings", []).append(
                    f"bias^2 within {cfg.floor_factor:g}x of the reference noise floor at "
                    f"{', '.join(map(str, bnear))}: it measures the reference there"
                )
        elif len(reps) < 2:
            res.setdefault("warnings", []).append(
                "one repetition: no variance, bias^2 or confidence interval"
            )
        res.update(noise_floor=floor, near_floor=near)
        if near:
            msg = (
                f"{scene.key} {method.name} {mname}: MSE within {cfg.floor_factor:g}x of the "
                f"reference noise floor {floor:.3g} at {method.checkpoints.kind} "
                f"{', '.join(map(str, near))}"
            )
            res.setdefault("warnings", []).append(msg)
            warnings.append(msg)
        if floor is None:
            res.setdefault("warnings", []).append("reference noise floor unknown")
        if fitc.local_octaves:
            res.update(_local(fitc, method, by_rep, x_all, mname))
        per_mask[mname] = res
    rec.update(per_mask.pop("all"))
    if per_mask:
        rec["masks"] = per_mask
    return rec, ensemble, warnings


def fit_run(run_dir, window=None, log=print, write=True):
    """Fit every (scene, method) of a run folder; writes ensemble.csv, fits.json and summary.md.
    Returns the list of fit records (the content of fits.json)."""
    run_dir = os.path.abspath(run_dir)
    cfg_path = os.path.join(run_dir, "config.resolved.toml")
    if not os.path.isfile(cfg_path):
        raise VmlabError(f"{run_dir}: not a run folder (no config.resolved.toml)")
    cfg = load_config(cfg_path, check_files=False)
    rows = read_rows(run_dir, cfg, log, write)
    if not rows:
        raise VmlabError(f"{run_dir}: metrics.csv holds no finished checkpoints yet")
    for r in rows:  # names that look like numbers come back from the CSV as numbers
        r["scene"], r["method"] = str(r["scene"]), str(r["method"])
    try:
        ref_info = records.read_json(os.path.join(run_dir, "references.json"), default={})
    except VmlabError as e:
        raise VmlabError(f"{e}; {rerun_hint(run_dir)}") from None
    window = window if window is not None else cfg.fit.window
    ensemble, fits, warnings = [], [], []
    for scene in cfg.scenes:
        info = ref_info.get(scene.key, {})
        ref_path = os.path.join(
            run_dir, info.get("file", os.path.join("references", f"{scene.key}.exr"))
        )
        try:
            reference = read_exr(ref_path)[0] if os.path.isfile(ref_path) else None
        except VmlabError as e:
            raise VmlabError(f"{e}; {rerun_hint(run_dir)}") from None
        floors = info.get("noise_floor", {})
        for method in cfg.methods:
            mrows = [r for r in rows if r["scene"] == scene.key and r["method"] == method.name]
            if not mrows:
                continue
            rec, ens, warn = _fit_method(
                run_dir, cfg, scene, method, mrows, reference, floors, window
            )
            fits.append(rec)
            ensemble += ens
            warnings += warn
    if write:
        records.write_csv(os.path.join(run_dir, "ensemble.csv"), ensemble, list(ENSEMBLE_COLUMNS))
        records.write_json(os.path.join(run_dir, "fits.json"), fits)
        write_summary(run_dir, cfg, fits, ensemble, ref_info)
    for w in warnings:
        log(f"vmlab: warning: {w}")
    return fits
