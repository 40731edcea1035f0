"""Sampling of the new lights against their pdfs, with pdfs written here independently of the
kernels.

- envmap: the pdf `radiance` reports equals the one recomputed here from the image (luminance of
  the bilinear cell times its solid angle) and integrates to 1 over the sphere (quadrature);
  `illuminate`'s directions follow it: chi-square of the counts per cell against the cells'
  probabilities (exact: no quadrature across the density's jumps) and uniform within the cells;
  `emit` travels against the same density, starts on the bounding disc, and both report the
  infinite-light pdfs of tech. rep. Sec. 5.1.
- sphere light: `illuminate`'s directions chi-square against the uniform density on the cone the
  sphere subtends (1 / (2 pi (1 - cos theta_max)), written here); the sampled point lies on the
  sphere's near side and `radiance` of the same ray reports the same pdfs; `emit` is uniform over
  the surface (chi-square of the normals) and cosine-distributed about the normal.
- spot: `emit`'s directions uniform in the cutoff cone (chi-square), the pdfs agreeing between
  `illuminate` and `emit`.
- mesh lights of many triangles of different areas: a triangle is picked with probability A_i / A
  (chi-square over the triangles), and next-event estimation of the whole mesh's irradiance equals
  the polygon formula (Lambert) at a receiver.
- emitter power for light selection (scene.Scene._power) against independent integrals.
"""

import math

import numpy as np
import pytest
from chi2 import SphericalDomain, chi2_discrete, chi2_test, frame_from_axis, sidak
from conftest import ALPHA
from scipy import stats
from test_light_power import polygon_irradiance
from test_mitsuba_lights import env_image, write_exr
from test_sampling import _emit_many, _illuminate_many, _radiance_from, _radiance_many, uniforms

from vmlab.kernels import lights as lk
from vmlab.layout import L_DIRECTIONAL, L_ENVMAP, L_POINT, L_SPHERE, L_SPOT, L_TYPE
from vmlab.scene import build_scene
from vmlab.scene.scene import luminance

N = 200_000
THRESHOLD = sidak(ALPHA, 14)  # the chi-square and Kolmogorov-Smirnov tests of this file
CAM = {"position": [0, -5, 1.5], "look_at": [0, 0, 0.5], "up": [0, 0, 1], "fov": 50}
FLOOR = {
    "type": "quads",
    "vertices": [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]],
    "quads": [[0, 1, 2, 3]],
    "material": "white",
}


def scene_with(lights, shapes=(), tmp=None):
    return build_scene(
        {
            "camera": CAM,
            "materials": {"white": {"type": "diffuse", "albedo": 0.5}},
            "shapes": [FLOOR, *shapes],
            "lights": list(lights),
        },
        str(tmp / "s.toml") if tmp else "s",
    )


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    folder = tmp_path_factory.mktemp("env")
    write_exr(folder / "env.exr", env_image())
    sc = scene_with(
        [
            {
                "type": "envmap",
                "filename": str(folder / "env.exr"),
                "scale": 2.0,
                "to_world": [
                    {"rotate": {"axis": [1, 0, 0], "angle": 90}},
                    {"rotate": {"axis": [0, 1, 1], "angle": 25}},
                ],
            }
        ],
        tmp=folder,
    )
    return sc


