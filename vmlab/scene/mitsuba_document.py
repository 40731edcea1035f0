"""Mitsuba scene XML (0.5/0.6 and 3.x) as a document: elements with their file and line,
<include>, <default> and $name, ids and <ref>, the 0.x dialect upgraded to 3.x names, property
values, and the warnings and errors that name file, line, element and attribute.

What the plugins become in vmlab's scene is mitsuba_plugins.py's business; this module knows no
plugin. Version 0.x files are upgraded to 3.x names as Mitsuba 3 does (camelCase names to
snake_case, <lookAt> to <lookat>).
"""

import os
import re
import xml.parsers.expat

from ..errors import VmlabError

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
        self.files = [self.path]  # every file the scene reads (vmlab/outputs.py)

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
        """A file named in the scene: relative to the file that names it, then to the main scene."""
        for d in (os.path.dirname(base or node.file), os.path.dirname(self.path)):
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
