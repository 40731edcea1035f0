"""A brute-force path-space oracle for the MIS weights of vmlab's VCM engine.

Given one complete path x_0 ... x_k (x_0 on the light, x_k the pinhole camera) the oracle
computes, vertex by vertex and without any recursion, the density with which every
technique of the engine could have produced that path, and from those densities the MIS
weights over any enabled technique set and any exponent beta.  It is written for
clarity, not speed: plain Python and numpy.  The renderer's kernels are used only as the
*local* sampling densities of one vertex (the BSDF's `evaluate`, `lobe_probabilities`,
`continuation`, `is_delta`, `orient_normal`); the densities of the light and of the
camera are written out here from the sampling procedures that lights.py and camera.py
document, and all of the path-space bookkeeping is done here from first principles.

Techniques (Veach's s light vertices and t camera vertices, s + t = k + 1)
--------------------------------------------------------------------------
  ("s0")     s = 0: the camera sub-path samples x_{k-1}, ..., x_1 and then hits x_0 on the
             light
  ("nee")    s = 1: next-event estimation: x_0 is picked by the light's `illuminate`
  ("conn")   2 <= s <= k-1: a light sub-path x_0..x_{s-1} (started by `emit`) connected to a
             camera sub-path x_k..x_s
  ("lt")     s = k: light tracing (t = 1): x_{k-1} connected to the camera; N_light samples
  ("merge")  merge at j, 1 <= j <= k-1: the light sub-path samples x_0..x_j, the camera
             sub-path x_k..x_j, and the two x_j are merged; N_light pi r^2 samples
A path of length k = 1 (the light seen directly) can only be built by s = 0: the engine
never connects the light's own vertex to the camera.

Densities (area measure; x_0 of an infinite light is a direction, in solid angle)
---------------------------------------------------------------------------------
  light side, p_L[i]: the density with which the light sub-path produces x_i
    p_L[0]  light selection times the position density of `emit` (area light: 1 / A;
            background: the direction, 1 / (4 pi); point and directional: a delta, dropped,
            since every technique that can build the path carries the same one)
    p_L[1]  finite lights: the emission direction density (area: cos_0 / pi, point: 1 / (4 pi))
            times |cos_1| / d^2;  infinite lights: the ray's start, uniform on the disc of
            the scene's bounding sphere, projected onto the surface: |cos_1| / (pi R^2)
    p_L[i]  (i >= 2) the BSDF density at x_{i-1} (sampling the direction to x_i, given the
            direction to x_{i-2}) times the continuation probability of x_{i-1}, times |cos_i| / d^2
  camera side, p_C[i]: the density with which the camera sub-path produces x_i
    p_C[k-1] the camera's solid-angle density of the primary ray f^2 / cos^3 (unit pixel
             area on the image plane) times |cos_{k-1}| / d^2
    p_C[i]   (1 <= i <= k-2) BSDF density at x_{i+1} times its continuation, times |cos_i| / d^2
    p_C[0]   area light: BSDF density at x_1 toward x_0 times continuation times cos_0 / d^2;
             background: the same BSDF density (solid angle); point, directional: 0
  next event, p_nee: selection times the area density with which `illuminate` picks x_0
             (area: 1 / A; background: 1 / (4 pi) in solid angle; point and directional: the
             same delta as p_L[0], dropped)
Then
  p(s = 0)   = prod_{i=0}^{k-1} p_C[i]
  p(s = 1)   = p_nee * prod_{i=1}^{k-1} p_C[i]
  p(s >= 2)  = prod_{i=0}^{s-1} p_L[i] * prod_{i=s}^{k-1} p_C[i]
  p(merge j) = prod_{i=0}^{j} p_L[i] * prod_{i=j}^{k-1} p_C[i] * pi r^2
with sample counts n = 1, except n = N_light for light tracing and for merging: the products
that vmlab/testing/_oracle.py (shared with vmlab.testing's checks of a user's heuristic) writes out
over these lists.

Specular vertices (mirror, glass: `bsdf.is_delta`)
--------------------------------------------------
A specular vertex scatters only into discrete directions: its "density" is the discrete
probability of the lobe (reflection or refraction) times the continuation probability,
times a Dirac delta in solid angle.  A technique can build the path only if the specular
vertex lies strictly inside one of its sub-paths: a connection edge or a merge at a
specular vertex has density 0 (the BSDF evaluated in a direction that was sampled
independently is 0 almost surely), and so has s = 0 for point and directional lights
(a camera ray never hits them).  Every technique that can build the path carries one
delta per specular vertex; the deltas cancel in the weights and are dropped.  This is
the convention of the VCM technical report and of SmallVCM (and the engine's: specular
scattering multiplies dVC and dVM by Mis(cos_out) only): the solid-angle delta of the
direction sampled forward and that of the direction sampled in reverse are taken to be
equal.  For a mirror that is the exact change of variables.  For refraction the exact
Jacobian between the two, d omega_t / d omega_i = (eta_i^2 cos_i) / (eta_t^2 cos_t), is
set to 1 by the convention; the weights remain a partition of unity over the techniques
(so the estimator stays unbiased), they are just not exactly the power heuristic there.

Weights
-------
  w_T = (n_T p_T)^beta / sum over enabled techniques U with p_U > 0 of (n_U p_U)^beta,
computed in log space so that products of many small densities do not underflow (_oracle.weights).
Technique classes are enabled as a set; a purely specular camera path (x_1 .. x_{k-1} all
specular, including k = 1) is always counted by s = 0 whether or not "s0" is enabled,
since nothing else can build it.
"""

