"""Eye light (`el`): a fast preview, |cos| times the total albedo at the first hit; lights show their radiance."""
import numba as nb
import numpy as np

from ..kernels import lights
from ..kernels.camera import primary_ray
from ..kernels.rng import rand
from ..scene.scene import M_KD, M_KM, M_KS
from ..parallel import parallel_for
from .common import surface


@nb.njit(cache=True, nogil=True)
def eye_rays(lo, hi, cam, prm, o, d):
    w = int(cam[13])
    for p in range(lo, hi):
        dx, dy, dz = primary_ray(cam, (p % w) + rand(prm.seed, prm.iteration, p, 0),
                                 (p // w) + rand(prm.seed, prm.iteration, p, 1))
        o[p, 0], o[p, 1], o[p, 2] = cam[0], cam[1], cam[2]
        d[p, 0], d[p, 1], d[p, 2] = dx, dy, dz


@nb.njit(cache=True, nogil=True)
def eye_shade(lo, hi, sc, o, d, t, prim, u, v, film):
    for p in range(lo, hi):
        dx, dy, dz = d[p, 0], d[p, 1], d[p, 2]
        if prim[p] < 0:
            bg = sc.background[0]
            if bg >= 0:
                r, g, b, _, _ = lights.radiance(sc.lights, sc.bounds, bg, dx, dy, dz)
                film[p, 0] += r
                film[p, 1] += g
                film[p, 2] += b
            continue
        px, py, pz, nx, ny, nz, m, light = surface(sc, prim[p], o[p, 0], o[p, 1], o[p, 2], dx, dy, dz, t[p],
                                                   u[p], v[p])
        if light >= 0:
            r, g, b, _, _ = lights.radiance(sc.lights, sc.bounds, light, dx, dy, dz)
            film[p, 0] += r
            film[p, 1] += g
            film[p, 2] += b
            continue
        c = abs(nx * dx + ny * dy + nz * dz)
        for k in range(3):
            film[p, k] += c * (sc.mats[m, M_KD + k] + sc.mats[m, M_KS + k] + sc.mats[m, M_KM + k])


def trace_eye_light(accel, sc, cam, prm, film):
    n = prm.n_pixels
    o, d = np.empty((n, 3)), np.empty((n, 3))
    parallel_for(eye_rays, n, cam, prm, o, d)
    t, prim, u, v = accel.closest_hit(o, d)
    parallel_for(eye_shade, n, sc, o, d, t, prim, u, v, film)
