"""Plots of a run folder (matplotlib, Agg; every plot as PNG and PDF, or plots.formats):

    error-N-SCENE          log-log MSE against N per method, one panel per mask, fitted lines over
                           the fit window, dashed reference slopes -1 and -2/3, the reference's
                           noise floor
    error-time-SCENE       the same against render time (fitted lines over the same window)
    efficiency-SCENE       relative efficiency 1 / (MSE x time) against render time
                           (render time on the config's time_basis, CPU or wall seconds, named on
                           the axes)
    variance-bias-SCENE    variance (solid) and squared bias (dashed) against N
    slope-alpha            measured MSE, variance and bias^2 slopes against alpha, with the theory
                           -min(alpha, 2(1 - alpha)), -alpha and -2(1 - alpha) (when alpha is swept)
    local-slope-SCENE      MSE slope over sliding windows of fit.local_octaves against N, with the
                           rates -1 and -alpha and VCM's two-rate model (when fit.local_octaves is
                           set)
    sweep-PARAM-SCENE      final MSE and slope against any other swept numeric setting
    insets-SCENE           reference, each method at its last checkpoint (repetition 0), an inset
                           and the per-pixel error, like Figure 1 of Georgiev et al. 2012

Reads only the run folder (metrics.csv, ensemble.csv, fits.json, images/, references/).
"""

import io
import math
import os

import numpy as np

from ..durable import write_bytes
from ..errors import VmlabError
from ..film import read_exr, to_srgb8
from . import records, states
from .clock import column as time_column
from .clock import label as time_label
from .config import load_config
from .fit import fit_run, loglog_fit, two_rate_local
from .rundir import checkpoint_image, ckpt_tag, reference_image, rerun_hint, state_dir

SWEEP_PARAMS = ("alpha", "radius_factor", "radius", "mis_beta", "light_paths", "max_length")


def _plt():
    # matplotlib on first use: it takes seconds to import, and the Agg backend must be chosen
    # before pyplot loads
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, plot_dir, name, formats, written, tight=False):
    try:
        for fmt in formats:
            path = os.path.join(plot_dir, f"{name}.{fmt}")
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=120, bbox_inches="tight" if tight else None)
            write_bytes(path, buf.getvalue())
            written.append(path)
    finally:
        _plt().close(fig)


def _colors(cfg):
    import matplotlib  # on first use, as in _plt

    cmap = matplotlib.colormaps["tab10"]
    return {m.name: cmap(i % 10) for i, m in enumerate(cfg.methods)}


def _ref_slopes(ax, xs, ys):
    """Dashed lines of slope -1 and -2/3 through the top-left of the data."""
    xs = [x for x in xs if x > 0]
    ys = [y for y in ys if y and y > 0]
    if not xs or not ys:
        return
    x0, x1 = min(xs), max(xs)
    y0 = max(ys)
    xx = np.array([x0, x1])
    for s, ls in ((-1.0, "--"), (-2.0 / 3.0, (0, (5, 2, 1, 2)))):
        ax.plot(
            xx,
            y0 * (xx / x0) ** s,
            color="0.45",
            lw=1.0,
            ls=ls,
            zorder=1,
            label=f"slope {'-1' if s == -1 else '-2/3'}",
        )


def _grid(n):
    cols = min(n, 3)
    return (n + cols - 1) // cols, cols


def _mask_panels(plt, cfg, scene):
    """(figure, axes, mask names): one log-log panel per mask of the scene ("all" first), three a
    row."""
    masks = _mask_names(cfg, scene)
    rows, cols = _grid(len(masks))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.2 * rows), squeeze=False)
    return fig, axes, masks


def _mask_names(cfg, scene):
    return ["all"] + [m.name for m in cfg.masks_for(scene)]


def _ens(ensemble, scene, method, mask):
    es = [
        e for e in ensemble if e["scene"] == scene and e["method"] == method and e["mask"] == mask
    ]
    return sorted(es, key=lambda e: e["checkpoint"])


def _fit_of(fits, scene, method, mask):
    for rec in fits:
        if rec["scene"] == scene and rec["method"] == method:
            return rec if mask == "all" else rec.get("masks", {}).get(mask)
    return None


def _rec(fits, scene, method):
    return next((r for r in fits if r["scene"] == scene and r["method"] == method), None)


