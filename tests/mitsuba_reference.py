"""The same scene in Mitsuba 3 (`scalar_rgb`), the independent reference renderer of the tests.

`mitsuba_dict(scene, width, height, spp)` writes a vmlab Scene as a Mitsuba scene dictionary with
the conventions of both renderers matched (docs/mitsuba3-conventions.md): non-refractive surfaces
two-sided (`twosided`), area lights one-sided toward cross(v1 - v0, v2 - v0) with black emitting
faces, a box reconstruction filter one pixel wide, the horizontal field of view, and `max_depth`
in path segments as vmlab's max_length. Lights map to Mitsuba's plugins of the same names: spot
(cutoff_angle and beam_width in degrees, aimed by look_at), envmap (the scene's image as a
Bitmap, its rotation as to_world, its scale as `scale`) and sphere area lights (an `area`
emitter on Mitsuba's sphere). Materials Mitsuba has no counterpart for (vmlab's Phong
lobe) raise ValueError. Triangles go through PLY files, one per (material, light) group, with
face normals."""

import os

import numpy as np

from vmlab.layout import (
    L_AREA,
    L_BACKGROUND,
    L_DIR,
    L_DIRECTIONAL,
    L_E,
    L_ENVMAP,
    L_POINT,
    L_POS,
    L_ROT,
    L_SPHERE,
    L_SPOT,
    L_SPOT_AXIS,
    L_SPOT_COS_BEAM,
    L_SPOT_CUTOFF,
    L_TYPE,
    M_AU,
    M_AV,
    M_BACK,
    M_DIST,
    M_ETA,
    M_IOR,
    M_K,
    M_KD,
    M_KM,
    M_KS,
    M_NONLIN,
    M_SPEC,
    M_TRANS,
    M_TYPE,
    M_VIS,
    T_CONDUCTOR,
    T_DIELECTRIC,
    T_PLASTIC,
    T_ROUGHCONDUCTOR,
    T_ROUGHDIELECTRIC,
    T_ROUGHPLASTIC,
    T_SMALLVCM,
    T_THINDIELECTRIC,
)


def available():
    try:
        import mitsuba as mi

        mi.set_variant("scalar_rgb")
        return True
    except Exception:  # not installed, or no such variant
        return False


def _rgb(v):
    return {"type": "rgb", "value": [float(x) for x in v]}


# --- Mitsuba 3's BSDFs (materials): vmlab rows of M_TYPE != T_SMALLVCM ---------------------------
def _plugin(row):
    """The Mitsuba plugin of a microfacet.py row, without sidedness."""
    t = int(row[M_TYPE])
    rough = {
        "distribution": "ggx" if row[M_DIST] > 0 else "beckmann",
        "alpha_u": float(row[M_AU]),
        "alpha_v": float(row[M_AV]),
        "sample_visible": bool(row[M_VIS] > 0),
    }
    if t in (T_CONDUCTOR, T_ROUGHCONDUCTOR):
        d = {
            "type": "conductor",
            "eta": _rgb(row[M_ETA : M_ETA + 3]),
            "k": _rgb(row[M_K : M_K + 3]),
            "specular_reflectance": _rgb(row[M_SPEC : M_SPEC + 3]),
        }
        if t == T_ROUGHCONDUCTOR:
            d.update(type="roughconductor", **rough)
        return d
    if t in (T_DIELECTRIC, T_THINDIELECTRIC, T_ROUGHDIELECTRIC):
        d = {
            "type": {T_DIELECTRIC: "dielectric", T_THINDIELECTRIC: "thindielectric"}.get(
                t, "roughdielectric"
            ),
            "int_ior": float(row[M_ETA]),
            "ext_ior": 1.0,
            "specular_reflectance": _rgb(row[M_SPEC : M_SPEC + 3]),
            "specular_transmittance": _rgb(row[M_TRANS : M_TRANS + 3]),
        }
        if t == T_ROUGHDIELECTRIC:
            d.update(**rough)
        return d
    assert t in (T_PLASTIC, T_ROUGHPLASTIC)
    d = {
        "type": "plastic",
        "int_ior": float(row[M_ETA]),
        "ext_ior": 1.0,
        "diffuse_reflectance": _rgb(row[M_TRANS : M_TRANS + 3]),
        "specular_reflectance": _rgb(row[M_SPEC : M_SPEC + 3]),
        "nonlinear": bool(row[M_NONLIN] > 0),
    }
    if t == T_ROUGHPLASTIC:
        d.update(
            type="roughplastic",
            distribution=rough["distribution"],
            alpha=rough["alpha_u"],
            sample_visible=rough["sample_visible"],
        )
    return d


