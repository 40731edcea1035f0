"""Scene loading: the reference Cornell boxes reproduce every fact exactly; bad input gets clear
errors."""

import math
import os

import numpy as np
import pytest

from vmlab import layout
from vmlab.errors import VmlabError
from vmlab.layout import (
    L_AREA,
    L_AREA_COL,
    L_BACKGROUND,
    L_DIR,
    L_DIRECTIONAL,
    L_E,
    L_N,
    L_P0,
    L_POINT,
    L_POS,
    L_TYPE,
    M_EXP,
    M_IOR,
    M_KD,
    M_KM,
    M_KS,
)
from vmlab.scene import build_scene, builtin_scenes, load_scene, load_scene_file

REFERENCE = [
    "cbox-glossy-spheres-sun",
    "cbox-glossy-mirror-ceiling",
    "cbox-glossy-spheres-point",
    "cbox-glossy-spheres-sky",
    "cbox-spheres-ceiling",
    "cbox-glass-ceiling",
    "cbox-empty-ceiling",
    "cbox-spheres-point",
]
C = np.array(
    [
        [-1.27029, 1.30455, -1.28002],
        [1.28975, 1.30455, -1.28002],
        [1.28975, 1.30455, 1.28002],
        [-1.27029, 1.30455, 1.28002],
        [-1.27029, -1.25549, -1.28002],
        [1.28975, -1.25549, -1.28002],
        [1.28975, -1.25549, 1.28002],
        [-1.27029, -1.25549, 1.28002],
    ]
)


def test_all_reference_scenes_are_built_in():
    assert set(REFERENCE) <= set(builtin_scenes())


@pytest.mark.parametrize("name", REFERENCE)
def test_reference_facts(name):
    s = load_scene(name)
    a = s.arrays
    # bounding sphere: half the diagonal of the box (all geometry lies inside it)
    assert np.allclose(s.bounds[:3], (C.min(0) + C.max(0)) / 2, atol=0, rtol=0)
    assert s.bounds[3] == pytest.approx(np.linalg.norm(C.max(0) - C.min(0)) / 2, rel=1e-15)
    assert s.bounds[3] == pytest.approx(2.21705967, abs=1e-8)
    cam = s.camera
    assert np.array_equal(cam["position"], [-0.0439815, -4.12529, 0.222539])
    assert cam["fov"] == 45.0
    assert np.allclose(
        cam["forward"],
        np.array([0.00688625, 0.998505, -0.0542161])
        / np.linalg.norm([0.00688625, 0.998505, -0.0542161]),
        rtol=0,
        atol=1e-15,
    )
    mats = a.mats
    glossy = "glossy" in name
    floor_mat = mats[a.tri_mat[np.all(np.isclose(a.tri_v[:, :, 2], -1.28002), axis=1)]]
    if glossy:
        assert np.all(floor_mat[:, M_KD : M_KD + 3] == 0.1) and np.all(
            floor_mat[:, M_KS : M_KS + 3] == 0.7
        )
        assert np.all(floor_mat[:, M_EXP] == 90.0)
    else:
        assert np.all(floor_mat[:, M_KD : M_KD + 3] == 0.803922) and np.all(
            floor_mat[:, M_KS : M_KS + 3] == 0
        )
    left = mats[a.tri_mat[np.all(np.isclose(a.tri_v[:, :, 0], -1.27029), axis=1)]]
    assert np.all(left[:, M_KD : M_KD + 3] == [0.156863, 0.803922, 0.172549])
    right = mats[a.tri_mat[np.all(np.isclose(a.tri_v[:, :, 0], 1.28975), axis=1)]]
    assert np.all(right[:, M_KD : M_KD + 3] == [0.803922, 0.152941, 0.152941])
    back = mats[a.tri_mat[np.all(np.isclose(a.tri_v[:, :, 1], 1.30455), axis=1)]]
    assert np.all(
        back[:, M_KD : M_KD + 3] == ([0.156863, 0.172549, 0.803922] if glossy else 0.803922)
    )
    # spheres
    L = (C[0] + C[4]) / 2 + [0, 0, 0.5]
    R = (C[1] + C[5]) / 2 + [0, 0, 0.5]
    xlen = R[0] - L[0]
    if "spheres" in name:
        assert len(a.sph) == 2
        mirror, glass = a.sph
        assert np.array_equal(mirror[:3], L + [2 * xlen / 7, 0, 0]) and mirror[3] == 0.5
        assert np.array_equal(glass[:3], R - [2 * xlen / 7, 0, 0]) and glass[3] == 0.5
        assert np.all(mats[a.sph_mat[0], M_KM : M_KM + 3] == 1) and mats[a.sph_mat[0], M_IOR] < 0
        assert mats[a.sph_mat[1], M_IOR] == 1.6
    elif "mirror" in name or "glass" in name:
        assert len(a.sph) == 1
        assert np.allclose(a.sph[0, :3], C[[0, 1, 4, 5]].mean(0) + [0, 0, 0.8], rtol=0, atol=1e-15)
        assert a.sph[0, 3] == 0.8
        assert (mats[a.sph_mat[0], M_IOR] == 1.6) == ("glass" in name)
    else:
        assert len(a.sph) == 0
    # lights
    types = a.lights[:, L_TYPE].astype(int)
    if name.endswith("ceiling"):
        assert list(types) == [L_AREA, L_AREA]
        assert np.all(a.lights[:, L_E : L_E + 3] == 25.03329895614464)
        assert np.allclose(a.lights[:, L_N : L_N + 3], [0, 0, -1])
        assert a.lights[:, L_AREA_COL].sum() == pytest.approx(0.25)
        assert np.all(a.lights[:, L_P0 + 2] == 1.26002)
    elif name.endswith("point"):
        assert list(types) == [L_POINT]
        assert np.array_equal(a.lights[0, L_POS : L_POS + 3], [0, -0.5, 1.0])
        assert np.all(a.lights[0, L_E : L_E + 3] == 70 / (4 * math.pi))
        assert len(a.tri_v) == 10  # no light box
    elif name.endswith("sun"):
        assert list(types) == [L_DIRECTIONAL]
        d = np.array([-1, 1.5, -1.0])
        assert np.allclose(
            a.lights[0, L_DIR : L_DIR + 3], d / np.linalg.norm(d), rtol=0, atol=1e-16
        )
        assert np.array_equal(a.lights[0, L_E : L_E + 3], [10, 4, 0])
    elif name.endswith("sky"):
        assert list(types) == [L_BACKGROUND]
        assert np.array_equal(a.lights[0, L_E : L_E + 3], np.array([135, 206, 250]) / 255)
    if not name.endswith("point"):
        assert len(a.tri_v) == 20  # 10 box + 8 light-box sides + 2 light-box bottom


