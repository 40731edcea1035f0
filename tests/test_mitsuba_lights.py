"""The new lights against Mitsuba 3 (`scalar_rgb`): envmap, spot, sphere area lights, emitter scale.

Two kinds of check:
- Pointwise: vmlab's envmap radiance along random directions equals Mitsuba's `envmap.eval` (the
  lat-long mapping, the bilinear texel convention and `to_world`), and the spot's radiant intensity
  in every direction equals what Mitsuba's `spot.sample_direction` returns times the squared
  distance (its falloff curve). Both to 1e-5 relative (Mitsuba computes in float32; the falloff
  also to 5e-6 absolute, float32's acos near the cutoff).
- Renders: each scene rendered by vmlab (pt, bpt, vcm) and by Mitsuba's path tracer as B
  independent batches, compared with the per-block Welch tests of tests/stats.py (16x16-pixel
  blocks of a 32x32 image, each channel, and the image mean; Sidak and Bonferroni corrected at
  ALPHA), as tests/test_mitsuba.py does. Every surface is diffuse, so Mitsuba's path tracer samples
  every path vmlab does. Each case also states its power: the smallest uniform relative error of
  vmlab's image rejected with probability 0.95 must be below CLAIM[scene] (measured: envmap
  0.55-0.8 %, spot 1.5 %, sphere light 2.5 %: what B = 8 batches of SAMPLES[scene] samples per
  pixel resolve in the 16x16 blocks; a mapping rotated by a quarter turn, a spot falloff of the
  wrong shape or a missing scale changes the image by far more; docs/testing.md has the table).
The envmap is a non-uniform image written by the test (a gradient in both coordinates, a bright
patch in one place), rotated by `to_world`, seen directly in part of the frame and lighting a
floor and a sphere; its `scale` is 1.7, the spot's 2.5 (emitter scale, checked against Mitsuba's
own `scale` for the envmap).
"""

import math

import mitsuba_reference
import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.layout import L_POS, L_SPOT, L_SPOT_CUTOFF, L_TYPE
from vmlab.scene.format import build_scene

pytestmark = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

RES, B, PER, MAX_LEN, BLOCK = 32, 8, 64, 5, 16
CLAIM = {"envmap": 0.015, "spot": 0.025, "sphere-light": 0.04}
# samples per pixel and batch (both renderers): the small bright sphere seen directly is the
# noisiest block
SAMPLES = {"envmap": 64, "spot": 64, "sphere-light": 256}
ENV_TO_WORLD = [
    {"rotate": {"axis": [1, 0, 0], "angle": 90}},
    {"rotate": {"axis": [0, 0, 1], "angle": 30}},
]


def env_image(h=16, w=32):
    """A lat-long test image: smooth gradients in u and v plus one bright patch (no symmetry)."""
    v = (np.arange(h)[:, None] + 0.5) / h
    u = (np.arange(w)[None, :] + 0.5) / w
    img = np.stack([0.2 + u + 0 * v, 0.3 + 0.5 * np.cos(np.pi * v) ** 2 + 0 * u, 0.1 + v * u], -1)
    img[3:5, 6:9] = [12.0, 9.0, 6.0]
    return img.astype(np.float32)


def write_exr(path, img):
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img.shape[1], img.shape[0], 3, "float"))
    out.write_image(np.ascontiguousarray(img))
    out.close()


FLOOR = {
    "type": "quads",
    "vertices": [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]],
    "quads": [[0, 1, 2, 3]],
    "material": "white",
}
BALL = {"type": "sphere", "center": [0, 0, 0.6], "radius": 0.6, "material": "white"}
BASE = {
    "camera": {"position": [0, -5, 1.5], "look_at": [0, 0, 0.5], "up": [0, 0, 1], "fov": 50},
    "materials": {
        "white": {"type": "diffuse", "albedo": 0.7},
        "grey": {"type": "diffuse", "albedo": 0.4},
    },
}


def scene_doc(name, folder):
    if name == "envmap":
        path = folder / "env.exr"
        write_exr(path, env_image())
        return dict(
            BASE,
            shapes=[FLOOR, BALL],
            lights=[
                {"type": "envmap", "filename": str(path), "scale": 1.7, "to_world": ENV_TO_WORLD}
            ],
        )
    if name == "spot":
        return dict(
            BASE,
            shapes=[FLOOR, BALL],
            lights=[
                {
                    "type": "spot",
                    "position": [1, -1, 3],
                    "look_at": [0, 0, 0],
                    "intensity": [10, 8, 6],
                    "cutoff_angle": 30,
                    "scale": 2.5,
                }
            ],
        )
    assert name == "sphere-light"
    return dict(
        BASE,
        shapes=[
            FLOOR,
            BALL,
            {
                "type": "sphere",
                "center": [1.2, 0.5, 1.5],
                "radius": 0.3,
                "material": "grey",
                "emission": [8, 6, 4],
            },
        ],
    )


_MITSUBA, _SCENES = {}, {}


