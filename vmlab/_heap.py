"""Keep freed memory in the process's heap, so each iteration reuses the pages of the one before.

An iteration allocates its path states, stored light vertices and merge records afresh (about
300 MB at 512^2 vcm). glibc serves every block above its mmap threshold (128 kB to 32 MB) with a
fresh mmap() and unmaps it on free, so every iteration page-faults its whole working set in again
and the kernel zeroes it; with two threads touching new pages at once the faults also contend in
the kernel. Serving large blocks from the heap and never trimming it back makes the pages of one
iteration the next one's: docs/performance.md ("Fourth round") measures what it saves. The cost is
that a process's resident memory stays at its peak once a render has reached it.

Only glibc has these knobs (mallopt(3)); elsewhere, or with VMLAB_SYSTEM_MALLOC=1, nothing changes.
"""

import ctypes
import os
import sys

M_TRIM_THRESHOLD = -1  # mallopt(3): free memory kept at the top of the heap before it is given back
M_MMAP_MAX = -4  # mallopt(3): how many blocks may be served by mmap; 0: none, all from the heap
TRIM_THRESHOLD = 2**31 - 1  # mallopt takes an int: give back nothing below 2 GiB of free heap top

_applied = None


def keep_freed_memory():
    """Set glibc's malloc to serve large blocks from the heap and keep freed memory (once per
    process); returns whether it is in effect."""
    global _applied
    if _applied is None:
        _applied = False
        if sys.platform.startswith("linux") and os.environ.get("VMLAB_SYSTEM_MALLOC", "") in (
            "",
            "0",
        ):
            try:
                mallopt = ctypes.CDLL(None).mallopt
            except (OSError, AttributeError):  # not glibc (musl has no mallopt)
                return False
            mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
            _applied = bool(mallopt(M_MMAP_MAX, 0)) and bool(
                mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
            )
    return _applied
