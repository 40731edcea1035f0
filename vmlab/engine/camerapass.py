"""Stage 3 of an iteration: trace the camera sub-paths and evaluate every technique.

Per bounce: one batch of closest-hit queries (`Accel.trace`); `camera_hit` completes the
new vertex (vertex.arrive) and adds emission (s = 0); `camera_merge` adds merging
(against the merge grid, no rays needed); `camera_connect` makes next-event estimation
(s = 1) and the connections to the vertices of one light sub-path (s >= 2), tracing
each shadow ray where it is made; `vertex.scatter` samples the next ray.

Camera path i is pixel i's, its state stays at row i, and every film write goes to that
pixel only, so chunks of the active queue never write one pixel from two threads. On a film with a
reconstruction filter wider than the box (film.FilmFilter) the pass writes into one row per camera
sample as well, and `splat_camera` then has each pixel gather the samples its filter reaches
(film.py: h_j(x) times the sample's contributions).

Equations: the VCM technical report (Georgiev et al. 2012): hit update (34)-(36),
s = 0 (42)-(43), next-event (44)-(45), connection (40)-(41), merging (38)-(39),
full weight (37). dVCM at the first camera vertex stands for light tracing (t = 1),
later ones for connections; the s = 1 term of an emission hit reuses it unmasked.
"""

import numba as nb
import numpy as np

from ..accel import OFFSET_REL, occluded_one, offset, spawn
from ..kernels import bsdf, lights
from ..kernels.camera import camera_ray, clip_span, clips, ray_pdf_w
from ..kernels.rng import D_PIXEL, V_NEE_PICK, V_NEE_POINT, rand, vertex_dim
from ..kernels.sampling import EPS_COSINE
from ..kernels.texture import material_of
from ..layout import C_H, C_POS, C_W, R_CONT, R_PATH, R_PLEN, R_THR, R_VCM, R_VM, R_VM_D, R_WI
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
from .state import FilmArrays, full_mis, path_state
from .vertex import arrive, frame_only, is_smooth, scatter, shading_correction

INF = 1e30


@stage
def camera_generate(lo, hi, camera, params, paths, pixel_mis):
    """Primary rays of pixels lo .. hi - 1 (kernels.camera.camera_ray), tech. rep. (31)-(33); dVCM,
    light tracing's term, carries the pixel's factor on light tracing (pixel_mis.lt). The density of
    a thin lens's point cancels from every weight (kernels/camera.py), so only the direction's
    enters."""
    for p in range(lo, hi):
        ox, oy, oz, dx, dy, dz = camera_ray(camera, params.seed, params.iteration, p)
        start_camera_path_px(camera, params, paths, p, dx, dy, dz, pixel_mis)
        paths.o[p, 0], paths.o[p, 1], paths.o[p, 2] = ox, oy, oz  # the lens point or near plane
        if_present(paths.mis, record_camera_start, (camera, paths, p, dx, dy, dz), None)


@stage
def unclip(lo, hi, camera, queue, paths):
    """The first segments of a clipping camera's paths, which camera_ray started on the near plane:
    restored as traced from the lens (the hit's distance from it is what the MIS update and the
    surface read), and a hit beyond the far plane made a miss, as Mitsuba's ray ends there."""
    for k in range(lo, hi):
        p = queue[k]
        dx, dy, dz = paths.d[p, 0], paths.d[p, 1], paths.d[p, 2]
        near, far = clip_span(camera, dx, dy, dz)
        paths.o[p, 0] -= near * dx
        paths.o[p, 1] -= near * dy
        paths.o[p, 2] -= near * dz
        if paths.prim[p] >= 0:
            paths.t[p] += near
            if paths.t[p] > far:
                paths.prim[p], paths.t[p] = -1, np.inf


@nb.njit(cache=True)
def record_camera_start(camera, paths, p, dx, dy, dz):
    paths.mis.own.pend[p] = ray_pdf_w(camera, dx, dy, dz)


@nb.njit(cache=True)
def record_escape(paths, p):
    paths.mis.own.fwd[p, paths.plen[p]] = paths.mis.own.pend[
        p
    ]  # the escaping direction's density, in solid angle


@nb.njit(cache=True, inline="always")
def start_camera_path(camera, params, paths, p, dx, dy, dz):
    """Camera sub-path p leaves the pinhole in unit direction d."""
    paths.o[p, 0], paths.o[p, 1], paths.o[p, 2] = (
        camera[C_POS],
        camera[C_POS + 1],
        camera[C_POS + 2],
    )
    paths.d[p, 0], paths.d[p, 1], paths.d[p, 2] = dx, dy, dz
    paths.thr[p, 0] = paths.thr[p, 1] = paths.thr[p, 2] = 1.0
    paths.vcm[p], paths.vc[p], paths.vm[p] = camera_init(ray_pdf_w(camera, dx, dy, dz), params)


