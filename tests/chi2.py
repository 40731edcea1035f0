"""Chi-square goodness-of-fit tests for sampling routines, after Mitsuba 3's `mitsuba.python.chi2`.

A sampler draws N samples; they are binned over a 2-D parameterisation of the domain whose
cells all have the same measure (for directions: (cos theta, phi) about a chosen axis, or a
patch of it; for discs: (r^2, phi); for triangles: a square chart with constant Jacobian).
The pdf that the sampler claims is integrated over every cell (composite Simpson, refined
adaptively where the pdf's support ends inside a cell or where a sharp lobe is poorly
resolved; see `integrate_pdf`), giving expected counts. Samples that fell outside the
histogram (the sampler failed, or landed outside the domain) go to one extra "rest" cell
whose expected count is N (1 - integral of the pdf over the domain), so a pdf that is off
by a constant factor is caught too. Cells with an expected count below 5 are pooled (in
increasing order of expectation) until the pool reaches 5; the statistic
sum (O - E)^2 / E has (cells - 1) degrees of freedom. Any sample in a histogram cell whose
expected count is exactly zero fails the test outright, and so does a pdf that integrates
to more than 1 + 1e-3.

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
from dataclasses import dataclass

import numpy as np
from scipy import stats

MIN_EXPECTED = 5.0  # pool cells whose expected count is below this (Mitsuba, Cochran's rule)


def sidak(alpha, n_tests):
    """Per-test significance level so that n_tests independent tests fail together with probability
    alpha."""
    return 1.0 - (1.0 - alpha) ** (1.0 / n_tests)


def frame_from_axis(axis):
    """Rows (s, t, n) of a right-handed orthonormal frame with n along axis (independent of the
    kernels)."""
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

    dA = dz dphi, so cells of a regular (z, phi) grid have equal solid angle. `z_range` and
    `phi_range` restrict the domain to a band or a patch; directions outside count as
    "rest". Points are (k, 3) arrays of world-space directions."""

    def __init__(self, frame=None, z_range=(-1.0, 1.0), phi_range=(0.0, 2.0 * math.pi)):
        self.frame = np.eye(3) if frame is None else np.asarray(frame, np.float64)
        self.bounds = (
            (float(z_range[0]), float(z_range[1])),
            (float(phi_range[0]), float(phi_range[1])),
        )
        self.periodic_v = phi_range[0] <= 0.0 and phi_range[1] >= 2.0 * math.pi

    @classmethod
    def enclosing(cls, directions, margin=0.05):
        """A (z, phi) patch around a small set of directions (e.g. the outline of a light seen
        from a receiver), in a frame whose pole is perpendicular to their mean and whose
        phi = pi points along it, so the patch sits on the equator where cells are nearly square."""
        d = np.asarray(directions, np.float64)
        m = d.mean(axis=0)
        m /= np.linalg.norm(m)
        pole = frame_from_axis(m)[0]
        x = -m
        frame = np.array([x, np.cross(pole, x), pole])
        dom = cls(frame)
        z, phi = dom.to_params(d)
        (z0, z1), (p0, p1) = (z.min(), z.max()), (phi.min(), phi.max())
        dz, dp = margin * (z1 - z0), margin * (p1 - p0)
        return cls(frame, (max(-1.0, z0 - dz), min(1.0, z1 + dz)), (p0 - dp, p1 + dp))

    def to_params(self, points):
        p = np.asarray(points, np.float64)
        F = self.frame
        x, y, z = (p[:, 0] * F[k, 0] + p[:, 1] * F[k, 1] + p[:, 2] * F[k, 2] for k in range(3))
        with np.errstate(invalid="ignore", divide="ignore"):
            z = z / np.sqrt(x * x + y * y + z * z)
        return z, np.mod(np.arctan2(y, x), 2.0 * math.pi)

    def from_params(self, z, phi):
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        x, y = r * np.cos(phi), r * np.sin(phi)
        F = self.frame
        out = np.empty((len(z), 3))
        for k in range(3):
            out[:, k] = x * F[0, k] + y * F[1, k] + z * F[2, k]
        return out, np.ones_like(z)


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


