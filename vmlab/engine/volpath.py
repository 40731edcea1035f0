"""Volumetric path tracing (`pt` in a scene with participating media): next-event estimation and
phase / BSDF sampling with MIS, through homogeneous and grid media and null interfaces.

A scene without media never reaches this module (render.py dispatches on Scene.media), so the
surface-only kernels compile no media code and stay as they are. Here each camera path is one
loop of its own (a megakernel per pixel, closest_one / its ray slot), since a flight through a
medium, a null interface and a scattering differ in what they do next; docs/media.md ("Volumetric
path tracing") states the semantics, which follow Mitsuba 3's volpath (src/integrators/
volpath.cpp):

* the path starts in the camera's medium and samples one colour channel (kernels/media.py,
  `sample_channel`); after each ray query the current medium's free flight (closed form or delta
  tracking, up to the surface) gives a medium vertex or the surface;
* a medium vertex and a surface scattering each count one segment towards max_len; a null
  interface (MediaArrays.null_material) is crossed without a vertex and without counting, and
  every crossing of a shape with media moves the path into the medium on the side it leaves to
  (interior where dot(d, n) < 0, n the geometric normal);
* next-event estimation at surface vertices and at medium vertices whose medium samples
  emitters; the shadow ray's transmittance multiplies the medium segments between null
  interfaces (closed form, ratio tracking) and any other surface blocks it;
* MIS weights with the solid-angle densities of the two directions at the last real vertex
  (the light's, pick * pdf_A * d^2 / cos, against the BSDF's or the phase function's), Mitsuba's
  volpath choice: the free-flight densities are the same for both techniques' paths up to the
  segment's end and cancel (transmittance is estimated, not sampled, on the shadow ray), so any
  weights of those densities that sum to one are unbiased (Veach 1997, ch. 9). The power is the
  render's (--mis-beta; 2 is Mitsuba's power heuristic). A medium vertex has no cosine.
* Russian roulette at surfaces as the engine's (bsdf.continuation); none at medium vertices,
  whose albedo is already in the throughput (max_len bounds those paths).
"""

import math

import numba as nb
import numpy as np

from ..accel import OFFSET_REL, closest_one, spawn
from ..kernels import bsdf, lights
from ..kernels.camera import camera_ray, clip_span
from ..kernels.media import (
    TRACK_STRIDE,
    free_flight,
    phase_eval,
    phase_sample,
    sample_channel,
    transmittance,
)
from ..kernels.rng import V_BSDF, V_NEE_PICK, V_NEE_POINT, V_ROULETTE, rand, vertex_dim
from ..kernels.sampling import EPS_COSINE
from ..kernels.texture import material_of
from ..layout import EVENT_NONE, EVENT_REFLECT, MED_G, MED_PHASE, MED_SAMPLE_EMITTERS
from ..parallel import parallel_for, stage
from .camerapass import add, lobes_at, splat_camera
from .common import mis, surface
from .state import FilmArrays, path_state
from .vertex import arrive, frame_only, is_smooth, shading_correction

INF = 1e30
# Dimensions of a path's numbers beyond the vertex slots (kernels/rng.py): the channel once per
# path, in the camera's block of slots (vertex_dim(0, .); D_PIXEL and D_LENS take 0 .. 3); per
# event e (a flight, a crossing or a vertex, counted from 1 so that no two share a block) the
# block vertex_dim(e, .): a surface vertex's V_* slots, a medium vertex's next-event slots and
# the phase function's two (a medium vertex samples no BSDF: it takes those numbers), and the
# flight's tracking walk at V_FLIGHT (DIMS_PER_VERTEX = 8; V_* use 0 .. 6). The shadow ray's
# walks lie above slot 0's number (V_NEE_PICK, drawn at TRACK_STRIDE multiple 0 only): segment j
# walks from (1 + j 2^16) TRACK_STRIDE on, so no two walks meet before 2^16 collisions.
D_CHANNEL = 4
V_FLIGHT = 7
V_PHASE = V_BSDF
SHADOW_WALK = TRACK_STRIDE  # the first segment's walk, above slot V_NEE_PICK's number
SEGMENT_STRIDE = np.uint64(1 << 16) * TRACK_STRIDE  # between the walks of a shadow ray's segments


