"""Participating media (vmlab/scene/media.py, vmlab/kernels/media.py, docs/media.md): the sampling
routines against their pdfs (chi-square), the free-flight weights and tracking estimators against
closed forms, the .vol format, and the scene formats against Mitsuba 3's own loader.

Chi-square tests compare with the Sidak-corrected level for the N_CHI2 tests of this file (alpha
0.01 for the file). Expectation tests accept |mean - truth| <= 5 standard errors of the mean (a
false failure about once in 1.7 million; the seeds are fixed, so the outcome is deterministic);
each states the smallest error it detects at its sample size.
"""

import math

import mitsuba_reference
import numba as nb
import numpy as np
import pytest
from chi2 import PlanarDomain, SphericalDomain, chi2_test, frame_from_axis, sidak

from vmlab import layout as L
from vmlab.errors import VmlabError
from vmlab.kernels import media as km
from vmlab.kernels.rng import rand
from vmlab.scene.format import build_scene
from vmlab.scene.media import NULL_MATERIAL
from vmlab.scene.mitsuba_vol import read_vol, write_vol

N_CHI2 = 12
THRESHOLD = sidak(0.01, N_CHI2)
needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

CAMERA = {"position": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov": 40}
LIGHT = [{"type": "point", "position": [0, 3, 0], "intensity": 1.0}]


def scene_doc(media, shapes=None, **extra):
    doc = {
        "camera": dict(CAMERA),
        "materials": {"white": {"type": "diffuse"}},
        "media": media,
        "shapes": shapes
        or [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "interior": next(iter(media))}],
        "lights": LIGHT,
    }
    doc.update(extra)
    return doc


def one_medium(tmp_path=None, **m):
    """The MediaArrays of a scene with the one medium m (a unit sphere bounds it)."""
    return build_scene(
        scene_doc({"m": m}), str(tmp_path / "s.toml") if tmp_path else "s.toml"
    ).media


def ramp_vol(path, res, lo, hi, channels=1):
    """A grid whose voxel centres (i + 1/2) / res along x hold lo + (hi - lo) (i + 1/2) / res:
    trilinear interpolation reproduces the line exactly between the first and last centre."""
    u = (np.arange(res) + 0.5) / res
    lo, hi = np.broadcast_to(lo, channels), np.broadcast_to(hi, channels)
    x = lo[None, :] + (hi - lo)[None, :] * u[:, None]  # (res, channels)
    data = np.broadcast_to(x[None, None], (2, 2, res, channels))
    write_vol(path, data)
    return str(path)


# ---------------------------------------------------------------------------------------------
# batch drivers: one compiled loop per routine


@nb.njit(cache=True)
def _phase_samples(kind, g, wi, n, seed):
    out = np.empty((n, 3))
    pdf = np.empty(n)
    val = np.empty(n)
    for i in range(n):
        x, y, z, p = km.phase_sample(
            kind, g, wi[0], wi[1], wi[2], rand(seed, 0, i, 0), rand(seed, 0, i, 1)
        )
        out[i] = x, y, z
        pdf[i] = p
        val[i] = km.phase_eval(kind, g, wi[0], wi[1], wi[2], x, y, z)
    return out, pdf, val


@nb.njit(cache=True)
def _flights(media, gh, gd, m, o, d, t_max, n, seed, spectral_mis, tracked):
    """n free flights: (t, scattered, w (n, 3)); channels drawn as Mitsuba's volpath does."""
    t = np.empty(n)
    sc = np.zeros(n, np.bool_)
    w = np.empty((n, 3))
    for i in range(n):
        ch = km.sample_channel(rand(seed, 1, i, 7))
        if tracked:
            r = km.delta_track(
                media, gh, gd, m, o[0], o[1], o[2], d[0], d[1], d[2], t_max, seed, 1, i, 3
            )
        else:
            r = km.free_flight(
                media,
                gh,
                gd,
                m,
                o[0],
                o[1],
                o[2],
                d[0],
                d[1],
                d[2],
                t_max,
                ch,
                spectral_mis,
                seed,
                1,
                i,
                3,
            )
        t[i], sc[i] = r[0], r[1]
        w[i] = r[2], r[3], r[4]
    return t, sc, w


@nb.njit(cache=True)
def _transmittances(media, gh, gd, m, o, d, t_max, n, seed, dim=5):
    out = np.empty((n, 3))
    for i in range(n):
        out[i] = km.transmittance(
            media, gh, gd, m, o[0], o[1], o[2], d[0], d[1], d[2], t_max, seed, 2, i, dim
        )
    return out


@nb.njit(cache=True)
def _lookups(gh, gd, g, pts):
    out = np.empty((len(pts), 3))
    for i in range(len(pts)):
        out[i] = km.grid_eval(gh, gd, g, pts[i, 0], pts[i, 1], pts[i, 2])
    return out


def assert_mean(samples, truth, what, k=5.0):
    """|mean - truth| <= k standard errors of the mean, per column."""
    samples = np.atleast_2d(np.asarray(samples, np.float64).T).T
    mean = samples.mean(axis=0)
    se = samples.std(axis=0, ddof=1) / math.sqrt(len(samples))
    bad = np.abs(mean - truth) > k * np.maximum(se, 1e-12)
    assert not bad.any(), f"{what}: mean {mean} vs {truth} (standard error {se})"
    return se


# ---------------------------------------------------------------------------------------------
# phase functions


