"""Resume: re-running the same experiment keeps finished checkpoints and never recomputes them,
after a Ctrl-C (KeyboardInterrupt inside the renderer) or a kill -9 of the process."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from synthetic_runs import clean, run_synthetic, write_config  # noqa: F401 (clean: autouse fixture)

from vmlab.errors import VmlabError
from vmlab.exp import records, synthetic
from vmlab.exp.synthetic import SyntheticRenderer

CONFIG = """
name = "resume"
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
[masks.corner]
rect = [0, 0, 4, 4]
"""


def config(tmp_path, text=CONFIG, name="exp.toml"):
    return write_config(tmp_path, text, name)


def run(cfg, out, log=None, **kw):
    return run_synthetic(cfg, out, log, **kw)


def metrics(out):
    rows = records.read_csv(os.path.join(out, "metrics.csv"))
    return {(r["scene"], r["method"], r["repetition"], r["checkpoint"]): r for r in rows}


def assert_same_metrics(a, b):
    assert a.keys() == b.keys()
    for k in a:
        for col in ("iterations", "mse", "relmse", "rmse", "mse_corner"):
            assert a[k][col] == pytest.approx(b[k][col], rel=1e-12, abs=0), (k, col)


def test_interrupt_then_resume_recomputes_nothing(tmp_path):
    cfg = config(tmp_path)
    run(cfg, "whole")  # the uninterrupted run, for comparison
    synthetic.CALLS.clear()

    SyntheticRenderer.fail_at = (2, 12)  # repetition 1 of pt, between N=8 and N=16
    with pytest.raises(KeyboardInterrupt):
        run(cfg, "cut")
    assert records.read_json("cut/run.json")["status"] == "interrupted"
    st = records.read_json("cut/state/cbox-spheres-ceiling/pt/rep001/state.json")
    assert st["done"] == [4, 8] and st["accum"]["iterations"] == 8
    rows = metrics("cut")
    assert len(rows) == 4 + 4 + 2  # repetition-major: pt and ppm rep 0 finished, pt rep 1 up to N=8
    assert not any(c[0] == "vcm" for c in synthetic.CALLS)  # the reference came from the cache

    synthetic.CALLS.clear()
    SyntheticRenderer.fail_at = None
    run(cfg, "cut")
    calls = synthetic.CALLS
    assert not any(c[1] == 1 for c in calls)  # pt and ppm rep 0: nothing rendered again
    pt1 = [c for c in calls if c[0] == "pt" and c[1] == 2]
    assert pt1[0][2] == 9  # continues after iteration 8
    rendered = sorted(i for c in pt1 for i in range(c[2], c[2] + c[3]))
    assert rendered == list(range(9, 33))  # each iteration exactly once
    run_json = records.read_json("cut/run.json")
    assert run_json["status"] == "finished" and len(run_json["sessions"]) == 2
    assert [s["status"] for s in run_json["sessions"]] == ["interrupted", "finished"]
    assert_same_metrics(metrics("cut"), metrics("whole"))

    synthetic.CALLS.clear()
    run(cfg, "cut")  # finished: renders nothing
    assert synthetic.CALLS == []


KILL_SCRIPT = """
import sys
from vmlab.exp import run_experiment
from vmlab.exp.synthetic import SyntheticRenderer
SyntheticRenderer.delay = 0.01
run_experiment(
    sys.argv[1], sys.argv[2], renderer_factory=SyntheticRenderer, progress=False, analyse=False
)
"""


@pytest.mark.full
def test_kill_9_loses_at_most_the_checkpoint_in_progress(tmp_path):
    cfg = config(tmp_path)
    run(cfg, "whole")  # also renders the reference into the cache
    script = tmp_path / "victim.py"
    script.write_text(KILL_SCRIPT)
    env = dict(os.environ, VMLAB_NO_GIT="1")
    proc = subprocess.Popen(
        [sys.executable, str(script), cfg, "killed"], env=env, cwd=str(tmp_path)
    )
    state = tmp_path / "killed/state/cbox-spheres-ceiling/pt/rep001/state.json"
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if state.exists() and json.loads(state.read_text())["done"]:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the run finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (
        records.read_json(str(tmp_path / "killed/run.json"))["status"] == "running"
    )  # no chance to say more
    assert (tmp_path / "killed/.lock").exists()  # a stale lock is left

    done = {}
    for rep in range(3):
        p = tmp_path / f"killed/state/cbox-spheres-ceiling/pt/rep{rep:03d}/state.json"
        if p.exists():
            st = json.loads(p.read_text())
            done[rep] = st["accum"]["iterations"]
            assert st["done"] == [4, 8, 16, 32][: len(st["done"])]
    synthetic.CALLS.clear()
    run(cfg, "killed")  # takes over the stale lock and resumes
    for rep, n in done.items():
        seed = 1 + rep
        calls = [c for c in synthetic.CALLS if c[0] == "pt" and c[1] == seed]
        if n == 32:
            assert calls == []
        else:
            assert calls[0][2] == n + 1
    assert_same_metrics(metrics("killed"), metrics("whole"))
    assert not (tmp_path / "killed/.lock").exists()


def test_changed_render_settings_are_refused(tmp_path):
    run(config(tmp_path), "out")
    synthetic.CALLS.clear()
    cfg2 = config(
        tmp_path,
        CONFIG.replace("alpha = 0.5", "alpha = 0.6").replace("iterations = 64", "iterations = 128"),
        "exp2.toml",
    )
    with pytest.raises(VmlabError) as e:
        run(cfg2, "out")
    msg = str(e.value)
    assert "ppm" in msg and "settings.alpha: 0.5 -> 0.6" in msg and "another --out" in msg
    assert synthetic.CALLS == []  # refused before rendering the new reference


def test_more_checkpoints_continue_from_the_last(tmp_path):
    run(config(tmp_path), "out")
    synthetic.CALLS.clear()
    cfg2 = config(tmp_path, CONFIG.replace("[4, 8, 16, 32]", "[4, 8, 16, 32, 64]"), "exp2.toml")
    run(cfg2, "out")
    firsts = {(c[0], c[1]): c[2] for c in reversed(synthetic.CALLS)}
    assert set(firsts.values()) == {33}
    assert len(metrics("out")) == 2 * 3 * 5
    cfg3 = config(tmp_path, CONFIG.replace("[4, 8, 16, 32]", "[2, 4, 8, 16, 32, 64]"), "exp3.toml")
    with pytest.raises(VmlabError, match="checkpoints: .* cannot go back to N=2"):
        run(cfg3, "out")


def test_more_repetitions_and_methods_only_render_the_new_runs(tmp_path):
    run(config(tmp_path), "out")
    synthetic.CALLS.clear()
    cfg2 = config(
        tmp_path,
        CONFIG.replace("repetitions = 3", "repetitions = 4") + '[[methods]]\nalgorithm = "bpt"\n',
        "exp2.toml",
    )
    run(cfg2, "out")
    runs = {(c[0], c[1]) for c in synthetic.CALLS}
    assert runs == {("pt", 4), ("ppm", 4), ("bpt", 1), ("bpt", 2), ("bpt", 3), ("bpt", 4)}


def test_new_mask_recomputes_metrics_from_stored_images(tmp_path):
    run(config(tmp_path), "out")
    synthetic.CALLS.clear()
    cfg2 = config(tmp_path, CONFIG + "[masks.edge]\nrect = [6, 0, 8, 8]\n", "exp2.toml")
    run(cfg2, "out")
    assert synthetic.CALLS == []
    rows = metrics("out")
    ref = np.asarray(
        __import__("vmlab.film", fromlist=["read_exr"]).read_exr(
            "out/references/cbox-spheres-ceiling.exr"
        )[0]
    )
    img = np.load("out/state/cbox-spheres-ceiling/ppm/rep002/img-N000016.npy")
    r = rows[("cbox-spheres-ceiling", "ppm", 2, 16)]
    assert r["mse_edge"] == pytest.approx(
        np.mean((img[:, 6:8].astype(float) - ref[:, 6:8]) ** 2), rel=1e-9
    )
    assert r["mse"] == pytest.approx(np.mean((img.astype(float) - ref) ** 2), rel=1e-9)


def test_run_folder_in_use_is_refused(tmp_path):
    os.makedirs("busy")
    with open("busy/.lock", "w") as f:
        json.dump(dict(pid=os.getpid(), host=__import__("socket").gethostname(), since="now"), f)
    with pytest.raises(VmlabError, match="in use by process"):
        run(config(tmp_path), "busy")