import math
from dataclasses import dataclass

import numpy as np

from vmlab.kernels import bsdf
from vmlab.layout import (
    C_F,
    C_FWD,
    L_AREA,
    L_AREA_COL,
    L_BACKGROUND,
    L_DIRECTIONAL,
    L_N,
    L_POINT,
    L_TYPE,
)
from vmlab.testing import _oracle


@dataclass
class Path:
    """One complete path x_0 (light) ... x_k (camera).

    pos[i], nrm[i] (geometric unit normal, any orientation) and mat[i] for the scattering
    vertices 1 <= i <= k - 1; pos[0] is the point on an area or point light (unused for
    infinite lights), nrm[0] the area light's normal; pos[k] the camera position.
    omega: for infinite lights the direction in which the light travels toward x_1."""

    sc: object  # SceneArrays
    cam: np.ndarray  # vmlab.kernels.camera.camera_array
    light: int  # row of sc.lights that x_0 lies on
    pos: np.ndarray  # (k + 1, 3)
    nrm: np.ndarray  # (k + 1, 3)
    mat: np.ndarray  # (k + 1,) int, -1 at the two ends
    omega: np.ndarray | None = None

    @property
    def k(self):
        return len(self.pos) - 1

    @property
    def light_type(self):
        return int(self.sc.lights[self.light, L_TYPE])

    @property
    def finite_light(self):
        return self.light_type in (L_AREA, L_POINT)

    @property
    def delta_light(self):
        return self.light_type in (L_POINT, L_DIRECTIONAL)

    def to_light(self, i):
        """Unit direction from x_i toward x_{i-1} (toward the light, for an infinite light at
        i = 1)."""
        if i == 1 and not self.finite_light:
            return -np.asarray(self.omega, float)
        return unit(self.pos[i - 1] - self.pos[i])

    def to_camera(self, i):
        """Unit direction from x_i toward x_{i+1}."""
        return unit(self.pos[i + 1] - self.pos[i])

    def specular(self, i):
        """Does scattering vertex x_i (1 <= i <= k-1) scatter only specularly?"""
        m = int(self.mat[i])
        n = oriented_normal(self.sc, m, self.nrm[i], self.to_camera(i))
        return bool(bsdf.is_delta(self.sc.mats, m, float(np.dot(n, self.to_camera(i)))))

    def describe(self):
        kinds = {
            L_AREA: "area",
            L_POINT: "point",
            L_DIRECTIONAL: "directional",
            L_BACKGROUND: "background",
        }
        rows = [f"k={self.k} light {self.light} ({kinds[self.light_type]}), omega={self.omega}"]
        for i in range(self.k + 1):
            tag = (
                "light"
                if i == 0
                else "camera"
                if i == self.k
                else (f"mat {int(self.mat[i])}{' specular' if self.specular(i) else ''}")
            )
            rows.append(
                f"  x{i} = {np.array2string(self.pos[i], precision=17)} "
                f"n = {np.array2string(self.nrm[i], precision=17)} {tag}"
            )
        return "\n".join(rows)


def unit(v):
    v = np.asarray(v, float)
    return v / math.sqrt(float(np.dot(v, v)))


def oriented_normal(sc, m, n, w_fix):
    """The BSDF's own normal convention (two-sided materials face w_fix)."""
    return np.array(
        bsdf.orient_normal(
            sc.mats,
            m,
            float(n[0]),
            float(n[1]),
            float(n[2]),
            float(w_fix[0]),
            float(w_fix[1]),
            float(w_fix[2]),
        )
    )


def scatter_density(sc, m, n_geom, w_fix, w_gen):
    """Local density with which a sub-path that reached a vertex from direction w_fix
    continues in direction w_gen: solid-angle BSDF sampling density times the Russian
    roulette continuation probability.  For a specular vertex: the discrete probability of
    the lobe that turns w_fix into w_gen (reflection if both lie on one side) times the
    continuation probability (the delta is dropped, see the module docstring)."""
    n = oriented_normal(sc, m, n_geom, w_fix)
    cos_fix = float(np.dot(n, w_fix))
    cont = bsdf.continuation(sc.mats, m, tuple(n), tuple(w_fix))
    if bsdf.is_delta(sc.mats, m, cos_fix):
        pd, pp, pr, pt, _, _ = bsdf.lobe_probabilities(sc.mats, m, cos_fix)
        reflect = cos_fix * float(np.dot(n, w_gen)) > 0.0
        return (pr if reflect else pt) * cont
    pdf_w = bsdf.evaluate(sc.mats, m, tuple(n), tuple(w_fix), tuple(w_gen))[4]
    return pdf_w * cont


