"""The output policy of vmlab's commands, in one place: every path a command will write is checked
before any work starts.

- No two outputs of one command are the same file (one of them would be lost): `--output` and
  `--png`, the `--techniques` EXR and its PNG figure, a converted scene and its meshes.
- No output is a file the same command reads: the scene, its includes, meshes, textures and
  environment maps (`Scene.inputs`, collected where scene files resolve paths).
- An existing file is replaced only if vmlab wrote it, or with `--force`. vmlab knows its own
  files by what they say inside, with no sidecar to lose: an EXR with `vmlab:` attributes (every
  vmlab EXR has its `vmlab:sha256`), a PNG whose Software text is "vmlab ...", the HTML page of a
  vmlab report and its `vmlabData(` image scripts, a JSON record with `vmlab_version`, a PLY
  whose header has the comment `written by vmlab`, a TOML that begins
  "# converted by `vmlab convert`". So rendering to the
  same `--output x.exr` twice replaces the first image, and a user's own photo.png is never
  overwritten by a preview. Run folders (`vmlab experiment --out`) keep their own rules
  (docs/experiments.md): vmlab owns everything in them.

Files are compared as files (an existing path by device and inode, so hard links and symbolic
links to one file are one file; a new path by its resolved absolute name).
"""

import os

from .errors import VmlabError

PLY_MARK = "comment written by vmlab"
TOML_MARK = "# converted by `vmlab convert`"
HTML_MARK = "<script id=vmlab-data"


def identity(path):
    """What makes two paths one file: (device, inode) of an existing file, else its real path."""
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", os.path.normcase(os.path.realpath(os.path.abspath(path))))


def _head(path, n=4096):
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError:
        return b""


def written_by_vmlab(path):
    """Does the existing file at `path` say that vmlab wrote it (the marks of the module
    docstring)?"""
    ext = os.path.splitext(path)[1].lower()
    if ext in (".exr", ".png"):
        from .film import image_attributes

        attrs = image_attributes(path)
        if ext == ".exr":
            return any(k.startswith("vmlab:") for k in attrs)
        return str(attrs.get("Software", "")).startswith("vmlab")
    head = _head(path)
    if ext == ".ply":
        header = head.split(b"end_header", 1)[0].decode("ascii", "replace")
        return PLY_MARK in header.splitlines()
    if ext == ".toml":
        return head.startswith(TOML_MARK.encode())
    if ext == ".js":  # a report's image data (exp/report.py, write_image_script)
        return head.startswith(b"vmlabData(")
    if ext in (".html", ".htm"):
        try:
            with open(path, encoding="utf-8", errors="replace") as f:
                return HTML_MARK in f.read()
        except OSError:
            return False
    if ext == ".json":
        import json

        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
        except (OSError, ValueError):
            return False
        return isinstance(doc, dict) and "vmlab_version" in doc
    return False


def check_outputs(outputs, inputs=(), force=False):
    """Refuse, before any work, a command whose outputs [(what, path)] (`what` names the flag)
    collide with each other or with one of its `inputs`, or would replace a file vmlab did not
    write (unless `force`)."""
    seen = {}
    for what, path in outputs:
        key = identity(path)
        if key in seen:
            raise VmlabError(
                f"{what}: {path} is also the path of {seen[key]}; one of the two outputs would "
                "be lost: give different paths"
            )
        seen[key] = what
    read = {identity(p): p for p in inputs}
    for what, path in outputs:
        if identity(path) in read:
            raise VmlabError(
                f"{what}: {path} is a file this command reads ({read[identity(path)]}); "
                "choose another path"
            )
    if force:
        return
    for what, path in outputs:
        if os.path.lexists(path) and not written_by_vmlab(path):
            raise VmlabError(
                f"{what}: {path} exists and was not written by vmlab; give another path, or "
                "--force to replace it"
            )


def unique_path(path, taken):
    """`path`, or NAME-1.EXT, NAME-2.EXT, ... : the first whose identity is not in `taken` and
    that is not an existing file vmlab did not write."""
    stem, ext = os.path.splitext(path)
    candidate, n = path, 0
    while identity(candidate) in taken or (
        os.path.lexists(candidate) and not written_by_vmlab(candidate)
    ):
        n += 1
        candidate = f"{stem}-{n}{ext}"
    return candidate
