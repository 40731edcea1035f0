"""The public rendering API: `Renderer` (incremental, chunkable), `render` (one call), and
`cached_renderer`, the one cache of scene structures every executor shares."""

import copy
import functools
import threading
from collections import OrderedDict

import numpy as np

from . import _heap, _warmup, resources
from ._version import __version__
from .accel import Accel
from .engine import (
    ALGORITHMS,
    FilmArrays,
    integrator,
    layer_names,
    make_params,
    mis_variants,
    radius_at,
    scene_features,
    sequential,
    volpath,
)
from .errors import VmlabError
from .extend import kernels, schedules
from .extend.heuristics import load_heuristic
from .film import Film, film_filter, parse_filter
from .kernels.camera import camera_array
from .settings import SETTING, RenderSettings

ALGORITHM_NAMES = tuple(ALGORITHMS)
_heap.keep_freed_memory()  # before the first render allocates (vmlab/_heap.py)


def _check_media(scene, settings):
    """A scene with participating media renders with pt only (engine/volpath.py), with its own
    techniques and the recursive weights' heuristics (power, balance): refuse anything else."""
    names = ", ".join(repr(n) for n in scene.medium_names)
    where = f"{scene.source}: the scene has participating media ({names})"
    techniques, _, _ = settings.enabled
    if settings.algorithm != "pt" or not set(techniques) <= {"s0", "nee"}:
        raise VmlabError(
            f"{where}; algorithm {settings.algorithm!r} with techniques "
            f"{'+'.join(techniques) or 'none'} does not render media: use --algorithm pt "
            "(techniques s0, nee or both; docs/media.md)"
        )
    if settings.mis_mode != 0 or settings.mis not in ("power", "balance"):
        raise VmlabError(
            f"{where}; with media --mis must be power or balance, not {settings.mis!r}"
        )
    if settings.radius_mode != "global":
        raise VmlabError(f"{where}; with media --radius-mode must be global")


