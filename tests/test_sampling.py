"""Chi-square tests (Mitsuba 3 style) of every sampling routine against the pdf it reports.

* Warps (vmlab.kernels.sampling): cosine / power-cosine hemisphere, uniform sphere,
  concentric disc, uniform triangle, and the orthonormal frame they are rotated with.
* BSDFs (vmlab.kernels.bsdf): the non-specular lobes of diffuse and glossy materials
  against `evaluate`'s forward pdf, pdf_rev symmetry, sample/evaluate agreement; the
  specular events of mirror and glass against Fresnel, the law of reflection, Snell's law
  and the (eta_fix / eta_gen)^2 radiance scaling of camera paths.
* Lights (vmlab.kernels.lights): `illuminate` direction sampling from a receiver,
  `emit` direction and position sampling, and the pdfs that `illuminate`, `emit` and
  `radiance` report for the same ray.

Every chi-square test compares its p-value with the Sidak-corrected level for the
N_CHI2_TESTS tests of this file (alpha = 0.01 for the whole file). The seeds are fixed, so
the outcome is deterministic. Tests of the test (`test_power_*`) feed deliberately wrong
pdfs to the helper and require it to reject them.
"""

import math

import numba as nb
import numpy as np
import pytest
from chi2 import (
    DiscDomain,
    PlanarDomain,
    SphericalDomain,
    TriangleDomain,
    chi2_discrete,
    chi2_test,
    frame_from_axis,
    integrate_pdf,
    sidak,
)
from scipy import stats

from vmlab.kernels import bsdf, sampling
from vmlab.kernels import lights as lk
from vmlab.kernels.bsdf import evaluate, fresnel_dielectric
from vmlab.kernels.lights import emit, illuminate, radiance
from vmlab.kernels.sampling import (
    concentric_disc,
    cosine_hemisphere,
    power_cosine_hemisphere,
    power_cosine_pdf,
    to_world,
    uniform_sphere,
    uniform_triangle,
)
from vmlab.layout import (
    EVENT_DIFFUSE,
    EVENT_NONE,
    EVENT_PHONG,
    EVENT_REFLECT,
    EVENT_REFRACT,
    L_AREA,
    L_AREA_COL,
    L_BACKGROUND,
    L_DIR,
    L_DIRECTIONAL,
    L_E,
    L_E1,
    L_E2,
    L_N,
    L_P0,
    L_POINT,
    L_POS,
    L_TYPE,
    M_EXP,
    M_IOR,
    M_KD,
    M_KM,
    M_KS,
    MATERIAL_WIDTH,
)
from vmlab.scene import load_scene

# ---------------------------------------------------------------------------------------------
# Drivers: vectorised loops over the kernels (uniforms come from numpy with a fixed seed). Their
# numba cache lives under vmlab's source-keyed cache folder (vmlab/_numba_cache.py), so an edit
# of any kernel recompiles them too.

W_COSINE, W_POWER_COSINE, W_SPHERE, W_DISC, W_TRIANGLE = 0, 1, 2, 3, 4


@nb.njit(cache=True)
def _warp_samples(kind, U, exponent, n):
    out = np.empty((U.shape[0], 3))
    for i in range(U.shape[0]):
        u1, u2 = U[i, 0], U[i, 1]
        if kind == W_COSINE:
            lx, ly, lz = cosine_hemisphere(u1, u2)
            x, y, z = to_world(lx, ly, lz, n[0], n[1], n[2])
        elif kind == W_POWER_COSINE:
            lx, ly, lz = power_cosine_hemisphere(u1, u2, exponent)
            x, y, z = to_world(lx, ly, lz, n[0], n[1], n[2])
        elif kind == W_SPHERE:
            x, y, z = uniform_sphere(u1, u2)
        elif kind == W_DISC:
            x, y = concentric_disc(u1, u2)
            z = 0.0
        else:
            x, y = uniform_triangle(u1, u2)
            z = 0.0
        out[i, 0], out[i, 1], out[i, 2] = x, y, z
    return out


@nb.njit(cache=True)
def _frames(N):
    out = np.empty((N.shape[0], 2, 3))
    for i in range(N.shape[0]):
        s, t = sampling.frame(N[i, 0], N[i, 1], N[i, 2])
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = s
        out[i, 1, 0], out[i, 1, 1], out[i, 1, 2] = t
    return out


@nb.njit(cache=True)
def _power_cosine_pdfs(cos_t, exponent):
    out = np.empty(cos_t.shape[0])
    for i in range(cos_t.shape[0]):
        out[i] = power_cosine_pdf(cos_t[i], exponent)
    return out


@nb.njit(cache=True)
def _bsdf_sample_many(mats, m, n, wf, from_light, U):
    """Rows: f rgb, w_gen xyz, pdf, |cos|, event."""
    out = np.empty((U.shape[0], 9))
    for i in range(U.shape[0]):
        (fr, fg, fb), (x, y, z), p, c, ev = bsdf.sample(
            mats,
            m,
            (n[0], n[1], n[2]),
            (wf[0], wf[1], wf[2]),
            from_light,
            (U[i, 0], U[i, 1], U[i, 2]),
        )
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = fr, fg, fb, x, y, z
        out[i, 6], out[i, 7], out[i, 8] = p, c, ev
    return out


@nb.njit(cache=True)
def _bsdf_eval_pairs(mats, m, n, WF, WG):
    """Rows: f rgb, |cos_gen|, pdf_fwd, pdf_rev for each (w_fix, w_gen) pair."""
    out = np.empty((WG.shape[0], 6))
    for i in range(WG.shape[0]):
        r = evaluate(
            mats,
            m,
            (n[0], n[1], n[2]),
            (WF[i, 0], WF[i, 1], WF[i, 2]),
            (WG[i, 0], WG[i, 1], WG[i, 2]),
        )
        for j in range(6):
            out[i, j] = r[j]
    return out


@nb.njit(cache=True)
def _illuminate_many(sc, l, p, U):
    """Rows: rgb, direction xyz, distance, directPdfW, emissionPdfW, cosAtLight."""
    out = np.empty((U.shape[0], 10))
    for i in range(U.shape[0]):
        r = illuminate(sc, l, p[0], p[1], p[2], U[i, 0], U[i, 1])
        for j in range(10):
            out[i, j] = r[j]
    return out


@nb.njit(cache=True)
def _emit_many(sc, l, U):
    """Rows: rgb, origin xyz, direction xyz, emissionPdfW, directPdfA, cosAtLight."""
    out = np.empty((U.shape[0], 12))
    for i in range(U.shape[0]):
        r = emit(sc, l, U[i, 0], U[i, 1], U[i, 2], U[i, 3])
        for j in range(12):
            out[i, j] = r[j]
    return out


