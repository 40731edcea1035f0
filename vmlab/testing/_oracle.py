"""The brute-force MIS oracle's path-space half: from a path's per-vertex density lists, the density
with which every technique of vmlab's engine builds the path, and the power heuristic's weights.

No recursion and no prefix sums: each technique's density is the product written out below, in
plain Python, for clarity and not for speed. tests/oracle.py computes the lists themselves from a
path's vertices and the renderer's BSDFs (its docstring derives them); this module takes them as
given, so that vmlab.testing can check a user's heuristic on random lists too.

A path x_0 (on the light) .. x_k (the camera) is given by

    p_light[i]   density with which the light sub-path makes x_i        (i = 0 .. k-1)
    p_camera[i]  density with which the camera sub-path makes x_i       (i = 0 .. k-1)
    p_nee        density with which next-event estimation picks x_0
    spec[i]      x_i scatters only specularly                           (i = 0 .. k; 0 and k False)

(area measure; 0 where a sub-path cannot make the vertex: p_camera[0] of a point light), an
iteration's N_light light paths and merge radius r. The techniques (Veach's s light vertices):

    s = 0      prod p_camera[0 .. k-1]
    s = 1      p_nee prod p_camera[1 .. k-1]                      x_1 not specular
    s >= 2     prod p_light[0 .. s-1] prod p_camera[s .. k-1]      x_{s-1}, x_s not specular
               (s = k: light tracing, N_light samples)
    merge j    prod p_light[0 .. j] prod p_camera[j .. k-1]       x_j not specular
               pi r^2 N_light                                    (j = 1 .. k-1)

A path of length k = 1 (the light seen directly) only s = 0 builds. A purely specular camera path
(x_1 .. x_{k-1} all specular) counts s = 0 whether or not its class is enabled: nothing else can
build it.
"""

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

CLASSES = ("s0", "nee", "conn", "lt", "merge")  # params.TECHNIQUES, in its order
NEG_INF = -math.inf

# One path's lists (above) with the iteration's light-path count and radius.
PathDensities = namedtuple(
    "PathDensities", ["p_light", "p_camera", "p_nee", "spec", "n_light", "radius"]
)


@dataclass
class Technique:
    name: str  # "s=2", "merge@3", ...
    cls: str  # one of CLASSES
    log_np: float  # log(n_T p_T); -inf when the technique cannot build the path
    count: float  # n_T

    @property
    def possible(self):
        return self.log_np > NEG_INF

    def index(self, k):
        """Its place in the engine's order (engine/mis_full.py): s at s, merge@j at k + j."""
        s, _, j = self.name.partition("@")
        return k + int(j) if j else int(s[2:])


def _log(x):
    return math.log(x) if x > 0.0 else NEG_INF


def techniques(p_light, p_camera, p_nee, spec, n_light, radius):
    """Every technique for a path given by its lists, with log(n_T p_T) (-inf: cannot build
    it)."""
    k = len(p_light)
    lL = [_log(p) for p in p_light]
    lC = [_log(p) for p in p_camera]
    out = [Technique("s=0", "s0", sum(lC), 1.0)]
    if k == 1:
        return out
    # s = 1 (next event): x_1 must be able to evaluate its BSDF toward the light
    lp = _log(p_nee) + sum(lC[1:]) if not spec[1] else NEG_INF
    out.append(Technique("s=1", "nee", lp, 1.0))
    # 2 <= s <= k: connections and light tracing; both ends of the connecting edge non-specular
    for s in range(2, k + 1):
        ok = not spec[s - 1] and not spec[s]  # spec[k] (the camera) is False
        n = float(n_light) if s == k else 1.0
        lp = math.log(n) + sum(lL[:s]) + sum(lC[s:]) if ok else NEG_INF
        out.append(Technique(f"s={s}", "lt" if s == k else "conn", lp, n))
    # merging at camera vertex x_j
    eta = math.pi * radius * radius * n_light
    for j in range(1, k):
        lp = math.log(eta) + sum(lL[: j + 1]) + sum(lC[j:]) if not spec[j] else NEG_INF
        out.append(Technique(f"merge@{j}", "merge", lp, float(n_light)))
    return out


def purely_specular(spec):
    """Is the camera path x_1 .. x_{k-1} purely specular (so that only s = 0 builds it)?"""
    return all(spec[1 : len(spec) - 1])


def weights(techs, enabled, beta, forced_s0=False, factors=None):
    """{name: weight} over all techniques: (n p)^beta normalised over the enabled classes'
    techniques that can build the path (0 for the others); forced_s0 counts s = 0 whatever the
    set. factors: {class: c} multiplies a class's (n p)^beta by c (default 1)."""
    enabled = set(enabled) | ({"s0"} if forced_s0 else set())
    factors = factors or {}
    logs = {
        t.name: beta * t.log_np + math.log(factors.get(t.cls, 1.0))
        for t in techs
        if t.possible and t.cls in enabled
    }
    out = {t.name: 0.0 for t in techs}
    if not logs:
        return out
    top = max(logs.values())
    z = sum(math.exp(v - top) for v in logs.values())
    for name, v in logs.items():
        out[name] = math.exp(v - top) / z
    return out


def random_paths(n, seed=0):
    """n random PathDensities: lengths 1 .. 10, densities log-uniform over eight decades, specular
    vertices (a purely specular camera path now and then), an s = 0 the path's light cannot
    build (a point light's zero p_camera[0]), radii and light-path counts as tests/test_mis.py
    draws them."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        k = int(rng.integers(1, 11))
        p_light = 10.0 ** rng.uniform(-4.0, 4.0, k)
        p_camera = 10.0 ** rng.uniform(-4.0, 4.0, k)
        if rng.random() < 0.15:
            p_camera[0] = 0.0
        spec = np.zeros(k + 1, np.bool_)
        spec[1:k] = rng.random(k - 1) < (0.9 if rng.random() < 0.1 else 0.25)
        yield PathDensities(
            p_light,
            p_camera,
            float(10.0 ** rng.uniform(-4.0, 4.0)),
            spec,
            int(round(10.0 ** rng.uniform(0.0, 6.0))),
            float(10.0 ** rng.uniform(-4.0, -0.5)),
        )
