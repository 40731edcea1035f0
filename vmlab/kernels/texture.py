"""Textures: Mitsuba 3's `bitmap` and `checkerboard`, looked up at a vertex's texture coordinates.

Every texture of a scene is one row of `tex_head` (vmlab/layout.py's H_* columns) and a span of
the flat `tex_data` array: a bitmap's texels, rgb per texel, row-major from the image's first
(top) row; a checkerboard's two colours. The uv mapping is Mitsuba's (probed with Mitsuba 3.9.1,
scalar_rgb): u' = su u + ou, v' = sv v + ov (`to_uv`); v' = 0 is the image's top row; texel (x, y)
covers [x, x + 1) / width. Lookups (Mitsuba's bitmap.cpp):
    nearest   texel floor(u' W), floor(v' H)
    bilinear  x = u' W - 1/2, y = v' H - 1/2; the four texels around (x, y) weighted by fractions
and wrap modes repeat (x mod W), mirror (x mod 2W, reflected past W) and clamp (0 .. W - 1). No mip
mapping: plain bilinear, so a texture minified far below one texel per pixel
aliases instead of blurring, as Mitsuba's bitmap does with filter_type = "bilinear" too.
Checkerboard: color0 where the fractional parts of u' and v' are both > 1/2 or both <= 1/2, color1
elsewhere (Mitsuba's checkerboard.cpp). A scalar parameter (roughness) reads the texture's
luminance (Mitsuba's eval_1).

`resolve` writes a textured material's row for one vertex: the material's row with each textured
parameter replaced by its lookup and the columns derived from them recomputed (materials.py's
rules), so that bsdf.py evaluates it exactly as an untextured row of those values.
"""

import os

import numba as nb
import numpy as np

from .._numba_cache import if_present
from ..layout import (
    FILTERS,
    H_FILTER,
    H_H,
    H_OFF,
    H_OU,
    H_OV,
    H_SU,
    H_SV,
    H_TYPE,
    H_W,
    H_WRAP,
    M_AU,
    M_AV,
    M_CONT,
    M_KD,
    M_KM,
    M_SPEC,
    M_SPW,
    M_TRANS,
    M_TYPE,
    N_SLOTS,
    SLOT_COLUMN,
    SLOT_WIDTH,
    T_CONDUCTOR,
    T_DIELECTRIC,
    T_PLASTIC,
    T_ROUGHCONDUCTOR,
    T_ROUGHDIELECTRIC,
    T_ROUGHPLASTIC,
    T_THINDIELECTRIC,
    TEX_HEAD,
    TX_BITMAP,
    TX_CHECKERBOARD,
    WRAPS,
)
from .microfacet import ALPHA_DELTA

_SLOT_COLUMN = np.array(SLOT_COLUMN, np.int64)
_SLOT_WIDTH = np.array(SLOT_WIDTH, np.int64)


@nb.njit(cache=True, inline="always")
def _wrap(x, n, mode):
    if mode == 0:  # repeat
        x %= n
    elif mode == 1:  # mirror
        x %= 2 * n
        if x >= n:
            x = 2 * n - 1 - x
    else:
        x = min(max(x, 0), n - 1)
    return x


@nb.njit(cache=True)
def lookup(head, data, t, u, v):
    """(r, g, b) of texture t at texture coordinates (u, v)."""
    h = head[t]
    u, v = h[H_SU] * u + h[H_OU], h[H_SV] * v + h[H_OV]
    off = int(h[H_OFF])
    if h[H_TYPE] == TX_CHECKERBOARD:
        c = 0 if (u - np.floor(u) > 0.5) == (v - np.floor(v) > 0.5) else 3
        return data[off + c], data[off + c + 1], data[off + c + 2]
    w, ht, mode = int(h[H_W]), int(h[H_H]), int(h[H_WRAP])
    if h[H_FILTER] == 0.0:
        x = _wrap(int(np.floor(u * w)), w, mode)
        y = _wrap(int(np.floor(v * ht)), ht, mode)
        k = off + 3 * (y * w + x)
        return data[k], data[k + 1], data[k + 2]
    fx, fy = u * w - 0.5, v * ht - 0.5
    x0, y0 = np.floor(fx), np.floor(fy)
    ax, ay = fx - x0, fy - y0
    xs = (_wrap(int(x0), w, mode), _wrap(int(x0) + 1, w, mode))
    ys = (_wrap(int(y0), ht, mode), _wrap(int(y0) + 1, ht, mode))
    r = g = b = 0.0
    for j in range(2):
        wy = ay if j else 1.0 - ay
        for i in range(2):
            wgt = wy * (ax if i else 1.0 - ax)
            k = off + 3 * (ys[j] * w + xs[i])
            r += wgt * data[k]
            g += wgt * data[k + 1]
            b += wgt * data[k + 2]
    return r, g, b