def _sided(mats, m, front):
    """front (a Mitsuba BSDF of row m) with row m's sidedness: vmlab's two-sided default, a black
    back (one-sided: Mitsuba's bare BSDF) or another row's back (twosided with two BSDFs)."""
    back = int(mats[m, M_BACK]) - 1
    if back < 0:
        return {"type": "twosided", "bsdf": front}
    if mats[back, M_TYPE] == T_SMALLVCM and not np.any(mats[back, :M_IOR]):  # black
        return front
    b = dict(_bsdf(mats, back))
    return {"type": "twosided", "front": front, "back": b["bsdf"] if b["type"] == "twosided" else b}


# --- end of the materials block ------------------------------------------------------------------


def _bsdf(mats, m):
    row = mats[m]
    if row[M_TYPE] != T_SMALLVCM:
        p = _plugin(row)
        return p if row[M_IOR] > 0 else _sided(mats, m, p)
    kd, ks, km, ior = row[M_KD : M_KD + 3], row[M_KS : M_KS + 3], row[M_KM : M_KM + 3], row[M_IOR]
    if ior > 0:
        return {"type": "dielectric", "int_ior": float(ior), "ext_ior": 1.0}
    if np.any(ks > 0):
        raise ValueError(f"material row {m}: vmlab's Phong lobe has no Mitsuba 3 counterpart")
    if np.any(km > 0) and not np.any(kd > 0):
        return {"type": "twosided", "bsdf": {"type": "conductor", "specular_reflectance": _rgb(km)}}
    if np.any(km > 0):
        raise ValueError(
            f"material row {m}: a diffuse + mirror mixture has no plain Mitsuba 3 counterpart"
        )
    return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _rgb(kd)}}


def _write_ply(path, tri, uv_xy=False):
    """Triangles (n, 3, 3) as a PLY of unshared vertices (so face normals follow each winding).
    uv_xy: texture coordinates (u, v) = (x, y), so that Mitsuba's tangent dp/du is +x, the tangent
    vmlab's sampling.frame(n) gives a +-z normal (an anisotropic roughness then means the same)."""
    n = len(tri)
    uv = "property float u\nproperty float v\n" if uv_xy else ""
    with open(path, "w") as f:
        f.write(
            f"ply\nformat ascii 1.0\nelement vertex {3 * n}\nproperty float x\nproperty float y\n"
            f"property float z\n{uv}element face {n}\n"
            "property list uchar int vertex_indices\nend_header\n"
        )
        for v in tri.reshape(-1, 3):
            f.write(
                f"{v[0]:.17g} {v[1]:.17g} {v[2]:.17g} {v[0]:.17g} {v[1]:.17g}\n"
                if uv_xy
                else f"{v[0]:.17g} {v[1]:.17g} {v[2]:.17g}\n"
            )
        for i in range(n):
            f.write(f"3 {3 * i} {3 * i + 1} {3 * i + 2}\n")


