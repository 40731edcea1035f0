"""The layout of a run folder: where each stored file lives. Written by the steps of the pipeline
(pipeline.py), read by the later ones, so none of them needs another's code to find a file.

    RUN/config.toml, config.resolved.toml, run.json, metrics.csv, references.json
    RUN/references/SCENE.exr                        the reference image (and its variance layer)
    RUN/images/SCENE/METHOD/TAG.exr                 the mean image at each checkpoint
    RUN/state/SCENE/METHOD/repNNN/                  resumable state: running sums, img-TAG.npy
    RUN/techniques/SCENE/METHOD.exr                 technique layers ([technique_images])
    TAG = N000256 (iterations) or t0000032.000s (seconds of render time)
"""

import os

from .metrics import METRICS, column

TIMED = ("efficiency",)  # metrics.csv columns derived from the render time as well as the image

# metrics.csv: one row per finished checkpoint, these columns (then METRICS per mask, finished_at);
# time_s is wall seconds, cpu_s process CPU seconds of the render (clock.py)
BASE_COLUMNS = (
    "scene",
    "method",
    "repetition",
    "seed",
    "checkpoint",
    "stop",
    "iterations",
    "time_s",
    "cpu_s",
)


def ckpt_tag(kind, value):
    """The file-name tag of a checkpoint: N000256 (iterations) or t0000032.000s (seconds)."""
    return f"N{int(value):06d}" if kind == "iterations" else f"t{float(value):010.3f}s"


def run_dir_paths(out):
    return dict(
        run=os.path.join(out, "run.json"),
        metrics=os.path.join(out, "metrics.csv"),
        refs=os.path.join(out, "references.json"),
        state=os.path.join(out, "state"),
        images=os.path.join(out, "images"),
        references=os.path.join(out, "references"),
    )


def state_dir(out, scene, method, rep):
    return os.path.join(out, "state", scene, method, f"rep{rep:03d}")


def reference_image(out, scene):
    return os.path.join(out, "references", f"{scene}.exr")


def checkpoint_image(out, scene, method, kind, value):
    return os.path.join(out, "images", scene, method, f"{ckpt_tag(kind, value)}.exr")


def checkpoint_array(out, scene, method, rep, kind, value):
    """The per-repetition image saved at a checkpoint (state/.../img-TAG.npy)."""
    return os.path.join(state_dir(out, scene, method, rep), f"img-{ckpt_tag(kind, value)}.npy")


def technique_image(out, scene, method):
    return os.path.join(out, "techniques", scene, f"{method}.exr")


def rerun_hint(run_dir):
    """How to have a damaged file of the run folder written again: a rerun of the experiment, whose
    steps rewrite their files and keep the finished checkpoints."""
    return (
        f"run `vmlab experiment {os.path.join(run_dir, 'config.toml')} --out {run_dir}` to write "
        "it again (finished work is kept)"
    )


def metric_columns(cfg):
    """The columns of metrics.csv for an experiment config."""
    cols = list(BASE_COLUMNS) + list(METRICS) + list(TIMED)
    for m in cfg.masks:
        cols += [column(k, m.name) for k in METRICS + TIMED]
    return cols + ["finished_at"]
