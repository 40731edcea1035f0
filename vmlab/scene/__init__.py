"""Scenes: the TOML format, the built-in scenes (vmlab/configs/scenes/), and the flat arrays
kernels use."""

import os

from ..configs import SCENE_DIR, builtin_scenes
from ..errors import VmlabError
from .format import build_scene, load_scene_file
from .scene import Scene, SceneArrays


def resolve_scene_path(scene):
    """A built-in scene name or a path (TOML, or Mitsuba XML) -> the scene file's path."""
    scene = os.fspath(scene)
    if os.path.isfile(scene):
        return scene
    candidate = os.path.join(SCENE_DIR, scene + ".toml")
    if os.path.isfile(candidate):
        return candidate
    if scene.endswith((".toml", ".xml")) or os.sep in scene:
        raise VmlabError(f"{scene}: scene file not found")
    raise VmlabError(
        f"--scene: unknown scene {scene!r}; built-in scenes: {', '.join(builtin_scenes())} "
        "(or give a path to a .toml or Mitsuba .xml scene file)"
    )


def load_scene(scene, defines=None, strict=False):
    """A `Scene` from a built-in name, a path (.toml, or Mitsuba .xml: defines are its -D
    parameters, strict makes its warnings errors), or a `Scene` (returned as is)."""
    if isinstance(scene, Scene):
        return scene
    path = resolve_scene_path(scene)
    if path.lower().endswith(".xml"):
        from .mitsuba_xml import load_xml

        return load_xml(path, defines, strict)
    if defines:
        raise VmlabError(f"-D: parameters are for Mitsuba XML scenes; {path} is a TOML scene")
    return load_scene_file(path)


__all__ = [
    "Scene",
    "SceneArrays",
    "build_scene",
    "builtin_scenes",
    "load_scene",
    "load_scene_file",
    "resolve_scene_path",
    "SCENE_DIR",
]
