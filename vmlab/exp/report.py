"""RUN_DIR/report.html: a run folder as one page, and `vmlab render --report` for a single render.

The page shows the run's record (description, config, commit, timing, status), the fitted slopes
with their intervals and theory, the error plots, and an HDR flip book per scene: the reference and
every method's repetition-0 image at each checkpoint, tone-mapped in the browser, with a relative
error view, pixel readout and the masks outlined. Technique layers (`vmlab render --techniques`)
are browsed as the pyramid of path length k by technique.

Self-contained and offline: the viewer's script and style are inlined (from report_assets/), and
each image is a float encoding in a small script file under REPORT_files/ that the page loads on
demand (a <script> loads from file:// where fetch() does not). Encoding: linear RGB, row 0 at the
top, little-endian float32 (float16 above F16_ABOVE pixels, to keep large runs small), base64.
"""

import base64
import glob
import html
import json
import os
import re
import time
from urllib.parse import quote

import numpy as np

from ..errors import VmlabError
from ..film import read_exr
from . import records
from .config import Checkpoints, load_config
from .rundir import checkpoint_image, ckpt_tag, reference_image
from .summary import fit_warnings

ASSETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "report_assets")
F16_ABOVE = 128 * 128

PLOT_CAPTIONS = {
    "error-N": "MSE against iterations N (error bars: standard error over repetitions; fitted line "
    "over the window)",
    "error-time": "MSE against render time",
    "variance-bias": "variance (solid) and squared bias (dashed) against N",
    "insets": "reference, each method's last checkpoint, the inset and the squared error",
    "slope-alpha": "fitted slopes against alpha, with the theory -min(alpha, 2(1 - alpha))",
    "sweep": "last checkpoint's MSE and the fitted slope against a swept setting",
}


# ----------------------------------------------------------------------------------------------
# image data files


class ImageFiles:
    """Writes images as script files under `folder` (named like their sources) and forgets stale
    ones."""

    def __init__(self, page_path):
        self.page_dir = os.path.dirname(os.path.abspath(page_path))
        base = os.path.splitext(os.path.basename(page_path))[0]
        self.folder = os.path.join(self.page_dir, base + "_files")
        self.written = set()

    def add(self, name, image=None, source=None, note=None, mse=None):
        """Data file `name`.js of `image` (H, W, 3), or of the EXR `source`, read only when the data
        file is older than it. Returns the page's reference to it."""
        path = os.path.join(self.folder, name + ".js")
        if image is None and not (
            os.path.isfile(path) and os.path.getmtime(path) >= os.path.getmtime(source)
        ):
            image = read_exr(source)[0]
        if image is not None:
            write_image_script(path, name, image)
        self.written.add(os.path.abspath(path))
        src = "/".join(quote(p) for p in os.path.relpath(path, self.page_dir).split(os.sep))
        ref = dict(id=name, src=src)
        if note:
            ref["note"] = note
        if mse is not None:
            ref["mse"] = mse
        return ref

    def prune(self):
        """Remove data files of images no longer in the report (an older report's)."""
        for d, _, files in os.walk(self.folder, topdown=False):
            for f in files:
                p = os.path.abspath(os.path.join(d, f))
                if f.endswith(".js") and p not in self.written:
                    os.remove(p)
            if d != self.folder and not os.listdir(d):
                os.rmdir(d)


def encode_image(image):
    """(encoding, base64 text) of an (H, W, 3) image: float32, or float16 above F16_ABOVE pixels."""
    img = np.asarray(image, np.float64)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got shape {img.shape}")
    enc = "f16" if img.shape[0] * img.shape[1] > F16_ABOVE else "f32"
    data = np.ascontiguousarray(
        np.nan_to_num(img, nan=0.0, posinf=6.5e4), "<f2" if enc == "f16" else "<f4"
    )
    return enc, base64.b64encode(data.tobytes()).decode("ascii")


