"""Stage 3 of an iteration: trace the camera sub-paths and evaluate every technique.

Per bounce: one batch of closest-hit queries (`Accel.trace`); `camera_hit` completes the
new vertex (vertex.arrive) and adds emission (s = 0); `camera_merge` adds merging
(against the merge grid, no rays needed); `camera_connect` makes next-event estimation
(s = 1) and the connections to the vertices of one light sub-path (s >= 2), tracing
each shadow ray where it is made; `vertex.scatter` samples the next ray.

Camera path i is pixel i's, its state stays at row i, and every film write goes to that
pixel only, so chunks of the active queue never write one pixel from two threads.

Equations: the VCM technical report (Georgiev et al. 2012): hit update (34)-(36),
s = 0 (42)-(43), next-event (44)-(45), connection (40)-(41), merging (38)-(39),
full weight (37). dVCM at the first camera vertex stands for light tracing (t = 1),
later ones for connections; the s = 1 term of an emission hit reuses it unmasked.
"""

import numba as nb
import numpy as np

from ..accel import OFFSET_REL, occluded_one, offset, spawn
from ..kernels import bsdf, lights
from ..kernels.camera import C_POS, pixel_ray, ray_pdf_w
from ..kernels.rng import V_NEE_PICK, V_NEE_POINT, rand, vertex_dim
from ..kernels.sampling import EPS_COSINE
from ..kernels.texture import material_of
from ..mergegrid import QUERY_BLOCK, gather_block, within
from ..parallel import parallel_for, parallel_stages, stage
from .common import if_present, layer_index
from .mis import (
    NeeLight,
    camera_init,
    camera_vcm,
    pixel_vm,
    vc_of,
    vc_w_of,
    vm_of,
    vm_w_of,
    w_connect_px,
    w_emission,
    w_merge_px,
    w_next_event_px,
)
from .mis_full import record_hit, w_connect_full, w_emission_full, w_merge_full, w_next_event_full
from .state import R_CONT, R_PATH, R_PLEN, R_THR, R_VCM, R_VM, R_VM_D, R_WI, full_mis, path_state
from .vertex import arrive, is_smooth, scatter, shading_correction

INF = 1e30


@stage
def camera_generate(lo, hi, cam, prm, ps, pm):
    """Primary rays of pixels lo .. hi - 1 (kernels.camera.pixel_ray), tech. rep. (31)-(33); dVCM,
    light tracing's term, carries the pixel's factor on light tracing (pm.lt)."""
    for p in range(lo, hi):
        dx, dy, dz = pixel_ray(cam, prm.seed, prm.iteration, p)
        start_camera_path_px(cam, prm, ps, p, dx, dy, dz, pm)
        if_present(ps.mis, record_camera_start, (cam, ps, p, dx, dy, dz), None)


@nb.njit(cache=True)
def record_camera_start(cam, ps, p, dx, dy, dz):
    ps.mis.own.pend[p] = ray_pdf_w(cam, dx, dy, dz)


@nb.njit(cache=True)
def record_escape(ps, p):
    ps.mis.own.fwd[p, ps.plen[p]] = ps.mis.own.pend[
        p
    ]  # the escaping direction's density, in solid angle


@nb.njit(cache=True, inline="always")
def start_camera_path(cam, prm, ps, p, dx, dy, dz):
    """Camera sub-path p leaves the pinhole in unit direction d."""
    ps.o[p, 0], ps.o[p, 1], ps.o[p, 2] = cam[C_POS], cam[C_POS + 1], cam[C_POS + 2]
    ps.d[p, 0], ps.d[p, 1], ps.d[p, 2] = dx, dy, dz
    ps.thr[p, 0] = ps.thr[p, 1] = ps.thr[p, 2] = 1.0
    ps.vcm[p], ps.vc[p], ps.vm[p] = camera_init(ray_pdf_w(cam, dx, dy, dz), prm)


@nb.njit(cache=True, inline="always")
def start_camera_path_px(cam, prm, ps, p, dx, dy, dz, pm):
    """start_camera_path with pixel p's factor on light tracing in dVCM (its t = 1 term) and the
    affine coefficients of dVC and dVM at zero (mis.pixel_vc); nothing more in uniform renders
    (pm None)."""
    start_camera_path(cam, prm, ps, p, dx, dy, dz)
    if_present(pm, _start_pixel, (ps, p, pm), None)


