"""Eye light (`el`): a fast preview, |cos| times the total albedo at the first hit; lights show
their radiance.

An integrator of its own: one primary ray per pixel (the camera pass's kernels.camera.pixel_ray),
one batch of closest hits, one shading stage; no light paths, no MIS."""

import numpy as np

from ..kernels import lights
from ..kernels.camera import C_POS, pixel_ray
from ..parallel import parallel_for, stage
from ..scene.scene import M_KD, M_KM, M_KS
from .common import surface
from .state import path_state


@stage
def eye_rays(lo, hi, cam, prm, ps):
    for p in range(lo, hi):
        ps.d[p, 0], ps.d[p, 1], ps.d[p, 2] = pixel_ray(cam, prm.seed, prm.iteration, p)
        ps.o[p, 0], ps.o[p, 1], ps.o[p, 2] = cam[C_POS], cam[C_POS + 1], cam[C_POS + 2]


@stage
def eye_shade(lo, hi, sc, ps, film):
    for p in range(lo, hi):
        dx, dy, dz = ps.d[p, 0], ps.d[p, 1], ps.d[p, 2]
        if ps.prim[p] < 0:
            bg = sc.background[0]
            if bg >= 0:
                r, g, b, _, _ = lights.radiance(
                    sc, bg, ps.o[p, 0], ps.o[p, 1], ps.o[p, 2], dx, dy, dz, ps.t[p]
                )
                film.sum[p, 0] += r
                film.sum[p, 1] += g
                film.sum[p, 2] += b
            continue
        px, py, pz, nx, ny, nz, m, light = surface(
            sc,
            ps.prim[p],
            (ps.o[p, 0], ps.o[p, 1], ps.o[p, 2]),
            (dx, dy, dz),
            ps.t[p],
            ps.u[p],
            ps.v[p],
        )
        light = lights.hit_light(sc, ps.prim[p], light)
        if light >= 0:
            r, g, b, _, _ = lights.radiance(
                sc, light, ps.o[p, 0], ps.o[p, 1], ps.o[p, 2], dx, dy, dz, ps.t[p]
            )
            film.sum[p, 0] += r
            film.sum[p, 1] += g
            film.sum[p, 2] += b
            continue
        c = abs(nx * dx + ny * dy + nz * dz)
        for k in range(3):
            film.sum[p, k] += c * (
                sc.mats[m, M_KD + k] + sc.mats[m, M_KS + k] + sc.mats[m, M_KM + k]
            )


def trace_eye_light(accel, sc, cam, prm, film):
    n = prm.n_pixels
    ps = path_state(n)
    parallel_for(eye_rays, n, cam, prm, ps)
    accel.trace(np.arange(n, dtype=np.int64), ps)
    parallel_for(eye_shade, n, sc, ps, film)