class Renderer:
    """Renders a scene with one algorithm; iterations accumulate and can also be rendered as pure
    chunks.

    Renderer(settings) with a RenderSettings, or Renderer(scene, algorithm=..., ...) with its
    fields. max_memory (e.g. "64G", "off"; default VMLAB_MAX_MEMORY or the memory available now)
    refuses, before any allocation, a render whose lower-bound memory (vmlab/resources.py) exceeds
    it. Iteration i (1-based) depends only on (settings, i): its random numbers are hashed from
    (seed, i, path, dimension) and its merge radius is r_i of the schedule.
    """

    def __init__(self, scene=None, max_memory=None, **options):
        if isinstance(scene, RenderSettings):
            if options:
                raise TypeError(
                    "Renderer(settings) takes no other arguments; use settings.replace(...)"
                )
            settings = scene
        else:
            settings = RenderSettings(**({} if scene is None else {"scene": scene}), **options)
        self.scene = settings.load_scene()  # the Scene the settings read their defaults from
        if self.scene.media is not None:
            _check_media(self.scene, settings)
        if not len(self.scene.arrays.lights) or self.scene.light_power.sum() <= 0:
            raise VmlabError(f"{self.scene.source}: the scene emits no light")
        self.settings = settings
        self.techniques, self.ppm, self.light_only = settings.enabled
        self.r1 = (
            settings.radius
            if settings.radius is not None
            else settings.radius_factor * float(self.scene.bounds[3])
        )
        self._schedule = schedules.Schedule(settings.schedule, self.r1, settings.alpha)
        self._iterate = self._integrator()
        self.layer_names = layer_names(settings.technique_layers)
        light, stores, camera = resources.light_load(
            settings.algorithm, self.techniques, settings.n_light
        )
        resources.check_memory(
            self.width,
            self.height,
            light,
            len(self.layer_names),
            stores,
            camera,
            max_memory,
            pixel=True in mis_variants(settings),
            full=settings.mis_mode > 0,
        )  # before any allocation; max_memory is no render setting
        self.cam = camera_array(self.scene.camera, self.width, self.height)
        self.accel = Accel(self.scene.arrays)
        self.film = Film(self.width, self.height, self.layer_names)
        # the scene's reconstruction filter on this film, or the --filter setting's (None: the
        # box, today's kernels). The eye-light preview and sppm render with the box: sppm's pixels
        # accumulate the flux of their own visible points over iterations (engine/sppm.py), which
        # no splat can share
        boxed = sequential(self.algorithm) or self.algorithm == "el"
        rfilter = self.scene.rfilter
        if settings.rfilter is not None:
            rfilter = parse_filter(settings.rfilter)
        rfilter = None if boxed else rfilter
        self.film_filter = film_filter(rfilter, self.width, self.height)
        self.elapsed = 0.0
        self.light_vertices = 0

    # the settings' fields, read-only, as attributes
    algorithm = property(lambda self: self.settings.algorithm)
    width = property(lambda self: self.settings.width)
    height = property(lambda self: self.settings.height)
    seed = property(lambda self: self.settings.seed)
    max_length = property(lambda self: self.settings.max_length)
    light_paths = property(lambda self: self.settings.n_light)
    alpha = property(lambda self: self.settings.alpha)
    schedule = property(lambda self: self.settings.schedule)
    mis_beta = property(lambda self: self.settings.mis_beta)
    technique_layers = property(lambda self: self.settings.technique_layers)

    @property
    def iterations(self):
        return self.film.iterations

    def _integrator(self):
        """The algorithm's iteration function; a sequential one (sppm) is an object holding this
        render's state."""
        s = self.settings
        if self.scene.media is not None:  # volumetric path tracing (engine/volpath.py)
            return functools.partial(volpath.path_tracing, media=self.scene.media)
        iterate = integrator(
            self.algorithm,
            self.width * self.height,
            self.r1,
            self.alpha,
            s.radius_mode,
            s.mis,
            s.mis_pilot,
            self.params,
            load_heuristic(s.mis) if s.own_heuristic else None,
        )
        # a merge kernel other than the box is compiled into the merge stage
        # (vmlab/extend/kernels.py; settings allow one with the plain bidirectional integrator only)
        kernel = kernels.merge_kernel(s.merge_kernel).args
        return iterate if kernel is None else functools.partial(iterate, kernel=kernel)

    @property
    def sequential_state(self):
        """A sequential algorithm's state (engine/sppm.py Sppm: snapshot(), restore()), an adaptive
        radius schedule's (vmlab/extend/schedules.py Schedule), or None."""
        if self._schedule.keeps_state:
            return self._schedule
        return self._iterate if sequential(self.settings) else None

    def radius(self, iteration):
        if self._schedule.func is None:  # a built-in: engine/params.py radius_at
            return radius_at(iteration, self.r1, self.alpha, self.schedule)
        return self._schedule.radius(iteration)

    def params(self, iteration):
        return make_params(
            self.seed,
            iteration,
            self.max_length,
            self.light_paths,
            self.width * self.height,
            self.techniques,
            self.ppm,
            self.mis_beta,
            self.radius(iteration),
            self.technique_layers,
            self.settings.mis_mode,
        )

    def with_seed(self, seed):
        """A renderer of the same scene and settings but another seed and an empty film: it shares
        the scene, camera and ray-query structures (Embree) with this one."""
        r = copy.copy(self)
        r.settings = self.settings.replace(seed=seed)
        r.film = Film(self.width, self.height, self.layer_names)
        r.elapsed, r.light_vertices = 0.0, 0
        r._schedule = schedules.Schedule(r.settings.schedule, r.r1, r.settings.alpha)
        r._iterate = r._integrator()
        return r

    def render_chunk(self, first, count):
        """A Film holding the sums of iterations first .. first + count - 1 (pure: same input, same
        film). A sequential algorithm (sppm) is not pure: it renders the iterations that follow the
        ones it has rendered, and its film's increments add up to its running estimate."""
        film = Film(self.width, self.height, self.layer_names)
        if self.scene.media is None:  # (volpath's one kernel compiles in the render itself)
            _warmup.ensure(
                self.settings, scene_features(self.scene.arrays), self.film_filter is not None
            )
        if not self.layer_names:  # sums only: the kernels add straight into the film
            arrays = FilmArrays(film.sum, film.layers, self.film_filter)
            for i in range(first, first + count):
                self.light_vertices = self._iterate(
                    self.accel, self.scene.arrays, self.cam, self.params(i), arrays
                )
                self._schedule.observe(i, self.light_vertices)
                film.iterations += 1
            return film
        # technique layers: each iteration into a scratch film, so its second moments can be kept
        one = FilmArrays(np.zeros_like(film.sum), np.zeros_like(film.layers), self.film_filter)
        for i in range(first, first + count):
            one.sum.fill(0.0)
            one.layers.fill(0.0)
            self.light_vertices = self._iterate(
                self.accel, self.scene.arrays, self.cam, self.params(i), one
            )
            self._schedule.observe(i, self.light_vertices)
            film.add_iteration(one.sum, one.layers)
        return film

    def add(self, film):
        self.film.merge(film)

    def run(self, iterations=None, time=None, progress=False, callback=None):
        """Render `iterations` more iterations, or until `time` seconds have passed (at least
        one)."""
        import time as _time

        if iterations is None and time is None:
            raise VmlabError("give --iterations N or --time SECONDS")
        if iterations is not None and time is not None:
            raise VmlabError("give --iterations N or --time SECONDS, not both")
        if iterations is not None and (
            not isinstance(iterations, (int, np.integer)) or iterations < 1
        ):
            raise VmlabError(f"--iterations: expected a positive integer, got {iterations!r}")
        if time is not None and not 0 < time < float("inf"):  # inf would never stop
            raise VmlabError(
                f"--time: expected a positive number of seconds (finite), got {time!r}"
            )
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=iterations if iterations is not None else None,
                unit="it",
                leave=False,
                desc=f"{self.algorithm} {self.scene.name}",
                dynamic_ncols=True,
            )
        t0 = _time.perf_counter()
        done = 0
        try:
            while True:
                if iterations is not None and done >= iterations:
                    break
                if time is not None and done > 0 and _time.perf_counter() - t0 >= time:
                    break
                self.film.merge(self.render_chunk(self.film.iterations + 1, 1))
                done += 1
                if bar is not None:
                    bar.update(1)
                if callback is not None:
                    callback(self)
        finally:
            self.elapsed += _time.perf_counter() - t0
            if bar is not None:
                bar.close()
        return self

    def image(self):
        """(H, W, 3) mean radiance; there is none before the first iteration."""
        if self.film.iterations == 0:
            raise VmlabError("no iteration rendered yet: call run() before image()")
        return self.film.image()

    def layer_images(self):
        if self.film.iterations == 0:
            raise VmlabError("no iteration rendered yet: call run() before layer_images()")
        return self.film.layer_images()

    def metadata(self):
        return dict(
            scene=self.scene.name,
            scene_file=self.scene.source,
            algorithm=self.algorithm,
            techniques=",".join(self.techniques),
            iterations=self.iterations,
            seed=self.seed,
            resolution=f"{self.width}x{self.height}",
            max_length=self.max_length,
            light_paths=self.light_paths,
            r1=self.r1,
            alpha=self.alpha,
            schedule=schedules.describe(self.schedule),
            **(
                {}
                if self.settings.merge_kernel == "box"
                else {"merge_kernel": kernels.merge_kernel(self.settings.merge_kernel).name}
            ),
            mis_beta=self.mis_beta,
            mis=self.settings.mis,
            **({} if self.settings.rfilter is None else {"rfilter": self.settings.rfilter}),
            vmlab_version=__version__,
            render_seconds=round(self.elapsed, 3),
        )


