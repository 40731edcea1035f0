"""Render time on a busy machine (vmlab/exp/clock.py): the CPU time of a render stays put when it
waits or shares its core with another process, while its wall time grows; the runner stops
equal-time checkpoints on the configured clock and computes efficiency from the same one.

No test asserts a time within tight bounds: they compare ratios, generously."""

import json
import os
import subprocess
import sys
import textwrap
import time

import pytest

from vmlab.exp import records
from vmlab.exp.clock import Clock
from vmlab.exp.pipeline import run_experiment
from vmlab.exp.synthetic import SyntheticRenderer


def burn(seconds):
    """Spin until this thread has used `seconds` of CPU: a fixed amount of work, however long it
    waits."""
    t0 = time.thread_time()
    x = 0
    while time.thread_time() - t0 < seconds:
        x += 1
    return x


def test_sleeping_adds_wall_time_but_no_cpu_time():
    clock = Clock()
    with clock:
        burn(0.05)
        time.sleep(0.3)
    assert clock.wall >= 0.3
    assert clock.cpu >= 0.04
    assert clock.cpu < 0.5 * clock.wall  # the sleep is not the render's work


def test_clock_adds_up_blocks_and_keeps_unknown_cpu_unknown():
    clock = Clock(wall=2.0, cpu=1.0)
    with clock:
        burn(0.02)
    with clock:
        burn(0.02)
    assert clock.wall > 2.03 and clock.cpu > 1.03
    assert clock.seconds("wall") == clock.wall and clock.seconds("cpu") == clock.cpu
    old = Clock(wall=2.0, cpu=None)  # a run begun before CPU time was recorded
    with old:
        burn(0.01)
    assert old.cpu is None and old.seconds("cpu") is None and old.wall > 2.0


def _pin(cpus):
    """Every thread of this process (a render's pool threads too; affinity is per thread) onto
    `cpus`."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except OSError:  # a thread that has just ended
            pass


@pytest.fixture
def one_core():
    """This process pinned to one core (restored afterwards), and a way to start a busy process on
    it."""
    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        pytest.skip("needs os.sched_setaffinity and /proc (Linux)")
    before = os.sched_getaffinity(0)
    core = min(before)
    _pin({core})
    procs = []

    def competitor():
        p = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import os, time\n"
                f"os.sched_setaffinity(0, {{{core}}})\n"
                "t = time.time()\nwhile time.time() - t < 60: pass\n",
            ]
        )
        procs.append(p)
        time.sleep(0.2)  # let it start spinning
        return p

    try:
        yield competitor
    finally:
        for p in procs:
            p.kill()
            p.wait()
        _pin(before)


def _measured(work):
    clock = Clock()
    with clock:
        work()
    return clock


@pytest.mark.full
def test_a_competing_process_on_the_core_grows_wall_time_not_cpu_time(one_core):
    work = lambda: burn(0.4)  # noqa: E731
    alone = _measured(work)
    if (
        alone.wall / alone.cpu > 1.25
    ):  # another process already shares the core: no "alone" to compare with
        pytest.skip(
            "the core is busy before the competitor starts "
            f"(wall / cpu {alone.wall / alone.cpu:.2f})"
        )
    one_core()
    shared = _measured(work)
    # sharing the core with a busy process at the same priority about halves the render's share of
    # it
    assert shared.wall / shared.cpu > 1.4
    assert shared.wall / shared.cpu > alone.wall / alone.cpu
    assert 0.6 < shared.cpu / alone.cpu < 1.6


@pytest.mark.full
def test_a_real_render_keeps_its_cpu_time_beside_a_competitor(one_core):
    """The renderer's own threads (vmlab.parallel's pool) are threads of this process: its CPU time
    counts them, and a competing process does not change it much."""
    from vmlab.render import Renderer

    def render():
        Renderer(scene="cbox-spheres-ceiling", algorithm="pt", resolution=(16, 16), seed=3).run(
            iterations=40
        )

    render()  # compiled or loaded from numba's cache, outside the timing
    alone = _measured(render)
    one_core()
    shared = _measured(render)
    assert shared.wall / shared.cpu > 1.3
    assert 0.5 < shared.cpu / alone.cpu < 2.0


class BusyRenderer(SyntheticRenderer):
    """The synthetic renderer doing a fixed 1 ms of CPU work per iteration and then waiting 2 ms
    (a render descheduled two thirds of the time)."""

    def _iteration(self, i):
        burn(0.001)
        time.sleep(0.002)
        return super()._iteration(i)


CONFIG = """
scenes = ["cbox-spheres-ceiling"]
resolution = 8
repetitions = 2
time_basis = "{basis}"
[checkpoints]
time = [0.03, 0.06]
[[methods]]
algorithm = "pt"
[reference]
iterations = 16
chunks = 2
[plots]
enabled = false
"""


def _run(tmp_path, basis):
    (tmp_path / f"{basis}.toml").write_text(textwrap.dedent(CONFIG.format(basis=basis)))
    out = run_experiment(
        str(tmp_path / f"{basis}.toml"),
        f"run-{basis}",
        renderer_factory=BusyRenderer,
        progress=False,
        log=lambda s: None,
    )
    return out, records.read_csv(os.path.join(out, "metrics.csv"))


def test_equal_time_checkpoints_on_cpu_time_and_wall_time(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    out, cpu_rows = _run(tmp_path, "cpu")
    _, wall_rows = _run(tmp_path, "wall")
    for r in cpu_rows:
        assert r["stop"] == "time" and r["cpu_s"] >= r["checkpoint"]
        assert r["time_s"] > 1.5 * r["cpu_s"]  # the waits are wall time, not CPU time
        assert r["efficiency"] == pytest.approx(1.0 / (r["mse"] * r["cpu_s"]), rel=1e-12)
    for r in wall_rows:
        assert r["time_s"] >= r["checkpoint"] and r["cpu_s"] < r["time_s"]
        assert r["efficiency"] == pytest.approx(1.0 / (r["mse"] * r["time_s"]), rel=1e-12)
    # the same number of seconds buys about three times the iterations on the CPU clock
    n_cpu = sum(r["iterations"] for r in cpu_rows if r["checkpoint"] == 0.06)
    n_wall = sum(r["iterations"] for r in wall_rows if r["checkpoint"] == 0.06)
    assert n_cpu > 1.5 * n_wall
    fits = json.load(open(os.path.join(out, "fits.json")))
    assert {f["time_basis"] for f in fits} == {"cpu"}
    summary = open(os.path.join(out, "summary.md")).read()
    assert "Time basis: **CPU time**" in summary and "seconds of render CPU time" in summary


def test_changing_the_time_basis_of_a_time_run_is_refused(tmp_path, monkeypatch):
    from vmlab.errors import VmlabError

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    out, _ = _run(tmp_path, "cpu")
    (tmp_path / "other.toml").write_text(textwrap.dedent(CONFIG.format(basis="wall")))
    with pytest.raises(VmlabError, match="time_basis"):
        run_experiment(
            str(tmp_path / "other.toml"),
            out,
            renderer_factory=BusyRenderer,
            progress=False,
            log=lambda s: None,
        )
