"""Ray queries: the only module that knows how intersection is done.

Triangles go to Embree, called directly from numba kernels on every thread (embree.py);
analytic spheres are intersected in float64 in the same loops, the closest hit winning.
Engine code sees one door: `Accel.query(n)` gives a stage kernel a `RayQuery` (the
scene handle, ray rows, spheres and spawn offsets, as one argument), and the kernel
asks `closest_one` / `occluded_one` / `spawn` of it; batched forms (`Accel.trace`,
`Accel.intersect`, `Accel.occluded`) run the same queries over queued rays. Every
ray is counted where it is traced (`Accel.rays_traced`).

Self-intersection: spawned rays start offset along the geometric normal by
`OFFSET_REL` times the largest coordinate magnitude of the primitive they leave,
which bounds the float32 rounding error of Embree's vertices and the ray origin
(pbrt-v4, Sec. 6.8.6 uses the same reasoning with tighter bounds). A shadow ray between
two points aims from its offset origin at its (offset) end and is that long: ending it at the
end's projection onto the unshifted direction instead can pass the end's surface (between
facing parallel surfaces at oblique angles) and occlude the ray on that surface itself.
"""

import math
import threading
import time
from collections import namedtuple

import numba as nb
import numpy as np

from . import embree
from .parallel import parallel_for, stage

OFFSET_REL = 2.0**-16
NO_HIT = -1


RayQuery = namedtuple(
    "RayQuery",
    [
        "scene",  # RTCScene pointer (0: no triangles)
        "rays",  # (n, embree.STRIDE) float32 RTCRayHit rows; a stage kernel uses
        # row `slot` = its queue row
        "bits",  # the same rows as uint32 (ids, flags)
        "address",  # their address, for Embree
        "sph",  # (S, 4) analytic spheres: centre, radius
        "n_tri",  # primitives 0 .. n_tri - 1 are triangles, then the spheres
        "eps",  # (n_tri + S,) spawn offset of each primitive (see the module docstring)
        "traced",  # (n, 2) int64 rays traced per slot, closest-hit (column CLOSEST) and occlusion
        # (OCCLUDED) apart (each slot is written by one thread only; vmlab.parallel reads the
        # rows a chunk wrote to count rays per stage kernel for `vmlab bench`)
    ],
)
CLOSEST, OCCLUDED = 0, 1  # the columns of RayQuery.traced


