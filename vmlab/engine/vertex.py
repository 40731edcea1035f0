"""What happens at a sub-path vertex, the same on the light and the camera side.

`arrive` completes a vertex once its segment has been traced: the hit's surface, the
MIS update of tech. rep. (34)-(36) that needs the segment's length and cosine, the
normal on the arriving side, and whether the vertex can connect and merge. `scatter`
(the stage kernel) samples the next direction and `continue_path` does the bookkeeping:
reverse pdf, Russian roulette, the MIS update before the next segment (tech. rep.
(34)-(36), or (53)-(55) after specular scattering), throughput and the spawned ray.
The two directions differ only in the adjoint BSDF (`from_light`), the random-number
stream, and how dVCM is masked (mis.light_on_scatter / mis.camera_on_scatter).
"""

import math

import numba as nb

from ..accel import spawn
from ..kernels import bsdf
from ..kernels.rng import LIGHT_STREAM, V_BSDF, V_ROULETTE, rand, vertex_dim
from ..kernels.texture import is_textured, material_of, resolve
from ..layout import (
    EVENT_NONE,
    EVENT_PASS,
    EVENT_REFLECT,
    M_AU,
    M_AV,
    M_DPDU,
    M_IOR,
    M_TYPE,
    T_SMALLVCM,
)
from ..parallel import stage
from .common import if_present, surface
from .mis import (
    affine_on_hit,
    affine_on_scatter,
    camera_on_scatter,
    camera_vcm,
    light_on_scatter,
    on_hit,
)
from .mis_full import record_scatter

FLAT_NS = 1e-9  # a shading normal this close to the geometric one is a flat triangle's, rounded


@nb.njit(cache=True, inline="always")
def arrive(scene, params, paths, i, in_solid_angle):
    """Complete sub-path i's vertex at its hit (paths.prim[i] >= 0): writes paths.pos, paths.n (on
    the side the path arrives from, or outward for refractive materials), paths.mat, paths.nonspec
    and the MIS quantities. `in_solid_angle`: the segment is an infinite light's first, whose
    density is in solid angle already (tech. rep. Sec. 5.1). Returns (|cos| at the hit, the light it
    lies on or -1)."""
    dx, dy, dz = paths.d[i, 0], paths.d[i, 1], paths.d[i, 2]
    px, py, pz, nx, ny, nz, m, light = surface(
        scene,
        paths.prim[i],
        (paths.o[i, 0], paths.o[i, 1], paths.o[i, 2]),
        (dx, dy, dz),
        paths.t[i],
        paths.u[i],
        paths.v[i],
    )
    cos_hit = abs(nx * dx + ny * dy + nz * dz)
    paths.vcm[i], paths.vc[i], paths.vm[i] = on_hit(
        paths.vcm[i],
        paths.vc[i],
        paths.vm[i],
        paths.t[i] * paths.t[i],
        cos_hit,
        in_solid_angle,
        params,
    )
    if_present(paths.vc_b, _affine_hit, (paths, i, cos_hit, params), None)
    m = bsdf.facing_material(scene.mats, m, nx, ny, nz, -dx, -dy, -dz)
    gx, gy, gz = nx, ny, nz
    nx, ny, nz = bsdf.orient_normal(scene.mats, m, nx, ny, nz, -dx, -dy, -dz)
    paths.pos[i, 0], paths.pos[i, 1], paths.pos[i, 2] = px, py, pz
    paths.n[i, 0], paths.n[i, 1], paths.n[i, 2] = nx, ny, nz
    paths.mat[i] = m
    texcoords_and_shading_normal(
        scene, paths, i, gx * nx + gy * ny + gz * nz < 0.0, scene.mats[m, M_IOR] > 0.0
    )
    if_present(paths.row, _resolve_row, (scene, paths, i, m), None)
    mt, mi = material_of(scene.mats, scene.mat_tex, paths.row, i, m)
    paths.nonspec[i] = not bsdf.is_delta(mt, mi, -(nx * dx + ny * dy + nz * dz), scene.mitsuba_rows)
    return cos_hit, light


@nb.njit(cache=True, inline="always")
def _resolve_row(scene, paths, i, m):
    """Vertex i's resolved material row (kernels/texture.py) if its material m is textured, with
    the hit's tangent where the row is anisotropic (scene.py makes every anisotropic material
    resolve per vertex: its frame follows dp/du, kernels/microfacet.py)."""
    if is_textured(scene.mat_tex, m):
        resolve(
            scene.mats,
            scene.mat_tex,
            scene.tex_head,
            scene.tex_data,
            m,
            paths.uv[i, 0],
            paths.uv[i, 1],
            paths.row[i],
        )
        if paths.row[i, M_AU] != paths.row[i, M_AV]:
            paths.row[i, M_DPDU], paths.row[i, M_DPDU + 1], paths.row[i, M_DPDU + 2] = dp_du(
                scene, paths, i
            )


