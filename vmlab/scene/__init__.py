"""Scenes: the TOML format, the built-in scenes in configs/scenes/, and the flat arrays kernels use."""
import os

from ..errors import VmlabError
from .format import build_scene, load_scene_file
from .scene import Scene, SceneArrays

SCENE_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                         "configs", "scenes")


def builtin_scenes():
    """Names of the built-in scenes (configs/scenes/*.toml)."""
    if not os.path.isdir(SCENE_DIR):
        return []
    return sorted(f[:-5] for f in os.listdir(SCENE_DIR) if f.endswith(".toml"))


def resolve_scene_path(scene):
    """A built-in scene name or a path -> the TOML file's path."""
    scene = os.fspath(scene)
    if os.path.isfile(scene):
        return scene
    candidate = os.path.join(SCENE_DIR, scene + ".toml")
    if os.path.isfile(candidate):
        return candidate
    if scene.endswith(".toml") or os.sep in scene:
        raise VmlabError(f"{scene}: scene file not found")
    raise VmlabError(f"--scene: unknown scene {scene!r}; built-in scenes: {', '.join(builtin_scenes())} "
                     "(or give a path to a .toml scene file)")


def load_scene(scene):
    """A `Scene` from a built-in name, a path, or a `Scene` (returned as is)."""
    if isinstance(scene, Scene):
        return scene
    return load_scene_file(resolve_scene_path(scene))


__all__ = ["Scene", "SceneArrays", "build_scene", "builtin_scenes", "load_scene", "load_scene_file",
           "resolve_scene_path", "SCENE_DIR"]
