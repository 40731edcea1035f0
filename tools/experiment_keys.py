"""Writes the render-setting rows of docs/experiments.md's key tables from the one description of
the render settings (vmlab/settings.py, SETTINGS): the [[methods]] table's row of each setting
(key, default, meaning) and the [reference] table's row that lists them. Other rows (name, label,
checkpoints, the reference's own keys) are the document's own and stay as written.

Run from anywhere: python tools/experiment_keys.py. tests/test_description.py checks that the
committed document is what this writes.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "experiments.md")
sys.path.insert(0, ROOT)

from vmlab.exp.config import METHOD_SETTINGS, dumps_toml  # noqa: E402
from vmlab.settings import SETTING  # noqa: E402

REQUIRED = ("algorithm",)  # a method must name it (exp/config.py)


def _code(x):
    return f"`{x}`"


def _default(s):
    if s.name in REQUIRED:
        return "required"
    if s.default is None:
        return s.key_unset or s.unset
    return _code(dumps_toml({"x": s.default}).split(" = ", 1)[1].strip())  # as TOML writes it


def method_row(name):
    s = SETTING[name]
    meaning = s.describe(lambda o: _code(o.name), lambda cs: ", ".join(map(_code, cs)))
    return f"| {_code(name)} | {_default(s)} | {meaning} |"


def reference_row():
    keys = ", ".join(_code(k) for k in METHOD_SETTINGS if k != "algorithm")
    return f"| {keys} | as for methods | its settings (no sweeps) |"


def _key_cells(row):
    """The keys a table row names in its first cell."""
    return [k.strip().strip("`") for k in row.split("|")[1].split(",")]


def _table(lines, heading):
    """(first, end) line indices of the rows of the table under `heading`."""
    i = lines.index(heading)
    while not lines[i].startswith("|---"):
        i += 1
    end = i + 1
    while end < len(lines) and lines[end].startswith("|"):
        end += 1
    return i + 1, end


def update(text):
    lines = text.split("\n")
    first, end = _table(lines, "### `[[methods]]`")
    own = [r for r in lines[first:end] if _key_cells(r)[0] not in METHOD_SETTINGS]
    lines[first:end] = [method_row(k) for k in METHOD_SETTINGS] + own
    first, end = _table(lines, "### `[reference]`")
    for i in range(first, end):
        cells = _key_cells(lines[i])
        if len(cells) > 1 and set(cells) <= set(METHOD_SETTINGS):
            lines[i] = reference_row()
    return "\n".join(lines)


def main():
    with open(DOC, encoding="utf-8") as f:
        text = f.read()
    new = update(text)
    if new != text:
        with open(DOC, "w", encoding="utf-8") as f:
            f.write(new)
    print(f"{DOC}: {'written' if new != text else 'up to date'}")


if __name__ == "__main__":
    main()
