#!/usr/bin/env python3
"""Mutation check: plant one plausible radiometric bug at a time and see which test kills it.

    .venv/bin/python tools/mutants.py                 # every mutant, table to stdout
    .venv/bin/python tools/mutants.py --out table.md  # and to a file
    .venv/bin/python tools/mutants.py --only phong-norm,vm-norm --baseline

Each mutant is (id, class, file, exact old snippet, new snippet, pytest selection). For
each one the repository is copied (without .git, .venv and caches) to one fixed temporary
folder, the snippet is replaced (it must occur exactly once, or the tool stops), and the
selected tests run there with this worktree's interpreter, PYTHONPATH pointing at the copy
and a guard plugin (-p _mutant_guard) that aborts unless `vmlab` is imported from the copy.
A mutant is killed when pytest reports failures (exit status 1), survives when the
selection passes (0); any other status (collection error, guard, timeout) is reported as
such, never as a kill.

The numba cache (VMLAB_CACHE_DIR, one for the whole check) is keyed on a hash of every
kernel source (vmlab/_numba_cache.py), so a mutated kernel always compiles afresh and
mutants of non-kernel files reuse the unmutated kernels; the copy's path is fixed so that
numba's per-file index stays valid between mutants.

When code moves, re-point the snippets of its mutants (the tool says which no longer match).
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import namedtuple

Mutant = namedtuple("Mutant", "id cls file old new tests")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# fmt: off
MUTANTS = [
    # --- BSDFs -------------------------------------------------------------------------------
    Mutant("phong-norm", "bsdf: lobe normalisation", "vmlab/kernels/bsdf.py",
           "lobe = (e + 2.0) * 0.5 * INV_PI * dot_r**e",
           "lobe = (e + 1.0) * 0.5 * INV_PI * dot_r**e",
           ["tests/test_bsdf_albedo.py"]),
    Mutant("phong-scale", "bsdf: lobe value", "vmlab/kernels/bsdf.py",
           "lobe = (e + 2.0) * 0.5 * INV_PI * dot_r**e",
           "lobe = 1.5 * (e + 2.0) * 0.5 * INV_PI * dot_r**e",
           ["tests/test_bsdf_albedo.py"]),
    Mutant("lambert-10pct", "bsdf: lobe value", "vmlab/kernels/bsdf.py",
           "fr += mats[m, M_KD] * INV_PI\n", "fr += mats[m, M_KD] * INV_PI * 1.1\n",
           ["tests/test_bsdf_albedo.py"]),
    Mutant("fresnel-10pct", "bsdf: Fresnel", "vmlab/kernels/bsdf.py",
           "return 0.5 * (r_par * r_par + r_perp * r_perp)",
           "return 0.55 * (r_par * r_par + r_perp * r_perp)",
           ["tests/test_bsdf_albedo.py", "-k", "glass"]),
    Mutant("refraction-eta", "bsdf: radiance scaling", "vmlab/kernels/bsdf.py",
           "k *= eta * eta  # radiance", "k *= eta  # radiance",
           ["tests/test_bsdf_albedo.py", "-k", "glass"]),
    Mutant("mirror-cos", "bsdf: specular weight", "vmlab/kernels/bsdf.py",
           "k = R / c\n", "k = R\n",
           ["tests/test_bsdf_albedo.py", "-k", "mirror"]),
    # --- Mitsuba 3's BSDFs (kernels/microfacet.py) ---------------------------------------------
    Mutant("ggx-ndf-norm", "microfacet: D normalisation", "vmlab/kernels/microfacet.py",
           "return 1.0 / (math.pi * au * av * d * d)", "return 1.1 / (math.pi * au * av * d * d)",
           ["tests/test_microfacet.py", "-k", "albedo or chi2"]),
    Mutant("sample-pdf-10pct", "microfacet: sampling pdf", "vmlab/kernels/microfacet.py",
           "        return BsdfSample((fr, fg, fb), (wgx, wgy, wgz), pdf_f, cg, event)\n",
           "        return BsdfSample((fr, fg, fb), (wgx, wgy, wgz), pdf_f * 1.1, cg, event)\n",
           ["tests/test_microfacet_agreement.py"]),
    Mutant("rough-refraction-adjoint", "microfacet: adjoint eta^2", "vmlab/kernels/microfacet.py",
           "k = core * (eta_g * eta_g if from_light else eta_f * eta_f)",
           "k = core * eta_f * eta_f",
           ["tests/test_microfacet.py", "-k", "reciprocity or furnace"]),
    Mutant("conductor-fresnel-k", "microfacet: conductor Fresnel", "vmlab/kernels/microfacet.py",
           "a2b2 = math.sqrt(t0 * t0 + 4.0 * eta * eta * k * k)",
           "a2b2 = math.sqrt(t0 * t0 + 4.0 * eta * k * k)",
           ["tests/test_microfacet.py", "-k", "fresnel"]),
    Mutant("plastic-fdr", "microfacet: plastic internal reflectance", "vmlab/kernels/microfacet.py",
           "return rho / (1.0 - fdr) * (1.0 - f_fix)",
           "return rho / (1.0 - 0.9 * fdr) * (1.0 - f_fix)",
           ["tests/test_mitsuba.py", "-m", "",
            "-k", "material and plastic and pt and not rough and not nonlinear"]),
    # --- lights ------------------------------------------------------------------------------
    Mutant("sun-10pct", "lights: directional power", "vmlab/kernels/lights.py",
           "er,\n            eg,\n            eb,\n            -lights[l, L_DIR],",
           "1.1 * er,\n            1.1 * eg,\n            1.1 * eb,\n"
           "            -lights[l, L_DIR],",
           ["tests/test_light_power.py"]),
    Mutant("infinite-emit-10pct", "lights: directional/background power", "vmlab/kernels/lights.py",
           "return er, eg, eb, ox, oy, oz, dx, dy, dz, pdf_w * pos_pdf, pdf_w, 1.0",
           "return 1.1 * er, 1.1 * eg, 1.1 * eb, "
           "ox, oy, oz, dx, dy, dz, pdf_w * pos_pdf, pdf_w, 1.0",
           ["tests/test_light_power.py"]),
    Mutant("sky-radiance-10pct", "lights: background power", "vmlab/kernels/lights.py",
           "lights[l, L_E],\n"
           "            lights[l, L_E + 1],\n"
           "            lights[l, L_E + 2],\n"
           "            UNIFORM_SPHERE_PDF,",
           "1.1 * lights[l, L_E],\n"
           "            1.1 * lights[l, L_E + 1],\n"
           "            1.1 * lights[l, L_E + 2],\n"
           "            UNIFORM_SPHERE_PDF,",
           ["tests/test_light_power.py", "-k", "background"]),
    Mutant("point-falloff", "lights: point irradiance", "vmlab/kernels/lights.py",
           "return er, eg, eb, dx / d, dy / d, dz / d, d, d2, UNIFORM_SPHERE_PDF, 1.0",
           "return er, eg, eb, dx / d, dy / d, dz / d, d, d2 * 1.1, UNIFORM_SPHERE_PDF, 1.0",
           ["tests/test_light_power.py", "-k", "point"]),
    Mutant("area-direct-pdf", "lights: area pdf", "vmlab/kernels/lights.py",
           "inv_area * d2 / cos_l, inv_area * cos_l * INV_PI, cos_l",
           "inv_area * d2, inv_area * cos_l * INV_PI, cos_l",
           ["tests/test_light_power.py", "-k", "area"]),
    Mutant("area-emit-10pct", "lights: area emission (light paths only)", "vmlab/kernels/lights.py",
           "er * lz,\n            eg * lz,\n            eb * lz,\n            ox,",
           "1.1 * er * lz,\n            1.1 * eg * lz,\n"
           "            1.1 * eb * lz,\n            ox,",
           ["tests/test_light_agreement.py", "-k", "lt-ceiling"]),
    Mutant("envmap-no-sin", "lights: envmap pdf (no solid-angle conversion)",
           "vmlab/kernels/envmap.py",
           "pdf = (pmf.reshape(h - 1, w) / omega[:, None]).reshape(-1)",
           "pdf = (pmf.reshape(h - 1, w) / omega.mean()).reshape(-1)",
           ["tests/test_light_sampling.py", "-k", "envmap"]),
    Mutant("envmap-flip-u", "lights: envmap lat-long mapping", "vmlab/kernels/envmap.py",
           "u = math.atan2(x, -z) / TWO_PI - 0.5 / w", "u = math.atan2(-x, -z) / TWO_PI - 0.5 / w",
           ["tests/test_mitsuba_lights.py", "-k", "eval"]),
    Mutant("sphere-cone-pdf", "lights: sphere light solid-angle pdf", "vmlab/kernels/lights.py",
           "0.5 * INV_PI / one_minus_cos,\n        inv_area",
           "0.55 * INV_PI / one_minus_cos,\n        inv_area",
           ["tests/test_light_sampling.py", "-k", "sphere"]),
    # (sphere-shadow-end, which dropped lights.shadow_tmax, is gone: next_event's shadow ray now
    # aims at the light point from its offset origin, so the sphere's entry is that point but in a
    # band O(offset) wide)
    Mutant("connect-shadow-end", "connection: shadow ray end", "vmlab/engine/camerapass.py",
           "sx / tmax,\n        sy / tmax,\n        sz / tmax,\n        tmax,\n",
           "dx,\n        dy,\n        dz,\n"
           "        (tx - ox) * dx + (ty - oy) * dy + (tz - oz) * dz,\n",
           ["tests/test_connection.py", "-k", "2m"]),
    Mutant("nee-shadow-end", "next event: shadow ray end", "vmlab/engine/camerapass.py",
           "tmax = to_q - OFFSET_REL * max(abs(qx), abs(qy), abs(qz), dist)",
           "sx, sy, sz = lx, ly, lz\n"
           "        tmax = (qx - ox) * lx + (qy - oy) * ly + (qz - oz) * lz"
           " - OFFSET_REL * max(abs(qx), abs(qy), abs(qz), dist)",
           ["tests/test_connection.py"]),
    Mutant("sphere-first-hit", "MIS: sphere light directPdfA on light paths",
           "vmlab/engine/lightpass.py",
           "return mis(pdf_w / (paths.t[i] * paths.t[i]), params.beta)", "return 1.0",
           ["tests/test_mitsuba_lights.py", "-k", "bpt-sphere"]),
    Mutant("spot-cosine-ramp", "lights: spot falloff", "vmlab/kernels/lights.py",
           "return (lights[l, L_SPOT_CUTOFF] - math.acos(min(cos_t, 1.0)))"
           " * lights[l, L_SPOT_INV_RAMP]",
           "return (cos_t - lights[l, L_SPOT_COS_CUTOFF])"
           " / (lights[l, L_SPOT_COS_BEAM] - lights[l, L_SPOT_COS_CUTOFF])",
           ["tests/test_light_sampling.py", "-k", "spot"]),
    # --- radius schedules --------------------------------------------------------------------
    Mutant("radius-grows", "radius schedule", "vmlab/engine/params.py",
           "return r1 * iteration ** ((alpha - 1.0) / 2.0)",
           "return r1 * iteration ** ((1.0 - alpha) / 2.0)",
           ["tests/test_radius.py"]),
    Mutant("kz-off-by-one", "radius schedule", "vmlab/engine/params.py",
           "math.lgamma(iteration + alpha) - math.lgamma(1.0 + alpha)",
           "math.lgamma(iteration + 1.0 + alpha) - math.lgamma(1.0 + alpha)",
           ["tests/test_radius.py"]),
    Mutant("radius-not-wired", "radius schedule", "vmlab/render.py",
           "return radius_at(iteration, self.r1, self.alpha, self.schedule)",
           "return radius_at(1, self.r1, self.alpha, self.schedule)",
           ["tests/test_radius.py"]),
    # --- merging -----------------------------------------------------------------------------
    Mutant("vm-norm-10pct", "merging: kernel normalisation", "vmlab/engine/camerapass.py",
           "s = w * vm_norm_p\n", "s = w * vm_norm_p * 1.1\n",
           ["tests/test_analytic.py", "-k", "point_light and ppm"]),
    Mutant("vm-norm-param", "merging: normalisation", "vmlab/engine/mis.py",
           "mis(1.0 / eta, beta), 1.0 / eta", "mis(1.0 / eta, beta), 1.1 / eta",
           ["tests/test_analytic.py", "-k", "point_light and bpm"]),
    Mutant("merge-radius-test", "merging: range", "vmlab/mergegrid.py",
           "pos, r2, room = grid.pos, grid.radius2, found.shape[0] - first",
           "pos, r2, room = grid.pos, 0.7 * grid.radius2, found.shape[0] - first",
           ["tests/test_env_furnace.py", "-k", "diffuse and (bpm or ppm)"]),
    Mutant("grid-cell", "merging: grid", "vmlab/mergegrid.py",
           "inv_cell = 1.0 / (2.0 * radius)", "inv_cell = 1.0 / (0.5 * radius)",
           ["tests/test_mergegrid.py"]),
    Mutant("sppm-flux-unscaled", "merging: SPPM", "vmlab/engine/sppm.py",
           "pixel_stats.tau[p, c] = (pixel_stats.tau[p, c] + pixel_stats.flux[p, c]) * shrink",
           "pixel_stats.tau[p, c] = pixel_stats.tau[p, c] + pixel_stats.flux[p, c]",
           ["tests/test_sppm.py", "-k", "point_light"]),
    Mutant("sppm-alpha-ignored", "merging: SPPM", "vmlab/engine/sppm.py",
           "n_new = pixel_stats.photons[p] + alpha * m", "n_new = pixel_stats.photons[p] + m",
           ["tests/test_sppm.py", "-k", "statistics"]),
    Mutant("ppm-every-vertex", "merging: PPM", "vmlab/engine/camerapass.py",
           "paths.alive[p] = False  # PPM merges", "pass  # PPM merges",
           ["tests/test_analytic.py", "-k", "ppm"]),
    # --- MIS ---------------------------------------------------------------------------------
    Mutant("light-rr-reverse", "MIS: roulette dropped from a reverse pdf", "vmlab/engine/vertex.py",
           "    pdf *= cont\n    pdf_rev *= cont\n",
           "    pdf *= cont\n    pdf_rev *= 1.0 if from_light else cont\n",
           ["-m", "mis"]),
    Mutant("camera-rr-reverse", "MIS: roulette dropped from a reverse pdf",
           "vmlab/engine/vertex.py",
           "    pdf *= cont\n    pdf_rev *= cont\n",
           "    pdf *= cont\n    pdf_rev *= 1.0 if not from_light else cont\n",
           ["-m", "mis"]),
    # the same two bugs against the estimators: weights that no longer sum to one bias the
    # white furnace (roulette 0.5 at every vertex)
    Mutant("light-rr-reverse-furnace", "MIS: roulette dropped from a reverse pdf",
           "vmlab/engine/vertex.py",
           "    pdf *= cont\n    pdf_rev *= cont\n",
           "    pdf *= cont\n    pdf_rev *= 1.0 if from_light else cont\n",
           ["tests/test_analytic.py", "-k", "white_furnace and (bpt or vcm)"]),
    Mutant("camera-rr-reverse-furnace", "MIS: roulette dropped from a reverse pdf",
           "vmlab/engine/vertex.py",
           "    pdf *= cont\n    pdf_rev *= cont\n",
           "    pdf *= cont\n    pdf_rev *= 1.0 if not from_light else cont\n",
           ["tests/test_analytic.py", "-k", "white_furnace and (bpt or vcm)"]),
    Mutant("connect-weight", "MIS: weight", "vmlab/engine/mis.py",
           "return 1.0 / (w_light + 1.0 + w_camera)\n\n\n@nb.njit(cache=True, inline=\"always\")\n"
           "def w_light_trace",
           "return 1.0 / (w_light + 1.0)\n\n\n@nb.njit(cache=True, inline=\"always\")\n"
           "def w_light_trace",
           ["tests/test_agreement.py", "-k", "diffuse_box"]),
    # emitters everywhere: s = 0 weighs much
    Mutant("nee-weight-s0", "MIS: weight", "vmlab/engine/mis.py",
           "w_light = mis(bsdf_fwd_w / pick_direct_w, params.beta) * params.en_s0",
           "w_light = mis(bsdf_fwd_w / pick_direct_w, params.beta) * 0.0",
           ["tests/test_analytic.py", "-k", "white_furnace"]),
    # 320 emitting triangles: pick = 1/320
    Mutant("emission-pick", "MIS: light selection", "vmlab/engine/camerapass.py",
           "w = w_emission(vcm, vc, pdf_a * pick, pdf_e * pick, params)",
           "w = w_emission(vcm, vc, pdf_a, pdf_e * pick, params)",
           ["tests/test_analytic.py", "-k", "white_furnace"]),
    # roulette 0.5 and a large radius
    Mutant("merge-rr-reverse", "MIS: merging roulette", "vmlab/engine/camerapass.py",
           "pdf_r *= rec[R_CONT]\n", "pass\n",
           ["tests/test_analytic.py", "-k", "white_furnace and vcm"]),
    # correlation-aware MIS (engine/mis_full.py): the factor c_j of a merge
    Mutant("correl-union", "MIS: correlation factor", "vmlab/engine/mis_full.py",
           "return max(cam / (cam + light - cam * light), 1.0 / n_light)",
           "return max(cam / (cam + light), 1.0 / n_light)",
           ["tests/test_mis_correlation.py", "-k", "by_hand"]),
    Mutant("correl-floor", "MIS: correlation factor", "vmlab/engine/mis_full.py",
           "return max(cam / (cam + light - cam * light), 1.0 / n_light)",
           "return cam / (cam + light - cam * light)",
           ["tests/test_mis_correlation.py", "-k", "by_hand or between"]),
    # the non-recursive MIS in the renderer (Params.mis_mode): what the sub-paths record
    Mutant("full-delta-light-rev", "MIS: full density lists", "vmlab/engine/mis_full.py",
           "h.g[i, 1] = 0.0 if lights.is_delta_light(scene.lights, l) else g", "h.g[i, 1] = g",
           ["tests/test_mis_full_render.py", "-k", "reproduce"]),
    Mutant("full-merge-area", "MIS: full density lists", "vmlab/engine/mis_full.py",
           "ms.pc[p, a - 1] = camera_fwd_w * lh.g[lp, a]", "ms.pc[p, a - 1] = camera_fwd_w",
           ["tests/test_mis_full_render.py", "-k", "reproduce"]),
    # --- camera ------------------------------------------------------------------------------
    Mutant("fov-full-angle", "camera: projection", "vmlab/kernels/camera.py",
           "math.tan(math.radians(camera[\"fov\"]) / 2.0)",
           "math.tan(math.radians(camera[\"fov\"]))",
           ["tests/test_camera_film.py"]),
    Mutant("camera-pdf", "camera: pdf", "vmlab/kernels/camera.py",
           "return r * r / c\n", "return r * r\n",
           ["tests/test_camera_film.py"]),
    Mutant("lt-image-to-surface", "camera: light tracing", "vmlab/engine/lightpass.py",
           "image_to_surface = r_img * r_img / cos_cam * cos_to_cam_g / dist2",
           "image_to_surface = r_img * r_img * cos_to_cam_g / dist2",
           ["tests/test_analytic.py", "-k", "lt"]),  # a 60 deg field of view: cos_cam matters
    # --- film --------------------------------------------------------------------------------
    Mutant("film-mean", "film: accumulation", "vmlab/film.py",
           "        n = max(self.iterations, 1)\n        return (self.sum / n)",
           "        n = max(self.iterations, 1)\n        return (self.sum / (n + 1))",
           ["tests/test_camera_film.py"]),
    Mutant("film-merge-iterations", "film: accumulation", "vmlab/film.py",
           "self.iterations += other.iterations\n",
           "self.iterations = max(self.iterations, other.iterations)\n",
           ["tests/test_camera_film.py"]),
    Mutant("srgb-slope", "film: sRGB", "vmlab/film.py",
           "np.where(x <= 0.0031308, 12.92 * x,", "np.where(x <= 0.0031308, 12.5 * x,",
           ["tests/test_camera_film.py"]),
    # --- experiment fits ---------------------------------------------------------------------
    Mutant("fit-slope-sign", "fits: log-log slope", "vmlab/exp/fit.py",
           "s, c = np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)",
           "c, s = np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)",
           ["tests/test_exp_fit.py"]),
    Mutant("fit-bias2", "fits: bias^2", "vmlab/exp/fit.py",
           "return mean_sq - self.variance(W) / R\n", "return mean_sq\n",
           ["tests/test_exp_fit.py"]),
    Mutant("theory-kz", "fits: theory slope", "vmlab/exp/fit.py",
           "kz = dict(theory_variance_slope=-a, theory_bias2_slope=-2 * (1 - a))",
           "kz = dict(theory_variance_slope=-a, theory_bias2_slope=-(1 - a))",
           ["tests/test_exp_fit.py"]),
    # --- variance anatomy ----------------------------------------------------------------------
    Mutant("variance-ddof", "film: technique variance", "vmlab/film.py",
           "return np.maximum((s2 - s * s / n) / (n - 1), 0.0)",
           "return np.maximum((s2 - s * s / n) / n, 0.0)",
           ["tests/test_variance_layers.py"]),
    Mutant("variance-unweighted", "film: technique variance", "vmlab/film.py",
           "self.layers2 += layers[:, 0] * layers[:, 0]",
           "self.layers2 += layers[:, 1] * layers[:, 1]",
           ["tests/test_variance_layers.py"]),
    # --- textures and shading normals (docs/scene-format.md) ---------------------------------
    Mutant("shading-adjoint", "engine: shading-normal adjoint", "vmlab/engine/vertex.py",
           "return abs(sx * wfx + sy * wfy + sz * wfz) * abs(cgg) / den, abs(cgg)",
           "return 1.0, abs(cgg)",
           ["tests/test_shading_normals.py", "-k", "light_tracing"]),
    Mutant("texture-v-flip", "textures: image orientation", "vmlab/kernels/texture.py",
           "u, v = h[H_SU] * u + h[H_OU], h[H_SV] * v + h[H_OV]",
           "u, v = h[H_SU] * u + h[H_OU], 1.0 - (h[H_SV] * v + h[H_OV])",
           ["tests/test_texture.py"]),
    Mutant("efficiency-time", "experiments: efficiency", "vmlab/exp/metrics.py",
           "return 1.0 / (mse * seconds)", "return 1.0 / mse",
           ["tests/test_exp_run.py", "-k", "efficiency"]),
    # --- per-pixel merge factors: SPPM radii, variance-aware MIS ----------------------------------
    Mutant("affine-vm-d", "mis: per-pixel merge factors", "vmlab/engine/mis.py",
           "return g * (vc_b * r + 1.0), g * (vm_d * r + vcm_masked)",
           "return g * (vc_b * r + 1.0), g * vm_d * r",
           ["tests/test_pixel_mis.py", "-k", "oracle"]),
    Mutant("lt-factor-splat", "mis: variance-aware light tracing", "vmlab/engine/mis.py",
           "return 1.0 / (1.0 + w_light / lt_p)", "return 1.0 / (1.0 + w_light)",
           ["tests/test_pixel_mis.py", "-k", "oracle"]),
    Mutant("merge-pixel-radius", "merging: per-pixel radius", "vmlab/engine/camerapass.py",
           "r2 = if_present(pixel_mis, _radius2_at, (pixel_mis, p), params.radius * params.radius)",
           "r2 = grid.radius2",
           ["tests/test_merge_factors.py", "-k", "sphere or alpha_one"]),
    Mutant("sppm-radii-all-vertices", "sppm radii: photon statistics", "vmlab/engine/camerapass.py",
           "    if visible:\n        if_present(pixel_mis, _count_found",
           "    if True:\n        if_present(pixel_mis, _count_found",
           ["tests/test_merge_factors.py", "-k", "photon_statistics"]),
    Mutant("variance-factor-inverse", "variance-aware: factor", "vmlab/engine/variance.py",
           "c[k, ok] = np.clip(m[ok] / v[ok], 1.0, cap)",
           "c[k, ok] = np.clip(v[ok] / m[ok], 1.0, cap)",
           ["tests/test_merge_factors.py", "-k", "pure_and_clamped"]),
    # --- Mitsuba import: spectra as Mitsuba 3's RGB variants read them ------------------------
    Mutant("spectrum-mean", "import: spectrum conversion skipped (grey mean)",
           "vmlab/scene/mitsuba_document.py",
           "rgb, clamped = spectra.sampled_rgb(wl, vals, emitter, unbounded)",
           "rgb, clamped = sum(vals) / len(vals), False",
           ["tests/test_mitsuba_spectra.py"]),
    Mutant("spectrum-emitter-as-reflectance", "import: reflectance conversion on emitters",
           "vmlab/scene/mitsuba_translate.py",
           "v = self.doc.spectrum(c, emitter, unbounded)",
           "v = self.doc.spectrum(c, False, unbounded)",
           ["tests/test_mitsuba_spectra.py"]),
    # --- camera, film and extensions ------------------------------------------------------------
    Mutant("lens-centre", "camera: light tracing through a lens", "vmlab/engine/lightpass.py",
           "    if camera[C_LENS] > 0.0:\n        dim = vertex_dim(paths.plen[i], V_LENS)",
           "    if camera[C_LENS] < 0.0:\n        dim = vertex_dim(paths.plen[i], V_LENS)",
           ["tests/test_thinlens.py", "-k", "light_tracing"]),
    Mutant("filter-camera-box", "film: camera samples not filtered", "vmlab/engine/camerapass.py",
           "        parallel_for(splat_camera, n, into, film, rfilter, cam, prm)",
           "        into.sum[:] += film.sum\n        into.layers[:] += film.layers",
           ["tests/test_filters.py"]),
    Mutant("kernel-integral", "extensions: merge kernel normalisation",
           "vmlab/extend/kernels.py",
           '"epanechnikov": (epanechnikov, 0.5)', '"epanechnikov": (epanechnikov, 0.6)',
           ["tests/test_extend_kernels.py"]),
    Mutant("shadow-transmittance", "media: a shadow ray's transmittance dropped",
           "vmlab/engine/volpath.py",
           "            t0, t1, t2 = t0 * a, t1 * b, t2 * c\n",
           "            t0, t1, t2 = t0, t1, t2\n",
           ["tests/test_volpath.py"]),
    Mutant("flight-coefficient", "media: distances sampled with the wrong coefficient",
           "vmlab/kernels/media.py",
           "    return -math.log1p(-u) / sigma\n", "    return -math.log1p(-u) / (0.9 * sigma)\n",
           ["tests/test_volpath.py", "tests/test_media.py"]),
]
# fmt: on

GUARD = '''"""pytest plugin of tools/mutants.py: abort unless vmlab comes from the mutant's copy."""
import os

