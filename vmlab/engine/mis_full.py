"""Non-recursive MIS: every technique's weight from a path's full density lists.

The recursive dVCM / dVC / dVM of mis.py fold the sum over techniques into three numbers
per vertex, which works because every technique's density is a product of per-vertex
factors. Correlation-aware MIS (Grittmann, Georgiev and Slusallek, "Correlation-Aware
Multiple Importance Sampling for Bidirectional Rendering Algorithms", EG 2021) scales each
merge's density by a factor that depends on the whole path, so it does not fold; here the
weights are evaluated from the lists themselves, in the convention of tests/oracle.py
(whose docstring defines them):

    p_light[i]   density with which the light sub-path makes x_i   (i = 0 .. k-1)
    p_camera[i]  density with which the camera sub-path makes x_i  (i = 0 .. k-1)
    p_nee        density with which next-event estimation picks x_0
    spec[i]      x_i scatters only specularly (0 and k: the light and the camera, False)

of a path x_0 (light) .. x_k (camera). Technique densities (Veach's s light vertices and the
products of tests/oracle.py):

    s = 0      prod p_camera[0 .. k-1]
    s = 1      p_nee prod p_camera[1 .. k-1]
    s >= 2     prod p_light[0 .. s-1] prod p_camera[s .. k-1]       (s = k: N_light samples)
    merge j    prod p_light[0 .. j] prod p_camera[j .. k-1] pi r^2   (N_light samples)

and w_T = (n_T p_T)^beta / sum_U (n_U p_U)^beta over the enabled techniques U that can build
the path (the balance and power heuristics, Veach 1997, ch. 9), in log space so that long paths
do not underflow.

Correlation-aware weights (balance heuristic, beta = 1) replace n_U p_U of a merge at x_j
by n_U p_U c_j, c_j = cam / (cam + light - cam light), where cam = prod_{i=j}^{k-1}
min(1, p_camera[i] A) and light = prod_{i=1}^{j} min(1, p_light[i] A): the probabilities
that another camera (light) sub-path passes through discs of area A around this path's
vertices, so c_j is the share of the merges' light sub-paths that are not shared with the
camera prefix, and the N_light merges at x_j count as about N_light c_j independent samples.
A = pi r_c^2 with r_c = d_1 tan(1 degree), d_1 the primary hit's distance from the camera;
c_j >= 1 / N_light (a merge is never worth less than one sample); c = 1 at the primary hit
x_{k-1} (its merges share no camera prefix but the pinhole). These are the paper's
heuristic as its authors implement it (EfficiencyAwareMIS, CorrelAwareVcm.cs; equation
numbers of the paper itself are not checked here, see docs/engine.md). Two choices differ
from that code and are ours: a specular vertex's factor is 1 (its density is a Dirac
delta, min(1, inf A) = 1; its lobe probability is not an area density), and the light
product starts at x_1 without an extra factor A for the emitter (that code multiplies one
in, marked as provisional there). Every c_j > 0, and the weights are normalised over the
same corrected densities, so they remain a partition of unity over the enabled techniques
and the estimator stays unbiased.

A user's heuristic (vmlab/extend/heuristics.py, docs/extending.md) takes the place of that
weighting: `row_techniques` lays out the techniques of the path, and the heuristic, a C function
of signature HEURISTIC (a numba.cfunc, passed in FullMis.heuristic), returns the weight of the one
that sampled it. The kernels call it through its address, so they are compiled (and cached) once
for every user heuristic; renders without one (FullMis.heuristic None) compile none of it.
"""

import math
from collections import namedtuple

import numba as nb
import numpy as np
from numba import types
from numba.extending import overload

from ..kernels import lights
from ..kernels.rng import D_LIGHT_PICK, LIGHT_STREAM, rand
from ..layout import L_SPHERE, L_TYPE

HEURISTICS = ("power", "balance", "correlation")
CORRELATION_TAN = math.tan(math.pi / 180.0)  # r_c = d_1 tan(1 degree)