@nb.njit(cache=True, inline="always")
def start_camera_path_px(camera, params, paths, p, dx, dy, dz, pixel_mis):
    """start_camera_path with pixel p's factor on light tracing in dVCM (its t = 1 term) and the
    affine coefficients of dVC and dVM at zero (mis.pixel_vc); nothing more in uniform renders
    (pixel_mis None)."""
    start_camera_path(camera, params, paths, p, dx, dy, dz)
    if_present(pixel_mis, _start_pixel, (paths, p, pixel_mis), None)


@nb.njit(cache=True, inline="always")
def _start_pixel(paths, p, pixel_mis):
    paths.vcm[p] *= pixel_mis.lt[p]
    paths.vc_b[p], paths.vm_d[p] = 0.0, 0.0


@nb.njit(cache=True, inline="always")
def add(film, params, p, k, column, w, cr, cg, cb):
    """Add a contribution of weight w (cr, cg, cb already weighted) to pixel p and its technique
    layer."""
    film.sum[p, 0] += cr
    film.sum[p, 1] += cg
    film.sum[p, 2] += cb
    if k <= params.layer_max and w > 0.0:
        li = layer_index(k, column)
        film.layers[li, 0, p, 0] += cr
        film.layers[li, 0, p, 1] += cg
        film.layers[li, 0, p, 2] += cb
        film.layers[li, 1, p, 0] += cr / w
        film.layers[li, 1, p, 1] += cg / w
        film.layers[li, 1, p, 2] += cb / w


@nb.njit(cache=True, inline="always")
def emission(scene, params, l, plen, vcm, vc, specular, o, d, dist):
    """(r, g, b, weight) of a camera ray o + t d (3-tuples) that hits light l at t = dist or escapes
    to it: tech. rep. (42)-(43)."""
    ox, oy, oz = o
    dx, dy, dz = d
    er, eg, eb, pdf_a, pdf_e = lights.radiance(scene, l, ox, oy, oz, dx, dy, dz, dist)
    if er == 0.0 and eg == 0.0 and eb == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if plen == 1:
        return er, eg, eb, 1.0  # the light seen directly: only s = 0 can build it
    if params.en_s0 == 0.0 and not specular:
        return 0.0, 0.0, 0.0, 0.0
    pick = scene.light_pmf[l]
    w = w_emission(vcm, vc, pdf_a * pick, pdf_e * pick, params)
    return er * w, eg * w, eb * w, w


@nb.njit(cache=True, inline="always")
def emission_full(scene, params, paths, p, l):
    """emission with the non-recursive weight (mis_full.w_emission_full)."""
    dist = paths.t[p]
    er, eg, eb, pdf_a, pdf_e = lights.radiance(
        scene,
        l,
        paths.o[p, 0],
        paths.o[p, 1],
        paths.o[p, 2],
        paths.d[p, 0],
        paths.d[p, 1],
        paths.d[p, 2],
        dist,
    )
    if er == 0.0 and eg == 0.0 and eb == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if paths.plen[p] == 1:
        return er, eg, eb, 1.0
    if params.en_s0 == 0.0 and not paths.spec[p]:
        return 0.0, 0.0, 0.0, 0.0
    pick = scene.light_pmf[l]
    w = w_emission_full(paths, p, pdf_a * pick, pdf_e * pick, dist, paths.prim[p] >= 0, params)
    return er * w, eg * w, eb * w, w


@nb.njit(cache=True, inline="always")
def _add_emission(scene, params, paths, p, l, film, pixel_mis):
    vc = vc_of(paths, p, vm_w_of(pixel_mis, p, params), params)
    e = emission(
        scene,
        params,
        l,
        paths.plen[p],
        paths.vcm[p],
        vc,
        paths.spec[p],
        (paths.o[p, 0], paths.o[p, 1], paths.o[p, 2]),
        (paths.d[p, 0], paths.d[p, 1], paths.d[p, 2]),
        paths.t[p],
    )
    er, eg, eb, w = if_present(paths.mis, emission_full, (scene, params, paths, p, l), e)
    add(
        film,
        params,
        p,
        paths.plen[p],
        0,
        w,
        paths.thr[p, 0] * er,
        paths.thr[p, 1] * eg,
        paths.thr[p, 2] * eb,
    )


