"""End to end with the real renderer: path tracing at 16x16 (slow: run with -m slow)."""

import json
import os
import textwrap

import pytest

pytestmark = pytest.mark.slow


def test_pt_experiment_end_to_end(tmp_path, monkeypatch):
    pytest.importorskip("vmlab.render")
    from vmlab.exp import records, run_experiment

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    (tmp_path / "e.toml").write_text(
        textwrap.dedent("""
        scenes = ["cbox-spheres-ceiling"]
        resolution = 16
        repetitions = 3
        [checkpoints]
        powers_of_two = [2, 6]
        [[methods]]
        algorithm = "pt"
        [reference]
        algorithm = "pt"
        iterations = 1024
        chunks = 4
        [masks.top]
        rect_fraction = [0.0, 0.0, 1.0, 0.5]
        [fit]
        bootstrap = 200
        [plots]
        formats = ["png"]
        """)
    )
    out = run_experiment(str(tmp_path / "e.toml"), "run", progress=False, log=lambda s: None)
    rows = records.read_csv(os.path.join(out, "metrics.csv"))
    assert len(rows) == 3 * 5
    (fit,) = json.load(open(os.path.join(out, "fits.json")))
    assert fit["method"] == "pt" and fit["theory_slope"] == -1.0
    assert -1.4 < fit["slope"] < -0.6 and fit["ci"] is not None
    assert -1.4 < fit["variance_slope"] < -0.6
    assert os.path.isfile(os.path.join(out, "plots", "error-N-cbox-spheres-ceiling.png"))
    # the reference is the mean of its chunks: rerunning reuses everything
    run_experiment(
        str(tmp_path / "e.toml"), "run", progress=False, log=lambda s: None, analyse=False
    )
    assert records.read_json(os.path.join(out, "run.json"))["status"] == "finished"
