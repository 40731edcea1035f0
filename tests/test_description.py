"""The one description of the render settings (vmlab/settings.py, SETTINGS): the `vmlab render`
flags, the experiment config's keys, their errors and docs/experiments.md's key tables all come
from it; a scene reference is read once."""

import os
import pickle
import runpy

import pytest

import vmlab.settings
from vmlab.cli import build_parser
from vmlab.errors import VmlabError
from vmlab.exp.config import METHOD_SETTINGS, REFERENCE_KEYS, build_config
from vmlab.settings import SETTING, SETTINGS, RenderSettings, SceneRef

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _tool():
    return runpy.run_path(os.path.join(ROOT, "tools", "experiment_keys.py"))


def _render_args(*argv):
    return build_parser().parse_args(["render", *argv])


def test_docs_key_tables_are_what_the_description_writes():
    with open(os.path.join(ROOT, "docs", "experiments.md"), encoding="utf-8") as f:
        text = f.read()
    tool = _tool()
    assert tool["update"](text) == text, "run python tools/experiment_keys.py"
    for name in METHOD_SETTINGS:
        assert tool["method_row"](name) in text


def test_every_setting_is_a_flag_with_the_declared_default_and_help():
    args = _render_args()
    render = build_parser()._subparsers._group_actions[0].choices["render"]
    helps = {a.option_strings[0]: a.help for a in render._actions if a.option_strings}
    for s in SETTINGS:
        want = s.default if s.flag_default is None else s.flag_default
        assert getattr(args, s.dest) == want, s.flag
        assert helps[s.flag].startswith(s.describe(lambda o: o.flag)), s.flag
    assert METHOD_SETTINGS == tuple(s.name for s in SETTINGS if s.key)
    assert set(METHOD_SETTINGS) - {"algorithm"} <= set(REFERENCE_KEYS)


def _bad_values(s):
    if s.choices is not None:
        return ["bogus"]
    out = [s.lo - 1, s.lo] if s.lo_open or s.type is float else [s.lo - 1]
    if s.hi is not None:
        out.append(s.hi + 1)
    return out + ["text"]


CHECKED = [s for s in SETTINGS if s.key and s.name != "techniques"]  # techniques: arrays there


@pytest.mark.parametrize("s", CHECKED, ids=lambda s: s.name)
def test_a_flag_and_its_key_fail_with_one_text(s):
    """Each bad value's error is the same text after the flag and after the config key."""
    for bad in _bad_values(s):
        with pytest.raises(VmlabError) as flag_error:
            RenderSettings(**{"resolution": 8, "max_length": 4, s.name: bad})
        doc = {"scenes": ["cbox-spheres-ceiling"], "checkpoints": {"iterations": [1]}}
        doc["methods"] = [{"algorithm": "vcm", s.name: bad}]
        with pytest.raises(VmlabError) as key_error:
            build_config(doc, "exp.toml", check_files=False)
        flag_text, key_text = str(flag_error.value), str(key_error.value)
        assert flag_text.startswith(f"{s.flag}: "), flag_text
        assert key_text.startswith(f"exp.toml: methods[0].{s.name}: "), key_text
        assert flag_text.split(": ", 1)[1] == key_text.split(": ", 2)[2], (flag_text, key_text)


def test_technique_layers_range_is_the_declared_one():
    hi = SETTING["technique_layers"].hi
    assert RenderSettings(resolution=8, max_length=4, technique_layers=hi).technique_layers == hi
    with pytest.raises(VmlabError, match=f"--techniques-max-length: .* 0 .. {hi}, got {hi + 1}"):
        RenderSettings(resolution=8, max_length=4, technique_layers=hi + 1)


def test_the_scene_file_is_read_once(monkeypatch):
    loads = []
    real = vmlab.settings.load_scene
    monkeypatch.setattr(
        vmlab.settings, "load_scene", lambda *a, **k: loads.append(a) or real(*a, **k)
    )
    s = RenderSettings("cbox-spheres-ceiling")  # resolution and path length from the file
    assert s.resolution and s.max_length and len(loads) == 1
    scene = s.load_scene()
    assert s.replace(seed=3).load_scene() is scene and len(loads) == 1
    again = pickle.loads(pickle.dumps(s))  # a Dask worker gets the reference, not the Scene
    assert again == s and again.scene._scene is None
    assert again.key() == s.key() and s.key()[0] == "cbox-spheres-ceiling"


def test_scene_parameters_are_for_mitsuba_files():
    ref = SceneRef("cbox-spheres-ceiling", {"x": "1"})
    assert ref.defines == (("x", "1"),) and ref.key == (
        "cbox-spheres-ceiling",
        (("x", "1"),),
        False,
    )
    with pytest.raises(VmlabError, match="-D / --strict: for Mitsuba XML scenes; .* TOML scene"):
        RenderSettings(ref)
    args = _render_args("-D", "x=1", "--strict")
    from vmlab.cli import scene_ref

    assert scene_ref(args) == SceneRef("cbox-spheres-ceiling", {"x": "1"}, True)
    with pytest.raises(VmlabError, match="-D: expected NAME=VALUE, got 'x'"):
        scene_ref(_render_args("-D", "x"))