@nb.njit(cache=True, inline="always")
def _start_pixel(ps, p, pm):
    ps.vcm[p] *= pm.lt[p]
    ps.vc_b[p], ps.vm_d[p] = 0.0, 0.0


@nb.njit(cache=True, inline="always")
def add(film, prm, p, k, column, w, cr, cg, cb):
    """Add a contribution of weight w (cr, cg, cb already weighted) to pixel p and its technique
    layer."""
    film.sum[p, 0] += cr
    film.sum[p, 1] += cg
    film.sum[p, 2] += cb
    if k <= prm.layer_max and w > 0.0:
        li = layer_index(k, column)
        film.layers[li, 0, p, 0] += cr
        film.layers[li, 0, p, 1] += cg
        film.layers[li, 0, p, 2] += cb
        film.layers[li, 1, p, 0] += cr / w
        film.layers[li, 1, p, 1] += cg / w
        film.layers[li, 1, p, 2] += cb / w


@nb.njit(cache=True, inline="always")
def emission(sc, prm, l, plen, vcm, vc, specular, o, d, dist):
    """(r, g, b, weight) of a camera ray o + t d (3-tuples) that hits light l at t = dist or escapes
    to it: tech. rep. (42)-(43)."""
    ox, oy, oz = o
    dx, dy, dz = d
    er, eg, eb, pdf_a, pdf_e = lights.radiance(sc, l, ox, oy, oz, dx, dy, dz, dist)
    if er == 0.0 and eg == 0.0 and eb == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if plen == 1:
        return er, eg, eb, 1.0  # the light seen directly: only s = 0 can build it
    if prm.en_s0 == 0.0 and not specular:
        return 0.0, 0.0, 0.0, 0.0
    pick = sc.light_pmf[l]
    w = w_emission(vcm, vc, pdf_a * pick, pdf_e * pick, prm)
    return er * w, eg * w, eb * w, w


@nb.njit(cache=True, inline="always")
def emission_full(sc, prm, ps, p, l):
    """emission with the non-recursive weight (mis_full.w_emission_full)."""
    dist = ps.t[p]
    er, eg, eb, pdf_a, pdf_e = lights.radiance(
        sc, l, ps.o[p, 0], ps.o[p, 1], ps.o[p, 2], ps.d[p, 0], ps.d[p, 1], ps.d[p, 2], dist
    )
    if er == 0.0 and eg == 0.0 and eb == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if ps.plen[p] == 1:
        return er, eg, eb, 1.0
    if prm.en_s0 == 0.0 and not ps.spec[p]:
        return 0.0, 0.0, 0.0, 0.0
    pick = sc.light_pmf[l]
    w = w_emission_full(ps, p, pdf_a * pick, pdf_e * pick, dist, ps.prim[p] >= 0, prm)
    return er * w, eg * w, eb * w, w


@nb.njit(cache=True, inline="always")
def _add_emission(sc, prm, ps, p, l, film, pm):
    vc = vc_of(ps, p, vm_w_of(pm, p, prm), prm)
    e = emission(
        sc,
        prm,
        l,
        ps.plen[p],
        ps.vcm[p],
        vc,
        ps.spec[p],
        (ps.o[p, 0], ps.o[p, 1], ps.o[p, 2]),
        (ps.d[p, 0], ps.d[p, 1], ps.d[p, 2]),
        ps.t[p],
    )
    er, eg, eb, w = if_present(ps.mis, emission_full, (sc, prm, ps, p, l), e)
    add(film, prm, p, ps.plen[p], 0, w, ps.thr[p, 0] * er, ps.thr[p, 1] * eg, ps.thr[p, 2] * eb)