def decode_image(text):
    """The inverse of write_image_script (for tests): (id, (H, W, 3) float32 array)."""
    m = re.fullmatch(
        r'vmlabData\("([^"]*)",(\d+),(\d+),"(f16|f32)","([A-Za-z0-9+/=]*)"\);\s*', text
    )
    if not m:
        raise ValueError("not a vmlab image script")
    w, h = int(m.group(2)), int(m.group(3))
    arr = np.frombuffer(base64.b64decode(m.group(5)), "<f2" if m.group(4) == "f16" else "<f4")
    return m.group(1), arr.astype(np.float32).reshape(h, w, 3)


def write_image_script(path, name, image):
    enc, b64 = encode_image(image)
    h, w = np.shape(image)[:2]
    records.write_text(path, f'vmlabData({json.dumps(name)},{w},{h},"{enc}","{b64}");\n')


# ----------------------------------------------------------------------------------------------
# the page


def _asset(name):
    with open(os.path.join(ASSETS, name), encoding="utf-8") as f:
        return f.read()


def _e(v):
    return html.escape(str(v), quote=True)


def _script_json(obj):
    # "</" would end the <script> element early
    return json.dumps(records.jsonable(obj), separators=(",", ":")).replace("</", "<\\/")


KEYS = (
    "<p class=keys>Keys act on the viewer under the pointer: <kbd>←</kbd> <kbd>→</kbd> "
    "<kbd>1</kbd>–<kbd>9</kbd> flip images, <kbd>r</kbd> flip to the reference and back, "
    "<kbd>↑</kbd> <kbd>↓</kbd> checkpoint (or layer kind), <kbd>e</kbd> <kbd>E</kbd> exposure −/+ "
    "half a stop, <kbd>m</kbd> image / relative error / difference, <kbd>+</kbd> <kbd>-</kbd> or "
    "the wheel zoom, drag pans, <kbd>z</kbd> or double-click fits, <kbd>o</kbd> masks.</p>"
)


def page(title, header, sections, viewers, rel_epsilon=0.01):
    """The HTML text: `sections` [(anchor, heading, html)], `viewers` the viewers' specs for
    viewer.js."""
    nav = "".join(f'<a href="#{_e(a)}">{_e(h)}</a>' for a, h, _ in sections)
    nav += (
        "<span class=spacer></span><label class=vm-ctl><input type=checkbox id=vm-link checked> "
        "link zoom and pan of same-size images</label>"
    )
    body = "".join(f'<section id="{_e(a)}"><h2>{_e(h)}</h2>{s}</section>' for a, h, s in sections)
    data = _script_json(dict(viewers=viewers, rel_epsilon=rel_epsilon))
    return (
        f"<!DOCTYPE html>\n<html lang=en><head><meta charset=utf-8>"
        f"<meta name=viewport content='width=device-width, initial-scale=1'>"
        "<link rel=icon href='data:,'>"
        f"<title>{_e(title)}</title><style>{_asset('report.css')}</style></head>\n"
        f"<body><header>{header}</header><nav>{nav}</nav><main>{body}</main>\n"
        f"<script id=vmlab-data type=application/json>{data}</script>\n"
        f"<script>{_asset('viewer.js')}</script></body></html>\n"
    )


def _viewer_div(spec):
    return f'<div class=viewer id="{_e(spec["id"])}"></div>'


def _num(v, fmt="{:.3g}"):
    return "–" if v is None or v != v else fmt.format(v)


def _slope(v, ci):
    if v is None:
        return "–"
    return f"{v:+.2f}" + (f" [{ci[0]:+.2f}, {ci[1]:+.2f}]" if ci else "")


# ----------------------------------------------------------------------------------------------
# the per-technique pyramid


