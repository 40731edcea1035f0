"""Per-pixel merge factors (mis.py): the MIS oracle with a pixel's own radius and technique factors.

A pixel p with radius r_p and variance-aware factors f_lt (light tracing) and f_merge (merging)
must get the weights w_T = c_T (n_T p_T)^beta / sum_U c_U (n_U p_U)^beta of the oracle
(tests/oracle.py) at radius r_p, with c = f_lt, f_merge and 1 for the camera techniques, while its
sub-paths were traced with the iteration's global constants (another radius): the affine
coefficients (vc_b, vm_d) must carry the difference exactly. Checked on the random paths of
tests/test_mis.py for every technique subset, through the kernels' own state updates and technique
functions. With uniform constants the per-pixel functions give today's weights bit for bit.
"""

import pathlib
import tempfile

import numpy as np
import oracle
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_mis import (
    REL_TOL,
    SUBSETS,
    SUM_TOL,
    TINY,
    EngineInputs,
    H,
    W,
    betas,
    engine_states,
    engine_weights,
    kernel_connect,
    kernel_light_trace,
    kernel_merge,
    light_counts,
    params,
    paths,
    radii,
    random_path,
)
from test_mis_full_render import built

from vmlab import load_scene
from vmlab.accel import Accel
from vmlab.engine import TECHNIQUES, bidirectional, layer_names, make_params, mis
from vmlab.engine.state import FilmArrays, PixelMis, pixel_mis
from vmlab.kernels.camera import camera_array

factors = st.floats(-1.2, 1.2).map(lambda e: 10.0**e)  # variance.FACTOR_MAX = 16
# r_p / r: SPPM's radii only shrink from the global r_1 (the base SppmRadii traces with is the
# largest radius). The correction dVC + B (vm_w_p - vm_w) cancels digits when vm_w >> vm_w_p: its
# relative rounding error is about eps (vm_w / vm_w_p), so the ratio is bounded here as in use
# (docs/engine.md).
shrink = st.floats(-0.5, 0.0).map(lambda e: 10.0**e)


def uniform(prm, r_p, f_lt, f_merge):
    """PixelMis with every pixel at radius r_p and factors f_lt, f_merge."""
    n = W * H
    vm_w, vc_w, vm_norm = mis.pixel_constants(
        np.full(n, r_p * r_p), prm.n_light, prm.beta, prm.en_merge > 0, f_merge
    )
    return PixelMis(
        vm_w=vm_w,
        vc_w=vc_w,
        vm_norm=vm_norm,
        radius2=np.full(n, r_p * r_p),
        lt=np.full(n, f_lt),
        found=np.zeros(n),
    )


def engine_weights_px(ei, prm, pm):
    """{technique: weight} the kernels give pixel 0 (the test camera path's row) under pm."""
    k = ei.path.k
    vm_w, vc_w, lt = pm.vm_w[0], pm.vc_w[0], pm.lt[0]
    L, C, s0 = engine_states(ei, prm, pm)
    out = {}
    if s0:
        out["s=0"] = s0
    if prm.en_nee > 0.0 and k >= 2 and not ei.c_spec[1]:
        cv = C[1]
        out["s=1"] = mis.w_next_event_px(
            mis.camera_vcm(cv[0], cv[3], prm),
            mis.pixel_vc(cv[1], cv[4], vm_w, prm),
            *ei.nee,
            vm_w,
            prm,
        )
    if prm.en_conn > 0.0:
        for s, (lpdf_r, cpdf_a, cpdf_r, lpdf_a) in ei.conn.items():
            lv, cv = L[s - 1], C[s]
            out[f"s={s}"] = mis.w_connect_px(
                lv[0],
                mis.pixel_vc(lv[1], lv[6], vm_w, prm),
                lpdf_r,
                cpdf_a,
                mis.camera_vcm(cv[0], cv[3], prm),
                mis.pixel_vc(cv[1], cv[4], vm_w, prm),
                cpdf_r,
                lpdf_a,
                vm_w,
                prm,
            )
    if prm.en_lt > 0.0 and ei.lt is not None:
        lv = L[k - 1]
        out[f"s={k}"] = mis.w_light_trace_px(
            lv[0], mis.pixel_vc(lv[1], lv[6], vm_w, prm), ei.lt[0], ei.lt[1], vm_w, lt, prm
        )
    if prm.en_merge > 0.0:
        for j, (pdf_f, pdf_r) in ei.merge.items():
            lv, cv = L[j], C[j]
            out[f"merge@{j}"] = mis.w_merge_px(
                lv[0],
                mis.pixel_vm(lv[2], lv[7], vc_w, prm),
                pdf_f,
                mis.camera_vcm(cv[0], cv[3], prm),
                mis.pixel_vm(cv[2], cv[5], vc_w, prm),
                pdf_r,
                vc_w,
                prm,
            )
    return out


