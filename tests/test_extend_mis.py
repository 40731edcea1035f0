"""MIS heuristics of your own (vmlab/extend/heuristics.py, docs/extending.md).

1. A user heuristic that re-implements the power heuristic renders the built-in (recursive) power
   heuristic's image to 1e-12 relative, for bpt and vcm: the techniques the engine hands a
   heuristic, their densities, classes and switches, are right.
2. Those inputs equal the brute-force oracle's (vmlab/testing/_oracle.py) on random paths, for
   every technique subset; vmlab.testing.mis passes the built-in heuristics and the example's, and
   fails with a clear AssertionError on heuristics whose weights do not sum to one.
3. The errors a user meets first: a heuristic numba cannot compile (its file and line), a wrong
   signature, a name that is neither built in nor a reference, a setting it cannot serve.
4. The reference travels as a string (pickled settings, the metadata), and the example runs
   through the CLI and through examples/mis.toml.
"""

import os
import pickle

import numba
import numpy as np
import pytest

from vmlab.engine.mis_full import path_techniques
from vmlab.errors import VmlabError
from vmlab.exp.config import tomllib
from vmlab.extend import heuristics
from vmlab.render import Renderer
from vmlab.settings import RenderSettings
from vmlab.testing import _oracle
from vmlab.testing.mis import SUBSETS, check_mis_heuristic, heuristic_inputs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "examples", "discount_merges.py") + ":discount_merges"
USER_POWER = "vmlab.extend.heuristics:power"  # the built-in power heuristic, written as a user's
TINY = dict(resolution=8, max_length=5, seed=3)


def _render(mis, algorithm, iterations=2, **options):
    r = Renderer("cbox-spheres-point", algorithm=algorithm, mis=mis, **TINY, **options)
    r.run(iterations)
    return r.image()


@pytest.mark.parametrize("algorithm", ["bpt", "vcm"])
def test_a_user_power_heuristic_renders_the_built_in_image(algorithm):
    want, got = _render("power", algorithm), _render(USER_POWER, algorithm)
    assert want.max() > 0
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)


def test_from_python_the_function_itself_renders_as_its_reference():
    """vmlab.render(mis=f) compiles f as the reference to it would (a notebook's heuristic)."""
    got = _render(heuristics.power, "vcm")
    np.testing.assert_array_equal(got, _render(USER_POWER, "vcm"))
    assert RenderSettings(algorithm="vcm", mis=heuristics.power, **TINY).mis_mode > 0


def test_a_user_heuristic_changes_the_image_where_merges_count():
    """The discount reaches the estimator: merging's weight moves to the other techniques."""
    power, discount = _render("power", "vcm"), _render(EXAMPLE, "vcm")
    assert np.isfinite(discount).all() and not np.array_equal(power, discount)


def test_the_engine_hands_a_heuristic_the_oracles_techniques():
    for path in _oracle.random_paths(60, seed=5):
        for subset in SUBSETS:
            log_np, enabled, kind, _ = heuristic_inputs(path, subset)
            switches = [1.0 if c in subset else 0.0 for c in _oracle.CLASSES]
            got = path_techniques(*path, switches, _oracle.purely_specular(path.spec))
            finite = np.isfinite(log_np)
            assert np.array_equal(np.isfinite(got[0]), finite), (path, subset)
            np.testing.assert_allclose(got[0][finite], log_np[finite], rtol=1e-12, atol=1e-12)
            assert np.array_equal(got[1], enabled) and np.array_equal(got[2], kind)


def test_the_check_passes_the_built_in_heuristics_and_the_example():
    for h in (heuristics.power, heuristics.balance, EXAMPLE):
        done = check_mis_heuristic(h, n_paths=40)
        assert done["weights"] > 1000 and done["max_deviation"] < 1e-12


@numba.njit
def _ignores_the_switches(log_np, enabled, kind, sampled):
    """The power heuristic over every technique that can build the path, enabled or not: a
    plausible bug, whose weights sum to less than one once a technique class is switched off."""
    z = 0.0
    for t in range(len(log_np)):
        z += np.exp(2.0 * (log_np[t] - log_np[sampled]))
    return 1.0 / z


def _double_merges(log_np, enabled, kind, sampled):
    """A plain function that counts a merge twice (weight 2 w where the normalisation has w)."""
    w = heuristics.power(log_np, enabled, kind, sampled)
    return 2.0 * w if kind[sampled] == heuristics.MERGE else w


@pytest.mark.parametrize("wrong", [_ignores_the_switches, _double_merges])
def test_the_check_fails_on_weights_that_do_not_sum_to_one(wrong):
    with pytest.raises(AssertionError, match=r"gives weights that sum to .*, not 1 .*techniques"):
        check_mis_heuristic(wrong, n_paths=20)


def _write(tmp_path, text):
    path = tmp_path / "my_mis.py"
    path.write_text("import math\nimport numba\n\n\n" + text)
    return path


def test_a_heuristic_numba_cannot_compile_names_the_file_and_line(tmp_path):
    path = _write(
        tmp_path,
        "@numba.njit\ndef h(log_np, enabled, kind, sampled):\n"
        "    label = 'merge'\n    return log_np[sampled] + label\n",
    )
    with pytest.raises(
        VmlabError,
        match=r"--mis '.*my_mis\.py:h': numba cannot compile it: .*add\(float64, .*\) \(.*"
        r"my_mis\.py, line 8: return log_np\[sampled\] \+ label\)",
    ):
        RenderSettings(algorithm="vcm", mis=f"{path}:h", **TINY)


