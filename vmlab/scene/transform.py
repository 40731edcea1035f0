"""`to_world` transforms of the scene format: 4x4 matrices built as Mitsuba 3 builds them.

A transform is written as one 4x4 row-major matrix `[[...], [...], [...], [...]]`, or as a
table of one operation, or as a list of such tables applied in order (the first one first,
as Mitsuba's `<transform>` children compose):

    { translate = [x, y, z] }
    { scale = s }  or  { scale = [sx, sy, sz] }
    { rotate = { axis = [x, y, z], angle = degrees } }
    { matrix = [[...4x4...]] }
    { lookat = { origin = [..], target = [..], up = [..] } }   # a camera's frame, +z toward target

Points map by M @ [p, 1]; normals by the inverse transpose of M's upper 3x3.
"""

import math

import numpy as np

OPERATIONS = ("translate", "scale", "rotate", "matrix", "lookat")


def translate(t):
    m = np.eye(4)
    m[:3, 3] = t
    return m


def scale(s):
    return np.diag([s[0], s[1], s[2], 1.0])


def rotate(axis, degrees):
    """Rotation by `degrees` about `axis`, counter-clockwise looking down the axis
    (right-handed)."""
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    t = math.radians(degrees)
    c, s = math.cos(t), math.sin(t)
    x, y, z = a
    m = np.eye(4)
    m[:3, :3] = [
        [c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
        [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
        [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)],
    ]
    return m


def look_at(origin, target, up):
    """Mitsuba's look_at: local +z toward target, +y along up (orthogonalised), x = up x z... as
    Transform4f::look_at builds it (left = cross(up, dir), new_up = cross(dir, left))."""
    origin, target, up = (np.asarray(v, np.float64) for v in (origin, target, up))
    d = target - origin
    d /= np.linalg.norm(d)
    left = np.cross(up / np.linalg.norm(up), d)
    left /= np.linalg.norm(left)
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, origin
    return m


def apply_points(m, p):
    p = np.asarray(p, np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def apply_vectors(m, v):
    return np.asarray(v, np.float64) @ m[:3, :3].T


def apply_normals(m, n):
    """Normals by the inverse transpose, renormalised."""
    out = np.asarray(n, np.float64) @ np.linalg.inv(m[:3, :3])
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def parse_transform(c, v, key):
    """A 4x4 matrix from a scene value (see the module docstring); c is the file's `Fields`."""
    if isinstance(v, list) and len(v) == 4 and all(isinstance(r, list) for r in v):
        return _matrix(c, v, key)
    ops = v if isinstance(v, list) else [v]
    m = np.eye(4)
    for i, op in enumerate(ops):
        k = f"{key}[{i}]" if isinstance(v, list) else key
        if not isinstance(op, dict) or len(op) != 1 or next(iter(op)) not in OPERATIONS:
            c.fail(
                k,
                f"expected a 4x4 matrix or a table with one of {', '.join(OPERATIONS)}, got {op!r}",
            )
        name, arg = next(iter(op.items()))
        if name == "translate":
            step = translate(c.vec3(arg, f"{k}.translate"))
        elif name == "scale":
            s = c.vec3(arg, f"{k}.scale")
            if np.any(s == 0):
                c.fail(f"{k}.scale", "a zero scale collapses the shape")
            step = scale(s)
        elif name == "rotate":
            c.check_keys(arg, {"axis", "angle"}, f"{k}.rotate", required=("axis", "angle"))
            step = rotate(
                c.vec3(arg["axis"], f"{k}.rotate.axis", nonzero=True),
                c.number(arg["angle"], f"{k}.rotate.angle"),
            )
        elif name == "matrix":
            step = _matrix(c, arg, f"{k}.matrix")
        else:
            c.check_keys(
                arg, {"origin", "target", "up"}, f"{k}.lookat", required=("origin", "target", "up")
            )
            o, t = (
                c.vec3(arg["origin"], f"{k}.lookat.origin"),
                c.vec3(arg["target"], f"{k}.lookat.target"),
            )
            u = c.vec3(arg["up"], f"{k}.lookat.up", nonzero=True)
            if not np.any(t - o):
                c.fail(f"{k}.lookat.target", "must differ from origin")
            if np.linalg.norm(np.cross(t - o, u)) < 1e-9 * np.linalg.norm(t - o) * np.linalg.norm(
                u
            ):
                c.fail(f"{k}.lookat.up", "must not be parallel to target - origin")
            step = look_at(o, t, u)
        m = step @ m
    return m


def _matrix(c, v, key):
    if (
        not isinstance(v, list)
        or len(v) != 4
        or not all(isinstance(r, list) and len(r) == 4 for r in v)
    ):
        c.fail(key, f"expected a 4x4 matrix (4 rows of 4 numbers), got {v!r}")
    m = np.array([[c.number(x, key) for x in r] for r in v])
    if abs(np.linalg.det(m[:3, :3])) < 1e-12:
        c.fail(key, "the matrix is singular (it collapses the shape)")
    return m
