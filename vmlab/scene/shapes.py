"""[[shapes]] -> triangles (with material and emission per triangle) and analytic spheres.

Triangles may carry per-corner texture coordinates and shading normals (meshes that have them,
`triangles`/`quads` given `uvs`/`normals`, the primitives): SceneArrays' tri_uv and tri_ns. Where
some shape has them and another does not, the other gets what Mitsuba uses for a mesh without
them: uv = the barycentrics (corners (0, 0), (1, 0), (0, 1)) and the face normal (flat)."""

import os
import sys

import numpy as np

from . import primitives
from .fields import FLOAT32_MAX
from .transform import apply_normals, apply_points, parse_transform

SHAPE_KEYS = {
    "triangles": {"vertices", "triangles", "material", "emission", "normals", "uvs"},
    "quads": {"vertices", "quads", "material", "emission", "normals", "uvs"},
    "mesh": {
        "file",
        "material",
        "materials",
        "emission",
        "scale",
        "translate",
        "face_normals",
        "flip_normals",
        "flip_tex_coords",
    },
    "sphere": {"center", "radius", "material", "emission"},
    # Mitsuba 3's primitives (primitives.py), tessellated
    "rectangle": {"material", "emission", "flip_normals"},
    "cube": {"material", "emission", "flip_normals"},
    "disk": {"material", "emission", "flip_normals", "segments"},
    "cylinder": {"p0", "p1", "radius", "material", "emission", "flip_normals", "segments"},
}
for _keys in SHAPE_KEYS.values():
    _keys.add("to_world")


def parse_shapes(c, doc, file, material):
    """(tri_v, tri_mat, tri_emission, sph, sph_mat, sph_emission, tri_uv, tri_ns, sph_rot,
    tri_counts) where tri_counts is each shape's number of triangles (0 for a sphere);
    material(name, key) -> material row; tri_uv (T, 3, 2) and tri_ns (T, 3, 3) are None when no
    shape has them; sph_rot (S, 3, 3) each sphere's rotation (its to_world's, which turns its uv
    as Mitsuba's), None when no sphere is turned."""
    tri_v, tri_mat, tri_em, sph, sph_mat, sph_em, uvs, normals = [], [], [], [], [], [], [], []
    sph_rot, tri_counts = [], []
    shapes = doc.get("shapes", [])
    if not isinstance(shapes, list):
        c.fail("shapes", "expected an array of tables [[shapes]]")
    for i, s in enumerate(shapes):
        key = f"shapes[{i}]"
        t = c.choice(s, key, list(SHAPE_KEYS))
        required = {
            "triangles": ("vertices", "triangles", "material"),
            "quads": ("vertices", "quads", "material"),
            "mesh": ("file",),
            "sphere": ("material",),
        }.get(t, ("material",))
        c.check_keys(s, SHAPE_KEYS[t], key, required=required)
        emission = (
            c.vec3(s["emission"], f"{key}.emission", nonneg=True) if "emission" in s else None
        )
        to_world = parse_transform(c, s["to_world"], f"{key}.to_world") if "to_world" in s else None
        if t == "sphere":
            row, rot = _sphere(c, s, key, to_world)
            sph.append(row)
            sph_rot.append(rot)
            sph_mat.append(material(s["material"], f"{key}.material"))
            sph_em.append(
                emission if emission is not None and np.any(emission > 0) else None
            )  # outward radiance
            tri_counts.append(0)
            continue
        uv = ns = None
        if t in primitives.BUILDERS:
            tri, ns, uv = _primitive(c, s, key, t)
            mids = np.full(len(tri), material(s["material"], f"{key}.material"))
        elif t in ("triangles", "quads"):
            verts = s["vertices"]
            if not isinstance(verts, list) or not verts:
                c.fail(f"{key}.vertices", "expected a non-empty list of [x, y, z]")
            verts = np.array([c.vec3(v, f"{key}.vertices[{j}]") for j, v in enumerate(verts)])
            idx_key = "triangles" if t == "triangles" else "quads"
            n = 3 if t == "triangles" else 4
            faces = s[idx_key]
            if not isinstance(faces, list) or not faces:
                c.fail(f"{key}.{idx_key}", f"expected a non-empty list of {n} vertex indices each")
            tris = []
            for j, f in enumerate(faces):
                if (
                    not isinstance(f, list)
                    or len(f) != n
                    or not all(
                        isinstance(x, int) and not isinstance(x, bool) and 0 <= x < len(verts)
                        for x in f
                    )
                ):
                    c.fail(
                        f"{key}.{idx_key}[{j}]",
                        f"expected {n} integer indices in 0..{len(verts) - 1}, got {f!r}",
                    )
                tris += [f] if n == 3 else [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]
            problem = mesh_problem(verts, np.array(tris))
            if problem:
                c.fail(f"{key}.{idx_key}", problem)
            m = material(s["material"], f"{key}.material")
            tri = verts[np.array(tris)]
            mids = np.full(len(tri), m)
            if "normals" in s:
                ns = _per_vertex(c, s, key, "normals", len(verts), 3)[np.array(tris)]
            if "uvs" in s:
                uv = _per_vertex(c, s, key, "uvs", len(verts), 2)[np.array(tris)]
        else:
            tri, mids, ns, uv = _load_mesh(c, s, key, file, material)
        if to_world is not None:
            tri = apply_points(to_world, tri)
            if ns is not None:
                ns = apply_normals(to_world, ns)
            if not np.all(np.abs(tri) <= FLOAT32_MAX):
                c.fail(f"{key}.to_world", "vertices beyond the float32 range after the transform")
        tri_v.append(tri)
        tri_counts.append(len(tri))
        uvs.append(uv)
        normals.append(ns)
        tri_mat.append(mids)
        tri_em += [emission] * len(tri)

    tri_uv = tri_ns = None
    if any(u is not None for u in uvs):
        bary = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        tri_uv = np.concatenate(
            [
                u if u is not None else np.broadcast_to(bary, (len(t), 3, 2))
                for u, t in zip(uvs, tri_v)
            ]
        )
    if any(n is not None for n in normals):
        tri_ns = np.concatenate(
            [
                n if n is not None else np.repeat(_face_normals(t)[:, None], 3, axis=1)
                for n, t in zip(normals, tri_v)
            ]
        )
    tri_v = np.concatenate(tri_v) if tri_v else np.zeros((0, 3, 3))
    tri_mat = np.concatenate(tri_mat) if tri_mat else np.zeros(0, np.int32)
    return (
        tri_v,
        tri_mat,
        tri_em,
        np.array(sph).reshape(-1, 4),
        np.array(sph_mat, np.int32),
        sph_em,
        tri_uv,
        tri_ns,
        np.array(sph_rot) if any(np.any(r != np.eye(3)) for r in sph_rot) else None,
        tri_counts,
    )


