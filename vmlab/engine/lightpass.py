"""Stage 1 of an iteration: trace the light sub-paths.

Wavefront over a queue of active paths: `emit` starts every path; then per bounce the
accelerator answers one batch of closest-hit queries (`Accel.trace`), `light_hit`
completes each new vertex (vertex.arrive) and connects it to the camera (light
tracing, t = 1, its shadow ray traced in place), the non-specular vertices are
appended to the stored LightVertices, `splat` adds the visible camera connections to
the film (each pixel's in queue order, whatever the threads; `splat_filtered` to every pixel the
film's reconstruction filter reaches, film.py), and `vertex.scatter` samples the next ray.
Where connections read them, the vertices are finally sorted by path (state.sort_by_path).

MIS quantities follow the VCM technical report (Georgiev et al. 2012): initialisation
eqs. (31)-(33), update on hit and scattering eqs. (34)-(36), specular scattering eqs.
(53)-(55). Technique classes are masked at creation: dVCM at the first light vertex
stands for next-event estimation (s = 1), later ones for connections (s >= 2); dVC's
initial term stands for s = 0.
"""

import numba as nb
import numpy as np

from ..accel import OFFSET_REL, occluded_one, spawn
from ..kernels import bsdf, lights
from ..kernels.camera import clip_reach, lens_point, lens_to_raster, pixel_at
from ..kernels.rng import D_EMIT, D_LIGHT_PICK, LIGHT_STREAM, V_LENS, rand, vertex_dim
from ..kernels.sampling import EPS_COSINE
from ..kernels.texture import material_of
from ..layout import (
    C_F,
    C_FAR,
    C_FWD,
    C_LENS,
    C_NEAR,
    C_POS,
    L_AREA,
    L_CENTRE,
    L_N,
    L_RADIUS,
    L_SPHERE,
    L_TYPE,
)
from ..mergegrid import build_grid_with
from ..parallel import parallel_for, parallel_stages, stage, threads
from .camerapass import filter_density, footprint
from .common import if_present, layer_index, mis
from .mis import light_init, lt_of, vc_of, vm_w_of, w_light_trace_px
from .mis_full import record_emit, record_hit, w_light_trace_full
from .state import (
    camera_splats,
    first_rows,
    full_mis,
    grow,
    light_vertices,
    merge_records,
    path_state,
    record_width,
    sort_by_path,
    store_vertices,
)
from .vertex import arrive, frame_only, is_smooth, scatter, shading_correction


@stage
def emit(lo, hi, scene, params, paths):
    """Start light sub-paths lo .. hi - 1: pick a light, sample its first ray."""
    for i in range(lo, hi):
        path = LIGHT_STREAM + i
        l = lights.pick_light(
            scene.light_cdf, rand(params.seed, params.iteration, path, D_LIGHT_PICK)
        )
        u1, u2 = (
            rand(params.seed, params.iteration, path, D_EMIT),
            rand(params.seed, params.iteration, path, D_EMIT + 1),
        )
        u3, u4 = (
            rand(params.seed, params.iteration, path, D_EMIT + 2),
            rand(params.seed, params.iteration, path, D_EMIT + 3),
        )
        start_light_path(scene, params, paths, i, l, u1, u2, u3, u4)
        if_present(
            paths.mis, record_emit, (scene, paths, i, l, scene.light_pmf[l], u1, u2, u3, u4), None
        )


@nb.njit(cache=True, inline="always")
def start_light_path(scene, params, paths, i, l, u1, u2, u3, u4):
    """Light sub-path i leaves light l along the ray lights.emit samples from (u1 .. u4), with its
    MIS quantities initialised (tech. rep. (31)-(33); the light's selection folded into both
    pdfs)."""
    pick = scene.light_pmf[l]
    r, g, b, ox, oy, oz, dx, dy, dz, pdf_e, pdf_d, cos_l = lights.emit(scene, l, u1, u2, u3, u4)
    pdf_e *= pick
    pdf_d *= pick
    t = int(scene.lights[l, L_TYPE])
    if t == L_AREA:  # leave the emitter's surface (accel.py explains the offset)
        eps = OFFSET_REL * max(abs(ox), abs(oy), abs(oz), 1e-30)
        ox += eps * scene.lights[l, L_N]
        oy += eps * scene.lights[l, L_N + 1]
        oz += eps * scene.lights[l, L_N + 2]
    elif t == L_SPHERE:  # the same, along the sphere's outward normal
        eps = OFFSET_REL * max(abs(ox), abs(oy), abs(oz), 1e-30) / scene.lights[l, L_RADIUS]
        ox += eps * (ox - scene.lights[l, L_CENTRE])
        oy += eps * (oy - scene.lights[l, L_CENTRE + 1])
        oz += eps * (oz - scene.lights[l, L_CENTRE + 2])
    paths.o[i, 0], paths.o[i, 1], paths.o[i, 2] = ox, oy, oz
    paths.d[i, 0], paths.d[i, 1], paths.d[i, 2] = dx, dy, dz
    paths.thr[i, 0], paths.thr[i, 1], paths.thr[i, 2] = r / pdf_e, g / pdf_e, b / pdf_e
    paths.finite[i] = lights.is_finite_light(scene.lights, l)
    paths.vcm[i], paths.vc[i], paths.vm[i] = light_init(
        pdf_e, pdf_d, cos_l, lights.is_delta_light(scene.lights, l), paths.finite[i], params
    )
    if_present(paths.vc_b, _start_affine, (paths, i), None)


