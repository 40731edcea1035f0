"""Merge kernels of the user's own (vmlab/extend/kernels.py) and vmlab.testing.kernels: the
built-ins pass the check and a kernel that does not integrate to one, or is negative, fails it;
a user box renders the built-in box's image bit for bit; the errors a user meets first name the
file and line; the example runs through the CLI and an experiment config."""

import os
import textwrap

import numba
import numpy as np
import pytest

import vmlab
from vmlab.cli import main
from vmlab.errors import VmlabError
from vmlab.extend.kernels import MERGE_KERNELS, MergeKernel, epanechnikov, integrate, merge_kernel
from vmlab.film import read_exr
from vmlab.settings import RenderSettings
from vmlab.testing.kernels import check_merge_kernel

# the merge stage takes a kernel as numba's experimental first-class function (vmlab.extend.kernels
# silences it; pytest shows warnings anew)
pytestmark = pytest.mark.filterwarnings("ignore:First-class function type")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "epanechnikov.py") + ":epanechnikov"
SCHEDULE = os.path.join(ROOT, "examples", "adaptive_schedule.py") + ":photon_count"
# a tiny PPM render: every pixel is a merge, so a kernel changes every pixel it lights
TINY = dict(algorithm="ppm", resolution=8, max_length=3, iterations=2, radius_factor=0.1)


@pytest.mark.parametrize("name", MERGE_KERNELS)
def test_the_built_in_kernels_integrate_to_one(name):
    assert abs(check_merge_kernel(name)["integral"] - 1.0) < 1e-4


def test_the_example_kernel_passes_and_vmlab_normalises_it_as_epanechnikov():
    check_merge_kernel(EXAMPLE)
    k = merge_kernel(EXAMPLE)
    assert abs(k.integral - 0.5) < 1e-14 and k.error < 1e-13
    assert abs(k.weight(0.25) - 1.5) < 1e-13  # 2 (1 - t)


def test_a_kernel_that_does_not_integrate_to_one_fails():
    wrong = MergeKernel("unnormalised", epanechnikov, 1.0)  # its integral is 1/2, not 1
    with pytest.raises(AssertionError, match=r"integrates to 0\.5.* not 1"):
        check_merge_kernel(wrong)


def test_a_negative_or_infinite_kernel_fails():
    @numba.njit
    def dips(t):
        return 1.0 - 1.5 * t  # integral 1/4 > 0, but negative beyond t = 2/3

    @numba.njit
    def spike(t):
        return 1.0 / t

    with pytest.raises(AssertionError, match=r"negative weight"):
        check_merge_kernel(dips)
    with pytest.warns(UserWarning, match=r"spike: its integral .* is uncertain"):
        with pytest.raises(AssertionError, match=r"spike: at t = 0 it raised ZeroDivisionError"):
            check_merge_kernel(spike)


def test_a_plain_python_kernel_is_compiled_and_its_integral_is_exact():
    integral, error = integrate(numba.njit(lambda t: 1.0 - np.sqrt(t)))  # the cone: 1/3
    assert abs(integral - 1.0 / 3.0) < 1e-14 and error < 1e-13
    check_merge_kernel(lambda t: (1.0 - t) ** 3)  # triweight


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_a_kernel_numba_cannot_compile_names_the_file_and_line(tmp_path):
    path = _write(
        tmp_path,
        "badkernel.py",
        """\
        import numba

        @numba.njit
        def k(t):
            return t.nope
        """,
    )
    with pytest.raises(
        VmlabError,
        match=r"--merge-kernel .*numba cannot compile it: .*"
        r"badkernel\.py, line 5: .*nope",
    ):
        merge_kernel(f"{path}:k")


def test_a_kernel_of_the_wrong_signature_or_value(tmp_path):
    path = _write(
        tmp_path,
        "twoargs.py",
        """\
        def k(d2, r2):
            return 1.0 - d2 / r2

        def text(t):
            return "wide"
        """,
    )
    with pytest.raises(VmlabError, match=r"takes one argument, t = d\^2 / r\^2 .*k\(d2, r2\)"):
        merge_kernel(f"{path}:k")
    with pytest.raises(VmlabError, match=r"--merge-kernel .*text"):
        merge_kernel(f"{path}:text")


def test_settings_refuse_a_kernel_where_nothing_merges():
    with pytest.raises(VmlabError, match=r"--merge-kernel: weights the merges of ppm, bpm"):
        RenderSettings(algorithm="pt", merge_kernel="epanechnikov")
    with pytest.raises(VmlabError, match=r"--merge-kernel: unknown merge kernel 'gauss'"):
        RenderSettings(algorithm="ppm", merge_kernel="gauss")


