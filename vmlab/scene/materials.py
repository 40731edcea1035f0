"""[materials.NAME] tables -> material rows (vmlab/layout.py's M_* columns).

vmlab's own types (diffuse, glossy, mirror, glass, black) are SmallVCM-style rows; the others are
Mitsuba 3's plugins of the same names, with its parameter names and defaults
(docs/scene-format.md, docs/mitsuba3-conventions.md), evaluated by kernels/microfacet.py.
"""

import numpy as np

from ..kernels.microfacet import ALPHA_DELTA, ALPHA_MIN, rough_tables
from ..kernels.texture import TextureTable
from ..layout import (
    M_AU,
    M_AV,
    M_BACK,
    M_BUMP,
    M_BUMP_SCALE,
    M_CONT,
    M_DIST,
    M_ETA,
    M_EXP,
    M_FDR,
    M_IOR,
    M_K,
    M_KD,
    M_KM,
    M_KS,
    M_MASKED,
    M_NMAP,
    M_NONLIN,
    M_OPACITY,
    M_SPEC,
    M_SPW,
    M_TEXT,
    M_TRANS,
    M_TYPE,
    M_VIS,
    MATERIAL_WIDTH,
    N_SLOTS,
    S_AU,
    S_AV,
    S_KD,
    S_KM,
    S_KS,
    S_OPACITY,
    S_SPEC,
    S_TRANS,
    T_CONDUCTOR,
    T_DIELECTRIC,
    T_MASKED_SMALLVCM,
    T_PLASTIC,
    T_ROUGHCONDUCTOR,
    T_ROUGHDIELECTRIC,
    T_ROUGHPLASTIC,
    T_SMALLVCM,
    T_THINDIELECTRIC,
    TEXT_RES,
)

ROUGH = {"distribution", "alpha", "alpha_u", "alpha_v", "sample_visible"}
MATERIAL_KEYS = {
    "diffuse": {"albedo", "reflectance", "two_sided"},
    "glossy": {"diffuse", "specular", "exponent", "two_sided"},
    "mirror": {"reflectance", "two_sided"},
    "glass": {"ior"},
    "black": set(),
    "conductor": {"eta", "k", "material", "specular_reflectance", "two_sided"},
    "roughconductor": {"eta", "k", "material", "specular_reflectance", "two_sided"} | ROUGH,
    "dielectric": {"int_ior", "ext_ior", "specular_reflectance", "specular_transmittance"},
    "thindielectric": {"int_ior", "ext_ior", "specular_reflectance", "specular_transmittance"},
    "roughdielectric": {"int_ior", "ext_ior", "specular_reflectance", "specular_transmittance"}
    | ROUGH,
    "plastic": {
        "diffuse_reflectance",
        "specular_reflectance",
        "int_ior",
        "ext_ior",
        "nonlinear",
        "two_sided",
    },
    "roughplastic": {
        "diffuse_reflectance",
        "specular_reflectance",
        "int_ior",
        "ext_ior",
        "nonlinear",
        "two_sided",
        "distribution",
        "alpha",
        "sample_visible",
    },
    "twosided": {"bsdf", "back"},
}
for _keys in MATERIAL_KEYS.values():
    _keys.add("opacity")  # Mitsuba's mask around the material (`_opacity`)

