"""References: rendered on demand and cached by a key of all that affects them, or given as EXR.

The references step (`references`) obtains every scene's reference and copies it into the run
folder, which it owns:

    RUN/references/SCENE.exr   the reference used, with its per-pixel variance as layer 'variance'
    RUN/references.json        per scene: where the reference came from, its cache key, its noise
                               floor per mask

A rendered reference is the mean of `reference.iterations` iterations split into `chunks`
consecutive chunks (iterations 1..N of one seed; iteration i is a pure function of (seed, i), so
the split changes nothing but lets a long render resume chunk by chunk). The spread of the chunk
means estimates the per-pixel variance of the reference itself,

    var_ref(p) = sum_k n_k (m_k(p) - m(p))^2 / ((K - 1) N),

stored as the EXR layer `variance`. Its mean over a mask is the reference's noise floor: the MSE
that a perfect image would still show against this reference. (With a progressive radius the
chunks also differ by their shrinking bias, which makes the estimate conservative.)
"""

import hashlib
import io
import json
import os
import shutil
import sys
import time

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from .. import durable
from ..errors import VmlabError
from ..film import read_exr, write_exr
from . import metrics, records
from .rundir import reference_image

KEY_VERSION = 2  # bump when the meaning of a cached reference changes (2: the connection and
#                 next-event shadow rays fixed, camerapass.connect/next_event: bpt and vcm images
#                 changed)


