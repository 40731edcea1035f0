"""`vmlab check-import SCENE.xml`: the scene as vmlab's importer reads it against the scene as
Mitsuba 3 itself loads it (`mi.load_file` and `mi.traverse`, variant scalar_rgb), value by value.

Compared, each within float32's precision (relative 1e-4; geometry 1e-3 of the scene's size,
vmlab tessellating curved primitives with their area kept):

- the sensor: position and viewing frame (to_world's columns), the horizontal field of view
  (Mitsuba's x_fov) after fov_axis, the film size, a thinlens's aperture radius and focus
  distance, and the clip planes the file gives (without them vmlab clips nothing); the film's
  reconstruction filter: its type and radius, a gaussian's stddev;
- each shape, matched in file order: its surface area and bounding box (so its transform), the
  triangle count of a mesh, its area emitter's radiance, and its BSDF as vmlab's material row
  holds it: sidedness, colours (reflectance, specular, transmittance), the IOR ratio as Mitsuba
  resolves named IORs, conductor eta and k, roughness and the microfacet distribution; a bitmap
  or checkerboard on a diffuse reflectance at sample uvs; a mask's opacity (at sample uvs, against
  Mitsuba's null transmission 1 - opacity) and then its nested BSDF as above; a normalmap or
  bumpmap wrapper's kind, scale and texels (the nested BSDF compared as above);
- each other emitter: point and spot intensity and position, directional irradiance and
  direction, constant radiance, envmap scale;
- the media inside and outside each shape and around the sensor (`_media`): which, and their
  sigma_t times scale, constant albedo, hg's g and a grid medium's majorant.

Each disagreement is one line naming the element (its file and line, as vmlab's warnings do)
and the parameter, with both values. Mitsuba 3 must be installed (`pip install mitsuba`); a file
Mitsuba 3 refuses cannot be compared (a 0.x file: give its 3.x twin with --reference).
"""

import math
import os

import numpy as np

from ..errors import VmlabError
from ..layout import (
    M_AU,
    M_AV,
    M_DIST,
    M_ETA,
    M_IOR,
    M_K,
    M_KD,
    M_KM,
    M_MASKED,
    M_OPACITY,
    M_SPEC,
    M_TRANS,
    S_OPACITY,
)
from .fields import Fields
from .format import build_scene
from .mitsuba_xml import read_xml

RTOL, GEOM = 1e-4, 1e-3
UVS = [(0.1, 0.2), (0.37, 0.81), (0.5, 0.5), (0.93, 0.06), (0.71, 0.44)]


def _mitsuba():
    try:
        import mitsuba as mi
    except ImportError:
        raise VmlabError(
            "check-import needs Mitsuba 3 (pip install mitsuba): it compares with Mitsuba's loader"
        ) from None
    mi.set_variant("scalar_rgb")
    return mi


def _kind(obj):
    """Mitsuba's plugin class name (SmoothDiffuse, TwoSided, ...) from its description."""
    return str(obj).split("[", 1)[0].strip()


def _vec(v):
    if isinstance(v, (int, float)):
        return np.array([float(v)])
    return np.array([float(x) for x in v], dtype=float).ravel()


class Report:
    """The comparison's findings: `disagreements` (element, parameter, vmlab, Mitsuba) and
    `compared` (how many values agreed or not)."""

    def __init__(self):
        self.disagreements, self.notes, self.compared = [], [], 0

    def value(self, where, param, ours, theirs, rtol=RTOL, atol=1e-6):
        a, b = _vec(ours), _vec(theirs)
        if a.size == 1 and b.size == 3:
            a = np.repeat(a, 3)
        if b.size == 1 and a.size == 3:
            b = np.repeat(b, 3)
        self.compared += 1
        if a.shape != b.shape or not np.allclose(a, b, rtol=rtol, atol=atol):
            self.disagreements.append(f"{where}: {param}: vmlab {_show(a)}, Mitsuba 3 {_show(b)}")

    def same(self, where, param, ours, theirs):
        self.compared += 1
        if ours != theirs:
            self.disagreements.append(f"{where}: {param}: vmlab {ours}, Mitsuba 3 {theirs}")

    def lines(self):
        return self.disagreements + [f"note: {n}" for n in self.notes]


def _show(a):
    return "(" + ", ".join(f"{x:.6g}" for x in a) + ")" if a.size > 1 else f"{a[0]:.6g}"