@stage
def camera_hit(lo, hi, scene, params, queue, paths, film, pixel_mis):
    """Complete each active path's new vertex (vertex.arrive), add emission (s = 0), and decide
    whether it goes on and whether it can merge and connect (paths.nonspec)."""
    for k in range(lo, hi):
        p = queue[k]  # a camera path is its pixel
        paths.alive[p] = True
        escaped, cos_hit = paths.prim[p] < 0, 0.0
        if escaped:
            paths.alive[p] = paths.nonspec[p] = False
            light = scene.background[0]
            if light >= 0:
                if_present(paths.mis, record_escape, (paths, p), None)
        else:
            cos_hit, light = arrive(scene, params, paths, p, False)
            if_present(paths.mis, record_hit, (scene, params, paths, p, cos_hit, False), None)
            light = lights.hit_light(scene, paths.prim[p], light)
        if light >= 0:  # emission (s = 0): one call site for both, so the kernel compiles it once
            _add_emission(scene, params, paths, p, light, film, pixel_mis)
        if escaped:
            continue  # (a path that hit an emitter goes on if the emitter's material also reflects)
        if cos_hit < EPS_COSINE or paths.plen[p] >= params.max_len:
            paths.alive[p] = paths.nonspec[p] = False
            continue
        if paths.nonspec[p] and params.ppm and params.en_merge > 0.0:
            paths.alive[p] = False  # PPM merges at the first non-specular camera vertex only


@nb.njit(cache=True, inline="always")
def lobes_at(scene, paths, p):
    """(p_diffuse, p_phong, continuation) of camera vertex p: computed once per vertex, used by
    every merge and connection made there."""
    mt, m = material_of(scene.mats, scene.mat_tex, paths.row, p, paths.mat[p])
    cos_fix = -(
        paths.ns[p, 0] * paths.d[p, 0]
        + paths.ns[p, 1] * paths.d[p, 1]
        + paths.ns[p, 2] * paths.d[p, 2]
    )
    p_diffuse, p_glossy, _, _, cont, _ = bsdf.lobe_probabilities(mt, m, cos_fix, scene.mitsuba_rows)
    return p_diffuse, p_glossy, cont


@nb.njit(cache=True, nogil=True)
def camera_merge(lo, hi, scene, params, queue, paths, film, grid, pixel_mis, kernel):
    """Vertex merging at the active paths' non-specular vertices. A stage of its own, so that
    algorithms without merging neither run nor compile it. The one stage that allocates (the
    range query's row buffer), so it keeps numba's reference counting and hands each vertex to
    merge_at, which is compiled without it (see parallel.stage). It makes the range queries of a
    block of QUERY_BLOCK rows before it merges at any of them, so that their cache misses
    overlap (mergegrid.gather_block). kernel: the merge kernel, None for the box (compiled
    without a kernel's code), else its normalised weight k(t) / I (vmlab/extend/kernels.py)."""
    found = np.empty(64 * QUERY_BLOCK, np.int64)  # the grid's range-query rows, grown as needed
    ranges, offsets = np.empty((QUERY_BLOCK, 16), np.int64), np.empty(QUERY_BLOCK + 1, np.int64)
    nonspec = paths.nonspec
    for k0 in range(lo, hi, QUERY_BLOCK):
        k1 = min(k0 + QUERY_BLOCK, hi)
        found = gather_block(grid, paths.pos, queue, k0, k1, nonspec, ranges, found, offsets)
        for k in range(k0, k1):
            if nonspec[queue[k]]:
                merge_at(
                    scene,
                    params,
                    paths,
                    queue[k],
                    film,
                    grid,
                    found,
                    offsets[k - k0],
                    offsets[k - k0 + 1],
                    pixel_mis,
                    kernel,
                )


