"""Participating media as Mitsuba 3 defines them: phase functions (isotropic, Henyey-Greenstein),
free-flight sampling and transmittance in homogeneous media (closed form) and in grid media (delta
and ratio tracking against a majorant). docs/media.md states the conventions and their sources.

Directions follow Mitsuba 3's phase functions (src/phase/hg.cpp): `wi` points away from the
scattering point, back along the ray that arrived (wi = -ray.d), `wo` is the outgoing direction,
and the phase function of cos = dot(wo, wi) is
    p(cos) = (1 - g^2) / (4 pi (1 + g^2 + 2 g cos)^(3/2)),
so g > 0 scatters forward (wo near -wi, ray.d). Phase functions are normalised: value = pdf.

Random numbers come from the counter-based generator (rng.py): a walk given the dimension `dim`
draws its j-th number (j = 0, 1, ...) as rand(seed, iteration, path, dim + j * TRACK_STRIDE), so
number 0 is the caller's own dimension and every further one lies far above any vertex's
(vertex_dim < 2^32), where no two walks of different `dim` meet.
"""

import math

import numba as nb
import numpy as np

from ..layout import (
    FILTER_NEAREST,
    G_CHANNELS,
    G_FILTER,
    G_OFFSET,
    G_RES,
    G_TO_LOCAL,
    MED_ALBEDO,
    MED_ALBEDO_GRID,
    MED_BOX,
    MED_HOMOGENEOUS,
    MED_MAJORANT,
    MED_SCALE,
    MED_SIGMA_GRID,
    MED_SIGMA_T,
    MED_TYPE,
    PHASE_ISOTROPIC,
)
from .rng import rand
from .sampling import to_world

INV_FOUR_PI = 0.25 / math.pi
TRACK_STRIDE = np.uint64(1 << 32)  # dimension step between the numbers of one tracking walk


# ---- phase functions -------------------------------------------------------------------------
@nb.njit(cache=True)
def hg_eval(g, cos_theta):
    """Henyey-Greenstein's value (= pdf, per steradian) at cos_theta = dot(wo, wi)."""
    temp = 1.0 + g * g + 2.0 * g * cos_theta
    return INV_FOUR_PI * (1.0 - g * g) / (temp * math.sqrt(temp))


@nb.njit(cache=True)
def phase_eval(kind, g, wix, wiy, wiz, wox, woy, woz):
    """The phase function's value, which is also its solid-angle pdf of sampling wo given wi."""
    if kind == PHASE_ISOTROPIC:
        return INV_FOUR_PI
    return hg_eval(g, wox * wix + woy * wiy + woz * wiz)


@nb.njit(cache=True)
def phase_sample(kind, g, wix, wiy, wiz, u1, u2):
    """(wox, woy, woz, pdf): wo drawn from the phase function given wi, by inverting its cdf in
    cos theta about -wi (Mitsuba's hg.cpp sample; its |g| < eps fallback is the uniform sphere,
    which isotropic is too)."""
    if kind == PHASE_ISOTROPIC or abs(g) < 1e-7:
        cos_t = 1.0 - 2.0 * u1
    else:
        sq = (1.0 - g * g) / (1.0 - g + 2.0 * g * u1)
        cos_t = (1.0 + g * g - sq * sq) / (2.0 * g)
        cos_t = min(1.0, max(-1.0, cos_t))
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * math.pi * u2
    # cos_t is measured about -wi (the direction of travel): local z is wi, so wo's z is -cos_t
    wo = to_world(sin_t * math.cos(phi), sin_t * math.sin(phi), -cos_t, wix, wiy, wiz)
    pdf = INV_FOUR_PI if kind == PHASE_ISOTROPIC else hg_eval(g, -cos_t)
    return wo[0], wo[1], wo[2], pdf


# ---- homogeneous media -----------------------------------------------------------------------
@nb.njit(cache=True)
def sample_channel(u):
    """The colour channel a path samples its distances in, uniformly (Mitsuba's volpath in RGB
    mode: one channel per path)."""
    return min(int(u * 3.0), 2)


@nb.njit(cache=True)
def homogeneous_distance(sigma, u):
    """A distance with density sigma exp(-sigma t) (inf where sigma is 0)."""
    if sigma <= 0.0:
        return np.inf
    return -math.log1p(-u) / sigma


