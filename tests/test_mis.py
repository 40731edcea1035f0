"""MIS property tests: the engine's recursive weights against the brute-force oracle
(tests/oracle.py).

Random valid paths x_0 (light) ... x_k (camera), k = 1..10, in the reference scenes of
every light type (area, point, directional, background), with diffuse, glossy and
specular (mirror, glass) vertices; random merge radii, light-path counts, MIS exponents,
and every one of the 31 technique subsets.  Properties:
  1. the oracle's weights over the techniques that can build a path sum to 1 (1e-9), and so do
     the built-in power and balance heuristics' as vmlab.testing.mis checks a user's;
  2. the weight the engine computes through dVCM / dVC / dVM for each technique equals
     the oracle's (relative 1e-6), and the engine's weights sum to 1 as well;
  3. techniques with zero density (a connection or merge at a specular vertex, s = 0 on
     a point or directional light) get weight 0, are left out of the sums, and the
     engine does not evaluate them.
Visibility plays no part in MIS weights and is ignored (a path's connecting edge may be
occluded).  Profiles (tests/conftest.py): "ci" (default) and "thorough"
(--hypothesis-profile=thorough).

The engine side drives the renderer's own kernels along the given path: the sub-path
quantities (dVCM, dVC, dVM) are those that lightpass.start_light_path / light_hit and
camerapass.start_camera_path / camera_hit compute, with vertex.continue_path (the scatter
kernel's bookkeeping: reverse pdf, roulette, MIS update, throughput) between vertices, on a
one-row PathState (`engine_states`). Only the random sampling is replaced by the path's given
vertices: random numbers that reproduce its first light segment for `emit`, the exact segment
in place of the traced ray (ray parameters of the kernels start from offset origins), and
what `bsdf.sample` returns for the path's next direction (`sample_toward`). The weight of s = 0
is what camera_hit itself adds to the film's technique layer at the emitter. The per-technique
argument assembly of next-event, connection, light tracing and merging is transcribed in
EngineInputs for the all-subset comparison; a separate test calls the kernels' own
connect, light_trace, merge_at and next_event on the kernel-made sub-path states and
checks that they too return the oracle's weights.
"""

import contextlib
import functools
import itertools
import math

import numpy as np
import oracle
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle import Path, oriented_normal, unit

from vmlab import load_scene
from vmlab.accel import Accel
from vmlab.engine import mis
from vmlab.engine.camerapass import (
    camera_hit,
    connect,
    lobes_at,
    merge_at,
    next_event,
    start_camera_path_px,
)
from vmlab.engine.common import layer_index, layer_names
from vmlab.engine.lightpass import build_merge_grid, light_hit, light_trace, start_light_path
from vmlab.engine.params import TECHNIQUES, make_params
from vmlab.engine.state import FilmArrays, LightVertices, camera_splats, path_state
from vmlab.engine.vertex import continue_path
from vmlab.extend import heuristics
from vmlab.kernels import bsdf, lights
from vmlab.kernels.camera import camera_array, primary_ray, world_to_raster
from vmlab.kernels.rng import V_NEE_PICK, V_NEE_POINT, rand, vertex_dim
from vmlab.kernels.sampling import BsdfSample, frame
from vmlab.layout import (
    C_F,
    C_FWD,
    C_POS,
    EVENT_DIFFUSE,
    EVENT_NONE,
    EVENT_REFLECT,
    L_AREA,
    L_BACKGROUND,
    L_DIR,
    L_DIRECTIONAL,
    L_E1,
    L_E2,
    L_N,
    L_P0,
    L_POINT,
    L_POS,
    L_TYPE,
    M_IOR,
    M_KD,
    M_KM,
    M_KS,
)
from vmlab.mergegrid import gather_block
from vmlab.testing.mis import check_mis_heuristic

pytestmark = pytest.mark.mis

SCENES = (
    "cbox-spheres-ceiling",
    "cbox-spheres-point",
    "cbox-glossy-spheres-sun",
    "cbox-glossy-spheres-sky",
)
SUBSETS = [
    frozenset(c)
    for r in range(1, len(TECHNIQUES) + 1)
    for c in itertools.combinations(TECHNIQUES, r)
]
W = H = 256
REL_TOL = 1e-6
SUM_TOL = 1e-9
# weights below this may underflow in the engine's products; compared with an absolute bound
TINY = 1e-250

STATS = dict(
    paths=0,
    subsets=0,
    weights=0,
    max_rel=0.0,
    max_sum_dev=0.0,
    worst="",
    by_light={},
    by_k={},
    specular_paths=0,
    oracle_paths=0,
    zero_pdf=0,
    kernel={},
)


# --------------------------------------------------------------------------------------------
# Scenes and ray casting (numpy; only to place valid vertices)
# --------------------------------------------------------------------------------------------

GEO_OF = {}  # id(SceneArrays) -> its SceneGeo


class SceneGeo:
    def __init__(self, name):
        scene = load_scene(name)
        self.name = name
        self.sc = sc = scene.arrays
        self.accel = Accel(sc)  # the spawn offsets and shadow rays of the kernels
        GEO_OF[id(sc)] = self
        self.cam = camera_array(scene.camera, W, H)
        self.v0 = sc.tri_v[:, 0]
        self.e1 = sc.tri_v[:, 1] - self.v0
        self.e2 = sc.tri_v[:, 2] - self.v0
        c = np.cross(self.e1, self.e2)
        self.tri_area = 0.5 * np.linalg.norm(c, axis=1)
        self.tri_n = c / np.linalg.norm(c, axis=1)[:, None]
        self.n_tri = len(sc.tri_v)
        self.sph = sc.sph
        mats = sc.mats
        lobes = (
            mats[:, M_KD : M_KD + 3].sum(1)
            + mats[:, M_KS : M_KS + 3].sum(1)
            + mats[:, M_KM : M_KM + 3].sum(1)
        )
        scatters = (lobes > 0) | (mats[:, M_IOR] > 0)  # not "black", which absorbs everything
        self.prim_mat = np.concatenate([sc.tri_mat, sc.sph_mat]).astype(int)
        self.prim_light = np.concatenate([sc.tri_light, -np.ones(len(self.sph), np.int32)]).astype(
            int
        )
        self.scatter_ok = scatters[self.prim_mat] & (self.prim_light < 0)
        self.lights = [l for l in range(len(sc.lights)) if sc.light_pmf[l] > 0]
        ok_tri = np.flatnonzero(self.scatter_ok[: self.n_tri])
        self.ok_tri, self.ok_tri_p = ok_tri, self.tri_area[ok_tri] / self.tri_area[ok_tri].sum()

    def intersect(self, o, d, tmin=1e-6):
        """(t, prim) of the closest hit, or (inf, -1)."""
        pvec = np.cross(d, self.e2)
        det = np.einsum("ij,ij->i", self.e1, pvec)
        ok = np.abs(det) > 1e-14
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = o - self.v0
        u = np.einsum("ij,ij->i", tvec, pvec) * inv
        qvec = np.cross(tvec, self.e1)
        v = (qvec @ d) * inv
        t = np.einsum("ij,ij->i", self.e2, qvec) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > tmin)
        tt = np.where(hit, t, np.inf)
        oc = o - self.sph[:, :3]
        b = oc @ d
        disc = b * b - (np.einsum("ij,ij->i", oc, oc) - self.sph[:, 3] ** 2)
        sq = np.sqrt(np.maximum(disc, 0.0))
        t1, t2 = -b - sq, -b + sq
        ts = np.where(disc < 0, np.inf, np.where(t1 > tmin, t1, np.where(t2 > tmin, t2, np.inf)))
        allt = np.concatenate([tt, ts])
        p = int(np.argmin(allt))
        return (allt[p], p) if np.isfinite(allt[p]) else (np.inf, -1)

    def surface(self, o, d, t, prim):
        if prim < self.n_tri:
            return o + t * d, self.tri_n[prim].copy()
        s = self.sph[prim - self.n_tri]
        n = unit(o + t * d - s[:3])
        return s[:3] + s[3] * n, n

    def trace(self, o, d):
        """(pos, normal, prim) of the first hit along d, or None (miss, grazing or too close)."""
        t, prim = self.intersect(o, d)
        if prim < 0 or t < 1e-3:
            return None
        p, n = self.surface(o, d, t, prim)
        if abs(float(np.dot(n, d))) < 1e-3:
            return None
        return p, n, prim

    def random_surface_point(self, rng):
        if rng.random() < 0.4:
            s = self.sph[rng.integers(len(self.sph))]
            return s[:3] + s[3] * unit(rng.normal(size=3))
        i = self.ok_tri[rng.choice(len(self.ok_tri), p=self.ok_tri_p)]
        a, b = rng.random(2)
        if a + b > 1:
            a, b = 1 - a, 1 - b
        return self.v0[i] + a * self.e1[i] + b * self.e2[i]

    def specular(self, m, n_geom, w_fix):
        n = oriented_normal(self.sc, m, n_geom, w_fix)
        return bool(bsdf.is_delta(self.sc.mats, m, float(np.dot(n, w_fix))))