@nb.njit(cache=True, inline="always")
def _side_medium(media, scene, prim, nx, ny, nz, dx, dy, dz, current):
    """The medium a ray of direction d is in after it leaves primitive prim (geometric normal n,
    outward as common.surface gives it): the interior where dot(d, n) < 0, else the exterior
    (Mitsuba's target_medium); `current` where the shape bounds no medium."""
    n_tri = scene.tri_v.shape[0]
    if prim < n_tri:
        inside, outside = media.tri_interior[prim], media.tri_exterior[prim]
    else:
        inside, outside = media.sph_interior[prim - n_tri], media.sph_exterior[prim - n_tri]
    if inside < 0 and outside < 0:
        return current
    return inside if nx * dx + ny * dy + nz * dz < 0.0 else outside


@nb.njit(cache=True, inline="always")
def _material(scene, prim):
    n_tri = scene.tri_v.shape[0]
    return scene.tri_mat[prim] if prim < n_tri else scene.sph_mat[prim - n_tri]


@nb.njit(cache=True)
def shadow_transmittance(scene, media, ray_query, slot, o, d, tmax, medium, seed, it, path, dim):
    """(T_r, T_g, T_b) along o + s d, 0 < s < tmax, starting in `medium`: the product of every
    medium segment's transmittance (kernels/media.py), crossing null interfaces; 0 where any other
    surface lies on the ray (Mitsuba's eval_null_transmission is 0 there). Each segment's tracking
    walk takes dimensions of its own (dim + j SEGMENT_STRIDE, j the segment)."""
    ox, oy, oz = o
    dx, dy, dz = d
    t0 = t1 = t2 = 1.0
    null = media.null_material[0]
    j = np.uint64(0)
    while True:
        t, prim, u, v = closest_one(ray_query, slot, ox, oy, oz, dx, dy, dz)
        end = t >= tmax
        seg = tmax if end else t
        if medium >= 0:
            a, b, c = transmittance(
                media.media,
                media.grid_head,
                media.grid_data,
                medium,
                ox,
                oy,
                oz,
                dx,
                dy,
                dz,
                min(seg, INF),
                seed,
                it,
                path,
                dim + j,
            )
            t0, t1, t2 = t0 * a, t1 * b, t2 * c
        if end or (t0 == 0.0 and t1 == 0.0 and t2 == 0.0):
            return t0, t1, t2
        if _material(scene, prim) != null:
            return 0.0, 0.0, 0.0
        px, py, pz, nx, ny, nz, _, _ = surface(scene, prim, (ox, oy, oz), d, t, u, v)
        medium = _side_medium(media, scene, prim, nx, ny, nz, dx, dy, dz, medium)
        qx, qy, qz = spawn(ray_query, prim, (px, py, pz), (nx, ny, nz), d)
        tmax -= (qx - ox) * dx + (qy - oy) * dy + (qz - oz) * dz
        ox, oy, oz = qx, qy, qz
        j += SEGMENT_STRIDE


@nb.njit(cache=True, inline="always")
def _light_sample(scene, params, path, dim, px, py, pz):
    """(l, pick, er, eg, eb, lx, ly, lz, dist, pdf_w, cos_l): a light and a point on it for
    next-event estimation from (px, py, pz), from the vertex's V_NEE_* numbers."""
    l = lights.pick_light(
        scene.light_cdf, rand(params.seed, params.iteration, path, dim + V_NEE_PICK)
    )
    er, eg, eb, lx, ly, lz, dist, pdf_w, _, cos_l = lights.illuminate(
        scene,
        l,
        px,
        py,
        pz,
        rand(params.seed, params.iteration, path, dim + V_NEE_POINT),
        rand(params.seed, params.iteration, path, dim + V_NEE_POINT + 1),
    )
    return l, scene.light_pmf[l], er, eg, eb, lx, ly, lz, dist, pdf_w, cos_l


@nb.njit(cache=True, inline="always")
def _shadow_ray(scene, l, ox, oy, oz, px, py, pz, lx, ly, lz, dist):
    """(direction, tmax) of the shadow ray from origin o (the vertex p, offset) to the light point
    at p + dist l, as camerapass.next_event aims it (just short of the light's point)."""
    if dist >= INF:
        return lx, ly, lz, INF
    qx, qy, qz = px + dist * lx, py + dist * ly, pz + dist * lz
    sx, sy, sz = qx - ox, qy - oy, qz - oz
    to_q = math.sqrt(sx * sx + sy * sy + sz * sz)
    sx, sy, sz = sx / to_q, sy / to_q, sz / to_q
    tmax = to_q - OFFSET_REL * max(abs(qx), abs(qy), abs(qz), dist)
    return sx, sy, sz, lights.shadow_tmax(scene.lights, l, ox, oy, oz, sx, sy, sz, tmax)


