"""The TOML scene format: parse, validate, and build a `Scene`.

    [camera]    position, forward (or look_at), up, or to_world (Mitsuba's sensor frame); fov,
                fov_axis; aperture_radius, focus_distance (a thin lens), near_clip, far_clip
    [film]      width, height: the default resolution; rfilter: the reconstruction filter
    [integrator]  max_depth: the default max length
    [materials.NAME]  type = diffuse | glossy | mirror | glass | black
    [[shapes]]  type = triangles | quads | mesh | sphere  (+ material, optional emission)
    [[lights]]  type = point | spot | directional | background (constant) | envmap
    [media.NAME]  type = homogeneous | heterogeneous (media.py), bound by shapes' interior/exterior

docs/scene-format.md is the full reference. Every error names the file and key. One module per
section: materials.py, shapes.py, emitters.py; fields.py reads and checks values.
"""

import os

import numpy as np

from ..errors import VmlabError
from ..film import FILTER_TYPES, MAX_FILTER_RADIUS, ReconstructionFilter
from . import media
from .emitters import parse_lights
from .fields import MAX_PATH_LENGTH, Fields
from .materials import parse_textured_materials
from .scene import Scene
from .shapes import parse_shapes
from .transform import parse_transform

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

TOP_KEYS = {
    "name",
    "description",
    "camera",
    "materials",
    "shapes",
    "lights",
    "film",
    "integrator",
    "textures",
    "media",
}
LENS_KEYS = ("aperture_radius", "focus_distance", "near_clip", "far_clip")
CAMERA_KEYS = {
    "position",
    "forward",
    "look_at",
    "up",
    "fov",
    "fov_axis",
    "to_world",
    "medium",
    *LENS_KEYS,
}
FOV_AXES = ("x", "y", "diagonal", "smaller", "larger")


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

    camera = _camera(c, doc["camera"])
    film, integrator = _render_defaults(c, doc)
    rfilter = _rfilter(c, doc.get("film", {}))

    # participating media (media.py): nothing of it runs for a scene without [media] or interior /
    # exterior keys
    parsed = media.parse_media(c, doc, file)
    medium_names = parsed[0] if parsed else None
    shapes, bindings, null = media.shape_media(c, doc, medium_names)
    cam_medium = media.camera_medium(c, doc["camera"], medium_names)
    if parsed is not None or null:
        doc = dict(doc, shapes=shapes)
    mats_doc = doc["materials"]
    if null and isinstance(mats_doc, dict):
        mats_doc = dict(mats_doc, **{media.NULL_MATERIAL: {"type": "black"}})
    names, rows, textures = parse_textured_materials(c, mats_doc, doc.get("textures"), file)
    mat_index = {n: i for i, n in enumerate(names)}

    def material(v, key):
        if not isinstance(v, str) or v not in mat_index:
            c.fail(key, f"unknown material {v!r}; defined: {', '.join(names)}")
        return mat_index[v]

    tri_v, tri_mat, tri_em, sph, sph_mat, sph_em, tri_uv, tri_ns, sph_rot, counts = parse_shapes(
        c, doc, file, material
    )
    point, directional, background, others = parse_lights(c, doc, file)
    if (
        not any(e is not None and np.any(e > 0) for e in list(tri_em) + list(sph_em))
        and not point
        and not directional
        and background is None
        and not others
    ):
        c.fail(
            "lights",
            "the scene has no light: add [[lights]] or an emissive shape (emission = [r, g, b])",
        )
    if not len(tri_v) and not len(sph):
        c.fail("shapes", "the scene has no geometry")

    media_arrays = None
    if parsed is not None:
        null_row = mat_index.get(media.NULL_MATERIAL, -1)
        media_arrays = media.media_arrays(parsed, shapes, bindings, counts, cam_medium, null_row)
    scene = Scene(
        name,
        file,
        camera,
        names,
        rows,
        tri_v,
        tri_mat,
        tri_em,
        sph,
        sph_mat,
        point,
        directional,
        background,
        sph_emission=sph_em,
        lights=others,
        tri_uv=tri_uv,
        tri_ns=tri_ns,
        textures=textures,
        rfilter=rfilter,
        sph_rot=sph_rot,
        media=media_arrays,
        medium_names=medium_names,
    )
    scene.render_defaults = dict(film, **integrator)
    # the files it read (vmlab/outputs.py: no output of the same command may be one of them)
    scene.inputs = ([os.path.abspath(file)] if os.path.isfile(file) else []) + c.inputs
    return scene


def _render_defaults(c, doc):
    """[film] width, height -> resolution; [integrator] max_depth -> max_length (used where the
    user gives neither: RenderSettings)."""
    film, integ = doc.get("film", {}), doc.get("integrator", {})
    sized = isinstance(film, dict) and ("width" in film or "height" in film)
    c.check_keys(film, FILM_KEYS, "film", required=("width", "height") if sized else ())
    c.check_keys(integ, {"max_depth"}, "integrator")
    out_f, out_i = {}, {}
    if sized:
        out_f["resolution"] = tuple(_count(c, film[k], f"film.{k}", 1) for k in ("width", "height"))
    if "max_depth" in integ:
        out_i["max_length"] = _count(
            c, integ["max_depth"], "integrator.max_depth", 1, MAX_PATH_LENGTH
        )
    return out_f, out_i


