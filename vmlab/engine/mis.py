"""The recursive MIS of VCM: sub-path quantities and the weight of every technique.

Each light or camera sub-path vertex carries three quantities (Georgiev et al. 2012,
technical report "Implementing Vertex Connection and Merging", Sec. 4 and 5):

    dVCM  the next technique that would end the sub-path one vertex earlier
    dVC   the connection techniques further back (and s = 0 on the light side)
    dVM   the same, in the measure of merging

With them every technique's weight is O(1). The renderer's kernels call exactly these
functions, and tests/test_mis.py checks them against a brute-force path-space oracle.
`Mis(x) = x^beta`. Technique classes are switched off by zeroing their terms where they
enter the recursion, which renormalises the weights over the enabled techniques:
light dVCM is next-event (s = 1) at the first vertex and connection (s >= 2) later,
light dVC starts as s = 0; camera dVCM is light tracing (t = 1) at the first vertex and
connection later, except in an emission hit where it stands for next-event.
"""

import math
from collections import namedtuple

import numba as nb
import numpy as np

from .common import if_present, mis

# The light point next-event estimation drew (lights.illuminate), as the s = 1 weights read it:
# pick_direct_w the light's selection probability times direct_w, direct_w the solid-angle density
# of the point seen from the camera vertex, emit_w the light's emission density toward that vertex,
# cos_at_light the cosine there. numba passes it as its four doubles.
NeeLight = namedtuple("NeeLight", ["pick_direct_w", "emit_w", "direct_w", "cos_at_light"])


def constants(radius, n_light, beta, merging):
    """(vm_w, vc_w, vm_norm) of an iteration with merge radius r and n_light light paths:
    eta_VCM = pi r^2 N_light (tech. rep. (20)); vm_w = Mis(eta_VCM) weighs merging into the
    connection quantities and is 0 without merging, vc_w = Mis(1 / eta_VCM) the reverse
    (tech. rep. (38)-(47)); vm_norm = 1 / eta_VCM normalises the merging estimator
    (tech. rep. (18))."""
    eta = math.pi * radius * radius * n_light
    return (mis(eta, beta) if merging else 0.0), mis(1.0 / eta, beta), 1.0 / eta


@nb.njit(cache=True, inline="always")
def light_init(pdf_emit_w, pdf_direct_a, cos_light, delta, finite, params):
    """tech. rep. (31)-(33) with light selection folded into both pdfs: (dVCM, dVC, dVM)."""
    vcm = mis(pdf_direct_a / pdf_emit_w, params.beta) * params.en_nee
    if delta:
        vc = 0.0
    else:
        vc = mis((cos_light if finite else 1.0) / pdf_emit_w, params.beta) * params.en_s0
    return vcm, vc, vc * params.vc_w


@nb.njit(cache=True, inline="always")
def camera_init(camera_pdf_w, params):
    """tech. rep. (31)-(33) for the camera: dVCM = Mis(N_light / p_camera), dVC = dVM = 0."""
    return mis(params.n_light / camera_pdf_w, params.beta) * params.en_lt, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def on_hit(vcm, vc, vm, dist2, cos_hit, in_solid_angle, params):
    """tech. rep. (34)-(36), the part known once the ray has hit: area measure at the new vertex.
    `in_solid_angle` skips the distance for the first segment of an infinite light (Sec. 5.1)."""
    if not in_solid_angle:
        vcm *= mis(dist2, params.beta)
    inv = 1.0 / mis(max(cos_hit, 1e-300), params.beta)
    return vcm * inv, vc * inv, vm * inv


@nb.njit(cache=True, inline="always")
def camera_vcm(vcm, plen, params):
    """Camera dVCM with its technique class switched: light tracing at the first vertex, then
    connection."""
    return vcm if plen == 1 else vcm * params.en_conn


@nb.njit(cache=True, inline="always")
def on_scatter(vcm_masked, vc, vm, pdf_fwd, pdf_rev, cos_out, specular, params):
    """tech. rep. (34)-(36) before the ray is traced (non-specular) or (53)-(55) (specular).
    pdfs include the continuation probability. Returns the unmasked dVCM."""
    if specular:
        return 0.0, vc * mis(cos_out, params.beta), vm * mis(cos_out, params.beta)
    g = mis(cos_out / pdf_fwd, params.beta)
    r = mis(pdf_rev, params.beta)
    vc_new = g * (vc * r + vcm_masked + params.vm_w)
    vm_new = g * (vm * r + vcm_masked * params.vc_w + 1.0)
    return mis(1.0 / pdf_fwd, params.beta), vc_new, vm_new


