"""`RenderSettings`: everything that determines a render, declared and validated once.

Each field is declared once, with its type, default, range and help text (`setting`); `SETTINGS`
describes them, and from it come the `vmlab render` flags (cli.py), the experiment config's method
and reference keys (exp/config.py), the key table of docs/experiments.md
(tools/experiment_keys.py) and the checks below, whose errors name the flag.

A frozen value: the Renderer takes one and exposes it, the CLI, the Dask render executor
and the experiment layer build one, and `render.cached_renderer` keys its cache on it.
Iteration i of a render depends only on (settings, i).
"""

import functools
import os
from dataclasses import dataclass, field, fields, replace

import numpy as np

from . import validate
from .engine.params import (
    ALGORITHMS,
    MIS_CORRELATION,
    MIS_FULL,
    MIS_MODES,
    MIS_RECURSIVE,
    RADIUS_MODES,
    SCHEDULES,
    TECHNIQUES,
    resolve_techniques,
)
from .errors import VmlabError
from .extend import is_reference
from .extend.heuristics import normalise_reference
from .extend.kernels import MERGE_KERNELS, merge_kernel
from .extend.kernels import normalise_reference as normalise_kernel
from .extend.schedules import keeps_state
from .extend.schedules import normalise_reference as normalise_schedule
from .film import FILTER_SPECS, parse_filter
from .scene import load_scene, resolve_scene_path
from .scene.fields import MAX_PATH_LENGTH, Fields

MAX_TECHNIQUE_LAYERS = 12  # each path length k adds 2k layers
# Upper bounds where a larger value could never finish or overflows: max_length (fields.py says
# why), mis_beta: the MIS weights raise densities and the merging factor pi r^2 N to mis_beta,
# which under- or overflow float64 for exponents in the hundreds (mis_beta 1000 ended vcm on
# cbox-glossy-spheres-point with a ZeroDivisionError in the light pass); beyond a few the power
# heuristic is the maximum heuristic already (Veach 1997, sec. 9.2.4)
MAX_MIS_BETA = 8.0
# algorithms whose weights the non-recursive MIS evaluates: MIS over the bidirectional integrator's
# techniques
CORRELATION_ALGORITHMS = {
    a: spec["integrator"] == "bidirectional" and not spec.get("ppm")
    for a, spec in ALGORITHMS.items()
}
# when neither the user nor the scene says
DEFAULT_RESOLUTION, DEFAULT_MAX_LENGTH = (256, 256), 10


@dataclass(frozen=True)
class Setting:
    """One render setting as it appears everywhere: the RenderSettings field `name` of `type`
    (int, float, str; else a kind of its own) and `default`, the `vmlab render` flag `flag`, the
    experiment method and reference key `name` where `key`. Values lie in [lo, hi] ((lo, ... with
    lo_open) or are one of `choices` (`what` names one in errors). `help` may name other settings
    as {name} and hold {choices} and {range}. `unset` says what None means (`key_unset`: in an
    experiment config). `flag_default`: the flag's default where it differs from the field's.
    `optional`: kept in an experiment's settings only where it differs from the default, so that
    runs and references made before it existed keep their fingerprints. `reference`: the name of
    user code that may stand in for one of the choices (module:function, file.py:function) and
    its check (reference, key) -> the reference kept. `parse`: the check of a value of a form
    of its own, (c, v, key) -> the value kept."""

    name: str
    type: object
    default: object
    help: str
    flag: str
    key: bool
    choices: tuple = None
    what: str = None
    lo: float = None
    hi: float = None
    lo_open: bool = False
    unset: str = None
    key_unset: str = None
    flag_default: object = None
    optional: bool = False
    reference: tuple = None
    parse: object = None

    @property
    def dest(self):
        """The attribute of argparse's namespace that holds the flag's value."""
        return self.flag.lstrip("-").replace("-", "_")

    def check(self, c, v, key):
        """v validated by the Fields reader c, normalised (int, float or str); errors name key."""
        if self.reference is not None and callable(v):
            c.fail(
                key,
                f"name the {self.reference[0]} {getattr(v, '__name__', v)} as 'module:function' "
                "or 'path/to/file.py:function': a setting keeps the name, which Dask workers and "
                "resumed runs load again",
            )
        if self.reference is not None and isinstance(v, str) and v not in self.choices:
            if not is_reference(v):
                c.fail(
                    key,
                    f"unknown {self.what} {v!r}; allowed: {', '.join(self.choices)}, or a "
                    f"{self.reference[0]} of your own as module:function or "
                    "path/to/file.py:function",
                )
            return self.reference[1](v, key)
        if self.parse is not None:
            return self.parse(c, v, key)
        if self.choices is not None:
            return c.string(v, key, self.choices, self.what)
        if self.type is int:
            return c.integer(v, key, lo=self.lo, hi=self.hi)
        if self.type is float:
            return c.number(v, key, lo=self.lo, hi=self.hi, lo_open=self.lo_open)
        raise AssertionError(f"{self.name} has a check of its own")

    def range_text(self):
        if self.hi is None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"

    def describe(self, name_of, choices_text=", ".join):
        """The help text with the other settings as name_of(setting) names them (a flag, a key)."""
        names = {s.name: name_of(s) for s in SETTINGS}
        choices = choices_text(self.choices) if self.choices else None
        range_ = self.range_text() if self.lo is not None else None
        text = self.help.format(**names, choices=choices, range=range_)
        return text if range_ is None or "{range}" in self.help else f"{text}; range {range_}"


