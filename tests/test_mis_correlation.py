"""The non-recursive MIS evaluation (vmlab/engine/mis_full.py) and correlation-aware weights.

On the random valid paths of tests/test_mis.py (every light type, specular vertices, k = 1..10),
random radii, light-path counts and exponents, and every one of the 31 technique subsets:
  1. the non-recursive weights from the oracle's density lists equal the oracle's (1e-9) and the
     recursive engine's, i.e. what dVCM / dVC / dVM give through the kernels (1e-9 relative);
  2. correlation-aware weights are a partition of unity over the enabled techniques that can build
     the path (1e-9), zero elsewhere, and never give merging more total weight than the balance
     heuristic (every factor c_j lies in [1 / N_light, 1]);
  3. the factor c_j on a path worked out by hand.
"""

import contextlib
import math

import numpy as np
import oracle
import pytest
import test_mis as tm
from hypothesis import given, settings

from vmlab.engine.mis_full import correlation_area, correlation_factor, mis_scratch, path_weights
from vmlab.engine.params import TECHNIQUES

pytestmark = pytest.mark.mis

SUM_TOL = 1e-9
REL_TOL = 1e-9
TINY = 1e-250
FEW = settings(max_examples=max(25, settings.default.max_examples // 8))
STATS = dict(max_rel_oracle=0.0, max_rel_engine=0.0, max_sum_dev=0.0, merge_shift=[])


def names(k):
    """The technique names of the oracle, in the order of mis_full.technique_logs."""
    return [f"s={s}" for s in range(k + 1)] + [f"merge@{j}" for j in range(1, k)]


def lists(path):
    """(p_light, p_camera, p_nee, spec) of a path: the oracle's densities, as mis_full takes
    them."""
    p_L, p_C, p_nee = oracle.densities(path)
    k = path.k
    spec = np.array([False] + [path.specular(i) for i in range(1, k)] + [False])
    return np.array(p_L, float), np.array(p_C, float), float(p_nee), spec


def full(path, subset, beta, radius, n_light, correl_area=0.0):
    """{name: weight} of mis_full.path_weights (0 for techniques it gives no weight)."""
    p_L, p_C, p_nee, spec = lists(path)
    enabled = [1.0 if t in subset else 0.0 for t in TECHNIQUES]
    out = path_weights(
        p_L,
        p_C,
        p_nee,
        spec,
        n_light,
        radius,
        enabled,
        oracle.purely_specular_camera_path(path),
        beta,
        correl_area,
    )
    return dict(zip(names(path.k), out))


def factors(p_L, p_C, spec, area, n_light):
    """c_j, j = 0 .. k-1, of mis_full.correlation_factor (c_0 unused: nan)."""
    k = len(p_L)
    ms = mis_scratch(1, k)
    ms.pl[0, :k], ms.pc[0, :k], ms.spec[0, : k + 1] = p_L, p_C, spec
    return np.array(
        [np.nan] + [correlation_factor(ms, 0, k, j, area, float(n_light)) for j in range(1, k)]
    )


def primary_area(path):
    return correlation_area(float(np.linalg.norm(path.pos[path.k] - path.pos[path.k - 1])))


@pytest.fixture(scope="module", autouse=True)
def report(request):
    yield
    tr = request.config.pluginmanager.get_plugin("terminalreporter")
    cap = request.config.pluginmanager.get_plugin("capturemanager")
    if tr is None or not STATS["merge_shift"]:
        return
    shift = np.array(STATS["merge_shift"])
    with cap.global_and_fixture_disabled() if cap is not None else contextlib.nullcontext():
        tr.write_line(
            "\nnon-recursive MIS: largest relative deviation from the oracle "
            f"{STATS['max_rel_oracle']:.2e}, "
            f"from the recursive engine {STATS['max_rel_engine']:.2e}; "
            "correlation-aware |sum - 1| <= "
            f"{STATS['max_sum_dev']:.2e}; merging's total weight, balance minus correlation-aware: "
            f"mean {shift.mean():.3f}, max {shift.max():.3f} over {len(shift)} (path, subset) pairs"
        )


def _rel(a, b):
    return abs(a - b) / b


@pytest.mark.full
@FEW
@given(tm.paths, tm.betas, tm.radii, tm.light_counts)
def test_full_weights_equal_the_oracle_and_the_recursive_engine(case, beta, radius, n_light):
    path = tm.random_path(*case)
    techs = oracle.techniques(path, n_light, radius)
    ei = tm.EngineInputs(path)
    for subset in tm.SUBSETS:
        got = full(path, subset, beta, radius, n_light)
        want = oracle.weights(path, techs, subset, beta)
        engine = tm.engine_weights(ei, tm.params(subset, beta, radius, n_light))
        where = f"subset {sorted(subset)}, beta {beta}, r {radius}, N {n_light}\n{path.describe()}"
        for t, v in want.items():
            if v > TINY:
                STATS["max_rel_oracle"] = max(STATS["max_rel_oracle"], _rel(got[t], v))
                assert _rel(got[t], v) <= REL_TOL, (t, got[t], v, where)
            else:
                assert got[t] <= 1e-200, (t, got[t], where)
        for t, v in engine.items():
            if v > TINY:
                STATS["max_rel_engine"] = max(STATS["max_rel_engine"], _rel(got[t], v))
                assert _rel(got[t], v) <= REL_TOL, (t, got[t], v, where)


@pytest.mark.full
@FEW
@given(tm.paths, tm.radii, tm.light_counts)
def test_correlation_aware_weights_are_a_partition_of_unity(case, radius, n_light):
    path = tm.random_path(*case)
    techs = {t.name: t for t in oracle.techniques(path, n_light, radius)}
    forced = oracle.purely_specular_camera_path(path)
    area = primary_area(path)
    for subset in tm.SUBSETS:
        w = full(path, subset, 1.0, radius, n_light, area)
        balance = full(path, subset, 1.0, radius, n_light)
        enabled = {
            n
            for n, t in techs.items()
            if t.possible and (t.cls in subset or (forced and t.cls == "s0"))
        }
        where = f"subset {sorted(subset)}, r {radius}, N {n_light}\n{path.describe()}"
        for n, v in w.items():
            assert 0.0 <= v <= 1.0, (n, v, where)
            if n not in enabled:
                assert v == 0.0, (n, v, where)
        if enabled:
            dev = abs(sum(w.values()) - 1.0)
            STATS["max_sum_dev"] = max(STATS["max_sum_dev"], dev)
            assert dev <= SUM_TOL, (w, where)
        else:
            assert sum(w.values()) == 0.0
        merging = sum(v for n, v in w.items() if n.startswith("merge"))
        merging_balance = sum(v for n, v in balance.items() if n.startswith("merge"))
        assert merging <= merging_balance + 1e-12, (merging, merging_balance, where)
        if 0.0 < merging_balance < 1.0:
            STATS["merge_shift"].append(merging_balance - merging)


@FEW
@given(tm.paths, tm.light_counts)
def test_correlation_factors_lie_between_one_sample_and_independence(case, n_light):
    path = tm.random_path(*case)
    k = path.k
    if k < 2:
        return
    p_L, p_C, _, spec = lists(path)
    c = factors(p_L, p_C, spec, primary_area(path), n_light)
    assert np.all(c[1:] >= 1.0 / n_light - 1e-15) and np.all(c[1:] <= 1.0 + 1e-15), c
    assert c[k - 1] == 1.0  # merges at the primary hit share no camera prefix


def test_correlation_factor_by_hand():
    """k = 4: x_0 light, x_1 x_2 x_3 surface, x_4 camera; A = 0.5."""
    p_L = np.array([1.0, 0.4, 3.0, 0.2])  # p_light[1] A = 0.2, p_light[2] A = 1.5 -> 1
    p_C = np.array([0.7, 1.0, 0.8, 6.0])  # p_camera[1] A = 0.5, [2] A = 0.4, [3] A = 3 -> 1
    spec = np.zeros(5, np.bool_)
    c = factors(p_L, p_C, spec, 0.5, 100)
    cam1, light1 = 0.5 * 0.4 * 1.0, 0.2
    cam2, light2 = 0.4 * 1.0, 0.2 * 1.0
    assert c[1] == pytest.approx(cam1 / (cam1 + light1 - cam1 * light1), rel=1e-15)
    assert c[2] == pytest.approx(cam2 / (cam2 + light2 - cam2 * light2), rel=1e-15)
    assert c[3] == 1.0
    # a specular x_2 counts as a sure hit of its disc
    spec[2] = True
    c = factors(p_L, p_C, spec, 0.5, 100)
    cam1 = 0.5 * 1.0 * 1.0
    assert c[1] == pytest.approx(cam1 / (cam1 + light1 - cam1 * light1), rel=1e-15)
    # never below one sample's worth
    c = factors(p_L, np.array([0.7, 1e-9, 0.8, 6.0]), np.zeros(5, np.bool_), 0.5, 100)
    assert c[1] == 1.0 / 100.0
    # the weights of this path: merge at x_j has n p = N pi r^2 prod p_L[0..j] prod p_C[j..3],
    # scaled by c_j
    r, n = 0.05, 100.0
    spec[:] = False
    c = factors(p_L, p_C, spec, 0.5, n)
    q = {
        "s=0": np.prod(p_C),
        "s=1": 0.9 * np.prod(p_C[1:]),
        "s=2": np.prod(p_L[:2]) * np.prod(p_C[2:]),
        "s=3": np.prod(p_L[:3]) * p_C[3],
        "s=4": n * np.prod(p_L),
    }
    for j in (1, 2, 3):
        q[f"merge@{j}"] = n * math.pi * r * r * np.prod(p_L[: j + 1]) * np.prod(p_C[j:]) * c[j]
    out = path_weights(p_L, p_C, 0.9, spec, n, r, np.ones(5), False, 1.0, 0.5)
    z = sum(q.values())
    for name, v in zip(names(4), out):
        assert v == pytest.approx(q[name] / z, rel=1e-12), name


def test_correlation_area_is_the_primary_footprint():
    assert correlation_area(2.0) == pytest.approx(
        math.pi * (2.0 * math.tan(math.pi / 180)) ** 2, rel=1e-15
    )
