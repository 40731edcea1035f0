"""One engine for every algorithm: an iteration is light pass -> merge grid -> camera pass.

Which stages run, and which MIS terms are switched on, follows from the enabled
techniques (see params.py); the stages themselves never branch on the algorithm's name.
Each algorithm of params.ALGORITHMS names its integrator here: `bidirectional` (every
technique subset), `light_tracing` (the light pass alone) and `eye_light` (a preview), all three
in iteration.py, or a sequential one (sppm.py, variance.py).
What a render compiles, and whether numba's cache holds it, is compile.py's.
"""

import functools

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
from .iteration import bidirectional, eye_light, light_tracing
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
from .state import FilmArrays
from .variance import VarianceAware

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
    heuristic=None,
):
    """The iteration function of an algorithm: f(accel, sc, cam, prm, film) -> light vertices
    stored. A sequential algorithm (ALGORITHMS[...]["sequential"], e.g. sppm, or bpm/vcm with
    radius_mode "sppm") gets an integrator object of its own that holds the render's state:
    n_pixels, r1 and alpha set it up. mis "variance": an object that keeps its pilot's per-pixel
    factors; params(i) gives the render's Params of iteration i (its pilot may render iterations
    aside). heuristic: a user's MIS heuristic, compiled (vmlab/extend/heuristics.py; mis its
    reference), for the bidirectional integrator."""
    if heuristic is not None:
        return functools.partial(bidirectional, heuristic=heuristic)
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
    sequential, as an adaptive radius schedule makes any algorithm: vmlab/extend/schedules.py)."""
    if not isinstance(algorithm, str):
        if getattr(algorithm, "radius_mode", "global") == "sppm":
            return True
        if getattr(algorithm, "schedule_keeps_state", False):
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