@stage
def camera_hit(lo, hi, sc, prm, queue, ps, film, pm):
    """Complete each active path's new vertex (vertex.arrive), add emission (s = 0), and decide
    whether it goes on and whether it can merge and connect (ps.nonspec)."""
    for k in range(lo, hi):
        p = queue[k]  # a camera path is its pixel
        ps.alive[p] = True
        escaped, cos_hit = ps.prim[p] < 0, 0.0
        if escaped:
            ps.alive[p] = ps.nonspec[p] = False
            light = sc.background[0]
            if light >= 0:
                if_present(ps.mis, record_escape, (ps, p), None)
        else:
            cos_hit, light = arrive(sc, prm, ps, p, False)
            if_present(ps.mis, record_hit, (sc, prm, ps, p, cos_hit, False), None)
            light = lights.hit_light(sc, ps.prim[p], light)
        if light >= 0:  # emission (s = 0): one call site for both, so the kernel compiles it once
            _add_emission(sc, prm, ps, p, light, film, pm)
        if escaped:
            continue  # (a path that hit an emitter goes on if the emitter's material also reflects)
        if cos_hit < EPS_COSINE or ps.plen[p] >= prm.max_len:
            ps.alive[p] = ps.nonspec[p] = False
            continue
        if ps.nonspec[p] and prm.ppm and prm.en_merge > 0.0:
            ps.alive[p] = False  # PPM merges at the first non-specular camera vertex only


@nb.njit(cache=True, inline="always")
def lobes_at(sc, ps, p):
    """(p_diffuse, p_phong, continuation) of camera vertex p: computed once per vertex, used by
    every merge and connection made there."""
    mt, m = material_of(sc.mats, sc.mat_tex, ps.row, p, ps.mat[p])
    cos_fix = -(ps.ns[p, 0] * ps.d[p, 0] + ps.ns[p, 1] * ps.d[p, 1] + ps.ns[p, 2] * ps.d[p, 2])
    pd, pp, _, _, cont, _ = bsdf.lobe_probabilities(mt, m, cos_fix, sc.mitsuba_rows)
    return pd, pp, cont


@nb.njit(cache=True, nogil=True)
def camera_merge(lo, hi, sc, prm, queue, ps, film, grid, pm):
    """Vertex merging at the active paths' non-specular vertices. A stage of its own, so that
    algorithms without merging neither run nor compile it. The one stage that allocates (the
    range query's row buffer), so it keeps numba's reference counting and hands each vertex to
    merge_at, which is compiled without it (see parallel.stage). It makes the range queries of a
    block of QUERY_BLOCK rows before it merges at any of them, so that their cache misses
    overlap (mergegrid.gather_block)."""
    found = np.empty(64 * QUERY_BLOCK, np.int64)  # the grid's range-query rows, grown as needed
    ranges, offsets = np.empty((QUERY_BLOCK, 16), np.int64), np.empty(QUERY_BLOCK + 1, np.int64)
    nonspec = ps.nonspec
    for k0 in range(lo, hi, QUERY_BLOCK):
        k1 = min(k0 + QUERY_BLOCK, hi)
        found = gather_block(grid, ps.pos, queue, k0, k1, nonspec, ranges, found, offsets)
        for k in range(k0, k1):
            if nonspec[queue[k]]:
                merge_at(
                    sc,
                    prm,
                    ps,
                    queue[k],
                    film,
                    grid,
                    found,
                    offsets[k - k0],
                    offsets[k - k0 + 1],
                    pm,
                )


