"""An Epanechnikov merge kernel: a light vertex at distance d from the camera vertex weighs
1 - d^2 / r^2 instead of the box's 1 (vmlab normalises it over the disc: 2 (1 - t) / (pi r^2)).
Of the kernels that vanish at the radius it has the least asymptotic mean integrated squared error
(Silverman 1986, ch. 4); it weights the merges near the camera vertex, where the radiance
estimate's kernel bias is smallest, more.

A merge kernel is k(t) of t = d^2 / r^2 in [0, 1], compiled with numba (docs/extending.md). From a
clone of vmlab:

    vmlab render --algorithm vcm --merge-kernel examples/epanechnikov.py:epanechnikov \\
        --iterations 16 --resolution 128 --output epanechnikov.exr

and its comparison with the box at equal radius: `vmlab experiment examples/kernels.toml`.
vmlab ships the same kernel as `--merge-kernel epanechnikov`; this file is the template for
kernels of your own. Check one with vmlab.testing.kernels.check_merge_kernel.
"""

import numba


@numba.njit
def epanechnikov(t):
    return 1.0 - t
