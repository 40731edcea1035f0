"""Spectra become the colours Mitsuba 3's RGB variants give them (vmlab/scene/mitsuba_spectra.py),
checked against Mitsuba 3 itself: the same XML loaded by `mi.load_file` and read back with
`mi.traverse` (scalar_rgb), for sampled spectra inline and from a file, uniform spectra, on
reflectances, on every emitter type and on a conductor's eta and k (unbounded); the clamping of
an out-of-gamut colour; and blackbody against a scalar_spectral render (the variant that defines
it). The Cornell box of measured spectra (Mitsuba's classic cbox.xml, Cornell's published data)
is the first case."""

import os

import mitsuba_reference
import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.errors import VmlabError
from vmlab.scene import mitsuba_spectra as spectra
from vmlab.scene.mitsuba_check import check
from vmlab.scene.mitsuba_xml import read_xml

pytestmark = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

# the Cornell box's measured spectra (graphics.cornell.edu/online/box/data.html, as Mitsuba's
# cbox.xml writes them), every fourth sample: still measured curves, a shorter file
_RED = (
    "0.04 0.049 0.057 0.061 0.062 0.06 0.058 0.056 0.057 0.058 0.061 0.067 0.09 0.192 0.402 0.513 "
    "0.606 0.61 0.62 0.642 0.639"
)
_GREEN = (
    "0.092 0.098 0.095 0.101 0.109 0.125 0.229 0.435 0.481 0.441 0.373 0.314 0.266 0.207 0.16 "
    "0.136 0.122 0.117 0.122 0.139 0.152"
)


def _sampled(values, start=400.0, step=16.0):
    return ", ".join(f"{start + step * i:g}:{v}" for i, v in enumerate(values.split()))


RED, GREEN = _sampled(_RED), _sampled(_GREEN)
LIGHT = "400:0, 500:8, 600:15.6, 700:18.4"  # the Cornell box's luminaire

SENSOR = """<integrator type="path"><integer name="max_depth" value="4"/></integrator>
    <sensor type="perspective"><float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/>
    <rfilter type="box"/></film></sensor>"""


def scene(tmp_path, body, name="s.xml"):
    p = tmp_path / name
    p.write_text(f'<scene version="3.0.0">{SENSOR}{body}</scene>\n')
    return str(p)


def traverse(path):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    p = mi.traverse(mi.load_file(path, parallel=False, optimize=False))
    return {k: np.ravel(np.array(p[k], dtype=float)) for k in p.keys() if k.endswith("value")}


def test_cornell_spectra_as_mitsuba_converts_them(tmp_path):
    """Reflectances D65-weighted and clamped to [0, 1]; the luminaire's radiance unweighted."""
    path = scene(
        tmp_path,
        f"""<bsdf type="diffuse" id="red"><spectrum name="reflectance" value="{RED}"/></bsdf>
        <bsdf type="diffuse" id="green"><spectrum name="reflectance" value="{GREEN}"/></bsdf>
        <shape type="rectangle" id="wall"><ref id="red"/></shape>
        <shape type="sphere" id="ball"><ref id="green"/></shape>
        <shape type="disk" id="light"><ref id="green"/>
            <emitter type="area"><spectrum name="radiance" value="{LIGHT}"/></emitter></shape>""",
    )
    doc, warnings, _ = read_xml(path)
    assert warnings == []  # a spectrum converted as Mitsuba converts it is not warned about
    m = traverse(path)
    assert np.allclose(doc["materials"]["red"]["albedo"], m["red.reflectance.value"], rtol=1e-5)
    assert np.allclose(doc["materials"]["green"]["albedo"], m["green.reflectance.value"], rtol=1e-5)
    assert np.allclose(doc["shapes"][2]["emission"], m["light.emitter.radiance.value"], rtol=1e-5)
    # the numbers Mitsuba 3 reports for the full-resolution curves (issue text, cbox.xml)
    assert np.allclose(doc["shapes"][2]["emission"], [20.7108, 10.8546, 2.77115], rtol=1e-4)
    red = np.array(doc["materials"]["red"]["albedo"])
    assert red[0] > 5 * red[1] and red[0] > 5 * red[2]  # red, not the old grey mean
    rep = check(path)
    assert rep.disagreements == [] and rep.compared > 10


