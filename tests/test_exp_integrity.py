"""Integrity of run folders: truncated, corrupted or altered stored files are named with the way to
recover, or rebuilt, never used silently; a full disk and SIGTERM mid-run lose nothing finished;
leftovers of interrupted writes are cleaned on resume; bad seeds, --out and sizes are refused up
front."""

import errno
import glob
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from synthetic_runs import clean, run_synthetic, write_config  # noqa: F401 (clean: autouse fixture)

from vmlab import durable
from vmlab.cli import main
from vmlab.errors import IntegrityError, VmlabError
from vmlab.exp import records, renderers, synthetic
from vmlab.exp.fit import fit_run
from vmlab.exp.synthetic import SyntheticRenderer
from vmlab.film import read_exr

CONFIG = """
name = "integrity"
scenes = ["cbox-spheres-ceiling"]
resolution = 8
repetitions = 3
warmup = false
[checkpoints]
iterations = [4, 8, 16, 32]
[[methods]]
algorithm = "pt"
[[methods]]
name = "ppm"
algorithm = "ppm"
alpha = 0.5
[reference]
iterations = 64
chunks = 4
[fit]
bootstrap = 50
"""
SCENE = "cbox-spheres-ceiling"


def config(tmp_path, text=CONFIG, name="exp.toml"):
    return write_config(tmp_path, text, name)


def run(cfg, out, log=None, **kw):
    return run_synthetic(cfg, out, log, **kw)


def state(out, method="pt", rep=1):
    return os.path.join(out, "state", SCENE, method, f"rep{rep:03d}")


def metrics(out):
    rows = records.read_csv(os.path.join(out, "metrics.csv"), verify=True)
    return {(r["scene"], r["method"], r["repetition"], r["checkpoint"]): r for r in rows}


def assert_same_metrics(a, b):
    assert a.keys() == b.keys()
    for k in a:
        for col in ("iterations", "mse", "relmse", "rmse"):
            assert a[k][col] == pytest.approx(b[k][col], rel=1e-12, abs=0), (k, col)


def cut(path, keep):
    data = open(path, "rb").read()
    open(path, "wb").write(data[:keep] if keep >= 0 else data[: len(data) + keep])


def slopes(fits):
    return {(f["scene"], f["method"]): f["slope"] for f in fits}


# --- item 2: metrics.csv -------------------------------------------------------------------------


def test_truncated_metrics_csv_is_rebuilt_from_the_state_files(tmp_path, capsys):
    run(config(tmp_path), "out")
    whole = open("out/metrics.csv", "rb").read()
    before = slopes(fit_run("out", log=lambda s: None))
    cut("out/metrics.csv", -7)  # the last row cut mid-number
    said = []
    after = fit_run("out", log=said.append)
    assert any(
        "metrics.csv: does not match its checksum" in s
        and "rebuilt it from the state files (24 rows)" in s
        for s in said
    ), said
    assert slopes(after) == before  # no method dropped, no slope changed
    assert open("out/metrics.csv", "rb").read() == whole

    os.remove("out/metrics.csv.sha256")  # a folder of an older version: no checksum
    cut("out/metrics.csv", -7)
    assert main(["fit", "out"]) == 0
    assert "the last line is cut off" in capsys.readouterr().err
    assert open("out/metrics.csv", "rb").read() == whole

    os.remove("out/metrics.csv")  # deleted: rebuilt the same way
    assert slopes(fit_run("out", log=said.append)) == before
    assert any("metrics.csv: missing; rebuilt it from the state files" in s for s in said)
    assert open("out/metrics.csv", "rb").read() == whole


def test_damaged_metrics_without_states_is_refused(tmp_path, capsys):
    run(config(tmp_path), "out")
    for d in glob.glob("out/state/*/*/*"):
        for f in os.listdir(d):
            os.remove(os.path.join(d, f))
    lines = open("out/metrics.csv").read().splitlines()
    open("out/metrics.csv", "w").write(
        "\n".join(lines[:-1] + [lines[-1][:-3]]) + "\n"
    )  # one cell short-cut
    assert main(["fit", "out"]) == 2
    err = capsys.readouterr().err
    assert (
        "metrics.csv: does not match its checksum" in err and "no state files to rebuild it" in err
    )
    assert "Traceback" not in err and not os.path.exists("out/fits.json")


