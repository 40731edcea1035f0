"""Stage 1 of an iteration: trace the light sub-paths.

Wavefront: `emit` starts every path; then per bounce the accelerator answers one
batch of closest-hit queries, `light_hit` updates the MIS quantities at the new
vertex, stores it (if non-specular) and prepares its connection to the camera
(light tracing, t = 1), one batch of occlusion queries tests those connections,
`splat` adds the visible ones to the film, and `light_scatter` samples the next
ray. Finished paths are compacted away between bounces.

MIS quantities follow the VCM technical report (Georgiev et al. 2012):
initialisation eqs. (31)-(33), update on hit and scattering eqs. (34)-(36),
specular scattering eqs. (53)-(55). Technique classes are masked at creation:
dVCM at the first light vertex stands for next-event estimation (s = 1), later
ones for connections (s >= 2); dVC's initial term stands for s = 0.
"""
from collections import namedtuple

import numba as nb
import numpy as np

from ..accel import OFFSET_REL
from ..kernels import bsdf, lights
from ..kernels.camera import C_F, C_FWD, C_POS, world_to_raster
from ..kernels.rng import LIGHT_STREAM, rand
from ..kernels.sampling import EPS_COSINE
from ..mergegrid import build_grid
from ..parallel import parallel_for
from ..scene.scene import L_AREA, L_N, L_TYPE
from .common import layer_index, offset, surface
from .mis import light_init, light_on_scatter, on_hit, w_light_trace

LightVertices = namedtuple("LightVertices", [
    "pos", "n", "wi", "mat", "thr", "plen", "vcm", "vc", "vm", "path", "start"])

DIMS_PER_VERTEX = 8  # rng dimensions reserved per path vertex: a bounce's numbers never depend on others


def empty_vertices(n_light):
    return _vertex_arrays(0, n_light)


@nb.njit(cache=True, nogil=True)
def emit(lo, hi, sc, prm, o, d, thr, vcm, vc, vm, finite):
    """Sample each light sub-path's first ray and initialise its MIS quantities (tech. rep. (31)-(33))."""
    for i in range(lo, hi):
        path = LIGHT_STREAM + i
        l = lights.pick_light(sc.light_cdf, rand(prm.seed, prm.iteration, path, 0))
        pick = sc.light_pmf[l]
        r, g, b, ox, oy, oz, dx, dy, dz, pdf_e, pdf_d, cos_l = lights.emit(
            sc.lights, sc.bounds, l, rand(prm.seed, prm.iteration, path, 1), rand(prm.seed, prm.iteration, path, 2),
            rand(prm.seed, prm.iteration, path, 3), rand(prm.seed, prm.iteration, path, 4))
        pdf_e *= pick
        pdf_d *= pick
        if int(sc.lights[l, L_TYPE]) == L_AREA:  # leave the emitter's surface (accel.py explains the offset)
            eps = OFFSET_REL * max(abs(ox), abs(oy), abs(oz), 1e-30)
            ox += eps * sc.lights[l, L_N]
            oy += eps * sc.lights[l, L_N + 1]
            oz += eps * sc.lights[l, L_N + 2]
        o[i, 0], o[i, 1], o[i, 2] = ox, oy, oz
        d[i, 0], d[i, 1], d[i, 2] = dx, dy, dz
        thr[i, 0], thr[i, 1], thr[i, 2] = r / pdf_e, g / pdf_e, b / pdf_e
        finite[i] = lights.is_finite_light(sc.lights, l)
        vcm[i], vc[i], vm[i] = light_init(pdf_e, pdf_d, cos_l, lights.is_delta_light(sc.lights, l), finite[i], prm)


