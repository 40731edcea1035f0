"""Run records: durable file writes, run.json (code version, library versions, host, times, status),
metrics.csv, and a lock so two processes never write the same run folder."""

import csv
import hashlib
import io
import json
import math
import os
import platform
import socket
import subprocess
import sys
import time

import numpy as np

from .. import durable
from ..errors import IntegrityError, VmlabError
from ..film import read_exr

PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def now():
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


# ----------------------------------------------------------------------------------------------
# durable writes (vmlab/durable.py): a hidden temporary file, checked, fsynced, renamed over the
# target, so a reader or a resumed run sees the old file or the new one, never half of one


def write_text(path, text):
    durable.write_text(path, text)


def jsonable(v):
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def write_json(path, obj):
    write_text(path, json.dumps(jsonable(obj), indent=2) + "\n")


def read_json(path, default=None):
    """The JSON at `path` (`default` if there is none); IntegrityError naming it if it does not
    parse."""
    if not os.path.isfile(path):
        return default
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (ValueError, UnicodeDecodeError) as e:
        raise IntegrityError(f"{path}: damaged or truncated JSON ({e})") from None


def read_record(path, say):
    """run.json / references.json: records that a run rewrites, so a damaged one is replaced (and
    said so)."""
    try:
        return read_json(path, default=None)
    except IntegrityError as e:
        say(f"vmlab: warning: {e}; writing it anew")
        return None


def exr_intact(path):
    """True if the EXR at `path` is there and checks out (a missing or damaged one is written
    again)."""
    try:
        read_exr(path)
        return True
    except VmlabError:
        return False


def write_npy(path, array):
    """Write an .npy durably; returns the sha256 of the bytes written (recorded by state.json)."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    data = buf.getvalue()
    durable.write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def write_csv(path, rows, columns):
    """Write a CSV and its checksum `PATH.sha256` (sha256sum format: `sha256sum -c` checks it)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _csv_value(r.get(k)) for k in columns})
    data = buf.getvalue().encode("utf-8")
    durable.write_bytes(path, data)
    durable.write_text(
        path + ".sha256", f"{hashlib.sha256(data).hexdigest()}  {os.path.basename(path)}\n"
    )


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return v


def read_csv(path, verify=False):
    """Rows of a CSV as dicts, numbers converted (ints stay ints), empty cells None.

    With `verify`, a file that fails its checksum (`PATH.sha256`, if there is one) or is not whole
    (a row with too few or too many cells, a last line cut off) raises IntegrityError naming it:
    never a silently shorter table."""
    if not os.path.isfile(path):
        return []
    with open(path, "rb") as f:
        data = f.read()
    if verify:
        side = path + ".sha256"
        if os.path.isfile(side):
            with open(side, encoding="utf-8", errors="replace") as f:
                want = f.read().split()[:1]
            if want != [hashlib.sha256(data).hexdigest()]:
                raise IntegrityError(
                    f"{path}: does not match its checksum {os.path.basename(side)} "
                    "(truncated, damaged or edited)"
                )
        if data and not data.endswith(b"\n"):
            raise IntegrityError(f"{path}: the last line is cut off (truncated file)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise IntegrityError(f"{path}: not UTF-8 text ({e})") from None
    table = list(csv.reader(io.StringIO(text, newline="")))
    if not table:
        return []
    header, body = table[0], [r for r in table[1:] if r]  # csv.reader gives [] for a blank line
    if verify:
        bad = [i + 2 for i, r in enumerate(body) if len(r) != len(header)]
        if bad:
            raise IntegrityError(
                f"{path}: line {bad[0]} has the wrong number of cells (truncated or damaged)"
            )
    return [{k: _parse(v) for k, v in zip(header, r)} for r in body]


def _parse(v):
    if v is None or v == "":
        return None
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


# ----------------------------------------------------------------------------------------------
# provenance


def git_info(directory=PACKAGE_DIR):
    """{'commit': sha or None, 'dirty': bool or None} of the git checkout holding `directory`.
    Read-only: `--no-optional-locks` keeps `git status` from touching the index."""
    if os.environ.get("VMLAB_NO_GIT"):
        return dict(commit=None, dirty=None, note="VMLAB_NO_GIT set")
    try:
        commit = subprocess.run(
            ["git", "--no-optional-locks", "-C", directory, "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if commit.returncode != 0:
            return dict(commit=None, dirty=None, note="not a git checkout")
        status = subprocess.run(
            [
                "git",
                "--no-optional-locks",
                "-C",
                directory,
                "status",
                "--porcelain",
                "--untracked-files=no",
            ],
            capture_output=True,
            text=True,
            timeout=20,
        )
        dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
        return dict(commit=commit.stdout.strip(), dirty=dirty)
    except (OSError, subprocess.SubprocessError):
        return dict(commit=None, dirty=None, note="git not available")


def versions():
    from importlib import metadata  # on first use: it adds 30 ms to every vmlab command's start

    out = {"python": platform.python_version()}
    for dist in ("vmlab", "numba", "embreex", "numpy", "scipy", "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def host_info():
    return dict(
        hostname=socket.gethostname(),
        platform=platform.platform(),
        machine=platform.machine(),
        cpus=os.cpu_count(),
        numba_threads=os.environ.get("NUMBA_NUM_THREADS"),
    )


# ----------------------------------------------------------------------------------------------
# the lock


class LockFile:
    """An O_EXCL lock file holding its owner's pid, host and start time; a lock left by a dead
    process on this host is stale and taken over."""

    def __init__(self, path):
        self.path = path
        self.held = False
        self.holder = {}  # the owner's record when acquire() failed

    def acquire(self):
        """True if this process now holds the lock; False (holder set) if another live one does."""
        me = dict(pid=os.getpid(), host=socket.gethostname(), since=now())
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                self.holder = _lock_holder(self.path)
                if not self.holder or (
                    self.holder.get("host") == me["host"]
                    and not durable.process_alive(self.holder.get("pid"))
                ):
                    _remove(
                        self.path
                    )  # stale (its process is gone), or gone / half-written: try again
                    continue
                return False
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self.held = True
            return True
        return False

    def release(self):
        if self.held:
            _remove(self.path)
            self.held = False


class RunLock:
    """An exclusive lock on a run folder (its `.lock` file), for `with`."""

    def __init__(self, run_dir):
        self.lock = LockFile(os.path.join(run_dir, ".lock"))

    def __enter__(self):
        if self.lock.acquire():
            return self
        other = self.lock.holder
        if other:
            raise VmlabError(
                f"{os.path.dirname(self.lock.path)}: run folder is in use by process "
                f"{other.get('pid')} on {other.get('host')} since {other.get('since')} "
                f"(delete {self.lock.path} if that process is gone)"
            )
        raise VmlabError(f"{self.lock.path}: cannot take the run lock")

    def __exit__(self, *exc):
        self.lock.release()
        return False


def _lock_holder(path):
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}


def _remove(path):
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


def command_line():
    return [os.path.basename(sys.argv[0])] + sys.argv[1:] if sys.argv else []
