"""Experiment configs: a TOML file -> a validated, fully resolved `ExperimentConfig`.

docs/experiments.md is the reference for every key. In short:

    name, description, scenes, resolution, max_length, repetitions, seed, warmup, time_basis
    [checkpoints]   iterations = [...] | powers_of_two = [lo, hi] | time = [seconds, ...]
    [[methods]]     name, label, checkpoints, + the render settings (settings.SETTINGS)
    [reference]     algorithm, iterations, seed, chunks, cache, file, files, noise_floor,
                    + the render settings
    [masks.NAME]    rect = [x0, y0, x1, y1] (pixels) | rect_fraction = [...]; scenes = [...]
    [metrics]       rel_epsilon, floor_factor, trim
    [fit]           octaves, window, bootstrap, confidence, seed, exclude_near_floor, estimator,
                    groups, local_octaves
    [plots]         enabled, formats, exposure, inset

Any method setting given as a list is a sweep: the method expands into the cartesian
product of its lists (for `techniques`, a list of lists is a sweep, a list of names a subset).
Every error is a `VmlabError` naming the file and the key.
"""

import itertools
import math
import os
import re
from dataclasses import dataclass, field

from ..engine.params import TECHNIQUES, merges, merging_only
from ..errors import VmlabError
from ..scene.fields import Fields, subkey
from ..settings import DEFAULT_MAX_LENGTH, MAX_TECHNIQUE_LAYERS, SETTING, SETTINGS
from .clock import BASES as TIME_BASES

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ALGORITHMS = SETTING["algorithm"].choices  # the engine's table decides what each method is
CHECKPOINT_KINDS = ("iterations", "powers_of_two", "time")
PLOT_FORMATS = ("png", "pdf", "svg")
ESTIMATORS = (
    "mean",
    "median-of-means",
)  # fit.estimator: how the per-repetition MSEs make the fitted MSE

# The render settings a method sets, in the order they are written and swept (settings.py).
METHOD_SETTINGS = tuple(s.name for s in SETTINGS if s.key)
METHOD_KEYS = ("name", "label", "checkpoints") + METHOD_SETTINGS
METHOD_DEFAULTS = {s.name: s.default for s in SETTINGS if s.key}  # None: the renderer's default
# settings kept in a method's (and the reference's) settings only where they differ from these
# defaults, so runs and references made before the settings existed keep their fingerprints
OPTIONAL_DEFAULTS = {s.name: s.default for s in SETTINGS if s.key and s.optional}


def _drop_defaults(settings):
    return {
        k: v for k, v in settings.items() if k not in OPTIONAL_DEFAULTS or v != OPTIONAL_DEFAULTS[k]
    }


TOP_KEYS = (
    "name",
    "description",
    "scenes",
    "resolution",
    "max_length",
    "repetitions",
    "seed",
    "warmup",
    "time_basis",
    "checkpoints",
    "methods",
    "reference",
    "masks",
    "metrics",
    "fit",
    "plots",
    "technique_images",
)
REFERENCE_KEYS = ("algorithm", "iterations", "seed", "chunks", "cache", "file", "files")
REFERENCE_KEYS += ("noise_floor",) + tuple(k for k in METHOD_SETTINGS if k != "algorithm")
MASK_KEYS = ("rect", "rect_fraction", "scenes")
METRICS_KEYS = ("rel_epsilon", "floor_factor", "trim")
FIT_KEYS = (
    "octaves",
    "window",
    "bootstrap",
    "confidence",
    "seed",
    "exclude_near_floor",
    "estimator",
    "groups",
    "local_octaves",
)
PLOTS_KEYS = ("enabled", "formats", "exposure", "inset")
TECHNIQUE_IMAGES_KEYS = ("iterations", "max_length")

DEFAULT_REFERENCE_SEED = 1_000_003  # far from the repetition seeds 1, 2, ...
DEFAULT_CACHE = os.path.join("runs", ".references")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+=-]*$")
MASK_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


