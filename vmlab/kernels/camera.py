"""The camera: Mitsuba 3's perspective (a pinhole) and thinlens sensors, with box-filtered pixels,
near and far clip planes, their importance and pdfs.

cam = [position(3), forward(3), right(3), up(3), f, W, H, aperture radius, focus distance, near,
far] (vmlab/layout.py's C_* columns); f = W / (2 tan(fov/2)) puts the image plane where one pixel
has unit area, so the image-plane pdf of a pixel sample is 1 and the solid-angle pdf of a ray is
f^2 / cos^3 (SmallVCM Camera). Row 0 of the image is its top.

A thin lens (C_LENS > 0, Mitsuba's thinlens) starts each ray at a point uniform on its aperture
disc (area pdf 1 / (pi r^2), Shirley-Chiu's concentric map as Mitsuba's) aimed at the point where
the pinhole ray of the raster sample meets the focal plane, at depth C_FOCUS along the forward axis.
The focal plane's area element is (C_FOCUS / f)^2 times the image plane's, so given the lens point
the direction's solid-angle pdf is still f^2 / cos^3 (cos: the direction's with the forward axis),
and the importance is W_e = f^2 / cos^4 / (pi r^2) per pixel (pbrt-v3's PerspectiveCamera We with
a lens, Sec. 16.1.1). Both techniques that make the camera vertex, a camera ray and a light vertex's
connection to the camera (which draws its own lens point), draw it with that same density, so the
lens's area pdf cancels from every MIS ratio (VCM tech. rep., eqs. (31)-(33)) and the engine's
weights read the direction pdf alone, as for a pinhole; light tracing's contribution
W_e cos_lens / p_lens = f^2 / cos^3 is the pinhole's too.

Clipping is Mitsuba's: a point is seen only between the planes at depths C_NEAR and C_FAR along the
forward axis (not along the ray), and only what lies beyond the near plane can occlude it: a camera
ray starts on the near plane (camera_ray) and engine.camerapass.unclip restores its first segment
as traced from the lens; a connection to the camera ends at the near plane (clip_reach). A camera
with C_LENS = 0, C_NEAR = 0 and C_FAR = inf runs the pinhole's arithmetic unchanged.
"""

import math

import numba as nb
import numpy as np

from .._numba_cache import shared
from ..layout import C_F, C_FAR, C_FOCUS, C_FWD, C_H, C_LENS, C_NEAR, C_POS, C_RIGHT, C_UP, C_W
from .rng import D_LENS, D_PIXEL, rand
from .sampling import concentric_disc


def camera_array(camera, width, height):
    """camera: position, forward, up, fov (degrees along fov_axis: x (default), y, diagonal,
    smaller, larger, as Mitsuba's perspective sensor), optional right (a camera given by a
    to_world matrix, possibly mirrored: then up and right are used as given), optional
    aperture_radius (0: a pinhole) and focus_distance (Mitsuba's default: far_clip, else 1e4), and
    near_clip, far_clip (default 0 and inf: no clipping)."""
    pos = np.asarray(camera["position"], np.float64)
    fwd = np.asarray(camera["forward"], np.float64)
    fwd = fwd / np.linalg.norm(fwd)
    if "right" in camera:
        right = np.asarray(camera["right"], np.float64) / np.linalg.norm(camera["right"])
        up = np.asarray(camera["up"], np.float64) / np.linalg.norm(camera["up"])
    else:
        right = np.cross(fwd, np.asarray(camera["up"], np.float64))
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
    extent = {
        "x": width,
        "y": height,
        "diagonal": math.hypot(width, height),
        "smaller": min(width, height),
        "larger": max(width, height),
    }[camera.get("fov_axis", "x")]
    f = extent / (2.0 * math.tan(math.radians(camera["fov"]) / 2.0))
    far = float(camera.get("far_clip", math.inf))
    lens = [
        float(camera.get("aperture_radius", 0.0)),
        float(camera.get("focus_distance", camera.get("far_clip", 1e4))),
        float(camera.get("near_clip", 0.0)),
        far,
    ]
    return np.concatenate([pos, fwd, right, up, [f, width, height], lens])


