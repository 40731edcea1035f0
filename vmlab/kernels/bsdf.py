"""Materials as one SmallVCM-style BSDF: diffuse + Phong + mirror lobes, plus refraction (ior > 0).

A vertex's BSDF is (material row m, unit normal n, unit direction w_fix). w_fix points to
the previous vertex of the sub-path that reached it; w_gen is the direction being
evaluated or sampled. `from_light` is True on light sub-paths: it selects the adjoint
BSDF (radiance is scaled by (eta_fix / eta_gen)^2 across refraction only for camera
sub-paths; Veach 1997, Sec. 5.2).

Every non-refractive material is two-sided: `orient_normal` flips n to w_fix's side.
Refractive materials keep the outward normal so the side tells inside from outside.

Vectors travel as 3-tuples (UniTuple(float64, 3)): numba passes a tuple argument as its three
doubles, so a signature of tuples compiles to the code its scalars did. Evaluate returns f (no
cosine), |cos(n, w_gen)|, and the forward (w_fix -> w_gen) and reverse (w_gen -> w_fix)
solid-angle pdfs of the lobes that `sample` can produce; `sample` returns a `BsdfSample`. The
component selection probabilities are luminance albedos (SmallVCM `GetComponentProbabilities`).

Rows whose M_TYPE is not T_SMALLVCM are Mitsuba 3's BSDFs (kernels/microfacet.py): every function
below hands them over after one test of that column, so the SmallVCM rows keep their arithmetic.
Their last argument `mitsuba` is the scene's SceneArrays.mitsuba_rows: None where no material uses
Mitsuba's models, and then a kernel compiles none of microfacet.py (a quarter of a cold start's
compilation, docs/performance.md); anything else (the default) dispatches on M_TYPE.
"""

import math

import numba as nb

from .._numba_cache import if_present, shared
from ..layout import (
    EVENT_DIFFUSE,
    EVENT_NONE,
    EVENT_PASS,
    EVENT_PHONG,
    EVENT_REFLECT,
    EVENT_REFRACT,
    M_BACK,
    M_EXP,
    M_IOR,
    M_KD,
    M_KM,
    M_KS,
    M_MASKED,
    M_OPACITY,
    M_TYPE,
    T_MASKED_SMALLVCM,
)
from . import microfacet
from .sampling import (
    EPS_COSINE,
    INV_PI,
    BsdfSample,
    cosine_hemisphere,
    power_cosine_hemisphere,
    power_cosine_pdf,
    to_world,
)

EPS_PHONG = 1e-3

_BLACK = (
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
)  # what a Mitsuba row gives where none can be (mitsuba None): nothing


@nb.njit(cache=True, inline="always")
def _lum(r, g, b):
    return 0.212671 * r + 0.715160 * g + 0.072169 * b


@shared
def fresnel_dielectric(cos_inc, ior):
    """Unpolarised Fresnel reflectance; cos_inc < 0 means arriving from inside (eta_int = ior)."""
    if ior < 0.0:
        return 1.0
    if cos_inc < 0.0:
        cos_inc = -cos_inc
        eta = ior
    else:
        eta = 1.0 / ior
    sin_t2 = eta * eta * (1.0 - cos_inc * cos_inc)
    if sin_t2 >= 1.0:
        return 1.0
    cos_t = math.sqrt(1.0 - sin_t2)
    t1 = eta * cos_t
    r_par = (cos_inc - t1) / (cos_inc + t1)
    t2 = eta * cos_inc
    r_perp = (t2 - cos_t) / (t2 + cos_t)
    return 0.5 * (r_par * r_par + r_perp * r_perp)


@nb.njit(cache=True, inline="always")
def facing_material(mats, m, nx, ny, nz, wx, wy, wz):
    """The row that shades a hit seen from direction w: the material's back row (twosided's `back`,
    black for a one-sided material) when w is behind the geometric normal n, else m itself."""
    b = mats[m, M_BACK]
    if b != 0.0 and nx * wx + ny * wy + nz * wz < 0.0:
        return int(b) - 1
    return m


@shared
def orient_normal(mats, m, nx, ny, nz, wx, wy, wz):
    """Two-sided materials: the normal on w_fix's side. Refractive ones keep the outward normal."""
    if mats[m, M_IOR] < 0.0 and nx * wx + ny * wy + nz * wz < 0.0:
        return -nx, -ny, -nz
    return nx, ny, nz


@shared
def lobe_probabilities(mats, m, cos_fix, mitsuba=True):
    """(p_diffuse, p_phong, p_reflect, p_refract, continuation, fresnel R) at a vertex.

    The continuation (Russian roulette) probability is the largest channel of the
    total reflectance, so throughput never grows (SmallVCM)."""
    if mats[m, M_TYPE] != 0.0:
        return if_present(mitsuba, _other_lobes, (mats, m, cos_fix), _BLACK)
    return _smallvcm_lobes(mats, m, cos_fix)


