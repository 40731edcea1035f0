"""Eye light (`el`): a fast preview, |cos| times the total albedo at the first hit; lights show
their radiance.

An integrator of its own: one primary ray per pixel (the camera pass's kernels.camera.camera_ray),
one batch of closest hits, one shading stage; no light paths, no MIS."""

import numpy as np

from ..kernels import lights
from ..kernels.camera import camera_ray, clips
from ..layout import M_KD, M_KM, M_KS
from ..parallel import parallel_for, stage
from .camerapass import unclip
from .common import surface
from .state import path_state


@stage
def eye_rays(lo, hi, camera, params, paths):
    for p in range(lo, hi):
        ox, oy, oz, dx, dy, dz = camera_ray(camera, params.seed, params.iteration, p)
        paths.o[p, 0], paths.o[p, 1], paths.o[p, 2] = ox, oy, oz
        paths.d[p, 0], paths.d[p, 1], paths.d[p, 2] = dx, dy, dz


@stage
def eye_shade(lo, hi, scene, paths, film):
    for p in range(lo, hi):
        dx, dy, dz = paths.d[p, 0], paths.d[p, 1], paths.d[p, 2]
        if paths.prim[p] < 0:
            bg = scene.background[0]
            if bg >= 0:
                r, g, b, _, _ = lights.radiance(
                    scene, bg, paths.o[p, 0], paths.o[p, 1], paths.o[p, 2], dx, dy, dz, paths.t[p]
                )
                film.sum[p, 0] += r
                film.sum[p, 1] += g
                film.sum[p, 2] += b
            continue
        px, py, pz, nx, ny, nz, m, light = surface(
            scene,
            paths.prim[p],
            (paths.o[p, 0], paths.o[p, 1], paths.o[p, 2]),
            (dx, dy, dz),
            paths.t[p],
            paths.u[p],
            paths.v[p],
        )
        light = lights.hit_light(scene, paths.prim[p], light)
        if light >= 0:
            r, g, b, _, _ = lights.radiance(
                scene, light, paths.o[p, 0], paths.o[p, 1], paths.o[p, 2], dx, dy, dz, paths.t[p]
            )
            film.sum[p, 0] += r
            film.sum[p, 1] += g
            film.sum[p, 2] += b
            continue
        c = abs(nx * dx + ny * dy + nz * dz)
        for k in range(3):
            film.sum[p, k] += c * (
                scene.mats[m, M_KD + k] + scene.mats[m, M_KS + k] + scene.mats[m, M_KM + k]
            )


def trace_eye_light(accel, sc, cam, prm, film):
    n = prm.n_pixels
    ps = path_state(n)
    parallel_for(eye_rays, n, cam, prm, ps)
    rows = np.arange(n, dtype=np.int64)
    accel.trace(rows, ps)
    if clips(cam):
        parallel_for(unclip, n, cam, rows, ps)
    parallel_for(eye_shade, n, sc, ps, film)
