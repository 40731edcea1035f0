"""Memory a render needs, checked against what the machine has before any work starts.

The estimate is a lower bound: the arrays one iteration certainly holds at once, counted from the
engine's own layout (bytes per row). The film lives throughout; the light pass and the camera pass
follow each other, so the peak is at least the film plus the larger of the two:

    film             per pixel: sums 2 x 24 (the renderer's film and the iteration's), plus
                     2 x 2 x 24 per technique layer
    light pass       per light path: its PathState row 224 (engine/state.py: 26 doubles, 3 int32,
                     4 bools), queue index 8, the light-tracing splats of its queue row 64
                     (6 doubles, 2 int64), and with connections or merging room for one stored
                     vertex (LightVertices row 176: 20 doubles, 2 int32, 1 int64)
    camera pass      per pixel: its PathState row 224 and queue index 8 (eye light the same);
                     plus the stored light vertices (176 each) with their merge records
                     (10 doubles), the grid's copy of their positions (3 doubles) and its index,
                     slot and bucket start (3 int64)

Renders with per-pixel merge factors (SPPM radii, variance-aware MIS) add the affine coefficients
vc_b, vm_d (2 doubles) to every PathState row and stored vertex and R_VM_D to the merge record;
the non-recursive MIS adds R_PATH (state.record_width), its density lists are not counted.

Embree's ray rows are per thread and chunk, not per path, and are not counted.
Paths store about two vertices each in a closed box, so a render refused here could never have
fitted. The limit is the memory available now (MemAvailable, within a cgroup's limit);
`--max-memory SIZE` or VMLAB_MAX_MEMORY (e.g. 64G, or off) replaces it.
"""

import os
import re

from .errors import VmlabError

FILM_BYTES = 2 * 24  # per pixel
LAYER_BYTES = 2 * 2 * 24  # per pixel and technique layer
PATH_STATE_BYTES = (
    26 * 8 + 3 * 4 + 4 + 8
)  # a PathState row (uv, ns; textured rows not counted), queue index
LIGHT_PATH_BYTES = PATH_STATE_BYTES + 6 * 8 + 2 * 8
STORED_VERTEX_BYTES = 20 * 8 + 2 * 4 + 8
CAMERA_PATH_BYTES = PATH_STATE_BYTES
EYE_RAY_BYTES = PATH_STATE_BYTES
MERGE_RECORD_BYTES = 10 * 8  # state.record_width of an ordinary render
MERGE_VERTEX_BYTES = (
    MERGE_RECORD_BYTES + 3 * 8 + 3 * 8
)  # the record, the grid's position, index, slot, start
AFFINE_BYTES = (
    2 * 8
)  # vc_b, vm_d per PathState row and stored vertex (per-pixel merge factors only)

