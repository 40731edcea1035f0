"""The built-in scenes (scenes/) and experiment configs (experiments/): package data, so that an
installed vmlab finds them wherever it runs from.

`tools/generate_cornell.py` and `tools/generate_library.py` write the generated scene files here.
"""

import os
from importlib.resources import files

from ..errors import VmlabError

# Mesh and texture readers need real files, so the package must be installed as a folder (as pip
# installs a wheel), not imported from a zip archive.
SCENE_DIR = os.fspath(files(__name__) / "scenes")
EXPERIMENT_DIR = os.fspath(files(__name__) / "experiments")


def _names(folder):
    if not os.path.isdir(folder):
        return []
    return sorted(f[:-5] for f in os.listdir(folder) if f.endswith(".toml"))


def builtin_scenes():
    """Names of the built-in scenes (scenes/*.toml)."""
    return _names(SCENE_DIR)


def builtin_experiments():
    """Names of the shipped experiment configs (experiments/*.toml)."""
    return _names(EXPERIMENT_DIR)


def experiment_path(config):
    """A shipped experiment's name or a path -> the config file's path."""
    config = os.fspath(config)
    if os.path.isfile(config):
        return config
    candidate = os.path.join(EXPERIMENT_DIR, config + ".toml")
    if os.path.isfile(candidate):
        return candidate
    if config.endswith(".toml") or os.sep in config or "/" in config:
        raise VmlabError(f"{config}: experiment config not found")
    raise VmlabError(
        f"{config}: no such file and no shipped experiment of that name; shipped experiments: "
        f"{', '.join(builtin_experiments())} (`vmlab experiments` lists them)"
    )
