"""Mitsuba 3's BSDFs (conductor, roughconductor, dielectric, thindielectric, roughdielectric,
plastic, roughplastic):
the material rows whose M_TYPE column is not T_SMALLVCM. bsdf.py dispatches here on that column.

Conventions are bsdf.py's: w_fix points to the previous vertex of the sub-path, w_gen is evaluated
or sampled; reflective types get the normal on w_fix's side (bsdf.orient_normal), transmissive ones
the outward normal (their M_IOR column is > 0, as glass's). M_ETA holds a dielectric's relative IOR
(inside / outside) or a conductor's eta per channel. The lobe vector
(p_diffuse, p_glossy, p_reflect, p_refract) has bsdf.lobe_probabilities' meaning: the first two are
the non-delta lobes that connections and merging evaluate, the last two delta lobes. The
continuation probability is a per-material constant (M_CONT), so that the camera side's reverse
pdfs may use the one computed with w_fix (camerapass.connect).

Microfacet theory (Walter et al. 2007, "Microfacet models for refraction through rough surfaces"):
    reflection    f = F(w_fix.h) D(h) G(w_fix, w_gen) / (4 |cos_fix| |cos_gen|),
                  h = normalise(w_fix + w_gen)
    transmission  f = |w_fix.h| |w_gen.h| (1 - F) D G eta_o^2
                      / (|cos_fix| |cos_gen| (eta_fix w_fix.h + eta_gen w_gen.h)^2)
with eta_o the IOR on the side radiance leaves to (Walter eq. 21): w_fix on camera paths; light
paths use the adjoint, eta_o = eta_gen (Veach 1997, Sec. 5.2; bsdf.py's eta^2 rule for smooth
glass). D: anisotropic Beckmann or GGX (Walter eq. 25, 33, stretched by alpha_u, alpha_v along the
frame's tangents, sampling.frame). G = G1(w_fix) G1(w_gen), Smith's separable form as Mitsuba 3 uses
it: GGX exact (Walter eq. 34), Beckmann by Walter's rational approximation (eq. 27, < 0.35 % error).
Sampling: GGX by visible normals (Heitz 2018, "Sampling the GGX distribution of visible normals"),
pdf(h) = G1(w_fix) |w_fix.h| D(h) / |cos_fix|; Beckmann (and GGX with sample_visible = false) by
D(h) cos(h) through the slope distribution (Walter eq. 28, 35). Reflection:
pdf(w) = pdf(h) / (4 |w.h|); transmission:
pdf(w) = pdf(h) eta_gen^2 |w_gen.h| / (eta_fix w_fix.h + eta_gen w_gen.h)^2 (Walter eq. 17).
Roughness is clamped to ALPHA_MIN (as Mitsuba 3 clamps it) so pdfs stay finite; materials.py makes a
rough material with alpha < ALPHA_DELTA its smooth counterpart (a delta lobe: no connection or
merging against a near-delta lobe whose pdfs reach 1 / alpha^2).

roughplastic (Mitsuba's model): f = F(w_fix.h) D G / (4 |cos_fix| |cos_gen|) specular_reflectance
+ rho / (1 - R_int rho^[nonlinear]) T(cos_fix) T(cos_gen) / (pi eta^2), where T(mu) is the energy a
rough dielectric interface transmits at incidence mu (single scattering: the expectation over
visible normals of (1 - F) G1 of the refracted direction) and R_int = 2 mean_k(R(mu_k) mu_k) over
the 64 table points, R(mu) the reflectance of the interface seen from inside (rough_tables computes
both).
"""

import math

import numba as nb
import numpy as np

