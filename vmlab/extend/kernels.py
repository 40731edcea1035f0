"""Merge kernels: how a light vertex within the merge radius r of a camera vertex is weighted.

A kernel is a function k(t) of t = d^2 / r^2 in [0, 1], d the distance between the two vertices,
compiled with numba (a plain Python function is compiled here with numba.njit). Written in t it
does not depend on r, so vmlab normalises it once per kernel: merging estimates the density of
light vertices with the kernel (Silverman 1986, ch. 4, the multivariate kernels)

    K_r(d) = k(d^2 / r^2) / (pi r^2 I),   I = integral_0^1 k(t) dt,

which integrates to one over the disc of radius r (polar coordinates, t = rho^2 / r^2:
integral k dA = pi r^2 integral_0^1 k(t) dt). The merging estimator's 1 / (pi r^2 N) (engine
Params.vm_norm) is the box's K_r; a kernel multiplies each merge by its weight k(t) / I
(`MergeKernel.scale` = 1 / I). The built-in box (k = 1) is no kernel at all in the engine: its
merges are what they were, with no work added.

I is computed analytically for the built-ins and numerically for a user's kernel: composite
Gauss-Legendre quadrature in rho = sqrt(t) (integral_0^1 2 rho k(rho^2) d rho), 256 panels of 8
nodes, exact for a kernel polynomial in rho of degree < 15 and with an error below 1e-12 for a
smooth one; `MergeKernel.error` estimates it from a second rule of half the panels (a kink or jump
inside a panel makes it larger; vmlab.testing.check_merge_kernel checks the normalised kernel
against an independent rule).
"""

import functools
import inspect
import math
import os
import re
import warnings
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import VmlabError
from . import is_reference, load_function

KEY = "--merge-kernel"
# the merge stage takes the kernel as a function argument (camerapass.camera_merge), which numba
# calls an experimental feature, and says so at every compilation: vmlab uses it on purpose
warnings.filterwarnings(
    "ignore",
    message="First-class function type feature is experimental",
    category=numba.NumbaExperimentalFeatureWarning,
)


@numba.njit(cache=True)
def epanechnikov(t):
    """Epanechnikov's kernel, of least asymptotic mean integrated squared error (Silverman 1986,
    ch. 3 and 4): 1 - t, integral 1/2."""
    return 1.0 - t


@numba.njit(cache=True)
def biweight(t):
    """The biweight kernel (Silverman 1986, ch. 4): (1 - t)^2, integral 1/3."""
    return (1.0 - t) * (1.0 - t)


@numba.njit(cache=True)
def cone(t):
    """The cone filter of photon mapping (Jensen 2001, with k = 1): 1 - d / r, integral 1/3."""
    return 1.0 - math.sqrt(t)


# name -> (k, its integral over [0, 1]); box: None, the engine's uniform disc
BUILTIN = {"box": (None, 1.0), "epanechnikov": (epanechnikov, 0.5)}
BUILTIN.update(biweight=(biweight, 1.0 / 3.0), cone=(cone, 1.0 / 3.0))
MERGE_KERNELS = tuple(BUILTIN)

PANELS, NODES = 256, 8  # the quadrature of a user's kernel (the module's docstring)


@dataclass(frozen=True, eq=False)
class MergeKernel:
    """A merge kernel as the engine uses it: `func` k(t) (None: the box), `integral` I of k over
    [0, 1] and `error` an estimate of I's quadrature error (0 where I is exact)."""

    name: str
    func: object
    integral: float
    error: float = 0.0

    @property
    def scale(self):
        """1 / I: the factor that normalises k over the disc."""
        return 1.0 / self.integral

    @functools.cached_property
    def args(self):
        """The engine's kernel argument: None for the box (its merges as they always were), else
        the normalised weight k(t) / I, compiled into the merge stage (engine/camerapass.py
        merge_at). A function of its own, with 1 / I a constant in it: numba types a function
        argument by its identity, so each kernel compiles the merge stage once per process (and
        cannot cache it on disk: a dozen seconds here), the built-in box never."""
        return None if self.func is None else _normalised(self.func, self.scale)

    def weight(self, t):
        """The normalised weight k(t) / I of a merge at t = d^2 / r^2."""
        return 1.0 if self.func is None else self.scale * float(self.func(t))


def _normalised(k, scale):
    @numba.njit
    def weight(t):
        return scale * k(t)

    return weight


def merge_kernel(spec, key=KEY):
    """The MergeKernel of a setting's value: a built-in name, a reference module:function or
    file.py:function, or a function (numba-compiled, or plain Python, compiled here)."""
    if isinstance(spec, MergeKernel):
        return spec
    if isinstance(spec, str) and not is_reference(spec):
        if spec not in BUILTIN:
            raise VmlabError(
                f"{key}: unknown merge kernel {spec!r}; allowed: {', '.join(MERGE_KERNELS)} "
                "or module:function (docs/extending.md)"
            )
        return _builtin(spec)
    if isinstance(spec, str):
        return _user_kernel(spec, key)
    if callable(spec):
        return _kernel_of(spec, describe(spec), key)
    raise VmlabError(f"{key}: expected a merge kernel's name or function, got {spec!r}")


