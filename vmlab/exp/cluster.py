"""`vmlab experiment --executor dask`: the experiment's runs and reference chunks as Dask tasks.

Each (scene, method, repetition) run is a chain of tasks, one per checkpoint still to do: task k
takes the run's state after checkpoint k-1 (its float64 running sum, iterations, render seconds)
and returns the state at checkpoint k. A task is pure: its result depends only on its arguments
(iteration i is a function of (seed, i)), so Dask may rerun it anywhere. The driver, the process
running `vmlab experiment`, commits each checkpoint as its task finishes, with the same code and the
same files as the local runner (vmlab/exp/renders.py), so a run folder resumes with either
executor.

The sums are formed as the local runner forms them: a fresh run adds one iteration's film at a
time (as Renderer.run does), a run resumed from a saved sum adds one `render_chunk` per checkpoint
(as the local runner does when a checkpoint takes under a second). Fresh runs therefore give
bit-identical metrics on both executors; tests/test_exp_dask.py checks it.

Reference chunks are tasks too (`reference_pool`); their means come from the same function as
local ones (reference.chunk_mean).

Workers keep one Renderer per (scene, settings) and make a shallow copy with the run's seed and an
empty film for each task: the scene's Embree structures are built once per worker process. (The
copies share the Accel, whose ray buffers are per thread, so several tasks may run at once; one
task per worker with numba's threads inside it, as vmlab.distributed.connect and
docs/distributed.md set up, is the efficient way.)
"""

import contextlib

import numpy as np

from ..distributed import close, connect, dashboard, worker_threads
from ..errors import VmlabError
from ..render import cached_renderer
from ..scene import load_scene
from ..settings import RenderSettings
from .clock import Clock
from .reference import chunk_mean, scene_digest
from .renderers import warm_up

EXECUTORS = ("local", "dask")

SCATTER_BYTES = (
    1 << 16
)  # a resumed run's saved sum larger than this goes to the cluster once, not in the task


def task_renderer(factory, scene, scene_id, settings, seed, warmup):
    """A renderer of `scene` with `settings` and `seed` and nothing accumulated yet.

    factory None: vmlab.render.cached_renderer, which builds the scene's structures once per
    (scene, settings) on this worker. Otherwise `factory(scene, seed=seed, **settings)` (a
    picklable class or function), built each time."""
    worker_threads()
    if factory is not None:
        r = factory(scene, seed=seed, **settings)
        if warmup:
            warm_up(r)
        return r
    return cached_renderer(
        RenderSettings(scene=scene, seed=int(seed), **settings), scene_key=scene_id, warmup=warmup
    )


def _shared_worker():
    """True on a Dask worker running more than one task thread: its process CPU time mixes tasks."""
    try:
        from distributed import get_worker  # tasks call this on a worker, where dask is loaded

        w = get_worker()
    except (ImportError, ValueError):  # not on a worker: this process is the render's
        return False
    return (
        int(getattr(getattr(w, "state", None), "nthreads", None) or getattr(w, "nthreads", 1)) > 1
    )