# ----------------------------------------------------------------------------------------------
# resolved config objects


@dataclass(frozen=True)
class Checkpoints:
    kind: str  # "iterations" or "time"
    values: tuple  # strictly increasing ints (iterations) or floats (seconds)

    def label(self, v):
        return f"N={v}" if self.kind == "iterations" else f"t={v:g}s"


@dataclass(frozen=True)
class Method:
    name: str
    label: str
    # METHOD_SETTINGS -> value (None: the renderer's default; OPTIONAL_DEFAULTS only where set)
    settings: dict
    checkpoints: Checkpoints
    swept: tuple = ()  # names of the settings that came from a sweep

    @property
    def algorithm(self):
        return self.settings["algorithm"]

    @property
    def merging_only(self):
        """Every path is a merge, so the Knaus-Zwicker rate applies (engine.params.merging_only)."""
        return merging_only(self.settings["algorithm"], self.settings["techniques"])

    @property
    def uses_merging(self):
        return merges(self.settings["algorithm"], self.settings["techniques"])

    def render_kwargs(self):
        """Keyword arguments for vmlab.render.Renderer (besides scene, resolution and seed)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.settings.items()}


@dataclass(frozen=True)
class Mask:
    name: str
    rect: tuple  # (x0, y0, x1, y1) pixels, x1/y1 exclusive, row 0 = top
    scenes: tuple = ()  # empty: every scene


@dataclass(frozen=True)
class SceneEntry:
    key: str  # short name used in folders, tables and plots
    spec: str  # built-in name or absolute path, as given to the renderer
    path: str  # path of the scene TOML (None when not checked)


@dataclass
class ReferenceConfig:
    algorithm: str = "vcm"
    iterations: int = 4096
    seed: int = DEFAULT_REFERENCE_SEED
    chunks: int = 8
    cache: str = DEFAULT_CACHE
    files: dict = field(default_factory=dict)  # scene key -> EXR path
    noise_floor: float = None  # for given files without a variance layer
    settings: dict = field(default_factory=dict)  # METHOD_SETTINGS except algorithm -> value


@dataclass
class FitConfig:
    octaves: float = 4.0
    window: tuple = None
    bootstrap: int = 2000
    confidence: float = 0.95
    seed: int = 0
    exclude_near_floor: bool = False
    estimator: str = "mean"
    groups: int = 8  # median-of-means: groups of repetitions
    local_octaves: float = (
        None  # local slopes over sliding windows this many octaves wide (None: none)
    )


@dataclass
class PlotConfig:
    enabled: bool = True
    formats: tuple = ("png", "pdf")
    exposure: float = 0.0
    inset: str = None


@dataclass
class TechniqueImages:
    """[technique_images]: after the sweep, one render of each (scene, method) with per-technique
    layers (weighted, unweighted and their variance over iterations; `vmlab render
    --techniques`)."""

    iterations: int
    max_length: int = SETTING["technique_layers"].flag_default  # as `vmlab render`'s


@dataclass
class ExperimentConfig:
    file: str
    name: str
    description: str
    scenes: list
    resolution: tuple
    max_length: int
    repetitions: int
    seed: int
    warmup: bool
    checkpoints: Checkpoints
    methods: list
    reference: ReferenceConfig
    masks: list
    rel_epsilon: float = 0.01
    floor_factor: float = 4.0
    trim: float = 0.01
    fit: FitConfig = field(default_factory=FitConfig)
    plots: PlotConfig = field(default_factory=PlotConfig)
    time_basis: str = (
        "cpu"  # clock of time checkpoints, efficiency and error-against-time (clock.py)
    )
    technique_images: TechniqueImages = None

    def scene(self, key):
        for s in self.scenes:
            if s.key == key:
                return s
        raise KeyError(key)

    def method(self, name):
        for m in self.methods:
            if m.name == name:
                return m
        raise KeyError(name)

    def masks_for(self, scene_key):
        return [m for m in self.masks if not m.scenes or scene_key in m.scenes]

    def seeds(self):
        return [self.seed + r for r in range(self.repetitions)]


# ----------------------------------------------------------------------------------------------
# validation helpers


def _check_seed(c, seed, key, repetitions_after=0):
    from ..validate import seed as check

    try:
        check(seed, key, repetitions_after)
    except VmlabError as e:
        c.fail(key, str(e).split(": ", 1)[1])


# ----------------------------------------------------------------------------------------------
# method settings


def _setting(c, name, v, key):
    """Validate one (non-sweep) value of a method setting; returns the normalized value."""
    if name == "techniques":  # an array of names here, where the flag takes "nee,merge"
        c.array(v, key)
        seen = []
        for i, t in enumerate(v):
            c.string(t, f"{key}[{i}]", TECHNIQUES)
            if t in seen:
                c.fail(f"{key}[{i}]", f"technique {t!r} listed twice")
            seen.append(t)
        return tuple(t for t in TECHNIQUES if t in seen)
    return SETTING[name].check(c, v, key)


def _is_sweep(name, v):
    if not isinstance(v, list):
        return False
    if name == "techniques":
        return bool(v) and all(isinstance(x, list) for x in v)
    return True


def _fmt_value(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, tuple):
        return "+".join(v)
    return str(v)


def _checkpoints(c, v, key):
    c.table(v, key, CHECKPOINT_KINDS)
    given = [k for k in CHECKPOINT_KINDS if k in v]
    if len(given) != 1:
        c.fail(key, "give exactly one of " + ", ".join(CHECKPOINT_KINDS))
    kind = given[0]
    k = subkey(key, kind)
    if kind == "powers_of_two":
        arr = c.array(v[kind], k)
        if len(arr) != 2:
            c.fail(k, f"expected [lowest, highest] exponents, got {arr!r}")
        lo, hi = (c.integer(x, k, lo=0) for x in arr)
        if hi < lo or hi > 40:
            c.fail(k, f"expected 0 <= lowest <= highest <= 40, got {arr!r}")
        return Checkpoints("iterations", tuple(2**e for e in range(lo, hi + 1)))
    arr = c.array(v[kind], k)
    if kind == "iterations":
        vals = tuple(c.integer(x, f"{k}[{i}]", lo=1) for i, x in enumerate(arr))
    else:
        vals = tuple(c.number(x, f"{k}[{i}]", lo=0, lo_open=True) for i, x in enumerate(arr))
    for i in range(1, len(vals)):
        if vals[i] <= vals[i - 1]:
            c.fail(
                f"{k}[{i}]", f"checkpoints must increase strictly, got {vals[i - 1]} then {vals[i]}"
            )
    return Checkpoints(kind, vals)


def _expand_method(c, m, i, default_checkpoints):
    key = f"methods[{i}]"
    c.table(m, key, METHOD_KEYS)
    if "algorithm" not in m:
        c.fail(subkey(key, "algorithm"), f"missing required key; allowed: {', '.join(ALGORITHMS)}")
    checkpoints = (
        _checkpoints(c, m["checkpoints"], subkey(key, "checkpoints"))
        if "checkpoints" in m
        else default_checkpoints
    )
    axes = []  # (setting, [values]) in file order
    fixed = {}
    for name in m:
        if name not in METHOD_SETTINGS:
            continue
        v = m[name]
        k = subkey(key, name)
        if _is_sweep(name, v):
            c.array(v, k)
            vals = [_setting(c, name, x, f"{k}[{j}]") for j, x in enumerate(v)]
            for j in range(len(vals)):
                if vals[j] in vals[:j]:
                    c.fail(f"{k}[{j}]", f"value {v[j]!r} listed twice in the sweep")
            axes.append((name, vals))
        else:
            fixed[name] = _setting(c, name, v, k)
    name_t = m.get("name")
    if name_t is not None:
        c.string(name_t, subkey(key, "name"))
    label_t = m.get("label")
    if label_t is not None:
        c.string(label_t, subkey(key, "label"))
    out = []
    for combo in itertools.product(*[vals for _, vals in axes]):
        swept = dict(zip((n for n, _ in axes), combo))
        full = {k: swept.get(k, fixed.get(k, METHOD_DEFAULTS[k])) for k in METHOD_SETTINGS}
        settings = _drop_defaults(full)
        fmt = {
            k: _fmt_value(v) for k, v in full.items() if v is not None
        }  # {mis} names the default too

        def render(template, what, fmt=fmt):
            try:
                return template.format(**fmt)
            except (KeyError, IndexError, ValueError) as e:
                c.fail(
                    subkey(key, what),
                    f"bad placeholder {e} in {template!r}; allowed: "
                    + ", ".join("{" + k + "}" for k in fmt),
                )

        if name_t is None:
            name = settings["algorithm"] if "algorithm" not in swept else ""
            suffix = "-".join(
                f"{n}{_fmt_value(v)}" if n != "algorithm" else str(v) for n, v in swept.items()
            )
            name = "-".join(p for p in (name, suffix) if p)
        elif "{" in name_t:
            name = render(name_t, "name")
        else:
            name = name_t + "".join(
                f"-{n}{_fmt_value(v)}" if n != "algorithm" else f"-{v}" for n, v in swept.items()
            )
        if not NAME_RE.match(name):
            c.fail(
                subkey(key, "name"),
                f"method name {name!r} may hold only letters, digits and . _ + = -",
            )
        label = render(label_t, "label") if label_t is not None else name
        out.append(Method(name, label, settings, checkpoints, tuple(swept)))
    return out


# ----------------------------------------------------------------------------------------------
# the whole file


def _scene_entries(c, v, check_files):
    if isinstance(v, str):
        v = [v]
    c.array(v, "scenes")
    out = []
    for i, s in enumerate(v):
        k = f"scenes[{i}]"
        c.string(s, k)
        path = None
        spec = s
        if check_files:
            from ..scene import resolve_scene_path

            try:
                path = os.path.abspath(resolve_scene_path(s))
            except VmlabError as e:
                c.fail(k, str(e))
            if os.path.isfile(s):  # a path: keep it absolute so the run does not depend on the cwd
                spec = path
        is_path = s.endswith(".toml") or os.sep in s or "/" in s
        skey = os.path.splitext(os.path.basename(s))[0] if is_path else s
        if not NAME_RE.match(skey):
            c.fail(k, f"scene name {skey!r} may hold only letters, digits and . _ + = -")
        if any(e.key == skey for e in out):
            c.fail(k, f"scene {skey!r} listed twice")
        out.append(SceneEntry(skey, spec, path))
    return out


def _reference(c, v, scenes, max_length, check_files):
    r = ReferenceConfig()
    if v is None:
        v = {}
    c.table(v, "reference", REFERENCE_KEYS)
    if "algorithm" in v:
        r.algorithm = _setting(c, "algorithm", v["algorithm"], "reference.algorithm")
    if "iterations" in v:
        r.iterations = c.integer(v["iterations"], "reference.iterations", lo=2)
    if "seed" in v:
        r.seed = c.integer(v["seed"], "reference.seed", lo=0)
        _check_seed(c, r.seed, "reference.seed")
    if "chunks" in v:
        r.chunks = c.integer(v["chunks"], "reference.chunks", lo=2)
    if r.chunks > r.iterations:
        c.fail(
            "reference.chunks", f"must be <= reference.iterations ({r.iterations}), got {r.chunks}"
        )
    if "cache" in v:
        r.cache = c.string(v["cache"], "reference.cache")
    if "noise_floor" in v:
        r.noise_floor = c.number(v["noise_floor"], "reference.noise_floor", lo=0)
    keys = [s.key for s in scenes]
    if "file" in v and "files" in v:
        c.fail("reference", "give 'file' (one scene) or 'files' (a table scene = path), not both")
    if "file" in v:
        if len(scenes) != 1:
            c.fail(
                "reference.file",
                f"one file for {len(scenes)} scenes; use [reference.files] with keys "
                + ", ".join(keys),
            )
        r.files = {keys[0]: c.string(v["file"], "reference.file")}
    if "files" in v:
        c.table(v["files"], "reference.files", keys)
        r.files = {k: c.string(p, f"reference.files.{k}") for k, p in v["files"].items()}
    for k, p in list(r.files.items()):
        if check_files:
            if not os.path.isfile(p):
                c.fail(
                    f"reference.files.{k}" if "files" in v else "reference.file",
                    f"{p}: file not found",
                )
            r.files[k] = os.path.abspath(p)
    for name in REFERENCE_KEYS:
        if name in METHOD_SETTINGS and name != "algorithm" and name in v:
            val = v[name]
            if _is_sweep(name, val):
                c.fail(f"reference.{name}", "a reference cannot be swept; give one value")
            r.settings[name] = _setting(c, name, val, f"reference.{name}")
    s = {**METHOD_DEFAULTS, "max_length": max_length, **r.settings}
    r.settings = _drop_defaults({k: s[k] for k in METHOD_SETTINGS if k != "algorithm"})
    return r


def _masks(c, v, scenes, resolution):
    if v is None:
        return []
    c.table(v, "masks", list(v))
    w, h = resolution
    out = []
    keys = [s.key for s in scenes]
    for name, m in v.items():
        key = f"masks.{name}"
        if not MASK_RE.match(name) or name == "all":
            c.fail(
                key,
                "mask names start with a letter and hold only letters, digits and _ ('all' is the "
                "whole image)",
            )
        c.table(m, key, MASK_KEYS)
        if ("rect" in m) == ("rect_fraction" in m):
            c.fail(
                key,
                "give exactly one of 'rect' (pixels) or 'rect_fraction' (fractions of the image)",
            )
        if "rect" in m:
            arr = c.array(m["rect"], f"{key}.rect")
            if len(arr) != 4:
                c.fail(f"{key}.rect", f"expected [x0, y0, x1, y1], got {arr!r}")
            x0, y0, x1, y1 = (c.integer(x, f"{key}.rect", lo=0) for x in arr)
            if not (x0 < x1 <= w and y0 < y1 <= h):
                c.fail(
                    f"{key}.rect",
                    f"need 0 <= x0 < x1 <= {w} and 0 <= y0 < y1 <= {h} (x1, y1 exclusive), "
                    f"got {arr!r}",
                )
        else:
            arr = c.array(m["rect_fraction"], f"{key}.rect_fraction")
            if len(arr) != 4:
                c.fail(f"{key}.rect_fraction", f"expected [x0, y0, x1, y1], got {arr!r}")
            f = [c.number(x, f"{key}.rect_fraction", lo=0, hi=1) for x in arr]
            if not (f[0] < f[2] and f[1] < f[3]):
                c.fail(f"{key}.rect_fraction", f"need x0 < x1 and y0 < y1, got {arr!r}")
            x0, y0 = int(math.floor(f[0] * w)), int(math.floor(f[1] * h))
            x1, y1 = max(x0 + 1, int(math.ceil(f[2] * w))), max(y0 + 1, int(math.ceil(f[3] * h)))
            x1, y1 = min(x1, w), min(y1, h)
        sc = ()
        if "scenes" in m:
            arr = c.array(m["scenes"], f"{key}.scenes")
            sc = tuple(c.string(s, f"{key}.scenes", keys) for s in arr)
        out.append(Mask(name, (x0, y0, x1, y1), sc))
    return out


def load_config(path, check_files=True):
    """Parse and validate an experiment TOML file. `check_files=False` skips the scene and
    reference file checks (for reading a run folder on another machine)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise VmlabError(f"{path}: experiment config not found")
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise VmlabError(f"{path}: not valid TOML: {e}") from None
    return build_config(doc, path, check_files=check_files)