def clips(cam):
    """Whether the camera has a near or far clip plane (its first camera segments need unclip)."""
    return cam[C_NEAR] > 0.0 or cam[C_FAR] < math.inf


@nb.njit(cache=True, inline="always")
def primary_ray(cam, x, y):
    """Unit direction through raster point (x, y) (continuous pixel coordinates)."""
    f = cam[C_F]
    a = x - 0.5 * cam[C_W]
    b = 0.5 * cam[C_H] - y
    dx = cam[C_FWD] * f + cam[C_RIGHT] * a + cam[C_UP] * b
    dy = cam[C_FWD + 1] * f + cam[C_RIGHT + 1] * a + cam[C_UP + 1] * b
    dz = cam[C_FWD + 2] * f + cam[C_RIGHT + 2] * a + cam[C_UP + 2] * b
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    return dx / n, dy / n, dz / n


@nb.njit(cache=True, inline="always")
def pixel_ray(cam, seed, iteration, p):
    """Primary ray of pixel p in an iteration: a uniformly jittered raster position (box filter).
    Returns the unit direction; the ray starts at cam[C_POS:C_POS + 3]."""
    w = int(cam[C_W])
    x = (p % w) + rand(seed, iteration, p, D_PIXEL)
    y = (p // w) + rand(seed, iteration, p, D_PIXEL + 1)
    return primary_ray(cam, x, y)


@nb.njit(cache=True, inline="always")
def pixel_at(cam, x, y):
    """The pixel that raster position (x, y) on the film falls in."""
    w, h = int(cam[C_W]), int(cam[C_H])
    return min(int(y), h - 1) * w + min(int(x), w - 1)


@nb.njit(cache=True, inline="always")
def ray_pdf_w(cam, dx, dy, dz):
    """Solid-angle pdf of the primary ray direction d: (f / cos)^2 / cos."""
    c = cam[C_FWD] * dx + cam[C_FWD + 1] * dy + cam[C_FWD + 2] * dz
    if c <= 0.0:
        return 0.0
    r = cam[C_F] / c
    return r * r / c


@shared
def world_to_raster(cam, px, py, pz):
    """(x, y, inside): raster position of a world point, and whether it falls on the film."""
    vx, vy, vz = px - cam[C_POS], py - cam[C_POS + 1], pz - cam[C_POS + 2]
    z = vx * cam[C_FWD] + vy * cam[C_FWD + 1] + vz * cam[C_FWD + 2]
    if z <= 0.0:
        return -1.0, -1.0, False
    f = cam[C_F]
    x = 0.5 * cam[C_W] + f * (vx * cam[C_RIGHT] + vy * cam[C_RIGHT + 1] + vz * cam[C_RIGHT + 2]) / z
    y = 0.5 * cam[C_H] - f * (vx * cam[C_UP] + vy * cam[C_UP + 1] + vz * cam[C_UP + 2]) / z
    inside = x >= 0.0 and y >= 0.0 and x < cam[C_W] and y < cam[C_H]
    return x, y, inside


@nb.njit(cache=True, inline="always")
def lens_point(cam, u1, u2):
    """The point of a thin lens's aperture disc that (u1, u2) map to, uniform over it (area pdf
    1 / (pi C_LENS^2))."""
    a, b = concentric_disc(u1, u2)
    a *= cam[C_LENS]
    b *= cam[C_LENS]
    return (
        cam[C_POS] + a * cam[C_RIGHT] + b * cam[C_UP],
        cam[C_POS + 1] + a * cam[C_RIGHT + 1] + b * cam[C_UP + 1],
        cam[C_POS + 2] + a * cam[C_RIGHT + 2] + b * cam[C_UP + 2],
    )


@nb.njit(cache=True, inline="always")
def depth(cam, px, py, pz):
    """A point's depth along the forward axis, from the lens plane."""
    return (
        (px - cam[C_POS]) * cam[C_FWD]
        + (py - cam[C_POS + 1]) * cam[C_FWD + 1]
        + (pz - cam[C_POS + 2]) * cam[C_FWD + 2]
    )


@nb.njit(cache=True, inline="always")
def camera_ray(cam, seed, iteration, p):
    """Primary ray (origin, unit direction) of pixel p in an iteration: pixel_ray's raster sample;
    through a thin lens from a point of the aperture (the numbers D_LENS) towards the focal plane;
    from the near clip plane when there is one."""
    dx, dy, dz = pixel_ray(cam, seed, iteration, p)
    ox, oy, oz = cam[C_POS], cam[C_POS + 1], cam[C_POS + 2]
    if cam[C_LENS] > 0.0:
        s = cam[C_FOCUS] / (dx * cam[C_FWD] + dy * cam[C_FWD + 1] + dz * cam[C_FWD + 2])
        fx, fy, fz = ox + s * dx, oy + s * dy, oz + s * dz  # on the focal plane
        ox, oy, oz = lens_point(
            cam, rand(seed, iteration, p, D_LENS), rand(seed, iteration, p, D_LENS + 1)
        )
        dx, dy, dz = fx - ox, fy - oy, fz - oz
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        dx, dy, dz = dx / n, dy / n, dz / n
    if cam[C_NEAR] > 0.0:
        t = cam[C_NEAR] / (dx * cam[C_FWD] + dy * cam[C_FWD + 1] + dz * cam[C_FWD + 2])
        ox, oy, oz = ox + t * dx, oy + t * dy, oz + t * dz
    return ox, oy, oz, dx, dy, dz


@nb.njit(cache=True, inline="always")
def lens_to_raster(cam, ex, ey, ez, px, py, pz):
    """(x, y, inside) of world point p seen from lens point e: where the ray from e through p meets
    the focal plane, on the film (world_to_raster for a pinhole)."""
    if cam[C_LENS] == 0.0:
        return world_to_raster(cam, px, py, pz)
    z = depth(cam, px, py, pz)
    if z <= 0.0:
        return -1.0, -1.0, False
    vx, vy, vz = px - ex, py - ey, pz - ez
    lx, ly, lz = ex - cam[C_POS], ey - cam[C_POS + 1], ez - cam[C_POS + 2]
    f = cam[C_F]
    a = (lx * cam[C_RIGHT] + ly * cam[C_RIGHT + 1] + lz * cam[C_RIGHT + 2]) / cam[C_FOCUS]
    b = (lx * cam[C_UP] + ly * cam[C_UP + 1] + lz * cam[C_UP + 2]) / cam[C_FOCUS]
    a += (vx * cam[C_RIGHT] + vy * cam[C_RIGHT + 1] + vz * cam[C_RIGHT + 2]) / z
    b += (vx * cam[C_UP] + vy * cam[C_UP + 1] + vz * cam[C_UP + 2]) / z
    x = 0.5 * cam[C_W] + f * a
    y = 0.5 * cam[C_H] - f * b
    inside = x >= 0.0 and y >= 0.0 and x < cam[C_W] and y < cam[C_H]
    return x, y, inside


@nb.njit(cache=True, inline="always")
def clip_reach(cam, px, py, pz, dist):
    """How much of the segment of length dist from world point p to the lens can occlude it: up to
    the near clip plane; 0 where p lies outside the clip planes (it cannot be seen)."""
    z = depth(cam, px, py, pz)
    if z < cam[C_NEAR] or z > cam[C_FAR]:
        return 0.0
    return dist * (1.0 - cam[C_NEAR] / z)


@nb.njit(cache=True, inline="always")
def clip_span(cam, dx, dy, dz):
    """(near, far): the distances along a camera ray of unit direction d at which it crosses the
    clip planes."""
    c = dx * cam[C_FWD] + dy * cam[C_FWD + 1] + dz * cam[C_FWD + 2]
    return cam[C_NEAR] / c, cam[C_FAR] / c