def cosine_dir(rng, n):
    u1, u2 = rng.random(2)
    r, phi = math.sqrt(u1), 2 * math.pi * u2
    s, t = frame(n[0], n[1], n[2])
    return unit(
        r * math.cos(phi) * np.array(s) + r * math.sin(phi) * np.array(t) + math.sqrt(1 - u1) * n
    )


def specular_lobe_u(sc, m, cos_fix, reflect):
    """The `u3` of bsdf.sample that picks the reflection (or refraction) lobe."""
    pd, pp, pr, pt, _, _ = bsdf.lobe_probabilities(sc.mats, m, cos_fix)
    return pd + pp + 0.5 * pr if reflect else pd + pp + pr + 0.5 * pt


def specular_step(geo, rng, m, n_geom, w_fix, from_light, reflect=None):
    """A specular direction out of a vertex: reflection or, for glass, either lobe (random
    unless `reflect` says which; a mirror always reflects). None if the lobe is impossible."""
    sc = geo.sc
    n = oriented_normal(sc, m, n_geom, w_fix)
    cos_fix = float(np.dot(n, w_fix))
    _, _, pr, pt, _, _ = bsdf.lobe_probabilities(sc.mats, m, cos_fix)
    choices = [e for e, p in ((True, pr), (False, pt)) if p > 1e-6]
    if not choices:
        return None
    if reflect is None:
        reflect = choices[rng.integers(len(choices))]
    elif reflect not in choices:
        reflect = choices[0]  # a mirror, or total internal reflection: the only lobe
    r = bsdf.sample(
        sc.mats,
        m,
        tuple(n),
        tuple(w_fix),
        from_light,
        (0.5, 0.5, specular_lobe_u(sc, m, cos_fix, reflect)),
    )
    if r.event == EVENT_NONE:
        return None
    return unit(np.array(r.w))


def diffuse_step(geo, rng, x, n_oriented):
    for _ in range(20):
        d = (
            unit(geo.random_surface_point(rng) - x)
            if rng.random() < 0.5
            else cosine_dir(rng, n_oriented)
        )
        if float(np.dot(d, n_oriented)) > 1e-2:
            return d
    return cosine_dir(rng, n_oriented)


def step(geo, rng, x, n_geom, m, w_fix, from_light):
    """Next scattering vertex after x, reached from direction w_fix: (pos, normal, prim) or None."""
    if geo.specular(m, n_geom, w_fix):
        d = specular_step(geo, rng, m, n_geom, w_fix, from_light)
    else:
        d = diffuse_step(geo, rng, x, oriented_normal(geo.sc, m, n_geom, w_fix))
    if d is None:
        return None
    hit = geo.trace(x, d)
    if hit is None or not geo.scatter_ok[hit[2]]:
        return None
    return hit


def bsdf_side_ok(sc, m, n_geom, w_fix, w_gen):
    """Both directions on the side the BSDF sees, away from grazing, with a positive density."""
    n = oriented_normal(sc, m, n_geom, w_fix)
    a, b = float(np.dot(n, w_fix)), float(np.dot(n, w_gen))
    if a * b <= 0 or abs(a) < 1e-2 or abs(b) < 1e-2:
        return False
    r = bsdf.evaluate(sc.mats, m, tuple(n), tuple(w_fix), tuple(w_gen))
    return r[4] > 0 and r[5] > 0


