"""The scene as flat arrays: what every kernel sees.

Kernels receive a `SceneArrays` named tuple of numpy arrays (numba types it as
a tuple, so it can be cached); they never see a Python object. The columns of its tables
(materials, lights, textures) are vmlab/layout.py's.
"""

import math
from collections import namedtuple

import numpy as np

from ..kernels import envmap
from ..layout import (
    L_AREA,
    L_AREA_COL,
    L_BACKGROUND,
    L_CENTRE,
    L_DIR,
    L_DIRECTIONAL,
    L_E,
    L_E1,
    L_E2,
    L_ENVMAP,
    L_N,
    L_P0,
    L_POINT,
    L_POS,
    L_RADIUS,
    L_ROT,
    L_SPHERE,
    L_SPOT,
    L_SPOT_AXIS,
    L_SPOT_COS_BEAM,
    L_SPOT_COS_CUTOFF,
    L_SPOT_CUTOFF,
    L_SPOT_INV_RAMP,
    L_TYPE,
    LIGHT_TYPE_NAMES,
    LIGHT_WIDTH,
    M_AU,
    M_AV,
    M_TYPE,
    MATERIAL_WIDTH,
    N_SLOTS,
    S_AU,
    S_AV,
    T_ROUGHCONDUCTOR,
    T_ROUGHDIELECTRIC,
    T_SMALLVCM,
    TEX_HEAD,
)

SceneArrays = namedtuple(
    "SceneArrays",
    [
        "tri_v",  # (T, 3, 3) float64 triangle corners
        "tri_mat",  # (T,) int32 material row
        "tri_light",  # (T,) int32 light row, -1 if the triangle does not emit
        "sph",  # (S, 4) float64 centre xyz, radius
        "sph_mat",  # (S,) int32
        "mats",  # (M, MATERIAL_WIDTH) float64
        "lights",  # (L, LIGHT_WIDTH) float64
        "light_pmf",  # (L,) float64 selection probability (proportional to power)
        "light_cdf",  # (L,) float64
        "bounds",  # (4,) float64 bounding-sphere centre xyz, radius
        "background",  # (1,) int32 light row of the background light (constant or envmap),
        # -1 if none
        "sph_light",  # (S,) int32 light row of each sphere, -1 if it does not emit; empty if no
        # sphere emits
        "env_rgb",  # (H, W + 1, 3) float64 envmap texels, column W repeating column 0
        # (kernels/envmap.py)
        "env_cdf",  # (C,) float64 cdf over the envmap's (H - 1) W bilinear cells
        "env_pdf",  # (C,) float64 solid-angle density of each cell
        # --- textures, UVs and shading normals (docs/scene-format.md; kernels/texture.py) ------
        "tri_uv",  # (T, 3, 2) float64 texture coordinates at the corners; (0, 3, 2): uv =
        # barycentrics
        "tri_ns",  # (T, 3, 3) float64 unit shading normals at the corners; (0, 3, 3): flat shading
        "tex_head",  # (K, TEX_HEAD) float64 one row per texture (layout.py's H_* columns)
        "tex_data",  # (D,) float64 every texture's texels (rgb, row-major from the image's top row)
        "mat_tex",  # (M, N_SLOTS + 1) int32 texture of each textured parameter slot (S_*), -1 none;
        # column N_SLOTS: 1 if any is; (0, N_SLOTS + 1) when no material is textured
        "mitsuba_rows",  # (K,) int64 the material rows of Mitsuba's models (M_TYPE not
        # T_SMALLVCM); None when there are none, so that kernels compile none of them
        # (kernels/bsdf.py)
        "sph_rot",  # (S, 3, 3) float64 each sphere's rotation (its to_world's): its uv is that of
        # the direction turned back (Mitsuba's sphere); (0, 3, 3) when no sphere is turned
    ],
)


def mitsuba_rows(mats):
    """SceneArrays.mitsuba_rows of a material table: the rows whose M_TYPE is one of Mitsuba's
    models, or None."""
    rows = np.flatnonzero(
        np.asarray(mats, np.float64).reshape(-1, MATERIAL_WIDTH)[:, M_TYPE] != T_SMALLVCM
    )
    return rows.astype(np.int64) if len(rows) else None