@nb.njit(cache=True)
def lookup_grad(head, data, t, u, v):
    """(d/du, d/dv) of texture t's luminance at (u, v), a bitmap's: the derivative of the bilinear
    interpolant within the texel cell (u, v) lies in, 0 for nearest filtering (Mitsuba's
    bitmap.cpp eval_1_grad, which a bump map reads). The cell's four texels are `lookup`'s."""
    h = head[t]
    if h[H_FILTER] == 0.0:
        return 0.0, 0.0
    su, sv = h[H_SU], h[H_SV]
    u, v = su * u + h[H_OU], sv * v + h[H_OV]
    off, w, ht, mode = int(h[H_OFF]), int(h[H_W]), int(h[H_H]), int(h[H_WRAP])
    fx, fy = u * w - 0.5, v * ht - 0.5
    x0, y0 = np.floor(fx), np.floor(fy)
    ax, ay = fx - x0, fy - y0
    xs = (_wrap(int(x0), w, mode), _wrap(int(x0) + 1, w, mode))
    ys = (_wrap(int(y0), ht, mode), _wrap(int(y0) + 1, ht, mode))
    f00 = _luminance(data, off + 3 * (ys[0] * w + xs[0]))
    f10 = _luminance(data, off + 3 * (ys[0] * w + xs[1]))
    f01 = _luminance(data, off + 3 * (ys[1] * w + xs[0]))
    f11 = _luminance(data, off + 3 * (ys[1] * w + xs[1]))
    dx = (1.0 - ay) * (f10 - f00) + ay * (f11 - f01)
    dy = (1.0 - ax) * (f01 - f00) + ax * (f11 - f10)
    return su * w * dx, sv * ht * dy


@nb.njit(cache=True, inline="always")
def _luminance(data, k):
    return 0.212671 * data[k] + 0.715160 * data[k + 1] + 0.072169 * data[k + 2]


@nb.njit(cache=True, inline="always")
def is_textured(mat_tex, m):
    """Material m is textured (mat_tex is empty in a scene without textures)."""
    return mat_tex.shape[0] > 0 and mat_tex[m, N_SLOTS] != 0


@nb.njit(cache=True, inline="always")
def material_of(mats, mat_tex, rows, i, m):
    """(table, row index) a vertex's BSDF reads: (rows, i), vertex i's resolved row (`resolve`),
    when its material m is textured, else (mats, m). rows: the sub-path state's resolved rows, None
    in a scene without textures, whose kernels then compile no texture code (a sixth of a cold
    start's compilation, docs/performance.md)."""
    return if_present(rows, _textured_or_not, (mats, mat_tex, rows, i, m), (mats, np.int64(m)))


@nb.njit(cache=True, inline="always")
def _textured_or_not(mats, mat_tex, rows, i, m):
    if is_textured(mat_tex, m):
        return rows, np.int64(i)
    return mats, np.int64(m)