_UNITS = {"": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


def render_bytes(
    width,
    height,
    light_paths=0,
    layers=0,
    stores_vertices=True,
    camera=CAMERA_PATH_BYTES,
    pixel=False,
    full=False,
):
    """Lower bound on the bytes one iteration holds (see the module docstring); `camera` is the
    camera pass's bytes per pixel (0: light tracing only); pixel: per-pixel merge factors; full:
    the non-recursive MIS."""
    n_pix, n_light = int(width) * int(height), int(light_paths)
    affine = AFFINE_BYTES if pixel else 0
    record = (
        2 * 8 if pixel else (8 if full else 0)
    )  # R_PATH and R_VM_D, or R_PATH alone (state.record_width)
    vertices = n_light * (STORED_VERTEX_BYTES + affine) if stores_vertices else 0
    light = n_light * (LIGHT_PATH_BYTES + affine) + vertices
    merge = n_light * (MERGE_VERTEX_BYTES + record)
    cam = n_pix * (camera + affine) + (vertices + merge if stores_vertices else 0) if camera else 0
    return n_pix * (FILM_BYTES + LAYER_BYTES * int(layers)) + max(light, cam)


def parse_size(text, flag="--max-memory"):
    """'64G' -> bytes; 'off' -> None (no check). Plain numbers are bytes."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        if text <= 0:
            raise VmlabError(f"{flag}: expected a positive size, got {text!r}")
        return int(text)
    t = str(text).strip().lower()
    if t in ("off", "none", "unlimited"):
        return None
    m = re.fullmatch(r"([0-9]*\.?[0-9]+)\s*([kmgt]?)i?b?", t)
    if not m or float(m.group(1)) <= 0:
        raise VmlabError(f"{flag}: expected a size such as 512M, 8G or 1.5T (or off), got {text!r}")
    return int(float(m.group(1)) * _UNITS[m.group(2)])


def available_bytes():
    """Memory available to this process now: MemAvailable, capped by a cgroup v2 / v1 limit."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None
    for limit_file, usage_file in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ):
        try:
            with open(limit_file) as f:
                limit = f.read().strip()
            with open(usage_file) as f:
                usage = int(f.read().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit():
            avail = min(avail, max(0, int(limit) - usage))
        break
    return avail


def memory_limit(max_memory=None):
    """(limit in bytes or None for no check, where the limit came from)."""
    if max_memory is None:
        env = os.environ.get("VMLAB_MAX_MEMORY")
        if env:
            return parse_size(env, "VMLAB_MAX_MEMORY"), "VMLAB_MAX_MEMORY"
        return available_bytes(), "available memory"
    return parse_size(max_memory), "--max-memory"


def _gib(n):
    return f"{n / (1 << 30):.2f} GiB" if n >= (1 << 28) else f"{n / (1 << 20):.0f} MiB"


def light_load(algorithm, techniques, light_paths):
    """(light paths traced, whether they store vertices, the camera pass's bytes per pixel)."""
    from .engine import ALGORITHMS

    kind = ALGORITHMS[algorithm]["integrator"]
    if kind == "eye_light":
        return 0, False, EYE_RAY_BYTES
    t = set(techniques)
    traced = light_paths if t & {"lt", "conn", "merge"} else 0
    return traced, bool(t & {"conn", "merge"}), 0 if kind == "light_tracing" else CAMERA_PATH_BYTES


def check_memory(
    width,
    height,
    light_paths,
    layers=0,
    stores_vertices=True,
    camera=CAMERA_PATH_BYTES,
    max_memory=None,
    what="a render",
    flag="--resolution",
    pixel=False,
    full=False,
):
    """Refuse, naming the flags to change, a render whose lower-bound memory exceeds the limit
    (pixel, full: render_bytes)."""
    need = render_bytes(width, height, light_paths, layers, stores_vertices, camera, pixel, full)
    limit, source = memory_limit(max_memory)
    if limit is not None and need > limit:
        paths = f" with {light_paths} light paths per iteration" if light_paths else ""
        raise VmlabError(
            f"{flag}: {what} at {width}x{height}{paths} needs at least {_gib(need)}, more than "
            f"the {_gib(limit)} of {source}; "
            f"lower the resolution{' or the light paths' if paths else ''}"
            ", or raise the limit with --max-memory SIZE (or VMLAB_MAX_MEMORY)"
        )
    return need


def check_experiment_memory(cfg):
    """Every method's and the reference's renders at the experiment's resolution, before any
    work."""
    from .engine import resolve_techniques

    w, h = cfg.resolution
    runs = [(f"methods {m.name}", m) for m in cfg.methods] + [("the reference", cfg.reference)]
    for name, m in runs:
        techniques = resolve_techniques(m.algorithm, m.settings.get("techniques"))[0]
        light, stores, camera = light_load(
            m.algorithm, techniques, m.settings.get("light_paths") or w * h
        )
        check_memory(
            w,
            h,
            light,
            stores_vertices=stores,
            camera=camera,
            what=name,
            flag=f"{cfg.file}: resolution",
        )
