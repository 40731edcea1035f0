"""Mitsuba scene XML (0.5/0.6 and 3.x) as a document: elements with their file and line,
<include>, <default> and $name, ids and <ref>, the 0.x dialect upgraded to 3.x names, property
values, and the warnings and errors that name file, line, element and attribute.

What the plugins become in vmlab's scene is mitsuba_plugins.py's business; this module knows no
plugin. Version 0.x files are upgraded to 3.x names as Mitsuba 3 does (camelCase names to
snake_case, <lookAt> to <lookat>); each file's version is kept (`Document.version`), for what the
two dialects read differently (an emitter's scale, mitsuba_translate.py).
"""

import math
import os
import re
import xml.parsers.expat

from ..errors import VmlabError
from . import mitsuba_spectra as spectra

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
    __slots__ = ("tag", "attrib", "children", "file", "line", "written")

    def __init__(self, tag, attrib, file, line):
        self.tag, self.attrib, self.children, self.file, self.line = (
            tag,
            dict(attrib),
            [],
            file,
            line,
        )
        # as the file has it: messages cite the element as written there, not as the 0.x
        # upgrade (intIOR -> int_ior) or a $name substitution left it
        self.written = (tag, dict(attrib))

    def where(self):
        tag, attrib = self.written
        what = " ".join(f'{k}="{attrib[k]}"' for k in ("type", "name", "id") if k in attrib)
        return f"{self.file}:{self.line}: <{tag}{' ' + what if what else ''}>"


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