# --- item 3: state and references ----------------------------------------------------------------


def test_truncated_state_json_is_named_and_a_finished_run_stays_finished(tmp_path, capsys):
    cfg = config(tmp_path)
    run(cfg, "whole")
    run(cfg, "out")
    assert records.read_json("out/run.json")["status"] == "finished"
    cut(os.path.join(state("out"), "state.json"), 100)
    assert main(["experiment", cfg, "--out", "out", "--no-progress", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"{state('out')}/state.json: damaged or truncated JSON" in err.replace(
        os.getcwd() + "/", ""
    )
    assert (
        "delete" in err and "rep001 and run the experiment again" in err and "Traceback" not in err
    )
    assert records.read_json("out/run.json")["status"] == "finished"
    import shutil

    shutil.rmtree(state("out"))  # as the message says
    synthetic.CALLS.clear()
    run(cfg, "out")
    assert {(c[0], c[1]) for c in synthetic.CALLS} == {("pt", 2)}  # only that run is rendered again
    assert_same_metrics(metrics("out"), metrics("whole"))


def test_altered_state_json_fails_its_checksum(tmp_path):
    run(config(tmp_path), "out")
    p = os.path.join(state("out"), "state.json")
    st = json.load(open(p))
    st["rows"][0]["mse"] *= 0.5  # valid JSON, a changed number
    json.dump(st, open(p, "w"))
    with pytest.raises(IntegrityError, match="state.json: does not match its checksum"):
        run(config(tmp_path), "out")


@pytest.mark.full
@pytest.mark.parametrize("damage", ["replace", "truncate"])
def test_altered_or_truncated_state_arrays_are_refused(tmp_path, damage):
    cfg = config(tmp_path)
    run(cfg, "out")
    sd = os.path.abspath(state("out"))
    img = os.path.join(sd, "img-N000016.npy")
    if damage == "replace":
        np.save(img, np.load(img) * 1.01)  # a valid array, other values
    else:
        cut(img, 90)
    with pytest.raises(VmlabError, match=f"{img}: .*(checksum|damaged).* delete {sd}"):
        fit_run("out", log=lambda s: None)
    # the running sum is read on resume: more checkpoints continue from it
    total = os.path.join(sd, "sum-N000032.npy")
    np.save(total, np.load(total) + 1.0)
    with pytest.raises(VmlabError, match=f"{total}: does not match the checksum in state.json"):
        run(
            config(tmp_path, CONFIG.replace("[4, 8, 16, 32]", "[4, 8, 16, 32, 64]"), "more.toml"),
            "out",
        )


def cached_reference():
    (exr,) = glob.glob("runs/.references/*.exr")
    return exr


@pytest.mark.full
@pytest.mark.parametrize("damage", ["truncate", "replace"])
def test_damaged_reference_cache_is_rendered_again(tmp_path, damage):
    import OpenImageIO as oiio

    cfg = config(tmp_path)
    run(cfg, "a")
    exr = cached_reference()
    good = read_exr(exr)[0]
    if damage == "truncate":
        cut(exr, os.path.getsize(exr) // 2)
    else:  # another image under the same name and key
        buf = oiio.ImageBuf(exr)
        buf.setpixel(3, 3, (5.0, 5.0, 5.0))
        buf.write(exr)
    said = []
    synthetic.CALLS.clear()
    run(cfg, "b", log=said.append)
    assert any(exr in s and "rendering the reference again" in s for s in said), said
    assert any(c[0] == "vcm" for c in synthetic.CALLS)
    assert np.array_equal(
        read_exr(exr, require_checksum=True)[0], good
    )  # the same again (pure iterations)
    assert_same_metrics(metrics("b"), metrics("a"))


def test_damaged_reference_copy_is_named_by_fit_and_rewritten_by_a_rerun(tmp_path, capsys):
    cfg = config(tmp_path)
    run(cfg, "out")
    copy = f"out/references/{SCENE}.exr"
    cut(copy, 200)
    assert main(["fit", "out"]) == 2
    err = capsys.readouterr().err
    assert f"{SCENE}.exr: " in err and "config.toml --out" in err and "Traceback" not in err
    run(cfg, "out")
    fit_run("out", log=lambda s: None)


@pytest.mark.full
def test_plot_fits_again_and_falls_back_to_the_state_image(tmp_path):
    from vmlab.exp.plot import plot_run

    run(config(tmp_path, CONFIG + '[plots]\nformats = ["png"]\n'), "out")
    fit_run("out", log=lambda s: None)
    cut("out/ensemble.csv", -5)
    cut(f"out/images/{SCENE}/pt/N000032.exr", 300)
    said = []
    written = plot_run("out", log=said.append)
    assert any(
        "ensemble.csv: does not match its checksum" in s and "fitting again" in s for s in said
    ), said
    assert any("N000032.exr" in s and "using the checkpoint's image from" in s for s in said), said
    assert os.path.join(os.path.abspath("out"), "plots", f"insets-{SCENE}.png") in written
    records.read_csv("out/ensemble.csv", verify=True)


def test_damaged_reference_chunk_is_rendered_again(tmp_path, monkeypatch):
    cfg = config(tmp_path)
    SyntheticRenderer.fail_at = (1000003, 40)  # the reference stops in its third chunk
    with pytest.raises(KeyboardInterrupt):
        run(cfg, "a")
    SyntheticRenderer.fail_at = None
    (chunk,) = glob.glob("runs/.references/*.partial/chunk001.npy")
    np.save(chunk, np.load(chunk) * 2)  # altered: fails its sha256
    said = []
    run(cfg, "a", log=said.append)
    assert any("chunk001.npy: damaged reference chunk" in s for s in said), said
    run(cfg, "whole-fresh")
    for f in glob.glob("runs/.references/*.exr"):
        assert os.path.getsize(f) > 0
    assert_same_metrics(metrics("a"), metrics("whole-fresh"))


# --- items 1, 6: a full disk during an experiment ------------------------------------------------


@pytest.mark.full
def test_full_disk_mid_experiment_is_one_line_and_resumes(tmp_path, monkeypatch, capsys):
    cfg = config(tmp_path)
    run(cfg, "whole")
    monkeypatch.setattr(renderers, "default_factory", lambda: SyntheticRenderer)
    real, calls = durable._open, [0]

    def filling(p, mode):
        calls[0] += 1
        if calls[0] > 40:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(p, mode)

    monkeypatch.setattr(durable, "_open", filling)
    args = ["experiment", cfg, "--out", "full", "--no-progress", "--no-plots"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "vmlab: error: " in err and "No space left on device" in err
    assert (
        "The checkpoints finished before it are kept: run the same command again to resume" in err
    )
    assert (
        "Traceback" not in err
        and len([line for line in err.splitlines() if line.startswith("vmlab: error")]) == 1
    )
    assert not [f for _, _, fs in os.walk("full") for f in fs if durable.is_temp(f)]
    monkeypatch.setattr(durable, "_open", real)  # space freed
    assert main(args) == 0
    assert_same_metrics(metrics("full"), metrics("whole"))


# --- item 7: SIGTERM and leftovers ---------------------------------------------------------------

TERM_SCRIPT = """
import sys
from vmlab.cli import main
from vmlab.exp import renderers
from vmlab.exp.synthetic import SyntheticRenderer
SyntheticRenderer.delay = 0.01
renderers.default_factory = lambda: SyntheticRenderer
sys.exit(main(["experiment", sys.argv[1], "--out", sys.argv[2], "--no-progress", "--no-plots"]))
"""


@pytest.mark.full
def test_sigterm_mid_experiment_saves_state_and_run_json(tmp_path):
    cfg = config(tmp_path)
    run(cfg, "whole")
    script = tmp_path / "victim.py"
    script.write_text(TERM_SCRIPT)
    proc = subprocess.Popen(
        [sys.executable, str(script), cfg, "term"],
        env=dict(os.environ, VMLAB_NO_GIT="1"),
        cwd=str(tmp_path),
        stderr=subprocess.PIPE,
        text=True,
    )
    st = tmp_path / "term" / state("", "pt", 1) / "state.json"
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if st.exists() and json.loads(st.read_text())["done"]:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the run finished before it could be stopped"
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=60)[1]
    assert (
        proc.returncode == 128 + signal.SIGTERM
        and "terminated by SIGTERM" in err
        and "Traceback" not in err
    )
    rj = records.read_json("term/run.json")
    assert rj["status"] == "interrupted" and rj["sessions"][-1]["status"] == "interrupted"
    assert not os.path.exists("term/.lock")
    run(cfg, "term")
    assert_same_metrics(metrics("term"), metrics("whole"))


def test_leftovers_of_interrupted_writes_are_removed_on_resume(tmp_path):
    cfg = config(tmp_path)
    run(cfg, "out")
    planted = [
        "out/.metrics.csv.partial-123",
        f"out/images/{SCENE}/pt/N000004.exr.tmp.exr",
        f"{state('out')}/state.json.tmp4242",
        f"{state('out')}/.sum-N000032.npy.partial-1",
        "out/run.json.tmp77",
    ]
    for p in planted:
        open(p, "w").write("partial")
    assert glob.glob(f"out/images/{SCENE}/pt/*.exr") != sorted(
        glob.glob(f"out/images/{SCENE}/pt/N*.exr")
    )
    said = []
    run(cfg, "out", log=said.append)
    assert not any(os.path.exists(p) for p in planted)
    assert any("removed 5 partial file(s)" in s for s in said), said
    everything = [f for _, _, fs in os.walk("out") for f in fs]
    assert not any(durable.is_temp(f) for f in everything)


# --- items 4-6: refused before any work ----------------------------------------------------------


@pytest.mark.parametrize(
    "edit, needle",
    [
        (("seed = 1\n", "seed = 1e23\n"), "exp.toml: seed: expected an integer, got 1e+23"),
        (
            ("warmup = false\n", f"warmup = false\nseed = {2**63 - 2}\n"),
            "exp.toml: seed: must lie in 0 .. 2^63 - 1 (with 2 more for the repetitions)",
        ),
        (
            ("chunks = 4\n", f"chunks = 4\nseed = {2**63}\n"),
            "exp.toml: reference.seed: must lie in 0 .. 2^63 - 1",
        ),
    ],
)
def test_config_seeds_out_of_range_are_refused(tmp_path, edit, needle):
    text = (
        CONFIG
        if edit[0] != "seed = 1\n"
        else CONFIG.replace("warmup = false\n", "warmup = false\nseed = 1\n")
    )
    with pytest.raises(VmlabError) as e:
        run(config(tmp_path, text.replace(*edit)), "out")
    assert needle in str(e.value)


def test_experiment_too_large_for_memory_is_refused_up_front(tmp_path):
    t = time.perf_counter()
    with pytest.raises(
        VmlabError, match=r"exp.toml: resolution: methods pt at 20000x20000 needs at least .* GiB"
    ):
        run(config(tmp_path, CONFIG.replace("resolution = 8", "resolution = 20000")), "big")
    assert (
        time.perf_counter() - t < 10
        and not os.path.exists("big/run.json")
        and synthetic.CALLS == []
    )


def test_bad_out_and_scheduler_are_refused(tmp_path, capsys):
    cfg = config(tmp_path)
    open("afile", "w").write("x")
    for args, needle in (
        (["--out", "afile"], "--out: afile exists and is not a folder"),
        (
            ["--out", "o", "--executor", "dask", "--scheduler", "tcp://host:notaport"],
            "--scheduler: expected a dask scheduler address tcp://HOST:PORT",
        ),
        (["--out", "o", "--max-memory=-5G"], "--max-memory: expected a size"),
    ):
        assert main(["experiment", cfg, "--no-progress", *args]) == 2
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, err
    ro = tmp_path / "ro"
    ro.mkdir()
    p = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)], capture_output=True
    )
    if p.returncode != 0:
        pytest.skip("cannot mount a read-only tmpfs here")
    try:
        assert main(["experiment", cfg, "--no-progress", "--out", str(ro)]) == 2
        assert f"--out: cannot write into {ro}: Read-only file system" in capsys.readouterr().err
    finally:
        subprocess.run(["umount", str(ro)], capture_output=True)