@nb.njit(cache=True)
def dp_du(scene, paths, i):
    """The tangent dp/du at sub-path i's hit as Mitsuba 3 computes it: a triangle's from its
    corners' uv, (duv1.v e1 - duv0.v e2) / det with e1, e2 its edges and duv0, duv1 their uv
    differences (0 where the uv are degenerate or the scene has none: then sampling.frame(n)
    applies, where Mitsuba's barycentric dp/du would be e1); a sphere's, (-y, x, 0) in its own
    frame (scene.sph_rot) turned to the world."""
    prim = paths.prim[i]
    n_tri = scene.tri_v.shape[0]
    if prim < n_tri:
        if scene.tri_uv.shape[0] == 0:
            return 0.0, 0.0, 0.0
        p, t = scene.tri_v[prim], scene.tri_uv[prim]
        du0, dv0 = t[1, 0] - t[0, 0], t[1, 1] - t[0, 1]
        du1, dv1 = t[2, 0] - t[0, 0], t[2, 1] - t[0, 1]
        det = du0 * dv1 - dv0 * du1
        if det == 0.0:
            return 0.0, 0.0, 0.0
        return (
            (dv1 * (p[1, 0] - p[0, 0]) - dv0 * (p[2, 0] - p[0, 0])) / det,
            (dv1 * (p[1, 1] - p[0, 1]) - dv0 * (p[2, 1] - p[0, 1])) / det,
            (dv1 * (p[1, 2] - p[0, 2]) - dv0 * (p[2, 2] - p[0, 2])) / det,
        )
    s = scene.sph[prim - n_tri]
    ox, oy, oz = paths.pos[i, 0] - s[0], paths.pos[i, 1] - s[1], paths.pos[i, 2] - s[2]
    if scene.sph_rot.shape[0] == 0:
        return -oy, ox, 0.0
    r = scene.sph_rot[prim - n_tri]
    lx = r[0, 0] * ox + r[1, 0] * oy + r[2, 0] * oz
    ly = r[0, 1] * ox + r[1, 1] * oy + r[2, 1] * oz
    return (
        -r[0, 0] * ly + r[0, 1] * lx,
        -r[1, 0] * ly + r[1, 1] * lx,
        -r[2, 0] * ly + r[2, 1] * lx,
    )


@nb.njit(cache=True)
def texcoords_and_shading_normal(scene, paths, i, flipped, refractive):
    """paths.uv[i] and paths.ns[i] at sub-path i's hit: triangles interpolate the corners' uv and
    shading normals (scene.tri_uv, scene.tri_ns) with the hit's barycentrics, uv = the barycentrics
    and ns = n where the scene has none (Mitsuba's mesh); spheres take Mitsuba's sphere uv, (phi / 2
    pi, theta / pi) of the outward normal about the z axis of the sphere's frame (its to_world's
    rotation turned back), and ns = n. flipped: n was turned to the arriving side
    (bsdf.orient_normal), so ns is too. refractive: the material transmits, so n and ns stay
    outward (the side tells inside from outside, as in Mitsuba's shading frame); a flat triangle's
    corner normals (the face normal, rounded) then give ns = n exactly."""
    prim, u, v = paths.prim[i], paths.u[i], paths.v[i]
    sx, sy, sz = paths.n[i, 0], paths.n[i, 1], paths.n[i, 2]
    if prim < scene.tri_v.shape[0]:
        if scene.tri_uv.shape[0] > 0:
            w = 1.0 - u - v
            t = scene.tri_uv[prim]
            paths.uv[i, 0] = w * t[0, 0] + u * t[1, 0] + v * t[2, 0]
            paths.uv[i, 1] = w * t[0, 1] + u * t[1, 1] + v * t[2, 1]
        else:
            paths.uv[i, 0], paths.uv[i, 1] = u, v
        if scene.tri_ns.shape[0] > 0:
            w = 1.0 - u - v
            t = scene.tri_ns[prim]
            ix = w * t[0, 0] + u * t[1, 0] + v * t[2, 0]
            iy = w * t[0, 1] + u * t[1, 1] + v * t[2, 1]
            iz = w * t[0, 2] + u * t[1, 2] + v * t[2, 2]
            ln = math.sqrt(ix * ix + iy * iy + iz * iz)
            ix, iy, iz = ix / ln, iy / ln, iz / ln
            if flipped:
                ix, iy, iz = -ix, -iy, -iz
            if not refractive or max(abs(ix - sx), abs(iy - sy), abs(iz - sz)) > FLAT_NS:
                sx, sy, sz = ix, iy, iz
    else:
        ox, oy, oz = sx, sy, sz  # the outward normal: (p - centre) / r
        if flipped:
            ox, oy, oz = -ox, -oy, -oz
        if scene.sph_rot.shape[0] > 0:  # in the sphere's own frame: R^T o (Mitsuba's to_object)
            r = scene.sph_rot[prim - scene.tri_v.shape[0]]
            ox, oy, oz = (
                r[0, 0] * ox + r[1, 0] * oy + r[2, 0] * oz,
                r[0, 1] * ox + r[1, 1] * oy + r[2, 1] * oz,
                r[0, 2] * ox + r[1, 2] * oy + r[2, 2] * oz,
            )
        phi = math.atan2(oy, ox)
        if phi < 0.0:
            phi += 2.0 * math.pi
        paths.uv[i, 0] = phi / (2.0 * math.pi)
        paths.uv[i, 1] = math.acos(min(1.0, max(-1.0, oz))) / math.pi
    paths.ns[i, 0], paths.ns[i, 1], paths.ns[i, 2] = sx, sy, sz


