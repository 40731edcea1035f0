"""Chi-square goodness-of-fit tests for sampling routines, after Mitsuba 3's `mitsuba.python.chi2`.

A sampler draws N samples; they are binned over a 2-D parameterisation of the domain
(for directions: (cos theta, phi) about a chosen axis, whose cells all have the same solid
angle). The pdf that the sampler claims is integrated over every cell (Gauss-Legendre
nodes per cell; cells where the pdf switches between zero and non-zero, and their
neighbours, are re-integrated on a fine midpoint grid), giving expected counts. Samples
that fell outside the histogram (the sampler failed, or landed outside the domain) go to
one extra "rest" cell whose expected count is N (1 - integral of the pdf over the domain),
so a pdf that is off by a constant factor is caught too. Cells with an expected count
below 5 are pooled (in increasing order of expectation) until the pool reaches 5; the
statistic sum (O - E)^2 / E has (cells - 1) degrees of freedom. Any sample in a cell whose
expected count is exactly zero fails the test outright.

A file that runs k tests compares each p-value against the Sidak-corrected level
1 - (1 - alpha)^(1/k), so that the whole file fails by chance with probability alpha.

On failure `Chi2Result.assert_passed` writes the observed and expected histograms
(.npz and, if matplotlib is available, .png) to $VMLAB_CHI2_DIR or a temporary folder and
names the files in the assertion message.
"""
import math
import os
import re
import tempfile
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

MIN_EXPECTED = 5.0  # pool cells whose expected count is below this (Mitsuba, Cochran's rule)


def sidak(alpha, n_tests):
    """Per-test significance level so that n_tests independent tests fail together with probability alpha."""
    return 1.0 - (1.0 - alpha) ** (1.0 / n_tests)


def frame_from_axis(axis):
    """Rows (s, t, n) of a right-handed orthonormal frame with n along axis (independent of the kernels)."""
    n = np.asarray(axis, np.float64)
    n = n / np.linalg.norm(n)
    helper = np.eye(3)[np.argmin(np.abs(n))]
    s = np.cross(helper, n)
    s /= np.linalg.norm(s)
    t = np.cross(n, s)
    return np.array([s, t, n])


# ---------------------------------------------------------------------------------------------
# Domains: a rectangle of parameters (u, v) and the map to the sampled space, with its Jacobian.


class SphericalDomain:
    """Unit directions, parameterised by (z = cos theta, phi) in the frame `frame` (rows s, t, n).

    dA = dz dphi, so cells of a regular (z, phi) grid have equal solid angle. `z_range`
    restricts the domain to a cap (or band) about n; directions outside count as "rest".
    Points are (k, 3) arrays of world-space directions."""

    periodic_v = True

    def __init__(self, frame=None, z_range=(-1.0, 1.0)):
        self.frame = np.eye(3) if frame is None else np.asarray(frame, np.float64)
        self.bounds = ((float(z_range[0]), float(z_range[1])), (0.0, 2.0 * math.pi))

    def to_params(self, points):
        local = np.asarray(points, np.float64) @ self.frame.T
        norm = np.linalg.norm(local, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = local[:, 2] / norm
        phi = np.mod(np.arctan2(local[:, 1], local[:, 0]), 2.0 * math.pi)
        return z, phi

    def from_params(self, z, phi):
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        local = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        return local @ self.frame, np.ones_like(z)


class PlanarDomain:
    """A rectangle of the plane, points (k, 2); the identity map."""

    periodic_v = False

    def __init__(self, bounds=((0.0, 1.0), (0.0, 1.0))):
        self.bounds = tuple(tuple(float(x) for x in b) for b in bounds)

    def to_params(self, points):
        points = np.asarray(points, np.float64)
        return points[:, 0], points[:, 1]

    def from_params(self, u, v):
        return np.stack([u, v], axis=1), np.ones_like(u)


class DiscDomain:
    """The disc of radius `radius` about the origin, points (k, 2), parameterised by
    (r^2 / radius^2, phi): dA = radius^2 / 2 d(r^2/radius^2) dphi, equal-area cells."""

    periodic_v = True

    def __init__(self, radius=1.0):
        self.radius = float(radius)
        self.bounds = ((0.0, 1.0), (0.0, 2.0 * math.pi))

    def to_params(self, points):
        points = np.asarray(points, np.float64)
        s = (points[:, 0] ** 2 + points[:, 1] ** 2) / self.radius ** 2
        return s, np.mod(np.arctan2(points[:, 1], points[:, 0]), 2.0 * math.pi)

    def from_params(self, s, phi):
        r = self.radius * np.sqrt(s)
        return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1), np.full_like(s, 0.5 * self.radius ** 2)