def setting(default, help, *, flag=None, key=True, **spec):
    """A RenderSettings field: its default, and the rest of its `Setting` as the field's
    metadata."""
    return field(default=default, metadata=dict(help=help, flag=flag, key=key, **spec))


def parse_resolution(resolution):
    """256 -> (256, 256); '320x240' -> (320, 240); (w, h) -> (w, h)."""
    if isinstance(resolution, str):
        parts = resolution.lower().split("x")
        try:
            vals = [int(p) for p in parts]
        except ValueError:
            raise VmlabError(
                f"--resolution: expected W or WxH (e.g. 256 or 320x240), got {resolution!r}"
            ) from None
        resolution = vals[0] if len(vals) == 1 else tuple(vals)
    if isinstance(resolution, (int, np.integer)):
        resolution = (int(resolution), int(resolution))
    if len(resolution) != 2 or min(resolution) <= 0:
        raise VmlabError(
            f"--resolution: width and height must be positive integers, got {resolution!r}"
        )
    return int(resolution[0]), int(resolution[1])


@dataclass(frozen=True)
class SceneRef:
    """A scene by a built-in name or a file's path, with a Mitsuba file's -D parameters (sorted
    (name, value) pairs) and --strict. The file is read once, by the first load(): RenderSettings
    takes its film size and path length from the loaded scene, and the Renderer renders that same
    Scene. Pickled (for a Dask worker) without it: the worker loads the file itself."""

    spec: str
    defines: tuple = ()
    strict: bool = False
    _scene: object = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "spec", os.fspath(self.spec))
        object.__setattr__(self, "defines", tuple(sorted(dict(self.defines).items())))

    def __reduce__(self):
        return SceneRef, (self.spec, self.defines, self.strict)

    @functools.cached_property
    def path(self):
        return resolve_scene_path(self.spec)

    @property
    def key(self):
        """The scene's identity in RenderSettings.key: the name or path, with its parameters."""
        return (self.spec, self.defines, self.strict) if self.defines or self.strict else self.spec

    def load(self):
        if self._scene is None:
            if (self.defines or self.strict) and not self.path.lower().endswith(".xml"):
                raise VmlabError(
                    f"-D / --strict: for Mitsuba XML scenes; {self.path} is a TOML scene"
                )
            scene = load_scene(self.path, defines=dict(self.defines), strict=self.strict)
            if self.defines:  # the source names the parameters (metadata, the Dask executor)
                scene.source = f"{self.path} " + " ".join(f"-D {k}={v}" for k, v in self.defines)
            object.__setattr__(self, "_scene", scene)
        return self._scene


