"""Dask executor: a 2-worker LocalCluster renders the local image; a dead worker changes nothing."""

import os
import time

import numpy as np
import pytest

distributed = pytest.importorskip("dask.distributed")

from vmlab.distributed import close, connect, render_distributed, settings_of  # noqa: E402
from vmlab.errors import VmlabError  # noqa: E402
from vmlab.render import Renderer  # noqa: E402


@pytest.fixture(scope="module")
def client():
    c = connect(workers=2)
    yield c
    close(c)


@pytest.mark.full
@pytest.mark.parametrize("algorithm", ["pt", "vcm"])
def test_two_workers_equal_the_local_render(client, algorithm):
    local = Renderer(
        "cbox-spheres-ceiling", algorithm=algorithm, resolution=16, seed=11, technique_layers=3
    )
    local.run(iterations=6)
    film = render_distributed(client, settings_of(local), 1, 6, chunk=2)
    assert film.iterations == 6
    # same iterations, same per-chunk sums, merged in order: equal up to reassociation
    assert np.allclose(film.sum, local.film.sum, rtol=1e-12, atol=1e-15)
    assert np.allclose(film.layers, local.film.layers, rtol=1e-12, atol=1e-15)
    exact = render_distributed(client, settings_of(local), 1, 6, chunk=1)
    assert np.array_equal(exact.sum, local.film.sum)  # one iteration per chunk: bit-identical


@pytest.mark.full
def test_killing_a_worker_leaves_the_image_unchanged(client):
    local = Renderer("cbox-spheres-ceiling", algorithm="pt", resolution=32, seed=5)
    local.run(iterations=30)
    victim = sorted(client.scheduler_info()["workers"])[0]
    killed = []

    def kill_after_first_chunk(done, total):
        if not killed:  # mid-render: total - done chunks are still to come
            killed.append(total - done)
            try:
                client.run(lambda: __import__("os")._exit(1), workers=[victim], on_error="ignore")
            except Exception:
                pass  # the worker dies before it can answer

    film = render_distributed(
        client, settings_of(local), 1, 30, chunk=1, on_chunk=kill_after_first_chunk
    )
    assert killed and killed[0] > 0
    assert (
        victim not in client.scheduler_info()["workers"]
    )  # it really died (the nanny starts a new one)
    assert film.iterations == 30
    assert np.array_equal(film.sum, local.film.sum)


def test_unreachable_scheduler_fails_clearly_within_the_timeout():
    t = time.perf_counter()
    with pytest.raises(VmlabError, match="--scheduler: cannot reach tcp://127.0.0.1:1 within 2 s"):
        connect("tcp://127.0.0.1:1", timeout=2)
    assert time.perf_counter() - t < 20


@pytest.mark.full
def test_worker_threads_survive_a_compile_after_the_environment_changed():
    """A Nanny sets NUMBA_NUM_THREADS only after numba was imported with the machine's count; the
    first compile in a task (a cold cache) must not then fail on numba's launched-pool check."""
    import subprocess
    import sys

    code = (
        "import os, numba\n"
        "os.environ['NUMBA_NUM_THREADS'] = '1'\n"
        "from vmlab.distributed import worker_threads\n"
        "assert worker_threads() == 1\n"
        "numba.njit(lambda x: x + 1)(1)\n"  # a compile: numba re-reads its environment
        "print('ok')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_NUM_THREADS"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
