"""report.html: what the page says and holds (no browser), and the viewer in headless Chromium."""

import json
import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from vmlab.exp import records, run_experiment
from vmlab.exp.report import (
    decode_image,
    encode_image,
    technique_grid,
    write_render_report,
    write_report,
)
from vmlab.exp.synthetic import SyntheticRenderer
from vmlab.film import read_exr

# non-square, so that a transposed image or readout shows
CONFIG = """
name = "tiny"
description = "A tiny synthetic run <for the report tests> & its viewer."
scenes = ["cbox-spheres-ceiling", "cbox-spheres-point"]
resolution = [12, 8]
repetitions = 3
warmup = false
[checkpoints]
iterations = [2, 4, 8, 16]
[[methods]]
algorithm = "pt"
[[methods]]
name = "ppm"
algorithm = "ppm"
alpha = 0.5
[reference]
algorithm = "pt"
iterations = 256
chunks = 4
[masks.corner]
rect = [1, 2, 5, 6]
scenes = ["cbox-spheres-point"]
[fit]
bootstrap = 50
[plots]
formats = ["png"]
"""


_RUNS = {}


def tiny_run(tmp_path_factory, config=CONFIG):
    """The folder of a finished run of `config` on the synthetic renderer (one per session)."""
    if config in _RUNS:
        return _RUNS[config]
    tmp = tmp_path_factory.mktemp("report")
    old = os.getcwd()
    os.chdir(tmp)
    os.environ["VMLAB_NO_GIT"] = "1"
    try:
        (tmp / "exp.toml").write_text(textwrap.dedent(config))
        out = run_experiment(
            str(tmp / "exp.toml"),
            str(tmp / "run"),
            renderer_factory=SyntheticRenderer,
            progress=False,
            log=lambda s: None,
        )
    finally:
        os.chdir(old)
        os.environ.pop("VMLAB_NO_GIT", None)
    _RUNS[config] = out
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return tiny_run(tmp_path_factory)


def page_data(path):
    text = open(path, encoding="utf-8").read()
    m = re.search(r"<script id=vmlab-data type=application/json>(.*?)</script>", text, re.S)
    return text, json.loads(m.group(1))


@pytest.mark.full
def test_experiment_writes_the_report_with_run_fits_and_plots(run_dir):
    path = os.path.join(run_dir, "report.html")
    text, data = page_data(path)
    assert (
        "<h1>tiny" in text and "&lt;for the report tests&gt; &amp; its viewer" in text
    )  # escaped, not markup
    assert "finished" in text and "VMLAB_NO_GIT set" in text
    assert "name = &quot;tiny&quot;" in text  # the config as given
    for rec in records.read_json(os.path.join(run_dir, "fits.json")):
        assert (
            f"<td>{rec['method']}</td>" in text
            and f"{rec['slope']:+.2f} [{rec['ci'][0]:+.2f}, " in text
        )
    for f in os.listdir(os.path.join(run_dir, "plots")):
        assert f'src="plots/{f}"' in text
    assert "http://" not in text and "https://" not in text  # nothing from the network
    assert [v["id"] for v in data["viewers"]] == [
        "scene-cbox-spheres-ceiling",
        "scene-cbox-spheres-point",
    ]


