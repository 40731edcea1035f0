"""The report's viewer in a real browser: headless Chromium driven by selenium.

Needs the Debian packages chromium and chromium-driver (.ci/run installs them) and selenium (the
test extra); skips with the reason where any is missing. What the canvas shows is compared with
the run's EXR images tone-mapped here, so a wrong decode, transposed image, wrong exposure or
blurred zoom fails.
"""

import functools
import http.server
import os
import re
import shutil
import threading
import time

import numpy as np
import pytest

from vmlab.exp.report import write_render_report
from vmlab.film import read_exr, to_srgb8

webdriver = pytest.importorskip(
    "selenium.webdriver", reason="selenium is not installed (pip install -e '.[test]')"
)
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from test_report import fake_layers, tiny_run  # noqa: E402

CHROMIUM = next(
    (shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)),
    None,
)
CHROMEDRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    not (CHROMIUM and CHROMEDRIVER),
    reason="headless Chromium not found: apt-get install chromium chromium-driver",
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return tiny_run(tmp_path_factory)


@pytest.fixture(scope="module")
def browser():
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    for a in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--window-size=1300,1000",
        "--force-device-scale-factor=1",
    ):
        opts.add_argument(a)
    opts.binary_location = CHROMIUM
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    except (
        Exception
    ) as e:  # installed but unusable here (no display libraries, version mismatch, ...)
        pytest.skip(f"headless Chromium ({CHROMIUM}, {CHROMEDRIVER}) would not start: {e}")
    yield d
    d.quit()


@pytest.fixture(scope="module")
def server(run_dir):
    """A plain static file server on 127.0.0.1 (a free port) over the run folder."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    httpd = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Quiet, directory=run_dir)
    )
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def open_page(d, url):
    d.get(url)
    d.get_log("browser")  # drop what an earlier page logged
    wait_ready(d)


def wait_ready(d, timeout=10.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if d.execute_script(
            "return document.querySelectorAll('.viewer').length > 0 && "
            "[...document.querySelectorAll('.viewer')].every(v => v.dataset.ready === '1')"
        ):
            return
        time.sleep(0.02)
    raise AssertionError("the viewers did not finish loading their images")


def console_problems(d):
    return [e for e in d.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]


# Read a canvas through a copy: reading the page's own canvas again and again makes Chromium warn
# that it should have been created for frequent reads (the page never reads it).
READBACK = """function readback(c) {
  const k = document.createElement('canvas'); k.width = c.width; k.height = c.height;
  const g = k.getContext('2d', {willReadFrequently: true}); g.drawImage(c, 0, 0);
  return g.getImageData(0, 0, c.width, c.height).data;
}
"""
SHOWN = (
    READBACK
    + """
const v = window.vmlabViewers[arguments[0]], c = v.canvas, s = v.spec, w = v.view(), out = [];
const d = readback(c);
for (let y = 0; y < s.height; y++) for (let x = 0; x < s.width; x++) {
  const i = 4 * (Math.floor(w.oy + (y + 0.5) * w.scale) * c.width
                 + Math.floor(w.ox + (x + 0.5) * w.scale));
  out.push(d[i], d[i + 1], d[i + 2]);
}
return out;"""
)


def shown(d, i):
    """(H, W, 3) colours the canvas of viewer i shows at each image pixel's centre."""
    spec = d.execute_script("return window.vmlabViewers[arguments[0]].spec", i)
    return np.array(d.execute_script(SHOWN, i), np.int32).reshape(spec["height"], spec["width"], 3)


def expect(path, exposure=0.0):
    return to_srgb8(read_exr(path)[0].astype(np.float32), exposure).astype(np.int32)


def keys(d, i, *ks):
    canvas = d.find_elements("css selector", ".vm-canvas")[i]
    a = ActionChains(d).move_to_element(canvas)  # keys go to the viewer under the pointer
    for k in ks:
        a = a.send_keys(k)
    a.perform()
    wait_ready(d)


def state(d, i):
    return d.execute_script(
        "const r = document.querySelectorAll('.viewer')[arguments[0]]; "
        "return [r.dataset.entry, r.dataset.frame, r.dataset.mode]",
        i,
    )


