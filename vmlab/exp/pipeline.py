"""An experiment from config to report: run -> fit -> plot -> report.

The runner renders and measures (runner.py); the analysis reads the run folder and never
renders (fit.py, plot.py, report.py). `run_experiment` chains them, as `vmlab experiment` does.
"""

import os
import sys

from ..configs import experiment_path
from . import records
from .config import load_config
from .layout import run_dir_paths


def run_experiment(config_path, out_dir=None, *, analyse=True, plots=None, log=None, **run_options):
    """Run (or resume) the experiment of `config_path` (a path, or a shipped experiment's name)
    into `out_dir` (default runs/NAME), then analyse it (unless analyse=False): fits, plots
    (plots=None: as the config says) and the report. run_options: those of runner.run_experiment
    (renderer_factory, progress, executor, scheduler, workers, client). Returns the run folder."""
    from .runner import run_experiment as run

    config_path = experiment_path(config_path)
    out = run(config_path, out_dir, log=log, **run_options)
    if analyse:
        analyse_run(
            out, plots=load_config(config_path).plots.enabled if plots is None else plots, log=log
        )
    return out


def analyse_run(out, plots=True, log=None):
    """fit, plot (if plots) and report of a run folder; its run.json records whether that worked."""
    from .fit import fit_run
    from .plot import plot_run
    from .report import write_report

    say = log or (lambda s: print(s, file=sys.stderr))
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
