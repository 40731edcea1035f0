"""Each numba internal vmlab relies on (vmlab/_numba_internals.py), exercised directly: a numba
release that changes one fails here with a message naming it, rather than as a slow or broken
cold start elsewhere."""

import glob
import os
import pickle
import subprocess
import sys
from collections import namedtuple

import numba
import numpy as np
import pytest
from numba.core import config

from vmlab import _numba_internals as internals


def changed(internal):
    """The message of a failed check: the internal, and where vmlab relies on it."""
    return (
        f"numba {numba.__version__} changed {internal}, which vmlab/_numba_internals.py relies "
        "on (pyproject.toml pins numba >=0.68,<0.69)"
    )


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """A cache folder of the test's own for the dispatchers it creates (set_cache_dir's)."""
    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)  # restored afterwards
    internals.set_cache_dir(str(tmp_path))
    return tmp_path


def _twice(x):
    return 2.0 * x


def _cache_files(root, ext):
    return sorted(glob.glob(os.path.join(str(root), "**", f"*_twice-*{ext}"), recursive=True))


def test_set_cache_dir_places_every_new_cache(cache_dir):
    numba.njit(cache=True)(_twice)(1.5)
    assert _cache_files(cache_dir, ".nbi") and _cache_files(cache_dir, ".nbc"), changed(
        "numba.config.CACHE_DIR (read by caching.UserProvidedCacheLocator)"
    )


Rows = namedtuple("Rows", "a b")


def _read_rows(t, n):
    s = 0.0
    for i in range(n):
        s += t.a[i]
    return s


def _allocate(n):
    return np.zeros(n)


def test_jit_without_refcounts_compiles_no_reference_counting():
    """A function reading an array of a named tuple in a loop: numba's reference counting adds
    NRT calls, the _nrt=False target option none; with it, a function that allocates does not
    compile (parallel.stage relies on both)."""
    rows = Rows(np.ones(4), None)
    counted, plain = numba.njit(_read_rows), internals.jit_without_refcounts(_read_rows)
    assert counted(rows, 4) == plain(rows, 4) == 4.0
    ir = [next(iter(f.inspect_llvm().values())) for f in (counted, plain)]
    assert "NRT_" in ir[0], "the reference test: numba's NRT calls are no longer named NRT_*"
    assert "NRT_" not in ir[1], changed("the target option _nrt=False")
    with pytest.raises(numba.core.errors.TypingError):
        internals.jit_without_refcounts(_allocate)(3)


def _helper(x, k):
    return x * k


def test_shared_dispatcher_compiles_one_signature_for_every_integer_call(cache_dir):
    """Calls from compiled code with an int32, a literal and an int64 all type as int64: one
    compilation (SharedDispatcher.get_call_template), cached on disk (enable_caching)."""
    helper = internals.shared_dispatcher(_helper)

    def calls(x, k32, k64):
        return helper(x, k32) + helper(x, 3) + helper(x, k64)

    assert numba.njit(calls)(1.0, np.int32(2), np.int64(4)) == 9.0
    assert helper.signatures == [(numba.types.float64, numba.types.int64)], changed(
        f"Dispatcher.get_call_template (signatures compiled: {helper.signatures})"
    )
    assert internals.cached_signatures(helper) == ((numba.types.float64, numba.types.int64),), (
        changed("CPUDispatcher.enable_caching")
    )


def test_cached_signatures_read_the_cache_index(cache_dir):
    """The signatures of a function's cache index, read without loading it
    (FunctionCache._cache_file._load_index); () for what is not cached."""
    numba.njit(cache=True)(_twice)(1.5)
    fresh = numba.njit(cache=True)(_twice)
    assert internals.cached_signatures(fresh) == ((numba.types.float64,),), changed(
        "Dispatcher._cache._cache_file._load_index() and its keys (signature, magic, hashes)"
    )
    assert internals.cached_signatures(numba.njit(_twice)) == ()
    assert internals.cached_signatures(_twice) == ()


def test_cache_index_path_names_the_index_this_process_reads(cache_dir):
    """The index of a kernel's current source (FunctionCache._cache_file._index_path): the file
    numba writes, under the cache folder; None for what is not cached."""
    kernel = numba.njit(cache=True)(_twice)
    kernel(1.5)
    path = internals.cache_index_path(kernel)
    assert path is not None and [path] == _cache_files(cache_dir, ".nbi"), changed(
        "Dispatcher._cache._cache_file._index_path"
    )
    assert internals.cache_index_path(numba.njit(_twice)) is None
    assert internals.cache_index_path(_twice) is None


