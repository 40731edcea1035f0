"""Algorithms as technique sets, radius schedules, and the per-iteration scalar parameters.

One engine renders every algorithm (as SmallVCM's VertexCM does): an algorithm is a
set of enabled techniques plus two flags. Techniques (s = light vertices, t = camera
vertices of the full path, Veach 1997 notation):

    s0     camera sub-path hits a light (t = k + 1)
    nee    next-event estimation: connect a camera vertex to a sampled light point (s = 1)
    conn   connect a camera vertex to a light sub-path vertex (s >= 2, t >= 2)
    lt     light tracing: connect a light vertex to the camera (t = 1)
    merge  vertex merging: a camera vertex merges with light vertices within r

MIS weights are renormalised over the enabled techniques. Purely specular camera
paths that reach a light are counted by s0 even when s0 is disabled, since no other
technique can build them; only the `lt` preset, traditional light tracing as in the
reference implementation, traces no camera paths at all.
"""

import math
from collections import namedtuple

from ..errors import VmlabError
from .mis import constants

TECHNIQUES = ("s0", "nee", "conn", "lt", "merge")

ALGORITHMS = {
    "el": dict(
        techniques=(),
        integrator="eye_light",
        description="eye light: |cos| times albedo at the first hit (preview)",
    ),
    "pt": dict(
        techniques=("s0", "nee"), description="path tracing with next-event estimation and MIS"
    ),
    "lt": dict(
        techniques=("lt",),
        integrator="light_tracing",
        description="traditional light tracing: light paths splatted to the camera, "
        "no camera paths (as SmallVCM: lights seen directly or through specular surfaces stay "
        "black)",
    ),
    "ppm": dict(
        techniques=("merge",),
        ppm=True,
        description="progressive photon mapping: merge at the first non-specular camera vertex, "
        "no MIS",
    ),
    "sppm": dict(
        techniques=("merge",),
        ppm=True,
        integrator="sppm",
        sequential=True,
        description="stochastic progressive photon mapping (Hachisuka and Jensen 2009): "
        "PPM with a radius and photon statistics per pixel; its iterations run in order",
    ),
    "bpm": dict(
        techniques=("merge",),
        description="bidirectional photon mapping: merging at every camera vertex, MIS",
    ),
    "bpt": dict(techniques=("s0", "nee", "conn", "lt"), description="bidirectional path tracing"),
    "vcm": dict(techniques=TECHNIQUES, description="vertex connection and merging"),
}
for _spec in ALGORITHMS.values():
    _spec.setdefault("integrator", "bidirectional")


def merges(algorithm, techniques=None):
    """Does the algorithm (with this technique subset, None: its own) use vertex merging?"""
    return "merge" in resolve_techniques(algorithm, techniques)[0]


def merging_only(algorithm, techniques=None):
    """Is every path it renders a merge (so the progressive-radius rate of Knaus and Zwicker
    applies)?"""
    return resolve_techniques(algorithm, techniques)[0] == ("merge",)


SCHEDULES = ("closed-form", "knaus-zwicker", "constant")
# where the merge radius comes from: "global", the schedule's r_i for every pixel; "sppm", a radius
# per pixel from stochastic progressive photon mapping's photon statistics
# (engine/sppm.py SppmRadii)
RADIUS_MODES = ("global", "sppm")
# the MIS weights: "power", Mis(p) = p^beta (beta = --mis-beta, 2 by default); "balance", beta = 1;
# "correlation", the balance heuristic with merging's densities corrected for correlation
# (Grittmann et al. 2021; engine/mis_full.py); "variance", the --mis-beta heuristic with per-pixel
# factors on light tracing and merging from pilot iterations (Grittmann et al. 2019;
# engine/variance.py)
MIS_MODES = ("power", "balance", "correlation", "variance")

Params = namedtuple(
    "Params",
    [
        "seed",
        "iteration",
        "max_len",
        "n_light",
        "n_pixels",
        "en_s0",
        "en_nee",
        "en_conn",
        "en_lt",
        "en_merge",  # 1.0 or 0.0
        "ppm",  # 1: merge only at the first non-specular camera vertex, weight 1
        "beta",  # MIS exponent: 2 power heuristic, 1 balance heuristic
        "vm_w",  # Mis(eta_VCM) if merging is enabled else 0   (mis.constants)
        "vc_w",  # Mis(1 / eta_VCM)
        "radius",  # merge radius r of this iteration (the merge grid squares it)
        "vm_norm",  # 1 / (pi r^2 n_light): the merging estimator's normalisation (tech. rep. (18))
        "layer_max",  # per-technique layers for path lengths 1..layer_max (0: off)
        "mis_mode",  # MIS_RECURSIVE: dVCM / dVC / dVM (mis.py); MIS_FULL: the full density lists
        # (mis_full.py), the power heuristic of exponent beta; MIS_CORRELATION: those lists,
        # correlation-aware
    ],
)

