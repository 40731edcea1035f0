"""The renderers an experiment uses, here and on Dask workers: how they are made, warmed up, and
how a sequential algorithm's state is taken from them."""

from ..render import cached_renderer
from ..scene import load_scene
from ..settings import RenderSettings


def default_factory():
    """Renderer factory over vmlab.render.cached_renderer: each scene is loaded once, and each
    (scene, settings) builds its ray-query structures once."""
    scenes = {}

    def make(scene, **kwargs):
        if scene not in scenes:
            scenes[scene] = load_scene(scene)
        return cached_renderer(RenderSettings(scene=scenes[scene], **kwargs), scene_key=scene)

    return make


def warm_up(renderer):
    """Compile and allocate outside the timed region, on a twin that shares the renderer's scene
    structures but not its film or state (a sequential algorithm's state must not advance)."""
    twin = renderer.with_seed(renderer.seed) if hasattr(renderer, "with_seed") else renderer
    twin.render_chunk(1, 1)


def snapshot(renderer):
    """A sequential algorithm's state to commit with a checkpoint (engine/sppm.py), or None."""
    seq = getattr(renderer, "sequential_state", None)
    return None if seq is None else seq.snapshot()