@nb.njit(cache=True, inline="always")
def _start_affine(paths, i):
    paths.vc_b[i], paths.vm_d[i] = (
        0.0,
        paths.vc[i],
    )  # dVM = dVC vc_w: D = dVC, and no vm_w in dVC yet


@stage
def light_hit(lo, hi, scene, camera, params, ray_query, queue, paths, splats, pixel_mis):
    """Complete each active path's new vertex (vertex.arrive) and connect it to the camera (t = 1)
    into splats row k (pix -1: none). An emitter is a surface like any other here: its material
    decides (black absorbs)."""
    for k in range(lo, hi):
        i = queue[k]
        splats.pix[k] = -1
        paths.alive[i] = True
        if paths.prim[i] < 0:
            paths.alive[i] = paths.nonspec[i] = False
            continue
        cos_hit, _ = arrive(scene, params, paths, i, paths.plen[i] == 1 and not paths.finite[i])
        if paths.plen[i] == 1 and scene.sph_light.shape[0] > 0:
            paths.vcm[i] *= sphere_first_hit(scene, params, paths, i)
        if cos_hit < EPS_COSINE:
            paths.alive[i] = paths.nonspec[i] = False
            continue
        if_present(paths.mis, record_hit, (scene, params, paths, i, cos_hit, True), None)
        if paths.nonspec[i] and params.en_lt > 0.0:
            ox, oy, oz, dx, dy, dz, dist, cr, cg, cb, cur, cug, cub, pix, layer, x, y = light_trace(
                scene, camera, params, ray_query, paths, i, pixel_mis
            )
            if pix >= 0 and not occluded_one(ray_query, k, ox, oy, oz, dx, dy, dz, dist):
                splats.c[k, 0], splats.c[k, 1], splats.c[k, 2] = cr, cg, cb
                splats.cu[k, 0], splats.cu[k, 1], splats.cu[k, 2] = cur, cug, cub
                splats.pix[k], splats.layer[k] = pix, layer
                splats.xy[k, 0], splats.xy[k, 1] = x, y
        if paths.plen[i] + 2 > params.max_len:  # the next vertex could make no path short enough
            paths.alive[i] = False


@nb.njit(cache=True, inline="always")
def sphere_first_hit(scene, params, paths, i):
    """Mis(directPdfA / cosAtLight) of light path i's first vertex if it left a sphere light,
    else 1: the cone's solid-angle pdf seen from the hit over the squared distance (lights.emit put
    cosAtLight in directPdfA's place, as the pdf depends on this point). The light is drawn again
    from the path's numbers, as emit drew it."""
    l = lights.pick_light(
        scene.light_cdf, rand(params.seed, params.iteration, LIGHT_STREAM + i, D_LIGHT_PICK)
    )
    if int(scene.lights[l, L_TYPE]) != L_SPHERE:
        return 1.0
    pdf_w = lights.sphere_direct_pdf(
        scene.lights, l, paths.pos[i, 0], paths.pos[i, 1], paths.pos[i, 2]
    )
    return mis(pdf_w / (paths.t[i] * paths.t[i]), params.beta)