def check(path, defines=None, reference=None, strict=False):
    """The Report of comparing vmlab's import of `path` with Mitsuba 3's load of `reference`
    (default: the same file); strict: vmlab's warnings are errors."""
    mi = _mitsuba()
    defines = {k: str(v) for k, v in (defines or {}).items()}
    doc, warnings, tr = read_xml(path, defines, strict)
    scene = build_scene(doc, os.fspath(path))
    try:
        # unoptimised: Mitsuba would merge the meshes that share a BSDF, and shapes are matched
        # one to one; serial: in file order
        ms = mi.load_file(os.fspath(reference or path), parallel=False, optimize=False, **defines)
    except Exception as e:  # Mitsuba raises RuntimeError with its parser's message
        raise VmlabError(f"{reference or path}: Mitsuba 3 does not load it: {e}") from None
    rep = Report()
    rep.notes += [f"vmlab warned: {w}" for w in warnings]
    _sensor(rep, mi, ms, doc, scene, path)
    _shapes(rep, mi, ms, doc, tr, scene, path)
    _emitters(rep, mi, ms, doc, tr, path)
    _media(rep, mi, ms, doc, tr, scene, path)
    return rep


# ---- sensor


def _sensor(rep, mi, ms, doc, scene, path):
    from ..kernels.camera import camera_array
    from ..layout import C_F, C_FOCUS, C_LENS

    sensors = ms.sensors()
    if not sensors:
        return
    p = mi.traverse(sensors[0])
    where = f"{path}: <sensor>"
    w, h = (int(v) for v in p["film.size"])
    film = doc.get("film", {})
    rep.same(where, "film size", (film.get("width", w), film.get("height", h)), (w, h))
    cam = scene.camera
    f = camera_array(cam, w, h)[C_F]
    rep.value(where, "x_fov (after fov_axis)", math.degrees(2 * math.atan(w / (2 * f))), p["x_fov"])
    m = np.array(p["to_world"].matrix, dtype=float)
    rep.value(where, "to_world position", cam["position"], m[:3, 3], atol=1e-5)
    rep.value(where, "to_world forward (+z)", cam["forward"], m[:3, 2] / np.linalg.norm(m[:3, 2]))
    up = m[:3, 1] / np.linalg.norm(m[:3, 1])
    ours_up = np.asarray(cam["up"], float)
    rep.value(where, "to_world up (+y)", ours_up / np.linalg.norm(ours_up), up, atol=1e-5)
    if "right" in cam:  # Mitsuba's image x runs along local -x
        rep.value(
            where, "to_world image x (-x)", cam["right"], -m[:3, 0] / np.linalg.norm(m[:3, 0])
        )
    if "aperture_radius" in p:  # a thinlens (Mitsuba turns a radius of 0 into float32's epsilon)
        ours = camera_array(cam, w, h)
        rep.value(where, "aperture_radius", ours[C_LENS], p["aperture_radius"], atol=1e-7)
        rep.value(where, "focus_distance", ours[C_FOCUS], p["focus_distance"])
    for k in ("near_clip", "far_clip"):
        if k in cam:
            rep.value(where, k, cam[k], p[k])
    _rfilter(rep, sensors[0].film().rfilter(), scene.rfilter, where)


# Mitsuba 3's filter classes by the rfilter type that names them in a file
FILTER_KINDS = {"BoxFilter": "box", "TentFilter": "tent", "GaussianFilter": "gaussian"}


def _rfilter(rep, theirs, ours, where):
    """The film's reconstruction filter: its type, and the radius of a box or tent, the stddev of a
    gaussian, as the loaded film's rfilter() reports them (mi.traverse lists none of them)."""
    from ..film import ReconstructionFilter

    ours = ours or ReconstructionFilter()  # vmlab's box, one pixel (the box is Mitsuba's too)
    kind = _kind(theirs)
    rep.same(where, "film rfilter type", ours.type, FILTER_KINDS.get(kind, kind))
    if ours.type != FILTER_KINDS.get(kind):
        return
    if ours.type == "gaussian":  # Mitsuba's gaussian reaches 4 stddev (src/rfilters/gaussian.cpp)
        rep.value(where, "film rfilter stddev", ours.stddev, theirs.radius() / 4)
    else:
        rep.value(where, "film rfilter radius", ours.radius, theirs.radius())


# ---- shapes