def try_connected_path(geo, rng, k, c, l):
    """Light walk x_0..x_c, camera walk x_k..x_{c+1}, joined by the edge (x_c, x_{c+1})."""
    sc = geo.sc
    t = int(sc.lights[l, L_TYPE])
    R = float(sc.bounds[3])
    pos = np.full((k + 1, 3), np.nan)
    nrm = np.zeros((k + 1, 3))
    mat = -np.ones(k + 1, int)
    omega = None
    pos[k] = geo.cam[C_POS : C_POS + 3]
    if t == L_AREA:  # a uniform point on the emitting triangle
        a, b = rng.random(2)
        if a + b > 1:
            a, b = 1 - a, 1 - b
        pos[0] = (
            sc.lights[l, L_P0 : L_P0 + 3]
            + a * sc.lights[l, L_E1 : L_E1 + 3]
            + b * sc.lights[l, L_E2 : L_E2 + 3]
        )
        nrm[0] = sc.lights[l, L_N : L_N + 3]
    elif t == L_POINT:
        pos[0] = sc.lights[l, L_POS : L_POS + 3]
    elif t == L_DIRECTIONAL:
        omega = unit(sc.lights[l, L_DIR : L_DIR + 3])

    def put(i, hit):
        pos[i], nrm[i], mat[i] = hit[0], hit[1], geo.prim_mat[hit[2]]

    # the light walk
    if c >= 1:
        if t in (L_AREA, L_POINT):
            if t == L_AREA:
                d = diffuse_step(geo, rng, pos[0], nrm[0])
            else:
                d = (
                    unit(geo.random_surface_point(rng) - pos[0])
                    if rng.random() < 0.7
                    else unit(rng.normal(size=3))
                )
            hit = geo.trace(pos[0], d)
        else:
            if t == L_BACKGROUND:
                omega = unit(rng.normal(size=3))
            q = geo.random_surface_point(rng)
            hit = geo.trace(q - 3 * R * omega, omega)
        if hit is None or not geo.scatter_ok[hit[2]]:
            return None
        put(1, hit)
        for i in range(1, c):
            w_fix = (
                -omega
                if (i == 1 and t in (L_DIRECTIONAL, L_BACKGROUND))
                else unit(pos[i - 1] - pos[i])
            )
            hit = step(geo, rng, pos[i], nrm[i], mat[i], w_fix, True)
            if hit is None:
                return None
            put(i + 1, hit)
    # the camera walk
    if c + 1 <= k - 1:
        d = np.array(primary_ray(geo.cam, rng.random() * W, rng.random() * H))
        hit = geo.trace(pos[k], d)
        if hit is None or not geo.scatter_ok[hit[2]]:
            return None
        put(k - 1, hit)
        for i in range(k - 1, c + 1, -1):
            hit = step(geo, rng, pos[i], nrm[i], mat[i], unit(pos[i + 1] - pos[i]), False)
            if hit is None:
                return None
            put(i - 1, hit)
    # the connecting edge
    if c == 0:
        if t == L_BACKGROUND:
            n1 = oriented_normal(sc, mat[1], nrm[1], unit(pos[2] - pos[1]))
            omega = -cosine_dir(rng, n1)
        elif t == L_AREA:
            if float(np.dot(nrm[0], unit(pos[1] - pos[0]))) < 1e-2:
                return None
    path = Path(sc, geo.cam, l, pos, nrm, mat, omega)
    if c == 0:
        if path.specular(1) or not bsdf_side_ok(
            sc, mat[1], nrm[1], path.to_camera(1), path.to_light(1)
        ):
            return None
        if path.finite_light and np.linalg.norm(pos[1] - pos[0]) < 1e-2:
            return None
    elif c == k - 1:
        if path.specular(k - 1) or not bsdf_side_ok(
            sc, mat[k - 1], nrm[k - 1], path.to_light(k - 1), path.to_camera(k - 1)
        ):
            return None
        if not world_to_raster(geo.cam, *pos[k - 1])[2]:
            return None
    else:
        if path.specular(c) or path.specular(c + 1) or np.linalg.norm(pos[c + 1] - pos[c]) < 1e-2:
            return None
        if not bsdf_side_ok(sc, mat[c], nrm[c], path.to_light(c), path.to_camera(c)):
            return None
        if not bsdf_side_ok(
            sc, mat[c + 1], nrm[c + 1], path.to_camera(c + 1), path.to_light(c + 1)
        ):
            return None
    return path


def _specular_chain(geo, d, lobes):
    """Follow the camera ray d through len(lobes) specular vertices (lobes[i]: reflect at the
    i-th, where glass offers a choice): ([(pos, normal, material)], last origin, last direction)."""
    x = geo.cam[C_POS : C_POS + 3]
    verts = []
    for reflect in lobes:
        hit = geo.trace(x, d)
        if hit is None or not geo.scatter_ok[hit[2]]:
            return None
        p, n, m = hit[0], hit[1], geo.prim_mat[hit[2]]
        if not geo.specular(m, n, -d):
            return None
        d = specular_step(geo, None, m, n, -d, False, reflect)
        if d is None:
            return None
        verts.append((p, n, m))
        x = p
    return verts, x, d


def _aim_at_light(geo, rng, d, lobes):
    """Newton on the raster position of the camera ray so that the specular chain ends on a
    random point of a random area light; the converged chain's direction, or None."""
    sc = geo.sc
    area = [l for l in geo.lights if int(sc.lights[l, L_TYPE]) == L_AREA]
    l = area[rng.integers(len(area))]
    a, b = rng.random(2)
    if a + b > 1:
        a, b = 1 - a, 1 - b
    p0, n_l = sc.lights[l, L_P0 : L_P0 + 3], sc.lights[l, L_N : L_N + 3]
    q = p0 + a * sc.lights[l, L_E1 : L_E1 + 3] + b * sc.lights[l, L_E2 : L_E2 + 3]
    e1 = unit(sc.lights[l, L_E1 : L_E1 + 3])
    e2 = np.cross(n_l, e1)

    def F(xy):
        ch = _specular_chain(geo, np.array(primary_ray(geo.cam, xy[0], xy[1])), lobes)
        if ch is None:
            return None
        o, dd = ch[1], ch[2]
        den = float(np.dot(n_l, dd))
        if den >= 0:
            return None
        t = float(np.dot(n_l, p0 - o)) / den
        if t <= 0:
            return None
        h = o + t * dd - q
        return np.array([np.dot(h, e1), np.dot(h, e2)])

    xy = np.array(world_to_raster(geo.cam, *(geo.cam[C_POS : C_POS + 3] + d))[:2])
    for _ in range(30):
        f = F(xy)
        if f is None:
            return None
        if np.abs(f).max() < 1e-10:
            return np.array(primary_ray(geo.cam, xy[0], xy[1]))
        J = np.empty((2, 2))
        for c in range(2):
            e = np.zeros(2)
            e[c] = 1e-4
            fe = F(xy + e)
            if fe is None:
                return None
            J[:, c] = (fe - f) / 1e-4
        try:
            dxy = np.linalg.solve(J, -f)
        except np.linalg.LinAlgError:
            return None
        xy = xy + dxy * min(1.0, 20.0 / max(np.abs(dxy).max(), 1e-300))
        if not (0 <= xy[0] < W and 0 <= xy[1] < H):
            return None
    return None


def try_specular_camera_path(geo, rng, k):
    """Camera -> k - 1 specular vertices -> the light (an area light or the background)."""
    sc = geo.sc
    cam_pos = geo.cam[C_POS : C_POS + 3]
    if k >= 2 and len(geo.sph):  # aim at a point of a sphere that faces the camera
        s = geo.sph[rng.integers(len(geo.sph))]
        n = unit(rng.normal(size=3))
        if np.dot(n, cam_pos - s[:3]) < 0:
            n = -n
        d = unit(s[:3] + s[3] * n - cam_pos)
        if not world_to_raster(geo.cam, *(cam_pos + d))[2]:
            return None
    else:
        d = np.array(primary_ray(geo.cam, rng.random() * W, rng.random() * H))
    lobes = [bool(rng.random() < 0.5) for _ in range(k - 1)]
    bg = int(sc.background[0])
    ch = _specular_chain(geo, d, lobes)
    if ch is None:
        return None
    if bg < 0 and k >= 2:
        t, prim = geo.intersect(ch[1], ch[2])
        if prim < 0 or geo.prim_light[prim] < 0:  # missed the light: steer the chain onto it
            d = _aim_at_light(geo, rng, d, lobes)
            if d is None:
                return None
            ch = _specular_chain(geo, d, lobes)
            if ch is None:
                return None
    verts, x, d = ch
    pos = np.full((k + 1, 3), np.nan)
    nrm = np.zeros((k + 1, 3))
    mat = -np.ones(k + 1, int)
    pos[k] = cam_pos
    for i, (p, n, m) in zip(range(k - 1, 0, -1), verts):
        pos[i], nrm[i], mat[i] = p, n, m
    t, prim = geo.intersect(x, d)
    if bg >= 0:
        if prim >= 0:
            return None
        return Path(sc, geo.cam, bg, pos, nrm, mat, -d)
    if prim < 0 or geo.prim_light[prim] < 0:
        return None
    l = geo.prim_light[prim]
    p, n = geo.surface(x, d, t, prim)
    if -float(np.dot(sc.lights[l, L_N : L_N + 3], d)) < 1e-2:
        return None
    pos[0], nrm[0] = p, sc.lights[l, L_N : L_N + 3]
    return Path(sc, geo.cam, l, pos, nrm, mat, None)


