"""Volumetric path tracing (vmlab/engine/volpath.py, docs/media.md "Volumetric path tracing"):
closed forms inside a bounded homogeneous medium, Mitsuba 3's `volpath` (scalar_rgb) on small
scenes with the block test of tests/stats.py, and the render entry's refusals.

Closed forms (camera at the centre of a null-bounded ball of radius R lit by a constant background
L = 1, so that every pixel has the same expectation): albedo 1 (a furnace: L everywhere, whatever
sigma_t, phase function or channel; it checks that the flight, phase, next-event, crossing and MIS
weights together conserve energy: dropping the shadow rays' transmittance, a weight that does not
sum to one, or a crossing into the wrong medium moves it) and albedo 0 (pure absorption:
exp(-sigma_c R) per channel; it checks the free-flight distances' coefficient in every channel).
"""

import math

import mitsuba_reference
import numpy as np
import pytest
from conftest import ALPHA
from stats import agreement_pvalue, batches, detectable_error

from vmlab.errors import VmlabError
from vmlab.render import Renderer
from vmlab.scene.format import build_scene
from vmlab.scene.mitsuba_vol import write_vol

needs_mitsuba = pytest.mark.skipif(
    not mitsuba_reference.available(),
    reason="Mitsuba 3 (pip install mitsuba, variant scalar_rgb) is not installed",
)

SIGMA = [0.5, 0.75, 1.0]


