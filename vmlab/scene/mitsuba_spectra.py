"""Spectra as Mitsuba 3's RGB variants (`scalar_rgb`) read them: linear sRGB (Rec. 709 primaries).

Mitsuba 3 turns a `<spectrum>` into a colour when a plugin asks for the parameter
(`Properties::get_texture_impl` in its src/core/properties.cpp), and the answer depends on what
asks:

- a uniform spectrum `value="v"` is v on a reflectance-like parameter, but on an emitter's
  radiance, intensity or irradiance it is the equal-energy illuminant E of that level, which has
  no white in sRGB (whose white is D65): v * M (1, 1, 1), M the XYZ -> sRGB matrix below;
- a sampled spectrum (`value="l1:v1, l2:v2, ..."` or a file of `l v` lines) is integrated
  against the CIE 1931 colour-matching functions (`spectrum_list_to_srgb`, src/core/spectrum.cpp):
  1000 wavelengths evenly from 360 to 830 nm (both ends), the spectrum linearly interpolated and
  zero outside its first and last wavelength, XYZ scaled so that a unit spectrum has luminance 1,
  then M. A reflectance is weighted by the D65 illuminant (so a unit reflectance is white) and
  clamped to [0, 1]; an emitter is not weighted and only clamped at 0; an unbounded parameter (a
  conductor's eta and k) is weighted but only clamped at 0. Mitsuba warns when it clamps; so does
  vmlab.
- `<spectrum type="blackbody">` (Planck's law in W m^-2 sr^-1 nm^-1, the scene in metres) exists
  in Mitsuba 3's spectral variants only (its RGB variants throw on evaluation); vmlab gives the
  colour a spectral render of it has on an RGB film: the emitter integral above of Planck's
  radiance over [wavelength_min, wavelength_max].

The tables (vmlab/scene/data/cie1931_d65_5nm.csv, 5 nm from 360 to 830 nm) are the CIE's, as
Mitsuba 3 tabulates them, interpolated linearly as it does. Computed in float64 (Mitsuba in
float32): the results agree with `mi.traverse` to about 1e-6 relative
(tests/test_mitsuba_spectra.py).
"""

import math
import os

import numpy as np

_DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "cie1931_d65_5nm.csv")
CIE_MIN, CIE_MAX = 360.0, 830.0
# a unit spectrum integrates to luminance 1 (Mitsuba's MI_CIE_Y_NORMALIZATION: the integral of
# the tabulated y over [360, 830] nm as its float32 quadrature gives it)
CIE_Y_NORMALIZATION = 1.0 / 106.7502593994140625
D65_NORMALIZATION = 1.0 / 98.99741751876255  # D65 (100 at 560 nm) of luminance 1
# XYZ -> linear sRGB (IEC 61966-2-1, D65 white), the matrix Mitsuba's xyz_to_srgb uses
XYZ_TO_SRGB = np.array(
    [
        [3.240479, -1.537150, -0.498535],
        [-0.969256, 1.875991, 0.041556],
        [0.055648, -0.204043, 1.057311],
    ]
)
STEPS = 1000  # Mitsuba's quadrature of spectrum_list_to_srgb
# Planck's law with Mitsuba's constants (src/spectra/blackbody.cpp)
_C, _H, _K = 2.99792458e8, 6.62607004e-34, 1.38064852e-23

_tables = None


def _table():
    global _tables
    if _tables is None:
        t = np.loadtxt(_DATA, delimiter=",", comments="#", skiprows=8)
        _tables = t[:, 1:4], t[:, 4]
    return _tables


def _lookup(tab, w):
    """Linear interpolation in a table of 5 nm steps from 360 nm; 0 outside [360, 830] nm."""
    w = np.asarray(w, dtype=float)
    n = len(tab)
    t = (w - CIE_MIN) * ((n - 1) / (CIE_MAX - CIE_MIN))
    i0 = np.clip(t.astype(int), 0, n - 2)
    w1 = (t - i0)[..., None] if tab.ndim == 2 else t - i0
    v = (1 - w1) * tab[i0] + w1 * tab[i0 + 1]
    inside = (w >= CIE_MIN) & (w <= CIE_MAX)
    return np.where(inside[..., None] if tab.ndim == 2 else inside, v, 0.0)


