"""An experiment from config to report, step by step, as `vmlab experiment` runs it.

One RunState (runstate.py: the run folder, the parsed config, run.json) goes through the steps in
order; each step owns its files in the run folder and their checks (docs/experiments.md, "How a
run proceeds"):

    references    references/, references.json          reference.py
    renders       state/, images/                       renders.py, states.py (local or on Dask,
                                                        cluster.py)
    metrics       metrics.csv, each checkpoint's row    measure.py (as each checkpoint commits)
    techniques    techniques/                           techniques.py
    fits          ensemble.csv, fits.json, summary.md   fit.py
    plots         plots/                                plot.py
    report        report.html, report_files/            report.py

The analysis (fits, plots, report) reads the run folder and never renders, so `vmlab fit`, `plot`
and `report` run it alone.
"""

import os

from ..configs import experiment_path
from . import records, renderers
from .cluster import check_executor, open_cluster
from .config import load_config
from .fit import fit_run
from .measure import Metrics
from .plot import plot_run
from .reference import references
from .renders import Renders
from .report import write_report
from .rundir import run_dir_paths
from .runstate import RunState
from .techniques import technique_images


def run_experiment(
    config_path,
    out_dir=None,
    *,
    analyse=True,
    plots=None,
    log=None,
    renderer_factory=None,
    progress=True,
    executor="local",
    scheduler=None,
    workers=2,
    client=None,
):
    """Run (or resume) the experiment of `config_path` (a path, or a shipped experiment's name)
    into `out_dir` (default runs/NAME), then analyse it (unless analyse=False): fits, plots
    (plots=None: as the config says) and the report. Returns the run folder.

    `renderer_factory(scene, algorithm=, resolution=, seed=, **settings)` makes a renderer with the
    vmlab.render.Renderer interface (default: renderers.default_factory()).

    executor "dask" renders on a Dask cluster: `client` (a dask.distributed Client, kept open), else
    one from vmlab.distributed.connect(scheduler, workers) (closed at the end). There
    `renderer_factory` must be picklable (a class or module-level function) and is called on the
    workers with the scene's spec; None builds vmlab.render.Renderer from the loaded scene.
    """
    check_executor(executor)
    config_path = experiment_path(config_path)
    cfg = load_config(config_path)
    run = RunState(cfg, config_path, out_dir or os.path.join("runs", cfg.name), log, progress)
    factory = renderer_factory or renderers.default_factory()
    with open_cluster(executor, client, scheduler, workers, renderer_factory, run.say) as cluster:
        with run.locked():
            run.write_config()
            run.clear_leftovers()
            renders = Renders(run, factory, cluster)  # every saved state read and checked
            run.check_memory(remote=cluster is not None and cluster.remote)
            with run.session("local" if cluster is None else cluster.describe()):
                renders.refuse_changes()
                pool = None if cluster is None else cluster.reference_pool(cfg)
                refs = references(run, factory, pool)
                renders.render(Metrics(run, refs))
                technique_images(run, factory)
    if analyse:
        analyse_run(run.out, plots=cfg.plots.enabled if plots is None else plots, log=log)
    return run.out


def analyse_run(out, plots=True, log=None):
    """fit, plot (if plots) and report of a run folder; its run.json records whether that worked."""
    say = log or RunState.default_log
    path = run_dir_paths(out)["run"]
    with records.RunLock(out):
        run = records.read_json(path, default=None) or {}
        try:
            fit_run(out, log=say)
            if plots:
                plot_run(out, log=say)
            run["analysis"] = "ok"
            records.write_json(path, run)  # the report shows it
            write_report(out, log=say)
        except Exception as e:
            run["analysis"] = f"failed: {type(e).__name__}: {e}"
            records.write_json(path, run)
            raise
    return os.path.abspath(out)