def _minimal(**over):
    doc = {
        "camera": {"position": [0, -3, 0], "forward": [0, 1, 0], "up": [0, 0, 1], "fov": 45},
        "materials": {"white": {"type": "diffuse", "albedo": 0.5}},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "white"}],
        "lights": [{"type": "point", "position": [0, -2, 0], "intensity": 1}],
    }
    doc.update(over)
    return doc


def test_each_light_types_columns_are_disjoint_and_within_the_row():
    """layout.py names the light row's columns per light type, several names to one index: within
    one type no two of its fields overlap, and every field lies in the row."""
    fields = {
        layout.L_AREA: [(layout.L_P0, 3), (layout.L_E1, 3), (layout.L_E2, 3), (layout.L_N, 3)]
        + [(layout.L_AREA_COL, 1)],
        layout.L_SPHERE: [(layout.L_CENTRE, 3), (layout.L_RADIUS, 1), (layout.L_AREA_COL, 1)],
        layout.L_POINT: [(layout.L_POS, 3)],
        layout.L_SPOT: [(layout.L_POS, 3), (layout.L_SPOT_AXIS, 3), (layout.L_SPOT_COS_CUTOFF, 1)]
        + [(layout.L_SPOT_COS_BEAM, 1), (layout.L_SPOT_CUTOFF, 1), (layout.L_SPOT_INV_RAMP, 1)],
        layout.L_DIRECTIONAL: [(layout.L_DIR, 3)],
        layout.L_ENVMAP: [(layout.L_ROT, 9)],
        layout.L_BACKGROUND: [],
    }
    assert set(fields) == set(layout.LIGHT_TYPE_NAMES)
    for t, own in fields.items():
        name = layout.LIGHT_TYPE_NAMES[t]
        columns = [
            c
            for start, n in [(layout.L_TYPE, 1), (layout.L_E, 3)] + own
            for c in range(start, start + n)
        ]
        assert len(columns) == len(set(columns)), f"{name}: two fields share a column"
        assert max(columns) < layout.LIGHT_WIDTH, f"{name}: past the row"


