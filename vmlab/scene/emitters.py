"""[[lights]] -> point, spot, directional, constant (background) and envmap lights.

Names, parameters and defaults are Mitsuba 3's (docs/scene-format.md lists them); every entry
takes Mitsuba's emitter `scale` (default 1), which multiplies what it emits.
"""

import os

import numpy as np

from ..kernels.texture import read_rgb
from .transform import parse_transform

LIGHT_KEYS = {
    "point": {"position", "intensity", "scale", "to_world"},
    "spot": {
        "position",
        "direction",
        "look_at",
        "to_world",
        "intensity",
        "cutoff_angle",
        "beam_width",
        "scale",
    },
    "directional": {"direction", "irradiance", "scale", "to_world"},
    "background": {"radiance", "scale"},
    "constant": {"radiance", "scale"},
    "envmap": {"filename", "scale", "to_world"},
}
REQUIRED = {
    "point": ("intensity",),
    "spot": ("intensity",),
    "directional": ("irradiance",),
    "background": ("radiance",),
    "constant": ("radiance",),
    "envmap": ("filename",),
}
IMAGE_EXTENSIONS = (".exr", ".hdr", ".png", ".jpg", ".jpeg", ".pfm", ".tif", ".tiff")


def parse_lights(c, doc, file="<scene>"):
    """(point, directional, background, others): lists of (position, intensity) and (direction,
    irradiance), the constant radiance or None, and dicts for spot and envmap lights (scene.Scene),
    every value already multiplied by its `scale`."""
    point, directional, background, others = [], [], None, []
    lights = doc.get("lights", [])
    if not isinstance(lights, list):
        c.fail("lights", "expected an array of tables [[lights]]")
    environment = None
    for i, light in enumerate(lights):
        key = f"lights[{i}]"
        t = c.choice(light, key, list(LIGHT_KEYS))
        c.check_keys(light, LIGHT_KEYS[t], key, required=REQUIRED[t])
        scale = c.number(light.get("scale", 1.0), f"{key}.scale", lo=0)
        m = (
            parse_transform(c, light["to_world"], f"{key}.to_world")
            if "to_world" in light
            else None
        )
        if t == "point":
            if "position" in light and m is not None:
                c.fail(key, "give 'position' or 'to_world', not both")
            pos = (
                c.vec3(light["position"], f"{key}.position")
                if "position" in light
                else (m[:3, 3] if m is not None else np.zeros(3))
            )  # Mitsuba: the origin by default
            point.append((pos, scale * c.vec3(light["intensity"], f"{key}.intensity", nonneg=True)))
        elif t == "directional":
            if "direction" in light and m is not None:
                c.fail(key, "give 'direction' or 'to_world', not both")
            if "direction" in light:
                d = c.vec3(light["direction"], f"{key}.direction", nonzero=True)
            elif m is not None:
                d = m[:3, 2]  # Mitsuba: local +z
            else:
                c.fail(f"{key}.direction", "missing required key (or give to_world)")
            directional.append(
                (d, scale * c.vec3(light["irradiance"], f"{key}.irradiance", nonneg=True))
            )
        elif t == "spot":
            others.append(_spot(c, light, key, m, scale))
        else:
            if environment is not None:
                c.fail(
                    key,
                    f"only one environment light (background, constant or envmap) is allowed; "
                    f"{environment} has one already",
                )
            environment = key
            if t == "envmap":
                others.append(_envmap(c, light, key, m, scale, file))
            else:
                background = scale * c.vec3(light["radiance"], f"{key}.radiance", nonneg=True)
    return point, directional, background, others


def _spot(c, light, key, m, scale):
    """Mitsuba 3's spot: local +z is the beam axis, cutoff_angle 20 degrees, beam_width 3/4 of
    it."""
    if m is not None and ("position" in light or "direction" in light or "look_at" in light):
        c.fail(key, "give 'to_world' or 'position' with 'direction' / 'look_at', not both")
    if m is not None:
        pos, axis = m[:3, 3], m[:3, 2]
    else:
        if "position" not in light:
            c.fail(f"{key}.position", "missing required key (or give to_world)")
        pos = c.vec3(light["position"], f"{key}.position")
        if ("direction" in light) == ("look_at" in light):
            c.fail(key, "give exactly one of 'direction' or 'look_at'")
        axis = (
            c.vec3(light["direction"], f"{key}.direction", nonzero=True)
            if "direction" in light
            else c.vec3(light["look_at"], f"{key}.look_at") - pos
        )
        if not np.any(axis):
            c.fail(f"{key}.look_at", "must differ from position")
    cutoff = c.number(
        light.get("cutoff_angle", 20.0), f"{key}.cutoff_angle", lo=0, hi=90, lo_open=True
    )
    beam = c.number(light.get("beam_width", 0.75 * cutoff), f"{key}.beam_width", lo=0, hi=cutoff)
    return dict(
        type="spot",
        position=pos,
        axis=axis / np.linalg.norm(axis),
        cutoff_angle=cutoff,
        beam_width=beam,
        intensity=scale * c.vec3(light["intensity"], f"{key}.intensity", nonneg=True),
    )


def _envmap(c, light, key, m, scale, scene_file):
    path = c.path(light["filename"], f"{key}.filename", scene_file, "image")
    ext = os.path.splitext(path)[1].lower()
    if ext not in IMAGE_EXTENSIONS:
        c.fail(
            f"{key}.filename",
            f"unsupported image format {ext!r}; allowed: {', '.join(IMAGE_EXTENSIONS)}",
        )
    image = read_latlong(c, path, f"{key}.filename")
    if m is None:
        to_local = np.eye(3)
    else:
        r = m[:3, :3]
        if (
            m[3, 3] != 1
            or np.any(m[3, :3])
            or not np.allclose(r.T @ r, np.eye(3), atol=1e-6)
            or np.linalg.det(r) < 0
        ):
            c.fail(
                f"{key}.to_world",
                "an envmap's to_world must be a rotation (no scale, shear or mirroring)",
            )
        to_local = r.T
    return dict(type="envmap", image=image, to_local=to_local, scale=np.full(3, scale))


def read_latlong(c, path, key):
    """A lat-long image as linear float64 (H, W, 3): floating-point files as they are, 8- and 16-bit
    integer files (PNG, JPEG) decoded from sRGB as Mitsuba decodes them (texture.read_rgb)."""
    img = read_rgb(c, path, key, raw=False)
    if img.shape[0] < 2 or img.shape[1] < 2:
        c.fail(
            key,
            f"{path}: an envmap needs at least 2 x 2 pixels, got {img.shape[1]} x {img.shape[0]}",
        )
    if not np.all(np.isfinite(img)) or np.any(img < 0):
        c.fail(key, f"{path}: pixel values must be finite and non-negative")
    if not np.any(img > 0):
        c.fail(key, f"{path}: the image is black")
    return img
