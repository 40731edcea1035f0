"""`vmlab bench`: seconds per iteration, ray rate, where the time goes, compile time, peak memory.

Each (scene, resolution, algorithm) runs in its own subprocess so peak memory (ru_maxrss)
belongs to that configuration alone. Wall time is split three ways: batched ray queries
(Accel's closest-hit and occlusion kernels, with the float64 sphere tests of the same
rays), the other stage kernels (vmlab.parallel times each; camera_connect's shadow rays
are traced inside it, so they count here), and glue: the rest (Python, numpy queue
updates, allocation, and the serial kernels: light-tracing splats, merge-grid build,
vertex sort). Rays per second counts every ray, wherever it was traced. Each stage kernel's
rays are counted too (closest hit and occlusion apart, parallel.kernel_rays), and Embree's own
rate on rays like the engine's (raw_embree) turns them into ray fractions: the time the rays
would take Embree alone over the stage's, or the iteration's, time (docs/performance.md,
"Ray fraction").
With `--baseline PATH` a SmallVCM binary the user built runs the same scene, resolution
and iteration count interleaved with vmlab's runs (vmlab, SmallVCM, vmlab, SmallVCM ...);
each side keeps its best round and the ratio vmlab / SmallVCM (below 1 is faster) is of
times measured in this run only.
"""

import json
import os
import platform
import re
import statistics
import struct
import subprocess
import sys
import tempfile
import time

from .durable import write_text
from .errors import VmlabError

ALGORITHMS = ("pt", "lt", "ppm", "bpm", "bpt", "vcm")
MESH_SCENE = "mesh-1m"
# The built-in boxes under the names SmallVCM prints for them (its `-h` scene list);
# unmodified SmallVCM lists four of them, a patched one may list more.
SMALLVCM_SCENES = {
    "cbox-glossy-spheres-sun": "glossy small spheres + sun (directional)",
    "cbox-glossy-mirror-ceiling": "glossy large mirror sphere + ceiling (area)",
    "cbox-glossy-spheres-point": "glossy small spheres + point",
    "cbox-glossy-spheres-sky": "glossy small spheres + background (env. lighting)",
    "cbox-spheres-ceiling": "small spheres + ceiling (area)",
    "cbox-glass-ceiling": "large glass sphere + ceiling (area)",
    "cbox-empty-ceiling": "empty + ceiling (area)",
    "cbox-spheres-point": "small spheres + point",
}
SMALLVCM_RESOLUTION = 512  # what an unmodified SmallVCM renders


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
        f.write(
            base.replace('name = "cbox-empty-ceiling"', f'name = "{MESH_SCENE}"')
            + f'\n[[shapes]]\ntype = "mesh"\nfile = "{os.path.basename(ply)}"\nmaterial = "white"\n'
        )
    return path


RAW_RAYS = 1 << 18  # camera rays of the raw Embree batch (the bounce and shadow rays follow them)


