"""A cold start compiles a render's kernels in two processes at once.

numba compiles one function at a time per process (a global lock), and a cold render of
pt compiles about 15 CPU seconds of kernels, vcm about 25 on a box (more on a scene with
textures or Mitsuba's BSDFs; docs/performance.md). On a cold cache the first render of a
process therefore splits the compilation units it needs (engine.parts_needed, for the scene's
engine.scene_features; the ones engine.missing reports) between a helper process and itself
(`split`), compiles its share, waits for the helper, and then loads the helper's kernels
from the shared on-disk cache (_numba_cache.py). If the helper fails, the render compiles
the rest itself as usual. A film with a reconstruction filter other than the box (an imported
Mitsuba film's default gaussian; film.py) adds two splat kernels (`filter_calls`), compiled in
this process's share.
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


def filter_calls(light_tracing, camera):
    """The kernels a film with a reconstruction filter adds (film.py), each as (kernel, *args)
    with the argument types a render passes, called on an empty range: light tracing's
    splat_filtered, the camera pass's splat_camera. Their types depend on neither the scene's
    features nor the MIS variant, nor on the filter's type (film.FilmFilter is its table)."""
    from .engine.camerapass import splat_camera
    from .engine.compile import _tiny
    from .engine.lightpass import splat_filtered
    from .engine.state import FilmArrays, camera_splats
    from .film import ReconstructionFilter, film_filter

    _, _, cam, prm, film = _tiny()
    rfilter = film_filter(ReconstructionFilter.make("gaussian"), 4, 4)
    filtered = FilmArrays(film.sum, film.layers, rfilter)
    return ([(splat_filtered, filtered, camera_splats(0), rfilter)] if light_tracing else []) + (
        [(splat_camera, filtered, film, rfilter, cam, prm)] if camera else []
    )


def _filter_kernels(settings, filtered):
    """(light tracing's, the camera pass's) filtered splats: whether the render uses each and
    numba's cache does not hold it yet."""
    from ._numba_internals import cached_signatures
    from .engine.camerapass import splat_camera
    from .engine.lightpass import splat_filtered

    if not filtered:
        return False, False
    techniques, _, light_only = settings.enabled
    return (
        "lt" in techniques and not cached_signatures(splat_filtered),
        not light_only and not cached_signatures(splat_camera),
    )


def ensure(settings, features=(False, False), filtered=False):
    """Before the first render of this process: on a cold cache, compile what the render needs
    in two processes, for a scene with these features (engine.scene_features) and, `filtered`,
    a film with a reconstruction filter (filter_calls, compiled in this process's share)."""
    from .engine import compile_kernels, mis_variants, missing, parts_needed

    variants = mis_variants(settings)  # uniform and / or per-pixel merge factors (engine/mis.py)
    features = tuple(bool(f) for f in features)
    needed = parts_needed(settings.algorithm, settings.techniques)
    units = {(p, v, features) for p in needed for v in variants}
    units |= {("filtered",)} if filtered else set()
    if _done.issuperset(units) or os.environ.get("VMLAB_NO_WARMUP"):
        return
    _done.update(units)
    helper_parts, mine = split(missing(needed, variants, features))
    if not helper_parts or not mine:
        return  # nothing to overlap: the render compiles what is missing
    splats = _filter_kernels(settings, filtered)
    splats = filter_calls(*splats) if any(splats) else ()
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
        for kernel, *args in splats:
            kernel(0, 0, *args)  # an empty range: compiles for these types, runs nothing
    finally:
        try:
            helper.wait(timeout=300)
        except subprocess.TimeoutExpired:
            helper.kill()
