"""MIS heuristics of your own: a function that weighs the technique that sampled a path against
every other technique that could have built it (docs/extending.md).

    @numba.njit
    def my_heuristic(log_np, enabled, kind, sampled):
        ...
        return weight  # of technique `sampled`

For a path x_0 (light) .. x_k (camera) the three arrays have 2k entries, one per technique, in
the order of engine/mis_full.py: index s (0 .. k) is the technique of s light vertices (s = 0 the
camera sub-path hits the light, s = 1 next-event estimation, 2 .. k - 1 a connection, s = k light
tracing) and index k + j (j = 1 .. k - 1) the merge at vertex x_j.

    log_np[t]   log(n_t p_t): the technique's sample count times its density of the path (area
                measure; merges carry pi r^2 N_light), -inf where it cannot build the path
    enabled[t]  it can build the path and its class is enabled (--techniques-enabled)
    kind[t]     its class: S0, NEE, CONN, LT or MERGE (this module's constants)
    sampled     the index of the technique that sampled the path (always enabled)

The weights of the enabled techniques must sum to one for every path (vmlab.testing.mis checks
it); `power` and `balance` below are the built-in heuristics written this way. vmlab compiles the
function as a C callback (numba.cfunc of signature HEURISTIC) that the renderer's kernels call
through its address, so the kernels themselves stay compiled and cached whatever the heuristic.
Renders with one take the non-recursive path of engine/mis_full.py (the full density lists of
every path), which is slower than the built-in power and balance heuristics' recursion.
"""

import functools
import inspect
import math
import os
import re

import numba

from ..engine.mis_full import CONN, HEURISTIC, LT, MERGE, NEE, S0
from ..errors import VmlabError
from . import is_reference, load_function

__all__ = [
    "CONN",
    "HEURISTIC",
    "LT",
    "MERGE",
    "NEE",
    "S0",
    "balance",
    "compile_heuristic",
    "largest_enabled",
    "load_heuristic",
    "normalise_reference",
    "power",
]

PARAMETERS = ("log_np", "enabled", "kind", "sampled")


@numba.njit(cache=True)
def largest_enabled(log_np, enabled):
    """The largest log(n_t p_t) of the enabled techniques: a heuristic's weights computed relative
    to it, exp(log_np[t] - top), cannot overflow or underflow together on long paths."""
    top = -math.inf
    for t in range(len(log_np)):
        if enabled[t]:
            top = max(top, log_np[t])
    return top


@numba.njit(cache=True)
def power(log_np, enabled, kind, sampled):
    """The power heuristic, exponent 2 (Veach 1997, sec. 9.2.4), in log space as mis_full.py."""
    top = largest_enabled(log_np, enabled)
    z = 0.0
    for t in range(len(log_np)):
        if enabled[t]:
            z += math.exp(2.0 * (log_np[t] - top))
    return math.exp(2.0 * (log_np[sampled] - top)) / z


@numba.njit(cache=True)
def balance(log_np, enabled, kind, sampled):
    """The balance heuristic (Veach 1997, sec. 9.2.2)."""
    top = largest_enabled(log_np, enabled)
    z = 0.0
    for t in range(len(log_np)):
        if enabled[t]:
            z += math.exp(log_np[t] - top)
    return math.exp(log_np[sampled] - top) / z


def normalise_reference(reference, key="--mis"):
    """The reference as settings keep it: a file's path made absolute (so that a Dask worker or a
    resumed run started elsewhere loads the same file), after checking that it loads and
    compiles."""
    where, _, name = reference.rpartition(":")
    if (where.endswith(".py") or "/" in where or os.sep in where) and os.path.isfile(where):
        reference = f"{os.path.abspath(where)}:{name}"
    load_heuristic(reference, key)
    return reference


@functools.cache
def load_heuristic(reference, key="--mis"):
    """The compiled heuristic (a numba.cfunc of signature HEURISTIC) that `reference`
    ("module:function", "path/to/file.py:function") names, or of the function itself (from
    Python); once per process."""
    if callable(reference):
        return compile_heuristic(reference, f"{key} {getattr(reference, '__name__', reference)}")
    if not is_reference(reference):
        raise VmlabError(f"{key} {reference!r}: not a reference to a heuristic (module:function)")
    return compile_heuristic(load_function(reference, "MIS heuristic", key), f"{key} {reference!r}")


def compile_heuristic(func, what="the MIS heuristic"):
    """func (a numba.njit function or a plain one) as the engine calls it: a numba.cfunc of
    signature HEURISTIC. Errors (VmlabError) name `what`, the file and the line: a wrong signature,
    or numba's message, shortened, when it cannot compile. Not cached on disk: numba's cache keys a
    function on its file, and one file may be loaded under two module names (file.py:f and
    module:f), whose cached entries cannot load each other; compiling it takes about a second."""
    py = getattr(func, "py_func", func)
    _check_signature(py, what)
    try:
        return numba.cfunc(HEURISTIC)(py)
    except Exception as e:  # numba's TypingError, UnsupportedError, ... (and what they wrap)
        raise VmlabError(f"{what}: numba cannot compile it: {_short(e, py)}") from None


def _check_signature(py, what):
    try:
        params = list(inspect.signature(py).parameters.values())
    except (TypeError, ValueError):
        raise VmlabError(f"{what}: {py!r} has no signature numba can compile") from None
    positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if len(params) != 4 or len(positional) != 4:
        got = ", ".join(p.name for p in params)
        raise VmlabError(
            f"{what}: {_where(py)}{py.__name__}({got}) must take four arguments, "
            f"({', '.join(PARAMETERS)}), and return the weight of technique `sampled` "
            "(docs/extending.md)"
        )


def _where(py):
    try:
        return f"{inspect.getsourcefile(py)}, line {inspect.getsourcelines(py)[1]}: "
    except (TypeError, OSError):
        return ""


def _short(error, py):
    """numba's message in a line: what failed (and the call it could not type), and where in the
    user's file."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(error))  # numba colours its messages
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    what = [x.rstrip(":") for x in lines if not x.startswith(("Failed in", "-"))][:1] or [
        type(error).__name__
    ]
    what += [line.removeprefix(">>> ") for line in lines if line.startswith(">>>")][:1]
    source = os.path.abspath(inspect.getsourcefile(py) or "?")
    at = _where(py).rstrip(": ")
    for i, line in enumerate(lines):
        m = re.match(r'File "(.+)", line (\d+)', line)
        if m and os.path.abspath(m.group(1)) == source:
            after = lines[i + 1 :]
            caret = next((j for j, x in enumerate(after) if x == "^"), None)
            code = after[caret - 1] if caret else ""
            at = f"{source}, line {m.group(2)}" + (f": {code}" if code else "")
    return f"{': '.join(what)} ({at})"
