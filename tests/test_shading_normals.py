"""Shading normals: a smooth-shaded low-poly sphere (per-vertex normals) against Mitsuba 3, and
light tracing against path tracing (the adjoint correction, Veach 1997, ch. 5.3).

The scene: a floor and an icosphere of 80 faces (the normals at its corners are the exact sphere
normals, so it shades like a sphere but its silhouette and shadow are polygons), diffuse and
roughplastic, under an emitting rectangle (out of the frame; no background, so that the pixels
that see nothing are exactly 0 in both renderers). Mitsuba's path tracer reads
the same per-corner normals from a PLY file (face_normals = false). vmlab pt, bpt and vcm against
it with tests/stats.py's per-block Welch tests (8x8 blocks of 32x32 pixels and the mean, Sidak
and Bonferroni corrected at ALPHA) and the power claim CLAIM; the same comparison rejects the
sphere shaded with its face normals (faceted). lt against pt: the two estimate the same image only
if light sub-paths scatter with the adjoint BSDF, whose shading-normal factor
|w_fix.ns| |w_gen.n| / (|w_fix.n| |w_gen.ns|) differs from 1 on the smooth sphere; without it
(tools/mutants.py: shading-adjoint) lt is rejected.
Measured (stated in the asserts' messages): see docs/testing.md.
"""

import mitsuba_reference
import pytest
import smooth_sphere
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene.format import build_scene

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 5, 8
CLAIM = 0.015
needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)


def scene_doc(flat=False, material="white"):
    return {
        "camera": {"position": [0, -4, 1.4], "look_at": [0, 0, 0.6], "up": [0, 0, 1], "fov": 40},
        "materials": {
            "white": {"type": "diffuse", "reflectance": 0.75},
            "plastic": {
                "type": "roughplastic",
                "diffuse_reflectance": [0.6, 0.3, 0.2],
                "alpha": 0.2,
                "distribution": "ggx",
            },
            "floor": {"type": "diffuse", "reflectance": 0.4},
            "lamp": {"type": "diffuse", "reflectance": 0},
        },
        "shapes": [
            smooth_sphere.floor(),
            smooth_sphere.ball(material, flat),
            {
                "type": "quads",
                "vertices": [
                    [0.5, -1.5, 2.5],
                    [0.5, -0.5, 2.5],
                    [1.5, -0.5, 2.5],
                    [1.5, -1.5, 2.5],
                ],
                "quads": [[0, 1, 2, 3]],
                "material": "lamp",
                "emission": [7, 6, 5],
            },
        ],
    }


_CACHE = {}


def reference(material, tmp_path_factory):
    """Mitsuba's batches of the smooth scene, reading its per-corner normals
    (tests/smooth_sphere.py)."""
    if material not in _CACHE:
        folder = tmp_path_factory.mktemp("shading")
        scene = build_scene(scene_doc(material=material), str(folder / "s.toml"))
        ref = smooth_sphere.reference(scene, RES, B, SPP, MAX_LEN, str(folder))
        _CACHE[material] = ref, scene
    return _CACHE[material]


@needs_mitsuba
@pytest.mark.parametrize(
    "material,algorithm",
    [
        ("white", "pt"),
        pytest.param("white", "bpt", marks=pytest.mark.slow),
        pytest.param("white", "vcm", marks=pytest.mark.slow),
        pytest.param("plastic", "pt", marks=pytest.mark.slow),
        pytest.param("plastic", "vcm", marks=pytest.mark.slow),
    ],
)
def test_smooth_sphere_agrees_with_mitsuba(material, algorithm, tmp_path_factory):
    ref, scene = reference(material, tmp_path_factory)
    imgs = batches(scene, algorithm, RES, B, SPP, seed=5, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{material} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CLAIM


@needs_mitsuba
def test_the_comparison_rejects_face_normals(tmp_path_factory):
    ref, _ = reference("white", tmp_path_factory)
    folder = tmp_path_factory.mktemp("flat")
    imgs = batches(
        build_scene(scene_doc(flat=True), str(folder / "f.toml")),
        "pt",
        RES,
        B,
        SPP,
        seed=6,
        max_length=MAX_LEN,
    )[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


@pytest.mark.full
def test_light_tracing_agrees_with_path_tracing(tmp_path):
    """lt and pt of the smooth scene (the lamp is out of the frame, so no pixel sees an emitter
    directly, which lt cannot): the same image within the per-block tests.
    Without the adjoint correction the smooth sphere is too dark or too bright under lt."""
    doc = scene_doc(material="white")
    scene = build_scene(doc, str(tmp_path / "s.toml"))
    pt = batches(scene, "pt", RES, B, SPP, seed=7, max_length=MAX_LEN)[0]
    lt = batches(scene, "lt", RES, B, 2 * SPP, seed=8, max_length=MAX_LEN)[0]
    p = agreement_pvalue(pt, lt, block=BLOCK)
    rel = lt.mean() / pt.mean() - 1.0
    assert p > ALPHA, f"lt / pt mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(pt, lt, block=BLOCK) < 0.02