def hg_reference(g, cos_wo_wi):
    """Henyey and Greenstein (1941) in Mitsuba 3's convention: cos between wo and wi, wi pointing
    back along the incoming ray, so g > 0 peaks at wo = -wi."""
    return (1 - g * g) / (4 * math.pi * (1 + g * g + 2 * g * cos_wo_wi) ** 1.5)


@pytest.mark.parametrize(
    "kind,g",
    [
        (L.PHASE_ISOTROPIC, 0.0),
        (L.PHASE_HG, -0.6),
        (L.PHASE_HG, 0.3),
        (L.PHASE_HG, 0.9),
    ],
)
def test_phase_sampling_chi2(kind, g):
    """200k directions from phase_sample against phase_eval (= pdf) in a frame about the travel
    direction -wi; the sample's pdf equals the evaluated one. Detects a lobe about the wrong axis
    (g's sign, wi against -wi) and a pdf off by 1 %."""
    wi = np.array([0.3, -0.5, 0.81])
    wi /= np.linalg.norm(wi)
    n = 200_000
    d, pdf, val = _phase_samples(kind, g, wi, n, 11)
    np.testing.assert_allclose(pdf, val, rtol=1e-9)
    ref = (
        (lambda w: np.full(len(w), 0.25 / math.pi))
        if kind == 0
        else (lambda w: hg_reference(g, w @ wi))
    )
    np.testing.assert_allclose(val, ref(d), rtol=1e-9)
    r = chi2_test(d, ref, SphericalDomain(frame_from_axis(-wi)), THRESHOLD, res=(32, 32))
    r.assert_passed()
    if kind == L.PHASE_HG:  # g is the mean cosine about the direction of travel, -wi
        assert_mean(d @ -wi, g, "mean cosine")


@needs_mitsuba
def test_hg_matches_mitsuba_eval():
    """vmlab's hg value against Mitsuba 3's eval_pdf of hg for the same (wi, wo): the convention
    of g's sign and of the directions (src/phase/hg.cpp)."""
    import mitsuba as mi

    rng = np.random.default_rng(3)
    ctx = mi.PhaseFunctionContext(None)
    for g in (-0.5, 0.2, 0.8):
        ph = mi.load_dict({"type": "hg", "g": g})
        for _ in range(20):
            wi, wo = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
            mei = mi.MediumInteraction3f()
            mei.wi = mi.Vector3f(*wi)
            mei.sh_frame = mi.Frame3f(mei.wi)
            val, pdf = ph.eval_pdf(ctx, mei, mi.Vector3f(*wo))
            ours = km.phase_eval(L.PHASE_HG, g, *wi, *wo)
            assert ours == pytest.approx(pdf, rel=1e-5)
            assert ours == pytest.approx(val[0], rel=1e-5)


# ---------------------------------------------------------------------------------------------
# free flights in homogeneous media


def test_homogeneous_distance_chi2():
    """Distances drawn in one channel's sigma_t up to a surface at t_max: density
    sigma exp(-sigma t) on [0, t_max), the escapes (probability exp(-sigma t_max)) in the rest
    cell. Detects the wrong channel's sigma_t (here 0.4 against 1.3) and a rate 2 % off."""
    rows = one_medium(type="homogeneous", sigma_t=[0.4, 1.3, 2.0], albedo=0.5).media
    n, t_max = 100_000, 1.5
    t, sc, _ = _flights(
        rows,
        np.zeros((0, 25)),
        np.zeros(0),
        0,
        np.zeros(3),
        np.array([0, 0, 1.0]),
        t_max,
        n,
        5,
        False,
        False,
    )
    # _flights draws its channel; keep the flights of channel 1
    ch = np.array([km.sample_channel(rand(5, 1, i, 7)) for i in range(n)])
    keep = ch == 1
    pts = np.stack([t[keep & sc], np.full((keep & sc).sum(), 0.5)], axis=1)
    s = 1.3
    r = chi2_test(
        pts,
        lambda q: s * np.exp(-s * q[:, 0]),
        PlanarDomain(((0.0, t_max), (0.0, 1.0))),
        THRESHOLD,
        n_total=keep.sum(),
        res=(64, 1),
    )
    r.assert_passed()
    assert np.all(t[~sc] == t_max)


@pytest.mark.parametrize("spectral_mis", [False, True])
def test_homogeneous_flight_weights_unbiased(spectral_mis):
    """The flight's weights estimate what they stand for, per channel, whichever channel drew the
    distance: E[w 1{no collision}] = T(t_max) = exp(-sigma_t t_max) and E[w 1{collision}] =
    integral of T(t) sigma_s over [0, t_max] = albedo (1 - T(t_max)). 200k flights detect an
    error of about 1 % of T (a weight that forgets the pdf of the other channels' choice, or
    sigma_t for sigma_s)."""
    sigma, albedo, t_max = np.array([0.4, 1.3, 2.0]), np.array([0.9, 0.5, 0.2]), 1.5
    rows = one_medium(type="homogeneous", sigma_t=list(sigma), albedo=list(albedo)).media
    n = 200_000
    _, sc, w = _flights(
        rows,
        np.zeros((0, 25)),
        np.zeros(0),
        0,
        np.zeros(3),
        np.array([1.0, 0, 0]),
        t_max,
        n,
        9,
        spectral_mis,
        False,
    )
    T = np.exp(-sigma * t_max)
    assert_mean(w * ~sc[:, None], T, "no collision")
    assert_mean(w * sc[:, None], albedo * (1 - T), "collision")