# Conductors' complex IOR (eta, k) per RGB channel: the values Mitsuba 3.9.1 (scalar_rgb) derives
# from its spectral tables of measured optical constants (`mi.load_dict({"type": "conductor",
# "material": NAME})`), so that a named metal means the same in both renderers. "none": eta 0,
# k 1, a perfect mirror (Mitsuba's default).
METALS = {
    "none": ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
    "Ag": ((0.155276, 0.116728, 0.138388), (4.828354, 3.122222, 2.146901)),
    "Al": ((1.657501, 0.880405, 0.521244), (9.223811, 6.269502, 4.837004)),
    "Au": ((0.143036, 0.375307, 1.442045), (3.982997, 2.385556, 1.603359)),
    "Be": ((4.185012, 3.185029, 2.784061), (3.835466, 3.010122, 2.868994)),
    "Cr": ((4.369668, 2.916505, 1.654905), (5.206547, 4.231306, 3.754699)),
    "Cu": ((0.201005, 0.923750, 1.102215), (3.913262, 2.453045, 2.142090)),
    "Hg": ((2.398939, 1.440028, 0.909570), (6.327587, 4.371925, 3.421764)),
    "Ir": ((3.086300, 2.082191, 1.617915), (5.592153, 4.067088, 3.267312)),
    "K": ((0.064043, 0.046410, 0.038185), (2.104200, 1.348940, 0.913126)),
    "Li": ((0.265791, 0.195618, 0.220949), (3.540155, 2.311123, 1.668607)),
    "Mo": ((4.483974, 3.525131, 2.776310), (4.111437, 3.420827, 3.150607)),
    "Na_palik": ((0.060269, 0.056141, 0.061988), (3.179273, 2.112490, 1.579041)),
    "Nb": ((3.420074, 2.790093, 2.395629), (3.441395, 2.737666, 2.579746)),
    "Ni_palik": ((2.367305, 1.663373, 1.467078), (4.498812, 3.050153, 2.345439)),
    "Rh": ((2.585793, 1.860216, 1.554263), (6.782260, 4.702987, 3.976073)),
    "Ta": ((2.062721, 2.392939, 2.627929), (2.408360, 1.741486, 1.947028)),
    "TiN": ((1.648450, 1.150516, 1.379823), (3.368328, 1.943498, 1.102068)),
    "V_palik": ((4.277582, 3.512949, 2.761071), (3.491301, 2.889455, 3.111522)),
    "W": ((4.370817, 3.300246, 2.998407), (3.500641, 2.604874, 2.273233)),
}
# Mitsuba 3's named indices of refraction (its ior.h table).
IORS = {
    "vacuum": 1.0,
    "helium": 1.000036,
    "hydrogen": 1.000132,
    "air": 1.000277,
    "carbon dioxide": 1.00045,
    "water": 1.3330,
    "acetone": 1.36,
    "ethanol": 1.361,
    "carbon tetrachloride": 1.461,
    "glycerol": 1.4729,
    "benzene": 1.501,
    "silicone oil": 1.52045,
    "bromine": 1.661,
    "water ice": 1.31,
    "fused quartz": 1.458,
    "pyrex": 1.470,
    "acrylic glass": 1.49,
    "polypropylene": 1.49,
    "bk7": 1.5046,
    "sodium chloride": 1.544,
    "amber": 1.55,
    "pet": 1.5750,
    "diamond": 2.419,
}


def fresnel_diffuse_reflectance(eta):
    """Hemispherical average of the Fresnel reflectance meeting an interface of relative IOR eta
    (Mitsuba's choice of fits: Egan & Hilgeman 1973 for eta < 1, d'Eon & Irving 2011 otherwise)."""
    if eta < 1.0:
        return -1.4399 * eta * eta + 0.7099 * eta + 0.6681 + 0.0636 / eta
    x = 1.0 / eta
    return 0.919317 + x * (-3.4793 + x * (6.75335 + x * (-7.80989 + x * (4.98554 + x * -1.36881))))


def _ior(c, m, key, name, default):
    v = m.get(name, default)
    if isinstance(v, str):
        if v not in IORS:
            c.fail(f"{key}.{name}", f"unknown IOR {v!r}; named: {', '.join(IORS)}")
        return IORS[v]
    return c.number(v, f"{key}.{name}", lo=0, lo_open=True)


def _bool(c, m, key, name, default):
    v = m.get(name, default)
    if not isinstance(v, bool):
        c.fail(f"{key}.{name}", f"expected true or false, got {v!r}")
    return v


def _reflectance(c, m, key, name, default):
    v = c.vec3(m.get(name, default), f"{key}.{name}", nonneg=True)
    if np.any(v > 1.0):
        c.fail(
            f"{key}.{name}",
            f"reflectance above 1 per channel would create energy (got {v.tolist()})",
        )
    return v