@nb.njit(cache=True, nogil=True)
def light_hit(lo, hi, sc, cam, prm, active, o, d, thr, vcm, vc, vm, plen, finite, t, prim, u, v, prim_eps,
              alive, store, vp, vn, vmat, lt_o, lt_d, lt_t, lt_c, lt_cu, lt_pix, lt_layer):
    """Process each active path's new hit: MIS update, vertex storage, connection to the camera (t = 1).

    Path state is indexed by path (i); store and the camera connection lt_* by queue position (k),
    lt_t[k] = 0 where there is none."""
    for k in range(lo, hi):
        i = active[k]
        store[k] = False
        lt_pix[k] = -1
        lt_t[k] = 0.0
        if prim[i] < 0:
            alive[i] = False
            continue
        # an emitter is a surface like any other here: its material decides (black absorbs)
        px, py, pz, nx, ny, nz, m, light = surface(sc, prim[i], o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1],
                                                   d[i, 2], t[i], u[i], v[i])
        cos_hit = abs(nx * d[i, 0] + ny * d[i, 1] + nz * d[i, 2])
        if cos_hit < EPS_COSINE:
            alive[i] = False
            continue
        # tech. rep. (34)-(36), the part known only after tracing; infinite lights' first
        # segment is in solid angle already (tech. rep. Sec. 5.1)
        vcm[i], vc[i], vm[i] = on_hit(vcm[i], vc[i], vm[i], t[i] * t[i], cos_hit, plen[i] == 1 and not finite[i], prm)
        wix, wiy, wiz = -d[i, 0], -d[i, 1], -d[i, 2]
        nx, ny, nz = bsdf.orient_normal(sc.mats, m, nx, ny, nz, wix, wiy, wiz)
        vp[i, 0], vp[i, 1], vp[i, 2] = px, py, pz
        vn[i, 0], vn[i, 1], vn[i, 2] = nx, ny, nz
        vmat[i] = m
        delta = bsdf.is_delta(sc.mats, m, nx * wix + ny * wiy + nz * wiz)
        if not delta:
            store[k] = prm.en_conn > 0.0 or prm.en_merge > 0.0
            if prm.en_lt > 0.0:
                _connect_to_camera(sc, cam, prm, i, k, px, py, pz, nx, ny, nz, m, wix, wiy, wiz, thr, vcm[i], vc[i],
                                   plen[i], prim_eps[prim[i]], lt_o, lt_d, lt_t, lt_c, lt_cu, lt_pix, lt_layer)
        if plen[i] + 2 > prm.max_len:  # the next vertex could make no path short enough
            alive[i] = False


@nb.njit(cache=True, inline="always")
def _connect_to_camera(sc, cam, prm, i, k, px, py, pz, nx, ny, nz, m, wix, wiy, wiz, thr, vcm, vc, plen, eps,
                       lt_o, lt_d, lt_t, lt_c, lt_cu, lt_pix, lt_layer):
    """Light tracing (t = 1), tech. rep. (46)-(47): weight against every technique with more camera vertices.
    Reads path i's throughput, writes the connection to row k."""
    dx, dy, dz = cam[C_POS] - px, cam[C_POS + 1] - py, cam[C_POS + 2] - pz
    cos_cam = -(cam[C_FWD] * dx + cam[C_FWD + 1] * dy + cam[C_FWD + 2] * dz)
    if cos_cam <= 0.0:
        return
    x, y, inside = world_to_raster(cam, px, py, pz)
    if not inside:
        return
    dist2 = dx * dx + dy * dy + dz * dz
    dist = np.sqrt(dist2)
    dx, dy, dz = dx / dist, dy / dist, dz / dist
    cos_cam /= dist
    fr, fg, fb, cos_to_cam, pdf_f, pdf_r = bsdf.evaluate(sc.mats, m, nx, ny, nz, wix, wiy, wiz, dx, dy, dz)
    if fr == 0.0 and fg == 0.0 and fb == 0.0:
        return
    pdf_r *= bsdf.continuation(sc.mats, m, nx, ny, nz, wix, wiy, wiz)
    # image-plane (unit pixel area) density -> surface area density at the vertex
    r_img = cam[C_F] / cos_cam
    image_to_surface = r_img * r_img / cos_cam * cos_to_cam / dist2
    w = w_light_trace(vcm, vc, pdf_r, image_to_surface, prm)
    s = image_to_surface / prm.n_light
    cu_r, cu_g, cu_b = thr[i, 0] * fr * s, thr[i, 1] * fg * s, thr[i, 2] * fb * s
    ox, oy, oz = offset(px, py, pz, nx, ny, nz, eps, dx, dy, dz)
    lt_o[k, 0], lt_o[k, 1], lt_o[k, 2] = ox, oy, oz
    lt_d[k, 0], lt_d[k, 1], lt_d[k, 2] = dx, dy, dz
    lt_t[k] = dist
    lt_c[k, 0], lt_c[k, 1], lt_c[k, 2] = w * cu_r, w * cu_g, w * cu_b
    lt_cu[k, 0], lt_cu[k, 1], lt_cu[k, 2] = cu_r, cu_g, cu_b
    lt_pix[k] = min(int(y), int(cam[14]) - 1) * int(cam[13]) + min(int(x), int(cam[13]) - 1)
    k_len = plen + 1
    lt_layer[k] = layer_index(k_len, k_len) if k_len <= prm.layer_max else -1


@nb.njit(cache=True)
def splat(film, layers, lt_c, lt_cu, lt_pix, lt_layer, occluded):
    """Add visible light-tracing contributions. Serial: many paths may land on one pixel."""
    for i in range(lt_pix.shape[0]):
        p = lt_pix[i]
        if p < 0 or occluded[i]:
            continue
        for c in range(3):
            film[p, c] += lt_c[i, c]
        if lt_layer[i] >= 0:
            for c in range(3):
                layers[lt_layer[i], 0, p, c] += lt_c[i, c]
                layers[lt_layer[i], 1, p, c] += lt_cu[i, c]