def test_spectral_mis_covers_a_clear_channel():
    """sigma_t = (0, 1, 2): a path whose channel is the clear one never collides, so the single
    channel's pdf (Mitsuba's volpath) misses the other channels' scattering on a third of the
    paths; the balance heuristic over the channels does not: E[w 1{collision}] = albedo
    (1 - T) in every channel."""
    sigma, t_max = np.array([0.0, 1.0, 2.0]), 2.0
    rows = one_medium(type="homogeneous", sigma_t=list(sigma), albedo=1.0).media
    args = (rows, np.zeros((0, 25)), np.zeros(0), 0, np.zeros(3), np.array([0, 1.0, 0]), t_max)
    truth = 1 - np.exp(-sigma * t_max)
    _, sc, w = _flights(*args, 200_000, 4, True, False)
    assert_mean(w * sc[:, None], truth, "spectral MIS")
    _, sc, w = _flights(*args, 200_000, 4, False, False)
    assert (w * sc[:, None]).mean(axis=0)[2] < 0.75 * truth[2]  # the bias documented in media.md


# ---------------------------------------------------------------------------------------------
# grids: lookup, delta and ratio tracking


def test_constant_grid_tracking_matches_closed_form(tmp_path):
    """A heterogeneous medium of one constant value (a 4^3 .vol grid of sigma_t = (0.5, 1, 2),
    placed by to_world on [-1, 1]^3) against the homogeneous closed form along a ray crossing it
    (length 2): ratio tracking's mean transmittance exp(-2 sigma_t); delta tracking's escape
    rate, weights and grey collision distances (chi-square against sigma exp(-sigma t))."""
    sigma = np.array([0.5, 1.0, 2.0])
    write_vol(tmp_path / "c.vol", np.broadcast_to(sigma, (4, 4, 4, 3)))
    grid = {
        "type": "gridvolume",
        "file": "c.vol",
        "to_world": [{"scale": 2.0}, {"translate": [-1, -1, -1]}],
    }
    m = one_medium(tmp_path, type="heterogeneous", sigma_t=grid, albedo=[0.9, 0.6, 0.3])
    assert m.media[0, L.MED_MAJORANT] == 2.0
    np.testing.assert_allclose(m.media[0, L.MED_BOX : L.MED_BOX + 6], [-1, -1, -1, 1, 1, 1])
    o, d = np.array([0.2, -0.3, -5.0]), np.array([0.0, 0.0, 1.0])
    T = np.exp(-2 * sigma)
    args = (m.media, m.grid_head, m.grid_data, 0, o, d)
    tr = _transmittances(*args, 20.0, 100_000, 1)
    assert_mean(tr, T, "ratio tracking")
    assert np.all(_transmittances(*args, 3.5, 10, 1) == 1.0)  # the ray stops before the box
    _, sc, w = _flights(*args, 20.0, 200_000, 2, False, True)
    assert_mean(w * ~sc[:, None], T, "delta tracking, no collision")
    assert_mean(w * sc[:, None], [0.9, 0.6, 0.3] * (1 - T), "delta tracking, collision")

    write_vol(tmp_path / "g.vol", np.full((3, 3, 3), 0.8))
    grey = one_medium(tmp_path, type="heterogeneous", sigma_t=dict(grid, file="g.vol"), scale=1.5)
    t, sc, w = _flights(
        grey.media, grey.grid_head, grey.grid_data, 0, o, d, 20.0, 100_000, 3, False, True
    )
    s = 1.2
    assert np.allclose(w[sc], 0.75) and np.all(w[~sc] == 1.0)  # the default albedo; passes: 1
    pts = np.stack([t[sc] - 4.0, np.full(sc.sum(), 0.5)], axis=1)
    r = chi2_test(
        pts,
        lambda q: s * np.exp(-s * q[:, 0]),
        PlanarDomain(((0.0, 2.0), (0.0, 1.0))),
        THRESHOLD,
        n_total=len(t),
        res=(64, 1),
        name="delta tracking, constant grid",
    )
    r.assert_passed()


def ramp_integral(lo, hi, res, u0, u1, length):
    """Integral of the clamped trilinear ramp lo + (hi - lo) clip(u, c0, c1) (c0, c1 the first and
    last voxel centres) over the unit-cube span [u0, u1] of x, the cube `length` wide in the
    world, in closed form."""
    c0, c1 = 0.5 / res, 1 - 0.5 / res

    def F(u):  # an antiderivative of clip(u, c0, c1)
        return c0 * min(u, c0) + (min(max(u, c0), c1) ** 2 - c0**2) / 2 + c1 * max(u - c1, 0.0)

    return (lo * (u1 - u0) + (hi - lo) * (F(u1) - F(u0))) * length