@pytest.mark.full
@settings(max_examples=60, deadline=None)
@given(paths, betas, radii, shrink, light_counts, factors, factors)
def test_per_pixel_radius_and_factors_give_the_oracle_weights(
    case, beta, radius, shrink, n_light, f_lt, f_merge
):
    path = random_path(*case)
    r_p = radius * shrink
    ei = EngineInputs(path)
    techs = oracle.techniques(path, n_light, r_p)
    for subset in SUBSETS:
        prm = params(
            subset, beta, radius, n_light
        )  # the sub-paths are traced with the global radius
        want = oracle.weights(path, techs, subset, beta, {"lt": f_lt, "merge": f_merge})
        enabled = [v for v in want.values() if v > 0.0]
        if enabled:
            assert abs(sum(want.values()) - 1.0) <= SUM_TOL
        got = engine_weights_px(ei, prm, uniform(prm, r_p, f_lt, f_merge))
        where = (
            f"subset {sorted(subset)}, beta {beta}, r {radius} r_p {r_p}, N {n_light}, "
            f"f {f_lt} {f_merge}\n"
            f"{path.describe()}"
        )
        assert {t for t, v in got.items() if v > TINY} == {
            t for t, v in want.items() if v > TINY
        }, (got, want, where)
        for t, v in want.items():
            if v > TINY:
                assert abs(got[t] - v) <= REL_TOL * v, (
                    f"{t}: engine {got[t]!r} oracle {v!r}\n{where}"
                )


@pytest.mark.full
@settings(max_examples=30, deadline=None)
@given(paths, betas, radii, shrink, light_counts, factors, factors, st.sampled_from(SUBSETS))
def test_the_kernels_technique_functions_follow_the_pixel(
    case, beta, radius, shrink, n_light, f_lt, f_merge, subset
):
    """connect, light_trace and merge_at read the pixel's constants and radius (not the
    iteration's)."""
    path = random_path(*case)
    r_p = radius * shrink
    prm = params(subset, beta, radius, n_light, layer_max=path.k)
    pm = uniform(prm, r_p, f_lt, f_merge)
    ei = EngineInputs(path)
    want = oracle.weights(
        path, oracle.techniques(path, n_light, r_p), subset, beta, {"lt": f_lt, "merge": f_merge}
    )
    L, C, _ = engine_states(ei, prm, pm)
    for name in engine_weights_px(ei, prm, pm):
        if name.startswith("merge@"):
            g = kernel_merge(ei, prm, L, C, int(name[6:]), pm)
        elif name == f"s={path.k}":
            g = kernel_light_trace(ei, prm, L, pm)
        elif name not in ("s=0", "s=1"):
            g = kernel_connect(ei, prm, L, C, int(name[2:]), pm)
        else:
            continue
        if g is not None and want[name] > TINY:
            assert abs(g - want[name]) <= REL_TOL * want[name], (
                name,
                g,
                want[name],
                path.describe(),
            )


@pytest.mark.full
@settings(max_examples=40, deadline=None)
@given(paths, betas, radii, light_counts)
def test_uniform_constants_are_todays_weights_bit_for_bit(case, beta, radius, n_light):
    path = random_path(*case)
    ei = EngineInputs(path)
    for subset in SUBSETS:
        prm = params(subset, beta, radius, n_light)
        assert engine_weights_px(ei, prm, pixel_mis(prm, W * H)) == engine_weights(ei, prm)


def test_pixel_constants_are_constants_per_pixel():
    for beta in (1.0, 2.0, 1.7):
        r = np.array([1e-3, 0.02, 0.3])
        vm_w, vc_w, vm_norm = mis.pixel_constants(
            r * r, 1000, beta, True, np.array([1.0, 2.0, 0.5])
        )
        for i in range(3):
            a, b, c = mis.constants(r[i], 1000, beta, True)
            f = [1.0, 2.0, 0.5][i]
            assert np.isclose(vm_w[i], a * f, rtol=1e-12) and np.isclose(vc_w[i], b / f, rtol=1e-12)
            assert np.isclose(vm_norm[i], c, rtol=1e-12)
        assert not mis.pixel_constants(r * r, 10, beta, False)[0].any()


def test_uniform_and_per_pixel_kernel_variants_render_the_same_films():
    """A render with pm None compiles the kernels' uniform variant (no per-pixel arrays, no affine
    coefficients in its states, 13-double merge records); with every pixel at the iteration's own
    constants the per-pixel variant must give the same film, sums and technique layers, bit for bit
    (vcm: every technique; a textured, smooth-shaded scene and a Cornell box with a point light)."""
    with tempfile.TemporaryDirectory() as d:
        scenes = [load_scene("cbox-spheres-point"), built("smooth-textured", pathlib.Path(d))]
    for scene in scenes:
        sc, w = scene.arrays, 12
        n = w * w
        prm = make_params(5, 2, 8, n, n, TECHNIQUES, False, 2.0, 0.05 * scene.bounds[3], 4)
        films = []
        for pm in (None, pixel_mis(prm, n)):
            film = FilmArrays(np.zeros((n, 3)), np.zeros((len(layer_names(4)), 2, n, 3)))
            bidirectional(Accel(sc), sc, camera_array(scene.camera, w, w), prm, film, pm)
            films.append(film)
        assert films[0].sum.any() and films[0].layers.any()
        assert np.array_equal(films[0].sum, films[1].sum) and np.array_equal(
            films[0].layers, films[1].layers
        )
