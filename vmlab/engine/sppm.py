"""Stochastic progressive photon mapping (Hachisuka and Jensen 2009): per-pixel radii.

An iteration is PPM's (light pass -> merge grid -> camera paths through specular bounces
to their first non-specular vertex, the visible point), but the visible point of pixel p
gathers the photons within its own radius R_p and, instead of adding a density estimate,
accumulates the pixel's photon statistics. After the pass each pixel updates them
(Hachisuka and Jensen 2009, Sec. 4, eqs. 6-9, with alpha the fraction of new photons kept):

    N' = N + alpha M,   R'^2 = R^2 N' / (N + M),   tau' = (tau + Phi) R'^2 / R^2

where M is the number of photons found this iteration and Phi the flux they bring (camera
throughput x BSDF x photon throughput, summed). The radiance estimate after i iterations
of n light paths each is L_p = tau_p / (pi R_p^2 n i), plus the emission that the camera
paths saw directly or through specular chains (the film's mean, as in PPM).

Unlike every other algorithm, iteration i depends on all earlier ones (the radii), so an
SPPM render is sequential: `Sppm` holds the per-pixel state and refuses an iteration out
of order. The film still holds a running sum whose mean is the estimate: after iteration i
the update adds E_p(i) - E_p(i - 1) to pixel p's sum, with E_p(i) = i L_p(i) = tau_p /
(pi R_p^2 n), so film.sum / i = emission mean + L_p(i) at every i, and chunks, checkpoints
and `Film.merge` keep working.
"""

import math
from collections import namedtuple

import numba as nb
import numpy as np

from ..errors import VmlabError
from ..kernels import bsdf
from ..kernels.texture import material_of
from ..layout import R_PLEN, R_THR, R_WI
from ..mergegrid import QUERY_BLOCK, gather_block, within
from ..parallel import parallel_for, stage
from .camerapass import lobes_at, trace_camera_paths
from .iteration import bidirectional
from .lightpass import build_merge_grid, trace_light_paths
from .mis import constants, pixel_constants
from .state import PixelMis
from .vertex import frame_only, is_smooth, shading_correction

SppmState = namedtuple(
    "SppmState",
    [
        "radius2",  # (n_pixels,) R_p^2
        "photons",  # (n_pixels,) N_p, the accumulated (fractional) photon count
        "tau",  # (n_pixels, 3) accumulated flux, unnormalised (divide by pi R^2 n i)
        "found",  # (n_pixels,) M_p of the iteration being rendered
        "flux",  # (n_pixels, 3) Phi_p of the iteration being rendered
    ],
)


def sppm_state(n_pixels, r1):
    """Every pixel starts at radius r1 with no photons."""
    return SppmState(
        radius2=np.full(n_pixels, float(r1) ** 2),
        photons=np.zeros(n_pixels),
        tau=np.zeros((n_pixels, 3)),
        found=np.zeros(n_pixels),
        flux=np.zeros((n_pixels, 3)),
    )


@nb.njit(cache=True, nogil=True)
def gather(lo, hi, scene, params, queue, paths, pixel_stats, grid):
    """The visible points among the active paths gather their photons (the camera pass's merge
    stage for SPPM; it allocates the range query's row buffer and looks up a block of queries at
    a time, like camerapass.camera_merge)."""
    found = np.empty(64 * QUERY_BLOCK, np.int64)
    ranges, offsets = np.empty((QUERY_BLOCK, 16), np.int64), np.empty(QUERY_BLOCK + 1, np.int64)
    for k0 in range(lo, hi, QUERY_BLOCK):
        k1 = min(k0 + QUERY_BLOCK, hi)
        found = gather_block(grid, paths.pos, queue, k0, k1, paths.nonspec, ranges, found, offsets)
        for k in range(k0, k1):
            if paths.nonspec[queue[k]]:
                gather_at(
                    scene,
                    params,
                    paths,
                    queue[k],
                    pixel_stats,
                    grid,
                    found,
                    offsets[k - k0],
                    offsets[k - k0 + 1],
                )