@nb.njit(cache=True)
def resolve(mats, mat_tex, head, data, m, u, v, out):
    """out = material m's row at texture coordinates (u, v) (m is textured: some
    mat_tex[m] >= 0)."""
    row = mats[m]
    for c in range(row.shape[0]):
        out[c] = row[c]
    for s in range(N_SLOTS):
        t = mat_tex[m, s]
        if t < 0:
            continue
        r, g, b = lookup(head, data, t, u, v)
        col = _SLOT_COLUMN[s]
        if _SLOT_WIDTH[s] == 1:
            out[col] = 0.212671 * r + 0.715160 * g + 0.072169 * b
        else:
            out[col], out[col + 1], out[col + 2] = r, g, b
    kind = int(out[M_TYPE])
    # the columns materials.py derives from the parameters
    if kind == T_CONDUCTOR or kind == T_ROUGHCONDUCTOR:
        out[M_CONT] = min(1.0, max(out[M_SPEC], out[M_SPEC + 1], out[M_SPEC + 2]))
        for c in range(3):
            out[M_KM + c] = out[M_SPEC + c]
    elif kind == T_DIELECTRIC or kind == T_THINDIELECTRIC or kind == T_ROUGHDIELECTRIC:
        out[M_CONT] = min(
            1.0,
            max(
                out[M_SPEC],
                out[M_SPEC + 1],
                out[M_SPEC + 2],
                out[M_TRANS],
                out[M_TRANS + 1],
                out[M_TRANS + 2],
            ),
        )
        for c in range(3):
            out[M_KM + c] = out[M_SPEC + c]
    elif kind == T_PLASTIC or kind == T_ROUGHPLASTIC:
        d = (out[M_TRANS] + out[M_TRANS + 1] + out[M_TRANS + 2]) / 3.0
        sp = (out[M_SPEC] + out[M_SPEC + 1] + out[M_SPEC + 2]) / 3.0
        out[M_SPW] = sp / (d + sp) if d + sp > 0.0 else 0.5
        out[M_CONT] = min(
            1.0,
            max(
                out[M_TRANS],
                out[M_TRANS + 1],
                out[M_TRANS + 2],
                out[M_SPEC],
                out[M_SPEC + 1],
                out[M_SPEC + 2],
            ),
        )
        for c in range(3):
            out[M_KD + c] = out[M_TRANS + c]
    # a rough lobe textured below the delta threshold is its smooth counterpart there (materials.py)
    if (kind == T_ROUGHCONDUCTOR or kind == T_ROUGHDIELECTRIC) and max(
        out[M_AU], out[M_AV]
    ) < ALPHA_DELTA:
        out[M_TYPE] = T_CONDUCTOR if kind == T_ROUGHCONDUCTOR else T_DIELECTRIC


# --- loading (Python): [textures.NAME] and inline texture tables -> rows of tex_head / tex_data ---

TEXTURE_KEYS = {
    "bitmap": {"filename", "raw", "filter_type", "wrap_mode", "to_uv"},
    "checkerboard": {"color0", "color1", "to_uv"},
}
IMAGE_EXTENSIONS = (
    ".png",
    ".jpg",
    ".jpeg",
    ".exr",
    ".hdr",
    ".tga",
    ".bmp",
    ".tif",
    ".tiff",
    ".pfm",
)


