"""What a render compiles, and whether numba's on-disk cache has it: the compile machinery of a cold
start.

A render's kernels fall into compilation units (PARTS: the light pass as a whole, each camera-pass
stage on its own), each compiled in variants: the scene's features (scene_features: textures,
Mitsuba's BSDFs) and the MIS variants (mis_variants: uniform, per-pixel merge factors).
`parts_needed` names the units of an algorithm, `compile_kernels` compiles units for a variant
without rendering, `missing` asks the cache which are not there yet (from the cached signatures'
argument types, `_traits`). _warmup.py runs a cold start's units in two processes; the cache
itself (source-keyed, healed when damaged) is _numba_cache.py's, and every numba internal used
here is _numba_internals.py's.
"""

import numpy as np

from .._numba_internals import cached_signatures, named_tuple_fields
from ..accel import Accel, _closest
from ..kernels.camera import camera_array
from ..layout import MERGE_RECORD, N_SLOTS
from ..mergegrid import empty_grid
from ..scene import load_scene
from .camerapass import camera_connect, camera_generate, camera_hit, camera_merge
from .lightpass import build_merge_grid, light_hit, trace_light_paths
from .params import ALGORITHMS, TECHNIQUES, make_params, resolve_techniques
from .sppm import gather, sppm_state, update, update_radii
from .state import (
    FilmArrays,
    LightVertices,
    PathState,
    light_vertices,
    path_state,
    pixel_mis,
)
from .vertex import scatter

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

# the kernel whose cached signatures tell whether a part is compiled
_PROBES = dict(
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

# camera_connect's two compilation units: with light vertices (a LightVertices argument) or
# without (None)
_CONNECTS = {"camera_connect": True, "camera_nee": False}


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
    textured, mitsuba = features
    if textured and sc.mat_tex.shape[0] == 0:
        mat_tex = np.full((len(sc.mats), N_SLOTS + 1), -1, np.int32)
        mat_tex[:, N_SLOTS] = 0
        sc = sc._replace(mat_tex=mat_tex)
    if mitsuba and sc.mitsuba_rows is None:
        sc = sc._replace(mitsuba_rows=np.zeros(0, np.int64))
    return sc


def mis_variants(settings):
    """The kernel variants a render uses: False uniform (every ordinary render), True with per-pixel
    merge factors (state.PixelMis: SPPM radii; variance-aware MIS after its uniform pilot). Only
    the renders that use it compile the per-pixel variant (mis.py)."""
    if settings.radius_mode == "sppm":
        return (True,)
    return (False, True) if settings.mis == "variance" else (False,)


def _tiny(features=(False, False)):
    """A tiny render's arguments (the built-in box), its types those of a scene with these
    features. Any radius will do: only the types matter."""
    scene = load_scene("cbox-spheres-ceiling")
    sc, accel = with_features(scene.arrays, features), Accel(scene.arrays)
    cam = camera_array(scene.camera, 4, 4)
    prm = make_params(0, 1, 10, 16, 16, TECHNIQUES, False, 2.0, 0.01 * scene.bounds[3], 0)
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
        "camera_merge": [(camera_merge, sc, prm, rows, ps, film, grid, pm, None)]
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
    textured, mitsuba = features
    return tuple(
        p
        for p in parts
        if not all(
            _cached(
                _PROBES[p],
                dict(pixel=pixel, textured=textured, mitsuba=mitsuba, connects=_CONNECTS.get(p)),
            )
            for pixel in variants
        )
    )


def compiled():
    """True when the camera pass's kernels are in numba's on-disk cache (a warm start)."""
    return _cached(camera_hit)


def _cached(kernel, wanted=None):
    """Is the kernel in numba's on-disk cache for the traits `wanted` ({trait: value}, see _traits;
    a value None, or a trait the signature cannot tell, matches any)? A damaged index counts as
    empty (_numba_cache.py sets it aside)."""
    wanted = {k: v for k, v in (wanted or {}).items() if v is not None}
    return any(
        all(_traits(signature).get(k, v) == v for k, v in wanted.items())
        for signature in cached_signatures(kernel)
    )


def _traits(signature):
    """What a signature was compiled for, as far as its arguments tell: pixel (the sub-path state
    has the per-pixel coefficients, PathState.vc_b), textured (it has resolved material rows),
    mitsuba (the scene has Mitsuba's models), connects (it takes light vertices,
    state.LightVertices; False when it has a sub-path state but none)."""
    out = {}
    for t in signature:
        named = named_tuple_fields(t)
        if named is None:
            continue
        cls, present = named
        for trait, field in (("pixel", "vc_b"), ("textured", "row"), ("mitsuba", "mitsuba_rows")):
            if field in present:
                out[trait] = present[field]
        if cls is LightVertices:
            out["connects"] = True
        elif cls is PathState:
            out.setdefault("connects", False)
    return out