@nb.njit(cache=True, inline="always")
def light_trace(scene, camera, params, ray_query, paths, i, pixel_mis):
    """Light tracing (t = 1) from light sub-path i's vertex, tech. rep. (46)-(47): weight against
    every technique with more camera vertices, for the pixel it lands on (pm: state.PixelMis,
    None: uniform). Returns the shadow ray (origin, direction, length), the weighted and unweighted
    contribution, the pixel (-1: none), the layer row (-1: none) and the raster point. A thin
    lens's camera vertex is a point of its aperture drawn from the vertex's V_LENS numbers
    (kernels/camera.py: the contribution and the weights are the pinhole's formulas from that
    point). Its MIS weight is the pixel's own also on a film with a filter: there, as on the box,
    the camera's samples are uniform over the pixel, and each adds to its neighbours what this adds
    to them (splat_filtered)."""
    px, py, pz = paths.pos[i, 0], paths.pos[i, 1], paths.pos[i, 2]
    nx, ny, nz = paths.n[i, 0], paths.n[i, 1], paths.n[i, 2]
    sx, sy, sz = paths.ns[i, 0], paths.ns[i, 1], paths.ns[i, 2]
    wix, wiy, wiz = -paths.d[i, 0], -paths.d[i, 1], -paths.d[i, 2]
    mt, m = material_of(scene.mats, scene.mat_tex, paths.row, i, paths.mat[i])
    ex, ey, ez = camera[C_POS], camera[C_POS + 1], camera[C_POS + 2]
    if camera[C_LENS] > 0.0:
        dim = vertex_dim(paths.plen[i], V_LENS)
        ex, ey, ez = lens_point(
            camera,
            rand(params.seed, params.iteration, LIGHT_STREAM + i, dim),
            rand(params.seed, params.iteration, LIGHT_STREAM + i, dim + 1),
        )
    dx, dy, dz = ex - px, ey - py, ez - pz
    cos_cam = -(camera[C_FWD] * dx + camera[C_FWD + 1] * dy + camera[C_FWD + 2] * dz)
    none = (px, py, pz, dx, dy, dz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1, -1, 0.0, 0.0)
    if cos_cam <= 0.0:
        return none
    x, y, inside = lens_to_raster(camera, ex, ey, ez, px, py, pz)
    if not inside:
        return none
    dist2 = dx * dx + dy * dy + dz * dz
    dist = np.sqrt(dist2)
    reach = dist  # how much of the way to the camera can occlude the vertex
    if camera[C_NEAR] > 0.0 or camera[C_FAR] < np.inf:
        reach = clip_reach(camera, px, py, pz, dist)
        if reach <= 0.0:
            return none
    dx, dy, dz = dx / dist, dy / dist, dz / dist
    cos_cam /= dist
    fr, fg, fb, cos_to_cam, pdf_f, pdf_r = bsdf.evaluate_light(
        mt, m, (sx, sy, sz), (wix, wiy, wiz), (dx, dy, dz), scene.mitsuba_rows
    )
    if fr == 0.0 and fg == 0.0 and fb == 0.0:
        return none
    pdf_r *= bsdf.continuation(mt, m, (sx, sy, sz), (wix, wiy, wiz), scene.mitsuba_rows)
    corr, cos_to_cam_g = 1.0, cos_to_cam
    if is_smooth(
        paths.n, paths.ns, i
    ):  # the adjoint correction; MIS converts with the geometric cosine
        corr, cos_to_cam_g = shading_correction(
            (nx, ny, nz), (sx, sy, sz), (wix, wiy, wiz), (dx, dy, dz), True, frame_only(mt, m)
        )
        if corr == 0.0:
            return none
    # image-plane (unit pixel area) density -> surface area density at the vertex
    r_img = camera[C_F] / cos_cam
    image_to_surface = r_img * r_img / cos_cam * cos_to_cam_g / dist2
    pix = pixel_at(camera, x, y)
    vm_w_p = vm_w_of(pixel_mis, pix, params)
    w = w_light_trace_px(
        paths.vcm[i],
        vc_of(paths, i, vm_w_p, params),
        pdf_r,
        image_to_surface,
        vm_w_p,
        lt_of(pixel_mis, pix),
        params,
    )
    w = if_present(
        paths.mis, w_light_trace_full, (paths, i, pdf_r, image_to_surface, dist, params), w
    )
    s = image_to_surface / params.n_light
    if corr != 1.0 or cos_to_cam_g != cos_to_cam:
        s *= corr * cos_to_cam / cos_to_cam_g
    cu_r, cu_g, cu_b = paths.thr[i, 0] * fr * s, paths.thr[i, 1] * fg * s, paths.thr[i, 2] * fb * s
    ox, oy, oz = spawn(ray_query, paths.prim[i], (px, py, pz), (nx, ny, nz), (dx, dy, dz))
    k_len = paths.plen[i] + 1
    layer = layer_index(k_len, k_len) if k_len <= params.layer_max else -1
    return (
        ox,
        oy,
        oz,
        dx,
        dy,
        dz,
        reach,
        w * cu_r,
        w * cu_g,
        w * cu_b,
        cu_r,
        cu_g,
        cu_b,
        pix,
        layer,
        x,
        y,
    )


@stage
def splat(lo, hi, film, splats):
    """Add the visible light-tracing contributions that land on pixels lo .. hi - 1. Many paths may
    land on one pixel, so each call owns a band of pixels and scans every splat: a pixel's
    contributions are added in queue order, whatever the number of bands, so the sums do not depend
    on the threads."""
    for k in range(splats.pix.shape[0]):
        p = splats.pix[k]
        if p < lo or p >= hi:
            continue
        for c in range(3):
            film.sum[p, c] += splats.c[k, c]
        li = splats.layer[k]
        if li >= 0:
            for c in range(3):
                film.layers[li, 0, p, c] += splats.c[k, c]
                film.layers[li, 1, p, c] += splats.cu[k, c]