@pytest.mark.parametrize(
    "emitter, param",
    [
        ('<shape type="sphere" id="e"><emitter type="area">{}</emitter></shape>', "radiance"),
        ('<emitter type="point" id="e">{}</emitter>', "intensity"),
        ('<emitter type="spot" id="e">{}</emitter>', "intensity"),
        ('<emitter type="directional" id="e">{}</emitter>', "irradiance"),
        ('<emitter type="constant" id="e">{}</emitter>', "radiance"),
    ],
)
@pytest.mark.parametrize("value", ["3", LIGHT])
def test_emitter_spectra_as_mitsuba_converts_them(tmp_path, emitter, param, value):
    """A uniform spectrum on an emitter is the equal-energy illuminant in sRGB (not grey)."""
    body = emitter.format(f'<spectrum name="{param}" value="{value}"/>')
    path = scene(tmp_path, body + '<shape type="rectangle"/>')
    doc, warnings, _ = read_xml(path)
    assert warnings == []
    ours = doc["shapes"][0]["emission"] if "area" in emitter else doc["lights"][0][param]
    key = "e.emitter.radiance.value" if "area" in emitter else f"e.{param}.value"
    assert np.allclose(ours, traverse(path)[key], rtol=1e-5)
    if value == "3":
        assert np.allclose(ours, [3 * 1.20479, 3 * 0.948291, 3 * 0.908916], rtol=1e-5)
    assert check(path).disagreements == []


def test_uniform_spectrum_on_a_reflectance_stays_grey(tmp_path):
    path = scene(
        tmp_path,
        '<bsdf type="diffuse" id="d"><spectrum name="reflectance" value="0.25"/></bsdf>'
        '<shape type="sphere"><ref id="d"/>'
        '<emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>',
    )
    doc, _, _ = read_xml(path)
    assert doc["materials"]["d"]["albedo"] == 0.25
    assert np.allclose(traverse(path)["d.reflectance.value"], 0.25)


def test_spectrum_files_and_conductor_spectra(tmp_path):
    """A .spd file (`wavelength value` lines, # comments) reads as the inline spectrum; a
    conductor's eta and k are D65-weighted but not clamped at 1 (Mitsuba's unbounded)."""
    spd = tmp_path / "red.spd"
    pairs = [p.split(":") for p in RED.split(", ")]
    spd.write_text("# red wall\n" + "".join(f"{w} {v}\n" for w, v in pairs))
    eta = "400:1.6, 500:1.2, 600:0.4, 700:0.2"
    path = scene(
        tmp_path,
        f"""<bsdf type="diffuse" id="file"><spectrum name="reflectance" filename="red.spd"/></bsdf>
        <bsdf type="roughconductor" id="metal"><spectrum name="eta" value="{eta}"/>
            <spectrum name="k" value="{LIGHT}"/></bsdf>
        <shape type="sphere"><ref id="file"/></shape>
        <shape type="rectangle"><ref id="metal"/>
            <emitter type="area"><spectrum name="radiance" filename="red.spd"/></emitter>
        </shape>""",
    )
    doc, warnings, _ = read_xml(path)
    m = traverse(path)
    assert warnings == []
    assert np.allclose(doc["materials"]["file"]["albedo"], m["file.reflectance.value"], rtol=1e-5)
    assert np.allclose(doc["materials"]["metal"]["eta"], m["metal.eta.value"], rtol=1e-5)
    assert np.allclose(doc["materials"]["metal"]["k"], m["metal.k.value"], rtol=1e-5)
    assert max(doc["materials"]["metal"]["k"]) > 10  # unbounded: not clamped at 1
    assert check(path).disagreements == []


def test_out_of_gamut_is_clamped_and_warned_as_mitsuba_does(tmp_path):
    path = scene(
        tmp_path,
        f"""<bsdf type="diffuse" id="d"><spectrum name="reflectance" value="{LIGHT}"/></bsdf>
            <shape type="sphere"><ref id="d"/>
            <emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>""",
    )
    doc, warnings, _ = read_xml(path)
    assert doc["materials"]["d"]["albedo"] == 1.0
    assert len(warnings) == 1 and "out of gamut: clamped to [0, 1]" in warnings[0]
    assert np.allclose(traverse(path)["d.reflectance.value"], 1.0)


def test_blackbody_as_mitsubas_spectral_variant_renders_it(tmp_path):
    """Mitsuba 3's RGB variants cannot evaluate a blackbody; vmlab gives the colour its
    scalar_spectral variant renders (a camera looking at a constant emitter of 4000 K)."""
    import mitsuba as mi

    bb = (
        '<spectrum type="blackbody" name="radiance"><float name="temperature" value="4000"/>'
        "</spectrum>"
    )
    path = scene(tmp_path, f'<emitter type="constant">{bb}</emitter>')
    doc, warnings, _ = read_xml(path)
    assert warnings == []
    ours = np.array(doc["lights"][0]["radiance"])
    mi.set_variant("scalar_spectral")
    try:
        img = np.array(mi.render(mi.load_file(path), spp=512), dtype=float)
    finally:
        mi.set_variant("scalar_rgb")
    theirs = img.reshape(-1, 3).mean(axis=0)  # 64 pixels x 512 spp of wavelength sampling
    assert np.allclose(ours, theirs, rtol=0.01), (ours, theirs)