def _shapes(rep, mi, ms, doc, tr, scene, path):
    theirs = [s for s in ms.shapes() if _kind(s) != "Instance"]
    ours = [(node, i) for node, i, instanced in tr.shape_nodes if not instanced]
    if len(ours) != len(theirs):
        rep.same(f"{path}", "shape count (instances aside)", len(ours), len(theirs))
        return
    tri_v = scene.arrays.tri_v.reshape(-1, 3)
    size = max(float(np.ptp(tri_v, axis=0).max()) if len(tri_v) else 0.0, 1e-9)
    names = scene.material_names
    for (node, i), m in zip(ours, theirs):
        if i is None:
            rep.notes.append(f"{node.where()}: dropped by vmlab (warned), not compared")
            continue
        s = doc["shapes"][i]
        where = node.where()
        tri, sph = _geometry(s, path)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        area = area.sum() + sum(4 * math.pi * r * r for r in sph[:, 3])
        rep.value(where, "surface area", area, m.surface_area(), rtol=GEOM)
        lo, hi = _bbox(tri, sph)
        if m.is_mesh() and s["type"] == "mesh":  # primitives: tessellated by vmlab
            rep.same(where, "triangle count", len(tri), int(m.face_count()))
        b = m.bbox()
        mlo, mhi = np.array(b.min, dtype=float), np.array(b.max, dtype=float)
        rep.value(where, "bounding box min (to_world)", lo, mlo, rtol=0, atol=GEOM * size)
        rep.value(where, "bounding box max (to_world)", hi, mhi, rtol=0, atol=GEOM * size)
        e = m.emitter()
        if e is not None or "emission" in s:
            theirs_e = _param(mi, e, "radiance") if e is not None else 0.0
            rep.value(where, "emitter radiance", s.get("emission", 0.0), theirs_e)
        mat = s.get("material")
        if m.bsdf() is not None and mat is not None and _kind(m.bsdf()) != "Null":
            i = names.index(mat)
            _bsdf(
                rep,
                mi,
                f"{where} (bsdf {mat!r})",
                doc["materials"],
                doc["materials"][mat],
                scene,
                i,
                m,
                doc.get("textures", {}),
            )


def _surface(s):
    """The shape without its media (compared by _media)."""
    return {k: v for k, v in s.items() if k not in ("interior", "exterior")}


def _geometry(s, path):
    from .shapes import parse_shapes

    tri, _, _, sph, *_ = parse_shapes(
        Fields(path),
        {"shapes": [dict(_surface(s), material="m")]},
        path,
        lambda v, k: 0,
    )
    return np.asarray(tri, float).reshape(-1, 3, 3), np.asarray(sph, float).reshape(-1, 4)


def _bbox(tri, sph):
    pts = [tri.reshape(-1, 3)] + [np.array([c[:3] - c[3], c[:3] + c[3]]) for c in sph]
    pts = np.vstack(pts)
    return pts.min(axis=0), pts.max(axis=0)


def _param(mi, obj, name):
    """A texture-valued parameter's value (name.value) from mi.traverse."""
    p = mi.traverse(obj)
    for k in (f"{name}.value", name):
        if k in p.keys():
            return p[k]
    return None


TRANSMISSIVE = ("glass", "dielectric", "thindielectric", "roughdielectric")


WRAPPERS = ("BlendBSDF",)  # vmlab warns, reads the inner BSDF
MAPS = {"normalmap.": "normalmap", "nested_texture.": "bumpmap"}  # traverse's keys of each map


def _bsdf(rep, mi, where, mats, mdoc, scene, i, shape, textures=None):
    bsdf = shape.bsdf()
    kind = _kind(bsdf)
    if kind in WRAPPERS:
        rep.notes.append(f"{where}: Mitsuba's {kind} is not translated (warned), not compared")
        return
    p = mi.traverse(bsdf)
    base = ""
    if kind == "Mask":  # its opacity, then the nested BSDF (traverse's nested_bsdf.*)
        _opacity(rep, mi, where, scene, i, bsdf)
        base = "nested_bsdf."
        kind = str(bsdf).split("nested_bsdf = ", 1)[1].split("[", 1)[0].strip()
    elif mdoc.get("opacity") is not None:
        rep.same(where, "mask", "masked (opacity)", f"no mask ({kind})")
    # a normal or bump map inside Mitsuba's twosided or around it (vmlab reads both alike)
    front = base + ("brdf_0." if kind == "TwoSided" else "")
    prefix = _maps(rep, where, mdoc, scene, i, p, front, textures or {})
    two_sided = kind == "TwoSided" or any(k.startswith(prefix + "brdf_0.") for k in p.keys())
    t = mdoc["type"]
    if t == "twosided":
        names = scene.material_names
        for name, prefix in (
            (mdoc["bsdf"], base + "brdf_0."),
            (mdoc.get("back", mdoc["bsdf"]), base + "brdf_1."),
        ):
            j = names.index(name)
            inner = mats[name]
            _params(rep, mi, f"{where} {prefix[:-1]}", inner, scene, j, shape, p, prefix, bsdf)
        return
    if t not in TRANSMISSIVE + ("black",):  # nor to one that transmits or reflects nothing
        rep.same(where, "two-sided", mdoc.get("two_sided", True), two_sided)
    if kind != "TwoSided" and two_sided:
        prefix += "brdf_0."
    _params(rep, mi, where, mdoc, scene, i, shape, p, prefix, bsdf)