@nb.njit(cache=True, inline="always")
def _w_nee(params, pdf_light, pdf_dir):
    """Next-event's weight against direction sampling (0 density for delta lights)."""
    a = mis(pdf_light, params.beta)
    return a / (a + mis(pdf_dir, params.beta) * params.en_s0)


@nb.njit(cache=True)
def _medium_nee(scene, media, params, ray_query, k, p, dim, m, x, wi, medium_thr):
    """(r, g, b) of next-event estimation at a medium vertex x (3-tuples) of medium m, wi pointing
    back along the arriving ray; medium_thr: the path's throughput there."""
    px, py, pz = x
    l, pick, er, eg, eb, lx, ly, lz, dist, pdf_w, cos_l = _light_sample(
        scene, params, p, dim, px, py, pz
    )
    if (er == 0.0 and eg == 0.0 and eb == 0.0) or pdf_w <= 0.0:
        return 0.0, 0.0, 0.0
    row = media.media[m]
    ph = phase_eval(int(row[MED_PHASE]), row[MED_G], wi[0], wi[1], wi[2], lx, ly, lz)
    sx, sy, sz, tmax = _shadow_ray(scene, l, px, py, pz, px, py, pz, lx, ly, lz, dist)
    tr, tg, tb = shadow_transmittance(
        scene,
        media,
        ray_query,
        k,
        x,
        (sx, sy, sz),
        tmax,
        m,
        params.seed,
        params.iteration,
        p,
        np.uint64(dim + V_NEE_PICK) + SHADOW_WALK,
    )
    delta = lights.is_delta_light(scene.lights, l)
    w = _w_nee(params, pick * pdf_w, 0.0 if delta else ph)
    g = w * ph / (pick * pdf_w)
    r, gg, b = medium_thr
    return g * er * tr * r, g * eg * tg * gg, g * eb * tb * b


@nb.njit(cache=True)
def _surface_nee(scene, media, params, ray_query, k, p, dim, paths, lobes, prim, ng, medium):
    """(r, g, b) of next-event estimation at surface vertex p (its state in paths, as
    vertex.arrive left it; ng its outward geometric normal), in `medium` where the surface bounds
    none."""
    p_diffuse, p_glossy, _ = lobes
    mt, mm = material_of(scene.mats, scene.mat_tex, paths.row, p, paths.mat[p])
    px, py, pz = paths.pos[p, 0], paths.pos[p, 1], paths.pos[p, 2]
    n = (paths.n[p, 0], paths.n[p, 1], paths.n[p, 2])
    ns = (paths.ns[p, 0], paths.ns[p, 1], paths.ns[p, 2])
    w_fix = (-paths.d[p, 0], -paths.d[p, 1], -paths.d[p, 2])
    l, pick, er, eg, eb, lx, ly, lz, dist, pdf_w, cos_l = _light_sample(
        scene, params, p, dim, px, py, pz
    )
    if (er == 0.0 and eg == 0.0 and eb == 0.0) or pdf_w <= 0.0:
        return 0.0, 0.0, 0.0
    fr, fg, fb, cos_to, pdf_f, _ = bsdf.evaluate_lobes(
        mt, mm, p_diffuse, p_glossy, ns, w_fix, (lx, ly, lz), scene.mitsuba_rows
    )
    if fr == 0.0 and fg == 0.0 and fb == 0.0:
        return 0.0, 0.0, 0.0
    if is_smooth(paths.n, paths.ns, p):
        corr, _ = shading_correction(n, ns, w_fix, (lx, ly, lz), False, frame_only(mt, mm))
        if corr == 0.0:
            return 0.0, 0.0, 0.0
    ox, oy, oz = spawn(ray_query, prim, (px, py, pz), n, (lx, ly, lz))
    sx, sy, sz, tmax = _shadow_ray(scene, l, ox, oy, oz, px, py, pz, lx, ly, lz, dist)
    m0 = _side_medium(media, scene, prim, ng[0], ng[1], ng[2], lx, ly, lz, medium)
    tr, tg, tb = shadow_transmittance(
        scene,
        media,
        ray_query,
        k,
        (ox, oy, oz),
        (sx, sy, sz),
        tmax,
        m0,
        params.seed,
        params.iteration,
        p,
        np.uint64(dim + V_NEE_PICK) + SHADOW_WALK,
    )
    delta = lights.is_delta_light(scene.lights, l)
    w = _w_nee(params, pick * pdf_w, 0.0 if delta else pdf_f)
    g = w * cos_to / (pick * pdf_w)
    return (
        g * er * fr * tr * paths.thr[p, 0],
        g * eg * fg * tg * paths.thr[p, 1],
        g * eb * fb * tb * paths.thr[p, 2],
    )


