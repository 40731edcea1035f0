"""A cold start compiles the two passes' kernels in two processes at once.

numba compiles one function at a time per process (a global lock), and a bidirectional
render needs both the light pass's and the camera pass's kernels: about 6 s and 12 s of
compilation here. On a cold cache (no compiled camera_hit for these sources) the first
render therefore starts a helper process that compiles the light pass by tracing a 4x4
image, compiles the camera pass itself the same way, waits for the helper, and then loads
the light kernels from the shared on-disk cache (_numba_cache.py). Kernel types do not
depend on the scene or the resolution, so the tiny renders compile exactly what the real
one needs; if the helper fails, the render compiles the rest itself as usual.
"""
import glob
import os
import subprocess
import sys

_done = False
WARMUP_SCENE = "cbox-spheres-ceiling"


def cold():
    import numba

    return not glob.glob(os.path.join(numba.config.CACHE_DIR, "**", "camerapass.camera_hit-*.nbi"), recursive=True)


def _tiny(algorithm="vcm"):
    from .render import Renderer

    return Renderer(WARMUP_SCENE, algorithm=algorithm, resolution=4)


def light_half():
    from .engine.lightpass import build_merge_grid, trace_light_paths

    r = _tiny()
    prm = r.params(1)
    lv = trace_light_paths(r.accel, r.scene.arrays, r.cam, prm, r.film.sum, r.film.layers)
    build_merge_grid(r.scene.arrays, lv, prm.radius2 ** 0.5)


def camera_half():
    from .engine.camerapass import trace_camera_paths
    from .engine.lightpass import build_merge_grid, empty_vertices

    r = _tiny()
    prm = r.params(1)
    lv = empty_vertices(prm.n_light)
    grid = build_merge_grid(r.scene.arrays, lv, prm.radius2 ** 0.5)
    trace_camera_paths(r.accel, r.scene.arrays, r.cam, prm, r.film.sum, r.film.layers, lv, grid)


def ensure(needs_light):
    """Before the first bidirectional render of this process: on a cold cache, compile both
    passes in parallel (the light pass in a helper process when needs_light)."""
    global _done
    if _done:
        return
    _done = True
    if os.environ.get("VMLAB_NO_WARMUP") or not cold():
        return
    helper = None
    if needs_light:
        helper = subprocess.Popen([sys.executable, "-c", "import vmlab._warmup as w; w.light_half()"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
    try:
        camera_half()
    finally:
        if helper is not None:
            try:
                helper.wait(timeout=300)
            except subprocess.TimeoutExpired:
                helper.kill()
