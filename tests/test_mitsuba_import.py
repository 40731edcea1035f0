"""Mitsuba XML scenes written by the project, rendered by vmlab (through the importer) and by
Mitsuba 3 itself (`mi.load_file`, scalar_rgb), agree within statistical error.

Same comparison as tests/test_mitsuba.py (tests/stats.py: 16x16-pixel blocks per channel and the
image mean, Welch tests, Sidak and Bonferroni corrected, significance ALPHA), on B independent
batches of each renderer. This checks the importer end to end: Mitsuba's own reading of the file
(its camera frame, fov_axis, mirrored sensor transform, primitives, emitters, twosided BSDFs)
against vmlab's. asym.xml (3.x dialect, point light, mirror ball) is compared with pt only: the
point light's caustic through the mirror is out of reach of Mitsuba's path tracer and of vmlab's
pt alike, but bpt and vcm render it. asym-v06.xml (0.6 dialect) is rendered by vmlab, its 3.x twin
asym-mirror.xml by Mitsuba (Mitsuba 3 does not read 0.x files), with pt and vcm. The stated power
(CLAIM: the smallest uniform relative error rejected with probability 0.95) is checked too.
"""

import os

import mitsuba_reference
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

pytestmark = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "xml")
B, PER, SPP, BLOCK = 8, 64, 64, 16
CASES = {  # vmlab's file, Mitsuba's file, algorithms, claim
    "asym": ("asym.xml", "asym.xml", ("pt",), 0.03),
    "asym-v06": ("asym-v06.xml", "asym-mirror.xml", ("pt", "vcm"), 0.03),
}
_REF = {}


def reference(case):
    if case not in _REF:
        import mitsuba as mi
        import numpy as np

        mi.set_variant("scalar_rgb")
        scene = mi.load_file(os.path.join(DATA, CASES[case][1]))
        _REF[case] = np.array(
            [np.array(mi.render(scene, seed=b, spp=SPP), dtype=np.float64) for b in range(B)]
        )
    return _REF[case]


@pytest.mark.full
@pytest.mark.parametrize("case, algorithm", [(c, a) for c, v in CASES.items() for a in v[2]])
def test_imported_scene_agrees_with_mitsuba(case, algorithm):
    ref = reference(case)
    imgs = batches(os.path.join(DATA, CASES[case][0]), algorithm, None, B, PER, seed=5)[0]
    assert (
        imgs.shape == ref.shape == (B, 32, 48, 3)
    )  # the film size (and max_depth) come from the XML
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{case} {algorithm}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < CASES[case][3]


def test_a_mirrored_image_is_rejected():
    """The comparison sees a camera convention error: vmlab's image flipped left-right fails."""
    ref = reference("asym")
    imgs = batches(os.path.join(DATA, "asym.xml"), "pt", None, B, PER, seed=6)[0]
    assert agreement_pvalue(ref, imgs, block=BLOCK) > ALPHA
    assert agreement_pvalue(ref, imgs[:, :, ::-1], block=BLOCK) < ALPHA
