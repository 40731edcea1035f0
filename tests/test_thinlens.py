"""The thin-lens camera and the clip planes (Mitsuba 3's thinlens, near_clip, far_clip).

- Sampling (kernels/camera.py): camera_ray's lens points are uniform on the aperture disc
  (chi-square, tests/chi2.py); its rays aim at the focal-plane point of their raster sample
  (lens_to_raster, the map light tracing uses, inverts it); and the direction pdf the engine's MIS
  and light tracing read, f^2 / cos^3 from the lens point, is the density that sampling induces.
- Renders against Mitsuba 3's path tracer (`scalar_rgb`) with the block test of tests/stats.py:
  a diffuse scene with spheres in front of, on and behind the focal plane, 32x32, B batches, 8x8
  blocks (defocus moves light by a few pixels, so the blocks are small); each case states its
  power: the smallest uniform relative error of vmlab's image rejected with probability 0.95 must
  be below CLAIM (measured 0.96 % for pt, bpt and vcm on the lens scene, 0.94-0.97 % on the clip
  scene), and the same test rejects vmlab's pinhole image of the lens scene and its unclipped image
  of the clip scene (p < 1e-300 for both).
- Light tracing against path tracing (both vmlab) under the lens, where lt's connection to the
  camera draws its own lens point and weighs it by the lens importance, and under the clip planes,
  where a connection must pass through what lies before the near plane (power: LT_CLAIM, measured
  1.8 % and 1.5 %); the same lt images against Mitsuba 3's (power: LT_CLAIM, measured 1.82 % on
  the lens scene, 1.53 % on the clip scene; lt's pinhole and unclipped images are rejected with
  p = 6e-14 and 8e-15); and lt's weight through a lens against the MIS oracle (tests/oracle.py).
- The importer translates thinlens, near_clip and far_clip, and check-import compares them with
  mi.traverse.
"""

import math

import mitsuba_reference
import numba as nb
import numpy as np
import pytest
from chi2 import DiscDomain, chi2_test
from conftest import ALPHA, full_except
from stats import agreement_pvalue, batches, detectable_error

from vmlab.errors import VmlabError
from vmlab.kernels.camera import camera_array, camera_ray, lens_to_raster, ray_pdf_w
from vmlab.layout import C_F, C_FWD, C_H, C_POS, C_RIGHT, C_UP, C_W
from vmlab.scene.format import build_scene

needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

RES, B, SPP, MAX_LEN, BLOCK = 32, 8, 64, 5, 8
LT_SPP = 192  # light tracing's iterations per batch: its pixels are noisier than pt's
CLAIM = {"lens": 0.02, "clip": 0.02}
LT_CLAIM = 0.03
LENS = {"aperture_radius": 0.3, "focus_distance": 4.0}
CLIP = {"near_clip": 2.0, "far_clip": 6.0}
CAMERA = {"position": [0, -4, 1], "look_at": [0, 0, 0.6], "up": [0, 0, 1], "fov": 40}


def _quad(v, material, **extra):
    return {"type": "quads", "vertices": v, "quads": [[0, 1, 2, 3]], "material": material, **extra}


def scene_doc(camera_extra):
    """Spheres at depths 2.05 (red, in front of the focal plane at 4), 4.0 (yellow, on it) and
    7.0 (green, behind) over a floor before a blue wall, lit by a ceiling quad out of view; a
    curtain at depth 1 covers the lower left (cut by the near clip plane at 2, as is the red
    sphere's front; the far plane at 6 cuts the green sphere, the wall and the far floor)."""
    return {
        "camera": dict(CAMERA, **camera_extra),
        "materials": {
            "white": {"type": "diffuse", "albedo": 0.6},
            "red": {"type": "diffuse", "albedo": [0.8, 0.15, 0.1]},
            "yellow": {"type": "diffuse", "albedo": [0.8, 0.75, 0.2]},
            "green": {"type": "diffuse", "albedo": [0.2, 0.7, 0.3]},
            "blue": {"type": "diffuse", "albedo": [0.3, 0.4, 0.6]},
            "black": {"type": "black"},
        },
        "shapes": [
            _quad([[-4, -5, 0], [4, -5, 0], [4, 7, 0], [-4, 7, 0]], "white"),
            _quad([[-4, 7, 0], [4, 7, 0], [4, 7, 4], [-4, 7, 4]], "blue"),
            _quad([[-2, -3, 0], [-0.2, -3, 0], [-0.2, -3, 0.7], [-2, -3, 0.7]], "white"),
            {"type": "sphere", "center": [0.6, -2.0, 0.35], "radius": 0.35, "material": "red"},
            {"type": "sphere", "center": [0, 0, 0.5], "radius": 0.5, "material": "yellow"},
            {"type": "sphere", "center": [-1.0, 3.0, 0.7], "radius": 0.7, "material": "green"},
            _quad(
                [[-1, -1, 3.5], [-1, 1, 3.5], [1, 1, 3.5], [1, -1, 3.5]],
                "black",
                emission=[12, 12, 12],
            ),
        ],
    }


