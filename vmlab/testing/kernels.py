"""check_merge_kernel: the properties a merge kernel must have, as a test a researcher runs on
their own (vmlab.extend.kernels, docs/extending.md):

    from vmlab.testing.kernels import check_merge_kernel

    def test_my_kernel():
        check_merge_kernel("my_kernels.py:triweight")

It fails (AssertionError) with what went wrong: a kernel that does not load or compile, a weight
that is negative or not finite somewhere on the disc, or one that after vmlab's normalisation
does not integrate to one over the disc within `tol`.
"""

import math

import numba
import numpy as np

from ..errors import VmlabError
from ..extend.kernels import merge_kernel

# the independent rule: midpoint cells of a GRID x GRID lattice over the unit disc's square. Its
# error comes from the disc's edge, the cells it cuts: measured 2.7e-5 for the box (whose weight
# jumps there: the lattice points in a circle, Gauss's circle problem) and below 1e-8 for the
# built-ins that vanish at the edge, well inside TOLERANCE
GRID = 2000
TOLERANCE = 1e-3


@numba.njit(cache=False)
def _disc(k, scale, n):
    """(integral over the unit disc of the normalised kernel scale * k(x^2 + y^2) / pi, least
    weight and its t, largest weight, t of the first weight that is not finite or -1): the midpoint
    rule on an n x n lattice."""
    h = 2.0 / n
    total, lo, t_lo, hi, bad = 0.0, np.inf, 0.0, -np.inf, -1.0
    for i in range(n):
        x = -1.0 + (i + 0.5) * h
        for j in range(n):
            y = -1.0 + (j + 0.5) * h
            t = x * x + y * y
            if t <= 1.0:
                w = scale * k(t)
                if not np.isfinite(w):
                    if bad < 0.0:
                        bad = t
                    continue
                total += w
                if w < lo:
                    lo, t_lo = w, t
                hi = max(hi, w)
    return total * h * h / np.pi, lo, t_lo, hi, bad


@numba.njit(cache=True)
def _one(t):
    return 1.0


def _weight(mk, t):
    try:
        return mk.weight(t)
    except Exception as e:
        raise AssertionError(
            f"merge kernel {mk.name}: at t = {t:g} it raised {type(e).__name__}: {e}"
        ) from None


def check_merge_kernel(kernel, tol=TOLERANCE, grid=GRID):
    """Check a merge kernel (a built-in name, module:function, a function, or a
    vmlab.extend.kernels.MergeKernel): it compiles, its normalised weight k(t) / I is finite and
    non-negative on the disc and at t = 0 and 1, and it integrates to one over the unit disc within
    tol by an independent rule (a lattice over the disc, not vmlab's quadrature in t). Returns
    dict(integral, least, largest, normalisation_error) of what it measured."""
    try:
        mk = merge_kernel(kernel, key="check_merge_kernel")
    except VmlabError as e:
        raise AssertionError(str(e)) from None
    name = mk.name
    integral, lo, t_lo, hi, bad = _disc(mk.func or _one, mk.scale, int(grid))
    ends = [(_weight(mk, t), t) for t in (0.0, 1.0)]  # the lattice has neither
    bad = next((t for w, t in ends if not math.isfinite(w)), bad)
    if bad >= 0.0:
        raise AssertionError(f"merge kernel {name}: a weight that is not finite at t = {bad:.6g}")
    least, t = min(ends + [(lo, t_lo)])
    if least < 0.0:
        raise AssertionError(
            f"merge kernel {name}: a negative weight {least:.6g} at t = {t:.6g}; a kernel's "
            "weights are >= 0 (a merge adds light, it never takes it away)"
        )
    if not abs(integral - 1.0) <= tol:
        raise AssertionError(
            f"merge kernel {name}: its normalised weight integrates to {integral:.6g} over the "
            f"disc, not 1 (tolerance {tol:g}); vmlab's integral of k over [0, 1] was "
            f"{mk.integral:.12g} (estimated error {mk.error:.2g})"
        )
    return dict(integral=integral, least=lo, largest=hi, normalisation_error=mk.error)


__all__ = ["GRID", "TOLERANCE", "check_merge_kernel"]
