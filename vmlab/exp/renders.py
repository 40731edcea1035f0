"""The renders step: every (scene, method, repetition) run to every checkpoint, resumably, here or
on a Dask cluster. It owns

    RUN/state/SCENE/METHOD/repNNN/    each run's state (states.py: state.json, the commit point)
    RUN/images/SCENE/METHOD/TAG.exr   repetition 0 at every checkpoint

and measures each checkpoint with the metrics step as it commits it (measure.py), so metrics.csv is
current after every checkpoint.

Resume: each checkpoint writes its images and its running sum, then state.json, each by an atomic
rename; state.json names the sum file it goes with. A rerun keeps every finished checkpoint and
continues from the saved sum with `render_chunk` (iterations are pure functions of (seed, i)), so
an interrupt loses at most the checkpoint in progress and nothing is rendered twice.

Executors: locally the runs go one after another in this process; on a cluster (cluster.py) every
checkpoint still to do is a Dask task and this process commits the results with the same code, so
the run folder is the same (timing columns aside) and either executor resumes the other's.
"""

import json
import sys
import time

import numpy as np

from ..errors import VmlabError
from ..film import write_exr
from . import states
from .clock import Clock
from .renderers import snapshot, warm_up
from .rundir import checkpoint_image, ckpt_tag, state_dir