def _opacity(rep, mi, where, scene, i, bsdf):
    """A mask's opacity: vmlab's row (resolved at sample uvs where it is textured) against 1 -
    Mitsuba's null transmission there."""
    from ..kernels import texture as tk

    a = scene.arrays
    row = a.mats[i]
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(0.0, 0.0, 1.0)
    textured = len(a.mat_tex) > 0 and a.mat_tex[i, S_OPACITY] >= 0
    out = np.zeros(a.mats.shape[1])
    for u, v in UVS if textured else UVS[:1]:
        if textured:
            tk.resolve(a.mats, a.mat_tex, a.tex_head, a.tex_data, i, u, v, out)
            ours, param = out[M_OPACITY], f"opacity at uv ({u}, {v})"
        else:
            ours, param = (row[M_OPACITY] if row[M_MASKED] else 1.0), "opacity"
        si.uv = mi.Point2f(u, v)
        theirs = 1.0 - float(bsdf.eval_null_transmission(si)[0])
        rep.value(where, param, ours, theirs, rtol=1e-3 if textured else RTOL, atol=1e-4)


def _maps(rep, where, mdoc, scene, i, p, prefix, textures):
    """A normalmap or bumpmap at prefix in Mitsuba's parameters p against the material's (its
    kind, a bump map's scale, the texels as read: file and size; Mitsuba keeps an integer file's
    codes, decoded here as vmlab's texture is, raw or sRGB) when either side has one; the prefix
    of the nested BSDF's parameters. textures: the scene's [textures] tables."""
    from ..kernels.texture import srgb_to_linear
    from ..layout import H_H, H_OFF, H_W, M_BUMP, M_BUMP_SCALE, M_NMAP

    keys = [k for k in p.keys() if k.startswith(prefix)]
    theirs = next((v for k, v in MAPS.items() if any(q.startswith(prefix + k) for q in keys)), None)
    ours = "normalmap" if "normalmap" in mdoc else "bumpmap" if "bumpmap" in mdoc else None
    if theirs is None and ours is None:
        return prefix
    rep.same(where, "normal or bump map", ours, theirs)
    if theirs is None or ours != theirs:
        return prefix + ("nested_bsdf." if theirs else "")
    a, row = scene.arrays, scene.arrays.mats[i]
    t = int(row[M_NMAP if ours == "normalmap" else M_BUMP]) - 1
    if ours == "bumpmap":
        rep.value(where, "bumpmap scale", row[M_BUMP_SCALE], p[prefix + "scale"])
    key = prefix + ("normalmap.data" if ours == "normalmap" else "nested_texture.data")
    if key in p.keys() and t >= 0:
        data = np.array(p[key])
        if data.dtype.kind in "ui":
            data = data / float(np.iinfo(data.dtype).max)
            tex = mdoc[ours] if ours == "normalmap" else mdoc[ours]["texture"]
            if not (textures.get(tex, {}) if isinstance(tex, str) else tex).get("raw", False):
                data = srgb_to_linear(data)
        h = a.tex_head[t]
        w, ht, off = int(h[H_W]), int(h[H_H]), int(h[H_OFF])
        texels = a.tex_data[off : off + 3 * w * ht].reshape(ht, w, 3)
        if data.ndim == 3 and data.shape[2] == 1:
            texels = texels[..., :1]
        rep.same(where, f"{ours} texture size", texels.shape, data.shape)
        if texels.shape == data.shape:
            rep.value(where, f"{ours} texels", texels.ravel(), data.ravel(), rtol=1e-3, atol=1e-4)
    return prefix + "nested_bsdf."