@pytest.mark.full
def test_viewer_specs_point_at_the_run_images(run_dir):
    _, data = page_data(os.path.join(run_dir, "report.html"))
    v = data["viewers"][1]
    assert (v["width"], v["height"]) == (12, 8) and v["frames"] == ["N=2", "N=4", "N=8", "N=16"]
    assert [e["key"] for e in v["entries"]] == ["reference", "pt", "ppm"] and v["reference"] == 0
    assert (
        v["masks"] == [{"name": "corner", "rect": [1, 2, 5, 6]}]
        and data["viewers"][0]["masks"] == []
    )
    metrics = records.read_csv(os.path.join(run_dir, "metrics.csv"))
    for e in v["entries"][1:]:
        for label, frame in zip(v["frames"], e["frames"]):
            n = int(label[2:])
            row = next(
                r
                for r in metrics
                if r["scene"] == "cbox-spheres-point"
                and r["method"] == e["key"]
                and r["repetition"] == 0
                and r["checkpoint"] == n
            )
            assert frame["src"] == f"report_files/images/cbox-spheres-point/{e['key']}/N{n:06d}.js"
            assert f"MSE {row['mse']:.3g}" in frame["note"]
    # every data file decodes to its EXR, bit for bit (float32 at this size)
    for e in v["entries"]:
        for frame in e["frames"]:
            exr = frame["src"].replace("report_files/", "").replace(".js", ".exr")
            img = read_exr(os.path.join(run_dir, exr))[0]
            name, got = decode_image(open(os.path.join(run_dir, frame["src"])).read())
            assert name == frame["id"] and got.shape == (8, 12, 3)
            np.testing.assert_array_equal(got, img.astype(np.float32))


def test_large_images_are_float16_within_its_precision():
    img = np.random.default_rng(1).lognormal(size=(160, 150, 3))
    enc, b64 = encode_image(img)
    assert enc == "f16"
    _, got = decode_image(f'vmlabData("x",150,160,"f16","{b64}");\n')
    np.testing.assert_allclose(got, img, rtol=1e-3)
    assert encode_image(img[:100, :100])[0] == "f32"


@pytest.mark.full
def test_rewriting_keeps_fresh_data_and_drops_stale_files(run_dir, tmp_path):
    stale = os.path.join(run_dir, "report_files", "images", "gone", "N000001.js")
    os.makedirs(os.path.dirname(stale))
    open(stale, "w").write("x")
    ref_js = os.path.join(run_dir, "report_files", "references", "cbox-spheres-point.js")
    before = os.path.getmtime(ref_js)
    write_report(run_dir, log=lambda s: None)
    assert not os.path.exists(os.path.dirname(stale))
    assert os.path.getmtime(ref_js) == before  # not re-encoded: its EXR is older


def test_report_cli_refuses_a_folder_that_is_no_run(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "vmlab.cli", "report", str(tmp_path)], capture_output=True, text=True
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert f"vmlab: error: {tmp_path}: not a run folder (no config.resolved.toml)" in p.stderr


def fake_layers(h=6, w=10, kmax=3):
    rng = np.random.default_rng(0)
    names = [
        n
        for k, row in [
            (
                k,
                [f"k{k}.s{s}t{k + 1 - s}" for s in range(k + 1)]
                + [f"k{k}.merge_t{t}" for t in range(2, k + 1)],
            )
            for k in range(1, kmax + 1)
        ]
        for n in row
    ]
    return {
        f"{n}.{kind}": rng.random((h, w, 3)) for n in names for kind in ("weighted", "unweighted")
    }


def test_technique_grid_is_the_pyramid():
    grid = technique_grid(fake_layers())
    assert grid == [
        (1, ["k1.s0t2", "k1.s1t1"]),
        (2, ["k2.s0t3", "k2.s1t2", "k2.s2t1", "k2.merge_t2"]),
        (3, ["k3.s0t4", "k3.s1t3", "k3.s2t2", "k3.s3t1", "k3.merge_t2", "k3.merge_t3"]),
    ]


def test_render_report_holds_every_layer(tmp_path):
    layers = fake_layers()
    image = sum(v for k, v in layers.items() if k.endswith(".weighted"))
    path = write_render_report(
        str(tmp_path / "r.html"), image, dict(scene="box", algorithm="vcm"), layers
    )
    text, data = page_data(path)
    (v,) = data["viewers"]
    assert v["frames"] == ["weighted", "unweighted"] and v["reference"] is None
    assert [r["label"] for r in v["grid"]] == ["image", "k = 1", "k = 2", "k = 3"]
    for e in v["entries"][1:]:
        for kind, frame in zip(v["frames"], e["frames"]):
            got = decode_image(open(tmp_path / frame["src"]).read())[1]
            np.testing.assert_array_equal(got, layers[f"{e['key']}.{kind}"].astype(np.float32))
    with pytest.raises(Exception, match="--report: expected an .html path"):
        write_render_report(str(tmp_path / "r.png"), image, {}, layers)