def measure(scene, algorithm, resolution, iterations, raw_rays=RAW_RAYS):
    """Run in this process: one warm-up iteration, then `iterations` timed ones, counting each
    stage kernel's rays (parallel.count_rays); then Embree's own rate on rays like the engine's
    (raw_embree, `raw_rays` camera rays)."""
    import resource

    import numpy as np

    from . import parallel
    from .render import Renderer

    t0 = time.perf_counter()
    r = Renderer(scene, algorithm=algorithm, resolution=resolution)
    r.run(iterations=1)
    first = time.perf_counter() - t0
    times, rays, queries, kernels = [], 0, 0.0, 0.0
    per_kernel = dict(parallel.kernel_seconds)
    counting = parallel.count_rays
    parallel.count_rays = True
    try:
        per_rays = {k: v.copy() for k, v in parallel.kernel_rays.items()}
        apart = r.accel.rays_traced_apart
        for _ in range(iterations):
            a_rays, a_queries = r.accel.rays_traced, r.accel.seconds
            a_kernels = sum(parallel.kernel_seconds.values())
            t = time.perf_counter()
            r.run(iterations=1)
            times.append(time.perf_counter() - t)
            rays += r.accel.rays_traced - a_rays
            queries += r.accel.seconds - a_queries
            kernels += sum(parallel.kernel_seconds.values()) - a_kernels
        apart = r.accel.rays_traced_apart - apart
        stage_rays = {
            k: v - per_rays.get(k, np.zeros(2, np.int64)) for k, v in parallel.kernel_rays.items()
        }
    finally:
        parallel.count_rays = counting
    kernels -= queries  # the ray-query kernels run through parallel_for too
    total = sum(times)
    spent = {k: v - per_kernel.get(k, 0.0) for k, v in parallel.kernel_seconds.items()}
    split = {k: v / total for k, v in spent.items()}
    raw = raw_embree(r, raw_rays)
    closest, occluded = (int(x) for x in apart)
    stages = {
        k: stage_record(spent.get(k, 0.0), *stage_rays.get(k, (0, 0)), raw, iterations)
        for k in sorted(set(spent) | set(stage_rays), key=lambda k: -spent.get(k, 0.0))
        if spent.get(k, 0.0) > 0 or k in stage_rays and stage_rays[k].any()
    }
    at_raw = raw_seconds(closest, occluded, raw)
    return dict(
        scene=r.scene.name,
        algorithm=algorithm,
        resolution=resolution,
        iterations=iterations,
        triangles=r.accel.n_tri,
        seconds_per_iteration=statistics.median(times),
        seconds_min=min(times),
        rays_per_second=rays / total,
        rays_per_iteration=rays / iterations,
        closest_rays_per_iteration=closest / iterations,
        occluded_rays_per_iteration=occluded / iterations,
        raw_embree=raw,
        raw_rays_per_second=None if not at_raw else (closest + occluded) / at_raw,
        ray_fraction=None if at_raw is None else at_raw / total,
        share_queries=queries / total,
        share_kernels=max(0.0, kernels / total),
        share_glue=max(0.0, 1 - (queries + kernels) / total),
        first_iteration_seconds=first,
        light_vertices=r.light_vertices,
        kernel_shares=dict(sorted(split.items(), key=lambda kv: -kv[1])),
        stages=stages,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        threads=parallel.threads(),
    )


def raw_seconds(closest, occluded, raw):
    """Seconds Embree alone takes for that many closest-hit and occlusion rays at the raw rates
    (raw_embree); None where a rate needed is missing (no triangles)."""
    total = 0.0
    for n, rate in (
        (closest, raw["closest_rays_per_second"]),
        (occluded, raw["occluded_rays_per_second"]),
    ):
        if n:
            if not rate:
                return None
            total += n / rate
    return total


def stage_record(seconds, closest, occluded, raw, iterations):
    """One stage kernel's seconds and rays per iteration, and its ray fraction: the time its rays
    take Embree alone (raw_seconds) over the stage's time."""
    at_raw = raw_seconds(closest, occluded, raw)
    return dict(
        seconds_per_iteration=seconds / iterations,
        closest_rays_per_iteration=int(closest) / iterations,
        occluded_rays_per_iteration=int(occluded) / iterations,
        ray_fraction=at_raw / seconds if at_raw is not None and seconds > 0 else None,
    )


