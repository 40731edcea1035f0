"""Analytic scenes with closed-form radiance, rendered by every algorithm.

- White furnace: a closed diffuse sphere of albedo a emitting Le everywhere. Radiance
  is uniform, L = Le (1 + a + ... + a^(M-1)) for paths of at most M segments
  (-> Le / (1 - a)).
- A point light of intensity I at the centre of a diffuse sphere of radius R:
  L = a I / (pi R^2) (1 + a + ... + a^(M-2)).
Means must lie within 4.5 standard errors (over independent batches) of the truth, and
for the biased merging estimators within 2 % as well. Each test asserts the smallest
relative error of the image mean it rejects with >= 95 % probability, (4.5 + 1.645)
standard errors (+ the 2 % allowance for merging), against its stated figure: 5 % for the
unbiased estimators, 9 % for merging (so a +10 % merging error fails).
"""

import numpy as np
import pytest
import trimesh
from stats import batches, mean_and_error

from vmlab.scene import build_scene

A = 0.5
M = 8
CAM = {"position": [0.1, -0.2, 0.05], "forward": [0, 1, 0], "up": [0, 0, 1], "fov": 60}


def furnace_scene():
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    faces = m.faces[:, ::-1]  # inward winding: the one-sided emission faces the inside
    return build_scene(
        {
            "camera": CAM,
            "materials": {"wall": {"type": "diffuse", "albedo": A}},
            "shapes": [
                {
                    "type": "triangles",
                    "vertices": m.vertices.tolist(),
                    "triangles": faces.tolist(),
                    "material": "wall",
                    "emission": [1.0, 1.0, 1.0],
                }
            ],
        },
        "furnace",
    )


def point_in_sphere_scene():
    return build_scene(
        {
            "camera": CAM,
            "materials": {"wall": {"type": "diffuse", "albedo": A}},
            "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 2.0, "material": "wall"}],
            "lights": [{"type": "point", "position": [0, 0, 0], "intensity": [4.0, 4.0, 4.0]}],
        },
        "point-in-sphere",
    )


ALGS = ["pt", "lt", "bpt", "vcm", "bpm", "ppm"]
# merging needs enough photons per query for its error estimate to be meaningful (a too
# small radius gives heavy-tailed batch means); a constant r = 0.1 R keeps its bias < 1 %
MERGE_OPTS = dict(radius_factor=0.1, schedule="constant")


def _opts(algorithm):
    return MERGE_OPTS if algorithm in ("vcm", "bpm", "ppm") else {}


# iterations per batch: light tracing and merging are cheap per iteration and need more of them for
# their power
PER = dict(pt=4, lt=48, bpt=4, vcm=12, bpm=32, ppm=32)
K_ACCEPT, MERGE_SLACK = 4.5, 0.02


def check_power(algorithm, err, truth):
    merging = algorithm in ("bpm", "ppm")
    detectable = (K_ACCEPT + 1.645) * err / truth + (MERGE_SLACK if merging else 0.0)
    assert np.all(detectable < (0.09 if merging else 0.05)), (algorithm, detectable)


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ALGS)
def test_white_furnace(algorithm):
    # traditional light tracing traces no camera paths: it misses the emission seen directly
    truth = sum(A**j for j in range(1 if algorithm == "lt" else 0, M))
    imgs, _ = batches(
        furnace_scene(), algorithm, 16, 8, PER[algorithm], max_length=M, **_opts(algorithm)
    )
    mean, err = mean_and_error(imgs)
    check_power(algorithm, err, truth)
    slack = MERGE_SLACK * truth if algorithm in ("bpm", "ppm") else 1e-9
    assert np.all(np.abs(mean - truth) < K_ACCEPT * err + slack), (mean, err, truth)
    if algorithm in ("bpm", "ppm"):
        assert np.all(np.abs(mean - truth) < 0.02 * truth)


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ALGS)
def test_point_light_in_diffuse_sphere(algorithm):
    R, I = 2.0, 4.0
    truth = A * I / (np.pi * R * R) * sum(A**j for j in range(M - 1))
    imgs, _ = batches(
        point_in_sphere_scene(), algorithm, 16, 8, PER[algorithm], max_length=M, **_opts(algorithm)
    )
    mean, err = mean_and_error(imgs)
    check_power(algorithm, err, truth)
    tol = K_ACCEPT * err + (MERGE_SLACK * truth if algorithm in ("bpm", "ppm") else 1e-12)
    assert np.all(np.abs(mean - truth) < tol), (mean, err, truth)


def test_furnace_truncation_is_exact():
    """Each extra segment adds exactly a^(M-1) Le: the max-length bookkeeping is right."""
    vals = []
    for m in (1, 2, 3):
        imgs, _ = batches(furnace_scene(), "pt", 8, 4, 4, max_length=m)
        vals.append(imgs.mean())
    assert vals[0] == pytest.approx(1.0, abs=1e-12)  # direct view only
    assert vals[1] == pytest.approx(1.0 + A, rel=0.02)
    assert vals[2] == pytest.approx(1.0 + A + A * A, rel=0.02)
