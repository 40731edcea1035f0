"""One engine for every algorithm: an iteration is light pass -> merge grid -> camera pass.

Which stages run, and which MIS terms are switched on, follows from the enabled
techniques (see params.py); the stages themselves never branch on the algorithm's name.
Each algorithm of params.ALGORITHMS names its integrator here: `bidirectional` (every
technique subset), `light_tracing` (the light pass alone) and `eye_light` (a preview), all three
in iteration.py, or a sequential one (sppm.py, variance.py).
"""

from ..layout import MERGE_RECORD
from ..mergegrid import empty_grid
from .common import layer_names
from .iteration import bidirectional, eye_light, light_tracing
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
from .state import FilmArrays, light_vertices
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


# The compilation units of a cold start (_warmup.py runs them in two processes): the light pass as a
# whole (with the merge grid), traced on a tiny scene, and each camera-pass stage on its own, called
# with an empty range and the argument types a render passes (nothing runs; tests/test_warmup.py
# checks the types). "camera_nee" is camera_connect without light vertices (next-event estimation
# alone: pt), which compiles none of the connections' code (camerapass.camera_connect).
CAMERA_PARTS = (
    "camera_generate",
    "trace",
    "camera_hit",
    "camera_merge",
    "gather",
    "camera_connect",
    "camera_nee",
    "scatter",
)
PARTS = ("light",) + CAMERA_PARTS


def parts_needed(algorithm, techniques=None):
    """The compilation units a render of the algorithm needs (PARTS; none for the eye-light
    preview)."""
    kind = ALGORITHMS[algorithm]["integrator"]
    enabled, _, _ = resolve_techniques(algorithm, techniques)
    if kind == "eye_light":
        return ()
    if kind == "light_tracing":
        return ("light",)
    parts = ["camera_generate", "trace", "camera_hit", "scatter"]
    if kind == "sppm" or {"lt", "conn", "merge"} & set(enabled):
        parts.append("light")
    if "merge" in enabled:
        parts.append("gather" if kind == "sppm" else "camera_merge")
    if "conn" in enabled:
        parts.append("camera_connect")
    elif "nee" in enabled:
        parts.append("camera_nee")
    return tuple(p for p in PARTS if p in parts)


def scene_features(sc):
    """The kernel types a scene's arrays ask for: (textured, mitsuba), whether some material is
    textured (sub-path states then carry resolved material rows) and whether some uses Mitsuba's
    BSDF models (SceneArrays.mitsuba_rows). A kernel compiled without one compiles none of its code
    (bsdf.py, kernels/texture.py), so the boxes of the literature compile a fraction of what a
    Mitsuba scene does."""
    return sc.mat_tex.shape[0] > 0, sc.mitsuba_rows is not None


def with_features(sc, features):
    """Scene arrays sc with the types of a scene that has these features (scene_features) and the
    same content: a texture table in which no material is textured, an empty list of Mitsuba
    rows."""
    import numpy as np

    from ..layout import N_SLOTS

    textured, mitsuba = features
    if textured and sc.mat_tex.shape[0] == 0:
        mat_tex = np.full((len(sc.mats), N_SLOTS + 1), -1, np.int32)
        mat_tex[:, N_SLOTS] = 0
        sc = sc._replace(mat_tex=mat_tex)
    if mitsuba and sc.mitsuba_rows is None:
        sc = sc._replace(mitsuba_rows=np.zeros(0, np.int64))
    return sc


def _tiny(features=(False, False)):
    """A tiny render's arguments (the built-in box), its types those of a scene with these
    features."""
    import numpy as np

    from ..accel import Accel
    from ..kernels.camera import camera_array
    from ..scene import load_scene

    scene = load_scene("cbox-spheres-ceiling")
    sc, accel = with_features(scene.arrays, features), Accel(scene.arrays)
    cam = camera_array(scene.camera, 4, 4)
    prm = make_params(0, 1, 10, 16, 16, TECHNIQUES, False, 2.0, 0.003 * scene.bounds[3], 0)
    film = FilmArrays(np.zeros((16, 3)), np.zeros((0, 2, 16, 3)))
    return sc, accel, cam, prm, film


def compile_kernels(
    light=True, camera=True, parts=None, variants=(False,), features=(False, False)
):
    """Compile (or load from numba's cache) the kernels of one pass or both, or of the named PARTS,
    in each of the variants (mis_variants: False uniform, True with per-pixel merge factors), for a
    scene with these features (scene_features). Kernel types depend on nothing else of the scene
    and not on the resolution, so this compiles exactly what a render needs (tests/test_warmup.py
    checks that a render afterwards compiles nothing)."""
    if parts is None:
        parts = (("light",) if light else ()) + (CAMERA_PARTS if camera else ())
    for pixel in variants:
        _compile(parts, pixel, tuple(features))


