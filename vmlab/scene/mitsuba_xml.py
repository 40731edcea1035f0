"""Mitsuba scene XML (0.5/0.6 and 3.x) -> vmlab's TOML scene document.

`read_xml(path)` returns (doc, warnings, translator): doc is the dict `format.build_scene` takes,
with Mitsuba 3's plugin and parameter names (docs/mitsuba-import.md lists every plugin and
parameter: translated, warned or refused). mitsuba_document.py reads the XML (includes, defaults
and $names, ids and refs, the 0.x dialect upgraded to 3.x names, values); mitsuba_translate.py
hands each plugin to the function mitsuba_plugins.py's table names, and reports what is left:
nothing is dropped silently; strict=True makes each warning an error. Errors name the file, line,
element and attribute.
"""

import os
import sys

from .format import build_scene
from .mitsuba_document import Document
from .mitsuba_translate import Translator


def read_xml(path, defines=None, strict=False, mesh_dir=None):
    """(doc, warnings, translator) of a Mitsuba scene file. Serialized meshes become PLY files in
    the cache, or with mesh_dir PLY paths there that translator.serialized lists with their meshes
    for the caller to write (`vmlab convert`)."""
    document = Document(path, defines, strict)
    root = document.load()
    tr = Translator(document, mesh_dir)
    return tr.scene(root), tr.warnings, tr


def load_xml(path, defines=None, strict=False, report=None):
    """A Scene from a Mitsuba XML file; warnings go to report (default: stderr, one line each)."""
    doc, warnings, tr = read_xml(path, defines, strict)
    for w in warnings:
        if report is not None:
            report(w)
        else:
            print(f"vmlab: warning: {w}", file=sys.stderr)
    scene = build_scene(doc, os.fspath(path))
    scene.inputs = list(dict.fromkeys(tr.doc.files + scene.inputs))  # includes, serialized files
    return scene