@nb.njit(cache=True, inline="always")
def light_on_scatter(vcm, vc, vm, pdf_fwd, pdf_rev, cos_out, specular, params):
    """on_scatter on a light sub-path. From its second vertex on, dVCM stands for a
    connection (s >= 2), so it leaves masked by that technique's switch."""
    vcm_new, vc_new, vm_new = on_scatter(vcm, vc, vm, pdf_fwd, pdf_rev, cos_out, specular, params)
    return vcm_new * params.en_conn, vc_new, vm_new


@nb.njit(cache=True, inline="always")
def camera_on_scatter(vcm, vc, vm, plen, pdf_fwd, pdf_rev, cos_out, specular, params):
    """on_scatter on a camera sub-path of plen segments: dVCM enters masked by the technique
    its last vertex stands for (camera_vcm) and leaves unmasked."""
    return on_scatter(
        camera_vcm(vcm, plen, params), vc, vm, pdf_fwd, pdf_rev, cos_out, specular, params
    )


@nb.njit(cache=True, inline="always")
def w_emission(vcm, vc, pdf_direct_a, pdf_emit_w, params):
    """s = 0, a camera sub-path hits a light: tech. rep. (42)-(43), (37). pdfs include selection."""
    w_camera = (
        mis(pdf_direct_a, params.beta) * vcm * params.en_nee + mis(pdf_emit_w, params.beta) * vc
    )
    return 1.0 / (1.0 + w_camera)


# The weights with the iteration's own constants: the per-pixel ones below with every pixel's
# constants the iteration's (bit for bit the same: the light-tracing factor 1 divides exactly).


@nb.njit(cache=True, inline="always")
def w_next_event(vcm_masked, vc, bsdf_fwd_w, bsdf_rev_w, light, cos_to_light, params):
    """s = 1: tech. rep. (44)-(45), (37). light: a NeeLight; bsdf_fwd_w is 0 for delta lights;
    pdfs include roulette."""
    return w_next_event_px(
        vcm_masked, vc, bsdf_fwd_w, bsdf_rev_w, light, cos_to_light, params.vm_w, params
    )


@nb.njit(cache=True, inline="always")
def w_connect(
    light_vcm,
    light_vc,
    light_rev_w,
    camera_fwd_a,
    camera_vcm_masked,
    camera_vc,
    camera_rev_w,
    light_fwd_a,
    params,
):
    """s >= 2, t >= 2: tech. rep. (40)-(41), (37)."""
    return w_connect_px(
        light_vcm,
        light_vc,
        light_rev_w,
        camera_fwd_a,
        camera_vcm_masked,
        camera_vc,
        camera_rev_w,
        light_fwd_a,
        params.vm_w,
        params,
    )


@nb.njit(cache=True, inline="always")
def w_light_trace(light_vcm, light_vc, light_rev_w, camera_pdf_a, params):
    """t = 1: tech. rep. (46)-(47), (37); the camera's pdf counts all N_light light paths."""
    return w_light_trace_px(
        light_vcm, light_vc, light_rev_w, camera_pdf_a, params.vm_w, 1.0, params
    )


@nb.njit(cache=True, inline="always")
def w_merge(light_vcm, light_vm, camera_fwd_w, camera_vcm_masked, camera_vm, camera_rev_w, params):
    """Vertex merging: tech. rep. (38)-(39), (37). PPM uses no MIS (weight 1)."""
    return w_merge_px(
        light_vcm,
        light_vm,
        camera_fwd_w,
        camera_vcm_masked,
        camera_vm,
        camera_rev_w,
        params.vc_w,
        params,
    )