@stage  # not a stage, but compiled as one: without reference counting (see camera_merge)
def merge_at(scene, params, paths, p, film, grid, found, first, end, pixel_mis, kernel):
    """Vertex merging of camera vertex p with every light vertex within r_p, its pixel's radius,
    among the grid's rows found[first .. end - 1] (those within the grid's r, which is the largest:
    mergegrid.gather_block): tech. rep. (38)-(39) with the pixel's constants pixel_mis
    (state.PixelMis; None: the iteration's), normalised by 1 / (pi r_p^2 N) and, with a merge
    kernel, weighted by its normalised k(d^2 / r_p^2) (camera_merge). At the pixel's first
    merging vertex the count within r_p goes to pixel_mis.found (SPPM radii's photon statistics).
    The grid's rows are the light vertices' merge records (layout.R_*)."""
    if end == first:
        return
    px, py, pz = paths.pos[p, 0], paths.pos[p, 1], paths.pos[p, 2]
    r2 = if_present(pixel_mis, _radius2_at, (pixel_mis, p), params.radius * params.radius)
    visible = paths.spec[p]  # every earlier vertex was specular: this is the pixel's visible point
    plen = paths.plen[p]
    mt, m = material_of(scene.mats, scene.mat_tex, paths.row, p, paths.mat[p])
    ns = (paths.ns[p, 0], paths.ns[p, 1], paths.ns[p, 2])
    w_fix = (-paths.d[p, 0], -paths.d[p, 1], -paths.d[p, 2])
    tr, tg, tb = paths.thr[p, 0], paths.thr[p, 1], paths.thr[p, 2]
    smooth = is_smooth(paths.n, paths.ns, p)
    p_diffuse, p_glossy, cont_cam = lobes_at(scene, paths, p)
    vc_w_p = vc_w_of(pixel_mis, p, params)
    vm_norm_p = if_present(pixel_mis, _vm_norm_at, (pixel_mis, p), params.vm_norm)
    vcm_m, vm = camera_vcm(paths.vcm[p], plen, params), vm_of(paths, p, vc_w_p, params)
    counted = 0
    data = grid.data
    for j in range(first, end):
        rec = data[found[j]]
        k = int(rec[R_PLEN]) + plen
        # the grid found the rows within its r; only a pixel radius of its own (pixel_mis)
        # filters them further
        if k > params.max_len or not if_present(
            pixel_mis, within, (grid, found[j], px, py, pz, r2), True
        ):
            continue
        counted += 1
        w_photon = (rec[R_WI], rec[R_WI + 1], rec[R_WI + 2])
        fr, fg, fb, cos_c, pdf_f, pdf_r = bsdf.evaluate_lobes(
            mt, m, p_diffuse, p_glossy, ns, w_fix, w_photon, scene.mitsuba_rows
        )
        if fr == 0.0 and fg == 0.0 and fb == 0.0:
            continue
        if smooth:
            # photons arrive per geometric area: |w.ns| / |w.n| turns their cosine into
            # the shading one
            corr, cos_g = shading_correction(
                (paths.n[p, 0], paths.n[p, 1], paths.n[p, 2]),
                ns,
                w_fix,
                w_photon,
                False,
                frame_only(mt, m),
            )
            if cos_g == 0.0:
                continue
            fr, fg, fb = fr * cos_c / cos_g, fg * cos_c / cos_g, fb * cos_c / cos_g
            fr, fg, fb = fr * corr, fg * corr, fb * corr  # 1 but under a normal or bump map
        pdf_f *= cont_cam
        # the reverse pdf continues the light path, so its roulette is the light vertex's
        pdf_r *= rec[R_CONT]
        w = w_merge_px(
            rec[R_VCM],
            if_present(pixel_mis, _record_vm, (rec, vc_w_p, params), rec[R_VM]),
            pdf_f,
            vcm_m,
            vm,
            pdf_r,
            vc_w_p,
            params,
        )
        w = if_present(paths.mis, _w_merge_record, (paths, p, rec, pdf_f, pdf_r, params), w)
        s = w * vm_norm_p
        # a kernel weights the estimator's contribution only: the MIS weight w keeps merging's pdf
        # pi r^2 p (the acceptance probability of the tech. report, mis.py's eta_VCM), against
        # which every technique's weight is written, so the weights still sum to one; the kernel,
        # normalised over the disc, changes only the merge's kernel bias, which vanishes with r
        s = if_present(kernel, _kernel_weighted, (kernel, s, grid, found[j], px, py, pz, r2), s)
        add(
            film,
            params,
            p,
            k,
            k + plen,
            w,
            s * tr * fr * rec[R_THR],
            s * tg * fg * rec[R_THR + 1],
            s * tb * fb * rec[R_THR + 2],
        )
    if visible:
        if_present(pixel_mis, _count_found, (pixel_mis, p, counted), None)


@nb.njit(cache=True, inline="always")
def _kernel_weighted(kernel, s, grid, q, px, py, pz, r2):
    """s times the merge kernel's normalised weight k(t) / I at t = d^2 / r^2 for grid row q
    (within r of p: t in [0, 1])."""
    dx, dy, dz = grid.pos[q, 0] - px, grid.pos[q, 1] - py, grid.pos[q, 2] - pz
    return s * kernel(min((dx * dx + dy * dy + dz * dz) / r2, 1.0))


@nb.njit(cache=True, inline="always")
def _radius2_at(pixel_mis, p):
    return pixel_mis.radius2[p]


