"""Scenes: the TOML format, the built-in scenes (vmlab/configs/scenes/), and the flat arrays
kernels use."""

import functools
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


def scene_render_defaults(scene):
    """{resolution, max_length} a scene asks for ([film], [integrator]); {} for none."""
    if isinstance(scene, Scene):
        return getattr(scene, "render_defaults", {})
    try:
        path = resolve_scene_path(scene)
    except VmlabError:
        return {}  # the Renderer reports the bad scene itself
    st = os.stat(path)
    return dict(_file_defaults(os.path.abspath(path), st.st_mtime_ns, st.st_size))


@functools.lru_cache(maxsize=64)
def _file_defaults(path, mtime, size):
    if path.lower().endswith(".xml"):
        from .mitsuba_xml import read_xml

        try:
            doc = read_xml(path)[0]
        except VmlabError:
            return ()
    else:
        from .format import tomllib

        try:
            with open(path, "rb") as f:
                doc = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError):
            return ()
    out = {}
    film, integ = doc.get("film"), doc.get("integrator")
    if (
        isinstance(film, dict)
        and isinstance(film.get("width"), int)
        and isinstance(film.get("height"), int)
    ):
        out["resolution"] = (film["width"], film["height"])
    if isinstance(integ, dict) and isinstance(integ.get("max_depth"), int):
        out["max_length"] = integ["max_depth"]
    return tuple(out.items())


__all__ = [
    "Scene",
    "SceneArrays",
    "build_scene",
    "builtin_scenes",
    "load_scene",
    "load_scene_file",
    "resolve_scene_path",
    "scene_render_defaults",
    "SCENE_DIR",
]
