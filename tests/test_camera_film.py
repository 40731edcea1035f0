"""The pinhole camera and the film against independent formulas.

- A ray through the image's horizontal edge makes half the field of view with the
  forward axis; world_to_raster inverts primary_ray.
- The solid-angle pdf of a primary ray, f^2 / cos^3 in units of one pixel's image-plane
  area, integrates over the image's solid angle to W H (Veach 1997, Sec. 10.1.1).
- Film averages over iterations; the sRGB preview follows IEC 61966-2-1.
"""

import math

import numpy as np
import pytest

from vmlab.film import Film, to_srgb8
from vmlab.kernels.camera import camera_array, primary_ray, ray_pdf_w, world_to_raster

CAM = {"position": [0.3, -2.0, 0.1], "forward": [0.1, 1.0, -0.05], "up": [0, 0, 1], "fov": 50.0}
W, H = 40, 30


def test_field_of_view_and_inverse():
    cam = camera_array(CAM, W, H)
    fwd = np.array(CAM["forward"]) / np.linalg.norm(CAM["forward"])
    for x in (0.0, W):
        d = np.array(primary_ray(cam, x, H / 2))
        assert math.degrees(math.acos(d @ fwd)) == pytest.approx(CAM["fov"] / 2, rel=1e-12)
    rng = np.random.default_rng(1)
    for x, y in rng.random((50, 2)) * [W, H]:
        d = np.array(primary_ray(cam, x, y))
        p = np.array(CAM["position"]) + 3.7 * d
        rx, ry, inside = world_to_raster(cam, *p)
        assert inside and rx == pytest.approx(x, abs=1e-9) and ry == pytest.approx(y, abs=1e-9)
    # row 0 is the top of the image
    assert np.array(primary_ray(cam, W / 2, 0.0))[2] > np.array(primary_ray(cam, W / 2, H))[2]


def test_primary_ray_pdf_integrates_to_the_pixel_count():
    cam = camera_array(CAM, W, H)
    # midpoint rule over the image plane, converted to solid angle: dw = cos^3 / f^2 dA
    n = 400
    xs, ys = (np.arange(n) + 0.5) / n * W, (np.arange(n) + 0.5) / n * H
    fwd = np.array(CAM["forward"]) / np.linalg.norm(CAM["forward"])
    f = W / (2 * math.tan(math.radians(CAM["fov"]) / 2))
    total = 0.0
    for y in ys:
        for x in xs[::20]:
            d = np.array(primary_ray(cam, x, y))
            c = d @ fwd
            total += ray_pdf_w(cam, *d) * c**3 / f**2 * (W / n * 20) * (H / n)
    assert total == pytest.approx(W * H, rel=1e-3)


def test_film_is_the_mean_over_iterations():
    a, b = Film(2, 1), Film(2, 1)
    a.sum[:] = [[1.0, 2.0, 3.0], [0.0, 0.0, 4.0]]
    a.iterations = 2
    b.sum[:] = [[3.0, 2.0, 1.0], [4.0, 0.0, 0.0]]
    b.iterations = 2
    np.testing.assert_allclose(a.merge(b).image(), [[[1.0, 1.0, 1.0], [1.0, 0.0, 1.0]]])


def test_srgb_transfer():
    x = np.array([0.0, 0.002, 0.0031308, 0.18, 0.5, 1.0, 2.0])
    ref = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.minimum(x, 1.0) ** (1 / 2.4) - 0.055)
    np.testing.assert_array_equal(to_srgb8(x), (np.clip(ref, 0, 1) * 255 + 0.5).astype(np.uint8))
    assert list(to_srgb8(np.array([0.5, 0.18, 0.002]))) == [188, 118, 7]
    assert to_srgb8(np.array([0.25]), exposure=1.0)[0] == 188
