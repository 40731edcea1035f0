"""Checks for an MIS heuristic of your own (vmlab/extend/heuristics.py), ready for pytest:

    from vmlab.testing.mis import check_mis_heuristic

    def test_my_heuristic():
        check_mis_heuristic("my_module:my_heuristic")

The weights a heuristic gives the techniques that can build a path must sum to one for every path
and every set of enabled techniques, or the estimator is biased. check_mis_heuristic asks it for
the weight of every technique of random paths, for each of the 31 technique subsets, the
techniques' densities from the brute-force oracle (vmlab/testing/_oracle.py), and fails with an
AssertionError that shows the path and the weights where they do not. vmlab's own MIS tests run
it on the built-in heuristics (tests/test_mis.py).
"""

import itertools
import math

import numba
import numpy as np

from ..extend import is_reference, load_function
from ..extend.heuristics import CONN, LT, MERGE, NEE, S0, compile_heuristic
from . import _oracle

__all__ = ["SUBSETS", "PathDensities", "check_mis_heuristic", "heuristic_inputs", "random_paths"]

# a path as the checks take one (its density lists, N_light and r), and random ones
PathDensities, random_paths = _oracle.PathDensities, _oracle.random_paths

# every non-empty set of technique classes (--techniques-enabled)
SUBSETS = tuple(
    frozenset(c)
    for r in range(1, len(_oracle.CLASSES) + 1)
    for c in itertools.combinations(_oracle.CLASSES, r)
)


def heuristic_inputs(path, subset):
    """(log_np, enabled, kind) of a path (a PathDensities) with the technique classes in
    `subset` enabled: what the renderer passes a heuristic (its arrays of 2k entries), here from
    the oracle's products; and the oracle's techniques."""
    k = len(path.p_light)
    techs = _oracle.techniques(*path)
    forced = _oracle.purely_specular(path.spec)
    log_np = np.full(2 * k, -math.inf)
    enabled = np.zeros(2 * k, np.bool_)
    kind = np.zeros(2 * k, np.int64)
    for t in range(2 * k):  # the engine's classes by index (s = k light tracing, mis_full.py)
        kind[t] = S0 if t == 0 else LT if t == k else NEE if t == 1 else CONN if t < k else MERGE
    for tech in techs:
        i = tech.index(k)
        log_np[i] = tech.log_np
        enabled[i] = tech.possible and (tech.cls in subset or (forced and tech.cls == "s0"))
    return log_np, enabled, kind, techs


def check_mis_heuristic(heuristic, paths=None, n_paths=200, seed=0, subsets=SUBSETS, tol=1e-9):
    """Fail (AssertionError) unless `heuristic` gives weights that are finite and sum to one (within
    tol) over the techniques that can build each path, for every technique subset.

    heuristic: a reference ("module:function", "path/to/file.py:function"), a numba.njit function
    or a plain one of the signature vmlab.extend.heuristics describes; it must also compile as the
    renderer compiles it (a VmlabError names the file and line where it does not). paths: the
    paths to check, PathDensities (default: n_paths random_paths from seed). Returns what
    was checked: {"paths", "weights", "max_deviation"}."""
    name = heuristic if isinstance(heuristic, str) else getattr(heuristic, "__name__", heuristic)
    func = (
        load_function(heuristic, "MIS heuristic", "heuristic")
        if is_reference(heuristic)
        else heuristic
    )
    compile_heuristic(func, f"MIS heuristic {name}")
    weigh = func if isinstance(func, numba.core.registry.CPUDispatcher) else numba.njit(func)
    paths = list(random_paths(n_paths, seed) if paths is None else paths)
    checked, worst = 0, 0.0
    for path in paths:
        for subset in subsets:
            log_np, enabled, kind, techs = heuristic_inputs(path, subset)
            w = {
                t.name: float(weigh(log_np, enabled, kind, t.index(len(path.p_light))))
                for t in techs
                if enabled[t.index(len(path.p_light))]
            }
            if not w:
                continue
            total = math.fsum(w.values())
            checked += len(w)
            bad = [n for n, v in w.items() if not math.isfinite(v)]
            if bad or not abs(total - 1.0) <= tol:
                raise AssertionError(_failure(name, path, subset, techs, w, total, tol, bad))
            worst = max(worst, abs(total - 1.0))
    return {"paths": len(paths), "weights": checked, "max_deviation": worst}


def _failure(name, path, subset, techs, w, total, tol, bad):
    what = (
        f"gives {', '.join(bad)} a weight that is not finite"
        if bad
        else f"gives weights that sum to {total!r}, not 1 "
        f"(|sum - 1| = {abs(total - 1):.3g} > {tol:g})"
    )
    rows = "\n".join(
        f"    {t.name:>9} {t.cls:>5} log(n p) = {t.log_np: .6g}  weight {w.get(t.name, '-')}"
        for t in techs
    )
    return (
        f"MIS heuristic {name} {what} on a path of length k = {len(path.p_light)} with "
        f"--techniques-enabled {','.join(c for c in _oracle.CLASSES if c in subset)} "
        f"(N_light {path.n_light}, r {path.radius:.6g}); its techniques (weight '-': disabled or "
        f"impossible):\n{rows}\n  the path's lists: p_light {np.asarray(path.p_light).tolist()}, "
        f"p_camera {np.asarray(path.p_camera).tolist()}, p_nee {path.p_nee}, "
        f"spec {np.asarray(path.spec).tolist()}"
    )