@nb.njit(cache=True)
def free_flight_pdf(sigma, t, scattered):
    """The density of a collision at t (scattered) or the probability of none before t, which is
    the transmittance exp(-sigma t) (1 where sigma is 0, also for t = inf)."""
    tr = math.exp(-sigma * t) if sigma > 0.0 else 1.0
    return sigma * tr if scattered else tr


@nb.njit(cache=True)
def _albedo(media, grid_head, grid_data, m, px, py, pz):
    gi = int(media[m, MED_ALBEDO_GRID])
    if gi < 0:
        return media[m, MED_ALBEDO], media[m, MED_ALBEDO + 1], media[m, MED_ALBEDO + 2]
    return grid_eval(grid_head, grid_data, gi, px, py, pz)


@nb.njit(cache=True)
def homogeneous_flight(
    media, grid_head, grid_data, m, ox, oy, oz, dx, dy, dz, t_max, channel, u, spectral_mis
):
    """Free flight from o along the unit d through homogeneous medium m, up to t_max (the next
    surface; inf: none): (t, scattered, w_r, w_g, w_b). The distance is drawn in `channel`'s
    sigma_t; w is the path throughput's factor for the flight: T(t) sigma_s(x_t) / pdf where it
    scattered at t (the caller multiplies the phase function next), T(t_max) / P(no collision)
    where it did not (t = t_max). pdf is the sampled channel's (spectral_mis False: Mitsuba 3's
    volpath) or the mean of the three channels' (True: the one-sample balance heuristic over
    the channel choice, as Mitsuba 3's volpathmis; unbiased also where one channel's sigma_t is
    0 and another's is not, which the single channel's pdf is not)."""
    s0, s1, s2 = media[m, MED_SIGMA_T], media[m, MED_SIGMA_T + 1], media[m, MED_SIGMA_T + 2]
    sc = s0 if channel == 0 else (s1 if channel == 1 else s2)
    t = homogeneous_distance(sc, u)
    scattered = t < t_max
    if not scattered:
        t = t_max
    p0, p1 = free_flight_pdf(s0, t, scattered), free_flight_pdf(s1, t, scattered)
    p2 = free_flight_pdf(s2, t, scattered)
    if spectral_mis:
        pdf = (p0 + p1 + p2) / 3.0
    else:
        pdf = p0 if channel == 0 else (p1 if channel == 1 else p2)
    if pdf <= 0.0:
        return t, scattered, 0.0, 0.0, 0.0
    w0, w1 = free_flight_pdf(s0, t, False) / pdf, free_flight_pdf(s1, t, False) / pdf  # T / pdf
    w2 = free_flight_pdf(s2, t, False) / pdf
    if scattered:
        a0, a1, a2 = _albedo(media, grid_head, grid_data, m, ox + t * dx, oy + t * dy, oz + t * dz)
        w0, w1, w2 = w0 * s0 * a0, w1 * s1 * a1, w2 * s2 * a2
    return t, scattered, w0, w1, w2


# ---- grid volumes ----------------------------------------------------------------------------
@nb.njit(cache=True)
def _voxel(grid_head, grid_data, g, x, y, z, c):
    """Voxel (x, y, z)'s channel c, the indices clamped to the grid (Mitsuba's default wrap mode,
    clamp)."""
    rx, ry, rz = (
        int(grid_head[g, G_RES]),
        int(grid_head[g, G_RES + 1]),
        int(grid_head[g, G_RES + 2]),
    )
    x, y, z = min(max(x, 0), rx - 1), min(max(y, 0), ry - 1), min(max(z, 0), rz - 1)
    ch = int(grid_head[g, G_CHANNELS])
    return grid_data[int(grid_head[g, G_OFFSET]) + ((z * ry + y) * rx + x) * ch + c]


@nb.njit(cache=True)
def grid_local(grid_head, g, px, py, pz):
    """The world point in the grid's unit cube (its to_world inverted)."""
    r = G_TO_LOCAL
    h = grid_head
    return (
        h[g, r] * px + h[g, r + 1] * py + h[g, r + 2] * pz + h[g, r + 3],
        h[g, r + 4] * px + h[g, r + 5] * py + h[g, r + 6] * pz + h[g, r + 7],
        h[g, r + 8] * px + h[g, r + 9] * py + h[g, r + 10] * pz + h[g, r + 11],
    )