@stage
def splat_filtered(lo, hi, film, splats, rfilter):
    """splat on a film with a reconstruction filter: a visible connection at raster point x adds
    h_j(x) times its contribution to every pixel j in lo .. hi - 1 that the filter reaches
    (camerapass.filter_density). Rows in queue order for every pixel, whatever the bands."""
    width = rfilter.inv_x.shape[0]
    for k in range(splats.pix.shape[0]):
        if splats.pix[k] < 0:
            continue
        x, y = splats.xy[k, 0], splats.xy[k, 1]
        x0, x1, y0, y1 = footprint(rfilter, x, y)
        if y1 * width + x1 < lo or y0 * width + x0 >= hi:
            continue
        li = splats.layer[k]
        for jy in range(y0, y1 + 1):
            for jx in range(x0, x1 + 1):
                p = jy * width + jx
                if p < lo or p >= hi:
                    continue
                h = filter_density(rfilter, jx, jy, x, y)
                if h == 0.0:
                    continue
                for c in range(3):
                    film.sum[p, c] += h * splats.c[k, c]
                if li >= 0:
                    for c in range(3):
                        film.layers[li, 0, p, c] += h * splats.c[k, c]
                        film.layers[li, 1, p, c] += h * splats.cu[k, c]


def trace_light_paths(accel, sc, cam, prm, film, pm=None, heuristic=None):
    """Trace prm.n_light light sub-paths; splat light tracing into film; return the stored
    LightVertices. pm: the per-pixel MIS constants (state.PixelMis; None: uniform, the iteration's
    own). heuristic: a user's MIS heuristic (state.FullMis), with prm.mis_mode > 0.

    State stays at the path's row; stored vertices are appended bounce by bounce (storage grows
    with the vertices made, not with paths times maximum length) and finally sorted by path."""
    n = prm.n_light
    textured, pixel = sc.mat_tex.shape[0] > 0, pm is not None
    ps = path_state(n, textured, pixel)
    if prm.mis_mode > 0:  # the non-recursive MIS keeps every vertex's densities (mis_full.py)
        ps = ps._replace(mis=full_mis(n, prm.max_len, heuristic=heuristic))
    parallel_for(emit, n, sc, prm, ps)
    storing = prm.en_conn > 0 or prm.en_merge > 0
    # a light path stores at most one vertex a bounce, about two in a closed box (resources.py):
    # room for three saves the copies of growing (state.grow) in most scenes
    stored = light_vertices(n * min(3, prm.max_len) if storing else 0, n, textured, pixel)
    count = 0
    active = np.arange(n, dtype=np.int64)
    while len(active):
        m = len(active)
        splats = camera_splats(m)
        stages = [
            accel.trace_stage(active, ps),
            (light_hit, sc, cam, prm, accel.query(m), active, ps, splats, pm),
        ]
        moving = (scatter, sc, prm, accel.query(m), active, ps, True)
        if not storing:  # light tracing alone: nothing between the hit and the next ray
            stages.append(moving)
        accel.count_seconds(parallel_stages(m, *stages))
        if prm.en_lt > 0 and film.filter is None:
            parallel_for(
                splat, prm.n_pixels, film, splats, chunks=threads()
            )  # one band per thread: one scan each
        elif prm.en_lt > 0:
            parallel_for(splat_filtered, prm.n_pixels, film, splats, film.filter, chunks=threads())
        if storing:  # the vertices that can connect and merge, in queue order, from row `count` on
            keep = ps.nonspec[active]
            slots = np.cumsum(keep) + (count - 1)
            new = int(slots[-1]) + 1 - count
            stages = [moving]
            if new:
                stored = grow(stored, count, count + new)
                stages.insert(
                    0, (store_vertices, active, slots, ps, stored)
                )  # before scatter moves the path on
                count += new
            parallel_stages(m, *stages)
        active = active[ps.alive[active]]
    # connections read a light path's vertices at start[p] .. start[p + 1] - 1; merging reads only
    # the merge grid's records (whose bucket order is its own), so without connections the sort is
    # skipped
    lv = sort_by_path(stored, count) if prm.en_conn > 0 else first_rows(stored, count)
    return lv._replace(pdfs=ps.mis.own) if prm.mis_mode > 0 else lv


def build_merge_grid(sc, lv, radius):
    """The merge grid of radius r over light vertices lv: its rows are their merge records
    (layout.R_*)."""
    return build_grid_with(lv.pos, radius, record_width(lv), merge_records, sc, lv)