def technique_grid(layer_names):
    """Rows [(k, [base names])] of the technique pyramid present in `layer_names` (NAME.weighted
    ...): row k holds s = 0..k light vertices (t = k + 1 - s camera vertices), then merging at
    camera vertex t = 2..k."""
    bases = {n.rsplit(".", 1)[0] for n in layer_names if "." in n}
    ks = sorted({int(m.group(1)) for b in bases for m in [re.match(r"k(\d+)\.", b)] if m})
    rows = []
    for k in ks:
        names = [f"k{k}.s{s}t{k + 1 - s}" for s in range(k + 1)] + [
            f"k{k}.merge_t{t}" for t in range(2, k + 1)
        ]
        names = [n for n in names if n in bases]
        if names:
            rows.append((k, names))
    return rows


def _technique_title(name):
    k, tech = name.split(".", 1)
    if tech.startswith("merge_t"):
        return f"path length {k[1:]}: merging at camera vertex t = {tech[7:]}"
    s, t = re.match(r"s(\d+)t(\d+)", tech).groups()
    what = {"0": "the camera path hits the light", "1": "next-event estimation"}.get(
        s, "a vertex connection"
    )
    if t == "1":
        what = "light tracing (connection to the camera)"
    return f"path length {k[1:]}: s = {s} light, t = {t} camera vertices, {what}"


def pyramid_viewer(vid, files, prefix, image, layers, exposure=0.0):
    """Viewer spec of a render and its technique layers ({NAME.weighted: img, NAME.unweighted: img,
    ...})."""
    kinds = [
        k
        for k in ("weighted", "unweighted", "variance")
        if any(n.endswith("." + k) for n in layers)
    ]
    h, w = np.shape(image)[:2]
    final = files.add(f"{prefix}/image", image=image)
    entries = [
        dict(
            key="image",
            label="image",
            title="the rendered image (sum of every technique, weighted)",
            frames=[final],
        )
    ]
    grid = [dict(label="image", entries=[0])]
    for k, names in technique_grid(layers):
        row = []
        for n in names:
            frames = [
                files.add(f"{prefix}/{n}.{kind}", image=layers[f"{n}.{kind}"])
                if f"{n}.{kind}" in layers
                else None
                for kind in kinds
            ]
            label = n.split(".", 1)[1].replace("merge_", "m ")
            row.append(len(entries))
            entries.append(dict(key=n, label=label, title=_technique_title(n), frames=frames))
        grid.append(dict(label=f"k = {k}", entries=row))
    return dict(
        id=vid,
        width=int(w),
        height=int(h),
        entries=entries,
        frames=kinds,
        frame=0,
        frame_name="layer",
        reference=None,
        masks=[],
        grid=grid,
        exposure=exposure,
    )


def _pyramid_note(kinds):
    return (
        "<p class=note>Row k holds the paths of k segments, by technique: s light and t camera "
        "vertices (s + t = k + 1; s = 0: the camera path hits the light, t = 1: light tracing), "
        "then merging at camera vertex t. <b>weighted</b>: the technique's MIS-weighted "
        "contribution (the row sums to the image's length-k part); <b>unweighted</b>: the "
        "technique's own estimate of all length-k light it can sample (weight 1). Layer kinds "
        f"here: {', '.join(kinds)}. <kbd>↑</kbd> <kbd>↓</kbd> switch kinds at the same "
        "technique, zoom and exposure.</p>"
    )


# ----------------------------------------------------------------------------------------------
# a single render


def write_render_report(path, image, metadata, layers=None, exposure=0.0, title=None):
    """`vmlab render --report PATH`: the image and its technique pyramid. Returns PATH."""
    if not path.lower().endswith((".html", ".htm")):
        raise VmlabError(f"--report: expected an .html path, got {path}")
    files = ImageFiles(path)
    layers = layers or {}
    spec = pyramid_viewer("render", files, "render", image, layers, exposure)
    title = title or f"{metadata.get('scene', 'render')} · {metadata.get('algorithm', '')}"
    facts = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in metadata.items())
    header = f"<h1>{_e(title)}</h1><div class=desc>vmlab render, written {_e(records.now())}</div>"
    sections = [
        (
            "image",
            "Image and technique layers",
            _viewer_div(spec) + (_pyramid_note(spec["frames"]) if layers else "") + KEYS,
        ),
        ("settings", "Settings", f"<dl class=facts>{facts}</dl>"),
    ]
    files.prune()
    records.write_text(path, page(title, header, sections, [spec]))
    return path