def file_digest(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def scene_digest(scene_path):
    """sha256 over the scene TOML and every mesh file it names (in file order)."""
    h = hashlib.sha256()
    h.update(file_digest(scene_path).encode())
    try:
        with open(scene_path, "rb") as f:
            doc = tomllib.load(f)
        base = os.path.dirname(os.path.abspath(scene_path))
        for s in doc.get("shapes", []) or []:
            if isinstance(s, dict) and s.get("type") == "mesh" and isinstance(s.get("file"), str):
                p = s["file"] if os.path.isabs(s["file"]) else os.path.join(base, s["file"])
                if os.path.isfile(p):
                    h.update(file_digest(p).encode())
    except Exception:  # a malformed scene fails later, in the renderer, with a better message
        pass
    return h.hexdigest()


def key_material(cfg, scene):
    """Everything that determines a rendered reference image, as a JSON-able dict."""
    r = cfg.reference
    settings = {k: (list(v) if isinstance(v, tuple) else v) for k, v in sorted(r.settings.items())}
    return dict(
        key_version=KEY_VERSION,
        scene=scene.key,
        scene_sha256=scene_digest(scene.path),
        resolution=list(cfg.resolution),
        algorithm=r.algorithm,
        iterations=r.iterations,
        seed=r.seed,
        chunks=r.chunks,
        settings=settings,
    )


def cache_key(material):
    text = json.dumps(material, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


class Reference:
    """A reference image, its per-pixel variance (None if unknown) and where it came from."""

    def __init__(self, image, variance=None, source=None, key=None, noise_floor=None, meta=None):
        self.image = np.asarray(image, np.float64)
        self.variance = None if variance is None else np.asarray(variance, np.float64)
        self.source = source
        self.key = key
        self.given_floor = noise_floor
        self.meta = meta or {}

    def floor(self, rect=None):
        """Expected MSE over `rect` due to the reference's noise (None when unknown)."""
        if self.variance is not None:
            return metrics.noise_floor(self.variance, rect)
        return self.given_floor


def load_reference_exr(
    path, resolution=None, what="reference", noise_floor=None, require_checksum=False
):
    image, meta, layers = read_exr(path, with_layers=True, require_checksum=require_checksum)
    if resolution is not None and (image.shape[1], image.shape[0]) != tuple(resolution):
        raise VmlabError(
            f"{what}: {path} is {image.shape[1]}x{image.shape[0]}, the experiment renders "
            f"{resolution[0]}x{resolution[1]}"
        )
    variance = layers.get("variance")
    return Reference(
        image,
        variance,
        source=os.path.abspath(path),
        key=meta.get("reference_key"),
        noise_floor=noise_floor,
        meta=meta,
    )


def _cached(exr, key, cfg, log=None):
    """The cached reference at `exr` if it exists, checks out (the checksum of its pixels) and
    carries `key`, else None: a damaged, altered or foreign file is rendered again (and said so)."""
    if not os.path.isfile(exr):
        return None
    try:
        ref = load_reference_exr(
            exr, cfg.resolution, f"reference cache {exr}", require_checksum=True
        )
    except VmlabError as e:
        if log:
            log(f"vmlab: warning: {e}; rendering the reference again")
        return None
    if ref.key != key and log:
        log(f"vmlab: {exr}: cached reference has another key; rendering it again")
    return ref if ref.key == key else None


def _load_chunk(path, shape):
    """A finished chunk's mean image; VmlabError if the file is damaged (FileNotFoundError
    passes)."""
    with open(path, "rb") as f:
        data = f.read()
    try:
        with open(path + ".sha256", encoding="utf-8") as f:
            want = f.read().split()[:1]
    except FileNotFoundError:
        # written by a process stopped between the two files: the chunk itself was complete
        want = None
    if want is not None and want != [hashlib.sha256(data).hexdigest()]:
        raise VmlabError(f"{path}: damaged reference chunk (does not match its checksum)")
    try:
        mean = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, EOFError, OSError) as e:
        raise VmlabError(f"{path}: damaged reference chunk ({e})") from None
    if mean.shape != shape or not np.all(np.isfinite(mean)):
        raise VmlabError(
            f"{path}: damaged reference chunk (shape {mean.shape}, expected {shape}, or not finite)"
        )
    return mean


def _write_chunk(path, mean):
    sha = records.write_npy(path, mean)
    durable.write_text(path + ".sha256", f"{sha}  {os.path.basename(path)}\n")


def cache_paths(cfg, scene, key):
    cache = os.path.abspath(cfg.reference.cache)
    w, h = cfg.resolution
    stem = f"{scene.key}-{cfg.reference.algorithm}-{w}x{h}-{cfg.reference.iterations}-{key[:16]}"
    return (
        os.path.join(cache, stem + ".exr"),
        os.path.join(cache, stem + ".json"),
        os.path.join(cache, stem + ".partial"),
    )


def chunk_mean(renderer, first, size, shape, on_progress=None):
    """The mean of iterations first .. first + size - 1, rendered in eight steps (one per progress
    update)."""
    h, w, _ = shape
    total = np.zeros((h * w, 3))
    done = 0
    step = max(1, size // 8)
    while done < size:
        c = min(step, size - done)
        film = renderer.render_chunk(first + done, c)
        total += np.asarray(film.sum, np.float64).reshape(h * w, 3)
        done += c
        if on_progress is not None:
            on_progress(c)
    return (total / size).reshape(h, w, 3)


def obtain(cfg, scene, factory, progress=None, log=print, pool=None):
    """The reference of `scene`: the given EXR, else the cached render, else rendered now
    (resumably).

    `pool(scene, [(chunk, first, size), ...])`, if given, renders the chunks this process has
    locked elsewhere (on a Dask cluster: vmlab.exp.cluster) and yields (chunk, mean) as they finish,
    each mean computed by `chunk_mean`, so the reference is the same wherever its chunks ran."""
    if scene.key in cfg.reference.files:
        path = cfg.reference.files[scene.key]
        ref = load_reference_exr(
            path, cfg.resolution, f"reference.files.{scene.key}", cfg.reference.noise_floor
        )
        ref.key = "file:" + file_digest(path)
        return ref
    material = key_material(cfg, scene)
    key = cache_key(material)
    exr, meta_path, partial = cache_paths(cfg, scene, key)
    if os.path.isfile(exr):
        ref = _cached(exr, key, cfg, log)
        if ref is not None:
            return ref
    for stale in durable.clean_stale(
        os.path.dirname(exr)
    ):  # of dead processes only: the cache is shared
        log(f"vmlab: removed {stale}, left by an interrupted write")

    r = cfg.reference
    w, h = cfg.resolution
    n, k = r.iterations, r.chunks
    sizes = [n // k + (1 if i < n % k else 0) for i in range(k)]
    firsts = np.concatenate([[1], 1 + np.cumsum(sizes)[:-1]]).astype(int)
    os.makedirs(partial, exist_ok=True)
    try:
        records.write_json(os.path.join(partial, "key.json"), dict(key=key, material=material))
    except FileNotFoundError:  # removed by an experiment that just finished this reference
        ref = _cached(exr, key, cfg)
        if ref is not None:
            return ref
        raise
    renderer = None
    means = {}
    bar = progress(total=n, desc=f"reference {scene.key}", unit="it") if progress else None
    held = []
    try:
        pending = list(range(k))
        while pending:
            done_elsewhere = _cached(exr, key, cfg)
            if done_elsewhere is not None:  # another experiment finished this reference
                return done_elsewhere
            waiting = []
            grabbed = {}  # chunk -> (lock, path): this process renders it on `pool`
            for i in pending:
                first, size = int(firsts[i]), int(sizes[i])
                chunk_path = os.path.join(partial, f"chunk{i:03d}.npy")
                if os.path.isfile(chunk_path):
                    try:
                        means[i] = _load_chunk(chunk_path, (h, w, 3))
                    except FileNotFoundError:  # the partial folder is gone: finished elsewhere
                        waiting.append(i)
                        continue
                    except VmlabError as e:  # damaged: rendered again below
                        log(f"vmlab: warning: {e}; rendering that chunk again")
                        os.remove(chunk_path)
                        waiting.append(i)
                        continue
                    if bar:
                        bar.update(size)
                    continue
                # another experiment rendering the same reference holds this chunk: do the others
                # first
                lock = records.LockFile(chunk_path + ".lock")
                try:
                    got = lock.acquire()
                except FileNotFoundError:  # the partial folder is gone: finished elsewhere
                    waiting.append(i)
                    continue
                if not got:
                    waiting.append(i)
                    continue
                held.append(lock)
                if os.path.isfile(chunk_path):  # finished while we looked
                    lock.release()
                    waiting.append(i)
                    continue
                if pool is not None:  # rendered below, all of them at once
                    grabbed[i] = (lock, chunk_path)
                    continue
                if renderer is None:
                    renderer = factory(
                        scene.spec,
                        algorithm=r.algorithm,
                        resolution=cfg.resolution,
                        seed=r.seed,
                        **r.settings,
                    )
                mean = chunk_mean(renderer, first, size, (h, w, 3), bar.update if bar else None)
                _write_chunk(chunk_path, mean)
                lock.release()
                means[i] = mean
            if grabbed:
                jobs = [(i, int(firsts[i]), int(sizes[i])) for i in grabbed]
                for i, mean in pool(scene, jobs):  # in completion order
                    lock, chunk_path = grabbed.pop(i)
                    _write_chunk(chunk_path, mean)
                    lock.release()
                    means[i] = mean
                    if bar:
                        bar.update(int(sizes[i]))
            if waiting and len(waiting) == len(pending):
                time.sleep(1.0)  # all that is left is being rendered elsewhere
            pending = waiting
    finally:
        for lock in held:
            lock.release()
        if bar:
            bar.close()
    done_elsewhere = _cached(exr, key, cfg)
    if done_elsewhere is not None:
        return done_elsewhere
    m = np.stack([means[i] for i in range(k)])  # (K, H, W, 3)
    nk = np.asarray(sizes, np.float64)[:, None, None, None]
    mean = np.sum(nk * m, axis=0) / n
    variance = np.sum(nk * (m - mean) ** 2, axis=0) / ((k - 1) * n)
    floor = float(np.mean(variance))
    meta = dict(
        reference_key=key,
        scene=scene.key,
        algorithm=r.algorithm,
        iterations=n,
        seed=r.seed,
        chunks=k,
        noise_floor=f"{floor:.6g}",
        settings=json.dumps(material["settings"], sort_keys=True),
    )
    write_exr(exr, mean, metadata=meta, layers={"variance": variance})
    records.write_json(
        meta_path,
        dict(
            key=key,
            material=material,
            noise_floor=floor,
            exr=os.path.basename(exr),
            created=records.now(),
        ),
    )
    shutil.rmtree(partial, ignore_errors=True)
    # return what was written (float32-rounded), so a later run reading the cache sees the same
    # numbers
    return load_reference_exr(exr, cfg.resolution, f"reference cache {exr}")


# ----------------------------------------------------------------------------------------------
# the references step


def _bars(enabled):
    """A tqdm bar per reference render (tqdm only when there are bars to show)."""
    if not enabled:
        return None
    from tqdm import tqdm  # only when there are bars to show: it adds to every start-up

    return lambda **kw: tqdm(dynamic_ncols=True, file=sys.stderr, **kw)


def references(run, factory, pool=None):
    """{scene key: Reference} of every scene of the run, obtained (given, cached or rendered now,
    on `pool` if given) and copied into the run folder, with references.json describing each and
    its noise floors."""
    cfg, out, say = run.cfg, run.out, run.say
    refs, ref_info = {}, records.read_record(run.paths["refs"], say) or {}
    for scene in cfg.scenes:
        ref = obtain(cfg, scene, factory, progress=_bars(run.progress), log=say, pool=pool)
        refs[scene.key] = ref
        copy = reference_image(out, scene.key)
        if ref_info.get(scene.key, {}).get("key") != ref.key or not records.exr_intact(copy):
            layers = {"variance": ref.variance} if ref.variance is not None else None
            meta = dict(reference_key=ref.key, source=ref.source)
            write_exr(copy, ref.image, metadata=meta, layers=layers)
        floors = {"all": ref.floor()}
        floors.update({m.name: ref.floor(m.rect) for m in cfg.masks_for(scene.key)})
        ref_info[scene.key] = dict(
            key=ref.key,
            source=ref.source,
            file=os.path.relpath(copy, out),
            algorithm=ref.meta.get("algorithm"),
            iterations=ref.meta.get("iterations"),
            noise_floor=floors,
            noise_floor_known=ref.variance is not None or ref.given_floor is not None,
        )
        if ref.floor() is None:
            say(
                f"vmlab: warning: the noise floor of the reference of {scene.key} is unknown "
                "(give reference.noise_floor or an EXR with a 'variance' layer)"
            )
    records.write_json(run.paths["refs"], ref_info)
    return refs