@stage  # not a stage, but compiled as one: without reference counting (see camera_merge)
def merge_at(sc, prm, ps, p, film, grid, found, first, end, pm):
    """Vertex merging of camera vertex p with every light vertex within r_p, its pixel's radius,
    among the grid's rows found[first .. end - 1] (those within the grid's r, which is the largest:
    mergegrid.gather_block): tech. rep. (38)-(39) with the pixel's constants pm (state.PixelMis;
    None: the iteration's), normalised by 1 / (pi r_p^2 N). At the pixel's first merging vertex the
    count within r_p goes to pm.found (SPPM radii's photon statistics). The grid's rows are the
    light vertices' merge records (state.R_*)."""
    if end == first:
        return
    px, py, pz = ps.pos[p, 0], ps.pos[p, 1], ps.pos[p, 2]
    r2 = if_present(pm, _radius2_at, (pm, p), prm.radius * prm.radius)
    visible = ps.spec[p]  # every earlier vertex was specular: this is the pixel's visible point
    plen = ps.plen[p]
    mt, m = material_of(sc.mats, sc.mat_tex, ps.row, p, ps.mat[p])
    ns = (ps.ns[p, 0], ps.ns[p, 1], ps.ns[p, 2])
    w_fix = (-ps.d[p, 0], -ps.d[p, 1], -ps.d[p, 2])
    tr, tg, tb = ps.thr[p, 0], ps.thr[p, 1], ps.thr[p, 2]
    smooth = is_smooth(ps.n, ps.ns, p)
    p_diffuse, p_glossy, cont_cam = lobes_at(sc, ps, p)
    vc_w_p = vc_w_of(pm, p, prm)
    vm_norm_p = if_present(pm, _vm_norm_at, (pm, p), prm.vm_norm)
    vcm_m, vm = camera_vcm(ps.vcm[p], plen, prm), vm_of(ps, p, vc_w_p, prm)
    counted = 0
    data = grid.data
    for j in range(first, end):
        rec = data[found[j]]
        k = int(rec[R_PLEN]) + plen
        # the grid found the rows within its r; only a pixel radius of its own (pm)
        # filters them further
        if k > prm.max_len or not if_present(pm, within, (grid, found[j], px, py, pz, r2), True):
            continue
        counted += 1
        w_photon = (rec[R_WI], rec[R_WI + 1], rec[R_WI + 2])
        fr, fg, fb, cos_c, pdf_f, pdf_r = bsdf.evaluate_lobes(
            mt, m, p_diffuse, p_glossy, ns, w_fix, w_photon, sc.mitsuba_rows
        )
        if fr == 0.0 and fg == 0.0 and fb == 0.0:
            continue
        if smooth:
            # photons arrive per geometric area: |w.ns| / |w.n| turns their cosine into
            # the shading one
            corr, cos_g = shading_correction(
                (ps.n[p, 0], ps.n[p, 1], ps.n[p, 2]), ns, w_fix, w_photon, False
            )
            if cos_g == 0.0:
                continue
            fr, fg, fb = fr * cos_c / cos_g, fg * cos_c / cos_g, fb * cos_c / cos_g
        pdf_f *= cont_cam
        # the reverse pdf continues the light path, so its roulette is the light vertex's
        pdf_r *= rec[R_CONT]
        w = w_merge_px(
            rec[R_VCM],
            if_present(pm, _record_vm, (rec, vc_w_p, prm), rec[R_VM]),
            pdf_f,
            vcm_m,
            vm,
            pdf_r,
            vc_w_p,
            prm,
        )
        w = if_present(ps.mis, _w_merge_record, (ps, p, rec, pdf_f, pdf_r, prm), w)
        s = w * vm_norm_p
        add(
            film,
            prm,
            p,
            k,
            k + plen,
            w,
            s * tr * fr * rec[R_THR],
            s * tg * fg * rec[R_THR + 1],
            s * tb * fb * rec[R_THR + 2],
        )
    if visible:
        if_present(pm, _count_found, (pm, p, counted), None)


@nb.njit(cache=True, inline="always")
def _radius2_at(pm, p):
    return pm.radius2[p]


@nb.njit(cache=True, inline="always")
def _vm_norm_at(pm, p):
    return pm.vm_norm[p]


@nb.njit(cache=True, inline="always")
def _record_vm(rec, vc_w_p, prm):
    """dVM of a merge record for a pixel whose vc_w is vc_w_p (records have R_VM_D with per-pixel
    factors)."""
    return pixel_vm(rec[R_VM], rec[R_VM_D], vc_w_p, prm)


@nb.njit(cache=True, inline="always")
def _w_merge_record(ps, p, rec, pdf_f, pdf_r, prm):
    """mis_full.w_merge_full of a merge record (records have R_PATH with the non-recursive MIS
    only)."""
    return w_merge_full(ps, p, int(rec[R_PATH]), int(rec[R_PLEN]), pdf_f, pdf_r, prm)


@nb.njit(cache=True, inline="always")
def _count_found(pm, p, counted):
    pm.found[p] += counted


@stage
def camera_connect(lo, hi, sc, prm, ax, queue, ps, lv, film, pm):
    """Next-event estimation (s = 1) and connections to the vertices of one light sub-path
    (s >= 2) at each active path's non-specular vertex. Each shadow ray is traced where it
    is made (accel.occluded_one on the row's own ray slot k) and, if clear, added to the
    path's pixel. lv None: a render without connections (pt), whose kernel compiles none of their
    code (a ninth of a cold pt start, docs/performance.md)."""
    for k in range(lo, hi):
        p = queue[k]
        if not ps.nonspec[p]:
            continue
        lobes = lobes_at(sc, ps, p)
        if prm.en_nee > 0.0:
            ox, oy, oz, dx, dy, dz, tmax, cr, cg, cb, w = next_event(sc, prm, ax, ps, p, lobes, pm)
            if w > 0.0 and not occluded_one(ax, k, ox, oy, oz, dx, dy, dz, tmax):
                add(film, prm, p, ps.plen[p] + 1, 1, w, cr, cg, cb)
        if_present(lv, connect_light_path, (sc, prm, ax, k, ps, p, lobes, lv, film, pm), None)