# Per-pixel merge factors. With a radius r_p of its own per pixel (SPPM radii) or a factor f on
# merging (variance-aware MIS), eta_p = pi r_p^2 N_light and the pair (vm_w, vc_w) become the
# camera path's pixel's. The sub-path quantities stay exact in O(1): tech. rep. (34)-(36) are
# affine in them, dVC = A + B vm_w and dVM = C + D vc_w, while dVCM never contains them. So each
# sub-path carries B (`vc_b`) and D (`vm_d`) beside dVC and dVM computed with the iteration's
# global (vm_w, vc_w); a technique evaluated for pixel p reads dVC + B (vm_w[p] - vm_w) and
# dVM + D (vc_w[p] - vc_w), which are exactly the quantities the recursion would have built with
# pixel p's values (and bit for bit today's when they are equal: the correction is 0.0).
# Uniform renders (every ordinary one) pay for none of it: they pass pm None and build their
# sub-path states without the coefficients (PathState.vc_b None), and common.if_present selects
# by those types, when a kernel is compiled, the code that reads the iteration's Params instead
# (the same values: pixel p's constants are the iteration's, and the correction is 0.0).


@nb.njit(cache=True, inline="always")
def _vm_w_at(pixel_mis, p):
    return pixel_mis.vm_w[p]


@nb.njit(cache=True, inline="always")
def _vc_w_at(pixel_mis, p):
    return pixel_mis.vc_w[p]


@nb.njit(cache=True, inline="always")
def _vc_at(state, i, vm_w_p, params):
    return pixel_vc(state.vc[i], state.vc_b[i], vm_w_p, params)


@nb.njit(cache=True, inline="always")
def _vm_at(state, i, vc_w_p, params):
    return pixel_vm(state.vm[i], state.vm_d[i], vc_w_p, params)


@nb.njit(cache=True, inline="always")
def vm_w_of(pixel_mis, p, params):
    """Pixel p's vm_w (pm: state.PixelMis, or None: the iteration's)."""
    return if_present(pixel_mis, _vm_w_at, (pixel_mis, p), params.vm_w)


@nb.njit(cache=True, inline="always")
def vc_w_of(pixel_mis, p, params):
    """Pixel p's vc_w (pm: state.PixelMis, or None: the iteration's)."""
    return if_present(pixel_mis, _vc_w_at, (pixel_mis, p), params.vc_w)


@nb.njit(cache=True, inline="always")
def vc_of(state, i, vm_w_p, params):
    """dVC of row i of sub-path state state (a PathState or LightVertices) for a pixel whose vm_w is
    vm_w_p: pixel_vc where state carries the coefficients, state.vc[i] where it does not
    (uniform)."""
    return if_present(state.vc_b, _vc_at, (state, i, vm_w_p, params), state.vc[i])


@nb.njit(cache=True, inline="always")
def vm_of(state, i, vc_w_p, params):
    """dVM of row i of state for a pixel whose vc_w is vc_w_p (as vc_of)."""
    return if_present(state.vm_d, _vm_at, (state, i, vc_w_p, params), state.vm[i])


@nb.njit(cache=True, inline="always")
def pixel_vc(vc, vc_b, vm_w_p, params):
    """dVC of a sub-path as pixel p's vm_w would have made it."""
    return vc + vc_b * (vm_w_p - params.vm_w)


@nb.njit(cache=True, inline="always")
def pixel_vm(vm, vm_d, vc_w_p, params):
    """dVM of a sub-path as pixel p's vc_w would have made it."""
    return vm + vm_d * (vc_w_p - params.vc_w)


@nb.njit(cache=True, inline="always")
def lt_of(pixel_mis, p):
    """Pixel p's factor on light tracing (1 without per-pixel factors)."""
    return if_present(pixel_mis, _lt_at, (pixel_mis, p), 1.0)


@nb.njit(cache=True, inline="always")
def _lt_at(pixel_mis, p):
    return pixel_mis.lt[p]


@nb.njit(cache=True, inline="always")
def affine_on_hit(vc_b, vm_d, cos_hit, params):
    """(B, D) through tech. rep. (34)-(36) at a hit: scaled as dVC and dVM are."""
    inv = 1.0 / mis(max(cos_hit, 1e-300), params.beta)
    return vc_b * inv, vm_d * inv


