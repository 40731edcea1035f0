"""Texture lookups (kernels/texture.py) against hand-computed texels and Mitsuba 3's own `eval`, and
the scene format's texture, UV and normal keys.

Hand-computed: a 4 x 2 image whose texel (x, y) holds (x, y, 7) / 255 (raw, so no decoding), looked
up with nearest filtering under each wrap mode at u outside [0, 1], and bilinearly at a point whose
four texels and weights are written out; the sRGB decoding of 8-bit 128 (0.215861, IEC 61966-2-1).
Against Mitsuba (`mi.load_dict` of the same bitmap file / checkerboard, `eval` at 200 random uv in
[-2, 3]^2 with a to_uv transform): every filter and wrap mode, and the checkerboard's pattern and
orientation, to 2e-6 (Mitsuba evaluates in float32).
"""

import mitsuba_reference
import numpy as np
import pytest

from vmlab.errors import VmlabError
from vmlab.kernels.texture import TextureTable, lookup, resolve
from vmlab.layout import M_KD, N_SLOTS, WRAPS
from vmlab.scene.fields import Fields
from vmlab.scene.format import build_scene


def write_png(path, img8):
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(img8.shape[1], img8.shape[0], img8.shape[2], "uint8"))
    out.write_image(np.ascontiguousarray(img8))
    out.close()


def ramp(tmp_path):
    img = np.zeros((2, 4, 3), np.uint8)
    for y in range(2):
        for x in range(4):
            img[y, x] = [x, y, 7]
    write_png(tmp_path / "ramp.png", img)
    return tmp_path / "ramp.png"


def table(tmp_path, **tex):
    t = TextureTable(Fields(str(tmp_path / "s.toml")), str(tmp_path / "s.toml"), {})
    k, _ = t.get(tex, "materials.a.reflectance")
    head, data, _ = t.arrays(np.array([[k] + [-1] * (N_SLOTS - 1) + [0]]))
    return head, data, k


@pytest.mark.parametrize(
    "wrap,expect",
    [
        # u = -1.1, -0.6, -0.1, 0.1, 0.6, 1.1, 1.6 -> u W = -4.4, -2.4, -0.4, 0.4, 2.4, 4.4, 6.4
        ("repeat", [3, 1, 3, 0, 2, 0, 2]),
        ("mirror", [3, 2, 0, 0, 2, 3, 1]),
        ("clamp", [0, 0, 0, 0, 2, 3, 3]),
    ],
)
def test_nearest_lookup_wraps(tmp_path, wrap, expect):
    head, data, k = table(
        tmp_path,
        type="bitmap",
        filename=str(ramp(tmp_path)),
        raw=True,
        filter_type="nearest",
        wrap_mode=wrap,
    )
    got = [lookup(head, data, k, u, 0.7) for u in (-1.1, -0.6, -0.1, 0.1, 0.6, 1.1, 1.6)]
    assert np.allclose(
        np.array(got) * 255, [[x, 1, 7] for x in expect]
    )  # v = 0.7: row 1 (the second)


def test_bilinear_weights(tmp_path):
    head, data, k = table(
        tmp_path, type="bitmap", filename=str(ramp(tmp_path)), raw=True, wrap_mode="clamp"
    )
    # (u, v) = (0.3, 0.3): x = 0.3 * 4 - 0.5 = 0.7 between texels 0 and 1; y = 0.3 * 2 - 0.5 = 0.1
    # between rows 0, 1
    r, g, b = lookup(head, data, k, 0.3, 0.3)
    assert np.allclose([r * 255, g * 255, b * 255], [0.3 * 0 + 0.7 * 1, 0.9 * 0 + 0.1 * 1, 7])
    # repeat wraps the left neighbour of texel 0 to texel 3: u = 0.05 -> x = -0.3, weights 0.3
    # (texel 3), 0.7 (texel 0)
    head, data, k = table(tmp_path, type="bitmap", filename=str(ramp(tmp_path)), raw=True)
    r, _, _ = lookup(head, data, k, 0.05, 0.25)
    assert np.isclose(r * 255, 0.3 * 3 + 0.7 * 0)


def test_srgb_decoding_and_raw(tmp_path):
    write_png(tmp_path / "grey.png", np.full((1, 1, 3), 128, np.uint8))
    head, data, k = table(tmp_path, type="bitmap", filename=str(tmp_path / "grey.png"))
    assert np.allclose(lookup(head, data, k, 0.5, 0.5), 0.215861, atol=1e-6)
    head, data, k = table(tmp_path, type="bitmap", filename=str(tmp_path / "grey.png"), raw=True)
    assert np.allclose(lookup(head, data, k, 0.5, 0.5), 128 / 255)