def representative_rays(renderer, n, seed=0):
    """Rays like the engine's on the renderer's scene and camera, in its queue order (pixel order):
    `n` camera rays through jittered raster points of pixels sorted in raster order (pinhole);
    from each camera hit, a bounce ray in a uniformly random direction of the hemisphere the
    camera ray came from; from each bounce hit, a shadow ray to the camera hit of another
    pixel (a connection; pairs whose ends face away from each other are dropped, as a zero
    contribution traces no ray). Origins and ends are offset as accel.spawn offsets them.
    Returns {"camera": (o, d), "bounce": (o, d), "shadow": (o, d, tmax)}. The batch is traced
    with Accel.closest_hit (spheres included), after the timed iterations."""
    import numpy as np

    from .layout import C_F, C_FWD, C_H, C_POS, C_RIGHT, C_UP, C_W

    rng = np.random.default_rng(seed)
    cam, accel = renderer.cam, renderer.accel
    w, h = int(cam[C_W]), int(cam[C_H])
    pix = np.sort(rng.integers(0, w * h, n))
    a = pix % w + rng.random(n) - 0.5 * w
    b = 0.5 * h - (pix // w + rng.random(n))
    d = cam[C_FWD : C_FWD + 3] * cam[C_F] + np.outer(a, cam[C_RIGHT : C_RIGHT + 3])
    d += np.outer(b, cam[C_UP : C_UP + 3])
    d /= np.linalg.norm(d, axis=1)[:, None]
    o = np.broadcast_to(cam[C_POS : C_POS + 3], d.shape).copy()
    tri_v = renderer.scene.arrays.tri_v

    def hits(o, d):
        """Hit points, facing normals (toward the ray's origin), spawn offsets of the rays that
        hit."""
        t, prim, _, _ = accel.closest_hit(o, d)
        ok = np.isfinite(t)
        o, d, t, prim = o[ok], d[ok], t[ok], prim[ok]
        p = o + t[:, None] * d
        nrm = np.empty_like(p)
        tri = prim < accel.n_tri
        v = tri_v[prim[tri]]
        nrm[tri] = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        s = accel.sph[prim[~tri] - accel.n_tri]
        nrm[~tri] = p[~tri] - s[:, :3]
        nrm /= np.linalg.norm(nrm, axis=1)[:, None]
        nrm[np.einsum("ij,ij->i", nrm, d) > 0] *= -1
        return p, nrm, accel.prim_eps[prim]

    p, pn, pe = hits(o, d)
    wb = rng.normal(size=p.shape)
    wb /= np.linalg.norm(wb, axis=1)[:, None]
    wb[np.einsum("ij,ij->i", wb, pn) < 0] *= -1
    ob = p + pe[:, None] * pn
    q, qn, qe = hits(ob, wb)
    target = rng.integers(0, len(p), len(q)) if len(p) else np.zeros(0, np.int64)
    start = q + qe[:, None] * qn
    end = p[target] + pe[target, None] * pn[target]
    sd = end - start
    tmax = np.linalg.norm(sd, axis=1)
    keep = tmax > 0
    sd[keep] /= tmax[keep, None]
    keep &= (np.einsum("ij,ij->i", sd, qn) > 0) & (np.einsum("ij,ij->i", sd, pn[target]) < 0)
    return {
        "camera": (o, d),
        "bounce": (ob, wb),
        "shadow": (start[keep], sd[keep], tmax[keep]),
    }


def raw_embree(renderer, n=RAW_RAYS, seed=0):
    """Embree's own rays per second on representative_rays of the renderer's scene
    (Accel.embree_rate: the engine's Embree calls in one batch, nothing else in the loop), on
    the engine's threads: closest hit over the camera and bounce rays together (and each apart),
    occlusion over the shadow rays; rates None without triangles."""
    import numpy as np

    rays = representative_rays(renderer, n, seed)
    accel = renderer.accel

    def rate(o, d, tfar=None, occlusion=False):
        tfar = np.full(len(o), np.inf) if tfar is None else tfar
        return accel.embree_rate(o, d, tfar, occlusion)

    (co, cd), (bo, bd) = rays["camera"], rays["bounce"]
    return dict(
        closest_rays_per_second=rate(np.concatenate([co, bo]), np.concatenate([cd, bd])),
        occluded_rays_per_second=rate(*rays["shadow"], occlusion=True),
        camera_rays_per_second=rate(co, cd),
        bounce_rays_per_second=rate(bo, bd),
        rays={k: len(v[0]) for k, v in rays.items()},
    )


def _child(args):
    print(json.dumps(measure(*args)))


def _spawn(scene, algorithm, resolution, iterations, env=None):
    code = (
        "import sys, vmlab.bench as b; "
        "b._child((sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])))"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, scene, algorithm, str(resolution), str(iterations)],
        capture_output=True,
        text=True,
        env=env,
    )
    if p.returncode != 0:
        raise RuntimeError(f"benchmark of {algorithm} on {scene} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def compile_times(algorithms=("pt", "vcm")):
    """Start-up of a first render (process start to the first finished 16x16 iteration), each
    algorithm in a fresh process: cold with an empty numba cache, then warm from that cache.
    Wall seconds, and the CPU seconds of the process and its warm-up helper (`_cpu_seconds`):
    on a shared machine the wall time depends on the load, the CPU time much less."""
    import resource

    def cpu():
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    out = {}
    for a in algorithms:
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, VMLAB_CACHE_DIR=cache)
            for label in ("cold", "warm"):
                t, c = time.perf_counter(), cpu()
                code = (
                    f"import vmlab; vmlab.render('cbox-spheres-ceiling', '{a}', "
                    "iterations=1, resolution=16)"
                )
                subprocess.run(
                    [sys.executable, "-c", code], check=True, env=env, capture_output=True
                )
                out[f"{a}_{label}_seconds"] = time.perf_counter() - t
                out[f"{a}_{label}_cpu_seconds"] = cpu() - c
    return out


