"""Checks of single values that several entry points share (CLI, Python API, configs)."""

import numbers
import re

from .errors import VmlabError

SEED_LIMIT = 2**63  # seeds are hashed as int64 in the kernels (kernels/rng.py)


def seed(value, name="--seed", offset=0):
    """A non-negative integer below 2^63 (also value + offset: repetition r uses seed + r)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise VmlabError(f"{name}: expected a non-negative integer below 2^63, got {value!r}")
    v = int(value)
    if v < 0 or v + offset >= SEED_LIMIT:
        more = f" (with {offset} more for the repetitions)" if offset else ""
        raise VmlabError(f"{name}: must lie in 0 .. 2^63 - 1{more}, got {v}")
    return v


def positive_int(value, name):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise VmlabError(f"{name}: expected a positive integer, got {value!r}")
    return int(value)


_HOST = r"(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9_.-]+)"


def scheduler_address(address, name="--scheduler"):
    """tcp://HOST:PORT (or HOST:PORT, tls://HOST:PORT) with a port in 1..65535."""
    if address is None:
        return None
    m = re.fullmatch(rf"(?:(tcp|tls|inproc|ucx|ws|wss)://)?{_HOST}:(\d+)/?", str(address).strip())
    if not m or not 0 < int(m.group(3)) < 65536:
        raise VmlabError(
            f"{name}: expected a dask scheduler address tcp://HOST:PORT (port 1..65535), "
            f"got {address!r}"
        )
    return str(address).strip()