# A user's MIS heuristic: heuristic(log_np, enabled, kind, sampled) -> the weight of technique
# `sampled` of a path of length k, every array of length 2k in row_weights' order (s = 0 .. k at
# index s, the merge at x_j at k + j): log_np the technique's log(n_T p_T) (-inf: it cannot build
# the path), enabled whether it can and its class is enabled, kind its class (the index in
# params.TECHNIQUES: S0, NEE, CONN, LT, MERGE).
HEURISTIC = types.float64(types.float64[::1], types.boolean[::1], types.int64[::1], types.int64)
S0, NEE, CONN, LT, MERGE = range(5)


@nb.njit(cache=True)
def correlation_area(primary_distance):
    """A = pi r_c^2 with r_c = d_1 tan(1 degree) (the disc of the correlation probabilities)."""
    r = primary_distance * CORRELATION_TAN
    return math.pi * r * r


# The kernels call row_weights on rows of per-queue-row scratch arrays (MisScratch): stage kernels
# allocate nothing. path_weights is the one-path form the tests call.
MisScratch = namedtuple(
    "MisScratch",
    [
        "pl",
        "pc",  # (m, w) the path's p_light and p_camera, i = 0 .. k-1
        "spec",  # (m, w) bool spec[i], i = 0 .. k
        "lsum",
        "csum",  # (m, w) prefix sums of log p_light, suffix sums of log p_camera; csum also
        # holds cam of c_j
        "out",  # (m, w) log(n_T p_T), then the weights (order of row_weights)
        "on",  # (m, w) bool: the technique can build the path and its class is enabled
        "kind",  # (m, w) the technique's class (S0 .. MERGE), for a user's heuristic
    ],
)


def mis_scratch(m, max_len):
    """Scratch for m queue rows and paths of up to max_len segments (every row holds one path at a
    time)."""
    w = 2 * max_len + 4
    return MisScratch(
        pl=np.zeros((m, w)),
        pc=np.zeros((m, w)),
        spec=np.zeros((m, w), np.bool_),
        lsum=np.zeros((m, w)),
        csum=np.zeros((m, w)),
        out=np.zeros((m, w)),
        on=np.zeros((m, w), np.bool_),
        kind=np.zeros((m, w), np.int64),
    )


@nb.njit(cache=True, inline="always")
def _log(x):
    return math.log(x) if x > 0.0 else -math.inf


@nb.njit(cache=True)
def correlation_factor(ms, r, k, j, area, n_light):
    """c_j of the module docstring for the path in row r of ms: cam over x_j .. x_{k-1}, light over
    x_1 .. x_j."""
    if j == k - 1:
        return 1.0
    cam = 1.0
    for i in range(j, k):
        cam *= 1.0 if ms.spec[r, i] else min(1.0, ms.pc[r, i] * area)
    light = 1.0
    for i in range(1, j + 1):
        light *= 1.0 if ms.spec[r, i] else min(1.0, ms.pl[r, i] * area)
    if cam == 0.0 and light == 0.0:
        return 1.0
    return max(cam / (cam + light - cam * light), 1.0 / n_light)


@nb.njit(cache=True)
def row_techniques(ms, r, k, p_nee, n_light, radius, enabled, forced_s0):
    """Every technique of the path in row r of ms (pl, pc, spec filled for i < k), in row_weights'
    order: log(n_T p_T) into ms.out[r] (-inf where it cannot build the path: a connection or merge
    at a specular vertex, a zero density) and ms.on[r], whether it can and its class is enabled
    (enabled: the switches (en_s0, en_nee, en_conn, en_lt, en_merge), 1.0 / 0.0 as in Params;
    forced_s0: a purely specular camera path, which only s = 0 can build, counts it whatever the
    set)."""
    en_s0, en_nee, en_conn, en_lt, en_merge = enabled
    pl, pc, spec, lsum, csum, out, on = ms.pl, ms.pc, ms.spec, ms.lsum, ms.csum, ms.out, ms.on
    spec[r, 0] = spec[r, k] = False  # the light's and the camera's own vertices
    lsum[r, 0] = 0.0
    for i in range(k):
        lsum[r, i + 1] = lsum[r, i] + _log(pl[r, i])
    csum[r, k] = 0.0
    for i in range(k - 1, -1, -1):
        csum[r, i] = csum[r, i + 1] + _log(pc[r, i])
    for t in range(2 * k):
        out[r, t] = -math.inf
        on[r, t] = False
    out[r, 0] = csum[r, 0]
    on[r, 0] = en_s0 > 0.0 or forced_s0
    if k >= 2:
        if not spec[r, 1]:
            out[r, 1] = _log(p_nee) + csum[r, 1]
            on[r, 1] = en_nee > 0.0
        for s in range(2, k + 1):
            if spec[r, s - 1] or spec[r, s]:
                continue  # a connection's ends scatter non-specularly
            if s == k:
                out[r, s] = math.log(n_light) + lsum[r, k]
                on[r, s] = en_lt > 0.0
            else:
                out[r, s] = lsum[r, s] + csum[r, s]
                on[r, s] = en_conn > 0.0
        log_eta = math.log(math.pi * radius * radius * n_light)
        for j in range(1, k):
            if not spec[r, j]:
                out[r, k + j] = log_eta + lsum[r, j + 1] + csum[r, j]
                on[r, k + j] = en_merge > 0.0
    for t in range(2 * k):
        on[r, t] = on[r, t] and out[r, t] > -math.inf