def checkpoint_task(
    factory, scene, scene_id, settings, seed, warmup, state, kind, target, basis="wall"
):
    """Dask task: the run's state at checkpoint `target` from its `state` at the previous one.

    state: dict(sum=(H, W, 3) float64 running sum (None: zeros), shape=(H, W, 3), iterations,
    elapsed, cpu, fresh, sequential: a sequential algorithm's state, Sppm.snapshot(), or None);
    elapsed and cpu are the render's wall and process CPU seconds (clock.py; cpu None
    where unknown). Time checkpoints count seconds on `basis`. Returns a new dict of the same form;
    the input is never modified (Dask may hand the same object to a retry)."""
    r = task_renderer(factory, scene, scene_id, settings, seed, warmup)
    if state.get("sequential") is not None:  # sppm: its per-pixel state at the previous checkpoint
        r.sequential_state.restore(state["sequential"])
    shape = tuple(state["shape"])
    if state["sum"] is None:  # a fresh run
        total = np.zeros((int(np.prod(shape)) // 3, 3))
    else:
        total = np.array(state["sum"], np.float64).reshape(-1, 3)  # a copy, laid out as film.sum
    n, fresh = int(state["iterations"]), bool(state["fresh"])
    cpu = state.get("cpu")
    if _shared_worker():
        if kind == "time" and basis == "cpu":
            raise VmlabError(
                "CPU-time checkpoints need Dask workers with one task thread each (this one runs "
                "several, whose CPU time the process shares): start them with --nthreads 1, or set "
                'time_basis = "wall"'
            )
        cpu = None
    clock = Clock(state["elapsed"], cpu)

    def add(first, count):
        with clock:
            film = r.render_chunk(first, count)
        np.add(total, np.asarray(film.sum, np.float64).reshape(-1, 3), out=total)

    if kind == "iterations":
        if fresh:
            for i in range(n + 1, int(target) + 1):  # one iteration at a time, as Renderer.run
                add(i, 1)
        elif n < target:
            add(n + 1, int(target) - n)
        n = max(n, int(target))
    elif clock.seconds(basis) is None:
        raise VmlabError(
            "this run was begun before its CPU time was recorded: it cannot stop at CPU-time "
            'checkpoints (use another --out, or time_basis = "wall")'
        )
    else:  # render seconds on `basis`, at least one iteration
        spent = clock.seconds(basis)
        if spent < target:
            if fresh:
                while True:
                    n += 1
                    add(n, 1)
                    if clock.seconds(basis) >= target:
                        break
            else:
                while clock.seconds(basis) < target:
                    spent = clock.seconds(basis)
                    rate = spent / n if n else 0.0
                    c = max(1, int(0.5 * (target - spent) / rate)) if rate > 0 else 1
                    add(n + 1, c)
                    n += c
    seq = getattr(r, "sequential_state", None)
    return dict(
        sum=total.reshape(shape),
        shape=shape,
        iterations=n,
        elapsed=clock.wall,
        cpu=clock.cpu,
        fresh=fresh,
        sequential=None if seq is None else seq.snapshot(),
    )


def reference_chunk_task(factory, scene, scene_id, settings, seed, first, size, shape):
    """Dask task: the mean of reference iterations first .. first + size - 1
    (reference.chunk_mean)."""
    r = task_renderer(factory, scene, scene_id, settings, seed, warmup=False)
    return chunk_mean(r, first, size, tuple(shape))


class Cluster:
    """The driver's side: scenes shipped once to the workers, tasks submitted, results in
    completion order."""

    def __init__(self, client, factory=None):
        self.client = client
        self.factory = factory  # None: vmlab.render.Renderer on the workers
        self._scenes = {}

    def n_workers(self):
        try:
            return len(self.client.scheduler_info().get("workers", {}))
        except Exception:
            return 0

    def scene(self, entry):
        """(what the workers build the renderer from, its cache id) for a config SceneEntry."""
        if entry.key not in self._scenes:
            if self.factory is None:
                # the loaded scene goes to the workers once: they need no copy of the scene files
                obj = self.client.scatter(load_scene(entry.spec), broadcast=True, hash=False)
            else:
                obj = entry.spec
            self._scenes[entry.key] = (
                obj,
                f"{entry.key}:{scene_digest(entry.path) if entry.path else entry.spec}",
            )
        return self._scenes[entry.key]

    @property
    def remote(self):
        """True when the workers are elsewhere (a client without a local cluster object): each
        worker's renderer checks its own memory."""
        return getattr(self.client, "cluster", None) is None

    def describe(self):
        """For run.json: the scheduler's address and the number of workers."""
        try:
            address = self.client.scheduler.address
        except Exception:
            address = None
        return dict(kind="dask", scheduler=address, workers=self.n_workers())

    def submit_run(
        self, entry, settings, seed, warmup, start, kind, targets, priority=0, basis="wall"
    ):
        """Futures of the run's checkpoints `targets` (in order), each depending on the one
        before."""
        obj, sid = self.scene(entry)
        prev = start
        if start["sum"] is not None and start["sum"].nbytes > SCATTER_BYTES:
            prev = dict(start, sum=self.client.scatter(start["sum"], hash=False))
        futures = []
        for v in targets:
            prev = self.client.submit(
                checkpoint_task,
                self.factory,
                obj,
                sid,
                settings,
                seed,
                warmup,
                prev,
                kind,
                v,
                basis,
                pure=False,
                priority=priority,
            )
            futures.append(prev)
        return futures

    def reference_pool(self, cfg):
        """A `pool` for reference.obtain: its chunks rendered as tasks on the cluster."""
        from dask.distributed import as_completed  # on first use: it takes a second to import

        r = cfg.reference
        w, h = cfg.resolution
        settings = dict(r.settings, algorithm=r.algorithm, resolution=tuple(cfg.resolution))

        def pool(entry, jobs):
            obj, sid = self.scene(entry)
            futures = {
                self.client.submit(
                    reference_chunk_task,
                    self.factory,
                    obj,
                    sid,
                    settings,
                    r.seed,
                    first,
                    size,
                    (h, w, 3),
                    pure=False,
                ): i
                for i, first, size in jobs
            }
            try:
                for f in as_completed(futures):
                    yield futures[f], f.result()
            finally:
                self.client.cancel(list(futures))

        return pool


def check_executor(executor):
    if executor not in EXECUTORS:
        raise VmlabError(
            f"--executor: unknown executor {executor!r}; allowed: {', '.join(EXECUTORS)}"
        )


@contextlib.contextmanager
def open_cluster(executor="local", client=None, scheduler=None, workers=2, factory=None, say=print):
    """The Cluster to render on, or None to render locally. executor (checked: check_executor)
    "dask": on `client` (a dask.distributed Client, kept open), else on one from
    vmlab.distributed.connect(scheduler, workers), closed at the end. A client given means
    "dask"."""
    if client is None and executor == "local":
        yield None
        return
    own = None
    if client is None:
        client = own = connect(scheduler, workers)
    try:
        link = dashboard(client)
        if link:
            say(f"dask dashboard: {link}")
        yield Cluster(client, factory)
    finally:
        if own is not None:
            close(own)