class Renders:
    """The renders of a run folder. Made before the session begins: every saved state is read and
    checked then, so a damaged one leaves run.json as it was."""

    def __init__(self, run, factory, cluster=None):
        cfg = run.cfg
        self.run, self.factory, self.cluster = run, factory, cluster
        # repetition-major order: an experiment stopped early has every (scene, method) with fewer
        # repetitions, which the fits can use, rather than some methods with none
        self.runs = [
            (s, m, r) for r in range(cfg.repetitions) for s in cfg.scenes for m in cfg.methods
        ]
        self.saved = states.read_all(run.out, cfg)
        self.states = {}  # of every run, once render() has begun
        self.metrics = self.bar = self.unit = None
        self.done = self.total = 0

    def refuse_changes(self):
        """A saved run rendered with other settings, or past a checkpoint the config now asks for,
        is refused: before any time is spent on references."""
        for s, m, r in self.runs:
            st = self.saved.get((s.key, m.name, r))
            if st is not None:
                states.refuse_changes(self.run.cfg, self.run.out, s, m, r, st)

    def render(self, metrics):
        """Render every checkpoint still to do, committing each as it finishes."""
        cfg = self.run.cfg
        for s, m, r in self.runs:
            st = self.saved.get((s.key, m.name, r)) or states.new_state(cfg, s, m, r)
            self.states[(s.key, m.name, r)] = metrics.measured(st, s, m, r)
        self.metrics = metrics
        self.done = sum(len(st["done"]) for st in self.states.values())
        self.total = sum(len(m.checkpoints.values) for _, m, _ in self.runs)
        self.bar, self.unit = self._progress_bar()
        metrics.write(self.states)
        try:
            if self.cluster is not None:
                self._on_cluster()
            else:
                self._locally()
        finally:
            self.bar.close()
            self.run.note_progress(self.done, self.total)

    def _todo(self, s, m, r):
        st = self.states[(s.key, m.name, r)]
        return [v for v in m.checkpoints.values if v not in st["done"]]

    def _progress_bar(self):
        """One bar over every run, in iterations or seconds when every method counts the same, else
        in checkpoints."""
        cfg = self.run.cfg
        kinds = {m.checkpoints.kind for m in cfg.methods}
        unit = ("it" if kinds == {"iterations"} else "s") if len(kinds) == 1 else "checkpoint"
        total = initial = 0.0
        for s, m, r in self.runs:
            st = self.states[(s.key, m.name, r)]
            last = m.checkpoints.values[-1]
            if unit == "checkpoint":
                total += len(m.checkpoints.values)
                initial += len(set(st["done"]) & set(m.checkpoints.values))
            else:
                total += last
                done = (
                    st["accum"]["iterations"]
                    if unit == "it"
                    else _seconds(st["accum"], cfg.time_basis)
                )
                initial += min(last, done)
        bar = _Progress(self.run.progress, total=total, initial=initial, unit=unit, desc=cfg.name)
        return bar, unit

    def _commit(self, s, m, r, ck):
        """Commit states.Checkpoint `ck` of a run: measured (the row goes into state.json),
        repetition 0's image in images/, the state files (states.commit), then metrics.csv."""
        cfg, out = self.run.cfg, self.run.out
        row = self.metrics.row(s, m, r, ck)
        if r == 0:
            write_exr(
                checkpoint_image(out, s.key, m.name, m.checkpoints.kind, ck.value),
                ck.image,
                metadata=dict(
                    scene=s.key,
                    method=m.name,
                    repetition=r,
                    seed=cfg.seed + r,
                    checkpoint=ck.value,
                    iterations=ck.iterations,
                    time_s=f"{ck.elapsed:.6g}",
                    cpu_s="" if ck.cpu is None else f"{ck.cpu:.6g}",
                    settings=json.dumps(m.render_kwargs(), sort_keys=True),
                ),
            )
        sd = state_dir(out, s.key, m.name, r)
        states.commit(
            sd, self.states[(s.key, m.name, r)], ckpt_tag(m.checkpoints.kind, ck.value), row, ck
        )
        self.done += 1
        self.run.note_progress(self.done, self.total)
        self.metrics.committed(self.states, s, m, row, self.bar.write)

    def _locally(self):
        """The runs one after another in this process, each from its saved state to its last
        checkpoint."""
        cfg, out, bar, unit = self.run.cfg, self.run.out, self.bar, self.unit
        w, h = cfg.resolution
        shape = (h, w, 3)
        for s, m, r in self.runs:
            todo = self._todo(s, m, r)
            if not todo:
                continue
            st = self.states[(s.key, m.name, r)]
            sd = state_dir(out, s.key, m.name, r)
            bar.note(f"{s.key} {m.name} rep {r}")
            renderer = self.factory(
                s.spec,
                algorithm=m.algorithm,
                resolution=cfg.resolution,
                seed=cfg.seed + r,
                **{k: v for k, v in m.render_kwargs().items() if k != "algorithm"},
            )
            if cfg.warmup:
                warm_up(renderer)
            acc = _Accumulator.resume(sd, st, renderer, shape)
            for v in todo:
                if m.checkpoints.kind == "iterations":
                    acc.to_iterations(v, lambda n: bar.update(n if unit == "it" else 0))
                else:
                    acc.to_time(v, lambda dt: bar.update(dt if unit == "s" else 0), cfg.time_basis)
                if unit == "checkpoint":
                    bar.update(1)
                image, running_sum = acc.image().astype(np.float32), acc.running_sum()
                ck = states.Checkpoint(
                    v, image, running_sum, acc.iterations, acc.elapsed, acc.cpu, snapshot(renderer)
                )
                self._commit(s, m, r, ck)
            del renderer

    def _on_cluster(self):
        """Every checkpoint still to do as a Dask task (a chain per run); commits in each run's
        order."""
        from dask.distributed import as_completed  # on first use: it takes a second to import

        cfg, out, cluster, bar, unit = self.run.cfg, self.run.out, self.cluster, self.bar, self.unit
        w, h = cfg.resolution
        shape = (h, w, 3)
        pending = {}  # future -> (run index, position in its chain)
        chains = {}  # run index -> [run, checkpoints, state after the last commit, next position]
        for idx, (s, m, r) in enumerate(self.runs):
            todo = self._todo(s, m, r)
            if not todo:
                continue
            st = self.states[(s.key, m.name, r)]
            sd = state_dir(out, s.key, m.name, r)
            total = states.saved_sum(sd, st, shape)
            if total is not None:  # continue from the saved sum, as _Accumulator.resume
                a = st["accum"]
                start = dict(
                    sequential=states.saved_sequential(sd, st),
                    sum=total,
                    shape=shape,
                    iterations=a["iterations"],
                    elapsed=a["elapsed"],
                    cpu=a.get("cpu"),
                    fresh=False,
                )
            else:
                start = dict(sum=None, shape=shape, iterations=0, elapsed=0.0, cpu=0.0, fresh=True)
            settings = dict(m.render_kwargs(), resolution=tuple(cfg.resolution))
            # earlier runs first, and a run's next checkpoint before later runs: an interrupted
            # sweep keeps whole runs in the local runner's repetition-major order
            futures = cluster.submit_run(
                s,
                settings,
                cfg.seed + r,
                cfg.warmup,
                start,
                m.checkpoints.kind,
                todo,
                priority=-idx,
                basis=cfg.time_basis,
            )
            chains[idx] = [(s, m, r), todo, start, 0]
            for pos, f in enumerate(futures):
                pending[f] = (idx, pos)
        n_tasks, n_finished = len(pending), 0
        if not n_tasks:
            return
        workers = [cluster.n_workers(), time.monotonic()]

        def note():
            if time.monotonic() - workers[1] > 5.0:  # a scheduler call: not on every task
                workers[:] = [cluster.n_workers(), time.monotonic()]
            bar.note(f"{n_finished}/{n_tasks} tasks, {workers[0]} dask workers")

        note()
        arrived = {}
        try:
            for f in as_completed(list(pending)):
                idx, pos = pending[f]
                arrived[(idx, pos)] = f
                chain = chains[idx]
                while (idx, chain[3]) in arrived:  # commit in checkpoint order
                    g = arrived.pop((idx, chain[3]))
                    res = g.result()  # a task's error is raised here
                    del pending[g]
                    (s, m, r), todo, before = chain[0], chain[1], chain[2]
                    v = todo[chain[3]]
                    if unit == "it":
                        bar.update(res["iterations"] - before["iterations"])
                    elif unit == "s":
                        basis = cfg.time_basis
                        bar.update(_seconds(res, basis) - _seconds(before, basis))
                    else:
                        bar.update(1)
                    total, n = res["sum"], res["iterations"]
                    image = total / max(n, 1)  # as _Accumulator.image and .running_sum
                    running_sum = image * n if res["fresh"] else total
                    ck = states.Checkpoint(
                        v,
                        image.astype(np.float32),
                        running_sum,
                        n,
                        res["elapsed"],
                        res.get("cpu"),
                        res.get("sequential"),
                    )
                    self._commit(s, m, r, ck)
                    chain[2] = dict(iterations=n, elapsed=res["elapsed"], cpu=res.get("cpu"))
                    chain[3] += 1
                    n_finished += 1
                    note()
        finally:
            if pending:
                cluster.client.cancel(list(pending))