def scene(camera_extra):
    return build_scene(scene_doc(camera_extra), "thinlens-test.toml")


SCENES = {"lens": LENS, "clip": CLIP}
_MITSUBA = {}


def mitsuba(name, tmp_path_factory):
    """B batch images of Mitsuba's path tracer: the sensor mitsuba_reference writes, made a
    thinlens or given clip planes."""
    if name not in _MITSUBA:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        folder = tmp_path_factory.mktemp("mitsuba")
        d = mitsuba_reference.mitsuba_dict(scene(SCENES[name]), RES, RES, SPP, MAX_LEN, str(folder))
        if name == "lens":
            d["sensor"].update(type="thinlens", **LENS)
        else:
            d["sensor"].update(**CLIP)
        loaded = mi.load_dict(d)
        _MITSUBA[name] = np.array(
            [np.array(mi.render(loaded, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
    return _MITSUBA[name]


def vmlab_batches(camera_extra, algorithm, seed=5):
    return batches(scene(camera_extra), algorithm, RES, B, SPP, seed=seed, max_length=MAX_LEN)[0]


@needs_mitsuba
@pytest.mark.parametrize("name", full_except(list(SCENES), "lens"))
@pytest.mark.parametrize("algorithm", full_except(["pt", "bpt", "vcm"], "pt"))
def test_agrees_with_mitsuba(name, algorithm, tmp_path_factory):
    ref = mitsuba(name, tmp_path_factory)
    imgs = vmlab_batches(SCENES[name], algorithm)
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{name} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CLAIM[name]


@needs_mitsuba
@pytest.mark.parametrize("name", full_except(list(SCENES), "lens"))
def test_the_comparison_rejects_a_pinhole_and_no_clipping(name, tmp_path_factory):
    """The same test tells the lens's defocus (the clip planes' cut) from a pinhole's image (an
    unclipped one): it would catch a lens or clip that does nothing."""
    ref = mitsuba(name, tmp_path_factory)
    imgs = vmlab_batches({}, "pt", seed=6)
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


_LT = {}


def lt_batches(name):
    """B batch images of vmlab's light tracing (LT_SPP iterations each), made once per scene."""
    if name not in _LT:
        _LT[name] = batches(scene(SCENES[name]), "lt", RES, B, LT_SPP, seed=8, max_length=MAX_LEN)[
            0
        ]
    return _LT[name]


@needs_mitsuba
@pytest.mark.parametrize("name", full_except(list(SCENES), "lens"))
def test_light_tracing_agrees_with_mitsuba(name, tmp_path_factory):
    """vmlab's lt through the lens (the clip planes) against Mitsuba 3's path tracer: the same
    block test as pt's, at LT_SPP iterations a batch (the power: LT_CLAIM, module docstring)."""
    ref = mitsuba(name, tmp_path_factory)
    lt = lt_batches(name)
    p = agreement_pvalue(ref, lt, block=BLOCK)
    rel = lt.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{name} lt: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, lt, block=BLOCK) < LT_CLAIM


@pytest.mark.parametrize("name", full_except(list(SCENES), "lens"))
def test_light_tracing_agrees_with_path_tracing(name):
    """lt (the camera reached only by connections to lens points, weighted by the lens
    importance; through the curtain before the near plane) against pt."""
    pt = vmlab_batches(SCENES[name], "pt", seed=7)
    lt = lt_batches(name)
    p = agreement_pvalue(pt, lt, block=BLOCK)
    assert p > ALPHA, f"{name}: lt / pt mean - 1 = {lt.mean() / pt.mean() - 1.0:+.4f}, p = {p:.2e}"
    assert detectable_error(pt, lt, block=BLOCK) < LT_CLAIM


def test_the_near_plane_cuts_the_curtain_off_for_the_eye_light():
    """el shades the first hit (|cos| times albedo, no shadows): with the near plane at 2 its image
    is the same, bit for bit, whether the curtain at depth 1 is there or not, and differs without
    the clip; the lens scene's el image differs from the pinhole's (its rays leave the aperture)."""
    from vmlab import render

    doc = scene_doc(CLIP)
    bare = dict(doc, shapes=[s for i, s in enumerate(doc["shapes"]) if i != 2])
    kw = dict(algorithm="el", iterations=2, resolution=16, seed=1)
    clipped = render(build_scene(doc, "clip.toml"), **kw)
    assert np.array_equal(clipped, render(build_scene(bare, "bare.toml"), **kw))
    assert not np.array_equal(clipped, render(scene({}), **kw))
    assert not np.array_equal(render(scene(LENS), **kw), render(scene({}), **kw))


# ---- sampling


@nb.njit(cache=True)
def _rays(cam, n, iteration):
    """camera_ray of pixels 0 .. n - 1 (over the film, repeated): origins, directions."""
    o, d = np.empty((n, 3)), np.empty((n, 3))
    pixels = int(cam[C_W] * cam[C_H])
    for k in range(n):
        ox, oy, oz, dx, dy, dz = camera_ray(cam, 3, iteration + k // pixels, k % pixels)
        o[k, 0], o[k, 1], o[k, 2] = ox, oy, oz
        d[k, 0], d[k, 1], d[k, 2] = dx, dy, dz
    return o, d


def _lens_camera(w=24, h=16, radius=0.25, focus=3.0):
    return camera_array(
        dict(
            position=[0.3, -2.0, 0.5],
            forward=[0.2, 1.0, -0.1],
            up=[0, 0, 1],
            fov=50,
            aperture_radius=radius,
            focus_distance=focus,
        ),
        w,
        h,
    )


def test_lens_points_are_uniform_on_the_aperture():
    """Chi-square of 100 000 lens points (camera_ray's origins in the lens plane's right and up
    coordinates) against the uniform density 1 / (pi r^2) of the disc."""
    cam = _lens_camera()
    o, d = _rays(cam, 100_000, 1)
    rel = o - cam[C_POS : C_POS + 3]
    xy = np.stack([rel @ cam[C_RIGHT : C_RIGHT + 3], rel @ cam[C_UP : C_UP + 3]], axis=1)
    assert np.abs(rel @ cam[C_FWD : C_FWD + 3]).max() < 1e-12  # on the lens plane
    r = 0.25
    chi2_test(
        xy, lambda p: np.full(len(p), 1 / (math.pi * r * r)), DiscDomain(r), 1e-3, res=(16, 32)
    ).assert_passed()


def test_rays_aim_at_the_focal_plane_point_of_their_raster_sample():
    """A lens ray meets the focal plane where the pinhole ray of its raster sample does, and
    lens_to_raster (light tracing's map) returns that raster position: each pixel's rays land in
    it."""
    cam = _lens_camera()
    n = int(cam[C_W] * cam[C_H]) * 4
    o, d = _rays(cam, n, 1)
    pin = camera_array(
        dict(position=cam[C_POS : C_POS + 3], forward=cam[C_FWD : C_FWD + 3], up=[0, 0, 1], fov=50),
        24,
        16,
    )
    _, pd = _rays(pin, n, 1)  # the same raster samples through the pinhole
    fwd = cam[C_FWD : C_FWD + 3]
    q_lens = o + d * (3.0 / (d @ fwd))[:, None]
    q_pin = cam[C_POS : C_POS + 3] + pd * (3.0 / (pd @ fwd))[:, None]
    np.testing.assert_allclose(q_lens, q_pin, atol=1e-12)
    w = int(cam[C_W])
    for k in range(n):
        p = o[k] + 1.7 * d[k]  # any point of the ray, in front of or behind the focal plane
        x, y, inside = lens_to_raster(cam, *o[k], *p)
        assert inside and int(y) * w + int(x) == k % (w * 16), k


def test_direction_pdf_is_the_density_of_lens_rays():
    """Given the lens point e, the raster sample is uniform over the film (density 1 / (W H) per
    unit raster area, where a pixel has unit area) and maps to the focal plane point q, whose area
    density is (f / F)^2 / (W H); in solid angle about e that is |q - e|^2 / cos times it, which
    must equal ray_pdf_w / (W H), the density MIS and light tracing read, at random e and q."""
    cam = _lens_camera()
    f, F, W, H = cam[C_F], 3.0, cam[C_W], cam[C_H]
    rng = np.random.default_rng(4)
    pos, fwd = cam[C_POS : C_POS + 3], cam[C_FWD : C_FWD + 3]
    right, up = cam[C_RIGHT : C_RIGHT + 3], cam[C_UP : C_UP + 3]
    for _ in range(200):
        a, b = rng.uniform(-0.25, 0.25, 2) / math.sqrt(2)
        e = pos + a * right + b * up
        x, y = rng.uniform(0, W), rng.uniform(0, H)
        q = pos + F * fwd + (F / f) * ((x - W / 2) * right + (H / 2 - y) * up)
        d = (q - e) / np.linalg.norm(q - e)
        induced = (f / F) ** 2 / (W * H) * np.sum((q - e) ** 2) / (d @ fwd)
        assert math.isclose(ray_pdf_w(cam, *d) / (W * H), induced, rel_tol=1e-12)
        rx, ry, inside = lens_to_raster(cam, *e, *q)
        assert inside and math.isclose(rx, x, abs_tol=1e-9) and math.isclose(ry, y, abs_tol=1e-9)


def test_a_pinhole_camera_ray_is_the_pinhole_ray():
    """aperture 0 and no clip planes: camera_ray is the camera position and pixel_ray's direction,
    bit for bit (the pinhole's arithmetic is unchanged)."""
    from vmlab.kernels.camera import pixel_ray

    cam = camera_array(dict(CAMERA, forward=[0, 4, -0.4], aperture_radius=0.0), 8, 8)
    cam_plain = camera_array(dict(CAMERA, forward=[0, 4, -0.4]), 8, 8)
    assert np.array_equal(cam, cam_plain)
    for p in range(64):
        o = camera_ray(cam, 1, 2, p)
        assert o[:3] == tuple(cam[C_POS : C_POS + 3]) and o[3:] == pixel_ray(cam, 1, 2, p)


def test_light_tracing_through_a_lens_takes_the_oracle_weight():
    """Both techniques that make a lens camera's vertex (a camera ray, a light vertex's connection)
    draw it uniformly on the aperture, so its density cancels from every MIS weight and each
    technique's weight is the one a pinhole at that lens point would give (kernels/camera.py).
    lightpass.light_trace through a lens, on random paths of every light type of tests/test_mis.py
    with every technique enabled, must give the path whose camera vertex is the lens point it draws
    the oracle's light-tracing weight (tests/oracle.py, whose weights sum to one) and the pinhole's
    unweighted contribution there; a kernel that connected to the lens centre instead is off by the
    aperture's offset."""
    import oracle
    import test_mis as M

    from vmlab.engine.lightpass import light_trace
    from vmlab.engine.params import TECHNIQUES
    from vmlab.engine.state import path_state
    from vmlab.kernels.rng import LIGHT_STREAM, V_LENS, rand, vertex_dim
    from vmlab.kernels.sampling import concentric_disc
    from vmlab.layout import C_FOCUS, C_LENS

    subset, checked = frozenset(TECHNIQUES), 0
    for seed in range(40):
        path = M.random_path(M.SCENES[seed % len(M.SCENES)], 2 + seed % 6, seed)
        k, n_light, radius = path.k, 1000 + seed, 0.01
        prm = M.params(subset, 2.0, radius, n_light, layer_max=k, seed=seed)
        ei = M.EngineInputs(path)
        L, _, _ = M.engine_states(ei, prm)
        want = oracle.weights(path, oracle.techniques(path, n_light, radius), subset, 2.0)
        # a lens (radius 0.05, focused at 3) whose point drawn for this vertex is the path's camera
        cam = path.cam.copy()
        cam[C_LENS], cam[C_FOCUS] = 0.05, 3.0
        dim = vertex_dim(k - 1, V_LENS)
        a, b = concentric_disc(
            rand(prm.seed, prm.iteration, LIGHT_STREAM, dim),
            rand(prm.seed, prm.iteration, LIGHT_STREAM, dim + 1),
        )
        cam[C_POS : C_POS + 3] -= 0.05 * (a * cam[C_RIGHT : C_RIGHT + 3] + b * cam[C_UP : C_UP + 3])
        vcm, vc, _, n, wi, _, _, _ = L[k - 1]
        out = []
        for c in (cam, path.cam):
            ps = path_state(1)
            ps.pos[0], ps.n[0], ps.ns[0], ps.d[0] = path.pos[k - 1], n, n, -wi
            ps.mat[0], ps.plen[0] = path.mat[k - 1], k - 1
            ps.prim[0] = M.locate(ei.geo, path.pos[k - 1], path.mat[k - 1])[0]
            ps.vcm[0], ps.vc[0], ps.thr[0] = vcm, vc, 1.0
            out.append(light_trace(path.sc, c, prm, ei.geo.accel.query(1), ps, 0, None))
        lens, pinhole = out
        if lens[13] < 0 or pinhole[13] < 0 or want[f"s={k}"] < M.TINY:
            continue  # off the film
        w = sum(lens[7:10]) / sum(lens[10:13])
        assert math.isclose(w, want[f"s={k}"], rel_tol=1e-9), (seed, w, want[f"s={k}"])
        np.testing.assert_allclose(lens[10:13], pinhole[10:13], rtol=1e-9)
        checked += 1
    assert checked >= 25


# ---- scene formats


def test_toml_camera_checks_its_lens_and_clip_keys():
    for extra, key in [
        ({"aperture_radius": -0.1}, "camera.aperture_radius"),
        ({"focus_distance": 0}, "camera.focus_distance"),
        ({"near_clip": -1}, "camera.near_clip"),
        ({"near_clip": 2.0, "far_clip": 1.0}, "camera.far_clip"),
    ]:
        with pytest.raises(VmlabError, match=key.replace(".", r"\.")):
            scene(extra)
    cam = scene(dict(LENS, **CLIP)).camera
    assert {k: cam[k] for k in (*LENS, *CLIP)} == dict(LENS, **CLIP)


SENSOR = """<scene version="3.0.0">
<sensor type="{type}">{extra}<float name="fov" value="40"/>
<transform name="to_world"><lookat origin="0, -4, 1" target="0, 0, 0.6" up="0, 0, 1"/></transform>
<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/>
<rfilter type="box"/></film>
</sensor>
<shape type="sphere"><bsdf type="diffuse"/></shape>
<emitter type="constant"/>
<integrator type="path"><integer name="max_depth" value="4"/></integrator>
</scene>
"""


def _xml(tmp_path, type_, extra):
    path = tmp_path / "s.xml"
    path.write_text(SENSOR.format(type=type_, extra=extra))
    return str(path)


def test_importer_translates_thinlens_and_clip_planes(tmp_path):
    from vmlab.scene.mitsuba_xml import read_xml

    f = '<float name="{}" value="{}"/>'.format
    doc, warnings, _ = read_xml(
        _xml(tmp_path, "thinlens", f("aperture_radius", 0.2) + f("near_clip", 0.5))
    )
    assert not warnings
    assert {k: doc["camera"][k] for k in ("aperture_radius", "focus_distance", "near_clip")} == {
        "aperture_radius": 0.2,
        "focus_distance": 1e4,  # Mitsuba's default: far_clip
        "near_clip": 0.5,
    }
    doc, _, _ = read_xml(
        _xml(tmp_path, "thinlens", f("aperture_radius", 0.2) + f("far_clip", 50.0))
    )
    assert doc["camera"]["focus_distance"] == 50.0 and doc["camera"]["far_clip"] == 50.0
    with pytest.raises(VmlabError, match="aperture_radius"):
        read_xml(_xml(tmp_path, "thinlens", ""))
    with pytest.raises(VmlabError, match="near_clip must be smaller than far_clip"):
        read_xml(_xml(tmp_path, "perspective", f("near_clip", 2.0) + f("far_clip", 1.0)))
    doc, _, _ = read_xml(_xml(tmp_path, "perspective", ""))
    assert not set(doc["camera"]) & {"aperture_radius", "near_clip", "far_clip"}


@needs_mitsuba
def test_check_import_compares_the_lens_and_clip_planes(tmp_path, monkeypatch):
    """check-import agrees on a thinlens with clip planes, and reports a lens vmlab would drop and a
    clip plane it would misread."""
    from vmlab.scene import mitsuba_check

    f = '<float name="{}" value="{}"/>'.format
    extra = f("aperture_radius", 0.2) + f("focus_distance", 3.5) + f("near_clip", 0.5)
    path = _xml(tmp_path, "thinlens", extra + f("far_clip", 20.0))
    rep = mitsuba_check.check(path)
    assert rep.disagreements == [] and rep.compared > 0
    real = mitsuba_check.build_scene

    def misread(doc, file):  # a lens dropped, a clip plane misread
        doc["camera"].pop("aperture_radius")
        doc["camera"]["near_clip"] *= 2
        return real(doc, file)

    monkeypatch.setattr(mitsuba_check, "build_scene", misread)
    found = " ".join(mitsuba_check.check(path).disagreements)
    assert "aperture_radius" in found and "near_clip" in found