@nb.njit(cache=True, inline="always")
def _smallvcm_lobes(mats, m, cos_fix):
    ior = mats[m, M_IOR]
    R = fresnel_dielectric(cos_fix, ior)
    ad = _lum(mats[m, M_KD], mats[m, M_KD + 1], mats[m, M_KD + 2])
    ap = _lum(mats[m, M_KS], mats[m, M_KS + 1], mats[m, M_KS + 2])
    ar = R * _lum(mats[m, M_KM], mats[m, M_KM + 1], mats[m, M_KM + 2])
    at = (1.0 - R) if ior > 0.0 else 0.0
    total = ad + ap + ar + at
    if total < 1e-9:
        return 0.0, 0.0, 0.0, 0.0, 0.0, R
    cont = 0.0
    for c in range(3):
        cont = max(cont, mats[m, M_KD + c] + mats[m, M_KS + c] + R * mats[m, M_KM + c])
    cont = min(1.0, max(0.0, cont + at))
    return ad / total, ap / total, ar / total, at / total, cont, R


@shared
def is_delta(mats, m, cos_fix, mitsuba=True):
    """True when the vertex scatters only specularly (no connection or merging possible)."""
    p_diffuse, p_glossy, p_reflect, p_refract, cont, R = lobe_probabilities(
        mats, m, cos_fix, mitsuba
    )
    return p_diffuse == 0.0 and p_glossy == 0.0


@shared
def continuation(mats, m, n, w_fix, mitsuba=True):
    """The Russian-roulette continuation probability at vertex (m, n, w_fix)."""
    nx, ny, nz = n
    wfx, wfy, wfz = w_fix
    return lobe_probabilities(mats, m, nx * wfx + ny * wfy + nz * wfz, mitsuba)[4]


@shared
def evaluate(mats, m, n, w_fix, w_gen, mitsuba=True):
    """(f_r, f_g, f_b, |cos_gen|, pdf_forward, pdf_reverse) for the non-specular lobes."""
    nx, ny, nz = n
    wfx, wfy, wfz = w_fix
    p_diffuse, p_glossy, _, _, _, _ = lobe_probabilities(
        mats, m, nx * wfx + ny * wfy + nz * wfz, mitsuba
    )
    return evaluate_lobes(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen, mitsuba)


@shared
def evaluate_lobes(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen, mitsuba=True):
    """evaluate() with the non-delta lobe probabilities of (m, w_fix) given (lobe_probabilities'
    first two: diffuse and Phong, or a Mitsuba model's diffuse and glossy): a vertex evaluated
    against many directions (merging, connections) computes them once. Camera sub-paths
    (radiance)."""
    if mats[m, M_TYPE] != 0.0:
        return if_present(
            mitsuba,
            _other_evaluate,
            (mats, m, p_diffuse, p_glossy, n, w_fix, w_gen, False),
            _BLACK,
        )
    return _smallvcm_evaluate(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen)


@nb.njit(cache=True, inline="always")
def _smallvcm_evaluate(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen):
    nx, ny, nz = n
    wfx, wfy, wfz = w_fix
    wgx, wgy, wgz = w_gen
    cos_fix = nx * wfx + ny * wfy + nz * wfz
    cos_gen = nx * wgx + ny * wgy + nz * wgz
    if cos_fix * cos_gen <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    fr = fg = fb = 0.0
    pdf_f = pdf_r = 0.0
    if p_diffuse > 0.0:
        fr += mats[m, M_KD] * INV_PI
        fg += mats[m, M_KD + 1] * INV_PI
        fb += mats[m, M_KD + 2] * INV_PI
        pdf_f += p_diffuse * abs(cos_gen) * INV_PI
        pdf_r += p_diffuse * abs(cos_fix) * INV_PI
    if p_glossy > 0.0:
        # Phong lobe about the mirror direction of w_fix: rho (n+2)/(2 pi) max(0, <r, w_gen>)^n
        rx, ry, rz = 2.0 * cos_fix * nx - wfx, 2.0 * cos_fix * ny - wfy, 2.0 * cos_fix * nz - wfz
        dot_r = rx * wgx + ry * wgy + rz * wgz
        if dot_r > EPS_PHONG:
            e = mats[m, M_EXP]
            lobe = (e + 2.0) * 0.5 * INV_PI * dot_r**e
            fr += mats[m, M_KS] * lobe
            fg += mats[m, M_KS + 1] * lobe
            fb += mats[m, M_KS + 2] * lobe
            p = p_glossy * power_cosine_pdf(dot_r, e)  # symmetric in w_fix and w_gen
            pdf_f += p
            pdf_r += p
    return fr, fg, fb, abs(cos_gen), pdf_f, pdf_r


