"""Running an experiment: every (scene, method, repetition) to every checkpoint, resumably.

Run folder (docs/experiments.md has the full description):

    config.toml            the config as given
    config.resolved.toml   every default filled in
    run.json               code version, library versions, host, times, status
    metrics.csv            one row per scene, method, repetition, checkpoint
    references.json        where each scene's reference came from, its noise floor per mask
    references/SCENE.exr   the reference used (with its per-pixel variance as layer 'variance')
    images/SCENE/METHOD/N000016.exr   repetition 0 at every checkpoint
    state/SCENE/METHOD/repNNN/        per-run state: state.json (the commit point), the float64
                                      running sum at the last checkpoint, the float32 image at every
                                      checkpoint (for variance and bias across repetitions)
    ensemble.csv, fits.json, summary.md, plots/, report.html
                           written by the analysis (fit, plot, report)

Resume: each checkpoint writes its image, its running sum and then state.json, each by an atomic
rename; state.json names the sum file it goes with. A rerun reads state.json, keeps every finished
checkpoint and continues from the saved sum with `render_chunk` (iterations are pure functions of
(seed, i)), so an interrupt loses at most the checkpoint in progress and nothing is rendered twice.

Executors: "local" renders in this process; "dask" (vmlab/exp/cluster.py) renders every checkpoint
and reference chunk as a Dask task, and this process commits the results with the same code, so
the run folder is the same (timing columns aside) and either executor resumes the other's.
"""

import hashlib
import json
import os
import sys
import time

import numpy as np

from ..configs import experiment_path
from ..errors import VmlabError
from . import integrity, records
from .clock import Clock
from .config import load_config, resolved_toml
from .layout import (
    checkpoint_image,
    ckpt_tag,
    metric_columns,
    reference_image,
    run_dir_paths,
    state_dir,
)
from .metrics import METRICS, add_efficiency, column, image_metrics
from .reference import obtain as obtain_reference
from .reference import scene_digest


def default_factory():
    """Renderer factory over vmlab.render.cached_renderer: each scene is loaded once, and each
    (scene, settings) builds its ray-query structures once."""
    try:
        from ..render import cached_renderer
    except ImportError as e:
        raise VmlabError(
            f"vmlab.render is not available ({e}); the experiment layer needs the renderer"
        ) from None
    from ..scene import load_scene
    from ..settings import RenderSettings

    scenes = {}

    def make(scene, **kwargs):
        if scene not in scenes:
            scenes[scene] = load_scene(scene)
        return cached_renderer(RenderSettings(scene=scenes[scene], **kwargs), scene_key=scene)

    return make


def _digest(obj):
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:20]


class _Progress:
    """One tqdm bar over the runs, weighted by iterations (or seconds for equal-time runs)."""

    def __init__(self, enabled, total, initial, unit, desc):
        self.bar = None
        if enabled:
            from tqdm import tqdm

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


def _render_fingerprint(cfg, scene, method, rep):
    fp = dict(
        scene=scene.key,
        scene_sha256=scene_digest(scene.path),
        resolution=list(cfg.resolution),
        seed=cfg.seed + rep,
        stop=method.checkpoints.kind,
        settings={k: (list(v) if isinstance(v, tuple) else v) for k, v in method.settings.items()},
    )
    if method.checkpoints.kind == "time":  # the clock decides where a time checkpoint falls
        fp["time_basis"] = cfg.time_basis
    return fp


def _diff(a, b, prefix=""):
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {va!r} -> {vb!r}")
    return out


def _write_reference_copy(out, scene, ref):
    from ..film import write_exr

    path = reference_image(out, scene.key)
    layers = {"variance": ref.variance} if ref.variance is not None else None
    write_exr(
        path, ref.image, metadata=dict(reference_key=ref.key, source=ref.source), layers=layers
    )
    return path


def _intact_exr(path):
    from ..film import read_exr

    try:
        read_exr(path)
        return True
    except VmlabError:  # missing or damaged: written again
        return False