def _env_cells(sc, w):
    """(cell, fraction in phi, fraction in cos theta, pmf, solid angle per cell) of world directions
    w, recomputed from the image (kernels/envmap.py's docstring): cell (r, c) of the bilinear grid
    has probability ~ mean corner luminance x solid angle."""
    a = sc.arrays
    l = int(a.background[0])
    img = a.env_rgb[:, :-1]
    h, wd = img.shape[:2]
    rot = a.lights[l, 4:13].reshape(3, 3)
    loc = w @ rot.T
    u = np.mod(np.arctan2(loc[:, 0], -loc[:, 2]) / (2 * math.pi) - 0.5 / wd, 1.0)
    v = np.arccos(np.clip(loc[:, 1], -1, 1)) / math.pi
    c = np.minimum((u * wd).astype(int), wd - 1)
    r = np.minimum((v * (h - 1)).astype(int), h - 2)
    lum = luminance(np.moveaxis(img, -1, 0))
    lum = np.concatenate([lum, lum[:, :1]], axis=1)
    cell = 0.25 * (lum[:-1, :-1] + lum[:-1, 1:] + lum[1:, :-1] + lum[1:, 1:])
    z = np.cos(np.pi * np.arange(h) / (h - 1))
    omega = np.repeat(2 * math.pi / wd * (z[:-1] - z[1:]), wd)
    pmf = cell.reshape(-1) * omega
    pmf /= pmf.sum()
    fz = (z[r] - loc[:, 1]) / (z[r] - z[r + 1])
    return r * wd + c, u * wd - c, fz, pmf, omega


def _env_pdf_here(sc, w):
    k, _, _, pmf, omega = _env_cells(sc, w)
    return pmf[k] / omega[k]


def check_env_samples(sc, w, name):
    """Directions w drawn from the envmap's density: chi-square of the counts per cell against the
    cells' probabilities, and within the cells uniform in phi and in cos theta
    (Kolmogorov-Smirnov)."""
    k, fu, fz, pmf, _ = _env_cells(sc, w)
    chi2_discrete(np.bincount(k, minlength=len(pmf)), pmf, THRESHOLD, name=name).assert_passed()
    assert stats.kstest(fu, "uniform").pvalue > THRESHOLD
    assert stats.kstest(fz, "uniform").pvalue > THRESHOLD


def test_envmap_pdf_integrates_to_one_and_matches_the_image(env):
    a = env.arrays
    l = int(a.background[0])
    # midpoint quadrature in (cos theta, phi) about a tilted axis: dA = dz dphi
    nz, nphi = 600, 1200
    z = -1 + (np.arange(nz) + 0.5) * 2 / nz
    phi = (np.arange(nphi) + 0.5) * 2 * math.pi / nphi
    Z, P = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(1 - Z * Z)
    f = frame_from_axis([0.2, 0.5, 0.7])
    w = (s * np.cos(P))[..., None] * f[0] + (s * np.sin(P))[..., None] * f[1] + Z[..., None] * f[2]
    w = np.ascontiguousarray(w.reshape(-1, 3))
    pdf = _radiance_many(a, l, w)[:, 3]
    assert pdf.sum() * (2 / nz) * (2 * math.pi / nphi) == pytest.approx(1.0, abs=2e-3)
    np.testing.assert_allclose(pdf, _env_pdf_here(env, w), rtol=1e-9)


def test_envmap_illuminate_chi2(env):
    a = env.arrays
    l = int(a.background[0])
    assert int(a.lights[l, L_TYPE]) == L_ENVMAP
    s = _illuminate_many(a, l, np.array([0.1, 0.2, 0.3]), uniforms(N, 2, 900))
    d = np.ascontiguousarray(s[:, 3:6])
    rad = _radiance_many(a, l, d)
    np.testing.assert_allclose(s[:, 7], rad[:, 3], rtol=1e-12)  # directPdfW
    np.testing.assert_allclose(s[:, 8], rad[:, 4], rtol=1e-12)  # emissionPdfW
    np.testing.assert_allclose(s[:, 0:3], rad[:, 0:3], rtol=1e-12)
    R = a.bounds[3]
    np.testing.assert_allclose(s[:, 8], s[:, 7] / (math.pi * R * R), rtol=1e-12)
    check_env_samples(env, d, "envmap-illuminate")