@stage
def scatter(lo, hi, scene, params, ray_query, queue, paths, from_light):
    """Sample the next direction of each live sub-path in queue[lo:hi] and continue it."""
    stream = LIGHT_STREAM if from_light else 0
    for k in range(lo, hi):
        i = queue[k]
        if not paths.alive[i]:
            continue
        path, plen = stream + i, paths.plen[i]
        mt, mi = material_of(scene.mats, scene.mat_tex, paths.row, i, paths.mat[i])
        sampled = bsdf.sample(
            mt,
            mi,
            (paths.ns[i, 0], paths.ns[i, 1], paths.ns[i, 2]),
            (-paths.d[i, 0], -paths.d[i, 1], -paths.d[i, 2]),
            from_light,
            (
                rand(params.seed, params.iteration, path, vertex_dim(plen, V_BSDF)),
                rand(params.seed, params.iteration, path, vertex_dim(plen, V_BSDF + 1)),
                rand(params.seed, params.iteration, path, vertex_dim(plen, V_BSDF + 2)),
            ),
            scene.mitsuba_rows,
        )
        continue_path(
            scene,
            params,
            ray_query,
            paths,
            i,
            from_light,
            sampled,
            rand(params.seed, params.iteration, path, vertex_dim(plen, V_ROULETTE)),
        )


@nb.njit(cache=True, inline="always")
def continue_path(scene, params, ray_query, paths, i, from_light, sampled, u_roulette):
    """Sub-path i goes on in the direction w that bsdf.sample returned (`sampled`, a
    sampling.BsdfSample: f, w, pdf, |cos|, event), if Russian roulette (u_roulette against the
    continuation probability) lets it."""
    f_bsdf, w, pdf, cos_out, event = sampled
    if event == EVENT_NONE:
        paths.alive[i] = False
        return
    mt, m = material_of(scene.mats, scene.mat_tex, paths.row, i, paths.mat[i])
    fr, fg, fb = f_bsdf
    wx, wy, wz = w
    n = (paths.n[i, 0], paths.n[i, 1], paths.n[i, 2])
    ns = (paths.ns[i, 0], paths.ns[i, 1], paths.ns[i, 2])
    w_fix = (-paths.d[i, 0], -paths.d[i, 1], -paths.d[i, 2])
    specular = event >= EVENT_REFLECT
    pdf_rev = pdf if specular else bsdf.pdf(mt, m, ns, w_fix, w, True, scene.mitsuba_rows)
    cont = bsdf.continuation(mt, m, ns, w_fix, scene.mitsuba_rows)
    if_present(
        paths.mis, record_scatter, (paths, i, specular, pdf, pdf_rev, cont, cos_out, w), None
    )
    if u_roulette > cont:
        paths.alive[i] = False
        return
    corr = 1.0
    if is_smooth(
        paths.n, paths.ns, i
    ):  # cos_out is the shading cosine; MIS converts with the geometric one
        # a mask's pass-through leaves through the far side by construction (bsdf._other_sample)
        in_frame = event == EVENT_PASS or frame_only(mt, m)
        corr, cos_out_g = shading_correction(n, ns, w_fix, w, from_light, in_frame)
        if corr == 0.0:
            paths.alive[i] = False
            return
    else:
        cos_out_g = cos_out
    pdf *= cont
    pdf_rev *= cont
    vcm_masked = paths.vcm[i] if from_light else camera_vcm(paths.vcm[i], paths.plen[i], params)
    if_present(
        paths.vc_b,
        _affine_scatter,
        (paths, i, vcm_masked, pdf, pdf_rev, cos_out_g, specular, params),
        None,
    )
    if from_light:
        paths.vcm[i], paths.vc[i], paths.vm[i] = light_on_scatter(
            paths.vcm[i], paths.vc[i], paths.vm[i], pdf, pdf_rev, cos_out_g, specular, params
        )
    else:
        # dVCM stays unmasked: its class depends on the technique that will use it (mis.camera_vcm)
        paths.vcm[i], paths.vc[i], paths.vm[i] = camera_on_scatter(
            paths.vcm[i],
            paths.vc[i],
            paths.vm[i],
            paths.plen[i],
            pdf,
            pdf_rev,
            cos_out_g,
            specular,
            params,
        )
    if not specular:
        paths.spec[i] = False
    f = cos_out / pdf
    if corr != 1.0:
        f *= corr
    paths.thr[i, 0] *= fr * f
    paths.thr[i, 1] *= fg * f
    paths.thr[i, 2] *= fb * f
    paths.o[i, 0], paths.o[i, 1], paths.o[i, 2] = spawn(
        ray_query, paths.prim[i], (paths.pos[i, 0], paths.pos[i, 1], paths.pos[i, 2]), n, w
    )
    paths.d[i, 0], paths.d[i, 1], paths.d[i, 2] = wx, wy, wz
    paths.plen[i] += 1


