"""Mitsuba 3's BSDFs (vmlab/kernels/microfacet.py), each lobe against independent references.

* Sampling: chi-square of `bsdf.sample`'s directions against `evaluate`'s forward pdf (Sidak
  corrected over this file's N_CHI2 tests, alpha 0.01), for camera and light sub-paths and from
  both sides of a rough dielectric; sample() returns evaluate()'s f and pdf at its direction.
* pdf_rev(w_fix -> w_gen) == pdf_fwd(w_gen -> w_fix); reflection is reciprocal (f symmetric);
  refraction's light-path (adjoint) f equals the camera-path f with the directions swapped
  (Veach 1997, eq. 5.11), and camera / light f differ by (eta_fix / eta_gen)^2.
* Albedo: Gauss-Legendre quadrature of evaluate() (no sampling) against the sampler's mean
  weight (which is wrong if the pdf is not the density of what is sampled); furnaces: a
  perfect-mirror rough conductor and a rough dielectric (light path) keep <= 1 and lose only the
  few per cent single-scattering Smith models lose at alpha 0.1-0.3 (more from inside a dielectric,
  where most microfacets reflect totally: 11 % measured at alpha 0.3, 20 degrees).
* Fresnel: the conductor formula against complex arithmetic (Born & Wolf's amplitudes); the
  plastic's internal diffuse reflectance fit against quadrature of the dielectric Fresnel term.
"""

import math

import numba as nb
import numpy as np
import pytest
from chi2 import SphericalDomain, chi2_test, frame_from_axis, sidak
from test_bsdf_albedo import albedo
from test_sampling import _bsdf_eval_pairs, _bsdf_sample_many, direction_at, unit

from vmlab.errors import VmlabError
from vmlab.kernels import bsdf, microfacet
from vmlab.layout import (
    EVENT_DIFFUSE,
    EVENT_GLOSSY,
    EVENT_NONE,
    EVENT_REFRACT,
    M_BACK,
    M_TYPE,
    T_CONDUCTOR,
    T_DIELECTRIC,
    T_ROUGHCONDUCTOR,
)
from vmlab.scene.fields import Fields
from vmlab.scene.materials import fresnel_diffuse_reflectance, parse_materials

DOC = {
    "ggx": {"type": "roughconductor", "material": "Au", "distribution": "ggx", "alpha": 0.3},
    "ggx_nv": {
        "type": "roughconductor",
        "material": "Cu",
        "distribution": "ggx",
        "alpha": 0.2,
        "sample_visible": False,
    },
    "beck_aniso": {"type": "roughconductor", "material": "Al", "alpha_u": 0.1, "alpha_v": 0.4},
    "mirror_ggx": {"type": "roughconductor", "distribution": "ggx", "alpha": 0.1},
    "rglass": {
        "type": "roughdielectric",
        "distribution": "ggx",
        "alpha": 0.3,
        "int_ior": 1.5,
        "ext_ior": 1.0,
    },
    "rglass_beck": {"type": "roughdielectric", "alpha": 0.2, "int_ior": "bk7"},
    "plastic": {"type": "plastic", "diffuse_reflectance": [0.8, 0.5, 0.2]},
    "rplastic": {
        "type": "roughplastic",
        "distribution": "ggx",
        "alpha": 0.2,
        "diffuse_reflectance": [0.8, 0.5, 0.2],
    },
    "rplastic_beck": {"type": "roughplastic", "diffuse_reflectance": 0.6, "nonlinear": True},
    "conductor": {"type": "conductor", "material": "Ag"},
    "glass": {"type": "dielectric"},
    "thin": {"type": "thindielectric", "int_ior": 1.5, "ext_ior": 1.0},
    "one_sided": {"type": "diffuse", "reflectance": 0.5, "two_sided": False},
    "ts": {"type": "twosided", "bsdf": "ggx", "back": "plastic"},
}
NAMES, MATS = parse_materials(Fields("test.toml"), DOC)
IDX = {n: i for i, n in enumerate(NAMES)}
N = unit([0.3, -0.2, 0.9])

