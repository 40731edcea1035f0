"""tools/mutants.py plants each bug by replacing an exact snippet of source: every snippet must
still occur exactly once, or the mutation check stops (code moved, a formatter rewrapped it)."""

import importlib.util
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _mutants():
    spec = importlib.util.spec_from_file_location(
        "mutants", os.path.join(ROOT, "tools", "mutants.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.MUTANTS


@pytest.mark.parametrize("m", _mutants(), ids=lambda m: m.id)
def test_mutant_snippet_occurs_once(m):
    with open(os.path.join(ROOT, m.file)) as f:
        text = f.read()
    assert text.count(m.old) == 1, f"re-point mutant {m.id} in tools/mutants.py"
    assert m.old != m.new