# ---------------------------------------------------------------------------------------------
# Histogram and pdf integration


def histogram(points, domain, res, n_total=None):
    """(counts (nu, nv), number of samples outside the histogram) for points in domain space.

    n_total is the number of sampling attempts (default: len(points)); attempts that
    produced no point count as outside."""
    nu, nv = res
    (u0, u1), (v0, v1) = domain.bounds
    if len(points):
        u, v = domain.to_params(points)
    else:
        u = v = np.zeros(0)
    ok = np.isfinite(u) & np.isfinite(v) & (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)
    iu = np.minimum(((u[ok] - u0) / (u1 - u0) * nu).astype(np.int64), nu - 1)
    iv = np.minimum(((v[ok] - v0) / (v1 - v0) * nv).astype(np.int64), nv - 1)
    counts = np.bincount(iu * nv + iv, minlength=nu * nv).reshape(nu, nv).astype(np.float64)
    n_total = len(points) if n_total is None else n_total
    return counts, float(n_total - ok.sum())


def _cell_integrals(pdf, domain, u_lo, v_lo, du, dv, xs, ws):
    """Integral of pdf over the cells with lower corners (u_lo, v_lo), nodes xs/weights ws on [0, 1]."""
    xu, xv = np.meshgrid(xs, xs, indexing="ij")
    wuv = np.outer(ws, ws).ravel()
    u = (u_lo[:, None] + xu.ravel()[None, :] * du).ravel()
    v = (v_lo[:, None] + xv.ravel()[None, :] * dv).ravel()
    pts, jac = domain.from_params(u, v)
    vals = np.asarray(pdf(pts), np.float64).reshape(len(u_lo), -1)
    jac = jac.reshape(len(u_lo), -1)
    if np.any(~np.isfinite(vals)) or np.any(vals < 0):
        raise ValueError("pdf returned a negative or non-finite value")
    return (vals * jac * wuv[None, :]).sum(axis=1) * du * dv, vals