def test_named_tuple_fields():
    t = numba.typeof(Rows(np.ones(2), None))
    assert internals.named_tuple_fields(t) == (Rows, {"a": True, "b": False}), changed(
        "types.BaseNamedTuple (fields, types, instance_class) or types.NoneType"
    )
    assert internals.named_tuple_fields(numba.typeof(np.ones(2))) is None


def test_compilations_lists_what_numba_compiles_not_what_it_loads(cache_dir):
    numba.njit(cache=True)(_twice)(1.5)
    with internals.compilations() as compiled:
        numba.njit(cache=True)(_twice)(2.5)  # from the cache
        numba.njit(_helper)(1.0, 2.0)
    assert compiled == [_helper], changed(f'the "numba:compile" event (saw {compiled})')


def test_compile_clock_times_compilations_not_cache_loads(cache_dir):
    numba.njit(cache=True)(_twice)(1.5)
    with internals.compile_clock() as loading:
        numba.njit(cache=True)(_twice)(2.5)  # from the cache
    with internals.compile_clock() as compiling:
        numba.njit(_helper)(1.0, 2.0)
    assert loading.seconds == 0.0 and compiling.seconds > 0.0, changed(
        'the "numba:compile" event\'s start and end'
    )
    assert compiling.depth == 0


def test_threads_launched():
    numba.get_num_threads()  # launches the pool
    assert internals.threads_launched() is True, changed("numba.np.ufunc.parallel._is_initialized")


def test_reload_config_rereads_the_environment():
    # in a process of its own: a reload after the environment changed resets every setting
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "import os, numba; from vmlab._numba_internals import reload_config; "
            "os.environ['NUMBA_DEBUG_CACHE'] = '1'; reload_config(); "
            "print(numba.config.DEBUG_CACHE)",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert out.stdout.strip() == "1", changed("numba.core.config.reload_config")


def test_the_cache_guard_is_every_cached_dispatchers_cache(cache_dir):
    disp = numba.njit(cache=True)(_twice)
    assert isinstance(disp._cache, internals._GuardedCache), changed(
        "Dispatcher.enable_caching (its cache is no longer dispatcher.FunctionCache)"
    )


def _truncated(data):
    return data[: len(data) // 2]


def _random(data):
    return np.random.default_rng(1).bytes(len(data))


def _other_version(data):
    """An index numba 0.0.1 wrote (numba's own version check), a data file holding a payload of
    another layout than this numba's CompileResult."""
    if data.startswith(pickle.dumps(numba.__version__, protocol=-1)):
        return pickle.dumps("0.0.1", protocol=-1) + data[len(pickle.dumps(numba.__version__, -1)) :]
    return pickle.dumps(("a payload", "of another", "layout"), protocol=-1)


@pytest.mark.parametrize("ext", [".nbi", ".nbc"])
@pytest.mark.parametrize("damage", [_truncated, _random, _other_version])
def test_a_damaged_cache_file_is_set_aside_and_compiled_again(cache_dir, monkeypatch, ext, damage):
    """A function's index (*.nbi) or data file (*.nbc) truncated, overwritten with random bytes or
    of another version: the next process's dispatcher compiles the function (the damaged file set
    aside as *.damaged and reported once; an index of another numba version numba itself
    ignores), and the one after it loads the rebuilt cache."""
    reports = []
    monkeypatch.setattr(internals, "_on_damage", lambda path, e: reports.append(path))
    numba.njit(cache=True)(_twice)(1.5)
    (path,) = _cache_files(cache_dir, ext)
    with open(path, "rb") as f:
        data = f.read()
    with open(path, "wb") as f:
        f.write(damage(data))
    again = numba.njit(cache=True)(_twice)
    assert again(1.5) == 3.0 and again.stats.cache_misses, changed(
        "Cache.load_overload (its errors on a damaged file are no longer caught here)"
    )
    numba_ignores = ext == ".nbi" and damage is _other_version
    assert reports == ([] if numba_ignores else [path])
    assert os.path.exists(path + ".damaged") != numba_ignores
    healed = numba.njit(cache=True)(_twice)
    assert healed(1.5) == 3.0 and healed.stats.cache_hits and not healed.stats.cache_misses


def test_a_damaged_index_met_by_the_warm_up_probe_is_set_aside(cache_dir, monkeypatch):
    reports = []
    monkeypatch.setattr(internals, "_on_damage", lambda path, e: reports.append(type(e)))
    numba.njit(cache=True)(_twice)(1.5)
    (path,) = _cache_files(cache_dir, ".nbi")
    with open(path, "wb") as f:
        f.write(b"")
    assert internals.cached_signatures(numba.njit(cache=True)(_twice)) == ()
    assert reports == [EOFError] and os.path.exists(path + ".damaged")
