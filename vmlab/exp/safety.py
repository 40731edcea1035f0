"""Up-front checks of `vmlab experiment` and the wording of its write failures."""

import contextlib
import os

from ..durable import WriteError, probe_dir
from ..errors import VmlabError
from ..resources import parse_size
from ..validate import positive_int, scheduler_address


def check_out(out):
    """--out must be a folder this process can write (or a path where one can be made)."""
    if out is None:
        return
    if os.path.exists(out) and not os.path.isdir(out):
        raise VmlabError(f"--out: {out} exists and is not a folder; give a run folder")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        raise VmlabError(f"--out: cannot create {out}: {e.strerror}") from None
    probe_dir(out, "--out")


def prepare_experiment(args):
    scheduler_address(args.scheduler)
    positive_int(args.workers, "--workers")
    if args.max_memory is not None:
        parse_size(args.max_memory)  # refused here if malformed
        os.environ["VMLAB_MAX_MEMORY"] = (
            args.max_memory
        )  # read by every Renderer, LocalCluster workers too
    check_out(args.out)


@contextlib.contextmanager
def experiment_errors():
    """A write that fails mid-run (a full disk) says that the finished work is kept."""
    try:
        yield
    except WriteError as e:
        raise VmlabError(
            f"{e}. The checkpoints finished before it are kept: run the same command again "
            "to resume"
        ) from None