from .._numba_cache import shared
from ..layout import (
    EVENT_DIFFUSE,
    EVENT_GLOSSY,
    EVENT_NONE,
    EVENT_REFLECT,
    EVENT_REFRACT,
    M_AU,
    M_AV,
    M_CONT,
    M_DIST,
    M_DPDU,
    M_ETA,
    M_FDR,
    M_K,
    M_NONLIN,
    M_SPEC,
    M_SPW,
    M_TEXT,
    M_TRANS,
    M_TYPE,
    M_VIS,
    T_CONDUCTOR,
    T_DIELECTRIC,
    T_PLASTIC,
    T_ROUGHCONDUCTOR,
    T_ROUGHDIELECTRIC,
    T_ROUGHPLASTIC,
    T_THINDIELECTRIC,
    TEXT_RES,
)
from .sampling import EPS_COSINE, INV_PI, BsdfSample, cosine_hemisphere, frame

ALPHA_MIN = 1e-4
ALPHA_DELTA = 1e-3


@nb.njit(cache=True, inline="always")
def _lum(r, g, b):
    return 0.212671 * r + 0.715160 * g + 0.072169 * b


@shared
def fresnel_dielectric(cos_i, eta):
    """(F, cos_t) of unpolarised light meeting an interface of relative IOR eta (inside / outside);
    cos_i < 0: arriving from inside. cos_t >= 0, and 0 with F = 1 under total internal
    reflection."""
    e = eta
    if cos_i < 0.0:
        cos_i, e = -cos_i, 1.0 / eta
    sin_t2 = (1.0 - cos_i * cos_i) / (e * e)
    if sin_t2 >= 1.0:
        return 1.0, 0.0
    cos_t = math.sqrt(1.0 - sin_t2)
    rs = (cos_i - e * cos_t) / (cos_i + e * cos_t)
    rp = (e * cos_i - cos_t) / (e * cos_i + cos_t)
    return 0.5 * (rs * rs + rp * rp), cos_t


@shared
def fresnel_conductor(cos_i, eta, k):
    """Unpolarised Fresnel reflectance of a conductor of complex IOR eta + i k (exact;
    Born & Wolf)."""
    c2 = min(1.0, cos_i * cos_i)
    s2 = 1.0 - c2
    t0 = eta * eta - k * k - s2
    a2b2 = math.sqrt(t0 * t0 + 4.0 * eta * eta * k * k)
    a = math.sqrt(max(0.0, 0.5 * (a2b2 + t0)))
    t1 = a2b2 + c2
    t2 = 2.0 * math.sqrt(c2) * a
    rs = (t1 - t2) / (t1 + t2)
    t3 = c2 * a2b2 + s2 * s2
    t4 = t2 * s2
    rp = rs * (t3 - t4) / (t3 + t4)
    return 0.5 * (rs + rp)


@nb.njit(cache=True, inline="always")
def _alphas(mats, m):
    return max(mats[m, M_AU], ALPHA_MIN), max(mats[m, M_AV], ALPHA_MIN)


@shared
def ndf(ggx, au, av, hx, hy, hz):
    """D(h) in the local frame (hz = cos theta_h > 0), normalised: integral of D cos over the
    hemisphere is 1."""
    if hz <= 0.0:
        return 0.0
    x, y, z2 = hx / au, hy / av, hz * hz
    if ggx:
        d = x * x + y * y + z2
        return 1.0 / (math.pi * au * av * d * d)
    return math.exp(-(x * x + y * y) / z2) / (math.pi * au * av * z2 * z2)


@shared
def smith_g1(ggx, au, av, vx, vy, vz, hx, hy, hz):
    """Smith's masking of local direction v by microfacets of normal h (0 if v sees h's back)."""
    if (vx * hx + vy * hy + vz * hz) * vz <= 0.0:
        return 0.0
    xy = (au * vx) ** 2 + (av * vy) ** 2
    if xy == 0.0:
        return 1.0
    t2 = xy / (vz * vz)  # (alpha tan theta)^2
    if ggx:
        return 2.0 / (1.0 + math.sqrt(1.0 + t2))
    a = 1.0 / math.sqrt(t2)
    if a >= 1.6:
        return 1.0
    return (3.535 * a + 2.181 * a * a) / (1.0 + 2.276 * a + 2.577 * a * a)