def build_config(doc, file="<config>", check_files=True):
    c = Fields(file)
    c.table(doc, "", TOP_KEYS)
    for req in ("scenes", "checkpoints", "methods"):
        if req not in doc:
            c.fail(req, "missing required key")
    stem = os.path.splitext(os.path.basename(file))[0]
    name = c.string(doc.get("name", stem if NAME_RE.match(stem) else "experiment"), "name")
    if not NAME_RE.match(name):
        c.fail("name", f"{name!r} may hold only letters, digits and . _ + = -")
    description = c.string(doc.get("description", ""), "description")
    scenes = _scene_entries(c, doc["scenes"], check_files)
    res = doc.get("resolution", 64)
    if isinstance(res, list):
        if len(res) != 2:
            c.fail("resolution", f"expected WIDTH or [WIDTH, HEIGHT], got {res!r}")
        resolution = tuple(c.integer(x, "resolution", lo=1) for x in res)
    else:
        n = c.integer(res, "resolution", lo=1)
        resolution = (n, n)
    max_length = c.integer(
        doc.get("max_length", DEFAULT_MAX_LENGTH), "max_length", lo=1, hi=SETTING["max_length"].hi
    )
    repetitions = c.integer(doc.get("repetitions", 4), "repetitions", lo=1)
    seed = c.integer(doc.get("seed", 1), "seed", lo=0)
    _check_seed(c, seed, "seed", repetitions - 1)
    warmup = c.boolean(doc.get("warmup", True), "warmup")
    time_basis = c.string(doc.get("time_basis", "cpu"), "time_basis", TIME_BASES)
    checkpoints = _checkpoints(c, doc["checkpoints"], "checkpoints")

    methods_doc = doc["methods"]
    if isinstance(methods_doc, dict):
        c.fail("methods", "expected an array of tables [[methods]]")
    c.array(methods_doc, "methods")
    methods = []
    for i, m in enumerate(methods_doc):
        for meth in _expand_method(c, m, i, checkpoints):
            if meth.settings["max_length"] is None:
                meth.settings["max_length"] = max_length
            if meth.settings["light_paths"] is None:
                meth.settings["light_paths"] = resolution[0] * resolution[1]
            if any(o.name == meth.name for o in methods):
                c.fail(
                    f"methods[{i}].name",
                    f"two methods are named {meth.name!r}; give distinct names "
                    "(placeholders like {alpha} name swept values)",
                )
            methods.append(meth)

    reference = _reference(c, doc.get("reference"), scenes, max_length, check_files)
    if reference.settings["light_paths"] is None:
        reference.settings["light_paths"] = resolution[0] * resolution[1]
    seeds = set(range(seed, seed + repetitions))
    rendered = [s.key for s in scenes if s.key not in reference.files]
    if rendered and reference.seed in seeds:
        c.fail(
            "reference.seed",
            f"{reference.seed} is also a repetition seed ({seed}..{seed + repetitions - 1}); "
            "the reference must be independent of the runs it measures",
        )
    masks = _masks(c, doc.get("masks"), scenes, resolution)

    metrics = c.table(doc.get("metrics", {}), "metrics", METRICS_KEYS)
    rel_eps = c.number(metrics.get("rel_epsilon", 0.01), "metrics.rel_epsilon", lo=0, lo_open=True)
    floor_factor = c.number(metrics.get("floor_factor", 4.0), "metrics.floor_factor", lo=1)
    trim = c.number(metrics.get("trim", 0.01), "metrics.trim", lo=0, hi=0.5, hi_open=True)

    fd = c.table(doc.get("fit", {}), "fit", FIT_KEYS)
    fit = FitConfig()
    if "octaves" in fd:
        fit.octaves = c.number(fd["octaves"], "fit.octaves", lo=0, lo_open=True)
    if "window" in fd:
        arr = c.array(fd["window"], "fit.window")
        if len(arr) != 2:
            c.fail("fit.window", f"expected [lowest, highest] checkpoint, got {arr!r}")
        lo, hi = (c.number(x, "fit.window", lo=0, lo_open=True) for x in arr)
        if hi <= lo:
            c.fail("fit.window", f"need lowest < highest, got {arr!r}")
        fit.window = (lo, hi)
    if "bootstrap" in fd:
        fit.bootstrap = c.integer(fd["bootstrap"], "fit.bootstrap", lo=0)
    if "confidence" in fd:
        fit.confidence = c.number(
            fd["confidence"], "fit.confidence", lo=0, hi=1, lo_open=True, hi_open=True
        )
    if "seed" in fd:
        fit.seed = c.integer(fd["seed"], "fit.seed", lo=0)
    if "exclude_near_floor" in fd:
        fit.exclude_near_floor = c.boolean(fd["exclude_near_floor"], "fit.exclude_near_floor")
    if "estimator" in fd:
        fit.estimator = c.string(fd["estimator"], "fit.estimator", ESTIMATORS)
    if "groups" in fd:
        if fit.estimator != "median-of-means":
            c.fail("fit.groups", 'applies only to estimator = "median-of-means"')
        fit.groups = c.integer(fd["groups"], "fit.groups", lo=2)
    if "local_octaves" in fd:
        fit.local_octaves = c.number(fd["local_octaves"], "fit.local_octaves", lo=0, lo_open=True)
    if fit.estimator == "median-of-means" and repetitions < 2 * fit.groups:
        c.fail(
            "fit.groups" if "groups" in fd else "fit.estimator",
            f"median-of-means with {fit.groups} groups needs at least {2 * fit.groups} repetitions "
            f"(two per group), got {repetitions}",
        )

    pd = c.table(doc.get("plots", {}), "plots", PLOTS_KEYS)
    plots = PlotConfig()
    if "enabled" in pd:
        plots.enabled = c.boolean(pd["enabled"], "plots.enabled")
    if "formats" in pd:
        arr = c.array(pd["formats"], "plots.formats")
        plots.formats = tuple(c.string(x, "plots.formats", PLOT_FORMATS) for x in arr)
    if "exposure" in pd:
        plots.exposure = c.number(pd["exposure"], "plots.exposure", lo=-64, hi=64)  # as --exposure
    if "inset" in pd:  # one mask name, or a list of them (one inset row each)
        names = [m.name for m in masks]
        v = pd["inset"]
        plots.inset = (
            (c.string(v, "plots.inset", names),)
            if isinstance(v, str)
            else tuple(c.string(x, "plots.inset", names) for x in c.array(v, "plots.inset"))
        )

    technique_images = None
    if "technique_images" in doc:
        td = c.table(doc["technique_images"], "technique_images", TECHNIQUE_IMAGES_KEYS)
        if "iterations" not in td:
            c.fail(
                "technique_images.iterations", "missing (iterations of each per-technique render)"
            )
        technique_images = TechniqueImages(
            iterations=c.integer(td["iterations"], "technique_images.iterations", lo=1),
            max_length=c.integer(
                td.get("max_length", TechniqueImages.max_length),
                "technique_images.max_length",
                lo=1,
            ),
        )
        if technique_images.max_length > MAX_TECHNIQUE_LAYERS:
            c.fail(
                "technique_images.max_length",
                f"at most {MAX_TECHNIQUE_LAYERS} (each path length k adds 2k "
                f"layers), got {technique_images.max_length}",
            )

    return ExperimentConfig(
        file=file,
        name=name,
        description=description,
        scenes=scenes,
        resolution=resolution,
        max_length=max_length,
        repetitions=repetitions,
        seed=seed,
        warmup=warmup,
        checkpoints=checkpoints,
        methods=methods,
        reference=reference,
        masks=masks,
        rel_epsilon=rel_eps,
        floor_factor=floor_factor,
        trim=trim,
        fit=fit,
        plots=plots,
        time_basis=time_basis,
        technique_images=technique_images,
    )


