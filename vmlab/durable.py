"""Durable writes: every result file goes through here.

A result is written to a hidden temporary file beside it (`.NAME.partial-PID`: no result glob such
as `*.exr`, `*.json` or `*.csv` matches it), every write and the close are checked, the file is
fsynced, checked again where the format allows (`verify`), and only then renamed over the target
(POSIX rename is atomic: a reader sees the old file or the new one, never half of one) and the
folder fsynced, so the rename survives a power cut. On any failure the temporary file is removed,
the old target is left as it was, and a `WriteError` names the file and the reason.

`clean_stale` removes temporary files that an interrupted process left behind.
"""

import errno
import os
import re
import shutil

from .errors import VmlabError

_TEMP = re.compile(r"^\.(?P<name>.+)\.partial-(?P<pid>\d+)$")
# names older versions used for their temporary files: NAME.tmp.exr, NAME.tmpPID, NAME.tmpPID.npy
_LEGACY = re.compile(r"^.+(\.tmp\.exr|\.tmp\d+|\.tmp\d+\.npy)$")


class WriteError(VmlabError):
    """A result file could not be written; the previous version of the file, if any, is
    untouched."""


def temp_path(path):
    d, name = os.path.split(os.path.abspath(path))
    return os.path.join(d, f".{name}.partial-{os.getpid()}")


def is_temp(name):
    return bool(_TEMP.match(name) or _LEGACY.match(name))


def _reason(e, folder=None):
    if isinstance(e, OSError):
        text = e.strerror or str(e)
        if e.errno in (errno.ENOSPC, errno.EDQUOT):
            return text + " (free some space and run the same command again)"
        if e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
            text += " (choose a writable location)"
        return text
    text = (str(e).strip().splitlines() or ["unknown error"])[0]  # image libraries repeat per block
    try:
        free = shutil.disk_usage(folder).free if folder else None
    except OSError:
        free = None
    if free is not None and free < (16 << 20):  # libraries that report a short write but no errno
        text += (
            f" (the disk is full: {free} bytes free; "
            "free some space and run the same command again)"
        )
    return text


def _open(path, mode):
    """The one place temporary files are opened (tests swap it for a fault-injecting writer)."""
    return open(path, mode)


def _fsync_dir(d):
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems cannot sync a directory; the rename itself has happened
        pass
    finally:
        os.close(fd)


def write_with(path, produce, verify=None):
    """produce(tmp) writes the file; verify(tmp), if given, raises unless what is on disk is right.
    Then fsync and rename over `path`. Returns `path`."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise WriteError(f"{path}: cannot write: it is a directory")
    tmp = temp_path(path)
    try:
        os.makedirs(os.path.dirname(tmp), exist_ok=True)
        produce(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(
                fd
            )  # a delayed write error (NFS, a full disk) surfaces here, before the rename
        finally:
            os.close(fd)
        if verify is not None:
            verify(tmp)
        os.replace(tmp, path)
    except BaseException as e:  # also KeyboardInterrupt: never leave the temporary file behind
        ours = isinstance(e, (OSError, ValueError)) or (
            isinstance(e, VmlabError) and not isinstance(e, WriteError)
        )
        reason = (
            _reason(e, os.path.dirname(tmp)).replace(tmp, path) if ours else None
        )  # free space before cleanup
        try:
            os.remove(tmp)
        except OSError:
            pass
        if ours:
            raise WriteError(f"{path}: cannot write: {reason}; nothing was written") from e
        raise
    _fsync_dir(os.path.dirname(os.path.abspath(path)))
    return path


def write_bytes(path, data):
    def produce(tmp):
        with _open(tmp, "wb") as f:  # close() flushes: its error is raised too
            f.write(data)
            f.flush()

    return write_with(path, produce)


def write_text(path, text):
    return write_bytes(path, text.encode("utf-8"))


def write_npy(path, array):
    import numpy as np

    def produce(tmp):
        with _open(tmp, "wb") as f:
            np.save(f, np.asarray(array), allow_pickle=False)
            f.flush()

    return write_with(path, produce)


def check_writable(path, flag):
    """Refuse, before any work, an output path that cannot be written: a directory, a missing or
    read-only folder. Probes with a real temporary file (permission bits do not stop root)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise VmlabError(f"{flag}: {path} is a directory; give a file name")
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise VmlabError(f"{flag}: directory of {path} does not exist")
    probe_dir(d, flag)


def probe_dir(d, flag):
    """Refuse a folder that cannot hold new files (read-only, no permission, full)."""
    probe = os.path.join(d, f".vmlab-write-probe.partial-{os.getpid()}")
    try:
        with open(probe, "wb") as f:
            f.write(b"\0")
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        raise VmlabError(f"{flag}: cannot write into {d}: {_reason(e)}") from None
    finally:
        try:
            os.remove(probe)
        except OSError:
            pass


def process_alive(pid):
    """Is there a process `pid` (ours or another user's)?"""
    if not isinstance(pid, int):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(folder, any_pid=False):
    """Remove temporary files under `folder` left by interrupted writes: those of dead processes,
    or all of them with `any_pid` (the caller holds the folder's lock). Returns the paths
    removed."""
    removed = []
    for root, _, files in os.walk(folder):
        for name in files:
            m = _TEMP.match(name)
            if m:
                pid = int(m.group("pid"))
                if not any_pid and (pid == os.getpid() or process_alive(pid)):
                    continue
            elif not (any_pid and _LEGACY.match(name)):
                continue
            p = os.path.join(root, name)
            try:
                os.remove(p)
                removed.append(p)
            except OSError:
                pass
    return removed