@nb.njit(cache=True, inline="always")
def connect_light_path(sc, prm, ax, k, ps, p, lobes, lv, film, pm):
    """The connections (s >= 2) of camera vertex p to the vertices of its light sub-path, each
    shadow ray traced on ray slot k."""
    if prm.en_conn == 0.0 or lv.path.shape[0] == 0:
        return
    plen = ps.plen[p]
    lp = p % prm.n_light
    for q in range(lv.start[lp], lv.start[lp + 1]):
        if lv.plen[q] + 1 + plen > prm.max_len:
            break  # a light path's vertices are stored in increasing length
        ox, oy, oz, dx, dy, dz, tmax, cr, cg, cb, w = connect(sc, prm, ax, ps, p, lobes, lv, q, pm)
        if w > 0.0 and not occluded_one(ax, k, ox, oy, oz, dx, dy, dz, tmax):
            s = lv.plen[q] + 1  # light vertices incl. the one on the light
            add(film, prm, p, s + plen, s, w, cr, cg, cb)


@nb.njit(cache=True, inline="always")
def next_event(sc, prm, ax, ps, p, lobes, pm):
    """Next-event estimation at camera vertex p: tech. rep. (44)-(45); the light and its point are
    drawn from the vertex's V_NEE_* numbers. lobes = lobes_at(sc, ps, p). Returns the shadow ray
    (origin, direction, tmax), its contribution and weight (weight 0: no ray)."""
    p_diffuse, p_glossy, cont = lobes
    plen = ps.plen[p]
    mt, m = material_of(sc.mats, sc.mat_tex, ps.row, p, ps.mat[p])
    px, py, pz = ps.pos[p, 0], ps.pos[p, 1], ps.pos[p, 2]
    n = (ps.n[p, 0], ps.n[p, 1], ps.n[p, 2])
    ns = (ps.ns[p, 0], ps.ns[p, 1], ps.ns[p, 2])
    w_fix = (-ps.d[p, 0], -ps.d[p, 1], -ps.d[p, 2])
    l = lights.pick_light(
        sc.light_cdf, rand(prm.seed, prm.iteration, p, vertex_dim(plen, V_NEE_PICK))
    )
    pick = sc.light_pmf[l]
    er, eg, eb, lx, ly, lz, dist, pdf_w, pdf_e, cos_l = lights.illuminate(
        sc,
        l,
        px,
        py,
        pz,
        rand(prm.seed, prm.iteration, p, vertex_dim(plen, V_NEE_POINT)),
        rand(prm.seed, prm.iteration, p, vertex_dim(plen, V_NEE_POINT + 1)),
    )
    if er == 0.0 and eg == 0.0 and eb == 0.0:
        return px, py, pz, lx, ly, lz, 0.0, 0.0, 0.0, 0.0, 0.0
    fr, fg, fb, cos_to, pdf_f, pdf_r = bsdf.evaluate_lobes(
        mt, m, p_diffuse, p_glossy, ns, w_fix, (lx, ly, lz), sc.mitsuba_rows
    )
    if fr == 0.0 and fg == 0.0 and fb == 0.0:
        return px, py, pz, lx, ly, lz, 0.0, 0.0, 0.0, 0.0, 0.0
    cos_to_g = cos_to
    if is_smooth(
        ps.n, ps.ns, p
    ):  # the contribution takes the shading cosine, MIS the geometric one
        corr, cos_to_g = shading_correction(n, ns, w_fix, (lx, ly, lz), False)
        if corr == 0.0:
            return px, py, pz, lx, ly, lz, 0.0, 0.0, 0.0, 0.0, 0.0
    pdf_f *= 0.0 if lights.is_delta_light(sc.lights, l) else cont
    pdf_r *= cont
    vm_w_p = vm_w_of(pm, p, prm)
    light = NeeLight(pick * pdf_w, pdf_e, pdf_w, cos_l)
    w = w_next_event_px(
        camera_vcm(ps.vcm[p], plen, prm),
        vc_of(ps, p, vm_w_p, prm),
        pdf_f,
        pdf_r,
        light,
        cos_to_g,
        vm_w_p,
        prm,
    )
    w = if_present(
        ps.mis,
        w_next_event_full,
        (ps, p, pdf_f, pdf_r, light, cos_to_g, dist, dist < INF, prm),
        w,
    )
    g = w * cos_to / (pick * pdf_w)
    ox, oy, oz = spawn(ax, ps.prim[p], (px, py, pz), n, (lx, ly, lz))
    sx, sy, sz, tmax = lx, ly, lz, INF
    if dist < INF:
        # aimed from the offset origin at the light point, stopping short of it by the spawn
        # offset's relative margin: along l itself the end's projection can lie past the light's
        # surface (a light parallel to the receiver, cos < 0.77 in a room 1 m high), which then
        # occludes the light's own point
        qx, qy, qz = px + dist * lx, py + dist * ly, pz + dist * lz
        sx, sy, sz = qx - ox, qy - oy, qz - oz
        to_q = np.sqrt(sx * sx + sy * sy + sz * sz)
        sx, sy, sz = sx / to_q, sy / to_q, sz / to_q
        tmax = to_q - OFFSET_REL * max(abs(qx), abs(qy), abs(qz), dist)
        tmax = lights.shadow_tmax(sc.lights, l, ox, oy, oz, sx, sy, sz, tmax)
    return (
        ox,
        oy,
        oz,
        sx,
        sy,
        sz,
        tmax,
        g * er * fr * ps.thr[p, 0],
        g * eg * fg * ps.thr[p, 1],
        g * eb * fb * ps.thr[p, 2],
        w,
    )