# ----------------------------------------------------------------------------------------------
# a run folder


def _duration(run):
    total = 0.0
    for s in run.get("sessions", []):
        try:
            t0 = time.mktime(time.strptime(s["start"], "%Y-%m-%dT%H:%M:%S%z"))
            t1 = time.mktime(time.strptime(s["end"], "%Y-%m-%dT%H:%M:%S%z"))
        except (KeyError, ValueError, TypeError):
            continue
        total += t1 - t0
    return total


def _run_section(run_dir, run, cfg):
    git = run.get("git") or {}
    commit = git.get("commit") or git.get("note") or "unknown"
    if git.get("dirty"):
        commit += " (uncommitted changes)"
    sessions = run.get("sessions", [])
    prog = run.get("progress") or {}
    facts = [
        ("status", run.get("status", "?")),
        ("commit", commit),
        ("started", run.get("start_time", "?")),
        ("ended", run.get("end_time", "–")),
        (
            "render sessions",
            f"{len(sessions)}, {_duration(run):.0f} s in all"
            + (" (resumed)" if len(sessions) > 1 else ""),
        ),
        (
            "checkpoints",
            f"{prog.get('checkpoints_done', '?')} of {prog.get('checkpoints_total', '?')}",
        ),
        ("scenes", ", ".join(s.key for s in cfg.scenes)),
        ("methods", ", ".join(f"{m.name} ({m.algorithm})" for m in cfg.methods)),
        ("resolution", "x".join(str(v) for v in cfg.resolution)),
        ("repetitions", f"{cfg.repetitions} (seeds {cfg.seed}..{cfg.seed + cfg.repetitions - 1})"),
        (
            "host",
            ", ".join(f"{k} {v}" for k, v in (run.get("host") or {}).items() if v is not None),
        ),
        ("versions", ", ".join(f"{k} {v}" for k, v in (run.get("versions") or {}).items() if v)),
    ]
    if sessions:
        facts.append(("command", " ".join(sessions[-1].get("command") or [])))
        facts.append(("executor", sessions[-1].get("executor", "local")))
    if run.get("error"):
        facts.append(("error", run["error"]))
    if run.get("analysis"):
        facts.append(("analysis", run["analysis"]))
    out = (
        "<dl class=facts>"
        + "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in facts)
        + "</dl>"
    )
    for name, label in (
        ("config.toml", "config as given"),
        ("config.resolved.toml", "resolved config (every default, sweeps expanded)"),
    ):
        p = os.path.join(run_dir, name)
        if os.path.isfile(p):
            with open(p, encoding="utf-8") as f:
                out += (
                    f"<details><summary>{_e(label)}: {_e(name)}</summary>"
                    f"<pre>{_e(f.read())}</pre></details>"
                )
    return out