def _params(rep, mi, where, mdoc, scene, i, shape, p, prefix, bsdf):
    keys = set(p.keys())
    row = scene.arrays.mats[i]
    t = mdoc["type"]

    def get(k):
        for key in (f"{prefix}{k}.value", f"{prefix}{k}"):
            if key in keys:
                return p[key]
        return None

    def cmp(param, ours, mkey, default=None):
        if _textured(mdoc, param):
            return
        theirs = get(mkey)
        if theirs is None:
            theirs = default  # a parameter Mitsuba leaves out of traverse when not given
        if theirs is None:
            rep.notes.append(f"{where}: {mkey}: not in Mitsuba's parameters, not compared")
            return
        rep.value(where, mkey, ours, theirs)

    if t == "diffuse":
        cmp("albedo", row[M_KD : M_KD + 3], "reflectance")
        if not prefix.startswith("nested_bsdf."):  # (a mask's BSDF gives no diffuse reflectance)
            _texture_lookups(rep, mi, where, scene, i, shape, M_KD, back=prefix == "brdf_1.")
    elif t == "black":  # Mitsuba: a black diffuse
        cmp("albedo", 0.0, "reflectance")
    elif t == "mirror":
        cmp("reflectance", row[M_KM : M_KM + 3], "specular_reflectance", 1.0)
        cmp("eta", 0.0, "eta")
        cmp("k", 1.0, "k")
    elif t in ("conductor", "roughconductor"):
        cmp("eta", row[M_ETA : M_ETA + 3], "eta")
        cmp("k", row[M_K : M_K + 3], "k")
        cmp("specular_reflectance", row[M_SPEC : M_SPEC + 3], "specular_reflectance", 1.0)
    elif t == "glass":
        cmp("ior", row[M_IOR], "eta")
        cmp("specular_reflectance", 1.0, "specular_reflectance", 1.0)
        cmp("specular_transmittance", 1.0, "specular_transmittance", 1.0)
    elif t in ("dielectric", "thindielectric", "roughdielectric"):
        cmp("int_ior", row[M_ETA], "eta")
        cmp("specular_reflectance", row[M_SPEC : M_SPEC + 3], "specular_reflectance", 1.0)
        cmp(
            "specular_transmittance",
            row[M_TRANS : M_TRANS + 3],
            "specular_transmittance",
            1.0,
        )
    elif t in ("plastic", "roughplastic"):
        cmp("diffuse_reflectance", row[M_TRANS : M_TRANS + 3], "diffuse_reflectance")
        cmp("specular_reflectance", row[M_SPEC : M_SPEC + 3], "specular_reflectance", 1.0)
        cmp("int_ior", row[M_ETA], "eta")
    else:
        rep.notes.append(f"{where}: vmlab material {t!r} against {_kind(bsdf)}: not compared")
    if t.startswith("rough"):
        if get("alpha") is not None:
            cmp("alpha", row[M_AU], "alpha")
        else:
            cmp("alpha_u", row[M_AU], "alpha_u")
            cmp("alpha_v", row[M_AV], "alpha_v")
        dist = "ggx" if row[M_DIST] > 0 else "beckmann"
        text = str(bsdf).lower()
        theirs = "ggx" if "ggx" in text else "beckmann" if "beckmann" in text else None
        if theirs is not None:
            rep.same(where, "distribution", dist, theirs)


def _textured(mdoc, param):
    v = mdoc.get(param)
    return isinstance(v, (str, dict))


def _texture_lookups(rep, mi, where, scene, i, shape, col, back=False):
    """A textured diffuse reflectance: vmlab's resolved row against Mitsuba's BSDF at sample
    uvs (seen from the back for a twosided BSDF's back face)."""
    from ..kernels import texture as tk

    a = scene.arrays
    if not tk.is_textured(a.mat_tex, i):
        return
    out = np.zeros(a.mats.shape[1])
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(0.0, 0.0, -1.0 if back else 1.0)
    for u, v in UVS:
        tk.resolve(a.mats, a.mat_tex, a.tex_head, a.tex_data, i, u, v, out)
        si.uv = mi.Point2f(u, v)
        theirs = shape.bsdf().eval_diffuse_reflectance(si)
        rep.value(
            where,
            f"reflectance texture at uv ({u}, {v})",
            out[col : col + 3],
            theirs,
            rtol=1e-3,
            atol=1e-4,
        )


# ---- emitters


