"""`vmlab check-import` (vmlab/scene/mitsuba_check.py): vmlab's import of a Mitsuba XML file
against Mitsuba 3's own loader, value by value. Every XML file of the project agrees; a planted
difference is reported naming the element and the parameter, with exit status 1; published
scenes (a checkout of github.com/mitsuba-renderer/mitsuba-data named by VMLAB_MITSUBA_DATA,
which carries no licence to copy its files here) are checked when present."""

import glob
import os
import re

import mitsuba_reference
import pytest

from vmlab.cli import main
from vmlab.errors import VmlabError
from vmlab.scene.mitsuba_check import check

pytestmark = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, "tests", "data", "xml")
LIBRARY = os.path.join(ROOT, "vmlab", "configs", "scenes", "xml")


@pytest.mark.parametrize(
    "name",
    [
        "asym.xml",
        "asym-mirror.xml",
        "cbox-spectral.xml",
        "matpreview.xml",
        "vcm-room.xml",
        "veach-mis.xml",
    ],
)
def test_project_scenes_agree_with_mitsuba(name):
    path = os.path.join(DATA if os.path.isfile(os.path.join(DATA, name)) else LIBRARY, name)
    rep = check(path)
    assert rep.disagreements == [], "\n".join(rep.disagreements)
    assert rep.compared >= 30


def test_every_project_xml_is_checked():
    """The list above (with the two below) is every XML file the project holds."""
    files = {os.path.basename(p) for p in glob.glob(os.path.join(DATA, "*.xml"))}
    files |= {os.path.basename(p) for p in glob.glob(os.path.join(LIBRARY, "*.xml"))}
    assert files == {
        "asym.xml",
        "asym-mirror.xml",
        "asym-v06.xml",
        "cbox-spectral.xml",
        "spec-plugins.xml",
        "matpreview.xml",
        "vcm-room.xml",
        "veach-mis.xml",
    }


def test_a_0x_scene_against_its_3x_twin():
    rep = check(os.path.join(DATA, "asym-v06.xml"), reference=os.path.join(DATA, "asym-mirror.xml"))
    assert rep.disagreements == []
    with pytest.raises(VmlabError, match="Mitsuba 3 does not load it"):
        check(os.path.join(DATA, "asym-v06.xml"))  # Mitsuba 3 reads no 0.x files


def test_spec_plugins_agree_with_mitsuba():
    """spec-plugins.xml, one of each plugin vmlab translates, in every value (its area and
    directional emitters' 0.x `scale` of 2, which Mitsuba 3 refuses, is folded into their
    radiance and irradiance)."""
    rep = check(os.path.join(DATA, "spec-plugins.xml"))
    assert rep.disagreements == [], "\n".join(rep.disagreements)
    assert rep.compared >= 80


SCALE = '<float name="scale" value="2"/>'


@pytest.mark.parametrize(
    "emitter",
    [
        '<shape type="rectangle"><emitter type="area"><float name="radiance" value="1"/>'
        f"{SCALE}</emitter></shape>",
        f'<emitter type="point"><float name="intensity" value="1"/>{SCALE}</emitter>',
        f'<emitter type="spot"><float name="intensity" value="1"/>{SCALE}</emitter>',
        f'<emitter type="directional"><float name="irradiance" value="1"/>{SCALE}</emitter>',
        f'<emitter type="constant"><float name="radiance" value="1"/>{SCALE}</emitter>',
        f'<emitter type="envmap"><string name="filename" value="sky.exr"/>{SCALE}</emitter>',
    ],
    ids=lambda e: re.findall(r'emitter type="(\w+)"', e)[0],
)
def test_an_emitter_scale_is_refused_where_mitsuba_3_refuses_it(tmp_path, emitter):
    """What docs/mitsuba-import.md says of an emitter's `scale`: of the emitters vmlab
    translates, Mitsuba 3 reads it on envmap alone and refuses the file where another has one;
    vmlab refuses the same 3.x files, naming the parameter, and reads the envmap's scale as
    Mitsuba 3 does (a 0.x file's scale: tests/test_mitsuba_xml.py)."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    os.symlink(os.path.join(DATA, "sky.exr"), tmp_path / "sky.exr")
    path = str(tmp_path / "s.xml")
    with open(path, "w") as f:
        f.write(
            '<scene version="3.0.0"><sensor type="perspective"><film type="hdrfilm">'
            '<integer name="width" value="8"/><integer name="height" value="8"/></film></sensor>'
            f'<shape type="sphere"><bsdf type="diffuse"/></shape>{emitter}</scene>'
        )
    if 'type="envmap"' in emitter:
        rep = check(path)  # its scale among the values compared
        assert rep.disagreements == [], "\n".join(rep.disagreements)
    else:
        with pytest.raises(RuntimeError, match='(?s)unreferenced property .*"scale"'):
            mi.load_file(path)
        with pytest.raises(
            VmlabError, match=r"s.xml:1: <float name=\"scale\">: parameter 'scale' "
        ):
            check(path)


def test_a_difference_is_reported_naming_element_and_parameter(tmp_path, capsys):
    """A to_uv rotation vmlab drops (warned) changes the checkerboard's lookups: each differing
    uv is one line naming the shape, its BSDF and the parameter; exit status 1."""
    (tmp_path / "s.xml").write_text(
        """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="perspective"><float name="fov" value="45"/>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="8"/>
        </film></sensor>
    <texture type="checkerboard" id="tex">
        <transform name="to_uv"><rotate z="1" angle="30"/><scale value="4"/></transform>
    </texture>
    <shape type="rectangle" id="floor">
        <bsdf type="diffuse" id="floor-bsdf"><ref name="reflectance" id="tex"/></bsdf>
        <emitter type="area"><rgb name="radiance" value="1"/></emitter>
    </shape>