@nb.njit(cache=True)
def row_weights(ms, r, k, p_nee, n_light, radius, enabled, forced_s0, beta, correl_area):
    """Every technique's weight for the path in row r of ms (pl, pc, spec filled for i < k) into
    ms.out[r]: s = 0 .. k at out[r, s], the merge at x_j at out[r, k + j] (j = 1 .. k-1). The power
    heuristic of exponent beta over the enabled techniques that can build the path
    (row_techniques), with the merges corrected for correlation when correl_area > 0 (A of the
    module docstring; the paper's heuristic takes beta = 1). Disabled and impossible techniques
    get 0."""
    row_techniques(ms, r, k, p_nee, n_light, radius, enabled, forced_s0)
    out, on = ms.out, ms.on
    for t in range(2 * k):
        if not on[r, t]:
            out[r, t] = -math.inf
    if correl_area > 0.0:
        for j in range(1, k):
            if on[r, k + j]:
                out[r, k + j] += math.log(correlation_factor(ms, r, k, j, correl_area, n_light))
    top = -math.inf
    for t in range(2 * k):
        out[r, t] *= beta
        top = max(top, out[r, t])
    if top == -math.inf:
        for t in range(2 * k):
            out[r, t] = 0.0
        return
    z = 0.0
    for t in range(2 * k):
        out[r, t] = math.exp(out[r, t] - top)
        z += out[r, t]
    for t in range(2 * k):
        out[r, t] /= z


@nb.njit(cache=True)
def row_kinds(ms, r, k):
    """ms.kind[r]: each technique's class, in row_weights' order (s = k is light tracing)."""
    for t in range(2 * k):
        ms.kind[r, t] = S0 if t == 0 else LT if t == k else NEE if t == 1 else CONN
        if t > k:
            ms.kind[r, t] = MERGE


def path_weights(
    p_light, p_camera, p_nee, spec, n_light, radius, enabled, forced_s0, beta, correl_area=0.0
):
    """row_weights of one path given as lists (the oracle's densities): its 2k weights, in
    row_weights' order. enabled: the five technique switches (s0, nee, conn, lt, merge) as
    numbers."""
    k = len(p_light)
    ms = mis_scratch(1, k)
    ms.pl[0, :k], ms.pc[0, :k], ms.spec[0, : k + 1] = p_light, p_camera, spec
    row_weights(
        ms,
        0,
        k,
        float(p_nee),
        float(n_light),
        float(radius),
        tuple(map(float, enabled)),
        bool(forced_s0),
        float(beta),
        float(correl_area),
    )
    return ms.out[0, : 2 * k].copy()


def path_techniques(p_light, p_camera, p_nee, spec, n_light, radius, enabled, forced_s0):
    """(log_np, enabled, kind) of one path given as lists: what a user's heuristic is called with
    (HEURISTIC), from row_techniques and row_kinds."""
    k = len(p_light)
    ms = mis_scratch(1, k)
    ms.pl[0, :k], ms.pc[0, :k], ms.spec[0, : k + 1] = p_light, p_camera, spec
    row_techniques(
        ms,
        0,
        k,
        float(p_nee),
        float(n_light),
        float(radius),
        tuple(map(float, enabled)),
        bool(forced_s0),
    )
    row_kinds(ms, 0, k)
    return ms.out[0, : 2 * k].copy(), ms.on[0, : 2 * k].copy(), ms.kind[0, : 2 * k].copy()


