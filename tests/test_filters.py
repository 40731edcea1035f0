"""Reconstruction filters (vmlab/film.py): Mitsuba 3's box, tent and gaussian, how they are
evaluated, and renders with them against Mitsuba 3's (`scalar_rgb`).

Each filtered pixel j estimates I_j = integral of h_j(x) L(x), h_j its tabulated filter about its
centre over the filter's integral on the image; camera samples and light-tracing splats both add
h_j(x) times their contribution to every pixel their filter reaches (film.py). The renders are
compared with tests/stats.py's block test on a scene of sharp edges (a lit white square and a red
sphere in front of a grey wall, a point light casting hard shadows), in 4x4-pixel blocks, where a
filter moves light across block boundaries: each case states the smallest uniform error it
rejects (detectable_error) and that a render with the box in place of the filter is rejected.
"""

import copy

import mitsuba_reference
import numba
import numpy as np
import pytest
from conftest import ALPHA, full_except
from stats import agreement_pvalue, batches, detectable_error

from vmlab.engine import lightpass
from vmlab.engine.camerapass import sample_point, splat_camera
from vmlab.engine.lightpass import splat_filtered
from vmlab.engine.state import FilmArrays, camera_splats
from vmlab.errors import VmlabError
from vmlab.film import FILTER_RESOLUTION, ReconstructionFilter, film_filter
from vmlab.kernels.camera import camera_array, pixel_ray, primary_ray
from vmlab.render import Renderer
from vmlab.scene import load_scene
from vmlab.scene.format import build_scene
from vmlab.scene.mitsuba_xml import read_xml
from vmlab.settings import RenderSettings

MITSUBA = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

EDGES = {
    "name": "filter-edges",
    "camera": {"position": [0, -3, 0], "forward": [0, 1, 0], "up": [0, 0, 1], "fov": 40.0},
    "materials": {
        "white": {"type": "diffuse", "albedo": [0.8, 0.8, 0.8]},
        "red": {"type": "diffuse", "albedo": [0.8, 0.2, 0.1]},
        "grey": {"type": "diffuse", "albedo": [0.25, 0.25, 0.25]},
    },
    "shapes": [
        {
            "type": "quads",
            "vertices": [[-0.61, 0, -0.57], [0.67, 0, -0.57], [0.67, 0, 0.63], [-0.61, 0, 0.63]],
            "quads": [[0, 1, 2, 3]],
            "material": "white",
        },
        {
            "type": "quads",
            "vertices": [[-3, 1, -3], [3, 1, -3], [3, 1, 3], [-3, 1, 3]],
            "quads": [[0, 1, 2, 3]],
            "material": "grey",
        },
        {"type": "sphere", "center": [0.23, -0.8, -0.12], "radius": 0.27, "material": "red"},
    ],
    "lights": [{"type": "point", "position": [-0.5, -2.2, 0.9], "intensity": [3, 3, 3]}],
}
CASES = {
    "box": {"type": "box"},
    "tent": {"type": "tent"},
    "tent-1.5": {"type": "tent", "radius": 1.5},
    "gaussian": {"type": "gaussian"},
    "gaussian-1": {"type": "gaussian", "stddev": 1.0},
}
RES, B, PER, SPP, MAX_LEN, BLOCK = 32, 8, 32, 32, 3, 4
CLAIM = 0.01  # measured 0.44-0.50 % for pt, bpt and vcm (rejected with probability >= 0.95)


def edges(rfilter=None):
    doc = copy.deepcopy(EDGES)
    if rfilter is not None:
        doc["film"] = {"rfilter": rfilter}
    return build_scene(doc, "filter-edges")


def make(case):
    c = dict(CASES[case])
    return ReconstructionFilter.make(c.pop("type"), **c)


# --- the filters themselves ---------------------------------------------------------------------