@functools.cache
def scene_geo(name):
    return SceneGeo(name)


def random_path(name, k, seed):
    """A valid path of length k (of length >= 2 for point and directional lights)."""
    geo = scene_geo(name)
    rng = np.random.default_rng(seed)
    hittable = any(int(geo.sc.lights[l, L_TYPE]) in (L_AREA, L_BACKGROUND) for l in geo.lights)
    if not any(int(geo.sc.lights[l, L_TYPE]) == L_AREA for l in geo.lights):
        k = max(
            k, 2
        )  # point and directional lights cannot be hit; no camera ray escapes the box directly
    if hittable and (
        k == 1 or rng.random() < 0.25
    ):  # a purely specular camera path, if one is found soon
        for _attempt in range(4000 if k == 1 else 40):
            path = try_specular_camera_path(geo, rng, k)
            if path is not None:
                return path
    for _attempt in range(4000):
        l = geo.lights[rng.integers(len(geo.lights))]
        path = try_connected_path(geo, rng, k, int(rng.integers(0, k)), l)
        if path is not None:
            return path
    raise RuntimeError(f"no valid path of length {k} in {name} (seed {seed})")


# --------------------------------------------------------------------------------------------
# The engine: its kernels' inputs to vmlab.engine.mis, for a fixed path
# --------------------------------------------------------------------------------------------


def _u_triangle(sc, l, x):
    """Random numbers (u1, u2) for which sampling.uniform_triangle lands on x."""
    A = np.stack([sc.lights[l, L_E1 : L_E1 + 3], sc.lights[l, L_E2 : L_E2 + 3]], 1)
    b1, b2 = np.linalg.lstsq(A, x - sc.lights[l, L_P0 : L_P0 + 3], rcond=None)[0]
    u1 = (1.0 - b1) ** 2
    return u1, (b2 / (1.0 - b1) if b1 < 1.0 else 0.0)


def _u_sphere(w):
    """Random numbers for which sampling.uniform_sphere returns w."""
    return (1.0 - w[2]) / 2.0, (math.atan2(w[1], w[0]) / (2 * math.pi)) % 1.0


def emit_for_path(path):
    """(u, lights.emit(u)): random numbers u that reproduce the path's first segment, and the
    result."""
    sc, l, t = path.sc, path.light, path.light_type
    if t == L_AREA:
        n = sc.lights[l, L_N : L_N + 3]
        w = unit(path.pos[1] - path.pos[0])
        s, tt = frame(n[0], n[1], n[2])
        lx, ly = float(np.dot(w, s)), float(np.dot(w, tt))
        u = (min(lx * lx + ly * ly, 1.0), (math.atan2(ly, lx) / (2 * math.pi)) % 1.0) + _u_triangle(
            sc, l, path.pos[0]
        )
    elif t == L_POINT:
        u = _u_sphere(unit(path.pos[1] - path.pos[0])) + (0.5, 0.5)
    elif t == L_BACKGROUND:
        u = _u_sphere(path.omega) + (0.5, 0.5)
    else:
        u = (0.5, 0.5, 0.5, 0.5)
    r = lights.emit(sc, l, *u)
    want = path.omega if not path.finite_light else unit(path.pos[1] - path.pos[0])
    assert np.allclose(r[6:9], want, atol=1e-8), (r[6:9], want)
    if path.finite_light:
        assert np.allclose(r[3:6], path.pos[0], atol=1e-8)
    return u, r


def illuminate_for_path(path):
    """lights.illuminate from x_1 with random numbers that pick the path's x_0."""
    sc, l, t = path.sc, path.light, path.light_type
    x1 = path.pos[1]
    if t == L_AREA:
        u = _u_triangle(sc, l, path.pos[0])
    elif t == L_BACKGROUND:
        u = _u_sphere(-path.omega)
    else:
        u = (0.5, 0.5)
    r = lights.illuminate(sc, l, x1[0], x1[1], x1[2], *u)
    assert np.allclose(r[3:6], path.to_light(1), atol=1e-8), (r[3:6], path.to_light(1))
    return r


def sample_toward(sc, m, n, w_fix, w_gen, from_light):
    """What bsdf.sample returns when it samples w_gen at vertex (m, n, w_fix): for a specular vertex
    bsdf.sample itself with the u3 of the lobe that holds w_gen; otherwise bsdf.evaluate's f, |cos|
    and forward pdf, which is what sample returns for a non-specular lobe."""
    cos_fix = float(np.dot(n, w_fix))
    if bsdf.is_delta(sc.mats, m, cos_fix):
        reflect = cos_fix * float(np.dot(n, w_gen)) > 0
        r = bsdf.sample(
            sc.mats,
            m,
            tuple(n),
            tuple(w_fix),
            from_light,
            (0.5, 0.5, specular_lobe_u(sc, m, cos_fix, reflect)),
        )
        assert r.event >= EVENT_REFLECT and np.allclose(r.w, w_gen, atol=1e-8), (r, w_gen)
        return r
    e = bsdf.evaluate(sc.mats, m, tuple(n), tuple(w_fix), tuple(w_gen))
    return BsdfSample((e[0], e[1], e[2]), tuple(w_gen), e[4], e[3], EVENT_DIFFUSE)


def locate(geo, x, m):
    """(primitive, u, v) of a surface point x of material m: the triangle that holds it
    (barycentrics) or the sphere it lies on."""
    rel = x - geo.v0
    dist = np.abs(np.einsum("ij,ij->i", rel, geo.tri_n))
    e11, e12, e22 = (
        np.einsum("ij,ij->i", a, b)
        for a, b in ((geo.e1, geo.e1), (geo.e1, geo.e2), (geo.e2, geo.e2))
    )
    r1, r2 = np.einsum("ij,ij->i", rel, geo.e1), np.einsum("ij,ij->i", rel, geo.e2)
    det = e11 * e22 - e12 * e12
    u, v = (e22 * r1 - e12 * r2) / det, (e11 * r2 - e12 * r1) / det
    ok = (
        (dist < 1e-9)
        & (u > -1e-9)
        & (v > -1e-9)
        & (u + v < 1 + 1e-9)
        & (geo.prim_mat[: geo.n_tri] == m)
    )
    if ok.any():
        i = int(np.flatnonzero(ok)[0])
        return i, float(u[i]), float(v[i])
    off = np.abs(np.linalg.norm(x - geo.sph[:, :3], axis=1) - geo.sph[:, 3])
    off[geo.prim_mat[geo.n_tri :] != m] = np.inf
    assert len(off) and off.min() < 1e-9, f"no primitive of material {m} holds {x}"
    return geo.n_tri + int(np.argmin(off)), 0.0, 0.0


