"""Radius schedules of the user's own (vmlab/extend/schedules.py) and vmlab.testing.schedules: the
built-ins pass the check (constant with a warning), a schedule giving a bad radius fails it; a
user re-implementation of the closed form renders the built-in's image bit for bit; an adaptive
schedule sees the photon counts, renders in order and resumes exactly; the example runs through
the CLI."""

import math
import os
import pickle
import textwrap

import numpy as np
import pytest

import vmlab
from vmlab.cli import main
from vmlab.engine import sequential
from vmlab.engine.params import SCHEDULES, radius_at
from vmlab.errors import VmlabError
from vmlab.film import read_exr
from vmlab.settings import RenderSettings
from vmlab.testing.schedules import ScheduleWarning, check_schedule

# the merge stage takes a kernel as numba's experimental first-class function (vmlab.extend.kernels
# silences it; pytest shows warnings anew)
pytestmark = pytest.mark.filterwarnings("ignore:First-class function type")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "adaptive_schedule.py") + ":photon_count"
TINY = dict(algorithm="ppm", resolution=8, max_length=3, radius_factor=0.1)


def closed_form(i, r1, alpha):
    return r1 * i ** ((alpha - 1.0) / 2.0)


@pytest.mark.parametrize("name", [s for s in SCHEDULES if s != "constant"])
def test_the_shrinking_built_ins_pass_without_a_warning(name, recwarn):
    radii = check_schedule(name, r1=0.5, alpha=0.7)
    assert radii[0] == 0.5 and not [w for w in recwarn if w.category is ScheduleWarning]


def test_a_constant_radius_warns_and_a_growing_one_too():
    with pytest.warns(ScheduleWarning, match=r"constant: r_64 = 1 is not below r_1"):
        check_schedule("constant")
    with pytest.warns(ScheduleWarning, match=r"grows at iteration 3"):
        check_schedule(lambda i, r1, alpha: r1 / i if i != 3 else r1)


@pytest.mark.parametrize(
    "value, shown", [(-0.1, "-0.1"), (float("nan"), "nan"), (0.0, "0.0"), ("0.1", "'0.1'")]
)
def test_a_bad_radius_fails_naming_the_iteration_and_value(value, shown):
    bad = lambda i, r1, alpha: r1 if i < 5 else value  # noqa: E731
    with pytest.raises(AssertionError, match=rf"iteration 5 got radius {shown}; a radius is a "):
        check_schedule(bad)


def test_a_schedule_of_the_wrong_signature():
    with pytest.raises(AssertionError, match=r"is f\(i, r1, alpha\) or f\(i, r1, alpha, state\)"):
        check_schedule(lambda i, r1: r1)
    with pytest.raises(VmlabError, match=r"--schedule .*f\(i, r1, alpha\) or"):
        RenderSettings(schedule=lambda i: 1.0)


def test_the_example_adapts_to_the_photon_count():
    counts = {1: 100, 2: 300, 3: 0, 4: 0}
    radii = check_schedule(EXAMPLE, r1=1.0, alpha=0.5, iterations=4, photons=counts.get)
    w = np.cumsum([100, 300])
    r2 = math.sqrt((100 + 0.5 * 100) / (100 + 100))
    r3 = r2 * math.sqrt((w[1] + 0.5 * 300) / (w[1] + 300))
    assert np.allclose(radii, [1.0, r2, r3, r3], rtol=1e-15, atol=0)  # no photon: no shrinking
    # with as many photons every iteration it is Knaus and Zwicker's schedule
    kz = [radius_at(i, 1.0, 0.6, "knaus-zwicker") for i in range(1, 33)]
    same = check_schedule(EXAMPLE, alpha=0.6, iterations=32, photons=lambda i: 1000)
    assert np.allclose(same, kz, rtol=1e-12)


def test_a_user_closed_form_renders_the_built_in_image_bit_for_bit():
    r = vmlab.Renderer("cbox-spheres-ceiling", schedule=closed_form, **TINY)
    b = vmlab.Renderer("cbox-spheres-ceiling", **TINY)
    assert all(r.radius(i) == b.radius(i) for i in range(1, 100))
    assert np.array_equal(r.run(iterations=2).image(), b.run(iterations=2).image())
    assert r.metadata()["schedule"].endswith(":closed_form")


