"""Every technique estimates the same path-length images on glossy microfacet surfaces.

The furnace of test_analytic (an emitting icosphere seen from inside) with its walls a rough
plastic (GGX, diffuse base) or a rough conductor (Beckmann, Cu): both lobes are non-delta with
pdfs non-zero in every direction, so every unweighted technique image (s = 0, next-event, the
connections, light tracing, and merging at each camera vertex) estimates the same image for
each path length k. A wrong forward or reverse pdf leaves the MIS-weighted sum unbiased only by
luck but shows here, in the technique whose pdf it is; a wrong adjoint f shows in those that
evaluate the BSDF at light vertices (connections, light tracing). Per-block Welch tests at ALPHA
(tests/stats.py), as tests/test_agreement.py does for the diffuse furnace. (A rough glass sphere
in the furnace was tried: its unweighted light-tracing and connection images are too heavy-tailed
at these sample counts for a Welch test; refraction on light paths is checked against Mitsuba
by bpt and vcm in test_mitsuba.py instead.)"""

import pytest
import trimesh
from conftest import ALPHA
from stats import agreement_pvalue, batches

from vmlab.scene.format import build_scene

WALLS = {
    "roughplastic": {
        "type": "roughplastic",
        "distribution": "ggx",
        "alpha": 0.3,
        "diffuse_reflectance": 0.5,
    },
    "roughconductor": {"type": "roughconductor", "material": "Cu", "alpha": 0.3},
}


def glossy_furnace(material):
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    return build_scene(
        {
            "camera": {
                "position": [0.0, 0.0, 0.0],
                "forward": [0.0, 1.0, 0.0],
                "up": [0.0, 0.0, 1.0],
                "fov": 60.0,
            },
            "materials": {"wall": WALLS[material]},
            "shapes": [
                {
                    "type": "triangles",
                    "vertices": m.vertices.tolist(),
                    "triangles": m.faces[:, ::-1].tolist(),
                    "material": "wall",
                    "emission": [1.0, 1.0, 1.0],
                }
            ],
        },
        f"glossy-furnace-{material}",
    )


@pytest.mark.parametrize("material", list(WALLS))
@pytest.mark.parametrize("algorithm", ["bpt", "vcm"])
def test_unweighted_techniques_agree_on_glossy_walls(material, algorithm):
    imgs, layers = batches(
        glossy_furnace(material),
        algorithm,
        16,
        12,
        4,
        seed=7,
        max_length=4,
        technique_layers=3,
        layers=True,
        radius_factor=0.1,
        schedule="constant",
    )
    for k in (2, 3):
        ref = layers[f"k{k}.s1t{k}.unweighted"]
        assert ref.mean() > 0.02
        names = [f"k{k}.s{s}t{k + 1 - s}.unweighted" for s in range(k + 1) if s != 1]
        if algorithm == "vcm":
            names += [f"k{k}.merge_t{t}.unweighted" for t in range(2, k + 1)]
        for name in names:
            p = agreement_pvalue(ref, layers[name])
            assert p > ALPHA, (
                f"{material} {algorithm}: unweighted {name} disagrees with k{k}.s1t{k}: p = {p:.2e}"
            )