def _read_run_record(path, say):
    """run.json / references.json: records that a run rewrites, so a damaged one is replaced."""
    try:
        return records.read_json(path, default=None)
    except integrity.IntegrityError as e:
        say(f"vmlab: warning: {e}; writing it anew")
        return None


def _startup_checks(cfg, out, say, remote=False):
    """Leftover temporary files of interrupted writes are removed (this process holds the lock),
    every state file is checked, the disk must take new files, and the renders must fit in this
    machine's memory (on a remote cluster each worker's renderer checks its own), before any
    work."""
    from .. import durable
    from ..resources import check_experiment_memory

    removed = durable.clean_stale(out, any_pid=True)
    if removed:
        say(f"vmlab: removed {len(removed)} partial file(s) of an interrupted write in {out}")
    durable.probe_dir(out, "--out")
    integrity.all_states(out, cfg)
    if not remote:
        check_experiment_memory(cfg)


EXECUTORS = ("local", "dask")


def run_experiment(
    config_path,
    out_dir=None,
    *,
    renderer_factory=None,
    progress=True,
    log=None,
    executor="local",
    scheduler=None,
    workers=2,
    client=None,
):
    """Run (or resume) the renders of the experiment of `config_path` into `out_dir` (default
    runs/NAME); the analysis is pipeline.analyse_run's (pipeline.run_experiment does both).

    `renderer_factory(scene, algorithm=, resolution=, seed=, **settings)` makes a renderer with the
    vmlab.render.Renderer interface (default: that class). Returns the run folder.

    executor "dask" renders on a Dask cluster: `client` (a dask.distributed Client, kept open), else
    one from vmlab.distributed.connect(scheduler, workers) (closed at the end). There
    `renderer_factory` must be picklable (a class or module-level function) and is called on the
    workers with the scene's spec; None builds vmlab.render.Renderer from the loaded scene.
    """
    if executor not in EXECUTORS:
        raise VmlabError(
            f"--executor: unknown executor {executor!r}; allowed: {', '.join(EXECUTORS)}"
        )
    if client is not None:
        executor = "dask"
    config_path = experiment_path(config_path)
    cfg = load_config(config_path)
    out = os.path.abspath(out_dir or os.path.join("runs", cfg.name))
    say = log or (lambda s: print(s, file=sys.stderr))
    factory = renderer_factory or default_factory()
    own_client = None
    if executor == "dask" and client is None:
        from ..distributed import connect

        client = own_client = connect(scheduler, workers)
    try:
        return _run_experiment(
            cfg,
            config_path,
            out,
            factory,
            progress,
            say,
            _cluster(client, renderer_factory, say) if executor == "dask" else None,
        )
    finally:
        if own_client is not None:
            from ..distributed import close

            close(own_client)


def _cluster(client, renderer_factory, say):
    from ..distributed import dashboard
    from .cluster import Cluster

    link = dashboard(client)
    if link:
        say(f"dask dashboard: {link}")
    return Cluster(client, renderer_factory)


def _run_experiment(cfg, config_path, out, factory, progress, say, cluster):
    os.makedirs(out, exist_ok=True)
    paths = run_dir_paths(out)
    with records.RunLock(out):
        if os.path.abspath(config_path) != os.path.join(out, "config.toml"):
            with open(config_path, encoding="utf-8") as f:
                records.write_text(os.path.join(out, "config.toml"), f.read())
        records.write_text(os.path.join(out, "config.resolved.toml"), resolved_toml(cfg))
        # before run.json says "running": a damaged state leaves it as it was
        _startup_checks(
            cfg,
            out,
            say,
            remote=cluster is not None and getattr(cluster.client, "cluster", None) is None,
        )
        run = _read_run_record(paths["run"], say) or dict(
            name=cfg.name, created=records.now(), sessions=[]
        )
        session = dict(
            start=records.now(),
            pid=os.getpid(),
            command=records.command_line(),
            status="running",
            executor="local" if cluster is None else cluster.describe(),
        )
        run.update(
            name=cfg.name,
            description=cfg.description,
            config=os.path.abspath(config_path),
            status="running",
            git=records.git_info(),
            versions=records.versions(),
            host=records.host_info(),
        )
        run.setdefault("start_time", session["start"])
        run["sessions"] = run.get("sessions", []) + [session]
        records.write_json(paths["run"], run)

        def finish(status, quiet=False, **extra):
            session.update(end=records.now(), status=status, **extra)
            run.update(status=status, end_time=session["end"], **extra)
            try:
                records.write_json(paths["run"], run)
            except VmlabError:
                if not quiet:
                    raise

        try:
            _run_all(cfg, out, factory, progress, say, run, cluster)
        except KeyboardInterrupt:
            finish(
                "interrupted", quiet=True
            )  # on a full disk run.json may not take it: the state files did
            raise
        except BaseException as e:
            finish(
                "failed", quiet=True, error=f"{type(e).__name__}: {e}"
            )  # the original error is the news
            raise
        run.pop("error", None)
        finish("finished")
    return out


