"""vmlab: a research testbed for vertex connection and merging (Georgiev et al. 2012)."""

from ._numba_cache import configure as _configure_numba_cache  # noqa: E402
from ._version import __version__  # noqa: E402

NUMBA_CACHE = _configure_numba_cache()  # before any kernel module is imported

from .errors import VmlabError  # noqa: E402
from .render import Renderer, render  # noqa: E402  (binds vmlab.render to the function, not the module)
from .scene import builtin_scenes, load_scene  # noqa: E402

__all__ = ["Renderer", "VmlabError", "builtin_scenes", "load_scene", "render", "__version__"]