def mesh_problem(vertices, faces, degenerate=True):
    """What is wrong with a triangle list, as text naming the face, or None: a vertex index
    outside the vertex list (a negative one would silently wrap to its end in numpy), a
    vertex that is not finite, and (with `degenerate`) a degenerate triangle (zero area: no ray
    can hit it, and its normal is undefined). Mesh files leave degenerate triangles to
    `degenerate_faces`: exporters write slivers that Mitsuba 3 loads, so they are dropped there."""
    v, f = np.asarray(vertices), np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        return f"expected triangles of 3 integer vertex indices, got an array of shape {f.shape}"
    n = len(v)
    bad = np.flatnonzero(((f < 0) | (f >= n)).any(axis=1))
    if len(bad):
        j = int(bad[0])
        wrap = " (a negative index would wrap to the end of the list)" if np.any(f[j] < 0) else ""
        return (
            f"face {j} {f[j].tolist()}: a vertex index outside 0..{n - 1} "
            f"(the mesh has {n} vertices){wrap}; {len(bad)} such faces"
        )
    finite = np.isfinite(v).all(axis=1)
    if not finite.all():
        j = int(np.flatnonzero(~finite)[0])
        return f"vertex {j} {v[j].tolist()} is not finite"
    zero = degenerate_faces(v, f) if degenerate else ()
    if len(zero):
        j = int(zero[0])
        return (
            f"face {j} {f[j].tolist()} is degenerate (zero area); {len(zero)} such faces "
            "(remove them from the mesh)"
        )
    return None


def degenerate_faces(vertices, faces):
    """Indices of the triangles of zero area (in float64, as the scene stores them)."""
    tri = np.asarray(vertices)[np.asarray(faces)].astype(np.float64)
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return np.flatnonzero(~(area2 > 0))


def _face_normals(tri):
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 0, ln, 1.0)