def test_ramp_grid_transmittance_matches_exp_integral(tmp_path):
    """A grid that rises linearly along x (8 voxels, three channels with different ramps, world
    width 3): the mean of 100k ratio-tracking estimates against exp(-integral of sigma_t) along
    rays through the ramp, from outside the box and from inside it; detects 1 % errors of T (a
    lookup half a voxel off, a majorant below the maximum)."""
    lo, hi = np.array([0.1, 0.5, 0.0]), np.array([1.0, 3.0, 4.0])
    ramp_vol(tmp_path / "r.vol", 8, lo, hi, channels=3)
    grid = {"type": "gridvolume", "file": "r.vol", "to_world": {"scale": [3, 1, 1]}}
    m = one_medium(tmp_path, type="heterogeneous", sigma_t=grid, scale=0.5)
    assert m.media[0, L.MED_MAJORANT] == pytest.approx(0.5 * (lo + (hi - lo) * 15 / 16).max())
    d = np.array([1.0, 0, 0])
    for x0, t_max in ((-2.0, 10.0), (0.6, 1.8)):
        o = np.array([x0, 0.5, 0.5])
        u0, u1 = max(x0, 0.0) / 3, min(x0 + t_max, 3.0) / 3
        T = np.exp(-0.5 * ramp_integral(lo, hi, 8, u0, u1, 3.0))
        tr = _transmittances(m.media, m.grid_head, m.grid_data, 0, o, d, t_max, 100_000, 7)
        se = assert_mean(tr, T, f"ratio tracking from x = {x0}")
        assert np.all(se < 0.005)


def test_ramp_grid_delta_tracking_chi2(tmp_path):
    """Delta tracking's first real collision on a grey ramp has the density
    sigma_t(t) exp(-integral_0^t sigma_t): a chi-square test over the crossing (detects
    collisions drawn at the majorant's rate without the null-collision rejection, or the
    ramp's direction reversed)."""
    ramp_vol(tmp_path / "r.vol", 16, 0.2, 2.0)
    grid = {"type": "gridvolume", "file": "r.vol", "to_world": {"scale": [2, 1, 1]}}
    m = one_medium(tmp_path, type="heterogeneous", sigma_t=grid, albedo=1.0)
    o, d = np.array([0.0, 0.3, 0.7]), np.array([1.0, 0, 0])
    n = 100_000
    t, sc, w = _flights(m.media, m.grid_head, m.grid_data, 0, o, d, 5.0, n, 8, False, True)
    assert np.allclose(w[sc], 1.0)  # albedo 1, grey

    def sigma(x):
        return 0.2 + 1.8 * np.clip(x / 2, 0.5 / 16, 1 - 0.5 / 16)

    xs = np.linspace(0, 2, 400_001)
    cum = np.concatenate([[0], np.cumsum((sigma(xs[1:]) + sigma(xs[:-1])) / 2 * np.diff(xs))])

    def pdf(q):
        return sigma(q[:, 0]) * np.exp(-np.interp(q[:, 0], xs, cum))

    pts = np.stack([t[sc], np.full(sc.sum(), 0.5)], axis=1)
    r = chi2_test(
        pts, pdf, PlanarDomain(((0.0, 2.0), (0.0, 1.0))), THRESHOLD, n_total=n, res=(64, 1)
    )
    r.assert_passed()


def test_tracking_walks_of_neighbouring_dimensions_are_independent(tmp_path):
    """A walk's j-th number is at dim + j 2^32, so the walks of a vertex's dimensions 5 and 6
    share no number: their ratio-tracking estimates on one path are uncorrelated (|r| within 5
    standard errors of 0 over 20k paths). Walks that stepped through consecutive dimensions would
    be the same walk shifted by one number (r = 0.47 with a stride of 1)."""
    write_vol(tmp_path / "c.vol", np.broadcast_to([0.5, 1.0, 2.0], (2, 2, 2, 3)))
    m = one_medium(tmp_path, type="heterogeneous", sigma_t={"type": "gridvolume", "file": "c.vol"})
    args = (m.media, m.grid_head, m.grid_data, 0, np.array([-1.0, 0.5, 0.5]), np.array([1.0, 0, 0]))
    n = 20_000
    a = _transmittances(*args, 5.0, n, 3, 5)[:, 0]
    b = _transmittances(*args, 5.0, n, 3, 6)[:, 0]
    assert abs(np.corrcoef(a, b)[0, 1]) < 5 / math.sqrt(n)


@needs_mitsuba
def test_grid_lookup_matches_mitsuba(tmp_path):
    """grid_eval at 300 random world points (inside, near and outside the box) against Mitsuba
    3's gridvolume eval of the same .vol, for a rotated, scaled, translated to_world, both
    filters, one and three channels, and use_grid_bbox (the file's box)."""
    import mitsuba as mi

    rng = np.random.default_rng(2)
    write_vol(tmp_path / "a.vol", rng.random((3, 4, 5, 3)), (1, 2, 3, 2, 4, 4))
    write_vol(tmp_path / "b.vol", rng.random((5, 2, 3)), (1, 2, 3, 2, 4, 4))
    ops = [
        {"scale": [2, 1, 0.5]},
        {"rotate": {"axis": [0, 0.6, 0.8], "angle": 30}},
        {"translate": [1, 2, 3]},
    ]
    xf = mi.ScalarTransform4f().translate([1, 2, 3]).rotate([0, 0.6, 0.8], 30).scale([2, 1, 0.5])
    for f in ("a.vol", "b.vol"):
        for filt in ("trilinear", "nearest"):
            for bbox in (False, True):
                grid = {
                    "type": "gridvolume",
                    "file": f,
                    "filter_type": filt,
                    "use_grid_bbox": bbox,
                    "to_world": ops,
                }
                m = one_medium(tmp_path, type="heterogeneous", sigma_t=grid)
                vol = mi.load_dict(
                    {
                        "type": "gridvolume",
                        "filename": str(tmp_path / f),
                        "filter_type": filt,
                        "use_grid_bbox": bbox,
                        "to_world": xf,
                    }
                )
                lo, hi = np.array(vol.bbox().min), np.array(vol.bbox().max)
                np.testing.assert_allclose(
                    m.grid_head[0, L.G_BOX : L.G_BOX + 6],
                    np.concatenate([lo, hi]),
                    rtol=1e-5,
                    atol=1e-5,
                )
                pts = lo + (hi - lo) * rng.uniform(-0.2, 1.2, size=(300, 3))
                ours = _lookups(m.grid_head, m.grid_data, 0, pts)
                it = mi.Interaction3f()
                theirs = []
                for p in pts:
                    it.p = mi.Point3f(*p)
                    theirs.append(np.array(vol.eval(it)))
                np.testing.assert_allclose(
                    ours, theirs, rtol=1e-4, atol=1e-5, err_msg=f"{f} {filt} use_grid_bbox={bbox}"
                )
                assert m.media[0, L.MED_MAJORANT] == pytest.approx(vol.max(), rel=1e-6)