def _compile(parts, pixel, features):
    """compile_kernels of one variant (pixel: with per-pixel merge factors)."""
    import numpy as np

    from ..accel import _closest
    from .camerapass import camera_connect, camera_generate, camera_hit, camera_merge
    from .sppm import gather, sppm_state, update, update_radii
    from .state import path_state, pixel_mis
    from .vertex import scatter

    sc, accel, cam, prm, film = _tiny(features)
    textured = features[0]
    pm = pixel_mis(prm, 16) if pixel else None
    if "light" in parts:
        build_merge_grid(sc, trace_light_paths(accel, sc, cam, prm, film, pm), prm.radius)
    ps, rows, ax = path_state(16, textured, pixel), np.arange(16, dtype=np.int64), accel.query(16)
    lv, grid = light_vertices(0, 16, textured, pixel), empty_grid(prm.radius, MERGE_RECORD)
    calls = {
        "camera_generate": [(camera_generate, cam, prm, ps, pm)],
        "trace": [(_closest, ax, rows, ps.o, ps.d, ps.t, ps.prim, ps.u, ps.v)],
        "camera_hit": [(camera_hit, sc, prm, rows, ps, film, pm)],
        # the per-pixel variant's merges: SPPM radii update the radii from pm.found
        # (variance-aware MIS does not)
        "camera_merge": [(camera_merge, sc, prm, rows, ps, film, grid, pm)]
        + ([(update_radii, sppm_state(16, 1.0), 0.7, pm.found)] if pixel else []),
        "gather": [
            (gather, sc, prm, rows, ps, sppm_state(16, 1.0), grid),
            (update, sppm_state(16, 1.0), 0.7, 1.0 / 16, film.sum),
        ],
        "camera_connect": [(camera_connect, sc, prm, ax, rows, ps, lv, film, pm)],
        "camera_nee": [(camera_connect, sc, prm, ax, rows, ps, None, film, pm)],
        "scatter": [(scatter, sc, prm, ax, rows, ps, False)],
    }
    for part in parts:
        for kernel, *args in calls.get(part, ()):
            kernel(0, 0, *args)  # an empty range: compiles for these types, runs nothing


def missing(parts, variants=(False,), features=(False, False)):
    """The parts whose kernels are not in numba's on-disk cache yet (a cold start) in one of the
    variants (mis_variants) for a scene with these features (scene_features)."""
    from ..accel import _closest
    from .camerapass import camera_connect, camera_generate, camera_hit, camera_merge
    from .lightpass import light_hit
    from .sppm import gather
    from .vertex import scatter

    probe = dict(
        light=light_hit,
        camera_generate=camera_generate,
        trace=_closest,
        camera_hit=camera_hit,
        camera_merge=camera_merge,
        gather=gather,
        camera_connect=camera_connect,
        camera_nee=camera_connect,
        scatter=scatter,
    )
    textured, mitsuba = features
    return tuple(
        p
        for p in parts
        if not all(
            _cached(
                probe[p],
                dict(pixel=pixel, textured=textured, mitsuba=mitsuba, connects=_CONNECTS.get(p)),
            )
            for pixel in variants
        )
    )


# camera_connect's two compilation units: with light vertices (a LightVertices argument) or
# without (None)
_CONNECTS = {"camera_connect": True, "camera_nee": False}


def mis_variants(settings):
    """The kernel variants a render uses: False uniform (every ordinary render), True with per-pixel
    merge factors (state.PixelMis: SPPM radii; variance-aware MIS after its uniform pilot). Only
    the renders that use it compile the per-pixel variant (mis.py)."""
    if settings.radius_mode == "sppm":
        return (True,)
    return (False, True) if settings.mis == "variance" else (False,)


def _cached(kernel, wanted=None):
    """Is the kernel in numba's on-disk cache for the traits `wanted` ({trait: value}, see _traits;
    a value None, or a trait the signature cannot tell, matches any)?"""
    try:  # numba's FunctionCache of the dispatcher: an index whose source stamp matches, or nothing
        index = kernel._cache._cache_file._load_index()
    except (AttributeError, OSError):
        return False
    wanted = {k: v for k, v in (wanted or {}).items() if v is not None}
    return any(all(_traits(key[0]).get(k, v) == v for k, v in wanted.items()) for key in index)


def _traits(signature):
    """What a signature was compiled for, as far as its arguments tell: pixel (the sub-path state
    has the per-pixel coefficients, PathState.vc_b), textured (it has resolved material rows),
    mitsuba (the scene has Mitsuba's models), connects (it takes light vertices,
    state.LightVertices; False when it has a sub-path state but none)."""
    from numba.core import types

    from .state import LightVertices, PathState

    out = {}
    for t in signature:
        if not isinstance(t, types.BaseNamedTuple):
            continue
        fields = dict(zip(t.fields, t.types))
        present = {k: not isinstance(v, types.NoneType) for k, v in fields.items()}
        if "vc_b" in fields:
            out["pixel"] = present["vc_b"]
        if "row" in fields:
            out["textured"] = present["row"]
        if "mitsuba_rows" in fields:
            out["mitsuba"] = present["mitsuba_rows"]
        cls = getattr(t, "instance_class", None)
        if cls is LightVertices:
            out["connects"] = True
        elif cls is PathState:
            out.setdefault("connects", False)
    return out


def compiled():
    """True when the camera pass's kernels are in numba's on-disk cache (a warm start)."""
    from .camerapass import camera_hit

    return _cached(camera_hit)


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