@pytest.mark.parametrize("where", ["file", "http"])
def test_loads_from_file_and_static_server_without_console_errors(browser, run_dir, server, where):
    url = f"file://{run_dir}/report.html" if where == "file" else f"{server}/report.html"
    open_page(browser, url)
    assert state(browser, 0) == ["reference", "N=16", "image"]
    ref = os.path.join(run_dir, "references", "cbox-spheres-ceiling.exr")
    assert np.abs(shown(browser, 0) - expect(ref)).max() <= 1
    keys(browser, 0, "2")  # a flip loads the next image's data file the same way
    assert state(browser, 0)[0] == "pt"
    browser.execute_script(
        "document.querySelectorAll('img').forEach(i => { i.loading = 'eager'; })"
    )  # the plots
    for _ in range(200):
        if browser.execute_script("return [...document.images].every(i => i.complete)"):
            break
        time.sleep(0.02)
    assert browser.execute_script(
        "return document.images.length > 0 && "
        "[...document.images].every(i => i.complete && i.naturalWidth > 0)"
    )
    assert console_problems(browser) == []


def test_flip_checkpoint_reference_and_exposure(browser, run_dir):
    open_page(browser, f"file://{run_dir}/report.html")
    img = lambda m, n: os.path.join(run_dir, "images", "cbox-spheres-ceiling", m, f"N{n:06d}.exr")  # noqa: E731
    before = shown(browser, 0)
    keys(browser, 0, "\ue014")  # arrow right: the first method
    assert state(browser, 0)[0] == "pt"
    after = shown(browser, 0)
    assert np.abs(after - before).max() > 5  # the shown image changed ...
    assert np.abs(after - expect(img("pt", 16))).max() <= 1  # ... to pt's last checkpoint
    keys(browser, 0, "\ue015", "\ue015")  # arrow down twice: N=4
    assert state(browser, 0)[:2] == ["pt", "N=4"]
    assert np.abs(shown(browser, 0) - expect(img("pt", 4))).max() <= 1
    browser.find_elements("css selector", ".vm-entry")[2].click()  # a click flips too: ppm
    wait_ready(browser)
    assert (
        state(browser, 0)[0] == "ppm"
        and np.abs(shown(browser, 0) - expect(img("ppm", 4))).max() <= 1
    )
    keys(browser, 0, "r")
    assert state(browser, 0)[0] == "reference"
    keys(browser, 0, "r")
    assert state(browser, 0)[0] == "ppm"
    keys(browser, 0, "E", "E")  # +1 stop, tone-mapped in the page from the floats
    assert browser.execute_script("return window.vmlabViewers[0].exposure") == 1.0
    assert np.abs(shown(browser, 0) - expect(img("ppm", 4), 1.0)).max() <= 1
    assert console_problems(browser) == []


def test_error_view_is_zero_on_the_reference_and_not_on_a_method(browser, run_dir):
    open_page(browser, f"file://{run_dir}/report.html")
    keys(browser, 1, "m")
    assert state(browser, 1) == ["reference", "N=16", "error"]
    browser.execute_script(
        "window.vmlabViewers[1].showMasks = false; window.vmlabViewers[1].draw()"
    )
    ref_err = shown(browser, 1)
    assert (ref_err == [68, 1, 84]).all()  # zero error: the bottom of the colour map
    keys(browser, 1, "2")
    err = shown(browser, 1)
    assert (err != [68, 1, 84]).any(axis=2).mean() > 0.9
    assert "relative RMS error" in browser.find_elements("css selector", ".vm-legend")[1].text