def _fits_section(fits, cfg):
    if not fits:
        return "<p class=note>No fits yet (<code>vmlab fit RUN_DIR</code> writes fits.json).</p>"
    rows = []
    for rec in fits:
        th = rec.get("theory_slope")
        th_note = ""
        if th is None and rec.get("theory_slope_merging") is not None:
            th, th_note = rec["theory_slope_merging"], " (merging-only paths)"
        for mask, r in [("all", rec)] + sorted(rec.get("masks", {}).items()):
            ci = r.get("ci")
            cls = ""
            if ci and th is not None and not th_note:
                cls = "agree" if ci[0] <= th <= ci[1] else "disagree"
            win = rec.get("window")
            rows.append(
                f"<tr class='{'mask' if mask != 'all' else ''}'><td>{_e(rec['scene'])}</td>"
                f"<td>{_e(rec['method'])}</td>"
                f"<td>{_e(mask)}</td><td class='num {cls}'>{_e(_slope(r.get('slope'), ci))}</td>"
                f"<td class=num>{_e(_num(th, '{:+.2f}') + th_note)}</td>"
                f"<td class=num>{_e(_slope(r.get('variance_slope'), r.get('variance_ci')))}</td>"
                f"<td class=num>{_e(_slope(r.get('bias2_slope'), r.get('bias2_ci')))}</td>"
                f"<td class=num>{_e(_slope(r.get('trimmed_slope'), r.get('trimmed_ci')))}</td>"
                f"<td class=num>{_e('–' if not win else f'{win[0]:g}–{win[1]:g}')}</td>"
                f"<td class=num>{_e(rec.get('repetitions'))}</td></tr>"
            )
    level = f"{100 * cfg.fit.confidence:g} %"
    out = (
        "<p class=note>log y = c + s log N by least squares over the window; intervals: "
        + level
        + " bootstrap over repetitions. Green: theory inside the MSE interval, amber: outside. "
        f"Trimmed: the worst {100 * cfg.trim:g} % of pixel errors dropped.</p>"
        "<div class=scroll><table><thead><tr><th>scene</th><th>method</th>"
        f"<th>mask</th><th>MSE slope [{level}]</th><th>theory</th><th>variance slope</th>"
        "<th>bias² slope</th>"
        "<th>trimmed MSE slope</th><th>window</th><th>reps</th></tr></thead><tbody>"
        + "".join(rows)
        + "</tbody></table></div>"
    )
    warns = fit_warnings(fits)
    if warns:
        out += (
            f"<details><summary>{len(warns)} warning{'s' if len(warns) > 1 else ''} of the fit"
            "</summary>"
            "<ul class=warnings>" + "".join(f"<li>{_e(w)}</li>" for w in warns) + "</ul></details>"
        )
    return out


def _errors_section(ensemble, cfg):
    """Mean errors at each method's last checkpoint, per scene and mask."""
    rows = []
    for scene in cfg.scenes:
        for m in cfg.methods:
            es = [e for e in ensemble if e["scene"] == scene.key and e["method"] == m.name]
            if not es:
                continue
            last = max(e["checkpoint"] for e in es)
            for e in es:
                if e["checkpoint"] != last:
                    continue
                rows.append(
                    f"<tr class='{'mask' if e['mask'] != 'all' else ''}'><td>{_e(scene.key)}</td>"
                    f"<td>{_e(m.name)}</td><td>{_e(e['mask'])}</td>"
                    f"<td class=num>{_e(m.checkpoints.label(last))}</td>"
                    + "".join(
                        f"<td class=num>{_e(_num(e.get(k)))}</td>"
                        for k in ("mse", "mse_stderr", "relmse", "variance", "bias2", "noise_floor")
                    )
                    + "</tr>"
                )
    if not rows:
        return "<p class=note>No checkpoint finished yet.</p>"
    return (
        "<p class=note>Means over repetitions at each method's last checkpoint (ensemble.csv); the "
        "noise floor is the MSE a perfect image would show against this reference.</p>"
        "<table><thead><tr><th>scene</th>"
        "<th>method</th><th>mask</th><th>checkpoint</th><th>MSE</th><th>± std. err.</th>"
        "<th>relMSE</th>"
        "<th>variance</th><th>bias²</th><th>noise floor</th></tr></thead><tbody>"
        + "".join(rows)
        + "</tbody></table>"
    )