def plot_error_curves(cfg, ensemble, fits, plot_dir, written, against="N"):
    plt = _plt()
    colors = _colors(cfg)
    tcol, tlabel = time_column(cfg.time_basis), f"render {time_label(cfg.time_basis)} (s)"
    for scene in cfg.scenes:
        fig, axes, masks = _mask_panels(plt, cfg, scene.key)
        for ax, mname in zip(axes.flat, masks):
            allx, ally = [], []
            floor = None
            for m in cfg.methods:
                es = _ens(ensemble, scene.key, m.name, mname)
                if not es:
                    continue
                es = [e for e in es if against == "N" or e.get(tcol) is not None]
                if not es:
                    continue
                x = np.array([e["checkpoint"] if against == "N" else e[tcol] for e in es], float)
                y = np.array([e["mse"] for e in es], float)
                err = np.array([e["mse_stderr"] or 0.0 for e in es], float)
                floor = es[0].get("noise_floor") or floor
                ax.errorbar(
                    x,
                    y,
                    yerr=err,
                    color=colors[m.name],
                    marker="o",
                    ms=3,
                    lw=1.2,
                    capsize=2,
                    label=m.label,
                )
                allx += list(x)
                ally += list(y)
                f = _fit_of(fits, scene.key, m.name, mname)
                rec = _rec(fits, scene.key, m.name)
                if (
                    f
                    and rec
                    and rec.get("window")
                    and f.get("slope") is not None
                    and math.isfinite(f["slope"])
                ):
                    lo, hi = rec["window"]
                    sel = [
                        (xi, yi, e) for xi, yi, e in zip(x, y, es) if lo <= e["checkpoint"] <= hi
                    ]
                    if against == "N":
                        xx = np.array([lo, hi], float)
                        ax.plot(
                            xx,
                            math.exp(f["intercept"]) * xx ** f["slope"],
                            color=colors[m.name],
                            lw=2.2,
                            alpha=0.45,
                        )
                        ax.annotate(
                            f"{f['slope']:+.2f}",
                            (hi, math.exp(f["intercept"]) * hi ** f["slope"]),
                            color=colors[m.name],
                            fontsize=8,
                            xytext=(3, 0),
                            textcoords="offset points",
                        )
                    elif len(sel) >= 2:
                        sx = np.array([s[0] for s in sel])
                        s, c = loglog_fit(sx, [s[1] for s in sel])
                        if math.isfinite(s):
                            xx = np.array([sx.min(), sx.max()])
                            ax.plot(
                                xx, math.exp(c) * xx**s, color=colors[m.name], lw=2.2, alpha=0.45
                            )
                            ax.annotate(
                                f"{s:+.2f}",
                                (xx[1], math.exp(c) * xx[1] ** s),
                                color=colors[m.name],
                                fontsize=8,
                                xytext=(3, 0),
                                textcoords="offset points",
                            )
            if not allx:
                ax.set_visible(False)
                continue
            _ref_slopes(ax, allx, ally)
            if floor:
                ax.axhline(floor, color="k", lw=0.8, ls=":", label="reference noise floor")
                ax.axhline(cfg.floor_factor * floor, color="k", lw=0.5, ls=":", alpha=0.4)
            _style_loglog(
                ax,
                scene,
                mname,
                "iterations N"
                if against == "N" and cfg.checkpoints.kind == "iterations"
                else (
                    f"checkpoint, {time_label(cfg.time_basis)} (s)" if against == "N" else tlabel
                ),
                "MSE",
                7,
            )
        _finish(
            fig,
            axes,
            len(masks),
            plot_dir,
            f"error-{'N' if against == 'N' else 'time'}-{scene.key}",
            cfg,
            written,
        )


def plot_efficiency(cfg, ensemble, plot_dir, written):
    """efficiency-SCENE: relative efficiency 1 / (MSE x time) against render time, one line per
    method, so an equal-time comparison reads as one number per method (higher is better)."""
    plt = _plt()
    colors = _colors(cfg)
    tcol, tlabel = time_column(cfg.time_basis), f"render {time_label(cfg.time_basis)} (s)"
    for scene in cfg.scenes:
        fig, axes, masks = _mask_panels(plt, cfg, scene.key)
        for ax, mname in zip(axes.flat, masks):
            drawn = False
            for m in cfg.methods:
                es = [
                    e
                    for e in _ens(ensemble, scene.key, m.name, mname)
                    if e.get("efficiency") and e.get(tcol)
                ]
                if es:
                    ax.plot(
                        [e[tcol] for e in es],
                        [e["efficiency"] for e in es],
                        color=colors[m.name],
                        marker="o",
                        ms=3,
                        lw=1.2,
                        label=m.label,
                    )
                    drawn = True
            if not drawn:
                ax.set_visible(False)
                continue
            _style_loglog(
                ax,
                scene,
                mname,
                tlabel,
                f"efficiency 1 / (MSE x {time_label(cfg.time_basis)} s)",
                7,
            )
        _finish(fig, axes, len(masks), plot_dir, f"efficiency-{scene.key}", cfg, written)