def set_segment(ps, geo, o, x, m, prim=None):
    """Row 0 of PathState ps has traced the exact segment o -> x and hit x (material m): its ray,
    distance and hit record, as Accel.trace would leave them (from an offset origin)."""
    d = x - o
    t = float(np.linalg.norm(d))
    ps.o[0], ps.d[0], ps.t[0] = o, d / t, t
    if prim is None:
        ps.prim[0], ps.u[0], ps.v[0] = locate(geo, x, m)
    else:
        ps.prim[0], ps.u[0], ps.v[0] = prim
    ps.alive[0] = True


def engine_states(ei, prm, pm=None):
    """The sub-path quantities as the kernels compute them along the path: L[i] = (dVCM, dVC, dVM)
    and the stored-vertex fields (normal, direction back) of the light sub-path after light_hit at
    x_i; C[i] = (dVCM, dVC, dVM, path length) of the camera sub-path after camera_hit at x_i; and
    the weight camera_hit gives s = 0 where the camera sub-path reaches the light (None where it
    cannot, 0.0 where it reaches it with the technique off). pm: the per-pixel constants
    (state.PixelMis; None: uniform, the kernels' uniform variant); L[i] and C[i] end with the affine
    coefficients (vc_b, vm_d) of mis.pixel_vc (None in the uniform variant, whose states do not
    carry them)."""
    p, k, sc, geo = ei.path, ei.path.k, ei.path.sc, ei.geo
    prm = prm._replace(layer_max=k)
    pixel = pm is not None
    affine = (lambda ps: (ps.vc_b[0], ps.vm_d[0])) if pixel else (lambda ps: (None, None))  # noqa: E731
    ax = geo.accel.query(1)
    queue = np.zeros(1, np.int64)
    L = {}
    if k >= 2:  # light sub-path: start_light_path, then light_hit / continue_path per vertex
        ps = path_state(1, pixel=pixel)
        start_light_path(sc, prm, ps, 0, p.light, *ei.emit_u)
        for i in range(1, k):
            if i == 1 and not ei.finite:  # the ray starts on the bounding disc (lights.emit)
                dist = float(np.dot(p.pos[1] - sc.bounds[:3], p.omega)) + sc.bounds[3]
                set_segment(ps, geo, p.pos[1] - dist * p.omega, p.pos[1], p.mat[1])
            else:
                set_segment(ps, geo, p.pos[i - 1], p.pos[i], p.mat[i])
            light_hit(0, 1, sc, p.cam, prm, ax, queue, ps, camera_splats(1), pm)
            L[i] = (
                ps.vcm[0],
                ps.vc[0],
                ps.vm[0],
                ps.n[0].copy(),
                -ps.d[0],
                ps.thr[0].copy(),
            ) + affine(ps)
            if i <= k - 2:
                m, n, wf = int(ps.mat[0]), ps.n[0].copy(), -ps.d[0]
                continue_path(
                    sc,
                    prm,
                    ax,
                    ps,
                    0,
                    True,
                    sample_toward(sc, m, n, wf, p.to_camera(i), True),
                    0.0,
                )
    # camera sub-path: start_camera_path, then camera_hit / continue_path per vertex
    C = {}
    ps = path_state(1, pixel=pixel)
    film = FilmArrays(np.zeros((1, 3)), np.zeros((len(layer_names(k)), 2, 1, 3)))
    d0 = unit(p.pos[k - 1] - p.pos[k]) if (k >= 2 or ei.finite) else -p.omega
    start_camera_path_px(p.cam, prm, ps, 0, *d0, pm)
    reaches_light = ei.hittable
    for i in range(k - 1, 0, -1):
        set_segment(ps, geo, p.pos[i + 1], p.pos[i], p.mat[i])
        camera_hit(0, 1, sc, prm, queue, ps, film, pm)
        C[i] = (ps.vcm[0], ps.vc[0], ps.vm[0], int(ps.plen[0])) + affine(ps)
        if not ps.alive[0]:  # PPM: the camera path ends at its first non-specular vertex
            reaches_light = False
            break
        if i >= 2 or ei.hittable:
            m, n, wf = int(ps.mat[0]), ps.n[0].copy(), -ps.d[0]
            continue_path(
                sc, prm, ax, ps, 0, False, sample_toward(sc, m, n, wf, p.to_light(i), False), 0.0
            )
    s0 = None
    if reaches_light:  # the camera ray hits the area light or escapes to the background
        if ei.finite:
            tri = int(np.flatnonzero(sc.tri_light == p.light)[0])
            set_segment(
                ps, geo, p.pos[1], p.pos[0], -1, prim=(tri,) + locate_on(geo, tri, p.pos[0])
            )
        else:
            ps.prim[0] = -1
        plen = int(ps.plen[0])
        camera_hit(0, 1, sc, prm, queue, ps, film, pm)
        row = film.layers[layer_index(plen, 0), :, 0].sum(axis=1)
        s0 = row[0] / row[1] if row[1] != 0.0 else 0.0
    return L, C, s0


def locate_on(geo, tri, x):
    """Barycentrics (u, v) of x on triangle tri."""
    A = np.stack([geo.e1[tri], geo.e2[tri]], 1)
    u, v = np.linalg.lstsq(A, x - geo.v0[tri], rcond=None)[0]
    return float(u), float(v)


