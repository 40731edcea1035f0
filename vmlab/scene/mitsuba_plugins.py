"""Mitsuba plugins -> vmlab's scene: one small function per plugin family and the table
(`TABLE`) naming, for each, the Mitsuba types it translates, what they become and the parameters
it reads. The table is the single source of docs/mitsuba-import.md's plugin tables
(tools/generate_mitsuba_docs.py writes them; a test checks the committed file is current, and
another that each plugin reads exactly the parameters its entry lists).

A function gets the Translator (mitsuba_translate.py: warnings, values, colours and textures,
the materials made so far), the element and its parameters (`Document.props`), and what its
family's dispatcher passes on; it pops the parameters it reads, and the dispatcher reports the
rest.
"""

import hashlib
import math
import os
from dataclasses import dataclass

from . import mitsuba_serialized as ser
from .fields import Fields
from .materials import IORS as IOR  # Mitsuba 3's named indices of refraction
from .transform import apply_vectors, parse_transform

ANY = "*"  # a table entry for every type of its family


@dataclass(frozen=True)
class Plugin:
    """One row of the translation table."""

    family: str  # the element: shape, bsdf, texture, emitter, sensor, film, rfilter, integrator
    types: tuple  # Mitsuba's type names (ANY: every type)
    translate: object  # the function (its arguments: its family's dispatcher, Translator)
    becomes: str  # what it becomes in vmlab's scene (docs/mitsuba-import.md)
    params: tuple = ()  # the parameters it translates
    ignored: tuple = ()  # parameters it reads and deliberately ignores
    wrapper: bool = False  # translates the whole element itself (nested plugins, leftovers)


def lookup(family, t):
    """The table's entry for a plugin type; None where it has none."""
    return _BY_TYPE.get((family, t)) or _BY_TYPE.get((family, ANY))


# ---- textures: (x, node, props) -> the texture's keys after `type`

UV = ("uscale", "vscale", "uoffset", "voffset", "to_uv")  # every texture's (Translator.to_uv)


def _bitmap(x, node, p):
    out = {"filename": x.file(node, p)}
    raw = x.number(p, "raw", None, ("boolean",))
    gamma = x.number(p, "gamma", None)  # 0.x: -1 sRGB, 1 linear
    if gamma is not None:
        raw = gamma == 1.0
        if gamma not in (-1.0, 1.0, 2.2):
            x.warn(node, f"gamma {gamma}: decoded as sRGB")
    if raw is not None:
        out["raw"] = raw
    ft = x.number(p, "filter_type", None, ("string",))
    if ft is not None:
        if ft not in ("bilinear", "nearest"):
            x.warn(node, f"filter_type {ft!r}: bilinear used")
            ft = "bilinear"
        out["filter_type"] = ft
    wm = x.number(p, "wrap_mode", None, ("string",))
    if wm is not None:
        wm = {"zero": "clamp", "one": "clamp"}.get(wm, wm)
        if wm not in ("repeat", "mirror", "clamp"):
            x.fail(p.get("wrap_mode", node), f"wrap_mode {wm!r}; allowed: repeat, mirror, clamp")
        out["wrap_mode"] = wm
    return out


def _checkerboard(x, node, p):
    out = {}
    for k in ("color0", "color1"):
        v = x.color(p, k)
        if v is not None:
            out[k] = v
    return out


# ---- BSDFs: (x, node, props) -> the material (None: null); wrappers get two_sided too

WRAPPED = {
    "blendbsdf": "rendered as its first nested BSDF",
    "coating": "the coating layer dropped",
    "roughcoating": "the coating layer dropped",
}
# the parameters of the plugins that share a function
ROUGH = ("distribution", "alpha", "alpha_u", "alpha_v", "sample_visible")
DIELECTRIC = ("int_ior", "ext_ior", "specular_reflectance", "specular_transmittance")
CONDUCTOR = ("material", "eta", "k", "specular_reflectance")
PLASTIC = ("diffuse_reflectance", "specular_reflectance", "int_ior", "ext_ior", "nonlinear")


def _twosided(x, node, p, two_sided):
    inner = p.pop("#bsdf", []) + p.pop("#ref", [])
    x.leftover(node, p)
    if len(inner) == 1:
        return x.bsdf(inner[0], two_sided=True)
    if len(inner) == 2:
        # each side is one face of the twosided pair: no sidedness of its own
        front = x.material(inner[0], f"{node.attrib.get('id', 'twosided')}-front", True)
        back = x.material(inner[1], f"{node.attrib.get('id', 'twosided')}-back", True)
        return {"type": "twosided", "bsdf": front, "back": back}
    x.fail(node, f"twosided takes one or two nested <bsdf>, got {len(inner)}")