# --------------------------------------------------------------------------------------------
# The renderer's side: a technique's path assembled from the two sub-paths' SubPathPdfs
# (state.py; vertex v of a light sub-path is x_v, depth d of a camera sub-path is x_{k-d})
# plus the densities only the technique itself knows (those at its junction), then weighed.
# --------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def fill_light(ms, r, lh, lp, a):
    """x_0 .. x_a from light sub-path lp: p_light of each, p_camera of x_0 .. x_{a-2}, and
    specularity."""
    for i in range(a + 1):
        ms.pl[r, i] = lh.fwd[lp, i]
        ms.spec[r, i] = lh.spec[lp, i] if 0 < i < a else False
    for i in range(a - 1):
        ms.pc[r, i] = lh.rev[lp, i]


@nb.njit(cache=True, inline="always")
def fill_camera(ms, r, ch, p, k, j0):
    """x_{j0} .. x_{k-1} from camera sub-path p (x_i at depth k - i): p_camera of each, p_light of
    x_{j0+2} .. x_{k-1}, and specularity (x_{j0}, the junction, scatters non-specularly)."""
    for i in range(j0, k):
        ms.pc[r, i] = ch.fwd[p, k - i]
        ms.spec[r, i] = ch.spec[p, k - i] if i > j0 else False
    for i in range(j0 + 2, k):
        ms.pl[r, i] = ch.rev[p, k - i]


def weigh(heuristic, ms, r, k, t, p_nee, params, forced_s0, dist1):
    """Weight of technique t (row_weights' order) of the path in row r: a user's heuristic's where
    FullMis.heuristic holds one, else params.mis_mode's; decided by its type when a kernel is
    compiled (None: no code of the user's path)."""
    if heuristic is None:
        return _weigh(ms, r, k, t, p_nee, params, forced_s0, dist1)
    return _weigh_user(heuristic, ms, r, k, t, p_nee, params, forced_s0)


@overload(weigh)
def _weigh_by_type(heuristic, ms, r, k, t, p_nee, params, forced_s0, dist1):
    if isinstance(heuristic, types.NoneType):
        return lambda heuristic, ms, r, k, t, p_nee, params, forced_s0, dist1: _weigh(
            ms, r, k, t, p_nee, params, forced_s0, dist1
        )
    return lambda heuristic, ms, r, k, t, p_nee, params, forced_s0, dist1: _weigh_user(
        heuristic, ms, r, k, t, p_nee, params, forced_s0
    )


@nb.njit(cache=True)
def _weigh_user(heuristic, ms, r, k, t, p_nee, params, forced_s0):
    """The user's heuristic (a HEURISTIC cfunc) on the techniques of the path in row r."""
    row_techniques(
        ms,
        r,
        k,
        p_nee,
        params.n_light,
        params.radius,
        (params.en_s0, params.en_nee, params.en_conn, params.en_lt, params.en_merge),
        forced_s0,
    )
    row_kinds(ms, r, k)
    n = 2 * k
    return heuristic(ms.out[r, :n], ms.on[r, :n], ms.kind[r, :n], t)


@nb.njit(cache=True, inline="always")
def _weigh(ms, r, k, t, p_nee, params, forced_s0, dist1):
    """Weight of technique t (row_weights' order) of the path in row r, under params.mis_mode."""
    correl = params.mis_mode == 2
    row_weights(
        ms,
        r,
        k,
        p_nee,
        params.n_light,
        params.radius,
        (params.en_s0, params.en_nee, params.en_conn, params.en_lt, params.en_merge),
        forced_s0,
        1.0 if correl else params.beta,
        correlation_area(dist1) if correl else 0.0,
    )
    return ms.out[r, t]


