"""Dask executor: iterations split into chunks, rendered on any number of workers, merged in order.

Iteration i depends only on (seed, i), so a chunk is a pure task: a worker that dies has
its chunks rerun elsewhere with the same result. Chunk films are merged in chunk order,
so the image does not depend on which worker finished first; it equals the local render
up to floating-point reassociation of the sums (relative 1e-15; bit-identical with
`chunk=1`, where both add the same per-iteration sums in the same order).

Each worker process builds a scene's Renderer (and its Embree structures) once and keeps
it for later chunks (render.cached_renderer); kernels load from the on-disk numba cache
(see _numba_cache.py), so a new worker does not recompile what another process already compiled.
"""

import os
import time

from .engine import sequential
from .errors import VmlabError
from .film import Film
from .validate import positive_int, scheduler_address


def worker_threads():
    """Numba threads for this task: NUMBA_NUM_THREADS as connect() gives it to the worker.

    A Nanny sets a worker's `env` only after the spawned process has imported its parent's main
    module, and with it vmlab and numba, so numba starts with the machine's core count; every
    worker of a LocalCluster would run that many threads. numba.set_num_threads masks the extra
    ones (per calling thread, hence per task). numba re-reads its environment whenever it compiles
    and refuses a thread count other than the pool it launched, so the configuration is reloaded
    first: the pool is launched with the worker's own count (else a cold cache fails the first
    compile in a task: "Cannot set NUMBA_NUM_THREADS ... once the threads have been launched").
    Returns the count in effect."""
    import numba

    from ._numba_internals import reload_config, threads_launched

    if not threads_launched():
        reload_config()
    want = os.environ.get("NUMBA_NUM_THREADS")
    if want and want.isdigit() and int(want) >= 1:
        numba.set_num_threads(min(int(want), numba.config.NUMBA_NUM_THREADS))
    return numba.get_num_threads()


def render_chunk_task(settings, first, count):
    """Dask task: the Film arrays (sums, layer sums, their second moments, iterations) of iterations
    first .. first + count - 1 of a RenderSettings."""
    from .render import cached_renderer

    worker_threads()
    film = cached_renderer(settings).render_chunk(first, count)
    return film.sum, film.layers, film.sum2, film.layers2, film.iterations


MAX_LOCAL_WORKERS = 256  # --workers: a LocalCluster of a million processes would never start


def connect(scheduler=None, workers=2, timeout=10.0):
    """A dask.distributed Client: to `scheduler` (tcp://host:port), or to a new LocalCluster on
    127.0.0.1."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise VmlabError(
            "--executor dask: dask.distributed is not installed; pip install -e '.[dask]'"
        ) from None
    if scheduler:
        scheduler_address(scheduler)  # a malformed address is refused here, not deep inside dask
        try:
            return Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as e:
            raise VmlabError(
                f"--scheduler: cannot reach {scheduler} within {timeout:g} s ({e})"
            ) from None
    if not 1 <= workers <= MAX_LOCAL_WORKERS:  # each one a process started on this machine
        raise VmlabError(
            f"--workers: expected a positive integer (at most {MAX_LOCAL_WORKERS}), got {workers}"
        )
    threads = max(1, (os.cpu_count() or 1) // workers)
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        env={"NUMBA_NUM_THREADS": str(threads)},
    )
    return Client(cluster)


def close(client):
    """Close the client and, if connect() started one, its LocalCluster (workers first, quietly)."""
    import logging

    cluster = getattr(client, "cluster", None)
    logging.getLogger("distributed").setLevel(
        logging.CRITICAL
    )  # workers' farewell heartbeats are noise
    if cluster is not None:
        cluster.close()
    client.close()


def dashboard(client):
    try:
        return client.dashboard_link
    except Exception:
        return None


def render_distributed(client, settings, first, count, chunk=None, progress=False, on_chunk=None):
    """Film of iterations first .. first + count - 1 rendered as chunks on the client's workers.

    on_chunk(done, total) is called as chunks complete (in completion order)."""
    from dask.distributed import as_completed

    from .render import Renderer

    positive_int(chunk, "--chunk")
    if sequential(settings):
        what, why = settings.algorithm, "each depends on the ones before"
        if getattr(settings, "schedule_keeps_state", False):
            what += f" with --schedule {settings.schedule}"
            why = "its radius schedule keeps a state from one iteration to the next"
        elif settings.radius_mode == "sppm":
            what += " with --radius-mode sppm"
        raise VmlabError(
            f"--executor dask: {what} renders its iterations in order ({why}), so they cannot "
            "run as chunks on several workers; use --executor local"
        )
    if chunk is None:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        chunk = max(1, count // (4 * n_workers))
    probe = Renderer(settings)  # loads the scene here, with a clear error, before any task runs
    starts = list(range(first, first + count, chunk))
    futures = [
        client.submit(render_chunk_task, settings, s, min(chunk, first + count - s), pure=False)
        for s in starts
    ]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(futures), unit="chunk", desc="dask", leave=False)
    for done, _ in enumerate(as_completed(futures), 1):
        if bar is not None:
            bar.update(1)
        if on_chunk is not None:
            on_chunk(done, len(futures))
    if bar is not None:
        bar.close()
    film = Film(probe.width, probe.height, probe.layer_names)
    for f in futures:  # merge in chunk order: independent of completion order
        part = Film(probe.width, probe.height, probe.layer_names)
        part.sum, part.layers, part.sum2, part.layers2, part.iterations = f.result()
        film.merge(part)
    return film


def settings_of(renderer):
    """The RenderSettings that rebuild a renderer on a worker: the scene as its file's path where
    there is one (workers need the same path), else the loaded Scene."""
    s = renderer.scene
    return renderer.settings.replace(
        scene=s.source if s.source and os.path.isfile(str(s.source)) else s
    )


def run_on_dask(renderer, client, iterations, chunk=None, progress=False):
    """Render `iterations` more iterations of `renderer` on the cluster and add them to its film."""
    t = time.perf_counter()
    film = render_distributed(
        client, settings_of(renderer), renderer.iterations + 1, iterations, chunk, progress
    )
    renderer.add(film)
    renderer.elapsed += time.perf_counter() - t
    return renderer