@nb.njit(cache=True, nogil=True)
def light_scatter(lo, hi, sc, prm, active, o, d, thr, vcm, vc, vm, plen, alive, vp, vn, vmat, prim, prim_eps):
    """Sample the next direction, Russian roulette, tech. rep. (34)-(36) / (53)-(55) before the next hit."""
    for k in range(lo, hi):
        i = active[k]
        if not alive[i]:
            continue
        path = LIGHT_STREAM + i
        base = DIMS_PER_VERTEX * plen[i]
        m = vmat[i]
        nx, ny, nz = vn[i, 0], vn[i, 1], vn[i, 2]
        wix, wiy, wiz = -d[i, 0], -d[i, 1], -d[i, 2]
        fr, fg, fb, wx, wy, wz, pdf, cos_out, event = bsdf.sample(
            sc.mats, m, nx, ny, nz, wix, wiy, wiz, True, rand(prm.seed, prm.iteration, path, base + 3),
            rand(prm.seed, prm.iteration, path, base + 4), rand(prm.seed, prm.iteration, path, base + 5))
        if event == bsdf.EVENT_NONE:
            alive[i] = False
            continue
        specular = event >= bsdf.EVENT_REFLECT
        pdf_rev = pdf if specular else bsdf.pdf(sc.mats, m, nx, ny, nz, wix, wiy, wiz, wx, wy, wz, True)
        cont = bsdf.continuation(sc.mats, m, nx, ny, nz, wix, wiy, wiz)
        if rand(prm.seed, prm.iteration, path, base + 6) > cont:
            alive[i] = False
            continue
        pdf *= cont
        pdf_rev *= cont
        vcm[i], vc[i], vm[i] = light_on_scatter(vcm[i], vc[i], vm[i], pdf, pdf_rev, cos_out, specular, prm)
        f = cos_out / pdf
        thr[i, 0] *= fr * f
        thr[i, 1] *= fg * f
        thr[i, 2] *= fb * f
        ox, oy, oz = offset(vp[i, 0], vp[i, 1], vp[i, 2], vn[i, 0], vn[i, 1], vn[i, 2], prim_eps[prim[i]], wx, wy, wz)
        o[i, 0], o[i, 1], o[i, 2] = ox, oy, oz
        d[i, 0], d[i, 1], d[i, 2] = wx, wy, wz
        plen[i] += 1


@nb.njit(cache=True, nogil=True)
def _store_vertices(lo, hi, rows, at, vp, vn, d, vmat, thr, plen, vcm, vc, vm, out):
    """Append the vertices of paths `rows` to the LightVertices `out` from row `at`."""
    for k in range(lo, hi):
        i, j = rows[k], at + k
        for c in range(3):
            out.pos[j, c] = vp[i, c]
            out.n[j, c] = vn[i, c]
            out.wi[j, c] = -d[i, c]
            out.thr[j, c] = thr[i, c]
        out.mat[j], out.plen[j], out.vcm[j], out.vc[j], out.vm[j] = vmat[i], plen[i], vcm[i], vc[i], vm[i]
        out.path[j] = i


@nb.njit(cache=True)
def _path_order(path, n_light, start):
    """Stable counting sort of vertices by path (bounce order kept within a path); fills start."""
    for j in range(path.shape[0]):
        start[path[j] + 1] += 1
    for p in range(n_light):
        start[p + 1] += start[p]
    fill = start[:-1].copy()
    order = np.empty(path.shape[0], np.int64)
    for j in range(path.shape[0]):
        order[fill[path[j]]] = j
        fill[path[j]] += 1
    return order


@nb.njit(cache=True, nogil=True)
def _gather_vertices(lo, hi, order, src, dst):
    """Row j of the LightVertices dst is row order[j] of src."""
    for j in range(lo, hi):
        q = order[j]
        for c in range(3):
            dst.pos[j, c] = src.pos[q, c]
            dst.n[j, c] = src.n[q, c]
            dst.wi[j, c] = src.wi[q, c]
            dst.thr[j, c] = src.thr[q, c]
        dst.mat[j], dst.plen[j], dst.path[j] = src.mat[q], src.plen[q], src.path[q]
        dst.vcm[j], dst.vc[j], dst.vm[j] = src.vcm[q], src.vc[q], src.vm[q]


