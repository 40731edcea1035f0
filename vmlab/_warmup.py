"""A cold start compiles a render's kernels in two processes at once.

numba compiles one function at a time per process (a global lock), and a cold render of
pt compiles about 15 CPU seconds of kernels, vcm about 25 on a box (more on a scene with
textures or Mitsuba's BSDFs; docs/performance.md). On a cold cache the first render of a
process therefore splits the compilation units it needs (engine.parts_needed, for the scene's
engine.scene_features; the ones engine.missing reports) between a helper process and itself
(`split`), compiles its share, waits for the helper, and then loads the helper's kernels
from the shared on-disk cache (_numba_cache.py). If the helper fails, the render compiles
the rest itself as usual.
"""

import os
import subprocess
import sys

_done = set()  # the parts this process has warmed up


def split(parts):
    """(the helper's parts, this process's parts) of a cold start that needs `parts`.

    Balanced by measured compile time (docs/performance.md): the light pass (which compiles
    `scatter` too) is about half of a bidirectional algorithm's and goes to the helper alone
    (cold vcm, CPU s of helper / render: 20.5 / 16.7 and 21.3 / 17.1 with camera_hit in the
    helper too, 17.0 / 16.9 and 19.3 / 19.7 without). Without a light pass (pt) the helper takes
    scatter with the primary and closest-hit rays, and this process camera_hit and next-event
    estimation, which share most of their callees (the BSDF's evaluation, lights, textures), so
    neither compiles them twice (cold pt 12.0 s against 12.5-12.9 s with camera_hit and scatter in
    the helper, 15.7 s with camera_hit alone)."""
    if tuple(parts) == ("light",):
        return ("scatter",), ("light",)  # light tracing: the light pass's scatter beside the rest
    helper = ("light",) if "light" in parts else ("camera_generate", "trace", "scatter")
    helper = tuple(p for p in helper if p in parts)
    mine = tuple(p for p in parts if p not in helper and not (p == "scatter" and "light" in helper))
    return helper, mine


def ensure(settings, features=(False, False)):
    """Before the first render of this process: on a cold cache, compile what the render needs
    in two processes, for a scene with these features (engine.scene_features)."""
    from .engine import compile_kernels, mis_variants, missing, parts_needed

    variants = mis_variants(settings)  # uniform and / or per-pixel merge factors (engine/mis.py)
    features = tuple(bool(f) for f in features)
    needed = parts_needed(settings.algorithm, settings.techniques)
    units = {(p, v, features) for p in needed for v in variants}
    if _done.issuperset(units) or os.environ.get("VMLAB_NO_WARMUP"):
        return
    _done.update(units)
    helper_parts, mine = split(missing(needed, variants, features))
    if not helper_parts or not mine:
        return  # nothing to overlap: the render compiles what is missing
    helper = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from vmlab.engine import compile_kernels; "
            f"compile_kernels(parts={helper_parts!r}, variants={variants!r}, "
            f"features={features!r})",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ),
    )
    try:
        compile_kernels(parts=mine, variants=variants, features=features)
    finally:
        try:
            helper.wait(timeout=300)
        except subprocess.TimeoutExpired:
            helper.kill()