def _per_vertex(c, s, key, name, n_vertices, width):
    """`normals` ([x, y, z], unit length after normalising) or `uvs` ([u, v]) per vertex of a
    shape."""
    v = s[name]
    if not isinstance(v, list) or len(v) != n_vertices:
        c.fail(
            f"{key}.{name}",
            f"expected one {'[x, y, z]' if width == 3 else '[u, v]'} per vertex "
            f"({n_vertices}), got {len(v) if isinstance(v, list) else type(v).__name__}",
        )
    out = []
    for j, x in enumerate(v):
        if not isinstance(x, list) or len(x) != width:
            c.fail(f"{key}.{name}[{j}]", f"expected {width} numbers, got {x!r}")
        out.append([c.number(e, f"{key}.{name}[{j}]") for e in x])
    out = np.array(out, np.float64)
    if width == 3:
        ln = np.linalg.norm(out, axis=1, keepdims=True)
        if np.any(ln == 0):
            c.fail(f"{key}.{name}[{int(np.argmin(ln))}]", "a normal must not be zero")
        out /= ln
    return out


def _sphere(c, s, key, to_world):
    """centre, radius; Mitsuba's sphere: to_world applied after center and radius (defaults 0 and
    1)."""
    center = c.vec3(s.get("center", [0, 0, 0]), f"{key}.center")
    radius = c.number(s.get("radius", 1.0), f"{key}.radius", lo=0, lo_open=True)
    if to_world is None:
        for k in ("center", "radius"):
            if k not in s:
                c.fail(f"{key}.{k}", "missing required key (or give to_world)")
        return np.concatenate([center, [radius]]), np.eye(3)
    m = to_world[:3, :3]
    k = abs(np.linalg.det(m)) ** (1 / 3)
    if not np.allclose(m.T @ m, k * k * np.eye(3), rtol=0, atol=1e-9 * max(k * k, 1)) or np.any(
        to_world[3] != [0, 0, 0, 1]
    ):
        c.fail(
            f"{key}.to_world",
            "a sphere's transform must be a rotation, uniform scale and translation "
            "(vmlab's spheres are analytic)",
        )
    return np.concatenate([apply_points(to_world, center), [radius * k]]), m / k


def _primitive(c, s, key, t):
    """(triangles, corner normals, corner uvs) of a rectangle, cube, disk or cylinder in its local
    frame."""
    args = {}
    if "segments" in s:
        n = s["segments"]
        if isinstance(n, bool) or not isinstance(n, int) or not 3 <= n <= 4096:
            c.fail(f"{key}.segments", f"expected an integer in 3..4096, got {n!r}")
        args["segments"] = n
    if t == "cylinder":
        args["p0"] = c.vec3(s.get("p0", [0, 0, 0]), f"{key}.p0")
        args["p1"] = c.vec3(s.get("p1", [0, 0, 1]), f"{key}.p1")
        if not np.any(args["p1"] - args["p0"]):
            c.fail(f"{key}.p1", "must differ from p0")
        args["radius"] = c.number(s.get("radius", 1.0), f"{key}.radius", lo=0, lo_open=True)
    v, f, n, uv = primitives.BUILDERS[t](**args)
    flip = s.get("flip_normals", False)
    if not isinstance(flip, bool):
        c.fail(f"{key}.flip_normals", f"expected true or false, got {flip!r}")
    if flip:
        f, n = primitives.flip(f, n)
    return v[f], n[f], uv[f]