@stage  # not a stage, but compiled as one: without reference counting (see gather)
def gather_at(scene, params, paths, p, pixel_stats, grid, found, first, end):
    """Add the photons within R_p of pixel p's visible point, among the grid's rows
    found[first .. end - 1] (those within the grid's r, the largest R: mergegrid.gather_block),
    to M_p and Phi_p."""
    if end == first:
        return
    px, py, pz, r2 = paths.pos[p, 0], paths.pos[p, 1], paths.pos[p, 2], pixel_stats.radius2[p]
    plen = paths.plen[p]
    mt, m = material_of(scene.mats, scene.mat_tex, paths.row, p, paths.mat[p])
    ns = (paths.ns[p, 0], paths.ns[p, 1], paths.ns[p, 2])  # the shading frame (vertex.py)
    smooth = is_smooth(paths.n, paths.ns, p)
    w_fix = (-paths.d[p, 0], -paths.d[p, 1], -paths.d[p, 2])
    p_diffuse, p_glossy, _ = lobes_at(scene, paths, p)
    data = grid.data
    count, fr_sum, fg_sum, fb_sum = 0, 0.0, 0.0, 0.0
    for j in range(first, end):
        rec = data[found[j]]
        if not within(grid, found[j], px, py, pz, r2) or int(rec[R_PLEN]) + plen > params.max_len:
            # farther than R_p, or a path longer than max_length: not part of the estimate,
            # not counted
            continue
        count += 1
        w_photon = (rec[R_WI], rec[R_WI + 1], rec[R_WI + 2])
        fr, fg, fb, cos_c, _, _ = bsdf.evaluate_lobes(
            mt, m, p_diffuse, p_glossy, ns, w_fix, w_photon, scene.mitsuba_rows
        )
        if smooth:  # photons arrive per geometric area: |w.ns| / |w.n| (camerapass.merge_at)
            corr, cos_g = shading_correction(
                (paths.n[p, 0], paths.n[p, 1], paths.n[p, 2]),
                ns,
                w_fix,
                w_photon,
                False,
                frame_only(mt, m),
            )
            k = corr * cos_c / cos_g if cos_g > 0.0 else 0.0  # corr 1 but under normal maps
            fr, fg, fb = fr * k, fg * k, fb * k
        fr_sum += fr * rec[R_THR]
        fg_sum += fg * rec[R_THR + 1]
        fb_sum += fb * rec[R_THR + 2]
    pixel_stats.found[p] += count
    pixel_stats.flux[p, 0] += paths.thr[p, 0] * fr_sum
    pixel_stats.flux[p, 1] += paths.thr[p, 1] * fg_sum
    pixel_stats.flux[p, 2] += paths.thr[p, 2] * fb_sum


@nb.njit(cache=True, inline="always")
def shrink_radius(pixel_stats, p, m, alpha):
    """Pixel p after m new photons: N' = N + alpha M, R'^2 = R^2 N' / (N + M) (Hachisuka and
    Jensen 2009, eqs. 6-7); returns R'^2 / R^2 (1 when no photon came)."""
    if m <= 0.0:
        return 1.0
    n_new = pixel_stats.photons[p] + alpha * m
    shrink = n_new / (pixel_stats.photons[p] + m)
    pixel_stats.photons[p] = n_new
    pixel_stats.radius2[p] *= shrink
    return shrink


@stage
def update(lo, hi, pixel_stats, alpha, inv_n_light, film_sum):
    """Hachisuka and Jensen's per-pixel update after an iteration; adds E_p(i) - E_p(i - 1) to
    the film (see the module docstring) and clears the iteration's M_p and Phi_p."""
    for p in range(lo, hi):
        r2 = pixel_stats.radius2[p]
        before = 1.0 / (math.pi * r2) * inv_n_light
        old = (
            pixel_stats.tau[p, 0] * before,
            pixel_stats.tau[p, 1] * before,
            pixel_stats.tau[p, 2] * before,
        )
        shrink = shrink_radius(pixel_stats, p, pixel_stats.found[p], alpha)
        after = 1.0 / (math.pi * pixel_stats.radius2[p]) * inv_n_light
        for c in range(3):
            pixel_stats.tau[p, c] = (pixel_stats.tau[p, c] + pixel_stats.flux[p, c]) * shrink
            film_sum[p, c] += pixel_stats.tau[p, c] * after - old[c]
            pixel_stats.flux[p, c] = 0.0
        pixel_stats.found[p] = 0.0


