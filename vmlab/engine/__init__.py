"""One engine for every algorithm: an iteration is light pass -> merge grid -> camera pass.

Which stages run, and which MIS terms are switched on, follows from the enabled
techniques (see params.py); the stages themselves never branch on the algorithm's name.
Each algorithm of params.ALGORITHMS names its integrator here: `bidirectional` (every
technique subset), `light_tracing` (the light pass alone) and `eye_light` (a preview).
What a render compiles, and whether numba's cache holds it, is compile.py's.
"""

import numpy as np

from ..mergegrid import empty_grid
from .camerapass import trace_camera_paths
from .common import layer_names
from .compile import (
    PARTS,
    compile_kernels,
    compiled,
    mis_variants,
    missing,
    parts_needed,
    scene_features,
)
from .eyelight import trace_eye_light
from .lightpass import build_merge_grid, trace_light_paths
from .params import (
    ALGORITHMS,
    SCHEDULES,
    TECHNIQUES,
    make_params,
    merges,
    merging_only,
    radius_at,
    resolve_techniques,
)
from .sppm import Sppm, SppmRadii
from .state import MERGE_RECORD, FilmArrays, light_vertices
from .variance import VarianceAware


def bidirectional(accel, sc, cam, prm, film, pm=None):
    """light pass -> merge grid -> camera pass; returns the number of light vertices stored.
    pm: per-pixel MIS constants and radii (state.PixelMis; None: uniform). The grid's cells fit
    the largest radius; each camera vertex filters by its pixel's."""
    needs_light = prm.en_lt > 0 or prm.en_conn > 0 or prm.en_merge > 0
    lv = (
        trace_light_paths(accel, sc, cam, prm, film, pm)
        if needs_light
        else light_vertices(0, prm.n_light, pixel=pm is not None)
    )
    r = prm.radius if pm is None else max(prm.radius, float(np.sqrt(pm.radius2.max())))
    grid = build_merge_grid(sc, lv, r) if prm.en_merge > 0 else empty_grid(prm.radius, MERGE_RECORD)
    trace_camera_paths(accel, sc, cam, prm, film, lv, grid, pm=pm)
    return len(lv.path)


def light_tracing(accel, sc, cam, prm, film):
    """Traditional light tracing: the light pass alone, every vertex connected to the camera."""
    return len(trace_light_paths(accel, sc, cam, prm, film).path)


def eye_light(accel, sc, cam, prm, film):
    trace_eye_light(accel, sc, cam, prm, film)
    return 0


INTEGRATORS = {
    "bidirectional": bidirectional,
    "light_tracing": light_tracing,
    "eye_light": eye_light,
    "sppm": Sppm,
}


def integrator(
    algorithm,
    n_pixels=None,
    r1=None,
    alpha=None,
    radius_mode="global",
    mis="power",
    pilot=4,
    params=None,
):
    """The iteration function of an algorithm: f(accel, sc, cam, prm, film) -> light vertices
    stored. A sequential algorithm (ALGORITHMS[...]["sequential"], e.g. sppm, or bpm/vcm with
    radius_mode "sppm") gets an integrator object of its own that holds the render's state:
    n_pixels, r1 and alpha set it up. mis "variance": an object that keeps its pilot's per-pixel
    factors; params(i) gives the render's Params of iteration i (its pilot may render iterations
    aside)."""
    if radius_mode == "sppm":
        return SppmRadii(n_pixels, r1, alpha)
    if mis == "variance":
        return VarianceAware(n_pixels, pilot, params)
    make = INTEGRATORS[ALGORITHMS[algorithm]["integrator"]]
    if ALGORITHMS[algorithm].get("sequential"):
        return make(n_pixels, r1, alpha)
    return make


def sequential(algorithm):
    """Does iteration i of the algorithm depend on iterations 1 .. i - 1 (so no chunk can run
    elsewhere)? algorithm: its name, or RenderSettings (whose radius_mode "sppm" makes bpm and vcm
    sequential)."""
    if not isinstance(algorithm, str):
        if getattr(algorithm, "radius_mode", "global") == "sppm":
            return True
        algorithm = algorithm.algorithm
    return bool(ALGORITHMS[algorithm].get("sequential"))


__all__ = [
    "ALGORITHMS",
    "INTEGRATORS",
    "PARTS",
    "SCHEDULES",
    "TECHNIQUES",
    "FilmArrays",
    "compile_kernels",
    "compiled",
    "missing",
    "mis_variants",
    "parts_needed",
    "scene_features",
    "integrator",
    "layer_names",
    "make_params",
    "merges",
    "merging_only",
    "radius_at",
    "resolve_techniques",
    "sequential",
]
