"""The connection technique (s >= 2, t >= 2) against next-event estimation and light tracing in a
closed room: six diffuse walls, a small one-sided light just below the ceiling facing down, the
camera looking up at the ceiling. The ceiling is lit only through the floor and walls, so at k = 3
its pixels are mostly ceiling-to-floor connections between facing parallel walls, most of them at
cos < 1 / sqrt(2): the case where a shadow ray that ends at the target's projection onto the
connection's direction passes the floor's plane and occludes itself (camerapass.connect).

Power: that error made s2t2 11.6 % low here (p = 1e-11); the whole-image test alone rejects a uniform
error of 7 % in s2t2 and 12 % in s3t1 with >= 95 % probability (stats.detectable_error, asserted
below; measured 4.9 % and 8.9 %), the per-block Welch tests (stats.agreement_pvalue) add local power."""
import numpy as np
import pytest

from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

X, H, LY, S = 2.5, 2.0, 1.99, 0.3


def low_room():
    from vmlab.scene import build_scene

    v = [[-X, 0, -X], [X, 0, -X], [X, 0, X], [-X, 0, X], [-X, H, -X], [X, H, -X], [X, H, X], [-X, H, X]]
    walls = [[0, 1, 2, 3], [4, 7, 6, 5], [0, 4, 5, 1], [3, 2, 6, 7], [1, 5, 6, 2], [0, 3, 7, 4]]
    light = {"type": "quads", "vertices": [[-S, LY, -S], [S, LY, -S], [S, LY, S], [-S, LY, S]],
             "quads": [[0, 1, 2, 3]], "material": "white", "emission": [20, 20, 20]}
    return build_scene({"camera": {"position": [0.0, 0.3, 2.2], "look_at": [0.0, 2.0, 0.0], "up": [0, 1, 0],
                                   "fov": 60},
                        "materials": {"white": {"type": "diffuse", "albedo": 0.7}},
                        "shapes": [{"type": "quads", "vertices": v, "quads": walls, "material": "white"}, light]},
                       "low room")


@pytest.fixture(scope="module")
def k3_layers():
    return batches(low_room(), "bpt", (16, 12), 12, 16, seed=5, max_length=3, technique_layers=3, layers=True)[1]


@pytest.mark.parametrize("technique, power", [("s2t2", 0.07), ("s3t1", 0.12)])
def test_unweighted_k3_techniques_agree_in_a_closed_room(k3_layers, technique, power):
    ref, other = k3_layers["k3.s1t3.unweighted"], k3_layers[f"k3.{technique}.unweighted"]
    assert ref.mean() > 0 and other.mean() > 0
    assert detectable_error(ref, other) < power
    p = agreement_pvalue(ref, other)
    assert p > ALPHA, f"unweighted k3.{technique} / k3.s1t3 = {other.mean() / ref.mean():.3f}, p = {p:.2e}"
