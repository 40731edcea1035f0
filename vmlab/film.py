"""Film: float64 accumulation of per-pixel sums, per-technique layers, EXR/PNG output, and the
reconstruction filters a film can have.

A `Film` holds sums over a range of iterations, so films from chunks rendered
anywhere add up (`Film.merge`) to the film of the whole range.
"""

import math
import os
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from .errors import VmlabError


class Film:
    """Sums over a range of iterations. With technique layers it also keeps, per pixel, the second
    moments over iterations of the pixel's value and of each technique's weighted contribution
    (`add_iteration`), from which `layer_images` gives their sample variances."""

    def __init__(self, width, height, layer_names=()):
        self.width, self.height = width, height
        self.sum = np.zeros((height * width, 3))
        self.layer_names = list(layer_names)
        n_layers, pixels = len(self.layer_names), height * width
        # (layers, 2 [weighted, unweighted], pixels, 3)
        self.layers = np.zeros((n_layers, 2, pixels, 3)) if n_layers else np.zeros((0, 2, 1, 3))
        # sum over iterations of (that iteration's value)^2: pixel, and each layer's weighted
        # contribution
        self.sum2 = np.zeros((pixels, 3)) if n_layers else None
        self.layers2 = np.zeros((n_layers, pixels, 3)) if n_layers else None
        self.iterations = 0

    def add_iteration(self, values, layers):
        """Add one iteration's per-pixel sums `values` (pixels, 3) and technique layers, and their
        squares."""
        self.sum += values
        if self.layer_names:
            self.layers += layers
            self.sum2 += values * values
            self.layers2 += layers[:, 0] * layers[:, 0]
        self.iterations += 1

    def merge(self, other):
        if (other.width, other.height) != (
            self.width,
            self.height,
        ) or other.layer_names != self.layer_names:
            raise ValueError("cannot merge films of different shapes or layers")
        self.sum += other.sum
        if self.layer_names:
            self.layers += other.layers
            self.sum2 += other.sum2
            self.layers2 += other.layers2
        self.iterations += other.iterations
        return self

    def image(self):
        """(H, W, 3) mean radiance over the accumulated iterations."""
        n = max(self.iterations, 1)
        return (self.sum / n).reshape(self.height, self.width, 3)

    def _variance(self, s, s2):
        """Per-pixel sample variance over the iterations of a quantity with sum s and
        sum of squares s2."""
        n = self.iterations
        return np.maximum((s2 - s * s / n) / (n - 1), 0.0).reshape(self.height, self.width, 3)

    def layer_images(self):
        """{name: (H, W, 3)} per-technique images: 'NAME.weighted' and 'NAME.unweighted' (means over
        the iterations), and from two iterations on 'NAME.variance', the sample variance over
        iterations of the technique's weighted contribution, with 'pixel.variance', that of the
        pixel's value, and 'techniques.variance', the sum of the layers' variances: the pixel's
        variance is that sum plus twice the covariances between techniques (and the variance of path
        lengths without layers)."""
        n = max(self.iterations, 1)
        out = {}
        for i, name in enumerate(self.layer_names):
            out[name + ".weighted"] = (self.layers[i, 0] / n).reshape(self.height, self.width, 3)
            out[name + ".unweighted"] = (self.layers[i, 1] / n).reshape(self.height, self.width, 3)
        if self.layer_names and self.iterations >= 2:
            total = 0.0
            for i, name in enumerate(self.layer_names):
                out[name + ".variance"] = v = self._variance(self.layers[i, 0], self.layers2[i])
                total = total + v
            out["pixel.variance"] = self._variance(self.sum, self.sum2)
            out["techniques.variance"] = total
        return out


# ---- reconstruction filters ---------------------------------------------------------------------
# Mitsuba 3's `box`, `tent` and `gaussian` rfilters (src/rfilters/*.cpp), separable, with their
# parameters and defaults. Mitsuba's scalar variants evaluate a filter from a table of
# FILTER_RESOLUTION values at radius i / FILTER_RESOLUTION (ReconstructionFilter::
# eval_discretized: piecewise constant in |x|), and so does vmlab. How a film uses it
# (engine/camerapass.py, engine/lightpass.py): pixel j estimates the filtered image
#     I_j = integral over the image of h_j(x) L(x) dx,  h_j(x) = f(x - c_j) / F_j,
# f the tabulated filter about pixel j's centre c_j and F_j its integral over the image (smaller
# near the image's edge, where Mitsuba's hdrfilm has no samples either). Every estimate is
# splatted: a camera sample (uniform in its pixel, density 1 per unit image area, as with the box)
# and a light-tracing splat add h_j(x) times their contribution to each pixel j they reach. Both
# are unbiased estimates of I_j, so their MIS weights are the box's; Mitsuba's hdrfilm divides by
# the accumulated weights instead (a ratio estimator, biased at finite sample counts, converging to
# the same I_j), and its particle tracer normalises each splat by its own weight sum (another
# limit, unless the filter's shifts sum to one).

