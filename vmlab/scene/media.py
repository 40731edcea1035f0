"""Participating media in the scene model: [media.NAME] tables, the shapes that bound them
(`interior` / `exterior`), the camera's medium, and the arrays kernels/media.py reads.

    [media.fog]
    type = "homogeneous"            # or "heterogeneous"
    sigma_t = 0.5                   # or [r, g, b]; 1/scene units (default 1)
    albedo = [0.9, 0.9, 0.9]        # single-scattering albedo (default 0.75)
    scale = 1.0                     # factor on sigma_t (default 1)
    phase = { type = "hg", g = 0.3 }  # or "isotropic" (the default); hg's g defaults to 0.8

Mitsuba 3's homogeneous and heterogeneous media, with its parameter names and defaults
(src/media/homogeneous.cpp, heterogeneous.cpp); a homogeneous medium may give sigma_a and sigma_s
instead of sigma_t and albedo. A heterogeneous medium's sigma_t, and either kind's albedo, may be
a grid volume `{ type = "gridvolume", file = "smoke.vol", to_world, filter_type, use_grid_bbox }`
(Mitsuba's gridvolume: the .vol file's voxels fill the unit cube, which to_world places;
docs/media.md).
A shape with `interior` or `exterior` and no material is a null interface: the medium's boundary,
invisible (Mitsuba's `null` BSDF). docs/scene-format.md is the reference.

A scene without [media] has Scene.media None, so nothing is built and kernels compile nothing.
"""

from collections import namedtuple

import numpy as np

from ..layout import (
    FILTER_NEAREST,
    FILTER_TRILINEAR,
    G_BOX,
    G_CHANNELS,
    G_FILTER,
    G_MAX,
    G_OFFSET,
    G_RES,
    G_TO_LOCAL,
    GRID_WIDTH,
    MED_ALBEDO,
    MED_ALBEDO_GRID,
    MED_BOX,
    MED_G,
    MED_HETEROGENEOUS,
    MED_HOMOGENEOUS,
    MED_MAJORANT,
    MED_PHASE,
    MED_SAMPLE_EMITTERS,
    MED_SCALE,
    MED_SIGMA_GRID,
    MED_SIGMA_T,
    MED_TYPE,
    MEDIUM_WIDTH,
    PHASE_HG,
    PHASE_ISOTROPIC,
)
from .mitsuba_vol import read_vol
from .transform import parse_transform

MediaArrays = namedtuple(
    "MediaArrays",
    [
        "media",  # (K, MEDIUM_WIDTH) float64 one row per medium (kernels/media.py's MED_*)
        "grid_head",  # (G, GRID_WIDTH) float64 one row per grid volume (G_*)
        "grid_data",  # (D,) float64 every grid's values (x fastest, channels interleaved)
        "tri_interior",  # (T,) int32 medium row inside each triangle's shape (the side its
        # normal points away from), -1 none
        "tri_exterior",  # (T,) int32 medium row outside, -1 none
        "sph_interior",  # (S,) int32
        "sph_exterior",  # (S,) int32
        "camera_medium",  # (1,) int32 the medium the camera sits in, -1 none
        "null_material",  # (1,) int32 the material row of null interfaces, -1 none
    ],
)

MEDIUM_TYPES = ("homogeneous", "heterogeneous")
PHASE_TYPES = ("isotropic", "hg")
MEDIUM_KEYS = {
    "homogeneous": {"sigma_t", "albedo", "sigma_a", "sigma_s", "scale", "phase", "sample_emitters"},
    "heterogeneous": {"sigma_t", "albedo", "scale", "phase", "sample_emitters"},
}
GRID_KEYS = {"file", "to_world", "filter_type", "wrap_mode", "use_grid_bbox"}
FILTER_TYPES = ("trilinear", "nearest")
WRAP_MODES = ("clamp",)
MEDIUM_SHAPE_KEYS = ("interior", "exterior")
NULL_MATERIAL = "(null interface)"  # the material row of shapes that only bound a medium
HG_DEFAULT_G = 0.8  # Mitsuba 3's hg default
UNIT_BOX = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])


class _Grids:
    """The grid table being built: each grid volume one head row, its values appended."""

    def __init__(self):
        self.heads, self.data, self.size = [], [], 0

    def add(self, values, to_local, filter_type):
        """values (z, y, x, channels) float; to_local the 4x4 map world -> unit cube."""
        values = np.asarray(values, np.float64)
        row = np.zeros(GRID_WIDTH)
        row[G_RES : G_RES + 3] = values.shape[2], values.shape[1], values.shape[0]
        row[G_CHANNELS], row[G_OFFSET] = values.shape[3], self.size
        row[G_FILTER] = FILTER_NEAREST if filter_type == "nearest" else FILTER_TRILINEAR
        row[G_MAX] = values.max()
        row[G_TO_LOCAL : G_TO_LOCAL + 12] = to_local[:3].reshape(12)
        row[G_BOX : G_BOX + 6] = world_box(np.linalg.inv(to_local))
        self.heads.append(row)
        self.data.append(values.reshape(-1))
        self.size += values.size
        return len(self.heads) - 1

    def arrays(self):
        return (
            np.array(self.heads, np.float64).reshape(-1, GRID_WIDTH),
            np.concatenate(self.data) if self.data else np.zeros(0),
        )


