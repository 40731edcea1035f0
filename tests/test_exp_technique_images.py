"""[technique_images]: an experiment renders each (scene, method) once more with per-technique
layers and its report shows them (the MIS-variants comparison's per-technique variance images)."""

import os
import textwrap

import pytest

from vmlab.errors import VmlabError

CONFIG = """
    scenes = ["cbox-empty-ceiling"]
    resolution = 8
    max_length = 4
    repetitions = 1
    [checkpoints]
    iterations = [1, 2]
    [[methods]]
    name = "vcm-{mis}"
    algorithm = "vcm"
    mis = ["power", "balance"]
    [[methods]]
    algorithm = "sppm"
    [reference]
    algorithm = "bpt"
    iterations = 8
    [fit]
    bootstrap = 50
    [plots]
    enabled = false
    """


@pytest.mark.full
def test_technique_images_are_rendered_kept_and_reported(tmp_path, monkeypatch):
    from vmlab.exp import run_experiment
    from vmlab.film import read_exr

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    (tmp_path / "e.toml").write_text(
        textwrap.dedent(CONFIG) + "[technique_images]\niterations = 3\nmax_length = 3\n"
    )
    said = []
    out = run_experiment(str(tmp_path / "e.toml"), "run", progress=False, log=said.append)
    folder = os.path.join(out, "techniques", "cbox-empty-ceiling")
    assert sorted(os.listdir(folder)) == [
        "vcm-balance.exr",
        "vcm-balance.png",
        "vcm-power.exr",
        "vcm-power.png",
    ]
    assert any("sppm: skipped" in s for s in said), said  # sequential: no per-technique layers
    image, meta, layers = read_exr(os.path.join(folder, "vcm-balance.exr"), with_layers=True)
    assert meta["iterations"] == "3" and "mis" in meta
    assert "techniques.variance" in layers and any(
        k.endswith(".variance") and k.startswith("k3") for k in layers
    )
    assert image.sum() > 0
    html = open(os.path.join(out, "report.html"), encoding="utf-8").read()
    assert "vcm-balance.exr" in html and "vcm-power.exr" in html
    # kept on a rerun: not rendered again
    stamp = os.path.getmtime(os.path.join(folder, "vcm-power.exr"))
    run_experiment(str(tmp_path / "e.toml"), "run", progress=False, log=lambda s: None)
    assert os.path.getmtime(os.path.join(folder, "vcm-power.exr")) == stamp


@pytest.mark.parametrize(
    "table, message",
    [
        ("max_length = 2", r"technique_images\.iterations: missing"),
        ("iterations = 4\nmax_length = 13", r"technique_images\.max_length: at most 12"),
        ("iterations = 4\nlength = 3", r"technique_images.*length"),
    ],
)
def test_technique_images_errors_name_the_key(tmp_path, table, message):
    from vmlab.exp.config import load_config

    (tmp_path / "e.toml").write_text(
        textwrap.dedent(CONFIG) + "[technique_images]\n" + table + "\n"
    )
    with pytest.raises(VmlabError, match=message):
        load_config(str(tmp_path / "e.toml"))