class Accel:
    """Closest-hit and occlusion queries over a scene's triangles and spheres."""

    def __init__(self, arrays):
        self.n_tri = len(arrays.tri_v)
        self.sph = np.ascontiguousarray(arrays.sph)
        self.scene = embree.EmbreeScene(arrays.tri_v) if self.n_tri else None  # owns the RTCScene
        self.handle = (
            self.scene.handle if self.scene is not None else 0
        )  # what kernels take (0: no triangles)
        self._local = (
            threading.local()
        )  # ray rows per Python thread (Dask workers may share an Accel)
        self._lock = threading.Lock()
        self._counters = []  # every thread's `traced` array, summed by rays_traced
        self._folded = np.zeros(2, np.int64)  # rays counted in counters since dropped
        tri_scale = np.abs(arrays.tri_v).max(axis=(1, 2)) if self.n_tri else np.zeros(0)
        sph_scale = (
            (np.abs(self.sph[:, :3]).max(axis=1) + self.sph[:, 3]) if len(self.sph) else np.zeros(0)
        )
        self.prim_eps = np.concatenate([tri_scale, sph_scale]) * OFFSET_REL + 1e-30
        self.seconds = 0.0  # wall time inside the batched queries, spheres included (for profiling)

    def query(self, n):
        """A RayQuery with n ray rows of this thread's own, for a stage kernel over n queue rows."""
        loc = self._local
        rays = getattr(loc, "rays", None)
        if rays is None or len(rays) < n:
            size = max(n, 2 * len(rays)) if rays is not None else n
            with self._lock:
                if rays is not None:
                    self._folded = self._folded + loc.traced.sum(axis=0)
                    self._counters.remove(loc.traced)
                loc.rays = np.zeros((size, embree.STRIDE), np.float32)
                loc.traced = np.zeros((size, 2), np.int64)
                self._counters.append(loc.traced)
        return RayQuery(
            self.handle,
            loc.rays,
            loc.rays.view(np.uint32),
            loc.rays.ctypes.data,
            self.sph,
            self.n_tri,
            self.prim_eps,
            loc.traced,
        )

    @property
    def rays_traced(self):
        """Every ray traced so far: batched queries and the ones stage kernels traced themselves."""
        return int(self.rays_traced_apart.sum())

    @property
    def rays_traced_apart(self):
        """rays_traced as (closest-hit, occlusion) rays, an int64 array."""
        with self._lock:
            return self._folded + sum(
                (c.sum(axis=0) for c in self._counters), np.zeros(2, np.int64)
            )

    def closest_hit(self, o, d):
        """t (inf on a miss), primitive (triangles first, then spheres; -1 on a miss), u, v
        barycentrics."""
        n = len(o)
        t, prim, u, v = np.empty(n), np.empty(n, np.int32), np.empty(n), np.empty(n)
        self.intersect(o, d, np.arange(n, dtype=np.int64), t, prim, u, v)
        return t, prim, u, v

    def intersect(self, o, d, rows, t, prim, u, v):
        """closest_hit of the rays o[i], d[i] for i in rows, written to t[i],
        prim[i], u[i], v[i]."""
        t0 = time.perf_counter()
        n = len(rows)
        if n:
            parallel_for(_closest, n, self.query(n), rows, o, d, t, prim, u, v)
        self.seconds += time.perf_counter() - t0

    def trace_stage(self, rows, ps):
        """trace() as a stage for parallel.parallel_stages: (kernel, *args); count_seconds adds its
        time."""
        return (_closest, self.query(len(rows)), rows, ps.o, ps.d, ps.t, ps.prim, ps.u, ps.v)

    def count_seconds(self, kernel_seconds):
        """Add the batched queries' share of a parallel_stages call ({kernel: seconds}) to
        self.seconds."""
        self.seconds += kernel_seconds.get(_closest.__name__, 0.0)

    def trace(self, rows, ps):
        """The closest hits of the sub-paths `rows` of PathState ps (its o, d), into its
        t, prim, u, v."""
        self.intersect(ps.o, ps.d, rows, ps.t, ps.prim, ps.u, ps.v)

    def embree_rate(self, o, d, tfar, occlusion=False, repeats=3):
        """Rays per second of Embree alone on the rays o[i] + s d[i], 0 < s < tfar[i] ((n, 3),
        (n, 3), (n,) arrays): the rtcIntersect1 (or, with occlusion, rtcOccluded1) calls the stage
        kernels make, here over one batch in parallel_for on threads() threads with nothing else in
        the loop (the rays are written to their RTCRayHit rows before the clock starts, the
        spheres are not tested); the best of `repeats` passes, each on a fresh copy of the rows.
        None without triangles. For `vmlab bench`'s raw rate (docs/performance.md)."""
        n = len(o)
        if self.scene is None or n == 0:
            return None
        rows = np.zeros((n, embree.STRIDE), np.float32)
        rows[:, 0:3], rows[:, 4:7], rows[:, 8] = o, d, np.minimum(tfar, 3e38)
        bits = rows.view(np.uint32)
        bits[:, 9] = bits[:, 17] = bits[:, 18] = bits[:, 19] = embree.INVALID  # as set_ray
        kernel = _embree_occluded if occlusion else _embree_closest
        best = np.inf
        for _ in range(repeats):
            fresh = rows.copy()
            t0 = time.perf_counter()
            parallel_for(kernel, n, self.handle, fresh.ctypes.data)
            best = min(best, time.perf_counter() - t0)
        return n / best

    def occluded(self, o, d, tmax):
        """True where something lies on the segment o + s d, 0 < s < tmax; rows with tmax <= 0 are
        not traced (False), so callers mark "no ray" without compacting."""
        t0 = time.perf_counter()
        n = len(o)
        occ = np.zeros(n, np.bool_)
        if n:
            parallel_for(_occluded, n, self.query(n), o, d, tmax, occ)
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
def offset(p, n, eps, w):
    """Point p moved by eps along the normal n, to the side direction w leaves toward (p, n, w:
    3-tuples)."""
    px, py, pz = p
    nx, ny, nz = n
    wx, wy, wz = w
    if nx * wx + ny * wy + nz * wz < 0.0:
        eps = -eps
    return px + eps * nx, py + eps * ny, pz + eps * nz


