"""`vmlab experiment --executor dask`: a 2-worker LocalCluster (127.0.0.1) writes the local run
folder.

Fresh runs form their sums exactly as the local runner does, so metrics.csv is compared exactly
(every column but time_s, cpu_s and finished_at, as text), and so are the state files and the
reference. A run resumed from a saved sum adds the rest as chunks on either executor; those sums are
reassociated, so resumed runs are compared to the uninterrupted one to relative 1e-12.
"""

import csv
import glob
import os
import textwrap

import numpy as np
import pytest

pytest.importorskip("dask.distributed")

from vmlab.cli import main  # noqa: E402
from vmlab.distributed import close, connect  # noqa: E402
from vmlab.exp import (  # noqa: E402
    cluster,
    records,
    run_experiment,  # noqa: E402
)
from vmlab.exp.synthetic import SyntheticRenderer  # noqa: E402

CONFIG = """
name = "tiny"
scenes = ["cbox-spheres-ceiling"]
resolution = 16
repetitions = 2
[checkpoints]
iterations = [2, 4, 8]
[[methods]]
algorithm = "pt"
[[methods]]
algorithm = "vcm"
[reference]
algorithm = "pt"
iterations = 32
chunks = 4
[masks.top]
rect = [0, 0, 16, 8]
[plots]
enabled = false
"""
TIMING = ("time_s", "cpu_s", "finished_at")


def timed(column):
    """Columns that depend on how long the renders took: time_s, cpu_s, finished_at,
    efficiency[_MASK]."""
    return column in TIMING or column.split("_")[0] == "efficiency"


@pytest.fixture(scope="module")
def client():
    c = connect(workers=2)
    yield c
    close(c)


@pytest.fixture
def cfg(tmp_path, monkeypatch):
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    p = tmp_path / "tiny.toml"
    p.write_text(textwrap.dedent(CONFIG))
    return str(p)


def run(cfg, where, **kw):
    """Run in its own folder `where`, so that each run renders (and caches) its own reference."""
    os.makedirs(where, exist_ok=True)
    old = os.getcwd()
    os.chdir(where)
    try:
        return run_experiment(cfg, "run", progress=False, analyse=False, log=lambda s: None, **kw)
    finally:
        os.chdir(old)