FILTER_RESOLUTION = 31  # Mitsuba 3's MI_FILTER_RESOLUTION
FILTER_TYPES = ("box", "tent", "gaussian")
MAX_FILTER_RADIUS = 16.0  # pixels: a splat reaches (2 r + 2)^2 pixels at most


@dataclass(frozen=True)
class ReconstructionFilter:
    """A filter by Mitsuba 3's definition: `box` (radius 1/2: one pixel, vmlab's own default),
    `tent` max(0, 1 - |x| / radius) (radius 1), `gaussian` exp(-x^2 / (2 stddev^2)) less its
    value at the radius 4 stddev, clamped at 0 (stddev 0.5; Mitsuba's default for hdrfilm)."""

    type: str = "box"
    radius: float = 0.5
    stddev: float = 0.0  # gaussian only

    @classmethod
    def make(cls, type="box", radius=None, stddev=None):
        if type not in FILTER_TYPES:
            raise ValueError(f"unknown filter {type!r}; allowed: {', '.join(FILTER_TYPES)}")
        if type == "gaussian":
            stddev = 0.5 if stddev is None else float(stddev)
            return cls(type, 4.0 * stddev, stddev)
        if type == "tent":
            return cls(type, 1.0 if radius is None else float(radius))
        return cls()

    @property
    def spec(self):
        """The filter as the --filter setting writes it (parse_filter reads it back)."""
        if self.type == "box":
            return "box"
        return f"{self.type}={self.stddev if self.type == 'gaussian' else self.radius!r}"

    def describe(self):
        if self.type == "gaussian":
            return f"gaussian (stddev {self.stddev:g})"
        return "box (one pixel)" if self.type == "box" else f"tent (radius {self.radius:g})"

    def eval(self, x):
        """The filter at offsets x (pixels) from a pixel's centre, as Mitsuba 3 defines it."""
        x = np.asarray(x, np.float64)
        if self.type == "box":
            return np.where((x >= -0.5) & (x < 0.5), 1.0, 0.0)
        if self.type == "tent":
            return np.maximum(0.0, 1.0 - np.abs(x / self.radius))
        a = -0.5 / (self.stddev * self.stddev)
        return np.maximum(0.0, np.exp(a * x * x) - math.exp(a * self.radius * self.radius))

    def table(self):
        """Mitsuba 3's tabulation (ReconstructionFilter::init_discretization): the filter at
        radius i / FILTER_RESOLUTION, i = 0 .. FILTER_RESOLUTION - 1, then 0."""
        i = np.arange(FILTER_RESOLUTION)
        return np.append(self.eval(self.radius * i / FILTER_RESOLUTION), 0.0)

    def discretized(self, x):
        """The filter as Mitsuba 3's scalar variants evaluate it (eval_discretized): the table's
        entry floor(|x| FILTER_RESOLUTION / radius), 0 from the radius on."""
        i = np.minimum(np.abs(np.asarray(x, np.float64)) * (FILTER_RESOLUTION / self.radius), 1e9)
        return self.table()[np.minimum(i.astype(np.int64), FILTER_RESOLUTION)]

    def integrals(self, size):
        """F per pixel of an axis of `size` pixels: the integral of the tabulated filter about the
        pixel's centre over [0, size] (smaller within the radius of the edge)."""
        n, r = FILTER_RESOLUTION, self.radius
        table = self.table()
        values = np.concatenate([table[n - 1 :: -1], table[:n]])  # its bins from -r to r
        edges = (np.arange(2 * n + 1) - n) * (r / n)
        centre = np.arange(size)[:, None] + 0.5
        a, b = np.maximum(edges[:-1], -centre), np.minimum(edges[1:], size - centre)
        return (values * np.maximum(b - a, 0.0)).sum(axis=1)


FILTER_PARAMETERS = {"tent": "radius", "gaussian": "stddev"}
FILTER_SPECS = "box, tent[=RADIUS], gaussian[=STDDEV]"  # --filter's values


def _fail(msg):
    raise VmlabError(f"--filter: {msg}")


