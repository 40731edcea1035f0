"""@njit kernels only: arrays and scalars in, arrays and scalars out. No Python objects."""
