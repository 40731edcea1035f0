"""vmlab.extend.load_function: a user's function found from module:function or file.py:function,
and the errors a user meets first, each naming the flag, the file and what went wrong."""

import sys

import pytest

from vmlab.errors import VmlabError
from vmlab.extend import is_reference, load_function


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_function_by_file_and_by_module(tmp_path, monkeypatch):
    path = _write(tmp_path, "myschedule.py", "def halve(i):\n    return 0.5 ** i\n")
    assert load_function(f"{path}:halve", "radius schedule", "--schedule")(2) == 0.25
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("myschedule", None)
    assert load_function("myschedule:halve", "radius schedule", "--schedule")(1) == 0.5


def test_references_and_built_in_names():
    assert is_reference("mod:f") and is_reference("dir/file.py:f")
    assert not is_reference("closed-form") and not is_reference(None)


@pytest.mark.parametrize("reference", ["nocolon", ":f", "mod:", "mod:not-a-name"])
def test_a_malformed_reference_says_the_form(reference):
    with pytest.raises(VmlabError, match=r"--schedule .*module:function or path/to/file.py"):
        load_function(reference, "radius schedule", "--schedule")


def test_a_missing_module_or_file(tmp_path):
    with pytest.raises(VmlabError, match=r"no module 'no_such_module_xyz' on the Python path"):
        load_function("no_such_module_xyz:f", "merge kernel", "--merge-kernel")
    with pytest.raises(VmlabError, match=r"no file .*absent\.py \(the merge kernel's module\)"):
        load_function(f"{tmp_path}/absent.py:f", "merge kernel", "--merge-kernel")


def test_a_module_that_does_not_import_names_its_file_and_line(tmp_path):
    bad = _write(tmp_path, "broken.py", "x = 1\nraise RuntimeError('no luck')\n")
    with pytest.raises(VmlabError, match=r"broken\.py, line 2: RuntimeError: no luck"):
        load_function(f"{bad}:f", "MIS heuristic", "--mis")
    syntax = _write(tmp_path, "syntax.py", "def f(:\n")
    with pytest.raises(VmlabError, match=r"syntax\.py, line 1: SyntaxError"):
        load_function(f"{syntax}:f", "MIS heuristic", "--mis")
    inner = _write(tmp_path, "inner.py", "import no_such_module_xyz\n")
    with pytest.raises(VmlabError, match=r"does not import: .*inner\.py, line 1: ModuleNotFound"):
        load_function(f"{inner}:f", "MIS heuristic", "--mis")


def test_a_missing_or_uncallable_name_lists_what_the_module_has(tmp_path):
    path = _write(tmp_path, "kernels.py", "def cone(d2):\n    return 1.0\nWIDTH = 2\n")
    with pytest.raises(VmlabError, match=r"has no 'epanechnikov'; its functions: cone"):
        load_function(f"{path}:epanechnikov", "merge kernel", "--merge-kernel")
    with pytest.raises(VmlabError, match=r"WIDTH in .* is not a function but int 2"):
        load_function(f"{path}:WIDTH", "merge kernel", "--merge-kernel")