def _wrapped(x, node, p, two_sided):
    t = node.attrib.get("type")
    inner = p.get("#bsdf", [])
    if not inner:
        x.fail(node, f"{t} without a nested <bsdf>")
    x.warn(node, f"bsdf {t!r} is not supported: {WRAPPED[t]}")
    return x.bsdf(inner[0], two_sided)


def _mask(x, node, p, two_sided):
    """Mitsuba's mask: the nested BSDF with its `opacity` (a number or a texture; Mitsuba's default
    0.5) as the material's `opacity` key (docs/scene-format.md); a mask of a mask multiplies the
    opacities."""
    inner = p.pop("#bsdf", []) + p.pop("#ref", [])
    if len(inner) != 1:
        x.fail(node, f"mask takes one nested <bsdf>, got {len(inner)}")
    opacity = x.color(p, "opacity", 0.5)
    x.leftover(node, p)
    if isinstance(opacity, list):
        x.fail(node, f"mask: opacity is a number or a texture, got the colour {opacity}")
    nested = inner[0]
    if nested.tag == "ref":
        nested = x.ref(nested, nested.attrib.get("id"), ("bsdf",))
    out = x.bsdf(nested, two_sided)
    if out is None:
        return None
    if "opacity" in out:
        if not all(isinstance(v, (int, float)) for v in (opacity, out["opacity"])):
            x.fail(node, "a mask of a mask takes numbers for opacity (a texture is not scaled)")
        opacity = opacity * out["opacity"]
    return {**out, "opacity": opacity}


MAP_FLAGS = ("flip_invalid_normals", "use_shadowing_function")  # both on in vmlab, as by default


def _perturbed(x, node, p, two_sided, key, value):
    """The nested BSDF's material with the scene format's `normalmap` or `bumpmap` key (`key`,
    `value`; engine/vertex.py perturb_normal): Mitsuba's normalmap and bumpmap wrappers. value
    None: a map vmlab cannot read, warned and dropped."""
    t = node.attrib.get("type")
    for k in MAP_FLAGS:
        if not x.number(p, k, True, ("boolean",)):
            x.warn(p.get(k, node), f"{k} = false is not supported: true used")
    inner = p.pop("#bsdf", [])
    x.leftover(node, p)
    if len(inner) != 1:
        x.fail(node, f"{t} takes one nested <bsdf>, got {len(inner)}")
    nested = inner[0]
    out = x.bsdf(nested, two_sided)
    if out is None or value is None:
        return out
    if out["type"] == "twosided" or "normalmap" in out or "bumpmap" in out:
        x.warn(node, f"bsdf {t!r} around {nested.attrib.get('type')!r} is not supported: dropped")
        return out
    if nested.attrib.get("type") == "twosided":
        x.warn(
            node,
            f"{t} around twosided: read as twosided around {t} (the map's tangent directions "
            "mirror on the back face)",
        )
    out[key] = value
    return out


def _normalmap(x, node, p, two_sided):
    tex = x.color(p, "normalmap")
    if not isinstance(tex, (str, dict)):
        x.warn(
            node,
            "bsdf 'normalmap' is not supported: the normal map ignored (it takes a "
            '<texture name="normalmap">, a bitmap)',
        )
        tex = None
    return _perturbed(x, node, p, two_sided, "normalmap", tex)


def _bumpmap(x, node, p, two_sided):
    nodes = p.pop("#texture", [])
    nodes += [p.pop(k) for k in [k for k, c in p.items() if k[0] != "#" and c.tag == "texture"]]
    scale = x.number(p, "scale", 1.0)
    tex = x.texture(nodes[0]) if len(nodes) == 1 else None
    src = x.textures.get(tex, {}) if isinstance(tex, str) else tex
    if not isinstance(src, dict) or src.get("type") != "bitmap":
        # only a bitmap has a gradient (Mitsuba's eval_1_grad; its others raise)
        what = f"a {nodes[0].attrib.get('type')} texture" if nodes else "no texture"
        what = what if len(nodes) < 2 else f"{len(nodes)} textures"
        x.warn(
            node,
            f"bsdf 'bumpmap' is not supported: the bump map ignored (of {what}; it takes a bitmap)",
        )
        return _perturbed(x, node, p, two_sided, "bumpmap", None)
    return _perturbed(x, node, p, two_sided, "bumpmap", {"texture": tex, "scale": scale})


def _null(x, node, p):
    return None


def _diffuse(x, node, p):
    return {"type": "diffuse", "albedo": x.color(p, "reflectance", 0.5)}


def _roughdiffuse(x, node, p):
    x.warn(node, "roughdiffuse (Oren-Nayar) is not supported: Lambertian diffuse used")
    p.pop("alpha", None)
    p.pop("use_fast_approx", None)
    return _diffuse(x, node, p)


