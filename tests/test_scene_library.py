"""vmlab's scene library (tools/generate_library.py): the committed XML and TOML files are
what the generator writes, the TOML is the XML's translation, and vmlab agrees with Mitsuba 3 on
them (slow: the room's light arrives after many diffuse bounces, so it takes many samples)."""

import functools
import importlib.util
import os

import mitsuba_reference
import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.scene import SCENE_DIR, load_scene
from vmlab.scene.mitsuba_xml import load_xml


def generator():
    spec = importlib.util.spec_from_file_location(
        "genlib", os.path.join(os.path.dirname(__file__), "..", "tools", "generate_library.py")
    )
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    return gen


def test_library_files_are_up_to_date(tmp_path):
    gen = generator()
    gen.write(str(tmp_path))
    for name in gen.SCENES:
        for rel in (f"xml/{name}.xml", f"{name}.toml"):
            with open(os.path.join(SCENE_DIR, rel)) as a, open(tmp_path / rel) as b:
                assert a.read() == b.read(), rel
    # matpreview's meshes byte for byte, its environment map pixel for pixel (an EXR's header may
    # name the OpenImageIO version that wrote it)
    for rel in ("prism.ply",):
        with (
            open(os.path.join(SCENE_DIR, "matpreview", rel), "rb") as a,
            open(tmp_path / "matpreview" / rel, "rb") as b,
        ):
            assert a.read() == b.read(), rel
    sky = [_read_exr(os.path.join(d, "matpreview", "sky.exr")) for d in (SCENE_DIR, str(tmp_path))]
    assert np.array_equal(*sky)


def _read_exr(path):
    import OpenImageIO as oiio

    return oiio.ImageBuf(path).get_pixels(oiio.FLOAT)


def test_the_room_toml_is_the_xml():
    a = load_scene("vcm-room")
    b = load_xml(os.path.join(SCENE_DIR, "xml", "vcm-room.xml"))
    for k in a.arrays._fields:
        assert np.array_equal(getattr(a.arrays, k), getattr(b.arrays, k)), k
    assert a.render_defaults == b.render_defaults == {"resolution": (320, 240), "max_length": 12}
    assert a.n_triangles < 1000  # modest: the experiments run on 2 cores


def test_matpreview_toml_is_the_xml_and_has_every_material():
    a = load_scene("matpreview")
    b = load_xml(os.path.join(SCENE_DIR, "xml", "matpreview.xml"))
    for k in a.arrays._fields:
        assert np.array_equal(getattr(a.arrays, k), getattr(b.arrays, k)), k
    assert a.render_defaults == {"resolution": (320, 240), "max_length": 8}
    doc = read_toml(os.path.join(SCENE_DIR, "matpreview.toml"))
    types = {m["type"] for m in doc["materials"].values()}
    assert types == {
        "diffuse",
        "plastic",
        "roughplastic",
        "conductor",
        "roughconductor",
        "glass",
        "roughdielectric",
        "thindielectric",
        "twosided",
    }, types
    rough = [m for m in doc["materials"].values() if m["type"] == "roughconductor"]
    assert {("alpha_u" in m) for m in rough} == {True, False}  # one isotropic, one anisotropic
    assert [x["type"] for x in doc["lights"]] == ["envmap"]
    assert a.n_triangles < 1000  # cheap enough for every algorithm on 2 cores


def read_toml(path):
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    with open(path, "rb") as f:
        return tomllib.load(f)


def _winsorized_mean(img):
    """The image mean with every pixel above the 99th percentile of pixel means (8 of 768 at
    32x24) lowered to it. Density estimates on matpreview's sharp lobes (the brushed prism's
    anisotropic highlight) have rare single-sample fireflies at these sample counts: ppm at seed 3
    puts 177 into one pixel whose neighbours in rank hold 4.5, a 44 % move of the plain mean of
    an unbiased estimate; a bias over the image still moves this mean as it moves the plain one."""
    m = img.mean(axis=-1)
    return float(np.minimum(m, np.percentile(m, 99.0)).mean())


@pytest.fixture(scope="module")
def matpreview_mean():
    """The (winsorized) image mean of matpreview at 32x24 by vcm (256 iterations): the yardstick of
    the next test (the absolute level is Mitsuba's business: test_library_scene_agrees_with_mitsuba,
    slow)."""
    from vmlab.render import Renderer

    return _winsorized_mean(
        Renderer(load_scene("matpreview"), algorithm="vcm", resolution=(32, 24), seed=99)
        .render_chunk(1, 256)
        .image()
    )


