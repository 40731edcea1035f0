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
from .fit import fit_run
from .metrics import compare
from .pipeline import run_experiment
from .plot import plot_run

__all__ = ["compare", "fit_run", "load_config", "plot_run", "run_experiment"]
