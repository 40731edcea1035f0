"""Mitsuba scene XML import (vmlab/scene/mitsuba_xml.py): translation of both dialects, defaults
and -D, include, ref, serialized meshes, warnings and --strict, errors, `vmlab convert`; the
translation table against what the plugins read and against docs/mitsuba-import.md."""

import math
import os
import re
import shutil

import numpy as np
import pytest

from vmlab.cli import main
from vmlab.errors import VmlabError
from vmlab.scene import primitives
from vmlab.scene.format import build_scene, tomllib
from vmlab.scene.mitsuba_plugins import ANY, TABLE, lookup
from vmlab.scene.mitsuba_serialized import read_serialized, write_serialized
from vmlab.scene.mitsuba_toml import dumps
from vmlab.scene.mitsuba_xml import read_xml

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "xml")
SCENE_XML = os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "vmlab", "configs", "scenes", "xml"
)
HEAD = '<scene version="3.0.0">\n'
SENSOR = (
    '<sensor type="perspective"><float name="fov" value="40"/><transform name="to_world">'
    '<lookat origin="0, -4, 1" target="0, 0, 1" up="0, 0, 1"/></transform>'
    '<film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/>'
    '<rfilter type="box"/></film></sensor>\n'
    '<integrator type="path"><integer name="max_depth" value="4"/>'
    "</integrator>\n"
)
FLOOR = '<shape type="rectangle"><bsdf type="twosided"><bsdf type="diffuse"/></bsdf></shape>\n'
LIGHT = (
    '<emitter type="point"><point name="position" x="0" y="0" z="2"/>'
    '<rgb name="intensity" value="1"/></emitter>\n'
)


def scene_file(tmp_path, body, name="s.xml", head=HEAD, sensor=SENSOR):
    p = tmp_path / name
    p.write_text(head + sensor + body + "</scene>\n")
    return str(p)


def test_the_0x_dialect_is_upgraded_to_the_3x_names():
    """asym-v06.xml (camelCase, <lookAt>, <srgb>, <spectrum>) and its Mitsuba 3 twin give one
    scene."""
    a, wa, _ = read_xml(os.path.join(DATA, "asym-v06.xml"))
    b, wb, _ = read_xml(os.path.join(DATA, "asym-mirror.xml"))
    assert wa == wb == []
    a.pop("name"), b.pop("name")
    red_a, red_b = (
        a["materials"].pop("shape5-bsdf")["albedo"],
        b["materials"].pop("shape5-bsdf")["albedo"],
    )
    assert np.allclose(
        red_a, red_b, rtol=0, atol=1e-6
    )  # the twin holds the sRGB colour decoded to 6 places
    assert a == b
    assert (
        a["camera"]["to_world"][0] == {"scale": [-1.0, 1.0, 1.0]} and a["camera"]["fov_axis"] == "y"
    )
    assert a["integrator"] == {"max_depth": 6}
    assert a["materials"]["shape6-bsdf"] == {"type": "glass", "ior": 1.5 / 1.000277}  # extIOR "air"


def test_defaults_and_D_overrides(tmp_path):
    path = os.path.join(DATA, "asym.xml")
    doc = read_xml(path)[0]
    assert doc["shapes"][-1]["emission"] == [8.0, 8.0, 8.0]
    doc = read_xml(path, defines={"light": "2.5"})[0]
    assert doc["shapes"][-1]["emission"] == [2.5, 2.5, 2.5]
    with pytest.raises(
        VmlabError, match=r"-D lihgt: the scene .* has no parameter \$lihgt \(defined: light, spp\)"
    ):
        read_xml(path, defines={"lihgt": "2"})
    f = scene_file(
        tmp_path, FLOOR + '<emitter type="constant"><rgb name="radiance" value="$sky"/></emitter>'
    )
    with pytest.raises(
        VmlabError,
        match=r"s.xml:5: <rgb name=\"radiance\">: attribute 'value': \$sky is not "
        r"defined .*-D sky=VALUE",
    ):
        read_xml(f)
    assert read_xml(f, defines={"sky": "0.5"})[0]["lights"] == [
        {"type": "background", "radiance": [0.5] * 3}
    ]