def test_a_radius_from_a_render_is_checked():
    r = vmlab.Renderer("cbox-spheres-ceiling", schedule=lambda i, r1, alpha: -r1, **TINY)
    with pytest.raises(VmlabError, match=r"--schedule .*<lambda>: iteration 1 got radius -"):
        r.params(1)


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_a_pure_schedule_travels_by_reference(tmp_path):
    path = _write(tmp_path, "myschedule.py", "def halve(i, r1, alpha):\n    return r1 / 2 ** i\n")
    s = RenderSettings(scene="cbox-spheres-ceiling", schedule=f"{path}:halve", **TINY)
    again = pickle.loads(pickle.dumps(s))  # as a Dask worker gets it: the reference string
    assert again.schedule == f"{path}:halve" and not sequential(again)
    assert vmlab.Renderer(again).radius(3) == vmlab.Renderer(s).r1 / 8


def test_an_adaptive_schedule_renders_in_order_and_resumes_exactly():
    straight = vmlab.Renderer("cbox-spheres-ceiling", schedule=EXAMPLE, **TINY)
    assert sequential(straight.settings)
    whole = straight.render_chunk(1, 4)
    first = vmlab.Renderer("cbox-spheres-ceiling", schedule=EXAMPLE, **TINY)
    part = first.render_chunk(1, 2)
    saved = first.sequential_state.snapshot()  # what an experiment's checkpoint keeps
    assert int(saved["schedule-total"]) > 0
    resumed = vmlab.Renderer("cbox-spheres-ceiling", schedule=EXAMPLE, **TINY)
    resumed.sequential_state.restore(saved)
    part.merge(resumed.render_chunk(3, 2))
    # the same iterations (only the order of the sums differs: (1 + 2) + (3 + 4))
    assert np.allclose(part.sum, whole.sum, rtol=1e-14, atol=0)
    assert resumed.radius(4) == straight.radius(4) < straight.r1
    with pytest.raises(VmlabError, match=r"renders its iterations in order; iteration 2"):
        vmlab.Renderer("cbox-spheres-ceiling", schedule=EXAMPLE, **TINY).render_chunk(2, 1)


def test_the_example_through_the_cli(tmp_path):
    out = tmp_path / "adaptive.exr"
    argv = ["render", "--quiet", "--scene", "cbox-spheres-ceiling", "--algorithm", "ppm"]
    argv += ["--resolution", "8", "--max-length", "3", "--iterations", "2"]
    argv += ["--radius-factor", "0.1", "--schedule", EXAMPLE, "--output", str(out)]
    assert main(argv) == 0
    image, meta = read_exr(str(out))
    assert meta["schedule"] == EXAMPLE
    api = vmlab.Renderer("cbox-spheres-ceiling", schedule=EXAMPLE, **TINY).run(iterations=2)
    assert np.array_equal(image, api.image().astype(np.float32))


def test_dask_refuses_an_adaptive_schedule():
    from vmlab.distributed import render_distributed

    s = RenderSettings(scene="cbox-spheres-ceiling", schedule=EXAMPLE, **TINY)
    said = (
        r"--executor dask: ppm with --schedule /.*adaptive_schedule\.py:photon_count renders its "
        r"iterations in order \(its radius schedule keeps a state"
    )
    with pytest.raises(VmlabError, match=said):
        render_distributed(None, s, 1, 4)


@pytest.mark.full
def test_dask_workers_load_a_schedule_and_a_kernel_by_reference(tmp_path):
    """The workers are other processes: they import the user's files from the references."""
    pytest.importorskip("dask.distributed")
    from vmlab.distributed import close, connect, render_distributed

    path = _write(
        tmp_path, "halving.py", "def halve(i, r1, alpha):\n    return r1 / 2 ** (i / 4)\n"
    )
    kernel = os.path.join(ROOT, "examples", "epanechnikov.py") + ":epanechnikov"
    local = vmlab.Renderer(
        "cbox-spheres-ceiling", schedule=f"{path}:halve", merge_kernel=kernel, **TINY
    )
    local.run(iterations=4)
    client = connect(workers=2)
    try:
        film = render_distributed(client, local.settings, 1, 4, chunk=1)
    finally:
        close(client)
    assert np.array_equal(film.sum, local.film.sum)  # one iteration per chunk: bit-identical
