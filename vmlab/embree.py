"""Embree 4 called directly: the library embreex ships, bound with ctypes (scene build)
and as numba external functions (queries), so several threads trace rays at once.

embreex's batched `run` loops over rays one by one while holding the GIL, so it uses
one core. Here `rtcIntersect1` / `rtcOccluded1` are ordinary C calls inside `nogil`
kernels that vmlab.parallel runs on every core: each thread traverses its own chunk of
rays, with no Python in between. The
RTCRayHit structs (Embree 4, rtcore_ray.h) live in a (n, 32) float32 array, one
128-byte (16-byte aligned) row per ray:

    0-2 org  3 tnear  4-6 dir  7 time  8 tfar  9 mask  10 id  11 flags      (RTCRay)
    12-14 Ng  15 u  16 v  17 primID  18 geomID  19 instID                 (RTCHit)

`occluded` uses the RTCRay part only; Embree sets tfar to -inf on a hit.
"""

import ctypes
import glob
import os

import numba as nb
import numpy as np
from numba import types

from ._numba_cache import shared

STRIDE = 32  # float32 slots per ray: 128 bytes, a multiple of Embree's 16-byte alignment
INVALID = 0xFFFFFFFF  # RTC_INVALID_GEOMETRY_ID
_FORMAT_FLOAT3, _FORMAT_UINT3 = 0x9003, 0x5003
_BUFFER_INDEX, _BUFFER_VERTEX = 0, 1
_GEOMETRY_TRIANGLE = 0

_lib = None


def library_path():
    """libembree4 from the embreex wheel (auditwheel puts it in embreex.libs beside the package)."""
    import embreex

    site = os.path.dirname(os.path.dirname(os.path.abspath(embreex.__file__)))
    found = sorted(
        glob.glob(os.path.join(site, "embreex.libs", "libembree4*"))
        + glob.glob(os.path.join(os.path.dirname(embreex.__file__), ".dylibs", "libembree4*"))
    )
    if not found:
        raise ImportError(f"no libembree4 shipped with embreex in {site}")
    return found[0]


def load():
    """Load libembree4 once: ctypes for building scenes, and its symbols for numba-compiled
    calls."""
    global _lib
    if _lib is None:
        import llvmlite.binding as llvm

        path = library_path()
        llvm.load_library_permanently(
            path
        )  # resolves rtcIntersect1 / rtcOccluded1 in compiled kernels
        lib = ctypes.CDLL(path)
        P = ctypes.c_void_p
        for name, res, args in [
            ("rtcNewDevice", P, [ctypes.c_char_p]),
            ("rtcNewScene", P, [P]),
            ("rtcNewGeometry", P, [P, ctypes.c_int]),
            ("rtcCommitGeometry", None, [P]),
            (
                "rtcSetSharedGeometryBuffer",
                None,
                [
                    P,
                    ctypes.c_int,
                    ctypes.c_uint,
                    ctypes.c_int,
                    P,
                    ctypes.c_size_t,
                    ctypes.c_size_t,
                    ctypes.c_size_t,
                ],
            ),
            ("rtcAttachGeometry", ctypes.c_uint, [P, P]),
            ("rtcReleaseGeometry", None, [P]),
            ("rtcCommitScene", None, [P]),
            ("rtcReleaseScene", None, [P]),
            ("rtcReleaseDevice", None, [P]),
            ("rtcGetDeviceError", ctypes.c_int, [P]),
        ]:
            f = getattr(lib, name)
            f.restype, f.argtypes = res, args
        _lib = lib
    return _lib


class EmbreeScene:
    """One triangle geometry (primID = row of tri_v); `handle` is the RTCScene pointer kernels
    take."""

    def __init__(self, tri_v):
        lib = load()
        n = len(tri_v)
        # Embree reads vertex buffers with 16-byte loads: pad the end
        # (rtcSetSharedGeometryBuffer docs)
        self._vertices = np.zeros(n * 9 + 4, np.float32)
        self._vertices[: n * 9] = np.asarray(tri_v, np.float32).reshape(-1)
        self._indices = np.arange(n * 3, dtype=np.uint32)
        self._device = lib.rtcNewDevice(None)
        self._scene = lib.rtcNewScene(self._device)
        geom = lib.rtcNewGeometry(self._device, _GEOMETRY_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(
            geom, _BUFFER_VERTEX, 0, _FORMAT_FLOAT3, self._vertices.ctypes.data, 0, 12, n * 3
        )
        lib.rtcSetSharedGeometryBuffer(
            geom, _BUFFER_INDEX, 0, _FORMAT_UINT3, self._indices.ctypes.data, 0, 12, n
        )
        lib.rtcCommitGeometry(geom)
        lib.rtcAttachGeometry(self._scene, geom)
        lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(self._scene)
        err = lib.rtcGetDeviceError(self._device)
        if err:
            raise RuntimeError(
                f"Embree could not build the scene of {n} triangles (RTCError {err})"
            )
        self.handle = self._scene

    def __del__(self):
        if _lib is not None and getattr(self, "_scene", None):
            _lib.rtcReleaseScene(self._scene)
            _lib.rtcReleaseDevice(self._device)
            self._scene = None


load()
_intersect1 = types.ExternalFunction(
    "rtcIntersect1", types.void(types.uintp, types.uintp, types.uintp)
)
_occluded1 = types.ExternalFunction(
    "rtcOccluded1", types.void(types.uintp, types.uintp, types.uintp)
)


@nb.njit(cache=True, inline="always")
def set_ray(rays, bits, i, ox, oy, oz, dx, dy, dz, tfar):
    r = rays[i]
    r[0], r[1], r[2], r[3] = ox, oy, oz, 0.0
    r[4], r[5], r[6], r[7] = dx, dy, dz, 0.0
    r[8] = tfar
    bits[i, 9] = INVALID  # mask: every geometry
    bits[i, 10] = 0
    bits[i, 11] = 0
    bits[i, 17] = INVALID
    bits[i, 18] = INVALID
    bits[i, 19] = INVALID


@shared
def intersect(scene, address, i):
    """rtcIntersect1 on row i of the ray array at `address`."""
    _intersect1(scene, address + nb.uintp(i) * nb.uintp(4 * STRIDE), nb.uintp(0))


@shared
def occlude(scene, address, i):
    """rtcOccluded1 on row i of the ray array at `address`."""
    _occluded1(scene, address + nb.uintp(i) * nb.uintp(4 * STRIDE), nb.uintp(0))