def csv_rows(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


def assert_close_metrics(a, b):
    ra, rb = (
        records.read_csv(os.path.join(a, "metrics.csv")),
        records.read_csv(os.path.join(b, "metrics.csv")),
    )
    assert len(ra) == len(rb) == 2 * 2 * 3
    for x, y in zip(ra, rb):
        for k in x:
            if timed(k):
                continue
            if isinstance(x[k], float):
                assert x[k] == pytest.approx(y[k], rel=1e-12, abs=0), (
                    x["method"],
                    x["repetition"],
                    k,
                )
            else:
                assert x[k] == y[k], k


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    p = tmp / "tiny.toml"
    p.write_text(textwrap.dedent(CONFIG))
    os.environ["VMLAB_NO_GIT"] = "1"
    try:
        return run(str(p), str(tmp)), str(
            p
        )  # also compiles the kernels before any worker loads them
    finally:
        os.environ.pop("VMLAB_NO_GIT", None)


@pytest.mark.full
def test_dask_run_folder_equals_the_local_one(local_run, client, tmp_path, monkeypatch):
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    local, cfg = local_run
    dask = run(cfg, str(tmp_path), client=client)  # reference chunks and checkpoints as tasks
    a, b = csv_rows(local), csv_rows(dask)
    assert len(a) == 2 * 2 * 3 and [list(r) for r in a] == [list(r) for r in b]
    for x, y in zip(a, b):  # exact: the same sums in the same order
        assert {k: v for k, v in x.items() if not timed(k)} == {
            k: v for k, v in y.items() if not timed(k)
        }
    files = sorted(
        os.path.relpath(f, local)
        for f in glob.glob(os.path.join(local, "state", "**", "*.npy"), recursive=True)
    )
    assert files == sorted(
        os.path.relpath(f, dask)
        for f in glob.glob(os.path.join(dask, "state", "**", "*.npy"), recursive=True)
    )
    assert len(files) == 2 * 2 * (3 + 1)  # an image per checkpoint, the last running sum
    for f in files:
        assert np.array_equal(np.load(os.path.join(local, f)), np.load(os.path.join(dask, f))), f
    from vmlab.film import read_exr

    ra = read_exr(os.path.join(local, "references", "cbox-spheres-ceiling.exr"), with_layers=True)
    rb = read_exr(os.path.join(dask, "references", "cbox-spheres-ceiling.exr"), with_layers=True)
    assert np.array_equal(ra[0], rb[0]) and np.array_equal(ra[2]["variance"], rb[2]["variance"])
    session = records.read_json(os.path.join(dask, "run.json"))["sessions"][-1]
    assert session["status"] == "finished" and session["executor"]["kind"] == "dask"
    assert session["executor"]["workers"] == 2


def interrupt_after(monkeypatch, commits):
    """Ctrl-C in the driver after `commits` checkpoints were committed (metrics.csv is written after
    each)."""
    real = records.write_csv
    calls = []

    def write_csv(*a, **kw):
        real(*a, **kw)
        calls.append(1)
        if len(calls) > commits:  # the first call writes the rows resumed from disk
            raise KeyboardInterrupt

    monkeypatch.setattr(records, "write_csv", write_csv)
    return lambda: monkeypatch.setattr(records, "write_csv", real)


@pytest.mark.full
def test_interrupted_dask_run_resumes_locally_and_back(local_run, client, tmp_path, monkeypatch):
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    local, cfg = local_run
    undo = interrupt_after(monkeypatch, 5)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, str(tmp_path / "a"), client=client)
    undo()
    out = str(tmp_path / "a" / "run")
    assert records.read_json(os.path.join(out, "run.json"))["status"] == "interrupted"
    assert len(csv_rows(out)) == 5
    assert not os.path.exists(os.path.join(out, ".lock"))
    run(cfg, str(tmp_path / "a"))  # resumed by the local runner
    assert_close_metrics(out, local)

    undo = interrupt_after(monkeypatch, 7)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, str(tmp_path / "b"))  # cut locally
    undo()
    out = str(tmp_path / "b" / "run")
    assert len(csv_rows(out)) == 7
    monkeypatch.setattr(cluster, "SCATTER_BYTES", 0)  # saved sums go by scatter
    run(cfg, str(tmp_path / "b"), client=client)  # resumed on the cluster
    assert_close_metrics(out, local)
    st = [s["status"] for s in records.read_json(os.path.join(out, "run.json"))["sessions"]]
    assert st == ["interrupted", "finished"]


