"""A damaged numba cache heals itself: every kind of damage to a render's cache files leaves the
next render unchanged, says so in one line, and the render after it finds the cache whole again
(vmlab/_numba_cache.py; the guard itself: tests/test_numba_internals.py)."""

import glob
import os
import pickle
import shutil
import subprocess
import sys

import numba
import numpy as np
import pytest

import vmlab
from vmlab import mergegrid
from vmlab._numba_internals import cache_index_path
from vmlab.engine import lightpass, state

RENDER = (
    "import sys, numpy as np, vmlab; "
    "np.save(sys.argv[1], "
    "vmlab.render('cbox-spheres-ceiling', 'vcm', iterations=2, resolution=8, seed=3))"
)

VERSION = pickle.dumps(numba.__version__, protocol=-1)  # how numba 0.68 starts an index

# kernel whose files are damaged -> (file kind, damage): small kernels a vcm render loads from
# the cache itself (not only as callees linked into another kernel), so each costs a short
# compilation
DAMAGE = {
    mergegrid._count_parts: (".nbi", "truncated"),
    mergegrid._fill_parts: (".nbi", "random"),
    mergegrid._part_offsets: (".nbi", "other version"),  # numba's own check: silently stale
    state._path_order: (".nbc", "truncated"),
    state._gather_vertices: (".nbc", "random"),
    lightpass.splat: (".nbc", "other version"),
}


def _files_in(copy, kernel, ext):
    """The kernel's files of kind ext in the copy of this process's cache: those of its current
    source only (the cache folder also holds other checkouts' files of the same sources)."""
    index = os.path.relpath(cache_index_path(kernel), vmlab.NUMBA_CACHE)
    if ext == ".nbi":
        return [os.path.join(copy, index)]
    return glob.glob(os.path.join(copy, index[: -len(".nbi")] + ".*.nbc"))


def _damaged(data, how):
    if how == "truncated":
        return data[: len(data) // 2]
    if how == "random":
        return np.random.default_rng(len(data)).bytes(len(data))
    if data.startswith(VERSION):  # an index written by another numba
        return pickle.dumps("0.0.1", protocol=-1) + data[len(VERSION) :]
    return pickle.dumps(("a payload", "of another", "layout"), protocol=-1)


def _render(tmp_path, name, cache):
    out = subprocess.run(
        [sys.executable, "-c", RENDER, str(tmp_path / name)],
        env=dict(os.environ, VMLAB_CACHE_DIR=str(cache)),
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    return np.load(tmp_path / f"{name}.npy"), out.stderr


@pytest.mark.full
def test_a_damaged_cache_is_set_aside_and_the_render_is_unchanged(tmp_path):
    clean = vmlab.render("cbox-spheres-ceiling", "vcm", iterations=2, resolution=8, seed=3)
    # a copy of this process's cache, which holds the render's kernels now
    cache = tmp_path / "cache"
    copy = cache / "numba" / os.path.basename(vmlab.NUMBA_CACHE)
    shutil.copytree(vmlab.NUMBA_CACHE, copy)
    files = {}
    for kernel, (ext, how) in DAMAGE.items():
        files[kernel] = [p for p in _files_in(str(copy), kernel, ext) if os.path.exists(p)]
        name = kernel.py_func.__qualname__
        assert files[kernel], f"no {ext} file of {name} in the cache: choose the test's kernels"
        for path in files[kernel]:
            with open(path, "rb") as f:
                data = f.read()
            with open(path, "wb") as f:
                f.write(_damaged(data, how))

    image, stderr = _render(tmp_path, "damaged", cache)
    assert np.array_equal(image, clean)
    lines = [s for s in stderr.splitlines() if "numba cache" in s]
    assert len(lines) == 1 and lines[0].startswith("vmlab: the numba cache file "), stderr
    assert lines[0].endswith("compiling its kernel again"), lines
    for kernel, (ext, how) in DAMAGE.items():
        set_aside = [p for p in files[kernel] if os.path.exists(p + ".damaged")]
        if ext == ".nbi" and how == "other version":  # rewritten by numba, nothing set aside
            (index,) = files[kernel]
            with open(index, "rb") as f:
                assert not set_aside and f.read().startswith(VERSION), kernel.py_func
        else:  # the file the render read (the kernel may have others, of other signatures)
            assert set_aside, (kernel.py_func, ext, how)

    image, stderr = _render(tmp_path, "healed", cache)
    assert np.array_equal(image, clean) and "numba cache" not in stderr, stderr
