"""Durable writes: a full disk, a failed flush or an interrupt never leaves a truncated result or
a temporary file that a result glob matches; the old file stays as it was."""

import errno
import fnmatch
import os
import subprocess

import numpy as np
import pytest

from vmlab import durable, film
from vmlab.durable import WriteError
from vmlab.errors import VmlabError
from vmlab.exp import records


def leftovers(folder):
    return [n for n in os.listdir(folder) if durable.is_temp(n)]


def noise(h=256, w=256):
    return np.random.default_rng(1).random((h, w, 3))  # incompressible: 768 KiB of EXR


def test_temp_names_match_no_result_glob(tmp_path):
    name = os.path.basename(durable.temp_path(str(tmp_path / "N000016.exr")))
    assert name.startswith(".") and durable.is_temp(name)
    for pattern in ("*.exr", "*.json", "*.csv", "*.npy", "*.png"):
        assert not fnmatch.fnmatch(name, pattern)


def test_exr_and_png_on_a_full_disk_fail_and_leave_nothing(tiny_disk):
    for write, name in ((film.write_exr, "img.exr"), (film.write_png, "img.png")):
        with pytest.raises(WriteError) as e:
            write(str(tiny_disk / name), noise())
        msg = str(e.value)
        assert str(tiny_disk / name) in msg and "cannot write" in msg and "disk is full" in msg
        assert os.listdir(tiny_disk) == []  # no truncated image, no temporary file


def test_full_disk_keeps_the_previous_file(tiny_disk):
    path = str(tiny_disk / "img.exr")
    small = np.full((4, 4, 3), 0.25)
    film.write_exr(path, small)
    with pytest.raises(WriteError):
        film.write_exr(path, noise())
    assert np.array_equal(film.read_exr(path)[0], small)  # the old image, intact
    assert leftovers(tiny_disk) == []


def test_a_short_write_the_library_does_not_report_is_caught(tmp_path, monkeypatch):
    """Fault injection: the image library 'succeeds' but the file on disk is cut short."""
    real = film._oiio_write

    def truncating(tmp, spec, data, kind):
        real(tmp, spec, data, kind)
        with open(tmp, "r+b") as f:
            f.truncate(os.path.getsize(tmp) // 2)

    monkeypatch.setattr(film, "_oiio_write", truncating)
    for write, name in ((film.write_exr, "a.exr"), (film.write_png, "a.png")):
        with pytest.raises(WriteError, match="cannot write"):
            write(str(tmp_path / name), noise(32, 32))
    assert os.listdir(tmp_path) == []


class _FullDisk:
    """A file object that takes `room` bytes, then fails as a full disk does."""

    def __init__(self, f, room):
        self.f, self.room = f, room

    def write(self, data):
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


def test_enospc_in_json_csv_npy_writes(tmp_path, monkeypatch):
    records.write_json(str(tmp_path / "state.json"), {"done": [1]})
    monkeypatch.setattr(durable, "_open", lambda p, mode: _FullDisk(open(p, mode), 10))
    for write in (
        lambda: records.write_json(str(tmp_path / "state.json"), {"done": list(range(100))}),
        lambda: records.write_csv(str(tmp_path / "m.csv"), [{"a": i} for i in range(100)], ["a"]),
        lambda: records.write_npy(str(tmp_path / "x.npy"), np.zeros(100)),
    ):
        with pytest.raises(WriteError, match="No space left on device .free some space"):
            write()
    assert records.read_json(str(tmp_path / "state.json")) == {"done": [1]}
    assert sorted(os.listdir(tmp_path)) == ["state.json"]


def test_interrupt_mid_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    def interrupted(p, mode):
        f = open(p, mode)
        f.write(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(durable, "_open", interrupted)
    with pytest.raises(KeyboardInterrupt):
        durable.write_text(str(tmp_path / "run.json"), "{}")
    assert os.listdir(tmp_path) == []


def test_clean_stale_removes_dead_processes_files_only(tmp_path):
    dead = tmp_path / ".x.exr.partial-999999999"
    mine = tmp_path / f".y.exr.partial-{os.getpid()}"
    legacy = tmp_path / "N000004.exr.tmp.exr"
    for p in (dead, mine, legacy):
        p.write_bytes(b"x")
    assert durable.clean_stale(str(tmp_path)) == [str(dead)]
    assert mine.exists() and legacy.exists()
    assert sorted(durable.clean_stale(str(tmp_path), any_pid=True)) == sorted(
        [str(mine), str(legacy)]
    )


def test_damaged_exr_is_named_not_a_crash(tmp_path):
    path = str(tmp_path / "ref.exr")
    film.write_exr(path, noise(16, 16))
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])  # truncated
    with pytest.raises(VmlabError, match="ref.exr: .*(truncated|corrupt|cannot read)"):
        film.read_exr(path)


def test_altered_exr_fails_its_checksum(tmp_path):
    import OpenImageIO as oiio

    path = str(tmp_path / "ref.exr")
    film.write_exr(path, np.full((4, 4, 3), 0.5), metadata=dict(reference_key="k"))
    buf = oiio.ImageBuf(path)  # another tool changes one pixel, keeps metadata
    buf.setpixel(1, 1, (9.0, 9.0, 9.0))
    buf.write(str(tmp_path / "edited.exr"))
    with pytest.raises(VmlabError, match="does not match its checksum"):
        film.read_exr(str(tmp_path / "edited.exr"))
    film.write_exr(str(tmp_path / "plain.exr"), np.zeros((2, 2, 3)))
    assert film.read_exr(str(tmp_path / "plain.exr"))[0].shape == (2, 2, 3)


def test_check_writable_refuses_directories_and_read_only_folders(tmp_path):
    with pytest.raises(VmlabError, match="--output: .* is a directory"):
        durable.check_writable(str(tmp_path), "--output")
    with pytest.raises(VmlabError, match="--png: directory of .* does not exist"):
        durable.check_writable(str(tmp_path / "no" / "x.png"), "--png")
    ro = tmp_path / "ro"
    ro.mkdir()
    p = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)], capture_output=True
    )
    if p.returncode != 0:
        if os.geteuid() == 0:
            pytest.skip("root ignores permission bits and cannot mount a read-only tmpfs here")
        ro.chmod(0o555)
    try:
        with pytest.raises(VmlabError, match="--output: cannot write into .*ro"):
            durable.check_writable(str(ro / "x.exr"), "--output")
    finally:
        if p.returncode == 0:
            subprocess.run(["umount", str(ro)], capture_output=True)
        ro.chmod(0o755)