def _rough(c, m, key, row):
    """distribution, alpha or alpha_u + alpha_v, sample_visible into row; False when the roughness
    is below ALPHA_DELTA in both directions (the caller then makes the smooth counterpart)."""
    d = m.get("distribution", "beckmann")
    if d not in ("beckmann", "ggx"):
        c.fail(f"{key}.distribution", f"got {d!r}; allowed: beckmann, ggx")
    if "alpha" in m and ("alpha_u" in m or "alpha_v" in m):
        c.fail(f"{key}.alpha", "give alpha, or alpha_u and alpha_v, not both")
    if ("alpha_u" in m) != (
        "alpha_v" in m
    ):  # (roughplastic: isotropic only, as Mitsuba; its keys say so)
        c.fail(f"{key}.alpha_u", "alpha_u and alpha_v go together")
    au = c.number(m.get("alpha_u", m.get("alpha", 0.1)), f"{key}.alpha", lo=0)
    av = c.number(m.get("alpha_v", m.get("alpha", 0.1)), f"{key}.alpha", lo=0)
    row[M_AU], row[M_AV] = au, av
    row[M_DIST] = 1.0 if d == "ggx" else 0.0
    row[M_VIS] = 1.0 if _bool(c, m, key, "sample_visible", True) else 0.0
    return max(au, av) >= ALPHA_DELTA


def _conductor(c, m, key, row):
    name = m.get("material", "none")
    if "material" in m and ("eta" in m or "k" in m):
        c.fail(f"{key}.material", "give material, or eta and k, not both")
    if name not in METALS:
        c.fail(f"{key}.material", f"unknown metal {name!r}; named: {', '.join(METALS)}")
    eta, k = METALS[name]
    row[M_ETA : M_ETA + 3] = c.vec3(m.get("eta", list(eta)), f"{key}.eta", nonneg=True)
    row[M_K : M_K + 3] = c.vec3(m.get("k", list(k)), f"{key}.k", nonneg=True)
    row[M_SPEC : M_SPEC + 3] = _reflectance(c, m, key, "specular_reflectance", 1.0)
    row[M_CONT] = min(1.0, row[M_SPEC : M_SPEC + 3].max())
    row[M_KM : M_KM + 3] = row[M_SPEC : M_SPEC + 3]  # the eye light's albedo only


def _dielectric(c, m, key, row):
    int_ior = _ior(c, m, key, "int_ior", 1.5046)
    ext_ior = _ior(c, m, key, "ext_ior", 1.000277)
    if int_ior == ext_ior:
        c.fail(f"{key}.int_ior", f"must differ from ext_ior (both {int_ior})")
    row[M_ETA] = row[M_IOR] = int_ior / ext_ior
    row[M_SPEC : M_SPEC + 3] = _reflectance(c, m, key, "specular_reflectance", 1.0)
    row[M_TRANS : M_TRANS + 3] = _reflectance(c, m, key, "specular_transmittance", 1.0)
    row[M_CONT] = min(1.0, max(row[M_SPEC : M_SPEC + 3].max(), row[M_TRANS : M_TRANS + 3].max()))
    row[M_KM : M_KM + 3] = row[M_SPEC : M_SPEC + 3]


def _plastic(c, m, key, row):
    int_ior = _ior(c, m, key, "int_ior", 1.49)
    ext_ior = _ior(c, m, key, "ext_ior", 1.000277)
    if int_ior == ext_ior:
        c.fail(f"{key}.int_ior", f"must differ from ext_ior (both {int_ior})")
    eta = int_ior / ext_ior
    row[M_ETA] = eta
    d = _reflectance(c, m, key, "diffuse_reflectance", 0.5)
    s = _reflectance(c, m, key, "specular_reflectance", 1.0)
    row[M_TRANS : M_TRANS + 3], row[M_SPEC : M_SPEC + 3] = d, s
    row[M_FDR] = fresnel_diffuse_reflectance(1.0 / eta)
    row[M_NONLIN] = 1.0 if _bool(c, m, key, "nonlinear", False) else 0.0
    row[M_SPW] = (
        s.mean() / (d.mean() + s.mean()) if d.mean() + s.mean() > 0 else 0.5
    )  # Mitsuba's weight
    row[M_CONT] = min(1.0, max(d.max(), s.max()))
    row[M_KD : M_KD + 3] = d  # the eye light's albedo only


