"""Fault injection, end to end: damaged inputs, colliding outputs, numbers at the edges, library
messages. Each test plays one failure a user can meet and checks that vmlab refuses it with one
line naming the file and element (or flag) before any work, never ends with status 0 and a wrong
result (docs/experiments.md, "What is stored, what is checked, how to recover")."""

import os
import re
import struct
import zlib

import numpy as np
import pytest

from vmlab.cli import main
from vmlab.errors import VmlabError
from vmlab.film import read_exr, write_exr
from vmlab.scene import load_scene
from vmlab.scene.mitsuba_serialized import SerializedError, read_serialized, write_serialized
from vmlab.settings import RenderSettings

FLOOR = """
name = "floor"
[camera]
position = [0.0, -1.6, 1.2]
look_at = [0.0, 0.0, 0.0]
up = [0, 0, 1]
fov = 40.0
[[lights]]
type = "point"
position = [0.0, 0.0, 0.25]
intensity = [1.0, 1.0, 1.0]
"""


def quad_scene(tmp_path, material="albedo = 0.8", extra="", shape=None):
    shape = shape or (
        'type = "quads"\nvertices = [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]\n'
        'quads = [[0, 1, 2, 3]]\nmaterial = "white"\n'
    )
    p = tmp_path / "scene.toml"
    p.write_text(
        FLOOR + f'[materials.white]\ntype = "diffuse"\n{material}\n[[shapes]]\n{shape}\n{extra}'
    )
    return str(p)


def image_file(path, fmt="uint8", size=96):
    import OpenImageIO as oiio

    rng = np.random.default_rng(1)
    img = rng.random((size, size, 3), np.float32)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(size, size, 3, fmt))
    out.write_image(img if fmt != "uint8" else (img * 255).astype(np.uint8))
    out.close()
    return str(path)


def cut(path, fraction=0.6):
    data = open(path, "rb").read()
    with open(path, "wb") as f:
        f.write(data[: int(len(data) * fraction)])
    return path


def garble(path, keep=40):
    data = open(path, "rb").read()
    with open(path, "wb") as f:
        f.write(data[:keep] + np.random.default_rng(2).bytes(len(data) - keep))
    return path


def refused(fn, *match):
    """fn() raises a one-line VmlabError containing each of `match`."""
    with pytest.raises(VmlabError) as e:
        fn()
    text = str(e.value)
    assert "\n" not in text and all(m in text for m in match), text
    return text


# ---- images: textures and environment maps


@pytest.mark.parametrize("ext", ["jpg", "png", "exr", "tif"])
def test_a_texture_cut_short_is_refused(tmp_path, ext):
    """JPEG's reader returns the pixels of a file cut short, filling the missing rows, and says
    so only through has_error: that texture rendered with status 0. The other formats' errors
    said 'cannot read' without the reason."""
    tex = cut(image_file(tmp_path / f"t.{ext}", "float" if ext == "exr" else "uint8"))
    scene = quad_scene(
        tmp_path, material=f'reflectance = {{ type = "bitmap", filename = "t.{ext}" }}'
    )
    refused(lambda: load_scene(scene), "materials.white.reflectance", tex, "truncated or corrupt")


def test_a_garbage_envmap_is_refused(tmp_path):
    """A damaged EXR header makes the image library's message quote raw bytes, which its Python
    binding cannot decode (UnicodeDecodeError: an 'unexpected error', status 1)."""
    env = garble(image_file(tmp_path / "sky.exr", "float"))
    scene = quad_scene(tmp_path, extra='[[lights]]\ntype = "envmap"\nfilename = "sky.exr"\n')
    refused(lambda: load_scene(scene), "lights[1].filename", env, "cannot read image")


@pytest.mark.parametrize("ext", ["png", "exr"])
def test_an_envmap_cut_short_is_refused(tmp_path, ext):
    env = cut(image_file(tmp_path / f"sky.{ext}", "float" if ext == "exr" else "uint8", 256))
    scene = quad_scene(tmp_path, extra=f'[[lights]]\ntype = "envmap"\nfilename = "sky.{ext}"\n')
    refused(lambda: load_scene(scene), "lights[1].filename", env, "truncated or corrupt")


