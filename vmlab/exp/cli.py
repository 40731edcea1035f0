"""`vmlab experiment | fit | plot | report | compare`: the experiment layer's subcommands.

vmlab/cli.py calls `register(subparsers)`.
Every handler raises VmlabError for bad input; the caller prints it and exits 2.
"""

import json
import os
import sys

from ..errors import VmlabError

# Each handler imports the steps it runs: every vmlab command builds this parser, and loading the
# whole experiment layer adds tens of milliseconds to each start.


def register(subparsers):
    p = subparsers.add_parser(
        "experiment",
        help="run (or resume) an experiment config into a run folder",
        description="Run every (scene, method, repetition) of an experiment config to "
        "every checkpoint, then fit and plot. Re-running the same command resumes: "
        "finished checkpoints are kept, never recomputed.",
    )
    p.add_argument(
        "config",
        metavar="CONFIG",
        help="experiment TOML file, or the name of a shipped "
        "experiment (`vmlab experiments` lists them)",
    )
    p.add_argument(
        "--out", metavar="DIR", help="run folder (default: runs/NAME, NAME from the config)"
    )
    p.add_argument("--no-plots", action="store_true", help="fit but do not plot at the end")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument(
        "--executor",
        default="local",
        choices=("local", "dask"),
        help="local: this process, all cores (default); dask: every checkpoint and reference chunk "
        "as a task on a dask cluster (docs/distributed.md)",
    )
    p.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="dask scheduler address; default: a LocalCluster on 127.0.0.1",
    )
    p.add_argument(
        "--workers",
        type=int,
        help="LocalCluster worker processes (default 2; the cores are split between them)",
    )
    p.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="memory one render may need (e.g. 64G, or off); default: the memory available now",
    )
    p.set_defaults(func=cmd_experiment)

    p = subparsers.add_parser(
        "fit",
        help="fit convergence rates of a run folder (writes fits.json)",
        description="Fit log MSE = c + s log N (and the same for variance and squared "
        "bias) over a window of checkpoints, with bootstrap confidence intervals over "
        "repetitions. Reads the run folder; renders nothing.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument(
        "--window",
        metavar="LO,HI",
        help="fit window of checkpoints (default: the config's fit "
        "settings, normally the last four octaves)",
    )
    p.add_argument("--json", action="store_true", help="print fits.json instead of the table")
    p.set_defaults(func=cmd_fit)

    p = subparsers.add_parser("plot", help="plot a run folder into RUN_DIR/plots (PNG and PDF)")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.set_defaults(func=cmd_plot)

    p = subparsers.add_parser(
        "report",
        help="write RUN_DIR/report.html: the run, its fits and plots, an image viewer",
        description="One self-contained page of a run folder (no network): run record, "
        "fitted slopes, plots, and an HDR flip book of the reference and every method's "
        "images per checkpoint. Reads the run folder; renders nothing.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument(
        "--techniques",
        metavar="EXR",
        action="append",
        default=[],
        help="also show the technique pyramid of this EXR (from vmlab render --techniques); "
        "repeatable",
    )
    p.set_defaults(func=cmd_report)

    p = subparsers.add_parser(
        "compare",
        help="MSE, relMSE, RMSE and mean difference of two EXR images",
        description="Error of image A against reference B: MSE, relMSE "
        "((A-B)^2 / (B^2 + 0.01)), RMSE and the mean signed difference A - B.",
    )
    p.add_argument("a", metavar="A.exr")
    p.add_argument("b", metavar="B.exr", help="the reference")
    p.add_argument(
        "--mask", metavar="x0,y0,x1,y1", help="pixel rectangle (x1, y1 exclusive, row 0 = top)"
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_compare)
    return subparsers


def cmd_experiment(args):
    from .pipeline import run_experiment
    from .safety import experiment_errors, prepare_experiment

    if args.executor == "local" and (args.scheduler or args.workers is not None):
        raise VmlabError("--scheduler and --workers need --executor dask")
    if args.scheduler and args.workers is not None:
        raise VmlabError(
            "--workers: starts a LocalCluster; with --scheduler the cluster's own workers run "
            "the tasks"
        )
    prepare_experiment(args)
    with experiment_errors():
        out = run_experiment(
            args.config,
            args.out,
            progress=not args.no_progress,
            plots=False if args.no_plots else None,
            executor=args.executor,
            scheduler=args.scheduler,
            workers=2 if args.workers is None else args.workers,
        )
    print(f"vmlab: run folder {out}")
    _print_fits(out)
    return 0


def _print_fits(run_dir):
    from . import records
    from .summary import fit_table

    fits = records.read_json(os.path.join(run_dir, "fits.json"), default=None)
    if fits:
        print(fit_table(fits))


def cmd_fit(args):
    from .fit import fit_run
    from .summary import fit_table

    window = None
    if args.window:
        try:
            lo, hi = (float(v) for v in args.window.split(","))
        except ValueError:
            raise VmlabError(
                f"--window: expected LO,HI (two checkpoints), got {args.window!r}"
            ) from None
        if not 0 < lo < hi:
            raise VmlabError(f"--window: need 0 < LO < HI, got {args.window!r}")
        window = (lo, hi)
    fits = fit_run(args.run_dir, window=window, log=lambda s: print(s, file=sys.stderr))
    print(json.dumps(fits, indent=2) if args.json else fit_table(fits))
    return 0


def cmd_plot(args):
    from .plot import plot_run

    plot_run(args.run_dir, log=lambda s: print(s, file=sys.stderr))
    return 0


def cmd_report(args):
    from .report import write_report

    write_report(args.run_dir, techniques=args.techniques, log=lambda s: print(s, file=sys.stderr))
    return 0


def cmd_compare(args):
    from .metrics import compare

    res = compare(args.a, args.b, mask=args.mask)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for k in ("mse", "relmse", "rmse", "mean_difference"):
            print(f"{k:16s} {res[k]:.6g}")
        print(f"{'pixels':16s} {res['pixels']}")
    return 0
