"""A synthetic stand-in for vmlab.render.Renderer with known convergence rates, for testing the
experiment layer (fits, resume, metrics) without rendering anything.

Iteration i of seed s produces, for every pixel p,

    X_i(p) = T(p) + b * r_i^2 * B(p) + sigma * sqrt(g_i) * eps_{s,i}(p),     eps ~ N(0, 1),

with T a smooth test image. For merging-only algorithms ("ppm", "bpm") r_i^2 = i^(alpha - 1) and
g_i = 1 / r_i^2 (a density estimate over a shrinking disc): the running mean's variance falls as
N^-alpha and its bias as N^(alpha - 1), so the MSE slope is -min(alpha, 2 (1 - alpha)), as in
Knaus and Zwicker 2011. With schedule = "constant" r_i = 1. Every other algorithm is unbiased
(b = 0, g_i = 1): MSE slope -1. eps depends only on (seed, i), so iteration i is a pure function
of (seed, i), as the real renderer promises.
"""

import time

import numpy as np

from ..film import Film
from ..settings import DEFAULT_MAX_LENGTH, SETTING

# (algorithm, seed, first, count) of every chunk rendered, for tests that check nothing is
# recomputed
CALLS = []


def truth(width, height):
    y, x = np.mgrid[0:height, 0:width]
    u, v = (x + 0.5) / width, (y + 0.5) / height
    base = 0.2 + 0.6 * u * (1 - v)
    return np.stack([base, 0.8 * base + 0.1 * v, 0.5 * base + 0.2], axis=-1)


class SyntheticRenderer:
    """Implements the Renderer contract: run(iterations= | time=), image(), iterations, elapsed,
    render_chunk(first, count), metadata()."""

    sigma = 0.3
    bias = 0.5
    delay = 0.0  # seconds of sleep per iteration (to make runs interruptible in tests)
    fail_at = None  # (seed, iteration): raise KeyboardInterrupt when asked to render it

    # the render settings the model takes (and reports in its metadata), besides those below
    OPTIONS = (
        "max_length",
        "light_paths",
        "radius_factor",
        "radius",
        "alpha",
        "schedule",
        "techniques",
        "mis_beta",
        "mis",
    )

    def __init__(
        self, scene, algorithm="vcm", resolution=(16, 16), seed=0, technique_layers=0, **options
    ):
        unknown = sorted(set(options) - set(self.OPTIONS))
        if unknown:
            raise TypeError(f"SyntheticRenderer: unexpected settings {', '.join(unknown)}")
        # unset: RenderSettings' defaults (max_length: the one for a scene that names none)
        o = {k: options.get(k, SETTING[k].default) for k in self.OPTIONS}
        if o["max_length"] is None:
            o["max_length"] = DEFAULT_MAX_LENGTH
        if isinstance(resolution, int):
            resolution = (resolution, resolution)
        self.scene = scene
        self.algorithm = algorithm
        self.width, self.height = resolution
        self.seed = seed
        self.alpha = o["alpha"]
        self.schedule = o["schedule"]
        self.settings = dict(algorithm=algorithm, resolution=list(resolution), seed=seed, **o)
        techniques = o["techniques"]
        merging = algorithm in ("ppm", "bpm") or (
            techniques is not None and list(techniques) == ["merge"]
        )
        self.progressive = merging and self.schedule != "constant"
        self.biased = merging
        self.T = truth(self.width, self.height)
        y, x = np.mgrid[0 : self.height, 0 : self.width]
        self.B = (np.cos(6.0 * (x + 0.5) / self.width) * np.sin(5.0 * (y + 0.5) / self.height))[
            ..., None
        ] * np.ones(3)
        self._film = Film(self.width, self.height)
        self.elapsed = 0.0

    # -- the contract --------------------------------------------------------------------------
    @property
    def iterations(self):
        return self._film.iterations

    def render_chunk(self, first, count):
        CALLS.append((self.algorithm, self.seed, int(first), int(count)))
        film = Film(self.width, self.height)
        for i in range(int(first), int(first) + int(count)):
            film.sum += self._iteration(i).reshape(-1, 3)
        film.iterations = int(count)
        return film

    def run(self, iterations=None, time=None):
        t0 = _now()
        if iterations is not None:
            self._film.merge(self.render_chunk(self._film.iterations + 1, iterations))
        else:
            while True:
                self._film.merge(self.render_chunk(self._film.iterations + 1, 1))
                if _now() - t0 >= time:
                    break
        self.elapsed += _now() - t0
        return self

    def image(self):
        return self._film.image()

    def metadata(self):
        return dict(self.settings, synthetic=True)

    # -- the model ----------------------------------------------------------------------------
    def _iteration(self, i):
        if self.fail_at is not None and (self.seed, i) == tuple(self.fail_at):
            raise KeyboardInterrupt(f"synthetic interrupt at seed {self.seed}, iteration {i}")
        if self.delay:
            time.sleep(self.delay)
        rng = np.random.default_rng([self.seed, i])
        eps = rng.standard_normal((self.height, self.width, 3))
        if not self.biased:
            return self.T + self.sigma * eps
        r2 = float(i) ** (self.alpha - 1.0) if self.progressive else 1.0
        return self.T + self.bias * r2 * self.B + self.sigma * eps / np.sqrt(r2)


def _now():
    return time.perf_counter()
