"""check_schedule: the properties a radius schedule must have, as a test a researcher runs on their
own (vmlab.extend.schedules, docs/extending.md):

    from vmlab.testing.schedules import check_schedule

    def test_my_schedule():
        check_schedule("my_schedules.py:photon_adaptive")

It fails (AssertionError) on a schedule that does not load, has the wrong signature, or gives a
radius that is not a positive finite number, and warns (ScheduleWarning) when the radius does not
shrink over the run or grows somewhere: progressive photon mapping's bias vanishes only as the
radius does (Knaus and Zwicker 2011), so a schedule that keeps it is consistent only if that is
what you meant (the built-in "constant" is).
"""

import warnings

import numpy as np

from ..errors import VmlabError
from ..extend.schedules import Schedule


class ScheduleWarning(UserWarning):
    """A schedule whose radius does not shrink."""


def check_schedule(schedule, r1=1.0, alpha=0.75, iterations=64, photons=None, seed=0):
    """Run a schedule (a built-in name, module:function or a function) over `iterations`
    iterations from r1 and alpha, as a render does: an adaptive one (f(i, r1, alpha, state)) sees
    after each iteration the photon count photons(i) (default: Poisson with mean 10^4, from `seed`)
    and its radius. Returns the radii r_1 .. r_n as an array."""
    if photons is None:
        counts = np.random.default_rng(seed).poisson(10_000, iterations)
        photons = lambda i: int(counts[i - 1])  # noqa: E731
    try:
        s = Schedule(schedule, float(r1), float(alpha), key="check_schedule")
        radii = []
        for i in range(1, iterations + 1):
            radii.append(s.radius(i))
            s.observe(i, photons(i))
    except VmlabError as e:
        raise AssertionError(str(e)) from None
    radii = np.array(radii)
    grows = np.flatnonzero(radii[1:] > radii[:-1])
    if len(radii) > 1 and not radii[-1] < radii[0]:
        warnings.warn(
            f"radius schedule {s.name}: r_{iterations} = {radii[-1]:.6g} is not below r_1 = "
            f"{radii[0]:.6g}: the merges' bias does not vanish over the run",
            ScheduleWarning,
            stacklevel=2,
        )
    elif len(grows):
        i = int(grows[0]) + 2
        warnings.warn(
            f"radius schedule {s.name}: the radius grows at iteration {i} "
            f"({radii[i - 2]:.6g} -> {radii[i - 1]:.6g})",
            ScheduleWarning,
            stacklevel=2,
        )
    return radii


__all__ = ["ScheduleWarning", "check_schedule"]