@nb.njit(cache=True, inline="always")
def affine_on_scatter(vcm_masked, vc_b, vm_d, pdf_fwd, pdf_rev, cos_out, specular, params):
    """(B, D) through on_scatter: dVC' = g (dVC r + dVCM + vm_w) gives B' = g (B r + 1);
    dVM' = g (dVM r + dVCM vc_w + 1) gives D' = g (D r + dVCM); specular (53)-(55) only scales."""
    if specular:
        return vc_b * mis(cos_out, params.beta), vm_d * mis(cos_out, params.beta)
    g = mis(cos_out / pdf_fwd, params.beta)
    r = mis(pdf_rev, params.beta)
    return g * (vc_b * r + 1.0), g * (vm_d * r + vcm_masked)


@nb.njit(cache=True, inline="always")
def w_next_event_px(vcm_masked, vc, bsdf_fwd_w, bsdf_rev_w, light, cos_to_light, vm_w_p, params):
    """s = 1 for pixel p (vm_w_p its vm_w; vc already pixel_vc; light a NeeLight): tech. rep.
    (44)-(45), (37)."""
    pick_direct_w, emit_w, direct_w, cos_at_light = light
    w_light = mis(bsdf_fwd_w / pick_direct_w, params.beta) * params.en_s0
    w_camera = mis(emit_w * cos_to_light / (direct_w * cos_at_light), params.beta) * (
        vm_w_p + vcm_masked + vc * mis(bsdf_rev_w, params.beta)
    )
    return 1.0 / (w_light + 1.0 + w_camera)


@nb.njit(cache=True, inline="always")
def w_connect_px(
    light_vcm,
    light_vc,
    light_rev_w,
    camera_fwd_a,
    camera_vcm_masked,
    camera_vc,
    camera_rev_w,
    light_fwd_a,
    vm_w_p,
    params,
):
    """s >= 2, t >= 2 for pixel p (both dVC already pixel_vc): tech. rep. (40)-(41), (37)."""
    w_light = mis(camera_fwd_a, params.beta) * (
        vm_w_p + light_vcm + light_vc * mis(light_rev_w, params.beta)
    )
    w_camera = mis(light_fwd_a, params.beta) * (
        vm_w_p + camera_vcm_masked + camera_vc * mis(camera_rev_w, params.beta)
    )
    return 1.0 / (w_light + 1.0 + w_camera)


@nb.njit(cache=True, inline="always")
def w_light_trace_px(light_vcm, light_vc, light_rev_w, camera_pdf_a, vm_w_p, lt_p, params):
    """t = 1 for pixel p, tech. rep. (46)-(47), (37): its vm_w, and lt_p, the factor on light
    tracing (the other techniques' terms are relative to it, so they are divided by it)."""
    w_light = mis(camera_pdf_a / params.n_light, params.beta) * (
        vm_w_p + light_vcm + light_vc * mis(light_rev_w, params.beta)
    )
    return 1.0 / (1.0 + w_light / lt_p)


@nb.njit(cache=True, inline="always")
def w_merge_px(
    light_vcm, light_vm, camera_fwd_w, camera_vcm_masked, camera_vm, camera_rev_w, vc_w_p, params
):
    """Vertex merging for pixel p (both dVM already pixel_vm): tech. rep. (38)-(39), (37)."""
    if params.ppm:
        return 1.0
    w_light = light_vcm * vc_w_p + light_vm * mis(camera_fwd_w, params.beta)
    w_camera = camera_vcm_masked * vc_w_p + camera_vm * mis(camera_rev_w, params.beta)
    return 1.0 / (w_light + 1.0 + w_camera)


def pixel_constants(radius2, n_light, beta, merging, merge_factor=1.0):
    """Per-pixel (vm_w, vc_w, vm_norm) arrays for radii^2 radius2: constants() per pixel, with the
    merge techniques' MIS terms scaled by merge_factor (variance-aware MIS: c_merge / c_connect)."""

    def power(x):  # common.mis on arrays
        return x * x if beta == 2.0 else (x if beta == 1.0 else x**beta)

    eta = np.pi * np.asarray(radius2, np.float64) * n_light
    f = np.broadcast_to(np.asarray(merge_factor, np.float64), eta.shape)
    vm_w = power(eta) * f if merging else np.zeros_like(eta)
    return vm_w, power(1.0 / eta) / f, 1.0 / eta
