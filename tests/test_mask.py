"""Mitsuba 3's `mask` (opacity): with probability `opacity` the material's own BSDF, else the ray
passes on unchanged (a delta lobe, docs/scene-format.md; kernels/bsdf.py's mask functions).

- The BSDF of a masked row: f, both pdfs and the lobe probabilities are the BSDF's times opacity;
  sampling follows the pdf (chi-square, tests/chi2.py) and passes through 1 - opacity of the time
  with weight 1.
- Against Mitsuba 3 (`scalar_rgb`): a floor and a coloured wall behind two masked panels (a float
  opacity 0.4 and a 2 x 2 raw bitmap, nearest), an area light and a constant background; vmlab pt,
  bpt and vcm against Mitsuba's path tracer with the block test of tests/stats.py on 16x16 blocks
  of a 32x32 image and the image mean (as tests/test_mitsuba_textures.py), and its power: the
  smallest uniform relative error rejected with probability 0.95 is below CLAIM = 1.5 %
  (measured: vmlab / Mitsuba mean - 1 = -0.16 % pt, -0.06 % bpt and vcm; p = 0.46, 1.0, 1.0;
  detectable error 0.80 % pt, 0.85 % bpt and vcm). Mutants show that it sees both masks (pt, full
  tier): the float opacity 0.5 for 0.4 (p = 3e-14, mean -1.3 %), the bitmap replaced by its mean
  (p = 4e-7, -0.3 %) or upside down (p = 5e-8, -0.5 %) are rejected. At max_depth 2 the
  pass-through counts as a bounce in both renderers.
- Energy: opacity 0 makes a surface invisible, the render equals the scene without it.
- Import and `vmlab check-import`; MIS: the engine's weights on paths through an opacity-0
  pass-through equal tests/oracle.py's.
"""

import dataclasses
import math

import mitsuba_reference
import numba as nb
import numpy as np
import pytest
from chi2 import SphericalDomain, chi2_discrete, chi2_test, frame_from_axis, sidak
from conftest import ALPHA
from smooth_sphere import write_ply_corners
from stats import agreement_pvalue, batches, detectable_error

from vmlab.kernels import bsdf
from vmlab.layout import EVENT_NONE, EVENT_PASS, M_MASKED, M_OPACITY, M_TYPE, T_MASKED_SMALLVCM
from vmlab.scene.format import build_scene

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 5, 16
CLAIM = 0.015


def write_png(path, img8):
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img8.shape[1], img8.shape[0], img8.shape[2], "uint8"))
    out.write_image(np.ascontiguousarray(img8))
    out.close()


OPACITY_TEXELS = np.array([[230, 25], [40, 200]])  # a raw 8-bit grey bitmap: opacity = texel / 255