@nb.njit(cache=True, inline="always")
def _affine_hit(paths, i, cos_hit, params):
    """The per-pixel merge factors' coefficients through the hit (mis.affine_on_hit)."""
    paths.vc_b[i], paths.vm_d[i] = affine_on_hit(paths.vc_b[i], paths.vm_d[i], cos_hit, params)


@nb.njit(cache=True, inline="always")
def _affine_scatter(paths, i, vcm_masked, pdf, pdf_rev, cos_out, specular, params):
    """... and through the scattering (mis.affine_on_scatter)."""
    paths.vc_b[i], paths.vm_d[i] = affine_on_scatter(
        vcm_masked, paths.vc_b[i], paths.vm_d[i], pdf, pdf_rev, cos_out, specular, params
    )


# --- shading normals (per-corner normals, docs/engine.md): ns differs from the geometric n --------
# BSDFs are evaluated in the shading frame (about ns); spawn offsets, visibility and the side test
# use n; MIS converts densities with the geometric cosines (pbrt-v3's ConvertDensity; SmallVCM has
# no shading normals). Light sub-paths carry importance, whose adjoint BSDF with shading normals is
# f*(w_fix, w_gen) = f(w_gen, w_fix) |w_fix.ns| |w_gen.n| / (|w_fix.n| |w_gen.ns|)
# (Veach 1997, ch. 5.3).


@nb.njit(cache=True, inline="always")
def is_smooth(n, ns, i):
    """Vertex i's shading normal differs from its geometric one (flat vertices keep the exact
    arithmetic they had before shading normals existed)."""
    return ns[i, 0] != n[i, 0] or ns[i, 1] != n[i, 1] or ns[i, 2] != n[i, 2]


@nb.njit(cache=True, inline="always")
def frame_only(mats, m):
    """Row m's scattering is tested in its shading frame only (shading_correction's `frame_only`):
    Mitsuba 3's models (kernels/microfacet.py), which Mitsuba tests against no geometric normal,
    and every transmissive material (its shading frame alone tells reflection from refraction). A
    masked SmallVCM row (T_MASKED_SMALLVCM, below T_SMALLVCM) keeps its BSDF's side test."""
    return mats[m, M_TYPE] > T_SMALLVCM or mats[m, M_IOR] > 0.0


@nb.njit(cache=True)
def shading_correction(n, ns, w_fix, w_gen, from_light, in_frame):
    """(factor on f |w_gen.ns|, |w_gen.n|) at a vertex with shading normal ns and geometric normal
    n (on the same side; all four 3-tuples): the adjoint correction on light sub-paths
    (from_light), 1 on camera sub-paths; factor 0 when w_gen leaves through the other side of the
    geometric surface while the BSDF reflected it (shading normals must not leak light through a
    reflective surface), unless in_frame (the row's `frame_only`): then, as in Mitsuba 3, the
    shading frame alone decides, and the ray leaves on the geometric side w_gen points to
    (accel.spawn). Mitsuba's delta reflections about a tilted normal (a conductor, plastic's
    coating, glass) fall below the facet often enough at grazing angles that dropping them shows
    against Mitsuba (tests/test_mitsuba_frames.py)."""
    nx, ny, nz = n
    sx, sy, sz = ns
    wfx, wfy, wfz = w_fix
    wgx, wgy, wgz = w_gen
    cgf = nx * wfx + ny * wfy + nz * wfz
    cgg = nx * wgx + ny * wgy + nz * wgz
    if cgg == 0.0 or (cgf * cgg <= 0.0 and not in_frame):
        return 0.0, 0.0
    if not from_light:
        return 1.0, abs(cgg)
    den = abs(cgf) * abs(sx * wgx + sy * wgy + sz * wgz)
    if den == 0.0:
        return 0.0, 0.0
    return abs(sx * wfx + sy * wfy + sz * wfz) * abs(cgg) / den, abs(cgg)