@dataclass(frozen=True)
class RenderSettings:
    """scene: a built-in name, a scene file's path, a SceneRef or a loaded vmlab.scene.Scene.
    resolution, max_length None: the scene's [film] / [integrator] (a Mitsuba scene's film and
    max_depth), else DEFAULT_RESOLUTION and DEFAULT_MAX_LENGTH. light_paths None: one per pixel.
    radius None: r_1 = radius_factor * the scene's radius. techniques None: the algorithm's own;
    otherwise any subset of TECHNIQUES (MIS renormalised). The fields are in the order of the
    experiment keys (the order a method's settings are written and swept)."""

    scene: object = setting(
        "cbox-spheres-ceiling",
        "built-in scene name (see `vmlab scenes`) or the path of a .toml or Mitsuba .xml scene",
        key=False,
    )
    algorithm: str = setting("pt", "one of: {choices}", choices=tuple(ALGORITHMS), what="algorithm")
    resolution: tuple = setting(
        None,
        "W or WxH",
        key=False,
        unset="the scene's film size, else {}x{}".format(*DEFAULT_RESOLUTION),
    )
    seed: int = setting(0, "random seed: iteration i depends only on (seed, i)", key=False)
    techniques: tuple = setting(
        None,
        "subset of {choices} (MIS renormalised)",
        flag="--techniques-enabled",
        choices=TECHNIQUES,
        unset="the algorithm's",
    )
    schedule: str = setting(
        "closed-form",
        "merge radius schedule: {choices}, or module:function of your own (docs/extending.md)",
        choices=SCHEDULES,
        what="radius schedule",
        reference=("radius schedule", normalise_schedule),
    )
    merge_kernel: str = setting(
        "box",
        "weight of a light vertex within the merge radius: {choices} (normalised over the disc), "
        "or module:function of your own, k(t) of t = d^2 / r^2 (docs/extending.md)",
        choices=MERGE_KERNELS,
        what="merge kernel",
        optional=True,
        reference=("merge kernel", normalise_kernel),
    )
    radius_factor: float = setting(
        0.003,
        "r_1 as a fraction of the scene's bounding-sphere radius (beyond 1 every photon is merged "
        "at every vertex: an iteration costs light paths x pixels)",
        lo=0,
        hi=1,
        lo_open=True,
    )
    radius: float = setting(
        None, "r_1 in scene units (overrides {radius_factor})", lo=0, lo_open=True, unset="none"
    )
    alpha: float = setting(
        0.75,
        "radius reduction: r_i = r_1 i^((alpha - 1) / 2), alpha in {range}",
        lo=0,
        hi=1,
        lo_open=True,
    )
    mis_beta: float = setting(
        2.0, "MIS exponent (2 power heuristic, 1 balance)", lo=0, hi=MAX_MIS_BETA, lo_open=True
    )
    light_paths: int = setting(
        None,
        "light sub-paths per iteration (as many as the memory check allows: vmlab/resources.py)",
        lo=1,
        unset="one per pixel",
    )
    max_length: int = setting(
        None,
        "maximum path length in segments",
        lo=1,
        hi=MAX_PATH_LENGTH,
        unset=f"the scene's max_depth, else {DEFAULT_MAX_LENGTH}",
        key_unset="top level",
    )
    radius_mode: str = setting(
        "global",
        "merge radius of bpm and vcm: global ({schedule}) or sppm (a radius per pixel from SPPM's "
        "photon statistics; its iterations run in order)",
        choices=RADIUS_MODES,
        what="radius mode",
        optional=True,
    )
    mis: str = setting(
        "power",
        "MIS weights: power (the power heuristic of exponent {mis_beta}), balance, correlation "
        "(correlation-aware balance heuristic for merging, Grittmann et al. 2021; pt, bpm, bpt, "
        "vcm; slower: the weights come from every vertex's densities; docs/engine.md, "
        '"Non-recursive MIS") or variance (variance-aware, Grittmann et al. 2019: per-pixel '
        "factors on light tracing and merging from pilot iterations, on the {mis_beta} heuristic; "
        'docs/engine.md, "Per-pixel merge factors"), or a heuristic of your own, '
        "module:function or path/to/file.py:function (pt, bpm, bpt, vcm; slower, as "
        "correlation; docs/extending.md)",
        choices=MIS_MODES,
        what="MIS weighting",
        optional=True,
        reference=("heuristic", normalise_reference),
    )
    mis_pilot: int = setting(
        4,
        "{mis} variance: pilot iterations that estimate the factors ({range})",
        lo=2,
        optional=True,
    )
    rfilter: str = setting(
        None,
        "the film's reconstruction filter, in place of the scene's: {choices} (Mitsuba 3's "
        "filters and defaults: radius 1, stddev 0.5; el and sppm render with the box)",
        flag="--filter",
        choices=FILTER_SPECS.split(", "),
        what="filter",
        unset="the scene's ([film] rfilter; a Mitsuba film's, gaussian by default), else the box",
        optional=True,
        parse=lambda c, v, key: parse_filter(v, lambda msg: c.fail(key, msg)).spec,
    )
    technique_layers: int = setting(
        0,
        "path lengths in --techniques and --report (each length k adds 2k layers)",
        flag="--techniques-max-length",
        key=False,
        lo=0,
        hi=MAX_TECHNIQUE_LAYERS,
        flag_default=4,
    )

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen: normalise once, here)
        c = Fields()  # errors name the flag
        for s in SETTINGS:  # every value given, checked before any scene file is read
            v = getattr(self, s.name)
            if v is not None:
                set_(s.name, self._normalise(s, c, v))
        if self.resolution is None or self.max_length is None:
            scene = self.scene if isinstance(self.scene, SceneRef) else None
            d = getattr(scene.load() if scene else self.scene, "render_defaults", {})
            for name, default in (
                ("resolution", DEFAULT_RESOLUTION),
                ("max_length", DEFAULT_MAX_LENGTH),
            ):
                if getattr(self, name) is None:
                    set_(name, self._normalise(SETTING[name], c, d.get(name, default)))
        self._check_combinations()

    def _normalise(self, s, c, v):
        """One setting's value as the fields hold it (the kinds beyond int, float and str here)."""
        if s.name == "scene":
            return SceneRef(v) if isinstance(v, (str, os.PathLike)) else v
        if s.name == "resolution":
            return parse_resolution(v)
        if s.name == "seed":
            return validate.seed(v, s.flag)  # an integer in 0 .. 2^63 - 1
        if s.name in ("schedule", "merge_kernel", "mis") and callable(v):
            # from Python, the function itself (vmlab/extend); Dask workers and experiments need
            # its reference, which they load again
            return v
        if s.name == "techniques":  # its checks: resolve_techniques, with the algorithm's
            return (
                tuple(x.strip() for x in v.split(",") if x.strip())
                if isinstance(v, str)
                else tuple(v)
            )
        return s.check(c, v, s.flag)

    def _check_combinations(self):
        """What one setting allows of another."""
        resolve_techniques(self.algorithm, self.techniques)  # raises on an impossible subset
        if self.own_heuristic:  # a user's heuristic has an exponent of its own, if any
            self._check_heuristic()
        if self.mis in ("balance", "correlation"):
            if self.mis_beta not in (1.0, 2.0):  # 2: the flag's default
                raise VmlabError(
                    "--mis-beta: an exponent applies to --mis power and variance only "
                    f"(got --mis {self.mis} --mis-beta {self.mis_beta})"
                )
            # balance and correlation-aware weights are balance heuristics
            object.__setattr__(self, "mis_beta", 1.0)
        if self.mis == "correlation" and not CORRELATION_ALGORITHMS.get(self.algorithm):
            raise VmlabError(
                f"--mis: correlation-aware weights need an algorithm with MIS over bidirectional "
                "techniques; allowed: "
                f"{', '.join(a for a, ok in CORRELATION_ALGORITHMS.items() if ok)} "
                f"(got --algorithm {self.algorithm})"
            )
        if self.rfilter not in (None, "box") and (
            self.algorithm == "el" or ALGORITHMS[self.algorithm].get("sequential")
        ):
            raise VmlabError(
                f"--filter: {self.algorithm} renders with the box (sppm's pixels gather their own "
                "photons over iterations, which no splat shares; el is a preview); got --filter "
                f"{self.rfilter}"
            )
        if ALGORITHMS[self.algorithm].get("sequential") and self.technique_layers:
            raise VmlabError(
                f"--techniques-max-length: {self.algorithm} has no per-technique layers "
                "(its pixels are photon-density estimates accumulated over iterations); "
                "use ppm for them"
            )
        self._check_merge_factors()
        self._check_extensions()

    def _check_extensions(self):
        """A schedule or merge kernel of the user's own: loaded (its errors name the flag), and
        what it allows of the other settings."""
        if keeps_state(self.schedule) and (
            self.mis == "variance"
            or self.radius_mode == "sppm"
            or ALGORITHMS[self.algorithm].get("sequential")
        ):
            raise VmlabError(
                "--schedule: an adaptive schedule (f(i, r1, alpha, state)) is not supported with "
                "--mis variance (its pilot renders iterations aside) or SPPM's radii (sppm, "
                "--radius-mode sppm: their radii are their own); choose one"
            )
        if merge_kernel(self.merge_kernel).func is None:  # the box: every algorithm's default
            return
        techniques, _, _ = resolve_techniques(self.algorithm, self.techniques)
        if "merge" not in techniques or ALGORITHMS[self.algorithm]["integrator"] != "bidirectional":
            raise VmlabError(
                f"--merge-kernel: weights the merges of ppm, bpm and vcm; {self.algorithm} has "
                "none it could weight (sppm's estimate counts its photons: Hachisuka and Jensen)"
            )
        if self.radius_mode == "sppm" or self.mis == "variance":
            raise VmlabError(
                "--merge-kernel: a kernel other than box is not supported with --radius-mode sppm "
                "or --mis variance (their per-pixel constants assume the box); choose one"
            )

    @property
    def schedule_keeps_state(self):
        """Is the schedule adaptive, so that iteration i depends on the ones before?"""
        return keeps_state(self.schedule)

    def _check_heuristic(self):
        """A user's MIS heuristic: the algorithms and modes the non-recursive weights serve."""
        if self.mis_beta != 2.0:
            raise VmlabError(
                "--mis-beta: an exponent applies to --mis power and variance only "
                f"(got --mis {self.mis} --mis-beta {self.mis_beta})"
            )
        if not CORRELATION_ALGORITHMS.get(self.algorithm) or self.radius_mode == "sppm":
            raise VmlabError(
                "--mis: a heuristic of your own weighs the techniques of "
                f"{', '.join(a for a, ok in CORRELATION_ALGORITHMS.items() if ok)} with "
                f"--radius-mode global (got --algorithm {self.algorithm} --radius-mode "
                f"{self.radius_mode})"
            )

    def _check_merge_factors(self):
        """radius_mode and mis: the algorithms they apply to."""
        techniques, ppm, _ = resolve_techniques(self.algorithm, self.techniques)
        bidirectional = ALGORITHMS[self.algorithm]["integrator"] == "bidirectional" and not ppm
        if self.radius_mode == "sppm" and not (bidirectional and "merge" in techniques):
            raise VmlabError(
                "--radius-mode: sppm sets the radii of bpm's and vcm's merges "
                f"(with merge enabled); {self.algorithm} has none "
                "(for photon mapping with SPPM radii use --algorithm sppm)"
            )
        if self.mis == "variance" and not bidirectional:
            raise VmlabError(
                f"--mis: variance weights the techniques of pt, bpt, bpm or vcm; {self.algorithm} "
                "has no MIS to weight"
            )
        if self.mis == "variance" and self.radius_mode == "sppm":
            raise VmlabError(
                "--mis: variance with --radius-mode sppm is not supported "
                "(the pilot's factors would have to follow the radii); choose one"
            )
        if self.mis == "correlation" and self.radius_mode == "sppm":
            raise VmlabError(
                "--mis: correlation with --radius-mode sppm is not supported "
                "(the non-recursive weights take one radius for all pixels); choose one"
            )

    def load_scene(self):
        """The Scene to render (a SceneRef's, loaded once)."""
        return self.scene.load() if isinstance(self.scene, SceneRef) else self.scene

    @property
    def own_heuristic(self):
        """--mis names a heuristic of the user's (a reference, or from Python the function)."""
        return is_reference(self.mis) or callable(self.mis)

    @property
    def mis_mode(self):
        """Params.mis_mode: the recursive weights (power, balance) or the full lists
        (correlation; a user's heuristic, vmlab/extend/heuristics.py)."""
        if self.own_heuristic:
            return MIS_FULL
        return MIS_CORRELATION if self.mis == "correlation" else MIS_RECURSIVE

    @property
    def width(self):
        return self.resolution[0]

    @property
    def height(self):
        return self.resolution[1]

    @property
    def n_pixels(self):
        return self.width * self.height

    @property
    def n_light(self):
        return self.light_paths if self.light_paths is not None else self.n_pixels

    @property
    def enabled(self):
        """(enabled techniques, ppm flag, light-only flag), params.resolve_techniques."""
        return resolve_techniques(self.algorithm, self.techniques)

    def replace(self, **changes):
        return replace(self, **changes)

    def as_dict(self):
        """The fields as keyword arguments."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def key(self, scene_key=None):
        """A hashable identity: scene_key (default: the scene's name or path with its parameters,
        or the loaded Scene's identity in this process) and every other field."""
        if scene_key is None:
            scene_key = (
                self.scene.key
                if isinstance(self.scene, SceneRef)
                else ("scene object", id(self.scene))
            )
        return (scene_key,) + tuple(
            getattr(self, f.name) for f in fields(self) if f.name != "scene"
        )


SETTINGS = tuple(
    Setting(
        name=f.name,
        type=f.type,
        default=f.default,
        **dict(f.metadata, flag=f.metadata["flag"] or "--" + f.name.replace("_", "-")),
    )
    for f in fields(RenderSettings)
)
SETTING = {s.name: s for s in SETTINGS}

__all__ = ["SETTING", "SETTINGS", "RenderSettings", "SceneRef", "Setting", "parse_resolution"]