def mitsuba_dict(scene, width, height, spp, max_length, folder):
    import mitsuba as mi

    sc = scene.arrays
    cam = scene.camera
    pos, fwd = np.asarray(cam["position"], float), np.asarray(cam["forward"], float)
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": int(max_length)},
        "sensor": {
            "type": "perspective",
            "fov": float(cam["fov"]),
            "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=pos.tolist(), target=(pos + fwd).tolist(), up=[float(x) for x in cam["up"]]
            ),
            "film": {
                "type": "hdrfilm",
                "width": int(width),
                "height": int(height),
                "pixel_format": "rgb",
                "rfilter": {"type": "box"},
            },
            "sampler": {"type": "independent", "sample_count": int(spp)},
        },
    }
    groups = {}
    for i in range(len(sc.tri_v)):
        groups.setdefault((int(sc.tri_mat[i]), int(sc.tri_light[i])), []).append(i)
    for (m, light), rows in groups.items():
        path = os.path.join(folder, f"group-{m}-{light}.ply")
        tri = sc.tri_v[rows]
        aniso = sc.mats[m, M_TYPE] != T_SMALLVCM and sc.mats[m, M_AU] != sc.mats[m, M_AV]
        if aniso:
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            if np.any(np.abs(normal[:, :2]) > 1e-9 * np.abs(normal[:, 2:])):
                raise ValueError(
                    f"material row {m}: anisotropic roughness is converted on z-facing "
                    "triangles only"
                )
        _write_ply(path, tri, uv_xy=aniso)
        shape = {"type": "ply", "filename": path, "face_normals": True, "bsdf": _bsdf(sc.mats, m)}
        if light >= 0:
            shape["emitter"] = {"type": "area", "radiance": _rgb(sc.lights[light, L_E : L_E + 3])}
        d[f"mesh-{m}-{light}"] = shape
    for k, s in enumerate(sc.sph):
        d[f"sphere-{k}"] = {
            "type": "sphere",
            "center": s[:3].tolist(),
            "radius": float(s[3]),
            "bsdf": _bsdf(sc.mats, int(sc.sph_mat[k])),
        }
        if k < len(sc.sph_light) and sc.sph_light[k] >= 0:
            d[f"sphere-{k}"]["emitter"] = {
                "type": "area",
                "radiance": _rgb(sc.lights[sc.sph_light[k], L_E : L_E + 3]),
            }
    for l, row in enumerate(sc.lights):
        t = int(row[L_TYPE])
        if t == L_POINT:
            d[f"light-{l}"] = {
                "type": "point",
                "position": row[L_POS : L_POS + 3].tolist(),
                "intensity": _rgb(row[L_E : L_E + 3]),
            }
        elif t == L_DIRECTIONAL:
            d[f"light-{l}"] = {
                "type": "directional",
                "direction": row[L_DIR : L_DIR + 3].tolist(),
                "irradiance": _rgb(row[L_E : L_E + 3]),
            }
        elif t == L_BACKGROUND:
            d[f"light-{l}"] = {"type": "constant", "radiance": _rgb(row[L_E : L_E + 3])}
        elif t == L_SPOT:
            p, axis = row[L_POS : L_POS + 3], row[L_SPOT_AXIS : L_SPOT_AXIS + 3]
            up = [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0]
            d[f"light-{l}"] = {
                "type": "spot",
                "intensity": _rgb(row[L_E : L_E + 3]),
                "cutoff_angle": float(np.degrees(row[L_SPOT_CUTOFF])),
                "beam_width": float(np.degrees(np.arccos(min(1.0, row[L_SPOT_COS_BEAM])))),
                "to_world": mi.ScalarTransform4f().look_at(
                    origin=p.tolist(), target=(p + axis).tolist(), up=up
                ),
            }
        elif t == L_ENVMAP:
            to_world = np.eye(4)
            to_world[:3, :3] = row[L_ROT : L_ROT + 9].reshape(3, 3).T
            assert np.all(row[L_E : L_E + 3] == row[L_E])  # Mitsuba's scale is one number
            d[f"light-{l}"] = {
                "type": "envmap",
                "bitmap": mi.Bitmap(np.ascontiguousarray(sc.env_rgb[:, :-1], np.float32)),
                "scale": float(row[L_E]),
                "to_world": mi.ScalarTransform4f(to_world.tolist()),
            }
        else:
            assert t in (L_AREA, L_SPHERE)  # on its triangles or sphere above
    return d


def mitsuba_batches(scene, width, height, n_batches, spp, max_length, folder, edit=None):
    """(B, H, W, 3) independent batch images of Mitsuba's path tracer (seeds 0 .. B-1), row 0 at the
    top. edit(d), if given, changes the scene dict before Mitsuba loads it (a test's own shapes,
    e.g. tests/smooth_sphere.py's corner normals)."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    d = mitsuba_dict(scene, width, height, spp, max_length, folder)
    if edit is not None:
        edit(d)
    loaded = mi.load_dict(d)
    return np.array(
        [np.array(mi.render(loaded, seed=b, spp=spp), dtype=np.float64) for b in range(n_batches)]
    )