@nb.njit(cache=True, inline="always")
def _vm_norm_at(pixel_mis, p):
    return pixel_mis.vm_norm[p]


@nb.njit(cache=True, inline="always")
def _record_vm(rec, vc_w_p, params):
    """dVM of a merge record for a pixel whose vc_w is vc_w_p (records have R_VM_D with per-pixel
    factors)."""
    return pixel_vm(rec[R_VM], rec[R_VM_D], vc_w_p, params)


@nb.njit(cache=True, inline="always")
def _w_merge_record(paths, p, rec, pdf_f, pdf_r, params):
    """mis_full.w_merge_full of a merge record (records have R_PATH with the non-recursive MIS
    only)."""
    return w_merge_full(paths, p, int(rec[R_PATH]), int(rec[R_PLEN]), pdf_f, pdf_r, params)


@nb.njit(cache=True, inline="always")
def _count_found(pixel_mis, p, counted):
    pixel_mis.found[p] += counted


@stage
def camera_connect(lo, hi, scene, params, ray_query, queue, paths, light_vertices, film, pixel_mis):
    """Next-event estimation (s = 1) and connections to the vertices of one light sub-path (s >= 2)
    at each active path's non-specular vertex. Each shadow ray is traced where it is made
    (accel.occluded_one on the row's own ray slot k) and, if clear, added to the path's pixel.
    light_vertices None: a render without connections (pt), whose kernel compiles none of their code
    (a ninth of a cold pt start, docs/performance.md)."""
    for k in range(lo, hi):
        p = queue[k]
        if not paths.nonspec[p]:
            continue
        lobes = lobes_at(scene, paths, p)
        if params.en_nee > 0.0:
            ox, oy, oz, dx, dy, dz, tmax, cr, cg, cb, w = next_event(
                scene, params, ray_query, paths, p, lobes, pixel_mis
            )
            if w > 0.0 and not occluded_one(ray_query, k, ox, oy, oz, dx, dy, dz, tmax):
                add(film, params, p, paths.plen[p] + 1, 1, w, cr, cg, cb)
        if_present(
            light_vertices,
            connect_light_path,
            (scene, params, ray_query, k, paths, p, lobes, light_vertices, film, pixel_mis),
            None,
        )


@nb.njit(cache=True, inline="always")
def connect_light_path(
    scene, params, ray_query, k, paths, p, lobes, light_vertices, film, pixel_mis
):
    """The connections (s >= 2) of camera vertex p to the vertices of its light sub-path, each
    shadow ray traced on ray slot k."""
    if params.en_conn == 0.0 or light_vertices.path.shape[0] == 0:
        return
    plen = paths.plen[p]
    lp = p % params.n_light
    for q in range(light_vertices.start[lp], light_vertices.start[lp + 1]):
        if light_vertices.plen[q] + 1 + plen > params.max_len:
            break  # a light path's vertices are stored in increasing length
        ox, oy, oz, dx, dy, dz, tmax, cr, cg, cb, w = connect(
            scene, params, ray_query, paths, p, lobes, light_vertices, q, pixel_mis
        )
        if w > 0.0 and not occluded_one(ray_query, k, ox, oy, oz, dx, dy, dz, tmax):
            s = light_vertices.plen[q] + 1  # light vertices incl. the one on the light
            add(film, params, p, s + plen, s, w, cr, cg, cb)