# ---------------------------------------------------------------------------------------------
# .vol files


def test_vol_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    for shape in ((2, 3, 4), (3, 2, 5, 3), (1, 1, 1, 6)):
        data = rng.random(shape).astype(np.float32)
        write_vol(tmp_path / "x.vol", data, (-1, -2, -3, 4, 5, 6))
        back, bbox = read_vol(tmp_path / "x.vol")
        assert back.shape == (shape + (1,))[:4] if len(shape) == 3 else back.shape == shape
        np.testing.assert_array_equal(back.reshape(data.shape), data)
        np.testing.assert_array_equal(bbox, [-1, -2, -3, 4, 5, 6])
    raw = (tmp_path / "x.vol").read_bytes()
    assert raw[:4] == b"VOL\x03" and raw[4:8] == (1).to_bytes(4, "little")
    assert raw[8:20] == b"".join(n.to_bytes(4, "little") for n in (1, 1, 1))


@needs_mitsuba
def test_vol_files_read_by_mitsuba_and_back(tmp_path):
    """Our writer's file as Mitsuba 3's VolumeGrid reads it (size, channels, values x fastest,
    maximum), and Mitsuba's writer's file as ours reads it."""
    import mitsuba as mi

    data = np.random.default_rng(1).random((3, 4, 5, 3)).astype(np.float32)
    write_vol(tmp_path / "ours.vol", data)
    g = mi.VolumeGrid(str(tmp_path / "ours.vol"))
    assert list(g.size()) == [5, 4, 3] and g.channel_count() == 3
    np.testing.assert_array_equal(np.array(g), data)
    assert g.max() == data.max()
    mi.VolumeGrid(data).write(str(tmp_path / "theirs.vol"))
    back, bbox = read_vol(tmp_path / "theirs.vol")
    np.testing.assert_array_equal(back, data)
    np.testing.assert_array_equal(bbox, [0, 0, 0, 1, 1, 1])


@pytest.mark.parametrize(
    "raw,message",
    [
        (b"VOX\x03" + bytes(44), "does not start with 'VOL'"),
        (b"VOL\x02" + bytes(44), "version 2; only version 3"),
        (b"VOL\x03" + (2).to_bytes(4, "little") + bytes(40), "encoding 2; only 1 (float32)"),
        (b"VOL\x03", "shorter than its 48-byte header"),
    ],
)
def test_vol_errors(tmp_path, raw, message):
    (tmp_path / "bad.vol").write_bytes(raw)
    with pytest.raises(VmlabError, match=str(tmp_path / "bad.vol").replace("\\", "\\\\")) as e:
        read_vol(tmp_path / "bad.vol")
    assert message in str(e.value)
    write_vol(tmp_path / "short.vol", np.ones((2, 2, 2)))
    (tmp_path / "short.vol").write_bytes((tmp_path / "short.vol").read_bytes()[:-4])
    with pytest.raises(VmlabError, match="needs 80 bytes, the file has 76"):
        read_vol(tmp_path / "short.vol")


# ---------------------------------------------------------------------------------------------
# the scene model (TOML)


def test_scene_without_media_has_none():
    doc = scene_doc({"m": {"type": "homogeneous"}})
    del doc["media"]
    doc["shapes"] = [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "white"}]
    s = build_scene(doc)
    assert s.media is None and s.medium_names == [] and NULL_MATERIAL not in s.material_names


