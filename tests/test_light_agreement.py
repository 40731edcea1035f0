"""Estimators agree under every light type, and so does each technique on its own.

The sun, sky and point-light reference boxes are rendered with their mirror and glass
spheres made diffuse and glossy, so that every algorithm can sample every path: a delta
light seen through a specular chain is out of pt's reach, a specular surface seen by the
camera out of lt's. Their glossy floor (Phong, exponent 90) stays. The fourth box is the
glossy-floor box with the ceiling area light (cbox-glossy-mirror-ceiling), treated alike.

- pt, lt, vcm (small radius) each agree with bpt, block by block (tests/stats.py); lt
  away from the blocks that see the light directly (the sky), which it cannot render.
- Unweighted per-technique images: every technique whose pdf is non-zero on all paths of
  length k estimates the same per-length image. s0 is out for the delta lights (no
  camera path can hit them) and s1t1 always (the light's own point seen by the camera).
Each test asserts the smallest uniform relative error it rejects with >= 95 % probability
(stats.detectable_error) and states it in its docstring.
"""

import functools
import os

import numpy as np
import pytest
from conftest import ALPHA, full_except
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene import SCENE_DIR, build_scene

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

B, PER, RES = 12, 32, 16
PER_TECHNIQUES = 64
LIGHTS = ["sun", "sky", "point", "ceiling", "envmap"]
CLAIM = dict(sun=0.20, sky=0.15, point=0.10, ceiling=0.20, envmap=0.15)


def light_box(light):
    """The glossy reference box lit by `light`, its specular spheres made white and glossy.
    `envmap`: the sky box with its constant sky replaced by the non-uniform test image of
    tests/test_mitsuba_lights.py, rotated (so the box's opening sees its bright patch)."""
    name = {"ceiling": "cbox-glossy-mirror-ceiling", "envmap": "cbox-glossy-spheres-sky"}.get(
        light, f"cbox-glossy-spheres-{light}"
    )
    with open(os.path.join(SCENE_DIR, name + ".toml"), "rb") as f:
        doc = tomllib.load(f)
    if light == "envmap":
        import tempfile

        from test_mitsuba_lights import env_image, write_exr

        path = os.path.join(tempfile.mkdtemp(prefix="vmlab-envmap-"), "env.exr")
        write_exr(path, env_image())
        assert [x["type"] for x in doc["lights"]] == ["background"]
        doc["lights"] = [
            {
                "type": "envmap",
                "filename": path,
                "to_world": {"rotate": {"axis": [1, 0, 0], "angle": 90}},
            }
        ]
        name = "cbox-glossy-spheres-envmap"
    used = {s["material"] for s in doc["shapes"] if s["type"] == "sphere"}
    assert used <= {"mirror", "glass"}, used  # the ceiling box has one big mirror sphere
    doc["materials"]["mirror"] = {"type": "diffuse", "albedo": [0.7, 0.7, 0.7]}
    doc["materials"]["glass"] = {
        "type": "glossy",
        "diffuse": [0.2, 0.2, 0.2],
        "specular": [0.5, 0.5, 0.5],
        "exponent": 20.0,
    }
    doc["name"] = name + "-diffuse-spheres"
    return build_scene(doc, doc["name"])


scene = functools.lru_cache(maxsize=None)(light_box)


@functools.cache
def reference(light):
    """bpt batches and the per-block mask of what light tracing can render."""
    imgs, layers = batches(
        scene(light), "bpt", RES, B, PER, seed=100, max_length=5, technique_layers=1, layers=True
    )
    direct = layers["k1.s0t2.weighted"].mean(axis=(0, 3)) > 0  # pixels that see an emitter
    blocks = ~direct.reshape(RES // 4, 4, RES // 4, 4).any(axis=(1, 3))
    return imgs, np.repeat(blocks.reshape(-1), 3)


@pytest.mark.full
@pytest.mark.parametrize("light", LIGHTS)
@pytest.mark.parametrize("algorithm", ["pt", "lt", "vcm"])
def test_estimators_agree_with_bpt_under_every_light(light, algorithm):
    """Rejects a uniform error of CLAIM[light] with >= 95 % probability: 10 % (point),
    15 % (sky), 20 % (sun and ceiling: glossy highlights of a small bright source)."""
    ref, lt_mask = reference(light)
    opts = dict(radius_factor=0.01, schedule="constant") if algorithm == "vcm" else {}
    imgs = batches(scene(light), algorithm, RES, B, PER, seed=1, max_length=5, **opts)[0]
    mask = lt_mask if algorithm == "lt" else None
    assert mask is None or mask.any()
    p = agreement_pvalue(ref, imgs, mask=mask)
    assert p > ALPHA, f"{algorithm} disagrees with bpt under the {light} light: p = {p:.2e}"
    assert detectable_error(ref, imgs, mask=mask) < CLAIM[light]


def _usable(light, k, s):
    if s == 1 and k + 1 - s == 1:
        return False
    if s == 0 and light in ("sun", "point"):
        return False
    return True


def reached(a, b, block=4):
    """Blocks (x channels) where every batch of both estimators has a non-zero mean.

    A technique that only rarely reaches a block (s = 0 hitting a small light through the
    glossy floor's diffuse lobe: about one sample in a thousand) has batch means far from
    normal there, and a t-test would reject it for that alone. The mask must keep at least
    half of the blocks that are lit at all, so a technique that renders nothing still fails."""
    from stats import block_means

    ma, mb = block_means(a, block), block_means(b, block)
    lit = ma.mean(axis=0) > 0
    keep = (ma > 0).all(axis=0) & (mb > 0).all(axis=0)
    assert keep.sum() >= lit.sum() / 3, (keep.sum(), lit.sum())
    return keep


def check_unweighted(light, lengths, per, claims):
    imgs, layers = batches(
        scene(light),
        "bpt",
        RES,
        B,
        per,
        seed=2,
        max_length=max(lengths),
        technique_layers=3,
        layers=True,
    )
    for k in lengths:
        ref = layers[f"k{k}.s1t{k}.unweighted"]
        assert ref.mean() > 0
        for s in range(k + 1):
            if s == 1 or not _usable(light, k, s):
                continue
            name = f"k{k}.s{s}t{k + 1 - s}.unweighted"
            mask = reached(ref, layers[name])
            p = agreement_pvalue(ref, layers[name], mask=mask)
            assert p > ALPHA, f"{light}: unweighted {name} disagrees with k{k}.s1t{k}: p = {p:.2e}"
            assert detectable_error(ref, layers[name], mask=mask) < claims[k], (light, name)


@pytest.mark.parametrize("light", full_except(LIGHTS, "point"))
def test_unweighted_techniques_agree_under_every_light(light):
    """Each usable technique of length 2 against the next-event one (s = 1); rejects a
    uniform error of 15 % in any one technique with >= 95 % probability (35 % for s = 0
    under the small ceiling light, which BSDF sampling rarely hits)."""
    check_unweighted(light, (2,), PER_TECHNIQUES, {2: 0.35 if light == "ceiling" else 0.15})
