"""Mitsuba 3's normalmap and bumpmap wrappers (engine/vertex.py perturb_normal).

Kernel tests: the perturbed frame against a naive version written from Mitsuba's description
(normalmap.cpp, bumpmap.cpp: the map's local normal, its flip where wi sees it from the other side,
the tangent), the bump map's gradient against finite differences of the bilinear lookup and
against Mitsuba's own eval_1_grad, and the shadowing term (Estevez et al. 2019) by hand.

Renders: a diffuse floor under a small lamp, its texture coordinates the floor's x, y scaled to
[0, 1], perturbed by an 8x8 normal map (raw PNG: tangent-plane tilts up to 34 degrees that vary
along u and v) or by an 8x8 height map (scale 0.5: tilts up to 22 degrees), against Mitsuba 3's
path tracer on the same PLY floor wrapped as twosided(normalmap(diffuse)) and
twosided(bumpmap(diffuse)); tests/stats.py's per-block Welch tests (4x4 blocks of 8x8 pixels and
the mean) at ALPHA, each asserting its power claim CLAIM (the smallest uniform relative error
rejected with probability 0.95). The same comparison rejects the floor without its map (what vmlab
rendered before: the wrapper dropped with a warning), and vmlab without Mitsuba's shadowing term
fails the normal map's pt and vcm comparisons (vcm p = 1e-5; the bump map's milder tilts do not
show it at this size, the kernel test of the term does). Two spheres imported from Mitsuba XML (a
normal map with a to_uv scale, a bump map on a turned sphere) test the spheres' dp/du and dp/dv
and the importer the same way.
"""

import os

import mitsuba_reference
import numpy as np
import pytest
from conftest import ALPHA
from smooth_sphere import write_ply_corners
from stats import agreement_pvalue, batches, detectable_error

from vmlab.engine.vertex import mapped_factor, perturbed_frame
from vmlab.errors import VmlabError
from vmlab.kernels.texture import lookup, lookup_grad
from vmlab.scene.format import build_scene

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 6, 8
CLAIM = 0.01
needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)
_CACHE = {}


def _write_png(path, codes):
    import OpenImageIO as oiio

    codes = np.ascontiguousarray(codes, np.uint8)
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(codes.shape[1], codes.shape[0], codes.shape[2], "uint8"))
    out.write_image(codes)
    out.close()


def normal_png(folder):
    x = (np.arange(8) + 0.5) / 8
    nx = np.broadcast_to(0.6 * np.sin(2 * np.pi * x)[None, :], (8, 8))
    ny = np.broadcast_to(0.4 * np.cos(2 * np.pi * x)[:, None], (8, 8))
    n = np.stack([nx, ny, np.ones((8, 8))], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    path = os.path.join(folder, "normals.png")
    _write_png(path, np.round((n + 1) / 2 * 255))
    return path


def height_png(folder):
    x = (np.arange(8) + 0.5) / 8
    h = 0.5 + 0.25 * np.sin(2 * np.pi * x)[None, :] + 0.25 * np.cos(4 * np.pi * x)[:, None]
    path = os.path.join(folder, "height.png")
    _write_png(path, np.round(h * 255)[..., None])
    return path


def floor_doc(floor):
    corners = [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]
    return {
        "camera": {"position": [0, -3, 2], "look_at": [0, 0, 0], "up": [0, 0, 1], "fov": 40},
        "materials": {"floor": floor, "lamp": {"type": "diffuse", "reflectance": 0}},
        "shapes": [
            {
                "type": "quads",
                "vertices": corners,
                "quads": [[0, 1, 2, 3]],
                "material": "floor",
                "uvs": [[(x + 2) / 4, (y + 2) / 4] for x, y, _ in corners],
            },
            {
                "type": "quads",
                "vertices": [[-0.3, 0.7, 2], [-0.3, 1.3, 2], [0.3, 1.3, 2], [0.3, 0.7, 2]],
                "quads": [[0, 1, 2, 3]],
                "material": "lamp",
                "emission": [30, 30, 30],
            },
        ],
    }


def vmlab_floor(kind, path, plain=False):
    floor = {"type": "diffuse", "reflectance": 0.6}
    tex = {"type": "bitmap", "filename": path, "raw": True}
    if plain:
        pass
    elif kind == "normalmap":
        floor["normalmap"] = tex
    else:
        floor["bumpmap"] = {"texture": tex, "scale": 0.5}
    return floor


def reference(kind, tmp_path_factory):
    if kind not in _CACHE:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        folder = str(tmp_path_factory.mktemp(f"{kind}-ref"))
        path = (normal_png if kind == "normalmap" else height_png)(folder)
        scene = build_scene(floor_doc(vmlab_floor(kind, path)), os.path.join(folder, "a.toml"))
        sc = scene.arrays
        d = mitsuba_reference.mitsuba_dict(scene, RES, RES, SPP, MAX_LEN, folder)
        m = scene.material_names.index("floor")
        rows = np.flatnonzero(sc.tri_mat == m)
        write_ply_corners(
            d[f"mesh-{m}--1"]["filename"], sc.tri_v[rows], ("u", "v"), sc.tri_uv[rows]
        )
        tex = {"type": "bitmap", "filename": path, "raw": True}
        inner = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6] * 3}}
        if kind == "normalmap":
            wrapped = {"type": "normalmap", "normalmap": tex, "inner": inner}
        else:
            wrapped = {"type": "bumpmap", "scale": 0.5, "height": tex, "inner": inner}
        d[f"mesh-{m}--1"]["bsdf"] = {"type": "twosided", "bsdf": wrapped}
        loaded = mi.load_dict(d)
        _CACHE[kind] = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
    return _CACHE[kind]