# (material, incidence (deg), w_fix below the outward normal, from_light, resolution)
CHI2_CASES = [
    ("ggx", 40.0, False, False, (64, 128)),
    ("ggx_nv", 70.0, False, True, (64, 128)),
    ("beck_aniso", 60.0, False, False, (64, 128)),
    ("rglass", 45.0, False, False, (64, 128)),
    ("rglass", 30.0, True, True, (64, 128)),
    ("rglass_beck", 75.0, True, False, (64, 128)),
    ("plastic", 50.0, False, False, (32, 64)),
    ("rplastic", 30.0, False, True, (64, 128)),
    ("rplastic_beck", 70.0, False, False, (64, 128)),
]
N_CHI2 = len(CHI2_CASES)
THRESHOLD = sidak(0.01, N_CHI2)
SAMPLES = 400_000


@nb.njit(cache=True)
def _eval_light_pairs(mats, m, n, WF, WG):
    out = np.empty((WG.shape[0], 6))
    for i in range(WG.shape[0]):
        r = bsdf.evaluate_light(
            mats,
            m,
            (n[0], n[1], n[2]),
            (WF[i, 0], WF[i, 1], WF[i, 2]),
            (WG[i, 0], WG[i, 1], WG[i, 2]),
        )
        for j in range(6):
            out[i, j] = r[j]
    return out


def _wf(name, theta, below):
    w = direction_at(N, theta, 25.0)
    return -w if below else w


@pytest.mark.full
@pytest.mark.parametrize(
    "name,theta,below,from_light,res",
    CHI2_CASES,
    ids=[f"{c[0]}-{c[1]:g}{'-inside' if c[2] else ''}" for c in CHI2_CASES],
)
def test_sampling_chi2(name, theta, below, from_light, res):
    m = IDX[name]
    wf = _wf(name, theta, below)
    s = _bsdf_sample_many(
        MATS, m, N, wf, from_light, np.random.default_rng(700 + m).random((SAMPLES, 3))
    )
    ok = (s[:, 8] == EVENT_DIFFUSE) | (s[:, 8] == EVENT_GLOSSY)  # non-delta events only
    w = s[ok, 3:6]
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-9)

    def pdf(d):
        return _bsdf_eval_pairs(
            MATS, m, N, np.ascontiguousarray(np.broadcast_to(wf, d.shape)), np.ascontiguousarray(d)
        )[:, 4]

    r = chi2_test(
        w,
        pdf,
        SphericalDomain(frame_from_axis(N)),
        THRESHOLD,
        n_total=len(s),
        res=res,
        name=f"microfacet-{name}-{theta:g}",
    )
    r.assert_passed()


@pytest.mark.full
@pytest.mark.parametrize(
    "name", ["ggx", "ggx_nv", "beck_aniso", "rglass", "rglass_beck", "plastic", "rplastic", "ts"]
)
@pytest.mark.parametrize("from_light", [False, True])
def test_sample_matches_evaluate(name, from_light):
    m = IDX[name]
    rng = np.random.default_rng(800 + m)
    for k, theta in enumerate([5.0, 35.0, 70.0, 87.0]):
        wf = _wf(name, theta, k % 2 == 1)
        s = _bsdf_sample_many(MATS, m, N, wf, from_light, rng.random((20_000, 3)))
        s = s[(s[:, 8] == EVENT_DIFFUSE) | (s[:, 8] == EVENT_GLOSSY)]
        assert len(s) > 1000
        WF = np.ascontiguousarray(np.broadcast_to(wf, (len(s), 3)))
        ev = (_eval_light_pairs if from_light else _bsdf_eval_pairs)(
            MATS, m, N, WF, np.ascontiguousarray(s[:, 3:6])
        )
        np.testing.assert_allclose(s[:, 0:3], ev[:, 0:3], rtol=1e-9)
        np.testing.assert_allclose(s[:, 6], ev[:, 4], rtol=1e-9)
        np.testing.assert_allclose(s[:, 7], np.abs(s[:, 3:6] @ N), rtol=1e-9)
        assert np.all(np.isfinite(s)) and np.all(s[:, 6] > 0)