def test_checkerboard_to_uv_by_hand(tmp_path):
    head, data, k = table(
        tmp_path,
        type="checkerboard",
        color0=[1, 0, 0],
        color1=[0, 0, 1],
        to_uv={"scale": [2, 1], "offset": [0.5, 0]},
    )
    # u' = 2 u + 0.5: u = 0.1 -> 0.7 (> 1/2), v = 0.2 (<= 1/2): different halves -> color1
    assert lookup(head, data, k, 0.1, 0.2) == (0.0, 0.0, 1.0)
    assert lookup(head, data, k, 0.1, 0.7) == (1.0, 0.0, 0.0)
    assert lookup(head, data, k, 0.0, 0.5) == (1.0, 0.0, 0.0)  # u' = 0.5, v = 0.5: both <= 1/2


needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(), reason="Mitsuba 3 is not installed"
)


def _mitsuba_eval(plugin, uv):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    tex = mi.load_dict(plugin)
    out = []
    for u, v in uv:
        si = mi.SurfaceInteraction3f()
        si.uv = mi.Point2f(float(u), float(v))
        out.append(np.array(tex.eval(si), np.float64))
    return np.array(out)


@needs_mitsuba
@pytest.mark.parametrize("filt", ["nearest", "bilinear"])
@pytest.mark.parametrize("wrap", WRAPS)
def test_bitmap_equals_mitsuba_eval(tmp_path, filt, wrap):
    import mitsuba as mi

    rng = np.random.default_rng(1)
    write_png(tmp_path / "noise.png", (255 * rng.random((5, 7, 3))).astype(np.uint8))
    head, data, k = table(
        tmp_path,
        type="bitmap",
        filename=str(tmp_path / "noise.png"),
        filter_type=filt,
        wrap_mode=wrap,
        to_uv={"scale": [1.3, 0.8], "offset": [0.2, -0.1]},
    )
    uv = rng.uniform(-2, 3, (200, 2))
    ref = _mitsuba_eval(
        {
            "type": "bitmap",
            "filename": str(tmp_path / "noise.png"),
            "filter_type": filt,
            "wrap_mode": wrap,
            "to_uv": mi.ScalarTransform3f([[1.3, 0, 0.2], [0, 0.8, -0.1], [0, 0, 1]]),
        },
        uv,
    )
    got = np.array([lookup(head, data, k, u, v) for u, v in uv])
    assert np.allclose(got, ref, atol=2e-6, rtol=0)


@needs_mitsuba
def test_checkerboard_equals_mitsuba_eval(tmp_path):
    import mitsuba as mi

    rng = np.random.default_rng(2)
    uv = np.concatenate([rng.uniform(-2, 3, (200, 2)), [[0.5, 0.5], [0.0, 0.0], [1.0, 0.5]]])
    head, data, k = table(
        tmp_path, type="checkerboard", to_uv={"scale": [3, 2], "offset": [0.25, 0.1]}
    )
    ref = _mitsuba_eval(
        {
            "type": "checkerboard",
            "to_uv": mi.ScalarTransform3f([[3, 0, 0.25], [0, 2, 0.1], [0, 0, 1]]),
        },
        uv,
    )
    got = np.array([lookup(head, data, k, u, v) for u, v in uv])
    assert np.allclose(got, ref, atol=2e-6, rtol=0)  # Mitsuba's defaults: color0 0.4, color1 0.2


CAM = {"position": [0, -3, 1], "look_at": [0, 0, 0], "up": [0, 0, 1], "fov": 40}
QUAD = {
    "type": "quads",
    "vertices": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
    "quads": [[0, 1, 2, 3]],
    "material": "a",
}


def doc(material, **shape):
    return {
        "camera": CAM,
        "materials": {"a": material},
        "shapes": [dict(QUAD, **shape)],
        "lights": [{"type": "constant", "radiance": 1.0}],
    }


def test_resolve_puts_the_lookup_into_the_row(tmp_path):
    s = build_scene(
        doc(
            {"type": "diffuse", "reflectance": {"type": "checkerboard", "color0": [0.9, 0.5, 0.1]}}
        ),
        str(tmp_path / "s.toml"),
    )
    sc = s.arrays
    out = np.empty(sc.mats.shape[1])
    resolve(sc.mats, sc.mat_tex, sc.tex_head, sc.tex_data, 0, 0.25, 0.25, out)
    assert np.allclose(out[M_KD : M_KD + 3], [0.9, 0.5, 0.1])
    resolve(sc.mats, sc.mat_tex, sc.tex_head, sc.tex_data, 0, 0.75, 0.25, out)
    assert np.allclose(out[M_KD : M_KD + 3], 0.2)
    untextured = build_scene(
        doc({"type": "diffuse", "reflectance": 0.5}), str(tmp_path / "s.toml")
    ).arrays
    assert (
        untextured.mat_tex.shape[0] == 0
        and untextured.tri_uv.shape[0] == 0
        and untextured.tri_ns.shape[0] == 0
    )


