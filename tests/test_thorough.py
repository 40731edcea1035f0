"""The thorough tier: every algorithm against an analytic answer with the power to reject a 2 %
error.

`pytest -m thorough` (docs/testing.md has its runtime). Each test first renders a pilot
of B batches to measure its standard error, then sizes the real run (fresh seed; doubled
with another fresh seed while the pilot proves optimistic) so that the smallest relative
error of the image mean it rejects with >= 95 % probability, (K + 1.645) standard errors
plus any bias allowance, is below 2 %, asserts that it is, and checks the mean:
- the constant-environment diffuse sphere (tests/test_env_furnace.py): exact for every
  unbiased algorithm, and for merging up to its small curvature bias (0.5 % allowed);
- the closed white furnace and the point light in a diffuse sphere (tests/test_analytic.py)
  for the unbiased estimators (merging has a radius bias there).
"""

import math

import numpy as np
import pytest
from conftest import ALPHA
from scipy import stats
from stats import batches, mean_and_error
from test_analytic import A, M, furnace_scene, point_in_sphere_scene
from test_env_furnace import LE, LIGHT_PATHS, RES, sphere_scene

B, PILOT, POWER, MAX_PER = 16, 2, 0.02, 4096
K = stats.norm.isf(ALPHA / 6)  # Bonferroni over 3 channels, two-sided


def powered(scene, algorithm, truth, resolution, slack=0.0, **opts):
    """Size the run for the stated power, then check the mean within K standard errors (+ slack)."""
    pilot, _ = batches(scene, algorithm, resolution, B, PILOT, seed=11, **opts)
    _, err = mean_and_error(pilot)
    room = POWER - slack
    need = (
        ((K + 1.645) * err / (room * truth)).max() ** 2 * PILOT * 2.0
    )  # 2: the pilot's error is itself noisy
    per, seed = int(min(MAX_PER, max(4, math.ceil(need)))), 12
    while True:  # the stopping rule looks at the error only, never at the mean
        imgs, _ = batches(scene, algorithm, resolution, B, per, seed=seed, **opts)
        mean, err = mean_and_error(imgs)
        detectable = (K + 1.645) * err / truth + slack
        if np.all(detectable < POWER) or per >= MAX_PER:
            break
        per, seed = min(MAX_PER, 2 * per), seed + 1
    assert np.all(detectable < POWER), (algorithm, per, detectable)
    assert np.all(np.abs(mean - truth) < K * err + slack * truth), (
        algorithm,
        per,
        (mean - truth) / truth,
        err / truth,
    )


# merging here is biased only by the normals' mismatch within r (tests/test_env_furnace.py):
# -1.9 % at r = 0.35, so a radius of 0.02 R = 0.035 and a 0.5 % allowance
THOROUGH_MERGE = dict(radius_factor=0.02, schedule="constant")


@pytest.mark.thorough
@pytest.mark.parametrize("algorithm", ["pt", "lt", "bpt", "vcm", "bpm", "ppm"])
def test_constant_environment_to_two_percent(algorithm):
    merging = algorithm in ("vcm", "bpm", "ppm")
    powered(
        sphere_scene({"type": "diffuse", "albedo": 0.6}),
        algorithm,
        LE * 0.6,
        RES,
        slack=0.005 if merging else 0.0,
        max_length=6,
        light_paths=LIGHT_PATHS,
        **(THOROUGH_MERGE if merging else {}),
    )


@pytest.mark.thorough
@pytest.mark.parametrize("algorithm", ["pt", "lt", "bpt"])
def test_white_furnace_to_two_percent(algorithm):
    truth = sum(A**j for j in range(1 if algorithm == "lt" else 0, M))
    powered(furnace_scene(), algorithm, np.full(3, truth), 16, max_length=M)


@pytest.mark.thorough
@pytest.mark.parametrize("algorithm", ["pt", "lt", "bpt"])
def test_point_light_in_a_sphere_to_two_percent(algorithm):
    R, I = 2.0, 4.0
    truth = A * I / (np.pi * R * R) * sum(A**j for j in range(M - 1))
    powered(point_in_sphere_scene(), algorithm, np.full(3, truth), 16, max_length=M)