@nb.njit(cache=True, inline="always")
def next_event(scene, params, ray_query, paths, p, lobes, pixel_mis):
    """Next-event estimation at camera vertex p: tech. rep. (44)-(45); the light and its point are
    drawn from the vertex's V_NEE_* numbers. lobes = lobes_at(scene, paths, p). Returns the shadow
    ray (origin, direction, tmax), its contribution and weight (weight 0: no ray)."""
    p_diffuse, p_glossy, cont = lobes
    plen = paths.plen[p]
    mt, m = material_of(scene.mats, scene.mat_tex, paths.row, p, paths.mat[p])
    px, py, pz = paths.pos[p, 0], paths.pos[p, 1], paths.pos[p, 2]
    n = (paths.n[p, 0], paths.n[p, 1], paths.n[p, 2])
    ns = (paths.ns[p, 0], paths.ns[p, 1], paths.ns[p, 2])
    w_fix = (-paths.d[p, 0], -paths.d[p, 1], -paths.d[p, 2])
    l = lights.pick_light(
        scene.light_cdf, rand(params.seed, params.iteration, p, vertex_dim(plen, V_NEE_PICK))
    )
    pick = scene.light_pmf[l]
    er, eg, eb, lx, ly, lz, dist, pdf_w, pdf_e, cos_l = lights.illuminate(
        scene,
        l,
        px,
        py,
        pz,
        rand(params.seed, params.iteration, p, vertex_dim(plen, V_NEE_POINT)),
        rand(params.seed, params.iteration, p, vertex_dim(plen, V_NEE_POINT + 1)),
    )
    if er == 0.0 and eg == 0.0 and eb == 0.0:
        return px, py, pz, lx, ly, lz, 0.0, 0.0, 0.0, 0.0, 0.0
    fr, fg, fb, cos_to, pdf_f, pdf_r = bsdf.evaluate_lobes(
        mt, m, p_diffuse, p_glossy, ns, w_fix, (lx, ly, lz), scene.mitsuba_rows
    )
    if fr == 0.0 and fg == 0.0 and fb == 0.0:
        return px, py, pz, lx, ly, lz, 0.0, 0.0, 0.0, 0.0, 0.0
    cos_to_g = cos_to
    if is_smooth(
        paths.n, paths.ns, p
    ):  # the contribution takes the shading cosine, MIS the geometric one
        corr, cos_to_g = shading_correction(n, ns, w_fix, (lx, ly, lz), False, frame_only(mt, m))
        if corr == 0.0:
            return px, py, pz, lx, ly, lz, 0.0, 0.0, 0.0, 0.0, 0.0
        cos_to *= corr  # 1 but for a normal or bump map's shadowing term
    pdf_f *= 0.0 if lights.is_delta_light(scene.lights, l) else cont
    pdf_r *= cont
    vm_w_p = vm_w_of(pixel_mis, p, params)
    light = NeeLight(pick * pdf_w, pdf_e, pdf_w, cos_l)
    w = w_next_event_px(
        camera_vcm(paths.vcm[p], plen, params),
        vc_of(paths, p, vm_w_p, params),
        pdf_f,
        pdf_r,
        light,
        cos_to_g,
        vm_w_p,
        params,
    )
    w = if_present(
        paths.mis,
        w_next_event_full,
        (paths, p, pdf_f, pdf_r, light, cos_to_g, dist, dist < INF, params),
        w,
    )
    g = w * cos_to / (pick * pdf_w)
    ox, oy, oz = spawn(ray_query, paths.prim[p], (px, py, pz), n, (lx, ly, lz))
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
        tmax = lights.shadow_tmax(scene.lights, l, ox, oy, oz, sx, sy, sz, tmax)
    return (
        ox,
        oy,
        oz,
        sx,
        sy,
        sz,
        tmax,
        g * er * fr * paths.thr[p, 0],
        g * eg * fg * paths.thr[p, 1],
        g * eb * fb * paths.thr[p, 2],
        w,
    )