def _seconds(accum, basis):
    """A run state's render seconds on `basis` (0 where its CPU time was not recorded)."""
    return (accum.get("cpu") or 0.0) if basis == "cpu" else accum["elapsed"]


class _Progress:
    """One tqdm bar over the runs, weighted by iterations (or seconds for equal-time runs)."""

    def __init__(self, enabled, total, initial, unit, desc):
        self.bar = None
        if enabled:
            from tqdm import tqdm  # only when there is a bar to show: it adds to every start-up

            self.bar = tqdm(
                total=total,
                initial=initial,
                unit=unit,
                desc=desc,
                dynamic_ncols=True,
                smoothing=0.05,
                file=sys.stderr,
            )

    def update(self, n):
        if self.bar:
            self.bar.update(n)

    def note(self, text):
        if self.bar:
            self.bar.set_postfix_str(text, refresh=False)

    def write(self, text):
        if self.bar:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)

    def close(self):
        if self.bar:
            self.bar.close()


class _Accumulator:
    """The running mean of one run. Fresh runs call renderer.run(); resumed runs continue from the
    saved running sum with renderer.render_chunk(first, count). `clock` adds up the renderer's
    calls on the wall clock and in process CPU time (clock.py)."""

    def __init__(self, renderer, shape, total=None, iterations=0, elapsed=0.0, cpu=0.0):
        self.r = renderer
        self.shape = shape
        self.fresh = iterations == 0
        self.total = (
            np.zeros(shape) if total is None else np.asarray(total, np.float64).reshape(shape)
        )
        self.iterations = int(iterations)
        self.clock = Clock(elapsed, cpu)

    @classmethod
    def resume(cls, sd, st, renderer, shape):
        """The accumulator of a run from its state `st` in folder `sd` (a sequential state
        restored into `renderer`)."""
        total = states.saved_sum(sd, st, shape)
        if total is None:
            return cls(renderer, shape)
        seq = states.saved_sequential(sd, st)
        if seq is not None:
            renderer.sequential_state.restore(seq)
        a = st["accum"]
        return cls(
            renderer,
            shape,
            total=total,
            iterations=a["iterations"],
            elapsed=a["elapsed"],
            cpu=a.get("cpu"),
        )

    @property
    def elapsed(self):
        return self.clock.wall

    @property
    def cpu(self):
        return self.clock.cpu

    def _chunk(self, n):
        with self.clock:
            if self.fresh:
                self.r.run(iterations=int(n))
            else:
                film = self.r.render_chunk(self.iterations + 1, int(n))
                self.total += np.asarray(film.sum, np.float64).reshape(self.shape)
        self.iterations += int(n)

    def to_iterations(self, target, progress):
        """Run until `target` iterations, in pieces of about a second (for the progress bar)."""
        while self.iterations < target:
            rate = self.elapsed / self.iterations if self.iterations else None
            n = target - self.iterations
            if rate:
                n = min(n, max(1, int(1.0 / max(rate, 1e-9))))
            else:
                n = min(n, 2)
            self._chunk(n)
            progress(n)

    def to_time(self, target, progress, basis="wall"):
        """Run until the run's render time on `basis` ('wall' or 'cpu') reaches `target` seconds (at
        least one iteration if short)."""
        if self.clock.seconds(basis) is None:
            raise VmlabError(
                "this run was begun before its CPU time was recorded: it cannot stop at CPU-time "
                'checkpoints (use another --out, or time_basis = "wall")'
            )
        before = self.clock.seconds(basis)
        if target - before <= 0:
            return
        if self.fresh and basis == "wall":
            n0 = self.r.iterations
            with self.clock:
                self.r.run(time=target - before)
            self.iterations += self.r.iterations - n0
        else:
            # pieces of half the time left at the rate so far: a checkpoint overshoots by about one
            # iteration
            while self.clock.seconds(basis) < target:
                spent = self.clock.seconds(basis)
                rate = spent / self.iterations if self.iterations else 0.0
                n = max(1, int(0.5 * (target - spent) / rate)) if rate > 0 else 1
                self._chunk(n)
        progress(self.clock.seconds(basis) - before)

    def image(self):
        if self.fresh:
            return np.asarray(self.r.image(), np.float64).reshape(self.shape)
        return self.total / max(self.iterations, 1)

    def running_sum(self):
        if self.fresh:
            return self.image() * self.iterations
        return self.total
