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
Infinite lights (directional, background, envmap) sample positions on the disc of the scene's
bounding sphere and report their "area" pdfs in solid angle (tech. rep. Sec. 5.1).
Selection pdfs are applied by the caller. Every function takes the scene's arrays `sc`
(scene.SceneArrays): the envmap's image and distribution live there.

A sphere light is sampled by the cone of directions it subtends from the receiver, so its
directPdfA depends on the receiver: `radiance` takes the ray's origin for it, and `emit`
returns the cosine at the light in its place, the light pass multiplying in the cone's pdf
over the squared distance at the first hit (`sphere_direct_pdf`).
"""

import math

import numba as nb

from .._numba_cache import shared
from ..layout import (
    L_AREA,
    L_AREA_COL,
    L_BACKGROUND,
    L_CENTRE,
    L_DIR,
    L_DIRECTIONAL,
    L_E,
    L_E1,
    L_E2,
    L_ENVMAP,
    L_N,
    L_P0,
    L_POINT,
    L_POS,
    L_RADIUS,
    L_ROT,
    L_SPHERE,
    L_SPOT,
    L_SPOT_AXIS,
    L_SPOT_COS_BEAM,
    L_SPOT_COS_CUTOFF,
    L_SPOT_CUTOFF,
    L_SPOT_INV_RAMP,
    L_TYPE,
)
from . import envmap
from .sampling import (
    EPS_COSINE,
    INV_PI,
    UNIFORM_SPHERE_PDF,
    concentric_disc,
    cosine_hemisphere,
    frame,
    to_world,
    uniform_sphere,
    uniform_triangle,
)

INFINITY = 1e30


@shared
def is_delta_light(lights, l):
    t = int(lights[l, L_TYPE])
    return t == L_POINT or t == L_DIRECTIONAL or t == L_SPOT


@shared
def is_finite_light(lights, l):
    t = int(lights[l, L_TYPE])
    return t == L_AREA or t == L_POINT or t == L_SPOT or t == L_SPHERE


@nb.njit(cache=True, inline="always")
def hit_light(sc, prim, light):
    """The light a hit on primitive prim lies on: `light` (the triangle's, from common.surface), or
    the sphere's."""
    k = prim - sc.tri_v.shape[0]
    if k >= 0 and k < sc.sph_light.shape[0]:
        return sc.sph_light[k]
    return light


@nb.njit(cache=True, inline="always")
def spot_falloff(lights, l, wx, wy, wz):
    """Mitsuba 3's spot profile along unit w (leaving the light): 1 within the beam width, falling
    linearly in angle to 0 at the cutoff angle."""
    cos_t = (
        lights[l, L_SPOT_AXIS] * wx
        + lights[l, L_SPOT_AXIS + 1] * wy
        + lights[l, L_SPOT_AXIS + 2] * wz
    )
    if cos_t < lights[l, L_SPOT_COS_CUTOFF]:
        return 0.0
    if cos_t >= lights[l, L_SPOT_COS_BEAM]:
        return 1.0
    return (lights[l, L_SPOT_CUTOFF] - math.acos(min(cos_t, 1.0))) * lights[l, L_SPOT_INV_RAMP]


@nb.njit(cache=True, inline="always")
def cone_pdf(lights, l):
    """Solid-angle pdf of uniform directions within the spot's cutoff cone."""
    return 0.5 * INV_PI / (1.0 - lights[l, L_SPOT_COS_CUTOFF])


@nb.njit(cache=True, inline="always")
def sphere_cone(lights, l, px, py, pz):
    """(1 - cos theta_max, distance to the centre) of the cone sphere light l subtends from p;
    (0, d) if p lies inside the sphere."""
    cx, cy, cz = (
        lights[l, L_CENTRE] - px,
        lights[l, L_CENTRE + 1] - py,
        lights[l, L_CENTRE + 2] - pz,
    )
    d = math.sqrt(cx * cx + cy * cy + cz * cz)
    r = lights[l, L_RADIUS]
    if d <= r:
        return 0.0, d
    sin2 = (r / d) * (r / d)
    return sin2 / (1.0 + math.sqrt(max(0.0, 1.0 - sin2))), d  # 1 - cos, free of cancellation


@shared
def sphere_direct_pdf(lights, l, px, py, pz):
    """Solid-angle pdf with which `illuminate` picks a direction toward sphere light l from p
    (0 inside)."""
    one_minus_cos, _ = sphere_cone(lights, l, px, py, pz)
    if one_minus_cos == 0.0:
        return 0.0
    return 0.5 * INV_PI / one_minus_cos


@nb.njit(cache=True, inline="always")
def shadow_tmax(lights, l, ox, oy, oz, dx, dy, dz, tmax):
    """The shadow ray o + t d toward a point of light l ends at tmax; for a sphere light it ends
    instead just before the ray's own entry into the sphere: the ray starts off the receiver, and
    near the silhouette a shift that small moves the entry point by far more than the end's
    margin."""
    if int(lights[l, L_TYPE]) != L_SPHERE:
        return tmax
    lx, ly, lz = (
        ox - lights[l, L_CENTRE],
        oy - lights[l, L_CENTRE + 1],
        oz - lights[l, L_CENTRE + 2],
    )
    b = lx * dx + ly * dy + lz * dz
    disc = b * b - (lx * lx + ly * ly + lz * lz - lights[l, L_RADIUS] * lights[l, L_RADIUS])
    if disc < 0.0:
        return tmax  # it passes by: nothing of the light blocks it
    t = -b - math.sqrt(disc)
    return min(tmax, t * (1.0 - 2.0**-16)) if t > 0.0 else tmax


@shared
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


@shared
def illuminate(sc, l, px, py, pz, u1, u2):
    """(r, g, b, dx, dy, dz, distance, directPdfW, emissionPdfW, cosAtLight);
    r = g = b = 0 if none."""
    lights, bounds = sc.lights, sc.bounds
    t = int(lights[l, L_TYPE])
    er, eg, eb = lights[l, L_E], lights[l, L_E + 1], lights[l, L_E + 2]
    inv_r2 = 1.0 / (bounds[3] * bounds[3])
    if t == L_AREA:
        b1, b2 = uniform_triangle(u1, u2)
        qx = lights[l, L_P0] + b1 * lights[l, L_E1] + b2 * lights[l, L_E2]
        qy = lights[l, L_P0 + 1] + b1 * lights[l, L_E1 + 1] + b2 * lights[l, L_E2 + 1]
        qz = lights[l, L_P0 + 2] + b1 * lights[l, L_E1 + 2] + b2 * lights[l, L_E2 + 2]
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
        dx, dy, dz = lights[l, L_POS] - px, lights[l, L_POS + 1] - py, lights[l, L_POS + 2] - pz
        d2 = dx * dx + dy * dy + dz * dz
        d = math.sqrt(d2)
        return er, eg, eb, dx / d, dy / d, dz / d, d, d2, UNIFORM_SPHERE_PDF, 1.0
    if t == L_DIRECTIONAL:
        return (
            er,
            eg,
            eb,
            -lights[l, L_DIR],
            -lights[l, L_DIR + 1],
            -lights[l, L_DIR + 2],
            INFINITY,
            1.0,
            INV_PI * inv_r2,
            1.0,
        )
    if t == L_SPOT:
        dx, dy, dz = lights[l, L_POS] - px, lights[l, L_POS + 1] - py, lights[l, L_POS + 2] - pz
        d2 = dx * dx + dy * dy + dz * dz
        d = math.sqrt(d2)
        dx, dy, dz = dx / d, dy / d, dz / d
        f = spot_falloff(lights, l, -dx, -dy, -dz)
        if f <= 0.0:
            return 0.0, 0.0, 0.0, dx, dy, dz, d, 0.0, 0.0, 0.0
        return er * f, eg * f, eb * f, dx, dy, dz, d, d2, cone_pdf(lights, l), 1.0
    if t == L_SPHERE:
        return _illuminate_sphere(lights, l, px, py, pz, u1, u2)
    if t == L_ENVMAP:
        dx, dy, dz, pdf_w = envmap.sample(
            sc.env_rgb, sc.env_cdf, sc.env_pdf, lights, l, L_ROT, u1, u2
        )
        cr, cg, cb, _ = envmap.lookup(sc.env_rgb, sc.env_pdf, lights, l, L_ROT, dx, dy, dz)
        if pdf_w <= 0.0:
            return 0.0, 0.0, 0.0, dx, dy, dz, INFINITY, 0.0, 0.0, 0.0
        return er * cr, eg * cg, eb * cb, dx, dy, dz, INFINITY, pdf_w, pdf_w * INV_PI * inv_r2, 1.0
    # background: uniform directions over the sphere
    dx, dy, dz = uniform_sphere(u1, u2)
    return (
        er,
        eg,
        eb,
        dx,
        dy,
        dz,
        INFINITY,
        UNIFORM_SPHERE_PDF,
        UNIFORM_SPHERE_PDF * INV_PI * inv_r2,
        1.0,
    )


@shared
def _illuminate_sphere(lights, l, px, py, pz, u1, u2):
    """illuminate for sphere light l: a direction uniform in the cone it subtends from p."""
    one_minus_cos, dc = sphere_cone(lights, l, px, py, pz)
    if one_minus_cos == 0.0:  # p inside: the outward-emitting surface is not seen
        return 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0
    ax, ay, az = (
        (lights[l, L_CENTRE] - px) / dc,
        (lights[l, L_CENTRE + 1] - py) / dc,
        (lights[l, L_CENTRE + 2] - pz) / dc,
    )
    r = lights[l, L_RADIUS]
    cos_t = 1.0 - u1 * one_minus_cos
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * math.pi * u2
    dx, dy, dz = to_world(sin_t * math.cos(phi), sin_t * math.sin(phi), cos_t, ax, ay, az)
    # the nearer intersection of the ray with the sphere
    d = dc * cos_t - math.sqrt(max(0.0, r * r - dc * dc * sin_t * sin_t))
    qx, qy, qz = (
        px + d * dx - lights[l, L_CENTRE],
        py + d * dy - lights[l, L_CENTRE + 1],
        pz + d * dz - lights[l, L_CENTRE + 2],
    )
    cos_l = -(qx * dx + qy * dy + qz * dz) / r
    if cos_l < EPS_COSINE:
        return 0.0, 0.0, 0.0, dx, dy, dz, d, 0.0, 0.0, 0.0
    inv_area = 1.0 / lights[l, L_AREA_COL]
    return (
        lights[l, L_E],
        lights[l, L_E + 1],
        lights[l, L_E + 2],
        dx,
        dy,
        dz,
        d,
        0.5 * INV_PI / one_minus_cos,
        inv_area * cos_l * INV_PI,
        cos_l,
    )


@shared
def emit(sc, l, u1, u2, u3, u4):
    """(r, g, b, ox, oy, oz, dx, dy, dz, emissionPdfW, directPdfA, cosAtLight).

    The returned colour is the emitted radiance (area, sphere, background, envmap), intensity
    (point, spot) or irradiance (directional) times the cosine at the light (area lights only).
    A sphere light returns cosAtLight in place of directPdfA (see the module docstring)."""
    lights, bounds = sc.lights, sc.bounds
    t = int(lights[l, L_TYPE])
    er, eg, eb = lights[l, L_E], lights[l, L_E + 1], lights[l, L_E + 2]
    cx, cy, cz, R = bounds[0], bounds[1], bounds[2], bounds[3]
    if t == L_AREA:
        b1, b2 = uniform_triangle(u3, u4)
        ox = lights[l, L_P0] + b1 * lights[l, L_E1] + b2 * lights[l, L_E2]
        oy = lights[l, L_P0 + 1] + b1 * lights[l, L_E1 + 1] + b2 * lights[l, L_E2 + 1]
        oz = lights[l, L_P0 + 2] + b1 * lights[l, L_E1 + 2] + b2 * lights[l, L_E2 + 2]
        lx, ly, lz = cosine_hemisphere(u1, u2)
        lz = max(lz, EPS_COSINE)
        dx, dy, dz = to_world(lx, ly, lz, lights[l, L_N], lights[l, L_N + 1], lights[l, L_N + 2])
        inv_area = 1.0 / lights[l, L_AREA_COL]
        return (
            er * lz,
            eg * lz,
            eb * lz,
            ox,
            oy,
            oz,
            dx,
            dy,
            dz,
            lz * INV_PI * inv_area,
            inv_area,
            lz,
        )
    if t == L_POINT:
        dx, dy, dz = uniform_sphere(u1, u2)
        return (
            er,
            eg,
            eb,
            lights[l, L_POS],
            lights[l, L_POS + 1],
            lights[l, L_POS + 2],
            dx,
            dy,
            dz,
            UNIFORM_SPHERE_PDF,
            1.0,
            1.0,
        )
    if t == L_SPOT:  # uniform within the cutoff cone
        cos_t = 1.0 - u1 * (1.0 - lights[l, L_SPOT_COS_CUTOFF])
        sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        phi = 2.0 * math.pi * u2
        dx, dy, dz = to_world(
            sin_t * math.cos(phi),
            sin_t * math.sin(phi),
            cos_t,
            lights[l, L_SPOT_AXIS],
            lights[l, L_SPOT_AXIS + 1],
            lights[l, L_SPOT_AXIS + 2],
        )
        f = spot_falloff(lights, l, dx, dy, dz)
        return (
            er * f,
            eg * f,
            eb * f,
            lights[l, L_POS],
            lights[l, L_POS + 1],
            lights[l, L_POS + 2],
            dx,
            dy,
            dz,
            cone_pdf(lights, l),
            1.0,
            1.0,
        )
    if t == L_SPHERE:  # uniform on the surface, cosine-weighted about the outward normal
        nx, ny, nz = uniform_sphere(u3, u4)
        r = lights[l, L_RADIUS]
        ox, oy, oz = (
            lights[l, L_CENTRE] + r * nx,
            lights[l, L_CENTRE + 1] + r * ny,
            lights[l, L_CENTRE + 2] + r * nz,
        )
        lx, ly, cos_l = cosine_hemisphere(u1, u2)
        cos_l = max(cos_l, EPS_COSINE)
        dx, dy, dz = to_world(lx, ly, cos_l, nx, ny, nz)
        inv_area = 1.0 / lights[l, L_AREA_COL]
        return (
            er * cos_l,
            eg * cos_l,
            eb * cos_l,
            ox,
            oy,
            oz,
            dx,
            dy,
            dz,
            cos_l * INV_PI * inv_area,
            cos_l,
            cos_l,
        )
    if t == L_DIRECTIONAL:
        dx, dy, dz = lights[l, L_DIR], lights[l, L_DIR + 1], lights[l, L_DIR + 2]
        pdf_w = 1.0
    elif t == L_ENVMAP:  # toward the map's sampled direction, travelling the other way
        wx, wy, wz, pdf_w = envmap.sample(
            sc.env_rgb, sc.env_cdf, sc.env_pdf, lights, l, L_ROT, u1, u2
        )
        cr, cg, cb, _ = envmap.lookup(sc.env_rgb, sc.env_pdf, lights, l, L_ROT, wx, wy, wz)
        er, eg, eb = er * cr, eg * cg, eb * cb
        dx, dy, dz = -wx, -wy, -wz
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


@shared
def radiance(sc, l, ox, oy, oz, dx, dy, dz, dist):
    """(r, g, b, directPdfA, emissionPdfW) seen along the ray o + t d that hits light l at t = dist
    (or escapes to it: dist unused).

    Point, spot and directional lights cannot be hit; area lights are one-sided (spheres emit
    outward)."""
    lights, bounds = sc.lights, sc.bounds
    t = int(lights[l, L_TYPE])
    if t == L_AREA:
        cos_l = -(lights[l, L_N] * dx + lights[l, L_N + 1] * dy + lights[l, L_N + 2] * dz)
        if cos_l <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        inv_area = 1.0 / lights[l, L_AREA_COL]
        return (
            lights[l, L_E],
            lights[l, L_E + 1],
            lights[l, L_E + 2],
            inv_area,
            cos_l * INV_PI * inv_area,
        )
    if t == L_BACKGROUND:
        R = bounds[3]
        return (
            lights[l, L_E],
            lights[l, L_E + 1],
            lights[l, L_E + 2],
            UNIFORM_SPHERE_PDF,
            UNIFORM_SPHERE_PDF * INV_PI / (R * R),
        )
    if t == L_ENVMAP:
        R = bounds[3]
        cr, cg, cb, pdf_w = envmap.lookup(sc.env_rgb, sc.env_pdf, lights, l, L_ROT, dx, dy, dz)
        return (
            lights[l, L_E] * cr,
            lights[l, L_E + 1] * cg,
            lights[l, L_E + 2] * cb,
            pdf_w,
            pdf_w * INV_PI / (R * R),
        )
    if t == L_SPHERE:
        r = lights[l, L_RADIUS]
        qx, qy, qz = (
            ox + dist * dx - lights[l, L_CENTRE],
            oy + dist * dy - lights[l, L_CENTRE + 1],
            oz + dist * dz - lights[l, L_CENTRE + 2],
        )
        cos_l = -(qx * dx + qy * dy + qz * dz) / r
        if cos_l <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        inv_area = 1.0 / lights[l, L_AREA_COL]
        pdf_a = sphere_direct_pdf(lights, l, ox, oy, oz) * cos_l / (dist * dist)
        return (
            lights[l, L_E],
            lights[l, L_E + 1],
            lights[l, L_E + 2],
            pdf_a,
            cos_l * INV_PI * inv_area,
        )
    return 0.0, 0.0, 0.0, 0.0, 0.0
