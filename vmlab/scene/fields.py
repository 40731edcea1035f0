"""`Fields`, the one validating reader of user-given values: a scene file's, an experiment
config's and a render setting's. Every failure names the file (where there is one) and the key or
flag."""

import math
import numbers
import os

import numpy as np

from ..errors import VmlabError

# The kernels and Embree hold scene values (vertices in float32) and images are float32: a value
# beyond float32's range becomes inf there and poisons every pixel it reaches.
FLOAT32_MAX = float(np.finfo(np.float32).max)
# The longest path (segments) a render traces: a path continues at each bounce with the
# probability of its BSDF's albedo (kernels/bsdf.py), 1 for a mirror or glass, so in a closed
# mirrored box only the maximum length ends it and an iteration traces every path to it.
MAX_PATH_LENGTH = 1024


def subkey(key, sub):
    """The key of `sub` inside the table at `key` ("methods[0]", "alpha" -> "methods[0].alpha")."""
    return f"{key}.{sub}" if key else str(sub)


def type_name(v):
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(v), repr(v)
    )


class Fields:
    """Validating readers for the values of one file (file None: command-line flags, the key the
    flag): each returns the value normalised, or raises a VmlabError naming the file and the key."""

    def __init__(self, file=None):
        self.file = file
        self.inputs = []  # the files `path` resolved: what a scene reads (vmlab/outputs.py)

    def fail(self, key, msg):
        raise VmlabError(": ".join(str(p) for p in (self.file, key, msg) if p))

    def table(self, v, key, allowed, required=()):
        """A table whose keys are all in `allowed` (an error lists them in that order)."""
        if not isinstance(v, dict):
            self.fail(key, f"expected a table, got {type_name(v)}")
        for k in v:
            if k not in allowed:
                self.fail(subkey(key, k), f"unknown key; allowed: {', '.join(allowed)}")
        for k in required:
            if k not in v:
                self.fail(subkey(key, k), "missing required key")
        return v

    def check_keys(self, table, allowed, key, required=()):
        """A scene file's table: `table` with a `type` key besides the allowed ones (listed
        sorted)."""
        if isinstance(table, dict):
            table = {k: v for k, v in table.items() if k != "type"}
        self.table(table, key, sorted(allowed), required)

    def integer(self, v, key, lo=None, hi=None):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            self.fail(key, f"expected an integer, got {v!r}")
        if lo is not None and v < lo:
            self.fail(key, f"expected an integer >= {lo}, got {v}")
        if hi is not None and v > hi:
            self.fail(key, f"expected an integer in {lo} .. {hi}, got {v}")
        return int(v)

    def number(self, v, key, lo=None, hi=None, lo_open=False, hi_open=False):
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            self.fail(key, f"expected a finite number, got {v!r}")
        if abs(v) > FLOAT32_MAX:
            self.fail(
                key,
                f"{v!r} is beyond the float32 range (|x| <= {FLOAT32_MAX:.4g}) that rendering uses",
            )
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(key, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            self.fail(key, f"must be {'<' if hi_open else '<='} {hi}, got {v}")
        return float(v)

    def string(self, v, key, choices=None, what=None):
        """A string, one of `choices` where given (`what` names such a value in the error)."""
        if not isinstance(v, str):
            self.fail(key, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            got = f"unknown {what} {v!r}" if what else f"got {v!r}"
            self.fail(key, f"{got}; allowed: {', '.join(choices)}")
        return v

    def boolean(self, v, key):
        if not isinstance(v, bool):
            self.fail(key, f"expected true or false, got {v!r}")
        return v

    def array(self, v, key, nonempty=True):
        if not isinstance(v, list):
            self.fail(key, f"expected an array, got {type_name(v)}")
        if nonempty and not v:
            self.fail(key, "must not be empty")
        return v

    def vec3(self, v, key, nonneg=False, nonzero=False):
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v, v, v]
        if not isinstance(v, list) or len(v) != 3:
            self.fail(key, f"expected 3 numbers [x, y, z], got {v!r}")
        out = np.array([self.number(x, key, lo=0 if nonneg else None) for x in v], np.float64)
        if nonzero and not np.any(out):
            self.fail(key, "must not be the zero vector")
        return out

    def choice(self, table, key, choices):
        t = table.get("type") if isinstance(table, dict) else None
        if t not in choices:
            self.fail(f"{key}.type", f"got {t!r}; allowed: {', '.join(choices)}")
        return t

    def path(self, v, key, scene_file, what):
        """The path of a file the scene names (relative to the scene file), which must exist."""
        if not isinstance(v, str):
            self.fail(key, "expected a path string")
        path = (
            v if os.path.isabs(v) else os.path.join(os.path.dirname(os.path.abspath(scene_file)), v)
        )
        if not os.path.isfile(path):
            self.fail(key, f"{what} file not found: {path}")
        self.inputs.append(path)
        return path
