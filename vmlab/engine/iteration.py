"""An iteration of the plain integrators: `bidirectional` (light pass -> merge grid -> camera pass,
every technique subset), `light_tracing` (the light pass alone) and `eye_light` (a preview).

Each is called as every integrator is, f(accel, sc, cam, prm, film) -> light vertices stored. The
sequential integrators (sppm.py's, variance.py's) build on `bidirectional`, so it lives below them
and below the engine's package (engine/__init__.py names each algorithm's integrator).
"""

import numpy as np

from ..layout import MERGE_RECORD
from ..mergegrid import empty_grid
from .camerapass import trace_camera_paths
from .eyelight import trace_eye_light
from .lightpass import build_merge_grid, trace_light_paths
from .state import light_vertices


def bidirectional(accel, sc, cam, prm, film, pm=None, heuristic=None, kernel=None):
    """light pass -> merge grid -> camera pass; returns the number of light vertices stored.
    pm: per-pixel MIS constants and radii (state.PixelMis; None: uniform). The grid's cells fit
    the largest radius; each camera vertex filters by its pixel's. heuristic: a user's MIS
    heuristic (a mis_full.HEURISTIC cfunc, with prm.mis_mode > 0; vmlab/extend/heuristics.py).
    kernel: the merge kernel (camerapass.camera_merge; None: the box)."""
    needs_light = prm.en_lt > 0 or prm.en_conn > 0 or prm.en_merge > 0
    lv = (
        trace_light_paths(accel, sc, cam, prm, film, pm, heuristic)
        if needs_light
        else light_vertices(0, prm.n_light, pixel=pm is not None)
    )
    r = prm.radius if pm is None else max(prm.radius, float(np.sqrt(pm.radius2.max())))
    grid = build_merge_grid(sc, lv, r) if prm.en_merge > 0 else empty_grid(prm.radius, MERGE_RECORD)
    trace_camera_paths(
        accel, sc, cam, prm, film, lv, grid, pm=pm, heuristic=heuristic, kernel=kernel
    )
    return len(lv.path)


def light_tracing(accel, sc, cam, prm, film):
    """Traditional light tracing: the light pass alone, every vertex connected to the camera."""
    return len(trace_light_paths(accel, sc, cam, prm, film).path)


def eye_light(accel, sc, cam, prm, film):
    trace_eye_light(accel, sc, cam, prm, film)
    return 0
