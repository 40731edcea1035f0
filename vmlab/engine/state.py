"""The engine's state types: one sub-path's wavefront state, and the stored light vertices.

Both are named tuples of structure-of-arrays columns (SmallVCM's SubPathState and
PathVertex; pbrt-v4's SOA work items). numba types a named tuple of arrays as a tuple,
so stage kernels take one `state` argument, read `state.vcm[i]`, and stay cacheable.
A new per-path field is one line in a type below and one in its allocator.

A sub-path's row i is its path (camera path i is pixel i's), so state never moves
between bounces; the queue of active rows shrinks instead. Stored light vertices are
appended as they are made and then sorted by path (`sort_by_path`), so a camera path
finds the vertices of its light path at rows start[p] .. start[p + 1] - 1 in bounce order.
"""

from collections import namedtuple

import numba as nb
import numpy as np

from ..kernels import bsdf
from ..kernels.texture import material_of
from ..layout import MATERIAL_WIDTH, R_CONT, R_PATH, R_PLEN, R_THR, R_VCM, R_VM, R_VM_D, R_WI
from ..parallel import parallel_for, stage
from .common import if_present
from .mis_full import mis_scratch

PathState = namedtuple(
    "PathState",
    [
        "o",
        "d",  # (n, 3) ray origin and unit direction of the segment being traced
        "thr",  # (n, 3) throughput of the sub-path (radiance or importance over pdf)
        "vcm",
        "vc",
        "vm",  # MIS quantities dVCM, dVC, dVM (tech. rep. Sec. 4), see mis.py
        "plen",  # (n,) int32 segments traced so far (the vertex about to be hit is vertex plen)
        "alive",  # (n,) bool the path goes on after this bounce
        "spec",  # (n,) bool camera sub-path: every vertex so far was specular
        "finite",  # (n,) bool light sub-path: emitted by a finite (area or point) light
        "t",
        "prim",
        "u",
        "v",  # the closest hit of the segment: distance, primitive (-1 none), barycentrics
        "pos",
        "n",
        "mat",  # (n, 3), (n, 3), (n,) the vertex hit: position, shading-side unit normal, material
        "nonspec",  # (n,) bool the vertex hit can connect and merge (not purely specular)
        "uv",  # (n, 2) the vertex hit: texture coordinates (vertex.arrive)
        "ns",  # (n, 3) the vertex hit: unit shading normal, on the side of n
        "row",  # (n, MATERIAL_WIDTH) the vertex's material row if textured (kernels/texture.py
        # resolve); None in scenes without textures (kernels then compile no texture code)
        "vc_b",
        "vm_d",  # (n,) dVC's coefficient of vm_w and dVM's of vc_w (mis.pixel_vc, per-pixel merge
        # factors); None in uniform renders (kernels then compile without them: mis.vc_of)
        "mis",  # FullMis (below): the non-recursive MIS's densities; empty with the
        # recursive weights
    ],
    defaults=(None, None, None),
)


def _rows(n, textured):
    return np.empty((n, MATERIAL_WIDTH)) if textured else None


def path_state(n, textured=False, pixel=False):
    """State for n sub-paths (plen 1, spec True; the rest is written before it is read); textured:
    the scene has textured materials (room for each vertex's resolved material row); pixel: the
    render has per-pixel merge factors (room for the affine coefficients vc_b, vm_d)."""
    f3, f1 = (lambda: np.empty((n, 3))), (lambda: np.empty(n))

    def flags():
        return np.zeros(n, np.bool_)

    return PathState(
        o=f3(),
        d=f3(),
        thr=f3(),
        vcm=f1(),
        vc=f1(),
        vm=f1(),
        plen=np.ones(n, np.int32),
        alive=flags(),
        spec=np.ones(n, np.bool_),
        finite=flags(),
        t=f1(),
        prim=np.empty(n, np.int32),
        u=f1(),
        v=f1(),
        pos=f3(),
        n=f3(),
        mat=np.zeros(n, np.int32),
        nonspec=flags(),
        uv=np.empty((n, 2)),
        ns=f3(),
        row=_rows(n, textured),
        vc_b=f1() if pixel else None,
        vm_d=f1() if pixel else None,
    )


