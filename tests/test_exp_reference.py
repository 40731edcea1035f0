"""References: cache keys of everything that affects them, reuse, resumable rendering, noise
floor."""

import os
import shutil
import textwrap

import numpy as np
import pytest

from vmlab.errors import VmlabError
from vmlab.exp import reference, synthetic
from vmlab.exp.config import load_config
from vmlab.exp.synthetic import SyntheticRenderer

CONFIG = """
scenes = ["cbox-spheres-ceiling"]
resolution = 8
repetitions = 2
[checkpoints]
iterations = [4, 8]
[[methods]]
algorithm = "pt"
[reference]
iterations = 512
chunks = 8
"""


@pytest.fixture(autouse=True)
def clean(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    synthetic.CALLS.clear()
    SyntheticRenderer.fail_at = None
    yield
    SyntheticRenderer.fail_at = None


def cfg_of(tmp_path, text=CONFIG, name="exp.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return load_config(str(p))


def key(cfg):
    return reference.cache_key(reference.key_material(cfg, cfg.scenes[0]))


def test_key_is_stable_and_ignores_what_does_not_affect_the_reference(tmp_path):
    base = cfg_of(tmp_path)
    k = key(base)
    assert k == key(cfg_of(tmp_path)) and len(k) == 64
    same = (
        CONFIG.replace("repetitions = 2", "repetitions = 5").replace("[4, 8]", "[4, 8, 16]")
        + '[[methods]]\nalgorithm = "vcm"\n[masks.m]\nrect = [0, 0, 2, 2]\n'
    )
    assert key(cfg_of(tmp_path, same, "same.toml")) == k
    # the key is a digest of a canonical JSON dict: independent of dict order and of the process
    mat = reference.key_material(base, base.scenes[0])
    assert reference.cache_key(dict(reversed(list(mat.items())))) == k


@pytest.mark.parametrize(
    "change",
    [
        ("resolution = 8", "resolution = 16"),
        ("resolution = 8", "resolution = 8\nmax_length = 5"),
        ("iterations = 512", "iterations = 1024"),
        ("chunks = 8", "chunks = 4"),
        ("[reference]", '[reference]\nalgorithm = "bpt"'),
        ("[reference]", "[reference]\nalpha = 0.5"),
        ("[reference]", "[reference]\nradius_factor = 0.01"),
        ("[reference]", "[reference]\nseed = 7"),
        ("[reference]", '[reference]\ntechniques = ["nee", "merge"]'),
    ],
)
def test_key_changes_with_what_affects_the_reference(tmp_path, change):
    assert key(cfg_of(tmp_path, CONFIG.replace(*change), "changed.toml")) != key(cfg_of(tmp_path))


def test_key_changes_with_the_scene_file(tmp_path):
    from vmlab.scene import resolve_scene_path

    src = resolve_scene_path("cbox-spheres-ceiling")
    a = tmp_path / "a.toml"
    shutil.copy(src, a)
    ka = key(cfg_of(tmp_path, CONFIG.replace('"cbox-spheres-ceiling"', f'"{a}"'), "ea.toml"))
    a.write_text(a.read_text().replace("fov = 45.0", "fov = 40.0"))
    kb = key(cfg_of(tmp_path, CONFIG.replace('"cbox-spheres-ceiling"', f'"{a}"'), "eb.toml"))
    assert ka != kb


def test_reference_is_cached_and_reused(tmp_path):
    cfg = cfg_of(tmp_path)
    scene = cfg.scenes[0]
    ref = reference.obtain(cfg, scene, SyntheticRenderer)
    n_calls = len(synthetic.CALLS)
    assert sum(c[3] for c in synthetic.CALLS) == 512 and all(
        c[1] == cfg.reference.seed for c in synthetic.CALLS
    )
    exr, meta, partial = reference.cache_paths(cfg, scene, key(cfg))
    assert os.path.isfile(exr) and os.path.isfile(meta) and not os.path.exists(partial)
    assert exr.startswith(str(tmp_path / "runs" / ".references"))
    again = reference.obtain(cfg, scene, SyntheticRenderer)
    assert len(synthetic.CALLS) == n_calls  # nothing rendered the second time
    assert np.array_equal(again.image, ref.image) and again.key == ref.key == key(cfg)
    # the mean is the mean of iterations 1..512 of the reference seed
    r = SyntheticRenderer("x", algorithm="vcm", resolution=(8, 8), seed=cfg.reference.seed)
    r.run(iterations=512)
    assert np.allclose(ref.image, r.image(), atol=1e-6)


def test_noise_floor_estimates_the_reference_variance(tmp_path):
    cfg = cfg_of(tmp_path)
    ref = reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)
    expected = SyntheticRenderer.sigma**2 / 512  # per-pixel variance of a mean of 512
    assert ref.floor() == pytest.approx(expected, rel=0.2)
    assert ref.floor((0, 0, 4, 4)) == pytest.approx(expected, rel=0.4)
    # and it is what it claims: the MSE of this reference against the truth
    assert np.mean((ref.image - synthetic.truth(8, 8)) ** 2) == pytest.approx(expected, rel=0.3)


def test_interrupted_reference_resumes_by_chunk(tmp_path):
    cfg = cfg_of(tmp_path)
    SyntheticRenderer.fail_at = (cfg.reference.seed, 300)  # in chunk 4 (iterations 257..320)
    with pytest.raises(KeyboardInterrupt):
        reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)
    SyntheticRenderer.fail_at = None
    synthetic.CALLS.clear()
    ref = reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)
    rendered = sorted(i for c in synthetic.CALLS for i in range(c[2], c[2] + c[3]))
    assert rendered == list(range(257, 513))
    full = SyntheticRenderer("x", algorithm="vcm", resolution=(8, 8), seed=cfg.reference.seed)
    full.run(iterations=512)
    assert np.allclose(ref.image, full.image(), atol=1e-6)