def _tqdm_factory(enabled):
    if not enabled:
        return None
    from tqdm import tqdm

    return lambda **kw: tqdm(dynamic_ncols=True, file=sys.stderr, **kw)


def _run_all(cfg, out, factory, progress, say, run, cluster=None):
    """Render every checkpoint still to do, locally or on the cluster, committing each as it
    finishes."""
    w, h = cfg.resolution
    shape = (h, w, 3)
    # repetition-major order: an experiment stopped early has every (scene, method) with fewer
    # repetitions, which the fits can use, rather than some methods with none
    runs = [(s, m, r) for r in range(cfg.repetitions) for s in cfg.scenes for m in cfg.methods]
    for s, m, r in runs:  # refuse a changed config before spending time on references
        _check_state(cfg, out, s, m, r)
    refs = _references(cfg, out, factory, progress, say, cluster)  # each with its own bar
    states = {(s.key, m.name, r): _load_state(cfg, out, s, m, r, refs[s.key]) for s, m, r in runs}
    bar, unit = _progress_bar(cfg, runs, states, progress)
    commit = _Committer(cfg, out, runs, states, refs, run, bar)
    commit.write_metrics()
    try:
        if cluster is not None:
            _run_on_cluster(cfg, out, cluster, runs, states, shape, unit, bar, commit)
        else:
            _run_locally(cfg, out, factory, runs, states, shape, unit, bar, commit)
    finally:
        bar.close()
        commit.note_progress()
    if cfg.technique_images is not None and factory is not None:
        _technique_images(cfg, out, factory, say)


def technique_image_path(out, scene_key, method_name):
    return os.path.join(out, "techniques", scene_key, f"{method_name}.exr")


def _technique_images(cfg, out, factory, say):
    """[technique_images]: one render per (scene, method) with per-technique layers (weighted,
    unweighted, variance over iterations), an EXR and its pyramid figure (PNG) in
    OUT/techniques/SCENE/METHOD.*; the report shows them. One that is there and intact is kept."""
    from ..film import write_exr
    from ..techfig import technique_figure

    ti = cfg.technique_images
    for s in cfg.scenes:
        for m in cfg.methods:
            path = technique_image_path(out, s.key, m.name)
            if _intact_exr(path):
                continue
            try:
                r = factory(
                    s.spec,
                    algorithm=m.algorithm,
                    resolution=cfg.resolution,
                    seed=cfg.seed,
                    technique_layers=ti.max_length,
                    **{k: v for k, v in m.render_kwargs().items() if k != "algorithm"},
                )
            except VmlabError as e:  # e.g. sequential algorithms keep no per-technique layers
                say(f"technique images: {s.key} {m.name}: skipped ({e})")
                continue
            say(f"technique images: {s.key} {m.name}, {ti.iterations} iterations")
            r.run(iterations=ti.iterations, progress=False)
            layers = r.layer_images()
            os.makedirs(os.path.dirname(path), exist_ok=True)
            write_exr(
                path,
                r.image(),
                dict(
                    r.metadata(),
                    layers="per-technique: NAME.weighted / NAME.unweighted / "
                    "NAME.variance (over iterations); pixel.variance, techniques.variance",
                ),
                layers=layers,
            )
            technique_figure(
                os.path.splitext(path)[0] + ".png",
                layers,
                ti.max_length,
                cfg.plots.exposure,
                title=f"{s.key}, {m.name}, {ti.iterations} iterations",
            )