@nb.njit(cache=True)
def grid_channel(grid_head, grid_data, g, u, v, w, c):
    """Channel c at the unit-cube point (u, v, w), as Dr.Jit's Texture3f filters it: voxel
    centres at (i + 1/2) / res; trilinear between the eight nearest, or the nearest one."""
    rx, ry, rz = grid_head[g, G_RES], grid_head[g, G_RES + 1], grid_head[g, G_RES + 2]
    if int(grid_head[g, G_FILTER]) == FILTER_NEAREST:
        return _voxel(
            grid_head,
            grid_data,
            g,
            int(math.floor(u * rx)),
            int(math.floor(v * ry)),
            int(math.floor(w * rz)),
            c,
        )
    x, y, z = u * rx - 0.5, v * ry - 0.5, w * rz - 0.5
    x0, y0, z0 = math.floor(x), math.floor(y), math.floor(z)
    fx, fy, fz = x - x0, y - y0, z - z0
    i, j, k = int(x0), int(y0), int(z0)
    out = 0.0
    for dk in range(2):
        wz = fz if dk else 1.0 - fz
        for dj in range(2):
            wy = fy if dj else 1.0 - fy
            for di in range(2):
                wx = fx if di else 1.0 - fx
                out += wx * wy * wz * _voxel(grid_head, grid_data, g, i + di, j + dj, k + dk, c)
    return out


@nb.njit(cache=True)
def grid_eval(grid_head, grid_data, g, px, py, pz):
    """(r, g, b) of grid volume g at the world point (a one-channel grid is grey)."""
    u, v, w = grid_local(grid_head, g, px, py, pz)
    v0 = grid_channel(grid_head, grid_data, g, u, v, w, 0)
    if int(grid_head[g, G_CHANNELS]) == 1:
        return v0, v0, v0
    return (
        v0,
        grid_channel(grid_head, grid_data, g, u, v, w, 1),
        grid_channel(grid_head, grid_data, g, u, v, w, 2),
    )


@nb.njit(cache=True)
def _slab(t0, t1, lo, hi, o, d):
    """[t0, t1] narrowed to where o + t d lies in [lo, hi] (empty: t0 > t1)."""
    if d == 0.0:
        return (t0, t1) if lo <= o <= hi else (1.0, 0.0)
    ta, tb = (lo - o) / d, (hi - o) / d
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta), min(t1, tb)


@nb.njit(cache=True)
def clip_box(box, ox, oy, oz, dx, dy, dz, t_max):
    """(t0, t1): the part of the ray's [0, t_max] inside the box (lo xyz, hi xyz); t0 >= t1 where
    it misses."""
    t0, t1 = _slab(0.0, float(t_max), box[0], box[3], float(ox), float(dx))
    t0, t1 = _slab(t0, t1, box[1], box[4], float(oy), float(dy))
    return _slab(t0, t1, box[2], box[5], float(oz), float(dz))


@nb.njit(cache=True)
def _sigma_t(media, grid_head, grid_data, m, px, py, pz):
    s = media[m, MED_SCALE]
    r, g, b = grid_eval(grid_head, grid_data, int(media[m, MED_SIGMA_GRID]), px, py, pz)
    return s * r, s * g, s * b


@nb.njit(cache=True)
def delta_track(
    media, grid_head, grid_data, m, ox, oy, oz, dx, dy, dz, t_max, seed, iteration, path, dim
):
    """Free flight through grid medium m by delta tracking (Woodcock; Novak et al. 2018, sec. 4)
    against its majorant mu: tentative collisions at rate mu, each real with probability
    mean(sigma_t) / mu and null otherwise, as Mitsuba 3's volpath weighs them in RGB (spectral
    tracking, Kutz et al. 2017, with the channels' mean). (t, scattered, w_r, w_g, w_b) as
    homogeneous_flight's: w = prod over null collisions of sigma_n / mean(sigma_n), times
    sigma_s / mean(sigma_t) at the real one; (1, 1, 1) for a grey medium that passes."""
    t0, t1 = clip_box(media[m, MED_BOX:], ox, oy, oz, dx, dy, dz, t_max)
    mu = media[m, MED_MAJORANT]
    w0 = w1 = w2 = 1.0
    if t0 >= t1 or mu <= 0.0:
        return t_max, False, w0, w1, w2
    t, j = t0, np.uint64(0)
    while True:
        t -= math.log1p(-rand(seed, iteration, path, dim + j * TRACK_STRIDE)) / mu
        if t >= t1:
            return t_max, False, w0, w1, w2
        px, py, pz = ox + t * dx, oy + t * dy, oz + t * dz
        s0, s1, s2 = _sigma_t(media, grid_head, grid_data, m, px, py, pz)
        n0, n1, n2 = mu - s0, mu - s1, mu - s2
        p_null = (n0 + n1 + n2) / (3.0 * mu)
        if rand(seed, iteration, path, dim + (j + np.uint64(1)) * TRACK_STRIDE) < p_null:
            k = 1.0 / (mu * p_null)
            w0, w1, w2 = w0 * n0 * k, w1 * n1 * k, w2 * n2 * k
            j += np.uint64(2)
            continue
        a0, a1, a2 = _albedo(media, grid_head, grid_data, m, px, py, pz)
        k = 1.0 / (mu * (1.0 - p_null))
        return t, True, w0 * s0 * a0 * k, w1 * s1 * a1 * k, w2 * s2 * a2 * k


