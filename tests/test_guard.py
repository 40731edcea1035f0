"""Failures end with one `vmlab: error: ...` line and a non-zero status, checked before any work
where possible: resources, write errors, seeds and flags, SIGTERM, Renderer misuse."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from test_cli import vmlab as run_cli

import vmlab
from vmlab import resources
from vmlab.cli import main
from vmlab.errors import VmlabError
from vmlab.film import read_exr
from vmlab.scene.format import build_scene


def render_args(*extra):
    return ["render", "--quiet", "--resolution", "8", "--iterations", "1", *extra]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--seed", str(10**23)], "--seed: must lie in 0 .. 2^63 - 1"),
        (["--seed", str(2**63)], "--seed: must lie in 0 .. 2^63 - 1"),
        (["--seed", "-1"], "--seed: must lie in 0 .. 2^63 - 1"),
        (["--executor", "dask", "--chunk", "0"], "--chunk: expected a positive integer, got 0"),
        (
            ["--executor", "dask", "--scheduler", "tcp://host:notaport"],
            "--scheduler: expected a dask scheduler address",
        ),
        (
            ["--executor", "dask", "--scheduler", "http://127.0.0.1:8786"],
            "--scheduler: expected a dask scheduler",
        ),
        (["--executor", "dask", "--scheduler", "tcp://127.0.0.1:70000"], "(port 1..65535)"),
        (["--resolution", "20000"], "needs at least"),
        (["--max-memory", "lots"], "--max-memory: expected a size such as 512M"),
    ],
)
def test_bad_values_get_one_clear_line(args, needle, capsys):
    t = time.perf_counter()
    assert main(render_args(*args)) == 2
    err = capsys.readouterr().err
    assert err.startswith("vmlab: error: ") and needle in err and "Traceback" not in err, err
    assert time.perf_counter() - t < 30  # refused before rendering (or starting a cluster)


def test_output_that_is_a_directory_is_refused_before_rendering(tmp_path, capsys):
    d = tmp_path / "image.exr"
    d.mkdir()
    t = time.perf_counter()
    assert main(render_args("--output", str(d))) == 2
    assert f"--output: {d} is a directory" in capsys.readouterr().err
    assert main(render_args("--png", str(tmp_path))) == 2
    assert time.perf_counter() - t < 5


def test_memory_estimate_refuses_up_front_and_can_be_overridden(monkeypatch):
    t = time.perf_counter()
    with pytest.raises(
        VmlabError, match=r"20000x20000 .* needs at least [0-9.]+ GiB, more than .*--max-memory"
    ):
        vmlab.Renderer("cbox-spheres-ceiling", algorithm="vcm", resolution=20000)
    assert time.perf_counter() - t < 5  # nothing was allocated
    with pytest.raises(VmlabError, match="needs at least"):
        vmlab.Renderer("cbox-spheres-ceiling", algorithm="vcm", resolution=64, max_memory="1M")
    vmlab.Renderer("cbox-spheres-ceiling", algorithm="vcm", resolution=64, max_memory="off")
    monkeypatch.setenv("VMLAB_MAX_MEMORY", "100k")
    with pytest.raises(VmlabError, match="of VMLAB_MAX_MEMORY"):
        vmlab.Renderer("cbox-spheres-ceiling", algorithm="pt", resolution=64)
    assert (
        resources.parse_size("1.5G") == int(1.5 * (1 << 30)) and resources.parse_size("off") is None
    )


@pytest.mark.parametrize("algorithm", ["vcm", "pt", "lt", "el"])
def test_memory_estimate_is_a_lower_bound_of_the_real_use(algorithm):
    """The estimate counts only arrays an iteration surely holds: it stays below, and within a
    factor of three of, the peak of what numpy allocates (tracemalloc) for a renderer and one
    iteration."""
    import tracemalloc

    vmlab.Renderer("cbox-spheres-ceiling", algorithm=algorithm, resolution=32).run(
        iterations=1
    )  # compile
    tracemalloc.start()
    r = vmlab.Renderer("cbox-spheres-ceiling", algorithm=algorithm, resolution=32)
    r.run(iterations=1)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    light, stores, camera = resources.light_load(algorithm, r.techniques, r.light_paths)
    est = resources.render_bytes(32, 32, light, stores_vertices=stores, camera=camera)
    assert peak / 3 < est < peak, (est, peak)


def test_byte_counts_follow_what_the_engine_allocates():
    """resources.py's rows are the engine's own: a PathState row (plus its queue index), a stored
    light vertex and a merge record, uniform and with per-pixel merge factors (vc_b, vm_d, R_VM_D)
    or the non-recursive MIS (R_PATH), as engine/state.py allocates them."""
    from vmlab.engine.state import light_vertices, path_state, record_width, sub_path_pdfs

    def per_row(t, n, skip=()):
        return (
            sum(
                a.nbytes
                for f, a in t._asdict().items()
                if isinstance(a, np.ndarray) and f not in skip
            )
            / n
        )

    for pixel in (False, True):
        affine = resources.AFFINE_BYTES if pixel else 0
        assert per_row(path_state(10, pixel=pixel), 10) + 8 == resources.PATH_STATE_BYTES + affine
        lv = light_vertices(10, 10, pixel=pixel)
        assert per_row(lv, 10, skip=("start",)) == resources.STORED_VERTEX_BYTES + affine
        assert 8 * record_width(lv) == resources.MERGE_RECORD_BYTES + (16 if pixel else 0)
    lv = light_vertices(10, 10)._replace(pdfs=sub_path_pdfs(10, 4))
    assert 8 * record_width(lv) == resources.MERGE_RECORD_BYTES + 8
    plain = resources.render_bytes(64, 64, 4096)
    assert (
        plain
        < resources.render_bytes(64, 64, 4096, full=True)
        < resources.render_bytes(64, 64, 4096, pixel=True)
    )


def test_seeds_in_the_api():
    for bad in (2**63, -1, 1e23, 1.0, True):
        with pytest.raises(VmlabError, match="--seed"):
            vmlab.Renderer("cbox-spheres-ceiling", resolution=8, seed=bad)
    r = vmlab.Renderer("cbox-spheres-ceiling", resolution=8, seed=2**63 - 1)
    assert np.isfinite(r.run(iterations=1).image()).all()


def test_renderer_misuse_is_refused():
    r = vmlab.Renderer("cbox-spheres-ceiling", resolution=8)
    with pytest.raises(VmlabError, match="no iteration rendered yet"):
        r.image()
    with pytest.raises(VmlabError, match="not both"):
        r.run(iterations=2, time=1.0)
    assert r.iterations == 0


SCENE = """
[camera]
position = [0, -3, 0]
look_at = [0, 0, 0]
up = [0, 0, 1]
fov = 40
[materials.white]
type = "diffuse"
[[shapes]]
type = "sphere"
center = [0, 0, 0]
radius = 1
material = "white"
[[lights]]
type = "point"
position = [0, -2, 1]
intensity = {intensity}
"""


def test_scene_values_beyond_float32_are_refused():
    from vmlab.scene.format import tomllib

    with pytest.raises(
        VmlabError, match=r"s.toml: lights\[0\].intensity: 1e\+300 is beyond the float32 range"
    ):
        build_scene(tomllib.loads(SCENE.format(intensity="1e300")), "s.toml")
    build_scene(tomllib.loads(SCENE.format(intensity="1e30")), "s.toml")


def test_unexpected_errors_are_one_line_unless_debug(monkeypatch, capsys):
    import vmlab.cli as cli

    def boom(args):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(cli, "_scenes", boom)
    assert main(["scenes"]) == 1
    err = capsys.readouterr().err
    assert (
        "vmlab: error: unexpected RuntimeError: kaboom (run with --debug" in err
        and "Traceback" not in err
    )
    assert main(["scenes", "--debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "kaboom" in err


@pytest.mark.full
def test_render_output_on_a_full_disk_exits_non_zero(tiny_disk):
    code, _, err = run_cli(
        *render_args("--resolution", "200", "--output", str(tiny_disk / "pt.exr"))
    )
    assert (
        code == 2 and "vmlab: error: " in err and "disk is full" in err and "Traceback" not in err
    ), err
    assert os.listdir(tiny_disk) == []


@pytest.mark.full
def test_sigterm_keeps_the_finished_iterations_of_a_render(tmp_path):
    import re
    import threading

    out = tmp_path / "pt.exr"
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "vmlab.cli",
            "render",
            "--resolution",
            "8",
            "--time",
            "300",
            "--output",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    err = []
    reader = threading.Thread(
        target=lambda: err.extend(iter(lambda: p.stderr.read(1), "")), daemon=True
    )
    reader.start()
    deadline = time.time() + 240
    while time.time() < deadline and not re.search(
        r"\b[1-9][0-9]*it\b", "".join(err)
    ):  # the progress bar
        time.sleep(0.1)
    p.send_signal(signal.SIGTERM)
    stdout = p.stdout.read()
    p.wait(timeout=60)
    reader.join(timeout=10)
    stderr = "".join(err)
    assert p.returncode == 128 + signal.SIGTERM, stderr
    assert "terminated by SIGTERM: keeping the" in stderr and "Traceback" not in stderr
    assert "[interrupted]" in stdout
    img, meta = read_exr(str(out))
    assert int(meta["iterations"]) >= 1 and np.isfinite(img).all()