FILM_KEYS = {"width", "height", "rfilter"}
FILTER_KEYS = {"box": set(), "tent": {"radius"}, "gaussian": {"stddev"}}


def _rfilter(c, film):
    """[film] rfilter (a type name or a table: type = box | tent | gaussian, with radius or stddev,
    Mitsuba 3's parameters and defaults) -> a film.ReconstructionFilter; None without one (vmlab's
    box, one pixel)."""
    v = film.get("rfilter")
    if v is None:
        return None
    if isinstance(v, str):
        v = {"type": v}
    c.table(v, "film.rfilter", sorted({"type"} | set().union(*FILTER_KEYS.values())))
    t = c.string(v.get("type"), "film.rfilter.type", FILTER_TYPES, "filter")
    c.check_keys(v, FILTER_KEYS[t], "film.rfilter")
    limit = MAX_FILTER_RADIUS
    radius = v.get("radius")
    if radius is not None:
        radius = c.number(radius, "film.rfilter.radius", 0.0, limit, lo_open=True)
    stddev = v.get("stddev")
    if stddev is not None:
        stddev = c.number(stddev, "film.rfilter.stddev", 0.0, limit / 4, lo_open=True)
    return ReconstructionFilter.make(t, radius, stddev)


def _count(c, v, key, lo, hi=None):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        c.fail(key, f"expected an integer >= {lo}, got {v!r}")
    if hi is not None and v > hi:
        c.fail(key, f"expected an integer in {lo} .. {hi}, got {v!r}")
    return v


def _camera(c, cam):
    """position, unit forward, up, fov, fov_axis, (from to_world) the image's right vector, and the
    lens and clip planes that are given (kernels/camera.py)."""
    c.check_keys(
        cam,
        CAMERA_KEYS,
        "camera",
        required=("fov",) if "to_world" in cam else ("position", "up", "fov"),
    )
    out = _frame(c, cam)
    out.update(_lens(c, cam))
    return out


def _lens(c, cam):
    """Mitsuba's thinlens and clip planes: aperture_radius >= 0 (0: a pinhole), focus_distance > 0
    (default far_clip, else 1e4, as Mitsuba's), near_clip >= 0 < far_clip; only the keys given (a
    camera without them is the pinhole without clipping)."""
    out = {}
    if "aperture_radius" in cam:
        out["aperture_radius"] = c.number(cam["aperture_radius"], "camera.aperture_radius", lo=0)
    if "focus_distance" in cam:
        out["focus_distance"] = c.number(
            cam["focus_distance"], "camera.focus_distance", lo=0, lo_open=True
        )
    if "near_clip" in cam:
        out["near_clip"] = c.number(cam["near_clip"], "camera.near_clip", lo=0)
    if "far_clip" in cam:
        out["far_clip"] = c.number(
            cam["far_clip"], "camera.far_clip", lo=out.get("near_clip", 0.0), lo_open=True
        )
    return out


def _frame(c, cam):
    fov = c.number(cam["fov"], "camera.fov", lo=0, hi=179, lo_open=True)
    fov_axis = cam.get("fov_axis", "x")
    if fov_axis not in FOV_AXES:
        c.fail("camera.fov_axis", f"got {fov_axis!r}; allowed: {', '.join(FOV_AXES)}")
    if "to_world" in cam:
        for k in ("position", "forward", "look_at", "up"):
            if k in cam:
                c.fail(
                    f"camera.{k}", "give either to_world or position/forward/look_at/up, not both"
                )
        m = parse_transform(c, cam["to_world"], "camera.to_world")
        # Mitsuba's perspective sensor looks along local +z with +y up; the image's x axis runs
        # along local -x (its sample space mirrors x), so a mirroring matrix mirrors the image
        cols = [m[:3, j] / np.linalg.norm(m[:3, j]) for j in range(3)]
        if max(abs(np.dot(cols[i], cols[j])) for i, j in ((0, 1), (0, 2), (1, 2))) > 1e-6:
            c.fail(
                "camera.to_world",
                "the camera's transform must not shear (its axes must stay orthogonal)",
            )
        return dict(
            position=m[:3, 3].copy(),
            forward=cols[2],
            up=cols[1],
            right=-cols[0],
            fov=fov,
            fov_axis=fov_axis,
        )
    position = c.vec3(cam["position"], "camera.position")
    if ("forward" in cam) == ("look_at" in cam):
        c.fail("camera", "give exactly one of 'forward' or 'look_at'")
    forward = (
        c.vec3(cam["forward"], "camera.forward", nonzero=True)
        if "forward" in cam
        else c.vec3(cam["look_at"], "camera.look_at") - position
    )
    if not np.any(forward):
        c.fail("camera.look_at", "must differ from camera.position")
    up = c.vec3(cam["up"], "camera.up", nonzero=True)
    if np.linalg.norm(np.cross(forward, up)) < 1e-9 * np.linalg.norm(forward) * np.linalg.norm(up):
        c.fail("camera.up", "must not be parallel to the viewing direction")
    return dict(
        position=position,
        forward=forward / np.linalg.norm(forward),
        up=up,
        fov=fov,
        fov_axis=fov_axis,
    )