def area_factor(path, i_from, i_to):
    """|cos at x_to| / distance^2: solid angle at x_from -> area at x_to (both finite points)."""
    d = path.pos[i_to] - path.pos[i_from]
    d2 = float(np.dot(d, d))
    n = path.nrm[i_to]
    return abs(float(np.dot(n, d))) / math.sqrt(d2) / d2


def camera_ray_density(cam, w):
    """Solid-angle density of the camera's primary ray direction w: a uniform point on a
    pixel of unit area on the image plane at distance f, seen at angle theta: f^2 / cos^3."""
    c = float(np.dot(cam[C_FWD : C_FWD + 3], w))
    if c <= 0.0:
        return 0.0
    return cam[C_F] ** 2 / c**3


def densities(path):
    """(p_L, p_C, p_nee): the per-vertex densities of the module docstring, as floats."""
    sc, k, l = path.sc, path.k, path.light
    pick = float(sc.light_pmf[l])
    R = float(sc.bounds[3])
    t = path.light_type
    p_L = [0.0] * k
    p_C = [0.0] * k
    # the light's own vertex
    if t == L_AREA:
        inv_area = 1.0 / float(sc.lights[l, L_AREA_COL])
        p_L[0] = pick * inv_area
        p_nee = pick * inv_area
    elif t == L_BACKGROUND:
        p_L[0] = pick / (4.0 * math.pi)
        p_nee = pick / (4.0 * math.pi)
    else:  # point and directional: a delta in position or direction, the same for emit and
        # illuminate
        p_L[0] = pick
        p_nee = pick
    if k >= 2:
        # x_1 from the emitted ray
        if t == L_AREA:
            n_l = sc.lights[l, L_N : L_N + 3]
            cos0 = float(np.dot(n_l, unit(path.pos[1] - path.pos[0])))
            p_L[1] = max(cos0, 0.0) / math.pi * area_factor(path, 0, 1)
        elif t == L_POINT:
            p_L[1] = 1.0 / (4.0 * math.pi) * area_factor(path, 0, 1)
        else:
            p_L[1] = abs(float(np.dot(path.nrm[1], path.omega))) / (math.pi * R * R)
        # later light vertices
        for i in range(2, k):
            p = scatter_density(
                sc,
                int(path.mat[i - 1]),
                path.nrm[i - 1],
                path.to_light(i - 1),
                path.to_camera(i - 1),
            )
            p_L[i] = p * area_factor(path, i - 1, i)
    # the camera's first vertex
    w = (
        unit(path.pos[k - 1] - path.pos[k])
        if (k >= 2 or path.finite_light)
        else -np.asarray(path.omega, float)
    )
    p_cam_w = camera_ray_density(path.cam, w)
    if k >= 2:
        p_C[k - 1] = p_cam_w * area_factor(path, k, k - 1)
        for i in range(1, k - 1):
            p = scatter_density(
                sc,
                int(path.mat[i + 1]),
                path.nrm[i + 1],
                path.to_camera(i + 1),
                path.to_light(i + 1),
            )
            p_C[i] = p * area_factor(path, i + 1, i)
        if t == L_AREA or t == L_BACKGROUND:
            p = scatter_density(
                sc, int(path.mat[1]), path.nrm[1], path.to_camera(1), path.to_light(1)
            )
            if t == L_AREA:
                cos0 = float(np.dot(sc.lights[l, L_N : L_N + 3], unit(path.pos[1] - path.pos[0])))
                p_C[0] = p * area_factor(path, 1, 0) if cos0 > 0.0 else 0.0  # one-sided emitter
            else:
                p_C[0] = p
    else:  # k = 1: the camera ray itself reaches the light
        if t == L_AREA:
            p_C[0] = p_cam_w * area_factor(path, 1, 0)
        elif t == L_BACKGROUND:
            p_C[0] = p_cam_w
    return p_L, p_C, p_nee


def lists(path):
    """(p_L, p_C, p_nee, spec) of a path: densities() and its specular vertices."""
    p_L, p_C, p_nee = densities(path)
    return p_L, p_C, p_nee, [False] + [path.specular(i) for i in range(1, path.k)] + [False]


def path_densities(path, n_light, radius):
    """The path as vmlab.testing takes one (_oracle.PathDensities)."""
    return _oracle.PathDensities(*lists(path), n_light, radius)


def techniques(path, n_light, radius):
    """Every technique of the engine for this path, with log(n_T p_T) (-inf: cannot build it):
    the products of vmlab/testing/_oracle.py over its density lists (a delta light's p_C[0] is 0,
    so s = 0 cannot build the path)."""
    return _oracle.techniques(*lists(path), n_light, radius)


def purely_specular_camera_path(path):
    return all(path.specular(i) for i in range(1, path.k))


def weights(path, techs, enabled, beta, factors=None):
    """{name: weight} over all techniques: (n p)^beta normalised over the enabled techniques
    that can build the path (0 for the others). factors: {class: c} multiplies a class's
    (n p)^beta by c (variance-aware MIS; default 1). A per-pixel radius is techniques()'s radius."""
    return _oracle.weights(techs, enabled, beta, purely_specular_camera_path(path), factors)
