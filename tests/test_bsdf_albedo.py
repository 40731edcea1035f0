"""Every BSDF lobe against an independent formula, never against `sample` (which shares its errors).

The directional albedo rho(w_fix) = int f(w_fix, w) |cos(n, w)| dw is integrated by
deterministic Gauss-Legendre quadrature in the cosine to the lobe's axis times a uniform
rule in azimuth, through `evaluate` only. Closed forms:
- Lambert: rho = kd for every incidence.
- Normalised Phong, f = ks (e + 2) / (2 pi) cos^e(r, w) (Lafortune and Willems 1994): at
  normal incidence r = n and rho = ks (e + 2) / (2 pi) * 2 pi / (e + 2) = ks (the integrand
  is a polynomial in cos, so the quadrature is exact up to the EPS_PHONG cut-off).
- Away from normal incidence an unclipped lobe gives ks cos(theta_i) (a sharp one, e = 90,
  up to 60 deg); the horizon clips the rest: rho <= ks + kd <= 1 for every incidence.
- Specular lobes (mirror, glass): the expected weight f |cos| / pdf over the lobe choice is
  R km + (1 - R) (eta^2 on camera paths), with R the unpolarised Fresnel reflectance
  computed here from the s- and p-amplitudes (Born and Wolf).
The checks are deterministic: a lobe off by 1 % (far less than the 10 % errors they are meant
to catch) fails them.
"""

import math

import numpy as np
import pytest
from chi2 import frame_from_axis
from test_sampling import _bsdf_eval_pairs, _bsdf_sample_many, direction_at, material_row, unit

from vmlab.layout import EVENT_REFLECT, EVENT_REFRACT

N = unit([0.2, -0.4, 0.9])


def albedo(mats, m, n, wf, axis, n_cos=200, n_phi=256):
    """rho(w_fix) by quadrature over the sphere about `axis` (cos in [-1, 1] split at 0)."""
    x, w = np.polynomial.legendre.leggauss(n_cos)
    # two panels, [-1, 0] and [0, 1]: a lobe about the axis is smooth in each
    c = np.concatenate([(x - 1) / 2, (x + 1) / 2])
    wc = np.concatenate([w, w]) / 2
    phi = (np.arange(n_phi) + 0.5) * 2 * math.pi / n_phi
    s, t, a = frame_from_axis(axis)
    sin = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    d = (
        c[:, None, None] * a
        + sin[:, None, None] * (np.cos(phi)[None, :, None] * s + np.sin(phi)[None, :, None] * t)
    ).reshape(-1, 3)
    wq = (wc[:, None] * np.full(n_phi, 2 * math.pi / n_phi)[None, :]).reshape(-1)
    wfs = np.ascontiguousarray(np.broadcast_to(wf, d.shape))
    e = _bsdf_eval_pairs(mats, m, n, wfs, np.ascontiguousarray(d))
    return (e[:, 0:3] * e[:, 3:4] * wq[:, None]).sum(axis=0)


def mirror_of(wf, n):
    return 2 * (wf @ n) * n - wf


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 85.0])
def test_lambert_albedo_is_kd(theta):
    mats = np.array([material_row(kd=[0.8, 0.5, 0.2])])
    wf = direction_at(N, theta, 40.0)
    np.testing.assert_allclose(albedo(mats, 0, N, wf, N), [0.8, 0.5, 0.2], rtol=1e-6)


@pytest.mark.parametrize("exponent", [1.0, 5.0, 20.0, 90.0, 500.0])
def test_phong_albedo_at_normal_incidence_is_ks(exponent):
    mats = np.array([material_row(ks=[0.9, 0.6, 0.3], exponent=exponent)])
    rho = albedo(mats, 0, N, N, N)
    np.testing.assert_allclose(rho, [0.9, 0.6, 0.3], rtol=1e-6)


def test_mixed_albedo_at_normal_incidence_is_kd_plus_ks():
    mats = np.array([material_row(kd=0.3, ks=0.6, exponent=30.0)])
    np.testing.assert_allclose(albedo(mats, 0, N, N, N), 0.9, rtol=1e-6)


@pytest.mark.full
@pytest.mark.parametrize("exponent", [1.0, 5.0, 90.0])
def test_phong_albedo_is_bounded_and_falls_towards_grazing(exponent):
    """A white lobe (ks = 1): rho <= 1 and it falls with the incidence angle. Unclipped, the
    lobe integrates to exactly cos(theta_i): about r, cos(n, w) = cos a cos theta_r + sin a (...)
    cos phi, whose second term vanishes over phi; a sharp lobe is clipped only by
    cos^e(90 deg - theta), negligible for e = 90 up to 60 deg."""
    mats = np.array([material_row(ks=1.0, exponent=exponent)])
    rhos = []
    for theta in (0.0, 20.0, 45.0, 60.0, 75.0, 88.0):
        wf = direction_at(N, theta, 110.0)
        rhos.append(albedo(mats, 0, N, wf, mirror_of(wf, N), n_cos=300, n_phi=512)[0])
    rhos = np.array(rhos)
    assert np.all(rhos <= 1.0 + 1e-4), rhos
    assert np.all(np.diff(rhos) < 1e-4), rhos
    assert rhos[0] == pytest.approx(1.0, rel=1e-6)
    if exponent >= 90.0:
        np.testing.assert_allclose(rhos[:4], np.cos(np.radians([0.0, 20.0, 45.0, 60.0])), rtol=1e-5)


def test_mixed_white_material_never_exceeds_one():
    mats = np.array([material_row(kd=0.4, ks=0.6, exponent=10.0)])
    for theta in (0.0, 35.0, 70.0, 89.0):
        wf = direction_at(N, theta, 250.0)
        rho = albedo(mats, 0, N, wf, mirror_of(wf, N), n_cos=300, n_phi=512)
        assert np.all(rho <= 1.0 + 1e-4), (theta, rho)
        assert np.all(rho >= 0.4 - 1e-4), (theta, rho)  # the diffuse part alone gives 0.4


def _fresnel_amplitudes(cos_i, n1, n2):
    """Unpolarised reflectance from the s- and p-amplitude coefficients; 1 beyond the critical
    angle."""
    sin_t = n1 / n2 * math.sqrt(max(0.0, 1.0 - cos_i * cos_i))
    if sin_t >= 1.0:
        return 1.0
    cos_t = math.sqrt(1.0 - sin_t * sin_t)
    rs = (n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)
    rp = (n2 * cos_i - n1 * cos_t) / (n2 * cos_i + n1 * cos_t)
    return 0.5 * (rs * rs + rp * rp)


def _specular_expected_weight(mats, m, n, wf, from_light):
    """E[f |cos| / pdf] over the lobe choice u3 (Gauss-Legendre is exact: the weight is piecewise
    constant)."""
    u3 = (np.arange(20_000) + 0.5) / 20_000
    U = np.stack([np.full_like(u3, 0.3), np.full_like(u3, 0.7), u3], axis=1)
    s = _bsdf_sample_many(mats, m, n, wf, from_light, U)
    ok = np.isin(s[:, 8], [EVENT_REFLECT, EVENT_REFRACT])
    w = np.where(ok[:, None], s[:, 0:3] * (s[:, 7] / np.where(ok, s[:, 6], 1.0))[:, None], 0.0)
    return w.mean(axis=0)


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 80.0])
def test_mirror_reflects_km(theta):
    mats = np.array([material_row(km=[0.9, 0.7, 0.5])])
    wf = direction_at(N, theta, 10.0)
    np.testing.assert_allclose(
        _specular_expected_weight(mats, 0, N, wf, False), [0.9, 0.7, 0.5], rtol=1e-9
    )


@pytest.mark.parametrize(
    "inside, theta",
    [(False, 0.0), (False, 50.0), (False, 85.0), (True, 0.0), (True, 30.0), (True, 50.0)],
)
@pytest.mark.parametrize("from_light", [False, True])
def test_glass_conserves_energy(inside, theta, from_light):
    """Reflection R and transmission 1 - R, radiance scaled by (eta_fix / eta_gen)^2 on camera
    paths only (Veach 1997, Sec. 5.2); inside at 50 deg the light is totally reflected."""
    ior = 1.5
    mats = np.array([material_row(km=1.0, ior=ior)])
    wf = direction_at(N, theta, 70.0) * (-1.0 if inside else 1.0)
    n1, n2 = (ior, 1.0) if inside else (1.0, ior)
    R = _fresnel_amplitudes(math.cos(math.radians(theta)), n1, n2)
    eta2 = 1.0 if from_light else (n1 / n2) ** 2
    if inside and theta == 0.0:
        assert R == pytest.approx(((ior - 1) / (ior + 1)) ** 2, rel=1e-12)
    got = _specular_expected_weight(mats, 0, N, wf, from_light)
    np.testing.assert_allclose(
        got, R + (1 - R) * eta2, rtol=2e-4
    )  # lobe choice resolved to 1 / 20000
