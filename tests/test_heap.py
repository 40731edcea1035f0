"""Heap retention (vmlab/_heap.py): a freed iteration's pages serve the next one without page
faults."""

import subprocess
import sys

import pytest

PROBE = """
import resource, sys
import numpy as np
import vmlab.render, vmlab._heap as heap
def faults_of_a_64mb_array():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.ones(8 << 20)  # 64 MB, written through
    after = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    del a
    return after - before
faults_of_a_64mb_array()
print(heap.keep_freed_memory(), faults_of_a_64mb_array())
"""


def probe(env_extra=None):
    import os

    env = dict(os.environ, **(env_extra or {}))
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, check=True
    )
    applied, faults = out.stdout.split()
    return applied == "True", int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt only")
def test_a_freed_array_is_reused_without_page_faults():
    applied, faults = probe()
    if not applied:
        pytest.skip("not glibc")
    # fresh memory faults at least once per page: 16384 pages of 4 kB, or 32 transparent huge pages
    # of 2 MB
    assert faults < 32, f"{faults} page faults re-allocating a freed 64 MB array"


def test_it_can_be_switched_off():
    applied, _ = probe({"VMLAB_SYSTEM_MALLOC": "1"})
    assert not applied