def _vertex_arrays(n, n_light):
    """Room for n light vertices (LightVertices columns; start all zero)."""
    return LightVertices(np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty(n, np.int32),
                         np.empty((n, 3)), np.empty(n, np.int32), np.empty(n), np.empty(n), np.empty(n),
                         np.empty(n, np.int64), np.zeros(n_light + 1, np.int64))


def _grow(lv, count, need, n_light):
    """lv with room for `need` vertices (capacity doubles; the first `count` rows are kept)."""
    if need <= len(lv.path):
        return lv
    bigger = _vertex_arrays(max(need, 2 * len(lv.path)), n_light)
    for a, b in zip(bigger[:-1], lv[:-1]):
        a[:count] = b[:count]
    return bigger


# A light vertex as merging reads it: one contiguous row per vertex in the merge grid's
# bucket order. The roulette of continuing the light path there (the reverse pdf's factor)
# is evaluated once per vertex here instead of once per merge.
R_POS, R_WI, R_THR, R_VCM, R_VM, R_PLEN, R_CONT = 0, 3, 6, 9, 10, 11, 12
MERGE_RECORD = 13


@nb.njit(cache=True, nogil=True)
def _merge_records(lo, hi, sc, lv, out):
    for j in range(lo, hi):
        for c in range(3):
            out[j, R_POS + c] = lv.pos[j, c]
            out[j, R_WI + c] = lv.wi[j, c]
            out[j, R_THR + c] = lv.thr[j, c]
        out[j, R_VCM], out[j, R_VM], out[j, R_PLEN] = lv.vcm[j], lv.vm[j], lv.plen[j]
        out[j, R_CONT] = bsdf.continuation(sc.mats, lv.mat[j], lv.n[j, 0], lv.n[j, 1], lv.n[j, 2], lv.wi[j, 0],
                                           lv.wi[j, 1], lv.wi[j, 2])


def build_merge_grid(sc, lv, radius):
    """The merge grid over light vertices lv: rows are their merge records (R_* columns)."""
    records = np.empty((len(lv.path), MERGE_RECORD))
    parallel_for(_merge_records, len(lv.path), sc, lv, records)
    return build_grid(records, radius)


def trace_light_paths(accel, sc, cam, prm, film, layers):
    """Trace prm.n_light light sub-paths; splat light tracing; return the stored LightVertices.

    Wavefront over a queue of active paths: state stays at the path's row; stored vertices
    are appended bounce by bounce (storage grows with the vertices made, not with paths
    times maximum length) and finally sorted by path in linear time."""
    n = prm.n_light
    o, d, thr = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    vcm, vc, vm = np.empty(n), np.empty(n), np.empty(n)
    finite = np.empty(n, np.bool_)
    t, prim, u, v = np.empty(n), np.empty(n, np.int32), np.empty(n), np.empty(n)
    vp, vn, vmat = np.empty((n, 3)), np.empty((n, 3)), np.empty(n, np.int32)
    alive = np.empty(n, np.bool_)
    parallel_for(emit, n, sc, prm, o, d, thr, vcm, vc, vm, finite)
    plen = np.ones(n, np.int32)
    stored = _vertex_arrays(n if prm.en_conn > 0 or prm.en_merge > 0 else 0, n)
    count = 0
    active = np.arange(n, dtype=np.int64)
    while len(active):
        m = len(active)
        accel.intersect(o, d, active, t, prim, u, v)
        alive[active] = True
        store = np.empty(m, np.bool_)
        lt_o, lt_d, lt_t = np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
        lt_c, lt_cu = np.empty((m, 3)), np.empty((m, 3))
        lt_pix, lt_layer = np.empty(m, np.int64), np.empty(m, np.int64)
        parallel_for(light_hit, m, sc, cam, prm, active, o, d, thr, vcm, vc, vm, plen, finite, t, prim, u, v,
                     accel.prim_eps, alive, store, vp, vn, vmat, lt_o, lt_d, lt_t, lt_c, lt_cu, lt_pix, lt_layer)
        rows = active[store]
        if len(rows):
            stored = _grow(stored, count, count + len(rows), n)
            parallel_for(_store_vertices, len(rows), rows, count, vp, vn, d, vmat, thr, plen, vcm, vc, vm, stored)
            count += len(rows)
        if prm.en_lt > 0:
            splat(film, layers, lt_c, lt_cu, lt_pix, lt_layer, accel.occluded(lt_o, lt_d, lt_t))
        parallel_for(light_scatter, m, sc, prm, active, o, d, thr, vcm, vc, vm, plen, alive, vp, vn, vmat, prim,
                     accel.prim_eps)
        active = active[alive[active]]
    if not count:
        return empty_vertices(n)
    lv = _vertex_arrays(count, n)
    order = _path_order(stored.path[:count], n, lv.start)
    parallel_for(_gather_vertices, count, order, stored, lv)
    return lv
