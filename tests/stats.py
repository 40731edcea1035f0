"""Statistical comparison of renders: block means over independent batches, Welch t-tests, Sidak
correction."""

import numpy as np
from scipy import stats

from vmlab.render import Renderer


def batches(scene, algorithm, resolution, n_batches, per_batch, seed=0, layers=False, **options):
    """(images (B, H, W, 3), layer dict name -> (B, H, W, 3) or None): B independent batch means.

    Batch b renders iterations b*per_batch+1 .. (b+1)*per_batch, so batches are independent."""
    r = Renderer(scene, algorithm=algorithm, resolution=resolution, seed=seed, **options)
    imgs, lay = [], {}
    for b in range(n_batches):
        f = r.render_chunk(1 + b * per_batch, per_batch)
        imgs.append(f.image())
        if layers:
            for k, v in f.layer_images().items():
                lay.setdefault(k, []).append(v)
    return np.array(imgs), ({k: np.array(v) for k, v in lay.items()} if layers else None)


def block_means(imgs, block):
    """(B, H, W, 3) -> (B, H/block * W/block * 3) block means."""
    b, h, w, c = imgs.shape
    x = imgs.reshape(b, h // block, block, w // block, block, c).mean(axis=(2, 4))
    return x.reshape(b, -1)


def agreement_pvalue(a, b, block=4, mask=None):
    """Smallest Sidak-corrected p-value of per-block Welch t-tests between batch sets a and b.

    Blocks where both estimates have zero variance and equal means are skipped (e.g. black
    regions); `mask` (boolean over blocks) restricts the test to blocks where both pdfs are
    non-zero."""
    ma, mb = block_means(a, block), block_means(b, block)
    va, vb = ma.var(axis=0, ddof=1) / len(ma), mb.var(axis=0, ddof=1) / len(mb)
    da, db = ma.mean(axis=0), mb.mean(axis=0)
    keep = (va + vb) > 0
    if mask is not None:
        keep &= mask
    if not keep.any():
        return 1.0
    se = np.sqrt(va[keep] + vb[keep])
    t = (da[keep] - db[keep]) / se
    # Welch-Satterthwaite degrees of freedom
    na, nb_ = len(ma), len(mb)
    dof = (va[keep] + vb[keep]) ** 2 / (
        va[keep] ** 2 / (na - 1) + vb[keep] ** 2 / (nb_ - 1) + 1e-300
    )
    p = 2 * stats.t.sf(np.abs(t), dof)
    p_blocks = 1 - (1 - p.min()) ** len(p)  # Sidak over the blocks: local errors
    # the whole (masked) image's mean: a small uniform error that no single block reveals
    sel = mask if mask is not None else slice(None)
    ga, gb = ma[:, sel].mean(axis=1), mb[:, sel].mean(axis=1)
    p_mean = stats.ttest_ind(ga, gb, equal_var=False).pvalue if (ga.var() + gb.var()) > 0 else 1.0
    return float(min(1.0, 2 * min(p_blocks, p_mean)))  # Bonferroni over the two


def mean_and_error(imgs):
    """Image-mean radiance per channel and its standard error over batches."""
    m = imgs.mean(axis=(1, 2))  # (B, 3)
    return m.mean(axis=0), m.std(axis=0, ddof=1) / np.sqrt(len(m))


def detectable_error(a, b, block=4, mask=None, power=0.95):
    """The smallest uniform relative error of b that agreement_pvalue(a, b) rejects at ALPHA
    with probability >= power.

    agreement_pvalue rejects when its whole-image Welch test alone has p < ALPHA / 2 (its
    Bonferroni factor 2), so a shift d of b's image mean is caught with probability `power`
    once d >= (t_{ALPHA/4} + t_{1-power}) se (one-sided normal tail of the shifted statistic;
    the per-block tests only add power). Returned as d / mean(a)."""
    from conftest import ALPHA

    ma, mb = block_means(a, block), block_means(b, block)
    sel = mask if mask is not None else slice(None)
    ga, gb = ma[:, sel].mean(axis=1), mb[:, sel].mean(axis=1)
    va, vb = ga.var(ddof=1) / len(ga), gb.var(ddof=1) / len(gb)
    dof = (va + vb) ** 2 / (va**2 / (len(ga) - 1) + vb**2 / (len(gb) - 1) + 1e-300)
    se = np.sqrt(va + vb)
    return float((stats.t.isf(ALPHA / 4, dof) + stats.t.isf(1 - power, dof)) * se / abs(ga.mean()))