# The parameters a texture may give, per type: key -> the slots (scene.S_*) it drives. Mitsuba 3's
# textured parameters (roughplastic's alpha is a number there too: its tables depend on it).
TEXTURED = {
    "diffuse": {"reflectance": (S_KD,), "albedo": (S_KD,)},
    "glossy": {"diffuse": (S_KD,), "specular": (S_KS,)},
    "mirror": {"reflectance": (S_KM,)},
    "conductor": {"specular_reflectance": (S_SPEC,)},
    "dielectric": {"specular_reflectance": (S_SPEC,), "specular_transmittance": (S_TRANS,)},
    "plastic": {"diffuse_reflectance": (S_TRANS,), "specular_reflectance": (S_SPEC,)},
}
_ALPHAS = {"alpha": (S_AU, S_AV), "alpha_u": (S_AU,), "alpha_v": (S_AV,)}
TEXTURED.update(
    roughconductor=dict(TEXTURED["conductor"], **_ALPHAS),
    thindielectric=TEXTURED["dielectric"],
    roughdielectric=dict(TEXTURED["dielectric"], **_ALPHAS),
    roughplastic=TEXTURED["plastic"],
)


def _textures(c, m, key, t, table, slots):
    """m with each texture (inline table or [textures.NAME] name) replaced by its largest texel (so
    the reflectance and roughness checks below bound every texel); the texture index into slots."""
    m = dict(m)
    for name, drives in TEXTURED.get(t, {}).items():
        v = m.get(name)
        if isinstance(v, (dict, str)):
            k, peak = table.get(v, f"{key}.{name}")
            m[name] = peak
            for s in drives:
                slots[s] = k
    return m


# Mitsuba's normalmap and bumpmap wrappers, keys of every type but twosided (engine/vertex.py
# perturb_normal): `normalmap` a texture (its rgb mapped by 2 rgb - 1 into the shading frame; raw
# = true as Mitsuba wants it), `bumpmap` a table {texture = a bitmap (its luminance the height),
# scale = 1}.
MAP_KEYS = {"normalmap", "bumpmap"}


def _maps(c, m, key, table, row):
    """The material's normal or bump map into row (M_NMAP, M_BUMP, M_BUMP_SCALE); whether it has
    one."""
    if "normalmap" in m and "bumpmap" in m:
        c.fail(f"{key}.bumpmap", "give normalmap or bumpmap, not both")
    if "normalmap" in m:
        v = m["normalmap"]
        if not isinstance(v, (dict, str)):
            c.fail(f"{key}.normalmap", f"expected a texture (table or name), got {v!r}")
        row[M_NMAP] = table.get(v, f"{key}.normalmap")[0] + 1.0
        return True
    if "bumpmap" in m:
        v = m["bumpmap"]
        if not isinstance(v, dict):
            c.fail(f"{key}.bumpmap", f"expected a table {{texture, scale}}, got {v!r}")
        c.check_keys(v, {"texture", "scale"}, f"{key}.bumpmap", required=("texture",))
        t = table.get(v["texture"], f"{key}.bumpmap.texture")[0]
        if table.kind(t) != "bitmap":
            c.fail(f"{key}.bumpmap.texture", "a bump map's height is a bitmap (its gradient)")
        row[M_BUMP] = t + 1.0
        row[M_BUMP_SCALE] = c.number(v.get("scale", 1.0), f"{key}.bumpmap.scale")
        return True
    return False


def _opacity(c, m, key, table, slots):
    """A material's `opacity` (Mitsuba's mask: a number in [0, 1] or a texture, whose luminance is
    the opacity at a vertex, as Mitsuba's float texture reads it) into the texture slots; None where
    the material is opaque (no key, or 1: then its row stays as it was)."""
    v = m.get("opacity")
    if v is None:
        return None
    if isinstance(v, (dict, str)):
        k, peak = table.get(v, f"{key}.opacity")
        if peak > 1.0:
            c.fail(f"{key}.opacity", f"an opacity texture must lie in [0, 1] (largest {peak})")
        slots[S_OPACITY] = k
        return peak
    a = c.number(v, f"{key}.opacity", lo=0)
    if a > 1.0:
        c.fail(f"{key}.opacity", f"must lie in [0, 1], got {a}")
    return None if a == 1.0 else a