import pytest


def pytest_configure(config):
    import vmlab

    root = os.path.realpath(os.environ["VMLAB_MUTANT_ROOT"])
    if not os.path.realpath(vmlab.__file__).startswith(root + os.sep):
        pytest.exit(f"mutant guard: vmlab imported from {vmlab.__file__}, not from {root}", \
returncode=7)
'''


def copy_repo(dst):
    if os.path.exists(dst):
        shutil.rmtree(dst)
    shutil.copytree(
        ROOT,
        dst,
        symlinks=True,
        ignore=shutil.ignore_patterns(
            ".git", ".venv", "__pycache__", ".pytest_cache", "runs", "*.egg-info", ".hypothesis"
        ),
    )
    with open(os.path.join(dst, "_mutant_guard.py"), "w") as f:
        f.write(GUARD)


def apply(copy, m):
    path = os.path.join(copy, m.file)
    with open(path) as f:
        text = f.read()
    n = text.count(m.old)
    if n != 1:
        raise SystemExit(
            f"vmlab: error: mutant {m.id}: its snippet occurs {n} times in {m.file} "
            "(must be once); re-point it in tools/mutants.py"
        )
    with open(path, "w") as f:
        f.write(text.replace(m.old, m.new))


def run_tests(copy, tests, cache, timeout):
    env = dict(
        os.environ,
        PYTHONPATH=copy + os.pathsep + os.environ.get("PYTHONPATH", ""),
        VMLAB_CACHE_DIR=cache,
        VMLAB_MUTANT_ROOT=copy,
        PYTHONDONTWRITEBYTECODE="1",
    )
    # the full tier (every test the default run and CI run); a mutant's own -m comes later and wins
    pytest_args = ["-x", "-q", "-rf", "-p", "no:cacheprovider", "-p", "_mutant_guard"]
    cmd = [sys.executable, "-m", "pytest", *pytest_args, "-m", "not slow and not thorough", *tests]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", "", time.perf_counter() - t0
    out = r.stdout + r.stderr
    failed = re.findall(r"^FAILED (\S+)", out, re.M)
    status = {0: "survived", 1: "killed"}.get(r.returncode, f"error (pytest exit {r.returncode})")
    if r.returncode not in (0, 1):
        sys.stderr.write(out[-3000:])
    return status, (failed[0] if failed else ""), time.perf_counter() - t0


def table(rows):
    lines = [
        "| mutant | class | file | result | killed by | time (s) |",
        "|---|---|---|---|---|---|",
    ]
    for m, status, killer, dt in rows:
        lines.append(
            f"| {m.id} | {m.cls} | {m.file} | {status} | "
            f"{killer.replace('|', '/') or '-'} | {dt:.0f} |"
        )
    killed = sum(1 for r in rows if r[1] == "killed")
    lines.append("")
    lines.append(f"{killed} of {len(rows)} mutants killed.")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", help="comma-separated mutant ids (default: all)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--out", help="also write the markdown table to this file")
    ap.add_argument(
        "--timeout", type=float, default=900.0, help="seconds per mutant's test run (default 900)"
    )
    ap.add_argument(
        "--baseline",
        action="store_true",
        help="first run every distinct selection on the unmutated copy: it must pass",
    )
    ap.add_argument(
        "--workdir",
        default=os.path.join(tempfile.gettempdir(), f"vmlab-mutants-{os.getuid()}"),
        help="fixed scratch folder for the copy and its numba cache",
    )
    args = ap.parse_args(argv)
    mutants = MUTANTS
    if args.only:
        want = args.only.split(",")
        unknown = sorted(set(want) - {m.id for m in MUTANTS})
        if unknown:
            raise SystemExit(
                f"vmlab: error: --only: unknown mutant(s) {', '.join(unknown)}; "
                f"allowed: {', '.join(m.id for m in MUTANTS)}"
            )
        mutants = [m for m in MUTANTS if m.id in want]
    if args.list:
        for m in mutants:
            print(f"{m.id:24s} {m.cls:45s} {m.file:32s} {' '.join(m.tests)}")
        return 0
    ids = [m.id for m in MUTANTS]
    assert len(ids) == len(set(ids)), "duplicate mutant ids"
    copy, cache = os.path.join(args.workdir, "repo"), os.path.join(args.workdir, "cache")
    os.makedirs(args.workdir, exist_ok=True)
    for m in mutants:  # every snippet must match before anything runs
        with open(os.path.join(ROOT, m.file)) as f:
            n = f.read().count(m.old)
        if n != 1:
            raise SystemExit(
                f"vmlab: error: mutant {m.id}: its snippet occurs {n} times in {m.file} "
                "(must be once)"
            )
    if args.baseline:
        copy_repo(copy)
        for tests in sorted({tuple(m.tests) for m in mutants}):
            status, killer, dt = run_tests(copy, list(tests), cache, args.timeout)
            result = "passes" if status == "survived" else status
            print(f"baseline {' '.join(tests)}: {result} ({dt:.0f} s)", flush=True)
            if status != "survived":
                raise SystemExit(
                    f"vmlab: error: the unmutated code fails {' '.join(tests)} ({killer}); "
                    "fix that first"
                )
    rows = []
    for m in mutants:
        copy_repo(copy)
        apply(copy, m)
        status, killer, dt = run_tests(copy, m.tests, cache, args.timeout)
        rows.append((m, status, killer, dt))
        print(f"{m.id}: {status} {killer} ({dt:.0f} s)", flush=True)
    text = table(rows)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0 if all(r[1] == "killed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
