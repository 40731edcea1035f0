"""Lights: direct-illumination sampling, emission sampling, and radiance when hit, with pdfs.

Conventions follow SmallVCM's AbstractLight and the VCM technical report
(Georgiev et al. 2012, Sec. 5.1):
- `illuminate` samples a point on the light as seen from a receiver: it returns the
  solid-angle pdf at the receiver (directPdfW), the pdf with which `emit` would have
  produced the same ray (emissionPdfW), and the cosine at the light.
- `emit` samples a light sub-path's first ray: emissionPdfW is the product of the
  position (area) and direction (solid angle) pdfs; directPdfA is the area pdf with
  which `illuminate` picks the same point.
- `radiance` is what a camera ray that hits (or escapes to) the light sees, with the
  pdfs the other two techniques would have used.
Infinite lights (directional, background) sample positions on the disc of the scene's
bounding sphere and report their "area" pdfs in solid angle (tech. rep. Sec. 5.1).
Selection pdfs are applied by the caller.
"""
import math

import numba as nb

from ..scene.scene import L_AREA, L_AREA_COL, L_BACKGROUND, L_DIRECTIONAL, L_E, L_E1, L_E2, L_N, L_P, L_POINT, L_TYPE
from .sampling import (EPS_COSINE, INV_PI, UNIFORM_SPHERE_PDF, concentric_disc, cosine_hemisphere, frame,
                       to_world, uniform_sphere, uniform_triangle)

INFINITY = 1e30


@nb.njit(cache=True)
def is_delta_light(lights, l):
    t = int(lights[l, L_TYPE])
    return t == L_POINT or t == L_DIRECTIONAL


@nb.njit(cache=True)
def is_finite_light(lights, l):
    t = int(lights[l, L_TYPE])
    return t == L_AREA or t == L_POINT