@nb.njit(cache=True, inline="always")
def w_connect_full(paths, p, lp, a, light_fwd_a, camera_fwd_a, light_rev_w, camera_rev_w, params):
    """s = a + 1 >= 2: light vertex x_a of light path lp connected to camera path p's vertex
    (depth plen). light_fwd_a: p_light of the camera vertex (area), camera_fwd_a: p_camera of x_a;
    the reverse pdfs (solid angle) give x_{a-1} and the camera vertex before it."""
    ms, lh, ch = paths.mis.scratch, paths.mis.light, paths.mis.own
    b = paths.plen[p]
    k = a + 1 + b
    fill_light(ms, p, lh, lp, a)
    fill_camera(ms, p, ch, p, k, a + 1)
    ms.pl[p, a + 1] = light_fwd_a
    ms.pc[p, a] = camera_fwd_a
    ms.pc[p, a - 1] = light_rev_w * lh.g[lp, a]
    if b >= 2:
        ms.pl[p, a + 2] = camera_rev_w * ch.g[p, b]
    return weigh(paths.mis.heuristic, ms, p, k, a + 1, lh.fwd[lp, 0], params, False, ch.dist1[p])


@nb.njit(cache=True, inline="always")
def w_merge_full(paths, p, lp, a, camera_fwd_w, camera_rev_w, params):
    """Merge of light vertex x_a (light path lp) at camera path p's vertex (depth plen): the
    camera's BSDF pdfs toward the light vertex's direction (fwd, giving x_{a-1}) and back (rev, the
    vertex before)."""
    ms, lh, ch = paths.mis.scratch, paths.mis.light, paths.mis.own
    b = paths.plen[p]
    k = a + b
    fill_light(ms, p, lh, lp, a)
    fill_camera(ms, p, ch, p, k, a)
    ms.pc[p, a - 1] = camera_fwd_w * lh.g[lp, a]
    if b >= 2:
        ms.pl[p, a + 1] = camera_rev_w * ch.g[p, b]
    return weigh(paths.mis.heuristic, ms, p, k, k + a, lh.fwd[lp, 0], params, False, ch.dist1[p])


@nb.njit(cache=True, inline="always")
def w_next_event_full(paths, p, bsdf_fwd_w, bsdf_rev_w, light, cos_to_light, dist, finite, params):
    """s = 1 at camera path p's vertex (depth plen), the arguments of mis.w_next_event (light a
    mis.NeeLight): the light point's nee density p_nee = pick direct_w cos_at_light / dist^2 (area;
    solid angle for infinite lights), its emission density of the camera vertex, and the BSDF's
    pdfs toward the light (x_0) and back."""
    pick_direct_w, emit_w, direct_w, cos_at_light = light
    ms, ch = paths.mis.scratch, paths.mis.own
    b = paths.plen[p]
    k = 1 + b
    fill_camera(ms, p, ch, p, k, 1)
    g0 = cos_at_light / (dist * dist) if finite else 1.0
    ms.pl[p, 0] = pick_direct_w * g0
    ms.pl[p, 1] = emit_w * cos_to_light / (direct_w * cos_at_light)
    ms.pc[p, 0] = bsdf_fwd_w * g0
    if b >= 2:
        ms.pl[p, 2] = bsdf_rev_w * ch.g[p, b]
    return weigh(paths.mis.heuristic, ms, p, k, 1, ms.pl[p, 0], params, False, ch.dist1[p])


@nb.njit(cache=True, inline="always")
def w_emission_full(paths, p, pdf_direct_a, pdf_emit_w, dist, finite, params):
    """s = 0: camera path p reaches a light (at depth plen, distance dist from the last vertex);
    pdf_direct_a: next event's density of the point (area, solid angle for infinite lights),
    pdf_emit_w: the emission density of the ray (both with the light's selection), as mis.w_emission
    takes them."""
    ms, ch = paths.mis.scratch, paths.mis.own
    k = paths.plen[p]
    fill_camera(ms, p, ch, p, k, 0)
    ms.pl[p, 0] = pdf_direct_a
    ms.pl[p, 1] = (
        pdf_emit_w
        / pdf_direct_a
        * (paths.mis.own.cos_out[p] / (dist * dist) if finite else paths.mis.own.cos_out[p])
    )
    return weigh(paths.mis.heuristic, ms, p, k, 0, pdf_direct_a, params, paths.spec[p], ch.dist1[p])


@nb.njit(cache=True, inline="always")
def w_light_trace_full(paths, i, light_rev_w, camera_pdf_a, dist, params):
    """t = 1 from light path i's vertex (x_a, a = plen): camera_pdf_a, the camera's area density of
    it; light_rev_w, the reverse pdf that gives x_{a-1}. The correlation disc's distance is the
    camera's."""
    ms, lh = paths.mis.scratch, paths.mis.own
    a = paths.plen[i]
    k = a + 1
    fill_light(ms, i, lh, i, a)
    ms.pc[i, a] = camera_pdf_a
    ms.pc[i, a - 1] = light_rev_w * lh.g[i, a]
    return weigh(paths.mis.heuristic, ms, i, k, k, lh.fwd[i, 0], params, False, dist)