def integrate_pdf(pdf, domain, res, order=4, refine=24):
    """Integral of pdf (a vectorised function of domain points) over every histogram cell.

    Gauss-Legendre of the given order per cell; cells where the pdf is zero at some nodes
    and not at others, or whose zero/non-zero status differs from a neighbour's, are
    re-integrated with a (refine x refine+1) midpoint grid (the two counts differ so that no
    node lies on a cell diagonal, where triangle domains are cut)."""
    nu, nv = res
    (u0, u1), (v0, v1) = domain.bounds
    du, dv = (u1 - u0) / nu, (v1 - v0) / nv
    iu, iv = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    u_lo, v_lo = (u0 + iu * du).ravel(), (v0 + iv * dv).ravel()
    x, w = np.polynomial.legendre.leggauss(order)
    integral, vals = _cell_integrals(pdf, domain, u_lo, v_lo, du, dv, 0.5 * (x + 1.0), 0.5 * w)
    integral = integral.reshape(nu, nv)
    nonzero = vals > 0
    status = (nonzero.any(axis=1).astype(np.int8) + nonzero.all(axis=1)).reshape(nu, nv)  # 0 zero, 1 mixed, 2 full
    todo = status == 1
    for axis, periodic in ((0, False), (1, domain.periodic_v)):
        for shift in (1, -1):
            rolled = np.roll(status, shift, axis=axis)
            diff = rolled != status
            if not periodic:  # np.roll wraps: ignore the wrapped row
                idx = [slice(None)] * 2
                idx[axis] = 0 if shift == 1 else -1
                diff[tuple(idx)] = False
            todo |= diff
    if refine and todo.any():
        sel = todo.ravel()
        xs_u = (np.arange(refine) + 0.5) / refine
        xs_v = (np.arange(refine + 1) + 0.5) / (refine + 1)
        uu, vv = np.meshgrid(xs_u, xs_v, indexing="ij")
        m = uu.size
        lo_u, lo_v = u_lo[sel], v_lo[sel]
        fine = np.empty(len(lo_u))
        chunk = max(1, 400000 // m)
        for a in range(0, len(lo_u), chunk):
            cu = (lo_u[a:a + chunk, None] + uu.ravel()[None, :] * du).ravel()
            cv = (lo_v[a:a + chunk, None] + vv.ravel()[None, :] * dv).ravel()
            pts, jac = domain.from_params(cu, cv)
            vals = np.asarray(pdf(pts), np.float64) * jac
            fine[a:a + chunk] = vals.reshape(-1, m).mean(axis=1) * du * dv
        integral.ravel()[sel] = fine
    return integral


# ---------------------------------------------------------------------------------------------
# The statistic


def pooled_chi2(observed, expected, min_expected=MIN_EXPECTED):
    """(statistic, degrees of freedom, reason) with low-expectation cells pooled (Mitsuba's chi2).

    reason is a string when the test fails outright (samples where the pdf is zero), else None."""
    obs = np.asarray(observed, np.float64).ravel()
    exp = np.asarray(expected, np.float64).ravel()
    bad = (exp <= 0.0) & (obs > 0)
    if bad.any():
        return math.inf, 0, (f"{int(obs[bad].sum())} samples in {int(bad.sum())} cells where the "
                             "pdf integrates to zero")
    order = np.argsort(exp, kind="stable")
    obs, exp = obs[order], exp[order]
    keep = exp > 0
    obs, exp = obs[keep], exp[keep]
    stat, cells = 0.0, 0
    pool_o = pool_e = 0.0
    for o, e in zip(obs, exp):
        if e < min_expected or pool_e > 0.0:
            pool_o += o
            pool_e += e
            if pool_e >= min_expected:
                stat += (pool_o - pool_e) ** 2 / pool_e
                cells += 1
                pool_o = pool_e = 0.0
            continue
        stat += (o - e) ** 2 / e
        cells += 1
    if pool_e > 0.0:  # left-over pool (all cells small): count it as a cell of its own
        stat += (pool_o - pool_e) ** 2 / pool_e
        cells += 1
    if cells < 2:
        return 0.0, 0, None
    return stat, cells - 1, None


@dataclass
class Chi2Result:
    name: str
    statistic: float
    dof: int
    p_value: float
    threshold: float
    n_samples: int
    observed: np.ndarray
    expected: np.ndarray
    rest_observed: float = 0.0
    rest_expected: float = 0.0
    integral: float = float("nan")
    reason: str = None
    notes: list = field(default_factory=list)

    @property
    def passed(self):
        return self.reason is None and self.p_value >= self.threshold

    def summary(self):
        s = (f"{self.name}: chi2 = {self.statistic:.1f}, dof = {self.dof}, p = {self.p_value:.3g} "
             f"(threshold {self.threshold:.3g}); N = {self.n_samples}, rest observed {self.rest_observed:.0f} "
             f"vs expected {self.rest_expected:.1f}, pdf integral over domain {self.integral:.6f}")
        if self.reason:
            s += f"; FAILED: {self.reason}"
        return s

    def dump(self, folder=None):
        folder = folder or os.environ.get("VMLAB_CHI2_DIR") or os.path.join(tempfile.gettempdir(), "vmlab-chi2")
        os.makedirs(folder, exist_ok=True)
        stem = os.path.join(folder, re.sub(r"[^A-Za-z0-9_.-]+", "_", self.name))
        np.savez(stem + ".npz", observed=self.observed, expected=self.expected,
                 rest=np.array([self.rest_observed, self.rest_expected]))
        paths = [stem + ".npz"]
        try:
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            obs, exp = np.atleast_2d(self.observed), np.atleast_2d(self.expected)
            with np.errstate(invalid="ignore", divide="ignore"):
                resid = np.where(exp > 0, (obs - exp) / np.sqrt(exp), np.where(obs > 0, np.inf, 0.0))
            fig, ax = plt.subplots(1, 3, figsize=(15, 4))
            vmax = max(obs.max(), exp.max())
            for a, img, title in ((ax[0], obs, "observed"), (ax[1], exp, "expected")):
                im = a.imshow(img, aspect="auto", vmin=0, vmax=vmax)
                a.set_title(title)
                fig.colorbar(im, ax=a)
            im = ax[2].imshow(np.clip(resid, -5, 5), aspect="auto", cmap="RdBu_r", vmin=-5, vmax=5)
            ax[2].set_title("(O - E) / sqrt(E)")
            fig.colorbar(im, ax=ax[2])
            fig.suptitle(self.summary(), fontsize=7)
            fig.savefig(stem + ".png", dpi=80)
            plt.close(fig)
            paths.append(stem + ".png")
        except Exception:  # plotting is a convenience only
            pass
        return paths

    def assert_passed(self):
        if not self.passed:
            paths = self.dump()
            raise AssertionError(self.summary() + "\nhistograms written to " + ", ".join(paths))

    def assert_rejected(self):
        """For tests of the test: a wrong pdf must be rejected."""
        if self.passed:
            raise AssertionError("chi-square test has no power: a wrong pdf passed. " + self.summary())


def _finish(name, observed, expected, rest_o, rest_e, n, threshold, integral, min_expected):
    obs = np.concatenate([np.ravel(observed), [rest_o]])
    exp = np.concatenate([np.ravel(expected), [rest_e]])
    stat, dof, reason = pooled_chi2(obs, exp, min_expected)
    if reason is None and integral > 1.0 + 1e-3:
        reason = f"the pdf integrates to {integral:.6f} > 1 over the domain"
    p = 0.0 if reason else (float(stats.chi2.sf(stat, dof)) if dof > 0 else 1.0)
    return Chi2Result(name, stat, dof, p, threshold, n, np.asarray(observed), np.asarray(expected),
                      rest_o, rest_e, integral, reason)


def chi2_test(points, pdf, domain, threshold, n_total=None, res=(32, 64), name="chi2", order=4, refine=24,
              min_expected=MIN_EXPECTED):
    """Chi-square test that `points` (domain space; n_total attempts, failures omitted) follow `pdf`.

    pdf: vectorised function of an array of domain points -> density w.r.t. the domain's
    measure (solid angle for SphericalDomain, area otherwise). It may integrate to less
    than one (a sampler that sometimes fails); the deficit is the expected rest count."""
    n = len(points) if n_total is None else int(n_total)
    observed, rest_o = histogram(points, domain, res, n)
    cell = integrate_pdf(pdf, domain, res, order=order, refine=refine)
    integral = float(cell.sum())
    expected = cell * n
    rest_e = max(0.0, n * (1.0 - integral))
    return _finish(name, observed, expected, rest_o, rest_e, n, threshold, integral, min_expected)


def chi2_discrete(counts, probabilities, threshold, name="chi2-discrete", min_expected=MIN_EXPECTED):
    """Chi-square test of event counts against their probabilities (which should sum to one)."""
    counts = np.asarray(counts, np.float64)
    probs = np.asarray(probabilities, np.float64)
    n = int(counts.sum())
    total = float(probs.sum())
    return _finish(name, counts, probs * n, 0.0, max(0.0, n * (1.0 - total)), n, threshold, total, min_expected)