def _mask(row, opacity):
    """row masked with that opacity (layout.M_MASKED; kernels/bsdf.py's mask functions): a
    SmallVCM row becomes T_MASKED_SMALLVCM so that it takes bsdf.py's Mitsuba branch."""
    row = row.copy()
    row[M_MASKED], row[M_OPACITY] = 1.0, opacity
    if row[M_TYPE] == T_SMALLVCM:
        row[M_TYPE] = T_MASKED_SMALLVCM
    return row


def parse_materials(c, mats_doc):
    """(names, rows) of the scene's materials, in file order; c is the file's `Fields`. Rows past
    len(names) are hidden: the black back face of one-sided materials."""
    return parse_textured_materials(c, mats_doc)[:2]


def parse_textured_materials(c, mats_doc, textures_doc=None, scene_file=None):
    """parse_materials' (names, rows) and textures: SceneArrays' (tex_head, tex_data, mat_tex)
    (kernels/texture.py), or None if no material is textured. textures_doc: the [textures] table."""
    if not isinstance(mats_doc, dict) or not mats_doc:
        c.fail("materials", "expected a table with at least one [materials.NAME]")
    names = list(mats_doc)
    rows = [None] * len(names)
    one_sided, types, opacity, extra = [], {}, {}, []
    table = TextureTable(c, scene_file, textures_doc)
    mat_tex = np.full((len(names), N_SLOTS + 1), -1, np.int32)
    mapped = np.zeros(len(names), bool)
    for i, (mname, m) in enumerate(mats_doc.items()):
        key = f"materials.{mname}"
        t = c.choice(m, key, list(MATERIAL_KEYS))
        c.check_keys(m, MATERIAL_KEYS[t] | (MAP_KEYS if t != "twosided" else set()), key)
        types[mname] = t
        if t == "twosided":
            continue
        m = _textures(c, m, key, t, table, mat_tex[i])
        row = np.zeros(MATERIAL_WIDTH)
        row[M_IOR] = -1.0
        mapped[i] = _maps(c, m, key, table, row)
        if t == "diffuse":
            if "albedo" in m and "reflectance" in m:
                c.fail(f"{key}.reflectance", "give reflectance (or its alias albedo), not both")
            k = "reflectance" if "reflectance" in m else "albedo"
            row[M_KD : M_KD + 3] = c.vec3(m.get(k, 0.8), f"{key}.{k}", nonneg=True)
        elif t == "glossy":
            row[M_KD : M_KD + 3] = c.vec3(m.get("diffuse", 0.0), f"{key}.diffuse", nonneg=True)
            row[M_KS : M_KS + 3] = c.vec3(m.get("specular", 0.5), f"{key}.specular", nonneg=True)
            row[M_EXP] = c.number(m.get("exponent", 50), f"{key}.exponent", lo=0, lo_open=True)
        elif t == "mirror":
            row[M_KM : M_KM + 3] = c.vec3(
                m.get("reflectance", 1.0), f"{key}.reflectance", nonneg=True
            )
        elif t == "glass":
            row[M_KM : M_KM + 3] = 1.0
            row[M_IOR] = c.number(m.get("ior", 1.5), f"{key}.ior", lo=0, lo_open=True)
        elif t in ("conductor", "roughconductor"):
            _conductor(c, m, key, row)
            row[M_TYPE] = (
                T_ROUGHCONDUCTOR
                if t == "roughconductor" and _rough(c, m, key, row)
                else T_CONDUCTOR
            )
        elif t in ("dielectric", "thindielectric", "roughdielectric"):
            _dielectric(c, m, key, row)
            row[M_TYPE] = {"dielectric": T_DIELECTRIC, "thindielectric": T_THINDIELECTRIC}.get(
                t, T_DIELECTRIC
            )
            if t == "roughdielectric" and _rough(c, m, key, row):
                row[M_TYPE] = T_ROUGHDIELECTRIC
        elif t in ("plastic", "roughplastic"):
            _plastic(c, m, key, row)
            row[M_TYPE] = T_PLASTIC
            if t == "roughplastic" and _rough(c, m, key, row):
                row[M_TYPE] = T_ROUGHPLASTIC
                tables = np.zeros(TEXT_RES)
                row[M_FDR] = rough_tables(
                    bool(row[M_DIST] > 0), max(row[M_AU], ALPHA_MIN), row[M_ETA], tables
                )
                row[M_TEXT : M_TEXT + TEXT_RES] = tables
        albedo = row[M_KD : M_KD + 3] + row[M_KS : M_KS + 3]
        if np.any(albedo > 1.0) or np.any(row[M_KM : M_KM + 3] > 1.0):
            c.fail(
                key, f"reflectance above 1 per channel would create energy (got {albedo.tolist()})"
            )
        if "two_sided" in m and not _bool(c, m, key, "two_sided", True):
            one_sided.append(i)
        if row[M_TYPE] not in (T_ROUGHCONDUCTOR, T_ROUGHDIELECTRIC):
            mat_tex[i, S_AU] = mat_tex[i, S_AV] = -1  # below the delta threshold everywhere: smooth
        opacity[i] = _opacity(c, m, key, table, mat_tex[i])
        rows[i] = row if opacity[i] is None else _mask(row, opacity[i])
    for i, (mname, m) in enumerate(mats_doc.items()):
        if rows[i] is not None:
            continue
        key = f"materials.{mname}"
        c.check_keys(m, MATERIAL_KEYS["twosided"], key, required=("bsdf",))
        front, back = _named(c, m, key, "bsdf", names, rows, types), None
        if "back" in m:
            back = _named(c, m, key, "back", names, rows, types)
        row = rows[front].copy()
        row[M_BACK] = 0.0 if back is None else back + 1.0
        mat_tex[i] = mat_tex[front]
        mapped[i] = mapped[front]
        opacity[i] = _opacity(c, m, key, table, mat_tex[i])
        if opacity[i] is not None:
            if rows[front][M_MASKED] or (back is not None and rows[back][M_MASKED]):
                c.fail(f"{key}.opacity", "its materials are masked already (opacity)")
            row = _mask(row, opacity[i])
            if back is not None:  # the back face masked alike: a row of its own, after the others
                extra.append((back, i))
                row[M_BACK] = len(names) + len(extra)
        rows[i] = row
    rows = np.array(rows)
    for back, i in extra:
        rows = np.vstack([rows, _mask(rows[back], opacity[i])])
        mat_tex = np.vstack([mat_tex, _merged_slots(mat_tex[back], mat_tex[i])])
        mapped = np.append(mapped, mapped[back])
    masked = [i for i in one_sided if opacity[i] is not None]
    if one_sided:
        black = np.zeros(MATERIAL_WIDTH)
        black[M_IOR] = -1.0
        rows[one_sided, M_BACK] = len(rows) + 1.0
        # a masked one-sided material is, seen from behind, a black surface masked alike (Mitsuba's
        # mask passes the ray on from either side): one row of its own each, after the black one
        for k, i in enumerate(masked):
            rows[i, M_BACK] = len(rows) + 2.0 + k
        backs = [_mask(black, opacity[i]) for i in masked]
        rows = np.vstack([rows, black, *backs])
        slots = np.full((1 + len(masked), N_SLOTS + 1), -1, np.int32)
        for k, i in enumerate(masked):
            slots[1 + k, S_OPACITY] = mat_tex[i, S_OPACITY]
        mat_tex = np.vstack([mat_tex, slots])
        mapped = np.append(mapped, np.zeros(1 + len(masked), bool))  # black and its masked twins
    return names, rows, table.arrays(mat_tex, mapped)


def _merged_slots(back, wrapper):
    """The texture slots of a twosided's back row masked by the twosided's opacity."""
    out = back.copy()
    out[S_OPACITY] = wrapper[S_OPACITY]
    return out


def _named(c, m, key, name, names, rows, mats_types):
    """Row index of the material twosided's `bsdf` or `back` names (not transmissive, not
    twosided)."""
    v = m[name]
    plain = [n for n in names if mats_types[n] != "twosided"]
    if not isinstance(v, str) or v not in plain:
        c.fail(
            f"{key}.{name}", f"unknown material {v!r}; defined (not twosided): {', '.join(plain)}"
        )
    j = names.index(v)
    if rows[j][M_IOR] > 0:
        c.fail(f"{key}.{name}", f"{v!r} transmits light: twosided takes reflective materials only")
    return j
