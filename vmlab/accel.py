"""Ray queries: the only module that knows how intersection is done.

Triangles go to Embree, called directly from numba kernels on every thread (embree.py);
analytic spheres are intersected in float64 in the same loops, the closest hit winning.
Two forms: batched queries over queued rays (`Accel.intersect`, `Accel.occluded`), and
`occluded_one`, an occlusion query a stage kernel makes itself where the shadow ray is
built (on a ray row of its own, `Accel.ray_rows`).

Self-intersection: spawned rays start offset along the geometric normal by
`OFFSET_REL` times the largest coordinate magnitude of the primitive they leave,
which bounds the float32 rounding error of Embree's vertices and the ray origin
(pbrt-v4, Sec. 6.8.6 uses the same reasoning with tighter bounds).
"""
import math
import threading
import time

import numba as nb
import numpy as np

from . import embree
from .parallel import parallel_for

OFFSET_REL = 2.0 ** -16
NO_HIT = -1


class Accel:
    """Closest-hit and occlusion queries over a scene's triangles and spheres."""

    def __init__(self, arrays):
        self.n_tri = len(arrays.tri_v)
        self.sph = np.ascontiguousarray(arrays.sph)
        self.scene = embree.EmbreeScene(arrays.tri_v) if self.n_tri else None  # owns the RTCScene
        self.handle = self.scene.handle if self.scene is not None else 0  # what kernels take (0: no triangles)
        self._local = threading.local()  # ray rows per Python thread (Dask workers may share an Accel)
        tri_scale = np.abs(arrays.tri_v).max(axis=(1, 2)) if self.n_tri else np.zeros(0)
        sph_scale = (np.abs(self.sph[:, :3]).max(axis=1) + self.sph[:, 3]) if len(self.sph) else np.zeros(0)
        self.prim_eps = np.concatenate([tri_scale, sph_scale]) * OFFSET_REL + 1e-30
        self.rays_traced = 0
        self.seconds = 0.0  # wall time inside the batched queries, spheres included (for profiling)

    def ray_rows(self, n):
        """This thread's Embree ray rows (RTCRayHit structs), at least n; grown geometrically, reused."""
        rays = getattr(self._local, "rays", None)
        if rays is None or len(rays) < n:
            size = max(n, 2 * len(rays)) if rays is not None else n
            rays = self._local.rays = np.zeros((size, embree.STRIDE), np.float32)
        return rays

    def closest_hit(self, o, d):
        """t (inf on a miss), primitive (triangles first, then spheres; -1 on a miss), u, v barycentrics."""
        n = len(o)
        t, prim, u, v = np.empty(n), np.empty(n, np.int32), np.empty(n), np.empty(n)
        self.intersect(o, d, np.arange(n, dtype=np.int64), t, prim, u, v)
        return t, prim, u, v

    def intersect(self, o, d, rows, t, prim, u, v):
        """closest_hit of the rays o[i], d[i] for i in rows, written to t[i], prim[i], u[i], v[i]."""
        t0 = time.perf_counter()
        n = len(rows)
        self.rays_traced += n
        if n:
            parallel_for(_closest, n, self.handle, self.ray_rows(n), rows, o, d, self.sph, self.n_tri, t, prim, u, v)
        self.seconds += time.perf_counter() - t0

    def occluded(self, o, d, tmax):
        """True where something lies on the segment o + s d, 0 < s < tmax; rows with tmax <= 0 are
        not traced (False), so callers mark "no ray" without compacting."""
        t0 = time.perf_counter()
        n = len(o)
        occ = np.zeros(n, np.bool_)
        if n:
            self.rays_traced += sum(parallel_for(_occluded, n, self.handle, self.ray_rows(n), o, d, tmax, self.sph,
                                                 occ))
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



@nb.njit(cache=True, inline="always")
def occluded_one(scene, rays, bits, address, slot, sph, ox, oy, oz, dx, dy, dz, tmax):
    """True if something lies on o + s d, 0 < s < tmax: Embree's triangles (scene != 0) on ray
    row `slot` (the caller's own), then the spheres. For stage kernels that trace their own
    shadow rays; bits = rays.view(np.uint32) and address = rays.ctypes.data, taken once per
    kernel call."""
    if scene != 0:
        embree.set_ray(rays, bits, slot, ox, oy, oz, dx, dy, dz, min(tmax, 3e38))
        embree.occlude(scene, address, slot)
        if rays[slot, 8] == -np.inf:  # Embree's mark of an occluded ray
            return True
    for s in range(sph.shape[0]):
        if _sphere_t(ox, oy, oz, dx, dy, dz, sph[s], tmax) > 0.0:
            return True
    return False


@nb.njit(cache=True, nogil=True)
def _closest(lo, hi, scene, rays, rows, o, d, sph, n_tri, t, prim, u, v):
    """Closest hits of rays rows[lo:hi]: Embree's triangles (scene != 0), then spheres in float64."""
    bits = rays.view(np.uint32)
    address = rays.ctypes.data
    for k in range(lo, hi):
        i = rows[k]
        t[i], prim[i], u[i], v[i] = np.inf, NO_HIT, 0.0, 0.0
        if scene != 0:
            embree.set_ray(rays, bits, k, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], np.inf)
            embree.intersect(scene, address, k)
            if bits[k, 18] != embree.INVALID:
                t[i], prim[i], u[i], v[i] = rays[k, 8], bits[k, 17], rays[k, 15], rays[k, 16]
        for s in range(sph.shape[0]):
            ts = _sphere_t(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], sph[s], t[i])
            if ts > 0.0:
                t[i] = ts
                prim[i] = n_tri + s


@nb.njit(cache=True, nogil=True)
def _occluded(lo, hi, scene, rays, o, d, tmax, sph, occ):
    """occ[i] = occluded_one(ray i) for lo <= i < hi with tmax[i] > 0. Returns the rays traced."""
    bits = rays.view(np.uint32)
    address = rays.ctypes.data
    traced = 0
    for i in range(lo, hi):
        if tmax[i] > 0.0:
            traced += 1
            occ[i] = occluded_one(scene, rays, bits, address, i, sph, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1],
                                  d[i, 2], tmax[i])
    return traced