def cie_xyz(w):
    """The CIE 1931 colour-matching functions at wavelengths w (nm): array (..., 3)."""
    return _lookup(_table()[0], w)


def cie_d65(w):
    """The D65 illuminant at wavelengths w (nm), of unit luminance."""
    return _lookup(_table()[1], w) * D65_NORMALIZATION


def uniform_emitter_rgb(v):
    """The sRGB colour of the equal-energy spectrum of level v on an emitter."""
    return [float(c) for c in v * XYZ_TO_SRGB.sum(axis=1)]


def _quadrature():
    return CIE_MIN + np.arange(STEPS) / (STEPS - 1) * (CIE_MAX - CIE_MIN)


def sampled_rgb(wavelengths, values, emitter, unbounded=False):
    """(rgb, clamped) of a spectrum sampled at increasing wavelengths (nm), as Mitsuba 3's RGB
    variants convert it: emitter (radiance, intensity, irradiance) unweighted and clamped at 0;
    otherwise D65-weighted, clamped to [0, 1] unless unbounded (then at 0)."""
    wl, vals = np.asarray(wavelengths, float), np.asarray(values, float)
    w = _quadrature()
    w = w[(w >= wl[0]) & (w <= wl[-1])]
    # the interval [wl[i], wl[i + 1]] holding each w (Mitsuba's find_interval)
    i = np.clip(np.searchsorted(wl, w, side="right") - 1, 0, len(wl) - 2)
    w0, w1 = wl[i], wl[i + 1]
    v = ((w - w1) * vals[i] + (w0 - w) * vals[i + 1]) / (w0 - w1)
    if not emitter:
        v = v * cie_d65(w)
    return _finish(cie_xyz(w).T @ v, emitter or unbounded)


def blackbody_rgb(temperature, wavelength_min=CIE_MIN, wavelength_max=CIE_MAX):
    """(rgb, clamped) of Planck's spectral radiance at `temperature` kelvin (W m^-2 sr^-1 nm^-1)
    between the two wavelengths, as an emitter."""
    w = _quadrature()
    w = w[(w >= wavelength_min) & (w <= wavelength_max)]
    lam = w * 1e-9
    p = 1e-9 * 2 * _H * _C * _C / (lam**5 * np.expm1(_H * _C / (_K * lam * temperature)))
    return _finish(cie_xyz(w).T @ p, True)


def _finish(xyz_sum, unbounded):
    xyz = xyz_sum * (CIE_MAX - CIE_MIN) * CIE_Y_NORMALIZATION / STEPS
    rgb = XYZ_TO_SRGB @ xyz
    lo, hi = 0.0, (math.inf if unbounded else 1.0)
    clamped = bool(np.any((rgb < lo) | (rgb > hi)))
    return [float(c) for c in np.clip(rgb, lo, hi)], clamped


def read_spd(path):
    """(wavelengths, values) of a spectrum file: a `wavelength value` pair per line, lines
    starting with # and empty lines skipped (Mitsuba 3's Properties::Spectrum(path)). Raises
    ValueError naming the line."""
    wl, vals = [], []
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            if line.startswith("#") or not line.strip():
                continue
            parts = line.replace(",", " ").split()
            try:
                wl.append(float(parts[0]))
                vals.append(float(parts[1]))
            except (ValueError, IndexError):
                raise ValueError(
                    f"line {n}: expected 'wavelength value', got {line.strip()!r}"
                ) from None
    return wl, vals


def check_sampled(wavelengths, values):
    """Mitsuba's rules for a sampled spectrum: at least two pairs, wavelengths increasing."""
    if len(wavelengths) < 2:
        raise ValueError("a sampled spectrum needs at least two wavelength:value pairs")
    if any(b <= a for a, b in zip(wavelengths, wavelengths[1:])):
        raise ValueError("wavelengths must be increasing")