def _style_loglog(ax, scene, mname, xlabel, ylabel, legend_size):
    """Log-log axes of one scene and mask, labelled and gridded alike in every error plot."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{scene.key}: {'whole image' if mname == 'all' else 'mask ' + mname}", fontsize=9)
    ax.grid(True, which="major", alpha=0.25)
    ax.legend(fontsize=legend_size)


def _finish(fig, axes, used, plot_dir, name, cfg, written):
    """Hide the unused panels and save the figure in every configured format."""
    for ax in list(axes.flat)[used:]:
        ax.set_visible(False)
    fig.tight_layout()
    _save(fig, plot_dir, name, cfg.plots.formats, written)


def plot_variance_bias(cfg, ensemble, fits, plot_dir, written):
    plt = _plt()
    colors = _colors(cfg)
    for scene in cfg.scenes:
        if not any(e.get("variance") is not None for e in ensemble if e["scene"] == scene.key):
            continue
        fig, axes, masks = _mask_panels(plt, cfg, scene.key)
        for ax, mname in zip(axes.flat, masks):
            allx, ally = [], []
            floor = None
            for m in cfg.methods:
                es = [
                    e
                    for e in _ens(ensemble, scene.key, m.name, mname)
                    if e.get("variance") is not None
                ]
                if not es:
                    continue
                x = np.array([e["checkpoint"] for e in es], float)
                v = np.array([e["variance"] for e in es], float)
                b = np.array([e["bias2"] for e in es], float)
                floor = es[0].get("noise_floor") or floor
                f = _fit_of(fits, scene.key, m.name, mname) or {}
                vs, bs = f.get("variance_slope"), f.get("bias2_slope")
                ax.plot(
                    x,
                    v,
                    color=colors[m.name],
                    marker="o",
                    ms=3,
                    lw=1.2,
                    label=f"{m.label} variance" + (f" ({vs:+.2f})" if vs is not None else ""),
                )
                pos = b > 0
                ax.plot(
                    x[pos],
                    b[pos],
                    color=colors[m.name],
                    marker="s",
                    ms=3,
                    lw=1.2,
                    ls="--",
                    label=f"{m.label} bias²" + (f" ({bs:+.2f})" if bs is not None else ""),
                )
                allx += list(x)
                ally += list(v)
            if not allx:
                ax.set_visible(False)
                continue
            _ref_slopes(ax, allx, ally)
            if floor:
                ax.axhline(floor, color="k", lw=0.8, ls=":", label="reference noise floor")
            _style_loglog(ax, scene, mname, "checkpoint", "variance, squared bias", 6)
        _finish(fig, axes, len(masks), plot_dir, f"variance-bias-{scene.key}", cfg, written)


def _sweep_groups(cfg, param):
    """Groups of methods that differ only in `param` (at least 3 distinct values)."""
    groups = {}
    for m in cfg.methods:
        if m.settings.get(param) is None:
            continue
        key = tuple((k, str(v)) for k, v in sorted(m.settings.items()) if k != param) + (
            ("checkpoints", str(m.checkpoints)),
        )
        groups.setdefault(key, []).append(m)
    return [
        sorted(g, key=lambda m: m.settings[param])
        for g in groups.values()
        if len({m.settings[param] for m in g}) >= 3
    ]


def plot_slope_alpha(cfg, fits, plot_dir, written):
    plt = _plt()
    groups = [g for g in _sweep_groups(cfg, "alpha") if any(m.uses_merging for m in g)]
    if not groups:
        return
    panels = [(s.key, mname) for s in cfg.scenes for mname in _mask_names(cfg, s.key)]
    rows, cols = _grid(len(panels))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.2 * rows), squeeze=False)
    a = np.linspace(0.02, 0.98, 200)
    for ax, (scene, mname) in zip(axes.flat, panels):
        ax.plot(
            a, -np.minimum(a, 2 * (1 - a)), color="k", lw=1.5, label="theory MSE: -min(α, 2(1-α))"
        )
        ax.plot(a, -a, color="C0", lw=0.8, ls="--", label="theory variance: -α")
        ax.plot(a, -2 * (1 - a), color="C3", lw=0.8, ls="--", label="theory bias²: -2(1-α)")
        for g in groups:
            for key, color, marker, lab in (
                ("", "k", "o", "MSE"),
                ("variance_", "C0", "^", "variance"),
                ("bias2_", "C3", "v", "bias²"),
            ):
                xs, ys, lo, hi, open_x, open_y = [], [], [], [], [], []
                for m in g:
                    f = _fit_of(fits, scene, m.name, mname)
                    if not f or f.get(key + "slope") is None or not math.isfinite(f[key + "slope"]):
                        continue
                    s = f[key + "slope"]
                    ci = f.get(key + "ci")
                    if not ci:  # no interval: the statistic is within its noise
                        open_x.append(m.settings["alpha"])
                        open_y.append(s)
                        continue
                    xs.append(m.settings["alpha"])
                    ys.append(s)
                    lo.append(max(0.0, s - ci[0]))
                    hi.append(max(0.0, ci[1] - s))
                off = {"": 0.0, "variance_": -0.006, "bias2_": 0.006}[key]
                suffix = f" ({g[0].algorithm})" if len(groups) > 1 else ""
                if xs:
                    ax.errorbar(
                        np.array(xs) + off,
                        ys,
                        yerr=[lo, hi],
                        color=color,
                        marker=marker,
                        ls="none",
                        capsize=3,
                        ms=5,
                        label=f"measured {lab}" + suffix,
                    )
                if open_x:
                    ax.plot(
                        np.array(open_x) + off,
                        open_y,
                        color=color,
                        marker=marker,
                        ls="none",
                        ms=5,
                        mfc="none",
                        label=f"{lab}, not resolved (no interval)" + suffix,
                    )
        ax.set_xlabel("α")
        ax.set_ylabel("slope of log error against log N")
        ax.set_xlim(0, 1)
        # the measured slopes are over a finite window: say which, as the theory is asymptotic
        wins = {
            tuple(r["window"])
            for g in groups
            for m in g
            for r in [_rec(fits, scene, m.name)]
            if r and r.get("window")
        }
        win = (
            f", fit over N = {min(w[0] for w in wins):g}..{max(w[1] for w in wins):g}"
            if wins
            else ""
        )
        ax.set_title(
            f"{scene}: {'whole image' if mname == 'all' else 'mask ' + mname}{win}", fontsize=9
        )
        ax.grid(True, alpha=0.2)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.tight_layout()
    _save(fig, plot_dir, "slope-alpha", cfg.plots.formats, written)


def plot_local_slopes(cfg, fits, plot_dir, written):
    """local-slope-SCENE: the MSE slope over sliding windows of fit.local_octaves octaves against
    the window's centre N, with 95 % intervals, one panel per mask; the rates -1 and -alpha, and for
    VCM the local slope of its two-rate model (fit.py), whose crossover N is marked."""
    if not cfg.fit.local_octaves:
        return
    plt = _plt()
    colors = _colors(cfg)
    for scene in cfg.scenes:
        fig, axes, masks = _mask_panels(plt, cfg, scene.key)
        used = 0
        for ax, mname in zip(axes.flat, masks):
            drawn, alphas = False, set()
            for m in cfg.methods:
                f = _fit_of(fits, scene.key, m.name, mname)
                loc = [
                    w
                    for w in (f or {}).get("local", [])
                    if w["slope"] is not None and math.isfinite(w["slope"])
                ]
                if not loc:
                    continue
                c = np.array([w["centre"] for w in loc])
                y = np.array([w["slope"] for w in loc])
                lo = [max(0.0, w["slope"] - w["ci"][0]) if w["ci"] else 0.0 for w in loc]
                hi = [max(0.0, w["ci"][1] - w["slope"]) if w["ci"] else 0.0 for w in loc]
                ax.errorbar(
                    c,
                    y,
                    yerr=[lo, hi],
                    color=colors[m.name],
                    marker="o",
                    ms=4,
                    lw=1.2,
                    capsize=3,
                    label=m.label,
                )
                mom = [
                    w
                    for w in loc
                    if w.get("mom_slope") is not None and math.isfinite(w["mom_slope"])
                ]
                if mom:  # beside the mean's points, a little to the right
                    ym = np.array([w["mom_slope"] for w in mom])
                    ax.errorbar(
                        np.array([w["centre"] for w in mom]) * 1.08,
                        ym,
                        yerr=[
                            [
                                max(0.0, w["mom_slope"] - w["mom_ci"][0]) if w["mom_ci"] else 0.0
                                for w in mom
                            ],
                            [
                                max(0.0, w["mom_ci"][1] - w["mom_slope"]) if w["mom_ci"] else 0.0
                                for w in mom
                            ],
                        ],
                        color=colors[m.name],
                        marker="s",
                        ms=3.5,
                        mfc="none",
                        lw=0.8,
                        ls=":",
                        capsize=2,
                        label=f"{m.label}, median of means",
                    )
                drawn = True
                if m.uses_merging and m.settings.get("alpha"):
                    alphas.add(m.settings["alpha"])
                model = f.get("two_rate")
                if model and model.get("residual") is not None:
                    xx = np.geomspace(loc[0]["lo"], loc[-1]["hi"], 100)
                    ax.plot(
                        xx,
                        two_rate_local(model, xx),
                        color=colors[m.name],
                        lw=2.0,
                        alpha=0.4,
                        label=f"{m.label}: {model['slopes'][0]:g} and {model['slopes'][1]:g} "
                        "parts fitted",
                    )
                    if (
                        model.get("crossover")
                        and loc[0]["lo"] <= model["crossover"] <= loc[-1]["hi"]
                    ):
                        ax.axvline(
                            model["crossover"],
                            color=colors[m.name],
                            lw=0.8,
                            ls=":",
                            label=f"crossover N = {model['crossover']:.3g}",
                        )
            if not drawn:
                ax.set_visible(False)
                continue
            used += 1
            ax.axhline(-1.0, color="0.3", lw=1.0, ls="--", label="-1 (connections)")
            for a in sorted(alphas):
                ax.axhline(
                    -a, color="0.5", lw=1.0, ls="-.", label=f"-α = {-a:g} (merging variance)"
                )
                ax.axhline(
                    -min(a, 2 * (1 - a)),
                    color="0.6",
                    lw=0.8,
                    ls=":",
                    label=f"-min(α, 2(1-α)) = {-min(a, 2 * (1 - a)):.2f} (merging, asymptotic)",
                )
            ax.set_xscale("log")
            ax.set_xlabel(f"iterations N (window centre, {cfg.fit.local_octaves:g} octaves wide)")
            ax.set_ylabel("local MSE slope")
            ax.set_title(
                f"{scene.key}: {'whole image' if mname == 'all' else 'mask ' + mname}", fontsize=9
            )
            ax.grid(True, which="both", alpha=0.2)
            ax.legend(fontsize=6)
        if used:
            _finish(fig, axes, len(masks), plot_dir, f"local-slope-{scene.key}", cfg, written)
        else:
            plt.close(fig)


def plot_sweeps(cfg, ensemble, fits, plot_dir, written):
    plt = _plt()
    for param in SWEEP_PARAMS:
        if param == "alpha":
            continue
        groups = _sweep_groups(cfg, param)
        if not groups:
            continue
        for scene in cfg.scenes:
            masks = _mask_names(cfg, scene.key)
            fig, axes = plt.subplots(1, 2, figsize=(10, 4))
            for g in groups:
                for mi, mname in enumerate(masks):
                    xs, final, sl, lo, hi = [], [], [], [], []
                    for m in g:
                        es = _ens(ensemble, scene.key, m.name, mname)
                        f = _fit_of(fits, scene.key, m.name, mname)
                        if not es:
                            continue
                        xs.append(m.settings[param])
                        final.append(es[-1]["mse"])
                        s = f.get("slope") if f else None
                        sl.append(s if s is not None else math.nan)
                        ci = (f.get("ci") if f else None) or [sl[-1], sl[-1]]
                        lo.append(max(0.0, sl[-1] - ci[0]) if math.isfinite(sl[-1]) else 0.0)
                        hi.append(max(0.0, ci[1] - sl[-1]) if math.isfinite(sl[-1]) else 0.0)
                    if not xs:
                        continue
                    lab = f"{g[0].algorithm} {mname}"
                    axes[0].plot(xs, final, marker="o", color=f"C{mi}", label=lab)
                    axes[1].errorbar(
                        xs, sl, yerr=[lo, hi], marker="o", color=f"C{mi}", capsize=3, label=lab
                    )
            for ax in axes:
                if param in ("radius_factor", "radius"):
                    ax.set_xscale("log")
                ax.set_xlabel(param)
                ax.grid(True, which="major", alpha=0.25)
                ax.legend(fontsize=7)
            axes[0].set_yscale("log")
            axes[0].set_ylabel("MSE at the last checkpoint")
            axes[1].set_ylabel("fitted MSE slope")
            axes[1].axhline(-1, color="0.5", ls="--", lw=0.8)
            axes[1].axhline(-2 / 3, color="0.5", ls=(0, (5, 2, 1, 2)), lw=0.8)
            fig.suptitle(f"{scene.key}: sweep of {param}", fontsize=10)
            fig.tight_layout(rect=(0, 0, 1, 0.95))
            _save(fig, plot_dir, f"sweep-{param}-{scene.key}", cfg.plots.formats, written)


def _checkpoint_image(run_dir, path, scene, method, v, log):
    """images/SCENE/METHOD/TAG.exr, or when it is damaged the same float32 image from the state
    files."""
    try:
        return read_exr(path)
    except VmlabError as e:
        sd = state_dir(run_dir, scene, method.name, 0)
        st = states.read_state(os.path.join(sd, "state.json"))
        if st is None:
            raise VmlabError(f"{e}; {rerun_hint(run_dir)}") from None
        log(f"vmlab: warning: {e}; using the checkpoint's image from {sd}")
        img = states.load_npy(sd, f"img-{ckpt_tag(method.checkpoints.kind, v)}.npy", st)
        return np.asarray(img, np.float64), {}


def plot_insets(cfg, run_dir, ensemble, plot_dir, written, log=print):
    plt = _plt()
    import matplotlib.patches as patches  # on first use, as in _plt

    for scene in cfg.scenes:
        ref_path = reference_image(run_dir, scene.key)
        if not os.path.isfile(ref_path):
            continue
        try:
            ref, _, layers = read_exr(ref_path, with_layers=True)
        except VmlabError as e:
            raise VmlabError(f"{e}; {rerun_hint(run_dir)}") from None
        cols = [("reference", ref, None)]
        for m in cfg.methods:
            done = [
                e["checkpoint"]
                for e in ensemble
                if e["scene"] == scene.key and e["method"] == m.name and e["mask"] == "all"
            ]
            for v in sorted(done, reverse=True):
                p = checkpoint_image(run_dir, scene.key, m.name, m.checkpoints.kind, v)
                if os.path.isfile(p):
                    img, meta = _checkpoint_image(run_dir, p, scene.key, m, v, log)
                    cols.append((m.label, img, (v, meta, m)))
                    break
        if len(cols) < 2:
            continue
        h, w = ref.shape[:2]
        scene_masks = cfg.masks_for(scene.key)
        chosen = [mk for name in (cfg.plots.inset or ()) for mk in scene_masks if mk.name == name]
        if not chosen and scene_masks:
            chosen = [scene_masks[0]]
        insets = [(mk.name, mk.rect) for mk in chosen] or [
            ("centre", (w // 4, h // 4, 3 * w // 4, 3 * h // 4))
        ]
        from matplotlib.colors import LogNorm  # on first use, as in _plt

        errs = [np.mean((img - ref) ** 2, axis=2) for _, img, _ in cols[1:]]
        flat = np.concatenate([e.ravel() for e in errs])
        vmax = float(np.quantile(flat, 0.995)) if np.any(flat > 0) else 1.0
        vmax = vmax if vmax > 0 else 1.0
        norm = LogNorm(
            vmin=vmax * 1e-4, vmax=vmax, clip=True
        )  # one scale for all: orders of magnitude
        n, k = len(cols), len(insets)
        err_row = 1 + k
        fig, axes = plt.subplots(2 + k, n, figsize=(2.4 * n, 2.5 * (2 + k)), squeeze=False)
        for j, (label, img, extra) in enumerate(cols):
            ax = axes[0, j]
            ax.imshow(to_srgb8(img, cfg.plots.exposure), interpolation="nearest")
            for (_name, (x0, y0, x1, y1)), colour in zip(
                insets, ("yellow", "cyan", "magenta", "lime")
            ):
                ax.add_patch(
                    patches.Rectangle(
                        (x0 - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False, ec=colour, lw=1
                    )
                )
            if extra is None:
                ax.set_title("reference", fontsize=8)
            else:
                v, meta, m = extra
                mse = float(np.mean((img - ref) ** 2))
                ax.set_title(
                    f"{label}\n{m.checkpoints.label(v)}, {meta.get('iterations', '?')} it\n"
                    f"RMSE {math.sqrt(mse):.3g}",
                    fontsize=7,
                )
            for i, (_name, (x0, y0, x1, y1)) in enumerate(insets, 1):
                axes[i, j].imshow(
                    to_srgb8(img[y0:y1, x0:x1], cfg.plots.exposure), interpolation="nearest"
                )
                if extra is not None:
                    axes[i, j].set_title(
                        f"RMSE {math.sqrt(float(np.mean((img - ref)[y0:y1, x0:x1] ** 2))):.3g}",
                        fontsize=7,
                    )
            if extra is None:
                var = layers.get("variance")
                if var is not None:
                    axes[err_row, j].imshow(
                        np.maximum(np.mean(var, axis=2), vmax * 1e-4),
                        cmap="magma",
                        norm=norm,
                        interpolation="nearest",
                    )
                    axes[err_row, j].set_title("reference variance", fontsize=7)
            else:
                im = axes[err_row, j].imshow(
                    np.maximum(errs[j - 1], vmax * 1e-4),
                    cmap="magma",
                    norm=norm,
                    interpolation="nearest",
                )
                axes[err_row, j].set_title("squared error", fontsize=7)
            for i in range(2 + k):
                axes[i, j].set_xticks([])
                axes[i, j].set_yticks([])
        for i, (name, _) in enumerate(insets, 1):
            axes[i, 0].set_ylabel(f"inset {name}", fontsize=8)
        fig.colorbar(
            im, ax=axes[err_row, :].tolist(), shrink=0.8, label="squared error (mean over RGB)"
        )
        fig.suptitle(scene.key, fontsize=10)
        _save(fig, plot_dir, f"insets-{scene.key}", cfg.plots.formats, written, tight=True)


def _analysis(run_dir, log):
    """fits.json and ensemble.csv, checked; written (again) by `vmlab fit` when missing or
    damaged."""
    fits_path, ens_path = os.path.join(run_dir, "fits.json"), os.path.join(run_dir, "ensemble.csv")
    if os.path.isfile(fits_path) and os.path.isfile(ens_path):
        try:
            return records.read_json(fits_path, default=[]), records.read_csv(ens_path, verify=True)
        except VmlabError as e:
            log(f"vmlab: warning: {e}; fitting again")
    fit_run(run_dir, log=log)
    return records.read_json(fits_path, default=[]), records.read_csv(ens_path, verify=True)


def plot_run(run_dir, log=print):
    """Write every plot of a run folder into RUN_DIR/plots; returns the paths written."""
    run_dir = os.path.abspath(run_dir)
    cfg_path = os.path.join(run_dir, "config.resolved.toml")
    if not os.path.isfile(cfg_path):
        raise VmlabError(f"{run_dir}: not a run folder (no config.resolved.toml)")
    cfg = load_config(cfg_path, check_files=False)
    fits, ensemble = _analysis(run_dir, log)
    for e in ensemble:
        e["scene"], e["method"], e["mask"] = str(e["scene"]), str(e["method"]), str(e["mask"])
    plot_dir = os.path.join(run_dir, "plots")
    written = []
    plot_error_curves(cfg, ensemble, fits, plot_dir, written, "N")
    plot_error_curves(cfg, ensemble, fits, plot_dir, written, "time")
    plot_efficiency(cfg, ensemble, plot_dir, written)
    plot_variance_bias(cfg, ensemble, fits, plot_dir, written)
    plot_slope_alpha(cfg, fits, plot_dir, written)
    plot_local_slopes(cfg, fits, plot_dir, written)
    plot_sweeps(cfg, ensemble, fits, plot_dir, written)
    plot_insets(cfg, run_dir, ensemble, plot_dir, written, log)
    log(f"vmlab: wrote {len(written)} plot files to {plot_dir}")
    return written