@nb.njit(cache=True, inline="always")
def _hit_weight(params, direct, pdf_dir, pdf_light):
    """The weight of emission reached by direction sampling: 1 where only it can make the path
    (the camera's first segment, or after delta scattering: `direct`)."""
    if direct:
        return 1.0
    if params.en_s0 == 0.0:
        return 0.0
    a = mis(pdf_dir, params.beta)
    return a / (a + mis(pdf_light, params.beta) * params.en_nee)


@stage
def volpath_paths(lo, hi, scene, media, camera, params, ray_query, paths, film):
    """Camera paths lo .. hi - 1 of one iteration, each traced to its end (see the module's
    docstring); contributions go to the path's pixel of `film` (layer k = segments, column 0 an
    emission hit, 1 next-event)."""
    seed, it = params.seed, params.iteration
    null = media.null_material[0]
    for p in range(lo, hi):
        ox, oy, oz, dx, dy, dz = camera_ray(camera, seed, it, p)
        near, far = clip_span(camera, dx, dy, dz)
        far -= near  # the ray starts on the near plane and ends at the far one, as Mitsuba's
        channel = sample_channel(rand(seed, it, p, np.uint64(D_CHANNEL)))
        medium = media.camera_medium[0]
        thr0 = thr1 = thr2 = 1.0
        plen = 1  # segments from the camera to the vertex the current ray will reach
        event = 0  # flights, crossings and vertices so far: each draws numbers of its own
        direct = True  # only direction sampling can make the path so far (Mitsuba's count_direct)
        pdf_dir = 0.0  # solid-angle density of the last real vertex's sampled direction
        lx, ly, lz = ox, oy, oz  # the last real vertex
        while True:
            t, prim, u, v = closest_one(ray_query, p, ox, oy, oz, dx, dy, dz)
            if t > far:
                t, prim = np.inf, -1
            far = INF
            event += 1
            dim = vertex_dim(event, 0)
            if medium >= 0:
                ts, scattered, w0, w1, w2 = free_flight(
                    media.media,
                    media.grid_head,
                    media.grid_data,
                    medium,
                    ox,
                    oy,
                    oz,
                    dx,
                    dy,
                    dz,
                    min(t, INF),
                    channel,
                    False,
                    seed,
                    it,
                    p,
                    np.uint64(dim + V_FLIGHT),
                )
                thr0, thr1, thr2 = thr0 * w0, thr1 * w1, thr2 * w2
                if thr0 == 0.0 and thr1 == 0.0 and thr2 == 0.0:
                    break
                if scattered:
                    if plen >= params.max_len:
                        break
                    x = (ox + ts * dx, oy + ts * dy, oz + ts * dz)
                    wi = (-dx, -dy, -dz)
                    row = media.media[medium]
                    sample_emitters = row[MED_SAMPLE_EMITTERS] > 0.0 and params.en_nee > 0.0
                    if sample_emitters:
                        cr, cg, cb = _medium_nee(
                            scene,
                            media,
                            params,
                            ray_query,
                            p,
                            p,
                            dim,
                            medium,
                            x,
                            wi,
                            (thr0, thr1, thr2),
                        )
                        add(film, params, p, plen + 1, 1, 1.0, cr, cg, cb)
                    dx, dy, dz, pdf_dir = phase_sample(
                        int(row[MED_PHASE]),
                        row[MED_G],
                        wi[0],
                        wi[1],
                        wi[2],
                        rand(seed, it, p, dim + V_PHASE),
                        rand(seed, it, p, dim + V_PHASE + 1),
                    )
                    # the phase function is sampled exactly: value / pdf = 1
                    ox, oy, oz = x
                    lx, ly, lz = x
                    direct = not sample_emitters
                    plen += 1
                    continue
            if prim < 0:  # escaped: the background light, if any
                light = scene.background[0]
                if light >= 0:
                    er, eg, eb, pdf_a, _ = lights.radiance(scene, light, ox, oy, oz, dx, dy, dz, t)
                    w = _hit_weight(params, direct, pdf_dir, scene.light_pmf[light] * pdf_a)
                    add(film, params, p, plen, 0, w, w * thr0 * er, w * thr1 * eg, w * thr2 * eb)
                break
            hx, hy, hz, nx, ny, nz, mat, light = surface(
                scene, prim, (ox, oy, oz), (dx, dy, dz), t, u, v
            )
            if mat == null:  # a null interface: crossed, no vertex, no segment counted
                medium = _side_medium(media, scene, prim, nx, ny, nz, dx, dy, dz, medium)
                ox, oy, oz = spawn(ray_query, prim, (hx, hy, hz), (nx, ny, nz), (dx, dy, dz))
                continue
            paths.o[p, 0], paths.o[p, 1], paths.o[p, 2] = ox, oy, oz
            paths.d[p, 0], paths.d[p, 1], paths.d[p, 2] = dx, dy, dz
            paths.t[p], paths.prim[p], paths.u[p], paths.v[p] = t, prim, u, v
            paths.plen[p] = plen
            cos_hit, light = arrive(scene, params, paths, p, False)
            light = lights.hit_light(scene, prim, light)
            if light >= 0:
                # seen from the last real vertex, whose solid angle MIS compares (a sphere light's
                # density is its cone's from there), across any null crossings since
                ex, ey, ez = hx - lx, hy - ly, hz - lz
                d2 = ex * ex + ey * ey + ez * ez
                er, eg, eb, pdf_a, _ = lights.radiance(
                    scene, light, lx, ly, lz, dx, dy, dz, math.sqrt(d2)
                )
                if er != 0.0 or eg != 0.0 or eb != 0.0:
                    pdf_light = scene.light_pmf[light] * pdf_a * d2 / max(cos_hit, 1e-300)
                    w = _hit_weight(params, direct, pdf_dir, pdf_light)
                    add(film, params, p, plen, 0, w, w * thr0 * er, w * thr1 * eg, w * thr2 * eb)
            if cos_hit < EPS_COSINE or plen >= params.max_len:
                break
            paths.thr[p, 0], paths.thr[p, 1], paths.thr[p, 2] = thr0, thr1, thr2
            lobes = lobes_at(scene, paths, p)
            ng = (nx, ny, nz)
            if paths.nonspec[p] and params.en_nee > 0.0 and plen + 1 <= params.max_len:
                cr, cg, cb = _surface_nee(
                    scene, media, params, ray_query, p, p, dim, paths, lobes, prim, ng, medium
                )
                add(film, params, p, plen + 1, 1, 1.0, cr, cg, cb)
            mt, mm = material_of(scene.mats, scene.mat_tex, paths.row, p, paths.mat[p])
            n = (paths.n[p, 0], paths.n[p, 1], paths.n[p, 2])
            ns = (paths.ns[p, 0], paths.ns[p, 1], paths.ns[p, 2])
            w_fix = (-dx, -dy, -dz)
            f_bsdf, wo, pdf, cos_out, ev = bsdf.sample(
                mt,
                mm,
                ns,
                w_fix,
                False,
                (
                    rand(seed, it, p, dim + V_BSDF),
                    rand(seed, it, p, dim + V_BSDF + 1),
                    rand(seed, it, p, dim + V_BSDF + 2),
                ),
                scene.mitsuba_rows,
            )
            if ev == EVENT_NONE or pdf <= 0.0:
                break
            cont = bsdf.continuation(mt, mm, ns, w_fix, scene.mitsuba_rows)
            if rand(seed, it, p, dim + V_ROULETTE) > cont:
                break
            corr = 1.0
            if is_smooth(paths.n, paths.ns, p):
                corr, _ = shading_correction(n, ns, w_fix, wo, False, frame_only(mt, mm))
                if corr == 0.0:
                    break
            f = corr * cos_out / (pdf * cont)
            thr0, thr1, thr2 = thr0 * f_bsdf[0] * f, thr1 * f_bsdf[1] * f, thr2 * f_bsdf[2] * f
            medium = _side_medium(media, scene, prim, nx, ny, nz, wo[0], wo[1], wo[2], medium)
            ox, oy, oz = spawn(ray_query, prim, (hx, hy, hz), n, wo)
            dx, dy, dz = wo
            lx, ly, lz = paths.pos[p, 0], paths.pos[p, 1], paths.pos[p, 2]
            pdf_dir = pdf
            direct = ev >= EVENT_REFLECT
            plen += 1


def path_tracing(accel, sc, cam, prm, film, media=None):
    """One iteration of volumetric path tracing (the integrators' signature, with the scene's
    MediaArrays): one camera path per pixel; a film with a filter gets the samples' sums
    splatted (camerapass.splat_camera)."""
    n = prm.n_pixels
    rfilter, into = film.filter, film
    if rfilter is not None:
        film = FilmArrays(np.zeros_like(into.sum), np.zeros_like(into.layers))
    ps = path_state(n, sc.mat_tex.shape[0] > 0)
    parallel_for(volpath_paths, n, sc, media, cam, prm, accel.query(n), ps, film)
    if rfilter is not None:
        parallel_for(splat_camera, n, into, film, rfilter, cam, prm)
    return 0