def test_conversion_matches_the_algorithm_by_hand():
    """The emitter conversion of a flat spectrum over the CIE range is uniform_emitter_rgb; the
    reflectance conversion of a unit spectrum is white (D65 is sRGB's white)."""
    rgb, clamped = spectra.sampled_rgb([360.0, 830.0], [2.0, 2.0], emitter=True)
    assert np.allclose(rgb, spectra.uniform_emitter_rgb(2.0), rtol=2e-3) and not clamped
    rgb, _ = spectra.sampled_rgb([360.0, 830.0], [1.0, 1.0], emitter=False)
    assert np.allclose(rgb, 1.0, atol=2e-3)


@pytest.mark.parametrize(
    "attrs, msg",
    [
        ('value="400:0.5"', "at least two"),
        ('value="500:0.5, 400:0.2"', "increasing"),
        ('value="400:0.5:1, 500:2"', "wavelength:value pairs"),
        ('filename="nope.spd"', "file not found"),
        ('value="0.5" filename="x.spd"', "not both"),
        ('type="regular"', "allowed: blackbody"),
    ],
)
def test_bad_spectra_are_errors_naming_the_element(tmp_path, attrs, msg):
    path = scene(
        tmp_path,
        f'<shape type="sphere"><bsdf type="diffuse"><spectrum name="reflectance" {attrs}/>'
        "</bsdf></shape>",
    )
    with pytest.raises(VmlabError, match=msg) as e:
        read_xml(path)
    assert "s.xml:" in str(e.value) and "<spectrum" in str(e.value)


def test_the_cie_tables_ship_as_package_data():
    here = os.path.dirname(os.path.abspath(spectra.__file__))
    assert os.path.isfile(os.path.join(here, "data", "cie1931_d65_5nm.csv"))
    with open(os.path.join(os.path.dirname(here), "..", "pyproject.toml")) as f:
        assert '"vmlab.scene" = ["data/*.csv"]' in f.read()
    xyz = spectra.cie_xyz(np.array([360.0, 555.0, 830.0, 900.0]))
    assert xyz.shape == (4, 3) and xyz[3].sum() == 0 and abs(xyz[1, 1] - 1.0) < 1e-2


CBOX = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "xml", "cbox-spectral.xml")
B, PER, BLOCK = 8, 256, 16


_REFERENCES = {}


def _spectral_box(light, folder):
    """(the XML path, Mitsuba 3's B batches of PER spp) of the spectral box with its luminaire
    sampled or uniform; Mitsuba renders each once per test process."""
    if light not in _REFERENCES:
        import mitsuba as mi

        path = CBOX
        if light == "uniform":
            text = (
                open(CBOX).read().replace('value="400:0, 500:8, 600:15.6, 700:18.4"', 'value="12"')
            )
            path = str(folder / "cbox-uniform.xml")
            with open(path, "w") as f:
                f.write(text)
        mi.set_variant("scalar_rgb")
        scene = mi.load_file(path)
        ref = [np.array(mi.render(scene, seed=b, spp=PER), dtype=float) for b in range(B)]
        _REFERENCES[light] = path, np.array(ref)
    return _REFERENCES[light]


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ["pt", "bpt", "vcm"])
@pytest.mark.parametrize("light", ["sampled", "uniform"])
def test_spectral_cornell_box_renders_like_mitsuba(tmp_path_factory, light, algorithm):
    """The Cornell box of measured spectra (tests/data/xml/cbox-spectral.xml), its luminaire
    sampled or uniform (12: the equal-energy white, pink in sRGB), rendered by vmlab's pt, bpt and
    vcm and by Mitsuba 3's path tracer from the same file: 8 batches x 256 spp at 32x32, 16x16
    blocks and the image mean (tests/stats.py); the stated power (detectable error) is asserted
    below 3 %."""
    path, ref = _spectral_box(light, tmp_path_factory.mktemp("spectral"))
    imgs = batches(path, algorithm, None, B, PER, seed=5)[0]
    assert imgs.shape == ref.shape == (B, 32, 32, 3)
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean(axis=(0, 1, 2)) / ref.mean(axis=(0, 1, 2)) - 1.0
    det = detectable_error(ref, imgs, block=BLOCK)
    print(f"{light} {algorithm}: mean - 1 per channel {rel}, p = {p:.3g}, detectable {det:.4f}")
    assert p > ALPHA, f"{light} {algorithm}: vmlab / Mitsuba mean - 1 = {rel}, p = {p:.2e}"
    assert det < 0.03