def scene_doc(folder, masked=True):
    """A floor and a coloured back wall behind two masked panels (left: a red diffuse of opacity
    0.4; right: a white diffuse whose opacity is a 4 x 4 grey bitmap, nearest), lit by an emitting
    rectangle and a constant background. masked=False: the same panels opaque."""
    grey = np.repeat(OPACITY_TEXELS[:, :, None], 3, axis=2).astype(np.uint8)
    write_png(folder / "opacity.png", grey)
    write_png(folder / "opacity-flipped.png", np.ascontiguousarray(grey[::-1]))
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
                "vertices": [
                    [-1.5, -0.5, 0.1],
                    [-0.05, -0.5, 0.1],
                    [-0.05, -0.5, 2.3],
                    [-1.5, -0.5, 2.3],
                ],
                "quads": [[0, 1, 2, 3]],
                "material": "left",
            },
            {
                "type": "quads",
                "vertices": [[0.05, 0.3, 0.1], [1.5, 0.3, 0.1], [1.5, 0.3, 2.3], [0.05, 0.3, 2.3]],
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


def mitsuba_scene(folder, scene, opaque, max_len=MAX_LEN):
    """Mitsuba's dict of the scene (mitsuba_reference's, written from `opaque`, the scene with its
    panels unmasked) with each panel's BSDF wrapped in Mitsuba's own mask, the bitmap read by
    Mitsuba from the same file, and the textured panel's PLY given its texture coordinates."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    sc = scene.arrays
    d = mitsuba_reference.mitsuba_dict(opaque, RES, RES, SPP, max_len, str(folder))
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
            write_ply_corners(shape["filename"], sc.tri_v[rows], ("u", "v"), sc.tri_uv[rows])
            shape["bsdf"] = {"type": "mask", "opacity": bitmap, "bsdf": shape["bsdf"]}
    return mi.load_dict(d)


_CACHE = {}


def reference(tmp_path_factory, max_len=MAX_LEN):
    """(Mitsuba's B batch images, vmlab's scene) at Mitsuba's max_depth = max_len."""
    if max_len not in _CACHE:
        import mitsuba as mi

        folder = tmp_path_factory.mktemp("mask")
        scene = build_scene(scene_doc(folder), str(folder / "mask.toml"))
        opaque = build_scene(scene_doc(folder, masked=False), str(folder / "opaque.toml"))
        loaded = mitsuba_scene(folder, scene, opaque, max_len)
        ref = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
        _CACHE[max_len] = ref, scene
    return _CACHE[max_len]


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


# --- the BSDF of a masked row ---------------------------------------------------------------------

BSDF_DOC = {
    "camera": {"position": [0, -3, 0], "look_at": [0, 0, 0], "up": [0, 0, 1], "fov": 40},
    "materials": {
        "diffuse": {"type": "diffuse", "reflectance": [0.8, 0.4, 0.2], "opacity": 0.3},
        "rough": {
            "type": "roughconductor",
            "material": "Cu",
            "distribution": "ggx",
            "alpha": 0.3,
            "opacity": 0.6,
        },
        "plastic": {"type": "plastic", "diffuse_reflectance": 0.5, "opacity": 0.75},
        "plain": {"type": "diffuse", "reflectance": [0.8, 0.4, 0.2]},
        "plain_rough": {
            "type": "roughconductor",
            "material": "Cu",
            "distribution": "ggx",
            "alpha": 0.3,
        },
        "plain_plastic": {"type": "plastic", "diffuse_reflectance": 0.5},
    },
    "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "plain"}],
    "lights": [{"type": "constant", "radiance": 1}],
}
# (masked material, its unmasked twin, opacity)
MASKED = [
    ("diffuse", "plain", 0.3),
    ("rough", "plain_rough", 0.6),
    ("plastic", "plain_plastic", 0.75),
]
N_SAMPLES = 200_000
THRESHOLD = sidak(ALPHA, 2 * len(MASKED))
N = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


@pytest.fixture(scope="module")
def table():
    scene = build_scene(BSDF_DOC, "bsdf.toml")
    names = scene.material_names
    return scene.arrays.mats, scene.arrays.mitsuba_rows, {n: names.index(n) for n in names}


@nb.njit(cache=True)
def _sample_many(mats, m, n, wf, U, mitsuba):
    """Rows: f rgb, w_gen xyz, pdf, |cos|, event."""
    out = np.empty((U.shape[0], 9))
    for i in range(U.shape[0]):
        (fr, fg, fb), (x, y, z), p, c, ev = bsdf.sample(
            mats,
            m,
            (n[0], n[1], n[2]),
            (wf[0], wf[1], wf[2]),
            False,
            (U[i, 0], U[i, 1], U[i, 2]),
            mitsuba,
        )
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = fr, fg, fb, x, y, z
        out[i, 6], out[i, 7], out[i, 8] = p, c, ev
    return out


@nb.njit(cache=True)
def _evaluate_many(mats, m, n, wf, WG, light, mitsuba):
    """Rows: f rgb, |cos_gen|, pdf_fwd, pdf_rev, then the lobe probabilities (6)."""
    out = np.empty((WG.shape[0], 12))
    c = n[0] * wf[0] + n[1] * wf[1] + n[2] * wf[2]
    lobes = bsdf.lobe_probabilities(mats, m, c, mitsuba)
    for i in range(WG.shape[0]):
        w = (WG[i, 0], WG[i, 1], WG[i, 2])
        if light:
            r = bsdf.evaluate_light(mats, m, (n[0], n[1], n[2]), (wf[0], wf[1], wf[2]), w, mitsuba)
        else:
            r = bsdf.evaluate(mats, m, (n[0], n[1], n[2]), (wf[0], wf[1], wf[2]), w, mitsuba)
        for j in range(6):
            out[i, j] = r[j]
            out[i, 6 + j] = lobes[j]
    return out


def _w_fix(theta_deg):
    s, t, n = frame_from_axis(N)
    th = math.radians(theta_deg)
    return math.cos(th) * n + math.sin(th) * s


def test_a_masked_row_is_its_bsdfs_row_and_the_mask(table):
    mats, _, idx = table
    assert mats[idx["diffuse"], M_TYPE] == T_MASKED_SMALLVCM
    assert mats[idx["diffuse"], M_MASKED] == 1 and mats[idx["diffuse"], M_OPACITY] == 0.3
    assert mats[idx["plain"], M_MASKED] == 0
    # everything but the mask's columns (and a SmallVCM row's type) is the unmasked twin's row
    for masked, plain, _ in MASKED:
        a, b = mats[idx[masked]].copy(), mats[idx[plain]].copy()
        a[[M_TYPE, M_MASKED, M_OPACITY]] = b[[M_TYPE, M_MASKED, M_OPACITY]] = 0
        assert np.array_equal(a, b)


@pytest.mark.parametrize("masked,plain,opacity", MASKED)
@pytest.mark.parametrize("light", [False, True])
def test_evaluate_is_the_bsdf_scaled_by_opacity(table, masked, plain, opacity, light):
    mats, mitsuba, idx = table
    rng = np.random.default_rng(1)
    wg = rng.normal(size=(2000, 3))
    wg /= np.linalg.norm(wg, axis=1, keepdims=True)
    wf = _w_fix(50.0)
    a = _evaluate_many(mats, idx[masked], N, wf, wg, light, mitsuba)
    b = _evaluate_many(mats, idx[plain], N, wf, wg, light, mitsuba)
    assert np.any(b[:, 0] > 0)
    np.testing.assert_allclose(a[:, [0, 1, 2, 4, 5]], opacity * b[:, [0, 1, 2, 4, 5]], rtol=1e-12)
    np.testing.assert_array_equal(a[:, 3], b[:, 3])
    np.testing.assert_allclose(a[0, 6:9], opacity * b[0, 6:9], rtol=1e-12)  # lobe probabilities
    assert a[0, 9] == pytest.approx(opacity * b[0, 9] + 1 - opacity)  # p_refract: + pass-through
    assert a[0, 10] == pytest.approx(opacity * b[0, 10] + 1 - opacity)  # continuation


@pytest.mark.parametrize("masked,plain,opacity", MASKED)
def test_sampling_follows_the_pdf_and_passes_through_with_one_minus_opacity(
    table, masked, plain, opacity
):
    """Non-delta samples: chi-square against evaluate's forward pdf (opacity times the BSDF's; the
    rest of the samples, the pass-through and the BSDF's delta lobes, is the expected remainder);
    each sample's f and pdf are evaluate's. The pass-through: w_gen = -w_fix, pdf 1 - opacity,
    weight f |cos| / pdf = 1, drawn 1 - opacity of the time (a discrete chi-square over events)."""
    mats, mitsuba, idx = table
    m = idx[masked]
    wf = _w_fix(50.0)
    U = np.random.default_rng(7).random((N_SAMPLES, 3))
    out = _sample_many(mats, m, N, wf, U, mitsuba)
    ev = out[:, 8].astype(int)
    passed = ev == EVENT_PASS
    np.testing.assert_allclose(out[passed, 3:6], np.broadcast_to(-wf, (passed.sum(), 3)))
    np.testing.assert_allclose(out[passed, 6], 1 - opacity)
    np.testing.assert_allclose(out[passed, :3] * out[passed, 7:8] / out[passed, 6:7], 1.0)
    counts = [passed.sum(), (~passed).sum()]
    assert chi2_discrete(counts, [1 - opacity, opacity], THRESHOLD).passed
    smooth = (ev != EVENT_NONE) & (ev < 3)  # (plastic's coating, a delta lobe, is in the rest)
    e = _evaluate_many(mats, m, N, wf, out[smooth, 3:6], False, mitsuba)
    np.testing.assert_allclose(out[smooth, 6], e[:, 4], rtol=1e-9)
    np.testing.assert_allclose(out[smooth, :3], e[:, :3], rtol=1e-9)
    r = chi2_test(
        out[smooth, 3:6],
        lambda d: _evaluate_many(mats, m, N, wf, np.ascontiguousarray(d), False, mitsuba)[:, 4],
        SphericalDomain(),
        THRESHOLD,
        n_total=N_SAMPLES,
        res=(32, 64),
        name=masked,
    )
    r.assert_passed()


@needs_mitsuba
def test_a_pass_through_counts_as_a_bounce_as_in_mitsuba(tmp_path_factory):
    """Mitsuba's path integrator counts a mask's null interaction towards max_depth, and so does
    vmlab's max_length: at 2 segments (direct light only) the two agree, and vmlab at 3 (a
    pass-through not counted) is rejected (measured: p = 0.18 at 2; at 3 +29 % in the mean)."""
    ref, scene = reference(tmp_path_factory, max_len=2)
    imgs = batches(scene, "pt", RES, B, SPP, seed=5, max_length=2)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) > ALPHA
    longer = batches(scene, "pt", RES, B, SPP, seed=5, max_length=3)[0]
    assert agreement_pvalue(ref, longer, block=BLOCK) < ALPHA