@shared
def sample_normal(ggx, visible, au, av, vx, vy, vz, u1, u2):
    """A microfacet normal (local, z > 0) for local direction v (vz > 0): GGX visible normals (Heitz
    2018) if ggx and visible, else D(h) cos(h) through the stretched slope distribution."""
    if ggx and visible:
        sx, sy, sz = au * vx, av * vy, vz  # the hemisphere configuration
        ln = math.sqrt(sx * sx + sy * sy + sz * sz)
        sx, sy, sz = sx / ln, sy / ln, sz / ln
        l2 = sx * sx + sy * sy
        if l2 > 0.0:
            il = 1.0 / math.sqrt(l2)
            t1x, t1y, t1z = -sy * il, sx * il, 0.0
        else:
            t1x, t1y, t1z = 1.0, 0.0, 0.0
        t2x, t2y, t2z = sy * t1z - sz * t1y, sz * t1x - sx * t1z, sx * t1y - sy * t1x
        r = math.sqrt(u1)
        phi = 2.0 * math.pi * u2
        p1, p2 = r * math.cos(phi), r * math.sin(phi)
        s = 0.5 * (1.0 + sz)
        p2 = (1.0 - s) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + s * p2
        p3 = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
        nx = p1 * t1x + p2 * t2x + p3 * sx
        ny = p1 * t1y + p2 * t2y + p3 * sy
        nz = p1 * t1z + p2 * t2z + p3 * sz
        hx, hy, hz = au * nx, av * ny, max(0.0, nz)
    else:
        r2 = (
            u1 / (1.0 - u1) if ggx else -math.log(1.0 - u1)
        )  # squared slope of the unit distribution
        r = math.sqrt(max(0.0, r2))
        phi = 2.0 * math.pi * u2
        hx, hy, hz = -au * r * math.cos(phi), -av * r * math.sin(phi), 1.0
    ln = math.sqrt(hx * hx + hy * hy + hz * hz)
    return hx / ln, hy / ln, hz / ln


@shared
def normal_pdf(ggx, visible, au, av, vx, vy, vz, hx, hy, hz):
    """Density of sample_normal's h for v (both local, z > 0), per solid angle of h."""
    d = ndf(ggx, au, av, hx, hy, hz)
    if ggx and visible:
        return (
            smith_g1(ggx, au, av, vx, vy, vz, hx, hy, hz)
            * abs(vx * hx + vy * hy + vz * hz)
            * d
            / vz
        )
    return d * hz


@nb.njit(cache=True)
def rough_tables(ggx, alpha, eta, out):
    """out[k] = T(mu_k), mu_k = max(1e-6, k / (len(out) - 1)): the energy transmitted through a
    rough interface of relative IOR eta at incidence mu_k; returns R_int = 2 mean_k(R(mu_k) mu_k)
    with R the reflectance of the interface from inside (relative IOR 1 / eta). Expectations over
    the visible normals of w_i by a 48 x 48 Gauss-Legendre rule in the sampler's (u1, u2): GGX
    through the visible-normal sampler, Beckmann through D cos sampling weighted by
    G1(w_i) |w_i.h| / (cos_i cos_h)."""
    nodes, weights = _gl48()
    n = out.shape[0]
    r_int = 0.0
    for k in range(n):
        mu = max(1e-6, k / (n - 1))
        vx, vz = math.sqrt(1.0 - mu * mu), mu
        t_sum = r_sum = 0.0
        for i in range(nodes.shape[0]):
            for j in range(nodes.shape[0]):
                u1, u2 = 0.5 * nodes[i] + 0.5, 0.5 * nodes[j] + 0.5
                hx, hy, hz = sample_normal(ggx, True, alpha, alpha, vx, 0.0, vz, u1, u2)
                c = vx * hx + vz * hz
                wgt = 0.25 * weights[i] * weights[j]
                if not ggx:  # D cos samples reweighted to the visible-normal density
                    wgt *= (
                        smith_g1(ggx, alpha, alpha, vx, 0.0, vz, hx, hy, hz)
                        * max(c, 0.0)
                        / (vz * hz)
                    )
                if c <= 0.0 or wgt == 0.0:
                    continue
                # transmission into the coating (eta) and reflection inside it (1 / eta)
                f, cos_t = fresnel_dielectric(c, eta)
                if f < 1.0:
                    e = 1.0 / eta
                    a = e * c - cos_t
                    tx, ty, tz = -e * vx + a * hx, a * hy, -e * vz + a * hz
                    t_sum += wgt * (1.0 - f) * smith_g1(ggx, alpha, alpha, tx, ty, tz, hx, hy, hz)
                fi = fresnel_dielectric(c, 1.0 / eta)[0]
                rx, ry, rz = 2.0 * c * hx - vx, 2.0 * c * hy, 2.0 * c * hz - vz
                if rz > 0.0:
                    r_sum += wgt * fi * smith_g1(ggx, alpha, alpha, rx, ry, rz, hx, hy, hz)
        out[k] = t_sum
        r_int += r_sum * mu
    return 2.0 * r_int / n