@shared
def evaluate_light(mats, m, n, w_fix, w_gen, mitsuba=True):
    """evaluate() at a light sub-path's vertex: the adjoint BSDF (it differs from evaluate only for
    rough refraction, whose radiance form has eta_o^2; microfacet.py)."""
    if mats[m, M_TYPE] != 0.0:
        return if_present(mitsuba, _mitsuba_adjoint, (mats, m, n, w_fix, w_gen), _BLACK)
    return evaluate(mats, m, n, w_fix, w_gen, mitsuba)


@nb.njit(cache=True, inline="always")
def _mitsuba_adjoint(mats, m, n, w_fix, w_gen):
    nx, ny, nz = n
    wfx, wfy, wfz = w_fix
    p_diffuse, p_glossy, _, _, _, _ = _other_lobes(mats, m, nx * wfx + ny * wfy + nz * wfz)
    return _other_evaluate(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen, True)


@shared
def pdf(mats, m, n, w_fix, w_gen, reverse, mitsuba=True):
    """Solid-angle pdf of sampling w_gen from w_fix (or w_fix from w_gen if reverse), non-specular
    lobes."""
    r = evaluate(mats, m, n, w_fix, w_gen, mitsuba)
    return r[5] if reverse else r[4]


@shared
def sample(mats, m, n, w_fix, from_light, u, mitsuba=True):
    """Sample w_gen from the three uniform numbers u = (u1, u2, u3). Returns a BsdfSample
    (sampling.py): f is the BSDF value (specular lobes pre-divided by |cos_gen|, so that
    f |cos| / pdf is the lobe's weight); pdf includes the lobe selection probability; event is
    EVENT_NONE when nothing was sampled."""
    zero = BsdfSample((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, EVENT_NONE)
    if mats[m, M_TYPE] != 0.0:
        return if_present(mitsuba, _other_sample, (mats, m, n, w_fix, from_light, u), zero)
    return _smallvcm_sample(mats, m, n, w_fix, from_light, u)


@nb.njit(cache=True, inline="always")
def _smallvcm_sample(mats, m, n, w_fix, from_light, u):
    zero = BsdfSample((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, EVENT_NONE)
    nx, ny, nz = n
    wfx, wfy, wfz = w_fix
    u1, u2, u3 = u
    cos_fix = nx * wfx + ny * wfy + nz * wfz
    p_diffuse, p_glossy, p_reflect, p_refract, cont, R = _smallvcm_lobes(mats, m, cos_fix)
    if u3 < p_diffuse + p_glossy:
        if u3 < p_diffuse:
            lx, ly, lz = cosine_hemisphere(u1, u2)
            if cos_fix < 0.0:
                lz = -lz
            wgx, wgy, wgz = to_world(lx, ly, lz, nx, ny, nz)
            event = EVENT_DIFFUSE
        else:
            rx, ry, rz = (
                2.0 * cos_fix * nx - wfx,
                2.0 * cos_fix * ny - wfy,
                2.0 * cos_fix * nz - wfz,
            )
            lx, ly, lz = power_cosine_hemisphere(u1, u2, mats[m, M_EXP])
            wgx, wgy, wgz = to_world(lx, ly, lz, rx, ry, rz)
            event = EVENT_PHONG
        fr, fg, fb, c, pdf_f, pdf_r = _smallvcm_evaluate(
            mats, m, p_diffuse, p_glossy, n, w_fix, (wgx, wgy, wgz)
        )
        if pdf_f <= 0.0 or c < EPS_COSINE:
            return zero
        return BsdfSample((fr, fg, fb), (wgx, wgy, wgz), pdf_f, c, event)
    if u3 < p_diffuse + p_glossy + p_reflect:
        wgx, wgy, wgz = 2.0 * cos_fix * nx - wfx, 2.0 * cos_fix * ny - wfy, 2.0 * cos_fix * nz - wfz
        c = abs(cos_fix)
        if c < EPS_COSINE:
            return zero
        k = R / c
        return BsdfSample(
            (k * mats[m, M_KM], k * mats[m, M_KM + 1], k * mats[m, M_KM + 2]),
            (wgx, wgy, wgz),
            p_reflect,
            c,
            EVENT_REFLECT,
        )
    if p_refract <= 0.0:
        return zero
    ior = mats[m, M_IOR]
    if cos_fix < 0.0:  # inside the medium, leaving it
        eta, ci, sign = ior, -cos_fix, -1.0
    else:
        eta, ci, sign = 1.0 / ior, cos_fix, 1.0
    sin_t2 = eta * eta * (1.0 - ci * ci)
    if sin_t2 >= 1.0:
        return zero  # total internal reflection: R = 1 so p_refract = 0; kept for safety
    ct = math.sqrt(1.0 - sin_t2)
    # w_gen = -eta w_fix + (eta cos_i - cos_t) n, on the far side of the surface
    a = eta * ci - ct
    wgx = -eta * wfx + sign * a * nx
    wgy = -eta * wfy + sign * a * ny
    wgz = -eta * wfz + sign * a * nz
    if ct < EPS_COSINE:
        return zero
    k = (1.0 - R) / ct
    if not from_light:
        k *= eta * eta  # radiance compresses entering a denser medium
    return BsdfSample((k, k, k), (wgx, wgy, wgz), p_refract, ct, EVENT_REFRACT)


# --- Mitsuba 3's mask (its bsdfs/mask.cpp, read for its conventions): with probability opacity
# the row's own BSDF, else a null lobe that passes the ray on unchanged (a delta transmission
# w_gen = -w_fix of weight 1). Its non-delta lobes are the BSDF's scaled by opacity (f, both pdfs
# and the lobe probabilities); the pass-through is a delta lobe (EVENT_PASS): no connection or
# merging through it, and MIS treats it as specular. These functions sit behind the Mitsuba branch
# (M_TYPE != T_SMALLVCM; a masked SmallVCM row has T_MASKED_SMALLVCM), so a scene without
# Mitsuba rows compiles none of them, and unmasked Mitsuba rows pay one test of M_MASKED.


@nb.njit(cache=True, inline="always")
def _other_lobes(mats, m, cos_fix):
    """lobe_probabilities of a non-SmallVCM row: Mitsuba's models, or a masked row: its BSDF's
    lobes times opacity, the pass-through (a delta transmission) counted in p_refract, and a
    continuation of opacity times the BSDF's plus 1 - opacity (a convex mix: never above one)."""
    if mats[m, M_MASKED] == 0.0:
        return microfacet.lobes(mats, m, cos_fix)
    a = mats[m, M_OPACITY]
    pd, pg, pr, pt, cont, R = _nested_lobes(mats, m, cos_fix)
    return a * pd, a * pg, a * pr, a * pt + (1.0 - a), a * cont + (1.0 - a), R


@nb.njit(cache=True, inline="always")
def _nested_lobes(mats, m, cos_fix):
    if mats[m, M_TYPE] == T_MASKED_SMALLVCM:
        return _smallvcm_lobes(mats, m, cos_fix)
    return microfacet.lobes(mats, m, cos_fix)


@nb.njit(cache=True, inline="always")
def _other_evaluate(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen, from_light):
    """evaluate_lobes of a non-SmallVCM row. A masked row's p_diffuse, p_glossy are _other_lobes',
    opacity times its BSDF's: divided back for the BSDF, whose f and pdfs are then scaled."""
    if mats[m, M_MASKED] == 0.0:
        return microfacet.evaluate(mats, m, p_diffuse, p_glossy, n, w_fix, w_gen, from_light)
    a = mats[m, M_OPACITY]
    if a <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    pd, pg = p_diffuse / a, p_glossy / a
    if mats[m, M_TYPE] == T_MASKED_SMALLVCM:
        fr, fg, fb, c, pf, pr = _smallvcm_evaluate(mats, m, pd, pg, n, w_fix, w_gen)
    else:
        fr, fg, fb, c, pf, pr = microfacet.evaluate(mats, m, pd, pg, n, w_fix, w_gen, from_light)
    return a * fr, a * fg, a * fb, c, a * pf, a * pr


@nb.njit(cache=True, inline="always")
def _other_sample(mats, m, n, w_fix, from_light, u):
    """sample of a non-SmallVCM row. A masked row samples its BSDF where u3 < opacity (u3 rescaled
    to [0, 1) for it), with f and pdf scaled by opacity, else the pass-through: w_gen = -w_fix,
    pdf 1 - opacity, f (1 - opacity) / |cos| (a delta lobe's convention), so its weight is 1."""
    if mats[m, M_MASKED] == 0.0:
        return microfacet.sample(mats, m, n, w_fix, from_light, u)
    a = mats[m, M_OPACITY]
    u1, u2, u3 = u
    wfx, wfy, wfz = w_fix
    if u3 < a:
        if mats[m, M_TYPE] == T_MASKED_SMALLVCM:
            s = _smallvcm_sample(mats, m, n, w_fix, from_light, (u1, u2, u3 / a))
        else:
            s = microfacet.sample(mats, m, n, w_fix, from_light, (u1, u2, u3 / a))
        (fr, fg, fb), w, p, c, event = s
        return BsdfSample((a * fr, a * fg, a * fb), w, a * p, c, event)
    c = abs(n[0] * wfx + n[1] * wfy + n[2] * wfz)
    if c == 0.0:
        return BsdfSample((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, EVENT_NONE)
    k = (1.0 - a) / c
    return BsdfSample((k, k, k), (-wfx, -wfy, -wfz), 1.0 - a, c, EVENT_PASS)
