import os
import subprocess
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

# Significance of each statistical test; every test corrects for its own multiple comparisons.
ALPHA = 1e-3

# Hypothesis profiles. "ci" is the default; "thorough" is chosen with
# --hypothesis-profile=thorough. max_examples is per test (tests that set their own keep
# it): the MIS property tests (tests/test_mis.py, `pytest -m mis`) draw one random path per
# example in three tests, plus a quarter as many in a fourth, so "ci" tries about 2650
# paths (about a minute) and "thorough" about 1.1 x 10^5.
try:
    from hypothesis import HealthCheck, settings
except ImportError:  # hypothesis is a test extra; the other tests do not need it
    pass
else:
    _common = dict(
        deadline=None,
        print_blob=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    settings.register_profile("ci", max_examples=800, derandomize=True, **_common)
    settings.register_profile("thorough", max_examples=33334, **_common)
    settings.load_profile("ci")


@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 KiB tmpfs, to fill a disk for real (needs root, as CI has); skipped where mounting is
    not permitted."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    p = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True
    )
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
