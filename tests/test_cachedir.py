"""`vmlab cache`: the numba cache's folders listed; only idle folders of other sources pruned."""

import os
import time

from vmlab import NUMBA_CACHE, cli
from vmlab.cachedir import cache_folders, prune_cache


def _folder(base, name, nbytes, age_s):
    path = os.path.join(base, name, "vmlab_x")
    os.makedirs(path)
    with open(os.path.join(path, "k.nbc"), "wb") as f:
        f.write(b"x" * nbytes)
    then = time.time() - age_s
    for p in (os.path.join(path, "k.nbc"), path, os.path.dirname(path)):
        os.utime(p, (then, then))
    return os.path.dirname(path)


def test_folders_listed_with_size_and_idle_time_and_only_stale_idle_ones_pruned(tmp_path):
    current = _folder(tmp_path, "aaaa", 10, 7200)  # this vmlab's, idle or not: always kept
    busy = _folder(tmp_path, "bbbb", 20, 60)  # another checkout compiling a minute ago
    stale = _folder(tmp_path, "cccc", 30, 7200)
    rows = {os.path.basename(p): rest for p, *rest in cache_folders(current)}
    assert set(rows) == {"aaaa", "bbbb", "cccc"}
    assert rows["aaaa"][0] == 10 and rows["aaaa"][2] and not rows["cccc"][2]
    assert 30 < rows["bbbb"][1] < 600 and rows["cccc"][1] > 7000
    assert prune_cache(current, 3600.0) == [(stale, 30)]
    assert os.path.isdir(current) and os.path.isdir(busy) and not os.path.exists(stale)
    assert prune_cache(current, 0.0) == [(busy, 20)]
    assert os.path.isdir(current)


def test_cache_command_names_this_vmlabs_folder(capsys):
    assert cli.main(["cache"]) == 0
    out = capsys.readouterr().out
    assert NUMBA_CACHE in out
    assert "this vmlab's kernels" in out or "nothing compiled yet" in out