LightVertices = namedtuple(
    "LightVertices",
    [
        "pos",
        "n",
        "wi",  # (m, 3) position, shading-side normal, unit direction back along the light path
        "mat",
        "plen",  # (m,) int32 material; segments from the light (a vertex at plen has s = plen + 1)
        "thr",  # (m, 3) light sub-path throughput at the vertex
        "vcm",
        "vc",
        "vm",  # (m,) the MIS quantities after the hit (tech. rep. (34)-(36))
        "path",  # (m,) int64 the light path it belongs to
        "start",  # (n_light + 1,) int64 rows of path p: start[p] .. start[p + 1] - 1
        # (after sorting)
        "uv",
        "ns",  # (m, 2), (m, 3) texture coordinates, unit shading normal (PathState's)
        "row",  # (m, MATERIAL_WIDTH) resolved material row if textured; None without textures
        "vc_b",
        "vm_d",  # (m,) the affine coefficients of dVC and dVM (PathState, mis.pixel_vc);
        # None if uniform
        "pdfs",  # SubPathPdfs of the light paths (per path, not per vertex: grow and sort leave it
        # alone); empty with the recursive weights
    ],
    defaults=(None, None, None),
)


def light_vertices(m, n_light, textured=False, pixel=False):
    """Room for m light vertices of n_light paths (start all zero); pixel: with vc_b, vm_d
    (path_state)."""
    return LightVertices(
        pos=np.empty((m, 3)),
        n=np.empty((m, 3)),
        wi=np.empty((m, 3)),
        mat=np.empty(m, np.int32),
        plen=np.empty(m, np.int32),
        thr=np.empty((m, 3)),
        vcm=np.empty(m),
        vc=np.empty(m),
        vm=np.empty(m),
        path=np.empty(m, np.int64),
        start=np.zeros(n_light + 1, np.int64),
        uv=np.empty((m, 2)),
        ns=np.empty((m, 3)),
        row=_rows(m, textured),
        vc_b=np.empty(m) if pixel else None,
        vm_d=np.empty(m) if pixel else None,
    )


def grow(lv, count, need):
    """lv with room for `need` vertices (capacity doubles; the first `count` rows are kept)."""
    if need <= len(lv.path):
        return lv
    bigger = light_vertices(
        max(need, 2 * len(lv.path)), len(lv.start) - 1, lv.row is not None, lv.vc_b is not None
    )
    for name in LightVertices._fields:
        if name not in ("start", "pdfs") and getattr(lv, name) is not None:  # the per-vertex fields
            getattr(bigger, name)[:count] = getattr(lv, name)[:count]
    return bigger


@stage
def store_vertices(lo, hi, queue, slots, paths, out):
    """Store the vertex just hit by each sub-path queue[k] of state paths that can connect and merge
    (paths.nonspec) in row slots[k] of out."""
    for k in range(lo, hi):
        i, j = queue[k], slots[k]
        if not paths.nonspec[i]:
            continue
        for c in range(3):
            out.pos[j, c] = paths.pos[i, c]
            out.n[j, c] = paths.n[i, c]
            out.wi[j, c] = -paths.d[i, c]
            out.thr[j, c] = paths.thr[i, c]
        out.mat[j], out.plen[j], out.vcm[j], out.vc[j], out.vm[j] = (
            paths.mat[i],
            paths.plen[i],
            paths.vcm[i],
            paths.vc[i],
            paths.vm[i],
        )
        out.path[j] = i
        if_present(out.vc_b, _copy_affine, (paths, i, out, j), None)
        _copy_shading(paths, i, out, j)


@nb.njit(cache=True)
def _path_order(path, n_light, start):
    """Stable counting sort of vertices by path (bounce order kept within a path); fills start."""
    for j in range(path.shape[0]):
        start[path[j] + 1] += 1
    for p in range(n_light):
        start[p + 1] += start[p]
    fill = start[:-1].copy()
    order = np.empty(path.shape[0], np.int64)
    for j in range(path.shape[0]):
        order[fill[path[j]]] = j
        fill[path[j]] += 1
    return order


@stage
def _gather_vertices(lo, hi, order, src, dst):
    """Row j of dst is row order[j] of src."""
    for j in range(lo, hi):
        q = order[j]
        for c in range(3):
            dst.pos[j, c] = src.pos[q, c]
            dst.n[j, c] = src.n[q, c]
            dst.wi[j, c] = src.wi[q, c]
            dst.thr[j, c] = src.thr[q, c]
        dst.mat[j], dst.plen[j], dst.path[j] = src.mat[q], src.plen[q], src.path[q]
        dst.vcm[j], dst.vc[j], dst.vm[j] = src.vcm[q], src.vc[q], src.vm[q]
        if_present(dst.vc_b, _copy_affine, (src, q, dst, j), None)
        _copy_shading(src, q, dst, j)


