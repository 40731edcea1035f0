"""[[shapes]] -> triangles (with material and emission per triangle) and analytic spheres."""
import os

import numpy as np

from . import primitives
from .fields import FLOAT32_MAX
from .transform import apply_points, parse_transform

SHAPE_KEYS = {
    "triangles": {"vertices", "triangles", "material", "emission"},
    "quads": {"vertices", "quads", "material", "emission"},
    "mesh": {"file", "material", "materials", "emission", "scale", "translate"},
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
    """(tri_v, tri_mat, tri_emission, sph, sph_mat, sph_emission); material(name, key) -> material row."""
    tri_v, tri_mat, tri_em, sph, sph_mat, sph_em = [], [], [], [], [], []
    shapes = doc.get("shapes", [])
    if not isinstance(shapes, list):
        c.fail("shapes", "expected an array of tables [[shapes]]")
    for i, s in enumerate(shapes):
        key = f"shapes[{i}]"
        t = c.choice(s, key, list(SHAPE_KEYS))
        required = {"triangles": ("vertices", "triangles", "material"), "quads": ("vertices", "quads", "material"),
                    "mesh": ("file",), "sphere": ("material",)}.get(t, ("material",))
        c.check_keys(s, SHAPE_KEYS[t], key, required=required)
        emission = c.vec3(s["emission"], f"{key}.emission", nonneg=True) if "emission" in s else None
        to_world = parse_transform(c, s["to_world"], f"{key}.to_world") if "to_world" in s else None
        if t == "sphere":
            sph.append(_sphere(c, s, key, to_world))
            sph_mat.append(material(s["material"], f"{key}.material"))
            sph_em.append(emission if emission is not None and np.any(emission > 0) else None)  # outward radiance
            continue
        if t in primitives.BUILDERS:
            tri = _primitive(c, s, key, t)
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
                if (not isinstance(f, list) or len(f) != n
                        or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < len(verts) for x in f)):
                    c.fail(f"{key}.{idx_key}[{j}]", f"expected {n} integer indices in 0..{len(verts) - 1}, got {f!r}")
                tris += [f] if n == 3 else [[f[0], f[1], f[2]], [f[0], f[2], f[3]]]
            m = material(s["material"], f"{key}.material")
            tri = verts[np.array(tris)]
            mids = np.full(len(tri), m)
        else:
            tri, mids = _load_mesh(c, s, key, file, material)
        if to_world is not None:
            tri = apply_points(to_world, tri)
            if not np.all(np.abs(tri) <= FLOAT32_MAX):
                c.fail(f"{key}.to_world", "vertices beyond the float32 range after the transform")
        tri_v.append(tri)
        tri_mat.append(mids)
        tri_em += [emission] * len(tri)

    tri_v = np.concatenate(tri_v) if tri_v else np.zeros((0, 3, 3))
    tri_mat = np.concatenate(tri_mat) if tri_mat else np.zeros(0, np.int32)
    return tri_v, tri_mat, tri_em, np.array(sph).reshape(-1, 4), np.array(sph_mat, np.int32), sph_em


def _sphere(c, s, key, to_world):
    """centre, radius; Mitsuba's sphere: to_world applied after center and radius (defaults 0 and 1)."""
    center = c.vec3(s.get("center", [0, 0, 0]), f"{key}.center")
    radius = c.number(s.get("radius", 1.0), f"{key}.radius", lo=0, lo_open=True)
    if to_world is None:
        for k in ("center", "radius"):
            if k not in s:
                c.fail(f"{key}.{k}", "missing required key (or give to_world)")
        return np.concatenate([center, [radius]])
    m = to_world[:3, :3]
    k = abs(np.linalg.det(m)) ** (1 / 3)
    if not np.allclose(m.T @ m, k * k * np.eye(3), rtol=0, atol=1e-9 * max(k * k, 1)) or np.any(to_world[3] != [0, 0, 0, 1]):
        c.fail(f"{key}.to_world", "a sphere's transform must be a rotation, uniform scale and translation "
               "(vmlab's spheres are analytic)")
    return np.concatenate([apply_points(to_world, center), [radius * k]])


def _primitive(c, s, key, t):
    """(n, 3, 3) triangles of a rectangle, cube, disk or cylinder in its local frame."""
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
    v, f, n, _ = primitives.BUILDERS[t](**args)
    flip = s.get("flip_normals", False)
    if not isinstance(flip, bool):
        c.fail(f"{key}.flip_normals", f"expected true or false, got {flip!r}")
    if flip:
        f, n = primitives.flip(f, n)
    return v[f]


def _load_mesh(c, s, key, scene_file, material):
    import trimesh

    path = c.path(s["file"], f"{key}.file", scene_file, "mesh")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".obj", ".ply", ".glb", ".gltf", ".stl", ".off"):
        c.fail(f"{key}.file", f"unsupported mesh format {ext!r}; allowed: .obj, .ply, .glb, .gltf, .stl, .off")
    try:
        loaded = trimesh.load(path, force=None, process=False, group_material=False) if ext == ".obj" \
            else trimesh.load(path, process=False)
    except Exception as e:  # trimesh raises many kinds
        c.fail(f"{key}.file", f"trimesh cannot read {path}: {e}")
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
    scale = c.vec3(scale, f"{key}.scale") if isinstance(scale, list) else np.full(3, c.number(scale, f"{key}.scale", lo=0, lo_open=True))
    translate = c.vec3(s.get("translate", [0, 0, 0]), f"{key}.translate")
    tris, mids = [], []
    for name, g in parts:
        if not hasattr(g, "faces") or len(g.faces) == 0:
            continue
        if groups is not None and name in groups:
            m = material(groups[name], f"{key}.materials.{name}")
        elif "material" in s:
            m = material(s["material"], f"{key}.material")
        else:
            c.fail(f"{key}.materials", f"no material for face group {name!r}; groups in the file: "
                   f"{', '.join(str(n) for n, _ in parts)}")
        v = np.asarray(g.vertices, np.float64) * scale + translate
        if not np.all(np.abs(v) <= FLOAT32_MAX):  # nan, inf, or scaled beyond float32
            c.fail(f"{key}.file", f"{path}: vertex coordinates (after scale and translate) must be finite "
                   f"and within the float32 range (|x| <= {FLOAT32_MAX:.4g})")
        tris.append(v[np.asarray(g.faces)])
        mids.append(np.full(len(g.faces), m))
    if not tris:
        c.fail(f"{key}.file", f"{path} holds no triangles")
    return np.concatenate(tris), np.concatenate(mids)