MIS_RECURSIVE, MIS_FULL, MIS_CORRELATION = 0, 1, 2


def resolve_techniques(algorithm, techniques=None):
    """(enabled technique tuple, ppm flag, light-only flag) for an algorithm and an optional
    subset."""
    if algorithm not in ALGORITHMS:
        raise VmlabError(
            f"--algorithm: unknown algorithm {algorithm!r}; allowed: {', '.join(ALGORITHMS)}"
        )
    spec = ALGORITHMS[algorithm]
    ppm = bool(spec.get("ppm", False))
    light_only = spec["integrator"] == "light_tracing"
    if techniques is None or algorithm == "el":
        return tuple(spec["techniques"]), ppm, light_only
    if isinstance(techniques, str):
        techniques = [t.strip() for t in techniques.split(",") if t.strip()]
    techniques = tuple(techniques)
    bad = [t for t in techniques if t not in TECHNIQUES]
    if bad:
        raise VmlabError(
            f"--techniques-enabled: unknown technique(s) {', '.join(map(repr, bad))}; "
            f"allowed: {', '.join(TECHNIQUES)}"
        )
    if not techniques:
        raise VmlabError(
            f"--techniques-enabled: the technique set is empty; choose from {', '.join(TECHNIQUES)}"
        )
    if ppm and set(techniques) != {"merge"}:
        raise VmlabError(
            f"--techniques-enabled: {algorithm} is merging only; "
            "use bpm or vcm for other technique sets"
        )
    if light_only and set(techniques) != {"lt"}:
        raise VmlabError(
            "--techniques-enabled: lt is light tracing only; "
            "use bpt or vcm for other technique sets"
        )
    return tuple(t for t in TECHNIQUES if t in techniques), ppm, light_only


def radius_at(iteration, r1, alpha, schedule):
    """Merge radius of iteration i = 1, 2, ...

    closed-form:   r_i = r_1 i^((alpha - 1) / 2)                 (VCM paper, Sec. 5; SmallVCM)
    knaus-zwicker: r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1)        (Knaus and Zwicker 2011, eq. 14)
    constant:      r_i = r_1
    Each is a pure function of i, so iterations can run anywhere in any order.
    """
    if schedule == "constant":
        return r1
    if schedule == "closed-form":
        return r1 * iteration ** ((alpha - 1.0) / 2.0)
    if schedule == "knaus-zwicker":
        # r_i^2 = r_1^2 prod_{j=1}^{i-1} (j + alpha) / (j + 1)
        #       = r_1^2 Gamma(i + alpha) / (Gamma(1 + alpha) Gamma(i + 1))
        log_ratio = (
            math.lgamma(iteration + alpha) - math.lgamma(1.0 + alpha) - math.lgamma(iteration + 1.0)
        )
        return r1 * math.exp(0.5 * log_ratio)
    raise VmlabError(
        f"--schedule: unknown radius schedule {schedule!r}; allowed: {', '.join(SCHEDULES)}"
    )


def make_params(
    seed,
    iteration,
    max_len,
    n_light,
    n_pixels,
    techniques,
    ppm,
    beta,
    radius,
    layer_max,
    mis_mode=MIS_RECURSIVE,
):
    en = {t: (1.0 if t in techniques else 0.0) for t in TECHNIQUES}
    vm_w, vc_w, vm_norm = constants(float(radius), int(n_light), float(beta), "merge" in techniques)
    return Params(
        seed=int(seed),
        iteration=int(iteration),
        max_len=int(max_len),
        n_light=int(n_light),
        n_pixels=int(n_pixels),
        en_s0=en["s0"],
        en_nee=en["nee"],
        en_conn=en["conn"],
        en_lt=en["lt"],
        en_merge=en["merge"],
        ppm=1 if ppm else 0,
        beta=float(beta),
        vm_w=vm_w,
        vc_w=vc_w,
        radius=float(radius),
        vm_norm=vm_norm,
        layer_max=int(layer_max),
        mis_mode=int(mis_mode),
    )