def parse_filter(text, fail=_fail):
    """A --filter value, 'box', 'tent[=RADIUS]' or 'gaussian[=STDDEV]' (Mitsuba 3's parameters
    and defaults, the ranges of a scene's [film] rfilter), as its ReconstructionFilter; an error
    is fail(message), which raises."""
    if not isinstance(text, str):
        fail(f"expected a filter such as 'gaussian' or 'tent=1.5', got {text!r}")
    name, eq, value = text.strip().partition("=")
    if name not in FILTER_TYPES or (eq and name == "box"):
        fail(f"unknown filter {text!r}; allowed: {FILTER_SPECS}")
    if not eq:
        return ReconstructionFilter.make(name)
    param = FILTER_PARAMETERS[name]
    hi = MAX_FILTER_RADIUS if name == "tent" else MAX_FILTER_RADIUS / 4  # the reach is 4 stddev
    try:
        x = float(value)
    except ValueError:
        x = math.nan
    if not 0.0 < x <= hi:
        fail(f"{name}'s {param} must be a number in (0, {hi:g}], got {value!r}")
    return ReconstructionFilter.make(name, **{param: x})


# What the kernels read of a film's filter (engine/camerapass.py and engine/lightpass.py splat
# with it); None for the box, whose kernels are today's.
FilmFilter = namedtuple(
    "FilmFilter",
    [
        "table",  # (FILTER_RESOLUTION + 1,) ReconstructionFilter.table()
        "radius",  # pixels
        "scale",  # FILTER_RESOLUTION / radius: an offset's table entry is floor(|x| scale)
        "inv_x",  # (W,) 1 / F of each column (ReconstructionFilter.integrals)
        "inv_y",  # (H,) 1 / F of each row
    ],
)


def film_filter(rfilter, width, height):
    """The FilmFilter of a ReconstructionFilter on a film of width x height pixels; None for the
    box (or no filter)."""
    if rfilter is None or rfilter.type == "box":
        return None
    return FilmFilter(
        table=rfilter.table(),
        radius=float(rfilter.radius),
        scale=FILTER_RESOLUTION / rfilter.radius,
        inv_x=1.0 / rfilter.integrals(width),
        inv_y=1.0 / rfilter.integrals(height),
    )


def _oiio():
    import OpenImageIO as oiio

    return oiio


CHECKSUM = "sha256"  # metadata key: sha256 of the float32 pixels and channel names (pixel_digest)


def _by_name(data, names):
    """(sorted names, float32 pixels in that channel order): EXR stores channels sorted by name."""
    order = sorted(range(len(names)), key=lambda i: names[i])
    return [names[i] for i in order], np.ascontiguousarray(np.asarray(data, np.float32)[..., order])


def pixel_digest(data, names):
    """sha256 over the channel names and the float32 pixels, channels by name: what read_exr
    checks."""
    import hashlib

    names, data = _by_name(data, list(names))
    h = hashlib.sha256(",".join(names).encode())
    h.update(data.tobytes())
    return h.hexdigest()


def oiio_error(obj=None):
    """The pending error of an OpenImageIO object (or the global one) as one line. Its Python
    binding raises UnicodeDecodeError on a message quoting non-UTF-8 bytes of a damaged file."""
    from .guard import one_line

    oiio = _oiio()
    try:
        text = (obj if obj is not None else oiio).geterror()
    except UnicodeDecodeError:
        return "the image library's message quotes bytes that are not text (a damaged file)"
    return one_line(text) if text else ""


def _oiio_write(tmp, spec, data, kind):
    """Write `data` to `tmp` with OpenImageIO; raises unless the output object reports success."""
    oiio = _oiio()
    out = oiio.ImageOutput.create(
        kind.lower()
    )  # by format: the temporary name has no image extension
    if out is None:
        raise VmlabError(f"no {kind} writer: {oiio_error() or 'unknown format'}")
    if not out.open(tmp, spec):
        raise VmlabError(oiio_error(out) or oiio_error() or "cannot open the file")
    ok = out.write_image(data)
    closed = out.close()  # the last flush happens here
    err = oiio_error(out)  # the error of this output, not of some earlier call
    if not ok or not closed or err:
        raise VmlabError(err or "the write did not complete")


def _open_image(path):
    oiio = _oiio()
    oiio_error()  # clear an earlier call's pending global error: this file's is reported
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise VmlabError(f"{path}: cannot read image: {oiio_error() or 'unknown format'}")
    return inp


def image_attributes(path):
    """{name: value} of an image file's header (EXR `vmlab:...`, PNG `Software`), {} if none can
    be read."""
    try:
        inp = _open_image(path)
    except VmlabError:
        return {}
    try:
        return {a.name: a.value for a in inp.spec().extra_attribs}
    finally:
        inp.close()


def read_pixels(path):
    """(spec, float32 (H, W, C) array) of the image file at path; a one-line VmlabError naming it
    if unreadable. Every error channel is checked: some readers (JPEG) return pixels from a file
    cut short, filling what is missing, and report that only through has_error / geterror()."""
    inp = _open_image(path)
    try:
        spec = inp.spec()
        data = inp.read_image(format="float")
        err = oiio_error(inp) if inp.has_error or data is None else ""
    finally:
        inp.close()
    if data is None or err:
        raise VmlabError(f"{path}: image is truncated or corrupt ({err or 'no pixel data'})")
    data = np.asarray(data, np.float32)
    if data.size != spec.height * spec.width * spec.nchannels:
        raise VmlabError(
            f"{path}: image is truncated or corrupt ({data.size} values for "
            f"{spec.width}x{spec.height}x{spec.nchannels})"
        )
    return spec, data.reshape(spec.height, spec.width, spec.nchannels)