class TriangleDomain:
    """Barycentrics (b1, b2), b1, b2 >= 0, b1 + b2 <= 1 (points (k, 2)), charted by the square
    (s, t) = ((1 - b1)^2, b2 / (1 - b1)): b = (1 - sqrt(s), t sqrt(s)) has the constant
    Jacobian 1/2, so cells are equal-area and the triangle's edges are cell boundaries (no
    pdf discontinuity inside the domain for a pdf supported on the whole triangle)."""

    periodic_v = False
    bounds = ((0.0, 1.0), (0.0, 1.0))

    def to_params(self, points):
        b = np.asarray(points, np.float64)
        r = 1.0 - b[:, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(r > 0, b[:, 1] / np.where(r > 0, r, 1.0), 0.0)
        # points outside the triangle map outside the square (or to NaN): they count as rest
        t = np.where((b[:, 0] < 0) | (b[:, 1] < 0), -1.0, t)
        return r * r * np.sign(r), t

    def from_params(self, s, t):
        r = np.sqrt(s)
        return np.stack([1.0 - r, t * r], axis=1), np.full_like(s, 0.5)


class DiscDomain:
    """The disc of radius `radius` about the origin, points (k, 2), parameterised by
    (r^2 / radius^2, phi): dA = radius^2 / 2 d(r^2/radius^2) dphi, equal-area cells."""

    periodic_v = True

    def __init__(self, radius=1.0):
        self.radius = float(radius)
        self.bounds = ((0.0, 1.0), (0.0, 2.0 * math.pi))

    def to_params(self, points):
        points = np.asarray(points, np.float64)
        s = (points[:, 0] ** 2 + points[:, 1] ** 2) / self.radius**2
        return s, np.mod(np.arctan2(points[:, 1], points[:, 0]), 2.0 * math.pi)

    def from_params(self, s, phi):
        r = self.radius * np.sqrt(s)
        return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1), np.full_like(
            s, 0.5 * self.radius**2
        )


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