# --- energy: an opacity-0 surface is not there ------------------------------------------------


def _without_panels(doc):
    doc = dict(doc, shapes=[s for s in doc["shapes"] if s["material"] not in ("left", "right")])
    return doc


@pytest.mark.parametrize("algorithm", ["pt", pytest.param("vcm", marks=pytest.mark.full)])
def test_an_invisible_mask_renders_as_the_scene_without_it(algorithm, tmp_path):
    """Both panels at opacity 0: every path through them passes on with weight 1 while shadow rays
    stay blocked (as in Mitsuba's path), so the light through them arrives by the delta lobe alone
    and the render is the scene's without the panels (block test; max_length 10, where the extra
    bounce a pass-through costs truncates nothing measurable: 9 and 10 give the same image). Its
    power: the detectable error is below CLAIM (measured: mean +0.24 % pt, +0.07 % vcm; p = 0.50,
    1.0; detectable error 1.27 % pt, 0.80 % vcm)."""
    doc = scene_doc(tmp_path)
    doc["materials"]["left"]["opacity"] = 0.0
    doc["materials"]["right"]["opacity"] = 0.0
    masked = build_scene(doc, str(tmp_path / "invisible.toml"))
    plain = build_scene(_without_panels(doc), str(tmp_path / "without.toml"))
    a = batches(plain, algorithm, RES, B, SPP, seed=1, max_length=10)[0]
    b = batches(masked, algorithm, RES, B, SPP, seed=2, max_length=10)[0]
    rel = b.mean() / a.mean() - 1.0
    assert agreement_pvalue(a, b, block=BLOCK) > ALPHA, f"mean {rel:+.4f}"
    assert detectable_error(a, b, block=BLOCK) < CLAIM