class EngineInputs:
    """Everything the kernels pass to vmlab.engine.mis for this path that does not depend on
    Params."""

    def __init__(self, path):
        self.path = p = path
        sc, k, l = path.sc, path.k, path.light
        self.pick = pick = float(sc.light_pmf[l])
        self.delta = bool(lights.is_delta_light(sc.lights, l))
        self.finite = bool(lights.is_finite_light(sc.lights, l))
        self.hittable = p.light_type in (L_AREA, L_BACKGROUND)
        self.geo = GEO_OF[id(sc)]
        # the vertices' orientation and kind (the kernels' own are in engine_states)
        self.l_n, self.l_wi, self.l_spec = {}, {}, {}
        if k >= 2:
            self.emit_u = emit_for_path(p)[0]
            for i in range(1, k):
                wi = -(unit(p.pos[i] - p.pos[i - 1]) if (i > 1 or self.finite) else p.omega)
                m = int(p.mat[i])
                n = oriented_normal(sc, m, p.nrm[i], wi)
                self.l_n[i], self.l_wi[i] = n, wi
                self.l_spec[i] = bool(bsdf.is_delta(sc.mats, m, float(np.dot(n, wi))))
        self.c_n, self.c_wf, self.c_spec = {}, {}, {}
        for i in range(k - 1, 0, -1):
            wf = -unit(p.pos[i] - p.pos[i + 1])
            m = int(p.mat[i])
            n = oriented_normal(sc, m, p.nrm[i], wf)
            self.c_n[i], self.c_wf[i] = n, wf
            self.c_spec[i] = bool(bsdf.is_delta(sc.mats, m, float(np.dot(n, wf))))
        # next event at x_1 (camerapass.next_event)
        if k >= 2 and not self.c_spec[1]:
            r = illuminate_for_path(p)
            _, _, _, lx, ly, lz, dist, pdf_w, pdf_e, cos_l = r
            n, wf, m = self.c_n[1], self.c_wf[1], int(p.mat[1])
            e = bsdf.evaluate(sc.mats, m, tuple(n), tuple(wf), (lx, ly, lz))
            cont = bsdf.continuation(sc.mats, m, tuple(n), tuple(wf))
            pdf_f = e[4] * (0.0 if self.delta else cont)
            pdf_r = e[5] * cont
            self.nee = (pdf_f, pdf_r, mis.NeeLight(pick * pdf_w, pdf_e, pdf_w, cos_l), e[3])
        # connections x_{s-1} (light) -- x_s (camera), camerapass.connect
        self.conn = {}
        for s in range(2, k):
            if self.c_spec[s] or self.l_spec[s - 1]:
                continue
            px, q = p.pos[s], p.pos[s - 1]
            dd = q - px
            dist2 = float(np.dot(dd, dd))
            dx = dd / math.sqrt(dist2)
            n, wf, m = self.c_n[s], self.c_wf[s], int(p.mat[s])
            e = bsdf.evaluate(sc.mats, m, tuple(n), tuple(wf), tuple(dx))
            cont = bsdf.continuation(sc.mats, m, tuple(n), tuple(wf))
            cos_cam, cpdf_f, cpdf_r = e[3], e[4] * cont, e[5] * cont
            ln, lw, lm = self.l_n[s - 1], self.l_wi[s - 1], int(p.mat[s - 1])
            g = bsdf.evaluate(sc.mats, lm, tuple(ln), tuple(lw), tuple(-dx))
            lcont = bsdf.continuation(sc.mats, lm, tuple(ln), tuple(lw))
            cos_l, lpdf_f, lpdf_r = g[3], g[4] * lcont, g[5] * lcont
            self.conn[s] = (lpdf_r, cpdf_f * cos_l / dist2, cpdf_r, lpdf_f * cos_cam / dist2)
        # light tracing from x_{k-1} (lightpass.light_trace)
        self.lt = None
        if k >= 2 and not self.l_spec[k - 1]:
            cam = p.cam
            x = p.pos[k - 1]
            dd = cam[C_POS : C_POS + 3] - x
            cos_cam = -float(np.dot(cam[C_FWD : C_FWD + 3], dd))
            dist2 = float(np.dot(dd, dd))
            dist = math.sqrt(dist2)
            dx = dd / dist
            cos_cam /= dist
            ln, lw, lm = self.l_n[k - 1], self.l_wi[k - 1], int(p.mat[k - 1])
            e = bsdf.evaluate(sc.mats, lm, tuple(ln), tuple(lw), tuple(dx))
            pdf_r = e[5] * bsdf.continuation(sc.mats, lm, tuple(ln), tuple(lw))
            r_img = cam[C_F] / cos_cam
            self.lt = (pdf_r, r_img * r_img / cos_cam * e[3] / dist2)
        # merging at x_j (camerapass.merge_at): the light vertex sits at the camera vertex
        self.merge = {}
        for j in range(1, k):
            if self.c_spec[j] or self.l_spec[j]:
                continue
            n, wf, m = self.c_n[j], self.c_wf[j], int(p.mat[j])
            lw, ln = self.l_wi[j], self.l_n[j]
            e = bsdf.evaluate(sc.mats, m, tuple(n), tuple(wf), tuple(lw))
            cont_cam = bsdf.continuation(sc.mats, m, tuple(n), tuple(wf))
            lcont = bsdf.continuation(sc.mats, m, tuple(ln), tuple(lw))
            self.merge[j] = (e[4] * cont_cam, e[5] * lcont)


def engine_weights(ei, prm):
    """{technique: weight} for every technique the kernels evaluate on this path under prm."""
    k = ei.path.k
    out = {}
    L, C, s0 = engine_states(ei, prm)
    # s = 0: the camera path reaches the light (the weight camera_hit gave its emission)
    if s0:
        out["s=0"] = s0
    if prm.ppm:
        for j in sorted(C, reverse=True):
            if not ei.c_spec[j]:
                if prm.en_merge > 0.0 and j in ei.merge:
                    cv = C[j]
                    out[f"merge@{j}"] = mis.w_merge(
                        L[j][0],
                        L[j][2],
                        ei.merge[j][0],
                        mis.camera_vcm(cv[0], cv[3], prm),
                        cv[2],
                        ei.merge[j][1],
                        prm,
                    )
                break
        return out
    # next event at x_1
    if prm.en_nee > 0.0 and k >= 2 and not ei.c_spec[1]:
        cv = C[1]
        out["s=1"] = mis.w_next_event(mis.camera_vcm(cv[0], cv[3], prm), cv[1], *ei.nee, prm)
    # connections
    if prm.en_conn > 0.0:
        for s, (lpdf_r, cpdf_a, cpdf_r, lpdf_a) in ei.conn.items():
            lv, cv = L[s - 1], C[s]
            out[f"s={s}"] = mis.w_connect(
                lv[0],
                lv[1],
                lpdf_r,
                cpdf_a,
                mis.camera_vcm(cv[0], cv[3], prm),
                cv[1],
                cpdf_r,
                lpdf_a,
                prm,
            )
    # light tracing
    if prm.en_lt > 0.0 and ei.lt is not None:
        lv = L[k - 1]
        out[f"s={k}"] = mis.w_light_trace(lv[0], lv[1], ei.lt[0], ei.lt[1], prm)
    # merging
    if prm.en_merge > 0.0:
        for j, (pdf_f, pdf_r) in ei.merge.items():
            lv, cv = L[j], C[j]
            out[f"merge@{j}"] = mis.w_merge(
                lv[0], lv[2], pdf_f, mis.camera_vcm(cv[0], cv[3], prm), cv[2], pdf_r, prm
            )
    return out


def params(subset, beta, radius, n_light, ppm=False, max_len=10, layer_max=0, seed=0):
    return make_params(
        seed, 1, max_len, n_light, W * H, tuple(subset), ppm, beta, radius, layer_max
    )


# The kernels' own per-technique functions, on the kernel-made sub-path states: they check that
# EngineInputs transcribes the argument assembly of connect, light_trace, merge_at and next_event
# faithfully (the kernels call them inside loops over queue rows, which cannot be handed a fixed
# path otherwise).


def _light_vertex(ei, i, L):
    """The LightVertices row light_hit leaves for x_i (state.store_vertices)."""
    p = ei.path
    vcm, vc, vm, n, wi, thr, vc_b, vm_d = L[i]
    return LightVertices(
        pos=p.pos[i][None].copy(),
        n=n[None].copy(),
        wi=wi[None].copy(),
        mat=np.array([p.mat[i]], np.int32),
        thr=thr[None].copy(),
        plen=np.array([i], np.int32),
        vcm=np.array([vcm]),
        vc=np.array([vc]),
        vm=np.array([vm]),
        path=np.zeros(1, np.int64),
        start=np.array([0, 1], np.int64),
        uv=np.zeros((1, 2)),
        ns=n[None].copy(),
        row=None,
        vc_b=None if vc_b is None else np.array([vc_b]),
        vm_d=None if vm_d is None else np.array([vm_d]),
    )  # flat, untextured