def test_zoom_is_nearest_neighbour_linked_and_the_readout_reads_the_float_pixel(browser, run_dir):
    open_page(browser, f"file://{run_dir}/report.html")

    def scale(i):
        return browser.execute_script("return window.vmlabViewers[arguments[0]].view().scale", i)

    fit = scale(0)
    keys(browser, 0, "2", "+", "+")  # pt, zoomed 4x about the centre
    assert scale(0) == pytest.approx(4 * fit) and scale(1) == pytest.approx(
        4 * fit
    )  # same size: linked
    canvas = browser.find_elements("css selector", ".vm-canvas")[0]
    w, h = canvas.size["width"], canvas.size["height"]
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", canvas)
    # the image centre is at the canvas centre; half a pixel right and down of it lies pixel (6, 4)
    ActionChains(browser).move_to_element_with_offset(
        canvas, int(scale(0) * 0.5), int(scale(0) * 0.5)
    ).perform()
    r = browser.find_elements("css selector", ".vm-readout")[0]
    assert (r.get_attribute("data-x"), r.get_attribute("data-y")) == ("6", "4")
    img = read_exr(os.path.join(run_dir, "images", "cbox-spheres-ceiling", "pt", "N000016.exr"))[
        0
    ].astype(np.float32)
    ref = read_exr(os.path.join(run_dir, "references", "cbox-spheres-ceiling.exr"))[0].astype(
        np.float32
    )
    got = np.array([float(v) for v in r.get_attribute("data-rgb").split(",")], np.float32)
    np.testing.assert_array_equal(got, img[4, 6])
    m = re.fullmatch(
        r"\(6, 4\)  RGB (\S+) (\S+) (\S+)\n"
        r"reference (\S+) (\S+) (\S+)   rel\. error (\S+)  zoom (\S+)×",
        r.text,
    )
    assert m, r.text
    vals = [float(v) for v in m.groups()]
    np.testing.assert_allclose(
        vals[:6], np.concatenate([img[4, 6], ref[4, 6]]), rtol=1e-3
    )  # 4 digits
    rel = np.sqrt(np.mean((img[4, 6] - ref[4, 6]) ** 2 / (ref[4, 6] ** 2 + 0.01)))
    assert vals[6] == pytest.approx(rel, rel=1e-3) and vals[7] == pytest.approx(4 * fit, abs=0.5)
    # nearest neighbour: one image pixel is a flat block of scale x scale screen pixels, edges sharp
    row = browser.execute_script(
        READBACK + "const c = arguments[0], y = arguments[1]; "
        "return Array.from(readback(c).slice(4 * y * c.width, 4 * (y + 1) * c.width))",
        canvas,
        h // 2 + 3,
    )
    colours = {tuple(row[i : i + 3]) for i in range(0, len(row), 4)}
    visible = (
        int(np.ceil(w / scale(0))) + 1
    )  # image pixels across the canvas (a partial one at each side)
    assert len(colours) <= visible + 1  # + the background
    assert console_problems(browser) == []


def test_technique_pyramid_flips_between_layers(browser, tmp_path):
    layers = fake_layers(h=6, w=10)
    image = sum(v for k, v in layers.items() if k.endswith(".weighted"))
    path = write_render_report(
        str(tmp_path / "render.html"), image, dict(scene="box", algorithm="vcm"), layers
    )
    open_page(browser, f"file://{path}")
    assert state(browser, 0)[0] == "image"
    lit = (
        READBACK + "return [...document.querySelectorAll('.vm-thumb')]"
        ".map(c => readback(c).some((v, i) => i % 4 < 3 && v > 0))"
    )
    for _ in range(200):  # every button of the pyramid gets a thumbnail of its layer
        thumbs = browser.execute_script(lit)
        if len(thumbs) == 1 + len(layers) // 2 and all(thumbs):
            break
        time.sleep(0.02)
    assert len(thumbs) == 1 + len(layers) // 2 and all(thumbs)
    keys(browser, 0, "\ue014", "\ue014", "\ue014")  # k1.s0t2, k1.s1t1, k2.s0t3
    assert state(browser, 0)[:2] == ["k2.s0t3", "weighted"]
    expected = lambda name: to_srgb8(layers[name].astype(np.float32)).astype(np.int32)  # noqa: E731
    assert np.abs(shown(browser, 0) - expected("k2.s0t3.weighted")).max() <= 1
    keys(browser, 0, "\ue013")  # arrow up: unweighted, same technique
    assert state(browser, 0)[:2] == ["k2.s0t3", "unweighted"]
    assert np.abs(shown(browser, 0) - expected("k2.s0t3.unweighted")).max() <= 1
    browser.find_element(
        "css selector", ".vm-entry[title^='path length 3: merging at camera vertex t = 3']"
    ).click()
    wait_ready(browser)
    assert state(browser, 0)[0] == "k3.merge_t3"
    assert console_problems(browser) == []


def test_float16_images_decode_in_the_page(browser, tmp_path):
    rng = np.random.default_rng(3)
    image = rng.lognormal(
        -1.0, 1.5, size=(130, 160, 3)
    )  # above F16_ABOVE pixels: written as float16
    image[0, :4] = [
        [1e-6, 0, 0],
        [6e4, 1, 0.5],
        [0.0031308, 0.04, 1.0],
        [0, 0, 0],
    ]  # tiny, huge, the sRGB knee
    path = write_render_report(str(tmp_path / "big.html"), image, dict(scene="big"))
    assert '"f16"' in open(tmp_path / "big_files" / "render" / "image.js").read()
    open_page(browser, f"file://{path}")
    want = to_srgb8(image.astype(np.float16).astype(np.float32)).astype(np.int32)
    assert np.abs(shown(browser, 0) - want).max() <= 1
    assert console_problems(browser) == []