@MITSUBA
@pytest.mark.parametrize("case", list(CASES))
def test_filter_values_are_mitsubas(case):
    """Radius, filter and its tabulation (eval_discretized, what Mitsuba's scalar variants splat
    with) as Mitsuba 3 evaluates them. Its CPU variants compute the gaussian with a polynomial fit
    of exp (within 4.2e-4 of it, measured); the tent and box agree to float32's precision."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    f, m = make(case), mi.load_dict(CASES[case])
    assert abs(f.radius - m.radius()) < 1e-6
    # off the table's bin edges, where float32 rounding picks the entry
    x = np.linspace(-1.2 * f.radius, 1.2 * f.radius, 4801) + 1.234e-5
    tol = 5e-4 if f.type == "gaussian" else 1e-6
    assert np.abs(f.eval(x) - [m.eval(float(v)) for v in x]).max() < tol
    assert np.abs(f.discretized(x) - [m.eval_discretized(float(v)) for v in x]).max() < tol


def test_defaults_and_the_table():
    g, t = ReconstructionFilter.make("gaussian"), ReconstructionFilter.make("tent")
    assert (g.stddev, g.radius, t.radius, ReconstructionFilter.make("box").radius) == (
        0.5,
        2.0,
        1.0,
        0.5,
    )
    table = t.table()
    assert len(table) == FILTER_RESOLUTION + 1 and table[-1] == 0.0
    assert np.allclose(table[:-1], 1 - np.arange(FILTER_RESOLUTION) / FILTER_RESOLUTION)
    # a pixel's integral: the tabulated filter over the image, cut off at its edge
    for f in (g, t, make("tent-1.5")):
        x = (np.arange(400000) + 0.5) / 400000 * 7.0  # midpoints over an axis of 7 pixels
        for col in (0, 3):
            want = f.discretized(x - col - 0.5).sum() * 7.0 / len(x)
            assert abs(f.integrals(7)[col] - want) < 1e-4


def test_camera_samples_are_pixel_rays():
    """splat_camera recomputes each camera sample's raster point (sample_point): it is the point
    kernels.camera.pixel_ray traced, bit for bit."""
    cam = camera_array(load_scene("cbox-spheres-ceiling").camera, 7, 5)
    prm = Renderer("cbox-spheres-ceiling", resolution=(7, 5)).params(3)
    for p in range(35):
        d = primary_ray(cam, *sample_point.py_func(cam, prm, p))
        assert d == pixel_ray(cam, prm.seed, prm.iteration, p)


# --- scene files ----------------------------------------------------------------------------------


def test_scene_files_ask_for_a_filter_and_vmlab_keeps_the_box():
    assert load_scene("cbox-spheres-ceiling").rfilter is None
    assert Renderer("cbox-spheres-ceiling", resolution=8).film_filter is None
    assert edges("tent").rfilter == ReconstructionFilter("tent", 1.0)
    assert edges({"type": "gaussian", "stddev": 0.3}).rfilter.radius == pytest.approx(1.2)
    assert Renderer(edges("box"), resolution=8).film_filter is None  # today's kernels
    f = Renderer(edges("gaussian"), resolution=(6, 4)).film_filter
    assert f.inv_x.shape == (6,) and f.inv_y.shape == (4,)
    assert Renderer(edges("gaussian"), algorithm="sppm", resolution=8).film_filter is None


@pytest.mark.parametrize(
    "rfilter, message",
    [
        ("mitchell", "film.rfilter.type: unknown filter 'mitchell'; allowed: box, tent, gaussian"),
        ({"type": "tent", "radius": 0}, "film.rfilter.radius: must be > 0.0"),
        ({"type": "tent", "radius": 17}, "film.rfilter.radius: must be <= 16.0"),
        ({"type": "gaussian", "radius": 1}, "film.rfilter.radius: unknown key; allowed: stddev"),
        ({"radius": 1}, "film.rfilter.type: expected a string"),
        (3, "film.rfilter: expected a table"),
    ],
)
def test_filter_errors_name_the_key(rfilter, message):
    with pytest.raises(VmlabError, match=message):
        edges(rfilter)


def test_mitsuba_import_takes_the_rfilter_or_mitsubas_default(tmp_path):
    def film(inner):
        body = (
            '<scene version="3.0.0"><sensor type="perspective"><float name="fov" value="40"/>'
            f'<film type="hdrfilm">{inner}</film></sensor><shape type="rectangle"/>'
            '<emitter type="constant"/><integrator type="path"><integer name="max_depth" '
            'value="3"/></integrator></scene>'
        )
        (tmp_path / "s.xml").write_text(body)
        doc, warnings, _ = read_xml(str(tmp_path / "s.xml"))
        return doc["film"]["rfilter"], warnings

    assert film("") == ({"type": "gaussian"}, [])  # hdrfilm's default
    assert film('<rfilter type="tent"><float name="radius" value="1.25"/></rfilter>') == (
        {"type": "tent", "radius": 1.25},
        [],
    )
    assert film('<rfilter type="box"/>') == ({"type": "box"}, [])
    rfilter, (w,) = film('<rfilter type="lanczos"/>')
    assert rfilter == {"type": "box"} and "'lanczos' is not supported" in w
    _, (w,) = film('<boolean name="sample_border" value="true"/>')
    assert "sample_border ignored" in w
    s = Renderer(str(tmp_path / "s.xml")).scene
    assert s.rfilter == ReconstructionFilter("gaussian", 2.0, 0.5)


# --- the --filter setting: a filter in place of the scene's --------------------------------------


def test_the_filter_setting_takes_the_place_of_the_scenes():
    """rfilter (--filter, an experiment's rfilter key) names Mitsuba's filters with their
    defaults, kept in one spelling; unset, the scene's own filter renders."""
    assert Renderer(edges("gaussian"), resolution=8, rfilter="box").film_filter is None
    f = Renderer(edges(), resolution=(6, 4), rfilter="tent=1.5").film_filter
    assert f.radius == 1.5 and f.inv_x.shape == (6,)
    r = Renderer(edges("tent"), resolution=8)
    assert r.settings.rfilter is None and r.film_filter.radius == 1.0
    assert RenderSettings(scene=edges(), rfilter="gaussian").rfilter == "gaussian=0.5"
    assert RenderSettings(scene=edges(), rfilter=" tent ").rfilter == "tent=1.0"
    assert RenderSettings(scene=edges(), algorithm="sppm", rfilter="box").rfilter == "box"
    assert Renderer(edges(), resolution=8, rfilter="tent").metadata()["rfilter"] == "tent=1.0"
    assert "rfilter" not in r.metadata()  # the scene's own: as before


@pytest.mark.parametrize("algorithm", ["pt", "lt"])
def test_a_filter_setting_renders_as_the_scene_asking_for_it(algorithm):
    """Camera samples and light-tracing splats alike: the setting's filter gives the image of the
    scene whose film names that filter, bit for bit, and `box` that of the scene without one."""

    def image(scene, **options):
        r = Renderer(scene, algorithm=algorithm, resolution=(9, 7), seed=2, **options)
        r.run(iterations=2)
        return r.image()

    want = image(edges({"type": "tent", "radius": 1.5}))
    assert np.array_equal(image(edges(), rfilter="tent=1.5"), want)
    assert np.array_equal(image(edges("gaussian"), rfilter="box"), image(edges()))
    assert not np.array_equal(image(edges()), want)


@pytest.mark.parametrize(
    "value, message",
    [
        ("mitchell", "--filter: unknown filter 'mitchell'; allowed: box, tent[=RADIUS], gaussian"),
        ("box=2", "--filter: unknown filter 'box=2'; allowed: box, tent[=RADIUS]"),
        ("tent=0", "--filter: tent's radius must be a number in (0, 16], got '0'"),
        ("gaussian=five", "--filter: gaussian's stddev must be a number in (0, 4], got 'five'"),
        (1.5, "--filter: expected a filter such as 'gaussian' or 'tent=1.5', got 1.5"),
    ],
)
def test_filter_setting_errors_name_the_flag_and_the_values(value, message):
    with pytest.raises(VmlabError) as e:
        RenderSettings(scene=edges(), rfilter=value)
    assert message in str(e.value)


@pytest.mark.parametrize("algorithm", ["el", "sppm"])
def test_el_and_sppm_refuse_a_filter_setting_other_than_the_box(algorithm):
    with pytest.raises(VmlabError, match=f"--filter: {algorithm} renders with the box"):
        RenderSettings(scene=edges(), algorithm=algorithm, rfilter="gaussian")


def test_an_experiment_method_sets_the_filter(tmp_path):
    from vmlab.exp.config import load_config

    base = (
        'scenes = ["cbox-spheres-ceiling"]\nresolution = 16\nrepetitions = 2\n'
        '[checkpoints]\niterations = [4, 8]\n[[methods]]\nalgorithm = "pt"\n'
    )
    (tmp_path / "exp.toml").write_text(base + 'rfilter = ["box", "tent=2"]\n')
    cfg = load_config(str(tmp_path / "exp.toml"))
    assert [m.settings["rfilter"] for m in cfg.methods] == ["box", "tent=2.0"]
    (tmp_path / "exp.toml").write_text(base + 'rfilter = "lanczos"\n')
    with pytest.raises(VmlabError) as e:
        load_config(str(tmp_path / "exp.toml"))
    assert "exp.toml: methods[0].rfilter: unknown filter 'lanczos'; allowed: box" in str(e.value)


# --- the film: layers, determinism ----------------------------------------------------------------


@pytest.mark.parametrize("algorithm", ["pt", "bpt", "vcm"])
def test_technique_layers_sum_to_the_image(algorithm):
    """With layers of every path length, the weighted layers add up to the image and each one is
    its unweighted layer times the weights (zero where the unweighted one is)."""
    r = Renderer(
        edges("gaussian"),
        algorithm=algorithm,
        resolution=12,
        seed=2,
        max_length=MAX_LEN,
        technique_layers=MAX_LEN,
    )
    f = r.render_chunk(1, 2)
    total = f.layers[:, 0].sum(axis=0)
    assert np.allclose(total, f.sum, rtol=1e-12, atol=1e-15) and f.sum.max() > 0
    assert np.all((f.layers[:, 1] != 0) | (f.layers[:, 0] == 0))


@pytest.mark.parametrize("algorithm", ["pt", "lt", "vcm"])
def test_same_image_with_1_and_2_threads_and_any_bands(algorithm, monkeypatch):
    """Splats reach neighbouring pixels: each band of pixels adds its own in a fixed order, so the
    film is the same bit for bit with 1 or 2 threads and with 5 bands."""
    out = []
    for threads, bands in ((1, None), (2, None), (2, 5)):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        if bands is not None:
            monkeypatch.setattr(lightpass, "threads", lambda n=bands: n)
        r = Renderer(
            edges(CASES["gaussian-1"]),
            algorithm=algorithm,
            resolution=24,
            seed=7,
            technique_layers=3,
        )
        r.run(iterations=2)
        out.append((r.image().copy(), r.film.layers.copy()))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    for image, layers in out[1:]:
        assert np.array_equal(out[0][0], image) and np.array_equal(out[0][1], layers)


def test_the_splat_kernels_give_the_same_film_in_any_bands():
    """splat_camera (each pixel gathers the camera samples it reaches) and splat_filtered (each
    band scans every light-tracing splat) on random input: whole or in bands, the same bits."""
    rng = np.random.default_rng(1)
    w, h, n_layers = 9, 7, 3
    rf = film_filter(make("gaussian-1"), w, h)
    cam = camera_array(load_scene("cbox-spheres-ceiling").camera, w, h)
    prm = Renderer("cbox-spheres-ceiling", resolution=(w, h)).params(1)
    samples = FilmArrays(rng.random((w * h, 3)), rng.random((n_layers, 2, w * h, 3)))
    splats = camera_splats(40)
    splats.c[:], splats.cu[:] = rng.random((40, 3)), rng.random((40, 3))
    splats.xy[:] = rng.random((40, 2)) * [w, h]
    splats.pix[:] = np.where(rng.random(40) < 0.8, 0, -1)
    splats.layer[:] = rng.integers(-1, n_layers, 40)
    films = []
    for cuts in ([0, w * h], [0, 5, 17, 40, w * h]):
        film = FilmArrays(np.zeros((w * h, 3)), np.zeros((n_layers, 2, w * h, 3)), rf)
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            splat_camera(lo, hi, film, samples, rf, cam, prm)
            splat_filtered(lo, hi, film, splats, rf)
        films.append(film)
    assert np.array_equal(films[0].sum, films[1].sum)
    assert np.array_equal(films[0].layers, films[1].layers)


# --- renders against Mitsuba 3 and light tracing -------------------------------------------------

_MITSUBA = {}


def mitsuba(case, tmp_path_factory):
    """B independent batch images of Mitsuba 3's path tracer on the edges scene with the filter."""
    if case not in _MITSUBA:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        folder = str(tmp_path_factory.mktemp("mitsuba"))
        d = mitsuba_reference.mitsuba_dict(edges(), RES, RES, SPP, MAX_LEN, folder)
        d["sensor"]["film"]["rfilter"] = CASES[case]
        scene = mi.load_dict(d)
        _MITSUBA[case] = np.array(
            [np.array(mi.render(scene, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
    return _MITSUBA[case]


@MITSUBA
@pytest.mark.parametrize(
    "case, algorithm",
    full_except(
        [(c, a) for c in CASES for a in ("pt", "bpt", "vcm")], ("gaussian", "pt"), ("tent", "vcm")
    ),
)
def test_filtered_render_agrees_with_mitsuba(case, algorithm, tmp_path_factory):
    ref = mitsuba(case, tmp_path_factory)
    imgs = batches(edges(CASES[case]), algorithm, RES, B, PER, seed=3, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{case} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CLAIM


@MITSUBA
@pytest.mark.parametrize("case", full_except(["gaussian", "tent", "tent-1.5"], "gaussian"))
def test_the_comparison_tells_a_filter_from_the_box(case, tmp_path_factory):
    """The same block test rejects vmlab's box-filtered image against Mitsuba's filtered one."""
    ref = mitsuba(case, tmp_path_factory)
    imgs = batches(edges(), "pt", RES, B, PER, seed=4, max_length=MAX_LEN)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) < ALPHA


def test_light_tracing_agrees_with_path_tracing_under_a_wide_filter():
    """No light is seen directly and nothing is specular, so light tracing alone renders the whole
    image: its splats (spread with h_j) estimate the same filtered pixels as pt's camera samples."""
    scene = edges(CASES["gaussian-1"])
    pt = batches(scene, "pt", RES, B, 16, seed=5, max_length=MAX_LEN)[0]
    lt = batches(scene, "lt", RES, B, 64, seed=6, max_length=MAX_LEN)[0]
    assert agreement_pvalue(pt, lt, block=BLOCK) > ALPHA
    assert detectable_error(pt, lt, block=BLOCK) < 0.06  # measured 4.9 %: lt is the noisy one
    box = batches(edges(), "lt", RES, B, 64, seed=6, max_length=MAX_LEN)[0]
    assert agreement_pvalue(pt, box, block=BLOCK) < ALPHA  # and it can tell the filter apart