# --------------------------------------------------------------------------------------------
# Recording the sub-paths' densities (Params.mis_mode > 0): the same quantities the recursion
# folds (tech. rep. (31)-(36), (53)-(55)), kept per vertex in ps.mis.own (state.SubPathPdfs).
# --------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def record_emit(scene, paths, i, l, pick, u1, u2, u3, u4):
    """Light path i left light l (drawn with probability pick) from lights.emit(u1 .. u4), as
    lightpass.start_light_path did: fwd[0] = directPdfA (next event's density of x_0; for a sphere
    light completed at the first hit), pend = emissionPdfW (position and direction),
    cos_out = cosAtLight."""
    h = paths.mis.own
    r = lights.emit(scene, l, u1, u2, u3, u4)
    h.fwd[i, 0], h.pend[i], h.cos_out[i] = r[10] * pick, r[9] * pick, r[11]
    h.spec[i, 0] = False


@nb.njit(cache=True, inline="always")
def record_hit(scene, params, paths, i, cos_hit, from_light):
    """Sub-path i has reached vertex v = plen (vertex.arrive): its density (the direction's pdf
    times |cos| / d^2) and the factor g that turns a reverse pdf at v into the area density of
    v - 1."""
    h = paths.mis.own
    v, t = paths.plen[i], paths.t[i]
    d2 = t * t
    if v == 1 and from_light:
        l = lights.pick_light(
            scene.light_cdf, rand(params.seed, params.iteration, LIGHT_STREAM + i, D_LIGHT_PICK)
        )
        if paths.finite[i]:
            if (
                int(scene.lights[l, L_TYPE]) == L_SPHERE
            ):  # emit gave cosAtLight for directPdfA: the cone's pdf at x_1
                h.fwd[i, 0] *= (
                    lights.sphere_direct_pdf(
                        scene.lights, l, paths.pos[i, 0], paths.pos[i, 1], paths.pos[i, 2]
                    )
                    / d2
                )
            h.fwd[i, 1] = h.pend[i] * cos_hit / (d2 * h.fwd[i, 0])
            g = h.cos_out[i] / d2
        else:
            # the first segment of an infinite light is in solid angle already (tech. rep. Sec. 5.1)
            h.fwd[i, 1] = h.pend[i] * cos_hit / h.fwd[i, 0]
            g = 1.0
        # no camera ray hits a delta light
        h.g[i, 1] = 0.0 if lights.is_delta_light(scene.lights, l) else g
    else:
        h.fwd[i, v] = h.pend[i] * cos_hit / d2
        h.g[i, v] = h.cos_out[i] / d2
        if v == 1:
            h.dist1[i] = t


@nb.njit(cache=True)
def record_scatter(paths, i, specular, pdf, pdf_rev, cont, cos_out, w):
    """vertex.continue_path, at sub-path i's vertex v, before roulette: the sampled direction w's
    (x, y, z) pdf and the reverse pdf (both with roulette); the reverse pdf gives vertex v - 1's
    density from the other side, so it is kept even if roulette ends the path here. A specular
    scattering keeps 1 for both: its lobe probability cancels in every weight (the recursion drops
    it too, mis.on_scatter). Densities convert with the geometric cosine (cos_out is the shading
    one where ns != n)."""
    h, v = paths.mis.own, paths.plen[i]
    wx, wy, wz = w
    if (
        paths.ns[i, 0] != paths.n[i, 0]
        or paths.ns[i, 1] != paths.n[i, 1]
        or paths.ns[i, 2] != paths.n[i, 2]
    ):
        cos_out = abs(paths.n[i, 0] * wx + paths.n[i, 1] * wy + paths.n[i, 2] * wz)
    fwd, rev = (1.0, 1.0) if specular else (pdf * cont, pdf_rev * cont)
    h.rev[i, v - 1] = rev * h.g[i, v]
    h.spec[i, v] = specular
    h.pend[i], h.cos_out[i] = fwd, cos_out