def _references(cfg, out, factory, progress, say, cluster):
    """{scene key: Reference} of every scene, obtained (cached, or rendered) and copied into the run
    folder, with references.json describing each and its noise floors."""
    paths = run_dir_paths(out)
    refs, ref_info = {}, _read_run_record(paths["refs"], say) or {}
    for scene in cfg.scenes:
        ref = obtain_reference(
            cfg,
            scene,
            factory,
            progress=_tqdm_factory(progress),
            log=say,
            pool=cluster.reference_pool(cfg) if cluster is not None else None,
        )
        refs[scene.key] = ref
        copy = reference_image(out, scene.key)
        if ref_info.get(scene.key, {}).get("key") != ref.key or not _intact_exr(copy):
            _write_reference_copy(out, scene, ref)
        floors = {"all": ref.floor()}
        floors.update({m.name: ref.floor(m.rect) for m in cfg.masks_for(scene.key)})
        ref_info[scene.key] = dict(
            key=ref.key,
            source=ref.source,
            file=os.path.relpath(copy, out),
            algorithm=ref.meta.get("algorithm"),
            iterations=ref.meta.get("iterations"),
            noise_floor=floors,
            noise_floor_known=ref.variance is not None or ref.given_floor is not None,
        )
        if ref.floor() is None:
            say(
                f"vmlab: warning: the noise floor of the reference of {scene.key} is unknown "
                "(give reference.noise_floor or an EXR with a 'variance' layer)"
            )
    records.write_json(paths["refs"], ref_info)
    return refs


def _progress_bar(cfg, runs, states, progress):
    """One bar over every run, in iterations or seconds when every method counts the same, else in
    checkpoints."""
    kinds = {m.checkpoints.kind for m in cfg.methods}
    unit = ("it" if kinds == {"iterations"} else "s") if len(kinds) == 1 else "checkpoint"
    total = initial = 0.0
    for s, m, r in runs:
        st = states[(s.key, m.name, r)]
        last = m.checkpoints.values[-1]
        if unit == "checkpoint":
            total += len(m.checkpoints.values)
            initial += len(set(st["done"]) & set(m.checkpoints.values))
        else:
            total += last
            initial += min(
                last,
                st["accum"]["iterations"]
                if unit == "it"
                else _seconds(st["accum"], cfg.time_basis),
            )
    return _Progress(progress, total=total, initial=initial, unit=unit, desc=cfg.name), unit


def _seconds(accum, basis):
    """A run state's render seconds on `basis` (0 where its CPU time was not recorded)."""
    return (accum.get("cpu") or 0.0) if basis == "cpu" else accum["elapsed"]