@nb.njit(cache=True, inline="always")
def _copy_affine(src, i, dst, j):
    """The affine coefficients of vertex i of src into row j of dst (per-pixel merge factors
    only)."""
    dst.vc_b[j], dst.vm_d[j] = src.vc_b[i], src.vm_d[i]


@nb.njit(cache=True, inline="always")
def _copy_shading(src, i, dst, j):
    """uv, ns and (textured scenes) the material row of vertex i of src into row j of dst."""
    dst.uv[j, 0], dst.uv[j, 1] = src.uv[i, 0], src.uv[i, 1]
    for c in range(3):
        dst.ns[j, c] = src.ns[i, c]
    if_present(dst.row, _copy_row, (src, i, dst, j), None)


@nb.njit(cache=True, inline="always")
def _copy_row(src, i, dst, j):
    for c in range(dst.row.shape[1]):
        dst.row[j, c] = src.row[i, c]


def first_rows(stored, count):
    """The first `count` vertices of `stored` as they were appended (views, not copies), `start`
    left unfilled: for merging, which never asks for a path's vertices."""
    return LightVertices(
        *[
            v if v is None or name in ("start", "pdfs") else v[:count]
            for name, v in zip(LightVertices._fields, stored)
        ]
    )


def sort_by_path(stored, count):
    """The first `count` vertices of `stored`, sorted by path in linear time, with `start`
    filled."""
    lv = light_vertices(
        count, len(stored.start) - 1, stored.row is not None, stored.vc_b is not None
    )
    order = _path_order(stored.path[:count], len(stored.start) - 1, lv.start)
    parallel_for(_gather_vertices, count, order, stored, lv)
    return lv


def record_width(lv):
    """The merge record's width for light vertices lv: R_VM_D only with per-pixel merge factors
    (lv.vc_b), R_PATH only with the non-recursive MIS (lv.pdfs), neither in an ordinary render."""
    if lv.vc_b is not None:
        return R_VM_D + 1
    return R_PATH + 1 if lv.pdfs is not None else R_PATH


@stage
def merge_records(lo, hi, scene, light_vertices, slot, out):
    """Light vertex j's merge record (layout.R_*) into row slot[j] of out (the merge grid's
    bucket order: mergegrid.build_grid_with)."""
    for j in range(lo, hi):
        q = slot[j]
        for c in range(3):
            out[q, R_WI + c] = light_vertices.wi[j, c]
            out[q, R_THR + c] = light_vertices.thr[j, c]
        out[q, R_VCM], out[q, R_VM], out[q, R_PLEN] = (
            light_vertices.vcm[j],
            light_vertices.vm[j],
            light_vertices.plen[j],
        )
        if_present(light_vertices.pdfs, _record_path, (light_vertices, j, out, q), None)
        if_present(light_vertices.vm_d, _record_vm_d, (light_vertices, j, out, q), None)
        mt, mi = material_of(
            scene.mats, scene.mat_tex, light_vertices.row, j, light_vertices.mat[j]
        )
        out[q, R_CONT] = bsdf.continuation(
            mt,
            mi,
            (light_vertices.n[j, 0], light_vertices.n[j, 1], light_vertices.n[j, 2]),
            (light_vertices.wi[j, 0], light_vertices.wi[j, 1], light_vertices.wi[j, 2]),
            scene.mitsuba_rows,
        )


@nb.njit(cache=True, inline="always")
def _record_path(light_vertices, j, out, q):
    out[q, R_PATH] = light_vertices.path[j]


@nb.njit(cache=True, inline="always")
def _record_vm_d(light_vertices, j, out, q):
    out[q, R_VM_D] = light_vertices.vm_d[j]


# Per queue row of a light pass bounce: the light-tracing contribution (t = 1) it makes, if any.
CameraSplats = namedtuple(
    "CameraSplats",
    [
        "c",
        "cu",  # (m, 3) weighted and unweighted contribution
        "pix",  # (m,) int64 pixel, -1: none (off the film, zero, or occluded)
        "layer",  # (m,) int64 per-technique layer row, -1: none
        "xy",  # (m, 2) raster position (a film with a filter spreads it: lightpass.splat_filtered)
    ],
)


def camera_splats(m):
    return CameraSplats(
        c=np.empty((m, 3)),
        cu=np.empty((m, 3)),
        pix=np.empty(m, np.int64),
        layer=np.empty(m, np.int64),
        xy=np.empty((m, 2)),
    )


