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
from numba import types
from numba.extending import overload

from ..accel import spawn
from ..kernels import bsdf
from ..kernels.rng import LIGHT_STREAM, V_BSDF, V_ROULETTE, rand, vertex_dim
from ..kernels.sampling import frame
from ..kernels.texture import is_textured, lookup, lookup_grad, material_of, resolve
from ..layout import (
    EVENT_NONE,
    EVENT_PASS,
    EVENT_REFLECT,
    M_AU,
    M_AV,
    M_BUMP,
    M_BUMP_SCALE,
    M_DPDU,
    M_IOR,
    M_NMAP,
    M_NS0,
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
    flipped = gx * nx + gy * ny + gz * nz < 0.0
    texcoords_and_shading_normal(scene, paths, i, flipped, scene.mats[m, M_IOR] > 0.0)
    if_present(paths.row, _resolve_row, (scene, paths, i, m, flipped), None)
    mt, mi = material_of(scene.mats, scene.mat_tex, paths.row, i, m)
    paths.nonspec[i] = not bsdf.is_delta(mt, mi, -(nx * dx + ny * dy + nz * dz), scene.mitsuba_rows)
    return cos_hit, light


@nb.njit(cache=True, inline="always")
def _resolve_row(scene, paths, i, m, flipped):
    """Vertex i's resolved material row (kernels/texture.py) if its material m is textured, with
    the hit's tangent where the row is anisotropic (scene.py makes every anisotropic material
    resolve per vertex: its frame follows dp/du, kernels/microfacet.py), and its shading normal
    perturbed where the material has a normal or bump map (`perturb_normal`)."""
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
        if paths.row[i, M_NMAP] != 0.0 or paths.row[i, M_BUMP] != 0.0:
            perturb_normal(scene, paths, i, flipped)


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


# --- Mitsuba 3's normalmap and bumpmap (its src/bsdfs/normalmap.cpp, bumpmap.cpp) ----------------
# Both replace the shading frame the nested BSDF sees; the perturbed normal becomes the vertex's
# shading normal (paths.ns), so every technique (light tracing, connections, merging) shades in it
# through the shading-normal machinery below, and the unperturbed one is kept in the resolved row
# (M_NS0) for Mitsuba's side test and shadowing term (`shading_correction`). The perturbation is
# expressed in Mitsuba's unperturbed frame (s = dp/du made orthogonal to n, t = n x s) and read in
# the frame the material sees: seen from behind a two-sided material, (s, t, -n), as Mitsuba's
# twosided reads it (it flips the local z axis).


@nb.njit(cache=True)
def mitsuba_dp_duv(scene, paths, i, gn):
    """(dp/du, dp/dv) at sub-path i's hit with Mitsuba 3's magnitudes: a triangle's from its
    corners' uv (`dp_du`), its edges p1 - p0, p2 - p0 without uv, coordinate_system(gn) (the
    unflipped geometric normal) where the uv are degenerate; a sphere's 2 pi (-y, x, 0) and
    pi (z cos phi, z sin phi, -sqrt(x^2 + y^2)) of its local point, turned to the world."""
    prim = paths.prim[i]
    n_tri = scene.tri_v.shape[0]
    if prim < n_tri:
        p = scene.tri_v[prim]
        e1 = (p[1, 0] - p[0, 0], p[1, 1] - p[0, 1], p[1, 2] - p[0, 2])
        e2 = (p[2, 0] - p[0, 0], p[2, 1] - p[0, 1], p[2, 2] - p[0, 2])
        if scene.tri_uv.shape[0] == 0:
            return e1, e2
        t = scene.tri_uv[prim]
        du0, dv0 = t[1, 0] - t[0, 0], t[1, 1] - t[0, 1]
        du1, dv1 = t[2, 0] - t[0, 0], t[2, 1] - t[0, 1]
        det = du0 * dv1 - dv0 * du1
        if det == 0.0:
            return frame(gn[0], gn[1], gn[2])
        a, b = dv1 / det, dv0 / det
        c, d = du1 / det, du0 / det
        return (
            (a * e1[0] - b * e2[0], a * e1[1] - b * e2[1], a * e1[2] - b * e2[2]),
            (d * e2[0] - c * e1[0], d * e2[1] - c * e1[1], d * e2[2] - c * e1[2]),
        )
    s = scene.sph[prim - n_tri]
    ox, oy, oz = paths.pos[i, 0] - s[0], paths.pos[i, 1] - s[1], paths.pos[i, 2] - s[2]
    rot = scene.sph_rot.shape[0] > 0
    if rot:
        r = scene.sph_rot[prim - n_tri]
        ox, oy, oz = (
            r[0, 0] * ox + r[1, 0] * oy + r[2, 0] * oz,
            r[0, 1] * ox + r[1, 1] * oy + r[2, 1] * oz,
            r[0, 2] * ox + r[1, 2] * oy + r[2, 2] * oz,
        )
    rd = math.sqrt(ox * ox + oy * oy)
    u = (-2.0 * math.pi * oy, 2.0 * math.pi * ox, 0.0)
    if rd == 0.0:
        v = (math.pi * s[3], 0.0, 0.0)
    else:
        v = (math.pi * oz * ox / rd, math.pi * oz * oy / rd, -math.pi * rd)
    if rot:
        u = (
            r[0, 0] * u[0] + r[0, 1] * u[1] + r[0, 2] * u[2],
            r[1, 0] * u[0] + r[1, 1] * u[1] + r[1, 2] * u[2],
            r[2, 0] * u[0] + r[2, 1] * u[1] + r[2, 2] * u[2],
        )
        v = (
            r[0, 0] * v[0] + r[0, 1] * v[1] + r[0, 2] * v[2],
            r[1, 0] * v[0] + r[1, 1] * v[1] + r[1, 2] * v[2],
            r[2, 0] * v[0] + r[2, 1] * v[1] + r[2, 2] * v[2],
        )
    return u, v


@nb.njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@nb.njit(cache=True, inline="always")
def _unit(a):
    """a normalised; a itself where it is zero (a degenerate frame; callers fall back)."""
    l2 = _dot(a, a)
    if l2 == 0.0:
        return a
    il = 1.0 / math.sqrt(l2)
    return a[0] * il, a[1] * il, a[2] * il


@nb.njit(cache=True, inline="always")
def _cross(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@nb.njit(cache=True)
def perturbed_frame(ns, flipped, gn, dpdu, dpdv, wi, nmap, bump, grad):
    """(n', s') of Mitsuba's normalmap (nmap = the map's rgb, bump False) or bumpmap (bump True,
    grad = scale * the height's (d/du, d/dv)): the perturbed shading normal and tangent in world
    space. ns: the vertex's shading normal as the material sees it (turned to the arriving side
    where `flipped`); gn: the unflipped geometric normal; dpdu, dpdv: `mitsuba_dp_duv`; wi: the
    direction the path arrives from. Mitsuba flips the local x and y of a normal that wi sees from
    the other side than the unperturbed frame (its flip_invalid_normals)."""
    n0 = (-ns[0], -ns[1], -ns[2]) if flipped else ns  # Mitsuba's unflipped sh_frame.n
    d = _dot(n0, dpdu)
    sv = (dpdu[0] - d * n0[0], dpdu[1] - d * n0[1], dpdu[2] - d * n0[2])
    if _dot(sv, sv) > 0.0:
        s = _unit(sv)
    else:
        s = frame(n0[0], n0[1], n0[2])[0]
    t = _cross(n0, s)
    if bump:
        du, dv = _dot(n0, dpdu), _dot(n0, dpdv)
        pu = (
            dpdu[0] + n0[0] * (grad[0] - du),
            dpdu[1] + n0[1] * (grad[0] - du),
            dpdu[2] + n0[2] * (grad[0] - du),
        )
        pv = (
            dpdv[0] + n0[0] * (grad[1] - dv),
            dpdv[1] + n0[1] * (grad[1] - dv),
            dpdv[2] + n0[2] * (grad[1] - dv),
        )
        nw = _unit(_cross(pu, pv))
        if _dot(gn, nw) < 0.0:
            nw = (-nw[0], -nw[1], -nw[2])
        x, y, z = _dot(nw, s), _dot(nw, t), _dot(nw, n0)
    else:
        x, y, z = 2.0 * nmap[0] - 1.0, 2.0 * nmap[1] - 1.0, 2.0 * nmap[2] - 1.0
    c = _dot(wi, ns)  # Mitsuba's cos_theta(wi) in the frame the material sees
    if c * (x * _dot(wi, s) + y * _dot(wi, t) + z * c) <= 0.0:
        x, y = -x, -y
    l2 = x * x + y * y + z * z
    if l2 == 0.0:  # no direction (a texel of 0.5 grey): the unperturbed frame
        return ns, s
    il = 1.0 / math.sqrt(l2)
    x, y, z = x * il, y * il, z * il
    n = (
        x * s[0] + y * t[0] + z * ns[0],
        x * s[1] + y * t[1] + z * ns[1],
        x * s[2] + y * t[2] + z * ns[2],
    )
    if bump:  # Mitsuba's tangent: world dp/du less its part along the local normal, read as local
        k = x * dpdu[0] + y * dpdu[1] + z * dpdu[2]
        a, b, e = _unit((dpdu[0] - k * x, dpdu[1] - k * y, dpdu[2] - k * z))
    else:  # the local x axis less its part along the local normal
        a, b, e = _unit((1.0 - x * x, -x * y, -x * z))
    tan = (
        a * s[0] + b * t[0] + e * ns[0],
        a * s[1] + b * t[1] + e * ns[1],
        a * s[2] + b * t[2] + e * ns[2],
    )
    return n, tan


@nb.njit(cache=True)
def perturb_normal(scene, paths, i, flipped):
    """Sub-path i's shading normal (paths.ns) perturbed by its resolved row's normal or bump map
    (`perturbed_frame`); the unperturbed one into the row's M_NS0, the perturbed tangent into its
    M_DPDU where the row is anisotropic (kernels/microfacet.py's frame follows it)."""
    row = paths.row[i]
    ns = (paths.ns[i, 0], paths.ns[i, 1], paths.ns[i, 2])
    sgn = -1.0 if flipped else 1.0
    gn = (sgn * paths.n[i, 0], sgn * paths.n[i, 1], sgn * paths.n[i, 2])
    dpdu, dpdv = mitsuba_dp_duv(scene, paths, i, gn)
    u, v = paths.uv[i, 0], paths.uv[i, 1]
    bump = row[M_NMAP] == 0.0
    if bump:
        gu, gv = lookup_grad(scene.tex_head, scene.tex_data, int(row[M_BUMP]) - 1, u, v)
        grad, rgb = (row[M_BUMP_SCALE] * gu, row[M_BUMP_SCALE] * gv), (0.0, 0.0, 0.0)
    else:
        grad, rgb = (0.0, 0.0), lookup(scene.tex_head, scene.tex_data, int(row[M_NMAP]) - 1, u, v)
    wi = (-paths.d[i, 0], -paths.d[i, 1], -paths.d[i, 2])
    n, tan = perturbed_frame(ns, flipped, gn, dpdu, dpdv, wi, rgb, bump, grad)
    row[M_NS0], row[M_NS0 + 1], row[M_NS0 + 2] = ns
    paths.ns[i, 0], paths.ns[i, 1], paths.ns[i, 2] = n
    if row[M_AU] != row[M_AV]:
        row[M_DPDU], row[M_DPDU + 1], row[M_DPDU + 2] = tan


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
        if event == EVENT_PASS:  # leaves through the far side by construction (bsdf._other_sample)
            corr, cos_out_g = shading_correction(n, ns, w_fix, w, from_light, True)
        else:
            corr, cos_out_g = shading_correction(n, ns, w_fix, w, from_light, frame_only(mt, m))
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
    """(in_frame, ns0) of row m: whether its scattering is tested in its shading frame only
    (shading_correction's `in_frame`): Mitsuba 3's models (kernels/microfacet.py), which Mitsuba
    tests against no geometric normal, and every transmissive material (its shading frame alone
    tells reflection from refraction; a masked SmallVCM row, T_MASKED_SMALLVCM below T_SMALLVCM,
    keeps its BSDF's side test); and the unperturbed shading normal where a normal or bump map
    perturbed the frame (a resolved row's M_NS0; zero elsewhere)."""
    return (
        mats[m, M_TYPE] > T_SMALLVCM or mats[m, M_IOR] > 0.0,
        (mats[m, M_NS0], mats[m, M_NS0 + 1], mats[m, M_NS0 + 2]),
    )


def frame_info(in_frame):
    """shading_correction's last argument as (in_frame, ns0): `frame_only`'s pair as it is, a bare
    in_frame flag (a caller without a material row) with no perturbation."""
    return in_frame if isinstance(in_frame, tuple) else (in_frame, (0.0, 0.0, 0.0))


@overload(frame_info, inline="always")
def _frame_info(in_frame):
    if isinstance(in_frame, types.Boolean):
        return lambda in_frame: (in_frame, (0.0, 0.0, 0.0))
    return lambda in_frame: in_frame


@nb.njit(cache=True, inline="always")
def mapped_factor(ns0, ns, w_light):
    """The factor Mitsuba's normalmap and bumpmap put on the nested BSDF's value towards w_light
    (the direction towards the light: w_gen on camera sub-paths, w_fix on light sub-paths; both
    renderers' radiance BSDF): 0 where w_light lies on different sides of the unperturbed normal
    ns0 and the perturbed ns, else the microfacet shadowing term of Estevez et al., "A
    Microfacet-Based Shadowing Function to Solve the Bump Terminator Problem" (Ray Tracing Gems
    2019), 2 / (1 + sqrt(1 + a2 tan^2 theta_l)), a2 = min(tan^2 theta_n / 8, 1), both angles
    measured from ns0 (Mitsuba's use_shadowing_function, on by default)."""
    c0 = _dot(ns0, w_light)
    if c0 * _dot(ns, w_light) <= 0.0:
        return 0.0
    cn = _dot(ns0, ns)
    a2 = min(0.125 * max(0.0, 1.0 - cn * cn) / (cn * cn), 1.0)
    return 2.0 / (1.0 + math.sqrt(1.0 + a2 * max(0.0, 1.0 - c0 * c0) / (c0 * c0)))


@nb.njit(cache=True)
def shading_correction(n, ns, w_fix, w_gen, from_light, in_frame):
    """(factor on f |w_gen.ns|, |w_gen.n|) at a vertex with shading normal ns and geometric normal
    n (on the same side; all four 3-tuples): the adjoint correction on light sub-paths
    (from_light), 1 on camera sub-paths; factor 0 when w_gen leaves through the other side of the
    geometric surface while the BSDF reflected it (shading normals must not leak light through a
    reflective surface), unless in_frame (the row's `frame_only`, or a bare flag): then, as in
    Mitsuba 3, the shading frame alone decides, and the ray leaves on the geometric side w_gen
    points to (accel.spawn). Mitsuba's delta reflections about a tilted normal (a conductor,
    plastic's coating, glass) fall below the facet often enough at grazing angles that dropping
    them shows against Mitsuba (tests/test_mitsuba_frames.py). Where a normal or bump map
    perturbed ns, the factor carries Mitsuba's side test and shadowing term (`mapped_factor`) on
    both kinds of sub-path."""
    in_frame, ns0 = frame_info(in_frame)
    nx, ny, nz = n
    sx, sy, sz = ns
    wfx, wfy, wfz = w_fix
    wgx, wgy, wgz = w_gen
    cgf = nx * wfx + ny * wfy + nz * wfz
    cgg = nx * wgx + ny * wgy + nz * wgz
    if cgg == 0.0 or (cgf * cgg <= 0.0 and not in_frame):
        return 0.0, 0.0
    k = 1.0
    if ns0[2] != 0.0 or ns0[0] != 0.0 or ns0[1] != 0.0:  # a normal or bump map (frame_only)
        k = mapped_factor(ns0, ns, w_fix if from_light else w_gen)
        if k == 0.0:
            return 0.0, 0.0
    if not from_light:
        return k, abs(cgg)
    den = abs(cgf) * abs(sx * wgx + sy * wgy + sz * wgz)
    if den == 0.0:
        return 0.0, 0.0
    if k != 1.0:
        return k * abs(sx * wfx + sy * wfy + sz * wfz) * abs(cgg) / den, abs(cgg)
    return abs(sx * wfx + sy * wfy + sz * wfz) * abs(cgg) / den, abs(cgg)