@nb.njit(cache=True, inline="always")
def connect(sc, prm, ax, ps, p, lobes, lv, q, pm):
    """Connect camera vertex p to light vertex q: tech. rep. (40)-(41). lobes = lobes_at(sc, ps, p).
    Returns the shadow ray (origin, direction, tmax), its contribution and weight (weight 0:
    no ray)."""
    p_diffuse, p_glossy, cont = lobes
    mt, m = material_of(sc.mats, sc.mat_tex, ps.row, p, ps.mat[p])
    px, py, pz = ps.pos[p, 0], ps.pos[p, 1], ps.pos[p, 2]
    n = (ps.n[p, 0], ps.n[p, 1], ps.n[p, 2])
    ns = (ps.ns[p, 0], ps.ns[p, 1], ps.ns[p, 2])
    w_fix = (-ps.d[p, 0], -ps.d[p, 1], -ps.d[p, 2])
    dx, dy, dz = lv.pos[q, 0] - px, lv.pos[q, 1] - py, lv.pos[q, 2] - pz
    dist2 = dx * dx + dy * dy + dz * dz
    dist = np.sqrt(dist2)
    if dist == 0.0:
        return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    dx, dy, dz = dx / dist, dy / dist, dz / dist
    fr, fg, fb, cos_cam, cpdf_f, cpdf_r = bsdf.evaluate_lobes(
        mt, m, p_diffuse, p_glossy, ns, w_fix, (dx, dy, dz), sc.mitsuba_rows
    )
    if fr == 0.0 and fg == 0.0 and fb == 0.0:
        return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    cpdf_f *= cont
    cpdf_r *= cont
    lmt, lm = material_of(sc.mats, sc.mat_tex, lv.row, q, lv.mat[q])
    light_n = (lv.n[q, 0], lv.n[q, 1], lv.n[q, 2])
    light_ns = (lv.ns[q, 0], lv.ns[q, 1], lv.ns[q, 2])
    light_w_fix = (lv.wi[q, 0], lv.wi[q, 1], lv.wi[q, 2])
    gr, gg, gb, cos_l, lpdf_f, lpdf_r = bsdf.evaluate_light(
        lmt, lm, light_ns, light_w_fix, (-dx, -dy, -dz), sc.mitsuba_rows
    )
    if gr == 0.0 and gg == 0.0 and gb == 0.0:
        return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    lcont = bsdf.continuation(lmt, lm, light_ns, light_w_fix, sc.mitsuba_rows)
    lpdf_f *= lcont
    lpdf_r *= lcont
    geom = cos_l * cos_cam / dist2
    cos_cam_g, cos_l_g = cos_cam, cos_l
    if is_smooth(ps.n, ps.ns, p):  # shading cosines in the contribution, geometric ones in MIS
        corr, cos_cam_g = shading_correction(n, ns, w_fix, (dx, dy, dz), False)
        if corr == 0.0:
            return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    if is_smooth(lv.n, lv.ns, q):  # and the light vertex's adjoint correction
        corr, cos_l_g = shading_correction(light_n, light_ns, light_w_fix, (-dx, -dy, -dz), True)
        if corr == 0.0:
            return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
        geom *= corr
    cpdf_a = cpdf_f * cos_l_g / dist2
    lpdf_a = lpdf_f * cos_cam_g / dist2
    vm_w_p = vm_w_of(pm, p, prm)
    w = w_connect_px(
        lv.vcm[q],
        vc_of(lv, q, vm_w_p, prm),
        lpdf_r,
        cpdf_a,
        camera_vcm(ps.vcm[p], ps.plen[p], prm),
        vc_of(ps, p, vm_w_p, prm),
        cpdf_r,
        lpdf_a,
        vm_w_p,
        prm,
    )
    w = if_present(
        ps.mis,
        w_connect_full,
        (ps, p, lv.path[q], lv.plen[q], lpdf_a, cpdf_a, lpdf_r, cpdf_r, prm),
        w,
    )
    g = w * geom
    ox, oy, oz = spawn(ax, ps.prim[p], (px, py, pz), n, (dx, dy, dz))
    # end just before the light vertex, offset (by the camera vertex's margin) to the side the
    # connection arrives from, and aim at that point: along d itself, the end's projection onto d
    # can lie past the light vertex's surface (between facing parallel walls whenever
    # cos < 1 / sqrt(2)), which then occludes the connection
    eps = ax.eps[ps.prim[p]]
    tx, ty, tz = offset((lv.pos[q, 0], lv.pos[q, 1], lv.pos[q, 2]), light_n, eps, (-dx, -dy, -dz))
    sx, sy, sz = tx - ox, ty - oy, tz - oz
    tmax = np.sqrt(sx * sx + sy * sy + sz * sz)
    if tmax == 0.0:
        return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    return (
        ox,
        oy,
        oz,
        sx / tmax,
        sy / tmax,
        sz / tmax,
        tmax,
        g * fr * gr * ps.thr[p, 0] * lv.thr[q, 0],
        g * fg * gg * ps.thr[p, 1] * lv.thr[q, 1],
        g * fb * gb * ps.thr[p, 2] * lv.thr[q, 2],
        w,
    )