def _phong(x, node, p):
    # Mitsuba 0.x: the normalised modified Phong model, vmlab's `glossy` exactly
    return {
        "type": "glossy",
        "diffuse": x.color(p, "diffuse_reflectance", 0.5),
        "specular": x.color(p, "specular_reflectance", 0.2),
        "exponent": x.number(p, "exponent", 30.0),
    }


def _ior(x, p, name, default):
    c = p.pop(name, None)
    if c is None:
        return default
    if c.tag == "string":
        v = c.attrib.get("value", "").lower()
        if v not in IOR:
            x.fail(c, f"unknown named IOR {v!r}; allowed: {', '.join(IOR)}", "value")
        return IOR[v]
    return x.value(c, ("float", "integer"))


def _rough(x, p, out):
    node = p.get("distribution")
    d = x.number(p, "distribution", None, ("string",))
    if d is not None:
        if d not in ("beckmann", "ggx"):
            x.warn(node, f"distribution {d!r} is not supported: beckmann used")
            d = "beckmann"
        out["distribution"] = d
    for k in ("alpha", "alpha_u", "alpha_v"):
        v = x.color(p, k)
        if v is not None:
            out[k] = v
    sv = x.number(p, "sample_visible", None, ("boolean",))
    if sv is not None:
        out["sample_visible"] = sv


def _conductor(x, node, p):
    t = node.attrib.get("type")
    out = {"type": t}
    mat = x.number(p, "material", None, ("string",))
    eta, k = x.color(p, "eta", unbounded=True), x.color(p, "k", unbounded=True)
    sr = x.color(p, "specular_reflectance")
    if t == "conductor" and mat in (None, "none") and eta is None and k is None:
        return {"type": "mirror", "reflectance": 1.0 if sr is None else sr}
    if mat is not None:
        out["material"] = mat
    for key, v in (("eta", eta), ("k", k), ("specular_reflectance", sr)):
        if v is not None:
            out[key] = v
    if t == "roughconductor":
        _rough(x, p, out)
    return out


def _dielectric(x, node, p):
    t = node.attrib.get("type")
    int_ior, ext_ior = _ior(x, p, "int_ior", 1.5046), _ior(x, p, "ext_ior", 1.000277)
    sr, st = x.color(p, "specular_reflectance"), x.color(p, "specular_transmittance")
    if t == "dielectric" and sr in (None, 1.0) and st in (None, 1.0):
        return {"type": "glass", "ior": int_ior / ext_ior}  # only the ratio matters: the interface
    out = {"type": t, "int_ior": int_ior, "ext_ior": ext_ior}
    for key, v in (("specular_reflectance", sr), ("specular_transmittance", st)):
        if v is not None:
            out[key] = v
    if t == "roughdielectric":
        _rough(x, p, out)
    return out


def _plastic(x, node, p):
    t = node.attrib.get("type")
    out = {"type": t, "diffuse_reflectance": x.color(p, "diffuse_reflectance", 0.5)}
    v = x.color(p, "specular_reflectance")
    if v is not None:
        out["specular_reflectance"] = v
    for key in ("int_ior", "ext_ior"):
        v = _ior(x, p, key, None)
        if v is not None:
            out[key] = v
    nl = x.number(p, "nonlinear", None, ("boolean",))
    if nl is not None:
        out["nonlinear"] = nl
    if t == "roughplastic":
        _rough(x, p, out)
    return out


# ---- shapes: (x, node, props) -> the shape before its to_world, material and emission;
# wrappers get the shape's index and the instance's transform too


def _mesh(x, node, p):
    out = {"type": "mesh", "file": x.file(node, p)}
    _mesh_flags(x, p, out)
    return out


def _serialized(x, node, p):
    path = x.file(node, p)
    k = x.number(p, "shape_index", 0, ("integer",))
    out = {"type": "mesh", "file": _serialized_mesh(x, node, path, k)}
    _mesh_flags(x, p, out)
    return out


