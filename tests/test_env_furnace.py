"""Constant-environment furnaces: an open scene, one sphere, a constant background L_e.

A convex object never sees itself, so every ray leaving the sphere escapes to the
background and the radiance leaving it towards the camera is exactly
L(x, w_o) = L_e rho(w_o), the directional albedo (tests/test_bsdf_albedo.py) at the
pixel's incidence angle: L_e kd for a diffuse sphere at every pixel, whatever the path
length beyond 2 segments. The camera sees nothing but the sphere (its field of view lies
inside the silhouette), so no pixel sees the background directly. For glossy and mixed
lobes the truth is rho(theta) tabulated by quadrature and averaged over each block of
pixels with 4 x 4 sub-pixel rays.

Each block mean must lie within K standard errors of the truth (Bonferroni over blocks and
channels at ALPHA), the image mean as well, merging within MERGE_BIAS besides. Each test
asserts that the smallest relative error of the image mean it rejects with >= 95 %
probability, (K + 1.645) standard errors (+ MERGE_BIAS), is below the figure its docstring
states.
"""

import functools
import math

import numpy as np
import pytest
from conftest import ALPHA
from scipy import stats
from stats import batches, block_means
from test_bsdf_albedo import albedo
from test_sampling import material_row

from vmlab.kernels.camera import camera_array, primary_ray
from vmlab.scene import build_scene

LE = np.array([1.0, 0.6, 0.3])
DIST = 4.0
CAM = {"position": [0.0, -DIST, 0.0], "forward": [0, 1, 0], "up": [0, 0, 1], "fov": 18.0}
RES, BLOCK = 16, 4
MERGE_BIAS = 0.01


def sphere_scene(material):
    return build_scene(
        {
            "camera": CAM,
            "materials": {"m": material},
            "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": "m"}],
            "lights": [{"type": "background", "radiance": LE.tolist()}],
        },
        "env-furnace",
    )


def block_truth(rho_of_cos):
    """(blocks * 3,) truth per block and channel, ordered as stats.block_means orders them."""
    cam = camera_array(CAM, RES, RES)
    sub = (np.arange(4) + 0.5) / 4
    img = np.zeros((RES, RES, 3))
    o = np.array(CAM["position"], np.float64)
    for y in range(RES):
        for x in range(RES):
            acc = np.zeros(3)
            for a in sub:
                for b in sub:
                    d = np.array(primary_ray(cam, x + a, y + b))
                    # ray-sphere (unit, at the origin): o + t d with |o + t d| = 1
                    bb = o @ d
                    disc = bb * bb - (o @ o - 1.0)
                    assert disc > 0, "the camera must see nothing but the sphere"
                    n = o + (-bb - math.sqrt(disc)) * d
                    acc += rho_of_cos(-(d @ n))
            img[y, x] = LE * acc / 16
    return block_means(img[None], BLOCK)[0]


def rho_table(material_row_):
    """rho as a function of cos(theta_o), tabulated by quadrature (isotropic lobes)."""
    mats = material_row_[None, :]
    n = np.array([0.0, 0.0, 1.0])
    cos = np.linspace(0.3, 1.0, 57)
    rho = []
    for c in cos:
        wf = np.array([math.sqrt(1 - c * c), 0.0, c])
        axis = 2 * c * n - wf
        rho.append(albedo(mats, 0, n, wf, axis, n_cos=200, n_phi=256))
    rho = np.array(rho)
    return lambda c: np.array([np.interp(c, cos, rho[:, k]) for k in range(3)])


def check(imgs, truth, biased, power, name):
    mb = block_means(imgs, BLOCK)  # (B, blocks * 3)
    mean, se = mb.mean(axis=0), mb.std(axis=0, ddof=1) / math.sqrt(len(mb))
    k = stats.norm.isf(ALPHA / (2 * mb.shape[1]))  # Sidak-ish (Bonferroni) over blocks and channels
    slack = MERGE_BIAS * truth if biased else 0.0
    assert np.all(np.abs(mean - truth) <= k * se + slack + 1e-12), (
        name,
        (mean - truth) / truth,
        se / truth,
    )
    # the image mean: one number per channel; its power is what the docstring states
    g = imgs.mean(axis=(1, 2))  # (B, 3)
    gm, gse = g.mean(axis=0), g.std(axis=0, ddof=1) / math.sqrt(len(g))
    gt = truth.reshape(-1, 3).mean(axis=0)
    kg = stats.norm.isf(ALPHA / 6)
    assert np.all(np.abs(gm - gt) <= kg * gse + (MERGE_BIAS * gt if biased else 0.0) + 1e-12), (
        name,
        gm,
        gt,
    )
    detectable = (kg + 1.645) * gse / gt + (MERGE_BIAS if biased else 0.0)
    assert np.all(detectable < power), (name, detectable)