class Baseline:
    """A SmallVCM binary given by the user: its scene list (from `-h`) and timed runs.

    SmallVCM runs whole iterations on each OpenMP thread and prints CPU seconds summed over
    its threads ("done in X s", C's clock()), so its time per iteration here is the wall time
    of the process over the iterations; the CPU seconds are recorded beside it. The image it
    writes (a BMP) tells the resolution it really rendered. `resolution_flag` names the
    option of a patched binary that sets the resolution (`FLAG N` for N x N); an unmodified
    one always renders 512 x 512."""

    def __init__(self, path, resolution_flag=None):
        if not (os.path.isfile(path) and os.access(path, os.X_OK)):
            raise VmlabError(f"--baseline: {path} is not an executable file")
        self.path = os.path.abspath(path)
        self.resolution_flag = resolution_flag
        p = subprocess.run([self.path, "-h"], capture_output=True, text=True, timeout=60)
        listed = self.scene_list(p.stdout)
        if not listed:
            raise VmlabError(f"--baseline: {path} printed no SmallVCM scene list for -h")
        self.scenes = {name: listed[sv] for name, sv in SMALLVCM_SCENES.items() if sv in listed}

    @staticmethod
    def scene_list(help_text):
        """{SmallVCM scene name: id} from the `-s` section of SmallVCM's help."""
        out, inside = {}, False
        for line in help_text.splitlines():
            if line.strip().startswith("-s"):
                inside = True
            elif line.strip().startswith("-"):
                inside = False
            elif inside and (m := re.match(r"\s+(\d+)\s+(\S.*?)\s*$", line)):
                out[m.group(2)] = int(m.group(1))
        return out

    def resolutions(self, wanted):
        return list(wanted) if self.resolution_flag else [SMALLVCM_RESOLUTION]

    def run(self, scene, algorithm, resolution, iterations):
        """One timed run: dict(seconds_per_iteration, cpu_seconds, resolution, iterations)."""
        with tempfile.TemporaryDirectory() as tmp:
            image = os.path.join(tmp, "baseline.bmp")
            cmd = [
                self.path,
                "-s",
                str(self.scenes[scene]),
                "-a",
                algorithm,
                "-i",
                str(iterations),
                "-o",
                image,
            ]
            if self.resolution_flag:
                cmd += [self.resolution_flag, str(resolution)]
            t = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp)
            wall = time.perf_counter() - t
            done = re.search(r"done in ([0-9.]+) s", p.stdout)
            if p.returncode != 0 or not done or not os.path.exists(image):
                raise VmlabError(
                    f"--baseline: `{' '.join(cmd)}` failed (exit {p.returncode}):\n"
                    f"{(p.stdout + p.stderr)[-1000:]}"
                )
            rendered = bmp_size(image)
        if rendered != (resolution, resolution):
            how = (
                f"{self.resolution_flag} {resolution} was not obeyed"
                if self.resolution_flag
                else "an unmodified SmallVCM renders 512x512; "
                "give --baseline-resolution-flag for a patched one"
            )
            raise VmlabError(
                f"--baseline: {self.path} rendered {rendered[0]}x{rendered[1]}, "
                f"not {resolution}x{resolution} ({how})"
            )
        return dict(
            seconds_per_iteration=wall / iterations,
            cpu_seconds=float(done.group(1)),
            resolution=resolution,
            iterations=iterations,
        )


