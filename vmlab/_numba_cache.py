"""Numba's on-disk cache, keyed on the source of every kernel module and healed when damaged, and
the two compile-time tools every kernel module uses: `shared` helpers and the `if_present` switch.

numba's `cache=True` notices edits only to the file that defines a function, not to
functions it inlines from other files, so a stale kernel could survive an edit of
bsdf.py. Putting the cache under a hash of all of vmlab's sources makes any edit
start a fresh cache, and lets every process (threads, Dask workers) share the same
compiled kernels. A cache file that cannot be read (a truncated or overwritten index or data
file) is set aside and its kernel compiled again, said once per process (_report_damage).
numba's internals are reached through _numba_internals.py only.
"""

import hashlib
import os
import sys

import numba
from numba import types
from numba.extending import overload

from ._numba_internals import guard_cache, set_cache_dir, shared_dispatcher

# every file that defines a kernel or a constant compiled into one
KERNEL_SOURCES = (
    "_numba_cache.py",
    "_numba_internals.py",
    "kernels",
    "engine",
    "layout.py",
    "accel.py",
    "embree.py",
    "mergegrid.py",
    "parallel.py",
    os.path.join("scene", "scene.py"),
)


def configure():
    root = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha1(numba.__version__.encode())
    for rel in KERNEL_SOURCES:
        path = os.path.join(root, rel)
        files = (
            [path]
            if path.endswith(".py")
            else sorted(os.path.join(path, f) for f in os.listdir(path) if f.endswith(".py"))
        )
        for f in files:
            with open(f, "rb") as fh:
                h.update(f[len(root) :].encode() + fh.read())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("VMLAB_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "vmlab")),
        "numba",
    )
    path = os.path.join(base, h.hexdigest()[:16])
    set_cache_dir(path)
    guard_cache(_report_damage)
    return path


_damage_reported = False


def _report_damage(path, error):
    """One line on stderr for the first damaged cache file of a process (the rest are set aside
    silently: one damaged file usually comes with others, and each costs only a compilation)."""
    global _damage_reported
    if not _damage_reported:
        _damage_reported = True
        print(
            f"vmlab: the numba cache file {path} could not be read ({type(error).__name__}: "
            f"{error}); set it aside as {os.path.basename(path)}.damaged and compiling its "
            "kernel again",
            file=sys.stderr,
        )


def shared(func=None, **options):
    """@njit(cache=True, **options) for a helper that kernels call (not inlined): compiled once
    per process for all its callers, whatever the integer width or constancy of their arguments.

    numba compiles a jitted callee for the exact argument types of each call site, literal
    constants included, so `evaluate(..., False)`, `evaluate(..., True)` and `evaluate(...,
    from_light)` were three compilations of one 90-line function, and an int32 material
    index beside an int64 one two more (16 of the 58 compilations of a cold pt render,
    docs/performance.md). Calls are typed here with literals dropped and signed integers
    widened to int64; the call site casts its arguments, which loses no value."""
    if func is None:
        return lambda f: shared(f, **options)
    if numba.config.DISABLE_JIT:
        return func
    return shared_dispatcher(func, **options)


def if_present(x, fn, args, otherwise):
    """fn(*args) where x is there, `otherwise` where x is None: decided by x's type when a kernel is
    compiled, so a kernel compiled for None never compiles fn. Renders with the recursive weights
    (PathState.mis None) skip the non-recursive MIS this way (`if_present(ps.mis, ...)`,
    mis_full.py; it took a third of a cold start's compilation, docs/performance.md), uniform
    renders the per-pixel MIS (mis.py), scenes without textures the texture lookups
    (texture.material_of) and scenes without Mitsuba's BSDFs their models (bsdf.py)."""
    return otherwise if x is None else fn(*args)


@overload(if_present)
def _if_present(x, fn, args, otherwise):
    if isinstance(x, types.NoneType):
        return lambda x, fn, args, otherwise: otherwise
    return lambda x, fn, args, otherwise: fn(*args)