def test_media_defaults_bindings_and_null_interfaces():
    """Mitsuba 3's defaults (sigma_t 1, albedo 0.75, scale 1, isotropic; hg's g 0.8); sigma_a and
    sigma_s as sigma_t and albedo; per-triangle and per-sphere interior/exterior in shape order;
    a shape without a material a null interface; the camera's medium."""
    media = {
        "fog": {"type": "homogeneous"},
        "ink": {
            "type": "homogeneous",
            "sigma_a": [0.1, 0.2, 0.0],
            "sigma_s": [0.3, 0.0, 0.0],
            "scale": 2.0,
            "phase": {"type": "hg"},
            "sample_emitters": False,
        },
    }
    shapes = [
        {
            "type": "quads",
            "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
            "quads": [[0, 1, 2, 3]],
            "material": "white",
            "exterior": "fog",
        },
        {"type": "sphere", "center": [0, 0, 0], "radius": 1, "interior": "ink", "exterior": "fog"},
        {"type": "cube", "material": "white"},
        {"type": "sphere", "center": [3, 0, 0], "radius": 1, "material": "white"},
    ]
    doc = scene_doc(media, shapes)
    doc["camera"]["medium"] = "fog"
    s = build_scene(doc)
    m = s.media
    assert s.medium_names == ["fog", "ink"]
    np.testing.assert_array_equal(m.media[0, L.MED_SIGMA_T : L.MED_SIGMA_T + 3], 1.0)
    np.testing.assert_array_equal(m.media[0, L.MED_ALBEDO : L.MED_ALBEDO + 3], 0.75)
    assert m.media[0, L.MED_PHASE] == L.PHASE_ISOTROPIC and m.media[0, L.MED_SAMPLE_EMITTERS]
    np.testing.assert_allclose(m.media[1, L.MED_SIGMA_T : L.MED_SIGMA_T + 3], [0.8, 0.4, 0.0])
    np.testing.assert_allclose(m.media[1, L.MED_ALBEDO : L.MED_ALBEDO + 3], [0.75, 0.0, 0.0])
    assert m.media[1, L.MED_PHASE] == L.PHASE_HG and m.media[1, L.MED_G] == 0.8
    assert m.media[1, L.MED_SAMPLE_EMITTERS] == 0
    np.testing.assert_array_equal(m.tri_exterior, [0, 0] + [-1] * 12)
    np.testing.assert_array_equal(m.tri_interior, [-1] * 14)
    np.testing.assert_array_equal(m.sph_interior, [1, -1])
    np.testing.assert_array_equal(m.sph_exterior, [0, -1])
    assert m.camera_medium[0] == 0
    null = s.material_names.index(NULL_MATERIAL)
    assert m.null_material[0] == null and s.arrays.sph_mat[0] == null
    assert s.arrays.sph_mat[1] == s.material_names.index("white")


@pytest.mark.parametrize(
    "media,shape_extra,key,message",
    [
        ({"type": "fluid"}, {}, "media.m.type", "got 'fluid'; allowed: homogeneous, heterogeneous"),
        ({"type": "homogeneous", "albedo": 1.5}, {}, "media.m.albedo", "must be in [0, 1]"),
        ({"type": "homogeneous", "sigma_t": -1}, {}, "media.m.sigma_t", "must be >= 0"),
        ({"type": "homogeneous", "density": 1}, {}, "media.m.density", "unknown key; allowed"),
        (
            {"type": "homogeneous", "phase": {"type": "hg", "g": 1.0}},
            {},
            "media.m.phase.g",
            "must be < 1.0",
        ),
        (
            {"type": "homogeneous", "phase": "rayleigh"},
            {},
            "media.m.phase.type",
            "unknown phase function 'rayleigh'; allowed: isotropic, hg",
        ),
        (
            {"type": "homogeneous", "sigma_s": 1, "albedo": 0.5},
            {},
            "media.m.albedo",
            "either sigma_t and albedo or sigma_a and sigma_s",
        ),
        (
            {"type": "homogeneous", "sigma_t": {"type": "gridvolume", "file": "x.vol"}},
            {},
            "media.m.sigma_t",
            'a grid needs type = "heterogeneous"',
        ),
        (
            {"type": "heterogeneous", "sigma_t": {"type": "gridvolume", "file": "none.vol"}},
            {},
            "media.m.sigma_t.file",
            "grid volume file not found",
        ),
        (
            {
                "type": "heterogeneous",
                "sigma_t": {"type": "gridvolume", "file": "g.vol", "filter_type": "cubic"},
            },
            {},
            "media.m.sigma_t.filter_type",
            "allowed: trilinear, nearest",
        ),
        (
            {
                "type": "heterogeneous",
                "sigma_t": {"type": "gridvolume", "file": "g.vol", "wrap_mode": "repeat"},
            },
            {},
            "media.m.sigma_t.wrap_mode",
            "allowed: clamp",
        ),
        (
            {"type": "homogeneous"},
            {"interior": "smoke"},
            "shapes[0].interior",
            "unknown medium 'smoke'; defined: m",
        ),
        (
            {"type": "homogeneous"},
            {"camera": "smoke"},
            "camera.medium",
            "unknown medium 'smoke'; defined: m",
        ),
    ],
)
def test_media_errors_name_file_key_and_allowed_values(tmp_path, media, shape_extra, key, message):
    write_vol(tmp_path / "g.vol", np.ones((2, 2, 2)))
    doc = scene_doc({"m": media})
    if "camera" in shape_extra:
        doc["camera"]["medium"] = shape_extra["camera"]
    else:
        doc["shapes"][0].update(shape_extra)
    path = str(tmp_path / "bad.toml")
    with pytest.raises(VmlabError) as e:
        build_scene(doc, path)
    assert str(e.value).startswith(f"{path}: {key}: "), str(e.value)
    assert message in str(e.value)