def trace_camera_paths(accel, sc, cam, prm, film, lv, grid, sppm=None, pm=None):
    """Trace one camera sub-path per pixel and add every technique's contributions to the film.

    Wavefront with a queue of active paths (pbrt-v4 style): path state lives in a PathState
    indexed by pixel and stays in place; each bounce the queue keeps the paths still alive.
    sppm: an SppmState (engine/sppm.py) whose visible points gather instead of merging.
    pm: the per-pixel MIS constants (state.PixelMis; None: uniform, the iteration's own)."""
    n = prm.n_pixels
    ps = path_state(n, sc.mat_tex.shape[0] > 0, pm is not None)
    if prm.mis_mode > 0:  # the non-recursive MIS keeps every vertex's densities (mis_full.py)
        ps = ps._replace(mis=full_mis(n, prm.max_len, lv.pdfs))
    parallel_for(camera_generate, n, cam, prm, ps, pm)
    active = np.arange(n, dtype=np.int64)
    while len(active):
        m = len(active)
        # every stage of a bounce touches only its own path's row (and pixel): one
        # fused pass of chunks
        stages = [accel.trace_stage(active, ps), (camera_hit, sc, prm, active, ps, film, pm)]
        if prm.en_merge > 0 and sppm is not None:
            from .sppm import gather  # sppm.py builds on this module

            stages.append((gather, sc, prm, active, ps, sppm, grid))
        elif prm.en_merge > 0:
            stages.append((camera_merge, sc, prm, active, ps, film, grid, pm))
        if prm.en_nee > 0 or prm.en_conn > 0:
            stages.append(
                (
                    camera_connect,
                    sc,
                    prm,
                    accel.query(m),
                    active,
                    ps,
                    lv if prm.en_conn > 0 else None,
                    film,
                    pm,
                )
            )
        stages.append((scatter, sc, prm, accel.query(m), active, ps, False))
        accel.count_seconds(parallel_stages(m, *stages))
        active = active[ps.alive[active]]