class _Committer:
    """Commits finished checkpoints: `commit(s, m, r, v, img, running_sum, iterations, elapsed, cpu,
    sequential)` writes the data files, then state.json (the commit point), then the derived
    metrics.csv. sequential: a sequential algorithm's state (sppm: Sppm.snapshot()), or None."""

    def __init__(self, cfg, out, runs, states, refs, run, bar):
        self.cfg, self.out, self.states, self.refs, self.run, self.bar = (
            cfg,
            out,
            states,
            refs,
            run,
            bar,
        )
        self.by_name = sorted(
            runs, key=lambda t: (cfg.scenes.index(t[0]), cfg.methods.index(t[1]), t[2])
        )
        self.columns = metric_columns(cfg)
        self.warned = set()
        self.done = sum(len(st["done"]) for st in states.values())
        self.total = sum(len(m.checkpoints.values) for _, m, _ in runs)

    def write_metrics(self):
        rows = []
        for s, m, r in self.by_name:
            st = self.states[(s.key, m.name, r)]
            rows += [row for row in st["rows"] if row["checkpoint"] in m.checkpoints.values]
        records.write_csv(run_dir_paths(self.out)["metrics"], rows, self.columns)

    def note_progress(self):
        self.run["progress"] = dict(checkpoints_done=self.done, checkpoints_total=self.total)

    def __call__(self, s, m, r, v, img, running_sum, iterations, elapsed, cpu, sequential=None):
        cfg, out = self.cfg, self.out
        st = self.states[(s.key, m.name, r)]
        sd = state_dir(out, s.key, m.name, r)
        ref = self.refs[s.key]
        masks = cfg.masks_for(s.key)
        tag = ckpt_tag(m.checkpoints.kind, v)
        row = dict(
            scene=s.key,
            method=m.name,
            repetition=r,
            seed=cfg.seed + r,
            checkpoint=v,
            stop=m.checkpoints.kind,
            iterations=iterations,
            time_s=elapsed,
            cpu_s=cpu,
        )
        row.update(image_metrics(img, ref.image, masks, cfg.rel_epsilon))
        add_efficiency(row, [mk.name for mk in masks], cfg.time_basis)
        row["finished_at"] = records.now()
        # 1. the data files, 2. state.json (the commit point), 3. the derived metrics.csv
        integrity.record_file(
            st, f"img-{tag}.npy", records.write_npy(os.path.join(sd, f"img-{tag}.npy"), img)
        )
        sum_file = f"sum-{tag}.npy"
        integrity.record_file(
            st, sum_file, records.write_npy(os.path.join(sd, sum_file), running_sum)
        )
        if r == 0:
            from ..film import write_exr

            write_exr(
                checkpoint_image(out, s.key, m.name, m.checkpoints.kind, v),
                img,
                metadata=dict(
                    scene=s.key,
                    method=m.name,
                    repetition=r,
                    seed=cfg.seed + r,
                    checkpoint=v,
                    iterations=iterations,
                    time_s=f"{elapsed:.6g}",
                    cpu_s="" if cpu is None else f"{cpu:.6g}",
                    settings=json.dumps(m.render_kwargs(), sort_keys=True),
                ),
            )
        seq_files = {}
        for key, array in (
            sequential or {}
        ).items():  # what a resumed sequential run continues from
            seq_files[key] = f"seq-{key}-{tag}.npy"
            integrity.record_file(
                st, seq_files[key], records.write_npy(os.path.join(sd, seq_files[key]), array)
            )
        old = [st["accum"].get("file")] + list((st["accum"].get("sequential") or {}).values())
        old = [f for f in old if f and f != sum_file and f not in seq_files.values()]
        st["done"].append(v)
        st["rows"].append(row)
        st["accum"] = dict(file=sum_file, iterations=iterations, elapsed=elapsed, cpu=cpu)
        if seq_files:
            st["accum"]["sequential"] = seq_files
        st["updated"] = row["finished_at"]
        for f in old:
            integrity.forget_file(st, f)
        integrity.write_state(os.path.join(sd, "state.json"), st)
        for f in old:
            try:
                os.remove(os.path.join(sd, f))
            except FileNotFoundError:
                pass
        self.write_metrics()
        self.done += 1
        self.note_progress()
        _floor_warning(cfg, s, m, row, ref, masks, self.warned, self.bar)


def _run_locally(cfg, out, factory, runs, states, shape, unit, bar, commit):
    """The runs one after another in this process, each from its saved state to its last
    checkpoint."""
    for s, m, r in runs:
        st = states[(s.key, m.name, r)]
        todo = [v for v in m.checkpoints.values if v not in st["done"]]
        if not todo:
            continue
        bar.note(f"{s.key} {m.name} rep {r}")
        renderer = factory(
            s.spec,
            algorithm=m.algorithm,
            resolution=cfg.resolution,
            seed=cfg.seed + r,
            **{k: v for k, v in m.render_kwargs().items() if k != "algorithm"},
        )
        if cfg.warmup:
            warm_up(renderer)
        acc = _resume_accumulator(out, st, renderer, shape)
        for v in todo:
            if m.checkpoints.kind == "iterations":
                acc.to_iterations(v, lambda n: bar.update(n if unit == "it" else 0))
            else:
                acc.to_time(v, lambda dt: bar.update(dt if unit == "s" else 0), cfg.time_basis)
            if unit == "checkpoint":
                bar.update(1)
            commit(
                s,
                m,
                r,
                v,
                acc.image().astype(np.float32),
                acc.running_sum(),
                acc.iterations,
                acc.elapsed,
                acc.cpu,
                snapshot(renderer),
            )
        del renderer