def _simpson_weights(m):
    w = np.ones(m + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return w / (3.0 * m)


def _box_integrals(pdf, domain, u_lo, v_lo, du, dv, m):
    """Composite-Simpson integrals (m intervals a side, m even) of pdf over boxes with lower
    corners (u_lo, v_lo); the same with m / 2 intervals on every other node (for an error
    estimate; None when m = 2); and the (m + 1)^2 node values of each box."""
    x = np.linspace(0.0, 1.0, m + 1)
    xu, xv = np.meshgrid(x, x, indexing="ij")
    u = (u_lo[:, None] + xu.ravel()[None, :] * du).ravel()
    v = (v_lo[:, None] + xv.ravel()[None, :] * dv).ravel()
    pts, jac = domain.from_params(u, v)
    vals = np.asarray(pdf(pts), np.float64).reshape(len(u_lo), -1)
    if np.any(~np.isfinite(vals)) or np.any(vals < 0):
        raise ValueError("pdf returned a negative or non-finite value")
    f = (vals * jac.reshape(len(u_lo), -1)).reshape(len(u_lo), m + 1, m + 1)
    w = _simpson_weights(m)
    fine = np.einsum("kij,i,j->k", f, w, w) * du * dv
    coarse = None
    if m > 2:
        w2 = _simpson_weights(m // 2)
        coarse = np.einsum("kij,i,j->k", f[:, ::2, ::2], w2, w2) * du * dv
    return fine, coarse, vals


_NEIGHBOURS = [(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b]


def _neighbour_differs(gi, gj, status, n_u, n_v, periodic_v):
    """For boxes at integer grid positions (gi, gj) of an n_u x n_v grid: does any of the eight
    neighbours that is also in the set have a different status?"""
    keys = gi * n_v + gj
    order = np.argsort(keys)
    sorted_keys = keys[order]
    out = np.zeros(len(gi), bool)
    for a, b in _NEIGHBOURS:
        ni, nj = gi + a, gj + b
        if periodic_v:
            nj = np.mod(nj, n_v)
        valid = (ni >= 0) & (ni < n_u) & (nj >= 0) & (nj < n_v)
        nk = ni * n_v + nj
        pos = np.minimum(np.searchsorted(sorted_keys, nk), len(keys) - 1)
        found = valid & (sorted_keys[pos] == nk)
        out |= found & (status[order[pos]] != status)
    return out


def integrate_pdf(
    pdf, domain, res, depth=6, rtol=1e-9, extra=None, force_depth=5, max_boxes=1_000_000
):
    """Integral of pdf (a vectorised function of domain points) over every histogram cell.

    Composite Simpson (5 x 5 nodes) per cell, refined adaptively: a box is split in 2 x 2
    (down to `depth` halvings, 5 x 5 nodes again per box)
    - where the pdf jumps between zero and non-zero (the edge of its support: a horizon,
      the outline of a light): the pdf is zero at some of the box's nodes and not at others,
      or one of its eight neighbours at the same level has a different zero/non-zero status.
      Every level's nodes include its parent's (closed rules on nested boxes), so support
      seen at one level is never lost at the next;
    - where the pdf is smooth but poorly resolved (a sharp lobe): the estimate changes by
      more than rtol times the total between a box and its four children (at the first level:
      between Simpson on 5 x 5 and on 3 x 3 nodes).
    Cells in the boolean mask `extra` are subdivided `force_depth` times unconditionally
    (chi2_test passes the cells that received samples but look empty: a thin sliver of
    support may hide between the nodes)."""
    nu, nv = res
    (u0, u1), (v0, v1) = domain.bounds
    du, dv = (u1 - u0) / nu, (v1 - v0) / nv
    gi, gj = (g.ravel() for g in np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij"))
    owner = gi * nv + gj
    forced = np.zeros(nu * nv, bool) if extra is None else np.asarray(extra, bool).ravel().copy()
    total = np.zeros(nu * nv)
    n_u, n_v = nu, nv
    parent = tol = None
    for level in range(depth + 1):
        integral, coarse, vals = _box_integrals(pdf, domain, u0 + gi * du, v0 + gj * dv, du, dv, 4)
        if level == 0:
            tol = rtol * max(integral.sum(), 1e-300)
            todo = np.abs(integral - coarse) > tol
        else:
            todo = np.tile(np.abs(integral.reshape(4, -1).sum(axis=0) - parent) > tol, 4)
        nonzero = vals > 0
        status = nonzero.any(axis=1).astype(np.int8) + nonzero.all(
            axis=1
        )  # 0 zero, 1 mixed, 2 non-zero
        todo |= (status == 1) | _neighbour_differs(gi, gj, status, n_u, n_v, domain.periodic_v)
        if level < force_depth:
            todo |= forced
        if level == depth or 4 * todo.sum() > max_boxes:
            todo[:] = False
        np.add.at(total, owner[~todo], integral[~todo])
        if not todo.any():
            break
        gi, gj, owner, forced, parent = (
            gi[todo],
            gj[todo],
            owner[todo],
            forced[todo],
            integral[todo],
        )
        gi = np.concatenate([2 * gi, 2 * gi + 1, 2 * gi, 2 * gi + 1])
        gj = np.concatenate([2 * gj, 2 * gj, 2 * gj + 1, 2 * gj + 1])
        owner, forced = np.tile(owner, 4), np.tile(forced, 4)
        du, dv, n_u, n_v = du / 2, dv / 2, 2 * n_u, 2 * n_v
    return total.reshape(nu, nv)


# ---------------------------------------------------------------------------------------------
# The statistic


def pooled_chi2(observed, expected, min_expected=MIN_EXPECTED):
    """(statistic, degrees of freedom, reason) with low-expectation cells pooled (Mitsuba's chi2).

    reason is a string when the test fails outright (samples where the pdf is zero), else None."""
    obs = np.asarray(observed, np.float64).ravel()
    exp = np.asarray(expected, np.float64).ravel()
    bad = (exp <= 0.0) & (obs > 0)
    if bad.any():
        return (
            math.inf,
            0,
            (
                f"{int(obs[bad].sum())} samples in {int(bad.sum())} cells where the "
                "pdf integrates to zero"
            ),
        )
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

    @property
    def passed(self):
        return self.reason is None and self.p_value >= self.threshold

    def summary(self):
        s = (
            f"{self.name}: chi2 = {self.statistic:.1f}, dof = {self.dof}, p = {self.p_value:.3g} "
            f"(threshold {self.threshold:.3g}); N = {self.n_samples}, "
            f"rest observed {self.rest_observed:.0f} "
            f"vs expected {self.rest_expected:.1f}, pdf integral over domain {self.integral:.6f}"
        )
        if self.reason:
            s += f"; FAILED: {self.reason}"
        return s

    def dump(self, folder=None):
        folder = (
            folder
            or os.environ.get("VMLAB_CHI2_DIR")
            or os.path.join(tempfile.gettempdir(), "vmlab-chi2")
        )
        os.makedirs(folder, exist_ok=True)
        stem = os.path.join(folder, re.sub(r"[^A-Za-z0-9_.-]+", "_", self.name))
        np.savez(
            stem + ".npz",
            observed=self.observed,
            expected=self.expected,
            rest=np.array([self.rest_observed, self.rest_expected]),
        )
        paths = [stem + ".npz"]
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            obs, exp = np.atleast_2d(self.observed), np.atleast_2d(self.expected)
            with np.errstate(invalid="ignore", divide="ignore"):
                resid = np.where(
                    exp > 0, (obs - exp) / np.sqrt(exp), np.where(obs > 0, np.inf, 0.0)
                )
            fig, ax = plt.subplots(1, 3, figsize=(15, 4))
            vmax = max(obs.max(), exp.max())
            for a, img, title in ((ax[0], obs, "observed"), (ax[1], exp, "expected")):
                im = a.imshow(img, aspect="auto", vmin=0, vmax=vmax)
                a.set_title(title)
                fig.colorbar(im, ax=a)
            im = ax[2].imshow(np.clip(resid, -5, 5), aspect="auto", cmap="RdBu_r", vmin=-5, vmax=5)
            ax[2].set_title("(O - E) / sqrt(E)")
            fig.colorbar(im, ax=ax[2])
            for a in ax:
                a.set_xlabel("v (phi for directions and discs)")
                a.set_ylabel("u (cos theta for directions)")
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
            raise AssertionError(
                "chi-square test has no power: a wrong pdf passed. " + self.summary()
            )


def _finish(name, observed, expected, rest_o, rest_e, n, threshold, integral, min_expected):
    obs = np.concatenate([np.ravel(observed), [rest_o]])
    # the rest cell's expectation is a difference of integrals: floor it at the integration
    # tolerance, so that a few legitimate failures of a sampler whose pdf integrates to 1
    # within rounding are pooled rather than declared impossible
    exp = np.concatenate([np.ravel(expected), [max(rest_e, 1e-6 * n)]])
    stat, dof, reason = pooled_chi2(obs, exp, min_expected)
    if reason is None and integral > 1.0 + 1e-3:
        reason = f"the pdf integrates to {integral:.6f} > 1 over the domain"
    p = 0.0 if reason else (float(stats.chi2.sf(stat, dof)) if dof > 0 else 1.0)
    return Chi2Result(
        name,
        stat,
        dof,
        p,
        threshold,
        n,
        np.asarray(observed),
        np.asarray(expected),
        rest_o,
        rest_e,
        integral,
        reason,
    )


def chi2_test(
    points,
    pdf,
    domain,
    threshold,
    n_total=None,
    res=(32, 64),
    name="chi2",
    depth=6,
    min_expected=MIN_EXPECTED,
):
    """Chi-square test that `points` (domain space; n_total attempts, failures omitted) follow
    `pdf`.

    pdf: vectorised function of an array of domain points -> density w.r.t. the domain's
    measure (solid angle for SphericalDomain, area otherwise). It may integrate to less
    than one (a sampler that sometimes fails); the deficit is the expected rest count."""
    n = len(points) if n_total is None else int(n_total)
    observed, rest_o = histogram(points, domain, res, n)
    cell = integrate_pdf(pdf, domain, res, depth=depth)
    empty = (cell <= 0) & (observed > 0)
    if empty.any():  # make sure no thin sliver of the support was missed there
        cell = integrate_pdf(pdf, domain, res, depth=depth, extra=empty)
    integral = float(cell.sum())
    expected = cell * n
    rest_e = max(0.0, n * (1.0 - integral))
    return _finish(name, observed, expected, rest_o, rest_e, n, threshold, integral, min_expected)


def chi2_discrete(
    counts, probabilities, threshold, name="chi2-discrete", min_expected=MIN_EXPECTED
):
    """Chi-square test of event counts against their probabilities (which should sum to one)."""
    counts = np.asarray(counts, np.float64)
    probs = np.asarray(probabilities, np.float64)
    n = int(counts.sum())
    total = float(probs.sum())
    return _finish(
        name, counts, probs * n, 0.0, max(0.0, n * (1.0 - total)), n, threshold, total, min_expected
    )