class Document:
    """A scene file with its includes expanded, its $names substituted and its ids collected;
    `warnings` gathers what the translation reports (strict=True makes each one an error)."""

    def __init__(self, path, defines=None, strict=False):
        self.path = os.path.abspath(os.fspath(path))
        self.defines = {k: str(v) for k, v in (defines or {}).items()}
        self.used = set()
        self.strict = strict
        self.warnings = []
        self.ids = {}
        self.search = []  # folders of <path value> elements, searched after the usual two
        self.files = [self.path]  # every file the scene reads (vmlab/outputs.py)
        self.versions = {}  # path -> its <scene version> (an included file has its own)

    # ---- reporting
    def warn(self, node, msg):
        text = f"{node.where()}: {msg}"
        if self.strict:
            raise VmlabError(text + " (an error under --strict)")
        self.warnings.append(text)

    def fail(self, node, msg, attr=None):
        raise VmlabError(f"{node.where()}: {'attribute ' + repr(attr) + ': ' if attr else ''}{msg}")

    def version(self, node):
        """The <scene version> of the file the node is written in, as a tuple (3, 0, 0)."""
        return self.versions[node.file]

    # ---- tree: includes, defaults, $substitution, ids
    def load(self):
        """The <scene> element: includes expanded, $names substituted, ids collected; a -D the
        scene does not use is an error (so a typo is caught)."""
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
        self.versions[path] = _version(root)
        if self.versions[path] < (2, 0, 0):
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
            if c.tag == "path":  # Mitsuba 3: a folder added to its file resolver
                rel = c.attrib.get("value") or self.fail(c, "missing", "value")
                self.search.append(os.path.normpath(os.path.join(os.path.dirname(path), rel)))
                continue
            if c.tag == "include":
                rel = c.attrib.get("filename") or self.fail(c, "missing", "filename")
                inc = self.resolve(c, rel, "filename", path)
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
                self.ids[c.attrib.get("as", "")] = self.ref(c, c.attrib.get("id"))
            self._collect_ids(c)

    def ref(self, node, rid, tags=None):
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

    def resolve(self, node, rel, attr, base=None):
        """A file named in the scene: relative to the file that names it, then to the main scene,
        then to each <path> folder."""
        for d in (os.path.dirname(base or node.file), os.path.dirname(self.path), *self.search):
            p = rel if os.path.isabs(rel) else os.path.join(d, rel)
            if os.path.isfile(p):
                self.files.append(os.path.abspath(p))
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
                target = self.ref(c, c.attrib.get("id"))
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
                return self.spectrum(c)
            if tag == "transform":
                return self.transform(c)
            if tag == "blackbody":
                self.fail(
                    c,
                    "<blackbody> is Mitsuba 0.x syntax that Mitsuba 3 does not read; write "
                    '<spectrum type="blackbody" name="..."><float name="temperature" '
                    'value="..."/></spectrum>',
                )
        except KeyError as e:
            self.fail(c, "missing", e.args[0])
        except (ValueError, IndexError):
            self.fail(c, f"expected a {tag} value, got {a.get('value')!r}", "value")
        self.fail(c, f"<{tag}> is not a value")

    def spectrum(self, c, emitter=False, unbounded=False):
        """A <spectrum> as the colour Mitsuba 3's RGB variants give it (mitsuba_spectra.py): on an
        emitter's radiance, intensity or irradiance (emitter=True) a uniform spectrum is the
        equal-energy illuminant's sRGB colour and a sampled one is not D65-weighted; unbounded
        (a conductor's eta, k): not clamped at 1. A number for a grey, else [r, g, b]."""
        a = c.attrib
        if "type" in a:
            if a["type"] != "blackbody":
                self.fail(
                    c,
                    f"spectrum type {a['type']!r} is not supported; allowed: blackbody, "
                    "or the value / filename attributes",
                    "type",
                )
            p = self.props(c)
            t = self.number(p, "temperature")
            if t is None or t <= 0:
                self.fail(c, 'needs <float name="temperature"> > 0 (kelvin)')
            lo = self.number(p, "wavelength_min", spectra.CIE_MIN)
            hi = self.number(p, "wavelength_max", spectra.CIE_MAX)
            self.leftover(c, p)
            rgb, clamped = spectra.blackbody_rgb(t, lo, hi)
        else:
            if ("value" in a) == ("filename" in a):
                self.fail(c, "needs a value or a filename attribute (not both)")
            try:
                if "filename" in a:
                    wl, vals = spectra.read_spd(self.resolve(c, a["filename"], "filename"))
                else:
                    tokens = a["value"].replace(",", " ").split()
                    if len(tokens) == 1 and ":" not in tokens[0]:
                        v = float(tokens[0])
                        return spectra.uniform_emitter_rgb(v) if emitter else v
                    pairs = [t.split(":") for t in tokens]
                    if any(len(q) != 2 for q in pairs):
                        raise ValueError("expected wavelength:value pairs")
                    wl, vals = [float(q[0]) for q in pairs], [float(q[1]) for q in pairs]
                spectra.check_sampled(wl, vals)
            except ValueError as e:
                attr = "filename" if "filename" in a else "value"
                self.fail(c, f"{e} ({a[attr]!r})", attr)
            rgb, clamped = spectra.sampled_rgb(wl, vals, emitter, unbounded)
        if clamped:
            bound = "0" if emitter or unbounded else "[0, 1]"
            shown = ", ".join(f"{v:.4g}" for v in rgb)
            self.warn(
                c,
                f"the spectrum's sRGB colour is out of gamut: clamped to {bound} as Mitsuba 3 "
                f"clamps it, ({shown})",
            )
        return rgb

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
                    ops.append(_rotate(axis, float(a["angle"])))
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

    def number(self, p, name, default=None, kind=("float", "integer")):
        c = p.pop(name, None)
        return default if c is None else self.value(c, kind)


def _hex(v):
    v = v.lstrip("#")
    if len(v) != 6:
        raise ValueError
    return [int(v[i : i + 2], 16) / 255.0 for i in (0, 2, 4)]


def _srgb_to_linear(x):
    return x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4


def _rotate(axis, angle):
    """Mitsuba 3's <rotate>: Rodrigues' matrix of the axis as written (drjit's rotate does not
    normalise it, so an axis like (0, 1, 1) also scales); a unit axis stays a rotate operation."""
    n = math.sqrt(sum(v * v for v in axis))
    if n == 0:
        raise ValueError
    if abs(n - 1.0) < 1e-12:
        return {"rotate": {"axis": axis, "angle": angle}}
    x, y, z = axis
    t = math.radians(angle)
    c, s, cm = math.cos(t), math.sin(t), 1.0 - math.cos(t)
    m = [
        [c + x * x * cm, x * y * cm - z * s, x * z * cm + y * s, 0.0],
        [x * y * cm + z * s, c + y * y * cm, y * z * cm - x * s, 0.0],
        [x * z * cm - y * s, y * z * cm + x * s, c + z * z * cm, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
    return {"matrix": m}
