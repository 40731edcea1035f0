"""Mitsuba 3's primitive shapes as triangle meshes: rectangle, cube, disk, cylinder.

Each builder returns (vertices (n, 3), faces (m, 3), normals (n, 3), uvs (n, 2)) in the shape's
local frame, as Mitsuba 3 parameterises it; `to_world` is applied by the caller (shapes.py).
Windings are such that cross(v1 - v0, v2 - v0) is the outward normal (an area light on them
emits outward, as Mitsuba's does).

Curved shapes are tessellated with `segments` sides (default 64). The polygon's radius is
enlarged so the tessellated area equals the exact area (disk: pi r^2, cylinder: 2 pi r h): an
area light keeps its power exactly; the silhouette deviates from the true circle by at most
1 - cos(pi / segments) ~ 0.12 % of the radius at 64 segments (inside between vertices, outside
at them).
"""

import math

import numpy as np

DEFAULT_SEGMENTS = 64


def rectangle():
    """[-1, 1]^2 in z = 0, normal +z; uv = ((x + 1) / 2, (y + 1) / 2) (Mitsuba's rectangle)."""
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float64)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return v, f, np.tile([0.0, 0.0, 1.0], (4, 1)), (v[:, :2] + 1) / 2


def cube():
    """[-1, 1]^3 with outward faces, four vertices per face (flat normals), uv in [0, 1]^2 per
    face."""
    verts, faces, normals, uvs = [], [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            a, b = np.zeros(3), np.zeros(3)
            a[(axis + 1) % 3] = 1.0
            b[(axis + 2) % 3] = 1.0
            if sign < 0:  # keep cross(a, b) = n
                a, b = b, a
            k = len(verts)
            for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                verts.append(n + s * a + t * b)
                uvs.append(((s + 1) / 2, (t + 1) / 2))
                normals.append(n)
            faces += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
    return np.array(verts), np.array(faces), np.array(normals), np.array(uvs, np.float64)


def _ring(segments):
    phi = 2 * math.pi * np.arange(segments + 1) / segments  # last = first (uv seam)
    return phi, np.cos(phi), np.sin(phi)


def disk(segments=DEFAULT_SEGMENTS):
    """Unit disk in z = 0, normal +z; uv = (r, phi / 2 pi) (Mitsuba's disk), area pi."""
    phi, c, s = _ring(segments)
    # a fan of triangles per segment; radius so that (segments / 2) R^2 sin(2 pi / segments) = pi
    R = math.sqrt(2 * math.pi / (segments * math.sin(2 * math.pi / segments)))
    centre = np.zeros((segments, 3))
    rim = np.stack([R * c, R * s, np.zeros_like(c)], axis=1)
    v = np.concatenate([centre, rim])
    f = np.array([[i, segments + i, segments + i + 1] for i in range(segments)])
    uv = np.concatenate(
        [
            np.stack([np.zeros(segments), (np.arange(segments) + 0.5) / segments], 1),
            np.stack([np.ones(segments + 1), phi / (2 * math.pi)], 1),
        ]
    )
    return v, f, np.tile([0.0, 0.0, 1.0], (len(v), 1)), uv


def cylinder(p0=(0, 0, 0), p1=(0, 0, 1), radius=1.0, segments=DEFAULT_SEGMENTS):
    """Open tube from p0 to p1 (no caps), normals outward; uv = (phi / 2 pi, t along the axis)
    (Mitsuba's cylinder). Lateral area 2 pi r |p1 - p0|."""
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    axis = p1 - p0
    h = np.linalg.norm(axis)
    w = axis / h
    u = np.cross(w, [1.0, 0, 0] if abs(w[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    vv = np.cross(w, u)
    phi, c, s = _ring(segments)
    R = radius * math.pi / (segments * math.sin(math.pi / segments))  # perimeter = 2 pi r
    dirs = np.outer(c, u) + np.outer(s, vv)
    bottom, top = p0 + R * dirs, p1 + R * dirs
    v = np.concatenate([bottom, top])
    n = segments + 1
    f = []
    for i in range(segments):
        f += [
            [i, i + 1, n + i + 1],
            [i, n + i + 1, n + i],
        ]  # cross points outward (u x w ... checked in tests)
    uv = np.concatenate(
        [
            np.stack([phi / (2 * math.pi), np.zeros(n)], 1),
            np.stack([phi / (2 * math.pi), np.ones(n)], 1),
        ]
    )
    return v, np.array(f), np.concatenate([dirs, dirs]), uv


def flip(faces, normals):
    """flip_normals: reversed winding and normals."""
    return faces[:, ::-1].copy(), -normals


BUILDERS = {"rectangle": rectangle, "cube": cube, "disk": disk, "cylinder": cylinder}
