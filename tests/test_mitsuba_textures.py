"""Textures against Mitsuba 3 (`scalar_rgb`): bitmap, checkerboard and a roughness texture,
rendered.

One scene, written once as vmlab TOML and given to Mitsuba with the same textures (Mitsuba reads
the PNG files itself, so its sRGB decoding, texel convention, filtering, wrapping and `to_uv` are
the reference, not a copy of vmlab's): a floor with an sRGB bitmap (bilinear, repeat, to_uv scale
and offset), a back wall with a checkerboard (to_uv scale and offset), and a sphere of
roughconductor (Au, GGX) whose alpha is a raw (linear) bitmap with clamp wrapping and nearest
filtering, so Mitsuba's sphere uv is tested too. Lit by a constant background and an emitting
rectangle. vmlab pt, bpt and vcm against Mitsuba's path tracer: the per-block Welch tests of
tests/stats.py on 16x16-pixel blocks of a 32x32 image and the image mean, Sidak and Bonferroni
corrected at ALPHA, as tests/test_mitsuba.py does, and the power claim: the smallest uniform
relative error rejected with probability 0.95 is below CLAIM = 1 % (measured: vmlab / Mitsuba
mean - 1 = -0.11 % pt, -0.09 % bpt and vcm; p = 0.44, 0.32, 0.32; detectable error 0.57 % pt, 0.36 %
bpt and vcm). Mutants show the comparison sees each texture: the floor's bitmap upside down
(p = 2e-14, mean -2.6 %), the roughness texture replaced by a constant 0.35 (p = 4e-5), the
checkerboard's colours swapped (p = 1e-14) are rejected; the last two move the mean by under 0.6 %.
"""

import mitsuba_reference
import numpy as np
import pytest
from conftest import ALPHA
from smooth_sphere import write_ply_corners
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene.format import build_scene

pytestmark = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 5, 16
CLAIM = 0.01


def write_png(path, img8):
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img8.shape[1], img8.shape[0], img8.shape[2], "uint8"))
    out.write_image(np.ascontiguousarray(img8))
    out.close()


def scene_doc(folder, flip_floor=False):
    rng = np.random.default_rng(3)
    floor = (30 + 220 * rng.random((6, 8, 3))).astype(np.uint8)  # no symmetry: a flip is visible
    floor[1, 2] = [250, 250, 250]
    rough = np.repeat(
        np.linspace(20, 160, 4).astype(np.uint8)[:, None, None], 3, axis=2
    )  # alpha 0.08 .. 0.63
    rough = np.repeat(rough, 3, axis=1)
    write_png(folder / "floor.png", floor[::-1] if flip_floor else floor)
    write_png(folder / "rough.png", rough)
    quad = [
        [0, 1],
        [1, 1],
        [1, 0],
        [0, 0],
    ]  # uv with v = 0 at the far (top) edge, as an image's first row
    return {
        "camera": {"position": [0, -5, 1.6], "look_at": [0, 0, 0.6], "up": [0, 0, 1], "fov": 45},
        "textures": {
            "checks": {
                "type": "checkerboard",
                "color0": [0.7, 0.35, 0.1],
                "color1": 0.15,
                "to_uv": {"scale": [1.5, 1], "offset": [0.25, 0.1]},
            }
        },
        "materials": {
            "floor": {
                "type": "diffuse",
                "reflectance": {
                    "type": "bitmap",
                    "filename": "floor.png",
                    "to_uv": {"scale": [2, 1.5], "offset": [0.1, 0]},
                },
            },
            "wall": {"type": "diffuse", "reflectance": "checks"},
            "gold": {
                "type": "roughconductor",
                "material": "Au",
                "distribution": "ggx",
                "alpha": {
                    "type": "bitmap",
                    "filename": "rough.png",
                    "raw": True,
                    "filter_type": "nearest",
                    "wrap_mode": "clamp",
                },
            },
            "lamp": {"type": "diffuse", "reflectance": 0.0},
        },
        "shapes": [
            {
                "type": "quads",
                "vertices": [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]],
                "quads": [[0, 1, 2, 3]],
                "uvs": [[0, 1], [1, 1], [1, 0], [0, 0]],
                "material": "floor",
            },
            {
                "type": "quads",
                "vertices": [[-2, 2, 0], [2, 2, 0], [2, 2, 3], [-2, 2, 3]],
                "quads": [[0, 1, 2, 3]],
                "uvs": quad,
                "material": "wall",
            },
            {"type": "sphere", "center": [0.3, 0.2, 0.7], "radius": 0.7, "material": "gold"},
            {
                "type": "quads",
                "vertices": [[-1.5, -1, 3], [-1.5, 0, 3], [-0.5, 0, 3], [-0.5, -1, 3]],
                "quads": [[0, 1, 2, 3]],
                "material": "lamp",
                "emission": [6, 5, 4],
            },
        ],
        "lights": [{"type": "constant", "radiance": 0.4}],
    }