def _texture_arrays(textures, mats):
    """tex_head, tex_data and mat_tex; an anisotropic material (alpha_u != alpha_v, or a textured
    alpha) is marked resolved per vertex (mat_tex's last column) so that its row carries the hit's
    tangent (layout.M_DPDU; Mitsuba's frame along dp/du), also in a scene without textures."""
    if textures is None:
        head, data = np.zeros((0, TEX_HEAD)), np.zeros(0)
        mat_tex = np.zeros((0, N_SLOTS + 1), np.int32)
    else:
        head, data, mat_tex = textures
        mat_tex = np.asarray(mat_tex, np.int32).reshape(-1, N_SLOTS + 1)
    rough = np.isin(mats[:, M_TYPE], (T_ROUGHCONDUCTOR, T_ROUGHDIELECTRIC))
    aniso = rough & (mats[:, M_AU] != mats[:, M_AV])
    if len(mat_tex):
        aniso |= rough & ((mat_tex[:, S_AU] >= 0) | (mat_tex[:, S_AV] >= 0))
    if aniso.any():
        if not len(mat_tex):
            mat_tex = np.full((len(mats), N_SLOTS + 1), -1, np.int32)
            mat_tex[:, N_SLOTS] = 0
        mat_tex = mat_tex.copy()
        mat_tex[aniso, N_SLOTS] = 1
    return dict(
        tex_head=np.asarray(head, np.float64).reshape(-1, TEX_HEAD),
        tex_data=np.asarray(data, np.float64),
        mat_tex=mat_tex,
    )


def spot_row(light):
    """The light row of a spot (emitters.py's dict: position, axis, intensity, cutoff and beam
    width in degrees)."""
    row = np.zeros(LIGHT_WIDTH)
    cut, beam = math.radians(light["cutoff_angle"]), math.radians(light["beam_width"])
    axis = np.asarray(light["axis"], np.float64)
    row[L_TYPE], row[L_E : L_E + 3], row[L_POS : L_POS + 3] = (
        L_SPOT,
        light["intensity"],
        light["position"],
    )
    row[L_SPOT_AXIS : L_SPOT_AXIS + 3] = axis / np.linalg.norm(axis)
    row[L_SPOT_COS_CUTOFF], row[L_SPOT_COS_BEAM] = math.cos(cut), math.cos(beam)
    row[L_SPOT_CUTOFF] = cut
    row[L_SPOT_INV_RAMP] = 1.0 / (cut - beam) if cut > beam else 0.0
    return row


def spot_solid_angle(row):
    """Integral of Mitsuba's spot falloff over the sphere: 2 pi (1 - cos b) + the linear ramp from
    b to c."""
    c, b = row[L_SPOT_CUTOFF], math.acos(min(1.0, row[L_SPOT_COS_BEAM]))
    total = 2 * math.pi * (1 - math.cos(b))
    if c > b:  # integral of (c - t) / (c - b) sin t dt from b to c, in closed form
        total += 2 * math.pi * ((c - b) * math.cos(b) - (math.sin(c) - math.sin(b))) / (c - b)
    return total


def luminance(rgb):
    rgb = np.asarray(rgb, dtype=np.float64)
    return 0.212671 * rgb[0] + 0.715160 * rgb[1] + 0.072169 * rgb[2]