def srgb_to_linear(x):
    """The sRGB transfer function's inverse (IEC 61966-2-1), as Mitsuba decodes 8- and 16-bit
    images."""
    x = np.asarray(x, np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def read_rgb(c, path, key, raw):
    """An image file as linear float64 (H, W, 3) through OpenImageIO: integer files (PNG, JPEG)
    sRGB-decoded unless raw (as Mitsuba decodes them); floating-point files (EXR, HDR) are linear
    already and taken as they are. Grey (and grey + alpha) files become three equal channels."""
    import OpenImageIO as oiio  # here: its 65 ms at import only where a scene reads an image

    from ..errors import VmlabError
    from ..film import read_pixels

    try:
        spec, data = read_pixels(path)  # every error channel checked (a file cut short)
    except VmlabError as e:
        c.fail(key, str(e))
    img = np.asarray(data, np.float64)
    img = np.repeat(img[..., :1], 3, axis=2) if spec.nchannels in (1, 2) else img[..., :3]
    if not raw and spec.format.basetype in (oiio.UINT8, oiio.UINT16):
        img = srgb_to_linear(img)
    return img


def read_bitmap(c, path, key, raw):
    """A bitmap's texels (read_rgb), checked."""
    img = read_rgb(c, path, key, raw)
    if not np.all(np.isfinite(img)) or np.any(img < 0):
        c.fail(key, f"{path}: texel values must be finite and non-negative")
    return img


class TextureTable:
    """The textures of one scene as they are parsed; `arrays(mat_tex)` gives SceneArrays'
    textures."""

    def __init__(self, c, scene_file, named):
        self.c, self.file, self.named = c, scene_file, named if named is not None else {}
        if not isinstance(self.named, dict):
            c.fail("textures", "expected a table of [textures.NAME] tables")
        self.head, self.data, self.size, self.by_name, self.peak = [], [], 0, {}, []

    def get(self, value, key):
        """Index of the texture `value` describes (an inline table or the name of a [textures.NAME])
        and its largest texel value (for the caller's reflectance bound)."""
        if isinstance(value, str):
            if value not in self.named:
                self.c.fail(
                    key, f"unknown texture {value!r}; defined: {', '.join(self.named) or 'none'}"
                )
            if value not in self.by_name:
                self.by_name[value] = self._add(self.named[value], f"textures.{value}")
            t = self.by_name[value]
        else:
            t = self._add(value, key)
        return t, self.peak[t]

    def _add(self, tex, key):
        c = self.c
        kind = c.choice(tex, key, list(TEXTURE_KEYS))
        c.check_keys(tex, TEXTURE_KEYS[kind], key)
        row = np.zeros(TEX_HEAD)
        row[H_SU : H_SV + 1], row[H_OU : H_OV + 1] = self._to_uv(tex.get("to_uv"), f"{key}.to_uv")
        if kind == "checkerboard":
            texels = np.concatenate(
                [
                    c.vec3(tex.get("color0", 0.4), f"{key}.color0", nonneg=True),
                    c.vec3(tex.get("color1", 0.2), f"{key}.color1", nonneg=True),
                ]
            )
            row[H_TYPE] = TX_CHECKERBOARD
        else:
            if "filename" not in tex:
                c.fail(f"{key}.filename", "missing required key")
            path = c.path(tex["filename"], f"{key}.filename", self.file, "image")
            if os.path.splitext(path)[1].lower() not in IMAGE_EXTENSIONS:
                c.fail(
                    f"{key}.filename",
                    f"unsupported image format; allowed: {', '.join(IMAGE_EXTENSIONS)}",
                )
            raw = tex.get("raw", False)
            if not isinstance(raw, bool):
                c.fail(f"{key}.raw", f"expected true or false, got {raw!r}")
            img = read_bitmap(c, path, f"{key}.filename", raw)
            filt, wrap = tex.get("filter_type", "bilinear"), tex.get("wrap_mode", "repeat")
            if filt not in FILTERS:
                c.fail(f"{key}.filter_type", f"got {filt!r}; allowed: {', '.join(FILTERS)}")
            if wrap not in WRAPS:
                c.fail(f"{key}.wrap_mode", f"got {wrap!r}; allowed: {', '.join(WRAPS)}")
            row[H_TYPE], row[H_W], row[H_H] = TX_BITMAP, img.shape[1], img.shape[0]
            row[H_FILTER], row[H_WRAP] = FILTERS.index(filt), WRAPS.index(wrap)
            texels = img.reshape(-1)
        row[H_OFF] = self.size
        self.size += len(texels)
        self.head.append(row)
        self.data.append(texels)
        self.peak.append(float(texels.max()) if len(texels) else 0.0)
        return len(self.head) - 1

    def kind(self, t):
        """Texture t's type: "bitmap" or "checkerboard"."""
        return "checkerboard" if self.head[t][H_TYPE] == TX_CHECKERBOARD else "bitmap"

    def _to_uv(self, v, key):
        if v is None:
            return (1.0, 1.0), (0.0, 0.0)
        self.c.check_keys(v, {"scale", "offset"}, key)
        pair = []
        for name, default in (("scale", [1.0, 1.0]), ("offset", [0.0, 0.0])):
            x = v.get(name, default)
            if isinstance(x, (int, float)) and not isinstance(x, bool):
                x = [x, x]
            if not isinstance(x, list) or len(x) != 2:
                self.c.fail(f"{key}.{name}", f"expected [u, v] (two numbers), got {x!r}")
            pair.append(tuple(self.c.number(e, f"{key}.{name}") for e in x))
        return pair

    def arrays(self, mat_tex, mapped=None):
        """(tex_head, tex_data, mat_tex) for Scene, or None when no material is textured. mapped:
        per material, whether a normal or bump map perturbs its frame (it is then resolved per
        vertex too, engine/vertex.py)."""
        mat_tex = np.asarray(mat_tex, np.int32).reshape(-1, N_SLOTS + 1)
        mapped = np.zeros(len(mat_tex), bool) if mapped is None else np.asarray(mapped, bool)
        if not np.any(mat_tex[:, :N_SLOTS] >= 0) and not mapped.any():
            return None
        mat_tex[:, N_SLOTS] = np.any(mat_tex[:, :N_SLOTS] >= 0, axis=1) | mapped
        return np.array(self.head).reshape(-1, TEX_HEAD), np.concatenate(self.data), mat_tex