@nb.njit(cache=True)
def pick_light(light_cdf, u):
    """Index of the light whose cdf interval holds u (lights chosen proportionally to power)."""
    n = light_cdf.shape[0]
    lo, hi = 0, n - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if u < light_cdf[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@nb.njit(cache=True)
def illuminate(lights, bounds, l, px, py, pz, u1, u2):
    """(r, g, b, dx, dy, dz, distance, directPdfW, emissionPdfW, cosAtLight); r = g = b = 0 if none."""
    t = int(lights[l, L_TYPE])
    er, eg, eb = lights[l, L_E], lights[l, L_E + 1], lights[l, L_E + 2]
    inv_r2 = 1.0 / (bounds[3] * bounds[3])
    if t == L_AREA:
        b1, b2 = uniform_triangle(u1, u2)
        qx = lights[l, L_P] + b1 * lights[l, L_E1] + b2 * lights[l, L_E2]
        qy = lights[l, L_P + 1] + b1 * lights[l, L_E1 + 1] + b2 * lights[l, L_E2 + 1]
        qz = lights[l, L_P + 2] + b1 * lights[l, L_E1 + 2] + b2 * lights[l, L_E2 + 2]
        dx, dy, dz = qx - px, qy - py, qz - pz
        d2 = dx * dx + dy * dy + dz * dz
        d = math.sqrt(d2)
        dx, dy, dz = dx / d, dy / d, dz / d
        cos_l = -(lights[l, L_N] * dx + lights[l, L_N + 1] * dy + lights[l, L_N + 2] * dz)
        if cos_l < EPS_COSINE:
            return 0.0, 0.0, 0.0, dx, dy, dz, d, 0.0, 0.0, 0.0
        inv_area = 1.0 / lights[l, L_AREA_COL]
        return er, eg, eb, dx, dy, dz, d, inv_area * d2 / cos_l, inv_area * cos_l * INV_PI, cos_l
    if t == L_POINT:
        dx, dy, dz = lights[l, L_P] - px, lights[l, L_P + 1] - py, lights[l, L_P + 2] - pz
        d2 = dx * dx + dy * dy + dz * dz
        d = math.sqrt(d2)
        return er, eg, eb, dx / d, dy / d, dz / d, d, d2, UNIFORM_SPHERE_PDF, 1.0
    if t == L_DIRECTIONAL:
        return (er, eg, eb, -lights[l, L_E1], -lights[l, L_E1 + 1], -lights[l, L_E1 + 2], INFINITY, 1.0,
                INV_PI * inv_r2, 1.0)
    # background: uniform directions over the sphere
    dx, dy, dz = uniform_sphere(u1, u2)
    return er, eg, eb, dx, dy, dz, INFINITY, UNIFORM_SPHERE_PDF, UNIFORM_SPHERE_PDF * INV_PI * inv_r2, 1.0


@nb.njit(cache=True)
def emit(lights, bounds, l, u1, u2, u3, u4):
    """(r, g, b, ox, oy, oz, dx, dy, dz, emissionPdfW, directPdfA, cosAtLight).

    The returned colour is the emitted radiance (area, background), intensity (point)
    or irradiance (directional) times the cosine at the light (area lights only)."""
    t = int(lights[l, L_TYPE])
    er, eg, eb = lights[l, L_E], lights[l, L_E + 1], lights[l, L_E + 2]
    cx, cy, cz, R = bounds[0], bounds[1], bounds[2], bounds[3]
    if t == L_AREA:
        b1, b2 = uniform_triangle(u3, u4)
        ox = lights[l, L_P] + b1 * lights[l, L_E1] + b2 * lights[l, L_E2]
        oy = lights[l, L_P + 1] + b1 * lights[l, L_E1 + 1] + b2 * lights[l, L_E2 + 1]
        oz = lights[l, L_P + 2] + b1 * lights[l, L_E1 + 2] + b2 * lights[l, L_E2 + 2]
        lx, ly, lz = cosine_hemisphere(u1, u2)
        lz = max(lz, EPS_COSINE)
        dx, dy, dz = to_world(lx, ly, lz, lights[l, L_N], lights[l, L_N + 1], lights[l, L_N + 2])
        inv_area = 1.0 / lights[l, L_AREA_COL]
        return er * lz, eg * lz, eb * lz, ox, oy, oz, dx, dy, dz, lz * INV_PI * inv_area, inv_area, lz
    if t == L_POINT:
        dx, dy, dz = uniform_sphere(u1, u2)
        return (er, eg, eb, lights[l, L_P], lights[l, L_P + 1], lights[l, L_P + 2], dx, dy, dz,
                UNIFORM_SPHERE_PDF, 1.0, 1.0)
    if t == L_DIRECTIONAL:
        dx, dy, dz = lights[l, L_E1], lights[l, L_E1 + 1], lights[l, L_E1 + 2]
        pdf_w = 1.0
    else:
        dx, dy, dz = uniform_sphere(u1, u2)
        pdf_w = UNIFORM_SPHERE_PDF
    # start on the disc of the bounding sphere facing the direction of travel
    s, tt = frame(dx, dy, dz)
    a, b = concentric_disc(u3, u4)
    ox = cx + R * (-dx + a * s[0] + b * tt[0])
    oy = cy + R * (-dy + a * s[1] + b * tt[1])
    oz = cz + R * (-dz + a * s[2] + b * tt[2])
    pos_pdf = INV_PI / (R * R)
    return er, eg, eb, ox, oy, oz, dx, dy, dz, pdf_w * pos_pdf, pdf_w, 1.0


@nb.njit(cache=True)
def radiance(lights, bounds, l, dx, dy, dz):
    """(r, g, b, directPdfA, emissionPdfW) seen along ray direction d hitting light l.

    Point and directional lights cannot be hit; area lights are one-sided."""
    t = int(lights[l, L_TYPE])
    if t == L_AREA:
        cos_l = -(lights[l, L_N] * dx + lights[l, L_N + 1] * dy + lights[l, L_N + 2] * dz)
        if cos_l <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        inv_area = 1.0 / lights[l, L_AREA_COL]
        return lights[l, L_E], lights[l, L_E + 1], lights[l, L_E + 2], inv_area, cos_l * INV_PI * inv_area
    if t == L_BACKGROUND:
        R = bounds[3]
        return (lights[l, L_E], lights[l, L_E + 1], lights[l, L_E + 2], UNIFORM_SPHERE_PDF,
                UNIFORM_SPHERE_PDF * INV_PI / (R * R))
    return 0.0, 0.0, 0.0, 0.0, 0.0