def _serialized_mesh(x, node, path, k):
    """The mesh `k` of a serialized file as a PLY file (in mesh_dir or the cache)."""
    try:
        mesh = ser.read_serialized(path, k)
    except (ser.SerializedError, OSError) as e:
        x.fail(node, f"{path}: {e}", "filename")
    if not len(mesh["faces"]):
        x.fail(node, f"{path}: mesh {k} holds no triangles", "filename")
    if x.mesh_dir is not None:
        stem = os.path.splitext(os.path.basename(path))[0]
        out, n = os.path.join(x.mesh_dir, f"{stem}-{k}.ply"), 0
        while any(o == out and m["source"] != (path, k) for o, m in x.serialized):
            n += 1  # another file's mesh of the same name and index (a/m.serialized, b/m...)
            out = os.path.join(x.mesh_dir, f"{stem}-{k}-{n}.ply")
    else:
        st = os.stat(path)
        h = hashlib.sha1(f"{path}|{k}|{st.st_mtime_ns}|{st.st_size}".encode()).hexdigest()[:16]
        base = os.environ.get(
            "VMLAB_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "vmlab")
        )
        os.makedirs(os.path.join(base, "serialized"), exist_ok=True)
        out = os.path.join(base, "serialized", f"{h}.ply")
    if mesh["face_normals"]:
        mesh = dict(mesh, normals=None)  # Mitsuba ignores the stored normals then
    x.serialized.append((out, dict(mesh, source=(path, k))))
    if x.mesh_dir is None and not os.path.isfile(out):
        ser.write_ply(out, mesh)
    return out


MESH_FLAGS = ("face_normals", "flip_normals", "flip_tex_coords")


def _mesh_flags(x, p, out):
    # the mesh keys of the scene format (shapes.SHAPE_KEYS["mesh"], docs/scene-format.md)
    for k in MESH_FLAGS:
        v = x.number(p, k, None, ("boolean",))
        if v is not None:
            out[k] = v


def _flip_normals(x, p, out):
    if x.number(p, "flip_normals", None, ("boolean",)):
        out["flip_normals"] = True


def _primitive(x, node, p):
    out = {"type": node.attrib.get("type")}
    _flip_normals(x, p, out)
    return out


def _cylinder(x, node, p):
    out = {"type": "cylinder"}
    for k in ("p0", "p1"):
        v = p.pop(k, None)
        if v is not None:
            out[k] = x.value(v, ("point", "vector"))
    r = x.number(p, "radius")
    if r is not None:
        out["radius"] = r
    _flip_normals(x, p, out)
    return out


def _sphere(x, node, p):
    out = {"type": "sphere"}
    c = p.pop("center", None)
    out["center"] = x.value(c, ("point", "vector")) if c is not None else [0.0, 0.0, 0.0]
    out["radius"] = x.number(p, "radius", 1.0)
    if x.number(p, "flip_normals", None, ("boolean",)):
        x.warn(node, "flip_normals on a sphere is not supported: dropped")
    return out


def _instance(x, node, p, index, instance_ops):
    groups = p.pop("#shapegroup", [])
    if len(groups) != 1:
        x.fail(node, 'an instance needs exactly one <ref id="..."/> to a shapegroup')
    ops = x.pop_transform(p) + (instance_ops or [])
    x.leftover(node, p)
    for j, s in enumerate(c for c in groups[0].children if c.tag == "shape"):
        x.shape(s, f"{index}-{groups[0].attrib.get('id', 'group')}-{j}", ops)


def _shapegroup(x, node, p, index, instance_ops):
    pass  # its shapes are translated through each instance


def area_emission(x, node):
    """A shape's nested area emitter -> its `emission`."""
    p = x.props(node)
    rad = x.color(p, "radiance", 1.0, emitter=True)
    if isinstance(rad, (str, dict)):
        x.fail(node, 'textured area emission is not supported; give <rgb name="radiance">')
    s = x.emitter_scale(node, p)
    x.leftover(node, p)
    return [c * s for c in (rad if isinstance(rad, list) else [rad] * 3)]


# ---- emitters: (x, node, props, scale, to_world operations) -> the light


def _matrix(node, ops):
    return parse_transform(Fields(node.where()), ops, "to_world")


def _scaled(x, node, v, scale):
    if isinstance(v, (str, dict)):
        x.fail(node, f"a textured {node.attrib.get('type')} emitter is not supported; give <rgb>")
    return [c * scale for c in (v if isinstance(v, list) else [v] * 3)]


def _point(x, node, p, scale, ops):
    out = {
        "type": "point",
        "intensity": _scaled(x, node, x.color(p, "intensity", 1.0, emitter=True), scale),
    }
    c = p.pop("position", None)
    if c is not None:
        out["position"] = x.value(c, ("point", "vector"))
        if ops:
            out["to_world"] = ops
    elif ops:  # Mitsuba's point light sits at to_world's origin
        out["position"] = [float(v) for v in _matrix(node, ops)[:3, 3]]
    else:
        out["position"] = [0.0, 0.0, 0.0]
    return out


def _directional(x, node, p, scale, ops):
    irradiance = _scaled(x, node, x.color(p, "irradiance", 1.0, emitter=True), scale)
    out = {"type": "directional", "irradiance": irradiance}
    c = p.pop("direction", None)
    if c is not None:
        out["direction"] = x.value(c, ("vector", "point"))
    else:
        out["direction"] = [float(v) for v in apply_vectors(_matrix(node, ops), [0.0, 0.0, 1.0])]
    return out