def test_an_image_error_spanning_lines_is_one_line(tmp_path):
    """libpng's report of a file cut short spans three lines, passed through as they were."""
    p = cut(image_file(tmp_path / "preview.png", size=256), 0.7)
    text = refused(lambda: read_exr(p), p, "truncated")
    assert "\n" not in text


# ---- meshes: PLY, OBJ, serialized


def ply_text(vertices, faces, declared=None):
    nv = len(vertices) if declared is None else declared
    head = f"ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n"
    head += f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\n"
    body = "".join(" ".join(map(str, v)) + "\n" for v in vertices)
    body += "".join(f"3 {' '.join(map(str, f))}\n" for f in faces)
    return head + "end_header\n" + body


SQUARE = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]


@pytest.mark.parametrize(
    "faces, vertices, match",
    [
        ([(0, 1, 2), (0, 2, -1)], SQUARE, "face 1 [0, 2, -1]"),  # -1 wrapped to vertex 3
        ([(0, 1, 2), (0, 2, 9)], SQUARE, "face 1 [0, 2, 9]"),  # IndexError, status 1
    ],
    ids=["negative-index", "index-beyond"],
)
def test_a_damaged_ply_is_refused_naming_the_face(tmp_path, faces, vertices, match):
    (tmp_path / "m.ply").write_text(ply_text(vertices, faces))
    scene = quad_scene(tmp_path, shape='type = "mesh"\nfile = "m.ply"\nmaterial = "white"\n')
    refused(lambda: load_scene(scene), "shapes[0].file", "m.ply", match)


@pytest.mark.parametrize(
    "name, text",
    [
        ("m.ply", ply_text(SQUARE, [(0, 1, 2), (0, 2, 2)])),  # a repeated corner
        ("m.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n"),  # collinear
    ],
)
def test_a_mesh_files_degenerate_faces_are_dropped_with_a_warning(tmp_path, capsys, name, text):
    """Exporters write zero-area slivers and Mitsuba 3 loads such meshes: no ray can hit them and
    area sampling never picks them, so they are dropped, saying so, rather than refused."""
    (tmp_path / name).write_text(text)
    shape = f'type = "mesh"\nfile = "{name}"\nmaterial = "white"\n'
    scene = load_scene(quad_scene(tmp_path, shape=shape))
    assert scene.n_triangles == 1
    err = capsys.readouterr().err
    assert "vmlab: warning:" in err and name in err and "1 degenerate" in err and "face 1" in err
    assert err.count("\n") == 1


def test_a_mesh_file_of_only_degenerate_faces_is_refused(tmp_path):
    (tmp_path / "m.ply").write_text(ply_text(SQUARE, [(0, 1, 1)]))
    scene = quad_scene(tmp_path, shape='type = "mesh"\nfile = "m.ply"\nmaterial = "white"\n')
    refused(lambda: load_scene(scene), "shapes[0].file", "m.ply", "holds no triangles")


def test_inline_degenerate_triangles_are_refused(tmp_path):
    shape = (
        'type = "triangles"\nvertices = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]\n'
        'triangles = [[0, 1, 2]]\nmaterial = "white"\n'
    )
    refused(lambda: load_scene(quad_scene(tmp_path, shape=shape)), "shapes[0].triangles", "face 0")


QUAD = dict(vertices=np.array(SQUARE, np.float32), faces=np.array([[0, 1, 2], [0, 2, 3]]), name="q")


def serialized_bytes(raw):
    """One mesh of a version-4 serialized file around the decompressed record `raw`."""
    blob = struct.pack("<HH", 0x041C, 4) + zlib.compress(raw)
    return blob + struct.pack("<Q", 0) + struct.pack("<I", 1)