def _emitters(rep, mi, ms, doc, tr, path):
    theirs = [e for e in ms.emitters() if not mi.has_flag(e.flags(), mi.EmitterFlags.Surface)]
    ours = tr.light_nodes
    if len(ours) != len(theirs):
        rep.same(f"{path}", "emitter count (area emitters aside)", len(ours), len(theirs))
        return
    for (node, i), e in zip(ours, theirs):
        where = node.where()
        if i is None:
            rep.notes.append(f"{where}: dropped by vmlab (warned), not compared")
            continue
        light = doc["lights"][i]
        p = mi.traverse(e)
        t = light["type"]
        if t in ("point", "spot"):
            rep.value(where, "intensity", light["intensity"], _param(mi, e, "intensity"))
        if t == "point":
            pos = light["position"]
            if "to_world" in light:
                from .transform import parse_transform

                m = parse_transform(Fields(path), light["to_world"], "to_world")
                pos = (m @ np.r_[pos, 1.0])[:3]
            rep.value(where, "position", pos, p["position"], atol=1e-5)
        elif t == "directional":
            rep.value(where, "irradiance", light["irradiance"], _param(mi, e, "irradiance"))
            m = np.array(p["to_world"].matrix, dtype=float)
            d = np.asarray(light["direction"], float)
            z = m[:3, 2] / np.linalg.norm(m[:3, 2])
            rep.value(where, "direction", d / np.linalg.norm(d), z, atol=1e-5)
        elif t == "background":
            rep.value(where, "radiance", light["radiance"], _param(mi, e, "radiance"))
        elif t == "envmap":
            rep.value(
                where, "scale", light.get("scale", 1.0), p["scale"] if "scale" in p.keys() else 1.0
            )


def main(scene, defines=None, reference=None, strict=False):
    """The CLI command: prints each disagreement; exit status 1 if any, 0 if none."""
    rep = check(scene, defines, reference, strict)
    for line in rep.lines():
        print(line)
    n = len(rep.disagreements)
    print(
        f"{scene}: {rep.compared} values compared with Mitsuba 3's loader, "
        f"{n} disagreement{'s' if n != 1 else ''}"
    )
    return 1 if n else 0


# ---- media


def _media(rep, mi, ms, doc, tr, scene, path):
    """Each shape's interior and exterior medium and the sensor's against Mitsuba's."""
    if scene.media is None:
        return
    pairs = []  # (where, side, our medium name or None, Mitsuba's medium or None)
    theirs = [s for s in ms.shapes() if _kind(s) != "Instance"]
    ours = [(node, i) for node, i, instanced in tr.shape_nodes if not instanced]
    if len(ours) == len(theirs):  # else _shapes reported the counts
        for (node, i), m in zip(ours, theirs):
            if i is not None:
                s = doc["shapes"][i]
                pairs.append((node.where(), "interior", s.get("interior"), m.interior_medium()))
                pairs.append((node.where(), "exterior", s.get("exterior"), m.exterior_medium()))
    for sensor in ms.sensors()[:1]:
        pairs.append(
            (f"{path}: <sensor>", "medium", doc["camera"].get("medium"), sensor.get_medium())
        )
    for where, side, name, med in pairs:
        if (name is None) != (med is None):
            rep.same(where, f"{side} medium", name, med and med.id())
        elif name is not None:
            _medium(rep, mi, f"{where} ({side} {name!r})", scene, name, med)


def _medium(rep, mi, where, scene, name, med):
    from .. import layout as L

    row = scene.media.media[scene.medium_names.index(name)]
    p = mi.traverse(med)
    rep.value(where, "scale", row[L.MED_SCALE], p["scale"])
    if "sigma_t.value.value" in p:
        sigma = p["scale"] * _vec(p["sigma_t.value.value"])
        if row[L.MED_TYPE] == L.MED_HOMOGENEOUS:
            rep.value(where, "sigma_t * scale", row[L.MED_SIGMA_T : L.MED_SIGMA_T + 3], sigma)
    if row[L.MED_TYPE] == L.MED_HETEROGENEOUS:
        majorant = med.get_majorant(mi.MediumInteraction3f())[0]
        rep.value(where, "majorant (scale * max sigma_t)", row[L.MED_MAJORANT], majorant)
    if "albedo.value.value" in p and row[L.MED_ALBEDO_GRID] < 0:
        rep.value(where, "albedo", row[L.MED_ALBEDO : L.MED_ALBEDO + 3], p["albedo.value.value"])
    kind = "HGPhaseFunction" if row[L.MED_PHASE] == L.PHASE_HG else "IsotropicPhaseFunction"
    rep.same(where, "phase function", kind, _kind(med.phase_function()))
    if "phase_function.g" in p:
        rep.value(where, "g", row[L.MED_G], p["phase_function.g"])
