"""summary.md of a run folder: the fitted slopes and the RMSE tables, in Markdown."""

import os

from ..errors import VmlabError
from . import records
from .clock import label as time_label


def _f(v, fmt="{:.3g}"):
    return "–" if v is None or v != v else fmt.format(v)


def _slope(v, ci):
    if v is None or v != v:
        return "–"
    s = f"{v:+.2f}"
    if ci:
        s += f" [{ci[0]:+.2f}, {ci[1]:+.2f}]"
    return s


def fit_table(fits, with_masks=True):
    """Markdown table of fit records (with a median-of-means column where the fits have one)."""
    mom = any("mom_slope" in r for rec in fits for r in [rec] + list(rec.get("masks", {}).values()))
    groups = next(
        (
            r.get("mom_groups")
            for rec in fits
            for r in [rec] + list(rec.get("masks", {}).values())
            if r.get("mom_groups")
        ),
        None,
    )
    lines = [
        "| scene | method | mask | MSE slope [95% CI] | "
        + (f"median-of-means MSE slope ({groups} groups) | " if mom else "")
        + "variance slope | bias² slope | trimmed MSE slope | theory | window | reps |",
        "|---|---|---|---|" + ("---|" if mom else "") + "---|---|---|---|---|---|",
    ]
    for rec in fits:
        parts = [("all", rec)] + (sorted(rec.get("masks", {}).items()) if with_masks else [])
        for mname, r in parts:
            th = rec.get("theory_slope")
            if th is None and rec.get("theory_slope_merging") is not None:
                th_s = f"{rec['theory_slope_merging']:+.2f} (merging-only paths)"
            else:
                th_s = _f(th, "{:+.2f}")
            win = rec.get("window")
            lines.append(
                f"| {rec['scene']} | {rec['method']} | {mname} | "
                f"{_slope(r.get('slope'), r.get('ci'))} | "
                + (f"{_slope(r.get('mom_slope'), r.get('mom_ci'))} | " if mom else "")
                + f"{_slope(r.get('variance_slope'), r.get('variance_ci'))} | "
                f"{_slope(r.get('bias2_slope'), r.get('bias2_ci'))} | "
                f"{_slope(r.get('trimmed_slope'), r.get('trimmed_ci'))} | {th_s} | "
                f"{'–' if not win else f'{win[0]:g}–{win[1]:g}'} | {rec.get('repetitions')} |"
            )
    return "\n".join(lines)


def local_tables(cfg, fits):
    """One Markdown table per (scene, mask) of the local slopes: windows down, methods across."""
    out = []
    for scene in cfg.scenes:
        for mname in ["all"] + [m.name for m in cfg.masks_for(scene.key)]:
            recs = []
            for m in cfg.methods:
                rec = next(
                    (r for r in fits if r["scene"] == scene.key and r["method"] == m.name), None
                )
                r = rec if rec is None or mname == "all" else rec.get("masks", {}).get(mname)
                if r and r.get("local"):
                    recs.append((m.name, r))
            if not recs:
                continue
            wins = sorted({(w["lo"], w["hi"]) for _, r in recs for w in r["local"]})
            out += [
                f"#### {scene.key}, {'whole image' if mname == 'all' else 'mask ' + mname}",
                "",
                "| window N | " + " | ".join(n for n, _ in recs) + " |",
                "|---|" + "---|" * len(recs),
            ]
            for lo, hi in wins:
                cells = []
                for _, r in recs:
                    w = next((w for w in r["local"] if (w["lo"], w["hi"]) == (lo, hi)), None)
                    cell = "–" if w is None else _slope(w["slope"], w["ci"])
                    if w is not None and "mom_slope" in w:
                        cell += f"; median of means {_slope(w['mom_slope'], w['mom_ci'])}"
                    cells.append(cell)
                out.append(f"| {lo:g}–{hi:g} | " + " | ".join(cells) + " |")
            for name, r in recs:
                t = r.get("two_rate")
                if t:
                    cross = (
                        "none (one part is 0)"
                        if t["crossover"] is None
                        else f"N = {t['crossover']:.3g}"
                    )
                    out.append("")
                    out.append(
                        f"{name}: two-rate model a = {t['a']:.3g} (slope {t['slopes'][0]:g}), "
                        f"b = {t['b']:.3g} (slope {t['slopes'][1]:g}), crossover {cross}, "
                        f"rms log residual {_f(t['residual'], '{:.3f}')}"
                    )
            out.append("")
    return "\n".join(out)