def write_exr(path, image, metadata=None, layers=None):
    """Write linear RGB (float32) with string metadata; `layers` {name: (H, W, 3)} become extra
    channels.

    Durable (vmlab/durable.py): the file is read back and compared before it replaces `path`, so a
    full disk or a failed flush can never leave a truncated image; its pixels carry a checksum."""
    from .durable import write_with

    oiio = _oiio()
    image = np.asarray(image, np.float32)
    h, w = image.shape[:2]
    names = ["R", "G", "B"]
    planes = [image.reshape(h, w, 3)]
    for lname, img in (layers or {}).items():
        names += [f"{lname}.R", f"{lname}.G", f"{lname}.B"]
        planes.append(np.asarray(img, np.float32).reshape(h, w, 3))
    data = np.ascontiguousarray(np.concatenate(planes, axis=2))
    spec = oiio.ImageSpec(w, h, len(names), "float")
    spec.channelnames = tuple(names)
    spec.attribute("compression", "zip")  # lossless: the read-back must equal what was written
    for k, v in (metadata or {}).items():
        spec.attribute(f"vmlab:{k}", str(v))
    spec.attribute(f"vmlab:{CHECKSUM}", pixel_digest(data, names))

    def verify(tmp):
        spec_back, back = read_pixels(tmp)
        want, got = _by_name(data, names), _by_name(back, list(spec_back.channelnames))
        if (
            want[0] != got[0]
            or want[1].shape != got[1].shape
            or not np.array_equal(want[1], got[1], equal_nan=True)
        ):
            raise VmlabError("the file read back differs from the image written")

    write_with(path, lambda tmp: _oiio_write(tmp, spec, data, "EXR"), verify)


def read_exr(path, with_layers=False, require_checksum=False):
    """(image (H, W, 3) float64, metadata dict[, layers dict]) from an EXR written by any tool.

    A file written by vmlab carries a checksum of its pixels, checked here: a damaged or altered
    file is refused naming it (also one without a checksum, with `require_checksum`)."""
    if not os.path.isfile(path):
        raise VmlabError(f"{path}: image not found")
    spec, data = read_pixels(path)
    names = list(spec.channelnames)
    meta = {
        a.name[len("vmlab:") :]: a.value for a in spec.extra_attribs if a.name.startswith("vmlab:")
    }
    stored = meta.pop(CHECKSUM, None)
    if stored is not None and stored != pixel_digest(data, names):
        raise VmlabError(f"{path}: image does not match its checksum (damaged or altered)")
    if stored is None and require_checksum:
        raise VmlabError(
            f"{path}: image carries no vmlab checksum (not written by vmlab, or by an old version)"
        )
    data = data.astype(np.float64)

    def rgb(prefix):
        idx = [names.index(prefix + c) if prefix + c in names else None for c in "RGB"]
        if None in idx:
            return None
        return data[:, :, idx]

    image = rgb("")
    if image is None:
        image = data[:, :, :3] if spec.nchannels >= 3 else np.repeat(data[:, :, :1], 3, axis=2)
    if not with_layers:
        return image, meta
    layers = {}
    for n in names:
        if n.endswith(".R"):
            img = rgb(n[:-1])
            if img is not None:
                layers[n[:-2]] = img
    return image, meta, layers


def to_srgb8(image, exposure=0.0):
    """8-bit sRGB preview of linear radiance scaled by 2^exposure."""
    x = np.clip(np.asarray(image, np.float64) * 2.0**exposure, 0.0, 1.0)
    x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (x * 255.0 + 0.5).astype(np.uint8)


def write_png(path, image, exposure=0.0):
    """8-bit sRGB preview, written durably like write_exr (read back and compared before the
    rename)."""
    from ._version import __version__
    from .durable import write_with

    oiio = _oiio()
    img = np.ascontiguousarray(to_srgb8(image, exposure))
    h, w = img.shape[:2]

    def verify(tmp):
        _, back = read_pixels(tmp)
        if back.shape != img.shape or not np.array_equal(np.rint(back * 255.0), img):
            raise VmlabError("the file read back differs from the image written")

    spec = oiio.ImageSpec(w, h, 3, "uint8")
    spec.attribute("Software", f"vmlab {__version__}")  # vmlab's own file (vmlab/outputs.py)
    write_with(path, lambda tmp: _oiio_write(tmp, spec, img, "PNG"), verify)