def _load_mesh(c, s, key, scene_file, material):
    import trimesh

    path = c.path(s["file"], f"{key}.file", scene_file, "mesh")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".obj", ".ply", ".glb", ".gltf", ".stl", ".off"):
        c.fail(
            f"{key}.file",
            f"unsupported mesh format {ext!r}; allowed: .obj, .ply, .glb, .gltf, .stl, .off",
        )
    try:
        loaded = (
            trimesh.load(path, force=None, process=False, group_material=False)
            if ext == ".obj"
            else trimesh.load(path, process=False)
        )
    except Exception as e:  # trimesh raises many kinds; numpy's messages span lines
        from ..guard import one_line

        c.fail(f"{key}.file", f"trimesh cannot read {path}: {one_line(e)}")
    if isinstance(loaded, trimesh.Scene):
        parts = []
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            g = loaded.geometry[geom_name].copy()
            g.apply_transform(transform)
            parts.append((geom_name, g))
    else:
        parts = [(None, loaded)]
    groups = s.get("materials")
    if groups is not None and not isinstance(groups, dict):
        c.fail(f"{key}.materials", "expected a table: face group name -> material name")
    if groups is None and "material" not in s:
        c.fail(f"{key}", "give 'material' (one for the mesh) or 'materials' (per face group)")
    scale = s.get("scale", 1.0)
    scale = (
        c.vec3(scale, f"{key}.scale")
        if isinstance(scale, list)
        else np.full(3, c.number(scale, f"{key}.scale", lo=0, lo_open=True))
    )
    translate = c.vec3(s.get("translate", [0, 0, 0]), f"{key}.translate")
    flags = {}
    for name, default in (
        ("face_normals", False),
        ("flip_normals", False),
        ("flip_tex_coords", ext == ".obj"),
    ):
        flags[name] = s.get(name, default)  # Mitsuba's defaults (flip_tex_coords: its OBJ reader's)
        if not isinstance(flags[name], bool):
            c.fail(f"{key}.{name}", f"expected true or false, got {flags[name]!r}")
    tris, mids, normals, uvs = [], [], [], []
    for name, g in parts:
        if not hasattr(g, "faces") or len(g.faces) == 0:
            continue
        if groups is not None and name in groups:
            m = material(groups[name], f"{key}.materials.{name}")
        elif "material" in s:
            m = material(s["material"], f"{key}.material")
        else:
            c.fail(
                f"{key}.materials",
                f"no material for face group {name!r}; groups in the file: "
                f"{', '.join(str(n) for n, _ in parts)}",
            )
        v = np.asarray(g.vertices, np.float64) * scale + translate
        if not np.all(np.abs(v) <= FLOAT32_MAX):  # nan, inf, or scaled beyond float32
            c.fail(
                f"{key}.file",
                f"{path}: vertex coordinates (after scale and translate) must be finite "
                f"and within the float32 range (|x| <= {FLOAT32_MAX:.4g})",
            )
        faces = np.asarray(g.faces)
        problem = mesh_problem(v, faces, degenerate=False)  # before v[faces]: no index wraps
        if problem:
            c.fail(f"{key}.file", f"{path}: {problem}")
        zero = degenerate_faces(v, faces)
        if len(zero):  # no ray can hit them, and light sampling (by area) never picks them
            print(
                f"vmlab: warning: {path}: {len(zero)} degenerate (zero-area) triangles dropped "
                f"(the first is face {int(zero[0])} {faces[zero[0]].tolist()})",
                file=sys.stderr,
            )
            faces = np.delete(faces, zero, axis=0)
            if len(faces) == 0:
                continue
        if flags["flip_normals"]:
            faces = faces[:, ::-1]
        tris.append(v[faces])
        mids.append(np.full(len(faces), m))
        # normals the file gives (trimesh caches them on load; otherwise it would compute them)
        vn = None
        if not flags["face_normals"] and "vertex_normals" in g._cache.cache:
            vn = (
                np.asarray(g.vertex_normals, np.float64) / scale
            )  # the inverse transpose of the scale
            ln = np.linalg.norm(vn, axis=1, keepdims=True)
            if not np.all(np.isfinite(vn)) or np.any(ln == 0):
                c.fail(f"{key}.file", f"{path}: vertex normals must be finite and non-zero")
            vn = (-1.0 if flags["flip_normals"] else 1.0) * vn / ln
        uv = getattr(getattr(g, "visual", None), "uv", None)
        if uv is not None and len(uv) and len(uv) != len(v):
            c.fail(f"{key}.file", f"{path}: {len(uv)} texture coordinates for {len(v)} vertices")
        if uv is not None and len(uv):
            uv = np.array(uv, np.float64)
            if not np.all(np.isfinite(uv)):
                c.fail(f"{key}.file", f"{path}: texture coordinates must be finite")
            if flags["flip_tex_coords"]:
                uv[:, 1] = 1.0 - uv[:, 1]
        else:
            uv = None
        normals.append(None if vn is None else vn[faces])
        uvs.append(None if uv is None else uv[faces])
    if not tris:
        c.fail(f"{key}.file", f"{path} holds no triangles")
    return np.concatenate(tris), np.concatenate(mids), _join(normals, tris, 3), _join(uvs, tris, 2)


def _join(parts, tris, width):
    """The mesh's per-corner attribute, or None; parts without it get the flat default (barycentric
    uv corners, the face normal)."""
    if all(p is None for p in parts):
        return None
    fill = (
        (lambda t: np.repeat(_face_normals(t)[:, None], 3, axis=1))
        if width == 3
        else (
            lambda t: np.broadcast_to(
                np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), (len(t), 3, 2)
            )
        )
    )
    return np.concatenate([p if p is not None else fill(t) for p, t in zip(parts, tris)])
