"""The smooth-shaded icosphere scene of tests/test_shading_normals.py and
tests/test_mitsuba_frames.py: an icosphere of 80 faces whose corner normals are the exact sphere
normals (so it shades like a sphere, but its silhouette and shadow are polygons) resting on a floor,
and Mitsuba 3's reading of the same corner normals from PLY files (face_normals = false: Mitsuba
then interpolates them). Each test builds its own scene around them (camera, materials, lights)."""

import mitsuba_reference
import numpy as np

CENTRE, RADIUS = np.array([0.0, 0.0, 0.75]), 0.75


def icosphere(subdivisions=1):
    """Vertices on the unit sphere and faces (outward winding) of a subdivided icosahedron."""
    t = (1 + 5**0.5) / 2
    v = [
        [-1, t, 0],
        [1, t, 0],
        [-1, -t, 0],
        [1, -t, 0],
        [0, -1, t],
        [0, 1, t],
        [0, -1, -t],
        [0, 1, -t],
        [t, 0, -1],
        [t, 0, 1],
        [-t, 0, -1],
        [-t, 0, 1],
    ]
    f = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ]
    v = [list(np.array(p) / np.linalg.norm(p)) for p in v]
    for _ in range(subdivisions):
        mid, nf = {}, []

        def m(a, b, mid=mid):
            k = (min(a, b), max(a, b))
            if k not in mid:
                p = (np.array(v[a]) + np.array(v[b])) / 2
                v.append(list(p / np.linalg.norm(p)))
                mid[k] = len(v) - 1
            return mid[k]

        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        f = nf
    return np.array(v), np.array(f)


def ball(material, flat=False):
    """The icosphere (radius 0.75, on the floor) as a scene shape; flat: without its corner
    normals (faceted)."""
    v, f = icosphere(1)
    out = {
        "type": "triangles",
        "vertices": (CENTRE + RADIUS * v).tolist(),
        "triangles": f.tolist(),
        "material": material,
    }
    if not flat:
        out["normals"] = v.tolist()
    return out


def floor(material="floor"):
    """A 6 m square floor at z = 0, facing up."""
    return {
        "type": "quads",
        "vertices": [[-3, -3, 0], [3, -3, 0], [3, 3, 0], [-3, 3, 0]],
        "quads": [[0, 1, 2, 3]],
        "material": material,
    }


def write_ply_corners(path, tri, names, values):
    """Triangles (n, 3, 3) as a PLY of unshared vertices, each corner with its float properties
    `names` (e.g. nx, ny, nz) from values (n, 3, len(names))."""
    n = len(tri)
    props = "".join(f"property float {k}\n" for k in names)
    with open(path, "w") as f:
        f.write(
            f"ply\nformat ascii 1.0\nelement vertex {3 * n}\nproperty float x\nproperty float y\n"
            f"property float z\n{props}element face {n}\n"
            "property list uchar int vertex_indices\nend_header\n"
        )
        for p, q in zip(tri.reshape(-1, 3), values.reshape(-1, len(names))):
            f.write(" ".join(f"{x:.17g}" for x in (*p, *q)) + "\n")
        for i in range(n):
            f.write(f"3 {3 * i} {3 * i + 1} {3 * i + 2}\n")


def reference(scene, res, n_batches, spp, max_length, folder):
    """Mitsuba's batches of a scene (tests/mitsuba_reference.py) with each mesh group's PLY
    rewritten with its per-corner normals (face_normals = false)."""
    sc = scene.arrays

    def corner_normals(d):
        for key, shape in d.items():
            if key.startswith("mesh-"):
                m, light = (int(x) for x in key[len("mesh-") :].split("-", 1))
                rows = [
                    i
                    for i in range(len(sc.tri_v))
                    if sc.tri_mat[i] == m and sc.tri_light[i] == light
                ]
                names = ("nx", "ny", "nz")
                write_ply_corners(shape["filename"], sc.tri_v[rows], names, sc.tri_ns[rows])
                shape["face_normals"] = False

    return mitsuba_reference.mitsuba_batches(
        scene, res, res, n_batches, spp, max_length, folder, edit=corner_normals
    )