@nb.njit(cache=True)
def ratio_track(
    media, grid_head, grid_data, m, ox, oy, oz, dx, dy, dz, t_max, seed, iteration, path, dim
):
    """An unbiased estimate of the transmittance of grid medium m over [0, t_max] along the ray,
    per channel, by ratio tracking (Novak et al. 2014; 2018, sec. 5): the product of
    1 - sigma_t / mu over tentative collisions drawn at the majorant's rate mu (Mitsuba 3's
    volpath shadow rays do the same: sigma_n / mu at each)."""
    t0, t1 = clip_box(media[m, MED_BOX:], ox, oy, oz, dx, dy, dz, t_max)
    mu = media[m, MED_MAJORANT]
    tr0 = tr1 = tr2 = 1.0
    if t0 >= t1 or mu <= 0.0:
        return tr0, tr1, tr2
    t, j = t0, np.uint64(0)
    while True:
        t -= math.log1p(-rand(seed, iteration, path, dim + j * TRACK_STRIDE)) / mu
        if t >= t1:
            return tr0, tr1, tr2
        s0, s1, s2 = _sigma_t(media, grid_head, grid_data, m, ox + t * dx, oy + t * dy, oz + t * dz)
        tr0, tr1, tr2 = tr0 * (1.0 - s0 / mu), tr1 * (1.0 - s1 / mu), tr2 * (1.0 - s2 / mu)
        if tr0 == 0.0 and tr1 == 0.0 and tr2 == 0.0:
            return tr0, tr1, tr2
        j += np.uint64(1)


# ---- either kind -----------------------------------------------------------------------------
@nb.njit(cache=True)
def free_flight(
    media,
    grid_head,
    grid_data,
    m,
    ox,
    oy,
    oz,
    dx,
    dy,
    dz,
    t_max,
    channel,
    spectral_mis,
    seed,
    iteration,
    path,
    dim,
):
    """(t, scattered, w_r, w_g, w_b) of a free flight in medium m: homogeneous_flight (with the
    number at `dim`) or delta_track."""
    if int(media[m, MED_TYPE]) == MED_HOMOGENEOUS:
        u = rand(seed, iteration, path, dim)
        return homogeneous_flight(
            media, grid_head, grid_data, m, ox, oy, oz, dx, dy, dz, t_max, channel, u, spectral_mis
        )
    return delta_track(
        media, grid_head, grid_data, m, ox, oy, oz, dx, dy, dz, t_max, seed, iteration, path, dim
    )


@nb.njit(cache=True)
def transmittance(
    media, grid_head, grid_data, m, ox, oy, oz, dx, dy, dz, t_max, seed, iteration, path, dim
):
    """(T_r, T_g, T_b) of medium m over [0, t_max] along the ray: exp(-sigma_t t_max) in closed
    form (homogeneous) or ratio tracking's estimate (grid)."""
    if int(media[m, MED_TYPE]) == MED_HOMOGENEOUS:
        r = MED_SIGMA_T
        return (
            free_flight_pdf(media[m, r], t_max, False),
            free_flight_pdf(media[m, r + 1], t_max, False),
            free_flight_pdf(media[m, r + 2], t_max, False),
        )
    return ratio_track(
        media, grid_head, grid_data, m, ox, oy, oz, dx, dy, dz, t_max, seed, iteration, path, dim
    )