def test_render_refuses_media_naming_them(tmp_path):
    """The scene loads; the render entry refuses an algorithm other than pt, naming the medium,
    the algorithm and what renders media (tests/test_volpath.py renders them with pt)."""
    from vmlab.render import Renderer

    (tmp_path / "fog.toml").write_text(
        "[camera]\nposition = [0, 0, 5]\nlook_at = [0, 0, 0]\nup = [0, 1, 0]\nfov = 40\n"
        'medium = "fog"\n[materials.white]\ntype = "diffuse"\n[media.fog]\n'
        'type = "homogeneous"\nsigma_t = 0.1\n[[shapes]]\ntype = "sphere"\ncenter = [0, 0, 0]\n'
        "radius = 1\n"
        'material = "white"\n[[lights]]\ntype = "point"\nposition = [0, 3, 0]\nintensity = 1\n'
    )
    with pytest.raises(VmlabError, match=r"participating media \('fog'\); algorithm 'bpt'") as e:
        Renderer(str(tmp_path / "fog.toml"), algorithm="bpt", resolution=(4, 4))
    assert "use --algorithm pt" in str(e.value)


# ---------------------------------------------------------------------------------------------
# Mitsuba XML


XML = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
    <ref id="fog"/>
    <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film>
  </sensor>
  <medium type="homogeneous" id="fog">
    <rgb name="albedo" value="0.9, 0.8, 0.7"/>
    <float name="sigma_t" value="0.25"/>
    <float name="scale" value="2"/>
    <phase type="hg"><float name="g" value="0.4"/></phase>
  </medium>
  <medium type="heterogeneous" id="smoke">
    <volume type="gridvolume" name="sigma_t">
      <string name="filename" value="ramp.vol"/>
      <transform name="to_world"><scale value="2"/><translate value="-1, -1, -1"/></transform>
    </volume>
    <float name="albedo" value="0.6"/>
    <float name="scale" value="3"/>
  </medium>
  <medium type="homogeneous" id="ink">
    <volume type="constvolume" name="sigma_t"><rgb name="value" value="4, 2, 1"/></volume>
  </medium>
  <shape type="sphere" id="ball">
    <bsdf type="null"/>
    <ref name="interior" id="smoke"/>
    <ref name="exterior" id="fog"/>
  </shape>
  <shape type="sphere" id="glass">
    <point name="center" x="3" y="0" z="0"/>
    <bsdf type="dielectric"/>
    <ref name="interior" id="ink"/>
    <ref name="exterior" id="fog"/>
  </shape>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><translate value="0, -2, 0"/></transform>
    <bsdf type="diffuse"/>
  </shape>
  <emitter type="point"><point name="position" value="0, 3, 0"/></emitter>
  <integrator type="volpath"/>