def _constant(x, node, p, scale, ops):
    return {
        "type": "background",
        "radiance": _scaled(x, node, x.color(p, "radiance", 1.0, emitter=True), scale),
    }


def _spot(x, node, p, scale, ops):
    out = {
        "type": "spot",
        "intensity": _scaled(x, node, x.color(p, "intensity", 1.0, emitter=True), scale),
    }
    for k in ("cutoff_angle", "beam_width"):
        v = x.number(p, k)
        if v is not None:
            out[k] = v
    out["to_world"] = ops or [{"scale": 1.0}]  # Mitsuba's default: at the origin, along +z
    texture = p.pop("texture", None)
    if texture is not None:
        x.warn(texture, "a projected spot texture is not supported: dropped")
    return out


def _envmap(x, node, p, scale, ops):
    out = {"type": "envmap", "filename": x.file(node, p)}
    if scale != 1.0:
        out["scale"] = scale
    if ops:
        out["to_world"] = ops
    return out


# ---- sensors: (x, node, props) -> (camera, film); the film: (x, node, props) -> [film]

FILM_ENCODINGS = (
    "pixel_format",
    "component_format",
    "file_format",
    "banner",
    "high_quality_edges",
    "tonemap_method",
    "gamma",
    "exposure",
    "attach_log",
    "sample_border",
)


def _perspective(x, node, p):
    cam = {}
    fov = x.number(p, "fov")
    fl = x.number(p, "focal_length", None, ("string", "float"))
    axis = x.number(p, "fov_axis", None, ("string",))
    if fov is not None and fl is not None:
        x.fail(node, "give fov or focal_length, not both")
    if fl is not None:  # 35 mm film equivalent: the diagonal field of view (Mitsuba's parse_fov)
        mm = float(str(fl).replace("mm", ""))
        fov, axis = math.degrees(2 * math.atan(math.hypot(36, 24) / (2 * mm))), "diagonal"
    if fov is None:  # Mitsuba: 50 mm
        fov, axis = math.degrees(2 * math.atan(math.hypot(36, 24) / 100)), "diagonal"
    cam["fov"] = fov
    if axis is not None and axis != "x":
        cam["fov_axis"] = axis
    ops = x.pop_transform(p)
    cam["to_world"] = ops or [{"scale": 1.0}]
    # the clip planes the file gives (depths along the viewing axis, Mitsuba's rule 0 < near < far
    # with its defaults 0.01 and 1e4); absent, vmlab clips nothing (Mitsuba's defaults differ only
    # for surfaces within 0.01 of the camera or beyond 1e4)
    near, far = x.number(p, "near_clip"), x.number(p, "far_clip")
    if near is not None and near <= 0:
        x.fail(node, f"near_clip must be greater than zero, got {near}", "near_clip")
    if (1e-2 if near is None else near) >= (1e4 if far is None else far):
        x.fail(node, f"near_clip must be smaller than far_clip ({near} >= {far})", "near_clip")
    if near is not None:
        cam["near_clip"] = near
    if far is not None:
        cam["far_clip"] = far
    p.pop("#sampler", None)  # sample counts are --iterations / --time in vmlab
    # no <film>: Mitsuba 3 makes a default hdrfilm, whose filter is its gaussian (the resolution
    # stays --resolution's)
    film = {"rfilter": {"type": "gaussian"}}
    for f in p.pop("#film", []):
        film = x.film(f)
    return cam, film


def _thinlens(x, node, p):
    """Mitsuba 3's thinlens: aperture_radius required (0 is Mitsuba's epsilon, a pinhole here),
    focus_distance by default far_clip (Mitsuba's ProjectiveCamera)."""
    radius, focus = x.number(p, "aperture_radius"), x.number(p, "focus_distance")
    if radius is None:
        x.fail(node, "thinlens needs aperture_radius (Mitsuba 3 has no default)", "aperture_radius")
    if radius < 0:
        x.fail(node, f"aperture_radius must be >= 0, got {radius}", "aperture_radius")
    cam, film = _perspective(x, node, p)
    if focus is not None and focus <= 0:
        x.fail(node, f"focus_distance must be greater than zero, got {focus}", "focus_distance")
    cam["aperture_radius"] = radius
    cam["focus_distance"] = focus if focus is not None else cam.get("far_clip", 1e4)
    return cam, film


