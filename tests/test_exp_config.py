"""Experiment configs: validation errors name the key; sweeps expand to the cartesian product."""

import os
import textwrap

import pytest

from vmlab.errors import VmlabError
from vmlab.exp.config import ALGORITHMS, build_config, load_config, resolved_toml

BASE = """
scenes = ["cbox-spheres-ceiling"]
resolution = 16
repetitions = 2
[checkpoints]
iterations = [4, 8, 16]
[[methods]]
algorithm = "pt"
"""


def write(tmp_path, text, name="exp.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return str(p)


def load(tmp_path, text):
    return load_config(write(tmp_path, text))


def error(tmp_path, text):
    with pytest.raises(VmlabError) as e:
        load(tmp_path, text)
    return str(e.value)


def test_minimal_config_defaults(tmp_path):
    cfg = load(tmp_path, BASE)
    assert cfg.name == "exp"
    assert cfg.resolution == (16, 16)
    assert cfg.max_length == 10 and cfg.repetitions == 2 and cfg.seed == 1
    assert cfg.checkpoints.kind == "iterations" and cfg.checkpoints.values == (4, 8, 16)
    (m,) = cfg.methods
    assert m.name == "pt" and m.algorithm == "pt"
    assert m.settings["alpha"] == 0.75 and m.settings["radius_factor"] == 0.003
    assert m.settings["light_paths"] == 256 and m.settings["max_length"] == 10
    assert cfg.reference.algorithm == "vcm" and cfg.reference.seed not in cfg.seeds()
    assert cfg.fit.octaves == 4 and cfg.fit.confidence == 0.95


@pytest.mark.parametrize(
    "snippet, key, words",
    [
        ('[[methods]]\nalgorithm = "vcm"\ncolour = 3\n', "methods[1].colour", "unknown key"),
        ('[[methods]]\nalgorithm = "pt"\nalhpa = 0.5\n', "methods[1].alhpa", "unknown key"),
        (
            '[[methods]]\nalgorithm = "vmc"\n',
            "methods[1].algorithm",
            "allowed: el, pt, lt, ppm, sppm, bpm, bpt, vcm",
        ),
        ('[[methods]]\nname = "x"\n', "methods[1].algorithm", "missing required key"),
        ('[[methods]]\nalgorithm = "ppm"\nalpha = 1.5\n', "methods[1].alpha", "<= 1"),
        ('[[methods]]\nalgorithm = "ppm"\nalpha = [0.5, 0.0]\n', "methods[1].alpha[1]", "> 0"),
        (
            '[[methods]]\nalgorithm = "vcm"\ntechniques = ["nee", "merg"]\n',
            "methods[1].techniques[1]",
            "allowed",
        ),
        (
            '[[methods]]\nalgorithm = "vcm"\nschedule = "linear"\n',
            "methods[1].schedule",
            "knaus-zwicker",
        ),
        ('[[methods]]\nalgorithm = "vcm"\nlight_paths = 0\n', "methods[1].light_paths", ">= 1"),
        ('[[methods]]\nalgorithm = "vcm"\nradius_factor = -1\n', "methods[1].radius_factor", "> 0"),
        ('[[methods]]\nalgorithm = "vcm"\nmax_length = true\n', "methods[1].max_length", "integer"),
        ('[[methods]]\nalgorithm = "pt"\n', "methods[1].name", "two methods are named 'pt'"),
        ("[masks.m]\nrect = [0, 0, 20, 4]\n", "masks.m.rect", "x1 <= 16"),
        ("[masks.m]\nrect = [0, 0, 4]\n", "masks.m.rect", "[x0, y0, x1, y1]"),
        (
            "[masks.m]\nrect = [0, 0, 4, 4]\nrect_fraction = [0, 0, 1, 1]\n",
            "masks.m",
            "exactly one",
        ),
        (
            '[masks.m]\nrect = [0, 0, 4, 4]\nscenes = ["nope"]\n',
            "masks.m.scenes",
            "cbox-spheres-ceiling",
        ),
        ("[masks.all]\nrect = [0, 0, 4, 4]\n", "masks.all", "whole image"),
        ("[reference]\nseed = 2\n", "reference.seed", "repetition seed"),
        ("[reference]\niterations = 4\nchunks = 8\n", "reference.chunks", "<="),
        ("[reference]\nalpha = [0.5, 0.6]\n", "reference.alpha", "cannot be swept"),
        ('[reference]\nfile = "missing.exr"\n', "reference.file", "not found"),
        ('[reference]\nfiles = { other = "x.exr" }\n', "reference.files.other", "unknown key"),
        ("[fit]\nwindow = [64, 8]\n", "fit.window", "lowest < highest"),
        ("[fit]\nconfidence = 1.0\n", "fit.confidence", "< 1"),
        ('[plots]\nformats = ["png", "gif"]\n', "plots.formats", "allowed: png, pdf, svg"),
        ('[plots]\ninset = "nomask"\n', "plots.inset", "got 'nomask'"),
        (
            '[masks.m]\nrect = [0, 0, 4, 4]\n[plots]\ninset = ["m", "nomask"]\n',
            "plots.inset",
            "got 'nomask'; allowed: m",
        ),
        ("[metrics]\nrel_epsilon = 0\n", "metrics.rel_epsilon", "> 0"),
        ('[fit]\nestimator = "median"\n', "fit.estimator", "allowed: mean, median-of-means"),
        ("[fit]\ngroups = 4\n", "fit.groups", "applies only to estimator"),
        (
            '[fit]\nestimator = "median-of-means"\n',
            "fit.estimator",
            "needs at least 16 repetitions",
        ),
        ('[fit]\nestimator = "median-of-means"\ngroups = 1\n', "fit.groups", ">= 2"),
    ],
)
def test_bad_values_name_the_key(tmp_path, snippet, key, words):
    msg = error(tmp_path, BASE + snippet)
    assert f": {key}: " in msg, msg
    assert words in msg, msg
    assert "exp.toml" in msg


@pytest.mark.parametrize(
    "text, key, words",
    [
        (
            BASE.replace("iterations = [4, 8, 16]", "iterations = [4, 16, 8]"),
            "checkpoints.iterations[2]",
            "increase",
        ),
        (
            BASE.replace("iterations = [4, 8, 16]", "iterations = [4]\ntime = [1.0]"),
            "checkpoints",
            "exactly one",
        ),
        (
            BASE.replace("iterations = [4, 8, 16]", "powers_of_two = [5, 2]"),
            "checkpoints.powers_of_two",
            "lowest",
        ),
        (
            BASE.replace("iterations = [4, 8, 16]", "time = [0.0, 1.0]"),
            "checkpoints.time[0]",
            "> 0",
        ),
        (
            BASE.replace('scenes = ["cbox-spheres-ceiling"]', 'scenes = ["no-such-scene"]'),
            "scenes[0]",
            "unknown scene",
        ),
        (
            BASE.replace("resolution = 16", "resolution = [16, 16, 3]"),
            "resolution",
            "[WIDTH, HEIGHT]",
        ),
        (BASE.replace("repetitions = 2", "repetitions = 0"), "repetitions", ">= 1"),
        (
            BASE.replace("repetitions = 2", 'repetitions = 2\ntime_basis = "gpu"'),
            "time_basis",
            "allowed: cpu, wall",
        ),
        (BASE.replace('[[methods]]\nalgorithm = "pt"\n', ""), "methods", "missing required key"),
    ],
)
def test_bad_structure_names_the_key(tmp_path, text, key, words):
    msg = error(tmp_path, text)
    assert f": {key}: " in msg, msg
    assert words in msg, msg


def test_unknown_top_level_key(tmp_path):
    msg = error(tmp_path, "colour = 3\n" + BASE)
    assert ": colour: unknown key; allowed: name, description, scenes" in msg


def test_not_toml_and_missing_file(tmp_path):
    assert "not valid TOML" in error(tmp_path, "scenes = [\n")
    with pytest.raises(VmlabError, match="not found"):
        load_config(str(tmp_path / "nope.toml"))


def test_sweep_is_cartesian_product(tmp_path):
    cfg = load(
        tmp_path,
        BASE.replace(
            'algorithm = "pt"',
            'algorithm = "ppm"\nalpha = [0.5, 0.75, 0.9]\nradius_factor = [0.001, 0.003]',
        ),
    )
    assert len(cfg.methods) == 6
    got = {(m.settings["alpha"], m.settings["radius_factor"]) for m in cfg.methods}
    assert got == {(a, r) for a in (0.5, 0.75, 0.9) for r in (0.001, 0.003)}
    names = [m.name for m in cfg.methods]
    assert len(set(names)) == 6
    assert names[0] == "ppm-alpha0.5-radius_factor0.001"
    assert all(m.swept == ("alpha", "radius_factor") for m in cfg.methods)


def test_sweep_name_template_and_label(tmp_path):
    cfg = load(
        tmp_path,
        BASE.replace(
            'algorithm = "pt"',
            'name = "ppm-a{alpha}"\nlabel = "PPM a={alpha}"\n'
            'algorithm = "ppm"\nalpha = [0.5, 0.6666666666666666]',
        ),
    )
    assert [m.name for m in cfg.methods] == ["ppm-a0.5", "ppm-a0.666667"]
    assert cfg.methods[1].label == "PPM a=0.666667"
    msg = error(tmp_path, BASE.replace('algorithm = "pt"', 'name = "x{beta}"\nalgorithm = "ppm"'))
    assert "methods[0].name" in msg and "{alpha}" in msg


def test_techniques_subset_versus_sweep(tmp_path):
    cfg = load(
        tmp_path,
        BASE.replace('algorithm = "pt"', 'algorithm = "vcm"\ntechniques = ["merge", "nee"]'),
    )
    assert len(cfg.methods) == 1 and cfg.methods[0].settings["techniques"] == ("nee", "merge")
    cfg = load(
        tmp_path,
        BASE.replace(
            'algorithm = "pt"', 'algorithm = "vcm"\ntechniques = [["nee"], ["conn", "lt"]]'
        ),
    )
    assert [m.settings["techniques"] for m in cfg.methods] == [("nee",), ("conn", "lt")]
    assert [m.name for m in cfg.methods] == ["vcm-techniquesnee", "vcm-techniquesconn+lt"]


def test_algorithm_sweep_names(tmp_path):
    cfg = load(tmp_path, BASE.replace('algorithm = "pt"', 'algorithm = ["bpt", "vcm"]'))
    assert [m.name for m in cfg.methods] == ["bpt", "vcm"]


def test_duplicate_sweep_value(tmp_path):
    msg = error(tmp_path, BASE.replace('algorithm = "pt"', 'algorithm = "ppm"\nalpha = [0.5, 0.5]'))
    assert "methods[0].alpha[1]" in msg and "twice" in msg


def test_method_checkpoints_override_and_masks(tmp_path):
    cfg = load(
        tmp_path,
        BASE + '[[methods]]\nname = "t"\nalgorithm = "vcm"\ncheckpoints = { time = [0.5, 1.0] }\n'
        "[masks.corner]\nrect_fraction = [0.0, 0.0, 0.5, 0.25]\n",
    )
    assert cfg.methods[1].checkpoints.kind == "time" and cfg.methods[1].checkpoints.values == (
        0.5,
        1.0,
    )
    assert cfg.methods[0].checkpoints.kind == "iterations"
    assert cfg.masks[0].rect == (0, 0, 8, 4)
    assert cfg.masks_for("cbox-spheres-ceiling") == cfg.masks


def test_resolved_config_round_trips(tmp_path):
    text = (
        BASE.replace('algorithm = "pt"', 'name = "p{alpha}"\nalgorithm = "ppm"\nalpha = [0.5, 0.8]')
        + '[[methods]]\nname = "t"\nalgorithm = "vcm"\ntechniques = ["nee", "merge"]\n'
        "checkpoints = { time = [0.5, 1.0] }\n"
        '[masks.corner]\nrect_fraction = [0.0, 0.0, 0.5, 0.25]\nscenes = ["cbox-spheres-ceiling"]\n'
        "[reference]\niterations = 64\nradius_factor = 0.01\n[fit]\nwindow = [4, 16]\n"
    )
    cfg = load(tmp_path, text)
    again = load_config(write(tmp_path, resolved_toml(cfg), "resolved.toml"))
    assert [(m.name, m.label, m.settings, m.checkpoints) for m in again.methods] == [
        (m.name, m.label, m.settings, m.checkpoints) for m in cfg.methods
    ]
    assert again.masks == cfg.masks
    assert again.reference.settings == cfg.reference.settings
    assert again.reference.iterations == 64
    assert again.fit.window == (4.0, 16.0)
    assert resolved_toml(again) == resolved_toml(cfg)


def test_method_facts_follow_the_engine_technique_sets(tmp_path):
    """Which methods merge, and which merge only (so the Knaus-Zwicker rates are their theory),
    follows from the techniques each enables, presets and subsets alike."""
    from vmlab.exp.fit import theory

    methods = [
        ("ppm", None),
        ("bpm", None),
        ("vcm", None),
        ("bpt", None),
        ("vcm", ["merge"]),
        ("vcm", ["conn", "nee"]),
        ("bpm", ["merge"]),
        ("lt", None),
        ("sppm", None),
    ]
    text = BASE.replace(
        '[[methods]]\nalgorithm = "pt"\n',
        "".join(
            f'[[methods]]\nname = "m{i}"\nalgorithm = "{a}"\n'
            + (f"techniques = {t!r}\n".replace("'", '"') if t else "")
            for i, (a, t) in enumerate(methods)
        ),
    )
    cfg = load(tmp_path, text)
    assert [m.uses_merging for m in cfg.methods] == [
        True,
        True,
        True,
        False,
        True,
        False,
        True,
        False,
        True,
    ]
    assert [m.merging_only for m in cfg.methods] == [
        True,
        True,
        False,
        False,
        True,
        False,
        True,
        False,
        True,
    ]
    slopes = [theory(m.settings).get("theory_slope") for m in cfg.methods]
    kz = -min(0.75, 2 * (1 - 0.75))
    assert slopes == [kz, kz, None, -1.0, kz, -1.0, kz, -1.0, kz]
    assert tuple(ALGORITHMS) == ("el", "pt", "lt", "ppm", "sppm", "bpm", "bpt", "vcm")


def test_shipped_configs_are_valid():
    from vmlab.configs import builtin_experiments, experiment_path

    names = builtin_experiments()
    assert {"convergence", "alpha-sweep", "equal-time", "radius-scale", "quick"} <= set(names)
    for name in names:
        cfg = load_config(experiment_path(name))
        assert cfg.methods and cfg.scenes


def test_shipped_experiments_are_found_by_name_from_any_folder(tmp_path, monkeypatch):
    from vmlab.configs import experiment_path

    monkeypatch.chdir(tmp_path)
    assert experiment_path("quick").endswith(os.path.join("experiments", "quick.toml"))
    with pytest.raises(VmlabError, match="shipped experiments: .*quick"):
        experiment_path("quik")
    with pytest.raises(VmlabError, match="nope.toml: experiment config not found"):
        experiment_path("nope.toml")


def test_build_config_without_file_checks():
    cfg = build_config(
        {
            "scenes": ["somewhere/else.toml"],
            "checkpoints": {"iterations": [1, 2]},
            "methods": [{"algorithm": "pt"}],
        },
        "<doc>",
        check_files=False,
    )
    assert cfg.scenes[0].key == "else"