def test_equal_time_checkpoints_on_dask(client, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    (tmp_path / "t.toml").write_text(
        textwrap.dedent("""
        scenes = ["cbox-spheres-ceiling"]
        resolution = 8
        repetitions = 2
        [checkpoints]
        time = [0.02, 0.2]
        [[methods]]
        algorithm = "pt"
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
        client=client,
        progress=False,
        analyse=False,
        log=lambda s: None,
    )
    rows = records.read_csv(os.path.join(out, "metrics.csv"))
    assert len(rows) == 2 * 2
    for r in (
        rows
    ):  # CPU seconds by default (one task thread per worker: the process's CPU time is the task's)
        assert r["stop"] == "time" and r["cpu_s"] >= r["checkpoint"] and r["iterations"] >= 1
    for rep in (0, 1):
        # the worker's process CPU clock also counts its Dask threads (heartbeats, transfers):
        # checkpoints 0.03 s apart once met at the same iteration (799 and 799), so these lie 0.18 s
        # apart
        a, b = [r["iterations"] for r in rows if r["repetition"] == rep]
        assert b > a


def test_cli_flags(tmp_path, cfg, capsys):
    assert main(["experiment", cfg, "--out", str(tmp_path / "o"), "--workers", "3"]) == 2
    assert "need --executor dask" in capsys.readouterr().err
    assert (
        main(
            [
                "experiment",
                cfg,
                "--out",
                str(tmp_path / "o"),
                "--executor",
                "dask",
                "--workers",
                "3",
                "--scheduler",
                "tcp://127.0.0.1:1",
            ]
        )
        == 2
    )
    assert "--workers" in capsys.readouterr().err
    assert (
        main(
            [
                "experiment",
                cfg,
                "--out",
                str(tmp_path / "o"),
                "--executor",
                "dask",
                "--workers",
                "0",
            ]
        )
        == 2
    )
    assert "--workers: expected a positive integer" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "o")  # refused before the run folder is made


def test_workers_run_the_numba_threads_connect_gives_them(client):
    from vmlab.distributed import worker_threads

    want = max(1, (os.cpu_count() or 1) // 2)
    assert client.gather(client.map(lambda i: worker_threads(), range(4), pure=False)) == [want] * 4


@pytest.mark.full
def test_cpu_time_on_a_worker_with_several_task_threads(tmp_path, monkeypatch):
    """Two task threads share one worker process, so its CPU time is no task's: cpu_s is left empty
    for iteration checkpoints and CPU-time checkpoints are refused with a message that says what to
    do."""
    from dask.distributed import Client, LocalCluster

    from vmlab.errors import VmlabError

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    body = textwrap.dedent("""
        scenes = ["cbox-spheres-ceiling"]
        resolution = 8
        repetitions = 2
        [checkpoints]
        {checkpoints}
        [[methods]]
        algorithm = "pt"
        [reference]
        iterations = 16
        chunks = 2
        [plots]
        enabled = false
        """)
    (tmp_path / "it.toml").write_text(body.format(checkpoints="iterations = [4, 8]"))
    (tmp_path / "t.toml").write_text(body.format(checkpoints="time = [0.02]"))
    with (
        LocalCluster(
            n_workers=1,
            threads_per_worker=2,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as lc,
        Client(lc) as c,
    ):
        out = run_experiment(
            str(tmp_path / "it.toml"),
            "it",
            renderer_factory=SyntheticRenderer,
            client=c,
            progress=False,
            analyse=False,
            log=lambda s: None,
        )
        rows = records.read_csv(os.path.join(out, "metrics.csv"))
        assert len(rows) == 4 and all(r["cpu_s"] in (None, "") and r["time_s"] > 0 for r in rows)
        with pytest.raises(VmlabError, match="one task thread each"):
            run_experiment(
                str(tmp_path / "t.toml"),
                "t",
                renderer_factory=SyntheticRenderer,
                client=c,
                progress=False,
                analyse=False,
                log=lambda s: None,
            )


SPPM = """
name = "sppm"
scenes = ["cbox-spheres-ceiling"]
resolution = 8
repetitions = 1
[checkpoints]
iterations = [2, 4, 8]
[[methods]]
algorithm = "sppm"
radius_factor = 0.05
[reference]
algorithm = "pt"
iterations = 16
chunks = 2
[plots]
enabled = false
"""


@pytest.mark.full
def test_sppm_resumes_exactly_on_either_executor(client, tmp_path, monkeypatch):
    """sppm's per-pixel radii and photon statistics are part of the committed state: runs cut after
    a checkpoint and resumed (locally, or as Dask tasks) equal the uninterrupted run; the warm-up
    renders on a twin, so it does not advance the state."""
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    p = tmp_path / "sppm.toml"
    p.write_text(textwrap.dedent(SPPM))
    cfg = str(p)
    whole = run(cfg, str(tmp_path / "whole"))
    st = records.read_json(
        os.path.join(whole, "state", "cbox-spheres-ceiling", "sppm", "rep000", "state.json")
    )
    assert sorted(st["accum"]["sequential"]) == ["iterations", "photons", "radius2", "tau"]

    def same(out):
        a, b = (
            records.read_csv(os.path.join(out, "metrics.csv")),
            records.read_csv(os.path.join(whole, "metrics.csv")),
        )
        assert [r["checkpoint"] for r in a] == [2, 4, 8]
        for x, y in zip(a, b):
            assert x["mse"] == pytest.approx(y["mse"], rel=1e-9, abs=0), x["checkpoint"]

    for first, then, where in ((None, client, "a"), (client, None, "b")):
        undo = interrupt_after(monkeypatch, 1)
        with pytest.raises(KeyboardInterrupt):
            run(cfg, str(tmp_path / where), **({"client": first} if first else {}))
        undo()
        out = run(cfg, str(tmp_path / where), **({"client": then} if then else {}))
        same(out)