def _film(x, node, p):
    out = {
        "width": x.number(p, "width", 768, ("integer",)),
        "height": x.number(p, "height", 576, ("integer",)),
    }
    filters = p.pop("#rfilter", [])
    for extra in filters[1:]:
        x.warn(extra, "a second <rfilter>: ignored (the first is used)")
    # no <rfilter>: hdrfilm's default, Mitsuba 3's gaussian (src/render/film.cpp)
    out["rfilter"] = x.rfilter(filters[0]) if filters else {"type": "gaussian"}
    if x.number(p, "sample_border", False, ("boolean",)):
        x.warn(node, "sample_border ignored: vmlab samples the image only")
    for k in FILM_ENCODINGS:
        p.pop(k, None)  # output encodings: vmlab writes EXR/PNG of its own choice
    return out


# ---- reconstruction filters: (x, node, props) -> the [film] rfilter's keys after `type`


def _box(x, node, p):
    return {}


def _tent(x, node, p):
    r = x.number(p, "radius", None)
    return {} if r is None else {"radius": r}


def _gaussian(x, node, p):
    s = x.number(p, "stddev", None)
    return {} if s is None else {"stddev": s}


# ---- integrators: (x, node, props) -> [integrator] (its leftovers its own)

ESTIMATOR_CHOICES = (
    "rr_depth",
    "strict_normals",
    "samples_per_pass",
    "light_image",
    "max_rr_depth",
)


def _integrator(x, node, p):
    depth = x.number(p, "max_depth", -1, ("integer",))
    hide = x.number(p, "hide_emitters", False, ("boolean",))
    if hide:
        x.warn(node, "hide_emitters = true is not supported: emitters seen directly are rendered")
    for k in ESTIMATOR_CHOICES:
        p.pop(k, None)  # the estimator's own choices, not the scene's
    x.leftover(node, p)
    if depth < 0:
        x.warn(
            node, "max_depth -1 (unlimited) is not available: vmlab's --max-length default applies"
        )
        return {}
    if depth == 0:
        x.fail(node, "max_depth 0 renders nothing; give a depth >= 1", "max_depth")
    return {"max_depth": depth}


