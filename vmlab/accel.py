"""Ray queries: the only module that knows how intersection is done.

Triangles go to Embree: by default called directly from numba kernels, so both cores
trace (embree.py), or through embreex's single-threaded batched `run` (backend
"embreex", kept as a cross-check). Analytic spheres are intersected in float64 in the
same kernels, the closest hit winning. Callers pass structure-of-arrays rays and get
arrays back.

Self-intersection: spawned rays start offset along the geometric normal by
`OFFSET_REL` times the largest coordinate magnitude of the primitive they leave,
which bounds the float32 rounding error of Embree's vertices and the ray origin
(pbrt-v4, Sec. 6.8.6 uses the same reasoning with tighter bounds).
"""
import math
import os
import threading
import time

import numba as nb
import numpy as np

from . import embree
from .errors import VmlabError
from .parallel import parallel_for

OFFSET_REL = 2.0 ** -16
NO_HIT = -1
BACKENDS = ("direct", "embreex")


class Accel:
    """Closest-hit and occlusion queries over a scene's triangles and spheres."""

    def __init__(self, arrays, backend=None):
        backend = backend or os.environ.get("VMLAB_EMBREE", "direct")
        if backend not in BACKENDS:
            raise VmlabError(f"VMLAB_EMBREE: unknown Embree backend {backend!r}; allowed: {', '.join(BACKENDS)}")
        self.backend = backend
        self.n_tri = len(arrays.tri_v)
        self.sph = np.ascontiguousarray(arrays.sph)
        self.embree = None  # embreex scene
        self.scene = None  # direct: EmbreeScene (owns the RTCScene)
        self._local = threading.local()  # Embree's ray rows, per Python thread (Dask workers may share an Accel)
        if self.n_tri and backend == "direct":
            from .embree import EmbreeScene

            self.scene = EmbreeScene(arrays.tri_v)
        elif self.n_tri:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            self.embree = rtcore_scene.EmbreeScene()
            TriangleMesh(self.embree, np.ascontiguousarray(arrays.tri_v, dtype=np.float32))
        tri_scale = np.abs(arrays.tri_v).max(axis=(1, 2)) if self.n_tri else np.zeros(0)
        sph_scale = (np.abs(self.sph[:, :3]).max(axis=1) + self.sph[:, 3]) if len(self.sph) else np.zeros(0)
        self.prim_eps = np.concatenate([tri_scale, sph_scale]) * OFFSET_REL + 1e-30
        self.rays_traced = 0
        self.seconds = 0.0  # wall time inside queries, spheres included (for profiling)

    def _ray_buffer(self, n):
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
        if self.embree is None:
            if n:
                handle = self.scene.handle if self.scene is not None else 0
                parallel_for(_closest, n, handle, self._ray_buffer(n), rows, o, d, self.sph, self.n_tri, t, prim, u, v)
        elif n:
            r = self.embree.run(o[rows].astype(np.float32), d[rows].astype(np.float32), output=1)
            hit = r["primID"] >= 0
            t[rows] = np.where(hit, r["tfar"], np.inf)
            prim[rows] = np.where(hit, r["primID"], NO_HIT)
            u[rows] = np.where(hit, r["u"], 0.0)
            v[rows] = np.where(hit, r["v"], 0.0)
            if len(self.sph):
                parallel_for(_closest, n, 0, self._ray_buffer(0), rows, o, d, self.sph, self.n_tri, t, prim, u, v)
        self.seconds += time.perf_counter() - t0

    def occluded(self, o, d, tmax):
        """True where something lies on the segment o + s d, 0 < s < tmax; rows with tmax <= 0 are
        not traced (False), so callers mark "no ray" without compacting."""
        t0 = time.perf_counter()
        n = len(o)
        occ = np.zeros(n, np.bool_)
        if self.embree is None:
            if n:
                handle = self.scene.handle if self.scene is not None else 0
                traced = parallel_for(_occluded, n, handle, self._ray_buffer(n), o, d, tmax, self.sph, occ)
                self.rays_traced += sum(traced)
        elif n:
            q = np.flatnonzero(tmax > 0.0)
            self.rays_traced += len(q)
            r = self.embree.run(o[q].astype(np.float32), d[q].astype(np.float32),
                                dists=np.minimum(tmax[q], 3e38).astype(np.float32), query="OCCLUDED")
            occ[q] = r >= 0
            if len(self.sph):
                parallel_for(_occluded, n, 0, self._ray_buffer(0), o, d, tmax, self.sph, occ)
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



@nb.njit(cache=True, nogil=True)
def _closest(lo, hi, scene, rays, rows, o, d, sph, n_tri, t, prim, u, v):
    """Closest hits of rays rows[lo:hi]: Embree's triangles (scene != 0), then spheres in float64
    (when scene == 0 and there are triangles, t and prim already hold embreex's answer)."""
    bits = rays.view(np.uint32)
    address = rays.ctypes.data
    for k in range(lo, hi):
        i = rows[k]
        if scene != 0:
            embree.set_ray(rays, bits, k, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], np.inf)
            embree.intersect(scene, address, k)
            if bits[k, 18] != embree.INVALID:
                t[i], prim[i], u[i], v[i] = rays[k, 8], bits[k, 17], rays[k, 15], rays[k, 16]
            else:
                t[i], prim[i], u[i], v[i] = np.inf, NO_HIT, 0.0, 0.0
        elif n_tri == 0:
            t[i], prim[i], u[i], v[i] = np.inf, NO_HIT, 0.0, 0.0
        for s in range(sph.shape[0]):
            ts = _sphere_t(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], sph[s], t[i])
            if ts > 0.0:
                t[i] = ts
                prim[i] = n_tri + s


@nb.njit(cache=True, nogil=True)
def _occluded(lo, hi, scene, rays, o, d, tmax, sph, occ):
    """occ[i] |= something on the open segment (0, tmax[i]) for lo <= i < hi with tmax[i] > 0:
    Embree's triangles (scene != 0), then spheres. Returns the number of rays traced."""
    bits = rays.view(np.uint32)
    address = rays.ctypes.data
    traced = 0
    for i in range(lo, hi):
        if tmax[i] <= 0.0:
            continue
        traced += 1
        if scene != 0 and not occ[i]:
            embree.set_ray(rays, bits, i, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], min(tmax[i], 3e38))
            embree.occlude(scene, address, i)
            occ[i] = rays[i, 8] == -np.inf
        if occ[i]:
            continue
        for s in range(sph.shape[0]):
            if _sphere_t(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], sph[s], tmax[i]) > 0.0:
                occ[i] = True
                break
    return traced
