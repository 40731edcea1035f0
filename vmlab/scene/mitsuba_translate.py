"""Mitsuba scene XML -> vmlab's scene document: the Translator walks a loaded Document
(mitsuba_document.py) and hands each plugin to the function the translation table names
(mitsuba_plugins.py). Each family's dispatcher (`shape`, `bsdf`, `texture`, `emitter`, `sensor`,
`film`, `rfilter`, `integrator`) does what every type of the family shares (a shape's transform,
material and emission, an emitter's scale, a texture's to_uv, a BSDF's sidedness), and reports
whatever parameter is left (`Document.leftover`): nothing is dropped silently. Media, their volumes
and phase functions (`medium`, `volume`, `phase`) become media.py's [media.NAME] tables.
"""

import os

from ..errors import VmlabError
from .media import MEDIUM_TYPES, PHASE_TYPES
from .mitsuba_document import COLOR_TAGS, Node
from .mitsuba_plugins import area_emission, lookup

# the emitters vmlab translates whose `scale` Mitsuba 3 refuses, with what a 0.x file's scale
# multiplies (Mitsuba 3 reads one on envmap, and on projector, which vmlab drops)
SCALED = {
    "area": "radiance",
    "point": "intensity",
    "spot": "intensity",
    "directional": "irradiance",
    "constant": "radiance",
}


