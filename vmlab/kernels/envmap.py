"""The environment map: Mitsuba 3's lat-long lookup and a piecewise-constant importance sampler.

Mapping (Mitsuba 3's `envmap`, checked against its `eval` by tests/test_envmap.py): a direction
d in the map's local frame (+Y up; `to_world` rotates it) has
    u = atan2(d.x, -d.z) / (2 pi)  (mod 1),   v = acos(d.y) / pi,
and conversely d = (sin t sin p, cos t, -sin t cos p) with t = pi v, p = 2 pi u. Mitsuba treats
the image's texels as the samples of a bilinear interpolant whose H rows lie at v = r / (H - 1)
(the first and last rows on the poles) and whose W columns lie at u = (c + 1/2) / W, wrapping
around in u. The data here repeat column 0 as column W, so that cell (r, c) of the interpolant
has its four texels at rows r, r + 1 and columns c, c + 1.

Sampling: cell (r, c) is chosen with probability proportional to the mean luminance of its four
texels (the exact integral of the bilinear luminance over the cell in (u, v), so zero only where
the radiance is) times its solid angle, and a direction is drawn uniformly in solid angle within
the cell (phi uniform, cos(theta) uniform): the density is that probability over the cell's solid
angle, bounded at the poles. Cells are flattened row-major into one cdf.
"""

import math

import numba as nb
import numpy as np

from .._numba_cache import shared

TWO_PI = 2.0 * math.pi


def build(image):
    """(rgb (H, W + 1, 3), cdf (C,), pdf (C,), integral) for a linear (H, W, 3) image, H, W >= 2.

    integral: the integral of the image's luminance over the sphere (light selection by power)."""
    img = np.ascontiguousarray(image, np.float64)
    h, w = img.shape[:2]
    rgb = np.concatenate([img, img[:, :1]], axis=1)
    lum = 0.212671 * rgb[..., 0] + 0.715160 * rgb[..., 1] + 0.072169 * rgb[..., 2]
    mean = 0.25 * (lum[:-1, :-1] + lum[:-1, 1:] + lum[1:, :-1] + lum[1:, 1:])  # (H - 1, W)
    z = np.cos(np.pi * np.arange(h) / (h - 1))
    omega = (TWO_PI / w) * (z[:-1] - z[1:])  # solid angle of each row's cells
    weight = (mean * omega[:, None]).reshape(-1)
    total = weight.sum()
    if not total > 0:
        raise ValueError("the environment map is black")
    pmf = weight / total
    cdf = np.cumsum(pmf)
    cdf[-1] = 1.0
    pdf = (pmf.reshape(h - 1, w) / omega[:, None]).reshape(-1)
    return rgb, cdf, pdf, float(total)


def empty():
    return np.zeros((0, 0, 3)), np.zeros(0), np.zeros(0), 0.0


@nb.njit(cache=True, inline="always")
def _local(rot, l, o, lx, ly, lz):
    """World direction -> the map's frame; the world-to-local rotation is rot[l, o:o + 9] (a light
    row's columns), row-major, read in place (no slice: stage kernels do not allocate)."""
    return (
        rot[l, o] * lx + rot[l, o + 1] * ly + rot[l, o + 2] * lz,
        rot[l, o + 3] * lx + rot[l, o + 4] * ly + rot[l, o + 5] * lz,
        rot[l, o + 6] * lx + rot[l, o + 7] * ly + rot[l, o + 8] * lz,
    )


@shared
def cell_of(rgb, rot, l, o, dx, dy, dz):
    """(row, column, fx, fy) of world direction d: the bilinear cell and the position within it."""
    h, w = rgb.shape[0], rgb.shape[1] - 1
    x, y, z = _local(rot, l, o, dx, dy, dz)
    u = math.atan2(x, -z) / TWO_PI - 0.5 / w
    u -= math.floor(u)
    v = math.acos(min(1.0, max(-1.0, y))) / math.pi
    fu, fv = u * w, v * (h - 1)
    c, r = min(int(fu), w - 1), min(int(fv), h - 2)
    return r, c, fu - c, fv - r


@shared
def lookup(rgb, pdf, rot, l, o, dx, dy, dz):
    """(r, g, b, solid-angle pdf) of the map seen along world direction d (Mitsuba's bilinear
    eval)."""
    r, c, fx, fy = cell_of(rgb, rot, l, o, dx, dy, dz)
    w00, w01, w10, w11 = (1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy
    cr = (
        w00 * rgb[r, c, 0]
        + w01 * rgb[r, c + 1, 0]
        + w10 * rgb[r + 1, c, 0]
        + w11 * rgb[r + 1, c + 1, 0]
    )
    cg = (
        w00 * rgb[r, c, 1]
        + w01 * rgb[r, c + 1, 1]
        + w10 * rgb[r + 1, c, 1]
        + w11 * rgb[r + 1, c + 1, 1]
    )
    cb = (
        w00 * rgb[r, c, 2]
        + w01 * rgb[r, c + 1, 2]
        + w10 * rgb[r + 1, c, 2]
        + w11 * rgb[r + 1, c + 1, 2]
    )
    return cr, cg, cb, pdf[r * (rgb.shape[1] - 1) + c]


@shared
def sample(rgb, cdf, pdf, rot, l, o, u1, u2):
    """(dx, dy, dz, solid-angle pdf) of a world direction toward the map drawn from (u1, u2)."""
    h, w = rgb.shape[0], rgb.shape[1] - 1
    lo, hi = 0, cdf.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if u1 < cdf[mid]:
            hi = mid
        else:
            lo = mid + 1
    k = lo
    below = cdf[k - 1] if k > 0 else 0.0
    s = min(max((u1 - below) / (cdf[k] - below), 0.0), 1.0)  # u1 reused within the cell
    r, c = k // w, k % w
    phi = TWO_PI * (c + 0.5 + s) / w
    z0, z1 = math.cos(math.pi * r / (h - 1)), math.cos(math.pi * (r + 1) / (h - 1))
    y = z0 + u2 * (z1 - z0)
    st = math.sqrt(max(0.0, 1.0 - y * y))
    x, z = st * math.sin(phi), -st * math.cos(phi)
    # local -> world: the transpose of rot
    return (
        rot[l, o] * x + rot[l, o + 3] * y + rot[l, o + 6] * z,
        rot[l, o + 1] * x + rot[l, o + 4] * y + rot[l, o + 7] * z,
        rot[l, o + 2] * x + rot[l, o + 5] * y + rot[l, o + 8] * z,
        pdf[k],
    )