class Sppm:
    """The SPPM integrator of one render: its per-pixel state, advanced one iteration at a time.
    Called as every integrator is, f(accel, sc, cam, prm, film) -> light vertices stored."""

    def __init__(self, n_pixels, r1, alpha):
        self.state = sppm_state(n_pixels, r1)
        self.alpha = float(alpha)
        self.iterations = 0

    def _in_order(self, prm, what):
        """Refuse an iteration other than the next one: each pixel's radius depends on every earlier
        iteration."""
        if prm.iteration != self.iterations + 1:
            raise VmlabError(
                f"{what} renders its iterations in order "
                "(each pixel's radius depends on every earlier iteration): "
                f"iteration {self.iterations + 1} is next, "
                f"iteration {prm.iteration} was asked for; "
                "render it in one process from its first iteration on "
                "(not in chunks on several workers)"
            )

    def __call__(self, accel, sc, cam, prm, film):
        self._in_order(prm, "sppm")
        st = self.state
        lv = trace_light_paths(accel, sc, cam, prm, film)
        grid = build_merge_grid(sc, lv, math.sqrt(st.radius2.max()))  # cells fit the largest radius
        trace_camera_paths(accel, sc, cam, prm, film, lv, grid, sppm=(gather, st))
        parallel_for(update, prm.n_pixels, st, self.alpha, 1.0 / prm.n_light, film.sum)
        self.iterations += 1
        return len(lv.path)

    def snapshot(self):
        """The state as a dict of arrays (with the iteration count), for checkpoints."""
        out = {
            k: v.copy()
            for k, v in self.state._asdict().items()
            if k in ("radius2", "photons", "tau")
        }
        out["iterations"] = np.array(self.iterations)
        return out

    def restore(self, snapshot):
        """Continue from a snapshot() exactly: the next iteration is snapshot's count + 1."""
        for k in ("radius2", "photons", "tau"):
            a = np.asarray(snapshot[k], np.float64)
            if a.shape != getattr(self.state, k).shape:
                raise VmlabError(
                    f"sppm state: {k} has shape {a.shape}, this render needs "
                    f"{getattr(self.state, k).shape}"
                )
            getattr(self.state, k)[...] = a
        self.iterations = int(snapshot["iterations"])


# SPPM radii for the merges of bpm and vcm. Each iteration is VCM's (or BPM's) estimator with a
# radius r_p of pixel p's own, fixed before the iteration from the earlier ones: its MIS weights
# are a partition of unity for those radii (mis.py, per-pixel merge factors), so the iteration is
# an ordinary estimate with merging's kernel bias at r_p, and the film averages the iterations as
# for a global radius. Only the radii follow Hachisuka and Jensen's update (eqs. 6-8 above), with
# M_p the photons within r_p of the pixel's first merging vertex (its visible point):
# docs/engine.md.


@stage
def update_radii(lo, hi, pixel_stats, alpha, found):
    """N' = N + alpha M, R'^2 = R^2 N' / (N + M) per pixel (Hachisuka and Jensen 2009, eqs. 6-7)."""
    for p in range(lo, hi):
        shrink_radius(pixel_stats, p, found[p], alpha)


class SppmRadii(Sppm):
    """bpm or vcm with SPPM's per-pixel radii (radius_mode "sppm"): sequential like Sppm, with the
    same snapshot() / restore() (its flux tau stays zero: the film holds the estimate)."""

    def __call__(self, accel, sc, cam, prm, film):
        self._in_order(prm, "--radius-mode sppm")
        st = self.state
        merging = prm.en_merge > 0
        r = math.sqrt(
            st.radius2.max()
        )  # the grid's cells fit the largest radius; the globals are its
        vm_w, vc_w, vm_norm = constants(r, prm.n_light, prm.beta, merging)
        prm = prm._replace(radius=r, vm_w=vm_w, vc_w=vc_w, vm_norm=vm_norm)
        vm_w_p, vc_w_p, vm_norm_p = pixel_constants(st.radius2, prm.n_light, prm.beta, merging)
        pm = PixelMis(
            vm_w=vm_w_p,
            vc_w=vc_w_p,
            vm_norm=vm_norm_p,
            radius2=st.radius2.copy(),
            lt=np.ones(prm.n_pixels),
            found=np.zeros(prm.n_pixels),
        )
        stored = bidirectional(accel, sc, cam, prm, film, pm)
        parallel_for(update_radii, prm.n_pixels, st, self.alpha, pm.found)
        self.iterations += 1
        return stored