def test_a_user_box_renders_the_built_in_box_bit_for_bit():
    box = vmlab.render("cbox-spheres-ceiling", **TINY)
    mine = vmlab.render("cbox-spheres-ceiling", merge_kernel=numba.njit(lambda t: 1.0), **TINY)
    assert np.array_equal(box, mine) and box.max() > 0


@pytest.mark.full
def test_the_example_renders_the_built_in_epanechnikov_in_vcm():
    """vcm's merges (every camera vertex, with MIS) take the kernel as ppm's do; the user file's
    1 / I is numerical, the built-in's exact: the images agree to rounding."""
    vcm = dict(TINY, algorithm="vcm")
    built_in = vmlab.render("cbox-spheres-ceiling", merge_kernel="epanechnikov", **vcm)
    mine = vmlab.render("cbox-spheres-ceiling", merge_kernel=EXAMPLE, **vcm)
    box = vmlab.render("cbox-spheres-ceiling", **vcm)
    assert np.allclose(mine, built_in, rtol=1e-12, atol=1e-15) and not np.allclose(mine, box)


def test_the_example_through_the_cli_weights_the_merges(tmp_path):
    out = tmp_path / "epa.exr"
    argv = ["render", "--quiet", "--scene", "cbox-spheres-ceiling", "--algorithm", "ppm"]
    argv += ["--resolution", "8", "--max-length", "3", "--iterations", "2"]
    argv += ["--radius-factor", "0.1", "--merge-kernel", EXAMPLE, "--output", str(out)]
    assert main(argv) == 0
    image, meta = read_exr(str(out))
    assert meta["merge_kernel"] == EXAMPLE
    box = vmlab.render("cbox-spheres-ceiling", **TINY)
    assert np.isfinite(image).all() and image.shape == box.shape
    assert not np.allclose(image, box)  # the kernel reweights every merge
    # the same kernel from the Python API, by reference: the same image (the EXR holds float32)
    api = vmlab.render("cbox-spheres-ceiling", merge_kernel=EXAMPLE, **TINY)
    assert np.array_equal(image, api.astype(np.float32))


def test_the_examples_run_through_an_experiment_config(tmp_path, monkeypatch):
    """Both examples as methods of an experiment (the shipped examples/kernels.toml, made tiny):
    each run's checkpoints are measured, and an adaptive schedule's state is committed with them."""
    from vmlab.exp import records, run_experiment
    from vmlab.exp.config import load_config

    monkeypatch.chdir(ROOT)  # the config names the examples relative to the repository root
    shipped = load_config(os.path.join(ROOT, "examples", "kernels.toml"))
    kinds = {
        m.name: (m.settings["schedule"], m.settings.get("merge_kernel")) for m in shipped.methods
    }
    # settings keep a file's path absolute: Dask workers and resumed runs load the same file
    assert kinds["ppm-epanechnikov"][1] == EXAMPLE
    assert kinds["ppm-adaptive"][0] == SCHEDULE
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    config = tmp_path / "tiny.toml"
    config.write_text(
        textwrap.dedent("""
        scenes = ["cbox-spheres-ceiling"]
        resolution = 8
        max_length = 3
        repetitions = 1
        [checkpoints]
        iterations = [1, 2]
        [[methods]]
        name = "epanechnikov"
        algorithm = "ppm"
        radius_factor = 0.1
        merge_kernel = "examples/epanechnikov.py:epanechnikov"
        [[methods]]
        name = "adaptive"
        algorithm = "ppm"
        radius_factor = 0.1
        schedule = "examples/adaptive_schedule.py:photon_count"
        [reference]
        algorithm = "pt"
        iterations = 4
        chunks = 2
        """)
    )
    out = run_experiment(
        str(config), str(tmp_path / "run"), progress=False, log=lambda s: None, analyse=False
    )
    rows = records.read_csv(os.path.join(out, "metrics.csv"))
    assert sorted((r["method"], int(r["iterations"])) for r in rows) == [
        ("adaptive", 1),
        ("adaptive", 2),
        ("epanechnikov", 1),
        ("epanechnikov", 2),
    ]
    assert any(name.startswith("seq-schedule-total") for name in _files(tmp_path / "run"))


def _files(folder):
    return [f for _, _, names in os.walk(folder) for f in names]