@pytest.mark.parametrize(
    "doc, needle",
    [
        (_minimal(extra=1), "extra: unknown key"),
        (
            _minimal(materials={"w": {"type": "velvet"}}),
            "materials.w.type: got 'velvet'; allowed: diffuse",
        ),
        (
            _minimal(materials={"w": {"type": "diffuse", "albdo": 1}}),
            "materials.w.albdo: unknown key",
        ),
        (
            _minimal(
                shapes=[{"type": "sphere", "center": [0, 0, 0], "radius": -1, "material": "white"}]
            ),
            "shapes[0].radius: must be > 0",
        ),
        (
            _minimal(
                shapes=[{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "red"}]
            ),
            "shapes[0].material: unknown material 'red'; defined: white",
        ),
        (
            _minimal(lights=[{"type": "projector", "position": [0, 0, 0]}]),
            "lights[0].type: got 'projector'; allowed: point, spot",
        ),
        (_minimal(lights=[]), "the scene has no light"),
        (
            _minimal(
                shapes=[
                    {
                        "type": "triangles",
                        "vertices": [[0, 0, 0]],
                        "triangles": [[0, 1, 2]],
                        "material": "white",
                    }
                ]
            ),
            "shapes[0].triangles[0]: expected 3 integer indices in 0..0",
        ),
    ],
)
def test_bad_scene_errors_name_file_and_key(doc, needle):
    with pytest.raises(VmlabError) as e:
        build_scene(doc, "bad.toml")
    assert str(e.value).startswith("bad.toml: ") and needle in str(e.value), str(e.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(VmlabError, match="scene file not found"):
        load_scene_file(tmp_path / "nope.toml")
    p = tmp_path / "broken.toml"
    p.write_text("camera = [\n")
    with pytest.raises(VmlabError, match=r"broken.toml: not valid TOML"):
        load_scene_file(p)
    with pytest.raises(VmlabError, match="unknown scene 'no-such-scene'; built-in scenes: cbox"):
        load_scene("no-such-scene")


def test_meshes_load_through_trimesh(tmp_path):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1)
    for ext in ("obj", "ply", "stl", "glb"):
        m.export(tmp_path / f"ball.{ext}")
        doc = _minimal(
            shapes=[
                {
                    "type": "mesh",
                    "file": f"ball.{ext}",
                    "material": "white",
                    "scale": 2.0,
                    "translate": [1, 0, 0],
                }
            ]
        )
        s = build_scene(doc, str(tmp_path / "scene.toml"))
        assert s.n_triangles == len(m.faces)
        assert np.allclose(
            s.arrays.tri_v.reshape(-1, 3).max(0), 2 * m.vertices.max(0) + [1, 0, 0], atol=1e-5
        )
    (tmp_path / "junk.ply").write_bytes(b"this is not a mesh")
    doc = _minimal(shapes=[{"type": "mesh", "file": "junk.ply", "material": "white"}])
    with pytest.raises(VmlabError, match=r"scene.toml: shapes\[0\].file: trimesh cannot read"):
        build_scene(doc, str(tmp_path / "scene.toml"))
    doc = _minimal(shapes=[{"type": "mesh", "file": "missing.obj", "material": "white"}])
    with pytest.raises(VmlabError, match=r"shapes\[0\].file: mesh file not found"):
        build_scene(doc, str(tmp_path / "scene.toml"))


def test_generated_scenes_are_up_to_date():
    """The committed TOML files are exactly what the generator writes from the facts."""
    import importlib.util

    from vmlab.scene import SCENE_DIR as here

    tools = os.path.join(os.path.dirname(__file__), "..", "tools")
    spec = importlib.util.spec_from_file_location("gen", os.path.join(tools, "generate_cornell.py"))
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    for name, args in gen.SCENES.items():
        with open(os.path.join(here, name + ".toml")) as f:
            assert f.read() == gen.scene_toml(name, *args), name