def test_include_and_ref(tmp_path):
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "materials.xml").write_text(
        '<scene version="0.6.0"><bsdf type="diffuse" id="wall">'
        '<spectrum name="reflectance" value="0.25"/></bsdf>'
        '<bsdf type="twosided" id="both"><ref id="wall"/></bsdf></scene>'
    )
    f = scene_file(
        tmp_path,
        '<include filename="parts/materials.xml"/>'
        '<shape type="cube"><ref id="both"/></shape>' + LIGHT,
    )
    doc = read_xml(f)[0]
    assert doc["materials"] == {"both": {"type": "diffuse", "albedo": 0.25}}
    assert doc["shapes"] == [{"type": "cube", "material": "both"}]
    (tmp_path / "loop.xml").write_text(
        '<scene version="3.0.0"><include filename="loop.xml"/></scene>'
    )
    with pytest.raises(VmlabError, match="include cycle"):
        read_xml(str(tmp_path / "loop.xml"))


@pytest.mark.parametrize(
    "body, fragment",
    [
        (
            '<shape type="cube"><ref id="nothing"/></shape>',
            r"s.xml:5: <ref id=\"nothing\">: attribute 'id': undefined reference 'nothing'",
        ),
        (
            '<shape type="obj"><string name="filename" value="missing.obj"/></shape>',
            r"s.xml:5: <string name=\"filename\">: attribute 'value': file not found: missing.obj",
        ),
        (
            '<shape type="sphere"><float name="radius" value="large"/>' + "</shape>",
            r"s.xml:5: <float name=\"radius\">: attribute 'value': "
            r"expected a float value, got 'large'",
        ),
        (
            '<shape type="rectangle"><bsdf type="diffuse">'
            '<texture type="bitmap" name="reflectance">'
            '<string name="filename" value="wood.png"/></texture></bsdf></shape>',
            r"<string name=\"filename\">: attribute 'value': file not found: wood.png",
        ),
        (
            '<shape type="sphere"><bsdf type="diffuse">'
            '<rgb name="reflectance" value="0.1, 0.2"/></bsdf></shape>',
            r"<rgb name=\"reflectance\">: attribute 'value': expected a rgb value, got '0.1, 0.2'",
        ),
        (
            '<shape type="cube"><ref name="interior" id="fog"/></shape>'
            '<medium type="fluid" id="fog"/>',
            r"s.xml:5: <medium type=\"fluid\" id=\"fog\">: attribute 'type': medium type "
            r"'fluid' is not supported; allowed: homogeneous, heterogeneous",
        ),
        (
            '<medium type="homogeneous" id="fog"><phase type="rayleigh"/></medium>',
            r"<phase type=\"rayleigh\">: attribute 'type': phase function 'rayleigh' is not "
            r"supported; allowed: isotropic, hg",
        ),
        (
            '<shape type="cube"><bsdf type="diffuse"></shape>',
            r"s.xml:5: malformed XML: mismatched tag",
        ),
    ],
)
def test_errors_name_file_element_and_attribute(tmp_path, body, fragment, capsys):
    f = scene_file(tmp_path, FLOOR.replace("\n", "") + "\n" + body + LIGHT)
    with pytest.raises(VmlabError, match=fragment):
        read_xml(f)
    # the command line: one line `vmlab: error: ...`, status 2, no traceback
    assert main(["render", "--scene", f, "--iterations", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "vmlab: error:" in err and "Traceback" not in err


def test_unsupported_features_warn_once_each_and_strict_makes_them_errors(tmp_path):
    sensor = SENSOR.replace('<rfilter type="box"/>', '<rfilter type="lanczos"/>')
    body = (
        '<shape type="rectangle"><bsdf type="bumpmap"><texture type="checkerboard"/>'
        '<bsdf type="twosided"><bsdf type="diffuse"/></bsdf></bsdf></shape>'
        '<shape type="rectangle"><bsdf type="twosided"><bsdf type="diffuse">'
        '<float name="sheen" value="1"/>'
        '</bsdf></bsdf></shape><shape type="hair"/>' + LIGHT
    )
    f = scene_file(tmp_path, body, sensor=sensor)
    doc, warnings, _ = read_xml(f)
    assert len(warnings) == 4, warnings
    assert (
        "reconstruction filter 'lanczos' is not supported: vmlab renders with a box"
        in (warnings[0])
    )
    assert "bsdf 'bumpmap' is not supported: the bump map ignored" in warnings[1]
    assert "parameter 'sheen' of <bsdf type=\"diffuse\"> is not supported: dropped" in warnings[2]
    assert "shape type 'hair' is not supported: dropped" in warnings[3]
    assert len(doc["shapes"]) == 2
    with pytest.raises(VmlabError, match="lanczos.*an error under --strict"):
        read_xml(f, strict=True)


def test_bare_bsdfs_are_one_sided():
    """Mitsuba's reflective BSDFs are black from the back: the scene format's `two_sided = false`
    (docs/mitsuba-import.md); a twosided wrapper's BSDF keeps the default."""
    doc, _, _ = read_xml(os.path.join(DATA, "spec-plugins.xml"))
    bare = doc["materials"]["bare"]
    assert bare["two_sided"] is False
    assert doc["materials"]["rough-metal"]["two_sided"] is False  # a type of the spec: its key
    assert "two_sided" not in doc["materials"]["both"]


def test_every_plugin_of_the_spec_translates():
    """spec-plugins.xml holds each BSDF, texture and emitter of the format
    (docs/mitsuba-import.md)."""
    doc, warnings, _ = read_xml(os.path.join(DATA, "spec-plugins.xml"))
    m = doc["materials"]
    tex = os.path.join(DATA, "checker.png")
    assert m["gold"] == {"type": "conductor", "material": "Au", "two_sided": False}
    assert m["rough-metal"] == {
        "type": "roughconductor",
        "eta": [0.2, 0.9, 1.1],
        "k": [3.9, 2.4, 2.2],
        "distribution": "ggx",
        "alpha_u": 0.05,
        "alpha_v": 0.3,
        "two_sided": False,
    }
    assert m["coated"] == {
        "type": "plastic",
        "diffuse_reflectance": [0.1, 0.2, 0.5],
        "int_ior": 1.9,
        "nonlinear": True,
        "two_sided": False,
    }
    assert m["rough-coated"] == {
        "type": "roughplastic",
        "diffuse_reflectance": 0.5,
        "distribution": "beckmann",
        "alpha": 0.2,
        "two_sided": False,
    }
    assert m["tinted-glass"] == {
        "type": "dielectric",
        "int_ior": 1.333,
        "ext_ior": 1.000277,
        "specular_transmittance": [0.9, 0.8, 0.7],
    }
    assert m["frosted"] == {
        "type": "roughdielectric",
        "int_ior": 1.5046,
        "ext_ior": 1.0,
        "alpha": 0.3,
    }
    assert m["pane"] == {"type": "thindielectric", "int_ior": 1.5046, "ext_ior": 1.000277}
    assert m["two-faced"] == {
        "type": "twosided",
        "bsdf": "two-faced-front",
        "back": "two-faced-back",
    }
    assert m["both"] == {
        "type": "diffuse",
        "albedo": {
            "type": "bitmap",
            "filename": tex,
            "raw": False,
            "filter_type": "nearest",
            "to_uv": {"scale": [4.0, 2.0], "offset": [0.0, 0.0]},
        },
    }
    assert m["two-faced-back"]["albedo"] == "checks"
    assert doc["textures"]["checks"] == {
        "type": "checkerboard",
        "color0": 0.9,
        "color1": [0.1, 0.1, 0.3],
        "to_uv": {"scale": [8.0, 8.0], "offset": [0.5, 0.0]},
    }
    lights = {l["type"]: l for l in doc["lights"]}
    assert lights["spot"] == {
        "type": "spot",
        "intensity": [20.0, 20.0, 20.0],
        "cutoff_angle": 30.0,
        "beam_width": 20.0,
        "to_world": [
            {
                "lookat": {
                    "origin": [0.0, 0.0, 3.0],
                    "target": [0.0, 0.0, 0.0],
                    "up": [0.0, 1.0, 0.0],
                }
            }
        ],
    }
    assert np.allclose(lights["directional"]["direction"], [0, 0, -1])  # to_world's +z
    assert lights["directional"]["irradiance"] == [2.0, 2.0, 2.0]
    assert lights["envmap"] == {
        "type": "envmap",
        "filename": os.path.join(DATA, "sky.exr"),
        "scale": 0.5,
        "to_world": [{"rotate": {"axis": [1.0, 0.0, 0.0], "angle": 90.0}}],
    }
    assert lights["point"]["position"] == [1.0, 2.0, 3.0]  # to_world's origin
    assert doc["shapes"][0]["emission"] == [3.0, 3.0, 3.0] and doc["shapes"][0]["type"] == "sphere"
    assert not warnings, warnings


EMITTER_SCALE = {  # what a 0.x scale multiplies, as doc[...] holds it
    '<shape type="sphere"><emitter type="area"><rgb name="radiance" value="1.5"/>{s}</emitter>'
    "</shape>": ("shapes", "emission"),
    '<emitter type="point"><rgb name="intensity" value="1.5"/>{s}</emitter>': (
        "lights",
        "intensity",
    ),
    '<emitter type="spot"><rgb name="intensity" value="1.5"/>{s}</emitter>': (
        "lights",
        "intensity",
    ),
    '<emitter type="directional"><rgb name="irradiance" value="1.5"/>{s}</emitter>': (
        "lights",
        "irradiance",
    ),
    '<emitter type="constant"><rgb name="radiance" value="1.5"/>{s}</emitter>': (
        "lights",
        "radiance",
    ),
}


def _emitter_type(xml):
    return re.findall(r'emitter type="(\w+)"', xml)[0]


@pytest.mark.parametrize("emitter", EMITTER_SCALE, ids=_emitter_type)
def test_an_emitter_scale_is_read_in_a_0x_file_and_refused_in_a_3x_one(tmp_path, emitter):
    """Mitsuba 0.x multiplied every emitter by its `scale`; Mitsuba 3 reads one on envmap alone
    (tests/test_mitsuba_check.py): a 0.x file's scale is folded in, a 3.x file's is an error
    naming file, line, element and parameter and saying how to fold it in; an included file is
    read by its own version."""
    family, key = EMITTER_SCALE[emitter]
    body = FLOOR + emitter.format(s='\n<float name="scale" value="2"/>') + "\n"
    old = scene_file(tmp_path, body, "old.xml", head='<scene version="0.6.0">\n')
    assert read_xml(old)[0][family][-1][key] == [3.0, 3.0, 3.0]
    what = {"shapes": "radiance"}.get(family, key)
    t = _emitter_type(emitter)
    with pytest.raises(
        VmlabError,
        match=rf'new.xml:6: <float name="scale">: parameter \'scale\' of <emitter type="{t}">: '
        rf"Mitsuba 3 has no scale on this emitter .*multiply the {what} by 2\)",
    ):
        read_xml(scene_file(tmp_path, body, "new.xml"))
    included = scene_file(tmp_path, '<include filename="old.xml"/>\n', "inc.xml", sensor="")
    assert read_xml(included)[0][family][-1][key] == [3.0, 3.0, 3.0]


def test_instances_are_flattened_with_composed_transforms(tmp_path):
    body = (
        '<shapegroup id="pair"><shape type="cube">'
        '<transform name="to_world"><translate x="2"/></transform>'
        '<bsdf type="twosided" id="w"><bsdf type="diffuse"/></bsdf></shape></shapegroup>'
        '<shape type="instance"><ref id="pair"/>'
        '<transform name="to_world"><scale value="0.5"/></transform>'
        "</shape>" + LIGHT
    )
    doc = read_xml(scene_file(tmp_path, body))[0]
    assert doc["shapes"] == [
        {
            "type": "cube",
            "to_world": [{"translate": [2.0, 0.0, 0.0]}, {"scale": 0.5}],
            "material": "w",
        }
    ]
    tri = build_scene(doc, "x").arrays.tri_v
    assert np.allclose(
        tri.reshape(-1, 3).mean(axis=0), [1, 0, 0]
    )  # the cube's centre (2, 0, 0) scaled by 0.5


def _serialized_meshes():
    """A quad (two triangles, float32, with uvs) and a tetrahedron (float64, with normals)."""
    quad = dict(
        vertices=[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
        faces=[[0, 1, 2], [0, 2, 3]],
        uvs=[[0, 0], [1, 0], [1, 1], [0, 1]],
        name="quad",
    )
    tv = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float64) + 0.1
    tet = dict(
        vertices=tv,
        faces=[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        normals=tv / np.linalg.norm(tv, axis=1)[:, None],
        double=True,
        name="tet",
    )
    return quad, tet


@pytest.mark.parametrize("version", [3, 4])
def test_serialized_meshes_read_from_the_published_layout(tmp_path, version):
    quad, tet = _serialized_meshes()
    p = str(tmp_path / "m.serialized")
    write_serialized(p, [quad, tet], version=version)
    a, b = read_serialized(p, 0), read_serialized(p, 1)
    assert a["vertices"].dtype == np.float32 and np.array_equal(a["faces"], quad["faces"])
    assert np.array_equal(a["uvs"], np.array(quad["uvs"], np.float32)) and a["normals"] is None
    assert (
        b["double"]
        and np.array_equal(b["vertices"], tet["vertices"])
        and np.allclose(b["normals"], tet["normals"])
    )
    assert (a["name"], b["name"]) == (("quad", "tet") if version == 4 else ("", ""))
    with pytest.raises(ValueError, match=r"shape_index 2 out of range: the file holds 2 meshes"):
        read_serialized(p, 2)


def test_serialized_mesh_matches_the_mitsuba_reading():
    """The tetrahedron serialized by the test writer has, as Mitsuba 3 reads it, the same area."""
    mitsuba_reference = pytest.importorskip("mitsuba_reference")
    if not mitsuba_reference.available():
        pytest.skip("Mitsuba 3 is not installed")
    import tempfile

    import mitsuba as mi

    _, tet = _serialized_meshes()
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "t.serialized")
        write_serialized(p, [tet])
        area = mi.load_dict({"type": "serialized", "filename": p}).surface_area()
    tri = tet["vertices"][np.array(tet["faces"])]
    mine = (
        0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    )
    assert float(area[0] if hasattr(area, "__len__") else area) == pytest.approx(mine, rel=1e-6)


def _roundtrip_scene(tmp_path):
    quad, tet = _serialized_meshes()
    write_serialized(str(tmp_path / "meshes.serialized"), [quad, tet])
    shutil.copy(os.path.join(DATA, "tri.ply"), tmp_path / "tri.ply")
    body = (
        '<bsdf type="twosided" id="w"><bsdf type="diffuse">'
        '<rgb name="reflectance" value="0.6, 0.5, 0.4"/>'
        '</bsdf></bsdf><bsdf type="dielectric" id="g"><float name="int_ior" value="1.45"/></bsdf>'
        '<shape type="rectangle"><transform name="to_world"><scale value="3"/></transform>'
        '<ref id="w"/></shape>'
        '<shape type="serialized"><string name="filename" value="meshes.serialized"/>'
        '<integer name="shape_index" value="1"/><ref id="w"/></shape>'
        '<shape type="ply"><string name="filename" value="tri.ply"/><transform name="to_world">'
        '<translate x="-1.5"/></transform><ref id="w"/></shape>'
        '<shape type="cylinder"><float name="radius" value="0.3"/>'
        '<point name="p0" x="1" y="0" z="0"/>'
        '<point name="p1" x="1" y="0" z="1"/><ref id="w"/></shape>'
        '<shape type="sphere"><point name="center" x="0" y="-1" z="0.5"/>'
        '<float name="radius" value="0.4"/>'
        '<ref id="g"/></shape>'
        '<shape type="disk"><transform name="to_world"><scale value="0.5"/>'
        '<rotate x="1" angle="180"/><translate z="2.5"/></transform><ref id="w"/>'
        '<emitter type="area"><rgb name="radiance" value="9"/>'
        "</emitter></shape>" + LIGHT
    )
    return scene_file(tmp_path, body)


def test_convert_round_trip_renders_bit_for_bit(tmp_path, capsys):
    f = _roundtrip_scene(tmp_path)
    out = tmp_path / "out" / "scene.toml"
    out.parent.mkdir()
    assert main(["convert", f, "--out", str(out)]) == 0
    assert (out.parent / "meshes-1.ply").is_file()  # the serialized mesh beside the TOML
    text = out.read_text()
    assert 'file = "meshes-1.ply"' in text and 'file = "../tri.ply"' in text
    import vmlab

    for alg in ("pt", "vcm"):
        a = vmlab.render(f, algorithm=alg, iterations=2, seed=7)
        b = vmlab.render(str(out), algorithm=alg, iterations=2, seed=7)
        assert a.shape == (16, 16, 3) and a.mean() > 0  # the film size of the XML
        assert np.array_equal(a, b), alg


def test_dumps_reads_back_the_same_document():
    for name in ("asym.xml", "asym-v06.xml", "spec-plugins.xml"):
        doc = read_xml(os.path.join(DATA, name))[0]
        assert tomllib.loads(dumps(doc)) == doc


def test_render_defaults_from_film_and_integrator():
    from vmlab.settings import RenderSettings

    s = RenderSettings(scene=os.path.join(DATA, "asym.xml"))
    assert s.resolution == (48, 32) and s.max_length == 6
    s = RenderSettings(scene=os.path.join(DATA, "asym.xml"), resolution=20, max_length=3)
    assert s.resolution == (20, 20) and s.max_length == 3
    s = RenderSettings(scene="cbox-spheres-ceiling")
    assert s.resolution == (256, 256) and s.max_length == 10


def test_strict_and_D_on_the_render_command(tmp_path, capsys):
    f = os.path.join(DATA, "asym.xml")
    out = tmp_path / "a.exr"
    assert (
        main(
            [
                "render",
                "--scene",
                f,
                "-D",
                "light=0",
                "--iterations",
                "1",
                "--quiet",
                "--output",
                str(out),
                "--strict",
            ]
        )
        == 0
    )
    assert main(["render", "--scene", f, "-D", "light", "--iterations", "1", "--quiet"]) == 2
    assert "-D: expected NAME=VALUE" in capsys.readouterr().err
    assert (
        main(
            [
                "render",
                "--scene",
                "cbox-spheres-ceiling",
                "--strict",
                "--iterations",
                "1",
                "--quiet",
            ]
        )
        == 2
    )
    assert "for Mitsuba XML scenes" in capsys.readouterr().err


# ---- primitives


def _area(tri):
    return (
        0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    )


@pytest.mark.parametrize("segments", [8, 64])
def test_primitives_keep_mitsubas_area_and_face_outward(segments):
    v, f, n, uv = primitives.disk(segments)
    assert _area(v[f]) == pytest.approx(math.pi, rel=1e-12)
    v, f, n, uv = primitives.cylinder([0, 0, 0], [0, 0, 2], 0.5, segments)
    tri = v[f]
    assert _area(tri) == pytest.approx(2 * math.pi * 0.5 * 2, rel=1e-12)
    out = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(
        np.einsum("ij,ij->i", out, tri.mean(axis=1) * [1, 1, 0]) > 0
    )  # away from the axis
    v, f, n, uv = primitives.cube()
    tri = v[f]
    out = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert _area(tri) == pytest.approx(24) and np.all(
        np.einsum("ij,ij->i", out, tri.mean(axis=1)) > 0
    )
    assert np.allclose(out / np.linalg.norm(out, axis=1)[:, None], n[f[:, 0]])
    v, f, n, uv = primitives.rectangle()
    assert _area(v[f]) == 4 and np.allclose(np.cross(v[1] - v[0], v[2] - v[0]), [0, 0, 4])
    assert np.allclose(uv, (v[:, :2] + 1) / 2)


def test_primitive_areas_agree_with_mitsuba():
    """Each primitive under one general to_world (rotation, non-uniform scale) has Mitsuba 3's
    area."""
    import mitsuba_reference

    if not mitsuba_reference.available():
        pytest.skip("Mitsuba 3 is not installed")
    import mitsuba as mi

    from vmlab.scene.fields import Fields
    from vmlab.scene.transform import parse_transform

    doc = {
        "camera": {"position": [0, -5, 0], "look_at": [0, 0, 0], "up": [0, 0, 1], "fov": 40},
        "materials": {"w": {"type": "diffuse"}},
        "lights": [{"type": "point", "position": [0, 0, 5], "intensity": 1}],
    }
    t = [
        {"scale": [2, 1, 0.5]},
        {"rotate": {"axis": [1, 1, 0], "angle": 40}},
        {"translate": [0.3, 0, 1]},
    ]
    m = mi.ScalarTransform4f(parse_transform(Fields("x"), t, "to_world").tolist())
    for kind, extra in (
        ("rectangle", {}),
        ("cube", {}),
        ("disk", {}),
        ("cylinder", {"radius": 0.3}),
    ):
        if kind in (
            "disk",
            "cylinder",
        ):  # Mitsuba's analytic area assumes a similarity: a uniform scale
            t_k, m_k = (
                [{"scale": 0.7}, t[1]],
                mi.ScalarTransform4f(
                    parse_transform(Fields("x"), [{"scale": 0.7}, t[1]], "to_world").tolist()
                ),
            )
        else:
            t_k, m_k = t, m
        scene = build_scene(
            dict(doc, shapes=[dict(type=kind, material="w", to_world=t_k, **extra)]), "x"
        )
        a = mi.load_dict(dict(type=kind, to_world=m_k, **extra)).surface_area()
        ref = float(a[0] if hasattr(a, "__len__") else a)
        assert _area(scene.arrays.tri_v) == pytest.approx(ref, rel=1e-6), kind  # Mitsuba: float32


# ---- the translation table (vmlab/scene/mitsuba_plugins.py) and docs/mitsuba-import.md


def _docs_tool():
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "tools", "generate_mitsuba_docs.py")
    spec = importlib.util.spec_from_file_location("generate_mitsuba_docs", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_docs_plugin_tables_are_the_translation_table():
    """docs/mitsuba-import.md's plugin tables are what tools/generate_mitsuba_docs.py writes from
    the table: each documented plugin and parameter is a translated one, and each translated one
    is documented."""
    tool = _docs_tool()
    with open(tool.DOC, encoding="utf-8") as f:
        text = f.read()
    assert tool.render(text) == text, "run python tools/generate_mitsuba_docs.py"


# every plugin type of the table not in the project's XML files (spec-plugins.xml, the library)
EVERY_OTHER_PLUGIN = """
<bsdf type="roughdiffuse" id="rd"><float name="alpha" value="0.3"/></bsdf>
<bsdf type="phong" id="ph"><float name="exponent" value="20"/></bsdf>
<bsdf type="mask" id="m1"><ref id="rd"/></bsdf>
<bsdf type="bumpmap" id="m2"><ref id="ph"/></bsdf>
<bsdf type="normalmap" id="m3"><ref id="rd"/></bsdf>
<bsdf type="blendbsdf" id="m4"><ref id="rd"/></bsdf>
<bsdf type="coating" id="m5"><ref id="rd"/></bsdf>
<bsdf type="roughcoating" id="m6"><ref id="rd"/></bsdf>
<shape type="obj"><string name="filename" value="quad.obj"/><ref id="m1"/></shape>
<shape type="obj"><string name="filename" value="quad.obj"/><ref id="m2"/></shape>
<shape type="obj"><string name="filename" value="quad.obj"/><ref id="m3"/></shape>
<shape type="serialized"><string name="filename" value="m.serialized"/><ref id="m4"/></shape>
<shape type="rectangle"><ref id="m5"/></shape>
<shape type="cube"><ref id="m6"/></shape>
<shape type="rectangle"><bsdf type="null"/></shape>
<shapegroup id="g"><shape type="disk"/></shapegroup>
<shape type="instance"><ref id="g"/></shape>
<shape type="shapegroup"/>
<integrator type="adaptive"><integrator type="path"/></integrator>
"""


def test_each_plugin_reads_the_parameters_its_table_entry_lists(tmp_path, monkeypatch):
    """Every parameter a plugin's function asks for is in its table entry (`params` or
    `ignored`), and every listed one is asked for: the docs' parameter lists are the code's. Each
    plugin type of the table is met at least once."""
    from vmlab.scene import mitsuba_document

    reads, seen = {}, set()

    class Props(dict):
        def pop(self, name, *default):
            if not name.startswith("#"):  # nested plugins, not parameters
                reads.setdefault(self.key, set()).add(name)
            return super().pop(name, *default)

    props = mitsuba_document.Document.props

    def recording(self, node):
        out = Props(props(self, node))
        out.key = (node.tag, node.attrib.get("type"))
        seen.add(out.key)
        return out

    monkeypatch.setattr(mitsuba_document.Document, "props", recording)
    quad, _ = _serialized_meshes()
    write_serialized(str(tmp_path / "m.serialized"), [quad])
    (tmp_path / "quad.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n")
    thinlens = SENSOR.replace(
        '"perspective">', '"thinlens"><float name="aperture_radius" value="0.1"/>'
    )
    files = [os.path.join(DATA, "spec-plugins.xml"), os.path.join(DATA, "asym-v06.xml")]
    files += [os.path.join(SCENE_XML, f) for f in sorted(os.listdir(SCENE_XML))]
    files.append(scene_file(tmp_path, EVERY_OTHER_PLUGIN + LIGHT, sensor=thinlens))
    for t, param in (("tent", '<float name="radius" value="1.5"/>'), ("gaussian", "")):
        sensor = SENSOR.replace('<rfilter type="box"/>', f'<rfilter type="{t}">{param}</rfilter>')
        files.append(scene_file(tmp_path, LIGHT, name=f"{t}.xml", sensor=sensor))
    for f in files:
        read_xml(f, mesh_dir=str(tmp_path))  # serialized meshes listed, not written
    for e in TABLE:
        met = [(e.family, t) for t in e.types if (e.family, t) in seen]
        if e.types == (ANY,):  # every type the corpus has (an integrator wrapping another: its own)
            met = [k for k in reads if k[0] == e.family and lookup(*k) is e]
        assert len(met) >= (1 if e.types == (ANY,) else len(e.types)), (e.family, e.types)
        for key in met:
            assert reads.get(key, set()) == set(e.params + e.ignored), key


@pytest.mark.parametrize("family", ["shape", "texture", "emitter"])
def test_an_unsupported_type_is_told_the_table_types(tmp_path, family):
    """The warning for a type the table lacks lists exactly the table's types of its family."""
    body = {
        "shape": '<shape type="hair"/>',
        "texture": '<shape type="cube"><bsdf type="diffuse"><texture type="noise" '
        'name="reflectance"/></bsdf></shape>',
        "emitter": '<emitter type="sun"/>',
    }[family]
    (w,) = read_xml(scene_file(tmp_path, body + LIGHT))[1]
    allowed = set(w.split("allowed: ")[1].split(", "))
    structural = {"shapegroup"}  # a shapegroup is reached through an instance
    assert allowed == {t for e in TABLE if e.family == family for t in e.types} - structural