# --- import from Mitsuba XML and `vmlab check-import` ------------------------------------------

MASK_XML = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="4"/></integrator>
    <sensor type="perspective"><float name="fov" value="45"/>
        <transform name="to_world"><lookat origin="0, -4, 1" target="0, 0, 0.5" up="0, 0, 1"/>
        </transform>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="8"/>
        </film></sensor>
    <texture type="bitmap" id="alpha"><string name="filename" value="opacity.png"/>
        <boolean name="raw" value="true"/><string name="filter_type" value="nearest"/></texture>
    <shape type="rectangle" id="plain-mask">
        <bsdf type="mask" id="m1"><float name="opacity" value="0.3"/>
            <bsdf type="diffuse"><rgb name="reflectance" value="0.6, 0.2, 0.1"/></bsdf></bsdf>
    </shape>
    <shape type="rectangle" id="textured-mask">
        <transform name="to_world"><translate z="1"/></transform>
        <bsdf type="mask" id="m2"><ref name="opacity" id="alpha"/>
            <bsdf type="twosided"><bsdf type="roughconductor"><float name="alpha" value="0.2"/>
            </bsdf></bsdf></bsdf>
    </shape>
    <shape type="rectangle" id="two-faces">
        <transform name="to_world"><translate z="2"/></transform>
        <bsdf type="mask" id="m3"><float name="opacity" value="0.8"/>
            <bsdf type="twosided"><bsdf type="diffuse"/>
            <bsdf type="plastic"/></bsdf></bsdf>
    </shape>
    <shape type="rectangle" id="nested">
        <transform name="to_world"><translate z="3"/></transform>
        <bsdf type="mask" id="m4"><float name="opacity" value="0.5"/>
            <bsdf type="mask"><float name="opacity" value="0.6"/>
            <bsdf type="diffuse"/></bsdf></bsdf>
        <emitter type="area"><rgb name="radiance" value="1"/></emitter>
    </shape>