@nb.njit(cache=True, inline="always")
def spawn(ray_query, prim, p, n, w):
    """Origin of a ray leaving point p of primitive prim (normal n) in direction w: p moved by the
    primitive's offset along n, to the side w leaves toward (p, n, w: 3-tuples)."""
    return offset(p, n, ray_query.eps[prim], w)


@nb.njit(cache=True, inline="always")
def occluded_one(ray_query, slot, ox, oy, oz, dx, dy, dz, tmax):
    """True if something lies on o + s d, 0 < s < tmax: Embree's triangles on ray row `slot`
    (the caller's own), then the spheres. Counts the ray in ray_query.traced[slot, OCCLUDED]."""
    ray_query.traced[slot, OCCLUDED] += 1
    if ray_query.scene != 0:
        embree.set_ray(
            ray_query.rays, ray_query.bits, slot, ox, oy, oz, dx, dy, dz, min(tmax, 3e38)
        )
        embree.occlude(ray_query.scene, ray_query.address, slot)
        if ray_query.rays[slot, 8] == -np.inf:  # Embree's mark of an occluded ray
            return True
    for s in range(ray_query.sph.shape[0]):
        if _sphere_t(ox, oy, oz, dx, dy, dz, ray_query.sph[s], tmax) > 0.0:
            return True
    return False


@nb.njit(cache=True, inline="always")
def closest_one(ray_query, slot, ox, oy, oz, dx, dy, dz):
    """(t, prim, u, v) of the closest hit along o + s d, s > 0 (inf, NO_HIT, 0, 0 on a miss):
    Embree's triangles on ray row `slot`, then the spheres in float64. Counts the ray in
    ray_query.traced[slot, CLOSEST]."""
    ray_query.traced[slot, CLOSEST] += 1
    t, prim, u, v = np.inf, NO_HIT, 0.0, 0.0
    if ray_query.scene != 0:
        embree.set_ray(ray_query.rays, ray_query.bits, slot, ox, oy, oz, dx, dy, dz, np.inf)
        embree.intersect(ray_query.scene, ray_query.address, slot)
        if ray_query.bits[slot, 18] != embree.INVALID:
            t, prim, u, v = (
                np.float64(ray_query.rays[slot, 8]),
                np.int64(ray_query.bits[slot, 17]),
                np.float64(ray_query.rays[slot, 15]),
                np.float64(ray_query.rays[slot, 16]),
            )
    for s in range(ray_query.sph.shape[0]):
        ts = _sphere_t(ox, oy, oz, dx, dy, dz, ray_query.sph[s], t)
        if ts > 0.0:
            t = ts
            prim = ray_query.n_tri + s
    return t, prim, u, v


@stage
def _closest(lo, hi, ray_query, rows, o, d, t, prim, u, v):
    """Closest hits of rays rows[lo:hi], written at their rows."""
    for k in range(lo, hi):
        i = rows[k]
        t[i], prim[i], u[i], v[i] = closest_one(
            ray_query, k, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2]
        )


@stage
def _occluded(lo, hi, ray_query, o, d, tmax, occ):
    """occ[i] = occluded_one(ray i) for lo <= i < hi with tmax[i] > 0."""
    for i in range(lo, hi):
        if tmax[i] > 0.0:
            occ[i] = occluded_one(
                ray_query, i, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], tmax[i]
            )


@stage
def _embree_closest(lo, hi, scene, address):
    """rtcIntersect1 on ray rows lo .. hi - 1 at `address`, and nothing else (Accel.embree_rate)."""
    for i in range(lo, hi):
        embree.intersect(scene, address, i)


@stage
def _embree_occluded(lo, hi, scene, address):
    """rtcOccluded1 on ray rows lo .. hi - 1 at `address`, and nothing else (Accel.embree_rate)."""
    for i in range(lo, hi):
        embree.occlude(scene, address, i)
