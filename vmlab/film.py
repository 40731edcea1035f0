"""Film: float64 accumulation of per-pixel sums, per-technique layers, EXR/PNG output.

A `Film` holds sums over a range of iterations, so films from chunks rendered
anywhere add up (`Film.merge`) to the film of the whole range.
"""

import os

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