def _run_on_cluster(cfg, out, cluster, runs, states, shape, unit, bar, commit):
    """Every checkpoint still to do as a Dask task (a chain per run); commits in each run's
    order."""
    from dask.distributed import as_completed

    pending = {}  # future -> (run index, position in its chain)
    chains = {}  # run index -> [run, checkpoints, state after the last commit, next position]
    for idx, (s, m, r) in enumerate(runs):
        st = states[(s.key, m.name, r)]
        todo = [v for v in m.checkpoints.values if v not in st["done"]]
        if not todo:
            continue
        a = st["accum"]
        if (
            a.get("file") and a["iterations"] > 0
        ):  # continue from the saved sum, as _resume_accumulator
            total = integrity.load_npy(
                state_dir(out, s.key, m.name, r), a["file"], st, size=int(np.prod(shape))
            )
            start = dict(
                sequential=load_sequential(out, st),
                sum=np.asarray(total, np.float64).reshape(shape),
                shape=shape,
                iterations=a["iterations"],
                elapsed=a["elapsed"],
                cpu=a.get("cpu"),
                fresh=False,
            )
        else:
            start = dict(sum=None, shape=shape, iterations=0, elapsed=0.0, cpu=0.0, fresh=True)
        settings = dict(m.render_kwargs(), resolution=tuple(cfg.resolution))
        # earlier runs first, and a run's next checkpoint before later runs: an interrupted sweep
        # keeps whole runs in the local runner's repetition-major order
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
        if (
            time.monotonic() - workers[1] > 5.0
        ):  # the worker count is a scheduler call: not every task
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
                    bar.update(_seconds(res, cfg.time_basis) - _seconds(before, cfg.time_basis))
                else:
                    bar.update(1)
                total, n = res["sum"], res["iterations"]
                image = total / max(n, 1)  # as _Accumulator.image and .running_sum
                running_sum = image * n if res["fresh"] else total
                commit(
                    s,
                    m,
                    r,
                    v,
                    image.astype(np.float32),
                    running_sum,
                    n,
                    res["elapsed"],
                    res.get("cpu"),
                    res.get("sequential"),
                )
                chain[2] = dict(iterations=n, elapsed=res["elapsed"], cpu=res.get("cpu"))
                chain[3] += 1
                n_finished += 1
                note()
    finally:
        if pending:
            cluster.client.cancel(list(pending))


def _floor_warning(cfg, scene, method, row, ref, masks, warned, bar):
    for name, rect in [("all", None)] + [(mk.name, mk.rect) for mk in masks]:
        floor = ref.floor(rect)
        mse = row[column("mse", name)]
        key = (scene.key, method.name, name)
        if floor and mse < cfg.floor_factor * floor and key not in warned:
            warned.add(key)
            bar.write(
                f"vmlab: warning: {scene.key} {method.name} {name}: MSE {mse:.3g} at "
                f"{method.checkpoints.label(row['checkpoint'])} is within {cfg.floor_factor:g}x of "
                f"the reference's noise floor {floor:.3g}; the measured error there is the "
                "reference's"
            )


