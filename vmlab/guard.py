"""How the `vmlab` command ends: a clear `vmlab: error: ...` and a non-zero status, never a
traceback (`--debug` or VMLAB_DEBUG=1 shows it), and SIGTERM treated as Ctrl-C, so batch schedulers
that stop a job get its finished work saved and its run record updated."""

import contextlib
import errno
import signal
import sys
import traceback

from .errors import VmlabError


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP), raised where the main thread is, like the KeyboardInterrupt of
    Ctrl-C."""

    def __init__(self, signum):
        super().__init__(f"terminated by {signal.Signals(signum).name}")
        self.signum = signum


def exit_status(interrupt):
    """128 + the signal number, as a shell reports a process ended by it (130 for Ctrl-C)."""
    return 128 + getattr(interrupt, "signum", signal.SIGINT)


@contextlib.contextmanager
def signals_as_interrupt():
    """Within: SIGTERM and SIGHUP raise Terminated (a KeyboardInterrupt), in the main thread
    only."""

    def handler(signum, frame):
        raise Terminated(signum)

    old = {}
    try:
        for s in (signal.SIGTERM, signal.SIGHUP):
            if (
                signal.getsignal(s) is signal.SIG_IGN
            ):  # nohup: the caller asked for it to be ignored
                continue
            old[s] = signal.signal(s, handler)
    except ValueError:  # not the main thread: leave signals alone
        pass
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def one_line(text):
    """A message as one line: a library's multi-line report (an image library repeats its
    error per block and adds a generic last line) joined with "; ", each distinct line once,
    control characters and runs of spaces collapsed."""
    lines = []
    for line in str(text).splitlines():
        line = " ".join("".join(ch if ch.isprintable() else " " for ch in line).split())
        if line and not any(line in seen for seen in lines):
            lines = [seen for seen in lines if seen not in line] + [line]
    return "; ".join(lines) or "unknown error"


def _os_message(e):
    text = e.strerror or str(e)
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        text += " (free some space and run the same command again)"
    return f"{e.filename}: {text}" if e.filename else text


def run(func, args, debug=False):
    """func(args) -> exit status, with every failure turned into one line on stderr."""

    def fail(message, status):
        if debug:
            traceback.print_exc()
        print(f"vmlab: error: {one_line(message)}", file=sys.stderr)
        return status

    try:
        with signals_as_interrupt():
            return func(args)
    except VmlabError as e:
        return fail(str(e), 2)
    except KeyboardInterrupt as e:
        print(f"vmlab: {'interrupted' if not isinstance(e, Terminated) else e}", file=sys.stderr)
        return exit_status(e)
    except BrokenPipeError:  # `vmlab scenes | head`
        sys.stderr.close()
        return 0
    except OSError as e:
        return fail(_os_message(e), 1)
    except MemoryError:
        return fail("out of memory (lower --resolution or --light-paths)", 1)
    except Exception as e:  # a bug: say what, and how to see where
        return fail(
            f"unexpected {type(e).__name__}: {e} "
            "(run with --debug for the traceback; please report it)",
            1,
        )