def mitsuba_scene(folder, scene):
    """Mitsuba's dict of the scene (mitsuba_reference's, geometry and lights) with the textures put
    back: each textured group's PLY gets its texture coordinates, its BSDF Mitsuba's textures read
    from the same files (Mitsuba's own decoding)."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    sc = scene.arrays
    d = mitsuba_reference.mitsuba_dict(scene, RES, RES, SPP, MAX_LEN, str(folder))

    def uvt(su=1, sv=1, ou=0, ov=0):
        return mi.ScalarTransform3f([[su, 0, ou], [0, sv, ov], [0, 0, 1]])

    floor = {"type": "bitmap", "filename": str(folder / "floor.png"), "to_uv": uvt(2, 1.5, 0.1, 0)}
    checks = {
        "type": "checkerboard",
        "color0": {"type": "rgb", "value": [0.7, 0.35, 0.1]},
        "color1": {"type": "rgb", "value": [0.15, 0.15, 0.15]},
        "to_uv": uvt(1.5, 1, 0.25, 0.1),
    }
    alpha = {
        "type": "bitmap",
        "filename": str(folder / "rough.png"),
        "raw": True,
        "filter_type": "nearest",
        "wrap_mode": "clamp",
    }
    names = scene.material_names
    for key, shape in d.items():
        if not key.startswith("mesh-"):
            continue
        m, light = (int(x) for x in key[len("mesh-") :].split("-", 1))
        rows = [i for i in range(len(sc.tri_v)) if sc.tri_mat[i] == m and sc.tri_light[i] == light]
        write_ply_corners(shape["filename"], sc.tri_v[rows], ("u", "v"), sc.tri_uv[rows])
        if names[m] == "floor":
            shape["bsdf"]["bsdf"]["reflectance"] = floor
        elif names[m] == "wall":
            shape["bsdf"]["bsdf"]["reflectance"] = checks
    for key, shape in d.items():
        if key.startswith("sphere-"):
            inner = shape["bsdf"]["bsdf"]
            inner.pop("alpha_u"), inner.pop("alpha_v")
            inner["alpha"] = alpha
    return mi.load_dict(d)


_CACHE = {}


def reference(tmp_path_factory):
    if "ref" not in _CACHE:
        import mitsuba as mi

        folder = tmp_path_factory.mktemp("textures")
        scene = build_scene(scene_doc(folder), str(folder / "textures.toml"))
        loaded = mitsuba_scene(folder, scene)
        ref = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
        _CACHE["ref"], _CACHE["scene"], _CACHE["folder"] = ref, scene, folder
    return _CACHE["ref"], _CACHE["scene"], _CACHE["folder"]


@pytest.mark.parametrize(
    "algorithm",
    [
        "pt",
        pytest.param("bpt", marks=pytest.mark.slow),
        pytest.param("vcm", marks=pytest.mark.slow),
    ],
)
def test_textures_agree_with_mitsuba(algorithm, tmp_path_factory):
    ref, scene, _ = reference(tmp_path_factory)
    imgs = batches(scene, algorithm, RES, B, SPP, seed=5, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CLAIM


MUTANTS = {
    "bitmap upside down": lambda d: None,  # scene_doc(flip_floor=True)
    "alpha not textured": lambda d: d["materials"]["gold"].update(alpha=0.35),
    "checkerboard colours swapped": lambda d: d["textures"]["checks"].update(
        color0=0.15, color1=[0.7, 0.35, 0.1]
    ),
}


@pytest.mark.full
@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_the_comparison_rejects_a_wrong_texture(mutant, tmp_path_factory):
    """The same comparison sees each texture: the floor's bitmap flipped, the roughness texture
    replaced by its mean-ish constant, the checkerboard's colours swapped are each rejected."""
    ref, _, _ = reference(tmp_path_factory)
    folder = tmp_path_factory.mktemp("mutant")
    doc = scene_doc(folder, flip_floor=mutant == "bitmap upside down")
    MUTANTS[mutant](doc)
    imgs = batches(
        build_scene(doc, str(folder / "mutant.toml")), "pt", RES, B, SPP, seed=6, max_length=MAX_LEN
    )[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA
