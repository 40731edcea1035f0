"""Shading frames as Mitsuba 3 uses them, against Mitsuba 3's path tracer (`scalar_rgb`).

Every comparison uses tests/stats.py's per-block Welch tests (8x8 blocks of 32x32 pixels and the
mean, Sidak and Bonferroni corrected at ALPHA) and asserts the power claim CLAIM (the smallest
uniform relative error rejected with probability 0.95); each states the error it detects by a
comparison that must reject what vmlab did before.

Smooth-shaded meshes: an icosphere of 80 faces whose corner normals are the exact sphere normals,
on a grey floor before a wall half red and half grey that fills the frame's back, under a
constant sky (seen only through the scene: a pixel that saw it directly would have no variance in
either renderer, and Mitsuba's float32 radiance against vmlab's float64 would reject it).
Mitsuba reads the same corner normals from a PLY file (face_normals = false) and shades about the
interpolated normal (its shading frame); so must vmlab's pt, bpt and vcm. Glass: the comparison
rejects it refracting through its facets (the geometric normal). Mitsuba tests no direction
against the geometric normal: vmlab's leak test (a reflection leaving through the facet is
dropped) made the glass 1 - 2 % too dark in 8x8 blocks (p = 0), smooth plastic 0.75 % (p = 2e-4)
and gold rejected (p = 5e-6), so Mitsuba's models and transmissive rows skip it
(vertex.frame_only). Rough glass adds connections and merging through a smooth-shaded lobe.

Light paths through a smooth-shaded refraction carry importance, whose adjoint BSDF has the factor
|w_fix.ns| |w_gen.n| / (|w_fix.n| |w_gen.ns|) (Veach 1997, ch. 5.3): the kernel test below states
it as detailed balance of one vertex, and the mutant without it (tools/mutants.py: shading-adjoint)
fails it in the default tier.

A sphere's uv turned by its to_world, and anisotropic roughness along dp/du: see their sections.
"""

import mitsuba_reference
import numpy as np
import pytest
import smooth_sphere
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.engine.vertex import shading_correction
from vmlab.kernels import bsdf
from vmlab.scene.format import build_scene

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 6, 8
CLAIM = 0.03  # rejected with probability >= 0.95 (asserted for every case)
needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

MATERIALS = {
    "glass": {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0},
    "rough-glass": {
        "type": "roughdielectric",
        "int_ior": 1.5,
        "ext_ior": 1.0,
        "alpha": 0.15,
        "distribution": "ggx",
    },
    "plastic": {"type": "plastic", "diffuse_reflectance": [0.6, 0.3, 0.2]},
    "gold": {"type": "conductor", "material": "Au"},
}


def scene_doc(material, flat=False):
    return {
        "camera": {"position": [0, -4, 1.4], "look_at": [0, 0, 0.6], "up": [0, 0, 1], "fov": 35},
        "materials": {
            "ball": MATERIALS[material],
            "floor": {"type": "diffuse", "reflectance": 0.5},
            "wall": {"type": "diffuse", "reflectance": [0.7, 0.15, 0.1]},
        },
        "shapes": [
            smooth_sphere.floor(),
            {
                "type": "quads",
                "vertices": [[-3, 1.5, 0], [0.3, 1.5, 0], [0.3, 1.5, 3], [-3, 1.5, 3]],
                "quads": [[0, 1, 2, 3]],
                "material": "wall",
            },
            {
                "type": "quads",
                "vertices": [[0.3, 1.5, 0], [3, 1.5, 0], [3, 1.5, 3], [0.3, 1.5, 3]],
                "quads": [[0, 1, 2, 3]],
                "material": "floor",
            },
            smooth_sphere.ball("ball", flat),
        ],
        "lights": [{"type": "background", "radiance": [1.0, 0.95, 0.9]}],
    }


_CACHE = {}


def reference(material, tmp_path_factory):
    """Mitsuba's batches of the smooth scene, reading its per-corner normals
    (tests/smooth_sphere.py)."""
    if material not in _CACHE:
        folder = tmp_path_factory.mktemp("frames")
        scene = build_scene(scene_doc(material), str(folder / "s.toml"))
        ref = smooth_sphere.reference(scene, RES, B, SPP, MAX_LEN, str(folder))
        _CACHE[material] = ref, scene
    return _CACHE[material]


