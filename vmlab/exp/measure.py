"""The metrics step: each finished checkpoint measured against its scene's reference, and
RUN/metrics.csv, one row per (scene, method, repetition, checkpoint) with its `metrics.csv.sha256`.

A row is part of its run's state (state.json holds every row of the run), so metrics.csv is derived
data: rewritten after every checkpoint, rebuilt from the state files when it does not check out.
New masks or a new reference change the rows' `metric_key`: their metrics are recomputed from the
stored images (img-TAG.npy) without rendering.
"""

import hashlib
import json
import os

from ..errors import IntegrityError
from . import records, states
from .metrics import METRICS, add_efficiency, column, image_metrics
from .rundir import ckpt_tag, metric_columns, run_dir_paths, state_dir


def _digest(obj):
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:20]


class Metrics:
    """The metrics of a run folder against `refs` ({scene key: Reference})."""

    def __init__(self, run, refs):
        self.run, self.refs = run, refs
        self.columns = metric_columns(run.cfg)
        self.warned = set()

    def _key(self, scene):
        """What a row's metrics depend on besides its image."""
        cfg = self.run.cfg
        return _digest(
            dict(
                reference=self.refs[scene.key].key,
                masks=[(m.name, m.rect) for m in cfg.masks_for(scene.key)],
                rel_epsilon=cfg.rel_epsilon,
            )
        )

    def _measure(self, row, scene, image):
        cfg = self.run.cfg
        masks = cfg.masks_for(scene.key)
        row.update(image_metrics(image, self.refs[scene.key].image, masks, cfg.rel_epsilon))
        add_efficiency(row, [mk.name for mk in masks], cfg.time_basis)
        return row

    def measured(self, st, scene, method, rep):
        """A run's state with its rows on this reference, these masks and this time basis: where
        only they changed, the rows are recomputed from the stored images and the state written
        again."""
        cfg = self.run.cfg
        key = self._key(scene)
        if st.get("metric_key") != key and st["rows"]:
            sd = state_dir(self.run.out, scene.key, method.name, rep)
            for row in st["rows"]:
                name = f"img-{ckpt_tag(method.checkpoints.kind, row['checkpoint'])}.npy"
                for k in list(row):
                    if k.split("_")[0] in METRICS:
                        del row[k]
                self._measure(row, scene, states.load_npy(sd, name, st))
            st["metric_key"] = key
            states.write_state(os.path.join(sd, "state.json"), st)
        st["metric_key"] = key
        for row in st["rows"]:  # on the config's time basis; runs from before CPU time have none
            row.setdefault("cpu_s", None)
            add_efficiency(row, [mk.name for mk in cfg.masks_for(scene.key)], cfg.time_basis)
        return st

    def row(self, scene, method, rep, ck):
        """The metrics.csv row of states.Checkpoint `ck` of a run, its image measured."""
        cfg = self.run.cfg
        row = dict(
            scene=scene.key,
            method=method.name,
            repetition=rep,
            seed=cfg.seed + rep,
            checkpoint=ck.value,
            stop=method.checkpoints.kind,
            iterations=ck.iterations,
            time_s=ck.elapsed,
            cpu_s=ck.cpu,
        )
        self._measure(row, scene, ck.image)
        row["finished_at"] = records.now()
        return row

    def write(self, run_states):
        """metrics.csv from {(scene, method, repetition): state}."""
        rows = ordered_rows(self.run.cfg, run_states)
        records.write_csv(run_dir_paths(self.run.out)["metrics"], rows, self.columns)

    def committed(self, run_states, scene, method, row, say):
        """After a checkpoint's commit: metrics.csv rewritten, and a warning (once per scene,
        method and mask) where the error has reached the reference's own noise."""
        self.write(run_states)
        cfg = self.run.cfg
        ref = self.refs[scene.key]
        for name, rect in [("all", None)] + [(mk.name, mk.rect) for mk in cfg.masks_for(scene.key)]:
            floor = ref.floor(rect)
            mse = row[column("mse", name)]
            key = (scene.key, method.name, name)
            if floor and mse < cfg.floor_factor * floor and key not in self.warned:
                self.warned.add(key)
                say(
                    f"vmlab: warning: {scene.key} {method.name} {name}: MSE {mse:.3g} at "
                    f"{method.checkpoints.label(row['checkpoint'])} is within "
                    f"{cfg.floor_factor:g}x of the reference's noise floor {floor:.3g}; the "
                    "measured error there is the reference's"
                )


def ordered_rows(cfg, run_states):
    """The rows of {(scene, method, repetition): state} at the config's checkpoints, in
    metrics.csv's order (scene, method, repetition as the config lists them)."""
    rows = []
    for s in cfg.scenes:
        for m in cfg.methods:
            for r in range(cfg.repetitions):
                st = run_states.get((s.key, m.name, r))
                if st is not None:
                    rows += [row for row in st["rows"] if row["checkpoint"] in m.checkpoints.values]
    return rows


def read_rows(run_dir, cfg, log=print, write=True):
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
    rows = ordered_rows(cfg, states.read_all(run_dir, cfg))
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