</scene>
"""


def write_xml(tmp_path):
    ramp_vol(tmp_path / "ramp.vol", 4, 0.5, 2.0)
    (tmp_path / "media.xml").write_text(XML)
    return str(tmp_path / "media.xml")


@needs_mitsuba
def test_xml_media_match_mitsuba_parameters(tmp_path):
    """The media of an XML scene as vmlab translates them against mi.load_file + mi.traverse:
    sigma_t, albedo, scale and g as Mitsuba 3 reports them, the grid's values, majorant and box,
    and which medium is inside and outside each shape and around the sensor."""
    import mitsuba as mi

    from vmlab.scene import load_scene

    path = write_xml(tmp_path)
    s = load_scene(path)
    m = s.media
    assert s.medium_names == ["fog", "smoke", "ink"]
    scene = mi.load_file(path)
    p = mi.traverse(scene)
    by_id = {}
    for sh in scene.shapes():
        by_id[sh.id()] = (sh.interior_medium(), sh.exterior_medium())
    fog = by_id["ball"][1]
    fog_p = mi.traverse(fog)
    row = m.media[0]
    assert row[L.MED_TYPE] == L.MED_HOMOGENEOUS
    np.testing.assert_allclose(
        row[L.MED_SIGMA_T : L.MED_SIGMA_T + 3],
        fog_p["scale"] * np.broadcast_to(fog_p["sigma_t.value.value"], 3),
        rtol=1e-6,
    )
    np.testing.assert_allclose(
        row[L.MED_ALBEDO : L.MED_ALBEDO + 3],
        np.array(fog_p["albedo.value.value"]),
        rtol=1e-6,
    )
    assert row[L.MED_G] == pytest.approx(fog_p["phase_function.g"], rel=1e-6)
    smoke = mi.traverse(by_id["ball"][0])
    row = m.media[1]
    assert row[L.MED_SCALE] == smoke["scale"] and row[L.MED_PHASE] == L.PHASE_ISOTROPIC
    np.testing.assert_allclose(row[L.MED_ALBEDO : L.MED_ALBEDO + 3], smoke["albedo.value.value"])
    g = int(row[L.MED_SIGMA_GRID])
    data = np.array(smoke["sigma_t.data"]).reshape(-1)
    off = int(m.grid_head[g, L.G_OFFSET])
    np.testing.assert_allclose(m.grid_data[off : off + len(data)], data, rtol=1e-7)
    mei = mi.MediumInteraction3f()
    assert row[L.MED_MAJORANT] == pytest.approx(by_id["ball"][0].get_majorant(mei)[0], rel=1e-6)
    ray = mi.Ray3f(mi.Point3f(-5, 0.1, 0.2), mi.Vector3f(1, 0, 0))
    hit, t0, t1 = by_id["ball"][0].intersect_aabb(ray)
    ours = km.clip_box(row[L.MED_BOX :], -5, 0.1, 0.2, 1, 0, 0, np.inf)
    assert hit and ours == pytest.approx((t0, t1), rel=1e-6)
    ink = mi.traverse(by_id["glass"][0])
    np.testing.assert_allclose(
        m.media[2, L.MED_SIGMA_T : L.MED_SIGMA_T + 3],
        np.array(ink["sigma_t.value.value"]),
    )
    # bindings: ball is a null interface (smoke inside, fog outside), glass a dielectric
    np.testing.assert_array_equal(m.sph_interior, [1, 2])
    np.testing.assert_array_equal(m.sph_exterior, [0, 0])
    assert s.arrays.sph_mat[0] == m.null_material[0] != s.arrays.sph_mat[1]
    assert m.camera_medium[0] == 0
    assert mi.traverse(scene.sensors()[0].get_medium())["scale"] == 2.0  # fog's
    np.testing.assert_array_equal(m.tri_interior, -1)
    assert len(p.keys()) > 0


@pytest.mark.parametrize(
    "old,new,message",
    [
        (
            'type="heterogeneous" id="smoke"',
            'type="fluid" id="smoke"',
            "medium type 'fluid' is not supported; allowed: homogeneous, heterogeneous",
        ),
        (
            '<phase type="hg">',
            '<phase type="rayleigh">',
            "phase function 'rayleigh' is not supported; allowed: isotropic, hg",
        ),
        (
            '<float name="sigma_t" value="0.25"/>',
            '<rgb name="sigma_t" value="2, 1, 1"/>',
            "an <rgb> sigma_t must lie in [0, 1]",
        ),
        (
            'volume type="gridvolume"',
            'volume type="sphericalvolume"',
            "volume type 'sphericalvolume' is not supported; allowed: gridvolume, constvolume",
        ),
        (
            '<ref name="exterior" id="fog"/>\n  </shape>\n  <shape type="sphere" id="glass">',
            '<ref name="outside" id="fog"/>\n  </shape>\n  <shape type="sphere" id="glass">',
            "a shape's medium is named interior or exterior, got 'outside'",
        ),
    ],
    ids=["medium-type", "phase-type", "rgb-sigma", "volume-type", "medium-name"],
)
def test_xml_media_errors(tmp_path, old, new, message):
    from vmlab.scene import load_scene

    path = write_xml(tmp_path)
    text = open(path).read()
    assert old in text
    open(path, "w").write(text.replace(old, new, 1))
    with pytest.raises(VmlabError) as e:
        load_scene(path)
    assert str(e.value).startswith(path + ":") and message in str(e.value), str(e.value)


@needs_mitsuba
def test_check_import_compares_media(tmp_path):
    """`vmlab check-import` on the media scene agrees; against a reference whose fog is denser and
    whose ball has no exterior medium it names the element and the parameter."""
    from vmlab.scene.mitsuba_check import check

    path = write_xml(tmp_path)
    rep = check(path)
    assert rep.disagreements == [], rep.lines()
    text = open(path).read()
    other = tmp_path / "other.xml"
    other.write_text(
        text.replace(
            '<float name="sigma_t" value="0.25"/>', '<float name="sigma_t" value="0.3"/>'
        ).replace(
            '<ref name="exterior" id="fog"/>\n  </shape>\n  <shape type="sphere" id="glass">',
            '</shape>\n  <shape type="sphere" id="glass">',
        )
    )
    lines = check(path, reference=str(other)).disagreements
    assert any(
        "(exterior 'fog'): sigma_t * scale: vmlab (0.5, 0.5, 0.5), Mitsuba 3 (0.6," in x
        for x in lines
    )
    assert any("exterior medium: vmlab fog, Mitsuba 3 None" in x for x in lines), lines
    assert any("<sensor> (medium 'fog'): sigma_t * scale" in x for x in lines), lines


def test_albedo_grid_in_a_homogeneous_medium(tmp_path):
    """Mitsuba's homogeneous medium takes a spatially varying albedo: a collision's weight holds
    the albedo grid's value there, E[w 1{collision}] = integral of exp(-t) albedo(t) over the
    crossing (a 16-voxel ramp from 0.2 to 1 along x: 0.338; the ramp looked up reversed gives
    0.421; 200k flights detect about 1 % of the truth)."""
    ramp_vol(tmp_path / "a.vol", 16, 0.2, 1.0)
    m = one_medium(tmp_path, type="homogeneous", albedo={"type": "gridvolume", "file": "a.vol"})
    o, d = np.array([0.0, 0.5, 0.5]), np.array([1.0, 0, 0])
    _, sc, w = _flights(m.media, m.grid_head, m.grid_data, 0, o, d, 1.0, 200_000, 6, True, False)
    xs = np.linspace(0, 1, 100_001)
    f = np.exp(-xs) * (0.2 + 0.8 * np.clip(xs, 0.5 / 16, 1 - 0.5 / 16))
    truth = float(np.sum((f[1:] + f[:-1]) / 2 * np.diff(xs)))
    assert_mean(w[:, 0] * sc, truth, "albedo grid")


def test_convert_keeps_media(tmp_path):
    """`vmlab convert` of the media scene writes [media.NAME] tables, interior / exterior keys and
    the camera's medium that load into the same arrays as the XML."""
    from vmlab.scene import load_scene
    from vmlab.scene.mitsuba_toml import convert

    path = write_xml(tmp_path)
    convert(path, str(tmp_path / "media.toml"))
    a, b = load_scene(path), load_scene(str(tmp_path / "media.toml"))
    for name, x, y in zip(a.media._fields, a.media, b.media):
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.medium_names == b.medium_names