@nb.njit(cache=True)
def _gl48():
    """48-point Gauss-Legendre nodes and weights on [-1, 1] (Newton on P_48)."""
    m = 48
    x, w = np.empty(m), np.empty(m)
    for i in range(m):
        z = math.cos(math.pi * (i + 0.75) / (m + 0.5))
        for _ in range(100):
            p1, p2 = 1.0, 0.0
            for j in range(1, m + 1):
                p1, p2 = ((2.0 * j - 1.0) * z * p1 - (j - 1.0) * p2) / j, p1
            dp = m * (z * p1 - p2) / (z * z - 1.0)
            dz = p1 / dp
            z -= dz
            if abs(dz) < 1e-15:
                break
        x[i], w[i] = z, 2.0 / ((1.0 - z * z) * dp * dp)
    return x, w


@nb.njit(cache=True, inline="always")
def _transmittance(mats, m, mu):
    """Mitsuba's linear interpolation of roughplastic's table at cos theta = mu."""
    x = min(max(mu, 0.0), 1.0) * (TEXT_RES - 1)
    i = min(int(x), TEXT_RES - 2)
    a, b = mats[m, M_TEXT + i], mats[m, M_TEXT + i + 1]
    return a + (b - a) * (x - i)


@nb.njit(cache=True, inline="always")
def _frame(mats, m, nx, ny, nz):
    """The tangents (s, t) of the local frame about n: Mitsuba's shading frame, s = dp/du made
    orthogonal to n and t = n x s, where row m is anisotropic and carries a tangent (M_DPDU, a
    vertex's resolved row), else sampling.frame(n)'s (isotropic rows do not depend on it)."""
    if mats[m, M_AU] != mats[m, M_AV]:
        ux, uy, uz = mats[m, M_DPDU], mats[m, M_DPDU + 1], mats[m, M_DPDU + 2]
        d = ux * nx + uy * ny + uz * nz
        sx, sy, sz = ux - d * nx, uy - d * ny, uz - d * nz
        l2 = sx * sx + sy * sy + sz * sz
        if l2 > 0.0:
            il = 1.0 / math.sqrt(l2)
            sx, sy, sz = sx * il, sy * il, sz * il
            return (sx, sy, sz), (ny * sz - nz * sy, nz * sx - nx * sz, nx * sy - ny * sx)
    return frame(nx, ny, nz)


@nb.njit(cache=True, inline="always")
def _local(wx, wy, wz, s, t, nx, ny, nz):
    return (
        wx * s[0] + wy * s[1] + wz * s[2],
        wx * t[0] + wy * t[1] + wz * t[2],
        wx * nx + wy * ny + wz * nz,
    )


