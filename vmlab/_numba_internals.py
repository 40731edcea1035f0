"""Every use vmlab makes of numba's private names and undocumented behaviour, in one place.

numba is pinned >=0.68,<0.69 (pyproject.toml). Each function below says which of numba
0.68's internals it relies on; tests/test_numba_internals.py exercises each one directly, so
that a numba release that changes one fails there, naming it, instead of as a slow or wrong
cold start deep in a render. Nothing else in vmlab reaches below numba's public API.
"""

import contextlib
import os
import time

import numba
from numba.core import caching, config, dispatcher, event, types
from numba.core.registry import CPUDispatcher
from numba.np.ufunc import parallel as _threading


def set_cache_dir(path):
    """Make `path` the folder of every on-disk cache created from now on (cache=True).

    numba.config.CACHE_DIR is numba's NUMBA_CACHE_DIR setting; numba reads it when a cached
    dispatcher is created (caching.UserProvidedCacheLocator), so it must be set before any
    kernel module is imported."""
    config.CACHE_DIR = path


def jit_without_refcounts(func, **options):
    """numba.njit(**options) without numba's reference counting (the private target option
    `_nrt=False`): no incref / decref for the arrays a function reads, and a function that
    allocates fails to compile (parallel.stage says why kernels want it)."""
    return numba.njit(_nrt=False, **options)(func)


def _canonical(t):
    t = types.unliteral(t)
    return types.int64 if isinstance(t, types.Integer) and t.signed else t


class SharedDispatcher(CPUDispatcher):
    """numba's CPU dispatcher, its calls from compiled code typed with literals dropped and signed
    integers widened to int64 (_canonical).

    Relies on Dispatcher.get_call_template(args, kws) being how numba 0.68 types a call of a
    dispatcher from compiled code (it compiles the signature it is given and returns the
    template), and on CPUDispatcher(py_func=, locals=, targetoptions=) and enable_caching()."""

    def get_call_template(self, args, kws):
        return super().get_call_template(
            tuple(_canonical(a) for a in args), {k: _canonical(v) for k, v in kws.items()}
        )


def shared_dispatcher(func, **options):
    """A cached nopython SharedDispatcher of func (what njit(cache=True, **options) would make,
    but for SharedDispatcher's typing)."""
    disp = SharedDispatcher(py_func=func, locals={}, targetoptions=dict(nopython=True, **options))
    disp.enable_caching()
    return disp


def cached_signatures(kernel):
    """The argument types (tuples of numba types) of the compilations of `kernel` that numba's
    on-disk cache holds for its current source; () for a function that is not a cached dispatcher.

    Reads the cache's index the way numba 0.68 does before loading an overload: the dispatcher's
    `_cache` (caching.FunctionCache) holds `_cache_file` (caching.IndexDataCacheFile), whose
    `_load_index()` returns {(signature, target magic, code hashes): data file name}, empty
    when the index is missing, of another numba version or of an older source. An index that
    cannot be read is set aside and reported as guard_cache's are."""
    files = getattr(getattr(kernel, "_cache", None), "_cache_file", None)
    if files is None:  # not cached: a NullCache, or a plain function (NUMBA_DISABLE_JIT)
        return ()
    try:
        index = files._load_index()
    except OSError:  # cannot be opened (permissions): as good as empty here
        return ()
    except Exception as e:
        _set_aside(files._index_path, e)
        return ()
    return tuple(key[0] for key in index)


def cache_index_path(kernel):
    """The path of the index file (*.nbi) numba's on-disk cache keeps for `kernel`'s current
    source, whether or not it exists yet; None for a function that is not a cached dispatcher.
    Its data files (*.nbc) lie beside it, named after it. One cache folder serves every checkout
    of the same sources (a subfolder per source folder, numba's UserProvidedCacheLocator), so
    this is the one file of a kernel that this process reads. numba 0.68: the dispatcher's
    `_cache._cache_file._index_path`."""
    files = getattr(getattr(kernel, "_cache", None), "_cache_file", None)
    return None if files is None else files._index_path


def named_tuple_fields(t):
    """(the Python class, {field: whether it is not None}) of a numba named-tuple type, None for
    any other type. numba 0.68: types.BaseNamedTuple with `fields`, `types` and `instance_class`;
    a None field is typed types.NoneType."""
    if not isinstance(t, types.BaseNamedTuple):
        return None
    present = {k: not isinstance(v, types.NoneType) for k, v in zip(t.fields, t.types)}
    return getattr(t, "instance_class", None), present


