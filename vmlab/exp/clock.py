"""Render time on two clocks: the wall clock and the CPU time of the rendering process.

A render's wall time grows with whatever else shares the cores. Its CPU time, the process's
(CLOCK_PROCESS_CPUTIME_ID: time.process_time, summed over every thread of the process, so
vmlab.parallel's pool threads count; they are threads of the process that renders), does not: it
counts the cycles the render was given, not the time it waited for them. What it still feels of a
busy machine is second order (shared caches and memory bandwidth, an SMT sibling, clock frequency).
So equal-time checkpoints and efficiencies use CPU time by default (`time_basis = "cpu"`).

CPU time is core-seconds: a render on two threads spends about twice its wall time. Every method
runs on the same threads, so the comparison stays fair; a method that keeps its threads idle (a
serial stage) is not charged for the idle cores, as it would be on the wall clock.

Why not a calibrated work unit (rays traced, or iterations times a per-method cost measured once on
an idle machine): a unit counts only what it names, while the methods differ in work that no one
unit names (merging's grid queries and photon storage, MIS bookkeeping, sub-path sampling), and a
calibration is one scene's and one machine's. CPU time measures all of it, on every run.

The process's CPU time is the render's only while the process renders one thing at a time. The
local runner does; so does a Dask worker with one task thread (vmlab.distributed.connect starts them
so). On a worker with several task threads concurrent tasks share the process's CPU time: there it
is not recorded (None) and CPU-time checkpoints are refused (cluster.py).
"""

import time

BASES = ("cpu", "wall")
COLUMNS = dict(cpu="cpu_s", wall="time_s")  # metrics.csv / ensemble.csv column of each basis
LABELS = dict(cpu="CPU time", wall="wall time")


def column(basis):
    """The metrics.csv column that holds render seconds on `basis`."""
    return COLUMNS[basis]


def label(basis):
    return LABELS[basis]


class Clock:
    """Seconds spent inside `with clock:` blocks, on the wall clock and in process CPU time, added
    up. cpu None: not known (a run begun before CPU time was recorded, or a shared worker); it stays
    None."""

    def __init__(self, wall=0.0, cpu=0.0):
        self.wall = float(wall)
        self.cpu = None if cpu is None else float(cpu)
        self._start = None

    def __enter__(self):
        self._start = (time.perf_counter(), time.process_time())
        return self

    def __exit__(self, *exc):
        w0, c0 = self._start
        self.wall += time.perf_counter() - w0
        if self.cpu is not None:
            self.cpu += time.process_time() - c0
        return False

    def seconds(self, basis):
        """Seconds on `basis` ('cpu' or 'wall'); None where the CPU time is not known."""
        return self.cpu if basis == "cpu" else self.wall
