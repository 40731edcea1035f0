"""Variance-aware MIS (Grittmann, Georgiev, Slusallek and Krivanek, SIGGRAPH Asia 2019) for VCM.

The balance heuristic is optimal only if every technique's variance is proportional to its second
moment; techniques that are stratified or correlated break that, and the paper injects per-pixel
factors c_i, estimated in a pilot pass, into the weights: w_i = c_i p_i / sum_j c_j p_j (here
c_i Mis(p_i), so beta = 1 is the paper's and beta = 2 its power-heuristic analogue). Its estimate
of c_i is the technique's second moment over its variance, M_i / V_i = 1 + mu_i^2 / V_i (the
"moment over variance" factor of the paper's BDPT application): 1 for a technique whose samples
rarely reach the pixel, larger for one whose per-pixel estimate is already steady.

In VCM the camera techniques (s = 0, next event, connections) trace one sample per pixel; light
tracing (t = 1) splats N_light samples anywhere on the film, and merges share light sub-paths.
So vmlab gives each pixel two factors, relative to the camera techniques' c:

    f_lt = c_lt / c_camera      on light tracing: dVCM's t = 1 term and the splat's weight
    f_merge = c_merge / c_camera on every merge: vm_w -> vm_w f_merge, vc_w -> vc_w / f_merge

Per pixel rather than per (path length, technique) as in the authors' non-recursive
implementations, so that the O(1) recursion stays exact (mis.py, per-pixel merge factors).
c of a class is M / V of the sum of its techniques' unweighted contributions at the pixel over
the pilot iterations (the film's per-technique layers), M and V box-filtered over
(2 FILTER_RADIUS + 1)^2 pixels since a few iterations give noisy per-pixel variances, and each
factor is clamped to [1 / FACTOR_MAX, FACTOR_MAX]. Pixels without data keep 1.

Any positive factors fixed before an iteration keep its weights a partition of unity, so every
iteration stays unbiased; the pilot iterations (the plain --mis-beta heuristic's weights) are part
of the image. The factors are a pure function of the settings (the pilot's iterations 1 .. P), so
iteration i depends only on (settings, i): a chunk or a resumed run that starts after the pilot
renders the pilot again into a scratch film (not into the image) to get the same factors.
"""

import numpy as np

from ..layout import C_H, C_W
from .common import layer_index as _layer_index
from .common import layer_names
from .iteration import bidirectional
from .state import FilmArrays, PixelMis, pixel_mis

layer_index = _layer_index.py_func  # called from Python here: no compilation for it

FILTER_RADIUS = 3
FACTOR_MAX = 16.0
PILOT_LENGTHS = (
    6  # path lengths whose technique layers the pilot keeps (memory: 2 L (L + 1) images)
)
CAMERA, LT, MERGE = 0, 1, 2


def technique_classes(layer_max):
    """Per layer row of lengths 1 .. layer_max (common.layer_index): CAMERA, LT or MERGE."""
    out = np.empty(len(layer_names(layer_max)), np.int64)
    for k in range(1, layer_max + 1):
        for s in range(k + 1):
            out[layer_index(k, s)] = LT if (s == k and k >= 2) else CAMERA
        for col in range(k + 1, 2 * k):
            out[layer_index(k, col)] = MERGE
    return out


def class_values(layers, classes):
    """(3, n_pixels): per class, the sum of its techniques' unweighted contributions (RGB mean)."""
    unweighted = layers[:, 1].mean(axis=2)
    out = np.zeros((3, unweighted.shape[1]))
    for c in (CAMERA, LT, MERGE):
        rows = classes == c
        if rows.any():
            out[c] = unweighted[rows].sum(axis=0)
    return out


def _box(img, radius):
    from scipy.ndimage import uniform_filter  # here: 0.7 s to import, for variance-aware MIS only

    return uniform_filter(img, size=2 * radius + 1, mode="nearest")


