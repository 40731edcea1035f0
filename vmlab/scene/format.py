"""The TOML scene format: parse, validate, and build a `Scene`.

    [camera]    position, forward (or look_at), up, fov (horizontal degrees)
    [materials.NAME]  type = diffuse | glossy | mirror | glass | black
    [[shapes]]  type = triangles | quads | mesh | sphere  (+ material, optional emission)
    [[lights]]  type = point | spot | directional | background (constant) | envmap

docs/scene-format.md is the full reference. Every error names the file and key. One module per
section: materials.py, shapes.py, emitters.py; fields.py reads and checks values.
"""
import os

import numpy as np

from ..errors import VmlabError
from .emitters import parse_lights
from .fields import Fields
from .materials import parse_materials
from .scene import Scene
from .shapes import parse_shapes

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

TOP_KEYS = {"name", "description", "camera", "materials", "shapes", "lights"}
CAMERA_KEYS = {"position", "forward", "look_at", "up", "fov"}


def load_scene_file(path):
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise VmlabError(f"{path}: scene file not found")
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise VmlabError(f"{path}: not valid TOML: {e}") from None
    return build_scene(doc, path)


def build_scene(doc, file="<scene>"):
    c = Fields(file)
    c.check_keys(doc, TOP_KEYS, "", required=("camera", "materials"))
    name = doc.get("name", os.path.splitext(os.path.basename(file))[0])

    cam = doc["camera"]
    c.check_keys(cam, CAMERA_KEYS, "camera", required=("position", "up", "fov"))
    position = c.vec3(cam["position"], "camera.position")
    if ("forward" in cam) == ("look_at" in cam):
        c.fail("camera", "give exactly one of 'forward' or 'look_at'")
    forward = (c.vec3(cam["forward"], "camera.forward", nonzero=True) if "forward" in cam
               else c.vec3(cam["look_at"], "camera.look_at") - position)
    if not np.any(forward):
        c.fail("camera.look_at", "must differ from camera.position")
    up = c.vec3(cam["up"], "camera.up", nonzero=True)
    if np.linalg.norm(np.cross(forward, up)) < 1e-9 * np.linalg.norm(forward) * np.linalg.norm(up):
        c.fail("camera.up", "must not be parallel to the viewing direction")
    fov = c.number(cam["fov"], "camera.fov", lo=0, hi=179, lo_open=True)
    camera = dict(position=position, forward=forward / np.linalg.norm(forward), up=up, fov=fov)

    names, rows = parse_materials(c, doc["materials"])
    mat_index = {n: i for i, n in enumerate(names)}

    def material(v, key):
        if not isinstance(v, str) or v not in mat_index:
            c.fail(key, f"unknown material {v!r}; defined: {', '.join(names)}")
        return mat_index[v]

    tri_v, tri_mat, tri_em, sph, sph_mat, sph_em = parse_shapes(c, doc, file, material)
    point, directional, background, others = parse_lights(c, doc, file)
    if (not any(e is not None and np.any(e > 0) for e in list(tri_em) + list(sph_em)) and not point and not directional
            and background is None and not others):
        c.fail("lights", "the scene has no light: add [[lights]] or an emissive shape (emission = [r, g, b])")
    if not len(tri_v) and not len(sph):
        c.fail("shapes", "the scene has no geometry")

    return Scene(name, file, camera, names, rows, tri_v, tri_mat, tri_em,
                 sph, sph_mat, point, directional, background, sph_emission=sph_em, lights=others)