</scene>
"""
    )
    rc = main(["check-import", str(tmp_path / "s.xml")])
    out = capsys.readouterr().out
    assert rc == 1
    bad = [line for line in out.splitlines() if "reflectance texture at uv" in line]
    assert bad and all('s.xml:9: <shape type="rectangle" id="floor">' in b for b in bad)
    assert "(bsdf 'floor-bsdf')" in bad[0] and "Mitsuba 3" in bad[0]
    assert "note: vmlab warned" in out and "to_uv operation 'rotate'" in out
    assert re.search(r"s\.xml: \d+ values compared with Mitsuba 3's loader, \d+ disagreements", out)


def test_a_rotation_about_an_axis_as_written(tmp_path):
    """Mitsuba 3 does not normalise a <rotate> axis (drjit's rotate): (0, 1, 1) also scales,
    and vmlab's import follows it (its surface area and bounding box agree)."""
    (tmp_path / "s.xml").write_text(
        """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="perspective"><float name="fov" value="45"/></sensor>
    <shape type="cube">
        <transform name="to_world"><rotate x="0" y="1" z="1" angle="15"/></transform>
        <emitter type="area"><rgb name="radiance" value="1"/></emitter>
    </shape>
</scene>
"""
    )
    rep = check(str(tmp_path / "s.xml"))
    assert rep.disagreements == [] and rep.compared >= 8


def test_agreement_exits_0(capsys):
    assert main(["check-import", os.path.join(DATA, "asym.xml")]) == 0
    assert ", 0 disagreements" in capsys.readouterr().out


FILTER_SCENE = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="perspective"><float name="fov" value="45"/>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="8"/>
            {}
        </film></sensor>
    <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
</scene>
"""


@pytest.mark.parametrize(
    "rfilter",
    [
        "",  # hdrfilm's default: a gaussian of stddev 0.5
        '<rfilter type="box"/>',
        '<rfilter type="tent"><float name="radius" value="1.5"/></rfilter>',
        '<rfilter type="gaussian"><float name="stddev" value="0.3"/></rfilter>',
    ],
)
def test_the_film_filter_agrees_and_a_misread_one_is_reported(tmp_path, monkeypatch, rfilter):
    """The film's filter: its type and the radius (a gaussian's stddev) of Mitsuba's loaded
    film; a filter vmlab would read wider, or as another type, is one line naming the sensor and
    the parameter."""
    from vmlab.scene import mitsuba_check

    (tmp_path / "s.xml").write_text(FILTER_SCENE.format(rfilter))
    path = str(tmp_path / "s.xml")
    rep = check(path)
    assert rep.disagreements == [], "\n".join(rep.disagreements)
    real = mitsuba_check.build_scene

    def misread(wider):
        def build(doc, file):
            f = doc["film"]["rfilter"]
            if f["type"] == "box":
                f["type"] = "tent"
            elif wider:
                f.update({"stddev": 0.7} if f["type"] == "gaussian" else {"radius": 2.5})
            return real(doc, file)

        monkeypatch.setattr(mitsuba_check, "build_scene", build)
        return check(path).disagreements

    if "box" in rfilter:
        (line,) = misread(False)
        assert line == f"{path}: <sensor>: film rfilter type: vmlab tent, Mitsuba 3 box"
    else:
        (line,) = misread(True)
        param = "radius" if "tent" in rfilter else "stddev"
        assert line.startswith(f"{path}: <sensor>: film rfilter {param}: vmlab ")


def test_a_filter_vmlab_does_not_translate_is_a_disagreement(tmp_path):
    """Mitsuba's lanczos, which vmlab replaces by the box (warned): the check names both."""
    (tmp_path / "s.xml").write_text(FILTER_SCENE.format('<rfilter type="lanczos"/>'))
    rep = check(str(tmp_path / "s.xml"))
    assert rep.disagreements == [
        f"{tmp_path / 's.xml'}: <sensor>: film rfilter type: vmlab box, Mitsuba 3 LanczosSincFilter"
    ]
    assert any("'lanczos' is not supported" in n for n in rep.notes)


MITSUBA_DATA = os.environ.get("VMLAB_MITSUBA_DATA", "")
# the published scenes the check was run on (docs/mitsuba-import.md lists what it found); each
# agrees with Mitsuba 3's loader in every value vmlab translates
PUBLISHED = [
    "scenes/cbox/cbox.xml",
    "scenes/hello.xml",
    "scenes/matpreview/matpreview.xml",
    "docs/scenes/bsdf_diffuse_plain.xml",
    "docs/scenes/bsdf_diffuse_textured.xml",
    "docs/scenes/bsdf_dielectric_glass.xml",
    "docs/scenes/bsdf_roughplastic_ggx.xml",
    "docs/scenes/bsdf_roughconductor_copper.xml",
    "docs/scenes/emitter_spot_no_texture.xml",
    "docs/scenes/shape_cylinder_onesided.xml",
    "docs/scenes/shape_sphere_light_mesh.xml",
    "docs/scenes/texture_checkerboard.xml",
    "tests/scenes/bsdf_spheres/test_arealight_path.xml",
]


@pytest.mark.full
@pytest.mark.skipif(
    not os.path.isdir(MITSUBA_DATA),
    reason="set VMLAB_MITSUBA_DATA to a checkout of github.com/mitsuba-renderer/mitsuba-data",
)
@pytest.mark.parametrize("rel", PUBLISHED)
def test_published_scenes_agree_with_mitsuba(rel):
    rep = check(os.path.join(MITSUBA_DATA, rel))
    assert rep.disagreements == [], "\n".join(rep.disagreements)
