"""Mitsuba's binary grid-volume format (.vol), as Mitsuba 3's VolumeGrid reads and writes it
(src/render/volumegrid.cpp; the table in the gridvolume plugin's documentation,
src/volumes/grid.cpp), little endian:

    bytes 0-2    'VOL'
    byte 3       version: 3
    bytes 4-7    encoding (int32): 1 = float32, the only one
    bytes 8-19   xres, yres, zres (int32)
    bytes 20-23  channels (int32): 1, 3 or 6
    bytes 24-47  bounding box (float32): xmin, ymin, zmin, xmax, ymax, zmax
    bytes 48-    the values, data[((z * yres + y) * xres + x) * channels + c]
"""

import numpy as np

from ..errors import VmlabError

_HEAD = np.dtype(
    [
        ("magic", "S3"),
        ("version", "u1"),
        ("encoding", "<i4"),
        ("res", "<i4", 3),
        ("channels", "<i4"),
        ("bbox", "<f4", 6),
    ]
)
CHANNELS = (1, 3, 6)


def read_vol(path):
    """(data, bbox): data a float32 array (zres, yres, xres, channels), bbox (6,) float64 the
    file's box (lo xyz, hi xyz). Errors name the file and what is wrong."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise VmlabError(f"{path}: cannot read the grid volume: {e.strerror}") from None
    if len(raw) < _HEAD.itemsize:
        raise VmlabError(
            f"{path}: not a Mitsuba .vol grid: {len(raw)} bytes, shorter than its "
            f"{_HEAD.itemsize}-byte header"
        )
    h = np.frombuffer(raw, _HEAD, 1)[0]
    if h["magic"] != b"VOL":
        raise VmlabError(f"{path}: not a Mitsuba .vol grid: it does not start with 'VOL'")
    if h["version"] != 3:
        raise VmlabError(f"{path}: .vol version {h['version']}; only version 3 is supported")
    if h["encoding"] != 1:
        raise VmlabError(
            f"{path}: .vol encoding {h['encoding']}; only 1 (float32) is supported, as in Mitsuba 3"
        )
    res, ch = [int(r) for r in h["res"]], int(h["channels"])
    if min(res) < 1:
        raise VmlabError(f"{path}: .vol resolution {res}: each must be at least 1")
    if ch not in CHANNELS:
        raise VmlabError(f"{path}: .vol with {ch} channels; allowed: 1, 3, 6")
    n = res[0] * res[1] * res[2] * ch
    if len(raw) != _HEAD.itemsize + 4 * n:
        raise VmlabError(
            f"{path}: .vol of {res[0]}x{res[1]}x{res[2]}x{ch} float32 values needs "
            f"{_HEAD.itemsize + 4 * n} bytes, the file has {len(raw)}"
        )
    data = np.frombuffer(raw, "<f4", n, _HEAD.itemsize).reshape(res[2], res[1], res[0], ch)
    return data.astype(np.float32), h["bbox"].astype(np.float64)


def write_vol(path, data, bbox=(0.0, 0.0, 0.0, 1.0, 1.0, 1.0)):
    """Write data (zres, yres, xres) or (zres, yres, xres, channels) as a version-3 float32 .vol."""
    data = np.asarray(data, np.float32)
    if data.ndim == 3:
        data = data[..., None]
    if data.ndim != 4 or data.shape[3] not in CHANNELS:
        raise ValueError(f"expected (z, y, x[, 1 | 3 | 6]) values, got shape {data.shape}")
    h = np.zeros(1, _HEAD)
    h["magic"], h["version"], h["encoding"] = b"VOL", 3, 1
    h["res"] = data.shape[2], data.shape[1], data.shape[0]
    h["channels"], h["bbox"] = data.shape[3], bbox
    with open(path, "wb") as f:
        f.write(h.tobytes() + data.astype("<f4").tobytes())
