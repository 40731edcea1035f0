"""Every technique estimates the same path-length images on glossy surfaces under an environment
map.

A rough-plastic floor and back wall (GGX alpha 0.3, diffuse base 0.7) and a rough-copper ball (GGX
alpha 0.3) lit by a lat-long map the test writes: a sky gradient and a bright patch (1.6 % of the
sphere, 17 % of the power). Both lobes are non-delta with pdfs non-zero in every direction, so for
each path length k every unweighted technique image estimates the same image: s = 0 (BSDF sampling
finds the map), next-event estimation s = 1 (the map's importance sampling and its pdf), the
connections and light tracing (light paths leaving the disc that bounds the scene, with the
emission pdf of the VCM technical report, Sec. 5.1), and merging at each camera vertex. A wrong
sampling pdf, emitted radiance or adjoint BSDF shows in the technique that uses it (MIS weights do
not enter unweighted images: the agreement of the weighted sums with Mitsuba is
tests/test_mitsuba_lights.py's and test_scene_library.py's). Per-block Welch tests and the image
mean at ALPHA against next-event estimation (tests/stats.py), as tests/test_microfacet_agreement.py
does for the glossy furnace. A mutant with the light paths' position pdf 5 % high fails it
(unweighted light tracing, p = 1e-8)."""

import os

import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene.format import build_scene


def env_image(h=16, w=32):
    """A sky brighter toward the horizon and a patch of 3 x 2 texels ten times brighter, 30-42
    degrees high behind the camera's right shoulder (lighting the floor, the wall and the ball)."""
    v = (np.arange(h)[:, None] + 0.5) / h
    u = (np.arange(w)[None, :] + 0.5) / w
    img = np.stack([0.3 + 0.4 * v + 0 * u, 0.35 + 0.3 * v + 0.1 * u, 0.6 + 0.1 * v + 0 * u], -1)
    img[4:6, 13:16] = [8.0, 7.0, 5.0]
    return img.astype(np.float32)


def write_exr(path, img):
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(img.shape[1], img.shape[0], 3, "float"))
    out.write_image(np.ascontiguousarray(img))
    out.close()


def glossy_envmap_scene(folder):
    path = os.path.join(folder, "sky.exr")
    write_exr(path, env_image())
    return build_scene(
        {
            "camera": {
                "position": [0.0, 1.6, 3.5],
                "look_at": [0.0, 0.4, 0.0],
                "up": [0.0, 1.0, 0.0],
                "fov": 50.0,
            },
            "materials": {
                "floor": {
                    "type": "roughplastic",
                    "distribution": "ggx",
                    "alpha": 0.3,
                    "diffuse_reflectance": 0.7,
                },
                "ball": {
                    "type": "roughconductor",
                    "material": "Cu",
                    "distribution": "ggx",
                    "alpha": 0.3,
                },
            },
            "shapes": [
                {
                    "type": "quads",
                    "vertices": [[-2, 0, 2], [2, 0, 2], [2, 0, -2], [-2, 0, -2]],
                    "quads": [[0, 1, 2, 3]],
                    "material": "floor",
                },
                {
                    "type": "quads",
                    "vertices": [[-2, 0, -1.2], [2, 0, -1.2], [2, 2.5, -1.2], [-2, 2.5, -1.2]],
                    "quads": [[0, 1, 2, 3]],
                    "material": "floor",
                },
                {"type": "sphere", "center": [0.3, 0.6, -0.4], "radius": 0.6, "material": "ball"},
            ],
            "lights": [{"type": "envmap", "filename": path}],
        },
        "glossy-envmap",
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return glossy_envmap_scene(str(tmp_path_factory.mktemp("envmap")))


RES, B, PER = 16, 12, 256
RADIUS_FACTOR = 0.02  # r = 5 cm: merging's blur bias measured within 2 % at 4x these samples
# the smallest uniform relative error of a technique's image rejected with probability 0.95
# (stats.detectable_error), asserted below: measured 1.4-2.6 % (k = 2, s-t techniques), 5-8 %
# (k = 2 merging, k = 3 s = 0 and light tracing), 10-17 % (k = 3 connection s2t2 and merging)
CLAIM = {2: 0.06, 3: 0.12}
CLAIM_WIDE = {"k2.merge_t2": 0.10, "k3.s2t2": 0.25, "k3.merge_t2": 0.20, "k3.merge_t3": 0.25}


@pytest.mark.full
def test_unweighted_techniques_agree_under_an_envmap(scene):
    """vcm only: its unweighted s-t images are bpt's bit for bit at the same seed (measured), and it
    adds merging."""
    _, layers = batches(
        scene,
        "vcm",
        RES,
        B,
        PER,
        seed=7,
        max_length=3,
        technique_layers=3,
        layers=True,
        radius_factor=RADIUS_FACTOR,
        schedule="constant",
    )
    for k in (2, 3):
        ref = layers[f"k{k}.s1t{k}.unweighted"]
        assert ref.mean() > (0.2 if k == 2 else 0.02)  # both lengths carry light (0.30 and 0.035)
        names = [f"k{k}.s{s}t{k + 1 - s}" for s in range(k + 1) if s != 1]
        names += [f"k{k}.merge_t{t}" for t in range(2, k + 1)]
        for name in names:
            img = layers[name + ".unweighted"]
            p = agreement_pvalue(ref, img)
            assert p > ALPHA, (
                f"unweighted {name} / k{k}.s1t{k} = {img.mean() / ref.mean():.4f}, p = {p:.2e}"
            )
            assert detectable_error(ref, img) < CLAIM_WIDE.get(name, CLAIM[k]), name
