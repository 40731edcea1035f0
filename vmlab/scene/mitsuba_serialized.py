"""Mitsuba's `serialized` mesh format (read from its published layout), and a PLY writer.

File: a sequence of meshes, each [uint16 0x041C, uint16 version (3 or 4), zlib stream], then a
table of each mesh's byte offset (uint64 in version 4, uint32 in version 3) and a uint32 count.
Zlib stream: uint32 flags, (version 4) a NUL-terminated UTF-8 name, uint64 vertex count,
uint64 triangle count, positions, [normals], [uvs], [colours] (float32, or float64 with flag
0x2000), then 3 indices per triangle (uint32, or uint64 beyond 2^32 vertices). Little endian.
"""

import struct
import zlib

import numpy as np

MAGIC = 0x041C
F_NORMALS, F_UVS, F_COLORS, F_FACE_NORMALS, F_SINGLE, F_DOUBLE = 0x1, 0x2, 0x8, 0x10, 0x1000, 0x2000


class SerializedError(ValueError):
    pass


def read_serialized(path, index=0):
    """dict(vertices, faces, normals or None, uvs or None, face_normals, name, double) of mesh
    `index`."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 8:
        raise SerializedError("file too short")
    magic, version = struct.unpack_from("<HH", data, 0)
    if magic != MAGIC or version not in (3, 4):
        raise SerializedError(
            f"not a Mitsuba serialized mesh (header {magic:#06x}, version {version}; expected "
            f"{MAGIC:#06x}, version 3 or 4)"
        )
    count = struct.unpack_from("<I", data, len(data) - 4)[0]
    width = 8 if version == 4 else 4
    table = len(data) - 4 - width * count
    if count == 0 or table < 4:
        raise SerializedError(f"damaged offset table ({count} meshes)")
    if not 0 <= index < count:
        raise SerializedError(
            f"shape_index {index} out of range: the file holds {count} meshes (0..{count - 1})"
        )
    offsets = struct.unpack_from(f"<{count}{'Q' if version == 4 else 'I'}", data, table)
    start = offsets[index]
    end = offsets[index + 1] if index + 1 < count else table
    if not 0 <= start < end <= table:
        raise SerializedError(f"damaged offset table (mesh {index} at {start}..{end})")
    magic, v = struct.unpack_from("<HH", data, start)
    if magic != MAGIC:
        raise SerializedError(f"mesh {index}: bad header {magic:#06x}")
    z = zlib.decompressobj()
    try:
        raw = z.decompress(data[start + 4 : end])
    except zlib.error as e:
        raise SerializedError(f"mesh {index}: zlib: {e}") from None
    if not z.eof:  # decompress returns what it has of a stream cut short, without an error
        raise SerializedError(f"mesh {index}: its compressed data is cut short")
    try:
        return _decode(raw, v)
    except struct.error as e:
        raise SerializedError(f"mesh {index}: truncated or damaged data ({e})") from None
    except ValueError as e:  # numpy's short buffer, or what mesh_problem found
        raise SerializedError(f"mesh {index}: damaged data: {e}") from None


def _decode(raw, version):
    flags = struct.unpack_from("<I", raw, 0)[0]
    pos = 4
    name = ""
    if version == 4:
        end = raw.index(b"\0", pos)
        name = raw[pos:end].decode("utf-8", "replace")
        pos = end + 1
    nv, nt = struct.unpack_from("<QQ", raw, pos)
    pos += 16
    dt = np.dtype("<f8") if flags & F_DOUBLE else np.dtype("<f4")

    def take(n, dtype):
        nonlocal pos
        a = np.frombuffer(raw, dtype, n, pos)
        pos += n * dtype.itemsize
        return a

    verts = take(3 * nv, dt).reshape(nv, 3)
    normals = take(3 * nv, dt).reshape(nv, 3) if flags & F_NORMALS else None
    uvs = take(2 * nv, dt).reshape(nv, 2) if flags & F_UVS else None
    if flags & F_COLORS:
        take(3 * nv, dt)
    faces = take(3 * nt, np.dtype("<u8") if nv > 0xFFFFFFFF else np.dtype("<u4")).reshape(nt, 3)
    if pos != len(raw):
        raise ValueError(
            f"{len(raw) - pos} bytes after the {nv} vertices and {nt} triangles its header counts"
        )
    from .shapes import mesh_problem

    problem = mesh_problem(verts, faces.astype(np.int64), degenerate=False)
    for what, a in (("normal", normals), ("texture coordinate", uvs)):
        if problem is None and a is not None and not np.isfinite(a).all():
            j = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
            problem = f"{what} {j} {a[j].tolist()} is not finite"
    if problem:
        raise ValueError(problem)
    return dict(
        vertices=verts,
        faces=faces.astype(np.int64),
        normals=normals,
        uvs=uvs,
        face_normals=bool(flags & F_FACE_NORMALS),
        name=name,
        double=bool(flags & F_DOUBLE),
    )


def write_serialized(path, meshes, version=4):
    """Write meshes (dicts of vertices, faces, optional normals, uvs, name, double) in the layout
    read_serialized reads (the tests' fixture writer; vmlab never writes serialized files
    itself)."""
    blobs = []
    for m in meshes:
        dt = "<f8" if m.get("double") else "<f4"
        flags = (
            (F_DOUBLE if m.get("double") else F_SINGLE)
            | (F_NORMALS if m.get("normals") is not None else 0)
            | (F_UVS if m.get("uvs") is not None else 0)
            | (F_FACE_NORMALS if m.get("face_normals") else 0)
        )
        body = struct.pack("<I", flags)
        if version == 4:
            body += m.get("name", "").encode() + b"\0"
        v = np.asarray(m["vertices"])
        body += struct.pack("<QQ", len(v), len(m["faces"])) + v.astype(dt).tobytes()
        for k in ("normals", "uvs"):
            if m.get(k) is not None:
                body += np.asarray(m[k]).astype(dt).tobytes()
        body += np.asarray(m["faces"]).astype("<u4").tobytes()
        blobs.append(struct.pack("<HH", MAGIC, version) + zlib.compress(body))
    offsets, out = [], b""
    for b in blobs:
        offsets.append(len(out))
        out += b
    out += struct.pack(f"<{len(offsets)}{'Q' if version == 4 else 'I'}", *offsets) + struct.pack(
        "<I", len(offsets)
    )
    with open(path, "wb") as f:
        f.write(out)


def write_ply(path, mesh):
    """Binary little-endian PLY of a decoded mesh (positions, normals and uvs when present, in the
    mesh's precision), written through a temporary file so a reader never sees half of it."""
    import os

    double = mesh.get("double", False)
    t, dt = ("double", "<f8") if double else ("float", "<f4")
    v = np.asarray(mesh["vertices"])
    cols, props = [v], ["x", "y", "z"]
    if mesh.get("normals") is not None:
        cols.append(np.asarray(mesh["normals"]))
        props += ["nx", "ny", "nz"]
    if mesh.get("uvs") is not None:
        cols.append(np.asarray(mesh["uvs"]))
        props += ["s", "t"]
    faces = np.asarray(mesh["faces"])
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        + "comment written by vmlab\n"  # vmlab's own file (vmlab/outputs.py)
        + f"element vertex {len(v)}\n"
        + "".join(f"property {t} {p}\n" for p in props)
        + f"element face {len(faces)}\nproperty list uchar uint vertex_indices\nend_header\n"
    )
    face_rec = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<u4", 3)])
    face_rec["n"], face_rec["i"] = 3, faces
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(head.encode("ascii"))
        f.write(np.concatenate(cols, axis=1).astype(dt).tobytes())
        f.write(face_rec.tobytes())
    os.replace(tmp, path)