def test_given_exr_reference(tmp_path):
    from vmlab.film import write_exr

    img = np.full((8, 8, 3), 0.25)
    write_exr(str(tmp_path / "ref.exr"), img)
    cfg = cfg_of(
        tmp_path,
        CONFIG.replace("[reference]", '[reference]\nfile = "ref.exr"\nnoise_floor = 1e-5'),
        "given.toml",
    )
    ref = reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)
    assert synthetic.CALLS == []
    assert np.allclose(ref.image, 0.25) and ref.floor() == 1e-5 and ref.key.startswith("file:")
    write_exr(str(tmp_path / "small.exr"), np.zeros((4, 4, 3)))
    cfg = cfg_of(
        tmp_path, CONFIG.replace("[reference]", '[reference]\nfile = "small.exr"'), "small.toml"
    )
    with pytest.raises(VmlabError, match="reference.files.cbox-spheres-ceiling: .*4x4.*8x8"):
        reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)


@pytest.mark.full
def test_chunk_held_by_another_live_process_is_waited_for(tmp_path):
    """Two experiments sharing a reference: a chunk locked by a live process is not rendered
    twice."""
    import json
    import socket
    import threading

    cfg = cfg_of(tmp_path)
    exr, _, partial = reference.cache_paths(cfg, cfg.scenes[0], key(cfg))
    os.makedirs(partial)
    lock = os.path.join(partial, "chunk002.npy.lock")
    with open(lock, "w") as f:
        json.dump(dict(pid=os.getpid(), host=socket.gethostname()), f)  # "another" live process

    def other_process_finishes():
        r = SyntheticRenderer("x", algorithm="vcm", resolution=(8, 8), seed=cfg.reference.seed)
        film = r.render_chunk(129, 64)
        np.save(os.path.join(partial, "chunk002.npy"), film.image())
        os.remove(lock)

    t = threading.Timer(1.5, other_process_finishes)
    t.start()
    ref = reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)
    t.join()
    mine = sorted(
        i for c in synthetic.CALLS if c[1] == cfg.reference.seed for i in range(c[2], c[2] + c[3])
    )
    assert mine.count(129) == 1  # rendered once, by the "other" process
    full = SyntheticRenderer("x", algorithm="vcm", resolution=(8, 8), seed=cfg.reference.seed)
    full.run(iterations=512)
    assert np.allclose(ref.image, full.image(), atol=1e-6)


def test_stale_chunk_lock_is_taken_over(tmp_path):
    import json
    import socket

    cfg = cfg_of(tmp_path)
    _, _, partial = reference.cache_paths(cfg, cfg.scenes[0], key(cfg))
    os.makedirs(partial)
    with open(os.path.join(partial, "chunk000.npy.lock"), "w") as f:
        json.dump(dict(pid=2**22 + 12345, host=socket.gethostname()), f)  # no such process
    reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)
    assert sum(c[3] for c in synthetic.CALLS) == 512


@pytest.mark.full
def test_reference_finished_by_another_process_while_waiting(tmp_path):
    import json
    import socket
    import threading

    from vmlab.film import write_exr

    cfg = cfg_of(tmp_path)
    k = key(cfg)
    exr, _, partial = reference.cache_paths(cfg, cfg.scenes[0], k)
    os.makedirs(partial)
    with open(os.path.join(partial, "chunk007.npy.lock"), "w") as f:
        json.dump(dict(pid=os.getpid(), host=socket.gethostname()), f)
    full = SyntheticRenderer("x", algorithm="vcm", resolution=(8, 8), seed=cfg.reference.seed)
    full.run(iterations=512)

    def other_process_finishes():  # writes the finished reference and removes the partial folder
        write_exr(exr, full.image(), metadata=dict(reference_key=k))
        shutil.rmtree(partial)

    t = threading.Timer(1.5, other_process_finishes)
    t.start()
    ref = reference.obtain(cfg, cfg.scenes[0], SyntheticRenderer)
    t.join()
    assert np.allclose(ref.image, full.image(), atol=1e-6) and ref.key == k