def scene(name, tmp_path_factory):
    if name not in _SCENES:
        folder = tmp_path_factory.mktemp(name)
        _SCENES[name] = build_scene(scene_doc(name, folder), str(folder / f"{name}.toml"))
    return _SCENES[name]


def mitsuba(name, tmp_path_factory):
    if name not in _MITSUBA:
        folder = tmp_path_factory.mktemp("mitsuba")
        _MITSUBA[name] = mitsuba_reference.mitsuba_batches(
            scene(name, tmp_path_factory), RES, RES, B, SAMPLES[name], MAX_LEN, str(folder)
        )
    return _MITSUBA[name]


@pytest.mark.full
@pytest.mark.parametrize("name", list(CLAIM))
@pytest.mark.parametrize("algorithm", ["pt", "bpt", "vcm"])
def test_lights_agree_with_mitsuba(name, algorithm, tmp_path_factory):
    ref = mitsuba(name, tmp_path_factory)
    imgs = batches(
        scene(name, tmp_path_factory), algorithm, RES, B, SAMPLES[name], seed=5, max_length=MAX_LEN
    )[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{name} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CLAIM[name]


def test_the_envmap_comparison_rejects_a_turned_map(tmp_path_factory):
    """The same comparison rejects the envmap turned by a quarter turn about its up axis."""
    ref = mitsuba("envmap", tmp_path_factory)
    folder = tmp_path_factory.mktemp("turned")
    doc = scene_doc("envmap", folder)
    doc["lights"][0]["to_world"] = [{"rotate": {"axis": [0, 1, 0], "angle": 90}}] + ENV_TO_WORLD
    imgs = batches(
        build_scene(doc, str(folder / "turned.toml")), "pt", RES, B, PER, seed=6, max_length=MAX_LEN
    )[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


def _directions(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_envmap_lookup_equals_mitsuba_eval(tmp_path):
    """vmlab's envmap radiance along 2000 random directions (and the poles and the seam) equals
    Mitsuba's `eval` of the same image, scale and to_world."""
    import mitsuba as mi
    from test_sampling import _radiance_many

    mi.set_variant("scalar_rgb")
    sc = build_scene(scene_doc("envmap", tmp_path), str(tmp_path / "envmap.toml"))
    l = int(sc.arrays.background[0])
    em = mitsuba_reference.mitsuba_dict(sc, 4, 4, 1, 2, str(tmp_path))[f"light-{l}"]
    emitter = mi.load_dict(em)
    d = np.concatenate(
        [_directions(2000, 1), [[0, 0, 1], [0, 0, -1], [0, 1, 0], [0, -1, 0], [1e-9, 0, 1]]]
    )
    ours = _radiance_many(sc.arrays, l, np.ascontiguousarray(d))[:, :3]
    theirs = np.empty_like(ours)
    for i, w in enumerate(d):
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(-w)
        theirs[i] = np.array(emitter.eval(si))
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5)


def test_spot_intensity_equals_mitsuba(tmp_path):
    """Radiant intensity of the spot toward 500 receivers spread over and beyond its cone (and on
    the beam-width and cutoff boundaries' neighbourhoods) equals Mitsuba's `sample_direction` weight
    times the squared distance."""
    import mitsuba as mi
    from test_sampling import _illuminate_many

    mi.set_variant("scalar_rgb")
    sc = build_scene(scene_doc("spot", tmp_path), str(tmp_path / "spot.toml"))
    l = [i for i, r in enumerate(sc.arrays.lights) if int(r[L_TYPE]) == L_SPOT][0]
    row = sc.arrays.lights[l]
    emitter = mi.load_dict(
        mitsuba_reference.mitsuba_dict(sc, 4, 4, 1, 2, str(tmp_path))[f"light-{l}"]
    )
    axis = row[7:10]
    rng = np.random.default_rng(2)
    cut = row[L_SPOT_CUTOFF]
    angles = np.concatenate(
        [
            rng.uniform(0, 1.3 * cut, 480),
            cut * np.array([0.749, 0.751, 0.999, 1.001]),
            np.linspace(0, cut, 16),
        ]
    )
    s, t = np.cross(axis, [0, 0, 1.0]), None
    s /= np.linalg.norm(s)
    t = np.cross(axis, s)
    for a in angles:
        phi = rng.uniform(0, 2 * math.pi)
        w = math.cos(a) * axis + math.sin(a) * (math.cos(phi) * s + math.sin(phi) * t)
        p = row[L_POS : L_POS + 3] + 2.0 * w
        ours = _illuminate_many(sc.arrays, l, p, np.full((1, 2), 0.5))[0]
        it = mi.Interaction3f()
        it.p = mi.Point3f(p)
        _, weight = emitter.sample_direction(it, mi.Point2f(0.5, 0.5))
        # the falloff to 5e-6 absolute: Mitsuba's float32 acos near the cutoff, where the ramp is
        # small
        np.testing.assert_allclose(
            ours[:3] / row[1:4],
            np.array(weight) * 4.0 / row[1:4],
            rtol=1e-5,
            atol=5e-6,
            err_msg=f"angle {a}",
        )
