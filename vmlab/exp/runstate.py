"""The state of one `vmlab experiment` session, handed from step to step: the run folder, the parsed
config, the run record (run.json) and how to report (log, progress bars).

It owns the run folder's own files:

    .lock                  held while the session runs: two processes never write one folder
    config.toml            the config as given
    config.resolved.toml   every default filled in
    run.json               code version, library versions, host, times, status; one entry per
                           session (each resume is one)
"""

import contextlib
import os
import sys

from .. import durable
from ..errors import VmlabError
from ..resources import check_experiment_memory
from . import records
from .config import resolved_toml
from .rundir import run_dir_paths


class RunState:
    def __init__(self, cfg, config_path, out, log=None, progress=True):
        self.cfg = cfg
        self.config_path = config_path
        self.out = os.path.abspath(out)
        self.say = log or self.default_log
        self.progress = progress
        self.paths = run_dir_paths(self.out)
        self.record = None  # run.json, once the session has begun

    @staticmethod
    def default_log(text):
        print(text, file=sys.stderr)

    @contextlib.contextmanager
    def locked(self):
        """The run folder, made if new, locked for this process."""
        os.makedirs(self.out, exist_ok=True)
        with records.RunLock(self.out):
            yield self

    def write_config(self):
        """config.toml (unless the run folder's own copy is the config) and config.resolved.toml."""
        copy = os.path.join(self.out, "config.toml")
        if os.path.abspath(self.config_path) != copy:
            with open(self.config_path, encoding="utf-8") as f:
                records.write_text(copy, f.read())
        records.write_text(os.path.join(self.out, "config.resolved.toml"), resolved_toml(self.cfg))

    def clear_leftovers(self):
        """Temporary files of interrupted writes removed (this process holds the lock), and the
        disk must take new files."""
        removed = durable.clean_stale(self.out, any_pid=True)
        if removed:
            n = len(removed)
            self.say(f"vmlab: removed {n} partial file(s) of an interrupted write in {self.out}")
        durable.probe_dir(self.out, "--out")

    def check_memory(self, remote=False):
        """The renders must fit in this machine's memory (on a remote cluster each worker's renderer
        checks its own)."""
        if not remote:
            check_experiment_memory(self.cfg)

    @contextlib.contextmanager
    def session(self, executor):
        """run.json says "running" for the body, then "finished", "interrupted" or "failed" (with
        the error). `executor`: what renders (run.json's sessions[].executor)."""
        cfg = self.cfg
        run = records.read_record(self.paths["run"], self.say) or dict(
            name=cfg.name, created=records.now(), sessions=[]
        )
        session = dict(
            start=records.now(),
            pid=os.getpid(),
            command=records.command_line(),
            status="running",
            executor=executor,
        )
        run.update(
            name=cfg.name,
            description=cfg.description,
            config=os.path.abspath(self.config_path),
            status="running",
            git=records.git_info(),
            versions=records.versions(),
            host=records.host_info(),
        )
        run.setdefault("start_time", session["start"])
        run["sessions"] = run.get("sessions", []) + [session]
        records.write_json(self.paths["run"], run)
        self.record = run

        def finish(status, quiet=False, **extra):
            session.update(end=records.now(), status=status, **extra)
            run.update(status=status, end_time=session["end"], **extra)
            try:
                records.write_json(self.paths["run"], run)
            except VmlabError:
                if not quiet:
                    raise

        try:
            yield self
        except KeyboardInterrupt:
            # on a full disk run.json may not take it: the state files did
            finish("interrupted", quiet=True)
            raise
        except BaseException as e:
            # the original error is the news
            finish("failed", quiet=True, error=f"{type(e).__name__}: {e}")
            raise
        run.pop("error", None)
        finish("finished")

    def note_progress(self, done, total):
        """Checkpoints finished of all, for run.json."""
        self.record["progress"] = dict(checkpoints_done=done, checkpoints_total=total)
