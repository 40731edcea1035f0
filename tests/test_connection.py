"""The connection technique (s >= 2, t >= 2) and next-event estimation against light tracing in a
closed room: six diffuse walls, a small one-sided light 1 cm below the ceiling facing down, the
camera looking up at the ceiling. The ceiling is lit only through the floor and walls, so at k = 3
its pixels are mostly ceiling-to-floor connections and floor-to-light next events between facing
parallel surfaces at oblique angles: the case where a shadow ray ending at its target's projection
onto the sampled direction passes the target's plane and occludes itself (camerapass.connect and
next_event). In the room 2 m high that error made s2t2 11.6 % low (p = 1e-11); in the one 1 m high
it made s1t3 (the reference) 45 % low (p = 1e-20).

Power: the whole-image test alone rejects a uniform error of 8 % in s2t2 and 12 % in s3t1 with
>= 95 % probability (stats.detectable_error, asserted below; measured 4.9 % and 8.9 % at 2 m, 6.6 %
and 7.8 % at 1 m); the per-block Welch tests (stats.agreement_pvalue) add local power."""

import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

X, S = 2.5, 0.3  # the room's half width, the light's half width


def room(h):
    """The room h high, the light 1 cm below its ceiling, the camera looking up at the ceiling."""
    from vmlab.scene import build_scene

    ly = h - 0.01
    v = [
        [-X, 0, -X],
        [X, 0, -X],
        [X, 0, X],
        [-X, 0, X],
        [-X, h, -X],
        [X, h, -X],
        [X, h, X],
        [-X, h, X],
    ]
    walls = [[0, 1, 2, 3], [4, 7, 6, 5], [0, 4, 5, 1], [3, 2, 6, 7], [1, 5, 6, 2], [0, 3, 7, 4]]
    light = {
        "type": "quads",
        "vertices": [[-S, ly, -S], [S, ly, -S], [S, ly, S], [-S, ly, S]],
        "quads": [[0, 1, 2, 3]],
        "material": "white",
        "emission": [20, 20, 20],
    }
    return build_scene(
        {
            "camera": {
                "position": [0.0, 0.15 * h, 2.2],
                "look_at": [0.0, h, 0.0],
                "up": [0, 1, 0],
                "fov": 60,
            },
            "materials": {"white": {"type": "diffuse", "albedo": 0.7}},
            "shapes": [
                {"type": "quads", "vertices": v, "quads": walls, "material": "white"},
                light,
            ],
        },
        f"closed room {h} m high",
    )


@pytest.fixture(scope="module", params=[2.0, 1.0], ids=["2m", "1m"])
def k3_layers(request):
    return batches(
        room(request.param),
        "bpt",
        (16, 12),
        12,
        16,
        seed=5,
        max_length=3,
        technique_layers=3,
        layers=True,
    )[1]


@pytest.mark.parametrize("technique, power", [("s2t2", 0.08), ("s3t1", 0.12)])
def test_unweighted_k3_techniques_agree_in_a_closed_room(k3_layers, technique, power):
    ref, other = k3_layers["k3.s1t3.unweighted"], k3_layers[f"k3.{technique}.unweighted"]
    assert ref.mean() > 0 and other.mean() > 0
    assert detectable_error(ref, other) < power
    p = agreement_pvalue(ref, other)
    assert p > ALPHA, (
        f"unweighted k3.{technique} / k3.s1t3 = {other.mean() / ref.mean():.3f}, p = {p:.2e}"
    )