def test_envmap_emit_chi2(env):
    a = env.arrays
    l = int(a.background[0])
    e = _emit_many(a, l, uniforms(N, 4, 901))
    toward = np.ascontiguousarray(-e[:, 6:9])  # light travels away from the map
    rad = _radiance_many(a, l, toward)
    R = a.bounds[3]
    np.testing.assert_allclose(e[:, 9], rad[:, 3] / (math.pi * R * R), rtol=1e-12)  # emissionPdfW
    np.testing.assert_allclose(e[:, 10], rad[:, 3], rtol=1e-12)  # directPdfA (solid angle)
    np.testing.assert_allclose(e[:, 0:3], rad[:, 0:3], rtol=1e-12)
    # the origin lies on the disc of radius R through the bounding sphere's point c + R * toward
    v = e[:, 3:6] - a.bounds[:3]
    np.testing.assert_allclose(np.einsum("ij,ij->i", v, toward), R, rtol=1e-9)
    check_env_samples(env, toward, "envmap-emit")


@pytest.fixture(scope="module")
def ball():
    return scene_with(
        [],
        shapes=[
            {
                "type": "sphere",
                "center": [0.4, 0.3, 1.6],
                "radius": 0.5,
                "material": "white",
                "emission": [3.0, 2.0, 1.0],
            }
        ],
    )


def test_sphere_light_illuminate_chi2(ball):
    a = ball.arrays
    l = int(a.sph_light[0])
    assert int(a.lights[l, L_TYPE]) == L_SPHERE
    c, r = np.array([0.4, 0.3, 1.6]), 0.5
    p = np.array([-0.3, 0.1, 0.0])
    s = _illuminate_many(a, l, p, uniforms(N, 2, 910))
    d, dist = s[:, 3:6], s[:, 6]
    q = p + dist[:, None] * d
    np.testing.assert_allclose(np.linalg.norm(q - c, axis=1), r, rtol=1e-9)  # on the sphere
    n = (q - c) / r
    cos_l = -np.einsum("ij,ij->i", n, d)
    ok = s[:, 0] > 0
    assert ok.mean() > 0.999
    np.testing.assert_allclose(s[ok, 9], cos_l[ok], rtol=1e-9)  # its near side
    np.testing.assert_allclose(s[ok, 8], cos_l[ok] / (math.pi * 4 * math.pi * r * r), rtol=1e-9)
    axis = (c - p) / np.linalg.norm(c - p)
    cos_max = math.sqrt(1 - (r / np.linalg.norm(c - p)) ** 2)
    cone = 1 / (2 * math.pi * (1 - cos_max))
    np.testing.assert_allclose(s[ok, 7], cone, rtol=1e-9)
    # radiance() of the same camera ray from p reports the same pdfs, directPdfA = pdfW cos / d^2
    O = np.ascontiguousarray(np.broadcast_to(p, (1000, 3)))
    rad = _radiance_from(a, l, O, np.ascontiguousarray(d[:1000]), np.ascontiguousarray(dist[:1000]))
    np.testing.assert_allclose(rad[:, 3], cone * cos_l[:1000] / dist[:1000] ** 2, rtol=1e-9)
    np.testing.assert_allclose(rad[:, 4], s[:1000, 8], rtol=1e-9)
    np.testing.assert_allclose(rad[:, :3], s[:1000, :3])
    dom = SphericalDomain(frame_from_axis(axis), z_range=(cos_max - 1e-3, 1.0))
    chi2_test(
        d,
        lambda w: np.where(w @ axis >= cos_max, cone, 0.0),
        dom,
        THRESHOLD,
        res=(24, 48),
        name="sphere-illuminate",
    ).assert_passed()
    # inside the sphere nothing is sampled (it emits outward only)
    assert np.all(_illuminate_many(a, l, c + 0.1, uniforms(10, 2, 911))[:, :3] == 0)


