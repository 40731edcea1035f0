"""`RenderSettings`: everything that determines a render, validated once.

A frozen value: the Renderer takes one and exposes it, the CLI, the Dask render executor
and the experiment layer build one, and `render.cached_renderer` keys its cache on it.
Iteration i of a render depends only on (settings, i).
"""

from dataclasses import dataclass, fields, replace

import numpy as np

from . import validate
from .engine.params import (
    ALGORITHMS,
    MIS_CORRELATION,
    MIS_MODES,
    MIS_RECURSIVE,
    RADIUS_MODES,
    SCHEDULES,
    resolve_techniques,
)
from .errors import VmlabError

MAX_TECHNIQUE_LAYERS = 12
# algorithms whose weights the non-recursive MIS evaluates: MIS over the bidirectional integrator's
# techniques
CORRELATION_ALGORITHMS = {
    a: spec["integrator"] == "bidirectional" and not spec.get("ppm")
    for a, spec in ALGORITHMS.items()
}
DEFAULT_RESOLUTION, DEFAULT_MAX_LENGTH = (
    (256, 256),
    10,
)  # when neither the user nor the scene says  # each path length k adds 2k layers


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


def _integer(value):
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True)
class RenderSettings:
    """scene: a built-in name, a scene file's path or a loaded vmlab.scene.Scene.
    resolution, max_length None: the scene's [film] / [integrator] (a Mitsuba scene's film and
    max_depth), else 256x256 and 10. light_paths None: one per pixel. radius None:
    r_1 = radius_factor * the scene's radius. techniques None: the algorithm's own; otherwise any
    subset of TECHNIQUES (MIS renormalised)."""

    scene: object = "cbox-spheres-ceiling"
    algorithm: str = "pt"
    resolution: tuple = None
    seed: int = 0
    max_length: int = None
    light_paths: object = None
    radius_factor: float = 0.003
    radius: object = None
    alpha: float = 0.75
    schedule: str = "closed-form"
    techniques: object = None
    mis_beta: float = 2.0
    technique_layers: int = 0
    radius_mode: str = "global"
    mis: str = "power"
    mis_pilot: int = 4

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen: normalise once, here)
        if self.resolution is None or self.max_length is None:
            from .scene import scene_render_defaults

            d = scene_render_defaults(self.scene)
            if self.resolution is None:
                set_("resolution", d.get("resolution", DEFAULT_RESOLUTION))
            if self.max_length is None:
                set_("max_length", d.get("max_length", DEFAULT_MAX_LENGTH))
        set_("resolution", parse_resolution(self.resolution))
        if self.algorithm not in ALGORITHMS:
            raise VmlabError(
                f"--algorithm: unknown algorithm {self.algorithm!r}; "
                f"allowed: {', '.join(ALGORITHMS)}"
            )
        if self.techniques is not None:
            t = self.techniques
            set_(
                "techniques",
                tuple(x.strip() for x in t.split(",") if x.strip())
                if isinstance(t, str)
                else tuple(t),
            )
        resolve_techniques(
            self.algorithm, self.techniques
        )  # raises on an unknown or impossible subset
        validate.seed(self.seed)  # an integer in 0 .. 2^63 - 1
        if not _integer(self.max_length) or self.max_length < 1:
            raise VmlabError(
                "--max-length: expected a positive number of path segments, "
                f"got {self.max_length!r}"
            )
        if self.light_paths is not None and (
            not _integer(self.light_paths) or self.light_paths < 1
        ):
            raise VmlabError(
                f"--light-paths: expected a positive integer, got {self.light_paths!r}"
            )
        if not (0.0 < self.alpha <= 1.0):
            raise VmlabError(f"--alpha: must lie in (0, 1], got {self.alpha}")
        if self.schedule not in SCHEDULES:
            raise VmlabError(
                f"--schedule: unknown radius schedule {self.schedule!r}; "
                f"allowed: {', '.join(SCHEDULES)}"
            )
        if self.radius is not None and not self.radius > 0:
            raise VmlabError(f"--radius: must be > 0, got {self.radius}")
        if self.radius is None and not self.radius_factor > 0:
            raise VmlabError(f"--radius-factor: must be > 0, got {self.radius_factor}")
        if not self.mis_beta > 0:
            raise VmlabError(
                f"--mis-beta: must be > 0 (2 power heuristic, 1 balance), got {self.mis_beta}"
            )
        if self.mis not in MIS_MODES:
            raise VmlabError(
                f"--mis: unknown MIS weighting {self.mis!r}; allowed: {', '.join(MIS_MODES)}"
            )
        if self.mis in ("balance", "correlation"):
            if self.mis_beta not in (1.0, 2.0):  # 2: the flag's default
                raise VmlabError(
                    "--mis-beta: an exponent applies to --mis power and variance only "
                    f"(got --mis {self.mis} --mis-beta {self.mis_beta})"
                )
            set_("mis_beta", 1.0)  # balance and correlation-aware weights are balance heuristics
        if self.mis == "correlation" and not CORRELATION_ALGORITHMS.get(self.algorithm):
            raise VmlabError(
                f"--mis: correlation-aware weights need an algorithm with MIS over bidirectional "
                "techniques; allowed: "
                f"{', '.join(a for a, ok in CORRELATION_ALGORITHMS.items() if ok)} "
                f"(got --algorithm {self.algorithm})"
            )
        if not _integer(self.technique_layers) or self.technique_layers < 0:
            raise VmlabError(
                "--techniques-max-length: expected a non-negative integer, "
                f"got {self.technique_layers!r}"
            )
        if self.technique_layers > MAX_TECHNIQUE_LAYERS:
            raise VmlabError(
                f"--techniques-max-length: at most {MAX_TECHNIQUE_LAYERS} "
                "(each length k adds 2k layers)"
            )
        if ALGORITHMS[self.algorithm].get("sequential") and self.technique_layers:
            raise VmlabError(
                f"--techniques-max-length: {self.algorithm} has no per-technique layers "
                "(its pixels are photon-density estimates accumulated over iterations); "
                "use ppm for them"
            )
        self._check_merge_factors()
        for k in ("seed", "max_length", "technique_layers", "mis_pilot"):
            set_(k, int(getattr(self, k)))
        if self.light_paths is not None:
            set_("light_paths", int(self.light_paths))
        for k in ("alpha", "mis_beta", "radius_factor"):
            set_(k, float(getattr(self, k)))
        if self.radius is not None:
            set_("radius", float(self.radius))

    def _check_merge_factors(self):
        """radius_mode and mis: their values, and the algorithms they apply to."""
        if self.radius_mode not in RADIUS_MODES:
            raise VmlabError(
                f"--radius-mode: unknown radius mode {self.radius_mode!r}; "
                f"allowed: {', '.join(RADIUS_MODES)}"
            )
        if not _integer(self.mis_pilot) or self.mis_pilot < 2:
            raise VmlabError(
                f"--mis-pilot: expected an integer >= 2 (pilot iterations give each pixel's "
                f"variances), got {self.mis_pilot!r}"
            )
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

    @property
    def mis_mode(self):
        """Params.mis_mode: the recursive weights (power, balance) or the full lists
        (correlation)."""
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
        """The fields as keyword arguments (scene as given)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def key(self, scene_key=None):
        """A hashable identity: scene_key (default: the scene's name or path, or the loaded Scene's
        identity in this process) and every other field."""
        if scene_key is None:
            scene_key = (
                self.scene if isinstance(self.scene, str) else ("scene object", id(self.scene))
            )
        return (scene_key,) + tuple(
            getattr(self, f.name) for f in fields(self) if f.name != "scene"
        )


__all__ = ["RenderSettings", "parse_resolution"]
