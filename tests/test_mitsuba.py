"""vmlab against an independent renderer: Mitsuba 3's path tracer (`scalar_rgb`) on the same scenes.

Each case renders one scene with vmlab (pt, bpt, vcm) and with Mitsuba (tests/mitsuba_reference.py
writes the scene for it), both as B independent batches, and compares them with the per-block Welch
tests of tests/stats.py (16x16-pixel blocks, each channel, and the image mean; Sidak and Bonferroni
corrected, significance ALPHA). Every light type is covered: the area-lit boxes with their mirror
and glass spheres, and the point, sun and sky boxes with every surface diffuse, since Mitsuba's
path tracer cannot reach caustics of delta lights that bpt and vcm render (and Phong, vmlab's
glossy floor, has no Mitsuba counterpart). Each case also states the power it has: the smallest
uniform relative error of vmlab's image it rejects with probability 0.95 must be below CLAIM[scene]
(measured: 6 % in the boxes lit by the small ceiling light, 1.0-1.4 % under point, sun and sky).
"""

import mitsuba_reference
import pytest
from conftest import ALPHA, full_except
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene import load_scene, resolve_scene_path
from vmlab.scene.format import build_scene

pytestmark = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

RES, B, PER, SPP, MAX_LEN, BLOCK = 32, 8, 64, 64, 6, 16
CLAIM = {
    "cbox-empty-ceiling": 0.08,
    "cbox-spheres-ceiling": 0.08,
    "point-diffuse": 0.02,
    "sun-diffuse": 0.02,
    "sky-diffuse": 0.02,
}  # rejected with probability >= 0.95


def diffuse_version(name):
    """The reference box with every surface diffuse (the glossy floor white, the spheres white)."""
    import tomllib

    with open(resolve_scene_path(name), "rb") as f:
        doc = tomllib.load(f)
    for key, m in doc["materials"].items():
        if m["type"] in ("glossy", "mirror", "glass"):
            doc["materials"][key] = {"type": "diffuse", "albedo": [0.803922, 0.803922, 0.803922]}
    doc["name"] = name + "-diffuse"
    return build_scene(doc, f"{name} (diffuse)")


SCENES = {
    "cbox-empty-ceiling": lambda: load_scene("cbox-empty-ceiling"),
    "cbox-spheres-ceiling": lambda: load_scene("cbox-spheres-ceiling"),
    "point-diffuse": lambda: diffuse_version("cbox-glossy-spheres-point"),
    "sun-diffuse": lambda: diffuse_version("cbox-glossy-spheres-sun"),
    "sky-diffuse": lambda: diffuse_version("cbox-glossy-spheres-sky"),
}
_MITSUBA = {}


def mitsuba(name, tmp_path_factory):
    if name not in _MITSUBA:
        folder = tmp_path_factory.mktemp("mitsuba")
        _MITSUBA[name] = mitsuba_reference.mitsuba_batches(
            SCENES[name](), RES, RES, B, SPP, MAX_LEN, str(folder)
        )
    return _MITSUBA[name]


@pytest.mark.full
@pytest.mark.parametrize("scene", list(SCENES))
@pytest.mark.parametrize("algorithm", ["pt", "bpt", "vcm"])
def test_vmlab_agrees_with_mitsuba(scene, algorithm, tmp_path_factory):
    ref = mitsuba(scene, tmp_path_factory)
    imgs = batches(SCENES[scene](), algorithm, RES, B, PER, seed=3, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{scene} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CLAIM[scene]


@pytest.mark.parametrize(
    "scene, error",
    full_except(
        [("sun-diffuse", 1.03), ("cbox-spheres-ceiling", 1.12)], ("cbox-spheres-ceiling", 1.12)
    ),
)
def test_the_comparison_rejects_an_error_above_its_claim(scene, error, tmp_path_factory):
    """The same test, fed vmlab's image scaled by more than the stated power, rejects it."""
    ref = mitsuba(scene, tmp_path_factory)
    imgs = batches(SCENES[scene](), "pt", RES, B, PER, seed=4, max_length=MAX_LEN)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) > ALPHA
    assert agreement_pvalue(ref, imgs * error, block=BLOCK) < ALPHA


