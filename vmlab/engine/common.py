"""Pieces every stage shares: the MIS power, surface reconstruction, layer indices."""

import math

import numba as nb

from .._numba_cache import if_present  # noqa: F401 (the stages' compile-time switch, re-exported)


@nb.njit(cache=True, inline="always")
def mis(x, beta):
    """The MIS heuristic's power: x^beta (beta = 2 power heuristic, 1 balance heuristic)."""
    if beta == 2.0:
        return x * x
    if beta == 1.0:
        return x
    return x**beta


@nb.njit(cache=True)
def surface(scene, prim, o, d, t, u, v):
    """(px, py, pz, nx, ny, nz, material, light) of the hit of ray o + t d (o, d: 3-tuples) on
    primitive prim at barycentrics (u, v): position rebuilt in float64 from the barycentrics
    (triangles) or projected onto the sphere; unit geometric normal."""
    n_tri = scene.tri_v.shape[0]
    if prim < n_tri:
        tv = scene.tri_v[prim]
        e1x, e1y, e1z = tv[1, 0] - tv[0, 0], tv[1, 1] - tv[0, 1], tv[1, 2] - tv[0, 2]
        e2x, e2y, e2z = tv[2, 0] - tv[0, 0], tv[2, 1] - tv[0, 1], tv[2, 2] - tv[0, 2]
        px = tv[0, 0] + u * e1x + v * e2x
        py = tv[0, 1] + u * e1y + v * e2y
        pz = tv[0, 2] + u * e1z + v * e2z
        nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        return px, py, pz, nx / ln, ny / ln, nz / ln, scene.tri_mat[prim], scene.tri_light[prim]
    k = prim - n_tri
    s = scene.sph[k]
    ox, oy, oz = o
    dx, dy, dz = d
    px, py, pz = ox + t * dx - s[0], oy + t * dy - s[1], oz + t * dz - s[2]
    ln = math.sqrt(px * px + py * py + pz * pz)
    nx, ny, nz = px / ln, py / ln, pz / ln
    return s[0] + s[3] * nx, s[1] + s[3] * ny, s[2] + s[3] * nz, nx, ny, nz, scene.sph_mat[k], -1


@nb.njit(cache=True, inline="always")
def layer_index(k, column):
    """Row of the per-technique layer for path length k: columns 0..k are s = 0..k (t = k + 1 - s),
    columns k + 1 .. 2k - 1 are merges at camera vertex t = 2..k; lengths 1..k-1 take
    k(k-1) rows."""
    return k * (k - 1) + column


def layer_names(layer_max):
    names = []
    for k in range(1, layer_max + 1):
        for s in range(k + 1):
            names.append(f"k{k}.s{s}t{k + 1 - s}")
        for t in range(2, k + 1):
            names.append(f"k{k}.merge_t{t}")
    return names