@shared
def lobes(mats, m, cos_fix):
    """bsdf.lobe_probabilities for these types: (p_diffuse, p_glossy, p_reflect, p_refract,
    continuation, F)."""
    t = int(mats[m, M_TYPE])
    cont = mats[m, M_CONT]
    if t == T_CONDUCTOR:
        return 0.0, 0.0, 1.0, 0.0, cont, 1.0
    if t == T_ROUGHCONDUCTOR or t == T_ROUGHDIELECTRIC:
        return 0.0, 1.0, 0.0, 0.0, cont, 0.0
    if t == T_ROUGHPLASTIC:
        ti = _transmittance(mats, m, abs(cos_fix))
        w = mats[m, M_SPW]
        a, b = (1.0 - ti) * w, ti * (1.0 - w)
        ps = a / (a + b) if a + b > 0.0 else 0.0
        return 1.0 - ps, ps, 0.0, 0.0, cont, 0.0
    if t == T_PLASTIC:
        f = fresnel_dielectric(abs(cos_fix), mats[m, M_ETA])[0]
        w = mats[m, M_SPW]
        ps = f * w / (f * w + (1.0 - f) * (1.0 - w))  # Mitsuba's steering of samples to the coating
        return 1.0 - ps, 0.0, ps, 0.0, cont, f
    if t == T_DIELECTRIC or t == T_THINDIELECTRIC:
        if (
            t == T_THINDIELECTRIC
        ):  # a slab: the same from both sides, every internal reflection summed
            f = fresnel_dielectric(abs(cos_fix), mats[m, M_ETA])[0]
            f = 2.0 * f / (1.0 + f)
        else:
            f = fresnel_dielectric(cos_fix, mats[m, M_ETA])[0]
        a = f * _lum(mats[m, M_SPEC], mats[m, M_SPEC + 1], mats[m, M_SPEC + 2])
        b = (1.0 - f) * _lum(mats[m, M_TRANS], mats[m, M_TRANS + 1], mats[m, M_TRANS + 2])
        if a + b <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, f
        return 0.0, 0.0, a / (a + b), b / (a + b), cont, f
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@shared
def _plastic_diffuse(mats, m, c, f_fix, f_gen):
    """Mitsuba's plastic substrate term: rho / (1 - F_dr rho^[nonlinear])
    (1 - F_i)(1 - F_o) / (pi eta^2)."""
    rho = mats[m, M_TRANS + c]
    fdr = mats[m, M_FDR] * (rho if mats[m, M_NONLIN] > 0.0 else 1.0)
    eta = mats[m, M_ETA]
    return rho / (1.0 - fdr) * (1.0 - f_fix) * (1.0 - f_gen) * INV_PI / (eta * eta)


