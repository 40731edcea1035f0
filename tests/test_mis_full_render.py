"""The renderer with the non-recursive MIS (Params.mis_mode > 0, engine/mis_full.py).

1. Power and balance weights from the recorded density lists reproduce the recursive renderer's
   image sample for sample (the same random numbers: relative 1e-9, measured about 1e-16), for
   every light type (area, point, directional, background, envmap, spot, sphere), specular and
   glossy vertices, and several technique subsets: the recording and the assembly of every
   technique's path are right.
2. Correlation-aware VCM is unbiased (beyond merging's own bias, made small by a small radius):
   its image agrees with BDPT's (per-block Welch tests, tests/stats.py), and it differs from the
   balance heuristic's image where merging carries weight.
3. `mis` is validated with errors that name the flag and the allowed values.
"""

import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches

from vmlab import load_scene
from vmlab.accel import Accel
from vmlab.engine import bidirectional
from vmlab.engine.params import MIS_CORRELATION, MIS_FULL, MIS_RECURSIVE, make_params
from vmlab.engine.state import FilmArrays
from vmlab.errors import VmlabError
from vmlab.kernels.camera import camera_array
from vmlab.scene.format import build_scene
from vmlab.settings import RenderSettings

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


def built(name, folder):
    if name == "envmap":
        import OpenImageIO as oiio

        img = np.random.default_rng(1).random((8, 16, 3)).astype(np.float32) + 0.2
        out = oiio.ImageOutput.create(str(folder / "env.exr"))
        out.open(str(folder / "env.exr"), oiio.ImageSpec(16, 8, 3, "float"))
        out.write_image(img)
        out.close()
        doc = dict(
            BASE,
            shapes=[FLOOR, BALL],
            lights=[{"type": "envmap", "filename": str(folder / "env.exr")}],
        )
    elif (
        name == "smooth-textured"
    ):  # shading normals (adjoint factors) and a textured roughness and floor
        from test_shading_normals import scene_doc

        doc = scene_doc(material="plastic")
        doc["materials"]["plastic"] = {
            "type": "roughconductor",
            "distribution": "ggx",
            "material": "Cu",
            "alpha": {"type": "checkerboard", "color0": 0.1, "color1": 0.4},
        }
        doc["materials"]["floor"]["reflectance"] = {
            "type": "checkerboard",
            "color0": 0.2,
            "color1": 0.6,
            "to_uv": {"scale": [4, 4]},
        }
    elif name == "spot":
        doc = dict(
            BASE,
            shapes=[FLOOR, BALL],
            lights=[
                {
                    "type": "spot",
                    "position": [1, -1, 3],
                    "look_at": [0, 0, 0],
                    "intensity": [10, 8, 6],
                    "cutoff_angle": 30,
                }
            ],
        )
    else:
        doc = dict(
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
    return build_scene(doc, str(folder / f"{name}.toml"))


def render(scene, mode, beta, techniques, w=16, seed=3):
    sc = scene.arrays
    n = w * w
    prm = make_params(
        seed, 1, 8, n, n, techniques, False, beta, 0.02 * scene.bounds[3], 0, mis_mode=mode
    )
    film = FilmArrays(np.zeros((n, 3)), np.zeros((0, 2, n, 3)))
    bidirectional(Accel(sc), sc, camera_array(scene.camera, w, w), prm, film)
    return film.sum


VCM = ("s0", "nee", "conn", "lt", "merge")
CASES = [
    (VCM, 2.0),
    (("s0", "nee", "conn", "lt"), 1.0),
    (("merge",), 1.5),
    (("nee", "lt", "merge"), 2.0),
]


@pytest.mark.parametrize(
    "name",
    [
        "cbox-spheres-ceiling",
        "cbox-spheres-point",
        "cbox-glossy-spheres-sun",
        "cbox-glossy-spheres-sky",
        "cbox-glass-ceiling",
        "envmap",
        "spot",
        "sphere-light",
        "smooth-textured",
    ],
)
def test_full_lists_reproduce_the_recursive_image(name, tmp_path):
    scene = load_scene(name) if name.startswith("cbox") else built(name, tmp_path)
    for techniques, beta in CASES:
        want = render(scene, MIS_RECURSIVE, beta, techniques)
        got = render(scene, MIS_FULL, beta, techniques)
        assert want.max() > 0
        dev = np.abs(got - want).max() / want.max()
        assert dev <= 1e-9, (name, techniques, beta, dev)


def test_correlation_aware_weights_change_the_image_where_merging_counts():
    scene = load_scene("cbox-glass-ceiling")
    balance = render(scene, MIS_FULL, 1.0, VCM)
    correl = render(scene, MIS_CORRELATION, 1.0, VCM)
    assert not np.array_equal(balance, correl)
    assert abs(correl.mean() / balance.mean() - 1.0) < 0.05  # the same estimand, other weights


@pytest.mark.full
def test_correlation_aware_vcm_agrees_with_bpt():
    ref = batches("cbox-empty-ceiling", "bpt", 16, 12, 8, seed=100, max_length=5)[0]
    imgs = batches(
        "cbox-empty-ceiling",
        "vcm",
        16,
        12,
        8,
        seed=1,
        radius_factor=0.01,
        schedule="constant",
        mis="correlation",
        max_length=5,
    )[0]
    p = agreement_pvalue(ref, imgs)
    assert p > ALPHA, f"correlation-aware vcm disagrees with bpt: p = {p:.2e}"


@pytest.mark.full
def test_correlation_aware_vcm_agrees_with_bpt_through_glass():
    """Caustics through the glass sphere, where merging carries most of the weight."""
    ref = batches("cbox-spheres-ceiling", "bpt", 16, 16, 16, seed=100, max_length=6)[0]
    imgs = batches(
        "cbox-spheres-ceiling",
        "vcm",
        16,
        16,
        16,
        seed=1,
        radius_factor=0.01,
        schedule="constant",
        mis="correlation",
        max_length=6,
    )[0]
    p = agreement_pvalue(ref, imgs)
    assert p > ALPHA, f"correlation-aware vcm disagrees with bpt: p = {p:.2e}"


def test_mis_setting_errors_name_the_flag_and_the_choices():
    with pytest.raises(
        VmlabError,
        match=r"--mis: unknown MIS weighting 'balanced'; allowed: power, balance, "
        r"correlation, variance",
    ):
        RenderSettings(algorithm="vcm", mis="balanced", resolution=8, max_length=4)
    with pytest.raises(
        VmlabError, match=r"--mis: correlation-aware weights .* allowed: pt, bpm, bpt, vcm"
    ):
        RenderSettings(algorithm="ppm", mis="correlation", resolution=8, max_length=4)
    with pytest.raises(
        VmlabError, match=r"--mis-beta: an exponent applies to --mis power and variance only"
    ):
        RenderSettings(algorithm="vcm", mis="balance", mis_beta=3.0, resolution=8, max_length=4)
    s = RenderSettings(algorithm="vcm", mis="balance", resolution=8, max_length=4)
    assert s.mis_beta == 1.0 and s.mis_mode == MIS_RECURSIVE
    assert (
        RenderSettings(algorithm="vcm", mis="correlation", resolution=8, max_length=4).mis_mode
        == MIS_CORRELATION
    )


def test_experiment_configs_take_mis_per_method(tmp_path):
    from vmlab.exp.config import load_config

    cfg = tmp_path / "m.toml"
    body = (
        'scenes = ["cbox-empty-ceiling"]\n[checkpoints]\niterations = [1, 2]\n'
        '[[methods]]\nalgorithm = "vcm"\n'
    )
    cfg.write_text(body + 'mis = ["power", "correlation"]\n')
    # the default (power) is left out of a method's settings, so earlier runs keep their
    # fingerprints
    assert [m.settings.get("mis", "power") for m in load_config(str(cfg)).methods] == [
        "power",
        "correlation",
    ]
    cfg.write_text(body + 'mis = "balanced"\n')
    with pytest.raises(
        VmlabError, match=r"m\.toml: methods\[0\]\.mis: .*balanced.*power, balance, correlation"
    ):
        load_config(str(cfg))