def _check_state(cfg, out, scene, method, rep):
    """The run's state.json (None if new), refused if it was rendered with other settings or has
    passed a checkpoint that the config now asks for."""
    sd = state_dir(out, scene.key, method.name, rep)
    fp = _render_fingerprint(cfg, scene, method, rep)
    st = integrity.read_state(os.path.join(sd, "state.json"))
    if st is None:
        return None, fp
    diff = _diff(st["render"], fp)
    if diff:
        raise VmlabError(
            f"{out}: holds {scene.key} / {method.name} / repetition {rep} rendered with other "
            f"settings ({'; '.join(diff)}); finished work is never overwritten: use another --out "
            f"or delete {sd}"
        )
    if st["done"]:
        last = max(st["done"])
        early = [v for v in method.checkpoints.values if v < last and v not in st["done"]]
        if early:
            raise VmlabError(
                f"{cfg.file}: checkpoints: {scene.key} / {method.name} / repetition {rep} in {out} "
                f"has already run past {method.checkpoints.label(last)}; it cannot go back to "
                f"{', '.join(method.checkpoints.label(v) for v in early)} (use another --out)"
            )
    return st, fp


def _load_state(cfg, out, scene, method, rep, ref):
    """The run's state, checked against the config; metrics recomputed if only they changed."""
    st, fp = _check_state(cfg, out, scene, method, rep)
    sd = state_dir(out, scene.key, method.name, rep)
    path = os.path.join(sd, "state.json")
    metric_key = _digest(
        dict(
            reference=ref.key,
            masks=[(m.name, m.rect) for m in cfg.masks_for(scene.key)],
            rel_epsilon=cfg.rel_epsilon,
        )
    )
    if st is None:
        return dict(
            scene=scene.key,
            method=method.name,
            repetition=rep,
            seed=cfg.seed + rep,
            render=fp,
            metric_key=metric_key,
            done=[],
            rows=[],
            accum=dict(file=None, iterations=0, elapsed=0.0, cpu=0.0),
        )
    if st.get("metric_key") != metric_key and st["rows"]:
        masks = cfg.masks_for(scene.key)
        for row in st["rows"]:
            img = integrity.load_npy(
                sd, f"img-{ckpt_tag(method.checkpoints.kind, row['checkpoint'])}.npy", st
            )
            for k in list(row):
                if k.split("_")[0] in METRICS:
                    del row[k]
            row.update(image_metrics(img, ref.image, masks, cfg.rel_epsilon))
            add_efficiency(row, [mk.name for mk in masks], cfg.time_basis)
        st["metric_key"] = metric_key
        integrity.write_state(path, st)
    st["metric_key"] = metric_key
    for row in st[
        "rows"
    ]:  # on the config's time basis; runs from before CPU time was recorded have none
        row.setdefault("cpu_s", None)
        add_efficiency(row, [mk.name for mk in cfg.masks_for(scene.key)], cfg.time_basis)
    return st


def warm_up(renderer):
    """Compile and allocate outside the timed region, on a twin that shares the renderer's scene
    structures but not its film or state (a sequential algorithm's state must not advance)."""
    twin = renderer.with_seed(renderer.seed) if hasattr(renderer, "with_seed") else renderer
    twin.render_chunk(1, 1)


def snapshot(renderer):
    """A sequential algorithm's state to commit with a checkpoint (engine/sppm.py), or None."""
    seq = getattr(renderer, "sequential_state", None)
    return None if seq is None else seq.snapshot()


def load_sequential(out, st):
    """The sequential state committed with the run's last checkpoint, or None."""
    files = st["accum"].get("sequential")
    if not files:
        return None
    sd = state_dir(out, st["scene"], st["method"], st["repetition"])
    return {key: integrity.load_npy(sd, name, st) for key, name in files.items()}


def _resume_accumulator(out, st, renderer, shape):
    a = st["accum"]
    if not a.get("file") or a["iterations"] == 0:
        return _Accumulator(renderer, shape)
    sd = state_dir(out, st["scene"], st["method"], st["repetition"])
    seq = load_sequential(out, st)
    if seq is not None:
        renderer.sequential_state.restore(seq)
    total = integrity.load_npy(sd, a["file"], st, size=int(np.prod(shape)))
    return _Accumulator(
        renderer,
        shape,
        total=total,
        iterations=a["iterations"],
        elapsed=a["elapsed"],
        cpu=a.get("cpu"),
    )