FilmArrays = namedtuple(
    "FilmArrays",
    [
        "sum",  # (n_pixels, 3) sums of every contribution
        "layers",  # (n_layers, 2, n_pixels, 3) per-technique sums: [:, 0] weighted,
        # [:, 1] unweighted
        "filter",  # film.FilmFilter, the film's reconstruction filter; None: the box
    ],
    defaults=(None,),
)


# Per pixel of the film: what the MIS weights and merging read for that pixel's paths (mis.py,
# "per-pixel merge factors"). Uniform (every pixel the iteration's Params) unless a render sets
# SPPM radii or variance-aware factors.
PixelMis = namedtuple(
    "PixelMis",
    [
        "vm_w",
        "vc_w",  # (n_pixels,) pixel p's Mis(eta_p) f_merge (0 without merging) and
        # Mis(1 / eta_p) / f_merge
        "vm_norm",  # (n_pixels,) 1 / (pi r_p^2 N_light), the merging estimator's normalisation
        "radius2",  # (n_pixels,) r_p^2, the merge radius of pixel p's camera vertices
        "lt",  # (n_pixels,) the factor on light tracing (t = 1) of paths through pixel p
        "found",  # (n_pixels,) out: light vertices within r_p of the pixel's first
        # merging vertex (SPPM)
    ],
)


def pixel_mis(prm, n_pixels):
    """Every pixel the iteration's own constants: the weights are then bit for bit the uniform
    ones."""
    full = lambda v: np.full(n_pixels, float(v))  # noqa: E731
    return PixelMis(
        vm_w=full(prm.vm_w),
        vc_w=full(prm.vc_w),
        vm_norm=full(prm.vm_norm),
        radius2=full(prm.radius * prm.radius),
        lt=full(1.0),
        found=np.zeros(n_pixels),
    )


# The non-recursive MIS (mis_full.py, Params.mis_mode > 0) needs every sub-path's densities in the
# convention of tests/oracle.py, vertex by vertex. Row i is light path i or camera path (pixel) i;
# column v is the sub-path's vertex v (light: x_v, v = 0 on the light; camera: depth v, v = 1 the
# primary hit). Empty (0 rows) when the recursive weights are used.
SubPathPdfs = namedtuple(
    "SubPathPdfs",
    [
        "fwd",  # (n, L + 2) density with which the sub-path makes vertex v (area; solid angle where
        # the oracle says)
        "rev",  # (n, L + 2) density with which the other side would make vertex v from v + 1
        # (given v + 2)
        "g",  # (n, L + 2) |cos at v - 1| / distance^2 of segment (v - 1, v): a reverse pdf at v ->
        # area at v - 1
        "spec",  # (n, L + 2) bool the scattering at vertex v was specular
        "pend",  # (n,) pdf (solid angle, with roulette) of the direction just sampled; at v = 0
        # see lightpass
        "cos_out",  # (n,) |cos| of that direction at the vertex it leaves
        "dist1",  # (n,) camera paths: distance of the primary hit (correlation-aware MIS's disc)
    ],
)


def sub_path_pdfs(n, max_len):
    """SubPathPdfs for n sub-paths of up to max_len segments."""
    w = max_len + 2
    return SubPathPdfs(
        fwd=np.zeros((n, w)),
        rev=np.zeros((n, w)),
        g=np.zeros((n, w)),
        spec=np.zeros((n, w), np.bool_),
        pend=np.zeros(n),
        cos_out=np.zeros(n),
        dist1=np.zeros(n),
    )


# Everything a pass's kernels read for the non-recursive MIS, as one PathState field: its own
# sub-paths' densities, the light sub-paths' (the camera pass; empty in the light pass), per-path
# scratch, and a user's MIS heuristic (a mis_full.HEURISTIC cfunc; None: params.mis_mode's weights,
# and the kernels compile no call of one).
FullMis = namedtuple("FullMis", ["own", "light", "scratch", "heuristic"])


def full_mis(n, max_len, light=None, heuristic=None):
    """FullMis for n sub-paths of up to max_len segments; light: the light pass's SubPathPdfs."""
    return FullMis(
        own=sub_path_pdfs(n, max_len),
        light=light if light is not None else sub_path_pdfs(0, 0),
        scratch=mis_scratch(n, max_len),
        heuristic=heuristic,
    )


# the fields' defaults: None, uniform merge factors and the recursive weights; kernels then compile
# without the per-pixel and the non-recursive code (common.if_present decides by type)
PathState.__new__.__defaults__ = (None, None, None)
LightVertices.__new__.__defaults__ = (None, None, None)