def _camera_vertex(ei, j, C):
    """A one-row PathState holding camera vertex x_j as camera_hit left it."""
    p = ei.path
    ps = path_state(1, pixel=C[j][4] is not None)
    ps.pos[0], ps.n[0], ps.d[0], ps.mat[0] = p.pos[j], ei.c_n[j], -ei.c_wf[j], p.mat[j]
    ps.ns[0] = ps.n[0]  # flat shading
    ps.prim[0] = locate(ei.geo, p.pos[j], p.mat[j])[0]
    ps.vcm[0], ps.vc[0], ps.vm[0], ps.plen[0] = C[j][:4]
    if C[j][4] is not None:
        ps.vc_b[0], ps.vm_d[0] = C[j][4:]
    ps.thr[0] = 1.0
    return ps


def kernel_connect(ei, prm, L, C, s, pm=None):
    ps = _camera_vertex(ei, s, C)
    r = connect(
        ei.path.sc,
        prm,
        ei.geo.accel.query(1),
        ps,
        0,
        lobes_at(ei.path.sc, ps, 0),
        _light_vertex(ei, s - 1, L),
        0,
        pm,
    )
    return r[10]


def kernel_light_trace(ei, prm, L, pm=None):
    p, k = ei.path, ei.path.k
    vcm, vc, _, n, wi, _, vc_b, _ = L[k - 1]
    ps = path_state(1, pixel=vc_b is not None)
    ps.pos[0], ps.n[0], ps.d[0], ps.mat[0], ps.plen[0] = p.pos[k - 1], n, -wi, p.mat[k - 1], k - 1
    ps.ns[0] = n  # flat shading
    ps.prim[0] = locate(ei.geo, p.pos[k - 1], p.mat[k - 1])[0]
    ps.vcm[0], ps.vc[0], ps.thr[0] = vcm, vc, 1.0
    if vc_b is not None:
        ps.vc_b[0] = vc_b
    r = light_trace(p.sc, p.cam, prm, ei.geo.accel.query(1), ps, 0, pm)
    if r[13] < 0:
        return None  # off the film: the kernel does not connect
    return sum(r[7:10]) / sum(r[10:13])


def kernel_merge(ei, prm, L, C, j, pm=None):
    p = ei.path
    r = prm.radius if pm is None else max(prm.radius, float(np.sqrt(pm.radius2[0])))
    grid = build_merge_grid(p.sc, _light_vertex(ei, j, L), r)
    film = FilmArrays(np.zeros((1, 3)), np.zeros((len(layer_names(prm.layer_max)), 2, 1, 3)))
    camera, offsets = _camera_vertex(ei, j, C), np.empty(2, np.int64)
    found = gather_block(
        grid,
        camera.pos,
        np.zeros(1, np.int64),
        0,
        1,
        np.ones(1, np.bool_),
        np.empty((1, 16), np.int64),
        np.empty(4, np.int64),
        offsets,
    )
    assert offsets[1] - offsets[0] == 1
    merge_at(p.sc, prm, camera, 0, film, grid, found, offsets[0], offsets[1], pm, None)
    row = np.flatnonzero(film.layers[:, 1, 0, :].sum(1))
    assert len(row) == 1
    return film.layers[row[0], 0, 0].sum() / film.layers[row[0], 1, 0].sum()


def kernel_next_event(path, prm, pixel):
    """camera_connect's next event (next_event) at x_1 of camera path `pixel`: it picks the light
    and the point with its own random numbers, so the path's x_0 is replaced by that point.
    Returns (the new path, the kernel's weight) or None when that sample cannot be used."""
    sc, k = path.sc, path.k
    x1 = path.pos[1]
    plen = k - 1
    l = lights.pick_light(
        sc.light_cdf, rand(prm.seed, prm.iteration, pixel, vertex_dim(plen, V_NEE_PICK))
    )
    r = lights.illuminate(
        sc,
        l,
        *x1,
        rand(prm.seed, prm.iteration, pixel, vertex_dim(plen, V_NEE_POINT)),
        rand(prm.seed, prm.iteration, pixel, vertex_dim(plen, V_NEE_POINT + 1)),
    )
    if r[0] == 0.0 and r[1] == 0.0 and r[2] == 0.0:
        return None
    w = np.array(r[3:6])
    pos, nrm, omega = path.pos.copy(), path.nrm.copy(), None
    t = int(sc.lights[l, L_TYPE])
    if t in (L_AREA, L_POINT):
        pos[0] = x1 + r[6] * w
        nrm[0] = sc.lights[l, L_N : L_N + 3] if t == L_AREA else 0.0
    else:
        omega = -w
    new = Path(sc, path.cam, l, pos, nrm, path.mat, omega)
    if (t == L_AREA and r[9] < 1e-2) or not bsdf_side_ok(
        sc, int(path.mat[1]), path.nrm[1], new.to_camera(1), w
    ):
        return None
    ei = EngineInputs(new)
    _, C, _ = engine_states(ei, prm)
    ps = _camera_vertex(ei, 1, C)
    assert ps.plen[0] == plen
    # next_event draws from camera path `pixel`'s stream: the vertex goes to that row of a state
    big = path_state(pixel + 1)
    for a, b in zip(big, ps):
        if isinstance(a, np.ndarray) and len(
            b
        ):  # per-path arrays (PathState.mis and vc_b / vm_d are None in
            # the uniform variant, the textured-row field is empty without textures)
            a[pixel] = b[0]
    return new, next_event(
        sc, prm, ei.geo.accel.query(1), big, pixel, lobes_at(sc, big, pixel), None
    )[10]


# --------------------------------------------------------------------------------------------
# Strategies and properties
# --------------------------------------------------------------------------------------------

paths = st.tuples(st.sampled_from(SCENES), st.integers(1, 10), st.integers(0, 2**63 - 1))
betas = st.one_of(st.just(1.0), st.just(2.0), st.floats(0.5, 3.0))
radii = st.floats(-4.0, -0.5).map(lambda e: 10.0**e)
light_counts = st.floats(0.0, 6.0).map(lambda e: int(round(10.0**e)))


def expected_possible(path, tech):
    """The zero-density rules written out independently of the oracle's products."""
    k = path.k
    spec = [False] + [path.specular(i) for i in range(1, k)] + [False]
    if tech.cls == "merge":
        return not spec[int(tech.name.split("@")[1])]
    s = int(tech.name.split("=")[1])
    if s == 0:
        return not path.delta_light
    return not spec[s - 1] and not spec[s]


@pytest.fixture(scope="module", autouse=True)
def report(request):
    yield
    tr = request.config.pluginmanager.get_plugin("terminalreporter")
    cap = request.config.pluginmanager.get_plugin("capturemanager")
    if tr is None or not (STATS["paths"] or STATS["oracle_paths"] or STATS["kernel"]):
        return
    with cap.global_and_fixture_disabled() if cap is not None else contextlib.nullcontext():
        tr.write_line("")
        tr.write_line(
            f"MIS oracle: {STATS['oracle_paths']} paths x {len(SUBSETS)} subsets checked for a "
            f"partition of unity ({STATS['zero_pdf']} zero-density techniques excluded); "
            f"engine: {STATS['paths']} paths ({STATS['specular_paths']} with specular vertices), "
            f"{STATS['subsets']} (path, subset) "
            f"pairs, {STATS['weights']} weights compared; largest relative deviation "
            f"{STATS['max_rel']:.3e}, largest |sum - 1| {STATS['max_sum_dev']:.3e}"
        )
        tr.write_line(
            f"  engine paths by light type {STATS['by_light']}, "
            f"by length {dict(sorted(STATS['by_k'].items()))}"
        )
        if STATS["kernel"]:
            tr.write_line(
                f"  the kernels' own technique functions matched the oracle: {STATS['kernel']}"
            )
        if STATS["worst"]:
            tr.write_line(f"  largest deviation at {STATS['worst'].splitlines()[0]}")