def _plots_section(run_dir, cfg):
    d = os.path.join(run_dir, "plots")
    pngs = sorted(f for f in os.listdir(d) if f.endswith(".png")) if os.path.isdir(d) else []
    if not pngs:
        return "<p class=note>No plots (<code>vmlab plot RUN_DIR</code> draws them).</p>"
    order = ["error-N", "error-time", "variance-bias", "insets", "sweep", "slope-alpha"]

    def key(f):
        kind = next((k for k in order if f.startswith(k + "-") or f == k + ".png"), "")
        return (order.index(kind) if kind else len(order), f)

    def fig(f):
        kind = next((k for k in PLOT_CAPTIONS if f.startswith(k)), None)
        cap = f[:-4] + (": " + PLOT_CAPTIONS[kind] if kind else "")
        src = "plots/" + quote(f)
        return (
            f'<figure><a href="{src}"><img src="{src}" alt="{_e(f)}" loading=lazy></a>'
            f"<figcaption>{_e(cap)}</figcaption></figure>"
        )

    out = ""
    used = set()
    for scene in cfg.scenes:
        mine = sorted((f for f in pngs if f.endswith(f"-{scene.key}.png")), key=key)
        used.update(mine)
        if mine:
            out += (
                f"<h3>{_e(scene.key)}</h3><div class=plots>"
                + "".join(fig(f) for f in mine)
                + "</div>"
            )
    rest = sorted((f for f in pngs if f not in used), key=key)
    if rest:
        out += "<h3>All scenes</h3><div class=plots>" + "".join(fig(f) for f in rest) + "</div>"
    return out


def _scene_viewer(run_dir, cfg, scene, files, metrics, ref_info):
    ref_path = reference_image(run_dir, scene.key)
    entries = []
    # every checkpoint any method has, in order; a method's frame is None where it has none
    cps = sorted({(m.checkpoints.kind, v) for m in cfg.methods for v in m.checkpoints.values})
    labels = [Checkpoints(kind, ()).label(v) for kind, v in cps]
    info, rc = ref_info.get(scene.key) or {}, cfg.reference
    given = rc.files.get(scene.key)
    ref_note = (
        os.path.basename(given) if given else f"{rc.algorithm}, {rc.iterations} iterations"
    ) + f", noise floor (MSE) {_num((info.get('noise_floor') or {}).get('all'))}"
    if os.path.isfile(ref_path):
        entries.append(
            dict(
                key="reference",
                label="reference",
                title=f"reference: {ref_path}",
                frames=[files.add(f"references/{scene.key}", source=ref_path, note=ref_note)],
            )
        )
    for m in cfg.methods:
        frames = []
        for kind, v in cps:
            p = checkpoint_image(run_dir, scene.key, m.name, kind, v)
            if kind != m.checkpoints.kind or v not in m.checkpoints.values or not os.path.isfile(p):
                frames.append(None)
                continue
            row = metrics.get((scene.key, m.name, v))
            note = None
            if row:
                note = (
                    f"repetition 0: {row.get('iterations')} iterations, "
                    f"{_num(row.get('time_s'))} s, "
                    f"MSE {_num(row.get('mse'))}, relMSE {_num(row.get('relmse'))}"
                )
            frames.append(
                files.add(
                    f"images/{scene.key}/{m.name}/{ckpt_tag(kind, v)}",
                    source=p,
                    note=note,
                    mse=row.get("mse") if row else None,
                )
            )
        if any(frames):
            entries.append(
                dict(key=m.name, label=m.label, title=f"{m.name}: {m.algorithm}", frames=frames)
            )
    if not entries:
        return None
    w, h = cfg.resolution
    masks = [dict(name=mk.name, rect=list(mk.rect)) for mk in cfg.masks_for(scene.key)]
    return dict(
        id=f"scene-{scene.key}",
        width=int(w),
        height=int(h),
        entries=entries,
        frames=labels,
        frame=len(labels) - 1,
        frame_name="checkpoint",
        reference=0 if entries[0]["key"] == "reference" else None,
        masks=masks,
        exposure=cfg.plots.exposure,
    )