def ball_scene(albedo, phase="isotropic", camera=None, sigma=SIGMA):
    """A null-bounded ball of radius 1 at the origin filled with a homogeneous medium, the camera
    in it (at its centre unless `camera` moves it), lit by a constant background of radiance 1."""
    cam = {"position": [0, 0, 0], "look_at": [0, 0, -1], "up": [0, 1, 0], "fov": 60}
    cam.update(camera if camera is not None else {"medium": "m"})
    doc = {
        "camera": cam,
        "materials": {"white": {"type": "diffuse"}},
        "media": {"m": {"type": "homogeneous", "sigma_t": sigma, "albedo": albedo, "phase": phase}},
        "shapes": [{"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "interior": "m"}],
        "lights": [{"type": "background", "radiance": 1.0}],
    }
    return build_scene(doc, "ball.toml")


def _mean_and_se(scene, n_batches=8, per=4, res=8, max_length=64, seed=1):
    imgs = batches(scene, "pt", (res, res), n_batches, per, seed=seed, max_length=max_length)[0]
    m = imgs.mean(axis=(1, 2))  # (B, 3) batch means
    return m.mean(axis=0), m.std(axis=0, ddof=1) / math.sqrt(len(m))


def test_furnace_ball_of_albedo_one_returns_the_background():
    """Albedo 1, anisotropic HG and three different sigma_t: radiance 1 everywhere inside. The
    truncation at 64 segments loses less than 1e-6 (half the paths leave the unit ball between
    scatterings at these optical depths); 5 standard errors, the measured one 0.2-0.4 %."""
    mean, se = _mean_and_se(ball_scene([1.0, 1.0, 1.0], {"type": "hg", "g": 0.5}), per=64)
    assert np.all(np.abs(mean - 1.0) < 5.0 * se + 1e-9), (mean, se)
    assert np.all(se < 0.005), se  # the test's power: a 2.5 % error is caught


def test_absorbing_ball_attenuates_the_background_per_channel():
    """Albedo 0: a camera ray reaches the background with probability exp(-sigma_c R) in its
    channel c, and every channel's weight makes the expectation exp(-sigma R) per channel."""
    mean, se = _mean_and_se(ball_scene([0.0, 0.0, 0.0]), per=32)
    want = np.exp(-np.array(SIGMA))
    assert np.all(np.abs(mean - want) < 5.0 * se + 1e-9), (mean, want, se)
    assert np.all(se < 0.02 * want), se


def test_the_camera_outside_sees_the_ball_from_vacuum():
    """The camera outside the ball (in vacuum) looking through its centre: the crossing into the
    interior and back out, exp(-2 sigma R) for albedo 0 (every chord of a 1 degree view through
    the centre is within 0.01 % of 2 R)."""
    sigma = [0.2, 0.4, 0.8]
    camera = {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov": 1.0}
    mean, se = _mean_and_se(ball_scene(0.0, camera=camera, sigma=sigma), res=2, per=8)
    want = np.exp(-2.0 * np.array(sigma))
    assert np.all(np.abs(mean - want) < 5.0 * se + 1e-3), (mean, want, se)


def test_volpath_on_surfaces_agrees_with_the_engines_pt():
    """The point-lit reference box with its mirror and glass spheres and a null ball of clear medium
    (sigma_t 0) in view, rendered by volpath, against the box without the ball rendered by the
    engine's pt: the surface estimator, its MIS and roulette are the engine's, and the null
    crossings count no segment (max_length 4, so a crossing counted as one would darken the
    image by whole bounces). Stated power: a uniform error of 6 % (measured 4.4 %)."""
    import tomllib

    from vmlab.scene import resolve_scene_path

    with open(resolve_scene_path("cbox-glossy-spheres-point"), "rb") as f:
        doc = tomllib.load(f)
    plain = build_scene(doc, "cbox.toml")
    doc["media"] = {"clear": {"type": "homogeneous", "sigma_t": 0.0}}
    doc["shapes"].append(
        {"type": "sphere", "center": [0, 0, 0], "radius": 0.7, "interior": "clear"}
    )
    ball = build_scene(doc, "cbox-ball.toml")
    ref = batches(plain, "pt", (16, 16), 8, 64, seed=5, max_length=4)[0]
    imgs = batches(ball, "pt", (16, 16), 8, 64, seed=6, max_length=4)[0]
    p = agreement_pvalue(ref, imgs, block=8)
    assert p > ALPHA, f"volpath / pt mean - 1 = {imgs.mean() / ref.mean() - 1.0:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=8) < 0.06


def test_next_event_alone_agrees_with_both_techniques(tmp_path):
    """techniques nee alone (emission reached by direction sampling then has weight 0, and next
    events weight 1) renders what s0 + nee do, on the fog ball under a spherical light: the MIS
    weights of the two techniques sum to one. Stated power: 6 % (measured 3.5 %)."""
    scene = build_scene(fog_ball_sphere_light(tmp_path), "fog.toml")
    ref = batches(scene, "pt", (16, 16), 8, 64, seed=3, max_length=6)[0]
    imgs = batches(scene, "pt", (16, 16), 8, 64, seed=4, max_length=6, techniques=("nee",))[0]
    p = agreement_pvalue(ref, imgs, block=8)
    assert p > ALPHA, f"nee / s0+nee mean - 1 = {imgs.mean() / ref.mean() - 1.0:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=8) < 0.06


# --- Mitsuba 3's volpath ------------------------------------------------------------------------


def _medium_dict(spec, folder):
    """Mitsuba's medium for one of the test's media tables."""
    d = {"type": spec["type"]}
    phase = spec.get("phase", "isotropic")
    d["phase"] = {"type": "isotropic"} if phase == "isotropic" else dict(phase)
    albedo = spec.get("albedo", 0.75)
    d["albedo"] = {"type": "rgb", "value": albedo} if isinstance(albedo, list) else albedo
    if spec["type"] == "homogeneous":
        s = spec["sigma_t"]
        d["sigma_t"] = {"type": "rgb", "value": s} if isinstance(s, list) else s
        d["scale"] = spec.get("scale", 1.0)
    else:
        import mitsuba as mi

        grid = spec["sigma_t"]
        (scale,), (translate,) = [op.values() for op in grid["to_world"]]  # scale, then translate
        to_world = mi.ScalarTransform4f().translate(translate) @ mi.ScalarTransform4f().scale(scale)
        d["sigma_t"] = {
            "type": "gridvolume",
            "filename": str(folder / grid["file"]),
            "to_world": to_world,
        }
        d["scale"] = spec.get("scale", 1.0)
    d["sample_emitters"] = spec.get("sample_emitters", True)
    return d


def mitsuba_volpath(doc, scene, res, n_batches, spp, max_length, folder):
    """(B, H, W, 3) batches of Mitsuba 3's volpath on the test scene `doc` (built as `scene`):
    mitsuba_reference's scene with the media added (they bound spheres only here)."""
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    d = mitsuba_reference.mitsuba_dict(scene, res, res, spp, max_length, str(folder))
    d["integrator"] = {"type": "volpath", "max_depth": int(max_length)}
    names = list(doc["media"])
    for name in names:
        d["medium-" + name] = _medium_dict(doc["media"][name], folder)
    ref = lambda m: {"type": "ref", "id": "medium-" + names[m]}  # noqa: E731
    media = scene.media
    for k in range(len(scene.arrays.sph)):
        sphere = d[f"sphere-{k}"]
        if media.sph_interior[k] >= 0:
            sphere["interior"] = ref(media.sph_interior[k])
        if media.sph_exterior[k] >= 0:
            sphere["exterior"] = ref(media.sph_exterior[k])
        if scene.arrays.sph_mat[k] == media.null_material[0]:
            sphere["bsdf"] = {"type": "null"}
    if media.camera_medium[0] >= 0:
        d["sensor"]["medium"] = ref(media.camera_medium[0])
    loaded = mi.load_dict(d)
    return np.array(
        [np.array(mi.render(loaded, seed=b, spp=spp), dtype=np.float64) for b in range(n_batches)]
    )


FLOOR = {
    "type": "triangles",
    "vertices": [[-3, -1, -3], [3, -1, -3], [3, -1, 3], [-3, -1, 3]],
    "triangles": [[0, 2, 1], [0, 3, 2]],
    "material": "white",
}
CAMERA = {"position": [0, 0.3, 3.5], "look_at": [0, -0.2, 0], "up": [0, 1, 0], "fov": 45}


def fog_ball(folder):
    """A null-bounded ball of anisotropic fog over a diffuse floor, lit by a point light."""
    return {
        "camera": dict(CAMERA),
        "materials": {"white": {"type": "diffuse", "albedo": 0.7}},
        "media": {
            "fog": {
                "type": "homogeneous",
                "sigma_t": [0.5, 0.75, 1.0],  # Mitsuba reads an rgb sigma_t as a reflectance
                "scale": 1.6,
                "albedo": [0.9, 0.8, 0.7],
                "phase": {"type": "hg", "g": 0.4},
            }
        },
        "shapes": [
            FLOOR,
            {"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "interior": "fog"},
        ],
        "lights": [{"type": "point", "position": [0.5, 2.0, 1.0], "intensity": 6.0}],
    }


def fog_ball_sphere_light(folder):
    """fog_ball lit by a small spherical light instead, next to the ball: the light is reached by
    phase sampling across the null boundary, where MIS takes its cone's density from the last
    medium vertex."""
    doc = fog_ball(folder)
    doc["materials"]["black"] = {"type": "black"}
    light = {"type": "sphere", "center": [0.6, 2.2, 0.0], "radius": 0.4, "material": "black"}
    doc["shapes"].append(dict(light, emission=[8.0, 8.0, 8.0]))  # out of view
    doc["lights"] = []
    return doc


def fog_ball_without_emitter_sampling(folder):
    """fog_ball_sphere_light with the medium's sample_emitters false (and a larger light, still
    out of view): medium vertices make no next-event estimate, and emission reached from them
    counts whole (Mitsuba's specular_chain)."""
    doc = fog_ball_sphere_light(folder)
    doc["media"]["fog"]["sample_emitters"] = False
    doc["shapes"][-1].update(center=[0.6, 2.6, 0.0], radius=0.8, emission=[2.0, 2.0, 2.0])
    return doc


def glass_ink(folder):
    """A glass ball filled with a scattering medium on a diffuse floor under a constant sky (which
    reaches the medium through the glass by BSDF sampling only)."""
    return {
        "camera": dict(CAMERA),
        "materials": {"white": {"type": "diffuse", "albedo": 0.7}, "glass": {"type": "glass"}},
        "media": {
            "ink": {"type": "homogeneous", "sigma_t": 0.8, "scale": 2.5, "albedo": [0.95, 0.7, 0.4]}
        },
        "shapes": [
            FLOOR,
            {
                "type": "sphere",
                "center": [0, 0, 0],
                "radius": 0.8,
                "material": "glass",
                "interior": "ink",
            },
        ],
        "lights": [{"type": "background", "radiance": 1.0}],
    }


def camera_in_fog(folder):
    """The camera inside unbounded thin fog (every ray scatters eventually), a diffuse ball on the
    floor lit by a small spherical light (a point light in the fog would give the medium's
    next-event estimates infinite variance: 1 / d^2 near it)."""
    return {
        "camera": dict(CAMERA, medium="fog"),
        "materials": {"white": {"type": "diffuse", "albedo": 0.7}, "black": {"type": "black"}},
        "media": {"fog": {"type": "homogeneous", "sigma_t": [0.15, 0.25, 0.35], "albedo": 0.8}},
        "shapes": [
            FLOOR,
            {"type": "sphere", "center": [0, -0.4, 0], "radius": 0.6, "material": "white"},
            {
                "type": "sphere",
                "center": [0.5, 1.5, 1.0],
                "radius": 0.25,
                "material": "black",
                "emission": [8.0, 8.0, 8.0],
            },
        ],
        "lights": [],
    }


def smoke_grid(folder):
    """A heterogeneous medium, a 6^3 random grid (trilinear) placed in [-0.9, 0.9]^3 inside a
    null ball of radius 1.6, over the floor under a point light."""
    rng = np.random.default_rng(5)
    write_vol(str(folder / "smoke.vol"), rng.uniform(0.0, 3.0, (6, 6, 6, 1)))
    return {
        "camera": dict(CAMERA, position=[0, 0.3, 4.5]),
        "materials": {"white": {"type": "diffuse", "albedo": 0.7}},
        "media": {
            "smoke": {
                "type": "heterogeneous",
                "sigma_t": {
                    "type": "gridvolume",
                    "file": "smoke.vol",
                    "to_world": [{"scale": 1.8}, {"translate": [-0.9, -0.9, -0.9]}],
                },
                "albedo": 0.8,
                "scale": 1.0,
                "phase": {"type": "hg", "g": -0.3},
            }
        },
        "shapes": [
            FLOOR,
            {"type": "sphere", "center": [0, 0, 0], "radius": 1.6, "interior": "smoke"},
        ],
        "lights": [{"type": "point", "position": [0.5, 2.5, 1.0], "intensity": 10.0}],
    }


# name: (doc builder, claim: the smallest uniform relative error rejected with probability 0.95)
CASES = {
    "fog-ball": (fog_ball, 0.04),  # measured 0.020 (16x16, 8 batches of 64 spp)
    "fog-ball-sphere-light": (fog_ball_sphere_light, 0.06),  # 0.033
    # 256 spp (SPP_OF): only phase sampling lights the fog
    "fog-ball-no-emitter-sampling": (fog_ball_without_emitter_sampling, 0.15),
    "glass-ink": (glass_ink, 0.03),  # 0.010
    "camera-in-fog": (camera_in_fog, 0.08),  # 0.045
    "smoke-grid": (smoke_grid, 0.04),  # 0.018
}
RES, B, SPP, MAX_LEN, BLOCK = 16, 8, 64, 6, 8
SPP_OF = {"fog-ball-no-emitter-sampling": 256}


@needs_mitsuba
@pytest.mark.parametrize("case", list(CASES))
def test_volpath_agrees_with_mitsuba(case, tmp_path):
    make, claim = CASES[case]
    doc = make(tmp_path)
    scene = build_scene(doc, str(tmp_path / f"{case}.toml"))
    spp = SPP_OF.get(case, SPP)
    ref = mitsuba_volpath(doc, scene, RES, B, spp, MAX_LEN, tmp_path)
    imgs = batches(scene, "pt", (RES, RES), B, spp, seed=3, max_length=MAX_LEN)[0]
    p = agreement_pvalue(ref, imgs, block=BLOCK)
    rel = imgs.mean() / ref.mean() - 1.0
    assert p > ALPHA, f"{case}: vmlab / Mitsuba mean - 1 = {rel:+.4f}, p = {p:.2e}"
    assert detectable_error(ref, imgs, block=BLOCK) < claim


# --- the render entry -----------------------------------------------------------------------------


@pytest.mark.parametrize("algorithm", ["bpt", "vcm", "lt", "ppm", "bpm", "sppm", "el"])
def test_other_algorithms_refuse_media(algorithm):
    with pytest.raises(VmlabError, match=rf"algorithm '{algorithm}' .*use --algorithm pt"):
        Renderer(ball_scene(0.5), algorithm=algorithm, resolution=(4, 4))


def test_pt_with_media_refuses_the_full_mis():
    with pytest.raises(VmlabError, match="--mis must be power or balance"):
        Renderer(ball_scene(0.5), algorithm="pt", resolution=(4, 4), mis="correlation")
