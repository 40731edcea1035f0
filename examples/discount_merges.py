"""An MIS heuristic that discounts merges: the power heuristic (exponent 2) with each merge's
(n p)^2 scaled by DISCOUNT, so that connections and the other unbiased techniques take over the
paths that merging shares with them, and merging keeps the paths only it samples well (caustics
seen through specular surfaces). Any factor > 0 keeps the weights a partition of unity, so the
estimator stays unbiased beyond merging's own bias; DISCOUNT = 1 is the power heuristic itself.

Render with it from the repository's root (docs/extending.md):

    vmlab render --scene cbox-spheres-point --algorithm vcm \
        --mis examples/discount_merges.py:discount_merges

compare it with the power heuristic in an experiment (examples/mis.toml):

    vmlab experiment examples/mis.toml --out runs/mis

and check that its weights sum to one, in a test of your own:

    from vmlab.testing.mis import check_mis_heuristic
    check_mis_heuristic("examples/discount_merges.py:discount_merges")
"""

import math

import numba

from vmlab.extend.heuristics import MERGE, largest_enabled

DISCOUNT = 0.25  # a compile-time constant: numba reads it when it compiles the heuristic


@numba.njit
def discount_merges(log_np, enabled, kind, sampled):
    """The weight of technique `sampled`: its discounted (n p)^2 over the sum of every enabled
    technique's, in log space (relative to the largest) so that long paths do not underflow."""
    top = largest_enabled(log_np, enabled)
    z = 0.0
    for t in range(len(log_np)):
        if enabled[t]:
            z += _term(log_np[t] - top, kind[t])
    return _term(log_np[sampled] - top, kind[sampled]) / z


@numba.njit
def _term(log_np, kind):
    return math.exp(2.0 * log_np) * (DISCOUNT if kind == MERGE else 1.0)