def test_a_wrong_signature_says_the_right_one(tmp_path):
    path = _write(tmp_path, "def h(log_np, sampled):\n    return 1.0\n")
    with pytest.raises(
        VmlabError,
        match=r"my_mis\.py, line 5: h\(log_np, sampled\) must take four arguments, "
        r"\(log_np, enabled, kind, sampled\)",
    ):
        RenderSettings(algorithm="vcm", mis=f"{path}:h", **TINY)


@pytest.mark.parametrize(
    "options, error",
    [
        (
            dict(algorithm="vcm", mis="powr"),
            r"--mis: unknown MIS weighting 'powr'; allowed: power, balance, correlation, "
            r"variance, or a heuristic of your own as module:function",
        ),
        (dict(algorithm="ppm", mis=USER_POWER), r"--mis: a heuristic of your own weighs .* pt, "),
        (
            dict(algorithm="vcm", mis=USER_POWER, radius_mode="sppm"),
            r"--mis: a heuristic of your own .*--radius-mode global",
        ),
        (dict(algorithm="vcm", mis=USER_POWER, mis_beta=1.0), r"--mis-beta: an exponent applies"),
        (dict(algorithm="vcm", mis="no_such_module_xyz:h"), r"--mis .*no module 'no_such_"),
        (
            dict(algorithm="ppm", mis=heuristics.power),
            r"--mis: a heuristic of your own weighs .* pt, ",
        ),
    ],
)
def test_settings_a_heuristic_cannot_serve_are_refused(options, error):
    with pytest.raises(VmlabError, match=error):
        RenderSettings(**options, **TINY)


def test_the_reference_travels_as_an_absolute_path(monkeypatch):
    monkeypatch.chdir(ROOT)
    s = RenderSettings(algorithm="vcm", mis="examples/discount_merges.py:discount_merges", **TINY)
    assert s.mis == EXAMPLE and s.mis_mode > 0  # a worker elsewhere loads the same file
    again = pickle.loads(pickle.dumps(s))
    assert again == s and isinstance(again.mis, str)
    assert RenderSettings(algorithm="vcm", mis="power", **TINY).mis_mode == 0


def test_the_example_through_the_cli(tmp_path):
    from vmlab.cli import main
    from vmlab.film import read_exr

    out = tmp_path / "discount.exr"
    args = ["render", "--scene", "cbox-spheres-point", "--algorithm", "vcm", "--quiet"]
    args += ["--mis", EXAMPLE, "--iterations", "2", "--resolution", "8", "--max-length", "5"]
    assert main(args + ["--output", str(out)]) == 0
    img, meta = read_exr(str(out))
    assert meta["mis"] == EXAMPLE and np.isfinite(img).all() and img.mean() > 0


def _shrunk_config(tmp_path):
    """examples/mis.toml at 8x8, 2 repetitions, N = 1, 2, 4, its reference cached in tmp_path."""
    from vmlab.exp.config import dumps_toml

    with open(os.path.join(ROOT, "examples", "mis.toml"), "rb") as f:
        doc = tomllib.load(f)
    doc.update(resolution=8, max_length=5, repetitions=2)
    doc["checkpoints"] = {"iterations": [1, 2, 4]}
    doc["reference"].update(iterations=8, chunks=2, cache=str(tmp_path / "refs"))
    doc["fit"] = {"octaves": 2, "bootstrap": 20}
    doc["plots"] = {"enabled": False}
    (tmp_path / "mis.toml").write_text(dumps_toml(doc))
    return str(tmp_path / "mis.toml")


def _metrics(out):
    """metrics.csv's rows without the columns that depend on how long the renders took."""
    from vmlab.exp import records

    timed = ("time_s", "cpu_s", "finished_at", "efficiency")
    return [
        {k: v for k, v in row.items() if not k.startswith(timed)}
        for row in records.read_csv(os.path.join(out, "metrics.csv"))
    ]


def test_the_example_through_its_experiment_config(tmp_path, monkeypatch):
    """examples/mis.toml, shrunk: both methods run and are fitted, and the user's method renders
    with the example's heuristic (its path kept absolute in the resolved config)."""
    import json

    from vmlab.exp import run_experiment

    monkeypatch.chdir(ROOT)  # the config names the example relative to the repository's root
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    cfg = _shrunk_config(tmp_path)
    out = run_experiment(cfg, str(tmp_path / "run"), progress=False, log=lambda s: None)
    fits = json.load(open(os.path.join(out, "fits.json")))
    assert {f["method"] for f in fits} == {"power", "discount-merges"}
    assert f'mis = "{EXAMPLE}"' in open(os.path.join(out, "config.resolved.toml")).read()
    mse = {}
    for row in _metrics(out):
        mse.setdefault(row["method"], []).append(row["mse"])
    assert len(mse["power"]) == 6 and mse["power"] != mse["discount-merges"]


@pytest.mark.full
def test_the_heuristic_travels_to_dask_workers(tmp_path, monkeypatch):
    """The same shrunk run on a 2-worker LocalCluster: the workers load the heuristic from its
    reference and render what this process renders (every metric but the timings, exactly)."""
    pytest.importorskip("dask.distributed")
    from vmlab.distributed import close, connect
    from vmlab.exp import run_experiment

    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    cfg = _shrunk_config(tmp_path)
    local = run_experiment(
        cfg, str(tmp_path / "local"), progress=False, analyse=False, log=lambda s: None
    )
    client = connect(workers=2)
    try:
        dask = run_experiment(
            cfg,
            str(tmp_path / "dask"),
            progress=False,
            analyse=False,
            client=client,
            log=lambda s: None,
        )
    finally:
        close(client)
    assert _metrics(local) == _metrics(dask)