def test_render_cli_writes_a_report_with_technique_layers(tmp_path):
    from vmlab.cli import main

    out = tmp_path / "render.html"
    assert (
        main(
            [
                "render",
                "--algorithm",
                "vcm",
                "--iterations",
                "1",
                "--resolution",
                "16",
                "--quiet",
                "--report",
                str(out),
                "--techniques-max-length",
                "3",
            ]
        )
        == 0
    )
    _, data = page_data(out)
    (v,) = data["viewers"]
    assert len(v["entries"]) == 1 + sum(2 * k for k in range(1, 4))
    assert all(os.path.isfile(tmp_path / f["src"]) for e in v["entries"] for f in e["frames"])
    assert (
        main(["render", "--quiet", "--resolution", "8", "--report", str(tmp_path / "x.txt")]) == 2
    )


@pytest.mark.full
def test_report_adds_technique_pyramids_of_layer_exrs(run_dir, tmp_path):
    from vmlab.errors import VmlabError
    from vmlab.film import write_exr

    layers = fake_layers(h=8, w=12, kmax=2)
    exr = str(tmp_path / "layers.exr")
    write_exr(exr, sum(v for k, v in layers.items() if k.endswith(".weighted")), layers=layers)
    try:
        _, data = page_data(write_report(run_dir, techniques=[exr], log=lambda s: None))
        v = data["viewers"][-1]
        assert v["id"] == "techniques-0" and [r["label"] for r in v["grid"]] == [
            "image",
            "k = 1",
            "k = 2",
        ]
        frame = v["entries"][2]["frames"][1]  # k1.s1t1, unweighted
        got = decode_image(open(os.path.join(run_dir, frame["src"])).read())[1]
        np.testing.assert_array_equal(got, layers["k1.s1t1.unweighted"].astype(np.float32))
        plain = str(tmp_path / "plain.exr")
        write_exr(plain, layers["k1.s1t1.weighted"])
        with pytest.raises(VmlabError, match=f"--techniques: {plain} has no technique layers"):
            write_report(run_dir, techniques=[plain], log=lambda s: None)
    finally:
        write_report(run_dir, log=lambda s: None)


def test_an_interrupted_run_reports_what_it_finished(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    monkeypatch.setattr(
        SyntheticRenderer, "fail_at", (1, 6)
    )  # repetition 0 of pt, between N=4 and N=8
    (tmp_path / "exp.toml").write_text(textwrap.dedent(CONFIG))
    with pytest.raises(KeyboardInterrupt):
        run_experiment(
            str(tmp_path / "exp.toml"),
            str(tmp_path / "run"),
            renderer_factory=SyntheticRenderer,
            progress=False,
            log=lambda s: None,
        )
    p = subprocess.run(
        [sys.executable, "-m", "vmlab.cli", "report", str(tmp_path / "run")],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    text, data = page_data(tmp_path / "run" / "report.html")
    assert "<span class='badge interrupted'>interrupted</span>" in text and "No fits yet" in text
    pt = next(e for e in data["viewers"][0]["entries"] if e["key"] == "pt")
    assert [f is not None for f in pt["frames"]] == [True, True, False, False]


def test_a_variance_layer_is_a_third_layer_kind(tmp_path):
    layers = fake_layers(kmax=2)
    layers["k2.s1t2.variance"] = np.full((6, 10, 3), 0.25)
    _, data = page_data(
        write_render_report(str(tmp_path / "r.html"), layers["k1.s0t2.weighted"], {}, layers)
    )
    (v,) = data["viewers"]
    assert v["frames"] == ["weighted", "unweighted", "variance"]
    frames = {e["key"]: e["frames"] for e in v["entries"]}
    assert (
        frames["k2.s1t2"][2] is not None and frames["k2.s0t3"][2] is None
    )  # no variance there: "no image"
    np.testing.assert_array_equal(
        decode_image(open(tmp_path / frames["k2.s1t2"][2]["src"]).read())[1], 0.25
    )