_on_damage = None  # guard_cache's on_damage


def _set_aside(path, error):
    """Rename a damaged cache file to PATH.damaged (numba reads only *.nbi and *.nbc), so that
    numba compiles afresh and writes a new one; tell guard_cache's on_damage."""
    with contextlib.suppress(FileNotFoundError):  # another process set it aside first
        os.replace(path, path + ".damaged")
    if _on_damage is not None:
        _on_damage(path, error)


class _GuardedCache(caching.FunctionCache):
    """numba 0.68's per-function on-disk cache (caching.FunctionCache), which raises whatever
    unpickling a damaged index (*.nbi) or data file (*.nbc) raises, out of the call being
    compiled. Here the damaged file is set aside and the overload is reported as not cached, so
    that numba compiles it and save_overload writes fresh files. numba loads before it saves
    (Dispatcher.compile), so saving never meets a damaged index it has not set aside."""

    def load_overload(self, sig, target_context):
        try:
            return super().load_overload(sig, target_context)
        except OSError:  # a file that cannot be opened is not damaged: numba's error stands
            raise
        except Exception as e:
            _set_aside(self._damaged_file(sig, target_context), e)
            return None

    def _damaged_file(self, sig, target_context):
        """The index if it cannot be read, else the data file of sig (which could not be
        unpickled or rebuilt). Uses Cache._index_key and IndexDataCacheFile's _index_path,
        _load_index and _data_path."""
        files = self._cache_file
        try:
            name = files._load_index()[self._index_key(sig, target_context.codegen())]
        except Exception:
            return files._index_path
        return files._data_path(name)


def guard_cache(on_damage):
    """From now on, every cached dispatcher numba creates sets a damaged cache file aside and
    compiles instead of failing; on_damage(path, error) hears of each. numba 0.68's
    Dispatcher.enable_caching() creates its cache as the module-level name
    dispatcher.FunctionCache, which this rebinds to _GuardedCache."""
    global _on_damage
    _on_damage = on_damage
    dispatcher.FunctionCache = _GuardedCache


@contextlib.contextmanager
def compilations():
    """A list that fills, while the block runs, with the Python function of every compilation
    numba makes (cache loads excluded): numba 0.68's "numba:compile" event (numba.core.event),
    whose data["dispatcher"] is the dispatcher compiling."""
    seen = []

    class Listener(event.Listener):
        def on_start(self, e):
            seen.append(e.data["dispatcher"].py_func)

        def on_end(self, e):
            pass

    listener = Listener()
    event.register("numba:compile", listener)
    try:
        yield seen
    finally:
        event.unregister("numba:compile", listener)


class CompileClock:
    """Seconds numba spends compiling (cache loads excluded) while a `compile_clock()` block runs:
    the outermost "numba:compile" events only, since compiling a kernel compiles its callees
    inside it."""

    def __init__(self):
        self.seconds, self.depth, self.started = 0.0, 0, 0.0


@contextlib.contextmanager
def compile_clock():
    """A CompileClock filled while the block runs, from numba 0.68's "numba:compile" events."""
    clock = CompileClock()

    class Listener(event.Listener):
        def on_start(self, e):
            if clock.depth == 0:
                clock.started = time.perf_counter()
            clock.depth += 1

        def on_end(self, e):
            clock.depth -= 1
            if clock.depth == 0:
                clock.seconds += time.perf_counter() - clock.started

    listener = Listener()
    event.register("numba:compile", listener)
    try:
        yield clock
    finally:
        event.unregister("numba:compile", listener)


def threads_launched():
    """Has numba launched its thread pool (after which NUMBA_NUM_THREADS cannot change)? numba
    0.68: numba.np.ufunc.parallel._is_initialized."""
    return _threading._is_initialized


def reload_config():
    """Re-read numba's settings from the environment (numba.core.config.reload_config, which
    numba itself calls before each compilation). Where a NUMBA_ variable changed, every setting
    is read again, CACHE_DIR too; the kernels' caches were placed when their modules were
    imported, so they stay where set_cache_dir put them."""
    config.reload_config()
