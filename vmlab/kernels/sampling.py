"""Sampling warps and their pdfs (solid angle unless said otherwise), and orthonormal frames."""

import math
from collections import namedtuple

import numba as nb

INV_PI = 1.0 / math.pi
EPS_COSINE = 1e-6  # directions closer than this to a tangent plane are rejected (as in SmallVCM)

# What a BSDF's `sample` returns (bsdf.py, microfacet.py): f the BSDF value as an (r, g, b) tuple
# (specular lobes pre-divided by |cos_gen|), w the sampled unit direction w_gen (x, y, z), pdf its
# solid-angle density with the lobe's selection probability, cos = |cos(n, w_gen)|, event the lobe
# (bsdf.EVENT_*; EVENT_NONE: nothing sampled). numba types it as a tuple of these values, so
# returning it costs what the flat 9-tuple did.
BsdfSample = namedtuple("BsdfSample", ["f", "w", "pdf", "cos", "event"])


@nb.njit(cache=True, inline="always")
def frame(nx, ny, nz):
    """Tangent s and bitangent t with (s, t, n) right-handed orthonormal (Duff et al. 2017)."""
    sign = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    return (1.0 + sign * nx * nx * a, sign * b, -sign * nx), (b, sign + ny * ny * a, -ny)


@nb.njit(cache=True, inline="always")
def to_world(lx, ly, lz, nx, ny, nz):
    s, t = frame(nx, ny, nz)
    return (
        lx * s[0] + ly * t[0] + lz * nx,
        lx * s[1] + ly * t[1] + lz * ny,
        lx * s[2] + ly * t[2] + lz * nz,
    )


@nb.njit(cache=True, inline="always")
def cosine_hemisphere(u1, u2):
    """Local direction about +z with pdf cos(theta) / pi."""
    r = math.sqrt(u1)
    phi = 2.0 * math.pi * u2
    return r * math.cos(phi), r * math.sin(phi), math.sqrt(max(0.0, 1.0 - u1))


@nb.njit(cache=True, inline="always")
def power_cosine_hemisphere(u1, u2, exponent):
    """Local direction about +z with pdf (n + 1) / (2 pi) cos^n(theta)."""
    phi = 2.0 * math.pi * u2
    cos_t = u1 ** (1.0 / (exponent + 1.0))
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    return sin_t * math.cos(phi), sin_t * math.sin(phi), cos_t


@nb.njit(cache=True, inline="always")
def power_cosine_pdf(cos_t, exponent):
    if cos_t <= 0.0:
        return 0.0
    return (exponent + 1.0) * 0.5 * INV_PI * cos_t**exponent


@nb.njit(cache=True, inline="always")
def uniform_sphere(u1, u2):
    """Uniform direction on the unit sphere, pdf 1 / (4 pi)."""
    z = 1.0 - 2.0 * u1
    r = math.sqrt(max(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * u2
    return r * math.cos(phi), r * math.sin(phi), z


UNIFORM_SPHERE_PDF = 0.25 * INV_PI


@nb.njit(cache=True, inline="always")
def concentric_disc(u1, u2):
    """Shirley-Chiu concentric map to the unit disc, area pdf 1 / pi."""
    a, b = 2.0 * u1 - 1.0, 2.0 * u2 - 1.0
    if a == 0.0 and b == 0.0:
        return 0.0, 0.0
    if a * a > b * b:
        r, phi = a, (math.pi / 4.0) * (b / a)
    else:
        r, phi = b, math.pi / 2.0 - (math.pi / 4.0) * (a / b)
    return r * math.cos(phi), r * math.sin(phi)


@nb.njit(cache=True, inline="always")
def uniform_triangle(u1, u2):
    """Barycentrics (b1, b2) uniform over a triangle: p = p0 + b1 e1 + b2 e2."""
    su = math.sqrt(u1)
    return 1.0 - su, u2 * su
