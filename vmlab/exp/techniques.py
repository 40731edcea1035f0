"""The technique-images step ([technique_images]): one render per (scene, method) with
per-technique layers (weighted, unweighted, variance over iterations). It owns

    RUN/techniques/SCENE/METHOD.exr   the image and its layers
    RUN/techniques/SCENE/METHOD.png   their pyramid figure (the report shows them)

One that is there and intact is kept.
"""

import os

from ..errors import VmlabError
from ..film import write_exr
from ..techfig import technique_figure
from . import records
from .rundir import technique_image


def technique_images(run, factory):
    cfg, say = run.cfg, run.say
    ti = cfg.technique_images
    if ti is None:
        return
    for s in cfg.scenes:
        for m in cfg.methods:
            path = technique_image(run.out, s.key, m.name)
            if records.exr_intact(path):
                continue
            try:
                r = factory(
                    s.spec,
                    algorithm=m.algorithm,
                    resolution=cfg.resolution,
                    seed=cfg.seed,
                    technique_layers=ti.max_length,
                    **{k: v for k, v in m.render_kwargs().items() if k != "algorithm"},
                )
            except VmlabError as e:  # e.g. sequential algorithms keep no per-technique layers
                say(f"technique images: {s.key} {m.name}: skipped ({e})")
                continue
            say(f"technique images: {s.key} {m.name}, {ti.iterations} iterations")
            r.run(iterations=ti.iterations, progress=False)
            layers = r.layer_images()
            os.makedirs(os.path.dirname(path), exist_ok=True)
            write_exr(
                path,
                r.image(),
                dict(
                    r.metadata(),
                    layers="per-technique: NAME.weighted / NAME.unweighted / "
                    "NAME.variance (over iterations); pixel.variance, techniques.variance",
                ),
                layers=layers,
            )
            technique_figure(
                os.path.splitext(path)[0] + ".png",
                layers,
                ti.max_length,
                cfg.plots.exposure,
                title=f"{s.key}, {m.name}, {ti.iterations} iterations",
            )
