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
    settings = None
else:
    _common = dict(
        deadline=None,
        print_blob=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    settings.register_profile("quick", max_examples=50, derandomize=True, **_common)
    settings.register_profile("ci", max_examples=800, derandomize=True, **_common)
    settings.register_profile("thorough", max_examples=33334, **_common)
    settings.load_profile("ci")

# Test tiers (docs/testing.md). A test's marker names the smallest tier that runs it; unmarked
# tests are in every tier. `pytest` alone runs the quick tier, CI the full one (README.md).
TIERS = {
    "quick": "not full and not slow and not thorough",  # every area, in a few minutes
    "full": "not slow and not thorough",  # what CI runs: quick + the tests marked full
    "slow": "slow",  # the long statistical tests
    "thorough": "thorough",  # every algorithm with the power to reject a 2 % error
}


def full_except(values, *quick):
    """Parametrize values of which only those in `quick` run in the quick tier: the others are
    marked full (a tuple value is one parameter set)."""
    return [
        v if v in quick else pytest.param(*(v if isinstance(v, tuple) else (v,)), marks=FULL)
        for v in values
    ]


FULL = pytest.mark.full


def pytest_addoption(parser):
    parser.addoption(
        "--tier",
        choices=sorted(TIERS),
        help="test tier: quick (the default without -m), full (CI), slow, thorough; "
        "combined with -m when both are given",
    )


def pytest_configure(config):
    tier, expr = config.getoption("--tier"), config.option.markexpr
    if tier is None and expr:
        return  # -m alone selects as it always has
    tier = tier or "quick"
    config.option.markexpr = f"({TIERS[tier]}) and ({expr})" if expr else TIERS[tier]
    if tier == "quick" and not config.getoption("hypothesis_profile", None):
        if settings is not None:  # the same MIS property tests on about 175 random paths, not 2650
            settings.load_profile("quick")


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