def error_tables(cfg, ensemble, metric="rmse", what=None):
    """One Markdown table per (scene, mask): checkpoints down, methods across, the ensemble's
    `metric` (`what` says what it is; default: its mean over repetitions)."""
    out = []
    for scene in cfg.scenes:
        for mname in ["all"] + [m.name for m in cfg.masks_for(scene.key)]:
            es = [e for e in ensemble if e["scene"] == scene.key and e["mask"] == mname]
            if not es:
                continue
            methods = [m.name for m in cfg.methods if any(e["method"] == m.name for e in es)]
            cps = sorted({e["checkpoint"] for e in es})
            kind = "iterations" if all(isinstance(c, int) for c in cps) else "seconds"
            out.append(
                f"#### {scene.key}, {'whole image' if mname == 'all' else 'mask ' + mname}: "
                + (what or f"mean {metric.upper()} over repetitions")
            )
            out.append("")
            out.append(f"| {kind} | " + " | ".join(methods) + " |")
            out.append("|---|" + "---|" * len(methods))
            for c in cps:
                cells = []
                for m in methods:
                    e = next((e for e in es if e["method"] == m and e["checkpoint"] == c), None)
                    if e is None:
                        cells.append("–")
                    elif kind == "seconds":
                        cells.append(f"{_f(e.get(metric))} ({e['iterations']:.0f} it)")
                    else:
                        cells.append(_f(e.get(metric)))
                out.append(f"| {c:g} | " + " | ".join(cells) + " |")
            out.append("")
    return "\n".join(out)


def write_summary(run_dir, cfg, fits, ensemble, ref_info):
    try:
        run = records.read_json(os.path.join(run_dir, "run.json"), default={})
    except VmlabError:  # a damaged run record: the summary says '?' where it would quote it
        run = {}
    lines = [f"# {cfg.name}", ""]
    if cfg.description:
        lines += [cfg.description.strip(), ""]
    lines += [
        f"status: {run.get('status', '?')}; started {run.get('start_time', '?')}, "
        f"ended {run.get('end_time', '?')}; commit {run.get('git', {}).get('commit')} "
        f"(dirty: {run.get('git', {}).get('dirty')})",
        "",
    ]
    lines += [
        "## References",
        "",
        "| scene | source | noise floor (MSE), whole image | masks |",
        "|---|---|---|---|",
    ]
    for scene in cfg.scenes:
        info = ref_info.get(scene.key, {})
        fl = info.get("noise_floor", {})
        masks = ", ".join(f"{k}: {_f(v)}" for k, v in fl.items() if k != "all") or "–"
        lines.append(
            f"| {scene.key} | {os.path.basename(str(info.get('source')))} | "
            f"{_f(fl.get('all'))} | {masks} |"
        )
    lines += [
        "",
        "## Fitted slopes",
        "",
        "log MSE = c + s log N by least squares over the window; 95 % CI by "
        "bootstrap over repetitions. Trimmed MSE: the worst "
        f"{100 * cfg.trim:g} % of pixel errors dropped.",
        "",
        fit_table(fits),
        "",
    ]
    timed = any(m.checkpoints.kind == "time" for m in cfg.methods)
    if cfg.fit.local_octaves:
        lines += [
            "## Local slopes",
            "",
            f"MSE slope over windows [N, N x 2^{cfg.fit.local_octaves:g}] (95 % bootstrap "
            "CI over repetitions). Two-rate model: MSE = a N^-1 + b N^-alpha fitted to the mean "
            "MSE over every checkpoint (non-negative least squares on the relative error); its "
            "crossover is where the two parts are equal.",
            "",
            local_tables(cfg, fits),
            "",
        ]
    lines += (
        ["## Errors", ""]
        + (
            [f"Time checkpoints are seconds of render {time_label(cfg.time_basis)}.", ""]
            if timed
            else []
        )
        + [error_tables(cfg, ensemble), ""]
    )
    basis = time_label(cfg.time_basis)
    lines += [
        "## Efficiency",
        "",
        f'Time basis: **{basis}** (`time_basis = "{cfg.time_basis}"`'
        + (
            ": the render process's CPU seconds, summed over its threads, which other work on the "
            "machine does not inflate"
            if cfg.time_basis == "cpu"
            else ": seconds on the wall clock, which grow with whatever else runs on the machine"
        )
        + "). Relative efficiency 1 / (MSE x render seconds) of the "
        "mean MSE at the mean render time over repetitions, both on that basis: higher is better; "
        "at equal time it ranks the methods as the MSE does, and across checkpoints it shows which "
        "method buys error most cheaply.",
        "",
        error_tables(cfg, ensemble, "efficiency", f"efficiency 1 / (MSE x {basis} seconds)"),
        "",
    ]
    warns = fit_warnings(fits)
    if warns:
        lines += ["## Warnings", ""] + [f"- {w}" for w in warns] + [""]
    records.write_text(os.path.join(run_dir, "summary.md"), "\n".join(lines))


def fit_warnings(fits):
    """Every warning of the fits, each naming its scene, method and mask."""
    warns = []
    for rec in fits:
        for m, r in [("all", rec)] + list(rec.get("masks", {}).items()):
            for w in r.get("warnings", []):
                warns.append(
                    w
                    if w.startswith(rec["scene"] + " ")
                    else f"{rec['scene']} {rec['method']} {m}: {w}"
                )
    return warns