def record(vertices, faces, extra=b""):
    v = np.asarray(vertices, "<f4")
    return (
        struct.pack("<I", 0x1000)
        + b"q\0"
        + struct.pack("<QQ", len(v), len(faces))
        + v.tobytes()
        + np.asarray(faces, "<u4").tobytes()
        + extra
    )


@pytest.mark.parametrize(
    "raw, match",
    [
        (record([(0, 0, 0), (1, 0, 0), (np.nan, 1, 0)], [(0, 1, 2)]), "vertex 2"),
        (record(SQUARE, [(0, 1, 2), (0, 2, 9)]), "face 1 [0, 2, 9]"),
        (record(SQUARE, [(0, 1, 2)], extra=b"\0" * 12), "bytes after"),
    ],
    ids=["nan-vertex", "index-beyond", "trailing-data"],
)
def test_a_damaged_serialized_mesh_is_refused(tmp_path, raw, match):
    p = tmp_path / "m.serialized"
    p.write_bytes(serialized_bytes(raw))
    with pytest.raises(SerializedError, match=re.escape(match)):
        read_serialized(str(p))


def test_a_serialized_stream_cut_short_is_refused(tmp_path):
    """zlib's decompress returns what it has of a stream cut short, without an error: without
    its last 4 bytes (the Adler-32 checksum) the mesh was read as whole."""
    p = tmp_path / "m.serialized"
    write_serialized(str(p), [QUAD])
    data = p.read_bytes()
    body = data[4:-12]
    p.write_bytes(data[:4] + body[:-4] + struct.pack("<Q", 0) + struct.pack("<I", 1))
    with pytest.raises(SerializedError, match="cut short"):
        read_serialized(str(p))


# ---- outputs


def floor_args(tmp_path, *more):
    return ["render", "--scene", "floor-point", "--resolution", "8", "--iterations", "1"] + [
        str(m) for m in more
    ]


@pytest.mark.parametrize(
    "flags",
    [
        ("--output", "a.exr", "--techniques", "a.exr"),
        ("--png", "t.png", "--techniques", "t.exr"),  # the technique figure is t.png
    ],
    ids=["output-techniques", "png-technique-figure"],
)
def test_one_path_given_twice_is_refused_before_rendering(tmp_path, capsys, flags):
    flags = [str(tmp_path / f) if f.endswith((".exr", ".png")) else f for f in flags]
    assert main(floor_args(tmp_path, "--quiet", *flags)) == 2
    err = capsys.readouterr().err
    assert "one of the two outputs would be lost" in err and err.count("\n") == 1
    assert not os.listdir(tmp_path)


def test_an_output_that_is_an_input_is_refused(tmp_path, capsys):
    tex = image_file(tmp_path / "t.png")
    scene = quad_scene(tmp_path, material='reflectance = { type = "bitmap", filename = "t.png" }')
    before = open(tex, "rb").read()
    args = ["render", "--scene", scene, "--resolution", "8", "--iterations", "1", "--png", tex]
    assert main(args + ["--force"]) == 2
    assert "a file this command reads" in capsys.readouterr().err
    assert open(tex, "rb").read() == before


def test_a_file_vmlab_did_not_write_needs_force(tmp_path, capsys):
    photo = image_file(tmp_path / "photo.png")
    before = open(photo, "rb").read()
    exr = tmp_path / "x.exr"
    assert main(floor_args(tmp_path, "--quiet", "--png", photo)) == 2
    assert "not written by vmlab" in capsys.readouterr().err
    assert open(photo, "rb").read() == before
    assert main(floor_args(tmp_path, "--quiet", "--png", photo, "--output", exr, "--force")) == 0
    # files vmlab wrote say so: rendering to the same paths twice in a row needs no --force
    assert main(floor_args(tmp_path, "--quiet", "--png", photo, "--output", exr)) == 0
    assert open(photo, "rb").read() != before