@needs_mitsuba
@pytest.mark.parametrize("kind", ["normalmap", "bumpmap"])
@pytest.mark.parametrize("algorithm", ["pt", pytest.param("bpt", marks=pytest.mark.full), "vcm"])
def test_mapped_floor_agrees_with_mitsuba(kind, algorithm, tmp_path_factory):
    ref = reference(kind, tmp_path_factory)
    folder = str(tmp_path_factory.mktemp(f"{kind}-vmlab"))
    path = (normal_png if kind == "normalmap" else height_png)(folder)
    scene = build_scene(floor_doc(vmlab_floor(kind, path)), os.path.join(folder, "a.toml"))
    imgs = batches(scene, algorithm, RES, B, SPP, seed=21, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    err = detectable_error(ref, imgs, block=BLOCK)
    assert p > ALPHA, f"{kind} {algorithm}: p = {p:.2e}"
    assert err < CLAIM, f"{kind} {algorithm}: detectable error {err:.4f}"


@needs_mitsuba
@pytest.mark.parametrize("kind", ["normalmap", "bumpmap"])
def test_the_comparison_rejects_the_unperturbed_floor(kind, tmp_path_factory):
    ref = reference(kind, tmp_path_factory)
    folder = str(tmp_path_factory.mktemp(f"{kind}-plain"))
    doc = floor_doc(vmlab_floor(kind, "", plain=True))
    imgs = batches(build_scene(doc, os.path.join(folder, "a.toml")), "pt", RES, B, SPP, seed=22)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


# --- spheres from Mitsuba XML -------------------------------------------------------------------
# Two spheres through the importer: a normal-mapped roughplastic (the map's to_uv scaled by 3) and
# a bump-mapped diffuse (scale 2) turned by its to_world, under two point lights (no sky: blocks
# that see nothing are black in both renderers). Their dp/du and dp/dv (2 pi and pi times the
# local parameterisation's, turned) orient and scale the maps; the same comparison rejects the
# spheres without their maps.
SPHERES = """<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="6"/></integrator>
  <sensor type="perspective"><float name="fov" value="50"/>
    <transform name="to_world"><lookat origin="0,-4,1" target="0,0,0" up="0,0,1"/></transform>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/>
      <rfilter type="box"/></film>
  </sensor>
  <shape type="sphere"><point name="center" value="-1,0,0"/><float name="radius" value="0.9"/>
    <bsdf type="normalmap">
      <texture name="normalmap" type="bitmap">
        <string name="filename" value="normals.png"/><boolean name="raw" value="true"/>
        <transform name="to_uv"><scale value="3"/></transform>
      </texture>
      <bsdf type="roughplastic"><float name="alpha" value="0.1"/></bsdf>
    </bsdf>
  </shape>
  <shape type="sphere">
    <transform name="to_world">
      <scale value="0.9"/><rotate x="1" angle="60"/><translate value="1,0,0"/>
    </transform>
    <bsdf type="twosided"><bsdf type="bumpmap">
      <texture type="bitmap">
        <string name="filename" value="height.png"/><boolean name="raw" value="true"/>
      </texture>
      <float name="scale" value="2"/>
      <bsdf type="diffuse"/>
    </bsdf></bsdf>
  </shape>
  <emitter type="point"><point name="position" value="-2,-3,3"/><rgb name="intensity" value="20"/>
  </emitter>
  <emitter type="point"><point name="position" value="3,-2,-1"/><rgb name="intensity" value="10"/>
  </emitter>
</scene>
"""
SPHERES_CLAIM = 0.03  # darker than the floor (point lights alone): noisier blocks
PLAIN_SPHERES = SPHERES.replace('<bsdf type="normalmap">', '<bsdf type="twosided">').replace(
    '<bsdf type="bumpmap">', '<bsdf type="twosided">'
)


def spheres_file(folder, text=SPHERES):
    normal_png(str(folder))
    height_png(str(folder))
    path = folder / "spheres.xml"
    path.write_text(text)
    return str(path)


def spheres_reference(tmp_path_factory):
    if "spheres" not in _CACHE:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        loaded = mi.load_file(spheres_file(tmp_path_factory.mktemp("spheres-ref")))
        _CACHE["spheres"] = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
    return _CACHE["spheres"]


@needs_mitsuba
@pytest.mark.parametrize("algorithm", ["pt", pytest.param("bpt", marks=pytest.mark.full), "vcm"])
def test_mapped_spheres_from_xml_agree_with_mitsuba(algorithm, tmp_path, tmp_path_factory):
    from vmlab.scene.mitsuba_xml import load_xml

    ref = spheres_reference(tmp_path_factory)
    scene = load_xml(spheres_file(tmp_path), report=lambda w: None)
    imgs = batches(scene, algorithm, RES, B, SPP, seed=23, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    err = detectable_error(ref, imgs, block=BLOCK)
    assert p > ALPHA, f"spheres {algorithm}: p = {p:.2e}"
    assert err < SPHERES_CLAIM, f"spheres {algorithm}: detectable error {err:.4f}"


@needs_mitsuba
def test_the_comparison_rejects_the_spheres_without_maps(tmp_path, tmp_path_factory):
    from vmlab.scene.mitsuba_xml import load_xml

    ref = spheres_reference(tmp_path_factory)
    scene = load_xml(spheres_file(tmp_path, PLAIN_SPHERES), report=lambda w: None)
    imgs = batches(scene, "pt", RES, B, SPP, seed=24, max_length=MAX_LEN)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


# --- the frame, by a naive version of Mitsuba's arithmetic ----------------------------------------


def _naive(ns, flipped, gn, dpdu, dpdv, wi, rgb, bump, grad):
    """Mitsuba's sh_frame (n0 unflipped, s = dp/du less its n0 part, t = n0 x s), the map's local
    normal, its flip, the world normal in the frame the material sees (twosided: z mirrored)."""
    ns, gn, dpdu, dpdv, wi = (np.asarray(v, float) for v in (ns, gn, dpdu, dpdv, wi))
    n0 = -ns if flipped else ns
    s = dpdu - n0 * (n0 @ dpdu)
    s /= np.linalg.norm(s)
    t = np.cross(n0, s)
    if bump:
        pu = dpdu + n0 * (grad[0] - n0 @ dpdu)
        pv = dpdv + n0 * (grad[1] - n0 @ dpdv)
        nw = np.cross(pu, pv)
        nw /= np.linalg.norm(nw)
        if gn @ nw < 0:
            nw = -nw
        local = np.array([nw @ s, nw @ t, nw @ n0])
    else:
        local = 2 * np.asarray(rgb, float) - 1
    frame = np.array([s, t, ns])  # rows: the local axes in the world, as the material sees them
    wl = frame @ wi
    if wl[2] * (wl @ local) <= 0:
        local[:2] *= -1
    local /= np.linalg.norm(local)
    return frame.T @ local


def _random_case(rng):
    ns = rng.normal(size=3)
    ns /= np.linalg.norm(ns)
    gn = ns + 0.1 * rng.normal(size=3)
    gn /= np.linalg.norm(gn)
    flipped = bool(rng.integers(2))
    wi = rng.normal(size=3)
    wi = wi / np.linalg.norm(wi)
    if wi @ ns < 0:
        wi = -wi  # the arriving side, where ns was turned to
    return ns, flipped, -gn if flipped else gn, rng.normal(size=3), rng.normal(size=3), wi


def test_normal_map_frame_matches_the_naive_version():
    rng = np.random.default_rng(1)
    for _ in range(200):
        ns, flipped, gn, dpdu, dpdv, wi = _random_case(rng)
        rgb = rng.uniform(0.05, 0.95, 3)
        rgb[2] = rng.uniform(0.55, 1.0)
        n, tan = perturbed_frame(
            tuple(ns),
            flipped,
            tuple(gn),
            tuple(dpdu),
            tuple(dpdv),
            tuple(wi),
            tuple(rgb),
            False,
            (0.0, 0.0),
        )
        want = _naive(ns, flipped, gn, dpdu, dpdv, wi, rgb, False, None)
        assert np.allclose(n, want, atol=1e-12)
        assert abs(np.dot(n, tan)) < 1e-12 and abs(np.linalg.norm(tan) - 1) < 1e-12


def test_bump_map_frame_matches_the_naive_version():
    rng = np.random.default_rng(2)
    for _ in range(200):
        ns, flipped, gn, dpdu, dpdv, wi = _random_case(rng)
        grad = tuple(rng.normal(size=2))
        n, _ = perturbed_frame(
            tuple(ns),
            flipped,
            tuple(gn),
            tuple(dpdu),
            tuple(dpdv),
            tuple(wi),
            (0.0, 0.0, 0.0),
            True,
            grad,
        )
        want = _naive(ns, flipped, gn, dpdu, dpdv, wi, None, True, grad)
        assert np.allclose(n, want, atol=1e-10)


def test_the_flat_normal_map_keeps_the_frame_and_a_tilt_by_hand():
    z, x = (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)
    args = (z, False, z, x, (0.0, 1.0, 0.0), (0.0, 0.6, 0.8))
    n, _ = perturbed_frame(*args, (0.5, 0.5, 1.0), False, (0.0, 0.0))
    assert n == z
    # rgb (1, 0.5, 1): local (1, 0, 1) / sqrt 2, tilted 45 degrees towards dp/du
    n, tan = perturbed_frame(*args, (1.0, 0.5, 1.0), False, (0.0, 0.0))
    assert np.allclose(n, (np.sqrt(0.5), 0.0, np.sqrt(0.5)))
    assert np.allclose(tan, (np.sqrt(0.5), 0.0, -np.sqrt(0.5)))
    # seen from behind (flipped: ns = -z), the local z axis is the arriving side's
    n, _ = perturbed_frame(
        (0, 0, -1.0), True, z, x, (0, 1.0, 0), (0, 0.6, -0.8), (1, 0.5, 1), False, (0, 0)
    )
    assert np.allclose(n, (np.sqrt(0.5), 0.0, -np.sqrt(0.5)))
    # wi from the other side of the tilted normal: Mitsuba turns its tangent part round
    n, _ = perturbed_frame(
        z, False, z, x, (0, 1.0, 0), (0.99, 0, 0.141), (0, 0.5, 1), False, (0, 0)
    )
    assert np.allclose(n, (np.sqrt(0.5), 0.0, np.sqrt(0.5)))
    # a height slope of 1 along u on a unit dp/du: the normal (-1, 0, 1) / sqrt 2
    n, _ = perturbed_frame(*args, (0.0, 0.0, 0.0), True, (1.0, 0.0))
    assert np.allclose(n, (-np.sqrt(0.5), 0.0, np.sqrt(0.5)))


def test_the_shadowing_term_by_hand():
    z = (0.0, 0.0, 1.0)
    tilt = (np.sin(0.5), 0.0, np.cos(0.5))
    w = (np.sin(1.2), 0.0, np.cos(1.2))
    a2 = min(np.tan(0.5) ** 2 / 8, 1)
    want = 2 / (1 + np.sqrt(1 + a2 * np.tan(1.2) ** 2))
    assert np.isclose(mapped_factor(z, tilt, w), want, rtol=1e-12)
    assert mapped_factor(z, z, w) == 1.0
    # below the perturbed normal's horizon though above the unperturbed one's: none
    assert mapped_factor(z, tilt, (-np.sin(1.5), 0.0, np.cos(1.5))) == 0.0


# --- the bump map's gradient ----------------------------------------------------------------------


def _texture(tmp_path, wrap="repeat", to_uv=None):
    path = height_png(str(tmp_path))
    tex = {"type": "bitmap", "filename": path, "raw": True, "wrap_mode": wrap}
    if to_uv:
        tex["to_uv"] = to_uv
    doc = floor_doc({"type": "diffuse", "bumpmap": {"texture": tex}})
    return build_scene(doc, str(tmp_path / "a.toml")).arrays, path


def test_the_gradient_is_the_bilinear_lookups_derivative(tmp_path):
    a, _ = _texture(tmp_path, to_uv={"scale": [2.0, 3.0], "offset": [0.1, 0.2]})
    h = 1e-7
    for u, v in [(0.1, 0.2), (0.37, 0.81), (0.93, 0.06), (0.71, 0.44)]:

        def lum(u, v):
            r, g, b = lookup(a.tex_head, a.tex_data, 0, u, v)
            return 0.212671 * r + 0.715160 * g + 0.072169 * b

        du = (lum(u + h, v) - lum(u - h, v)) / (2 * h)
        dv = (lum(u, v + h) - lum(u, v - h)) / (2 * h)
        assert np.allclose(lookup_grad(a.tex_head, a.tex_data, 0, u, v), (du, dv), rtol=1e-5)


@needs_mitsuba
@pytest.mark.parametrize("wrap", ["repeat", "mirror", "clamp"])
def test_the_gradient_is_mitsubas_eval_1_grad(wrap, tmp_path):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    a, path = _texture(tmp_path, wrap, to_uv={"scale": [2.0, 3.0], "offset": [0.1, 0.2]})
    tex = mi.load_dict(
        {
            "type": "bitmap",
            "filename": path,
            "raw": True,
            "wrap_mode": wrap,
            "to_uv": mi.ScalarTransform4f().translate([0.1, 0.2, 0]).scale([2.0, 3.0, 1.0]),
        }
    )
    si = mi.SurfaceInteraction3f()
    for u, v in [(0.1, 0.2), (0.37, 0.81), (0.93, 0.06), (0.71, 0.44), (-0.3, 1.2)]:
        si.uv = mi.Point2f(u, v)
        theirs = tex.eval_1_grad(si)
        ours = lookup_grad(a.tex_head, a.tex_data, 0, u, v)
        assert np.allclose(ours, [theirs[0], theirs[1]], rtol=1e-4, atol=1e-4), (u, v)


# --- the scene format and the Mitsuba import ------------------------------------------------------


def test_scene_format_errors(tmp_path):
    path = height_png(str(tmp_path))
    tex = {"type": "bitmap", "filename": path}
    both = {"type": "diffuse", "normalmap": tex, "bumpmap": {"texture": tex}}
    with pytest.raises(VmlabError, match="normalmap or bumpmap, not both"):
        build_scene(floor_doc(both), str(tmp_path / "a.toml"))
    checker = {"type": "diffuse", "bumpmap": {"texture": {"type": "checkerboard"}}}
    with pytest.raises(VmlabError, match="bumpmap.texture: a bump map's height is a bitmap"):
        build_scene(floor_doc(checker), str(tmp_path / "a.toml"))
    with pytest.raises(VmlabError, match="bumpmap: expected a table"):
        build_scene(floor_doc({"type": "diffuse", "bumpmap": tex["filename"]}), str(tmp_path))


XML = """<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0,-3,2" target="0,0,0" up="0,0,1"/></transform>
  </sensor>
  <shape type="rectangle">
    <transform name="to_world"><scale value="2"/></transform>
    <bsdf type="twosided"><bsdf type="normalmap">
      <texture name="normalmap" type="bitmap">
        <string name="filename" value="normals.png"/><boolean name="raw" value="true"/>
      </texture>
      <bsdf type="roughconductor"><float name="alpha" value="0.2"/></bsdf>
    </bsdf></bsdf>
  </shape>
  <shape type="sphere"><point name="center" value="0,0,0.5"/><float name="radius" value="0.3"/>
    <bsdf type="bumpmap">
      <texture type="bitmap"><string name="filename" value="height.png"/></texture>
      <float name="scale" value="0.4"/>
      <bsdf type="diffuse"/>
    </bsdf>
  </shape>
  <emitter type="constant"/>
</scene>
"""


def test_mitsuba_import_translates_both_maps(tmp_path):
    from vmlab.scene.mitsuba_xml import read_xml

    normal_png(str(tmp_path))
    height_png(str(tmp_path))
    (tmp_path / "s.xml").write_text(XML)
    doc, warnings = read_xml(str(tmp_path / "s.xml"))[:2]
    assert not [w for w in warnings if "map" in w], warnings
    mats = list(doc["materials"].values())
    assert mats[0]["type"] == "roughconductor" and mats[0]["normalmap"]["raw"] is True
    assert mats[1]["type"] == "diffuse" and mats[1]["bumpmap"]["scale"] == 0.4
    assert mats[1]["two_sided"] is False


@needs_mitsuba
def test_check_import_compares_the_maps(tmp_path, monkeypatch):
    from vmlab.scene.mitsuba_check import check

    normal_png(str(tmp_path))
    height_png(str(tmp_path))
    (tmp_path / "s.xml").write_text(XML)
    rep = check(str(tmp_path / "s.xml"))
    assert not rep.disagreements, rep.disagreements
    lines = " ".join(rep.notes)
    assert "NormalMap" not in lines and "BumpMap" not in lines
    # a bump map's scale translated wrong is a disagreement naming it
    from vmlab.layout import M_BUMP_SCALE
    from vmlab.scene import materials

    parse = materials._maps

    def doubled(c, m, key, table, row):
        mapped = parse(c, m, key, table, row)
        row[M_BUMP_SCALE] *= 2
        return mapped

    monkeypatch.setattr(materials, "_maps", doubled)
    (line,) = check(str(tmp_path / "s.xml")).disagreements
    assert "bumpmap scale: vmlab 0.8, Mitsuba 3 0.4" in line


# A mask around the normal map (Mitsuba's mask(normalmap(roughplastic))): the pass-through skips
# the map's side test and shadowing term, the opaque part keeps them (engine/vertex.py
# continue_path); through the sphere, its masked inside and the bump-mapped sphere behind it.
# Mitsuba's reference is its volpath: its `path` (3.9.1) drops a camera path's whole result,
# next-event estimates at the mask included, when the path leaves the scene after null crossings
# only (its valid_ray), here 0.4 x 0.4 of them: 16 % too dark where nothing lies behind
# (docs/mitsuba-import.md, "Masks").
MASKED_SPHERES = (
    SPHERES.replace('<integrator type="path">', '<integrator type="volpath">')
    .replace(
        '<bsdf type="normalmap">',
        '<bsdf type="mask"><float name="opacity" value="0.6"/>\n    <bsdf type="normalmap">',
        1,
    )
    .replace("</bsdf>\n    </bsdf>\n  </shape>", "</bsdf>\n    </bsdf></bsdf>\n  </shape>", 1)
)


MASKED_CLAIM = 0.04  # measured 3.3 % (pt): a mask's pass-throughs make the sphere's pixels noisier


@needs_mitsuba
@pytest.mark.full
@pytest.mark.parametrize("algorithm", ["pt", "vcm"])
def test_a_masked_normal_map_agrees_with_mitsuba(algorithm, tmp_path, tmp_path_factory):
    import mitsuba as mi

    from vmlab.scene.mitsuba_xml import load_xml

    if "masked" not in _CACHE:
        mi.set_variant("scalar_rgb")
        loaded = mi.load_file(spheres_file(tmp_path_factory.mktemp("masked"), MASKED_SPHERES))
        _CACHE["masked"] = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
    ref = _CACHE["masked"]
    scene = load_xml(spheres_file(tmp_path, MASKED_SPHERES), report=lambda w: None)
    imgs = batches(scene, algorithm, RES, B, SPP, seed=25, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    err = detectable_error(ref, imgs, block=BLOCK)
    assert p > ALPHA, f"masked spheres {algorithm}: p = {p:.2e}"
    assert err < MASKED_CLAIM, f"masked spheres {algorithm}: detectable error {err:.4f}"
    plain = load_xml(spheres_file(tmp_path, SPHERES), report=lambda w: None)
    unmasked = batches(plain, "pt", RES, B, SPP, seed=26, max_length=MAX_LEN)[0]
    assert agreement_pvalue(ref, unmasked, block=BLOCK) < ALPHA  # the mask shows
