"""A radius schedule that adapts to each iteration's photon count.

Knaus and Zwicker's schedule (2011, eq. 14), r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1), counts
iterations; here each iteration counts by the photons (light vertices) it stored, as progressive
photon mapping's radius reduction counts photons (Hachisuka, Ogaki and Jensen 2008):

    r_{i+1}^2 = r_i^2 (W_i + alpha M_i) / (W_i + M_i),   W_i = M_1 + ... + M_i,

M_i the photons of iteration i. With as many photons every iteration it is Knaus and Zwicker's;
an iteration that stores more photons (a brighter light, more light paths) shrinks the radius
more, one that stores none leaves it.

A schedule that takes a fourth argument, `state`, is adaptive (docs/extending.md): vmlab puts
the previous iteration's photon count in state["photons"] and its radius in state["radius"]
before each iteration but the first, and keeps the schedule's own keys (here "total", W) there,
and in an experiment's checkpoints. Its iterations run in order. From a clone of vmlab:

    vmlab render --algorithm ppm --schedule examples/adaptive_schedule.py:photon_count \\
        --iterations 16 --resolution 128 --output adaptive.exr

and its comparison with the built-in knaus-zwicker: `vmlab experiment examples/kernels.toml`.
Check a schedule with vmlab.testing.schedules.check_schedule.
"""

import math


def photon_count(i, r1, alpha, state):
    if i == 1:
        return r1
    m = state["photons"]
    total = state.get("total", 0) + m
    state["total"] = total
    if total == 0:  # no photon yet: nothing to shrink for
        return state["radius"]
    return state["radius"] * math.sqrt((total + alpha * m) / (total + m))