# iterations and the allowed |mean / yardstick - 1| of each algorithm, from the spread of 8 seeds
# at half these iterations (pt, bpt, vcm within 9 %, ppm, sppm, bpm within 19 %: the sun's caustics
# through the glass and the pane make the density estimates heavy-tailed at 768 light paths)
MATPREVIEW_RUNS = {
    "pt": (64, 0.15),
    "bpt": (64, 0.15),
    "vcm": (64, 0.15),
    "ppm": (256, 0.35),
    "sppm": (256, 0.35),
    "bpm": (256, 0.35),
}


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ["el", "pt", "lt", "ppm", "sppm", "bpm", "bpt", "vcm"])
def test_matpreview_renders_with_every_algorithm(algorithm, matpreview_mean):
    from vmlab.render import Renderer

    n = MATPREVIEW_RUNS.get(algorithm, (64,))[0]
    img = (
        Renderer(load_scene("matpreview"), algorithm=algorithm, resolution=(32, 24), seed=3)
        .render_chunk(1, n)
        .image()
    )
    assert img.shape == (24, 32, 3) and np.isfinite(img).all() and img.min() >= 0
    ratio = _winsorized_mean(img) / matpreview_mean
    if (
        algorithm == "el"
    ):  # |cos| x albedo at the first hit: a preview, not an estimate of the image
        assert 0.1 < img.mean() <= 1.0
    elif algorithm == "lt":
        # light tracing cannot render the sky seen directly nor anything seen through a delta
        # surface (the gold sphere, the glass ball, the pane): measured 0.85-0.99 of the image
        assert 0.7 < ratio < 1.05, ratio
    else:
        assert abs(ratio - 1) < MATPREVIEW_RUNS[algorithm][1], ratio


RES, B, BLOCK = (64, 48), 8, 16


@functools.cache
def _mitsuba(name, spp):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    scene = mi.load_file(
        os.path.join(SCENE_DIR, "xml", name + ".xml"), width=str(RES[0]), height=str(RES[1])
    )
    return np.array(
        [np.array(mi.render(scene, seed=b, spp=spp), dtype=np.float64) for b in range(B)]
    )


@pytest.mark.slow
@pytest.mark.skipif(not mitsuba_reference.available(), reason="Mitsuba 3 is not installed")
@pytest.mark.parametrize(
    "name, algorithm, per, spp, claim",
    [
        ("vcm-room", "pt", 256, 256, 0.03),
        ("vcm-room", "bpt", 64, 256, 0.04),
        ("vcm-room", "vcm", 64, 256, 0.04),
        # veach-mis: its smallest lights are sub-pixel and 600x brighter than the largest, so at 64
        # samples a pixel the block noise lets the test see only about a 31 % error (measured): a
        # check of the scene's meaning, not a precision test (tests/test_mitsuba.py and
        # test_mitsuba_lights.py pin rough conductors and sphere lights to 1-4 %)
        ("veach-mis", "pt", 64, 64, 0.35),
        ("veach-mis", "vcm", 64, 64, 0.35),
        # matpreview: every material under the envmap's sun; measured 2.0 % (pt), 2.4 % (vcm), 2.9 %
        # (bpt)
        ("matpreview", "pt", 256, 256, 0.03),
        ("matpreview", "vcm", 64, 256, 0.035),
        ("matpreview", "bpt", 64, 256, 0.04),
    ],
)
def test_library_scene_agrees_with_mitsuba(name, algorithm, per, spp, claim):
    """The library scenes, against Mitsuba's path tracer (bpt and vcm on vcm-room were 3 % low
    before the connection's shadow-ray fix: docs/scene-library.md)."""
    ref = _mitsuba(name, spp)
    imgs = batches(os.path.join(SCENE_DIR, "xml", name + ".xml"), algorithm, RES, B, per, seed=11)[
        0
    ]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{name} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < claim


@pytest.mark.slow
def test_connections_agree_with_pt_in_a_closed_room():
    """The room's six walls (2 triangles each, diffuse 0.7) and a small ceiling light, camera
    inside: bpt restricted to nee and conn against pt, max length 3. It found the connection's
    shadow ray ending past the light vertex (camerapass.connect; tests/test_connection.py pins it):
    -0.51 % +- 0.02 % before the fix."""
    from vmlab.scene.format import build_scene
    from vmlab.scene.mitsuba_xml import read_xml

    doc = read_xml(os.path.join(SCENE_DIR, "xml", "vcm-room.xml"))[0]
    light = {
        "type": "rectangle",
        "material": "white",
        "emission": [5, 5, 5],
        "to_world": [
            {"scale": 0.3},
            {"rotate": {"axis": [1, 0, 0], "angle": 90}},
            {"translate": [0, 2.59, 0]},
        ],
    }
    scene = build_scene(
        {
            "camera": doc["camera"],
            "materials": {"white": {"type": "diffuse", "albedo": 0.7}},
            "shapes": [dict(w, material="white") for w in doc["shapes"][:6]] + [light],
        },
        "closed room",
    )
    ref = batches(scene, "pt", (32, 24), B, 1024, seed=1, max_length=3)[0]
    imgs = batches(scene, "bpt", (32, 24), B, 128, seed=2, max_length=3, techniques="nee,conn")[0]
    assert agreement_pvalue(ref, imgs, block=8) > ALPHA, (
        f"bpt / pt - 1 = {imgs.mean() / ref.mean() - 1:+.4f}"
    )
