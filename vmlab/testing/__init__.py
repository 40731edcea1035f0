"""vmlab's property tests as a tool for researchers: checks to call from pytest on a radius
schedule, merge kernel or MIS heuristic of your own (vmlab.extend, docs/extending.md). vmlab's own
tests call the same checks on the built-in ones. Each check raises AssertionError with a message
that says what failed and by how much, and returns what it measured when it passes.

    from vmlab.testing import check_merge_kernel, check_mis_heuristic, check_schedule

    def test_my_heuristic():
        check_mis_heuristic("my_mis.py:my_heuristic")
"""

from .kernels import check_merge_kernel
from .mis import check_mis_heuristic
from .schedules import ScheduleWarning, check_schedule

__all__ = ["ScheduleWarning", "check_merge_kernel", "check_mis_heuristic", "check_schedule"]
