"""Pinhole camera with box-filtered pixels, its importance and pdfs.

cam = [position(3), forward(3), right(3), up(3), f, W, H] (vmlab/layout.py's C_* columns);
f = W / (2 tan(fov/2)) puts the image plane where one pixel has unit area, so the image-plane pdf
of a pixel sample is 1 and the solid-angle pdf of a ray is f^2 / cos^3 (SmallVCM Camera).
Row 0 of the image is its top.
"""

import math

import numba as nb
import numpy as np

from .._numba_cache import shared
from ..layout import C_F, C_FWD, C_H, C_POS, C_RIGHT, C_UP, C_W
from .rng import D_PIXEL, rand


def camera_array(camera, width, height):
    """camera: position, forward, up, fov (degrees along fov_axis: x (default), y, diagonal,
    smaller, larger, as Mitsuba's perspective sensor), optional right (a camera given by a
    to_world matrix, possibly mirrored: then up and right are used as given)."""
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
    return np.concatenate([pos, fwd, right, up, [f, width, height]])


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