_CACHE = OrderedDict()  # settings key (seed aside) -> Renderer, the most recent last
_CACHE_LOCK = threading.Lock()
MAX_CACHED = 8  # scenes' Embree structures kept per process


def cached_renderer(settings, scene_key=None, warmup=False):
    """A Renderer of `settings` with nothing accumulated. It shares scene, camera and Accel with the
    one built last for the same settings (the seed aside) in this process, so a Dask worker or an
    experiment builds each scene's structures once. scene_key identifies a loaded Scene across
    processes (RenderSettings.key). warmup: render one iteration when the base is first built
    (compilation and allocation outside any timed region)."""
    key = settings.replace(seed=0).key(scene_key)
    with _CACHE_LOCK:
        base = _CACHE.get(key)
        if base is not None:
            _CACHE.move_to_end(key)
    if base is None:
        base = Renderer(settings)
        if warmup:
            base.render_chunk(1, 1)
        with _CACHE_LOCK:
            _CACHE[key] = base
            while len(_CACHE) > MAX_CACHED:
                _CACHE.popitem(last=False)
    return base.with_seed(settings.seed)


def render(
    scene,
    algorithm=SETTING["algorithm"].default,
    iterations=None,
    time=None,
    progress=False,
    **options,
):
    """Render and return the (H, W, 3) float64 mean radiance image; options: the other
    RenderSettings fields (resolution None: the scene's film, else 256)."""
    if iterations is None and time is None:
        iterations = 16
    r = Renderer(scene, algorithm=algorithm, **options)
    r.run(iterations=iterations, time=time, progress=progress)
    return r.image()
