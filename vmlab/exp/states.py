"""The state of each run (scene, method, repetition) in RUN/state/SCENE/METHOD/repNNN/, and its
checks: what is read back is what was written, or a clear error naming the folder to delete.

    state.json        the commit point: the render fingerprint (what the run was rendered with),
                      the finished checkpoints and their metrics rows, the running sum it continues
                      from (`accum`), `files`: the sha256 of every .npy it names, and `checksum`:
                      the sha256 of its own canonical JSON
    img-TAG.npy       the float32 image at every checkpoint (for variance and bias across
                      repetitions)
    sum-TAG.npy       the float64 running sum at the last checkpoint
    seq-KEY-TAG.npy   a sequential algorithm's state at the last checkpoint (sppm)

A damaged state is refused with the folder to delete: that run is rendered again, the others are
kept. States written before checksums are validated for their keys, format and size only.
"""

import hashlib
import io
import json
import os
from dataclasses import dataclass

import numpy as np

from ..errors import IntegrityError, VmlabError
from . import records
from .reference import scene_digest
from .rundir import state_dir

STATE_KEYS = ("render", "done", "rows", "accum")


def state_checksum(st):
    body = {k: v for k, v in st.items() if k != "checksum"}
    text = json.dumps(records.jsonable(body), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_state(path, st):
    st["checksum"] = state_checksum(st)
    records.write_json(path, st)


def state_hint(sd):
    return (
        f"delete {sd} and run the experiment again to render that run anew "
        "(the other runs are kept)"
    )


def read_state(path):
    """The state.json at `path` (None if there is none), refused if it does not check out."""
    sd = os.path.dirname(path)
    try:
        st = records.read_json(path)
    except IntegrityError as e:
        raise IntegrityError(f"{e}; {state_hint(sd)}") from None
    if st is None:
        return None
    if (
        not isinstance(st, dict)
        or any(k not in st for k in STATE_KEYS)
        or not isinstance(st["accum"], dict)
    ):
        raise IntegrityError(f"{path}: not a vmlab run state (keys missing); {state_hint(sd)}")
    if "checksum" in st and st["checksum"] != state_checksum(st):
        raise IntegrityError(
            f"{path}: does not match its checksum (damaged or edited); {state_hint(sd)}"
        )
    return st


def load_npy(sd, name, st, size=None):
    """The array `name` of the run state `st` in folder `sd`, checked against the sha256 that
    state.json recorded for it (states written before checksums: against its format and size)."""
    path = os.path.join(sd, name)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise IntegrityError(
            f"{path}: missing, but {os.path.join(sd, 'state.json')} names it; {state_hint(sd)}"
        ) from None
    want = (st.get("files") or {}).get(name)
    if want is not None and hashlib.sha256(data).hexdigest() != want:
        raise IntegrityError(
            f"{path}: does not match the checksum in state.json (damaged or replaced); "
            f"{state_hint(sd)}"
        )
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise IntegrityError(f"{path}: damaged .npy ({e}); {state_hint(sd)}") from None
    if size is not None and arr.size != size:
        raise IntegrityError(
            f"{path}: holds {arr.size} values, the run's image has {size}; {state_hint(sd)}"
        )
    return arr


def read_all(run_dir, cfg):
    """{(scene, method, repetition): state} of every run of `cfg` that has a state file (each
    checked)."""
    out = {}
    for s in cfg.scenes:
        for m in cfg.methods:
            for r in range(cfg.repetitions):
                st = read_state(os.path.join(state_dir(run_dir, s.key, m.name, r), "state.json"))
                if st is not None:
                    out[(s.key, m.name, r)] = st
    return out


# ----------------------------------------------------------------------------------------------
# a state against the config


def fingerprint(cfg, scene, method, rep):
    """Everything that determines a run's images: a state with another one is not continued."""
    fp = dict(
        scene=scene.key,
        scene_sha256=scene_digest(scene.path),
        resolution=list(cfg.resolution),
        seed=cfg.seed + rep,
        stop=method.checkpoints.kind,
        settings={k: (list(v) if isinstance(v, tuple) else v) for k, v in method.settings.items()},
    )
    if method.checkpoints.kind == "time":  # the clock decides where a time checkpoint falls
        fp["time_basis"] = cfg.time_basis
    return fp


def _diff(a, b, prefix=""):
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {va!r} -> {vb!r}")
    return out


def refuse_changes(cfg, out, scene, method, rep, st):
    """Refuse the saved state `st` of a run if it was rendered with other settings or has passed a
    checkpoint that the config now asks for: finished work is never overwritten."""
    sd = state_dir(out, scene.key, method.name, rep)
    diff = _diff(st["render"], fingerprint(cfg, scene, method, rep))
    if diff:
        raise VmlabError(
            f"{out}: holds {scene.key} / {method.name} / repetition {rep} rendered with other "
            f"settings ({'; '.join(diff)}); finished work is never overwritten: use another --out "
            f"or delete {sd}"
        )
    if st["done"]:
        last = max(st["done"])
        early = [v for v in method.checkpoints.values if v < last and v not in st["done"]]
        if early:
            raise VmlabError(
                f"{cfg.file}: checkpoints: {scene.key} / {method.name} / repetition {rep} in {out} "
                f"has already run past {method.checkpoints.label(last)}; it cannot go back to "
                f"{', '.join(method.checkpoints.label(v) for v in early)} (use another --out)"
            )


def new_state(cfg, scene, method, rep):
    """The state of a run that has not started (written at its first checkpoint)."""
    return dict(
        scene=scene.key,
        method=method.name,
        repetition=rep,
        seed=cfg.seed + rep,
        render=fingerprint(cfg, scene, method, rep),
        done=[],
        rows=[],
        accum=dict(file=None, iterations=0, elapsed=0.0, cpu=0.0),
    )


# ----------------------------------------------------------------------------------------------
# continuing and committing


@dataclass
class Checkpoint:
    """A run's state at a checkpoint just rendered, to be measured and committed."""

    value: float  # the checkpoint: iterations, or seconds of render time
    image: np.ndarray  # (H, W, 3) float32 mean
    running_sum: np.ndarray  # (H, W, 3) float64, what a resumed run continues from
    iterations: int
    elapsed: float  # wall seconds of rendering
    cpu: float | None  # process CPU seconds (clock.py); None where not known
    sequential: dict | None = None  # a sequential algorithm's state (sppm: Sppm.snapshot())


def saved_sum(sd, st, shape):
    """The float64 running sum the run of state `st` in folder `sd` continues from, or None for a
    run not begun."""
    a = st["accum"]
    if not a.get("file") or a["iterations"] == 0:
        return None
    total = load_npy(sd, a["file"], st, size=int(np.prod(shape)))
    return np.asarray(total, np.float64).reshape(shape)


def saved_sequential(sd, st):
    """The sequential state committed with the run's last checkpoint, or None."""
    files = st["accum"].get("sequential")
    if not files:
        return None
    return {key: load_npy(sd, name, st) for key, name in files.items()}


def commit(sd, st, tag, row, ck):
    """Commit Checkpoint `ck` (file tag `tag`, metrics row `row`) of the run of state `st` in folder
    `sd`: 1. the data files, 2. state.json (the commit point, which names them), 3. the files of the
    checkpoint before, which it no longer names, removed."""
    files = st.setdefault("files", {})
    files[f"img-{tag}.npy"] = records.write_npy(os.path.join(sd, f"img-{tag}.npy"), ck.image)
    sum_file = f"sum-{tag}.npy"
    files[sum_file] = records.write_npy(os.path.join(sd, sum_file), ck.running_sum)
    seq_files = {}
    for key, array in (ck.sequential or {}).items():  # what a resumed sequential run continues from
        seq_files[key] = f"seq-{key}-{tag}.npy"
        files[seq_files[key]] = records.write_npy(os.path.join(sd, seq_files[key]), array)
    old = [st["accum"].get("file")] + list((st["accum"].get("sequential") or {}).values())
    old = [f for f in old if f and f != sum_file and f not in seq_files.values()]
    st["done"].append(ck.value)
    st["rows"].append(row)
    st["accum"] = dict(file=sum_file, iterations=ck.iterations, elapsed=ck.elapsed, cpu=ck.cpu)
    if seq_files:
        st["accum"]["sequential"] = seq_files
    st["updated"] = row["finished_at"]
    for f in old:
        files.pop(f, None)
    write_state(os.path.join(sd, "state.json"), st)
    for f in old:
        try:
            os.remove(os.path.join(sd, f))
        except FileNotFoundError:
            pass
