"""Error metrics of an image against a reference, over the whole image or a rectangular mask.

With I the image, R the reference, both (H, W, 3), and the mean taken over the pixels of the
mask and the three channels:

    MSE    = mean (I - R)^2
    relMSE = mean (I - R)^2 / (R^2 + eps)        (eps = metrics.rel_epsilon, default 0.01)
    RMSE   = sqrt(MSE)
    mean difference = mean (I - R)               (signed: > 0 means I is brighter)
"""

import math

import numpy as np

from ..errors import VmlabError
from ..film import read_exr
from .clock import column as time_column

METRICS = ("mse", "relmse", "rmse")


def crop(image, rect):
    """The pixels of `rect` = (x0, y0, x1, y1) (x1, y1 exclusive, row 0 = top); None = all."""
    image = np.asarray(image)
    if rect is None:
        return image
    x0, y0, x1, y1 = rect
    return image[y0:y1, x0:x1]


def errors(image, reference, rect=None, rel_epsilon=0.01):
    """{'mse', 'relmse', 'rmse', 'mean_difference'} of `image` against `reference`."""
    a = np.asarray(image, np.float64)
    b = np.asarray(reference, np.float64)
    if a.shape != b.shape:
        raise VmlabError(
            f"images differ in size: {a.shape[1]}x{a.shape[0]} against {b.shape[1]}x{b.shape[0]}"
        )
    a, b = crop(a, rect), crop(b, rect)
    if a.size == 0:
        raise VmlabError(f"mask {rect} holds no pixels")
    d = a - b
    mse = float(np.mean(d * d))
    return dict(
        mse=mse,
        relmse=float(np.mean(d * d / (b * b + rel_epsilon))),
        rmse=math.sqrt(mse),
        mean_difference=float(np.mean(d)),
    )


def image_metrics(image, reference, masks=(), rel_epsilon=0.01):
    """Flat {column: value}: mse, relmse, rmse over the whole image, then mse_NAME, ... per mask."""
    out = {}
    for name, rect in [("all", None)] + [(m.name, m.rect) for m in masks]:
        e = errors(image, reference, rect, rel_epsilon)
        for k in METRICS:
            out[column(k, name)] = e[k]
    return out


def column(metric, mask="all"):
    return metric if mask in (None, "all") else f"{metric}_{mask}"


def efficiency(mse, seconds):
    """Relative efficiency 1 / (MSE x render time) (Veach 1997, Sec. 2.5: 1 / (variance x time),
    with the MSE for a consistent estimator's variance): higher is better, and at equal time its
    ranking is the MSE's. None where it is undefined (no error or no time measured)."""
    if mse is None or seconds is None or not (mse > 0 and seconds > 0):
        return None
    return 1.0 / (mse * seconds)


def add_efficiency(row, mask_names=(), basis="cpu"):
    """Set row's efficiency columns (whole image and each mask) from its MSE columns and its render
    seconds on `basis` (cpu_s or time_s, clock.py)."""
    seconds = row.get(time_column(basis))
    for name in ["all"] + list(mask_names):
        row[column("efficiency", name)] = efficiency(row.get(column("mse", name)), seconds)
    return row


def noise_floor(variance, rect=None):
    """Expected MSE contributed by the reference's own noise: the mean per-pixel variance of its
    mean."""
    if variance is None:
        return None
    return float(np.mean(crop(np.asarray(variance, np.float64), rect)))


def parse_rect(text, what="--mask"):
    """'x0,y0,x1,y1' -> (x0, y0, x1, y1) ints."""
    try:
        vals = tuple(int(v) for v in str(text).split(","))
    except ValueError:
        vals = ()
    if len(vals) != 4 or vals[0] >= vals[2] or vals[1] >= vals[3] or min(vals) < 0:
        raise VmlabError(
            f"{what}: expected x0,y0,x1,y1 in pixels with x0 < x1 and y0 < y1 (x1, y1 exclusive), "
            f"got {text!r}"
        )
    return vals


def compare(a, b, mask=None, rel_epsilon=0.01):
    """MSE, relMSE, RMSE and mean difference of image `a` against reference `b`.

    `a` and `b` are EXR paths or (H, W, 3) arrays; `mask` is None, (x0, y0, x1, y1) in pixels
    (x1, y1 exclusive) or the string 'x0,y0,x1,y1'. relMSE divides by b^2 + rel_epsilon.
    """
    imgs = []
    for x in (a, b):
        if isinstance(x, np.ndarray):
            imgs.append(x)
        else:
            imgs.append(read_exr(x)[0])
    if isinstance(mask, str):
        mask = parse_rect(mask)
    if mask is not None:
        h, w = imgs[1].shape[:2]
        x0, y0, x1, y1 = mask
        if x1 > w or y1 > h:
            raise VmlabError(f"--mask: {mask} reaches outside the {w}x{h} image")
    out = errors(imgs[0], imgs[1], mask, rel_epsilon)
    out["pixels"] = int(np.prod(crop(imgs[1], mask).shape[:2]))
    return out
