"""Writes the plugin tables of docs/mitsuba-import.md from the importer's translation table
(vmlab/scene/mitsuba_plugins.py: TABLE, NOTES), so the documented plugins and parameters are the
translated ones. tests/test_mitsuba_xml.py checks that the committed file is this script's output.

Run from anywhere: python tools/generate_mitsuba_docs.py. Each table sits between the markers
`<!-- plugin table: NAME ... -->` and `<!-- end of plugin table -->`; the prose around them is
written by hand.
"""

import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "mitsuba-import.md")
# table name -> the element families it lists
SECTIONS = {
    "shapes": ("shape",),
    "bsdfs": ("bsdf",),
    "textures": ("texture",),
    "emitters": ("emitter",),
    "sensor": ("sensor", "film", "rfilter", "integrator"),
}
BLOCK = re.compile(
    r"(<!-- plugin table: (\w+)[^>]*-->\n).*?(<!-- end of plugin table -->)", re.DOTALL
)


def _names(xs):
    return ", ".join(f"`{x}`" for x in xs)


def table(name):
    """The markdown table of one section: a row per plugin entry, then the families' notes."""
    sys.path.insert(0, ROOT)
    from vmlab.scene.mitsuba_plugins import ANY, NOTES, TABLE

    rows = ["| Mitsuba | becomes | parameters |", "|---|---|---|"]
    for family in SECTIONS[name]:
        for e in (e for e in TABLE if e.family == family):
            what = f"any `<{family}>`" if e.types == (ANY,) else _names(e.types)
            params = _names(e.params)
            if e.ignored:
                params += ("; " if params else "") + "ignored: " + _names(e.ignored)
            rows.append(f"| {what} | {e.becomes} | {params} |")
        rows += [f"| {what} | {becomes} |  |" for what, becomes in NOTES.get(family, ())]
    return "\n".join(rows) + "\n"


def render(text):
    """The document text with every plugin table rewritten."""
    names = [m.group(2) for m in BLOCK.finditer(text)]
    if sorted(names) != sorted(SECTIONS):
        raise SystemExit(f"{DOC}: plugin tables {names}, expected {list(SECTIONS)}")
    return BLOCK.sub(lambda m: m.group(1) + table(m.group(2)) + m.group(3), text)


def main():
    with open(DOC, encoding="utf-8") as f:
        text = f.read()
    new = render(text)
    if new != text:
        with open(DOC, "w", encoding="utf-8") as f:
            f.write(new)
        print(f"wrote {DOC}")
    else:
        print(f"{DOC} is current")


if __name__ == "__main__":
    main()
