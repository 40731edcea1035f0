"""The cold-start warm-up compiles without changing what is rendered."""

import os
import subprocess
import sys

import numpy as np
import pytest

import vmlab
from vmlab import _warmup
from vmlab.engine.compile import compiled
from vmlab.settings import RenderSettings

RENDER = (
    "import sys, numpy as np, vmlab; "
    "np.save(sys.argv[1], "
    "vmlab.render('cbox-spheres-ceiling', 'vcm', iterations=2, resolution=8, seed=3))"
)


def test_warm_cache_is_detected_and_ensure_does_nothing():
    vmlab.render("cbox-spheres-ceiling", "vcm", iterations=1, resolution=4)
    assert compiled()
    _warmup.ensure(RenderSettings(algorithm="vcm"))  # already done / warm: returns at once


def test_a_cold_cache_is_detected(tmp_path):
    """engine.compile.compiled() asks numba's own cache index: False in a process with an empty
    cache."""
    env = dict(os.environ, VMLAB_CACHE_DIR=str(tmp_path / "cache"))
    out = subprocess.run(
        [sys.executable, "-c", "from vmlab.engine.compile import compiled; print(compiled())"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert out.stdout.strip() == "False"


@pytest.mark.slow
def test_cold_start_renders_the_same_image(tmp_path):
    """A render on an empty numba cache (helper process compiling the light pass) equals a warm
    one."""
    env = dict(os.environ, VMLAB_CACHE_DIR=str(tmp_path / "cache"))
    for name in ("cold", "warm"):
        subprocess.run(
            [sys.executable, "-c", RENDER, str(tmp_path / name)], check=True, env=env, timeout=600
        )
    assert np.array_equal(np.load(tmp_path / "cold.npy"), np.load(tmp_path / "warm.npy"))
    assert np.array_equal(
        np.load(tmp_path / "warm.npy"),
        vmlab.render("cbox-spheres-ceiling", "vcm", iterations=2, resolution=8, seed=3),
    )


# In a fresh process on an empty cache: warm up, then render; print what each step compiled.
WARM_THEN_RENDER = """
import json, sys
import vmlab
from vmlab import _warmup
from vmlab._numba_internals import compilations
from vmlab.engine.compile import missing, parts_needed, scene_features
from vmlab.scene import load_scene
from vmlab.settings import RenderSettings

alg, options, scene = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
features = scene_features(load_scene(scene).arrays)
filtered = options.get("rfilter", "box") != "box"
with compilations() as compiled:
    _warmup.ensure(RenderSettings(algorithm=alg, **options), features, filtered)
    warm_up = [f.__name__ for f in compiled]
    vmlab.render(scene, alg, iterations=3, resolution=8, seed=1, **options)
names, modules = [f.__name__ for f in compiled], sorted({f.__module__ for f in compiled})
# the render's parts of which the cache holds no per-pixel variant; the modules this process
# compiled from
missing_parts = missing(parts_needed(alg), (True,), features)
print(json.dumps([warm_up, names[len(warm_up):], missing_parts, modules]))
"""

# the stage kernels of each compilation unit (engine.compile.PARTS) that are compiled nowhere else
UNIT_KERNELS = {
    "light": {"emit", "light_hit", "store_vertices", "merge_records"},
    "camera_generate": {"camera_generate"},
    "trace": {"_closest"},
    "camera_hit": {"camera_hit"},
    "camera_merge": {"camera_merge", "merge_at"},
    "gather": {"gather", "gather_at", "update"},
    "camera_connect": {"camera_connect"},
    "camera_nee": {"camera_connect"},
    "scatter": {"scatter"},
}


def _warm_then_render(tmp_path, algorithm, options=None, scene="cbox-spheres-ceiling"):
    import json

    env = dict(os.environ, VMLAB_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("VMLAB_NO_WARMUP", None)
    out = subprocess.run(
        [sys.executable, "-c", WARM_THEN_RENDER, algorithm, json.dumps(options or {}), scene],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.full
@pytest.mark.parametrize(
    "algorithm",
    [
        "vcm",
        pytest.param("pt", marks=pytest.mark.slow),
        pytest.param("lt", marks=pytest.mark.slow),
        pytest.param("ppm", marks=pytest.mark.slow),
        pytest.param("sppm", marks=pytest.mark.slow),
        pytest.param("bpt", marks=pytest.mark.slow),
    ],
)
def test_cold_warm_up_splits_the_work_and_leaves_the_render_nothing_to_compile(tmp_path, algorithm):
    """On an empty cache the warm-up compiles every kernel the render needs (the render after it
    compiles nothing: compile.compile_kernels calls them with the render's argument types), and
    this process compiles none of the stage kernels it left to the helper process."""
    from vmlab.engine.compile import parts_needed

    warm_up, render, no_per_pixel, modules = _warm_then_render(tmp_path, algorithm)
    assert render == []
    helper, mine = _warmup.split(parts_needed(algorithm))
    assert helper and mine
    for part in helper:
        assert not UNIT_KERNELS[part] & set(warm_up), (part, warm_up)
    for part in mine:
        assert UNIT_KERNELS[part] & set(warm_up), (part, warm_up)
    # a uniform render compiles no per-pixel variant (engine/mis.py); only the ray query serves both
    assert set(no_per_pixel) == set(parts_needed(algorithm)) - {"trace"}, no_per_pixel
    # a box has neither textures nor Mitsuba's BSDFs: their code is not compiled
    # (compile.scene_features)
    assert "vmlab.kernels.microfacet" not in modules and "vmlab.kernels.texture" not in modules, (
        modules
    )


@pytest.mark.slow
def test_cold_warm_up_compiles_a_mitsuba_scenes_variant(tmp_path):
    """A scene with textures and Mitsuba's BSDFs (matpreview) warms up the kernels of its features:
    the render after the warm-up compiles nothing, and this process compiled the models it uses."""
    warm_up, render, _, modules = _warm_then_render(tmp_path, "vcm", scene="matpreview")
    assert render == [] and "camera_hit" in warm_up
    assert "vmlab.kernels.microfacet" in modules and "vmlab.kernels.texture" in modules, modules


@pytest.mark.slow
@pytest.mark.parametrize("options", [{"radius_mode": "sppm"}, {"mis": "variance", "mis_pilot": 2}])
def test_cold_warm_up_compiles_the_per_pixel_variant_where_a_render_uses_it(tmp_path, options):
    """SPPM radii render with per-pixel merge factors only; variance-aware MIS with both variants
    (its pilot is uniform): the warm-up compiles what the render uses, so the render compiles
    nothing."""
    warm_up, render, no_per_pixel, _ = _warm_then_render(tmp_path, "vcm", options)
    assert render == [] and "camera_hit" in warm_up
    assert no_per_pixel == []


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["pt", "lt", "vcm"])
def test_cold_warm_up_compiles_the_filtered_splats(tmp_path, algorithm):
    """A film with a filter (an imported Mitsuba film's default gaussian): the warm-up compiles
    its splat kernels too, in this process, so the render after it compiles nothing."""
    warm_up, render, _, _ = _warm_then_render(tmp_path, algorithm, {"rfilter": "gaussian"})
    assert render == []
    assert ("splat_filtered" in warm_up) == (algorithm != "pt"), warm_up
    assert ("splat_camera" in warm_up) == (algorithm != "lt"), warm_up


@pytest.mark.parametrize("algorithm", ["lt", "vcm"])
def test_the_filtered_splats_warm_up_with_a_renders_argument_types(algorithm, monkeypatch):
    """_warmup.filter_calls calls splat_filtered and splat_camera with the numba types a filtered
    render passes them (else the render would compile them anew), whatever the filter."""
    from numba import typeof

    from vmlab.engine import camerapass, lightpass

    seen = {}

    def recording(module):
        real = module.parallel_for

        def parallel_for(kernel, n, *args, **kw):
            if kernel.__name__ in ("splat_camera", "splat_filtered"):
                seen.setdefault(kernel.__name__, set()).add(tuple(typeof(a) for a in args))
            return real(kernel, n, *args, **kw)

        monkeypatch.setattr(module, "parallel_for", parallel_for)

    recording(camerapass)
    recording(lightpass)
    for rfilter in ("tent=1.5", "gaussian"):
        vmlab.render("cbox-spheres-ceiling", algorithm, iterations=1, resolution=6, rfilter=rfilter)
    warm = {
        k.__name__: {tuple(typeof(a) for a in args)}
        for k, *args in _warmup.filter_calls(True, True)
    }
    want = {"splat_filtered"} | ({"splat_camera"} if algorithm == "vcm" else set())
    assert set(seen) == want
    for name in want:
        assert seen[name] == warm[name], name


def test_split_gives_each_process_a_share_and_covers_every_part():
    from vmlab.engine import ALGORITHMS
    from vmlab.engine.compile import parts_needed

    for algorithm in ALGORITHMS:
        parts = parts_needed(algorithm)
        if not parts:
            continue
        helper, mine = _warmup.split(parts)
        assert helper and mine and not set(helper) & set(mine), algorithm
        covered = set(helper) | set(mine) | ({"scatter"} if "light" in helper + mine else set())
        assert covered >= set(parts), algorithm


def test_split_of_a_partly_warm_cache_gives_the_helper_only_missing_parts():
    assert _warmup.split(("light", "camera_merge", "camera_connect")) == (
        ("light",),
        ("camera_merge", "camera_connect"),
    )
    assert _warmup.split(("camera_connect",)) == ((), ("camera_connect",))


def test_next_event_estimation_alone_compiles_no_connections():
    """A render without connections (pt, or a subset with nee but not conn) needs camera_connect
    without light vertices (part camera_nee), whose kernel compiles none of the connections' code;
    the cache probe tells the two variants apart by the light vertices in the signature."""
    from numba import typeof

    from vmlab.engine.compile import _traits, parts_needed
    from vmlab.engine.state import light_vertices, path_state

    assert "camera_nee" in parts_needed("pt") and "camera_connect" not in parts_needed("pt")
    no_conn, no_nee = parts_needed("vcm", "s0,nee,merge"), parts_needed("vcm", "s0,merge")
    assert "camera_nee" in no_conn and "camera_connect" not in no_conn
    for algorithm in ("bpt", "vcm"):
        assert "camera_connect" in parts_needed(algorithm) and "camera_nee" not in parts_needed(
            algorithm
        )
    assert "camera_nee" not in no_nee and "camera_connect" not in no_nee
    ps, lv = typeof(path_state(4)), typeof(light_vertices(0, 4))
    assert (
        _traits((typeof(1), ps, lv))["connects"]
        and not _traits((typeof(1), ps, typeof(None)))["connects"]
    )


def test_signature_traits_tell_the_kernel_variants_apart():
    """The cache probe reads a cached signature's variant from its argument types: per-pixel
    coefficients, resolved material rows (textured scenes), Mitsuba's models
    (SceneArrays.mitsuba_rows)."""
    from numba import typeof

    from vmlab.engine.compile import _tiny, _traits, scene_features
    from vmlab.engine.state import path_state

    for textured in (False, True):
        for mitsuba in (False, True):
            sc = _tiny((textured, mitsuba))[0]
            assert scene_features(sc) == (textured, mitsuba)
            for pixel in (False, True):
                t = _traits((typeof(sc), typeof(path_state(4, textured, pixel))))
                assert t == dict(textured=textured, mitsuba=mitsuba, pixel=pixel, connects=False), t


@pytest.mark.parametrize("algorithm", ["vcm", "pt"])
def test_feature_switches_change_what_is_compiled_not_what_is_rendered(algorithm):
    """A box rendered by the kernels of a scene with textures and Mitsuba's BSDFs
    (compile.with_features: the same content, the full variant's types) gives the film of its own
    pruned variant, bit for bit."""
    import copy

    from vmlab.engine.compile import scene_features, with_features
    from vmlab.scene import load_scene

    box = load_scene("cbox-spheres-ceiling")
    full = copy.copy(box)
    full.arrays = with_features(box.arrays, (True, True))
    assert scene_features(box.arrays) == (False, False) and scene_features(full.arrays) == (
        True,
        True,
    )
    images = [vmlab.render(s, algorithm, iterations=2, resolution=8, seed=4) for s in (box, full)]
    assert images[0].any() and np.array_equal(images[0], images[1])
