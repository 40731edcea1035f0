"""`vmlab convert`: a Mitsuba XML scene written as the equivalent vmlab TOML scene.

The TOML holds exactly the document the importer hands build_scene (floats written with repr, so
they read back bit for bit); mesh files are referenced relative to the TOML, and a serialized
mesh is written beside it as a PLY file. Loading the TOML renders what loading the XML renders.
"""

import math
import os
import re

from ..errors import VmlabError

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k):
    return k if _BARE.match(k) else '"' + k.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise VmlabError(f"convert: a non-finite number {v!r} cannot be written")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def dumps(doc, header=()):
    """TOML text of a scene document: scalars, [tables], [[arrays of tables]], inline tables
    below."""
    lines = [f"# {h}" for h in header]
    for k, v in doc.items():
        if not isinstance(v, (dict, list)) or (
            isinstance(v, list) and not all(isinstance(x, dict) for x in v)
        ):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in doc.items():
        if isinstance(v, dict):
            flat = {a: b for a, b in v.items() if not _is_table_of_tables(b)}
            if flat or not v:
                lines += ["", f"[{_key(k)}]"] + [
                    f"{_key(a)} = {_value(b)}" for a, b in flat.items()
                ]
            for a, b in v.items():
                if _is_table_of_tables(b):
                    lines += ["", f"[{_key(k)}.{_key(a)}]"] + [
                        f"{_key(x)} = {_value(y)}" for x, y in b.items()
                    ]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines += ["", f"[[{_key(k)}]]"] + [
                    f"{_key(a)} = {_value(b)}" for a, b in item.items()
                ]
    return "\n".join(lines) + "\n"


def _is_table_of_tables(v):
    return isinstance(v, dict) and "type" in v  # [materials.NAME] / [textures.NAME]


def _relative(doc, folder):
    """Absolute file paths (meshes, textures, envmaps) -> relative to the TOML's folder."""

    def walk(v):
        if isinstance(v, dict):
            return {
                k: (
                    os.path.relpath(x, folder)
                    if k in ("file", "filename") and isinstance(x, str) and os.path.isabs(x)
                    else walk(x)
                )
                for k, x in v.items()
            }
        if isinstance(v, list):
            return [walk(x) for x in v]
        return v

    return walk(doc)


def _renamed(doc, names):
    """The document with each mesh `file` in `names` (old path -> new path) replaced."""
    if isinstance(doc, dict):
        return {
            k: names.get(v, v) if k == "file" and isinstance(v, str) else _renamed(v, names)
            for k, v in doc.items()
        }
    if isinstance(doc, list):
        return [_renamed(x, names) for x in doc]
    return doc


def convert(xml_path, out, defines=None, strict=False, force=False):
    """Write the TOML (and PLY files of serialized meshes) and return the importer's warnings.

    The output policy (vmlab/outputs.py) holds: a PLY whose name is taken (by a file the scene
    reads, the TOML, or an existing file vmlab did not write) is named NAME-1.ply, NAME-2.ply, ...
    instead; the TOML replaces an existing file only if vmlab wrote it, or with `force`."""
    from ..durable import check_writable, write_text
    from ..outputs import check_outputs, identity, unique_path
    from .mitsuba_serialized import write_ply
    from .mitsuba_xml import read_xml

    check_writable(out, "--out")
    folder = os.path.dirname(os.path.abspath(out))
    # the translator names the PLY files in a folder no file can be in (a NUL in its name), so
    # that each reference to one is told from a reference to a file of the same name it reads
    draft = os.path.join(folder, "\0serialized")
    doc, warnings, imp = read_xml(xml_path, defines, strict, mesh_dir=draft)
    inputs = imp.doc.files
    taken = {identity(p) for p in inputs} | {identity(out)}
    names, meshes = {}, []
    for path, mesh in imp.serialized:
        if path not in names:  # the same mesh of the same file, used twice: one PLY
            names[path] = unique_path(os.path.join(folder, os.path.basename(path)), taken)
            taken.add(identity(names[path]))
            meshes.append((names[path], mesh))
    source = lambda m: "{} mesh {}".format(*m["source"])  # noqa: E731
    check_outputs(
        [("--out", out)] + [(f"the PLY of {source(m)}", p) for p, m in meshes], inputs, force
    )
    doc = _renamed(doc, names)
    for path, mesh in meshes:
        write_ply(path, mesh)
    header = [
        f"converted by `vmlab convert` from {os.path.relpath(os.path.abspath(xml_path), folder)}"
    ]
    if defines:
        header.append("with " + " ".join(f"-D {k}={v}" for k, v in sorted(defines.items())))
    header += [f"warning: {w}" for w in warnings]
    write_text(out, dumps(_relative(doc, folder), header))
    return warnings