class Scene:
    """A loaded scene: geometry, materials, lights and camera, plus the arrays kernels use."""

    def __init__(
        self,
        name,
        source,
        camera,
        material_names,
        mats,
        tri_v,
        tri_mat,
        tri_emission,
        sph,
        sph_mat,
        point_lights,
        directional_lights,
        background,
        sph_emission=None,
        lights=(),
        tri_uv=None,
        tri_ns=None,
        textures=None,
        rfilter=None,
        sph_rot=None,
        media=None,
        medium_names=None,
    ):
        """background: a constant radiance (rgb) or None; sph_emission: per sphere rgb or None;
        lights: further [[lights]] as dicts (emitters.py): spot and envmap. tri_uv (T, 3, 2), tri_ns
        (T, 3, 3): per-corner texture coordinates and shading normals, or None (barycentrics, flat);
        textures: (tex_head, tex_data, mat_tex) of kernels/texture.py, or None; rfilter: the film's
        reconstruction filter (film.ReconstructionFilter; None: the box, one pixel); sph_rot
        (S, 3, 3): each sphere's rotation, or None (none is turned); media: the scene's
        participating media (scene/media.py's MediaArrays), None without any, and medium_names
        their names in row order."""
        self.name = name
        self.rfilter = rfilter
        self.media = media
        self.medium_names = list(medium_names or ())
        self.source = source  # the file it was loaded from (or None)
        # dict: position, forward, up, fov (degrees, horizontal), and where given right, fov_axis,
        # aperture_radius, focus_distance, near_clip, far_clip (kernels/camera.py camera_array)
        self.camera = camera
        self.material_names = list(material_names)
        tri_v = np.asarray(tri_v, np.float64).reshape(-1, 3, 3)
        sph = np.asarray(sph, np.float64).reshape(-1, 4)
        self.bounds = self._bounding_sphere(
            tri_v,
            sph,
            [p for p, _ in point_lights] + [s["position"] for s in lights if s["type"] == "spot"],
        )

        rows, tri_light = [], np.full(len(tri_v), -1, np.int32)
        for i, e in enumerate(tri_emission):
            if e is None:
                continue
            p0, p1, p2 = tri_v[i]
            e1, e2 = p1 - p0, p2 - p0
            c = np.cross(e1, e2)
            area = 0.5 * np.linalg.norm(c)
            if area <= 0:
                continue
            row = np.zeros(LIGHT_WIDTH)
            row[L_TYPE] = L_AREA
            row[L_E : L_E + 3], row[L_P0 : L_P0 + 3] = e, p0
            row[L_E1 : L_E1 + 3], row[L_E2 : L_E2 + 3] = e1, e2
            row[L_N : L_N + 3], row[L_AREA_COL] = c / np.linalg.norm(c), area
            tri_light[i] = len(rows)
            rows.append(row)
        sph_light = np.full(len(sph), -1, np.int32)
        for k, e in enumerate(sph_emission or ()):
            if e is None:
                continue
            row = np.zeros(LIGHT_WIDTH)
            row[L_TYPE], row[L_E : L_E + 3], row[L_CENTRE : L_CENTRE + 3] = L_SPHERE, e, sph[k, :3]
            row[L_RADIUS], row[L_AREA_COL] = sph[k, 3], 4 * np.pi * sph[k, 3] ** 2
            sph_light[k] = len(rows)
            rows.append(row)
        if not np.any(sph_light >= 0):
            sph_light = sph_light[
                :0
            ]  # no sphere emits: the light pass's first-hit correction is skipped
        for pos, intensity in point_lights:
            row = np.zeros(LIGHT_WIDTH)
            row[L_TYPE], row[L_E : L_E + 3], row[L_POS : L_POS + 3] = L_POINT, intensity, pos
            rows.append(row)
        for direction, irradiance in directional_lights:
            row = np.zeros(LIGHT_WIDTH)
            d = np.asarray(direction, np.float64)
            row[L_TYPE], row[L_E : L_E + 3], row[L_DIR : L_DIR + 3] = (
                L_DIRECTIONAL,
                irradiance,
                d / np.linalg.norm(d),
            )
            rows.append(row)
        for light in lights:
            if light["type"] == "spot":
                rows.append(spot_row(light))
        bg = -1
        env = envmap.empty()
        if background is not None:
            row = np.zeros(LIGHT_WIDTH)
            row[L_TYPE], row[L_E : L_E + 3] = L_BACKGROUND, background
            bg = len(rows)
            rows.append(row)
        for light in lights:
            if light["type"] == "envmap":
                row = np.zeros(LIGHT_WIDTH)
                row[L_TYPE], row[L_E : L_E + 3] = L_ENVMAP, light["scale"]
                row[L_ROT : L_ROT + 9] = np.asarray(light["to_local"], np.float64).reshape(9)
                env = envmap.build(light["image"])
                bg = len(rows)
                rows.append(row)
        self.env_integral = env[
            3
        ]  # integral of the image's luminance over the sphere (before scale)
        lights = np.array(rows, np.float64).reshape(-1, LIGHT_WIDTH)
        power = np.array([self._power(r) for r in lights])
        if len(lights) and power.sum() > 0:
            pmf = power / power.sum()
        else:
            pmf = np.zeros(len(lights))
        self.light_power = power
        self.arrays = SceneArrays(
            tri_v=tri_v,
            tri_mat=np.asarray(tri_mat, np.int32).reshape(-1),
            tri_light=tri_light,
            sph=sph,
            sph_mat=np.asarray(sph_mat, np.int32).reshape(-1),
            mats=np.asarray(mats, np.float64).reshape(-1, MATERIAL_WIDTH),
            lights=lights,
            light_pmf=pmf,
            light_cdf=np.cumsum(pmf),
            bounds=self.bounds,
            background=np.array([bg], np.int32),
            sph_light=sph_light,
            env_rgb=env[0],
            env_cdf=env[1],
            env_pdf=env[2],
            tri_uv=np.zeros((0, 3, 2))
            if tri_uv is None
            else np.ascontiguousarray(tri_uv, np.float64),
            tri_ns=np.zeros((0, 3, 3))
            if tri_ns is None
            else np.ascontiguousarray(tri_ns, np.float64),
            **_texture_arrays(textures, np.asarray(mats, np.float64).reshape(-1, MATERIAL_WIDTH)),
            mitsuba_rows=mitsuba_rows(mats),
            sph_rot=np.zeros((0, 3, 3))
            if sph_rot is None
            else np.ascontiguousarray(sph_rot, np.float64).reshape(-1, 3, 3),
        )

    @staticmethod
    def _bounding_sphere(tri_v, sph, point_lights):
        """Centre and radius of the sphere around the bounding box of all geometry (SmallVCM's
        scene sphere)."""
        pts = [tri_v.reshape(-1, 3)]
        if len(sph):
            pts += [sph[:, :3] - sph[:, 3:4], sph[:, :3] + sph[:, 3:4]]
        pts += [np.asarray(p, np.float64).reshape(1, 3) for p in point_lights]
        pts = np.concatenate(pts)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return np.concatenate([(lo + hi) / 2, [np.linalg.norm(hi - lo) / 2]])

    def _power(self, row):
        """Emitted power (luminance) used for light selection; any positive choice is unbiased.

        area: pi * A * L (one-sided Lambertian emitter); point: 4 pi I;
        directional: E * pi R^2 (the flux through the scene's bounding disc);
        background: pi L * 4 pi R^2 (the flux a constant environment sends into the bounding
        sphere).
        """
        lum = luminance(row[L_E : L_E + 3])
        R = self.bounds[3]
        t = int(row[L_TYPE])
        if t == L_AREA or t == L_SPHERE:
            return np.pi * row[L_AREA_COL] * lum
        if t == L_POINT:
            return 4 * np.pi * lum
        if t == L_SPOT:  # I times the solid angle of the cone, the falloff integrated exactly
            return spot_solid_angle(row) * lum
        if t == L_DIRECTIONAL:
            return np.pi * R * R * lum
        if (
            t == L_ENVMAP
        ):  # pi R^2 times the integral of L over the sphere, as for the constant case
            return np.pi * R * R * lum * self.env_integral
        return 4 * np.pi * np.pi * R * R * lum

    @property
    def n_triangles(self):
        return len(self.arrays.tri_v)

    @property
    def n_spheres(self):
        return len(self.arrays.sph)

    def describe(self):
        kinds = {}
        for r in self.arrays.lights:
            n = LIGHT_TYPE_NAMES[int(r[L_TYPE])]
            kinds[n] = kinds.get(n, 0) + 1
        lights = ", ".join(f"{v} {k}" for k, v in kinds.items()) or "no lights"
        return f"{self.n_triangles} triangles, {self.n_spheres} spheres, {lights}"