@needs_mitsuba
@pytest.mark.parametrize(
    "material,algorithm",
    [
        ("glass", "pt"),
        ("glass", "bpt"),
        ("gold", "pt"),
        pytest.param("glass", "vcm", marks=pytest.mark.slow),
        pytest.param("rough-glass", "pt", marks=pytest.mark.slow),
        pytest.param("rough-glass", "vcm", marks=pytest.mark.slow),
        pytest.param("plastic", "pt", marks=pytest.mark.slow),
        pytest.param("plastic", "bpt", marks=pytest.mark.slow),
    ],
)
def test_smooth_transmissive_mesh_agrees_with_mitsuba(material, algorithm, tmp_path_factory):
    ref, scene = reference(material, tmp_path_factory)
    imgs = batches(scene, algorithm, RES, B, SPP, seed=5, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    err = detectable_error(ref, imgs, block=BLOCK)
    assert p > ALPHA, f"{material} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert err < CLAIM, f"{material} {algorithm}: detectable error {err:.4f}"


@needs_mitsuba
def test_the_comparison_rejects_refraction_through_facets(tmp_path_factory):
    ref, _ = reference("glass", tmp_path_factory)
    folder = tmp_path_factory.mktemp("facets")
    imgs = batches(
        build_scene(scene_doc("glass", flat=True), str(folder / "f.toml")),
        "pt",
        RES,
        B,
        SPP,
        seed=6,
        max_length=MAX_LEN,
    )[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


def _unit(v):
    return v / np.linalg.norm(v)


def test_adjoint_shading_factor_balances_a_rough_refraction(tmp_path):
    """Detailed balance at one smooth-shaded rough-glass vertex x between directions a and b:
    built from the camera (arriving along b, scattering to a) a path's measurement takes
    f(b -> a) |a.ns| (and |b.n| from the segment it arrived on); built from the light (arriving
    along a, scattering to b) it takes f*(a -> b) |b.ns| corr (and |a.n|). The two must agree for
    every pair, reflection and refraction, from outside and inside: corr is the adjoint factor
    |a.ns| |b.n| / (|a.n| |b.ns|). Without it (corr = 1) they differ by up to the ratio of the
    cosines, tens of per cent at the 20 degree tilts drawn here."""
    sc = build_scene(scene_doc("rough-glass"), str(tmp_path / "s.toml")).arrays
    mats, m, rows = sc.mats, int(sc.tri_mat[-1]), sc.mitsuba_rows
    rng = np.random.default_rng(3)
    checked, worst_without = 0, 0.0
    for _ in range(400):
        n = _unit(rng.normal(size=3))
        ns = _unit(n + 0.35 * _unit(np.cross(n, rng.normal(size=3))))
        a, b = _unit(rng.normal(size=3)), _unit(rng.normal(size=3))
        f_cam = np.array(bsdf.evaluate(mats, m, tuple(ns), tuple(b), tuple(a), rows)[:3])
        f_light = np.array(bsdf.evaluate_light(mats, m, tuple(ns), tuple(a), tuple(b), rows)[:3])
        corr_cam, _ = shading_correction(tuple(n), tuple(ns), tuple(b), tuple(a), False, True)
        corr, _ = shading_correction(tuple(n), tuple(ns), tuple(a), tuple(b), True, True)
        if not f_cam.any() or corr == 0.0:
            continue
        camera = f_cam * abs(a @ ns) * corr_cam * abs(b @ n)
        light = f_light * abs(b @ ns) * corr * abs(a @ n)
        np.testing.assert_allclose(light, camera, rtol=1e-9)
        worst_without = max(worst_without, abs(light[0] / corr / camera[0] - 1.0))
        checked += 1
    assert checked > 100
    assert worst_without > 0.1  # what the balance detects: the factor matters here


# --- a sphere's uv turned by its to_world ---------------------------------------------------------
# A checkered diffuse sphere filling the frame under a constant sky, turned by its to_world so that
# its pole faces the camera: Mitsuba's uv is that of the direction in the sphere's own frame. The
# same comparison rejects the sphere rendered with the world frame's uv (what vmlab did before).
TURN = [{"rotate": {"axis": [1.0, 0.0, 0.0], "angle": 90.0}}]


def turned_sphere_doc(turn=True):
    sphere = {"type": "sphere", "material": "checker"}
    if turn:
        sphere["to_world"] = TURN
    else:
        sphere.update(center=[0.0, 0.0, 0.0], radius=1.0)
    return {
        "camera": {"position": [0, -3, 0], "look_at": [0, 0, 0], "up": [0, 0, 1], "fov": 30},
        "materials": {
            "checker": {
                "type": "diffuse",
                "reflectance": {
                    "type": "checkerboard",
                    "color0": [0.8, 0.7, 0.2],
                    "color1": [0.1, 0.2, 0.6],
                    "to_uv": {"scale": [6.0, 3.0]},
                },
            }
        },
        "shapes": [sphere],
        "lights": [{"type": "background", "radiance": [1.0, 1.0, 1.0]}],
    }


def turned_sphere_reference():
    if "turned" not in _CACHE:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        checker = {
            "type": "checkerboard",
            "color0": {"type": "rgb", "value": [0.8, 0.7, 0.2]},
            "color1": {"type": "rgb", "value": [0.1, 0.2, 0.6]},
            "to_uv": mi.ScalarTransform4f().scale([6.0, 3.0, 1.0]),
        }
        sphere = {
            "type": "sphere",
            "to_world": mi.ScalarTransform4f().rotate([1.0, 0.0, 0.0], 90.0),
            "bsdf": {"type": "diffuse", "reflectance": checker},
        }
        _CACHE["turned"] = mitsuba_reference.mitsuba_batches(
            build_scene(turned_sphere_doc(), "turned.toml"),
            RES,
            RES,
            B,
            SPP,
            MAX_LEN,
            ".",
            edit=lambda d: d.update({"sphere-0": sphere}),
        )
    return _CACHE["turned"]


@needs_mitsuba
@pytest.mark.parametrize("algorithm", ["pt", pytest.param("bpt", marks=pytest.mark.slow), "vcm"])
def test_turned_sphere_uv_agrees_with_mitsuba(algorithm, tmp_path):
    ref = turned_sphere_reference()
    scene = build_scene(turned_sphere_doc(), str(tmp_path / "t.toml"))
    imgs = batches(scene, algorithm, RES, B, SPP, seed=9, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    err = detectable_error(ref, imgs, block=BLOCK)
    assert p > ALPHA, f"turned sphere {algorithm}: p = {p:.2e}"
    assert err < CLAIM, f"turned sphere {algorithm}: detectable error {err:.4f}"


@needs_mitsuba
def test_the_comparison_rejects_the_world_frames_uv(tmp_path):
    ref = turned_sphere_reference()
    scene = build_scene(turned_sphere_doc(turn=False), str(tmp_path / "u.toml"))
    imgs = batches(scene, "pt", RES, B, SPP, seed=10, max_length=MAX_LEN)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


# --- anisotropic roughness along dp/du ------------------------------------------------------------
# A rough conductor floor (alpha 0.05 along u, 0.4 along v) whose texture coordinates are the
# floor's x, y turned by 45 degrees, under a small lamp whose highlight it stretches along v:
# Mitsuba's shading frame has s = dp/du, so the streak turns with the uv. The same comparison
# rejects the floor without uv (vmlab's frame about n alone: s = x, what vmlab did before).
def aniso_doc(uv=True):
    c = np.sqrt(0.5)
    corners = [[-10, -10, 0], [10, -10, 0], [10, 10, 0], [-10, 10, 0]]
    floor = {"type": "quads", "vertices": corners, "quads": [[0, 1, 2, 3]], "material": "brushed"}
    if uv:
        floor["uvs"] = [[c * (x + y), c * (y - x)] for x, y, _ in corners]
    return {
        "camera": {"position": [0, -3, 2], "look_at": [0, 0, 0], "up": [0, 0, 1], "fov": 40},
        "materials": {
            "brushed": {
                "type": "roughconductor",
                "material": "Al",
                "distribution": "ggx",
                "alpha_u": 0.05,
                "alpha_v": 0.4,
            },
            "lamp": {"type": "diffuse", "reflectance": 0},
        },
        "shapes": [
            floor,
            {
                "type": "quads",
                "vertices": [[-0.3, 2.7, 2], [-0.3, 3.3, 2], [0.3, 3.3, 2], [0.3, 2.7, 2]],
                "quads": [[0, 1, 2, 3]],
                "material": "lamp",
                "emission": [30, 30, 30],
            },
        ],
    }


def aniso_reference(tmp_path_factory):
    if "aniso" not in _CACHE:
        folder = tmp_path_factory.mktemp("aniso")
        scene = build_scene(aniso_doc(), str(folder / "a.toml"))
        sc = scene.arrays
        m = scene.material_names.index("brushed")
        rows = np.flatnonzero(sc.tri_mat == m)

        def floor_uv(d):
            path = d[f"mesh-{m}--1"]["filename"]
            smooth_sphere.write_ply_corners(path, sc.tri_v[rows], ("u", "v"), sc.tri_uv[rows])

        _CACHE["aniso"] = mitsuba_reference.mitsuba_batches(
            scene, RES, RES, B, SPP, MAX_LEN, str(folder), edit=floor_uv
        )
    return _CACHE["aniso"]


@needs_mitsuba
@pytest.mark.parametrize("algorithm", ["pt", pytest.param("bpt", marks=pytest.mark.slow), "vcm"])
def test_anisotropic_roughness_follows_dp_du_as_mitsuba(algorithm, tmp_path_factory):
    ref = aniso_reference(tmp_path_factory)
    folder = tmp_path_factory.mktemp("aniso-vmlab")
    scene = build_scene(aniso_doc(), str(folder / "a.toml"))
    imgs = batches(scene, algorithm, RES, B, SPP, seed=11, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    err = detectable_error(ref, imgs, block=BLOCK)
    assert p > ALPHA, f"anisotropic {algorithm}: p = {p:.2e}"
    assert err < CLAIM, f"anisotropic {algorithm}: detectable error {err:.4f}"


@needs_mitsuba
def test_the_comparison_rejects_the_frame_about_n_alone(tmp_path_factory):
    ref = aniso_reference(tmp_path_factory)
    folder = tmp_path_factory.mktemp("aniso-nouv")
    scene = build_scene(aniso_doc(uv=False), str(folder / "n.toml"))
    imgs = batches(scene, "pt", RES, B, SPP, seed=12, max_length=MAX_LEN)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA
