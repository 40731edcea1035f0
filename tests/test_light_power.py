"""Every light type against closed forms: irradiance at a point and the flux it emits.

Two independent routes per light, both against the scene file's numbers:
- `illuminate` (next-event estimation): E(p) = E[L cos(n_p, d) / pdf_w] over its samples,
  against E = I cos / d^2 (point), E cos (directional), pi L (constant background over a
  hemisphere) and Lambert's polygon formula E = L / 2 sum_i gamma_i <n_p, m_i> (area;
  gamma_i the angle subtended by edge i, m_i the unit normal of the plane through p and
  that edge; Arvo 1995, eq. 4).
- `emit` (light sub-paths): the particles' weights rgb / pdf_e crossing a probe disc of
  area a estimate its mean irradiance, against the exact flux through the disc (point
  light, on its axis: I 2 pi (1 - h / sqrt(h^2 + rho^2))), E cos (directional) and pi L
  (background).
Monte Carlo checks accept |estimate - truth| < 5 standard errors; each test asserts that
the error it rejects with >= 95 % probability, (5 + 1.645) standard errors, is below 3 %
of the truth, so a 10 % error in any light's emission (the class of bug they target) fails them.
"""

import math

import numpy as np
import pytest
from test_sampling import _emit_many, _illuminate_many, _radiance_many, uniforms, unit

from vmlab.layout import (
    L_AREA,
    L_BACKGROUND,
    L_DIRECTIONAL,
    L_E,
    L_E1,
    L_E2,
    L_P0,
    L_POINT,
    L_POS,
    L_TYPE,
)
from vmlab.scene import load_scene

K_ACCEPT, Z_POWER, POWER = 5.0, 1.645, 0.03


def check_mc(values, truth):
    """values: (n, 3) per-sample estimates of a (3,) truth."""
    mean = values.mean(axis=0)
    se = values.std(axis=0, ddof=1) / math.sqrt(len(values))
    pos = truth > 0
    assert np.all((K_ACCEPT + Z_POWER) * se[pos] < POWER * truth[pos]), (
        se,
        truth,
    )  # the stated power
    assert np.all(np.abs(mean - truth) < K_ACCEPT * se + 1e-12 * np.abs(truth) + 1e-300), (
        mean,
        truth,
        se,
    )


def light_of(name, kind):
    sc = load_scene(name).arrays
    l = [i for i in range(len(sc.lights)) if int(sc.lights[i, L_TYPE]) == kind][0]
    return sc, l


def polygon_irradiance(corners, p, n):
    """Irradiance at p (normal n) from a uniform unit-radiance polygon (Lambert; Arvo 1995,
    eq. 4)."""
    v = [unit(c - p) for c in corners]
    total = 0.0
    for i in range(len(v)):
        a, b = v[i], v[(i + 1) % len(v)]
        c = np.cross(a, b)
        total += math.acos(np.clip(a @ b, -1, 1)) * (c / np.linalg.norm(c)) @ n
    return abs(total) / 2.0


def illuminate_irradiance(sc, l, p, n, count, seed):
    s = _illuminate_many(sc, l, np.asarray(p, np.float64), uniforms(count, 2, seed))
    ok = s[:, 7] > 0
    cos = np.maximum(0.0, s[:, 3:6] @ n)
    return np.where(ok[:, None], s[:, 0:3] * (cos / np.where(ok, s[:, 7], 1.0))[:, None], 0.0)


def test_point_light_irradiance():
    sc, l = light_of("cbox-spheres-point", L_POINT)
    I, pos = sc.lights[l, L_E : L_E + 3], sc.lights[l, L_POS : L_POS + 3]
    assert np.allclose(I, 5.570423008216337)  # the scene file's intensity
    p, n = np.array([0.3, 0.2, -1.28]), np.array([0.0, 0.0, 1.0])
    d = pos - p
    truth = I * (unit(d) @ n) / (d @ d)
    np.testing.assert_allclose(
        illuminate_irradiance(sc, l, p, n, 10, 1), np.broadcast_to(truth, (10, 3)), rtol=1e-12
    )


def test_directional_light_irradiance():
    sc, l = light_of("cbox-glossy-spheres-sun", L_DIRECTIONAL)
    E = sc.lights[l, L_E : L_E + 3]
    assert np.allclose(E, [10.0, 4.0, 0.0])
    travel = unit([-1.0, 1.5, -1.0])
    for n in (np.array([0.0, 0.0, 1.0]), unit([0.3, -0.8, 0.5])):
        truth = E * max(0.0, -travel @ n)
        np.testing.assert_allclose(
            illuminate_irradiance(sc, l, [0.1, 0.2, 0.3], n, 10, 2),
            np.broadcast_to(truth, (10, 3)),
            rtol=1e-12,
        )


def test_background_irradiance_is_pi_L():
    sc, l = light_of("cbox-glossy-spheres-sky", L_BACKGROUND)
    L = sc.lights[l, L_E : L_E + 3]
    assert np.allclose(L, [0.5294117647058824, 0.807843137254902, 0.9803921568627451])
    check_mc(
        illuminate_irradiance(sc, l, [0.2, -0.1, 0.0], unit([0.2, 0.3, 0.9]), 400_000, 3),
        math.pi * L,
    )
    # and a camera ray that escapes sees L
    D = np.ascontiguousarray(uniforms(100, 3, 4) - 0.5)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    np.testing.assert_allclose(_radiance_many(sc, l, D)[:, 0:3], np.broadcast_to(L, (100, 3)))


@pytest.mark.parametrize(
    "p, n",
    [
        ((0.1, -0.2, -1.28), (0, 0, 1)),
        ((1.2, 1.1, 0.9), (-1, 0, 0)),
        ((-0.3, 0.4, 0.2), (0.3, -0.2, 0.93)),
    ],
    ids=["floor", "grazing", "tilted"],
)
def test_area_light_irradiance(p, n):
    sc, _ = light_of("cbox-empty-ceiling", L_AREA)
    p, n = np.array(p, np.float64), unit(n)
    rows = [i for i in range(len(sc.lights)) if int(sc.lights[i, L_TYPE]) == L_AREA]
    assert len(rows) == 2
    for l in rows:
        row = sc.lights[l]
        corners = [
            row[L_P0 : L_P0 + 3],
            row[L_P0 : L_P0 + 3] + row[L_E1 : L_E1 + 3],
            row[L_P0 : L_P0 + 3] + row[L_E2 : L_E2 + 3],
        ]
        truth = row[L_E : L_E + 3] * polygon_irradiance(corners, p, n)
        check_mc(illuminate_irradiance(sc, l, p, n, 400_000, 10 + l), truth)


def disc_irradiance(sc, l, centre, n, rho, count, seed):
    """Per-particle estimates of the mean irradiance on the front (n) side of a disc."""
    s = _emit_many(sc, l, uniforms(count, 4, seed))
    o, d = s[:, 3:6], s[:, 6:9]
    dn = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((centre - o) @ n) / dn
    q = o + t[:, None] * d
    hit = (dn < 0) & (t > 0) & (np.linalg.norm(q - centre, axis=1) < rho)
    w = s[:, 0:3] / s[:, 9:10]
    return np.where(hit[:, None], w, 0.0) / (math.pi * rho * rho)


def test_point_light_emits_its_flux():
    sc, l = light_of("cbox-spheres-point", L_POINT)
    I, pos = sc.lights[l, L_E : L_E + 3], sc.lights[l, L_POS : L_POS + 3]
    h, rho = 1.5, 1.0
    n = unit([0.2, 0.1, 1.0])
    truth = I * 2 * math.pi * (1 - h / math.hypot(h, rho)) / (math.pi * rho * rho)
    check_mc(disc_irradiance(sc, l, pos - h * n, n, rho, 1_000_000, 20), truth)


def test_directional_light_emits_its_irradiance():
    sc, l = light_of("cbox-glossy-spheres-sun", L_DIRECTIONAL)
    E = sc.lights[l, L_E : L_E + 3]
    travel = unit([-1.0, 1.5, -1.0])
    n = unit(-travel + np.array([0.3, 0.0, 0.2]))
    check_mc(
        disc_irradiance(sc, l, sc.bounds[:3] + 0.1, n, 0.5 * sc.bounds[3], 400_000, 21),
        E * (-travel @ n),
    )


def test_background_emits_pi_L():
    sc, l = light_of("cbox-glossy-spheres-sky", L_BACKGROUND)
    L = sc.lights[l, L_E : L_E + 3]
    check_mc(
        disc_irradiance(
            sc, l, sc.bounds[:3], unit([0.4, -0.2, 0.9]), 0.5 * sc.bounds[3], 1_000_000, 22
        ),
        math.pi * L,
    )
