"""Integrity of a run folder: what is read back is what was written, or a clear error.

    state.json        carries `checksum` (sha256 of its canonical JSON) and `files`: the sha256 of
                      every .npy it names (checkpoint images, the running sum)
    metrics.csv, ensemble.csv   a `NAME.sha256` beside them (sha256sum format)
    *.exr             the sha256 of their pixels in their metadata (vmlab/film.py)

A damaged file is named with the way to recover: metrics.csv is rebuilt from the state files (they
hold every row), a damaged state names the run folder to delete (that run is rendered again, the
others are kept), derived files are rewritten by a rerun.
"""

import hashlib
import io
import json
import os

import numpy as np

from ..errors import IntegrityError
from . import records
from .layout import metric_columns, state_dir

STATE_KEYS = ("render", "done", "rows", "accum")


def state_checksum(st):
    body = {k: v for k, v in st.items() if k != "checksum"}
    text = json.dumps(records._jsonable(body), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_state(path, st):
    st["checksum"] = state_checksum(st)
    records.write_json(path, st)


def rerun_hint(run_dir):
    return (
        f"run `vmlab experiment {os.path.join(run_dir, 'config.toml')} --out {run_dir}` to write "
        "it again (finished work is kept)"
    )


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


def record_file(st, name, sha):
    st.setdefault("files", {})[name] = sha


def forget_file(st, name):
    (st.get("files") or {}).pop(name, None)


def all_states(run_dir, cfg):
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


def rows_from_states(run_dir, cfg):
    """metrics.csv's rows, in its order (scene, method, repetition), from the state files."""
    states = all_states(run_dir, cfg)
    rows = []
    for s in cfg.scenes:
        for m in cfg.methods:
            for r in range(cfg.repetitions):
                st = states.get((s.key, m.name, r))
                if st is not None:
                    rows += [row for row in st["rows"] if row["checkpoint"] in m.checkpoints.values]
    return rows


def metrics_rows(run_dir, cfg, log=print, write=True):
    """The rows of RUN/metrics.csv, checked; a file that does not check out is rebuilt from the
    state files (which hold every row) and the rebuild is reported, never silently shortened."""
    path = os.path.join(run_dir, "metrics.csv")
    if os.path.isfile(path):
        try:
            return records.read_csv(path, verify=True)
        except IntegrityError as e:
            problem = str(e)
    else:
        problem = f"{path}: missing"
    rows = rows_from_states(run_dir, cfg)
    if not rows and not os.path.isfile(path):
        return []  # nothing finished yet
    if not rows:
        raise IntegrityError(
            f"{problem}; there are no state files to rebuild it from: run the experiment "
            f"again into {run_dir}"
        )
    if write:
        records.write_csv(path, rows, metric_columns(cfg))
        log(f"vmlab: warning: {problem}; rebuilt it from the state files ({len(rows)} rows)")
        return records.read_csv(path, verify=True)
    log(f"vmlab: warning: {problem}; using the {len(rows)} rows of the state files")
    return [{k: row.get(k) for k in metric_columns(cfg)} for row in rows]