@nb.njit(cache=True, inline="always")
def connect(scene, params, ray_query, paths, p, lobes, light_vertices, q, pixel_mis):
    """Connect camera vertex p to light vertex q: tech. rep. (40)-(41). lobes = lobes_at(scene,
    paths, p). Returns the shadow ray (origin, direction, tmax), its contribution and weight (weight
    0: no ray)."""
    p_diffuse, p_glossy, cont = lobes
    mt, m = material_of(scene.mats, scene.mat_tex, paths.row, p, paths.mat[p])
    px, py, pz = paths.pos[p, 0], paths.pos[p, 1], paths.pos[p, 2]
    n = (paths.n[p, 0], paths.n[p, 1], paths.n[p, 2])
    ns = (paths.ns[p, 0], paths.ns[p, 1], paths.ns[p, 2])
    w_fix = (-paths.d[p, 0], -paths.d[p, 1], -paths.d[p, 2])
    dx, dy, dz = (
        light_vertices.pos[q, 0] - px,
        light_vertices.pos[q, 1] - py,
        light_vertices.pos[q, 2] - pz,
    )
    dist2 = dx * dx + dy * dy + dz * dz
    dist = np.sqrt(dist2)
    if dist == 0.0:
        return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    dx, dy, dz = dx / dist, dy / dist, dz / dist
    fr, fg, fb, cos_cam, cpdf_f, cpdf_r = bsdf.evaluate_lobes(
        mt, m, p_diffuse, p_glossy, ns, w_fix, (dx, dy, dz), scene.mitsuba_rows
    )
    if fr == 0.0 and fg == 0.0 and fb == 0.0:
        return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    cpdf_f *= cont
    cpdf_r *= cont
    lmt, lm = material_of(scene.mats, scene.mat_tex, light_vertices.row, q, light_vertices.mat[q])
    light_n = (light_vertices.n[q, 0], light_vertices.n[q, 1], light_vertices.n[q, 2])
    light_ns = (light_vertices.ns[q, 0], light_vertices.ns[q, 1], light_vertices.ns[q, 2])
    light_w_fix = (light_vertices.wi[q, 0], light_vertices.wi[q, 1], light_vertices.wi[q, 2])
    gr, gg, gb, cos_l, lpdf_f, lpdf_r = bsdf.evaluate_light(
        lmt, lm, light_ns, light_w_fix, (-dx, -dy, -dz), scene.mitsuba_rows
    )
    if gr == 0.0 and gg == 0.0 and gb == 0.0:
        return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
    lcont = bsdf.continuation(lmt, lm, light_ns, light_w_fix, scene.mitsuba_rows)
    lpdf_f *= lcont
    lpdf_r *= lcont
    geom = cos_l * cos_cam / dist2
    cos_cam_g, cos_l_g = cos_cam, cos_l
    if is_smooth(
        paths.n, paths.ns, p
    ):  # shading cosines in the contribution, geometric ones in MIS
        corr, cos_cam_g = shading_correction(n, ns, w_fix, (dx, dy, dz), False, frame_only(mt, m))
        if corr == 0.0:
            return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
        geom *= corr  # 1 but for a normal or bump map's shadowing term
    if is_smooth(
        light_vertices.n, light_vertices.ns, q
    ):  # and the light vertex's adjoint correction
        corr, cos_l_g = shading_correction(
            light_n, light_ns, light_w_fix, (-dx, -dy, -dz), True, frame_only(lmt, lm)
        )
        if corr == 0.0:
            return px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0
        geom *= corr
    cpdf_a = cpdf_f * cos_l_g / dist2
    lpdf_a = lpdf_f * cos_cam_g / dist2
    vm_w_p = vm_w_of(pixel_mis, p, params)
    w = w_connect_px(
        light_vertices.vcm[q],
        vc_of(light_vertices, q, vm_w_p, params),
        lpdf_r,
        cpdf_a,
        camera_vcm(paths.vcm[p], paths.plen[p], params),
        vc_of(paths, p, vm_w_p, params),
        cpdf_r,
        lpdf_a,
        vm_w_p,
        params,
    )
    w = if_present(
        paths.mis,
        w_connect_full,
        (
            paths,
            p,
            light_vertices.path[q],
            light_vertices.plen[q],
            lpdf_a,
            cpdf_a,
            lpdf_r,
            cpdf_r,
            params,
        ),
        w,
    )
    g = w * geom
    ox, oy, oz = spawn(ray_query, paths.prim[p], (px, py, pz), n, (dx, dy, dz))
    # end just before the light vertex, offset (by the camera vertex's margin) to the side the
    # connection arrives from, and aim at that point: along d itself, the end's projection onto d
    # can lie past the light vertex's surface (between facing parallel walls whenever
    # cos < 1 / sqrt(2)), which then occludes the connection
    eps = ray_query.eps[paths.prim[p]]
    tx, ty, tz = offset(
        (light_vertices.pos[q, 0], light_vertices.pos[q, 1], light_vertices.pos[q, 2]),
        light_n,
        eps,
        (-dx, -dy, -dz),
    )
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
        g * fr * gr * paths.thr[p, 0] * light_vertices.thr[q, 0],
        g * fg * gg * paths.thr[p, 1] * light_vertices.thr[q, 1],
        g * fb * gb * paths.thr[p, 2] * light_vertices.thr[q, 2],
        w,
    )


# ---- the film's reconstruction filter (film.FilmFilter; film.py says what a pixel estimates) ----


@nb.njit(cache=True, inline="always")
def filter_value(rfilter, x):
    """The tabulated filter at offset x from a pixel's centre (Mitsuba 3's eval_discretized)."""
    n = rfilter.table.shape[0] - 1
    return rfilter.table[int(min(abs(x) * rfilter.scale, n))]


@nb.njit(cache=True, inline="always")
def filter_density(rfilter, jx, jy, x, y):
    """h_j(x, y) of pixel j = (jx, jy) at raster point (x, y): its filter over its integral."""
    return (
        filter_value(rfilter, x - jx - 0.5)
        * filter_value(rfilter, y - jy - 0.5)
        * rfilter.inv_x[jx]
        * rfilter.inv_y[jy]
    )


