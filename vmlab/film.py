"""Film: float64 accumulation of per-pixel sums, per-technique layers, EXR/PNG output.

A `Film` holds sums over a range of iterations, so films from chunks rendered
anywhere add up (`Film.merge`) to the film of the whole range.
"""
import os

import numpy as np

from .errors import VmlabError


class Film:
    def __init__(self, width, height, layer_names=()):
        self.width, self.height = width, height
        self.sum = np.zeros((height * width, 3))
        self.layer_names = list(layer_names)
        # (layers, 2 [weighted, unweighted], pixels, 3)
        self.layers = np.zeros((len(self.layer_names), 2, height * width, 3)) if self.layer_names else \
            np.zeros((0, 2, 1, 3))
        self.iterations = 0

    def merge(self, other):
        if (other.width, other.height) != (self.width, self.height) or other.layer_names != self.layer_names:
            raise ValueError("cannot merge films of different shapes or layers")
        self.sum += other.sum
        if self.layer_names:
            self.layers += other.layers
        self.iterations += other.iterations
        return self

    def image(self):
        """(H, W, 3) mean radiance over the accumulated iterations."""
        n = max(self.iterations, 1)
        return (self.sum / n).reshape(self.height, self.width, 3)

    def layer_images(self):
        """{name: (H, W, 3)} mean per-technique images: 'NAME.weighted' and 'NAME.unweighted'."""
        n = max(self.iterations, 1)
        out = {}
        for i, name in enumerate(self.layer_names):
            out[name + ".weighted"] = (self.layers[i, 0] / n).reshape(self.height, self.width, 3)
            out[name + ".unweighted"] = (self.layers[i, 1] / n).reshape(self.height, self.width, 3)
        return out


def _oiio():
    import OpenImageIO as oiio

    return oiio


def write_exr(path, image, metadata=None, layers=None):
    """Write linear RGB (float32) with string metadata; `layers` {name: (H, W, 3)} become extra channels."""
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
    spec.attribute("compression", "zip")
    for k, v in (metadata or {}).items():
        spec.attribute(f"vmlab:{k}", str(v))
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = path + ".tmp.exr"
    out = oiio.ImageOutput.create(tmp)
    if out is None or not out.open(tmp, spec):
        raise VmlabError(f"{path}: cannot write EXR: {oiio.geterror()}")
    ok = out.write_image(data)
    out.close()
    if not ok:
        raise VmlabError(f"{path}: cannot write EXR: {oiio.geterror()}")
    os.replace(tmp, path)  # never leave a half-written image behind


def read_exr(path, with_layers=False):
    """(image (H, W, 3) float64, metadata dict[, layers dict]) from an EXR written by any tool."""
    oiio = _oiio()
    if not os.path.isfile(path):
        raise VmlabError(f"{path}: image not found")
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise VmlabError(f"{path}: cannot read image: {oiio.geterror()}")
    spec = inp.spec()
    data = inp.read_image(format="float")
    inp.close()
    data = np.asarray(data, np.float64).reshape(spec.height, spec.width, spec.nchannels)
    names = list(spec.channelnames)
    meta = {a.name[len("vmlab:"):]: a.value for a in spec.extra_attribs if a.name.startswith("vmlab:")}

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
    x = np.clip(np.asarray(image, np.float64) * 2.0 ** exposure, 0.0, 1.0)
    x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (x * 255.0 + 0.5).astype(np.uint8)


def write_png(path, image, exposure=0.0):
    oiio = _oiio()
    img = to_srgb8(image, exposure)
    h, w = img.shape[:2]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    out = oiio.ImageOutput.create(path)
    if out is None or not out.open(path, oiio.ImageSpec(w, h, 3, "uint8")):
        raise VmlabError(f"{path}: cannot write PNG: {oiio.geterror()}")
    out.write_image(np.ascontiguousarray(img))
    out.close()