def bmp_size(path):
    """(width, height) from a BMP's header."""
    with open(path, "rb") as f:
        head = f.read(26)
    if len(head) < 26 or head[:2] != b"BM":
        raise VmlabError(f"--baseline: {path} is not a BMP image")
    w, h = struct.unpack("<ii", head[18:26])
    return w, abs(h)


def load_average():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def run_bench(
    out_path=None,
    resolutions=(256, 512),
    algorithms=ALGORITHMS,
    scenes=None,
    iterations=6,
    mesh=True,
    progress=True,
    baseline=None,
    rounds=None,
    compile=True,
):
    """Benchmark every (scene, resolution, algorithm); with a `Baseline`, interleave its runs
    with vmlab's for `rounds` rounds (default 2) and keep each side's best. The record is
    rewritten after every configuration, so an interrupted run keeps what it finished."""
    from tqdm import tqdm

    from ._version import __version__

    scenes = list(scenes or ["cbox-spheres-ceiling", "cbox-glossy-mirror-ceiling"])
    if mesh:
        scenes.append(
            mesh_scene_path(os.path.join(os.path.expanduser("~"), ".cache", "vmlab", "bench"))
        )
    rounds = rounds or (2 if baseline else 1)
    jobs = [(s, a, r) for s in scenes for r in resolutions for a in algorithms]
    record = dict(
        vmlab_version=__version__,
        host=platform.node(),
        cpus=os.cpu_count(),
        python=platform.python_version(),
        started=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        load_average_start=load_average(),
        rounds=rounds,
        baseline=None
        if baseline is None
        else dict(
            path=baseline.path,
            resolution_flag=baseline.resolution_flag,
            scenes=baseline.scenes,
            resolutions=baseline.resolutions(resolutions),
        ),
        runs=[],
    )

    def save():  # after every run: an interrupted benchmark keeps what it measured
        if out_path:
            write_text(out_path, json.dumps(record, indent=1))

    if compile:
        record["compile"] = compile_times()
        save()
    for s, a, r in tqdm(jobs, desc="bench", disable=not progress):
        name = os.path.splitext(os.path.basename(s))[0] if s.endswith(".toml") else s
        base = (
            baseline is not None
            and name in baseline.scenes
            and r in baseline.resolutions(resolutions)
        )
        ours, theirs = [], []
        for _ in range(rounds):
            ours.append(_spawn(s, a, r, iterations))
            if base:
                theirs.append(baseline.run(name, a, r, iterations))
        rec = min(ours, key=lambda x: x["seconds_per_iteration"])
        rec["rounds_seconds"] = [x["seconds_per_iteration"] for x in ours]
        rec["load_average"] = load_average()
        if base:
            best = min(theirs, key=lambda x: x["seconds_per_iteration"])
            rec["baseline_seconds"] = best["seconds_per_iteration"]
            rec["baseline_rounds_seconds"] = [x["seconds_per_iteration"] for x in theirs]
            rec["baseline_cpu_seconds"] = best["cpu_seconds"]
            rec["ratio_to_baseline"] = rec["seconds_per_iteration"] / best["seconds_per_iteration"]
        else:
            rec["baseline_seconds"] = rec["ratio_to_baseline"] = None
        record["runs"].append(rec)
        save()
    record["load_average_end"] = load_average()
    save()
    return record