class Translator:
    """The vmlab scene document of a loaded Document; `serialized` lists the (PLY path, mesh) of
    each serialized mesh, written beside the TOML by `vmlab convert`."""

    def __init__(self, doc, mesh_dir=None):
        self.doc = doc
        # the document's reporting, parameters and references, as the plugin functions use them
        self.warn, self.fail, self.warnings = doc.warn, doc.fail, doc.warnings
        self.props, self.leftover = doc.props, doc.leftover
        self.value, self.number = doc.value, doc.number
        self.resolve, self.ref = doc.resolve, doc.ref
        self.mesh_dir = mesh_dir  # where serialized meshes become PLY files (None: the cache)
        self.materials, self.textures, self.shapes, self.lights = {}, {}, [], []
        self.media, self._medium_names = {}, {}  # [media.NAME] tables; id(node) -> NAME
        self._bsdf_names = {}  # id(node) -> material name
        self.serialized = []  # (PLY path, decoded mesh): written by convert beside the TOML
        # each <shape> and <emitter> translated, in file order, with the index of the entry it
        # became in shapes or lights (None: dropped) and, for shapes, whether an instance holds
        # it: check-import matches them with Mitsuba's
        self.shape_nodes, self.light_nodes = [], []

    # ---- parameters
    def color(self, p, name, default=None, emitter=False, unbounded=False):
        """A colour/number parameter, or a texture table (inline or the name of [textures.NAME]).
        emitter: an emitter's radiance, intensity or irradiance; unbounded: a parameter beyond 1
        (a conductor's eta, k); both change how a <spectrum> becomes a colour, as in Mitsuba 3
        (Document.spectrum)."""
        c = p.pop(name, None)
        if c is None:
            return default
        if c.tag == "ref":
            c = self.ref(c, c.attrib.get("id"), ("texture",))
        if c.tag == "texture":
            return self.texture(c)
        if c.tag == "spectrum":
            v = self.doc.spectrum(c, emitter, unbounded)
        else:
            v = self.value(c, COLOR_TAGS)
        if isinstance(v, list) and len(set(v)) == 1:
            return v[0]
        return v

    def pop_transform(self, p):
        c = p.pop("to_world", None)
        return self.value(c, ("transform",)) if c is not None else []

    def file(self, node, p):
        """The path of the plugin's `filename` (required)."""
        fn = p.pop("filename", None) or self.fail(node, 'missing <string name="filename">')
        return self.resolve(fn, self.value(fn, ("string",)), "value")

    # ---- textures
    def texture(self, node):
        t = node.attrib.get("type")
        if "id" in node.attrib and node.attrib["id"] in self.textures:
            return node.attrib["id"]
        p = self.props(node)
        entry = lookup("texture", t)
        if entry is None:
            self.warn(
                node,
                f"texture type {t!r} is not supported: a grey 0.5 used; allowed: bitmap, "
                "checkerboard",
            )
            return 0.5
        out = {"type": t, **entry.translate(self, node, p)}
        uv = self.to_uv(p)
        if uv:
            out["to_uv"] = uv
        self.leftover(node, p)
        if "id" in node.attrib:
            self.textures[node.attrib["id"]] = out
            return node.attrib["id"]
        return out

    def to_uv(self, p):
        """Every texture's to_uv (and 0.x uscale, vscale, uoffset, voffset) -> {scale, offset}."""
        su, sv, ou, ov = (
            self.number(p, k, d)
            for k, d in (("uscale", 1.0), ("vscale", 1.0), ("uoffset", 0.0), ("voffset", 0.0))
        )
        tr = p.pop("to_uv", None)
        if tr is not None:
            for op in self.value(tr, ("transform",)):
                ((k, v),) = op.items()
                if k == "scale":
                    v = [v, v, v] if not isinstance(v, list) else v
                    su, sv, ou, ov = su * v[0], sv * v[1], ou * v[0], ov * v[1]
                elif k == "translate":
                    ou, ov = ou + v[0], ov + v[1]
                elif k == "matrix" and _axis_aligned_uv(v):
                    # u' = m00 u + m03, v' = m11 v + m13 (Mitsuba takes the 2D part of a 4x4)
                    su, sv = su * v[0][0], sv * v[1][1]
                    ou, ov = ou * v[0][0] + v[0][3], ov * v[1][1] + v[1][3]
                else:
                    self.warn(
                        tr,
                        f"to_uv operation {k!r} is not supported (only scale, translate and a "
                        "matrix that scales and translates u and v apart): dropped",
                    )
        if (su, sv, ou, ov) == (1.0, 1.0, 0.0, 0.0):
            return None
        return {"scale": [su, sv], "offset": [ou, ov]}

    # ---- BSDFs
    def material(self, node, hint, two_sided=False):
        """The name of the [materials.NAME] a <bsdf> (or ref) becomes; None for a null BSDF."""
        if node.tag == "ref":
            node = self.ref(node, node.attrib.get("id"), ("bsdf",))
        key = id(node)
        if key not in self._bsdf_names:
            name = node.attrib.get("id") or hint
            base, i = name, 2
            while name in self.materials:
                name, i = f"{base}-{i}", i + 1
            m = self.bsdf(node, two_sided)
            if m is None:
                self._bsdf_names[key] = None
                return None
            self.materials[name] = m
            self._bsdf_names[key] = name
        return self._bsdf_names[key]

    def bsdf(self, node, two_sided):
        t = node.attrib.get("type")
        p = self.props(node)
        entry = lookup("bsdf", t)
        if entry is not None and entry.wrapper:
            return entry.translate(self, node, p, two_sided)
        if entry is None:
            self.warn(node, f"bsdf type {t!r} is not supported: a grey diffuse (0.5) used")
            out, p = {"type": "diffuse", "albedo": 0.5}, {}
        else:
            out = entry.translate(self, node, p)
        self.leftover(node, p)
        if out is None:  # null
            return None
        transmissive = out["type"] in ("glass", "dielectric", "thindielectric", "roughdielectric")
        if not two_sided and not transmissive:
            out["two_sided"] = False  # the scene format's two_sided key (docs/scene-format.md)
        return out

    # ---- shapes
    def shape(self, node, index, instance_ops=None):
        t = node.attrib.get("type")
        p = self.props(node)
        name = node.attrib.get("id") or f"shape{index}"
        bound = self.shape_media(node, p)
        entry = lookup("shape", t)
        if entry is None:
            self.warn(
                node,
                f"shape type {t!r} is not supported: dropped; allowed: obj, ply, serialized, "
                "rectangle, cube, sphere, disk, cylinder, instance",
            )
            self.shape_nodes.append((node, None, instance_ops is not None))
            return
        if entry.wrapper:
            if bound:
                self.fail(node, f"a medium on a shape of type {t!r} is not supported")
            entry.translate(self, node, p, index, instance_ops)
            return
        out = entry.translate(self, node, p)
        out.update(bound)
        ops = self.pop_transform(p) + (instance_ops or [])
        if ops:
            out["to_world"] = ops
        bsdfs = p.pop("#bsdf", []) + p.pop("#ref", [])
        if len(bsdfs) > 1:
            self.fail(node, f"a shape takes one <bsdf>, got {len(bsdfs)}")
        if bsdfs:
            mat = self.material(bsdfs[0], f"{name}-bsdf")
            if mat is None and bound and not p.get("#emitter"):
                pass  # a null interface: the boundary of a medium, no material (media.py)
            elif mat is None:
                if not p.get("#emitter"):
                    self.leftover(node, p)
                    self.shape_nodes.append((node, None, instance_ops is not None))
                    return  # a null BSDF without emission is invisible to vmlab's surfaces
                mat = self._black()
        else:
            # Mitsuba's default BSDF: black for a shape that emits (src/render/shape.cpp)
            mat = self._black() if p.get("#emitter") else self._default_material(node)
        if mat is not None:
            out["material"] = mat
        for e in p.pop("#emitter", []):
            if e.attrib.get("type") != "area":
                self.fail(e, "a shape's emitter must be of type area")
            out["emission"] = area_emission(self, e)
        self.leftover(node, p)
        self.shapes.append(out)
        self.shape_nodes.append((node, len(self.shapes) - 1, instance_ops is not None))

    def _black(self):
        self.materials.setdefault("null-black", {"type": "black"})
        return "null-black"

    def _default_material(self, node):
        """Mitsuba gives a shape without a BSDF (and without an emitter) a one-sided grey diffuse
        (0.5)."""
        if "default-diffuse" not in self.materials:
            # the warning (if any) points at the first shape without a BSDF
            self.materials["default-diffuse"] = self.bsdf(
                Node(
                    "bsdf",
                    {"type": "diffuse", "id": "(the default of a shape without a bsdf)"},
                    node.file,
                    node.line,
                ),
                two_sided=False,
            )
        return "default-diffuse"

    # ---- media (media.py: Mitsuba 3's homogeneous and heterogeneous, their volumes and phases)
    def _medium_children(self, node, p):
        """(name attribute, <medium>) of node's nested media and references to media, taken out of
        its props p."""
        out = []
        for c in node.children:
            target = self.ref(c, c.attrib.get("id")) if c.tag == "ref" else c
            if target.tag == "medium":
                out.append((c.attrib.get("name"), target))
        if out:
            for k in ("interior", "exterior"):
                if k in p and p[k].tag == "medium":
                    del p[k]
            p.pop("#medium", None)
        return out

    def shape_media(self, node, p):
        """A shape's {interior, exterior: [media.NAME]} (Mitsuba's shape reads media by these
        names)."""
        out = {}
        for name, m in self._medium_children(node, p):
            if name not in ("interior", "exterior"):
                self.fail(node, f"a shape's medium is named interior or exterior, got {name!r}")
            if name in out:
                self.fail(node, f"a shape takes one {name} medium")
            out[name] = self.medium(m, f"{node.attrib.get('id') or 'shape'}-{name}")
        return out

    def medium(self, node, hint):
        """The name of the [media.NAME] a <medium> becomes (each translated once)."""
        if id(node) in self._medium_names:
            return self._medium_names[id(node)]
        t = node.attrib.get("type")
        if t not in MEDIUM_TYPES:
            self.fail(
                node,
                f"medium type {t!r} is not supported; allowed: {', '.join(MEDIUM_TYPES)}",
                "type",
            )
        name = base = node.attrib.get("id") or hint
        i = 2
        while name in self.media:
            name, i = f"{base}-{i}", i + 1
        p = self.props(node)
        out = {"type": t}
        volumes = {}
        for c in node.children:
            target = self.ref(c, c.attrib.get("id")) if c.tag == "ref" else c
            if target.tag == "volume":
                volumes[c.attrib.get("name")] = target
        p.pop("#volume", None)
        for k in ("sigma_t", "albedo"):
            v = self._medium_value(node, p, k, volumes.pop(k, None))
            if v is not None:
                out[k] = v
        for k, v in volumes.items():
            self.warn(v, f"volume {k!r} of <medium type={t!r}> is not supported: dropped")
        for k, kind in (("scale", ("float", "integer")), ("sample_emitters", ("boolean",))):
            v = self.number(p, k, kind=kind)
            if v is not None:
                out[k] = v
        phases = p.pop("#phase", [])
        if len(phases) > 1:
            self.fail(node, f"a medium takes one <phase>, got {len(phases)}")
        if phases:
            out["phase"] = self.phase(phases[0])
        self.leftover(node, p)
        self.media[name] = out
        self._medium_names[id(node)] = name
        return name

    def _medium_value(self, node, p, k, volume):
        """sigma_t or albedo: a number, an [r, g, b], or a gridvolume table (None: the default)."""
        c = p.pop(k, None)
        if c is not None and volume is not None:
            self.fail(node, f"{k} given twice")
        if volume is not None:
            return self.volume(volume, k)
        if c is None:
            return None
        v = self.doc.spectrum(c) if c.tag == "spectrum" else self.value(c, COLOR_TAGS)
        if c.tag in ("rgb", "srgb") and any(x < 0 or x > 1 for x in v):
            # Mitsuba 3 reads an <rgb> here as a reflectance and refuses it
            self.fail(
                c,
                f"an <rgb> {k} must lie in [0, 1] (Mitsuba 3 refuses it); give a <float>, a "
                'constvolume or <float name="scale">',
            )
        return v[0] if isinstance(v, list) and len(set(v)) == 1 else v

    def volume(self, node, k):
        """A <volume> (gridvolume, constvolume) as media.py's value of parameter k."""
        t = node.attrib.get("type")
        p = self.props(node)
        if t == "constvolume":
            c = p.pop("value", None)
            if c is None:
                v = 1.0  # constvolume's default
            elif c.tag == "spectrum":
                v = self.doc.spectrum(c, unbounded=True)
            else:
                v = self.value(c, COLOR_TAGS)
            ops = self.pop_transform(p)
            if ops:
                self.warn(node, "a constvolume's to_world changes nothing vmlab reads: dropped")
            self.leftover(node, p)
            return v[0] if isinstance(v, list) and len(set(v)) == 1 else v
        if t != "gridvolume":
            self.fail(
                node,
                f"volume type {t!r} is not supported; allowed: gridvolume, constvolume",
                "type",
            )
        out = {"type": "gridvolume", "file": self.file(node, p)}
        ops = self.pop_transform(p)
        if ops:
            out["to_world"] = ops
        for key in ("filter_type", "wrap_mode"):
            v = self.number(p, key, kind=("string",))
            if v is not None:
                out[key] = v
        v = self.number(p, "use_grid_bbox", kind=("boolean",))
        if v is not None:
            out["use_grid_bbox"] = v
        for key in ("raw", "accel"):  # raw: no spectral upsampling in RGB; accel: GPU textures
            p.pop(key, None)
        self.leftover(node, p)
        return out

    def phase(self, node):
        """A <phase> as media.py's phase table (isotropic, hg with Mitsuba's g)."""
        t = node.attrib.get("type")
        if t not in PHASE_TYPES:
            self.fail(
                node,
                f"phase function {t!r} is not supported; allowed: {', '.join(PHASE_TYPES)}",
                "type",
            )
        p = self.props(node)
        out = {"type": t}
        if t == "hg":
            g = self.number(p, "g")
            if g is not None:
                out["g"] = g
        self.leftover(node, p)
        return out

    # ---- emitters
    def emitter_scale(self, node, p):
        """An emitter's `scale`. Mitsuba 0.x multiplied every emitter by it; Mitsuba 3 reads it on
        `envmap` (of those vmlab translates) and refuses the file where another has one (an
        unreferenced property), so vmlab reads it on the others in a 0.x file only (a file of
        version 2 or later is one Mitsuba 3 reads as its own; docs/mitsuba-import.md)."""
        c, t = p.get("scale"), node.attrib.get("type")
        if c is not None and t in SCALED and self.doc.version(node) >= (2, 0, 0):
            what = SCALED[t]
            self.fail(
                c,
                f"parameter 'scale' of <emitter type=\"{t}\">: Mitsuba 3 has no scale on this "
                "emitter and refuses the file (an unreferenced property); fold it into the "
                f"{what} (multiply the {what} by {c.attrib.get('value')}). Mitsuba 0.x multiplied "
                "every emitter by its scale, as vmlab does in a file of version 0.x",
            )
        return self.number(p, "scale", 1.0)

    def emitter(self, node):
        t = node.attrib.get("type")
        p = self.props(node)
        if t == "area":
            self.fail(node, "an area emitter must be nested in a <shape>")
        scale = self.emitter_scale(node, p)
        ops = self.pop_transform(p)
        entry = lookup("emitter", t)
        if entry is None:
            self.warn(
                node,
                f"emitter type {t!r} is not supported: dropped; allowed: area, point, spot, "
                "directional, constant, envmap",
            )
            self.light_nodes.append((node, None))
            return
        out = entry.translate(self, node, p, scale, ops)
        self.leftover(node, p)
        self.lights.append(out)
        self.light_nodes.append((node, len(self.lights) - 1))

    # ---- sensor, film, integrator
    def sensor(self, node):
        t = node.attrib.get("type")
        entry = lookup("sensor", t)
        if entry is None:
            self.fail(
                node,
                f"sensor type {t!r} is not supported; allowed: perspective, thinlens",
                "type",
            )
        p = self.props(node)
        inside = [m for _, m in self._medium_children(node, p)]
        if len(inside) > 1:
            self.fail(node, f"a sensor takes one medium, got {len(inside)}")
        cam, film = entry.translate(self, node, p)
        if inside:
            cam["medium"] = self.medium(inside[0], "camera-medium")
        self.leftover(node, p)
        return cam, film

    def film(self, node):
        p = self.props(node)
        out = lookup("film", node.attrib.get("type")).translate(self, node, p)
        self.leftover(node, p)
        return out

    def rfilter(self, node):
        """The [film] rfilter table of an <rfilter> (film.py's filters: box, tent, gaussian)."""
        t = node.attrib.get("type")
        p = self.props(node)
        entry = lookup("rfilter", t)
        if entry is None:
            self.warn(
                node,
                f"reconstruction filter {t!r} is not supported: vmlab renders with a box filter "
                "one pixel wide; allowed: box, tent, gaussian",
            )
            return {"type": "box"}
        out = {"type": t, **entry.translate(self, node, p)}
        self.leftover(node, p)
        return out

    def integrator(self, node):
        p = self.props(node)
        for inner in p.pop("#integrator", []):  # 0.x wrappers (adaptive, irrcache)
            self.warn(
                node, f"integrator {node.attrib.get('type')!r} wraps another: its inner one read"
            )
            return self.integrator(inner)
        return lookup("integrator", node.attrib.get("type")).translate(self, node, p)

    # ---- the scene
    def scene(self, root):
        """The document of the <scene> element (Document.load's root)."""
        doc = {"name": os.path.splitext(os.path.basename(self.doc.path))[0]}
        camera = film = integrator = None
        for i, c in enumerate(root.children):
            if c.tag == "sensor":
                if camera is not None:
                    self.warn(c, "a second sensor: ignored (the first is used)")
                    continue
                camera, film = self.sensor(c)
            elif c.tag == "integrator":
                integrator = self.integrator(c)
            elif c.tag == "shape":
                self.shape(c, i)
            elif c.tag == "emitter":
                if c.attrib.get("type") == "area" and "id" in c.attrib:
                    continue  # referenced from a shape
                self.emitter(c)
            elif c.tag in ("bsdf", "texture", "shapegroup", "alias", "volume"):
                pass  # translated where referenced
            elif c.tag == "medium":
                self.medium(c, f"medium{i}")  # Mitsuba loads an unreferenced medium too
            elif c.tag == "phase":
                self.warn(c, "a <phase> outside a <medium> is used by none: dropped")
            else:
                self.warn(c, f"element <{c.tag}> is not supported: dropped")
        if camera is None:
            raise VmlabError(
                f'{self.doc.path}: the scene has no <sensor type="perspective">; '
                "vmlab needs a camera"
            )
        if integrator is None:  # a warning cites the <scene>: the file has no <integrator>
            self.warn(
                root,
                "no <integrator>: Mitsuba's default (path, max_depth -1: unlimited) is not "
                "available: vmlab's --max-length default applies",
            )
            integrator = {}
        doc["camera"] = camera
        if film:
            doc["film"] = film
        if integrator:
            doc["integrator"] = integrator
        if self.textures:
            doc["textures"] = self.textures
        doc["materials"] = self.materials
        doc["shapes"] = self.shapes
        if self.lights:
            doc["lights"] = self.lights
        if self.media:
            doc["media"] = self.media
        return doc


def _axis_aligned_uv(m):
    """A 4x4 to_uv matrix that scales and translates u and v separately (no rotation, no
    shear, z not mixed in)."""
    return m[0][1] == m[1][0] == m[0][2] == m[1][2] == 0 and m[3] == [0, 0, 0, 1]