# The translation table, in docs/mitsuba-import.md's order. `becomes` is that file's text.
TABLE = (
    Plugin(
        "shape",
        ("obj", "ply"),
        _mesh,
        "`mesh` (file path); `face_normals`, `flip_normals`, `flip_tex_coords` passed on (the "
        "mesh's keys: vertex normals shade, UVs drive textures)",
        ("filename", *MESH_FLAGS, "to_world"),
    ),
    Plugin(
        "shape",
        ("serialized",),
        _serialized,
        "`mesh` of a PLY file, read from Mitsuba's published layout (below); `vmlab convert` "
        "writes the PLY beside the TOML, a direct load into the cache folder",
        ("filename", "shape_index", *MESH_FLAGS, "to_world"),
    ),
    Plugin(
        "shape",
        ("rectangle", "cube", "disk"),
        _primitive,
        "the same primitive",
        ("flip_normals", "to_world"),
    ),
    Plugin(
        "shape",
        ("cylinder",),
        _cylinder,
        "`cylinder`",
        ("p0", "p1", "radius", "flip_normals", "to_world"),
    ),
    Plugin(
        "shape",
        ("sphere",),
        _sphere,
        "vmlab's analytic sphere; `to_world` a similarity (rotation, uniform scale, "
        "translation); `flip_normals` warned",
        ("center", "radius", "to_world"),
        ignored=("flip_normals",),
    ),
    Plugin(
        "shape",
        ("instance",),
        _instance,
        "flattened: each shape of its `shapegroup` (a nested `<ref>`) with `to_world` = "
        "the instance's after its own",
        ("to_world",),
        wrapper=True,
    ),
    Plugin(
        "shape",
        ("shapegroup",),
        _shapegroup,
        "nothing by itself: its shapes come through each `instance`",
        wrapper=True,
    ),
    Plugin(
        "bsdf",
        ("diffuse",),
        _diffuse,
        "`diffuse`, `albedo = reflectance` (default 0.5)",
        ("reflectance",),
    ),
    Plugin(
        "bsdf",
        ("roughdiffuse",),
        _roughdiffuse,
        "warned: Lambertian `diffuse` (Oren-Nayar's roughness dropped)",
        ("reflectance",),
        ignored=("alpha", "use_fast_approx"),
    ),
    Plugin(
        "bsdf",
        ("conductor",),
        _conductor,
        "with no `eta`/`k` and `material` none (the default): `mirror`, `reflectance = "
        "specular_reflectance`; otherwise `conductor`",
        CONDUCTOR,
    ),
    Plugin(
        "bsdf",
        ("roughconductor",),
        _conductor,
        "`roughconductor` (`distribution` beckmann or ggx; another is warned, beckmann)",
        CONDUCTOR + ROUGH,
    ),
    Plugin(
        "bsdf",
        ("dielectric",),
        _dielectric,
        "with unit specular reflectance and transmittance: `glass`, `ior = int_ior / ext_ior` "
        "(only the ratio matters at the interface); otherwise `dielectric`. IORs are numbers or "
        "Mitsuba's named IORs (vacuum, air, water, bk7, diamond, ... the 23 of its table)",
        DIELECTRIC,
    ),
    Plugin("bsdf", ("thindielectric",), _dielectric, "`thindielectric`", DIELECTRIC),
    Plugin("bsdf", ("roughdielectric",), _dielectric, "`roughdielectric`", DIELECTRIC + ROUGH),
    Plugin("bsdf", ("plastic",), _plastic, "`plastic`", PLASTIC),
    Plugin("bsdf", ("roughplastic",), _plastic, "`roughplastic`", PLASTIC + ROUGH),
    Plugin(
        "bsdf",
        ("phong",),
        _phong,
        "(0.x) `glossy`: vmlab's normalised modified Phong is the same model (0.x defaults "
        "0.5, 0.2, 30)",
        ("diffuse_reflectance", "specular_reflectance", "exponent"),
    ),
    Plugin(
        "bsdf",
        ("twosided",),
        _twosided,
        "of one BSDF: that BSDF, two-sided; of two: `twosided`, `bsdf` = front, `back` = back",
        wrapper=True,
    ),
    Plugin(
        "bsdf",
        ("mask",),
        _mask,
        "the nested BSDF with its `opacity` (a number or a texture, as a float texture reads it: "
        "the luminance; default 0.5): with that probability the BSDF, else the ray passes on "
        "unchanged (docs/scene-format.md)",
        ("opacity",),
        wrapper=True,
    ),
    Plugin(
        "bsdf",
        ("normalmap",),
        _normalmap,
        "the nested BSDF with `normalmap` = the texture (its rgb mapped by 2 rgb - 1 into the "
        "shading frame, Mitsuba's flip of invalid normals and shadowing term); around a twosided "
        "warned (read as twosided around the map); `flip_invalid_normals` or "
        "`use_shadowing_function` false warned (true used)",
        ("normalmap", *MAP_FLAGS),
        wrapper=True,
    ),
    Plugin(
        "bsdf",
        ("bumpmap",),
        _bumpmap,
        "the nested BSDF with `bumpmap` = {texture, scale}: the bitmap's height gradient "
        "(bilinear) perturbs dp/du, dp/dv and the shading normal; around a twosided and the "
        "two flags false warned, as for normalmap",
        ("scale", *MAP_FLAGS),
        wrapper=True,
    ),
    Plugin(
        "bsdf",
        tuple(WRAPPED),
        _wrapped,
        "warned: the nested BSDF, the wrapper's own parameters dropped with it (coating; "
        "blend: its first BSDF)",
        wrapper=True,
    ),
    Plugin(
        "bsdf",
        ("null",),
        _null,
        "no material: the shape is dropped (invisible); with an emitter a `black` surface that "
        "emits",
    ),
    Plugin(
        "texture",
        ("bitmap",),
        _bitmap,
        "`bitmap`: `filter_type` bilinear or nearest (others warned as bilinear), `wrap_mode` "
        "repeat, mirror, clamp; 0.x `gamma` and `uscale`/`vscale`/`uoffset`/`voffset`; `to_uv` "
        "its scale, translate and a `matrix` that scales and translates u and v apart (another "
        "operation is warned)",
        ("filename", "raw", "gamma", "filter_type", "wrap_mode", *UV),
    ),
    Plugin(
        "texture",
        ("checkerboard",),
        _checkerboard,
        "`checkerboard`; `color0`, `color1` colours as reflectances (spectra: below)",
        ("color0", "color1", *UV),
    ),
    Plugin(
        "emitter",
        ("area",),
        area_emission,
        "(in a shape) the shape's `emission` (radiance, times a 0.x file's scale; a `<spectrum>` "
        "as an emitter's, below); textured radiance: error",
        ("radiance", "scale"),
    ),
    Plugin(
        "emitter",
        ("point",),
        _point,
        "`point`: `position` (or `to_world`'s origin), `intensity` (times a 0.x file's scale)",
        ("intensity", "position", "scale", "to_world"),
    ),
    Plugin(
        "emitter",
        ("spot",),
        _spot,
        "`spot`, `intensity` (times a 0.x file's scale); no `to_world`: at the origin along "
        "+z (Mitsuba's default); a projected `texture` warned",
        ("intensity", "cutoff_angle", "beam_width", "scale", "to_world"),
        ignored=("texture",),
    ),
    Plugin(
        "emitter",
        ("directional",),
        _directional,
        "`directional`: `direction` (or `to_world`'s +z), `irradiance` (times a 0.x file's scale)",
        ("irradiance", "direction", "scale", "to_world"),
    ),
    Plugin(
        "emitter",
        ("constant",),
        _constant,
        "`background`, `radiance` (times a 0.x file's scale)",
        ("radiance", "scale"),
        ignored=("to_world",),
    ),
    Plugin(
        "emitter",
        ("envmap",),
        _envmap,
        "`envmap`, its `scale` (in a file of any version)",
        ("filename", "scale", "to_world"),
    ),
    Plugin(
        "sensor",
        ("perspective",),
        _perspective,
        "`[camera]`: `fov_axis` x, y, diagonal, smaller, larger; `focal_length` (35 mm "
        "equivalent) as the diagonal fov 2 atan(43.27 mm / 2f); neither: Mitsuba's 50 mm; "
        "`near_clip`, `far_clip` as given (depths along the viewing axis; absent: no clipping, "
        "where Mitsuba clips at 0.01 and 1e4); `<sampler>` ignored "
        "(samples are `--iterations`/`--time`); no `<film>`: Mitsuba's default film's `gaussian` "
        "filter",
        ("fov", "focal_length", "fov_axis", "to_world", "near_clip", "far_clip"),
    ),
    Plugin(
        "sensor",
        ("thinlens",),
        _thinlens,
        "`[camera]` as `perspective`, with `aperture_radius` (required; 0: a pinhole) and "
        "`focus_distance` (default `far_clip`, else 1e4): depth of field on every algorithm",
        (
            "fov",
            "focal_length",
            "fov_axis",
            "to_world",
            "near_clip",
            "far_clip",
            "aperture_radius",
            "focus_distance",
        ),
    ),
    Plugin(
        "film",
        (ANY,),
        _film,
        "`[film]`: the render's resolution when `--resolution` is not given; its `<rfilter>` "
        "(below; none: Mitsuba's default, `gaussian`) as `rfilter`; `sample_border = true` "
        "warned (samples within the image only); the output encodings ignored: vmlab writes "
        "its own EXR/PNG",
        ("width", "height"),
        ignored=FILM_ENCODINGS,
    ),
    Plugin("rfilter", ("box",), _box, "`[film] rfilter`: the box, one pixel (vmlab's own filter)"),
    Plugin(
        "rfilter",
        ("tent",),
        _tent,
        "`[film] rfilter`: max(0, 1 - \\|x\\| / radius) (radius 1)",
        ("radius",),
    ),
    Plugin(
        "rfilter",
        ("gaussian",),
        _gaussian,
        "`[film] rfilter`: exp(-x^2 / (2 stddev^2)) less its value at the radius 4 stddev "
        "(stddev 0.5)",
        ("stddev",),
    ),
    Plugin(
        "integrator",
        (ANY,),
        _integrator,
        "`[integrator] max_depth`: `--max-length` when not given (both count path segments); "
        "-1 (unlimited; Mitsuba's default) warned: vmlab's default 10; `hide_emitters = true` "
        "warned, ignored; the estimator's own choices (`rr_depth` and the like) ignored; a "
        "nested integrator (0.x `adaptive`, `irrcache`) warned: the inner one read",
        ("max_depth", "hide_emitters"),
        ignored=ESTIMATOR_CHOICES,
    ),
)
_BY_TYPE = {(e.family, t): e for e in TABLE for t in e.types}

# docs/mitsuba-import.md's rows after a family's plugins: (what, becomes)
NOTES = {
    "shape": (
        (
            "nested `<bsdf>` or `<ref>`",
            "`material`; no BSDF: Mitsuba's default, a one-sided grey diffuse (0.5), black "
            "on a shape that emits",
        ),
        ('nested `<emitter type="area">`', "`emission`: the area emitter's (below)"),
        ("others (`hair`, `heightfield`, curves, ...)", "warned, dropped"),
    ),
    "bsdf": (("others (`principled`, `hair`, `measured`, ...)", "warned: a grey diffuse (0.5)"),),
    "texture": (("others", "warned: 0.5"),),
    "emitter": (
        ("others (`sun`, `sky`, `sunsky`, `projector`, ...)", "warned, dropped"),
        (
            "`scale` on any but `envmap`",
            "in a 0.x file read as Mitsuba 0.x read it (the radiance, intensity or irradiance "
            "times scale); in a 2.x or 3.x file an error, as Mitsuba 3 refuses the file (an "
            "unreferenced property; below)",
        ),
    ),
    "sensor": (("others", "error"),),
    "rfilter": (
        ("others (`mitchell`, `catmullrom`, `lanczos`: negative lobes)", "warned: the box"),
    ),
}