def test_sphere_light_emit(ball):
    a = ball.arrays
    l = int(a.sph_light[0])
    c, r = np.array([0.4, 0.3, 1.6]), 0.5
    e = _emit_many(a, l, uniforms(N, 4, 912))
    n = (e[:, 3:6] - c) / r
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-9)
    chi2_test(
        np.ascontiguousarray(n),
        lambda w: np.full(len(w), 1 / (4 * math.pi)),
        SphericalDomain(),
        THRESHOLD,
        res=(24, 48),
        name="sphere-emit-position",
    ).assert_passed()
    cos = np.einsum("ij,ij->i", n, e[:, 6:9])
    np.testing.assert_allclose(e[:, 11], cos, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(e[:, 9], cos / (math.pi * 4 * math.pi * r * r), rtol=1e-6)
    # cosine-distributed about the normal: cos^2 is uniform on [0, 1]
    assert stats.kstest(cos**2, "uniform").pvalue > ALPHA


def test_spot_emit_chi2_and_pdfs():
    sc = scene_with(
        [
            {
                "type": "spot",
                "position": [0.5, -0.5, 2.5],
                "direction": [-0.1, 0.2, -1],
                "intensity": 5,
                "cutoff_angle": 35,
                "beam_width": 10,
            }
        ]
    )
    a = sc.arrays
    l = 0
    assert int(a.lights[l, L_TYPE]) == L_SPOT
    axis = np.array([-0.1, 0.2, -1]) / np.linalg.norm([-0.1, 0.2, -1])
    cos_cut = math.cos(math.radians(35))
    e = _emit_many(a, l, uniforms(N, 4, 920))
    d = np.ascontiguousarray(e[:, 6:9])
    cone = 1 / (2 * math.pi * (1 - cos_cut))
    np.testing.assert_allclose(e[:, 9], cone, rtol=1e-12)
    dom = SphericalDomain(frame_from_axis(axis), z_range=(cos_cut - 1e-3, 1.0))
    chi2_test(
        d,
        lambda w: np.where(w @ axis >= cos_cut, cone, 0.0),
        dom,
        THRESHOLD,
        res=(24, 48),
        name="spot-emit",
    ).assert_passed()
    # the colour is I times Mitsuba's falloff (linear in angle between beam width and cutoff)
    t = np.degrees(np.arccos(np.clip(d @ axis, -1, 1)))
    want = 5 * np.clip((35 - t) / (35 - 10), 0, 1)
    np.testing.assert_allclose(e[:, 0], want, rtol=1e-9, atol=1e-9)
    # illuminate reports the same emissionPdfW for receivers inside the cone, nothing outside
    p_in, p_out = np.array([0.5, -0.5, 2.5]) + 2 * axis, np.array([3.0, 3.0, 0.0])
    s_in, s_out = (_illuminate_many(a, l, p, uniforms(4, 2, 921)) for p in (p_in, p_out))
    np.testing.assert_allclose(s_in[:, 8], cone)
    np.testing.assert_allclose(s_in[:, 0], 5.0)
    assert np.all(s_out[:, :3] == 0)


def test_mesh_light_of_many_triangles(tmp_path):
    """A fan of 3000 emitting triangles of random areas: picked in proportion to area, and the
    next-event estimate of its irradiance at a receiver equals Lambert's polygon formula."""
    rng = np.random.default_rng(5)
    k = 3000
    ang = np.sort(rng.uniform(0, 2 * math.pi, k))
    ang = np.concatenate([ang, ang[:1] + 2 * math.pi])
    rad = rng.uniform(0.2, 1.0, k + 1)
    rad[-1] = rad[0]
    verts = [[0.0, 0.0, 2.0]] + [
        [rr * math.cos(t), rr * math.sin(t), 2.0] for rr, t in zip(rad, ang)
    ]
    tris = [[0, i + 2, i + 1] for i in range(k)]  # facing down (-z)
    sc = scene_with(
        [],
        shapes=[
            {
                "type": "triangles",
                "vertices": verts,
                "triangles": tris,
                "material": "white",
                "emission": [2.0, 2.0, 2.0],
            }
        ],
    )
    a = sc.arrays
    lights = np.flatnonzero(a.lights[:, L_TYPE] == 0)
    assert len(lights) == k
    area = a.lights[lights, 16]
    np.testing.assert_allclose(a.light_pmf[lights], area / area.sum(), rtol=1e-9)
    picks = np.searchsorted(a.light_cdf, uniforms(N, 1, 930)[:, 0], side="right")
    for u in uniforms(20, 1, 931)[:, 0]:  # the kernel's binary search agrees with numpy's
        assert lk.pick_light(a.light_cdf, u) == np.searchsorted(a.light_cdf, u, side="right")
    # chi-square of the pick counts over 30 groups of 100 triangles
    obs = np.bincount(picks // 100, minlength=30)
    exp = N * np.add.reduceat(a.light_pmf, np.arange(0, k, 100))
    assert stats.chisquare(obs, exp).pvalue > THRESHOLD
    # NEE irradiance: pick (by the pmf) then sample the triangle, E = L * polygon form factor
    p, n = np.array([0.1, -0.2, 0.0]), np.array([0.0, 0.0, 1.0])
    U = uniforms(N, 2, 932)
    est = np.empty(N)
    ls = np.searchsorted(a.light_cdf, uniforms(N, 1, 933)[:, 0], side="right")
    for l in np.unique(ls):
        rows = np.flatnonzero(ls == l)
        s = _illuminate_many(a, l, p, U[rows])
        est[rows] = s[:, 0] * np.maximum(0, s[:, 3:6] @ n) / (a.light_pmf[l] * s[:, 7])
    truth = 2.0 * polygon_irradiance(np.array(verts[1:-1]), p, n)  # the fan's outline, in order
    se = est.std() / math.sqrt(N)
    assert abs(est.mean() - truth) < 4 * se, (est.mean(), truth, se)


def test_light_power_is_the_emitted_flux(env, ball):
    """Selection power (scene.Scene._power) equals the flux `emit` carries (mean of colour / pdf
    over emitted rays, in luminance): pi A L for the sphere light, the integral of I times the
    falloff for the spot; for the envmap pi R^2 times the integral of L over the sphere (the flux
    into the bounding sphere), here by quadrature of `radiance`."""

    def flux(sc, l, seed):
        e = _emit_many(sc.arrays, l, uniforms(N, 4, seed))
        f = luminance(np.moveaxis(e[:, 0:3], -1, 0)) / e[:, 9]
        return f.mean(), f.std() / math.sqrt(N)

    l = int(ball.arrays.sph_light[0])
    m, se = flux(ball, l, 940)
    assert ball.light_power[l] == pytest.approx(
        math.pi * 4 * math.pi * 0.25 * luminance([3.0, 2.0, 1.0]), rel=1e-12
    )
    assert abs(m / ball.light_power[l] - 1) < 4 * se / m
    spot = scene_with(
        [
            {
                "type": "spot",
                "position": [0, 0, 2],
                "direction": [0, 0, -1],
                "intensity": 3,
                "cutoff_angle": 40,
                "beam_width": 15,
            }
        ]
    )
    m, se = flux(spot, 0, 941)
    assert abs(m / spot.light_power[0] - 1) < 4 * se / m
    a = env.arrays
    l = int(a.background[0])
    nz, nphi = 400, 800
    z = -1 + (np.arange(nz) + 0.5) * 2 / nz
    phi = (np.arange(nphi) + 0.5) * 2 * math.pi / nphi
    Z, P = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(1 - Z * Z)
    w = np.ascontiguousarray(np.stack([s * np.cos(P), s * np.sin(P), Z], -1).reshape(-1, 3))
    L = _radiance_many(a, l, w)[:, 0:3]
    integral = luminance(L.T).sum() * (2 / nz) * (2 * math.pi / nphi)
    assert env.light_power[l] == pytest.approx(math.pi * a.bounds[3] ** 2 * integral, rel=2e-3)


def test_scale_multiplies_every_light(tmp_path):
    """`scale` (Mitsuba's emitter scale) multiplies what each [[lights]] entry emits, and nothing
    else."""
    write_exr(tmp_path / "e.exr", env_image())
    entries = [
        {"type": "point", "position": [0, 0, 2], "intensity": [1, 2, 3]},
        {"type": "spot", "position": [0, 0, 2], "direction": [0, 0, -1], "intensity": [1, 2, 3]},
        {"type": "directional", "direction": [0, 0.3, -1], "irradiance": [1, 2, 3]},
        {"type": "constant", "radiance": [1, 2, 3]},
        {"type": "envmap", "filename": str(tmp_path / "e.exr")},
    ]
    for entry in entries:
        plain = scene_with([entry], tmp=tmp_path).arrays
        scaled = scene_with([dict(entry, scale=2.5)], tmp=tmp_path).arrays
        np.testing.assert_allclose(
            scaled.lights[:, 1:4], 2.5 * plain.lights[:, 1:4], rtol=1e-15, err_msg=entry["type"]
        )
        np.testing.assert_array_equal(scaled.lights[:, 4:], plain.lights[:, 4:])
        np.testing.assert_array_equal(scaled.env_rgb, plain.env_rgb)
    # background and constant are one light
    a = scene_with([{"type": "background", "radiance": [1, 2, 3]}]).arrays
    b = scene_with([{"type": "constant", "radiance": [1, 2, 3]}]).arrays
    np.testing.assert_array_equal(a.lights, b.lights)


@pytest.mark.parametrize(
    "entry, message",
    [
        ({"type": "envmap", "filename": "missing.exr"}, "lights[0].filename: image file not found"),
        (
            {"type": "envmap", "filename": "e.txt"},
            "lights[0].filename: unsupported image format '.txt'",
        ),
        (
            {"type": "envmap", "filename": "e.exr", "to_world": {"scale": 2}},
            "lights[0].to_world: an envmap's to_world must be a rotation",
        ),
        (
            {"type": "spot", "position": [0, 0, 1], "intensity": 1},
            "lights[0]: give exactly one of 'direction' or 'look_at'",
        ),
        (
            {
                "type": "spot",
                "position": [0, 0, 1],
                "direction": [0, 0, -1],
                "intensity": 1,
                "cutoff_angle": 10,
                "beam_width": 12,
            },
            "lights[0].beam_width: must be <= 10.0",
        ),
        (
            {
                "type": "spot",
                "position": [0, 0, 1],
                "direction": [0, 0, -1],
                "intensity": 1,
                "cutoff_angle": 100,
            },
            "lights[0].cutoff_angle: must be <= 90",
        ),
        (
            {"type": "point", "position": [0, 0, 1], "intensity": 1, "scale": -1},
            "lights[0].scale: must be >= 0",
        ),
        (
            {
                "type": "spot",
                "intensity": 1,
                "direction": [0, 0, 1],
                "to_world": {"translate": [0, 0, 1]},
            },
            "lights[0]: give 'to_world' or 'position'",
        ),
    ],
)
def test_light_errors_name_the_key(tmp_path, entry, message):
    from vmlab.errors import VmlabError

    write_exr(tmp_path / "e.exr", env_image())
    (tmp_path / "e.txt").write_text("x")
    with pytest.raises(
        VmlabError,
        match=r".*s\.toml: "
        + message.replace("(", r"\(")
        .replace(")", r"\)")
        .replace("[", r"\[")
        .replace("]", r"\]")
        .replace("'", "'"),
    ):
        scene_with([entry], tmp=tmp_path)


def test_two_environments_are_refused(tmp_path):
    from vmlab.errors import VmlabError

    write_exr(tmp_path / "e.exr", env_image())
    with pytest.raises(VmlabError, match=r"lights\[1\]: only one environment light"):
        scene_with(
            [
                {"type": "constant", "radiance": 1},
                {"type": "envmap", "filename": str(tmp_path / "e.exr")},
            ],
            tmp=tmp_path,
        )


def test_to_world_places_point_spot_and_directional():
    """Mitsuba's frames: a point at to_world's origin, a spot along its local +z, a directional
    light travelling along its local +z."""
    lookat = {"lookat": {"origin": [1, 2, 3], "target": [1, 2, 0], "up": [0, 1, 0]}}
    a = scene_with(
        [
            {"type": "point", "to_world": lookat, "intensity": 1},
            {"type": "spot", "to_world": lookat, "intensity": 1},
            {"type": "directional", "to_world": lookat, "irradiance": 1},
        ]
    ).arrays
    row = {int(r[L_TYPE]): r for r in a.lights}
    np.testing.assert_allclose(row[L_POINT][4:7], [1, 2, 3])
    np.testing.assert_allclose(row[L_SPOT][4:7], [1, 2, 3])
    np.testing.assert_allclose(row[L_SPOT][7:10], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(row[L_DIRECTIONAL][7:10], [0, 0, -1], atol=1e-12)


def test_envmap_file_is_relative_to_the_scene_and_eye_light_shows_the_lights(tmp_path):
    """A TOML scene naming its envmap relative to itself loads; the eye-light preview shows the
    envmap where rays escape and an emitting sphere's radiance where they hit it."""
    import vmlab
    from vmlab.scene import load_scene_file

    (tmp_path / "maps").mkdir()
    write_exr(tmp_path / "maps" / "env.exr", np.full((4, 8, 3), 0.25, np.float32))
    (tmp_path / "s.toml").write_text("""
[camera]
position = [0, -4, 0]
look_at = [0, 0, 0]
up = [0, 0, 1]
fov = 30
[materials.white]
type = "diffuse"
albedo = 0.5
[[shapes]]
type = "sphere"
center = [0, 0, 0]
radius = 0.5
material = "white"
emission = [2, 3, 4]
[[lights]]
type = "envmap"
filename = "maps/env.exr"
scale = 2
""")
    sc = load_scene_file(tmp_path / "s.toml")
    r = vmlab.Renderer(sc, algorithm="el", resolution=16, seed=1)
    r.run(iterations=1)
    img = r.image()
    np.testing.assert_allclose(img[8, 8], [2, 3, 4])  # the sphere seen head-on
    np.testing.assert_allclose(img[0, 0], [0.5, 0.5, 0.5])  # the map, 2 x 0.25


def test_envmap_png_is_decoded_from_srgb(tmp_path):
    """An 8-bit PNG is sRGB-encoded (Mitsuba decodes it to linear); an EXR is linear as stored."""
    import OpenImageIO as oiio

    from vmlab.errors import VmlabError
    from vmlab.scene.emitters import read_latlong
    from vmlab.scene.fields import Fields

    code = np.array([[[0, 10, 128], [255, 64, 200]], [[30, 90, 250], [5, 180, 100]]], np.uint8)
    out = oiio.ImageOutput.create(str(tmp_path / "e.png"))
    out.open(str(tmp_path / "e.png"), oiio.ImageSpec(2, 2, 3, "uint8"))
    out.write_image(code)
    out.close()
    c = code / 255.0
    srgb_to_linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(
        read_latlong(Fields("s"), str(tmp_path / "e.png"), "k"), srgb_to_linear, rtol=1e-6
    )
    write_exr(tmp_path / "e.exr", c.astype(np.float32))
    np.testing.assert_allclose(
        read_latlong(Fields("s"), str(tmp_path / "e.exr"), "k"), c, rtol=1e-6
    )
    write_exr(tmp_path / "one.exr", np.ones((1, 4, 3), np.float32))
    with pytest.raises(VmlabError, match="at least 2 x 2 pixels"):
        read_latlong(Fields("s"), str(tmp_path / "one.exr"), "k")