ALGS = ["pt", "lt", "bpt", "vcm", "bpm", "ppm"]
# The irradiance on the sphere is uniform and the part of a sphere of radius a within chord
# distance r of a point on it has area 2 pi a (r^2 / 2a) = pi r^2 exactly, so the density
# estimate is unbiased at any radius. What remains is the normals' mismatch within r: a
# photon arriving at a grazing angle at its own point can lie below the query's horizon
# (-1.9 % at r = 0.35 a, measured by the thorough tier; about -0.3 % at r = 0.05 R = 0.087 a).
MERGE_OPTS = dict(radius_factor=0.05, schedule="constant")
# light paths per iteration: the background's start on the whole bounding disc, a third of
# them hit the sphere, and every pixel of an iteration shares them
LIGHT_PATHS = 16384
PER = 4


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ALGS)
def test_diffuse_sphere_in_a_constant_environment(algorithm):
    """L = L_e kd at every pixel; rejects a 5 % error of the image mean (merging: 6 %, with
    its 1 % allowance)."""
    kd = 0.6
    truth = np.tile(LE * kd, (RES // BLOCK) ** 2)
    opts = MERGE_OPTS if algorithm in ("vcm", "bpm", "ppm") else {}
    imgs, _ = batches(
        sphere_scene({"type": "diffuse", "albedo": kd}),
        algorithm,
        RES,
        12,
        PER,
        seed=3,
        max_length=6,
        light_paths=LIGHT_PATHS,
        **opts,
    )
    check(
        imgs,
        truth,
        algorithm in ("vcm", "bpm", "ppm"),
        0.06 if algorithm in ("vcm", "bpm", "ppm") else 0.05,
        algorithm,
    )


# white lobes (kd + ks = 1): what they lose is the horizon's share only
LOBES = {
    "glossy": dict(diffuse=[0.0, 0.0, 0.0], specular=[1.0, 1.0, 1.0], exponent=40.0),
    "mixed": dict(diffuse=[0.4, 0.4, 0.4], specular=[0.6, 0.6, 0.6], exponent=8.0),
}


@functools.cache
def lobe_truth(kind):
    spec = LOBES[kind]
    return block_truth(
        rho_table(material_row(kd=spec["diffuse"], ks=spec["specular"], exponent=spec["exponent"]))
    )


# light tracing is left out: its camera connections through a sharp lobe need far more paths
@pytest.mark.full
@pytest.mark.parametrize("algorithm", ["pt", "bpt", "vcm"])
@pytest.mark.parametrize("kind", ["glossy", "mixed"])
def test_glossy_and_mixed_spheres_in_a_constant_environment(algorithm, kind):
    """L = L_e rho(theta_o) with rho by quadrature; rejects a 5 % error of the image mean."""
    spec = LOBES[kind]
    truth = lobe_truth(kind)
    imgs, _ = batches(
        sphere_scene({"type": "glossy", **spec}),
        algorithm,
        RES,
        12,
        PER,
        seed=4,
        max_length=4,
        light_paths=LIGHT_PATHS,
    )
    check(imgs, truth, False, 0.05, f"{algorithm}-{kind}")


def envmap_sphere_scene(material, folder, shape=(6, 12)):
    """The furnace with its constant background given as a uniform envmap image of L_e."""
    import OpenImageIO as oiio

    path = str(folder / "uniform.exr")
    img = np.ascontiguousarray(np.broadcast_to(LE.astype(np.float32), (*shape, 3)))
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(shape[1], shape[0], 3, "float"))
    out.write_image(img)
    out.close()
    return build_scene(
        {
            "camera": CAM,
            "materials": {"m": material},
            "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "material": "m"}],
            "lights": [
                {
                    "type": "envmap",
                    "filename": path,
                    "scale": 0.5,
                    "to_world": {"rotate": {"axis": [1, 1, 0], "angle": 40}},
                }
            ],
        },
        str(folder / "env-furnace.toml"),
    )


@pytest.mark.parametrize("algorithm", ["pt", "lt", "bpt", "vcm"])
def test_diffuse_sphere_in_a_uniform_envmap(algorithm, tmp_path):
    """A uniform envmap image (scale 0.5, rotated) is the constant environment 0.5 L_e: the diffuse
    sphere shows 0.5 L_e kd at every pixel, through the envmap's own sampling, emission and pdfs
    (a cell-sampling density off by its sin(theta) weighting, or a solid-angle conversion missed,
    biases it). Rejects a 5 % error of the image mean (vcm: 6 %, with merging's 1 % allowance)."""
    kd = 0.5
    truth = np.tile(0.5 * LE * kd, (RES // BLOCK) ** 2)
    opts = MERGE_OPTS if algorithm == "vcm" else {}
    imgs, _ = batches(
        envmap_sphere_scene({"type": "diffuse", "albedo": kd}, tmp_path),
        algorithm,
        RES,
        12,
        PER,
        seed=7,
        max_length=6,
        light_paths=LIGHT_PATHS,
        **opts,
    )
    check(
        imgs, truth, algorithm == "vcm", 0.06 if algorithm == "vcm" else 0.05, f"envmap-{algorithm}"
    )