def factors(s1, s2, count, width, height, radius=FILTER_RADIUS, cap=FACTOR_MAX):
    """(f_lt, f_merge) per pixel from per-class sums s1 and sums of squares s2 (3, n_pixels) over
    `count` pilot iterations: c = M / V (filtered), f = c_class / c_camera, clamped."""
    mean = s1 / count
    moment = s2 / count
    var = np.maximum(s2 - count * mean * mean, 0.0) / (count - 1)
    c = np.ones_like(mean)
    for k in range(3):
        m = _box(moment[k].reshape(height, width), radius).ravel()
        v = _box(var[k].reshape(height, width), radius).ravel()
        ok = (v > 0.0) & (m > 0.0)
        c[k, ok] = np.clip(m[ok] / v[ok], 1.0, cap)
    f_lt = np.clip(c[LT] / c[CAMERA], 1.0 / cap, cap)
    f_merge = np.clip(c[MERGE] / c[CAMERA], 1.0 / cap, cap)
    return f_lt, f_merge


class VarianceAware:
    """The bidirectional integrator with variance-aware MIS (mis "variance"): iterations 1 .. pilot
    with the plain heuristic, whose per-technique statistics give the per-pixel factors of all
    later iterations. Called as every integrator is, f(accel, sc, cam, prm, film)."""

    def __init__(self, n_pixels, pilot, params):
        self.n_pixels, self.pilot = int(n_pixels), int(pilot)
        self.params = params  # params(i): the Params the render gives iteration i
        self.values = {}  # pilot iteration -> its class_values
        self.f_lt = self.f_merge = None

    def _pilot_iteration(self, accel, sc, cam, prm, film, rfilter):
        """Render pilot iteration prm.iteration with technique layers, on a film with the filter
        rfilter (film.FilmFilter, None: the box); add it to film (None: a scratch run for the
        statistics only) and to the statistics."""
        lengths = max(prm.layer_max, min(prm.max_len, PILOT_LENGTHS))
        rows = len(layer_names(lengths))
        one = FilmArrays(
            np.zeros((self.n_pixels, 3)), np.zeros((rows, 2, self.n_pixels, 3)), rfilter
        )
        stored = bidirectional(accel, sc, cam, prm._replace(layer_max=lengths), one)
        if film is not None:
            film.sum[...] += one.sum
            if film.layers.shape[
                0
            ]:  # the render's own layers are the first rows (common.layer_index)
                film.layers[...] += one.layers[: film.layers.shape[0]]
        self.values.setdefault(prm.iteration, class_values(one.layers, technique_classes(lengths)))
        return stored

    def pixel_mis(self, accel, sc, cam, prm, rfilter=None):
        """The per-pixel constants of an iteration after the pilot (renders what the pilot
        lacks, on a film with the filter rfilter)."""
        if self.f_lt is None:
            for i in range(1, self.pilot + 1):
                if (
                    i not in self.values
                ):  # with iteration i's own parameters (its radius), as the render's
                    self._pilot_iteration(accel, sc, cam, self.params(i), None, rfilter)
            x = np.array(
                [self.values[i] for i in range(1, self.pilot + 1)]
            )  # summed in order: pure
            self.f_lt, self.f_merge = factors(
                x.sum(axis=0), (x * x).sum(axis=0), self.pilot, int(cam[C_W]), int(cam[C_H])
            )
        pm = pixel_mis(prm, self.n_pixels)
        return PixelMis(
            vm_w=pm.vm_w * self.f_merge,
            vc_w=pm.vc_w / self.f_merge,
            vm_norm=pm.vm_norm,
            radius2=pm.radius2,
            lt=self.f_lt.copy(),
            found=pm.found,
        )

    def __call__(self, accel, sc, cam, prm, film):
        if prm.iteration <= self.pilot:
            return self._pilot_iteration(accel, sc, cam, prm, film, film.filter)
        pm = self.pixel_mis(accel, sc, cam, prm, film.filter)
        return bidirectional(accel, sc, cam, prm, film, pm)