@nb.njit(cache=True)
def _radiance_many(sc, l, D):
    """Rows: rgb, directPdfA, emissionPdfW for camera-ray directions D (lights whose radiance and
    pdfs depend on the direction only: triangles, background, envmap)."""
    out = np.empty((D.shape[0], 5))
    for i in range(D.shape[0]):
        r = radiance(sc, l, 0.0, 0.0, 0.0, D[i, 0], D[i, 1], D[i, 2], 1.0)
        for j in range(5):
            out[i, j] = r[j]
    return out


@nb.njit(cache=True)
def _radiance_from(sc, l, O, D, T):
    """Rows: rgb, directPdfA, emissionPdfW for camera rays O + t D that hit light l at t = T."""
    out = np.empty((D.shape[0], 5))
    for i in range(D.shape[0]):
        r = radiance(sc, l, O[i, 0], O[i, 1], O[i, 2], D[i, 0], D[i, 1], D[i, 2], T[i])
        for j in range(5):
            out[i, j] = r[j]
    return out


# ---------------------------------------------------------------------------------------------
# Shared set-up

ALPHA = 0.01


def uniforms(n, dims, seed):
    return np.random.default_rng(seed).random((n, dims))


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def direction_at(n, theta_deg, azimuth_deg=0.0):
    """Unit vector at polar angle theta from n (independent frame)."""
    s, t, nn = frame_from_axis(n)
    th, ph = math.radians(theta_deg), math.radians(azimuth_deg)
    return unit(math.cos(th) * nn + math.sin(th) * (math.cos(ph) * s + math.sin(ph) * t))


def material_row(kd=0.0, ks=0.0, exponent=0.0, km=0.0, ior=-1.0):
    """A material row laid out as vmlab/scene/materials.py builds it."""
    row = np.zeros(MATERIAL_WIDTH)
    row[M_KD : M_KD + 3], row[M_KS : M_KS + 3], row[M_EXP] = kd, ks, exponent
    row[M_KM : M_KM + 3], row[M_IOR] = km, ior
    return row


DIFFUSE, GLOSSY90, GLOSSY5, MIRROR, GLASS, GLOSSY80 = range(6)
MATS = np.array(
    [
        material_row(kd=[0.8, 0.3, 0.1]),
        material_row(kd=0.1, ks=0.7, exponent=90.0),
        material_row(kd=0.1, ks=0.7, exponent=5.0),
        material_row(km=[0.9, 0.8, 0.7]),
        material_row(km=1.0, ior=1.6),
        material_row(kd=0.1, ks=0.7, exponent=80.0),  # only for the power test
    ]
)
GLASS_IOR = 1.6

N_TILT = unit([0.3, -0.5, 0.8])
N_NEAR_MINUS_Z = unit([1e-3, 2e-3, -1.0])  # the Duff frame's branch switch is at n_z = 0 / -1

# (name, kind, exponent, normal, samples, resolution)
WARP_CASES = [
    ("cosine", W_COSINE, 0.0, N_TILT, 1_000_000, (32, 64)),
    ("power-cosine-1", W_POWER_COSINE, 1.0, N_NEAR_MINUS_Z, 1_000_000, (32, 64)),
    ("power-cosine-5", W_POWER_COSINE, 5.0, N_TILT, 1_000_000, (48, 96)),
    ("power-cosine-90", W_POWER_COSINE, 90.0, unit([-0.6, 0.2, -0.3]), 1_000_000, (64, 128)),
    ("uniform-sphere", W_SPHERE, 0.0, np.array([0.0, 0.0, 1.0]), 1_000_000, (32, 64)),
]
PLANAR_WARP_CASES = ["concentric-disc", "uniform-triangle"]

# (name, material, normal, incidence angle (deg), back side, from_light, resolution)
BSDF_CASES = [
    ("diffuse-front", DIFFUSE, N_TILT, 40.0, False, False, (32, 64)),
    ("diffuse-back", DIFFUSE, N_TILT, 65.0, True, True, (32, 64)),
    ("glossy90-30", GLOSSY90, N_TILT, 30.0, False, False, (64, 128)),
    ("glossy90-70-near-minus-z", GLOSSY90, N_NEAR_MINUS_Z, 70.0, False, True, (64, 128)),
    ("glossy5-normal-incidence", GLOSSY5, np.array([0.0, 0.0, 1.0]), 0.0, False, False, (48, 96)),
    ("glossy5-80-back", GLOSSY5, N_TILT, 80.0, True, False, (48, 96)),
]
BSDF_SAMPLES = 500_000

# (name, inside, incidence angle (deg), from_light); critical angle inside: asin(1/1.6) = 38.7 deg
GLASS_CASES = [
    ("outside-0", False, 0.0, False),
    ("outside-45", False, 45.0, True),
    ("outside-80", False, 80.0, False),
    ("inside-20", True, 20.0, True),
    ("inside-37", True, 37.0, False),
    ("inside-60-tir", True, 60.0, False),
]
GLASS_SAMPLES = 200_000

LIGHT_CHI2_TESTS = 9  # the chi-square tests in the lights section below
LIGHT_SAMPLES = 500_000

N_CHI2_TESTS = (
    len(WARP_CASES) + len(PLANAR_WARP_CASES) + len(BSDF_CASES) + len(GLASS_CASES) + LIGHT_CHI2_TESTS
)
THRESHOLD = sidak(ALPHA, N_CHI2_TESTS)


# ---------------------------------------------------------------------------------------------
# The chi-square helper itself: calibrated under the null, and able to reject wrong pdfs


