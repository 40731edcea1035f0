"""Mitsuba scene XML (0.5/0.6 and 3.x) -> vmlab's TOML scene document.

`read_xml(path)` returns (doc, warnings): doc is the dict `format.build_scene` takes, with Mitsuba
3's plugin and parameter names (docs/mitsuba-import.md lists every plugin and parameter:
translated, warned or refused). Version 0.x files are upgraded to 3.x names as Mitsuba 3 does
(camelCase names to snake_case, <lookAt> to <lookat>). Every plugin reads its parameters from a
table and whatever is left is reported: nothing is dropped silently; strict=True makes each
warning an error. Errors name the file, line, element and attribute.
"""

import hashlib
import math
import os
import re
import xml.parsers.expat

from ..errors import VmlabError
from . import mitsuba_serialized as ser

# Mitsuba 3's named indices of refraction (its dielectric documentation's table)
IOR = {
    "vacuum": 1.0,
    "helium": 1.000036,
    "hydrogen": 1.000132,
    "air": 1.000277,
    "carbon dioxide": 1.00045,
    "water": 1.333,
    "acetone": 1.36,
    "ethanol": 1.361,
    "carbon tetrachloride": 1.461,
    "glycerol": 1.4729,
    "benzene": 1.501,
    "silicone oil": 1.52045,
    "bromine": 1.661,
    "water ice": 1.31,
    "fused quartz": 1.458,
    "pyrex": 1.47,
    "acrylic glass": 1.49,
    "polypropylene": 1.49,
    "bk7": 1.5046,
    "sodium chloride": 1.544,
    "amber": 1.55,
    "pet": 1.575,
    "diamond": 2.419,
}
VALUE_TAGS = {
    "float",
    "integer",
    "boolean",
    "string",
    "rgb",
    "srgb",
    "spectrum",
    "point",
    "vector",
    "transform",
    "texture",
    "blackbody",
}
COLOR_TAGS = {"rgb", "srgb", "spectrum", "float", "integer"}


class Node:
    __slots__ = ("tag", "attrib", "children", "file", "line")

    def __init__(self, tag, attrib, file, line):
        self.tag, self.attrib, self.children, self.file, self.line = (
            tag,
            dict(attrib),
            [],
            file,
            line,
        )

    def where(self):
        what = " ".join(
            f'{k}="{self.attrib[k]}"' for k in ("type", "name", "id") if k in self.attrib
        )
        return f"{self.file}:{self.line}: <{self.tag}{' ' + what if what else ''}>"


def parse_file(path):
    """The XML file as a tree of Nodes (expat, so every element keeps its line number)."""
    if not os.path.isfile(path):
        raise VmlabError(f"{path}: scene file not found")
    stack, root = [], []
    p = xml.parsers.expat.ParserCreate()

    def start(tag, attrib):
        n = Node(tag, attrib, path, p.CurrentLineNumber)
        (stack[-1].children if stack else root).append(n)
        stack.append(n)

    p.StartElementHandler = start
    p.EndElementHandler = lambda tag: stack.pop()
    try:
        with open(path, "rb") as f:
            p.ParseFile(f)
    except xml.parsers.expat.ExpatError as e:
        raise VmlabError(
            f"{path}:{e.lineno}: malformed XML: {xml.parsers.expat.ErrorString(e.code)} "
            f"(column {e.offset + 1})"
        ) from None
    return root[0]


def _snake(name):
    """Mitsuba 3's upgrade of 0.x names: camelCase -> snake_case (intIOR -> int_ior, toWorld ->
    to_world)."""
    return re.sub(r"([a-z0-9])([A-Z])", r"\1_\2", name).lower()


def _version(node):
    v = node.attrib.get("version", "3.0.0")
    try:
        return tuple(int(x) for x in v.split("."))
    except ValueError:
        raise VmlabError(
            f"{node.where()}: attribute 'version': expected MAJOR.MINOR.PATCH, got {v!r}"
        ) from None


def _upgrade(node):
    """Version 0.x -> 3.x names, in place (what Mitsuba 3's parser does for version < 2)."""
    if node.tag == "lookAt":
        node.tag = "lookat"
    if "name" in node.attrib:
        node.attrib["name"] = _snake(node.attrib["name"])
    for c in node.children:
        _upgrade(c)


