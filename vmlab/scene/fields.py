"""Reading values out of a parsed scene file, with errors that name the file and the key."""

import math
import os

import numpy as np

from ..errors import VmlabError

# The kernels and Embree hold scene values (vertices in float32) and images are float32: a value
# beyond float32's range becomes inf there and poisons every pixel it reaches.
FLOAT32_MAX = float(np.finfo(np.float32).max)


class Fields:
    """Validating readers for one scene file's values: every failure names the file and the key."""

    def __init__(self, file):
        self.file = file

    def fail(self, key, msg):
        raise VmlabError(f"{self.file}: {key}: {msg}")

    def check_keys(self, table, allowed, key, required=()):
        if not isinstance(table, dict):
            self.fail(key, f"expected a table, got {type(table).__name__}")
        for k in table:
            if k not in allowed and k != "type":
                self.fail(
                    f"{key}.{k}" if key else k,
                    f"unknown key; allowed: {', '.join(sorted(allowed))}",
                )
        for k in required:
            if k not in table:
                self.fail(f"{key}.{k}" if key else k, "missing required key")

    def number(self, v, key, lo=None, hi=None, lo_open=False):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(key, f"expected a finite number, got {v!r}")
        if abs(v) > FLOAT32_MAX:
            self.fail(
                key,
                f"{v!r} is beyond the float32 range (|x| <= {FLOAT32_MAX:.4g}) that rendering uses",
            )
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(key, f"must be {'>' if lo_open else '>='} {lo}, got {v}")
        if hi is not None and v > hi:
            self.fail(key, f"must be <= {hi}, got {v}")
        return float(v)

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
        return path
