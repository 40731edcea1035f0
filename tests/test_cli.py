"""The `vmlab` command as a user runs it: outputs, metadata, and clear errors without tracebacks."""

import os
import subprocess
import sys

import numpy as np
import pytest

from vmlab.cli import main, speed_line
from vmlab.film import read_exr


def vmlab(*args):
    p = subprocess.run(
        [sys.executable, "-m", "vmlab.cli", *args], capture_output=True, text=True, timeout=600
    )
    return p.returncode, p.stdout, p.stderr


@pytest.mark.full
def test_render_writes_exr_png_and_reports_speed(tmp_path):
    out, png = tmp_path / "pt.exr", tmp_path / "pt.png"
    code, stdout, stderr = vmlab(
        "render",
        "--scene",
        "cbox-spheres-ceiling",
        "--algorithm",
        "pt",
        "--iterations",
        "2",
        "--resolution",
        "32x24",
        "--output",
        str(out),
        "--png",
        str(png),
        "--quiet",
    )
    assert code == 0, stderr
    assert "2 iterations in" in stdout and "samples/s" in stdout
    img, meta = read_exr(str(out))
    assert img.shape == (24, 32, 3) and np.isfinite(img).all() and img.mean() > 0
    assert (
        meta["scene"] == "cbox-spheres-ceiling"
        and meta["algorithm"] == "pt"
        and meta["iterations"] == "2"
    )
    assert meta["seed"] == "0" and "vmlab_version" in meta and "time" in meta
    assert png.stat().st_size > 0


def test_the_speed_line_says_compilation_apart():
    """Seconds numba spends compiling (a cold cache, a user's kernel) are not render time."""
    line = speed_line(2, 64, 1.0, 0.6, 1.25)
    assert line == (
        "2 iterations in 0.40 s (0.2000 s/iteration, 320 samples/s; 0.6 s compiling kernels "
        "(numba: a cold cache, or code of yours); 1.25 s with set-up)"
    )
    assert speed_line(4, 10, 2.0, 0.01, 2.1, True) == (
        "4 iterations in 1.99 s (0.4975 s/iteration, 20 samples/s; 2.10 s with set-up)"
        " [interrupted]"
    )


@pytest.mark.full
def test_technique_layers_exr_and_figure(tmp_path):
    out = tmp_path / "layers.exr"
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
                "--techniques",
                str(out),
                "--techniques-max-length",
                "3",
            ]
        )
        == 0
    )
    img, meta, layers = read_exr(str(out), with_layers=True)
    assert "k2.s1t2.weighted" in layers and "k3.merge_t3.unweighted" in layers
    assert len(layers) == 2 * sum(2 * k for k in range(1, 4))
    assert os.path.getsize(tmp_path / "layers.png") > 0


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--scene", "no-such-scene"], "unknown scene 'no-such-scene'; built-in scenes: cbox"),
        (
            ["--algorithm", "mlt"],
            "--algorithm: unknown algorithm 'mlt'; allowed: el, pt, lt, ppm, sppm, bpm, bpt, vcm",
        ),
        (["--iterations", "0"], "--iterations: expected a positive integer, got 0"),
        (["--iterations", "-3"], "--iterations: expected a positive integer"),
        (["--time", "0"], "--time: expected a positive number"),
        (["--resolution", "0"], "--resolution: width and height must be positive"),
        (["--resolution", "axb"], "--resolution: expected W or WxH"),
        (["--techniques-enabled", ","], "--techniques-enabled: the technique set is empty"),
        (
            ["--techniques-enabled", "s0,bogus"],
            "unknown technique(s) 'bogus'; allowed: s0, nee, conn, lt, merge",
        ),
        (["--algorithm", "vcm", "--radius", "0"], "--radius: must be > 0"),
        (["--algorithm", "vcm", "--radius-factor", "-1"], "--radius-factor: must be > 0"),
        (["--algorithm", "vcm", "--alpha", "1.5"], "--alpha: must be <= 1, got 1.5"),
        (["--algorithm", "vcm", "--alpha", "0"], "--alpha: must be > 0, got 0"),
        (
            ["--schedule", "fast"],
            "--schedule: unknown radius schedule 'fast'; allowed: closed-form",
        ),
        (["--max-length", "0"], "--max-length: expected an integer >= 1, got 0"),
        (["--light-paths", "0"], "--light-paths: expected an integer >= 1, got 0"),
        (
            ["--output", "/no/such/dir/x.exr"],
            "--output: directory of /no/such/dir/x.exr does not exist",
        ),
        (
            ["--filter", "lanczos"],
            "--filter: unknown filter 'lanczos'; allowed: box, tent[=RADIUS], gaussian[=STDDEV]",
        ),
        (["--filter", "tent=-1"], "--filter: tent's radius must be a number in (0, 16]"),
        (["--algorithm", "sppm", "--filter", "tent"], "--filter: sppm renders with the box"),
        (["--workers", "3"], "--scheduler and --workers need --executor dask"),
        (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler and --workers need --executor dask"),
    ],
)
def test_bad_arguments_get_one_clear_line(args, needle, capsys):
    assert main(["render", "--quiet", "--resolution", "8", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err, err


def test_the_filter_flag_renders_and_is_recorded(tmp_path, capsys):
    out = tmp_path / "f.exr"
    args = ["render", "--quiet", "--resolution", "8", "--iterations", "1", "--output", str(out)]
    assert main([*args, "--filter", "tent=1.5"]) == 0
    assert read_exr(str(out))[1]["rfilter"] == "tent=1.5"
    assert main([*args, "--force"]) == 0
    assert "rfilter" not in read_exr(str(out))[1]  # the scene's own filter


def test_bad_scene_file_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "[camera]\nposition = [0, 0, 0]\nup = [0, 0, 1]\nfov = 40\nforward = [0, 1, 0]\n"
        '[materials.m]\ntype = "velvet"\n'
    )
    code, _, stderr = vmlab("render", "--scene", str(bad), "--quiet")
    assert code == 2
    assert (
        f"{bad}: materials.m.type: got 'velvet'; allowed: diffuse, glossy, mirror, glass, black"
        in stderr
    )
    assert "Traceback" not in stderr


def test_scenes_lists_the_reference_boxes(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    assert "cbox-spheres-ceiling" in out and "2 area" in out and "1 point" in out