def absolute(reference):
    """A reference with its file's path made absolute (a Dask worker or a resumed run started in
    another folder loads the same file); a module's reference as it is."""
    where, _, name = reference.rpartition(":")
    if (where.endswith(".py") or "/" in where or os.sep in where) and os.path.isfile(where):
        return f"{os.path.abspath(where)}:{name}"
    return reference


def normalise_reference(reference, key=KEY):
    """A merge kernel's reference as settings keep it (absolute), once it loads and compiles."""
    reference = absolute(reference)
    merge_kernel(reference, key)
    return reference


# one MergeKernel per process and kernel: the merge stage numba compiles for it is this object's
@functools.cache
def _builtin(name):
    return MergeKernel(name, *BUILTIN[name])


@functools.cache
def _user_kernel(reference, key):
    return _kernel_of(load_function(reference, "merge kernel", key), reference, key)


def describe(func):
    """A function's name as settings and metadata show it: module:qualname."""
    return f"{getattr(func, '__module__', '?')}:{getattr(func, '__qualname__', repr(func))}"


@functools.cache
def _kernel_of(func, name, key):
    """func checked (one parameter t), compiled, and normalised: its MergeKernel."""
    py = getattr(func, "py_func", func)
    try:
        params = list(inspect.signature(py).parameters.values())
    except (TypeError, ValueError):
        params = None
    if params is not None and (
        len(params) != 1
        or params[0].kind not in (params[0].POSITIONAL_ONLY, params[0].POSITIONAL_OR_KEYWORD)
    ):
        raise VmlabError(
            f"{key} {name}: a merge kernel takes one argument, t = d^2 / r^2 in [0, 1] "
            f"(k(t) -> weight), not {py.__name__}{inspect.signature(py)}"
        )
    if not isinstance(func, numba.core.registry.CPUDispatcher):
        func = numba.njit(func)
    value = compile_kernel(func, name, key)
    if not math.isfinite(value):
        raise VmlabError(f"{key} {name}: k(0.5) = {value!r}; a merge kernel's weight is finite")
    integral, error = integrate(func)
    if not (math.isfinite(integral) and integral > 0.0):
        raise VmlabError(
            f"{key} {name}: its integral over [0, 1] is {integral!r}; a merge kernel's must be "
            "positive and finite (vmlab divides by it)"
        )
    if error > 1e-9 * integral:
        warnings.warn(
            f"{key} {name}: its integral over [0, 1], {integral:.10g}, is uncertain to about "
            f"{error:.2g} (a kink, jump or singularity inside (0, 1)?): the merges' weights are "
            "normalised only that well; vmlab.testing.kernels.check_merge_kernel measures it",
            stacklevel=2,
        )
    return MergeKernel(name, func, integral, error)


def compile_kernel(func, name, key=KEY):
    """func(0.5) as a float, compiling func for a float64 t; a kernel numba cannot compile is a
    VmlabError with numba's message shortened to its cause and the user's file and line."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", numba.NumbaWarning)
            value = func(0.5)
    except numba.core.errors.NumbaError as e:
        raise VmlabError(f"{key} {name}: numba cannot compile it: {shorten(e)}") from None
    except Exception as e:
        raise VmlabError(f"{key} {name}: k(0.5) raised {type(e).__name__}: {e}") from None
    try:
        return float(value)
    except (TypeError, ValueError):
        raise VmlabError(
            f"{key} {name}: k(0.5) returned {value!r}; a merge kernel returns a number"
        ) from None


def shorten(error):
    """numba's error as 'FILE, line N: the cause' (its first line that is no pipeline banner)."""
    text = str(error)
    where = re.search(r'File "([^"]+)", line (\d+)', text)
    cause = next(
        (
            line.strip()
            for line in text.splitlines()
            if line.strip()
            and not line.startswith(("Failed in", "During:", "File "))
            and "<source elided>" not in line
        ),
        type(error).__name__,
    )
    cause = re.sub(r"\x1b\[[0-9;]*m", "", cause)  # numba colours its messages on a terminal
    if where is None:
        return cause
    return f"{os.path.abspath(where.group(1))}, line {where.group(2)}: {cause}"  # numba's: relative


def integrate(func, panels=PANELS):
    """(I, error estimate): integral_0^1 k(t) dt by composite Gauss-Legendre in rho = sqrt(t),
    the estimate the difference from the same rule on half the panels."""
    fine = _rule(func, panels)
    return fine, abs(fine - _rule(func, panels // 2))


@functools.cache
def _nodes(panels):
    x, w = np.polynomial.legendre.leggauss(NODES)
    edges = np.arange(panels)[:, None] / panels
    rho = (edges + (x[None, :] + 1.0) / (2.0 * panels)).ravel()
    return rho, np.tile(w, panels) / (2.0 * panels)


def _rule(func, panels):
    rho, w = _nodes(panels)
    return math.fsum(wi * 2.0 * r * float(func(r * r)) for r, wi in zip(rho, w))


__all__ = [
    "BUILTIN",
    "MERGE_KERNELS",
    "MergeKernel",
    "biweight",
    "cone",
    "epanechnikov",
    "integrate",
    "merge_kernel",
]