</scene>
"""


def _mask_xml(folder):
    grey = np.repeat(OPACITY_TEXELS[:, :, None], 3, axis=2).astype(np.uint8)
    write_png(folder / "opacity.png", grey)
    (folder / "masks.xml").write_text(MASK_XML)
    return str(folder / "masks.xml")


def test_mask_is_imported_as_opacity(tmp_path):
    from vmlab.scene.mitsuba_xml import read_xml

    doc, warnings, _ = read_xml(_mask_xml(tmp_path))
    assert not [w for w in warnings if "mask" in w], warnings
    mats = doc["materials"]
    assert mats["m1"]["opacity"] == 0.3 and mats["m1"]["two_sided"] is False
    assert mats["m2"]["type"] == "roughconductor" and mats["m2"]["opacity"] == "alpha"
    assert mats["m3"]["type"] == "twosided" and mats["m3"]["opacity"] == 0.8
    assert mats["m4"]["opacity"] == pytest.approx(0.3)  # a mask of a mask: the product
    scene = build_scene(doc, str(tmp_path / "masks.toml"))
    a = scene.arrays
    names = scene.material_names
    assert a.mats[names.index("m1"), M_OPACITY] == 0.3
    # one-sided m1 is, from behind, a black surface masked alike; m3's back face is masked too
    back = int(a.mats[names.index("m1"), 12]) - 1
    assert a.mats[back, M_MASKED] == 1 and a.mats[back, M_OPACITY] == 0.3
    back3 = int(a.mats[names.index("m3"), 12]) - 1
    assert a.mats[back3, M_MASKED] == 1 and a.mats[back3, M_OPACITY] == 0.8


@needs_mitsuba
def test_check_import_compares_opacity(tmp_path, monkeypatch):
    """check-import agrees on every mask (the opacity, the bitmap's at sample uvs, and the nested
    BSDF), and reports an opacity the importer got wrong, naming it."""
    from vmlab.scene import mitsuba_plugins
    from vmlab.scene.mitsuba_check import check

    path = _mask_xml(tmp_path)
    rep = check(path)
    assert rep.disagreements == [], "\n".join(rep.disagreements)
    assert not [n for n in rep.notes if "Mask" in n], rep.notes
    translate = mitsuba_plugins._mask

    def wrong(x, node, p, two_sided):
        out = translate(x, node, p, two_sided)
        if isinstance(out.get("opacity"), float):
            out["opacity"] = min(1.0, out["opacity"] + 0.1)
        return out

    entry = mitsuba_plugins.lookup("bsdf", "mask")
    monkeypatch.setitem(
        mitsuba_plugins._BY_TYPE, ("bsdf", "mask"), dataclasses.replace(entry, translate=wrong)
    )
    bad = check(path).disagreements
    assert len([b for b in bad if "opacity" in b]) == 3, bad


# --- MIS through a pass-through vertex: the engine's weights against the oracle -------------------

VEIL = """
[materials.veil]
type = "diffuse"
albedo = [0.6, 0.5, 0.4]
opacity = 0.0

