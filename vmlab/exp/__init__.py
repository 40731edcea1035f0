"""The experiment layer: config-driven sweeps, references, error metrics, convergence-rate fits
and plots.

    run_experiment(config_path, out_dir)   run or resume an experiment into a run folder, then
                                           analyse it (pipeline.py: the steps in order)
    fit_run(run_dir), plot_run(run_dir)    analyse a run folder (never renders)
    compare(a, b, mask=None)               MSE, relMSE, RMSE and mean difference of two images
    load_config(path)                      parse and validate an experiment TOML file

docs/experiments.md is the config reference; experiments/README.md lists the shipped experiments.
"""

from .config import load_config
from .metrics import compare

# The steps load on first use: every vmlab command imports this package (vmlab/cli.py registers
# the experiment subcommands), and loading them all adds tens of milliseconds to each start.


def run_experiment(config_path, out_dir=None, **kwargs):
    from .pipeline import run_experiment as _run

    return _run(config_path, out_dir, **kwargs)


def fit_run(run_dir, **kwargs):
    from .fit import fit_run as _fit

    return _fit(run_dir, **kwargs)


def plot_run(run_dir, **kwargs):
    from .plot import plot_run as _plot

    return _plot(run_dir, **kwargs)


__all__ = ["compare", "fit_run", "load_config", "plot_run", "run_experiment"]