@pytest.mark.parametrize(
    "material,message",
    [
        ({"type": "diffuse", "reflectance": "nope"}, "unknown texture 'nope'"),
        (
            {"type": "diffuse", "reflectance": {"type": "bitmap", "filename": "missing.png"}},
            "missing.png",
        ),
        (
            {"type": "diffuse", "reflectance": {"type": "checkerboard", "color0": 1.5}},
            "reflectance above 1",
        ),
        ({"type": "diffuse", "reflectance": {"type": "wood"}}, "allowed: bitmap, checkerboard"),
        (
            {
                "type": "diffuse",
                "reflectance": {"type": "checkerboard", "to_uv": {"scale": [1, 2, 3]}},
            },
            "to_uv.scale",
        ),
        ({"type": "glass", "ior": {"type": "checkerboard"}}, "materials.a.ior"),
        ({"type": "roughplastic", "alpha": {"type": "checkerboard"}}, "materials.a.alpha"),
    ],
)
def test_bad_textures_name_the_key(tmp_path, material, message):
    with pytest.raises(VmlabError, match=message):
        build_scene(doc(material), str(tmp_path / "s.toml"))


def test_bad_wrap_mode_lists_the_allowed(tmp_path):
    write_png(tmp_path / "a.png", np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(
        VmlabError, match=r"materials\.a\.reflectance\.wrap_mode.*allowed: repeat, mirror, clamp"
    ):
        build_scene(
            doc(
                {
                    "type": "diffuse",
                    "reflectance": {"type": "bitmap", "filename": "a.png", "wrap_mode": "tile"},
                }
            ),
            str(tmp_path / "s.toml"),
        )


def test_quads_uvs_and_normals_per_corner(tmp_path):
    s = build_scene(
        doc(
            {"type": "diffuse"},
            uvs=[[0, 0], [1, 0], [1, 1], [0, 1]],
            normals=[[0, 0, 2], [0, 1, 1], [0, 0, 1], [1, 0, 1]],
        ),
        str(tmp_path / "s.toml"),
    ).arrays
    assert np.allclose(s.tri_uv, [[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]])
    h = np.sqrt(0.5)
    assert np.allclose(
        s.tri_ns, [[[0, 0, 1], [0, h, h], [0, 0, 1]], [[0, 0, 1], [0, 0, 1], [h, 0, h]]]
    )
    with pytest.raises(
        VmlabError, match=r"shapes\[0\]\.uvs: expected one \[u, v\] per vertex \(4\)"
    ):
        build_scene(doc({"type": "diffuse"}, uvs=[[0, 0]]), str(tmp_path / "s.toml"))


OBJ = """v 0 0 0
v 1 0 0
v 0 1 0
vt 0 0.25
vt 1 0
vt 0 1
vn 0 0.6 0.8
vn 0 0 1
vn 0 0 1
f 1/1/1 2/2/2 3/3/3
"""


@pytest.mark.parametrize(
    "keys,uv_v0,ns",
    [
        ({}, 0.75, [0, 0.6, 0.8]),  # Mitsuba's OBJ default: flip_tex_coords = true
        ({"flip_tex_coords": False}, 0.25, [0, 0.6, 0.8]),
        ({"face_normals": True}, 0.75, None),
        ({"flip_normals": True}, 0.75, [0, -0.6, -0.8]),
    ],
)
def test_mesh_reads_uvs_and_normals(tmp_path, keys, uv_v0, ns):
    (tmp_path / "m.obj").write_text(OBJ)
    d = doc({"type": "diffuse"})
    d["shapes"] = [dict({"type": "mesh", "file": "m.obj", "material": "a"}, **keys)]
    s = build_scene(d, str(tmp_path / "s.toml")).arrays
    c = int(
        np.argmin(np.abs(s.tri_v[0]).sum(axis=1))
    )  # the corner at the file's vertex 1, (0, 0, 0)
    assert np.isclose(s.tri_uv[0, c, 1], uv_v0)
    if ns is None:
        assert s.tri_ns.shape[0] == 0
    else:
        assert np.allclose(s.tri_ns[0, c], ns)
        winding = np.cross(s.tri_v[0, 1] - s.tri_v[0, 0], s.tri_v[0, 2] - s.tri_v[0, 0])
        assert np.dot(winding, s.tri_ns[0, 1]) > 0  # flip_normals turns the face too


def test_ply_mesh_keeps_its_tex_coords(tmp_path):
    """PLY: vertex normals and uvs read, v not flipped (Mitsuba flips OBJ's only)."""
    (tmp_path / "m.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        "property float u\nproperty float v\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 0 0.6 0.8 0 0.25\n1 0 0 0 0 1 1 0\n0 1 0 0 0 1 0 1\n3 0 1 2\n"
    )
    d = doc({"type": "diffuse"})
    d["shapes"] = [{"type": "mesh", "file": "m.ply", "material": "a"}]
    s = build_scene(d, str(tmp_path / "s.toml")).arrays
    assert np.allclose(s.tri_uv[0], [[0, 0.25], [1, 0], [0, 1]])
    assert np.allclose(s.tri_ns[0, 0], [0, 0.6, 0.8], atol=1e-7)
