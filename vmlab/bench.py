"""`vmlab bench`: seconds per iteration, ray rate, where the time goes, compile time, peak memory.

Each (scene, resolution, algorithm) runs in its own subprocess so peak memory (ru_maxrss)
belongs to that configuration alone. Time is split with cProfile: numba kernels are
the dispatcher calls of vmlab's @njit functions, ray queries are what `Accel` measured
(Embree separately), and glue is the rest (numpy compaction, allocation, Python).
The reference column is SmallVCM (C++, OpenMP on 2 cores) on this machine, quoted
from the performance issue; vmlab / reference below 1 is faster.
"""
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

ALGORITHMS = ("pt", "lt", "ppm", "bpm", "bpt", "vcm")
REFERENCE = {  # SmallVCM, cbox-spheres-ceiling, seconds per iteration, 2 cores
    256: dict(pt=0.073, lt=0.056, ppm=0.069, bpm=0.127, bpt=0.151, vcm=0.212),
    512: dict(pt=0.262, lt=0.221, ppm=0.342, bpm=0.719, bpt=0.611, vcm=1.049),
}
MESH_SCENE = "mesh-1m"


def mesh_scene_path(cache_dir, subdivisions=8):
    """A Cornell box holding a displaced icosphere of 20 * 4^subdivisions triangles (1.3M at 8)."""
    import numpy as np
    import trimesh

    from .scene import resolve_scene_path

    os.makedirs(cache_dir, exist_ok=True)
    ply = os.path.join(cache_dir, f"displaced-sphere-{subdivisions}.ply")
    if not os.path.exists(ply):
        m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.6)
        v = m.vertices
        bump = 1 + 0.08 * np.sin(9 * v[:, 0]) * np.sin(11 * v[:, 1]) * np.sin(7 * v[:, 2] + 1)
        m.vertices = v * bump[:, None] + [0.0, 0.2, -0.55]
        m.export(ply)
    with open(resolve_scene_path("cbox-empty-ceiling")) as f:
        base = f.read()
    path = os.path.join(cache_dir, f"{MESH_SCENE}.toml")
    with open(path, "w") as f:
        f.write(base.replace('name = "cbox-empty-ceiling"', f'name = "{MESH_SCENE}"') +
                f'\n[[shapes]]\ntype = "mesh"\nfile = "{os.path.basename(ply)}"\nmaterial = "white"\n')
    return path


def measure(scene, algorithm, resolution, iterations):
    """Run in this process: one warm-up iteration, then `iterations` timed ones."""
    import cProfile
    import pstats
    import resource

    import numba

    from .render import Renderer

    t0 = time.perf_counter()
    r = Renderer(scene, algorithm=algorithm, resolution=resolution)
    r.run(iterations=1)
    first = time.perf_counter() - t0
    times, kernel, rays, embree, queries = [], 0.0, 0, 0.0, 0.0
    prof = cProfile.Profile()
    for _ in range(iterations):
        a_rays, a_emb, a_all = r.accel.rays_traced, r.accel.embree_seconds, r.accel.seconds
        t = time.perf_counter()
        prof.enable()
        r.run(iterations=1)
        prof.disable()
        times.append(time.perf_counter() - t)
        rays += r.accel.rays_traced - a_rays
        embree += r.accel.embree_seconds - a_emb
        queries += r.accel.seconds - a_all
    st = pstats.Stats(prof)
    for (file, line, name), (cc, nc, tt, ct, callers) in st.stats.items():
        if "vmlab" in file and (name, file) in _kernel_names():
            kernel += tt
    total = sum(times)
    return dict(scene=r.scene.name, algorithm=algorithm, resolution=resolution, iterations=iterations,
                seconds_per_iteration=statistics.median(times), seconds_min=min(times), rays_per_second=rays / total,
                share_embree=embree / total, share_spheres=(queries - embree) / total,
                share_kernels=kernel / total, share_glue=max(0.0, 1 - queries / total - kernel / total),
                first_iteration_seconds=first, light_vertices=r.light_vertices,
                peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, threads=numba.get_num_threads())