def test_a_report_keeps_scripts_it_did_not_write(tmp_path, capsys):
    """A new page removes the .js files of its folder that it does not write (an older page's):
    also a user's own script there."""
    (tmp_path / "r_files").mkdir()
    mine = tmp_path / "r_files" / "tool.js"
    mine.write_text("console.log(1)\n")
    assert main(floor_args(tmp_path, "--quiet", "--report", tmp_path / "r.html")) == 2
    assert "not written by vmlab" in capsys.readouterr().err and mine.exists()


def test_a_hard_link_is_the_same_output(tmp_path, capsys):
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    write_exr(str(a), np.ones((2, 2, 3)))
    os.link(a, b)
    assert main(floor_args(tmp_path, "--quiet", "--output", a, "--techniques", b)) == 2
    assert "would be lost" in capsys.readouterr().err


CONVERT_XML = """<scene version="3.0.0">
<sensor type="perspective"><float name="fov" value="40"/>
<transform name="to_world"><lookat origin="0, -3, 2" target="0, 0, 0" up="0, 0, 1"/></transform>
</sensor>
<emitter type="point"><point name="position" x="0" y="0" z="1"/></emitter>
<shape type="serialized"><string name="filename" value="m.serialized"/></shape>
<shape type="ply"><string name="filename" value="m-0.ply"/></shape>
</scene>
"""


def test_convert_names_a_colliding_mesh_uniquely(tmp_path):
    """The scene's own m-0.ply, read by its second shape, was overwritten by the PLY of the
    serialized mesh 0 of m.serialized: both the original and the converted scene changed."""
    write_serialized(str(tmp_path / "m.serialized"), [QUAD])
    tri = [(0, 0, 1), (1, 0, 1), (0, 1, 1)]
    (tmp_path / "m-0.ply").write_text(ply_text(tri, [(0, 1, 2)]))
    before = (tmp_path / "m-0.ply").read_bytes()
    (tmp_path / "s.xml").write_text(CONVERT_XML)
    out = str(tmp_path / "s.toml")
    assert main(["convert", str(tmp_path / "s.xml"), "--out", out]) == 0
    assert (tmp_path / "m-0.ply").read_bytes() == before
    assert "written by vmlab" in (tmp_path / "m-0-1.ply").read_bytes()[:200].decode("latin-1")
    xml, toml = load_scene(str(tmp_path / "s.xml")), load_scene(out)
    assert np.array_equal(xml.arrays.tri_v, toml.arrays.tri_v) and len(toml.arrays.tri_v) == 3
    # converting again replaces its own files and keeps the names
    assert main(["convert", str(tmp_path / "s.xml"), "--out", out]) == 0
    assert not os.path.exists(tmp_path / "m-0-2.ply")


def test_convert_does_not_replace_a_foreign_toml(tmp_path, capsys):
    (tmp_path / "s.xml").write_text(CONVERT_XML.replace("m-0.ply", "m.ply"))
    write_serialized(str(tmp_path / "m.serialized"), [QUAD])
    (tmp_path / "m.ply").write_text(ply_text([(0, 0, 1), (1, 0, 1), (0, 1, 1)], [(0, 1, 2)]))
    (tmp_path / "s.toml").write_text("# my notes\n")
    args = ["convert", str(tmp_path / "s.xml"), "--out", str(tmp_path / "s.toml")]
    assert main(args) == 2
    assert "not written by vmlab" in capsys.readouterr().err
    assert (tmp_path / "s.toml").read_text() == "# my notes\n"
    assert main(args + ["--force"]) == 0


# ---- numbers at the edges


@pytest.mark.parametrize(
    "setting, value",
    [("mis_beta", 1e3), ("max_length", 10**9), ("radius_factor", 50.0)],
)
def test_edge_settings_are_refused(setting, value):
    refused(
        lambda: RenderSettings("floor-point", algorithm="vcm", **{setting: value}),
        "--" + setting.replace("_", "-"),
    )


def test_a_scene_max_depth_beyond_the_bound_is_refused(tmp_path):
    scene = quad_scene(tmp_path, extra="[integrator]\nmax_depth = 1000000000\n")
    refused(lambda: load_scene(scene), "integrator.max_depth", "1 .. 1024")