# ----------------------------------------------------------------------------------------------
# writing the resolved config back as TOML (it is itself a valid config with the same meaning)


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        r = repr(v)
        return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def _toml_key(k):
    return k if re.match(r"^[A-Za-z0-9_-]+$", k) else _toml_value(k)


def _checkpoints_doc(cp):
    return {cp.kind: list(cp.values)}


def resolved_doc(cfg):
    """The config as a plain dict with every default filled in and every sweep expanded."""
    doc = dict(
        name=cfg.name,
        description=cfg.description,
        scenes=[s.spec for s in cfg.scenes],
        resolution=list(cfg.resolution),
        max_length=cfg.max_length,
        repetitions=cfg.repetitions,
        seed=cfg.seed,
        warmup=cfg.warmup,
        time_basis=cfg.time_basis,
        checkpoints=_checkpoints_doc(cfg.checkpoints),
    )
    methods = []
    for m in cfg.methods:
        md = dict(name=m.name, label=m.label)
        md.update(
            {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in m.settings.items()
                if v is not None
            }
        )
        if m.checkpoints != cfg.checkpoints:
            md["checkpoints"] = _checkpoints_doc(m.checkpoints)
        methods.append(md)
    doc["methods"] = methods
    r = cfg.reference
    rd = dict(
        algorithm=r.algorithm, iterations=r.iterations, seed=r.seed, chunks=r.chunks, cache=r.cache
    )
    rd.update(
        {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in r.settings.items()
            if v is not None
        }
    )
    if r.noise_floor is not None:
        rd["noise_floor"] = r.noise_floor
    if r.files:
        rd["files"] = dict(r.files)
    doc["reference"] = rd
    if cfg.masks:
        doc["masks"] = {
            m.name: dict(rect=list(m.rect), **({"scenes": list(m.scenes)} if m.scenes else {}))
            for m in cfg.masks
        }
    doc["metrics"] = dict(rel_epsilon=cfg.rel_epsilon, floor_factor=cfg.floor_factor, trim=cfg.trim)
    f = cfg.fit
    fd = dict(
        octaves=f.octaves,
        bootstrap=f.bootstrap,
        confidence=f.confidence,
        seed=f.seed,
        exclude_near_floor=f.exclude_near_floor,
        estimator=f.estimator,
    )
    if f.estimator == "median-of-means":
        fd["groups"] = f.groups
    if f.local_octaves is not None:
        fd["local_octaves"] = f.local_octaves
    if f.window is not None:
        fd["window"] = list(f.window)
    doc["fit"] = fd
    p = cfg.plots
    pd = dict(enabled=p.enabled, formats=list(p.formats), exposure=p.exposure)
    if p.inset is not None:
        pd["inset"] = list(p.inset)
    doc["plots"] = pd
    if cfg.technique_images is not None:
        doc["technique_images"] = dict(
            iterations=cfg.technique_images.iterations, max_length=cfg.technique_images.max_length
        )
    return doc


def dumps_toml(doc, header=""):
    """A small TOML writer for nested dicts of scalars/arrays, tables and arrays of tables."""
    lines = [header.rstrip()] if header else []

    def scalars(d):
        for k, v in d.items():
            if not isinstance(v, dict) and not (
                isinstance(v, list) and v and isinstance(v[0], dict)
            ):
                lines.append(f"{_toml_key(k)} = {_toml_value(v)}")

    def tables(d, prefix):
        for k, v in d.items():
            name = f"{prefix}{_toml_key(k)}"
            if isinstance(v, dict):
                lines.append("")
                lines.append(f"[{name}]")
                scalars(v)
                tables(v, name + ".")
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append("")
                    lines.append(f"[[{name}]]")
                    scalars(item)
                    tables(item, name + ".")

    scalars(doc)
    tables(doc, "")
    return "\n".join(lines) + "\n"


def resolved_toml(cfg):
    return dumps_toml(
        resolved_doc(cfg),
        header="# Fully resolved experiment config, written by vmlab "
        "(every default filled in, every sweep expanded).\n",
    )