# --- Mitsuba 3's BSDFs (materials) ---------------------------------------------------------------
# Each new material on the floor and both spheres of the sky box (every other surface diffuse), the
# scene written once as TOML tables and converted for Mitsuba by mitsuba_reference. A constant sky
# lights every lobe from every direction, so a wrong f, Fresnel term or IOR anywhere on the lobe
# moves the image mean; 16x16 blocks localise it (floor vs spheres). Same statistics and power
# claim as the diffuse sky box above: MAT_CLAIM is the smallest uniform error rejected with
# probability 0.95 at these sample counts.
MATERIAL_CASES = {
    "roughconductor-ggx-au": (
        {"type": "roughconductor", "material": "Au", "distribution": "ggx", "alpha": 0.2},
        None,
    ),
    # on the floor only: vmlab's tangent is sampling.frame(n)'s (x on a z-facing floor); Mitsuba's
    # is dp/du, which mitsuba_reference makes x by writing (u, v) = (x, y) (a sphere's would be its
    # parametrisation's)
    "roughconductor-beckmann-aniso": (
        {"type": "roughconductor", "material": "Cu", "alpha_u": 0.05, "alpha_v": 0.3},
        "floor",
    ),
    "conductor-ag": ({"type": "conductor", "material": "Ag"}, None),
    "plastic": ({"type": "plastic", "diffuse_reflectance": [0.2, 0.4, 0.7]}, None),
    "plastic-nonlinear-onesided": (
        {
            "type": "plastic",
            "diffuse_reflectance": [0.7, 0.3, 0.2],
            "nonlinear": True,
            "two_sided": False,
        },
        None,
    ),
    "roughplastic": ({"type": "roughplastic", "diffuse_reflectance": [0.2, 0.4, 0.7]}, None),
    "roughplastic-ggx-nonlinear": (
        {
            "type": "roughplastic",
            "distribution": "ggx",
            "alpha": 0.3,
            "diffuse_reflectance": [0.7, 0.5, 0.2],
            "nonlinear": True,
        },
        None,
    ),
    "roughdielectric-ggx": (None, {"type": "roughdielectric", "distribution": "ggx", "alpha": 0.2}),
    "roughdielectric-beckmann": (None, {"type": "roughdielectric", "alpha": 0.3, "int_ior": 1.33}),
    "dielectric": (None, {"type": "dielectric", "int_ior": "bk7"}),
    "thindielectric": (None, {"type": "thindielectric"}),
}
MAT_CLAIM = 0.03
FAST = {"roughconductor-ggx-au"}  # the default tier; the rest are marked slow


def material_version(case):
    """The sky box with the case's material on the floor and the spheres (reflective ones; "floor":
    the floor only) or on the spheres only (transmissive ones)."""
    import tomllib

    floor, spheres = MATERIAL_CASES[case]
    with open(resolve_scene_path("cbox-glossy-spheres-sky"), "rb") as f:
        doc = tomllib.load(f)
    for key, m in doc["materials"].items():
        if m["type"] in ("glossy", "mirror", "glass"):
            doc["materials"][key] = {"type": "diffuse", "albedo": [0.803922, 0.803922, 0.803922]}
    doc["materials"]["case"] = dict(floor if floor is not None else spheres)
    for shape in doc["shapes"]:
        if (shape["type"] == "sphere" and spheres != "floor") or (
            floor is not None and shape["material"] == "glossy"
        ):
            shape["material"] = "case"
    doc["name"] = f"sky-{case}"
    return build_scene(doc, f"sky box ({case})")


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ["pt", "bpt", "vcm"])
@pytest.mark.parametrize(
    "case", [pytest.param(c, marks=() if c in FAST else pytest.mark.slow) for c in MATERIAL_CASES]
)
def test_material_agrees_with_mitsuba(case, algorithm, tmp_path_factory):
    key = "material-" + case
    if key not in _MITSUBA:
        _MITSUBA[key] = mitsuba_reference.mitsuba_batches(
            material_version(case),
            RES,
            RES,
            B,
            SPP,
            MAX_LEN,
            str(tmp_path_factory.mktemp("mitsuba")),
        )
    ref = _MITSUBA[key]
    imgs = batches(material_version(case), algorithm, RES, B, PER, seed=5, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{case} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < MAT_CLAIM
