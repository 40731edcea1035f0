"""`to_world` transforms: analytic cases, composition order, errors, and Mitsuba 3's own
matrices."""

import mitsuba_reference
import numpy as np
import pytest

from vmlab.errors import VmlabError
from vmlab.scene import transform as T
from vmlab.scene.fields import Fields

F = Fields("scene.toml")


def test_operations_compose_first_one_first():
    m = T.parse_transform(
        F,
        [{"scale": 2}, {"translate": [1, 0, 0]}, {"rotate": {"axis": [0, 0, 1], "angle": 90}}],
        "to_world",
    )
    # (1, 0, 0) -> scale (2, 0, 0) -> translate (3, 0, 0) -> rotate 90 deg about z (0, 3, 0)
    assert np.allclose(T.apply_points(m, [1, 0, 0]), [0, 3, 0])


def test_look_at_frame_and_normals():
    m = T.look_at([1, 2, 3], [1, 2, 10], [0, 1, 0])
    assert np.allclose(T.apply_vectors(m, [0, 0, 1]), [0, 0, 1])  # +z toward the target
    assert np.allclose(T.apply_vectors(m, [0, 1, 0]), [0, 1, 0])  # +y along up
    assert np.allclose(T.apply_points(m, [0, 0, 0]), [1, 2, 3])
    s = T.scale([1, 4, 1])
    n = T.apply_normals(s, [[1, 1, 0]])[0]  # a normal stays perpendicular to the scaled surface
    assert abs(np.dot(n, T.apply_vectors(s, [1, -1, 0]))) < 1e-12


@pytest.mark.parametrize(
    "bad, fragment",
    [
        ([[1, 0, 0], [0, 1, 0]], "expected a 4x4 matrix"),
        ({"spin": 3}, "one of translate, scale, rotate, matrix, lookat"),
        ({"scale": 0}, "zero scale"),
        ({"rotate": {"axis": [0, 0, 1]}}, "rotate.angle: missing"),
        ({"matrix": [[0] * 4] * 4}, "singular"),
        ({"lookat": {"origin": [0, 0, 0], "target": [0, 0, 1], "up": [0, 0, 2]}}, "parallel"),
    ],
)
def test_errors_name_file_and_key(bad, fragment):
    with pytest.raises(VmlabError, match=fragment) as e:
        T.parse_transform(F, bad, "shapes[0].to_world")
    assert str(e.value).startswith("scene.toml: shapes[0].to_world")


@pytest.mark.skipif(not mitsuba_reference.available(), reason="mitsuba (scalar_rgb) not installed")
def test_matrices_match_mitsuba():
    import mitsuba as mi

    t = mi.ScalarTransform4f()
    ref = t.rotate([0, 0.6, 0.8], 37) @ t.translate([1, -2, 3]) @ t.scale([2, 3, 0.5])
    ours = T.parse_transform(
        F,
        [
            {"scale": [2, 3, 0.5]},
            {"translate": [1, -2, 3]},
            {"rotate": {"axis": [0, 0.6, 0.8], "angle": 37}},
        ],
        "k",
    )
    assert np.allclose(np.array(ref.matrix), ours, atol=1e-6)
    ref = t.look_at(origin=[1, 2, 3], target=[0, 1, -2], up=[0, 0.3, 1])
    assert np.allclose(
        np.array(ref.matrix), T.look_at([1, 2, 3], [0, 1, -2], [0, 0.3, 1]), atol=1e-6
    )