@pytest.mark.parametrize("name", ["ggx", "beck_aniso", "rglass", "plastic", "rplastic"])
def test_reverse_pdf_and_reciprocity(name):
    m = IDX[name]
    rng = np.random.default_rng(900 + m)
    k = 40_000
    WF = rng.normal(size=(k, 3))
    WF /= np.linalg.norm(WF, axis=1, keepdims=True)
    # w_gen near the mirror direction of w_fix half of the time, so the lobes' peaks are exercised
    WG = rng.normal(size=(k, 3))
    WG /= np.linalg.norm(WG, axis=1, keepdims=True)
    WG[: k // 2] = 2 * (WF[: k // 2] @ N)[:, None] * N - WF[: k // 2] + 0.3 * WG[: k // 2]
    WG /= np.linalg.norm(WG, axis=1, keepdims=True)
    if (
        name != "rglass"
    ):  # reflective materials: the side of w_fix is the front (bsdf.orient_normal)
        WF *= np.sign(WF @ N)[:, None]
    fwd = _bsdf_eval_pairs(MATS, m, N, WF, WG)
    rev = _bsdf_eval_pairs(MATS, m, N, WG, WF)
    np.testing.assert_allclose(fwd[:, 5], rev[:, 4], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(fwd[:, 4], rev[:, 5], rtol=1e-7, atol=1e-12)
    same = (WF @ N) * (WG @ N) > 0
    np.testing.assert_allclose(fwd[same, 0:3], rev[same, 0:3], rtol=1e-7, atol=1e-12)
    assert np.count_nonzero(fwd[same, 4] > 0) > 0.3 * k
    if (
        name == "rglass"
    ):  # refraction: adjoint = swapped radiance BSDF; camera / light = (eta_fix / eta_gen)^2
        light = _eval_light_pairs(MATS, m, N, WG, WF)
        np.testing.assert_allclose(light[~same, 0:3], fwd[~same, 0:3], rtol=1e-7, atol=1e-12)
        eta_f = np.where(WF @ N < 0, 1.5, 1.0)
        eta_g = np.where(WG @ N < 0, 1.5, 1.0)
        own = _eval_light_pairs(MATS, m, N, WF, WG)
        t = ~same & (own[:, 0] > 1e-12)
        assert t.sum() > 0.05 * k
        np.testing.assert_allclose(fwd[t, 0] / own[t, 0], (eta_f[t] / eta_g[t]) ** 2, rtol=1e-9)
    else:
        assert np.all(fwd[~same, 0:3] == 0)


def _sampled_albedo(m, wf, from_light, n=400_000, seed=1):
    s = _bsdf_sample_many(MATS, m, N, wf, from_light, np.random.default_rng(seed).random((n, 3)))
    ok = s[:, 8] != EVENT_NONE
    w = np.zeros((n, 3))
    w[ok] = s[ok, 0:3] * (s[ok, 7] / s[ok, 6])[:, None]
    return w.mean(0), w.std(0) / math.sqrt(n)


@pytest.mark.full
@pytest.mark.parametrize(
    "name,theta",
    [
        ("mirror_ggx", 0.0),
        ("mirror_ggx", 60.0),
        ("ggx", 30.0),
        ("beck_aniso", 50.0),
        ("plastic", 20.0),
        ("plastic", 75.0),
        ("rglass", 40.0),
        ("rglass", 160.0),
        ("rplastic", 10.0),
        ("rplastic_beck", 65.0),
    ],
)
def test_albedo_quadrature_matches_sampler(name, theta):
    """Quadrature of f |cos| (evaluate only) equals the sampler's mean weight (delta lobes: the
    plastic's coating adds F(theta) specular_reflectance, computed here)."""
    m = IDX[name]
    wf = direction_at(N, theta, 10.0)
    q = albedo(MATS, m, N, wf, 2 * (wf @ N) * N - wf, n_cos=600, n_phi=1024)
    if name == "plastic":
        q = q + microfacet.fresnel_dielectric(math.cos(math.radians(theta)), 1.49 / 1.000277)[0]
    mean, se = _sampled_albedo(m, wf, False)
    assert np.all(np.abs(mean - q) < 5 * se + 2e-3 * q), (mean, q, se)
    if name != "rglass":  # camera-path refraction scales radiance by (eta_fix / eta_gen)^2
        assert np.all(q <= 1.0 + 1e-6)
    if (
        name == "mirror_ggx"
    ):  # F = 1: only Smith's single scattering loses energy, little at alpha 0.1
        assert np.all(q > 0.95)


@pytest.mark.full
@pytest.mark.parametrize("inside", [False, True])
def test_rough_dielectric_furnace(inside):
    """Light paths carry power: reflection + transmission <= 1, and lose only a few per cent at
    alpha 0.3. Camera paths carry radiance: the transmitted part is scaled by
    (eta_fix / eta_gen)^2."""
    m = IDX["rglass"]
    wf = _wf("rglass", 40.0 if not inside else 20.0, inside)
    light, se = _sampled_albedo(m, wf, True, seed=3)
    assert np.all(light <= 1.0 + 5 * se) and np.all(light > (0.85 if inside else 0.93)), light
    cam, _ = _sampled_albedo(m, wf, False, seed=3)  # same numbers: same directions
    s = _bsdf_sample_many(MATS, m, N, wf, True, np.random.default_rng(3).random((400_000, 3)))
    refr = (s[:, 8] != 0) & ((s[:, 3:6] @ N) * (wf @ N) < 0)
    wl = np.where(refr, s[:, 0] * s[:, 7] / np.where(s[:, 6] > 0, s[:, 6], 1), 0)
    wr = light[0] - wl.mean()
    scale = (1.5 if inside else 1 / 1.5) ** 2
    np.testing.assert_allclose(cam[0], wr + scale * wl.mean(), rtol=1e-9)


def test_fresnel_conductor_matches_complex_amplitudes():
    for eta, k in [(0.2, 3.9), (1.66, 9.2), (0.0, 1.0), (2.5, 0.0)]:
        n = complex(eta, k)
        for c in [1.0, 0.8, 0.4, 0.05]:
            s = math.sqrt(1 - c * c)
            ct = np.sqrt(1 - (s / n) ** 2 + 0j)
            rs = (c - n * ct) / (c + n * ct)
            rp = (n * c - ct) / (n * c + ct)
            ref = 0.5 * (abs(rs) ** 2 + abs(rp) ** 2)
            assert abs(microfacet.fresnel_conductor(c, eta, k) - ref) < 1e-9, (eta, k, c)
    assert microfacet.fresnel_conductor(0.3, 0.0, 1.0) == pytest.approx(1.0)  # Mitsuba's "none"


def test_fresnel_diffuse_reflectance_fit():
    """The fits Mitsuba uses against 2 int_0^1 F(mu) mu dmu (within their published 0.6 % error)."""
    x, w = np.polynomial.legendre.leggauss(400)
    mu = (x + 1) / 2
    for eta in [1.33, 1.49, 1.8, 1 / 1.33, 1 / 1.49]:
        f = np.array([microfacet.fresnel_dielectric(u, eta)[0] for u in mu])
        ref = (f * mu * w).sum()  # 2 * (1/2) sum
        assert fresnel_diffuse_reflectance(eta) == pytest.approx(ref, rel=6e-3), eta
    assert fresnel_diffuse_reflectance(1 / (1.49 / 1.000277)) == pytest.approx(
        0.5905, abs=1e-4
    )  # Mitsuba's fdr_int


def test_roughplastic_tables_approach_the_smooth_coating():
    """At alpha 1e-3 the coating's transmittance table is 1 - F(mu) and its internal reflectance the
    smooth F_dr (Mitsuba's 64-point mean of 2 R(mu) mu, compared with the same sum of the exact
    F)."""
    table = np.zeros(64)
    eta = 1.49 / 1.000277
    r_int = microfacet.rough_tables(True, 1e-3, eta, table)
    mu = np.maximum(1e-6, np.linspace(0, 1, 64))
    smooth_t = np.array([1 - microfacet.fresnel_dielectric(u, eta)[0] for u in mu])
    np.testing.assert_allclose(
        table[8:], smooth_t[8:], rtol=2e-3
    )  # grazing rows: the visible-normal limit
    smooth_r = 2 * np.mean([microfacet.fresnel_dielectric(u, 1 / eta)[0] * u for u in mu])
    assert r_int == pytest.approx(smooth_r, rel=5e-3)
    rough = microfacet.rough_tables(True, 0.3, eta, np.zeros(64))
    assert rough < r_int  # Smith's single scattering loses energy: less is reflected back


def test_specular_types_are_delta_and_conserve():
    for name in ["conductor", "glass", "thin"]:
        m = IDX[name]
        assert bsdf.is_delta(MATS, m, 0.7)
    # thindielectric: straight through, R + T = 1 with every internal reflection
    m = IDX["thin"]
    wf = direction_at(N, 50.0)
    s = _bsdf_sample_many(MATS, m, N, wf, False, np.random.default_rng(2).random((50_000, 3)))
    t = s[:, 8] == EVENT_REFRACT
    np.testing.assert_allclose(s[t, 3:6], np.broadcast_to(-wf, (t.sum(), 3)), atol=1e-12)
    w = s[:, 0] * s[:, 7] / s[:, 6]
    np.testing.assert_allclose(w, 1.0, rtol=1e-12)
    r = microfacet.fresnel_dielectric(math.cos(math.radians(50.0)), 1.5)[0]
    assert abs((~t).mean() - 2 * r / (1 + r)) < 0.01


def test_sides_and_parsing():
    assert MATS[IDX["one_sided"], M_BACK] == len(NAMES) + 1  # the hidden black row
    assert np.all(MATS[len(NAMES), :10] == 0)
    ts = IDX["ts"]
    assert MATS[ts, M_BACK] == IDX["plastic"] + 1 and MATS[ts, M_TYPE] == T_ROUGHCONDUCTOR
    n = (0.0, 0.0, 1.0)
    assert bsdf.facing_material(MATS, ts, *n, 0.0, 0.0, -1.0) == IDX["plastic"]
    assert bsdf.facing_material(MATS, ts, *n, 0.0, 0.0, 1.0) == ts
    names, rows = parse_materials(
        Fields("t.toml"),
        {
            "a": {"type": "roughconductor", "alpha": 1e-4},
            "b": {"type": "roughdielectric", "alpha": 5e-4},
        },
    )
    assert rows[0, M_TYPE] == T_CONDUCTOR and rows[1, M_TYPE] == T_DIELECTRIC  # near-delta: smooth


@pytest.mark.parametrize(
    "doc,key",
    [
        ({"type": "conductor", "material": "Xx"}, "materials.a.material"),
        (
            {"type": "roughconductor", "alpha": 0.1, "alpha_u": 0.2, "alpha_v": 0.2},
            "materials.a.alpha",
        ),
        ({"type": "roughconductor", "distribution": "phong"}, "materials.a.distribution"),
        ({"type": "dielectric", "int_ior": "glass"}, "materials.a.int_ior"),
        ({"type": "plastic", "diffuse_reflectance": 1.2}, "materials.a.diffuse_reflectance"),
        ({"type": "diffuse", "albedo": 0.5, "reflectance": 0.5}, "materials.a.reflectance"),
        ({"type": "dielectric", "two_sided": True}, "materials.a.two_sided"),
    ],
)
def test_bad_parameters_name_file_and_key(doc, key):
    with pytest.raises(VmlabError, match=f"t.toml: {key}"):
        parse_materials(Fields("t.toml"), {"a": doc})


def test_twosided_of_a_transmissive_material_is_rejected():
    with pytest.raises(VmlabError, match="t.toml: materials.b.bsdf: 'a' transmits"):
        parse_materials(
            Fields("t.toml"), {"a": {"type": "dielectric"}, "b": {"type": "twosided", "bsdf": "a"}}
        )