def _numpy_uniform_sphere(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_helper_calibrated_under_the_null():
    """p-values of a correct sampler (numpy Gaussian directions) are uniform on [0, 1]."""
    ps = []
    for seed in range(20):
        r = chi2_test(
            _numpy_uniform_sphere(20_000, seed),
            lambda d: np.full(len(d), 0.25 / math.pi),
            SphericalDomain(),
            THRESHOLD,
            res=(8, 16),
        )
        assert r.reason is None and r.dof == 8 * 16 - 1
        ps.append(r.p_value)
    assert stats.kstest(ps, "uniform").pvalue > 1e-3, ps


def test_helper_sidak_threshold():
    assert sidak(0.01, 1) == pytest.approx(0.01)
    assert 1 - (1 - THRESHOLD) ** N_CHI2_TESTS == pytest.approx(ALPHA)
    assert N_CHI2_TESTS >= 25


def _cosine_dirs(n, seed, normal=(0.0, 0.0, 1.0)):
    return _warp_samples(W_COSINE, uniforms(n, 2, seed), 0.0, unit(normal))


def test_power_rejects_cos_squared():
    """cos(theta)/pi samples against the (normalised) cos^2 pdf 3 cos^2 / (2 pi)."""
    d = _cosine_dirs(200_000, 1)
    r = chi2_test(
        d,
        lambda w: np.where(w[:, 2] > 0, 1.5 / math.pi * w[:, 2] ** 2, 0.0),
        SphericalDomain(),
        THRESHOLD,
        name="power-cos2",
    )
    r.assert_rejected()


def test_power_rejects_tilted_normal():
    """A cosine lobe about a normal 3 degrees off the true one."""
    d = _cosine_dirs(200_000, 2)
    a = direction_at([0.0, 0.0, 1.0], 3.0)
    r = chi2_test(
        d,
        lambda w: np.maximum(0.0, w @ a) / math.pi,
        SphericalDomain(),
        THRESHOLD,
        name="power-tilt",
    )
    r.assert_rejected()


def test_power_rejects_normalisation_error():
    """The right shape at 99% of the right density: caught by the rest cell."""
    d = _cosine_dirs(200_000, 3)
    r = chi2_test(
        d,
        lambda w: 0.99 * np.maximum(0.0, w[:, 2]) / math.pi,
        SphericalDomain(),
        THRESHOLD,
        name="power-norm",
    )
    r.assert_rejected()
    r = chi2_test(
        d,
        lambda w: 1.01 * np.maximum(0.0, w[:, 2]) / math.pi,
        SphericalDomain(),
        THRESHOLD,
        name="power-norm-high",
    )
    r.assert_rejected()
    assert "integrates to" in r.reason


def test_power_rejects_samples_where_pdf_is_zero():
    d = _cosine_dirs(200_000, 4)
    d[:10] *= -1.0  # ten samples below the horizon
    r = chi2_test(
        d,
        lambda w: np.maximum(0.0, w[:, 2]) / math.pi,
        SphericalDomain(),
        THRESHOLD,
        name="power-zero",
    )
    r.assert_rejected()
    assert "pdf integrates to zero" in r.reason


@pytest.mark.full
def test_power_rejects_wrong_phong_exponent():
    """Phong exponent 90 sampled, exponent 80 claimed (same albedos), at BSDF-test resolution."""
    n, wf = N_TILT, direction_at(N_TILT, 30.0)
    s = _bsdf_sample_many(MATS, GLOSSY90, n, wf, False, uniforms(BSDF_SAMPLES, 3, 5))
    ok = s[:, 8] != EVENT_NONE
    r = chi2_test(
        s[ok, 3:6],
        _bsdf_pdf(GLOSSY80, n, wf),
        SphericalDomain(frame_from_axis(n)),
        THRESHOLD,
        n_total=len(s),
        res=(64, 128),
        name="power-phong",
    )
    r.assert_rejected()


def test_power_rejects_non_uniform_triangle():
    """The classic mistake: barycentrics (1 - u1, u1 u2) without the square root."""
    U = uniforms(200_000, 2, 6)
    b = np.stack([1.0 - U[:, 0], U[:, 0] * U[:, 1]], axis=1)
    r = chi2_test(
        b, _triangle_pdf, TriangleDomain(), THRESHOLD, res=(32, 32), name="power-triangle"
    )
    r.assert_rejected()


def test_helper_integrates_discontinuous_pdfs():
    """Adaptive refinement handles supports whose edges cut cells, and sharp smooth lobes."""
    disc = integrate_pdf(
        lambda q: np.where(np.hypot(q[:, 0] - 0.41, q[:, 1] - 0.53) < 0.3, 1.0, 0.0),
        PlanarDomain(),
        (16, 16),
    )
    assert disc.sum() == pytest.approx(math.pi * 0.09, rel=1e-4)
    a = direction_at([0, 0, 1], 20.0)
    cap = integrate_pdf(lambda w: np.where(w @ a > 0.9, 1.0, 0.0), SphericalDomain(), (32, 64))
    assert cap.sum() == pytest.approx(2 * math.pi * 0.1, rel=1e-4)
    lobe = integrate_pdf(lambda w: _power_cos_reference(w @ a, 500.0), SphericalDomain(), (32, 64))
    assert lobe.sum() == pytest.approx(1.0, abs=1e-6)
    tri = integrate_pdf(_triangle_pdf, TriangleDomain(), (8, 8))
    np.testing.assert_allclose(tri, 1.0 / 64, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Warps


def test_frame_orthonormal_right_handed():
    rng = np.random.default_rng(7)
    N = rng.normal(size=(20_000, 3))
    special = [
        [0, 0, 1],
        [0, 0, -1],
        [1, 0, 0],
        [0, 1, 0],
        [-1, 0, 0],
        [1, 0, -0.0],
        [0, -1, 1e-300],
        [1e-9, 0, -1],
        [0, 1e-9, -1],
        [1e-8, -1e-8, -1],
        [-1e-8, 1e-8, 1],
    ]
    N = np.concatenate([np.array(special, np.float64), N])
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    F = _frames(N)
    s, t = F[:, 0], F[:, 1]
    for a, b in ((s, s), (t, t), (N, N)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 1.0, atol=1e-12)
    for a, b in ((s, t), (s, N), (t, N)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(s, t), N, atol=1e-12)
    # to_world maps the local z axis to n and the local x, y axes to s, t
    for i in range(0, len(N), 997):
        np.testing.assert_allclose(to_world(0.0, 0.0, 1.0, *N[i]), N[i], atol=1e-12)
        np.testing.assert_allclose(to_world(1.0, 0.0, 0.0, *N[i]), s[i], atol=1e-12)
        np.testing.assert_allclose(to_world(0.0, 1.0, 0.0, *N[i]), t[i], atol=1e-12)


def _power_cos_reference(cos_t, e):
    return np.where(cos_t > 0, (e + 1.0) / (2.0 * math.pi) * np.maximum(cos_t, 0.0) ** e, 0.0)


def test_power_cosine_pdf_formula():
    c = np.linspace(-1, 1, 2001)
    for e in (0.0, 1.0, 5.0, 90.0, 1000.0):
        np.testing.assert_allclose(
            _power_cosine_pdfs(c, e), _power_cos_reference(c, e), rtol=1e-12, atol=0
        )


@pytest.mark.full
@pytest.mark.parametrize(
    "name,kind,exponent,normal,count,res", WARP_CASES, ids=[c[0] for c in WARP_CASES]
)
def test_warp_chi2(name, kind, exponent, normal, count, res):
    d = _warp_samples(kind, uniforms(count, 2, 100 + kind + int(exponent)), exponent, normal)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    if kind == W_COSINE:
        pdf = lambda w: np.maximum(0.0, w @ normal) / math.pi  # noqa: E731
    elif kind == W_POWER_COSINE:
        pdf = lambda w: _power_cosine_pdfs(np.ascontiguousarray(w @ normal), exponent)  # noqa: E731
    else:
        pdf = lambda w: np.full(len(w), sampling.UNIFORM_SPHERE_PDF)  # noqa: E731
        assert sampling.UNIFORM_SPHERE_PDF == pytest.approx(1.0 / (4.0 * math.pi), rel=1e-15)
    chi2_test(
        d, pdf, SphericalDomain(frame_from_axis(normal)), THRESHOLD, res=res, name=f"warp-{name}"
    ).assert_passed()


def test_warp_concentric_disc_chi2():
    p = _warp_samples(W_DISC, uniforms(1_000_000, 2, 200), 0.0, N_TILT)[:, :2]
    assert np.all(np.hypot(p[:, 0], p[:, 1]) <= 1.0 + 1e-12)
    chi2_test(
        p,
        lambda q: np.full(len(q), 1.0 / math.pi),
        DiscDomain(1.0),
        THRESHOLD,
        res=(32, 64),
        name="warp-concentric-disc",
    ).assert_passed()
    assert concentric_disc(0.5, 0.5) == (0.0, 0.0)


def _triangle_pdf(b):
    """Density of uniform barycentrics (b1, b2): 2 on the unit right triangle."""
    return np.where((b[:, 0] >= 0) & (b[:, 1] >= 0) & (b[:, 0] + b[:, 1] <= 1.0), 2.0, 0.0)


def test_warp_uniform_triangle_chi2():
    b = _warp_samples(W_TRIANGLE, uniforms(1_000_000, 2, 201), 0.0, N_TILT)[:, :2]
    assert np.all(b >= 0) and np.all(b.sum(axis=1) <= 1.0 + 1e-12)
    chi2_test(
        b, _triangle_pdf, TriangleDomain(), THRESHOLD, res=(32, 32), name="warp-uniform-triangle"
    ).assert_passed()


# ---------------------------------------------------------------------------------------------
# BSDFs: non-specular lobes


def _bsdf_pdf(m, n, wf):
    """evaluate()'s forward pdf as a vectorised function of w_gen."""

    def pdf(w):
        WF = np.ascontiguousarray(np.broadcast_to(wf, w.shape))
        return _bsdf_eval_pairs(MATS, m, n, WF, np.ascontiguousarray(w))[:, 4]

    return pdf


def test_material_rows_match_scene_format():
    sc = load_scene("cbox-spheres-ceiling")
    rows = {name: sc.arrays.mats[i] for i, name in enumerate(sc.material_names)}
    np.testing.assert_array_equal(rows["glossy"], MATS[GLOSSY90])
    np.testing.assert_array_equal(rows["glass"], MATS[GLASS])
    np.testing.assert_array_equal(rows["mirror"], material_row(km=1.0))
    assert rows["white"][M_IOR] == -1.0


@pytest.mark.full
@pytest.mark.parametrize(
    "name,m,n,theta,back,from_light,res", BSDF_CASES, ids=[c[0] for c in BSDF_CASES]
)
def test_bsdf_chi2(name, m, n, theta, back, from_light, res):
    wf = direction_at(n, theta, 25.0)
    if back:  # two-sided material seen from behind, normal not flipped by the caller
        wf = -wf
    seed = 300 + [c[0] for c in BSDF_CASES].index(name)
    s = _bsdf_sample_many(MATS, m, n, wf, from_light, uniforms(BSDF_SAMPLES, 3, seed))
    ev = s[:, 8]
    ok = ev != EVENT_NONE
    assert np.all(np.isin(ev[ok], [EVENT_DIFFUSE, EVENT_PHONG]))
    w = s[ok, 3:6]
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-9)
    assert np.all((w @ n) * (wf @ n) > 0), (
        "a reflection lobe produced a direction on the other side"
    )
    r = chi2_test(
        w,
        _bsdf_pdf(m, n, wf),
        SphericalDomain(frame_from_axis(n)),
        THRESHOLD,
        n_total=len(s),
        res=res,
        name=f"bsdf-{name}",
    )
    r.assert_passed()
    if m == DIFFUSE:
        assert ok.mean() > 0.999999  # only |cos| < EPS_COSINE is rejected


@pytest.mark.parametrize("m", [DIFFUSE, GLOSSY90, GLOSSY5])
@pytest.mark.parametrize("from_light", [False, True])
def test_bsdf_sample_matches_evaluate(m, from_light):
    """sample()'s f, |cos|, pdf and weight f |cos| / pdf equal evaluate()'s at the sampled
    direction."""
    rng = np.random.default_rng(400 + m)
    for k in range(4):
        n = unit(rng.normal(size=3))
        wf = direction_at(n, [5.0, 35.0, 70.0, 88.0][k], rng.uniform(0, 360)) * (
            -1.0 if k % 2 else 1.0
        )
        s = _bsdf_sample_many(MATS, m, n, wf, from_light, rng.random((20_000, 3)))
        s = s[s[:, 8] != EVENT_NONE]
        e = _bsdf_eval_pairs(
            MATS,
            m,
            n,
            np.ascontiguousarray(np.broadcast_to(wf, (len(s), 3))),
            np.ascontiguousarray(s[:, 3:6]),
        )
        np.testing.assert_allclose(s[:, 0:3], e[:, 0:3], rtol=1e-9)
        np.testing.assert_allclose(s[:, 7], e[:, 3], rtol=1e-9)
        np.testing.assert_allclose(s[:, 7], np.abs(s[:, 3:6] @ n), rtol=1e-9)
        np.testing.assert_allclose(s[:, 6], e[:, 4], rtol=1e-9)
        assert np.all(s[:, 6] > 0) and np.all(s[:, 7] >= sampling.EPS_COSINE)
        np.testing.assert_allclose(
            s[:, 0:3] * (s[:, 7] / s[:, 6])[:, None],
            e[:, 0:3] * (e[:, 3] / e[:, 4])[:, None],
            rtol=1e-9,
        )
        if m == DIFFUSE:  # pure cosine sampling: the weight is the albedo
            np.testing.assert_allclose(
                s[:, 0:3] * (s[:, 7] / s[:, 6])[:, None],
                np.broadcast_to(MATS[m, M_KD : M_KD + 3], (len(s), 3)),
                rtol=1e-9,
            )


@pytest.mark.parametrize("m", [DIFFUSE, GLOSSY90, GLOSSY5])
def test_bsdf_pdf_reverse_and_reciprocity(m):
    """pdf_rev(w_fix -> w_gen) == pdf_fwd(w_gen -> w_fix), f is symmetric, the other side is
    black."""
    rng = np.random.default_rng(500 + m)
    k = 50_000
    n = unit([0.2, 0.9, -0.4])
    WF = _warp_samples(W_SPHERE, rng.random((k, 2)), 0.0, n)
    # w_gen near the mirror direction of w_fix half of the time so the Phong lobe is exercised
    mirror = 2.0 * (WF @ n)[:, None] * n[None, :] - WF
    WG = _warp_samples(W_SPHERE, rng.random((k, 2)), 0.0, n)
    WG[: k // 2] = mirror[: k // 2] + 0.1 * WG[: k // 2]
    WG /= np.linalg.norm(WG, axis=1, keepdims=True)
    same = (WF @ n) * (WG @ n) > 0
    fwd = _bsdf_eval_pairs(MATS, m, n, WF, WG)
    rev = _bsdf_eval_pairs(MATS, m, n, WG, WF)
    np.testing.assert_allclose(fwd[:, 5], rev[:, 4], rtol=1e-9, atol=0)
    np.testing.assert_allclose(fwd[:, 4], rev[:, 5], rtol=1e-9, atol=0)
    np.testing.assert_allclose(fwd[:, 0:3], rev[:, 0:3], rtol=1e-9, atol=0)
    assert np.all(fwd[~same] == 0.0)
    assert np.all(fwd[same, 4] > 0) and np.all(fwd[same, 5] > 0)
    np.testing.assert_allclose(fwd[same, 3], np.abs(WG[same] @ n), rtol=1e-9)
    for i in range(0, k, 5000):  # bsdf.pdf is evaluate's pdf column
        assert bsdf.pdf(MATS, m, tuple(n), tuple(WF[i]), tuple(WG[i]), False) == fwd[i, 4]
        assert bsdf.pdf(MATS, m, tuple(n), tuple(WF[i]), tuple(WG[i]), True) == fwd[i, 5]


# ---------------------------------------------------------------------------------------------
# BSDFs: specular events


def _fresnel_reference(cos_i, n1, n2):
    """Unpolarised Fresnel reflectance from medium n1 into n2 (textbook s/p form)."""
    sin_t = n1 / n2 * math.sqrt(max(0.0, 1.0 - cos_i * cos_i))
    if sin_t >= 1.0:
        return 1.0
    cos_t = math.sqrt(1.0 - sin_t * sin_t)
    rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
    rp = (n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)
    return 0.5 * (rs * rs + rp * rp)


def test_fresnel_dielectric():
    ior = GLASS_IOR
    assert fresnel_dielectric(1.0, ior) == pytest.approx(((ior - 1) / (ior + 1)) ** 2, rel=1e-12)
    assert fresnel_dielectric(-1.0, ior) == pytest.approx(((ior - 1) / (ior + 1)) ** 2, rel=1e-12)
    assert fresnel_dielectric(0.3, -1.0) == 1.0  # no refraction: a mirror
    for c in np.linspace(0.001, 1.0, 200):
        assert fresnel_dielectric(c, ior) == pytest.approx(
            _fresnel_reference(c, 1.0, ior), rel=1e-10, abs=1e-14
        )
        assert fresnel_dielectric(-c, ior) == pytest.approx(
            _fresnel_reference(c, ior, 1.0), rel=1e-10, abs=1e-14
        )
    # reciprocity: the same R from both sides of a refraction
    for c in np.linspace(0.05, 1.0, 20):
        ct = math.sqrt(1.0 - (1.0 - c * c) / ior**2)
        assert fresnel_dielectric(c, ior) == pytest.approx(fresnel_dielectric(-ct, ior), rel=1e-10)
    # Brewster angle: only s-polarised light is reflected
    tb = math.atan(ior)
    rs = (
        (math.cos(tb) - ior * math.cos(math.pi / 2 - tb))
        / (math.cos(tb) + ior * math.cos(math.pi / 2 - tb))
    ) ** 2
    assert fresnel_dielectric(math.cos(tb), ior) == pytest.approx(0.5 * rs, rel=1e-10)
    assert (
        fresnel_dielectric(-math.cos(math.radians(40.0)), ior) == 1.0
    )  # beyond the critical angle


@pytest.mark.parametrize("from_light", [False, True])
def test_mirror_specular(from_light):
    rng = np.random.default_rng(600)
    for k in range(6):
        n = unit(rng.normal(size=3))
        wf = direction_at(n, [0.0, 20.0, 45.0, 70.0, 85.0, 89.0][k], rng.uniform(0, 360)) * (
            -1 if k % 2 else 1
        )
        s = _bsdf_sample_many(MATS, MIRROR, n, wf, from_light, rng.random((2000, 3)))
        assert np.all(s[:, 8] == EVENT_REFLECT)
        w = s[:, 3:6]
        c = wf @ n
        np.testing.assert_allclose(w, np.broadcast_to(2 * c * n - wf, w.shape), atol=1e-12)
        np.testing.assert_allclose(w @ n, c, atol=1e-12)  # angle of reflection = angle of incidence
        np.testing.assert_allclose(
            np.cross(wf, w) @ n, 0.0, atol=1e-12
        )  # in the plane of n and w_fix
        np.testing.assert_allclose(s[:, 6], 1.0, rtol=1e-12)  # the only event
        np.testing.assert_allclose(s[:, 7], abs(c), rtol=1e-12)
        np.testing.assert_allclose(
            s[:, 0:3] * (s[:, 7] / s[:, 6])[:, None],
            np.broadcast_to(MATS[MIRROR, M_KM : M_KM + 3], (len(s), 3)),
            rtol=1e-12,
        )
        assert bsdf.is_delta(MATS, MIRROR, c)
        e = _bsdf_eval_pairs(
            MATS,
            MIRROR,
            n,
            np.ascontiguousarray(np.broadcast_to(wf, w.shape)),
            np.ascontiguousarray(w),
        )
        assert np.all(e[:, [0, 1, 2, 4, 5]] == 0.0)  # no non-specular lobe to evaluate
    assert bsdf.is_delta(MATS, GLASS, 0.5) and not bsdf.is_delta(MATS, DIFFUSE, 0.5)
    assert not bsdf.is_delta(MATS, GLOSSY90, 0.5)


@pytest.mark.parametrize(
    "name,inside,theta,from_light", GLASS_CASES, ids=[c[0] for c in GLASS_CASES]
)
def test_glass_specular(name, inside, theta, from_light):
    n = unit([-0.4, 0.1, 0.9])
    wf = direction_at(n, theta, 60.0)
    if inside:
        wf = -wf  # w_fix points into the medium (below the outward normal)
    cos_fix = float(wf @ n)
    eta_fix, eta_gen = (GLASS_IOR, 1.0) if inside else (1.0, GLASS_IOR)
    R = fresnel_dielectric(cos_fix, GLASS_IOR)
    assert R == pytest.approx(_fresnel_reference(abs(cos_fix), eta_fix, eta_gen), rel=1e-10)
    s = _bsdf_sample_many(
        MATS, GLASS, n, wf, from_light, uniforms(GLASS_SAMPLES, 3, 700 + int(theta))
    )
    ev = s[:, 8].astype(np.int64)
    counts = np.bincount(ev, minlength=5)
    # event frequencies: reflect with probability R, refract with 1 - R, nothing else
    r = chi2_discrete(counts, [0.0, 0.0, 0.0, R, 1.0 - R], THRESHOLD, name=f"glass-events-{name}")
    r.assert_passed()
    refl, refr = s[ev == EVENT_REFLECT], s[ev == EVENT_REFRACT]
    # reflection: mirror direction, weight 1 (f |cos| / pdf = R / R)
    if len(refl):
        np.testing.assert_allclose(
            refl[:, 3:6], np.broadcast_to(2 * cos_fix * n - wf, (len(refl), 3)), atol=1e-12
        )
        np.testing.assert_allclose(refl[:, 6], R, rtol=1e-12)
        np.testing.assert_allclose(
            refl[:, 0:3] * (refl[:, 7] / refl[:, 6])[:, None], 1.0, rtol=1e-12
        )
    if R == 1.0:
        assert len(refr) == 0 and theta > math.degrees(math.asin(1.0 / GLASS_IOR))
        return
    assert len(refr) > 0
    w = refr[:, 3:6]
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-12)
    assert np.all((w @ n) * cos_fix < 0), "refraction must cross the surface"
    sin_fix = math.sqrt(max(0.0, 1.0 - cos_fix**2))
    sin_gen = np.linalg.norm(np.cross(w, n), axis=1)
    np.testing.assert_allclose(eta_gen * sin_gen, eta_fix * sin_fix, atol=1e-12)  # Snell
    tan_fix = wf - cos_fix * n
    tan_gen = w - (w @ n)[:, None] * n[None, :]
    np.testing.assert_allclose(
        tan_gen, np.broadcast_to(-(eta_fix / eta_gen) * tan_fix, tan_gen.shape), atol=1e-12
    )
    np.testing.assert_allclose(refr[:, 7], np.abs(w @ n), rtol=1e-12)
    np.testing.assert_allclose(refr[:, 6], 1.0 - R, rtol=1e-12)
    e = _bsdf_eval_pairs(
        MATS, GLASS, n, np.ascontiguousarray(np.broadcast_to(wf, w.shape)), np.ascontiguousarray(w)
    )
    assert np.all(e[:, [0, 1, 2, 4, 5]] == 0.0)  # glass has no non-specular lobe
    # radiance scaling: camera sub-paths carry radiance, (eta_fix / eta_gen)^2; light sub-paths
    # carry importance/flux, no scaling (Veach 1997, Sec. 5.2)
    scale = 1.0 if from_light else (eta_fix / eta_gen) ** 2
    np.testing.assert_allclose(refr[:, 0:3] * (refr[:, 7] / refr[:, 6])[:, None], scale, rtol=1e-12)
    # the refracted ray traced backwards is refracted into w_fix again
    back = _bsdf_sample_many(
        MATS, GLASS, n, np.ascontiguousarray(w[0]), from_light, np.array([[0.5, 0.5, 1.0 - 1e-12]])
    )
    assert back[0, 8] == EVENT_REFRACT
    np.testing.assert_allclose(back[0, 3:6], wf, atol=1e-12)
    assert fresnel_dielectric(float(w[0] @ n), GLASS_IOR) == pytest.approx(R, rel=1e-10)


# ---------------------------------------------------------------------------------------------
# Lights


@pytest.fixture(scope="module")
def ceiling():
    return load_scene("cbox-spheres-ceiling").arrays


@pytest.fixture(scope="module")
def sky():
    return load_scene("cbox-glossy-spheres-sky").arrays


@pytest.fixture(scope="module")
def sun():
    return load_scene("cbox-glossy-spheres-sun").arrays


@pytest.fixture(scope="module")
def point():
    return load_scene("cbox-spheres-point").arrays


def _triangle(row):
    p0, e1, e2 = row[L_P0 : L_P0 + 3], row[L_E1 : L_E1 + 3], row[L_E2 : L_E2 + 3]
    c = np.cross(e1, e2)
    return p0, e1, e2, c / np.linalg.norm(c), 0.5 * np.linalg.norm(c)


def _area_light_direct_pdf(row, p):
    """Solid-angle pdf at receiver p of uniform area sampling of the triangle, from geometry
    alone."""
    p0, e1, e2, normal, area = _triangle(row)

    def pdf(d):
        pvec = np.cross(d, e2)
        det = pvec @ e1
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tvec = p - p0
            b1 = (pvec @ tvec) * inv
            qvec = np.cross(tvec, e1)
            b2 = (d @ qvec) * inv
            t = (qvec @ e2) * inv
            cos_l = -(d @ normal)
            hit = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (t > 0) & (cos_l > sampling.EPS_COSINE)
            return np.where(hit, t * t / (area * cos_l), 0.0)

    return pdf


def _barycentrics(row, q):
    p0, e1, e2, normal, area = _triangle(row)
    A = np.stack([e1, e2], axis=1)  # 3 x 2
    b, *_ = np.linalg.lstsq(A, (q - p0).T, rcond=None)
    return b.T, (q - p0) @ normal


def _emit_uniforms_for_area_ray(row, q, d_out):
    """The uniforms (u1..u4) with which emit() produces the ray from q in direction d_out."""
    b, _ = _barycentrics(row, q)
    su = 1.0 - b[:, 0]
    u3, u4 = su * su, np.where(su > 0, b[:, 1] / np.where(su > 0, su, 1.0), 0.0)
    nrm = row[L_N : L_N + 3]
    s, t = sampling.frame(*nrm)
    lx, ly = d_out @ np.array(s), d_out @ np.array(t)
    u1 = np.minimum(lx * lx + ly * ly, 1.0)
    u2 = np.mod(np.arctan2(ly, lx) / (2 * math.pi), 1.0)
    return np.stack([u1, u2, u3, u4], axis=1)


def test_light_rows(ceiling):
    lights = ceiling.lights
    assert [int(t) for t in lights[:, L_TYPE]] == [L_AREA, L_AREA]
    for row in lights:
        p0, e1, e2, normal, area = _triangle(row)
        np.testing.assert_allclose(row[L_N : L_N + 3], normal, atol=1e-12)
        assert row[L_AREA_COL] == pytest.approx(area, rel=1e-12)
        assert normal[2] < 0  # the ceiling light faces down


def _light_patch(row, p):
    """A (z, phi) patch of directions around the triangle `row` seen from p."""
    p0, e1, e2, normal, area = _triangle(row)
    t = np.linspace(0.0, 1.0, 400)[:, None]
    outline = np.concatenate([p0 + t * e1, p0 + t * e2, p0 + e1 + t * (e2 - e1)]) - p
    return SphericalDomain.enclosing(outline / np.linalg.norm(outline, axis=1, keepdims=True))


GRAZING_RECEIVER = (1.2, 1.1, 0.9)


@pytest.mark.full
def test_power_rejects_solid_angle_for_area_sampling(ceiling):
    """Area sampling of the light checked against uniform solid-angle sampling of the same
    spherical triangle (a measure mix-up), seen from a grazing receiver."""
    lights = ceiling.lights
    row, p = lights[1], np.array(GRAZING_RECEIVER)
    domain = _light_patch(row, p)
    s = _illuminate_many(ceiling, 1, p, uniforms(200_000, 2, 890))
    inside = _area_light_direct_pdf(row, p)
    omega = integrate_pdf(lambda w: (inside(w) > 0).astype(np.float64), domain, (32, 32)).sum()
    r = chi2_test(
        s[:, 3:6],
        lambda w: (inside(w) > 0) / omega,
        domain,
        THRESHOLD,
        res=(32, 32),
        name="power-solid-angle",
    )
    r.assert_rejected()


@pytest.mark.parametrize(
    "l,receiver", [(0, (0.1, -0.2, -1.28)), (1, GRAZING_RECEIVER)], ids=["floor", "grazing"]
)
def test_area_illuminate_chi2(ceiling, l, receiver):
    lights = ceiling.lights
    row, p = lights[l], np.array(receiver, np.float64)
    p0, e1, e2, normal, area = _triangle(row)
    domain = _light_patch(row, p)
    s = _illuminate_many(ceiling, l, p, uniforms(LIGHT_SAMPLES, 2, 800 + l))
    ok = s[:, 7] > 0
    assert ok.mean() > 0.9999
    d, dist = s[ok, 3:6], s[ok, 6]
    oracle = _area_light_direct_pdf(row, p)
    r = chi2_test(
        d, oracle, domain, THRESHOLD, n_total=len(s), res=(32, 32), name=f"illuminate-area-{l}"
    )
    r.assert_passed()
    # the reported pdfs and cosine, from the sampled point's geometry (on a subset, for speed)
    sub = np.flatnonzero(ok)[:100_000]
    s, d, dist, ok = s[sub], d[:100_000], dist[:100_000], np.ones(len(sub), bool)
    q = p + dist[:, None] * d
    b, off = _barycentrics(row, q)
    np.testing.assert_allclose(off, 0.0, atol=1e-12)
    assert np.all(b > -1e-12) and np.all(b.sum(axis=1) < 1 + 1e-12)
    cos_l = -(d @ normal)
    np.testing.assert_allclose(s[ok, 9], cos_l, rtol=1e-12)
    np.testing.assert_allclose(s[ok, 7], dist**2 / (area * cos_l), rtol=1e-10)
    np.testing.assert_allclose(s[ok, 8], cos_l / (math.pi * area), rtol=1e-10)
    np.testing.assert_allclose(s[ok, 0:3], np.broadcast_to(row[L_E : L_E + 3], (ok.sum(), 3)))
    # radiance() seen along the same ray reports the same pdfs
    rad = _radiance_many(ceiling, l, np.ascontiguousarray(d))
    np.testing.assert_allclose(rad[:, 0:3], s[ok, 0:3])
    np.testing.assert_allclose(rad[:, 3] * dist**2 / cos_l, s[ok, 7], rtol=1e-10)
    np.testing.assert_allclose(rad[:, 4], s[ok, 8], rtol=1e-12)
    # emit() producing the same ray (from q towards the receiver) reports the same emissionPdfW
    keep = cos_l > 1e-3
    U = _emit_uniforms_for_area_ray(row, q[keep], -d[keep])
    e = _emit_many(ceiling, l, np.ascontiguousarray(U))
    np.testing.assert_allclose(e[:, 3:6], q[keep], atol=1e-9)
    np.testing.assert_allclose(e[:, 6:9], -d[keep], atol=1e-7)
    np.testing.assert_allclose(e[:, 9], s[ok, 8][keep], rtol=1e-6)
    np.testing.assert_allclose(e[:, 10], 1.0 / area, rtol=1e-12)


def test_area_light_is_one_sided(ceiling):
    s = _illuminate_many(ceiling, 0, np.array([0.0, 0.0, 1.27]), uniforms(10_000, 2, 810))
    assert np.all(s[:, 0:3] == 0) and np.all(s[:, 7:10] == 0)
    up = _warp_samples(W_COSINE, uniforms(1000, 2, 811), 0.0, np.array([0.0, 0.0, 1.0]))
    assert np.all(_radiance_many(ceiling, 0, -up) == 0)  # camera rays going down hit its back
    assert np.all(_radiance_many(ceiling, 0, up)[:, 3] > 0)  # and going up its front


def test_area_emit_direction_chi2(ceiling):
    lights = ceiling.lights
    l = 0
    row = lights[l]
    p0, e1, e2, normal, area = _triangle(row)
    s = _emit_many(ceiling, l, uniforms(LIGHT_SAMPLES, 4, 820))
    d = s[:, 6:9]
    cos_out = d @ normal
    assert np.all(cos_out > 0)
    np.testing.assert_allclose(s[:, 11], cos_out, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(s[:, 10], 1.0 / area, rtol=1e-12)
    np.testing.assert_allclose(s[:, 9], s[:, 10] * cos_out / math.pi, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(
        s[:, 0:3], row[L_E : L_E + 3][None, :] * cos_out[:, None], rtol=1e-9, atol=1e-15
    )

    def pdf(
        w,
    ):  # direction pdf = emissionPdfW / (1/area), from radiance() of the reverse camera ray
        rad = _radiance_many(ceiling, l, np.ascontiguousarray(-w))
        return np.where(rad[:, 3] > 0, rad[:, 4] / np.where(rad[:, 3] > 0, rad[:, 3], 1.0), 0.0)

    chi2_test(
        d,
        pdf,
        SphericalDomain(frame_from_axis(normal)),
        THRESHOLD,
        res=(32, 64),
        name="emit-area-direction",
    ).assert_passed()


def test_area_emit_position_chi2(ceiling):
    lights = ceiling.lights
    l = 1
    row = lights[l]
    s = _emit_many(ceiling, l, uniforms(LIGHT_SAMPLES, 4, 830))
    b, off = _barycentrics(row, s[:, 3:6])
    np.testing.assert_allclose(off, 0.0, atol=1e-12)
    chi2_test(
        b, _triangle_pdf, TriangleDomain(), THRESHOLD, res=(32, 32), name="emit-area-position"
    ).assert_passed()


def _duff_frame(d):
    sign = np.where(d[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + d[:, 2])
    b = d[:, 0] * d[:, 1] * a
    s = np.stack([1.0 + sign * d[:, 0] ** 2 * a, sign * b, -sign * d[:, 0]], axis=1)
    t = np.stack([b, sign + d[:, 1] ** 2 * a, -d[:, 1]], axis=1)
    return s, t


def _check_bounding_disc(s, bounds, name):
    """Origins of infinite-light rays lie uniformly on the disc of the bounding sphere facing d."""
    c, R = bounds[:3], bounds[3]
    o, d = s[:, 3:6], s[:, 6:9]
    v = (o - c) / R
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", v, d), -1.0, atol=1e-9
    )  # on the tangent plane at c - R d
    v = v + d
    sx, tx = _duff_frame(d)
    xy = np.stack([np.einsum("ij,ij->i", v, sx), np.einsum("ij,ij->i", v, tx)], axis=1)
    assert np.all(np.hypot(xy[:, 0], xy[:, 1]) <= 1.0 + 1e-9)
    np.testing.assert_allclose(
        s[:, 9] / s[:, 10], 1.0 / (math.pi * R * R), rtol=1e-12
    )  # position pdf
    chi2_test(
        xy * R,
        lambda q: np.full(len(q), 1.0 / (math.pi * R * R)),
        DiscDomain(R),
        THRESHOLD,
        res=(32, 64),
        name=name,
    ).assert_passed()


def test_background_illuminate_chi2(sky):
    lights, bounds = sky.lights, sky.bounds
    l = int(sky.background[0])
    assert int(lights[l, L_TYPE]) == L_BACKGROUND
    p = np.array([0.2, -0.3, 0.1])
    s = _illuminate_many(sky, l, p, uniforms(LIGHT_SAMPLES, 2, 840))
    d = s[:, 3:6]
    assert np.all(s[:, 6] >= lk.INFINITY)
    rad = _radiance_many(sky, l, np.ascontiguousarray(d))
    np.testing.assert_allclose(s[:, 7], rad[:, 3], rtol=1e-12)
    np.testing.assert_allclose(s[:, 8], rad[:, 4], rtol=1e-12)
    np.testing.assert_allclose(s[:, 0:3], rad[:, 0:3])
    R = bounds[3]
    np.testing.assert_allclose(s[:, 8], 1.0 / (4 * math.pi) / (math.pi * R * R), rtol=1e-12)

    def pdf(w):
        return _radiance_many(sky, l, np.ascontiguousarray(w))[:, 3]

    chi2_test(
        d,
        pdf,
        SphericalDomain(frame_from_axis([0.3, 0.4, -0.2])),
        THRESHOLD,
        res=(32, 64),
        name="illuminate-background",
    ).assert_passed()
    # emit() producing the reverse ray reports the same emissionPdfW
    dz = -d[:1000]
    U = np.stack(
        [
            (1.0 - dz[:, 2]) / 2,
            np.mod(np.arctan2(dz[:, 1], dz[:, 0]) / (2 * math.pi), 1.0),
            np.full(1000, 0.3),
            np.full(1000, 0.6),
        ],
        axis=1,
    )
    e = _emit_many(sky, l, U)
    np.testing.assert_allclose(e[:, 6:9], dz, atol=1e-9)
    np.testing.assert_allclose(e[:, 9], s[:1000, 8], rtol=1e-12)
    np.testing.assert_allclose(e[:, 10], s[:1000, 7], rtol=1e-12)


def test_background_emit_direction_chi2(sky):
    l = int(sky.background[0])
    s = _emit_many(sky, l, uniforms(LIGHT_SAMPLES, 4, 850))
    d = s[:, 6:9]
    rad = _radiance_many(sky, l, np.ascontiguousarray(-d))
    np.testing.assert_allclose(
        s[:, 10], rad[:, 3], rtol=1e-12
    )  # directPdfA: illuminate's pdf for -d
    np.testing.assert_allclose(s[:, 9], rad[:, 4], rtol=1e-12)
    chi2_test(
        d,
        lambda w: _radiance_many(sky, l, np.ascontiguousarray(-w))[:, 3],
        SphericalDomain(),
        THRESHOLD,
        res=(32, 64),
        name="emit-background-direction",
    ).assert_passed()


def test_background_emit_position_chi2(sky):
    bounds = sky.bounds
    l = int(sky.background[0])
    s = _emit_many(sky, l, uniforms(LIGHT_SAMPLES, 4, 860))
    _check_bounding_disc(s, bounds, "emit-background-position")


def test_point_light(point):
    lights = point.lights
    l = 0
    assert int(lights[l, L_TYPE]) == L_POINT
    pos = lights[l, L_POS : L_POS + 3]
    s = _emit_many(point, l, uniforms(LIGHT_SAMPLES, 4, 870))
    np.testing.assert_array_equal(s[:, 3:6], np.broadcast_to(pos, (len(s), 3)))
    np.testing.assert_allclose(s[:, 9], 1.0 / (4 * math.pi), rtol=1e-12)
    np.testing.assert_allclose(s[:, 0:3], np.broadcast_to(lights[l, L_E : L_E + 3], (len(s), 3)))
    chi2_test(
        s[:, 6:9],
        lambda w: np.full(len(w), 1.0 / (4 * math.pi)),
        SphericalDomain(frame_from_axis([1, 2, 3])),
        THRESHOLD,
        res=(32, 64),
        name="emit-point-direction",
    ).assert_passed()
    # illuminate: the one direction to the light, SmallVCM's delta-light pdf conventions
    p = np.array([0.3, 0.2, -1.0])
    r = _illuminate_many(point, l, p, uniforms(10, 2, 871))
    dist = np.linalg.norm(pos - p)
    np.testing.assert_allclose(r[:, 3:6], np.broadcast_to((pos - p) / dist, (10, 3)), atol=1e-12)
    np.testing.assert_allclose(r[:, 6], dist, rtol=1e-12)
    np.testing.assert_allclose(r[:, 7], dist**2, rtol=1e-12)
    np.testing.assert_allclose(r[:, 8], 1.0 / (4 * math.pi), rtol=1e-12)
    assert lk.is_delta_light(lights, l)
    np.testing.assert_array_equal(_radiance_many(point, l, np.ascontiguousarray(r[:, 3:6])), 0.0)
    # emit() producing the reverse ray reports the same emissionPdfW
    back = -r[:1, 3:6]
    U = np.array(
        [
            [
                (1.0 - back[0, 2]) / 2,
                math.atan2(back[0, 1], back[0, 0]) / (2 * math.pi) % 1.0,
                0.5,
                0.5,
            ]
        ]
    )
    e = _emit_many(point, l, U)
    np.testing.assert_allclose(e[0, 6:9], back[0], atol=1e-9)
    assert e[0, 9] == pytest.approx(r[0, 8], rel=1e-12)


def test_directional_light(sun):
    lights, bounds = sun.lights, sun.bounds
    l = [i for i in range(len(lights)) if int(lights[i, L_TYPE]) == L_DIRECTIONAL][0]
    travel = lights[l, L_DIR : L_DIR + 3]
    np.testing.assert_allclose(travel, unit([-1.0, 1.5, -1.0]), atol=1e-12)
    s = _emit_many(sun, l, uniforms(LIGHT_SAMPLES, 4, 880))
    np.testing.assert_allclose(s[:, 6:9], np.broadcast_to(travel, (len(s), 3)), atol=0)
    np.testing.assert_allclose(s[:, 10], 1.0)
    _check_bounding_disc(s, bounds, "emit-directional-position")
    r = _illuminate_many(sun, l, np.array([0.1, 0.2, 0.3]), uniforms(10, 2, 881))
    np.testing.assert_allclose(r[:, 3:6], np.broadcast_to(-travel, (10, 3)), atol=0)
    np.testing.assert_allclose(r[:, 7], 1.0)
    np.testing.assert_allclose(
        r[:, 8], s[:10, 9], rtol=1e-12
    )  # emissionPdfW: the same for every ray
    assert lk.is_delta_light(lights, l) and not lk.is_finite_light(lights, l)