@nb.njit(cache=True, inline="always")
def footprint(rfilter, x, y):
    """The pixels whose filter can reach raster point (x, y): columns x0 .. x1 and rows y0 .. y1,
    clamped to the film."""
    r = rfilter.radius
    x0 = max(int(np.ceil(x - 0.5 - r)), 0)
    x1 = min(int(np.floor(x - 0.5 + r)), rfilter.inv_x.shape[0] - 1)
    y0 = max(int(np.ceil(y - 0.5 - r)), 0)
    y1 = min(int(np.floor(y - 0.5 + r)), rfilter.inv_y.shape[0] - 1)
    return x0, x1, y0, y1


@nb.njit(cache=True, inline="always")
def sample_point(camera, params, p):
    """The raster point of pixel p's camera sample in this iteration: kernels.camera.pixel_ray's
    jittered position, from the same numbers (tests/test_filters.py checks they agree)."""
    w = int(camera[C_W])
    x = (p % w) + rand(params.seed, params.iteration, p, D_PIXEL)
    y = (p // w) + rand(params.seed, params.iteration, p, D_PIXEL + 1)
    return x, y


@stage
def splat_camera(lo, hi, film, samples, rfilter, camera, params):
    """Each pixel j in lo .. hi - 1 gathers h_j(x_p) times the contributions of every camera sample
    p its filter reaches (samples: the pass's sums, row p camera path p's; x_p: sample_point). A
    sample's pixel p lies within ceil(radius - 1/2) pixels of j, since x_p is in pixel p. Each
    pixel adds the samples in the order of p and only its own pixel is written, whatever the
    threads."""
    w, h = int(camera[C_W]), int(camera[C_H])
    reach = int(np.ceil(rfilter.radius - 0.5))
    n_layers = samples.layers.shape[0]
    for j in range(lo, hi):
        jx, jy = j % w, j // w
        for py in range(max(jy - reach, 0), min(jy + reach, h - 1) + 1):
            for px in range(max(jx - reach, 0), min(jx + reach, w - 1) + 1):
                p = py * w + px
                x, y = sample_point(camera, params, p)
                f = filter_density(rfilter, jx, jy, x, y)
                if f == 0.0:
                    continue
                for c in range(3):
                    film.sum[j, c] += f * samples.sum[p, c]
                for li in range(n_layers):
                    for c in range(3):
                        film.layers[li, 0, j, c] += f * samples.layers[li, 0, p, c]
                        film.layers[li, 1, j, c] += f * samples.layers[li, 1, p, c]


def trace_camera_paths(
    accel, sc, cam, prm, film, lv, grid, sppm=None, pm=None, heuristic=None, kernel=None
):
    """Trace one camera sub-path per pixel and add every technique's contributions to the film.

    Wavefront with a queue of active paths (pbrt-v4 style): path state lives in a PathState
    indexed by pixel and stays in place; each bounce the queue keeps the paths still alive.
    sppm: SPPM's (gather, SppmState) (engine/sppm.py, which builds on this module and so hands its
    stage in): the visible points gather into the state with that stage instead of merging.
    pm: the per-pixel MIS constants (state.PixelMis; None: uniform, the iteration's own).
    heuristic: a user's MIS heuristic (state.FullMis), with prm.mis_mode > 0.
    kernel: the merge kernel (camera_merge; None: the box).
    A film with a filter (film.filter): the pass's sums per camera sample, then splat_camera."""
    n = prm.n_pixels
    rfilter, into = film.filter, film
    if rfilter is not None:  # the stages below write the samples' rows
        film = FilmArrays(np.zeros_like(into.sum), np.zeros_like(into.layers))
    ps = path_state(n, sc.mat_tex.shape[0] > 0, pm is not None)
    if prm.mis_mode > 0:  # the non-recursive MIS keeps every vertex's densities (mis_full.py)
        ps = ps._replace(mis=full_mis(n, prm.max_len, lv.pdfs, heuristic))
    parallel_for(camera_generate, n, cam, prm, ps, pm)
    active = np.arange(n, dtype=np.int64)
    clipped = clips(cam)
    while len(active):
        m = len(active)
        # every stage of a bounce touches only its own path's row (and pixel): one
        # fused pass of chunks
        stages = [accel.trace_stage(active, ps), (camera_hit, sc, prm, active, ps, film, pm)]
        if clipped:  # the first bounce only: later segments start on surfaces
            stages.insert(1, (unclip, cam, active, ps))
            clipped = False
        if prm.en_merge > 0 and sppm is not None:
            gather, st = sppm
            stages.append((gather, sc, prm, active, ps, st, grid))
        elif prm.en_merge > 0:
            stages.append((camera_merge, sc, prm, active, ps, film, grid, pm, kernel))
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
    if rfilter is not None:
        parallel_for(splat_camera, n, into, film, rfilter, cam, prm)
