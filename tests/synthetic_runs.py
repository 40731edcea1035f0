"""Shared set-up of the tests that run experiments with the synthetic renderer
(vmlab.exp.synthetic)."""

import textwrap

import pytest

from vmlab.exp import run_experiment, synthetic
from vmlab.exp.synthetic import SyntheticRenderer


@pytest.fixture(autouse=True)
def clean(tmp_path, monkeypatch):
    """Each test in its own folder, no git lookups, and the synthetic renderer's switches reset."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VMLAB_NO_GIT", "1")
    synthetic.CALLS.clear()
    SyntheticRenderer.fail_at = None
    SyntheticRenderer.delay = 0.0
    yield
    SyntheticRenderer.fail_at = None
    SyntheticRenderer.delay = 0.0


def write_config(tmp_path, text, name="exp.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return str(p)


def run_synthetic(cfg, out, log=None, **kw):
    """run_experiment with the synthetic renderer, quietly, without the analysis unless asked."""
    kw.setdefault("analyse", False)
    return run_experiment(
        cfg,
        out,
        renderer_factory=SyntheticRenderer,
        progress=False,
        log=log or (lambda s: None),
        **kw,
    )