class Importer:
    def __init__(self, path, defines=None, strict=False, mesh_dir=None):
        self.path = os.path.abspath(os.fspath(path))
        self.defines = {k: str(v) for k, v in (defines or {}).items()}
        self.used = set()
        self.strict = strict
        self.mesh_dir = mesh_dir  # where serialized meshes become PLY files (None: the cache)
        self.warnings = []
        self.ids = {}
        self.materials, self.textures, self.shapes, self.lights = {}, {}, [], []
        self._bsdf_names = {}  # id(node) -> material name
        self.serialized = []  # (PLY path, decoded mesh): written by convert beside the TOML

    # ---- reporting
    def warn(self, node, msg):
        text = f"{node.where()}: {msg}"
        if self.strict:
            raise VmlabError(text + " (an error under --strict)")
        self.warnings.append(text)

    def fail(self, node, msg, attr=None):
        raise VmlabError(f"{node.where()}: {'attribute ' + repr(attr) + ': ' if attr else ''}{msg}")

    # ---- tree: includes, defaults, $substitution, ids
    def load(self):
        root = self._expand_file(self.path, [])
        for k in self.defines:
            if k not in self.used:
                raise VmlabError(
                    f"-D {k}: the scene {self.path} has no parameter ${k} "
                    f"(defined: {', '.join(sorted(self.used)) or 'none'})"
                )
        self._collect_ids(root)
        return root

    def _expand_file(self, path, chain):
        if path in chain:
            raise VmlabError(f"{chain[-1]}: include cycle: {' -> '.join(chain + [path])}")
        root = parse_file(path)
        if root.tag != "scene":
            raise VmlabError(f"{root.where()}: the root element must be <scene>")
        if _version(root) < (2, 0, 0):
            _upgrade(root)
        params = self.defines.copy()
        for c in root.children:  # defaults first, as Mitsuba reads them before the rest
            if c.tag == "default":
                if "name" not in c.attrib or "value" not in c.attrib:
                    self.fail(c, "needs attributes name and value")
                params.setdefault(c.attrib["name"], c.attrib["value"])
                if c.attrib["name"] in self.defines:
                    self.used.add(c.attrib["name"])
        self._substitute(root, params)
        out = []
        for c in root.children:
            if c.tag == "default":
                continue
            if c.tag == "include":
                rel = c.attrib.get("filename") or self.fail(c, "missing", "filename")
                inc = self._resolve(c, rel, "filename", path)
                out += self._expand_file(inc, chain + [path]).children
            else:
                out.append(c)
        root.children = out
        return root

    def _substitute(self, node, params):
        for k, v in node.attrib.items():
            if "$" in v:

                def sub(m, k=k):
                    name = m.group(1)
                    if name not in params:
                        self.fail(
                            node,
                            f'${name} is not defined (add <default name="{name}" value="..."/> '
                            f"or -D {name}=VALUE)",
                            k,
                        )
                    self.used.add(name)
                    return params[name]

                node.attrib[k] = re.sub(r"\$([A-Za-z_][A-Za-z0-9_]*)", sub, v)
        for c in node.children:
            if c.tag != "default":
                self._substitute(c, params)

    def _collect_ids(self, node):
        for c in node.children:
            if "id" in c.attrib and c.tag != "ref":
                if c.attrib["id"] in self.ids:
                    self.fail(
                        c,
                        f"id {c.attrib['id']!r} defined twice "
                        f"(first at {self.ids[c.attrib['id']].where()})",
                        "id",
                    )
                self.ids[c.attrib["id"]] = c
            if c.tag == "alias":
                self.ids[c.attrib.get("as", "")] = self._ref(c, c.attrib.get("id"))
            self._collect_ids(c)

    def _ref(self, node, rid, tags=None):
        if rid not in self.ids:
            self.fail(
                node,
                f"undefined reference {rid!r}; defined ids: "
                f"{', '.join(sorted(self.ids)) or 'none'}",
                "id",
            )
        target = self.ids[rid]
        if tags and target.tag not in tags:
            self.fail(node, f"id {rid!r} is a <{target.tag}>, expected {' or '.join(tags)}", "id")
        return target

    def _resolve(self, node, rel, attr, base=None):
        """A file named in the scene: relative to the file that names it, then to the main scene."""
        for d in (os.path.dirname(base or node.file), os.path.dirname(self.path)):
            p = rel if os.path.isabs(rel) else os.path.join(d, rel)
            if os.path.isfile(p):
                return os.path.abspath(p)
        self.fail(node, f"file not found: {rel}", attr)

    # ---- properties of one plugin
    def props(self, node):
        """name -> child node for the plugin's parameters; nested plugins (and refs to them) listed
        by tag under '#bsdf', '#emitter', ... in file order."""
        out = {}
        for c in node.children:
            name = c.attrib.get("name")
            if c.tag == "ref":
                target = self._ref(c, c.attrib.get("id"))
                if name and (target.tag == "texture" or name in ("interior", "exterior")):
                    out[name] = target
                else:
                    out.setdefault("#" + target.tag, []).append(target)
            elif c.tag in VALUE_TAGS and name:
                out[name] = c
            else:
                out.setdefault("#" + c.tag, []).append(c)
        return out

    def leftover(self, node, p, what="dropped"):
        for k, c in p.items():
            if k.startswith("#"):
                for n in c:
                    self.warn(
                        n,
                        f'not supported inside <{node.tag} type="{node.attrib.get("type")}">: '
                        f"{what}",
                    )
            else:
                self.warn(
                    c,
                    f'parameter {k!r} of <{node.tag} type="{node.attrib.get("type")}"> is not '
                    f"supported: {what}",
                )

    def value(self, c, kind=None):
        """A scalar, vector, colour or transform property as a Python value."""
        tag = c.tag
        if kind and tag not in kind:
            self.fail(c, f"expected {' or '.join('<' + k + '>' for k in kind)}, got <{tag}>")
        a = c.attrib
        try:
            if tag == "float":
                return float(a["value"])
            if tag == "integer":
                return int(a["value"])
            if tag == "boolean":
                v = a["value"].strip().lower()
                if v not in ("true", "false"):
                    raise ValueError
                return v == "true"
            if tag == "string":
                return a["value"]
            if tag in ("point", "vector"):
                if "value" in a:
                    return self._numbers(c, a["value"], 3)
                return [float(a.get(k, 0.0)) for k in "xyz"]
            if tag in ("rgb", "srgb"):
                v = a["value"].strip()
                rgb = _hex(v) if v.startswith("#") else self._numbers(c, v, (1, 3))
                rgb = rgb * 3 if len(rgb) == 1 else rgb
                return [_srgb_to_linear(x) for x in rgb] if tag == "srgb" else rgb
            if tag == "spectrum":
                if "filename" in a:
                    self.fail(c, "spectra from files are not supported; give <rgb>", "filename")
                v = a["value"]
                if ":" in v:
                    vals = [float(p.split(":")[1]) for p in v.replace(",", " ").split()]
                    self.warn(
                        c,
                        "a sampled spectrum is rendered as its mean (grey); give <rgb> for colour",
                    )
                    return sum(vals) / len(vals)
                return float(v)
            if tag == "transform":
                return self.transform(c)
            if tag == "blackbody":
                self.fail(c, "blackbody spectra are not supported; give <rgb>")
        except KeyError as e:
            self.fail(c, "missing", e.args[0])
        except (ValueError, IndexError):
            self.fail(c, f"expected a {tag} value, got {a.get('value')!r}", "value")
        self.fail(c, f"<{tag}> is not a value")

    def _numbers(self, c, text, n):
        vals = [float(x) for x in text.replace(",", " ").split()]
        if len(vals) not in ((n,) if isinstance(n, int) else n):
            raise ValueError
        return vals

    def transform(self, node):
        """<transform> children -> the TOML operation list of transform.py (same composition
        order)."""
        ops = []
        for c in node.children:
            a = c.attrib
            try:
                if c.tag == "translate":
                    v = (
                        self._numbers(c, a["value"], 3)
                        if "value" in a
                        else [float(a.get(k, 0)) for k in "xyz"]
                    )
                    ops.append({"translate": v})
                elif c.tag == "scale":
                    if "value" in a:
                        v = self._numbers(c, a["value"], (1, 3))
                        v = v[0] if len(v) == 1 else v
                    else:
                        v = [float(a.get(k, 1)) for k in "xyz"]
                    ops.append({"scale": v})
                elif c.tag == "rotate":
                    axis = (
                        self._numbers(c, a["value"], 3)
                        if "value" in a
                        else [float(a.get(k, 0)) for k in "xyz"]
                    )
                    ops.append({"rotate": {"axis": axis, "angle": float(a["angle"])}})
                elif c.tag == "matrix":
                    m = self._numbers(c, a["value"], (9, 16))
                    if len(m) == 9:
                        m = m[:3] + [0] + m[3:6] + [0] + m[6:] + [0, 0, 0, 0, 1]
                    ops.append({"matrix": [m[0:4], m[4:8], m[8:12], m[12:16]]})
                elif c.tag == "lookat":
                    ops.append(
                        {
                            "lookat": {
                                "origin": self._numbers(c, a["origin"], 3),
                                "target": self._numbers(c, a["target"], 3),
                                "up": self._numbers(c, a.get("up", "0, 1, 0"), 3),
                            }
                        }
                    )
                else:
                    self.fail(
                        c,
                        "unknown transform operation; allowed: translate, scale, rotate, matrix, "
                        "lookat",
                    )
            except KeyError as e:
                self.fail(c, "missing", e.args[0])
            except ValueError:
                self.fail(c, f"expected numbers, got {a!r}")
        return ops

    def color(self, p, name, default=None, parent=None):
        """A colour/number parameter, or a texture table (inline or the name of [textures.NAME])."""
        c = p.pop(name, None)
        if c is None:
            return default
        if c.tag == "ref":
            c = self._ref(c, c.attrib.get("id"), ("texture",))
        if c.tag == "texture":
            return self.texture(c)
        v = self.value(c, COLOR_TAGS)
        if isinstance(v, list) and len(set(v)) == 1:
            return v[0]
        return v

    def number(self, p, name, default=None, kind=("float", "integer")):
        c = p.pop(name, None)
        return default if c is None else self.value(c, kind)

    # ---- textures
    def texture(self, node):
        t = node.attrib.get("type")
        if "id" in node.attrib and node.attrib["id"] in self.textures:
            return node.attrib["id"]
        p = self.props(node)
        out = {"type": t}
        if t == "bitmap":
            fn = p.pop("filename", None)
            if fn is None:
                self.fail(node, 'missing <string name="filename">')
            out["filename"] = self._resolve(fn, self.value(fn, ("string",)), "value")
            raw = self.number(p, "raw", None, ("boolean",))
            gamma = self.number(p, "gamma", None)  # 0.x: -1 sRGB, 1 linear
            if gamma is not None:
                raw = gamma == 1.0
                if gamma not in (-1.0, 1.0, 2.2):
                    self.warn(node, f"gamma {gamma}: decoded as sRGB")
            if raw is not None:
                out["raw"] = raw
            ft = self.number(p, "filter_type", None, ("string",))
            if ft is not None:
                if ft not in ("bilinear", "nearest"):
                    self.warn(node, f"filter_type {ft!r}: bilinear used")
                    ft = "bilinear"
                out["filter_type"] = ft
            wm = self.number(p, "wrap_mode", None, ("string",))
            if wm is not None:
                wm = {"zero": "clamp", "one": "clamp"}.get(wm, wm)
                if wm not in ("repeat", "mirror", "clamp"):
                    self.fail(
                        p.get("wrap_mode", node),
                        f"wrap_mode {wm!r}; allowed: repeat, mirror, clamp",
                    )
                out["wrap_mode"] = wm
        elif t == "checkerboard":
            for k in ("color0", "color1"):
                v = self.color(p, k)
                if v is not None:
                    out[k] = v
        else:
            self.warn(
                node,
                f"texture type {t!r} is not supported: a grey 0.5 used; allowed: bitmap, "
                "checkerboard",
            )
            return 0.5
        uv = self._to_uv(node, p)
        if uv:
            out["to_uv"] = uv
        self.leftover(node, p)
        if "id" in node.attrib:
            self.textures[node.attrib["id"]] = out
            return node.attrib["id"]
        return out

    def _to_uv(self, node, p):
        su, sv, ou, ov = (
            self.number(p, k, d)
            for k, d in (("uscale", 1.0), ("vscale", 1.0), ("uoffset", 0.0), ("voffset", 0.0))
        )
        tr = p.pop("to_uv", None)
        if tr is not None:
            for op in self.value(tr, ("transform",)):
                ((k, v),) = op.items()
                if k == "scale":
                    v = [v, v, v] if not isinstance(v, list) else v
                    su, sv, ou, ov = su * v[0], sv * v[1], ou * v[0], ov * v[1]
                elif k == "translate":
                    ou, ov = ou + v[0], ov + v[1]
                else:
                    self.warn(
                        tr,
                        f"to_uv operation {k!r} is not supported (only scale and translate): "
                        "dropped",
                    )
        if (su, sv, ou, ov) == (1.0, 1.0, 0.0, 0.0):
            return None
        return {"scale": [su, sv], "offset": [ou, ov]}

    # ---- BSDFs
    def material(self, node, hint, two_sided=False):
        """The name of the [materials.NAME] a <bsdf> (or ref) becomes; None for a null BSDF."""
        if node.tag == "ref":
            node = self._ref(node, node.attrib.get("id"), ("bsdf",))
        key = id(node)
        if key not in self._bsdf_names:
            name = node.attrib.get("id") or hint
            base, i = name, 2
            while name in self.materials:
                name, i = f"{base}-{i}", i + 1
            m = self.bsdf(node, two_sided)
            if m is None:
                self._bsdf_names[key] = None
                return None
            self.materials[name] = m
            self._bsdf_names[key] = name
        return self._bsdf_names[key]

    def bsdf(self, node, two_sided):

        t = node.attrib.get("type")
        p = self.props(node)
        if t == "twosided":
            inner = p.pop("#bsdf", []) + p.pop("#ref", [])
            self.leftover(node, p)
            if len(inner) == 1:
                return self.bsdf(inner[0], two_sided=True)
            if len(inner) == 2:
                # each side is one face of the twosided pair: no sidedness of its own
                front = self.material(inner[0], f"{node.attrib.get('id', 'twosided')}-front", True)
                back = self.material(inner[1], f"{node.attrib.get('id', 'twosided')}-back", True)
                return {"type": "twosided", "bsdf": front, "back": back}
            self.fail(node, f"twosided takes one or two nested <bsdf>, got {len(inner)}")
        if t in ("mask", "bumpmap", "normalmap", "blendbsdf", "coating", "roughcoating"):
            inner = p.get("#bsdf", [])
            if not inner:
                self.fail(node, f"{t} without a nested <bsdf>")
            what = {
                "mask": "its opacity ignored (opaque)",
                "bumpmap": "the bump map ignored",
                "normalmap": "the normal map ignored",
                "blendbsdf": "rendered as its first nested BSDF",
                "coating": "the coating layer dropped",
                "roughcoating": "the coating layer dropped",
            }[t]
            self.warn(node, f"bsdf {t!r} is not supported: {what}")
            return self.bsdf(inner[0], two_sided)
        if t == "null":
            self.leftover(node, p)
            return None
        out = self._bsdf_params(node, t, p)
        if out is None:
            self.warn(node, f"bsdf type {t!r} is not supported: a grey diffuse (0.5) used")
            out, p = {"type": "diffuse", "albedo": 0.5}, {}
        self.leftover(node, p)
        transmissive = out["type"] in ("glass", "dielectric", "thindielectric", "roughdielectric")
        if not two_sided and not transmissive and out["type"] != "twosided":
            out["two_sided"] = False  # the scene format's two_sided key (docs/scene-format.md)
        return out

    def _ior(self, p, name, default):
        c = p.pop(name, None)
        if c is None:
            return default
        if c.tag == "string":
            v = c.attrib.get("value", "").lower()
            if v not in IOR:
                self.fail(c, f"unknown named IOR {v!r}; allowed: {', '.join(IOR)}", "value")
            return IOR[v]
        return self.value(c, ("float", "integer"))

    def _rough(self, p, out):
        node = p.get("distribution")
        d = self.number(p, "distribution", None, ("string",))
        if d is not None:
            if d not in ("beckmann", "ggx"):
                self.warn(node, f"distribution {d!r} is not supported: beckmann used")
                d = "beckmann"
            out["distribution"] = d
        for k in ("alpha", "alpha_u", "alpha_v"):
            v = self.color(p, k)
            if v is not None:
                out[k] = v
        sv = self.number(p, "sample_visible", None, ("boolean",))
        if sv is not None:
            out["sample_visible"] = sv

    def _bsdf_params(self, node, t, p):
        if t in ("diffuse", "roughdiffuse"):
            if t == "roughdiffuse":
                self.warn(
                    node, "roughdiffuse (Oren-Nayar) is not supported: Lambertian diffuse used"
                )
                p.pop("alpha", None)
                p.pop("use_fast_approx", None)
            return {"type": "diffuse", "albedo": self.color(p, "reflectance", 0.5)}
        if (
            t == "phong"
        ):  # Mitsuba 0.x: the normalised modified Phong model, vmlab's `glossy` exactly
            return {
                "type": "glossy",
                "diffuse": self.color(p, "diffuse_reflectance", 0.5),
                "specular": self.color(p, "specular_reflectance", 0.2),
                "exponent": self.number(p, "exponent", 30.0),
            }
        if t in ("conductor", "roughconductor"):
            out = {"type": t}
            mat = self.number(p, "material", None, ("string",))
            eta, k = self.color(p, "eta"), self.color(p, "k")
            sr = self.color(p, "specular_reflectance")
            if t == "conductor" and mat in (None, "none") and eta is None and k is None:
                return {"type": "mirror", "reflectance": 1.0 if sr is None else sr}
            if mat is not None:
                out["material"] = mat
            for key, v in (("eta", eta), ("k", k), ("specular_reflectance", sr)):
                if v is not None:
                    out[key] = v
            if t == "roughconductor":
                self._rough(p, out)
            return out
        if t in ("dielectric", "thindielectric", "roughdielectric"):
            int_ior, ext_ior = self._ior(p, "int_ior", 1.5046), self._ior(p, "ext_ior", 1.000277)
            sr, st = self.color(p, "specular_reflectance"), self.color(p, "specular_transmittance")
            if t == "dielectric" and sr in (None, 1.0) and st in (None, 1.0):
                return {
                    "type": "glass",
                    "ior": int_ior / ext_ior,
                }  # only the ratio matters at the interface
            out = {"type": t, "int_ior": int_ior, "ext_ior": ext_ior}
            for key, v in (("specular_reflectance", sr), ("specular_transmittance", st)):
                if v is not None:
                    out[key] = v
            if t == "roughdielectric":
                self._rough(p, out)
            return out
        if t in ("plastic", "roughplastic"):
            out = {"type": t, "diffuse_reflectance": self.color(p, "diffuse_reflectance", 0.5)}
            for key in ("specular_reflectance",):
                v = self.color(p, key)
                if v is not None:
                    out[key] = v
            for key in ("int_ior", "ext_ior"):
                v = self._ior(p, key, None)
                if v is not None:
                    out[key] = v
            nl = self.number(p, "nonlinear", None, ("boolean",))
            if nl is not None:
                out["nonlinear"] = nl
            if t == "roughplastic":
                self._rough(p, out)
            return out
        return None

    # ---- shapes
    def shape(self, node, index, instance_ops=None):
        t = node.attrib.get("type")
        p = self.props(node)
        name = node.attrib.get("id") or f"shape{index}"
        for k in ("interior", "exterior"):
            if k in p or any(r.attrib.get("name") == k for r in node.children if r.tag == "ref"):
                raise VmlabError(
                    f"{node.where()}: participating media ({k}) are not supported by vmlab "
                    "(surfaces only); remove the medium to render the surfaces"
                )
        if "#medium" in p:
            raise VmlabError(
                f"{p['#medium'][0].where()}: participating media are not supported by vmlab "
                "(surfaces only)"
            )
        if t == "instance":
            groups = p.pop("#shapegroup", [])
            if len(groups) != 1:
                self.fail(node, 'an instance needs exactly one <ref id="..."/> to a shapegroup')
            ops = self._pop_transform(p) + (instance_ops or [])
            self.leftover(node, p)
            for j, s in enumerate(c for c in groups[0].children if c.tag == "shape"):
                self.shape(s, f"{index}-{groups[0].attrib.get('id', 'group')}-{j}", ops)
            return
        out = {}
        if t in ("obj", "ply"):
            fn = p.pop("filename", None) or self.fail(node, 'missing <string name="filename">')
            out = {"type": "mesh", "file": self._resolve(fn, self.value(fn, ("string",)), "value")}
            self._mesh_flags(node, p, out)
        elif t == "serialized":
            fn = p.pop("filename", None) or self.fail(node, 'missing <string name="filename">')
            path = self._resolve(fn, self.value(fn, ("string",)), "value")
            k = self.number(p, "shape_index", 0, ("integer",))
            out = {"type": "mesh", "file": self._serialized(node, path, k)}
            self._mesh_flags(node, p, out)
        elif t in ("rectangle", "cube", "disk"):
            out = {"type": t}
        elif t == "cylinder":
            out = {"type": t}
            for k in ("p0", "p1"):
                v = p.pop(k, None)
                if v is not None:
                    out[k] = self.value(v, ("point", "vector"))
            r = self.number(p, "radius")
            if r is not None:
                out["radius"] = r
        elif t == "sphere":
            out = {"type": "sphere"}
            c = p.pop("center", None)
            out["center"] = self.value(c, ("point", "vector")) if c is not None else [0.0, 0.0, 0.0]
            out["radius"] = self.number(p, "radius", 1.0)
        elif t == "shapegroup":
            return
        else:
            self.warn(
                node,
                f"shape type {t!r} is not supported: dropped; allowed: obj, ply, serialized, "
                "rectangle, cube, sphere, disk, cylinder, instance",
            )
            return
        if t in ("rectangle", "cube", "disk", "cylinder"):
            fl = self.number(p, "flip_normals", None, ("boolean",))
            if fl:
                out["flip_normals"] = True
        elif t == "sphere":
            fl = self.number(p, "flip_normals", None, ("boolean",))
            if fl:
                self.warn(node, "flip_normals on a sphere is not supported: dropped")
        ops = self._pop_transform(p) + (instance_ops or [])
        if ops:
            out["to_world"] = ops
        bsdfs = p.pop("#bsdf", []) + p.pop("#ref", [])
        if len(bsdfs) > 1:
            self.fail(node, f"a shape takes one <bsdf>, got {len(bsdfs)}")
        if bsdfs:
            mat = self.material(bsdfs[0], f"{name}-bsdf")
            if mat is None:
                if not p.get("#emitter"):
                    self.leftover(node, p)
                    return  # a null BSDF without emission is invisible to vmlab's surfaces
                mat = self._black()
        else:
            mat = self._default_material(node)
        out["material"] = mat
        for e in p.pop("#emitter", []):
            if e.attrib.get("type") != "area":
                self.fail(e, "a shape's emitter must be of type area")
            ep = self.props(e)
            rad = self.color(ep, "radiance", 1.0)
            if isinstance(rad, (str, dict)):
                self.fail(e, 'textured area emission is not supported; give <rgb name="radiance">')
            s = self.number(ep, "scale", 1.0)
            self.leftover(e, ep)
            out["emission"] = [x * s for x in (rad if isinstance(rad, list) else [rad] * 3)]
        self.leftover(node, p)
        self.shapes.append(out)

    def _black(self):
        self.materials.setdefault("null-black", {"type": "black"})
        return "null-black"

    def _default_material(self, node):
        """Mitsuba gives a shape without a BSDF a one-sided grey diffuse (0.5)."""
        if "default-diffuse" not in self.materials:
            # the warning (if any) points at the first shape without a BSDF
            self.materials["default-diffuse"] = self.bsdf(
                Node(
                    "bsdf",
                    {"type": "diffuse", "id": "(the default of a shape without a bsdf)"},
                    node.file,
                    node.line,
                ),
                two_sided=False,
            )
        return "default-diffuse"

    def _pop_transform(self, p):
        c = p.pop("to_world", None)
        return self.value(c, ("transform",)) if c is not None else []

    def _mesh_flags(self, node, p, out):
        # the mesh keys of the scene format (shapes.SHAPE_KEYS["mesh"], docs/scene-format.md)
        for k in ("face_normals", "flip_normals", "flip_tex_coords"):
            v = self.number(p, k, None, ("boolean",))
            if v is not None:
                out[k] = v

    def _serialized(self, node, path, k):
        """The mesh `k` of a serialized file as a PLY file (in mesh_dir or the cache)."""
        try:
            mesh = ser.read_serialized(path, k)
        except (ser.SerializedError, OSError) as e:
            self.fail(node, f"{path}: {e}", "filename")
        if not len(mesh["faces"]):
            self.fail(node, f"{path}: mesh {k} holds no triangles", "filename")
        if self.mesh_dir is not None:
            stem = os.path.splitext(os.path.basename(path))[0]
            out = os.path.join(self.mesh_dir, f"{stem}-{k}.ply")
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
        self.serialized.append((out, mesh))
        if self.mesh_dir is None and not os.path.isfile(out):
            ser.write_ply(out, mesh)
        return out

    # ---- emitters
    def emitter(self, node):
        t = node.attrib.get("type")
        p = self.props(node)
        scale = self.number(p, "scale", 1.0)

        def scaled(v):
            if isinstance(v, (str, dict)):
                self.fail(node, f"a textured {t} emitter is not supported; give <rgb>")
            return [x * scale for x in (v if isinstance(v, list) else [v] * 3)]

        ops = self._pop_transform(p)
        if t == "point":
            out = {"type": "point", "intensity": scaled(self.color(p, "intensity", 1.0))}
            c = p.pop("position", None)
            if c is not None:
                out["position"] = self.value(c, ("point", "vector"))
                if ops:
                    out["to_world"] = ops
            elif ops:  # Mitsuba's point light sits at to_world's origin
                out["position"] = [float(x) for x in self._matrix(node, ops)[:3, 3]]
            else:
                out["position"] = [0.0, 0.0, 0.0]
        elif t == "directional":
            out = {"type": "directional", "irradiance": scaled(self.color(p, "irradiance", 1.0))}
            c = p.pop("direction", None)
            if c is not None:
                out["direction"] = self.value(c, ("vector", "point"))
            else:
                from .transform import apply_vectors

                out["direction"] = [
                    float(x) for x in apply_vectors(self._matrix(node, ops), [0.0, 0.0, 1.0])
                ]
        elif t == "constant":
            out = {"type": "background", "radiance": scaled(self.color(p, "radiance", 1.0))}
        elif t == "spot":
            out = {"type": "spot", "intensity": scaled(self.color(p, "intensity", 1.0))}
            for k in ("cutoff_angle", "beam_width"):
                v = self.number(p, k)
                if v is not None:
                    out[k] = v
            if ops:
                out["to_world"] = ops
            if "texture" in p:
                self.warn(p["texture"], "a projected spot texture is not supported: dropped")
                p.pop("texture")
        elif t == "envmap":
            fn = p.pop("filename", None) or self.fail(node, 'missing <string name="filename">')
            out = {
                "type": "envmap",
                "filename": self._resolve(fn, self.value(fn, ("string",)), "value"),
            }
            if scale != 1.0:
                out["scale"] = scale
            if ops:
                out["to_world"] = ops
        elif t == "area":
            self.fail(node, "an area emitter must be nested in a <shape>")
        else:
            self.warn(
                node,
                f"emitter type {t!r} is not supported: dropped; allowed: area, point, spot, "
                "directional, constant, envmap",
            )
            return
        self.leftover(node, p)
        self.lights.append(out)

    @staticmethod
    def _matrix(node, ops):
        from .fields import Fields
        from .transform import parse_transform

        return parse_transform(Fields(node.where()), ops, "to_world")

    # ---- sensor, film, integrator
    def sensor(self, node):
        t = node.attrib.get("type")
        if t not in ("perspective", "thinlens"):
            self.fail(
                node,
                f"sensor type {t!r} is not supported; allowed: perspective (thinlens as a pinhole)",
                "type",
            )
        p = self.props(node)
        if t == "thinlens":
            p.pop("aperture_radius", None)
            p.pop("focus_distance", None)
            self.warn(node, "thinlens: rendered as a pinhole (no depth of field)")
        cam = {}
        fov = self.number(p, "fov")
        fl = self.number(p, "focal_length", None, ("string", "float"))
        axis = self.number(p, "fov_axis", None, ("string",))
        if fov is not None and fl is not None:
            self.fail(node, "give fov or focal_length, not both")
        if (
            fl is not None
        ):  # 35 mm film equivalent: the diagonal field of view (Mitsuba's parse_fov)
            mm = float(str(fl).replace("mm", ""))
            fov, axis = math.degrees(2 * math.atan(math.hypot(36, 24) / (2 * mm))), "diagonal"
        if fov is None:
            fov, axis = (
                math.degrees(2 * math.atan(math.hypot(36, 24) / 100)),
                "diagonal",
            )  # Mitsuba: 50 mm
        cam["fov"] = fov
        if axis is not None and axis != "x":
            cam["fov_axis"] = axis
        ops = self._pop_transform(p)
        cam["to_world"] = ops or [{"scale": 1.0}]
        for k in ("near_clip", "far_clip"):
            v = self.number(p, k)
            if (
                v is not None
                and not (k == "near_clip" and v <= 0.01)
                and not (k == "far_clip" and v >= 1e4)
            ):
                self.warn(p.get(k) or node, f"{k} = {v} ignored (vmlab has no clipping planes)")
        p.pop("#sampler", None)  # sample counts are --iterations / --time in vmlab
        film = {}
        for f in p.pop("#film", []):
            fp = self.props(f)
            film = {
                "width": self.number(fp, "width", 768, ("integer",)),
                "height": self.number(fp, "height", 576, ("integer",)),
            }
            filters = fp.pop("#rfilter", [])
            ftype = filters[0].attrib.get("type") if filters else None
            if ftype != "box":
                self.warn(
                    f,
                    f"reconstruction filter {ftype or 'gaussian (the default)'}: vmlab renders "
                    "with a box filter one pixel wide",
                )
            for k in (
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
            ):
                fp.pop(k, None)  # output encodings: vmlab writes EXR/PNG of its own choice
            self.leftover(f, fp)
        self.leftover(node, p)
        return cam, film

    def integrator(self, node):
        p = self.props(node)
        for inner in p.pop(
            "#integrator", []
        ):  # 0.x wrappers (adaptive, irrcache) around the real one
            self.warn(
                node, f"integrator {node.attrib.get('type')!r} wraps another: its inner one read"
            )
            return self.integrator(inner)
        depth = self.number(p, "max_depth", -1, ("integer",))
        hide = self.number(p, "hide_emitters", False, ("boolean",))
        if hide:
            self.warn(
                node, "hide_emitters = true is not supported: emitters seen directly are rendered"
            )
        for k in ("rr_depth", "strict_normals", "samples_per_pass", "light_image", "max_rr_depth"):
            p.pop(k, None)  # the estimator's own choices, not the scene's
        self.leftover(node, p)
        if depth < 0:
            self.warn(
                node,
                "max_depth -1 (unlimited) is not available: vmlab's --max-length default applies",
            )
            return {}
        if depth == 0:
            self.fail(node, "max_depth 0 renders nothing; give a depth >= 1", "max_depth")
        return {"max_depth": depth}

    # ---- the scene
    def convert(self):
        root = self.load()
        doc = {"name": os.path.splitext(os.path.basename(self.path))[0]}
        camera = film = integrator = None
        for i, c in enumerate(root.children):
            if c.tag == "sensor":
                if camera is not None:
                    self.warn(c, "a second sensor: ignored (the first is used)")
                    continue
                camera, film = self.sensor(c)
            elif c.tag == "integrator":
                integrator = self.integrator(c)
            elif c.tag == "shape":
                self.shape(c, i)
            elif c.tag == "emitter":
                if c.attrib.get("type") == "area" and "id" in c.attrib:
                    continue  # referenced from a shape
                self.emitter(c)
            elif c.tag in ("bsdf", "texture", "shapegroup", "alias"):
                pass  # translated where referenced
            elif c.tag in ("medium", "phase"):
                raise VmlabError(
                    f"{c.where()}: participating media are not supported by vmlab (surfaces only)"
                )
            else:
                self.warn(c, f"element <{c.tag}> is not supported: dropped")
        if camera is None:
            raise VmlabError(
                f'{self.path}: the scene has no <sensor type="perspective">; vmlab needs a camera'
            )
        if integrator is None:
            integrator = self.integrator(Node("integrator", {"type": "path"}, self.path, 0))
        doc["camera"] = camera
        if film:
            doc["film"] = film
        if integrator:
            doc["integrator"] = integrator
        if self.textures:
            doc["textures"] = self.textures
        doc["materials"] = self.materials
        doc["shapes"] = self.shapes
        if self.lights:
            doc["lights"] = self.lights
        return doc


def _hex(v):
    v = v.lstrip("#")
    if len(v) != 6:
        raise ValueError
    return [int(v[i : i + 2], 16) / 255.0 for i in (0, 2, 4)]


def _srgb_to_linear(x):
    return x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4


def read_xml(path, defines=None, strict=False, mesh_dir=None):
    """(doc, warnings, importer) of a Mitsuba scene file."""
    imp = Importer(path, defines, strict, mesh_dir)
    doc = imp.convert()
    return doc, imp.warnings, imp


def load_xml(path, defines=None, strict=False, report=None):
    """A Scene from a Mitsuba XML file; warnings go to report (default: stderr, one line each)."""
    import sys

    from .format import build_scene

    doc, warnings, _ = read_xml(path, defines, strict)
    for w in warnings:
        if report is not None:
            report(w)
        else:
            print(f"vmlab: warning: {w}", file=sys.stderr)
    return build_scene(doc, os.fspath(path))