@pytest.mark.parametrize("flag, value", [("--exposure", "nan"), ("--exposure", "inf")])
def test_edge_flags_are_refused_before_rendering(tmp_path, capsys, flag, value):
    png = tmp_path / "p.png"
    assert main(floor_args(tmp_path, "--quiet", "--png", png, flag, value)) == 2
    assert flag in capsys.readouterr().err and not png.exists()


def test_an_infinite_time_is_refused(tmp_path):
    """--time inf rendered until killed."""
    from vmlab.render import Renderer

    def stop(r):
        raise AssertionError("rendering started")

    r = Renderer(RenderSettings("floor-point", resolution=4))
    refused(lambda: r.run(time=float("inf"), callback=stop), "--time")


def test_a_million_local_workers_are_refused(monkeypatch):
    """--workers 1000000 started that many processes."""
    distributed = pytest.importorskip("dask.distributed")
    from vmlab.distributed import connect

    def started(**kw):
        raise AssertionError("a LocalCluster was started")

    monkeypatch.setattr(distributed, "LocalCluster", started)
    refused(lambda: connect(workers=10**6), "--workers", "at most")


def test_an_experiment_max_length_beyond_the_bound_is_refused(tmp_path):
    from vmlab.exp.config import load_config

    p = tmp_path / "e.toml"
    p.write_text(
        'scenes = ["floor-point"]\nresolution = 8\nmax_length = 1000000000\n'
        '[[methods]]\nalgorithm = "pt"\n[checkpoints]\niterations = [1, 2]\n'
    )
    refused(lambda: load_config(str(p), check_files=False), "max_length")


# ---- messages


def test_a_multi_line_message_is_printed_as_one_line(capsys):
    from vmlab import guard

    def fail(args):
        raise VmlabError("x.png: cannot read image: Read error\nPNG read error: IDAT\nPNG library")

    assert guard.run(fail, None) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("vmlab: error: x.png: cannot read image:")
    assert guard.one_line("a\n\nb  c\na\n") == "a; b c"


def test_no_warning_cites_an_element_the_file_lacks(tmp_path):
    """A scene without <integrator> was warned about as `FILE:0: <integrator type="path">`."""
    from vmlab.scene.mitsuba_xml import read_xml

    (tmp_path / "s.xml").write_text(
        CONVERT_XML.replace('<shape type="serialized">', "<!--", 1).replace(
            "</shape>\n<shape", "--><shape", 1
        )
    )
    (tmp_path / "m-0.ply").write_text(ply_text([(0, 0, 1), (1, 0, 1), (0, 1, 1)], [(0, 1, 2)]))
    _, warnings, _ = read_xml(str(tmp_path / "s.xml"))
    assert len(warnings) == 1 and ":1: <scene>: no <integrator>" in warnings[0], warnings


def test_a_warning_cites_the_element_as_the_file_writes_it(tmp_path):
    """A 0.x scene's camelCase parameter is upgraded to Mitsuba 3's name; the warning cited the
    upgraded name (<float name="some_weird_param">), an element the file does not contain."""
    from vmlab.scene.mitsuba_xml import read_xml

    src = open(os.path.join(os.path.dirname(__file__), "data", "xml", "asym-v06.xml")).read()
    bad = src.replace(
        '<spectrum name="reflectance" value="0.7"/>',
        '<spectrum name="reflectance" value="0.7"/><float name="someWeirdParam" value="1"/>',
        1,
    )
    p = tmp_path / "s.xml"
    p.write_text(bad)
    for name in ("asym.xml", "sky.exr", "tri.ply", "checker.png"):
        src_file = os.path.join(os.path.dirname(__file__), "data", "xml", name)
        if os.path.exists(src_file):
            os.symlink(src_file, tmp_path / name)
    _, warnings, _ = read_xml(str(p))
    assert len(warnings) == 1 and '<float name="someWeirdParam">' in warnings[0], warnings