def _kernel_names():
    """(function name, file) of every numba dispatcher vmlab defines."""
    import importlib
    import inspect

    import numba.core.registry

    out = set()
    for mod in ("vmlab.mergegrid", "vmlab.engine.lightpass", "vmlab.engine.camerapass",  # accel: in queries
                "vmlab.engine.eyelight"):
        m = importlib.import_module(mod)
        for name, obj in vars(m).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher):
                out.add((obj.py_func.__name__, inspect.getsourcefile(obj.py_func)))
    return out


def _child(args):
    print(json.dumps(measure(*args)))


def _spawn(scene, algorithm, resolution, iterations, env=None):
    code = ("import sys, vmlab.bench as b; b._child((sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])))")
    p = subprocess.run([sys.executable, "-c", code, scene, algorithm, str(resolution), str(iterations)],
                       capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"benchmark of {algorithm} on {scene} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def compile_times():
    """Cold (empty numba cache) and warm start-up: wall time to the first finished iteration of vcm and pt."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, VMLAB_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            t = time.perf_counter()
            code = "import vmlab; [vmlab.render('cbox-spheres-ceiling', a, iterations=1, resolution=16) for a in ('pt', 'vcm')]"
            subprocess.run([sys.executable, "-c", code], check=True, env=env, capture_output=True)
            out[f"{label}_seconds"] = time.perf_counter() - t
    return out


def run_bench(out_path=None, resolutions=(256, 512), algorithms=ALGORITHMS, scenes=None, iterations=5,
              mesh=True, progress=True):
    from tqdm import tqdm

    from . import __version__

    scenes = list(scenes or ["cbox-spheres-ceiling", "cbox-glossy-mirror-ceiling"])
    if mesh:
        scenes.append(mesh_scene_path(os.path.join(os.path.expanduser("~"), ".cache", "vmlab", "bench")))
    jobs = [(s, a, r) for s in scenes for r in resolutions for a in algorithms]
    record = dict(vmlab_version=__version__, host=platform.node(), cpus=os.cpu_count(), python=platform.python_version(),
                  started=time.strftime("%Y-%m-%dT%H:%M:%S%z"), reference=REFERENCE, runs=[])
    record["compile"] = compile_times()
    for s, a, r in tqdm(jobs, desc="bench", disable=not progress):
        rec = _spawn(s, a, r, iterations)
        ref = REFERENCE.get(r, {}).get(a) if rec["scene"] == "cbox-spheres-ceiling" else None
        rec["reference_seconds"] = ref
        rec["ratio_to_reference"] = rec["seconds_per_iteration"] / ref if ref else None
        record["runs"].append(rec)
        if out_path:
            with open(out_path, "w") as f:
                json.dump(record, f, indent=1)
    return record


def format_table(record):
    lines = [f"compile: cold {record['compile']['cold_seconds']:.1f} s, warm {record['compile']['warm_seconds']:.1f} s "
             "(two renders, process start to finish)",
             f"{'scene':28s} {'res':>4s} {'alg':4s} {'s/it':>8s} {'ref':>7s} {'ratio':>6s} {'Mray/s':>7s} "
             f"{'embree':>6s} {'sphere':>6s} {'kernel':>6s} {'glue':>5s} {'MB':>6s}"]
    for x in record["runs"]:
        ref = f"{x['reference_seconds']:.3f}" if x["reference_seconds"] else "-"
        ratio = f"{x['ratio_to_reference']:.2f}" if x["ratio_to_reference"] else "-"
        lines.append(f"{x['scene']:28s} {x['resolution']:4d} {x['algorithm']:4s} {x['seconds_per_iteration']:8.3f} "
                     f"{ref:>7s} {ratio:>6s} {x['rays_per_second'] / 1e6:7.2f} {x['share_embree']:6.0%} "
                     f"{x['share_spheres']:6.0%} {x['share_kernels']:6.0%} {x['share_glue']:5.0%} "
                     f"{x['peak_rss_mb']:6.0f}")
    return "\n".join(lines)