@shared
def evaluate(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen, from_light):
    """(f_r, f_g, f_b, |cos_gen|, pdf_forward, pdf_reverse) of the non-delta lobes; p_diffuse,
    p_glossy are lobes(m, w_fix)'s first two (the reverse ones are computed here, at w_gen); n,
    w_fix, w_gen 3-tuples."""
    nx, ny, nz = n
    wfx, wfy, wfz = w_fix
    wgx, wgy, wgz = w_gen
    t = int(mats[m, M_TYPE])
    cos_f = nx * wfx + ny * wfy + nz * wfz
    cos_g = nx * wgx + ny * wgy + nz * wgz
    zero = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if p_diffuse == 0.0 and p_glossy == 0.0:
        return zero
    if t == T_PLASTIC:  # the coating's reflection is a delta lobe: only the substrate here
        if cos_f * cos_g <= 0.0:
            return zero
        eta = mats[m, M_ETA]
        f_f = fresnel_dielectric(abs(cos_f), eta)[0]
        f_g = fresnel_dielectric(abs(cos_g), eta)[0]
        pd_rev = lobes(mats, m, cos_g)[0]
        return (
            _plastic_diffuse(mats, m, 0, f_f, f_g),
            _plastic_diffuse(mats, m, 1, f_f, f_g),
            _plastic_diffuse(mats, m, 2, f_f, f_g),
            abs(cos_g),
            p_diffuse * abs(cos_g) * INV_PI,
            pd_rev * abs(cos_f) * INV_PI,
        )
    s, tt = _frame(mats, m, nx, ny, nz)
    fx, fy, fz = _local(wfx, wfy, wfz, s, tt, nx, ny, nz)
    gx, gy, gz = _local(wgx, wgy, wgz, s, tt, nx, ny, nz)
    ggx, visible = mats[m, M_DIST] > 0.0, mats[m, M_VIS] > 0.0
    au, av = _alphas(mats, m)
    if fz * gz > 0.0:  # reflection
        hx, hy, hz = fx + gx, fy + gy, fz + gz
        ln = math.sqrt(hx * hx + hy * hy + hz * hz)
        if ln == 0.0:
            return zero
        hx, hy, hz = hx / ln, hy / ln, hz / ln
        if hz < 0.0:
            hx, hy, hz = -hx, -hy, -hz
        d = ndf(ggx, au, av, hx, hy, hz)
        g1f = smith_g1(ggx, au, av, fx, fy, fz, hx, hy, hz)
        g1g = smith_g1(ggx, au, av, gx, gy, gz, hx, hy, hz)
        c_fh = abs(fx * hx + fy * hy + fz * hz)
        common = d * g1f * g1g / (4.0 * abs(fz) * abs(gz))
        # the pdfs in the frame where the respective direction is above the surface
        sf, sg = (1.0 if fz > 0.0 else -1.0), (1.0 if gz > 0.0 else -1.0)
        pf = normal_pdf(ggx, visible, au, av, sf * fx, sf * fy, sf * fz, hx, hy, hz) / (4.0 * c_fh)
        pr = normal_pdf(ggx, visible, au, av, sg * gx, sg * gy, sg * gz, hx, hy, hz) / (4.0 * c_fh)
        if t == T_ROUGHPLASTIC:
            f = fresnel_dielectric(c_fh, mats[m, M_ETA])[0] * common
            eta = mats[m, M_ETA]
            k = (
                _transmittance(mats, m, abs(fz))
                * _transmittance(mats, m, abs(gz))
                * INV_PI
                / (eta * eta)
            )
            rho_r, rho_g, rho_b = mats[m, M_TRANS], mats[m, M_TRANS + 1], mats[m, M_TRANS + 2]
            nl = mats[m, M_NONLIN] > 0.0
            fdr = mats[m, M_FDR]
            dr = rho_r / (1.0 - fdr * (rho_r if nl else 1.0))
            dg = rho_g / (1.0 - fdr * (rho_g if nl else 1.0))
            db = rho_b / (1.0 - fdr * (rho_b if nl else 1.0))
            pd_r, pp_r = lobes(mats, m, gz)[:2]
            return (
                f * mats[m, M_SPEC] + k * dr,
                f * mats[m, M_SPEC + 1] + k * dg,
                f * mats[m, M_SPEC + 2] + k * db,
                abs(gz),
                p_glossy * pf + p_diffuse * abs(gz) * INV_PI,
                pp_r * pr + pd_r * abs(fz) * INV_PI,
            )
        if t == T_ROUGHCONDUCTOR:
            fr = common * mats[m, M_SPEC] * fresnel_conductor(c_fh, mats[m, M_ETA], mats[m, M_K])
            fg = (
                common
                * mats[m, M_SPEC + 1]
                * fresnel_conductor(c_fh, mats[m, M_ETA + 1], mats[m, M_K + 1])
            )
            fb = (
                common
                * mats[m, M_SPEC + 2]
                * fresnel_conductor(c_fh, mats[m, M_ETA + 2], mats[m, M_K + 2])
            )
            return fr, fg, fb, abs(gz), p_glossy * pf, p_glossy * pr
        # rough dielectric: reflection chosen with probability F at the sampled normal
        f = fresnel_dielectric(fx * hx + fy * hy + fz * hz, mats[m, M_ETA])[0]
        k = common * f
        return (
            k * mats[m, M_SPEC],
            k * mats[m, M_SPEC + 1],
            k * mats[m, M_SPEC + 2],
            abs(gz),
            p_glossy * f * pf,
            p_glossy * f * pr,
        )
    if t != T_ROUGHDIELECTRIC or fz == 0.0 or gz == 0.0:
        return zero
    eta = mats[m, M_ETA]
    eta_f = eta if fz < 0.0 else 1.0
    eta_g = eta if gz < 0.0 else 1.0
    hx, hy, hz = -(eta_f * fx + eta_g * gx), -(eta_f * fy + eta_g * gy), -(eta_f * fz + eta_g * gz)
    ln = math.sqrt(hx * hx + hy * hy + hz * hz)
    if ln == 0.0:
        return zero
    hx, hy, hz = hx / ln, hy / ln, hz / ln
    if hz < 0.0:
        hx, hy, hz = -hx, -hy, -hz
    c_fh = fx * hx + fy * hy + fz * hz
    c_gh = gx * hx + gy * hy + gz * hz
    g1f = smith_g1(ggx, au, av, fx, fy, fz, hx, hy, hz)
    g1g = smith_g1(ggx, au, av, gx, gy, gz, hx, hy, hz)
    if g1f == 0.0 or g1g == 0.0:
        return zero
    d = ndf(ggx, au, av, hx, hy, hz)
    f = fresnel_dielectric(c_fh, eta)[0]
    den = eta_f * c_fh + eta_g * c_gh
    den2 = den * den
    core = abs(c_fh) * abs(c_gh) * (1.0 - f) * d * g1f * g1g / (abs(fz) * abs(gz) * den2)
    k = core * (eta_g * eta_g if from_light else eta_f * eta_f)
    sf, sg = (1.0 if fz > 0.0 else -1.0), (1.0 if gz > 0.0 else -1.0)
    pf = (
        normal_pdf(ggx, visible, au, av, sf * fx, sf * fy, sf * fz, hx, hy, hz)
        * eta_g
        * eta_g
        * abs(c_gh)
        / den2
    )
    pr = (
        normal_pdf(ggx, visible, au, av, sg * gx, sg * gy, sg * gz, hx, hy, hz)
        * eta_f
        * eta_f
        * abs(c_fh)
        / den2
    )
    return (
        k * mats[m, M_TRANS],
        k * mats[m, M_TRANS + 1],
        k * mats[m, M_TRANS + 2],
        abs(gz),
        p_glossy * (1.0 - f) * pf,
        p_glossy * (1.0 - f) * pr,
    )