@given(paths, betas, radii, light_counts)
def test_oracle_weights_are_a_partition_of_unity(case, beta, radius, n_light):
    path = random_path(*case)
    techs = oracle.techniques(path, n_light, radius)
    STATS["oracle_paths"] += 1
    for (
        t
    ) in techs:  # property 3: the zero-density techniques are exactly the ones the rules exclude
        assert t.possible == expected_possible(path, t), (t, path.describe())
        STATS["zero_pdf"] += not t.possible
    forced = oracle.purely_specular_camera_path(path)
    for subset in SUBSETS:
        w = oracle.weights(path, techs, subset, beta)
        enabled = [
            t for t in techs if t.possible and (t.cls in subset or (forced and t.cls == "s0"))
        ]
        for t in techs:
            if t not in enabled:
                assert w[t.name] == 0.0
        total = sum(w.values())
        if enabled:
            assert abs(total - 1.0) <= SUM_TOL, (subset, w, path.describe())
        else:
            assert total == 0.0
    # the user's check (vmlab.testing) on the built-in heuristics, written as a user writes one
    builtin = {1.0: heuristics.balance, 2.0: heuristics.power}.get(beta)
    if builtin is not None:
        check_mis_heuristic(builtin, [oracle.path_densities(path, n_light, radius)], tol=SUM_TOL)


@given(paths, betas, radii, light_counts)
def test_engine_weights_equal_the_oracle(case, beta, radius, n_light):
    path = random_path(*case)
    k = path.k
    ei = EngineInputs(path)
    techs = oracle.techniques(path, n_light, radius)
    STATS["paths"] += 1
    STATS["specular_paths"] += any(path.specular(i) for i in range(1, k))
    kind = {
        L_AREA: "area",
        L_POINT: "point",
        L_DIRECTIONAL: "directional",
        L_BACKGROUND: "background",
    }[path.light_type]
    STATS["by_light"][kind] = STATS["by_light"].get(kind, 0) + 1
    STATS["by_k"][k] = STATS["by_k"].get(k, 0) + 1
    for subset in SUBSETS:
        prm = params(subset, beta, radius, n_light)
        want = oracle.weights(path, techs, subset, beta)
        got = engine_weights(ei, prm)
        STATS["subsets"] += 1
        where = f"subset {sorted(subset)}, beta {beta}, r {radius}, N {n_light}\n{path.describe()}"
        # property 3 for the engine: it evaluates exactly the enabled techniques that can build the
        # path
        assert {t for t, v in got.items() if v > TINY} == {
            t for t, v in want.items() if v > TINY
        }, (got, want, where)
        for t, v in want.items():
            g = got.get(t, 0.0)
            if v > TINY:
                rel = abs(g - v) / v
                STATS["weights"] += 1
                if rel > STATS["max_rel"]:
                    STATS["max_rel"] = rel
                    STATS["worst"] = f"{t}: engine {g!r} oracle {v!r}; {where}"
                assert rel <= REL_TOL, (
                    f"{t}: engine {g!r} oracle {v!r}\n{where}\nengine {got}\noracle {want}"
                )
            else:
                assert abs(g - v) <= 1e-200, (t, g, v, where)
        if got:
            dev = abs(sum(got.values()) - 1.0)
            STATS["max_sum_dev"] = max(STATS["max_sum_dev"], dev)
            assert dev <= SUM_TOL, (got, where)


@given(paths, radii, light_counts)
def test_ppm_merges_once_with_weight_one(case, radius, n_light):
    """PPM: no MIS; the merge at the first non-specular camera vertex has weight 1."""
    path = random_path(*case)
    ei = EngineInputs(path)
    got = engine_weights(ei, params(("merge",), 2.0, radius, n_light, ppm=True))
    first = next((j for j in range(path.k - 1, 0, -1) if not path.specular(j)), None)
    if first is None:  # a purely specular camera path: only s = 0 (with weight 1) can build it
        assert got == ({"s=0": 1.0} if ei.hittable else {})
    else:
        assert got == {f"merge@{first}": 1.0}


@settings(max_examples=max(50, settings.default.max_examples // 4))
@given(paths, betas, radii, light_counts, st.sampled_from(SUBSETS))
def test_the_kernels_technique_functions_give_the_oracle_weights(
    case, beta, radius, n_light, subset
):
    """connect, light_trace, merge_at and next_event, called on the
    sub-path states, return the oracle's weights: the harness's transcription is faithful."""
    path = random_path(*case)
    pixel = case[2] % (W * H)
    prm = params(subset, beta, radius, n_light, layer_max=path.k, seed=case[2] % 1000)
    ei = EngineInputs(path)
    want = oracle.weights(path, oracle.techniques(path, n_light, radius), subset, beta)
    L, C, _ = engine_states(ei, prm)
    checked = {}
    for name in engine_weights(ei, prm):
        if name.startswith("merge@"):
            checked[name] = kernel_merge(ei, prm, L, C, int(name[6:]))
        elif name == f"s={path.k}":
            checked[name] = kernel_light_trace(ei, prm, L)
        elif name not in ("s=0", "s=1"):  # s = 0 calls _emission itself
            checked[name] = kernel_connect(ei, prm, L, C, int(name[2:]))
    for name, g in checked.items():
        if g is not None and want[name] > TINY:
            assert abs(g - want[name]) <= REL_TOL * want[name], (
                name,
                g,
                want[name],
                path.describe(),
            )
            kind = (
                "merge" if name.startswith("merge") else "lt" if name == f"s={path.k}" else "conn"
            )
            STATS["kernel"][kind] = STATS["kernel"].get(kind, 0) + 1
    if prm.en_nee > 0.0 and path.k >= 2 and not path.specular(1):
        r = kernel_next_event(path, prm, pixel)
        if r is not None:
            new, g = r
            v = oracle.weights(new, oracle.techniques(new, n_light, radius), subset, beta)["s=1"]
            if v > TINY:
                assert abs(g - v) <= REL_TOL * v, ("s=1", g, v, new.describe())
                STATS["kernel"]["nee"] = STATS["kernel"].get("nee", 0) + 1


def test_generator_covers_every_light_type_and_specular_vertices():
    """The path generator really produces what the properties are claimed for."""
    seen = {}
    for name in SCENES:
        for seed in range(12):
            path = random_path(name, 3 + seed % 6, seed)
            spec = [path.specular(i) for i in range(1, path.k)]
            key = (path.light_type, any(spec), all(spec))
            seen[key] = seen.get(key, 0) + 1
    assert {t for t, _, _ in seen} == {L_AREA, L_POINT, L_DIRECTIONAL, L_BACKGROUND}
    assert any(s for _, s, _ in seen)
