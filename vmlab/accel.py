"""Ray queries: the only module that knows how intersection is done.

Triangles go to Embree (through embreex) in batches; analytic spheres are
intersected by a numba kernel in float64 and merged with Embree's hits, the
closest winning. Callers pass structure-of-arrays rays and get arrays back.

Self-intersection: spawned rays start offset along the geometric normal by
`OFFSET_REL` times the largest coordinate magnitude of the primitive they leave,
which bounds the float32 rounding error of Embree's vertices and the ray origin
(pbrt-v4, Sec. 6.8.6 uses the same reasoning with tighter bounds).
"""
import math
import time

import numba as nb
import numpy as np

OFFSET_REL = 2.0 ** -16
NO_HIT = -1


class Accel:
    """Closest-hit and occlusion queries over a scene's triangles and spheres."""

    def __init__(self, arrays):
        self.n_tri = len(arrays.tri_v)
        self.sph = np.ascontiguousarray(arrays.sph)
        self.embree = None
        if self.n_tri:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            self.embree = rtcore_scene.EmbreeScene()
            TriangleMesh(self.embree, np.ascontiguousarray(arrays.tri_v, dtype=np.float32))
        tri_scale = np.abs(arrays.tri_v).max(axis=(1, 2)) if self.n_tri else np.zeros(0)
        sph_scale = (np.abs(self.sph[:, :3]).max(axis=1) + self.sph[:, 3]) if len(self.sph) else np.zeros(0)
        self.prim_eps = np.concatenate([tri_scale, sph_scale]) * OFFSET_REL + 1e-30
        self.rays_traced = 0
        self.seconds = 0.0  # wall time inside queries, spheres included (for profiling)
        self.embree_seconds = 0.0  # of which inside Embree

    def closest_hit(self, o, d):
        """t (inf on a miss), primitive (triangles first, then spheres; -1 on a miss), u, v barycentrics."""
        t0 = time.perf_counter()
        n = len(o)
        self.rays_traced += n
        t = np.full(n, np.inf)
        prim = np.full(n, NO_HIT, np.int32)
        u = np.zeros(n)
        v = np.zeros(n)
        if n and self.embree is not None:
            te = time.perf_counter()
            r = self.embree.run(o.astype(np.float32), d.astype(np.float32), output=1)
            self.embree_seconds += time.perf_counter() - te
            hit = r["primID"] >= 0
            prim[hit] = r["primID"][hit]
            t[hit] = r["tfar"][hit]
            u[hit] = r["u"][hit]
            v[hit] = r["v"][hit]
        if n and len(self.sph):
            _spheres_closest(o, d, self.sph, self.n_tri, t, prim)
        self.seconds += time.perf_counter() - t0
        return t, prim, u, v

    def occluded(self, o, d, tmax):
        """True where something lies on the segment o + s d, 0 < s < tmax."""
        t0 = time.perf_counter()
        n = len(o)
        self.rays_traced += n
        occ = np.zeros(n, np.bool_)
        if n and self.embree is not None:
            te = time.perf_counter()
            r = self.embree.run(o.astype(np.float32), d.astype(np.float32),
                                dists=np.minimum(tmax, 3e38).astype(np.float32), query="OCCLUDED")
            self.embree_seconds += time.perf_counter() - te
            occ = r >= 0
        if n and len(self.sph):
            _spheres_occluded(o, d, tmax, self.sph, occ)
        self.seconds += time.perf_counter() - t0
        return occ


@nb.njit(cache=True, inline="always")
def _sphere_t(ox, oy, oz, dx, dy, dz, s, tmax):
    """Nearest root of |o + t d - c| = r in (0, tmax), or -1 (d need not be unit)."""
    lx, ly, lz = ox - s[0], oy - s[1], oz - s[2]
    a = dx * dx + dy * dy + dz * dz
    b = lx * dx + ly * dy + lz * dz
    c = lx * lx + ly * ly + lz * lz - s[3] * s[3]
    disc = b * b - a * c
    if disc < 0.0:
        return -1.0
    q = math.sqrt(disc)
    # numerically stable pair of roots
    h = -(b + q) if b >= 0.0 else -(b - q)
    t1, t2 = h / a, (c / h if h != 0.0 else h / a)
    if t1 > t2:
        t1, t2 = t2, t1
    if 0.0 < t1 < tmax:
        return t1
    if 0.0 < t2 < tmax:
        return t2
    return -1.0


@nb.njit(cache=True, parallel=True)
def _spheres_closest(o, d, sph, first_id, t, prim):
    for i in nb.prange(o.shape[0]):
        for k in range(sph.shape[0]):
            ts = _sphere_t(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], sph[k], t[i])
            if ts > 0.0:
                t[i] = ts
                prim[i] = first_id + k


@nb.njit(cache=True, parallel=True)
def _spheres_occluded(o, d, tmax, sph, occ):
    for i in nb.prange(o.shape[0]):
        if occ[i]:
            continue
        for k in range(sph.shape[0]):
            if _sphere_t(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], sph[k], tmax[i]) > 0.0:
                occ[i] = True
                break
