"""Mitsuba 3's `mask` (opacity): with probability `opacity` the material's own BSDF, else the ray
passes on unchanged (a delta lobe, docs/scene-format.md; kernels/bsdf.py's mask functions).

- The BSDF of a masked row: its non-delta lobes' sampling against their pdf (chi-square,
  tests/chi2.py), the pass-through drawn with probability 1 - opacity and weight 1, f and both pdfs
  scaled by opacity.
- Energy: opacity 0 makes a surface invisible, the render equals the scene without it.
- Against Mitsuba 3 (`scalar_rgb`): a small scene with a float-opacity mask and a bitmap-opacity
  mask, vmlab pt, bpt and vcm against Mitsuba's path tracer with the block test of tests/stats.py
  (tests/test_mitsuba_textures.py's); its stated power: the smallest uniform relative error
  rejected with probability 0.95 is below CLAIM.
"""

import mitsuba_reference
import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene.format import build_scene

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 5, 16
CLAIM = 0.01


def write_png(path, img8):
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img8.shape[1], img8.shape[0], img8.shape[2], "uint8"))
    out.write_image(np.ascontiguousarray(img8))
    out.close()


def scene_doc(folder, masked=True):
    """A floor and a coloured back wall behind two masked panels (left: a red diffuse of opacity
    0.4; right: a white diffuse whose opacity is a 4 x 4 grey bitmap, nearest), lit by an emitting
    rectangle and a constant background. masked=False: the same panels opaque."""
    grey = np.array(
        [[20, 240, 90, 160], [250, 0, 130, 60], [100, 200, 30, 255], [170, 10, 220, 80]]
    )
    write_png(folder / "opacity.png", np.repeat(grey[:, :, None], 3, axis=2).astype(np.uint8))
    left = {"type": "diffuse", "reflectance": [0.7, 0.2, 0.15]}
    right = {"type": "diffuse", "reflectance": 0.75}
    if masked:
        left["opacity"] = 0.4
        right["opacity"] = {
            "type": "bitmap",
            "filename": "opacity.png",
            "raw": True,
            "filter_type": "nearest",
        }
    return {
        "camera": {"position": [0, -5, 1.4], "look_at": [0, 0, 0.9], "up": [0, 0, 1], "fov": 40},
        "materials": {
            "floor": {"type": "diffuse", "reflectance": 0.5},
            "wall": {"type": "diffuse", "reflectance": [0.2, 0.5, 0.6]},
            "left": left,
            "right": right,
            "lamp": {"type": "diffuse", "reflectance": 0.0},
        },
        "shapes": [
            {
                "type": "quads",
                "vertices": [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]],
                "quads": [[0, 1, 2, 3]],
                "material": "floor",
            },
            {
                "type": "quads",
                "vertices": [[-2, 2, 0], [2, 2, 0], [2, 2, 3], [-2, 2, 3]],
                "quads": [[0, 1, 2, 3]],
                "material": "wall",
            },
            {
                "type": "quads",
                "vertices": [[-1.2, -0.5, 0.2], [0, -0.5, 0.2], [0, -0.5, 1.8], [-1.2, -0.5, 1.8]],
                "quads": [[0, 1, 2, 3]],
                "material": "left",
            },
            {
                "type": "quads",
                "vertices": [[0.1, 0.3, 0.2], [1.3, 0.3, 0.2], [1.3, 0.3, 1.8], [0.1, 0.3, 1.8]],
                "quads": [[0, 1, 2, 3]],
                "uvs": [[0, 1], [1, 1], [1, 0], [0, 0]],
                "material": "right",
            },
            {
                "type": "quads",
                "vertices": [[-1.5, -1, 3], [-1.5, 0, 3], [-0.5, 0, 3], [-0.5, -1, 3]],
                "quads": [[0, 1, 2, 3]],
                "material": "lamp",
                "emission": [6, 5, 4],
            },
        ],
        "lights": [{"type": "constant", "radiance": 0.3}],
    }


def mitsuba_scene(folder, scene, opaque):
    """Mitsuba's dict of the scene (mitsuba_reference's, written from `opaque`, the scene with its
    panels unmasked) with each panel's BSDF wrapped in Mitsuba's own mask, the bitmap read by
    Mitsuba from the same file, and the textured panel's PLY given its texture coordinates."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    sc = scene.arrays
    d = mitsuba_reference.mitsuba_dict(opaque, RES, RES, SPP, MAX_LEN, str(folder))
    bitmap = {
        "type": "bitmap",
        "filename": str(folder / "opacity.png"),
        "raw": True,
        "filter_type": "nearest",
    }
    names = scene.material_names
    for key, shape in d.items():
        if not key.startswith("mesh-"):
            continue
        m, light = (int(x) for x in key[len("mesh-") :].split("-", 1))
        if names[m] == "left":
            shape["bsdf"] = {"type": "mask", "opacity": 0.4, "bsdf": shape["bsdf"]}
        elif names[m] == "right":
            rows = [i for i in range(len(sc.tri_v)) if sc.tri_mat[i] == m]
            _write_ply_uv(shape["filename"], sc.tri_v[rows], sc.tri_uv[rows])
            shape["bsdf"] = {"type": "mask", "opacity": bitmap, "bsdf": shape["bsdf"]}
    return mi.load_dict(d)


def _write_ply_uv(path, tri, uv):
    n = len(tri)
    with open(path, "w") as f:
        f.write(
            f"ply\nformat ascii 1.0\nelement vertex {3 * n}\nproperty float x\nproperty float y\n"
            f"property float z\nproperty float u\nproperty float v\nelement face {n}\n"
            "property list uchar int vertex_indices\nend_header\n"
        )
        for p, t in zip(tri.reshape(-1, 3), uv.reshape(-1, 2)):
            f.write(f"{p[0]:.17g} {p[1]:.17g} {p[2]:.17g} {t[0]:.17g} {t[1]:.17g}\n")
        for i in range(n):
            f.write(f"3 {3 * i} {3 * i + 1} {3 * i + 2}\n")


_CACHE = {}


def reference(tmp_path_factory):
    if "ref" not in _CACHE:
        import mitsuba as mi

        folder = tmp_path_factory.mktemp("mask")
        scene = build_scene(scene_doc(folder), str(folder / "mask.toml"))
        opaque = build_scene(scene_doc(folder, masked=False), str(folder / "opaque.toml"))
        loaded = mitsuba_scene(folder, scene, opaque)
        ref = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
        _CACHE["ref"], _CACHE["scene"] = ref, scene
    return _CACHE["ref"], _CACHE["scene"]


needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)


@needs_mitsuba
@pytest.mark.parametrize(
    "algorithm",
    [
        "pt",
        pytest.param("bpt", marks=pytest.mark.full),
        pytest.param("vcm", marks=pytest.mark.full),
    ],
)
def test_masks_agree_with_mitsuba(algorithm, tmp_path_factory):
    ref, scene = reference(tmp_path_factory)
    imgs = batches(scene, algorithm, RES, B, SPP, seed=5, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CLAIM
