"""The per-technique pyramid figure: rows are path lengths k, columns the techniques that build
them."""


def technique_figure(path, layers, layer_max, exposure=0.0, title=None):
    """PNG of the weighted (left block) and unweighted (middle block) technique images, and where
    the layers have variances, a right block of each weighted contribution's standard deviation over
    the iterations (the square root of NAME.variance, so it reads in the images' units and
    exposure).

    Row k holds, left to right, s = 0..k (t = k + 1 - s) and then merges at camera vertex t = 2..k.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .film import to_srgb8

    cols = 2 * layer_max
    kinds = ["weighted", "unweighted"] + (
        ["variance"] if any(n.endswith(".variance") for n in layers) else []
    )
    blocks = len(kinds)
    fig, axes = plt.subplots(
        layer_max,
        blocks * cols,
        figsize=(1.3 * blocks * cols, 1.4 * layer_max + 0.6),
        squeeze=False,
    )
    for ax in axes.flat:
        ax.axis("off")
    for b, kind in enumerate(kinds):
        offset = b * cols
        for k in range(1, layer_max + 1):
            names = [f"k{k}.s{s}t{k + 1 - s}" for s in range(k + 1)] + [
                f"k{k}.merge_t{t}" for t in range(2, k + 1)
            ]
            for c, name in enumerate(names):
                img = layers.get(f"{name}.{kind}")
                if img is None:
                    continue
                ax = axes[k - 1, offset + c]
                ax.imshow(
                    to_srgb8(np.sqrt(img) if kind == "variance" else img, exposure),
                    interpolation="nearest",
                )
                label = name.split(".", 1)[1].replace("merge_", "m ")
                ax.set_title(f"{label}", fontsize=7)
        label = "std. dev. over iterations" if kind == "variance" else kind
        axes[0, offset].text(
            0, -0.45, label, transform=axes[0, offset].transAxes, fontsize=9, weight="bold"
        )
    for k in range(1, layer_max + 1):
        axes[k - 1, 0].text(
            -0.15,
            0.5,
            f"k={k}",
            transform=axes[k - 1, 0].transAxes,
            fontsize=8,
            ha="right",
            va="center",
        )
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    import io

    from .durable import write_bytes

    buf = io.BytesIO()
    from ._version import __version__

    # the Software text marks vmlab's own file (vmlab/outputs.py)
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": f"vmlab {__version__}"})
    plt.close(fig)
    write_bytes(path, buf.getvalue())
    return path
