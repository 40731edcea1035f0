"""A whole experiment on the synthetic renderer (known rates): run folder, fits, plots, CLI."""

import csv
import json
import os
import subprocess
import sys
import textwrap

import pytest

from vmlab.exp import records, run_experiment, synthetic
from vmlab.exp.synthetic import SyntheticRenderer

CONFIG = """
name = "synthetic"
scenes = ["cbox-spheres-ceiling"]
resolution = 8
repetitions = 8
warmup = false
[checkpoints]
powers_of_two = [3, 9]
[[methods]]
algorithm = "pt"
[[methods]]
name = "ppm-a{alpha}"
algorithm = "ppm"
alpha = [0.3, 0.5, 0.8]
[reference]
algorithm = "pt"
iterations = 16384
chunks = 8
[masks.corner]
rect = [0, 0, 4, 4]
[fit]
bootstrap = 300
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("exp")
    old = os.getcwd()
    os.chdir(tmp)
    os.environ["VMLAB_NO_GIT"] = "1"
    try:
        (tmp / "exp.toml").write_text(textwrap.dedent(CONFIG))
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
    return out


@pytest.mark.full
def test_run_folder_layout(run_dir):
    for f in (
        "config.toml",
        "config.resolved.toml",
        "run.json",
        "metrics.csv",
        "references.json",
        "fits.json",
        "ensemble.csv",
        "summary.md",
        "references/cbox-spheres-ceiling.exr",
    ):
        assert os.path.isfile(os.path.join(run_dir, f)), f
    run = records.read_json(os.path.join(run_dir, "run.json"))
    assert run["status"] == "finished" and run["analysis"] == "ok"
    assert set(run["versions"]) >= {"vmlab", "numba", "embreex", "python"}
    assert {"commit", "dirty"} <= set(run["git"]) and run["host"]["hostname"]
    assert run["start_time"] and run["end_time"] and run["sessions"][0]["status"] == "finished"
    images = os.path.join(run_dir, "images", "cbox-spheres-ceiling", "pt")
    assert sorted(os.listdir(images)) == [f"N{2**e:06d}.exr" for e in range(3, 10)]


@pytest.mark.full
def test_metrics_csv_has_one_row_per_scene_method_repetition_checkpoint(run_dir):
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 * 4 * 8 * 7
    assert len({(r["scene"], r["method"], r["repetition"], r["checkpoint"]) for r in rows}) == len(
        rows
    )
    assert {
        "scene",
        "method",
        "repetition",
        "seed",
        "checkpoint",
        "iterations",
        "time_s",
        "mse",
        "relmse",
        "rmse",
        "mse_corner",
        "relmse_corner",
        "rmse_corner",
    } <= set(rows[0])
    r = rows[0]
    assert float(r["rmse"]) == pytest.approx(float(r["mse"]) ** 0.5)


@pytest.mark.full
def test_efficiency_is_one_over_mse_times_time(run_dir):
    """metrics.csv, ensemble.csv, summary.md and the plots carry the relative efficiency 1 / (MSE x
    seconds), on the default time basis: the render's CPU seconds (cpu_s), recorded beside its wall
    seconds (time_s)."""
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        assert float(r["cpu_s"]) > 0 and float(r["time_s"]) > 0
        for mask in ("", "_corner"):
            want = 1.0 / (float(r["mse" + mask]) * float(r["cpu_s"]))
            assert float(r["efficiency" + mask]) == pytest.approx(want, rel=1e-12)
    with open(os.path.join(run_dir, "ensemble.csv")) as f:
        ens = list(csv.DictReader(f))
    for e in ens:
        assert float(e["efficiency"]) == pytest.approx(
            1.0 / (float(e["mse"]) * float(e["cpu_s"])), rel=1e-12
        )
    summary = open(os.path.join(run_dir, "summary.md")).read()
    assert "## Efficiency" in summary and "Time basis: **CPU time**" in summary
    assert "efficiency 1 / (MSE x CPU time seconds)" in summary
    assert os.path.isfile(os.path.join(run_dir, "plots", "efficiency-cbox-spheres-ceiling.png"))


@pytest.mark.full
def test_fits_recover_the_synthetic_rates(run_dir):
    fits = {r["method"]: r for r in json.load(open(os.path.join(run_dir, "fits.json")))}
    assert set(fits) == {"pt", "ppm-a0.3", "ppm-a0.5", "ppm-a0.8"}
    for rec in fits.values():
        assert {
            "scene",
            "method",
            "slope",
            "ci",
            "window",
            "variance_slope",
            "variance_ci",
            "bias2_slope",
            "bias2_ci",
        } <= set(rec)
        assert rec["window"] == [32, 512]  # the last four octaves
        assert (
            rec["ci"][0] <= rec["slope"] <= rec["ci"][1] or abs(rec["slope"] - rec["ci"][0]) < 0.05
        )
        assert set(rec["masks"]) == {"corner"}
    pt = fits["pt"]
    assert pt["slope"] == pytest.approx(-1.0, abs=0.1)
    assert pt["trim"] == 0.01 and pt["trimmed_slope"] == pytest.approx(
        -1.0, abs=0.1
    )  # no fireflies here
    assert pt["variance_slope"] == pytest.approx(-1.0, abs=0.1)
    assert pt["theory_slope"] == -1.0
    for a in (0.3, 0.5, 0.8):
        rec = fits[f"ppm-a{a}"]
        assert rec["theory_slope"] == pytest.approx(-min(a, 2 * (1 - a)))
        assert rec["variance_slope"] == pytest.approx(-a, abs=0.1)
        assert rec["variance_ci"][0] - 0.05 <= -a <= rec["variance_ci"][1] + 0.05
    # where the bias dominates (alpha 0.8: bias^2 ~ N^-0.4) the MSE follows it
    assert fits["ppm-a0.8"]["slope"] == pytest.approx(-0.4, abs=0.1)
    assert fits["ppm-a0.8"]["bias2_slope"] == pytest.approx(-0.4, abs=0.1)


@pytest.mark.full
def test_noise_floor_recorded(run_dir):
    refs = records.read_json(os.path.join(run_dir, "references.json"))
    floor = refs["cbox-spheres-ceiling"]["noise_floor"]
    assert floor["all"] == pytest.approx(SyntheticRenderer.sigma**2 / 16384, rel=0.3)
    assert "corner" in floor
    fits = json.load(open(os.path.join(run_dir, "fits.json")))
    assert all(r["noise_floor"] == pytest.approx(floor["all"]) for r in fits)


@pytest.mark.full
def test_plots_written_as_png_and_pdf(run_dir):
    plots = set(os.listdir(os.path.join(run_dir, "plots")))
    for name in (
        "error-N-cbox-spheres-ceiling",
        "error-time-cbox-spheres-ceiling",
        "variance-bias-cbox-spheres-ceiling",
        "slope-alpha",
        "insets-cbox-spheres-ceiling",
    ):
        assert f"{name}.png" in plots and f"{name}.pdf" in plots, name


@pytest.mark.full
def test_summary_tables(run_dir):
    text = open(os.path.join(run_dir, "summary.md")).read()
    assert "| cbox-spheres-ceiling | pt | all |" in text and "mean RMSE" in text


def cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "vmlab", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=dict(os.environ, VMLAB_NO_GIT="1"),
    )


@pytest.mark.full
def test_cli_fit_and_plot_read_the_run_folder(run_dir):
    synthetic.CALLS.clear()
    out = cli("fit", run_dir, "--window", "64,256", "--json")
    assert out.returncode == 0, out.stderr
    fits = json.loads(out.stdout)
    assert all(r["window"] == [64, 256] for r in fits)
    out = cli("fit", run_dir)
    assert out.returncode == 0 and "MSE slope" in out.stdout
    assert synthetic.CALLS == []


@pytest.mark.full
def test_cli_errors_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'scenes = ["cbox-spheres-ceiling"]\n[checkpoints]\niterations = [1]\n'
        '[[methods]]\nalgorithm = "x"\n'
    )
    out = cli("experiment", str(bad), "--out", str(tmp_path / "o"))
    assert out.returncode == 2 and "methods[0].algorithm" in out.stderr and "allowed" in out.stderr
    out = cli("fit", str(tmp_path))
    assert out.returncode == 2 and "not a run folder" in out.stderr


def test_register_adds_subcommands():
    import argparse

    from vmlab.exp.cli import register

    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    register(sub)
    args = p.parse_args(["experiment", "c.toml", "--out", "d"])
    assert args.config == "c.toml" and args.out == "d" and callable(args.func)
    args = p.parse_args(["compare", "a.exr", "b.exr", "--mask", "0,0,2,2"])
    assert args.mask == "0,0,2,2" and callable(args.func)
    assert callable(p.parse_args(["fit", "r"]).func) and callable(p.parse_args(["plot", "r"]).func)


def test_equal_time_checkpoints(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    monkeypatch.setattr(SyntheticRenderer, "delay", 0.002)
    (tmp_path / "t.toml").write_text(
        textwrap.dedent("""
        scenes = ["cbox-spheres-ceiling"]
        resolution = 8
        repetitions = 2
        time_basis = "wall"
        [checkpoints]
        time = [0.05, 0.1, 0.2]
        [[methods]]
        algorithm = "pt"
        [[methods]]
        algorithm = "bpm"
        [reference]
        iterations = 64
        chunks = 2
        [plots]
        enabled = false
        """)
    )
    out = run_experiment(
        str(tmp_path / "t.toml"),
        "run",
        renderer_factory=SyntheticRenderer,
        progress=False,
        log=lambda s: None,
    )
    rows = records.read_csv(os.path.join(out, "metrics.csv"))
    assert len(rows) == 2 * 2 * 3
    for r in rows:
        assert r["stop"] == "time" and r["time_s"] >= r["checkpoint"] and r["iterations"] >= 1
    by = {}
    for r in rows:
        by.setdefault((r["method"], r["repetition"]), []).append(r["iterations"])
    assert all(v == sorted(v) and v[-1] > v[0] for v in by.values())
    fits = json.load(open(os.path.join(out, "fits.json")))
    assert {r["x"] for r in fits} == {"time"}
    assert os.path.isfile(
        os.path.join(out, "images", "cbox-spheres-ceiling", "pt", "t000000.050s.exr")
    )


@pytest.mark.full
def test_local_slopes_and_median_of_means_in_a_run(tmp_path, monkeypatch):
    """fit.local_octaves gives every (method, mask) its local slopes and VCM its two-rate model,
    drawn in plots/local-slope-SCENE; fit.estimator = median-of-means adds mom_slope beside the
    mean's slope."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    (tmp_path / "loc.toml").write_text(
        textwrap.dedent("""
        scenes = ["cbox-spheres-ceiling"]
        resolution = 8
        repetitions = 4
        warmup = false
        [checkpoints]
        powers_of_two = [2, 7]
        [[methods]]
        algorithm = "vcm"
        [[methods]]
        algorithm = "ppm"
        alpha = 0.5
        [reference]
        algorithm = "pt"
        iterations = 4096
        chunks = 4
        [masks.corner]
        rect = [0, 0, 4, 4]
        [fit]
        bootstrap = 200
        estimator = "median-of-means"
        groups = 2
        local_octaves = 2
        [plots]
        formats = ["png"]
        """)
    )
    out = run_experiment(
        str(tmp_path / "loc.toml"),
        "run",
        renderer_factory=SyntheticRenderer,
        progress=False,
        log=lambda s: None,
    )
    fits = {r["method"]: r for r in json.load(open(os.path.join(out, "fits.json")))}
    for rec in fits.values():
        for r in (rec, rec["masks"]["corner"]):
            assert [(w["lo"], w["hi"]) for w in r["local"]] == [
                (4, 16),
                (8, 32),
                (16, 64),
                (32, 128),
            ]
            assert all(w["ci"] and w["ci"][0] <= w["ci"][1] for w in r["local"])
            assert all(
                w["mom_ci"] and w["mom_slope"] == pytest.approx(w["slope"], abs=0.4)
                for w in r["local"]
            )
            assert (
                r["mom_groups"] == 2
                and r["mom_ci"] is not None
                and r["mom_slope"] == pytest.approx(r["slope"], abs=0.3)
            )
    # the synthetic VCM is unbiased: its local slopes are -1 and its two-rate model needs no -alpha
    # part
    assert all(w["slope"] == pytest.approx(-1.0, abs=0.25) for w in fits["vcm"]["local"])
    m = fits["vcm"]["two_rate"]
    assert m["slopes"] == [-1.0, -0.75] and m["a"] > 0 and m["b"] < 0.2 * m["a"]
    assert "two_rate" not in fits["ppm"]  # merging only: one rate
    assert os.path.isfile(os.path.join(out, "plots", "local-slope-cbox-spheres-ceiling.png"))
    assert "median-of-means MSE slope (2 groups)" in open(os.path.join(out, "summary.md")).read()
