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
import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene.format import build_scene

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 5, 8
CLAIM = 0.015
needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)


def icosphere(subdivisions=1):
    """Vertices on the unit sphere and faces (outward winding) of a subdivided icosahedron."""
    t = (1 + 5**0.5) / 2
    v = [
        [-1, t, 0],
        [1, t, 0],
        [-1, -t, 0],
        [1, -t, 0],
        [0, -1, t],
        [0, 1, t],
        [0, -1, -t],
        [0, 1, -t],
        [t, 0, -1],
        [t, 0, 1],
        [-t, 0, -1],
        [-t, 0, 1],
    ]
    f = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ]
    v = [list(np.array(p) / np.linalg.norm(p)) for p in v]
    for _ in range(subdivisions):
        mid, nf = {}, []

        def m(a, b, mid=mid):
            k = (min(a, b), max(a, b))
            if k not in mid:
                p = (np.array(v[a]) + np.array(v[b])) / 2
                v.append(list(p / np.linalg.norm(p)))
                mid[k] = len(v) - 1
            return mid[k]

        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        f = nf
    return np.array(v), np.array(f)


def scene_doc(flat=False, material="white"):
    v, f = icosphere(1)
    centre, r = np.array([0.0, 0.0, 0.75]), 0.75
    ball = {
        "type": "triangles",
        "vertices": (centre + r * v).tolist(),
        "triangles": f.tolist(),
        "material": material,
    }
    if not flat:
        ball["normals"] = v.tolist()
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
            {
                "type": "quads",
                "vertices": [[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0]],
                "quads": [[0, 1, 2, 3]],
                "material": "floor",
            },
            ball,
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


def _write_ply_normals(path, tri, ns):
    n = len(tri)
    with open(path, "w") as f:
        f.write(
            f"ply\nformat ascii 1.0\nelement vertex {3 * n}\nproperty float x\nproperty float y\n"
            "property float z\nproperty float nx\nproperty float ny\nproperty float nz\n"
            f"element face {n}\n"
            "property list uchar int vertex_indices\nend_header\n"
        )
        for p, q in zip(tri.reshape(-1, 3), ns.reshape(-1, 3)):
            f.write(" ".join(f"{x:.17g}" for x in (*p, *q)) + "\n")
        for i in range(n):
            f.write(f"3 {3 * i} {3 * i + 1} {3 * i + 2}\n")


_CACHE = {}


def reference(material, tmp_path_factory):
    """Mitsuba's batches of the smooth scene: mitsuba_reference's dict with each group's PLY
    rewritten with its per-corner normals (Mitsuba then interpolates them: face_normals = false)."""
    if material not in _CACHE:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        folder = tmp_path_factory.mktemp("shading")
        scene = build_scene(scene_doc(material=material), str(folder / "s.toml"))
        sc = scene.arrays
        d = mitsuba_reference.mitsuba_dict(scene, RES, RES, SPP, MAX_LEN, str(folder))
        for key, shape in d.items():
            if key.startswith("mesh-"):
                m, light = (int(x) for x in key[len("mesh-") :].split("-", 1))
                rows = [
                    i
                    for i in range(len(sc.tri_v))
                    if sc.tri_mat[i] == m and sc.tri_light[i] == light
                ]
                _write_ply_normals(shape["filename"], sc.tri_v[rows], sc.tri_ns[rows])
                shape["face_normals"] = False
        loaded = mi.load_dict(d)
        ref = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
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