def write_report(run_dir, techniques=(), log=print):
    """Write RUN_DIR/report.html from whatever the run folder holds now; returns its path.

    `techniques`: EXR files with technique layers (`vmlab render --techniques`) shown as pyramids,
    after the run's own (RUN_DIR/techniques/SCENE/METHOD.exr, from the config's
    [technique_images])."""
    run_dir = os.path.abspath(run_dir)
    cfg_path = os.path.join(run_dir, "config.resolved.toml")
    if not os.path.isfile(cfg_path):
        raise VmlabError(f"{run_dir}: not a run folder (no config.resolved.toml)")
    cfg = load_config(cfg_path, check_files=False)
    techniques = sorted(glob.glob(os.path.join(run_dir, "techniques", "*", "*.exr"))) + list(
        techniques
    )
    run = records.read_json(os.path.join(run_dir, "run.json"), default={})
    fits = records.read_json(os.path.join(run_dir, "fits.json"), default=[])
    ensemble = records.read_csv(os.path.join(run_dir, "ensemble.csv"))
    for e in ensemble:
        e["scene"], e["method"], e["mask"] = str(e["scene"]), str(e["method"]), str(e["mask"])
    metrics = {
        (str(r["scene"]), str(r["method"]), r["checkpoint"]): r
        for r in records.read_csv(os.path.join(run_dir, "metrics.csv"))
        if r.get("repetition") == 0
    }
    ref_info = records.read_json(os.path.join(run_dir, "references.json"), default={})
    path = os.path.join(run_dir, "report.html")
    files = ImageFiles(path)

    viewers, images = [], ""
    for scene in cfg.scenes:
        spec = _scene_viewer(run_dir, cfg, scene, files, metrics, ref_info)
        if spec:
            viewers.append(spec)
            images += f"<h3>{_e(scene.key)}</h3>" + _viewer_div(spec)
    if not viewers:
        images = "<p class=note>No images yet.</p>"
    else:
        images = (
            (
                "<p class=note>Repetition 0 of each method at the chosen checkpoint, against the "
                "reference. Relative error: per pixel sqrt(mean over RGB of (I − R)² / (R² + ε)), "
                f"ε = {cfg.rel_epsilon:g} (the relMSE of docs/experiments.md), false colour on a "
                "log scale. "
                "Difference: I − R, red brighter, blue darker.</p>"
            )
            + images
            + KEYS
        )
    # images first: researchers compare renders by eye before they read numbers
    sections = [
        ("run", "Run", _run_section(run_dir, run, cfg)),
        ("images", "Images", images),
        ("fits", "Fitted slopes", _fits_section(fits, cfg)),
        ("plots", "Plots", _plots_section(run_dir, cfg)),
        ("errors", "Errors", _errors_section(ensemble, cfg)),
    ]
    tech_html = ""
    for i, t in enumerate(techniques):
        image, meta, layers = read_exr(t, with_layers=True)
        if not technique_grid(layers):
            raise VmlabError(
                f"--techniques: {t} has no technique layers "
                "(write them with vmlab render --techniques)"
            )
        spec = pyramid_viewer(
            f"techniques-{i}", files, f"techniques/{i}", image, layers, cfg.plots.exposure
        )
        viewers.append(spec)
        tech_html += (
            f"<h3>{_e(os.path.basename(t))}</h3>"
            + _viewer_div(spec)
            + _pyramid_note(spec["frames"])
        )
    if tech_html:
        sections.append(("techniques", "Technique layers", tech_html + KEYS))

    status = run.get("status", "unknown")
    header = (
        f"<h1>{_e(cfg.name)}<span class='badge {_e(status)}'>{_e(status)}</span></h1>"
        f"<div class=desc>{_e(cfg.description.strip()) if cfg.description else ''}</div>"
        f"<div class=note>{_e(run_dir)} · report written {_e(records.now())}</div>"
    )
    files.prune()
    records.write_text(
        path, page(f"vmlab · {cfg.name}", header, sections, viewers, cfg.rel_epsilon)
    )
    log(f"vmlab: wrote {path}")
    return path