[[shapes]]
type = "triangles"
vertices = [[-1.0, 0.2, -1.2], [1.0, 0.2, -1.2], [1.0, -0.2, 1.2], [-1.0, -0.2, 1.2]]
triangles = [[0, 1, 2], [2, 3, 0]]
material = "veil"
"""


@pytest.mark.parametrize("light", ["ceiling", pytest.param("point", marks=pytest.mark.full)])
def test_mis_weights_through_a_pass_through_equal_the_oracle(light, tmp_path):
    """A Cornell box with a tilted veil of opacity 0 across it, so that random paths pass through
    it: a pure delta vertex (the pass-through, p_refract 1), which tests/oracle.py expresses as it
    does glass. tests/test_mis.py's property runs on these paths: the engine's weights (dVCM, dVC,
    dVM through the pass-through, as any specular vertex) equal the brute-force oracle's for every
    technique subset, and sum to one. A mutant whose continue_path updates the MIS quantities
    after a pass-through as after a non-specular scattering is rejected (measured: a connection's
    weight 0.9967 where the oracle's is 1). (A vertex of opacity between 0 and 1 mixes a delta lobe
    with non-delta ones, which the oracle does not express, as for plastic's coating.)"""
    import test_mis

    from vmlab.scene import SCENE_DIR

    base = open(f"{SCENE_DIR}/cbox-spheres-{light}.toml").read()
    path = tmp_path / f"veil-{light}.toml"
    path.write_text(base + VEIL)
    check = test_mis.test_engine_weights_equal_the_oracle.hypothesis.inner_test
    through = 0
    for seed in range(40):
        k = 2 + seed % 5
        p = test_mis.random_path(str(path), k, seed)
        through += any(
            p.sc.mats[int(p.mat[i]), M_MASKED] == 1 and p.specular(i) for i in range(1, p.k)
        )
        check((str(path), k, seed), 2.0, 0.01, 1000)
    assert through >= 5, through


GREY_MEAN = 0.5  # placeholder
MUTANTS = {
    "float opacity 0.5 for 0.4": lambda d: d["materials"]["left"].update(opacity=0.5),
    "bitmap opacity replaced by its mean": lambda d: d["materials"]["right"].update(
        opacity=float(np.mean(OPACITY_TEXELS)) / 255
    ),
    "bitmap opacity upside down": lambda d: d["materials"]["right"]["opacity"].update(
        filename="opacity-flipped.png"
    ),
}


@needs_mitsuba
@pytest.mark.full
@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_the_comparison_rejects_a_wrong_opacity(mutant, tmp_path_factory):
    """The same comparison sees both masks: the float opacity 0.5 for 0.4, the bitmap replaced by
    its mean or turned upside down are each rejected."""
    ref, _ = reference(tmp_path_factory)
    folder = tmp_path_factory.mktemp("mutant")
    doc = scene_doc(folder)
    MUTANTS[mutant](doc)
    imgs = batches(
        build_scene(doc, str(folder / "mutant.toml")), "pt", RES, B, SPP, seed=6, max_length=MAX_LEN
    )[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA
