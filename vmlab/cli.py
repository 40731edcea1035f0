"""The `vmlab` command: render, scenes, and (from vmlab.exp) experiment, fit, plot, compare."""

import argparse
import os
import sys
import time

from . import guard
from .errors import VmlabError
from .guard import Terminated, exit_status

MAX_EXPOSURE = 64  # stops: --exposure's range


def render_settings(args):
    """The RenderSettings of `vmlab render`'s flags (validated there)."""
    from .settings import SETTINGS, RenderSettings

    values = {s.name: getattr(args, s.dest) for s in SETTINGS}
    values["scene"] = scene_ref(args)
    if not (args.techniques or args.report):  # the flag sets the lengths of those layers only
        values["technique_layers"] = 0
    return RenderSettings(**values)


def scene_ref(args):
    """--scene with its -D parameters and --strict."""
    from .settings import SceneRef

    return SceneRef(args.scene, defines(args), args.strict)


def defines(args):
    """-D NAME=VALUE flags -> {NAME: VALUE}."""
    out = {}
    for d in args.define or []:
        name, eq, value = d.partition("=")
        if not eq or not name.strip():
            raise VmlabError(f"-D: expected NAME=VALUE, got {d!r}")
        out[name.strip()] = value
    return out


def _render(args):
    from .film import write_exr, write_png
    from .render import Renderer

    settings = render_settings(args)
    layer_max = settings.technique_layers
    if args.executor == "local" and (args.scheduler or args.workers is not None):
        raise VmlabError("--scheduler and --workers need --executor dask")
    if args.output and not args.output.lower().endswith(".exr"):
        raise VmlabError(f"--output: expected an .exr path, got {args.output}")
    _check_render_args(args)
    if args.report and not args.report.lower().endswith((".html", ".htm")):
        raise VmlabError(f"--report: expected an .html path, got {args.report}")
    from .outputs import check_outputs

    check_outputs(render_outputs(args), getattr(settings.load_scene(), "inputs", ()), args.force)
    t0 = time.perf_counter()
    r = Renderer(settings, max_memory=args.max_memory)
    print(
        f"{r.scene.name}: {r.scene.describe()}; {args.algorithm} "
        f"[{','.join(r.techniques) or 'eye light'}] "
        f"at {r.width}x{r.height}",
        file=sys.stderr,
    )
    interrupted, compiling = False, None
    try:
        if args.executor == "dask":
            from .distributed import close, connect, dashboard, run_on_dask

            if args.time is not None:
                raise VmlabError("--time: not available with --executor dask; give --iterations")
            client = connect(args.scheduler, 2 if args.workers is None else args.workers)
            link = dashboard(client)
            if link:
                print(f"dask dashboard: {link}", file=sys.stderr)
            try:
                run_on_dask(r, client, args.iterations, chunk=args.chunk, progress=not args.quiet)
            finally:
                close(client)
        else:
            from ._numba_internals import compile_clock

            with compile_clock() as compiling:
                r.run(iterations=args.iterations, time=args.time, progress=not args.quiet)
    except KeyboardInterrupt as e:
        interrupted = exit_status(e)
        print(
            f"{'interrupted' if not isinstance(e, Terminated) else e}: keeping the "
            f"{r.iterations} finished iterations",
            file=sys.stderr,
        )
    if r.iterations == 0:
        raise VmlabError("no iteration finished; nothing written")
    meta = r.metadata()
    meta["time"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    if args.output:
        write_exr(args.output, r.image(), meta)
    if args.png:
        write_png(args.png, r.image(), args.exposure)
    if args.techniques:
        from .techfig import technique_figure

        layers = r.layer_images()
        what = (
            "per-technique: NAME.weighted / NAME.unweighted / NAME.variance (over iterations); "
            "pixel.variance, techniques.variance"
        )
        write_exr(args.techniques, r.image(), dict(meta, layers=what), layers=layers)
        fig = technique_figure_path(args.techniques)
        technique_figure(
            fig,
            layers,
            layer_max,
            args.exposure,
            title=f"{r.scene.name}, {args.algorithm}, {r.iterations} iterations",
        )
        print(
            f"technique layers: {args.techniques} ({len(layers)} layers), figure {fig}",
            file=sys.stderr,
        )
    if args.report:
        from .exp.report import write_render_report

        write_render_report(
            args.report,
            r.image(),
            meta,
            r.layer_images(),
            args.exposure,
            title=f"{r.scene.name}, {args.algorithm}, {r.iterations} iterations",
        )
        print(f"report: {args.report}", file=sys.stderr)
    compiled = compiling.seconds if compiling is not None else 0.0
    total = time.perf_counter() - t0
    print(speed_line(r.iterations, r.width * r.height, r.elapsed, compiled, total, interrupted))
    return interrupted or 0


def speed_line(n, pixels, elapsed, compiled, total, interrupted=False):
    """The render's one line of speed. numba compiles kernels in the first iteration on a cold
    cache (and a user's kernel or heuristic in every process): those seconds are said apart, not
    counted as render time."""
    compiled = min(compiled, elapsed)
    rendering = elapsed - compiled
    note = f"{compiled:.1f} s compiling kernels (numba: a cold cache, or code of yours); "
    return (
        f"{n} iterations in {rendering:.2f} s ({rendering / n:.4f} s/iteration, "
        f"{n * pixels / max(rendering, 1e-9):,.0f} samples/s; "
        + (note if compiled >= 0.05 else "")
        + f"{total:.2f} s with set-up)"
        + (" [interrupted]" if interrupted else "")
    )


def technique_figure_path(techniques):
    """The PNG figure written beside the --techniques EXR."""
    return os.path.splitext(techniques)[0] + ".png"


def render_outputs(args):
    """[(what, path)] of every file `vmlab render` will write (vmlab/outputs.py checks them)."""
    out = [(flag, path) for flag, path in (("--output", args.output), ("--png", args.png)) if path]
    if args.techniques:
        out += [
            ("--techniques", args.techniques),
            ("--techniques' PNG figure", technique_figure_path(args.techniques)),
        ]
    if args.report:
        from .exp.report import ImageFiles

        out.append(("--report", args.report))
        # its data files: the page's folder of .js files, which the new page replaces or removes
        for d, _, files in os.walk(ImageFiles(args.report).folder):
            out += [
                ("--report's data files", os.path.join(d, f)) for f in files if f.endswith(".js")
            ]
    return out


def _check_render_args(args):
    """What can fail only after a long render is refused before it starts."""
    from .durable import check_writable
    from .scene.fields import Fields
    from .validate import positive_int, scheduler_address

    for flag, path in (
        ("--output", args.output),
        ("--png", args.png),
        ("--techniques", args.techniques),
        ("--report", args.report),
    ):
        if path:
            check_writable(path, flag)
    positive_int(args.chunk, "--chunk")
    # 2^64 is beyond any radiance an 8-bit preview could show; inf or nan would make every pixel 0
    Fields().number(args.exposure, "--exposure", lo=-MAX_EXPOSURE, hi=MAX_EXPOSURE)
    scheduler_address(args.scheduler)


def _bench(args):
    from .bench import ALGORITHMS, Baseline, format_table, run_bench

    algs = args.algorithms.split(",") if args.algorithms else list(ALGORITHMS)
    bad = [a for a in algs if a not in ALGORITHMS]
    if bad:
        raise VmlabError(
            f"--algorithms: unknown {', '.join(bad)}; allowed: {', '.join(ALGORITHMS)}"
        )
    try:
        res = [int(x) for x in args.resolutions.split(",")]
    except ValueError:
        raise VmlabError(
            f"--resolutions: expected comma-separated integers such as 256,512, got "
            f"{args.resolutions!r}"
        ) from None
    if args.iterations < 1 or (args.rounds or 1) < 1 or min(res) < 1:
        raise VmlabError("--iterations, --rounds and --resolutions must be positive")
    baseline = Baseline(args.baseline, args.baseline_resolution_flag) if args.baseline else None
    if args.baseline_resolution_flag and not baseline:
        raise VmlabError("--baseline-resolution-flag needs --baseline")
    if args.out:
        from .durable import check_writable
        from .outputs import check_outputs

        check_writable(args.out, "--out")
        check_outputs([("--out", args.out)], force=args.force)
    rec = run_bench(
        args.out,
        resolutions=res,
        algorithms=algs,
        iterations=args.iterations,
        mesh=not args.no_mesh,
        baseline=baseline,
        rounds=args.rounds,
        compile=not args.no_startup,
    )
    print(format_table(rec, stages=args.stages))
    if args.out:
        print(f"record: {args.out}")
    return 0


def _scenes(args):
    from .scene import builtin_scenes, load_scene

    for name in builtin_scenes():
        try:
            desc = load_scene(name).describe()
        except VmlabError as e:
            desc = f"error: {e}"
        print(f"{name:30s} {desc}")
    return 0


def _cache(args):
    from . import NUMBA_CACHE
    from .cachedir import cache_folders, prune_cache

    if args.prune:
        gone = prune_cache(NUMBA_CACHE, args.idle_hours * 3600.0)
        for path, size in gone:
            print(f"deleted {path} ({size / 1e6:.1f} MB)")
        freed = sum(size for _, size in gone)
        print(f"{len(gone)} folder(s) deleted, {freed / 1e6:.1f} MB freed")
        return 0
    print(f"numba kernel cache of this vmlab: {NUMBA_CACHE}")
    folders = cache_folders(NUMBA_CACHE)
    if not any(same for *_, same in folders):
        print("  (empty: nothing compiled yet)")
    for path, size, idle, same in folders:
        what = "this vmlab's kernels" if same else "other kernel sources"
        print(f"  {os.path.basename(path)}  {size / 1e6:8.1f} MB  written {_ago(idle)} ago  {what}")
    stale = [f for f in folders if not f[3]]
    if stale:
        print(
            f"{len(stale)} folder(s) of other kernel sources (older versions or checkouts), "
            f"{sum(f[1] for f in stale) / 1e6:.1f} MB: `vmlab cache --prune` deletes those idle "
            "for an hour"
        )
    return 0


def _ago(seconds):
    for unit, size in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{seconds / size:.0f} {unit}"
    return f"{seconds:.0f} s"


def _experiments(args):
    from .configs import EXPERIMENT_DIR, builtin_experiments
    from .exp.config import tomllib

    for name in builtin_experiments():
        with open(os.path.join(EXPERIMENT_DIR, name + ".toml"), "rb") as f:
            desc = " ".join(str(tomllib.load(f).get("description", "")).split())
        print(f"{name:16s} {desc if len(desc) <= 100 else desc[:97] + '...'}")
    print(f"(the files are in {EXPERIMENT_DIR}; copy one to change it)", file=sys.stderr)
    return 0


class _DefaultsHelp(argparse.ArgumentDefaultsHelpFormatter):
    """Shows the default of a flag that has one (what a None default means its help says)."""

    def _get_help_string(self, action):
        return action.help if action.default is None else super()._get_help_string(action)


def add_setting_flags(p):
    """A flag for each render setting, from its description (settings.SETTINGS)."""
    from .settings import SETTINGS

    g = p.add_argument_group("render settings (the fields of vmlab.settings.RenderSettings)")
    for s in SETTINGS:
        unset = f" (default: {s.unset})" if s.default is None and s.unset else ""
        g.add_argument(
            s.flag,
            type=s.type if s.type in (int, float) else None,
            default=s.default if s.flag_default is None else s.flag_default,
            help=s.describe(lambda o: o.flag) + unset,
        )


def add_force_flag(p):
    p.add_argument(
        "--force",
        action="store_true",
        help="replace existing output files that vmlab did not write (files it wrote, which "
        "say so inside, are replaced without it)",
    )


def add_xml_flags(p):
    p.add_argument(
        "--strict",
        action="store_true",
        help="Mitsuba XML: every warning (an unsupported plugin or "
        "parameter substituted or dropped) is an error",
    )
    p.add_argument(
        "-D",
        dest="define",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="Mitsuba XML: set the scene's parameter $NAME (overrides its <default>); repeatable",
    )


def _convert(args):
    from .scene.mitsuba_toml import convert

    if not args.scene.lower().endswith(".xml"):
        raise VmlabError(f"convert: expected a Mitsuba .xml scene, got {args.scene}")
    if not args.out.lower().endswith(".toml"):
        raise VmlabError(f"--out: expected a .toml path, got {args.out}")
    warnings = convert(args.scene, args.out, defines(args), args.strict, args.force)
    for w in warnings:
        print(f"vmlab: warning: {w}", file=sys.stderr)
    print(f"{args.out}: written ({len(warnings)} warnings)")
    return 0


def _check_import(args):
    from .scene.mitsuba_check import main as check_import

    return check_import(args.scene, defines(args), args.reference, args.strict)


def build_parser():
    from . import __version__

    p = argparse.ArgumentParser(
        prog="vmlab", description="VCM research testbed: render, dissect, measure."
    )
    p.add_argument("--version", action="version", version=f"vmlab {__version__}")
    p.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of an error (also accepted after the "
        "command, or set VMLAB_DEBUG=1)",
    )
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser(
        "render",
        help="render a scene with one algorithm",
        formatter_class=_DefaultsHelp,
    )
    add_setting_flags(r)
    g = r.add_mutually_exclusive_group()
    g.add_argument(
        "--iterations", type=int, help="iterations (one sample per pixel each); default 16"
    )
    g.add_argument("--time", type=float, help="render for this many seconds instead")
    r.add_argument("--output", help="EXR of the mean radiance")
    r.add_argument("--png", help="sRGB PNG preview")
    r.add_argument(
        "--exposure",
        type=float,
        default=0.0,
        help=f"PNG exposure in stops ([-{MAX_EXPOSURE}, {MAX_EXPOSURE}])",
    )
    r.add_argument(
        "--techniques",
        help="EXR of per-technique layers (weighted, unweighted, and the variance over "
        "iterations of each weighted contribution); a PNG figure beside",
    )
    r.add_argument(
        "--report",
        help="HTML page of the image and its technique layers (a viewer; files beside it)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--executor",
        default="local",
        choices=("local", "dask"),
        help="local: this process, all cores; dask: chunks of iterations on a dask cluster",
    )
    r.add_argument(
        "--scheduler", help="dask scheduler address (tcp://host:8786); default: a LocalCluster"
    )
    r.add_argument(
        "--workers", type=int, default=None, help="LocalCluster worker processes (default 2)"
    )
    r.add_argument(
        "--chunk", type=int, help="iterations per dask task (default: a quarter per worker)"
    )
    r.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="memory a render may need (e.g. 64G, or off); default: "
        "the memory available now (renders that cannot fit are refused before they start)",
    )
    r.set_defaults(func=_render)
    add_xml_flags(r)
    add_force_flag(r)
    c = sub.add_parser(
        "convert", help="write a Mitsuba XML scene as the equivalent vmlab TOML scene"
    )
    c.add_argument("scene", metavar="SCENE.xml")
    c.add_argument(
        "--out",
        required=True,
        metavar="SCENE.toml",
        help="the TOML file (a serialized mesh is written beside it as a PLY file)",
    )
    add_xml_flags(c)
    add_force_flag(c)
    c.set_defaults(func=_convert)
    k = sub.add_parser(
        "check-import",
        help="compare vmlab's import of a Mitsuba XML scene with Mitsuba 3's own loader, "
        "value by value (exit status 1 on a disagreement)",
    )
    k.add_argument("scene", metavar="SCENE.xml")
    k.add_argument(
        "--reference",
        metavar="MITSUBA3.xml",
        help="the file Mitsuba 3 loads (default: SCENE.xml; for a 0.x scene, its 3.x twin)",
    )
    add_xml_flags(k)
    k.set_defaults(func=_check_import)

    b = sub.add_parser(
        "bench",
        help="benchmark every algorithm (seconds per iteration, rays/s, profile, memory)",
        formatter_class=_DefaultsHelp,
    )
    b.add_argument("--out", default="bench.json", help="JSON record of the run")
    b.add_argument("--resolutions", default="256,512")
    b.add_argument("--algorithms", help="comma-separated subset of pt,lt,ppm,bpm,bpt,vcm")
    b.add_argument(
        "--iterations",
        type=int,
        default=6,
        help="timed iterations per configuration (vmlab: median; baseline: wall time / iterations)",
    )
    b.add_argument("--no-mesh", action="store_true", help="skip the 1.3M-triangle mesh scene")
    b.add_argument(
        "--baseline",
        metavar="PATH",
        help="a SmallVCM binary you built: run side by side, interleaved",
    )
    b.add_argument(
        "--baseline-resolution-flag",
        metavar="FLAG",
        help="option of a patched baseline that sets the resolution (FLAG N); write it as =FLAG, "
        "e.g. --baseline-resolution-flag=-r; without it the baseline runs at 512 only",
    )
    b.add_argument(
        "--rounds",
        type=int,
        help="rounds per configuration, best kept (default 2 with --baseline, else 1)",
    )
    b.add_argument(
        "--no-startup", action="store_true", help="skip the cold/warm start-up measurement"
    )
    b.add_argument(
        "--stages",
        action="store_true",
        help="print each configuration's stage kernels: seconds, closest-hit and occlusion rays "
        "and ray fraction per iteration (the JSON record has them always)",
    )
    add_force_flag(b)
    b.set_defaults(func=_bench)

    s = sub.add_parser("scenes", help="list the built-in scenes")
    s.set_defaults(func=_scenes)
    s = sub.add_parser(
        "experiments", help="list the shipped experiment configs (`vmlab experiment NAME` runs one)"
    )
    s.set_defaults(func=_experiments)
    s = sub.add_parser(
        "cache",
        help="show the numba kernel cache's folders (one per version of vmlab's kernel sources); "
        "--prune deletes those of other versions",
    )
    s.add_argument(
        "--prune",
        action="store_true",
        help="delete the folders of other kernel sources idle for --idle-hours",
    )
    s.add_argument(
        "--idle-hours",
        type=float,
        default=1.0,
        help="with --prune: only folders nothing wrote to for this long (default 1; 0: all)",
    )
    s.set_defaults(func=_cache)
    try:
        from .exp import cli as exp_cli
    except ImportError:
        exp_cli = None
    if exp_cli is not None and hasattr(exp_cli, "register"):
        exp_cli.register(sub)
    return p


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("VMLAB_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]  # anywhere on the line, not only before the command
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "command", None) == "render" and args.iterations is None and args.time is None:
        args.iterations = 16
    return guard.run(args.func, args, debug)


if __name__ == "__main__":
    sys.exit(main())
