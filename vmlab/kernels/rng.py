"""Counter-based random numbers: u = hash(seed, iteration, path, dimension).

A sample depends only on those four integers, never on which thread or process
draws it, so images are identical for any thread, chunk or worker count.
The hash is two rounds of the splitmix64 finaliser (Steele et al. 2014).
"""

import numba as nb
import numpy as np

from .._numba_cache import shared

LIGHT_STREAM = 1 << 40  # light sub-path p draws from stream LIGHT_STREAM + p; camera paths from p

# The dimension layout of one stream. A sub-path's start uses dimensions 0 .. DIMS_PER_VERTEX - 1;
# the vertex at path length plen (plen segments from the sub-path's origin, plen >= 1) owns
# vertex_dim(plen, slot) for slot < DIMS_PER_VERTEX, so a bounce's numbers never depend on
# another's.
D_PIXEL = 0  # camera path: jitter of the raster position, x then y (2)
D_LENS = 2  # camera path: the point on a thin lens's aperture (2)
D_LIGHT_PICK = 0  # light path: the emitting light (1)
D_EMIT = 1  # light path: emission direction (2), then position on the light (2)
DIMS_PER_VERTEX = 8
V_NEE_PICK = 0  # camera vertex: the light chosen for next-event estimation (1)
V_NEE_POINT = 1  # camera vertex: the point on that light (2)
V_BSDF = 3  # the next direction: two for the direction, one for the lobe (3)
V_ROULETTE = 6  # Russian roulette (1)
V_LENS = 1  # light vertex: the lens point of its connection to the camera (2; V_NEE_POINT's slots,
# which only camera vertices use)

_K1 = np.uint64(0x9E3779B97F4A7C15)
_K2 = np.uint64(0xD1B54A32D192ED03)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@nb.njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@shared
def rand(seed, iteration, path, dim):
    """Uniform float64 in [0, 1) for (seed, iteration, path, dimension)."""
    a = _mix(np.uint64(seed) * _K1 + np.uint64(iteration))
    b = _mix(a ^ (np.uint64(path) * _K2 + np.uint64(dim)))
    return float(b >> _S11) * _INV53


@nb.njit(cache=True, inline="always")
def vertex_dim(plen, slot):
    """Dimension of `slot` (V_*) at the vertex plen segments from the sub-path's origin."""
    return DIMS_PER_VERTEX * plen + slot