@shared
def sample(mats, m, n, w_fix, from_light, u):
    """bsdf.sample for these types: a sampling.BsdfSample."""
    nx, ny, nz = n
    wfx, wfy, wfz = w_fix
    u1, u2, u3 = u
    t = int(mats[m, M_TYPE])
    cos_f = nx * wfx + ny * wfy + nz * wfz
    p_diffuse, p_glossy, p_reflect, p_refract, cont, f = lobes(mats, m, cos_f)
    zero = BsdfSample((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, EVENT_NONE)
    c = abs(cos_f)
    if c < EPS_COSINE:
        return zero
    if u3 < p_diffuse + p_glossy:
        s, tt = _frame(mats, m, nx, ny, nz)
        sign = 1.0 if cos_f > 0.0 else -1.0
        if u3 < p_diffuse:  # plastic's substrate
            lx, ly, lz = cosine_hemisphere(u1, u2)
            lz *= sign
            event = EVENT_DIFFUSE
        else:
            fx, fy, fz = _local(wfx, wfy, wfz, s, tt, nx, ny, nz)
            fx, fy, fz = sign * fx, sign * fy, sign * fz  # above the surface
            au, av = _alphas(mats, m)
            hx, hy, hz = sample_normal(
                mats[m, M_DIST] > 0.0, mats[m, M_VIS] > 0.0, au, av, fx, fy, fz, u1, u2
            )
            c_fh = fx * hx + fy * hy + fz * hz
            if c_fh <= 0.0:
                return zero
            event = EVENT_GLOSSY
            refract, cos_t = False, 0.0
            if t == T_ROUGHDIELECTRIC:
                # choose reflection with probability F at h (u3 rescaled to [0, 1) within the lobe)
                fh, cos_t = fresnel_dielectric(sign * c_fh, mats[m, M_ETA])
                refract = (u3 - p_diffuse) / p_glossy >= fh
            if refract:
                e = 1.0 / mats[m, M_ETA] if sign > 0.0 else mats[m, M_ETA]  # eta_fix / eta_gen
                a = e * c_fh - cos_t
                lx, ly, lz = -e * fx + a * hx, -e * fy + a * hy, -e * fz + a * hz
            else:
                lx, ly, lz = 2.0 * c_fh * hx - fx, 2.0 * c_fh * hy - fy, 2.0 * c_fh * hz - fz
            if (lz < 0.0) != refract:
                return (
                    zero  # a reflection below the surface or a refraction above it: not this event
                )
            lx, ly, lz = sign * lx, sign * ly, sign * lz
        wgx = lx * s[0] + ly * tt[0] + lz * nx
        wgy = lx * s[1] + ly * tt[1] + lz * ny
        wgz = lx * s[2] + ly * tt[2] + lz * nz
        fr, fg, fb, cg, pdf_f, _ = evaluate(
            mats, m, p_diffuse, p_glossy, n, w_fix, (wgx, wgy, wgz), from_light
        )
        if pdf_f <= 0.0 or cg < EPS_COSINE:
            return zero
        return BsdfSample((fr, fg, fb), (wgx, wgy, wgz), pdf_f, cg, event)
    if u3 < p_diffuse + p_glossy + p_reflect:
        wgx, wgy, wgz = 2.0 * cos_f * nx - wfx, 2.0 * cos_f * ny - wfy, 2.0 * cos_f * nz - wfz
        if t == T_CONDUCTOR:
            k = 1.0 / c
            return BsdfSample(
                (
                    k * mats[m, M_SPEC] * fresnel_conductor(c, mats[m, M_ETA], mats[m, M_K]),
                    k
                    * mats[m, M_SPEC + 1]
                    * fresnel_conductor(c, mats[m, M_ETA + 1], mats[m, M_K + 1]),
                    k
                    * mats[m, M_SPEC + 2]
                    * fresnel_conductor(c, mats[m, M_ETA + 2], mats[m, M_K + 2]),
                ),
                (wgx, wgy, wgz),
                p_reflect,
                c,
                EVENT_REFLECT,
            )
        k = f / c
        return BsdfSample(
            (k * mats[m, M_SPEC], k * mats[m, M_SPEC + 1], k * mats[m, M_SPEC + 2]),
            (wgx, wgy, wgz),
            p_reflect,
            c,
            EVENT_REFLECT,
        )
    if p_refract <= 0.0:
        return zero
    if t == T_THINDIELECTRIC:  # straight through the slab
        k = (1.0 - f) / c
        return BsdfSample(
            (k * mats[m, M_TRANS], k * mats[m, M_TRANS + 1], k * mats[m, M_TRANS + 2]),
            (-wfx, -wfy, -wfz),
            p_refract,
            c,
            EVENT_REFRACT,
        )
    eta = mats[m, M_ETA]
    e = eta if cos_f < 0.0 else 1.0 / eta  # eta_fix / eta_gen
    ct = fresnel_dielectric(cos_f, eta)[1]
    if ct < EPS_COSINE:
        return zero
    sign = 1.0 if cos_f > 0.0 else -1.0
    a = e * c - ct
    wgx, wgy, wgz = -e * wfx + sign * a * nx, -e * wfy + sign * a * ny, -e * wfz + sign * a * nz
    k = (1.0 - f) / ct
    if not from_light:
        k *= e * e  # radiance compresses entering a denser medium (bsdf.sample's rule)
    return BsdfSample(
        (k * mats[m, M_TRANS], k * mats[m, M_TRANS + 1], k * mats[m, M_TRANS + 2]),
        (wgx, wgy, wgz),
        p_refract,
        ct,
        EVENT_REFRACT,
    )