def format_table(record, stages=False):
    """The run's tables as text: one line a configuration, and with `stages` each one's stage
    kernels (seconds, rays and ray fraction per iteration; docs/performance.md)."""
    lines = []
    c = record.get("compile")
    if c:
        lines.append(
            "first render, process start to finish: "
            + ", ".join(
                f"{a} cold {c[f'{a}_cold_seconds']:.1f} s / warm {c[f'{a}_warm_seconds']:.1f} s"
                + (
                    f" (CPU {c[f'{a}_cold_cpu_seconds']:.1f} / {c[f'{a}_warm_cpu_seconds']:.1f} s)"
                    if f"{a}_cold_cpu_seconds" in c
                    else ""
                )
                for a in sorted({k.split("_")[0] for k in c})
            )
        )
    b = record.get("baseline")
    if b:
        how = (
            f"resolution set with {b['resolution_flag']}"
            if b["resolution_flag"]
            else f"an unmodified binary renders {SMALLVCM_RESOLUTION}^2 only: "
            "other resolutions have no baseline"
        )
        lines.append(
            f"baseline: {b['path']} ({how}); best of {record['rounds']} interleaved rounds each; "
            f"scenes it lists: {', '.join(b['scenes']) or 'none of these'}"
        )
    load = [x for x in (record.get("load_average_start"), record.get("load_average_end")) if x]
    if load:
        lines.append(
            "load average (1 min) at start / end: " + " / ".join(f"{x[0]:.2f}" for x in load)
        )
    lines.append(
        f"{'scene':28s} {'res':>4s} {'alg':4s} {'s/it':>8s} {'base':>7s} {'ratio':>6s} "
        f"{'Mray/s':>7s} {'raw':>6s} {'rayfr':>5s} {'rays':>6s} {'kernel':>6s} {'glue':>5s} "
        f"{'MB':>6s}"
    )
    for x in record["runs"]:
        ref = f"{x['baseline_seconds']:.3f}" if x.get("baseline_seconds") else "-"
        ratio = f"{x['ratio_to_baseline']:.2f}" if x.get("ratio_to_baseline") else "-"
        raw = f"{x['raw_rays_per_second'] / 1e6:.1f}" if x.get("raw_rays_per_second") else "-"
        fraction = _fraction(x.get("ray_fraction"))
        lines.append(
            f"{x['scene']:28s} {x['resolution']:4d} {x['algorithm']:4s} "
            f"{x['seconds_per_iteration']:8.3f} "
            f"{ref:>7s} {ratio:>6s} {x['rays_per_second'] / 1e6:7.2f} {raw:>6s} {fraction:>5s} "
            f"{x['share_queries']:6.0%} {x['share_kernels']:6.0%} {x['share_glue']:5.0%} "
            f"{x['peak_rss_mb']:6.0f}"
        )
    if stages:
        for x in record["runs"]:
            lines += ["", *stage_table(x)]
    return "\n".join(lines)


def _fraction(f):
    return "-" if f is None else f"{f:.2f}"


def stage_table(run):
    """The lines of one run's per-stage table (`vmlab bench --stages`)."""
    raw = run.get("raw_embree") or {}

    def rate(key):
        return f"{raw[key] / 1e6:.1f}" if raw.get(key) else "-"

    head = (
        f"{run['scene']} {run['resolution']} {run['algorithm']}: Embree alone "
        f"{rate('closest_rays_per_second')} Mray/s closest hit (camera "
        f"{rate('camera_rays_per_second')}, bounce {rate('bounce_rays_per_second')}), "
        f"{rate('occluded_rays_per_second')} occlusion"
    )
    lines = [
        head,
        f"  {'stage':24s} {'s/it':>8s} {'share':>6s} {'closest/it':>11s} {'occluded/it':>11s} "
        f"{'rayfr':>5s}",
    ]
    shares = run.get("kernel_shares", {})
    for name, st in (run.get("stages") or {}).items():
        lines.append(
            f"  {name:24s} {st['seconds_per_iteration']:8.4f} {shares.get(name, 0.0):6.1%} "
            f"{st['closest_rays_per_iteration']:11.0f} {st['occluded_rays_per_iteration']:11.0f} "
            f"{_fraction(st['ray_fraction']):>5s}"
        )
    return lines
