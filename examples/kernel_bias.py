"""The squared bias of PPM with Epanechnikov's kernel against the box's at equal radii, from a run
of examples/kernels.toml:

    vmlab experiment examples/kernels.toml --out runs/kernels
    python examples/kernel_bias.py runs/kernels

At each checkpoint N: bias^2 = mean over pixels and channels of (Ibar - R)^2 - s^2 / n (Ibar and
s^2 the mean and variance, ddof 1, over the n repetitions' images, R the reference), as
`vmlab fit` computes it, and the ratio Epanechnikov / box with a 95 % percentile interval from
2000 resamplings of the repetitions in pairs (both methods render with the same seeds), each
resampling's bias^2 corrected as vmlab/exp/fit.py's bias2_bootstrap. The first-order kernel
bias is (mu_2 / 4) r^2 times the Laplacian of the irradiance, mu_2 = r^2 / 2 for the box and
r^2 / 3 for Epanechnikov's: a ratio of 4/9.
"""

import glob
import os
import sys

import numpy as np

from vmlab.film import read_exr


def images(run, scene, method, n):
    pattern = os.path.join(run, "state", scene, method, "rep*", f"img-N{n:06d}.npy")
    files = sorted(glob.glob(pattern))
    return np.array([np.load(f) for f in files], np.float64)


def bias2(x, ref, resampled=False):
    n = len(x)
    correction = (2 * n - 1) / (n * (n - 1)) if resampled else 1 / n
    return float(np.mean((x.mean(0) - ref) ** 2 - x.var(0, ddof=1) * correction))


def main(run, scene="floor-point", a="ppm-epanechnikov", b="ppm-box", resamplings=2000):
    ref = read_exr(os.path.join(run, "references", f"{scene}.exr"))[0].astype(np.float64)
    rng = np.random.default_rng(0)
    print(f"N, bias^2 {b}, bias^2 {a}, ratio [95 % interval] (first order: 4/9 = 0.444)")
    checkpoints = sorted(
        int(os.path.basename(f)[5:11])
        for f in glob.glob(os.path.join(run, "state", scene, b, "rep000", "img-N*.npy"))
    )
    for n in checkpoints:
        xa, xb = images(run, scene, a, n), images(run, scene, b, n)
        ratios = []
        for _ in range(resamplings):
            i = rng.integers(0, len(xb), len(xb))
            if len(set(i)) > 1 and (d := bias2(xb[i], ref, True)) > 0:
                ratios.append(bias2(xa[i], ref, True) / d)
        lo, hi = np.percentile(ratios, [2.5, 97.5])
        ba, bb = bias2(xa, ref), bias2(xb, ref)
        print(f"{n:5d}  {bb:.3e}  {ba:.3e}  {ba / bb:.3f} [{lo:.3f}, {hi:.3f}]")


if __name__ == "__main__":
    main(*sys.argv[1:2])