def world_box(to_world):
    """The axis-aligned world box of the unit cube mapped by to_world (Mitsuba's
    Volume::update_bbox)."""
    corners = np.array([[x, y, z, 1.0] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
    p = corners @ np.asarray(to_world, np.float64).T
    return np.concatenate([p[:, :3].min(axis=0), p[:, :3].max(axis=0)])


def parse_media(c, doc, file):
    """(names, rows, grid_head, grid_data) of the [media.NAME] tables; None where there are
    none."""
    tables = doc.get("media")
    if tables is None:
        return None
    if not isinstance(tables, dict) or not tables:
        c.fail("media", "expected tables [media.NAME]")
    grids, names, rows = _Grids(), [], []
    for name, m in tables.items():
        rows.append(_medium(c, m, f"media.{name}", file, grids))
        names.append(name)
    head, data = grids.arrays()
    return names, np.array(rows).reshape(-1, MEDIUM_WIDTH), head, data


def _medium(c, m, key, file, grids):
    t = c.choice(m, key, MEDIUM_TYPES)
    c.check_keys(m, MEDIUM_KEYS[t], key)
    row = np.zeros(MEDIUM_WIDTH)
    row[MED_TYPE] = MED_HOMOGENEOUS if t == "homogeneous" else MED_HETEROGENEOUS
    scale = c.number(m.get("scale", 1.0), f"{key}.scale", lo=0)
    row[MED_SCALE] = scale
    if "sigma_a" in m or "sigma_s" in m:
        for k in ("sigma_t", "albedo"):
            if k in m:
                c.fail(f"{key}.{k}", "give either sigma_t and albedo or sigma_a and sigma_s")
        a = c.vec3(m.get("sigma_a", 0.0), f"{key}.sigma_a", nonneg=True)
        s = c.vec3(m.get("sigma_s", 0.0), f"{key}.sigma_s", nonneg=True)
        sigma_t = a + s
        albedo = np.divide(s, sigma_t, out=np.zeros(3), where=sigma_t > 0).tolist()
        sigma_t = sigma_t.tolist()
    else:
        sigma_t = m.get("sigma_t", 1.0)
        albedo = m.get("albedo", 0.75)
    if isinstance(albedo, dict):
        row[MED_ALBEDO_GRID] = _grid(c, albedo, f"{key}.albedo", file, grids, hi=1.0)
    else:
        row[MED_ALBEDO_GRID] = -1
        row[MED_ALBEDO : MED_ALBEDO + 3] = _colour(c, albedo, f"{key}.albedo", hi=1.0)
    row[MED_SIGMA_GRID] = -1
    if t == "homogeneous":
        if isinstance(sigma_t, dict):
            c.fail(
                f"{key}.sigma_t",
                'a homogeneous medium has a constant sigma_t; a grid needs type = "heterogeneous"',
            )
        row[MED_SIGMA_T : MED_SIGMA_T + 3] = scale * _colour(c, sigma_t, f"{key}.sigma_t")
        row[MED_MAJORANT] = row[MED_SIGMA_T : MED_SIGMA_T + 3].max()
        row[MED_BOX : MED_BOX + 3], row[MED_BOX + 3 : MED_BOX + 6] = -np.inf, np.inf
    else:
        if isinstance(sigma_t, dict):
            g = _grid(c, sigma_t, f"{key}.sigma_t", file, grids)
        else:  # Mitsuba's constvolume: the value on the unit cube, its bounding box
            g = grids.add(_colour(c, sigma_t, f"{key}.sigma_t").reshape(1, 1, 1, 3), np.eye(4), "")
        row[MED_SIGMA_GRID] = g
        row[MED_MAJORANT] = scale * grids.heads[g][G_MAX]
        row[MED_BOX : MED_BOX + 6] = grids.heads[g][G_BOX : G_BOX + 6]
    row[MED_PHASE], row[MED_G] = _phase(c, m.get("phase", "isotropic"), f"{key}.phase")
    row[MED_SAMPLE_EMITTERS] = c.boolean(m.get("sample_emitters", True), f"{key}.sample_emitters")
    return row


def _colour(c, v, key, hi=None):
    out = c.vec3(v, key, nonneg=True)
    if hi is not None and np.any(out > hi):
        c.fail(key, f"must be in [0, {hi:g}], got {v!r}")
    return out


def _phase(c, v, key):
    """(kind, g) of `phase`: a type name or a table { type, g }."""
    if isinstance(v, str):
        v = {"type": v}
    c.table(v, key, ["type", "g"])
    t = c.string(v.get("type"), f"{key}.type", PHASE_TYPES, "phase function")
    if t == "isotropic":
        c.check_keys(v, set(), key)
        return PHASE_ISOTROPIC, 0.0
    g = c.number(v.get("g", HG_DEFAULT_G), f"{key}.g", -1.0, 1.0, lo_open=True, hi_open=True)
    return PHASE_HG, g


def _grid(c, v, key, file, grids, hi=None):
    """The grid row of a { type = "gridvolume", file, ... } table (Mitsuba's gridvolume)."""
    c.table(v, key, ["type", *sorted(GRID_KEYS)], required=("type", "file"))
    c.string(v["type"], f"{key}.type", ("gridvolume",), "volume type")
    path = c.path(v["file"], f"{key}.file", file, "grid volume")
    values, bbox = read_vol(path)
    if values.shape[3] not in (1, 3):
        c.fail(f"{key}.file", f"{path}: {values.shape[3]} channels; allowed: 1, 3")
    if not np.all(np.isfinite(values)) or values.min() < 0 or (hi and values.max() > hi):
        bound = f"[0, {hi:g}]" if hi else ">= 0"
        c.fail(f"{key}.file", f"{path}: the grid's values must be finite and {bound}")
    filter_type = c.string(v.get("filter_type", "trilinear"), f"{key}.filter_type", FILTER_TYPES)
    c.string(v.get("wrap_mode", "clamp"), f"{key}.wrap_mode", WRAP_MODES)
    to_world = parse_transform(c, v["to_world"], f"{key}.to_world") if "to_world" in v else None
    to_world = np.eye(4) if to_world is None else np.asarray(to_world, np.float64)
    if abs(np.linalg.det(to_world[:3, :3])) < 1e-300:
        c.fail(f"{key}.to_world", "must be invertible")
    to_local = np.linalg.inv(to_world)
    if c.boolean(v.get("use_grid_bbox", False), f"{key}.use_grid_bbox"):
        ext = bbox[3:] - bbox[:3]
        if np.any(ext <= 0):
            c.fail(f"{key}.use_grid_bbox", f"{path}: the file's bounding box is empty: {bbox}")
        # Mitsuba's VolumeGrid::bbox_transform, applied after to_world's inverse
        fit = np.diag([*(1.0 / ext), 1.0])
        fit[:3, 3] = -bbox[:3] / ext
        to_local = fit @ to_local
    return grids.add(values, to_local, filter_type)


def shape_media(c, doc, names):
    """(shapes, bindings, null): the [[shapes]] with `interior` / `exterior` taken out (a null
    interface, one without a material, given NULL_MATERIAL), each shape's (interior, exterior)
    medium rows (-1 none), and whether any is a null interface. names: the media's (None: no
    [media])."""
    shapes = doc.get("shapes", [])
    if not isinstance(shapes, list):
        return shapes, [], False
    index = {n: i for i, n in enumerate(names or ())}
    out, bindings, null = [], [], False
    for i, s in enumerate(shapes):
        if not isinstance(s, dict) or not any(k in s for k in MEDIUM_SHAPE_KEYS):
            out.append(s)
            bindings.append((-1, -1))
            continue
        pair = []
        for k in MEDIUM_SHAPE_KEYS:
            v = s.get(k)
            if v is not None and v not in index:
                defined = ", ".join(index) or "none ([media.NAME] tables)"
                c.fail(f"shapes[{i}].{k}", f"unknown medium {v!r}; defined: {defined}")
            pair.append(index[v] if v is not None else -1)
        s = {k: v for k, v in s.items() if k not in MEDIUM_SHAPE_KEYS}
        if "material" not in s and "materials" not in s:
            s["material"] = NULL_MATERIAL
            null = True
        out.append(s)
        bindings.append(tuple(pair))
    return out, bindings, null


def camera_medium(c, camera, names):
    v = camera.get("medium") if isinstance(camera, dict) else None
    if v is None:
        return -1
    if v not in (names or ()):
        defined = ", ".join(names or ()) or "none ([media.NAME] tables)"
        c.fail("camera.medium", f"unknown medium {v!r}; defined: {defined}")
    return list(names).index(v)


def media_arrays(parsed, shapes, bindings, tri_counts, cam, null_row):
    """The MediaArrays of a scene: parsed = parse_media's, shapes the [[shapes]] (in order),
    bindings shape_media's, tri_counts each shape's number of triangles."""
    _, rows, head, data = parsed
    tri_in, tri_out, sph_in, sph_out = [], [], [], []
    for s, (inside, outside), n in zip(shapes, bindings, tri_counts):
        if isinstance(s, dict) and s.get("type") == "sphere":
            sph_in.append(inside)
            sph_out.append(outside)
        else:
            tri_in += [inside] * n
            tri_out += [outside] * n
    i32 = np.int32
    return MediaArrays(
        media=rows,
        grid_head=head,
        grid_data=data,
        tri_interior=np.array(tri_in, i32),
        tri_exterior=np.array(tri_out, i32),
        sph_interior=np.array(sph_in, i32),
        sph_exterior=np.array(sph_out, i32),
        camera_medium=np.array([cam], i32),
        null_material=np.array([null_row], i32),
    )
