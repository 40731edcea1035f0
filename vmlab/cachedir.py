"""The numba cache's folders: one per version of vmlab's kernel sources (_numba_cache.py keys the
cache on their hash), so every edit or upgrade leaves the previous folder behind; `vmlab cache`
lists them and prunes the stale ones. Kept apart from _numba_cache.py, whose own source is part of
that hash."""

import os
import shutil
import time


def cache_folders(current):
    """Every folder beside `current` (this vmlab's cache, configure's path) in the numba cache's
    base folder, as (path, bytes, seconds since its last write, is_current), newest first: one
    folder per version of the kernel sources, so edits and upgrades leave the old ones behind."""
    base = os.path.dirname(current)
    out = []
    for name in sorted(os.listdir(base)) if os.path.isdir(base) else ():
        path = os.path.join(base, name)
        if not os.path.isdir(path):
            continue
        size, newest = 0, os.stat(path).st_mtime
        for root, _, files in os.walk(path):
            newest = max(newest, os.stat(root).st_mtime)
            for f in files:
                try:
                    st = os.stat(os.path.join(root, f))
                except FileNotFoundError:  # renamed by a process compiling now
                    continue
                size, newest = size + st.st_size, max(newest, st.st_mtime)
        same = os.path.abspath(path) == os.path.abspath(current)
        out.append((path, size, max(0.0, time.time() - newest), same))
    return sorted(out, key=lambda x: x[2])


def prune_cache(current, idle_seconds=3600.0):
    """Delete the cache folders of other kernel sources that nothing wrote to for idle_seconds (a
    process of another vmlab checkout may be compiling into its folder now); -> those deleted."""
    gone = []
    for path, size, idle, same in cache_folders(current):
        if not same and idle >= idle_seconds:
            shutil.rmtree(path, ignore_errors=True)
            gone.append((path, size))
    return gone
